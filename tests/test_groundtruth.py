"""Ground truth (SPEC §6.5; eq. 2, σ = 0.4737): Gaussian offsets, 1/√n convergence, the disk cache."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import STATIC_CAMERA, brick_with_camera, renderer
from workbench.engine.groundtruth import SIGMA_GT, GroundTruth, cache_dir

# 16×12 pixels of the brick wall at distance 6: each pixel spans ~0.36 units, several bricks and
# mortar lines: a high-frequency region where one sample per pixel is far from the pixel's mean.
GT_SIZE = (16, 12)



@pytest.fixture(scope="module")
def gt_renderer(gpu):
    return renderer(brick_with_camera(STATIC_CAMERA), GT_SIZE, gpu)


def rms_error(r, n: int, seeds, reference: np.ndarray) -> float:
    errs = [GroundTruth(r, samples=n, seed=s, cache=False).compute(0) - reference for s in seeds]
    return float(np.sqrt(np.mean(np.square(errs, dtype=np.float64))))


def loglog_slope(ns, errs) -> float:
    return float(np.polyfit(np.log(ns), np.log(errs), 1)[0])


def recorded_offsets(r, monkeypatch, samples: int, seed: int = 0) -> np.ndarray:
    """(H, W, samples, 2) subpixel offsets GroundTruth asks the renderer for (batches concatenated)."""
    seen = []
    original = r.sample

    def spy(t, px):
        seen.append(np.array(px, np.float64))
        return original(t, px)

    monkeypatch.setattr(r, "sample", spy)
    GroundTruth(r, samples=samples, seed=seed, cache=False).compute(0)
    monkeypatch.undo()
    centers = r.pixel_centers()[:, :, None, :]
    return np.concatenate([px - centers for px in seen], axis=2)


def test_offsets_are_gaussian(gt_renderer, monkeypatch):
    """GroundTruth draws `samples` offsets per pixel from N(0, 0.4737²) per axis, centred on the pixel."""
    off = recorded_offsets(gt_renderer, monkeypatch, 48)
    h, w = GT_SIZE[1], GT_SIZE[0]
    assert off.shape == (h, w, 48, 2)
    assert abs(off.mean()) < 0.02
    np.testing.assert_allclose(off.reshape(-1, 2).std(axis=0), SIGMA_GT, rtol=0.04)
    # Fraction inside ±1σ per axis: 68.3 % for a Gaussian (a uniform of that std would give 57.7 %).
    assert abs(np.mean(np.abs(off) < SIGMA_GT) - 0.683) < 0.02


def test_offsets_of_batches_are_independent(gt_renderer, monkeypatch):
    """No pixel repeats an offset across its ground-truth batches (each batch draws fresh random numbers)."""
    off = recorded_offsets(gt_renderer, monkeypatch, 48)
    x = off[..., 0].reshape(-1, 48)
    repeats = np.mean([48 - len(np.unique(row)) for row in x])
    assert repeats == 0, f"{repeats:.1f} of 48 offsets per pixel are repeats"


def test_converges_single_batch(gt_renderer):
    """Within one batch (n ≤ 16), RMS error against 1024 independent samples falls as n^-1/2."""
    r = gt_renderer
    # Reference: the mean of 64 independent 16-sample estimates (different seeds are independent keys).
    reference = np.mean([GroundTruth(r, samples=16, seed=1000 + s, cache=False).compute(0) for s in range(64)],
                        axis=0)
    ns = [1, 4, 16]
    errs = [rms_error(r, n, range(16), reference) for n in ns]
    # Subtract the reference's own variance (1024 samples: err² = σ²/n + σ²/1024).
    sigma2 = errs[0] ** 2 / (1 + 1 / 1024)
    corrected = [np.sqrt(max(e**2 - sigma2 / 1024, 1e-30)) for e in errs]
    assert errs[0] > 0.01, "the region must be high-frequency: one sample is far from the pixel mean"
    slope = loglog_slope(ns, corrected)
    assert -0.58 < slope < -0.42, (errs, slope)


def test_converges_over_batches(gt_renderer):
    """RMS error of n = 4, 16, 64 samples against a 1024-sample estimate falls as n^-1/2 (log-log slope −½)."""
    r = gt_renderer
    reference = GroundTruth(r, samples=1024, seed=999, cache=False).compute(0)
    ns = [4, 16, 64]
    errs = [rms_error(r, n, range(8), reference) for n in ns]
    assert errs[0] > 0.005
    slope = loglog_slope(ns, errs)
    assert -0.58 < slope < -0.42, (errs, slope)


def test_unbiased_against_mean(gt_renderer):
    """The mean of many independent ground-truth frames agrees with one large estimate (no bias per pixel)."""
    r = gt_renderer
    a = np.mean([GroundTruth(r, samples=16, seed=2000 + s, cache=False).compute(0) for s in range(32)], axis=0)
    b = np.mean([GroundTruth(r, samples=16, seed=3000 + s, cache=False).compute(0) for s in range(32)], axis=0)
    one = GroundTruth(r, samples=16, seed=0, cache=False).compute(0)
    # Two independent 512-sample means agree far better than one 16-sample estimate does with either.
    assert np.sqrt(np.mean((a - b) ** 2)) < 0.4 * np.sqrt(np.mean((one - a) ** 2))


def test_cache_round_trip(gt_renderer, workbench_cache):
    """render() caches under $WORKBENCH_CACHE by sample count and seed, reloads it, and recomputes a damaged entry."""
    r = gt_renderer
    assert cache_dir() == workbench_cache / "groundtruth"
    gt = GroundTruth(r, samples=16, seed=5)
    path = gt.path(2)
    assert path.parent == cache_dir()
    if path.exists():
        path.unlink()
    assert not gt.cached(2)
    img = gt.render(2)
    assert gt.cached(2) and path.exists()
    assert img.shape == (GT_SIZE[1], GT_SIZE[0], 3) and img.dtype == np.float32
    np.testing.assert_array_equal(gt.render(2), img)
    np.testing.assert_array_equal(np.load(path), img)
    np.testing.assert_array_equal(gt.compute(2), img)  # deterministic: the same seed gives the same frame
    assert GroundTruth(r, samples=32, seed=5).path(2) != path
    assert GroundTruth(r, samples=16, seed=6).path(2) != path
    assert GroundTruth(r, samples=16, seed=5).path(3) != path
    assert not np.array_equal(GroundTruth(r, samples=16, seed=6, cache=False).compute(2), img)
    path.write_bytes(b"not a numpy file")
    np.testing.assert_array_equal(gt.render(2), img)
    np.testing.assert_array_equal(np.load(path), img)


def test_cache_key_covers_the_host_code_and_every_included_kernel():
    """The key hashes the host code a sample goes through (motion, rays, rng, scene, materials, the build)
    and the ground-truth kernels with everything they include (followed through #include)."""
    from workbench.engine import groundtruth as g
    from workbench.gpu.context import SHADER_DIR
    names = {p.name for p in g.HOST_SOURCES}
    assert {"motion.py", "rng.py", "render.py", "scene.py", "materials.py", "groundtruth.py", "context.py"} <= names
    assert all(p.exists() for p in g.HOST_SOURCES)
    kernels = g.kernel_sources()
    assert {"surface.cl", "shade.cl", "accumulate.cl", "materials.cl", "noise.cl", "common/frame.cl",
            "common/fastmath.cl"} <= set(kernels)
    assert not any(k.startswith(("amortized/", "jittered/", "taa/")) for k in kernels), "methods' own passes: no"
    for k in kernels:  # the closure is complete: nothing a listed file includes is missing
        for inc in g._INCLUDE.findall((SHADER_DIR / k).read_bytes()):
            assert inc.decode() in kernels, (k, inc)
    assert set(g.sample_sources()) == set(g.HOST_SOURCES) | {SHADER_DIR / k for k in kernels}


def test_cache_key_changes_with_any_source_byte(tmp_path):
    """The code digest is a function of the files' contents: the same bytes give the same digest, and one
    byte changed in any one of them (host code or kernel) gives another."""
    from workbench.engine import groundtruth as g
    files = g.sample_sources()
    copies = []
    for i, f in enumerate(files):
        c = tmp_path / str(i) / f.name
        c.parent.mkdir()
        c.write_bytes(f.read_bytes())
        copies.append(c)
    base = g.code_digest(copies)
    assert base == g.code_digest(), "same names and bytes: the same key"
    seen = {base}
    for c in copies:
        data = c.read_bytes()
        c.write_bytes(data + b"\n")
        d = g.code_digest(copies)
        assert d not in seen, c.name
        seen.add(d)
        c.write_bytes(data)
    assert g.code_digest(copies) == base


def test_cache_key_covers_the_scene_normals(gpu):
    """A mesh whose normals change (same vertices and triangles) gets another cache entry."""
    from workbench.engine.groundtruth import code_digest, scene_digest

    scene = brick_with_camera(STATIC_CAMERA)
    r = renderer(scene, GT_SIZE, gpu)
    path = GroundTruth(r, samples=4).path(0)
    assert code_digest() in path.name and scene_digest(scene) in path.name
    before = scene_digest(scene)
    scene.objects[0].mesh.normals = -scene.objects[0].mesh.normals
    assert scene_digest(scene) != before
    assert GroundTruth(renderer(scene, GT_SIZE, gpu), samples=4).path(0) != path
