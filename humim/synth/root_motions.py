"""Motions with a moving root: a standing full body (feet planted by IK) and a seated patient who shifts.

The skeleton must have a free root (``Skeleton.from_urdf(..., root="free")``: ``root_x/y/z`` [m],
``root_yaw/pitch/roll`` [rad] lead q). Two families:

* **Standing** (needs the legs of ``humim/models/full_body.urdf``: ``<side>_hip_flexion`` ...
  ``<side>_ankle_inversion`` and frames ``<side>_hip`` / ``<side>_knee`` / ``<side>_ankle``): keyframes
  (:class:`Stance`) give the pelvis's position over the floor and its yaw / pitch / roll, each foot's
  placement, and trunk joints, joined by minimum-jerk segments (progress s). A foot whose placement
  changes between two keyframes steps: its heel rises first (toe-off, :data:`TOE_OFF_DEG` at a third
  of the move), the front edge of its sole lifts by :data:`STEP_LIFT` (a ``16 s^2 (1 - s)^2`` bump)
  while it moves as ``min_jerk(s)`` (so it leaves and meets the floor vertically), and it lands flat.
  The pelvis height is the highest that keeps every knee bent by at least :data:`MIN_KNEE_DEG` (a
  smooth minimum over the legs, and below any keyframed ``drop``): it dips when the feet are apart, as
  in walking. The leg joints are then solved per frame so that each foot is exactly where it should
  be (:class:`~humim.ik.IKSolver` on the legs, within 2e-5 m and 2e-4 rad); where the ankle's
  dorsiflexion limit forbids that (a foot far behind the pelvis) the heel rises further about the
  front edge of the sole, by the smallest angle that works, and comes down again at most
  :data:`HEEL_LOWERING` deg/s. Distances are for the 1.75 m model and scale with the person's leg
  length (``scale = (thigh + shank) / 0.859 m``).
* **Seated** (any skeleton with a free root, e.g. the default upper body): keyframes of small pelvis
  translations (a few cm), lean (pitch, roll) and turn (yaw) on the chair.

Either can be combined with an arm exercise of :mod:`humim.synth.motions`: ``"sway+shoulder_abduction"``
is the sway with both arms raised sideways (the exercise's own timing; standing, its lap pose is
:data:`~humim.synth.motions.HANG`, arms at the sides). The two timelines are added as deviations from
the rest pose and clamped into the joint limits.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..exceptions import InvalidParameter
from ..skeleton import ROOT_JOINTS, Skeleton

D = math.radians

#: Lowest knee flexion of a standing leg [deg]: the pelvis never rises higher (a straight knee is
#: singular for the leg IK and rarely seen in a relaxed stance).
MIN_KNEE_DEG = 8.0
#: Height a stepping foot is lifted at mid-step [m] (1.75 m model).
STEP_LIFT = 0.07
#: Leg length (hip -> ankle) of the bundled full body [m]: the unit of the standing distances.
MODEL_LEG = 0.85925
#: Heel rise of a stepping foot at a third of its swing [deg] (toe-off; flat again when it lands).
TOE_OFF_DEG = 25.0
#: Fastest lowering of a raised heel [deg/s] (a heel-rise the joint limits force is not dropped in one frame).
HEEL_LOWERING = 90.0
#: Softness of the minimum over the legs' height limits [m].
_SMOOTH = 0.004
LEG_JOINTS = tuple(f"{s}_{j}" for s in ("left", "right") for j in (
    "hip_flexion", "hip_abduction", "hip_rotation", "knee_flexion", "ankle_flexion", "ankle_inversion"))


@dataclass(frozen=True)
class Stance:
    """A keyframe of a standing motion: reached in ``move`` seconds, then held ``hold`` seconds.

    Attributes:
        pelvis: (x [m], y [m], yaw [deg]) of the pelvis over the floor, world axes (x forward, y left).
        left, right: foot placements (cx [m], cy [m], yaw [deg]): the foot's own place at q = 0
            turned by yaw about (0, 0) and moved by (cx, cy); (0, 0, 0) is where it stands at q = 0.
        pitch, roll: pelvis lean forward (+) and to the right (+) [deg].
        drop: lowering of the pelvis [m] (it may sit lower, never higher: see the module docstring).
        joints: other joints (trunk, neck) [deg].
    """

    move: float = 1.0
    hold: float = 0.0
    pelvis: tuple[float, float, float] = (0.0, 0.0, 0.0)
    left: tuple[float, float, float] = (0.0, 0.0, 0.0)
    right: tuple[float, float, float] = (0.0, 0.0, 0.0)
    pitch: float = 0.0
    roll: float = 0.0
    drop: float = 0.0
    joints: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Seat:
    """A keyframe of a seated shift: pelvis (x, y, z) [m] and (yaw, pitch, roll) [deg] on the chair."""

    move: float = 1.0
    hold: float = 0.0
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ypr: tuple[float, float, float] = (0.0, 0.0, 0.0)
    joints: Mapping[str, float] = field(default_factory=dict)


def _quiet() -> list[Stance]:
    return [Stance(1.5, 1.5), Stance(1.5, 1.5)]


def _sway() -> list[Stance]:
    """Voluntary sway over the ankles: forward 6 cm, back 4 cm, left and right 4 cm, a circle."""
    return [Stance(1.6, 0.4, (0.06, 0, 0)), Stance(2.2, 0.4, (-0.04, 0, 0)), Stance(1.6, 0.2, (0, 0, 0)),
            Stance(1.4, 0.4, (0, 0.04, 0)), Stance(2.0, 0.4, (0, -0.04, 0)), Stance(1.2, 0.2, (0.0, 0.0, 0)),
            Stance(1.0, 0.0, (0.03, 0.03, 0)), Stance(1.0, 0.0, (-0.03, 0.03, 0)), Stance(1.0, 0.0, (-0.03, -0.03, 0)),
            Stance(1.0, 0.0, (0.03, -0.03, 0)), Stance(1.2, 0.5, (0, 0, 0))]


def _weight_shift() -> list[Stance]:
    """Weight over the left foot then the right, twice: the pelvis 8 cm to each side."""
    keys: list[Stance] = []
    for _ in range(2):
        keys += [Stance(1.3, 0.6, (0, 0.08, 0), roll=-2.0), Stance(2.0, 0.6, (0, -0.08, 0), roll=2.0)]
    return keys + [Stance(1.3, 0.6)]


def _steps_forward_back() -> list[Stance]:
    """Two steps forward (right 0.30 m, left to 0.60 m, right joins), a pause, and the same backward: the
    pelvis moves 0.60 m forward and back, never more than 0.20 m from a standing foot."""
    w = 0.035  # weight shift toward the standing foot [m]
    keys = [Stance(0.9, 0.1, (0.0, w, 0))]  # weight on the left
    for sign, far in ((1.0, 0.60), (-1.0, 0.0)):  # forward, then back
        a, b, c = (0.0, 0.30, 0.60) if sign > 0 else (0.60, 0.30, 0.0)
        first, second = ("right", "left") if sign > 0 else ("left", "right")
        one = {first: (b, 0, 0), second: (a, 0, 0)}
        two = {first: (b, 0, 0), second: (c, 0, 0)}
        both = {first: (c, 0, 0), second: (c, 0, 0)}
        s1 = w if first == "right" else -w  # the pelvis leans over the standing foot
        keys += [
            Stance(0.9, 0.0, (a + 0.10 * sign, 0.5 * s1, 0), **one),  # first foot steps, the pelvis follows a bit
            Stance(0.7, 0.0, (a + 0.20 * sign, -s1, 0), **one),  # weight onto the first foot
            Stance(1.0, 0.0, (a + 0.40 * sign, -0.5 * s1, 0), **two),  # second foot passes it
            Stance(0.7, 0.0, (a + 0.50 * sign, s1, 0), **two),  # weight onto the second foot
            Stance(0.9, 0.0 if sign < 0 else 1.0, (c, 0.0, 0), **both),  # first foot joins
        ]
        if sign > 0:
            keys.append(Stance(0.8, 0.1, (far, -w, 0), **both))  # weight on the right before stepping back
    return keys + [Stance(0.6, 0.8)]


def _steps_sideways() -> list[Stance]:
    """Two side steps to the left (0.25 m each) and two back: the pelvis moves 0.50 m sideways and back."""
    keys = [Stance(0.6, 0.1)]
    for a, b in ((0.0, 0.25), (0.25, 0.50)):
        keys += [Stance(0.7, 0.0, (0, a - 0.035, 0), left=(0, a, 0), right=(0, a, 0)),        # weight right
                 Stance(0.8, 0.0, (0, 0.5 * (a + b), 0), left=(0, b, 0), right=(0, a, 0)),   # left steps out
                 Stance(0.7, 0.0, (0, b + 0.035, 0), left=(0, b, 0), right=(0, a, 0)),      # weight left
                 Stance(0.8, 0.2, (0, b, 0), left=(0, b, 0), right=(0, b, 0))]               # right closes
    keys[-1] = Stance(0.8, 0.8, (0, 0.50, 0), left=(0, 0.50, 0), right=(0, 0.50, 0))
    for a, b in ((0.50, 0.25), (0.25, 0.0)):
        keys += [Stance(0.7, 0.0, (0, a + 0.035, 0), left=(0, a, 0), right=(0, a, 0)),
                 Stance(0.8, 0.0, (0, 0.5 * (a + b), 0), left=(0, a, 0), right=(0, b, 0)),
                 Stance(0.7, 0.0, (0, b - 0.035, 0), left=(0, a, 0), right=(0, b, 0)),
                 Stance(0.8, 0.2, (0, b, 0), left=(0, b, 0), right=(0, b, 0))]
    return keys + [Stance(0.6, 0.6)]


def _lean() -> list[Stance]:
    """Leaning: forward from the hips (pelvis pitch 25 deg, trunk 15 deg), back 8 deg, to each side 20 deg."""
    return [
        Stance(1.8, 0.8, (-0.07, 0, 0), pitch=25.0, drop=0.02, joints={"lumbar_flexion": 15.0}),
        Stance(1.6, 0.3),
        Stance(1.4, 0.6, (0.03, 0, 0), pitch=-6.0, joints={"lumbar_flexion": -12.0, "neck_flexion": -10.0}),
        Stance(1.4, 0.3),
        Stance(1.5, 0.6, (0, 0.03, 0), roll=-4.0, joints={"lumbar_lateral": 20.0}),
        Stance(2.0, 0.6, (0, -0.03, 0), roll=4.0, joints={"lumbar_lateral": -20.0}),
        Stance(1.5, 0.6),
    ]


def _turn() -> list[Stance]:
    """Turning about the vertical in four steps of 30 deg, to +60 deg (left) and back, then to -60 deg and
    back; the pelvis turns between the feet (at most 20 deg from either)."""
    keys: list[Stance] = []
    for sgn in (1.0, -1.0):
        lead, trail = ("left", "right") if sgn > 0 else ("right", "left")
        for pelvis, a, b, hold in ((10, 0, 0, 0.0), (20, 30, 0, 0.0), (30, 30, 30, 0.0), (45, 60, 30, 0.0),
                                   (60, 60, 60, 1.0), (45, 30, 60, 0.0), (30, 30, 30, 0.0), (15, 0, 30, 0.0),
                                   (0, 0, 0, 0.6)):
            keys.append(Stance(0.9, hold, (0, 0, sgn * pelvis), **{lead: (0, 0, sgn * a), trail: (0, 0, sgn * b)}))
    return keys


def _seated_shift() -> list[Seat]:
    """On the chair: slide forward 3 cm and lean 12 deg, back; shift 2.5 cm to each side with a 4 deg
    lateral lean; turn 8 deg each way; slump back 2 cm."""
    return [
        Seat(1.6, 0.6, (0.03, 0, 0), (0, 12, 0)),
        Seat(1.6, 0.4),
        Seat(1.4, 0.6, (0, 0.025, 0.004), (0, 0, -4)),
        Seat(2.0, 0.6, (0, -0.025, 0.004), (0, 0, 4)),
        Seat(1.4, 0.4),
        Seat(1.4, 0.5, (0, 0, 0), (8, 0, 0)),
        Seat(2.0, 0.5, (0, 0, 0), (-8, 0, 0)),
        Seat(1.4, 0.4),
        Seat(1.6, 0.8, (-0.02, 0, -0.005), (0, -6, 0), {"lumbar_flexion": 8.0}),
        Seat(1.6, 0.6),
    ]


#: name -> (description, posture, keyframes)
ROOT_MOTIONS: dict[str, tuple[str, str, Callable[[], list]]] = {
    "stand": ("standing still, with postural sway", "standing", _quiet),
    "sway": ("swaying over the ankles: forward 6 cm, back 4 cm, 4 cm to each side, a circle", "standing", _sway),
    "weight_shift": ("weight shifted side to side, the pelvis 8 cm over each foot, twice", "standing",
                     _weight_shift),
    "step": ("two steps forward and two back: the pelvis moves 0.60 m forward and back", "standing",
             _steps_forward_back),
    "step_sideways": ("two side steps to the left and two back: the pelvis moves 0.50 m sideways (0.535 m "
                      "with the weight over the left foot)", "standing",
                      _steps_sideways),
    "lean": ("leaning forward from the hips (25 deg), back, and to each side", "standing", _lean),
    "turn": ("turning about the vertical in 30 deg steps, to +60 deg and -60 deg", "standing", _turn),
    "seated_shift": ("seated: sliding 2-3 cm forward, back and sideways, leaning 12 deg and 4 deg, "
                     "turning 8 deg on the chair", "seated", _seated_shift),
}
#: The standing routine: (standing motion, arm exercise or None), about 60 s.
STANDING_ROUTINE: tuple[tuple[str, str | None], ...] = (
    ("sway", "shoulder_abduction"), ("weight_shift", "elbow_flexion"), ("step", None), ("turn", None),
)


def split_motion(name: str) -> tuple[str, str | None]:
    """``"sway+shoulder_abduction"`` -> ``("sway", "shoulder_abduction")``; ``"step"`` -> ``("step", None)``."""
    base, plus, arms = str(name).partition("+")
    return base, (arms if plus else None)


def is_root_motion(name: str) -> bool:
    """True for the names of this module (with or without an ``+exercise``)."""
    base = split_motion(name)[0]
    return base in ROOT_MOTIONS or base == "standing_routine"


def posture(name: str) -> str | None:
    """``"standing"``, ``"seated"`` (a root motion) or None (a fixed-root motion of :mod:`~humim.synth.motions`)."""
    base = split_motion(name)[0]
    if base == "standing_routine":
        return "standing"
    return ROOT_MOTIONS[base][1] if base in ROOT_MOTIONS else None


def root_motion_names() -> list[str]:
    """The motions of this module (each also takes ``+<exercise>``)."""
    return [*ROOT_MOTIONS, "standing_routine"]


def describe_root_motions() -> dict[str, str]:
    """name -> one-line description."""
    out = {k: v[0] for k, v in ROOT_MOTIONS.items()}
    out["standing_routine"] = ("sway with abduction, weight shift with curls, steps forward and back, turns "
                               "(61 s)")
    out["<motion>+<exercise>"] = "a root motion with an arm exercise, e.g. sway+shoulder_abduction, step+waving"
    return out


# ---------------------------------------------------------------------------------------------- timelines
def _timeline(moves: Sequence[tuple[float, float]], n_values: int, values: Sequence[np.ndarray], fps: float,
              start: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Min-jerk samples of keyframe values: (values (T, n), segment index (T,), progress s (T,), times (K+1,))."""
    from .motions import min_jerk

    times, poses, seg_of = [0.0], [np.asarray(start, float)], [-1]
    for k, ((move, hold), v) in enumerate(zip(moves, values, strict=True)):
        times.append(times[-1] + max(move, 1e-3))
        poses.append(np.asarray(v, float))
        seg_of.append(k)
        if hold > 0:
            times.append(times[-1] + hold)
            poses.append(np.asarray(v, float))
            seg_of.append(-1)  # a hold: nothing moves
    times_a, poses_a = np.array(times), np.array(poses).reshape(len(times), n_values)
    n = max(1, int(math.floor(times_a[-1] * fps + 1e-9)))
    t = np.arange(n) / fps
    k = np.clip(np.searchsorted(times_a, t, side="right") - 1, 0, len(times_a) - 2)
    tau = (t - times_a[k]) / np.maximum(times_a[k + 1] - times_a[k], 1e-9)
    s = min_jerk(tau)
    out = poses_a[k] + (poses_a[k + 1] - poses_a[k]) * s[:, None]
    return out, np.asarray(seg_of)[k + 1], s, times_a


def _smooth_min(values: np.ndarray, k: float = _SMOOTH) -> np.ndarray:
    """Smooth minimum along axis 0 (<= the minimum, within k log(n) of it)."""
    m = values.min(axis=0)
    return m - k * np.log(np.exp(-(values - m) / k).sum(axis=0))


def _idle_root(n: int, fps: float, rng: np.random.Generator, amplitude: float) -> np.ndarray:
    """Postural sway of the pelvis (n, 2) [m]: a few mm forward/back and sideways at 0.1-0.4 Hz."""
    t = np.arange(n) / fps
    out = np.zeros((n, 2))
    for axis, gain in ((0, 0.006), (1, 0.004)):
        f = rng.uniform(0.08, 0.4, size=3)
        ph = rng.uniform(0, 2 * math.pi, size=3)
        w = rng.uniform(0.4, 1.0, size=3)
        out[:, axis] = amplitude * gain * (w[:, None] * np.sin(2 * math.pi * f[:, None] * t + ph[:, None])).sum(0) / 2
    return out


# ---------------------------------------------------------------------------------------------- legs
def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _ry(a: float) -> np.ndarray:
    """Rotation about y by a: toes down (heel up) for a > 0."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


class _Legs:
    """Leg IK of a free-root full body: the legs on their own (root fixed, upper body locked)."""

    def __init__(self, skeleton: Skeleton, fps: float) -> None:
        from ..body import apply_body
        from ..ik import IKOptions, IKSolver

        missing = [j for j in LEG_JOINTS if j not in skeleton.joint_names]
        if missing or skeleton.urdf_path is None:
            raise InvalidParameter(
                f"standing motions need the legs of humim/models/full_body.urdf (joints {missing[:3]}... are missing "
                f"from {skeleton.urdf_path}): use --urdf full_body")
        base = getattr(skeleton, "_unscaled", None) or skeleton
        keep = set(LEG_JOINTS)
        locked = [n for n in base.joint_names if n not in keep and n not in ROOT_JOINTS]
        frames = [f"{s}_{f}" for s in ("left", "right") for f in ("hip", "knee", "ankle", "foot")]
        legs = Skeleton.from_urdf(base.urdf_path, locked_joints=locked, end_effectors={},
                                  keypoints={k: k for k in ("pelvis", *frames)})
        if skeleton.body is not None:
            legs = apply_body(legs, skeleton.body)
        self.legs = legs
        self.cols = [skeleton.joint_index(n) for n in legs.joint_names]
        self.solver = IKSolver(legs, options=IKOptions(tol=1e-5, angle_tol=1e-4, restarts=0, max_iterations=100))
        q0 = np.zeros(legs.nq)
        p = {k: legs.frame_positions(q0, [k])[0] for k in legs.keypoints}
        #: where the foot pivots when the heel rises, from the ankle (world axes at q = 0): the front edge of
        #: its sole (the foot box), so that nothing of the foot goes below the floor; else the toe frame
        self.toe = {s: self._pivot(legs, s) - p[f"{s}_ankle"] for s in ("left", "right")}
        self.ankle0 = {s: p[f"{s}_ankle"] for s in ("left", "right")}  # pelvis frame at q = 0 [m]
        thigh = np.mean([np.linalg.norm(p[f"{s}_knee"] - p[f"{s}_hip"]) for s in ("left", "right")])
        shank = np.mean([np.linalg.norm(p[f"{s}_ankle"] - p[f"{s}_knee"]) for s in ("left", "right")])
        self.leg_length = float(thigh + shank)
        k = D(MIN_KNEE_DEG)
        self.reach = float(math.sqrt(thigh**2 + shank**2 + 2 * thigh * shank * math.cos(k)))
        #: current heel rise of each foot [rad], and how much it may come down per frame
        self.rise = {"left": 0.0, "right": 0.0}
        self.lowering = D(HEEL_LOWERING) / fps
        self.rest = legs.clamp(np.zeros(legs.nq) + np.where(
            np.char.find(np.array(legs.joint_names), "knee") >= 0, 2 * k, 0.0))

    @staticmethod
    def _pivot(legs: Skeleton, side: str) -> np.ndarray:
        """Front-bottom-centre point of the side's foot box at q = 0 (world), or its toe frame."""
        q0 = np.zeros(legs.nq)
        toe = legs.frame_positions(q0, [f"{side}_foot"])[0]
        boxes = [lb for lb in legs.limbs if lb.shape == "box" and len(lb.size) == 3
                 and legs.model.frames[legs.frame_id(lb.frame)].parentJoint
                 == legs.model.frames[legs.frame_id(f"{side}_foot")].parentJoint]
        if not boxes:
            return toe
        lb = boxes[0]
        T = legs.frame_placement(q0, lb.frame) @ lb.T_frame_shape
        corners = np.array([T[:3, :3] @ (0.5 * np.asarray(lb.size) * [sx, sy, sz]) + T[:3, 3]
                            for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        front, bottom = corners[:, 0].max(), corners[:, 2].min()
        return np.array([front, T[1, 3], bottom])

    def solve(self, T_world_pelvis: np.ndarray, pivots: Mapping[str, np.ndarray], yaws: Mapping[str, float],
              pitches: Mapping[str, float], q_prev: np.ndarray) -> tuple[np.ndarray, float]:
        """Leg joints (legs q order) putting each foot's pivot (the front edge of its sole, :attr:`toe`) at
        ``pivots[side]`` (world [m]), the foot turned by ``yaws[side]`` and its heel raised by
        ``pitches[side]`` [rad] about the pivot (0: flat). Where the ankle's dorsiflexion limit forbids that,
        the heel rises further by the smallest angle that works (bisection to 0.05 deg), and such an extra
        rise comes down at most :data:`HEEL_LOWERING` deg/s. Returns the joints and the largest extra rise [rad]."""
        R, t = T_world_pelvis[:3, :3], T_world_pelvis[:3, 3]
        q = q_prev
        worst = 0.0
        for side in ("left", "right"):
            pivot = np.asarray(pivots[side], float)
            floor = max(0.0, self.rise[side] - self.lowering)  # an extra rise comes down at a finite rate
            q_side, ok = self._heel(side, R, t, pivot, yaws[side], pitches[side] + floor, q)
            rise = floor
            if not ok:  # heel up about the pivot: the smallest extra rise (>= floor) that the joint limits allow
                lo = floor
                for hi in floor + np.radians(np.arange(2.5, 45.1, 2.5)):
                    q_hi, ok = self._heel(side, R, t, pivot, yaws[side], pitches[side] + hi, q)
                    if ok:
                        break
                    lo = hi
                if not ok:
                    raise InvalidParameter(f"standing motion: the {side} foot cannot stand at {np.round(pivot, 3)} "
                                           "even with the heel raised 45 deg (the keyframes ask too much of the legs)")
                while hi - lo > D(0.05):
                    mid = 0.5 * (lo + hi)
                    q_mid, ok = self._heel(side, R, t, pivot, yaws[side], pitches[side] + mid, q)
                    lo, hi, q_hi = (lo, mid, q_mid) if ok else (mid, hi, q_hi)
                q_side, rise = q_hi, hi
            self.rise[side] = rise
            worst = max(worst, rise)
            q = q_side
        return q, worst

    def _heel(self, side: str, R: np.ndarray, t: np.ndarray, pivot: np.ndarray, yaw: float, rise: float,
              q0: np.ndarray) -> tuple[np.ndarray, bool]:
        """:meth:`_foot` for the foot turned by ``yaw`` and pitched toes-down by ``rise`` about ``pivot``."""
        Rf = _rz(yaw) @ _ry(rise)
        return self._foot(side, R, t, pivot - Rf @ self.toe[side], Rf, q0)

    def _foot(self, side: str, R: np.ndarray, t: np.ndarray, ankle: np.ndarray, Rf: np.ndarray,
              q0: np.ndarray) -> tuple[np.ndarray, bool]:
        """One leg's joints for its ankle at ``ankle`` (world) with the foot's orientation ``Rf`` (world)."""
        from ..ik import OrientationGoal, PositionGoal, PostureGoal

        goals = [PositionGoal(f"{side}_ankle", R.T @ (ankle - t)), OrientationGoal(f"{side}_ankle", R.T @ Rf),
                 PostureGoal(q0, 1e-7)]
        res = self.solver.solve(goals, q0)
        return res.q, res.errors[0] <= 2e-5 and res.errors[1] <= 2e-4


def _standing(keys: Sequence[Stance], skeleton: Skeleton, fps: float, rng: np.random.Generator,
              idle: float) -> tuple[np.ndarray, np.ndarray]:
    """(Q (T, nq) of the root, legs and keyed trunk joints, leg-length scale) of standing keyframes."""
    from .motions import min_jerk

    legs = _Legs(skeleton, fps)
    scale = legs.leg_length / MODEL_LEG
    names = sorted({n for k in keys for n in k.joints})
    for n in names:
        skeleton.joint_index(n)
    vals = []
    for k in keys:
        v = [k.pelvis[0] * scale, k.pelvis[1] * scale, D(k.pelvis[2]), D(k.pitch), D(k.roll), k.drop * scale]
        for f in (k.left, k.right):
            v += [f[0] * scale, f[1] * scale, D(f[2])]
        v += [D(k.joints.get(n, 0.0)) for n in names]
        vals.append(np.array(v))
    start = np.zeros(12 + len(names))
    V, seg, s, _ = _timeline([(k.move, k.hold) for k in keys], len(start), vals, fps, start)
    n = len(V)
    V[:, 0:2] += _idle_root(n, fps, rng, idle)
    # feet: a foot whose placement changes within a segment steps: toe-off (the heel rises first), swing, and
    # it sets down flat and vertically (the pivot's height 16 s^2 (1-s)^2 has zero slope at both ends)
    prev = np.vstack([start, np.array(vals)])  # value at the start of segment k is prev[k]
    pivots, pitch = {}, {}
    for i, side in enumerate(("left", "right")):
        cols = slice(6 + 3 * i, 9 + 3 * i)
        moving = np.array([not np.allclose(prev[k][cols], prev[k + 1][cols]) for k in range(len(keys))])
        swing = (seg >= 0) & moving[np.maximum(seg, 0)]
        k = np.maximum(seg[swing], 0)  # a swing's placement progresses as min_jerk(s): ~s^3, slower than the lift
        V[swing, cols] = prev[k][:, cols] + (prev[k + 1][:, cols] - prev[k][:, cols]) * min_jerk(s[swing])[:, None]
        lift = np.where(swing, STEP_LIFT * scale * 16 * s**2 * (1 - s) ** 2, 0.0)
        pitch[side] = np.where(swing, D(TOE_OFF_DEG) * 6.75 * s * (1 - s) ** 2, 0.0)  # peak at s = 1/3
        cx, cy, yaw = V[:, 6 + 3 * i], V[:, 7 + 3 * i], V[:, 8 + 3 * i]
        p0 = legs.ankle0[side] + legs.toe[side]
        pivots[side] = np.stack([cx + np.cos(yaw) * p0[0] - np.sin(yaw) * p0[1],
                                 cy + np.sin(yaw) * p0[0] + np.cos(yaw) * p0[1], p0[2] + lift], axis=1)
    ankles = {side: np.array([pivots[side][f] - _rz(V[f, 8 + 3 * i]) @ _ry(pitch[side][f]) @ legs.toe[side]
                              for f in range(n)]) for i, side in enumerate(("left", "right"))}
    Q = np.repeat(skeleton.rest()[None], n, axis=0)
    ri = [skeleton.joint_index(j) for j in ROOT_JOINTS]
    Q[:, ri[0]], Q[:, ri[1]] = V[:, 0], V[:, 1]
    Q[:, ri[3]], Q[:, ri[4]], Q[:, ri[5]] = V[:, 2], V[:, 3], V[:, 4]
    Q[:, ri[2]] = 0.0
    for j, name in enumerate(names):
        Q[:, skeleton.joint_index(name)] += V[:, 12 + j]
    # pelvis height: as high as every leg allows (knee >= MIN_KNEE_DEG), and at most -drop
    hips = {side: np.empty((n, 3)) for side in ("left", "right")}
    sk = skeleton.copy()
    hip_ids = [sk.frame_id(f"{side}_hip") for side in ("left", "right")]
    pel = sk.frame_id(sk.keypoints.get("pelvis", "pelvis"))
    T_pel = np.empty((n, 4, 4))
    for f in range(n):
        sk.forward(Q[f])
        for side, fid in zip(("left", "right"), hip_ids, strict=True):
            hips[side][f] = sk.data.oMf[fid].translation
        T_pel[f] = sk.data.oMf[pel].homogeneous
    limits = [-V[:, 5]]
    for side in ("left", "right"):
        d = ankles[side] - hips[side]
        r2 = d[:, 0] ** 2 + d[:, 1] ** 2
        if np.any(r2 > legs.reach**2):
            f = int(np.argmax(r2))
            raise InvalidParameter(f"standing motion: the {side} foot is {math.sqrt(r2[f]):.2f} m from its hip at "
                                   f"frame {f}, beyond the leg's reach {legs.reach:.2f} m")
        limits.append(d[:, 2] + np.sqrt(legs.reach**2 - r2))
    z = _smooth_min(np.array(limits))
    Q[:, ri[2]] = z
    T_pel[:, 2, 3] += z
    q_leg = legs.rest
    for f in range(n):
        q_leg, _ = legs.solve(T_pel[f], {s_: pivots[s_][f] for s_ in pivots}, {"left": V[f, 8], "right": V[f, 11]},
                              {s_: pitch[s_][f] for s_ in pitch}, q_leg)
        Q[f, legs.cols] = q_leg
    return Q, np.array([scale])


def _seated(keys: Sequence[Seat], skeleton: Skeleton, fps: float) -> np.ndarray:
    """Q (T, nq) of the root and keyed joints of seated keyframes (others at rest)."""
    names = sorted({n for k in keys for n in k.joints})
    vals = [np.array([*k.xyz, *(D(a) for a in k.ypr), *(D(k.joints.get(n, 0.0)) for n in names)]) for k in keys]
    V, _, _, _ = _timeline([(k.move, k.hold) for k in keys], 6 + len(names), vals, fps, np.zeros(6 + len(names)))
    Q = np.repeat(skeleton.rest()[None], len(V), axis=0)
    for j, name in enumerate(ROOT_JOINTS):
        Q[:, skeleton.joint_index(name)] = V[:, j]
    for j, name in enumerate(names):
        Q[:, skeleton.joint_index(name)] += V[:, 6 + j]
    return Q


def _fit(Q: np.ndarray, n: int) -> np.ndarray:
    """Q cut or repeated to n frames (root motions start and end at their neutral pose)."""
    reps = [Q]
    while sum(len(r) for r in reps) < n:
        reps.append(Q)
    return np.concatenate(reps)[:n]


def root_motion(name: str, skeleton: Skeleton, seconds: float | None, fps: float, *, seed: int = 0,
                idle: float = 1.0) -> np.ndarray:
    """Joint trajectory (T, nq) of a root motion (see the module docstring), T = round(seconds * fps)
    (None: the motion's own length), every row within the joint limits."""
    from .motions import EXERCISES, HANG, LAP, _idle, make_motion

    base, arms = split_motion(name)
    if not is_root_motion(name):
        raise InvalidParameter(f"unknown root motion {name!r}; valid: {', '.join(root_motion_names())}")
    if arms is not None and arms not in EXERCISES and arms != "routine":
        raise InvalidParameter(f"motion {name!r}: {arms!r} is not an arm exercise; exercises: "
                               f"{', '.join(EXERCISES)}, routine")
    if skeleton.root != "free":
        raise InvalidParameter(f"motion {name!r} moves the root: the skeleton needs root='free' "
                               f"(Skeleton.from_urdf(..., root='free'))")
    rng = np.random.default_rng([seed, 5])
    stand = posture(name) == "standing"
    pose = HANG if stand else LAP
    if base == "standing_routine":
        parts = [(ROOT_MOTIONS[m][2](), arms or ex) for m, ex in STANDING_ROUTINE]
    else:
        parts = [(ROOT_MOTIONS[base][2](), arms)]
    keys = [k for ks, _ in parts for k in ks]
    Q = _standing(keys, skeleton, fps, rng, idle)[0] if stand else _seated(keys, skeleton, fps)
    n = len(Q) if seconds is None else max(1, int(round(seconds * fps)))
    Q = _fit(Q, n)
    # arms: each part's exercise over its stretch of frames (then arms at the base pose), idle sway on top
    if len(parts) == 1:
        A = make_motion(arms or "rest", skeleton, n / fps, fps, seed=seed, idle=0.0, base_pose=pose)
    else:
        ends = np.round(np.cumsum([sum(k.move + k.hold for k in ks) for ks, _ in parts]) * fps).astype(int)
        chunks = []
        for (_, ex), a, b in zip(parts, np.r_[0, ends[:-1]], ends, strict=True):
            m = make_motion(ex or "rest", skeleton, None if ex else max(b - a, 1) / fps, fps, seed=seed, idle=0.0,
                            base_pose=pose)[: b - a]
            chunks += [m, np.repeat(m[-1:], b - a - len(m), axis=0)]
        A = _fit(np.concatenate(chunks), n)
    rest = skeleton.rest()
    dA = A - rest + _idle(skeleton, n, fps, rng, idle)
    fixed = list(skeleton.root_joints) + ([skeleton.joint_index(j) for j in LEG_JOINTS] if stand else [])
    dA[:, fixed] = 0.0
    return np.clip(Q + dA, skeleton.lower, skeleton.upper)
