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


LAG_SMOOTH_PX = 2.0  # Gaussian prefilter of the lag regression (as Fig. 10, workbench/experiments/figures.py)


def temporal_error(ref_prev: np.ndarray, ref_now: np.ndarray, prev: np.ndarray, now: np.ndarray) -> float:
    """The method's frame-to-frame difference against the ground truth's own (RMS over pixels and
    channels): motion the ground truth has too is not counted; flicker, crawling and lag are."""
    return flicker(ref_prev, ref_now, prev, now)


def lag_frames(out: np.ndarray, gt_now: np.ndarray, gt_prev: np.ndarray) -> float | None:
    """Temporal lag in frames, as Fig. 10 measures it: L with out ≈ gt_t − L·(gt_t − gt_{t−1}), by
    least squares over pixels and channels after a 2 px Gaussian prefilter of both the error and
    the ground truth's change (noise in the regressor would bias L towards 0). None when the
    ground truth does not change."""
    from scipy import ndimage

    s = (LAG_SMOOTH_PX, LAG_SMOOTH_PX, 0)
    e = ndimage.gaussian_filter(np.asarray(out, np.float64) - gt_now, s)
    d = ndimage.gaussian_filter(np.asarray(gt_now, np.float64) - gt_prev, s)
    dd = float(np.sum(d * d))
    return None if dd <= 0 else float(-np.sum(e * d) / dd)
