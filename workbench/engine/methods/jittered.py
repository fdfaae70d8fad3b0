"""`jittered`: jittered reprojection (SPEC §6.2; §3 of the paper, Nehab 2007, Scherzer 2007).

One cached buffer (half-float RGBA: colour + view depth), a uniform jitter in the pixel, bilinear
reprojection of the previous frame and eq. 1 with a fixed α, α = 1 where reprojection fails.
The paper picks α by a sweep for the best PSNR: `run --sweep-jittered` does that
(workbench.engine.loop.sweep_jittered_alpha).

| parameter | default | meaning                                          |
|-----------|---------|--------------------------------------------------|
| alpha     | 0.2     | eq. 1 smoothing factor                           |
| depth_tol | 0.01    | relative depth tolerance of the reprojection test |
"""

from __future__ import annotations

import numpy as np

from workbench.engine import rng
from workbench.engine.methods.base import Method, Param
from workbench.gpu.launch import Pass


class JitteredReprojection(Method):
    key = "jittered"
    PARAMS = {
        "alpha": Param(0.2, "eq. 1 smoothing factor", lo=0.001, hi=1.0),
        "depth_tol": Param(0.01, "relative depth tolerance", lo=0.0, hi=1.0),
    }

    def reset(self) -> None:
        g, n = self.r.gpu, self.r.width * self.r.height
        self.hist = [g.zeros((n * 4,), np.float16), g.zeros((n * 4,), np.float16)]  # ping-pong
        self.fail = g.zeros((n,), np.uint8)
        self.color = g.empty((n, 4), np.float32)
        self.last_t: int | None = None

    def state_bytes(self) -> int:
        return sum(int(h.nbytes) for h in self.hist)

    def _render(self, t: int):
        r, g = self.r, self.r.gpu
        h, w = r.height, r.width
        centers = r.pixel_centers()
        center = r.cast(t, centers)
        jitter = rng.uniform(self.seed, "jittered", t, (h, w, 2)) - np.float32(0.5)
        _, sample = r.sample(t, centers + jitter)
        have = self.last_t is not None
        prev_frame = r.frame(self.last_t if have else t)
        update = Pass(g, "jittered/update.cl", "jittered_update", r.defines, name="update")
        update((w, h), r_sample=sample, r_p_center=center.p_obj, r_n_center=center.n_obj, r_frame_prev=prev_frame,
               r_history=self.hist[0], width=w, height=h, have_history=have, alpha=self.params["alpha"],
               depth_tol=self.params["depth_tol"], rw_history=self.hist[1], rw_color=self.color, rw_fail=self.fail)
        self.hist.reverse()
        self.last_t = t
        return self._rgb(self.color), np.ones((h, w), np.float32), {
            "fail": self.fail.get().reshape(h, w)
        }
