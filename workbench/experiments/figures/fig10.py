"""Fig. 10: the τ_ε trade-off, aliasing against lag (§6), a τ_ε sweep on moving_light."""

from __future__ import annotations

from pathlib import Path

from workbench.experiments.figures.common import Config, Progress, write_figure
from workbench.experiments.figures.sweep import flicker_axis, run_sweep, sweep_figure, sweep_steps


def fig10_steps(cfg: Config) -> float:
    return sweep_steps(cfg, "moving_light", cfg.tau_e, cfg.tau_e_frames, cfg.tau_e_measure, blur_fit=False)


def fig10(cfg: Config, out: Path, progress: Progress) -> list[Path]:
    """The τ_ε trade-off on moving_light: PSNR, aliasing (flicker) and temporal lag against τ_ε."""
    res = run_sweep(cfg, progress, "moving_light", "tau_e", cfg.tau_e, cfg.tau_e_frames, cfg.tau_e_measure, "fig10",
                 blur_fit=False, lag=True)
    h, w = res["gt"].shape[:2]

    def panel(ax, values, rows):
        ax.plot(values, [r_["lag_frames_mean"] for r_ in rows], "s-", color="C3", label="lag (frames)")
        ax.set_xlabel("τ_ε")
        ax.set_ylabel("temporal lag (frames)", color="C3")
        flicker_axis(ax, values, rows)
        ax.set_title("small τ_ε: aliasing; large τ_ε: lag (ghosting)", fontsize=9)

    fig = sweep_figure("fig10", "Fig. 10: effect of the residual tolerance τ_ε (moving light)", "tau_e", "τ_ε",
                        res, (h // 2, w // 2), logx=True, extra_panel=panel, top="diff")
    data = {"figure": "fig10", "what": "amortized on moving_light for each τ_ε: PSNR against ground truth, flicker "
            "(aliasing), lag in frames (least squares out ≈ gt_t − L·(gt_t − gt_{t−1}), 2 px prefilter)",
            **{k: v for k, v in res.items() if k not in ("shots", "gt", "prev_gt", "gt_blur", "velocity_px")}}
    return write_figure(out, "fig10", fig, data)
