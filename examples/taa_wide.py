"""A user method: TAA with another clip box, loaded with `workbench run --plugin taa_wide.py`.

The built-in `taa` clips the reprojected history onto the box mu +- gamma*sigma (gamma = 1) of the
3x3 neighbourhood in YCoCg. `taa_wide` keeps the same passes with a wider box (gamma = 2.5: less
flicker, more ghosting) and outputs a map of its own, `change`: how much each pixel's colour moved
since the last frame (computed on the host). The GUI shows `gamma` in its panel and `change` as a
view; recordings store it like any built-in map.
"""

from __future__ import annotations

import numpy as np

from workbench.engine.methods import Param
from workbench.engine.methods.taa import TemporalAA


class WideClipTAA(TemporalAA):
    key = "taa_wide"  # the name used in sessions, --methods, results and the GUI
    PARAMS = {**TemporalAA.PARAMS,
              "gamma": Param(2.5, "clip box half-width in standard deviations (YCoCg)", lo=0.0, hi=100.0)}
    MAPS = ("fail", "change")
    MAP_RANGES = {"change": (0.0, 0.1)}  # the GUI's colour scale of the change map

    def reset(self) -> None:
        super().reset()
        self.previous: np.ndarray | None = None

    def _render(self, t: int):
        color, evals, maps = super()._render(t)
        change = np.zeros(color.shape[:2], np.float32) if self.previous is None else \
            np.abs(color - self.previous).mean(axis=-1).astype(np.float32)
        self.previous = color.copy()
        return color, evals, {**maps, "change": change}
