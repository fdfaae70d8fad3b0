"""NVIDIA's ꟻLIP (LDR), from the `flip-evaluator` package: the perceptual error of a frame against
its ground truth (Andersson et al. 2020, "FLIP: A Difference Evaluator for Alternating Images").

Both images are clipped to [0, 1] and read as sRGB (LDR-ꟻLIP, the package's defaults: 67 pixels
per degree, i.e. a 0.7 m viewing distance from a 0.7 m wide 3840-pixel display). The error map is
per pixel in [0, 1] (0: no visible difference); a frame's FLIP is the map's mean, and a run's
`flip_mean` / `flip_max` are the mean and the largest of the per-frame means over its quality
frames (workbench/engine/loop.py).
"""

from __future__ import annotations

import numpy as np


def _ldr(img: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.clip(np.nan_to_num(img[..., :3]), 0.0, 1.0), dtype=np.float32)


def flip_map(reference: np.ndarray, test: np.ndarray) -> tuple[np.ndarray, float]:
    """(the (H, W) float32 ꟻLIP error map, its mean) of `test` against `reference`, both (H, W, 3)."""
    import flip_evaluator

    if reference.shape[:2] != test.shape[:2]:
        raise ValueError(f"FLIP of images of different sizes {reference.shape[:2]} and {test.shape[:2]}")
    err, mean, _ = flip_evaluator.evaluate(_ldr(reference), _ldr(test), "LDR", applyMagma=False)
    return np.asarray(err, np.float32).reshape(test.shape[:2]), float(mean)


def flip(reference: np.ndarray, test: np.ndarray) -> float:
    """The mean ꟻLIP error of `test` against `reference` (0: identical)."""
    return flip_map(reference, test)[1]


def flip_rgb(error: np.ndarray) -> np.ndarray:
    """An error map in ꟻLIP's own colours (magma over [0, 1]), (H, W, 3) float32."""
    import matplotlib

    return matplotlib.colormaps["magma"](np.clip(error, 0.0, 1.0))[..., :3].astype(np.float32)
