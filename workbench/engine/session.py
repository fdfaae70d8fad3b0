"""Sessions: everything a run needs, in one TOML/JSON file (SPEC §9).

    [session]
    version = 1
    scene = "scenes/brick.toml"      # relative to this file
    size = [512, 384]
    frames = 60                      # frames 0..59 (or start = 10 to begin later)
    methods = ["noaa", "jittered", "ss2", "ss3", "ss4"]
    seed = 0
    quality_every = 4                # PSNR/SSIM every 4th frame (the same frames for every method)
    quality_start = 0                # first measured frame (default: start); later skips start-up
    gt_samples = 256
    plugins = ["my_method.py"]       # optional: user methods (workbench/engine/plugins.py), relative to this file

    [camera]                          # optional: replaces the scene's camera path
    ...
    [params.jittered]                 # optional per-method parameters
    alpha = 0.2

A scene file given where a session is expected runs with the defaults below.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomli_w

from workbench.core.errors import WorkbenchError
from workbench.core.scene import Scene
from workbench.core.schema import Table, check_size, read_table
from workbench.engine.methods import DEFAULT_METHODS, method_class

SESSION_VERSION = 1
# The integer settings of [session], and the command-line options over them: (lowest, highest).
# The highest frame index, start + frames, stays below 2^31 (the device's counters are 32-bit).
LIMITS: dict[str, tuple[int, int | None]] = {
    "frames": (1, 100_000), "start": (0, 1_000_000_000), "seed": (0, 2 ** 64 - 1), "quality_every": (1, None),
    "quality_start": (0, None), "gt_samples": (1, 65536),
}


def check_setting(name: str, value: object, file: object = None, field: str | None = None) -> int:
    """One integer setting (LIMITS) from a session file or the command line: a one-line error outside its range."""
    lo, hi = LIMITS[name]
    field = field or f"session.{name}"
    if isinstance(value, bool) or not isinstance(value, int):
        raise WorkbenchError(f"must be an integer, got {type(value).__name__}", file=file, field=field)
    if value < lo or (hi is not None and value > hi):
        raise WorkbenchError(f"must be at least {lo}" + ("" if hi is None else f" and at most {hi}") +
                             f", got {value if abs(value) < 10 ** 30 else f'{value:.3g}'}", file=file, field=field)
    return value


@dataclass
class Session:
    """Everything a run needs. `scene_path` and `camera` are what the file said (saved back as is)."""

    scene: Scene
    size: tuple[int, int] = (256, 192)
    start: int = 0
    frames: int = 16
    methods: list[str] = field(default_factory=lambda: list(DEFAULT_METHODS))
    params: dict[str, dict[str, Any]] = field(default_factory=dict)
    seed: int = 0
    quality_every: int = 1
    quality_start: int | None = None  # None: the first frame
    gt_samples: int = 256
    source: Any = None
    scene_path: Path | None = None  # the scene file, if the session names one
    camera: dict[str, Any] | None = None  # the [camera] override table, if any
    name: str | None = None
    description: str | None = None
    plugins: list[Path] = field(default_factory=list)  # user method files (resolved), loaded before the methods

    def to_dict(self, base: Path) -> dict[str, Any]:
        """The session as file data, with the scene path relative to `base` (the session's folder)."""
        if self.scene_path is None:
            raise WorkbenchError("a session made from a scene file alone has no scene path to save", field="scene")
        scene = Path(os.path.relpath(self.scene_path.resolve(), base.resolve())).as_posix()
        head: dict[str, Any] = {"version": SESSION_VERSION}
        if self.name:
            head["name"] = self.name
        if self.description:
            head["description"] = self.description
        head.update({"scene": scene, "size": list(self.size), "frames": self.frames, "start": self.start,
                     "methods": list(self.methods), "seed": self.seed, "quality_every": self.quality_every,
                     "gt_samples": self.gt_samples})
        if self.quality_start is not None:
            head["quality_start"] = self.quality_start
        if self.plugins:
            from workbench.engine.plugins import relative

            head["plugins"] = relative(self.plugins, base)
        out: dict[str, Any] = {"session": head}
        if self.camera is not None:
            out["camera"] = self.camera
        if self.params:
            out["params"] = {k: dict(v) for k, v in self.params.items()}
        return out

    def save(self, path: str | Path) -> None:
        """Write the session (TOML, or JSON for a .json path) atomically: temp file, then rename."""
        from workbench.core.files import write_atomic

        p = Path(path)
        data = self.to_dict(p.parent)
        text = json.dumps(data, indent=2) + "\n" if p.suffix.lower() == ".json" else tomli_w.dumps(data)
        write_atomic(p, text.encode())

    @property
    def frame_range(self) -> range:
        return range(self.start, self.start + self.frames)


def check_methods(keys: list[str], params: dict[str, dict[str, Any]], file: object, field_name: str) -> None:
    if not keys:
        raise WorkbenchError("needs at least one method", file=file, field=field_name)
    for k in keys:
        method_class(k, file=file, field=field_name)
    for k in sorted(set(keys) | set(params)):  # parameters of unlisted methods are checked too
        cls, fixed = method_class(k, file=file, field=field_name if k in keys else f"params.{k}")
        given = params.get(k, {})
        clash = sorted(set(given) & set(fixed))  # [params.ss4] n = 3 would be silently overridden
        if clash:
            raise WorkbenchError(f"is set by the method's name '{k}'", file=file, field=f"params.{k}.{clash[0]}")
        cls.check_params(given, file=file, prefix=f"params.{k}.")


def load(path: str | Path) -> Session:
    """A session file, or a scene file run with the default session settings."""
    p = Path(path)
    data = read_table(p)
    if "session" not in data:
        return Session(scene=Scene.from_dict(data, file=p, base=p.parent), source=p)
    root = Table(data, p)
    root.reject_unknown({"session", "camera", "params"})
    s = root.table("session")
    s.reject_unknown({"version", "scene", "size", "frames", "start", "methods", "seed", "quality_every",
                      "quality_start", "gt_samples", "name", "description", "plugins"})
    version = s.int("version")
    if version != SESSION_VERSION:
        raise WorkbenchError(f"unsupported session version {version} (this workbench reads {SESSION_VERSION})",
                             file=p, field="session.version")
    plugin_files = _plugins(data["session"].get("plugins", []), p)  # before the methods: they may name them
    scene_path = Path(s.str("scene"))
    if not scene_path.is_absolute():
        scene_path = p.parent / scene_path
    if not scene_path.exists():
        raise WorkbenchError(f"scene file '{scene_path}' not found", file=p, field="session.scene")
    scene = Scene.load(scene_path)
    cam = root.table("camera", default=None)
    if cam is not None:
        scene = scene.with_camera(cam)
    size_v = s.vec("size", 2, default=[256, 192])
    if any(v != int(v) for v in size_v):
        raise WorkbenchError("must be two integers", file=p, field="session.size")
    size = (int(size_v[0]), int(size_v[1]))
    check_size(*size, file=p, field="session.size")
    methods = data["session"].get("methods", list(DEFAULT_METHODS))
    if not isinstance(methods, list) or not all(isinstance(m, str) for m in methods):
        raise WorkbenchError("must be a list of method names", file=p, field="session.methods")
    params_t = root.table("params", default={})
    params: dict[str, dict[str, Any]] = {}
    for k, v in params_t.data.items():
        if not isinstance(v, dict):
            raise WorkbenchError("must be a table", file=p, field=f"params.{k}")
        params[k] = dict(v)
    check_methods(methods, params, p, "session.methods")

    def setting(name: str, default: int | None) -> int:
        return check_setting(name, s.data.get(name, default), file=p)

    return Session(
        scene=scene,
        size=size,
        start=setting("start", 0),
        frames=setting("frames", 16),
        methods=methods,
        params=params,
        seed=setting("seed", 0),
        quality_every=setting("quality_every", 1),
        quality_start=setting("quality_start", None) if s.has("quality_start") else None,
        gt_samples=setting("gt_samples", 256),
        source=p,
        scene_path=scene_path,
        camera=dict(cam.data) if cam is not None else None,
        name=s.str("name", default=None) if s.has("name") else None,
        description=s.str("description", default=None) if s.has("description") else None,
        plugins=plugin_files,
    )


def _plugins(value: object, p: Path) -> list[Path]:
    """[session] plugins: user method files, relative to the session file, loaded now."""
    from workbench.engine import plugins
    if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
        raise WorkbenchError("must be a list of Python file paths", file=p, field="session.plugins")
    paths = [Path(v) if Path(v).is_absolute() else p.parent / v for v in value]
    return plugins.load_files(paths, file=p, field="session.plugins")
