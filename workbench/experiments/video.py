"""`workbench video`: a session's methods side by side, frame by frame, as an MP4 (H.264).

The grid has one column per method and one for the ground truth, and one row per kind asked
for (`--rows`):

    color   the method's frame (the ground truth's in its column), as the GUI shows it
    diff    0.5 + 4 × (method − ground truth), the GUI's ×4 difference
    flip    the ꟻLIP error map against the ground truth (workbench/analysis/flip.py, magma over [0, 1])
    eval    shader evaluations per pixel (Fig. 9a colours: white 1, deeper reds 2..5)

Each cell has a label strip above it (method, kind, the frame's mean ꟻLIP or evals per pixel;
the ground-truth cell names the frame). `--zoom x,y,w,h` shows that region of every image
(top-left origin, image pixels), magnified by the largest whole factor that keeps a cell within
the image's size. A cell the data cannot fill (a frame without ground truth in a recording, the
ground-truth column of the diff/flip/eval rows, a recorded method without an eval map) is dark
grey and says why.

From a session the methods render frame by frame from its start, with its ground truth (at
`--gt-samples`, cached as for `run`); from a recording (`workbench run --record`) every image
is read back, nothing renders (no renderer, no OpenCL). Encoded by ffmpeg from the
`imageio-ffmpeg` wheel (which bundles its own binary), libx264, yuv420p, CRF 18 (`--crf`); the size is
the grid's, rounded up to even (H.264's 4:2:0 needs it) with dark padding, never resampled.
The file is written to a temp file beside the target and renamed at the end: a failure or an
interrupt leaves no file behind.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.errors import WorkbenchError
from workbench.core.files import file_mode
from workbench.io.colormaps import eval_map_rgb

ROWS = ("color", "diff", "flip", "eval")
LABEL_PX = 14
BLANK = 0.16  # grey of a cell with nothing to show
CRF = 18
MAX_FPS = 120


# {{{ options


def parse_rows(text: str) -> tuple[str, ...]:
    rows = tuple(r.strip() for r in text.split(","))
    bad = [r for r in rows if r not in ROWS]
    if not text.strip() or bad:
        raise WorkbenchError(f"'{bad[0] if bad else text}' is not one of {', '.join(ROWS)}", field="--rows")
    if len(set(rows)) != len(rows):
        raise WorkbenchError(f"'{text}' names a row twice", field="--rows")
    return rows


def parse_zoom(text: str, w: int, h: int) -> tuple[int, int, int, int]:
    try:
        x, y, zw, zh = (int(v) for v in text.split(","))
    except ValueError:
        raise WorkbenchError(f"'{text}' is not x,y,w,h (whole pixels, e.g. 32,24,64,48)", field="--zoom") from None
    if zw < 1 or zh < 1 or x < 0 or y < 0 or x + zw > w or y + zh > h:
        raise WorkbenchError(f"region {x},{y},{zw},{zh} is not inside the {w}x{h} image (x, y >= 0, w, h >= 1)",
                             field="--zoom")
    return x, y, zw, zh


def check_out(path: str) -> Path:
    out = Path(path)
    if out.suffix.lower() != ".mp4":
        raise WorkbenchError(f"'{path}' does not end in .mp4", field="--out")
    if out.is_dir():
        raise WorkbenchError(f"'{path}' is a folder", field="--out")
    if not out.parent.is_dir():
        raise WorkbenchError(f"folder '{out.parent}' does not exist", field="--out")
    return out


def check_crf(crf: int) -> int:
    if not 0 <= crf <= 51:
        raise WorkbenchError(f"must be at least 0 (lossless) and at most 51, got {crf}", field="--crf")
    return crf


def check_fps(fps: float) -> float:
    if not (fps == fps and 0 < fps <= MAX_FPS):  # NaN too
        raise WorkbenchError(f"must be more than 0 and at most {MAX_FPS}, got {fps:g}", field="--fps")
    return fps


@dataclass
class Layout:
    """Where each image goes: the cell size (the zoom region magnified) and the grid around it."""

    methods: list[str]
    rows: tuple[str, ...]
    image_size: tuple[int, int]  # (w, h) of the frames
    zoom: tuple[int, int, int, int] | None = None

    @property
    def magnification(self) -> int:
        if self.zoom is None:
            return 1
        w, h = self.image_size
        return max(1, min(w // self.zoom[2], h // self.zoom[3]))

    @property
    def cell(self) -> tuple[int, int]:
        if self.zoom is None:
            return self.image_size
        k = self.magnification
        return self.zoom[2] * k, self.zoom[3] * k

    @property
    def columns(self) -> list[str]:
        return [*self.methods, "groundtruth"]

    @property
    def grid(self) -> tuple[int, int]:
        """(width, height) of the grid, before padding to even."""
        cw, ch = self.cell
        return len(self.columns) * cw, len(self.rows) * (ch + LABEL_PX)

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) of the video: the grid rounded up to even."""
        gw, gh = self.grid
        return gw + gw % 2, gh + gh % 2

    def crop(self, img: np.ndarray) -> np.ndarray:
        if self.zoom is not None:
            x, y, zw, zh = self.zoom
            img = img[y:y + zh, x:x + zw]
        k = self.magnification
        return img if k == 1 else np.repeat(np.repeat(img, k, axis=0), k, axis=1)

    def origin(self, row: int, col: int) -> tuple[int, int]:
        """(x, y) of the image (below its label) of a cell, in the video frame."""
        cw, ch = self.cell
        return col * cw, row * (ch + LABEL_PX) + LABEL_PX


# }}}


# {{{ where the frames come from


class RecordingFrames:
    """A recording's images, read back (nothing renders)."""

    def __init__(self, rec: Any) -> None:
        self.rec = rec
        self.methods = list(rec.methods)
        self.size = tuple(rec.attrs["size"])
        self.start = rec.start
        self.available = min(rec.frames_done.get(m, 0) for m in self.methods)
        self.what = f"recording {rec.path}"

    def frame(self, methods: list[str], t: int,
              eval_row: bool) -> tuple[dict[str, tuple[np.ndarray, np.ndarray | None]], np.ndarray | None]:
        from workbench.io.recording import _groundtruth

        out = {}
        for m in methods:
            ev = None
            if eval_row:
                ev = self.rec.maps(m, t).get("eval")
                if ev is None:  # a method with the same count everywhere needs no map
                    v = self.rec.metrics(m, t)
                    if v["evals_mean"] is not None and v["evals_mean"] == v["evals_max"]:
                        ev = np.full(self.size[::-1], v["evals_mean"], np.float32)
            out[m] = (self.rec.color(m, t), ev)
        return out, _groundtruth(self.rec, t)


class SessionFrames:
    """A session's methods rendered here, frame by frame in order (temporal methods need every frame)."""

    def __init__(self, session: Any) -> None:
        self.session = session
        self.methods = list(session.methods)
        self.size = tuple(session.size)
        self.start = session.start
        self.available = session.frames
        self.what = f"session {session.source or session.name}"
        self._methods: dict[str, Any] = {}
        self._renderer = None
        self._gt = None

    def _open(self, methods: list[str]) -> None:
        from workbench.engine.groundtruth import GroundTruth
        from workbench.engine.methods import make_method
        from workbench.engine.render import Renderer

        s = self.session
        self._renderer = Renderer(s.scene, *s.size)
        self._gt = GroundTruth(self._renderer, samples=s.gt_samples, seed=s.seed)
        for m in methods:
            self._methods[m] = make_method(m, self._renderer, s.params.get(m), seed=s.seed)

    def frame(self, methods: list[str], t: int, eval_row: bool):
        if self._renderer is None:
            self._open(methods)
        out = {}
        for m in methods:
            o = self._methods[m].render(t)
            out[m] = (o.color, o.maps.get("eval", o.evals) if eval_row else None)
        return out, self._gt.render(t)


def open_target(target: str, session_options: dict[str, Any]) -> RecordingFrames | SessionFrames:
    """A recording (a folder with zarr.json) or a session/scene file, options checked as for `run`."""
    p = Path(target)
    if p.is_dir():
        from workbench.io.recording import Recording

        if any(v is not None for v in session_options.values()):
            opt = next(k for k, v in session_options.items() if v is not None)
            raise WorkbenchError("applies to a session, not to a recording (its images are read back as recorded)",
                                 field="--" + opt.replace("_", "-"))
        return RecordingFrames(Recording(p))
    from workbench.core.schema import check_size
    from workbench.engine import session as sessions

    s = sessions.load(target)
    if session_options.get("size") is not None:
        from workbench.core.schema import parse_size

        s.size = parse_size(session_options["size"])
        check_size(*s.size, field="--size")
    if session_options.get("gt_samples") is not None:
        s.gt_samples = sessions.check_setting("gt_samples", session_options["gt_samples"], field="--gt-samples")
    return SessionFrames(s)


# }}}


# {{{ composing and writing


def _label_font():
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=11)
    except TypeError:  # Pillow without FreeType: the bitmap font
        return ImageFont.load_default()


def compose(layout: Layout, t: int, images: dict[str, tuple[np.ndarray, np.ndarray | None]],
            gt: np.ndarray | None, font: Any = None) -> np.ndarray:
    """One video frame: (height, width, 3) uint8, labelled."""
    from PIL import Image, ImageDraw

    from workbench.analysis.flip import flip_map, flip_rgb

    W, H = layout.size
    cw, ch = layout.cell
    canvas = np.zeros((H, W, 3), np.float32)
    labels: list[tuple[int, int, str]] = []
    for r, kind in enumerate(layout.rows):
        for c, name in enumerate(layout.columns):
            x, y = layout.origin(r, c)
            img, text = None, ""
            if name == "groundtruth":
                if kind == "color" and gt is not None:
                    img, text = gt, f"ground truth, frame {t}"
                elif kind == "color":
                    text = f"frame {t}: no ground truth"
                else:
                    text = f"frame {t}" if r == 0 else ""
            else:
                color, evals = images[name]
                if kind == "color":
                    img, text = color, name
                elif kind == "eval":
                    if evals is None:
                        text = f"{name}: no eval map"
                    else:
                        img, text = eval_map_rgb(evals), f"{name} {float(np.mean(evals)):.2f} evals/px"
                elif gt is None:
                    text = f"{name} {kind}: no ground truth"
                elif kind == "diff":
                    img, text = np.clip(0.5 + 4 * (color - gt), 0, 1), f"{name} diff x4"
                else:
                    err, mean = flip_map(gt, color)
                    img, text = flip_rgb(err), f"{name} FLIP {mean:.3f}"
            cell = np.full((ch, cw, 3), BLANK, np.float32) if img is None else layout.crop(np.asarray(img)[..., :3])
            canvas[y:y + ch, x:x + cw] = np.clip(np.nan_to_num(cell), 0, 1)
            labels.append((x + 3, y - LABEL_PX + 1, text))
    frame = Image.fromarray((canvas * 255 + 0.5).astype(np.uint8))
    font = font or _label_font()
    for x, y, text in labels:
        if text:  # drawn into the cell's own strip: a long label is cut at the cell's edge
            strip = Image.new("RGB", (cw - 3, LABEL_PX), (0, 0, 0))
            ImageDraw.Draw(strip).text((0, 0), text, fill=(235, 235, 235), font=font)
            frame.paste(strip, (x, y))
    return np.asarray(frame)


def write_video(source: RecordingFrames | SessionFrames, layout: Layout, frames: list[int], out: Path, fps: float,
                progress: bool = True, crf: int = CRF) -> Path:
    """Encode the grid of each frame into `out` (atomically); returns `out`."""
    import imageio_ffmpeg
    from tqdm import tqdm

    W, H = layout.size
    font = _label_font()
    eval_row = "eval" in layout.rows
    term = _Term.install()  # before the temp file exists: once it does, a SIGTERM removes it
    writer, tmp = None, None
    try:
        fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.stem}.", suffix=".tmp.mp4")
        os.close(fd)
        writer = imageio_ffmpeg.write_frames(tmp, (W, H), fps=fps, codec="libx264", pix_fmt_in="rgb24",
                                             pix_fmt_out="yuv420p", quality=None, macro_block_size=1,
                                             output_params=["-crf", str(crf), "-preset", "medium",
                                                            "-movflags", "+faststart"],
                                             ffmpeg_log_level="error")
        with term.held():  # starts ffmpeg
            writer.send(None)
        for t in tqdm(frames, desc="video", unit="frame", disable=not progress, file=sys.stderr):
            images, gt = source.frame(layout.methods, t, eval_row)
            data = np.ascontiguousarray(compose(layout, t, images, gt, font)).tobytes()
            with term.held():
                writer.send(data)
        with term.held():
            writer.close()
        writer = None
        os.chmod(tmp, file_mode())  # the mode open() gives
        os.replace(tmp, out)
    except BaseException:
        term.hold = True  # the clean-up runs to its end (a second SIGTERM changes nothing)
        if writer is not None:
            try:
                writer.close()  # ffmpeg gets EOF and is waited for: it cannot write the file after this
            except Exception:  # noqa: BLE001 (ffmpeg already gone: the temp file goes anyway)
                pass
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
        raise
    finally:
        term.restore()
    return out


class _Term:
    """SIGTERM (a killed export, e.g. the GUI closing) raises SystemExit, so the temp file is
    removed like on any other failure. Inside the encoder's own calls (starting ffmpeg, a frame,
    closing) it is held until the call returns: interrupted there, imageio-ffmpeg would leave an
    ffmpeg process behind that could still create the file after it was removed. Off the main
    thread (signals go to the main thread only) nothing is installed."""

    def __init__(self) -> None:
        self.hold = False
        self.pending: int | None = None
        self.installed = False
        self.old: Any = None

    @classmethod
    def install(cls) -> _Term:
        import signal
        import threading

        term = cls()
        if threading.current_thread() is threading.main_thread():
            term.old = signal.signal(signal.SIGTERM, term.handle)
            term.installed = True
        return term

    def handle(self, signum: int, _frame: Any) -> None:
        if self.hold:
            self.pending = signum
        else:
            raise SystemExit(128 + signum)

    @contextlib.contextmanager
    def held(self):
        """SIGTERM held for the block, then acted on."""
        self.hold = True
        try:
            yield
        finally:
            self.hold = False
        if self.pending is not None:
            raise SystemExit(128 + self.pending)

    def restore(self) -> None:
        if self.installed:
            import signal

            signal.signal(signal.SIGTERM, self.old)


def make_video(target: str, out: str, methods: str | None = None, frames: int | None = None, size: str | None = None,
               fps: float = 10.0, rows: str = "color,diff", zoom: str | None = None, gt_samples: int | None = None,
               progress: bool = True, open_device: Any = None, crf: int = CRF) -> tuple[Path, Layout, list[int]]:
    """`workbench video`: every option checked before anything renders or is written;
    `open_device()` runs then, for a session only (a recording needs no device)."""
    out_path = check_out(out)
    fps = check_fps(fps)
    crf = check_crf(crf)
    row_kinds = parse_rows(rows)
    src = open_target(target, {"size": size, "gt_samples": gt_samples})
    keys = src.methods
    if methods is not None:
        keys = [m.strip() for m in methods.split(",") if m.strip()]
        if not keys:
            raise WorkbenchError("names no method", field="--methods")
        missing = [m for m in keys if m not in src.methods]
        if missing:
            raise WorkbenchError(f"'{missing[0]}' is not a method of the {src.what} (it has "
                                 f"{', '.join(src.methods)})", field="--methods")
    if isinstance(src, SessionFrames):
        from workbench.engine import session as sessions
        sessions.check_methods(keys, src.session.params, None, "--methods")
        if frames is not None:
            src.session.frames = sessions.check_setting("frames", frames, field="--frames")
            src.available = src.session.frames
    n = src.available if frames is None else frames
    if not 1 <= n <= src.available:
        raise WorkbenchError(f"must be at least 1 and at most the {src.available} frames of the {src.what}, got {n}",
                             field="--frames")
    w, h = src.size
    layout = Layout(keys, row_kinds, (w, h), parse_zoom(zoom, w, h) if zoom is not None else None)
    ts = list(range(src.start, src.start + n))
    if isinstance(src, SessionFrames) and open_device is not None:
        open_device()
    write_video(src, layout, ts, out_path, fps, progress, crf)
    return out_path, layout, ts


# }}}
