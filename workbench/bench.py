"""`workbench bench`: every method on the same frames of several sessions, one table of cost and quality.

For each session: `workbench.run.run` (ground truth on every quality frame, jittered's α picked
by a PSNR sweep, every method in one process), then one row per method with PSNR, SSIM, ms per frame (median over frames), evaluations
and rays per pixel, bytes of state per pixel, and the ratios to `noaa` and `ss4` measured in the
same run. Writes bench.csv and bench.md atomically, and the amortized method's bars (issue:
amortized ≥ jittered + 2 dB on every motion and ≥ ss4 on 2 of 3; ≤ 1.2 evals/px on pan and
rotate; ≤ 1/6 of ss4's and ≤ 1.5× noaa's frame time; ≤ 34 B/px of state).
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

from workbench import report
from workbench.run import run
from workbench.session import Session

PAPER_BYTES_PER_PIXEL = 27e6 / (1024 * 768)  # §7: 27 MB extra at 1024×768 ≈ 34.3 B/px


def bench_rows(name: str, summary: dict[str, Any]) -> list[dict[str, Any]]:
    w, h = summary["size"]
    ms = summary["methods"]
    base = ms.get("noaa", {}).get("ms_per_frame")
    ss4 = ms.get("ss4", {}).get("ms_per_frame")
    rows = []
    for key, m in ms.items():
        rows.append({
            "session": name, "method": key, "psnr": m["psnr_mean"], "ssim": m["ssim_mean"],
            "ms_per_frame": m["ms_per_frame"], "evals_per_pixel": m["evals_per_pixel_mean"],
            "rays_per_pixel": m["rays_per_pixel_mean"], "state_bytes_per_pixel": m["state_bytes"] / (w * h),
            "ms_vs_noaa": m["ms_per_frame"] / base if base else None,
            "ms_vs_ss4": m["ms_per_frame"] / ss4 if ss4 else None,
        })
    return rows


def bars(rows: list[dict[str, Any]]) -> list[str]:
    """The amortized method's bars, each line 'PASS'/'FAIL' with the numbers."""
    out = []
    by = {(r["session"], r["method"]): r for r in rows}
    sessions = sorted({r["session"] for r in rows})
    beats_ss4 = 0
    for s in sessions:
        a, j, s4 = by.get((s, "amortized")), by.get((s, "jittered")), by.get((s, "ss4"))
        if not a:
            continue
        if j and a["psnr"] is not None and j["psnr"] is not None:
            d = a["psnr"] - j["psnr"]
            out.append(f"{'PASS' if d >= 2 else 'FAIL'} {s}: amortized - jittered = {d:+.2f} dB (bar +2)")
        if s4 and a["psnr"] is not None and s4["psnr"] is not None:
            d = a["psnr"] - s4["psnr"]
            beats_ss4 += d >= 0
            out.append(f"{'INFO'} {s}: amortized - ss4 = {d:+.2f} dB")
        if "zoom" not in s:
            e = a["evals_per_pixel"]
            out.append(f"{'PASS' if e <= 1.2 else 'FAIL'} {s}: {e:.3f} evals/px (bar 1.2)")
        if a["ms_vs_ss4"] is not None:
            out.append(f"{'PASS' if a['ms_vs_ss4'] <= 1 / 6 else 'FAIL'} {s}: {a['ms_vs_ss4']:.3f} of ss4's frame time (bar 1/6)")
        if a["ms_vs_noaa"] is not None:
            out.append(f"{'PASS' if a['ms_vs_noaa'] <= 1.5 else 'FAIL'} {s}: {a['ms_vs_noaa']:.2f}x noaa's frame time (bar 1.5)")
        b = a["state_bytes_per_pixel"]
        out.append(f"{'PASS' if b <= PAPER_BYTES_PER_PIXEL else 'FAIL'} {s}: {b:.1f} B/px of state (paper {PAPER_BYTES_PER_PIXEL:.1f})")
    n = sum(1 for s in sessions if by.get((s, "amortized")) and by.get((s, "ss4")))
    if n:
        out.append(f"{'PASS' if beats_ss4 >= min(2, n) else 'FAIL'} amortized >= ss4 on {beats_ss4} of {n} sessions (bar 2 of 3)")
    return out


def markdown(rows: list[dict[str, Any]], bar_lines: list[str]) -> str:
    cols = ["session", "method", "psnr", "ssim", "ms_per_frame", "ms_vs_noaa", "ms_vs_ss4", "evals_per_pixel",
            "rays_per_pixel", "state_bytes_per_pixel"]
    fmt = lambda v: "" if v is None else (f"{v:.3g}" if isinstance(v, float) else str(v))  # noqa: E731
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(fmt(r[c]) for c in cols) + " |" for r in rows]
    return "\n".join(lines) + "\n\n" + "\n".join(f"- {b}" for b in bar_lines) + "\n"


def pareto(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the points no other point beats on both cost (lower) and quality (higher), by cost."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], -points[i][1]))
    front, best = [], -float("inf")
    for i in order:
        if points[i][1] > best:
            front.append(i)
            best = points[i][1]
    return front


def chart_png(name: str, rows: list[dict[str, Any]]) -> bytes:
    """PSNR against ms per frame (log) and against evaluations per pixel, one point per method, Pareto front drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in rows if r["psnr"] is not None]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, cost, label in ((axes[0], "ms_per_frame", "ms per frame (log)"),
                            (axes[1], "evals_per_pixel", "shader evaluations per pixel (log)")):
        pts = [(r[cost], r["psnr"]) for r in rows]
        for r, (x, y) in zip(rows, pts):
            ax.scatter([x], [y], s=30, zorder=3)
            ax.annotate(r["method"], (x, y), textcoords="offset points", xytext=(4, 4), fontsize=8)
        front = pareto(pts)
        ax.plot([pts[i][0] for i in front], [pts[i][1] for i in front], "k--", lw=1, label="Pareto front")
        ax.set_xscale("log")
        ax.set_xlabel(label)
        ax.set_ylabel("PSNR (dB)")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    fig.suptitle(f"{name}: quality against cost")
    fig.tight_layout()
    data = report._png(fig)
    plt.close(fig)
    return data


def bench(sessions: list[tuple[str, Session]], out_dir: Path, progress: bool = True) -> list[str]:
    rows: list[dict[str, Any]] = []
    for name, s in sessions:
        result = run(s, progress=progress, sweep_jittered=True)  # jittered at its best α, as in the paper
        report.write_all(result, out_dir / name)
        session_rows = bench_rows(name, result.summary())
        report.write_atomic(out_dir / f"{name}_chart.png", chart_png(name, session_rows))
        rows += session_rows
    bar_lines = bars(rows)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    report.write_atomic(out_dir / "bench.csv", buf.getvalue().encode())
    report.write_atomic(out_dir / "bench.md", markdown(rows, bar_lines).encode())
    return bar_lines
