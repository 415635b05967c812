"""``humim demo``: the main job (synthetic clip -> tracking -> evaluation), or ``--ik``: the IK demo.

:func:`run_tracking_demo` renders a short default clip, tracks it with the end-effector tracker,
evaluates it against the ground truth and prints a table and where the outputs are.
:func:`run_ik_demo` solves a sequence of head and hand goals (FK of smooth joint trajectories),
warm-starting each solve from the previous one with a small posture pull, and prints errors and
timings.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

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


def run_tracking_demo(out: Path, *, seconds: float = 10.0, particles: int = 25, seed: int = 0,
                      width: int = 640, height: int = 480, motion: str = "routine", overlay: bool = True,
                      report: bool = True) -> dict:
    """Make a default synthetic clip, track it (end-effector tracker), evaluate it; print a table.

    Returns the metrics dict. Outputs: ``out/clip`` (the clip) and ``out/result`` (poses.csv,
    summary.json, metrics.json, overlay.mp4, report.html when matplotlib is installed).
    """
    from ..metrics import evaluate, format_table
    from ..pipeline import track_clip
    from ..synth import SynthSettings, make_clip
    from ..trackers import TrackerSettings

    out = Path(out)
    clip_dir, result = out / "clip", out / "result"
    print(f"humim demo: rendering a {seconds:g} s synthetic clip ({motion}, {width}x{height}) -> {clip_dir}",
          file=sys.stderr)
    make_clip(clip_dir, SynthSettings(seconds=seconds, width=width, height=height, motion=motion, seed=seed))
    print(f"humim demo: tracking with the end-effector tracker, {particles} particles", file=sys.stderr)
    summary = track_clip(clip_dir, result, tracker="end-effector",
                         settings=TrackerSettings(n_particles=particles, seed=seed), overlay=overlay)
    metrics = evaluate(result, clip_dir)
    from ..export import write_json

    write_json(result / "metrics.json", metrics.to_dict())
    print(format_table(metrics))
    outputs = [result / "poses.csv", result / "summary.json", result / "metrics.json"]
    if overlay:
        outputs.append(result / "overlay.mp4")
    if report:
        try:
            from ..report import write_report

            outputs.append(write_report(result, clip_dir))
        except ImportError as e:  # matplotlib is the optional 'report' extra
            print(f"humim demo: no report.html ({e})", file=sys.stderr)
    print(f"\ntracked {summary.frames_done} frames at {summary.frames_per_second:.1f} frames/s "
          f"({1e3 * summary.seconds_per_frame:.1f} ms per frame, whole pipeline)")
    print("outputs:")
    for p in outputs:
        print(f"  {p}")
    print(f"  clip: {clip_dir}  (view: humim view {result} {clip_dir})")
    return metrics.to_dict()


def _run(args: argparse.Namespace) -> int:
    if args.ik:
        out = run_ik_demo(steps=args.steps, seed=args.seed)
        if out["success_rate"] < 1.0:
            print("some goals were not reached", file=sys.stderr)
            return 1
        return 0
    run_tracking_demo(Path(args.out), seconds=args.seconds, particles=args.particles, seed=args.seed,
                      report=not args.no_report)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``demo`` subcommand."""
    p = sub.add_parser("demo", help="the main job: make a synthetic clip, track it, evaluate, report")
    p.add_argument("--out", default="humim-demo", help="output folder (default ./humim-demo)")
    p.add_argument("--seconds", type=float, default=10.0, help="clip length [s] (default 10)")
    p.add_argument("--particles", type=int, default=25, help="end-effector particles (default 25)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-report", action="store_true", help="skip report.html")
    p.add_argument("--ik", action="store_true", help="run the IK demonstration instead")
    p.add_argument("--steps", type=int, default=60, help="IK demonstration: number of goal sets")
    p.set_defaults(func=_run)
