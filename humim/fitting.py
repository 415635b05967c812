"""The person from 2-D detections: the first pose, the body's segment lengths, the camera's placement.

Everything here fits the skeleton to detected keypoints (:mod:`humim.observation.keypoints`) by
robust least squares in pixels: a detected model keypoint m with weight c_m at pixel u_m costs

    c_m log(1 + |π(x_m(q)) - u_m|² / (2 σ²))          (as the tracker's keypoint term)

minimised with scipy's bounded trust-region least squares (joint limits as bounds) under Gaussian
priors: joints around a start pose, body factors (log) around 1.

* :func:`fit_pose` — one frame's pose from a start pose. :func:`first_pose` adds the depth-ambiguous
  arm configurations a single view leaves open: for each arm, the elbow on its detected ray at the
  upper arm's length from the shoulder (two points: in front of and behind the shoulder), and the
  hand at the forearm's length from the elbow (two again) give four candidate arms, each solved, and a
  score (the silhouette likelihood, by the caller) picks one per arm.
* :func:`fit_body` — segment lengths (:class:`~humim.body.BodyShape`) and the poses of several frames
  at once, so that lengths are seen in several orientations. A monocular view cannot tell a big
  person far away from a small one near: with a free root the overall scale stays at its prior (the
  model's height, or the ``height`` given); with a fixed root in a calibrated scene it is fitted.
* :func:`place_camera` — for a plain video: the world placed at the person (origin at the pelvis at
  frame 0, axes of the pelvis: z up, x toward the person's front) and the camera's pose in it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from scipy.optimize import least_squares

from .body import FACTOR_RANGE, BodyScaler, BodyShape, segment_lengths
from .camera import Camera
from .exceptions import InvalidParameter
from .observation.keypoints import FrameKeypoints, KeypointEvidence, landmark_mid, standing
from .skeleton import Skeleton


@dataclass(frozen=True)
class FitSettings:
    """Settings of the fits.

    Attributes:
        pose_sigma: prior on each joint around the start pose [rad] (root translations: ``root_sigma``).
        root_sigma: prior on a free root's translation around the start [m].
        torso_sigma: prior on the trunk and neck around the torso's own fit when the arms are fitted
            (:func:`first_pose`) [rad].
        flat_sigma: :func:`fit_body`: in the frame where a segment looks longest, the depth difference
            of its ends is held within this fraction of its length (a segment seen at its longest is
            likelier across the view than foreshortened; one view cannot tell otherwise).
        posture_sigma: :func:`fit_body`: prior on the trunk, neck and shoulder girdle joints around the
            rest pose [rad] (they would otherwise bend to make up for a wrong shoulder width or trunk).
        fit_sigma_px: :func:`fit_body`: the detections' noise [px] (smaller than the tracker's σ, which
            also covers the model's own misfit).
        length_sigma: prior on each segment's log length factor (0.1: +-10 % is one sigma).
        scale_sigma: prior on the log overall scale when it is fitted (fixed root in a calibrated scene).
        frames: frames used by :func:`fit_body`.
        max_nfev: function evaluations per least-squares solve.
    """

    pose_sigma: float = 0.6
    root_sigma: float = 2.0
    torso_sigma: float = 0.1
    flat_sigma: float = 0.5
    posture_sigma: float = 0.15
    fit_sigma_px: float = 3.0
    length_sigma: float = 0.1
    scale_sigma: float = 0.15
    frames: int = 8
    max_nfev: int = 60

    def __post_init__(self) -> None:
        for name in ("pose_sigma", "root_sigma", "torso_sigma", "flat_sigma", "posture_sigma", "fit_sigma_px",
                     "length_sigma", "scale_sigma"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InvalidParameter(f"FitSettings.{name} must be finite and > 0, got {v!r}")
        if not isinstance(self.frames, int) or self.frames < 1:
            raise InvalidParameter(f"FitSettings.frames must be an int >= 1, got {self.frames!r}")


def _robust(r: np.ndarray) -> np.ndarray:
    """Rescale residual pairs (..., 2) so that their squared norm is 2 log(1 + |r|² / 2) (Cauchy)."""
    e2 = np.sum(r * r, axis=-1, keepdims=True)
    f = np.where(e2 > 1e-12, np.sqrt(2.0 * np.log1p(0.5 * e2) / np.maximum(e2, 1e-12)), 1.0)
    return r * f


def _pick(targets: FrameKeypoints, swapped: bool) -> tuple[np.ndarray, np.ndarray]:
    return (targets.uv_swapped, targets.weight_swapped) if swapped else (targets.uv, targets.weight)


class _Projector:
    """Model keypoint pixels of a skeleton (and optionally a body) for many q, fast."""

    def __init__(self, skeleton: Skeleton, camera: Camera, frame_ids: Sequence[int]) -> None:
        self.skeleton = skeleton
        self.camera = camera
        self.ids = list(frame_ids)
        self.model = skeleton.model
        self.data = self.model.createData()

    def points(self, q: np.ndarray) -> np.ndarray:
        pin.framesForwardKinematics(self.model, self.data, self.skeleton.to_pinocchio(q))
        om = self.data.oMf
        return np.array([om[i].translation for i in self.ids]).reshape(-1, 3)

    def uv(self, q: np.ndarray) -> np.ndarray:
        return self.camera.project(self.points(q))


def _swap_choice(proj: _Projector, q: np.ndarray, targets: FrameKeypoints, sigma: float) -> bool:
    """Whether the detections read left/right exchanged fit the pose q better."""
    uv = proj.uv(q)

    def cost(u: np.ndarray, w: np.ndarray) -> float:
        return float(np.sum(w * np.log1p(np.sum((uv - u) ** 2, axis=1) / (2 * sigma * sigma))))

    return cost(*_pick(targets, True)) + 1e-9 < cost(*_pick(targets, False))


def _prior_sigmas(skeleton: Skeleton, settings: FitSettings) -> np.ndarray:
    s = np.full(skeleton.nq, settings.pose_sigma)
    if skeleton.root_joints.size:
        s[skeleton.root_joints[:3]] = settings.root_sigma
    return s


def _bounds(skeleton: Skeleton) -> tuple[np.ndarray, np.ndarray]:
    lo = np.where(np.isfinite(skeleton.lower), skeleton.lower, -np.inf)
    hi = np.where(np.isfinite(skeleton.upper), skeleton.upper, np.inf)
    return lo, hi


def _inside(q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """q strictly inside the bounds (least_squares requires it)."""
    span = np.where(np.isfinite(hi - lo), hi - lo, 1.0)
    return np.clip(q, lo + 1e-9 * span, hi - 1e-9 * span)


@dataclass(frozen=True)
class PoseFit:
    """A pose fitted to one frame's detections: q (nq,), the median reprojection error of the
    detected keypoints [px], how many were used, and whether they were read left/right exchanged."""

    q: np.ndarray
    error_px: float
    n_keypoints: int
    swapped: bool


#: The model keypoints of the torso (fitted first, without the arms: see :func:`first_pose`).
TORSO = ("head", "left_shoulder", "right_shoulder", "pelvis", "left_hip", "right_hip")


def fit_pose(skeleton: Skeleton, camera: Camera, evidence: KeypointEvidence, targets: FrameKeypoints,
             q_start: np.ndarray, settings: FitSettings | None = None, *, q_prior: np.ndarray | None = None,
             swapped: bool | None = None, only: Sequence[str] | None = None,
             sigma: np.ndarray | None = None) -> PoseFit:
    """The pose nearest ``q_prior`` (default ``q_start``) that explains ``targets`` (one frame), from
    ``q_start``. ``swapped``: read the detections left/right exchanged (None: whichever fits better);
    ``only``: use these model keypoints only (e.g. :data:`TORSO`); ``sigma``: the prior per joint
    (nq,) [rad or m] instead of the settings'."""
    settings = settings or FitSettings()
    proj = _Projector(skeleton, camera, evidence.frame_ids)
    q_start = skeleton.clamp(skeleton.check_q(q_start, "start pose"))
    q_prior = q_start if q_prior is None else skeleton.check_q(q_prior, "prior pose")
    if swapped is None:
        swapped = _swap_choice(proj, q_start, targets, targets.sigma)
    u, w = _pick(targets, swapped)
    used = w > 0
    if only is not None:
        used &= np.isin(evidence.model_names, list(only))
    if not used.any():
        raise InvalidParameter("no detected keypoint matches the skeleton in this frame")
    sw = np.sqrt(w[used])[:, None] / targets.sigma
    inv = 1.0 / (_prior_sigmas(skeleton, settings) if sigma is None else np.asarray(sigma, dtype=float))

    def fun(q: np.ndarray) -> np.ndarray:
        r = (proj.uv(q)[used] - u[used]) * sw
        return np.concatenate([_robust(r).ravel(), (q - q_prior) * inv])

    lo, hi = _bounds(skeleton)
    res = least_squares(fun, _inside(q_start, lo, hi), bounds=(lo, hi), method="trf", x_scale="jac",
                        max_nfev=settings.max_nfev * skeleton.nq)
    q = skeleton.clamp(res.x)
    err = np.linalg.norm(proj.uv(q)[used] - u[used], axis=1)
    return PoseFit(q, float(np.median(err)), int(used.sum()), bool(swapped))


# ---------------------------------------------------------------------------------------------- first pose
def _ray_sphere(c: np.ndarray, d: np.ndarray, centre: np.ndarray, radius: float) -> list[np.ndarray]:
    """Points c + s d (s > 0) at ``radius`` from ``centre``: 0-2 points; the nearest point of the ray
    when it misses the sphere (the arm then points along the ray)."""
    oc = c - centre
    b = float(d @ oc)
    disc = b * b - float(oc @ oc) + radius * radius
    if disc <= 0:
        return [c + max(-b, 0.05) * d]
    r = math.sqrt(disc)
    return [c + s * d for s in (-b - r, -b + r) if s > 0.05]


@dataclass(frozen=True)
class FirstPose:
    """The first pose found from detections: q (nq,), its fit, and per arm the candidates considered
    (side -> list of (q, score)) and the index chosen."""

    q: np.ndarray
    fit: PoseFit
    candidates: dict[str, list[tuple[np.ndarray, float]]] = field(default_factory=dict)
    chosen: dict[str, int] = field(default_factory=dict)


def first_pose(skeleton: Skeleton, camera: Camera, evidence: KeypointEvidence, targets: FrameKeypoints,
               q_start: np.ndarray, *, score: Callable[[np.ndarray], np.ndarray] | None = None,
               settings: FitSettings | None = None) -> FirstPose:
    """The pose at a frame found from its detections alone, from a rough ``q_start`` (the rest pose).

    First the torso alone (:data:`TORSO`: head, shoulders, hips), then per arm the four depth
    configurations of the module docstring (elbow, then wrist — else hand — on their rays), each
    solved with that arm's joints pulled onto the 3-D points; ``score(Q (n, nq)) -> (n,)`` (higher is
    better, e.g. a silhouette log-likelihood) picks per arm; without ``score`` the candidate nearest
    ``q_start`` in joint space wins (the natural arm). Last, every keypoint at once, the trunk and neck
    held within ``settings.torso_sigma`` of the torso's fit (arm keypoints far from the start pose
    would otherwise lean the trunk toward the camera, which one view cannot tell from upright). Arms
    without a detected shoulder, elbow and wrist (or hand) are left to that last fit.
    """
    settings = settings or FitSettings()
    torso = [n for n in TORSO if n in evidence.model_names]
    sigma = _prior_sigmas(skeleton, settings)
    if len(torso) >= 3:
        # the torso first, then the arms from their detected rays, then everything with the torso held near
        # its own fit: arm keypoints far from the start pose otherwise lean the trunk toward the camera
        # (which one view cannot tell from upright) on the way
        fit = fit_pose(skeleton, camera, evidence, targets, q_start, settings, only=torso)
        sigma[_head_chain(skeleton)] = settings.torso_sigma
    else:
        fit = fit_pose(skeleton, camera, evidence, targets, q_start, settings)
    q = fit.q
    names = evidence.model_names
    u, w = _pick(targets, fit.swapped)
    C = camera.center
    cands: dict[str, list[tuple[np.ndarray, float]]] = {}
    chosen: dict[str, int] = {}
    kp = skeleton.keypoints
    for side in ("left", "right"):
        sh, el = f"{side}_shoulder", f"{side}_elbow"
        # the wrist (the forearm is rigid; the hand bends at it) when detected, else the hand
        hand = next((h for h in (f"{side}_wrist", f"{side}_hand") if h in names and w[names.index(h)] > 0), None)
        if hand is None or any(n not in names or w[names.index(n)] <= 0 for n in (sh, el)):
            continue
        S, E0, H0 = skeleton.frame_positions(q, [kp[sh], kp[el], kp[hand]])
        L1, L2 = float(np.linalg.norm(E0 - S)), float(np.linalg.norm(H0 - E0))
        _, dirs = camera.ray(np.stack([u[names.index(el)], u[names.index(hand)]]))
        arm_q: list[np.ndarray] = []
        for E in _ray_sphere(C, dirs[0], S, L1):
            for H in _ray_sphere(C, dirs[1], E, L2):
                arm_q.append(_pull_arm(skeleton, q, [(kp[el], E), (kp[hand], H)], settings))
        if not arm_q:
            continue
        Q = np.stack(arm_q)
        if score is not None:
            s = np.asarray(score(Q), dtype=float)
        else:
            s = -np.sum((Q - q_start) ** 2, axis=1)
        best = int(np.argmax(s))
        cands[side] = [(Q[i], float(s[i])) for i in range(len(Q))]
        chosen[side] = best
        arm = _arm_joints(skeleton, kp[hand])
        q = q.copy()
        q[arm] = Q[best][arm]
    final = fit_pose(skeleton, camera, evidence, targets, q, settings, q_prior=q, swapped=fit.swapped, sigma=sigma)
    return FirstPose(final.q, final, cands, chosen)


def _with_root(q_prior: np.ndarray, q_fit: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """``q_prior`` with the root joints of ``q_fit`` (the prior then says nothing about where the person is)."""
    out = np.array(q_prior, dtype=float)
    out[skeleton.root_joints] = q_fit[skeleton.root_joints]
    return out


def _head_chain(skeleton: Skeleton) -> np.ndarray:
    """q indices of the joints from the root to the head frame (trunk and neck; a free root's too)."""
    head = skeleton.end_effectors.get("head") or skeleton.keypoints.get("head")
    if head is None:
        return np.zeros(0, dtype=int)
    model = skeleton.model
    j = model.frames[skeleton.frame_id(head)].parentJoint
    return np.array([skeleton.joint_index(model.names[i]) for i in model.supports[j] if i > 0], dtype=int)


def _arm_joints(skeleton: Skeleton, hand_frame: str) -> np.ndarray:
    """q indices of the joints that move ``hand_frame`` but not the head (the arm)."""
    model = skeleton.model
    head = skeleton.end_effectors.get("head") or skeleton.keypoints.get("head")
    hj = model.frames[skeleton.frame_id(hand_frame)].parentJoint
    head_support = set(model.supports[model.frames[skeleton.frame_id(head)].parentJoint]) if head else {0}
    return np.array([skeleton.joint_index(model.names[j]) for j in model.supports[hj]
                     if j > 0 and j not in head_support], dtype=int)


def _pull_arm(skeleton: Skeleton, q: np.ndarray, points: list[tuple[str, np.ndarray]], settings: FitSettings
              ) -> np.ndarray:
    """q with the arm moved so that its frames reach the 3-D points (least squares over the arm's joints)."""
    arm = _arm_joints(skeleton, points[-1][0])
    ids = skeleton.frame_ids([f for f, _ in points])
    P = np.array([p for _, p in points])
    model, data = skeleton.model, skeleton.model.createData()
    lo, hi = _bounds(skeleton)

    def fun(x: np.ndarray) -> np.ndarray:
        qq = q.copy()
        qq[arm] = x
        pin.framesForwardKinematics(model, data, skeleton.to_pinocchio(qq))
        r = np.array([data.oMf[i].translation for i in ids]) - P
        return np.concatenate([r.ravel() / 0.01, (x - q[arm]) / settings.pose_sigma])

    res = least_squares(fun, _inside(q[arm], lo[arm], hi[arm]), bounds=(lo[arm], hi[arm]), method="trf",
                        max_nfev=settings.max_nfev * len(arm))
    out = q.copy()
    out[arm] = res.x
    return skeleton.clamp(out)


# ---------------------------------------------------------------------------------------------- body
@dataclass(frozen=True)
class BodyFit:
    """The body fitted to several frames: ``body``, the frames used and their poses (K, nq), the
    median reprojection error [px] before and after, the segment lengths [m], whether the overall
    scale was fitted (a fixed root in a calibrated scene) or held at its prior, and the poses of the
    same frames fitted with the model's own body (K, nq) (to compare the two bodies on the images)."""

    body: BodyShape
    frames: list[int]
    q: np.ndarray
    error_before_px: float
    error_px: float
    lengths_m: dict[str, float]
    scale_fitted: bool
    q_model: np.ndarray | None = None

    def to_dict(self, skeleton: Skeleton | None = None) -> dict[str, object]:
        """JSON-friendly summary (summary.json "body")."""
        out: dict[str, object] = self.body.to_json()
        out.update({"fitted": True, "frames": self.frames, "reprojection_px_before": self.error_before_px,
                    "reprojection_px": self.error_px, "segment_lengths_m": self.lengths_m,
                    "scale_fitted": self.scale_fitted})
        return out


def fit_body(skeleton: Skeleton, camera: Camera, evidence: KeypointEvidence, frames: Sequence[int],
             targets: Sequence[FrameKeypoints], q_start: np.ndarray, *, scale: float = 1.0,
             fit_scale: bool | None = None, settings: FitSettings | None = None,
             prior: BodyShape | None = None) -> BodyFit:
    """Segment lengths and the poses of ``frames`` (their ``targets``), from pose ``q_start``: frame
    ``frames[0]``'s (nq,), the others each from the previous one's fit; or one per frame (K, nq), e.g.
    from :func:`first_pose`. ``scale``: the overall scale's prior (e.g. a given height / the model's);
    ``prior``: the body's prior (default the model's own; e.g. :func:`detector_body_prior`), whose
    ``scale`` replaces ``scale`` when given. ``fit_scale``: fit the scale too (default: for a fixed
    root, where the calibrated scene fixes the person's
    distance, or when frames show a standing person on a known floor: their pelvis is then held
    above the point they stand on (:class:`~humim.observation.keypoints.FrameKeypoints` ``floor_point``,
    within the evidence's ``floor_sigma``), which tells a small person near the camera from a big one
    far away)."""
    settings = settings or FitSettings()
    if len(frames) != len(targets) or not frames:
        raise InvalidParameter("fit_body needs one FrameKeypoints per frame, and at least one frame")
    scaler = BodyScaler(skeleton)
    base = scaler.base
    segs = [s for s in scaler.segments if s in scaler.pairs]
    anchors = [(k, evidence.pelvis, t.floor_point, evidence.params.floor_sigma) for k, t in enumerate(targets)
               if t.floor_point is not None and evidence.pelvis is not None]
    fit_scale = (base.root_joints.size == 0 or bool(anchors)) if fit_scale is None else fit_scale
    up = base.up
    across = np.eye(3) - np.outer(up, up)
    nb = len(segs) + 1
    K = len(frames)
    nq = base.nq
    # poses frame by frame with the model body (each from the previous), and the left/right reading
    Q0 = np.empty((K, nq))
    swaps = []
    starts = np.asarray(q_start, dtype=float)
    per_frame = starts.ndim == 2
    if per_frame and starts.shape != (K, nq):
        raise InvalidParameter(f"fit_body: q_start must be (nq,) or ({K}, {nq}), got {starts.shape}")
    q = base.clamp(base.check_q(starts if not per_frame else starts[0], "start pose"))
    for k, t in enumerate(targets):
        if per_frame:
            q = base.clamp(base.check_q(starts[k], f"start pose {k}"))
        if t.n_detected == 0:
            Q0[k] = q
            swaps.append(False)
            continue
        f = fit_pose(base, camera, evidence, t, q, settings, q_prior=q if (k or per_frame) else None)
        q = f.q
        Q0[k] = q
        swaps.append(f.swapped)
    uvs, ws, sig = [], [], []
    for t, sw in zip(targets, swaps, strict=True):
        u, w = _pick(t, sw)
        uvs.append(u)
        ws.append(w)
        sig.append(t.sigma)
    # postural joints (trunk, neck, shoulder girdle) are held near the rest pose, not near Q0: fitted with
    # the model's lengths, Q0 has them bent to make up for lengths the model has wrong
    sig_q = _prior_sigmas(base, settings)
    centre = Q0.copy()
    postural = np.union1d(_head_chain(base), [i for i, n in enumerate(base.joint_names) if "clav" in n.lower()])
    postural = np.setdiff1d(postural, base.root_joints).astype(int)
    sig_q[postural] = settings.posture_sigma
    centre[:, postural] = base.rest()[postural]
    inv_q = 1.0 / sig_q
    log_s0 = math.log(prior.scale if prior is not None else scale)
    sig = [min(s_, settings.fit_sigma_px) for s_ in sig]
    U = np.array(uvs)
    Wt = np.sqrt(np.array(ws))[..., None] / np.array(sig)[:, None, None]
    # per segment pair, the frame where its detected ends are farthest apart (relative to the torso)
    index = {f: i for i, f in enumerate(evidence.frame_ids)}
    flat: list[tuple[int, int, int, float]] = []  # (frame k, index of a, index of b, model length)
    for seg in segs:
        for fa, fb in scaler.pairs[seg]:
            ia, ib = index.get(fa), index.get(fb)
            if ia is None or ib is None:
                continue
            ok = (U.shape[0] > 0) & (np.array(ws)[:, ia] > 0) & (np.array(ws)[:, ib] > 0)
            if not ok.any():
                continue
            rel = np.where(ok, np.linalg.norm(U[:, ib] - U[:, ia], axis=1) / np.array([t.sigma for t in targets]),
                           -1.0)
            k = int(np.argmax(rel))
            L = float(np.linalg.norm(np.subtract(*base.frame_positions(base.clamp(np.zeros(nq)), [fb, fa]))))
            flat.append((k, ia, ib, max(L, 1e-3)))
    sig_b = np.array([settings.scale_sigma if fit_scale else 1e-3] + [settings.length_sigma] * len(segs))
    prior_b = np.array([log_s0] + [math.log(prior.length(sg)) if prior is not None else 0.0 for sg in segs])
    model, data = scaler.model, scaler.data
    ids = evidence.frame_ids

    def body_of(b: np.ndarray) -> BodyShape:
        lo, hi = FACTOR_RANGE
        return BodyShape(float(np.clip(math.exp(b[0]), lo, hi)),
                         {s: float(np.clip(math.exp(v), lo, hi)) for s, v in zip(segs, b[1:], strict=True)})

    P3 = np.empty((K, len(ids), 3))  # the last evaluation's world points

    def project_all(b: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        scaler.apply(body_of(b))
        out = np.empty((K, len(ids), 2))
        depth = np.empty((K, len(ids)))
        for k in range(K):
            pin.framesForwardKinematics(model, data, base.to_pinocchio(Q[k]))
            P3[k] = np.array([data.oMf[i].translation for i in ids]).reshape(-1, 3)
            out[k] = camera.project(P3[k])
            depth[k] = camera.depth(P3[k])
        return out, depth

    def fun(x: np.ndarray) -> np.ndarray:
        b, Q = x[:nb], x[nb:].reshape(K, nq)
        uv, z = project_all(b, Q)
        r = (uv - U) * Wt
        r_flat = [(z[k, ib] - z[k, ia]) / (settings.flat_sigma * L) for k, ia, ib, L in flat]
        r_anchor = [across @ (P3[k, m] - p) / sig for k, m, p, sig in anchors]
        return np.concatenate([_robust(r).ravel(), (b - prior_b) / sig_b, ((Q - centre) * inv_q).ravel(), r_flat,
                               np.ravel(r_anchor)])

    M = len(ids)
    n0 = K * M * 2 + nb + K * nq
    n_res = n0 + len(flat) + 3 * len(anchors)
    sparsity = np.zeros((n_res, nb + K * nq), dtype=bool)
    for r, (k, _, _, _) in enumerate(flat):
        sparsity[n0 + r, :nb] = True
        sparsity[n0 + r, nb + k * nq: nb + (k + 1) * nq] = True
    for r, (k, _, _, _) in enumerate(anchors):
        rows = slice(n0 + len(flat) + 3 * r, n0 + len(flat) + 3 * r + 3)
        sparsity[rows, :nb] = True
        sparsity[rows, nb + k * nq: nb + (k + 1) * nq] = True
    for k in range(K):
        rows = slice(k * M * 2, (k + 1) * M * 2)
        sparsity[rows, :nb] = True
        sparsity[rows, nb + k * nq: nb + (k + 1) * nq] = True
    sparsity[K * M * 2 + np.arange(nb), np.arange(nb)] = True
    sparsity[K * M * 2 + nb + np.arange(K * nq), nb + np.arange(K * nq)] = True
    lo_q, hi_q = _bounds(base)
    lo = np.concatenate([np.full(nb, math.log(FACTOR_RANGE[0])), np.tile(lo_q, K)])
    hi = np.concatenate([np.full(nb, math.log(FACTOR_RANGE[1])), np.tile(hi_q, K)])
    x0 = _inside(np.concatenate([prior_b, Q0.ravel()]), lo, hi)
    used = np.array(ws) > 0
    before = np.linalg.norm(project_all(prior_b, Q0)[0] - U, axis=-1)[used]
    res = least_squares(fun, x0, jac_sparsity=sparsity, bounds=(lo, hi), method="trf", x_scale="jac",
                        max_nfev=settings.max_nfev)
    b, Q = res.x[:nb], res.x[nb:].reshape(K, nq)
    after = np.linalg.norm(project_all(b, Q)[0] - U, axis=-1)[used]
    body = body_of(b)
    fitted = scaler.skeleton(body)
    return BodyFit(body, list(frames), np.array([base.clamp(x) for x in Q]),
                   float(np.median(before)) if before.size else float("nan"),
                   float(np.median(after)) if after.size else float("nan"), segment_lengths(fitted), fit_scale,
                   Q0.copy())


# ---------------------------------------------------------------------------------------------- camera
def place_camera(skeleton: Skeleton, camera: Camera, q: np.ndarray) -> tuple[Camera, np.ndarray]:
    """Re-express ``camera`` and pose ``q`` (nq,) of a free-root skeleton in the world of the person:
    the root link's frame at ``q`` becomes the world (origin at the pelvis, the pelvis' own axes), so
    the root joints become 0. Returns (camera in that world, q with zero root)."""
    if skeleton.root_joints.size == 0:
        raise InvalidParameter("place_camera needs a skeleton with a free root")
    q = skeleton.check_q(q, "pose")
    q_zero = q.copy()
    q_zero[skeleton.root_joints] = 0.0
    frame = skeleton.root_frame()
    T_w_root = skeleton.frame_placement(q, frame)  # the person in the provisional world
    T_w0_root = skeleton.frame_placement(q_zero, frame)  # where the URDF puts the root link at q = 0
    T = T_w_root @ np.linalg.inv(T_w0_root)  # new world -> provisional world
    R_new = camera.R @ T[:3, :3]
    t_new = camera.R @ T[:3, 3] + camera.t
    return Camera(camera.K, R_new, t_new, camera.width, camera.height, camera.dist), q_zero


# ---------------------------------------------------------------------------------------------- decisions
#: The root is free when the hips (or shoulders) move more than this many torso lengths from frame 0
#: (in the 90th percentile of the frames with a person), or when the person stands.
ROOT_MOTION = 0.15
def decide_root(names: Sequence[str], uv: np.ndarray, confidence: np.ndarray, *, min_confidence: float = 0.5
                ) -> tuple[str, str]:
    """"fixed" or "free" for a clip from its detections (names (k), uv (T, k, 2) [px], confidence (T, k)),
    and why: free when the person stands (ankles well below the hips) or the hips (else the shoulders)
    move more than :data:`ROOT_MOTION` torso lengths from where they were at the first frame with a person."""
    hip, ok_h = landmark_mid(uv, confidence, names, "left_hip", "right_hip", min_confidence)
    sh, ok_s = landmark_mid(uv, confidence, names, "left_shoulder", "right_shoulder", min_confidence)
    both = ok_h & ok_s
    if not both.any():
        return "fixed", "no shoulders and hips detected: the root is held where the model puts it"
    torso = float(np.median(np.linalg.norm(sh[both] - hip[both], axis=1)))
    if not torso > 0:
        return "fixed", "the detected torso has no length"
    stand = standing(names, uv, confidence)
    if stand.sum() >= max(3, 0.3 * both.sum()):
        return "free", f"the person stands (in {100 * stand.mean():.0f} % of the frames)"
    track, ok = (hip, ok_h) if ok_h.sum() >= 0.5 * ok_s.sum() else (sh, ok_s)
    first = int(np.flatnonzero(ok)[0])
    moved = np.linalg.norm(track[ok] - track[first], axis=1) / torso
    p90 = float(np.percentile(moved, 90))
    if p90 > ROOT_MOTION:
        return "free", f"the person moves: the {'hips' if track is hip else 'shoulders'} go {p90:.2f} torso lengths " \
                       "from where they start (90th percentile)"
    return "fixed", f"the person stays in place (hips within {p90:.2f} torso lengths, 90th percentile)"


def body_frames(evidence: KeypointEvidence, targets: Sequence[FrameKeypoints | None], n: int) -> list[int]:
    """Up to ``n`` frames for :func:`fit_body`: frame 0, for each segment the frame where its detected
    ends lie farthest apart relative to the torso (where it is seen at its longest), then frames spread
    evenly among the rest; only frames with detections."""
    ok = [i for i, t in enumerate(targets) if t is not None and t.n_detected >= 3]
    if not ok:
        return []
    chosen = [ok[0]]
    names = evidence.model_names
    from .body import SEGMENTS

    for pairs in SEGMENTS.values():
        for a, b in pairs:
            if a not in names or b not in names:
                continue
            ia, ib = names.index(a), names.index(b)
            best, val = None, -1.0
            for i in ok:
                t = targets[i]
                if t.weight[ia] > 0 and t.weight[ib] > 0:
                    v = float(np.linalg.norm(t.uv[ib] - t.uv[ia])) / t.sigma
                    if v > val:
                        best, val = i, v
            if best is not None and best not in chosen:
                chosen.append(best)
    for i in np.linspace(0, len(ok) - 1, max(n, 2)).round().astype(int):
        if len(chosen) >= n:
            break
        if ok[i] not in chosen:
            chosen.append(ok[i])
    return sorted(chosen[:max(n, 1)] if len(chosen) > n else chosen)



#: Segments whose length the detector's metric landmarks give, as (model keypoints, landmarks) pairs
#: of end points (a pair of names is their midpoint).
_WORLD_SEGMENTS: dict[str, tuple[tuple[object, object], tuple[object, object]]] = {
    "shoulder_width": (("left_shoulder", "right_shoulder"), ("left_shoulder", "right_shoulder")),
    "upper_arm": (("left_shoulder", "left_elbow"), ("left_shoulder", "left_elbow")),
    "forearm": (("left_elbow", "left_wrist"), ("left_elbow", "left_wrist")),
    "trunk": (((("left_shoulder", "right_shoulder")), "pelvis"),
              (("left_shoulder", "right_shoulder"), ("left_hip", "right_hip"))),
}


def detector_body_prior(skeleton: Skeleton, names: Sequence[str], world: np.ndarray, confidence: np.ndarray,
                        *, min_confidence: float = 0.5) -> tuple[BodyShape, dict[str, float]] | None:
    """A body prior from a detector's metric 3-D landmarks (MediaPipe's ``world``, (T, k, 3) [m]): per
    segment of :data:`_WORLD_SEGMENTS`, the median length over frames (both sides for the limbs) over the
    model's length between the corresponding keypoints; the overall scale is the median of those ratios
    and each segment's factor its ratio over the scale. The detector learned what people are like, so
    its sizes are a better prior for an unknown person than one model's (one view alone cannot tell
    size from distance). Returns (prior, the ratios) or None when too little was detected."""
    names = list(names)
    kp = skeleton.keypoints
    q = skeleton.clamp(np.zeros(skeleton.nq))

    def model_point(spec: object) -> np.ndarray | None:
        pts = [spec] if isinstance(spec, str) else list(spec)  # type: ignore[arg-type]
        if any(p not in kp for p in pts):
            return None
        return skeleton.frame_positions(q, [kp[p] for p in pts]).mean(axis=0)

    def landmark(spec: object, side: str) -> tuple[np.ndarray, np.ndarray] | None:
        pts = [spec] if isinstance(spec, str) else list(spec)  # type: ignore[arg-type]
        pts = [p.replace("left_", f"{side}_") if len(pts) == 1 else p for p in pts]
        if any(p not in names for p in pts):
            return None
        idx = [names.index(p) for p in pts]
        return world[:, idx].mean(axis=1), confidence[:, idx].min(axis=1)

    ratios: dict[str, float] = {}
    for seg, (model_ends, marks) in _WORLD_SEGMENTS.items():
        a, b = model_point(model_ends[0]), model_point(model_ends[1])
        if a is None or b is None or np.linalg.norm(b - a) < 1e-3:
            continue
        lengths = []
        for side in (("left", "right") if seg in ("upper_arm", "forearm") else ("left",)):
            la, lb = landmark(marks[0], side), landmark(marks[1], side)
            if la is None or lb is None:
                continue
            ok = (la[1] >= min_confidence) & (lb[1] >= min_confidence)
            d = np.linalg.norm(lb[0][ok] - la[0][ok], axis=1)
            lengths.extend(d[np.isfinite(d)].tolist())
        if len(lengths) >= 5:
            ratios[seg] = float(np.median(lengths) / np.linalg.norm(b - a))
    if len(ratios) < 2:
        return None
    lo, hi = FACTOR_RANGE
    s = float(np.clip(np.median(list(ratios.values())), lo, hi))
    return BodyShape(s, {k: float(np.clip(v / s, lo, hi)) for k, v in ratios.items()}), ratios
