"""`noaa`: one sample at each pixel center, no antialiasing (SPEC §6.1)."""

from __future__ import annotations

import numpy as np

from workbench.engine.methods.base import Method


class NoAA(Method):
    key = "noaa"
    TEMPORAL = False

    def _render(self, t: int):
        _, color = self.r.sample(t, self.r.pixel_centers())
        return self._rgb(color), np.ones((self.r.height, self.r.width), np.float32), {}
