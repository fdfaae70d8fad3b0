"""A horse-like mesh made by code (no downloads): swept tubes along a skeleton, posed per frame.

The horse faces +x, stands on y = 0 and is about 1.8 units tall at the head (a body of 1.5 units).
It is seven tubes (body, neck, head, tail, four legs), each a sweep of elliptic rings along a
Catmull-Rom curve through its joints, with domed caps. Posing moves the joints (hips and knees of
the legs, the body's bob and pitch, the neck's nod, the tail's swing) and sweeps the same rings
again: one topology, vertices that move, and the legs bend smoothly at their joints (a real
deformation, not rigid parts). `mesh = "horse"` in a scene is the standing pose; `deform = { type =
"gallop" }` animates it (workbench/core/deform.py).

The gallop is a transverse gallop (footfalls back left, back right, front left, front right, then
a moment of suspension): each leg swings about its hip as A·cos(2πφ) and flexes its knee while it
swings forward (φ in ½..1), φ = t / period + the leg's phase.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

SIDES = 14  # ring vertices around every tube

# name: (rings per segment, radii at the joints (y, z), phase of the leg in the gallop or None)
LEG_PHASE = {"back_left": 0.0, "back_right": 0.1, "front_left": 0.42, "front_right": 0.52}
HIP = {"front_left": (0.52, 0.99, 0.17), "front_right": (0.52, 0.99, -0.17),
       "back_left": (-0.55, 1.0, 0.17), "back_right": (-0.55, 1.0, -0.17)}
LEG_LENGTHS = (0.40, 0.38, 0.17)  # hip-knee, knee-fetlock, fetlock-hoof
LEG_RADII = ((0.10, 0.09), (0.065, 0.06), (0.045, 0.045), (0.055, 0.055))


@dataclass(frozen=True)
class Gait:
    period: float = 12.0  # frames per stride
    swing_deg: float = 28.0  # hip swing amplitude
    knee_deg: float = 70.0  # knee flexion while the leg swings forward
    bob: float = 0.05  # body rise (units) twice per stride
    pitch_deg: float = 4.0  # body rocking


def _leg_joints(name: str, hip: np.ndarray, swing: float, flex: float) -> np.ndarray:
    """Hip, knee, fetlock, hoof in the sagittal plane of the leg (angles from straight down, radians;
    +: the hoof goes forward). Front knees fold the lower leg back, hind hocks fold it forward."""
    front = name.startswith("front")
    a1 = swing + (0.0 if front else 0.35 * flex)
    a2 = swing - flex if front else swing - 0.6 * flex
    a3 = a2 - (0.5 * flex if front else 0.3 * flex)
    pts = [hip]
    for length, a in zip(LEG_LENGTHS, (a1, a2, a3)):
        pts.append(pts[-1] + length * np.array([math.sin(a), -math.cos(a), 0.0]))
    return np.array(pts)


def skeleton(t: float | None, gait: Gait = Gait()) -> dict[str, np.ndarray]:
    """Joint positions of every tube at frame t (None: the standing rest pose)."""
    if t is None:
        bob, pitch, nod, tail = 0.0, 0.0, 0.0, 0.0
    else:
        ph = 2 * math.pi * t / gait.period
        bob = gait.bob * 0.5 * (1 - math.cos(2 * ph))
        pitch = math.radians(gait.pitch_deg) * math.sin(ph)
        nod = 0.12 * math.sin(ph + 0.8)
        tail = 0.25 * math.sin(ph + 1.5)
    c, s = math.cos(pitch), math.sin(pitch)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    centre = np.array([0.0, 1.1, 0.0])

    def body_space(p) -> np.ndarray:  # the torso's pose: pitch about its centre, then bob
        return (np.asarray(p, float) - centre) @ rot.T + centre + np.array([0.0, bob, 0.0])

    bones = {
        "body": body_space([[-0.78, 1.08, 0], [-0.4, 1.1, 0], [0.0, 1.1, 0], [0.4, 1.12, 0], [0.75, 1.16, 0]]),
        "tail": body_space([[-0.74, 1.16, 0], [-0.92, 1.06 + 0.3 * tail, 0], [-1.02, 0.82 + 0.5 * tail, 0]]),
    }
    neck_base = body_space([0.62, 1.22, 0])
    cn, sn = math.cos(nod), math.sin(nod)
    nrot = np.array([[cn, -sn, 0.0], [sn, cn, 0.0], [0.0, 0.0, 1.0]])
    neck = neck_base + (np.array([[0.0, 0, 0], [0.2, 0.3, 0], [0.36, 0.56, 0]]) @ nrot.T)
    head = neck_base + (np.array([[0.32, 0.62, 0], [0.52, 0.52, 0], [0.68, 0.38, 0]]) @ nrot.T)
    bones["neck"], bones["head"] = neck, head
    for name, hip in HIP.items():
        hip_w = body_space(hip)
        if t is None:
            swing, flex = 0.0, 0.0
        else:
            phi = (t / gait.period + LEG_PHASE[name]) % 1.0
            swing = math.radians(gait.swing_deg) * math.cos(2 * math.pi * phi)
            flex = math.radians(gait.knee_deg) * max(0.0, -math.sin(2 * math.pi * phi))
        bones["leg_" + name] = _leg_joints(name, hip_w, swing, flex)
    return bones


# tube: (rings per segment, radii (y, z) at each joint)
TUBES = {
    "body": (5, [(0.2, 0.18), (0.27, 0.24), (0.28, 0.25), (0.28, 0.24), (0.23, 0.19)]),
    "tail": (4, [(0.06, 0.06), (0.045, 0.045), (0.025, 0.025)]),
    "neck": (4, [(0.17, 0.13), (0.14, 0.11), (0.12, 0.09)]),
    "head": (4, [(0.12, 0.09), (0.1, 0.08), (0.075, 0.065)]),
    **{"leg_" + n: (4, list(LEG_RADII)) for n in HIP},
}


def _curve(joints: np.ndarray, per: int) -> tuple[np.ndarray, np.ndarray]:
    """Uniform Catmull-Rom through the joints: points and unit tangents, `per` rings per segment
    plus the last joint."""
    ext = np.vstack([2 * joints[0] - joints[1], joints, 2 * joints[-1] - joints[-2]])
    n_seg = len(joints) - 1
    seg = np.minimum(np.arange(n_seg * per + 1) // per, n_seg - 1)
    u = (np.arange(n_seg * per + 1) - seg * per)[:, None] / per  # the last ring: u = 1 of the last segment
    p0, p1, p2, p3 = ext[seg], ext[seg + 1], ext[seg + 2], ext[seg + 3]
    a, b, c = -p0 + p2, 2 * p0 - 5 * p1 + 4 * p2 - p3, -p0 + 3 * p1 - 3 * p2 + p3
    pts = 0.5 * (2 * p1 + a * u + b * u * u + c * u ** 3)
    tans = 0.5 * (a + 2 * b * u + 3 * c * u * u)
    return pts, tans / np.linalg.norm(tans, axis=1, keepdims=True)


def _radii(radii: list, per: int) -> np.ndarray:
    r = np.asarray(radii, float)
    u = np.linspace(0, len(r) - 1, (len(r) - 1) * per + 1)
    return np.stack([np.interp(u, np.arange(len(r)), r[:, 0]), np.interp(u, np.arange(len(r)), r[:, 1])], 1)


def _tube_vertices(joints: np.ndarray, per: int, radii: list) -> np.ndarray:
    c, tan = _curve(joints, per)
    r = _radii(radii, per)
    z = np.array([0.0, 0.0, 1.0])
    nrm = np.cross(z, tan)  # in the sagittal plane, perpendicular to the tangent (tubes lie in xy)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    th = 2 * np.pi * np.arange(SIDES) / SIDES
    ring = (c[:, None, :] + r[:, None, 0:1] * np.cos(th)[None, :, None] * nrm[:, None, :]
            + r[:, None, 1:2] * np.sin(th)[None, :, None] * z[None, None, :])
    caps = np.stack([c[0] - tan[0] * r[0].mean() * 0.6, c[-1] + tan[-1] * r[-1].mean() * 0.6])
    return np.vstack([ring.reshape(-1, 3), caps])


def _tube_triangles(n_rings: int, base: int) -> np.ndarray:
    j = np.arange(SIDES)
    j1 = (j + 1) % SIDES
    faces = []
    for i in range(n_rings - 1):
        a, b, a2, b2 = i * SIDES + j, i * SIDES + j1, (i + 1) * SIDES + j, (i + 1) * SIDES + j1
        faces += [np.stack([a, b, a2], 1), np.stack([b, b2, a2], 1)]
    c0, c1 = n_rings * SIDES, n_rings * SIDES + 1
    last = (n_rings - 1) * SIDES
    faces.append(np.stack([np.full(SIDES, c0), j1, j], 1))
    faces.append(np.stack([np.full(SIDES, c1), last + j, last + j1], 1))
    return np.concatenate(faces) + base


def vertices(t: float | None, gait: Gait = Gait()) -> np.ndarray:
    """(V, 3) float64 vertices of the horse at frame t (None: standing), in a fixed order."""
    bones = skeleton(t, gait)
    return np.vstack([_tube_vertices(bones[name], per, radii) for name, (per, radii) in TUBES.items()])


def triangles() -> np.ndarray:
    """(F, 3) int64: the same for every pose; wound so that normals point out of each tube."""
    out, base = [], 0
    for per, radii in TUBES.values():
        n_rings = (len(radii) - 1) * per + 1
        out.append(_tube_triangles(n_rings, base))
        base += n_rings * SIDES + 2
    f = np.concatenate(out)
    v = vertices(None)
    # Outward: the signed volume of a closed tube is positive for outward normals.
    vol = np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum()
    return f if vol > 0 else f[:, ::-1].copy()
