"""``humim detect VIDEO_OR_CLIP [--out keypoints2d.npz]``: 2-D keypoints of every frame (MediaPipe BlazePose)."""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

import numpy as np


def _videos(src: Path) -> tuple[dict[str | None, Path], Path]:
    """The videos to detect in, by camera (None: the one camera), and the default output path."""
    from ..exceptions import ClipError
    from ..io import IMAGE_SUFFIXES, find_video

    if src.is_file():
        return {None: src}, src.with_name(f"{src.stem}.keypoints2d.npz")
    if not src.is_dir():
        raise ClipError(f"video or clip folder not found: {src}")
    out = src / "keypoints2d.npz"
    many = src / "videos"
    if many.is_dir():  # several cameras: videos/<name>.mp4
        vids = {p.stem: p for p in sorted(many.iterdir()) if p.is_file() and not p.name.startswith(".")}
        if not vids:
            raise ClipError(f"{many}: holds no video")
        return dict(vids), out
    frames = src / "frames"
    if frames.is_dir() and not any(p.suffix.lower() in IMAGE_SUFFIXES for p in frames.iterdir()):
        subs = {p.name: p for p in sorted(frames.iterdir()) if p.is_dir()}  # several cameras: frames/<name>/
        if subs:
            return dict(subs), out
    try:
        return {None: find_video(src)}, out
    except ClipError:
        if any(p.suffix.lower() in IMAGE_SUFFIXES for p in src.iterdir()):  # a folder of frames, not a clip
            return {None: src}, src.with_name(f"{src.name}.keypoints2d.npz")
        raise ClipError(f"{src}: no video (expected a video file, a folder of frames, or a clip folder with "
                        "video.mp4, frames/ or videos/<camera>.mp4)") from None


def _run(args: argparse.Namespace) -> int:
    from ..detect import DetectionInterrupted, PoseDetector, detect_video, repair_swaps, write_keypoints2d
    from ..exceptions import HumimWarning, InvalidParameter

    if args.max_frames is not None and args.max_frames <= 0:
        raise InvalidParameter(f"--max-frames must be a positive number of frames, got {args.max_frames}")
    videos, default_out = _videos(Path(args.source))
    out = Path(args.out) if args.out else default_out
    if out.suffix != ".npz":
        raise InvalidParameter(f"--out must be a .npz file, got {out}")
    results = {}
    for cam, video in videos.items():
        label = f"detect {cam}" if cam else "detect"
        with PoseDetector(segmentation=args.segmentation, world=not args.no_world) as det:
            try:
                d = detect_video(video, detector=det, max_frames=args.max_frames, progress=not args.quiet,
                                 label=label)
            except DetectionInterrupted as e:  # keep what was done: frames 0 .. n-1
                results[cam] = e.detections if args.no_repair else repair_swaps(e.detections)
                write_keypoints2d(out, results[None] if list(results) == [None] else results)
                warnings.warn(f"{out}: written with the frames done before the interrupt: {len(e.detections)} of "
                              f"{e.total or '?'} of {video}", HumimWarning, stacklevel=1)
                raise
        found = int((d.confidence.max(axis=1) > 0).sum())
        if not args.no_repair:
            d = repair_swaps(d)
        n_swapped = int(d.swapped.sum()) if d.swapped is not None else 0
        results[cam] = d
        what = f"{video}: person found in {found}/{len(d)} frames"
        if not args.no_repair:
            what += f", left/right repaired in {n_swapped}"
            if n_swapped:
                what += f" (frames {_ranges(np.flatnonzero(d.swapped))})"
        print(what)
    write_keypoints2d(out, results[None] if list(results) == [None] else results)
    print(out)
    return 0


def _ranges(idx: np.ndarray) -> str:
    """``[1, 2, 3, 7]`` -> ``"1-3, 7"``."""
    parts: list[str] = []
    start = prev = None
    for i in (int(v) for v in idx):
        if start is None:
            start = prev = i
        elif i == prev + 1:
            prev = i
        else:
            parts.append(f"{start}-{prev}" if prev != start else f"{start}")
            start = prev = i
    if start is not None:
        parts.append(f"{start}-{prev}" if prev != start else f"{start}")
    return ", ".join(parts)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``detect`` subcommand."""
    p = sub.add_parser(
        "detect",
        help="find 2-D keypoints in every frame (MediaPipe BlazePose; pip install 'humim[detect]')",
        description="Run MediaPipe BlazePose over a video or a clip's video(s) and write keypoints2d.npz: "
        "names, uv [px], confidence, world landmarks [m] (docs/detections.md). Left/right swaps are "
        "repaired (frames marked in 'swapped') unless --no-repair.",
    )
    p.add_argument("source", metavar="VIDEO_OR_CLIP",
                   help="a video file / folder of frames, or a clip folder (-> CLIP/keypoints2d.npz)")
    p.add_argument("--out", default=None,
                   help="output .npz (default: CLIP/keypoints2d.npz, or VIDEO's folder/<stem>.keypoints2d.npz)")
    p.add_argument("--segmentation", action="store_true",
                   help="also store the person mask (256 px wide, bit-packed); costs time")
    p.add_argument("--no-world", action="store_true", help="do not store MediaPipe's world landmarks")
    p.add_argument("--no-repair", action="store_true", help="keep the detector's left/right labels as they are")
    p.add_argument("--max-frames", type=int, default=None, help="detect only in the first N frames")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=_run)
