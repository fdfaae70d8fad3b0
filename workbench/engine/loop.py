"""The frame loop: every method over the same frames, each keeping its own history.

One loop serves `workbench run`, the bench, the profile and the GUI's render process:

- `warm_up`: each method renders one frame, then resets, so OpenCL JIT time is not charged to
  its first frame;
- `interleaved`: every method renders frame t before any renders t + 1, in orders balanced so that
  machine drift (a shared 2-core machine) and the method rendered just before hit all alike;
- `frames`: renders the (label, t) jobs it is given and yields each output with its host time.

`run` adds ground truth and metrics on top, and feeds sinks (a recording, a GUI, a test):
quality (PSNR, SSIM, ꟻLIP, flicker) on the frames t with (t - start) % quality_every == 0, the
same frames for every method; temporal error and lag (analysis/metrics.py) on the pairs (t - 1, t)
of those frames, the ground truth of t - 1 rendered for them; cost (ms per pass, evaluations and
rays per pixel, memory) on every frame. Memory is two figures per method: `state_bytes`, the state
it carries from frame to frame, and `device_bytes`, all the device memory it holds (state and
per-frame buffers, the most over the frames); the renderer's own buffers, shared by all methods,
are `renderer_device_bytes`.
"""

from __future__ import annotations

import statistics
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from tqdm import tqdm

from workbench.analysis import flip, metrics, stability
from workbench.core.errors import WorkbenchError
from workbench.engine.groundtruth import GroundTruth
from workbench.engine.methods import FrameOutput, Method, make_method
from workbench.engine.methods.base import held_device_bytes
from workbench.engine.render import Renderer
from workbench.engine.results import FrameRow, RunResult
from workbench.engine.session import Session

# {{{ the loop


def warm_up(methods: dict[str, Method], t: int) -> None:
    """Each method renders frame t once (JIT-compiles every kernel it uses), then resets."""
    for m in methods.values():
        m.render(t)
        m.reset()


def balanced_orders(n: int) -> list[list[int]]:
    """Orders of 0..n-1, one per frame in turn, in which every method comes right after every other
    equally often, and at every position equally often: a Williams design (a Latin square balanced
    for carryover; for odd n with its mirror image, 2n rows). Why: a method's frame costs more right
    after a heavy one (brick pan at 512×384, 24 frames: amortized 1.35× noaa right after ss4 against
    1.25× elsewhere, ss3 +4 %: its caches cold). Reversing every other frame, as before, put the same
    two methods after ss4 in every frame. For n = 2 this is that order: forward, then reversed."""
    if n < 1:
        return [[]]
    first = [0] + [(j + 1) // 2 if j % 2 else n - j // 2 for j in range(1, n)]  # 0, 1, n-1, 2, n-2, ...
    rows = [[(x + r) % n for x in first] for r in range(n)]
    return rows + [row[::-1] for row in rows] if n % 2 else rows


def interleaved(labels: list[str], frames: Iterable[int]) -> Iterator[tuple[str, int]]:
    """(label, t): every method at frame t before any at t + 1, frame n in order n of
    `balanced_orders`, so that neither machine drift nor the method rendered just before favours one."""
    rows = balanced_orders(len(labels))
    for n, t in enumerate(frames):
        yield from ((labels[i], t) for i in rows[n % len(rows)])


@dataclass
class Rendered:
    label: str
    frame: int
    out: FrameOutput
    wall_ms: float  # the whole render(t) call on the host, passes and host work alike


def frames(methods: dict[str, Method], jobs: Iterable[tuple[str, int]]) -> Iterator[Rendered]:
    """Render each (label, t) job with that method, timed on the host."""
    for key, t in jobs:
        t0 = time.perf_counter()
        out = methods[key].render(t)
        yield Rendered(key, t, out, (time.perf_counter() - t0) * 1e3)


# }}}

# {{{ sinks and farms


@dataclass
class Sink:
    """What `run` feeds as it goes; each hook optional.

    groundtruth(t, image); output(label, t, out) as each output renders; row(label, t, out, row,
    state_bytes) with its metrics (a recording)."""

    groundtruth: Callable[[int, np.ndarray], None] | None = None
    output: Callable[[str, int, FrameOutput], None] | None = None
    row: Callable[[str, int, FrameOutput, FrameRow, int], None] | None = None


class Farm(Protocol):
    """Where ground truth and the jittered sweep can be computed elsewhere (workbench.scale: Dask)."""

    def groundtruth_frames(self, session: Session, frames: list[int], gt: GroundTruth,
                           progress: bool) -> dict[int, float]: ...  # frame -> ms, the cache filled

    def sweep_jittered(self, session: Session, refs: dict[int, np.ndarray],
                       progress: bool) -> dict[float, float]: ...


# }}}

# {{{ run: ground truth, the loop, metrics


def quality_frames(session: Session) -> list[int]:
    """Frames measured against ground truth: every quality_every-th from quality_start (or the first frame)."""
    first = session.start if session.quality_start is None else session.quality_start
    out = [t for t in session.frame_range if t >= first and (t - first) % session.quality_every == 0]
    if not out:
        raise WorkbenchError(f"no frame of {session.start}..{session.start + session.frames - 1} is measured "
                             f"(quality_start {first})", file=session.source, field="quality_start")
    return out


JITTERED_SWEEP = (0.05, 0.1, 0.15, 0.2, 0.3, 0.5)


def sweep_jittered_alpha(session: Session, r: Renderer, refs: dict[int, np.ndarray],
                         alphas: tuple[float, ...] = JITTERED_SWEEP) -> dict[float, float]:
    """Mean PSNR of `jittered` for each α over the session's quality frames (the paper picks the best, §7)."""
    out = {}
    params = dict(session.params.get("jittered", {}))
    for a in alphas:
        params["alpha"] = a
        m = make_method("jittered", r, params, seed=session.seed)
        ps = [metrics.psnr(refs[t], m.render(t).color) if t in refs else None for t in session.frame_range]
        out[a] = float(statistics.fmean(p for p in ps if p is not None))
    return out


def run(session: Session, *, renderer: Renderer | None = None,
        settings: list[tuple[str, str, dict[str, Any]]] | None = None, sinks: Iterable[Sink] = (),
        sweep_jittered: bool = False, flicker_pairs: bool = False, farm: Farm | None = None,
        ground_truth: dict[int, np.ndarray] | None = None, progress: bool = True) -> RunResult:
    """Render every method of the session against ground truth, feeding `sinks`.

    `settings` (label, method key, params) replaces the session's methods, e.g. one method at
    several parameter values, all in the same interleaved loop (rows are named by label).
    `sweep_jittered` picks jittered's α by a PSNR sweep first (the run's copy of the parameters;
    the session is not changed). `flicker_pairs` also renders the ground truth of the frame before
    each quality frame, so flicker is measured even when quality frames are not consecutive.
    `farm` computes the missing ground truth and the sweep elsewhere (a Dask cluster); the rest
    runs here. `ground_truth` gives frames already computed (a worker running one setting is sent
    them instead of computing or caching them)."""
    sinks = list(sinks)
    w, h = session.size
    r = renderer or Renderer(session.scene, w, h)
    qf = quality_frames(session)
    measured = set(qf)
    # The frame before each quality frame too: temporal error and lag are measured on (t - 1, t) in
    # every run; flicker only where `flicker_pairs` asks for it (or t - 1 is measured itself).
    gt_frames = sorted(measured | {t - 1 for t in qf if t - 1 >= session.start})
    gt = GroundTruth(r, samples=session.gt_samples, seed=session.seed)
    showcase_t = qf[-1]
    rows: list[FrameRow] = []
    showcase: dict[str, np.ndarray] = {}
    maps: dict[str, dict[str, np.ndarray]] = {}

    # Ground truth first, with its own progress bar: it is the costly part (256 samples per pixel).
    refs: dict[int, np.ndarray] = {}
    gt_times = []
    if farm is not None:  # the farm fills the cache; the loop below then reads it
        gt_times += farm.groundtruth_frames(session, gt_frames, gt, progress).values()
    bar = tqdm(gt_frames, desc="ground truth", unit="frame", disable=not progress, file=sys.stderr)
    for t in bar:
        if ground_truth is not None and t in ground_truth:
            refs[t] = ground_truth[t]
            continue
        was_cached = gt.cached(t)
        t0 = time.perf_counter()
        refs[t] = gt.render(t)
        for s in sinks:
            if s.groundtruth is not None:
                s.groundtruth(t, refs[t])
        if not was_cached:
            gt_times.append((time.perf_counter() - t0) * 1e3)
    showcase["groundtruth"] = refs[showcase_t]
    params = {key: dict(p) for key, p in session.params.items()}
    sweep: dict[float, float] | None = None
    if sweep_jittered and "jittered" in session.methods:
        sweep = (farm.sweep_jittered(session, refs, progress) if farm is not None
                 else sweep_jittered_alpha(session, r, refs))
        params.setdefault("jittered", {})["alpha"] = max(sweep, key=sweep.get)

    entries = settings or [(key, key, params.get(key)) for key in session.methods]
    labels = [label for label, _, _ in entries]
    methods = {label: make_method(key, r, p, seed=session.seed) for label, key, p in entries}
    warm_up(methods, session.start)
    prev: dict[str, tuple[int, np.ndarray]] = {}
    device: dict[str, int] = {}
    bar = tqdm(total=session.frames, desc="methods", unit="frame", disable=not progress, file=sys.stderr)
    for job in frames(methods, interleaved(labels, session.frame_range)):
        key, t, out = job.label, job.frame, job.out
        for s in sinks:
            if s.output is not None:
                s.output(key, t, out)
        row = FrameRow(key, t, out.ms_total, float(out.evals.mean()), float(out.evals.max()),
                       out.rays_per_pixel, passes=out.ms, wall_ms=job.wall_ms,
                       extra_evals=stability.extra_eval_share(out.maps.get("eval")))
        if t in measured:
            row.psnr = metrics.psnr(refs[t], out.color)
            row.ssim = metrics.ssim(refs[t], out.color)
            row.error_region = stability.largest_error_region(refs[t], out.color).area
            row.flip = flip.flip(refs[t], out.color)
            p = prev.get(key)
            if p is not None and p[0] == t - 1 and (t - 1) in refs:
                if flicker_pairs or (t - 1) in measured:
                    row.flicker = metrics.flicker(refs[t - 1], refs[t], p[1], out.color)
                row.temporal_error = metrics.temporal_error(refs[t - 1], refs[t], p[1], out.color)
                row.lag_frames = metrics.lag_frames(out.color, refs[t], refs[t - 1])
        prev[key] = (t, out.color)
        if out.device_bytes is not None:
            device[key] = max(device.get(key, 0), out.device_bytes)
        for s in sinks:
            if s.row is not None:
                s.row(key, t, out, row, methods[key].state_bytes())
        if t == showcase_t:
            showcase[key] = out.color
            maps[key] = out.maps
        rows.append(row)
        if len(rows) % len(labels) == 0:  # every method has rendered frame t
            bar.update()
    bar.close()
    state = {key: m.state_bytes() for key, m in methods.items()}
    rows.sort(key=lambda row: (labels.index(row.method), row.frame))  # reports list method by method
    return RunResult(session, r.gpu.device_name, rows, state, qf, showcase, showcase_t,
                     statistics.median(gt_times) if gt_times else None, maps, sweep, settings, device,
                     held_device_bytes(r), r.gpu.info.type, list(r.gpu.build_options), params, r.gpu.lanes)


# }}}
