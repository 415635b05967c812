"""``humim track CLIP --tracker T --particles N --out DIR [--overlay] [--view] [--keyframes JSON]``."""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from typing import Any

from ..exceptions import ClipError
from ..initpose import init_from_degrees, read_keyframes
from ..pipeline import track_clip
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


def person_options(args: argparse.Namespace) -> dict[str, object]:
    """track_clip's person options (detections, root, body, height) from the command line."""
    from ..body import BodyShape

    body: object = None
    if args.body in ("model", "fit"):
        body = args.body
    elif args.body is not None:
        body = BodyShape.load(args.body)
    detections: object = None
    if args.no_detect:
        detections = False
    elif args.detections is not None:
        detections = args.detections
    return {"detections": detections, "root": args.root, "body": body, "height": args.height}


def _run(args: argparse.Namespace) -> int:
    from ..io import load_clip

    if _several_views(args):
        return _run_views(args)
    clip = load_clip(args.clip, scene=args.camera, init=args.init, hfov=args.hfov)
    if args.floor is not None:
        clip.floor = args.floor
    if args.package_path:
        clip.package_path = [*args.package_path, *clip.package_path]
    if args.degrees:
        clip = _init_in_radians(clip)
    summary = track_clip(clip, args.out, tracker=args.tracker, settings=settings_from_args(args),
                         overlay=args.overlay, view=args.view, max_frames=args.max_frames,
                         keyframes=_keyframes(args, clip), **person_options(args))
    print(f"tracked {summary.frames_done}/{summary.frames_total} frames with {summary.tracker} "
          f"({args.particles} particles) at {summary.frames_per_second:.1f} frames/s -> {args.out}")
    return 0


def _init_in_radians(clip: Any) -> Any:
    """The clip with init.json's joint angles read as degrees and converted (said on stderr)."""
    from ..skeleton import Skeleton

    path = clip.init_path or clip.folder / "init.json"
    if not clip.init.get("joints"):
        raise ClipError(f"--degrees: {path} gives no joint angles to convert")
    sk = Skeleton.from_urdf(clip.urdf, root="free", package_dirs=clip.package_path)  # every joint, none locked
    init = init_from_degrees(clip.init, sk, str(path))
    print(f"{path}: {len(init['joints'])} joint angle(s) read as degrees, converted to radians", file=sys.stderr)
    return replace(clip, init=init, _skeletons={})  # skeletons built anew: locked joints take the converted values


def _several_views(args: argparse.Namespace) -> bool:
    """Whether the clip is tracked with several views or depth (``track_views``): a multi-camera clip folder
    tracked without ``--camera`` picking one, ``--views``, ``--depth``, or a clip with depth/ images."""
    from pathlib import Path

    from ..io import find_depth, scene_cameras

    folder = Path(args.clip)
    many = folder.is_dir() and args.camera is None and bool(scene_cameras(folder / "scene.json"))
    depth = args.depth or (args.depth is None and folder.is_dir() and args.camera is None
                           and find_depth(folder) is not None)
    return many or bool(args.views) or bool(depth)


def _run_views(args: argparse.Namespace) -> int:
    from ..exceptions import InvalidParameter
    from ..io import load_views
    from ..pipeline import track_views

    for flag, value in (("--camera", args.camera), ("--hfov", args.hfov), ("--keyframes", args.keyframes)):
        if value:
            raise InvalidParameter(f"{flag} applies to one camera; with several views (or --depth) the clip's "
                                   "scene.json 'cameras' are used (pick one with --camera scene.json:NAME)")
    views = [v.strip() for v in args.views.split(",") if v.strip()] if args.views else None
    clips = load_views(args.clip, views, init=args.init)
    for c in clips:
        if args.floor is not None:
            c.floor = args.floor
        if args.package_path:
            c.package_path = [*args.package_path, *c.package_path]
    if args.degrees:
        clips = [_init_in_radians(c) for c in clips]
    summary = track_views(clips, args.out, depth=args.depth, tracker=args.tracker, settings=settings_from_args(args),
                          overlay=args.overlay, view=args.view, max_frames=args.max_frames, **person_options(args))
    used = summary.views.get("names", [])
    depth = summary.views.get("depth") or []
    print(f"tracked {summary.frames_done}/{summary.frames_total} frames with {summary.tracker} "
          f"({args.particles} particles) in {len(used)} view(s) ({', '.join(used)})"
          + (f" with depth ({', '.join(depth)})" if depth else "")
          + f" at {summary.frames_per_second:.1f} frames/s -> {args.out}")
    return 0


def _keyframes(args: argparse.Namespace, clip: object) -> dict[int, object] | None:
    if not args.keyframes:
        return None
    root = args.root or getattr(clip, "root", None) or "fixed"
    return read_keyframes(args.keyframes, clip.skeleton(root))  # type: ignore[attr-defined]


def add_person_options(p: argparse.ArgumentParser) -> None:
    """Options that say who is filmed and how: detections, root, body, height, field of view."""
    p.add_argument("--detections", default=None, metavar="NPZ",
                   help="2-D keypoints (keypoints2d.npz) to use (default: the clip's, else humim's detector when "
                        "installed: pip install 'humim[detect]')")
    p.add_argument("--no-detect", action="store_true", help="track without 2-D keypoint detections")
    p.add_argument("--root", choices=("fixed", "free"), default=None,
                   help="the pelvis stays (fixed: a seated patient) or moves (free: standing, stepping); default: "
                        "scene.json's 'root', else decided from the detections and said in summary.json")
    p.add_argument("--body", default=None, metavar="JSON|fit|model",
                   help="the person's body: a body.json written by an earlier run (the same person), 'fit' (to the "
                        "detections) or 'model' (the URDF's own); default: fitted when nothing else says who is "
                        "filmed (no init.json, or a plain video), else the model's")
    p.add_argument("--height", type=float, default=None, metavar="M",
                   help="the person's height [m]: a plain video's scale (default: the model's, 1.75 m)")
    p.add_argument("--hfov", type=float, default=None, metavar="DEG",
                   help="horizontal field of view of a video without --camera (default 60 deg)")
    p.add_argument("--floor", type=float, default=None, metavar="Z",
                   help="height of the floor along the world's up axis [m] (scene.json 'floor'; e.g. 0 for a "
                        "motion-capture lab's origin on the floor): a standing person's feet on it fix their size")
    p.add_argument("--package-path", action="append", default=[], metavar="DIR",
                   help="a folder holding the URDF's package:// meshes (repeatable; ROS_PACKAGE_PATH is read too)")


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``track`` subcommand."""
    p = sub.add_parser("track", help="track a clip folder or a plain video file",
                       epilog="The files a clip is made of (scene.json, init.json, keypoints2d.npz, ...) and what "
                              "a result folder holds: docs/clip-format.md in the repository.")
    p.add_argument("clip", help="clip folder (docs/clip-format.md) or a video file (nothing else needed)")
    p.add_argument("--out", required=True,
                   help="result folder (poses.csv, summary.json, overlay.mp4). A result already in it stays until this "
                        "run has finished, then is replaced; if this run stops early, a complete earlier result "
                        "stays and this run's frames go to OUT.incomplete. A second run into OUT while one runs "
                        "is refused (docs/results.md)")
    p.add_argument("--camera", default=None, metavar="FILE[:NAME]",
                   help="for a plain video file: scene.json, or a calibration (OpenCV .yml/.xml, Pose2Sim/anipose "
                        ".toml, Qualisys .qca.txt; docs/calibration.md); :NAME picks one of several cameras "
                        "(default: the one named like the video)")
    p.add_argument("--init", default=None, help="init.json for a plain video file")
    p.add_argument("--degrees", action="store_true",
                   help="init.json's joint angles are in degrees: convert them (default: radians; values that look "
                        "like degrees are refused)")
    p.add_argument("--views", default=None, metavar="A,B,...",
                   help="cameras of a multi-camera clip to track with (scene.json 'cameras'; default all of them; "
                        "the first is the reference view)")
    p.add_argument("--depth", action=argparse.BooleanOptionalAction, default=None,
                   help="use the clip's depth images (depth/ or depth/<camera>/; default: when it has them)")
    p.add_argument("--keyframes", default=None, metavar="JSON",
                   help='known poses, {"frames": {"<frame>": {"joints": {...}}}} (entries as init.json): '
                        "the tracker restarts from each")
    add_tracking_options(p)
    add_person_options(p)
    p.set_defaults(func=_run)
