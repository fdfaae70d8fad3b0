"""VTK views of frame results: images shown pixel-exact, labelled, in one window's grid (SPEC §8).

The views only draw what they are given (NumPy images and text); they know nothing of methods or
sessions. `FrameViews.show()` takes {name: (image, label)} (from the model, workbench/gui/model.py).

The zoom inset (the paper's close-ups) is a second renderer over the corner of every view, on a
higher layer, looking at the same image data through a camera on the zoom region: one region for
all views, so the close-ups always compare the same pixels. Map views get a scalar bar.
"""

from __future__ import annotations

import numpy as np
import vtkmodules.vtkInteractionStyle  # noqa: F401  (registers the default interactor style)
import vtkmodules.vtkRenderingFreeType  # noqa: F401  (text rendering)
import vtkmodules.vtkRenderingOpenGL2  # noqa: F401  (the OpenGL back end: EGL offscreen, X under Xvfb)
from vtkmodules.util.numpy_support import numpy_to_vtk
from vtkmodules.vtkCommonCore import vtkLookupTable, vtkPoints
from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkImageData, vtkPolyData
from vtkmodules.vtkRenderingAnnotation import vtkScalarBarActor
from vtkmodules.vtkRenderingCore import (
    vtkActor,
    vtkActor2D,
    vtkCoordinate,
    vtkImageActor,
    vtkPolyDataMapper,
    vtkPolyDataMapper2D,
    vtkRenderer,
    vtkRenderWindow,
    vtkTextActor,
)

from workbench.io.colormaps import colormap_rgb, eval_map_rgb  # noqa: E402

LABEL_PX = 18  # height of the label strip above each image
INSET = 0.45  # the zoom inset's share of a view's width and height


def lookup_table(vmin: float, vmax: float, name: str) -> vtkLookupTable:
    """A VTK lookup table with the colours `colormap_rgb` / `eval_map_rgb` draw (for scalar bars)."""
    lut = vtkLookupTable()
    if name == "eval":
        cols = eval_map_rgb(np.arange(1, 6, dtype=np.float32))
    else:
        cols = colormap_rgb(np.linspace(vmin, vmax, 256), vmin, vmax, name)
    lut.SetNumberOfTableValues(len(cols))
    lut.SetRange(vmin, vmax)
    for i, c in enumerate(cols):
        lut.SetTableValue(i, float(c[0]), float(c[1]), float(c[2]), 1.0)
    lut.Build()
    return lut


class ImageView:
    """One image in one viewport: nearest filtering, parallel projection, 1:1 pixels, a label, a zoom inset."""

    def __init__(self, window: vtkRenderWindow, width: int, height: int) -> None:
        self.w, self.h = width, height
        self.buf = np.zeros((height * width, 3), np.uint8)  # kept alive: VTK reads it without a copy
        self.image = vtkImageData()
        self.image.SetDimensions(width, height, 1)
        self.image.GetPointData().SetScalars(numpy_to_vtk(self.buf, deep=0))
        self.actor = vtkImageActor()
        self.actor.GetMapper().SetInputData(self.image)
        self.actor.InterpolateOff()  # pixel-exact
        self.actor.GetMapper().BorderOn()  # edge pixels whole: without it the image spans centre to centre
        self.renderer = vtkRenderer()
        self.renderer.AddActor(self.actor)
        self.renderer.SetBackground(0.12, 0.12, 0.14)
        self.label = vtkTextActor()
        self.label.GetTextProperty().SetFontSize(12)
        self.label.GetTextProperty().SetColor(1, 1, 1)
        self.renderer.AddViewProp(self.label)
        window.AddRenderer(self.renderer)
        # The zoom inset: the same image data, another actor and camera, drawn over the corner.
        self.inset_actor = vtkImageActor()
        self.inset_actor.GetMapper().SetInputData(self.image)
        self.inset_actor.InterpolateOff()
        self.inset_actor.GetMapper().BorderOn()
        self.inset = vtkRenderer()
        self.inset.SetLayer(1)
        self.inset.InteractiveOff()
        self.inset.AddActor(self.inset_actor)
        self.inset.AddViewProp(_frame_actor())
        self.inset.DrawOff()
        window.AddRenderer(self.inset)
        self.outline = _rectangle_actor()
        self.outline.VisibilityOff()
        self.renderer.AddActor(self.outline)
        self.scalar_bar: vtkScalarBarActor | None = None
        self.viewport = (0.0, 0.0, 1.0, 1.0)

    def place(self, x0: float, y0: float, x1: float, y1: float, window_h: int) -> None:
        self.viewport = (x0, y0, x1, y1)
        self.renderer.SetViewport(x0, y0, x1, y1)
        cam = self.renderer.GetActiveCamera()
        cam.ParallelProjectionOn()
        cx, cy = (self.w - 1) / 2, (self.h - 1) / 2
        cam.SetFocalPoint(cx, cy + LABEL_PX / 2, 0)
        cam.SetPosition(cx, cy + LABEL_PX / 2, 1000)
        cam.SetParallelScale((self.h + LABEL_PX) / 2)  # 1:1 pixels for a viewport of h + label pixels
        self.label.SetPosition(4, (y1 - y0) * window_h - LABEL_PX + 3)
        # The inset sits in the image's bottom-right corner, INSET of its width and height.
        ih = (y1 - y0) * self.h / (self.h + LABEL_PX)  # the image's share of the viewport height
        self.inset.SetViewport(x1 - INSET * (x1 - x0), y0, x1, y0 + INSET * ih)
        self.inset.GetActiveCamera().ParallelProjectionOn()

    def add_scalar_bar(self, vmin: float, vmax: float, cmap: str, labels: int = 3) -> None:
        bar = vtkScalarBarActor()
        bar.SetLookupTable(lookup_table(vmin, vmax, cmap))
        bar.SetNumberOfLabels(labels)
        bar.SetOrientationToVertical()
        bar.GetPositionCoordinate().SetCoordinateSystemToNormalizedViewport()
        bar.GetPositionCoordinate().SetValue(0.02, 0.06)
        bar.SetWidth(0.14)
        bar.SetHeight(0.72)
        bar.SetBarRatio(0.35)
        bar.SetLabelFormat("%.3g")
        bar.UnconstrainedFontSizeOn()
        bar.GetLabelTextProperty().SetFontSize(9)
        bar.GetLabelTextProperty().SetColor(1, 1, 1)
        bar.GetLabelTextProperty().ShadowOn()
        self.renderer.AddViewProp(bar)
        self.scalar_bar = bar

    def set_zoom(self, on: bool, x: float, y: float, magnification: float, window_size: tuple[int, int]) -> None:
        """Show image pixels around (x, y) (top-left origin) magnified in the inset; outline them."""
        self.inset.SetDraw(1 if on else 0)
        self.outline.SetVisibility(1 if on else 0)
        if not on:
            return
        x0, y0, x1, y1 = self.inset.GetViewport()
        inset_w, inset_h = (x1 - x0) * window_size[0], (y1 - y0) * window_size[1]
        vy = self.h - 1 - y  # VTK's image origin is bottom-left
        cam = self.inset.GetActiveCamera()
        cam.SetFocalPoint(x, vy, 0)
        cam.SetPosition(x, vy, 1000)
        cam.SetParallelScale(inset_h / (2 * magnification))
        hw, hh = inset_w / (2 * magnification), inset_h / (2 * magnification)
        _set_rectangle(self.outline, x - hw, vy - hh, x + hw, vy + hh)

    def inset_camera(self) -> tuple[float, float, float]:
        """(x, y, half-height) the inset looks at, in image pixels with a top-left origin."""
        cam = self.inset.GetActiveCamera()
        fx, fy, _ = cam.GetFocalPoint()
        return fx, self.h - 1 - fy, cam.GetParallelScale()

    def set(self, rgb: np.ndarray | None, text: str) -> None:
        """Show an (H, W, 3) float image in [0, 1] (None: a 'computing' placeholder)."""
        if rgb is None:
            self.buf[:] = 40
            text = f"{text}  (computing...)"
        else:
            img = np.clip(np.nan_to_num(rgb), 0, 1)[::-1]  # VTK's origin is bottom-left
            self.buf[:] = (img * 255 + 0.5).astype(np.uint8).reshape(-1, 3)
        self.image.GetPointData().GetScalars().Modified()
        self.image.Modified()
        self.label.SetInput(text)


def _rectangle_actor() -> vtkActor:
    poly = vtkPolyData()
    pts = vtkPoints()
    pts.SetNumberOfPoints(4)
    poly.SetPoints(pts)
    lines = vtkCellArray()
    lines.InsertNextCell(5, [0, 1, 2, 3, 0])
    poly.SetLines(lines)
    mapper = vtkPolyDataMapper()
    mapper.SetInputData(poly)
    actor = vtkActor()
    actor.SetMapper(mapper)
    actor.GetProperty().SetColor(1.0, 0.85, 0.1)
    actor.GetProperty().SetLineWidth(1.0)
    actor.GetProperty().LightingOff()
    return actor


def _frame_actor() -> vtkActor2D:
    """A yellow frame around a viewport (the inset's border), in normalized viewport coordinates."""
    poly = vtkPolyData()
    pts = vtkPoints()
    for x, y in ((0.003, 0.003), (0.997, 0.003), (0.997, 0.997), (0.003, 0.997)):
        pts.InsertNextPoint(x, y, 0)
    poly.SetPoints(pts)
    lines = vtkCellArray()
    lines.InsertNextCell(5, [0, 1, 2, 3, 0])
    poly.SetLines(lines)
    coord = vtkCoordinate()
    coord.SetCoordinateSystemToNormalizedViewport()
    mapper = vtkPolyDataMapper2D()
    mapper.SetInputData(poly)
    mapper.SetTransformCoordinate(coord)
    actor = vtkActor2D()
    actor.SetMapper(mapper)
    actor.GetProperty().SetColor(1.0, 0.85, 0.1)
    return actor


def _set_rectangle(actor: vtkActor, x0: float, y0: float, x1: float, y1: float) -> None:
    poly = actor.GetMapper().GetInput()
    pts = poly.GetPoints()
    for i, (x, y) in enumerate(((x0, y0), (x1, y0), (x1, y1), (x0, y1))):
        pts.SetPoint(i, x, y, 1.0)  # z above the image plane
    pts.Modified()
    poly.Modified()


class FrameViews:
    """A grid of ImageViews over one render window, with one zoom region shared by all views."""

    def __init__(self, names: list[str], width: int, height: int, offscreen: bool, cols: int = 4,
                 scalar_bars: dict[str, tuple[float, float, str]] | None = None,
                 window: vtkRenderWindow | None = None) -> None:
        self.names = names
        self.w, self.h = width, height
        self.cols = min(cols, len(names))
        self.rows = -(-len(names) // self.cols)
        self.window = window if window is not None else vtkRenderWindow()
        self.window.SetNumberOfLayers(2)
        if window is None:
            self.window.SetOffScreenRendering(1 if offscreen else 0)
        self.size = (self.cols * width, self.rows * (height + LABEL_PX))
        self.window.SetSize(*self.size)
        self.window.SetWindowName("amortized supersampling workbench")
        win_h = self.size[1]
        self.views: dict[str, ImageView] = {}
        for n, name in enumerate(names):
            v = ImageView(self.window, width, height)
            r, c = divmod(n, self.cols)
            v.place(c / self.cols, 1 - (r + 1) / self.rows, (c + 1) / self.cols, 1 - r / self.rows, win_h)
            for bar_name, (lo, hi, cmap) in (scalar_bars or {}).items():
                if name == bar_name:
                    v.add_scalar_bar(lo, hi, cmap)
            self.views[name] = v
        self.zoom = (False, width / 2, height / 2, 4.0)

    def show(self, images: dict[str, tuple[np.ndarray | None, str]]) -> None:
        for name, (img, text) in images.items():
            if name in self.views:
                self.views[name].set(img, text)
        self.window.Render()

    def set_zoom(self, on: bool, x: float | None = None, y: float | None = None,
                 magnification: float | None = None) -> None:
        """One zoom region for every view: centre (x, y) in image pixels (top-left origin), kept inside
        the image; magnification 2..16."""
        _, x0, y0, m0 = self.zoom
        x = min(max(x0 if x is None else x, 0.0), self.w - 1.0)
        y = min(max(y0 if y is None else y, 0.0), self.h - 1.0)
        m = float(min(max(m0 if magnification is None else magnification, 2.0), 16.0))
        self.zoom = (on, x, y, m)
        for v in self.views.values():
            v.set_zoom(on and v is not self.views.get("psnr"), x, y, m, self.size)

    def pick(self, display_x: int, display_y: int) -> tuple[str, float, float] | None:
        """The view and image pixel (top-left origin) under a display position (VTK's, bottom-left origin)."""
        W, H = self.size
        col, row_from_bottom = int(display_x * self.cols // W), int(display_y * self.rows // H)
        row = self.rows - 1 - row_from_bottom
        n = row * self.cols + col
        if not (0 <= col < self.cols and 0 <= row < self.rows and n < len(self.names)):
            return None
        x = display_x - col * self.w
        y_in_cell = (H - 1 - display_y) - row * (self.h + LABEL_PX) - LABEL_PX  # from the image's top
        if not (0 <= y_in_cell < self.h):
            return None
        return self.names[n], float(x), float(y_in_cell)

    def screenshot(self, path) -> None:
        """Write the whole window as PNG, atomically."""
        import os
        import tempfile
        from pathlib import Path

        from vtkmodules.vtkIOImage import vtkPNGWriter
        from vtkmodules.vtkRenderingCore import vtkWindowToImageFilter

        self.window.Render()
        grab = vtkWindowToImageFilter()
        grab.SetInput(self.window)
        grab.ReadFrontBufferOff()
        grab.Update()
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=p.parent, suffix=".png")
        os.close(fd)
        writer = vtkPNGWriter()
        writer.SetFileName(tmp)
        writer.SetInputConnection(grab.GetOutputPort())
        writer.Write()
        from workbench.core.files import file_mode

        os.chmod(tmp, file_mode())
        os.replace(tmp, p)
