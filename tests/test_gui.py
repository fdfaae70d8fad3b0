"""The desktop workbench offscreen (VTK's EGL window, no display): the grid renders every view, the
screenshot has the expected layout, and changing τ_b changes the amortized view."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import BRICK_PAN, xvfb_display
from workbench.engine import session as sessions

W, H = 64, 48


@pytest.fixture(scope="module")
def shot(tmp_path_factory):
    # In a child process with no DISPLAY: the headless path (VTK through EGL) as a script meets it,
    # and this process never mixes EGL with the GLX windows of test_gui_window.py (Mesa refuses
    # shaders then).
    import os
    import subprocess
    import sys

    out = tmp_path_factory.mktemp("gui") / "shot.png"
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    p = subprocess.run([sys.executable, "-m", "workbench.cli", "gui", str(BRICK_PAN), "--size", f"{W}x{H}",
                        "--gt-samples", "8", "--frame", "4", "--screenshot", str(out)], env=env,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    import matplotlib.image

    return matplotlib.image.imread(out)[..., :3]


def _cells(img: np.ndarray, names: list[str]) -> dict[str, np.ndarray]:
    from workbench.gui.views import LABEL_PX

    cols = min(4, len(names))
    cells = {}
    for n, name in enumerate(names):
        r, c = divmod(n, cols)
        y0 = r * (H + LABEL_PX) + LABEL_PX
        cells[name] = img[y0 : y0 + H, c * W : (c + 1) * W]
    return cells


def test_screenshot_layout(shot):
    """Every view of the grid is drawn: method images non-blank and distinct, maps and plot present."""
    from workbench.gui.model import view_names

    names = view_names(sessions.load(BRICK_PAN).methods)
    rows = -(-len(names) // 4)
    assert shot.shape[:2] == (rows * (H + 18), 4 * W)
    cells = _cells(shot, names)
    for name in ("noaa", "jittered", "stratified", "amortized", "groundtruth", "psnr"):
        assert cells[name].std() > 0.02, f"{name} view is blank"
    assert np.abs(cells["noaa"] - cells["stratified"]).mean() > 0.01, "noaa and ss4 views are the same"
    # The eval map after start-up is all single evaluations: white.
    assert cells["amortized eval"].mean() > 0.95
    # Labels are drawn in the strip above each view (white text on the dark background).
    assert shot[:18, :W].max() > 0.8


def test_tau_b_changes_amortized_view():
    """Setting τ_b on the model re-renders the amortized method with it: its image changes, noaa's does not."""
    from workbench.gui.model import WorkbenchModel

    s = sessions.load(BRICK_PAN)
    s.size, s.gt_samples = (W, H), 8
    m = WorkbenchModel(s)
    m.render_to(8, with_groundtruth=False)
    a0, n0 = m.images(8)["amortized"][0].copy(), m.images(8)["noaa"][0].copy()
    m.set_params("amortized", tau_b=0.07)  # near σ_g²: α_τb forces α towards 1
    m.render_to(8, with_groundtruth=False)
    a1, n1 = m.images(8)["amortized"][0], m.images(8)["noaa"][0]
    assert np.abs(a1 - a0).mean() > 1e-3
    assert np.array_equal(n0, n1)
    assert s.params["amortized"]["tau_b"] == 0.07


def test_real_window_under_xvfb(tmp_path, shot):
    """A real X window (on an Xvfb display the test starts) renders frame 4 and closes without errors on stderr;
    its views are pixel-identical to the offscreen screenshot's (labels carry timings, so they may differ)."""
    import os
    import subprocess
    import sys

    import matplotlib.image

    with xvfb_display() as display:
        out = tmp_path / "window.png"
        env = dict(os.environ, DISPLAY=display)
        p = subprocess.run([sys.executable, "-m", "workbench.cli", "gui", str(BRICK_PAN), "--size", f"{W}x{H}",
                            "--gt-samples", "8", "--frame", "4", "--window", "--screenshot", str(out)],
                           env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    bad = [ln for ln in p.stderr.splitlines() if "ERR" in ln or "Traceback" in ln or "error" in ln.lower()]
    assert not bad, bad
    img = matplotlib.image.imread(out)[..., :3]
    assert img.shape == shot.shape
    from workbench.gui.model import view_names

    names = view_names(sessions.load(BRICK_PAN).methods)
    got, want = _cells(img, names), _cells(shot, names)
    for name in names:
        assert np.array_equal(got[name], want[name]), name


def test_psnr_plot_points_equal_run_metrics():
    """The live plot's points are the PSNRs `workbench run` reports for the same frames."""
    from workbench.engine.loop import run
    from workbench.gui.model import WorkbenchModel

    s = sessions.load(BRICK_PAN)
    s.size, s.gt_samples, s.frames, s.quality_every = (W, H), 8, 9, 4
    s.methods = ["noaa", "jittered", "ss2", "amortized"]
    m = WorkbenchModel(s)
    m.render_to(s.start + s.frames - 1)
    result = run(s, progress=False)
    want = {(r.method, r.frame): r.psnr for r in result.rows if r.psnr is not None}
    got = {(k, t): p for k, series in m.psnr.items() for t, p in series.items()}
    assert set(got) == set(want) and len(want) == 4 * 3
    for k in want:
        assert got[k] == want[k], k


def test_scalar_bars_and_map_views():
    """Map views of a method come from its MAPS; each gets a scalar bar over the range it is drawn in."""
    from workbench.gui.app import scalar_bars
    from workbench.gui.model import view_names

    names = view_names(["noaa", "ss2", "ss4", "amortized"])
    assert names[:3] == ["noaa", "stratified", "amortized"]
    assert [n for n in names if n.startswith("amortized ")] == ["amortized eval", "amortized N", "amortized alpha",
                                                                 "amortized fail"]
    bars = scalar_bars(names)
    assert bars["amortized N"][:2] == (0, 255) and bars["amortized eval"][2] == "eval" and "noaa" not in bars
