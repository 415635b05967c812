"""Particle-filter trackers: full-pose (state = joint angles) and end-effector (state = head/hand positions).

Both wire the generic :mod:`humim.filter` to the skeleton, the IK solver, the motion model and
the observation model; they know nothing of files (see :mod:`humim.pipeline` for clips).

Full-pose tracker
    state s = q (N, nq) [rad]; motion: second-order extrapolation (Eq. 7 of Engell-Nørregård et
    al. 2009) plus Gaussian noise, clamped to the joint limits; weight = p(I | q).
End-effector tracker
    state s = positions of the skeleton's end-effectors (N, 3E) [m] (E = 3 for head and hands),
    expressed in the camera frame (x right, y down, z depth) so that the motion noise can be
    smaller along the poorly observed depth axis; motion: Eq. 7 in that space. Each particle keeps
    its own joint vector, which warm-starts its IK solve and pulls the free joints toward it (a
    posture goal), so a particle stays on one IK branch (elbow up or down) from frame to frame;
    the state is then replaced by the end-effector positions the IK actually reached (within the
    joint limits); weight = p(I | q_IK). Data-driven moves (``detection_fraction``): some particles'
    hands jump to hand-coloured blobs of the frame, at their own depth, so that a fast hand that
    escaped the particles is found again. Optional depth weighting: position goals get weight
    ``depth_weight`` along the camera's optical axis (monocular depth is poorly observed), 1 across.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from .camera import Camera
from .exceptions import InvalidParameter
from .filter import FilterOptions, ParticleFilter, Particles
from .ik import IKOptions, IKSolver, LineGoal, PositionGoal, PostureGoal
from .motion import SecondOrderMotion
from .skeleton import Skeleton

EE_ROLES = ("head", "left_hand", "right_hand")
#: The end-effector tracker's extra role for a free root: the pelvis (the root link) is tracked beside them.
ROOT_ROLE = "pelvis"
#: A particle whose end-effector projects within this many σ of its detection does not jump to it.
_JUMP_GATE = 3.0
#: A particle whose end-effector is within this distance [m] of its keypoint located in 3-D does not jump to it.
_POINT_GATE = 0.03
#: IK weight of an elbow's goal at its located 3-D point, relative to the end-effectors' 1 (detectors place
#: the elbow a few cm from the model's joint: a weaker pull than the hand's).
_ELBOW_POINT_WEIGHT = 0.3


class ImageObservation(Protocol):
    """What a tracker needs of an observation model (an image likelihood over joint vectors; not the
    filter's generic :class:`humim.filter.Observation`).

    The end-effector tracker also uses ``colour_blobs(prepared, limbs, max_blobs=...)`` (see
    :meth:`humim.observation.ObservationModel.colour_blobs`) when the model has it.
    """

    def prepare(self, image: np.ndarray, keypoints: object | None = None) -> object: ...

    def log_likelihood(self, image: object, Q: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class InitRefinement:
    """Refinement of the initial pose on the first frame, before the appearance model is learned.

    init.json is rarely exact for a real person, and the tracker both starts and learns every limb's
    colour and texture model at that pose. So the pose is first searched that best explains the
    first frame's foreground silhouette (the observation's background terms, which need no
    appearance model), under a Gaussian prior around init.json:

        E(q) = -log p_silhouette(I_0 | q) + 1/2 sum_j ((q_j - q_init,j) / prior_sigma)^2   [nats]

    by a partitioned random search: per iteration and joint group (the head's chain, each hand's
    arm, the other joints; all joints at once for a skeleton without those end-effectors),
    ``candidates`` perturbations of the group's joints with a step decreasing geometrically from
    ``step`` to ``final_step`` [rad], keeping the best. The result replaces init.json's pose only
    when it lowers E by more than ``min_gain`` nats and, for an observation model that reports its
    silhouette mismatch d_S = 1 - Dice (:meth:`~humim.observation.ObservationModel.distances`),
    lowers d_S by at least the fraction ``min_mismatch_reduction``.

    Measured on the first frames of synthetic clips: an exact init gains 0.1-2.4 nats (the
    silhouette model is not the rendered body); 0.05-0.2 rad of noise on every joint of init.json
    gains 12-88 nats, taking d_S from 0.16-0.40 to 0.09-0.12 (a reduction of 30-77 %). A foreground
    mask that does not show the person alone also "gains" 2.6-7.4 nats, by pulling limbs onto what
    it shows: an object beside the arm missing from background.png, the person's shadow on the wall,
    a background.png from a camera moved by 6 px or 2.5x darker than the video, a dim scene or
    clothes of the background's colour. d_S stays at 0.18-0.82 there and falls by 2-15 % only, so
    the second test refuses these, which the tracker would otherwise carry through the clip (the
    appearance models are learned at the pose found: 100-370 mm instead of 60-150 mm). Without
    background.png (a completed median) the mask is imperfect too: d_S falls by 6-16 % on an
    exact init and by 14-29 % on a 0.1 rad one, which is then refined only on some clips.

    Attributes:
        iterations: search iterations (0 disables the refinement).
        candidates: perturbations per iteration and joint group.
        step, final_step: first and last perturbation size [rad].
        prior_sigma: how far init.json may be off, per joint [rad].
        min_gain: least improvement of E [nats] for the refined pose to be used.
        min_mismatch_reduction: least relative decrease of the silhouette mismatch d_S for it to be
            used (0 disables this test).
    """

    iterations: int = 20
    candidates: int = 32
    step: float = 0.25
    final_step: float = 0.02
    prior_sigma: float = 0.2
    min_gain: float = 3.0
    min_mismatch_reduction: float = 0.2

    def __post_init__(self) -> None:
        for name in ("iterations", "candidates"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < (0 if name == "iterations" else 1):
                raise InvalidParameter(f"InitRefinement.{name} must be an int >= {0 if name == 'iterations' else 1}, "
                                       f"got {v!r}")
        for name in ("step", "final_step", "prior_sigma"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InvalidParameter(f"InitRefinement.{name} must be finite and > 0 [rad], got {v!r}")
        if not (np.isfinite(self.min_gain) and self.min_gain >= 0):
            raise InvalidParameter(f"InitRefinement.min_gain must be finite and >= 0 [nats], got {self.min_gain!r}")
        if not 0 <= self.min_mismatch_reduction < 1:
            raise InvalidParameter("InitRefinement.min_mismatch_reduction must be in [0, 1), got "
                                   f"{self.min_mismatch_reduction!r}")


@dataclass(frozen=True)
class InitRefinementResult:
    """What :func:`refine_initial_pose` did: the pose to start from (nq,) [rad], whether it differs
    from init.json's, the energy decrease found [nats], the joints' rms change [deg], the silhouette
    mismatch d_S = 1 - Dice at init.json's pose and at the pose found (NaN when the observation
    model does not report it), and why the pose found was not used ("" when it was)."""

    q: np.ndarray
    applied: bool
    gain: float
    joint_change_deg: float
    mismatch_before: float = float("nan")
    mismatch_after: float = float("nan")
    reason: str = ""

    def to_dict(self) -> dict[str, float | bool | str]:
        """JSON-friendly summary (for summary.json)."""
        return {"applied": self.applied, "gain_nats": self.gain, "joint_change_rms_deg": self.joint_change_deg,
                "silhouette_mismatch_before": self.mismatch_before, "silhouette_mismatch_after": self.mismatch_after,
                "not_applied_because": self.reason}


def body_chains(skeleton: Skeleton, head_frame: int, hand_frames: Sequence[int]) -> tuple[np.ndarray, list[np.ndarray]]:
    """Joint indices (in q order) of the head's chain (root to head frame) and of each hand's arm
    (the joints that move that hand frame but not the head: clavicle to wrist on the default model),
    each from the root outward. Frames are Pinocchio frame ids."""
    model = skeleton.model

    def idx(js: Iterable[int]) -> np.ndarray:
        return np.array([skeleton.joint_index(model.names[j]) for j in js], dtype=int)

    head_joint = model.frames[head_frame].parentJoint
    head_support = [j for j in model.supports[head_joint] if j > 0]
    arms = [idx(j for j in model.supports[model.frames[f].parentJoint] if j > 0 and j not in head_support)
            for f in hand_frames]
    return idx(head_support), arms


def refine_initial_pose(skeleton: Skeleton, silhouette: ImageObservation, image: object, q_init: np.ndarray,
                        settings: InitRefinement, rng: np.random.Generator) -> InitRefinementResult:
    """Search the pose near ``q_init`` (nq,) [rad] that best explains ``image``'s silhouette (a frame, or
    one the observation prepared, e.g. with its 2-D detections and masks).

    ``silhouette`` is an observation model whose log-likelihood has no appearance terms (the pipeline
    passes an :class:`~humim.observation.ObservationModel` with α_C = α_T = 0), so that the search
    does not depend on histograms learned at the pose being corrected. See :class:`InitRefinement`.
    """
    q0 = skeleton.clamp(skeleton.check_q(q_init, "initial pose"))
    if settings.iterations == 0:
        return InitRefinementResult(q0, False, 0.0, 0.0)
    prepared = silhouette.prepare(image)
    try:
        fids = skeleton.frame_ids(skeleton.require_end_effectors(EE_ROLES))
        head, arms = body_chains(skeleton, fids[0], fids[1:])
        groups = [g for g in (head, *arms) if g.size]
        used = np.concatenate(groups) if groups else np.zeros(0, dtype=int)
        others = np.setdiff1d(np.arange(skeleton.nq), used)
        if others.size:
            groups.append(others)
    except InvalidParameter:  # no head/hand roles: one group of every joint
        groups = [np.arange(skeleton.nq)]

    def energy(Q: np.ndarray) -> np.ndarray:
        return -silhouette.log_likelihood(prepared, Q) + 0.5 * np.sum(((Q - q0) / settings.prior_sigma) ** 2, axis=1)

    q = q0.copy()
    e0 = e = float(energy(q[None])[0])
    n_it, M = settings.iterations, settings.candidates
    for it in range(n_it):
        step = settings.step * (settings.final_step / settings.step) ** (it / max(n_it - 1, 1))
        for g in groups:
            C = np.repeat(q[None], M, axis=0)
            C[:, g] += step * rng.standard_normal((M, g.size))
            C = skeleton.clamp(C)
            E = energy(C)
            j = int(np.argmin(E))
            if E[j] < e:
                q, e = C[j], float(E[j])
    gain = e0 - e
    d_before = d_after = float("nan")
    if hasattr(silhouette, "distances"):
        d = silhouette.distances(prepared, np.stack([q0, q]))["silhouette"]
        d_before, d_after = float(d[0]), float(d[1])
    if not gain > settings.min_gain:
        return InitRefinementResult(q0, False, gain, 0.0, d_before, d_after,
                                    f"gain {gain:.1f} nats <= {settings.min_gain:g}")
    reduction = 1.0 - d_after / d_before if d_before > 0 else 0.0
    if np.isfinite(d_before) and reduction < settings.min_mismatch_reduction:
        return InitRefinementResult(
            q0, False, gain, 0.0, d_before, d_after,
            f"it explains the foreground mask only {100 * reduction:.0f} % better (1 - Dice {d_before:.2f} -> "
            f"{d_after:.2f}): a mask that does not show the person alone (shadow, object not in background.png, "
            "exposure, camera moved) is likelier than an init.json that is off")
    return InitRefinementResult(q, True, gain, float(np.degrees(np.sqrt(np.mean((q - q0) ** 2)))), d_before,
                                d_after)


@dataclass(frozen=True)
class TrackerSettings:
    """Settings shared by both trackers.

    Attributes:
        n_particles: number of particles.
        seed: random seed (same seed, same result).
        joint_sigma: full-pose motion noise per frame [rad] (all joints), scaled per joint by
            ``joint_sigma_scale`` (name -> factor).
        ee_sigma: end-effector motion noise per frame [m] across the camera's optical axis.
        ee_depth_sigma: end-effector motion noise per frame [m] along the optical axis (depth is
            poorly observed by one camera: smaller noise keeps particles from drifting in depth).
        root_sigma: motion noise per frame [m] of a free root's pelvis (end-effector tracker), in all three
            axes: the whole body's image size shows its depth, and a person stepping toward the camera
            moves 1-2 cm a frame at 15 frames/s (with ``ee_depth_sigma`` the tracker lagged a 0.6 m step
            toward the camera by 0.37 m).
        velocity_damping: factor on the extrapolated velocity in Eq. 7 (1 = pure Eq. 7).
        posture_weight: IK pull toward each particle's previous joint vector (end-effector tracker)
            [1/rad^2, relative to position goals of weight 1 per m^2].
        rest_weight: IK pull toward the rest pose (a weak prior against implausible drift).
        ee_joint_sigma: end-effector tracker: noise [rad] added to each particle's previous joint vector
            before its IK solve (warm start and posture reference), so that the joints the
            end-effector goals leave free (the elbow's swivel about the shoulder-hand axis, the trunk
            versus neck split) are explored too. Default 0.05; ``benchmarks/tracking_suite.py``
            (EE-25, five clips, 4 seeds, without the hand jumps): mean 3-D error 246 -> 221 mm, 2-D
            23 -> 20 px against 0 (better on three clips, worse by ~10 mm on two). 0.03 and 0.08
            were worse than 0.05 on the benchmark clip, 0.15 much worse.
        depth_weight: IK goal weight along the camera's optical axis (1 = isotropic; < 1 = the
            paper's depth weighting). Note: the IK stops once every goal is within its 1 mm
            tolerance in all three axes, so for reachable targets the weight shapes only the path of
            the solve, not its end point; it matters where goals conflict (unreachable targets).
        detection_fraction: end-effector tracker: fraction of the particles whose hand, in the round
            that moves that hand, jumps to a colour blob of the frame that looks like the hands'
            model (:meth:`ObservationModel.colour_blobs`) instead of following Eq. 7: the hand goes
            to the point of the blob's camera ray nearest its proposed position (so it keeps its
            depth), or re-lifts its arm onto that ray (``jump_from_rest``), and starts again with zero
            velocity; IK follows, and the likelihood judges it.
            The motion model is then a mixture (smooth motion, or a jump to an image detection),
            so weights stay the likelihood alone. It lets the filter recover a fast hand that
            escaped the particles. 0 disables it; blobs near the particle's head or its other
            hand are skipped. ``benchmarks/tracking_suite.py`` (EE-25, five clips, mean of the
            per-clip medians): at 0.2 without the re-lift (``jump_from_rest`` = 0), 2-D error 20.3
            -> 9.0 px and 3-D error 221 -> 168 mm against 0 (4 seeds); with the re-lift, 0.3 against
            0.2 gives 120 vs 123 mm and 6.9 vs 7.1 px (8 seeds; 0.5: 122 mm, 6.7 px on 4 seeds).
        keypoint_fraction: end-effector tracker: fraction of the particles whose end-effector jumps to the
            camera ray of its 2-D detection (when the frame has one; the colour blobs are used where it has
            none; :meth:`EndEffectorTracker._keypoint_jumps`). A hand that jumps so, with its elbow detected
            too, goes onto both rays from the particle's own arm (the IK keeps its configuration), or with
            probability ``keypoint_from_rest`` from the rest pose's arm. None (default): decided by
            :func:`humim.pipeline.track_clip`, ``detection_fraction`` when the clip has no background
            image, else 0. Measured (docs/experiments.md): on a synthetic clip with its background.png and
            exact 2-D keypoints they cost 30 mm; without a background plate they let a plain video's arms
            raised overhead be followed (shoulder elevation 97 deg without them, 159-163 with, truth 150),
            and on the real footage their effect is within the seed-to-seed spread.
        jump_from_rest: end-effector tracker: fraction of those hand jumps that re-lift the arm from
            the image instead of keeping the particle's depth and arm: the hand goes onto the blob's
            camera ray at whatever depth the IK reaches with that arm's joints started from, and
            pulled toward, the rest pose (:meth:`Skeleton.rest`; the other joints as before). A
            particle that has drifted into a wrong arm configuration (a hand too near the camera, an
            arm pointed at the lens) keeps it when only its hand is moved sideways; the re-lift
            proposes the natural arm for the detected hand, and the likelihood judges it.
            ``benchmarks/tracking_suite.py`` (EE-25, five clips, 8 seeds, ``detection_fraction``
            0.2): 3-D error 169 -> 123 mm and 2-D error 9.0 -> 7.1 px against 0; on the tracking
            benchmark's clip 145 -> 84 mm. 1 gave the same 3-D error and 7.7 px.
        init_refinement: :class:`InitRefinement` of init.json's pose on the first frame (by
            :func:`humim.pipeline.track_clip`; ``InitRefinement(iterations=0)`` turns it off).
        estimate: "mean" (weighted mean of the joint vectors) or "map" (maximum-weight particle).
        resampling: resampling scheme name; ess_threshold: resample when ESS < threshold * N.
        ik: IK options for the end-effector tracker.
        batch_ik: end-effector tracker: each round's solves of all particles in one
            :meth:`~humim.ik.IKSolver.solve_batch` (the same answers within the IK tolerance as one
            :meth:`~humim.ik.IKSolver.solve` per particle, which ``False`` selects; faster).
        layers: weighing rounds per frame; each extra round resamples and jitters the particles with
            the motion noise times ``layer_decay ** round`` (annealed search, as Deutscher et al. 2000);
            costs ``layers`` times the likelihood and IK work.
        partitioned: end-effector tracker: partitioned sampling (MacCormick & Isard 2000). The motion
            step extrapolates every end-effector but adds noise to the first only; each further round
            (one per end-effector, so at least 3 rounds) moves one other end-effector, re-weighs and
            resamples. A particle good for the left hand and one good for the right hand then no
            longer compete as wholes: measured on synthetic clips it halves the 2-D error at 25
            particles (and costs 3x the IK and likelihood work).
        track_elbows: end-effector tracker: the elbows are end-effectors too (state 3 (E + 2)): each moves
            with its hand, in the hand's round of the partitioned sampling (no extra round), and is an IK
            position goal, so the arm's configuration (elbow flexion, the swivel about the shoulder-hand axis)
            is searched, not left to the IK's minimal joint change. For several views or depth, which see
            the elbow. None (default): off, except in :func:`humim.pipeline.track_views` with several views or
            depth (``benchmarks/views.py``).
    """

    n_particles: int = 25
    seed: int = 0
    joint_sigma: float = 0.05
    joint_sigma_scale: dict[str, float] = field(default_factory=dict)
    ee_sigma: float = 0.02
    ee_depth_sigma: float = 0.01
    root_sigma: float = 0.03
    velocity_damping: float = 0.6
    posture_weight: float = 1e-2
    rest_weight: float = 0.0
    ee_joint_sigma: float = 0.05
    layers: int = 1
    partitioned: bool = True
    layer_decay: float = 0.5
    depth_weight: float = 1.0
    detection_fraction: float = 0.3
    keypoint_fraction: float | None = None
    keypoint_from_rest: float = 0.5
    jump_from_rest: float = 0.5
    estimate: str = "mean"
    resampling: str = "systematic"
    ess_threshold: float = 0.5
    ik: IKOptions = field(default_factory=lambda: IKOptions(max_iterations=30, restarts=0))
    batch_ik: bool = True
    init_refinement: InitRefinement = field(default_factory=InitRefinement)
    track_elbows: bool | None = None

    def __post_init__(self) -> None:
        if int(self.n_particles) < 1:
            raise InvalidParameter(f"n_particles must be >= 1, got {self.n_particles}")
        for name in ("joint_sigma", "ee_sigma", "ee_depth_sigma", "root_sigma", "posture_weight", "rest_weight",
                     "depth_weight", "ee_joint_sigma"):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                raise InvalidParameter(f"tracker setting {name!r} must be finite and >= 0, got {v}")
        if not isinstance(self.layers, int) or self.layers < 1:
            raise InvalidParameter(f"layers must be an int >= 1, got {self.layers!r}")
        if not 0.0 <= self.detection_fraction <= 1.0:
            raise InvalidParameter(f"detection_fraction must be in [0, 1], got {self.detection_fraction!r}")
        if not 0.0 <= self.keypoint_from_rest <= 1.0:
            raise InvalidParameter(f"keypoint_from_rest must be in [0, 1], got {self.keypoint_from_rest!r}")
        if self.keypoint_fraction is not None and not 0.0 <= self.keypoint_fraction <= 1.0:
            raise InvalidParameter(f"keypoint_fraction must be in [0, 1] or None, got {self.keypoint_fraction!r}")
        if not 0.0 <= self.jump_from_rest <= 1.0:
            raise InvalidParameter(f"jump_from_rest must be in [0, 1], got {self.jump_from_rest!r}")
        if not 0 < self.layer_decay <= 1:
            raise InvalidParameter(f"layer_decay must be in (0, 1], got {self.layer_decay!r}")
        if self.estimate not in ("mean", "map"):
            raise InvalidParameter(f"estimate must be 'mean' or 'map', got {self.estimate!r}")


@dataclass(frozen=True)
class TrackStep:
    """Result of one frame: estimated q (nq,) [rad], its spread over the particles ``sd`` (nq,) [rad
    or m] (weighted standard deviation of the joint vectors, before resampling), timings [s], filter
    diagnostics (effective sample size, whether it resampled, the best particle's log-likelihood), and
    how many model keypoints the frame's 2-D detections gave (0 without a detector)."""

    t: int
    q: np.ndarray
    ess: float
    resampled: bool
    max_log_likelihood: float
    seconds: dict[str, float]
    sd: np.ndarray | None = None
    keypoints_detected: int = 0


class Tracker:
    """A particle-filter tracker: :meth:`step` one frame at a time (prepared by its observation model),
    :meth:`reset` at a known pose. :class:`FullPoseTracker` and :class:`EndEffectorTracker` are the two
    kinds; :func:`make_tracker` builds one by name."""

    kind = "base"

    def __init__(self, skeleton: Skeleton, camera: Camera, observation: ImageObservation,
                 q0: np.ndarray, settings: TrackerSettings) -> None:
        self.skeleton = skeleton
        self.camera = camera
        self.observation = observation
        self.settings = settings
        self.rng = np.random.default_rng(settings.seed)
        self.q0 = skeleton.clamp(skeleton.check_q(q0, "initial pose"))
        self.t = 0
        self._known = True  # the next frame's pose is known (q0, or a reset): weigh it without a motion step
        self._prepared: object | None = None  # the frame being tracked, as prepared by the observation
        self.layers = settings.layers
        self.pf = ParticleFilter(
            self, None,
            n_particles=settings.n_particles,
            options=FilterOptions(resampling=settings.resampling, ess_threshold=settings.ess_threshold),
            rng=self.rng,
        )

    def step(self, image: np.ndarray, keypoints: object | None = None) -> TrackStep:
        """Track one frame (BGR uint8 image); returns the estimate.

        ``keypoints``: the frame's 2-D detections matched to the model
        (:meth:`humim.observation.KeypointEvidence.frame`), or None: they enter the likelihood and
        propose where hands, elbows, head and pelvis are (end-effector tracker).
        The first frame is the one ``q0`` describes (and a frame after :meth:`reset`, the one its pose
        describes): its particles are weighed without a motion step.
        """
        timings: dict[str, float] = {}
        t0 = time.perf_counter()
        prepared = self.observation.prepare(image, keypoints) if keypoints is not None \
            else self.observation.prepare(image)
        self._prepared = prepared
        t1 = time.perf_counter()
        timings["prepare"] = t1 - t0
        if not self._known:
            self.pf.predict()  # calls self.sample
        self._known = False
        t2 = time.perf_counter()
        timings["predict"] = t2 - t1
        Q = self._joint_vectors()
        logl = self.observation.log_likelihood(prepared, Q)
        t3 = time.perf_counter()
        timings["likelihood"] = t3 - t2
        self.pf.weigh(log_likelihood=logl)
        for layer in range(1, self.layers):
            # annealing-style refinement within the frame: resample, jitter with shrinking noise, re-weigh
            # (after resampling the weights are uniform, so the new weights are the likelihoods alone)
            t4 = time.perf_counter()
            self.pf.resample()
            scale = self.settings.layer_decay ** layer
            p = self.pf.particles
            self.pf.set_particles(**self._jitter(self.rng, p, scale, layer))
            t5 = time.perf_counter()
            Q = self._joint_vectors()
            logl = self.observation.log_likelihood(prepared, Q)
            self.pf.weigh(log_likelihood=logl)
            timings["predict"] += t5 - t4
            timings["likelihood"] += time.perf_counter() - t5
        t3 = time.perf_counter()
        ess = self.pf.ess
        mean = self.pf.weighted_mean(Q)
        w = self.pf.weights
        sd = np.sqrt(np.maximum(w @ (Q - mean) ** 2, 0.0))
        if self.settings.estimate == "map":
            q_est = Q[int(np.argmax(self.pf.log_weights))].copy()
        else:
            q_est = self.skeleton.clamp(mean)
        resampled = self.pf.resample_if_needed()
        timings["filter"] = time.perf_counter() - t3
        timings["total"] = time.perf_counter() - t0
        self.t += 1
        n_kp = int(getattr(getattr(prepared, "keypoints", None), "n_detected", 0) or 0)
        return TrackStep(self.t - 1, q_est, float(ess), bool(resampled), float(np.max(logl)), timings, sd, n_kp)

    def reset(self, q: np.ndarray, q_prev: np.ndarray | None = None) -> None:
        """Re-initialise every particle at a known pose of the next frame given to :meth:`step`.

        ``q`` (nq,) [rad] is that frame's pose (e.g. a corrected keyframe); ``q_prev`` (nq,) [rad],
        the pose one frame earlier, gives the velocity of the motion model (default: ``q``, at rest).
        Both are clamped into the joint limits. The next :meth:`step` weighs the particles at ``q``
        without a motion step, as for the first frame; the frame counter goes on.
        """
        q = self.skeleton.clamp(self.skeleton.check_q(q, "reset pose"))
        qp = q if q_prev is None else self.skeleton.clamp(self.skeleton.check_q(q_prev, "reset previous pose"))
        self._initialize(q, qp)
        self._known = True

    # subclass hooks
    def _initialize(self, q: np.ndarray, q_prev: np.ndarray) -> None:  # pragma: no cover - abstract
        """Every particle at pose q (nq,), with the velocity of q_prev -> q; uniform weights."""
        raise NotImplementedError

    def sample(self, rng: np.random.Generator, particles: Particles) -> Particles:  # pragma: no cover
        """The proposal of the filter: move every particle one frame."""
        raise NotImplementedError

    def _jitter(self, rng: np.random.Generator, particles: Particles, scale: float,
                layer: int = 0) -> dict[str, np.ndarray]:
        """Refinement move within a frame: noise of ``scale`` times the motion noise, no velocity term.

        Returns the new ``state`` and aux arrays for ``ParticleFilter.set_particles``.
        """
        raise NotImplementedError  # pragma: no cover

    def _joint_vectors(self) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError


class FullPoseTracker(Tracker):
    """Particle filter over all joint angles (the paper's baseline)."""

    kind = "full-pose"

    def __init__(self, skeleton: Skeleton, camera: Camera, observation: ImageObservation, q0: np.ndarray,
                 settings: TrackerSettings = TrackerSettings()) -> None:
        super().__init__(skeleton, camera, observation, q0, settings)
        sigma = np.full(skeleton.nq, settings.joint_sigma)
        if skeleton.root_joints.size:  # a free root: translations move like the end-effectors [m]
            sigma[skeleton.root_joints[:3]] = settings.ee_sigma
        for name, f in settings.joint_sigma_scale.items():
            sigma[skeleton.joint_index(name)] *= f
        self.motion = SecondOrderMotion(sigma, lower=skeleton.lower, upper=skeleton.upper,
                                        damping=settings.velocity_damping)
        self._initialize(self.q0, self.q0)

    def _initialize(self, q: np.ndarray, q_prev: np.ndarray) -> None:
        N = self.settings.n_particles
        self.pf.initialize(np.repeat(q[None], N, axis=0), aux={"prev": np.repeat(q_prev[None], N, axis=0)})

    def sample(self, rng: np.random.Generator, particles: Particles) -> Particles:
        """Eq. 7 in joint space, clamped to the limits."""
        S = particles.state
        return particles.with_state(self.motion.sample(rng, S, particles.aux["prev"]), prev=S)

    def _jitter(self, rng: np.random.Generator, particles: Particles, scale: float,
                layer: int = 0) -> dict[str, np.ndarray]:
        S = particles.state
        noisy = S + scale * self.motion.sigma * rng.standard_normal(S.shape)
        return {"state": self.skeleton.clamp(noisy)}

    def _joint_vectors(self) -> np.ndarray:
        return self.pf.state


class EndEffectorTracker(Tracker):
    """Particle filter over end-effector positions; IK recovers the joint angles of each particle."""

    kind = "end-effector"

    def __init__(self, skeleton: Skeleton, camera: Camera, observation: ImageObservation, q0: np.ndarray,
                 settings: TrackerSettings = TrackerSettings()) -> None:
        super().__init__(skeleton, camera, observation, q0, settings)
        self.frames = skeleton.require_end_effectors(EE_ROLES)
        self.roles: list[str] = list(EE_ROLES)
        if skeleton.root_joints.size:  # a free root: the pelvis is tracked beside head and hands
            self.frames.append(skeleton.root_frame())
            self.roles.append(ROOT_ROLE)
        # the partitioned rounds: one per end-effector, an elbow moving in its hand's round
        self._groups: list[list[int]] = [[k] for k in range(len(self.frames))]
        self._elbow_of: dict[int, int] = {}  # hand index -> its elbow's index among the end-effectors
        if settings.track_elbows:
            for k, role in enumerate(EE_ROLES):
                name = f"{role.split('_')[0]}_elbow"
                if role.endswith("hand") and name in skeleton.keypoints:
                    self._elbow_of[k] = len(self.frames)
                    self._groups[k].append(len(self.frames))
                    self.frames.append(skeleton.keypoints[name])
                    self.roles.append(name)
        if settings.partitioned:
            self.layers = max(settings.layers, len(self._groups))
        self._fids = skeleton.frame_ids(self.frames)
        self.solver = IKSolver(skeleton, options=settings.ik)
        a = camera.axis
        # the goals' weight: 1 (a scalar, the cheap case) or a smaller one along the optical axis
        self._W = 1.0 if settings.depth_weight == 1.0 else np.eye(3) + (settings.depth_weight - 1.0) * np.outer(a, a)
        E = len(self.frames)
        sigma = np.tile([settings.ee_sigma, settings.ee_sigma, settings.ee_depth_sigma], E)
        if ROOT_ROLE in self.roles:  # the pelvis moves with the whole body, whose image size shows its depth
            k = self.roles.index(ROOT_ROLE)
            sigma[3 * k:3 * k + 3] = settings.root_sigma
        self.motion = SecondOrderMotion(sigma, damping=settings.velocity_damping)
        self._rest = skeleton.rest()  # [rad]; the rest-pose prior and the arms' re-lift reference
        self._rest_goal = PostureGoal(self._rest, settings.rest_weight) if settings.rest_weight > 0 else None
        self._initialize(self.q0, self.q0)
        self.ik_iterations = 0
        self.ik_calls = 0
        # data-driven hand proposals: the limbs moving with each hand frame give the colour model
        model = skeleton.model
        limb_joint = [model.frames[skeleton.frame_id(lb.frame)].parentJoint for lb in skeleton.limbs]
        ee_joint = [model.frames[f].parentJoint for f in self._fids]
        self._hand_k = [k for k, role in enumerate(EE_ROLES) if role.endswith("hand")]
        hand_joints = {ee_joint[k] for k in self._hand_k}
        self._hand_limbs = [i for i, j in enumerate(limb_joint) if j in hand_joints]
        # each hand's arm: the joints that move it but not the head (clavicle to wrist on the default model)
        _, arms = body_chains(skeleton, self._fids[0], [self._fids[k] for k in self._hand_k])
        self._arm_idx: dict[int, np.ndarray] = dict(zip(self._hand_k, arms, strict=True))
        head_r = [lb.radius for lb, j in zip(skeleton.limbs, limb_joint, strict=True) if j == ee_joint[0]]
        self._head_radius = max(head_r) if head_r else 0.1  # [m], to skip the face's blob
        self._detect = (settings.detection_fraction > 0 and bool(self._hand_limbs)
                        and hasattr(observation, "colour_blobs"))
        self._blob_cache: tuple[int, tuple[np.ndarray, np.ndarray] | None] = (-1, None)
        self.detection_jumps = 0
        # 2-D detections: which model keypoints (KeypointEvidence.model_names) give each role and each elbow
        evidence = getattr(observation, "keypoints", None)
        names = list(getattr(evidence, "model_names", []))
        kp = {name: i for i, name in enumerate(names)}
        self._det_index = {k: kp[role] for k, role in enumerate(self.roles) if role in kp}
        self._elbow_frame: dict[int, str] = {}
        self._elbow_index: dict[int, int] = {}
        for k in self._hand_k:
            side = self.roles[k].split("_")[0]
            if f"{side}_elbow" in kp and f"{side}_elbow" in skeleton.keypoints:
                self._elbow_index[k] = kp[f"{side}_elbow"]
                self._elbow_frame[k] = skeleton.keypoints[f"{side}_elbow"]
        self.keypoint_jumps = 0

    def _initialize(self, q: np.ndarray, q_prev: np.ndarray) -> None:
        N = self.settings.n_particles
        s, sp = (self._to_state(self.skeleton.frame_positions(x, self._fids)) for x in (q, q_prev))
        self.pf.initialize(np.repeat(s[None], N, axis=0),
                           aux={"prev": np.repeat(sp[None], N, axis=0), "q": np.repeat(q[None], N, axis=0)})

    def _jitter_joints(self, rng: np.random.Generator, Q: np.ndarray, scale: float) -> np.ndarray:
        """Previous joint vectors (N, nq) plus ``ee_joint_sigma * scale`` noise, within limits."""
        sigma = self.settings.ee_joint_sigma * scale
        if sigma <= 0:
            return Q
        return self.skeleton.clamp(Q + sigma * rng.standard_normal(Q.shape))

    def _to_state(self, p_world: np.ndarray) -> np.ndarray:
        """(E, 3) world positions -> (3E,) camera-frame state."""
        return self.camera.to_camera(p_world).ravel()

    def _to_world(self, state: np.ndarray) -> np.ndarray:
        """(3E,) camera-frame state -> (E, 3) world positions."""
        return (state.reshape(-1, 3) - self.camera.t) @ self.camera.R

    def _goals(self, state: np.ndarray, q_prev: np.ndarray, lift: dict[int, np.ndarray] | None = None,
               elbows: dict[int, np.ndarray] | None = None, *, from_rest: bool = True,
               elbow_points: dict[int, np.ndarray] | None = None,
               rest_arms: Iterable[int] = ()) -> tuple[list, np.ndarray]:
        """IK goals of one particle: end-effectors to ``state`` (camera frame), posture toward ``q_prev``.

        ``lift`` (hand index -> world ray direction from the camera centre): those hands go onto
        their ray at whatever depth the IK reaches, their arm's joints starting from, and pulled
        toward, the rest pose instead of ``q_prev`` (a re-lift of the arm from the image; with
        ``from_rest`` False the arm starts from, and is pulled toward, ``q_prev``: it keeps its own
        configuration); ``elbows`` (hand index -> world ray direction): that arm's elbow goes onto its
        detected ray as well; ``elbow_points`` (hand index -> world point [m]): that arm's elbow goes to
        its point located in 3-D (:meth:`_point_jumps`); ``rest_arms`` (hand indices): those arms start from,
        and are pulled toward, the rest pose while their hand keeps its position goal (a hand jump to a point
        located in 3-D that re-lifts the arm). Returns the goals and the warm start (nq,) [rad].
        """
        targets = self._to_world(state)
        q_ref = q_prev
        rest_arms = set(rest_arms)
        if (lift and from_rest) or rest_arms:
            q_ref = q_prev.copy()
            for k in [*((lift or {}) if from_rest else ()), *rest_arms]:
                q_ref[self._arm_idx[k]] = self._rest[self._arm_idx[k]]
        # a tracked elbow whose arm is re-lifted, or sent to its detection, leaves its state's goal out
        free = {self._elbow_of[k] for k in [*(lift or ()), *(elbows or ()), *(elbow_points or ()), *rest_arms]
                if k in self._elbow_of}
        goals: list[object] = [
            LineGoal(f, self.camera.center, lift[k]) if lift and k in lift else PositionGoal(f, targets[k], self._W)
            for k, f in enumerate(self.frames) if k not in free]
        for k, d in (elbows or {}).items():
            goals.append(LineGoal(self._elbow_frame[k], self.camera.center, d))
        for k, x in (elbow_points or {}).items():
            goals.append(PositionGoal(self._elbow_frame[k], x, _ELBOW_POINT_WEIGHT))
        goals.append(PostureGoal(q_ref, self.settings.posture_weight))
        if self._rest_goal is not None:
            goals.append(self._rest_goal)
        return goals, q_ref

    def _solve(self, state: np.ndarray, q_prev: np.ndarray, lift: dict[int, np.ndarray] | None = None,
               elbows: dict[int, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """IK of one particle (goals of :meth:`_goals`). Returns the joint vector and the reached state."""
        res = self.solver.solve(*self._goals(state, q_prev, lift, elbows))
        self.ik_iterations += res.iterations
        self.ik_calls += 1
        reached = self.skeleton.frame_positions(res.q, self._fids)
        return res.q, self._to_state(reached)

    def _blobs(self) -> tuple[np.ndarray, np.ndarray]:
        """This frame's hand-coloured blobs (uv (k, 2) [px], score (k,)), computed once per frame."""
        t, cached = self._blob_cache
        if t != self.t or cached is None:
            cached = self.observation.colour_blobs(self._prepared, self._hand_limbs, max_blobs=6)  # type: ignore[attr-defined]
            self._blob_cache = (self.t, cached)
        return cached

    def _blob_points(self) -> tuple[np.ndarray, np.ndarray] | None:
        """This frame's hand-coloured blobs located in 3-D by several views or depth (points (k, 3) [m, world],
        scores: :meth:`humim.multiview.MultiViewObservation.blob_points`), or None for an observation without."""
        get = getattr(self.observation, "blob_points", None)
        return None if get is None else get(self._prepared, self._hand_limbs, max_blobs=6)

    def _blob_point_jumps(self, rng: np.random.Generator, proposal: np.ndarray, hands: list[int],
                          points: np.ndarray, score: np.ndarray) -> np.ndarray:
        """``detection_fraction`` of the particles put hand k (of ``hands``) at a hand-coloured blob located in 3-D
        (several views, or depth): drawn with probability ~ score * exp(-d² / (2 s²)), d = its distance to the
        particle's hand, s = 0.25 m, skipping blobs on the particle's head and, unless nearer hand k, within
        0.1 m of its other hand (as :meth:`_pick_blob` does in the image). The jumped hands restart at rest
        (velocity), and with probability ``jump_from_rest`` the arm is re-lifted from its rest pose to the point
        (:meth:`_goals` ``rest_arms``: a particle stuck in a wrong arm configuration is offered the natural one).
        """
        m = int(round(self.settings.detection_fraction * len(proposal)))
        if m <= 0:
            return proposal
        proposal = proposal.copy()
        P = self.camera.to_camera(points)  # the state's frame
        f_rest = self.settings.jump_from_rest
        for k in hands:
            for i in rng.choice(len(proposal), size=min(m, len(proposal)), replace=False):
                st = proposal[i].reshape(-1, 3)
                d2 = np.sum((P - st[k]) ** 2, axis=1)
                ok = np.linalg.norm(P - st[0], axis=1) > 1.5 * self._head_radius
                for j in self._hand_k:
                    if j != k:
                        dj2 = np.sum((P - st[j]) ** 2, axis=1)
                        ok &= (dj2 > 0.1 ** 2) | (d2 < dj2)
                p = np.where(ok, score * np.exp(-0.5 * d2 / 0.25 ** 2), 0.0)
                if not p.sum() > 0:
                    continue
                c = int(rng.choice(len(P), p=p / p.sum()))
                proposal[i, 3 * k:3 * k + 3] = P[c]
                self._point_jumped.setdefault(int(i), []).append(k)
                if f_rest > 0 and rng.random() < f_rest:  # the arm re-lifted from its rest pose to the point
                    self._rest_arms.setdefault(int(i), set()).add(k)
                self.detection_jumps += 1
        return proposal

    def _pick_blob(self, rng: np.random.Generator, uv: np.ndarray, score: np.ndarray, state: np.ndarray,
                   k: int) -> int | None:
        """A blob for hand k of a particle (camera-frame state (3E,)), or None.

        Skipped: blobs on the particle's head, and blobs within a tenth of the image width of its
        other hand unless nearer hand k (a hand often gives two blobs, palm and fingers). The others
        are drawn with probability ~ score * exp(-d^2 / (2 s^2)), d = distance to the particle's
        hand k in the image, s = a quarter of the image width. (Jumping only particles whose hand
        is not on a blob already was measured and was worse.)
        """
        cam = self.camera
        P = state.reshape(-1, 3)
        px = cam.project_camera(P)
        ok = np.ones(len(uv), dtype=bool)
        z = max(float(P[0, 2]), 1e-3)
        r_head = 1.5 * self._head_radius * float(cam.K[0, 0]) / z
        ok &= np.linalg.norm(uv - px[0], axis=1) > r_head
        d2 = np.sum((uv - px[k]) ** 2, axis=1)
        near = (0.1 * cam.width) ** 2
        for j in self._hand_k:
            if j != k:
                dj2 = np.sum((uv - px[j]) ** 2, axis=1)
                ok &= (dj2 > near) | (d2 < dj2)
        if not ok.any():
            return None
        s = 0.25 * cam.width
        p = np.where(ok, score * np.exp(-0.5 * d2 / (s * s)), 0.0)
        tot = float(p.sum())
        if not tot > 0:
            return None
        return int(rng.choice(len(uv), p=p / tot))

    def _onto_rays(self, state: np.ndarray, rays: dict[int, np.ndarray]) -> np.ndarray:
        """The camera-frame state with end-effector k moved to the nearest point of the ray ``rays[k]``
        (world direction through the camera centre): the blob's image position at the particle's depth."""
        out = state.copy()
        for k, d_world in rays.items():
            d = self.camera.R @ d_world  # camera frame; the ray starts at the camera centre (origin)
            p = state[3 * k:3 * k + 3]
            out[3 * k:3 * k + 3] = d * max(float(p @ d), 0.1)  # in front of the camera
        return out

    def _solve_all(self, rng: np.random.Generator, proposal: np.ndarray, Qp: np.ndarray, moved: list[int],
                   prev: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """IK for every particle; for each hand in ``moved``, ``detection_fraction`` of them jump to a blob.

        A jump either keeps the particle's depth and arm (the hand's target is the nearest point of
        the blob's ray) or, with probability ``jump_from_rest``, re-lifts the arm from its rest pose
        onto the ray (:meth:`_solve` with ``lift``). Returns joint vectors, reached states and the
        previous states for Eq. 7's velocity: ``prev`` except that a hand that jumped starts again at
        rest (its previous position := its new one), so that the jump is not extrapolated as a
        velocity into the next frame.
        """
        N = len(proposal)
        jumps: dict[int, dict[int, np.ndarray]] = {}
        elbows: dict[int, dict[int, np.ndarray]] = {}
        proposal, located, placed = self._point_jumps(rng, proposal, moved)  # to keypoints located in 3-D
        proposal, detected = self._keypoint_jumps(rng, proposal, [k for k in moved if k not in located], jumps,
                                                  elbows)
        detected |= located
        from_kp = set(jumps)  # particles that jumped to a detection (the blob jumps are added below)
        hands = [k for k in moved if k in self._hand_k and k not in detected] \
            if self._detect and self._prepared is not None else []
        blob_points = self._blob_points() if hands else None
        if blob_points is not None and len(blob_points[0]):  # several views or depth: the blobs in 3-D
            proposal = self._blob_point_jumps(rng, proposal, hands, *blob_points)
        elif hands:
            uv, score = self._blobs()
            m = int(round(self.settings.detection_fraction * N))
            if len(uv) and m > 0:
                _, dirs = self.camera.ray(uv)
                for k in hands:
                    for i in rng.choice(N, size=min(m, N), replace=False):
                        c = self._pick_blob(rng, uv, score, proposal[i], k)
                        if c is not None:
                            jumps.setdefault(int(i), {})[k] = dirs[c]
        f_rest = self.settings.jump_from_rest
        problems = []
        for i in range(N):
            if i in from_kp and elbows.get(i):  # hand and elbow onto their detected rays, from the particle's arm
                lift = {k: d for k, d in jumps[i].items() if k in self._arm_idx}
                rays = {k: d for k, d in jumps[i].items() if k not in lift}
                target = self._onto_rays(proposal[i], rays) if rays else proposal[i]
                rest = self.settings.keypoint_from_rest > 0 and rng.random() < self.settings.keypoint_from_rest
                problems.append(self._goals(target, Qp[i], lift=lift, elbows=elbows[i], from_rest=rest,
                                            elbow_points=placed.get(i)))
            elif i in jumps and i not in from_kp and f_rest > 0 and rng.random() < f_rest:
                lift = {k: d for k, d in jumps[i].items() if k in self._arm_idx}
                rays = {k: d for k, d in jumps[i].items() if k not in lift}
                target = self._onto_rays(proposal[i], rays) if rays else proposal[i]
                problems.append(self._goals(target, Qp[i], lift=lift, elbow_points=placed.get(i)))
            else:
                target = self._onto_rays(proposal[i], jumps[i]) if i in jumps else proposal[i]
                problems.append(self._goals(target, Qp[i], elbow_points=placed.get(i),
                                            rest_arms=self._rest_arms.get(i, ())))
        if self.settings.batch_ik:  # every particle's solve advanced together
            res = self.solver.solve_batch([g for g, _ in problems], np.array([q for _, q in problems]))
            Qn = np.array(res.q)
            self.ik_iterations += int(res.iterations.sum())
        else:
            Qn = np.empty_like(Qp)
            for i, (g, q) in enumerate(problems):
                r = self.solver.solve(g, q)
                Qn[i] = r.q
                self.ik_iterations += r.iterations
        self.ik_calls += N
        reached = self.skeleton.frame_placements_batch(Qn, self._fids)[1]  # (N, E, 3) world
        Sn = self.camera.to_camera(reached).reshape(N, -1)
        self.detection_jumps += len(jumps)
        if jumps or self._point_jumped:
            prev = prev.copy()
            for i, rays in [*jumps.items(), *self._point_jumped.items()]:
                for k in rays:
                    prev[i, 3 * k:3 * k + 3] = Sn[i, 3 * k:3 * k + 3]
        return Qn, Sn, prev

    def _point_jumps(self, rng: np.random.Generator, proposal: np.ndarray, moved: list[int]
                     ) -> tuple[np.ndarray, set[int], dict[int, dict[int, np.ndarray]]]:
        """Data-driven moves to keypoints located in 3-D (triangulated from several views, or read off a depth
        image: the prepared frame's ``points3d``, :class:`humim.multiview.Points3D`).

        ``keypoint_fraction`` of the particles put end-effector k (of ``moved``) at its located point (the
        jump needs no depth: the point has one); a hand jump also sends that arm's elbow to its located point
        (a position goal). A particle already within :data:`_POINT_GATE` of the point does not jump. Returns
        the proposal, the end-effectors located (the ray jumps are not tried for them) and, per particle,
        hand index -> its elbow's world point; :attr:`_point_jumped` holds particle -> end-effectors moved
        (their velocity restarts at rest).
        """
        self._point_jumped: dict[int, list[int]] = {}
        self._rest_arms: dict[int, set[int]] = {}
        pts = getattr(self._prepared, "points3d", None)
        m = int(round((self.settings.keypoint_fraction or 0.0) * len(proposal)))
        if pts is None or m <= 0 or not self._det_index:
            return proposal, set(), {}
        located: set[int] = set()
        placed: dict[int, dict[int, np.ndarray]] = {}
        proposal = proposal.copy()
        for k in moved:
            j = self._det_index.get(k)
            if j is None or not pts.weight[j] > 0:
                continue
            located.add(k)
            target = self.camera.to_camera(pts.points[j][None])[0]
            e = self._elbow_index.get(k)
            elbow = pts.points[e] if e is not None and pts.weight[e] > 0 else None
            for i in rng.choice(len(proposal), size=min(m, len(proposal)), replace=False):
                if np.linalg.norm(proposal[i, 3 * k:3 * k + 3] - target) < _POINT_GATE:
                    continue
                proposal[i, 3 * k:3 * k + 3] = target
                self._point_jumped.setdefault(int(i), []).append(k)
                if elbow is not None and k in self._elbow_of:  # a tracked elbow jumps with its hand
                    ke = self._elbow_of[k]
                    proposal[i, 3 * ke:3 * ke + 3] = self.camera.to_camera(elbow[None])[0]
                    self._point_jumped[int(i)].append(ke)
                elif elbow is not None:
                    placed.setdefault(int(i), {})[k] = elbow
                self.keypoint_jumps += 1
        return proposal, located, placed

    def _keypoint_jumps(self, rng: np.random.Generator, proposal: np.ndarray, moved: list[int],
                        jumps: dict[int, dict[int, np.ndarray]], elbows: dict[int, dict[int, np.ndarray]]
                        ) -> tuple[np.ndarray, set[int]]:
        """Data-driven moves from the frame's 2-D detections, for the end-effectors in ``moved``.

        ``keypoint_fraction`` of the particles jump end-effector k onto the camera ray of its detected
        keypoint (or, with a quarter of the weight, of the mirrored one: detectors swap left and right),
        chosen per particle with probability ~ weight * exp(-d² / (2 s²)), d = distance to the
        particle's own projection, s = a quarter of the image width; a hand jump also takes that side's
        detected elbow ray, used when the jump re-lifts the arm. The pelvis of a person standing on a known
        floor jumps instead to the point of its ray above where the feet stand (``floor_point``): its
        depth too. Fills ``jumps`` / ``elbows`` (particle -> k -> world ray direction) and returns the
        proposal (with the pelvis jumps in it) and the end-effectors that had detections (the colour
        blobs are the fallback for the others). A particle whose end-effector already projects within
        :data:`_JUMP_GATE` σ of a detection does not jump (the jumps find what was lost; near the
        detection the likelihood's keypoint term is the better judge of a detector's few pixels of error).
        """
        det = getattr(self._prepared, "keypoints", None)
        m = int(round((self.settings.keypoint_fraction or 0.0) * len(proposal)))
        if det is None or m <= 0 or not self._det_index:
            return proposal, set()
        cam = self.camera
        done: set[int] = set()
        s2 = 2.0 * (0.25 * cam.width) ** 2
        for k in moved:
            j = self._det_index.get(k)
            if j is None:
                continue
            cands = [(det.uv[j], float(det.weight[j]), False), (det.uv_swapped[j], 0.25 * float(det.weight_swapped[j]),
                                                              True)]
            cands = [c for c in cands if c[1] > 0]
            if not cands:
                continue
            done.add(k)
            uv = np.array([c[0] for c in cands])
            w = np.array([c[1] for c in cands])
            _, dirs = cam.ray(uv)
            e = self._elbow_index.get(k)
            e_dirs: list[np.ndarray | None] = [None] * len(cands)
            if e is not None:
                for c, (_, _, swapped) in enumerate(cands):
                    ew = det.weight_swapped[e] if swapped else det.weight[e]
                    if ew > 0:
                        e_dirs[c] = cam.ray((det.uv_swapped[e] if swapped else det.uv[e])[None])[1][0]
            if self.roles[k] == ROOT_ROLE and det.floor_point is not None and len(cands) and not cands[0][2]:
                # the pelvis above the feet: the point of the hips' ray nearest the floor point's vertical
                up = self.skeleton.up
                o, d = cam.center, dirs[0]
                f = det.floor_point
                a = d - (d @ up) * up
                s_ = float((f - o) @ a / max(float(a @ a), 1e-9))
                if s_ > 0.1:
                    target = cam.to_camera((o + s_ * d)[None])[0]
                    proposal = proposal.copy()
                    for i in rng.choice(len(proposal), size=min(m, len(proposal)), replace=False):
                        proposal[i, 3 * k:3 * k + 3] = target
                        self.keypoint_jumps += 1
                    continue
            spread = det.spread[j] if det.spread is not None else 0.0
            near = (_JUMP_GATE ** 2) * (det.sigma ** 2 + spread ** 2)  # [px²]
            for i in rng.choice(len(proposal), size=min(m, len(proposal)), replace=False):
                px = cam.project_camera(proposal[i, 3 * k:3 * k + 3][None])[0]
                d2 = np.sum((uv - px) ** 2, axis=1)
                if d2.min() < near:
                    continue  # the particle already explains a detection: a jump would only add its error
                p = w * np.exp(-d2 / s2)
                if not p.sum() > 0:
                    continue
                c = int(rng.choice(len(p), p=p / p.sum()))
                jumps.setdefault(int(i), {})[k] = dirs[c]
                if e_dirs[c] is not None:
                    elbows.setdefault(int(i), {})[k] = e_dirs[c]
                self.keypoint_jumps += 1
        return proposal, done

    def sample(self, rng: np.random.Generator, particles: Particles) -> Particles:
        """Eq. 7 in end-effector space, then IK per particle from its own joint vector."""
        S = particles.state
        if self.settings.partitioned:  # velocity for all end-effectors, noise for the first one only
            proposal = self.motion.mean(S, particles.aux["prev"])
            moved = self._groups[0]
            for k in moved:
                sl = slice(3 * k, 3 * k + 3)
                proposal[:, sl] += self.motion.sigma[sl] * rng.standard_normal((len(S), 3))
        else:
            proposal = self.motion.sample(rng, S, particles.aux["prev"])
            moved = list(range(len(self.frames)))
        Qp = self._jitter_joints(rng, particles.aux["q"], 1.0)
        Qn, Sn, prev = self._solve_all(rng, proposal, Qp, moved, S)
        return particles.with_state(Sn, prev=prev, q=Qn)

    def _jitter(self, rng: np.random.Generator, particles: Particles, scale: float,
                layer: int = 0) -> dict[str, np.ndarray]:
        S = particles.state
        if self.settings.partitioned:  # layer k moves end-effector k only (and its elbow), with the full noise
            moved = self._groups[layer % len(self._groups)]
            noisy = S.copy()
            for k in moved:
                sl = slice(3 * k, 3 * k + 3)
                noisy[:, sl] += self.motion.sigma[sl] * rng.standard_normal((len(S), 3))
        else:
            noisy = S + scale * self.motion.sigma * rng.standard_normal(S.shape)
            moved = []  # detections are proposed once per frame, in the motion step
        Qp = self._jitter_joints(rng, particles.aux["q"], scale)
        Qn, Sn, prev = self._solve_all(rng, noisy, Qp, moved, particles.aux["prev"])
        return {"state": Sn, "q": Qn, "prev": prev}

    def _joint_vectors(self) -> np.ndarray:
        return self.pf.aux["q"]


TRACKERS: dict[str, Callable[..., Tracker]] = {
    "end-effector": EndEffectorTracker,
    "full-pose": FullPoseTracker,
}


def make_tracker(kind: str, skeleton: Skeleton, camera: Camera, observation: ImageObservation, q0: np.ndarray,
                 settings: TrackerSettings) -> Tracker:
    """A tracker by name ("end-effector" or "full-pose")."""
    try:
        cls = TRACKERS[kind]
    except KeyError:
        raise InvalidParameter(f"unknown tracker {kind!r}; valid: {', '.join(TRACKERS)}") from None
    return cls(skeleton, camera, observation, q0, settings)

