"""A user's own tests, guarding how the methods compare on the example scene.

They use the workbench's pytest plugin (installed with the package: nothing to import or
configure): `workbench_run` renders on the default OpenCL device and shares the ground truth
between the tests; `requires_opencl` skips them cleanly on a machine with no OpenCL device.
Run them with `pytest test_example.py` from this folder.
"""

from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
SESSION = HERE / "session.toml"  # names taa_wide.py in its plugins: the user method is loaded with it
SMALL = {"size": (32, 24), "frames": 4, "gt_samples": 16}

pytestmark = pytest.mark.requires_opencl


def test_amortized_antialiases_at_a_quarter_of_the_cost(workbench_run):
    res = workbench_run(SESSION, ["noaa", "ss4", "amortized"], **SMALL)
    assert res.evals("ss4") == 16 and res.evals("amortized") <= 4
    assert res.psnr("amortized") >= res.psnr("noaa") + 4
    assert res.psnr("amortized") >= res.psnr("ss4") - 4


def test_wide_clip_box_stays_close_to_taa(workbench_run):
    res = workbench_run(SESSION, ["taa", "taa_wide"], **SMALL)
    assert res.psnr("taa_wide") >= res.psnr("taa") - 3
    change = [row for row in res.frames("taa_wide") if row["psnr"] is not None]
    assert len(change) == 2  # frames 0 and 2 are measured (quality_every = 2)


def test_ground_truth_is_rendered_once(workbench_run, workbench_ground_truth):
    workbench_run(SESSION, ["noaa"], **SMALL)
    computed = workbench_ground_truth.computed
    workbench_run(SESSION, ["ss2"], **SMALL)
    assert workbench_ground_truth.computed == computed
