"""``humim synth OUT``: render a synthetic clip folder with exact ground truth."""

from __future__ import annotations

import argparse
import sys


def _run(args: argparse.Namespace) -> int:
    from ..exceptions import InvalidParameter
    from ..synth import SynthSettings, describe_motions, make_clip

    if args.list_motions:
        for name, text in describe_motions().items():
            print(f"{name:20s} {text}")
        return 0
    if args.out is None:
        print("humim synth: error: OUT is required", file=sys.stderr)
        return 2
    dist = None
    if args.dist:
        try:
            dist = tuple(float(v) for v in args.dist.split(","))
        except ValueError:
            raise InvalidParameter(
                f"--dist must be comma-separated numbers k1,k2,p1,p2[,k3], got {args.dist!r}"
            ) from None
        if len(dist) not in (4, 5):
            raise InvalidParameter(f"--dist needs 4 or 5 numbers (k1,k2,p1,p2[,k3]), got {len(dist)}")
    settings = SynthSettings(
        seconds=args.seconds,
        fps=args.fps,
        width=args.width,
        height=args.height,
        motion=args.motion,
        background=args.background,
        seed=args.seed,
        urdf=args.urdf,
        noise_sigma=args.noise,
        motion_blur=args.motion_blur,
        illumination_drift=args.illumination_drift,
        camera_distance=args.camera_distance,
        camera_azimuth_deg=args.camera_azimuth,
        hfov_deg=args.hfov,
        dist=dist,
        video=args.video,
    )
    out = make_clip(args.out, settings, progress=not args.quiet)
    print(out)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``synth`` subcommand."""
    d = __import__("humim.synth.clip", fromlist=["SynthSettings"]).SynthSettings()
    p = sub.add_parser(
        "synth",
        help="render a synthetic clip (video + ground truth) into a folder",
        description="Render a synthetic monocular clip of a seated person doing exercises: "
        "video, background.png, scene.json, init.json, truth.npz. Same seed, same clip.",
    )
    p.add_argument("out", nargs="?", help="output clip folder")
    p.add_argument("--seconds", type=float, default=d.seconds, help=f"clip length [s] (default {d.seconds})")
    p.add_argument("--fps", type=float, default=d.fps, help=f"frame rate (default {d.fps})")
    p.add_argument("--width", type=int, default=d.width, help=f"image width [px] (default {d.width})")
    p.add_argument("--height", type=int, default=d.height, help=f"image height [px] (default {d.height})")
    p.add_argument(
        "--motion",
        default=d.motion,
        help="exercise name (see --list-motions) or a CSV of joint trajectories (default routine)",
    )
    p.add_argument("--background", default=None, help="photograph to use as background (default: procedural room)")
    p.add_argument("--seed", type=int, default=d.seed, help="random seed (default 0)")
    p.add_argument("--urdf", default=None, help="URDF of the skeleton (default: the bundled seated upper body)")
    p.add_argument("--noise", type=float, default=d.noise_sigma, help="sensor noise sigma [grey levels]")
    p.add_argument("--motion-blur", action="store_true", help="render motion blur (3 sub-frames)")
    p.add_argument(
        "--illumination-drift",
        type=float,
        default=d.illumination_drift,
        help="relative amplitude of slow light changes (default %(default)s)",
    )
    p.add_argument("--camera-distance", type=float, default=None, help="camera distance [m]")
    p.add_argument("--camera-azimuth", type=float, default=0.0,
                   help="camera position around the person [deg]: 0 in front, 90 at the left side, -90 at the right")
    p.add_argument("--hfov", type=float, default=d.hfov_deg, help="horizontal field of view [deg]")
    p.add_argument("--dist", default=None, help="lens distortion k1,k2,p1,p2,k3 (e.g. -0.25,0.08,0,0,0)")
    p.add_argument("--video", choices=("mp4", "avi", "png"), default=d.video, help="video format (default mp4)")
    p.add_argument("--list-motions", action="store_true", help="list the motion names and exit")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=_run)
