"""The one place that creates the OpenCL context and queue, builds programs and times passes.

Device choice: PoCL (the CPU "pthread" device) by default; `WORKBENCH_CL_DEVICE` (or the
`device` argument) picks another by a case-insensitive substring of "platform: device".
Programs are built from shaders/ with `-I shaders/` so kernels include shared helpers, and are
cached per (file, defines) for the life of the process (PoCL keeps its own binary cache on disk).
Every launch goes through `GpuContext.run`, which records an OpenCL profiling event under a pass
name; `PassTimer` turns those into milliseconds per pass.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyopencl as cl
import pyopencl.array as cla

from gpu import guard

SHADER_DIR = Path(__file__).resolve().parent.parent / "shaders"
LOCAL_1D = 64  # work-group size of every 1-D pass


class GpuError(RuntimeError):
    """An OpenCL problem a user can act on (no device, a kernel that does not build)."""


def _pick_device(spec: str | None) -> cl.Device:
    devices = [(p, d) for p in cl.get_platforms() for d in p.get_devices()]
    if not devices:
        raise GpuError("no OpenCL device found (is pocl-binary-distribution installed?)")
    if not spec:
        for p, d in devices:  # PoCL by default: the device CI and the tests run on
            if "portable" in p.name.lower() or "pocl" in p.name.lower():
                return d
        return devices[0][1]
    for p, d in devices:
        if spec.lower() in f"{p.name}: {d.name}".lower():
            return d
    names = ", ".join(f"'{p.name}: {d.name}'" for p, d in devices)
    raise GpuError(f"no OpenCL device matches '{spec}' (available: {names})")


@dataclass
class PassTimer:
    """Profiling events per pass name, resolved to milliseconds on demand."""

    events: dict[str, list[cl.Event]] = field(default_factory=dict)
    host_ms: dict[str, float] = field(default_factory=dict)

    def add(self, name: str, event: cl.Event) -> None:
        self.events.setdefault(name, []).append(event)

    def add_host(self, name: str, ms: float) -> None:
        self.host_ms[name] = self.host_ms.get(name, 0.0) + ms

    def ms(self) -> dict[str, float]:
        out = dict(self.host_ms)
        for name, evs in self.events.items():
            total = 0.0
            for ev in evs:
                ev.wait()
                total += (ev.profile.end - ev.profile.start) * 1e-6
            out[name] = out.get(name, 0.0) + total
        return out


class GpuContext:
    """OpenCL context, profiling queue, program cache and kernel launcher."""

    def __init__(self, device: str | None = None) -> None:
        spec = device if device is not None else os.environ.get("WORKBENCH_CL_DEVICE")
        self.device = _pick_device(spec)
        self.ctx = cl.Context([self.device])
        self.queue = cl.CommandQueue(
            self.ctx, properties=cl.command_queue_properties.PROFILING_ENABLE
        )
        self._programs: dict[tuple[str, tuple[tuple[str, str], ...]], cl.Program] = {}
        self._kernels: dict[tuple[int, str], cl.Kernel] = {}
        self.timer = PassTimer()

    @property
    def device_name(self) -> str:
        return f"{self.device.platform.name}: {self.device.name}"

    # {{{ programs

    def program(self, path: str, defines: dict[str, object] | None = None) -> cl.Program:
        """Build shaders/<path> (cached), with the build log in any error."""
        key = (path, tuple(sorted((k, str(v)) for k, v in (defines or {}).items())))
        prg = self._programs.get(key)
        if prg is None:
            src_path = SHADER_DIR / path
            source = src_path.read_text()
            opts = [f"-I{SHADER_DIR}"]
            opts += [f"-D{k}={v}" for k, v in key[1]]
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")  # pyopencl echoes non-empty build logs
                    prg = cl.Program(self.ctx, source).build(options=opts)
            except cl.RuntimeError as exc:  # the message carries the build log
                raise GpuError(f"building shaders/{path} failed:\n{exc}") from None
            self._programs[key] = prg
        return prg

    def kernel(self, path: str, name: str, defines: dict[str, object] | None = None) -> cl.Kernel:
        prg = self.program(path, defines)
        k = self._kernels.get((id(prg), name))
        if k is None:
            k = cl.Kernel(prg, name)  # fetched once: prg.name each call warns and is slow
            self._kernels[(id(prg), name)] = k
        return k

    # }}}

    # {{{ launching

    def run(
        self,
        pass_name: str,
        kernel: cl.Kernel,
        global_size: tuple[int, ...],
        *args: object,
        local_size: tuple[int, ...] | None = None,
    ) -> cl.Event:
        """Launch a kernel and record its profiling event under `pass_name`."""
        bufs = [a.data if isinstance(a, cla.Array) else a for a in args]
        ev = kernel(self.queue, global_size, local_size, *bufs)
        self.timer.add(pass_name, ev)
        if guard.ACTIVE:  # debug runs only (WORKBENCH_DEBUG=1, --debug): NaN/Inf in any written buffer
            guard.check(self.queue, pass_name, kernel, args)
        return ev

    def run_1d(self, pass_name: str, kernel: cl.Kernel, n: int, *args: object, per_item: int = 1) -> cl.Event:
        """Launch over n items padded to a multiple of LOCAL_1D with that fixed local size.

        PoCL JIT-compiles a kernel once per (global, local) shape it picks for local_size=None,
        and a pass whose item count changes every frame (adaptive samples) would recompile every
        frame; a fixed local size compiles once. The kernel takes n last and returns past it;
        `per_item` is how many of the n items one work-item handles.
        """
        items = -(-n // per_item)
        padded = -(-items // LOCAL_1D) * LOCAL_1D
        return self.run(pass_name, kernel, (padded,), *args, np.int32(n), local_size=(LOCAL_1D,))

    def take_timings(self) -> dict[str, float]:
        """Milliseconds per pass since the last call (waits for the queued work)."""
        self.queue.finish()
        ms = self.timer.ms()
        self.timer = PassTimer()
        return ms

    # }}}

    # {{{ buffers

    def to_device(self, host: np.ndarray) -> cla.Array:
        return cla.to_device(self.queue, np.ascontiguousarray(host))

    def upload(self, host: np.ndarray) -> cla.Array:
        """A device copy of `host` made without the queue: COPY_HOST_PTR copies at creation. On
        PoCL a queued write (to_device, and even a non-blocking enqueue_copy) waits for the
        kernels queued before it, and the host work after it then leaves the device idle: 35 ms
        of waiting per amortized frame at 512×384, 0.6 ms of it device idle time."""
        host = np.ascontiguousarray(host)
        if not host.size:
            return cla.empty(self.queue, host.shape, host.dtype)
        buf = cl.Buffer(self.ctx, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=host)
        return cla.Array(self.queue, host.shape, host.dtype, data=buf)

    def empty(self, shape: tuple[int, ...], dtype: object) -> cla.Array:
        return cla.empty(self.queue, shape, dtype)

    def zeros(self, shape: tuple[int, ...], dtype: object) -> cla.Array:
        return cla.zeros(self.queue, shape, dtype)

    # }}}


_DEFAULT: GpuContext | None = None


def default_context() -> GpuContext:
    """A process-wide context, so tests and commands build each program once."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = GpuContext()
    return _DEFAULT
