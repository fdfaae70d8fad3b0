"""Maps as colours (NumPy): the eval map in Fig. 9a's colours, and any map through a matplotlib
colormap. The GUI's views, its scalar bars and the videos draw with these."""

from __future__ import annotations

import numpy as np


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
