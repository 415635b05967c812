"""Clinically named joint angles from segment orientations (ISB, Wu et al. 2005), in degrees.

The angles do not depend on how a URDF splits its joints: they are computed from the world
orientations of anatomical segments (pelvis, thorax, head, humerus, forearm), either

* **frames** (:func:`angles_from_q`): the segments are Pinocchio frames named by a
  :class:`SegmentMap` (with an optional constant rotation per segment, e.g. from
  :meth:`SegmentMap.calibrated` at the anatomical neutral posture); or
* **keypoints** (:func:`angles_from_keypoints`): segment axes built from keypoint positions
  (thorax: pelvis -> neck and the shoulder line; humerus: elbow -> shoulder with the forearm
  giving the second axis, ISB option 2; head: neck -> head), named by a :class:`KeypointMap`.

Anatomical segment frames (internal convention, as the default model's link frames at q = 0):
x forward, y left, z up in the anatomical neutral posture (standing/sitting upright, arms
hanging, thumbs forward). They are converted to ISB axes (X forward, Y up, Z right) and the
left side is mirrored through the thorax's sagittal plane, so that left and right angles
have the same signs. Decompositions (see docs/angles.md for the table of axes and signs):

* trunk = thorax relative to pelvis, neck = head relative to thorax: Cardan Z-X-Y
  (flexion about Z, lateral bending about the floating X, axial rotation about Y).
* shoulder = humerus relative to thorax (humerothoracic), ISB Y-X-Y: plane of elevation,
  elevation, axial rotation; reported clinically as flexion = elevation x sin(plane),
  abduction = elevation x cos(plane) (the components of the humerus' swing rotation vector)
  and internal rotation = the twist of the humerus about its long axis (= plane + ISB axial
  rotation), which stays defined with the arm hanging where Y-X-Y is in gimbal lock.
* elbow = forearm relative to humerus, ISB Z-X-Y: flexion about Z, pronation about Y.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .exceptions import HumimWarning, InvalidFrame, InvalidParameter, ShapeError
from .skeleton import Skeleton

SIDES = ("left", "right")

#: Angle names in the order of :class:`AngleSeries` columns.
ANGLE_NAMES: tuple[str, ...] = (
    "trunk_flexion", "trunk_lateral_bend", "trunk_rotation",
    "neck_flexion", "neck_lateral_bend", "neck_rotation",
    *(f"{s}_{a}" for s in SIDES for a in (
        "shoulder_flexion", "shoulder_abduction", "shoulder_internal_rotation",
        "shoulder_plane_of_elevation", "shoulder_elevation", "elbow_flexion", "forearm_pronation")),
)

#: Human-readable sign conventions of each angle family (positive direction).
ANGLE_SIGNS: dict[str, str] = {
    "trunk_flexion": "forward flexion +, extension -",
    "trunk_lateral_bend": "bending to the right +, to the left -",
    "trunk_rotation": "rotation to the left +, to the right -",
    "neck_flexion": "flexion (chin down) +, extension -",
    "neck_lateral_bend": "bending to the right +, to the left -",
    "neck_rotation": "rotation to the left +, to the right -",
    "shoulder_flexion": "flexion (arm forward) +, extension -",
    "shoulder_abduction": "abduction (arm sideways) +, adduction (across the body) -",
    "shoulder_internal_rotation": "internal +, external -",
    "shoulder_plane_of_elevation": "0 = abduction plane, 90 = flexion plane (ISB)",
    "shoulder_elevation": "angle between humerus and thorax long axes, >= 0 (ISB)",
    "elbow_flexion": "flexion +, hyperextension -",
    "forearm_pronation": "pronation +, supination - (0 = thumb forward, mid-position)",
}

#: ISB axes (X forward, Y up, Z right) as columns in humim's anatomical axes (x fwd, y left, z up).
C_ISB = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
#: Sagittal mirror in ISB coordinates (Z -> -Z): applied to left-side relative rotations.
MIRROR_ISB = np.diag([1.0, 1.0, -1.0])

#: Below this elevation [deg] the plane of elevation is undefined (reported NaN).
MIN_ELEVATION_FOR_PLANE_DEG = 5.0


# ---------------------------------------------------------------------------------------------- maps
def _named(err: InvalidFrame, where: str) -> InvalidFrame:
    """Prefix an InvalidFrame message with the mapping field at fault."""
    err.args = (f"{where}: {err.args[0]}",)
    return err


@dataclass(frozen=True)
class SegmentMap:
    """Which skeleton frames are the anatomical segments (default: humim's upper-body model).

    Attributes:
        pelvis: frame of the pelvis (reference of the trunk angles), or None for the world.
        thorax, head: frames of thorax and head (skull).
        left_humerus, right_humerus, left_forearm, right_forearm: frames of the arm segments
            (the humerus frame *after* the shoulder's axial rotation, the forearm frame after
            pronation/supination). None skips that side's angles.
        offsets: segment field name -> 3x3 rotation R_frame_anatomical (anatomical axes x forward,
            y left, z up in the frame's coordinates). Missing = identity (frame already anatomical).
    """

    pelvis: str | None = "pelvis"
    thorax: str = "thorax"
    head: str | None = "skull"
    left_humerus: str | None = "left_upper_arm"
    right_humerus: str | None = "right_upper_arm"
    left_forearm: str | None = "left_forearm"
    right_forearm: str | None = "right_forearm"
    offsets: Mapping[str, np.ndarray] = field(default_factory=dict)

    SEGMENTS = ("pelvis", "thorax", "head", "left_humerus", "right_humerus", "left_forearm", "right_forearm")

    def frames(self) -> dict[str, str]:
        """segment -> frame name, for the segments that are mapped."""
        return {s: getattr(self, s) for s in self.SEGMENTS if getattr(self, s) is not None}

    def check(self, skeleton: Skeleton) -> None:
        """Raise InvalidFrame (listing the skeleton's frames) if a mapped frame does not exist."""
        for seg, fr in self.frames().items():
            if fr not in skeleton.frame_names:
                raise _named(InvalidFrame(fr, skeleton.frame_names), f"SegmentMap.{seg}")
        for seg, R in self.offsets.items():
            if seg not in self.SEGMENTS:
                raise InvalidParameter(f"SegmentMap.offsets: unknown segment {seg!r}; valid: {self.SEGMENTS}")
            if np.asarray(R).shape != (3, 3):
                raise ShapeError(f"SegmentMap.offsets[{seg!r}] must be 3x3, got {np.asarray(R).shape}")

    def calibrated(self, skeleton: Skeleton, q_neutral: np.ndarray | Mapping[str, float] | None = None,
                   axes: np.ndarray | None = None) -> SegmentMap:
        """A copy whose offsets make every segment's anatomical frame the body axes at ``q_neutral``.

        ``q_neutral`` (joint vector or name -> value, default all zeros) must be the anatomical
        neutral posture: upright, arms hanging, thumbs forward. ``axes`` (3x3, columns forward, left,
        up in world coordinates, see :func:`body_axes`) says where the subject faces; default
        identity: facing world +x, z up.
        """
        self.check(skeleton)
        q0 = _q_of(skeleton, q_neutral)
        skeleton.forward(q0)
        om = skeleton.data.oMf
        U = np.eye(3) if axes is None else np.asarray(axes, dtype=float)
        offs = {seg: om[skeleton.frame_id(fr)].rotation.T @ U for seg, fr in self.frames().items()}
        return replace(self, offsets=offs)

    @classmethod
    def from_json(cls, data: object, source: str = "segment map") -> SegmentMap:
        """A map from a JSON object: segment -> frame name (null skips it), optional ``offsets``
        segment -> 3x3; segments not named keep their defaults. Errors name ``source`` and the key."""
        data = dict(_json_object(data, source))
        offsets = data.pop("offsets", None) or {}
        if not isinstance(offsets, dict):
            raise InvalidParameter(f"{source}: 'offsets' must be an object segment -> 3x3 rotation")
        m = _map_from_json(cls, data, source)
        try:
            offs = {str(k): np.asarray(v, dtype=float) for k, v in offsets.items()}
        except (TypeError, ValueError) as e:
            raise InvalidParameter(f"{source}: 'offsets': {e}") from None
        for k, R in offs.items():
            if k not in cls.SEGMENTS or R.shape != (3, 3):
                raise InvalidParameter(f"{source}: offsets[{k!r}] must be a 3x3 rotation of one of {cls.SEGMENTS}")
        return replace(m, offsets=offs)


@dataclass(frozen=True)
class KeypointMap:
    """Keypoint names used for :func:`angles_from_keypoints` (default: humim's standard names).

    Attributes:
        pelvis, neck, head: midline keypoints (thorax long axis pelvis -> neck, head axis neck -> head).
        left_shoulder, left_elbow, left_wrist, right_*: glenohumeral, elbow and wrist centres.
        min_elbow_flexion_deg: below this elbow flexion the forearm cannot orient the humerus
            about its long axis; shoulder internal rotation is reported as NaN.
    """

    pelvis: str = "pelvis"
    neck: str = "neck"
    head: str | None = "head"
    left_shoulder: str = "left_shoulder"
    left_elbow: str = "left_elbow"
    left_wrist: str = "left_wrist"
    right_shoulder: str = "right_shoulder"
    right_elbow: str = "right_elbow"
    right_wrist: str = "right_wrist"
    min_elbow_flexion_deg: float = 20.0

    @classmethod
    def from_json(cls, data: object, source: str = "keypoint map") -> KeypointMap:
        """A map from a JSON object: field -> keypoint name (null for ``head``); fields not named keep
        their defaults. Errors name ``source`` and the key."""
        return _map_from_json(cls, dict(_json_object(data, source)), source)

    def index(self, names: Sequence[str], key: str) -> int:
        """Position of the keypoint mapped by field ``key`` in ``names``."""
        name = getattr(self, key)
        try:
            return list(names).index(name)
        except ValueError:
            raise _named(InvalidFrame(name, names, what="keypoint"), f"KeypointMap.{key}") from None


def _json_object(data: object, source: str) -> Mapping[str, object]:
    if not isinstance(data, Mapping):
        raise InvalidParameter(f"{source}: must be a JSON object field -> name, got {data!r}")
    return data


def _map_from_json(cls: type, data: Mapping[str, object], source: str) -> object:
    """A SegmentMap / KeypointMap dataclass from field -> value (names as str, optional fields null)."""
    kinds = {f.name: f for f in fields(cls) if f.name != "offsets"}
    kw: dict[str, object] = {}
    for k, v in data.items():
        f = kinds.get(k)
        if f is None:
            raise InvalidParameter(f"{source}: unknown field {k!r}; valid fields: {', '.join(kinds)}")
        if f.type == "float":
            ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
        else:
            ok = isinstance(v, str) or (v is None and "None" in str(f.type))
        if not ok:
            raise InvalidParameter(f"{source}: {k!r} must be {'a number' if f.type == 'float' else 'a name'}"
                                   f"{' or null' if 'None' in str(f.type) else ''}, got {v!r}")
        kw[k] = v
    return cls(**kw)


def read_map(cls: type[SegmentMap] | type[KeypointMap], text: str, option: str) -> SegmentMap | KeypointMap:
    """A SegmentMap / KeypointMap from ``text``: a JSON object, or the path of a JSON file holding one."""
    path = Path(text)
    source = option
    if not text.lstrip().startswith("{") and path.is_file():
        source = f"{option} {path}"
        text = path.read_text(encoding="utf-8-sig")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise InvalidParameter(f"{source}: not a JSON object or a JSON file ({e.msg} at column {e.colno})") from None
    return cls.from_json(data, source)


# ---------------------------------------------------------------------------------------------- result
@dataclass
class AngleSeries:
    """Named angles over time.

    Attributes:
        time: (T,) seconds.
        names: angle names (columns), see :data:`ANGLE_NAMES`.
        values: (T, n) degrees; NaN where an angle is undefined (e.g. not observable from keypoints).
        method: ``"frames"`` or ``"keypoints"``.
    """

    time: np.ndarray
    names: list[str]
    values: np.ndarray
    method: str = "frames"

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.values[:, self.names.index(name)]
        except ValueError:
            raise InvalidFrame(name, self.names, what="angle") from None

    def __len__(self) -> int:
        return len(self.time)

    def __contains__(self, name: object) -> bool:
        return name in self.names

    def as_dict(self) -> dict[str, np.ndarray]:
        """name -> (T,) degrees."""
        return {n: self.values[:, i] for i, n in enumerate(self.names)}

    def with_values(self, values: np.ndarray) -> AngleSeries:
        """Same names/time with new values (T, n)."""
        return AngleSeries(self.time, list(self.names), np.asarray(values, dtype=float), self.method)


# ---------------------------------------------------------------------------------------------- maths
def _q_of(skeleton: Skeleton, q: np.ndarray | Mapping[str, float] | None) -> np.ndarray:
    if q is None:
        return np.zeros(skeleton.nq)
    if isinstance(q, Mapping):
        return skeleton.q_from_dict(q, base=np.zeros(skeleton.nq))
    return skeleton.check_q(q, "q_neutral")


def _normalize(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return v / n


def _to_isb(R_rel: np.ndarray, side: str | None) -> np.ndarray:
    """Relative rotation(s) (..., 3, 3) in anatomical axes -> ISB axes, left side mirrored."""
    R = C_ISB.T @ R_rel @ C_ISB
    if side == "left":
        R = MIRROR_ISB @ R @ MIRROR_ISB
    return R


def zxy_angles(R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cardan angles (a, b, c) [rad] with R = Rz(a) Rx(b) Ry(c), for R of shape (..., 3, 3)."""
    b = np.arcsin(np.clip(R[..., 2, 1], -1.0, 1.0))
    a = np.arctan2(-R[..., 0, 1], R[..., 1, 1])
    c = np.arctan2(-R[..., 2, 0], R[..., 2, 2])
    return a, b, c


def humerothoracic(R: np.ndarray) -> dict[str, np.ndarray]:
    """Shoulder angles [deg] from humerus-relative-to-thorax rotations R (..., 3, 3) in ISB axes (right side).

    Returns plane_of_elevation, elevation, isb_axial_rotation (ISB Y-X-Y, elevation >= 0), and the
    clinical flexion = elev sin(plane), abduction = elev cos(plane), internal_rotation = twist about
    the humerus long axis (= plane + ISB axial rotation).
    """
    cos_el = np.clip(R[..., 1, 1], -1.0, 1.0)
    elev = np.arccos(cos_el)
    ex, ez = -R[..., 0, 1], -R[..., 2, 1]  # elbow direction (-Y_h) in thorax axes, horizontal components
    h = np.hypot(ex, ez)
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(h > 1e-12, elev / np.maximum(h, 1e-300), 1.0)  # elev / sin(elev) -> 1 at 0
    flexion = ex * scale
    abduction = ez * scale
    plane = np.arctan2(ex, ez)
    axial_isb = np.arctan2(-R[..., 1, 0], R[..., 1, 2])
    flat = R.reshape(-1, 3, 3)
    ok = np.isfinite(flat).all(axis=(1, 2))  # frames without a pose (NaN rows: no person) stay NaN, unconverted
    quat = np.full((len(flat), 4), np.nan)
    if ok.any():
        quat[ok] = Rotation.from_matrix(flat[ok]).as_quat()  # x, y, z, w
    quat = quat.reshape(*R.shape[:-2], 4)
    twist = 2.0 * np.arctan2(quat[..., 1], quat[..., 3])
    twist = (twist + math.pi) % (2 * math.pi) - math.pi
    plane_deg = np.degrees(plane)
    plane_deg = np.where(np.degrees(elev) < MIN_ELEVATION_FOR_PLANE_DEG, np.nan, plane_deg)
    return {
        "flexion": np.degrees(flexion), "abduction": np.degrees(abduction),
        "internal_rotation": np.degrees(twist), "plane_of_elevation": plane_deg,
        "elevation": np.degrees(elev), "isb_axial_rotation": np.degrees(axial_isb),
    }


def _cardan_midline(R_isb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(flexion, lateral bend right+, rotation left+) [deg] of a midline segment, Z-X-Y."""
    a, b, c = zxy_angles(R_isb)
    return -np.degrees(a), np.degrees(b), np.degrees(c)


def angles_from_segment_rotations(
    rotations: Mapping[str, np.ndarray], time: np.ndarray | None = None, *, method: str = "frames"
) -> AngleSeries:
    """Angles from world orientations of anatomical segment frames.

    Args:
        rotations: segment name (``pelvis``, ``thorax``, ``head``, ``left_humerus``, ...,
            ``right_forearm``) -> (T, 3, 3) rotations R_world_anatomical (anatomical axes x forward,
            y left, z up at neutral). ``pelvis`` absent = world. ``thorax`` is required.
        time: (T,) seconds (default: frame index).
        method: recorded in the result.
    """
    if "thorax" not in rotations:
        raise InvalidParameter("angles need the 'thorax' segment orientation")
    Rt = np.asarray(rotations["thorax"], dtype=float)
    T = Rt.shape[0]
    out = {n: np.full(T, np.nan) for n in ANGLE_NAMES}
    Rp = np.asarray(rotations["pelvis"], dtype=float) if rotations.get("pelvis") is not None else np.eye(3)
    RtT = np.swapaxes(Rt, -1, -2)
    f, lb, r = _cardan_midline(_to_isb(np.swapaxes(Rp, -1, -2) @ Rt, None))
    out["trunk_flexion"], out["trunk_lateral_bend"], out["trunk_rotation"] = f, lb, r
    if rotations.get("head") is not None:
        f, lb, r = _cardan_midline(_to_isb(RtT @ np.asarray(rotations["head"], dtype=float), None))
        out["neck_flexion"], out["neck_lateral_bend"], out["neck_rotation"] = f, lb, r
    for s in SIDES:
        Rh = rotations.get(f"{s}_humerus")
        if Rh is None:
            continue
        Rh = np.asarray(Rh, dtype=float)
        sh = humerothoracic(_to_isb(RtT @ Rh, s))
        for k in ("flexion", "abduction", "internal_rotation", "plane_of_elevation", "elevation"):
            out[f"{s}_shoulder_{k}"] = sh[k]
        Rf = rotations.get(f"{s}_forearm")
        if Rf is not None:
            a, _b, c = zxy_angles(_to_isb(np.swapaxes(Rh, -1, -2) @ np.asarray(Rf, dtype=float), s))
            out[f"{s}_elbow_flexion"] = np.degrees(a)
            out[f"{s}_forearm_pronation"] = np.degrees(c)
    t = np.arange(T, dtype=float) if time is None else np.asarray(time, dtype=float)
    return AngleSeries(t, list(ANGLE_NAMES), np.stack([out[n] for n in ANGLE_NAMES], axis=1), method)


# ---------------------------------------------------------------------------------------------- frames
def default_segment_map() -> SegmentMap:
    """SegmentMap of the bundled upper-body model (its link frames are anatomical at q = 0)."""
    return SegmentMap()


def segment_rotations_from_q(skeleton: Skeleton, Q: np.ndarray, segments: SegmentMap | None = None
                             ) -> dict[str, np.ndarray]:
    """(T, 3, 3) world rotations of the anatomical segment frames for joint vectors Q (T, nq)."""
    segments = segments or default_segment_map()
    segments.check(skeleton)
    Q = np.atleast_2d(np.asarray(Q, dtype=float))
    if Q.shape[1] != skeleton.nq:
        raise ShapeError(f"Q must have shape (T, {skeleton.nq}) for {skeleton!r}, got {Q.shape}")
    frames = segments.frames()
    fids = {s: skeleton.frame_id(f) for s, f in frames.items()}
    out = {s: np.empty((len(Q), 3, 3)) for s in frames}
    for i, q in enumerate(Q):
        skeleton.forward(q)
        om = skeleton.data.oMf
        for s, fid in fids.items():
            out[s][i] = om[fid].rotation
    for s, off in segments.offsets.items():
        if s in out:
            out[s] = out[s] @ np.asarray(off, dtype=float)
    return out


def angles_from_q(skeleton: Skeleton, Q: np.ndarray, time: np.ndarray | None = None, *,
                  segments: SegmentMap | None = None, axes: np.ndarray | None = None) -> AngleSeries:
    """Clinical angles [deg] from joint vectors Q (T, nq) through the skeleton's frame placements.

    ``axes`` (body forward, left, up as world columns, :func:`body_axes`) is the trunk reference
    when the map has no pelvis (default: the world, z up, facing +x).
    """
    rots = segment_rotations_from_q(skeleton, Q, segments)
    U = _non_identity(axes)
    if "pelvis" not in rots and U is not None:
        rots["pelvis"] = U
    return angles_from_segment_rotations(rots, time, method="frames")


#: Joint step of the finite differences in :func:`angle_sd_from_q` [rad, or m for prismatic joints].
SD_STEP = 1e-3
#: Frames per block in :func:`angle_sd_from_q` (bounds its memory: 2 nq rows per frame).
SD_BLOCK = 256


def angle_sd_from_q(skeleton: Skeleton, Q: np.ndarray, sd: np.ndarray, time: np.ndarray | None = None, *,
                    segments: SegmentMap | None = None, axes: np.ndarray | None = None) -> AngleSeries:
    """Uncertainty [deg] of the clinical angles of :func:`angles_from_q` given each frame's joint uncertainty.

    First-order propagation with independent joints: sd_a^2 = sum_j (da/dq_j)^2 sd_j^2, the gradient by
    central differences of +-:data:`SD_STEP` (angle differences wrapped into +-180 deg). Q, sd: (T, nq) [rad
    or m]; a joint with sd 0 does not count, a non-finite q or sd gives NaN for the angles it moves. The
    linearisation holds for sd small against the curvature of the angle (a few tens of degrees); larger
    values say "not known" more than they measure it.
    """
    Q = np.atleast_2d(np.asarray(Q, dtype=float))
    S = np.atleast_2d(np.asarray(sd, dtype=float))
    if S.shape != Q.shape:
        raise ShapeError(f"sd must have the shape of Q {Q.shape}, got {S.shape}")
    T, n = Q.shape
    base = angles_from_q(skeleton, np.nan_to_num(Q), time, segments=segments, axes=axes)
    var = np.zeros((T, len(base.names)))
    bad = np.zeros((T, len(base.names)), bool)
    moved = np.flatnonzero(np.any(np.isfinite(S) & (S > 0), axis=0) | np.any(~np.isfinite(S), axis=0))
    for b0 in range(0, T, SD_BLOCK):
        rows = slice(b0, min(T, b0 + SD_BLOCK))
        q = np.nan_to_num(Q[rows])
        m = len(q)
        plus = np.repeat(q[:, None, :], len(moved), axis=1)
        minus = plus.copy()
        for k, j in enumerate(moved):
            plus[:, k, j] += SD_STEP
            minus[:, k, j] -= SD_STEP
        both = np.concatenate([plus.reshape(-1, n), minus.reshape(-1, n)])
        vals = angles_from_q(skeleton, both, None, segments=segments, axes=axes).values
        ap, am = vals[: m * len(moved)].reshape(m, len(moved), -1), vals[m * len(moved):].reshape(m, len(moved), -1)
        grad = ((ap - am + 180.0) % 360.0 - 180.0) / (2 * SD_STEP)  # (m, joints, angles) [deg per rad]
        sj = S[rows][:, moved]
        with np.errstate(invalid="ignore"):
            var[rows] = np.nansum((grad * np.nan_to_num(sj, nan=0.0)[..., None]) ** 2, axis=1)
            moves = np.abs(np.nan_to_num(grad)) > 1e-9
            bad[rows] = np.any(moves & ~np.isfinite(sj)[..., None], axis=1)
    out = np.sqrt(var)
    out[bad | ~np.isfinite(base.values)] = np.nan
    out[~np.isfinite(Q).all(axis=1)] = np.nan
    return base.with_values(out)


# ---------------------------------------------------------------------------------------------- keypoints
def _frame_from_axes(z: np.ndarray, y_hint: np.ndarray) -> np.ndarray:
    """Right-handed frames (T, 3, 3), columns x, y, z: z along ``z``, y from ``y_hint`` made orthogonal."""
    z = _normalize(z)
    y = y_hint - np.sum(y_hint * z, axis=-1, keepdims=True) * z
    y = _normalize(y)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=-1)


def _keypoint_midline_frames(kp: np.ndarray, names: Sequence[str], kmap: KeypointMap
                             ) -> tuple[np.ndarray, np.ndarray | None]:
    """Raw (uncalibrated) thorax and head frames (T, 3, 3) from keypoints (T, k, 3)."""
    P = {k: kp[:, kmap.index(names, k)] for k in ("pelvis", "neck", "left_shoulder", "right_shoulder")}
    Kt = _frame_from_axes(P["neck"] - P["pelvis"], P["left_shoulder"] - P["right_shoulder"])
    Kh = None
    if kmap.head is not None and kmap.head in names:
        head = kp[:, kmap.index(names, "head")]
        Kh = _frame_from_axes(head - P["neck"], Kt[..., 1])
    return Kt, Kh


#: World axes named in messages, by (index, sign).
_AXIS_NAMES = {(i, sg): f"{'+' if sg > 0 else '-'}{'xyz'[i]}" for i in range(3) for sg in (1, -1)}
#: Up directions this far from the nearest world axis [deg] are reported (the snapped axis is still used).
UP_AXIS_WARN_DEG = 30.0


def axis_name(v: np.ndarray) -> str:
    """``"+z"``, ``"-y"``, ... for a (snapped) world axis vector."""
    i = int(np.argmax(np.abs(v)))
    return _AXIS_NAMES[(i, 1 if v[i] > 0 else -1)]


def _snap(v: np.ndarray, exclude: int | None = None) -> np.ndarray:
    a = np.abs(v)
    if exclude is not None:
        a[exclude] = -1.0
    i = int(np.argmax(a))
    out = np.zeros(3)
    out[i] = 1.0 if v[i] > 0 else -1.0
    return out


def body_axes(keypoints: np.ndarray, names: Sequence[str], kmap: KeypointMap | None = None,
              neutral: np.ndarray | None = None, source: str = "keypoints") -> np.ndarray | None:
    """World directions (columns forward, left, up) of the body, each snapped to a signed world axis.

    humim's world is z up, x forward (REP 103) unless a URDF says otherwise; this reads the URDF's
    choice from the data. Up = the pelvis -> neck direction (pelvis -> head without a neck
    keypoint) of the neutral posture's keypoints ``neutral`` (k, 3) when given, else its mean over
    the frames of ``keypoints`` (T, k, 3) [m]; left = right -> left shoulder of the neutral posture,
    made perpendicular to up (without a neutral posture: forward = world +x when up is not along x,
    as in REP 103 and OpenSim). Returns None when the keypoints do not include the pelvis and a
    neck or head (callers then assume z up, x forward). An up direction more than
    :data:`UP_AXIS_WARN_DEG` from the nearest axis is reported as a HumimWarning naming ``source``.
    The default model in its z-up world gives exactly the identity.
    """
    kmap = kmap or KeypointMap()
    names = list(names)
    pts = np.asarray(neutral, dtype=float)[None] if neutral is not None else np.asarray(keypoints, dtype=float)
    top = kmap.neck if kmap.neck in names else kmap.head
    if kmap.pelvis not in names or top is None or top not in names:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN frames
        d = np.nanmean(pts[:, names.index(top)] - pts[:, names.index(kmap.pelvis)], axis=0)
    if not np.isfinite(d).all() or np.linalg.norm(d) < 1e-9:
        return None
    up = _snap(d)
    off = math.degrees(math.acos(min(1.0, abs(float(d @ up)) / float(np.linalg.norm(d)))))
    if off > UP_AXIS_WARN_DEG:
        warnings.warn(f"{source}: the body's up direction ({kmap.pelvis} -> {top}) is {off:.0f} deg from the "
                      f"nearest world axis {axis_name(up)}; angles and exports take {axis_name(up)} as up",
                      HumimWarning, stacklevel=2)
    iu = int(np.argmax(np.abs(up)))
    left = None
    if neutral is not None and kmap.left_shoulder in names and kmap.right_shoulder in names:
        s = pts[0, names.index(kmap.left_shoulder)] - pts[0, names.index(kmap.right_shoulder)]
        if np.isfinite(s).all() and np.linalg.norm(s - (s @ up) * up) > 1e-9:
            left = _snap(s, exclude=iu)
    if left is None:
        fwd = np.array([1.0, 0.0, 0.0]) if iu != 0 else np.array([0.0, 1.0, 0.0])
        left = np.cross(up, fwd)
    return np.stack([np.cross(left, up), left, up], axis=1)


def _non_identity(axes: np.ndarray | None) -> np.ndarray | None:
    """Body axes as an array, or None for the identity (z up, facing +x: results kept bit for bit)."""
    if axes is None or np.array_equal(axes, np.eye(3)):
        return None
    U = np.asarray(axes, dtype=float)
    if U.shape != (3, 3):
        raise ShapeError(f"axes must be 3x3 (columns forward, left, up), got {U.shape}")
    return U


def _times(R: np.ndarray, U: np.ndarray | None) -> np.ndarray:
    return R if U is None else R @ U


def angles_from_keypoints(
    keypoints: np.ndarray, names: Sequence[str], time: np.ndarray | None = None, *,
    kmap: KeypointMap | None = None, neutral: np.ndarray | None = None, axes: np.ndarray | None = None,
) -> AngleSeries:
    """Clinical angles [deg] from world keypoints alone.

    Segment axes: thorax z = pelvis -> neck, y = right -> left shoulder (made orthogonal); head
    z = neck -> head with the thorax's y; humerus long axis = elbow -> shoulder, its lateral axis
    perpendicular to humerus and forearm (ISB option 2); elbow flexion = angle between the
    upper-arm and forearm lines. The trunk reference is the world (x forward, z up).
    Not observable from these keypoints (NaN): neck rotation, forearm pronation, and shoulder
    internal rotation when the elbow flexion is below ``kmap.min_elbow_flexion_deg``.

    Args:
        keypoints: (T, k, 3) world positions [m]; names: (k,) keypoint names.
        time: (T,) seconds.
        kmap: keypoint names of the segments (default: humim's standard names).
        neutral: (k, 3) keypoints in the anatomical neutral posture: thorax and head frames are
            calibrated so their angles are zero there (e.g. the head keypoint lies in front of the
            neck). None: no calibration.
        axes: (3, 3) world directions of the body's forward, left, up axes (columns; see
            :func:`body_axes`): the trunk reference and the neutral posture's orientation.
            None: identity (z up, facing +x).
    """
    kmap = kmap or KeypointMap()
    kp = np.asarray(keypoints, dtype=float)
    if kp.ndim != 3 or kp.shape[1:] != (len(names), 3):
        raise ShapeError(f"keypoints must have shape (T, {len(names)}, 3), got {kp.shape}")
    Kt, Kh = _keypoint_midline_frames(kp, names, kmap)
    U = _non_identity(axes)
    if neutral is not None:
        n = np.asarray(neutral, dtype=float)[None]
        if n.shape[1:] != (len(names), 3):
            raise ShapeError(f"neutral keypoints must have shape ({len(names)}, 3), got {n.shape[1:]}")
        Kt0, Kh0 = _keypoint_midline_frames(n, names, kmap)
        Kt = _times(Kt @ np.swapaxes(Kt0[0], -1, -2), U)
        if Kh is not None and Kh0 is not None:
            # head frame is built from the thorax's y axis: calibrate relative to the calibrated thorax
            Kh = _times(Kh @ np.swapaxes(Kh0[0], -1, -2), U)
    rots: dict[str, np.ndarray | None] = {"pelvis": U, "thorax": Kt, "head": Kh}
    res = angles_from_segment_rotations(rots, time, method="keypoints")
    vals = res.as_dict()
    vals["neck_rotation"][:] = np.nan  # the head axis neck -> head carries no rotation about itself
    RtT = np.swapaxes(Kt, -1, -2)
    T = len(kp)
    for s in SIDES:
        sh = kp[:, kmap.index(names, f"{s}_shoulder")]
        el = kp[:, kmap.index(names, f"{s}_elbow")]
        wr = kp[:, kmap.index(names, f"{s}_wrist")]

        mirror = np.array([1.0, 1.0, -1.0]) if s == "left" else np.ones(3)

        def local(v: np.ndarray, mirror: np.ndarray = mirror) -> np.ndarray:
            """World vectors (T, 3) -> thorax ISB axes (left side mirrored)."""
            return ((RtT @ v[..., None])[..., 0] @ C_ISB) * mirror

        Yh = _normalize(local(sh - el))
        Yf = _normalize(local(el - wr))
        cos_e = np.clip(np.sum(Yh * Yf, axis=-1), -1.0, 1.0)
        elbow = np.degrees(np.arccos(cos_e))
        ok = elbow >= kmap.min_elbow_flexion_deg
        Zh = _normalize(np.cross(Yh, Yf))
        Rh = np.stack([np.cross(Yh, Zh), Yh, Zh], axis=-1)
        Rh_safe = np.where(ok[:, None, None], Rh, np.eye(3))
        shd = humerothoracic(Rh_safe)
        # flexion/abduction/elevation/plane from the long axis directly (valid for any elbow angle)
        ex, ey, ez = -Yh[:, 0], -Yh[:, 1], -Yh[:, 2]
        elev = np.arccos(np.clip(-ey, -1, 1))
        h = np.hypot(ex, ez)
        scale = np.where(h > 1e-12, elev / np.maximum(h, 1e-300), 1.0)
        vals[f"{s}_shoulder_flexion"] = np.degrees(ex * scale)
        vals[f"{s}_shoulder_abduction"] = np.degrees(ez * scale)
        vals[f"{s}_shoulder_elevation"] = np.degrees(elev)
        plane = np.degrees(np.arctan2(ex, ez))
        vals[f"{s}_shoulder_plane_of_elevation"] = np.where(np.degrees(elev) < MIN_ELEVATION_FOR_PLANE_DEG,
                                                            np.nan, plane)
        vals[f"{s}_shoulder_internal_rotation"] = np.where(ok, shd["internal_rotation"], np.nan)
        vals[f"{s}_elbow_flexion"] = elbow
        vals[f"{s}_forearm_pronation"] = np.full(T, np.nan)
    return res.with_values(np.stack([vals[n] for n in res.names], axis=1))


# ---------------------------------------------------------------------------------------------- tracks
def neutral_keypoints(skeleton: Skeleton, names: Sequence[str], q_neutral: np.ndarray | None = None
                      ) -> np.ndarray | None:
    """Keypoints (k, 3) of the skeleton at ``q_neutral`` (zeros) for the given keypoint names, or None."""
    if not all(n in skeleton.keypoints for n in names):
        return None
    q0 = np.zeros(skeleton.nq) if q_neutral is None else skeleton.check_q(q_neutral, "q_neutral")
    return skeleton.frame_positions(q0, [skeleton.keypoints[n] for n in names])


def compute_angles(
    track: object, skeleton: Skeleton | None = None, *, method: str = "auto",
    segments: SegmentMap | None = None, kmap: KeypointMap | None = None,
    q_neutral: np.ndarray | None = None,
) -> AngleSeries:
    """Angles of a :class:`~humim.export.PoseTrack` (or truth-like object with q/joint_names/keypoints).

    Args:
        track: has ``joint_names``, ``q`` (T, nq), ``keypoint_names``, ``keypoints`` (T, k, 3), and
            optionally ``time`` (T,).
        skeleton: the skeleton that produced q (needed for ``method="frames"``).
        method: ``"frames"`` (segment frames through the skeleton), ``"keypoints"``, or ``"auto"``
            (frames when a skeleton whose joints match the track is given, else keypoints).
        segments, kmap: segment / keypoint maps (defaults: humim's model).
        q_neutral: anatomical neutral posture for keypoint calibration (default zeros).

    With ``"auto"`` and the default segment map, a skeleton lacking the map's frames falls back to
    keypoints (HumimWarning); InvalidFrame names the frame / keypoint missing for both. The body's
    up axis comes from the data (:func:`body_axes`): a y-up URDF world gets the same angles as z-up.
    """
    if method not in ("auto", "frames", "keypoints"):
        raise InvalidParameter(f"method must be 'auto', 'frames' or 'keypoints', got {method!r}")
    time = getattr(track, "time", None)
    jn = list(track.joint_names)  # type: ignore[attr-defined]
    q = np.asarray(track.q, dtype=float)  # type: ignore[attr-defined]
    names = list(track.keypoint_names)  # type: ignore[attr-defined]
    kp = track.keypoints  # type: ignore[attr-defined]
    neutral = neutral_keypoints(skeleton, names, q_neutral) if skeleton is not None else None
    axes = body_axes(kp, names, kmap, neutral)
    can_frames = skeleton is not None and set(skeleton.joint_names) <= set(jn)
    if method == "frames" or (method == "auto" and can_frames):
        if not can_frames:
            raise InvalidParameter("method='frames' needs the skeleton whose joints are in the track "
                                   f"(track joints {jn[:4]}..., skeleton {skeleton!r})")
        assert skeleton is not None
        Q = q[:, [jn.index(n) for n in skeleton.joint_names]]
        try:
            return angles_from_q(skeleton, Q, time, segments=segments, axes=axes)
        except InvalidFrame as e:
            if method == "frames" or segments is not None:
                raise
            frames_error = e
        try:
            out = angles_from_keypoints(kp, names, time, kmap=kmap, neutral=neutral, axes=axes)
        except InvalidFrame as e:
            raise _named(e, f"frame-based angles: {frames_error}; keypoint-based angles") from None
        warnings.warn(f"frame-based angles not possible ({frames_error}); angles from keypoints instead "
                      "(a SegmentMap naming the skeleton's frames gives the frame-based ones)",
                      HumimWarning, stacklevel=2)
        return out
    return angles_from_keypoints(kp, names, time, kmap=kmap, neutral=neutral, axes=axes)
