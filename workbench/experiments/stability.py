"""The stability report (`workbench stability`, `report()`; the measures are
workbench/analysis/stability.py) runs every method of the registry on every session in
sessions/stress/ and writes its reports into `--out` only: one folder per case and stability.md, a
Markdown table marking where the limitations the paper states (§8, and the cost of §5.3) show in the
numbers. With `--benchmarks-md PATH` the table also replaces the text between the markers
`<!-- stability:begin -->` and `<!-- stability:end -->` of that file (e.g. BENCHMARKS.md); no other file
outside `--out` is ever written.
"""

from __future__ import annotations

import statistics
from pathlib import Path
from typing import Any

import numpy as np

from workbench.analysis.stability import ERROR_THRESHOLD, RECOVERY_DB
from workbench.core.files import SESSIONS_DIR, write_atomic

STRESS_DIR = SESSIONS_DIR / "stress"
BEGIN, END = "<!-- stability:begin -->", "<!-- stability:end -->"
NOTES = "<!-- stability:notes (kept when the table is regenerated) -->"


def all_methods() -> list[str]:
    """Every method key the registry knows, stratified n = 2, 3, 4 included (a new method shows up here)."""
    from workbench.engine.methods import DEFAULT_METHODS, METHODS

    return list(DEFAULT_METHODS) + [k for k in METHODS if k not in DEFAULT_METHODS]


# {{{ the stability report (BENCHMARKS.md)

# A limitation shows on a case when the amortized method's measured figures cross these bars.
ADAPTIVE_SHARE = 0.10  # share of evaluations that are extra (§5.3), frames after the first
LAG_FRAMES = 4  # frames to recover after a shading event (a light switched on)
PSNR_CAP = 60.0  # dB per frame in the table's means: background-only frames are (nearly) identical

LIMITS = {
    "ghost": "§8: a shading change faster than reprojection can follow (a fast specular highlight) — "
             "amortized PSNR falls below no-AA's: the residual estimate (eq. 24, 25) lags and old "
             "highlights linger",
    "lag": "§6.1/§8: after an abrupt shading change (a light switched on) more than 4 frames pass before "
           "PSNR is within 1 dB of steady state (e_min over the last K frames underestimates the "
           "residual by design: slower response rather than aliasing)",
    "adaptive": "§5.3: adaptive evaluation costs ≥ 10 % extra shader evaluations (disocclusion, fast motion "
                "against buffers up to 7 frames old, silhouettes, grazing depth tests)",
}


def stress_sessions(folder: Path = STRESS_DIR) -> list[Path]:
    return sorted(folder.glob("*.toml"))


def capped_psnr_mean(rows: list[Any], cap: float = PSNR_CAP) -> float | None:
    v = [min(r.psnr, cap) for r in rows if r.psnr is not None]
    return float(statistics.fmean(v)) if v else None


def case_rows(name: str, summary: dict[str, Any], residual_share: float | None = None,
              psnr_means: dict[str, float | None] | None = None) -> list[dict[str, Any]]:
    """One row per method of one stress case, with the §8 marks on the amortized row.
    `psnr_means` (per method, capped per frame) replaces the summary's psnr_mean when given."""
    w, h = summary["size"]
    ms = summary["methods"]
    psnr = {k: (psnr_means or {}).get(k, m["psnr_mean"]) for k, m in ms.items()}
    rows = []
    for key, m in ms.items():
        st = m["stability"]
        rec = [(r["event"], r["frame"], r["frames"], r["steady_psnr"]) for r in st["recovery"]]
        marks = []
        if key == "amortized":
            if psnr.get("noaa") is not None and psnr[key] is not None and psnr[key] < psnr["noaa"]:
                marks.append("ghost")
            if any(ev == "light_on" and steady is not None and (n is None or n > LAG_FRAMES)
                   for ev, _, n, steady in rec):
                marks.append("lag")
            if (st["extra_eval_share_mean"] or 0.0) >= ADAPTIVE_SHARE:
                marks.append("adaptive")
        region = st["error_region_max_px"]
        rows.append({
            "case": name, "method": key, "psnr_mean": psnr[key], "psnr_min": m["psnr_min"],
            "flicker_mean": m["flicker_mean"], "recovery": rec,
            "error_region_share": None if region is None else region / (w * h),
            "extra_eval_share": st["extra_eval_share_mean"], "evals_per_pixel": m["evals_per_pixel_mean"],
            "ms_per_frame": m["ms_per_frame"], "residual_share": residual_share if key == "amortized" else None,
            "marks": marks,
        })
    return rows


def markdown(rows: list[dict[str, Any]], header: str = "") -> str:
    def f(v, spec=".2f", scale=1.0, suffix=""):
        return "–" if v is None else f"{v * scale:{spec}}{suffix}"

    def rec_text(k, fr, n, steady):
        return f"{k}@{fr}: " + ("–" if steady is None else "never" if n is None else str(n))

    lines = [header] if header else []
    lines += [("| case | method | PSNR mean | PSNR min | flicker | recovery (frames) | largest error region "
               "| extra evals | residual-bound px | evals/px | ms/frame | §8 |"),
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        rec = ", ".join(rec_text(*x) for x in r["recovery"]) or "–"
        marks = ", ".join(f"**{m}**" for m in r["marks"])
        lines.append(f"| {r['case']} | {r['method']} | {f(r['psnr_mean'])} | {f(r['psnr_min'])} "
                     f"| {f(r['flicker_mean'], '.4f')} | {rec} | {f(r['error_region_share'], '.1f', 100, ' %')} "
                     f"| {f(r['extra_eval_share'], '.1f', 100, ' %')} | {f(r['residual_share'], '.1f', 100, ' %')} "
                     f"| {f(r['evals_per_pixel'])} | {f(r['ms_per_frame'], '.1f')} | {marks} |")
    lines.append("")
    lines.append("§8 marks (amortized rows, set by the measured figures, not by the case's name):")
    lines += [f"- **{k}**: {v}" for k, v in LIMITS.items()]
    return "\n".join(lines) + "\n"


def write_section(path: Path, body: str) -> None:
    """Put a '## Stability' heading and `body` between the stability markers of `path` (appended at
    the end if there are none), leaving the rest of the file byte for byte; written atomically.
    Text inside the markers after the NOTES marker (findings written by hand) is kept."""
    from workbench.core.files import write_atomic

    text = path.read_text() if path.exists() else "# Benchmarks\n"
    has = BEGIN in text and END in text and text.index(BEGIN) < text.index(END)
    notes = ""
    if has:
        a, b = text.index(BEGIN), text.index(END) + len(END)
        old = text[a:b]
        if NOTES in old:
            notes = "\n" + old[old.index(NOTES): -len(END)].rstrip() + "\n"
    block = f"{BEGIN}\n## Stability\n\n{body.rstrip()}\n{notes}{END}"
    if has:
        text = text[:a] + block + text[b:]
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    write_atomic(path, text.encode())


def residual_tracker(tau_e: float) -> tuple[dict[str, list[float]], Any]:
    """(shares, on_frame): on_frame collects, per frame of `amortized`, the share of pixels where
    α_τε = 1 - τ_ε/|ε̂| >= 1/2, i.e. |ε̂| >= 2 τ_ε (eq. 27)."""
    shares: dict[str, list[float]] = {}

    def on_frame(key: str, t: int, out: Any) -> None:
        res = out.maps.get("residual")
        if key == "amortized" and res is not None:
            shares.setdefault(key, []).append(float(np.mean(np.abs(res) >= 2 * tau_e)))

    return shares, on_frame


def load_sessions(paths: list[Path]) -> list[tuple[Path, Any]]:
    """(path, Session) of every stress case: a bad file is an error before any case renders."""
    from workbench.engine import session as sessions
    return [(Path(p), sessions.load(p)) for p in paths]


def report(paths: list[Path] | list[tuple[Path, Any]], out_dir: Path, benchmarks: Path | None,
           methods: list[str] | None = None, size: tuple[int, int] | None = None, frames: int | None = None,
           gt_samples: int | None = None, progress: bool = True) -> str:
    """Run every method on every stress case (paths, or (path, Session) pairs from load_sessions);
    write each run's reports under out_dir/<case>/, the table to out_dir/stability.md and, only if
    `benchmarks` names a file, into that file's Stability section."""
    from workbench.engine.loop import Sink, run
    from workbench.engine.methods.amortized import AmortizedSupersampling
    from workbench.io import report as reports

    rows: list[dict[str, Any]] = []
    device, (w, h), frames_run, gt = None, (0, 0), 0, 0
    from workbench.engine import session as sessions
    cases = [c if isinstance(c, tuple) else (Path(c), None) for c in paths]
    cases = [(p, s if s is not None else sessions.load(p)) for p, s in cases]  # all checked before any renders
    for p, s in cases:
        s.methods = list(methods or all_methods())
        if size:
            s.size = size
        if frames:
            s.frames = frames
        if gt_samples:
            s.gt_samples = gt_samples
        tau_e = s.params.get("amortized", {}).get("tau_e", AmortizedSupersampling.PARAMS["tau_e"].default)
        shares, on_frame = residual_tracker(tau_e)
        result = run(s, progress=progress, sinks=[Sink(output=on_frame)])
        summary = reports.write_all(result, out_dir / p.stem)
        device = summary["device"]
        res = shares.get("amortized")
        psnr = {k: capped_psnr_mean([r for r in result.rows if r.method == k]) for k in result.labels}
        rows += case_rows(p.stem, summary, float(np.mean(res)) if res else None, psnr)
        w, h = s.size
        frames_run, gt = s.frames, s.gt_samples
    header = (f"Every method on every stress case (sessions/stress/): {w}×{h}, {frames_run} frames, PSNR "
              f"on every frame against {gt}-sample ground truth, device {device}. "
              f"Regenerate with `workbench stability --benchmarks-md BENCHMARKS.md` (writes out/stability/ and "
              f"this section). "
              f"PSNR mean: per-frame PSNR capped at {PSNR_CAP:g} dB (background-only frames are identical). "
              f"Recovery: frames after an event until the PSNR (running median of 3) stays within "
              f"{RECOVERY_DB:g} dB of the method's steady state (median of the last third of the frames before "
              f"the next event; – when fewer than 4). Largest error region: the biggest 8-connected region "
              f"where the signed error, averaged over 3×3 pixels, exceeds {ERROR_THRESHOLD:g}, worst frame, % of "
              f"the image. Extra evals: share of shader evaluations beyond one per pixel in the eval map, "
              f"frames after the first. Residual-bound px: share of pixels where α_τε ≥ ½ (eq. 27). "
              f"ms/frame: medians on a shared 2-core machine (noisy).\n")
    md = markdown(rows, header)
    write_atomic(out_dir / "stability.md", md.encode())
    if benchmarks is not None:
        write_section(benchmarks, md)
    return md


# }}}
