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
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..camera import Camera
from ..exceptions import InvalidParameter
from ..skeleton import Skeleton

#: Model keypoint name -> detector landmark names whose mean it is (BlazePose names; the COCO
#: names nose, left_eye, left_ear, left_shoulder, left_elbow, left_wrist, left_hip, left_knee,
#: left_ankle are a subset). A model keypoint is used when the skeleton reports it and every
#: landmark is detected. ``pelvis`` <- the hips is used only when the skeleton has no hip frames.
DETECTION_MAP: dict[str, tuple[str, ...]] = {
    "head": ("left_ear", "right_ear"),
    "left_shoulder": ("left_shoulder",), "right_shoulder": ("right_shoulder",),
    "left_elbow": ("left_elbow",), "right_elbow": ("right_elbow",),
    "left_wrist": ("left_wrist",), "right_wrist": ("right_wrist",),
    "left_hand": ("left_index", "left_pinky"), "right_hand": ("right_index", "right_pinky"),
    "pelvis": ("left_hip", "right_hip"),
    "left_hip": ("left_hip",), "right_hip": ("right_hip",),
    "left_knee": ("left_knee",), "right_knee": ("right_knee",),
    "left_ankle": ("left_ankle",), "right_ankle": ("right_ankle",),
    "left_foot": ("left_foot_index",), "right_foot": ("right_foot_index",),
}


def mirror_name(name: str) -> str:
    """``left_x`` <-> ``right_x`` (other names unchanged)."""
    if name.startswith("left_"):
        return "right_" + name[5:]
    if name.startswith("right_"):
        return "left_" + name[6:]
    return name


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
    """

    alpha: float = 3.0
    sigma_torso: float = 0.08
    sigma_min_px: float = 2.0
    sigma_default_px: float = 15.0
    min_confidence: float = 0.5
    swap_penalty: float = 2.0

    def __post_init__(self) -> None:
        for name in ("alpha", "sigma_torso", "sigma_min_px", "sigma_default_px", "swap_penalty"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise InvalidParameter(f"KeypointParams.{name} must be finite and >= 0, got {v!r}")
        if not 0.0 <= self.min_confidence <= 1.0:
            raise InvalidParameter(f"KeypointParams.min_confidence must be in [0, 1], got {self.min_confidence!r}")


@dataclass(frozen=True)
class FrameKeypoints:
    """One frame's detections matched to the model: per model keypoint m the target uv (M, 2) [px], the
    weight c_m (M,) (0 = not detected), σ [px], and the same with left and right exchanged."""

    uv: np.ndarray
    weight: np.ndarray
    sigma: float
    uv_swapped: np.ndarray
    weight_swapped: np.ndarray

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

    Attributes:
        model_names: the model keypoints that can be matched, in order (M).
        frame_ids: their Pinocchio frame ids (M).
    """

    def __init__(self, skeleton: Skeleton, camera: Camera, names: Sequence[str],
                 params: KeypointParams | None = None, mapping: Mapping[str, Sequence[str]] | None = None) -> None:
        self.params = params if params is not None else KeypointParams()
        self.camera = camera
        index = {str(n): i for i, n in enumerate(names)}
        mapping = dict(DETECTION_MAP if mapping is None else mapping)
        kp = skeleton.keypoints
        has_hips = "left_hip" in kp and "right_hip" in kp
        self.model_names: list[str] = []
        cols: list[list[int]] = []
        for model_name, det in mapping.items():
            if model_name not in kp or (model_name == "pelvis" and has_hips):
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
        self.n_names = k

    @property
    def n_model(self) -> int:
        """Number of model keypoints that detections can match (M)."""
        return len(self.model_names)

    def frame(self, uv: np.ndarray, confidence: np.ndarray) -> FrameKeypoints:
        """Match one frame's detections: uv (k, 2) [px] (NaN where undetected), confidence (k,) in [0, 1]."""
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
        return FrameKeypoints(u, w, self._sigma(uv, ok), us, ws)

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

        def one(u: np.ndarray, w: np.ndarray) -> np.ndarray:
            r2 = np.sum((uv - u[None]) ** 2, axis=-1) / s2
            r2 = np.where(behind, 1e6, r2)  # a keypoint behind the camera explains no detection
            return np.sum(w[None] * np.log1p(r2), axis=1)

        return np.minimum(p.alpha * one(targets.uv, targets.weight),
                          p.alpha * one(targets.uv_swapped, targets.weight_swapped) + p.swap_penalty)
