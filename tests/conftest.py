"""Shared fixtures: the OpenCL context, a private ground-truth cache, small scenes and sizes.

Everything runs on PoCL with no display. Scenes are small dicts (`scene_dict`) or the shipped
brick scene seen along a test camera (`brick_with_camera`); images are 48×36 to 96×72.
"""

from __future__ import annotations

import contextlib
import copy
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent
SESSIONS = REPO / "sessions"
BRICK_TOML = SESSIONS / "scenes" / "brick.toml"
BRICK_PAN = SESSIONS / "brick_pan.toml"

# tests/reference/ holds the NumPy references; make `import reference.x` work whatever the
# import mode, with or without tests/reference/__init__.py.
if str(TESTS) not in sys.path:
    sys.path.insert(0, str(TESTS))

# Small sizes (width, height) the tests use.
TINY = (48, 36)
SMALL = (64, 48)
MEDIUM = (96, 72)


# {{{ environment


@pytest.fixture(scope="session", autouse=True)
def workbench_cache(tmp_path_factory: pytest.TempPathFactory):
    """Ground truth is cached in a per-session tmp folder, never in ~ (subprocesses inherit it)."""
    mp = pytest.MonkeyPatch()
    path = tmp_path_factory.mktemp("workbench-cache")
    mp.setenv("WORKBENCH_CACHE", str(path))
    yield path
    mp.undo()


@pytest.fixture(scope="session")
def gpu():
    """The process-wide OpenCL context (PoCL in CI)."""
    from workbench.gpu.context import default_context

    return default_context()


# {{{ every device, every LANES (pyopencl's ctx_factory, for the kernel-against-reference tests)


def device_lanes() -> list[tuple[str, int]]:
    """(device spec, LANES) to run kernel tests with: every OpenCL device that builds kernels, with the LANES
    its probe picks (gpu/context.py choose_lanes), and PoCL (the portable CPU device) with both 1
    and 8. Empty where there is no device."""
    from workbench.gpu import context

    try:
        infos = context.devices()
    except context.GpuError:
        return []
    out = []
    for info in context.usable(infos):  # one that builds nothing says why in `workbench devices`
        for lanes in (1, 8) if info.pocl else (context.choose_lanes(info),):
            out.append((info.spec, lanes))
    return out


def _param_id(spec: str, lanes: int) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", spec).strip("_").lower() + f"-lanes{lanes}"


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    """A test that takes `cl_gpu` runs once per (device, LANES) of device_lanes()."""
    if "cl_gpu" in metafunc.fixturenames:
        params = device_lanes()
        metafunc.parametrize("cl_gpu", params, ids=[_param_id(*p) for p in params], indirect=True,
                             scope="session")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Tests run per device (cl_gpu, or test_materials' harness) are marked `per_device`:
    scripts/device-check.sh runs them with `-m per_device`."""
    for item in items:
        if "cl_gpu" in getattr(item, "fixturenames", ()) or "harness" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.per_device)


_CONTEXTS: dict[tuple[str, int], Any] = {}


@pytest.fixture(scope="session")
def cl_gpu(request: pytest.FixtureRequest):
    """A GpuContext on one device at one LANES (the default context where that is the one)."""
    from workbench.gpu.context import GpuContext, default_context

    spec, lanes = request.param
    ctx = _CONTEXTS.get((spec, lanes))
    if ctx is None:
        d = default_context()
        ctx = d if (d.info.spec, d.lanes) == (spec, lanes) else GpuContext(spec, lanes=lanes)
        _CONTEXTS[(spec, lanes)] = ctx
    return ctx


# }}}


# }}}


# {{{ scenes


def camera_table(camera: dict[str, Any]):
    """A `camera` table as a session would give it (for Scene.with_camera)."""
    from workbench.core.schema import Table

    return Table(copy.deepcopy(camera), "<test>", "camera")


STATIC_CAMERA = {"eye": [0, 0, 6], "target": [0, 0, 0], "fov_y": 40}
PAN_CAMERA = {"eye": [0, 0, 6], "target": [0, 0, 0], "fov_y": 40,
              "motion": {"type": "pan", "velocity": [0.013, 0.005, 0]}}


@pytest.fixture(scope="session")
def brick_scene():
    """The shipped brick scene (a 16×12 wall, static camera at distance 6)."""
    from workbench.core.scene import Scene

    return Scene.load(BRICK_TOML)


def brick_with_camera(camera: dict[str, Any]):
    """The shipped brick scene seen along another camera path."""
    from workbench.core.scene import Scene

    return Scene.load(BRICK_TOML).with_camera(camera_table(camera))


@pytest.fixture(scope="session")
def brick_pan():
    """The brick wall under the session's constant pan (sessions/brick_pan.toml's camera)."""
    return brick_with_camera(PAN_CAMERA)


@pytest.fixture(scope="session")
def brick_static():
    """The brick wall seen by a static camera."""
    return brick_with_camera(STATIC_CAMERA)


def wall(**over: Any) -> dict[str, Any]:
    """A brick wall object table (16×12 plane at z = 0)."""
    obj = {"name": "wall", "mesh": "plane", "size": [16, 12], "material": "brick"}
    obj.update(over)
    return obj


def scene_dict(objects: list[dict[str, Any]], camera: dict[str, Any] | None = None,
               light: dict[str, Any] | None = None, **head: Any) -> dict[str, Any]:
    """A scene as a plain dict (Scene.from_dict), with a static camera and one light by default."""
    d: dict[str, Any] = {
        "scene": {"name": head.pop("name", "test"), "background": [0.05, 0.05, 0.08], **head},
        "camera": copy.deepcopy(camera or STATIC_CAMERA),
        "objects": copy.deepcopy(objects),
        "lights": [copy.deepcopy(light or {"position": [3, 4, 8], "color": [1, 1, 1]})],
    }
    return d


def make_scene(objects: list[dict[str, Any]], camera: dict[str, Any] | None = None, **kw: Any):
    from workbench.core.scene import Scene

    return Scene.from_dict(scene_dict(objects, camera, **kw))


# A wood box sliding in front of a brick wall with background around it, under a panning camera:
# the scene the history methods (jittered, taa) are held to their references on.
SLIDING_BOX = {"name": "box", "mesh": "box", "size": [1.5, 1.5, 0.5], "translate": [-0.5, 0, 1], "material": "wood",
               "motion": {"type": "translate", "velocity": [0.25, 0.05, 0]}}
FAST_PAN_CAMERA = {"eye": [0, 0, 6], "target": [0, 0, 0], "fov_y": 40,
                   "motion": {"type": "pan", "velocity": [0.1, 0.04, 0]}}


@pytest.fixture(scope="session")
def sliding_box_scene():
    """A brick wall with background around it, a box sliding in front of it, and a panning camera."""
    return make_scene([wall(size=[5, 3.6]), SLIDING_BOX], FAST_PAN_CAMERA)


# }}}


# {{{ helpers


def renderer(scene, size: tuple[int, int] = SMALL, gpu_ctx=None):
    from workbench.engine.render import Renderer

    return Renderer(scene, size[0], size[1], gpu_ctx)


def cast_host(r, t: int, px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(p_obj (N, 4), n_obj (N, 4)) on the host for rays through screen positions px (..., 2) at frame t."""
    surf = r.cast(t, np.asarray(px, np.float32))
    return surf.p_obj.get().reshape(-1, 4), surf.n_obj.get().reshape(-1, 4)


def psnr(ref: np.ndarray, img: np.ndarray) -> float:
    err = np.mean((np.clip(ref, 0, 1).astype(np.float64) - np.clip(img, 0, 1)) ** 2)
    return float(10 * np.log10(1.0 / max(err, 1e-30)))


# }}}


@contextlib.contextmanager
def xvfb_display():
    """An Xvfb display of the test's own for child processes: yields its name (":N"), then stops it."""
    import os
    import shutil
    import subprocess
    import time

    if shutil.which("Xvfb") is None:
        pytest.fail("Xvfb is not installed (scripts/setup.sh installs it)")
    display = f":{300 + (os.getpid() + time.monotonic_ns() // 1000) % 600}"
    xvfb = subprocess.Popen(["Xvfb", display, "-screen", "0", "1280x1024x24", "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(1.0)
        yield display
    finally:
        xvfb.terminate()
        xvfb.wait(timeout=10)


def run_on_xvfb(script: str, cwd: Path, timeout: float = 300) -> str:
    """Run a Python script in a child process on an Xvfb display of its own; its stdout (the
    window tests that need a fresh process: a user method or shader loaded as a user would)."""
    import os
    import subprocess
    import sys

    with xvfb_display() as display:
        env = dict(os.environ, DISPLAY=display, QT_QPA_PLATFORM="xcb")
        p = subprocess.run([sys.executable, "-c", script], cwd=cwd, env=env, capture_output=True, text=True,
                           timeout=timeout)
    assert p.returncode == 0, p.stderr[-3000:]
    return p.stdout
