"""The α_τb table of amortized supersampling (§5.2 and the appendix "Beyond linear resampling").

What the table is
-----------------
``alpha[i_tau, i_vy, i_vx]`` is the smallest per-pixel rate ``a`` that keeps the blur of the
subpixel-buffer method under constant panning below a threshold τ_b:

    α_τb(v, τ_b) = min { a : M(v, a) <= τ_b },   a in [1/256, 1/4]

``a`` has the units of 1/(N+1) in eq. 21; the blend factor a buffer gets in eq. 12 is
α_b = min(1, K·a) (K = 4). So a = 1/256 is the most accumulation the 8-bit N allows and
a = 1/4 means α_b = 1, a full reset. Where no a reaches τ_b the table holds 1/4.

Axes (all uniform, both ends included, stored in the file):
  * ``vx``, ``vy``: fractional velocity, 0..1 (n_v = 64 samples). v is the screen motion of the
    surface per frame, in pixels: a point at screen x in frame t was at x − v in frame t−1,
    i.e. v = x − π_{t−1}(x). Only frac(v) matters; v = 1 is the same as v = 0 and both ends
    are in the axes so a lookup of frac(v) never wraps. M (and so the table) is symmetric under
    v_x -> 1 − v_x and under v_y -> 1 − v_y (mirroring x relabels the buffers 0<->1, 2<->3,
    which maps the irregular sequence onto itself shifted by 8 frames), so the sign convention
    of v does not matter; it is not symmetric under swapping v_x and v_y.
  * ``tau_b``: the blur threshold on σ² + μ² in pixels² (n_tau = 64, linear), from σ_g² to TAU_MAX =
    1 px² (see ``choose_tau_axis``). σ_g² is the smallest moment anything reaches: a = 1/4 gives it
    at every v, and every a gives it at v = 0; below it no a qualifies, so row 0 is 1/4 except at
    the corners v in {0, 1}² (no motion), where it is 1/256. The top is NOT where a reaches 1/256
    for most v: the drift of nearest-sampling (Fig. 6) grows like v/α_b, so M(v, 1/256) has a median
    of about 15 px² and a 90th percentile of about 49 px² over v; a linear axis that long would
    leave the useful range τ_b ~ 0.1..1 px² (blur std up to 1 px, i.e. up to about 4x the variance
    σ_G² = 0.224 of the target filter) within one or two samples, and the trilinear lookup there
    would be off by up to 15x. With the top at 1 px² the lookup is within 5% (0.5% at the 99th
    percentile) of the exact inversion for τ_b in 0.1..1. Lookups above the top read the top row: α
    is non-increasing in τ_b, so that is the conservative side (less blur).
  * fastest index is vx, for a trilinear lookup in a kernel (see ``AlphaTable.lookup``).

The simulation (moments only, no signal)
----------------------------------------
K = 4 buffers with offsets φ_k (x, y): k=0 (−¼,−¼), 1 (¼,−¼), 2 (−¼,¼), 3 (¼,¼) (SPEC §11).
Pixel p's center is at p + 0.5; texel q of buffer k holds the estimate at q + 0.5 + φ_k as of
the frame τ_k when buffer k was last written. Frame t updates buffer i = i(t) (IRREGULAR[t % 32]
or t % 4) at target x = p + 0.5 + φ_i. Every texel of a buffer has the same sample
distribution (translation invariance), so per buffer k we track the mean offset μ_k and the
second moment m2_k about its own target center, per axis. For each buffer j (its own τ_j):

    u_j = x − v (t − τ_j) − φ_j − 0.5,  q = floor(u_j)                       (eq. 14)
    w_{j,Δ} = Λ_0.5(u_j − (q + Δ)),  δ_{j,Δ} = (q + Δ) − u_j,  Δ in {0,1}²    (eq. 13, 16, 17)

(r = 0.5 since the Jacobian of a pan is the identity, eq. 15). With W = Σ w and the OLD state:

    μ_i  <- (1 − α_b) Σ w (μ_j + δ) / W
    m2_i <- α_b σ_g² + (1 − α_b) Σ w (m2_j + 2 μ_j δ + δ²) / W                (eq. 12)

and μ_i = 0, m2_i = σ_g² where W = 0; then τ_i = t. The fresh sample is jittered around the
quadrant center with σ_g = 0.2575 per axis (§5.1 step 1). The state is started at μ = 0,
m2 = σ_g², with the buffers written in the 4 frames before t = 0.

The update is affine in the state, so the converged state is the fixed point of one period
(32 frames) of updates. ``method="solve"`` (default, used to build the table) finds it exactly:
it runs one period on the zero state and the 8 unit states per axis, which gives the period
map s -> P s + c, and solves (I − P) s = c. ``method="iterate"`` runs whole periods from the
initial state until the change per period is below ``tol`` (slow for α_b = 1/64: thousands of
frames); the tests check the two agree. From the converged state one more period is run and
M(v, a) = mean of m2 over the 32 frames (state of all 4 buffers after each frame's update),
over x and y (eq. 10) and over the 4 buffers; this is σ² + μ² (§5.2 item 2). The mean |μ|
(Euclidean, same averaging) is the drift of Fig. 6.

The inversion
-------------
M is computed on a fine a-grid (N_A = 256 points, log-spaced from 1/256 to 1/4). For each v
and τ_b, the first grid point with M <= τ_b is found; between it and the previous one
(where M > τ_b) log a is interpolated linearly in M. None: 1/4. First point: 1/256. This is
non-increasing in τ_b by construction. M <= τ_b + 1e-9 counts as meeting τ_b, so that
v = 0 (where M = σ_g² up to rounding for every a) gives 1/256 even at τ_b = σ_g².
M is non-increasing in a (to rounding) at every v of the 64² grid (constant at v = 0), so
there "smallest a" is the one crossing point. It is not monotone everywhere: on the
half-pixel line v_y = 1/2 (not a grid line; 6 of 127² points of a finer check, e.g.
v = (0.21, 0.5)) the blur stays small and M first rises with a by up to 6.5e-4 px² before
it falls to σ_g²; the rule above then takes the first crossing from the small-a side.

The file
--------
``workbench/data/alpha_table.npz`` (generated by ``workbench precompute-alpha``, i.e.
``precompute``): ``alpha`` float32 (64, 64, 64), ``vx``, ``vy``, ``tau_b`` float64, and metadata
``sigma_jitter``, ``sequence`` (int array), ``order``, ``n_a``, ``a_min``, ``a_max``, ``k``.
"""

from __future__ import annotations

import argparse
import os
import secrets
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

K = 4
# Subpixel offsets φ_k (x, y) in pixels (§5.1, corrected per SPEC §11).
PHI = np.array([[-0.25, -0.25], [0.25, -0.25], [-0.25, 0.25], [0.25, 0.25]])


def phi_defines() -> dict[str, str]:
    """φ_k as the kernels read it (PHI_X0..3, PHI_Y0..3, -D defines): the one source is PHI above."""
    return {f"PHI_{axis}{k}": f"{PHI[k][j]:g}f" for k in range(len(PHI)) for j, axis in enumerate("XY")}


# Irregular update sequence of §5.2 (period 32) and the round-robin of §5.1.
IRREGULAR = (0, 1, 2, 3, 0, 2, 1, 3, 1, 0, 3, 2, 1, 3, 0, 2,
             2, 3, 0, 1, 2, 0, 3, 1, 3, 2, 1, 0, 3, 1, 2, 0)
ROUND_ROBIN = (0, 1, 2, 3)
PERIOD = len(IRREGULAR)
SEQUENCES = {"irregular": IRREGULAR, "round_robin": ROUND_ROBIN}
SIGMA_JITTER = 0.2575  # σ_g per axis of the fresh-sample jitter (§5.1 step 1)
TENT_RADIUS = 0.5  # r of Λ_r under panning (eq. 13, 15)
A_MIN = 1.0 / 256.0  # smallest 1/(N+1) with an 8-bit N (eq. 21)
A_MAX = 1.0 / K  # α_b = K·a = 1: full reset
N_A = 256  # size of the fine a-grid used by the inversion
TAU_MAX = 1.0  # top of the τ_b axis, px² (see the module docstring)
MOMENT_TOL = 1e-9  # M <= τ_b + MOMENT_TOL counts as meeting τ_b (float noise at M = σ_g²)
from workbench.core.files import DATA_DIR  # noqa: E402

DEFAULT_PATH = DATA_DIR / "alpha_table.npz"


def update_index(t: int, order: str) -> int:
    """i(t): the buffer updated at frame t, order "irregular" or "round_robin"."""
    if order not in SEQUENCES:
        raise ValueError(f"unknown update order {order!r}; expected one of {sorted(SEQUENCES)}")
    seq = SEQUENCES[order]
    return seq[t % len(seq)]


def a_grid(n_a: int = N_A) -> np.ndarray:
    """The fine a-grid of the inversion: log-spaced, 1/256 .. 1/4, both ends included."""
    return np.geomspace(A_MIN, A_MAX, n_a)


def _sequence(order: str | Sequence[int]) -> tuple[int, ...]:
    if isinstance(order, str):
        if order not in SEQUENCES:
            raise ValueError(f"unknown update order {order!r}; expected one of {sorted(SEQUENCES)}")
        return SEQUENCES[order]
    seq = tuple(int(i) for i in order)
    if not seq or any(i < 0 or i >= K for i in seq):
        raise ValueError(f"bad update sequence {order!r}")
    return seq


def _initial_tau(seq: tuple[int, ...]) -> np.ndarray:
    """τ_j as if the buffers were written in the K frames before t = 0."""
    tau = np.full(K, -K - 1)
    for t in range(-K, 0):
        tau[seq[t % len(seq)]] = t
    return tau


def _periodic_lags(seq: tuple[int, ...]) -> np.ndarray:
    """lags[f, j] = t − τ_j at frame f of the period, once the sequence is periodic."""
    n = len(seq)
    if set(seq) != set(range(K)):
        raise ValueError("method='solve' needs a sequence that updates every buffer")
    lags = np.zeros((n, K), dtype=np.int64)
    for f in range(n):
        for j in range(K):
            lag = 1
            while seq[(f - lag) % n] != j:
                lag += 1
            lags[f, j] = lag
    return lags


def _taps(vx: np.ndarray, vy: np.ndarray, i: int, lags: Sequence[int]) -> tuple[np.ndarray, ...]:
    """Normalized tent weights for an update of buffer i (eq. 13, 14, 16, 17).

    Returns w (K,)+s, s1 (K,2)+s = Σ_Δ w δ, s2 (K,2)+s = Σ_Δ w δ², all divided by W,
    and ok (s) = W > 0; s is the broadcast shape of vx, vy. The 4-tap sums of eq. 16 are
    computed per axis and multiplied, since Λ_r is a product of two 1D tents.
    """
    v = (vx, vy)
    w, s1, s2 = [], [], []
    for j in range(K):
        t0, t1, t2 = [], [], []
        for ax in range(2):
            u = PHI[i, ax] - PHI[j, ax] - v[ax] * lags[j]
            q = np.floor(u)
            a0 = a1 = a2 = 0.0
            for dlt in (0.0, 1.0):
                d = (q + dlt) - u  # δ: texel center relative to the target
                tent = np.clip(1.0 - np.abs(d) / TENT_RADIUS, 0.0, 1.0)
                a0 = a0 + tent
                a1 = a1 + tent * d
                a2 = a2 + tent * d * d
            t0.append(a0)
            t1.append(a1)
            t2.append(a2)
        w.append(t0[0] * t0[1])
        s1.append(np.stack(np.broadcast_arrays(t1[0] * t0[1], t0[0] * t1[1])))
        s2.append(np.stack(np.broadcast_arrays(t2[0] * t0[1], t0[0] * t2[1])))
    w_arr = np.stack(np.broadcast_arrays(*w))
    total = w_arr.sum(axis=0)
    ok = total > 0.0
    norm = np.where(ok, total, 1.0)
    return w_arr / norm, np.stack(s1) / norm, np.stack(s2) / norm, ok


def _update(mu: np.ndarray, m2: np.ndarray, i: int, taps: tuple[np.ndarray, ...],
            alpha_b: np.ndarray, sg2: float) -> None:
    """One frame: rewrite buffer i from the old state of all buffers (eq. 12, 16), in place."""
    w, s1, s2, ok = taps
    acc_mu = 0.0
    acc_m2 = 0.0
    for j in range(K):
        acc_mu = acc_mu + w[j] * mu[j] + s1[j]
        acc_m2 = acc_m2 + w[j] * m2[j] + 2.0 * mu[j] * s1[j] + s2[j]
    keep = 1.0 - alpha_b
    new_mu = np.where(ok, keep * acc_mu, 0.0)
    new_m2 = np.where(ok, alpha_b * sg2 + keep * acc_m2, sg2)
    mu[i] = new_mu
    m2[i] = new_m2


def _prepare(vx, vy, a) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[int, ...]]:
    vx = np.asarray(vx, dtype=np.float64)
    vy = np.asarray(vy, dtype=np.float64)
    a = np.asarray(a, dtype=np.float64)
    shape = np.broadcast_shapes(vx.shape, vy.shape, a.shape)
    n = len(shape)
    vx = vx.reshape((1,) * (n - vx.ndim) + vx.shape)
    vy = vy.reshape((1,) * (n - vy.ndim) + vy.shape)
    alpha_b = np.minimum(1.0, K * a)
    alpha_b = alpha_b.reshape((1,) * (n - alpha_b.ndim) + alpha_b.shape)
    return vx, vy, alpha_b, shape


def _average_period(mu: np.ndarray, m2: np.ndarray, frames, alpha_b, sg2: float):
    """Run one period from the state, averaging m2 and |μ| after every frame."""
    m2_sum = 0.0
    drift_sum = 0.0
    for i, taps in frames:
        _update(mu, m2, i, taps, alpha_b, sg2)
        m2_sum = m2_sum + m2.sum(axis=(0, 1))
        drift_sum = drift_sum + np.hypot(mu[:, 0], mu[:, 1]).sum(axis=0)
    n = len(frames)
    return m2_sum / (n * K * 2), drift_sum / (n * K)


def steady_state(vx, vy, a, order: str | Sequence[int] = "irregular", method: str = "solve",
                 sigma_jitter: float = SIGMA_JITTER, tol: float = 1e-12,
                 max_periods: int = 100_000) -> tuple[np.ndarray, ...]:
    """Converged moments under constant panning; vx, vy, a broadcast to a grid shape S.

    Returns (M, drift, mu, m2): M and drift of shape S (period/axis/buffer averages, see the
    module docstring), and the per-buffer state mu, m2 of shape (K, 2)+S at the start of a
    period (before frame 0 updates buffer seq[0]).
    """
    seq = _sequence(order)
    vx, vy, alpha_b, shape = _prepare(vx, vy, a)
    sg2 = float(sigma_jitter) ** 2
    if method == "solve":
        lags = _periodic_lags(seq)
        # A leading batch axis: the zero state and the 2K unit states (per axis at once).
        vxb, vyb, ab = vx[None], vy[None], alpha_b[None]
        frames = [(seq[f], _taps(vxb, vyb, seq[f], lags[f])) for f in range(len(seq))]
        nb = 1 + 2 * K
        mu = np.zeros((K, 2, nb) + shape)
        m2 = np.zeros((K, 2, nb) + shape)
        for k in range(K):
            mu[k, :, 1 + k] = 1.0
            m2[k, :, 1 + K + k] = 1.0
        for i, taps in frames:
            _update(mu, m2, i, taps, ab, sg2)
        out = np.concatenate([mu, m2], axis=0)  # (2K rows, 2 axes, nb)+S
        c = out[:, :, 0]
        p = out[:, :, 1:] - c[:, :, None]  # period map s -> P s + c, per axis
        p = np.moveaxis(p, (0, 2), (-2, -1))  # (2,)+S+(2K, 2K)
        rhs = np.moveaxis(c, 0, -1)[..., None]
        x = np.linalg.solve(np.eye(2 * K) - p, rhs)[..., 0]
        x = np.moveaxis(x, -1, 0)  # (2K, 2)+S
        mu0 = np.ascontiguousarray(x[:K])
        m20 = np.ascontiguousarray(x[K:])
        mu_run = mu0[:, :, None].copy()
        m2_run = m20[:, :, None].copy()
        m_avg, drift = _average_period(mu_run, m2_run, frames, ab, sg2)
        return m_avg[0], drift[0], mu0, m20
    if method == "iterate":
        n = len(seq)
        mu = np.zeros((K, 2) + shape)
        m2 = np.full((K, 2) + shape, sg2)
        tau = _initial_tau(seq)
        t = 0

        def period(record: bool):
            nonlocal t
            frames = []
            for _ in range(n):
                i = seq[t % n]
                taps = _taps(vx, vy, i, t - tau)
                if record:
                    frames.append((i, taps))
                else:
                    _update(mu, m2, i, taps, alpha_b, sg2)
                tau[i] = t
                t += 1
            return frames

        for _ in range(max_periods):
            old_mu, old_m2 = mu.copy(), m2.copy()
            period(record=False)
            change = max(np.abs(mu - old_mu).max(), np.abs(m2 - old_m2).max())
            if change < tol:
                break
        else:
            raise RuntimeError(f"moments did not converge in {max_periods} periods")
        mu0, m20 = mu.copy(), m2.copy()
        m_avg, drift = _average_period(mu, m2, period(record=True), alpha_b, sg2)
        return m_avg, drift, mu0, m20
    raise ValueError(f"unknown method {method!r}; expected 'solve' or 'iterate'")


def simulate_moments(vx, vy, a, order: str | Sequence[int] = "irregular",
                     method: str = "solve") -> tuple[np.ndarray, np.ndarray]:
    """M(v, a) = period/axis/buffer mean of σ² + μ², and the mean |μ| (drift); broadcast shape."""
    m_avg, drift, _, _ = steady_state(vx, vy, a, order=order, method=method)
    return m_avg, drift


def simulate_bilinear_moments(vx, vy, alpha, sigma_jitter: float = 0.0, tol: float = 1e-15,
                              max_iter: int = 1_000_000) -> tuple[np.ndarray, np.ndarray]:
    """Classic single-buffer bilinear reprojection with a constant α (eq. 4, 35–36), in 2D.

    Iterates the moments of the sample distribution at a pixel to convergence; returns
    (σ², μ): σ² averaged over x and y (eq. 10), μ of shape (2,)+S. The closed form is eq. 11
    with σ_G replaced by the jitter: σ_j² + (1−α)/α · (v_x(1−v_x) + v_y(1−v_y))/2.
    """
    vx = np.asarray(vx, dtype=np.float64)
    vy = np.asarray(vy, dtype=np.float64)
    alpha = np.asarray(alpha, dtype=np.float64)
    shape = np.broadcast_shapes(vx.shape, vy.shape, alpha.shape)
    sg2 = float(sigma_jitter) ** 2
    # Per axis: the pixel center reprojects to u = −v (texel coords); bilinear taps q, q+1.
    s1, s2 = [], []
    for v in (vx, vy):
        u = np.broadcast_to(-v, shape)
        q = np.floor(u)
        f = u - q
        d0, d1 = q - u, q + 1.0 - u  # δ of each tap relative to the pixel center
        s1.append((1.0 - f) * d0 + f * d1)  # Σ w δ (eq. 36: ab + cd)
        s2.append((1.0 - f) * d0 ** 2 + f * d1 ** 2)  # Σ w δ² (ab² + cd²)
    s1_arr, s2_arr = np.stack(s1), np.stack(s2)
    mu = np.zeros((2,) + shape)
    m2 = np.full((2,) + shape, sg2)
    for _ in range(max_iter):
        # The weights of the 4 taps are products of the 1D ones and sum to 1 (eq. 35).
        new_mu = (1.0 - alpha) * (mu + s1_arr)
        new_m2 = alpha * sg2 + (1.0 - alpha) * (m2 + 2.0 * mu * s1_arr + s2_arr)
        change = max(np.abs(new_mu - mu).max(), np.abs(new_m2 - m2).max())
        mu, m2 = new_mu, new_m2
        if change < tol:
            break
    else:
        raise RuntimeError("bilinear moments did not converge")
    sigma2 = 0.5 * ((m2[0] - mu[0] ** 2) + (m2[1] - mu[1] ** 2))
    return sigma2, mu


def invert(m_avg: np.ndarray, a: np.ndarray, tau_b: np.ndarray) -> np.ndarray:
    """α_τb: smallest a with M(v, a) <= τ_b. m_avg (n_a, ...) on the increasing grid a.

    Returns (n_tau, ...). Between the first grid point with M <= τ_b and the one before it,
    log a is interpolated linearly in M; no such point gives A_MAX.
    """
    m_avg = np.asarray(m_avg, dtype=np.float64)
    la = np.log(np.asarray(a, dtype=np.float64))
    tau_b = np.asarray(tau_b, dtype=np.float64)
    out = np.empty((len(tau_b),) + m_avg.shape[1:])
    for n, tau in enumerate(tau_b):
        below = m_avg <= tau + MOMENT_TOL
        found = below.any(axis=0)
        j = np.argmax(below, axis=0)  # first grid point with M <= τ_b
        jm = np.maximum(j - 1, 0)
        m_hi = np.take_along_axis(m_avg, jm[None], axis=0)[0]
        m_lo = np.take_along_axis(m_avg, j[None], axis=0)[0]
        frac = np.where(j > 0, (m_hi - tau) / np.where(j > 0, m_hi - m_lo, 1.0), 0.0)
        frac = np.clip(frac, 0.0, 1.0)  # m_lo may exceed τ_b by up to MOMENT_TOL
        log_a = la[jm] + frac * (la[j] - la[jm])
        out[n] = np.where(found, np.exp(log_a), A_MAX)
    return out


def choose_tau_axis(m_avg: np.ndarray, n_tau: int, sigma_jitter: float = SIGMA_JITTER,
                    tau_max: float = TAU_MAX) -> np.ndarray:
    """The τ_b axis: linear from the smallest moment reached (σ_g²) to tau_max."""
    lo = float(sigma_jitter) ** 2
    if float(np.min(m_avg)) < lo - MOMENT_TOL:  # not observed; kept so the axis covers M
        lo = float(np.min(m_avg))
    return np.linspace(lo, tau_max, n_tau)


@dataclass
class AlphaTable:
    """The stored table: alpha[i_tau, i_vy, i_vx] on uniform axes tau_b, vy, vx."""

    alpha: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    tau_b: np.ndarray
    sigma_jitter: float = SIGMA_JITTER
    order: str = "irregular"
    n_a: int = N_A
    a_min: float = A_MIN
    a_max: float = A_MAX

    def __post_init__(self) -> None:
        self.alpha = np.asarray(self.alpha)
        self.vx = np.asarray(self.vx, dtype=np.float64)
        self.vy = np.asarray(self.vy, dtype=np.float64)
        self.tau_b = np.asarray(self.tau_b, dtype=np.float64)
        want = (len(self.tau_b), len(self.vy), len(self.vx))
        if self.alpha.shape != want:
            raise ValueError(f"alpha has shape {self.alpha.shape}, axes give {want}")
        for name in ("vx", "vy", "tau_b"):
            ax = getattr(self, name)
            if len(ax) < 2 or not np.allclose(np.diff(ax), (ax[-1] - ax[0]) / (len(ax) - 1)):
                raise ValueError(f"axis {name} must be uniform with at least 2 samples")

    def save(self, path: str | os.PathLike) -> None:
        """Write the .npz atomically (temp file in the same folder, then os.replace)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        # A unique name in the same folder, opened normally (so the umask applies).
        tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
        try:
            with open(tmp, "wb") as f:
                np.savez_compressed(
                    f, alpha=self.alpha.astype(np.float32), vx=self.vx, vy=self.vy,
                    tau_b=self.tau_b, sigma_jitter=np.float64(self.sigma_jitter),
                    order=np.str_(self.order),
                    sequence=np.asarray(SEQUENCES[self.order], dtype=np.int32),
                    n_a=np.int32(self.n_a), a_min=np.float64(self.a_min),
                    a_max=np.float64(self.a_max), k=np.int32(K))
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise

    def lookup(self, vx, vy, tau_b) -> np.ndarray:
        """Trilinear α_τb(v, τ_b), vectorized; v taken modulo 1, every coordinate clamped.

        Per axis with n samples from x0 to x1: g = clamp((x − x0)/(x1 − x0)·(n−1), 0, n−1),
        i0 = min(floor(g), n−2), f = g − i0; then the 8 corners are blended with the
        weights (1−f) and f per axis. The OpenCL kernel does the same on the same array.
        """
        vx, vy, tau_b = np.broadcast_arrays(np.asarray(vx, dtype=np.float64),
                                            np.asarray(vy, dtype=np.float64),
                                            np.asarray(tau_b, dtype=np.float64))

        def coord(x: np.ndarray, ax: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            n = len(ax)
            g = np.clip((x - ax[0]) / (ax[-1] - ax[0]) * (n - 1), 0.0, n - 1)
            i0 = np.minimum(np.floor(g).astype(np.intp), n - 2)
            return i0, g - i0

        ix, fx = coord(np.mod(vx, 1.0), self.vx)
        iy, fy = coord(np.mod(vy, 1.0), self.vy)
        it, ft = coord(tau_b, self.tau_b)
        t = self.alpha.astype(np.float64)
        out = 0.0
        for dt, wt in ((0, 1.0 - ft), (1, ft)):
            for dy, wy in ((0, 1.0 - fy), (1, fy)):
                for dx, wx in ((0, 1.0 - fx), (1, fx)):
                    out = out + wt * wy * wx * t[it + dt, iy + dy, ix + dx]
        return np.asarray(out)


def load(path: str | os.PathLike | None = None) -> AlphaTable:
    """Read a table written by AlphaTable.save (default: the packaged one)."""
    path = DEFAULT_PATH if path is None else Path(path)
    with np.load(path, allow_pickle=False) as z:
        return AlphaTable(alpha=z["alpha"], vx=z["vx"], vy=z["vy"], tau_b=z["tau_b"],
                          sigma_jitter=float(z["sigma_jitter"]), order=str(z["order"]),
                          n_a=int(z["n_a"]), a_min=float(z["a_min"]), a_max=float(z["a_max"]))


def moment_grid(vx: np.ndarray, vy: np.ndarray, a: np.ndarray, order: str = "irregular",
                chunk: int = 8, progress: Callable[[str], None] | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    """M and drift on the grid (n_a, n_vy, n_vx), in chunks of the a-grid."""
    vx = np.asarray(vx, dtype=np.float64)
    vy = np.asarray(vy, dtype=np.float64)
    a = np.asarray(a, dtype=np.float64)
    m_avg = np.empty((len(a), len(vy), len(vx)))
    drift = np.empty_like(m_avg)
    start = time.perf_counter()
    for lo in range(0, len(a), chunk):
        hi = min(lo + chunk, len(a))
        m_avg[lo:hi], drift[lo:hi] = simulate_moments(vx[None, None, :], vy[None, :, None],
                                                      a[lo:hi, None, None], order=order)
        if progress is not None:
            progress(f"  moments: a {hi}/{len(a)}  ({time.perf_counter() - start:.1f} s)")
    return m_avg, drift


def build_alpha(vx, vy, tau_b, order: str = "irregular", n_a: int = N_A,
                progress: Callable[[str], None] | None = None) -> np.ndarray:
    """alpha (n_tau, n_vy, n_vx) float32 on any given axes (the tests use stored-axis subsets)."""
    a = a_grid(n_a)
    m_avg, _ = moment_grid(vx, vy, a, order=order, progress=progress)
    return invert(m_avg, a, tau_b).astype(np.float32)


def generate(n_v: int = 64, n_tau: int = 64, order: str = "irregular", n_a: int = N_A,
             progress: Callable[[str], None] | None = None) -> AlphaTable:
    """Simulate M on the full grid, choose the τ_b axis from it, invert."""
    _sequence(order)
    v = np.linspace(0.0, 1.0, n_v)
    a = a_grid(n_a)
    m_avg, _ = moment_grid(v, v, a, order=order, progress=progress)
    tau_b = choose_tau_axis(m_avg, n_tau)
    alpha = invert(m_avg, a, tau_b).astype(np.float32)
    return AlphaTable(alpha=alpha, vx=v, vy=v.copy(), tau_b=tau_b, order=order, n_a=n_a)


def precompute(out_path: str | os.PathLike | None = None, n_v: int = 64, n_tau: int = 64,
               order: str = "irregular", progress: Callable[[str], None] | None = print
               ) -> AlphaTable:
    """Generate the table and write it (default: the packaged file), printing progress."""
    out = DEFAULT_PATH if out_path is None else Path(out_path)
    start = time.perf_counter()
    if progress is not None:
        progress(f"α_τb table: v {n_v}x{n_v}, τ_b {n_tau}, a-grid {N_A}, order {order}")
    table = generate(n_v=n_v, n_tau=n_tau, order=order, progress=progress)
    table.save(out)
    if progress is not None:
        progress(f"τ_b axis {table.tau_b[0]:.6f} .. {table.tau_b[-1]:.6f}; wrote {out} "
                 f"({out.stat().st_size / 1024:.0f} KiB) in {time.perf_counter() - start:.1f} s")
    return table


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="workbench precompute-alpha",
                                     description="Generate the α_τb table (§5.2).")
    parser.add_argument("--out", default=None, help=f"output .npz (default {DEFAULT_PATH})")
    parser.add_argument("--n-v", type=int, default=64)
    parser.add_argument("--n-tau", type=int, default=64)
    parser.add_argument("--order", choices=sorted(SEQUENCES), default="irregular")
    args = parser.parse_args(argv)
    precompute(args.out, n_v=args.n_v, n_tau=args.n_tau, order=args.order)
    return 0


if __name__ == "__main__":
    sys.exit(main())
