"""``humim ik``: solve position goals for a URDF and print the joint angles and per-goal errors."""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from ..exceptions import InvalidParameter
from ..ik import IKOptions, PositionGoal, PostureGoal, solve_ik
from ..skeleton import Skeleton


def _parse_goal(text: str) -> tuple[str, list[float]]:
    """``frame=x,y,z`` (metres, world frame) -> (frame, [x, y, z])."""
    if "=" not in text:
        raise InvalidParameter(f"--goal {text!r}: expected FRAME=X,Y,Z (metres)")
    frame, xyz = text.split("=", 1)
    try:
        values = [float(v) for v in xyz.split(",")]
    except ValueError:
        raise InvalidParameter(f"--goal {text!r}: X,Y,Z must be numbers") from None
    if len(values) != 3:
        raise InvalidParameter(f"--goal {text!r}: expected 3 coordinates, got {len(values)}")
    return frame.strip(), values


def _parse_pairs(text: str, what: str) -> dict[str, str]:
    out = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        if "=" not in item:
            raise InvalidParameter(f"{what}: expected NAME=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def _run(args: argparse.Namespace) -> int:
    ee = _parse_pairs(args.end_effectors, "--end-effectors") or None
    locked = [s.strip() for s in args.lock.split(",") if s.strip()]
    if args.urdf:
        sk = Skeleton.from_urdf(args.urdf, end_effectors=ee, locked_joints=locked)
    else:
        sk = Skeleton.default()
    if args.show:
        given = {k: float(v) for k, v in _parse_pairs(args.q0, "--q0").items()}
        q = sk.q_from_dict(given) if given else sk.rest()
        names = list(dict.fromkeys([*sk.end_effector_frames(), *sk.keypoints.values()]))
        print(f"frames at the {'given' if args.q0 else 'rest'} pose (world metres; up = {sk.up.tolist()}):")
        for name, p in zip(names, sk.frame_positions(q, names), strict=True):
            roles = [r for r, f in sk.end_effectors.items() if f == name]
            print(f"  {name:<28} {p[0]:+.4f} {p[1]:+.4f} {p[2]:+.4f}" + (f"   ({', '.join(roles)})" if roles else ""))
        if not args.goal:
            return 0
    if not args.goal:
        raise InvalidParameter(
            "give at least one --goal FRAME=X,Y,Z (frames: "
            f"{', '.join(sk.end_effector_frames()) or ', '.join(sk.frame_names[:20])})"
        )
    roles = sk.end_effectors
    goals: list = []
    for g in args.goal:
        frame, xyz = _parse_goal(g)
        goals.append(PositionGoal(roles.get(frame, frame), np.array(xyz)))
    q0 = None
    if args.q0:
        q0 = sk.q_from_dict({k: float(v) for k, v in _parse_pairs(args.q0, "--q0").items()})
    if args.posture > 0:
        goals.append(PostureGoal(sk.rest() if q0 is None else q0, weight=args.posture))
    opts = IKOptions(method=args.method, tol=args.tol, restarts=args.restarts, seed=args.seed)
    r = solve_ik(sk, goals, q0, options=opts)
    if args.json:
        out = {
            "status": r.status,
            "success": r.success,
            "iterations": r.iterations,
            "time_s": r.time,
            "q": sk.q_to_dict(r.q),
            "errors": [
                {"goal": getattr(g, "frame", "posture"), "kind": k, "error": e}
                for g, k, e in zip(goals, r.kinds, r.errors, strict=True)
            ],
        }
        json.dump(out, sys.stdout, indent=2)
        print()
    else:
        print(f"status {r.status}, {r.iterations} iterations, {r.starts} start(s), {1e3 * r.time:.2f} ms")
        for name, v in sk.q_to_dict(r.q).items():
            print(f"  {name:<32} {v:+.6f} rad ({math.degrees(v):+8.2f} deg)")
        for g, k, e in zip(goals, r.kinds, r.errors, strict=True):
            unit = "mm" if k in ("position", "line") else "rad RMS"
            val = 1e3 * e if unit == "mm" else e
            print(f"  goal {getattr(g, 'frame', 'posture'):<27} {k:<9} error {val:.4f} {unit}")
    return 0 if r.success else 3


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``ik`` subcommand."""
    p = sub.add_parser(
        "ik",
        help="solve position goals with the IK solver and print q and the errors",
        description="Solve IK for frame position goals (world metres) and print q and errors. "
        "Exit code 0 on success, 3 when a goal is not met.",
    )
    p.add_argument("--urdf", help="URDF file (default: humim's upper body)")
    p.add_argument(
        "--end-effectors", default="", help="role=frame,... for --urdf (e.g. head=skull,left_hand=lh)"
    )
    p.add_argument("--lock", default="", help="joints to lock, comma separated (e.g. the legs)")
    p.add_argument(
        "--goal",
        action="append",
        default=[],
        metavar="FRAME=X,Y,Z",
        help="position goal of a frame or role in world metres (repeatable)",
    )
    p.add_argument("--q0", default="", help="start pose as joint=angle,... (default: rest pose)")
    p.add_argument(
        "--posture", type=float, default=0.0, help="posture pull toward q0/rest [1/rad^2] (default 0)"
    )
    p.add_argument("--method", choices=("lm", "gradient"), default="lm")
    p.add_argument("--tol", type=float, default=1e-3, help="position tolerance [m] (default 1e-3)")
    p.add_argument("--restarts", type=int, default=8)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--show", action="store_true",
                   help="print where the end-effector and keypoint frames are (rest pose, or --q0) before solving: "
                        "goals are world positions near them")
    p.set_defaults(func=_run)
