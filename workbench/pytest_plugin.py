"""The workbench's pytest plugin (entry point `pytest11`: loaded by pytest wherever the package is
installed): write your own comparisons as tests.

    import pytest

    pytestmark = pytest.mark.requires_opencl        # skipped cleanly where there is no OpenCL device

    def test_amortized_holds_up(workbench_run):
        res = workbench_run("my_session.toml", ["amortized", "ss4"], size=(64, 48), frames=8)
        assert res.psnr("amortized") >= res.psnr("ss4") - 1

Fixtures (all named `workbench_*`, none autouse, so they clash with no project's own):

- `workbench_device`: the default OpenCL context (PoCL in CI; `$WORKBENCH_CL_DEVICE` picks
  another); skips the test where there is no device.
- `workbench_renderer(session_or_scene, size=None)`: a Renderer on that device, one per scene
  and size for the whole test session.
- `workbench_ground_truth`: a `workbench.api.GroundTruthStore` shared by the whole test session
  (ground-truth frames are rendered once, whichever test asks first).
- `workbench_session(path, **settings)`: `workbench.api.load`.
- `workbench_run(session, methods=None, **settings)`: `workbench.api.run` with the shared
  renderers and ground truth; returns a `workbench.api.Result`.

Marker: `requires_opencl` skips a test (with the reason) when no OpenCL device can be opened.
Nothing of the workbench is imported until a fixture or the marker needs it.
"""

from __future__ import annotations

from typing import Any

import pytest

MARKER = "requires_opencl"
_AVAILABLE: tuple[bool, str] | None = None


def opencl_available() -> tuple[bool, str]:
    """(True, device name) when the default OpenCL device opens, else (False, why); asked once."""
    global _AVAILABLE
    if _AVAILABLE is None:
        try:
            from workbench.engine.devices import use_device

            _AVAILABLE = (True, use_device(None).device_name)
        except Exception as exc:  # no platform, no device, a device that does not open
            text = str(exc).strip().splitlines()
            _AVAILABLE = (False, text[0] if text else type(exc).__name__)
    return _AVAILABLE


def _skip_without_opencl() -> None:
    ok, why = opencl_available()
    if not ok:
        pytest.skip(f"no OpenCL device: {why}")


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", f"{MARKER}: skip the test when no OpenCL device is present "
                            "(amortized-workbench)")


def pytest_runtest_setup(item: pytest.Item) -> None:
    if item.get_closest_marker(MARKER) is not None:
        _skip_without_opencl()


@pytest.fixture(scope="session")
def workbench_device() -> Any:
    """The default OpenCL context every Renderer of the test session uses."""
    _skip_without_opencl()
    from workbench.engine.devices import use_device

    return use_device(None)


@pytest.fixture(scope="session")
def workbench_ground_truth() -> Any:
    from workbench.api import GroundTruthStore

    return GroundTruthStore()


@pytest.fixture(scope="session")
def workbench_renderer(workbench_device: Any) -> Any:
    """renderer(session_or_scene, size=None): one Renderer per scene and size, kept for the session."""
    from workbench.engine.render import Renderer

    made: dict[tuple[int, tuple[int, int]], Any] = {}

    def renderer(target: Any, size: tuple[int, int] | None = None) -> Any:
        scene = getattr(target, "scene", target)
        w, h = size or getattr(target, "size", None) or (256, 192)
        key = (scene.digest(), (int(w), int(h)))
        if key not in made:
            made[key] = Renderer(scene, int(w), int(h), workbench_device)
        return made[key]

    return renderer


@pytest.fixture
def workbench_session() -> Any:
    """load(path, **settings): a session or scene file with settings over it (workbench.api.load)."""
    from workbench import api
    return api.load


@pytest.fixture(scope="session")
def workbench_run(workbench_renderer: Any, workbench_ground_truth: Any) -> Any:
    """run(session, methods=None, **settings) -> workbench.api.Result, with the shared renderer and ground truth."""
    from workbench import api
    def run(session: Any, methods: Any = None, **settings: Any) -> Any:
        s = api.load(session) if not hasattr(session, "scene") else session
        if methods is not None:
            settings["methods"] = methods
        s = api.configure(s, **settings)
        return api.run(s, renderer=workbench_renderer(s), ground_truth=workbench_ground_truth)

    return run
