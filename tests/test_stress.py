"""The stress sessions (sessions/stress/, SPEC §1 "test stability where methods fail"), with the
kernel guard on: every method over every frame of every case with finite outputs; a camera cut
that leaves nothing of the old view and that amortized supersampling recovers from; adaptive
evaluation (§5.3) exactly where a disocclusion uncovers surface; events that match the scene.

Methods come from the registry (stability_report.all_methods()), so a method added later is covered.
Sizes are reduced from the sessions' 128×96 (32×24 to 64×48) to keep this file near 60 s."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import ndimage

from workbench.analysis import metrics, stability
from workbench.cli import main
from workbench.engine import session as sessions
from workbench.engine.groundtruth import GroundTruth
from workbench.engine.methods import make_method
from workbench.engine.render import Renderer
from workbench.experiments import stability as stability_report
from workbench.gpu import guard

CASES = ["camera_cut", "empty_frame", "fast_light", "fast_pan", "fast_sweep", "gallop", "horizon", "leave_reenter",
         "light_switch", "magnify", "thin_wires"]
CUT_SIZE = (64, 48)
CUT_RECOVERY_FRAMES = 8  # measured: 6 at 64×48 with 64-sample ground truth (3 jittered, 4 taa)


@pytest.fixture(autouse=True)
def kernel_guard():
    """Every pass of every test here runs with the NaN/Inf guard (gpu/guard.py)."""
    with guard.enabled():
        yield


def load(name: str):
    return sessions.load(stability_report.STRESS_DIR / f"{name}.toml")


def test_stress_cases_present():
    """The ten cases of the issue and the deforming gallop (issue 20) ship, each a small session
    measured on every frame."""
    assert sorted(p.stem for p in stability_report.stress_sessions()) == CASES
    for name in CASES:
        s = load(name)
        assert 128 <= s.size[0] <= 256 and 16 <= s.frames <= 32 and s.quality_every == 1, name
        assert "amortized" in s.methods


# {{{ every method, every frame, finite


@pytest.mark.parametrize("name", CASES)
def test_every_method_every_frame_finite(gpu, name):
    """All frames of the case, every registered method, at 32×24: finite colour and maps (and the
    guard saw no NaN/Inf in any buffer any pass wrote)."""
    s = load(name)
    r = Renderer(s.scene, 32, 24, gpu)
    methods = {k: make_method(k, r, s.params.get(k), seed=s.seed) for k in stability_report.all_methods()}
    for t in s.frame_range:
        for key, m in methods.items():
            out = m.render(t)
            assert out.color.shape == (24, 32, 3)
            assert np.all(np.isfinite(out.color)), f"{name}/{key} frame {t}"
            assert np.all(np.isfinite(out.evals)) and out.evals.min() >= 1, f"{name}/{key} frame {t}"
            for mname, a in out.maps.items():
                assert np.all(np.isfinite(np.asarray(a, np.float64))), f"{name}/{key} frame {t} map {mname}"


# }}}

# {{{ camera cut


@pytest.fixture(scope="module")
def cut_run(gpu):
    """camera_cut at 64×48: ground truth (64 samples) and every method's output on every frame."""
    s = load("camera_cut")
    (cut,) = [e.frame for e in stability.scene_events(s.scene, s.frame_range) if e.kind == "cut"]
    r = Renderer(s.scene, *CUT_SIZE, gpu)
    gt = GroundTruth(r, samples=64, seed=s.seed)
    refs = {t: gt.render(t) for t in s.frame_range}
    outs = {}
    for key in stability_report.all_methods():
        m = make_method(key, r, s.params.get(key), seed=s.seed)
        outs[key] = {t: m.render(t) for t in s.frame_range}
    return s, r, cut, refs, outs


def test_cut_frame_is_a_fresh_start(cut_run):
    """At the cut frame every method's output is bit for bit what it gives when started fresh at
    that frame: no information of the old view survives (the new view shares no surface with it)."""
    s, r, cut, _, outs = cut_run
    for key in outs:
        fresh = make_method(key, r, s.params.get(key), seed=s.seed).render(cut)
        np.testing.assert_array_equal(outs[key][cut].color, fresh.color, err_msg=key)


def test_cut_shows_no_pixel_of_the_old_view(cut_run):
    """No pixel at the cut frame keeps the previous frame's value where that value is wrong for
    the new view (a smear of the old view would): none equal within 0.01 to frame cut-1's output
    where frame cut-1's output is more than 0.1 off the post-cut ground truth."""
    _, _, cut, refs, outs = cut_run
    for key, o in outs.items():
        now, before = o[cut].color, o[cut - 1].color
        stale = np.all(np.abs(now - before) < 0.01, axis=-1) & (stability.error_map(refs[cut], before) > 0.1)
        assert int(stale.sum()) == 0, f"{key}: {int(stale.sum())} pixels of the old view"
        # And the frame is nearer the new truth than the old view is (a control that the views differ).
        assert metrics.psnr(refs[cut], now) > metrics.psnr(refs[cut], before) + 5, key


def test_amortized_resets_where_reprojection_fails(cut_run):
    """At the cut amortized reprojection fails on every surface pixel: N = 1, α = 1, and adaptive
    evaluation takes all 4 quadrants (5 evaluations); background pixels stay at 1."""
    _, r, cut, _, outs = cut_run
    maps = outs["amortized"][cut].maps
    hit = r.cast(cut, r.pixel_centers()).p_obj.get()[:, 3].reshape(r.height, r.width) >= 0
    assert hit.mean() > 0.5
    assert np.all(maps["N"] == 1) and np.all(maps["alpha"] == 1)
    # The frame's one ray is the jittered sample (within ~1.4 px of the center): 1 px from an
    # edge it may hit the other side, so the pixel is surface or background either way.
    inner = ndimage.binary_erosion(hit, np.ones((5, 5), bool), border_value=1)
    outer = ~ndimage.binary_dilation(hit, np.ones((5, 5), bool))
    assert np.all(maps["fail"][inner] == 0xF) and np.all(maps["eval"][inner] == 5) and np.all(maps["eval"][outer] == 1)
    assert np.all(np.isin(maps["eval"], (1, 5))) and inner.mean() > 0.4
    # The frame before the cut reprojected almost everywhere (a control: failing is the cut's doing).
    assert np.mean(outs["amortized"][cut - 1].maps["eval"] == 1) > 0.9


def test_amortized_recovers_after_the_cut(cut_run):
    """Amortized PSNR is within 1 dB of its post-cut steady state after at most
    CUT_RECOVERY_FRAMES frames, and that steady state beats no-AA's by more than 5 dB."""
    s, _, cut, refs, outs = cut_run
    psnr = {key: {t: metrics.psnr(refs[t], o[t].color) for t in s.frame_range} for key, o in outs.items()}
    n, steady = stability.recovery_frames(psnr["amortized"], cut)
    assert n is not None and n <= CUT_RECOVERY_FRAMES, (n, steady, psnr["amortized"])
    _, steady_noaa = stability.recovery_frames(psnr["noaa"], cut)
    assert steady > steady_noaa + 5, (steady, steady_noaa)
    # Right after the cut it is not yet there (the count measures something).
    assert psnr["amortized"][cut] < steady - 1


# }}}

# {{{ disocclusion


def newly_visible(scene, r: Renderer, t: int, lags) -> np.ndarray:
    """(H, W) bool from the scene alone (Open3D and NumPy): the surface point at the pixel center
    at frame t was hidden (occluded, or off screen) at some frame t - k, k in lags: carried to
    t - k by its object's motion, projected with the camera of t - k, and cast there, it hits
    another object or another depth (1 %)."""
    import open3d as o3d

    rays = r.rays(t, r.pixel_centers()).reshape(-1, 6)
    hit = scene.raycasting_scene(t).cast_rays(o3d.core.Tensor(rays))
    gid = hit["geometry_ids"].numpy().astype(np.int64)
    ok = gid != o3d.t.geometry.RaycastingScene.INVALID_ID
    p = rays[:, :3] + hit["t_hit"].numpy()[:, None] * rays[:, 3:]
    hidden = np.zeros(len(rays), bool)
    for k in lags:
        tk = t - k
        pk = p.copy()
        for o in range(len(scene.objects)):
            m = scene.object_to_world(o, tk) @ np.linalg.inv(scene.object_to_world(o, t))
            pk[gid == o] = p[gid == o] @ m[:3, :3].T + m[:3, 3]
        w2c, _ = scene.view(tk)
        kmat = scene.intrinsics(r.width, r.height)
        pc = pk @ w2c[:, :3].T + w2c[:, 3]
        z = np.where(np.abs(pc[:, 2]) > 1e-9, pc[:, 2], 1e-9)
        sx, sy = kmat[0, 0] * pc[:, 0] / z + kmat[0, 2], kmat[1, 1] * pc[:, 1] / z + kmat[1, 2]
        inside = ok & (pc[:, 2] > 1e-6) & (sx >= 0) & (sy >= 0) & (sx < r.width) & (sy < r.height)
        px = np.stack([np.where(inside, sx, 0.5), np.where(inside, sy, 0.5)], -1).astype(np.float32)
        hk = scene.raycasting_scene(tk).cast_rays(o3d.core.Tensor(r.rays(tk, px)))
        seen = inside & (hk["geometry_ids"].numpy().astype(np.int64) == gid)
        seen &= np.abs(hk["t_hit"].numpy() - pc[:, 2]) <= 0.01 * np.abs(pc[:, 2])
        hidden |= ok & ~seen
    return hidden.reshape(r.height, r.width)


def silhouettes(scene, r: Renderer, t: int) -> np.ndarray:
    """(H, W) bool: pixels next to a change of object at frame t (where a bilinear reprojection
    footprint straddles two surfaces and its depth test fails)."""
    import open3d as o3d

    hit = scene.raycasting_scene(t).cast_rays(o3d.core.Tensor(r.rays(t, r.pixel_centers())))
    g = hit["geometry_ids"].numpy().astype(np.int64)
    e = np.zeros(g.shape, bool)
    dx, dy = g[:, 1:] != g[:, :-1], g[1:] != g[:-1]
    e[:, 1:] |= dx
    e[:, :-1] |= dx
    e[1:] |= dy
    e[:-1] |= dy
    return e


def test_disocclusion_extra_evaluations_where_surface_is_uncovered(gpu):
    """fast_sweep at 64×48, frames 5-12: every pixel the box uncovered since the last frame gets
    extra evaluations, and no extra evaluation lies farther than 1 px from the surface uncovered
    within the last 7 frames (the longest gap between two updates of a buffer, §5.2) or from a
    silhouette (where bilinear depth tests fail, moving or not)."""
    from scipy.ndimage import binary_dilation

    s = load("fast_sweep")
    r = Renderer(s.scene, 64, 48, gpu)
    m = make_method("amortized", r, s.params.get("amortized"), seed=s.seed)
    total = inside = 0
    for t in range(13):
        ev = m.render(t).maps["eval"]
        if t < 5:
            continue
        uncovered = newly_visible(s.scene, r, t, range(1, 8))
        fresh = newly_visible(s.scene, r, t, [1])
        edges = silhouettes(s.scene, r, t) | silhouettes(s.scene, r, t - 1)
        allowed = binary_dilation(uncovered | edges, np.ones((3, 3), bool))
        assert fresh.sum() > 20, "the box uncovers wall every frame"
        assert np.all(ev[fresh] >= 2), f"frame {t}: {int((ev[fresh] < 2).sum())} uncovered pixels got no extra sample"
        assert stability.extra_evals_outside(ev, uncovered | edges, margin=1) == 0, f"frame {t}"
        assert not allowed.all()
        total += (ev - 1).sum()
        inside += (ev - 1)[uncovered].sum()
    assert inside > 0.5 * total, "most extra evaluations go to the uncovered surface, not the silhouettes"


# }}}

# {{{ events


def test_leave_and_enter_events_match_the_scene(gpu):
    """leave_reenter's listed events: the ball is in view the frame before each `leave`, out of
    view at it, out of view the frame before each `enter`, in view at it (ray cast at 128×96)."""
    s = load("leave_reenter")
    r = Renderer(s.scene, *s.size, gpu)
    ball = [o.name for o in s.scene.objects].index("ball")

    def ball_px(t):
        p = r.cast(t, r.pixel_centers()).p_obj.get()
        return int(np.sum(p[:, 3] == ball))

    events = stability.scene_events(s.scene, s.frame_range)
    assert [e.kind for e in events] == ["leave", "enter", "leave", "enter"]
    for e in events:
        before, at = ball_px(e.frame - 1), ball_px(e.frame)
        if e.kind == "leave":
            assert before > 0 and at == 0, (e, before, at)
        else:
            assert before == 0 and at > 0, (e, before, at)


def test_empty_frame_is_all_background(gpu):
    """empty_frame's middle shot (between its two cuts) sees no object at all, at the session size."""
    s = load("empty_frame")
    cuts = [e.frame for e in stability.scene_events(s.scene, s.frame_range)]
    assert cuts == [8, 16]
    r = Renderer(s.scene, *s.size, gpu)
    for t in (cuts[0] - 1, cuts[0], cuts[1] - 1, cuts[1]):
        hits = int(np.sum(r.cast(t, r.pixel_centers()).p_obj.get()[:, 3] >= 0))
        assert (hits == 0) == (cuts[0] <= t < cuts[1]), (t, hits)


# }}}


def test_run_reports_stability(tmp_path, capsys):
    """`workbench run --debug` on a stress case: summary.json carries the events and each method's
    stability figures, stability.png is written, the printed summary names the recovery."""
    out = tmp_path / "out"
    rc = main(["run", str(stability_report.STRESS_DIR / "camera_cut.toml"), "--out", str(out), "--size", "32x24",
               "--frames", "12", "--gt-samples", "16", "--methods", "noaa,amortized", "--debug"])
    assert rc == 0
    printed = capsys.readouterr().out
    s = json.loads((out / "summary.json").read_text())
    assert s["events"] == [{"frame": 8, "kind": "cut"}]
    for key in ("noaa", "amortized"):
        st = s["methods"][key]["stability"]
        assert [r["event"] for r in st["recovery"]] == ["cut"]
        assert st["error_region_max_px"] is not None and 0 <= st["error_region_max_px"] <= 32 * 24
    assert s["methods"]["noaa"]["stability"]["extra_eval_share_mean"] is None  # no eval map
    assert s["methods"]["amortized"]["stability"]["extra_eval_share_max"] > 0.5  # the cut frame
    assert (out / "stability.png").stat().st_size > 5000
    assert "recovers from cut@8" in printed and printed.strip().splitlines()[-1].endswith("stability.png")
