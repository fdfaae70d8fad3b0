"""What every figure shares: the charts' settings, the configuration and cost model behind the
progress bar, and the helpers that load a session and write figN.png / figN.json."""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from workbench.analysis import blur
from workbench.core.files import SESSIONS_DIR, write_atomic
from workbench.io.charts import png_bytes
from workbench.io.report import jsonable

FIG11_SESSIONS = ("brick_pan", "brick_rotate", "brick_zoom")  # the paper's Fig. 11: brick under 3 motions

# Fig. 3 chart: concentric wood rings about the image center, no grain, bump or specular (see
# tests/test_amortized_theory.py, section 2, for why a smooth chart: the fit of a Gaussian to the
# heavy-tailed kernel of eq. 38 matches its variance only at low frequencies).
EQ11_CHART = {"name": "wall", "mesh": "plane", "size": [16, 12], "material": "wood",
              "params": {"scale": 0.1875, "ks": 0.0, "bump": 0.0, "grain_amt": 0.0, "axis": 2.0}}
EQ11_SS, EQ11_MARGIN = 8, 9  # fine grid 1/8 px; margin ≥ 4σ for σ ≤ 2.2
EQ11_SIGMAS = np.round(np.arange(0.2, 2.2001, 0.05), 3)
# Fig. 6 chart: bricks 8 px long at 96×72, diffuse: texture for the shift fit.
DRIFT_CHART = {"name": "wall", "mesh": "plane", "size": [16, 12], "material": "brick",
               "params": {"scale": 2.0, "ks": 0.0}}
DRIFT_V = (0.1, 0.3)  # px/frame: round-robin drifts coherently here
DRIFT_TAU_B = 0.5
# Blur of a rendered frame (fig8): the best-fitting Gaussian σ against eq. 2 references.
BLUR_SIGMAS = np.round(np.arange(0.25, 1.5001, 0.05), 3)
BLUR_MARGIN = 7  # ≥ 4 × 1.5


# {{{ configuration


@dataclass
class Config:
    """Every size, frame count and sweep the figures use."""

    quick: bool = False
    size: tuple[int, int] | None = None  # scene figures (8–12): None = the session's own size
    gt_samples: int = 256
    # fig3
    eq11_size: tuple[int, int] = (128, 96)
    eq11_v: tuple[float, ...] = (0.2, 0.3, 0.4, 0.5)  # diagonal motion (v, v) px/frame
    eq11_alpha: tuple[float, ...] = (0.1, 0.15, 0.25, 0.4)
    eq11_seeds: int = 2
    # fig6
    drift_size: tuple[int, int] = (128, 96)
    drift_frames: int = 100
    drift_every: int = 4
    drift_gt_samples: int = 64
    # fig8 (brick_pan)
    tau_b: tuple[float, ...] = (0.07, 0.1, 0.15, 0.2, 0.3, 0.5, 1.0)
    tau_b_frames: int = 97  # α_τb must win over 1/(N+1): N ≈ 100 for the largest τ_b at this v
    tau_b_measure: tuple[int, ...] = (80, 96)  # each with its previous frame (flicker)
    blur_ss: int = 8
    # fig9 (disocclusion)
    eval_frame: int = 20
    # fig10 (moving_light)
    tau_e: tuple[float, ...] = (0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 1.0)
    tau_e_frames: int = 21  # the light orbits from frame 0; frames 16 and 20 share moving_light's ground truth
    tau_e_measure: tuple[int, ...] = (16, 20)
    # fig13 (teapot): the shading modes at one frame of an orbiting light
    shading_frame: int = 28
    # fig11/12: overrides of the shipped sessions (None: the session's own)
    session_frames: int | None = None
    session_quality_every: int | None = None
    session_quality_start: int | None = 4  # skip the start-up frame 0 (as `workbench bench` does): time
    sweep_jittered: bool = True

    @staticmethod
    def default(size: tuple[int, int] | None = None) -> Config:
        return Config(size=size)

    @staticmethod
    def quick_config(size: tuple[int, int] | None = None) -> Config:
        return Config(quick=True, size=size or (64, 48), gt_samples=16,
                      eq11_v=(0.25, 0.5), eq11_alpha=(0.25, 0.4), eq11_seeds=2,
                      drift_size=(96, 72), drift_frames=41, drift_every=8, drift_gt_samples=16,
                      tau_b=(0.07, 0.15, 0.3, 1.0), tau_b_frames=13, tau_b_measure=(8, 12), blur_ss=4,
                      eval_frame=8, tau_e=(0.005, 0.02, 0.1, 1.0), tau_e_frames=17, tau_e_measure=(12, 16),
                      shading_frame=6,
                      session_frames=3, session_quality_every=2, session_quality_start=None,
                      sweep_jittered=False)


# Progress weights: a step's expected cost in shaded samples (pixels × samples per pixel), so the
# bar's rate and remaining time hold across steps as unlike as one ground-truth frame (256 samples
# per pixel) and one frame of `noaa`. Per-frame costs of the methods in ground-truth samples per
# pixel: ratios of their frame times to a 1-sample ground-truth pass, measured at 256×192 on PoCL.
FRAME_COST = {"noaa": 0.7, "jittered": 1.2, "amortized": 2.3}
OTHER_COST = 1.0e5  # table look-ups, simulations, plotting: a fraction of a second


def frame_cost(key: str, w: int, h: int, frames: int = 1) -> float:
    if key.startswith("ss") and key[2:].isdigit():
        return 0.75 * int(key[2:]) ** 2 * w * h * frames
    return FRAME_COST.get(key, 2.0) * w * h * frames


def gt_cost(w: int, h: int, samples: int, frames: int = 1) -> float:
    return float(w * h * samples * frames)


def fine_cost(w: int, h: int, ss: int, margin: int) -> float:
    return float(ss * (w + 2 * margin)) * float(ss * (h + 2 * margin))


class Progress:
    """The one progress bar over every figure's steps, each weighted by its expected cost."""

    def __init__(self, total: float, enabled: bool) -> None:
        self.bar = tqdm(total=total, desc="figures: ", disable=not enabled, file=sys.stderr,
                        bar_format="{desc}{percentage:3.0f}%|{bar}| [{elapsed}<{remaining}{postfix}]")

    def step(self, label: str, weight: float) -> None:
        self.bar.set_postfix_str(label, refresh=False)
        self.bar.update(weight)

    def close(self) -> None:
        self.bar.close()


# }}}


# {{{ helpers


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def write_figure(out: Path, name: str, fig, data: dict[str, Any]) -> list[Path]:
    """figN.png and figN.json, both rendered in memory first, then each written atomically."""
    png = png_bytes(fig)
    pyplot().close(fig)
    text = json.dumps(jsonable(plain(data)), indent=1, allow_nan=False).encode()
    write_atomic(out / f"{name}.json", text)
    write_atomic(out / f"{name}.png", png)
    return [out / f"{name}.png", out / f"{name}.json"]


def plain(o):
    if isinstance(o, dict):
        return {str(k): plain(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [plain(v) for v in o]
    if isinstance(o, np.ndarray):
        return plain(o.tolist())
    if isinstance(o, np.generic):
        return o.item()
    return o


def load_session(name: str, cfg: Config, frames: int | None = None):
    from workbench.engine import session as sessions
    s = sessions.load(SESSIONS_DIR / f"{name}.toml")
    if cfg.size is not None:
        s.size = cfg.size
    s.gt_samples = cfg.gt_samples
    if frames is not None:
        s.frames = frames
    return s


def show(img: np.ndarray) -> np.ndarray:
    return np.clip(img, 0.0, 1.0)


def crop(img: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
    y0, y1, x0, x1 = box
    return img[y0:y1, x0:x1]


def box_around(cy: int, cx: int, w: int, h: int, cw: int, ch: int) -> tuple[int, int, int, int]:
    """A cw×ch window centered on (cy, cx) and kept inside the image."""
    x0 = int(np.clip(cx - cw // 2, 0, max(0, w - cw)))
    y0 = int(np.clip(cy - ch // 2, 0, max(0, h - ch)))
    return y0, min(h, y0 + ch), x0, min(w, x0 + cw)




def blur_sigma(img: np.ndarray, refs: np.ndarray, mask: np.ndarray) -> dict[str, Any]:
    """The blur of a frame as the σ of the eq. 2 Gaussian reference it matches best (as Fig. 3 measures it)."""
    sigma, mse = blur.best_sigma(img, refs, BLUR_SIGMAS, mask)
    k = int(np.argmin(mse))
    return {"sigma": sigma, "at_grid_edge": not 0 < k < len(BLUR_SIGMAS) - 1}


# }}}
