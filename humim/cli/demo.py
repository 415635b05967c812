"""``humim demo`` (temporary): an IK demonstration on the default body.

Solves a sequence of head and hand goals (a smooth synthetic motion: FK of joint trajectories),
warm-starting each solve from the previous one with a small posture pull, as the end-effector
tracker will, and prints per-step errors and timings. The tracker demo will replace it; the IK
demo stays available as :func:`run_ik_demo`.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from ..ik import IKOptions, IKSolver, PositionGoal, PostureGoal
from ..skeleton import Skeleton


def run_ik_demo(steps: int = 60, seed: int = 0, *, verbose: bool = True) -> dict[str, float]:
    """Track head/hand goals along a smooth random motion; returns summary numbers.

    Returns a dict with ``success_rate``, ``max_error_mm``, ``median_ms`` (per solve), ``cold_ms``
    (a cold solve from the rest pose) and ``steps``.
    """
    sk = Skeleton.default()
    rng = np.random.default_rng(seed)
    frames = sk.require_end_effectors()
    keys = sk.random(rng, 4)
    keys[0] = sk.rest()
    # smooth motion through the key poses (cosine blends), all within limits
    s = np.linspace(0, len(keys) - 1, steps)
    Q = np.empty((steps, sk.nq))
    for i, si in enumerate(s):
        k = min(int(si), len(keys) - 2)
        w = 0.5 - 0.5 * math.cos(math.pi * (si - k))
        Q[i] = (1 - w) * keys[k] + w * keys[k + 1]
    solver = IKSolver(sk, options=IKOptions(restarts=2, time_budget=0.01, seed=seed))
    t = time.perf_counter()
    cold = solver.solve(
        [PositionGoal(f, p) for f, p in zip(frames, sk.frame_positions(Q[-1], frames), strict=True)]
    )
    cold_ms = 1e3 * (time.perf_counter() - t)
    q = sk.rest()
    times, errs, ok = [], [], 0
    if verbose:
        print(f"humim IK demo: {sk!r}, {steps} steps, goals {frames} + posture pull (warm starts)")
        print(
            f"{'step':>4} {'status':<12} {'iters':>5} {'time ms':>8} "
            + " ".join(f"{f + ' mm':>14}" for f in frames)
        )
    for i in range(steps):
        targets = sk.frame_positions(Q[i], frames)
        goals = [PositionGoal(f, targets[k]) for k, f in enumerate(frames)] + [PostureGoal(q, weight=1e-4)]
        t = time.perf_counter()
        r = solver.solve(goals, q)
        dt = time.perf_counter() - t
        q = np.array(r.q)
        times.append(dt)
        errs.append(max(r.errors[:3]))
        ok += r.success
        if verbose and (i % max(1, steps // 20) == 0 or not r.success):
            print(
                f"{i:>4} {r.status:<12} {r.iterations:>5} {1e3 * dt:>8.3f} "
                + " ".join(f"{1e3 * e:>14.4f}" for e in r.errors[:3])
            )
    out = {
        "steps": float(steps),
        "success_rate": ok / steps,
        "max_error_mm": 1e3 * max(errs),
        "median_ms": 1e3 * float(np.median(times)),
        "cold_ms": cold_ms,
    }
    if verbose:
        print(
            f"success {100 * out['success_rate']:.1f}%, max error {out['max_error_mm']:.3f} mm, "
            f"median {out['median_ms']:.3f} ms per warm solve; cold solve from rest {cold_ms:.2f} ms "
            f"({cold.status}, {cold.iterations} iterations, {cold.starts} start(s))"
        )
    return out


def _run(args: argparse.Namespace) -> int:
    out = run_ik_demo(steps=args.steps, seed=args.seed)
    if out["success_rate"] < 1.0:
        print("some goals were not reached", file=sys.stderr)
        return 1
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add the (temporary) ``demo`` subcommand."""
    p = sub.add_parser("demo", help="IK demonstration on the default body (temporary)")
    p.add_argument("--steps", type=int, default=60)
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=_run)
