"""Pass "resolve" (edges = resolve): the amortized method's edge history against its NumPy
reference (tests/reference/resolve.py) over frames of a still camera (teapot: silhouettes, a
moving light) and of a moving camera and object (a panning box over the wall), from the
method's own inputs; and what it is for: silhouettes improve, the interior is left as it was."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from reference import resolve as ref

from conftest import SESSIONS, camera_table
from workbench.core.scene import Scene
from workbench.engine.methods.amortized import AmortizedSupersampling
from workbench.engine.render import Renderer

W, H = 48, 36


def _scene(name: str) -> Scene:
    if name == "teapot":
        return Scene.load(SESSIONS / "scenes" / "teapot.toml")
    sc = Scene.load(SESSIONS / "scenes" / "disocclusion.toml")
    data = copy.deepcopy(sc.raw)
    data["objects"][1]["motion"] = {"type": "translate", "velocity": [0.15, 0.03, 0]}
    cam = {"eye": [0, 0, 6], "target": [0, 0, 0], "fov_y": 40, "motion": {"type": "pan", "velocity": [-0.04, 0.02, 0]}}
    return Scene.from_dict(data, file="<test>").with_camera(camera_table(cam))


@pytest.mark.parametrize("name", ["teapot", "pan-box"])
def test_resolve_matches_reference(cl_gpu, name):
    """Output to 1e-4 and history to one storage step where kernel and reference take the same
    decision; the decision (history used or not) differs on at most 0.5 % of pixels (float32
    against float64 at the depth-range and frustum thresholds), and is taken on enough pixels to matter."""
    sc = _scene(name)
    r = Renderer(sc, W, H, cl_gpu)  # every device and LANES (resolve.cl is written for LANES pixels)
    m = AmortizedSupersampling(r, seed=3)
    used_total = 0
    last = None
    for t in range(8):
        hist_before = ref.unpack_history(m.history[0].get(), W * H)
        out = m.render(t)
        f = m.color.get().reshape(-1, 3)
        got = out.color.reshape(-1, 3).astype(np.float64)
        want, want_hist, used = ref.resolve(
            f, m.fail.get(), m.surface.p_obj.get(), m.surface.n_obj.get(), sc.frame_record(t, W, H),
            sc.frame_record(last if last is not None else t, W, H), hist_before, W, H, last is not None,
            m.params["beta"], m.params["depth_tol"])
        kernel_used = np.any(np.abs(got - f) > 0, axis=1)
        differ = kernel_used != (used & np.any(np.abs(want - f) > 0, axis=1))
        assert differ.mean() <= 0.005, (t, differ.sum())
        same = ~differ
        np.testing.assert_allclose(got[same], want[same], rtol=0, atol=1e-4, err_msg=f"frame {t}")
        new_hist = ref.unpack_history(m.history[0].get(), W * H)
        # rgb within one 11/11/10 step (the float32 output against float64 at a rounding tie), depth exactly
        np.testing.assert_allclose(new_hist[same, :3], want_hist[same, :3], rtol=0, atol=1 / 1023 + 1e-6)
        np.testing.assert_array_equal(new_hist[:, 3], want_hist[:, 3])
        used_total += int(used.sum())
        last = t
    assert used_total > 0.02 * W * H * 7, used_total


def test_resolve_only_touches_unstable_pixels(gpu):
    """edges = off gives the paper's output; resolve (silhouettes off: their fresh samples change the
    buffers everywhere) changes only pixels next to a failed buffer or
    on a silhouette (the 3×3 samples on more than one object), and it does change silhouette pixels
    whose buffers all reprojected (at 96×72, where some are: at 48×36 nearly every silhouette pixel
    is next to a failure)."""
    sc = _scene("teapot")
    w, h = 2 * W, 2 * H
    a = AmortizedSupersampling(Renderer(sc, w, h), seed=3, silhouettes="off")
    b = AmortizedSupersampling(Renderer(sc, w, h), seed=3, edges="off")
    took_silhouette = 0
    for t in range(6):
        oa, ob = a.render(t), b.render(t)
        fail = ob.maps["fail"] != 0
        obj = a.surface.p_obj.get()[:, 3].reshape(h, w).astype(int)
        near = np.zeros_like(fail)
        lo, hi = obj.copy(), obj.copy()
        pad_f, pad_o = np.pad(fail, 1, mode="edge"), np.pad(obj, 1, mode="edge")
        for dy in range(3):
            for dx in range(3):
                near |= pad_f[dy:dy + h, dx:dx + w]
                lo, hi = np.minimum(lo, pad_o[dy:dy + h, dx:dx + w]), np.maximum(hi, pad_o[dy:dy + h, dx:dx + w])
        silhouette = lo != hi
        changed = np.any(oa.color != ob.color, axis=-1)
        assert not (changed & ~(near | silhouette)).any(), t
        took_silhouette += int((changed & silhouette & ~near).sum())
    assert changed.any() and took_silhouette > 0, "no silhouette away from a failed buffer took the history"
    assert a.state_bytes() == b.state_bytes() + 6 * w * h  # the packed edge history


@pytest.mark.parametrize("opts", [{}, {"silhouettes": "off"}, {"points": "cast"}])
def test_edge_bits_match_numpy(cl_gpu, opts):
    """Pass "gather"'s edge bits (EDGE_BITS, what "resolve"'s unstable test reads) against NumPy:
    bit 0 a buffer failed, bit 1 the sample's object differs from its right neighbour's, bit 2 from
    the one below's (clamped at the border), with and without silhouettes, derived or cast points."""
    sc = _scene("teapot")
    r = Renderer(sc, W, H, cl_gpu)
    m = AmortizedSupersampling(r, seed=3, **opts)
    owner = r.d_owner.get()
    seen = 0
    for t in range(3):
        m.render(t)
        w = m.surface.p_obj.get()[:, 3]
        obj = np.where(w >= 0, owner[np.maximum(w, 0).astype(int)], -1).reshape(H, W)
        right = obj != np.concatenate([obj[:, 1:], obj[:, -1:]], axis=1)
        down = obj != np.concatenate([obj[1:], obj[-1:]], axis=0)
        want = (m.fail.get().reshape(H, W) != 0) | (right << 1) | (down << 2)
        np.testing.assert_array_equal(m.edges.get().reshape(H, W), want, err_msg=f"frame {t}")
        seen |= int(np.bitwise_or.reduce(want, axis=None))
    assert seen == 7  # every bit was set somewhere
