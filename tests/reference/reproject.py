"""NumPy reference of exact reprojection (SPEC §4; eq. 14, 15), in float64.

A surface point p_obj of object o (what the surface pass reconstructs from a ray hit) is carried
to frame τ by that object's transform at τ (`scene.object_to_world`), into camera space with
`scene.view(τ)` (OpenCV axes: x right, y down, z forward) and onto the screen with
`scene.intrinsics` (continuous pixels, pixel p's center at p + 0.5).

The Jacobian of the map x_now -> x_prev (eq. 15) follows shaders/common/frame.cl
`reproject_jacobian`: the surface is replaced by its tangent plane at the hit; a ray through
x_now + dx meets that plane at P + dP with dP/dx = u (I − d nᵀ / (n·d)) dd/dx (u the ray
parameter, d the ray direction, dd/dx = Rᵀ K⁻¹ e_x); dP is carried to t_prev by the object's
motion and projected with the derivative of the pinhole projection. `jacobian_fd` gets the same
J by central differences of rays through x_now ± h meeting that plane (a check of the algebra).
J is returned as (J00, J01, J10, J11), rows d x', d y'.
"""

from __future__ import annotations

import numpy as np


def _affine(m: np.ndarray, p: np.ndarray) -> np.ndarray:
    """m (3×4 or 4×4) applied to points p (N, 3)."""
    return p @ m[:3, :3].T + m[:3, 3]


def world_to_screen(scene, t: float, p_world: np.ndarray, width: int, height: int) -> np.ndarray:
    """(N, 3): screen x, y and depth_view of world points seen at frame t."""
    w2c, _ = scene.view(t)
    k = scene.intrinsics(width, height)
    pc = _affine(w2c, np.asarray(p_world, np.float64))
    z = pc[:, 2]
    inv_z = np.where(np.abs(z) > 1e-20, 1.0 / np.where(z == 0, 1.0, z), 0.0)
    return np.stack([k[0, 0] * pc[:, 0] * inv_z + k[0, 2], k[1, 1] * pc[:, 1] * inv_z + k[1, 2], z], axis=1)


def object_to_world(scene, t: float, obj: np.ndarray, p_obj: np.ndarray) -> np.ndarray:
    """World positions at frame t of object-space points p_obj (N, 3) of objects obj (N,)."""
    return _per_object(obj, p_obj, lambda o, x: _affine(scene.object_to_world(o, t), x))


def world_to_object(scene, t: float, obj: np.ndarray, p_world: np.ndarray) -> np.ndarray:
    return _per_object(obj, p_world, lambda o, x: _affine(np.linalg.inv(scene.object_to_world(o, t)), x))


def normal_to_world(scene, t: float, obj: np.ndarray, n_obj: np.ndarray) -> np.ndarray:
    """Unit world normals: the inverse transpose of the object's linear part."""
    # (inv^T n)^T = n^T inv
    out = _per_object(obj, n_obj, lambda o, x: x @ np.linalg.inv(scene.object_to_world(o, t))[:3, :3])
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def _per_object(obj: np.ndarray, x: np.ndarray, fn) -> np.ndarray:
    """Apply fn(object index, rows of x on that object) object by object."""
    obj = np.asarray(obj, np.int64)
    x = np.asarray(x, np.float64)
    out = np.empty_like(x)
    for o in np.unique(obj):
        sel = obj == o
        out[sel] = fn(int(o), x[sel])
    return out


def in_frustum(s: np.ndarray, width: int, height: int) -> np.ndarray:
    """In front of the camera and inside the image (frame.cl `in_frustum`)."""
    return (s[:, 2] > 1e-6) & (s[:, 0] >= 0) & (s[:, 1] >= 0) & (s[:, 0] < width) & (s[:, 1] < height)


def depth_matches(depth_expected: np.ndarray, depth_stored: np.ndarray, rel_tol: float) -> np.ndarray:
    return np.abs(depth_expected - depth_stored) <= rel_tol * np.abs(depth_expected)


def reproject(scene, t_prev: float, obj: np.ndarray, p_obj: np.ndarray, width: int, height: int
              ) -> tuple[np.ndarray, np.ndarray]:
    """(screen (N, 3): x, y, depth_view at frame t_prev; inside (N,) bool) of object points."""
    s = world_to_screen(scene, t_prev, object_to_world(scene, t_prev, obj, p_obj), width, height)
    return s, in_frustum(s, width, height)


def ray_dirs(scene, t: float, px: np.ndarray, width: int, height: int) -> np.ndarray:
    """Unnormalized ray directions R^T K^-1 [x, y, 1] (a hit at parameter s has depth_view s)."""
    w2c, _ = scene.view(t)
    k = scene.intrinsics(width, height)
    r = w2c[:, :3]
    a = (px[:, 0] - k[0, 2]) / k[0, 0]
    b = (px[:, 1] - k[1, 2]) / k[1, 1]
    return a[:, None] * r[0] + b[:, None] * r[1] + r[2]


def jacobian(scene, t_now: float, t_prev: float, obj: np.ndarray, p_obj: np.ndarray, n_obj: np.ndarray,
             px_now: np.ndarray, width: int, height: int) -> np.ndarray:
    """(N, 4) J = d x_prev / d x_now, analytic for the tangent plane (frame.cl `surface_tangents`, `jacobian_in`)."""
    obj = np.asarray(obj, np.int64)
    p = np.asarray(p_obj, np.float64)
    px_now = np.asarray(px_now, np.float64)
    pw = object_to_world(scene, t_now, obj, p)
    nw = normal_to_world(scene, t_now, obj, n_obj)
    w2c_now, eye = scene.view(t_now)
    k_now = scene.intrinsics(width, height)
    d = ray_dirs(scene, t_now, px_now, width, height)
    denom = np.einsum("ij,ij->i", nw, d)
    small = np.abs(denom) < 1e-6  # grazing: keep the sign, bound the magnitude (as the kernel does)
    denom = np.where(small, np.where(denom < 0, -1e-6, 1e-6), denom)
    u = np.einsum("ij,ij->i", nw, pw - eye) / denom
    ddx = w2c_now[0, :3] / k_now[0, 0]
    ddy = w2c_now[1, :3] / k_now[1, 1]
    dpx = u[:, None] * (ddx - d * ((nw @ ddx) / denom)[:, None])  # world-space surface step per screen x
    dpy = u[:, None] * (ddy - d * ((nw @ ddy) / denom)[:, None])
    w2c_prev, _ = scene.view(t_prev)
    k = scene.intrinsics(width, height)
    out = np.empty((len(p), 4))
    for o in np.unique(obj):
        sel = obj == o
        m_now = scene.object_to_world(int(o), t_now)
        m_prev = scene.object_to_world(int(o), t_prev)
        inv_now = np.linalg.inv(m_now)[:3, :3]
        lin = w2c_prev[:, :3] @ m_prev[:3, :3] @ inv_now  # world step at t_now -> camera step at t_prev
        pc = _affine(w2c_prev, _affine(m_prev, p[sel]))
        cx = dpx[sel] @ lin.T
        cy = dpy[sel] @ lin.T
        iz = np.where(np.abs(pc[:, 2]) > 1e-20, 1.0 / np.where(pc[:, 2] == 0, 1.0, pc[:, 2]), 0.0)
        jxx = k[0, 0] * iz * (cx[:, 0] - pc[:, 0] * iz * cx[:, 2])
        jxy = k[1, 1] * iz * (cx[:, 1] - pc[:, 1] * iz * cx[:, 2])
        jyx = k[0, 0] * iz * (cy[:, 0] - pc[:, 0] * iz * cy[:, 2])
        jyy = k[1, 1] * iz * (cy[:, 1] - pc[:, 1] * iz * cy[:, 2])
        out[sel] = np.stack([jxx, jyx, jxy, jyy], axis=1)
    return out


def jacobian_fd(scene, t_now: float, t_prev: float, obj: np.ndarray, p_obj: np.ndarray, n_obj: np.ndarray,
                px_now: np.ndarray, width: int, height: int, h: float = 1e-3) -> np.ndarray:
    """(N, 4) J by central differences: rays through x_now ± h meet the tangent plane, carried to t_prev."""
    obj = np.asarray(obj, np.int64)
    px_now = np.asarray(px_now, np.float64)
    pw = object_to_world(scene, t_now, obj, p_obj)
    nw = normal_to_world(scene, t_now, obj, n_obj)
    _, eye = scene.view(t_now)
    plane = np.einsum("ij,ij->i", nw, pw - eye)
    s = []
    for off in ((h, 0.0), (-h, 0.0), (0.0, h), (0.0, -h)):
        d = ray_dirs(scene, t_now, px_now + np.array(off), width, height)
        u = plane / np.einsum("ij,ij->i", nw, d)
        q_obj = world_to_object(scene, t_now, obj, eye + u[:, None] * d)
        sp, _ = reproject(scene, t_prev, obj, q_obj, width, height)
        s.append(sp[:, :2])
    jx = (s[0] - s[1]) / (2 * h)
    jy = (s[2] - s[3]) / (2 * h)
    return np.stack([jx[:, 0], jy[:, 0], jx[:, 1], jy[:, 1]], axis=1)
