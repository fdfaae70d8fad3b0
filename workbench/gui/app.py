"""`workbench gui`: the Qt window (workbench/gui/window.py) or, headless, the same views offscreen.

Headless (`--screenshot` without `--window`): VTK draws the views through EGL with no display
(Qt's offscreen platform cannot draw VTK widgets, ../shared/PLATFORM.md), every frame rendered in
this process; the PNG is the grid of views the window shows.
"""

from __future__ import annotations

from pathlib import Path

from workbench.core.errors import WorkbenchError
from workbench.engine.session import Session
from workbench.gui.model import WorkbenchModel, map_style, method_maps
from workbench.gui.views import FrameViews

HELP = """Space      play / pause
Right      step forward       Left   step back
Home       first frame        End    last frame rendered
D          ground truth / difference to it (x4)
F          FLIP error map of every method against the ground truth (instead of D's difference)
Z          zoom inset on / off (click a view to move it; it moves in every view)
+ / -      zoom inset magnification
R          reset: every method starts over
Ctrl+O     open a scene or session     Ctrl+S  save the settings as a session
Ctrl+R     record the session (workbench run --record)
Ctrl+E     export what the window shows as a video (workbench video)
H, F1      this help          Q, Ctrl+Q   quit"""


def scalar_bars(names: list[str]) -> dict[str, tuple[float, float, str]]:
    """Scalar bars for the map views, with the ranges and colour maps the model draws them in."""
    out = {}
    for name in names:
        key, _, kind = name.rpartition(" ")
        try:
            maps = method_maps(key) if key else []
        except WorkbenchError:  # a view named "x y" that is not a method's map
            maps = []
        if kind in maps:
            out[name] = map_style(key, kind)
    return out


def make_views(model: WorkbenchModel, offscreen: bool, window=None) -> FrameViews:
    names = model.view_names()
    w, h = model.session.size
    return FrameViews(names, w, h, offscreen=offscreen, scalar_bars=scalar_bars(names), window=window)


class WorkbenchApp:
    """The views offscreen, frames rendered in this process (scripts, CI, `--screenshot`)."""

    def __init__(self, session: Session, offscreen: bool = True, source=None) -> None:
        self.model = WorkbenchModel(session, source)
        self.views = make_views(self.model, offscreen)
        self.frame = session.start
        self.difference = False
        self.flip = False  # the ꟻLIP error maps instead of the colours (as the window's F)

    def show(self, t: int) -> None:
        s = self.model.session
        t = max(s.start, min(t, s.start + s.frames - 1))
        self.model.render_to(t)
        self.frame = t
        self.views.show(self.model.images(t, self.difference, self.flip))

    def screenshot(self, path: Path, frame: int) -> None:
        if hasattr(self.model.source, "groundtruth"):
            self.model.groundtruth(frame)  # a screenshot shows the ground truth of its frame
        self.show(frame)
        self.views.screenshot(path)
