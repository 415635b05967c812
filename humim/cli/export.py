"""``humim export DIR [--format angles|trc|bvh|all]``: angles.csv, markers.trc, motion.bvh of a result."""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

from ..clinical import DEFAULT_CUTOFF_HZ
from ..exceptions import HumimError, HumimWarning, InvalidFrame
from .report import MAPPING_HELP, add_allow_incomplete, add_mapping_options, mapping_args

if TYPE_CHECKING:
    from ..angles import KeypointMap, SegmentMap


def export_result(folder: str | Path, formats: list[str], *, clip: str | Path | None = None,
                  out: str | Path | None = None, cutoff: float | None = DEFAULT_CUTOFF_HZ,
                  method: str = "auto", units: str = "cm", segments: SegmentMap | None = None,
                  kmap: KeypointMap | None = None) -> list[Path]:
    """Write the requested exports of a result folder; returns the paths written.

    The world's up axis is read from the data (:func:`humim.angles.body_axes`), so a y-up URDF
    exports upright too. With several formats, one that cannot be written (angles.csv for a skeleton
    without humim's segment names, motion.bvh without the skeleton) is reported as a HumimWarning
    and the others are still written; HumimError when none could be. Values no pose can have are
    dropped first (:func:`humim.report.load_result`, warned); each file is written whole or not at
    all (a poses.csv without rows writes none). Frames with missing values (a frame without a visible
    person has none): angles.csv has empty cells there, markers.trc empty marker cells (missing
    markers), motion.bvh the gaps interpolated. With poses.csv's ``<joint>_sd``, angles.csv has each
    angle's uncertainty ``<angle>_sd`` [deg] (one sd, unfiltered) after the angles.
    """
    import numpy as np

    from ..angles import AngleSeries, body_axes, neutral_keypoints
    from ..clinical import filter_angles
    from ..formats import ANGLES_CSV, MARKERS_TRC, MOTION_BVH, write_angles_csv, write_bvh, write_trc
    from ..report import MAPPING_HINT, angle_uncertainty, load_result, track_angles

    folder = Path(folder)
    out = Path(out) if out is not None else folder
    track, _summary, fps, skeleton = load_result(folder, clip)
    neutral = neutral_keypoints(skeleton, track.keypoint_names) if skeleton is not None else None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", HumimWarning)  # compute_angles reports it
        axes = body_axes(track.keypoints, track.keypoint_names, kmap, neutral)

    def angles() -> Path:
        try:
            a = track_angles(track, skeleton, method=method, segments=segments, kmap=kmap)
        except InvalidFrame as e:
            if segments is not None or kmap is not None:
                raise
            raise HumimError(f"clinical angles not computed: {e}; {MAPPING_HINT}") from None
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", HumimWarning)  # compute_angles reported it
            sd = angle_uncertainty(track, skeleton, a, segments=segments, kmap=kmap)
        if cutoff:
            a = filter_angles(a, fps, cutoff)
        if sd is not None:  # each angle's uncertainty beside it, <angle>_sd [deg]
            a = AngleSeries(a.time, [*a.names, *(f"{n}_sd" for n in sd.names)], np.c_[a.values, sd.values], a.method)
        return write_angles_csv(out / ANGLES_CSV, a, track.frame)

    def trc() -> Path:
        return write_trc(out / MARKERS_TRC, track.keypoints, track.keypoint_names, fps, time=track.time, axes=axes)

    def bvh() -> Path:
        if skeleton is None:
            raise HumimError(f"{folder}: BVH export needs the result's skeleton, and neither a clip nor the "
                             "default model gives it: pass --clip CLIP (the clip whose scene.json names the URDF)")
        Q = track.q[:, [track.joint_names.index(n) for n in skeleton.joint_names]]
        return write_bvh(out / MOTION_BVH, skeleton, Q, fps, units=units, axes=axes)

    writers = {"angles": (ANGLES_CSV, angles), "trc": (MARKERS_TRC, trc), "bvh": (MOTION_BVH, bvh)}
    written, failed = [], []
    for f in formats:
        name, write = writers[f]
        try:
            written.append(write())
        except HumimError as e:
            if len(formats) == 1:
                raise
            failed.append(f"{name}: {e}")
            warnings.warn(f"{out / name} not written: {e}", HumimWarning, stacklevel=2)
    if not written and failed:
        raise HumimError(f"{folder}: no export could be written ({'; '.join(failed)})")
    return written


def _run(args: argparse.Namespace) -> int:
    from ..results import check_result

    check_result(args.dir, allow_incomplete=args.allow_incomplete)
    formats = ["angles", "trc", "bvh"] if args.format == "all" else [args.format]
    cutoff = None if args.no_filter else args.cutoff
    paths = export_result(args.dir, formats, clip=args.clip, out=args.out, cutoff=cutoff, method=args.method,
                          units=args.units, **mapping_args(args))
    for p in paths:
        print(f"wrote {p}", file=sys.stderr)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``export`` subcommand."""
    p = sub.add_parser("export", help="export a result as angles.csv, markers.trc (OpenSim), motion.bvh",
                       description="angles.csv: clinical angles [deg] per frame (low-passed unless "
                                   "--no-filter), and their uncertainty <angle>_sd [deg] when poses.csv has one; "
                                   "markers.trc: keypoints in mm, y-up (X forward, Y up, "
                                   "Z right); motion.bvh: the skeleton animation (OFFSETs in cm by default, "
                                   "y-up). The world's up axis is read from the data (pelvis -> neck, snapped "
                                   "to the nearest world axis), so a y-up URDF exports upright too. With "
                                   "--format all, a format that cannot be written is reported as a warning "
                                   "and the others are written (exit 0 when at least one was). " + MAPPING_HELP)
    p.add_argument("dir", help="result folder (poses.csv, summary.json)")
    p.add_argument("--format", choices=("angles", "trc", "bvh", "all"), default="all", help="what to write")
    p.add_argument("--clip", default=None, help="clip folder (for a non-default URDF)")
    p.add_argument("--out", default=None, help="output folder (default DIR)")
    p.add_argument("--cutoff", type=float, default=DEFAULT_CUTOFF_HZ, help="angle low-pass cutoff [Hz]")
    p.add_argument("--no-filter", action="store_true", help="angles.csv unfiltered")
    p.add_argument("--method", choices=("auto", "frames", "keypoints"), default="auto", help="angle method")
    add_mapping_options(p)
    p.add_argument("--units", choices=("cm", "m", "mm"), default="cm", help="BVH length unit (default cm)")
    add_allow_incomplete(p)
    p.set_defaults(func=_run)
