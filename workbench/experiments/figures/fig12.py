"""Fig. 12: PSNR over frames per method, every other shipped session (§7)."""

from __future__ import annotations

from pathlib import Path

from workbench.experiments.figures.common import Config, Progress
from workbench.experiments.figures.psnr import psnr_figure, psnr_steps


def fig12_steps(cfg: Config) -> float:
    return psnr_steps("fig12", cfg)


def fig12(cfg: Config, out: Path, progress: Progress) -> list[Path]:
    return psnr_figure("fig12", cfg, out, progress, "Fig. 12: PSNR per frame, the other shipped scenes and motions")
