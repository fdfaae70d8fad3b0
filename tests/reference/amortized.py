"""NumPy reference of one frame of amortized supersampling (Yang et al. 2009, §4–§6; SPEC §6.4).

Written for clarity, not speed: a loop over the K = 4 subpixel buffers, vectorized over pixels,
float64 arithmetic except where the kernels' storage precision is part of the result:

  * the buffers b_k are float16 RGBA (rgb estimate, a = view depth), read as float16 and written
    back rounded to float16 (round to nearest even, as vstore_half);
  * N is uint8: rint (half to even), clamped to [1, 255]; 0 means "no history";
  * the residual ring e_0..e_3 is int8 ×4, value·127 rounded half to even with saturation.

Frame records (float32 rows, FRAME_LAYOUT) describe the frames t, t−1 and τ_k; positions are
computed from them in float64 (reference/jittered.py `screen_from_record`).

One frame t with i = i(t) (shaders/amortized/{gather,residual,update}.cl, workbench/engine/methods/amortized.py):

  gather   r_k          footprint radius from the Jacobian of π_{τ_k} at the pixel center (eq. 15)
           b~(x_q)      reverse reprojection of the quadrant center into every buffer (eq. 14), the
                        16-tap tent sum (eq. 13, 16, 17) with radius r_k, a texel within
                        TENT_SNAP px of r_k weighing 0                                    (step 2)
           f~(x_c)      the same from the pixel center with radius 2 r_k; a buffer that fails its
                        frustum/depth test, has zero tent weight or was never written sets bit k
                        of the fail mask (step 3)
           v, N_{t-1}   fractional velocity since t−1 and N_{t-1}[π_{t-1}(p)] (nearest; 0 where no
                        buffer reprojects the pixel center: the N there is an occluder's)  (§4.2)
           e_0          s_t − b~ into slot t mod 4 of the ring (DYNAMIC, eq. 23)
  residual ε^          7×7 box (clamped at the edges) of the smallest-magnitude e_k (eq. 24, 25)
  update   a, α         a = max(1/(N+1), α_τb(v), α_τε), α = min(1, K·a) (eq. 21, 26, 27);
                        a = 1 where N_{t-1}[π_{t-1}(p)] = 0 (first sight, §4.2.1); α = 1 where
                        b~ has no weight (N still counts the sample with the rate a)
           b_i          α s + (1 − α) b~ (eq. 12), depth of the quadrant center
           f_t          (α/K) s + (1 − α/K) f~, the adaptive samples standing in for the failed
                        buffers with the mean weight of the others (eq. 20, §5.3, as update.cl)
           N_t          (a² + (1 − a)²/N_{t-1})^-1 with the rate a (eq. 8)

Relit shading (Params.relight, shading = relight): the buffers hold the static layer instead of
the colour, plane k albedo + depth and plane K + k the bumped object-space normal + ks (stored in 48
bits: each of x, y, z as rint(2047 c) + 2048 and ks as rint(4095 ks) in 12 bits; `unpack_buffers`,
`quantize_normal`), blended
by eq. 12 from the sample's static layer (Inputs.static); step 3 lights each buffer's
reconstruction at frame t (`relight`: shade.cl's lighting with Toksvig's lobe for the shortened
mean normal) and sums w_k L_t(b_k(.)); the residual is not used.

The 16-tap sum of eq. 16 is computed directly (every texel ⌊p_k⌋ + Δ with its tent weight), not
through the kernel's bilinear form (eq. 18, 19), so that comparing with the kernel also checks
that equivalence. The reprojection test does what the kernel does: the depth test uses the
bilinear depth at ⌊p_k⌋ + o_k and requires the smallest depth of the four texels that bilinear
fetch reads to be > 0 (0 = never written or background); a reprojection whose tent weights are
all zero fails.

Near-ties. The kernel computes in float32, this reference in float64, so a decision taken on an
exact threshold (a floor at an integer, the image border, the depth tolerance, the half-way
point of a rounding) may go either way. `Result.unsure(output)` marks the pixels where some
decision that output depends on lies within a small margin of its threshold (margins below);
everywhere else the two must agree exactly (masks, N, eval count) or to float precision
(colours). Where residual bytes are unsure, ε^ must still lie within `eps_bound`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from reference.jittered import bilinear, screen_from_record, texels
from reference.reproject import depth_matches, in_frustum
from workbench.core.scene import FRAME_LAYOUT as L
from workbench.engine.alpha_table import PHI, AlphaTable

K = 4
DELTAS = np.array([[0, 0], [1, 0], [0, 1], [1, 1]])  # Δ of eq. 16 (SPEC §11), (x, y)
R_MIN, R_MAX = 1e-3, 64.0  # clamp of the footprint radius (gather.cl)
TENT_SNAP = 2.0**-11  # px: step 2's tents are 0 this close to their radius (gather.cl TENT_SNAP)

# Margins of the near-tie detection (float32 positions are good to ~1e-5 px at these sizes).
EPS_POS = 2e-4  # px: floor / tent-clamp / image-border decisions
EPS_DEPTH = 1e-4  # relative: the depth test
EPS_O = 1e-5  # 1 − o_k below this: ⌊p_k⌋ + o_k may round up to the next texel in float32
EPS_W = 1e-4  # a tent weight sum below this is ill-conditioned (o_k = ratio of tiny numbers)
EPS_SHARE = 1e-4  # an uncertain buffer whose share of b~'s weight is below this cannot matter
EPS_ROUND = 1e-3  # distance of N, and of e·127, to a half-integer (float32 error: ~1e-4 at most)


# {{{ inputs, state, result


@dataclass
class Inputs:
    """What the method computes for frame t before the gather pass (float4 arrays, (n, 4))."""

    p_center: np.ndarray  # object-space point at the pixel center, w = object id (−1 background)
    n_center: np.ndarray  # object-space normal at the pixel center, w = view depth
    p_quad: np.ndarray  # the same at the quadrant center x_c + φ_i
    n_quad: np.ndarray
    sample: np.ndarray  # the shaded sample s_t at x_q + g_t: rgb, w = its depth
    frame_now: np.ndarray  # frame records (rows of float4, FRAME_LAYOUT) of t,
    frame_prev: np.ndarray  # of the previous frame (t − 1; t itself on the first frame)
    frame_tau: list[np.ndarray]  # and of τ_k, the frame buffer k was last written (t if never)
    extra: np.ndarray | None = None  # (n, K, 4) adaptive sample for buffer k of pixel p (NaN: none)
    static: np.ndarray | None = None  # relight: (n, 2, 4) the sample's static layer (albedo, depth | normal, ks)
    extra_static: np.ndarray | None = None  # relight: (n, K, 2, 4) the adaptive samples' static layer
    shininess: np.ndarray | None = None  # relight: (objects,) the materials' exponents
    # relight: {object: f(m, n_world, pos, eye, light, light_color, ambient) -> rgb}, its user lighting
    lightings: dict | None = None
    owner: np.ndarray | None = None  # silhouettes: (objects or slots,) the object each belongs to


@dataclass
class State:
    """The method's state before frame t."""

    buffers: np.ndarray  # (K, n, 4) float16 (relight: (2K, n, 4) float32, the normal planes decoded)
    n_prev: np.ndarray  # (n,) uint8 N_{t-1} (0 everywhere on the first frame)
    has_buffer: int  # bit k: buffer k written at least once
    ring: np.ndarray | None = None  # (n, 4) int8 residual ring (DYNAMIC only)


@dataclass
class Params:
    i: int  # i(t), the buffer updated this frame
    ring_slot: int  # t mod K
    table: AlphaTable
    tau_b: float = 0.2
    tau_e: float = 0.02
    depth_tol: float = 0.01
    dynamic: bool = False
    adaptive: bool = True
    relight: bool = False
    native: bool = False  # relight with the albedo plane alone, lit with the sample's normal and ks
    silhouettes: bool = False  # silhouette pixels fail step 3 in every buffer (gather.cl SILHOUETTES)


@dataclass
class Result:
    buffers: np.ndarray  # (K, n, 4) float16: plane i replaced (eq. 12)
    n_next: np.ndarray  # (n,) uint8 (eq. 8)
    color: np.ndarray  # (n, 3) float64 (eq. 20)
    alpha: np.ndarray  # (n,) α = min(1, K·a)
    rate: np.ndarray  # (n,) a
    evals: np.ndarray  # (n,) uint8: 1 + adaptive samples
    fail: np.ndarray  # (n,) uint8: bit k = buffer k fails step 3
    b_tilde: np.ndarray  # (n, 4): b~ rgb (0 where no weight), w = Σ w_k of passing buffers
    f_tilde: np.ndarray  # (n, 4): Σ w_k f_k rgb (numerator), w = Σ w_k (before the adaptive samples)
    velocity: np.ndarray  # (n, 2) fractional velocity
    n_fetch: np.ndarray  # (n,) N_{t-1}[π_{t-1}(p)]
    radius: np.ndarray  # (n, K) r_k
    eps_hat: np.ndarray | None = None  # (n,) ε^ (DYNAMIC)
    ring: np.ndarray | None = None  # (n, 4) int8 after this frame (DYNAMIC)
    eps_bound: np.ndarray | None = None  # (n,) how far ε^ may move with the unsure ring bytes
    parts: dict[str, np.ndarray] = field(default_factory=dict)  # near-tie masks by cause

    def unsure(self, what: str) -> np.ndarray:
        """Pixels where output `what` may differ from the kernel's on a near-tie.

        fail, evals  a step-3 test near its threshold;
        alpha        b~'s weight near 0 where α < 1 with history, N_{t-1} (its fetch, or whether
                     any step-3 test passes), ε^ (DYNAMIC);
        color        either of those;
        buffer       as alpha (b~'s value only matters where α < 1);
        N            N_{t-1}, ε^, rounding;
        ring         the new byte: a rounding tie or an unsure b~."""
        p = self.parts
        n_prev = p["n_fetch"] | p["fail"]
        alpha = p["history_alpha"] | n_prev | p["eps"]
        return {"fail": p["fail"], "evals": p["fail"], "alpha": alpha, "color": alpha | p["fail"],
                "buffer": alpha, "N": n_prev | p["eps"] | p["n_round"], "ring": p["ring"]}[what]


def adaptive_list(fail: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pass "adaptive" (shaders/amortized/adaptive.cl): (extra_base (n,) int, items (m,) int) for a
    fail mask: pixel p's extra samples start at extra_base[p] (-1 if it has none), one per set bit
    k in pixel order, then k ascending, each listed as p·4 + k."""
    fail = np.asarray(fail, np.uint8)
    bits = ((fail[:, None] >> np.arange(K, dtype=np.uint8)) & 1).astype(bool)
    pix, kk = np.nonzero(bits)
    counts = bits.sum(axis=1)
    base = np.where(counts > 0, np.cumsum(counts) - counts, -1)
    return base, pix * K + kk


def unpack_extra(packed: np.ndarray, fail: np.ndarray, channels: int = 4) -> np.ndarray:
    """(n, K, channels) from the method's packed adaptive samples: pixel order, then k ascending over
    the set bits of the fail mask it drew them for (workbench/engine/methods/amortized.py)."""
    n = len(fail)
    bits = ((np.asarray(fail, np.uint8)[:, None] >> np.arange(K, dtype=np.uint8)) & 1).astype(bool)
    pix, kk = np.nonzero(bits)
    out = np.full((n, K, channels), np.nan)
    if len(pix):
        out[pix, kk] = np.asarray(packed, np.float64).reshape(-1, channels)[: len(pix)]
    return out


# }}}


# {{{ the relit buffers' packed normal + ks planes (gather.cl NRM_PLANES, update.cl nrm_pack)

NRM_SCALE = np.array([2047.0, 2047.0, 2047.0, 4095.0], np.float32)
NRM_BIAS = np.array([2048.0, 2048.0, 2048.0, 0.0], np.float32)
NRM_LO = np.array([-1.0, -1.0, -1.0, 0.0], np.float32)


def quantize_normal(v: np.ndarray) -> np.ndarray:
    """(n, 4) normal + ks as stored (float32 arithmetic, as the kernel's), decoded to float32."""
    x = np.clip(np.asarray(v, np.float32), NRM_LO, np.float32(1))
    q = np.rint(x * NRM_SCALE + NRM_BIAS)
    return (q - NRM_BIAS).astype(np.float32) * (np.float32(1) / NRM_SCALE)


def unpack_buffers(raw: np.ndarray, n: int, packed: bool) -> np.ndarray:
    """The method's buffer array as planes: (K, n, 4) float16, or with `packed` (relit, two planes
    per buffer) (2K, n, 4) float32: the K half4 planes, then the K normal + ks planes decoded."""
    raw = np.asarray(raw).view(np.uint16)
    col = raw[: K * n * 4].view(np.float16).reshape(K, n, 4)
    if not packed:
        return col.copy()
    lo = raw[K * n * 4 : K * n * 6].view(np.uint32).reshape(K, n)
    hi = raw[K * n * 6 : K * n * 7].astype(np.uint32).reshape(K, n)
    q = np.stack([lo & 0xFFF, (lo >> 12) & 0xFFF, (lo >> 24) | ((hi & 0xF) << 8), hi >> 4], axis=-1)
    nrm = (q.astype(np.float32) - NRM_BIAS) * (np.float32(1) / NRM_SCALE)
    return np.concatenate([col.astype(np.float32), nrm.astype(np.float32)], axis=0)


# }}}

# {{{ frame records: transforms, tangent plane, Jacobian (eq. 15)


def _rows(fr: np.ndarray, base: int) -> np.ndarray:
    return np.asarray(fr, np.float64)[base : base + 3]  # 3×4


def _obj_rows(fr: np.ndarray, o: int) -> tuple[np.ndarray, np.ndarray]:
    """(object->world 3×4, world->object 3×4) of object o in a frame record."""
    base = L["FR_OBJ"] + L["FR_OBJ_STRIDE"] * o
    return _rows(fr, base), _rows(fr, base + 3)


def jacobian(fr_now: np.ndarray, fr_prev: np.ndarray, obj: np.ndarray, p_obj: np.ndarray, n_obj: np.ndarray,
             px: np.ndarray) -> np.ndarray:
    """(n, 4) J = ∂π_prev/∂x_now (J00, J01, J10, J11) at screen positions px (eq. 15).

    The surface is its tangent plane at the hit (normal n_obj at frame t): a ray through px + dx
    meets it at P + dP with dP/dx = u (I − d nᵀ/(n·d)) ∂d/∂x; dP goes to object space at frame t,
    is carried to fr_prev by the object's transform there and differentiated through the pinhole
    projection (analytic, like frame.cl `surface_tangents` and `jacobian_in`)."""
    now = np.asarray(fr_now, np.float64)
    prev = np.asarray(fr_prev, np.float64)
    cam_n, cam_p = now[L["FR_CAM"] : L["FR_CAM"] + 3], prev[L["FR_CAM"] : L["FR_CAM"] + 3]
    fx, fy, cx, cy = now[L["FR_INTR"]]
    fxp, fyp = prev[L["FR_INTR"], 0], prev[L["FR_INTR"], 1]
    eye = now[L["FR_EYE"], :3]
    out = np.zeros((len(obj), 4))
    for o in np.unique(obj):
        if o < 0:
            continue
        sel = obj == o
        m_now, inv_now = _obj_rows(now, int(o))
        m_prev, _ = _obj_rows(prev, int(o))
        p = np.asarray(p_obj, np.float64)[sel]
        pw = p @ m_now[:, :3].T + m_now[:, 3]
        nw = np.asarray(n_obj, np.float64)[sel] @ inv_now[:, :3]  # inverse transpose
        nw /= np.linalg.norm(nw, axis=1, keepdims=True)
        a = (px[sel, 0] - cx) / fx
        b = (px[sel, 1] - cy) / fy
        d = a[:, None] * cam_n[0, :3] + b[:, None] * cam_n[1, :3] + cam_n[2, :3]
        denom = np.einsum("ij,ij->i", nw, d)
        denom = np.where(np.abs(denom) < 1e-6, np.where(denom < 0, -1e-6, 1e-6), denom)
        u = np.einsum("ij,ij->i", nw, pw - eye) / denom
        tangents = []
        for dd in (cam_n[0, :3] / fx, cam_n[1, :3] / fy):
            dp = u[:, None] * (dd - d * ((nw @ dd) / denom)[:, None])
            tangents.append(dp @ inv_now[:, :3].T)  # world -> object (linear part)
        pc = (p @ m_prev[:, :3].T + m_prev[:, 3]) @ cam_p[:, :3].T + cam_p[:, 3]
        iz = np.where(np.abs(pc[:, 2]) > 1e-20, 1.0 / np.where(pc[:, 2] == 0, 1.0, pc[:, 2]), 0.0)
        cols = []
        for t_obj in tangents:
            c = (t_obj @ m_prev[:, :3].T) @ cam_p[:, :3].T
            cols.append((fxp * iz * (c[:, 0] - pc[:, 0] * iz * c[:, 2]),
                         fyp * iz * (c[:, 1] - pc[:, 1] * iz * c[:, 2])))
        (j00, j10), (j01, j11) = cols
        out[sel] = np.stack([j00, j01, j10, j11], axis=1)
    return out


def footprint_radius(jac: np.ndarray) -> np.ndarray:
    """eq. 15: r_k = ||J (½, ½)ᵀ||_∞ over the four corners (±½, ±½) = ½ max row sum of |J|,
    clamped to [1e-3, 64]."""
    j = np.abs(jac)
    return np.clip(0.5 * np.maximum(j[:, 0] + j[:, 1], j[:, 2] + j[:, 3]), R_MIN, R_MAX)


# }}}


# {{{ pass "derive": the pixel and quadrant centers on the sample's tangent plane (§5.1)


DEPTH_MAX = 65504.0  # largest half float (workbench/engine/render.py)


def derive(p_sample: np.ndarray, n_sample: np.ndarray, fr_now: np.ndarray, phi: np.ndarray, width: int,
           height: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(p_center, n_center, p_quad, n_quad) (n, 4) from the sample's surface (n, 4), as
    plane_point in shaders/amortized/gather.cl: the rays through x_c = p + ½ and x_q = x_c + φ meet the plane
    through the sample's point with its (world-space, unit) normal at frame t; the object and
    the normal are the sample's, n.w the ray parameter there (= view depth, at most DEPTH_MAX).
    Where |n·d| < 1e-6 or the plane lies behind the eye the sample's point and depth stand in."""
    n = width * height
    ps, ns = np.asarray(p_sample, np.float64), np.asarray(n_sample, np.float64)
    now = np.asarray(fr_now, np.float64)
    cam = now[L["FR_CAM"] : L["FR_CAM"] + 3]
    fx, fy, cx, cy = now[L["FR_INTR"]]
    eye = now[L["FR_EYE"], :3]
    obj = ps[:, 3].astype(np.int64)
    ys, xs = np.divmod(np.arange(n), width)
    xc = np.stack([xs + 0.5, ys + 0.5], axis=1)
    out = [ps.copy(), ns.copy(), ps.copy(), ns.copy()]
    for o in np.unique(obj):
        if o < 0:
            continue
        sel = obj == o
        m, inv = _obj_rows(now, int(o))
        pw = ps[sel, :3] @ m[:, :3].T + m[:, 3]
        nw = ns[sel, :3] @ inv[:, :3]  # inverse transpose
        nw /= np.linalg.norm(nw, axis=1, keepdims=True)
        h = np.einsum("ij,ij->i", nw, pw - eye)
        for slot, px in ((0, xc[sel]), (2, xc[sel] + phi)):
            d = ((px[:, 0] - cx) / fx)[:, None] * cam[0, :3] + ((px[:, 1] - cy) / fy)[:, None] * cam[1, :3] + cam[2, :3]
            den = np.einsum("ij,ij->i", nw, d)
            u = np.where(den != 0, h / np.where(den != 0, den, 1.0), 0.0)
            ok = (np.abs(den) >= 1e-6) & (u > 0)
            dp = ((eye - pw) + u[:, None] * d) @ inv[:, :3].T
            out[slot][sel, :3] = np.where(ok[:, None], ps[sel, :3] + dp, ps[sel, :3])
            out[slot + 1][sel, 3] = np.where(ok, np.minimum(u, DEPTH_MAX), ns[sel, 3])
    return tuple(out)


# }}}


# {{{ tent reconstruction (eq. 13, 14, 16, 17, 18, 19)


def tent(d: np.ndarray, r: np.ndarray, snap: float = 0.0) -> np.ndarray:
    """eq. 13: Λ_r(d) = clamp(1 − |d_x|/r, 0, 1) · clamp(1 − |d_y|/r, 0, 1); d (..., 2), r (...). An axis
    within `snap` px of the radius (|d| ≥ r − snap) weighs 0 (gather.cl tentL; step 2 uses TENT_SNAP)."""
    r = np.asarray(r, np.float64)[..., None]
    t = np.clip(1.0 - np.abs(d) / r, 0.0, 1.0)
    return np.prod(np.where(np.abs(d) < r - snap, t, 0.0), axis=-1)


def tent_taps(u: np.ndarray, r: np.ndarray, snap: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """eq. 17: (⌊u⌋ (n, 2), w_Δ (n, 4)) with w_Δ = Λ_r(u − (⌊u⌋ + Δ)), Δ in DELTAS order."""
    q = np.floor(u)
    d = u[:, None, :] - (q[:, None, :] + DELTAS)
    return q, tent(d, np.asarray(r)[:, None], snap)


def tent_sum(plane: np.ndarray, q: np.ndarray, w: np.ndarray, width: int, height: int) -> np.ndarray:
    """eq. 16, one buffer: Σ_Δ w_Δ b[⌊u⌋ + Δ] (n, 4), texel addressing clamped to the edge."""
    x, y = q[:, 0].astype(np.int64), q[:, 1].astype(np.int64)
    acc = np.zeros((len(q), 4))
    for j, (dx, dy) in enumerate(DELTAS):
        acc += w[:, j, None] * texels(plane, width, height, x + dx, y + dy)
    return acc


def fetch_offset(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """eq. 18, 19 (corrected, SPEC §11): (o_k (n, 2), w_k (n,)) with w_k = Σ_Δ w_Δ and
    o_k = ((w_(1,0) + w_(1,1)) / w_k, (w_(0,1) + w_(1,1)) / w_k); o_k = 0 where w_k = 0."""
    wk = w.sum(axis=1)
    safe = np.where(wk > 0, wk, 1.0)
    o = np.stack([(w[:, 1] + w[:, 3]) / safe, (w[:, 2] + w[:, 3]) / safe], axis=1)
    return np.where((wk > 0)[:, None], o, 0.0), wk


def bilinear_block(block: np.ndarray, o: np.ndarray) -> np.ndarray:
    """Standard bilinear interpolation inside one 2×2 block (n, 4 taps in DELTAS order, C) at o (n, 2)."""
    ox, oy = o[:, 0:1], o[:, 1:2]
    return ((1 - ox) * (1 - oy) * block[:, 0] + ox * (1 - oy) * block[:, 1]
            + (1 - ox) * oy * block[:, 2] + ox * oy * block[:, 3])


@dataclass
class Reprojection:
    """One reprojection of n points into one buffer."""

    ok: np.ndarray  # inside the frustum, w_k > 0, and passes the min-depth and depth tests
    w: np.ndarray  # w_k = Σ_Δ w_Δ (0 where it does not pass)
    value: np.ndarray  # (n, 4) Σ_Δ w_Δ b[⌊p_k⌋ + Δ] (0 where it does not pass)
    value2: np.ndarray | None  # the same from the buffer's second plane (relight)
    w_all: np.ndarray  # w_k whether or not it passes
    uncertain: np.ndarray  # some decision within a margin of its threshold


def reproject_into_buffer(plane: np.ndarray, fr_k: np.ndarray, k: int, obj: np.ndarray, p_obj: np.ndarray,
                          r: np.ndarray, depth_tol: float, width: int, height: int,
                          plane2: np.ndarray | None = None, snap: float = 0.0) -> Reprojection:
    """Reverse reprojection of surface points into buffer k at its frame τ_k, and its tent sum.

    eq. 14: p_k = π_{τ_k}(x) − φ_k in screen space; texel q of buffer k holds the estimate at
    q + ½ + φ_k, so in texel space u = π_{τ_k}(x) − φ_k − ½."""
    s = screen_from_record(fr_k, obj, p_obj)
    inside = (obj >= 0) & in_frustum(s, width, height)
    u = s[:, :2] - PHI[k] - 0.5
    q, wd = tent_taps(u, r, snap)  # eq. 17
    o, wk = fetch_offset(wd)  # eq. 19
    value = tent_sum(plane, q, wd, width, height)  # eq. 16
    # The tests, as the kernel does them: a tent of zero weight fails; otherwise the bilinear
    # fetch at ⌊p_k⌋ + o_k gives the depth for the depth test, and the four texels it reads
    # must all have a depth > 0.
    pos = q + o
    fetched, min_depth = bilinear(plane, width, height, pos)
    ok = inside & (wk > 0) & (min_depth > 0) & depth_matches(s[:, 2], fetched[:, 3], depth_tol)

    # Near-ties (see the module docstring).
    f = u - q
    border = np.minimum.reduce([np.abs(s[:, 0]), np.abs(s[:, 1]), np.abs(width - s[:, 0]), np.abs(height - s[:, 1])])
    near_int = (np.minimum(f, 1 - f) < EPS_POS).any(axis=1) & (r > 1 - EPS_POS)  # ⌊u⌋ flips (matters for r ≥ 1)
    near_clamp = (np.abs(f - r[:, None]) < EPS_POS).any(axis=1)  # w_(0,·) = 0 exactly or not: o = 1 or < 1
    if snap > 0:  # a texel on the snap's edge weighs about snap / r or 0
        edge = (r - snap)[:, None]
        near_clamp |= ((np.abs(f - edge) < EPS_POS) | (np.abs(1 - f - edge) < EPS_POS)).any(axis=1)
    o_near_one = ((1 - o > 0) & (1 - o < EPS_O)).any(axis=1)
    depth_edge = np.abs(np.abs(s[:, 2] - fetched[:, 3]) - depth_tol * np.abs(s[:, 2])) < EPS_DEPTH * np.abs(s[:, 2])
    uncertain = (obj >= 0) & ((border < EPS_POS) | (inside & (near_int | near_clamp | o_near_one
                                                              | (depth_edge & (min_depth > 0)) | (wk < EPS_W))))
    value2 = None if plane2 is None else np.where(ok[:, None], tent_sum(plane2, q, wd, width, height), 0.0)
    return Reprojection(ok, np.where(ok, wk, 0.0), np.where(ok[:, None], value, 0.0), value2, wk, uncertain)


def relight(albedo: np.ndarray, normal: np.ndarray, ks: np.ndarray, fr: np.ndarray, obj: np.ndarray,
            p_obj: np.ndarray, n_geo: np.ndarray, shininess: np.ndarray, lightings: dict | None = None) -> np.ndarray:
    """L_t of reconstructed static layers (gather.cl relightL): shade.cl's lighting at frame t of
    albedo, the mean bumped object-space normal (its world direction, turned to the camera's side
    of the surface by the geometric normal) and ks, with Toksvig's lobe for a mean normal of length
    |n| < 1: s' = s |n| / (|n| + s (1 − |n|)), ks' = ks (1 + s') / (1 + s). An object in `lightings`
    is lit by its own function instead (gather.cl: mt_user_lighting_x8), given the same record with
    the normal made unit."""
    from reference.materials import lighting

    n = len(obj)
    out = np.zeros((n, 3))
    o = np.maximum(obj, 0)
    eye, light = fr[L["FR_EYE"], :3], fr[L["FR_LIGHT"], :3]
    lc = fr[L["FR_LIGHT_COLOR"]]
    for ob in np.unique(o):
        sel = o == ob
        m, inv = _obj_rows(fr, int(ob))
        pw = p_obj[sel] @ m[:, :3].T + m[:, 3]
        nw = normal[sel] @ inv[:, :3]  # Σ_r n_r inv[r]: the inverse transpose (frame.cl normal_to_world)
        nw = nw / np.maximum(np.linalg.norm(nw, axis=1, keepdims=True), 1e-30)  # 0: a buffer that failed
        flip = np.where(np.sum((n_geo[sel] @ inv[:, :3]) * (eye - pw), axis=1) < 0, -1.0, 1.0)
        nw = nw * flip[:, None]
        length = np.minimum(np.linalg.norm(normal[sel], axis=1), 1.0)
        s0 = float(shininess[ob])
        s = s0 * length / np.maximum(length + s0 * (1 - length), 1e-6)
        mat = dict(albedo=albedo[sel], ks=ks[sel] * (1 + s) / (1 + s0), shininess=s)
        if lightings and int(ob) in lightings:
            mat["normal"] = normal[sel] / np.maximum(np.linalg.norm(normal[sel], axis=1, keepdims=True), 1e-15)
            out[sel] = lightings[int(ob)](mat, nw, pw, eye, light, lc[:3], lc[3])
        else:
            out[sel] = lighting(mat, nw, pw, eye, light, lc[:3], lc[3])
    # A zero mean normal: the albedo is a lit colour already (static_lit below), returned as it is.
    lit_already = np.sum(normal * normal, axis=1) == 0
    out[lit_already] = albedo[lit_already]
    return out


def static_lit(static: np.ndarray, color: np.ndarray, p_obj: np.ndarray, owner: np.ndarray,
               flags: np.ndarray) -> np.ndarray:
    """Pass "static_lit": (n, 2, 4) static layers, those of samples on an object whose shading does
    not change (flags[owner[object]]) replaced by their lit colour (depth kept) and a zero normal, ks."""
    out = np.array(static, copy=True)
    w = np.asarray(p_obj)[:, 3]
    on = (w >= 0) & np.asarray(flags, bool)[np.asarray(owner)[np.maximum(w, 0).astype(np.int64)]]
    out[on, 0, :3] = np.asarray(color)[on, :3]
    out[on, 1] = 0.0
    return out


# }}}


# {{{ the passes


def silhouette_mask(p_center: np.ndarray, owner: np.ndarray, width: int, height: int) -> np.ndarray:
    """(n,) bool: the pixel's sample lies on another object (its owner; −1 background) than the
    sample of one of its 4-neighbours (edge-clamped)."""
    w = np.asarray(p_center)[:, 3]
    o = np.where(w >= 0, np.asarray(owner)[np.maximum(w, 0).astype(np.int64)], -1).reshape(height, width)
    pad = np.pad(o, 1, mode="edge")
    sil = np.zeros_like(o, bool)
    for dy, dx in ((0, 1), (2, 1), (1, 0), (1, 2)):
        sil |= pad[dy:dy + height, dx:dx + width] != o
    return sil.reshape(-1)


def gather(inp: Inputs, state: State, prm: Params, width: int, height: int) -> dict[str, np.ndarray]:
    """Pass "gather": r_k (eq. 15), b~ (step 2, eq. 14–17), f~ and the fail mask (step 3, §5.3),
    velocity and N_{t-1}[π_{t-1}(p)] (§4.2), e_0 (eq. 23)."""
    n = width * height
    pc, nc = np.asarray(inp.p_center, np.float64), np.asarray(inp.n_center, np.float64)
    pq = np.asarray(inp.p_quad, np.float64)
    oc, oq = pc[:, 3].astype(np.int64), pq[:, 3].astype(np.int64)
    hit_c = oc >= 0
    ys, xs = np.divmod(np.arange(n), width)
    xc = np.stack([xs + 0.5, ys + 0.5], axis=1)
    planes = np.asarray(state.buffers).reshape(-1, n, 4).astype(np.float64)
    second = (lambda k: planes[K + k]) if prm.relight and not prm.native else (lambda k: None)

    # eq. 15: one radius per buffer, from the Jacobian at the pixel center (½ where it misses).
    radius = np.full((n, K), 0.5)
    for k in range(K):
        j = jacobian(inp.frame_now, inp.frame_tau[k], oc, pc[:, :3], nc[:, :3], xc)
        radius[hit_c, k] = footprint_radius(j[hit_c])

    # Velocity (§4.2.2) and N_{t-1}[π_{t-1}(p)] (eq. 8, nearest texel of the pixel-center grid).
    sp = screen_from_record(inp.frame_prev, oc, pc[:, :3])
    d = xc - sp[:, :2]
    velocity = np.where(hit_c[:, None], d - np.floor(d), 0.0)
    seen = hit_c & in_frustum(sp, width, height)
    nq = np.clip(np.floor(sp[:, :2]).astype(np.int64), 0, [width - 1, height - 1])
    n_fetch = np.where(seen, np.asarray(state.n_prev, np.float64)[nq[:, 1] * width + nq[:, 0]], 0.0)
    border = np.minimum.reduce([np.abs(sp[:, 0]), np.abs(sp[:, 1]), np.abs(width - sp[:, 0]),
                                np.abs(height - sp[:, 1])])
    frac = sp[:, :2] - np.floor(sp[:, :2])
    n_uncertain = hit_c & ((border < EPS_POS) | (np.minimum(frac, 1 - frac) < EPS_POS).any(axis=1))

    # Step 2: b~(x_q) from every written buffer, radius r_k (eq. 16).
    b_num, b_w, b2_num = np.zeros((n, 3)), np.zeros(n), np.zeros((n, 4))
    step2 = []
    for k in range(K):
        if not state.has_buffer & (1 << k):
            continue
        rp = reproject_into_buffer(planes[k], inp.frame_tau[k], k, oq, pq[:, :3], radius[:, k], prm.depth_tol,
                                   width, height, second(k), snap=TENT_SNAP)
        b_num += rp.value[:, :3]
        b_w += rp.w
        if rp.value2 is not None:
            b2_num += rp.value2
        step2.append(rp)
    b_tilde = np.where(b_w[:, None] > 0, b_num / np.where(b_w > 0, b_w, 1.0)[:, None], 0.0)
    b_tilde2 = np.where(b_w[:, None] > 0, b2_num / np.where(b_w > 0, b_w, 1.0)[:, None], 0.0)
    # b~ is uncertain where a buffer whose test is uncertain holds a share of its weight, or
    # where its total weight is tiny and any buffer could pass.
    w_tot = sum((rp.w_all for rp in step2), np.zeros(n))
    b_uncertain = np.zeros(n, bool)
    for rp in step2:
        b_uncertain |= rp.uncertain & (rp.w_all > EPS_SHARE * np.maximum(w_tot, EPS_W))
    if step2:
        b_uncertain |= (b_w < EPS_W) & np.any([rp.uncertain | rp.ok for rp in step2], axis=0) & (oq >= 0)

    # Step 3: f~(x_c) with radius 2 r_k; a buffer that was never written or fails sets its bit, as
    # every buffer does at a silhouette (prm.silhouettes).
    sil = silhouette_mask(pc, inp.owner, width, height) if prm.silhouettes else np.zeros(n, bool)
    f_num, f_w = np.zeros((n, 3)), np.zeros(n)
    fail = np.zeros(n, np.uint8)
    f_uncertain = np.zeros(n, bool)
    for k in range(K):
        if not state.has_buffer & (1 << k):
            fail |= np.where(hit_c, 1 << k, 0).astype(np.uint8)
            continue
        rp = reproject_into_buffer(planes[k], inp.frame_tau[k], k, oc, pc[:, :3], 2.0 * radius[:, k], prm.depth_tol,
                                   width, height, second(k))
        if prm.relight:  # w_k L_t(b_k(.)): each buffer's static layer lit at frame t
            ok = rp.ok
            wk = np.where(ok, rp.w, 1.0)[:, None]
            a = rp.value / wk
            b = np.asarray(inp.static, np.float64)[:, 1] if prm.native else rp.value2 / wk
            lit = relight(a[:, :3], b[:, :3], b[:, 3], inp.frame_now, oc, pc[:, :3], nc[:, :3], inp.shininess,
                          inp.lightings)
            f_num += np.where((ok & ~sil)[:, None], rp.w[:, None] * lit, 0.0)
        else:
            f_num += np.where(sil[:, None], 0.0, rp.value[:, :3])
        f_w += np.where(sil, 0.0, rp.w)
        fail |= np.where(hit_c & (~rp.ok | sil), 1 << k, 0).astype(np.uint8)
        f_uncertain |= rp.uncertain & ~sil

    # N belongs to the surface only if some buffer reprojects the pixel center (else: an occluder's).
    n_fetch = np.where(hit_c & (fail == 0xF), 0.0, n_fetch)
    return dict(radius=radius, velocity=velocity, n_fetch=n_fetch, n_uncertain=n_uncertain,
                b_tilde=np.concatenate([b_tilde, b_w[:, None]], axis=1), b_tilde2=b_tilde2, b_uncertain=b_uncertain,
                f_tilde=np.concatenate([f_num, f_w[:, None]], axis=1), f_uncertain=f_uncertain, fail=fail)


def to_int8(x: np.ndarray) -> np.ndarray:
    """convert_char_sat_rte: round half to even, saturate to [−128, 127]."""
    return np.clip(np.rint(x), -128, 127).astype(np.int8)


def residual_sample(sample: np.ndarray, b_tilde: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """eq. 23: e_0 = s_t − b~ as the mean over rgb, 0 where b~ has no weight; (e, e·127)."""
    e = np.where(b_tilde[:, 3] > 0, (np.asarray(sample, np.float64)[:, :3] - b_tilde[:, :3]).mean(axis=1), 0.0)
    return e, e * 127.0


def e_min(ring: np.ndarray) -> np.ndarray:
    """eq. 24: e_j with j = argmin_k |e_k| (the first on ties), in colour units."""
    e = np.asarray(ring, np.int64)
    j = np.argmin(np.abs(e), axis=1)
    return e[np.arange(len(e)), j] / 127.0


def box3(x: np.ndarray, width: int, height: int) -> np.ndarray:
    """eq. 25: B_3, the mean over the 7×7 window clamped to the image."""
    img = np.asarray(x, np.float64).reshape(height, width)
    out = np.zeros_like(img)
    for y in range(height):
        for xx in range(width):
            out[y, xx] = img[max(0, y - 3) : y + 4, max(0, xx - 3) : xx + 4].mean()
    return out.reshape(-1)


def alpha_rate(b_w: np.ndarray, n_fetch: np.ndarray, velocity: np.ndarray, prm: Params,
               eps_hat: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """eq. 21 / 26, 27: (a, α, a_base) with a = max(1/(N+1), α_τb(v), α_τε) clamped to 1, or 1 where
    N_{t-1}[π_{t-1}(p)] = 0 (first sight, §4.2.1), and α = min(1, K a), or 1 where b~ has no
    weight; a_base leaves α_τε out."""
    a_tb = prm.table.lookup(velocity[:, 0], velocity[:, 1], np.full(len(b_w), prm.tau_b))
    base = np.maximum(1.0 / (n_fetch + 1.0), a_tb)
    rate = base
    if prm.dynamic:
        rate = np.maximum(rate, a_eps(eps_hat, prm.tau_e))
    rate = np.where(n_fetch > 0, np.minimum(rate, 1.0), 1.0)
    alpha = np.where(b_w > 0, np.minimum(1.0, K * rate), 1.0)
    return rate, alpha, np.minimum(base, 1.0)


def a_eps(eps_hat: np.ndarray, tau_e: float) -> np.ndarray:
    """eq. 27: α_τε = 1 − τ_ε/|ε^| where |ε^| > τ_ε, else 0."""
    eps = np.abs(eps_hat)
    return np.where(eps > tau_e, 1.0 - tau_e / np.where(eps > 0, eps, 1.0), 0.0)


def blend(sample: np.ndarray, b_tilde: np.ndarray, alpha: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """eq. 12: b_i ← α s + (1 − α) b~, with the view depth of the quadrant center; float16."""
    rgb = alpha[:, None] * sample[:, :3] + (1.0 - alpha[:, None]) * b_tilde[:, :3]
    return np.concatenate([rgb, depth[:, None]], axis=1).astype(np.float16)


def output(sample: np.ndarray, f_tilde: np.ndarray, fail: np.ndarray, extra: np.ndarray | None, alpha: np.ndarray,
           adaptive: bool) -> tuple[np.ndarray, np.ndarray]:
    """eq. 20 with adaptive evaluation (§5.3): (f_t (n, 3), evals (n,)).

    Each failed buffer's adaptive sample enters f~ with the mean weight of the buffers that
    passed (weight 1 if none passed), as update.cl does; then f = (α/K) s + (1 − α/K) f~, or
    f = s where f~ has no weight at all."""
    bits = ((fail[:, None] >> np.arange(K, dtype=np.uint8)) & 1).astype(bool)
    n_fail = bits.sum(axis=1)
    n_ok = K - n_fail
    use = adaptive & (fail != 0)
    w_extra = np.where((n_ok > 0) & (f_tilde[:, 3] > 0), f_tilde[:, 3] / np.maximum(n_ok, 1), 1.0)
    acc, wsum = f_tilde[:, :3].copy(), f_tilde[:, 3].copy()
    if extra is not None:
        for k in range(K):
            take = use & bits[:, k]
            acc[take] += w_extra[take, None] * extra[take, k, :3]
            wsum[take] += w_extra[take]
    s = np.asarray(sample, np.float64)[:, :3]
    f_t = s.copy()
    have = wsum > 0
    f_tilde_n = acc[have] / wsum[have, None]
    a = alpha[have, None] / K
    f_t[have] = a * s[have] + (1 - a) * f_tilde_n
    evals = (1 + np.where(use, n_fail, 0)).astype(np.uint8)
    return f_t, evals


def update_n(rate: np.ndarray, n_fetch: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """eq. 8 with the rate a: N_t = (a² + (1 − a)²/N_{t-1})^-1 (1 where a = 1 or no history);
    (uint8 rint clamped to [1, 255], the unrounded value)."""
    ok = (rate < 1.0) & (n_fetch > 0)
    nn = np.where(ok, 1.0 / (rate**2 + (1.0 - rate) ** 2 / np.where(n_fetch > 0, n_fetch, 1.0)), 1.0)
    return np.clip(np.rint(nn), 1, 255).astype(np.uint8), nn


def amortized_frame(inp: Inputs, state: State, prm: Params, width: int, height: int,
                    eps_for_alpha: np.ndarray | None = None) -> Result:
    """The whole amortized update of one frame (gather, residual, update).

    eps_for_alpha: (DYNAMIC) an ε^ to use in eq. 27 instead of this reference's own, e.g. the
    kernel's once it has been checked against `Result.eps_hat` within `Result.eps_bound`: α_τε
    magnifies a one-step difference of a residual byte (1/127 over a 7×7 box moves α by up to
    ~1e-2 where |ε^| is near τ_ε), so the update pass is best checked from the same ε^."""
    n = width * height
    g = gather(inp, state, prm, width, height)
    b_w = g["b_tilde"][:, 3]

    eps_hat, ring, eps_bound = None, None, np.zeros(n)
    byte_unsure = np.zeros(n, bool)
    if prm.dynamic:
        _, e127 = residual_sample(inp.sample, g["b_tilde"])  # eq. 23
        ring = np.asarray(state.ring, np.int8).reshape(n, 4).copy()
        ring[:, prm.ring_slot] = to_int8(e127)
        eps_hat = box3(e_min(ring), width, height)  # eq. 24, 25
        # A new byte may differ by one step where e·127 sits on a rounding tie, or arbitrarily
        # where b~ is unsure. Whatever e_0 becomes, e_min keeps a magnitude <= M = min |e_k| over
        # the other slots, so it moves by at most |e_min| + M; ε^ by the window mean of that.
        near_half = np.abs(np.abs(e127 - np.floor(e127)) - 0.5) < EPS_ROUND
        byte_unsure = near_half | g["b_uncertain"]
        others = np.delete(np.abs(ring.astype(np.int64)), prm.ring_slot, axis=1).min(axis=1)
        moved = np.where(g["b_uncertain"], np.abs(e_min(ring)) + others / 127.0, 0.0)
        # One step either way only matters where e_0 is, or may become, the smallest; then e_min
        # may also change sign (|e_0| tied with an other byte of the opposite sign), so it moves by
        # at most |e_min| + (M + 1 step).
        one_step = near_half & (np.abs(np.rint(e127)) <= others + 1)
        moved = np.maximum(moved, np.where(one_step, np.abs(e_min(ring)) + (others + 1) / 127.0, 0.0))
        eps_bound = box3(moved, width, height)

    eps_used = eps_hat if eps_for_alpha is None or not prm.dynamic else np.asarray(eps_for_alpha, np.float64)
    rate, alpha, rate_base = alpha_rate(b_w, g["n_fetch"], g["velocity"], prm, eps_used)  # eq. 21/26
    buffers = np.asarray(state.buffers).reshape(-1, n, 4).copy()
    depth_q = np.asarray(inp.n_quad, np.float64)[:, 3]
    if prm.relight:  # eq. 12 on the static layer: albedo (+ depth), then normal + ks
        st = np.asarray(inp.static, np.float64)
        buffers[prm.i] = blend(st[:, 0], g["b_tilde"], alpha, depth_q)
        if not prm.native:
            mix = alpha[:, None] * st[:, 1] + (1.0 - alpha[:, None]) * g["b_tilde2"]
            buffers[K + prm.i] = quantize_normal(mix)
    else:
        buffers[prm.i] = blend(np.asarray(inp.sample, np.float64), g["b_tilde"], alpha, depth_q)  # eq. 12
    color, evals = output(inp.sample, g["f_tilde"], g["fail"], inp.extra, alpha, prm.adaptive)  # eq. 20
    if prm.adaptive and inp.extra is not None:
        # A buffer never written before starts from its own adaptive sample (rgb + its depth).
        bits = ((g["fail"][:, None] >> np.arange(K, dtype=np.uint8)) & 1).astype(bool)
        for k in range(K):
            if k != prm.i and not state.has_buffer & (1 << k):
                take = bits[:, k]
                if prm.relight:
                    buffers[k][take] = np.asarray(inp.extra_static[take, k, 0], np.float64).astype(np.float16)
                    if not prm.native:
                        buffers[K + k][take] = quantize_normal(inp.extra_static[take, k, 1])
                else:
                    buffers[k][take] = np.asarray(inp.extra[take, k], np.float64).astype(np.float16)
    n_next, n_raw = update_n(rate, g["n_fetch"])  # eq. 8

    # Near-ties, per output (see Result.unsure).
    history = g["b_uncertain"]
    eps_matters = np.zeros(n, bool)
    if prm.dynamic and eps_for_alpha is None:
        eps_matters = (eps_bound > 0) & (a_eps(np.abs(eps_hat) + eps_bound, prm.tau_e) > rate_base)
    parts = {
        "fail": g["f_uncertain"],  # a step-3 test (fail mask, eval map, f~)
        "history": history,  # whether b~ has weight, or its value
        "history_alpha": history & (K * rate < 1),  # ... where that changes α
        "n_fetch": g["n_uncertain"],  # N_{t-1}[π_{t-1}(p)]
        "eps": eps_matters,  # ε^ where it can change α
        "n_round": np.abs(np.abs(n_raw - np.floor(n_raw)) - 0.5) < EPS_ROUND,
        "ring": byte_unsure,
    }
    return Result(buffers=buffers, n_next=n_next, color=color, alpha=alpha, rate=rate, evals=evals, fail=g["fail"],
                  b_tilde=g["b_tilde"], f_tilde=g["f_tilde"], velocity=g["velocity"], n_fetch=g["n_fetch"],
                  radius=g["radius"], eps_hat=eps_hat, ring=ring, eps_bound=eps_bound, parts=parts)


# }}}
