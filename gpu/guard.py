"""The kernel guard: in debug runs, every buffer a pass writes is checked for NaN and Inf.

On when the environment has WORKBENCH_DEBUG=1 (read at import) or after `enable()` (the CLI's
`workbench run --debug`, the stress tests). `GpuContext.run` calls `check()` after each launch
only while `ACTIVE` is true, so a run without the guard pays one attribute test per launch.

Which buffers a pass writes is read from its kernel's signature in the program source: every
`__global` pointer that is not `const` (our kernels name them `rw_*`, STYLE.md). Only floating
point element types are checked (float, floatN, half, halfN); integer buffers cannot hold NaN.
After the launch each written buffer is copied back whole and tested with `np.isfinite`; the
first offending pass raises `NonFiniteOutput` naming the pass, the kernel, the argument, how many
values are bad and the first bad item, so a NaN is caught where it is made, not where it shows.
"""

from __future__ import annotations

import os
import re
import weakref
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyopencl as cl
import pyopencl.array as cla

ACTIVE: bool = os.environ.get("WORKBENCH_DEBUG", "").strip() not in ("", "0")

# Element types a written buffer is checked as: (NumPy scalar type, lanes per item).
_FLOAT_TYPES = {"float": np.float32, "half": np.float16, "double": np.float64}


class NonFiniteOutput(RuntimeError):
    """A kernel wrote NaN or Inf: a bug in a pass (or in what it was fed), never bad user input."""


@dataclass(frozen=True)
class KernelArg:
    index: int
    name: str
    base: str  # element scalar type: float, half, uchar, ...
    lanes: int  # 1 for float, 4 for float4
    written: bool  # a non-const __global pointer
    pointer: bool = False  # a pointer (a buffer); else a value of type base/lanes


def enable(on: bool = True) -> None:
    global ACTIVE
    ACTIVE = bool(on)


@contextmanager
def enabled(on: bool = True) -> Iterator[None]:
    """The guard on (or off) inside the block, as it was afterwards."""
    global ACTIVE
    before = ACTIVE
    ACTIVE = bool(on)
    try:
        yield
    finally:
        ACTIVE = before


# {{{ kernel signatures

_SIGNATURES: dict[tuple[int, str], list[KernelArg]] = {}
_TYPE = re.compile(r"^(?P<base>[a-z]+?)(?P<lanes>2|3|4|8|16)?$")


def parse_signature(source: str, kernel_name: str) -> list[KernelArg]:
    """The arguments of `__kernel void kernel_name(...)` in OpenCL C source (comments removed)."""
    src = re.sub(r"//[^\n]*|/\*.*?\*/", " ", source, flags=re.DOTALL)
    m = re.search(r"__kernel\s+(?:__attribute__\s*\(\(.*?\)\)\s*)*void\s+" + re.escape(kernel_name)
                  + r"\s*\(([^)]*)\)", src, flags=re.DOTALL)  # attributes (reqd_work_group_size) may come first
    if m is None:
        raise NonFiniteOutput(f"kernel guard: no signature of '{kernel_name}' in its program source")
    out = []
    for i, decl in enumerate(p.strip() for p in m.group(1).split(",")):
        words = decl.replace("*", " * ").split()
        name = words[-1]
        pointer = "*" in words
        is_global = "__global" in words or "global" in words
        types = [w for w in words[:-1] if w not in ("__global", "global", "const", "*", "restrict", "__restrict",
                                                       "volatile", "unsigned")]
        tm = _TYPE.match(types[0]) if types else None
        base, lanes = (tm.group("base"), int(tm.group("lanes") or 1)) if tm else ("?", 1)
        const = "const" in words[: words.index("*")] if pointer else True
        out.append(KernelArg(i, name, base, lanes, pointer and is_global and not const, pointer))
    return out


def signature(kernel: cl.Kernel) -> list[KernelArg]:
    """The kernel's arguments, parsed once per program from its source."""
    prg = kernel.program
    key = (prg.int_ptr, kernel.function_name)
    sig = _SIGNATURES.get(key)
    if sig is None:
        sig = parse_signature(prg.get_info(cl.program_info.SOURCE), kernel.function_name)
        _SIGNATURES[key] = sig
    return sig


# }}}


# Buffers of a float type that also hold packed bits (amortized's relit normal planes, its edge
# history's 11/11/10 rgb): buffer address -> (the array, weakly; the (start, stop) element range that
# holds floats). An entry counts only while its array lives: a freed buffer's address handed to a
# new one (which the allocator does) must not narrow that one's check. One CI run's guard test
# missed its NaN so, behind a range left by an amortized test.
_FLOAT_RANGE: dict[int, tuple[weakref.ref, int, int]] = {}


def _address(buf: Any) -> int:
    if isinstance(buf, cla.Array):
        buf = buf.base_data if buf.offset else buf.data
    return buf.int_ptr


def float_range(buf: cla.Array, start: int, stop: int) -> None:
    """Declare that only elements start..stop-1 of `buf` (a pyopencl array, alive as long as the
    declaration holds) are floats: the rest hold packed bits, which the guard must not read as half
    or float."""
    _FLOAT_RANGE[_address(buf)] = (weakref.ref(buf), int(start), int(stop))


def _float_range(buf: Any, size: int) -> tuple[int, int]:
    addr = _address(buf)
    entry = _FLOAT_RANGE.get(addr)
    if entry is None:
        return 0, size
    if entry[0]() is None:  # its array was freed: the address is another buffer's now
        del _FLOAT_RANGE[addr]
        return 0, size
    return entry[1], entry[2]


def check(queue: cl.CommandQueue, pass_name: str, kernel: cl.Kernel, args: tuple[Any, ...],
          source_name: str | None = None) -> None:
    """Raise NonFiniteOutput if the launch just queued wrote NaN or Inf to any float buffer."""
    sig = signature(kernel)
    for a in sig:
        if not a.written or a.base not in _FLOAT_TYPES or a.index >= len(args):
            continue
        buf = arr = args[a.index]
        if isinstance(arr, cla.Array):
            buf = arr.base_data if arr.offset else arr.data
        else:
            arr = None
        if not isinstance(buf, cl.MemoryObjectHolder):  # a cl.Buffer, or a memory pool's (the renderer's scratch)
            continue
        dtype = np.dtype(_FLOAT_TYPES[a.base])
        # up to the array's end: a pooled buffer may be larger than the array it backs (its size class)
        nbytes = buf.size if arr is None else min(buf.size, arr.offset + arr.nbytes)
        host = np.empty(nbytes // dtype.itemsize, dtype)
        cl.enqueue_copy(queue, host, buf)  # blocking, after the kernel (in-order queue)
        start, stop = _float_range(buf, host.size)
        bad = np.zeros(host.shape, bool)
        bad[start:stop] = ~np.isfinite(host[start:stop])
        if bad.any():
            first = int(np.argmax(bad))
            n_nan = int(np.count_nonzero(np.isnan(host[start:stop])))
            where = f"{source_name}:{kernel.function_name}" if source_name else kernel.function_name
            raise NonFiniteOutput(
                f"kernel guard: pass '{pass_name}' ({where}) wrote {int(bad.sum())} non-finite values "
                f"({n_nan} NaN, {int(bad.sum()) - n_nan} Inf) to '{a.name}' "
                f"({a.base}{a.lanes if a.lanes > 1 else ''}), "
                f"first at item {first // a.lanes} lane {first % a.lanes}: {host[first]}"
            )
