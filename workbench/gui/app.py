"""`workbench gui`: the model's frames in the VTK views; headless screenshots for scripts and CI.

Keys (interactive window): space play/pause, Right step forward, Left step back, d ground truth /
difference, h help, q quit.
"""

from __future__ import annotations

from pathlib import Path

from workbench.gui.model import WorkbenchModel
from workbench.gui.views import FrameViews
from workbench.session import Session

HELP = "space play/pause   Right/Left step   d ground truth/difference   h help   q quit"


class WorkbenchApp:
    def __init__(self, session: Session, offscreen: bool) -> None:
        self.model = WorkbenchModel(session)
        w, h = session.size
        self.views = FrameViews(self.model.view_names(), w, h, offscreen=offscreen)
        self.frame = session.start
        self.playing = False
        self.difference = False

    def show(self, t: int) -> None:
        t = max(self.model.session.start, min(t, self.model.session.start + self.model.session.frames - 1))
        self.model.render_to(t)
        self.frame = t
        self.views.show(self.model.images(t, self.difference))

    def screenshot(self, path: Path, frame: int) -> None:
        self.model.groundtruth(frame)  # a screenshot shows the ground truth of its frame
        self.show(frame)
        self.views.screenshot(path)

    def run_interactive(self) -> None:
        from vtkmodules.vtkRenderingCore import vtkRenderWindowInteractor

        iren = vtkRenderWindowInteractor()
        iren.SetRenderWindow(self.views.window)
        iren.Initialize()

        def on_key(obj, _event):
            key = obj.GetKeySym()
            if key == "space":
                self.playing = not self.playing
            elif key == "Right":
                self.show(self.frame + 1)
            elif key == "Left":
                self.show(self.frame - 1)
            elif key == "d":
                self.difference = not self.difference
                self.show(self.frame)
            elif key == "h":
                print(HELP)
            elif key in ("q", "Escape"):
                iren.TerminateApp()

        def on_timer(_obj, _event):
            if self.playing:
                self.show(self.frame + 1)

        iren.AddObserver("KeyPressEvent", on_key)
        iren.AddObserver("TimerEvent", on_timer)
        iren.CreateRepeatingTimer(100)
        self.show(self.frame)
        print(HELP)
        iren.Start()
