"""``humim live SOURCE --out DIR``: a camera (or a video played as one) tracked live, with feedback in the browser."""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path
from typing import Any

from .track import settings_from_args


def _target(text: str | None) -> tuple[float, float] | None:
    from ..exceptions import InvalidParameter

    if text is None:
        return None
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise InvalidParameter(f"--target must be LO,HI in degrees (e.g. 80,120), got {text!r}") from None
    return lo, hi


def _run(args: argparse.Namespace) -> int:
    from ..exceptions import ClipError
    from ..io import read_image
    from ..live import Exercise, LiveSession, LiveSettings
    from .track import person_options

    background = None
    if args.background is not None:
        got = read_image(Path(args.background))
        if got is None:
            raise ClipError(f"{args.background}: cannot be read as an image (--background)")
        background = got[0]
    args.detections = None
    person = person_options(args)
    settings = LiveSettings(
        realtime=args.realtime, fps=args.fps, setup_seconds=args.setup_seconds,
        detect=False if args.no_detect else None, background=background, view=not args.no_view, host=args.host,
        port=args.port, max_rate=args.max_rate, end_on_page_close=not args.keep_on_close,
        wait_for_page=args.wait_page, seconds=args.seconds,
        max_frames=args.max_frames, exercise=Exercise(args.exercise, _target(args.target)),
    )
    session = LiveSession(args.source, args.out, camera=args.camera, init=args.init, tracker=args.tracker,
                          tracker_settings=settings_from_args(args), settings=settings, root=person["root"],
                          body=person["body"], height=person["height"], hfov=args.hfov, floor=args.floor,
                          package_path=args.package_path)
    # Ctrl-C and SIGTERM end the session after the frame being tracked (a second Ctrl-C interrupts at once)
    previous: dict[int, Any] = {}

    def ask_stop(signum: int, frame: object) -> None:
        name = signal.Signals(signum).name
        if session.stopping and signum == signal.SIGINT:
            raise KeyboardInterrupt(f"{name} again")
        session.stop("Ctrl-C" if signum == signal.SIGINT else name)

    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, ask_stop)
    try:
        summary = session.run()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    live = summary["live"]
    print(f"live session: tracked {summary['frames_tracked']} of {summary['frames_received']} frames received "
          f"({summary['frames_dropped']} dropped, {summary['frames_skipped_setup']} during the set-up) at "
          f"{summary['frames_per_second']:.1f} frames/s; ended by {live['ended_by'] or 'the end'} -> {args.out}",
          file=sys.stdout)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``live`` subcommand."""
    from ..trackers import TRACKERS, TrackerSettings

    p = sub.add_parser(
        "live",
        help="track a camera (or a video played as one) live, with feedback in the browser",
        description="Track a person live from a camera (SOURCE = 0, 1, ...) or a video file: frames are "
        "dropped, never queued, when the tracker falls behind. The browser page (its URL is printed once the "
        "person is set up) shows the frame, the skeleton, the clinical angles and the repetition count, for "
        "the therapist and, beside it, for the patient. Ctrl-C, SIGTERM, the page's End session button or "
        "closing the page end the session; DIR is then a humim track result (humim report DIR).",
    )
    p.add_argument("source", help="camera index (0, 1, ...) or a video file")
    p.add_argument("--out", required=True, help="result folder (poses.csv, summary.json, setup/video.avi)")
    p.add_argument("--realtime", action="store_true",
                   help="play a video file at its own frame rate, as a camera delivers it (frames the tracker "
                        "cannot take in time are dropped); default for a file: every frame, none dropped")
    p.add_argument("--camera", default=None, metavar="FILE[:NAME]",
                   help="scene.json or a calibration file of the camera, as for humim track (default: an "
                        "uncalibrated camera of --hfov, placed at the person)")
    p.add_argument("--init", default=None, help="init.json: the first frame's pose (needs --camera; default: found "
                                                "from the detections)")
    p.add_argument("--background", default=None, metavar="PNG",
                   help="an image of the empty scene from this camera (default: the detector's person mask)")
    p.add_argument("--fps", type=float, default=None, help="frame rate of the source (default: as it reports)")
    p.add_argument("--setup-seconds", type=float, default=1.0, metavar="S",
                   help="seconds of frames the set-up (first pose, body) uses (default 1)")
    p.add_argument("--exercise", default=None, metavar="ANGLE",
                   help="the angle the patient view follows, e.g. right_shoulder_abduction (default: the one "
                        "moving most; the page can change it)")
    p.add_argument("--target", default=None, metavar="LO,HI",
                   help="the exercise's target range [deg] (default: the angle's normal adult range)")
    p.add_argument("--no-view", action="store_true", help="no browser page")
    p.add_argument("--host", default="127.0.0.1", help="interface the page is served on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=None, help="port of the page (default: 7000 or the next free one)")
    p.add_argument("--max-rate", type=float, default=12.0, help="updates per second sent to the page at most")
    p.add_argument("--keep-on-close", action="store_true", help="closing the page does not end the session")
    p.add_argument("--wait-page", type=float, default=0.0, metavar="S",
                   help="wait up to S seconds for the page to be opened before tracking starts (default 0)")
    p.add_argument("--seconds", type=float, default=None, help="end after this many seconds of tracking")
    p.add_argument("--max-frames", type=int, default=None, help="capture at most N frames")
    p.add_argument("--tracker", choices=sorted(TRACKERS), default="end-effector",
                   help="state space of the particle filter (default: end-effector)")
    p.add_argument("--particles", type=int, default=25, help="number of particles (default 25)")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("--depth-weight", type=float, default=None, help=argparse.SUPPRESS)
    p.add_argument("--estimate", choices=("mean", "map"), default=None, help="pose estimate per frame")
    p.add_argument("--jump-from-rest", type=float, default=None, metavar="F",
                   help=f"as humim track (default {TrackerSettings().jump_from_rest})")
    p.add_argument("--no-refine-init", action="store_true", help="start exactly at init.json's pose")
    p.add_argument("--no-detect", action="store_true", help="no 2-D keypoint detector (needs --camera and --init)")
    p.add_argument("--root", choices=("fixed", "free"), default=None,
                   help="the pelvis stays (fixed: seated) or moves (free); default: decided from the detections")
    p.add_argument("--body", default=None, metavar="JSON|fit|model",
                   help="the person's body: a body.json of an earlier run, 'fit' or 'model' (as humim track)")
    p.add_argument("--height", type=float, default=None, metavar="M", help="the person's height [m]")
    p.add_argument("--hfov", type=float, default=None, metavar="DEG",
                   help="horizontal field of view without --camera (default 60 deg along the longer side)")
    p.add_argument("--floor", type=float, default=None, metavar="Z", help="height of the floor [m] (as humim track)")
    p.add_argument("--package-path", action="append", default=[], metavar="DIR",
                   help="a folder holding the URDF's package:// meshes (repeatable)")
    p.set_defaults(func=_run)
