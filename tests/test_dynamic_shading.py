"""Changing shading (issue 15, SPEC §6.4): the relit static layer (shading = relight, the default
where shading changes) follows a moving light without the paper residual's slow decay, and a
light switched on within 3 frames. Small runs of the shipped sessions, against their ground truth.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from conftest import SESSIONS
from workbench.analysis import metrics, stability
from workbench.engine import session
from workbench.engine.groundtruth import GroundTruth
from workbench.engine.methods import make_method
from workbench.engine.render import Renderer


def _psnr_per_frame(sess, keys_params, frames):
    w, h = sess.size
    r = Renderer(sess.scene, w, h)
    gt = GroundTruth(r, samples=sess.gt_samples, seed=sess.seed)
    ms = {label: make_method(key, r, params, seed=sess.seed) for label, (key, params) in keys_params.items()}
    out = {label: {} for label in ms}
    for t in frames:
        ref = gt.render(t)
        for label, m in ms.items():
            out[label][t] = metrics.psnr(ref, m.render(t).color)
    return out


def test_relit_teapot_does_not_decay(gpu):
    """Teapot, 96×72, 24 frames: relit amortized's mean PSNR over the last third of frames 1-23 is
    at least its first third's − 0.5 dB (the bar of issue 15), and it is above no-AA's on every frame."""
    sess = dataclasses.replace(session.load(SESSIONS / "teapot.toml"), size=(96, 72), gt_samples=64)
    assert sess.scene.dynamic_shading
    psnr = _psnr_per_frame(sess, {"amortized": ("amortized", {}), "noaa": ("noaa", {})}, range(24))
    a = [psnr["amortized"][t] for t in range(1, 24)]
    third = len(a) // 3
    first, last = np.mean(a[:third]), np.mean(a[-third:])
    assert last >= first - 0.5, (first, last, a)
    assert all(psnr["amortized"][t] > psnr["noaa"][t] for t in range(1, 24)), psnr


def test_light_switch_is_followed_within_three_frames(gpu):
    """stress/light_switch (a light switched on at frame 10), 64×48: relit amortized is within 1 dB
    of its steady state (stability.recovery_frames) at most 3 frames after the switch; the paper's
    colour buffers with the residual are slower here (the reason for relighting)."""
    sess = dataclasses.replace(session.load(SESSIONS / "stress" / "light_switch.toml"), size=(64, 48), gt_samples=32)
    (event,) = [e for e in stability.scene_events(sess.scene, sess.frame_range) if e.kind == "light_on"]
    psnr = _psnr_per_frame(sess, {"relight": ("amortized", {"shading": "relight"}),
                                  "paper": ("amortized", {"shading": "paper"})}, sess.frame_range)
    n, steady = stability.recovery_frames(psnr["relight"], event.frame)
    assert n is not None and n <= 3, (n, steady, psnr["relight"])
    n_paper, _ = stability.recovery_frames(psnr["paper"], event.frame)
    assert n_paper is None or n_paper > n, (n_paper, n)


@pytest.mark.parametrize("name", ["brick_pan"])
def test_static_scenes_keep_the_colour_buffers(gpu, name):
    """Where shading does not change, `auto` keeps the paper's colour buffers (34 B/px, no residual);
    a wall that fills the view has no silhouettes, so no edge history either."""
    sess = session.load(SESSIONS / f"{name}.toml")
    r = Renderer(sess.scene, 32, 24)
    m = make_method("amortized", r, {})
    assert not sess.scene.dynamic_shading and not m.relight and not m.dynamic
    assert not m.resolve and m.state_bytes() == 34 * 32 * 24
