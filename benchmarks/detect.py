"""2-D detector benchmark: MediaPipe BlazePose ms/frame at 640x480 and 1080x1920, and whether it releases the GIL.

Run: ``humim bench detect [--frames 30 --repeats 3 --video FILE ...]`` (needs ``pip install 'humim[detect]'``).
Frames are decoded beforehand (decoding is not timed). Per size: median ms/frame of the detector (a new
one per repeat, so each repeat includes its first, full-image detection), with the person mask on, and a
same-run reference: OpenCV's BGR->RGB conversion plus a resize to 256x256 of the same frames (the
least any detector does per frame); compare ratios across machines, not absolute numbers.

GIL: a thread running small numpy operations in a Python loop (holds the GIL most of the time) beside
the detector: the detector's ms/frame with and without it, and the thread's throughput beside the
detector relative to alone (1.0 = the detector never takes the GIL from it). Then the use the tracker
makes of it: a consumer spending ``--work`` ms of such work per frame, with the detector inline
(``ahead=0``) and on its own thread (``ahead=4``) through :func:`humim.detect.iter_detections`.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path


def _frames(width: int, height: int, n: int, tmp: Path) -> list:
    from humim.io import open_video
    from humim.synth import SynthSettings, make_clip

    clip = make_clip(tmp / f"clip_{width}x{height}", SynthSettings(width=width, height=height, seconds=n / 15.0,
                                                                   fps=15.0, motion="waving"), progress=False)
    return [img for _, img in open_video(clip / "video.mp4")][:n]


def _busy(stop: threading.Event, out: list, ms: float | None = None) -> int:
    """Small numpy operations in a Python loop until ``stop`` (or for ``ms``): returns the count."""
    import numpy as np

    a = np.random.default_rng(0).random((50, 50))
    n = 0
    t_end = time.perf_counter() + ms / 1000 if ms is not None else None
    while not stop.is_set():
        for _ in range(20):
            a = a * 1.0001 + 0.0001
        n += 20
        if t_end is not None and time.perf_counter() >= t_end:
            break
    out.append(n)
    return n


def _time_detector(frames: list, repeats: int, **kw) -> float:
    from humim.detect import PoseDetector

    per = []
    for _ in range(repeats):
        with PoseDetector(**kw) as det:
            for f in frames:
                t0 = time.perf_counter()
                det(f)
                per.append(time.perf_counter() - t0)
    return 1000 * statistics.median(per)


def _time_reference(frames: list, repeats: int) -> float:
    import cv2

    per = []
    for _ in range(repeats):
        for f in frames:
            t0 = time.perf_counter()
            cv2.resize(cv2.cvtColor(f, cv2.COLOR_BGR2RGB), (256, 256), interpolation=cv2.INTER_AREA)
            per.append(time.perf_counter() - t0)
    return 1000 * statistics.median(per)


def _gil(frames: list) -> dict:
    from humim.detect import PoseDetector

    with PoseDetector() as det:
        for f in frames[:3]:
            det(f)  # warm
        t0 = time.perf_counter()
        for f in frames:
            det(f)
        alone = time.perf_counter() - t0
        stop, got = threading.Event(), []
        th = threading.Thread(target=_busy, args=(stop, got))
        th.start()
        t0 = time.perf_counter()
        for f in frames:
            det(f)
        beside = time.perf_counter() - t0
        stop.set()
        th.join()
    busy_beside = got[0] / beside
    stop, got = threading.Event(), []
    th = threading.Thread(target=_busy, args=(stop, got))
    th.start()
    time.sleep(alone)
    stop.set()
    th.join()
    busy_alone = got[0] / alone
    n = len(frames)
    return {"detector_ms_alone": round(1000 * alone / n, 1),
            "detector_ms_beside_busy_thread": round(1000 * beside / n, 1),
            "busy_thread_throughput_beside_detector": round(busy_beside / busy_alone, 2)}


def _pipeline(frames: list, work_ms: float) -> dict:
    """A consumer doing ``work_ms`` of GIL-bound work per frame: seconds per frame inline vs ahead."""
    from humim.detect import PoseDetector, iter_detections

    out = {}
    for ahead in (0, 4):
        with PoseDetector() as det:
            t0 = time.perf_counter()
            for _i, _img, _fp in iter_detections(enumerate(frames), det, ahead=ahead):
                _busy(threading.Event(), [], ms=work_ms)
            out[f"ms_per_frame_ahead_{ahead}"] = round(1000 * (time.perf_counter() - t0) / len(frames), 1)
    out["speedup"] = round(out["ms_per_frame_ahead_0"] / out["ms_per_frame_ahead_4"], 2)
    return out


def main(argv: list[str] | None = None) -> int:
    """Entry point (``humim bench detect``)."""
    p = argparse.ArgumentParser(prog="humim bench detect", description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=30, help="frames per size (a rendered clip)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--video", action="append", default=[], help="also time this video (repeatable)")
    p.add_argument("--work", type=float, default=25.0, help="consumer work per frame [ms] for the ahead test")
    p.add_argument("--json", default=None, help="also write the results to this JSON file")
    args = p.parse_args(argv)

    from humim.detect import DetectorUnavailable, detector_available, mediapipe_version
    from humim.io import open_video

    if not detector_available():
        raise DetectorUnavailable("humim bench detect needs the detector: pip install 'humim[detect]'")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        sources = [(f"synthetic {w}x{h}", lambda w=w, h=h: _frames(w, h, args.frames, Path(tmp)))
                   for w, h in ((640, 480), (1080, 1920))]
        sources += [(v, lambda v=v: [img for _, img in open_video(v)][: args.frames]) for v in args.video]
        gil = pipe = None
        for label, load in sources:
            frames = load()
            h, w = frames[0].shape[:2]
            det_ms = _time_detector(frames, args.repeats)
            seg_ms = _time_detector(frames, args.repeats, segmentation=True)
            ref_ms = _time_reference(frames, args.repeats)
            rows.append({"source": label, "size": f"{w}x{h}", "frames": len(frames), "ms_per_frame": round(det_ms, 1),
                         "ms_per_frame_with_mask": round(seg_ms, 1), "reference_ms": round(ref_ms, 2),
                         "ratio_to_reference": round(det_ms / ref_ms, 1)})
            r = rows[-1]
            print(f"{label:24s} {r['size']:>10s}: {r['ms_per_frame']:6.1f} ms/frame ({1000 / det_ms:5.1f} frames/s), "
                  f"with mask {r['ms_per_frame_with_mask']:6.1f}; reference (RGB + resize) {r['reference_ms']:.2f} ms, "
                  f"ratio {r['ratio_to_reference']}", flush=True)
            if gil is None and w * h >= 1080 * 1920:
                gil = _gil(frames)
                pipe = _pipeline(frames, args.work)
    print(f"GIL: detector {gil['detector_ms_alone']} ms/frame alone, {gil['detector_ms_beside_busy_thread']} beside a "
          f"busy numpy thread; that thread keeps {gil['busy_thread_throughput_beside_detector']:.0%} of its "
          "throughput (MediaPipe releases the GIL while it runs)")
    print(f"consumer doing {args.work:g} ms of numpy work per frame: {pipe['ms_per_frame_ahead_0']} ms/frame with the "
          f"detector inline, {pipe['ms_per_frame_ahead_4']} with iter_detections(ahead=4) ({pipe['speedup']}x)")
    res = {"detector": mediapipe_version(), "rows": rows, "gil": gil, "ahead": {"work_ms": args.work, **pipe}}
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
