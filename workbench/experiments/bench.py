"""`workbench bench`: every method and a sweep of its knob on the same frames, cost against quality.

Per session:

- `settings()`: every method of the session at the session's parameters, plus a sweep of its
  knob: jittered α (the paper picks the best by such a sweep, §7), stratified n = 2, 3, 4,
  amortized τ_b and, only where shading changes over time (else it has no residual and τ_ε does
  nothing), τ_ε; a method with no knob listed here (noaa, or one added later) runs at its
  session parameters. Each setting is a label (`amortized tau_b=0.1`), a method key and params.
- `run_settings()`: all settings of the session in ONE `workbench.engine.loop.run` call, frame by frame
  in balanced orders (`loop.interleaved`), so machine drift and the setting just before hit every
  setting alike; ground truth also at the frame
  before each quality frame, so flicker is measured. Repeated `repeats` times: ms are the median
  over repeats of each run's median over frames; quality is deterministic (same device, same
  seeds), and every repeat is checked to give the same PSNR and SSIM bit for bit.
- `run_setting()`: one setting of one session alone, a plain function (session, setting) -> rows
  that a worker process can be sent (its ms are then not interleaved with the others').

Writes, each file atomically: bench.csv and bench.md (one row per session and setting: PSNR,
SSIM, ꟻLIP (mean and worst frame), flicker, temporal error and lag, ms per frame as the sum of
the passes and as wall time, ms per pass, evaluations and rays per pixel, bytes of state kept
between frames and of device memory held in total, ratios to `noaa` and `ss4` of the same run,
the bars), one chart per session (`<session>_chart.png`: PSNR against ms per frame and against
evaluations per pixel, Pareto front) and beside it `<session>_flip_chart.png` (ꟻLIP against ms
per frame, Pareto front), and per session `<session>/summary.json` and `frames.csv`. The
profile (share of each pass in the amortized and ss4 frames) and the shader evaluation rate
(`workbench.experiments.kernel_rate`) are sections of bench.md; `workbench bench --profile`
writes them alone (profile.md, profile.csv), without ground truth, in seconds.
"""

from __future__ import annotations

import csv
import io
import json
import math
import statistics
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from workbench.core.errors import WorkbenchError
from workbench.core.files import SESSIONS_DIR, write_atomic
from workbench.engine.loop import JITTERED_SWEEP, interleaved, run, warm_up
from workbench.engine.loop import frames as loop_frames
from workbench.engine.methods import make_method, method_class
from workbench.engine.results import FrameRow, RunResult
from workbench.engine.session import Session
from workbench.io import report
from workbench.io.charts import png_bytes
from workbench.io.report import md_table

PAPER_BYTES_PER_PIXEL = 27e6 / (1024 * 768)  # §7: 27 MB extra at 1024×768 ≈ 34.3 B/px

# The knob of each method and the values swept besides the session's own (issue 6 part 1).
SWEEPS: dict[str, dict[str, tuple[float, ...]]] = {
    "jittered": {"alpha": JITTERED_SWEEP},
    "amortized": {"tau_b": (0.1, 0.15, 0.3, 0.5), "tau_e": (0.005, 0.01, 0.02, 0.05)},
    "taa": {"alpha": (0.05, 0.2)},
}
# Choices that are not a knob to sweep but change the cost: amortized with its two extra rays per
# pixel cast (exact at silhouettes) against the surfaces derived from the sample (the default).
# Where shading changes: the paper's colour buffers with the residual (shading = paper) beside the
# relit default; where there are silhouettes: the paper's edges (edges = off) beside the history, and
# the history without the silhouettes' fresh samples (silhouettes = off).
VARIANTS: dict[str, dict[str, tuple[str, ...]]] = {"amortized": {"points": ("cast",), "shading": ("paper",),
                                                                 "edges": ("off",), "silhouettes": ("off",)}}
STRATIFIED = ("ss2", "ss3", "ss4")
# `workbench bench` with no session: the paper's three brick motions (§7, Fig. 11).
DEFAULT_SESSIONS = [SESSIONS_DIR / f"brick_{m}.toml"
                    for m in ("pan", "rotate", "zoom")]
PASS_ORDER = ("rays", "raycast", "surface", "shade", "gather", "adaptive", "residual", "update", "resolve")


# {{{ settings


@dataclass(frozen=True)
class Setting:
    label: str  # the row's name: the method key, or "key param=value"
    key: str  # method key (noaa, jittered, ss3, amortized, ...)
    params: tuple[tuple[str, Any], ...] = ()  # the method's parameters, session values included

    @property
    def param_dict(self) -> dict[str, Any]:
        return dict(self.params)

    @property
    def is_default(self) -> bool:
        """The method at the session's own parameters (what `workbench run` renders)."""
        return self.label == self.key

    def as_tuple(self) -> tuple[str, str, dict[str, Any]]:
        return self.label, self.key, self.param_dict


def _is_stratified(key: str) -> bool:
    return key.startswith("ss") and key[2:].isdigit()


def settings(session: Session, sweep: bool = True) -> list[Setting]:
    """The session's methods at its parameters, then (sweep) each knob's other values."""
    keys = list(session.methods)
    if sweep and any(_is_stratified(k) for k in keys):
        first = next(i for i, k in enumerate(keys) if _is_stratified(k))
        rest = [k for k in keys if not _is_stratified(k)]
        strat = [k for k in keys if _is_stratified(k)] + [k for k in STRATIFIED if k not in keys]
        keys = rest[:first] + sorted(strat, key=lambda k: int(k[2:])) + rest[first:]
    out = []
    for key in keys:
        base = dict(session.params.get(key) or {})
        out.append(Setting(key, key, tuple(sorted(base.items()))))
        if not sweep:
            continue
        cls, _ = method_class(key)
        for name, values in SWEEPS.get(key, {}).items():
            if name not in cls.PARAMS:
                continue
            extra: dict[str, Any] = {}
            if key == "amortized" and name == "tau_e":
                # τ_ε bounds the paper's residual (§6): where shading changes and the default relights,
                # the sweep runs the paper's colour buffers (shading = paper), as §6.2 tunes them.
                shading, residual = base.get("shading", "auto"), base.get("residual", "auto")
                dynamic = session.scene.dynamic_shading
                relit = shading == "relight" or (shading == "auto" and dynamic)
                if relit and dynamic and residual != "off":
                    extra = {"shading": "paper"}
                elif relit or not (residual == "on" or (residual == "auto" and dynamic)):
                    continue  # no residual buffers: τ_ε changes nothing
            current = base.get(name, cls.PARAMS[name].default) if not extra else None
            for v in values:
                if v == current:
                    continue
                p = dict(base, **extra, **{name: v})
                label = " ".join(f"{k}={x}" for k, x in extra.items())
                out.append(Setting(f"{key} {label + ' ' if label else ''}{name}={v:g}", key, tuple(sorted(p.items()))))
        for name, choices in VARIANTS.get(key, {}).items():
            for v in choices:
                if key == "amortized" and name == "shading" and not session.scene.dynamic_shading:
                    continue  # static shading: both modes keep the colour buffers
                if key == "amortized" and name in ("edges", "silhouettes") and len(session.scene.objects) < 2:
                    continue  # one object: no silhouettes between objects to resolve
                if name in cls.PARAMS and v != base.get(name, cls.PARAMS[name].default):
                    p = dict(base, **{name: v})
                    out.append(Setting(f"{key} {name}={v}", key, tuple(sorted(p.items()))))
    return out


# }}}


# {{{ running


def run_setting(session: Session, setting: Setting, progress: bool = False) -> list[FrameRow]:
    """One setting of one session on its own: its per-frame rows (the unit to farm out)."""
    return run(session, progress=progress, settings=[setting.as_tuple()], flicker_pairs=True).rows


@dataclass
class SessionBench:
    name: str
    session: Session
    settings: list[Setting]
    runs: list[RunResult] = field(default_factory=list)
    deterministic: bool = True  # every repeat gave the same PSNR/SSIM per frame


def run_settings(name: str, session: Session, sets: list[Setting], repeats: int = 1,
                 progress: bool = True, client: Any = None, farm_out: bool = False) -> SessionBench:
    """All settings in one interleaved run, `repeats` times; checks that quality repeats exactly.
    `client` (a Dask client) only computes missing ground truth (workbench.engine.loop.run): the settings
    themselves render here, interleaved, so their ms stay comparable; with `farm_out` each setting
    is one task instead (workbench.scale.distributed.run_settings: same quality, ms not interleaved)."""
    sb = SessionBench(name, session, sets)
    for rep in range(repeats):
        if progress:
            print(f"bench {name}: run {rep + 1} of {repeats}, {len(sets)} settings", file=sys.stderr)
        if client is not None and farm_out:
            from workbench.scale.distributed import run_settings as run_on_cluster

            sb.runs.append(run_on_cluster(session, [s.as_tuple() for s in sets], client, progress=progress))
            continue
        from workbench.scale.distributed import DaskFarm

        sb.runs.append(run(session, progress=progress, settings=[s.as_tuple() for s in sets], flicker_pairs=True,
                           farm=DaskFarm(client) if client is not None else None))
    q0 = [(r.method, r.frame, r.psnr, r.ssim, r.flicker) for r in sb.runs[0].rows]
    sb.deterministic = all([(r.method, r.frame, r.psnr, r.ssim, r.flicker) for r in res.rows] == q0
                           for res in sb.runs[1:])
    return sb


def _fmean(v: list[float | None]) -> float | None:
    v = [x for x in v if x is not None and math.isfinite(x)]
    return float(statistics.fmean(v)) if v else None


def run_median(runs: list[list[Any]], value: Any) -> float:
    """The median over runs of each run's median of value(item): how cost is reported over repeats."""
    return statistics.median(statistics.median(value(x) for x in run) for run in runs)


def paired_ratio(runs_a: list[dict[int, float]], runs_b: list[dict[int, float]]) -> tuple[float, float, float] | None:
    """A method's cost over another's, frame by frame: per run the median over the frames both
    rendered of a(t) / b(t), then (median, lowest, highest) over the runs; None without such frames.

    An interleaved run renders frame t of every method back to back, so a(t) and b(t) meet the
    same load. The ratio of the two methods' medians does not pair them: when the machine's load
    changes part way through a run, each median can fall on a different side of the change.
    Measured on brick pan (512×384, PoCL): frames 7-17 of 24 about 1.6× slower for both methods;
    the medians' ratio was 1.32, the median of the frames' ratios 1.24."""
    per_run = []
    for a, b in zip(runs_a, runs_b):
        r = [a[t] / b[t] for t in a if t in b and b[t] > 0]
        if r:
            per_run.append(statistics.median(r))
    if not per_run:
        return None
    return statistics.median(per_run), min(per_run), max(per_run)


def ratio_columns(rows: list[dict[str, Any]], frame_costs: dict[tuple[str, str], list[dict[int, float]]]) -> None:
    """Set each row's × noaa and × ss4: `{ms,wall}_vs_{ref}` frame by frame (paired_ratio, from
    frame_costs[(method, "ms" or "wall")], one {frame: cost} per run), `ms_vs_{ref}_lo`/`_hi` (its
    lowest and highest run) and `{ms,wall}_vs_{ref}_of_medians` (the ratio of the median columns)."""
    by = {r["method"]: r for r in rows}
    for r in rows:
        for ref in ("noaa", "ss4"):
            b = by.get(ref)
            for col, median_col in (("ms", "ms_per_frame"), ("wall", "wall_ms_per_frame")):
                pr = paired_ratio(frame_costs[(r["method"], col)], frame_costs[(ref, col)]) if b else None
                med, lo, hi = pr if pr else (None, None, None)
                r[f"{col}_vs_{ref}"] = med
                if col == "ms":
                    r[f"ms_vs_{ref}_lo"], r[f"ms_vs_{ref}_hi"] = lo, hi
                r[f"{col}_vs_{ref}_of_medians"] = r[median_col] / b[median_col] if b and b[median_col] else None


def bench_rows(sb: SessionBench) -> list[dict[str, Any]]:
    """One row per setting: quality from the first run, cost as medians over runs of per-run medians."""
    w, h = sb.session.size
    npx = w * h
    rows = []
    for s in sb.settings:
        per_run = [[r for r in res.rows if r.method == s.label] for res in sb.runs]
        first = per_run[0]
        ms_runs = [statistics.median(r.ms for r in rr) for rr in per_run]
        dev = max((res.device_bytes[s.label] for res in sb.runs if s.label in res.device_bytes), default=None)
        passes = sorted({p for rr in per_run for r in rr for p in r.passes},
                        key=lambda p: (PASS_ORDER.index(p) if p in PASS_ORDER else len(PASS_ORDER), p))
        row: dict[str, Any] = {
            "session": sb.name, "method": s.label, "key": s.key,
            "params": " ".join(f"{k}={v}" for k, v in s.params), "default": s.is_default,
            "psnr": _fmean([r.psnr for r in first]), "psnr_min": min((r.psnr for r in first if r.psnr is not None),
                                                                    default=None),
            "ssim": _fmean([r.ssim for r in first]), "flicker": _fmean([r.flicker for r in first]),
            "flip": _fmean([r.flip for r in first]),
            "flip_max": max((r.flip for r in first if r.flip is not None), default=None),
            "temporal_error": _fmean([r.temporal_error for r in first]),
            "lag_frames": _fmean([r.lag_frames for r in first]),
            "ms_per_frame": statistics.median(ms_runs), "ms_min_run": min(ms_runs), "ms_max_run": max(ms_runs),
            "wall_ms_per_frame": run_median(per_run, lambda r: r.wall_ms),
            "evals_per_pixel": statistics.fmean(r.evals_mean for r in first),
            "evals_per_pixel_max": max(r.evals_max for r in first),
            "rays_per_pixel": statistics.fmean(r.rays_per_pixel for r in first),
            "state_bytes": sb.runs[0].state_bytes[s.label],
            "state_bytes_per_pixel": sb.runs[0].state_bytes[s.label] / npx,
            "device_bytes": dev,
            "device_bytes_per_pixel": None if dev is None else dev / npx,
            "repeats": len(sb.runs), "deterministic": sb.deterministic,
        }
        for p in passes:
            row[f"ms_{p}"] = run_median(per_run, lambda r, p=p: r.passes.get(p, 0.0))
        rows.append(row)
    costs = {(s.label, col): [{r.frame: getattr(r, attr) for r in res.rows
                               if r.method == s.label and getattr(r, attr) is not None} for res in sb.runs]
             for s in sb.settings for col, attr in (("ms", "ms"), ("wall", "wall_ms"))}
    ratio_columns(rows, costs)
    return rows


# }}}


# {{{ bars and the Pareto front


def pareto(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the points no other point beats on both cost (lower) and quality (higher), by cost."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], -points[i][1]))
    front, best = [], -float("inf")
    for i in order:
        if points[i][1] > best:
            front.append(i)
            best = points[i][1]
    return front


def dominated_by(point: tuple[float, float], others: list[tuple[float, float]]) -> list[int]:
    """Indices of the others that are at least as cheap and as good as `point`, and strictly one of them."""
    c, q = point
    return [i for i, (oc, oq) in enumerate(others) if oc <= c and oq >= q and (oc < c or oq > q)]


def bars(rows: list[dict[str, Any]]) -> list[str]:
    """The amortized method's bars, each line 'PASS'/'FAIL'/'INFO'/'NOT TESTED' with the numbers.

    Every bar is stated as it was checked, and a bar the rows cannot check (no ss4 or no jittered
    setting in a session, too few sessions, one run only) says NOT TESTED and why, never PASS.
    Issue 6: on or beyond the Pareto front of every other method (both charts), at least 8× faster
    than ss4 per frame and at most 1.5× noaa (both as the sum of passes and as wall time). Earlier
    bars: ≥ jittered (best α of the sweep) + 2 dB; ≥ ss4 on at least two thirds of the sessions,
    checked only on 3 sessions or more (the paper's 2 of 3); ≤ 1.2 evals/px on every session
    (no session is exempt by its name); ≤ the paper's 34 B/px of state; the same quality in every
    repeat. Device memory in total (the state and the per-frame buffers the method holds) is INFO.
    """
    out = []
    sessions = list(dict.fromkeys(r["session"] for r in rows))
    beats_ss4 = n_ss4 = 0
    for s in sessions:
        srows = [r for r in rows if r["session"] == s]
        by = {r["method"]: r for r in srows}
        a, s4 = by.get("amortized"), by.get("ss4")
        if not a:
            out.append(f"NOT TESTED {s}: the amortized bars (no amortized setting in this session)")
            continue
        jit = [r for r in srows if r["key"] == "jittered" and r["psnr"] is not None]
        if jit and a["psnr"] is not None:
            j = max(jit, key=lambda r: r["psnr"])
            d = a["psnr"] - j["psnr"]
            out.append(f"{'PASS' if d >= 2 else 'FAIL'} {s}: amortized - jittered (best of {len(jit)}, "
                       f"{j['params'] or 'default'}) = {d:+.2f} dB (bar +2)")
        else:
            out.append(f"NOT TESTED {s}: amortized - jittered >= +2 dB ("
                       + ("no jittered setting" if not jit else "amortized has no PSNR") + ")")
        if s4 and a["psnr"] is not None and s4["psnr"] is not None:
            d = a["psnr"] - s4["psnr"]
            beats_ss4 += d >= 0
            n_ss4 += 1
            out.append(f"INFO {s}: amortized - ss4 = {d:+.2f} dB")
        # §6.2: "we simply select τ_ε that achieves the best PSNR": the default beside the best setting.
        amo = [r for r in srows if r["key"] == "amortized" and r["psnr"] is not None]
        if len(amo) > 1 and a["psnr"] is not None:
            b = max(amo, key=lambda r: r["psnr"])
            out.append(f"INFO {s}: amortized default {a['psnr']:.2f} dB; best of {len(amo)} settings "
                       f"{b['psnr']:.2f} dB ({b['params'] or 'default'})")
        e = a["evals_per_pixel"]
        out.append(f"{'PASS' if e <= 1.2 else 'FAIL'} {s}: {e:.3f} evals/px (bar 1.2)")
        for col, what in (("ms", "sum of passes"), ("wall", "wall time")):
            v = a.get(f"{col}_vs_ss4")
            if v is not None:
                out.append(f"{'PASS' if v <= 1 / 8 else 'FAIL'} {s}: {1 / v:.1f}x faster than ss4 per frame, "
                           f"{what}, median of the frame-by-frame ratios (bar 8x)")
            else:
                out.append(f"NOT TESTED {s}: 8x faster than ss4 per frame, {what} (no ss4 in this session)")
            v = a.get(f"{col}_vs_noaa")
            if v is not None:
                out.append(f"{'PASS' if v <= 1.5 else 'FAIL'} {s}: {v:.2f}x noaa's frame time, {what}, median of the "
                           f"frame-by-frame ratios (bar 1.5)")
            else:
                out.append(f"NOT TESTED {s}: at most 1.5x noaa's frame time, {what} (no noaa in this session)")
        others = [r for r in srows if r["key"] != "amortized" and r["psnr"] is not None]
        for cost, what in (("ms_per_frame", "ms per frame"), ("evals_per_pixel", "evals per pixel")):
            if not others or a["psnr"] is None:
                out.append(f"NOT TESTED {s}: amortized on or beyond the Pareto front of the other methods, PSNR "
                           f"against {what} (" + ("no other method" if not others else "amortized has no PSNR")
                           + ")")
                continue
            dom = dominated_by((a[cost], a["psnr"]), [(r[cost], r["psnr"]) for r in others])
            names = ", ".join(others[i]["method"] for i in dom)
            out.append(f"{'PASS' if not dom else 'FAIL'} {s}: amortized on or beyond the Pareto front of the "
                       f"{len(others)} other settings, PSNR against {what}"
                       + (f" (dominated by {names})" if dom else ""))
        b = a["state_bytes_per_pixel"]
        out.append(f"{'PASS' if b <= PAPER_BYTES_PER_PIXEL else 'FAIL'} {s}: {b:.1f} B/px of state kept between "
                   f"frames (paper {PAPER_BYTES_PER_PIXEL:.1f})")
        total = a.get("device_bytes_per_pixel")
        if total is not None:
            out.append(f"INFO {s}: {total:.1f} B/px of device memory held by the method in total "
                       f"({b:.1f} of it state, {total - b:.1f} per-frame buffers; no bar)")
        reps = int(a.get("repeats") or 1)
        if reps < 2:
            out.append(f"NOT TESTED {s}: the same quality in every repeat (1 run; --repeats 2 or more)")
        else:
            out.append(f"{'PASS' if a.get('deterministic', True) else 'FAIL'} {s}: the same PSNR, SSIM and flicker "
                       f"bit for bit in all {reps} repeats")
    need = math.ceil(2 * n_ss4 / 3)
    if n_ss4 >= 3:
        out.append(f"{'PASS' if beats_ss4 >= need else 'FAIL'} amortized >= ss4 on {beats_ss4} of {n_ss4} sessions "
                   f"(bar {need} of {n_ss4}: two thirds)")
    else:
        out.append(f"NOT TESTED amortized >= ss4 on two thirds of the sessions (needs 3 sessions with both measured, "
                   f"has {n_ss4}" + (f"; amortized >= ss4 on {beats_ss4} of {n_ss4}" if n_ss4 else "") + ")")
    return out


# }}}


# {{{ tables and charts

TABLE = [("session", "session"), ("method", "setting"), ("psnr", "PSNR dB"), ("ssim", "SSIM"),
         ("flip", "FLIP"), ("flicker", "flicker"), ("ms_per_frame", "ms/frame"), ("wall_ms_per_frame", "wall ms"),
         ("ms_vs_noaa", "× noaa"), ("ms_vs_ss4", "× ss4"), ("evals_per_pixel", "evals/px"),
         ("rays_per_pixel", "rays/px"), ("state_bytes_per_pixel", "state B/px"),
         ("device_bytes_per_pixel", "device B/px")]


def pass_table(rows: list[dict[str, Any]], methods: tuple[str, ...] = ("amortized", "ss4", "noaa")) -> str:
    """Per session, ms of each pass and its share of the frame (sum of passes) for the given methods."""
    lines = []
    for r in rows:
        if r["method"] not in methods:
            continue
        total = r["ms_per_frame"]
        for p in [k[3:] for k in r if k.startswith("ms_") and k[3:] in PASS_ORDER]:
            lines.append([r["session"], r["method"], p, r[f"ms_{p}"], 100 * r[f"ms_{p}"] / total])
        lines.append([r["session"], r["method"], "all passes", total, 100.0])
        host = r["wall_ms_per_frame"] - total
        lines.append([r["session"], r["method"], "host, outside passes", host, 100 * host / total])
    return md_table(["session", "method", "pass", "ms", "% of passes"], lines)


RATIO_NOTE = ("× noaa and × ss4: each frame's sum of passes (wall time likewise) against the same frame of noaa "
              "(ss4) rendered beside it in the interleaved run, the median of those ratios, median over the runs "
              "(paired_ratio); ms/frame is each setting's own median, so the ratio of two ms/frame figures can differ.")


def markdown(rows: list[dict[str, Any]], bar_lines: list[str], rate: dict[str, Any] | None = None) -> str:
    parts = [md_table([h for _, h in TABLE], [[r[c] for c, _ in TABLE] for r in rows]), "", RATIO_NOTE, "",
             "\n".join(f"- {b}" for b in bar_lines), "", "## Per-pass profile", "", pass_table(rows)]
    if rate:
        parts += ["## Shader evaluation rate", "", rate_markdown(rate)]
    return "\n".join(parts) + "\n"


def rows_csv(rows: list[dict[str, Any]]) -> bytes:
    cols: list[str] = []
    for r in rows:
        cols += [c for c in r if c not in cols]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n", restval="")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if v is None else (f"{v:.6g}" if isinstance(v, float) else v)) for k, v in r.items()})
    return buf.getvalue().encode()


METHOD_COLORS = {"noaa": "tab:gray", "jittered": "tab:blue", "ss": "tab:green", "amortized": "tab:red",
                 "taa": "tab:purple"}


def _color(key: str) -> str:
    return METHOD_COLORS.get("ss" if _is_stratified(key) else key, "tab:olive")


def _near(a: tuple[float, float], b: tuple[float, float], ax) -> bool:
    """Two points closer on the axes than a label's size (x log, y linear): label only one."""
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    dx = abs(math.log10(a[0]) - math.log10(b[0])) / max(math.log10(x1 / x0), 1e-9)
    dy = abs(a[1] - b[1]) / max(y1 - y0, 1e-9)
    return dx < 0.06 and dy < 0.035


def chart_png(name: str, rows: list[dict[str, Any]]) -> bytes:
    """PSNR against ms per frame (log) and against evaluations per pixel (log): one point per
    method and setting, coloured by method, the session's own settings ringed and named, each
    knob sweep joined in order of its value, the Pareto front over all points drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in rows if r["psnr"] is not None and math.isfinite(r["psnr"])]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6))
    for ax, cost, label in ((axes[0], "ms_per_frame", "ms per frame (log)"),
                            (axes[1], "evals_per_pixel", "shader evaluations per pixel (log)")):
        pts = [(r[cost], r["psnr"]) for r in rows]
        front = pareto(pts)
        ax.plot([pts[i][0] for i in front], [pts[i][1] for i in front], "k--", lw=1, zorder=1, label="Pareto front")
        for key in dict.fromkeys(r["key"] for r in rows):  # each knob sweep as a thin line
            sweep = [r for r in rows if r["key"] == key]
            if len(sweep) > 2 and not _is_stratified(key):
                by_knob: dict[str, list[dict[str, Any]]] = {}
                for r in sweep[1:]:
                    by_knob.setdefault(r["method"].split(" ", 1)[1].split("=")[0], []).append(r)
                for knob, rs in by_knob.items():
                    if knob not in SWEEPS.get(key, {}):
                        continue  # a variant (VARIANTS), not a knob: a point, no line
                    rs = sorted(rs + [sweep[0]], key=lambda r: _knob_value(r, knob))
                    ax.plot([r[cost] for r in rs], [r["psnr"] for r in rs], "-", lw=0.6, color=_color(key), zorder=2)
        _draw_settings(ax, rows, pts)
        ax.set_xlabel(label)
        ax.set_ylabel("PSNR (dB)")
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(fontsize=7, loc="lower right")
    fig.suptitle(f"{name}: quality against cost (ringed: session settings; small: knob sweeps)", fontsize=10)
    fig.tight_layout()
    data = png_bytes(fig)
    plt.close(fig)
    return data


def _draw_settings(ax, rows: list[dict[str, Any]], pts: list[tuple[float, float]]) -> None:
    """One point per setting on a log-ms axis, coloured by method, the session's own settings ringed
    and named first, the others by their knob where there is room (both charts)."""
    import matplotlib
    from matplotlib.ticker import LogLocator, ScalarFormatter

    seen = set()
    for r, (x, y) in zip(rows, pts):
        key = "ss" if _is_stratified(r["key"]) else r["key"]
        ax.scatter([x], [y], s=46 if r["default"] else 16, color=_color(r["key"]), zorder=4 if r["default"] else 3,
                   edgecolors="k" if r["default"] else "none", linewidths=0.8,
                   label=(key if key != "ss" else "ssN") if key not in seen else None)
        seen.add(key)
    ax.set_xscale("log")
    ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.margins(x=0.08, y=0.08)
    ax.autoscale_view()
    placed: list[tuple[float, float]] = []
    for r, (x, y) in sorted(zip(rows, pts), key=lambda rp: not rp[0]["default"]):  # session settings first
        if any(_near((x, y), q, ax) for q in placed):
            continue
        placed.append((x, y))
        text = r["method"] if r["default"] else r["method"].split(" ", 1)[1]
        ax.annotate(text, (x, y), textcoords="offset points", xytext=(4, 3), fontsize=7 if r["default"] else 6,
                    color="k" if r["default"] else "0.35")


def flip_chart_png(name: str, rows: list[dict[str, Any]]) -> bytes:
    """ꟻLIP (lower is better) against ms per frame (log), beside chart_png's PSNR: one point per
    method and setting, coloured by method, the session's own settings ringed and named, the
    Pareto front (no other setting both cheaper and of lower ꟻLIP) drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in rows if r.get("flip") is not None and math.isfinite(r["flip"])]
    fig, ax = plt.subplots(figsize=(6.2, 4.6))
    pts = [(r["ms_per_frame"], r["flip"]) for r in rows]
    front = pareto([(x, -y) for x, y in pts])
    ax.plot([pts[i][0] for i in front], [pts[i][1] for i in front], "k--", lw=1, zorder=1, label="Pareto front")
    _draw_settings(ax, rows, pts)
    ax.set_xlabel("ms per frame (log)")
    ax.set_ylabel("FLIP (mean, LDR; lower is better)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title(f"{name}: FLIP against cost", fontsize=10)
    fig.tight_layout()
    data = png_bytes(fig)
    plt.close(fig)
    return data


def _knob_value(r: dict[str, Any], knob: str) -> float:
    for part in str(r["params"] or "").split():
        k, _, v = part.partition("=")
        if k == knob:
            return float(v)
    return float(method_class(r["key"])[0].PARAMS[knob].default)  # the session left it at the default


def _write_session(out_dir: Path, sb: SessionBench) -> None:
    res = sb.runs[0]
    summary = res.summary()
    summary["repeats"] = len(sb.runs)
    summary["deterministic"] = sb.deterministic
    write_atomic(out_dir / sb.name / "summary.json",
                        json.dumps(report.jsonable(summary), indent=2, allow_nan=False).encode())
    write_atomic(out_dir / sb.name / "frames.csv", report.frames_csv(res))


def bench(sessions: list[tuple[str, Session]], out_dir: Path, progress: bool = True, repeats: int = 1,
          sweep: bool = True, rate: bool = True, client: Any = None, farm_out: bool = False) -> list[str]:
    """Every session's settings, interleaved and repeated; writes the tables and charts, returns the bar lines."""
    if repeats < 1:
        raise WorkbenchError("must be at least 1", field="--repeats")
    rows: list[dict[str, Any]] = []
    files: dict[str, bytes] = {}
    rate_result = None
    for name, s in sessions:
        sb = run_settings(name, s, settings(s, sweep), repeats, progress, client, farm_out)
        session_rows = bench_rows(sb)
        _write_session(out_dir, sb)
        files[f"{name}_chart.png"] = chart_png(name, session_rows)
        files[f"{name}_flip_chart.png"] = flip_chart_png(name, session_rows)
        rows += session_rows
        if rate and rate_result is None:
            from workbench.experiments.kernel_rate import shader_rate

            rate_result = shader_rate(s, session_rows)
    bar_lines = bars(rows)
    files["bench.csv"] = rows_csv(rows)
    files["bench.md"] = markdown(rows, bar_lines, rate_result).encode()
    for fname, data in files.items():
        write_atomic(out_dir / fname, data)
    return bar_lines


def profile_frames(session: Session, keys: tuple[str, ...] = ("noaa", "ss4", "amortized"), frames: int | None = None,
                   progress: bool = True, repeats: int = 1) -> list[dict[str, Any]]:
    """Per-pass medians of `keys` at the session's parameters over its frames, no ground truth:
    the same interleaved loop as `run` (warm-up frame, then reset), timing only. With `repeats`
    the loop runs that many times (every method reset before each) and each figure is the median
    over the runs of its per-run median, as `bench` reports its settings' cost."""
    from workbench.engine.render import Renderer

    w, h = session.size
    r = Renderer(session.scene, w, h)
    methods = {k: make_method(k, r, session.params.get(k), seed=session.seed) for k in keys}
    warm_up(methods, session.start)
    frame_range = list(session.frame_range)[: frames or None]
    runs: list[dict[str, list[tuple[float, float, dict[str, float], float, int]]]] = []
    for rep in range(repeats):
        if rep:
            for m in methods.values():
                m.reset()
        per: dict[str, list[tuple[float, float, dict[str, float], float, int]]] = {k: [] for k in keys}
        for job in loop_frames(methods, interleaved(list(keys), frame_range)):
            out = job.out
            per[job.label].append((out.ms_total, job.wall_ms, out.ms, float(out.evals.mean()), job.frame))
            if progress:
                print(f"profile run {rep + 1} of {repeats}, frame {job.frame}", file=sys.stderr, end="\r")
        runs.append(per)

    rows = []
    for k in keys:
        row: dict[str, Any] = {"session": session.name or "session", "method": k, "key": k, "repeats": repeats,
                               "ms_per_frame": run_median([per[k] for per in runs], lambda x: x[0]),
                               "wall_ms_per_frame": run_median([per[k] for per in runs], lambda x: x[1]),
                               "evals_per_pixel": statistics.fmean(x[3] for x in runs[0][k])}
        names = {p for per in runs for x in per[k] for p in x[2]}
        for p in sorted(names, key=lambda p: PASS_ORDER.index(p) if p in PASS_ORDER else 99):
            row[f"ms_{p}"] = run_median([per[k] for per in runs], lambda x, p=p: x[2].get(p, 0.0))
        rows.append(row)
    # × noaa and × ss4 frame by frame, with the lowest and highest run (what the machine's noise does)
    ratio_columns(rows, {(k, col): [{x[4]: x[i] for x in per[k]} for per in runs]
                         for k in keys for col, i in (("ms", 0), ("wall", 1))})
    return rows


def profile(sessions: list[tuple[str, Session]], out_dir: Path, progress: bool = True,
            frames: int | None = None, repeats: int = 1) -> str:
    """`workbench bench --profile`: the per-pass profile and the shader rate, no ground truth;
    `repeats` interleaved runs of each session's frames (ms: medians over the runs of per-run medians)."""
    from workbench.experiments.kernel_rate import shader_rate

    rows, parts = [], []
    for name, s in sessions:
        keys = tuple(k for k in ("noaa", "ss4", "amortized") if k in s.methods or k in ("noaa", "ss4"))
        srows = profile_frames(s, keys, frames, progress, repeats)
        for r in srows:
            r["session"] = name
        rows += srows
        w, h = s.size
        ratio = [r for r in srows if r["method"] == "amortized"]
        parts.append(f"### {name} at {w}×{h}\n")
        parts.append(md_table(["method", "ms/frame (passes)", "wall ms", "× noaa", "× ss4", "evals/px"],
                              [[r["method"], r["ms_per_frame"], r["wall_ms_per_frame"], r["ms_vs_noaa"],
                                r["ms_vs_ss4"], r["evals_per_pixel"]] for r in srows]))
        parts.append(pass_table(srows))
        if ratio:
            a = ratio[0]
            spread = (f" Run by run: {a['ms_vs_noaa_lo']:.2f}–{a['ms_vs_noaa_hi']:.2f}× noaa, "
                      f"1/{1 / a['ms_vs_ss4_hi']:.1f}–1/{1 / a['ms_vs_ss4_lo']:.1f} of ss4."
                      if repeats > 1 and a["ms_vs_ss4_lo"] else "")
            runs = f"{repeats} interleaved run{'s' if repeats > 1 else ''}"
            parts.append(f"amortized: {a['ms_vs_noaa']:.2f}× noaa, 1/{1 / a['ms_vs_ss4']:.1f} of ss4 "
                         f"(sums of passes, frame by frame: each frame against the same frame of noaa and of ss4 "
                         f"rendered beside it, the median of those ratios; median of {runs}).{spread} "
                         f"The ratio of the ms/frame medians: {a['ms_vs_noaa_of_medians']:.2f}× noaa, "
                         f"1/{1 / a['ms_vs_ss4_of_medians']:.1f} of ss4.\n")
        parts.append("Shader evaluation rate:\n\n" + rate_markdown(shader_rate(s, srows)))
    from workbench.engine.devices import describe

    md = f"Device: {describe()}\n\n" + "\n".join(parts)
    write_atomic(out_dir / "profile.csv", rows_csv(rows))
    write_atomic(out_dir / "profile.md", md.encode())
    return md


def rate_markdown(rate: dict[str, Any]) -> str:
    from workbench.experiments.kernel_rate import rate_table

    return rate_table(rate)


# }}}
