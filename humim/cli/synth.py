"""``humim synth OUT``: render a synthetic clip folder with exact ground truth."""

from __future__ import annotations

import argparse
import sys


def _person(args: argparse.Namespace) -> tuple[object | None, object | None]:
    """(BodyShape or None, Appearance or None) from --body / --body-preset / --random-body and the clothes options."""
    from ..body import BodyShape
    from ..exceptions import InvalidParameter
    from ..synth.people import Appearance, person_preset, random_person

    chosen = [o for o, v in (("--body", args.body), ("--body-preset", args.body_preset),
                             ("--random-body", args.random_body)) if v is not None]
    if len(chosen) > 1:
        raise InvalidParameter(f"give one of {' / '.join(chosen)}, not several")
    body = looks = None
    if args.body is not None:
        body = BodyShape.load(args.body)
    elif args.body_preset is not None:
        person = person_preset(args.body_preset)
        body, looks = person.body, person.appearance
    elif args.random_body is not None:
        person = random_person(args.random_body)
        body, looks = person.body, person.appearance
    if any(v is not None for v in (args.clothes, args.style, args.shirt, args.skin, args.looseness)):
        looks = (looks or Appearance()).with_options(fit=args.clothes, style=args.style, shirt=args.shirt,
                                                     skin=args.skin, looseness=args.looseness)
    return body, looks


def _run(args: argparse.Namespace) -> int:
    from ..exceptions import InvalidParameter
    from ..synth import SynthSettings, describe_motions, make_clip
    from ..synth.people import PRESETS
    from ..synth.root_motions import describe_root_motions

    if args.list_motions:
        print("seated (the default upper body, fixed root):")
        for name, text in describe_motions().items():
            print(f"  {name:22s} {text}")
        print("moving root (standing: the full body; seated_shift: the upper body; q holds the root joints):")
        for name, text in describe_root_motions().items():
            print(f"  {name:22s} {text}")
        return 0
    if args.list_bodies:
        for name, person in PRESETS.items():
            print(f"{name:12s} {person.height_m:.2f} m  {person.description}")
        return 0
    if args.out is None:
        print("humim synth: error: OUT is required", file=sys.stderr)
        return 2
    body, looks = _person(args)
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
        body=body,
        appearance=looks,
        root=args.root,
        cameras=args.cameras,
        depth=args.depth,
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
        description="Render a synthetic clip of a seated or standing person doing exercises: "
        "video, background.png, scene.json, init.json, truth.npz, truth_body.json (docs/synth.md). "
        "The person may differ from the tracked model (--body, --body-preset, --random-body, clothes), "
        "be seen by several cameras (--cameras) and by a depth sensor (--depth). Same seed, same clip.",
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
    p.add_argument("--urdf", default=None,
                   help="URDF of the skeleton, or a bundled model: upper_body, full_body (default: the seated upper "
                        "body; the full body for standing motions)")
    g = p.add_argument_group("the person (default: the tracked model itself)")
    g.add_argument("--body", default=None, metavar="BODY_JSON",
                   help="body.json of the rendered body (factors of the URDF's: scale, lengths, girths)")
    g.add_argument("--body-preset", default=None, metavar="NAME", help="a preset person (see --list-bodies)")
    g.add_argument("--random-body", type=int, default=None, metavar="SEED",
                   help="a random person: 1.50-1.95 m, segments +-10 %%, girths +-30 %%, random clothes and skin")
    g.add_argument("--clothes", choices=("tight", "loose"), default=None, help="clothes fit")
    g.add_argument("--looseness", type=float, default=None,
                   help="loose clothes' extra radius, fraction of the limb's (default 0.3)")
    g.add_argument("--style", choices=("capsules", "ellipsoids"), default=None,
                   help="how limbs are drawn (ellipsoids: as another renderer would)")
    g.add_argument("--shirt", choices=("plaid", "stripes", "plain"), default=None, help="shirt pattern")
    g.add_argument("--skin", type=int, choices=range(1, 7), default=None, metavar="1-6",
                   help="skin tone, 1 (light) to 6 (dark)")
    g.add_argument("--list-bodies", action="store_true", help="list the body presets and exit")
    p.add_argument("--root", choices=("fixed", "free"), default=None,
                   help="root of the rendered skeleton (default: free for the motions that move it)")
    p.add_argument("--cameras", type=int, default=d.cameras,
                   help="synchronised cameras around the person: front, 45 deg, side, ... each with its own lens "
                        "(default 1)")
    p.add_argument("--depth", action="store_true",
                   help="also write registered depth images (depth/, 16-bit PNG mm, consumer-sensor noise and holes)")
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
