"""Tests of the α_τb table (§5.2, appendix "Beyond linear resampling") and its generator."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.engine import alpha_table as at

SG2 = at.SIGMA_JITTER ** 2


@pytest.fixture(scope="module")
def stored() -> at.AlphaTable:
    return at.load()


def test_update_sequences() -> None:
    assert len(at.IRREGULAR) == at.PERIOD == 32
    # Every block of 4 frames of the irregular sequence updates each buffer once (§5.2).
    for b in range(0, 32, 4):
        assert sorted(at.IRREGULAR[b:b + 4]) == [0, 1, 2, 3]
    assert at.IRREGULAR[4:8] == (0, 2, 1, 3) and at.IRREGULAR[-4:] == (3, 1, 2, 0)
    for t in range(-40, 100):
        assert at.update_index(t, "irregular") == at.IRREGULAR[t % 32]
        assert at.update_index(t, "round_robin") == t % 4
    with pytest.raises(ValueError):
        at.update_index(0, "random")


def test_stored_file_layout(stored: at.AlphaTable) -> None:
    assert stored.alpha.shape == (64, 64, 64)
    assert stored.alpha.dtype == np.float32
    np.testing.assert_array_equal(stored.vx, np.linspace(0.0, 1.0, 64))
    np.testing.assert_array_equal(stored.vy, np.linspace(0.0, 1.0, 64))
    assert stored.tau_b[0] == pytest.approx(SG2, abs=1e-12)
    assert stored.tau_b[-1] == pytest.approx(at.TAU_MAX)
    np.testing.assert_allclose(np.diff(stored.tau_b), (at.TAU_MAX - SG2) / 63, rtol=1e-9)
    assert stored.sigma_jitter == at.SIGMA_JITTER and stored.order == "irregular"
    assert stored.n_a == at.N_A
    assert stored.alpha.min() >= np.float32(at.A_MIN) and stored.alpha.max() <= np.float32(at.A_MAX)
    with np.load(at.DEFAULT_PATH) as z:
        assert tuple(z["sequence"]) == at.IRREGULAR
    assert at.DEFAULT_PATH.stat().st_size < 1_100_000


def test_generator_reproduces_stored_table(stored: at.AlphaTable) -> None:
    iv = np.array([0, 5, 21, 37, 63])
    it = np.array([0, 1, 16, 42, 63])
    small = at.build_alpha(stored.vx[iv], stored.vy[iv], stored.tau_b[it])
    want = stored.alpha[np.ix_(it, iv, iv)]
    np.testing.assert_allclose(small, want, rtol=2e-6, atol=0)
    # Not a trivial table: it spans the whole range at these points.
    assert want.min() == np.float32(at.A_MIN) and want.max() == np.float32(at.A_MAX)


def test_alpha_non_increasing_in_tau(stored: at.AlphaTable) -> None:
    d = np.diff(stored.alpha.astype(np.float64), axis=0)
    assert d.max() <= 0.0
    assert (d < -1e-4).mean() > 0.5  # and it does decrease over most of the table


def test_quarter_below_smallest_moment(stored: at.AlphaTable) -> None:
    v = np.array([0.0, 0.1, 0.3, 0.55, 0.9])
    a = at.a_grid(32)
    m_avg, _ = at.simulate_moments(v[None, None, :], v[None, :, None], a[:, None, None])
    # The smallest moment is σ_g²: reached at a = 1/4 for every v, never undercut.
    np.testing.assert_allclose(m_avg[-1], SG2, rtol=1e-12)
    assert m_avg.min() >= SG2 - 1e-12
    alpha = at.invert(m_avg, a, np.array([0.5 * SG2, SG2 - 1e-6]))
    assert np.all(alpha == at.A_MAX)
    # Stored row 0 (τ_b = σ_g²): 1/4 except with no motion (the corners of the v square).
    corners = np.zeros((64, 64), dtype=bool)
    corners[np.ix_([0, 63], [0, 63])] = True
    assert np.all(stored.alpha[0][~corners] == np.float32(at.A_MAX))
    assert np.all(stored.alpha[0][corners] == np.float32(at.A_MIN))
    assert stored.lookup(0.3, 0.6, 0.01) == pytest.approx(at.A_MAX)


def test_static_scene_has_no_blur() -> None:
    # §5.1: "no blur is introduced and the running estimate converges exactly".
    a = at.a_grid(16)
    for vx, vy in ((0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)):
        m_avg, drift, mu, m2 = at.steady_state(vx, vy, a)
        np.testing.assert_allclose(m_avg, SG2, rtol=1e-12)
        np.testing.assert_allclose(m2, SG2, rtol=1e-12)
        assert np.abs(mu).max() < 1e-12 and np.abs(drift).max() < 1e-12
    m_it, d_it = at.simulate_moments(0.0, 0.0, at.A_MIN, method="iterate")
    assert m_it == pytest.approx(SG2, rel=1e-12) and abs(d_it) < 1e-12
    # ... while any motion blurs at the smallest a.
    m_moving, _ = at.simulate_moments(0.1, 0.0, at.A_MIN)
    assert m_moving > 10 * SG2


def test_solve_matches_iteration() -> None:
    v = np.array([0.07, 0.33, 0.61, 0.88])
    a = np.array([1 / 64, 1 / 16, 0.15])
    args = (v[None, None, :], v[None, :, None], a[:, None, None])
    for order in ("irregular", "round_robin"):
        m_s, d_s, mu_s, m2_s = at.steady_state(*args, order=order, method="solve")
        m_i, d_i, mu_i, m2_i = at.steady_state(*args, order=order, method="iterate", tol=1e-13)
        np.testing.assert_allclose(m_s, m_i, rtol=1e-9, atol=1e-11)
        np.testing.assert_allclose(d_s, d_i, rtol=1e-9, atol=1e-11)
        np.testing.assert_allclose(mu_s, mu_i, atol=1e-10)
        np.testing.assert_allclose(m2_s, m2_i, rtol=1e-9, atol=1e-11)
        assert m_s.min() > SG2 * 1.01  # moving: real blur to compare


def test_moment_decreases_with_a() -> None:
    v = np.array([0.04, 0.21, 0.73])
    a = at.a_grid(48)
    m_avg, _ = at.simulate_moments(v[None, None, :], v[None, :, None], a[:, None, None])
    assert np.diff(m_avg, axis=0).max() <= 1e-12
    assert m_avg[0].min() > 2 * m_avg[-1].max()
    # Not everywhere: on the half-pixel line v_y = 1/2 the blur is small and M first rises
    # with a before it falls to σ_g² (documented in the module docstring).
    m_half, _ = at.simulate_moments(0.21, 0.5, a)
    assert m_half[20] - m_half[0] > 1e-4
    assert m_half[-1] == pytest.approx(SG2, rel=1e-12)


def test_invert_takes_first_crossing() -> None:
    a = np.array([1 / 256, 1 / 64, 1 / 16, 1 / 4])
    m_avg = np.array([[5.0, 0.1], [1.0, 0.3], [0.2, 0.05], [0.07, 0.07]])  # column 1 non-monotone
    tau = np.array([0.01, 0.07, 0.2, 0.6, 0.1, 6.0])
    alpha = at.invert(m_avg, a, tau)
    np.testing.assert_allclose(alpha[:, 0], [0.25, 0.25, 1 / 16, np.exp(np.log(1 / 64) + 0.4 / 0.8 * np.log(4)),
                                             np.exp(np.log(1 / 16) + 0.1 / 0.13 * np.log(4)), 1 / 256])
    # Column 1: M(1/256) = 0.1 already meets τ_b >= 0.1, whatever M does at larger a;
    # below that the first crossing from the small-a side is between 1/64 and 1/16.
    np.testing.assert_allclose(alpha[:, 1], [0.25, np.exp(np.log(1 / 64) + 0.23 / 0.25 * np.log(4)),
                                             1 / 256, 1 / 256, 1 / 256, 1 / 256])


def test_two_buffer_round_robin_matches_appendix() -> None:
    # Appendix "Beyond linear resampling": 1D, two subpixel buffers, round-robin, eq. 44–45
    # with a, b, c, d from eq. 48–50. Buffers 0 and 1 share a row (φ_y = −¼) and with v_y = 0
    # the other row gets no weight, so the 2D simulation reduces to that case in x.
    vx = np.array([0.05, 0.13, 0.3, 0.45, 0.62, 0.8, 0.93])
    alpha_b = np.array([0.1, 0.3, 0.6])
    a_rate = alpha_b / at.K
    m_avg, _, mu, m2 = at.steady_state(vx[None, :], 0.0, a_rate[:, None], order=(0, 1),
                                       method="iterate", tol=1e-14)
    v = vx[None, :]
    al = alpha_b[:, None]
    b = np.mod(2 * v + 0.5, 1.0) - 0.5  # eq. 48
    d = np.mod(v, 1.0) - 0.5
    a_bar = np.maximum(0.0, 1 - 2 * np.abs(b))  # eq. 50
    c_bar = np.maximum(0.0, 1 - 2 * np.abs(d))
    a_w = a_bar / (a_bar + c_bar)  # eq. 49
    c_w = c_bar / (a_bar + c_bar)
    den = 1 - (1 - al) * (a_w + c_w)
    mu_x = (a_w * b + c_w * d) * al * (1 - al) / den ** 2  # eq. 44
    m2_x = ((a_w * b ** 2 + c_w * d ** 2) * al * (1 - al) / den ** 2
            + 2 * (a_w * b + c_w * d) ** 2 * al * (1 - al) ** 2 / den ** 3)  # eq. 45
    for k in (0, 1):
        np.testing.assert_allclose(mu[k, 0], mu_x, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(m2[k, 0], m2_x + SG2, rtol=1e-9)  # + jitter variance
        np.testing.assert_allclose(m2[k, 1], SG2, rtol=1e-12)  # no motion in y
    assert np.abs(mu_x).max() > 0.1  # the drift of (ii) is really there


def test_drift_irregular_below_round_robin() -> None:
    # Fig. 6: the irregular sequence breaks the drift coherence of round-robin.
    v = np.linspace(0.0, 1.0, 8)[1:-1]
    a = 1 / 64
    args = (v[None, :], v[:, None], a)
    _, d_irr = at.simulate_moments(*args, order="irregular")
    _, d_rr = at.simulate_moments(*args, order="round_robin")
    assert d_irr.mean() < 0.6 * d_rr.mean()
    assert (d_irr < d_rr).mean() >= 0.7


@pytest.mark.parametrize("sigma_j", [0.0, at.SIGMA_JITTER])
def test_bilinear_reprojection_matches_eq11(sigma_j: float) -> None:
    v = np.array([0.0, 0.1, 0.25, 0.5, 0.8, 0.97])
    alpha = np.array([0.05, 0.1, 0.3, 0.7, 1.0])
    vx, vy, al = v[None, :, None], v[None, None, :], alpha[:, None, None]
    sigma2, mu = at.simulate_bilinear_moments(vx, vy, al, sigma_jitter=sigma_j)
    closed = sigma_j ** 2 + (1 - al) / al * (vx * (1 - vx) + vy * (1 - vy)) / 2  # eq. 11
    assert np.abs(sigma2 - closed).max() < 1e-6
    assert np.abs(mu).max() < 1e-6  # eq. 46
    assert closed.max() > 4.0  # the comparison covers large blur


def test_lookup_trilinear(stored: at.AlphaTable) -> None:
    t = stored
    it, iy, ix = np.array([3, 40, 63]), np.array([0, 17, 50]), np.array([9, 31, 63])
    np.testing.assert_allclose(t.lookup(t.vx[ix], t.vy[iy], t.tau_b[it]),
                               t.alpha[it, iy, ix], rtol=1e-6)
    # Linear between neighbours along each axis, trilinear at a cell center.
    i, j, k = 20, 11, 45
    a = t.alpha.astype(np.float64)
    mid = lambda ax, n: 0.5 * (ax[n] + ax[n + 1])  # noqa: E731
    assert t.lookup(mid(t.vx, k), t.vy[j], t.tau_b[i]) == pytest.approx(0.5 * (a[i, j, k] + a[i, j, k + 1]))
    assert t.lookup(t.vx[k], mid(t.vy, j), t.tau_b[i]) == pytest.approx(0.5 * (a[i, j, k] + a[i, j + 1, k]))
    assert t.lookup(t.vx[k], t.vy[j], mid(t.tau_b, i)) == pytest.approx(0.5 * (a[i, j, k] + a[i + 1, j, k]))
    f = 0.3
    x = (1 - f) * t.vx[k] + f * t.vx[k + 1]
    y = (1 - f) * t.vy[j] + f * t.vy[j + 1]
    z = (1 - f) * t.tau_b[i] + f * t.tau_b[i + 1]
    w = np.array([1 - f, f])
    want = np.einsum("i,j,k,ijk->", w, w, w, a[i:i + 2, j:j + 2, k:k + 2])
    assert t.lookup(x, y, z) == pytest.approx(want, rel=1e-9)
    # v modulo 1, τ_b clamped to the axis.
    vxs = np.array([0.137, 0.52, 0.861])
    np.testing.assert_allclose(t.lookup(vxs + 1.0, vxs - 2.0, 0.3), t.lookup(vxs, vxs, 0.3), rtol=1e-12)
    np.testing.assert_allclose(t.lookup(-0.25, 0.4, 0.3), t.lookup(0.75, 0.4, 0.3), rtol=1e-12)
    np.testing.assert_allclose(t.lookup(0.2, 0.7, 5.0), t.lookup(0.2, 0.7, t.tau_b[-1]), rtol=1e-12)
    np.testing.assert_allclose(t.lookup(0.2, 0.7, -1.0), t.lookup(0.2, 0.7, t.tau_b[0]), rtol=1e-12)
    assert t.lookup(np.zeros((2, 3)), 0.5, 0.3).shape == (2, 3)


def test_save_load_roundtrip(tmp_path, stored: at.AlphaTable) -> None:
    small = at.generate(n_v=5, n_tau=6, n_a=24)
    assert small.alpha.shape == (6, 5, 5)
    assert small.tau_b[0] == pytest.approx(SG2) and small.tau_b[-1] == pytest.approx(at.TAU_MAX)
    out = tmp_path / "sub" / "alpha.npz"
    small.save(out)
    assert [p.name for p in out.parent.iterdir()] == ["alpha.npz"]  # no temp file left
    back = at.load(out)
    np.testing.assert_array_equal(back.alpha, small.alpha)
    np.testing.assert_array_equal(back.tau_b, small.tau_b)
    np.testing.assert_array_equal(back.vx, small.vx)
    assert back.order == "irregular" and back.n_a == 24
    with pytest.raises(ValueError):
        at.AlphaTable(alpha=np.zeros((3, 3, 3)), vx=np.linspace(0, 1, 3), vy=np.linspace(0, 1, 3),
                      tau_b=np.array([0.1, 0.2, 0.4]))
