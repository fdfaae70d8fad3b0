"""Fig. 9: the eval map, one evaluation against adaptive evaluation (§5.3)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from workbench.analysis import metrics
from workbench.engine.groundtruth import GroundTruth
from workbench.engine.methods import make_method
from workbench.engine.render import Renderer
from workbench.experiments.figures.common import (
    Config,
    Progress,
    box_around,
    crop,
    frame_cost,
    gt_cost,
    load_session,
    pyplot,
    show,
    write_figure,
)

# {{{ fig9: eval map


EVAL_COLORS = ("#ffffff", "#fcbba1", "#fb6a4a", "#cb181d", "#67000d")  # 1..5 evaluations: white, reds


def fig9_steps(cfg: Config) -> float:
    s = load_session("disocclusion", cfg)
    w, h = s.size
    t_show = min(cfg.eval_frame, s.start + s.frames - 1)
    return gt_cost(w, h, cfg.gt_samples) + 2 * frame_cost("amortized", w, h, t_show + 1)


def fig9(cfg: Config, out: Path, progress: Progress) -> list[Path]:
    """Disocclusion: the eval map, and one evaluation against adaptive evaluation (§5.3)."""
    s = load_session("disocclusion", cfg)
    w, h = s.size
    t_show = min(cfg.eval_frame, s.start + s.frames - 1)
    r = Renderer(s.scene, w, h)
    ref = GroundTruth(r, samples=s.gt_samples, seed=s.seed).render(t_show)
    progress.step("fig9 ground truth", gt_cost(w, h, s.gt_samples))
    res: dict[str, Any] = {}
    params = dict(s.params.get("amortized", {}))
    for mode in ("off", "on"):
        params["adaptive"] = mode
        m = make_method("amortized", r, params, seed=s.seed)
        evals_per_frame = []
        for t in range(t_show + 1):
            o = m.render(t)
            evals_per_frame.append(float(o.evals.mean()))
        res[mode] = {"color": o.color, "eval": o.maps["eval"].astype(np.int64), "fail": o.maps["fail"],
                     "evals_per_frame": evals_per_frame}
        progress.step(f"fig9 adaptive={mode}", frame_cost("amortized", w, h, t_show + 1))
    ev = res["on"]["eval"]
    extra = ev > 1
    hist = {int(k): int((ev == k).sum()) for k in range(1, 6)}
    out_of_range = int(((ev < 1) | (ev > 5)).sum())
    region = extra if extra.any() else np.ones_like(extra)
    quality = {}
    for mode in ("off", "on"):
        c = res[mode]["color"]
        err = (np.clip(c, 0, 1) - np.clip(ref, 0, 1)) ** 2
        quality[mode] = {"psnr": metrics.psnr(ref, c),
                         "psnr_disoccluded": float(10 * np.log10(1.0 / max(err[region].mean(), 1e-30)))}
    if extra.any():
        ys, xs = np.nonzero(extra)
        cy, cx = int(np.median(ys)), int(np.median(xs))
    else:
        cy, cx = h // 2, w // 2
    box = box_around(cy, cx, w, h, max(16, w // 3), max(12, h // 3))

    plt = pyplot()
    from matplotlib.colors import BoundaryNorm, ListedColormap

    fig, axes = plt.subplots(1, 4, figsize=(13, 3.9))
    cmap = ListedColormap(EVAL_COLORS)
    norm = BoundaryNorm(np.arange(0.5, 6.0, 1.0), cmap.N)
    im = axes[0].imshow(crop(ev, box), cmap=cmap, norm=norm, interpolation="nearest")
    axes[0].set_title("(a) eval map (white 1, reds 2–5)", fontsize=8)
    fig.colorbar(im, ax=axes[0], ticks=[1, 2, 3, 4, 5], fraction=0.046)
    for ax, mode, t in ((axes[1], "off", "(b) one eval"), (axes[2], "on", "(c) adaptive eval")):
        ax.imshow(show(crop(res[mode]["color"], box)), interpolation="nearest")
        q = quality[mode]
        ax.set_title(f"{t}: {q['psnr']:.2f} dB, {q['psnr_disoccluded']:.2f} dB where eval > 1", fontsize=8)
    axes[3].imshow(show(crop(ref, box)), interpolation="nearest")
    axes[3].set_title(f"ground truth ({s.gt_samples} spp)", fontsize=8)
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    share = {k: v / ev.size for k, v in hist.items()}
    fig.suptitle(f"Fig. 9: adaptive evaluation on disocclusion, frame {t_show} ({w}×{h}); pixels with 1..5 evals: "
                 + ", ".join(f"{100 * share[k]:.1f}%" for k in range(1, 6)), fontsize=9)
    fig.tight_layout()
    data = {"figure": "fig9", "what": "shader evaluations per pixel of amortized (adaptive on) at one frame of the "
            "disocclusion session, and PSNR with adaptive evaluation off and on", "session": "disocclusion",
            "size": [w, h], "frame": t_show, "gt_samples": s.gt_samples, "histogram": hist,
            "out_of_range": out_of_range, "mean_evals": float(ev.mean()), "quality": quality, "crop": box,
            "evals_per_frame": {m_: res[m_]["evals_per_frame"] for m_ in res}, "eval_map": ev}
    return write_figure(out, "fig9", fig, data)


# }}}
