"""`workbench run` end to end (SPEC §7, §10): summary.json, frames.csv and the two PNGs of a tiny run."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import BRICK_PAN, BRICK_TOML, REPO
from workbench.cli import main
from workbench.gpu import context

ALL = ["noaa", "jittered", "ss2", "ss3", "ss4"]
# The five methods of SPEC §6.1–6.3, named explicitly (the session may list more).
TINY_ARGS = ["--size", "64x48", "--frames", "3", "--gt-samples", "16", "--quiet", "--methods", ",".join(ALL)]
METHOD_KEYS = {"psnr_mean", "psnr_min", "ssim_mean", "ms_per_frame", "evals_per_pixel_mean", "state_bytes"}


def run_cli(out: Path, *extra: str, target: Path = BRICK_PAN) -> dict:
    rc = main(["run", str(target), "--out", str(out), *TINY_ARGS, *extra])
    assert rc == 0
    return json.loads((out / "summary.json").read_text())


def read_rows(out: Path) -> list[dict[str, str]]:
    with open(out / "frames.csv", newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """brick_pan at 64×48, 3 frames, 16-sample ground truth (the session measures quality every 4th frame)."""
    out = tmp_path_factory.mktemp("run") / "out"
    return out, run_cli(out)


def test_summary_keys(tiny_run, gpu):
    """summary.json holds size, frames, device and each method's quality and cost figures."""
    out, s = tiny_run
    assert s["size"] == [64, 48] and s["frames"] == 3
    assert s["device"] == gpu.device_name
    # Beside it, the device's OpenCL type and what every kernel was built with (PoCL: a CPU, with
    # correctly rounded division and sqrt).
    assert s["device_type"] == gpu.info.type and s["build_options"] == gpu.build_options
    assert s["build_options"] == context.exactness_options(gpu.device) + gpu.options
    assert list(s["methods"]) == ALL
    for key, m in s["methods"].items():
        assert METHOD_KEYS <= set(m), key
        assert np.isfinite(m["psnr_mean"]) and m["psnr_min"] <= m["psnr_mean"] + 1e-9
        assert 0 < m["ssim_mean"] <= 1
        assert m["ms_per_frame"] > 0
    assert s["methods"]["jittered"]["state_bytes"] == 2 * 64 * 48 * 8
    assert s["methods"]["noaa"]["state_bytes"] == 0


def test_evals_per_pixel(tiny_run):
    """Evals per pixel are exactly 1, 1, 4, 9, 16 (noaa, jittered, ss2, ss3, ss4), in summary and per frame."""
    out, s = tiny_run
    assert [s["methods"][k]["evals_per_pixel_mean"] for k in ALL] == [1, 1, 4, 9, 16]
    rows = read_rows(out)
    for k, n in zip(ALL, [1, 1, 4, 9, 16]):
        assert {float(r["evals_per_pixel_mean"]) for r in rows if r["method"] == k} == {n}
        assert {float(r["evals_per_pixel_max"]) for r in rows if r["method"] == k} == {n}


def test_frames_csv(tiny_run):
    """frames.csv has one row per method and frame; quality is filled exactly on the summary's quality frames."""
    out, s = tiny_run
    rows = read_rows(out)
    assert [(r["method"], int(r["frame"])) for r in rows] == [(k, t) for k in ALL for t in range(3)]
    assert s["quality_frames"] == [0]  # brick_pan.toml: quality_every = 4
    for r in rows:
        measured = int(r["frame"]) in s["quality_frames"]
        assert (r["psnr"] != "") == measured and (r["ssim"] != "") == measured
        assert float(r["ms_per_frame"]) > 0
    for k in ALL:
        psnrs = [float(r["psnr"]) for r in rows if r["method"] == k and r["psnr"]]
        assert s["methods"][k]["psnr_mean"] == pytest.approx(np.mean(psnrs), rel=1e-5)
        assert s["methods"][k]["psnr_min"] == pytest.approx(min(psnrs), rel=1e-5)


def test_pngs(tiny_run):
    """side_by_side.png and psnr.png are real, non-blank PNG images."""
    import matplotlib.image as mpimg

    out, _ = tiny_run
    for name in ("side_by_side.png", "psnr.png"):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n", name
        img = mpimg.imread(out / name)
        assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100
        assert img[..., :3].std() > 0.05, f"{name} is blank"
    assert not list(out.glob(".*.tmp")), "no temp files left behind"


def test_quality_every_and_rerun(tmp_path, tiny_run):
    """--quality-every 2 measures frames 0 and 2 for every method; re-running reproduces the numbers exactly."""
    s = run_cli(tmp_path / "a", "--quality-every", "2")
    assert s["quality_frames"] == [0, 2] and s["quality_every"] == 2
    rows = read_rows(tmp_path / "a")
    for k in ALL:
        assert [int(r["frame"]) for r in rows if r["method"] == k and r["psnr"]] == [0, 2]
    # Same session, same device: the same numbers (frame 0 is measured in both runs).
    _, s0 = tiny_run
    rows0 = read_rows(tiny_run[0])
    for k in ALL:
        p0 = [r["psnr"] for r in rows0 if r["method"] == k and r["frame"] == "0"]
        p1 = [r["psnr"] for r in rows if r["method"] == k and r["frame"] == "0"]
        assert p0 == p1, k
    s2 = run_cli(tmp_path / "b", "--quality-every", "2")
    for k in ALL:
        for f in ("psnr_mean", "psnr_min", "ssim_mean", "evals_per_pixel_mean", "state_bytes"):
            assert s2["methods"][k][f] == s["methods"][k][f], (k, f)


def test_methods_subset_and_scene_target(tmp_path):
    """A scene file runs with session defaults; --methods picks and orders the methods reported."""
    s = run_cli(tmp_path / "out", "--methods", "ss2,noaa", target=BRICK_TOML)
    assert list(s["methods"]) == ["ss2", "noaa"]
    assert s["methods"]["ss2"]["psnr_mean"] > s["methods"]["noaa"]["psnr_mean"]
    assert {r["method"] for r in read_rows(tmp_path / "out")} == {"ss2", "noaa"}


def test_rerun_overwrites(tmp_path):
    """Running into a folder with earlier results replaces them (atomically, no temp files left)."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text('{"old": true}')
    s = run_cli(out, "--methods", "noaa", "--frames", "1")
    assert "old" not in s and list(s["methods"]) == ["noaa"]
    assert sorted(p.name for p in out.iterdir()) == ["frames.csv", "psnr.png", "side_by_side.png", "summary.json"]


WORKBENCH = Path(sys.executable).parent / "workbench"


@pytest.mark.skipif(not WORKBENCH.exists(), reason="the workbench command is not installed beside this Python")
def test_command_line(tmp_path):
    """The installed `workbench run` exits 0, prints one line per method and writes the four files."""
    out = tmp_path / "out"
    proc = subprocess.run([str(WORKBENCH), "run", str(BRICK_PAN), "--out", str(out), "--size", "64x48",
                           "--frames", "2", "--gt-samples", "16", "--methods", "noaa,ss2"],
                          capture_output=True, text=True, timeout=300, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert [ln.split()[0] for ln in lines[:2]] == ["noaa", "ss2"] and lines[-1].startswith("wrote ")
    assert sorted(p.name for p in out.iterdir()) == ["frames.csv", "psnr.png", "side_by_side.png", "summary.json"]


def test_quality_frames_start_and_step():
    """quality_start / quality_every pick the measured frames; a schedule that measures nothing is a clear error."""
    from workbench.core.errors import WorkbenchError
    from workbench.engine.loop import quality_frames
    from workbench.engine.session import load

    s = load(BRICK_PAN)
    s.start, s.frames, s.quality_every = 0, 60, 12
    assert quality_frames(s) == [0, 12, 24, 36, 48]
    s.quality_start = 12
    assert quality_frames(s) == [12, 24, 36, 48]
    s.quality_start = 5
    assert quality_frames(s) == [5, 17, 29, 41, 53]
    s.quality_start = 60
    with pytest.raises(WorkbenchError, match="quality_start"):
        quality_frames(s)


def test_pareto_front():
    """The Pareto front keeps exactly the points no other point beats on both cost and quality."""
    from workbench.experiments.bench import pareto

    pts = [(1.0, 20.0), (2.0, 25.0), (3.0, 24.0), (10.0, 30.0), (2.5, 25.0), (0.5, 10.0)]
    assert pareto(pts) == [5, 0, 1, 3]


def test_bench_writes_table_and_charts(tmp_path, capsys):
    """`workbench bench` on a tiny run writes bench.md/bench.csv with the bar lines and one chart per session."""
    assert main(["bench", str(BRICK_PAN), "--size", "32x24", "--frames", "3", "--methods", "noaa,ss2,amortized",
                 "--out", str(tmp_path), "--quiet"]) == 0
    md = (tmp_path / "bench.md").read_text()
    assert "| brick_pan | amortized |" in md and "B/px of state" in md
    assert (tmp_path / "brick_pan_chart.png").stat().st_size > 5000
