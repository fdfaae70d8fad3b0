"""Image quality and temporal stability against the ground truth (SPEC §7)."""

from __future__ import annotations

import numpy as np
from skimage.metrics import peak_signal_noise_ratio, structural_similarity


def psnr(reference: np.ndarray, test: np.ndarray) -> float:
    ref = np.clip(reference, 0.0, 1.0).astype(np.float64)
    img = np.clip(test, 0.0, 1.0).astype(np.float64)
    if np.array_equal(ref, img):
        return float("inf")
    return float(peak_signal_noise_ratio(ref, img, data_range=1.0))


def ssim(reference: np.ndarray, test: np.ndarray) -> float:
    ref = np.clip(reference, 0.0, 1.0).astype(np.float64)
    img = np.clip(test, 0.0, 1.0).astype(np.float64)
    win = min(7, *(s if s % 2 else s - 1 for s in ref.shape[:2]))
    if win < 3:
        return float("nan")
    return float(structural_similarity(ref, img, channel_axis=-1, data_range=1.0, win_size=win))


def flicker(ref_prev: np.ndarray, ref_now: np.ndarray, prev: np.ndarray, now: np.ndarray) -> float:
    """RMS error of the frame-to-frame difference against the ground truth's frame-to-frame difference."""
    d = (np.clip(now, 0, 1) - np.clip(prev, 0, 1)) - (np.clip(ref_now, 0, 1) - np.clip(ref_prev, 0, 1))
    return float(np.sqrt(np.mean(d.astype(np.float64) ** 2)))
