"""humim.smoothing: the Rauch-Tung-Striebel smoother against the batch least-squares solution, its zero lag,
the noise estimate, and smooth_track on a PoseTrack (hidden frames, keyframes, limits)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from humim.exceptions import InvalidParameter, ShapeError
from humim.export import PoseTrack
from humim.smoothing import SmoothingSettings, jitter_noise, rts_smooth, smooth_track


def batch_posterior(z: np.ndarray, sd: np.ndarray, dt: float, accel: float, rate_sd: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The same posterior computed independently: the Gaussian over all states (value, rate) at once.

    Information form of the prior x_0 ~ N((z_0, 0), diag(sd_0^2, rate_sd^2)) (the smoother's start), the
    transitions x_t = F x_{t-1} + w, w ~ N(0, Q), and the measurements z_t = x_t[0] + v_t: the mean solves
    H m = b, the covariance is H^-1 (dense, fine for a few dozen frames).
    """
    T = len(z)
    F = np.array([[1.0, dt], [0.0, 1.0]])
    Q = accel**2 * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    Qi = np.linalg.inv(Q)
    H = np.zeros((2 * T, 2 * T))
    b = np.zeros(2 * T)
    first = int(np.flatnonzero(np.isfinite(z))[0])
    P0i = np.diag([1 / sd[first] ** 2, 1 / rate_sd**2])
    H[:2, :2] += P0i
    b[:2] += P0i @ np.array([z[first], 0.0])
    for t in range(1, T):
        i, j = slice(2 * (t - 1), 2 * t), slice(2 * t, 2 * t + 2)
        H[i, i] += F.T @ Qi @ F
        H[i, j] -= F.T @ Qi
        H[j, i] -= Qi @ F
        H[j, j] += Qi
    for t in range(T):
        if np.isfinite(z[t]):
            H[2 * t, 2 * t] += 1 / sd[t] ** 2
            b[2 * t] += z[t] / sd[t] ** 2
    cov = np.linalg.inv(H)
    m = cov @ b
    return m[0::2], np.sqrt(np.diag(cov)[0::2])


@pytest.mark.parametrize("accel", [0.2, 3.0])
def test_rts_equals_the_batch_posterior(rng, accel):
    T, dt = 40, 1 / 15
    truth = np.sin(np.arange(T) * dt * 2.0)
    sd = rng.uniform(0.02, 0.2, T)
    z = truth + rng.normal(0, sd)
    z[[7, 8, 30]] = np.nan  # frames without a measurement
    x, x_sd = rts_smooth(z[:, None], sd[:, None], dt, accel, rate_sd=1.5)
    m, s = batch_posterior(z, sd, dt, accel, 1.5)
    # both are exact Gaussian algebra in float64: agreement to ~1e-10 relative on O(1) values
    np.testing.assert_allclose(x[:, 0], m, rtol=0, atol=1e-8)
    np.testing.assert_allclose(x_sd[:, 0], s, rtol=1e-7)


def test_rts_has_no_lag_and_removes_noise(rng):
    fps = 30.0
    t = np.arange(0, 6, 1 / fps)
    truth = np.radians(40) * np.sin(2 * np.pi * 0.4 * t)  # an exercise at 0.4 Hz
    z = truth + rng.normal(0, np.radians(3), t.size)
    x, _ = rts_smooth(z[:, None], np.full((t.size, 1), np.radians(3)), 1 / fps, 1.0)
    err_raw = np.sqrt(np.mean((z - truth) ** 2))
    err = np.sqrt(np.mean((x[:, 0] - truth) ** 2))
    assert err < 0.5 * err_raw
    # zero lag: the cross-correlation of smoothed and true peaks at a shift of 0 frames (a causal filter
    # of the same smoothing would trail by several)
    lags = range(-5, 6)
    corr = [np.corrcoef(np.roll(x[:, 0], k)[10:-10], truth[10:-10])[0, 1] for k in lags]
    assert list(lags)[int(np.argmax(corr))] == 0


def test_rts_bad_input():
    with pytest.raises(ShapeError):
        rts_smooth(np.zeros(5), np.ones(5), 0.1, 1.0)
    with pytest.raises(InvalidParameter, match="dt"):
        rts_smooth(np.zeros((5, 1)), np.ones((5, 1)), 0.0, 1.0)
    x, s = rts_smooth(np.full((4, 1), np.nan), np.ones((4, 1)), 0.1, 1.0)
    assert np.isnan(x).all() and np.isnan(s).all()  # a column never measured: nothing invented
    with pytest.raises(InvalidParameter, match="method"):
        SmoothingSettings(method="spline")


def test_jitter_noise_measures_white_noise(rng):
    # sd of a robust estimate from 3000 samples: ~2 % (MAD efficiency ~37 %); 8 % is 4 sigma
    T = 3000
    q = np.c_[np.linspace(0, 1, T) ** 2, np.zeros(T)] + rng.normal(0, [0.01, 0.05], (T, 2))
    np.testing.assert_allclose(jitter_noise(q), [0.01, 0.05], rtol=0.08)
    assert jitter_noise(np.zeros((2, 3)), floor=0.004).tolist() == [0.004] * 3


def _track(q: np.ndarray, flags: list[tuple[str, ...]], fps: float) -> PoseTrack:
    T = len(q)
    kp = np.stack([q[:, :1].repeat(3, axis=1)], axis=1)  # one keypoint (q0, q0, q0)
    return PoseTrack(["a", "b"], ["p"], np.arange(T), np.arange(T) / fps, q, kp, sd=np.full(q.shape, 0.1),
                     flags=flags)


def test_smooth_track_hidden_frames_keyframes_and_limits(rng):
    fps, T = 15.0, 60
    t = np.arange(T) / fps
    truth = np.c_[np.sin(t), 0.5 * t]
    q = truth + rng.normal(0, 0.05, truth.shape)
    flags: list[tuple[str, ...]] = [()] * T
    flags[20:25] = [("no_person",)] * 5
    tr = _track(q, flags, fps)
    lower, upper = np.array([-2.0, -2.0]), np.array([2.0, 1.5])
    out = smooth_track(tr, fps, keypoints_of=lambda qi: np.array([[qi[0], qi[0], qi[0]]]), lower=lower,
                       upper=upper, known=[40])
    assert np.isnan(out.q[20:25]).all() and np.isnan(out.keypoints[20:25]).all() and np.isnan(out.sd[20:25]).all()
    assert out.flags == flags and out.flags is not tr.flags
    np.testing.assert_array_equal(out.q[40], q[40])  # a keyframe's pose is kept exactly
    assert (out.q[np.isfinite(out.q[:, 1]), 1] <= 1.5).all()  # within the limits
    np.testing.assert_allclose(out.keypoints[:, 0, 0], out.q[:, 0])  # keypoints follow the smoothed q
    ok = np.isfinite(out.q[:, 0])
    assert np.sqrt(np.mean((out.q[ok, 0] - truth[ok, 0]) ** 2)) < 0.6 * np.sqrt(np.mean((q[ok, 0] - truth[ok, 0]) ** 2))
    np.testing.assert_array_equal(out.sd[ok], tr.sd[ok])  # the per-frame uncertainty is kept
    none = smooth_track(tr, fps, SmoothingSettings(method="none"))
    np.testing.assert_array_equal(none.q[~tr.flagged("no_person")], q[~tr.flagged("no_person")])
    assert math.isnan(none.q[22, 0])


def test_smooth_within_smooths_as_much_as_the_keypoints_allow(rng):
    """A slow motion keeps the most smoothing of the ladder; a fast one (2 Hz, 1 rad), which that smoothing
    flattens far beyond the keypoints' noise, gets the first acceleration that follows it; the choice is
    reported; with a ladder of one that cannot follow, that one is used and its deviation says so."""
    from humim.smoothing import KeypointGuard, smooth_within

    fps, T = 30.0, 150
    t = np.arange(T) / fps

    def kp(qi: np.ndarray) -> np.ndarray:  # a keypoint 1 m out along a joint's direction [m]
        return np.array([[math.cos(qi[0]), math.sin(qi[0]), 0.0]])

    guard = KeypointGuard()
    for freq, slow in ((0.1, True), (2.0, False)):
        q = (np.sin(2 * math.pi * freq * t) + rng.normal(0, 0.005, T))[:, None]
        tr = PoseTrack(["a"], ["tip"], np.arange(T), t, q, np.array([kp(x) for x in q]), sd=np.full(q.shape, 0.1),
                       flags=[()] * T)
        out, chosen = smooth_within(tr, fps, guard, keypoints_of=kp)
        assert chosen.keypoint_noise > 0 and chosen.tried[-1] == (chosen.settings.accel, chosen.deviation)
        assert chosen.deviation <= guard.tolerance * chosen.keypoint_noise
        np.testing.assert_allclose(out.keypoints[:, 0], np.array([kp(x)[0] for x in out.q]))
        if slow:
            assert chosen.settings.accel == guard.ladder[0] and len(chosen.tried) == 1
        else:
            assert chosen.settings.accel > guard.ladder[0]
            assert chosen.tried[0][1] > guard.tolerance * chosen.keypoint_noise  # the heavy smoothing flattened it
            one, only = smooth_within(tr, fps, KeypointGuard(ladder=(0.5,)), keypoints_of=kp)
            assert only.settings.accel == 0.5 and only.deviation > guard.tolerance * only.keypoint_noise
            d = only.to_dict()
            assert d["accel"] == 0.5 and d["tried"][0]["keypoint_deviation_mm"] == pytest.approx(1000 * only.deviation,
                                                                                              abs=0.01)
    with pytest.raises(InvalidParameter, match="ladder"):
        KeypointGuard(ladder=(0.5, -1.0))
    with pytest.raises(InvalidParameter, match="tolerance"):
        KeypointGuard(tolerance=0.0)
