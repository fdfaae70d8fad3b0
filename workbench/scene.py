"""Scenes as plain data: a TOML/JSON file (or a dict) of meshes, materials, motion, lights, camera.

Example (sessions/scenes/brick.toml):

    [scene]
    name = "brick"
    background = [0.05, 0.05, 0.08]

    [camera]
    eye = [0, 0, 6]
    target = [0, 0, 0]
    fov_y = 40
    motion = { type = "pan", velocity = [0.013, 0.004, 0] }

    [[objects]]
    name = "wall"
    mesh = "plane"            # plane | box | sphere | cylinder | torus | lathe | a path (OBJ, PLY, GLB, ...)
    size = [8, 6]
    material = "brick"        # a built-in material, or a user shader: an OpenCL C file next to the scene
    params = { scale = 4.0 }  # ("stripes.cl", workbench/user_shaders.py), checked against its @param lines
    motion = { type = "static" }

    [[lights]]
    position = [2, 3, 6]
    color = [1, 1, 1]
    # switch_on_frame = 8     # optional: the light is off (ambient only) before frame 8

Optional `[scene] events = [{ frame = 6, kind = "disocclusion" }]` names frames where something
happens that a method must recover from (kinds: EVENT_KINDS). The stability measures
(workbench/stability.py) also derive events from the scene itself: a camera `cut` at its
`at_frame`, a light's `switch_on_frame`.

Deforming meshes (workbench/deform.py): `mesh = "horse_*.ply"`-style key-frame sequences
(`key_frames`, `cycle`) or `deform = { type = "gallop" | "wave", ... }`; each deforming triangle
is one more "slot" in the frame record, so reprojection follows the vertices exactly.

Meshes are read with Open3D; everything about frame t (cameras, transforms, lights) is a pure
function of the file and t. A scene's shading "changes over time" when a light or an object
moves, or a view-dependent material is seen by a moving camera; only then does the amortized
method allocate its residual buffers (§6).
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import re
import struct
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager, redirect_stderr, redirect_stdout
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from workbench.errors import WorkbenchError
from workbench import deform, user_shaders
from workbench.materials import MATERIALS, MaterialInfo, material_params
from workbench.user_shaders import UserShader
from workbench.motion import Motion, euler_matrix
from workbench.schema import Table, read_table

PRIMITIVES = {"plane", "box", "sphere", "cylinder", "torus", "lathe"}
EVENT_KINDS = {"cut", "light_on", "disocclusion", "leave", "enter"}
# Float32 shading breaks down beyond these (tests/test_robustness.py): world coordinates of the
# eye, the light and object origins at any frame, and a pattern's feature coordinate scale × extent.
MAX_COORD = 1e8
MAX_PATTERN = 5e7
MAX_MESH_COORD = 1e17  # object space: MAX_COORD / the smallest object scale (1e-9)

# Frame record layout, shared with the kernels through -D defines (shaders/common/frame.cl):
# float4 rows: world->camera 3×4, intrinsics, eye, light, light colour+ambient, background,
# then per object: object->world 3×4 and world->object 3×4.
FRAME_LAYOUT = {
    "FR_CAM": 0,
    "FR_INTR": 3,
    "FR_EYE": 4,
    "FR_LIGHT": 5,
    "FR_LIGHT_COLOR": 6,
    "FR_BACKGROUND": 7,
    "FR_OBJ": 8,
    "FR_OBJ_STRIDE": 6,
}


# {{{ meshes


@dataclass
class Mesh:
    vertices: np.ndarray  # (V, 3) float32, object space
    normals: np.ndarray  # (V, 3) float32, unit
    triangles: np.ndarray  # (F, 3) int32


def _o3d():
    import open3d as o3d  # imported late: it costs ~1 s and prints on import failures

    return o3d


def _primitive(kind: str, tbl: Table) -> Any:
    o3d = _o3d()
    if kind == "plane":
        w, h = tbl.vec("size", 2, default=[2, 2])
        if w <= 0 or h <= 0:
            raise WorkbenchError("must be positive", file=tbl.file, field=tbl.path("size"))
        v = np.array([[-w / 2, -h / 2, 0], [w / 2, -h / 2, 0], [w / 2, h / 2, 0], [-w / 2, h / 2, 0]])
        m = o3d.geometry.TriangleMesh(
            o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(np.array([[0, 1, 2], [0, 2, 3]]))
        )
        return m
    if kind == "box":
        sx, sy, sz = tbl.vec("size", 3, default=[1, 1, 1])
        if min(sx, sy, sz) <= 0:
            raise WorkbenchError("must be positive", file=tbl.file, field=tbl.path("size"))
        m = o3d.geometry.TriangleMesh.create_box(sx, sy, sz)
        m.translate([-sx / 2, -sy / 2, -sz / 2])
        return m
    if kind == "sphere":
        r = tbl.num("radius", default=1.0, lo=1e-6)
        return o3d.geometry.TriangleMesh.create_sphere(r, resolution=tbl.int("resolution", default=40, lo=4, hi=400))
    if kind == "cylinder":
        r = tbl.num("radius", default=0.5, lo=1e-6)
        h = tbl.num("height", default=1.0, lo=1e-6)
        return o3d.geometry.TriangleMesh.create_cylinder(r, h, resolution=tbl.int("resolution", default=40, lo=3, hi=400))
    if kind == "lathe":
        v, f = _lathe(tbl)
        return o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(f))
    r1 = tbl.num("radius", default=1.0, lo=1e-6)
    r2 = tbl.num("tube_radius", default=0.3, lo=1e-6)
    return o3d.geometry.TriangleMesh.create_torus(r1, r2)


def _lathe(tbl: Table) -> tuple[np.ndarray, np.ndarray]:
    """A surface of revolution about the object's y axis: `profile` = [[radius, height], ...] from
    bottom to top, swept over `segments` angular steps. An end of the profile with radius > 0 is
    closed by a flat cap, so a profile that starts and ends off the axis still gives a closed mesh."""
    prof = tbl.data.get("profile")
    field_name = tbl.path("profile")
    if prof is None:
        raise WorkbenchError("is required", file=tbl.file, field=field_name)
    ok = isinstance(prof, list) and all(
        isinstance(q, list) and len(q) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in q)
        for q in prof
    )
    if not ok:
        raise WorkbenchError("must be a list of [radius, height] number pairs", file=tbl.file, field=field_name)
    if len(prof) < 2:
        raise WorkbenchError(f"needs at least 2 points, got {len(prof)}", file=tbl.file, field=field_name)
    pr = np.asarray(prof, np.float64)
    if not np.all(np.isfinite(pr)):
        raise WorkbenchError("must be finite", file=tbl.file, field=field_name)
    if np.any(pr[:, 0] < 0):
        i = int(np.argmax(pr[:, 0] < 0))
        raise WorkbenchError(f"radius must be >= 0 (point {i} has {pr[i, 0]:g})", file=tbl.file, field=field_name)
    if not np.any(pr[:, 0] > 0):
        raise WorkbenchError("needs a point with radius > 0", file=tbl.file, field=field_name)
    seg = tbl.int("segments", default=48, lo=3, hi=1024)
    th = 2 * np.pi * np.arange(seg) / seg
    c, s = np.cos(th), np.sin(th)
    rings = np.stack([pr[:, :1] * c, np.repeat(pr[:, 1:2], seg, axis=1), pr[:, :1] * s], axis=-1)  # (P, S, 3)
    v = [rings.reshape(-1, 3)]
    n_p = len(pr)
    j = np.arange(seg)
    j1 = (j + 1) % seg
    faces = []
    for i in range(n_p - 1):
        a, b = i * seg + j, i * seg + j1
        a2, b2 = a + seg, b + seg
        # Wound so that the normals point away from the axis when the profile rises (height grows).
        faces.append(np.stack([a, a2, b], axis=1))
        faces.append(np.stack([b, a2, b2], axis=1))
    nv = n_p * seg
    for end, down in ((0, True), (n_p - 1, False)):
        if pr[end, 0] > 0:
            v.append(np.array([[0.0, pr[end, 1], 0.0]]))
            ring = end * seg + j
            ctr = np.full(seg, nv)
            tri = np.stack([ctr, ring, ring[j1]], axis=1) if down else np.stack([ctr, ring[j1], ring], axis=1)
            faces.append(tri)
            nv += 1
    # Points on the axis (radius 0) collapse to one vertex; triangles that lose an edge go.
    v_all, inv = np.unique(np.round(np.concatenate(v), 12), axis=0, return_inverse=True)
    f = inv.reshape(-1)[np.concatenate(faces)]
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    return v_all, f.astype(np.int64)


# Formats Open3D reads with its own readers (t.io; they triangulate polygons, and fail as a whole on
# a polygon they cannot split); everything else (OBJ, glTF, GLB, FBX, ...) goes through Assimp
# (io.read_triangle_model: polygons triangulated, every mesh of the file with its node transform).
NATIVE_FORMATS = {".ply", ".stl", ".off"}


@dataclass
class FaceCount:
    """What a mesh file says it holds: its faces and the triangles they make (a polygon of n
    vertices makes n - 2; `lo` counts repeated vertices once, which a reader may drop)."""

    faces: int
    lo: int
    hi: int
    declares_normals: bool = False


def _polygon(refs: list, counts: list[int], face: int, path: Path) -> None:
    """One face of n vertex references into `counts` = [faces, lo, hi] (a face needs 3 vertices)."""
    if len(refs) < 3:
        raise WorkbenchError(f"mesh file '{path}': face {face + 1} has {len(refs)} vertices (a face needs at least 3)")
    counts[0] += 1
    counts[1] += max(len(set(refs)) - 2, 0)
    counts[2] += len(refs) - 2


def _index(tok: bytes) -> int | bytes:
    try:
        return int(tok)
    except ValueError:
        return tok  # not an index: Open3D's reader says so


def _check_range(path: Path, face: int, refs: list, first: int, n_vertices: int) -> None:
    """Indices first..first + n_vertices - 1 only: Open3D's PLY reader reads past its vertices otherwise."""
    for r in refs:
        if isinstance(r, int) and not first <= r < first + n_vertices:
            raise WorkbenchError(f"mesh file '{path}': face {face + 1} refers to vertex {r}, but the file has "
                                 f"{n_vertices} vertices")


def _count_obj(path: Path) -> FaceCount:
    counts, nv, normals, beyond = [0, 0, 0], 0, False, []
    with open(path, "rb") as fh:
        text = fh.read().replace(b"\\\r\n", b" ").replace(b"\\\n", b" ")  # OBJ line continuations
    for line in text.splitlines():
        line = line.lstrip()
        if line.startswith(b"v ") or line.startswith(b"v\t"):
            nv += 1
        elif line.startswith(b"vn"):
            normals = True
        elif line.startswith(b"f ") or line.startswith(b"f\t"):
            refs = []
            for tok in line.split()[1:]:
                i = _index(tok.split(b"/", 1)[0])
                refs.append(nv + i + 1 if isinstance(i, int) and i < 0 else i)  # -1: the last vertex so far
            if any(isinstance(r, int) and not 1 <= r <= nv for r in refs):
                beyond.append((counts[0], refs))  # maybe a vertex defined further down
            _polygon(refs, counts, counts[0], path)
    for face, refs in beyond:
        _check_range(path, face, refs, 1, nv)
    return FaceCount(*counts, declares_normals=normals)


def _count_listed_faces(path: Path, lines: list[bytes], n_faces: int, n_vertices: int) -> FaceCount:
    """PLY (ASCII) and OFF face lines: `n i1 ... in` each, indices from 0."""
    counts = [0, 0, 0]
    for f, line in enumerate(lines[:n_faces]):
        tok = line.split()
        try:
            n = int(tok[0])
        except (IndexError, ValueError):
            raise WorkbenchError(f"mesh file '{path}': face {f + 1} is not a vertex count and its indices") from None
        refs = [_index(t) for t in tok[1 : 1 + max(n, 0)]]
        _polygon(refs, counts, f, path)
        _check_range(path, f, refs, 0, n_vertices)
    if counts[0] < n_faces:
        raise WorkbenchError(f"mesh file '{path}' declares {n_faces} faces but holds {counts[0]}")
    return FaceCount(*counts)


PLY_TYPES = {"char": "b", "int8": "b", "uchar": "B", "uint8": "B", "short": "h", "int16": "h", "ushort": "H",
             "uint16": "H", "int": "i", "int32": "i", "uint": "I", "uint32": "I", "float": "f", "float32": "f",
             "double": "d", "float64": "d"}


def _count_ply(path: Path) -> FaceCount | None:
    """A PLY's faces, walked as its reader walks them: ASCII token by token (not line by line), binary
    record by record. Every face's vertex count and indices are checked here: Open3D's reader reads
    past its vertices on an index out of range, and crashes on a face of no vertices."""
    with open(path, "rb") as fh:
        data = fh.read()
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        return None  # Open3D's reader says what is wrong
    body = end + len(b"end_header")
    body += 2 if data[body : body + 2] == b"\r\n" else 1
    fmt, elements = b"", []  # [name, count, [(type, name) or (count type, item type, name)]]
    for line in data[:end].splitlines():
        tok = line.split()
        if tok[:1] == [b"format"] and len(tok) > 1:
            fmt = tok[1]
        elif tok[:1] == [b"element"] and len(tok) == 3:
            try:
                elements.append([tok[1], int(tok[2]), []])
            except ValueError:
                return None
        elif tok[:1] == [b"property"] and elements:
            types = [t.decode(errors="replace") for t in (tok[2:-1] if tok[1:2] == [b"list"] else tok[1:-1])]
            if len(types) != (2 if tok[1:2] == [b"list"] else 1) or any(t not in PLY_TYPES for t in types):
                return None
            elements[-1][2].append((*types, tok[-1]))
    if fmt not in (b"ascii", b"binary_little_endian", b"binary_big_endian"):
        return None
    n_vertices = next((n for name, n, _ in elements if name == b"vertex"), 0)
    normals = any(p[-1] == b"nx" for name, _, props in elements if name == b"vertex" for p in props)
    walk = _walk_ply_ascii if fmt == b"ascii" else _walk_ply_binary
    fc = walk(path, data, body, elements, n_vertices, "<" if fmt == b"binary_little_endian" else ">")
    if fc is not None:
        fc.declares_normals = normals
    return fc


def _face_refs(props: list) -> int | None:
    """Which property of a face element is its vertex list (the first list)."""
    return next((i for i, p in enumerate(props) if len(p) == 3), None)


def _walk_ply_ascii(path: Path, data: bytes, body: int, elements: list, n_vertices: int, _: str) -> FaceCount | None:
    tok = data[body:].split()
    pos, counts = 0, [0, 0, 0]
    try:
        for name, n, props in elements:
            which = _face_refs(props) if name == b"face" else None
            if which is None and all(len(p) == 2 for p in props):
                pos += n * len(props)
                continue
            for f in range(n):
                for i, p in enumerate(props):
                    if len(p) == 2:
                        pos += 1
                        continue
                    k = int(tok[pos])
                    refs = [_index(t) for t in tok[pos + 1 : pos + 1 + max(k, 0)]]
                    if i == which:
                        if len(refs) < k:
                            raise IndexError
                        _polygon(refs, counts, f, path)
                        _check_range(path, f, refs, 0, n_vertices)
                    pos += 1 + max(k, 0)
            if name == b"face":
                break
        if pos > len(tok):
            raise IndexError
    except (IndexError, ValueError):
        raise WorkbenchError(f"mesh file '{path}' declares {_faces(elements)} faces but holds {counts[0]}") from None
    return FaceCount(*counts)


def _walk_ply_binary(path: Path, data: bytes, body: int, elements: list, n_vertices: int,
                     order: str) -> FaceCount | None:
    size = {t: struct.calcsize(order + c) for t, c in PLY_TYPES.items()}
    pos, counts = body, [0, 0, 0]
    short = WorkbenchError(f"mesh file '{path}' declares {_faces(elements)} faces but holds fewer")
    for name, n, props in elements:
        which = _face_refs(props) if name == b"face" else None
        if which is None and all(len(p) == 2 for p in props):
            pos += n * sum(size[p[0]] for p in props)
            continue
        if which is not None and len(props) == 1:  # the usual face element: one list per face; vectorised
            ct, it, _ = props[0]
            if pos + size[ct] > len(data) and n:
                raise short
            k0 = struct.unpack_from(order + PLY_TYPES[ct], data, pos)[0] if n else 0
            stride = size[ct] + max(k0, 0) * size[it]
            if n and pos + n * stride <= len(data):
                rows = np.frombuffer(data, np.uint8, n * stride, pos).reshape(n, stride)
                k = rows[:, : size[ct]].copy().view(np.dtype(order + PLY_TYPES[ct])).ravel()
                if np.all(k == k0):
                    idx = rows[:, size[ct]:].copy().view(np.dtype(order + PLY_TYPES[it])).reshape(n, max(k0, 0))
                    if k0 < 3:
                        raise WorkbenchError(f"mesh file '{path}': face 1 has {k0} vertices (a face needs at least 3)")
                    bad = (idx < 0) | (idx >= n_vertices)
                    if bad.any():
                        f = int(np.argmax(bad.any(axis=1)))
                        raise WorkbenchError(f"mesh file '{path}': face {f + 1} refers to vertex {int(idx[bad][0])}, "
                                             f"but the file has {n_vertices} vertices")
                    srt = np.sort(idx, axis=1)
                    distinct = 1 + (np.diff(srt, axis=1) != 0).sum(axis=1)
                    return FaceCount(n, int(np.maximum(distinct - 2, 0).sum()), n * (k0 - 2))
        for f in range(n):  # any other layout: record by record
            for i, p in enumerate(props):
                if len(p) == 2:
                    pos += size[p[0]]
                    continue
                if pos + size[p[0]] > len(data):
                    raise short
                k = struct.unpack_from(order + PLY_TYPES[p[0]], data, pos)[0]
                pos += size[p[0]]
                if pos + max(k, 0) * size[p[1]] > len(data):
                    raise short
                if i == which:
                    refs = list(struct.unpack_from(f"{order}{max(k, 0)}{PLY_TYPES[p[1]]}", data, pos))
                    _polygon(refs, counts, f, path)
                    _check_range(path, f, refs, 0, n_vertices)
                pos += max(k, 0) * size[p[1]]
        if name == b"face":
            break
    if pos > len(data):
        raise short
    return FaceCount(*counts)


def _faces(elements: list) -> int:
    return next((n for name, n, _ in elements if name == b"face"), 0)


def _count_off(path: Path) -> FaceCount | None:
    with open(path, "rb") as fh:
        lines = [ln.split(b"#", 1)[0].strip() for ln in fh.read().splitlines()]
    lines = [ln for ln in lines if ln]
    if not lines or not lines[0].startswith(b"OFF"):
        return None
    head = lines[0][3:].split() or (lines[1].split() if len(lines) > 1 else [])
    rest = lines[1:] if lines[0][3:].split() else lines[2:]
    try:
        nv, nf = int(head[0]), int(head[1])
    except (IndexError, ValueError):
        return None
    return _count_listed_faces(path, rest[nv:], nf, nv)


def _count_stl(path: Path) -> FaceCount | None:
    with open(path, "rb") as fh:
        data = fh.read()
    if data[:5].lower() == b"solid" and b"facet" in data[:4096]:
        n = data.count(b"facet normal")
    elif len(data) >= 84:
        n = int.from_bytes(data[80:84], "little")
    else:
        return None
    return FaceCount(n, n, n)


def _count_gltf(path: Path) -> FaceCount | None:
    """The triangles of every mesh instance a glTF's scene reaches (points and lines are no faces)."""
    with open(path, "rb") as fh:
        data = fh.read()
    if data[:4] == b"glTF":  # GLB: header, then the JSON chunk
        n = int.from_bytes(data[12:16], "little")
        data = data[20 : 20 + n]
    try:
        doc = json.loads(data)
        acc, meshes, nodes = doc.get("accessors", []), doc.get("meshes", []), doc.get("nodes", [])

        def mesh_triangles(m: int) -> int:
            total = 0
            for prim in meshes[m]["primitives"]:
                mode = prim.get("mode", 4)
                a = prim["indices"] if "indices" in prim else prim["attributes"]["POSITION"]
                count = int(acc[a]["count"])
                total += count // 3 if mode == 4 else max(count - 2, 0) if mode in (5, 6) else 0
            return total

        normals = any("NORMAL" in p.get("attributes", {}) for m in meshes for p in m.get("primitives", []))
        if "scenes" in doc:
            stack = list(doc["scenes"][doc.get("scene", 0)].get("nodes", []))
            tris, visits = 0, 0
            while stack and visits < 100_000:
                node = nodes[stack.pop()]
                visits += 1
                if "mesh" in node:
                    tris += mesh_triangles(node["mesh"])
                stack.extend(node.get("children", []))
        else:  # no scene says what to show: every mesh counts
            tris = sum(mesh_triangles(m) for m in range(len(meshes)))
    except (ValueError, KeyError, TypeError, IndexError, AttributeError, RecursionError):
        return None  # not what glTF says: Open3D's reader has its say
    return FaceCount(tris, tris, tris, normals)


def count_faces(path: Path) -> FaceCount | None:
    """The faces a mesh file declares, counted from its text or header; None where we cannot tell."""
    ext = path.suffix.lower()
    counter = {".obj": _count_obj, ".ply": _count_ply, ".off": _count_off, ".stl": _count_stl,
               ".gltf": _count_gltf, ".glb": _count_gltf}.get(ext)
    try:
        return counter(path) if counter else None
    except OSError as exc:
        raise WorkbenchError(f"mesh file '{path}': cannot read: {exc}") from None


@contextmanager
def _library_output(said: list[str]) -> Iterator[None]:
    """What C and C++ code prints on stdout and stderr meanwhile (Open3D's warnings, RPly's), kept in
    `said` instead: a bad mesh file is one line from us, not theirs. Other lines are passed on."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    text = io.StringIO()  # Open3D's log goes through Python's sys.stdout; RPly writes on fd 2
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 1)
        os.dup2(tmp.fileno(), 2)
        try:
            with redirect_stdout(text), redirect_stderr(text):
                yield
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            tmp.seek(0)
            for line in (text.getvalue() + tmp.read().decode(errors="replace")).splitlines():
                line = re.sub(r"\x1b\[[0-9;]*m", "", line).strip()
                if line.startswith(("[Open3D", "RPly")):
                    said.append(line)
                elif line:
                    print(line, file=sys.stderr)


def _read_triangles(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, str]:
    """(vertices, triangles, vertex normals or None, Open3D's first complaint or "") of every mesh
    in a file, read by Open3D."""
    o3d = _o3d()
    said: list[str] = []
    try:
        with _library_output(said), o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Warning):
            if path.suffix.lower() in NATIVE_FORMATS:
                tm = o3d.t.io.read_triangle_mesh(str(path))
                model = None
            else:
                model = o3d.io.read_triangle_model(str(path))
    except Exception as exc:  # noqa: BLE001 (Open3D raises RuntimeError, IndexError, ... on a bad file)
        said.append((str(exc).strip().splitlines() or [type(exc).__name__])[0])
        model, tm = None, None
    why = ([re.sub(r"^\[Open3D [A-Z]+\]\s*", "", x) for x in said if "Aborted by user" not in x] or [""])[0]
    empty = np.zeros((0, 3)), np.zeros((0, 3), np.int64), None, why
    if model is None:
        if tm is None or "positions" not in tm.vertex or "indices" not in tm.triangle:
            return empty
        v = tm.vertex.positions.numpy().astype(np.float64)
        n = tm.vertex.normals.numpy().astype(np.float64) if "normals" in tm.vertex else None
        return v, tm.triangle.indices.numpy().astype(np.int64).reshape(-1, 3), n, why
    vs, fs, ns, base = [], [], [], 0
    for m in model.meshes:
        v = np.asarray(m.mesh.vertices, np.float64)
        vs.append(v)
        fs.append(np.asarray(m.mesh.triangles, np.int64).reshape(-1, 3) + base)
        ns.append(np.asarray(m.mesh.vertex_normals, np.float64) if m.mesh.has_vertex_normals() else np.zeros_like(v))
        base += len(v)
    if not vs:
        return empty
    return np.concatenate(vs), np.concatenate(fs), np.concatenate(ns), why


def _weld(v: np.ndarray, f: np.ndarray, n: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """One vertex per position (and per file normal, where the file gives normals: its creases stay).

    Readers split a vertex wherever its texture coordinates or normals differ between faces; the
    workbench shades from the geometry (normals are computed as for the primitives), so a texture
    seam must not become a crease. First occurrences keep their order."""
    key = v if n is None else np.concatenate([v, np.round(n, 6)], axis=1)
    key = np.ascontiguousarray(key + 0.0)  # -0.0 becomes 0.0: the same position
    rows = key.view(np.dtype((np.void, key.dtype.itemsize * key.shape[1]))).ravel()  # one sortable item per row
    _, first, inv = np.unique(rows, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return v[first[order]], rank[inv.reshape(-1)][f]


def read_mesh_file(path: Path, tbl: Table) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3) float64, triangles (F, 3) int64) of a mesh file: every face it holds,
    polygons triangulated, every mesh of a glTF/GLB merged; a face lost is a one-line error."""
    where = {"file": tbl.file, "field": tbl.path("mesh")}
    if path.is_dir():
        raise WorkbenchError(f"mesh file '{path}' is a folder", **where)
    try:
        declared = count_faces(path)
        v, f, n, said = _read_triangles(path)
    except WorkbenchError as exc:
        raise WorkbenchError(str(exc), **where) from None
    if len(v) and len(f):
        bad = (f < 0) | (f >= len(v))
        if bad.any():
            raise WorkbenchError(f"mesh file '{path}': a face refers to vertex {int(f[bad][0])}, but the file has "
                                 f"{len(v)} vertices", **where)
    if len(f) == 0:
        said = f"Open3D: {said.rstrip('.')}" if said else ""
        if declared is not None and declared.hi > 0:
            raise WorkbenchError(f"mesh file '{path}': none of its {declared.faces} face"
                                 + ("s" if declared.faces != 1 else "") + " could be read"
                                 + (f" ({said})" if said else ""), **where)
        raise WorkbenchError(f"mesh file '{path}' has no triangles (unreadable or empty" + (f"; {said})" if said else ")"),
                             **where)
    if declared is not None and not declared.lo <= len(f) <= declared.hi:
        lost = declared.lo - len(f)
        faces = f"{declared.faces} face" + ("s" if declared.faces != 1 else "")
        what = (f"{lost} of the {declared.lo} triangles its {faces} make could not be read (Open3D cannot split "
                "a polygon that is not planar or not simple: split it into triangles)" if lost > 0 else
                f"Open3D read {len(f)} triangles, more than the {declared.hi} its {faces} make")
        raise WorkbenchError(f"mesh file '{path}': {what}", **where)
    if not np.all(np.isfinite(v)):
        raise WorkbenchError(f"mesh file '{path}' has non-finite vertex coordinates", **where)
    keep_normals = n is not None and declared is not None and declared.declares_normals and np.all(np.isfinite(n))
    return _weld(v, f, n if keep_normals else None)


def load_mesh(spec: str, tbl: Table, base: Path | None) -> Mesh:
    """A primitive by name, or a mesh file read with Open3D (relative to the scene file)."""
    o3d = _o3d()
    what = "mesh"
    if spec in PRIMITIVES:
        m = _primitive(spec, tbl)
        v = np.asarray(m.vertices, np.float64)
        f = np.asarray(m.triangles, np.int64)
    else:
        path = Path(spec)
        if not path.is_absolute() and base is not None:
            path = base / path
        if not path.exists():
            raise WorkbenchError(f"mesh file '{path}' not found", file=tbl.file, field=tbl.path("mesh"))
        v, f = read_mesh_file(path, tbl)
        what = f"mesh file '{path}'"
        m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(f))
    if not np.all(np.isfinite(v)):
        raise WorkbenchError("mesh has non-finite vertices", file=tbl.file, field=tbl.path("mesh"))
    extent = float(np.abs(v).max()) if v.size else 0.0
    if extent > MAX_MESH_COORD:  # float32 vertices overflow, or lose the shape (object scale cannot help)
        sizes = {"plane": ["size"], "box": ["size"], "lathe": ["profile"]}.get(spec,
                                                                                ["radius", "height", "tube_radius"])
        key = next((k for k in sizes if spec in PRIMITIVES and tbl.has(k)), "mesh")
        raise WorkbenchError(f"{what}{':' if what != 'mesh' else ''} coordinates reach {extent:.3g} "
                             f"(at most {MAX_MESH_COORD:g})", file=tbl.file,
                             field=tbl.path(key))
    # Degenerate (zero-area) triangles are dropped: they can never be hit and their normal is undefined.
    area2 = np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    f = f[area2 > 1e-12 * max(1.0, extent) ** 2]
    if len(f) == 0:
        raise WorkbenchError(f"{what} has only degenerate triangles", file=tbl.file, field=tbl.path("mesh"))
    m.triangles = o3d.utility.Vector3iVector(f)
    m.compute_vertex_normals()
    n = np.asarray(m.vertex_normals, np.float64)
    return Mesh(v.astype(np.float32), n.astype(np.float32), f.astype(np.int32))


MAX_PARAM = 1e6  # any material parameter (a bump of 1e20 overflows the shaders' float32)
# Parameters that divide (smoothstep's edge width): 0 gives 0/0 on a regular jitter-free grid.
PARAM_LO = {("voronoi", "groove"): 1e-6}


def _check_object_range(ot: Table, mat: str, params: np.ndarray, mesh: Mesh, scale: float,
                        info: MaterialInfo | None = None) -> None:
    """Refuse what float32 shading cannot represent (NaN in the kernels otherwise), and a user
    shader's parameters outside the ranges its file declares."""
    info = info if info is not None else MATERIALS[mat]
    names = [n for n, _ in info.params]
    for i, name in enumerate(names):
        lo, hi = info.ranges[i] if info.ranges else (PARAM_LO.get((mat, name), -MAX_PARAM), MAX_PARAM)
        if not lo <= float(params[i]) <= hi:
            declared = f" (declared in {info.source})" if info.source else ""
            raise WorkbenchError(f"must lie in [{lo:g}, {hi:g}]{declared}, got {float(params[i]):g}",
                                 file=ot.file, field=ot.path(f"params.{name}"))
    extent = float(np.abs(mesh.vertices).max())
    if extent * scale > MAX_COORD:
        raise WorkbenchError(f"object reaches {extent * scale:.3g} world units from its origin (at most {MAX_COORD:g})",
                             file=ot.file, field=ot.path("scale" if ot.has("scale") else "mesh"))
    if info.source is None and "scale" in names and abs(float(params[names.index("scale")])) * extent > MAX_PATTERN:
        raise WorkbenchError(f"pattern too fine for an object this large: scale × extent = "
                             f"{abs(float(params[names.index('scale')])) * extent:.3g} (at most {MAX_PATTERN:g})",
                             file=ot.file, field=ot.path("params.scale"))


# }}}


@dataclass
class SceneObject:
    name: str
    mesh: Mesh
    material: str
    params: np.ndarray  # (8,) float32, material parameters in the order of MATERIALS
    rest: np.ndarray  # 4×4 object->world at rest
    motion: Motion
    user: MaterialInfo | None = None  # a user shader's (material is then its file, "stripes.cl")
    deform: Any = None  # a deforming mesh's vertex animation (workbench/deform.py), None: rigid

    @property
    def info(self) -> MaterialInfo:
        """The material's id, parameters and shininess (built-in or user shader)."""
        return self.user if self.user is not None else MATERIALS[self.material]


@dataclass
class Light:
    position: np.ndarray
    color: np.ndarray
    motion: Motion
    switch_on_frame: int | None = None  # off (colour 0, ambient only) before this frame


@dataclass
class Camera:
    eye: np.ndarray
    target: np.ndarray
    up: np.ndarray
    fov_y: float
    motion: Motion


@dataclass
class Scene:
    name: str
    objects: list[SceneObject]
    lights: list[Light]
    camera: Camera
    background: np.ndarray
    ambient: float
    source: Any = None  # the file path or "<dict>"
    raw: dict[str, Any] = field(default_factory=dict)
    _rc_cache: tuple[int, Any] | None = None
    # view(t) and frame_record(t, w, h), which every method asks for several times per frame
    # (amortized: 13 views, ~4 ms at 512×384): pure functions of t, kept read-only.
    _memo: dict[tuple, Any] = field(default_factory=dict, repr=False, compare=False)
    events: list[tuple[int, str]] = field(default_factory=list)  # [scene] events: (frame, kind)
    # The user shader files the objects name (workbench/user_shaders.py), id USER_BASE + index.
    user_shaders: list[UserShader] = field(default_factory=list)

    # {{{ loading

    @staticmethod
    def load(path: str | Path) -> "Scene":
        p = Path(path)
        return Scene.from_dict(read_table(p), file=p, base=p.parent)

    @staticmethod
    def from_dict(data: dict[str, Any], file: object = "<dict>", base: Path | None = None) -> "Scene":
        root = Table(data, file)
        root.reject_unknown({"scene", "camera", "objects", "lights"})
        head = root.table("scene", default={}) or Table({}, file, "scene")
        head.reject_unknown({"name", "background", "ambient", "dynamic_shading", "events"})
        cam_t = root.table("camera")
        camera = Scene.parse_camera(cam_t)
        objects = []
        shaders: dict[Path, int] = {}  # user shader file -> index in user_list
        user_list: list[UserShader] = []
        for ot in root.list_of_tables("objects", min_len=1):
            ot.reject_unknown(
                {"name", "mesh", "size", "radius", "tube_radius", "height", "resolution", "profile", "segments",
                 "material", "params", "translate", "rotate_deg", "scale", "motion"} | deform.OBJECT_KEYS
            )
            mat = ot.str("material")
            user = None
            if user_shaders.is_user_shader(mat):
                shader = user_shaders.load(mat, base, file, ot.path("material"))
                k = shaders.setdefault(shader.path, len(user_list))
                if k == len(user_list):
                    user_list.append(shader)
                user = user_list[k].info(k)
            elif mat not in MATERIALS:
                raise WorkbenchError(
                    f"unknown shader '{mat}' (one of {', '.join(sorted(MATERIALS))}, or a user shader file "
                    f"'NAME.cl')", file=file, field=ot.path("material")
                )
            params = material_params(mat, ot.table("params", default={}), user)
            rest = np.eye(4)
            s = ot.num("scale", default=1.0, lo=1e-9)
            rest[:3, :3] = euler_matrix(ot.vec("rotate_deg", 3, default=[0, 0, 0])) * s
            rest[:3, 3] = ot.vec("translate", 3, default=[0, 0, 0])
            mesh, deformer = deform.load_object_mesh(ot, base)  # a plain mesh, or a deforming one
            _check_object_range(ot, mat, params, mesh, s, user)
            objects.append(
                SceneObject(
                    name=ot.str("name", default=f"object{len(objects)}"),
                    mesh=mesh,
                    material=mat,
                    params=params,
                    rest=rest,
                    motion=Motion.parse(ot.table("motion", default=None), "object"),
                    user=user,
                    deform=deformer,
                )
            )
        lights = []
        for lt in root.list_of_tables("lights", default=[]):
            lt.reject_unknown({"position", "color", "motion", "switch_on_frame"})
            if np.abs(lt.vec("color", 3, default=[1, 1, 1])).max() > MAX_PARAM:
                raise WorkbenchError(f"must lie within ±{MAX_PARAM:g}", file=file, field=lt.path("color"))
            lights.append(
                Light(lt.vec("position", 3), lt.vec("color", 3, default=[1, 1, 1]),
                      Motion.parse(lt.table("motion", default=None), "light"),
                      lt.int("switch_on_frame", lo=0) if lt.has("switch_on_frame") else None)
            )
        if len(lights) > 1:
            raise WorkbenchError("at most one light is supported", file=file, field="lights")
        if not lights:  # a headlight-free default: one white light above the camera
            lights.append(Light(camera.eye + np.array([0.0, 2.0, 0.0]), np.ones(3), Motion("light", "static", {})))
        bg = head.vec("background", 3, default=[0.05, 0.05, 0.08])
        if np.abs(bg).max() > MAX_PARAM:  # kernels hold colours in float32
            raise WorkbenchError(f"must lie within ±{MAX_PARAM:g}", file=file, field=head.path("background"))
        scene = Scene(
            name=head.str("name", default=Path(str(file)).stem),
            objects=objects,
            lights=lights,
            camera=camera,
            background=bg,
            ambient=head.num("ambient", default=0.15, lo=0.0, hi=1.0),
            source=file,
            raw=data,
            user_shaders=user_list,
        )
        if head.has("dynamic_shading"):
            scene._dynamic_override = head.bool("dynamic_shading")
        for et in head.list_of_tables("events", default=[]):
            et.reject_unknown({"frame", "kind"})
            scene.events.append((et.int("frame", lo=0), et.str("kind", choices=EVENT_KINDS)))
        return scene

    @staticmethod
    def parse_camera(cam_t: Table) -> Camera:
        cam_t.reject_unknown({"eye", "target", "up", "fov_y", "motion"})
        eye = cam_t.vec("eye", 3)
        target = cam_t.vec("target", 3)
        if np.linalg.norm(target - eye) < 1e-9:
            raise WorkbenchError("eye and target coincide", file=cam_t.file, field=cam_t.path("target"))
        up = cam_t.vec("up", 3, default=[0, 1, 0], nonzero=True)
        if np.linalg.norm(np.cross(target - eye, up)) < 1e-9 * np.linalg.norm(target - eye):
            raise WorkbenchError("up is parallel to the view direction", file=cam_t.file, field=cam_t.path("up"))
        return Camera(eye, target, up, cam_t.num("fov_y", default=40.0, lo=1.0, hi=170.0),
                      Motion.parse(cam_t.table("motion", default=None), "camera"))

    def with_camera(self, cam_t: Table) -> "Scene":
        """The same scene seen along another camera path (a session may override the camera)."""
        data = dict(self.raw)
        data["camera"] = cam_t.data
        out = Scene(self.name, self.objects, self.lights, Scene.parse_camera(cam_t), self.background,
                    self.ambient, self.source, data)
        if hasattr(self, "_dynamic_override"):
            out._dynamic_override = self._dynamic_override
        out.events = list(self.events)
        out.user_shaders = list(self.user_shaders)
        return out

    # }}}

    # {{{ frame t as a pure function

    def _in_range(self, p: np.ndarray, t: float, what: str, field_name: str) -> np.ndarray:
        """A position at frame t, refused (one-line error) where float32 kernels cannot represent it."""
        if not (np.all(np.isfinite(p)) and float(np.abs(p).max()) <= MAX_COORD):
            raise WorkbenchError(f"{what} leaves the representable range at frame {t:g} "
                                 f"(|coordinate| at most {MAX_COORD:g})", file=self.source, field=field_name)
        return p

    def object_to_world(self, o: int, t: float) -> np.ndarray:
        obj = self.objects[o]
        if obj.motion.type == "rotate":
            # `rotate` spins the object about its own (object-space) center: conjugate by the rest pose.
            m = obj.rest @ obj.motion.rigid(t)
        else:
            m = obj.motion.rigid(t) @ obj.rest
        self._in_range(m[:3, 3], t, f"object '{obj.name}'", f"objects[{o}].motion")
        return m

    def light_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        light = self.lights[0]
        m = light.motion.rigid(t)
        pos = self._in_range(m[:3, :3] @ light.position + m[:3, 3], t, "the light", "lights[0].position")
        if light.switch_on_frame is not None and t < light.switch_on_frame:
            return pos, np.zeros(3)  # not switched on yet: ambient only
        return pos, light.color

    def _remember(self, key: tuple, value: Any) -> Any:
        if len(self._memo) >= 256:
            self._memo.clear()
        for a in value if isinstance(value, tuple) else (value,):
            a.flags.writeable = False
        self._memo[key] = value
        return value

    def view(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(world->camera 3×4 in OpenCV axes: x right, y down, z forward; eye position)."""
        hit = self._memo.get(("view", t))
        return hit if hit is not None else self._remember(("view", t), self._view(t))

    def _view(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        c = self.camera
        eye, target, up = c.motion.camera(t, c.eye, c.target, c.up)
        self._in_range(eye, t, "the camera", "camera.eye")
        fwd = target - eye
        if not np.linalg.norm(fwd) >= 1e-9:  # also NaN
            raise WorkbenchError(f"eye and target coincide at frame {t:g}", file=self.source, field="camera.target")
        fwd = fwd / np.linalg.norm(fwd)
        right = np.cross(fwd, up)
        nr = np.linalg.norm(right)
        if nr < 1e-9:
            raise WorkbenchError(f"camera looks along its up vector at frame {t}", file=self.source, field="camera.up")
        right /= nr
        down = np.cross(fwd, right)
        r = np.stack([right, down, fwd])
        return np.concatenate([r, (-r @ eye)[:, None]], axis=1), eye

    def intrinsics(self, width: int, height: int) -> np.ndarray:
        fy = 0.5 * height / math.tan(math.radians(self.camera.fov_y) / 2)
        return np.array([[fy, 0, width / 2], [0, fy, height / 2], [0, 0, 1]])

    def frame_record(self, t: float, width: int, height: int) -> np.ndarray:
        """Everything a kernel needs to know about frame t, as float4 rows (FRAME_LAYOUT)."""
        key = ("record", t, width, height)
        hit = self._memo.get(key)
        return hit if hit is not None else self._remember(key, self._frame_record(t, width, height))

    def _frame_record(self, t: float, width: int, height: int) -> np.ndarray:
        n = len(self.objects)
        L = FRAME_LAYOUT
        rec = np.zeros((L["FR_OBJ"] + L["FR_OBJ_STRIDE"] * n, 4), np.float64)
        w2c, eye = self.view(t)
        k = self.intrinsics(width, height)
        rec[0:3] = w2c
        rec[L["FR_INTR"]] = [k[0, 0], k[1, 1], k[0, 2], k[1, 2]]
        rec[L["FR_EYE"], :3] = eye
        lp, lc = self.light_at(t)
        rec[L["FR_LIGHT"], :3] = lp
        rec[L["FR_LIGHT_COLOR"], :3] = lc
        rec[L["FR_LIGHT_COLOR"], 3] = self.ambient
        rec[L["FR_BACKGROUND"], :3] = self.background
        for o in range(n):
            m = self.object_to_world(o, t)
            base = L["FR_OBJ"] + L["FR_OBJ_STRIDE"] * o
            rec[base : base + 3] = m[:3]
            rec[base + 3 : base + 6] = np.linalg.inv(m)[:3]
        if any(o.deform is not None for o in self.objects):  # one more "object" per deforming triangle
            rec = np.concatenate([rec, deform.slot_rows(self, t)])
        return rec.astype(np.float32)

    def raycasting_scene(self, t: int) -> Any:
        """Open3D RaycastingScene of the world-space meshes at frame t (geometry id = object index)."""
        if self._rc_cache is not None and self._rc_cache[0] == t:
            return self._rc_cache[1]
        o3d = _o3d()
        rc = o3d.t.geometry.RaycastingScene()
        for o, obj in enumerate(self.objects):
            m = self.object_to_world(o, t)
            if obj.deform is not None:  # the vertices at frame t (workbench/deform.py)
                vw = deform.world_vertices(self, o, t)
            else:
                vw = (obj.mesh.vertices.astype(np.float64) @ m[:3, :3].T + m[:3, 3]).astype(np.float32)
            gid = rc.add_triangles(o3d.core.Tensor(vw), o3d.core.Tensor(obj.mesh.triangles.astype(np.uint32)))
            assert gid == o, "Open3D geometry ids are expected in insertion order"
        self._rc_cache = (t, rc)
        return rc

    @property
    def dynamic_shading(self) -> bool:
        """Does shading at a fixed surface point change over time (§6)? Then residuals are needed."""
        if hasattr(self, "_dynamic_override"):
            return bool(self._dynamic_override)
        if any(not light.motion.is_static or light.switch_on_frame is not None for light in self.lights):
            return True
        if any(not o.motion.is_static or o.deform is not None for o in self.objects):
            return True  # a moving or deforming object turns under a fixed light
        view_dependent = any(o.info.specular(o.params) > 0 for o in self.objects)
        return view_dependent and not self.camera.motion.is_static

    def digest(self) -> str:
        """A stable hash of the scene data (for the ground-truth cache)."""
        blob = json.dumps(self.raw, sort_keys=True, default=str).encode()
        for obj in self.objects:
            blob += obj.mesh.vertices.tobytes() + obj.mesh.triangles.tobytes()
        blob += deform.digest(self)  # b"" for a rigid scene
        for shader in self.user_shaders:  # what a user shader computes is its source (none: as before)
            blob += b"user shader\0" + shader.spec.encode() + b"\0" + shader.source.encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    # }}}
