"""Signal processing and session summaries (humim.clinical): zero-lag filter, repetitions, norms."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from scipy import signal

from humim.angles import AngleSeries
from humim.clinical import (
    NORMAL_RANGES,
    ONSET_FRACTION,
    RepetitionSettings,
    detect_repetitions,
    filter_angles,
    lowpass,
    normal_range,
    session_summary,
)
from humim.exceptions import InvalidParameter

FS = 60.0


def exercise(n_reps: int, *, freq: float = 0.5, amp: float = 90.0, fs: float = FS, rest_s: float = 1.0,
             pause_s: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """n repetitions 0 -> amp -> 0 (raised cosine, period 1/freq), separated by pauses, rest at the ends."""
    one = amp * 0.5 * (1 - np.cos(2 * np.pi * freq * np.arange(0, 1 / freq, 1 / fs)))
    parts = [np.zeros(int(rest_s * fs))]
    for i in range(n_reps):
        parts.append(one)
        if pause_s and i < n_reps - 1:
            parts.append(np.zeros(int(pause_s * fs)))
    parts.append(np.zeros(int(rest_s * fs)))
    x = np.concatenate(parts)
    return np.arange(len(x)) / fs, x


# ------------------------------------------------------------------------------------------ filter
def test_lowpass_zero_lag_and_passband():
    t = np.arange(0, 10, 1 / FS)
    x = np.sin(2 * np.pi * 1.0 * t)  # 1 Hz, well inside the 6 Hz passband
    y = lowpass(x, FS, 6.0)
    mid = slice(60, -60)
    # 4th-order Butterworth applied forward-backward: |H(1 Hz)|^2 = 1 / (1 + (1/6)^8) ~ 1 - 6e-7, zero phase
    assert np.max(np.abs(y[mid] - x[mid])) < 1e-3
    causal = signal.sosfilt(signal.butter(4, 6.0, fs=FS, output="sos"), x)
    assert np.max(np.abs(causal[mid] - x[mid])) > 0.1, "a causal filter lags: the check above can fail"
    # peak time of a bump is preserved exactly (symmetric bump, symmetric filter)
    bump = np.exp(-0.5 * ((t - 4.0) / 0.3) ** 2)
    assert int(np.argmax(lowpass(bump, FS, 3.0))) == int(np.argmax(bump))


def test_lowpass_removes_noise(rng):
    t = np.arange(0, 10, 1 / FS)
    clean = 40 * np.sin(2 * np.pi * 0.5 * t)
    noisy = clean + rng.normal(0, 3.0, len(t))
    y = lowpass(noisy, FS, 6.0)
    # white noise power scales with bandwidth: 6 / 30 of it is left -> rms 3 * sqrt(0.2) ~ 1.3
    assert np.sqrt(np.mean((y - clean) ** 2)) < 1.8 < np.sqrt(np.mean((noisy - clean) ** 2))


def test_lowpass_graceful_cases():
    with pytest.warns(RuntimeWarning, match="Nyquist"):
        x = np.arange(10.0)
        np.testing.assert_array_equal(lowpass(x, 10.0, 6.0), x)  # fs < 2 cutoff: unfiltered
    short = np.array([0.0, 1.0, 4.0, 9.0, 16.0])
    y = lowpass(short, FS, 6.0)
    assert y.shape == short.shape and np.isfinite(y).all()
    np.testing.assert_array_equal(lowpass(np.array([1.0, 2.0]), FS), [1.0, 2.0])
    x = np.sin(np.arange(200) / 10.0)
    x[50:55] = np.nan
    y = lowpass(x, FS)
    assert np.isnan(y[50:55]).all() and np.isfinite(np.delete(y, range(50, 55))).all()
    with pytest.raises(InvalidParameter, match="fs"):
        lowpass(x, 0.0)
    two = lowpass(np.c_[x, 2 * x], FS)
    np.testing.assert_allclose(two[:, 1], 2 * two[:, 0], equal_nan=True)


def test_filter_angles_uses_time_column():
    t, x = exercise(3)
    a = AngleSeries(t, ["right_shoulder_flexion"], x[:, None])
    f = filter_angles(a)
    np.testing.assert_allclose(f.values[:, 0], lowpass(x, FS), atol=1e-12)


# ------------------------------------------------------------------------------------------ repetitions
@pytest.mark.parametrize("n", [1, 2, 5, 8])
def test_repetition_count_exact(n):
    t, x = exercise(n)
    reps = detect_repetitions(x, FS)
    assert len(reps) == n
    for r in reps:
        # closed forms of the raised cosine amp/2 (1 - cos 2 pi f t): speed amp pi f; duration from
        # onset to end, where it is ONSET_FRACTION of the excursion: (1/f) (1 - acos(1 - 2 frac) / pi)
        expected = 2.0 * (1 - math.acos(1 - 2 * ONSET_FRACTION) / math.pi)
        assert r.duration == pytest.approx(expected, abs=2.5 / FS)  # +- one sample at each end
        assert r.max == pytest.approx(90.0, abs=0.1)
        assert r.min == pytest.approx(0.0, abs=0.1)
        assert r.excursion == pytest.approx(90.0, abs=0.2)
        assert r.peak_speed == pytest.approx(90.0 * math.pi * 0.5, rel=0.01)


def test_repetitions_robust(rng):
    # noise + filter, pauses, varying amplitude, inverted rest (e.g. elbow extension from flexed rest)
    t, x = exercise(6, pause_s=0.7, freq=0.8, amp=70)
    noisy = x + rng.normal(0, 2.0, len(x))
    assert len(detect_repetitions(lowpass(noisy, FS), FS)) == 6
    amp = np.interp(t, [0, t[-1]], [1.0, 0.6])
    assert len(detect_repetitions(lowpass(x * amp + rng.normal(0, 1.0, len(x)), FS), FS)) == 6
    assert len(detect_repetitions(130 - x, FS)) == 6
    assert len(detect_repetitions(130 - x, FS, RepetitionSettings(rest="high"))) == 6
    # a still limb with noise only has no repetitions; too-short wiggles are not repetitions
    assert detect_repetitions(lowpass(rng.normal(0, 1.5, 600), FS), FS) == []
    t2, fast = exercise(4, freq=4.0, amp=40, fs=FS)
    assert detect_repetitions(fast, FS, RepetitionSettings(min_duration=0.5)) == []
    assert len(detect_repetitions(fast, FS, RepetitionSettings(min_duration=0.1))) == 4
    with pytest.raises(InvalidParameter, match="min_prominence"):
        RepetitionSettings(min_prominence=0)


def test_session_summary_asymmetry_and_norms():
    t, right = exercise(4, amp=90)
    _, left = exercise(4, amp=72)
    names = ["left_shoulder_abduction", "right_shoulder_abduction"]
    s = session_summary(AngleSeries(t, names, np.c_[left, right]))
    assert s.fps == pytest.approx(FS)
    assert s.angles["right_shoulder_abduction"].count == 4 == s.angles["left_shoulder_abduction"].count
    (a,) = s.asymmetry
    assert a.angle == "shoulder_abduction"
    assert a.difference == pytest.approx(18.0, abs=0.3)
    assert a.symmetry_index == pytest.approx(100 * 18 / 81, abs=0.5)  # 100 (R - L) / mean(R, L)
    r = s.angles["right_shoulder_abduction"]
    assert r.normal_high == 180 and r.normal_low is None
    assert r.percent_of_normal_high == pytest.approx(50.0, abs=0.1)
    js = s.to_json()
    assert js["angles"]["right_shoulder_abduction"]["count"] == 4
    # shoulder flexion, which one camera measures poorly, is counted but left out of the asymmetry
    fl = session_summary(AngleSeries(t, ["left_shoulder_flexion", "right_shoulder_flexion"], np.c_[left, right]))
    assert fl.angles["right_shoulder_flexion"].count == 4 and not fl.angles["right_shoulder_flexion"].reliable
    assert fl.asymmetry == []


def test_normal_ranges_cover_named_angles():
    assert normal_range("left_elbow_flexion") == NORMAL_RANGES["elbow_flexion"]
    assert normal_range("right_shoulder_internal_rotation").low == -90
    for nr in NORMAL_RANGES.values():
        assert nr.source and (nr.low is None or nr.low <= 0) and nr.high > 0
    assert normal_range("nonsense") is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s = session_summary(AngleSeries(np.arange(3) / 30, ["trunk_flexion"], np.full((3, 1), np.nan)))
    assert math.isnan(s.angles["trunk_flexion"].range)


# ------------------------------------------------------------------------------------------ trust
def test_hysteresis_does_not_split_a_repetition(rng):
    # one excursion to 90 deg with a dip of 30 deg at the top (a pause, noise): one repetition, not two
    t = np.arange(0, 6, 1 / FS)
    x = 90 * np.exp(-(((t - 3) / 1.0) ** 2)) - 30 * np.exp(-(((t - 3) / 0.15) ** 2))
    assert len(detect_repetitions(x, FS, RepetitionSettings(hysteresis=0.5))) == 1
    # two real repetitions with a return to rest between them stay two
    y = 90 * (np.exp(-(((t - 2) / 0.5) ** 2)) + np.exp(-(((t - 4) / 0.5) ** 2)))
    assert len(detect_repetitions(y, FS)) == 2
    # an excursion that never comes back is not a repetition
    assert detect_repetitions(np.clip((t - 3) * 60, 0, 90), FS) == []


def test_judge_angle_and_counting_only_where_it_holds():
    from humim.clinical import TrustSettings, judge_angle, summarize_angle

    t, x = exercise(3, amp=90)
    T = len(x)
    ok = judge_angle("right_shoulder_abduction", x, np.full(T, 3.0), np.zeros(T, bool))
    assert ok.reliable and ok.countable and ok.sd_deg == 3.0
    assert ok.expected_error_deg == max(3.0, ok.benchmark_error_deg)
    # one camera does not see forearm rotation: not reliable, not counted, whatever this recording says
    v = judge_angle("left_forearm_pronation", x, np.full(T, 3.0))
    assert not v.reliable and not v.countable and "one camera" in v.reasons[0]
    # a range within what its uncertainty alone produces: no movement shown
    v = judge_angle("trunk_flexion", 0.2 * x, np.full(T, 6.0))  # 18 deg range, sd 6
    assert not v.reliable and not v.countable and "within what its uncertainty" in v.reasons[0]
    # uncertain, but a movement far beyond it: counted, range not reliable
    v = judge_angle("right_elbow_flexion", x, np.full(T, 14.0))
    assert not v.reliable and v.countable
    # flagged frames
    v = judge_angle("right_shoulder_abduction", x, np.full(T, 3.0), np.ones(T, bool))
    assert not v.reliable and not v.countable and "flagged" in v.reasons[0]
    # without any uncertainty: only the benchmarks decide
    assert judge_angle("right_shoulder_abduction", x).reliable
    s = summarize_angle("left_forearm_pronation", x, FS, sd=np.full(T, 3.0))
    assert s.count == 0 and not s.reliable and s.reasons
    s = summarize_angle("right_elbow_flexion", x, FS, sd=np.full(T, 14.0))
    assert s.count == 3 and not s.reliable and s.countable
    # a repetition must clear min_rep_excursion_sd x its sd
    s = summarize_angle("right_elbow_flexion", x, FS, sd=np.full(T, 14.0), trust=TrustSettings(min_rep_excursion_sd=7))
    assert s.count == 0
    js = session_summary(AngleSeries(t, ["right_elbow_flexion"], x[:, None]),
                         sd=AngleSeries(t, ["right_elbow_flexion"], np.full((T, 1), 14.0))).to_json()
    elbow = js["angles"]["right_elbow_flexion"]
    assert elbow["reliable"] is False and elbow["countable"] is True and elbow["count"] == 3
