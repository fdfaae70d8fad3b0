"""Ground truth: 256 Gaussian-weighted samples per pixel (eq. 2 with sigma_G = 0.4737, §4.1, §7).

Offsets are drawn from the Gaussian itself (importance sampling), so every sample has the same
weight. Frames are cached on disk under $WORKBENCH_CACHE (default
~/.cache/amortized-workbench/groundtruth), keyed by everything that changes a sample: the scene
(its data, and every object's vertices, triangles and normals), the source of the host code that
moves, casts and samples it (`HOST_SOURCES`: motion, ray generation, random numbers, scene and
mesh loading, materials, the program build), the kernels the ground truth runs with every file
they include (`GT_KERNELS`, followed through `#include`), the Open3D and NumPy versions (ray
casting, random streams), the frame, resolution, sample count, σ and seed. Not the device: the
cache is shared by every device (their rounding differs in the last bits, not in the samples).
"""

from __future__ import annotations

import hashlib
import os
import re
import tempfile
from pathlib import Path

import numpy as np

from workbench.engine import rng
from workbench.engine.render import Renderer
from workbench.gpu import context as gpu_context
from workbench.gpu.context import SHADER_DIR
from workbench.gpu.launch import Pass

SIGMA_GT = 0.4737
SAMPLES_GT = 256
CACHE_VERSION = 2  # bump when the sampling itself changes (v2: per-frame random streams no longer overlap)
BATCH = 16  # samples per pixel per pass: bounds device memory to 16 float4 per pixel


def cache_dir() -> Path:
    return Path(os.environ.get("WORKBENCH_CACHE", Path.home() / ".cache" / "amortized-workbench")) / "groundtruth"


# The kernels a ground-truth frame runs; what they include is followed (a change to any method's
# own passes keeps the cache).
GT_KERNELS = ("surface.cl", "shade.cl", "accumulate.cl", "deform/surface.cl")
ENGINE_DIR = Path(__file__).resolve().parent
CORE_DIR = ENGINE_DIR.parent / "core"
# The host code a sample goes through: camera and object motion, the rays (render.py), the random
# offsets, the scene, its meshes and materials as loaded, and the program build (gpu/context.py).
HOST_SOURCES = tuple(ENGINE_DIR / f for f in ("groundtruth.py", "rng.py", "render.py")) + tuple(
    CORE_DIR / f for f in ("motion.py", "scene.py", "schema.py", "materials.py", "user_shaders.py", "deform.py",
                           "horse.py")) + (
    Path(gpu_context.__file__).resolve(),)
_INCLUDE = re.compile(rb'^\s*#\s*include\s*[<"]([^">]+)[">]', re.M)


def kernel_sources(kernels: tuple[str, ...] = GT_KERNELS) -> list[str]:
    """The shader files (relative to shaders/) the kernels are built from: each kernel and every
    file it includes, followed to the end, sorted."""
    seen: set[str] = set()
    todo = list(kernels)
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        todo += [m.decode() for m in _INCLUDE.findall((SHADER_DIR / name).read_bytes())]
    return sorted(seen)


def sample_sources() -> list[Path]:
    """Every source file whose content changes a ground-truth sample."""
    return list(HOST_SOURCES) + [SHADER_DIR / n for n in kernel_sources()]


def code_digest(files: list[Path] | None = None) -> str:
    """A hash of the files (default `sample_sources()`: names and contents) and of the library
    versions that change a sample."""
    import numpy
    import open3d

    h = hashlib.sha256()
    for f in files if files is not None else sample_sources():
        h.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    h.update(f"open3d {open3d.__version__} numpy {numpy.__version__}".encode())
    return h.hexdigest()[:12]


def scene_digest(scene) -> str:
    """The scene's own digest (its data, vertices, triangles) with every object's normals too."""
    h = hashlib.sha256(scene.digest().encode())
    for obj in scene.objects:
        h.update(np.ascontiguousarray(obj.mesh.normals).tobytes())
    return h.hexdigest()[:16]


class GroundTruth:
    def __init__(self, renderer: Renderer, samples: int = SAMPLES_GT, sigma: float = SIGMA_GT, seed: int = 0,
                 cache: bool = True) -> None:
        self.r, self.samples, self.sigma, self.seed, self.cache = renderer, samples, sigma, seed, cache
        self._key = f"{scene_digest(renderer.scene)}-{code_digest()}-v{CACHE_VERSION}"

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
        accumulate = Pass(g, "accumulate.cl", "accumulate", name="groundtruth")
        done = 0
        batch = 0
        while done < self.samples:
            n = min(BATCH, self.samples - done)
            off = rng.gaussian(self.seed, "groundtruth", t * 4096 + batch, (h, w, n, 2), self.sigma)
            _, samples = r.sample(t, centers + off)
            accumulate.over(h * w, r_samples=samples, samples_per_pixel=n, weight=1.0 / self.samples, rw_sum=acc)
            done += n
            batch += 1
        r.take_counts()
        g.take_timings()
        return np.ascontiguousarray(acc.get().reshape(h, w, 4)[..., :3])
