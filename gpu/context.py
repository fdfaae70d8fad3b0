"""The one place that creates the OpenCL context and queue, builds programs and times passes.

Device choice: PoCL (the CPU "pthread" device) by default; `WORKBENCH_CL_DEVICE` (or the
`device` argument, the commands' `--device`) picks another: the exact name `workbench devices`
lists ("platform: device"), or any case-insensitive part of it that names one device only.
A device that is missing, that cannot be opened, on which a kernel does not build or fails at
run time raises `GpuError`, whose message is one line naming the device. `WORKBENCH_CL_OPTIONS`
adds build options to every program (e.g. -cl-unsafe-math-optimizations: the same device then
rounds as another compiler would; `device_name` carries them, so recordings tell them apart).
Every program is built with -cl-fp32-correctly-rounded-divide-sqrt where the device reports it
(CL_DEVICE_SINGLE_FP_CONFIG has CL_FP_CORRECTLY_ROUNDED_DIVIDE_SQRT; PoCL does): the bit-exact
kernel tests assume IEEE division and square root, which OpenCL C otherwise leaves at 2.5 and
3 ulp. `GpuContext.build_options` lists what every program gets beyond -I and the defines.
LANES (shaders/common/lanes.cl): every program is also built with -DLANES=1 (one pixel per
work-item, the GPU form) or -DLANES=8 (eight as float8, PoCL's SIMD form), as `choose_lanes`
picks for the device; `WORKBENCH_LANES=1|8` overrides it. `GpuContext.lanes` is the choice and
`local_1d`, `scan_group`, `scan_chunk` and `local_gather` the local sizes that go with the device.
Programs are built from shaders/ with `-I shaders/` so kernels include shared helpers, and are
cached per (file, defines) for the life of the process (PoCL keeps its own binary cache on disk).
Every launch goes through `GpuContext.run`, which records an OpenCL profiling event under a pass
name; `PassTimer` turns those into milliseconds per pass.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path

import numpy as np
import pyopencl as cl
import pyopencl.array as cla

from workbench.core.errors import build_error_line
from workbench.gpu import guard

SHADER_DIR = Path(str(files("workbench.shaders")))  # package data (top-level shaders/ in the tree)
LOCAL_1D = 64  # work-group size of every 1-D pass on a CPU device (GpuContext.local_1d)
LOCAL_1D_GPU = 256  # on a GPU (at most the device's max work-group size)
# Pass "gather"'s local size on a CPU device. PoCL keeps the private arrays that a kernel's loop
# indexes at run time (gather's per-buffer setup and texels, 1.3 KB a work-item) as one array per
# work-group: 4 MB at the (64, 48) it picks for 512×384, cold memory for every work-item. At (8, 1)
# they stay in L1: gather 0.4-0.6 ms faster a frame on brick pan, the same bits (local_sizes).
LOCAL_GATHER_CPU = (8, 1)


class GpuError(RuntimeError):
    """An OpenCL problem a user can act on (no device, a kernel that does not build, a device that
    fails at run time). `str()` is one line naming the device; `log` holds a build log, if any."""

    def __init__(self, message: str, log: str = "") -> None:
        super().__init__(message)
        self.log = log


ENV = "WORKBENCH_CL_DEVICE"
OPTIONS_ENV = "WORKBENCH_CL_OPTIONS"
LANES_ENV = "WORKBENCH_LANES"
_TYPES = (("CPU", cl.device_type.CPU), ("GPU", cl.device_type.GPU), ("accelerator", cl.device_type.ACCELERATOR),
          ("custom", getattr(cl.device_type, "CUSTOM", 0)))


@dataclass(frozen=True)
class DeviceInfo:
    """One OpenCL device as `workbench devices` lists it; `spec` is what --device takes."""

    spec: str  # "platform: device", with " #k" appended for the k-th of several devices of that name
    platform: str
    name: str
    type: str  # CPU, GPU, accelerator, custom
    compute_units: int
    global_mem_bytes: int
    version: str  # the device's OpenCL version string
    device: cl.Device = field(compare=False, repr=False)
    problem: str = field(default="", compare=False)  # why a kernel does not build there ("" = it builds)

    @property
    def pocl(self) -> bool:
        """A PoCL device (the portable CPU implementation CI and the tests run on)."""
        return "portable" in self.platform.lower() or "pocl" in self.platform.lower()


CORRECT_DIVIDE_SQRT = "-cl-fp32-correctly-rounded-divide-sqrt"


def exactness_options(d: cl.Device) -> list[str]:
    """The build options that give a device's float32 division and sqrt IEEE rounding, as the
    exact kernel tests assume: [CORRECT_DIVIDE_SQRT] where the device supports it, else []."""
    try:
        config = int(d.single_fp_config)
    except cl.Error:  # a device that does not answer the query: build as before
        return []
    return [CORRECT_DIVIDE_SQRT] if config & int(cl.device_fp_config.CORRECTLY_ROUNDED_DIVIDE_SQRT) else []


def choose_lanes(info: DeviceInfo, override: str | None = None) -> int:
    """LANES for a device: `override` ("1" or "8", e.g. $WORKBENCH_LANES) if given, else 8 on a CPU
    device (PoCL runs a work-group as a loop that LLVM vectorizes only for bodies without calls;
    our materials and Box-Muller have calls, so the float8 form is the SIMD, 4-6x faster) and 1
    elsewhere (a GPU's SIMT lanes are the work-items: one pixel each keeps registers low)."""
    if override is not None and override.strip():
        v = override.strip()
        if v not in ("1", "8"):
            raise GpuError(f"{LANES_ENV} must be 1 or 8, not {v!r}")
        return int(v)
    return 8 if "CPU" in info.type.split("/") else 1


def local_sizes(info: DeviceInfo) -> tuple[int, int, tuple[int, int] | None]:
    """(local size of 1-D passes and of the scan's work-groups, pixels per scan work-item, local size
    of pass "gather"): on a CPU 64 work-items of 64 pixels (few barrier regions per group) and
    LOCAL_GATHER_CPU, on a GPU 256 (capped at the device's limit, a power of two) of 16 pixels (four
    words read per work-item) and None (the driver's choice)."""
    if "CPU" in info.type.split("/"):
        return LOCAL_1D, 64, LOCAL_GATHER_CPU
    try:
        most = int(info.device.max_work_group_size)
    except cl.Error:
        most = LOCAL_1D
    size = LOCAL_1D_GPU
    while size > most:
        size //= 2
    return max(size, 1), 16, None


def _device_type(d: cl.Device) -> str:
    return "/".join(n for n, bit in _TYPES if bit and d.type & bit) or str(d.type)


_PROBE_SOURCE = "__kernel void probe(__global float* a) { a[get_global_id(0)] = 1.0f; }"
_PROBLEMS: dict[int, str] = {}


def build_problem(d: cl.Device) -> str:
    """"" where a one-line kernel builds on the device, else the first error line of its build log
    (cached per device). A PoCL whose LLVM predates the CPU (the wheel's PoCL 3.0, LLVM 14, on AMD
    Zen 5) lists a device that builds nothing: "unknown target CPU 'generic'"."""
    key = int(d.int_ptr)
    if key not in _PROBLEMS:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                cl.Program(cl.Context(devices=[d]), _PROBE_SOURCE).build()
            _PROBLEMS[key] = ""
        except cl.Error as exc:
            lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
            errors = [ln for ln in lines if "error" in ln.lower() and "build" not in ln.lower()]
            _PROBLEMS[key] = (errors or lines or [type(exc).__name__])[0]
    return _PROBLEMS[key]


def devices() -> list[DeviceInfo]:
    """Every OpenCL device of every platform, in platform order, each with a unique spec and, for
    one that cannot build a kernel, the reason (`problem`)."""
    try:
        pairs = [(p, d) for p in cl.get_platforms() for d in p.get_devices()]
    except cl.Error as exc:  # no ICD loader platform at all: LogicError PLATFORM_NOT_FOUND_KHR
        raise GpuError(f"no OpenCL platform found ({_first_line(exc)}; is pocl-binary-distribution installed?)") \
            from None
    names = [f"{p.name.strip()}: {d.name.strip()}" for p, d in pairs]
    out = []
    for i, ((p, d), base) in enumerate(zip(pairs, names)):
        k = names[:i].count(base) + 1
        spec = base if names.count(base) == 1 else f"{base} #{k}"
        out.append(DeviceInfo(spec, p.name.strip(), d.name.strip(), _device_type(d), int(d.max_compute_units),
                              int(d.global_mem_size), d.version.strip(), d, build_problem(d)))
    return out


def usable(infos: list[DeviceInfo]) -> list[DeviceInfo]:
    """The devices that build kernels (one that does not lists itself with its `problem`)."""
    return [i for i in infos if not i.problem]


def default_device(infos: list[DeviceInfo]) -> DeviceInfo:
    """The first PoCL device that builds kernels (the device CI and the tests run on), else the
    first device that does, else the first device (whose builds then fail with its reason)."""
    candidates = usable(infos) or infos
    return next((i for i in candidates if i.pocl), candidates[0])


def _pick(spec: str | None) -> DeviceInfo:
    infos = devices()
    if not infos:
        raise GpuError("no OpenCL device found (is pocl-binary-distribution installed?)")
    if not spec or not spec.strip():
        return default_device(infos)
    want = spec.strip().lower()
    exact = [i for i in infos if i.spec.lower() == want]
    if exact:
        return exact[0]
    hits = [i for i in infos if want in i.spec.lower()]
    listed = ", ".join(f"'{i.spec}'" for i in (hits or infos))
    if not hits:
        raise GpuError(f"no OpenCL device matches '{spec}' (available: {listed}; see `workbench devices`)")
    if len(hits) > 1:
        raise GpuError(f"'{spec}' matches {len(hits)} OpenCL devices ({listed}); pass one of them whole")
    return hits[0]


def _pick_device(spec: str | None) -> cl.Device:
    return _pick(spec).device


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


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

    def __init__(self, device: str | None = None, options: str | None = None, lanes: int | None = None) -> None:
        spec = device if device is not None else os.environ.get(ENV)
        # Extra build options for every program (e.g. -cl-fast-relaxed-math): the same device then
        # rounds as another would, and reports itself as another (device_name carries them).
        self.options = (options if options is not None else os.environ.get(OPTIONS_ENV, "")).split()
        self.info = _pick(spec)
        self.device = self.info.device
        # What every program is built with beyond -I and the defines: the device's exactness
        # options, then the user's (which come last, so they can change what comes before).
        self.build_options = exactness_options(self.device) + self.options
        self.lanes = choose_lanes(self.info, str(lanes) if lanes is not None else os.environ.get(LANES_ENV))
        self.local_1d, self.scan_chunk, self.local_gather = local_sizes(self.info)
        self.scan_group = self.local_1d
        try:
            self.ctx = cl.Context([self.device])
            self.queue = cl.CommandQueue(
                self.ctx, properties=cl.command_queue_properties.PROFILING_ENABLE
            )
        except cl.Error as exc:
            raise GpuError(f"OpenCL device '{self.info.spec}' cannot be opened: {_first_line(exc)}") from None
        self._programs: dict[tuple[str, tuple[tuple[str, str], ...]], cl.Program] = {}
        self._kernels: dict[tuple[int, str], cl.Kernel] = {}
        self.timer = PassTimer()

    @property
    def device_name(self) -> str:
        name = f"{self.device.platform.name}: {self.device.name}"
        return name + (f" ({' '.join(self.options)})" if self.options else "")

    def failure(self, exc: BaseException) -> GpuError:
        """A run-time OpenCL error (a launch, an allocation, a read-back) as one line naming the device."""
        return GpuError(f"OpenCL device '{self.info.spec}' failed: {_first_line(exc)}")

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
            opts += [f"-DLANES={self.lanes}"] + self.build_options
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")  # pyopencl echoes non-empty build logs
                    prg = cl.Program(self.ctx, source).build(options=opts)
            except cl.Error as exc:  # the message carries the build log
                log = str(exc)
                where = build_error_line(log, f"shaders/{path}").replace(str(SHADER_DIR) + os.sep, "shaders/")
                raise GpuError(f"OpenCL device '{self.info.spec}': building shaders/{path} failed: {where}",
                               log=log) from None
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
        try:
            ev = kernel(self.queue, global_size, local_size, *bufs)
        except cl.Error as exc:  # out of resources, a lost device, ...: one line naming the device
            raise self.failure(exc) from None
        self.timer.add(pass_name, ev)
        if guard.ACTIVE:  # debug runs only (WORKBENCH_DEBUG=1, --debug): NaN/Inf in any written buffer
            guard.check(self.queue, pass_name, kernel, args)
        return ev

    def run_1d(self, pass_name: str, kernel: cl.Kernel, n: int, *args: object, per_item: int = 1) -> cl.Event:
        """Launch over n items padded to a multiple of `local_1d` with that fixed local size.

        PoCL JIT-compiles a kernel once per (global, local) shape it picks for local_size=None,
        and a pass whose item count changes every frame (adaptive samples) would recompile every
        frame; a fixed local size compiles once. The kernel takes n last and returns past it;
        `per_item` is how many of the n items one work-item handles.
        """
        items = -(-n // per_item)
        padded = -(-items // self.local_1d) * self.local_1d
        return self.run(pass_name, kernel, (padded,), *args, np.int32(n), local_size=(self.local_1d,))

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


def use_device(spec: str | None) -> GpuContext:
    """Open the device `spec` names (None: $WORKBENCH_CL_DEVICE, else the default), with the build
    options of $WORKBENCH_CL_OPTIONS and the LANES of $WORKBENCH_LANES (else the probe's), now, as
    the process-wide context every later Renderer uses;
    raises GpuError before anything renders.
    A spec given here is also put into $WORKBENCH_CL_DEVICE (as its exact name), so the processes
    a command starts (the GUI's render processes, a local Dask cluster) open the same device."""
    global _DEFAULT
    info = _pick(spec if spec is not None else os.environ.get(ENV))
    options = os.environ.get(OPTIONS_ENV, "").split()
    lanes = choose_lanes(info, os.environ.get(LANES_ENV))
    if _DEFAULT is None or _DEFAULT.info.spec != info.spec or _DEFAULT.options != options or _DEFAULT.lanes != lanes:
        _DEFAULT = GpuContext(info.spec)
    if spec is not None:
        os.environ[ENV] = info.spec
    return _DEFAULT
