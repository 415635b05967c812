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
import os
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from .exceptions import HumimWarning, InvalidFrame, InvalidJoint, InvalidParameter, ShapeError, URDFError

DEFAULT_URDF = Path(__file__).resolve().parent / "models" / "upper_body.urdf"
#: The bundled standing full body: the default upper body on legs (``scripts/make_upper_body_urdf.py``).
FULL_BODY_URDF = Path(__file__).resolve().parent / "models" / "full_body.urdf"

#: End-effector roles of the default model -> frame names.
DEFAULT_END_EFFECTORS: dict[str, str] = {"head": "head", "left_hand": "left_hand", "right_hand": "right_hand"}

#: Standard keypoint names; for any URDF, those that exist as frames are reported by default.
STANDARD_KEYPOINTS: tuple[str, ...] = (
    "head", "neck", "left_shoulder", "left_elbow", "left_wrist", "left_hand",
    "right_shoulder", "right_elbow", "right_wrist", "right_hand", "pelvis",
    "left_hip", "left_knee", "left_ankle", "left_foot", "right_hip", "right_knee", "right_ankle", "right_foot",
)

#: Rest pose of the default model (rad): elbows bent (a straight arm is singular), arms slightly
#: abducted and flexed, forearms forward over the lap as a seated person holds them.
DEFAULT_REST: dict[str, float] = {
    "left_shoulder_flexion": math.radians(15), "right_shoulder_flexion": math.radians(15),
    "left_shoulder_abduction": math.radians(12), "right_shoulder_abduction": math.radians(12),
    "left_elbow_flexion": math.radians(70), "right_elbow_flexion": math.radians(70),
    "left_shoulder_rotation": math.radians(10), "right_shoulder_rotation": math.radians(10),
}


#: Names of the virtual joints of a free root, in chain order: translations of the root link along the
#: world axes [m], then its rotation about the world up axis (yaw), the lateral axis (pitch) and the
#: forward axis (roll) [rad] (see :meth:`Skeleton.from_urdf`, ``root="free"``).
ROOT_JOINTS: tuple[str, ...] = ("root_x", "root_y", "root_z", "root_yaw", "root_pitch", "root_roll")
#: Limits of the free root's joints relative to the URDF's own placement of the root link.
ROOT_LIMITS: dict[str, tuple[float, float]] = {
    "root_x": (-10.0, 10.0), "root_y": (-10.0, 10.0), "root_z": (-10.0, 10.0),
    "root_yaw": (-2 * math.pi, 2 * math.pi), "root_pitch": (-1.2, 1.2), "root_roll": (-0.8, 0.8),
}
ROOT_MODES = ("fixed", "free")

#: Anthropometric capsule radius of a body part as a fraction of its segment length, and its bounds [m],
#: for links whose geometry cannot be read (Winter 2009 segment girths over lengths, rounded).
PART_RADIUS: dict[str, tuple[float, float, float]] = {
    "head": (0.55, 0.08, 0.12), "neck": (0.5, 0.04, 0.07), "trunk": (0.4, 0.06, 0.16),
    "upper_arm": (0.16, 0.03, 0.06), "forearm": (0.14, 0.025, 0.05), "hand": (0.3, 0.02, 0.045),
    "thigh": (0.17, 0.05, 0.09), "shank": (0.12, 0.035, 0.065), "foot": (0.2, 0.025, 0.05),
    "other": (0.12, 0.02, 0.07),
}
#: Head radius when a head frame has no geometry [m] (a 1.75 m adult's head, half its breadth).
HEAD_RADIUS = 0.1
#: Hand length (wrist -> palm centre) and foot length (ankle -> toes) for leaf links without geometry [m].
LEAF_LENGTH = {"hand": 0.09, "foot": 0.18}

_PART_WORDS: tuple[tuple[tuple[str, ...], str], ...] = (
    (("head", "skull", "face", "cranium"), "head"),
    (("neck", "cervical"), "neck"),
    (("hand", "palm", "finger", "thumb", "wrist"), "hand"),
    (("forearm", "lower_arm", "lowerarm", "radius", "ulna", "elbow"), "forearm"),
    (("upper_arm", "upperarm", "humerus", "shoulder", "arm"), "upper_arm"),
    (("foot", "toe", "ankle", "heel", "talus", "calcn"), "foot"),
    (("shank", "shin", "tibia", "calf", "knee", "lower_leg", "lowerleg", "crus"), "shank"),
    (("thigh", "femur", "upper_leg", "upperleg", "hip", "leg"), "thigh"),
    (("thorax", "torso", "chest", "spine", "trunk", "abdomen", "lumbar", "clavicle", "back", "waist", "body",
      "pelvis", "base", "root", "sacrum"), "trunk"),
)


#: Root link names that stand for the world, not for a body part (no capsule is made for them).
_WORLD_LINKS = ("world", "map", "odom", "base_footprint", "ground", "universe")


def body_part(name: str) -> str:
    """Body part of a link or frame from its name: head, neck, trunk, upper_arm, forearm, hand, thigh,
    shank, foot or other (keyword match, e.g. ``l_humerus`` -> upper_arm)."""
    n = name.lower()
    for words, part in _PART_WORDS:
        if any(w in n for w in words):
            return part
    return "other"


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


def package_dirs_from_env() -> list[Path]:
    """ROS package search folders from the environment: ``ROS_PACKAGE_PATH`` (ROS 1, folders that hold
    packages) and ``AMENT_PREFIX_PATH`` (ROS 2, install prefixes whose ``share/`` holds packages)."""
    out: list[Path] = []
    for d in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep):
        if d:
            out.append(Path(d))
    for d in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if d:
            out.append(Path(d) / "share")
    return out


def _resolve_mesh(filename: str, urdf_dir: Path, package_dirs: Sequence[Path] = ()) -> Path | None:
    """Find a mesh file named in a URDF (``package://pkg/...``, ``file://`` or relative).

    ``package://pkg/rest`` is looked up as ROS does, in each search folder D (``package_dirs``, then
    :func:`package_dirs_from_env`): ``D/pkg/rest``, and ``D/rest`` when D itself is the package folder
    ``pkg``; then, as a fallback, relative to the URDF's folder and its parents (a package copied with
    its URDF).
    """
    name = filename
    pkg = None
    if name.startswith("package://"):
        name = name[len("package://"):]
        pkg, _, rest = name.partition("/")
        for d in [*package_dirs, *package_dirs_from_env()]:
            d = Path(d)
            for cand in (d / pkg / rest, d / rest if d.name == pkg else None):
                if cand is not None and cand.is_file():
                    return cand
    elif name.startswith("file://"):
        name = name[len("file://"):]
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


def _parse_geometry(urdf_path: Path, tag: str, missing: list[str] | None = None,
                    package_dirs: Sequence[Path] = ()) -> dict[str, list[tuple[str, tuple[float, ...], np.ndarray]]]:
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
                path = _resolve_mesh(s.get("filename", ""), urdf_path.parent, package_dirs)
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


def _axis_index(up: np.ndarray) -> tuple[int, float]:
    """(index, sign) of the world axis ``up`` (a signed unit axis)."""
    k = int(np.argmax(np.abs(up)))
    return k, math.copysign(1.0, float(up[k]))


def _model_up(model: pin.Model, top_frames: Sequence[str]) -> np.ndarray:
    """World up of a model: the signed axis nearest to root -> the first of ``top_frames`` that exists
    (head, neck, ...), at the neutral configuration; +z when none exists or it sits at the root."""
    names = [f.name for f in model.frames]
    top = next((n for n in top_frames if n in names), None)
    if top is None:
        top = next((n for n in names if body_part(n) in ("head", "neck")), None)
    if top is None:
        return np.array([0.0, 0.0, 1.0])
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    return _nearest_axis(data.oMf[model.getFrameId(top)].translation - data.oMi[min(1, model.njoints - 1)].translation)


def _nearest_axis(v: np.ndarray) -> np.ndarray:
    """The signed world axis nearest to ``v`` (+z for a zero vector)."""
    if np.linalg.norm(v) < 1e-6:
        return np.array([0.0, 0.0, 1.0])
    k = int(np.argmax(np.abs(v)))
    e = np.zeros(3)
    e[k] = math.copysign(1.0, v[k])
    return e


def _with_free_root(xml: ET.Element, up: np.ndarray, where: Path) -> str:
    """URDF text of ``xml`` with six virtual 1-DoF joints (:data:`ROOT_JOINTS`) above its root link.

    The chain translates along the world axes and turns about up (yaw), the lateral axis (pitch) and
    the forward axis (roll), in that order, about the root link's origin; at q = 0 every body frame is
    where the URDF puts it. An empty root link (``world``) joined to the body by a fixed joint keeps its
    place: the chain replaces that fixed joint (its xyz before the chain, its rpy after it).
    """
    import copy

    root = copy.deepcopy(xml)
    links = {el.get("name", ""): el for el in root.findall("link")}
    joints = root.findall("joint")
    children = {j.find("child").get("link") for j in joints if j.find("child") is not None}
    tops = [n for n in links if n not in children]
    if len(tops) != 1:
        raise URDFError(f"{where}: a free root needs one root link, found {tops}")
    clash = [n for n in ROOT_JOINTS if n in {j.get("name") for j in joints} or n in links]
    if clash:
        raise URDFError(f"{where}: the URDF already has joints or links named {clash}, the names of humim's free "
                        "root: rename them")
    top, base, xyz, rpy = tops[0], tops[0], "0 0 0", "0 0 0"
    top_el = links[top]
    kids = [j for j in joints if j.find("parent") is not None and j.find("parent").get("link") == top]
    parent = "humim_world"
    if all(top_el.find(t) is None for t in ("visual", "collision", "inertial")) and len(kids) == 1 \
            and kids[0].get("type") == "fixed":
        fixed = kids[0]
        base, parent = fixed.find("child").get("link"), top
        o = fixed.find("origin")
        if o is not None:
            xyz, rpy = o.get("xyz", xyz), o.get("rpy", rpy)
        root.remove(fixed)
    else:
        ET.SubElement(root, "link", name=parent)
    k, sign = _axis_index(up)
    axes = [np.eye(3)[0], np.eye(3)[1], np.eye(3)[2], sign * np.eye(3)[k], np.eye(3)[(k + 2) % 3],
            np.eye(3)[(k + 1) % 3]]
    for i, name in enumerate(ROOT_JOINTS):
        child = base if i == len(ROOT_JOINTS) - 1 else f"humim_root_v{i}"
        if child != base:
            ET.SubElement(root, "link", name=child)
        j = ET.SubElement(root, "joint", name=name, type="prismatic" if i < 3 else "revolute")
        ET.SubElement(j, "parent", link=parent)
        ET.SubElement(j, "child", link=child)
        ET.SubElement(j, "origin", xyz=xyz if i == 0 else "0 0 0", rpy=rpy if child == base else "0 0 0")
        ET.SubElement(j, "axis", xyz=" ".join(f"{a:g}" for a in axes[i]))
        lo, hi = ROOT_LIMITS[name]
        ET.SubElement(j, "limit", lower=f"{lo:.9g}", upper=f"{hi:.9g}", effort="1000", velocity="10")
        parent = child
    return ET.tostring(root, encoding="unicode")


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
        root: str = "fixed",
    ) -> None:
        if root not in ROOT_MODES:
            raise InvalidParameter(f"root must be one of {ROOT_MODES}, got {root!r}")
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
        #: "fixed" (the root link stays where the URDF puts it) or "free" (see :meth:`from_urdf`).
        self.root: str = root
        #: q indices of the virtual joints of a free root (:data:`ROOT_JOINTS`: translation [m], yaw, pitch,
        #: roll [rad]); empty for a fixed root. Their ranges are wide: sample them near a pose, not in their limits.
        self.root_joints: np.ndarray = np.array(
            [self._joint_index[n] for n in ROOT_JOINTS if n in self._joint_index] if root == "free" else [],
            dtype=int)
        self._rest = self._make_rest(rest or {})
        #: the :class:`~humim.body.BodyShape` this skeleton was scaled to (None: the URDF's own body)
        self.body: object | None = None
        self._unscaled: Skeleton | None = None  # the URDF's own skeleton, for a scaled one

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
        root: str = "fixed",
        package_dirs: Sequence[str | Path] = (),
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
            root: ``"fixed"``: the root link stays where the URDF puts it (a seated patient);
                ``"free"``: six virtual joints (:data:`ROOT_JOINTS`, limits :data:`ROOT_LIMITS`) move it,
                translation along the world axes [m] and rotation about up, lateral and forward [rad]
                (a standing or walking person). They lead ``joint_names``; box limits stay per joint.
            package_dirs: folders searched for ``package://`` meshes (before ``ROS_PACKAGE_PATH`` and
                ``AMENT_PREFIX_PATH``).

        Links without readable geometry get an anthropometric capsule per link (:data:`PART_RADIUS`),
        and a head / hand frame without a limb gets a head sphere / hand capsule; one HumimWarning
        names what was substituted.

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
        if root not in ROOT_MODES:
            raise InvalidParameter(f"root must be one of {ROOT_MODES}, got {root!r}")
        if root == "free":
            tops = [f for f in (keypoints or {}).values()] + [f for f in (end_effectors or {}).values()]
            up = _model_up(full, [*[f for f in tops if body_part(f) in ("head", "neck")], "head", "neck"])
            full = pin.buildModelFromXML(_with_free_root(_urdf_xml(path), up, path))
            if any(n in ROOT_JOINTS for n in locked_joints):
                raise URDFError(f"{path}: the free root joints {list(ROOT_JOINTS)} cannot be locked (root='fixed')")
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
        dirs = [Path(d) for d in package_dirs]
        special = {r: f for r, f in {**dict(keypoints or {}), **end_effectors}.items()}
        limbs = cls._limbs_from_urdf(path, model, dirs, special)
        return cls(model, urdf_path=path, end_effectors=end_effectors, keypoints=keypoints, limbs=limbs,
                   rest=rest, locked=locked_values, root=root)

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
    def _limbs_from_urdf(path: Path, model: pin.Model, package_dirs: Sequence[Path] = (),
                         roles: Mapping[str, str] | None = None) -> list[Limb]:
        """Limbs from the URDF's collision (else visual) geometry, plus anthropometric substitutes
        (:meth:`_substitute_limbs`) for the body segments and head / hand frames that have none."""
        frame_names = {f.name for f in model.frames}
        missing: list[str] = []
        geoms = _parse_geometry(path, "collision", missing, package_dirs)
        visual = _parse_geometry(path, "visual", missing, package_dirs)
        for link, items in visual.items():  # links with visuals only (e.g. meshes) still get limbs
            geoms.setdefault(link, items)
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
        subs = Skeleton._substitute_limbs(model, limbs, roles or {})
        if subs:
            lost = sorted({m for m in missing if m.split(" (")[0].strip("'") not in geoms})
            why = (f" ({len(lost)} unreadable mesh(es), e.g. {lost[0]}; pass their package folder with "
                   "--package-path or ROS_PACKAGE_PATH)") if lost else ""
            names = [lb.name for lb in subs]
            warnings.warn(f"{path}: anthropometric capsules substituted for {len(subs)} body part(s) without readable "
                          f"geometry{why}: {', '.join(names[:8])}" + (f" and {len(names) - 8} more" if len(names) > 8
                                                                       else ""), HumimWarning, stacklevel=3)
        return limbs + subs

    @staticmethod
    def _substitute_limbs(model: pin.Model, limbs: Sequence[Limb], roles: Mapping[str, str]) -> list[Limb]:
        """Capsules for the body segments no limb covers, and a head sphere / hand capsule where needed.

        A joint whose links (body frames) all lack geometry gets, for each child joint more than 1 cm
        away, a capsule from the joint to that child, of radius ``k * length`` clipped to the bounds of
        its body part (:data:`PART_RADIUS`, from the link's name). A leaf hand or foot link gets a capsule
        of :data:`LEAF_LENGTH` continuing its parent segment. A head frame (role ``head``, or a frame named
        like a head) more than :data:`HEAD_RADIUS` from every limb gets a sphere of that radius, centred
        on the frame when it lies 5 cm or more beyond its joint, else :data:`HEAD_RADIUS` above it; a
        hand frame more than 3 cm from every limb gets a hand capsule.
        """
        data = model.createData()
        pin.framesForwardKinematics(model, data, pin.neutral(model))
        virtual = ("humim_world", "humim_root_v")
        body = [f for f in model.frames if f.type == pin.FrameType.BODY and not f.name.startswith(virtual)]
        with_geom = {lb.frame for lb in limbs}
        covered = {f.parentJoint for f in body if f.name in with_geom}
        children: dict[int, list[int]] = {}
        for c in range(1, model.njoints):
            children.setdefault(model.parents[c], []).append(c)
        out: list[Limb] = []

        def part_of(*names: str) -> str:
            return next((p for p in (body_part(n) for n in names) if p != "other"), "other")

        def add(name: str, frame: pin.Frame, a_j: np.ndarray, b_j: np.ndarray, part: str) -> None:
            """A capsule from a_j to b_j (joint coordinates) attached to ``frame``."""
            T_f_j = frame.placement.inverse()
            a, b = T_f_j.act(np.asarray(a_j, float)), T_f_j.act(np.asarray(b_j, float))
            length = float(np.linalg.norm(b - a))
            k, lo, hi = PART_RADIUS[part]
            r = float(np.clip(k * length, lo, hi))
            out.append(Limb(name, frame.name, "capsule", np.array(a), np.array(b), r, np.eye(4), (r, length)))

        by_joint: dict[int, list[pin.Frame]] = {}
        for f in body:
            by_joint.setdefault(f.parentJoint, []).append(f)
        for j, frames in by_joint.items():
            if j in covered or model.names[j] in ROOT_JOINTS or j == 0 and frames[0].name in _WORLD_LINKS:
                continue  # a world link: its first joint's offset is where the body stands, not a body part
            f = frames[0]
            segs = [c for c in children.get(j, []) if np.linalg.norm(model.jointPlacements[c].translation) > 0.01]
            for c in segs:
                part = part_of(f.name, model.names[j], model.names[c])
                add(f"{f.name}_to_{model.names[c]}", f, np.zeros(3), model.jointPlacements[c].translation, part)
            ends = [g for g in frames[1:] if np.linalg.norm(g.placement.translation) > 0.01]  # fixed child links
            for g in ends if not segs else []:
                add(f"{f.name}_to_{g.name}", f, np.zeros(3), g.placement.translation, part_of(f.name, g.name))
            if segs or ends or children.get(j):
                continue
            part = part_of(*[fr.name for fr in frames], model.names[j])
            if part in LEAF_LENGTH:  # a hand or foot at the end of a chain: continue its parent segment
                d = model.jointPlacements[j].translation
                d = d / np.linalg.norm(d) if np.linalg.norm(d) > 1e-6 else np.array([0.0, 0.0, -1.0])
                add(f"{f.name}_substitute", f, np.zeros(3), LEAF_LENGTH[part] * d, part)

        def nearest(p: np.ndarray, pool: Sequence[Limb]) -> float:
            best = np.inf
            for lb in pool:
                M = data.oMf[model.getFrameId(lb.frame)]
                a, b = M.act(lb.start), M.act(lb.end)
                ab = b - a
                t = float(np.clip(np.dot(p - a, ab) / max(float(np.dot(ab, ab)), 1e-12), 0.0, 1.0))
                best = min(best, float(np.linalg.norm(a + t * ab - p)) - lb.radius)
            return best

        names = {f.name for f in model.frames}
        head = roles.get("head") or next((n for n in ("head", "skull") if n in names), None)
        if head in names:
            fr = model.frames[model.getFrameId(head)]
            p = data.oMf[model.getFrameId(head)].translation
            if nearest(p, [*limbs, *out]) > HEAD_RADIUS:
                j = fr.parentJoint
                off = fr.placement.translation
                if np.linalg.norm(off) >= 0.05:
                    c_f = np.zeros(3)
                else:  # the frame is at the top of the neck: the head sits above it
                    up_w = data.oMi[j].translation - data.oMi[model.parents[j]].translation
                    up_w = up_w / np.linalg.norm(up_w) if np.linalg.norm(up_w) > 1e-6 else np.array([0.0, 0.0, 1.0])
                    c_f = data.oMf[model.getFrameId(head)].rotation.T @ (HEAD_RADIUS * up_w)
                out.append(Limb(f"{head}_substitute", head, "sphere", c_f.copy(), c_f.copy(), HEAD_RADIUS,
                                np.eye(4), (HEAD_RADIUS,)))
        for role in ("left_hand", "right_hand"):
            hand = roles.get(role) or (role if role in names else None)
            if hand not in names:
                continue
            fid = model.getFrameId(hand)
            fr = model.frames[fid]
            if nearest(data.oMf[fid].translation, [*limbs, *out]) <= 0.03:
                continue
            j = fr.parentJoint
            jf = next((f for f in by_joint.get(j, []) if f.name != hand), fr)
            off = fr.placement.translation
            if np.linalg.norm(off) > 0.03:
                add(f"{hand}_substitute", jf, np.zeros(3), off, "hand")
            else:
                d = model.jointPlacements[j].translation
                d = d / np.linalg.norm(d) if np.linalg.norm(d) > 1e-6 else np.array([0.0, 0.0, -1.0])
                add(f"{hand}_substitute", jf, off, off + LEAF_LENGTH["hand"] * d, "hand")
        return out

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
        """Uniform configuration(s) within limits (continuous joints in [-pi, pi]); (nq,) or (n, nq).

        A free root's joints (:attr:`root_joints`) stay at the rest pose: their limits bound where the
        person may go, not where a random pose should put them."""
        lo = np.where(np.isfinite(self.lower), self.lower, -math.pi)
        hi = np.where(np.isfinite(self.upper), self.upper, math.pi)
        shape = (self.nq,) if n is None else (n, self.nq)
        out = rng.uniform(lo, hi, size=shape)
        if self.root_joints.size:
            out[..., self.root_joints] = self._rest[self.root_joints]
        return out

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
            if name in self.locked_joints or (name in ROOT_JOINTS and not self.root_joints.size):
                continue  # a free root's joints given to a fixed-root skeleton: the root stays where it is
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

    def root_frame(self) -> str:
        """The frame that stands for the root: the ``pelvis`` keypoint, else the root link (the body frame
        moved by a free root's last joint, or the first body frame of a fixed one)."""
        if "pelvis" in self.keypoints:
            return self.keypoints["pelvis"]
        model = self.model
        last = model.getJointId(self.joint_names[int(self.root_joints[-1])]) if self.root_joints.size else 0
        for f in model.frames:
            if f.parentJoint == last and f.type == pin.FrameType.BODY and not f.name.startswith("humim_"):
                return f.name
        raise InvalidFrame("pelvis", self.frame_names)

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
        """World 'up' of this skeleton: the axis nearest to root -> head at rest; the head is the ``head``
        end-effector or keypoint, else the ``neck`` keypoint, else a frame named like a head or neck
        (:func:`body_part`); +z when there is none."""
        top = self.end_effectors.get("head") or next((self.keypoints[k] for k in ("head", "neck")
                                                      if k in self.keypoints), None)
        if top is None:
            top = next((n for n in self.frame_names if body_part(n) in ("head", "neck")), None)
        if top is None:
            return np.array([0.0, 0.0, 1.0])
        self.forward(self._rest)
        return _nearest_axis(self.data.oMf[self.frame_id(top)].translation - self.data.oMi[0].translation)

    def __repr__(self) -> str:
        return (f"Skeleton({self.urdf_path.name if self.urdf_path else 'model'}, nq={self.nq}, "
                f"end_effectors={self.end_effectors}, limbs={len(self.limbs)})")
