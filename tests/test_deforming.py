"""Deforming meshes (workbench/core/deform.py, issue 20): the two animation forms of the scene format,
exact reprojection of a deforming surface against the NumPy reference (tests/reference/deform.py),
a self-occluding fold failing the depth test, every reprojecting method following a deformation as
it follows the same motion made rigid, and bad input (one line, exit 2, nothing written)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from reference import deform as ref

from conftest import cast_host, make_scene, renderer, scene_dict
from workbench.cli import main
from workbench.core import deform
from workbench.core.scene import FRAME_LAYOUT, Scene
from workbench.engine.methods import make_method

W, H = 64, 48


def grid(nx: int = 21, ny: int = 7, x=(-1.0, 1.0), y=(-0.6, 0.6)) -> tuple[np.ndarray, np.ndarray]:
    xs, ys = np.meshgrid(np.linspace(*x, nx), np.linspace(*y, ny))
    v = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1)
    f = []
    for j in range(ny - 1):
        for i in range(nx - 1):
            a = j * nx + i
            f += [[a, a + 1, a + nx + 1], [a, a + nx + 1, a + nx]]
    return v, np.asarray(f)


def write_ply(path: Path, v: np.ndarray, f: np.ndarray) -> None:
    lines = ["ply", "format ascii 1.0", f"element vertex {len(v)}", "property float x", "property float y",
             "property float z", f"element face {len(f)}", "property list uchar int vertex_indices", "end_header"]
    lines += [" ".join(f"{c:.9g}" for c in p) for p in v] + [f"3 {a} {b} {c}" for a, b, c in f]
    path.write_text("\n".join(lines) + "\n")


def hits(scene, t, px):
    """Open3D's own hits at frame t through screen positions px: (geometry, triangle, uv, depth)."""
    import open3d as o3d

    from workbench.engine.render import Renderer

    r = Renderer(scene, W, H)
    out = scene.raycasting_scene(t).cast_rays(o3d.core.Tensor(r.rays(t, px).reshape(-1, 6)))
    return (out["geometry_ids"].numpy().astype(np.int64), out["primitive_ids"].numpy().astype(np.int64),
            out["primitive_uvs"].numpy(), out["t_hit"].numpy())


def reproject_kernel(gpu, scene, t_now, t_prev, p_obj, n_obj, px_now):
    k = gpu.kernel("reproject.cl", "reproject_points", FRAME_LAYOUT)
    n = len(p_obj)
    sp, jac = gpu.empty((n, 4), np.float32), gpu.empty((n, 4), np.float32)
    gpu.run_1d("reproject", k, n, gpu.to_device(np.asarray(p_obj, np.float32)),
               gpu.to_device(np.asarray(n_obj, np.float32)), gpu.to_device(np.asarray(px_now, np.float32)),
               gpu.to_device(scene.frame_record(t_now, W, H)), gpu.to_device(scene.frame_record(t_prev, W, H)),
               np.int32(W), np.int32(H), sp, jac)
    out = sp.get(), jac.get()
    gpu.take_timings()
    return out


WAVE_BALL = {"name": "ball", "mesh": "sphere", "radius": 1.2, "resolution": 30, "material": "marble_checker",
             "deform": {"type": "wave", "amplitude": 0.25, "wavelength": 1.5, "period": 6, "direction": [0, 1, 0],
                        "axis": [1, 0, 0]},
             "motion": {"type": "translate", "velocity": [0.03, 0.0, 0.0]}}
ORBIT = {"eye": [0, 0, 6], "target": [0, 0, 0], "fov_y": 40,
         "motion": {"type": "orbit", "center": [0, 0, 0], "axis": [0, 1, 0], "degrees_per_frame": 2}}


# {{{ the scene format


def test_key_frames_interpolate_linearly(tmp_path):
    """`mesh = "strip_*.ply"`: the files in natural order, linear between keys, held outside, and
    with `cycle` the last key blends back into the first."""
    v, f = grid(5, 3)
    keys = [v + [0, 0, 0.1 * k * k] for k in range(3)]
    for k, vk in enumerate(keys):
        write_ply(tmp_path / f"strip_{k * 5}.ply", vk, f)  # strip_0, strip_5, strip_10: natural order
    base = {"name": "strip", "mesh": "strip_*.ply", "material": "wood"}
    sc = Scene.from_dict(scene_dict([dict(base, key_frames=[0, 4, 8])]), base=tmp_path)
    d = sc.objects[0].deform
    np.testing.assert_allclose(d.positions(2), (keys[0] + keys[1]) / 2, atol=1e-7)
    np.testing.assert_allclose(d.positions(7), ref.interpolate_keys(np.stack(keys), np.array([0, 4, 8]), 7), atol=1e-7)
    np.testing.assert_allclose(d.positions(-3), keys[0], atol=1e-7)
    np.testing.assert_allclose(d.positions(20), keys[2], atol=1e-7)
    np.testing.assert_allclose(sc.objects[0].mesh.vertices, keys[0], atol=1e-7)  # rest pose = first key
    cyc = Scene.from_dict(scene_dict([dict(base, key_frames=[0, 4, 8], cycle=12)]), base=tmp_path).objects[0].deform
    np.testing.assert_allclose(cyc.positions(10), (keys[2] + keys[0]) / 2, atol=1e-7)
    np.testing.assert_allclose(cyc.positions(14), (keys[0] + keys[1]) / 2, atol=1e-7)
    default = Scene.from_dict(scene_dict([base]), base=tmp_path).objects[0].deform
    np.testing.assert_array_equal(default.frames, [0, 1, 2])
    assert sc.dynamic_shading and deform.slot_count(sc) == 1 + len(f)


def test_horse_gallop_keeps_its_topology():
    """The generated horse: one topology in every pose, closed tubes, legs that really move."""
    from workbench.core import horse
    f = horse.triangles()
    v0 = horse.vertices(None)
    poses = [horse.vertices(t) for t in range(12)]
    assert all(p.shape == v0.shape for p in poses) and f.max() < len(v0)
    assert abs(v0[:, 1].min()) < 0.02, "the standing horse stands on y = 0"
    legs = [np.ptp([p[:, 0].min() for p in poses]), np.ptp([p[:, 1].max() for p in poses])]
    assert legs[0] > 0.05 and legs[1] > 0.02
    # Closed: every edge is shared by exactly two triangles.
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    assert set(counts.tolist()) == {2}
    np.testing.assert_allclose(horse.vertices(3.0), horse.vertices(15.0), atol=1e-12)  # period 12


# }}}

# {{{ exact reprojection against the reference


@pytest.mark.parametrize("t_prev", [4, 2, 0])
def test_point_on_deforming_mesh_reprojects_to_where_it_was(gpu, t_prev):
    """A hit on a wave-deformed, moving ball under an orbiting camera: the kernel's π_{t-k} of the
    surface pass's point matches the reference from (triangle, barycentrics) and the vertices at
    t-k (1e-3 px, depth 1e-5); and a ray cast at t-k through it hits the same triangle at the
    same barycentrics and depth, where nothing hides it."""
    sc = make_scene([WAVE_BALL], ORBIT)
    t = 5
    r = renderer(sc, (W, H), gpu)
    px = np.random.default_rng(1).uniform([0, 0], [W, H], (1500, 2)).astype(np.float32)
    p, n = cast_host(r, t, px)
    geo, tri, uv, _ = hits(sc, t, px)
    hit = p[:, 3] >= 0
    assert hit.sum() > 200 and np.all(geo[hit] == 0)
    px, p, n, tri, uv = px[hit], p[hit], n[hit], tri[hit], uv[hit]
    np.testing.assert_array_equal(p[:, 3].astype(int), deform.slot_bases(sc)[0] + tri)  # the slot of the triangle
    sp, _ = reproject_kernel(gpu, sc, t, t_prev, p, n, px)
    s_ref, inside = ref.reproject(sc, 0, t_prev, WAVE_BALL_vertices(sc, t_prev), tri, uv, W, H)
    np.testing.assert_allclose(sp[:, :2], s_ref[:, :2], rtol=0, atol=1e-3)
    np.testing.assert_allclose(sp[:, 2], s_ref[:, 2], rtol=1e-5)
    if t_prev < t:
        moved = np.abs(sp[:, :2] - px).max(axis=1)
        assert np.median(moved) > 0.5, "the points must really move"
        # Not the rigid answer: the wave moves points differently from the object's own transform.
        rigid, _ = ref_rigid(sc, t_prev, p[:, :3])
        assert np.abs(rigid[:, :2] - sp[:, :2]).max() > 0.5
    # Round trip: a ray at t-k through π(x) meets the same triangle at the same barycentrics.
    ok = inside & (sp[:, 3] > 0.5)
    geo2, tri2, uv2, depth2 = hits(sc, t_prev, sp[ok, :2])
    same = (geo2 == 0) & (tri2 == tri[ok])
    assert same.mean() > 0.9, same.mean()  # the rest are hidden at t-k (the far side of the wave)
    np.testing.assert_allclose(uv2[same], uv[ok][same], atol=2e-3)
    np.testing.assert_allclose(depth2[same], s_ref[ok, 2][same], rtol=1e-4)


def WAVE_BALL_vertices(sc, t):
    """The wave's vertices at t from its formula, independently of the deformer."""
    rest = sc.objects[0].mesh.vertices.astype(np.float64)
    d = WAVE_BALL["deform"]
    phase = 2 * np.pi * (rest[:, 1] / d["wavelength"] - t / d["period"])
    return rest + d["amplitude"] * np.sin(phase)[:, None] * np.array([1.0, 0, 0])


def ref_rigid(sc, t, p_rest):
    return ref.to_screen(sc, t, ref.to_world(sc, 0, t, p_rest.astype(np.float64)), W, H)


def fold_scene(tmp_path):
    """A strip whose right half lies folded over its left half at frame 1 (0.4 in front of it) and
    flat at frame 2: what is visible of the left half at 2 was hidden at 1."""
    v, f = grid(21, 7)
    folded = v.copy()
    right = v[:, 0] > 1e-9
    folded[right, 0] = -0.9 * v[right, 0]
    folded[right, 2] = 0.4 * np.minimum(1.0, v[right, 0] / 0.1)
    write_ply(tmp_path / "fold_0.ply", folded, f)
    write_ply(tmp_path / "fold_1.ply", v, f)
    obj = {"name": "strip", "mesh": "fold_*.ply", "key_frames": [1, 2], "material": "wood"}
    sc = Scene.from_dict(scene_dict([obj], {"eye": [0, 0, 4], "target": [0, 0, 0], "fov_y": 40}), base=tmp_path)
    return sc, v, folded


def test_self_occluding_fold_fails_the_depth_test(gpu, tmp_path):
    """Points of the left half seen at frame 2 were under the folded flap at frame 1: their exact
    reprojection lands where the flap was, 0.4 nearer, and fails the depth test (tolerance 1 %);
    points of the right half (the flap at frame 1, mirrored) reproject to where the flap showed
    them and pass. The jittered method's fail map says the same."""
    sc, flat, folded = fold_scene(tmp_path)
    t, tp = 2, 1
    r = renderer(sc, (W, H), gpu)
    ys, xs = np.mgrid[0:H, 0:W].astype(np.float32)
    px = np.stack([xs + 0.5, ys + 0.5], -1).reshape(-1, 2)
    p, n = cast_host(r, t, px)
    geo, tri, uv, _ = hits(sc, t, px)
    hit = p[:, 3] >= 0
    sp, _ = reproject_kernel(gpu, sc, t, tp, p[hit], n[hit], px[hit])
    s_ref, inside = ref.reproject(sc, 0, tp, folded, tri[hit], uv[hit], W, H)
    np.testing.assert_allclose(sp[:, :2], s_ref[:, :2], atol=1e-3)
    # What the buffer of frame 1 holds at the reprojected positions: the depth a ray cast there finds.
    _, _, _, stored = hits(sc, tp, sp[:, :2])
    ok = ref.depth_test(sp[:, 2], stored, 0.01) & (sp[:, 3] > 0.5)
    x_rest, y_rest, _ = ref.surface_point(flat, sc.objects[0].mesh.triangles, tri[hit], uv[hit]).T
    hidden = (x_rest < -0.12) & (x_rest > -0.85)  # under the flap at frame 1 (it spans -0.9..-0.09)
    shown = x_rest > 0.15  # the flap itself at frame 1
    assert hidden.sum() > 50 and shown.sum() > 50
    assert not ok[hidden].any(), "a point hidden by the fold must fail the depth test"
    assert ok[shown].mean() > 0.97, "the flap's points must reproject onto the flap"
    # The jittered method: its history of frame 1 fails exactly there.
    m = make_method("jittered", r)
    m.render(1)
    fail = m.render(2).maps["fail"].reshape(-1)[hit]
    inner = np.abs(y_rest) < 0.45  # its bilinear fetch needs 2×2 texels of the strip
    assert fail[hidden].mean() > 0.95 and fail[shown & inner & (x_rest < 0.8)].mean() < 0.05


def test_triangle_maps_are_exact_and_invertible():
    """Each slot's map takes every point of its rest triangle to the point with the same barycentrics
    on the triangle now (rotated, stretched, sheared, moved by the object), its world->object rows
    invert it, and a triangle collapsed to a line still gets a finite, invertible map."""
    rng = np.random.default_rng(3)
    rest = rng.normal(size=(30, 3))
    tris = np.array([[3 * i, 3 * i + 1, 3 * i + 2] for i in range(10)])
    now = rest @ rng.normal(size=(3, 3)).T * 0.7 + rng.normal(size=(30, 3)) * 0.2
    now[27:30] = [[0, 0, 0], [1, 1, 1], [2, 2, 2]]  # the last triangle collapses onto a line
    m = np.eye(4)
    m[:3, :3] = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]]) * 1.5
    m[:3, 3] = [1, 2, 3]
    maps = deform.triangle_maps(rest, tris, now, m)
    uv = rng.uniform(0, 0.5, (10, 2))
    p_rest = ref.surface_point(rest, tris, np.arange(10), uv)
    p_now = ref.surface_point(now, tris, np.arange(10), uv) @ m[:3, :3].T + m[:3, 3]
    got = np.einsum("fij,fj->fi", maps[:, :3, :3], p_rest) + maps[:, :3, 3]
    np.testing.assert_allclose(got[:9], p_now[:9], atol=1e-9)
    assert np.all(np.isfinite(maps)) and np.all(np.abs(np.linalg.det(maps[:, :3, :3])) > 1e-6)
    c_rest, c_now = rest[27:30].mean(0), now[27:30].mean(0) @ m[:3, :3].T + m[:3, 3]
    np.testing.assert_allclose(maps[9, :3, :3] @ c_rest + maps[9, :3, 3], c_now, atol=1e-9)  # collapsed: its centroid

    # The frame record's slot rows: world->object times object->world is the identity.
    sc = make_scene([WAVE_BALL])
    rows = deform.slot_rows(sc, 3).reshape(-1, 6, 4)
    fwd = np.concatenate([rows[:, :3], np.tile([0, 0, 0, 1.0], (len(rows), 1, 1))], axis=1)
    inv = np.concatenate([rows[:, 3:], np.tile([0, 0, 0, 1.0], (len(rows), 1, 1))], axis=1)
    np.testing.assert_allclose(inv @ fwd, np.broadcast_to(np.eye(4), fwd.shape), atol=1e-9)


# }}}

# {{{ every reprojecting method follows the deformation


@pytest.mark.parametrize("method", ["jittered", "taa", "amortized"])
def test_methods_follow_a_deformation_as_the_rigid_motion(gpu, tmp_path, method):
    """A box whose key meshes slide it 0.8 to the right over 8 frames renders as the same box moved
    rigidly at 0.1 per frame, with every method that reprojects (jittered, taa, amortized with its
    velocity for α_τb and the edge history): the deforming path carries points through the key
    vertices exactly as the rigid path does through the object transform."""
    from workbench.core.meshes import load_mesh
    from workbench.core.schema import Table

    box = load_mesh("box", Table({"size": [1.2, 1.0, 0.8]}, "<t>"), None)
    v, f = box.vertices.astype(np.float64), box.triangles
    write_ply(tmp_path / "slide_0.ply", v, f)
    write_ply(tmp_path / "slide_1.ply", v + [0.8, 0.0, 0.0], f)
    cam = {"eye": [0.5, 1.0, 4.5], "target": [0.3, 0, 0], "fov_y": 40, "motion": {"type": "pan",
                                                                                 "velocity": [0.02, 0, 0]}}
    wall = {"name": "wall", "mesh": "plane", "size": [10, 8], "translate": [0, 0, -1], "material": "brick"}
    common = {"name": "box", "material": "wood", "rotate_deg": [0, 20, 0], "translate": [-0.6, 0, 0]}
    rigid = make_scene([wall, dict(common, mesh="box", size=[1.2, 1.0, 0.8],
                                   motion={"type": "translate", "velocity": [0.1 * np.cos(np.radians(20)), 0,
                                                                            -0.1 * np.sin(np.radians(20))]})], cam)
    keyed = Scene.from_dict(scene_dict([wall, dict(common, mesh="slide_*.ply", key_frames=[0, 8])], cam),
                            base=tmp_path)
    outs = []
    for sc in (rigid, keyed):
        r = renderer(sc, (W, H), gpu)
        m = make_method(method, r)
        outs.append([m.render(t).color for t in range(7)])
    for t in range(7):
        diff = np.abs(outs[0][t] - outs[1][t])
        assert diff.mean() < 2e-4 and np.mean(diff > 2e-2) < 0.002, (t, diff.mean(), diff.max())


def test_deforming_cost_is_measured(gpu):
    """The per-frame cost of a deforming mesh (positions, normals, upload, slot maps, RaycastingScene
    rebuild) is measured, and reaches the pass timings as "deform"."""
    sc = make_scene([WAVE_BALL])
    r = renderer(sc, (W, H), gpu)
    m = make_method("noaa", r)
    for t in range(3):
        out = m.render(t)
    assert out.ms.get("deform", 0) > 0
    cost = deform.cost(sc)
    for k in ("positions", "normals", "upload", "maps", "rc_build", "total"):
        assert cost["ms_per_frame"][k] >= 0
    assert cost["triangles"] == len(sc.objects[0].mesh.triangles) and cost["ms_per_frame"]["total"] > 0


# }}}

# {{{ bad input


def _grid_files(tmp_path, **changes):
    v, f = grid(5, 3)
    write_ply(tmp_path / "k_0.ply", v, f)
    v1, f1 = changes.get("second", (v + [0, 0, 0.2], f))
    write_ply(tmp_path / "k_1.ply", v1, f1)


SCENE = """\
[camera]
eye = [0, 0, 6]
target = [0, 0, 0]

[[objects]]
name = "strip"
mesh = "{mesh}"
material = "wood"
{extra}
"""


def _bad(tmp_path, capsys, mesh="k_*.ply", extra="", **changes):
    _grid_files(tmp_path, **changes)
    (tmp_path / "scene.toml").write_text(SCENE.format(mesh=mesh, extra=extra))
    out = tmp_path / "out"
    rc = main(["run", str(tmp_path / "scene.toml"), "--out", str(out), "--quiet", "--size", "16x12", "--frames", "1",
               "--gt-samples", "4", "--methods", "noaa"])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err, err
    lines = err.strip().split("\n")
    assert len(lines) == 1 and lines[0].startswith("workbench: error: "), err
    assert not out.exists()
    return lines[0]


def test_bad_key_meshes(tmp_path, capsys):
    """Key meshes of another topology, non-finite positions, no match, bad key_frames / cycle /
    deform: one line naming the scene file and the field (and the key file), exit 2, nothing written."""
    v, f = grid(5, 3)
    v2, f2 = grid(6, 3)
    line = _bad(tmp_path, capsys, second=(v2, f2))
    assert "scene.toml" in line and "'objects[0].mesh'" in line and "k_1.ply" in line and "vertices" in line
    line = _bad(tmp_path, capsys, second=(v + 0.1, f[:-2]))
    assert "k_1.ply" in line and "triangles" in line
    line = _bad(tmp_path, capsys, second=(v, f[:, [0, 2, 1]]))
    assert "k_1.ply" in line and "topology" in line
    nan = v.copy()
    nan[3, 1] = np.nan
    line = _bad(tmp_path, capsys, second=(nan, f))
    assert "k_1.ply" in line and "non-finite" in line
    assert "no mesh file matches" in _bad(tmp_path, capsys, mesh="none_*.ply")
    assert "'objects[0].key_frames'" in _bad(tmp_path, capsys, extra="key_frames = [0, 1, 2]")
    assert "'objects[0].key_frames'" in _bad(tmp_path, capsys, extra="key_frames = [3, 1]")
    assert "'objects[0].cycle'" in _bad(tmp_path, capsys, extra="key_frames = [0, 4]\ncycle = 3")
    assert "'objects[0].cycle'" in _bad(tmp_path, capsys, mesh="plane", extra="cycle = 3")
    assert "'objects[0].deform'" in _bad(tmp_path, capsys, extra='deform = { type = "wave" }')
    assert "'objects[0].deform.type'" in _bad(tmp_path, capsys, mesh="sphere", extra='deform = { type = "gallop" }')
    assert "'objects[0].deform.type'" in _bad(tmp_path, capsys, mesh="sphere", extra='deform = { type = "melt" }')
    assert "'objects[0].deform.speed'" in _bad(tmp_path, capsys, mesh="horse",
                                               extra='deform = { type = "gallop", speed = 2 }')


# }}}
