"""`taa`: temporal antialiasing with neighbourhood variance clipping (Karis 2014, Salvi 2016).

A modern baseline beyond the paper (SPEC §6, last paragraph). Per frame t:

1. rays at the pixel centers (the surface point and depth to reproject, as `jittered` does) and
   at the pixel centers plus one Halton(2,3) offset shared by all pixels; the jittered rays are
   shaded (1 evaluation, 2 rays per pixel);
2. pass "update" (shaders/taa/update.cl): the one history buffer (the previous *output* colour,
   half-float RGBA with view depth) reprojected exactly to π_{t-1}(p) and read with a 16-tap
   Catmull-Rom filter; history reset (α = 1) where π_{t-1}(p) leaves the frame or fails the depth
   test; otherwise the history is clipped toward the mean of the 3×3 neighbourhood of current
   samples, onto the box μ ± γσ in YCoCg (Salvi's variance clip), and blended with the fresh
   sample by eq. 1 with a fixed α.

| parameter     | default | meaning                                                        |
|---------------|---------|----------------------------------------------------------------|
| alpha         | 0.1     | eq. 1 blend weight of the fresh sample                         |
| gamma         | 1.0     | half-width of the clip box in standard deviations (YCoCg)     |
| halton_period | 8       | frames before the Halton(2,3) offsets repeat                   |
| depth_tol     | 0.01    | relative depth tolerance of the reprojection test              |

The seed shifts where in the Halton period frame 0 starts (the sequence itself is fixed).
State: two half-float RGBA buffers (ping-pong), 16 B/px, counted like `jittered`'s.
"""

from __future__ import annotations

import numpy as np

from workbench.engine.methods.base import Method, Param
from workbench.engine.methods.jittered import JitteredReprojection
from workbench.gpu.launch import Pass


def radical_inverse(i: int, base: int) -> float:
    """The Halton / van der Corput value of index i >= 0 in the given base, in [0, 1)."""
    f, out = 1.0, 0.0
    while i > 0:
        f /= base
        out += f * (i % base)
        i //= base
    return out


def halton_offset(t: int, period: int, seed: int = 0) -> np.ndarray:
    """Subpixel offset in [-0.5, 0.5)^2 of frame t: Halton(2,3) index ((t + seed) mod period) + 1.

    Index 0 is skipped: it is (0, 0), the pixel corner after the shift by -0.5.
    """
    i = (t + seed) % period + 1
    return np.array([radical_inverse(i, 2) - 0.5, radical_inverse(i, 3) - 0.5], np.float32)


class TemporalAA(Method):
    key = "taa"
    PARAMS = {
        "alpha": Param(0.1, "eq. 1 blend weight of the fresh sample", lo=0.001, hi=1.0),
        "gamma": Param(1.0, "clip box half-width in standard deviations (YCoCg)", lo=0.0, hi=100.0),
        "halton_period": Param(8, "frames before the Halton(2,3) offsets repeat", lo=1, hi=1024),
        "depth_tol": Param(0.01, "relative depth tolerance", lo=0.0, hi=1.0),
    }

    # The same state as jittered reprojection: one history (rgb + depth), half-float RGBA, ping-pong.
    reset = JitteredReprojection.reset
    state_bytes = JitteredReprojection.state_bytes

    def jitter(self, t: int) -> np.ndarray:
        return halton_offset(t, self.params["halton_period"], self.seed)

    def _render(self, t: int):
        r, g = self.r, self.r.gpu
        h, w = r.height, r.width
        centers = r.pixel_centers()
        center = r.cast(t, centers)
        _, sample = r.sample(t, centers + self.jitter(t))
        have = self.last_t is not None
        prev_frame = r.frame(self.last_t if have else t)
        update = Pass(g, "taa/update.cl", "taa_update", r.defines, name="update")
        p = self.params
        update((w, h), r_sample=sample, r_p_center=center.p_obj, r_n_center=center.n_obj, r_frame_prev=prev_frame,
               r_history=self.hist[0], width=w, height=h, have_history=have, alpha=p["alpha"], gamma=p["gamma"],
               depth_tol=p["depth_tol"], rw_history=self.hist[1], rw_color=self.color, rw_fail=self.fail)
        self.hist.reverse()
        self.last_t = t
        return self._rgb(self.color), np.ones((h, w), np.float32), {
            "fail": self.fail.get().reshape(h, w)
        }
