"""`workbench.api`: the Python API for scripts and tests, documented and kept stable.

    from workbench import api
    s = api.load("sessions/brick_pan.toml", size=(64, 48), frames=8)   # a session or a scene file
    res = api.run(s, ["amortized", "ss4"])                              # every method on the same frames
    res.psnr("amortized"), res.psnr("ss4")          # mean PSNR (dB) over the measured frames
    res.frames("amortized")                         # per-frame results: a list of plain dicts
    res.to_dataframe()                              # the same as a pandas DataFrame (pandas installed)

Stable: the names in `__all__`, their arguments and the keys of the per-frame dicts (`ROW_KEYS`)
change only with `API_VERSION`. Errors are `WorkbenchError` (one line naming the file or the
setting), as on the command line. Ground truth is cached on disk as for `workbench run`
($WORKBENCH_CACHE); a `GroundTruthStore` passed to `run` also keeps it in memory (the pytest
plugin shares one between tests).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import statistics
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.errors import WorkbenchError

API_VERSION = 1
SETTINGS = ("size", "frames", "start", "methods", "params", "seed", "quality_every", "quality_start", "gt_samples",
            "plugins")
ROW_KEYS = ("method", "frame", "psnr", "ssim", "flicker", "ms", "wall_ms", "evals_mean", "evals_max",
            "rays_per_pixel", "extra_evals", "error_region")

__all__ = ["API_VERSION", "ROW_KEYS", "SETTINGS", "GroundTruthStore", "Result", "WorkbenchError", "configure",
           "from_scene", "load", "load_plugin", "methods", "run"]


# {{{ sessions


def load(path: str | Path, **settings: Any) -> Any:
    """A session file (or a scene file, run with the default settings), with `settings` over it
    (`SETTINGS`: size=(w, h), frames, start, methods, params={"taa": {"gamma": 2}}, seed,
    quality_every, quality_start, gt_samples, plugins=[files]); each checked as in a session file."""
    from workbench.engine import session as sessions
    p = Path(path)
    if not p.is_file():
        raise WorkbenchError("session or scene file not found", file=p)
    return configure(sessions.load(p), **settings)


def from_scene(scene: Any, **settings: Any) -> Any:
    """A session of a scene: a `Scene`, a scene file, or a scene as a dict (as its TOML would be)."""
    from workbench.core.scene import Scene
    from workbench.engine.session import Session

    if isinstance(scene, dict):
        scene = Scene.from_dict(copy.deepcopy(scene))
    elif isinstance(scene, (str, Path)):
        scene = Scene.load(Path(scene))
    elif not isinstance(scene, Scene):
        raise WorkbenchError(f"must be a Scene, a scene file or a dict, got {type(scene).__name__}", field="scene")
    return configure(Session(scene=scene, source=getattr(scene, "source", None)), **settings)


def configure(session: Any, **settings: Any) -> Any:
    """A copy of the session with `settings` over it (the session given is not changed)."""
    from workbench.core.schema import check_size
    from workbench.engine import plugins
    from workbench.engine import session as sessions

    s = dataclasses.replace(session, methods=list(session.methods), plugins=list(session.plugins),
                            params={k: dict(v) for k, v in session.params.items()})
    for name, value in settings.items():
        if name not in SETTINGS:
            raise WorkbenchError(f"unknown setting (known: {', '.join(SETTINGS)})", field=name)
        if name == "size":
            if not (isinstance(value, (tuple, list)) and len(value) == 2
                    and all(isinstance(v, int) and not isinstance(v, bool) for v in value)):
                raise WorkbenchError(f"must be (width, height), two integers, got {value!r}", field="size")
            check_size(int(value[0]), int(value[1]), field="size")
            s.size = (int(value[0]), int(value[1]))
        elif name == "methods":
            s.methods = _keys(value)
        elif name == "params":
            if not isinstance(value, dict) or not all(isinstance(v, dict) for v in value.values()):
                raise WorkbenchError("must be a dict of method key -> {parameter: value}", field="params")
            for k, v in value.items():
                s.params.setdefault(k, {}).update(v)
        elif name == "plugins":
            if isinstance(value, (str, Path)):
                value = [value]
            plugins.attach(s, plugins.load_files(list(value), field="plugins"))
        elif name == "quality_start" and value is None:
            s.quality_start = None
        else:
            setattr(s, name, sessions.check_setting(name, value, field=name))
    sessions.check_methods(s.methods, s.params, None, "methods")
    return s


def _keys(methods: str | Iterable[str]) -> list[str]:
    if isinstance(methods, str):
        methods = methods.split(",")
    try:
        keys = [m.strip() for m in methods]
    except (TypeError, AttributeError):
        raise WorkbenchError("must be method keys: a list of names or 'a,b,c'", field="methods") from None
    return [k for k in keys if k]


def load_plugin(path: str | Path) -> list[str]:
    """Register the user methods of a Python file (as --plugin does): their keys."""
    from workbench.engine import plugins
    return plugins.load_file(path, field="plugin")


def methods() -> list[str]:
    """Every method key there is: built-in, plugins loaded and installed ones, and ss1..ss16."""
    from workbench.engine import plugins
    from workbench.engine.methods import METHODS

    if plugins.entry_points():
        plugins.load_entry_points()
    return list(METHODS) + [f"ss{n}" for n in range(1, 17)]


# }}}

# {{{ ground truth kept between runs


class GroundTruthStore:
    """Ground-truth frames in memory, by the disk cache's name (scene, code, frame, size, samples,
    seed): runs of the same session share them. `hits` / `computed` count frames reused / made."""

    def __init__(self) -> None:
        self.frames: dict[str, np.ndarray] = {}
        self.hits = 0
        self.computed = 0

    def __len__(self) -> int:
        return len(self.frames)


# }}}

# {{{ running


def run(session: Any, methods: str | Iterable[str] | None = None, *, renderer: Any = None,
        ground_truth: GroundTruthStore | None = None, progress: bool = False, **settings: Any) -> Result:
    """Render the session's methods (or `methods`) on the same frames and measure them against
    ground truth, as `workbench run` does. `session` is a Session or a session/scene file;
    `settings` as for `load`. `renderer` reuses a Renderer of the same scene and size (the
    default OpenCL device otherwise)."""
    from workbench.engine import loop as runner
    from workbench.engine.groundtruth import GroundTruth
    from workbench.engine.render import Renderer

    s = load(session) if isinstance(session, (str, Path)) else session
    if methods is not None:
        settings["methods"] = methods
    s = configure(s, **settings)
    w, h = s.size
    if renderer is None:
        renderer = Renderer(s.scene, w, h)
    elif renderer.scene.digest() != s.scene.digest() or (renderer.width, renderer.height) != (w, h):
        raise WorkbenchError(f"renderer is of another scene or size ({renderer.width}x{renderer.height}, "
                             f"the session {w}x{h})", field="renderer")
    given: dict[int, np.ndarray] = {}
    on_gt = None
    if ground_truth is not None:
        gt = GroundTruth(renderer, samples=s.gt_samples, seed=s.seed)
        name = lambda t: gt.path(t).name  # noqa: E731
        for t in s.frame_range:
            if name(t) in ground_truth.frames:
                given[t] = ground_truth.frames[name(t)]

        def on_gt(t: int, img: np.ndarray) -> None:
            ground_truth.frames[name(t)] = img
            ground_truth.computed += 1

    measured = set(runner.quality_frames(s))
    if ground_truth is not None:
        ground_truth.hits += len(measured & set(given))
    raw = runner.run(s, progress=progress, renderer=renderer, sinks=[runner.Sink(groundtruth=on_gt)],
                     ground_truth=given or None)
    return Result(raw)


def _finite(v: Any) -> Any:
    return None if v is None or (isinstance(v, float) and not math.isfinite(v)) else v


class Result:
    """One run's results. `rows` are plain dicts (`ROW_KEYS`, a row per method and frame;
    psnr, ssim and flicker are None on frames not measured); `raw` is workbench.engine.results.RunResult."""

    def __init__(self, raw: Any) -> None:
        self.raw = raw
        self.session = raw.session
        self.device: str = raw.device
        self.methods: list[str] = list(raw.labels)
        self.quality_frames: list[int] = list(raw.quality_frames)
        self.rows: list[dict[str, Any]] = [
            {k: _finite(getattr(r, k)) for k in ROW_KEYS} for r in raw.rows]

    def __repr__(self) -> str:
        q = ", ".join(f"{m} {self.psnr(m):.2f} dB" for m in self.methods)
        w, h = self.session.size
        return f"<workbench.api.Result {w}x{h}, {self.session.frames} frames: {q}>"

    def _method(self, method: str) -> str:
        if method not in self.methods:
            raise WorkbenchError(f"'{method}' was not run (ran: {', '.join(self.methods)})", field="method")
        return method

    def frames(self, method: str) -> list[dict[str, Any]]:
        """The method's rows, frame by frame."""
        m = self._method(method)
        return [r for r in self.rows if r["method"] == m]

    def _mean(self, method: str, key: str, frame: int | None) -> float | None:
        rows = self.frames(method)
        if frame is not None:
            hit = [r[key] for r in rows if r["frame"] == frame]
            if not hit:
                raise WorkbenchError(f"frame {frame} was not rendered", field="frame")
            return hit[0]
        v = [r[key] for r in rows if r[key] is not None]
        return float(statistics.fmean(v)) if v else None

    def psnr(self, method: str, frame: int | None = None) -> float:
        """Mean PSNR (dB) over the measured frames (or at one measured frame)."""
        v = self._mean(method, "psnr", frame)
        if v is None:
            raise WorkbenchError(f"no PSNR for '{method}'" + (f" at frame {frame} (not measured)" if frame is not None
                                                             else ""), field="method")
        return v

    def ssim(self, method: str, frame: int | None = None) -> float | None:
        return self._mean(method, "ssim", frame)

    def flicker(self, method: str) -> float | None:
        return self._mean(method, "flicker", None)

    def ms(self, method: str) -> float:
        """Median device milliseconds per frame."""
        return float(statistics.median(r["ms"] for r in self.frames(method)))

    def evals(self, method: str) -> float:
        """Mean shader evaluations per pixel."""
        return float(statistics.fmean(r["evals_mean"] for r in self.frames(method)))

    def image(self, method: str) -> np.ndarray:
        """The colour (H, W, 3) of the last measured frame (or "groundtruth")."""
        if method != "groundtruth":
            self._method(method)
        return self.raw.showcase[method]

    def summary(self) -> dict[str, Any]:
        """What summary.json holds (per method: psnr_mean, ms_per_frame, state_bytes, ...)."""
        return self.raw.summary()

    def write(self, out: str | Path) -> dict[str, Any]:
        """The reports of `workbench run` (summary.json, frames.csv, the PNGs) into a folder."""
        from workbench.io import report
        return report.write_all(self.raw, Path(out))

    def to_dataframe(self) -> Any:
        """The rows as a pandas DataFrame (needs pandas)."""
        try:
            import pandas as pd
        except ImportError:
            raise WorkbenchError("needs pandas (pip install pandas); Result.rows holds the same rows as dicts",
                                 field="to_dataframe") from None
        return pd.DataFrame(self.rows, columns=list(ROW_KEYS))


# }}}
