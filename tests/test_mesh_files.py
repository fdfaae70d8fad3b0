"""Mesh files: every face a file holds is rendered (polygons triangulated by Open3D's readers,
every mesh of a glTF/GLB merged), or the load fails with one line naming the file and its faces.

Each file is written here by a few lines of code, rendered through the real path (Scene, Renderer,
noaa on PoCL, 32×24) and compared with the same surface given as triangles in an OBJ."""

from __future__ import annotations

import base64
import json
import math
import struct
from pathlib import Path

import numpy as np
import pytest

from conftest import make_scene
from workbench.cli import main
from workbench.core.errors import WorkbenchError
from workbench.engine.methods import make_method
from workbench.engine.render import Renderer

W, H = 32, 24
CAMERA = {"eye": [0.4, 0.9, 4.0], "target": [0, 0, 0], "fov_y": 45}


# {{{ writing files


def grid(nx: int = 6, ny: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """A bump on a 3×2 sheet as (vertices, quads): curved, so vertex normals matter; coordinates are
    multiples of 1/16 in x and y (a translation by 0.5 stays exact in float32)."""
    x, y = np.meshgrid(np.arange(nx + 1) * 3 / nx - 1.5, np.arange(ny + 1) * 2 / ny - 1.0)
    z = 0.6 * np.exp(-(x ** 2 + y ** 2))
    v = np.stack([x, y, z], -1).reshape(-1, 3)
    i = np.arange(nx)[None, :] + (nx + 1) * np.arange(ny)[:, None]
    quads = np.stack([i, i + 1, i + nx + 2, i + nx + 1], -1).reshape(-1, 4)
    return v, quads


def fan(polys) -> np.ndarray:
    """Triangles of polygons, fanned from each one's first vertex (how Open3D splits a convex quad)."""
    return np.array([[p[0], p[k], p[k + 1]] for p in polys for k in range(1, len(p) - 1)])


def smooth_normals(v: np.ndarray, tris: np.ndarray) -> np.ndarray:
    n = np.zeros_like(v)
    for a, b, c in tris:
        n[[a, b, c]] += np.cross(v[b] - v[a], v[c] - v[a])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def write_obj(path: Path, v, faces, normals=None, uvs=False) -> Path:
    """faces: lists of 0-based vertex indices; normals: one per vertex (`f a//a`); uvs: a texture
    coordinate per face corner (so a reader splits every vertex between faces)."""
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in np.asarray(v, np.float64).tolist()]
    if normals is not None:
        lines += [f"vn {x!r} {y!r} {z!r}" for x, y, z in np.asarray(normals, np.float64).tolist()]
    corner = 0
    for f in faces:
        refs = []
        for i in f:
            if uvs:
                lines.append(f"vt {(corner * 0.37) % 1!r} {(corner * 0.61) % 1!r}")
                corner += 1
                refs.append(f"{i + 1}/{corner}" + (f"/{i + 1}" if normals is not None else ""))
            else:
                refs.append(f"{i + 1}//{i + 1}" if normals is not None else f"{i + 1}")
        lines.append("f " + " ".join(refs))
    path.write_text("\n".join(lines) + "\n")
    return path


def write_ply(path: Path, v, faces, binary: bool = False) -> Path:
    head = (f"ply\nformat {'binary_little_endian' if binary else 'ascii'} 1.0\nelement vertex {len(v)}\n"
            "property float x\nproperty float y\nproperty float z\n"
            f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n")
    if binary:
        body = np.asarray(v, "<f4").tobytes() + b"".join(struct.pack(f"<B{len(f)}i", len(f), *f) for f in faces)
        path.write_bytes(head.encode() + body)
    else:
        path.write_text(head + "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in np.asarray(v, np.float32).tolist())
                        + "".join(f"{len(f)} " + " ".join(map(str, f)) + "\n" for f in faces))
    return path


def write_gltf(path: Path, meshes, nodes) -> Path:
    """glTF 2.0 (JSON with an embedded buffer) or, for a .glb path, its binary form. meshes: one
    (vertices, triangles) per mesh; nodes: glTF node dicts, all in the one scene."""
    blob, views, accessors, out_meshes = b"", [], [], []
    for v, tris in meshes:
        prim = {"mode": 4}
        for name, arr, target, kind, ctype in (("POSITION", np.asarray(v, "<f4"), 34962, "VEC3", 5126),
                                               ("indices", np.asarray(tris, "<u4").ravel(), 34963, "SCALAR", 5125)):
            views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": arr.nbytes, "target": target})
            blob += arr.tobytes()
            acc = {"bufferView": len(views) - 1, "componentType": ctype, "count": len(arr), "type": kind}
            if kind == "VEC3":
                acc.update(min=arr.min(0).tolist(), max=arr.max(0).tolist())
            accessors.append(acc)
            if name == "POSITION":
                prim["attributes"] = {"POSITION": len(accessors) - 1}
            else:
                prim["indices"] = len(accessors) - 1
        out_meshes.append({"primitives": [prim]})
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": list(range(len(nodes)))}], "nodes": nodes,
           "meshes": out_meshes, "accessors": accessors, "bufferViews": views}
    if path.suffix == ".glb":
        doc["buffers"] = [{"byteLength": len(blob)}]
        js = json.dumps(doc).encode()
        js += b" " * (-len(js) % 4)
        blob += b"\0" * (-len(blob) % 4)
        out = struct.pack("<4sII", b"glTF", 2, 12 + 8 + len(js) + 8 + len(blob))
        path.write_bytes(out + struct.pack("<I4s", len(js), b"JSON") + js + struct.pack("<I4s", len(blob), b"BIN\0")
                         + blob)
    else:
        doc["buffers"] = [{"byteLength": len(blob),
                           "uri": "data:application/octet-stream;base64," + base64.b64encode(blob).decode()}]
        path.write_text(json.dumps(doc))
    return path


# }}}


def render(path: Path, gpu) -> tuple[np.ndarray, object]:
    """noaa's frame 0 at 32×24 of a scene holding just this mesh file (wood, turned to the camera)."""
    sc = make_scene([{"name": "m", "mesh": str(path), "material": "wood", "params": {"scale": 2.0}}], CAMERA)
    m = make_method("noaa", Renderer(sc, W, H, gpu))
    color = m.render(0).color
    assert np.isfinite(color).all()
    return color, sc.objects[0].mesh


def assert_same_image(img: np.ndarray, ref: np.ndarray, exact: bool = True) -> None:
    bg = np.all(np.abs(ref - ref[0, 0]) < 1e-6, axis=-1)
    assert 0.2 < 1 - bg.mean() < 0.95, "the surface covers part of the frame"
    if exact:
        np.testing.assert_array_equal(img, ref)
    else:  # another triangulation of a planar polygon: the hits move by float rounding only
        diff = np.abs(img - ref).max(axis=-1)
        assert diff.max() < 2e-3 and (diff > 1e-5).mean() < 0.02, (diff.max(), (diff > 1e-5).mean())


@pytest.fixture(scope="module")
def reference(gpu, tmp_path_factory):
    """The bump sheet as triangles (an OBJ without normals), rendered."""
    v, quads = grid()
    path = write_obj(tmp_path_factory.mktemp("ref") / "triangles.obj", v, fan(quads))
    img, mesh = render(path, gpu)
    assert len(mesh.triangles) == 2 * len(quads)
    return img


def test_quad_obj(gpu, tmp_path, reference):
    """An OBJ of quads only (the legacy reader loaded none of them) renders as its triangles do."""
    v, quads = grid()
    img, mesh = render(write_obj(tmp_path / "quads.obj", v, quads), gpu)
    assert len(mesh.triangles) == 2 * len(quads)
    assert_same_image(img, reference)


def test_mixed_triangles_and_quads_obj(gpu, tmp_path, reference):
    """Half the sheet's quads given as two triangles, the rest as quads: every face is there."""
    v, quads = grid()
    faces = [list(t) for q in quads[::2] for t in fan([q])] + [list(q) for q in quads[1::2]]
    img, mesh = render(write_obj(tmp_path / "mixed.obj", v, faces), gpu)
    assert len(mesh.triangles) == 2 * len(quads)
    assert_same_image(img, reference)


def test_obj_with_normals(gpu, tmp_path, reference):
    """Smooth normals in the file (`f a//a`): the same vertices and the same image."""
    v, quads = grid()
    img, mesh = render(write_obj(tmp_path / "normals.obj", v, quads, normals=smooth_normals(v, fan(quads))), gpu)
    assert len(mesh.vertices) == len(v)
    assert_same_image(img, reference)


def test_obj_with_uvs(gpu, tmp_path, reference):
    """A texture coordinate per face corner splits every vertex in the reader; the workbench shades
    from the geometry, so the seams are welded back: the same vertices and image as without UVs."""
    v, quads = grid()
    img, mesh = render(write_obj(tmp_path / "uvs.obj", v, quads, uvs=True), gpu)
    assert len(mesh.vertices) == len(v) and len(mesh.triangles) == 2 * len(quads)
    assert_same_image(img, reference)


def test_file_normals_keep_creases(tmp_path):
    """Where the file gives one vertex two normals (a crease), it stays two vertices."""
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 1, 1], [0, 0, 1]], float)
    normals = np.array([[0, 0, 1], [-1, 0, 0]], float)
    text = "".join(f"v {x} {y} {z}\n" for x, y, z in v) + "vn 0 0 1\nvn -1 0 0\n"
    text += "f 1//1 2//1 3//1 4//1\nf 1//2 4//2 5//2 6//2\n"
    (tmp_path / "crease.obj").write_text(text)
    mesh = make_scene([{"mesh": str(tmp_path / "crease.obj"), "material": "wood"}], CAMERA).objects[0].mesh
    assert len(mesh.vertices) == 8 and len(mesh.triangles) == 4  # the shared edge's 2 vertices, twice
    for n in normals:  # computed from the faces' winding (the file's normals only say where the crease is)
        assert np.sum(np.all(np.abs(np.abs(mesh.normals) - np.abs(n)) < 1e-6, axis=1)) == 4, (n, mesh.normals)


@pytest.mark.parametrize("binary", [False, True], ids=["ascii", "binary"])
def test_ply_with_quads(gpu, tmp_path, reference, binary):
    v, quads = grid()
    img, mesh = render(write_ply(tmp_path / "quads.ply", v, quads.tolist(), binary=binary), gpu)
    assert len(mesh.triangles) == 2 * len(quads)
    assert_same_image(img, reference)


def test_ngon_obj(gpu, tmp_path):
    """Planar n-gons, convex and concave (a 9-gon and a 12-point star): Open3D splits each into
    n - 2 triangles that cover it, as a fan from its centre does."""
    th = np.arange(9) * 2 * math.pi / 9
    nine = np.c_[0.9 * np.cos(th) - 0.8, 0.9 * np.sin(th), np.zeros(9)]
    th = np.arange(12) * 2 * math.pi / 12
    r = np.where(np.arange(12) % 2 == 0, 1.0, 0.45)
    star = np.c_[r * np.cos(th) + 1.0, r * np.sin(th), np.zeros(12)]
    v = np.vstack([nine, star])
    img, mesh = render(write_obj(tmp_path / "ngons.obj", v, [list(range(9)), list(range(9, 21))]), gpu)
    assert len(mesh.triangles) == 7 + 10
    centres = np.array([[-0.8, 0, 0], [1.0, 0, 0]])
    ref_v = np.vstack([v, centres])
    tris = [[21, i, (i + 1) % 9] for i in range(9)] + [[22, 9 + i, 9 + (i + 1) % 12] for i in range(12)]
    ref, _ = render(write_obj(tmp_path / "ngons_fanned.obj", ref_v, tris), gpu)
    assert_same_image(img, ref, exact=False)


@pytest.mark.parametrize("ext", ["gltf", "glb"])
def test_gltf_with_several_meshes(gpu, tmp_path, ext):
    """Three meshes, one of them used by two nodes, each node with its own translation: all four
    instances are rendered, as the same triangles moved into place in one OBJ are."""
    v, quads = grid(4, 2)
    tris = fan(quads)
    small = v * 0.5
    box_v = np.array([[x, y, z] for z in (0, 0.5) for y in (0, 0.5) for x in (0, 0.5)])
    box_t = np.array([[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
                      [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]])
    meshes = [(v, tris), (small, tris), (box_v, box_t)]
    nodes = [{"mesh": 0, "translation": [0, -0.5, 0]}, {"mesh": 1, "translation": [-1.0, 0.75, 0.5]},
             {"mesh": 1, "translation": [1.0, 0.75, 0.5]}, {"mesh": 2, "translation": [-0.25, -0.25, 1.0]}]
    img, mesh = render(write_gltf(tmp_path / f"several.{ext}", meshes, nodes), gpu)
    assert len(mesh.triangles) == 3 * len(tris) + 12
    parts, faces, base = [], [], 0
    for node in nodes:
        mv, mt = meshes[node["mesh"]]
        parts.append(mv + node["translation"])
        faces += (mt + base).tolist()
        base += len(mv)
    ref, _ = render(write_obj(tmp_path / "several.obj", np.vstack(parts), faces), gpu)
    assert_same_image(img, ref)


def test_quad_only_obj_through_workbench_run(tmp_path, capsys):
    """`workbench run` on a scene whose only object is a quad-only OBJ: exit 0 and every report."""
    v, quads = grid()
    write_obj(tmp_path / "quads.obj", v, quads)
    (tmp_path / "scene.toml").write_text('[camera]\neye = [0.4, 0.9, 4.0]\ntarget = [0, 0, 0]\n\n'
                                         '[[objects]]\nmesh = "quads.obj"\nmaterial = "wood"\n')
    out = tmp_path / "out"
    rc = main(["run", str(tmp_path / "scene.toml"), "--out", str(out), "--quiet", "--size", "16x12", "--frames", "1",
               "--gt-samples", "4", "--methods", "noaa"])
    assert rc == 0, capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["methods"]["noaa"]["psnr_mean"] is not None


# {{{ faces that cannot be read: one line naming the file and its faces


def load_error(path: Path) -> str:
    with pytest.raises(WorkbenchError) as exc:
        make_scene([{"mesh": str(path), "material": "wood"}], CAMERA)
    msg = str(exc.value)
    assert "\n" not in msg and "field 'objects[0].mesh'" in msg and path.name in msg, msg
    return msg


def test_polygon_open3d_cannot_split(tmp_path):
    """A self-intersecting pentagram among good quads: Open3D drops one of its 3 triangles. Loading
    it is an error that says so, not a render with a face missing."""
    v, quads = grid()
    th = np.arange(5) * 4 * math.pi / 5
    star = np.c_[np.cos(th), np.sin(th), np.full(5, 1.0)]
    faces = [list(q) for q in quads] + [list(range(len(v), len(v) + 5))]
    msg = load_error(write_obj(tmp_path / "star.obj", np.vstack([v, star]), faces))
    assert f"1 of the {2 * len(quads) + 3} triangles its {len(quads) + 1} faces make could not be read" in msg, msg


def test_ply_polygon_open3d_cannot_split(tmp_path):
    """Open3D's PLY reader reads nothing when one polygon cannot be split: an error naming the faces."""
    v, quads = grid()
    faces = quads.tolist() + [[0, 1, 1, 2]]
    msg = load_error(write_ply(tmp_path / "bad.ply", v, faces))
    assert f"none of its {len(faces)} faces could be read" in msg, msg


@pytest.mark.parametrize("fmt", ["obj", "ply"])
def test_face_with_two_vertices(tmp_path, fmt):
    """A face of two vertices (the PLY reader makes a stray triangle of it) is an error naming the face."""
    v, quads = grid()
    faces = quads.tolist()[:3] + [[0, 1]] + quads.tolist()[3:]
    path = write_obj(tmp_path / "two.obj", v, faces) if fmt == "obj" else write_ply(tmp_path / "two.ply", v, faces)
    assert "face 4 has 2 vertices" in load_error(path)


def test_face_refers_to_missing_vertex(tmp_path):
    v, quads = grid()
    msg = load_error(write_ply(tmp_path / "index.ply", v, quads.tolist() + [[0, 1, 99]]))
    assert f"refers to vertex 99, but the file has {len(v)} vertices" in msg, msg


def test_gltf_scene_reaching_no_mesh(tmp_path):
    """A glTF whose mesh no node shows (no scene): the error says its triangles were not read."""
    v, quads = grid(2, 1)
    path = write_gltf(tmp_path / "noscene.gltf", [(v, fan(quads))], [])
    doc = json.loads(path.read_text())
    del doc["scene"], doc["scenes"]
    path.write_text(json.dumps(doc))
    assert "none of its 4 faces could be read" in load_error(path)


def test_mesh_file_is_a_folder(tmp_path):
    (tmp_path / "dir.obj").mkdir()
    assert "is a folder" in load_error(tmp_path / "dir.obj")


# }}}
