"""The workbench's model: one session's methods, their outputs frame by frame, and the ground truth.

Knows nothing of VTK or Qt: views ask it for images and labels by name, controls call its setters.
Frames come from a source (workbench/gui/sources.py: this process, render processes, or a
recording); methods are driven only through the Method interface, and a method's extra maps
(`Method.MAPS`) appear under "<method> <map>" names. The session's stratified methods share one
view, "stratified", whose n is chosen in the UI.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

from workbench.analysis import metrics
from workbench.engine.loop import quality_frames
from workbench.engine.methods import FrameOutput, method_class
from workbench.engine.session import Session

MAP_VIEWS = ("eval", "N", "alpha", "fail")  # the maps shown as views, for methods that output them
MAP_RANGES = {"eval": (1, 5), "N": (0, 255), "alpha": (0, 1), "fail": (0, 15)}
MAP_COLORMAPS = {"N": "viridis", "alpha": "plasma", "fail": "magma"}
STRATIFIED = "stratified"


def _is_ss(key: str) -> bool:
    return re.fullmatch(r"ss\d+", key) is not None


def method_slots(methods: list[str]) -> list[str]:
    """The session's methods as views: every ssN folded into one "stratified" view where the first was."""
    slots: list[str] = []
    for k in methods:
        k = STRATIFIED if _is_ss(k) else k
        if k not in slots:
            slots.append(k)
    return slots


def method_maps(key: str) -> list[str]:
    """The maps of a method shown as views: the known ones (MAP_VIEWS), then a user method's own MAPS."""
    from workbench.engine.plugins import SOURCES

    maps = method_class(key)[0].MAPS
    return [m for m in MAP_VIEWS if m in maps] + ([m for m in maps if m not in MAP_VIEWS] if key in SOURCES else [])


def map_style(key: str, name: str) -> tuple[float, float, str]:
    """(lo, hi, colour map) of a map view; a user method's own maps: its MAP_RANGES, else [0, 1], viridis."""
    if name in MAP_RANGES:
        return (*MAP_RANGES[name], "eval" if name == "eval" else MAP_COLORMAPS[name])
    lo, hi = getattr(method_class(key)[0], "MAP_RANGES", {}).get(name, (0.0, 1.0))
    return float(lo), float(hi), "viridis"


def view_names(methods: list[str]) -> list[str]:
    names = method_slots(methods) + ["groundtruth"]
    for k in methods:
        if not _is_ss(k):
            names += [f"{k} {m}" for m in method_maps(k)]
    return names + ["psnr"]


def memory_label(o: FrameOutput) -> str:
    """The method's memory per pixel: the state kept between frames and all device memory it holds."""
    if o.state_bytes is None and o.device_bytes is None:
        return ""
    npx = o.color.shape[0] * o.color.shape[1]
    f = lambda b: "?" if b is None else f"{b / npx:.0f}"  # noqa: E731
    return f"  {f(o.state_bytes)} B/px state, {f(o.device_bytes)} device"


class WorkbenchModel:
    def __init__(self, session: Session, source: Any = None, stratified_choices: list[int] | None = None) -> None:
        from workbench.gui.sources import LocalSource

        self.session = session
        self.gt_frames = quality_frames(session)  # measured: PSNR points on these frames, as `workbench run`
        self.measured = set(self.gt_frames)
        self.source = source if source is not None else LocalSource(session, self.gt_frames)
        ss = [int(k[2:]) for k in session.methods if _is_ss(k)]
        self.stratified_choices = stratified_choices or ([2, 3, 4, *ss] if ss else [])
        self.stratified_choices = sorted(set(self.stratified_choices))
        self.stratified_n = max(ss) if ss else None
        self.gen: dict[str, int] = {}
        self.outputs: dict[str, dict[int, FrameOutput]] = {}
        self.gt: dict[int, np.ndarray] = {}
        self.psnr: dict[str, dict[int, float]] = {}
        self.errors: list[str] = []
        self._wanted: set[int] = set()
        self.target = session.start
        for k in self.keys:
            self._start(k)

    # {{{ methods and parameters

    @property
    def keys(self) -> list[str]:
        """The method keys shown, in view order."""
        return [f"ss{self.stratified_n}" if s == STRATIFIED else s for s in method_slots(self.session.methods)]

    def key_of(self, view: str) -> str:
        return f"ss{self.stratified_n}" if view == STRATIFIED else view

    def _start(self, key: str) -> None:
        self.gen[key] = self.gen.get(key, 0) + 1
        self.outputs[key] = {}
        self.psnr[key] = {}
        self.source.set_method(key, self.session.params.get(key, {}), self.gen[key])
        self.source.request(self.target)

    def params(self, key: str) -> dict[str, Any]:
        cls, fixed = method_class(key)
        p = cls.check_params({k: v for k, v in self.session.params.get(key, {}).items()})
        return {k: v for k, v in p.items() if k not in fixed}

    def set_params(self, key: str, **params: Any) -> None:
        """Change a method's parameters (checked like a session's); its history restarts so every
        frame shows the new setting, and the session remembers them (File > Save session)."""
        cls, _ = method_class(key)
        merged = dict(self.session.params.get(key, {}))
        merged.update(params)
        cls.check_params(merged)
        self.session.params[key] = merged
        self._start(key)

    def set_stratified(self, n: int) -> None:
        """Show ssN for this n in the stratified view (replaces the previous n)."""
        if n == self.stratified_n or self.stratified_n is None:
            return
        if n not in self.stratified_choices:
            raise ValueError(f"stratified n must be one of {self.stratified_choices}")
        old = f"ss{self.stratified_n}"
        self.source.drop_method(old)
        self.outputs.pop(old, None)
        self.psnr.pop(old, None)
        self.stratified_n = n
        self._start(f"ss{n}")

    def reset(self) -> None:
        """Every method starts over (history, outputs and plot); ground truth is kept."""
        for k in self.keys:
            self._start(k)

    # }}}

    # {{{ frames

    def request(self, t: int) -> None:
        self.target = max(self.target, t)
        self.source.request(self.target)

    def poll(self) -> bool:
        """Take what the source has finished; True if anything new arrived."""
        msgs = self.source.poll()
        for msg in msgs:
            if msg[0] == "frame":
                _, gen, key, t, out = msg
                if self.gen.get(key) != gen:
                    continue  # rendered with parameters that have since changed
                self.outputs[key][t] = out
                if t in self.gt and t in self.measured:
                    self.psnr[key][t] = metrics.psnr(self.gt[t], out.color)
            elif msg[0] == "gt":
                _, t, img = msg
                self.gt[t] = img
                for key in self.keys:
                    if t in self.measured and t in self.outputs.get(key, {}):
                        self.psnr[key][t] = metrics.psnr(img, self.outputs[key][t].color)
            elif msg[0] == "error":
                self.errors.append(msg[1])
        return bool(msgs)

    def ready(self, t: int) -> bool:
        return all(t in self.outputs.get(k, {}) for k in self.keys)

    def render_to(self, t: int, with_groundtruth: bool = True) -> None:
        """Synchronously (a LocalSource): every method up to t, and the ground truth of the
        quality frames up to t."""
        self.source.with_groundtruth = with_groundtruth
        self.request(t)
        self.poll()
        if self.errors:
            raise RuntimeError(self.errors[-1])

    def want_groundtruth(self, t: int) -> None:
        if t not in self.gt and t not in self._wanted and hasattr(self.source, "want_groundtruth"):
            self._wanted.add(t)
            self.source.want_groundtruth(t)

    def groundtruth(self, t: int) -> np.ndarray:
        if t not in self.gt:
            self.gt[t] = self.source.groundtruth(t)
        return self.gt[t]

    @property
    def last(self) -> int:
        return self.session.start + self.session.frames - 1

    def close(self) -> None:
        self.source.close()

    # }}}

    # {{{ what the views show

    def view_names(self) -> list[str]:
        return view_names(self.session.methods)

    def flip_view(self, key: str, t: int) -> tuple[np.ndarray, float] | None:
        """The ꟻLIP error map of a method's frame against its ground truth, in ꟻLIP's magma colours,
        and its mean (None while either is missing); computed once per frame and setting."""
        from workbench.analysis.flip import flip_map, flip_rgb

        o, ref = self.outputs.get(key, {}).get(t), self.gt.get(t)
        if o is None or ref is None:
            return None
        cache = self.__dict__.setdefault("_flip_cache", {})
        k = (key, self.gen.get(key), t)
        if k not in cache:
            err, mean = flip_map(ref, o.color)
            cache[k] = (flip_rgb(err), mean)
        return cache[k]

    def images(self, t: int, difference: bool = False, flip: bool = False) -> dict[str, tuple[np.ndarray | None, str]]:
        """name -> (image or None while computing, label) for frame t. `difference`: each method as
        0.5 + 4 × (method − ground truth); `flip` (instead): its ꟻLIP error map against the ground truth."""
        from workbench.io.colormaps import colormap_rgb, eval_map_rgb

        ref = self.gt.get(t)
        res: dict[str, tuple[np.ndarray | None, str]] = {}
        for view in method_slots(self.session.methods):
            k = self.key_of(view)
            o = self.outputs.get(k, {}).get(t)
            maps = [f"{k} {m}" for m in method_maps(k)]
            if o is None:
                res[view] = (None, k)
                for name in maps:
                    res[name] = (None, name)
                continue
            img = o.color if not difference or ref is None else np.clip(0.5 + 4 * (o.color - ref), 0, 1)
            label = f"{k}  {o.ms_total:.0f} ms  {float(o.evals.mean()):.2f} evals/px" + memory_label(o)
            fv = self.flip_view(k, t) if flip else None
            if fv is not None:
                img, label = fv[0], f"{k}  FLIP {fv[1]:.4f}  {o.ms_total:.0f} ms"
            res[view] = (img, label)
            for name in method_maps(k):
                if name in o.maps:
                    m = o.maps[name]
                    lo, hi, cmap = map_style(k, name)
                    if name == "eval":
                        rgb = eval_map_rgb(m)
                    else:
                        rgb = colormap_rgb(m.astype(np.float32), lo, hi, cmap)
                    res[f"{k} {name}"] = (rgb, f"{k} {name}  [{float(m.min()):.3g}, {float(m.max()):.3g}]")
        gt_label = f"ground truth ({self.session.gt_samples} spp)" + (
            " / FLIP error map" if flip else " / difference x4" if difference else "")
        res["groundtruth"] = (ref, gt_label if ref is not None else "ground truth")
        if ref is None and t not in self.measured and not hasattr(self.source, "want_groundtruth"):
            res["groundtruth"] = (None, f"ground truth: frame {t} not measured")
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
        for k in self.keys:
            series = self.psnr.get(k, {})
            if series:
                xs = sorted(series)
                ax.plot(xs, [series[x] for x in xs], marker=".", label=k, lw=1)
        ax.axvline(t, color="red", lw=1)
        ax.set_xlim(self.session.start - 0.5, self.last + 0.5)
        ax.tick_params(labelsize=6)
        if any(self.psnr.get(k) for k in self.keys):
            ax.legend(fontsize=5, loc="lower right")
        ax.grid(alpha=0.3)
        fig.canvas.draw()
        img = np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(np.float32) / 255.0
        plt.close(fig)
        return img[:h, :w]

    # }}}
