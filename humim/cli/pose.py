"""``humim pose``: interactive posing page (end-effector goals -> IK -> skeleton) in the browser."""

from __future__ import annotations

import argparse


def _run(args: argparse.Namespace) -> int:
    from ..viewer.posing import parse_end_effectors, serve_posing

    return serve_posing(
        args.urdf,
        end_effectors=parse_end_effectors(args.end_effectors),
        urdf_dir=args.urdf_dir,
        host=args.host,
        port=args.port,
        seconds=args.seconds,
    )


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``pose`` subcommand."""
    p = sub.add_parser(
        "pose",
        help="pose a URDF skeleton interactively in the browser (IK on goal sliders)",
        description="Serve a page with the skeleton, sliders for each end-effector goal (x, y, z, "
        "weight), the joints with their limits and the per-goal error; every change runs "
        "the IK warm-started from the current pose. Prints the URL (with its session token) on a "
        "line of its own; serves until Ctrl-C. The page can switch to the --urdf file or a URDF in "
        "--urdf-dir, nothing else. Listens on 127.0.0.1 only: from another machine use "
        "ssh -L PORT:127.0.0.1:PORT.",
    )
    p.add_argument("--urdf", default=None, help="URDF file (default: humim's upper body)")
    p.add_argument(
        "--end-effectors",
        default=None,
        metavar="ROLE=FRAME,...",
        help="goal frames, e.g. head=head,left_hand=l_hand (default: the model's standard ones, "
        "else the chain tips)",
    )
    p.add_argument(
        "--urdf-dir",
        default=None,
        metavar="DIR",
        help="a folder whose *.urdf files the page offers to load (default: none besides --urdf)",
    )
    p.add_argument("--host", default="127.0.0.1", help="interface to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=None, help="port (default: 7000 or the next free one; 0: any)")
    p.add_argument("--seconds", type=float, default=None, help="exit after this many seconds (for tests)")
    p.set_defaults(func=_run)
