"""Fig. 8: the τ_b trade-off, aliasing against blur (§5.2), a τ_b sweep on brick_pan."""

from __future__ import annotations

from pathlib import Path

from workbench.experiments.figures.common import BLUR_SIGMAS, Config, Progress, write_figure
from workbench.experiments.figures.sweep import flicker_axis, run_sweep, sweep_figure, sweep_steps


def fig8_steps(cfg: Config) -> float:
    return sweep_steps(cfg, "brick_pan", cfg.tau_b, cfg.tau_b_frames, cfg.tau_b_measure, blur_fit=True)


def fig8(cfg: Config, out: Path, progress: Progress) -> list[Path]:
    """The τ_b trade-off on brick_pan: PSNR, aliasing (flicker) and blur (best-fit σ) against τ_b."""
    res = run_sweep(cfg, progress, "brick_pan", "tau_b", cfg.tau_b, cfg.tau_b_frames, cfg.tau_b_measure, "fig8",
                 blur_fit=True, lag=False)
    h, w = res["gt"].shape[:2]

    def panel(ax, values, rows):
        ax.plot(values, [r_["blur"]["sigma"] for r_ in rows], "s-", color="C3", label="blur: best-fit σ (px)")
        if res["gt_blur"] is not None:
            ax.axhline(res["gt_blur"]["sigma"], color="C3", ls=":", lw=0.8,
                       label=f"ground truth's best-fit σ ({res['gt_blur']['sigma']:.3f})")
        ax.set_xlabel("τ_b (px²)")
        ax.set_ylabel("best-fit Gaussian σ (px)", color="C3")
        flicker_axis(ax, values, rows)
        ax.set_title("small τ_b: aliasing (flicker); large τ_b: blur", fontsize=9)

    fig = sweep_figure("fig8", "Fig. 8: effect of the blur tolerance τ_b (brick, constant pan)", "tau_b", "τ_b",
                        res, (h // 2, w // 2), logx=True, extra_panel=panel)
    data = {"figure": "fig8", "what": "amortized on brick_pan for each τ_b: PSNR against ground truth, flicker "
            "(aliasing), best-fit Gaussian σ of the last measured frame (blur)",
            **{k: v for k, v in res.items() if k not in ("shots", "gt", "prev_gt")},
            "blur_sigma_grid": BLUR_SIGMAS}
    return write_figure(out, "fig8", fig, data)
