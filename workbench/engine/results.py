"""What a run produces, as plain data: a row per (method, frame) and the run's result.

Nothing here imports a renderer or a method: io (reports, recordings), the GUI and users' scripts
read these without the engine.
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from workbench.analysis.stability import method_summary, scene_events
from workbench.core import deform

if TYPE_CHECKING:
    from workbench.engine.session import Session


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
    flip: float | None = None  # mean ꟻLIP error against ground truth (workbench/analysis/flip.py), quality frames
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
    params: dict[str, dict[str, Any]] | None = None  # method key -> the parameters run (a swept α included)
    lanes: int | None = None  # LANES the kernels were built with (1 or 8); None where unknown (a replay)

    def summary(self) -> dict[str, Any]:
        s = self.session
        out: dict[str, Any] = {
            "size": list(s.size),
            "frames": s.frames,
            "start": s.start,
            "device": self.device,
            "device_type": self.device_type,
            "build_options": self.build_options,
            "lanes": self.lanes,
            "scene": s.scene.name,
            "quality_frames": self.quality_frames,
            "quality_every": s.quality_every,
            "quality_start": s.quality_start if s.quality_start is not None else s.start,
            "gt_samples": s.gt_samples,
            "gt_ms_per_frame": self.gt_ms,
            "renderer_device_bytes": self.renderer_device_bytes,
            "methods": {},
        }
        events = scene_events(s.scene, s.frame_range)
        out["events"] = [{"frame": e.frame, "kind": e.kind} for e in events]
        if deform.deforming(s.scene):  # what the deforming meshes cost per frame (workbench/core/deform.py)
            out["deforming"] = deform.cost(s.scene)
        if self.jittered_sweep is not None:
            out["jittered_sweep"] = {f"{a:g}": p for a, p in self.jittered_sweep.items()}
        params = ({label: p for label, _, p in self.settings} if self.settings
                  else self.params if self.params is not None else s.params)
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
                "stability": method_summary(rows, events, s.start + s.frames),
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
