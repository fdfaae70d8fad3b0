"""The workbench window (Qt shell + VTK views) on an Xvfb display this module starts, driven by qtbot:
keys and buttons step and play, the slider seeks, the zoom inset moves in every view at once,
parameter widgets re-render their method, save/record/open work, closing mid-render is clean."""

from __future__ import annotations

import os
import shutil
import subprocess
import time

import numpy as np
import pytest

from conftest import BRICK_PAN
from workbench.engine import session as sessions

W, H = 64, 48


@pytest.fixture(scope="session", autouse=True)
def xvfb_display():
    """A virtual X display for this module's tests (Qt's offscreen platform cannot draw VTK views).
    Session scope: pytest-qt's QApplication (session scope) must find DISPLAY already set."""
    if shutil.which("Xvfb") is None:
        pytest.fail("Xvfb is not installed (scripts/setup.sh installs it)")
    display = f":{200 + os.getpid() % 700}"
    # The server must outlive this process: Qt and VTK hold X connections until the interpreter
    # exits, and Xlib ends a process whose server dies under it (exit 1). A watchdog shell stops
    # Xvfb once pytest has gone.
    watchdog = (f"Xvfb {display} -screen 0 1600x1200x24 -nolisten tcp >/dev/null 2>&1 & x=$!; "
                f"while kill -0 {os.getpid()} 2>/dev/null; do sleep 1; done; kill $x")
    subprocess.Popen(["sh", "-c", watchdog], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                     start_new_session=True)
    mp = pytest.MonkeyPatch()
    mp.setenv("DISPLAY", display)
    mp.setenv("QT_QPA_PLATFORM", "xcb")
    time.sleep(1.0)
    yield display
    mp.undo()


def _session(frames: int = 12):
    s = sessions.load(BRICK_PAN)
    s.size, s.gt_samples, s.frames = (W, H), 8, frames
    return s


@pytest.fixture
def window(qtbot):
    from workbench.gui.window import WorkbenchWindow

    w = WorkbenchWindow(_session())
    qtbot.addWidget(w)
    w.show()
    qtbot.waitExposed(w)
    yield w
    w.close()


def _wait_frame(qtbot, w, t: int, timeout: int = 120_000) -> None:
    qtbot.waitUntil(lambda: w.frame == t and w.model.ready(t), timeout=timeout)


def test_keys_step_three_frames_and_screenshot(qtbot, window, tmp_path):
    """Right three times: frame 3 renders in every view; the screenshot shows it; Left steps back."""
    from PySide6 import QtCore

    _wait_frame(qtbot, window, 0)
    from PySide6 import QtTest

    window.activateWindow()
    assert QtTest.QTest.qWaitForWindowActive(window)  # shortcuts go to the active window
    for _ in range(3):
        qtbot.keyClick(window.vtk_widget, QtCore.Qt.Key_Right)
    _wait_frame(qtbot, window, 3, timeout=60_000)
    qtbot.wait(100)
    out = tmp_path / "three.png"
    window.views.screenshot(out)
    import matplotlib.image

    img = matplotlib.image.imread(out)[..., :3]
    assert img.shape[:2] == (window.views.size[1], window.views.size[0])
    assert img.std() > 0.05
    labels = {n: v.label.GetInput() for n, v in window.views.views.items()}
    assert "computing" not in labels["noaa"] and "ms" in labels["amortized"]
    qtbot.keyClick(window.vtk_widget, QtCore.Qt.Key_Left)
    assert window.frame == 2


def test_play_pause_and_slider(qtbot, window):
    """Play advances frames by itself, pause stops them, the slider seeks (and renders up to) a frame."""
    _wait_frame(qtbot, window, 0)
    qtbot.mouseClick(window.transport.play_button, __import__("PySide6").QtCore.Qt.LeftButton)
    assert window.playing
    qtbot.waitUntil(lambda: window.frame >= 3, timeout=120_000)
    qtbot.mouseClick(window.transport.play_button, __import__("PySide6").QtCore.Qt.LeftButton)
    assert not window.playing
    stopped = window.frame
    qtbot.wait(600)
    assert window.frame == stopped
    window.transport.slider.setValue(9)
    _wait_frame(qtbot, window, 9)
    assert all(window.model.ready(t) for t in range(10))  # temporal methods rendered every frame before it


def test_zoom_inset_moves_in_all_views(qtbot, window):
    """A click in one view places the close-up there in every view; a click in another view moves them all."""
    _wait_frame(qtbot, window, 0)
    views = window.views
    iren = window.vtk_window.GetInteractor()

    def click(view: str, x: int, y: int) -> None:
        col, row = divmod(views.names.index(view), views.cols)[::-1]
        from workbench.gui.views import LABEL_PX

        dx = col * W + x
        dy = views.size[1] - 1 - (row * (H + LABEL_PX) + LABEL_PX + y)  # VTK: bottom-left origin
        iren.SetEventPosition(dx, dy)
        iren.InvokeEvent("LeftButtonPressEvent")
        iren.InvokeEvent("LeftButtonReleaseEvent")

    click("noaa", 20, 15)
    assert views.zoom[0] and window.zoom_action.isChecked()
    centres = {n: v.inset_camera()[:2] for n, v in views.views.items() if n != "psnr"}
    assert all(np.allclose(c, (20, 15)) for c in centres.values()), centres
    assert all(v.inset.GetDraw() for n, v in views.views.items() if n != "psnr")
    click("amortized", 40, 30)
    centres = {n: v.inset_camera()[:2] for n, v in views.views.items() if n != "psnr"}
    assert all(np.allclose(c, (40, 30)) for c in centres.values()), centres
    window.zoom_action.trigger()  # Z: off again
    assert not views.zoom[0] and not any(v.inset.GetDraw() for v in views.views.values())


def test_zoom_inset_shows_the_region_magnified(qtbot, window, tmp_path):
    """The inset's pixels are the region's pixels, each repeated `magnification` times (nearest)."""
    _wait_frame(qtbot, window, 0)
    window.set_zoom(on=True, x=32, y=24, magnification=4)
    out = tmp_path / "zoom.png"
    window.views.screenshot(out)
    import matplotlib.image

    from workbench.gui.views import INSET, LABEL_PX

    img = matplotlib.image.imread(out)[..., :3]
    cell = img[LABEL_PX:LABEL_PX + H, :W]  # noaa's view
    color = window.model.outputs["noaa"][0].color
    inset = cell[H - int(INSET * H) + 2:H - 2, W - int(INSET * W) + 2:W - 2]
    # Every inset pixel is one of the source image's pixels near (32, 24), within 8-bit rounding.
    crop = (np.clip(color[24 - 6:24 + 6, 32 - 8:32 + 8], 0, 1) * 255 + 0.5).astype(np.uint8).reshape(-1, 3) / 255.0
    d = np.abs(inset.reshape(-1, 1, 3) - crop.reshape(1, -1, 3)).max(axis=-1).min(axis=1)
    assert np.mean(d < 1.5 / 255) > 0.97


def test_tau_b_widget_re_renders_amortized_only(qtbot, window):
    _wait_frame(qtbot, window, 0)
    window.go(4)
    _wait_frame(qtbot, window, 4)
    a0 = window.model.outputs["amortized"][4].color.copy()
    n0 = window.model.outputs["noaa"][4].color.copy()
    gen = dict(window.model.gen)
    window.panel.widgets[("amortized", "tau_b")].setValue(0.07)
    assert window.model.session.params["amortized"]["tau_b"] == pytest.approx(0.07)
    assert window.model.gen["amortized"] == gen["amortized"] + 1 and window.model.gen["noaa"] == gen["noaa"]
    _wait_frame(qtbot, window, 4)
    assert np.abs(window.model.outputs["amortized"][4].color - a0).mean() > 1e-3
    assert np.array_equal(window.model.outputs["noaa"][4].color, n0)


def test_stratified_n_control(qtbot, window):
    _wait_frame(qtbot, window, 0)
    assert window.model.keys.count("ss4") == 1 and "ss2" not in window.model.keys
    window.panel.stratified_box.setCurrentText("2")
    assert "ss2" in window.model.keys and "ss4" not in window.model.keys
    _wait_frame(qtbot, window, 0)
    assert window.model.outputs["ss2"][0].evals.mean() == 4.0
    assert window.views.views["stratified"].label.GetInput().startswith("ss2")


def test_save_open_and_record(qtbot, window, tmp_path):
    """Save writes the current settings as a session; open loads it in a new window (a bad file keeps
    this one and says why); record writes the same recording `workbench run --record` does."""
    from workbench.io.recording import Recording

    _wait_frame(qtbot, window, 0)
    window.panel.widgets[("jittered", "alpha")].setValue(0.35)
    assert window.save_path(tmp_path / "saved.toml")
    s = sessions.load(tmp_path / "saved.toml")
    assert s.params["jittered"]["alpha"] == pytest.approx(0.35) and s.size == (W, H)

    bad = tmp_path / "bad.toml"
    bad.write_text("[session]\nversion = 99\n")
    assert window.open_path(bad) is None and window.isVisible()
    assert "version" in window.statusBar().currentMessage()

    s.frames = 3
    s.methods = ["noaa", "amortized"]
    s.save(tmp_path / "short.toml")
    other = window.open_path(tmp_path / "short.toml")
    qtbot.addWidget(other)
    assert other is not None and other.model.keys == ["noaa", "amortized"]
    assert other.record_path(tmp_path / "rec.zarr")
    qtbot.waitUntil(lambda: other.recording is None, timeout=240_000)
    assert "recorded" in other.statusBar().currentMessage()
    rec = Recording(tmp_path / "rec.zarr")
    assert rec.complete and rec.methods == ["noaa", "amortized"]
    other.close()


def test_close_mid_render_stops_the_render_processes(qtbot):
    from workbench.gui.window import WorkbenchWindow

    s = _session(frames=24)
    s.size = (128, 96)
    w = WorkbenchWindow(s)
    qtbot.addWidget(w)
    w.show()
    w.go(23)  # a lot of work queued
    qtbot.waitUntil(lambda: any(w.model.outputs.values()), timeout=120_000)
    procs = list(w.model.source.procs)
    t0 = time.monotonic()
    w.close()
    assert time.monotonic() - t0 < 10
    assert not any(p.is_alive() for p in procs)


def test_help_lists_every_shortcut(window):
    from workbench.gui.app import HELP

    keys = {a.shortcut().toString() for a in window.actions() if not a.shortcut().isEmpty()}
    assert {"Space", "Right", "Left", "D", "Z", "H", "Ctrl+O", "Ctrl+S", "Ctrl+R"} <= keys
    for k in keys:
        assert k in HELP, k


def test_replay_window_shows_recorded_frames(qtbot, tmp_path):
    """`workbench replay` in the window: the recorded colours and ground truth, nothing re-rendered."""
    from workbench.cli import main
    from workbench.gui.sources import RecordingSource
    from workbench.gui.window import WorkbenchWindow
    from workbench.io.recording import Recording, replay_session

    s = _session(frames=4)
    s.methods = ["noaa", "ss2", "ss3", "amortized"]
    s.quality_every = 2
    s.save(tmp_path / "s.toml")
    assert main(["run", str(tmp_path / "s.toml"), "--record", str(tmp_path / "r.zarr"), "--out",
                 str(tmp_path / "o"), "--quiet"]) == 0
    rec = Recording(tmp_path / "r.zarr")
    w = WorkbenchWindow(replay_session(rec), source=RecordingSource(rec), stratified_choices=[2, 3], replay=True)
    qtbot.addWidget(w)
    w.show()
    w.go(3)
    _wait_frame(qtbot, w, 3)
    assert w.model.keys == ["noaa", "ss3", "amortized"]
    assert np.array_equal(w.model.outputs["amortized"][3].color, rec.color("amortized", 3))
    assert sorted(w.model.gt) == [0, 2]
    for t in (0, 2):  # the plot's points are the recorded metrics
        assert w.model.psnr["noaa"][t] == pytest.approx(rec.metrics("noaa", t)["psnr"], abs=1e-9)
    assert not w.panel.widgets[("amortized", "tau_b")].isEnabled()
    w.close()


def test_measure_fps_reports_rate_and_passes():
    from workbench.gui.window import measure_fps

    s = _session(frames=4)
    s.methods = ["noaa", "amortized"]
    line = measure_fps(s, 3)
    assert "3 frames in" in line and "frames/s" in line and "amortized" in line, line
    fps = float(line.split(" = ")[1].split()[0])
    assert fps > 0


def test_replay_screenshot_headless(tmp_path):
    """`workbench replay R --screenshot`: the recorded frame in the views, no display, nothing rendered."""
    import matplotlib.image

    from workbench.cli import main
    from workbench.gui.views import LABEL_PX
    from workbench.io.recording import Recording

    s = _session(frames=3)
    s.methods = ["noaa", "amortized"]
    s.quality_every = 2
    s.save(tmp_path / "s.toml")
    assert main(["run", str(tmp_path / "s.toml"), "--record", str(tmp_path / "r.zarr"), "--out",
                 str(tmp_path / "o"), "--quiet"]) == 0
    assert main(["replay", str(tmp_path / "r.zarr"), "--screenshot", str(tmp_path / "r.png"), "--frame", "2"]) == 0
    img = matplotlib.image.imread(tmp_path / "r.png")[..., :3]
    from workbench.core.files import file_mode

    for f in (tmp_path / "r.png", tmp_path / "o" / "summary.json"):  # atomic writes keep the usual mode
        assert f.stat().st_mode & 0o777 == file_mode(), f
    rec = Recording(tmp_path / "r.zarr")
    want = (np.clip(rec.color("amortized", 2), 0, 1) * 255 + 0.5).astype(np.uint8) / 255.0
    got = img[LABEL_PX:LABEL_PX + H, W:2 * W]  # the second view: amortized
    assert np.abs(got - want).max() < 1.5 / 255
    # The same frame in the real window (this module's Xvfb), and a frame the recording lacks.
    import sys

    p = subprocess.run([sys.executable, "-m", "workbench.cli", "replay", str(tmp_path / "r.zarr"), "--window",
                        "--screenshot", str(tmp_path / "w.png"), "--frame", "2"], capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr
    win = matplotlib.image.imread(tmp_path / "w.png")[..., :3]
    assert np.abs(win[LABEL_PX:LABEL_PX + H, W:2 * W] - want).max() < 1.5 / 255
    assert main(["replay", str(tmp_path / "r.zarr"), "--screenshot", str(tmp_path / "x.png"), "--frame", "3"]) == 2
    assert not (tmp_path / "x.png").exists()


def test_flip_view_toggles_beside_the_difference_and_exports_video(qtbot, window, tmp_path):
    """F shows every method's ꟻLIP error map against the ground truth (its pixels are flip_evaluator's
    map in magma), D switches to the ×4 difference and F back; F again shows the colours. File >
    Export video writes what the window shows (the colour and ꟻLIP rows) with `workbench video`."""
    import imageio.v2 as imageio
    from PySide6 import QtCore, QtTest

    from workbench.analysis.flip import flip_map, flip_rgb
    from workbench.experiments.video import Layout

    assert window.wait_for(0, 240)
    window.activateWindow()
    assert QtTest.QTest.qWaitForWindowActive(window)
    view = window.views.views["amortized"]
    out = window.model.outputs["amortized"][0].color
    shown = lambda: view.buf.reshape(H, W, 3)[::-1].astype(int)  # noqa: E731 (VTK rows run bottom-up)
    as_u8 = lambda img: (np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8).astype(int)  # noqa: E731
    assert np.array_equal(shown(), as_u8(out))

    qtbot.keyClick(window.vtk_widget, QtCore.Qt.Key_F)
    qtbot.waitUntil(lambda: window.flip and window._shown is not None and window._shown[2], timeout=10_000)
    err, mean = flip_map(window.model.gt[0], out)
    assert mean > 0.01 and window.flip_action.isChecked() and not window.difference
    assert np.array_equal(shown(), as_u8(flip_rgb(err)))
    assert f"FLIP {mean:.4f}" in view.label.GetInput()
    assert "FLIP" in window.views.views["groundtruth"].label.GetInput()

    qtbot.keyClick(window.vtk_widget, QtCore.Qt.Key_D)  # the difference: FLIP off
    qtbot.waitUntil(lambda: window.difference and not window.flip, timeout=10_000)
    window._render()
    assert np.array_equal(shown(), as_u8(0.5 + 4 * (out - window.model.gt[0])))
    assert "FLIP" not in view.label.GetInput() and not window.flip_action.isChecked()

    qtbot.keyClick(window.vtk_widget, QtCore.Qt.Key_F)  # back to FLIP: the difference off
    qtbot.waitUntil(lambda: window.flip and not window.difference, timeout=10_000)
    window._render()
    assert np.array_equal(shown(), as_u8(flip_rgb(err)))

    video = tmp_path / "window.mp4"
    assert window.export_video_path(video, frames=2)
    qtbot.waitUntil(lambda: window.exporting is None, timeout=240_000)
    assert video.exists(), window.statusBar().currentMessage()
    frames = imageio.mimread(video, format="FFMPEG")
    size = Layout(window.model.keys, ("color", "flip"), (W, H)).size
    assert len(frames) == 2 and frames[0].shape == (size[1], size[0], 3)

    qtbot.keyClick(window.vtk_widget, QtCore.Qt.Key_F)  # off: the colours again
    qtbot.waitUntil(lambda: not window.flip, timeout=10_000)
    window._render()
    assert np.array_equal(shown(), as_u8(out))
