"""`workbench figures`: the paper's figures regenerated from our own runs (issue 6, part 3).

One module per figure (figNN.py; sweep.py and psnr.py are what Figs. 8/10 and 11/12 share,
common.py the configuration and helpers); each each renders what it plots with the real pipeline (Open3D rays, PoCL
kernels, methods through `make_method` / `run`), then writes ``figN.png`` and ``figN.json`` (the
plotted numbers, with the settings that produced them) atomically into the output folder.

| figure | what it plots (paper)                                   | what we run                              |
|--------|---------------------------------------------------------|------------------------------------------|
| fig3   | measured vs predicted blur σ of eq. 11, RMSE            | `jittered` on a panned ring chart        |
| fig6   | drift, round-robin vs irregular order (§5.2)             | `amortized` on a panned brick chart      |
| fig7   | α_τb(v) slices for two τ_b (§5.2)                        | the packaged table (data/alpha_table.npz)|
| fig8   | the τ_b trade-off: aliasing vs blur (§5.2)               | `amortized` on brick_pan, τ_b sweep      |
| fig9   | eval map, one eval vs adaptive eval (§5.3)               | `amortized` on disocclusion              |
| fig10  | the τ_ε trade-off: aliasing vs lag (§6)                  | `amortized` on moving_light, τ_ε sweep   |
| fig11  | PSNR over frames per method, brick pan/rotate/zoom (§7)  | `run` of the three brick sessions        |
| fig12  | PSNR over frames per method, the other scenes (§7)       | `run` of every other shipped session     |
| fig13  | changing shading: paper, native lighting, relit (§6)     | teapot, the three `shading` modes        |

Sizes: `Config.default` is what `workbench figures` uses (session resolution 256×192, 256-sample
ground truth; 12 min measured on the shared 2-core machine at load 2–6, to stay under 30 when busier);
`Config.quick_config` is for tests (64×48, few frames, 16-sample ground truth). `--size` sets the
resolution of the scene figures (8–12); the charts of fig3 and fig6 keep their own sizes (their
measurements are calibrated there). Ground truth is cached in $WORKBENCH_CACHE and shared with
`workbench run` of the same session (fig9 and fig10 measure frames that fig12 measures too).
One tqdm bar runs over all steps, each weighted by its expected cost in shaded samples.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from workbench.core.errors import WorkbenchError
from workbench.core.schema import check_size
from workbench.experiments.figures.common import Config, Progress
from workbench.experiments.figures.fig03 import fig3, fig3_steps
from workbench.experiments.figures.fig06 import fig6, fig6_steps
from workbench.experiments.figures.fig07 import fig7, fig7_steps
from workbench.experiments.figures.fig08 import fig8, fig8_steps
from workbench.experiments.figures.fig09 import fig9, fig9_steps
from workbench.experiments.figures.fig10 import fig10, fig10_steps
from workbench.experiments.figures.fig11 import fig11, fig11_steps
from workbench.experiments.figures.fig12 import fig12, fig12_steps
from workbench.experiments.figures.fig13 import fig13, fig13_steps

__all__ = ["FIGURES", "Config", "make_figures", "parse_only"]


# {{{ all figures

FIGURES: dict[str, tuple[Callable, Callable]] = {
    "fig3": (fig3, fig3_steps),
    "fig6": (fig6, fig6_steps),
    "fig7": (fig7, fig7_steps),
    "fig8": (fig8, fig8_steps),
    "fig9": (fig9, fig9_steps),
    "fig10": (fig10, fig10_steps),
    "fig11": (fig11, fig11_steps),
    "fig12": (fig12, fig12_steps),
    "fig13": (fig13, fig13_steps),
}


def parse_only(text: str | None) -> list[str]:
    """`--only fig3,fig8` -> ["fig3", "fig8"] in the table's order; every name checked."""
    if not text:
        return list(FIGURES)
    names = [n.strip().lower() for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in FIGURES]
    if bad or not names:
        raise WorkbenchError(f"unknown figure {', '.join(bad) or text!r} (known: {', '.join(FIGURES)})",
                             field="--only")
    return [n for n in FIGURES if n in names]


def make_figures(out: Path, only: list[str] | None = None, size: tuple[int, int] | None = None,
                 quick: bool = False, progress: bool = True) -> list[Path]:
    """Run the chosen figures into `out`; returns the files written."""
    if size is not None:
        check_size(*size, field="--size")
    cfg = Config.quick_config(size) if quick else Config.default(size)
    names = only or list(FIGURES)
    total = sum(FIGURES[n][1](cfg) for n in names)
    bar = Progress(total, progress)
    written: list[Path] = []
    try:
        for n in names:
            bar.bar.set_description(n)
            written += FIGURES[n][0](cfg, out, bar)
    finally:
        bar.close()
    return written


# }}}
