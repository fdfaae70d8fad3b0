"""Fig. 13: changing shading, the paper's colour buffers, native lighting, and relit (§6)."""

from __future__ import annotations

from pathlib import Path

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

# {{{ fig13: changing shading, amortized (paper), at native resolution (§6, Fig. 13) and relit


SHADING_MODES = (("paper", "(a) paper: colour buffers + residual (§6)"),
                 ("native", "(b) native: lighting at native resolution (§6, Fig. 13)"),
                 ("relight", "(c) relit static layer (ours)"))


def fig13_steps(cfg: Config) -> float:
    s = load_session("teapot", cfg)
    w, h = s.size
    t_show = min(cfg.shading_frame, s.start + s.frames - 1)
    return gt_cost(w, h, cfg.gt_samples) + len(SHADING_MODES) * frame_cost("amortized", w, h, t_show + 1)


def fig13(cfg: Config, out: Path, progress: Progress) -> list[Path]:
    """Teapot under its orbiting light: the paper's residual lags, lighting at native resolution
    aliases the bumps (the paper's Fig. 13 makes the same point with its gobo light), the relit
    static layer does neither. One frame, whole image and a close-up of the body, ×4 error below."""
    s = load_session("teapot", cfg)
    w, h = s.size
    t_show = min(cfg.shading_frame, s.start + s.frames - 1)
    r = Renderer(s.scene, w, h)
    ref = GroundTruth(r, samples=s.gt_samples, seed=s.seed).render(t_show)
    progress.step("fig13 ground truth", gt_cost(w, h, s.gt_samples))
    base = dict(s.params.get("amortized", {}))
    colors, quality = {}, {}
    for mode, _ in SHADING_MODES:
        m = make_method("amortized", r, dict(base, shading=mode), seed=s.seed)
        for t in range(t_show + 1):
            o = m.render(t)
        colors[mode] = o.color
        quality[mode] = {"psnr": metrics.psnr(ref, o.color), "state_bytes_per_pixel": m.state_bytes() / (w * h)}
        progress.step(f"fig13 {mode}", frame_cost("amortized", w, h, t_show + 1))
    box = box_around(int(0.45 * h), int(0.5 * w), w, h, max(16, w // 3), max(12, h // 3))
    plt = pyplot()
    fig, axes = plt.subplots(2, len(SHADING_MODES) + 1, figsize=(4 * (len(SHADING_MODES) + 1), 6.4))
    for col, (mode, title) in enumerate(SHADING_MODES):
        c = colors[mode]
        axes[0, col].imshow(show(crop(c, box)), interpolation="nearest")
        axes[0, col].set_title(f"{title}\n{quality[mode]['psnr']:.2f} dB, "
                               f"{quality[mode]['state_bytes_per_pixel']:.0f} B/px", fontsize=8)
        axes[1, col].imshow(show(np.abs(crop(c, box) - crop(ref, box)) * 4), interpolation="nearest")
        axes[1, col].set_title("|error| ×4", fontsize=8)
    axes[0, -1].imshow(show(crop(ref, box)), interpolation="nearest")
    axes[0, -1].set_title(f"ground truth ({s.gt_samples} spp)", fontsize=8)
    axes[1, -1].imshow(show(ref), interpolation="nearest")
    axes[1, -1].add_patch(plt.Rectangle((box[2], box[0]), box[3] - box[2], box[1] - box[0], fill=False,
                                        edgecolor="r", lw=1))
    axes[1, -1].set_title("whole frame, close-up in red", fontsize=8)
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"Fig. 13 analogue: changing shading on the teapot, frame {t_show} ({w}×{h})", fontsize=9)
    fig.tight_layout()
    data = {"figure": "fig13", "what": "amortized supersampling's three ways with changing shading at one frame of "
            "the teapot (orbiting light): PSNR of the whole frame and state per pixel", "session": "teapot",
            "size": [w, h], "frame": t_show, "gt_samples": s.gt_samples, "quality": quality, "crop": box}
    return write_figure(out, "fig13", fig, data)


# }}}
