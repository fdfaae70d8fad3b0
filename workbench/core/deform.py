"""Vertex-animated (deforming) meshes and their exact reprojection (SPEC §3, §4; issue 20).

Two forms in a scene's `[[objects]]`:

- a key-frame sequence of meshes with one topology, read with Open3D and interpolated linearly:

      mesh = "flag_*.ply"        # the files the pattern matches, in natural name order
      key_frames = [0, 6, 12]    # the frame of each key (default 0, 1, 2, ...)
      cycle = 18                 # optional: repeat every 18 frames (the last key blends into the first)

- a deformation defined in the scene, `deform = { type = ..., ... }`:
  `gallop` (the generated `mesh = "horse"`, workbench/core/horse.py: `period`, `swing_deg`, `knee_deg`,
  `bob`, `pitch_deg`) and `wave` (any mesh: p += amplitude·sin(2π(p·direction/wavelength −
  t/period))·axis, `amplitude`, `wavelength`, `period`, `direction`, `axis`).

The first key (the undeformed mesh for `deform`) is the rest pose: materials are evaluated at the
rest-pose point, so textures stay on the surface as it deforms.

Exact reprojection. A hit at frame t gives (object, triangle, barycentrics). The point with the
same barycentrics on the same triangle at frame t−k is Σ b_i V_i(t−k). Every triangle f of a
deforming object has, at every frame, the affine map A_f(t) that takes its rest triangle onto its
triangle at t (and its rest normal onto its normal at t, scaled by √(area ratio)): A_f(t) maps the
rest point with barycentrics b to the point with barycentrics b at t, exactly. These maps are
appended to the frame record as one more "object" each (a *slot*; pass "surface" writes the slot
index into p_obj.w), so every kernel that reprojects with the object's transform (jittered, taa,
amortized's gather, resolve and the velocity behind α_τb, the tests' "reproject" pass) carries a
deforming point to any earlier frame with no change. Rigid scenes have no slots: their frame
records, kernels and results are the same as before.

Per frame a deforming object costs: its vertex positions and normals (host), the normals' upload,
the RaycastingScene rebuild (Open3D) and its slot maps in the frame record; `cost()` and the run's
summary ("deforming") report them per frame, and the pass timings carry them as "deform".
Reference: tests/reference/deform.py.
"""

from __future__ import annotations

import glob
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.errors import WorkbenchError
from workbench.core.schema import Table

DEFORM_TYPES = ("gallop", "wave")
OBJECT_KEYS = {"deform", "key_frames", "cycle"}  # beside the scene format's object keys


# {{{ deformers


class Deformer:
    """Vertex positions (object space, the rest pose's vertex order) as a pure function of t."""

    kind = ""

    def positions(self, t: float) -> np.ndarray:  # (V, 3) float64
        raise NotImplementedError

    def digest(self) -> bytes:
        return self.kind.encode()


@dataclass
class KeyFrames(Deformer):
    keys: np.ndarray  # (K, V, 3) float64
    frames: np.ndarray  # (K,) float64, increasing
    cycle: float | None = None
    kind = "keys"

    def positions(self, t: float) -> np.ndarray:
        f = self.frames
        tt = float(t)
        if self.cycle is not None:
            tt = f[0] + (tt - f[0]) % self.cycle
            if tt >= f[-1]:  # between the last key and the first key's next cycle
                w = (tt - f[-1]) / (f[0] + self.cycle - f[-1])
                return self.keys[-1] if w == 0 else (1 - w) * self.keys[-1] + w * self.keys[0]
        if tt <= f[0]:
            return self.keys[0]
        if tt >= f[-1]:
            return self.keys[-1]
        i = int(np.searchsorted(f, tt, side="right")) - 1
        w = (tt - f[i]) / (f[i + 1] - f[i])
        return self.keys[i] if w == 0 else (1 - w) * self.keys[i] + w * self.keys[i + 1]

    def digest(self) -> bytes:
        return b"keys" + self.keys.tobytes() + self.frames.tobytes() + repr(self.cycle).encode()


@dataclass
class Wave(Deformer):
    rest: np.ndarray  # (V, 3) float64
    amplitude: float
    wavelength: float
    period: float
    direction: np.ndarray
    axis: np.ndarray
    kind = "wave"

    def positions(self, t: float) -> np.ndarray:
        phase = 2 * np.pi * (self.rest @ self.direction / self.wavelength - float(t) / self.period)
        return self.rest + self.amplitude * np.sin(phase)[:, None] * self.axis


@dataclass
class Gallop(Deformer):
    gait: Any
    kind = "gallop"

    def positions(self, t: float) -> np.ndarray:
        from workbench.core import horse
        return horse.vertices(float(t), self.gait)

    def digest(self) -> bytes:
        return b"gallop" + repr(self.gait).encode()


# }}}

# {{{ scene format


def _natural(s: str) -> list:
    return [int(x) if x.isdigit() else x for x in re.split(r"(\d+)", s)]


def _mesh(v: np.ndarray, f: np.ndarray, tbl: Table, what: str):
    """A Mesh from rest vertices and triangles as meshes.load_mesh makes one: degenerate triangles
    dropped (the same ones from every key), vertex normals computed with Open3D."""
    from workbench.core.meshes import Mesh, _o3d

    o3d = _o3d()
    extent = float(np.abs(v).max()) if v.size else 0.0
    area2 = np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    f = f[area2 > 1e-12 * max(1.0, extent) ** 2]
    if len(f) == 0:
        raise WorkbenchError(f"{what} has only degenerate triangles", file=tbl.file, field=tbl.path("mesh"))
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(f))
    m.compute_vertex_normals()
    n = np.asarray(m.vertex_normals, np.float64)
    return Mesh(v.astype(np.float32), n.astype(np.float32), f.astype(np.int32))


def _key_frames(ot: Table, pattern: str, base: Path | None):
    from workbench.core.meshes import MAX_MESH_COORD, read_mesh_file

    where = {"file": ot.file, "field": ot.path("mesh")}
    pat = Path(pattern)
    if not pat.is_absolute() and base is not None:
        pat = base / pat
    files = sorted((Path(p) for p in glob.glob(str(pat)) if Path(p).is_file()), key=lambda p: _natural(p.name))
    if not files:
        raise WorkbenchError(f"no mesh file matches '{pat}'", **where)
    keys, tris = [], None
    for path in files:
        v, f = read_mesh_file(path, ot)
        if tris is None:
            tris = f
        elif len(v) != len(keys[0]):
            raise WorkbenchError(f"key mesh '{path}' has {len(v)} vertices, the first key '{files[0]}' has "
                                 f"{len(keys[0])} (every key needs the same topology)", **where)
        elif len(f) != len(tris):
            raise WorkbenchError(f"key mesh '{path}' has {len(f)} triangles, the first key '{files[0]}' has "
                                 f"{len(tris)} (every key needs the same topology)", **where)
        elif not np.array_equal(f, tris):
            k = int(np.argmax((f != tris).any(axis=1)))
            raise WorkbenchError(f"key mesh '{path}': triangle {k} joins other vertices than in the first key "
                                 f"'{files[0]}' (every key needs the same topology)", **where)
        if not np.all(np.isfinite(v)):
            raise WorkbenchError(f"key mesh '{path}' has non-finite vertex coordinates", **where)
        if float(np.abs(v).max()) > MAX_MESH_COORD:
            raise WorkbenchError(f"key mesh '{path}': coordinates reach {float(np.abs(v).max()):.3g} "
                                 f"(at most {MAX_MESH_COORD:g})", **where)
        keys.append(v)
    if ot.has("key_frames"):
        kf = ot.data["key_frames"]
        ok = isinstance(kf, list) and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in kf)
        if not ok:
            raise WorkbenchError("must be a list of frame numbers", file=ot.file, field=ot.path("key_frames"))
        if len(kf) != len(files):
            raise WorkbenchError(f"has {len(kf)} frames for {len(files)} key meshes matching '{pattern}'",
                                 file=ot.file, field=ot.path("key_frames"))
        frames = np.asarray(kf, np.float64)
        if not np.all(np.isfinite(frames)) or np.any(np.diff(frames) <= 0):
            raise WorkbenchError("must be finite and increasing", file=ot.file, field=ot.path("key_frames"))
    else:
        frames = np.arange(len(files), dtype=np.float64)
    cycle = None
    if ot.has("cycle"):
        cycle = ot.num("cycle", lo=1e-9)
        if cycle <= frames[-1] - frames[0]:
            raise WorkbenchError(f"must exceed the keys' span ({frames[-1] - frames[0]:g} frames)", file=ot.file,
                                 field=ot.path("cycle"))
    mesh = _mesh(keys[0], tris, ot, f"key mesh '{files[0]}'")
    return mesh, KeyFrames(np.stack(keys), frames, cycle)


def _unit(tbl: Table, key: str, default: list) -> np.ndarray:
    v = tbl.vec(key, 3, default=default, nonzero=True)
    return v / np.linalg.norm(v)


def load_object_mesh(ot: Table, base: Path | None):
    """(Mesh, Deformer or None) of one `[[objects]]` table: a key-frame pattern (`*` or `?` in
    `mesh`), the generated "horse", any mesh with a `deform` table, or a plain mesh."""
    from workbench.core import horse
    from workbench.core.meshes import load_mesh

    spec = ot.str("mesh")
    literal = Path(spec) if Path(spec).is_absolute() or base is None else base / spec
    keyed = any(c in spec for c in "*?[") and not literal.exists()  # a file named so is that file
    for k in ("key_frames", "cycle"):
        if ot.has(k) and not keyed:
            raise WorkbenchError("needs a key-frame mesh pattern in 'mesh' (e.g. \"horse_*.ply\")", file=ot.file,
                                 field=ot.path(k))
    dt = ot.table("deform", default=None)
    if keyed:
        if dt is not None:
            raise WorkbenchError("a key-frame mesh is animated by its keys: no 'deform' with it", file=ot.file,
                                 field=ot.path("deform"))
        return _key_frames(ot, spec, base)
    if spec == "horse":
        mesh = _mesh(horse.vertices(None), horse.triangles(), ot, "horse")
    else:
        mesh = load_mesh(spec, ot, base)
    if dt is None:
        return mesh, None
    kind = dt.str("type", choices=set(DEFORM_TYPES))
    if kind == "gallop":
        dt.reject_unknown({"type", "period", "swing_deg", "knee_deg", "bob", "pitch_deg"})
        if spec != "horse":
            raise WorkbenchError("deforms the generated horse only (mesh = \"horse\")", file=ot.file,
                                 field=dt.path("type"))
        g = horse.Gait()
        gait = horse.Gait(period=dt.num("period", default=g.period, lo=1.0, hi=1e6),
                          swing_deg=dt.num("swing_deg", default=g.swing_deg, lo=0.0, hi=80.0),
                          knee_deg=dt.num("knee_deg", default=g.knee_deg, lo=0.0, hi=150.0),
                          bob=dt.num("bob", default=g.bob, lo=0.0, hi=1.0),
                          pitch_deg=dt.num("pitch_deg", default=g.pitch_deg, lo=0.0, hi=45.0))
        return mesh, Gallop(gait)
    dt.reject_unknown({"type", "amplitude", "wavelength", "period", "direction", "axis"})
    ext = float(np.abs(mesh.vertices).max())
    return mesh, Wave(mesh.vertices.astype(np.float64), dt.num("amplitude", default=0.1, lo=-ext * 10, hi=ext * 10),
                      dt.num("wavelength", default=1.0, lo=1e-6), dt.num("period", default=24.0, lo=1e-6),
                      _unit(dt, "direction", [1, 0, 0]), _unit(dt, "axis", [0, 0, 1]))


# }}}

# {{{ slots: one frame-record "object" per triangle of a deforming object


def deforming(scene) -> list[int]:
    return [o for o, obj in enumerate(getattr(scene, "objects", ())) if getattr(obj, "deform", None) is not None]


def slot_bases(scene) -> np.ndarray:
    """(objects,) int32: the first slot of each deforming object's triangles, -1 for rigid objects."""
    out = np.full(len(scene.objects), -1, np.int32)
    s = len(scene.objects)
    for o in deforming(scene):
        out[o] = s
        s += len(scene.objects[o].mesh.triangles)
    return out


def slot_count(scene) -> int:
    """Objects plus one slot per triangle of every deforming object (= objects for a rigid scene)."""
    return len(scene.objects) + sum(len(scene.objects[o].mesh.triangles) for o in deforming(scene))


def _cache(scene) -> dict:
    c = getattr(scene, "_deform_cache", None)
    if c is None:
        c = scene._deform_cache = {}
        scene._deform_ms = {}
    if len(c) > 512:
        c.clear()
    return c


def _timed(scene, t: float, what: str, ms: float) -> None:
    """One measurement of one step for frame t (each step runs once per frame and scene, the
    RaycastingScene rebuild and the upload once per frame and renderer)."""
    _cache(scene)
    scene._deform_ms.setdefault(what, []).append(ms)


def positions(scene, o: int, t: float) -> np.ndarray:
    """(V, 3) float64 object-space vertices of object o at frame t (read-only, cached)."""
    c = _cache(scene)
    key = ("pos", o, t)
    if key not in c:
        t0 = time.perf_counter()
        v = np.asarray(scene.objects[o].deform.positions(t), np.float64)
        if not np.all(np.isfinite(v)):
            raise WorkbenchError(f"object '{scene.objects[o].name}' has non-finite vertices at frame {t:g}",
                                 file=scene.source, field=f"objects[{o}].deform")
        v.flags.writeable = False
        c[key] = v
        _timed(scene, t, "positions", (time.perf_counter() - t0) * 1e3)
    return c[key]


def normals(scene, o: int, t: float) -> np.ndarray:
    """(V, 3) float32 unit vertex normals of object o at frame t (area-weighted, as Open3D's)."""
    c = _cache(scene)
    key = ("nrm", o, t)
    if key not in c:
        t0 = time.perf_counter()
        v = positions(scene, o, t)
        f = scene.objects[o].mesh.triangles
        fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        n = np.zeros_like(v)
        for i in range(3):
            for a in range(3):
                n[:, a] += np.bincount(f[:, i], fn[:, a], minlength=len(v))
        ln = np.linalg.norm(n, axis=1, keepdims=True)
        n = np.where(ln > 0, n / np.where(ln > 0, ln, 1), scene.objects[o].mesh.normals)
        c[key] = n.astype(np.float32)
        _timed(scene, t, "normals", (time.perf_counter() - t0) * 1e3)
    return c[key]


def _basis(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per triangle the columns (e1, e2, n/√|n|) and |n| (n = e1 × e2)."""
    e1, e2 = b - a, c - a
    n = np.cross(e1, e2)
    ln = np.linalg.norm(n, axis=1)
    return np.stack([e1, e2, n / np.sqrt(np.where(ln > 0, ln, 1.0))[:, None]], axis=-1), ln


def triangle_maps(rest: np.ndarray, tris: np.ndarray, now: np.ndarray, m: np.ndarray,
                  rest_inv: np.ndarray | None = None) -> np.ndarray:
    """(F, 4, 4) float64: per triangle, rest object space -> world at a frame whose vertices are
    `now` (object space) and whose object transform is m: the affine map taking the rest triangle
    (v0, v1, v2, and v0 + n/√|n|) onto the triangle now (the same, with its own normal). Exact for
    every point of the triangle; a triangle collapsed to a line or a point moves by its centroid.
    `rest_inv`: the inverses of the rest bases (_basis), when the caller keeps them."""
    r0, r1, r2 = (rest[tris[:, i]] for i in range(3))
    d0, d1, d2 = (now[tris[:, i]] for i in range(3))
    if rest_inv is None:
        rest_inv = np.linalg.inv(_basis(r0, r1, r2)[0])
    bd, ld = _basis(d0, d1, d2)
    scale = max(1.0, float(np.abs(now).max()))
    ok = ld > 1e-12 * scale * scale
    a = np.matmul(bd, rest_inv)
    a[~ok] = np.eye(3)
    tr = d0 - np.einsum("fij,fj->fi", a, r0)
    tr[~ok] = ((d0 + d1 + d2) - (r0 + r1 + r2))[~ok] / 3.0
    out = np.zeros((len(tris), 4, 4))
    out[:, :3, :3] = m[:3, :3] @ a
    out[:, :3, 3] = tr @ m[:3, :3].T + m[:3, 3]
    out[:, 3, 3] = 1.0
    return out


def _rest(scene, o: int) -> tuple[np.ndarray, np.ndarray]:
    """(rest vertices float64, inverses of the rest triangles' bases) of object o, kept."""
    c = _cache(scene)
    key = ("rest", o)
    if key not in c:
        obj = scene.objects[o]
        v = obj.mesh.vertices.astype(np.float64)
        f = obj.mesh.triangles
        c[key] = (v, np.linalg.inv(_basis(v[f[:, 0]], v[f[:, 1]], v[f[:, 2]])[0]))
    return c[key]


def slot_transforms(scene, t: float) -> np.ndarray:
    """(slots beyond the objects, 4, 4) float64: every deforming triangle's rest -> world map at t."""
    c = _cache(scene)
    key = ("maps", t)
    if key not in c:
        t0 = time.perf_counter()
        parts = []
        for o in deforming(scene):
            obj = scene.objects[o]
            rest, rest_inv = _rest(scene, o)
            parts.append(triangle_maps(rest, obj.mesh.triangles, positions(scene, o, t), scene.object_to_world(o, t),
                                       rest_inv))
        maps = np.concatenate(parts) if parts else np.zeros((0, 4, 4))
        maps.flags.writeable = False
        c[key] = maps
        _timed(scene, t, "maps", (time.perf_counter() - t0) * 1e3)
    return c[key]


def slot_rows(scene, t: float) -> np.ndarray:
    """Frame-record rows of the slots (FRAME_LAYOUT's per-object layout: object->world 3×4, then
    world->object 3×4), float64."""
    maps = slot_transforms(scene, t)
    inv = np.empty_like(maps[:, :3])  # the inverse affine map: [A⁻¹ | −A⁻¹ t]
    inv[:, :, :3] = np.linalg.inv(maps[:, :3, :3])
    inv[:, :, 3] = -np.einsum("fij,fj->fi", inv[:, :, :3], maps[:, :3, 3])
    rows = np.concatenate([maps[:, :3], inv], axis=1)  # (S, 6, 4)
    return rows.reshape(-1, 4)


def lane_columns(scene, t: float, w2c: np.ndarray) -> np.ndarray:
    """The slots' 3×4 object->camera maps at frame t, entry by entry (amortized's lanes)."""
    return np.einsum("ij,sjk->sik", w2c, slot_transforms(scene, t)).reshape(-1)


def world_vertices(scene, o: int, t: float) -> np.ndarray:
    """(V, 3) float32 world-space vertices of object o at frame t (rigid or deforming)."""
    obj = scene.objects[o]
    m = scene.object_to_world(o, t)
    v = positions(scene, o, t) if obj.deform is not None else obj.mesh.vertices.astype(np.float64)
    return (v @ m[:3, :3].T + m[:3, 3]).astype(np.float32)


def digest(scene) -> bytes:
    return b"".join(b"deform\0%d\0" % o + scene.objects[o].deform.digest() for o in deforming(scene))


# }}}

# {{{ cost


def cost(scene) -> dict[str, Any]:
    """Per-frame cost of the deforming meshes so far (median ms over the frames computed): vertex
    positions, normals, their upload, the slot maps, the RaycastingScene rebuild, and their sum."""
    import statistics

    ms = getattr(scene, "_deform_ms", {})
    out: dict[str, Any] = {
        "objects": [scene.objects[o].name for o in deforming(scene)],
        "vertices": int(sum(len(scene.objects[o].mesh.vertices) for o in deforming(scene))),
        "triangles": int(sum(len(scene.objects[o].mesh.triangles) for o in deforming(scene))),
        "slots": slot_count(scene),
    }
    per = {k: statistics.median(v) for k, v in ms.items() if v}
    out["ms_per_frame"] = dict(per, total=sum(per.values()))
    return out


# }}}
