"""Charts of a run (matplotlib, Agg): PSNR per frame, and flicker and the largest error region per frame."""

from __future__ import annotations

import io

from workbench.analysis.stability import ERROR_THRESHOLD, scene_events
from workbench.engine.results import RunResult


def png_bytes(fig) -> bytes:
    """A matplotlib figure as PNG bytes (100 dpi)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()


def psnr_chart_png(result: RunResult) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for key in result.session.methods:
        pts = [(r.frame, r.psnr) for r in result.rows if r.method == key and r.psnr is not None]
        if pts:
            x, y = zip(*pts)
            ax.plot(x, y, marker=".", label=key)
    for e in scene_events(result.session.scene, result.session.frame_range):  # cut, light on, ...
        ax.axvline(e.frame, color="k", ls="--", lw=0.8)
        ax.annotate(e.kind, (e.frame, 1), xycoords=("data", "axes fraction"), fontsize=7, rotation=90, va="top",
                    ha="right")
    ax.set_xlabel("frame")
    ax.set_ylabel("PSNR (dB) against ground truth")
    ax.set_title(f"{result.session.scene.name}: PSNR per frame (every {result.session.quality_every} frames)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    data = png_bytes(fig)
    plt.close(fig)
    return data


def stability_chart_png(result: RunResult) -> bytes:
    """Flicker and the largest error region per frame for every method, events marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = result.session
    events = scene_events(s.scene, s.frame_range)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for key in result.labels:
        rows = [r for r in result.rows if r.method == key]
        pts = [(r.frame, r.flicker) for r in rows if r.flicker is not None]
        if pts:
            axes[0].plot(*zip(*pts), marker=".", label=key)
        w, h = s.size
        pts = [(r.frame, 100 * r.error_region / (w * h)) for r in rows if getattr(r, "error_region", None) is not None]
        if pts:
            axes[1].plot(*zip(*pts), marker=".", label=key)
    for ax, label in ((axes[0], "flicker (RMS of frame-difference error)"),
                      (axes[1], f"largest region, 3×3-mean |error| > {ERROR_THRESHOLD:g} (% of image)")):
        for e in events:
            ax.axvline(e.frame, color="k", ls="--", lw=0.8)
            ax.annotate(e.kind, (e.frame, 1), xycoords=("data", "axes fraction"), fontsize=7, rotation=90,
                        va="top", ha="right")
        ax.set_xlabel("frame")
        ax.set_ylabel(label, fontsize=8)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:  # no region curve on frames without ground truth
            ax.legend(fontsize=7)
    fig.suptitle(f"{s.scene.name}: stability per frame")
    fig.tight_layout()
    data = png_bytes(fig)
    plt.close(fig)
    return data
