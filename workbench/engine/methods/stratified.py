"""`ss2`, `ss3`, `ss4`: n×n stratified supersampling, one jittered sample per stratum, box filter (SPEC §6.3)."""

from __future__ import annotations

import numpy as np

from workbench.engine import rng
from workbench.engine.methods.base import Method, Param
from workbench.gpu.launch import Pass


def stratified_offsets(n: int, u: np.ndarray) -> np.ndarray:
    """Offsets in [0,1)^2 of the n×n strata, jittered by u (..., n*n, 2) uniform in [0,1)."""
    j, i = np.mgrid[0:n, 0:n]
    base = np.stack([i.ravel(), j.ravel()], axis=-1).astype(np.float32)  # stratum (x, y)
    return (base + u) / np.float32(n)


class Stratified(Method):
    key = "ss"
    TEMPORAL = False
    PARAMS = {"n": Param(4, "strata per axis (n×n samples per pixel)", lo=1, hi=16)}

    def _render(self, t: int):
        n = self.params["n"]
        h, w, r = self.r.height, self.r.width, self.r
        u = rng.uniform(self.seed, f"ss{n}", t, (h, w, n * n, 2))
        corner = r.pixel_centers()[:, :, None, :] - 0.5
        px = corner + stratified_offsets(n, u)
        _, samples = r.sample(t, px)
        g = r.gpu
        acc = g.zeros((h * w, 4), np.float32)
        resolve = Pass(g, "accumulate.cl", "accumulate", name="resolve")  # the box filter over the n × n samples
        resolve.over(h * w, r_samples=samples, samples_per_pixel=n * n, weight=1.0 / (n * n), rw_sum=acc)
        return self._rgb(acc), np.full((h, w), n * n, np.float32), {}
