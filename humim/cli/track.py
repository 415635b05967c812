"""``humim track CLIP --tracker T --particles N --out DIR [--overlay] [--view] [--keyframes JSON]``."""

from __future__ import annotations

import argparse
from dataclasses import replace

from ..pipeline import read_keyframes, track_clip
from ..trackers import TRACKERS, InitRefinement, TrackerSettings


def settings_from_args(args: argparse.Namespace) -> TrackerSettings:
    """TrackerSettings from the common tracking options."""
    s = TrackerSettings(n_particles=args.particles, seed=args.seed)
    if args.depth_weight is not None:
        s = replace(s, depth_weight=args.depth_weight)
    if args.estimate is not None:
        s = replace(s, estimate=args.estimate)
    if args.jump_from_rest is not None:
        s = replace(s, jump_from_rest=args.jump_from_rest)
    if args.no_refine_init:
        s = replace(s, init_refinement=InitRefinement(iterations=0))
    return s


def add_tracking_options(p: argparse.ArgumentParser, *, particles: int = 25) -> None:
    """Options shared by ``track`` and ``demo``."""
    p.add_argument("--tracker", choices=sorted(TRACKERS), default="end-effector",
                   help="state space of the particle filter (default: end-effector)")
    p.add_argument("--particles", type=int, default=particles, help=f"number of particles (default {particles})")
    p.add_argument("--seed", type=int, default=0, help="random seed (same seed, same result)")
    p.add_argument("--depth-weight", type=float, default=None,
                   help="IK goal weight along the camera axis (end-effector tracker; default 1 = isotropic)")
    p.add_argument("--estimate", choices=("mean", "map"), default=None, help="pose estimate per frame")
    p.add_argument("--jump-from-rest", type=float, default=None, metavar="F",
                   help="end-effector tracker: fraction of hand jumps that re-lift the arm from the rest pose "
                        f"(default {TrackerSettings().jump_from_rest}; 0 for motions that do not return to rest)")
    p.add_argument("--no-refine-init", action="store_true",
                   help="start exactly at init.json's pose (default: refined on the first frame's silhouette)")
    p.add_argument("--overlay", action="store_true", help="also write overlay.mp4 with the estimated skeleton")
    p.add_argument("--view", action="store_true", help="show tracking live in the browser viewer (meshcat)")
    p.add_argument("--max-frames", type=int, default=None, help="track only the first N frames")


def _run(args: argparse.Namespace) -> int:
    from ..io import load_clip

    clip = load_clip(args.clip, scene=args.camera, init=args.init)
    keys = read_keyframes(args.keyframes, clip.skeleton()) if args.keyframes else None
    summary = track_clip(clip, args.out, tracker=args.tracker, settings=settings_from_args(args),
                         overlay=args.overlay, view=args.view, max_frames=args.max_frames, keyframes=keys)
    print(f"tracked {summary.frames_done}/{summary.frames_total} frames with {summary.tracker} "
          f"({args.particles} particles) at {summary.frames_per_second:.1f} frames/s -> {args.out}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``track`` subcommand."""
    p = sub.add_parser("track", help="track a clip (folder, or a video with --camera and --init)")
    p.add_argument("clip", help="clip folder (DESIGN.md contract) or a video file")
    p.add_argument("--out", required=True,
                   help="result folder (poses.csv, summary.json, overlay.mp4). A result already in it stays until this "
                        "run has finished, then is replaced; if this run stops early, a complete earlier result "
                        "stays and this run's frames go to OUT.incomplete. A second run into OUT while one runs "
                        "is refused (docs/results.md)")
    p.add_argument("--camera", default=None, help="scene.json for a plain video file")
    p.add_argument("--init", default=None, help="init.json for a plain video file")
    p.add_argument("--keyframes", default=None, metavar="JSON",
                   help='known poses, {"frames": {"<frame>": {"joints": {...}}}} (entries as init.json): '
                        "the tracker restarts from each")
    add_tracking_options(p)
    p.set_defaults(func=_run)
