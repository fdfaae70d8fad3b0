"""Shader evaluation rate: samples per second of the real shade kernel, alone and inside each method.

The plain loop casts one frame of surface records once (the pixel centers of frame `start`, so
the same surfaces and materials a method shades), then launches shaders/shade.cl on that buffer
again and again, timed by OpenCL profiling events: nothing but shading. Against it:

- the "shade" pass inside a method (its shader evaluations per frame over its shade ms): the
  same kernel, so any gap is launch overhead or a smaller batch (adaptive samples);
- the method's whole frame (evaluations per frame over ms per frame): the gap is everything but
  shading (ray casts, surface reconstruction, reprojection passes, host work).

The loop also runs the kernel at other work-group sizes than the fixed one every pass uses
(GpuContext.local_1d), to show that choice suits the device.
"""

from __future__ import annotations

import statistics
from typing import Any

import numpy as np

from workbench.engine.render import Renderer
from workbench.engine.session import Session

LOCAL_SIZES = (8, 32, 64, 256)


def plain_shade_rate(r: Renderer, t: int, launches: int = 7, local_sizes: tuple[int, ...] = LOCAL_SIZES
                     ) -> dict[str, Any]:
    """Median ms and samples/s of shade.cl over `launches` launches on one frame of surface records."""
    g = r.gpu
    surf = r.cast(t, r.pixel_centers())
    out = g.empty((surf.n, 4), np.float32)
    frame = r.frame(t)
    g.take_timings()
    res: dict[str, Any] = {"samples": surf.n, "by_local_size": {}}
    for local in local_sizes:
        items = -(-surf.n // g.lanes)  # samples per work-item in shade.cl
        padded = -(-items // local) * local
        args = dict(r_p_obj=surf.p_obj, r_n_obj=surf.n_obj, r_frame=frame, r_material=r.d_material,
                    r_params=r.d_params, rw_color=out, rw_static=r.no_static, n=surf.n)
        r.shade_pass((padded,), local_size=(local,), **args)  # first launch of a size: JIT
        g.take_timings()
        ms = []
        for _ in range(launches):
            r.shade_pass((padded,), local_size=(local,), **args)
            ms.append(g.take_timings()["shade"])
        m = statistics.median(ms)
        res["by_local_size"][local] = {"ms": m, "samples_per_s": surf.n / (m * 1e-3)}
    # The shipped launch (Renderer.shade, run_1d at local_1d): the reference for every comparison.
    ms = []
    for _ in range(launches):
        r.shade(t, surf, out)
        ms.append(g.take_timings()["shade"])
    r.take_counts()
    res["ms"] = statistics.median(ms)
    res["samples_per_s"] = surf.n / (res["ms"] * 1e-3)
    res["local_size"] = g.local_1d
    res["lanes"] = g.lanes
    return res


def in_method_rates(rows: list[dict[str, Any]], npx: int) -> list[dict[str, Any]]:
    """Evaluation rates of the shade pass and of the whole frame, per method row of a bench or profile."""
    out = []
    for r in rows:
        shade = r.get("ms_shade")
        if not shade or not r.get("default", True):  # sweeps shade the same kernel: defaults only
            continue
        evals = r["evals_per_pixel"] * npx
        out.append({"method": r["method"], "evals_per_frame": evals, "ms_shade": shade,
                    "shade_samples_per_s": evals / (shade * 1e-3),
                    "frame_samples_per_s": evals / (r["ms_per_frame"] * 1e-3),
                    "shade_share": shade / r["ms_per_frame"]})
    return out


def shader_rate(session: Session, rows: list[dict[str, Any]], renderer: Renderer | None = None) -> dict[str, Any]:
    """The plain loop at the session's size, and each row's in-method rates."""
    w, h = session.size
    r = renderer or Renderer(session.scene, w, h)
    plain = plain_shade_rate(r, session.start)
    return {"size": (w, h), "plain": plain, "methods": in_method_rates(rows, w * h)}


def rate_table(rate: dict[str, Any]) -> str:
    from workbench.io.report import md_table

    p = rate["plain"]
    w, h = rate["size"]
    lines = [[f"plain loop, local size {ls}" + (" (shipped)" if ls == p["local_size"] else ""), p["samples"],
              v["ms"], v["samples_per_s"] / 1e6, "", ""] for ls, v in p["by_local_size"].items()]
    lines.append(["plain loop via Renderer.shade", p["samples"], p["ms"], p["samples_per_s"] / 1e6, "", ""])
    for m in rate["methods"]:
        lines.append([f"{m['method']}: shade pass", m["evals_per_frame"], m["ms_shade"],
                      m["shade_samples_per_s"] / 1e6, m["frame_samples_per_s"] / 1e6, 100 * m["shade_share"]])
    return (f"At {w}×{h}: shader evaluations per second (M/s) of shaders/shade.cl alone and inside each "
            "method, and of each method's whole frame (evaluations / ms per frame).\n\n"
            + md_table(["what", "samples", "shade ms", "shade M samples/s", "frame M samples/s",
                        "% of frame shading"], lines))
