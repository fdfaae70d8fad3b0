"""workbench.api (the Python API for scripts) and the pytest plugin's fixtures inside this suite:
settings over a session are checked as the file's fields; a run's results as plain data equal
`workbench run`'s; ground truth is shared between runs; the README's API snippet runs as written."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from conftest import BRICK_PAN, REPO
from workbench import api
from workbench.core.errors import WorkbenchError

SMALL = {"size": (32, 24), "frames": 4, "gt_samples": 8}


def test_load_applies_and_checks_settings():
    s = api.load(BRICK_PAN, **SMALL, methods="noaa, ss2", params={"jittered": {"alpha": 0.3}})
    assert (s.size, s.frames, s.gt_samples, s.methods) == ((32, 24), 4, 8, ["noaa", "ss2"])
    assert s.params["jittered"]["alpha"] == 0.3
    t = api.configure(s, frames=2)
    assert (t.frames, s.frames) == (2, 4)  # a copy: the session given is unchanged
    for bad, msg in [({"frames": 0}, "field 'frames': must be at least 1"),
                     ({"size": (32,)}, "field 'size': must be (width, height)"),
                     ({"methods": ["nope"]}, "field 'methods': unknown method 'nope'"),
                     ({"params": {"taa": {"gamma": math.nan}}}, "field 'params.taa.gamma': must be finite"),
                     ({"colour": 1}, "field 'colour': unknown setting")]:
        with pytest.raises(WorkbenchError, match=re.escape(msg)):
            api.configure(s, **bad)
    with pytest.raises(WorkbenchError, match="session or scene file not found"):
        api.load(REPO / "no_such_session.toml")


def test_run_results_as_plain_data(workbench_ground_truth, monkeypatch):
    """Result rows are the run's FrameRows; psnr() is summary.json's psnr_mean; the DataFrame (or,
    without pandas, a one-line error) has the same rows."""
    s = api.load(BRICK_PAN, **SMALL, quality_every=2)
    res = api.run(s, ["noaa", "ss2"], ground_truth=workbench_ground_truth)
    assert res.methods == ["noaa", "ss2"] and res.quality_frames == [0, 2]
    rows = res.frames("ss2")
    assert [r["frame"] for r in rows] == [0, 1, 2, 3] and set(rows[0]) == set(api.ROW_KEYS)
    assert rows[1]["psnr"] is None and rows[2]["psnr"] > 0
    summary = res.summary()["methods"]
    assert res.psnr("ss2") == pytest.approx(summary["ss2"]["psnr_mean"])
    assert res.psnr("ss2") > res.psnr("noaa")
    assert res.psnr("ss2", frame=2) == rows[2]["psnr"]
    assert res.evals("ss2") == 4.0 and res.image("ss2").shape == (24, 32, 3)
    with pytest.raises(WorkbenchError, match="'amortized' was not run"):
        res.psnr("amortized")
    df = res.to_dataframe()  # pandas is in the test extra
    assert list(df.columns) == list(api.ROW_KEYS) and len(df) == len(res.rows)
    assert df[df.method == "ss2"].psnr.mean() == pytest.approx(res.psnr("ss2"))
    import sys

    monkeypatch.setitem(sys.modules, "pandas", None)  # as where pandas is not installed: import fails
    with pytest.raises(WorkbenchError, match="needs pandas"):
        res.to_dataframe()


def test_ground_truth_store_is_shared(workbench_ground_truth):
    """A second run of the same session renders no ground truth and measures the same PSNR."""
    s = api.load(BRICK_PAN, **SMALL)
    first = api.run(s, ["noaa"], ground_truth=workbench_ground_truth)
    computed, hits = workbench_ground_truth.computed, workbench_ground_truth.hits
    again = api.run(s, ["noaa"], ground_truth=workbench_ground_truth)
    assert workbench_ground_truth.computed == computed > 0 and workbench_ground_truth.hits > hits
    assert [r["psnr"] for r in again.rows] == [r["psnr"] for r in first.rows]


def test_fixtures_in_this_suite(workbench_run, workbench_renderer, workbench_device):
    """The installed plugin's fixtures work beside tests/conftest.py's (no name clashes)."""
    res = workbench_run(BRICK_PAN, ["noaa", "amortized"], **SMALL)
    assert res.device == workbench_device.device_name
    s = api.load(BRICK_PAN, **SMALL)
    assert workbench_renderer(s) is workbench_renderer(api.load(BRICK_PAN, **SMALL))  # one per scene and size
    assert res.psnr("amortized") > res.psnr("noaa")


def test_run_refuses_a_renderer_of_another_size(workbench_renderer):
    s = api.load(BRICK_PAN, **SMALL)
    with pytest.raises(WorkbenchError, match="renderer is of another scene or size"):
        api.run(s, ["noaa"], renderer=workbench_renderer(s, (48, 36)))


def test_plugin_is_loaded_and_run(workbench_run):
    from workbench.engine import plugins
    try:
        assert api.load_plugin(REPO / "examples" / "taa_wide.py") == ["taa_wide"]
        assert "taa_wide" in api.methods()
        res = workbench_run(REPO / "examples" / "session.toml", ["taa", "taa_wide"], **SMALL)
        assert np.isfinite(res.psnr("taa_wide")) and res.frames("taa_wide")[0]["evals_mean"] == 1.0
    finally:
        plugins.unload_all()


def test_readme_api_snippet_runs_as_written(monkeypatch):
    """The README's Python API block, executed as it stands (from the repository root)."""
    text = (REPO / "README.md").read_text()
    block = re.search(r"<!-- api-example -->\s*```python\n(.*?)```", text, re.S)
    assert block, "README has no <!-- api-example --> python block"
    monkeypatch.chdir(REPO)
    ns: dict = {}
    exec(compile(block.group(1), "README.md", "exec"), ns)
    assert isinstance(ns["res"], api.Result)


def test_from_scene_runs_a_scene_dict(workbench_ground_truth):
    """A scene as a dict (as its TOML would read) runs like a session with the settings given."""
    import tomllib

    scene = tomllib.loads((REPO / "examples" / "scenes" / "wall.toml").read_text())
    s = api.from_scene(scene, size=(32, 24), frames=2, gt_samples=4, methods=["noaa"])
    res = api.run(s, ground_truth=workbench_ground_truth)
    assert res.methods == ["noaa"] and 5 < res.psnr("noaa") < 60
    with pytest.raises(WorkbenchError, match="field 'scene': must be a Scene, a scene file or a dict"):
        api.from_scene(42)


def test_api_surface_is_stable():
    """The names scripts rely on (README, examples/): changing them is an API_VERSION change."""
    import inspect

    assert api.API_VERSION == 1
    assert set(api.__all__) == {"API_VERSION", "ROW_KEYS", "SETTINGS", "GroundTruthStore", "Result", "WorkbenchError",
                                "configure", "from_scene", "load", "load_plugin", "methods", "run"}
    assert api.ROW_KEYS == ("method", "frame", "psnr", "ssim", "flicker", "ms", "wall_ms", "evals_mean", "evals_max",
                            "rays_per_pixel", "extra_evals", "error_region")
    assert list(inspect.signature(api.run).parameters) == ["session", "methods", "renderer", "ground_truth",
                                                           "progress", "settings"]
    for name in ("psnr", "ssim", "flicker", "ms", "evals", "frames", "image", "summary", "write", "to_dataframe"):
        assert callable(getattr(api.Result, name)), name
