"""The pyopencl backend: context, buffers, program build, one launcher per pass."""

from workbench.gpu.context import GpuContext, GpuError, default_context

__all__ = ["GpuContext", "GpuError", "default_context"]
