"""User methods: `Method` subclasses from a Python file or an installed package's entry point.

Three ways in, all ending in `workbench.engine.methods.METHODS` beside the built-in methods:

- `--plugin FILE.py` on every `workbench` command (repeatable);
- `plugins = ["my_method.py"]` in a session's `[session]` table (relative to the session file);
- an installed distribution's entry point in the group `amortized_workbench.methods`, naming a
  `Method` subclass or a module (``my_method = "my_package.taa_wide:TaaWide"``); these are
  loaded the first time a key is not found (and by every `workbench` command).

A file plugin's module holds one or more concrete `Method` subclasses, each with its own `key`
(lower case letters, digits and `_`, not a built-in's, not `ssN`). A loaded class is checked
(`key`, `PARAMS`, `MAPS`, `TEMPORAL`) and its `render` is wrapped so that what it returns is
checked every frame: the colour (H, W, 3) and evaluations (H, W), finite; every map (H, W) and
named in `MAPS`. Whatever goes wrong (the file is missing, raises on import, defines no method,
sets no key, returns the wrong outputs or raises while rendering) is a `WorkbenchError` naming the
plugin: one line, exit code 2 from the command line.

The files a session's methods come from travel with it (`Session.plugins`): in the session files
the GUI saves and records from, in recordings' metadata (replays load them), to the GUI's render
processes and to Dask workers.
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import math
import re
import sys
import traceback
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.errors import WorkbenchError

ENTRY_POINT_GROUP = "amortized_workbench.methods"
KEY_RE = re.compile(r"[a-z][a-z0-9_]{0,31}")
RESERVED = {"groundtruth", "stratified", "psnr", "flip"}  # GUI view and report names

FILES: dict[Path, list[str]] = {}  # resolved plugin file -> the keys it registered
SOURCES: dict[str, str] = {}  # plugin method key -> where it came from (file path or entry point)
_ENTRY_POINTS_DONE = False
MISSING: list[Path] = []  # plugin files a recording names that are not there (replays)


def _first_line(exc: BaseException) -> str:
    text = (exc.msg if isinstance(exc, SyntaxError) and exc.msg else str(exc)).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def _where_in(exc: BaseException, path: str | None) -> str:
    """' (line N)' of the deepest traceback frame in the plugin's file, if any."""
    if isinstance(exc, SyntaxError) and exc.lineno and (path is None or exc.filename == path):
        return f" (line {exc.lineno})"
    frames = traceback.extract_tb(exc.__traceback__)
    if path is not None:
        frames = [f for f in frames if f.filename == path]
        return f" (line {frames[-1].lineno})" if frames else ""
    frames = [f for f in frames if "importlib" not in f.filename and not f.filename.startswith("<frozen")]
    return f" ({Path(frames[-1].filename).name}:{frames[-1].lineno})" if frames else ""


def builtin_keys() -> set[str]:
    from workbench.engine.methods.registry import METHODS

    return {k for k in METHODS if k not in SOURCES}


# {{{ checking a class and, every frame, its outputs


def check_class(cls: Any, where: str) -> str:
    """The key of a plugin's Method subclass, after checking what the workbench reads of it."""
    from workbench.engine.methods.base import Method, Param

    name = getattr(cls, "__name__", repr(cls))
    if not (isinstance(cls, type) and issubclass(cls, Method)):
        raise WorkbenchError(f"'{name}' is not a subclass of workbench.engine.methods.Method", file=where)
    if inspect.isabstract(cls):
        missing = ", ".join(sorted(cls.__abstractmethods__))
        raise WorkbenchError(f"class {name} does not implement {missing}", file=where)
    key = cls.__dict__.get("key", getattr(cls, "key", None))
    inherited = "key" not in cls.__dict__ and key in builtin_keys()
    if key is None or inherited:
        raise WorkbenchError(f"class {name} sets no key of its own (add e.g. key = \"{name.lower()}\""
                             + (f"; it inherits '{key}'" if inherited else "") + ")", file=where)
    if not isinstance(key, str) or not KEY_RE.fullmatch(key) or re.fullmatch(r"ss\d+", key) or key in RESERVED:
        raise WorkbenchError(f"class {name}: key {key!r} must be 1-32 lower-case letters, digits or _, start with "
                             f"a letter, and not be ssN or one of {', '.join(sorted(RESERVED))}", file=where)
    if key in builtin_keys():
        raise WorkbenchError(f"class {name}: key '{key}' is a built-in method's", file=where)
    params = cls.PARAMS
    if not isinstance(params, dict) or not all(isinstance(k, str) and isinstance(v, Param) for k, v in params.items()):
        raise WorkbenchError(f"class {name}: PARAMS must be a dict of name -> workbench.engine.methods.Param",
                             file=where)
    try:
        cls.check_params({})
    except WorkbenchError as exc:
        raise WorkbenchError(f"class {name}: a PARAMS default is refused by its own range ({exc})", file=where) \
            from None
    maps = cls.MAPS
    if not isinstance(maps, (tuple, list)) or not all(isinstance(m, str) and m and " " not in m for m in maps):
        raise WorkbenchError(f"class {name}: MAPS must be a tuple of map names (no spaces)", file=where)
    if not isinstance(cls.TEMPORAL, bool):
        raise WorkbenchError(f"class {name}: TEMPORAL must be True or False", file=where)
    return key


def _bad(obj: Any, shape: tuple[int, ...]) -> str | None:
    if not isinstance(obj, np.ndarray):
        return f"is a {type(obj).__name__}, not a NumPy array"
    if obj.shape != shape:
        return f"has shape {obj.shape}, expected {shape}"
    if not np.issubdtype(obj.dtype, np.number) or np.issubdtype(obj.dtype, np.complexfloating):
        return f"has dtype {obj.dtype}, expected real numbers"
    if not np.isfinite(obj).all():
        return "holds NaN or infinite values"
    return None


def check_output(method: Any, t: int, out: Any) -> None:
    """What a plugin method's render(t) returned: the FrameOutput the workbench reads."""
    from workbench.engine.methods.base import FrameOutput

    where = SOURCES.get(method.key, type(method).__module__)
    head = f"method '{method.key}' frame {t}:"
    h, w = method.r.height, method.r.width
    if not isinstance(out, FrameOutput):
        raise WorkbenchError(f"{head} render() returned {type(out).__name__}, not a FrameOutput", file=where)
    problems = [("colour", _bad(out.color, (h, w, 3))), ("evals", _bad(out.evals, (h, w)))]
    if not isinstance(out.maps, dict):
        problems.append(("maps", f"is a {type(out.maps).__name__}, not a dict of name -> array"))
    else:
        for name, m in out.maps.items():
            if name not in method.MAPS:
                problems.append((f"map '{name}'", f"is not in the class's MAPS {tuple(method.MAPS)}"))
            else:
                problems.append((f"map '{name}'", _bad(m, (h, w))))
    rpp = out.rays_per_pixel
    if isinstance(rpp, bool) or not isinstance(rpp, (int, float, np.number)) or not math.isfinite(float(rpp)):
        problems.append(("rays_per_pixel", f"must be a finite number, got {rpp!r}"))
    for what, why in problems:
        if why:
            raise WorkbenchError(f"{head} {what} {why}", file=where)


def _guard_render(cls: type) -> None:
    """Wrap the class's render(t): exceptions and wrong outputs become one-line errors naming it."""
    inner = cls.render
    if getattr(inner, "_workbench_checked", False):
        return

    def render(self, t: int):
        try:
            out = inner(self, t)
        except WorkbenchError:
            raise
        except Exception as exc:
            if type(exc).__module__ == "workbench.gpu.guard":  # --debug's NaN/Inf report: exit 3 as for any method
                raise
            where = SOURCES.get(self.key, type(self).__module__)
            path = where if where.endswith(".py") else None
            raise WorkbenchError(f"method '{self.key}' frame {t} raised {_first_line(exc)}{_where_in(exc, path)}",
                                 file=where) from None
        check_output(self, t, out)
        return out

    render._workbench_checked = True  # type: ignore[attr-defined]
    cls.render = render


def _register(cls: type, where: str) -> str:
    from workbench.engine.methods.registry import METHODS

    key = check_class(cls, where)
    other = METHODS.get(key)
    if other is not None and other is not cls:
        raise WorkbenchError(f"class {cls.__name__}: key '{key}' is already defined by {SOURCES.get(key, '?')}",
                             file=where)
    _guard_render(cls)
    METHODS[key] = cls
    SOURCES[key] = where
    return key


def _classes_of(module: Any) -> list[type]:
    """The concrete Method subclasses a module defines (abstract helpers without a key are skipped)."""
    from workbench.engine.methods.base import Method

    out = []
    for v in vars(module).values():
        if isinstance(v, type) and issubclass(v, Method) and v.__module__ == module.__name__:
            if inspect.isabstract(v) and "key" not in v.__dict__:
                continue
            out.append(v)
    return out


# }}}

# {{{ loading


def load_file(path: str | Path, file: object = None, field: str | None = "--plugin") -> list[str]:
    """Import a plugin file once and register its methods: their keys. A missing file is an error
    naming `file`/`field` (the session or option that named it); anything wrong inside it, an
    error naming the plugin file."""
    p = Path(path).expanduser()
    try:
        rp = p.resolve()
    except OSError:
        rp = p.absolute()
    if rp in FILES:
        return list(FILES[rp])
    if not rp.is_file():
        raise WorkbenchError(f"plugin file '{p}' not found", file=file, field=field)
    if rp.suffix != ".py":
        raise WorkbenchError(f"plugin file '{p}' is not a Python file (.py)", file=file, field=field)
    where = str(rp)
    name = f"workbench_plugin_{re.sub(r'[^0-9a-zA-Z_]', '_', rp.stem)}_{hashlib.sha256(where.encode()).hexdigest()[:8]}"
    spec = importlib.util.spec_from_file_location(name, rp)
    if spec is None or spec.loader is None:
        raise WorkbenchError("cannot be imported as a Python module", file=where)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except (Exception, SystemExit) as exc:
        sys.modules.pop(name, None)
        raise WorkbenchError(f"import failed: {_first_line(exc)}{_where_in(exc, where)}", file=where) from None
    classes = _classes_of(module)
    if not classes:
        sys.modules.pop(name, None)
        raise WorkbenchError("defines no subclass of workbench.engine.methods.Method", file=where)
    keys = [_register(c, where) for c in classes]
    FILES[rp] = keys
    return keys


def load_files(paths: list[str | Path] | None, file: object = None, field: str | None = "--plugin") -> list[Path]:
    """Load every file; their resolved paths (for Session.plugins)."""
    out = []
    for p in paths or []:
        load_file(p, file=file, field=field)
        out.append(Path(p).expanduser().resolve())
    return out


_EP_CACHE: tuple[tuple[str, ...], list[Any]] | None = None


def entry_points() -> list[Any]:
    """The installed entry points of the group (looked up again only when sys.path changes)."""
    global _EP_CACHE
    from importlib.metadata import entry_points as eps

    key = tuple(sys.path)
    if _EP_CACHE is None or _EP_CACHE[0] != key:
        _EP_CACHE = (key, list(eps(group=ENTRY_POINT_GROUP)))
    return _EP_CACHE[1]


def load_entry_points() -> list[str]:
    """Register the methods of every installed entry point (once per process): the keys it added."""
    global _ENTRY_POINTS_DONE
    if _ENTRY_POINTS_DONE:
        return []
    _ENTRY_POINTS_DONE = True
    found = entry_points()
    keys: list[str] = []
    for ep in found:
        dist = getattr(getattr(ep, "dist", None), "name", None)
        where = f"plugin entry point '{ep.name} = {ep.value}'" + (f" of '{dist}'" if dist else "")
        try:
            obj = ep.load()
        except (Exception, SystemExit) as exc:
            _ENTRY_POINTS_DONE = False  # the next command or lookup reports it again
            raise WorkbenchError(f"import failed: {_first_line(exc)}{_where_in(exc, None)}", file=where) from None
        if inspect.ismodule(obj):
            classes = _classes_of(obj)
            if not classes:
                raise WorkbenchError("names a module with no subclass of workbench.engine.methods.Method", file=where)
        else:
            classes = [obj]
        for c in classes:
            k = _register(c, where)
            keys.append(k)
    return keys


def load_session_plugins(session: Any) -> None:
    """The plugin files a session names (a child process rebuilding a session: GUI, Dask worker)."""
    load_files(list(getattr(session, "plugins", None) or []), file=getattr(session, "source", None),
               field="session.plugins")
    if entry_points():
        load_entry_points()


def missing_hint() -> str:
    """For an unknown method's error: the plugin files a replayed recording names that are gone."""
    if not MISSING:
        return ""
    return f"; the recording's plugin file '{MISSING[0]}' is not there (give it with --plugin)"


def relative(paths: list[Path], base: Path) -> list[str]:
    """Plugin paths as a session file stores them: relative to its folder where they can be."""
    import os

    out = []
    for p in paths:
        try:
            out.append(Path(os.path.relpath(Path(p).resolve(), base.resolve())).as_posix())
        except ValueError:  # another drive (Windows)
            out.append(Path(p).resolve().as_posix())
    return out


def attach(session: Any, paths: list[Path]) -> None:
    """Add plugin files (e.g. from --plugin) to a session, so they travel with it."""
    for p in paths:
        p = Path(p).resolve()
        if p not in session.plugins:
            session.plugins.append(p)


def unload_all() -> None:
    """Forget every plugin method (tests; a process normally keeps them)."""
    global _ENTRY_POINTS_DONE
    from workbench.engine.methods.registry import METHODS

    for key in list(SOURCES):
        METHODS.pop(key, None)
    SOURCES.clear()
    FILES.clear()
    MISSING.clear()
    for name in [n for n in sys.modules if n.startswith("workbench_plugin_")]:
        del sys.modules[name]
    _ENTRY_POINTS_DONE = False


# }}}
