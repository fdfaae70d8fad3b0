"""The workbench's model: one session's methods, their outputs frame by frame, and the ground truth.

Knows nothing of VTK: views ask it for images and labels by name. Methods are driven only through
the Method interface, and a method's extra maps appear under "<method> <map>" names.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from workbench import metrics
from workbench.groundtruth import GroundTruth
from workbench.methods import FrameOutput, make_method
from workbench.render import Renderer
from workbench.session import Session

MAP_NAMES = ("eval", "N", "alpha", "fail")  # shown for methods that output them (amortized)


class WorkbenchModel:
    def __init__(self, session: Session) -> None:
        self.session = session
        w, h = session.size
        self.renderer = Renderer(session.scene, w, h)
        self.gt = GroundTruth(self.renderer, samples=session.gt_samples, seed=session.seed)
        self.reset_methods()

    def reset_methods(self) -> None:
        s = self.session
        self.methods = {k: make_method(k, self.renderer, s.params.get(k), seed=s.seed) for k in s.methods}
        self.outputs: dict[int, dict[str, FrameOutput]] = {}
        self.psnr: dict[str, dict[int, float]] = {k: {} for k in s.methods}
        self._gt: dict[int, np.ndarray] = {}

    def set_params(self, key: str, **params: Any) -> None:
        """Change a method's parameters; its history restarts so every frame shows the new setting."""
        s = self.session
        s.params.setdefault(key, {}).update(params)
        self.reset_methods()

    @property
    def last_frame(self) -> int:
        return max(self.outputs) if self.outputs else self.session.start - 1

    def groundtruth(self, t: int) -> np.ndarray:
        if t not in self._gt:
            self._gt[t] = self.gt.render(t)
        return self._gt[t]

    def render_to(self, t: int, with_groundtruth: bool = True) -> None:
        """Render every method up to frame t (temporal methods need every frame before it)."""
        while self.last_frame < t:
            f = self.last_frame + 1
            self.outputs[f] = {k: m.render(f) for k, m in self.methods.items()}
            if with_groundtruth and (f - self.session.start) % self.session.quality_every == 0:
                ref = self.groundtruth(f)
                for k, out in self.outputs[f].items():
                    self.psnr[k][f] = metrics.psnr(ref, out.color)

    def view_names(self) -> list[str]:
        names = list(self.session.methods) + ["groundtruth"]
        for k in self.session.methods:
            if k == "amortized":
                names += [f"{k} {m}" for m in MAP_NAMES]
        return names + ["psnr"]

    def images(self, t: int, difference: bool = False) -> dict[str, tuple[np.ndarray | None, str]]:
        """name -> (image or None while computing, label) for frame t."""
        from workbench.gui.views import colormap_rgb, eval_map_rgb

        outs = self.outputs.get(t, {})
        ref = self._gt.get(t)
        res: dict[str, tuple[np.ndarray | None, str]] = {}
        for k in self.session.methods:
            o = outs.get(k)
            if o is None:
                res[k] = (None, k)
                continue
            img = o.color if not difference or ref is None else np.clip(0.5 + 4 * (o.color - ref), 0, 1)
            res[k] = (img, f"{k}  {o.ms_total:.0f} ms  {float(o.evals.mean()):.2f} evals/px")
            for name in MAP_NAMES:
                if name in o.maps:
                    m = o.maps[name]
                    if name == "eval":
                        rgb = eval_map_rgb(m)
                    elif name == "N":
                        rgb = colormap_rgb(m, 0, 255)
                    elif name == "fail":
                        rgb = colormap_rgb(m.astype(np.float32), 0, 15, "magma")
                    else:
                        rgb = colormap_rgb(m, 0, 1, "plasma")
                    res[f"{k} {name}"] = (rgb, f"{k} {name}  [{float(m.min()):.3g}, {float(m.max()):.3g}]")
        res["groundtruth"] = (ref, f"ground truth ({self.session.gt_samples} spp)" + (" / difference x4" if difference else ""))
        res["psnr"] = (self.psnr_plot(t), "PSNR per frame (dB)")
        return res

    def psnr_plot(self, t: int) -> np.ndarray:
        """The live PSNR plot as an image the size of one view, with a marker at frame t."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        w, h = self.session.size
        fig = plt.figure(figsize=(w / 100, h / 100), dpi=100)
        ax = fig.add_axes((0.14, 0.16, 0.82, 0.78))
        for k, series in self.psnr.items():
            if series:
                xs = sorted(series)
                ax.plot(xs, [series[x] for x in xs], marker=".", label=k, lw=1)
        ax.axvline(t, color="red", lw=1)
        ax.tick_params(labelsize=6)
        if any(self.psnr.values()):
            ax.legend(fontsize=5, loc="lower right")
        ax.grid(alpha=0.3)
        fig.canvas.draw()
        img = np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(np.float32) / 255.0
        plt.close(fig)
        return img[:h, :w]
