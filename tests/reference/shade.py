"""NumPy reference of pass "shade" (shaders/shade.cl): the static layer (reference.materials,
float32, the kernel's bits) at each surface sample, carried to world space with the frame record
(float64), the normal turned to the camera's side, and lit at frame t (reference.materials.lighting)."""

from __future__ import annotations

import numpy as np

from reference import materials as mref
from workbench.core.scene import FRAME_LAYOUT as L


def _to_world(inv: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Unit world normals of object-space normals v: the inverse transpose (frame.cl normal_to_world)."""
    w = v.astype(np.float64) @ inv[:, :3]
    return w / np.linalg.norm(w, axis=1, keepdims=True)


def shade(p_obj: np.ndarray, n_obj: np.ndarray, frame: np.ndarray, kinds: list[int], params: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray]:
    """(colour (n, 4): rgb, depth_view; static (n, 2, 4): albedo + depth_view, bumped normal + ks)
    of samples p_obj, n_obj (n, 4; w: object index, -1 background / depth_view) for objects of
    material kinds[o] (built-in ids, MATERIALS order) with parameters params (objects, 8)."""
    n = len(p_obj)
    fr = np.asarray(frame, np.float64)
    colour = np.zeros((n, 4))
    static = np.zeros((n, 2, 4))
    colour[:, :3] = fr[L["FR_BACKGROUND"], :3]
    obj = p_obj[:, 3].astype(int)
    eye, light, lc = fr[L["FR_EYE"], :3], fr[L["FR_LIGHT"], :3], fr[L["FR_LIGHT_COLOR"]]
    for o in np.unique(obj[obj >= 0]):
        sel = obj == o
        m = mref.material(mref.MATERIALS[kinds[o]], p_obj[sel, :3], n_obj[sel, :3], params[o])
        base = L["FR_OBJ"] + L["FR_OBJ_STRIDE"] * int(o)
        model, inv = fr[base : base + 3], fr[base + 3 : base + 6]
        pw = p_obj[sel, :3].astype(np.float64) @ model[:, :3].T + model[:, 3]

        nw = _to_world(inv, m["normal"])
        nw *= np.where(np.sum(_to_world(inv, n_obj[sel, :3]) * (eye - pw), axis=1) < 0, -1.0, 1.0)[:, None]
        depth = n_obj[sel, 3]
        colour[sel, :3] = mref.lighting(m, nw, pw, eye, light, lc[:3], lc[3])
        colour[sel, 3] = depth
        static[sel, 0] = np.c_[m["albedo"], depth]
        static[sel, 1] = np.c_[m["normal"], m["ks"]]
    return colour, static
