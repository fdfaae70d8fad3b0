"""`workbench run`: every method over the same frames, metrics against ground truth, reports.

Frames are rendered in one process, frame by frame, every method in turn (alternating order),
each method keeping its own history.
Quality (PSNR, SSIM, ꟻLIP, flicker) is measured on the frames t with (t - start) % quality_every == 0,
the same frames for every method; temporal error and lag (workbench/metrics.py) on the pairs
(t - 1, t) of those frames, the ground truth of t - 1 rendered for them; cost (ms per pass, evaluations and rays per pixel, memory)
on every frame. Memory is two figures per method: `state_bytes`, the state it carries from frame
to frame, and `device_bytes`, all the device memory it holds (state and per-frame buffers, the
most over the frames); the renderer's own buffers, shared by all methods, are
`renderer_device_bytes`. Each method renders one warm-up frame (then resets) so OpenCL JIT time is not
charged to frame 0.
"""

from __future__ import annotations

import statistics
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from tqdm import tqdm

from workbench import deform, flip, metrics, stability
from workbench.errors import WorkbenchError
from workbench.groundtruth import GroundTruth
from workbench.methods import FrameOutput, Method, make_method
from workbench.render import Renderer
from workbench.session import Session


@dataclass
class FrameRow:
    method: str
    frame: int
    ms: float
    evals_mean: float
    evals_max: float
    rays_per_pixel: float
    psnr: float | None = None
    ssim: float | None = None
    flicker: float | None = None
    passes: dict[str, float] = field(default_factory=dict)
    wall_ms: float | None = None  # the whole render(t) call on the host, passes and host work alike
    error_region: int | None = None  # pixels of the largest region with |error| > threshold (stability.py)
    extra_evals: float | None = None  # share of the eval map's evaluations that are extra (§5.3)
    flip: float | None = None  # mean ꟻLIP error against ground truth (workbench/flip.py), quality frames
    temporal_error: float | None = None  # metrics.temporal_error on (t - 1, t), every quality frame after the first
    lag_frames: float | None = None  # metrics.lag_frames on (t - 1, t), as temporal_error


@dataclass
class RunResult:
    session: Session
    device: str
    rows: list[FrameRow]
    state_bytes: dict[str, int]
    quality_frames: list[int]
    showcase: dict[str, np.ndarray]  # method -> colour of the showcase frame, plus "groundtruth"
    showcase_frame: int
    gt_ms: float | None
    maps: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    jittered_sweep: dict[float, float] | None = None  # alpha -> mean PSNR, when swept
    settings: list[tuple[str, str, dict[str, Any]]] | None = None  # (label, key, params) when run by setting
    device_bytes: dict[str, int] = field(default_factory=dict)  # label -> Method.device_bytes(), max over frames
    renderer_device_bytes: int | None = None  # the shared renderer's buffers (scene, frame records, rays)
    device_type: str | None = None  # the OpenCL device type (CPU, GPU, ...); None where unknown (a replay)
    build_options: list[str] | None = None  # what every program was built with beyond -I and the defines

    def summary(self) -> dict[str, Any]:
        s = self.session
        out: dict[str, Any] = {
            "size": list(s.size),
            "frames": s.frames,
            "start": s.start,
            "device": self.device,
            "device_type": self.device_type,
            "build_options": self.build_options,
            "scene": s.scene.name,
            "quality_frames": self.quality_frames,
            "quality_every": s.quality_every,
            "quality_start": s.quality_start if s.quality_start is not None else s.start,
            "gt_samples": s.gt_samples,
            "gt_ms_per_frame": self.gt_ms,
            "renderer_device_bytes": self.renderer_device_bytes,
            "methods": {},
        }
        events = stability.scene_events(s.scene, s.frame_range)
        out["events"] = [{"frame": e.frame, "kind": e.kind} for e in events]
        if deform.deforming(s.scene):  # what the deforming meshes cost per frame (workbench/deform.py)
            out["deforming"] = deform.cost(s.scene)
        if self.jittered_sweep is not None:
            out["jittered_sweep"] = {f"{a:g}": p for a, p in self.jittered_sweep.items()}
        params = {label: p for label, _, p in self.settings} if self.settings else s.params
        for key in self.labels:
            rows = [r for r in self.rows if r.method == key]
            q = [r.psnr for r in rows if r.psnr is not None]
            qs = [r.ssim for r in rows if r.ssim is not None]
            fl = [r.flicker for r in rows if r.flicker is not None]
            fq = [r.flip for r in rows if r.flip is not None]
            te = [r.temporal_error for r in rows if r.temporal_error is not None]
            lag = [r.lag_frames for r in rows if r.lag_frames is not None]
            passes: dict[str, list[float]] = {}
            for r in rows:
                for name, ms in r.passes.items():
                    passes.setdefault(name, []).append(ms)
            out["methods"][key] = {
                "psnr_mean": _mean(q),
                "psnr_min": min(q) if q else None,
                "ssim_mean": _mean(qs),
                "flicker_mean": _mean(fl),
                "ms_per_frame": statistics.median(r.ms for r in rows),
                "ms_per_pass": {k: statistics.median(v) for k, v in passes.items()},
                "evals_per_pixel_mean": statistics.fmean(r.evals_mean for r in rows),
                "evals_per_pixel_max": max(r.evals_max for r in rows),
                "rays_per_pixel_mean": statistics.fmean(r.rays_per_pixel for r in rows),
                "state_bytes": self.state_bytes[key],
                "device_bytes": self.device_bytes.get(key),
                "params": _jsonable(params.get(key) or {}),
                "stability": stability.method_summary(rows, events, s.start + s.frames),
                "flip_mean": _mean(fq),
                "flip_max": max(fq) if fq else None,
                "temporal_error_mean": _mean(te),
                "temporal_error_max": max(te) if te else None,
                "lag_frames_mean": _mean(lag),
            }
        return out

    @property
    def labels(self) -> list[str]:
        """The names rows carry: the session's method keys, or the settings' labels."""
        return [label for label, _, _ in self.settings] if self.settings else list(self.session.methods)


def _mean(v: list[float]) -> float | None:
    v = [x for x in v if x is not None and np.isfinite(x)]
    return float(statistics.fmean(v)) if v else None


def _jsonable(d: dict[str, Any]) -> dict[str, Any]:
    return {k: (v.item() if hasattr(v, "item") else v) for k, v in d.items()}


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


def run(session: Session, progress: bool = True, on_frame: Callable[[str, int, FrameOutput], None] | None = None,
        renderer: Renderer | None = None, sweep_jittered: bool = False,
        on_row: Callable[[str, int, FrameOutput, FrameRow, int], None] | None = None,
        on_gt: Callable[[int, np.ndarray], None] | None = None,
        settings: list[tuple[str, str, dict[str, Any]]] | None = None, flicker_pairs: bool = False,
        client: Any = None, ground_truth: dict[int, np.ndarray] | None = None) -> RunResult:
    """Render every method of the session; `on_frame` sees each output as it renders, `on_row`
    (recording) each output with its metrics and the method's state bytes, `on_gt` each
    ground-truth frame. `settings` (label, method key, params) replaces the session's methods,
    e.g. one method at several parameter values, all in the same alternating loop (rows are named
    by label). `flicker_pairs` also renders the ground truth of the frame before each quality
    frame, so flicker is measured even when quality frames are not consecutive. `client` (a Dask
    client, workbench.distributed) computes the missing ground truth and the jittered sweep on a
    cluster; the rest runs here. `ground_truth` gives frames already computed (a worker running
    one setting is sent them instead of computing or caching them)."""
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
    if client is not None:  # the cluster fills the cache; the loop below then reads it
        from workbench.distributed import groundtruth_frames

        gt_times += groundtruth_frames(session, gt_frames, client, gt=gt, progress=progress).values()
    bar = tqdm(gt_frames, desc="ground truth", unit="frame", disable=not progress, file=sys.stderr)
    for t in bar:
        if ground_truth is not None and t in ground_truth:
            refs[t] = ground_truth[t]
            continue
        was_cached = gt.cached(t)
        t0 = time.perf_counter()
        refs[t] = gt.render(t)
        if on_gt is not None:
            on_gt(t, refs[t])
        if not was_cached:
            gt_times.append((time.perf_counter() - t0) * 1e3)
    showcase["groundtruth"] = refs[showcase_t]
    sweep: dict[float, float] | None = None
    if sweep_jittered and "jittered" in session.methods:
        if client is not None:
            from workbench.distributed import sweep_jittered as sweep_on_cluster

            sweep = sweep_on_cluster(session, refs, client, progress=progress)
        else:
            sweep = sweep_jittered_alpha(session, r, refs)
        best = max(sweep, key=sweep.get)
        session.params.setdefault("jittered", {})["alpha"] = best

    # Every method renders frame t before any renders t + 1, in alternating order, so machine
    # drift (this is a shared 2-core machine) hits all methods alike.
    entries = settings or [(key, key, session.params.get(key)) for key in session.methods]
    labels = [label for label, _, _ in entries]
    methods: dict[str, Method] = {}
    for label, key, params in entries:
        m = make_method(key, r, params, seed=session.seed)
        m.render(session.start)  # warm-up: JIT-compiles every kernel of the method
        m.reset()
        methods[label] = m
    prev: dict[str, tuple[int, np.ndarray]] = {}
    device: dict[str, int] = {}
    bar = tqdm(session.frame_range, desc="methods", unit="frame", disable=not progress, file=sys.stderr)
    for n, t in enumerate(bar):
        for key in (labels if n % 2 == 0 else labels[::-1]):
            m = methods[key]
            t0 = time.perf_counter()
            out = m.render(t)
            wall_ms = (time.perf_counter() - t0) * 1e3
            if on_frame is not None:
                on_frame(key, t, out)
            row = FrameRow(key, t, out.ms_total, float(out.evals.mean()), float(out.evals.max()),
                           out.rays_per_pixel, passes=out.ms, wall_ms=wall_ms,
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
            if on_row is not None:
                on_row(key, t, out, row, m.state_bytes())
            if t == showcase_t:
                showcase[key] = out.color
                maps[key] = out.maps
            rows.append(row)
    state = {key: m.state_bytes() for key, m in methods.items()}
    rows.sort(key=lambda row: (labels.index(row.method), row.frame))  # reports list method by method
    from workbench.methods.base import held_device_bytes

    return RunResult(session, r.gpu.device_name, rows, state, qf, showcase, showcase_t,
                     statistics.median(gt_times) if gt_times else None, maps, sweep, settings, device,
                     held_device_bytes(r), r.gpu.info.type, list(r.gpu.build_options))
