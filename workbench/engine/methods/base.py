"""The one interface every method has: reset, render frame t, outputs, device memory.

The CLI, the GUI, the recorder and the benchmarks drive methods only through `Method`; a
method's extra maps (eval count, N, alpha, residual, fail mask) travel by name in
`FrameOutput.maps`, so views and recordings show them without knowing the method.

Memory, two figures per method: `state_bytes()`, the state carried from frame to frame (each
method states it), and `device_bytes()`, every byte of device memory the method object holds
(state and per-frame scratch alike), counted here for every method by walking its attributes.
"""

from __future__ import annotations

import math
import types
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import pyopencl as cl
import pyopencl.array as cla

from workbench.core.errors import WorkbenchError
from workbench.engine.render import Renderer


@dataclass
class FrameOutput:
    color: np.ndarray  # (H, W, 3) float32, linear [0, 1]
    evals: np.ndarray  # (H, W) shader evaluations per pixel this frame
    rays_per_pixel: float
    ms: dict[str, float]  # per pass, from OpenCL profiling events (host passes timed on the host)
    maps: dict[str, np.ndarray] = field(default_factory=dict)
    state_bytes: int | None = None  # Method.state_bytes() after this frame
    device_bytes: int | None = None  # Method.device_bytes() after this frame

    @property
    def ms_total(self) -> float:
        return float(sum(self.ms.values()))


@dataclass(frozen=True)
class Param:
    default: Any
    doc: str
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] | None = None


def _check_number(v: Any, spec: Param, file: object, field_name: str) -> int | float:
    """A numeric parameter: a finite number (an integer where the default is one) within [lo, hi].
    NaN and the infinities are refused first: every comparison with NaN is False."""
    whole = isinstance(spec.default, int)
    if isinstance(v, bool) or not isinstance(v, int if whole else (int, float)):
        what = "an integer" if whole else "a number"
        raise WorkbenchError(f"must be {what}, got {type(v).__name__}", file=file, field=field_name)
    try:
        x = float(v)
    except OverflowError:  # a JSON integer beyond float range
        x = math.inf
    if not math.isfinite(x):
        raise WorkbenchError(f"must be finite, got {v!r}" if isinstance(v, float) else "must be finite",
                             file=file, field=field_name)
    if (spec.lo is not None and v < spec.lo) or (spec.hi is not None and v > spec.hi):
        raise WorkbenchError(f"must lie in [{spec.lo}, {spec.hi}], got {v:g}", file=file, field=field_name)
    return int(v) if whole else float(v)


class Method(ABC):
    """Base of all methods. Subclasses set `key`, `PARAMS` and implement `_render`."""

    key: ClassVar[str]
    PARAMS: ClassVar[dict[str, Param]] = {}
    MAPS: ClassVar[tuple[str, ...]] = ()  # names of the maps in FrameOutput.maps (views are made for them)
    TEMPORAL: ClassVar[bool] = True  # False: a frame depends on no earlier frame (renders in any order)

    def __init__(self, renderer: Renderer, seed: int = 0, **params: Any) -> None:
        self.r = renderer
        self.seed = seed
        self.params = self.check_params(params)
        self.reset()

    @classmethod
    def check_params(cls, params: dict[str, Any], file: object = None, prefix: str = "") -> dict[str, Any]:
        out = {}
        for name in params:
            if name not in cls.PARAMS:
                known = ", ".join(sorted(cls.PARAMS)) or "none"
                raise WorkbenchError(f"unknown parameter of '{cls.key}' (known: {known})", file=file,
                                     field=f"{prefix}{name}")
        for name, spec in cls.PARAMS.items():
            v = params.get(name, spec.default)
            if spec.choices is not None:
                if v not in spec.choices:
                    raise WorkbenchError(f"must be one of {', '.join(spec.choices)}", file=file,
                                         field=f"{prefix}{name}")
            elif isinstance(spec.default, (int, float)) and not isinstance(spec.default, bool):
                v = _check_number(v, spec, file, f"{prefix}{name}")
            out[name] = v
        return out

    def reset(self) -> None:  # noqa: B027 (optional: a method with no history keeps this)
        """Forget all history (the next frame starts from scratch)."""

    def render(self, t: int) -> FrameOutput:
        self.r.take_counts()
        self.r.gpu.take_timings()
        color, evals, maps = self._render(t)
        rays, _ = self.r.take_counts()
        ms = self.r.gpu.take_timings()
        npx = self.r.width * self.r.height
        return FrameOutput(color, evals, rays / npx, ms, maps, self.state_bytes(), self.device_bytes())

    @abstractmethod
    def _render(self, t: int) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """(color (H,W,3), evals per pixel (H,W), maps) of frame t."""

    def state_bytes(self) -> int:
        """Bytes of state carried from frame to frame."""
        return 0

    def device_bytes(self) -> int:
        """Bytes of device memory this method holds: every OpenCL buffer reachable from its
        attributes (through lists, tuples, sets, dicts and plain objects), each buffer once however
        many arrays view it. The renderer's buffers (scene, frame records), shared by all methods,
        are not counted (`renderer_device_bytes`); nor are arrays a frame makes and drops."""
        return held_device_bytes(self, skip=(self.r,))

    def set_params(self, **params: Any) -> None:
        """Change parameters between frames (GUI sliders); history is kept."""
        merged = dict(self.params)
        merged.update(params)
        self.params = self.check_params(merged)

    def _rgb(self, color: Any) -> np.ndarray:
        """(H, W, 3) from a device or host colour of 4 channels (rgb + any) or 3 (packed rgb)."""
        c = color.get() if hasattr(color, "get") else color
        c = c.reshape(self.r.height, self.r.width, -1)
        return c if c.shape[-1] == 3 else np.ascontiguousarray(c[..., :3])


def held_device_bytes(root: Any, skip: tuple[Any, ...] = ()) -> int:
    """Bytes of the distinct OpenCL buffers reachable from `root`'s attributes and containers.

    A pyopencl Array counts its whole base buffer (a view or slice counts the buffer it is in,
    once); a bare cl.Buffer counts its size. Host arrays, numbers and strings are not walked;
    objects in `skip`, renderers other than `root` (shared by all methods) and the GPU context
    (whose program cache holds no arrays) are not entered."""
    from workbench.gpu.context import GpuContext

    seen: set[int] = {id(x) for x in skip}
    buffers: dict[int, int] = {}
    stack = [root]
    while stack:
        o = stack.pop()
        if id(o) in seen:
            continue
        seen.add(id(o))
        if isinstance(o, cla.Array):
            buf = o.base_data
            if buf is not None:
                buffers[buf.int_ptr] = buf.size
            continue
        if isinstance(o, cl.MemoryObjectHolder):
            buffers[o.int_ptr] = o.size
            continue
        if o is None or isinstance(o, (str, bytes, int, float, complex, np.ndarray, np.generic, type, GpuContext,
                                       types.FunctionType, types.MethodType, types.ModuleType)):
            continue
        if isinstance(o, Renderer) and o is not root:  # shared by every method of the run
            continue
        if isinstance(o, dict):
            stack.extend(o.values())
        elif isinstance(o, (list, tuple, set, frozenset)):
            stack.extend(o)
        elif hasattr(o, "__dict__"):
            stack.extend(vars(o).values())
        elif hasattr(o, "__slots__"):
            stack.extend(getattr(o, k) for k in o.__slots__ if hasattr(o, k))
    return int(sum(buffers.values()))
