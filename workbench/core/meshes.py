"""Meshes: the primitives and the lathe generated with Open3D, and mesh files read with Open3D's
triangulating readers, with every face the file declares counted first (a face a file holds is
rendered or refused, never skipped) and coordinates checked."""

from __future__ import annotations

import io
import json
import os
import re
import struct
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager, redirect_stderr, redirect_stdout
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.errors import WorkbenchError
from workbench.core.schema import Table

PRIMITIVES = {"plane", "box", "sphere", "cylinder", "torus", "lathe"}
MAX_MESH_COORD = 1e17  # object space: MAX_COORD / the smallest object scale (1e-9)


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
        res = tbl.int("resolution", default=40, lo=3, hi=400)
        return o3d.geometry.TriangleMesh.create_cylinder(r, h, resolution=res)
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
        raise WorkbenchError(f"mesh file '{path}' has no triangles (unreadable or empty"
                             + (f"; {said})" if said else ")"), **where)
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


# }}}
