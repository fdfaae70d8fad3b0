"""A plain (not editable) install works from any folder: the sessions, shaders and α table are
package data found through importlib.resources, and nothing lands in site-packages under a
generic name (gpu, shaders, sessions)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """`pip install --no-deps --target` of the project: the files a wheel puts in site-packages
    (the dependencies come from this venv)."""
    src, target = tmp_path_factory.mktemp("src"), tmp_path_factory.mktemp("site")
    for name in ("pyproject.toml", "README.md", "workbench", "gpu", "shaders", "sessions"):  # setuptools builds in
        (shutil.copytree if (ROOT / name).is_dir() else shutil.copy2)(ROOT / name, src / name)  # the tree: a copy's
    p = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-compile", "--target",
                        str(target), str(src)], capture_output=True, text=True)
    if p.returncode != 0:
        pytest.fail("pip install failed:\n" + p.stdout[-2000:] + p.stderr[-2000:])
    return target


def test_nothing_installed_under_a_generic_name(installed):
    tops = sorted(p.name for p in installed.iterdir() if not p.name.endswith((".dist-info", ".egg-info")))
    assert tops == ["bin", "workbench"] or tops == ["workbench"], tops
    for sub in ("gpu/context.py", "shaders/amortized/gather.cl", "shaders/common", "sessions/brick_pan.toml",
                "sessions/scenes/brick.toml", "sessions/stress/fast_light.toml", "data/alpha_table.npz"):
        assert (installed / "workbench" / sub).exists(), sub


def test_plain_install_runs_the_default_session_from_another_folder(installed, tmp_path):
    env = dict(os.environ, PYTHONPATH=str(installed))
    code = ("import json, workbench, workbench.core.files as f, workbench.gpu.context as c, "
            "workbench.experiments.bench as b, workbench.experiments.stability as s\n"
            "print(json.dumps([workbench.__file__, str(f.SESSIONS_DIR), str(c.SHADER_DIR), "
            "[str(p) for p in b.DEFAULT_SESSIONS], str(s.STRESS_DIR)]))")
    p = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True, check=True)
    where, sessions, shaders, bench_defaults, stress = json.loads(p.stdout)
    for path in [where, sessions, shaders, stress, *bench_defaults]:
        assert Path(path).is_relative_to(installed) and Path(path).exists(), path
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "workbench.cli", "run", "--frames", "2", "--size", "32x24",
                        "--gt-samples", "4", "--methods", "noaa,amortized", "--quiet", "--out", str(out)],
                       cwd=tmp_path, env=env, capture_output=True, text=True)
    assert p.returncode == 0, p.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scene"] == "brick" and set(summary["methods"]) == {"noaa", "amortized"}
