"""NumPy reference of pass "resolve" (shaders/amortized/resolve.cl, edges = resolve): the edge
history of amortized supersampling, in float64.

Per pixel p with centre x_c:
  unstable   some buffer of p or of a 3×3 neighbour failed step 3 (fail != 0), or the 3×3 samples
             are not all on one object (a silhouette: their objects, background −1, differ; a
             deforming mesh's triangle slots count as its object)
  front      the front-most sample of the 3×3 (least depth_view among those on an object; on a
             tie the pixel's own, then the first row by row); the pixel's own if none is nearer
  x_prev     the front sample point's screen position at t−1 plus (x_c − its position at t); if
             no sample of the 3×3 is on an object, the point 1e4 along the ray through x_c
  history    Catmull-Rom at x_prev − ½ (reference/taa.py), used when unstable, inside the frustum,
             written (min depth of its bilinear texels > 0) and its bilinear depth within the range
             of the 3×3 samples' depths (misses count as DEPTH_MAX) widened by depth_tol
  clip       max(history, 0) toward μ of the 3×3 outputs f in YCoCg until within μ ± GAMMA σ
             (reference/taa.py neighbourhood, clip_toward_center), then to the 3×3 box (per
             channel min / max) of f
  blend      b f + (1 − b) clip(history), b = min(1, β + MOTION_FADE |x_prev − x_c|)
  write      history ← (output, the sample's depth or DEPTH_MAX): rgb as unorm 11/11/10 (rint of
             c·2047, c·2047, c·1023, clamped to [0, 1]), depth float16; 6 B/px (`unpack_history`)
"""

from __future__ import annotations

import numpy as np

from reference.jittered import screen_from_record
from reference.taa import catmull_rom, clip_toward_center, neighbourhood, rgb_to_ycocg, ycocg_to_rgb
from workbench.core.scene import FRAME_LAYOUT as L
from workbench.engine.render import DEPTH_MAX

MOTION_FADE = 0.1
GAMMA = 1.0


RGB_SCALE = np.array([2047.0, 2047.0, 1023.0], np.float32)


def quantize_rgb(rgb: np.ndarray) -> np.ndarray:
    """The history's rgb as stored (resolve.cl pack_rgb, float32 as the kernel), decoded."""
    q = np.rint(np.clip(np.asarray(rgb, np.float32), 0, 1) * RGB_SCALE)
    return q.astype(np.float32) * (np.float32(1) / RGB_SCALE)


def unpack_history(raw: np.ndarray, n: int) -> np.ndarray:
    """(n, 4) float64 rgb + depth of the method's packed history (n uint words, then n halves)."""
    raw = np.asarray(raw).view(np.uint16)
    u = raw[: 2 * n].view(np.uint32)
    rgb = np.stack([u & 0x7FF, (u >> 11) & 0x7FF, u >> 22], axis=1).astype(np.float32) * (np.float32(1) / RGB_SCALE)
    return np.concatenate([rgb, raw[2 * n : 3 * n].view(np.float16)[:, None]], axis=1).astype(np.float64)


def _box(img: np.ndarray, width: int, height: int, fn) -> np.ndarray:
    """fn (np.minimum / np.maximum) over the 3×3 window clamped to the image, of (n, c) values."""
    a = img.reshape(height, width, -1)
    pad = np.pad(a, ((1, 1), (1, 1), (0, 0)), mode="edge")
    out = a.copy()
    for dy in range(3):
        for dx in range(3):
            out = fn(out, pad[dy : dy + height, dx : dx + width])
    return out.reshape(len(img), -1)


def resolve(color: np.ndarray, fail: np.ndarray, p_sample: np.ndarray, n_sample: np.ndarray, frame_now: np.ndarray,
            frame_prev: np.ndarray, history: np.ndarray, width: int, height: int, have_history: bool, beta: float,
            depth_tol: float, owner: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(output (n, 3), new history (n, 4) as stored and decoded (history: the same, `unpack_history`),
    used (n,) bool: the history entered the output). `owner`: the object of each frame-record
    object or deforming slot (Renderer.d_owner; the identity when None)."""
    n = width * height
    f = np.asarray(color, np.float64).reshape(n, 3)
    obj = np.asarray(p_sample)[:, 3].astype(np.int64)
    ys, xs = np.divmod(np.arange(n), width)
    xc = np.stack([xs + 0.5, ys + 0.5], axis=1)
    unstable = _box((np.asarray(fail) != 0).astype(np.float64)[:, None], width, height, np.maximum)[:, 0] > 0
    owner = np.arange(max(int(obj.max()) + 1, 1)) if owner is None else np.asarray(owner)
    own = np.where(obj >= 0, owner[np.maximum(obj, 0)], -1)
    ids = own.astype(np.float64)[:, None]  # a silhouette: the 3×3 samples on more than one object (or background)
    unstable |= _box(ids, width, height, np.minimum)[:, 0] != _box(ids, width, height, np.maximum)[:, 0]
    # The front-most sample of the 3×3: depths as stored (float32), misses never chosen; the pixel
    # itself first, so argmin's first minimum is the kernel's strict "<" scan.
    ds32 = np.where(obj >= 0, np.asarray(n_sample, np.float32)[:, 3], np.float32(np.inf))
    img = ds32.reshape(height, width)
    pad = np.pad(img, 1, mode="edge")
    idx = np.arange(n).reshape(height, width)
    pidx = np.pad(idx, 1, mode="edge")
    cand_d = [img] + [pad[dy : dy + height, dx : dx + width] for dy in range(3) for dx in range(3)]
    cand_i = [idx] + [pidx[dy : dy + height, dx : dx + width] for dy in range(3) for dx in range(3)]
    nearest = np.argmin(np.stack(cand_d).reshape(10, n), axis=0)[None]
    front = np.take_along_axis(np.stack(cand_i).reshape(10, n), nearest, axis=0)[0]
    front = np.where(np.isinf(ds32[front]), np.arange(n), front)
    obj_f = obj[front]
    p = np.asarray(p_sample, np.float64)[front, :3]
    s_now = screen_from_record(frame_now, obj_f, p)
    s_prev = screen_from_record(frame_prev, obj_f, p)
    sp = s_prev[:, :2] + (xc - s_now[:, :2])
    # Misses: the point far along the ray through x_c (frame.cl ray_dir: R^T K^-1 [x, y, 1]).
    fr = np.asarray(frame_now, np.float64)
    fx, fy, cx, cy = fr[L["FR_INTR"]]
    cam = fr[L["FR_CAM"] : L["FR_CAM"] + 3, :3]
    d = np.stack([(xc[:, 0] - cx) / fx, (xc[:, 1] - cy) / fy, np.ones(n)], axis=1) @ cam
    far = fr[L["FR_EYE"], :3] + 1e4 * d
    frp = np.asarray(frame_prev, np.float64)
    cp = far @ frp[L["FR_CAM"] : L["FR_CAM"] + 3, :3].T + frp[L["FR_CAM"] : L["FR_CAM"] + 3, 3]
    pfx, pfy, pcx, pcy = frp[L["FR_INTR"]]
    far_s = np.stack([pfx * cp[:, 0] / cp[:, 2] + pcx, pfy * cp[:, 1] / cp[:, 2] + pcy], axis=1)
    miss = obj_f < 0
    sp[miss] = far_s[miss]
    zp = np.where(miss, cp[:, 2], s_prev[:, 2])
    inside = (zp > 1e-6) & (sp[:, 0] >= 0) & (sp[:, 1] >= 0) & (sp[:, 0] < width) & (sp[:, 1] < height)
    hist = np.asarray(history, np.float64).reshape(n, 4)
    rgb, depth, min_depth = catmull_rom(hist, width, height, sp - 0.5)
    ds = np.where(obj < 0, DEPTH_MAX, np.asarray(n_sample, np.float64)[:, 3])[:, None]
    dlo = _box(ds, width, height, np.minimum)[:, 0]
    dhi = _box(ds, width, height, np.maximum)[:, 0]
    ok = (have_history & unstable & inside & (min_depth > 0) & (depth >= dlo * (1 - depth_tol))
          & (depth <= dhi * (1 + depth_tol)))
    lo, hi = _box(f, width, height, np.minimum), _box(f, width, height, np.maximum)
    mu, sigma = neighbourhood(f, width, height)
    clipped = np.clip(ycocg_to_rgb(clip_toward_center(rgb_to_ycocg(np.maximum(rgb, 0.0)), mu, GAMMA * sigma)), lo, hi)
    b = np.minimum(1.0, beta + MOTION_FADE * np.linalg.norm(sp - xc, axis=1))[:, None]
    out = np.where(ok[:, None], b * f + (1 - b) * clipped, f)
    new_hist = np.concatenate([quantize_rgb(out), ds.astype(np.float16)], axis=1).astype(np.float64)
    return out, new_hist, ok
