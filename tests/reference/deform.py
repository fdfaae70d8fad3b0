"""NumPy reference of exact reprojection on deforming meshes (workbench/core/deform.py; SPEC §4), float64.

A ray hit at frame t on a deforming object gives (object o, triangle f, barycentrics (u, v)). The
same surface point at frame τ is (1 − u − v)·V_f0(τ) + u·V_f1(τ) + v·V_f2(τ), the vertices V(τ)
taken from the caller (key meshes interpolated by hand, or a deformation's formula), carried to
world space by the object's transform at τ and projected with the camera at τ. Nothing of the
workbench's slot machinery (per-triangle maps in the frame record) is used here.
"""

from __future__ import annotations

import numpy as np


def surface_point(vertices: np.ndarray, triangles: np.ndarray, tri: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(N, 3) points with barycentrics uv (N, 2) on triangles tri (N,) of a mesh with these vertices."""
    f = triangles[tri]
    u, v = uv[:, :1].astype(np.float64), uv[:, 1:2].astype(np.float64)
    return (1 - u - v) * vertices[f[:, 0]] + u * vertices[f[:, 1]] + v * vertices[f[:, 2]]


def to_world(scene, o: int, t: float, p_obj: np.ndarray) -> np.ndarray:
    m = scene.object_to_world(o, t)
    return p_obj @ m[:3, :3].T + m[:3, 3]


def to_screen(scene, t: float, p_world: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """((N, 3) screen x, y, depth_view at frame t; (N,) inside the frustum)."""
    w2c, _ = scene.view(t)
    k = scene.intrinsics(width, height)
    pc = p_world @ w2c[:3, :3].T + w2c[:3, 3]
    z = pc[:, 2]
    s = np.stack([k[0, 0] * pc[:, 0] / z + k[0, 2], k[1, 1] * pc[:, 1] / z + k[1, 2], z], axis=1)
    inside = (z > 1e-6) & (s[:, 0] >= 0) & (s[:, 1] >= 0) & (s[:, 0] < width) & (s[:, 1] < height)
    return s, inside


def reproject(scene, o: int, t_prev: float, vertices_prev: np.ndarray, tri: np.ndarray, uv: np.ndarray,
              width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """π_{t_prev} of hits (tri, uv) on object o, with that frame's vertices (object space)."""
    p = surface_point(vertices_prev, scene.objects[o].mesh.triangles, tri, uv)
    return to_screen(scene, t_prev, to_world(scene, o, t_prev, p), width, height)


def depth_test(depth_expected: np.ndarray, depth_stored: np.ndarray, rel_tol: float) -> np.ndarray:
    """shaders/common/frame.cl depth_matches: |expected − stored| <= rel_tol·|expected|."""
    return np.abs(depth_expected - depth_stored) <= rel_tol * np.abs(depth_expected)


def interpolate_keys(keys: np.ndarray, frames: np.ndarray, t: float) -> np.ndarray:
    """Linear interpolation of key meshes (K, V, 3) at frames (K,), held outside their span."""
    return np.stack([np.interp(t, frames, keys[:, i, a]) for i in range(keys.shape[1]) for a in range(3)]
                    ).reshape(keys.shape[1], 3)
