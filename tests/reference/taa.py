"""NumPy reference of the TAA update (shaders/taa/update.cl; Karis 2014, Salvi 2016).

Per pixel p with pixel-center surface point P (object o, view depth d) and jittered sample s (all
pixels jittered by the same Halton(2,3) offset this frame):

    x' = π_{t-1}(p)                        P carried to frame t-1 and projected (frame record rows)
    u  = x' - 0.5                          texel space of the history (texel q at q)
    h  = Catmull-Rom of the history rgb    16 taps around u, weights catmull_rom_weights(frac(u))
         clamped to >= 0                   (the negative lobes overshoot at edges)
    ok = have_history and o >= 0 and x' inside the frustum
         and min depth of the bilinear (inner 2×2) texels > 0        (0 marks background)
         and |z' - bilinear depth| <= depth_tol·|z'|                  (relative depth test)
    μ, σ = mean and standard deviation of the 3×3 current samples around p, in YCoCg
           (two-pass: σ² = mean of (c - μ)², clamp to edge)
    h' = clip of h toward μ onto the box μ ± (γσ + 1e-6)   (Salvi's variance clip, in YCoCg)
    α  = alpha if ok else 1                                 (history reset on failure)
    f  = α·s + (1 - α)·h'                                   (the exponential blend of eq. 1)

The new history is (f, d) (depth 0 for background) stored as float16; the colour output is f;
fail = o >= 0 and not ok. Offsets: halton_offset(i) = (H_2(i), H_3(i)) - 0.5, i = 1 .. period.
"""

from __future__ import annotations

import numpy as np

from reference.jittered import screen_from_record, texels

CLIP_EPS = 1e-6  # added to the box half-extent: a flat neighbourhood (σ = 0) clips onto μ without 0/0


def radical_inverse(i: int, base: int) -> float:
    """The Halton / van der Corput value of index i in the given base, in [0, 1)."""
    f, out = 1.0, 0.0
    while i > 0:
        f /= base
        out += f * (i % base)
        i //= base
    return out


def halton_offset(i: int) -> np.ndarray:
    """Subpixel offset in [-0.5, 0.5)^2 of Halton(2,3) index i (index 0 would be the pixel corner)."""
    return np.array([radical_inverse(i, 2), radical_inverse(i, 3)]) - 0.5


def rgb_to_ycocg(c: np.ndarray) -> np.ndarray:
    r, g, b = c[..., 0], c[..., 1], c[..., 2]
    return np.stack([0.25 * r + 0.5 * g + 0.25 * b, 0.5 * r - 0.5 * b, -0.25 * r + 0.5 * g - 0.25 * b], axis=-1)


def ycocg_to_rgb(c: np.ndarray) -> np.ndarray:
    y, co, cg = c[..., 0], c[..., 1], c[..., 2]
    return np.stack([y + co - cg, y + cg, y - co - cg], axis=-1)


def catmull_rom_weights(f: np.ndarray) -> np.ndarray:
    """(..., 4) weights of the taps at -1, 0, 1, 2 around a fractional position f in [0, 1)."""
    f2, f3 = f * f, f * f * f
    return np.stack([-0.5 * f + f2 - 0.5 * f3, 1.0 - 2.5 * f2 + 1.5 * f3, 0.5 * f + 2.0 * f2 - 1.5 * f3,
                     -0.5 * f2 + 0.5 * f3], axis=-1)


def catmull_rom(hist: np.ndarray, width: int, height: int, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Catmull-Rom rgb (N, 3), bilinear depth (N,), min depth of the bilinear texels (N,)) at texel-space u (N, 2).

    The 16 taps q + (i, j), i, j in -1..2, around q = floor(u), clamped to the edge; the depth test
    uses the inner 2×2 of the same taps with bilinear weights (Catmull-Rom would ring across edges).
    """
    q = np.floor(u)
    f = u - q
    x, y = q[:, 0].astype(np.int64), q[:, 1].astype(np.int64)
    wx, wy = catmull_rom_weights(f[:, 0]), catmull_rom_weights(f[:, 1])
    rgb = np.zeros((len(u), 3))
    for j in range(4):
        for i in range(4):
            rgb += (wy[:, j] * wx[:, i])[:, None] * texels(hist, width, height, x + i - 1, y + j - 1)[:, :3]
    a, b = texels(hist, width, height, x, y), texels(hist, width, height, x + 1, y)
    c, d = texels(hist, width, height, x, y + 1), texels(hist, width, height, x + 1, y + 1)
    fx, fy = f[:, 0], f[:, 1]
    top = a[:, 3] + (b[:, 3] - a[:, 3]) * fx
    bottom = c[:, 3] + (d[:, 3] - c[:, 3]) * fx
    depth = top + (bottom - top) * fy
    # Only texels with nonzero bilinear weight count (a always has weight: f < 1).
    min_depth = a[:, 3].copy()
    min_depth = np.where(fx > 0, np.minimum(min_depth, b[:, 3]), min_depth)
    min_depth = np.where(fy > 0, np.minimum(min_depth, c[:, 3]), min_depth)
    min_depth = np.where((fx > 0) & (fy > 0), np.minimum(min_depth, d[:, 3]), min_depth)
    return rgb, depth, min_depth


def neighbourhood(sample_rgb: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """(μ, σ) per pixel (N, 3) of the 3×3 current samples around it in YCoCg, clamped to the edge."""
    c = rgb_to_ycocg(sample_rgb.reshape(height, width, 3))
    pad = np.pad(c, ((1, 1), (1, 1), (0, 0)), mode="edge")
    taps = np.stack([pad[dy : dy + height, dx : dx + width] for dy in range(3) for dx in range(3)])
    mu = taps.mean(axis=0)
    sigma = np.sqrt(np.mean((taps - mu) ** 2, axis=0))
    return mu.reshape(-1, 3), sigma.reshape(-1, 3)


def clip_toward_center(h: np.ndarray, mu: np.ndarray, extent: np.ndarray) -> np.ndarray:
    """Salvi's variance clip: h moved along the segment toward μ until it enters the box μ ± extent."""
    v = h - mu
    ratio = np.max(np.abs(v) / (extent + CLIP_EPS), axis=-1, keepdims=True)
    return np.where(ratio > 1, mu + v / np.maximum(ratio, 1), h)


def taa_update(sample: np.ndarray, p_center: np.ndarray, n_center: np.ndarray, frame_prev: np.ndarray,
               history: np.ndarray, width: int, height: int, have_history: bool, alpha: float, gamma: float,
               depth_tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(new history (N·4,) float16, colour (N, 3) float64, fail (N,) uint8) of one frame.

    sample: (N, 4) rgb + depth of the jittered samples; p_center, n_center: (N, 4) pixel-center
    surface (w of p = object index or -1, w of n = depth_view); frame_prev: the frame record of
    t-1 (rows of float4); history: (N·4,) float16 RGBA (rgb output of t-1, a = depth_view at t-1).
    """
    n = width * height
    sample = np.asarray(sample, np.float64).reshape(n, 4)
    p_center = np.asarray(p_center, np.float64).reshape(n, 4)
    n_center = np.asarray(n_center, np.float64).reshape(n, 4)
    hist = np.asarray(history).reshape(n, 4).astype(np.float64)
    obj = p_center[:, 3].astype(np.int64)
    depth = n_center[:, 3]
    ok = np.zeros(n, bool)
    h_clip = np.zeros((n, 3))
    if have_history:
        sp = screen_from_record(frame_prev, obj, p_center[:, :3])
        inside = (obj >= 0) & (sp[:, 2] > 1e-6) & (sp[:, 0] >= 0) & (sp[:, 1] >= 0)
        inside &= (sp[:, 0] < width) & (sp[:, 1] < height)
        u = np.where(inside[:, None], sp[:, :2] - 0.5, 0.0)
        rgb, hist_depth, min_depth = catmull_rom(hist, width, height, u)
        rgb = np.maximum(rgb, 0.0)
        depth_ok = np.abs(sp[:, 2] - hist_depth) <= depth_tol * np.abs(sp[:, 2])
        ok = inside & (min_depth > 0) & depth_ok
        mu, sigma = neighbourhood(sample[:, :3], width, height)
        h_clip = ycocg_to_rgb(clip_toward_center(rgb_to_ycocg(rgb), mu, gamma * sigma))
    a = np.where(ok, alpha, 1.0)[:, None]
    f = a * sample[:, :3] + (1 - a) * np.where(ok[:, None], h_clip, 0.0)  # eq. 1's blend
    new = np.concatenate([f, np.where(obj >= 0, depth, 0.0)[:, None]], axis=1)
    fail = ((obj >= 0) & ~ok).astype(np.uint8)
    return new.astype(np.float16).reshape(-1), f, fail
