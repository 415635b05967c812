"""2-D detector benchmark: MediaPipe BlazePose ms/frame at 640x480 and 1080x1920, and whether it releases the GIL.

Run: ``humim bench detect [--frames 30 --repeats 3 --video FILE ...]`` (needs ``pip install 'humim[detect]'``);
writes ``benchmarks/results/detect.json`` (with the machine's load average: a shared machine is noisy).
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
import os
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def _frames(width: int, height: int, n: int, tmp: Path) -> list:
    from humim.io import open_video
    from humim.synth import SynthSettings, make_clip

    clip = make_clip(tmp / f"clip_{width}x{height}", SynthSettings(width=width, height=height, seconds=n / 15.0,
                                                                   fps=15.0, motion="waving"), progress=False)
    return [img for _, img in open_video(clip / "video.mp4")][:n]


def _work(ms: float) -> None:
    """Small numpy operations in a Python loop (GIL-bound) for ``ms`` milliseconds."""
    import numpy as np

    a = np.ones((50, 50))
    t_end = time.perf_counter() + ms / 1000
    while time.perf_counter() < t_end:
        for _ in range(20):
            a = a * 1.0001 + 0.0001


def _reference(f) -> None:
    import cv2

    cv2.resize(cv2.cvtColor(f, cv2.COLOR_BGR2RGB), (256, 256), interpolation=cv2.INTER_AREA)


def _time_detector(frames: list, repeats: int, **kw) -> dict:
    """Median wall ms/frame of the detector and of the reference, interleaved frame by frame (both see the
    same load), and the detector's CPU ms/frame (all of the process's threads)."""
    from humim.detect import PoseDetector

    det_ms, ref_ms, cpu_ms = [], [], []
    for _ in range(repeats):
        with PoseDetector(**kw) as det:
            for f in frames:
                c0, t0 = time.process_time(), time.perf_counter()
                det(f)
                t1, c1 = time.perf_counter(), time.process_time()
                _reference(f)
                t2 = time.perf_counter()
                det_ms.append(1000 * (t1 - t0))
                cpu_ms.append(1000 * (c1 - c0))
                ref_ms.append(1000 * (t2 - t1))
    return {"ms": statistics.median(det_ms), "cpu_ms": statistics.median(cpu_ms), "ref_ms": statistics.median(ref_ms)}


def _gil(frames: list) -> dict:
    """A GIL-bound thread's progress while the detector runs, against its progress while the main thread
    sleeps (which releases the GIL) for as long, interleaved frame by frame."""
    from humim.detect import PoseDetector

    count = [0]
    stop = threading.Event()

    def busy() -> None:
        import numpy as np

        a = np.random.default_rng(0).random((50, 50))
        while not stop.is_set():
            a = a * 1.0001 + 0.0001
            count[0] += 1

    import numpy as np

    with PoseDetector() as det:
        for f in frames[:3]:
            det(f)  # warm
        plain = []
        for f in frames:
            t0 = time.perf_counter()
            det(f)
            plain.append(time.perf_counter() - t0)
        th = threading.Thread(target=busy, daemon=True)
        th.start()
        # control: one C call that keeps the GIL (sorting a list) for about as long as a detection
        items = list(np.random.default_rng(0).random(20_000))
        t0 = time.perf_counter()
        sorted(items)
        n_sort = max(1, round(len(items) * statistics.median(plain) / (time.perf_counter() - t0)))
        items = list(np.random.default_rng(1).random(n_sort))
        during, idle, held, idle2, beside = 0, 0, 0, 0, []
        for f in frames:
            n0, t0 = count[0], time.perf_counter()
            det(f)
            dt = time.perf_counter() - t0
            n1 = count[0]
            beside.append(dt)
            time.sleep(dt)
            n2, t2 = count[0], time.perf_counter()
            sorted(items)
            dt2 = time.perf_counter() - t2
            n3 = count[0]
            time.sleep(dt2)
            during += n1 - n0
            idle += n2 - n1
            held += n3 - n2
            idle2 += count[0] - n3
        stop.set()
        th.join()
    return {"detector_ms_alone": round(1000 * statistics.median(plain), 1),
            "detector_ms_beside_busy_thread": round(1000 * statistics.median(beside), 1),
            "busy_thread_progress_during_detection_vs_sleep": round(during / max(idle, 1), 2),
            "control_progress_during_gil_holding_call_vs_sleep": round(held / max(idle2, 1), 2)}


def _pipeline(frames: list, work_ms: float) -> dict:
    """A consumer doing ``work_ms`` of GIL-bound work per frame: seconds per frame inline vs ahead."""
    from humim.detect import PoseDetector, iter_detections

    out = {}
    for ahead in (0, 4):
        with PoseDetector() as det:
            t0 = time.perf_counter()
            for _i, _img, _fp in iter_detections(enumerate(frames), det, ahead=ahead):
                _work(work_ms)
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
    p.add_argument("--json", type=Path, default=Path(__file__).resolve().parent / "results" / "detect.json",
                   help="write the results to this JSON file (default benchmarks/results/detect.json)")
    args = p.parse_args(argv)

    from benchmarks._common import run_record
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
            plain = _time_detector(frames, args.repeats)
            seg = _time_detector(frames, args.repeats, segmentation=True)
            rows.append({"source": label, "size": f"{w}x{h}", "frames": len(frames),
                         "ms_per_frame": round(plain["ms"], 1), "cpu_ms_per_frame": round(plain["cpu_ms"], 1),
                         "ms_per_frame_with_mask": round(seg["ms"], 1), "reference_ms": round(plain["ref_ms"], 2),
                         "ratio_to_reference": round(plain["ms"] / plain["ref_ms"], 1),
                         "mask_ratio": round(seg["ms"] / plain["ms"], 2)})
            r = rows[-1]
            print(f"{label:24s} {r['size']:>10s}: {r['ms_per_frame']:6.1f} ms/frame "
                  f"({1000 / plain['ms']:5.1f} frames/s, "
                  f"CPU {r['cpu_ms_per_frame']} ms), with mask {r['ms_per_frame_with_mask']:6.1f} "
                  f"(x{r['mask_ratio']}); reference (RGB + resize) {r['reference_ms']:.2f} ms, "
                  f"ratio {r['ratio_to_reference']}", flush=True)
            if gil is None and w * h >= 1080 * 1920:
                gil = _gil(frames)
                pipe = _pipeline(frames, args.work)
    print(f"GIL: detector {gil['detector_ms_alone']} ms/frame alone, {gil['detector_ms_beside_busy_thread']} beside a "
          "GIL-bound numpy thread; that thread progresses "
          f"{gil['busy_thread_progress_during_detection_vs_sleep']:.2f}x as fast during a detection as while the "
          f"caller sleeps, {gil['control_progress_during_gil_holding_call_vs_sleep']:.2f}x during a call that holds "
          "the GIL (sorted()): MediaPipe releases the GIL while it runs")
    print(f"consumer doing {args.work:g} ms of numpy work per frame: {pipe['ms_per_frame_ahead_0']} ms/frame with the "
          f"detector inline, {pipe['ms_per_frame_ahead_4']} with iter_detections(ahead=4) ({pipe['speedup']}x)")
    res = {"detector": mediapipe_version(), "cpus": os.cpu_count(), "load_average_1min": round(os.getloadavg()[0], 1),
           "rows": rows, "gil": gil, "ahead": {"work_ms": args.work, **pipe}, "measured": run_record("detect", argv)}
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(res, indent=2))
        print(f"-> {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
