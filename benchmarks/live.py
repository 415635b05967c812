"""Live-mode benchmark: frames dropped at 15 and 30 frames/s input, camera-to-screen latency in headless Chromium,
the tracker's own frames/s in live mode (with and without the detector) and where a frame's time goes.

Run ``python benchmarks/live.py [--seconds 30] [--out live.json]`` or ``humim bench live``.

1. **Throughput.** On the clip of ``humim synth OUT --width 640 --height 480 --seconds 10 --seed 23`` (15
   frames/s), ``humim live`` frame by frame (a file without ``--realtime``: nothing dropped, the tracker never
   waits for the camera) without a page: frames/s and milliseconds per frame by stage, for (a) the calibrated
   camera with init.json and background.png and no detector, (b) the same with the detector, (c) the plain
   video alone (automatic set-up from the detector's first second); and the CPU time per frame of the session
   thread and of the whole process (what the frames/s would be on two idle cores). The reference, in the same
   run: ``humim track`` (:func:`humim.pipeline.track_clip`) on the same clip with the same inputs (its
   frames/s leaves out its detection pass, made before it tracks).
2. **Live.** 640x480 clips of ``--seconds`` at 15 and at 30 frames/s (same motion and seed) played as a camera
   delivers them (``--realtime``), the page open in headless Chromium on this machine (its software WebGL
   competes for the same two cores) and, as a reference, without a page: frames dropped after the set-up (the
   session waits for the page before tracking: ``wait_for_page``), frames/s tracked, and per update on screen
   the latency from the frame's capture to its skeleton on screen (``Date.now()`` at display minus the
   frame's ``time.time()`` at capture, one clock), split into capture -> pose (detection, waiting, tracking)
   and pose -> screen (the viewer's pacing, JPEG, websocket, decoding, rendering).

The machine is shared: the load average before and after is printed, and every ratio is against a reference
measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks._common import run_record  # noqa: E402
from humim.detect import detector_available  # noqa: E402
from humim.io import read_image  # noqa: E402
from humim.live import LiveSession, LiveSettings  # noqa: E402
from humim.metrics import evaluate  # noqa: E402
from humim.pipeline import track_clip  # noqa: E402
from humim.synth import SynthSettings, make_clip  # noqa: E402
from humim.trackers import TrackerSettings  # noqa: E402
from humim.viewer.browser import find_chromium, launch, wait_displayed  # noqa: E402

VIEWPORT = {"width": 1280, "height": 720}
#: Tracker stages in the order printed (milliseconds per tracked frame; "detect" runs on its own thread).
STAGES = ("detect", "prepare", "predict", "likelihood", "filter", "tracker_other", "feedback", "output", "wait")


def clip(folder: Path, seconds: float, fps: float) -> Path:
    """The benchmark's clip (640x480, seed 23, the default routine), rendered once into ``folder``."""
    name = f"synth_{seconds:g}s_{fps:g}fps"
    out = folder / name
    if not (out / "truth.npz").is_file():
        make_clip(out, SynthSettings(seconds=seconds, fps=fps, width=640, height=480, seed=23), progress=False)
    return out


def inputs(c: Path, config: str) -> dict[str, Any]:
    """LiveSession keyword arguments of a configuration: 'calibrated' (camera, init, background) or 'plain'."""
    if config == "plain":
        return {}
    return {"camera": str(c / "scene.json"), "init": c / "init.json"}


def session(c: Path, out: Path, config: str, *, detect: bool, realtime: bool, view: bool, particles: int,
            on_viewer: Any = None, wait_for_page: float = 0.0) -> dict[str, Any]:
    bg = read_image(c / "background.png")[0] if config == "calibrated" else None
    st = LiveSettings(realtime=realtime, detect=detect, background=bg, view=view, port=0, progress=False,
                      wait_for_page=wait_for_page, end_on_page_close=False)
    s = LiveSession(c / "video.mp4", out, settings=st, tracker_settings=TrackerSettings(n_particles=particles),
                    on_viewer=on_viewer, **inputs(c, config))
    return s.run()


def stage_ms(summary: dict[str, Any]) -> dict[str, float]:
    per = summary["stage_seconds_per_frame"]
    return {k: 1000 * per[k] for k in STAGES if k in per}


def bench_throughput(c: Path, work: Path, particles: int) -> dict[str, Any]:
    rows: dict[str, Any] = {}
    configs = [("calibrated, no detector", "calibrated", False), ("calibrated, detector", "calibrated", True),
               ("plain video, detector", "plain", True)]
    for label, config, det in configs:
        if det and not detector_available():
            continue
        print(f"  live frame by frame: {label}...", file=sys.stderr, flush=True)
        out = work / f"thr_{config}_{int(det)}"
        s = session(c, out, config, detect=det, realtime=False, view=False, particles=particles)
        m = evaluate(out, c)
        rows[label] = {"frames": s["frames_tracked"], "fps": s["frames_per_second"],
                       "cpu_ms_per_frame": s["live"]["cpu_ms_per_frame"],
                       "capacity_fps": s["live"]["tracker_capacity_fps"], "stages_ms": stage_ms(s),
                       "setup_s": s["live"]["setup_seconds"], "err_2d_px": m.mean_2d_error_px,
                       "err_3d_mm": m.mean_3d_error_mm}
    refs: dict[str, Any] = {}
    from humim.io import load_clip

    for label, config, det in configs:
        if det and not detector_available():
            continue
        print(f"  humim track (reference): {label}...", file=sys.stderr, flush=True)
        if config == "calibrated":
            cl = load_clip(c)
        else:  # the video alone (the clip's init.json beside it would be taken for the user's)
            alone = work / "plain_video"
            alone.mkdir(parents=True, exist_ok=True)
            if not (alone / "video.mp4").exists():
                (alone / "video.mp4").symlink_to((c / "video.mp4").resolve())
            cl = load_clip(alone / "video.mp4")
        out = work / f"ref_{config}"
        ts = track_clip(cl, out, settings=TrackerSettings(n_particles=particles), progress=False,
                        detections=None if det else False)
        m = evaluate(out, c)
        refs[label] = {"fps": ts.frames_per_second, "err_2d_px": m.mean_2d_error_px, "err_3d_mm": m.mean_3d_error_mm,
                       "stages_ms": {k: 1000 * v for k, v in ts.stage_seconds_per_frame.items()}}
    return {"live": rows, "track": refs}


def children_cpu_seconds() -> float:
    """CPU time [s] (user + system) of every process descended from this one (the browser's), from /proc."""
    tick = os.sysconf("SC_CLK_TCK")
    parent: dict[int, int] = {}
    cpu: dict[int, float] = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            fields = Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parent[int(d)] = int(fields[1])
        cpu[int(d)] = (int(fields[11]) + int(fields[12])) / tick
    me = os.getpid()

    def mine(pid: int) -> bool:
        while pid > 1:
            pid = parent.get(pid, 0)
            if pid == me:
                return True
        return False

    return sum(c for pid, c in cpu.items() if mine(pid))


#: Records, per update drawn, the frame's capture time, its pose time and the display time (one clock).
LISTENER = """() => { window.bench = []; humim.onDisplay((m) => {
    if (m.live) window.bench.push([m.t, m.live.t_pose, Date.now() / 1000, m.live.frame]); }); }"""


def bench_live(pw: Any, c: Path, work: Path, config: str, particles: int, page: bool) -> dict[str, Any]:
    browser = launch(pw) if page else None
    ready = threading.Event()
    urls: list[str] = []
    result: dict[str, Any] = {}
    err: list[BaseException] = []

    def on_viewer(v: Any) -> None:
        urls.append(v.url)
        ready.set()

    def run() -> None:
        try:
            result.update(session(c, work / f"live_{c.name}_{config}_{int(page)}", config, detect=True,
                                  realtime=True, view=page, particles=particles, on_viewer=on_viewer,
                                  wait_for_page=60.0 if page else 0.0))
        except BaseException as e:  # noqa: BLE001 - reported below
            err.append(e)
            ready.set()

    th = threading.Thread(target=run)
    th.start()
    records: list[list[float]] = []
    try:
        if page:
            if not ready.wait(180) or err:
                raise RuntimeError(f"the session did not open its page: {err}")
            pg = browser.new_page(viewport=VIEWPORT)
            pg.goto(urls[0])
            pg.wait_for_function("window.humim && humim.connected", timeout=30000)
            pg.evaluate(LISTENER)
            wait_displayed(pg, 1, 60000, "the live page")
            b0, t0 = children_cpu_seconds(), time.monotonic()
            while th.is_alive():
                records = pg.evaluate("window.bench")
                th.join(0.5)
            records = pg.evaluate("window.bench")
            browser_cores = (children_cpu_seconds() - b0) / (time.monotonic() - t0)
            pg.close()
        th.join()
    finally:
        if browser is not None:
            browser.close()
    if err:
        raise err[0]
    s = result
    live = s["live"]
    after = s["frames_received"] - live["first_live_frame"]
    out = {"input_fps": s["fps_video"], "received": s["frames_received"], "tracked": s["frames_tracked"],
           "received_while_tracking": after, "dropped": s["frames_dropped"],
           "dropped_percent": 100.0 * s["frames_dropped"] / max(after, 1), "tracked_fps": s["frames_per_second"],
           "capture_to_pose_ms_median": live["capture_to_pose_ms_median"], "stages_ms": stage_ms(s),
           "cpu_ms_per_frame": live["cpu_ms_per_frame"], "cores_busy": live["cpu_cores_busy"]}
    if page:
        out["browser_cores"] = browser_cores
    if records:
        r = np.array([x[:3] for x in records if x[1] is not None], dtype=float)
        r = r[1:]  # the first update waited for the page to load
        total, pose, screen = (r[:, 2] - r[:, 0]), (r[:, 1] - r[:, 0]), (r[:, 2] - r[:, 1])
        out.update(shown=len(r), shown_per_s=len(r) / max(r[-1, 2] - r[0, 2], 1e-9),
                   latency_ms_median=1000 * float(np.median(total)),
                   latency_ms_p90=1000 * float(np.quantile(total, 0.9)),
                   capture_to_pose_shown_ms_median=1000 * float(np.median(pose)),
                   pose_to_screen_ms_median=1000 * float(np.median(screen)))
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the live benchmark; prints tables (and writes JSON with --out)."""
    ap = argparse.ArgumentParser(prog="benchmarks/live.py", description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="length of the live clips [s] (default 30)")
    ap.add_argument("--particles", type=int, default=25, help="particles of the end-effector tracker (default 25)")
    ap.add_argument("--config", choices=("plain", "calibrated"), default="plain",
                    help="live runs on the plain video (automatic set-up; default) or with camera/init/background")
    ap.add_argument("--clips", type=Path, default=None, help="folder to keep the rendered clips in (default: temp)")
    ap.add_argument("--skip-throughput", action="store_true", help="only the live runs")
    ap.add_argument("--out", type=Path, default=None,
                    help="write the numbers as JSON here (benchmarks/results/live.json is shown in docs/benchmarks.md)")
    args = ap.parse_args(argv)
    if find_chromium() is None:
        print("live benchmark: no Chromium found (apt-get install chromium, or set HUMIM_CHROMIUM)", file=sys.stderr)
        return 1
    if not detector_available():
        print("live benchmark: the detector is not installed (pip install 'humim[detect]')", file=sys.stderr)
        return 1
    from playwright.sync_api import sync_playwright

    load0 = os.getloadavg()
    results: dict[str, Any] = {"particles": args.particles, "config": args.config, "load_before": load0}
    with tempfile.TemporaryDirectory() as tmp:
        clips = args.clips or Path(tmp) / "clips"
        clips.mkdir(parents=True, exist_ok=True)
        work = Path(tmp) / "work"
        print("rendering clips...", file=sys.stderr, flush=True)
        c10 = clip(clips, 10.0, 15.0)
        c15 = clip(clips, args.seconds, 15.0)
        c30 = clip(clips, args.seconds, 30.0)
        if not args.skip_throughput:
            print("throughput (frame by frame, no page)...", file=sys.stderr, flush=True)
            results["throughput"] = bench_throughput(c10, work, args.particles)
        results["live"] = {}
        with sync_playwright() as pw:
            for c in (c15, c30):
                for page in (True, False):
                    key = f"{c.name}, {'page in headless Chromium' if page else 'no page'}"
                    print(f"live: {key}...", file=sys.stderr, flush=True)
                    results["live"][key] = bench_live(pw, c, work, args.config, args.particles, page)
    results["load_after"] = os.getloadavg()
    results["measured"] = run_record("live", argv)
    report(results)
    if args.out:
        args.out.write_text(json.dumps(results, indent=2) + "\n")
    return 0


def report(r: dict[str, Any]) -> None:
    print(f"\nhumim live benchmark, EE tracker with {r['particles']} particles, 640x480; load average "
          f"{r['load_before'][0]:.1f} before, {r['load_after'][0]:.1f} after (2 cores)")
    thr = r.get("throughput")
    if thr:
        print("\nthroughput, frame by frame, no page (humim synth --width 640 --height 480 --seconds 10 --seed 23):")
        print(f"  {'':26s} {'frames/s':>8s} {'2-D px':>7s} {'3-D mm':>7s}  ms per frame: "
              + " ".join(f"{k:>8s}" for k in STAGES))
        for label, row in thr["live"].items():
            print(f"  live {label:21s} {row['fps']:8.2f} {row['err_2d_px']:7.1f} {row['err_3d_mm']:7.0f}  "
                  f"{'':13s} " + " ".join(f"{row['stages_ms'].get(k, 0.0):8.1f}" for k in STAGES))
        print("  CPU time per tracked frame [ms] (insensitive to the machine's load; the session thread is serial,"
              " the rest runs beside it):")
        for label, row in thr["live"].items():
            cpu = row["cpu_ms_per_frame"]
            other = cpu["process"] - cpu["session_thread"]
            print(f"    {label:24s} session thread {cpu['session_thread']:5.1f}, other threads {other:5.1f} "
                  f"(detector, capture): on two idle cores about {1000 / max(cpu['session_thread'], other):.0f} "
                  "frames/s")
        for label, row in thr["track"].items():
            live = thr["live"].get(label)
            ratio = f" (live / track {live['fps'] / row['fps']:.2f})" if live else ""
            print(f"  track {label:20s} {row['fps']:8.2f} {row['err_2d_px']:7.1f} {row['err_3d_mm']:7.0f}{ratio}"
                  + ("  (track detects the whole video before it tracks: not in its frames/s)" if "detector" in label
                     else ""))
    print("\nlive, played as a camera delivers it (--realtime), automatic set-up" if r["config"] == "plain" else
          "\nlive, played as a camera delivers it (--realtime), calibrated camera, init.json, background.png")
    for key, row in r["live"].items():
        lat = (f"; capture -> screen median {row['latency_ms_median']:.0f} ms (p90 {row['latency_ms_p90']:.0f}): "
               f"capture -> pose {row['capture_to_pose_shown_ms_median']:.0f} + pose -> screen "
               f"{row['pose_to_screen_ms_median']:.0f}; {row['shown_per_s']:.1f} updates/s shown"
               if "latency_ms_median" in row else "")
        print(f"  {key}: {row['dropped']} of {row['received_while_tracking']} frames dropped "
              f"({row['dropped_percent']:.1f} %), {row['tracked_fps']:.1f} frames/s tracked, capture -> pose "
              f"{row['capture_to_pose_ms_median']:.0f} ms median{lat}")
        print("      ms per frame: " + ", ".join(f"{k} {v:.1f}" for k, v in row["stages_ms"].items()))
        cpu = row["cpu_ms_per_frame"]
        browser = f", the browser {row['browser_cores']:.2f} cores" if "browser_cores" in row else ""
        print(f"      CPU per tracked frame: session thread {cpu['session_thread']:.1f} ms, whole process "
              f"{cpu['process']:.1f} ms; cores busy: humim {row['cores_busy']:.2f}{browser}")


if __name__ == "__main__":
    raise SystemExit(main())
