"""Stability where methods fail (SPEC §1, "test stability where methods fail"; the paper's §5.3, §8).

Pure measures over a run's per-frame rows and images, shown by `workbench run` (summary.json
"stability" per method, the printed summary, stability.png) and by the stability report
(workbench/experiments/stability.py):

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
"""

from __future__ import annotations

import statistics
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

ERROR_THRESHOLD = 0.1  # |error| (colour units, max over channels) that counts a pixel as wrong
RECOVERY_DB = 1.0  # "recovered": within this many dB of the steady state


@dataclass(frozen=True)
class Event:
    frame: int
    kind: str


@dataclass(frozen=True)
class Region:
    area: int  # pixels
    share: float  # of the image
    bbox: tuple[int, int, int, int] | None  # (row0, col0, row1, col1), end exclusive; None if empty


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
    """The stability figures of one method's rows (workbench.engine.results.FrameRow or anything alike)."""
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

# }}}
