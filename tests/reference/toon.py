"""NumPy reference of examples/scenes/toon.cl, a user shader with its own lighting (float32, in the
kernel's order of operations: the same bits)."""

from __future__ import annotations

import numpy as np

from reference import materials as ref

F = np.float32

TOON_PARAMS = [4.0, 3.0, 0.5, 0.985]  # toon.cl's @param defaults: scale, bands, ks, edge


def toon_static(p: np.ndarray, prm) -> dict[str, np.ndarray]:
    """toon.cl user_material: a checker of two colours; n unchanged, ks = PRM_ks."""
    p, s = p.astype(F), F(prm[0])
    c = ref.floor(p[:, 0] * s) + ref.floor(p[:, 1] * s) + ref.floor(p[:, 2] * s)
    c = c - F(2) * ref.floor(c * F(0.5))
    a, b = np.array([0.9, 0.45, 0.1], F), np.array([0.95, 0.9, 0.8], F)
    return dict(albedo=a + c[:, None] * (b - a), ks=np.full(len(p), F(prm[2])), shininess=np.full(len(p), F(32)))


def toon_lighting(m, n_world, pos, eye, light_pos, light_color, ambient, prm) -> np.ndarray:
    """toon.cl user_lighting: banded diffuse, a hard highlight where n.h > edge, clamped."""
    nw, pos = n_world.astype(F), pos.astype(F)
    eye, light_pos, lc = (np.asarray(v, F) for v in (eye, light_pos, light_color))

    def unit(v):
        r = ref.rsqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        return [c * r for c in v]

    lv = unit([light_pos[i] - pos[:, i] for i in range(3)])
    vv = unit([eye[i] - pos[:, i] for i in range(3)])
    hv = unit([lv[i] + vv[i] for i in range(3)])
    ndl = nw[:, 0] * lv[0] + nw[:, 1] * lv[1] + nw[:, 2] * lv[2]
    ndh = nw[:, 0] * hv[0] + nw[:, 1] * hv[1] + nw[:, 2] * hv[2]
    bands = F(prm[1])
    d = ref.floor(ref.fmax(ndl, F(0)) * bands + F(0.5)) / bands
    s = np.where((ndl > F(0)) & (ndh > F(prm[3])), np.asarray(m["ks"], F), F(0))
    a = np.asarray(m["albedo"], F)
    return np.stack([ref.clamp01(a[:, i] * F(ambient) + lc[i] * (a[:, i] * d + s)) for i in range(3)], -1)
