"""Typed pass launchers: one kernel, launched with its arguments by name.

`Pass(gpu, "jittered/update.cl", "jittered_update", defines)` reads the kernel's signature from
its program source (gpu/guard.parse_signature). A call gives every argument by the name the
kernel declares: a missing or unknown name is a TypeError naming the pass and the argument;
Python numbers become the kernel's scalar type (int -> np.int32, uint -> np.uint32, float ->
np.float32, ...; a bool is 0 or 1 for an integer), so a method never writes np.int32(...) by hand or
counts positions; buffers (cl.Buffer, pyopencl arrays) pass through. Launches go through GpuContext.run, so profiling
events and the kernel guard see them as before.

    update = Pass(g, "taa/update.cl", "taa_update", r.defines, name="update")
    update((w, h), r_sample=sample, width=w, ...)      # a 2-D pass
    update.over(n, r_sample=sample, ...)               # 1-D over n items: `n`, the last argument, is filled
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pyopencl.array as cla

from workbench.gpu.guard import KernelArg, signature

SCALARS = {"char": np.int8, "uchar": np.uint8, "short": np.int16, "ushort": np.uint16, "int": np.int32,
           "uint": np.uint32, "long": np.int64, "ulong": np.uint64, "float": np.float32, "half": np.float16,
           "double": np.float64}


class Pass:
    """One kernel of shaders/<path>, launched by name under the pass name `name` (its timing key)."""

    def __init__(self, gpu: Any, path: str, kernel: str, defines: dict[str, object] | None = None,
                 name: str | None = None) -> None:
        self.gpu, self.path, self.name = gpu, path, name or kernel
        self.kernel = gpu.kernel(path, kernel, defines)
        self.args: list[KernelArg] = signature(self.kernel)

    def values(self, given: dict[str, Any], skip_last: bool = False) -> list[Any]:
        """The kernel's arguments in order, each converted to the type it is declared with."""
        args = self.args[:-1] if skip_last else self.args
        names = {a.name for a in args}
        unknown = sorted(set(given) - names)
        missing = [a.name for a in args if a.name not in given]
        if unknown or missing:
            what = "; ".join(s for s in (f"unknown {', '.join(unknown)}" if unknown else "",
                                         f"missing {', '.join(missing)}" if missing else "") if s)
            raise TypeError(f"pass '{self.name}' ({self.path}: {self.kernel.function_name}): {what}")
        return [self._convert(a, given[a.name]) for a in args]

    def _convert(self, a: KernelArg, v: Any) -> Any:
        if a.pointer:
            if not (isinstance(v, cla.Array) or hasattr(v, "int_ptr") or v is None):
                raise TypeError(f"pass '{self.name}': argument {a.name} is a buffer, not {type(v).__name__}")
            return v
        if a.lanes == 1 and a.base in SCALARS:
            t = SCALARS[a.base]
            integer = np.issubdtype(t, np.integer)
            if isinstance(v, (bool, np.bool_)) and integer:  # a flag
                return t(int(v))
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise TypeError(f"pass '{self.name}': argument {a.name} is a {a.base}, not {type(v).__name__}")
            if integer and not float(v).is_integer():
                raise TypeError(f"pass '{self.name}': argument {a.name} is a {a.base}, not {v!r}")
            return t(v)
        return v  # a vector value (float4, ...): given as the matching NumPy structured scalar

    def __call__(self, global_size: tuple[int, ...], local_size: tuple[int, ...] | None = None, **args: Any):
        return self.gpu.run(self.name, self.kernel, global_size, *self.values(args), local_size=local_size)

    def over(self, n: int, per_item: int = 1, **args: Any):
        """A 1-D launch over n items (GpuContext.run_1d): the kernel's last argument is n."""
        return self.gpu.run_1d(self.name, self.kernel, n, *self.values(args, skip_last=True), per_item=per_item)
