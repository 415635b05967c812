"""How far each tracked frame can be trusted: a calibrated uncertainty per joint and reliability flags.

:class:`FrameReliability` is called once per frame by :func:`humim.pipeline.track_clip` with the
tracker's :class:`~humim.trackers.TrackStep` and the frame as the observation model prepared it
(:class:`~humim.observation.PreparedFrame`). It returns a :class:`FrameAssessment`:

* ``sd`` (nq,) [rad, or m for prismatic joints]: the uncertainty of the frame's joint values, from two
  sources added in quadrature (docs/trust.md says how both were calibrated):

  - the particles' spread (TrackStep ``sd``, the weighted standard deviation of their joint vectors),
    scaled by :attr:`ReliabilitySettings.particle_scale`: 25 particles under-represent the spread of
    the posterior;
  - what one camera cannot see (a Laplace approximation): with J the Jacobian of the keypoints'
    projections with respect to q (2K x nq, pinhole, at the estimate), 2-D errors of
    :attr:`ReliabilitySettings.sigma_px` pixels per keypoint and a prior P per joint of
    :attr:`ReliabilitySettings.prior_scale` x its range / sqrt(12) (the sd of a uniform distribution
    between its limits), the covariance (J^T J / sigma^2 + P^-2)^-1. A joint that moves the keypoints
    along the camera axis only (shoulder flexion of a hanging arm seen from the front) or not at all
    (forearm rotation) keeps about its prior: it is not observed. The prior is narrower than the whole
    range because the tracker keeps a joint that nothing observes near the pose it had;
  - how badly the frame is explained: :attr:`ReliabilitySettings.fit_deg_per_nat` degrees per nat that
    the best particle's log-likelihood falls below its running level (median of the last
    :attr:`ReliabilitySettings.level_seconds`). An arm the tracker has lost is far from where the
    local analysis above looks, and its frames are explained worse.

  The sum is at most the joint's prior. The constants were chosen by measurement on synthetic clips
  (``benchmarks/trust.py``): the truth within 2 sd of poses.csv's value in about 85-95 % of
  (frame, joint) pairs, with a median sd about twice the median error.

* ``flags``: why the frame is not reliable (empty: nothing against it), from :data:`FLAGS`:

  - ``no_person``: no person visible: the foreground mask nearly empty (an empty scene), or it fills
    far more than a person and nothing else says a person is there (a black or overexposed frame),
    or no 2-D detection in a clip that has detections while the likelihood falls far below its running
    level (an occlusion). Its pose is not presented: poses.csv has NaN there (the tracker's own
    estimate stays in poses_raw.csv), the exports and the report leave it out.
  - ``poor_fit``: the frame is explained far worse than usual: the best particle's log-likelihood more
    than :attr:`ReliabilitySettings.poor_fit_nats` below its running level. The tracker has lost the
    person or a limb (as after frames without the person, until it finds them again).
  - ``low_ess``: the particles' effective sample size below :attr:`ReliabilitySettings.min_ess` of
    their number: one particle explains the frame far better than the others (the filter is losing).
  - ``poor_mask``: the foreground mask matches the estimated body poorly (1 - Dice above
    :attr:`ReliabilitySettings.poor_mask`): a shadow, a lighting change, clothes like the background.
  - ``left_hand_lost`` / ``right_hand_lost``: the hand is not found: in a clip with detections the
    detector did not see that wrist, and the hand's own silhouette term is poor (most of its pixels
    outside the foreground), or, without detections, that silhouette term alone.
  - ``left_depth_motion`` / ``right_depth_motion``: the hand or elbow moves mainly along the camera axis,
    which one camera sees least.

The running levels (foreground size, likelihood) are medians over the last frames that were not
flagged ``no_person`` (:attr:`ReliabilitySettings.window` frames for the foreground, the last
:attr:`ReliabilitySettings.level_seconds` for the likelihood).
:meth:`FrameReliability.summary` counts the flags for summary.json.
"""

from __future__ import annotations

import math
import warnings
from collections import deque
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from .camera import Camera
from .exceptions import HumimWarning, InvalidParameter, check_numbers
from .export import FLAG_SEPARATOR as FLAG_SEPARATOR
from .skeleton import Skeleton

SIDES = ("left", "right")
#: Every flag a frame can carry, in the order they are written.
FLAGS: tuple[str, ...] = ("no_person", "poor_fit", "low_ess", "poor_mask", "left_hand_lost", "right_hand_lost",
                          "left_depth_motion", "right_depth_motion")
#: Flags that concern the whole body (the others concern one side's arm).
BODY_FLAGS: tuple[str, ...] = ("no_person", "poor_fit", "low_ess", "poor_mask")


def flags_for(angle_or_joint: str, flags: tuple[str, ...] | list[str]) -> list[str]:
    """The flags among ``flags`` that concern a clinical angle or joint: the whole-body ones, and those of
    its side (``left_...`` names get ``left_*`` flags; trunk and neck none of the arms')."""
    side = next((s for s in SIDES if angle_or_joint.startswith(s + "_")), None)
    return [f for f in flags if f in BODY_FLAGS or (side is not None and f.startswith(side + "_"))]


@dataclass(frozen=True)
class ReliabilitySettings:
    """Thresholds of the flags and constants of the uncertainty (see the module docstring).

    Attributes:
        sigma_px: 2-D error of a keypoint [px at the video's resolution] in the observability term.
        prior_scale: the observability term's prior, as a fraction of range / sqrt(12) [1].
        particle_scale: factor on the particles' spread [1].
        fit_deg_per_nat: uncertainty per nat of likelihood below its running level [deg / nat].
        level_seconds: the likelihood's running level is the median over this long [s].
        min_ess: ``low_ess`` below this fraction of the particle count [1].
        poor_mask: ``poor_mask`` above this silhouette mismatch 1 - Dice of the estimate [1].
        empty_foreground: ``no_person`` below this fraction of the running foreground size [1].
        flooded_foreground: the mask holds more than this multiple of the running foreground size [1].
        likelihood_drop: the best particle's log-likelihood this far below its running median,
            in units of its running spread (median absolute deviation, at least 1 nat) [1].
        poor_fit_nats: ``poor_fit`` when the likelihood is this far below its running level [nats].
        hand_background: a hand's silhouette term (fraction of its visible pixels outside the foreground)
            above this counts as not found [1].
        depth_speed: ``*_depth_motion`` when a hand or elbow moves faster than this along the camera axis
            [m/s] ...
        depth_fraction: ... and that is at least this fraction of its speed [1].
        window: frames of the running levels.
    """

    sigma_px: float = 4.0
    prior_scale: float = 0.4
    particle_scale: float = 2.0
    fit_deg_per_nat: float = 1.0
    level_seconds: float = 10.0
    min_ess: float = 0.1
    poor_mask: float = 0.35
    empty_foreground: float = 0.25
    flooded_foreground: float = 4.0
    likelihood_drop: float = 8.0
    poor_fit_nats: float = 30.0
    hand_background: float = 0.6
    depth_speed: float = 0.3
    depth_fraction: float = 0.8
    window: int = 30

    def __post_init__(self) -> None:
        check_numbers(self, ("sigma_px", "prior_scale", "particle_scale", "depth_speed", "likelihood_drop",
                             "flooded_foreground", "level_seconds", "poor_fit_nats"), positive=True)
        for name in ("min_ess", "poor_mask", "empty_foreground", "hand_background", "depth_fraction"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0 <= v <= 1):
                raise InvalidParameter(f"ReliabilitySettings.{name} must be in [0, 1], got {v!r}")
        if not (math.isfinite(self.fit_deg_per_nat) and self.fit_deg_per_nat >= 0):
            raise InvalidParameter(f"ReliabilitySettings.fit_deg_per_nat must be >= 0, got {self.fit_deg_per_nat!r}")
        if not (isinstance(self.window, int) and self.window >= 3):
            raise InvalidParameter(f"ReliabilitySettings.window must be an int >= 3, got {self.window!r}")


@dataclass(frozen=True)
class FrameAssessment:
    """One frame: joint uncertainty ``sd`` (nq,) [rad or m], the flags raised (from :data:`FLAGS`), and the
    measurements they were decided on (``details``: foreground ratio, likelihood drop, ESS fraction, ...)."""

    sd: np.ndarray
    flags: tuple[str, ...]
    details: dict[str, float] = field(default_factory=dict)

    @property
    def reliable(self) -> bool:
        """No flag raised."""
        return not self.flags


def prior_sd(skeleton: Skeleton, unbounded: float = 1.0) -> np.ndarray:
    """(nq,) sd of a uniform distribution between each joint's limits, range / sqrt(12) [rad or m];
    ``unbounded`` for a joint without finite limits (a free root's translation [m] or turn [rad])."""
    span = skeleton.upper - skeleton.lower
    return np.where(np.isfinite(span) & (span > 0), span / math.sqrt(12.0), unbounded)


def observability_sd(skeleton: Skeleton, camera: Camera | Sequence[Camera], q: np.ndarray, frame_ids: list[int],
                     sigma_px: float, prior: np.ndarray) -> np.ndarray:
    """(nq,) sd of q seen through ``camera`` (or several synchronised cameras, whose information adds) from the
    keypoints ``frame_ids`` with 2-D errors ``sigma_px`` [px]: the diagonal of (J^T J / sigma^2 +
    diag(prior)^-2)^-1, J (2K x nq per camera) the Jacobian of their pinhole projections at q (distortion left
    out). Points behind a camera give nothing."""
    placements, jac = skeleton.kinematics(q, frame_ids)
    rows = []
    for cam in [camera] if isinstance(camera, Camera) else list(camera):
        fx, fy = cam.K[0, 0], cam.K[1, 1]
        for m, J in zip(placements, jac, strict=True):
            p = cam.R @ m.translation + cam.t
            z = p[2]
            if z <= 0.05:
                continue
            d = np.array([[fx / z, 0.0, -fx * p[0] / z**2], [0.0, fy / z, -fy * p[1] / z**2]])
            rows.append(d @ cam.R @ J[:3])
    H = np.diag(1.0 / prior**2)
    if rows:
        A = np.concatenate(rows) / sigma_px
        H = H + A.T @ A
    try:
        cov = np.linalg.inv(H)
    except np.linalg.LinAlgError:  # pragma: no cover - H is positive definite by the prior
        return prior.copy()
    return np.sqrt(np.clip(np.diag(cov), 0.0, None))


class _Running:
    """Median and median absolute deviation of the last ``n`` values added."""

    def __init__(self, n: int) -> None:
        self.values: deque[float] = deque(maxlen=n)

    def add(self, v: float) -> None:
        if math.isfinite(v):
            self.values.append(v)

    @property
    def ready(self) -> bool:
        return len(self.values) >= 3

    def median(self) -> float:
        return float(np.median(self.values)) if self.values else math.nan

    def mad(self) -> float:
        if not self.values:
            return math.nan
        a = np.asarray(self.values)
        return float(np.median(np.abs(a - np.median(a))))


class FrameReliability:
    """Per-frame uncertainty and flags of a tracking run (see the module docstring).

    Args:
        skeleton: the tracked skeleton; camera: the video's camera (full resolution); with several views the
            reference view's (whose prepared frame and observation model are assessed).
        observation: the tracker's observation model (its per-limb terms at the estimate are read), or None
            (no mask or hand terms).
        n_particles: the tracker's particle count (for the ESS fraction).
        fps: the video's frame rate [Hz] (for speeds).
        detections: whether the clip has 2-D detections (a frame without one then says something).
        settings: :class:`ReliabilitySettings`.
        more_cameras: the further views' cameras (several synchronised views): the observability adds their
            information, and no ``*_depth_motion`` flag is raised (the views see the reference camera's axis).
    """

    def __init__(self, skeleton: Skeleton, camera: Camera, observation: Any, n_particles: int, fps: float, *,
                 detections: bool = False, settings: ReliabilitySettings | None = None,
                 more_cameras: Sequence[Camera] = ()) -> None:
        self.skeleton = skeleton
        self.camera = camera
        self.cameras = [camera, *more_cameras]
        self.observation = observation
        self.n_particles = max(int(n_particles), 1)
        self.fps = float(fps) if fps and math.isfinite(fps) and fps > 0 else 30.0
        self.detections = bool(detections)
        self.settings = settings or ReliabilitySettings()
        self.prior = prior_sd(skeleton)
        self.obs_prior = self.settings.prior_scale * self.prior
        names = list(skeleton.keypoints)
        self.frame_ids = [skeleton.frame_id(skeleton.keypoints[n]) for n in names]
        self._watch = {s: [names.index(k) for k in (f"{s}_hand", f"{s}_wrist", f"{s}_elbow") if k in names]
                       for s in SIDES}
        limb_names = list(getattr(observation, "limb_names", []) or [])
        self._hand_limbs = {s: [i for i, n in enumerate(limb_names) if n.startswith(f"{s}_hand")] for s in SIDES}
        ev = getattr(observation, "keypoints", None)
        model = list(getattr(ev, "model_names", []) or [])
        self._hand_det = {s: [model.index(k) for k in (f"{s}_wrist", f"{s}_hand") if k in model] for s in SIDES}
        self._fg = _Running(self.settings.window)
        self._logl = _Running(self.settings.window)  # the likelihood's level for no_person: recent frames
        self._level = _Running(max(3, round(self.settings.level_seconds * self.fps)))  # and for the fit term
        self._previous: deque[np.ndarray] = deque(maxlen=3)  # keypoints of the last frames (k, 3) [m]
        self.frames = 0
        self.counts = dict.fromkeys(FLAGS, 0)
        self.unreliable = 0
        self.no_person_runs: list[list[int]] = []
        self._last_frame = -2

    # ------------------------------------------------------------------ per frame
    def __call__(self, t: int, step: Any, prepared: Any, keypoints: np.ndarray) -> FrameAssessment:
        """Assess frame ``t``: the tracker's step (``q``, ``sd``, ``ess``, ``max_log_likelihood``), the prepared
        frame (``n_foreground``, ``has_mask``, ``keypoints``) and the estimate's keypoints (k, 3) [m, world]."""
        st = self.settings
        q = np.asarray(step.q, dtype=float)
        spread = np.zeros_like(q) if step.sd is None else np.nan_to_num(np.asarray(step.sd, dtype=float))
        obs_sd = observability_sd(self.skeleton, self.cameras, q, self.frame_ids, st.sigma_px, self.obs_prior)
        logl = float(step.max_log_likelihood)
        deficit = max(0.0, self._level.median() - logl) if self._level.ready else 0.0
        fit = math.radians(st.fit_deg_per_nat) * deficit
        sd = np.sqrt((st.particle_scale * spread) ** 2 + obs_sd**2 + fit**2)
        sd = np.minimum(sd, np.maximum(self.prior, st.particle_scale * spread))
        details: dict[str, float] = {"likelihood_deficit": deficit}
        flags: list[str] = []
        has_mask = bool(getattr(prepared, "has_mask", False))
        n_fg = float(getattr(prepared, "n_foreground", 0))
        frame_kp = getattr(prepared, "keypoints", None)
        n_det = int(getattr(frame_kp, "n_detected", 0) or 0)
        ess = float(step.ess) / self.n_particles
        details["ess_fraction"] = ess
        terms = self._terms(prepared, q)
        # no person: judged against the running levels of the frames with a person
        fg_ratio = n_fg / self._fg.median() if has_mask and self._fg.ready and self._fg.median() > 0 else 1.0
        drop = 0.0
        if self._logl.ready:
            drop = (self._logl.median() - logl) / max(1.4826 * self._logl.mad(), 1.0)
        details["foreground_ratio"], details["likelihood_drop"] = fg_ratio, drop
        no_detection = self.detections and n_det == 0
        empty = has_mask and fg_ratio < st.empty_foreground
        flooded = has_mask and fg_ratio > st.flooded_foreground and (no_detection or drop > st.likelihood_drop)
        occluded = no_detection and drop > st.likelihood_drop
        if empty or flooded or occluded:
            flags.append("no_person")
        elif deficit > st.poor_fit_nats:
            flags.append("poor_fit")
        if ess < st.min_ess:
            flags.append("low_ess")
        mismatch = terms.get("silhouette")
        if mismatch is not None and has_mask and "no_person" not in flags:
            details["silhouette_mismatch"] = mismatch
            if mismatch > st.poor_mask:
                flags.append("poor_mask")
        for s in SIDES:
            bg = terms.get(f"{s}_hand_background")
            if bg is not None:
                details[f"{s}_hand_background"] = bg
            poor = has_mask and bg is not None and bg > st.hand_background
            if self.detections and self._hand_det[s] and frame_kp is not None:
                seen = bool(np.any(np.asarray(frame_kp.weight)[self._hand_det[s]] > 0))
                lost = not seen and (poor or not has_mask)
            else:
                lost = poor
            if lost and "no_person" not in flags:
                flags.append(f"{s}_hand_lost")
        kp = np.asarray(keypoints, dtype=float)
        if self._previous and "no_person" not in flags and len(self.cameras) == 1:
            dt = len(self._previous) / self.fps
            v = (kp - self._previous[0]) / dt  # (k, 3) [m/s] over the last few frames
            along = v @ self.camera.axis
            for s in SIDES:
                idx = self._watch[s]
                if not idx:
                    continue
                speed = np.linalg.norm(v[idx], axis=1)
                depth = np.abs(along[idx])
                details[f"{s}_depth_speed"] = float(depth.max())
                if np.any((depth > st.depth_speed) & (depth >= st.depth_fraction * speed)):
                    flags.append(f"{s}_depth_motion")
        ordered = tuple(f for f in FLAGS if f in flags)
        self._record(t, ordered, n_fg if has_mask else math.nan, logl, kp)
        return FrameAssessment(sd, ordered, details)

    def _terms(self, prepared: Any, q: np.ndarray) -> dict[str, float]:
        """The estimate's silhouette mismatch and each hand's background term (fraction of the hand's
        visible pixels that are not foreground), from the observation model; {} without one."""
        obs = self.observation
        if obs is None or prepared is None or not hasattr(obs, "distances"):
            return {}
        try:
            d = obs.distances(prepared, q[None])
        except Exception:  # noqa: BLE001 - a diagnostic: never stop a run for it
            return {}
        out = {"silhouette": float(d["silhouette"][0])}
        vis = d["visible"][0]
        for s in SIDES:
            limbs = [i for i in self._hand_limbs[s] if vis[i] > 0.05]
            if limbs:
                out[f"{s}_hand_background"] = float(np.mean(d["background"][0][limbs] / np.maximum(vis[limbs],
                                                                                                  1e-9)))
        return out

    def _record(self, t: int, flags: tuple[str, ...], n_fg: float, logl: float, kp: np.ndarray) -> None:
        self.frames += 1
        self.unreliable += bool(flags)
        for f in flags:
            self.counts[f] += 1
        if "no_person" in flags:
            if self.no_person_runs and self._last_frame == t - 1 and self.no_person_runs[-1][1] == t - 1:
                self.no_person_runs[-1][1] = t
            else:
                self.no_person_runs.append([t, t])
                warnings.warn(f"frame {t}: no person visible (foreground, detections or likelihood say so): "
                              "its pose is not reported (NaN in poses.csv; the tracker's guess in poses_raw.csv); "
                              "counted in summary.json 'reliability'", HumimWarning, stacklevel=3)
            self._previous.clear()
        else:
            self._fg.add(n_fg)
            self._logl.add(logl)
            self._level.add(logl)
            self._previous.append(kp)
        self._last_frame = t

    # ------------------------------------------------------------------ run
    def summary(self) -> dict[str, Any]:
        """For summary.json: frames assessed, frames with any flag, frames per flag, the no-person runs
        ([first, last] frame indices) and the settings."""
        return {
            "frames": self.frames,
            "frames_flagged": self.unreliable,
            "flagged": dict(self.counts),
            "no_person_frames": self.counts["no_person"],
            "no_person_runs": [list(r) for r in self.no_person_runs],
            "settings": asdict(self.settings),
        }
