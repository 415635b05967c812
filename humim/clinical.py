"""Signal processing and clinical summaries of joint angles: filtering, repetitions, asymmetry, norms.

* :func:`lowpass`: zero-lag Butterworth low-pass (``scipy.signal.sosfiltfilt``), NaN-tolerant,
  falling back gracefully on short signals or when the cutoff is above the Nyquist frequency.
* :func:`detect_repetitions`: repetitions of a cyclic exercise as excursions away from the rest
  level, found with :func:`scipy.signal.find_peaks` using a prominence relative to the signal's
  robust excursion and a minimum duration.
* :func:`session_summary`: per-angle repetition statistics, left/right asymmetry and comparison
  with published normal adult ranges (:data:`NORMAL_RANGES`).

All angles in degrees, times in seconds, angular speeds in deg/s.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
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


def normal_range(angle: str) -> NormalRange | None:
    """Normal range of an angle name (``left_shoulder_flexion`` -> ``shoulder_flexion``), or None."""
    for s in SIDES:
        if angle.startswith(s + "_"):
            angle = angle[len(s) + 1:]
    return NORMAL_RANGES.get(angle)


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
    """

    min_prominence: float = 0.4
    min_excursion_deg: float = 20.0
    min_duration: float = 0.5
    rest: str = "auto"

    def __post_init__(self) -> None:
        if not 0 < self.min_prominence <= 1:
            raise InvalidParameter(f"min_prominence must be in (0, 1], got {self.min_prominence}")
        if self.min_duration < 0 or self.min_excursion_deg < 0:
            raise InvalidParameter("min_duration and min_excursion_deg must be >= 0")
        if self.rest not in ("auto", "low", "high"):
            raise InvalidParameter(f"rest must be 'auto', 'low' or 'high', got {self.rest!r}")


def detect_repetitions(x: np.ndarray, fs: float, settings: RepetitionSettings | None = None,
                       time: np.ndarray | None = None) -> list[Repetition]:
    """Repetitions of an angle trajectory x (T,) [deg] sampled at fs [Hz].

    A repetition goes from the rest level to a peak away from it and back. Peaks are found on the
    signal flipped so that excursions point up, with prominence >= max(min_prominence x robust
    excursion, min_excursion_deg). Between consecutive peaks (and before the first / after the
    last) the rest-side extreme separates repetitions; a repetition starts where the angle leaves a
    band of :data:`ONSET_FRACTION` of its excursion around that extreme and ends where it re-enters
    it (movement onset and end): ``duration`` is end - start. Repetitions shorter than min_duration
    are dropped. min / max / excursion / peak speed (max |dx/dt|, central differences) use the
    samples between the two rest-side extremes.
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
    prom = max(st.min_prominence * excursion, st.min_excursion_deg)
    peaks, _ = signal.find_peaks(z, prominence=prom)
    if len(peaks) == 0:
        return []
    # rest-side extremes between peaks, then move each bound towards its peak while the signal stays
    # within ONSET_FRACTION of the repetition's excursion of that extreme (movement onset / end)
    lows = [int(np.argmin(z[: peaks[0] + 1]))]
    for a, b in zip(peaks[:-1], peaks[1:], strict=True):
        lows.append(int(a + np.argmin(z[a: b + 1])))
    lows.append(int(peaks[-1] + np.argmin(z[peaks[-1]:])))
    speed = np.abs(np.gradient(y, t))
    reps = []
    for i, p in enumerate(peaks):
        s0, e0 = lows[i], lows[i + 1]
        if z[p] - z[s0] < prom or z[p] - z[e0] < prom:  # both sides must come back towards rest
            continue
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
                    time: np.ndarray | None = None) -> AngleSummary:
    """Range, repetitions and normal-range comparison of one angle trajectory [deg]."""
    finite = np.isfinite(x)
    if not finite.any():
        return AngleSummary(name, math.nan, math.nan, math.nan)
    lo, hi = float(np.nanmin(x)), float(np.nanmax(x))
    reps = detect_repetitions(x, fs, settings, time)
    s = AngleSummary(name, lo, hi, hi - lo, reps)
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
                    extra_settings: Mapping[str, Any] | None = None) -> SessionSummary:
    """Summaries of the named angles (default :data:`SUMMARY_ANGLES`) and left/right asymmetry."""
    fps = fps if fps is not None else sampling_rate(angles.time)
    st = settings or RepetitionSettings()
    names = [n for n in (names or SUMMARY_ANGLES) if n in angles]
    summ = {n: summarize_angle(n, angles[n], fps, st, angles.time) for n in names}
    asym = []
    for n in names:
        if n.startswith("left_"):
            other = "right_" + n[5:]
            if other in summ and math.isfinite(summ[n].range) and math.isfinite(summ[other].range):
                asym.append(asymmetry(summ[n], summ[other], n[5:]))
    duration = float(angles.time[-1] - angles.time[0]) if len(angles) else 0.0
    settings_out = {"repetitions": asdict(st), **dict(extra_settings or {})}
    return SessionSummary(fps, duration, summ, asym, settings_out)
