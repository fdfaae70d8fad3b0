"""Recordings: every frame's outputs and metrics of a run, in a zarr store (SPEC §9).

Layout (one zarr group, a folder):

    zarr.json                 attrs: format, version, session (the session file's data), size,
                              device, methods, quality_frames, frames_done {method: n}
    <method>/color            (frames, H, W, 3) float32, one chunk per frame
    <method>/maps/<name>      (frames, H, W) float32, one chunk per frame (eval, N, alpha, fail, ...)
    <method>/metrics          (frames, 7) float64: ms, evals mean, evals max, rays per pixel,
                              PSNR, SSIM, flicker (NaN where not measured)
    <method>/passes/metrics   (frames, P) float64: ms per pass, in the order attrs["passes"][method]
    groundtruth/color         (frames, H, W, 3) float32, on the quality frames and the frame before
                              each (NaN elsewhere)

zarr's LocalStore writes every chunk and every attribute update to a temp file and renames it,
and `frames_done` is raised only after a frame's chunks are written: a recording killed mid-way
keeps every frame it reports, and says where it stopped.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.errors import WorkbenchError

FORMAT = "amortized-workbench-recording"
VERSION = 1
METRICS = ("ms", "evals_mean", "evals_max", "rays_per_pixel", "psnr", "ssim", "flicker")


def _zarr():
    import zarr

    return zarr


class Recorder:
    """Writes a run frame by frame (pass `add` as `workbench.engine.loop.run(..., on_row=...)`)."""

    def __init__(self, path: str | Path, session_data: dict[str, Any], size: tuple[int, int], frames: int,
                 start: int, device: str, methods: list[str], quality_frames: list[int], scene_name: str) -> None:
        zarr = _zarr()
        self.path = Path(path)
        if self.path.exists():
            raise WorkbenchError("already exists (a recording is never overwritten)", field="--record")
        self.w, self.h = size
        self.frames, self.start = frames, start
        self.done = {m: 0 for m in methods}
        # The attributes go in with the group: zarr.json never exists without them (a reader
        # polling a recording being started saw a group with no "methods").
        self.root = zarr.open_group(str(self.path), mode="w-", attributes={
            "format": FORMAT, "version": VERSION, "session": session_data, "size": [self.w, self.h],
            "frames": frames, "start": start, "device": device, "methods": methods,
            "quality_frames": quality_frames, "frames_done": self.done, "scene": scene_name, "passes": {},
        })
        self.passes: dict[str, list[str]] = {}
        self._arrays: dict[str, Any] = {}
        self.state_bytes: dict[str, int] = {}
        self.device_bytes: dict[str, int] = {}

    def _array(self, name: str, shape: tuple[int, ...]) -> Any:
        a = self._arrays.get(name)
        if a is None:
            a = self.root.create_array(name, shape=(self.frames, *shape), chunks=(1, *shape), dtype="float32"
                                       if name.split("/")[-1] != "metrics" else "float64",
                                       fill_value=np.nan)
            self._arrays[name] = a
        return a

    def add_groundtruth(self, t: int, image: np.ndarray) -> None:
        self._array("groundtruth/color", (self.h, self.w, 3))[t - self.start] = image.astype(np.float32)

    def add(self, method: str, t: int, color: np.ndarray, maps: dict[str, np.ndarray], row: Any,
            state_bytes: int, device_bytes: int | None = None) -> None:
        i = t - self.start
        self.state_bytes[method] = int(state_bytes)
        if device_bytes is not None:  # the most over the frames, as a run reports it
            self.device_bytes[method] = max(self.device_bytes.get(method, 0), int(device_bytes))
        self._array(f"{method}/color", (self.h, self.w, 3))[i] = color.astype(np.float32)
        for name, m in maps.items():
            self._array(f"{method}/maps/{name}", (self.h, self.w))[i] = m.astype(np.float32)
        vals = [row.ms, row.evals_mean, row.evals_max, row.rays_per_pixel, row.psnr, row.ssim, row.flicker]
        self._array(f"{method}/metrics", (len(METRICS),))[i] = np.array(
            [np.nan if v is None else v for v in vals], np.float64)
        names = self.passes.setdefault(method, sorted(row.passes))  # fixed at a method's first frame
        self._array(f"{method}/passes/metrics", (len(names),))[i] = np.array(
            [row.passes.get(n, np.nan) for n in names], np.float64)
        self.done[method] = i + 1
        # After the chunks: never claims a missing frame.
        self.root.attrs.update({"frames_done": dict(self.done), "state_bytes": dict(self.state_bytes),
                                "device_bytes": dict(self.device_bytes), "passes": self.passes})


class Recording:
    """A recording opened for reading; every frame it reports done loads alone."""

    def __init__(self, path: str | Path) -> None:
        zarr = _zarr()
        self.path = Path(path)
        if not self.path.exists():
            raise WorkbenchError("recording not found", file=self.path)
        try:
            self.root = zarr.open_group(str(self.path), mode="r")
            attrs = dict(self.root.attrs)
        except Exception as exc:  # zarr raises several types for a damaged store
            raise WorkbenchError(f"not a readable recording ({type(exc).__name__})", file=self.path) from None
        if attrs.get("format") != FORMAT:
            raise WorkbenchError("not a workbench recording", file=self.path, field="format")
        if attrs.get("version") != VERSION:
            raise WorkbenchError(f"unsupported recording version {attrs.get('version')!r} (this workbench reads "
                                 f"{VERSION})", file=self.path, field="version")
        missing = [k for k in ("methods", "frames_done", "start", "frames", "size", "quality_frames") if k not in attrs]
        if missing:
            raise WorkbenchError("not a complete recording (no attribute " + ", ".join(missing) + ")", file=self.path,
                                 field=missing[0])
        self.attrs = attrs
        self.methods: list[str] = list(attrs["methods"])
        self.frames_done: dict[str, int] = dict(attrs["frames_done"])
        self.start = int(attrs["start"])

    @property
    def complete(self) -> bool:
        return all(self.frames_done.get(m, 0) == self.attrs["frames"] for m in self.methods)

    def stopped_at(self) -> str:
        for m in self.methods:
            if self.frames_done.get(m, 0) < self.attrs["frames"]:
                return f"{m} frame {self.start + self.frames_done.get(m, 0)}"
        return "complete"

    def _check(self, method: str, t: int) -> int:
        i = t - self.start
        if method not in self.frames_done or not 0 <= i < self.frames_done[method]:
            raise WorkbenchError(f"frame {t} of '{method}' was not recorded (stopped at {self.stopped_at()})",
                                 file=self.path)
        return i

    def color(self, method: str, t: int) -> np.ndarray:
        return np.asarray(self.root[f"{method}/color"][self._check(method, t)])

    def maps(self, method: str, t: int) -> dict[str, np.ndarray]:
        i = self._check(method, t)
        grp = f"{method}/maps"
        if grp not in self.root:
            return {}
        return {name: np.asarray(a[i]) for name, a in self.root[grp].arrays()}

    def metrics(self, method: str, t: int) -> dict[str, float | None]:
        row = np.asarray(self.root[f"{method}/metrics"][self._check(method, t)])
        return {k: (None if np.isnan(v) else float(v)) for k, v in zip(METRICS, row)}

    def passes(self, method: str, t: int) -> dict[str, float]:
        names = self.attrs.get("passes", {}).get(method, [])
        row = np.asarray(self.root[f"{method}/passes/metrics"][self._check(method, t)])
        return {n: float(v) for n, v in zip(names, row) if not np.isnan(v)}


# `run --verify` on a device other than the recording's: per method and frame, at most this share of
# pixels may differ by more than PIXEL_TOL (max over channels), and the re-render's PSNR against
# the recording must be at least this. Rounding differs between devices, and one flipped decision
# (a reprojection test, a depth test) moves a pixel far more than any tolerance, so a criterion
# on single pixels cannot hold; a systematic difference (another kernel, a wrong input) moves
# most pixels and fails.
PIXEL_TOL = 2e-3
MAX_DIFFERING_SHARE = 0.01
MIN_PSNR_DB = 40.0


def criterion(same_device: bool) -> str:
    """The criterion `verify` applies, in words (printed by `run --verify`)."""
    if same_device:
        return "bit for bit (same device)"
    return (f"other device: at most {100 * MAX_DIFFERING_SHARE:g} % of pixels off by more than {PIXEL_TOL:g} and PSNR "
            f"against the recording at least {MIN_PSNR_DB:g} dB, per method and frame")


def compare(recorded: np.ndarray, color: np.ndarray, same_device: bool) -> tuple[bool, float, str]:
    """(passes, PSNR against the recording, description) of one re-rendered frame."""
    from workbench.analysis.metrics import psnr

    rec, c = recorded.astype(np.float64), color.astype(np.float64)
    d = np.abs(rec - c).max(axis=-1)
    p = psnr(recorded, color)
    if same_device:
        n = int(np.count_nonzero(d))
        return n == 0, p, f"{n} pixels differ, max |difference| {float(d.max(initial=0)):.3g} (bit for bit)"
    share = float(np.mean(d > PIXEL_TOL))
    ok = share <= MAX_DIFFERING_SHARE and p >= MIN_PSNR_DB
    return ok, p, (f"{int(np.count_nonzero(d > PIXEL_TOL))} pixels differ by more than {PIXEL_TOL:g} "
                   f"({100 * share:.2f} %, bar {100 * MAX_DIFFERING_SHARE:g} %), PSNR against the recording "
                   f"{p:.1f} dB (bar {MIN_PSNR_DB:g}), max |difference| {float(d.max(initial=0)):.3g}")


def verify(recording: Recording, colors: dict[str, dict[int, np.ndarray]], device: str) -> tuple[list[str], str]:
    """Compare re-rendered colours with a recording: bit for bit on the device that recorded it;
    on another, `compare`'s share of differing pixels and PSNR. (a line per frame that fails, the
    frame furthest from the recording: "method frame t: ...")."""
    same_device = recording.attrs["device"] == device
    bad, worst = [], (float("inf"), "every frame identical")
    for m, frames in colors.items():
        for t, c in sorted(frames.items()):
            ok, p, what = compare(recording.color(m, t), c, same_device)
            if not ok:
                bad.append(f"{m} frame {t}: {what}")
            if p < worst[0]:
                worst = (p, f"{m} frame {t}: {what}")
    return bad, worst[1]


def replay_result(rec: Recording) -> Any:
    """The run a recording holds, as a `workbench.engine.results.RunResult` (for the same reports as `run`)."""
    from workbench.engine.results import FrameRow, RunResult

    a = rec.attrs
    if not rec.complete:
        raise WorkbenchError(f"recording is incomplete (stopped at {rec.stopped_at()}); replay needs every frame",
                             file=rec.path)
    s = replay_session(rec)
    rows = []
    for m in rec.methods:
        for t in range(rec.start, rec.start + a["frames"]):
            v = rec.metrics(m, t)
            rows.append(FrameRow(m, t, v["ms"], v["evals_mean"], v["evals_max"], v["rays_per_pixel"], v["psnr"],
                                 v["ssim"], v["flicker"], rec.passes(m, t)))
    qf = list(a["quality_frames"])
    _measure_from_images(rec, rows, qf)
    showcase_t = qf[-1]
    showcase = {m: rec.color(m, showcase_t) for m in rec.methods}
    showcase["groundtruth"] = np.asarray(rec.root["groundtruth/color"][showcase_t - rec.start])
    device = {m: int(v) for m, v in a.get("device_bytes", {}).items() if m in rec.methods}
    return RunResult(s, a["device"], rows, {m: int(a["state_bytes"][m]) for m in rec.methods}, qf, showcase,
                     showcase_t, None, {m: rec.maps(m, showcase_t) for m in rec.methods}, device_bytes=device)


def _groundtruth(rec: Recording, t: int) -> np.ndarray | None:
    """The recorded ground truth of frame t (None where it was not rendered: NaN in the store)."""
    i = t - rec.start
    if "groundtruth/color" not in rec.root or not 0 <= i < rec.attrs["frames"]:
        return None
    img = np.asarray(rec.root["groundtruth/color"][i])
    return None if np.isnan(img).any() else img


def _measure_from_images(rec: Recording, rows: list[Any], quality: list[int]) -> None:
    """ꟻLIP, temporal error and lag of the replayed rows, from the recorded colours and ground truth
    (the metrics array of format 1 holds neither); temporal ones where the frame before was recorded."""
    from workbench.analysis import flip, metrics
    gts: dict[int, np.ndarray | None] = {}
    gt = lambda t: gts[t] if t in gts else gts.setdefault(t, _groundtruth(rec, t))  # noqa: E731
    for row in rows:
        t = row.frame
        if t not in quality or gt(t) is None:
            continue
        now = rec.color(row.method, t)
        row.flip = flip.flip(gt(t), now)
        if t - 1 >= rec.start and gt(t - 1) is not None:
            prev = rec.color(row.method, t - 1)
            row.temporal_error = metrics.temporal_error(gt(t - 1), gt(t), prev, now)
            row.lag_frames = metrics.lag_frames(now, gt(t), gt(t - 1))


def replay_session(rec: Recording) -> Any:
    """The session a recording was made from, as far as reports and the GUI need it (no scene is loaded)."""
    from workbench.engine.session import Session

    a = rec.attrs
    w, h = a["size"]
    head = a["session"].get("session", {})
    from workbench.engine import (
        plugins,  # The plugin files its methods came from (relative to the recording's folder), where they still are.
    )
    listed = [(rec.path.parent / p).resolve() for p in head.get("plugins", [])]
    found = plugins.load_files([p for p in listed if p.is_file()], file=rec.path, field="session.plugins")
    plugins.MISSING.extend(p for p in listed if not p.is_file() and p not in plugins.MISSING)
    return Session(plugins=found, scene=_ReplayScene(a.get("scene", rec.path.stem)), size=(w, h), start=rec.start,
                   frames=a["frames"], methods=list(rec.methods), params=a["session"].get("params", {}),
                   quality_every=head.get("quality_every", 1), quality_start=head.get("quality_start"),
                   gt_samples=head.get("gt_samples", 256), name=head.get("name"), source=rec.path)


class _ReplayScene:
    """Stands where a Scene is expected in reports of a replayed run: they only read its name."""

    def __init__(self, name: str) -> None:
        self.name = name
