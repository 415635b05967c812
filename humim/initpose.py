"""The pose at a known frame: init.json (or a keyframe entry) -> joint vector.

Depends on the skeleton and the IK only. ``joints`` (name -> rad) and/or ``end_effectors``
(role -> world xyz [m]); see docs/clip-format.md.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np

from .exceptions import ClipError, HumimError, HumimWarning
from .ik import PositionGoal, PostureGoal, solve_ik
from .io import read_json
from .skeleton import Skeleton

__all__ = ["initial_pose", "read_keyframes"]

#: an init.json end-effector this far from where the IK could put it is reported [m]
_UNREACHED_WARN = 0.02


def initial_pose(skeleton: Skeleton, init: dict[str, Any], source: str = "init.json") -> np.ndarray:
    """q at the first frame from init.json: ``joints`` (name -> rad) and/or ``end_effectors`` (role -> xyz).

    Joints not named take the rest pose. With end-effector positions, IK finds the pose nearest the
    joints (given ones, else rest) that reaches them. Values outside the joint limits are clamped and
    an end-effector the IK cannot reach within 2 cm is kept as near as it gets; both are reported
    as :class:`~humim.exceptions.HumimWarning` naming the joint or role (degrees given for radians
    show up this way).
    """
    if not isinstance(init, dict) or not (init.get("joints") or init.get("end_effectors")):
        raise ClipError(f"{source}: needs 'joints' {{name: angle}} and/or 'end_effectors' {{name: [x, y, z]}}")
    joints = init.get("joints") or {}
    if not isinstance(joints, dict):
        raise ClipError(f"{source}: 'joints' must be an object name -> angle")
    try:
        q = skeleton.q_from_dict(joints)
    except HumimError as e:
        raise ClipError(f"{source}: {e}") from e
    outside = [(n, q[i], skeleton.lower[i], skeleton.upper[i]) for i, n in enumerate(skeleton.joint_names)
               if not skeleton.lower[i] - 1e-9 <= q[i] <= skeleton.upper[i] + 1e-9]
    if outside:
        listed = ", ".join(f"{n} = {v:g} not in [{lo:.3g}, {hi:.3g}]" for n, v, lo, hi in outside[:6])
        more = f" and {len(outside) - 6} more" if len(outside) > 6 else ""
        hint = " (the values look like degrees; angles are radians)" if any(
            abs(v) > 2 * np.pi for _, v, _, _ in outside) else ""
        warnings.warn(f"{source}: joint value(s) outside the URDF limits, clamped: {listed}{more}{hint}",
                      HumimWarning, stacklevel=2)
    q = skeleton.clamp(q)
    ee = init.get("end_effectors") or {}
    if ee:
        if not isinstance(ee, dict):
            raise ClipError(f"{source}: 'end_effectors' must be an object role -> [x, y, z]")
        goals, roles = [], []
        for role, xyz in ee.items():
            frame = skeleton.end_effectors.get(role, role)
            try:
                skeleton.frame_id(frame)
                target = np.asarray(xyz, dtype=float).reshape(3)
            except (HumimError, ValueError, TypeError) as e:
                raise ClipError(f"{source}: end_effectors[{role!r}]: {e}") from e
            if not np.all(np.isfinite(target)):
                raise ClipError(f"{source}: end_effectors[{role!r}] is not finite: {xyz!r}")
            goals.append(PositionGoal(frame, target, 1.0))
            roles.append(role)
        goals.append(PostureGoal(q, 1e-4))  # the nearest such pose to the given joints (or rest)
        res = solve_ik(skeleton, goals, q)
        q = res.q
        far = [(r, e) for r, e in zip(roles, res.errors, strict=False) if e > _UNREACHED_WARN]
        if far:
            warnings.warn(f"{source}: end-effector(s) out of the skeleton's reach, started as near as it gets: "
                          + ", ".join(f"{r} {100 * e:.0f} cm off" for r, e in far)
                          + " (positions are world metres; check the camera and units)", HumimWarning, stacklevel=2)
    return skeleton.clamp(q)


def read_keyframes(path: str | Path, skeleton: Skeleton) -> dict[int, np.ndarray]:
    """Known poses from a keyframes file: ``{"frames": {"<frame index>": <as init.json>}}``.

    Each entry, like init.json, gives ``joints`` (name -> rad; joints not named take the rest pose)
    and/or ``end_effectors`` (role -> world xyz [m], solved by IK). Returns frame index -> q (nq,)
    for :func:`track_clip`'s ``keyframes``. Errors name the file and the entry.
    """
    path = Path(path)
    frames = read_json(path).get("frames")
    if not isinstance(frames, dict) or not frames:
        raise ClipError(f"{path}: needs 'frames': {{\"<frame index>\": {{\"joints\": {{...}}}}}}")
    out: dict[int, np.ndarray] = {}
    for key, entry in frames.items():
        if not (isinstance(key, str) and key.isdigit()):
            raise ClipError(f"{path}: frames key {key!r} is not a frame index (0, 1, 2, ...)")
        out[int(key)] = initial_pose(skeleton, entry, f"{path}: frames[{key!r}]")
    return out
