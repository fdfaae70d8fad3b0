"""VTK views of frame results: images shown pixel-exact, labelled, in one window's grid (SPEC §8).

The views only draw what they are given (NumPy images and text); they know nothing of methods or
sessions. `FrameViews.show()` takes a `FrameState` (the model, workbench/gui/model.py).
"""

from __future__ import annotations

import numpy as np
from vtkmodules.util.numpy_support import numpy_to_vtk
from vtkmodules.vtkCommonDataModel import vtkImageData
from vtkmodules.vtkRenderingCore import vtkImageActor, vtkRenderer, vtkRenderWindow, vtkTextActor

import vtkmodules.vtkInteractionStyle  # noqa: F401  (registers the default interactor style)
import vtkmodules.vtkRenderingFreeType  # noqa: F401  (text rendering)
import vtkmodules.vtkRenderingOpenGL2  # noqa: F401  (the OpenGL back end: EGL offscreen, X under Xvfb)

LABEL_PX = 18  # height of the label strip above each image


def eval_map_rgb(evals: np.ndarray) -> np.ndarray:
    """Fig. 9a colours: white for one evaluation, deeper reds for 2..5."""
    e = np.clip(evals, 1, 5)
    shade = (e - 1) / 4.0  # 0 for one evaluation, 1 for five
    return np.stack([np.ones_like(shade), 1 - 0.85 * shade, 1 - 0.85 * shade], axis=-1).astype(np.float32)


def colormap_rgb(values: np.ndarray, vmin: float, vmax: float, name: str = "viridis") -> np.ndarray:
    import matplotlib

    cmap = matplotlib.colormaps[name]
    x = np.clip((values - vmin) / max(vmax - vmin, 1e-12), 0, 1)
    return cmap(x)[..., :3].astype(np.float32)


class ImageView:
    """One image in one viewport: nearest filtering, parallel projection, 1:1 pixels, a label."""

    def __init__(self, window: vtkRenderWindow, width: int, height: int) -> None:
        self.w, self.h = width, height
        self.buf = np.zeros((height * width, 3), np.uint8)  # kept alive: VTK reads it without a copy
        self.image = vtkImageData()
        self.image.SetDimensions(width, height, 1)
        self.image.GetPointData().SetScalars(numpy_to_vtk(self.buf, deep=0))
        self.actor = vtkImageActor()
        self.actor.GetMapper().SetInputData(self.image)
        self.actor.InterpolateOff()  # pixel-exact
        self.renderer = vtkRenderer()
        self.renderer.AddActor(self.actor)
        self.renderer.SetBackground(0.12, 0.12, 0.14)
        self.label = vtkTextActor()
        self.label.GetTextProperty().SetFontSize(12)
        self.label.GetTextProperty().SetColor(1, 1, 1)
        self.renderer.AddViewProp(self.label)
        window.AddRenderer(self.renderer)

    def place(self, x0: float, y0: float, x1: float, y1: float, window_h: int) -> None:
        self.renderer.SetViewport(x0, y0, x1, y1)
        cam = self.renderer.GetActiveCamera()
        cam.ParallelProjectionOn()
        cx, cy = (self.w - 1) / 2, (self.h - 1) / 2
        cam.SetFocalPoint(cx, cy + LABEL_PX / 2, 0)
        cam.SetPosition(cx, cy + LABEL_PX / 2, 1000)
        cam.SetParallelScale((self.h + LABEL_PX) / 2)  # 1:1 pixels for a viewport of h + label pixels
        self.label.SetPosition(4, (y1 - y0) * window_h - LABEL_PX + 3)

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


class FrameViews:
    """A grid of ImageViews over one render window."""

    def __init__(self, names: list[str], width: int, height: int, offscreen: bool, cols: int = 4) -> None:
        self.names = names
        self.cols = min(cols, len(names))
        self.rows = -(-len(names) // self.cols)
        self.window = vtkRenderWindow()
        self.window.SetOffScreenRendering(1 if offscreen else 0)
        self.window.SetSize(self.cols * width, self.rows * (height + LABEL_PX))
        self.window.SetWindowName("amortized supersampling workbench")
        win_h = self.rows * (height + LABEL_PX)
        self.views: dict[str, ImageView] = {}
        for n, name in enumerate(names):
            v = ImageView(self.window, width, height)
            r, c = divmod(n, self.cols)
            v.place(c / self.cols, 1 - (r + 1) / self.rows, (c + 1) / self.cols, 1 - r / self.rows, win_h)
            self.views[name] = v

    def show(self, images: dict[str, tuple[np.ndarray | None, str]]) -> None:
        for name, (img, text) in images.items():
            if name in self.views:
                self.views[name].set(img, text)
        self.window.Render()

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
        os.replace(tmp, p)
