"""Parametric motion: camera paths, rigid object animation and moving lights as pure functions of t.

Every motion is a plain table in a scene file (`type = "..."` plus its fields) and becomes a
function of the frame index t, so any frame can be rendered alone (SPEC §3).

| type        | for             | fields (default)                                                   |
|-------------|-----------------|--------------------------------------------------------------------|
| static      | all             | —                                                                  |
| pan         | camera          | velocity [x,y,z] world units per frame                             |
| translate   | object, light   | velocity [x,y,z]                                                   |
| rotate      | camera          | degrees_per_frame: roll about the view axis (image rotation)        |
| rotate      | object          | axis [0,0,1], degrees_per_frame, center [0,0,0]: spin about that point and axis |
| zoom        | camera          | amplitude (0.5): dolly distance × exp(amplitude·sin(2πt/period)), period (60) |
| orbit       | all             | center [0,0,0], axis [0,1,0], degrees_per_frame                    |
| oscillate   | all             | amplitude [x,y,z], period (60): offset amplitude·sin(2πt/period)   |
| cut         | camera          | at_frame, eye, target: a second view from then on; velocity [0,0,0]: both pan |
| keyframes   | all             | keys: [{frame, translate|eye, target?}], linear between keys        |
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from workbench.core.errors import WorkbenchError
from workbench.core.schema import Table

MAX_DEGREES = 1e6  # per frame: beyond it degrees × t overflows math.sin (a ValueError, not a NaN)

MOTION_TYPES = {
    "camera": {"static", "pan", "rotate", "zoom", "orbit", "oscillate", "cut", "keyframes"},
    "object": {"static", "translate", "rotate", "orbit", "oscillate", "keyframes"},
    "light": {"static", "translate", "orbit", "oscillate", "keyframes"},
}


def rotation_matrix(axis: np.ndarray, degrees: float) -> np.ndarray:
    """3×3 rotation about a unit axis (Rodrigues)."""
    a = np.asarray(axis, np.float64)
    a = a / np.linalg.norm(a)
    th = math.radians(degrees)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(th) * k + (1 - math.cos(th)) * (k @ k)


def euler_matrix(degrees_xyz: np.ndarray) -> np.ndarray:
    rx, ry, rz = degrees_xyz
    return (
        rotation_matrix([0, 0, 1], rz) @ rotation_matrix([0, 1, 0], ry) @ rotation_matrix([1, 0, 0], rx)
    )


@dataclass(frozen=True)
class Motion:
    """A validated motion table; `kind` is what it moves (camera, object, light)."""

    kind: str
    type: str
    f: dict[str, Any]

    @staticmethod
    def parse(tbl: Table | None, kind: str) -> Motion:
        if tbl is None:
            return Motion(kind, "static", {})
        typ = tbl.str("type")
        if typ not in MOTION_TYPES[kind]:
            allowed = ", ".join(sorted(MOTION_TYPES[kind]))
            raise WorkbenchError(
                f"unknown {kind} motion '{typ}' (one of {allowed})", file=tbl.file, field=tbl.path("type")
            )
        f: dict[str, Any] = {}
        if typ in ("pan", "translate"):
            f["velocity"] = tbl.vec("velocity", 3)
        elif typ == "rotate" and kind == "camera":
            f["degrees_per_frame"] = tbl.num("degrees_per_frame", lo=-MAX_DEGREES, hi=MAX_DEGREES)
        elif typ == "rotate":
            f["axis"] = tbl.vec("axis", 3, default=[0, 0, 1], nonzero=True)
            f["degrees_per_frame"] = tbl.num("degrees_per_frame", lo=-MAX_DEGREES, hi=MAX_DEGREES)
            f["center"] = tbl.vec("center", 3, default=[0, 0, 0])
        elif typ == "zoom":
            f["amplitude"] = tbl.num("amplitude", default=0.5, lo=0.0, hi=3.0)
            f["period"] = tbl.num("period", default=60.0, lo=1e-3)
        elif typ == "orbit":
            f["center"] = tbl.vec("center", 3, default=[0, 0, 0])
            f["axis"] = tbl.vec("axis", 3, default=[0, 1, 0], nonzero=True)
            f["degrees_per_frame"] = tbl.num("degrees_per_frame", lo=-MAX_DEGREES, hi=MAX_DEGREES)
        elif typ == "oscillate":
            f["amplitude"] = tbl.vec("amplitude", 3)
            f["period"] = tbl.num("period", default=60.0, lo=1e-3)
        elif typ == "cut":
            f["at_frame"] = tbl.int("at_frame", lo=0)
            f["eye"] = tbl.vec("eye", 3)
            f["target"] = tbl.vec("target", 3)
            f["velocity"] = tbl.vec("velocity", 3, default=[0, 0, 0])  # both shots pan at it
        elif typ == "keyframes":
            keys = tbl.list_of_tables("keys", min_len=1)
            parsed = []
            for k in keys:
                entry = {"frame": k.num("frame", lo=0.0)}
                if kind == "camera":
                    entry["eye"] = k.vec("eye", 3)
                    entry["target"] = k.vec("target", 3)
                else:
                    entry["translate"] = k.vec("translate", 3, default=[0, 0, 0])
                    entry["rotate_deg"] = k.vec("rotate_deg", 3, default=[0, 0, 0])
                parsed.append(entry)
            frames = [e["frame"] for e in parsed]
            if frames != sorted(frames):
                raise WorkbenchError("keys must be in increasing frame order", file=tbl.file, field=tbl.path("keys"))
            f["keys"] = parsed
        tbl.reject_unknown({"type", *f.keys()})
        return Motion(kind, typ, f)

    @property
    def is_static(self) -> bool:
        return self.type == "static"

    # {{{ evaluation

    def _keys_at(self, t: float) -> tuple[dict[str, Any], dict[str, Any], float]:
        keys = self.f["keys"]
        if t <= keys[0]["frame"]:
            return keys[0], keys[0], 0.0
        for a, b in zip(keys, keys[1:]):
            if t <= b["frame"]:
                span = max(b["frame"] - a["frame"], 1e-9)
                return a, b, (t - a["frame"]) / span
        return keys[-1], keys[-1], 0.0

    def rigid(self, t: float) -> np.ndarray:
        """4×4 world-space transform applied after an object's (or light's) rest pose."""
        m = np.eye(4)
        typ, f = self.type, self.f
        if typ == "translate":
            m[:3, 3] = f["velocity"] * t
        elif typ == "rotate":
            r = rotation_matrix(f["axis"], f["degrees_per_frame"] * t)
            m[:3, :3] = r
            m[:3, 3] = f["center"] - r @ f["center"]
        elif typ == "orbit":
            r = rotation_matrix(f["axis"], f["degrees_per_frame"] * t)
            m[:3, :3] = r
            m[:3, 3] = f["center"] - r @ f["center"]
        elif typ == "oscillate":
            m[:3, 3] = f["amplitude"] * math.sin(2 * math.pi * t / f["period"])
        elif typ == "keyframes":
            a, b, w = self._keys_at(t)
            m[:3, :3] = euler_matrix((1 - w) * a["rotate_deg"] + w * b["rotate_deg"])
            m[:3, 3] = (1 - w) * a["translate"] + w * b["translate"]
        return m

    def camera(self, t: float, eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> tuple:
        """(eye, target, up) of a camera path at frame t."""
        typ, f = self.type, self.f
        if typ == "pan":
            d = f["velocity"] * t
            return eye + d, target + d, up
        if typ == "rotate":
            fwd = target - eye
            return eye, target, rotation_matrix(fwd, f["degrees_per_frame"] * t) @ up
        if typ == "zoom":
            s = math.exp(f["amplitude"] * math.sin(2 * math.pi * t / f["period"]))
            return target + (eye - target) * s, target, up
        if typ in ("orbit", "oscillate"):
            m = self.rigid(t)
            return m[:3, :3] @ eye + m[:3, 3], target if typ == "orbit" else m[:3, :3] @ target + m[:3, 3], up
        if typ == "cut":
            if t >= f["at_frame"]:
                d = f["velocity"] * (t - f["at_frame"])
                return f["eye"] + d, f["target"] + d, up
            d = f["velocity"] * t
            return eye + d, target + d, up
        if typ == "keyframes":
            a, b, w = self._keys_at(t)
            return (1 - w) * a["eye"] + w * b["eye"], (1 - w) * a["target"] + w * b["target"], up
        return eye, target, up

    # }}}
