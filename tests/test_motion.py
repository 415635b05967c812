"""Tests of humim.motion: second-order model moments, limits, density, and use inside the filter."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from humim.exceptions import InvalidParameter, ShapeError
from humim.filter import FilterOptions, ParticleFilter, Particles
from humim.motion import SecondOrderMotion, SecondOrderProposal

#: Exact identities (linear extrapolation with zero noise) in float64.
EXACT = 1e-12
#: Moment checks: a sample mean of n draws has SE sigma / sqrt(n); a sample variance sigma^2 sqrt(2 / n);
#: a sample covariance of independent dimensions sigma_i sigma_j / sqrt(n). Allow 5 SE (two-sided
#: p ~ 6e-7 per entry) so a correct model does not fail, while a wrong sigma (e.g. 2 % off) does.
N_SAMPLES = 200_000
N_SE = 5.0


def test_zero_noise_is_linear_extrapolation():
    rng = np.random.default_rng(0)
    s1, s2 = rng.normal(size=(7, 4)), rng.normal(size=(7, 4))
    m = SecondOrderMotion(np.zeros(4))
    np.testing.assert_allclose(m.sample(rng, s1, s2), 2 * s1 - s2, rtol=0, atol=EXACT)
    md = SecondOrderMotion(0.0, damping=0.3)
    np.testing.assert_allclose(md.sample(rng, s1, s2), s1 + 0.3 * (s1 - s2), rtol=0, atol=EXACT)
    # constant velocity is reproduced over many steps: s_t = s_0 + t v
    v = rng.normal(size=(7, 4))
    a, b = s1 + v, s1
    for t in range(2, 20):
        a, b = m.sample(rng, a, b), a
        np.testing.assert_allclose(a, s1 + t * v, rtol=0, atol=1e-10)
    assert SecondOrderMotion(0.0, damping=0.0).sample(rng, s1, s2) == pytest.approx(s1)


@pytest.mark.parametrize("damping", [1.0, 0.6])
def test_sample_moments_match_closed_form(damping):
    rng = np.random.default_rng(1)
    sigma = np.array([0.01, 0.2, 1.5])
    s1, s2 = np.array([0.3, -1.0, 2.0]), np.array([0.1, -0.5, 2.5])
    m = SecondOrderMotion(sigma, damping=damping)
    x = m.sample(rng, np.tile(s1, (N_SAMPLES, 1)), s2)
    mean = s1 + damping * (s1 - s2)
    np.testing.assert_array_less(np.abs(x.mean(0) - mean), N_SE * sigma / math.sqrt(N_SAMPLES))
    C = np.cov(x.T)
    se = np.outer(sigma, sigma) / math.sqrt(N_SAMPLES)
    se[np.diag_indices(3)] = sigma**2 * math.sqrt(2 / N_SAMPLES)
    np.testing.assert_array_less(np.abs(C - np.diag(sigma**2)), N_SE * se)


def test_logpdf_is_the_unclamped_gaussian():
    rng = np.random.default_rng(2)
    sigma = np.array([0.1, 0.5, 2.0])
    m = SecondOrderMotion(sigma, damping=0.9, lower=-10, upper=10)
    s1, s2 = rng.normal(size=(6, 3)), rng.normal(size=(6, 3))
    s = rng.normal(size=(6, 3))
    mean = s1 + 0.9 * (s1 - s2)
    ref = [multivariate_normal(mean[i], np.diag(sigma**2)).logpdf(s[i]) for i in range(6)]
    np.testing.assert_allclose(m.logpdf(s, s1, s2), ref, rtol=1e-12)
    # a zero-noise dimension is a point mass: 0 contribution on it, -inf off it
    m0 = SecondOrderMotion([0.0, 1.0])
    s1, s2 = np.array([[1.0, 0.0]]), np.array([[0.0, 0.0]])
    on = m0.logpdf(np.array([[2.0, 0.3]]), s1, s2)
    assert on[0] == pytest.approx(multivariate_normal(0.0, 1.0).logpdf(0.3), rel=1e-12)
    assert m0.logpdf(np.array([[2.1, 0.3]]), s1, s2)[0] == -np.inf


def test_clamping_keeps_within_limits_and_stops_at_limit():
    rng = np.random.default_rng(3)
    lo, hi = np.array([-1.0, 0.0, -0.5]), np.array([1.0, 2.0, 0.5])
    m = SecondOrderMotion([0.3, 0.5, 1.0], lower=lo, upper=hi)
    s1 = rng.uniform(lo, hi, size=(5000, 3))
    s2 = rng.uniform(lo, hi, size=(5000, 3))
    x = m.sample(rng, s1, s2)
    assert np.all(x >= lo) and np.all(x <= hi) and np.all(m.within_limits(x))
    assert np.any(x == hi) and np.any(x == lo)  # the limits are actually reached (and held exactly)
    # noise-free: a joint moving outwards stops at the limit, and its velocity is then zero
    m0 = SecondOrderMotion(0.0, lower=-1.0, upper=1.0)
    a, b = np.array([[0.9]]), np.array([[0.6]])
    traj = []
    for _ in range(4):
        a, b = m0.sample(rng, a, b), a
        traj.append(float(a[0, 0]))
    assert traj == [1.0, 1.0, 1.0, 1.0]
    # previous states outside the box are clamped before extrapolating (velocity of the clamped path)
    np.testing.assert_allclose(m0.mean(np.array([[3.0]]), np.array([[0.5]])), [[1.5]], atol=EXACT)
    # one-sided box and no box
    one = SecondOrderMotion([1.0, 1.0], lower=[0.0, -np.inf])
    assert np.all(one.sample(rng, np.zeros((1000, 2)), np.zeros((1000, 2)))[:, 0] >= 0)
    assert not SecondOrderMotion(1.0).has_limits


def test_validation():
    with pytest.raises(InvalidParameter, match="sigma must be >= 0"):
        SecondOrderMotion([0.1, -0.1])
    with pytest.raises(InvalidParameter, match="damping"):
        SecondOrderMotion(0.1, damping=1.5)
    with pytest.raises(InvalidParameter, match=r"lower > upper in dimension\(s\) \[1\]"):
        SecondOrderMotion([0.1, 0.1], lower=[0, 2], upper=[1, 1])
    with pytest.raises(ShapeError, match="different sizes"):
        SecondOrderMotion([0.1, 0.1], lower=[0, 0, 0])
    with pytest.raises(InvalidParameter, match="finite"):
        SecondOrderMotion([0.1, np.nan])
    m = SecondOrderMotion([0.1, 0.1])
    with pytest.raises(ShapeError, match="dimension 3, the model has 2"):
        m.sample(np.random.default_rng(0), np.zeros((4, 3)), np.zeros((4, 3)))
    with pytest.raises(ShapeError, match=r"\(N, d\)"):
        m.sample(np.random.default_rng(0), np.zeros(2), np.zeros(2))
    with pytest.raises(InvalidParameter, match="no aux array 'prev'.*initial_aux"):
        SecondOrderProposal(m).sample(np.random.default_rng(0), Particles(np.zeros((3, 2))))


def test_proposal_keeps_previous_state_and_other_aux():
    rng = np.random.default_rng(4)
    prop = SecondOrderProposal(SecondOrderMotion(0.0, lower=-1, upper=1))
    s1 = np.array([[0.5], [0.9]])
    p = Particles(s1, {**prop.initial_aux(np.array([[0.4], [0.2]])), "q": np.array([[7.0], [8.0]])})
    out = prop.sample(rng, p)
    np.testing.assert_allclose(out.state, [[0.6], [1.0]], atol=EXACT)
    np.testing.assert_array_equal(out.aux["prev"], s1)
    np.testing.assert_array_equal(out.aux["q"], [[7.0], [8.0]])


# -------------------------------------------------------------- second-order PF vs exact Kalman
def kalman_second_order(sigma, damping, Robs, m0, P0, ys):
    """Kalman filter on z = [s_t, s_{t-1}]: means (T, 2d) and covariance diagonals (T, 2d)."""
    d = len(sigma)
    eye = np.eye(d)
    F = np.block([[(1 + damping) * eye, -damping * eye], [eye, np.zeros((d, d))]])
    Q = np.zeros((2 * d, 2 * d))
    Q[:d, :d] = np.diag(np.asarray(sigma) ** 2)
    H = np.hstack([eye, np.zeros((d, d))])
    m = np.concatenate([m0, m0])
    P = np.block([[P0, P0], [P0, P0]])  # s_{-1} = s_0: zero initial velocity
    means, variances = [], []
    for y in ys:
        m, P = F @ m, F @ P @ F.T + Q
        S = H @ P @ H.T + Robs
        K = P @ H.T @ np.linalg.inv(S)
        m, P = m + K @ (y - H @ m), (np.eye(2 * d) - K @ H) @ P
        means.append(m)
        variances.append(np.diag(P))
    return np.array(means), np.array(variances)


class GaussianObs:
    def __init__(self, Robs):
        self.Rinv = np.linalg.inv(Robs)

    def log_likelihood(self, y, particles):
        r = y - particles.state
        return -0.5 * np.einsum("ni,ij,nj->n", r, self.Rinv, r)


class ShuffledPrev(SecondOrderProposal):
    """A broken proposal: the previous states are detached from their particles."""

    def sample(self, rng, particles):
        prev = particles.aux["prev"][rng.permutation(len(particles))]
        return super().sample(rng, particles.with_state(particles.state, prev=prev))


#: Monte Carlo error by replication: R independent filters (own seeds) on the same data. The mean of
#: their estimates minus the Kalman value, over its standard error sd_R / sqrt(R), is ~ Student t with
#: R - 1 dof (the PF bias is O(1/N), far below the O(1/sqrt(N)) spread). Replication is needed here:
#: with s_{t-1} hidden in aux, resampled particles share their past, so P / ESS underestimates the
#: Monte Carlo variance of this model 4-12x. Calibrated on 20 data seeds x 100 (step, coordinate) values
#: for damping 1 and 0.7: RMS z <= 1.6, max |z| <= 5.3; a detached aux gives RMS z of 7-9.
N_PF = 1000
N_REPS = 16
Z_RMS_MAX = 2.0
Z_STEP_MAX = 8.0


def pf_vs_kalman_z(proposal_cls, damping, seed=0, n=N_PF, T=25, R=N_REPS):
    """z (T, 4) of replicated PF estimates of [s_t, s_{t-1}] against the Kalman filter."""
    sigma = np.array([0.3, 0.6])
    Robs = np.diag([0.4, 0.2])
    m0, P0 = np.array([0.0, 1.0]), np.diag([0.5, 0.2])
    rng = np.random.default_rng(100 + seed)
    s_prev = s = rng.multivariate_normal(m0, P0)
    ys = []
    for _ in range(T):
        s, s_prev = s + damping * (s - s_prev) + sigma * rng.standard_normal(2), s
        ys.append(s + rng.multivariate_normal(np.zeros(2), Robs))
    km, _ = kalman_second_order(sigma, damping, Robs, m0, P0, ys)
    runs = []
    for r in range(R):
        prop = proposal_cls(SecondOrderMotion(sigma, damping=damping))
        pf = ParticleFilter(prop, GaussianObs(Robs), n_particles=n, options=FilterOptions(),
                            rng=1000 * seed + r)
        x0 = np.random.default_rng(1000 * seed + r + 1).multivariate_normal(m0, P0, n)
        pf.initialize(x0, aux=prop.initial_aux(x0))
        est = []
        for y in ys:
            pf.predict()
            pf.weigh(y)
            est.append(np.concatenate([pf.weighted_mean(pf.state), pf.weighted_mean(pf.aux["prev"])]))
            pf.resample_if_needed()
        runs.append(est)
    runs = np.array(runs)  # (R, T, 4)
    return (runs.mean(0) - km) / (runs.std(0, ddof=1) / math.sqrt(R))


@pytest.mark.parametrize("damping", [1.0, 0.7])
def test_second_order_pf_matches_kalman(damping):
    """Bootstrap PF with SecondOrderProposal (s_{t-1} carried as aux) against the exact Kalman filter
    on the augmented state [s_t, s_{t-1}]; the mean of aux 'prev' must match the Kalman s_{t-1}."""
    z = pf_vs_kalman_z(SecondOrderProposal, damping)
    assert np.all(np.isfinite(z))
    assert np.sqrt(np.mean(z**2)) < Z_RMS_MAX
    assert np.abs(z).max() < Z_STEP_MAX


def test_second_order_pf_detects_detached_aux():
    """The comparison has power: if 'prev' does not follow its particle the filter is rejected."""
    z = pf_vs_kalman_z(ShuffledPrev, 1.0)
    assert np.sqrt(np.mean(z**2)) > 2 * Z_RMS_MAX
