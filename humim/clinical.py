"""Signal processing and clinical summaries of joint angles: filtering, repetitions, asymmetry, norms.

* :func:`lowpass`: zero-lag Butterworth low-pass (``scipy.signal.sosfiltfilt``), NaN-tolerant,
  falling back gracefully on short signals or when the cutoff is above the Nyquist frequency.
* :func:`detect_repetitions`: repetitions of a cyclic exercise as excursions away from the rest
  level, found with :func:`scipy.signal.find_peaks` using a prominence relative to the signal's
  robust excursion and a minimum duration.
* :func:`session_summary`: per-angle repetition statistics, left/right asymmetry and comparison
  with published normal adult ranges (:data:`NORMAL_RANGES`).
* :func:`judge_angle`: whether an angle of a recording is reliable, and how accurate it is expected to
  be (:class:`AngleVerdict`): from its uncertainty in this recording (the tracker's, propagated to the
  angle), the flags of its frames, and what the benchmarks measured for that angle with one camera
  (:data:`BENCHMARK_ERROR_DEG`). Repetitions are counted only on reliable angles.

All angles in degrees, times in seconds, angular speeds in deg/s.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
from scipy import signal

from .angles import SIDES, AngleSeries
from .exceptions import InvalidParameter, ShapeError

#: Default low-pass cutoff [Hz] (4th-order Butterworth, zero lag): common for video kinematics
#: of upper-limb movement (e.g. Winter 2009, ch. 2: 4-8 Hz for most human movement).
DEFAULT_CUTOFF_HZ = 6.0
DEFAULT_ORDER = 4
#: A repetition starts (ends) where the angle leaves (re-enters) a band of this fraction of the
#: repetition's excursion around its rest-side extreme (movement onset threshold).
ONSET_FRACTION = 0.02


@dataclass(frozen=True)
class NormalRange:
    """Normal adult active range of motion of one angle [deg] and its source.

    ``low`` is the limit in the negative direction (e.g. -60 = 60 deg of extension), ``high`` in
    the positive direction. None where the source tabulates no value.
    """

    low: float | None
    high: float | None
    source: str


_AAOS = "AAOS 1965, as tabulated in Greene & Heckman 1994 and Norkin & White 2016"
#: Normal adult ranges of motion [deg] (American Academy of Orthopaedic Surgeons, "Joint Motion:
#: Method of Measuring and Recording", 1965; Greene & Heckman, "The Clinical Measurement of Joint
#: Motion", AAOS 1994; Norkin & White, "Measurement of Joint Motion: A Guide to Goniometry",
#: 5th ed., 2016). Values as used for the limits of humim's model (scripts/make_upper_body_urdf.py).
#: Sign conventions: see humim.angles.ANGLE_SIGNS.
NORMAL_RANGES: dict[str, NormalRange] = {
    "shoulder_flexion": NormalRange(-60.0, 180.0, _AAOS + " (flexion 180, extension 60)"),
    "shoulder_abduction": NormalRange(None, 180.0, _AAOS + " (abduction 180)"),
    "shoulder_internal_rotation": NormalRange(-90.0, 70.0, _AAOS + " (internal 70, external 90)"),
    "elbow_flexion": NormalRange(0.0, 150.0, _AAOS + " (flexion 150)"),
    "forearm_pronation": NormalRange(-80.0, 80.0, _AAOS + " (pronation 80, supination 80)"),
    "trunk_flexion": NormalRange(-25.0, 80.0, _AAOS + " thoracolumbar (flexion 80, extension 25)"),
    "trunk_lateral_bend": NormalRange(-35.0, 35.0, _AAOS + " thoracolumbar (lateral flexion 35)"),
    "trunk_rotation": NormalRange(-45.0, 45.0, _AAOS + " thoracolumbar (rotation 45)"),
    "neck_flexion": NormalRange(-45.0, 45.0, _AAOS + " cervical (flexion 45, extension 45)"),
    "neck_lateral_bend": NormalRange(-45.0, 45.0, _AAOS + " cervical (lateral flexion 45)"),
    "neck_rotation": NormalRange(-70.0, 70.0, "cervical rotation 60-80 in the AAOS-based tables; 70 as in "
                                             "humim's model"),
}


#: Mean absolute error [deg] of each angle with one camera (and background.png), as measured by
#: ``benchmarks/trust.py`` (``--table``) on four synthetic clips (12 s at 15 fps, 640x480: abduction, elbow
#: flexion, shoulder flexion, head turns; seeds 61-64; EE-25, seed 2, no detector): the mean over the clips where
#: the angle moves (true range >= 30 deg, both sides) of the smoothed poses.csv's error, else over all four.
#: The README's clinical section has the whole measurement.
BENCHMARK_ERROR_DEG: dict[str, float] = {
    "trunk_flexion": 5.0, "trunk_lateral_bend": 0.4, "trunk_rotation": 2.9,
    "neck_flexion": 12.8, "neck_lateral_bend": 2.6, "neck_rotation": 30.7,
    "shoulder_flexion": 21.2, "shoulder_abduction": 4.1, "shoulder_internal_rotation": 5.6,
    "elbow_flexion": 24.2, "forearm_pronation": 32.1,
}
#: What the benchmark numbers were measured with (said beside them in the report).
BENCHMARK_SETUP = "one calibrated camera, a recorded empty scene (background.png), synthetic clips"


def _family(angle: str) -> str:
    for s in SIDES:
        if angle.startswith(s + "_"):
            return angle[len(s) + 1:]
    return angle


def benchmark_error(angle: str) -> float | None:
    """:data:`BENCHMARK_ERROR_DEG` of an angle name (``left_elbow_flexion`` -> ``elbow_flexion``), or None."""
    return BENCHMARK_ERROR_DEG.get(_family(angle))


@dataclass(frozen=True)
class TrustSettings:
    """When an angle of a recording counts as reliable, and when its repetitions are counted
    (:func:`judge_angle`). The values were chosen on synthetic clips (``benchmarks/trust.py``, docs/trust.md).

    Attributes:
        max_benchmark_error_deg: above this benchmark error [deg] one camera does not measure the angle ...
        max_count_benchmark_error_deg: ... and above this its repetitions are not counted either [deg].
        max_sd_deg: above this typical uncertainty in the recording (the 75th percentile over its frames
            of the angle's sd) [deg] the angle is not known well enough ...
        max_count_sd_deg: ... and above this its repetitions are not counted either [deg].
        min_range_sd: its range must be at least this many times its median sd: a smaller range is within
            what the tracker's errors alone produce, and no movement beyond it is shown [1].
        max_flagged: above this fraction of its frames flagged (by flags that concern the angle, e.g. the
            left hand lost for a left-arm angle) it is not reliable and not counted [1].
        min_rep_excursion_sd: a repetition's excursion must be at least this many times the angle's
            median sd over the repetition [1].
    """

    max_benchmark_error_deg: float = 15.0
    max_count_benchmark_error_deg: float = 25.0
    max_sd_deg: float = 12.0
    max_count_sd_deg: float = 20.0
    min_range_sd: float = 5.0
    max_flagged: float = 0.5
    min_rep_excursion_sd: float = 3.0


@dataclass(frozen=True)
class AngleVerdict:
    """How far one angle of a recording can be trusted.

    Attributes:
        reliable: whether to present its values and range as measured.
        countable: whether its repetitions are counted (a movement well beyond its uncertainty, of an angle
            one camera follows, even when its range is not known within the tolerance).
        reasons: why it is not reliable (plain sentences), empty when reliable.
        sd_deg: the median of its per-frame uncertainty (one sd) [deg], or None (no uncertainty known).
        benchmark_error_deg: the mean error the benchmarks measured for it with one camera [deg], or None.
        expected_error_deg: the error to expect here [deg]: the larger of the two, or whichever is known.
        flagged: fraction of its frames flagged.
    """

    reliable: bool
    countable: bool = True
    reasons: tuple[str, ...] = ()
    sd_deg: float | None = None
    benchmark_error_deg: float | None = None
    expected_error_deg: float | None = None
    flagged: float = 0.0


def judge_angle(name: str, values: np.ndarray, sd: np.ndarray | None = None, flagged: np.ndarray | None = None,
                settings: TrustSettings | None = None) -> AngleVerdict:
    """Whether angle ``name`` [deg] (T,) is reliable in this recording (see :class:`TrustSettings`).

    ``sd`` (T,) [deg]: its per-frame uncertainty (None: unknown, then only the benchmark and the flags
    decide); ``flagged`` (T,) bool: its frames with a flag that concerns it. Frames where the angle is NaN
    do not count.
    """
    st = settings or TrustSettings()
    x = np.asarray(values, dtype=float)
    ok = np.isfinite(x)
    bench = benchmark_error(name)
    if not ok.any():
        return AngleVerdict(False, False, ("no frame has a value",), None, bench, bench, 1.0)
    reasons: list[str] = []
    countable = True
    if bench is not None and bench > st.max_benchmark_error_deg:
        reasons.append(f"one camera measures it poorly (about {bench:.0f} deg mean error in the benchmarks)")
        countable = bench <= st.max_count_benchmark_error_deg
    frac = float(np.mean(np.asarray(flagged, bool)[ok])) if flagged is not None else 0.0
    if frac > st.max_flagged:
        reasons.append(f"{100 * frac:.0f} % of its frames are flagged unreliable")
        countable = False
    sd_med = None
    if sd is not None:
        s = np.asarray(sd, dtype=float)
        have = ok & np.isfinite(s)
        if have.any():
            sd_med = float(np.median(s[have]))
            typical = float(np.percentile(s[have], 75))
            span = float(np.nanmax(x) - np.nanmin(x))
            if span < st.min_range_sd * sd_med:
                reasons.append(f"its range ({span:.0f} deg) is within what its uncertainty (sd {sd_med:.0f} deg) "
                               "alone produces: no movement beyond that is shown")
                countable = False
            if typical > st.max_sd_deg:
                reasons.append(f"its uncertainty in this recording is large (sd {typical:.0f} deg or more in a "
                               "quarter of the frames)")
                countable = countable and typical <= st.max_count_sd_deg
    known = [v for v in (sd_med, bench) if v is not None]
    return AngleVerdict(not reasons, countable, tuple(reasons), sd_med, bench, max(known) if known else None, frac)


def normal_range(angle: str) -> NormalRange | None:
    """Normal range of an angle name (``left_shoulder_flexion`` -> ``shoulder_flexion``), or None."""
    return NORMAL_RANGES.get(_family(angle))


# ---------------------------------------------------------------------------------------------- filtering
def fill_gaps(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x (T,) with non-finite samples linearly interpolated from their neighbours (ends held); returns
    (filled, mask of the samples filled). Needs at least one finite sample."""
    bad = ~np.isfinite(x)
    if not bad.any():
        return x.copy(), bad
    good = np.flatnonzero(~bad)
    y = x.copy()
    y[bad] = np.interp(np.flatnonzero(bad), good, x[good])
    return y, bad


def lowpass(x: np.ndarray, fs: float, cutoff: float = DEFAULT_CUTOFF_HZ, order: int = DEFAULT_ORDER
            ) -> np.ndarray:
    """Zero-lag Butterworth low-pass of x along axis 0 (forward-backward, ``sosfiltfilt``).

    ``order`` is the order of the designed filter (the forward-backward pass doubles the
    attenuation and has zero phase). NaNs are interpolated for filtering and put back.
    Graceful fallbacks (with a ``RuntimeWarning``): when ``cutoff >= fs / 2`` nothing can be
    removed and x is returned unchanged; signals shorter than the default padding use a shorter
    pad; signals of fewer than 4 finite samples are returned unchanged.

    Args:
        x: (T,) or (T, n) signal.
        fs: sampling rate [Hz]; cutoff: -3 dB frequency of the designed filter [Hz].
    """
    if not (math.isfinite(fs) and fs > 0):
        raise InvalidParameter(f"lowpass: sampling rate fs must be a positive number, got {fs}")
    if not (math.isfinite(cutoff) and cutoff > 0):
        raise InvalidParameter(f"lowpass: cutoff must be a positive frequency [Hz], got {cutoff}")
    if order < 1:
        raise InvalidParameter(f"lowpass: order must be >= 1, got {order}")
    x = np.asarray(x, dtype=float)
    if x.ndim == 2:
        return np.stack([lowpass(x[:, i], fs, cutoff, order) for i in range(x.shape[1])], axis=1) \
            if x.shape[1] else x.copy()
    if x.ndim != 1:
        raise ShapeError(f"lowpass: x must be (T,) or (T, n), got {x.shape}")
    if cutoff >= 0.5 * fs:
        warnings.warn(f"lowpass: cutoff {cutoff} Hz >= Nyquist {0.5 * fs} Hz (fs = {fs}); "
                      "signal not filtered",
                      RuntimeWarning, stacklevel=2)
        return x.copy()
    finite = np.isfinite(x)
    if finite.sum() < 4:
        return x.copy()
    y, bad = fill_gaps(x)
    sos = signal.butter(order, cutoff, btype="low", fs=fs, output="sos")
    default_pad = 3 * (2 * len(sos) + 1 - min((sos[:, 2] == 0).sum(), (sos[:, 5] == 0).sum()))
    padlen = min(default_pad, len(y) - 1)
    out = signal.sosfiltfilt(sos, y, padlen=padlen)
    out[bad] = np.nan
    return out


def filter_angles(angles: AngleSeries, fs: float | None = None, cutoff: float = DEFAULT_CUTOFF_HZ,
                  order: int = DEFAULT_ORDER) -> AngleSeries:
    """Low-pass every angle column (fs from the time column when None)."""
    fs = fs if fs is not None else sampling_rate(angles.time)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        vals = lowpass(angles.values, fs, cutoff, order)
    for w in caught[:1]:
        warnings.warn(str(w.message), RuntimeWarning, stacklevel=2)
    return angles.with_values(vals)


def sampling_rate(time: np.ndarray) -> float:
    """Frames per second from a time column [s] (median spacing)."""
    t = np.asarray(time, dtype=float)
    steps = np.diff(t)
    steps = steps[np.isfinite(steps)]  # a missing time stamp does not decide
    if not steps.size:
        raise InvalidParameter("cannot infer a sampling rate from fewer than 2 finite time stamps")
    dt = float(np.median(steps))
    if not dt > 0:
        raise InvalidParameter(f"time column is not increasing (median step {dt} s)")
    return 1.0 / dt


# ---------------------------------------------------------------------------------------------- repetitions
@dataclass(frozen=True)
class Repetition:
    """One repetition of a cyclic movement (angles in deg, times in s, speed in deg/s)."""

    index: int
    start_frame: int
    peak_frame: int
    end_frame: int
    start_time: float
    peak_time: float
    end_time: float
    duration: float
    min: float
    max: float
    excursion: float
    peak_speed: float


@dataclass(frozen=True)
class RepetitionSettings:
    """How repetitions are detected.

    Attributes:
        min_prominence: a repetition must move away from rest and back by at least this fraction
            of the signal's robust excursion (5th-95th percentile range).
        min_excursion_deg: ... and by at least this many degrees (rejects tracking noise on angles that
            are not exercised; lower it for patients with a small range).
        min_duration: minimum duration of one repetition [s] (onset to end).
        rest: ``"auto"`` (rest is the end of the range nearest to the median of the first and last
            0.25 s (at most 10 % of the samples): exercises start and end at rest), ``"low"`` or ``"high"``.
        hysteresis: a repetition counts once the angle has gone beyond the threshold (rest level + the
            larger of the two minima above) and ends only when it comes back within this fraction of
            that threshold from rest: a dip on the way (noise, a pause at the top) does not split it.
    """

    min_prominence: float = 0.4
    min_excursion_deg: float = 20.0
    min_duration: float = 0.5
    rest: str = "auto"
    hysteresis: float = 0.5

    def __post_init__(self) -> None:
        if not 0 < self.min_prominence <= 1:
            raise InvalidParameter(f"min_prominence must be in (0, 1], got {self.min_prominence}")
        if self.min_duration < 0 or self.min_excursion_deg < 0:
            raise InvalidParameter("min_duration and min_excursion_deg must be >= 0")
        if self.rest not in ("auto", "low", "high"):
            raise InvalidParameter(f"rest must be 'auto', 'low' or 'high', got {self.rest!r}")
        if not 0 <= self.hysteresis < 1:
            raise InvalidParameter(f"hysteresis must be in [0, 1), got {self.hysteresis}")


def detect_repetitions(x: np.ndarray, fs: float, settings: RepetitionSettings | None = None,
                       time: np.ndarray | None = None) -> list[Repetition]:
    """Repetitions of an angle trajectory x (T,) [deg] sampled at fs [Hz].

    A repetition goes from the rest level to a peak away from it and back. On the signal flipped so
    that excursions point up, with ``rest`` its rest-side level (5th percentile) and E its robust
    excursion (5th-95th percentile range), a Schmitt trigger finds the excursions: one starts when the
    angle rises above ``rest + h`` with h = max(min_prominence E, min_excursion_deg), and ends when it
    falls back below ``rest + hysteresis h``; a dip that stays above that (noise, a pause at the top)
    does not split it, and an angle that never clears h has none. Each excursion's peak is its
    maximum. Between consecutive peaks (and before the first / after the last) the rest-side extreme
    separates repetitions; a repetition starts where the angle leaves a band of :data:`ONSET_FRACTION`
    of its excursion around that extreme and ends where it re-enters it (movement onset and end):
    ``duration`` is end - start. Repetitions shorter than min_duration are dropped. min / max /
    excursion / peak speed (max |dx/dt|, central differences) use the samples between the two
    rest-side extremes. NaN samples are bridged linearly.
    """
    st = settings or RepetitionSettings()
    x = np.asarray(x, dtype=float)
    if x.ndim != 1:
        raise ShapeError(f"detect_repetitions: x must be (T,), got {x.shape}")
    t = np.arange(len(x)) / fs if time is None else np.asarray(time, dtype=float)
    y, _bad = fill_gaps(x) if np.isfinite(x).sum() >= 2 else (x, None)
    if len(x) < 3 or not np.isfinite(y).all():
        return []
    lo, hi = np.percentile(y, [5, 95])
    excursion = float(hi - lo)
    if st.rest == "auto":  # exercises start and end at rest: look at the first and last 0.25 s
        k = max(1, min(len(y) // 10, int(round(0.25 * fs))))
        ends = float(np.median(np.r_[y[:k], y[-k:]]))
        rest_high = (hi - ends) < (ends - lo)
    else:
        rest_high = st.rest == "high"
    z = -y if rest_high else y
    if excursion <= 0:
        return []
    rest = float(np.percentile(z, 5))
    h = max(st.min_prominence * excursion, st.min_excursion_deg)
    up, down = rest + h, rest + st.hysteresis * h
    peaks: list[int] = []
    start = None
    for i, v in enumerate(z):  # the Schmitt trigger
        if start is None and v > up:
            start = i
        elif start is not None and v < down:
            peaks.append(start + int(np.argmax(z[start:i])))
            start = None
    if not peaks:
        return []
    # rest-side extremes between peaks, then move each bound towards its peak while the signal stays
    # within ONSET_FRACTION of the repetition's excursion of that extreme (movement onset / end); an
    # excursion that never came back (still away at the end) has no end and is not a repetition
    lows = [int(np.argmin(z[: peaks[0] + 1]))]
    for a, b in zip(peaks[:-1], peaks[1:], strict=True):
        lows.append(int(a + np.argmin(z[a: b + 1])))
    lows.append(int(peaks[-1] + np.argmin(z[peaks[-1]:])))
    speed = np.abs(np.gradient(y, t))
    reps = []
    for i, p in enumerate(peaks):
        s0, e0 = lows[i], lows[i + 1]
        if z[p] - z[s0] < (1 - st.hysteresis) * h or z[p] - z[e0] < (1 - st.hysteresis) * h:
            continue  # did not start from, or come back toward, rest
        tol_s = ONSET_FRACTION * (z[p] - z[s0])
        tol_e = ONSET_FRACTION * (z[p] - z[e0])
        s = s0 + int(np.flatnonzero(z[s0: p + 1] > z[s0] + tol_s)[0]) - 1
        e = p + int(np.flatnonzero(z[p: e0 + 1] > z[e0] + tol_e)[-1]) + 1
        s, e = max(s, s0), min(e, e0)
        if t[e] - t[s] < st.min_duration:
            continue
        seg = y[s0: e0 + 1]  # extremes include the rest-side minimum on each side
        reps.append(Repetition(
            index=len(reps), start_frame=int(s), peak_frame=int(p), end_frame=int(e), start_time=float(t[s]),
            peak_time=float(t[p]), end_time=float(t[e]), duration=float(t[e] - t[s]), min=float(seg.min()),
            max=float(seg.max()), excursion=float(seg.max() - seg.min()),
            peak_speed=float(speed[s0: e0 + 1].max()),
        ))
    return reps


# ---------------------------------------------------------------------------------------------- session
@dataclass
class AngleSummary:
    """Session statistics of one angle (deg, s, deg/s)."""

    name: str
    min: float
    max: float
    range: float
    repetitions: list[Repetition] = field(default_factory=list)
    mean_excursion: float | None = None
    mean_duration: float | None = None
    max_peak_speed: float | None = None
    normal_low: float | None = None
    normal_high: float | None = None
    percent_of_normal_high: float | None = None
    percent_of_normal_low: float | None = None
    normal_source: str | None = None
    reliable: bool = True
    countable: bool = True
    reasons: list[str] = field(default_factory=list)
    sd_deg: float | None = None
    benchmark_error_deg: float | None = None
    expected_error_deg: float | None = None
    flagged: float = 0.0

    @property
    def count(self) -> int:
        """Number of repetitions."""
        return len(self.repetitions)


@dataclass
class Asymmetry:
    """Left/right comparison of one bilateral angle.

    ``symmetry_index`` = 100 (R - L) / (0.5 (R + L)) % of the range of motion (Robinson et al. 1987),
    positive when the right side moves more. Ranges use repetition excursions when both sides have
    repetitions (mean excursion), else the session range (max - min).
    """

    angle: str
    left: float
    right: float
    difference: float
    symmetry_index: float | None
    left_count: int
    right_count: int


@dataclass
class SessionSummary:
    """Per-angle summaries and left/right asymmetries of a session."""

    fps: float
    duration: float
    angles: dict[str, AngleSummary]
    asymmetry: list[Asymmetry]
    settings: dict[str, Any]

    def to_json(self) -> dict[str, Any]:
        """JSON-serialisable dict (repetitions as lists of dicts)."""
        out = asdict(self)
        for name, a in self.angles.items():
            out["angles"][name]["count"] = a.count
        return out


def summarize_angle(name: str, x: np.ndarray, fs: float, settings: RepetitionSettings | None = None,
                    time: np.ndarray | None = None, *, sd: np.ndarray | None = None,
                    flagged: np.ndarray | None = None, trust: TrustSettings | None = None) -> AngleSummary:
    """Range, repetitions and normal-range comparison of one angle trajectory [deg], with its verdict
    (:func:`judge_angle`, from its per-frame ``sd`` [deg] and ``flagged`` frames when given). Repetitions
    are counted only when the verdict says the angle is countable, and each must clear
    ``trust.min_rep_excursion_sd`` x the angle's median sd over it."""
    finite = np.isfinite(x)
    verdict = judge_angle(name, x, sd, flagged, trust)
    extra = {"reliable": verdict.reliable, "countable": verdict.countable, "reasons": list(verdict.reasons),
             "sd_deg": verdict.sd_deg,
             "benchmark_error_deg": verdict.benchmark_error_deg, "expected_error_deg": verdict.expected_error_deg,
             "flagged": verdict.flagged}
    if not finite.any():
        return AngleSummary(name, math.nan, math.nan, math.nan, **extra)
    lo, hi = float(np.nanmin(x)), float(np.nanmax(x))
    reps = detect_repetitions(x, fs, settings, time) if verdict.countable else []
    if reps and sd is not None:
        k = (trust or TrustSettings()).min_rep_excursion_sd
        s_arr = np.asarray(sd, dtype=float)
        kept = []
        for r in reps:
            w = s_arr[r.start_frame: r.end_frame + 1]
            w = w[np.isfinite(w)]
            if not w.size or r.excursion >= k * float(np.median(w)):
                kept.append(replace(r, index=len(kept)))
        reps = kept
    s = AngleSummary(name, lo, hi, hi - lo, reps, **extra)
    if reps:
        s.mean_excursion = float(np.mean([r.excursion for r in reps]))
        s.mean_duration = float(np.mean([r.duration for r in reps]))
        s.max_peak_speed = float(np.max([r.peak_speed for r in reps]))
    nr = normal_range(name)
    if nr is not None:
        s.normal_low, s.normal_high, s.normal_source = nr.low, nr.high, nr.source
        if nr.high:
            s.percent_of_normal_high = 100.0 * max(hi, 0.0) / nr.high
        if nr.low:
            s.percent_of_normal_low = 100.0 * max(-lo, 0.0) / -nr.low
    return s


def asymmetry(left: AngleSummary, right: AngleSummary, angle: str) -> Asymmetry:
    """Left/right asymmetry of one angle from two summaries."""
    if left.repetitions and right.repetitions:
        lv, rv = float(left.mean_excursion or 0.0), float(right.mean_excursion or 0.0)
    else:
        lv, rv = left.range, right.range
    mean = 0.5 * (lv + rv)
    si = 100.0 * (rv - lv) / mean if (math.isfinite(mean) and mean > 1e-9) else None
    return Asymmetry(angle, lv, rv, rv - lv, si, left.count, right.count)


#: Angles summarised by default (the clinically named ones; ISB plane/elevation are auxiliary).
SUMMARY_ANGLES: tuple[str, ...] = (
    "trunk_flexion", "trunk_lateral_bend", "trunk_rotation", "neck_flexion", "neck_lateral_bend",
    "neck_rotation",
    *(f"{s}_{a}" for s in SIDES for a in ("shoulder_flexion", "shoulder_abduction",
                                          "shoulder_internal_rotation", "elbow_flexion",
                                          "forearm_pronation")),
)


def session_summary(angles: AngleSeries, *, fps: float | None = None,
                    settings: RepetitionSettings | None = None, names: Sequence[str] | None = None,
                    extra_settings: Mapping[str, Any] | None = None, sd: AngleSeries | None = None,
                    flagged: Mapping[str, np.ndarray] | None = None, trust: TrustSettings | None = None
                    ) -> SessionSummary:
    """Summaries of the named angles (default :data:`SUMMARY_ANGLES`) and left/right asymmetry.

    ``sd``: the angles' per-frame uncertainty [deg] (same names), ``flagged``: angle -> (T,) bool frames
    flagged for it; both feed each angle's verdict (:func:`judge_angle`). The asymmetry compares only
    angles reliable on both sides.
    """
    fps = fps if fps is not None else sampling_rate(angles.time)
    st = settings or RepetitionSettings()
    trust = trust or TrustSettings()
    names = [n for n in (names or SUMMARY_ANGLES) if n in angles]
    summ = {n: summarize_angle(n, angles[n], fps, st, angles.time,
                               sd=sd[n] if sd is not None and n in sd else None,
                               flagged=(flagged or {}).get(n), trust=trust) for n in names}
    asym = []
    for n in names:
        if n.startswith("left_"):
            other = "right_" + n[5:]
            if other in summ and math.isfinite(summ[n].range) and math.isfinite(summ[other].range) \
                    and summ[n].reliable and summ[other].reliable:
                asym.append(asymmetry(summ[n], summ[other], n[5:]))
    duration = float(angles.time[-1] - angles.time[0]) if len(angles) else 0.0
    settings_out = {"repetitions": asdict(st), "trust": asdict(trust), **dict(extra_settings or {})}
    return SessionSummary(fps, duration, summ, asym, settings_out)
