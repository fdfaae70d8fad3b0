"""Fig. 11: PSNR over frames per method, brick pan, rotate and zoom (§7)."""

from __future__ import annotations

from pathlib import Path

from workbench.experiments.figures.common import Config, Progress
from workbench.experiments.figures.psnr import psnr_figure, psnr_steps


def fig11_steps(cfg: Config) -> float:
    return psnr_steps("fig11", cfg)


def fig11(cfg: Config, out: Path, progress: Progress) -> list[Path]:
    return psnr_figure("fig11", cfg, out, progress, "Fig. 11: PSNR per frame, brick scene under pan, rotation, zoom")
