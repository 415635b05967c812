"""Smoothing a tracked sequence without lag: a Rauch-Tung-Striebel smoother per joint.

Each joint value is modelled as moving at constant velocity, disturbed by white acceleration noise of
spectral density ``accel**2`` [rad^2 s^-3] (the continuous white-noise acceleration model, Bar-Shalom,
Li & Kirubarajan 2001, sec. 6.2.2): with dt = 1 / fps,

    x = (angle, rate),  F = [[1, dt], [0, 1]],  Q = accel^2 [[dt^3 / 3, dt^2 / 2], [dt^2 / 2, dt]].

Each tracked frame is a measurement of the angle. A Kalman filter runs forward, the Rauch-Tung-Striebel
pass backward (Rauch, Tung & Striebel 1965; Särkkä, *Bayesian Filtering and Smoothing*, 2013, sec.
8.2): every frame's estimate uses the frames before and after it, so the result does not lag behind
the motion as a causal filter's would. Frames without a measurement (NaN: no person visible) are
bridged by the model.

The measurement noise is the jitter of the clip itself, per joint: the robust spread (1.4826 x the
median absolute deviation) of the tracked values' second differences over sqrt(6) (the second
difference of white noise of sd s has sd sqrt(6) s), larger by ``flagged_factor`` in frames flagged
``poor_fit``, ``low_ess`` or ``poor_mask``. Not the frame's uncertainty (:mod:`humim.reliability`): that one measures
the whole error, most of which lasts for many frames (depth taken wrongly, an arm configuration kept),
and smoothing with it over-smooths the joints one camera sees least (measured in
``benchmarks/trust.py``: on an elbow-flexion clip it raised the 3-D error from 64 to 68-95 mm, where this
noise gives 63-64 mm). ``accel`` was chosen by measurement (docs/trust.md): the jitter of the estimate
comes down to about the truth's while the 3-D error stays or improves.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from .exceptions import InvalidParameter, ShapeError, check_numbers

if TYPE_CHECKING:
    from .export import PoseTrack


@dataclass(frozen=True)
class SmoothingSettings:
    """How the estimate is smoothed.

    Attributes:
        method: ``"rts"`` (the smoother of this module) or ``"none"`` (poses.csv = the tracker's estimate).
        accel: acceleration noise [rad s^-1.5] (m s^-1.5 for prismatic joints): larger follows faster
            changes of rate and keeps more jitter.
        flagged_factor: the measurement noise is this many times larger in frames flagged ``poor_fit``,
            ``low_ess`` or ``poor_mask`` [1].
        rate_sd: prior uncertainty of the first frame's rate [rad/s].
        min_noise: smallest measurement noise used [rad]: a frame never counts as exact.
    """

    method: str = "rts"
    accel: float = 0.15
    flagged_factor: float = 3.0
    rate_sd: float = 2.0
    min_noise: float = 0.001

    def __post_init__(self) -> None:
        if self.method not in ("rts", "none"):
            raise InvalidParameter(f"smoothing method must be 'rts' or 'none', got {self.method!r}")
        check_numbers(self, ("accel", "rate_sd", "min_noise", "flagged_factor"), positive=True)


def jitter_noise(q: np.ndarray, floor: float = 0.0) -> np.ndarray:
    """(n,) frame-to-frame noise of rows q (T, n): 1.4826 x the median absolute deviation of the second
    differences, over sqrt(6) (NaN rows left out); at least ``floor``; ``floor`` where fewer than 3 rows."""
    q = np.asarray(q, dtype=float)
    d2 = np.diff(q, 2, axis=0)
    out = np.full(q.shape[1], float(floor))
    for j in range(q.shape[1]):
        d = d2[:, j][np.isfinite(d2[:, j])]
        if d.size:
            out[j] = max(floor, 1.4826 * float(np.median(np.abs(d - np.median(d)))) / math.sqrt(6.0))
    return out


def rts_smooth(z: np.ndarray, sd: np.ndarray, dt: float, accel: float | np.ndarray, *, rate_sd: float = 2.0
               ) -> tuple[np.ndarray, np.ndarray]:
    """Constant-velocity Rauch-Tung-Striebel smoothing of measurements z (T, n) with sd (T, n), each column
    on its own (see the module docstring). NaN in z (or a non-finite sd) is a frame without measurement.

    Args:
        z: (T, n) measured values; sd: (T, n) their standard deviations (> 0).
        dt: time step [s]; accel: acceleration noise (scalar or (n,)); rate_sd: first rate's prior sd.

    Returns:
        (x, x_sd): smoothed values (T, n) and their posterior standard deviations (T, n). Columns without
        any measurement are NaN.
    """
    z = np.asarray(z, dtype=float)
    sd = np.asarray(sd, dtype=float)
    if z.ndim != 2 or sd.shape != z.shape:
        raise ShapeError(f"rts_smooth: z and sd must both be (T, n), got {z.shape} and {sd.shape}")
    if not (math.isfinite(dt) and dt > 0):
        raise InvalidParameter(f"rts_smooth: dt must be a positive time step, got {dt}")
    T, n = z.shape
    out = np.full((T, n), np.nan)
    out_sd = np.full((T, n), np.nan)
    if T == 0 or n == 0:
        return out, out_sd
    q = np.broadcast_to(np.asarray(accel, dtype=float) ** 2, (n,))
    q11, q12, q22 = q * dt**3 / 3.0, q * dt**2 / 2.0, q * dt
    have = np.isfinite(z) & np.isfinite(sd) & (sd > 0)
    r = np.where(have, sd**2, np.inf)
    # forward Kalman filter; state (a, b) = (value, rate), covariance (p11, p12, p22), per column
    xf = np.empty((T, 2, n))
    Pf = np.empty((T, 3, n))
    xp = np.empty((T, 2, n))
    Pp = np.empty((T, 3, n))
    first = np.where(have.any(axis=0), have.argmax(axis=0), 0)
    a = np.where(have.any(axis=0), z[first, np.arange(n)], 0.0)
    b = np.zeros(n)
    p11 = np.where(have.any(axis=0), r[first, np.arange(n)], 1e6)
    p12 = np.zeros(n)
    p22 = np.full(n, rate_sd**2)
    for t in range(T):
        if t > 0:
            a, b = a + dt * b, b
            p11, p12, p22 = p11 + 2 * dt * p12 + dt**2 * p22 + q11, p12 + dt * p22 + q12, p22 + q22
        xp[t, 0], xp[t, 1] = a, b
        Pp[t, 0], Pp[t, 1], Pp[t, 2] = p11, p12, p22
        h = have[t]
        s = p11 + np.where(h, r[t], 1.0)
        k1 = np.where(h, p11 / s, 0.0)
        k2 = np.where(h, p12 / s, 0.0)
        innov = np.where(h, z[t] - a, 0.0)
        a, b = a + k1 * innov, b + k2 * innov
        p11, p12, p22 = (1 - k1) * p11, (1 - k1) * p12, p22 - k2 * p12
        xf[t, 0], xf[t, 1] = a, b
        Pf[t, 0], Pf[t, 1], Pf[t, 2] = p11, p12, p22
    # backward Rauch-Tung-Striebel pass
    xs = xf.copy()
    Ps = Pf.copy()
    for t in range(T - 2, -1, -1):
        f11, f12, f22 = Pf[t]
        n11, n12, n22 = Pp[t + 1]
        det = n11 * n22 - n12**2
        det = np.where(np.abs(det) > 1e-300, det, 1e-300)
        i11, i12, i22 = n22 / det, -n12 / det, n11 / det
        # C = Pf F^T Pp^-1, with Pf F^T = [[f11 + dt f12, f12], [f12 + dt f22, f22]]
        m11, m12, m21, m22 = f11 + dt * f12, f12, f12 + dt * f22, f22
        c11, c12 = m11 * i11 + m12 * i12, m11 * i12 + m12 * i22
        c21, c22 = m21 * i11 + m22 * i12, m21 * i12 + m22 * i22
        da, db = xs[t + 1, 0] - xp[t + 1, 0], xs[t + 1, 1] - xp[t + 1, 1]
        xs[t, 0] = xf[t, 0] + c11 * da + c12 * db
        xs[t, 1] = xf[t, 1] + c21 * da + c22 * db
        e11, e12, e22 = Ps[t + 1, 0] - n11, Ps[t + 1, 1] - n12, Ps[t + 1, 2] - n22
        # P = Pf + C (Ps' - Pp') C^T
        g11, g12 = c11 * e11 + c12 * e12, c11 * e12 + c12 * e22
        g21, g22 = c21 * e11 + c22 * e12, c21 * e12 + c22 * e22
        Ps[t, 0] = f11 + g11 * c11 + g12 * c12
        Ps[t, 1] = f12 + g11 * c21 + g12 * c22
        Ps[t, 2] = f22 + g21 * c21 + g22 * c22
    any_col = have.any(axis=0)
    out[:, any_col] = xs[:, 0, any_col]
    out_sd[:, any_col] = np.sqrt(np.clip(Ps[:, 0, any_col], 0.0, None))
    return out, out_sd


def smooth_track(track: PoseTrack, fps: float, settings: SmoothingSettings | None = None, *,
                 keypoints_of: Callable[[np.ndarray], np.ndarray] | None = None,
                 lower: np.ndarray | None = None, upper: np.ndarray | None = None,
                 hidden: np.ndarray | None = None, known: Sequence[int] = ()) -> PoseTrack:
    """The smoothed copy of a tracked :class:`~humim.export.PoseTrack`.

    q is smoothed joint by joint (:func:`rts_smooth`, the measurement noise from the track's own jitter:
    :func:`jitter_noise`, see the module docstring), clipped into [lower, upper]; the keypoints are the
    forward kinematics of the smoothed q (``keypoints_of(q) -> (k, 3)``; without it they stay the
    tracker's). ``sd`` stays the track's per-frame sd: the tracker's errors last for many frames, so
    averaging neighbours does not make the result more certain. Frames in ``hidden`` (T,) bool (default:
    those flagged ``no_person``) are not measurements and get NaN values, sd and keypoints; flags are kept.
    Frames whose index is in ``known`` (keyframes: poses given, the tracker restarted there) keep their
    values exactly, and the smoothed values around them meet them.
    """
    from .export import PoseTrack

    settings = settings or SmoothingSettings()
    T = len(track)
    hide = track.flagged("no_person") if hidden is None else np.asarray(hidden, bool).reshape(T)
    sd = None if track.sd is None else np.asarray(track.sd, dtype=float).copy()
    if settings.method == "none" or T < 3:
        q, kp = track.q.copy(), track.keypoints.copy()
    else:
        z = np.where(hide[:, None], np.nan, track.q)
        noise = np.tile(jitter_noise(z, settings.min_noise), (T, 1))
        flagged = track.flagged("low_ess") | track.flagged("poor_mask") | track.flagged("poor_fit")
        noise[flagged] *= settings.flagged_factor
        fixed = np.isin(track.frame, np.asarray(list(known), dtype=int)) & ~hide
        noise[fixed] = settings.min_noise * 1e-3
        q, _ = rts_smooth(z, noise, 1.0 / fps, settings.accel, rate_sd=settings.rate_sd)
        q = np.where(np.isfinite(q), q, track.q)  # a column never measured keeps what it has
        q[fixed] = track.q[fixed]
        if lower is not None and upper is not None:
            q = np.clip(q, lower, upper)
        kp = np.array([keypoints_of(qi) for qi in q]).reshape(track.keypoints.shape) if keypoints_of is not None \
            else track.keypoints.copy()
    q[hide] = np.nan
    kp[hide] = np.nan
    if sd is not None:
        sd[hide] = np.nan
    return PoseTrack(list(track.joint_names), list(track.keypoint_names), track.frame.copy(), track.time.copy(),
                     q, kp, sd=sd, flags=None if track.flags is None else list(track.flags))


@dataclass(frozen=True)
class KeypointGuard:
    """Smoothing as much as the tracked keypoints allow (:func:`smooth_within`).

    Attributes:
        ladder: acceleration noises tried in order, most smoothing first [rad s^-1.5] (``SmoothingSettings.accel``).
        tolerance: the first one whose smoothed keypoints stay within this many times the keypoints' own
            frame-to-frame noise of the tracked ones (median over frames and keypoints) is used [1].
    """

    ladder: tuple[float, ...] = (0.5, 2.0, 8.0, 32.0)
    tolerance: float = 3.0

    def __post_init__(self) -> None:
        ladder = tuple(self.ladder)
        if not ladder or any(not (isinstance(a, int | float) and math.isfinite(a) and a > 0) for a in ladder):
            raise InvalidParameter(f"KeypointGuard.ladder must be accelerations > 0, got {self.ladder!r}")
        object.__setattr__(self, "ladder", ladder)
        check_numbers(self, ("tolerance",), positive=True)


@dataclass(frozen=True)
class GuardedSmoothing:
    """What :func:`smooth_within` chose: the settings used, the smoothed keypoints' median distance from the
    tracked ones and the keypoints' frame-to-frame noise [m], and each tried acceleration's distance [m]."""

    settings: SmoothingSettings
    deviation: float
    keypoint_noise: float
    tried: tuple[tuple[float, float], ...]

    def to_dict(self) -> dict[str, object]:
        """For summary.json: the settings, and the choice in millimetres."""
        return {**asdict(self.settings), "keypoint_deviation_mm": round(1000 * self.deviation, 2),
                "keypoint_noise_mm": round(1000 * self.keypoint_noise, 2),
                "tried": [{"accel": a, "keypoint_deviation_mm": round(1000 * d, 2)} for a, d in self.tried]}


def smooth_within(track: PoseTrack, fps: float, guard: KeypointGuard | None = None,
                  settings: SmoothingSettings | None = None, *, keypoints_of: Callable[[np.ndarray], np.ndarray],
                  lower: np.ndarray | None = None, upper: np.ndarray | None = None,
                  hidden: np.ndarray | None = None, known: Sequence[int] = ()) -> tuple[PoseTrack, GuardedSmoothing]:
    """:func:`smooth_track` with the most smoothing (the first of ``guard.ladder``) whose keypoints (the forward
    kinematics of the smoothed q) stay near the tracked ones: median distance at most ``guard.tolerance`` times
    the tracked keypoints' own frame-to-frame noise (:func:`jitter_noise` of their coordinates, median) [m].

    For tracks whose keypoints are measured well (several views, depth): smoothing joint by joint averages the
    tracker's frame-to-frame choices among configurations that place the keypoints alike (a free root turned one
    way and the trunk the other), and the average places them elsewhere; so does a lag behind fast motion. The
    last of the ladder is used when none qualifies. ``settings``: the other smoothing settings (its ``accel`` is
    replaced). Returns the smoothed track and the choice.
    """
    guard = guard or KeypointGuard()
    settings = settings or SmoothingSettings()
    T = len(track)
    hide = track.flagged("no_person") if hidden is None else np.asarray(hidden, bool).reshape(T)
    tracked = np.asarray(track.keypoints, dtype=float)[~hide]
    noise = float(np.median(jitter_noise(tracked.reshape(len(tracked), -1)))) if len(tracked) >= 3 else 0.0
    tried: list[tuple[float, float]] = []
    out = track
    used = settings
    for accel in guard.ladder:
        used = replace(settings, accel=float(accel))
        out = smooth_track(track, fps, used, keypoints_of=keypoints_of, lower=lower, upper=upper, hidden=hidden,
                           known=known)
        d = np.linalg.norm(np.asarray(out.keypoints, dtype=float)[~hide] - tracked, axis=-1)
        dev = float(np.nanmedian(d)) if np.isfinite(d).any() else 0.0
        tried.append((float(accel), dev))
        if dev <= guard.tolerance * noise:
            break
    return out, GuardedSmoothing(used, tried[-1][1] if tried else 0.0, noise, tuple(tried))
