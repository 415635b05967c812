"""Tests of humim.filter: bootstrap PF against exact Kalman filters, resampling schemes, weights."""

from __future__ import annotations

import math

import numpy as np
import pytest

from humim.exceptions import InvalidParameter, ShapeError
from humim.filter import (
    RESAMPLING_SCHEMES,
    DegenerateWeights,
    FilterOptions,
    FilterStep,
    ParticleFilter,
    Particles,
    ess,
    log_ess,
    normalize_log_weights,
    resample,
    resampling_names,
)

SCHEMES = ("systematic", "multinomial", "residual", "stratified")

# PF vs Kalman: Monte Carlo error by replication. N_REPS independent filters (own seeds) run on the
# same data; z = (mean over replicates - Kalman) / (sd over replicates / sqrt(N_REPS)) is ~ Student t
# with N_REPS - 1 dof, for the filtered means and (weighted) variances at every step (the PF bias is
# O(1/N), ~0.1 of that standard error). The simpler SE sqrt(P / ESS) is too optimistic when the state
# has an unobserved part (the 2-D model below: up to 20 "SE" on some seeds), hence replication.
# Calibration over 40 data seeds of each model (25 steps x d values): means RMS z <= 1.63, max |z| <= 4.8;
# variances (a skewed estimator, heavier t tails) RMS z <= 2.4, max |z| <= 10.9. A filter with a 4x too
# large observation noise gives RMS z ~ 55 on the means.
Z_RMS_MAX = 2.0
Z_STEP_MAX = 8.0
ZVAR_RMS_MAX = 3.0
ZVAR_STEP_MAX = 14.0
N_PF = 2000
N_REPS = 12
T_STEPS = 25


def kalman(F, Q, H, R, m0, P0, ys):
    """Exact Kalman filter: filtered means (T, d) and covariances (T, d, d)."""
    m, P = np.asarray(m0, float), np.asarray(P0, float)
    means, covs = [], []
    for y in ys:
        m, P = F @ m, F @ P @ F.T + Q
        S = H @ P @ H.T + R
        K = P @ H.T @ np.linalg.inv(S)
        m = m + K @ (y - H @ m)
        P = (np.eye(len(m)) - K @ H) @ P
        means.append(m)
        covs.append(P)
    return np.array(means), np.array(covs)


def simulate(F, Q, H, R, m0, P0, T, rng):
    x = rng.multivariate_normal(m0, P0)
    ys = []
    for _ in range(T):
        x = F @ x + rng.multivariate_normal(np.zeros(len(x)), Q)
        ys.append(H @ x + rng.multivariate_normal(np.zeros(len(R)), R))
    return np.array(ys)


class LinearGaussianProposal:
    """x' = F x + N(0, Q)."""

    def __init__(self, F, Q):
        self.F, self.L = np.asarray(F), np.linalg.cholesky(Q)

    def sample(self, rng, particles):
        x = particles.state
        return x @ self.F.T + rng.standard_normal(x.shape) @ self.L.T


class LinearGaussianObservation:
    """y = H x + N(0, R)."""

    def __init__(self, H, R):
        self.H, self.Rinv = np.asarray(H), np.linalg.inv(R)

    def log_likelihood(self, y, particles):
        r = y - particles.state @ self.H.T
        return -0.5 * np.einsum("ni,ij,nj->n", r, self.Rinv, r)


def run_pf_vs_kalman(F, Q, H, R, m0, P0, *, seed=0, scheme="systematic", threshold=0.5, R_pf=None):
    """Replication z-scores (T, d) of PF filtered means and variances against the Kalman filter."""
    F, Q, H, R = map(np.atleast_2d, (F, Q, H, R))
    m0, P0 = np.atleast_1d(m0).astype(float), np.atleast_2d(P0)
    ys = simulate(F, Q, H, R, m0, P0, T_STEPS, np.random.default_rng(1000 + seed))
    km, kP = kalman(F, Q, H, R, m0, P0, ys)
    kv = np.diagonal(kP, axis1=1, axis2=2)
    obs = LinearGaussianObservation(H, R if R_pf is None else np.atleast_2d(R_pf))
    means, variances = [], []
    for r in range(N_REPS):
        pf = ParticleFilter(LinearGaussianProposal(F, Q), obs, n_particles=N_PF,
                            options=FilterOptions(resampling=scheme, ess_threshold=threshold),
                            rng=100 * seed + r)
        pf.initialize(np.random.default_rng([seed, r]).multivariate_normal(m0, P0, N_PF))
        mu_r, var_r = [], []
        for y in ys:
            pf.predict()
            W = pf.weigh(y)
            mu = W @ pf.state
            mu_r.append(mu)
            var_r.append(W @ (pf.state - mu) ** 2)
            pf.resample_if_needed()
        means.append(mu_r)
        variances.append(var_r)

    def z(est, ref):
        est = np.asarray(est)  # (R, T, d)
        return (est.mean(0) - ref) / (est.std(0, ddof=1) / math.sqrt(N_REPS))

    return z(means, km), z(variances, kv)


def assert_z_ok(z, rms_max=Z_RMS_MAX, step_max=Z_STEP_MAX):
    assert np.all(np.isfinite(z))
    rms = float(np.sqrt(np.mean(z**2)))
    assert rms < rms_max, f"RMS z {rms:.2f} exceeds {rms_max}"
    assert np.abs(z).max() < step_max, f"max |z| {np.abs(z).max():.2f} exceeds {step_max}"


MODEL_1D = dict(F=0.9, Q=1.0, H=1.0, R=0.5, m0=0.0, P0=1.0)
# 2-D: damped constant velocity with correlated noise, only the position is observed.
MODEL_2D = dict(F=[[1.0, 1.0], [0.0, 0.8]], Q=[[0.3, 0.1], [0.1, 0.2]], H=[[1.0, 0.0]], R=[[0.5]],
                m0=[0.0, 1.0], P0=[[1.0, 0.0], [0.0, 0.5]])


@pytest.mark.parametrize("scheme", SCHEMES)
def test_pf_vs_kalman_1d(scheme):
    zm, zv = run_pf_vs_kalman(**MODEL_1D, scheme=scheme)
    assert_z_ok(zm)
    assert_z_ok(zv, ZVAR_RMS_MAX, ZVAR_STEP_MAX)


def test_pf_vs_kalman_1d_resample_every_step():
    zm, zv = run_pf_vs_kalman(**MODEL_1D, threshold=1.0, seed=3)
    assert_z_ok(zm)
    assert_z_ok(zv, ZVAR_RMS_MAX, ZVAR_STEP_MAX)


def test_pf_vs_kalman_2d():
    zm, zv = run_pf_vs_kalman(**MODEL_2D, seed=1)
    assert_z_ok(zm)
    assert_z_ok(zv, ZVAR_RMS_MAX, ZVAR_STEP_MAX)


def test_pf_vs_kalman_detects_wrong_model():
    """The comparison has power: a PF with 4x the observation noise is rejected by far."""
    zm, zv = run_pf_vs_kalman(**MODEL_1D, R_pf=4 * MODEL_1D["R"])
    assert np.sqrt(np.mean(zm**2)) > 5 * Z_RMS_MAX
    assert np.sqrt(np.mean(zv**2)) > 5 * ZVAR_RMS_MAX


def test_step_matches_pieces_and_fields():
    """step() == predict + weigh + estimate + resample_if_needed, same random stream."""
    F, Q, H, R = (np.atleast_2d(v) for v in (0.9, 1.0, 1.0, 0.5))
    ys = simulate(F, Q, H, R, [0.0], [[1.0]], 10, np.random.default_rng(5))
    x0 = np.random.default_rng(6).normal(size=(300, 1))

    def make():
        pf = ParticleFilter(LinearGaussianProposal(F, Q), LinearGaussianObservation(H, R),
                            n_particles=300, rng=np.random.default_rng(9))
        pf.initialize(x0)
        return pf

    a, b = make(), make()
    for y in ys:
        s = a.step(y)
        b.predict()
        W = b.weigh(y)
        est = b.estimate()
        e = b.ess
        resampled = b.resample_if_needed()
        assert isinstance(s, FilterStep)
        assert s.t == b.t
        assert s.resampled == resampled
        assert s.ess == pytest.approx(e, rel=1e-12)
        assert s.ess == pytest.approx(1 / np.sum(W**2), rel=1e-9)
        np.testing.assert_allclose(s.mean, est.mean, rtol=0, atol=1e-12)
        assert s.map_index == est.map_index == int(np.argmax(W))
        np.testing.assert_array_equal(a.state, b.state)
        assert s.resampled == (s.ancestors is not None)
    assert a.t == len(ys)


def test_log_evidence_matches_kalman_marginal_likelihood():
    """Sum of log-evidence increments estimates log p(y_1:T), known exactly from the Kalman filter."""
    F, Q, H, R = (np.atleast_2d(v) for v in (0.9, 1.0, 1.0, 0.5))
    ys = simulate(F, Q, H, R, [0.0], [[1.0]], T_STEPS, np.random.default_rng(11))
    m, P, exact = np.zeros(1), np.eye(1), 0.0
    for y in ys:
        m, P = F @ m, F @ P @ F.T + Q
        S = H @ P @ H.T + R
        r = float((y - H @ m)[0])
        exact += -0.5 * (math.log(2 * math.pi * S[0, 0]) + r * r / S[0, 0])
        K = P @ H.T / S
        m, P = m + K @ (y - H @ m), (np.eye(1) - K @ H) @ P

    class NormalizedObs(LinearGaussianObservation):
        def log_likelihood(self, y, particles):
            return super().log_likelihood(y, particles) - 0.5 * math.log(2 * math.pi * 0.5)

    pf = ParticleFilter(LinearGaussianProposal(F, Q), NormalizedObs(H, R), n_particles=N_PF, rng=2)
    pf.initialize(np.random.default_rng(3).normal(size=(N_PF, 1)))
    total = sum(pf.step(y).log_evidence_increment for y in ys)
    assert total == pytest.approx(pf.log_evidence, abs=1e-9)
    # The log-likelihood estimate has a Monte Carlo sd of order sqrt(T / N) ~ 0.1 here; 0.5 is ~5 sd.
    assert abs(total - exact) < 0.5


# --------------------------------------------------------------------------- resampling schemes
@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("M", [10, 37])
def test_resampling_unbiased_counts(scheme, M):
    """E[offspring of i] = M W_i. Count variance is at most the multinomial M W (1 - W) (systematic:
    at most 1/4); with R repetitions the mean count has SE sqrt(var / R); allow 5 SE per particle."""
    rng = np.random.default_rng(4)
    W = rng.dirichlet(np.ones(10) * 0.7)
    W[3] = 0.0
    W /= W.sum()
    R = 4000
    counts = np.zeros((R, len(W)))
    for r in range(R):
        idx = resample(scheme, W, M, rng)
        assert idx.shape == (M,) and idx.dtype.kind == "i"
        counts[r] = np.bincount(idx, minlength=len(W))
    assert np.all(counts[:, 3] == 0), "a zero-weight particle was selected"
    se = np.sqrt((M * W * (1 - W) + 0.25) / R)
    np.testing.assert_array_less(np.abs(counts.mean(0) - M * W), 5 * se + 1e-12)


def test_systematic_low_variance():
    """Systematic: every count is floor(M W_i) or ceil(M W_i); its variance is below multinomial's."""
    rng = np.random.default_rng(8)
    W = rng.dirichlet(np.ones(20))
    M = 50
    sys_counts = np.array([np.bincount(resample("systematic", W, M, rng), minlength=20) for _ in range(2000)])
    mult_counts = np.array([np.bincount(resample("multinomial", W, M, rng), minlength=20)
                            for _ in range(2000)])
    assert np.all(sys_counts >= np.floor(M * W) - 1e-9) and np.all(sys_counts <= np.ceil(M * W) + 1e-9)
    assert sys_counts.var(0).sum() < 0.25 * mult_counts.var(0).sum()


def test_residual_keeps_integer_parts():
    rng = np.random.default_rng(2)
    W = rng.dirichlet(np.ones(15))
    for _ in range(200):
        c = np.bincount(resample("residual", W, 40, rng), minlength=15)
        assert np.all(c >= np.floor(40 * W)) and c.sum() == 40


@pytest.mark.parametrize("scheme", SCHEMES)
def test_resampling_degenerate_weight(scheme):
    W = np.zeros(7)
    W[5] = 2.5  # unnormalised on purpose
    np.testing.assert_array_equal(resample(scheme, W, 9, np.random.default_rng(0)), np.full(9, 5))


def test_resampling_registry_and_errors():
    assert set(SCHEMES) <= set(resampling_names()) == set(RESAMPLING_SCHEMES)
    rng = np.random.default_rng(0)
    with pytest.raises(InvalidParameter, match="unknown resampling scheme 'bogus'.*systematic.*multinomial"):
        resample("bogus", np.ones(3), 3, rng)
    with pytest.raises(InvalidParameter, match="valid names: .*residual"):
        FilterOptions(resampling="sistematic")
    with pytest.raises(InvalidParameter, match="non-negative"):
        resample("systematic", np.array([0.5, -0.1, 0.6]), 3, rng)
    with pytest.raises(InvalidParameter, match="sum to zero"):
        resample("systematic", np.zeros(3), 3, rng)
    with pytest.raises(InvalidParameter, match="positive integer"):
        resample("systematic", np.ones(3), 0, rng)
    with pytest.raises(ShapeError):
        resample("systematic", np.ones((3, 2)), 3, rng)


# ------------------------------------------------------------------------------------ weights
def test_logsumexp_sharp_likelihood_no_nan():
    """Log-likelihoods around -1e6 (exp underflows to 0) must give the softmax of the differences."""
    ll = -1e6 + np.array([0.0, -1.0, -2.0, -700.0, -np.inf])
    lw, total = normalize_log_weights(ll)
    W = np.exp(lw)
    expected = np.exp([0.0, -1.0, -2.0, -700.0]) / np.exp([0.0, -1.0, -2.0, -700.0]).sum()
    assert np.all(np.isfinite(lw[:4])) and W[4] == 0.0
    np.testing.assert_allclose(W[:4], expected, rtol=1e-12)
    assert total == pytest.approx(-1e6 + math.log(np.exp([0.0, -1.0, -2.0, -700.0]).sum()), rel=1e-15)
    assert ll[4] == -np.inf  # input not modified

    class Sharp:
        def log_likelihood(self, obs, particles):
            return -1e6 * (1 + particles.state[:, 0] ** 2)

    class Still:
        def sample(self, rng, particles):
            return particles.state

    pf = ParticleFilter(Still(), Sharp(), n_particles=5, rng=0)
    pf.initialize(np.array([[0.0], [1e-3], [2e-3], [1.0], [2.0]]))
    W = pf.weigh(None)
    assert np.all(np.isfinite(W)) and W.sum() == pytest.approx(1.0)
    assert W[0] > W[1] > W[2] > 0 and W[3] == 0.0
    assert pf.ess >= 1.0


def test_ess_values():
    assert ess(np.ones(8)) == pytest.approx(8.0)
    assert ess(np.array([0, 0, 3.0, 0])) == pytest.approx(1.0)
    W = np.random.default_rng(0).random(30)
    assert ess(W) == pytest.approx(W.sum() ** 2 / (W**2).sum())
    assert log_ess(np.log(W) - 1e5) == pytest.approx(ess(W), rel=1e-9)


class Still:
    def sample(self, rng, particles):
        return particles.state + 0.0


class FixedLL:
    def __init__(self, ll):
        self.ll = np.asarray(ll, float)

    def log_likelihood(self, obs, particles):
        return self.ll


def test_minus_inf_and_nan_get_zero_weight():
    pf = ParticleFilter(Still(), FixedLL([0.0, -np.inf, np.nan, -1.0]), n_particles=4, rng=0)
    pf.initialize(np.arange(4.0)[:, None])
    s = pf.update()
    assert s.n_invalid == 2 and not s.degenerate
    W0 = np.exp([0.0, -1.0]) / np.exp([0.0, -1.0]).sum()
    np.testing.assert_allclose(s.mean, [W0[0] * 0 + W0[1] * 3], rtol=1e-12)


def test_all_invalid_raises_or_keeps():
    pf = ParticleFilter(Still(), FixedLL([-np.inf, np.nan, -np.inf]), n_particles=3, rng=0)
    pf.initialize(np.zeros((3, 1)))
    with pytest.raises(DegenerateWeights, match="all 3 particles have zero likelihood at t=1"):
        pf.step()
    pf = ParticleFilter(Still(), FixedLL([-np.inf, np.nan, -np.inf]), n_particles=3,
                        options=FilterOptions(on_degenerate="keep"), rng=0)
    pf.initialize(np.zeros((3, 1)), log_weights=np.log([0.2, 0.3, 0.5]))
    s = pf.step()
    assert s.degenerate and s.log_evidence_increment == -np.inf and s.n_invalid == 3
    assert not s.resampled  # ESS = 1 / (0.2² + 0.3² + 0.5²) = 2.6 > 0.5 * 3
    np.testing.assert_allclose(pf.weights, [0.2, 0.3, 0.5], rtol=1e-12)


def test_plus_inf_log_likelihood_rejected():
    pf = ParticleFilter(Still(), FixedLL([0.0, np.inf, 0.0]), n_particles=3, rng=0)
    pf.initialize(np.zeros((3, 1)))
    with pytest.raises(InvalidParameter, match=r"\+inf for particle\(s\) \[1\]"):
        pf.step()


# --------------------------------------------------------------------------- aux, determinism
class RandomWalkKeepingAux:
    """Moves states; keeps aux untouched (returns only the state)."""

    def sample(self, rng, particles):
        return particles.state + rng.normal(size=particles.state.shape)


class PeakObs:
    def log_likelihood(self, y, particles):
        return -0.5 * ((particles.state[:, 0] - y) / 0.3) ** 2


def test_aux_follows_particles_through_resampling():
    n = 500
    pf = ParticleFilter(RandomWalkKeepingAux(), PeakObs(), n_particles=n,
                        options=FilterOptions(ess_threshold=1.0), rng=3)
    x0 = np.random.default_rng(1).normal(size=(n, 2))
    ids = np.arange(n)
    pf.initialize(x0, aux={"id": ids, "x0": x0.copy(), "tag": np.repeat(ids[:, None, None], 3, axis=1)})
    moved = np.zeros(n, bool)
    for y in (0.5, 1.0, -0.5, 2.0):
        before_id = pf.aux["id"].copy()
        s = pf.step(y)
        assert s.resampled
        anc = s.ancestors
        # aux of the MAP particle (index in the pre-resampling set) is returned with the step
        assert int(s.map_aux["id"]) == int(before_id[s.map_index])
        np.testing.assert_array_equal(pf.aux["id"], before_id[anc])
        moved |= pf.aux["id"] != ids
    # every particle's aux rows agree with each other: they were permuted with the same indices
    np.testing.assert_array_equal(pf.aux["x0"], x0[pf.aux["id"]])
    np.testing.assert_array_equal(pf.aux["tag"][:, :, 0], np.repeat(pf.aux["id"][:, None], 3, axis=1))
    assert moved.any() and len(np.unique(pf.aux["id"])) < n  # resampling did duplicate/drop particles


def test_map_aux_is_that_of_map_particle():
    n = 50

    class StateIsId:
        def sample(self, rng, particles):
            return particles.state

    pf = ParticleFilter(StateIsId(), PeakObs(), n_particles=n, options=FilterOptions(ess_threshold=1.0),
                        rng=0)
    x = np.linspace(-2, 2, n)[:, None]
    pf.initialize(x, aux={"label": np.arange(n) * 10})
    s = pf.step(0.77)
    i = int(np.argmin(np.abs(x[:, 0] - 0.77)))
    assert s.map_index == i and int(s.map_aux["label"]) == 10 * i
    np.testing.assert_array_equal(s.map, x[i])
    assert s.resampled and np.all(np.isin(pf.aux["label"] // 10, s.ancestors))


def test_state_only_proposal_keeps_aux_and_set_particles():
    pf = ParticleFilter(RandomWalkKeepingAux(), PeakObs(), n_particles=4,
                        options=FilterOptions(ess_threshold=0.0), rng=0)
    pf.initialize(np.zeros(3), aux={"q": np.array([1.0, 2.0])})  # one state -> copied to all
    assert pf.state.shape == (4, 3) and pf.aux["q"].shape == (4, 2)
    pf.predict()
    np.testing.assert_array_equal(pf.aux["q"], np.tile([1.0, 2.0], (4, 1)))
    pf.set_particles(q=np.arange(8.0).reshape(4, 2))
    assert pf.weighted_mean(pf.aux["q"]).tolist() == [3.0, 4.0]
    with pytest.raises(ShapeError):
        pf.set_particles(q=np.zeros((3, 2)))
    s = pf.update(0.0)
    assert not s.resampled and s.ancestors is None  # threshold 0: never resample


def test_determinism_by_seed():
    def run(seed):
        pf = ParticleFilter(RandomWalkKeepingAux(), PeakObs(), n_particles=200, rng=seed)
        pf.initialize(np.zeros((200, 1)))
        return np.array([pf.step(y).mean for y in np.linspace(0, 3, 12)])

    np.testing.assert_array_equal(run(7), run(7))
    np.testing.assert_array_equal(run(np.random.default_rng(7)), run(7))
    assert not np.array_equal(run(7), run(8))


def test_validation_messages():
    with pytest.raises(InvalidParameter, match=r"ess_threshold must be a number in \[0, 1\]"):
        FilterOptions(ess_threshold=1.5)
    with pytest.raises(InvalidParameter, match="on_degenerate"):
        FilterOptions(on_degenerate="ignore")
    with pytest.raises(InvalidParameter, match="n_particles"):
        ParticleFilter(Still(), PeakObs(), n_particles=0, rng=0)
    with pytest.raises(InvalidParameter, match="sample"):
        ParticleFilter(object(), PeakObs(), n_particles=3, rng=0)
    with pytest.raises(InvalidParameter, match="rng"):
        ParticleFilter(Still(), PeakObs(), n_particles=3, rng=None)
    pf = ParticleFilter(Still(), PeakObs(), n_particles=3, rng=0)
    with pytest.raises(ShapeError, match="n_particles=3"):
        pf.initialize(np.zeros((4, 1)))
    with pytest.raises(ShapeError, match="aux array 'q'"):
        pf.initialize(np.zeros((3, 1)), aux={"q": np.zeros((2, 5))})
    pf.initialize(np.zeros((3, 1)))
    with pytest.raises(ShapeError, match=r"shape \(3,\)"):
        pf.weigh(log_likelihood=np.zeros(4))
    with pytest.raises(ShapeError):
        Particles(np.zeros(3))
