"""The OpenCL devices, for the layers above the engine (the CLI, the pytest plugin, scripts):
which devices there are, which one a run uses, the kernel guard, and an OpenCL failure as one
line. Only the engine imports workbench.gpu; everything above comes through here."""

from __future__ import annotations

import sys

from workbench.gpu import guard
from workbench.gpu.context import (
    ENV,
    LOCAL_1D,
    SHADER_DIR,
    GpuError,
    choose_lanes,
    default_context,
    default_device,
    devices,
    use_device,
)
from workbench.gpu.context import _pick as pick
from workbench.gpu.guard import NonFiniteOutput

__all__ = ["ENV", "LOCAL_1D", "SHADER_DIR", "GpuError", "NonFiniteOutput", "choose_lanes", "default_device", "describe",
           "devices", "enable_guard", "failure_line", "pick", "use_device"]


def describe() -> str:
    """The device every Renderer uses, as reports name it: name (type), LANES, 1-D local size."""
    g = default_context()
    return f"{g.device_name} ({g.info.type}), LANES {g.lanes}, local size {g.local_1d}"


def enable_guard() -> None:
    """--debug: every pass's written buffers checked for NaN/Inf (gpu/guard.py)."""
    guard.enable()


def failure_line(exc: BaseException) -> str | None:
    """One line naming the device for an OpenCL failure (a kernel that does not build, a launch or
    an allocation that fails at run time); None for anything else."""
    if "pyopencl" not in sys.modules:
        return None
    import pyopencl as cl

    from workbench.gpu import context

    if isinstance(exc, context.GpuError):
        return str(exc).splitlines()[0]
    if isinstance(exc, cl.Error):
        ctx = context._DEFAULT
        return str(ctx.failure(exc) if ctx is not None else context.GpuError(
            f"OpenCL failed: {context._first_line(exc)}"))
    return None
