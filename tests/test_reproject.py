"""Exact reprojection (SPEC §4): the `reproject_points` kernel against the NumPy reference, the
Jacobian against analytic values and finite differences of real ray casts, and round trips
through ray casts at frame t-1 (camera motion, rigid object motion, occlusion, off-screen)."""

from __future__ import annotations

import numpy as np
import pytest
from reference import reproject as ref

from conftest import cast_host, make_scene, renderer, wall
from workbench.core.scene import FRAME_LAYOUT

W, H = 64, 48

BALL = {"name": "ball", "mesh": "sphere", "radius": 1.0, "translate": [-1.3, 0, 1], "material": "marble_checker",
        "motion": {"type": "rotate", "axis": [1, 1, 0], "degrees_per_frame": 5, "center": [-1.3, 0, 1]}}
BOX = {"name": "box", "mesh": "box", "size": [1, 1, 1], "rotate_deg": [20, 30, 0], "translate": [1.5, 0.5, 0.5],
       "material": "wood", "motion": {"type": "translate", "velocity": [0.05, -0.03, 0.02]}}
ORBIT = {"eye": [0, 0, 6], "target": [0, 0, 0], "fov_y": 40,
         "motion": {"type": "orbit", "center": [0, 0, 0], "axis": [0, 1, 0.2], "degrees_per_frame": 1.5}}


@pytest.fixture(scope="module")
def moving_scene():
    """A wall, a spinning ball and a sliding box, seen by an orbiting camera."""
    return make_scene([wall(translate=[0, 0, -1]), BALL, BOX], ORBIT)


def reproject_kernel(gpu, scene, t_now, t_prev, p_obj, n_obj, px_now, width=W, height=H):
    """(screen_prev (N, 4), jacobian (N, 4)) from the reproject_points kernel."""
    k = gpu.kernel("reproject.cl", "reproject_points", FRAME_LAYOUT)
    n = len(p_obj)
    sp = gpu.empty((n, 4), np.float32)
    jac = gpu.empty((n, 4), np.float32)
    gpu.run_1d("reproject", k, n, gpu.to_device(np.asarray(p_obj, np.float32)),
            gpu.to_device(np.asarray(n_obj, np.float32)), gpu.to_device(np.asarray(px_now, np.float32)),
            gpu.to_device(scene.frame_record(t_now, width, height)),
            gpu.to_device(scene.frame_record(t_prev, width, height)), np.int32(width), np.int32(height), sp, jac)
    out = sp.get(), jac.get()
    gpu.take_timings()
    return out


def random_hits(r, t, n=1500, seed=0, width=W, height=H):
    """(px (M, 2), p_obj (M, 4), n_obj (M, 4)) of random rays at frame t that hit something."""
    px = np.random.default_rng(seed).uniform([0, 0], [width, height], (n, 2)).astype(np.float32)
    p, nn = cast_host(r, t, px)
    hit = p[:, 3] >= 0
    return px[hit], p[hit], nn[hit]


# {{{ kernel against the NumPy reference


@pytest.mark.parametrize("t_prev", [4, 2, 0])
def test_kernel_matches_reference(cl_gpu, moving_scene, t_prev):
    """reproject_points matches the float64 reference (screen 1e-3 px, depth 1e-5 rel., J 1e-3, frustum flag),
    on every device and LANES (conftest.cl_gpu)."""
    gpu = cl_gpu
    t = 5
    r = renderer(moving_scene, (W, H), gpu)
    px, p, n = random_hits(r, t)
    obj = p[:, 3].astype(int)
    assert {0, 1, 2} <= set(obj.tolist()), "every object (wall, moving ball, moving box) must be sampled"
    sp, jac = reproject_kernel(gpu, moving_scene, t, t_prev, p, n, px)
    s_ref, inside = ref.reproject(moving_scene, t_prev, obj, p[:, :3], W, H)
    j_ref = ref.jacobian(moving_scene, t, t_prev, obj, p[:, :3], n[:, :3], px, W, H)
    np.testing.assert_allclose(sp[:, :2], s_ref[:, :2], rtol=0, atol=1e-3)
    np.testing.assert_allclose(sp[:, 2], s_ref[:, 2], rtol=1e-5, atol=0)
    # Frustum flag: exact except within float noise of the image border.
    border = np.minimum.reduce([s_ref[:, 0], s_ref[:, 1], W - s_ref[:, 0], H - s_ref[:, 1]])
    clear = np.abs(border) > 1e-3
    np.testing.assert_array_equal(sp[clear, 3] > 0.5, inside[clear])
    assert 0 < inside.sum() < len(inside) or t_prev == 4, "motion over 5 frames must push some points off-screen"
    # Analytic in both: float32 keeps 1e-3 even at grazing angles, where |J| grows as 1/cos θ.
    np.testing.assert_allclose(jac, j_ref, rtol=1e-3, atol=1e-3)
    # The motion is real: points moved and J is not the identity.
    assert np.abs(sp[:, :2] - px).max() > 0.5 * (t - t_prev)
    assert np.abs(jac - [1, 0, 0, 1]).max() > 1e-2


def test_reference_jacobian_matches_differences(gpu, moving_scene):
    """The reference's analytic tangent-plane Jacobian equals central differences of the same map (h = 10⁻³)."""
    t = 5
    r = renderer(moving_scene, (W, H), gpu)
    px, p, n = random_hits(r, t, n=600, seed=6)
    obj = p[:, 3].astype(int)
    d = ref.ray_dirs(moving_scene, t, px.astype(np.float64), W, H)
    nw = ref.normal_to_world(moving_scene, t, obj, n[:, :3])
    ok = np.abs(np.einsum("ij,ij->i", nw, d)) / np.linalg.norm(d, axis=1) > 0.2
    for tp in (4, 1):
        j = ref.jacobian(moving_scene, t, tp, obj[ok], p[ok, :3], n[ok, :3], px[ok], W, H)
        j_fd = ref.jacobian_fd(moving_scene, t, tp, obj[ok], p[ok, :3], n[ok, :3], px[ok], W, H)
        np.testing.assert_allclose(j, j_fd, atol=1e-5)
        assert np.abs(j - [1, 0, 0, 1]).max() > 1e-2


def test_kernel_background_is_zero(gpu, moving_scene):
    """A background sample (object -1) reprojects to all zeros: never inside the frustum."""
    p = np.array([[0, 0, 0, -1], [0.1, 0.2, 0.3, -1]], np.float32)
    n = np.array([[0, 0, 1, 0]] * 2, np.float32)
    sp, jac = reproject_kernel(gpu, moving_scene, 3, 2, p, n, np.array([[10, 10], [20, 20]], np.float32))
    assert np.all(sp == 0) and np.all(jac == 0)


def test_reference_identity_at_same_frame(gpu, moving_scene):
    """Reprojecting into the frame itself gives back the ray's screen position and depth, and J = I."""
    t = 3
    r = renderer(moving_scene, (W, H), gpu)
    px, p, n = random_hits(r, t, n=400, seed=1)
    obj = p[:, 3].astype(int)
    s, inside = ref.reproject(moving_scene, t, obj, p[:, :3], W, H)
    np.testing.assert_allclose(s[:, :2], px, atol=2e-3)
    np.testing.assert_allclose(s[:, 2], n[:, 3], rtol=1e-5)
    assert inside.all()
    # The tangent-plane Jacobian into the same frame is I (up to the float32 hit point being off the ray).
    j = ref.jacobian(moving_scene, t, t, obj, p[:, :3], n[:, :3], px, W, H)
    np.testing.assert_allclose(j, np.broadcast_to([1, 0, 0, 1], j.shape), atol=1e-4)
    sp, jac = reproject_kernel(gpu, moving_scene, t, t, p, n, px)
    np.testing.assert_allclose(jac, np.broadcast_to([1, 0, 0, 1], jac.shape), atol=1e-3)


# }}}


# {{{ the Jacobian against analytic values and real ray casts


def test_pan_shift_and_jacobian_analytic(gpu):
    """Under a pan parallel to a fronto-parallel wall, x' = x + f·v_x/z, y' = y − f·v_y/z and J = I."""
    v = np.array([0.3, 0.2, 0.0])
    sc = make_scene([wall()], {"eye": [0, 0, 6], "target": [0, 0, 0], "fov_y": 40,
                               "motion": {"type": "pan", "velocity": v.tolist()}})
    r = renderer(sc, (W, H), gpu)
    px, p, n = random_hits(r, 4, n=300, seed=2)
    sp, jac = reproject_kernel(gpu, sc, 4, 3, p, n, px)
    f = sc.intrinsics(W, H)[0, 0]
    np.testing.assert_allclose(sp[:, 0], px[:, 0] + f * v[0] / 6.0, atol=1e-3)
    np.testing.assert_allclose(sp[:, 1], px[:, 1] - f * v[1] / 6.0, atol=1e-3)
    np.testing.assert_allclose(sp[:, 2], 6.0, rtol=1e-5)
    np.testing.assert_allclose(jac, np.broadcast_to([1, 0, 0, 1], jac.shape), atol=1e-3)


def test_zoom_jacobian_analytic(gpu):
    """Dollying toward a fronto-parallel wall scales about the image center: J = (z_now / z_prev)·I."""
    sc = make_scene([wall()], {"eye": [0, 0, 6], "target": [0, 0, 0], "fov_y": 40,
                               "motion": {"type": "zoom", "amplitude": 0.5, "period": 20}})
    r = renderer(sc, (W, H), gpu)
    t = 3
    px, p, n = random_hits(r, t, n=300, seed=3)
    sp, jac = reproject_kernel(gpu, sc, t, t - 1, p, n, px)
    z_now = sc.view(t)[1][2]
    z_prev = sc.view(t - 1)[1][2]
    assert abs(z_now / z_prev - 1) > 0.05
    s = z_now / z_prev
    np.testing.assert_allclose(jac, np.broadcast_to([s, 0, 0, s], jac.shape), atol=1e-3)
    np.testing.assert_allclose(sp[:, 0] - W / 2, (px[:, 0] - W / 2) * s, atol=1e-3)
    np.testing.assert_allclose(sp[:, 2], z_prev, rtol=1e-5)


def test_jacobian_matches_ray_cast_differences(gpu, moving_scene):
    """On planar faces (wall, box), J equals central differences of real ray hits at x ± ½ carried to t−1."""
    t, tp, h = 5, 4, 0.5
    r = renderer(moving_scene, (W, H), gpu)
    px, p, n = random_hits(r, t, n=1500, seed=4)
    keep = p[:, 3] != 1  # the ball is curved: its tangent plane is not the surface
    px, p, n = px[keep], p[keep], n[keep]
    offs = np.array([[h, 0], [-h, 0], [0, h], [0, -h]], np.float32)
    nb_p, nb_n = cast_host(r, t, px[:, None, :] + offs[None])
    nb_p, nb_n = nb_p.reshape(-1, 4, 4), nb_n.reshape(-1, 4, 4)
    same = np.all(nb_p[:, :, 3] == p[:, None, 3], axis=1)
    same &= np.all(np.abs(nb_n[:, :, :3] - n[:, None, :3]).max(axis=2) < 1e-4, axis=1)  # same face
    assert same.sum() > 500
    obj = np.repeat(p[same, 3].astype(int), 4)
    s_nb, _ = ref.reproject(moving_scene, tp, obj, nb_p[same, :, :3].reshape(-1, 3), W, H)
    s_nb = s_nb[:, :2].reshape(-1, 4, 2)
    jx = (s_nb[:, 0] - s_nb[:, 1]) / (2 * h)
    jy = (s_nb[:, 2] - s_nb[:, 3]) / (2 * h)
    j_fd = np.stack([jx[:, 0], jy[:, 0], jx[:, 1], jy[:, 1]], axis=1)
    _, jac = reproject_kernel(gpu, moving_scene, t, tp, p[same], n[same], px[same])
    np.testing.assert_allclose(jac, j_fd, atol=2e-3)
    assert np.abs(j_fd - [1, 0, 0, 1]).max() > 1e-2


# }}}


# {{{ round trips through ray casts at t-1


MOTIONS = {
    "camera_pan": ([wall()], {"eye": [0, 0, 6], "target": [0, 0, 0], "fov_y": 40,
                              "motion": {"type": "pan", "velocity": [0.2, 0.1, 0.05]}}),
    "camera_orbit": ([wall(), dict(BOX, motion={"type": "static"})],
                     dict(ORBIT, motion=dict(ORBIT["motion"], degrees_per_frame=4))),
    "object_translate": ([wall(translate=[0, 0, -1]), dict(BOX, motion={"type": "translate",
                                                                       "velocity": [0.15, -0.1, 0.1]})], None),
    "object_rotate": ([wall(translate=[0, 0, -1]), dict(BOX, motion={"type": "rotate", "axis": [0.3, 1, 0.2],
                                                                     "degrees_per_frame": 6,
                                                                     "center": [1.5, 0.5, 0.5]}),
                       BALL], None),
}


@pytest.mark.parametrize("motion", sorted(MOTIONS))
def test_round_trip_hits_same_point(gpu, motion):
    """A point hit at t, reprojected to t−1, is what the ray there hits at t−1 (object, depth, point)."""
    objects, camera = MOTIONS[motion]
    sc = make_scene(objects, camera)
    r = renderer(sc, (W, H), gpu)
    t = 4
    px, p, n = random_hits(r, t, n=1500, seed=5)
    moving = p[:, 3] != 0 if camera is None else np.ones(len(p), bool)  # with object motion: points on movers
    px, p, n = px[moving], p[moving], n[moving]
    assert len(p) > 100
    sp, _ = reproject_kernel(gpu, sc, t, t - 1, p, n, px)
    inside = sp[:, 3] > 0.5
    assert np.abs(sp[:, :2] - px).max() > 0.5, "the motion must move points on screen"
    obj = p[:, 3].astype(int)
    # Keep points facing the camera at t−1 (a spinning object hides its own points as they turn away).
    pw = ref.object_to_world(sc, t - 1, obj, p[:, :3])
    nw = ref.normal_to_world(sc, t - 1, obj, n[:, :3])
    eye = sc.view(t - 1)[1]
    to_eye = (eye - pw) / np.linalg.norm(eye - pw, axis=1, keepdims=True)
    facing = np.abs(np.einsum("ij,ij->i", nw, to_eye)) > 0.2
    sel = inside & facing
    assert sel.sum() > 0.5 * len(p)
    q, qn = cast_host(r, t - 1, sp[sel, :2])
    same = q[:, 3] == p[sel, 3]
    depth_ok = ref.depth_matches(sp[sel, 2], qn[:, 3], 1e-3)
    # A point near a silhouette may now be hidden by another object or miss: it must then fail the depth test.
    assert np.mean(same & depth_ok) > 0.97, motion
    np.testing.assert_array_equal(ref.depth_matches(sp[sel, 2], qn[:, 3], 0.01)[~same], False)
    ok = same & depth_ok
    np.testing.assert_allclose(qn[ok, 3], sp[sel][ok, 2], rtol=1e-4)
    np.testing.assert_allclose(q[ok, :3], p[sel][ok, :3], atol=5e-3)


def test_occluded_points_fail_depth_test(gpu):
    """Wall points uncovered by a box that moved away were hidden at t−1: the ray there hits the box, depth fails."""
    box = {"name": "box", "mesh": "box", "size": [1.2, 1.2, 0.4], "translate": [0, 0, 1], "material": "wood",
           "motion": {"type": "translate", "velocity": [0.3, 0, 0]}}
    sc = make_scene([wall(), box])
    r = renderer(sc, (W, H), gpu)
    t = 2
    centers = r.pixel_centers().reshape(-1, 2)
    p, n = cast_host(r, t, centers)
    on_wall = p[:, 3] == 0
    sp, _ = reproject_kernel(gpu, sc, t, t - 1, p[on_wall], n[on_wall], centers[on_wall])
    np.testing.assert_allclose(sp[:, :2], centers[on_wall], atol=1e-3)  # static wall, static camera
    q, qn = cast_host(r, t - 1, sp[:, :2])
    hidden = q[:, 3] == 1
    f = sc.intrinsics(W, H)[0, 0]
    strip = 0.3 * f / 5.2 * 1.2 * f / 5.2  # uncovered area in pixels: shift × box height on screen
    assert 0.5 * strip < hidden.sum() < 2 * strip
    assert not np.any(ref.depth_matches(sp[hidden, 2], qn[hidden, 3], 0.01))
    assert np.all(ref.depth_matches(sp[~hidden, 2], qn[~hidden, 3], 1e-4))


def test_off_screen_points_fail_frustum(gpu):
    """Under a pan, the columns that entered the view this frame reproject outside frame t−1 (x' ≥ width)."""
    v = 0.3
    sc = make_scene([wall()], {"eye": [0, 0, 6], "target": [0, 0, 0], "fov_y": 40,
                               "motion": {"type": "pan", "velocity": [v, 0, 0]}})
    r = renderer(sc, (W, H), gpu)
    centers = r.pixel_centers().reshape(-1, 2)
    p, n = cast_host(r, 3, centers)
    assert np.all(p[:, 3] == 0)
    sp, _ = reproject_kernel(gpu, sc, 3, 2, p, n, centers)
    shift = sc.intrinsics(W, H)[0, 0] * v / 6.0
    expect_out = centers[:, 0] + shift >= W
    assert 0 < expect_out.sum() < len(centers)
    np.testing.assert_array_equal(sp[:, 3] < 0.5, expect_out)


def test_points_behind_previous_camera_fail(gpu):
    """After a camera cut to the opposite direction, points seen now were behind the camera at t−1 (z ≤ 0)."""
    back = wall(name="back", translate=[0, 0, 12], size=[30, 20])
    sc = make_scene([wall(), back], {"eye": [0, 0, 6], "target": [0, 0, 0], "fov_y": 40,
                                     "motion": {"type": "cut", "at_frame": 3, "eye": [0, 0, 6],
                                                "target": [0, 0, 12]}})
    r = renderer(sc, (W, H), gpu)
    centers = r.pixel_centers().reshape(-1, 2)
    p, n = cast_host(r, 3, centers)
    assert np.all(p[:, 3] == 1)
    sp, _ = reproject_kernel(gpu, sc, 3, 2, p, n, centers)
    assert np.all(sp[:, 2] < 0)
    assert not np.any(sp[:, 3] > 0.5)
    # Mirrored through the eye, some of these points land inside the image rectangle: only z rejects them.
    in_rect = (sp[:, 0] >= 0) & (sp[:, 0] < W) & (sp[:, 1] >= 0) & (sp[:, 1] < H)
    assert in_rect.any()


# }}}


# {{{ rigid motion semantics


def test_object_rotate_spins_about_object_space_center(gpu):
    """An object 'rotate' motion turns about its object-space center (motion.py's table): the pivot stays put."""
    box = {"mesh": "box", "material": "wood", "translate": [2, 0, 0],
           "motion": {"type": "rotate", "axis": [0, 0, 1], "degrees_per_frame": 30}}
    sc = make_scene([wall(translate=[0, 0, -1]), box])
    for t in range(4):
        m = sc.object_to_world(1, t)
        np.testing.assert_allclose(m[:3, 3], [2, 0, 0], atol=1e-9, err_msg=f"frame {t}: the box left its place")
    # 'orbit' is the motion that circles a world point.
    orbit = make_scene([dict(box, motion={"type": "orbit", "axis": [0, 0, 1], "degrees_per_frame": 90})])
    np.testing.assert_allclose(orbit.object_to_world(0, 1)[:3, 3], [0, 2, 0], atol=1e-9)


# }}}


# {{{ mesh files through Open3D's readers (visibility of loaded meshes)


def box_mesh():
    """The 'box' primitive's geometry (Open3D create_box, centred): 8 vertices, 12 triangles."""
    import open3d as o3d

    m = o3d.geometry.TriangleMesh.create_box(1.2, 1.0, 0.8)
    m.translate([-0.6, -0.5, -0.4])
    return m


def write_glb(path, vertices: np.ndarray, triangles: np.ndarray) -> None:
    """A minimal glTF 2.0 binary: one mesh, one primitive (POSITION float32 VEC3, uint32 indices)."""
    import json
    import struct

    v = np.ascontiguousarray(vertices, np.float32)
    i = np.ascontiguousarray(triangles, np.uint32)
    vb, ib = v.tobytes(), i.tobytes()
    blob = vb + ib
    blob += b"\0" * (-len(blob) % 4)
    doc = {
        "asset": {"version": "2.0", "generator": "amortized-workbench tests"},
        "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "mode": 4}]}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": len(v), "type": "VEC3",
             "min": v.min(axis=0).tolist(), "max": v.max(axis=0).tolist()},
            {"bufferView": 1, "componentType": 5125, "count": i.size, "type": "SCALAR"},
        ],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": len(vb), "target": 34962},
            {"buffer": 0, "byteOffset": len(vb), "byteLength": len(ib), "target": 34963},
        ],
        "buffers": [{"byteLength": len(blob)}],
    }
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    out = struct.pack("<4sII", b"glTF", 2, 12 + 8 + len(js) + 8 + len(blob))
    out += struct.pack("<I4s", len(js), b"JSON") + js + struct.pack("<I4s", len(blob), b"BIN\0") + blob
    path.write_bytes(out)


def write_mesh(path) -> None:
    import open3d as o3d

    m = box_mesh()
    if path.suffix == ".glb":
        write_glb(path, np.asarray(m.vertices), np.asarray(m.triangles))
    else:
        assert o3d.io.write_triangle_mesh(str(path), m, write_ascii=True)


def hit_map(gpu, obj_table, size=(W, H)):
    """(object id per pixel (H, W), p_obj (H, W, 4)) of one frame of a scene holding just obj_table."""
    sc = make_scene([dict(obj_table, name="mesh", material="wood", rotate_deg=[25, 35, 0])])
    r = renderer(sc, size, gpu)
    p, _ = cast_host(r, 0, r.pixel_centers())
    colour = r.shade(0, r.cast(0, r.pixel_centers())).get()
    return sc, p[:, 3].reshape(size[1], size[0]), p.reshape(size[1], size[0], 4), colour


@pytest.mark.parametrize("ext", ["obj", "ply", "glb"])
def test_mesh_file_renders_like_primitive(gpu, tmp_path, ext):
    """An OBJ/PLY/GLB box read by Open3D is hit exactly where the 'box' primitive is, at the same surface points."""
    path = tmp_path / f"box.{ext}"
    write_mesh(path)
    sc, ids, p, colour = hit_map(gpu, {"mesh": str(path)})
    assert len(sc.objects[0].mesh.triangles) == 12
    _, ids_ref, p_ref, colour_ref = hit_map(gpu, {"mesh": "box", "size": [1.2, 1.0, 0.8]})
    assert 0.05 * W * H < (ids == 0).sum() < 0.5 * W * H, "the object is hit, not the whole frame"
    np.testing.assert_array_equal(ids, ids_ref)
    hit = ids == 0
    np.testing.assert_allclose(p[hit, :3], p_ref[hit, :3], atol=1e-5)
    # Hits lie on the box's surface: on one face, inside the others' span.
    half = np.array([0.6, 0.5, 0.4])
    rel = np.abs(p[hit, :3]) / half
    np.testing.assert_allclose(rel.max(axis=1), 1.0, atol=1e-4)
    assert np.all(colour[hit.ravel(), :3] > 0) and np.isfinite(colour).all()


def test_mesh_path_relative_to_scene_file(gpu, tmp_path):
    """A mesh path in a scene file is read relative to that file's folder."""
    from workbench.core.scene import Scene

    (tmp_path / "meshes").mkdir()
    write_mesh(tmp_path / "meshes" / "box.ply")
    (tmp_path / "scene.toml").write_text(
        '[camera]\neye = [0, 0, 6]\ntarget = [0, 0, 0]\n\n'
        '[[objects]]\nmesh = "meshes/box.ply"\nmaterial = "brick"\nrotate_deg = [25, 35, 0]\n')
    sc = Scene.load(tmp_path / "scene.toml")
    r = renderer(sc, (W, H), gpu)
    p, _ = cast_host(r, 0, np.array([[W / 2, H / 2]], np.float32))
    assert p[0, 3] == 0


def test_degenerate_triangles_dropped(gpu, tmp_path):
    """Zero-area triangles (a repeated index, collinear vertices) in a mesh file are dropped without error."""
    m = box_mesh()
    v = np.asarray(m.vertices)
    f = np.asarray(m.triangles)
    extra_v = np.array([[0.0, 0.0, 0.5], [0.1, 0.1, 0.5], [0.2, 0.2, 0.5]])  # collinear
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in np.vstack([v, extra_v])]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]
    lines += ["f 1 1 2", "f 9 10 11", "f 3 4 3"]
    path = tmp_path / "degenerate.obj"
    path.write_text("\n".join(lines) + "\n")
    sc, ids, p, _ = hit_map(gpu, {"mesh": str(path)})
    mesh = sc.objects[0].mesh
    assert len(mesh.triangles) == 12
    assert np.all(np.isfinite(mesh.normals))
    _, ids_ref, _, _ = hit_map(gpu, {"mesh": "box", "size": [1.2, 1.0, 0.8]})
    np.testing.assert_array_equal(ids, ids_ref)


# }}}
