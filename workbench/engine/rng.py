"""Seeded counter-based random numbers: every draw is a pure function of (seed, stream, frame).

NumPy's Philox is a counter-based generator: the key is (seed, stream) and the counter starts at
the frame index, so frame t's jitter never depends on which frames were drawn before it.

Amortized supersampling's Gaussian jitter is drawn on the device instead (shaders/rays.cl):
Philox4x32-10 keyed by `philox_key(seed, stream)`, counter (⌊pixel/2⌋·4 + k, t, 0, 0), so it is
a pure function of (seed, stream, frame, pixel, subpixel) too.
"""

from __future__ import annotations

import zlib

import numpy as np


def generator(seed: int, stream: str, t: int) -> np.random.Generator:
    key = np.array([seed & 0xFFFFFFFFFFFFFFFF, zlib.crc32(stream.encode())], np.uint64)
    # t goes in the second counter word: Philox advances the first, so frames are 2^64 blocks apart
    # (with t in the first word, frame t+1's stream would be frame t's shifted by one block).
    return np.random.Generator(np.random.Philox(key=key, counter=np.array([0, t, 0, 0], np.uint64)))


def philox_key(seed: int, stream: str) -> tuple[int, int]:
    """The two 32-bit key words of the device's Philox4x32-10 for (seed, stream)."""
    return seed & 0xFFFFFFFF, (zlib.crc32(stream.encode()) ^ (seed >> 32)) & 0xFFFFFFFF


def uniform(seed: int, stream: str, t: int, shape: tuple[int, ...]) -> np.ndarray:
    """Uniform in [0, 1)."""
    return generator(seed, stream, t).random(shape, dtype=np.float32)


def gaussian(seed: int, stream: str, t: int, shape: tuple[int, ...], sigma: float) -> np.ndarray:
    return (generator(seed, stream, t).standard_normal(shape, dtype=np.float32) * np.float32(sigma)).astype(
        np.float32
    )
