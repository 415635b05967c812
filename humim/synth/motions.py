"""Joint trajectories for synthetic clips: seated physiotherapy exercises and CSV replay.

Exercises are keyframe sequences on the default model's joint names, joined by minimum-jerk
segments ``q(τ) = a + (b - a)(10τ³ - 15τ⁴ + 6τ⁵)`` (zero velocity and acceleration at every
keyframe), with speeds typical of slow seated exercises (40-90 °/s) and a small idle sway
(breathing, head) on top. Every frame is clamped into the joint limits.

Other URDFs: keyframe joints are matched **by name**; when fewer than three of an exercise's
joints exist in the model, the motion falls back to smooth random in-limit trajectories around
the rest pose (minimum-jerk segments between random targets within ±35 % of each joint's range).
"""

from __future__ import annotations

import csv
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..exceptions import ClipError, InvalidJoint, InvalidParameter
from ..skeleton import Skeleton

D = math.radians


@dataclass(frozen=True)
class Key:
    """One keyframe: reach ``pose`` in ``move`` seconds, then hold it ``hold`` seconds.

    ``pose`` maps joint names to absolute angles [rad]; joints not named return to the rest pose.
    """

    pose: Mapping[str, float] = field(default_factory=dict)
    move: float = 1.0
    hold: float = 0.0


def _both(**deg: float) -> dict[str, float]:
    """Same angle [deg] for the left_ and right_ joint of each name."""
    out = {}
    for k, v in deg.items():
        out[f"left_{k}"] = D(v)
        out[f"right_{k}"] = D(v)
    return out


def _side(side: str, **deg: float) -> dict[str, float]:
    return {f"{side}_{k}": D(v) for k, v in deg.items()}


def _merge(*dicts: Mapping[str, float], **deg: float) -> dict[str, float]:
    out: dict[str, float] = {}
    for d in dicts:
        out.update(d)
    out.update({k: D(v) for k, v in deg.items()})
    return out


REST: dict[str, float] = {}
#: arms hanging loosely with bent elbows, hands on the thighs
LAP = _both(shoulder_flexion=12, shoulder_abduction=10, shoulder_rotation=12, elbow_flexion=72)
#: standing: arms hanging at the sides, elbows slightly bent (the exercises' start and end pose when standing)
HANG = _both(shoulder_flexion=4, shoulder_abduction=9, shoulder_rotation=5, elbow_flexion=14)


def _shoulder_abduction(reps: int = 2, sides: tuple[str, ...] = ()) -> list[Key]:
    up = _both(
        shoulder_abduction=95,
        shoulder_flexion=8,
        elbow_flexion=12,
        shoulder_rotation=-10,
        forearm_rotation=-30,
    )
    side = _both(shoulder_abduction=14, shoulder_flexion=5, elbow_flexion=12, shoulder_rotation=0)
    if reps == 1:
        return [Key(up, 1.8, 0.5), Key(LAP, 1.8, 0.4)]
    keys = [Key(side, 1.2, 0.3)]
    for _ in range(reps):
        keys += [Key(up, 1.7, 0.5), Key(side, 1.7, 0.4)]
    return keys + [Key(LAP, 1.2, 0.6)]


def _shoulder_flexion(reps: int = 2, sides: tuple[str, ...] = ()) -> list[Key]:
    up = _merge(
        _both(shoulder_flexion=150, shoulder_abduction=12, elbow_flexion=10, clavicle_elevation=12),
        lumbar_flexion=-5,
    )
    down = _both(shoulder_flexion=10, shoulder_abduction=12, elbow_flexion=12)
    if reps == 1:
        return [Key(up, 2.0, 0.4), Key(LAP, 2.0, 0.3)]
    keys = [Key(down, 1.2, 0.3)]
    for _ in range(reps):
        keys += [Key(up, 2.0, 0.5), Key(down, 2.0, 0.4)]
    return keys + [Key(LAP, 1.2, 0.6)]


def _elbow_flexion(reps: int = 3, sides: tuple[str, ...] = ()) -> list[Key]:
    down = _both(shoulder_flexion=8, shoulder_abduction=14, shoulder_rotation=5, elbow_flexion=15, forearm_rotation=-60)
    up = _both(
        shoulder_flexion=12,
        shoulder_abduction=14,
        shoulder_rotation=5,
        elbow_flexion=135,
        forearm_rotation=-60,
        wrist_flexion=10,
    )
    keys = [Key(down, 1.1, 0.1)]
    for _ in range(reps):
        keys += [Key(up, 1.2, 0.3), Key(down, 1.2, 0.3)]
    return keys + [Key(LAP, 1.2, 0.6)]


def _reach_forward(reps: int = 1, sides: tuple[str, ...] = ("right", "left", "both")) -> list[Key]:
    keys: list[Key] = []
    for side in [s for s in sides if s != "both"]:
        other = "left" if side == "right" else "right"
        reach = _merge(
            _side(
                side,
                shoulder_flexion=88,
                shoulder_abduction=6,
                elbow_flexion=6,
                clavicle_protraction=18,
                forearm_rotation=10,
            ),
            _side(other, shoulder_flexion=12, shoulder_abduction=10, shoulder_rotation=12, elbow_flexion=72),
            lumbar_flexion=18,
            lumbar_rotation=(-8 if side == "right" else 8),
        )
        keys += [Key(reach, 2.0, 0.8), Key(LAP, 1.8, 0.5)]
    both = _merge(
        _both(shoulder_flexion=85, shoulder_abduction=4, elbow_flexion=8, clavicle_protraction=15),
        lumbar_flexion=12,
    )
    if "both" in sides:
        keys += [Key(both, 2.0, 0.8), Key(LAP, 1.8, 0.6)]
    return keys


def _reach_across(reps: int = 1, sides: tuple[str, ...] = ("right", "left")) -> list[Key]:
    keys: list[Key] = []
    for side in sides:
        other = "left" if side == "right" else "right"
        sgn = 1 if side == "right" else -1  # trunk turns toward the reaching side's opposite
        lift = _merge(
            _side(side, shoulder_flexion=60, shoulder_abduction=10, shoulder_rotation=10, elbow_flexion=45),
            _side(
                other,
                **{
                    "shoulder_flexion": 12,
                    "shoulder_abduction": 10,
                    "shoulder_rotation": 12,
                    "elbow_flexion": 72,
                },
            ),
        )
        across = _merge(
            _side(
                side,
                shoulder_flexion=72,
                shoulder_abduction=-24,
                shoulder_rotation=35,
                elbow_flexion=45,
                clavicle_protraction=15,
            ),
            _side(
                other,
                **{
                    "shoulder_flexion": 12,
                    "shoulder_abduction": 10,
                    "shoulder_rotation": 12,
                    "elbow_flexion": 72,
                },
            ),
            lumbar_rotation=10 * sgn,
        )
        keys += [Key(lift, 1.2, 0.0), Key(across, 1.3, 0.8), Key(lift, 1.3, 0.0), Key(LAP, 1.2, 0.5)]
    return keys


def _hand_to_head(reps: int = 1, sides: tuple[str, ...] = ("right", "left")) -> list[Key]:
    keys: list[Key] = []
    for side in sides:
        other = "left" if side == "right" else "right"
        base_other = _side(other, shoulder_flexion=12, shoulder_abduction=10, shoulder_rotation=12, elbow_flexion=72)
        raise_ = _merge(
            _side(side, shoulder_flexion=55, shoulder_abduction=85, shoulder_rotation=-25, elbow_flexion=100),
            base_other,
        )
        # hand beside the ear (solved offline: hand 13 cm lateral of the head centre, no penetration)
        touch = _merge(
            _side(side, shoulder_flexion=52, shoulder_abduction=140, shoulder_rotation=-31, elbow_flexion=128),
            base_other,
        )
        keys += [Key(raise_, 1.4, 0.0), Key(touch, 1.0, 1.0), Key(raise_, 1.0, 0.0), Key(LAP, 1.4, 0.5)]
    return keys


def _waving(reps: int = 4, sides: tuple[str, ...] = ()) -> list[Key]:
    side = "right"
    base_other = _side("left", shoulder_flexion=12, shoulder_abduction=10, shoulder_rotation=12, elbow_flexion=72)

    def arm(rot: float) -> dict[str, float]:
        return _merge(
            _side(
                side,
                shoulder_flexion=25,
                shoulder_abduction=85,
                shoulder_rotation=-75 + rot,
                elbow_flexion=95,
                forearm_rotation=-20,
            ),
            base_other,
        )

    keys = [Key(arm(0), 1.6, 0.2)]
    for _ in range(reps):
        keys += [Key(arm(22), 0.35), Key(arm(-18), 0.35)]
    return keys + [Key(arm(0), 0.35, 0.2), Key(LAP, 1.6, 0.6)]


def _head_turns(reps: int = 2, sides: tuple[str, ...] = ()) -> list[Key]:
    if reps == 1:
        return [
            Key({"neck_rotation": D(50)}, 1.3, 0.4),
            Key({"neck_rotation": D(-50)}, 2.0, 0.4),
            Key({}, 1.2, 0.3),
        ]
    return [
        Key({"neck_rotation": D(55)}, 1.5, 0.6),
        Key({"neck_rotation": D(-55)}, 2.4, 0.6),
        Key({}, 1.4, 0.3),
        Key({"neck_flexion": D(30)}, 1.2, 0.4),
        Key({"neck_flexion": D(-25)}, 1.6, 0.4),
        Key({"neck_lateral": D(25)}, 1.2, 0.3),
        Key({"neck_lateral": D(-25)}, 1.8, 0.3),
        Key({}, 1.2, 0.6),
    ]


def _trunk(reps: int = 1, sides: tuple[str, ...] = ()) -> list[Key]:
    return [
        Key({"lumbar_rotation": D(30)}, 1.6, 0.4),
        Key({"lumbar_rotation": D(-30)}, 2.4, 0.4),
        Key({}, 1.4, 0.3),
        Key({"lumbar_lateral": D(15)}, 1.3, 0.3),
        Key({"lumbar_lateral": D(-15)}, 1.8, 0.3),
        Key({}, 1.3, 0.5),
    ]


#: name -> (description, keyframes); the routine strings exercises together with rests.
EXERCISES: dict[str, tuple[str, callable]] = {  # type: ignore[valid-type]
    "shoulder_abduction": ("both arms raised sideways to 95 deg and lowered, twice", _shoulder_abduction),
    "shoulder_flexion": ("both arms raised forward and up to 150 deg, twice", _shoulder_flexion),
    "elbow_flexion": ("biceps curls, elbows 15-135 deg, three times", _elbow_flexion),
    "reach_forward": ("reaching toward the camera with each arm, then both, leaning forward", _reach_forward),
    "reach_across": ("reaching across the body in front of the chest, each arm", _reach_across),
    "hand_to_head": ("a hand to the side of the head, each arm", _hand_to_head),
    "waving": ("waving with the right hand", _waving),
    "head_turns": ("head rotation, flexion/extension and lateral flexion", _head_turns),
    "trunk": ("trunk rotation and lateral flexion", _trunk),
}

#: The routine: (exercise, reps, sides) in order, about 45 s with the rests between them.
ROUTINE: tuple[tuple[str, int, tuple[str, ...]], ...] = (
    ("shoulder_abduction", 1, ()),
    ("elbow_flexion", 1, ()),
    ("reach_forward", 1, ("right",)),
    ("head_turns", 1, ()),
    ("reach_across", 1, ("right",)),
    ("shoulder_flexion", 1, ()),
    ("hand_to_head", 1, ("left",)),
    ("waving", 3, ()),
)


def motion_names() -> list[str]:
    """Names accepted by :func:`make_motion` besides a CSV path: exercises, routine, rest, random."""
    return ["routine", *EXERCISES, "rest", "random"]


def describe_motions() -> dict[str, str]:
    """name -> one-line description."""
    out = {"routine": "all exercises in turn with short rests (about 45 s)"}
    out.update({k: v[0] for k, v in EXERCISES.items()})
    out["rest"] = "sitting still with a slight idle sway"
    out["random"] = "smooth random in-limit motion around the rest pose"
    return out


# ---------------------------------------------------------------------------------------------- building
def min_jerk(tau: np.ndarray) -> np.ndarray:
    """Minimum-jerk profile 10τ³ - 15τ⁴ + 6τ⁵ on τ in [0, 1]."""
    t = np.clip(tau, 0.0, 1.0)
    return t * t * t * (10 - 15 * t + 6 * t * t)


def keys_to_trajectory(keys: Sequence[tuple[np.ndarray, float, float]], q_start: np.ndarray, fps: float) -> np.ndarray:
    """Frames (T, nq) from (q_target, move_s, hold_s) keyframes starting at ``q_start``."""
    times = [0.0]
    poses = [np.asarray(q_start, float)]
    for q, move, hold in keys:
        times.append(times[-1] + max(move, 1e-3))
        poses.append(np.asarray(q, float))
        if hold > 0:
            times.append(times[-1] + hold)
            poses.append(np.asarray(q, float))
    total = times[-1]
    n = max(1, int(math.floor(total * fps + 1e-9)))
    t = np.arange(n) / fps
    return _sample_keys(np.array(times), np.array(poses), t)


def _sample_keys(times: np.ndarray, poses: np.ndarray, t: np.ndarray) -> np.ndarray:
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    t0, t1 = times[k], times[k + 1]
    tau = (t - t0) / np.maximum(t1 - t0, 1e-9)
    s = min_jerk(tau)[:, None]
    return poses[k] + (poses[k + 1] - poses[k]) * s


def _key_q(skeleton: Skeleton, pose: Mapping[str, float], rest: np.ndarray) -> np.ndarray:
    q = rest.copy()
    for name, v in pose.items():
        if name in skeleton.joint_names:
            q[skeleton.joint_index(name)] = v
    return skeleton.clamp(q)


def _exercise_keys(
    name: str, skeleton: Skeleton, rest: np.ndarray, base: Mapping[str, float] = LAP, **kw: object
) -> tuple[list[tuple[np.ndarray, float, float]], int]:
    """Keyframes of an exercise as joint vectors; its lap poses replaced by ``base``."""
    keys = EXERCISES[name][1](**kw)
    names = {n for k in keys for n in k.pose}
    matched = len(names & set(skeleton.joint_names))
    return [(_key_q(skeleton, base if k.pose is LAP else k.pose, rest), k.move, k.hold) for k in keys], matched


def _idle(skeleton: Skeleton, n: int, fps: float, rng: np.random.Generator, amplitude: float) -> np.ndarray:
    """Small smooth sway (T, nq): trunk and neck a few tenths of a degree to ~1.5 deg, breathing."""
    out = np.zeros((n, skeleton.nq))
    if amplitude <= 0 or n == 0:
        return out
    t = np.arange(n) / fps
    gains = {
        "lumbar_flexion": 1.0,
        "lumbar_lateral": 0.6,
        "lumbar_rotation": 0.6,
        "neck_flexion": 1.2,
        "neck_lateral": 0.8,
        "neck_rotation": 1.5,
        "left_clavicle_elevation": 0.5,
        "right_clavicle_elevation": 0.5,
    }
    for name, g in gains.items():
        if name not in skeleton.joint_names:
            continue
        j = skeleton.joint_index(name)
        f = rng.uniform(0.05, 0.25, size=3)
        ph = rng.uniform(0, 2 * math.pi, size=3)
        w = rng.uniform(0.3, 1.0, size=3)
        out[:, j] = D(amplitude) * g * (w[:, None] * np.sin(2 * math.pi * f[:, None] * t + ph[:, None])).sum(0) / 2
    # breathing: clavicles rise at ~0.25 Hz
    for name in ("left_clavicle_elevation", "right_clavicle_elevation"):
        if name in skeleton.joint_names:
            out[:, skeleton.joint_index(name)] += D(1.2 * amplitude) * np.sin(2 * math.pi * 0.25 * t)
    return out


def random_motion(
    skeleton: Skeleton,
    seconds: float,
    fps: float,
    rng: np.random.Generator,
    *,
    spread: float = 0.35,
    segment: tuple[float, float] = (1.2, 2.8),
) -> np.ndarray:
    """Smooth random in-limit motion (T, nq): minimum-jerk moves between random targets around rest."""
    rest = skeleton.rest()
    lo = np.where(np.isfinite(skeleton.lower), skeleton.lower, -math.pi)
    hi = np.where(np.isfinite(skeleton.upper), skeleton.upper, math.pi)
    span = spread * (hi - lo)
    keys = []
    total = 0.0
    while total < seconds + 1.0:
        target = np.clip(rest + rng.uniform(-1, 1, skeleton.nq) * span, lo, hi)
        move = float(rng.uniform(*segment))
        hold = float(rng.uniform(0.0, 0.6))
        keys.append((target, move, hold))
        total += move + hold
    Q = keys_to_trajectory(keys, rest, fps)
    return _fit_length(Q, seconds, fps)


def _fit_length(Q: np.ndarray, seconds: float, fps: float) -> np.ndarray:
    n = max(1, int(round(seconds * fps)))
    if len(Q) >= n:
        return Q[:n]
    reps = [Q]
    while sum(len(r) for r in reps) < n:
        reps.append(Q)  # exercises start and end at the lap pose: repeating is smooth
    return np.concatenate(reps)[:n]


def make_motion(
    name_or_csv: str | Path,
    skeleton: Skeleton,
    seconds: float | None = 45.0,
    fps: float = 15.0,
    *,
    seed: int = 0,
    idle: float = 1.0,
    base_pose: Mapping[str, float] | None = None,
) -> np.ndarray:
    """Joint trajectory (T, nq) with T = round(seconds * fps), every row within the joint limits.

    Args:
        name_or_csv: a name from :func:`motion_names` or a CSV file (one column per joint name,
            optional ``time`` column in seconds; a ``frame`` column and ``<keypoint>_x/_y/_z``
            columns, as in poses.csv, are ignored). Joints without a column stay at rest.
        skeleton: the model (exercises map by joint name; see module docstring for other URDFs).
        seconds: clip length [s]; exercises repeat or are cut to fit (None: the motion's own length).
        fps: frame rate [1/s].
        seed: seeds the idle sway and random motions.
        idle: amplitude of the idle sway [deg] (0: none).
        base_pose: joint name -> angle [rad] where the exercises start, end and rest (default
            :data:`LAP`, hands on the thighs; :data:`HANG` for a standing person).

    Names of :mod:`humim.synth.root_motions` (standing motions, seated shifts, ``<motion>+<exercise>``)
    move the root: the skeleton needs ``root="free"`` (and legs for the standing ones).
    """
    if not (fps > 0 and math.isfinite(fps)):
        raise InvalidParameter(f"fps must be positive, got {fps}")
    if seconds is not None and not (seconds > 0 and math.isfinite(seconds)):
        raise InvalidParameter(f"seconds must be positive, got {seconds}")
    rng = np.random.default_rng([seed, 3])
    name = str(name_or_csv)
    if name.lower().endswith(".csv") or Path(name).is_file():
        Q = load_motion_csv(name, skeleton, fps)
        if seconds is not None:
            Q = _fit_length(Q, seconds, fps)
        return skeleton.clamp(Q)
    from .root_motions import is_root_motion, root_motion

    if is_root_motion(name):
        return root_motion(name, skeleton, seconds, fps, seed=seed, idle=idle)
    rest = skeleton.rest()
    base = LAP if base_pose is None else base_pose
    if name == "random":
        Q = random_motion(skeleton, seconds or 20.0, fps, rng)
        return skeleton.clamp(Q)
    if name == "rest":
        n = max(1, int(round((seconds or 10.0) * fps)))
        Q = np.repeat(_key_q(skeleton, base, rest)[None], n, axis=0)
    elif name == "routine" or name in EXERCISES:
        keys: list[tuple[np.ndarray, float, float]] = []
        matched = 0
        lap = _key_q(skeleton, base, rest)
        if name == "routine":
            for ex, reps, sides in ROUTINE:
                k, m = (
                    _exercise_keys(ex, skeleton, rest, base, reps=reps, sides=sides)
                    if sides
                    else _exercise_keys(ex, skeleton, rest, base, reps=reps)
                )
                keys += k
                keys.append((lap, 0.1, 0.3))  # a short rest between exercises
                matched = max(matched, m)
            if seconds is not None:
                # a routine of about the requested length is played at a slightly changed tempo
                natural = sum(m + h for _, m, h in keys)
                ratio = seconds / natural
                if 0.75 <= ratio <= 1.3:
                    keys = [(q, m * ratio, h * ratio) for q, m, h in keys]
        else:
            keys, matched = _exercise_keys(name, skeleton, rest, base)
        n_names = (
            len({n for ex in EXERCISES.values() for k in ex[1]() for n in k.pose})
            if name == "routine"
            else len({n for k in EXERCISES[name][1]() for n in k.pose})
        )
        if matched < min(3, n_names):
            warnings.warn(
                f"motion {name!r}: the model {skeleton.urdf_path} has fewer than 3 of the exercise's "
                "joints; using smooth random in-limit motion around rest instead",
                stacklevel=2,
            )
            return skeleton.clamp(random_motion(skeleton, seconds or 20.0, fps, rng))
        Q = keys_to_trajectory(keys, lap, fps)  # every exercise starts and ends at the lap pose
        if seconds is not None:
            Q = _fit_length(Q, seconds, fps)
    else:
        from .root_motions import root_motion_names

        raise InvalidParameter(f"unknown motion {name!r}; valid: {', '.join(motion_names())}, with a moving root "
                               f"{', '.join(root_motion_names())} (+<exercise>), or a .csv file")
    Q = Q + _idle(skeleton, len(Q), fps, rng, idle)
    return skeleton.clamp(Q)


def load_motion_csv(path: str | Path, skeleton: Skeleton, fps: float) -> np.ndarray:
    """Read a joint-trajectory CSV and resample it at ``fps`` (T, nq); see :func:`make_motion`."""
    path = Path(path)
    if not path.is_file():
        raise ClipError(f"motion file not found: {path}")
    try:
        with path.open(newline="") as f:
            rows = list(csv.reader(f))
    except OSError as e:
        raise ClipError(f"{path}: cannot read ({e})") from e
    rows = [r for r in rows if r and not r[0].lstrip().startswith("#")]
    if len(rows) < 2:
        raise ClipError(f"{path}: needs a header and at least one row")
    header = [h.strip() for h in rows[0]]
    cols: dict[str, int] = {}
    time_col = None
    for i, h in enumerate(header):
        if h in ("time", "t", "time_s"):
            time_col = i
        elif h == "frame":
            continue
        elif h in skeleton.joint_names:
            cols[h] = i
        elif h in skeleton.locked_joints or h[-2:] in ("_x", "_y", "_z"):
            continue
        else:
            raise ClipError(f"{path}: column {h!r}: {InvalidJoint(h, skeleton.joint_names)}")
    if not cols:
        raise ClipError(f"{path}: no column names a joint of {skeleton.urdf_path}")
    try:
        data = np.array([[float(r[i]) for i in range(len(header))] for r in rows[1:]], dtype=float)
    except (ValueError, IndexError) as e:
        raise ClipError(f"{path}: every row needs {len(header)} numbers ({e})") from e
    if not np.all(np.isfinite(data)):
        r, c = np.argwhere(~np.isfinite(data))[0]
        raise ClipError(f"{path}: row {r + 2} column {header[c]!r} is not finite")
    rest = skeleton.rest()
    Q = np.repeat(rest[None], len(data), axis=0)
    for name, i in cols.items():
        Q[:, skeleton.joint_index(name)] = data[:, i]
    if time_col is not None:
        t = data[:, time_col]
        if np.any(np.diff(t) <= 0):
            raise ClipError(f"{path}: column {header[time_col]!r} must increase strictly")
        n = max(1, int(math.floor((t[-1] - t[0]) * fps + 1e-9)) + 1)
        tt = t[0] + np.arange(n) / fps
        Q = np.stack([np.interp(tt, t, Q[:, j]) for j in range(skeleton.nq)], axis=1)
    out = skeleton.clamp(Q)
    if np.abs(out - Q).max() > 1e-6:
        j = int(np.argmax(np.abs(out - Q).max(axis=0)))
        warnings.warn(
            f"{path}: values outside the joint limits were clamped (e.g. {skeleton.joint_names[j]})",
            stacklevel=2,
        )
    return out


# ---------------------------------------------------------------------------------------------- checks
def segment_distances(A1: np.ndarray, B1: np.ndarray, A2: np.ndarray, B2: np.ndarray) -> np.ndarray:
    """Distances between segments A1-B1 and A2-B2 (arrays (..., 3)) -> (...) [m] (Ericson, RTCD 5.1.9)."""
    d1, d2, r = B1 - A1, B2 - A2, A1 - A2
    a = np.einsum("...i,...i", d1, d1)
    e = np.einsum("...i,...i", d2, d2)
    f = np.einsum("...i,...i", d2, r)
    c = np.einsum("...i,...i", d1, r)
    b = np.einsum("...i,...i", d1, d2)
    eps = 1e-12
    denom = a * e - b * b
    s = np.where(denom > eps, np.clip((b * f - c * e) / np.maximum(denom, eps), 0, 1), 0.0)
    s = np.where(a > eps, s, 0.0)
    t = np.where(e > eps, (b * s + f) / np.maximum(e, eps), 0.0)
    # clamp t and recompute s
    s = np.where(t < 0, np.where(a > eps, np.clip(-c / np.maximum(a, eps), 0, 1), 0.0), s)
    s = np.where(t > 1, np.where(a > eps, np.clip((b - c) / np.maximum(a, eps), 0, 1), 0.0), s)
    t = np.clip(t, 0, 1)
    p1 = A1 + s[..., None] * d1
    p2 = A2 + t[..., None] * d2
    return np.linalg.norm(p1 - p2, axis=-1)


def self_penetration(skeleton: Skeleton, Q: np.ndarray, *, margin: float = 0.005) -> tuple[float, int, tuple[str, str]]:
    """Deepest interpenetration of limb capsules over frames Q: (depth [m], frame, (limb, limb)).

    Pairs that already touch at the rest pose (neighbours in the chain, e.g. upper arm and
    forearm) are not checked. ``depth`` <= 0 means no two checked capsules overlap by more than
    ``margin``.
    """
    A, B, r = skeleton.limb_segments_batch(np.atleast_2d(Q))
    A0, B0, _ = skeleton.limb_segments_batch(skeleton.rest()[None])
    L = len(r)
    ii, jj = np.triu_indices(L, 1)
    rest_d = segment_distances(A0[0, ii], B0[0, ii], A0[0, jj], B0[0, jj]) - (r[ii] + r[jj])
    keep = rest_d > 0.0
    ii, jj = ii[keep], jj[keep]
    if len(ii) == 0:
        return 0.0, 0, ("", "")
    d = segment_distances(A[:, ii], B[:, ii], A[:, jj], B[:, jj]) - (r[ii] + r[jj])[None]
    pen = -d - margin
    f, k = np.unravel_index(int(np.argmax(pen)), pen.shape)
    names = (skeleton.limbs[ii[k]].name, skeleton.limbs[jj[k]].name)
    return float(pen[f, k]), int(f), names
