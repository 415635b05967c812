"""URDF skeleton on Pinocchio: joints, limits, named frames, limbs, kinematics.

Conventions
-----------
* ``q`` is humim's joint vector: **one angle (rad) or displacement (m) per 1-DoF joint**, in
  the Pinocchio model's joint order (``Skeleton.joint_names``). For models with revolute
  and prismatic joints only it *is* Pinocchio's configuration vector. A URDF ``continuous``
  joint is stored by Pinocchio as (cos, sin) (nq = 2, nv = 1); humim keeps its angle, so
  ``len(q) == nv`` always and Jacobians (nv columns) are derivatives with respect to q.
  :meth:`Skeleton.to_pinocchio` converts.
* Placements are 4x4 homogeneous ``T_world_frame`` matrices (frame -> world), metres.
* Jacobians are 6 x nv, LOCAL_WORLD_ALIGNED: rows 0-2 are the velocity of the frame
  origin in world axes, rows 3-5 the angular velocity in world axes.
"""

from __future__ import annotations

import math
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from .exceptions import HumimWarning, InvalidFrame, InvalidJoint, InvalidParameter, ShapeError, URDFError

DEFAULT_URDF = Path(__file__).resolve().parent / "models" / "upper_body.urdf"

#: End-effector roles of the default model -> frame names.
DEFAULT_END_EFFECTORS: dict[str, str] = {"head": "head", "left_hand": "left_hand", "right_hand": "right_hand"}

#: Standard keypoint names; for any URDF, those that exist as frames are reported by default.
STANDARD_KEYPOINTS: tuple[str, ...] = (
    "head", "neck", "left_shoulder", "left_elbow", "left_wrist", "left_hand",
    "right_shoulder", "right_elbow", "right_wrist", "right_hand", "pelvis",
)

#: Rest pose of the default model (rad): elbows bent (a straight arm is singular), arms slightly
#: abducted and flexed, forearms forward over the lap as a seated person holds them.
DEFAULT_REST: dict[str, float] = {
    "left_shoulder_flexion": math.radians(15), "right_shoulder_flexion": math.radians(15),
    "left_shoulder_abduction": math.radians(12), "right_shoulder_abduction": math.radians(12),
    "left_elbow_flexion": math.radians(70), "right_elbow_flexion": math.radians(70),
    "left_shoulder_rotation": math.radians(10), "right_shoulder_rotation": math.radians(10),
}


@dataclass(frozen=True)
class Limb:
    """A rigid solid attached to a frame, for rendering and the likelihood.

    Attributes:
        name: unique limb name (``<link>`` or ``<link>_<i>`` for several geometries).
        frame: name of the Pinocchio frame the solid moves with.
        shape: ``"capsule"``, ``"cylinder"``, ``"sphere"``, ``"box"`` or ``"mesh"`` (source geometry).
        start, end: capsule axis end points in the frame [m]; every shape has this capsule
            approximation (a sphere has ``start == end``).
        radius: capsule radius [m].
        T_frame_shape: 4x4 placement of the source geometry in the frame.
        size: source dimensions [m]: capsule/cylinder (radius, length), sphere (radius,),
            box (sx, sy, sz) full edge lengths, mesh: bounding-box extents.
    """

    name: str
    frame: str
    shape: str
    start: np.ndarray
    end: np.ndarray
    radius: float
    T_frame_shape: np.ndarray = field(repr=False)
    size: tuple[float, ...] = ()

    @property
    def length(self) -> float:
        """Length of the capsule axis [m]."""
        return float(np.linalg.norm(self.end - self.start))


def _origin(el: ET.Element | None) -> np.ndarray:
    """4x4 transform of a URDF <origin xyz rpy> element (identity if absent)."""
    T = np.eye(4)
    if el is None:
        return T
    xyz = [float(v) for v in el.get("xyz", "0 0 0").split()]
    rpy = [float(v) for v in el.get("rpy", "0 0 0").split()]
    T[:3, :3] = pin.rpy.rpyToMatrix(*rpy)
    T[:3, 3] = xyz
    return T


def _capsule_from_shape(shape: str, size: Sequence[float], T: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Capsule (start, end, radius) approximating a primitive placed at T (shape frame -> link frame)."""
    c, R = T[:3, 3], T[:3, :3]
    if shape in ("capsule", "cylinder"):
        r, length = size
        half = 0.5 * length * R[:, 2]
        return c - half, c + half, float(r)
    if shape == "sphere":
        return c.copy(), c.copy(), float(size[0])
    # box or mesh bounding box: axis along the longest edge
    ext = np.asarray(size, dtype=float)
    k = int(np.argmax(ext))
    others = np.delete(ext, k)
    r = 0.25 * float(others.sum())  # mean half-width of the two short edges
    half_len = max(0.5 * ext[k] - r, 0.0)
    half = half_len * R[:, k]
    return c - half, c + half, r


def _resolve_mesh(filename: str, urdf_dir: Path) -> Path | None:
    """Find a mesh file named in a URDF (``package://``, ``file://`` or relative)."""
    name = filename
    for prefix in ("package://", "file://"):
        if name.startswith(prefix):
            name = name[len(prefix):]
    p = Path(name)
    if p.is_absolute() and p.exists():
        return p
    parts = p.parts
    for base in [urdf_dir, *urdf_dir.parents][:4]:
        for k in range(len(parts)):
            cand = base.joinpath(*parts[k:])
            if cand.exists():
                return cand
    return None


def _mesh_extents(path: Path, scale: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(centre, extents) of a mesh's axis-aligned bounding box in its own frame, via trimesh."""
    try:
        import trimesh  # installed with yourdfpy

        mesh = trimesh.load(str(path), force="mesh")
        lo, hi = np.asarray(mesh.bounds, dtype=float) * scale
        return 0.5 * (lo + hi), hi - lo
    except Exception:  # noqa: BLE001 - an unreadable mesh falls back to the default limbs
        return None


def _urdf_xml(urdf_path: Path) -> ET.Element:
    """The URDF's XML root; URDFError naming the file for XML that does not parse (e.g. unexpanded xacro)."""
    try:
        return ET.parse(urdf_path).getroot()
    except ET.ParseError as e:
        text = urdf_path.read_text(errors="replace")
        hint = " (it still has xacro macros: expand it first, `xacro robot.urdf.xacro > robot.urdf`)" \
            if "xacro:" in text else ""
        raise URDFError(f"{urdf_path}: not valid XML ({e}){hint}") from None


def _check_urdf_xml(urdf_path: Path) -> None:
    """Warn about what Pinocchio accepts but humim treats differently than the URDF means.

    <mimic> joints are tracked as independent joints; a revolute or prismatic joint without a usable
    <limit> range (lower >= upper) gets [-pi, pi] (see :class:`Skeleton`).
    """
    root = _urdf_xml(urdf_path)
    mimic = [j.get("name", "?") for j in root.iter("joint") if j.find("mimic") is not None]
    if mimic:
        warnings.warn(f"{urdf_path}: <mimic> joint(s) {mimic} are tracked as independent joints (humim does not "
                      "couple them; lock them with locked_joints if they must follow)", HumimWarning, stacklevel=3)
    no_range = []
    for j in root.iter("joint"):
        lim = j.find("limit")
        if j.get("type") in ("revolute", "prismatic") and lim is not None:
            try:
                lo, hi = float(lim.get("lower", 0.0)), float(lim.get("upper", 0.0))
            except ValueError:
                raise URDFError(f"{urdf_path}: joint {j.get('name')!r}: <limit> lower/upper are not numbers") from None
            if not hi > lo:
                no_range.append(j.get("name", "?"))
    if no_range:
        warnings.warn(f"{urdf_path}: joint(s) {no_range} have no <limit> range (lower >= upper); humim lets them "
                      "move in [-pi, pi] (lock them with locked_joints if they are meant to be fixed)",
                      HumimWarning, stacklevel=3)


#: Largest URDF file read [bytes] (humanoids with inline geometry are well under 1 MB; meshes are separate files).
URDF_MAX_BYTES = 10 * 1024 * 1024
#: Largest estimated size of one Pinocchio ``Data`` [bytes]: it grows as 32 nv^3 (its nv x nv x nv
#: derivative tensors), 128 MB is about 158 degrees of freedom, and humim keeps several (one per
#: skeleton copy, IK solver and scene).
URDF_MAX_DATA_BYTES = 128 * 1024 * 1024
#: Degrees of freedom of each URDF joint type.
_JOINT_DOF = {"revolute": 1, "continuous": 1, "prismatic": 1, "planar": 3, "floating": 6, "fixed": 0}


def pinocchio_data_bytes(nv: int) -> int:
    """Estimated memory of one Pinocchio ``Data`` for nv degrees of freedom [bytes] (measured: 32 nv^3 + 2 MB)."""
    return 32 * nv**3 + 512 * nv**2 + 2 * 1024 * 1024


def check_urdf_size(urdf_path: Path) -> int:
    """Refuse a URDF too big to load before Pinocchio builds it: file size, then the degrees of freedom and the
    memory their ``Data`` would take. Returns the DoF; URDFError naming the file and the count otherwise."""
    size = urdf_path.stat().st_size
    if size > URDF_MAX_BYTES:
        raise URDFError(f"{urdf_path}: {size / 1e6:.1f} MB, larger than humim reads ({URDF_MAX_BYTES / 1e6:.0f} MB)")
    joints = list(_urdf_xml(urdf_path).iter("joint"))
    nv = sum(_JOINT_DOF.get(j.get("type", ""), 0) for j in joints)
    need = pinocchio_data_bytes(nv)
    if need > URDF_MAX_DATA_BYTES:
        most = max(n for n in range(1, 4096) if pinocchio_data_bytes(n) <= URDF_MAX_DATA_BYTES)
        raise URDFError(f"{urdf_path}: {nv} degrees of freedom in {len(joints)} joints; Pinocchio's data for them "
                        f"would take about {need / 1e6:.0f} MB per copy (humim accepts at most {most})")
    return nv


def _urdf_hint(urdf_path: Path) -> str:
    """What urdfdom's terse messages leave out: the revolute/prismatic joints that lack a <limit>."""
    try:
        root = ET.parse(urdf_path).getroot()
    except ET.ParseError:
        return ""
    bare = [j.get("name", "?") for j in root.iter("joint")
            if j.get("type") in ("revolute", "prismatic") and j.find("limit") is None]
    return f"; joint(s) {bare} have no <limit> (URDF requires one for revolute and prismatic joints)" if bare else ""


def _parse_geometry(urdf_path: Path, tag: str, missing: list[str] | None = None
                    ) -> dict[str, list[tuple[str, tuple[float, ...], np.ndarray]]]:
    """Per link: list of (shape, size, T_link_shape) from the URDF's <collision> or <visual>.

    A mesh that cannot be found or read is left out (its link and file appended to ``missing``).
    """
    root = _urdf_xml(urdf_path)
    out: dict[str, list[tuple[str, tuple[float, ...], np.ndarray]]] = {}
    for link in root.iter("link"):
        items = []
        for el in link.findall(tag):
            T = _origin(el.find("origin"))
            g = el.find("geometry")
            if g is None or len(g) == 0:
                continue
            s = g[0]
            if s.tag == "box":
                items.append(("box", tuple(float(v) for v in s.get("size", "0 0 0").split()), T))
            elif s.tag in ("cylinder", "capsule"):
                items.append((s.tag, (float(s.get("radius", 0)), float(s.get("length", 0))), T))
            elif s.tag == "sphere":
                items.append(("sphere", (float(s.get("radius", 0)),), T))
            elif s.tag == "mesh":
                scale = np.array([float(v) for v in s.get("scale", "1 1 1").split()])
                path = _resolve_mesh(s.get("filename", ""), urdf_path.parent)
                bb = _mesh_extents(path, scale) if path is not None else None
                if bb is None:
                    if missing is not None:
                        missing.append(f"{link.get('name')!r} ({s.get('filename')!r}, "
                                       f"{'not found' if path is None else 'unreadable'})")
                    continue
                centre, ext = bb
                Tm = T.copy()
                Tm[:3, 3] = T[:3, :3] @ centre + T[:3, 3]
                items.append(("mesh", tuple(float(e) for e in ext), Tm))
        if items:
            out[link.get("name", "")] = items
    return out


class Skeleton:
    """A kinematic skeleton loaded from any URDF into Pinocchio.

    Build with :meth:`from_urdf` or :meth:`default`. Holds the Pinocchio ``model`` and one
    ``data``; methods taking ``q`` run the kinematics they need, so no stale state is visible.
    Not thread-safe (one ``data``): use :meth:`copy` per thread.
    """

    def __init__(
        self,
        model: pin.Model,
        *,
        urdf_path: Path | None = None,
        end_effectors: Mapping[str, str] | None = None,
        keypoints: Mapping[str, str] | None = None,
        limbs: Sequence[Limb] = (),
        rest: Mapping[str, float] | None = None,
        locked: Mapping[str, float] | None = None,
    ) -> None:
        self.model = model
        self.data = model.createData()
        self.urdf_path = urdf_path
        self.locked_joints: dict[str, float] = dict(locked or {})
        names, idx_q, idx_v, nqs = [], [], [], []
        for j in range(1, model.njoints):
            jm = model.joints[j]
            if jm.nv != 1 or jm.nq not in (1, 2):
                raise URDFError(
                    f"{urdf_path}: joint {model.names[j]!r} has {jm.nv} DoF ({jm.shortname()}); humim supports "
                    "1-DoF joints (revolute, continuous, prismatic) only: lock it with locked_joints"
                )
            names.append(model.names[j])
            idx_q.append(jm.idx_q)
            idx_v.append(jm.idx_v)
            nqs.append(jm.nq)
        self.joint_names: list[str] = names
        self._idx_q = np.array(idx_q, dtype=int)
        self._idx_v = np.array(idx_v, dtype=int)
        self._continuous = np.array([n == 2 for n in nqs], dtype=bool)
        self._plain = not self._continuous.any() and np.array_equal(self._idx_q, np.arange(len(names)))
        self.nq = len(names)
        lo = np.full(self.nq, -np.inf)
        hi = np.full(self.nq, np.inf)
        for k in range(self.nq):
            if self._continuous[k]:
                continue
            lo_k = float(model.lowerPositionLimit[self._idx_q[k]])
            hi_k = float(model.upperPositionLimit[self._idx_q[k]])
            if not (np.isfinite(lo_k) and np.isfinite(hi_k)) or hi_k <= lo_k or abs(hi_k) > 1e10:
                lo_k, hi_k = -math.pi, math.pi  # URDF gave no usable limits
            lo[k], hi[k] = lo_k, hi_k
        self.lower: np.ndarray = lo
        self.upper: np.ndarray = hi
        self.lower.setflags(write=False)
        self.upper.setflags(write=False)
        self._joint_index = {n: i for i, n in enumerate(names)}
        self._frame_ids: dict[str, int] = {}
        for i, f in enumerate(model.frames):
            self._frame_ids.setdefault(f.name, i)
        self.frame_names: list[str] = list(self._frame_ids)
        ee = dict(end_effectors) if end_effectors is not None else {}
        for fr in ee.values():
            self.frame_id(fr)
        self.end_effectors: dict[str, str] = ee
        if keypoints is None:
            keypoints = {k: k for k in STANDARD_KEYPOINTS if k in self._frame_ids}
            for role, fr in ee.items():
                keypoints.setdefault(role, fr)
        for fr in keypoints.values():
            self.frame_id(fr)
        self.keypoints: dict[str, str] = dict(keypoints)
        self.limbs: list[Limb] = list(limbs)
        #: q indices of the virtual joints of a free root (pelvis translation and rotation); empty for a
        #: fixed root. Their ranges are wide (metres, radians): sample them near a given pose, not in their limits.
        self.root_joints: np.ndarray = np.zeros(0, dtype=int)
        self._rest = self._make_rest(rest or {})

    # ------------------------------------------------------------------ loading
    @classmethod
    def from_urdf(
        cls,
        path: str | Path,
        *,
        end_effectors: Mapping[str, str] | None = None,
        locked_joints: Iterable[str] | Mapping[str, float] = (),
        keypoints: Mapping[str, str] | None = None,
        rest: Mapping[str, float] | None = None,
    ) -> Skeleton:
        """Load a URDF.

        Args:
            path: URDF file.
            end_effectors: role (``head``, ``left_hand``, ``right_hand``, ...) -> frame name. Default:
                the roles whose standard frame names exist in the model.
            locked_joints: joint names frozen at their neutral value (clamped into limits), or a
                mapping name -> value [rad or m]; they disappear from q.
            keypoints: reported name -> frame name (default: standard names that exist).
            rest: joint name -> value of the rest pose (default: neutral, moved 10 % inside limits).

        Raises:
            URDFError: unreadable file or unsupported joints. InvalidFrame/InvalidJoint for unknown names.
        """
        path = Path(path)
        if not path.is_file():
            raise URDFError(f"URDF file not found: {path}")
        check_urdf_size(path)
        _check_urdf_xml(path)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                full = pin.buildModelFromUrdf(str(path))
        except Exception as e:  # noqa: BLE001 - Pinocchio raises plain ValueError/RuntimeError
            raise URDFError(f"{path}: not a valid URDF ({e}){_urdf_hint(path)}") from e
        locked = dict(locked_joints) if isinstance(locked_joints, Mapping) else {n: None for n in locked_joints}
        q_ref = pin.neutral(full)
        lock_ids = []
        for name, value in locked.items():
            if not full.existJointName(name) or name == "universe":
                raise InvalidJoint(name, [n for n in full.names[1:]])
            jid = full.getJointId(name)
            jm = full.joints[jid]
            if value is not None:
                if jm.nq == 1:
                    q_ref[jm.idx_q] = float(value)
                elif jm.nq == 2:
                    q_ref[jm.idx_q: jm.idx_q + 2] = (math.cos(value), math.sin(value))
            elif jm.nq == 1:
                lo, hi = full.lowerPositionLimit[jm.idx_q], full.upperPositionLimit[jm.idx_q]
                if np.isfinite(lo) and np.isfinite(hi) and lo < hi:
                    q_ref[jm.idx_q] = float(np.clip(q_ref[jm.idx_q], lo, hi))
            lock_ids.append(jid)
        model = pin.buildReducedModel(full, lock_ids, q_ref) if lock_ids else full
        locked_values = {}
        for name in locked:
            jm = full.joints[full.getJointId(name)]
            v = q_ref[jm.idx_q: jm.idx_q + jm.nq]
            locked_values[name] = float(math.atan2(v[1], v[0]) if jm.nq == 2 else v[0])
        if end_effectors is None:
            names = {f.name for f in model.frames}
            end_effectors = {r: f for r, f in DEFAULT_END_EFFECTORS.items() if f in names}
        limbs = cls._limbs_from_urdf(path, model)
        return cls(model, urdf_path=path, end_effectors=end_effectors, keypoints=keypoints, limbs=limbs,
                   rest=rest, locked=locked_values)

    @classmethod
    def default(cls) -> Skeleton:
        """The bundled seated upper body (``humim/models/upper_body.urdf``, 24 DoF)."""
        return cls.from_urdf(DEFAULT_URDF, end_effectors=DEFAULT_END_EFFECTORS, rest=DEFAULT_REST)

    def copy(self) -> Skeleton:
        """An independent skeleton (own Pinocchio data) sharing the immutable model."""
        other = object.__new__(Skeleton)
        other.__dict__.update(self.__dict__)
        other.data = self.model.createData()
        return other

    @staticmethod
    def _limbs_from_urdf(path: Path, model: pin.Model) -> list[Limb]:
        frame_names = {f.name for f in model.frames}
        missing: list[str] = []
        geoms = _parse_geometry(path, "collision", missing)
        visual = _parse_geometry(path, "visual", missing)
        for link, items in visual.items():  # links with visuals only (e.g. meshes) still get limbs
            geoms.setdefault(link, items)
        lost = sorted({m for m in missing if m.split(" (")[0].strip("'") not in geoms})
        if lost:
            warnings.warn(f"{path}: no limb for link(s) whose meshes cannot be read: {', '.join(lost[:6])}"
                          + (f" and {len(lost) - 6} more" if len(lost) > 6 else "")
                          + " (the observation model does not see them; without any limb it falls back to capsules "
                          "along the kinematic tree)", HumimWarning, stacklevel=3)
        limbs: list[Limb] = []
        for link, items in geoms.items():
            if link not in frame_names:
                continue
            for i, (shape, size, T) in enumerate(items):
                a, b, r = _capsule_from_shape(shape, size, T)
                if r <= 0:
                    continue
                name = link if len(items) == 1 else f"{link}_{i}"
                limbs.append(Limb(name, link, shape, a, b, r, T, tuple(size)))
        if limbs:
            return limbs
        return Skeleton._default_limbs(model)

    @staticmethod
    def _default_limbs(model: pin.Model) -> list[Limb]:
        """Capsules along the kinematic tree when a URDF has no usable geometry."""
        limbs = []
        for j in range(1, model.njoints):
            parent = model.parents[j]
            seg = model.jointPlacements[j].translation
            length = float(np.linalg.norm(seg))
            if length < 1e-3:
                continue
            frame = next((f.name for f in model.frames if f.parentJoint == parent
                          and f.type == pin.FrameType.BODY), None)
            if frame is None:
                continue
            # the body frame's placement in its joint
            fid = model.getFrameId(frame)
            T_j_f = model.frames[fid].placement
            T_f_j = T_j_f.inverse()
            a = T_f_j.translation
            b = T_f_j.act(seg)
            r = float(np.clip(0.12 * length, 0.02, 0.07))
            limbs.append(Limb(f"{frame}_to_{model.names[j]}", frame, "capsule", np.array(a), np.array(b), r,
                              np.eye(4), (r, length)))
        return limbs

    # ------------------------------------------------------------------ joints
    def _make_rest(self, rest: Mapping[str, float]) -> np.ndarray:
        q = np.zeros(self.nq)
        lo = np.where(np.isfinite(self.lower), self.lower, -math.pi)
        hi = np.where(np.isfinite(self.upper), self.upper, math.pi)
        margin = 0.1 * (hi - lo)
        q = np.clip(q, lo + margin, hi - margin)
        for name, v in rest.items():
            if name in self.locked_joints:
                continue
            q[self.joint_index(name)] = float(v)
        return self.clamp(q)

    def joint_index(self, name: str) -> int:
        """Index of a joint in q; raises InvalidJoint listing the valid names."""
        try:
            return self._joint_index[name]
        except KeyError:
            raise InvalidJoint(name, self.joint_names) from None

    def rest(self) -> np.ndarray:
        """Rest configuration (bent elbows for the default model), within limits. Shape (nq,)."""
        return self._rest.copy()

    def clamp(self, q: np.ndarray) -> np.ndarray:
        """Project q (nq,) or (N, nq) onto the joint limits."""
        return np.clip(q, self.lower, self.upper)

    def random(self, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
        """Uniform configuration(s) within limits (continuous joints in [-pi, pi]); (nq,) or (n, nq)."""
        lo = np.where(np.isfinite(self.lower), self.lower, -math.pi)
        hi = np.where(np.isfinite(self.upper), self.upper, math.pi)
        shape = (self.nq,) if n is None else (n, self.nq)
        return rng.uniform(lo, hi, size=shape)

    def within_limits(self, q: np.ndarray, tol: float = 1e-9) -> bool:
        """True when every coordinate of q is within [lower - tol, upper + tol]."""
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))

    def check_q(self, q: np.ndarray, what: str = "q") -> np.ndarray:
        """Validate a joint vector: float array of shape (nq,), finite. Returns it as float64."""
        a = np.asarray(q, dtype=float)
        if a.shape != (self.nq,):
            raise ShapeError(f"{what} must have shape ({self.nq},) (joints {self.joint_names[:3]}...), "
                             f"got {a.shape}")
        if not np.all(np.isfinite(a)):
            bad = [self.joint_names[i] for i in np.flatnonzero(~np.isfinite(a))]
            raise InvalidParameter(f"{what} is not finite at joints {bad}")
        return a

    def q_from_dict(self, values: Mapping[str, float], base: np.ndarray | None = None) -> np.ndarray:
        """Joint vector from name -> value (others from ``base``, default the rest pose).

        Locked joints are accepted and ignored; unknown names raise InvalidJoint.
        """
        q = self.rest() if base is None else np.array(base, dtype=float)
        for name, v in values.items():
            if name in self.locked_joints:
                continue
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise InvalidParameter(f"joint {name!r} must be a number [rad], got {v!r}") from None
            if not math.isfinite(v):
                raise InvalidParameter(f"joint {name!r} has a non-finite value {v}")
            q[self.joint_index(name)] = v
        return q

    def q_to_dict(self, q: np.ndarray) -> dict[str, float]:
        """name -> value for a joint vector."""
        return {n: float(v) for n, v in zip(self.joint_names, np.asarray(q), strict=True)}

    def to_pinocchio(self, q: np.ndarray) -> np.ndarray:
        """Pinocchio configuration (model.nq,) from humim's q (nq,)."""
        if self._plain:
            return np.asarray(q, dtype=float)
        out = np.empty(self.model.nq)
        c = self._continuous
        out[self._idx_q[~c]] = q[~c]
        out[self._idx_q[c]] = np.cos(q[c])
        out[self._idx_q[c] + 1] = np.sin(q[c])
        return out

    def from_pinocchio(self, q_pin: np.ndarray) -> np.ndarray:
        """humim's q (nq,) from a Pinocchio configuration (model.nq,)."""
        q_pin = np.asarray(q_pin, dtype=float)
        if self._plain:
            return q_pin.copy()
        q = q_pin[self._idx_q].copy()
        c = self._continuous
        q[c] = np.arctan2(q_pin[self._idx_q[c] + 1], q_pin[self._idx_q[c]])
        return q

    # ------------------------------------------------------------------ frames
    def frame_id(self, name: str) -> int:
        """Pinocchio frame id of a frame name; raises InvalidFrame listing the valid names."""
        try:
            return self._frame_ids[name]
        except KeyError:
            raise InvalidFrame(name, self.frame_names) from None

    def frame_ids(self, names: Iterable[str]) -> list[int]:
        """Frame ids of several frame names."""
        return [self.frame_id(n) for n in names]

    def forward(self, q: np.ndarray) -> None:
        """Run forward kinematics and frame placements for q into ``self.data``."""
        pin.framesForwardKinematics(self.model, self.data, self.to_pinocchio(q))

    def frame_positions(self, q: np.ndarray, names: Sequence[str] | Sequence[int]) -> np.ndarray:
        """World positions (k, 3) [m] of frames (names or ids) at configuration q."""
        ids = [n if isinstance(n, int | np.integer) else self.frame_id(n) for n in names]
        self.forward(self.check_q(q))
        om = self.data.oMf
        return np.array([om[i].translation for i in ids]).reshape(len(ids), 3)

    def frame_placement(self, q: np.ndarray, name: str | int) -> np.ndarray:
        """4x4 T_world_frame of one frame at q."""
        fid = name if isinstance(name, int | np.integer) else self.frame_id(name)
        self.forward(self.check_q(q))
        return self.data.oMf[fid].homogeneous.copy()

    def jacobian(self, q: np.ndarray, name: str | int) -> np.ndarray:
        """6 x nq frame Jacobian, LOCAL_WORLD_ALIGNED (linear rows first, world axes)."""
        fid = name if isinstance(name, int | np.integer) else self.frame_id(name)
        qp = self.to_pinocchio(self.check_q(q))
        return pin.computeFrameJacobian(self.model, self.data, qp, fid, pin.LOCAL_WORLD_ALIGNED).copy()

    def kinematics(self, q: np.ndarray, frame_ids: Sequence[int], *, jacobians: bool = True
                   ) -> tuple[list[pin.SE3], list[np.ndarray]]:
        """Placements and (optionally) 6 x nq LOCAL_WORLD_ALIGNED Jacobians of frames, in one pass.

        The hot path of the IK solver: q is not validated. Returns Pinocchio SE3 objects
        (``.translation``, ``.rotation``) owned by ``self.data`` (valid until the next call).
        """
        qp = self.to_pinocchio(q)
        if jacobians:
            pin.computeJointJacobians(self.model, self.data, qp)
            pin.updateFramePlacements(self.model, self.data)
            J = [pin.getFrameJacobian(self.model, self.data, f, pin.LOCAL_WORLD_ALIGNED) for f in frame_ids]
        else:
            pin.framesForwardKinematics(self.model, self.data, qp)
            J = []
        return [self.data.oMf[f] for f in frame_ids], J

    def keypoint_positions(self, q: np.ndarray) -> np.ndarray:
        """World positions (k, 3) of ``self.keypoints`` in their dict order."""
        return self.frame_positions(q, list(self.keypoints.values()))

    def end_effector_frames(self) -> list[str]:
        """Frame names of the end-effectors in role order."""
        return list(self.end_effectors.values())

    def require_end_effectors(self, roles: Sequence[str] = ("head", "left_hand", "right_hand")) -> list[str]:
        """Frames of the given roles; a clear error when the URDF/scene does not name them."""
        missing = [r for r in roles if r not in self.end_effectors]
        if missing:
            raise InvalidParameter(
                f"end-effector role(s) {missing} not mapped to frames for {self.urdf_path}; pass "
                f"end_effectors={{role: frame}} (scene.json 'end_effectors'); frames include "
                f"{[f for f in self.frame_names if f not in self.joint_names][:40]}"
            )
        return [self.end_effectors[r] for r in roles]

    def limb_segments(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World capsule end points A, B (L, 3) and radii (L,) of all limbs at q."""
        self.forward(self.check_q(q))
        return self._limb_segments_from_data()

    def _limb_segments_from_data(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        L = len(self.limbs)
        A = np.empty((L, 3))
        B = np.empty((L, 3))
        r = np.empty(L)
        for i, limb in enumerate(self.limbs):
            M = self.data.oMf[self.frame_id(limb.frame)]
            A[i] = M.act(limb.start)
            B[i] = M.act(limb.end)
            r[i] = limb.radius
        return A, B, r

    def limb_segments_batch(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World capsule end points (N, L, 3) x 2 and radii (L,) for a batch of configurations (N, nq)."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        if not hasattr(self, "_limb_cache"):
            fids = np.array([self.frame_id(lb.frame) for lb in self.limbs], dtype=int)
            uniq, inv = np.unique(fids, return_inverse=True)
            uniq = [int(u) for u in uniq]
            S = np.array([lb.start for lb in self.limbs]).reshape(-1, 3)
            E = np.array([lb.end for lb in self.limbs]).reshape(-1, 3)
            self._limb_cache = (uniq, inv, S, E, np.array([lb.radius for lb in self.limbs]))
        uniq, inv, S, E, radii = self._limb_cache
        R, t = self.frame_placements_batch(Q, uniq)
        Rl, tl = R[:, inv], t[:, inv]
        A = np.einsum("nlij,lj->nli", Rl, S) + tl
        B = np.einsum("nlij,lj->nli", Rl, E) + tl
        return A, B, radii

    def frame_placements_batch(self, Q: np.ndarray, frame_ids: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
        """Rotations (N, F, 3, 3) and translations (N, F, 3) of frames (ids) for configurations (N, nq).

        The batch forward kinematics of the likelihood and of :meth:`limb_segments_batch`; Q is not
        validated (hot path).
        """
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        ids = [int(f) for f in frame_ids]
        N = Q.shape[0]
        R = np.empty((N, len(ids), 3, 3))
        t = np.empty((N, len(ids), 3))
        model, data, fk = self.model, self.data, pin.framesForwardKinematics
        for n in range(N):
            fk(model, data, self.to_pinocchio(Q[n]))
            om = data.oMf
            for k, f in enumerate(ids):
                M = om[f]
                R[n, k] = M.rotation
                t[n, k] = M.translation
        return R, t

    @property
    def up(self) -> np.ndarray:
        """World 'up' of this skeleton: the axis nearest to root -> head (or neck) at rest; +z by default."""
        top = next((self.keypoints[k] for k in ("head", "neck") if k in self.keypoints), None)
        if top is None:
            return np.array([0.0, 0.0, 1.0])
        self.forward(self._rest)
        v = self.data.oMf[self.frame_id(top)].translation - self.data.oMi[0].translation
        if np.linalg.norm(v) < 1e-6:
            return np.array([0.0, 0.0, 1.0])
        k = int(np.argmax(np.abs(v)))
        e = np.zeros(3)
        e[k] = math.copysign(1.0, v[k])
        return e

    def __repr__(self) -> str:
        return (f"Skeleton({self.urdf_path.name if self.urdf_path else 'model'}, nq={self.nq}, "
                f"end_effectors={self.end_effectors}, limbs={len(self.limbs)})")
