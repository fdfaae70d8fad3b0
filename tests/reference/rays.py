"""NumPy reference of pass "rays" (shaders/rays.cl): Philox4x32-10, Box–Muller, the jittered ray."""

from __future__ import annotations

import numpy as np

from workbench.engine.alpha_table import PHI

M0, M1 = 0xD2511F53, 0xCD9E8D57  # Philox4x32 multipliers (Salmon et al. 2011)
W0, W1 = 0x9E3779B9, 0xBB67AE85  # Weyl key increments
MASK = 0xFFFFFFFF


def philox4x32_10(ctr: np.ndarray, key: tuple[int, int]) -> np.ndarray:
    """(4, ...) uint32 counters -> (4, ...) uint32 outputs, ten rounds."""
    c = [np.asarray(x, np.uint64) for x in ctr]
    k0, k1 = key
    for _ in range(10):
        p0, p1 = np.uint64(M0) * c[0], np.uint64(M1) * c[2]
        c = [(p1 >> np.uint64(32)) ^ c[1] ^ np.uint64(k0), p1 & np.uint64(MASK),
             (p0 >> np.uint64(32)) ^ c[3] ^ np.uint64(k1), p0 & np.uint64(MASK)]
        k0, k1 = (k0 + W0) & MASK, (k1 + W1) & MASK
    return np.stack(c).astype(np.uint32)


def jitter(items: np.ndarray, t: int, key: tuple[int, int], sigma: float) -> np.ndarray:
    """(n, 2) float64 Gaussian offsets of the rays `items` (pixel·4 + k) at frame t: pixel p draws
    words 2(p mod 2), 2(p mod 2) + 1 of the counter (⌊p/2⌋·4 + k, t, 0, 0)."""
    items = np.asarray(items, np.uint64)
    pix, k = items >> np.uint64(2), items & np.uint64(3)
    z = np.zeros_like(items)
    w = philox4x32_10(np.stack([(pix >> np.uint64(1)) * np.uint64(4) + k, np.full_like(items, t & MASK), z, z]), key)
    odd = (pix & np.uint64(1)).astype(bool)
    w_u1, w_u2 = np.where(odd, w[2], w[0]), np.where(odd, w[3], w[1])
    u1 = ((w_u1 >> 8).astype(np.float64) + 1.0) / 2.0**24  # (0, 1]
    u2 = (w_u2 >> 8).astype(np.float64) / 2.0**24  # [0, 1)
    r = sigma * np.sqrt(-2.0 * np.log(u1))
    return np.stack([r * np.cos(2 * np.pi * u2), r * np.sin(2 * np.pi * u2)], -1)


def positions(items: np.ndarray, width: int, t: int, key: tuple[int, int], sigma: float) -> np.ndarray:
    """(n, 2) screen positions: pixel center + φ_k + g."""
    items = np.asarray(items, np.int64)
    pix, k = items >> 2, items & 3
    phi = np.asarray(PHI, np.float64)[k]  # SPEC §11
    center = np.stack([pix % width + 0.5, pix // width + 0.5], -1)
    return center + phi + jitter(items, t, key, sigma)


def rays(items: np.ndarray, width: int, t: int, key: tuple[int, int], sigma: float, w2c: np.ndarray,
         eye: np.ndarray, kmat: np.ndarray) -> np.ndarray:
    """(n, 6) rays (eye, R^T [(x-cx)/fx, (y-cy)/fy, 1]) through `positions`."""
    x = positions(items, width, t, key, sigma)
    ab1 = np.stack([(x[:, 0] - kmat[0, 2]) / kmat[0, 0], (x[:, 1] - kmat[1, 2]) / kmat[1, 1],
                    np.ones(len(x))], -1)
    return np.concatenate([np.broadcast_to(eye, (len(x), 3)), ab1 @ w2c[:3, :3]], -1)
