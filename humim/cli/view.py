"""``humim view RESULT_DIR CLIP_DIR``: show a finished result in the browser (time slider, play/pause)."""

from __future__ import annotations

import argparse


def _run(args: argparse.Namespace) -> int:
    from ..viewer.playback import serve_playback

    return serve_playback(
        args.result,
        args.clip,
        host=args.host,
        port=args.port,
        seconds=args.seconds,
        max_frames=args.max_frames,
    )


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``view`` subcommand."""
    p = sub.add_parser(
        "view",
        help="show a result (poses.csv) with its clip's video in the browser",
        description="Serve a page with the skeleton of RESULT_DIR/poses.csv beside the video frame of "
        "CLIP_DIR, a time slider and play/pause. Prints the URL; serves until Ctrl-C. "
        "Listens on 127.0.0.1 only: from another machine use ssh -L PORT:127.0.0.1:PORT.",
    )
    p.add_argument("result", help="result folder holding poses.csv")
    p.add_argument("clip", help="clip folder (video, scene.json, optional truth.npz)")
    p.add_argument("--host", default="127.0.0.1", help="interface to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=None, help="port (default: 7000 or the next free one; 0: any)")
    p.add_argument("--seconds", type=float, default=None, help="exit after this many seconds (for tests)")
    p.add_argument("--max-frames", type=int, default=None, help="only the first N rows of poses.csv")
    p.set_defaults(func=_run)
