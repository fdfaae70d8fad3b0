"""NumPy reference of the jittered-reprojection update (shaders/jittered/update.cl; §3, eq. 1).

Per pixel p with pixel-center surface point P (object o, view depth d) and jittered sample s:

    x' = π_{t-1}(p)                   P carried to frame t-1 and projected (frame record rows)
    ok = have_history and o >= 0 and x' inside the frustum
         and min depth of the 4 texels around u = x' - 0.5 > 0   (0 marks background)
         and |z' - h(u).depth| <= depth_tol·|z'|                  (relative depth test)
    α  = alpha if ok else 1
    f  = α·s + (1 - α)·h(u)                                       (eq. 1)

h(u) is the bilinear interpolation of the half-float RGBA history in texel space u (texel q at
q, clamp to edge). The new history is (f, d) (depth 0 for background) stored as float16; the
colour output is f; fail = o >= 0 and not ok.
"""

from __future__ import annotations

import numpy as np

from workbench.core.scene import FRAME_LAYOUT as L


def screen_from_record(frame: np.ndarray, obj: np.ndarray, p_obj: np.ndarray) -> np.ndarray:
    """(N, 3) x, y, depth_view of object points in the frame described by a frame record."""
    fr = np.asarray(frame, np.float64)
    out = np.zeros((len(obj), 3))
    for o in np.unique(obj):
        if o < 0:
            continue
        sel = obj == o
        base = L["FR_OBJ"] + L["FR_OBJ_STRIDE"] * int(o)
        m = fr[base : base + 3]
        pw = p_obj[sel] @ m[:, :3].T + m[:, 3]
        cam = fr[L["FR_CAM"] : L["FR_CAM"] + 3]
        pc = pw @ cam[:, :3].T + cam[:, 3]
        fx, fy, cx, cy = fr[L["FR_INTR"]]
        z = pc[:, 2]
        inv_z = np.where(np.abs(z) > 1e-20, 1.0 / np.where(z == 0, 1.0, z), 0.0)
        out[sel] = np.stack([fx * pc[:, 0] * inv_z + cx, fy * pc[:, 1] * inv_z + cy, z], axis=1)
    return out


def texels(hist: np.ndarray, width: int, height: int, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(N, 4) texels at integer positions, clamped to the edge."""
    x = np.clip(x, 0, width - 1)
    y = np.clip(y, 0, height - 1)
    return hist[y * width + x]


def bilinear(hist: np.ndarray, width: int, height: int, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(bilinear RGBA (N, 4), min depth of the weighted texels (N,)) at texel-space positions u (N, 2)."""
    q = np.floor(u)
    f = u - q
    x, y = q[:, 0].astype(np.int64), q[:, 1].astype(np.int64)
    a, b = texels(hist, width, height, x, y), texels(hist, width, height, x + 1, y)
    c, d = texels(hist, width, height, x, y + 1), texels(hist, width, height, x + 1, y + 1)
    fx, fy = f[:, 0:1], f[:, 1:2]
    top = a + (b - a) * fx
    bottom = c + (d - c) * fx
    value = top + (bottom - top) * fy
    # Only texels with nonzero bilinear weight count (a always has weight: f < 1).
    fx1, fy1 = f[:, 0] > 0, f[:, 1] > 0
    min_depth = a[:, 3].copy()
    min_depth = np.where(fx1, np.minimum(min_depth, b[:, 3]), min_depth)
    min_depth = np.where(fy1, np.minimum(min_depth, c[:, 3]), min_depth)
    min_depth = np.where(fx1 & fy1, np.minimum(min_depth, d[:, 3]), min_depth)
    return value, min_depth


def jittered_update(sample: np.ndarray, p_center: np.ndarray, n_center: np.ndarray, frame_prev: np.ndarray,
                    history: np.ndarray, width: int, height: int, have_history: bool, alpha: float,
                    depth_tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(new history (N·4,) float16, colour (N, 3) float64, fail (N,) uint8) of one frame.

    sample: (N, 4) rgb + depth of the jittered samples; p_center, n_center: (N, 4) pixel-center
    surface (w of p = object index or -1, w of n = depth_view); frame_prev: the frame record of
    t-1 (rows of float4); history: (N·4,) float16 RGBA (rgb estimate, a = depth_view at t-1).
    """
    n = width * height
    sample = np.asarray(sample, np.float64).reshape(n, 4)
    p_center = np.asarray(p_center, np.float64).reshape(n, 4)
    n_center = np.asarray(n_center, np.float64).reshape(n, 4)
    hist = np.asarray(history).reshape(n, 4).astype(np.float64)
    obj = p_center[:, 3].astype(np.int64)
    depth = n_center[:, 3]
    ok = np.zeros(n, bool)
    prev = np.zeros((n, 4))
    if have_history:
        sp = screen_from_record(frame_prev, obj, p_center[:, :3])
        inside = (obj >= 0) & (sp[:, 2] > 1e-6) & (sp[:, 0] >= 0) & (sp[:, 1] >= 0)
        inside &= (sp[:, 0] < width) & (sp[:, 1] < height)
        u = sp[:, :2] - 0.5
        value, min_depth = bilinear(hist, width, height, u)
        prev = np.where(inside[:, None], value, 0.0)
        depth_ok = np.abs(sp[:, 2] - value[:, 3]) <= depth_tol * np.abs(sp[:, 2])
        ok = inside & (min_depth > 0) & depth_ok
    a = np.where(ok, alpha, 1.0)[:, None]
    f = a * sample[:, :3] + (1 - a) * prev[:, :3]  # eq. 1
    new = np.concatenate([f, np.where(obj >= 0, depth, 0.0)[:, None]], axis=1)
    fail = ((obj >= 0) & ~ok).astype(np.uint8)
    return new.astype(np.float16).reshape(-1), f, fail
