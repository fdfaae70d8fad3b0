"""ꟻLIP, temporal error and lag in every run, and `workbench video` (issue 19): a tiny run recorded
once, its summary and frames.csv checked against the recorded images, videos of it and of the
session read back with imageio, bad options refused."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import BRICK_PAN, TINY
from workbench.cli import main

W, H = TINY
TINY_RUN = ["--size", f"{W}x{H}", "--frames", "6", "--gt-samples", "8", "--methods", "noaa,jittered,amortized"]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, gpu):
    """One tiny run of brick pan (quality frames 0 and 4), recorded."""
    d = tmp_path_factory.mktemp("video")
    assert main(["run", str(BRICK_PAN), *TINY_RUN, "--out", str(d / "out"), "--record", str(d / "rec.zarr"),
                 "--quiet"]) == 0
    from workbench.io.recording import Recording

    return d, Recording(d / "rec.zarr")


# {{{ metrics


def test_temporal_error_does_not_count_motion():
    """A method that follows the ground truth's motion exactly has no temporal error, however much
    the frame changes; one that flickers has; lag is 1 for a method one frame behind, 0 in step."""
    from workbench.analysis import metrics
    rng = np.random.default_rng(1)
    gt0 = rng.random((H, W, 3))
    gt1 = np.roll(gt0, 3, axis=1)  # a pan
    assert metrics.temporal_error(gt0, gt1, gt0, gt1) == 0
    assert metrics.flicker(gt0, gt0, gt0, gt1) > 0.1  # the same motion, counted when the truth did not move
    noisy = np.clip(gt1 + rng.normal(0, 0.05, gt1.shape), 0, 1)
    assert metrics.temporal_error(gt0, gt1, gt0, noisy) > 0.03
    smooth0 = np.tile(np.linspace(0, 1, W)[None, :, None], (H, 1, 3))
    smooth1 = np.clip(smooth0 + 0.1, 0, 1)
    assert metrics.lag_frames(smooth0, smooth1, smooth0) == pytest.approx(1.0, abs=1e-9)
    assert metrics.lag_frames(smooth1, smooth1, smooth0) == pytest.approx(0.0, abs=1e-9)
    assert metrics.lag_frames(smooth0, smooth0, smooth0) is None


def test_run_reports_flip_temporal_error_and_lag(recorded):
    """summary.json has flip_mean/flip_max, temporal_error_mean/max and lag_frames_mean for every method;
    frames.csv's per-frame FLIP is flip_evaluator's on the recorded images; the lag is Fig. 10's
    estimator; replay reports the same numbers from the recording alone."""
    from workbench.analysis import metrics
    from workbench.analysis.flip import flip

    d, rec = recorded
    summary = json.loads((d / "out" / "summary.json").read_text())
    assert summary["quality_frames"] == [0, 4]
    for key, m in summary["methods"].items():
        assert 0 < m["flip_mean"] <= m["flip_max"] < 1, key
        assert m["temporal_error_mean"] > 0 and m["lag_frames_mean"] is not None, key
        assert m["flicker_mean"] is None  # flicker only on consecutive quality frames, as before
    s = summary["methods"]
    assert s["amortized"]["flip_mean"] < s["noaa"]["flip_mean"]  # antialiasing is visible to FLIP
    with open(d / "out" / "frames.csv", newline="") as fh:
        rows = {(r["method"], int(r["frame"])): r for r in csv.DictReader(fh)}
    gt = {t: np.asarray(rec.root["groundtruth/color"][t]) for t in (3, 4)}
    for key in s:
        now, prev = rec.color(key, 4), rec.color(key, 3)
        assert float(rows[(key, 4)]["flip"]) == pytest.approx(flip(gt[4], now), rel=1e-5)
        assert float(rows[(key, 4)]["temporal_error"]) == pytest.approx(
            metrics.flicker(gt[3], gt[4], prev, now), rel=1e-5)
        assert float(rows[(key, 4)]["lag_frames"]) == pytest.approx(
            metrics.lag_frames(now, gt[4], gt[3]), rel=1e-5)  # the estimator Fig. 10 plots (figures/sweep.py)
        assert rows[(key, 0)]["temporal_error"] == "" and rows[(key, 1)]["flip"] == ""
    assert flip(gt[4], gt[4]) == 0
    assert main(["replay", str(rec.path), "--out", str(d / "replayed"), "--quiet"]) == 0
    again = json.loads((d / "replayed" / "summary.json").read_text())["methods"]
    for key in s:
        for f in ("flip_mean", "flip_max", "temporal_error_mean", "lag_frames_mean"):
            assert again[key][f] == pytest.approx(s[key][f], rel=1e-5), (key, f)


# }}}


# {{{ video


def _read(path):
    import imageio.v2 as imageio

    return imageio.mimread(path, format="FFMPEG", memtest=False)


def _cell(layout, frame: np.ndarray, row: int, col: int) -> np.ndarray:
    x, y = layout.origin(row, col)
    cw, ch = layout.cell
    return frame[y:y + ch, x:x + cw].astype(np.float64) / 255


def test_video_from_recording_renders_nothing_and_shows_the_recorded_colours(recorded, tmp_path):
    """From a recording: the asked-for frames at the grid's size, each colour cell the recorded frame
    (within H.264 4:2:0 loss on a 48×36 aliased frame, and nearer to it than to any other method's),
    the ꟻLIP row darker where FLIP is lower; no renderer, OpenCL or method module is imported; no temp file is left."""
    from workbench.experiments.video import Layout

    d, rec = recorded
    out = tmp_path / "rec.mp4"
    code = (f"import sys; from workbench.cli import main; rc = main(['video', {str(rec.path)!r}, '--out', "
            f"{str(out)!r}, '--frames', '5', '--rows', 'color,flip,eval', '--fps', '5', '--quiet']); "
            "bad = [m for m in sys.modules if m.startswith(('pyopencl', 'open3d', 'gpu', 'workbench.engine.render', "
            "'workbench.engine.methods'))]; print(rc, bad); sys.exit(rc or len(bad))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    frames = _read(out)
    layout = Layout(["noaa", "jittered", "amortized"], ("color", "flip", "eval"), (W, H))
    assert layout.size == (4 * W, 3 * (H + 14))
    assert len(frames) == 5 and frames[0].shape == (layout.size[1], layout.size[0], 3)
    for t in (2, 4):
        for col, key in enumerate(layout.methods):
            cell = _cell(layout, frames[t], 0, col)
            err = {k: np.abs(cell - np.clip(rec.color(k, t), 0, 1)).mean() for k in layout.methods}
            assert err[key] < 0.08 and err[key] == min(err.values()), (t, key, err)
    gt4 = np.asarray(rec.root["groundtruth/color"][4])
    assert np.abs(_cell(layout, frames[4], 0, 3) - gt4).mean() < 0.05
    assert _cell(layout, frames[2], 0, 3).max() < 0.2  # frame 2 was not measured: no ground truth, a grey cell
    # magma is brighter where FLIP is higher: noaa's map brighter than amortized's
    assert _cell(layout, frames[4], 1, 0).mean() > _cell(layout, frames[4], 1, 2).mean()
    assert not list(tmp_path.glob(".*"))


def test_video_from_session_with_zoom_and_eval_row(tmp_path, gpu):
    """From a session: methods render here, ground truth every frame; --zoom magnifies the region by
    the largest whole factor; the ground-truth cell is GroundTruth's frame, cropped and magnified."""
    from workbench.engine import session as sessions
    from workbench.engine.groundtruth import GroundTruth
    from workbench.engine.render import Renderer
    from workbench.experiments.video import Layout

    out = tmp_path / "s.mp4"
    assert main(["video", str(BRICK_PAN), "--out", str(out), "--size", f"{W}x{H}", "--frames", "3",
                 "--gt-samples", "8", "--methods", "noaa,amortized", "--rows", "color,diff,eval",
                 "--zoom", "8,6,16,12", "--quiet"]) == 0
    layout = Layout(["noaa", "amortized"], ("color", "diff", "eval"), (W, H), (8, 6, 16, 12))
    assert layout.magnification == 3 and layout.cell == (48, 36)
    frames = _read(out)
    assert len(frames) == 3 and frames[0].shape == (layout.size[1], layout.size[0], 3)
    s = sessions.load(BRICK_PAN)
    s.size, s.gt_samples = (W, H), 8
    gt = GroundTruth(Renderer(s.scene, W, H), samples=s.gt_samples, seed=s.seed).render(2)
    want = np.repeat(np.repeat(np.clip(gt[6:18, 8:24], 0, 1), 3, axis=0), 3, axis=1)
    assert np.abs(_cell(layout, frames[2], 0, 2) - want).mean() < 0.05
    assert _cell(layout, frames[2], 2, 0)[2:-2, 2:-2].mean() > 0.95  # noaa: one evaluation everywhere, white
    assert not list(tmp_path.glob(".*"))


@pytest.mark.parametrize("opts, field", [
    (["--fps", "0"], "--fps"),
    (["--fps", "nan"], "--fps"),
    (["--crf", "52"], "--crf"),
    (["--rows", "color,sharp"], "--rows"),
    (["--rows", "color,color"], "--rows"),
    (["--zoom", "1,2,3"], "--zoom"),
    (["--zoom", "40,30,16,16"], "--zoom"),
    (["--frames", "7"], "--frames"),
    (["--frames", "0"], "--frames"),
    (["--methods", "taa"], "--methods"),
    (["--size", "32x24"], "--size"),
    (["--gt-samples", "4"], "--gt-samples"),
])
def test_video_bad_options_are_one_line_and_write_nothing(recorded, tmp_path, capsys, opts, field):
    _, rec = recorded
    out = tmp_path / "v.mp4"
    assert main(["video", str(rec.path), "--out", str(out), *opts]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and field in err and "Traceback" not in err
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("out, opts, field", [
    ("v.avi", [], "--out"),
    ("missing/v.mp4", [], "--out"),
    ("v.mp4", ["--methods", "nope"], "--methods"),
    ("v.mp4", ["--size", "0x10"], "--size"),
    ("v.mp4", ["--frames", "-1"], "--frames"),
])
def test_video_bad_session_options(tmp_path, capsys, out, opts, field):
    assert main(["video", str(BRICK_PAN), "--out", str(tmp_path / out), *opts]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and field in err
    assert not list(tmp_path.iterdir())


# }}}


def test_video_killed_mid_way_leaves_no_file(recorded, tmp_path):
    """SIGTERM while encoding (a slow session render): no video and no temp file are left behind."""
    import signal
    import time

    out = tmp_path / "killed.mp4"
    p = subprocess.Popen([sys.executable, "-m", "workbench.cli", "video", str(BRICK_PAN), "--out", str(out),
                          "--size", "160x120", "--gt-samples", "64", "--frames", "24", "--quiet"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not list(tmp_path.glob(".killed.*.tmp.mp4")) and time.monotonic() < deadline and p.poll() is None:
        time.sleep(0.05)
    assert p.poll() is None and list(tmp_path.glob(".killed.*")), "the encoder never started"
    p.send_signal(signal.SIGTERM)
    assert p.wait(timeout=60) != 0
    assert not list(tmp_path.iterdir())
