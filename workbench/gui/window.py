"""The desktop workbench window: the VTK views inside a Qt shell with the controls (SPEC §8).

Model (workbench/gui/model.py), views (views.py) and controls (controls.py) are apart: the window
wires them. Frames render in child processes (sources.RenderProcesses) and a 30 ms timer takes
what has arrived, so the UI never waits on a render; a view whose frame is still computing says so.
Closing the window stops the render processes, mid-frame or not.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import vtkmodules.qt

vtkmodules.qt.PyQtImpl = "PySide6"  # before QVTKRenderWindowInteractor is imported

from PySide6 import QtCore, QtGui, QtWidgets  # noqa: E402
from vtkmodules.qt.QVTKRenderWindowInteractor import QVTKRenderWindowInteractor  # noqa: E402
from vtkmodules.vtkInteractionStyle import vtkInteractorStyleUser  # noqa: E402
from vtkmodules.vtkRenderingCore import vtkRenderWindow  # noqa: E402

from workbench.core.errors import WorkbenchError  # noqa: E402
from workbench.engine.session import Session  # noqa: E402
from workbench.gui.app import HELP, make_views  # noqa: E402
from workbench.gui.controls import ParamPanel, Transport  # noqa: E402
from workbench.gui.model import WorkbenchModel  # noqa: E402

POLL_MS = 30
PLAY_MS = 100  # at most 10 frames per second while playing, fewer when rendering is slower


def qt_app() -> QtWidgets.QApplication:
    return QtWidgets.QApplication.instance() or QtWidgets.QApplication(["workbench"])


def user_shader_rows(session: Session) -> list[tuple[str, list[tuple[str, float, float, float, str]]]]:
    """Per object with a user shader: ("<file> (<object>)", [(name, value, lo, hi, doc)])."""
    out = []
    scene = getattr(session, "scene", None)
    for o in getattr(scene, "objects", []) or []:
        info = o.user
        if info is None or not info.ranges:
            continue
        rows = [(name, float(o.params[i]), lo, hi, f"declared in {info.source}")
                for i, ((name, _), (lo, hi)) in enumerate(zip(info.params, info.ranges))]
        out.append((f"{o.material} ({o.name})", rows))
    return out


class WorkbenchWindow(QtWidgets.QMainWindow):
    def __init__(self, session: Session, source: Any = None, title: str | None = None,
                 stratified_choices: list[int] | None = None, replay: bool = False) -> None:
        super().__init__()
        from workbench.engine.loop import quality_frames
        from workbench.gui.sources import RenderProcesses

        self.replay = replay
        self.session = session
        src = source if source is not None else RenderProcesses(session, quality_frames(session))
        self.model = WorkbenchModel(session, src, stratified_choices=stratified_choices)
        self.frame = session.start
        self.playing = False
        self.difference = False
        self.flip = False  # the ꟻLIP error maps instead of the colours (exclusive with difference)
        self.recording: subprocess.Popen | None = None
        self.exporting: subprocess.Popen | None = None
        self._dirty = True
        self._shown: tuple | None = None
        self.setWindowTitle(title or f"workbench: {session.name or (session.source or session.scene.name)}")

        # The VTK views in a Qt widget, 1:1 pixels (fixed size: images are never resampled).
        self.vtk_window = vtkRenderWindow()
        self.vtk_widget = QVTKRenderWindowInteractor(self, rw=self.vtk_window)
        self.views = make_views(self.model, offscreen=False, window=self.vtk_window)
        self.vtk_widget.setFixedSize(*self.views.size)
        iren = self.vtk_window.GetInteractor()
        iren.SetInteractorStyle(vtkInteractorStyleUser())  # no camera moves: images stay pixel-exact
        iren.AddObserver("LeftButtonPressEvent", self._on_click)
        iren.AddObserver("MouseMoveEvent", self._on_drag)
        self._dragging = False
        iren.AddObserver("LeftButtonReleaseEvent", lambda *_: setattr(self, "_dragging", False))

        self.transport = Transport(session.start, self.model.last, self.go, self.set_playing, self.reset)
        central = QtWidgets.QWidget()
        lay = QtWidgets.QVBoxLayout(central)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.vtk_widget)
        lay.addWidget(self.transport)
        self.setCentralWidget(central)
        self.panel = ParamPanel(self.model.keys, self.model.params, self.set_param,
                                (self.model.stratified_n, self.model.stratified_choices), self.set_stratified,
                                editable=not replay, materials=user_shader_rows(session))
        dock = QtWidgets.QDockWidget("Parameters", self)
        dock.setWidget(self.panel)
        dock.setFeatures(QtWidgets.QDockWidget.NoDockWidgetFeatures)
        self.addDockWidget(QtCore.Qt.RightDockWidgetArea, dock)
        self._make_menus()
        self.statusBar().showMessage("starting the render processes...")

        self.timer = QtCore.QTimer(self)
        self.timer.timeout.connect(self.tick)
        self.timer.start(POLL_MS)
        self.play_timer = QtCore.QElapsedTimer()
        self.play_timer.start()
        self.model.request(self.frame)

    # {{{ menus and shortcuts

    def _action(self, menu: QtWidgets.QMenu, text: str, keys: list[str], slot, checkable: bool = False):
        a = QtGui.QAction(text, self)
        a.setShortcuts([QtGui.QKeySequence(k) for k in keys])
        a.setShortcutContext(QtCore.Qt.WindowShortcut)
        a.setCheckable(checkable)
        a.triggered.connect(slot)
        menu.addAction(a)
        self.addAction(a)  # shortcuts work while the VTK widget has the focus too
        return a

    def _make_menus(self) -> None:
        bar = self.menuBar()
        f = bar.addMenu("&File")
        self.open_action = self._action(f, "Open scene or session...", ["Ctrl+O"], self.open_dialog)
        self.save_action = self._action(f, "Save settings as session...", ["Ctrl+S"], self.save_dialog)
        self.record_action = self._action(f, "Record session...", ["Ctrl+R"], self.record_dialog)
        self.export_action = self._action(f, "Export video...", ["Ctrl+E"], self.export_dialog)
        self.save_action.setEnabled(not self.replay)
        self.record_action.setEnabled(not self.replay)
        self.quit_action = self._action(f, "Quit", ["Q", "Ctrl+Q"], self.close)
        p = bar.addMenu("&Playback")
        self.play_action = self._action(p, "Play / pause", ["Space"], lambda: self.set_playing(not self.playing))
        self.step_action = self._action(p, "Step forward", ["Right"], lambda: self.go(self.frame + 1))
        self.back_action = self._action(p, "Step back", ["Left"], lambda: self.go(self.frame - 1))
        self._action(p, "First frame", ["Home"], lambda: self.go(self.session.start))
        self._action(p, "Last frame rendered", ["End"], self._go_last_ready)
        self.reset_action = self._action(p, "Reset methods", ["R"], self.reset)
        v = bar.addMenu("&View")
        self.diff_action = self._action(v, "Difference to ground truth (x4)", ["D"], self.toggle_difference, True)
        self.flip_action = self._action(v, "FLIP error map against ground truth", ["F"], self.toggle_flip, True)
        self.zoom_action = self._action(v, "Zoom inset", ["Z"], self.toggle_zoom, True)
        self._action(v, "Zoom in", ["+", "="], lambda: self.set_zoom(magnification=self.views.zoom[3] * 2))
        self._action(v, "Zoom out", ["-"], lambda: self.set_zoom(magnification=self.views.zoom[3] / 2))
        h = bar.addMenu("&Help")
        self.help_action = self._action(h, "Keyboard shortcuts", ["H", "F1"], self.show_help)

    # }}}

    # {{{ what the controls do

    def go(self, t: int) -> None:
        """Show frame t (clamped to the session); frames up to it are requested if not rendered."""
        t = max(self.session.start, min(t, self.model.last))
        self.frame = t
        self.model.request(t)
        self._dirty = True

    def set_playing(self, playing: bool) -> None:
        self.playing = bool(playing)
        self.transport.show_playing(self.playing)
        if self.playing and self.frame >= self.model.last:
            self.go(self.session.start)

    def reset(self) -> None:
        self.model.reset()
        self._dirty = True

    def set_param(self, key: str, name: str, value: Any) -> None:
        try:
            self.model.set_params(key, **{name: value})
        except WorkbenchError as exc:
            self.statusBar().showMessage(str(exc))
        self._dirty = True

    def set_stratified(self, n: int) -> None:
        self.model.set_stratified(n)
        self._dirty = True

    def toggle_difference(self) -> None:
        self.difference = not self.difference
        self.flip = False if self.difference else self.flip
        self.diff_action.setChecked(self.difference)
        self.flip_action.setChecked(self.flip)
        self._dirty = True

    def toggle_flip(self) -> None:
        """The ꟻLIP error map of every method against the ground truth, beside (instead of) the ×4 difference."""
        self.flip = not self.flip
        self.difference = False if self.flip else self.difference
        self.flip_action.setChecked(self.flip)
        self.diff_action.setChecked(self.difference)
        self._dirty = True

    def toggle_zoom(self) -> None:
        self.set_zoom(on=not self.views.zoom[0])

    def set_zoom(self, on: bool | None = None, x: float | None = None, y: float | None = None,
                 magnification: float | None = None) -> None:
        """The linked zoom inset: the same region in every view."""
        self.views.set_zoom(self.views.zoom[0] if on is None else on, x, y, magnification)
        self.zoom_action.setChecked(self.views.zoom[0])
        self._render()

    def _on_click(self, iren, _event) -> None:
        hit = self.views.pick(*iren.GetEventPosition())
        if hit is not None:
            self._dragging = True
            self.set_zoom(on=True, x=hit[1], y=hit[2])

    def _on_drag(self, iren, _event) -> None:
        if self._dragging:
            hit = self.views.pick(*iren.GetEventPosition())
            if hit is not None:
                self.set_zoom(x=hit[1], y=hit[2])

    def _go_last_ready(self) -> None:
        t = self.frame
        while t + 1 <= self.model.last and self.model.ready(t + 1):
            t += 1
        self.go(t)

    def show_help(self) -> None:
        print(HELP)
        box = QtWidgets.QMessageBox(self)
        box.setWindowTitle("Keyboard shortcuts")
        box.setText(f"<pre>{HELP}</pre>")
        box.setModal(False)
        box.show()

    # }}}

    # {{{ files: open, save, record

    def open_dialog(self) -> None:
        path, _ = QtWidgets.QFileDialog.getOpenFileName(self, "Open scene or session", "",
                                                        "Sessions and scenes (*.toml *.json)")
        if path:
            self.open_path(Path(path))

    def open_path(self, path: Path) -> WorkbenchWindow | None:
        """Open another session or scene in a new window (this one closes); errors stay in this one."""
        from workbench.engine import session as sessions
        try:
            s = sessions.load(path)
        except WorkbenchError as exc:
            self.statusBar().showMessage(str(exc))
            box = QtWidgets.QMessageBox(QtWidgets.QMessageBox.Warning, "Cannot open", str(exc),
                                        QtWidgets.QMessageBox.Ok, self)
            box.setModal(False)  # never blocks the window (or a script driving it)
            box.show()
            return None
        w = WorkbenchWindow(s)
        w.show()
        self.close()
        return w

    def save_dialog(self) -> None:
        path, _ = QtWidgets.QFileDialog.getSaveFileName(self, "Save session", "session.toml",
                                                        "Session (*.toml *.json)")
        if path:
            self.save_path(Path(path))

    def save_path(self, path: Path) -> bool:
        """The current settings (parameters, stratified n) as a session file, written atomically."""
        s = self.model.session
        try:
            s.save(path)
        except (WorkbenchError, OSError) as exc:
            self.statusBar().showMessage(f"not saved: {exc}")
            return False
        self.statusBar().showMessage(f"saved {path}")
        return True

    def record_dialog(self) -> None:
        path = QtWidgets.QFileDialog.getSaveFileName(self, "Record to (a new .zarr folder)", "recording.zarr")[0]
        if path:
            self.record_path(Path(path))

    def record_path(self, path: Path) -> bool:
        """Record the current settings as `workbench run --record` would, in a background process
        (the same file as from the command line; the window stays responsive)."""
        if self.recording is not None and self.recording.poll() is None:
            self.statusBar().showMessage("a recording is already running")
            return False
        if path.exists():
            self.statusBar().showMessage(f"{path} exists (a recording is never overwritten)")
            return False
        session_file = path.with_name(path.name + ".session.toml")
        if not self.save_path(session_file):
            return False
        self._record_out = Path(tempfile.mkdtemp(prefix="workbench-record-"))
        self._record_log = open(self._record_out / "stderr.txt", "w+")  # a file: a full pipe would stall it
        self.recording = subprocess.Popen(
            [sys.executable, "-m", "workbench.cli", "run", str(session_file), "--record", str(path),
             "--out", str(self._record_out), "--quiet"], stdout=subprocess.DEVNULL, stderr=self._record_log)
        self._record_target = path
        self.statusBar().showMessage(f"recording {path}...")
        return True

    def export_dialog(self) -> None:
        path = QtWidgets.QFileDialog.getSaveFileName(self, "Export video", "session.mp4", "MP4 video (*.mp4)")[0]
        if path:
            self.export_video_path(Path(path))

    def video_command(self, path: Path, frames: int | None = None) -> list[str] | None:
        """`workbench video` for what the window shows: its methods (the stratified n chosen), the
        colour row and the difference or ꟻLIP row when on, the zoom inset's region when on, every
        frame of the session (or `frames`); the current settings are saved beside the video as a
        session (a replay window reads its recording instead). None (and a status line) if it cannot."""
        if self.replay:
            target = str(self.model.source.rec.path)
        else:
            session_file = path.with_name(path.name + ".session.toml")
            if not self.save_path(session_file):
                return None
            target = str(session_file)
        rows = "color" + (",diff" if self.difference else ",flip" if self.flip else "")
        cmd = [sys.executable, "-m", "workbench.cli", "video", target, "--out", str(path), "--methods",
               ",".join(self.model.keys), "--rows", rows, "--quiet"]
        if frames is not None:
            cmd += ["--frames", str(frames)]
        on, x, y, m = self.views.zoom
        if on:
            from workbench.gui.views import INSET

            w, h = self.session.size
            zw, zh = max(1, round(INSET * w / m)), max(1, round(INSET * h / m))
            x0, y0 = min(max(0, round(x - zw / 2)), w - zw), min(max(0, round(y - zh / 2)), h - zh)
            cmd += ["--zoom", f"{x0},{y0},{zw},{zh}"]
        return cmd

    def export_video_path(self, path: Path, frames: int | None = None) -> bool:
        """File > Export video: `workbench video` in a background process (the window stays responsive);
        the status bar says when it is written, or why not."""
        if self.exporting is not None and self.exporting.poll() is None:
            self.statusBar().showMessage("a video export is already running")
            return False
        cmd = self.video_command(path, frames)
        if cmd is None:
            return False
        self._export_log = tempfile.TemporaryFile("w+")  # a file: a full pipe would stall it
        self.exporting = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=self._export_log)
        self._export_target = path
        self.statusBar().showMessage(f"exporting {path}...")
        return True

    # }}}

    # {{{ the timer: take arrived frames, play, draw

    def tick(self) -> None:
        if self.model.poll():
            self._dirty = True
        if self.model.errors:
            self.statusBar().showMessage(self.model.errors[-1].strip().splitlines()[-1])
        if self.playing and self.play_timer.elapsed() >= PLAY_MS and self.model.ready(self.frame):
            if self.frame >= self.model.last:
                self.set_playing(False)
            else:
                self.play_timer.restart()
                self.go(self.frame + 1)
                self.model.request(min(self.frame + 1, self.model.last))  # one frame ahead
        if self.recording is not None and self.recording.poll() is not None:
            self._record_log.seek(0)
            rc, err = self.recording.returncode, self._record_log.read()
            self._record_log.close()
            self.statusBar().showMessage(f"recorded {self._record_target}" if rc == 0 else
                                         f"recording failed: {err.strip().splitlines()[-1] if err else rc}")
            self.recording = None
        if self.exporting is not None and self.exporting.poll() is not None:
            self._export_log.seek(0)
            rc, err = self.exporting.returncode, self._export_log.read()
            self._export_log.close()
            self.statusBar().showMessage(f"exported {self._export_target}" if rc == 0 else
                                         f"video export failed: {err.strip().splitlines()[-1] if err else rc}")
            self.exporting = None
        if not self.playing and self.model.ready(self.frame):
            self.model.want_groundtruth(self.frame)  # paused on an unmeasured frame: render its truth too
        if self._dirty:
            self._render()

    def _render(self) -> None:
        t = self.frame
        state = (t, self.difference, self.flip, self.model.stratified_n, len(self.model.gt),
                 tuple(len(v) for v in self.model.outputs.values()), tuple(self.model.gen.values()))
        if state != self._shown:  # the images changed (not just the zoom)
            self.views.show(self.model.images(t, self.difference, self.flip))
            self._shown = state
        else:
            self.vtk_window.Render()
        ready = self.model.ready(t)
        gt_left = len([f for f in self.model.gt_frames if f not in self.model.gt])
        self.transport.show_frame(t, "ready" if ready else "computing...")
        if not self.model.errors:
            self.statusBar().showMessage(("" if ready else f"frame {t} computing...  ") +
                                         (f"ground truth: {gt_left} frames to go" if gt_left else
                                          "ground truth: all frames"))
        self._dirty = False

    def wait_for(self, t: int, timeout_s: float = 300.0) -> bool:
        """Process events until frame t, every frame before it and their ground truth are in (scripts, tests)."""
        deadline = QtCore.QDeadlineTimer(int(timeout_s * 1000))
        app = qt_app()
        while not deadline.hasExpired():
            app.processEvents(QtCore.QEventLoop.AllEvents, 50)
            if self.model.errors:
                raise RuntimeError(self.model.errors[-1])
            frames_in = all(self.model.ready(f) for f in range(self.session.start, t + 1))
            gt_in = all(f in self.model.gt for f in self.model.gt_frames if f <= t)
            if frames_in and gt_in:
                self.tick()
                self._render()
                return True
            QtCore.QThread.msleep(10)
        return False

    def closeEvent(self, event: QtGui.QCloseEvent) -> None:
        self.timer.stop()
        self.model.close()
        self.vtk_widget.Finalize()  # release the GL context before Qt destroys the widget
        super().closeEvent(event)

    # }}}


def run_window(session: Session, screenshot: Path | None = None, frame: int | None = None) -> int:
    """`workbench gui SESSION`: the window until closed; with a screenshot path, open it, render
    `frame`, write the views (through VTK: Qt cannot grab GL widgets) and close."""
    qt_app()  # before any widget
    return _open(WorkbenchWindow(session), screenshot, frame, "did not finish rendering in time", 300.0)


def _open(w: WorkbenchWindow, screenshot: Path | None, frame: int | None, late: str, timeout_s: float) -> int:
    app = qt_app()
    w.show()
    if screenshot is None:
        print(HELP)
        return app.exec()
    t = w.session.start if frame is None else frame
    w.go(t)
    ok = w.wait_for(t, timeout_s)
    if ok:
        w.views.screenshot(screenshot)
    w.close()
    app.processEvents()
    if not ok:
        raise WorkbenchError(f"frame {t} {late}", field="--frame")
    return 0


def measure_fps(session: Session, frames: int) -> str:
    """Frames per second of the window with every method of the session on: from asking for `frames`
    frames to all of them shown (the ground truth renders beside, as in use), and the passes that
    dominate a frame (median ms over the frames, summed over methods)."""
    import statistics
    import time

    app = qt_app()
    w = WorkbenchWindow(session)
    w.show()
    w.go(session.start)
    if not w.wait_for(session.start, timeout_s=600):
        raise WorkbenchError("the first frame did not render", field="--measure-fps")
    last = min(session.start + frames, w.model.last)
    t0 = time.perf_counter()
    w.go(last)
    deadline = time.perf_counter() + 1800
    while not all(w.model.ready(t) for t in range(session.start, last + 1)) and time.perf_counter() < deadline:
        app.processEvents(QtCore.QEventLoop.AllEvents, 20)
        w._render()  # every arriving frame is drawn, as while playing
    dt = time.perf_counter() - t0
    n = last - session.start
    passes: dict[str, list[float]] = {}
    for k in w.model.keys:
        for t in range(session.start + 1, last + 1):
            for name, ms in w.model.outputs[k][t].ms.items():
                passes.setdefault(f"{k} {name}", []).append(ms)
    med = sorted(((statistics.median(v), name) for name, v in passes.items()), reverse=True)
    total = sum(m for m, _ in med)
    w.close()
    top = ", ".join(f"{name} {m:.1f} ms ({100 * m / total:.0f}%)" for m, name in med[:4])
    return (f"{session.size[0]}x{session.size[1]}, {len(w.model.keys)} methods ({', '.join(w.model.keys)}): "
            f"{n} frames in {dt:.1f} s = {n / dt:.2f} frames/s; GPU passes per frame {total:.0f} ms, "
            f"largest: {top}")


def run_replay_window(recording: Any, screenshot: Path | None = None, frame: int | None = None) -> int:
    """`workbench replay RECORDING`: the recorded frames in the same window; nothing re-rendered."""
    from workbench.gui.sources import RecordingSource
    from workbench.io.recording import replay_session

    qt_app()  # before any widget
    ss = sorted(int(k[2:]) for k in recording.methods if k.startswith("ss") and k[2:].isdigit())
    w = WorkbenchWindow(replay_session(recording), source=RecordingSource(recording),
                        title=f"workbench replay: {recording.path}", stratified_choices=ss or None, replay=True)
    return _open(w, screenshot, frame, "could not be read from the recording", 60.0)
