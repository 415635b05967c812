"""``humim export DIR [--format angles|trc|bvh|all]``: angles.csv, markers.trc, motion.bvh of a result."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..clinical import DEFAULT_CUTOFF_HZ
from ..exceptions import HumimError


def export_result(folder: str | Path, formats: list[str], *, clip: str | Path | None = None,
                  out: str | Path | None = None, cutoff: float | None = DEFAULT_CUTOFF_HZ,
                  method: str = "auto", units: str = "cm") -> list[Path]:
    """Write the requested exports of a result folder; returns the paths written."""
    from ..angles import compute_angles
    from ..clinical import filter_angles
    from ..export import read_poses
    from ..formats import ANGLES_CSV, MARKERS_TRC, MOTION_BVH, write_angles_csv, write_bvh, write_trc
    from ..report import read_summary, resolve_skeleton, result_fps

    folder = Path(folder)
    out = Path(out) if out is not None else folder
    track = read_poses(folder)
    summary = read_summary(folder)
    fps = result_fps(track, summary)
    skeleton = resolve_skeleton(track, clip, summary, folder)
    written = []
    if "angles" in formats:
        angles = compute_angles(track, skeleton, method=method)
        if cutoff:
            angles = filter_angles(angles, fps, cutoff)
        written.append(write_angles_csv(out / ANGLES_CSV, angles, track.frame))
    if "trc" in formats:
        written.append(write_trc(out / MARKERS_TRC, track.keypoints, track.keypoint_names, fps,
                                 time=track.time))
    if "bvh" in formats:
        if skeleton is None:
            raise HumimError(f"{folder}: BVH export needs the skeleton of the result (joints "
                             f"{track.joint_names[:3]}... are not the default model's): pass --clip CLIP")
        Q = track.q[:, [track.joint_names.index(n) for n in skeleton.joint_names]]
        written.append(write_bvh(out / MOTION_BVH, skeleton, Q, fps, units=units))
    return written


def _run(args: argparse.Namespace) -> int:
    formats = ["angles", "trc", "bvh"] if args.format == "all" else [args.format]
    cutoff = None if args.no_filter else args.cutoff
    paths = export_result(args.dir, formats, clip=args.clip, out=args.out, cutoff=cutoff, method=args.method,
                          units=args.units)
    for p in paths:
        print(f"wrote {p}", file=sys.stderr)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``export`` subcommand."""
    p = sub.add_parser("export", help="export a result as angles.csv, markers.trc (OpenSim), motion.bvh",
                       description="angles.csv: clinical angles [deg] per frame (low-passed unless "
                                   "--no-filter); markers.trc: keypoints in mm, y-up (X forward, Y up, "
                                   "Z right); motion.bvh: the skeleton animation (OFFSETs in cm by default, "
                                   "y-up).")
    p.add_argument("dir", help="result folder (poses.csv, summary.json)")
    p.add_argument("--format", choices=("angles", "trc", "bvh", "all"), default="all", help="what to write")
    p.add_argument("--clip", default=None, help="clip folder (for a non-default URDF)")
    p.add_argument("--out", default=None, help="output folder (default DIR)")
    p.add_argument("--cutoff", type=float, default=DEFAULT_CUTOFF_HZ, help="angle low-pass cutoff [Hz]")
    p.add_argument("--no-filter", action="store_true", help="angles.csv unfiltered")
    p.add_argument("--method", choices=("auto", "frames", "keypoints"), default="auto", help="angle method")
    p.add_argument("--units", choices=("cm", "m", "mm"), default="cm", help="BVH length unit (default cm)")
    p.set_defaults(func=_run)
