"""The blur and drift measurements (Fig. 3, Fig. 6, eq. 11) now live in workbench/analysis/blur.py, so that
`workbench figures` can use them; this name is kept for the tests that import `reference.blur`."""

from __future__ import annotations

from workbench.analysis.blur import (
    best_sigma,
    fine_image,
    gaussian_references,
    lk_shift,
    predicted_sigma_bilinear,
)

__all__ = ["best_sigma", "fine_image", "gaussian_references", "lk_shift", "predicted_sigma_bilinear"]
