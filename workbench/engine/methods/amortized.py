"""`amortized`: amortized supersampling, complete (Yang et al. 2009, §4–§6; SPEC §6.4).

Per frame t (i = i(t) from the irregular sequence of §5.2, or round-robin):

1. one ray per pixel, at the jittered sample position x_q + g_t (x_q = x_c + φ_i the quadrant
   center, x_c the pixel center, g Gaussian, σ = 0.2575, drawn on the device with the rays: pass
   "rays", shaders/rays.cl), shaded (step 1). Pass "gather" puts
   x_c and x_q on the sample's tangent plane, as the paper offsets the rasterizer's interpolated
   reprojection coordinates (§5.1, eq. 14). `points = cast` casts two more rays per pixel at x_c
   and x_q instead (exact at silhouettes, 3 rays per pixel);
2. pass "gather" (shaders/amortized/gather.cl): reverse reprojection of x_q and x_c into each of
   the K = 4 subpixel buffers at the frame τ_k it was last written (eq. 14), tent weights with the
   Jacobian footprint r_k (eq. 13, 15, 17) as one bilinear fetch per buffer (eq. 18, 19), depth and
   frustum tests, the failure mask, the fractional velocity and N_{t-1}[π_{t-1}(p)];
3. adaptive evaluation (§5.3): one more shader evaluation at x_c + φ_k + g for every buffer k that
   failed in step 3 (1 to 5 evaluations per pixel: the eval map), listed by pass "adaptive"
   (shaders/amortized/adaptive.cl);
4. pass "residual" (§6, only when the scene's shading changes over time): e_min and its 7×7 box;
5. pass "update": α = min(1, K·max(1/(N+1), α_τb(v), α_τε)) (eq. 21, 26, 27), the blend into
   b_i (eq. 12), the output (eq. 20) and N (eq. 8).

Changing shading (`shading`). Where a light or the view-dependent shading changes over time the
default is `relight`: the buffers amortize the static layer (albedo, the bumped object-space
normal, ks; shaders/shade.cl STATIC_OUT) instead of the lit colour, eq. 12 as for colours, and
step 3 lights each buffer's reconstruction at frame t (gather.cl relightL, with Toksvig's lobe for
the shortened mean normal) before the sum of eq. 20. The static layer does not change, so α
follows eq. 21 alone, there is no lag and no residual, and a light switched on is seen in the
frame it happens. `paper` keeps the paper's colour buffers with the residual bound of §6 (eq.
22-27), as Figs. 10 and 12 show it; static scenes use the colour buffers either way (`auto`).
Within a relit scene, the objects whose shading does not change (Scene.static_shading) keep their
lit colour as the static layer, with a zero normal that step 3 does not light (pass "static_lit").
docs/dynamic-shading.md has the measurements.

Silhouettes (`edges`, beyond the paper). Where a buffer fails to reproject (silhouettes,
disocclusion) the output has only the frame's own 1-5 samples, and edges flicker like 2×2
supersampling (§8 leaves silhouettes to future work). `edges = resolve` (`auto`, the default:
wherever the scene has silhouettes) adds pass
"resolve" (shaders/amortized/resolve.cl): next to a failed buffer, a Catmull-Rom history of the
output, reprojected with the motion of the front-most sample of the 3×3, clipped to the variance
box (within the min/max box) of this frame's 3×3 outputs and kept only where its depth lies within
the neighbourhood's, is blended in with weight 1 - β (less as the edge moves fast); elsewhere the
output is untouched. Which pixels those are, "resolve" reads from the edge bits "gather" writes
(EDGE_BITS: a buffer failed, the sample's object differs from its right or lower neighbour's; 1 B/px
of scratch). The history is 6 B/px more state. `edges = off` is the paper's output.
With the history, `silhouettes = sample` (`auto`) makes a pixel whose sample lies on another
object than a 4-neighbour's sample fail step 3 in all four buffers, so that §5.3 evaluates a fresh
sample in each of its quadrants: its buffers hold one side of the edge, or where the edge was
(gather.cl SILHOUETTES). No state; 4 more evaluations at those pixels.

State at the paper's precision (§7): 4 half-float RGBA buffers (colour + view depth) = 32 B/px,
N in two 8-bit ping-pong buffers = 2 B/px, and, only for dynamic shading with `shading = paper`,
the 4 residuals in one signed 8-bit RGBA buffer = 4 B/px. Relit: per buffer a half-float RGBA
plane (albedo + depth) and the mean normal + ks packed in 48 bits (12 bits each; gather.cl
NRM_PLANES) = 56 B/px, and N: 58 B/px. The edge history adds 6 B/px (rgb in unorm 11/11/10, depth
as a half): 64 B/px for the relit default with silhouettes (teapot).

| parameter  | default     | meaning                                                           |
|------------|-------------|-------------------------------------------------------------------|
| tau_b      | 0.2         | blur threshold on σ² + μ² of the sample distribution, px² (§5.2)  |
| tau_e      | 0.02        | residual threshold (§6.2), in colour units                        |
| order      | irregular   | update sequence: `irregular` (§5.2) or `round_robin`              |
| shading    | auto        | `relight` (static layer amortized, lit every frame), `paper`      |
|            |             | (colour buffers, §6 residual); `auto`: relight if shading changes |
| residual   | auto        | `paper` only: `auto`: only if shading changes (§6); `on` / `off`  |
| adaptive   | on          | adaptive evaluation on failed reprojection (§5.3): `on` / `off`   |
| edges      | auto        | `resolve`: clipped output history next to failed buffers; `off`;  |
|            |             | `auto`: resolve where the scene has silhouettes                   |
| silhouettes| auto        | `sample`: a pixel whose 4-neighbours' samples lie on another      |
|            |             | object takes a fresh sample in each quadrant (§5.3); `off`;       |
|            |             | `auto`: sample where the edge history runs                        |
| beta       | 0.25        | weight of the frame's output where the edge history is used       |
| depth_tol  | 0.01        | relative depth tolerance of the reprojection test                 |
| points     | derived     | surfaces at x_c, x_q: `derived` (tangent plane) or `cast` (rays)   |
"""

from __future__ import annotations

import numpy as np
import pyopencl as cl

from workbench.core import deform
from workbench.engine import rng
from workbench.engine.alpha_table import PHI, SIGMA_JITTER, update_index
from workbench.engine.alpha_table import load as load_alpha_table
from workbench.engine.methods.base import Method, Param
from workbench.gpu import guard
from workbench.gpu.launch import Pass

K = 4


class AmortizedSupersampling(Method):
    key = "amortized"
    MAPS = ("eval", "N", "alpha", "fail", "residual")
    PARAMS = {
        "tau_b": Param(0.2, "blur threshold on sigma^2 + mu^2 (px^2), §5.2", lo=0.0, hi=10.0),
        "tau_e": Param(0.02, "residual threshold, §6.2", lo=0.0, hi=1.0),
        "order": Param("irregular", "update sequence", choices=("irregular", "round_robin")),
        "shading": Param("auto", "changing shading: relight the amortized static layer every frame, or the "
                                 "paper's colour buffers with the residual (§6); auto: relight where shading "
                                 "changes; native: the static layer amortized, lit with the frame's own sample "
                                 "(§6's alternative)", choices=("auto", "relight", "native", "paper")),
        "residual": Param("auto", "residual buffers (§6), with shading = paper", choices=("auto", "on", "off")),
        "adaptive": Param("on", "adaptive evaluation (§5.3)", choices=("on", "off")),
        "edges": Param("auto", "where buffers fail (silhouettes): accumulate a clipped history of the output "
                               "(resolve) or show the frame's own samples (off, the paper); auto: resolve where the "
                               "scene has silhouettes", choices=("auto", "resolve", "off")),
        "silhouettes": Param("auto", "pixels whose 4-neighbours' samples lie on another object take a fresh sample "
                                     "in every quadrant (§5.3's adaptive samples at silhouettes; off: the paper); "
                                     "auto: where the edge history runs", choices=("auto", "sample", "off")),
        "beta": Param(0.25, "weight of the frame's output where the edge history is used", lo=0.0, hi=1.0),
        "depth_tol": Param(0.01, "relative depth tolerance", lo=0.0, hi=1.0),
        "points": Param("derived", "surfaces at x_c, x_q: sample's tangent plane (1 ray/px) or cast (3)",
                        choices=("derived", "cast")),
    }

    _table = None
    _silhouettes: bool | None = None

    @property
    def relight(self) -> bool:
        """The static layer is amortized and lit every frame (no lag: §6's first option, with the
        lighting applied to each buffer's reconstruction, not at native resolution)."""
        mode = self.params["shading"]
        return self.r.scene.dynamic_shading if mode == "auto" else mode in ("relight", "native")

    @property
    def native(self) -> bool:
        """§6's alternative: only the albedo is amortized; the dynamic layer (lighting, with the
        sample's own bumped normal and ks) is evaluated at native resolution every frame."""
        return self.params["shading"] == "native"

    @property
    def resolve(self) -> bool:
        """Pass "resolve" runs (the edge history): asked for, or (auto) the scene has silhouettes:
        more than one object, or background in view at its first frame. A wall that fills the view
        has none, and keeps the paper's 34 B/px."""
        mode = self.params["edges"]
        if mode != "auto":
            return mode == "resolve"
        if self._silhouettes is None:
            sc = self.r.scene
            self._silhouettes = len(sc.objects) > 1 or bool(
                (self.r.cast(0, self.r.pixel_centers()).p_obj.get()[:, 3] < 0).any())
            self.r.take_counts()
        return self._silhouettes

    @property
    def silhouettes(self) -> bool:
        """Silhouette pixels fail step 3 in every buffer (gather.cl SILHOUETTES): asked for, or (auto)
        wherever the edge history runs."""
        mode = self.params["silhouettes"]
        return self.resolve if mode == "auto" else mode == "sample"

    @property
    def dynamic(self) -> bool:
        """The paper's residual buffers (§6) are kept."""
        if self.relight:
            return False
        mode = self.params["residual"]
        return self.r.scene.dynamic_shading if mode == "auto" else mode == "on"

    def reset(self) -> None:
        g, n = self.r.gpu, self.r.width * self.r.height
        # b_0..b_3 planes: rgb + depth_view; relit: albedo + depth_view, then 4 planes of normal + ks
        # relit: + K packed normal + ks planes (uint, then ushort: 6 B, gather.cl NRM_PLANES)
        self.buffers = g.zeros((K * n * (7 if self.relight and not self.native else 4),), np.float16)
        guard.float_range(self.buffers, 0, K * n * 4)  # the packed normal + ks planes are bits
        self.n_buf = [g.zeros((n,), np.uint8), g.zeros((n,), np.uint8)]  # N ping-pong
        self.static = g.zeros((2 * n, 4) if self.relight else (1, 4), np.float32)  # the sample's static layer
        # Objects whose shading does not change keep their lit colour in the static layer (pass "static_lit").
        lit = self.r.scene.static_shading() if self.relight else []
        self.static_lit = g.to_device(np.asarray(lit, np.int32)) if any(lit) else None
        self.b_tilde2 = g.zeros((n, 4) if self.relight else (1, 4), np.float32)  # b~'s normal + ks
        self.ring = g.zeros((n, 4), np.int8) if self.dynamic else g.zeros((1, 4), np.int8)
        self.eps_hat = g.zeros((n,), np.float32) if self.dynamic else g.zeros((1,), np.float32)
        # Per-frame scratch (not state: nothing in it survives to the next frame).
        self.b_tilde = g.empty((n, 4), np.float32)
        self.f_tilde = g.empty((n, 4), np.float32)
        self.aux = g.empty((n, 4), np.float32)
        self.fail = g.empty((n,), np.uint8)
        self.color = g.empty((n, 3), np.float32)  # packed rgb: FrameOutput.color as read
        resolve = self.resolve
        # edge history ping-pong: packed rgb (uint) + depth (half), 6 B/px (resolve.cl)
        self.history = [g.zeros((n * 3 if resolve else 4,), np.float16) for _ in range(2)]
        for hist in self.history:  # 11/11/10 rgb as 2 halves' bits, then the depths as halves
            guard.float_range(hist, 2 * n if resolve else 0, 3 * n if resolve else 4)
        self.resolved = g.empty((n, 3) if resolve else (1, 3), np.float32)
        self.edges = g.empty((n,) if resolve else (1,), np.uint8)  # gather's edge bits for "resolve"
        self.alpha = g.empty((n,), np.float32)
        self.evals = g.empty((n,), np.uint8)
        self.e_min = g.empty((n,) if self.dynamic else (1,), np.int8)  # residual scratch (eq. 24)
        # Adaptive scratch (pass "adaptive"): extra samples per scan group, then each group's first;
        # their total; each pixel's first, -1 if none; and each one's pixel·4 + k.
        self.scan_groups = -(-n // (g.scan_group * g.scan_chunk))
        self.group_sum = g.empty((self.scan_groups,), np.int32)
        self.extra_total = g.empty((1,), np.int32)
        self._total_host = np.zeros(1, np.int32)
        self.extra_base = g.empty((n,), np.int32)
        self.items = g.empty((K * n,), np.int32)
        self.none = g.zeros((1, 4), np.float32)  # no extra samples (a dummy argument)
        self.no_extra = g.empty((n,), np.int32)
        self.no_extra.fill(-1)  # adaptive = off
        self.tau: list[int | None] = [None] * K  # frame each buffer was last written
        self.last_t: int | None = None
        self._slice_key = None

    def state_bytes(self) -> int:
        n = self.r.width * self.r.height
        resolve = 6 * n if self.resolve else 0  # the edge history (packed rgb + half depth; the pong is scratch)
        return int(self.buffers.nbytes) + 2 * n + (4 * n if self.dynamic else 0) + resolve

    def alpha_slice(self) -> tuple[np.ndarray, int]:
        """α_τb(v_x, v_y) on the table's v grid at this run's τ_b (bilinear in the kernel)."""
        if AmortizedSupersampling._table is None:
            AmortizedSupersampling._table = load_alpha_table()
        table = AmortizedSupersampling._table
        if self._slice_key != self.params["tau_b"]:
            vy, vx = np.meshgrid(table.vy, table.vx, indexing="ij")
            sl = table.lookup(vx, vy, np.full_like(vx, self.params["tau_b"]))
            self._slice = self.r.gpu.to_device(np.ascontiguousarray(sl, np.float32))
            self._slice_key = self.params["tau_b"]
        return self._slice, len(table.vx)

    def _defines(self) -> dict[str, object]:
        d = dict(self.r.defines)
        d["FRAME_STRIDE"] = d["FR_OBJ"] + d["FR_OBJ_STRIDE"] * deform.slot_count(self.r.scene)
        if self.dynamic:
            d["DYNAMIC"] = 1
        if self.params["points"] == "derived":
            d["DERIVED"] = 1
        if self.relight:
            d["RELIGHT"] = 1
        if self.native:
            d["NATIVE"] = 1
        if self.silhouettes:
            d["SILHOUETTES"] = 1
        if self.resolve:
            d["EDGE_BITS"] = 1
        return d

    def _render(self, t: int):
        r, g = self.r, self.r.gpu
        h, w = r.height, r.width
        i = update_index(t, self.params["order"])
        # Step 1: the jitter g is drawn on the device with the rays (pass "rays", shaders/rays.cl).
        surf_s, sample = r.sample_jittered(t, rng.philox_key(self.seed, "amortized"), SIGMA_JITTER, quad=i,
                                           static=self.static if self.relight else None)
        self._static_lit(surf_s, sample, self.static)
        if self.params["points"] == "cast":
            centers = r.pixel_centers()
            surf_c, surf_q = r.cast(t, centers), r.cast(t, centers + PHI[i].astype(np.float32))
        else:  # "gather" derives both from the sample's surface (DERIVED); r_p_quad is unused
            surf_c = surf_q = surf_s

        have = self.last_t is not None
        rec = [r.scene.frame_record(t, w, h), r.scene.frame_record(self.last_t if have else t, w, h)]
        rec += [r.scene.frame_record(tk if tk is not None else t, w, h) for tk in self.tau]
        frames = g.upload(np.concatenate(rec))
        lanes = g.upload(self._lanes([tk if tk is not None else t for tk in self.tau]))
        has_buffer = sum(1 << k for k in range(K) if self.tau[k] is not None)
        defines = self._defines()
        n_prev, n_next = self.n_buf
        if not have:
            n_prev.fill(0)

        # Steps 1-3 (§4.2): reproject into every buffer, test depths, reconstruct b̃ and f̃ (eq. 19-20).
        gather = Pass(g, "amortized/gather.cl", "gather", defines)
        items, local = -(-w // g.lanes), g.local_gather
        if local is not None:  # a row padded to whole work-groups (the kernel returns past the row)
            items = -(-items // local[0]) * local[0]
        gather((items, h), local, r_p_center=surf_c.p_obj, r_n_center=surf_c.n_obj, r_p_quad=surf_q.p_obj,
               r_n_quad=surf_q.n_obj, r_sample=sample, r_frames=frames, r_lanes=lanes, r_buffers=self.buffers,
               r_n_prev=n_prev, width=w, height=h, i_t=i, depth_tol=self.params["depth_tol"], has_buffer=has_buffer,
               rw_b_tilde=self.b_tilde, rw_f_tilde=self.f_tilde, rw_fail=self.fail, rw_aux=self.aux,
               rw_residual_ring=self.ring, ring_slot=t % K, r_shininess=r.d_shininess, rw_b_tilde2=self.b_tilde2,
               r_sample_static=self.static, r_material=r.d_material, r_params=r.d_params, r_owner=r.d_owner,
               r_p_sample=surf_s.p_obj, rw_edges=self.edges)

        # Adaptive evaluation (§5.3): one more sample for each buffer whose reprojection failed.
        extra, extra_base, extra_static = self._adaptive_samples(t)

        if self.dynamic:  # the residual estimate ε̂ (eq. 24-25): min over the ring, then a 7×7 box
            Pass(g, "amortized/residual.cl", "residual_min", name="residual").over(
                w * h, r_residual_ring=self.ring, rw_e_min=self.e_min)
            Pass(g, "amortized/residual.cl", "residual")((w, h), r_e_min=self.e_min, width=w, height=h,
                                                        rw_eps_hat=self.eps_hat)
        sl, n_v = self.alpha_slice()
        # Steps 4-5: α from α_τb and α_τε (eq. 26-27), the buffer update (eq. 12) and the output (eq. 20),
        # LANES pixels per work-item (update.cl is written once in lane types).
        update = Pass(g, "amortized/update.cl", "update", defines)
        update((-(-w // g.lanes), h), r_sample=sample, r_b_tilde=self.b_tilde, r_f_tilde=self.f_tilde, r_fail=self.fail,
               r_aux=self.aux, r_extra=extra, r_extra_base=extra_base, r_alpha_slice=sl, n_v=n_v,
               r_eps_hat=self.eps_hat, tau_e=self.params["tau_e"], width=w, height=h, i_t=i, has_buffer=has_buffer,
               rw_buffers=self.buffers, rw_n_next=n_next, rw_color=self.color, rw_alpha=self.alpha,
               rw_evals=self.evals, r_sample_static=self.static, r_b_tilde2=self.b_tilde2,
               r_extra_static=extra_static)
        color = self.color
        self.surface = surf_s  # the frame's sample surface (what "resolve" read; kept for tests and tools)
        if self.resolve:
            resolve = Pass(g, "amortized/resolve.cl", "resolve", defines)  # the edge history (beyond the paper)
            resolve((-(-w // g.lanes), h), r_color=self.color, r_edges=self.edges, r_p_sample=surf_s.p_obj,
                    r_n_sample=surf_s.n_obj, r_frame_now=frames,
                    r_frame_prev=r.frame(self.last_t if have else t),
                    r_history=self.history[0], width=w, height=h, have_history=have, beta=self.params["beta"],
                    depth_tol=self.params["depth_tol"], rw_history=self.history[1], rw_color_out=self.resolved)
            self.history.reverse()
            color = self.resolved
        self.n_buf.reverse()
        self.tau[i] = t
        if self.params["adaptive"] == "on":
            # Buffers never written were filled from this frame's adaptive samples ("update").
            self.tau = [t if tk is None else tk for tk in self.tau]
        self.last_t = t

        evals = self.evals.get().reshape(h, w).astype(np.float32)
        maps = {
            "eval": evals,
            "N": n_next.get().reshape(h, w).astype(np.float32),
            "alpha": self.alpha.get().reshape(h, w),
            "fail": self.fail.get().reshape(h, w),
        }
        if self.dynamic:
            maps["residual"] = self.eps_hat.get().reshape(h, w)
        return self._rgb(color), evals, maps

    def _lanes(self, taus: list[int]) -> np.ndarray:
        """The four buffers' frames as float4 lanes (see gather.cl): intrinsics, then per object
        the 3×4 object->camera map of frame τ_k, entry by entry."""
        sc, w, h = self.r.scene, self.r.width, self.r.height
        kmat = sc.intrinsics(w, h)
        out = np.zeros((4 + 12 * deform.slot_count(sc), 4), np.float64)
        out[0:4] = np.array([kmat[0, 0], kmat[1, 1], kmat[0, 2], kmat[1, 2]])[:, None]
        for k, tk in enumerate(taus):
            w2c, _ = sc.view(tk)
            for o in range(len(sc.objects)):
                c = w2c @ sc.object_to_world(o, tk)  # 3×4
                out[4 + 12 * o : 16 + 12 * o, k] = c.reshape(-1)
            if deform.deforming(sc):  # the deforming triangles' slots (workbench/core/deform.py)
                out[4 + 12 * len(sc.objects) :, k] = deform.lane_columns(sc, tk, w2c)
        return out.astype(np.float32)

    def _adaptive_passes(self) -> tuple[Pass, Pass, Pass]:
        """Pass "adaptive"'s three kernels (reduce, scan, compact), built for the device's scan sizes."""
        if getattr(self, "_adaptive", None) is None:
            g = self.r.gpu
            d = {"ADAPTIVE_GROUP": g.scan_group, "ADAPTIVE_CHUNK": g.scan_chunk}
            self._adaptive = tuple(Pass(g, "amortized/adaptive.cl", k, d, name="adaptive")
                                   for k in ("adaptive_reduce", "adaptive_scan", "adaptive_compact"))
        return self._adaptive

    def _static_lit(self, surf, color, static) -> None:
        """Pass "static_lit": the samples on objects whose shading does not change keep their lit
        colour as the static layer, with a zero normal (relit as themselves in step 3)."""
        if self.static_lit is None or static is None:
            return
        Pass(self.r.gpu, "amortized/static_lit.cl", "static_lit").over(
            len(color), r_p_obj=surf.p_obj, r_color=color, r_owner=self.r.d_owner, r_static_lit=self.static_lit,
            rw_static=static)

    def _adaptive_samples(self, t: int):
        """§5.3's extra samples: pass "adaptive" lists them (one ray per failed buffer of each
        pixel) by a parallel scan on the device, the host reads only their total (to size the
        cast), and pass "rays" casts them."""
        r, g = self.r, self.r.gpu
        n = r.width * r.height
        none = self.none
        if self.params["adaptive"] != "on":
            return none, self.no_extra, none
        reduce, scan, compact = self._adaptive_passes()
        groups, size = self.scan_groups, g.scan_group
        reduce((groups * size,), (size,), r_fail=self.fail, rw_group_sum=self.group_sum, n=n)
        scan((size,), (size,), rw_group_sum=self.group_sum, rw_total=self.extra_total, n_groups=groups)
        compact((groups * size,), (size,), r_fail=self.fail, r_group_base=self.group_sum,
                rw_extra_base=self.extra_base, rw_items=self.items, n=n)
        cl.enqueue_copy(g.queue, self._total_host, self.extra_total.data)  # blocking: 4 bytes
        total = int(self._total_host[0])
        if total == 0:
            return none, self.extra_base, none
        static = g.empty((2 * total, 4), np.float32) if self.relight else None
        surf, extra = r.sample_jittered(t, rng.philox_key(self.seed, "amortized-extra"), SIGMA_JITTER,
                                        items=self.items[:total], static=static)
        self._static_lit(surf, extra, static)
        return extra, self.extra_base, static if static is not None else none
