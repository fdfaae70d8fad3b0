"""Robustness (issue 7.3): degenerate geometry, zero-area pixels, the camera crossing geometry,
huge depth ranges and empty frames render with every method, finite, with the kernel guard on;
inputs beyond what float32 kernels can represent are refused with a one-line error naming the
field; and the guard itself names the pass that wrote a NaN.

Every method comes from the registry (stability_report.all_methods()). Images are 32×24 or smaller."""

from __future__ import annotations

import numpy as np
import pyopencl as cl
import pytest

from conftest import REPO, STATIC_CAMERA, make_scene, scene_dict, wall
from workbench.analysis import metrics
from workbench.core.errors import WorkbenchError
from workbench.core.scene import Scene
from workbench.engine.methods import make_method
from workbench.engine.render import DEPTH_MAX, Renderer
from workbench.experiments import stability as stability_report
from workbench.gpu import guard
from workbench.gpu.context import SHADER_DIR

SIZE = (32, 24)


@pytest.fixture(autouse=True)
def kernel_guard():
    with guard.enabled():
        yield


def render_all(scene, frames=3, size=SIZE, gpu_ctx=None, methods=None):
    """{method: [FrameOutput per frame]} for every method, each output checked finite."""
    r = Renderer(scene, *size, gpu_ctx)
    out = {}
    for key in methods or stability_report.all_methods():
        m = make_method(key, r)
        outs = [m.render(t) for t in range(frames)]
        for t, o in enumerate(outs):
            assert np.all(np.isfinite(o.color)), f"{key} frame {t}"
            for name, a in o.maps.items():
                assert np.all(np.isfinite(np.asarray(a, np.float64))), f"{key} frame {t} map {name}"
        out[key] = outs
    return r, out


# {{{ degenerate geometry


def write_obj(path, verts, faces):
    lines = [f"v {x} {y} {z}" for x, y, z in verts] + [f"f {a} {b} {c}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def test_degenerate_triangles_are_dropped(tmp_path, gpu):
    """A mesh with zero-area triangles (repeated vertices, collinear points) among good ones loads
    with only the good ones and renders; one with only degenerate triangles is a clear error."""
    quad = [(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0), (0, 0, 0), (2, 2, 0), (3, 3, 0)]
    path = write_obj(tmp_path / "mixed.obj", quad, [(1, 2, 3), (1, 3, 4), (1, 1, 2), (5, 5, 5), (1, 5, 3),
                                                     (5, 6, 7)])
    sc = make_scene([wall(translate=[0, 0, -1]), {"name": "m", "mesh": path, "material": "wood",
                                                   "translate": [0, 0, 1]}])
    assert len(sc.objects[1].mesh.triangles) == 2  # (1,5,3) and (5,6,7) are collinear, the rest repeat
    _, outs = render_all(sc, frames=2, gpu_ctx=gpu)
    noaa = outs["noaa"][0].color
    assert np.ptp(noaa.reshape(-1, 3), axis=0).max() > 0.05  # the quad and the wall are both seen
    flat = write_obj(tmp_path / "flat.obj", quad, [(1, 1, 2), (5, 6, 7)])
    with pytest.raises(WorkbenchError, match=r"objects\[0\]\.mesh.*degenerate"):
        make_scene([{"mesh": flat, "material": "wood"}])


def test_two_sided_sheet_with_cancelling_normals(tmp_path, gpu):
    """A quad and its reverse on the same vertices (vertex normals sum to zero) renders finite."""
    quad = [(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)]
    path = write_obj(tmp_path / "sheet.obj", quad, [(1, 2, 3), (1, 3, 4), (1, 3, 2), (1, 4, 3)])
    render_all(make_scene([wall(translate=[0, 0, -1]), {"mesh": path, "material": "voronoi",
                                                         "translate": [0, 0, 2]}]), frames=2, gpu_ctx=gpu)


@pytest.mark.parametrize("size", [[1, 1, 0], [1, -1, 1], [0, 0, 0]])
def test_flat_or_negative_box_is_refused(size):
    with pytest.raises(WorkbenchError, match=r"objects\[0\]\.size.*positive"):
        make_scene([{"mesh": "box", "size": size, "material": "wood"}])


def test_thin_geometry_renders(gpu):
    """Boxes and cylinders far thinner than a pixel (1e-3 units at depth 5, 32×24) render finite."""
    objs = [wall(), {"mesh": "box", "size": [6, 1e-3, 1e-3], "material": "wood", "translate": [0, 0.2, 1]},
            {"mesh": "cylinder", "radius": 5e-4, "height": 4, "resolution": 6, "material": "wood",
             "rotate_deg": [90, 0, 0], "translate": [0.3, 0, 1]}]
    render_all(make_scene(objs, dict(STATIC_CAMERA, motion={"type": "pan", "velocity": [0.01, 0, 0]})), gpu_ctx=gpu)


# }}}

# {{{ zero-area pixels and tiny images


def test_plane_seen_edge_on(gpu):
    """The camera in the plane of the wall: every ray grazes it (zero-area footprints, the
    Jacobian of eq. 15 degenerate), under a pan that keeps it edge-on."""
    cam = {"eye": [-12, 0, 0], "target": [0, 0, 0], "fov_y": 40, "motion": {"type": "pan", "velocity": [0.05, 0.01, 0]}}
    render_all(make_scene([wall()], cam), frames=3, gpu_ctx=gpu)


@pytest.mark.parametrize("size", [(1, 1), (1, 7), (7, 1), (3, 2)])
def test_tiny_images(gpu, size):
    """Images of a pixel or a single row or column (no 2×2 neighbourhood anywhere)."""
    cam = dict(STATIC_CAMERA, motion={"type": "pan", "velocity": [0.02, 0.01, 0]})
    render_all(make_scene([wall()], cam), frames=3, size=size, gpu_ctx=gpu)


# }}}

# {{{ the camera crossing geometry


def test_camera_inside_a_box(gpu):
    """The eye inside a closed box: every ray hits its inside faces at depths under 1."""
    r, _ = render_all(make_scene([wall(), {"mesh": "box", "size": [2, 2, 2], "material": "wood",
                                            "translate": [0, 0, 6]}]), gpu_ctx=gpu)
    depth = r.cast(0, r.pixel_centers()).n_obj.get()[:, 3]
    assert np.all((depth > 0) & (depth < 1.01))


def test_object_passes_through_the_camera(gpu):
    """A slab flies through the eye (in front, around, then behind it): every frame finite, and the
    wall reappears behind it."""
    slab = {"mesh": "box", "size": [3, 3, 0.4], "material": "wood", "translate": [0, 0, 4.5],
            "motion": {"type": "translate", "velocity": [0, 0, 0.5]}}
    r, _ = render_all(make_scene([wall(), slab]), frames=7, gpu_ctx=gpu)
    ids = [r.cast(t, r.pixel_centers()).p_obj.get()[:, 3] for t in (0, 3, 6)]
    assert np.mean(ids[0] == 1) > 0.3 and np.all(ids[1] == 1) and np.all(ids[2] == 0)


def test_near_plane_crossing_by_the_camera(gpu):
    """The camera dollies through the wall: the wall at depths down to 1e-3, then behind the eye."""
    cam = dict(STATIC_CAMERA, eye=[0, 0, 0.3], motion={"type": "pan", "velocity": [0, 0, -0.1]})
    render_all(make_scene([wall(), wall(translate=[0, 0, -20], name="far")], cam), frames=6, gpu_ctx=gpu)


# }}}

# {{{ depth range


def test_huge_depth_range(gpu):
    """A ball 0.05 units from the eye before a wall 1e5 units away (beyond the half-float depth of
    the history buffers): finite everywhere; the far wall never reprojects (its stored depth is
    clamped to DEPTH_MAX), the near ball does."""
    objs = [wall(size=[4e6, 4e6], translate=[0, 0, -1e5], params={"scale": 1.0}),
            {"mesh": "sphere", "radius": 0.02, "material": "voronoi", "translate": [0, 0, 5.93]}]
    r, outs = render_all(make_scene(objs), frames=4, gpu_ctx=gpu)
    surf = r.cast(3, r.pixel_centers())
    depth, obj = surf.n_obj.get()[:, 3], surf.p_obj.get()[:, 3]
    assert depth.max() == DEPTH_MAX and depth[obj == 1].max() < 0.1
    fail = outs["jittered"][3].maps["fail"].ravel()
    assert np.all(fail[obj == 0] == 1) and np.mean(fail[obj == 1] == 0) > 0.9


def test_all_background_frame(gpu, tmp_path):
    """Nothing in view: every method gives the background (to float rounding of its box filter), no
    extra evaluation, and a run's reports survive a PSNR of inf (identical images)."""
    from workbench.engine.loop import run
    from workbench.engine.session import Session
    from workbench.io import report

    sc = make_scene([wall(translate=[0, 0, 20])])
    _, outs = render_all(sc, gpu_ctx=gpu)
    bg = np.asarray(sc.background, np.float32)
    for key, o in outs.items():
        np.testing.assert_allclose(o[-1].color, np.broadcast_to(bg, o[-1].color.shape), atol=1e-6, err_msg=key)
    assert np.all(outs["amortized"][-1].maps["eval"] == 1)
    res = run(Session(scene=sc, size=SIZE, frames=3, methods=["noaa", "amortized"], gt_samples=4), progress=False)
    assert metrics.psnr(res.showcase["groundtruth"], res.showcase["noaa"]) > 80  # inf, or float rounding of 4 × bg/4
    summary = report.write_all(res, tmp_path / "out")
    assert summary["methods"]["amortized"]["stability"]["error_region_max_px"] == 0
    text = (tmp_path / "out" / "summary.json").read_text()
    assert "NaN" not in text and "Infinity" not in text


# }}}

# {{{ inputs beyond float32: clear errors, not NaN


@pytest.mark.parametrize("objects,light,camera,field", [
    ([wall(params={"scale": 1e9})], None, None, "objects[0].params.scale"),
    ([wall(params={"bump": 1e20})], None, None, "objects[0].params.bump"),
    ([wall(material="voronoi", params={"groove": 0.0, "jitter": 0.0})], None, None, "objects[0].params.groove"),
    ([wall(size=[4e7, 4e7])], None, None, "objects[0].params.scale"),
    ([wall(scale=1e30)], None, None, "objects[0].scale"),
    ([wall()], {"position": [0, 0, 1e20]}, None, "lights[0].position"),
    ([wall(motion={"type": "translate", "velocity": [1e300, 0, 0]})], None, None, "objects[0].motion"),
    ([wall()], None, dict(STATIC_CAMERA, motion={"type": "pan", "velocity": [0, 0, 1e308]}), "camera.eye"),
    ([wall()], None, dict(STATIC_CAMERA, motion={"type": "keyframes", "keys": [
        {"frame": 0, "eye": [0, 0, 6], "target": [0, 0, 0]}, {"frame": 2, "eye": [0, 0, 0], "target": [0, 0, 0]}]}),
     "camera.target"),
    ([wall()], None, dict(STATIC_CAMERA, motion={"type": "orbit", "degrees_per_frame": 1e300}),
     "camera.motion.degrees_per_frame"),
])
def test_unrepresentable_input_is_refused(gpu, objects, light, camera, field):
    """Values that made NaN (or a ValueError) in float32 shading or transforms before are a
    WorkbenchError naming the field, at load or at the first frame that reaches them."""
    with pytest.raises(WorkbenchError) as ei:
        sc = Scene.from_dict(scene_dict(objects, camera, light))
        r = Renderer(sc, 8, 6, gpu)
        for t in range(3):
            make_method("noaa", r).render(t)
    msg = str(ei.value)
    assert f"'{field}'" in msg and "\n" not in msg, msg


# }}}

# {{{ the kernel guard


NAN_KERNEL = """
__kernel void make_nan(__global const float* r_in, __global float4* rw_out, __global uint* rw_count, int n) {
    int i = get_global_id(0);
    if (i >= n) return;
    rw_out[i] = (float4)(r_in[i] / r_in[i], 1.0f, 2.0f, 3.0f);   // 0/0 = NaN where r_in is 0
    rw_count[i] = 7u;
}
"""


def nan_pass(gpu, values):
    k = cl.Kernel(cl.Program(gpu.ctx, NAN_KERNEL).build(), "make_nan")
    src = gpu.to_device(np.asarray(values, np.float32))
    out = gpu.empty((len(values), 4), np.float32)
    count = gpu.empty((len(values),), np.uint32)
    gpu.run_1d("nan_test", k, len(values), src, out, count)
    return out.get()


def test_guard_names_the_pass_and_the_buffer(gpu):
    """A kernel that writes NaN: the guard raises naming the pass, the kernel and the written
    argument, with the count and the first bad item; finite output passes; off, nothing is checked."""
    assert np.all(nan_pass(gpu, [1.0, 2.0, 3.0]) == [[1, 1, 2, 3]] * 3)
    with pytest.raises(guard.NonFiniteOutput) as ei:
        nan_pass(gpu, [1.0, 0.0, 3.0, 0.0])
    msg = str(ei.value)
    assert "pass 'nan_test'" in msg and "make_nan" in msg and "'rw_out'" in msg and "2 non-finite" in msg
    assert "first at item 1" in msg and "r_in" not in msg
    with guard.enabled(False):
        assert np.isnan(nan_pass(gpu, [0.0])[0, 0])


def test_a_float_range_ends_with_its_buffer(gpu):
    """A buffer declared part floats, part packed bits (guard.float_range) is checked on its float
    range alone while it lives; once it is freed, a new buffer at the same address (the allocator
    hands addresses on) is checked whole. One CI run's NaN test above passed without raising so."""
    import gc
    import types

    a = gpu.zeros((8,), np.float32)
    guard.float_range(a, 0, 2)
    addr = guard._address(a)
    assert guard._float_range(a, 8) == (0, 2)
    del a
    gc.collect()
    reused = types.SimpleNamespace(int_ptr=addr)  # what the next buffer at that address looks like here
    assert guard._float_range(reused, 8) == (0, 8)


def test_guard_reads_written_buffers_from_the_signature():
    """Written arguments are the non-const __global pointers (the rw_ ones); element types are read."""
    src = (SHADER_DIR / "amortized" / "update.cl").read_text()
    sig = guard.parse_signature(src, "update")
    written = {a.name: (a.base, a.lanes) for a in sig if a.written}
    assert written == {"rw_buffers": ("half", 1), "rw_n_next": ("uchar", 1), "rw_color": ("float", 1),
                       "rw_alpha": ("float", 1), "rw_evals": ("uchar", 1)}
    assert {a.name for a in sig if not a.written} >= {"r_sample", "r_alpha_slice", "width", "tau_e"}


# }}}


def test_run_stopped_mid_frame_leaves_no_kernel_reading_freed_memory(tmp_path):
    """A run that stops on bad input after its first frame (a light that leaves the float range at
    frame 1) drops its renderer while kernels may still read the casts' host arrays: the renderer
    drains the queue first. Before that, 40 such runs in one process crashed (SIGSEGV) in every try."""
    import subprocess
    import sys

    code = f"""
import sys, pathlib
sys.path.insert(0, {str(REPO / 'tests')!r})
import test_bad_input as T
from workbench.cli import main
files, target, args, _ = T.CASES["scene_light_overflows"]
for i in range(40):
    d = pathlib.Path({str(tmp_path)!r}) / str(i)
    d.mkdir()
    T.write_files(d, files)
    assert main(["run", str(d / target), "--out", str(d / "out"), "--quiet", "--size", "16x12",
                 "--gt-samples", "16", *args]) == 2
"""
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, (res.returncode, res.stderr[-2000:])
