"""``humim report DIR [CLIP]``: clinical report (report.html + clinical.json) of a result folder."""

from __future__ import annotations

import argparse
import sys

from ..clinical import DEFAULT_CUTOFF_HZ, RepetitionSettings, TrustSettings

MAPPING_HELP = ("For a URDF other than humim's model: --segments names the skeleton frames of the anatomical "
                "segments, e.g. '{\"pelvis\": \"pelvis\", \"thorax\": \"chest\", \"head\": \"skull\", "
                "\"left_humerus\": \"left_upper_arm\", \"right_humerus\": \"right_upper_arm\", \"left_forearm\": "
                "\"left_forearm\", \"right_forearm\": \"right_forearm\"}' (fields not given keep these default "
                "names, null skips a segment, optional \"offsets\": {segment: 3x3} when a frame is not x forward, "
                "y left, z up at q = 0); --keypoint-map names the keypoints, fields pelvis, neck, head, "
                "left_shoulder, left_elbow, left_wrist, right_* (e.g. '{\"neck\": \"head\"}'). Each is JSON text "
                "or a JSON file. Without them, a skeleton lacking humim's names gets no clinical angles, and says "
                "which frame or keypoint is missing.")


def add_allow_incomplete(p: argparse.ArgumentParser) -> None:
    """``--allow-incomplete`` of ``eval`` / ``report`` / ``export`` (see :func:`humim.results.check_result`)."""
    p.add_argument("--allow-incomplete", action="store_true",
                   help="use a result whose run did not finish, that has no summary.json, or whose summary.json "
                        "does not match poses.csv, with a warning saying how many frames of how many it has "
                        "(default: such a result is refused, exit 1)")


def add_mapping_options(p: argparse.ArgumentParser) -> None:
    """``--segments`` / ``--keypoint-map`` (SegmentMap / KeypointMap as JSON or a JSON file)."""
    p.add_argument("--segments", default=None, metavar="JSON",
                   help="skeleton frames of the anatomical segments (JSON object or file; see below)")
    p.add_argument("--keypoint-map", default=None, metavar="JSON",
                   help="keypoint names of the segments (JSON object or file; see below)")


def mapping_args(args: argparse.Namespace) -> dict[str, object]:
    """``segments`` / ``kmap`` keyword arguments from the parsed ``--segments`` / ``--keypoint-map``."""
    from ..angles import KeypointMap, SegmentMap, read_map

    return {"segments": read_map(SegmentMap, args.segments, "--segments") if args.segments else None,
            "kmap": read_map(KeypointMap, args.keypoint_map, "--keypoint-map") if args.keypoint_map else None}


def _run(args: argparse.Namespace) -> int:
    from ..report import write_report
    from ..results import check_result

    check_result(args.dir, allow_incomplete=args.allow_incomplete)
    cutoff = None if args.no_filter else args.cutoff
    reps = RepetitionSettings(min_prominence=args.min_prominence, min_duration=args.min_duration,
                              min_excursion_deg=args.min_excursion)
    trust = TrustSettings(max_sd_deg=args.max_sd, min_range_sd=args.min_range_sd)
    out = write_report(args.dir, args.clip, out=args.out, cutoff=cutoff, method=args.method, repetitions=reps,
                       n_snapshots=args.snapshots, trust=trust, **mapping_args(args))
    print(f"wrote {out}", file=sys.stderr)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``report`` subcommand."""
    p = sub.add_parser("report", help="clinical report (angles, repetitions, normal ranges) of a result",
                       description="Write DIR/report.html (self-contained: plots and snapshots embedded) and "
                                   "DIR/clinical.json from DIR/poses.csv: per angle whether it is reliable and the "
                                   "error to expect, ranges and repetitions only where they hold; with CLIP, add "
                                   "video snapshots at the extremes of motion and use the clip's URDF (else the clip "
                                   "named by summary.json, else the default model). " + MAPPING_HELP)
    p.add_argument("dir", help="result folder (poses.csv, summary.json)")
    p.add_argument("clip", nargs="?", default=None, help="clip folder (scene.json, video.mp4); optional")
    p.add_argument("--out", default=None, help="output HTML file (default DIR/report.html)")
    p.add_argument("--cutoff", type=float, default=DEFAULT_CUTOFF_HZ,
                   help=f"low-pass cutoff [Hz] (4th-order zero-lag Butterworth; default {DEFAULT_CUTOFF_HZ})")
    p.add_argument("--no-filter", action="store_true", help="do not low-pass the angles")
    p.add_argument("--method", choices=("auto", "frames", "keypoints"), default="auto",
                   help="segment orientations from skeleton frames or from keypoints (default auto)")
    add_mapping_options(p)
    p.add_argument("--min-prominence", type=float, default=RepetitionSettings.min_prominence,
                   help="repetition prominence as a fraction of the angle's excursion")
    p.add_argument("--min-excursion", type=float, default=RepetitionSettings.min_excursion_deg,
                   help="minimum repetition excursion [deg]")
    p.add_argument("--min-duration", type=float, default=RepetitionSettings.min_duration,
                   help="minimum repetition duration [s]")
    p.add_argument("--max-sd", type=float, default=TrustSettings.max_sd_deg, metavar="DEG",
                   help="an angle whose uncertainty (sd) exceeds this in a quarter of the frames is not reliable "
                        "(default %(default)s)")
    p.add_argument("--min-range-sd", type=float, default=TrustSettings.min_range_sd, metavar="K",
                   help="an angle's range must be at least K times its median sd to be shown as movement "
                        "(default %(default)s)")
    p.add_argument("--snapshots", type=int, default=4, help="number of video snapshots (with CLIP)")
    add_allow_incomplete(p)
    p.set_defaults(func=_run)
