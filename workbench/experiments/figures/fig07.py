"""Fig. 7: slices of the α_τb table (§5.2)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from workbench.engine import alpha_table as at
from workbench.experiments.figures.common import OTHER_COST, Config, Progress, pyplot, write_figure

# {{{ fig7: α_τb slices


FIG7_TAU_B = (0.2, 0.5)


def fig7_steps(cfg: Config) -> float:
    return OTHER_COST


def fig7(cfg: Config, out: Path, progress: Progress) -> list[Path]:
    """The stored α_τb(v) table at two τ_b, over the 2-D fractional velocity."""
    table = at.load()
    vy, vx = np.meshgrid(table.vy, table.vx, indexing="ij")
    slices = [table.lookup(vx, vy, np.full_like(vx, tb)) for tb in FIG7_TAU_B]
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.4), layout="constrained")
    vmax = max(float(s.max()) for s in slices)
    for ax, tb, sl in zip(axes, FIG7_TAU_B, slices):
        im = ax.imshow(sl, origin="lower", extent=(0, 1, 0, 1), vmin=0, vmax=vmax, cmap="magma")
        ax.contour(table.vx, table.vy, sl, levels=8, colors="w", linewidths=0.4)
        ax.set_xlabel("v_x (px/frame, fractional)")
        ax.set_ylabel("v_y")
        ax.set_title(f"α_τb(v), τ_b = {tb} px²", fontsize=9)
    fig.colorbar(im, ax=axes, label="α_τb (per buffer; α = K·max(1/(N+1), α_τb), eq. 21)")
    fig.suptitle("Fig. 7: smallest α that keeps σ² + μ² ≤ τ_b (table of §5.2)", fontsize=10)
    progress.step("fig7 table", OTHER_COST)
    data = {"figure": "fig7", "what": "slices of the packaged α_τb table (trilinear lookup at τ_b)",
            "table": str(at.DEFAULT_PATH.name), "order": table.order, "tau_b": FIG7_TAU_B, "vx": table.vx,
            "vy": table.vy, "alpha": slices, "layout": "alpha[i_tau][i_vy][i_vx]"}
    return write_figure(out, "fig7", fig, data)


# }}}
