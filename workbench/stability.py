"""Stability where methods fail (SPEC §1, "test stability where methods fail"; the paper's §5.3, §8).

Pure measures over a run's per-frame rows and images, shown by `workbench run` (summary.json
"stability" per method, the printed summary, stability.png) and by the stability report:

- events: frames where something happens a method must recover from, from the scene itself (a
  camera `cut` at its `at_frame`, a light's `switch_on_frame`) and its `[scene] events` list
  (disocclusion, an object leaving or entering the frame);
- recovery: frames after an event until the PSNR (running median of 3 frames) stays within 1 dB
  of the method's steady state (the median of the last third of the measured frames before the
  next event);
- the largest error region: the biggest 8-connected set of pixels whose |error| against ground
  truth (signed, averaged over 3×3 pixels) exceeds a threshold (skimage.measure.label), in pixels
  and as a share of the image;
- the extra-evaluation share: of all shader evaluations in an eval map (§5.3, Fig. 9a: 1 + one
  per failed reprojection), the share beyond the first at each pixel (its mean over the frames
  after the run's first, whose extra samples only fill the empty buffers);
- flicker over time is metrics.flicker per frame (in frames.csv); its mean and max are here.

The stability report (`workbench stability`, `report()`) runs every method of the registry on
every session in sessions/stress/ and writes its reports into `--out` only: one folder per case
and stability.md, a Markdown table marking where the limitations the paper states (§8, and the
cost of §5.3) show in the numbers. With `--benchmarks-md PATH` the table also replaces the text
between the markers `<!-- stability:begin -->` and `<!-- stability:end -->` of that file (e.g.
BENCHMARKS.md); no other file outside `--out` is ever written.
"""

from __future__ import annotations

import statistics
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

STRESS_DIR = Path(__file__).resolve().parent.parent / "sessions" / "stress"
ERROR_THRESHOLD = 0.1  # |error| (colour units, max over channels) that counts a pixel as wrong
RECOVERY_DB = 1.0  # "recovered": within this many dB of the steady state
BEGIN, END = "<!-- stability:begin -->", "<!-- stability:end -->"
NOTES = "<!-- stability:notes (kept when the table is regenerated) -->"


@dataclass(frozen=True)
class Event:
    frame: int
    kind: str


@dataclass(frozen=True)
class Region:
    area: int  # pixels
    share: float  # of the image
    bbox: tuple[int, int, int, int] | None  # (row0, col0, row1, col1), end exclusive; None if empty


def all_methods() -> list[str]:
    """Every method key the registry knows, stratified n = 2, 3, 4 included (a new method shows up here)."""
    from workbench.methods import DEFAULT_METHODS, METHODS

    return list(DEFAULT_METHODS) + [k for k in METHODS if k not in DEFAULT_METHODS]


# {{{ events


def scene_events(scene: Any, frames: Iterable[int] | None = None) -> list[Event]:
    """The scene's events (derived and listed), sorted, inside `frames` when given.

    Anything without a camera (a replayed run's stand-in scene) has none."""
    out = {Event(int(f), k) for f, k in getattr(scene, "events", [])}
    cam = getattr(scene, "camera", None)
    if cam is not None and cam.motion.type == "cut":
        out.add(Event(int(cam.motion.f["at_frame"]), "cut"))
    for light in getattr(scene, "lights", []):
        if getattr(light, "switch_on_frame", None) is not None:
            out.add(Event(int(light.switch_on_frame), "light_on"))
    if frames is not None:
        fs = list(frames)
        lo, hi = (min(fs), max(fs)) if fs else (0, -1)
        out = {e for e in out if lo < e.frame <= hi}  # an event at the first frame is no change
    return sorted(out, key=lambda e: (e.frame, e.kind))


# }}}

# {{{ measures


def steady_state(psnr: dict[int, float], start: int, end: int | None = None) -> float | None:
    """Median PSNR of the last third (at least 3) of the measured frames in [start, end); None if
    fewer than 4 frames are measured there."""
    seg = [psnr[f] for f in sorted(psnr) if f >= start and (end is None or f < end)]
    if len(seg) < 4:
        return None
    return float(statistics.median(seg[-max(3, len(seg) // 3):]))


def recovery_frames(psnr: dict[int, float], event: int, end: int | None = None,
                    tol_db: float = RECOVERY_DB) -> tuple[int | None, float | None]:
    """(frames after `event` until the PSNR stays within tol_db of the steady state of [event, end),
    that steady state). (None, None) when too few frames are measured to tell.

    The PSNR is smoothed by a running median of 3 measured frames first (not at the segment's ends):
    amortized supersampling's PSNR swings by about 1 dB from frame to frame as it updates one
    subpixel buffer at a time, and one lucky or unlucky frame must not decide the count."""
    steady = steady_state(psnr, event, end)
    if steady is None:
        return None, None
    seg = [f for f in sorted(psnr) if f >= event and (end is None or f < end)]
    vals = [psnr[f] for f in seg]
    smooth = [float(np.median(vals[i - 1: i + 2])) if 0 < i < len(vals) - 1 else v for i, v in enumerate(vals)]
    ok = [v >= steady - tol_db for v in smooth]
    k = len(seg)
    while k > 0 and ok[k - 1]:
        k -= 1
    if k == len(seg):  # even the last measured frame is off its steady state: not recovered
        return None, steady
    return seg[k] - event, steady


def error_map(reference: np.ndarray, image: np.ndarray, smooth: int = 0) -> np.ndarray:
    """|image - reference| per pixel, the largest over channels, both clipped to [0, 1] as PSNR sees
    them; with smooth = r the signed error is first averaged over (2r+1)² pixels (edges clamped)."""
    d = np.clip(image, 0, 1).astype(np.float64) - np.clip(reference, 0, 1).astype(np.float64)
    if smooth > 0:
        from scipy.ndimage import uniform_filter

        size = (2 * smooth + 1, 2 * smooth + 1) + (1,) * (d.ndim - 2)
        d = uniform_filter(d, size=size, mode="nearest")
    d = np.abs(d)
    return d.max(axis=-1) if d.ndim == 3 else d


def largest_error_region(reference: np.ndarray, image: np.ndarray, threshold: float = ERROR_THRESHOLD,
                         smooth: int = 1) -> Region:
    """The biggest 8-connected region of pixels with |error| > threshold, the signed error averaged
    over 3×3 pixels first (smooth = 1): aliasing, whose error changes sign from pixel to pixel, then
    does not chain into one image-wide region, while a coherent error (a lag after a shading change,
    a ghost, a smear of an old view) stays whole."""
    from skimage.measure import label

    wrong = error_map(reference, image, smooth) > threshold
    if not wrong.any():
        return Region(0, 0.0, None)
    lab = label(wrong, connectivity=2)
    counts = np.bincount(lab.ravel())
    counts[0] = 0
    k = int(np.argmax(counts))
    rows, cols = np.nonzero(lab == k)
    return Region(int(counts[k]), float(counts[k]) / wrong.size,
                  (int(rows.min()), int(cols.min()), int(rows.max()) + 1, int(cols.max()) + 1))


def extra_eval_share(eval_map: np.ndarray | None) -> float | None:
    """Share of an eval map's evaluations that are extra (beyond one per pixel, §5.3); None without a map."""
    if eval_map is None:
        return None
    e = np.asarray(eval_map, np.float64)
    total = float(e.sum())
    return float((e - 1.0).clip(min=0).sum()) / total if total > 0 else 0.0


def extra_evals_outside(eval_map: np.ndarray, region: np.ndarray, margin: int = 2) -> int:
    """Extra evaluations at pixels farther than `margin` pixels (chessboard) from `region`."""
    from scipy.ndimage import binary_dilation

    grown = binary_dilation(region, np.ones((2 * margin + 1, 2 * margin + 1), bool)) if margin > 0 else region
    extra = (np.asarray(eval_map, np.float64) - 1.0).clip(min=0)
    return round(float(extra[~grown].sum()))


# }}}

# {{{ per method, from run rows


def method_summary(rows: list[Any], events: list[Event], end: int) -> dict[str, Any]:
    """The stability figures of one method's rows (workbench.run.FrameRow or anything alike)."""
    psnr = {r.frame: r.psnr for r in rows if r.psnr is not None}
    fl = [r.flicker for r in rows if r.flicker is not None and np.isfinite(r.flicker)]
    regions = [(r.error_region, r.frame) for r in rows if getattr(r, "error_region", None) is not None]
    first = min((r.frame for r in rows), default=0)
    extra = [r.extra_evals for r in rows if getattr(r, "extra_evals", None) is not None and r.frame != first]
    recovery = []
    for i, e in enumerate(events):
        seg_end = events[i + 1].frame if i + 1 < len(events) else end
        n, steady = recovery_frames(psnr, e.frame, seg_end)
        recovery.append({"event": e.kind, "frame": e.frame, "frames": n, "steady_psnr": steady})
    big = max(regions, key=lambda x: (x[0], -x[1])) if regions else (None, None)  # ties: the earliest frame
    return {
        "flicker_max": max(fl) if fl else None,
        "recovery": recovery,
        "error_region_max_px": big[0],
        "error_region_max_frame": big[1],
        "extra_eval_share_mean": float(statistics.fmean(extra)) if extra else None,
        "extra_eval_share_max": max(extra) if extra else None,
    }


def summary_lines(summary: dict[str, Any]) -> list[str]:
    """The printed form of a run summary's stability figures, one line per method."""
    w, h = summary["size"]
    out = []
    ev = ", ".join(f"{e['kind']}@{e['frame']}" for e in summary.get("events", [])) or "none"
    out.append(f"stability (events: {ev}; error region: 3×3-mean |error| > {ERROR_THRESHOLD:g}):")
    for key, m in summary["methods"].items():
        st = m.get("stability")
        if not st:
            continue
        parts = []
        for rec in st["recovery"]:
            n, steady = rec["frames"], rec["steady_psnr"]
            when = "? (too few frames)" if steady is None else "never" if n is None else f"{n} fr"
            parts.append(f"recovers from {rec['event']}@{rec['frame']} in {when}")
        if st["flicker_max"] is not None:
            parts.append(f"flicker max {st['flicker_max']:.4f}")
        if st["error_region_max_px"] == 0:
            parts.append("no error region")
        elif st["error_region_max_px"] is not None:
            parts.append(f"largest error region {st['error_region_max_px']} px "
                         f"({100 * st['error_region_max_px'] / (w * h):.1f} %) at frame {st['error_region_max_frame']}")
        if st["extra_eval_share_mean"] is not None:
            parts.append(f"extra evals {100 * st['extra_eval_share_mean']:.1f} %")
        out.append(f"  {key:10s} " + ("; ".join(parts) if parts else "-"))
    return out


def chart_png(result: Any) -> bytes:
    """Flicker and the largest error region per frame for every method, events marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from workbench.report import _png

    s = result.session
    events = scene_events(s.scene, s.frame_range)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for key in result.labels:
        rows = [r for r in result.rows if r.method == key]
        pts = [(r.frame, r.flicker) for r in rows if r.flicker is not None]
        if pts:
            axes[0].plot(*zip(*pts), marker=".", label=key)
        w, h = s.size
        pts = [(r.frame, 100 * r.error_region / (w * h)) for r in rows if getattr(r, "error_region", None) is not None]
        if pts:
            axes[1].plot(*zip(*pts), marker=".", label=key)
    for ax, label in ((axes[0], "flicker (RMS of frame-difference error)"),
                      (axes[1], f"largest region, 3×3-mean |error| > {ERROR_THRESHOLD:g} (% of image)")):
        for e in events:
            ax.axvline(e.frame, color="k", ls="--", lw=0.8)
            ax.annotate(e.kind, (e.frame, 1), xycoords=("data", "axes fraction"), fontsize=7, rotation=90,
                        va="top", ha="right")
        ax.set_xlabel("frame")
        ax.set_ylabel(label, fontsize=8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"{s.scene.name}: stability per frame")
    fig.tight_layout()
    data = _png(fig)
    plt.close(fig)
    return data


# }}}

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
    from workbench.report import write_atomic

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
    from workbench import session as sessions

    return [(Path(p), sessions.load(p)) for p in paths]


def report(paths: list[Path] | list[tuple[Path, Any]], out_dir: Path, benchmarks: Path | None,
           methods: list[str] | None = None, size: tuple[int, int] | None = None, frames: int | None = None,
           gt_samples: int | None = None, progress: bool = True) -> str:
    """Run every method on every stress case (paths, or (path, Session) pairs from load_sessions);
    write each run's reports under out_dir/<case>/, the table to out_dir/stability.md and, only if
    `benchmarks` names a file, into that file's Stability section."""
    from workbench import report as reports
    from workbench.methods.amortized import AmortizedSupersampling
    from workbench.run import run

    rows: list[dict[str, Any]] = []
    device, (w, h), frames_run, gt = None, (0, 0), 0, 0
    from workbench import session as sessions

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
        result = run(s, progress=progress, on_frame=on_frame)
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
    reports.write_atomic(out_dir / "stability.md", md.encode())
    if benchmarks is not None:
        write_section(benchmarks, md)
    return md


# }}}
