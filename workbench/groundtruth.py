"""Ground truth: 256 Gaussian-weighted samples per pixel (eq. 2 with sigma_G = 0.4737, §4.1, §7).

Offsets are drawn from the Gaussian itself (importance sampling), so every sample has the same
weight. Frames are cached on disk by (scene digest, shader sources, frame, resolution, sample
count, seed) under $WORKBENCH_CACHE (default ~/.cache/amortized-workbench/groundtruth).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

import numpy as np

from gpu.context import SHADER_DIR
from workbench import rng
from workbench.render import Renderer

SIGMA_GT = 0.4737
SAMPLES_GT = 256
CACHE_VERSION = 2  # bump when the sampling itself changes (v2: per-frame random streams no longer overlap)
BATCH = 16  # samples per pixel per pass: bounds device memory to 16 float4 per pixel


def cache_dir() -> Path:
    return Path(os.environ.get("WORKBENCH_CACHE", Path.home() / ".cache" / "amortized-workbench")) / "groundtruth"


# The kernels a ground-truth frame depends on (a change to any method's passes keeps the cache).
GT_SOURCES = ("surface.cl", "shade.cl", "materials.cl", "noise.cl", "accumulate.cl", "common/frame.cl",
              "common/fastmath.cl")


def _shader_digest() -> str:
    h = hashlib.sha256()
    for name in GT_SOURCES:
        h.update((SHADER_DIR / name).read_bytes())
    return h.hexdigest()[:12]


class GroundTruth:
    def __init__(self, renderer: Renderer, samples: int = SAMPLES_GT, sigma: float = SIGMA_GT, seed: int = 0,
                 cache: bool = True) -> None:
        self.r, self.samples, self.sigma, self.seed, self.cache = renderer, samples, sigma, seed, cache
        self._key = f"{renderer.scene.digest()}-{_shader_digest()}-v{CACHE_VERSION}"

    def path(self, t: int) -> Path:
        r = self.r
        name = f"{r.scene.name}-{self._key}-f{t}-{r.width}x{r.height}-n{self.samples}-s{self.sigma}-seed{self.seed}.npy"
        return cache_dir() / name

    def cached(self, t: int) -> bool:
        return self.cache and self.path(t).exists()

    def render(self, t: int) -> np.ndarray:
        """(H, W, 3) float32 ground truth of frame t (from the cache when there)."""
        p = self.path(t)
        if self.cache and p.exists():
            try:
                return np.load(p)
            except (OSError, ValueError):
                pass  # a damaged cache entry is recomputed
        img = self.compute(t)
        if self.cache:
            self.store(t, img)
        return img

    def store(self, t: int, img: np.ndarray) -> None:
        """Write frame t into the cache (also for frames computed elsewhere, e.g. on a Dask worker)."""
        p = self.path(t)
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=p.parent, suffix=".npy.tmp")
        with os.fdopen(fd, "wb") as fh:
            np.save(fh, img)
        os.replace(tmp, p)  # atomic: a crash never leaves half a frame in the cache

    def compute(self, t: int) -> np.ndarray:
        r, g = self.r, self.r.gpu
        h, w = r.height, r.width
        centers = r.pixel_centers()[:, :, None, :]
        acc = g.zeros((h * w, 4), np.float32)
        k = g.kernel("accumulate.cl", "accumulate")
        done = 0
        batch = 0
        while done < self.samples:
            n = min(BATCH, self.samples - done)
            off = rng.gaussian(self.seed, "groundtruth", t * 4096 + batch, (h, w, n, 2), self.sigma)
            _, samples = r.sample(t, centers + off)
            g.run("groundtruth", k, (h * w,), samples, np.int32(n), np.float32(1.0 / self.samples), acc)
            done += n
            batch += 1
        r.take_counts()
        g.take_timings()
        return np.ascontiguousarray(acc.get().reshape(h, w, 4)[..., :3])
