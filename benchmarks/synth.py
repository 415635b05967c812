"""Synthetic-clip benchmark: body rendering frames/s and whole-clip seconds.

Run: ``humim bench synth [--width 640 --height 480 --frames 90 --repeats 3 --seconds 45 --no-clip]``
or ``python benchmarks/synth.py``. Single core (OpenCV threads set to 1). Prints medians of
``--repeats`` runs and, as a same-run reference, the speed of OpenCV's mp4v encoder on the same
frames (machines are shared: compare ratios, not absolute numbers).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    """Entry point (``humim bench synth``)."""
    p = argparse.ArgumentParser(prog="humim bench synth", description=__doc__.splitlines()[0])
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--frames", type=int, default=90, help="frames rendered per repeat (spread over the routine)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--seconds", type=float, default=45.0, help="length of the whole clip made at the end")
    p.add_argument("--no-clip", action="store_true", help="skip the whole-clip run")
    p.add_argument("--json", default=None, help="also write the results to this JSON file")
    args = p.parse_args(argv)

    import cv2
    import numpy as np

    from humim.io import VideoWriter
    from humim.skeleton import Skeleton
    from humim.synth import Renderer, SynthSettings, default_camera, make_clip, make_motion

    cv2.setNumThreads(1)
    warnings.simplefilter("ignore")
    sk = Skeleton.default()
    settings = SynthSettings(width=args.width, height=args.height)
    cam = default_camera(sk, settings)
    renderer = Renderer(sk, cam, seed=0, illumination_drift=settings.illumination_drift)
    t0 = time.perf_counter()
    _ = renderer.background
    t_bg = time.perf_counter() - t0
    Q = make_motion("routine", sk, 45.0, 15.0)
    idx = np.linspace(0, len(Q) - 1, args.frames).round().astype(int)
    frames = []
    layer_fps, full_fps, enc_fps, cpu_fps = [], [], [], []
    for _ in range(args.repeats):
        c0 = time.process_time()
        t0 = time.perf_counter()
        layers = [renderer.render_layers(Q[i], i / 15.0) for i in idx]
        t1 = time.perf_counter()
        frames = [renderer.composite(lay, i / 15.0) for lay, i in zip(layers, idx, strict=True)]
        t2 = time.perf_counter()
        cpu_fps.append(len(idx) / (time.process_time() - c0))
        layer_fps.append(len(idx) / (t1 - t0))
        full_fps.append(len(idx) / (t2 - t0))
        with tempfile.TemporaryDirectory() as tmp:
            t3 = time.perf_counter()
            with VideoWriter(Path(tmp) / "v.mp4", 15.0, (cam.width, cam.height)) as w:
                for f in frames:
                    w.write(f)
            enc_fps.append(len(frames) / (time.perf_counter() - t3))
    res = {
        "size": f"{cam.width}x{cam.height}",
        "frames_per_repeat": len(idx),
        "background_build_s": round(t_bg, 3),
        "body_layers_fps": round(statistics.median(layer_fps), 1),
        "render_fps": round(statistics.median(full_fps), 1),
        "render_fps_cpu_time": round(statistics.median(cpu_fps), 1),
        "reference_mp4v_encode_fps": round(statistics.median(enc_fps), 1),
    }
    res["render_to_encode_ratio"] = round(res["render_fps"] / res["reference_mp4v_encode_fps"], 3)
    print(
        f"synth bench {res['size']}: render {res['render_fps']} frames/s wall, "
        f"{res['render_fps_cpu_time']} frames/s of CPU time "
        f"(body layers {res['body_layers_fps']}), mp4v encode reference "
        f"{res['reference_mp4v_encode_fps']} frames/s, background {res['background_build_s']} s"
    )
    if not args.no_clip:
        with tempfile.TemporaryDirectory() as tmp:
            s = SynthSettings(seconds=args.seconds, width=args.width, height=args.height)
            t0 = time.perf_counter()
            c0 = time.process_time()
            make_clip(Path(tmp) / "clip", s, progress=True)
            dt = time.perf_counter() - t0
            dc = time.process_time() - c0
        res["clip_seconds"] = args.seconds
        res["clip_frames"] = int(round(args.seconds * s.fps))
        res["clip_wall_s"] = round(dt, 2)
        res["clip_fps"] = round(res["clip_frames"] / dt, 1)
        res["clip_cpu_s"] = round(dc, 2)
        print(
            f"whole clip: {args.seconds:g} s at {s.fps:g} fps ({res['clip_frames']} frames) "
            f"made in {dt:.2f} s "
            f"({res['clip_fps']} frames/s, incl. background, noise, mp4v, truth; {dc:.2f} s of CPU time)"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
