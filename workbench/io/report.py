"""Run outputs: summary.json, frames.csv, a side-by-side PNG and a PSNR chart (each written atomically)."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.files import write_atomic
from workbench.engine.results import RunResult
from workbench.io import charts
from workbench.io.charts import png_bytes


def frames_csv(result: RunResult) -> bytes:
    passes = sorted({p for r in result.rows for p in r.passes})
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["method", "frame", "psnr", "ssim", "flicker", "ms_per_frame", "evals_per_pixel_mean",
                "evals_per_pixel_max", "rays_per_pixel", "state_bytes", "device_bytes"]
               + [f"ms_{p}" for p in passes] + ["flip", "temporal_error", "lag_frames"])
    fmt = lambda v: "" if v is None else f"{v:.6g}"  # noqa: E731
    for r in result.rows:
        w.writerow([r.method, r.frame, fmt(r.psnr), fmt(r.ssim), fmt(r.flicker), fmt(r.ms), fmt(r.evals_mean),
                    fmt(r.evals_max), fmt(r.rays_per_pixel), result.state_bytes[r.method],
                    result.device_bytes.get(r.method, "")]
                   + [fmt(r.passes.get(p)) for p in passes]
                   + [fmt(r.flip), fmt(r.temporal_error), fmt(r.lag_frames)])
    return buf.getvalue().encode()


def side_by_side_png(result: RunResult) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = result.session.methods + ["groundtruth"]
    cols = min(4, len(keys))
    rows = (len(keys) + cols - 1) // cols
    w, h = result.session.size
    scale = max(1.0, 256 / w)
    fig, axes = plt.subplots(rows, cols, figsize=(cols * w * scale / 100, rows * (h * scale / 100 + 0.3)),
                             squeeze=False)
    s = result.summary()["methods"]
    for ax, key in zip(axes.ravel(), keys):
        ax.imshow(np.clip(result.showcase[key], 0, 1), interpolation="nearest")
        if key == "groundtruth":
            ax.set_title(f"ground truth ({result.session.gt_samples} spp)", fontsize=8)
        else:
            rows_t = [r for r in result.rows if r.method == key and r.frame == result.showcase_frame]
            p = rows_t[0].psnr if rows_t else None
            ax.set_title(f"{key}  {p:.2f} dB  {s[key]['evals_per_pixel_mean']:.2f} evals/px", fontsize=8)
    for ax in axes.ravel():
        ax.axis("off")
    fig.suptitle(f"{result.session.scene.name}, frame {result.showcase_frame}", fontsize=9)
    fig.tight_layout()
    data = png_bytes(fig)
    plt.close(fig)
    return data


def write_all(result: RunResult, out_dir: Path) -> dict:
    summary = result.summary()
    # Render everything in memory first, so a failure leaves nothing half-written.
    files = {
        "summary.json": json.dumps(jsonable(summary), indent=2, allow_nan=False).encode(),
        "frames.csv": frames_csv(result),
        "side_by_side.png": side_by_side_png(result),
        "psnr.png": charts.psnr_chart_png(result),
    }
    if summary.get("events"):  # runs with a cut, a light switched on, a disocclusion, ...
        files["stability.png"] = charts.stability_chart_png(result)
    for name, data in files.items():
        write_atomic(out_dir / name, data)
    return summary


def jsonable(o):
    """JSON has no inf or NaN: a metric that is undefined (identical images, one frame) becomes null."""
    if isinstance(o, dict):
        return {k: jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [jsonable(v) for v in o]
    if isinstance(o, float) and not np.isfinite(o):
        return None
    return o


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) < 1e4 else f"{v:.0f}"
    return str(v)


def md_table(header: list[str], lines: list[list[Any]]) -> str:
    """A Markdown table (None as empty, bools as yes/no, floats to 4 significant digits)."""
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(_cell(v) for v in ln) + " |" for ln in lines]
    return "\n".join(out) + "\n"
