"""Recordings: record -> read back the same images and metrics; --verify passes on a fresh recording and fails on a
recording altered by one pixel; a recording killed mid-way keeps its written frames; bad recordings are clear errors."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import BRICK_PAN, REPO
from workbench.cli import main
from workbench.core.errors import WorkbenchError
from workbench.io.recording import Recording

ARGS = ["--size", "32x24", "--frames", "3", "--gt-samples", "8", "--methods", "noaa,amortized", "--quiet"]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    d = tmp_path_factory.mktemp("rec")
    rc = main(["run", str(BRICK_PAN), *ARGS, "--out", str(d / "out"), "--record", str(d / "run.zarr")])
    assert rc == 0
    return d


def test_record_reads_back_frames_and_metrics(recorded):
    """Every frame of every method is in the recording, with the run's own per-frame metrics."""
    import csv

    rec = Recording(recorded / "run.zarr")
    assert rec.complete and rec.stopped_at() == "complete"
    rows = list(csv.DictReader((recorded / "out" / "frames.csv").open()))
    for row in rows:
        m, t = row["method"], int(row["frame"])
        c = rec.color(m, t)
        assert c.shape == (24, 32, 3) and np.isfinite(c).all()
        got = rec.metrics(m, t)
        assert got["evals_mean"] == pytest.approx(float(row["evals_per_pixel_mean"]), rel=1e-5)
        if row["psnr"]:
            assert got["psnr"] == pytest.approx(float(row["psnr"]), rel=1e-5)
    maps = rec.maps("amortized", 2)
    assert {"eval", "N", "alpha", "fail"} <= set(maps) and maps["N"].shape == (24, 32)


def test_verify_passes_then_fails_on_one_pixel(recorded, tmp_path, capsys):
    """run --verify on the fresh recording passes (bit for bit, same device); altering one pixel makes it fail."""
    rc = main(["run", str(BRICK_PAN), *ARGS, "--out", str(tmp_path / "v1"), "--verify", str(recorded / "run.zarr")])
    assert rc == 0 and "OK" in capsys.readouterr().out
    import zarr

    arr = zarr.open_array(str(recorded / "run.zarr" / "amortized" / "color"), mode="r+")
    frame = np.asarray(arr[1])
    frame[5, 7, 0] += 0.25
    arr[1] = frame
    rc = main(["run", str(BRICK_PAN), *ARGS, "--out", str(tmp_path / "v2"), "--verify", str(recorded / "run.zarr")])
    out = capsys.readouterr().out
    assert rc == 1 and "amortized frame 1: 1 pixels differ" in out and "FAILED" in out
    assert not (tmp_path / "v2").exists()


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT], ids=["SIGKILL", "SIGINT"])
def test_killed_recording_keeps_written_frames(tmp_path, sig):
    """SIGKILL or SIGINT mid-recording: every frame the recording reports is readable and it says where it stopped."""
    path = tmp_path / "k.zarr"
    cmd = [sys.executable, "-m", "workbench.cli", "run", str(BRICK_PAN), "--size", "64x48", "--frames", "200",
           "--gt-samples", "4", "--quality-every", "100", "--methods", "noaa", "--quiet", "--out",
           str(tmp_path / "o"), "--record", str(path)]
    p = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    done = 0
    while time.time() < deadline and done < 5:
        time.sleep(0.5)
        if (path / "zarr.json").exists():
            try:
                done = Recording(path).frames_done.get("noaa", 0)
            except WorkbenchError:
                pass
    os.kill(p.pid, sig)
    _, err = p.communicate(timeout=60)
    if sig == signal.SIGINT:
        assert p.returncode == 130 and "stopped at noaa frame" in err and "Traceback" not in err
    rec = Recording(path)
    n = rec.frames_done["noaa"]
    assert 5 <= n < 200 and not rec.complete
    assert rec.stopped_at() == f"noaa frame {n}"
    for t in range(n):
        assert np.isfinite(rec.color("noaa", t)).all()
    with pytest.raises(WorkbenchError, match="not recorded"):
        rec.color("noaa", n + 1)


def test_bad_recordings_are_clear_errors(tmp_path, capsys):
    """A missing folder, a non-recording and an existing --record target: one-line errors, exit code 2."""
    assert main(["run", str(BRICK_PAN), *ARGS, "--out", str(tmp_path / "o"), "--verify", str(tmp_path / "nope")]) == 2
    assert "recording not found" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["run", str(BRICK_PAN), *ARGS, "--out", str(tmp_path / "o"), "--verify", str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "recording" in err
    assert main(["run", str(BRICK_PAN), *ARGS, "--out", str(tmp_path / "o"), "--record", str(tmp_path / "empty")]) == 2
    assert "never overwritten" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    import zarr

    from workbench.io.recording import FORMAT, VERSION

    zarr.open_group(str(tmp_path / "half.zarr"), mode="w-", attributes={"format": FORMAT, "version": VERSION})
    assert main(["replay", str(tmp_path / "half.zarr"), "--out", str(tmp_path / "o")]) == 2  # header, no fields
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a complete recording" in err and "methods" in err
    assert not (tmp_path / "o").exists()


def test_replay_writes_the_same_reports(recorded, tmp_path):
    """replay (headless) writes the same summary.json figures and frames.csv as the run it recorded."""
    import json

    assert main(["replay", str(recorded / "run.zarr"), "--out", str(tmp_path / "r"), "--quiet"]) == 0
    run_s = json.loads((recorded / "out" / "summary.json").read_text())
    rep_s = json.loads((tmp_path / "r" / "summary.json").read_text())
    for k in ("size", "frames", "device", "scene", "quality_frames", "quality_every"):
        assert rep_s[k] == run_s[k], k
    assert run_s["lanes"] in (1, 8) and rep_s["lanes"] is None, "a replay does not know the LANES it ran with"
    for m, v in run_s["methods"].items():
        for k in ("psnr_mean", "psnr_min", "ssim_mean", "ms_per_frame", "ms_per_pass", "evals_per_pixel_mean",
                  "rays_per_pixel_mean", "state_bytes"):
            assert rep_s["methods"][m][k] == pytest.approx(v[k], rel=1e-6), (m, k)
    assert (tmp_path / "r" / "frames.csv").read_text() == (recorded / "out" / "frames.csv").read_text()
    assert (tmp_path / "r" / "side_by_side.png").stat().st_size > 1000


def test_replay_refuses_incomplete(tmp_path, capsys):
    """Replaying a recording that stopped mid-way is a one-line error naming where it stopped."""
    from workbench.io.recording import Recorder

    rec = Recorder(tmp_path / "part.zarr", {}, (4, 3), 5, 0, "dev", ["noaa"], [0], "brick")
    del rec
    assert main(["replay", str(tmp_path / "part.zarr"), "--out", str(tmp_path / "o")]) == 2
    assert "stopped at noaa frame 0" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_cross_device_criterion():
    """On another device a frame passes when at most 1 % of pixels differ by more than 2e-3 and its PSNR against
    the recording is at least 40 dB; on the recording's device only bit for bit passes."""
    from workbench.io import recording as R
    rng = np.random.default_rng(0)
    rec = rng.random((100, 100, 3)).astype(np.float32) * 0.8 + 0.1
    n = rec.shape[0] * rec.shape[1]

    def with_pixels(share: float, delta: float) -> np.ndarray:
        c = rec.copy()
        idx = rng.choice(n, int(round(share * n)), replace=False)
        c.reshape(-1, 3)[idx] += delta
        return c

    rounding = rec + np.float32(1.5e-3)  # every pixel off, all within the tolerance
    flipped = with_pixels(0.001, 0.3)  # 10 pixels whose reprojection decision flipped: far off, few
    assert R.compare(rec, rounding, same_device=False)[0] and R.compare(rec, flipped, same_device=False)[0]
    assert not R.compare(rec, rounding, same_device=True)[0] and not R.compare(rec, flipped, same_device=True)[0]
    assert R.compare(rec, rec.copy(), same_device=True)[0]
    many = with_pixels(0.012, 0.02)  # 1.2 % of pixels off: the share fails (PSNR is still high)
    ok, p, what = R.compare(rec, many, same_device=False)
    assert not ok and p > R.MIN_PSNR_DB and "1.20 %" in what
    far = with_pixels(0.008, 0.3)  # 0.8 % of pixels, far off: the PSNR fails (the share passes)
    ok, p, what = R.compare(rec, far, same_device=False)
    assert not ok and p < R.MIN_PSNR_DB and "0.80 %" in what
    drift = rec + np.float32(0.004)  # a systematic difference: every pixel
    assert not R.compare(rec, drift, same_device=False)[0]


def test_verify_on_another_device(tmp_path, capsys, monkeypatch):
    """run --verify where the re-render rounds differently (the same device built with
    -cl-unsafe-math-optimizations reports itself as another): not bit for bit, yet within the stated
    criterion, and the output says which criterion and how far the furthest frame is; a recording
    shifted by 0.01 everywhere fails it."""
    import re
    import shutil

    from workbench.gpu import context

    rec = tmp_path / "rec.zarr"
    args = [*ARGS[:-3], "--methods", "noaa,taa", "--quiet"]
    assert main(["run", str(BRICK_PAN), *args, "--out", str(tmp_path / "o"), "--record", str(rec)]) == 0
    shutil.copytree(rec, tmp_path / "shifted.zarr")
    monkeypatch.setenv("WORKBENCH_CL_OPTIONS", "-cl-unsafe-math-optimizations")
    monkeypatch.setattr(context, "_DEFAULT", context._DEFAULT)  # the command opens its own; restored after
    capsys.readouterr()
    assert main(["run", str(BRICK_PAN), *args, "--out", str(tmp_path / "v"), "--verify", str(rec)]) == 0
    out = capsys.readouterr().out
    assert "OK" in out and "other device: at most 1 % of pixels off by more than 0.002" in out
    far = re.search(r"furthest: (\w+) frame (\d+): .*max \|difference\| ([0-9.e+-]+)", out)
    assert far and float(far.group(3)) > 0, f"the re-render must differ from the recording at all: {out}"
    import zarr

    arr = zarr.open_array(str(tmp_path / "shifted.zarr" / "taa" / "color"), mode="r+")
    arr[1] = np.asarray(arr[1]) + np.float32(0.01)
    assert main(["run", str(BRICK_PAN), *args, "--out", str(tmp_path / "v2"), "--verify",
                 str(tmp_path / "shifted.zarr")]) == 1
    out = capsys.readouterr().out
    assert "taa frame 1: 768 pixels differ by more than 0.002 (100.00 %, bar 1 %)" in out and "FAILED" in out
    assert not (tmp_path / "v2").exists()
