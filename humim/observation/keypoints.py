"""2-D keypoint detections as evidence: a robust, confidence-weighted reprojection term of p(I | q).

A detector (``humim detect``, or any other, see docs/detections.md) gives per frame the pixel position
and a confidence of named body landmarks. :class:`KeypointEvidence` matches them to the skeleton's
keypoint frames (:data:`DETECTION_MAP`: a model keypoint <- the mean of one or more detected
landmarks, e.g. ``left_hand`` <- the left index and pinky knuckles, ``head`` <- the two ears) and scores
a batch of configurations by

    -log p_K(I | q) = α_K Σ_m c_m log(1 + r_m² / 2),   r_m = |π(x_m(q)) - u_m| / σ          [nats]

(a Student-t / Cauchy-like loss: a keypoint the detector got wrong costs at most a few nats more the
farther it is, instead of dragging the pose onto it), with c_m the landmark's confidence (the
smallest of its constituents; landmarks under ``min_confidence`` are left out) and σ a fraction of
the person's torso in the image (shoulders to hips; a far person gets a tighter σ in pixels, the same
in body lengths). Left/right swaps (a detector that takes the person's left for the right, as
BlazePose does now and then) are tolerated: the cost is the smaller of the landmarks as given and
left/right exchanged, the exchange paying ``swap_penalty`` nats.

A standing person on a known floor (the scene's ``floor`` height along the world's up axis): in frames
where the detections show them standing (ankles and knees well below the hips), the camera ray through
the middle of the ankles meets the floor (raised by the ankles' height) at the point F the person stands
on, and the pelvis is about above it:

    -log p_F(I | q) = α_F |P⊥ (x_pelvis(q) - F)|² / (2 σ_F²)          (P⊥: across the up axis)

One view cannot tell a small person near the camera from a big one far away; the feet on the floor can.

A detector that also gives metric 3-D landmarks (MediaPipe's ``world``, in axes about the camera's:
x right, y down, z away) says which way each arm segment points in depth, which one view leaves open
(an elbow in front of the shoulder or behind it projects alike). Per arm segment s (shoulder -> elbow,
elbow -> wrist) with that direction d_s (turned into the world by the camera's rotation),

    -log p_D(I | q) = α_D Σ_s c_s (1 - cos ∠(x_b(q) - x_a(q), d_s))

(read with the same left/right assignment as the 2-D term).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..camera import Camera
from ..detect import KEYPOINT_LANDMARKS
from ..detect import mirror_name as _mirror
from ..exceptions import InvalidParameter, check_numbers
from ..skeleton import Skeleton

#: Model keypoint name -> the detector landmarks whose mean it is (:data:`humim.detect.KEYPOINT_LANDMARKS`).
#: A model keypoint is used when the skeleton reports it and every landmark is detected; ``pelvis`` (the
#: hips' midpoint) only when the skeleton has no hip frames.
DETECTION_MAP = KEYPOINT_LANDMARKS


def mirror_name(name: str) -> str:
    """``left_x`` <-> ``right_x`` (a name with no side unchanged)."""
    return _mirror(name) or name


#: A person stands when the ankles are detected this many torso lengths or more below the hips and the
#: knees :data:`STANDING_KNEES` (a standing adult seen level: ankles about 1.8, knees 0.9; from a camera
#: 1.9 m high looking down (pose2sim_demo), foreshortened to 1.15 and 0.68 (medians); seated with the
#: feet on the floor: knees 0.1-0.45, the thighs pointing at the camera), with the legs' confidence at
#: least :data:`LEG_CONFIDENCE` (a detector guessing legs it cannot see, e.g. below the image's edge,
#: gives less: ~0.6 for a seated synthetic person without legs).
STANDING_ANKLES = 1.0
STANDING_KNEES = 0.5
LEG_CONFIDENCE = 0.8


#: Height of the ankle landmarks above the floor [m] (Winter 2009: lateral malleolus at 0.039 H).
ANKLE_HEIGHT = 0.07
def landmark_mid(uv: np.ndarray, conf: np.ndarray, names: Sequence[str], a: str, b: str, min_conf: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Midpoint (T, 2) of two landmarks over frames (uv (T, k, 2), conf (T, k)) and whether both were
    detected with ``min_conf`` (T,)."""
    if a not in names or b not in names:
        T = len(uv)
        return np.full((T, 2), np.nan), np.zeros(T, dtype=bool)
    i, j = list(names).index(a), list(names).index(b)
    ok = (conf[:, i] >= min_conf) & (conf[:, j] >= min_conf) & np.isfinite(uv[:, [i, j]]).all(axis=(1, 2))
    return 0.5 * (uv[:, i] + uv[:, j]), ok


def standing(names: Sequence[str], uv: np.ndarray, confidence: np.ndarray) -> np.ndarray:
    """(T,) bool: frames where the detections show a standing person (:data:`STANDING_ANKLES`)."""
    hip, ok_h = landmark_mid(uv, confidence, names, "left_hip", "right_hip", 0.5)
    sh, ok_s = landmark_mid(uv, confidence, names, "left_shoulder", "right_shoulder", 0.5)
    ank, ok_a = landmark_mid(uv, confidence, names, "left_ankle", "right_ankle", LEG_CONFIDENCE)
    kn, ok_k = landmark_mid(uv, confidence, names, "left_knee", "right_knee", LEG_CONFIDENCE)
    ok = ok_h & ok_s & ok_a & ok_k
    torso = np.where(ok, np.linalg.norm(sh - hip, axis=1), np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        legs = ((ank[:, 1] - hip[:, 1]) / torso >= STANDING_ANKLES) & ((kn[:, 1] - hip[:, 1]) / torso >= STANDING_KNEES)
    return ok & legs


@dataclass(frozen=True)
class KeypointParams:
    """Parameters of the keypoint term.

    Attributes:
        alpha: α_K, nats per unit of c log(1 + r²/2) [nats]; 0 disables the term.
        sigma_torso: σ as a fraction of the torso's image length (shoulder centre to hip centre) [1].
        sigma_min_px: lower bound of σ [px, full resolution].
        sigma_default_px: σ when no torso is detected, per 1000 px of image width [px].
        min_confidence: landmarks below this confidence are left out [0-1].
        swap_penalty: cost of reading the detections with left and right exchanged [nats].
        alpha_floor: α_F of the floor term [nats]; 0 disables it.
        floor_sigma: σ_F, how far a standing person's pelvis is from above their feet [m].
        alpha_direction: α_D of the 3-D direction term [nats]; 0 (default) disables it: on the real footage
            2 changed nothing and 10 made the other view's error worse (docs/experiments.md), although the
            detector's arm directions agree with the two-view triangulation (median cosine 0.85-0.98).
        alpha_views: α_K instead of ``alpha`` when two or more views have detections
            (:func:`humim.pipeline.track_views`): the keypoints are then located in 3-D, and the silhouettes of a
            model body that is not the person's (no legs, another trunk) must not outvote them. Measured
            (docs/views.md): real footage with both views 40 -> 22 mm against the detections' triangulation
            (its pelvis followed instead of lagging the walking person by up to 0.4 m); six synthetic clips with
            2 views and humim's detector, which is biased on humim's renders, 50 -> 53 mm.
    """

    alpha: float = 3.0
    sigma_torso: float = 0.08
    sigma_min_px: float = 2.0
    sigma_default_px: float = 15.0
    min_confidence: float = 0.5
    swap_penalty: float = 2.0
    alpha_floor: float = 1.0
    floor_sigma: float = 0.12
    alpha_direction: float = 0.0
    alpha_views: float = 12.0

    def __post_init__(self) -> None:
        check_numbers(self, ("alpha", "sigma_torso", "sigma_min_px", "sigma_default_px", "swap_penalty", "alpha_floor",
                             "alpha_direction", "alpha_views"), positive=False)
        if not 0.0 <= self.min_confidence <= 1.0:
            raise InvalidParameter(f"KeypointParams.min_confidence must be in [0, 1], got {self.min_confidence!r}")
        if not (np.isfinite(self.floor_sigma) and self.floor_sigma > 0):
            raise InvalidParameter(f"KeypointParams.floor_sigma must be finite and > 0 [m], got {self.floor_sigma!r}")


@dataclass(frozen=True)
class FrameKeypoints:
    """One frame's detections matched to the model: per model keypoint m the target uv (M, 2) [px], the
    weight c_m (M,) (0 = not detected), σ [px], the same with left and right exchanged, and the floor
    point F a standing person stands on (3,) [m, world], or None."""

    uv: np.ndarray
    weight: np.ndarray
    sigma: float
    uv_swapped: np.ndarray
    weight_swapped: np.ndarray
    floor_point: np.ndarray | None = None
    spread: np.ndarray | None = None  # (M,) per keypoint, added to σ in quadrature [px] (KeypointEvidence.calibrate)
    directions: np.ndarray | None = None  # (S, 3) arm segments' directions (world), as read and swapped: (2, S, 3)
    direction_weight: np.ndarray | None = None  # (2, S)

    @property
    def n_detected(self) -> int:
        """Model keypoints with a detection in this frame."""
        return int(np.count_nonzero(self.weight))


class KeypointEvidence:
    """Detections of a detector vocabulary ``names`` matched to a skeleton's keypoints.

    Args:
        skeleton: the tracked skeleton (``keypoints``: model keypoint name -> frame).
        camera: the video's camera (full resolution: detections are in the video's pixels).
        names: the detector's landmark names (keypoints2d.npz ``names``).
        params: :class:`KeypointParams`.
        mapping: model keypoint -> landmark names (default :data:`DETECTION_MAP`).
        floor: the floor's height along ``up`` [m, world] (scene.json ``floor``), or None: no floor term.
        up: the world's up axis (default +z).

    Attributes:
        model_names: the model keypoints that can be matched, in order (M).
        frame_ids: their Pinocchio frame ids (M).
    """

    def __init__(self, skeleton: Skeleton, camera: Camera, names: Sequence[str],
                 params: KeypointParams | None = None, mapping: Mapping[str, Sequence[str]] | None = None, *,
                 floor: float | None = None, up: Sequence[float] = (0.0, 0.0, 1.0)) -> None:
        self.params = params if params is not None else KeypointParams()
        self.camera = camera
        index = {str(n): i for i, n in enumerate(names)}
        mapping = dict(DETECTION_MAP if mapping is None else mapping)
        kp = skeleton.keypoints
        has_hips = "left_hip" in kp and "right_hip" in kp
        self.model_names: list[str] = []
        cols: list[list[int]] = []
        for model_name, det in mapping.items():
            if model_name not in kp:
                continue
            if not det or any(d not in index for d in det):
                continue
            self.model_names.append(model_name)
            cols.append([index[d] for d in det])
        self.frame_ids: list[int] = [skeleton.frame_id(kp[m]) for m in self.model_names]
        self._cols = cols
        self._width = max(len(c) for c in cols) if cols else 1
        k = len(names)
        # (M, width) landmark indices, padded with the first; the swapped ones read the mirrored landmarks
        self._idx = np.array([c + [c[0]] * (self._width - len(c)) for c in cols], dtype=int).reshape(-1, self._width)
        mirrored = [index.get(mirror_name(str(names[i])), i) for i in range(k)]
        self._idx_swapped = np.array(mirrored, dtype=int)[self._idx] if k else self._idx
        self._torso = [index.get(n) for n in ("left_shoulder", "right_shoulder", "left_hip", "right_hip")]
        self._legs = [index.get(n) for n in ("left_knee", "right_knee", "left_ankle", "right_ankle")]
        self.n_names = k
        self.floor = None if floor is None else float(floor)
        self.up = np.asarray(up, dtype=float)
        self._across = np.eye(3) - np.outer(self.up, self.up)
        self.pelvis = self.model_names.index("pelvis") if "pelvis" in self.model_names else None
        # with hip frames the hips are matched themselves; the pelvis stays only for the floor term
        self._pelvis_unweighted = has_hips and self.pelvis is not None
        # arm segments seen in 3-D: (model keypoint a, b, landmark a, b) and their mirrored landmarks
        self._dirs: list[tuple[int, int, int, int, int, int]] = []
        for side in ("left", "right"):
            for a, b in ((f"{side}_shoulder", f"{side}_elbow"), (f"{side}_elbow", f"{side}_wrist")):
                if a in self.model_names and b in self.model_names and a in index and b in index:
                    ma, mb = mirror_name(a), mirror_name(b)
                    self._dirs.append((self.model_names.index(a), self.model_names.index(b), index[a], index[b],
                                       index.get(ma, index[a]), index.get(mb, index[b])))
        #: per model keypoint, the detector's error at a known pose in torso lengths (:meth:`calibrate`)
        self.bias = np.zeros(self.n_model)

    @property
    def n_model(self) -> int:
        """Number of model keypoints that detections can match (M)."""
        return len(self.model_names)

    def frame(self, uv: np.ndarray, confidence: np.ndarray, world: np.ndarray | None = None) -> FrameKeypoints:
        """Match one frame's detections: uv (k, 2) [px] (NaN where undetected), confidence (k,) in [0, 1],
        and optionally the detector's metric landmarks (k, 3) [m, about the camera's axes]."""
        uv = np.asarray(uv, dtype=float).reshape(self.n_names, 2)
        c = np.asarray(confidence, dtype=float).reshape(self.n_names)
        ok = np.isfinite(uv).all(axis=1) & np.isfinite(c) & (c >= self.params.min_confidence)
        c = np.where(ok, c, 0.0)

        def gather(idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            w = c[idx].min(axis=1) if idx.size else np.zeros(0)
            pts = np.where(ok[idx][..., None], uv[idx], 0.0).mean(axis=1) if idx.size else np.zeros((0, 2))
            return pts.reshape(-1, 2), w

        u, w = gather(self._idx)
        us, ws = gather(self._idx_swapped)
        if self._pelvis_unweighted:
            w[self.pelvis] = ws[self.pelvis] = 0.0
        sigma = self._sigma(uv, ok)
        spread = self.bias * sigma / self.params.sigma_torso if self.bias.any() else None
        dirs = dw = None
        if world is not None and self._dirs:
            W = np.asarray(world, dtype=float).reshape(self.n_names, 3)
            dirs = np.zeros((2, len(self._dirs), 3))
            dw = np.zeros((2, len(self._dirs)))
            for s_, (_, _, la, lb, ma, mb) in enumerate(self._dirs):
                for r, (i, j) in enumerate(((la, lb), (ma, mb))):
                    v = W[j] - W[i]
                    n = float(np.linalg.norm(v))
                    if np.isfinite(n) and n > 1e-6 and ok[i] and ok[j]:
                        dirs[r, s_] = self.camera.R.T @ (v / n)  # camera axes -> world
                        dw[r, s_] = min(c[i], c[j])
        return FrameKeypoints(u, w, sigma, us, ws, self._floor_point(uv, c), spread, dirs, dw)

    def calibrate(self, targets: FrameKeypoints, points: np.ndarray, *, limit: float = 0.5) -> np.ndarray:
        """Learn how far the detector is off on this video from a frame whose pose is known (init.json's):
        per model keypoint, the distance [px] between its detection and the projection of ``points``
        (M, 3) [m, world], in torso lengths (capped at ``limit``). From then on that keypoint's σ is
        widened in quadrature by this much (a detector that misplaces a limb on this person, lighting
        or rendering is trusted less there). Returns the biases [torso lengths]."""
        uv = self.camera.project(np.asarray(points, dtype=float).reshape(self.n_model, 3))
        torso = targets.sigma / self.params.sigma_torso
        res = np.linalg.norm(uv - targets.uv, axis=1) / max(torso, 1e-9)
        self.bias = np.where(targets.weight > 0, np.minimum(res, limit), 0.0)
        return self.bias.copy()

    def _floor_point(self, uv: np.ndarray, c: np.ndarray) -> np.ndarray | None:
        """Where a standing person stands on the floor, from the ankles' ray (None: no floor, not standing)."""
        if self.floor is None or self.pelvis is None or None in self._torso or None in self._legs:
            return None
        ls, rs, lh, rh = self._torso
        lk, rk, la, ra = self._legs
        if min(c[[ls, rs, lh, rh]]) < self.params.min_confidence or min(c[[lk, rk, la, ra]]) < LEG_CONFIDENCE:
            return None
        hip = 0.5 * (uv[lh] + uv[rh])
        torso = float(np.linalg.norm(0.5 * (uv[ls] + uv[rs]) - hip))
        ankle = 0.5 * (uv[la] + uv[ra])
        knee = 0.5 * (uv[lk] + uv[rk])
        if not (torso > 0 and (ankle[1] - hip[1]) / torso >= STANDING_ANKLES
                and (knee[1] - hip[1]) / torso >= STANDING_KNEES):
            return None
        o, d = self.camera.ray(ankle)
        denom = float(d @ self.up)
        s = (self.floor + ANKLE_HEIGHT - float(o @ self.up)) / denom if abs(denom) > 1e-6 else -1.0
        return o + s * d if s > 0 else None

    def _sigma(self, uv: np.ndarray, ok: np.ndarray) -> float:
        p = self.params
        ls, rs, lh, rh = self._torso
        if None not in (ls, rs, lh, rh) and ok[[ls, rs, lh, rh]].all():
            torso = float(np.linalg.norm(0.5 * (uv[ls] + uv[rs]) - 0.5 * (uv[lh] + uv[rh])))
            return max(p.sigma_min_px, p.sigma_torso * torso)
        if None not in (ls, rs) and ok[[ls, rs]].all():  # shoulders only: the torso is ~1.6 shoulder widths
            return max(p.sigma_min_px, p.sigma_torso * 1.6 * float(np.linalg.norm(uv[ls] - uv[rs])))
        return max(p.sigma_min_px, p.sigma_default_px * self.camera.width / 1000.0)

    def cost(self, targets: FrameKeypoints, points: np.ndarray) -> np.ndarray:
        """-log p_K [nats] (N,) of model keypoint world positions ``points`` (N, M, 3) [m]."""
        p = self.params
        N = points.shape[0]
        if p.alpha == 0 or self.n_model == 0 or not (targets.weight.any() or targets.weight_swapped.any()):
            return np.zeros(N)
        uv = self.camera.project(points.reshape(-1, 3)).reshape(N, self.n_model, 2)
        behind = self.camera.depth(points.reshape(-1, 3)).reshape(N, self.n_model) <= 0.05
        s2 = 2.0 * targets.sigma ** 2
        if targets.spread is not None:
            s2 = s2 + 2.0 * targets.spread ** 2  # (M,)

        def one(u: np.ndarray, w: np.ndarray) -> np.ndarray:
            r2 = np.sum((uv - u[None]) ** 2, axis=-1) / s2
            r2 = np.where(behind, 1e6, r2)  # a keypoint behind the camera explains no detection
            return np.sum(w[None] * np.log1p(r2), axis=1)

        plain = p.alpha * one(targets.uv, targets.weight)
        swapped = p.alpha * one(targets.uv_swapped, targets.weight_swapped) + p.swap_penalty
        if targets.directions is not None and p.alpha_direction > 0:
            ia = [d[0] for d in self._dirs]
            ib = [d[1] for d in self._dirs]
            v = points[:, ib] - points[:, ia]  # (N, S, 3)
            v /= np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)
            for r, total in ((0, plain), (1, swapped)):
                cos = np.einsum("nsk,sk->ns", v, targets.directions[r])
                total += p.alpha_direction * np.sum(targets.direction_weight[r] * (1.0 - cos), axis=1)
        out = np.minimum(plain, swapped)
        if targets.floor_point is not None and p.alpha_floor > 0 and self.pelvis is not None:
            off = (points[:, self.pelvis] - targets.floor_point) @ self._across
            out = out + p.alpha_floor * np.sum(off * off, axis=1) / (2 * p.floor_sigma ** 2)
        return out
