"""The body fitted to a person: segment lengths and girths of a skeleton, scaled from its URDF.

A URDF is a prior, not the person. :class:`BodyShape` holds factors relative to the URDF's own body
(1 = as the URDF has it): an overall ``scale`` (height), one length factor per segment of
:data:`SEGMENTS` and one girth factor per region of :data:`GIRTHS`. :func:`apply_body` builds a new
:class:`~humim.skeleton.Skeleton` of that body; the joint axes, limits and names do not change, so a
joint vector means the same pose on every body.

How a segment is scaled. A segment runs between two keypoint frames (e.g. ``left_shoulder`` ->
``left_elbow``); its direction u is ``b - a`` at the neutral configuration (q = 0), snapped to the
nearest world axis when within 30 degrees of it (so that the shoulder width is lateral although the
neck frame sits above the shoulders). Every joint placement on the kinematic chain from a's joint to
b's joint, and b's own frame offset, is split into its component along u, scaled by the segment's
factor, and the rest, scaled by the factor of the segment its parent joint belongs to (so the
clavicle's vertical offset follows the trunk and its lateral one the shoulder width). Then
everything is multiplied by ``scale``. A limb (capsule or box) follows the segment that starts at its
joint: along u by the length factor, across by its region's girth, and by ``scale``. Joints, frames
and limbs outside every segment (a URDF without the standard frame names) get ``scale`` (and girth
``trunk`` for limbs) only.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from .exceptions import ClipError, InvalidParameter
from .skeleton import Limb, Skeleton

#: Segments: name -> the (start, end) keypoint pairs that share its length factor (left and right).
SEGMENTS: dict[str, tuple[tuple[str, str], ...]] = {
    "trunk": (("pelvis", "neck"),),
    "neck": (("neck", "head"),),
    "shoulder_width": (("neck", "left_shoulder"), ("neck", "right_shoulder")),
    "upper_arm": (("left_shoulder", "left_elbow"), ("right_shoulder", "right_elbow")),
    "forearm": (("left_elbow", "left_wrist"), ("right_elbow", "right_wrist")),
    "hand": (("left_wrist", "left_hand"), ("right_wrist", "right_hand")),
    "hip_width": (("pelvis", "left_hip"), ("pelvis", "right_hip")),
    "thigh": (("left_hip", "left_knee"), ("right_hip", "right_knee")),
    "shank": (("left_knee", "left_ankle"), ("right_knee", "right_ankle")),
    "foot": (("left_ankle", "left_foot"), ("right_ankle", "right_foot")),
}
#: Girth regions and the segments whose limbs they thicken.
GIRTHS: dict[str, tuple[str, ...]] = {
    "trunk": ("trunk", "shoulder_width", "hip_width"),
    "head": ("neck",),
    "arm": ("upper_arm", "forearm", "hand"),
    "leg": ("thigh", "shank", "foot"),
}
REGION_OF: dict[str, str] = {seg: region for region, segs in GIRTHS.items() for seg in segs}
#: Accepted range of every factor (a body half or twice the model's size is a mistake, not a person).
FACTOR_RANGE = (0.5, 2.0)
_SNAP_COS = math.cos(math.radians(30.0))


def _factor(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InvalidParameter(f"{what} must be a number, got {value!r}")
    lo, hi = FACTOR_RANGE
    if not lo <= value <= hi:
        raise InvalidParameter(f"{what} = {value:g} is outside [{lo:g}, {hi:g}] (a factor of the model's size)")
    return float(value)


@dataclass(frozen=True)
class BodyShape:
    """A body as factors of a URDF's own (1 = the URDF's).

    Attributes:
        scale: overall size (height) factor [1].
        lengths: segment name (:data:`SEGMENTS`) -> length factor [1]; missing segments are 1.
        girths: region name (:data:`GIRTHS`) -> limb thickness factor [1]; missing regions are 1.
    """

    scale: float = 1.0
    lengths: Mapping[str, float] = field(default_factory=dict)
    girths: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _factor(self.scale, "BodyShape.scale")
        for name, v in self.lengths.items():
            if name not in SEGMENTS:
                raise InvalidParameter(f"BodyShape.lengths: unknown segment {name!r}; segments: {', '.join(SEGMENTS)}")
            _factor(v, f"BodyShape.lengths[{name!r}]")
        for name, v in self.girths.items():
            if name not in GIRTHS:
                raise InvalidParameter(f"BodyShape.girths: unknown region {name!r}; regions: {', '.join(GIRTHS)}")
            _factor(v, f"BodyShape.girths[{name!r}]")

    def length(self, segment: str) -> float:
        """Length factor of a segment (1 when not set)."""
        return float(self.lengths.get(segment, 1.0))

    def girth(self, region: str) -> float:
        """Girth factor of a region (1 when not set)."""
        return float(self.girths.get(region, 1.0))

    def to_json(self, skeleton: Skeleton | None = None) -> dict[str, Any]:
        """JSON-friendly dict; with the (unscaled) skeleton, also the segment lengths it gives [m]."""
        out: dict[str, Any] = {"scale": self.scale, "lengths": dict(self.lengths), "girths": dict(self.girths)}
        if skeleton is not None:
            out["segment_lengths_m"] = segment_lengths(apply_body(skeleton, self))
        return out

    @classmethod
    def from_json(cls, data: Any, source: str = "body") -> BodyShape:
        """Read :meth:`to_json`'s dict (``segment_lengths_m`` is informative and ignored)."""
        if not isinstance(data, dict):
            raise ClipError(f"{source}: must be a JSON object with 'scale', 'lengths', 'girths'")
        unknown = sorted(set(data) - {"scale", "lengths", "girths", "segment_lengths_m", "height_m", "fitted"})
        if unknown:
            raise ClipError(f"{source}: unknown field(s) {unknown}; expected 'scale', 'lengths', 'girths'")
        for key in ("lengths", "girths"):
            if not isinstance(data.get(key, {}), dict):
                raise ClipError(f"{source}: '{key}' must be an object name -> factor")
        try:
            return cls(data.get("scale", 1.0), dict(data.get("lengths", {})), dict(data.get("girths", {})))
        except InvalidParameter as e:
            raise ClipError(f"{source}: {e}") from None

    def save(self, path: str | Path, skeleton: Skeleton | None = None) -> Path:
        """Write body.json (atomically)."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.to_json(skeleton), indent=2) + "\n")
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: str | Path) -> BodyShape:
        """Read body.json; ClipError naming the file."""
        from .io import read_json

        path = Path(path)
        return cls.from_json(read_json(path), str(path))


def _snap(u: np.ndarray) -> np.ndarray:
    k = int(np.argmax(np.abs(u)))
    if abs(u[k]) >= _SNAP_COS:
        e = np.zeros(3)
        e[k] = math.copysign(1.0, u[k])
        return e
    return u


class BodyScaler:
    """Precomputed split of a skeleton's placements into segments, to apply many bodies fast.

    Built once per (unscaled) skeleton; :meth:`apply` writes a body's placements into
    :attr:`model` (a private copy) and :meth:`skeleton` returns a full Skeleton of it.
    """

    def __init__(self, skeleton: Skeleton) -> None:
        base = getattr(skeleton, "_unscaled", None) or skeleton
        self.base = base
        self.model = pin.Model(base.model)
        self.data = self.model.createData()
        model = base.model
        data = model.createData()
        pin.framesForwardKinematics(model, data, base.to_pinocchio(base.clamp(np.zeros(base.nq))))
        self.segments: list[str] = []  # segment names present in this skeleton
        seg_of_joint: dict[int, tuple[str, np.ndarray]] = {}
        seg_of_frame: dict[int, tuple[str, np.ndarray]] = {}
        self.pairs: dict[str, list[tuple[int, int]]] = {}
        starts_at: dict[int, int] = {}  # first joint of a segment chain -> frame a (on the chain's parent joint)
        kp = base.keypoints
        for seg, pairs in SEGMENTS.items():
            for a, b in pairs:
                if a not in kp or b not in kp:
                    continue
                fa, fb = base.frame_id(kp[a]), base.frame_id(kp[b])
                ja, jb = model.frames[fa].parentJoint, model.frames[fb].parentJoint
                if ja not in model.supports[jb]:
                    continue
                u = data.oMf[fb].translation - data.oMf[fa].translation
                if np.linalg.norm(u) < 1e-6:
                    continue
                u = _snap(u / np.linalg.norm(u))
                for j in model.supports[jb]:
                    if j > 0 and j not in model.supports[ja]:
                        seg_of_joint[j] = (seg, u)
                        if model.parents[j] == ja:  # the chain's first joint: its offset starts at Ja, not at a
                            starts_at[j] = fa
                seg_of_frame[fb] = (seg, u)
                self.pairs.setdefault(seg, []).append((fa, fb))
                if seg not in self.segments:
                    self.segments.append(seg)
        # frame offsets, then joint placements, each (index, along (3,), rest (3,), own segment, parent's
        # segment[, frame a whose scaled offset the joint starts from]), in the parent joint's frame
        self._frames: list[tuple[int, np.ndarray, np.ndarray, str | None, str | None]] = []
        for i, f in enumerate(model.frames):
            o = f.placement.translation.copy()
            if np.linalg.norm(o) < 1e-12:
                continue
            own = seg_of_frame.get(i)
            par = seg_of_joint.get(f.parentJoint, (None, None))[0]
            along = np.zeros(3)
            if own is not None:
                u = data.oMi[f.parentJoint].rotation.T @ own[1]
                along = float(o @ u) * u
            self._frames.append((i, along, o - along, own[0] if own else None, par))
        self._joints: list[tuple[int, np.ndarray, np.ndarray, str | None, str | None, int | None]] = []
        for j in range(1, model.njoints):
            o = model.jointPlacements[j].translation.copy()
            p = model.parents[j]
            own = seg_of_joint.get(j)
            par = seg_of_joint.get(p, (None, None))[0]
            pre = starts_at.get(j)
            if pre is not None:  # the part from Ja to a is frame a's offset, scaled as that frame
                o = o - model.frames[pre].placement.translation
            along = np.zeros(3)
            if own is not None:
                u = data.oMi[p].rotation.T @ own[1]  # in the parent joint's frame
                along = float(o @ u) * u
            self._joints.append((j, along, o - along, own[0] if own else None, par, pre))
        # limbs: the segment starting at the limb's joint (best aligned with its axis), u in the limb frame
        children: dict[int, list[int]] = {}
        for c in range(1, model.njoints):
            children.setdefault(model.parents[c], []).append(c)
        self._limbs: list[tuple[Limb, str | None, np.ndarray]] = []
        for lb in base.limbs:
            fid = base.frame_id(lb.frame)
            j = model.frames[fid].parentJoint
            cands = [seg_of_joint[c] for c in children.get(j, []) if c in seg_of_joint]
            cands += [seg_of_frame[i] for i, f in enumerate(model.frames) if f.parentJoint == j and i in seg_of_frame]
            if not cands and j in seg_of_joint:
                cands = [seg_of_joint[j]]
            R_f = data.oMf[fid].rotation
            axis = R_f @ (lb.end - lb.start)
            if cands:
                seg, u = max(cands, key=lambda c: abs(float(c[1] @ axis)))
                self._limbs.append((lb, seg, R_f.T @ u))
            else:
                self._limbs.append((lb, None, np.zeros(3)))

    def apply(self, body: BodyShape) -> None:
        """Write ``body``'s joint and frame placements into :attr:`model`."""
        s = body.scale

        def f(seg: str | None) -> float:
            return 1.0 if seg is None else body.length(seg)

        for i, along, rest, own, par in self._frames:
            fr = self.model.frames[i]
            M = fr.placement
            M.translation = s * (f(own) * along + f(par) * rest)
            fr.placement = M
            self.model.frames[i] = fr
        for j, along, rest, own, par, pre in self._joints:
            M = self.model.jointPlacements[j]
            t = s * (f(own) * along + f(par) * rest)
            if pre is not None:
                t = t + self.model.frames[pre].placement.translation
            M.translation = t
            self.model.jointPlacements[j] = M

    def limbs(self, body: BodyShape) -> list[Limb]:
        """The skeleton's limbs for ``body`` (see the module docstring)."""
        s = body.scale
        out = []
        for lb, seg, u in self._limbs:
            g = body.girth(REGION_OF.get(seg, "trunk")) if seg is not None else body.girth("trunk")
            fl = body.length(seg) if seg is not None else g
            A = s * (g * np.eye(3) + (fl - g) * np.outer(u, u))
            T = lb.T_frame_shape.copy()
            T[:3, 3] = A @ T[:3, 3]
            if lb.shape in ("box", "mesh") and len(lb.size) == 3:
                size = tuple(float(lb.size[i] * np.linalg.norm(A @ T[:3, i])) for i in range(3))
            elif lb.shape in ("capsule", "cylinder") and len(lb.size) == 2:
                size = (float(lb.size[0] * s * g), float(lb.size[1] * np.linalg.norm(A @ T[:3, 2])))
            else:
                size = tuple(float(v * s * g) for v in lb.size)
            out.append(Limb(lb.name, lb.frame, lb.shape, A @ lb.start, A @ lb.end, float(lb.radius * s * g), T, size))
        return out

    def skeleton(self, body: BodyShape) -> Skeleton:
        """A Skeleton of ``body`` (its own model; names, limits, rest pose and roles as the base's)."""
        self.apply(body)
        b = self.base
        sk = Skeleton(pin.Model(self.model), urdf_path=b.urdf_path, end_effectors=b.end_effectors,
                      keypoints=b.keypoints, limbs=self.limbs(body), locked=b.locked_joints, root=b.root)
        sk._rest = b._rest.copy()
        sk._rest.setflags(write=True)
        sk.body = body
        sk._unscaled = b
        return sk


def apply_body(skeleton: Skeleton, body: BodyShape) -> Skeleton:
    """The skeleton with ``body``'s segment lengths and girths (factors of its unscaled URDF's)."""
    return BodyScaler(skeleton).skeleton(body)


def segment_lengths(skeleton: Skeleton) -> dict[str, float]:
    """Length [m] of each segment of :data:`SEGMENTS` the skeleton has (mean over left and right),
    measured between its keypoint frames at q = 0 (clamped into the limits)."""
    kp = skeleton.keypoints
    q = skeleton.clamp(np.zeros(skeleton.nq))
    out: dict[str, float] = {}
    for seg, pairs in SEGMENTS.items():
        d = []
        for a, b in pairs:
            if a in kp and b in kp:
                pa, pb = skeleton.frame_positions(q, [kp[a], kp[b]])
                d.append(float(np.linalg.norm(pb - pa)))
        if d:
            out[seg] = float(np.mean(d))
    return out
