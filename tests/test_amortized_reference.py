"""Amortized supersampling (SPEC §6.4): the kernels gather, residual and update against the NumPy
reference of the whole frame (tests/reference/amortized.py), over several frames of moving scenes,
and the bilinear form of the tent reconstruction (eq. 18, 19) against the 16-tap sum (eq. 16, 17).

Every frame, the method's own inputs are captured (the surfaces at the pixel and quadrant centers,
the shaded sample, the adaptive samples) with its state before the frame (buffers, N, ring, τ_k);
the reference runs the frame from exactly those, and the two must agree:

  fail mask, eval map, N   exactly, except at the pixels the reference marks as near-ties (a
                           floor, border, tent-clamp or depth decision within 2e-4 px / 1e-4
                           relative of its threshold, a rounding within 1e-3 of half-way): float32
                           against float64 may go either way there. They are few (bounded below
                           per output, test_unsure_pixels_are_few);
  α                        1e-5 (float32 arithmetic, table lookup)
  colour                   1e-4 absolute
  the written buffer       float16 storage: 1e-3 relative (one half-float step, 2^-10) + 1e-4,
                           its depth exactly, the three other buffers bit for bit
  b~, f~                   1e-4 (tent weights carry float32 position error ~1e-5 px)
  ring, ε^ (DYNAMIC)       the new byte exactly, ε^ to 1e-6 plus the reference's bound for bytes
                           on a near-tie, the old bytes bit for bit. α_τε magnifies a one-step
                           byte difference (up to ~1e-2 in α), so α, colour, N and the buffer are
                           compared with a reference update pass fed the kernel's ε^, once that
                           ε^ has been checked.
"""

from __future__ import annotations

import copy
import functools
import time

import numpy as np
import pyopencl as cl
import pytest
from reference import amortized as ref
from reference.toon import toon_lighting

from conftest import REPO, SESSIONS, camera_table
from workbench.core.scene import Scene
from workbench.engine.alpha_table import update_index
from workbench.engine.methods.amortized import AmortizedSupersampling, K
from workbench.engine.render import KERNEL_DEFINES, Renderer
from workbench.gpu.context import SHADER_DIR

W, H = 40, 30
SEED = 5
SCENES = SESSIONS / "scenes"

# Near-ties allowed, as a fraction of pixel-frames once every buffer has been written (t >= K).
# Measured on these scenarios (mean over those frames, worst scenario): fail mask 0.8%, α and
# colour 0.9%, N 0.8%, ring byte 0.4%; the bounds leave about 2x room. Almost all are step-3
# tests on a tent-clamp or floor boundary at the moving box and ball silhouettes.
UNSURE_MAX = {"fail": 0.02, "alpha": 0.02, "color": 0.02, "N": 0.02, "ring": 0.01}


# {{{ capturing the method's inputs


class Recording(AmortizedSupersampling):
    """AmortizedSupersampling that keeps the host copies of what it hands to the kernels."""

    def _render(self, t: int):
        r = self.r
        casts, shades, statics = [], [], []
        cast, cast_jittered, shade = r.cast, r.cast_jittered, r.shade

        def rec_cast(tt, px):
            surf = cast(tt, px)
            casts.append(surf)
            return surf

        def rec_cast_jittered(tt, *args, **kw):
            surf = cast_jittered(tt, *args, **kw)
            casts.append(surf)
            return surf

        def rec_shade(tt, surf, out=None, static=None):
            res = shade(tt, surf, out, static)
            shades.append(res)
            if static is not None:
                statics.append(static.get())
            return res

        # Instance attributes: Renderer.sample and sample_jittered use them too.
        r.cast, r.cast_jittered, r.shade = rec_cast, rec_cast_jittered, rec_shade
        try:
            out = super()._render(t)
        finally:
            del r.cast, r.cast_jittered, r.shade
        # Calls in order: sample_jittered(x_q + g) = cast + shade, then cast(centers), cast(x_q) with
        # points = cast, then [sample(extra)]. With points = derived the reference derives the
        # pixel and quadrant centers from the sample itself (ref.derive, float64), as "gather" does.
        p_s, n_s = casts[0].p_obj.get(), casts[0].n_obj.get()
        if self.params["points"] == "cast":
            c = (casts[1].p_obj.get(), casts[1].n_obj.get(), casts[2].p_obj.get(), casts[2].n_obj.get())
        else:
            c = ref.derive(p_s, n_s, self.r.scene.frame_record(t, r.width, r.height),
                           ref.PHI[update_index(t, self.params["order"])], r.width, r.height)
        self.captured = dict(p_center=c[0], n_center=c[1], p_quad=c[2], n_quad=c[3], sample=shades[0].get(),
                             p_sample=p_s, n_sample=n_s, static=statics[0].reshape(-1, 2, 4) if statics else None)
        return out

    def _adaptive_samples(self, t):
        extra, base, static = super()._adaptive_samples(t)
        self.captured_extra = extra.get()
        self.captured_extra_static = static.get()
        return extra, base, static


def run_frames(scene: Scene, frames: int, gpu=None, **params) -> list[dict]:
    """Render frames 0..frames-1 (on `gpu`, default: the default context) and run the reference on
    each from the same inputs and state."""
    r = Renderer(scene, W, H, gpu)
    m = Recording(r, seed=SEED, **params)
    n = W * H
    out = []
    for t in range(frames):
        have = m.last_t is not None
        tau = list(m.tau)
        packed = m.relight and not m.native
        state = ref.State(buffers=ref.unpack_buffers(m.buffers.get(), n, packed),
                          n_prev=m.n_buf[0].get().copy() if have else np.zeros(n, np.uint8),
                          has_buffer=sum(1 << k for k in range(K) if tau[k] is not None),
                          ring=m.ring.get().copy() if m.dynamic else None)
        frame_prev = scene.frame_record(m.last_t if have else t, W, H)
        fo = m.render(t)
        cap = m.captured
        fail = fo.maps["fail"].reshape(-1).astype(np.uint8)
        inp = ref.Inputs(cap["p_center"], cap["n_center"], cap["p_quad"], cap["n_quad"], cap["sample"],
                         scene.frame_record(t, W, H), frame_prev,
                         [scene.frame_record(tk if tk is not None else t, W, H) for tk in tau],
                         ref.unpack_extra(m.captured_extra, fail), owner=r.d_owner.get())
        if m.relight:
            lit = m.static_lit.get() if m.static_lit is not None else None
            # pass "static_lit" on the frame's sample (captured before it; the extras after it)
            inp.static = cap["static"] if lit is None else \
                ref.static_lit(cap["static"], cap["sample"], cap["p_sample"], r.d_owner.get(), lit)
            inp.extra_static = ref.unpack_extra(m.captured_extra_static, fail, 8).reshape(n, K, 2, 4) \
                if m.params["adaptive"] == "on" else None
            inp.shininess = r.d_shininess.get()
            inp.lightings = {o: functools.partial(toon_lighting, prm=ob.params) for o, ob in enumerate(scene.objects)
                             if ob.material == "toon.cl"} or None  # a user lighting (examples/scenes/toon.cl)
        prm = ref.Params(i=update_index(t, m.params["order"]), ring_slot=t % K, table=m._table,  # the table it used
                         tau_b=m.params["tau_b"], tau_e=m.params["tau_e"], depth_tol=m.params["depth_tol"],
                         dynamic=m.dynamic, adaptive=m.params["adaptive"] == "on", relight=m.relight,
                         native=m.native, silhouettes=m.silhouettes)
        t0 = time.perf_counter()
        res = ref.amortized_frame(inp, state, prm, W, H)
        # The update pass from the kernel's ε^ (checked against res.eps_hat in test_residual).
        upd = ref.amortized_frame(inp, state, prm, W, H, eps_for_alpha=fo.maps["residual"].reshape(-1)) \
            if m.dynamic else res
        got = dict(color=m.color.get().reshape(-1, 3).astype(np.float64), fail=fail,  # eq. 20, before "resolve"
                   evals=fo.evals.reshape(-1), n_next=fo.maps["N"].reshape(-1),
                   alpha=fo.maps["alpha"].reshape(-1).astype(np.float64),
                   buffers=ref.unpack_buffers(m.buffers.get(), n, packed), n_buf=m.n_buf[0].get().copy(),
                   b_tilde=m.b_tilde.get().astype(np.float64), f_tilde=m.f_tilde.get().astype(np.float64),
                   eps_hat=fo.maps["residual"].reshape(-1).astype(np.float64) if m.dynamic else None,
                   ring=m.ring.get().copy() if m.dynamic else None,
                   static=m.static.get().reshape(-1, 2, 4) if m.relight else None)
        out.append(dict(t=t, prm=prm, inp=inp, state=state, tau=tau, ref=res, upd=upd, got=got,
                        obj=cap["p_center"][:, 3], ref_s=time.perf_counter() - t0, dynamic=m.dynamic, cap=cap,
                        points=m.params["points"],
                        frame_now=scene.frame_record(t, W, H)))
    return out


def _with(scene: Scene, **changes) -> Scene:
    """The scene rebuilt from its data with motions={object index: motion} and/or camera=... replaced."""
    data = copy.deepcopy(scene.raw)
    for o, motion in changes.get("motions", {}).items():
        data["objects"][o]["motion"] = motion
    if "camera" in changes:
        data["camera"] = changes["camera"]
    return Scene.from_dict(data, file="<test>")


def scenario(name: str):
    if name == "pan-irregular":  # camera pan over the brick wall: the edge entering the view fails
        cam = {"eye": [0, 0, 6], "target": [0, 0, 0], "fov_y": 40,
               "motion": {"type": "pan", "velocity": [0.06, 0.025, 0]}}
        return Scene.load(SCENES / "brick.toml").with_camera(camera_table(cam)), 12, {"tau_b": 0.1}
    if name == "disocclusion-round-robin":  # a box sliding across the wall, static camera, no residual
        return (Scene.load(SCENES / "disocclusion.toml"), 10,
                {"order": "round_robin", "residual": "off", "shading": "paper"})
    if name == "disocclusion-cast":  # the same with the pixel and quadrant centers cast, not derived
        return Scene.load(SCENES / "disocclusion.toml"), 8, {"points": "cast", "residual": "off", "shading": "paper"}
    if name == "disocclusion-pan-dynamic":  # a faster box and a panning camera; residual on, no adaptive
        sc = _with(Scene.load(SCENES / "disocclusion.toml"),
                   motions={1: {"type": "translate", "velocity": [0.15, 0.03, 0]}},
                   camera={"eye": [0, 0, 6], "target": [0, 0, 0], "fov_y": 40,
                           "motion": {"type": "pan", "velocity": [-0.04, 0.02, 0]}})
        return sc, 9, {"adaptive": "off", "tau_b": 0.5, "depth_tol": 0.02, "tau_e": 0.01, "shading": "paper"}
    if name == "moving-light-dynamic":  # a light orbiting a specular ball, slow pan: the residual path (§6)
        sc = Scene.load(SCENES / "moving_light.toml")
        cam = dict(sc.raw["camera"], motion={"type": "pan", "velocity": [0.02, -0.01, 0]})
        return sc.with_camera(camera_table(cam)), 10, {"tau_e": 0.01, "depth_tol": 0.1, "shading": "paper"}
    if name == "moving-light-relight":  # the same with the static layer amortized and lit every frame
        sc = Scene.load(SCENES / "moving_light.toml")
        cam = dict(sc.raw["camera"], motion={"type": "pan", "velocity": [0.02, -0.01, 0]})
        return sc.with_camera(camera_table(cam)), 10, {"depth_tol": 0.1, "shading": "relight"}
    if name == "moving-light-native":  # §6's alternative: the albedo amortized, lit with the frame's sample
        sc = Scene.load(SCENES / "moving_light.toml")
        cam = dict(sc.raw["camera"], motion={"type": "pan", "velocity": [0.02, -0.01, 0]})
        return sc.with_camera(camera_table(cam)), 8, {"depth_tol": 0.1, "shading": "native"}
    if name in ("toon-relight", "toon-native"):  # a user shader's own lighting on relit buffers
        return Scene.load(REPO / "examples" / "scenes" / "toon.toml"), 8, {"shading": name.split("-")[1]}
    if name == "disocclusion-relight":  # relit (a moving box), the still wall's lit colour amortized as it is
        return Scene.load(SCENES / "disocclusion.toml"), 8, {}
    if name == "teapot-relight":  # several objects and materials, relit (the default where light moves)
        return Scene.load(SCENES / "teapot.toml"), 8, {}
    raise KeyError(name)


SCENARIOS = ["pan-irregular", "disocclusion-round-robin", "disocclusion-cast", "disocclusion-pan-dynamic",
             "moving-light-dynamic", "moving-light-relight", "moving-light-native", "teapot-relight",
             "disocclusion-relight",
             "toon-relight", "toon-native"]
_RUNS: dict[tuple[str, str, int], list[dict]] = {}


@pytest.fixture(params=SCENARIOS)
def frames(request, cl_gpu):
    """The scenario's frames on every device and LANES (conftest.cl_gpu): gather, update and resolve
    take LANES pixels per work-item."""
    name = request.param
    key = (name, cl_gpu.info.spec, cl_gpu.lanes)
    if key not in _RUNS:
        sc, n_frames, params = scenario(name)
        _RUNS[key] = run_frames(sc, n_frames, cl_gpu, **params)
        for f in _RUNS[key]:
            f["name"] = name
    return _RUNS[key]


def where(mask: np.ndarray) -> str:
    idx = np.flatnonzero(mask)[:8]
    return ", ".join(f"(x={p % W}, y={p // W})" for p in idx)


# }}}


# {{{ kernel against the reference, frame by frame


def test_scenario_exercises_the_method(frames):
    """The scenario writes and re-reads every buffer and produces history (α < 1), failures,
    adaptive samples where asked for, and motion (not every texel reprojects to itself)."""
    last = frames[-1]
    assert all(tk is not None for tk in last["tau"]), "every buffer was written before the last frame"
    assert len({f["prm"].i for f in frames}) == K
    reread = [f for f in frames if f["t"] >= K and f["t"] - min(f["tau"]) >= K]
    assert reread, "some frame reads a buffer written K or more frames earlier"
    later = [f for f in frames if f["t"] >= K]
    assert all((f["got"]["alpha"] < 1).mean() > 0.1 for f in later[1:]), "history accumulates"
    assert max(f["got"]["n_next"].max() for f in frames) >= len(later), "N grows with the frames seen"
    assert all(0 < (f["got"]["fail"] != 0).mean() < 0.5 for f in later), "some, not most, pixels fail"
    adaptive = frames[0]["prm"].adaptive
    assert any((f["got"]["evals"] > 1).any() for f in later) == adaptive
    assert all((f["got"]["evals"] == 1).all() for f in frames) != adaptive
    assert max(np.abs(f["ref"].velocity).max() for f in later) > 0.05, "something moves"


def test_unsure_pixels_are_few(frames):
    """The near-ties the comparisons skip stay a small fraction of the pixel-frames once every buffer is written."""
    later = [f for f in frames if f["t"] >= K]
    for what, cap in UNSURE_MAX.items():
        if what == "ring" and not frames[0]["dynamic"]:
            continue
        frac = np.mean([f["upd"].unsure(what).mean() for f in later])
        assert frac <= cap, f"{what}: {frac:.4f} of pixel-frames are near-ties"


@pytest.mark.parametrize("what", ["fail", "evals"])
def test_fail_mask_and_eval_map(frames, what):
    """Fail mask (bit k: buffer k fails step 3) and eval map (1 + adaptive samples) are exact off near-ties."""
    for f in frames:
        got, want = f["got"][what], getattr(f["ref"], what)
        bad = (got != want) & ~f["ref"].unsure(what)
        assert not bad.any(), f"frame {f['t']}: {what} differs at {bad.sum()} pixels: {where(bad)}"


def test_silhouettes_fail_every_buffer(frames):
    """With silhouettes = sample (auto wherever the edge history runs) a pixel whose sample lies on
    another object than a 4-neighbour's fails step 3 in all four buffers and, with adaptive samples,
    evaluates 1 + 4 samples."""
    f0 = frames[0]
    if not f0["prm"].silhouettes:
        pytest.skip("silhouettes off (the brick wall fills the view)")
    seen = 0
    for f in frames:
        sil = ref.silhouette_mask(f["inp"].p_center, f["inp"].owner, W, H) & (f["obj"] >= 0)
        seen += int(sil.sum())
        fail, evals = f["got"]["fail"], f["got"]["evals"]
        kept = sil & (fail != 0xF)
        assert not kept.any(), f"frame {f['t']}: a silhouette pixel kept a buffer: {where(kept)}"
        if f0["prm"].adaptive:
            assert (evals[sil] == 1 + K).all(), f"frame {f['t']}: silhouette evals {np.unique(evals[sil])}"
    assert seen > 0, "the scenario has silhouettes"


def test_static_lit(frames):
    """Pass "static_lit": where an object's shading does not change (disocclusion's still wall under a
    still light and camera) the relit static layer is the lit colour with a zero normal, exactly as
    the reference replaces it; elsewhere it is pass "shade"'s. Step 3 then returns such a
    reconstruction unlit (the colour and buffer tests hold the rest)."""
    f0 = frames[0]
    if not f0["prm"].relight:
        pytest.skip("colour buffers: no static layer")
    replaced = 0
    for f in frames:
        got, want, shaded = f["got"]["static"], f["inp"].static, f["cap"]["static"]
        assert np.array_equal(got, want), f"frame {f['t']}: static layer differs from the reference"
        replaced += int(np.any(want != shaded, axis=(1, 2)).sum())
    if f0["name"] == "disocclusion-relight":
        assert replaced > 0.3 * W * H * len(frames), "the wall's samples keep their lit colour"
    else:
        assert replaced == 0, "every object's shading changes here (a moving light)"


def test_n(frames):
    """N_t (eq. 8 with the rate a, uint8) is exact off near-ties."""
    for f in frames:
        res, got = f["upd"], f["got"]["n_next"]
        np.testing.assert_array_equal(f["got"]["n_buf"], got, err_msg="maps['N'] is the N buffer")
        bad = (got != res.n_next) & ~res.unsure("N")
        assert not bad.any(), f"frame {f['t']}: N differs at {where(bad)}: {got[bad][:8]} vs {res.n_next[bad][:8]}"


def test_alpha(frames):
    """α = min(1, K max(1/(N+1), α_τb(v), α_τε)) (eq. 21, 26, 27) to 1e-5 off near-ties."""
    for f in frames:
        ok = ~f["upd"].unsure("alpha")
        np.testing.assert_allclose(f["got"]["alpha"][ok], f["upd"].alpha[ok], rtol=0, atol=1e-5,
                                   err_msg=f"frame {f['t']}")


def test_colour(frames):
    """The output f_t (eq. 20, adaptive samples as in update.cl) to 1e-4 off near-ties."""
    for f in frames:
        ok = ~f["upd"].unsure("color")
        np.testing.assert_allclose(f["got"]["color"][ok], f["upd"].color[ok], rtol=0, atol=1e-4,
                                   err_msg=f"frame {f['t']}")


def test_buffers(frames):
    """b_i(t) (eq. 12) within one half-float step off near-ties (relit normal + ks: one 12-bit step), its
    depth exactly; the other written buffers
    untouched, and a buffer never written before filled from its adaptive samples exactly as the reference does."""
    initialised = 0
    for f in frames:
        i, got, want = f["prm"].i, f["got"]["buffers"], f["upd"].buffers
        two = f["prm"].relight and not f["prm"].native
        planes = [(k, k) for k in range(K)] + ([(K + k, k) for k in range(K)] if two else [])
        for k, kb in planes:  # plane k of buffer kb
            if kb == i:
                continue
            if f["state"].has_buffer & (1 << kb) or not f["prm"].adaptive:
                assert np.array_equal(got[k].view(np.uint16), f["state"].buffers[k].view(np.uint16)), \
                    f"frame {f['t']}: buffer {k} changed, but only b_{i} is written"
            else:
                ok = ~f["upd"].unsure("fail")
                assert np.array_equal(got[k][ok].view(np.uint16), want[k][ok].view(np.uint16)), \
                    f"frame {f['t']}: unwritten buffer {k} not filled from its adaptive samples"
                initialised += int(np.any(got[k][:, 3] > 0)) if k < K else 0
        np.testing.assert_array_equal(got[i][:, 3], want[i][:, 3], err_msg=f"frame {f['t']}: depth of b_{i}")
        ok = ~f["upd"].unsure("buffer")
        np.testing.assert_allclose(got[i][ok, :3].astype(np.float64), want[i][ok, :3].astype(np.float64),
                                   rtol=1e-3, atol=1e-4, err_msg=f"frame {f['t']}: b_{i}")
        if f["prm"].relight and not f["prm"].native:
            # packed in 12 bits a component: within one step (a float32 blend at a rounding tie)
            np.testing.assert_allclose(got[K + i][ok].astype(np.float64), want[K + i][ok].astype(np.float64),
                                       rtol=0, atol=1 / 2047 + 1e-6, err_msg=f"frame {f['t']}: b_{i}'s normal and ks")
    if frames[0]["prm"].adaptive:
        assert initialised == K - 1, f"{initialised} buffers filled at start-up, expected {K - 1}"


def test_gather_intermediates(frames):
    """b~(x_q) and its weight (step 2, eq. 16) and f~'s numerator and weight (step 3) to 1e-4 off near-ties."""
    for f in frames:
        res = f["ref"]
        ok = ~(res.parts["history"] | res.parts["fail"])
        np.testing.assert_allclose(f["got"]["b_tilde"][ok], res.b_tilde[ok], rtol=0, atol=1e-4,
                                   err_msg=f"frame {f['t']}: b~")
        ok = ~res.parts["fail"]
        np.testing.assert_allclose(f["got"]["f_tilde"][ok], res.f_tilde[ok], rtol=0, atol=1e-4,
                                   err_msg=f"frame {f['t']}: f~")


def adaptive_list(gpu, fail: np.ndarray, group: int, chunk: int) -> tuple[int, np.ndarray, np.ndarray]:
    """(total, extra_base, items) from pass "adaptive"'s three kernels at scan sizes group × chunk
    (items with one sentinel slot past 4n, which must stay 0)."""
    from workbench.gpu.launch import Pass

    n = len(fail)
    d = {"ADAPTIVE_GROUP": group, "ADAPTIVE_CHUNK": chunk}
    reduce, scan, compact = (Pass(gpu, "amortized/adaptive.cl", k, d, name="adaptive")
                             for k in ("adaptive_reduce", "adaptive_scan", "adaptive_compact"))
    groups = -(-n // (group * chunk))
    d_fail, sums, total = gpu.to_device(fail), gpu.empty((groups,), np.int32), gpu.zeros((1,), np.int32)
    base, items = gpu.empty((n,), np.int32), gpu.zeros((K * n + 1,), np.int32)
    reduce((groups * group,), (group,), r_fail=d_fail, rw_group_sum=sums, n=n)
    scan((group,), (group,), rw_group_sum=sums, rw_total=total, n_groups=groups)
    compact((groups * group,), (group,), r_fail=d_fail, r_group_base=sums, rw_extra_base=base, rw_items=items, n=n)
    gpu.take_timings()
    return int(total.get()[0]), base.get(), items.get()


@pytest.mark.parametrize("density", [0.0, 0.03, 0.5, 1.0])
@pytest.mark.parametrize("sizes", [None, (256, 16), (4, 4)], ids=["probed", "gpu_sizes", "many_groups"])
def test_adaptive_list_matches_reference(cl_gpu, density, sizes):
    """Pass "adaptive" (a parallel scan) lists a fail mask's extra samples as ref.adaptive_list does:
    the same base per pixel (-1 without), the same pixel·4 + k in pixel order, then k ascending
    (what "update" reads), and their total; on every device, at the probe's scan sizes, a GPU's
    (256 × 16) and 4 × 4 (54 groups: the scan of the group sums loops 14 times)."""
    w, h = 37, 23
    rs = np.random.default_rng(int(density * 100))
    fail = np.where(rs.random(w * h) < density, rs.integers(1, 16, w * h), 0).astype(np.uint8)
    if density == 1.0:
        fail[:] = 0xF
    group, chunk = sizes or (cl_gpu.scan_group, cl_gpu.scan_chunk)
    total, base, got = adaptive_list(cl_gpu, fail, group, chunk)
    want_base, want_items = ref.adaptive_list(fail)
    assert total == len(want_items)
    np.testing.assert_array_equal(base, want_base)
    np.testing.assert_array_equal(got[: len(want_items)], want_items)
    assert not got[len(want_items):].any(), "nothing written past the list"


def test_adaptive_scan_at_full_size(gpu):
    """At 1024×768 (the paper's size: 192 groups at the probe's sizes) against the reference."""
    rs = np.random.default_rng(7)
    n = 1024 * 768
    fail = np.where(rs.random(n) < 0.05, rs.integers(1, 16, n), 0).astype(np.uint8)
    total, base, got = adaptive_list(gpu, fail, gpu.scan_group, gpu.scan_chunk)
    want_base, want_items = ref.adaptive_list(fail)
    assert total == len(want_items)
    np.testing.assert_array_equal(base, want_base)
    np.testing.assert_array_equal(got[:total], want_items)


def test_derived_points_equal_cast_ones_on_planes(gpu):
    """On the flat brick wall, the pixel and quadrant centers derived from the sample's tangent plane (§5.1's
    offset reprojection coordinates; ref.derive, which the frame tests hold "gather" to) are the ray casts' there:
    the same object, the point to 1e-4, the depth to 1e-5. And the kernels agree: points = derived and
    points = cast give the same fail mask, N and α over 8 frames."""
    sc, _, _ = scenario("pan-irregular")
    r = Renderer(sc, W, H)
    t = 3
    i = update_index(t, "irregular")
    centers = r.pixel_centers()
    jitter = np.random.default_rng(1).normal(0, 0.2575, (H, W, 2)).astype(np.float32)
    surf_s = r.cast(t, centers + ref.PHI[i].astype(np.float32) + jitter)
    got = ref.derive(surf_s.p_obj.get(), surf_s.n_obj.get(), sc.frame_record(t, W, H), ref.PHI[i], W, H)
    for (dp, dn), cast in (((got[0], got[1]), r.cast(t, centers)),
                           ((got[2], got[3]), r.cast(t, centers + ref.PHI[i].astype(np.float32)))):
        cp, cn = cast.p_obj.get(), cast.n_obj.get()
        same = (dp[:, 3] == cp[:, 3]) & (cp[:, 3] >= 0)
        assert same.mean() > 0.99, "the wall fills the view"
        np.testing.assert_allclose(dp[same, :3], cp[same, :3], rtol=0, atol=1e-4)
        np.testing.assert_allclose(dn[same, 3], cn[same, 3], rtol=1e-5)
        # ... and not trivially: the sample's own points are a fraction of a pixel away.
        assert np.abs(surf_s.p_obj.get()[same, :2] - cp[same, :2]).max() > 1e-3
    runs = {}
    for points in ("derived", "cast"):
        m = AmortizedSupersampling(Renderer(sc, W, H), seed=SEED, points=points)
        runs[points] = [m.render(tt).maps for tt in range(8)]
    for a, b in zip(runs["derived"], runs["cast"]):
        np.testing.assert_array_equal(a["fail"], b["fail"])
        np.testing.assert_array_equal(a["N"], b["N"])
        np.testing.assert_allclose(a["alpha"], b["alpha"], rtol=0, atol=1e-4)


def test_residual(frames):
    """DYNAMIC: the new ring byte (eq. 23) exactly off near-ties, the old ones untouched, ε^ (eq. 24, 25) to 1e-6
    plus the reference's bound for near-tie bytes."""
    if not frames[0]["dynamic"]:
        pytest.skip("static shading: no residual buffers")
    for f in frames:
        res, got, slot = f["ref"], f["got"], f["prm"].ring_slot
        keep = [j for j in range(K) if j != slot]
        np.testing.assert_array_equal(got["ring"][:, keep], f["state"].ring[:, keep], err_msg=f"frame {f['t']}")
        bad = (got["ring"][:, slot] != res.ring[:, slot]) & ~res.unsure("ring")
        assert not bad.any(), f"frame {f['t']}: e_0 differs at {where(bad)}"
        err = np.abs(got["eps_hat"] - res.eps_hat)
        assert (err <= 1e-6 + res.eps_bound).all(), f"frame {f['t']}: ε^ off by {err.max()}"
    later = [f for f in frames if f["t"] >= K]
    assert any((np.abs(f["ref"].eps_hat) > f["prm"].tau_e).any() for f in later), "the residual bound α_τε is used"
    assert any((f["got"]["ring"] != 0).mean() > 0.5 for f in later), "residuals are recorded"


# }}}


# {{{ eq. 18, 19: one bilinear fetch per buffer is the 16-tap sum


def _random_taps(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u (n, 2) in [0, 1)², r (n,), 2×2 texels (n, 4, 4) as float16) with exact ties mixed in."""
    rng = np.random.default_rng(seed)
    u = rng.random((n, 2))
    r = np.exp(rng.uniform(np.log(1e-3), np.log(4.0), n))
    m = n // 8
    u[:m, 0] = r[:m] = rng.choice([0.25, 0.5, 0.75], m)  # f = r: a tent clamps exactly (o = 1)
    u[m : 2 * m] = 0.0  # on a texel
    u[2 * m : 3 * m] = 0.5  # half-way: w = 0 where r = 1/2
    r[2 * m : 3 * m : 2] = 0.5
    texel = rng.random((n, 4, 4)).astype(np.float16)
    return u.astype(np.float32), r.astype(np.float32), texel


def _tent_sum(u: np.ndarray, r: np.ndarray, texel: np.ndarray, snap: float = 0.0) -> np.ndarray:
    """eq. 16/17 with the reference: Σ_Δ w_Δ b[Δ] (q = 0 since u is in [0, 1)²)."""
    q, w = ref.tent_taps(u.astype(np.float64), r.astype(np.float64), snap)
    assert (q == 0).all()
    return np.einsum("nd,ndc->nc", w, texel.astype(np.float64))


def test_bilinear_form_is_the_tent_sum_reference():
    """For random p_k, r_k and 2×2 texels, Σ_Δ w_Δ b[⌊p_k⌋ + Δ] = w_k b(⌊p_k⌋ + o_k) to 1e-6 with o_k per SPEC §11;
    the paper's uncorrected eq. 19 (components swapped) does not give it."""
    u, r, texel = _random_taps(20000, seed=1)
    block = texel.astype(np.float64)
    taps = _tent_sum(u, r, texel)
    _, w = ref.tent_taps(u.astype(np.float64), r.astype(np.float64))
    o, wk = ref.fetch_offset(w)
    np.testing.assert_allclose(wk[:, None] * ref.bilinear_block(block, o), taps, rtol=0, atol=1e-6)
    assert ((o == 1).any(axis=1)).sum() > 1000 and (wk == 0).sum() > 100, "the exact ties were drawn"
    swapped = wk[:, None] * ref.bilinear_block(block, o[:, ::-1])
    assert np.abs(swapped - taps).max() > 0.1


PROBE = """
#include "amortized/gather.cl"
// One reprojection per work-item through gather.cl's reconstructL, lane 0 only: screen position s
// (camera-space point (s, 1) under unit intrinsics), radius r, buffer k, 4×4 texels; the tent's snap.
__kernel void probe(__global const float2* r_s, __global const float* r_r, __global const int* r_k,
                    __global const float4* r_intr, __global const half* r_planes,
                    __global float4* rw_acc, __global uint* rw_ok, float snap) {
    int j = get_global_id(0);
    floatL acc[4];  // r, g, b, w planes
    for (int c = 0; c < 4; ++c) acc[c] = (floatL)(0.0f);
    uint ok = reconstructL(r_k[j], (floatL)(r_s[j].x), (floatL)(r_s[j].y), (floatL)(1.0f), (floatL)(r_r[j]), snap, 1,
                           r_intr, 4, 4, r_planes + (size_t)j * 4 * 16 * 4, 16, 0.5f, acc, 0, 0, 0);
    rw_ok[j] = (ok & 1u) << r_k[j];
    FL a0, a1, a2, a3;
    a0.v = acc[0]; a1.v = acc[1]; a2.v = acc[2]; a3.v = acc[3];
    rw_acc[j] = (float4)(a0.s[0], a1.s[0], a2.s[0], a3.s[0]);
}
"""


@pytest.mark.parametrize("snap", [0.0, ref.TENT_SNAP], ids=["step3", "step2"])
def test_bilinear_form_is_the_tent_sum_kernel(cl_gpu, snap):
    """gather.cl's reconstructL (tent weights, separable eq. 19, one bilinear fetch per buffer) gives
    w_k b(⌊p_k⌋ + o_k) equal to the reference's 16-tap sum and w_k to 1e-6 (float32), for each buffer's φ_k,
    o_k = 1 and w_k = 0 included; a zero-weight tent fails, every other one passes (depths all 1). With
    step 2's snap, texels within TENT_SNAP px inside the radius weigh 0 (drawn there: without the snap
    they weigh up to TENT_SNAP / r)."""
    defines = dict(KERNEL_DEFINES)
    defines["FRAME_STRIDE"] = defines["FR_OBJ"] + defines["FR_OBJ_STRIDE"]
    opts = ([f"-I{SHADER_DIR}"] + [f"-D{k}={v}" for k, v in defines.items()] + [f"-DLANES={cl_gpu.lanes}"]
            + cl_gpu.build_options)
    prg = cl.Program(cl_gpu.ctx, PROBE).build(options=opts)
    u, r, texel = _random_taps(20000, seed=2)
    n = len(u)
    # Taps just inside the radius, within the snap: f = r − δ with 0 < δ < TENT_SNAP, r = 1/2.
    near = slice(3 * n // 8, 4 * n // 8)
    delta = np.random.default_rng(3).uniform(0.1, 0.9, n // 8) * ref.TENT_SNAP
    r[near] = 0.5
    u[near, 0] = (0.5 - delta).astype(np.float32)
    k = np.arange(n, dtype=np.int32) % K
    s = (u.astype(np.float64) + 1.0 + ref.PHI[k] + 0.5).astype(np.float32)  # ⌊u_k⌋ = 1 in texel space
    u_k = s.astype(np.float64) - ref.PHI[k] - 0.5 - 1.0  # the u the kernel sees, back in [0, 1)²
    planes = np.zeros((n, K, 4, 4, 4), np.float16)  # (trial, buffer, y, x, rgba)
    planes[..., 3] = 1.0
    blocks = texel.reshape(n, 2, 2, 4)  # Δ order (0,0), (1,0), (0,1), (1,1) is row-major (y, x)
    planes[np.arange(n), k, 1:3, 1:3] = blocks
    planes[np.arange(n), k, 1:3, 1:3, 3] = 1.0
    intr = np.array([[1] * 4, [1] * 4, [0] * 4, [0] * 4], np.float32)
    d_acc, d_ok = cl_gpu.empty((n, 4), np.float32), cl_gpu.empty((n,), np.uint32)
    dev = cl_gpu.to_device
    cl.Kernel(prg, "probe")(cl_gpu.queue, (n,), None, dev(s).data, dev(r).data, dev(k).data, dev(intr).data,
                            dev(planes.reshape(-1)).data, d_acc.data, d_ok.data, np.float32(snap))
    acc, ok = d_acc.get().astype(np.float64), d_ok.get()
    tex = texel.astype(np.float64)
    tex[..., 3] = 1.0
    want = _tent_sum(u_k.astype(np.float32), r, tex.astype(np.float16), snap)
    _, w = ref.tent_taps(u_k, r.astype(np.float64), snap)
    # A random tent within float32 rounding of its clamp (or of the snap's edge) may round either side:
    # skip those few (the drawn exact ties, f = r in binary fractions, are computed exactly and stay in).
    f = u_k - np.floor(u_k)
    edge_at = r[:, None] - snap
    gap = np.minimum(np.abs(f - edge_at), np.abs(1 - f - edge_at)).min(axis=1)
    edge = (gap > 0) & (gap < 1e-5)
    assert edge.mean() < 0.01
    wx = np.clip(1 - f[near, 0] / r[near], 0, 1)  # the near taps' weight along x without the snap
    assert (wx > 0).all() and wx.max() < 2 * ref.TENT_SNAP
    if snap:
        assert (acc[near, 3] == 0).all() and (ok[near] == 0).all(), "a tap within the snap must weigh 0"
    else:
        assert (acc[near, 3] > 0).all()
    np.testing.assert_allclose(acc[~edge], want[~edge], rtol=0, atol=1e-6)
    passed = ok == (1 << k).astype(np.uint32)
    assert set(np.unique(ok).tolist()) <= {0, 1, 2, 4, 8}
    np.testing.assert_array_equal(passed[~edge], (w.sum(axis=1) > 0)[~edge])
    assert (~passed[~edge]).sum() > 100 and ((acc[:, 3] > 0) & (np.abs(acc[:, 3] - 1) > 1e-3)).sum() > 1000


# }}}
