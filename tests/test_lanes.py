"""LANES (issue 18): one kernel source compiled for one pixel per work-item (LANES = 1, the GPU
form) or eight (LANES = 8, PoCL's SIMD form).

- the device probe picks LANES by device type; WORKBENCH_LANES=1|8 overrides it (anything else is
  one line naming the variable); every program is built with -DLANES; summary.json says "lanes";
- pass "shade" against its NumPy reference (tests/reference/shade.py) on every device and LANES
  (conftest.cl_gpu): the static layer to 1e-6 (bit for bit on PoCL: the materials use IEEE
  operations only), the lit colour to 1e-4 (the reference carries points and normals to world
  space in float64; the kernel in float32 with dot(), and the specular power amplifies that);
- LANES = 1 and LANES = 8 give the same images bit for bit on PoCL, for whole frames of every
  shipped method (colour and maps) and for a whole run's metrics: the 8-lane materials, noise and
  lighting are the one-sample code lane by lane (materials.cl), and "rays" runs the same float
  built-ins (log, sincos, sqrt; correctly rounded sqrt) on float and float8 (measured: 0 differing
  bits). Should another device round its vector built-ins differently, the bound the issue sets
  (PSNR within 0.05 dB per method) is what test_run_metrics_match_across_lanes would be relaxed to.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from reference import shade as ref

from conftest import BRICK_PAN, SESSIONS, make_scene, renderer, wall
from workbench.gpu import context

pytestmark = pytest.mark.requires_opencl


# {{{ the probe


def test_probe_picks_lanes_by_device_type(gpu, monkeypatch):
    """8 on a CPU device (PoCL), 1 on a GPU or accelerator; the default context follows the probe."""
    monkeypatch.delenv(context.LANES_ENV, raising=False)
    for info in context.devices():
        assert context.choose_lanes(info) == (8 if "CPU" in info.type.split("/") else 1)
    assert context.GpuContext(gpu.info.spec).lanes == context.choose_lanes(gpu.info)
    assert gpu.local_1d & (gpu.local_1d - 1) == 0, "local sizes are powers of two (the scan needs it)"


@pytest.mark.parametrize("value,lanes", [("1", 1), ("8", 8), (" 8 ", 8)])
def test_lanes_override(monkeypatch, value, lanes):
    monkeypatch.setenv(context.LANES_ENV, value)
    g = context.GpuContext()
    assert g.lanes == lanes
    assert context.choose_lanes(g.info, "1") == 1


@pytest.mark.parametrize("value", ["4", "x", "0"])
def test_bad_lanes_is_one_line(monkeypatch, value):
    monkeypatch.setenv(context.LANES_ENV, value)
    with pytest.raises(context.GpuError) as e:
        context.GpuContext()
    msg = str(e.value)
    assert "\n" not in msg and "WORKBENCH_LANES" in msg and repr(value.strip()) in msg


def test_every_program_is_built_with_lanes(cl_gpu):
    prg = cl_gpu.program("accumulate.cl")
    opts = prg.get_build_info(cl_gpu.device, context.cl.program_build_info.OPTIONS)
    assert f"-DLANES={cl_gpu.lanes}" in opts.split()


# }}}

# {{{ pass "shade" against its reference


def four_materials():
    """A brick wall with a marble, a wood and a voronoi panel in front of it, background around."""
    objs = [wall(size=[5, 3.6]),
            {"name": "marble", "mesh": "plane", "size": [1.2, 1.2], "translate": [-1.4, 0.5, 0.5],
             "material": "marble_checker"},
            {"name": "wood", "mesh": "box", "size": [1, 1, 0.6], "translate": [0.2, -0.6, 0.8], "material": "wood"},
            {"name": "cells", "mesh": "sphere", "size": [0.6], "translate": [1.4, 0.6, 0.6], "material": "voronoi"}]
    return make_scene(objs)


@pytest.fixture(scope="module")
def four_scene():
    return four_materials()


@pytest.mark.parametrize("static", [False, True], ids=["colour", "static_out"])
def test_shade_matches_reference(cl_gpu, four_scene, static):
    w, h = 61, 37  # a partial last group of LANES samples
    r = renderer(four_scene, (w, h), cl_gpu)
    surf = r.cast(2, r.pixel_centers())
    st = cl_gpu.zeros((2 * surf.n, 4), np.float32) if static else None
    got = r.shade(2, surf, static=st).get()
    p_obj, n_obj = surf.p_obj.get(), surf.n_obj.get()
    assert len(np.unique(p_obj[:, 3])) == 5, "every object and background are in view"
    kinds = [o.info.id for o in four_scene.objects]
    params = np.stack([o.params for o in four_scene.objects]).astype(np.float32)
    want, want_static = ref.shade(p_obj, n_obj, four_scene.frame_record(2, w, h), kinds, params)
    np.testing.assert_allclose(got[:, 3], want[:, 3], rtol=0, atol=0)
    np.testing.assert_allclose(got[:, :3], want[:, :3], rtol=0, atol=1e-4)
    if static:
        np.testing.assert_allclose(st.get().reshape(-1, 2, 4), want_static, rtol=0, atol=1e-6)


# }}}

# {{{ LANES = 1 and LANES = 8 give the same images (PoCL)


def pocl_at(lanes: int):
    info = context.default_device(context.devices())
    if not info.pocl:
        pytest.skip("PoCL is not present")
    from conftest import _CONTEXTS

    d = context.default_context()
    if (d.info.spec, d.lanes) == (info.spec, lanes):
        return d
    return _CONTEXTS.setdefault((info.spec, lanes), context.GpuContext(info.spec, lanes=lanes))


METHODS = ["noaa", "jittered", "ss4", "amortized", "taa"]


@pytest.mark.parametrize("session", ["brick_pan", "teapot", "indoor", "moving_light", "figure"])
def test_whole_frames_are_the_same_bits_at_lanes_1_and_8(session):
    """Every shipped method, 5 frames of each session at 48×36: colour and every map, bit for bit."""
    from workbench.engine.methods import make_method
    from workbench.engine.session import load

    s = load(SESSIONS / f"{session}.toml")
    frames = {}
    for lanes in (1, 8):
        r = renderer(s.scene, (48, 36), pocl_at(lanes))
        out = []
        for key in METHODS:
            m = make_method(key, r, s.params.get(key), seed=s.seed)
            for t in range(s.start, s.start + 5):
                f = m.render(t)
                out.append((key, t, f.color, f.evals, f.maps))
        frames[lanes] = out
    for (key, t, c1, e1, m1), (_, _, c8, e8, m8) in zip(frames[1], frames[8]):
        assert np.array_equal(c1, c8), f"{session}: {key} frame {t}: colour differs between LANES 1 and 8"
        assert np.array_equal(e1, e8) and m1.keys() == m8.keys()
        for name in m1:
            assert np.array_equal(m1[name], m8[name], equal_nan=True), f"{session}: {key} frame {t}: map {name}"


def test_gather_with_cast_points_is_the_same_bits_at_lanes_1_and_8():
    """Amortized with points = cast (x_c and x_q cast, not derived) on disocclusion's edges: "gather"
    takes each lane's own object maps at LANES 8 where its 8 pixels see several objects, the one
    object's scalars at LANES 1 (unless the pixel's quadrant sees another object than its center);
    the same bits either way. (That the maps are the right ones the reference tests check.)"""
    from workbench.engine.methods import make_method
    from workbench.engine.session import load

    s = load(SESSIONS / "disocclusion.toml")
    out = {}
    for lanes in (1, 8):
        r = renderer(s.scene, (48, 36), pocl_at(lanes))
        m = make_method("amortized", r, {**(s.params.get("amortized") or {}), "points": "cast"}, seed=s.seed)
        out[lanes] = [(m.render(t).color, m.fail.get(), m.aux.get()) for t in range(s.start, s.start + 5)]
    edges = 0
    for (c1, f1, a1), (c8, f8, a8) in zip(out[1], out[8]):
        assert np.array_equal(c1, c8) and np.array_equal(f1, f8) and np.array_equal(a1, a8)
        edges += int((f8 != 0).sum())
    assert edges > 0, "no reprojection failed: the edges this test is about were not drawn"


def test_gpu_configuration_on_pocl_is_the_same_bits():
    """What the probe picks for a GPU (LANES 1, 1-D local size 256, scan 256 × 16, gather's local size
    left to the driver), forced on PoCL:
    every method's frames equal the default's bit for bit (teapot: silhouettes, adaptive samples)."""
    from workbench.engine.methods import make_method
    from workbench.engine.session import load

    info = context.default_device(context.devices())
    gpu_like = context.GpuContext(info.spec, lanes=1)
    gpu_like.local_1d, gpu_like.scan_group, gpu_like.scan_chunk = 256, 256, 16
    gpu_like.local_gather = None  # "gather": the driver's choice
    s = load(SESSIONS / "teapot.toml")
    out = {}
    for name, g in (("gpu", gpu_like), ("default", pocl_at(8))):
        r = renderer(s.scene, (40, 30), g)
        methods = [make_method(k, r, s.params.get(k), seed=s.seed) for k in ("noaa", "amortized")]
        out[name] = [m.render(t).color for m in methods for t in range(s.start, s.start + 4)]
    for a, b in zip(out["gpu"], out["default"]):
        np.testing.assert_array_equal(a, b)


def test_gather_local_size_and_padded_rows_change_no_byte():
    """Pass "gather" at PoCL's own local size and at GpuContext.local_gather ((8, 1) on a CPU), its
    row padded to whole work-groups (100 px at LANES 8: 13 work-items, launched as 16, the last 3
    past the row): amortized's colour, maps, buffers and N bit for bit, over frames with adaptive
    samples (brick pan's pan, the teapot's silhouettes)."""
    from workbench.engine.methods import make_method
    from workbench.engine.session import load

    info = context.default_device(context.devices())
    for session in ("brick_pan", "teapot"):
        s = load(SESSIONS / f"{session}.toml")
        out = {}
        for local in ((8, 1), None):
            g = context.GpuContext(info.spec, lanes=8)
            g.local_gather = local
            r = renderer(s.scene, (100, 37), g)
            m = make_method("amortized", r, s.params.get("amortized"), seed=s.seed)
            frames = []
            for t in range(s.start, s.start + 6):
                f = m.render(t)
                # (the buffers as bytes: RELIGHT's packed normal planes are not halves, some read as NaN)
                frames.append((f.color, f.maps, m.buffers.get().tobytes(), m.n_buf[0].get()))
            out[local] = frames
        assert context.GpuContext(info.spec, lanes=8).local_gather == (8, 1), "the CPU default this test is about"
        for (c1, m1, b1, n1), (c2, m2, b2, n2) in zip(out[(8, 1)], out[None]):
            assert np.array_equal(c1, c2) and b1 == b2 and np.array_equal(n1, n2), session
            assert all(np.array_equal(m1[k], m2[k], equal_nan=True) for k in m1), session
        assert any((f[1]["eval"] > 1).any() for f in out[None]), f"{session}: no adaptive samples drawn"


def test_user_shader_scene_is_the_same_bits_at_lanes_1_and_8():
    """A user shader beside built-in materials (examples/scenes/stripes.cl): colour and static layer
    alike at LANES 1 (one-sample dispatch) and 8 (8-lane groups mixing user and built-in lanes)."""
    from test_user_shaders import _mixed_scene

    scene = _mixed_scene(True)
    got = {}
    for lanes in (1, 8):
        r = renderer(scene, (48, 36), pocl_at(lanes))
        surf = r.cast(0, r.pixel_centers())
        st = r.gpu.zeros((2 * surf.n, 4), np.float32)
        got[lanes] = (r.shade(0, surf).get(), r.shade(0, surf, static=st).get(), st.get())
        assert (surf.p_obj.get()[:, 3] == 2).sum() > 50, "the user-shaded panel is in view"
    for a, b in zip(got[1], got[8]):
        np.testing.assert_array_equal(a, b)


def test_run_metrics_match_across_lanes():
    """A whole run (ground truth, metrics) at LANES 1 and 8: the same quality figures per method
    (the issue's bound is PSNR within 0.05 dB; on PoCL they are equal), and the summary says lanes."""
    from workbench.engine.loop import run
    from workbench.engine.session import load

    s = dataclasses.replace(load(BRICK_PAN), size=(48, 36), frames=4, gt_samples=4,
                            methods=["noaa", "amortized", "ss4"])
    sums = {}
    for lanes in (1, 8):
        res = run(s, renderer=renderer(s.scene, s.size, pocl_at(lanes)), progress=False)
        sums[lanes] = json.loads(json.dumps(res.summary()))
        assert sums[lanes]["lanes"] == lanes
    for key in s.methods:
        a, b = sums[1]["methods"][key], sums[8]["methods"][key]
        assert abs(a["psnr_mean"] - b["psnr_mean"]) <= 0.05
        assert (a["psnr_mean"], a["ssim_mean"], a["flip_mean"]) == (b["psnr_mean"], b["ssim_mean"], b["flip_mean"])


def test_summary_json_says_lanes(tmp_path, monkeypatch):
    """`workbench run` with WORKBENCH_LANES=1 writes "lanes": 1 (the default context is put back after)."""
    from workbench.cli import main

    saved = context._DEFAULT
    monkeypatch.setenv(context.LANES_ENV, "1")
    try:
        assert main(["run", str(BRICK_PAN), "--size", "32x24", "--frames", "1", "--gt-samples", "4",
                     "--methods", "noaa", "--quiet", "--out", str(tmp_path)]) == 0
    finally:
        context._DEFAULT = saved
    assert json.loads((tmp_path / "summary.json").read_text())["lanes"] == 1


# }}}
