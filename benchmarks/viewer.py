"""Viewer benchmark: frames shown per second and lag in headless Chromium, tracker overhead, posing.

Run ``python benchmarks/viewer.py [--seconds 10] [--out viewer.json]`` or ``humim bench viewer``.

1. **Live display.** A :class:`~humim.viewer.LiveViewer` (default skeleton, 640x480 frames) is fed
   by a fake tracker at ``--feed-rate`` updates/s for ``--seconds``; the page's frame counter
   (``humim.displayed``, incremented once an update's texture is decoded and rendered) gives the
   updates shown per second, and each shown update's lag is ``Date.now()`` at display minus the
   Python ``time.time()`` at ``update()`` (same clock).
2. **Tracker overhead.** A fake tracker frame (forward kinematics of ``--work`` random poses)
   runs in alternating blocks without a viewer, with a viewer watched by a page in another
   process (the browser elsewhere, through ``ssh -L``) and with a viewer watched by headless
   Chromium on this machine; the ratios of median frame times are the slowdowns, and the time
   spent inside ``update()`` in the caller's thread is reported per call.
3. **Posing round trip.** The posing page, scripted slider moves of the right hand: time from the
   input event to the server's answer (IK + scene update) and to the new pose on screen.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from humim.camera import Camera  # noqa: E402
from humim.ik import IKOptions, IKSolver, PositionGoal  # noqa: E402
from humim.skeleton import Skeleton  # noqa: E402
from humim.viewer import LiveViewer  # noqa: E402
from humim.viewer.browser import find_chromium, launch, wait_displayed  # noqa: E402
from humim.viewer.posing import PosingSession, load_skeleton  # noqa: E402
from humim.viewer.server import ViewerServer  # noqa: E402

VIEWPORT = {"width": 960, "height": 600}


def test_frame(i: int, width: int = 640, height: int = 480) -> np.ndarray:
    """A moving test pattern (BGR): gradient, a bar sweeping across, the frame number in bits."""
    img = np.empty((height, width, 3), np.uint8)
    img[:, :, 0] = np.linspace(40, 220, width, dtype=np.uint8)[None, :]
    img[:, :, 1] = np.linspace(30, 200, height, dtype=np.uint8)[:, None]
    img[:, :, 2] = 90
    x = (i * 13) % width
    img[:, max(0, x - 10) : x + 10] = (0, 255, 255)
    for b in range(12):
        if (i >> b) & 1:
            img[10:30, 10 + 25 * b : 30 + 25 * b] = 255
    return img


def fake_tracker(sk: Skeleton) -> tuple[IKSolver, list[str], np.ndarray]:
    solver = IKSolver(sk, options=IKOptions(restarts=0))
    frames = sk.require_end_effectors()
    base = sk.frame_positions(sk.rest(), frames)
    return solver, frames, base


def track_step(solver: IKSolver, frames: list[str], base: np.ndarray, q: np.ndarray, i: int, work: int) -> np.ndarray:
    """One fake tracking frame: ``work`` IK solves toward slowly moving hand targets."""
    for k in range(work):
        off = 0.08 * np.array([np.sin(0.1 * i + k), np.cos(0.13 * i), 0.5 * np.sin(0.07 * i)])
        goals = [PositionGoal(f, base[j] + (off if j else 0.2 * off)) for j, f in enumerate(frames)]
        q = np.array(solver.solve(goals, q).q)
    return q


def bench_live(pw: object, seconds: float, feed_rate: float) -> dict[str, float]:
    sk = Skeleton.default()
    cam = Camera.look_at([2.5, 0.3, 0.7], [0.2, 0.0, 0.4])
    solver, frames, base = fake_tracker(sk)
    browser = launch(pw)
    try:
        with LiveViewer(sk, cam, port=0, print_url=False) as lv:
            page = browser.new_page(viewport=VIEWPORT)
            page.goto(lv.url)
            lv.update(test_frame(0), sk.rest())
            wait_displayed(page, 1, what="the live page")
            q = sk.rest()
            i = 0
            d0 = page.evaluate("humim.displayed")
            t_start = time.perf_counter()
            next_t = t_start
            while time.perf_counter() - t_start < seconds:
                q = track_step(solver, frames, base, q, i, 1)
                lv.update(test_frame(i), q, goals={"rh": base[2]})
                i += 1
                next_t += 1.0 / feed_rate
                time.sleep(max(0.0, next_t - time.perf_counter()))
            elapsed = time.perf_counter() - t_start
            d1 = page.evaluate("humim.displayed")
            lags = page.evaluate("humim.lags")
            n_lag = max(1, int(len(lags) * 0.9))
            lags = lags[-n_lag:]  # the updates shown during the run (the page keeps the last 200)
            page.close()
            return {
                "fed": i,
                "feed_rate": i / elapsed,
                "sent": lv.stats.sent,
                "shown": d1 - d0,
                "shown_per_s": (d1 - d0) / elapsed,
                "lag_median_s": statistics.median(lags),
                "lag_p90_s": float(np.quantile(lags, 0.9)),
                "lag_max_s": max(lags),
                "update_call_ms": 1000 * lv.stats.update_seconds / max(1, lv.stats.updates),
            }
    finally:
        browser.close()


def particle_work(sk: Skeleton, rng: np.random.Generator, particles: int) -> np.ndarray:
    """A fixed amount of tracker-like work: limb capsules of ``particles`` random poses (FK per particle)."""
    Q = sk.random(rng, particles)
    A, B, _ = sk.limb_segments_batch(Q)
    return Q[int(np.argmin(np.abs(A - B).sum(axis=(1, 2))))]


#: A page on another machine, as seen from the tracker: a separate process that acknowledges every
#: update at once (an infinitely fast browser: the viewer then sends at its full rate, the worst case).
FAKE_REMOTE_PAGE = r"""
import asyncio, json, struct, sys
from tornado.websocket import websocket_connect

async def main(port, token):
    ws = await websocket_connect(f"ws://127.0.0.1:{port}/?token={token}")
    await ws.write_message(json.dumps({"type": "hello"}))
    while True:
        msg = await ws.read_message()
        if msg is None:
            return
        if isinstance(msg, bytes) and msg[:1] == b"H":
            (n,) = struct.unpack("<I", msg[1:5])
            await ws.write_message(json.dumps({"type": "ack", "seq": json.loads(msg[5:5 + n])["seq"]}))

asyncio.run(main(int(sys.argv[1]), sys.argv[2]))
"""


def bench_overhead(pw: object, frames_per_block: int, blocks: int, work: int) -> dict[str, float]:
    """Fake tracker frame times in alternating blocks: no viewer / viewer, no page / viewer + local page.

    Two viewers run all the time: one with headless Chromium attached (its rendering competes for
    this machine's cores, as when the browser runs on the tracking machine), one watched by
    :data:`FAKE_REMOTE_PAGE` in another process (the browser elsewhere, e.g. through ``ssh -L``:
    only the viewer's own cost in the tracker's process remains).
    """
    sk = Skeleton.default()
    cam = Camera.look_at([2.5, 0.3, 0.7], [0.2, 0.0, 0.4])
    rng = np.random.default_rng(0)
    images = [test_frame(i) for i in range(16)]
    browser = launch(pw)
    times: dict[str, list[float]] = {"off": [], "remote": [], "local": []}
    update_ms: list[float] = []
    try:
        with (
            LiveViewer(sk, cam, port=0, print_url=False) as local,
            LiveViewer(sk, cam, port=0, print_url=False) as remote,
        ):
            page = browser.new_page(viewport=VIEWPORT)
            page.goto(local.url)
            local.update(images[0], sk.rest())
            wait_displayed(page, 1, what="the live page")
            fake = subprocess.Popen(
                [sys.executable, "-c", FAKE_REMOTE_PAGE, str(remote.server.port), remote.server.token]
            )
            if not remote.server.wait_clients(1, 20.0):
                raise RuntimeError("the fake remote page did not connect")
            viewers = {"off": None, "remote": remote, "local": local}
            i = 0
            for _ in range(blocks):
                for cond, lv in viewers.items():
                    for _ in range(frames_per_block):
                        t0 = time.perf_counter()
                        q = particle_work(sk, rng, work)
                        if lv is not None:
                            t1 = time.perf_counter()
                            lv.update(images[i % len(images)], q)
                            update_ms.append(1000 * (time.perf_counter() - t1))
                        times[cond].append(time.perf_counter() - t0)
                        i += 1
                    if lv is not None:
                        lv.flush(2.0)  # let the sender finish before the next condition
            page.close()
    finally:
        if fake is not None:
            fake.terminate()
            fake.wait(10)
        browser.close()
    med = {k: statistics.median(v) for k, v in times.items()}
    return {
        "frame_ms_without": 1000 * med["off"],
        "frame_ms_viewer_no_page": 1000 * med["remote"],
        "frame_ms_viewer_local_page": 1000 * med["local"],
        "slowdown_viewer": med["remote"] / med["off"] - 1,
        "slowdown_with_local_browser": med["local"] / med["off"] - 1,
        "update_call_ms_median": statistics.median(update_ms),
        "frames": sum(len(v) for v in times.values()),
    }


def bench_posing(pw: object, moves: int) -> dict[str, float]:
    browser = launch(pw)
    try:
        with ViewerServer(port=0, home="/viewer/pose.html") as server:
            session = PosingSession(server, load_skeleton(None))
            page = browser.new_page(viewport={"width": 1200, "height": 700})
            page.goto(server.url)
            page.wait_for_function("window.humim && humim.pose && humim.pose.model", timeout=15000)
            wait_displayed(page, 1, what="the posing page")
            x0 = session.goals["right_hand"].target[0]
            for k in range(moves):
                v = x0 + 0.15 * np.sin(0.5 * (k + 1))
                n = page.evaluate("humim.pose.times.length")
                page.evaluate(
                    "(v) => { const s = document.querySelector('#goal-right_hand .ax0'); s.value = v; "
                    "s.dispatchEvent(new Event('input')); }",
                    float(v),
                )
                page.wait_for_function(
                    f"humim.pose.times.length > {n} && humim.pose.times[humim.pose.times.length - 1].shown !== null",
                    timeout=10000,
                )
            times = page.evaluate("humim.pose.times")[1:]  # the first includes page warm-up
            errs = [g["error_mm"] for g in session.state()["goals"]]
            page.close()
    finally:
        browser.close()
    return {
        "moves": len(times),
        "roundtrip_ms_median": statistics.median(t["rtt"] for t in times),
        "on_screen_ms_median": statistics.median(t["shown"] for t in times),
        "on_screen_ms_p90": float(np.quantile([t["shown"] for t in times], 0.9)),
        "server_ms_median": statistics.median(t["server"] for t in times),
        "max_goal_error_mm": max(errs),
    }


def main(argv: list[str] | None = None) -> int:
    """Run the viewer benchmark; prints a table (and writes JSON with --out)."""
    ap = argparse.ArgumentParser(prog="benchmarks/viewer.py", description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="duration of the live display run [s]")
    ap.add_argument("--feed-rate", type=float, default=30.0, help="updates/s offered by the fake tracker")
    ap.add_argument("--frames", type=int, default=10, help="frames per block of the overhead run")
    ap.add_argument("--blocks", type=int, default=8, help="blocks with and without the viewer (alternating)")
    ap.add_argument("--work", type=int, default=300, help="particles (poses through FK) per fake tracking frame")
    ap.add_argument("--moves", type=int, default=20, help="slider moves of the posing run")
    ap.add_argument("--out", type=Path, default=None, help="write the numbers as JSON here")
    args = ap.parse_args(argv)
    if find_chromium() is None:
        print(
            "viewer benchmark: no Chromium found (apt-get install chromium, or set HUMIM_CHROMIUM)",
            file=sys.stderr,
        )
        return 1
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        print(f"live display ({args.seconds:g} s, fed at {args.feed_rate:g}/s)...", file=sys.stderr, flush=True)
        live = bench_live(pw, args.seconds, args.feed_rate)
        print("tracker overhead...", file=sys.stderr, flush=True)
        over = bench_overhead(pw, args.frames, args.blocks, args.work)
        print("posing round trip...", file=sys.stderr, flush=True)
        pose = bench_posing(pw, args.moves)
    print(
        f"\nlive view, 640x480 frames, headless Chromium (SwiftShader), viewport {VIEWPORT['width']}x"
        f"{VIEWPORT['height']}:"
    )
    print(
        f"  fed {live['feed_rate']:.1f}/s, sent {live['sent']}, shown {live['shown_per_s']:.1f}/s "
        f"(target >= 10), lag median {1000 * live['lag_median_s']:.0f} ms, "
        f"p90 {1000 * live['lag_p90_s']:.0f} ms, "
        f"max {1000 * live['lag_max_s']:.0f} ms (target < 500)"
    )
    print(
        f"tracker overhead ({args.work} particles per frame): frame {over['frame_ms_without']:.2f} ms without a "
        f"viewer, {over['frame_ms_viewer_no_page']:.2f} ms with one (page elsewhere): "
        f"{100 * over['slowdown_viewer']:+.1f} % (target < 10 %); {over['frame_ms_viewer_local_page']:.2f} ms "
        f"with headless Chromium rendering on this machine too: {100 * over['slowdown_with_local_browser']:+.1f} %; "
        f"update() {over['update_call_ms_median']:.3f} ms per call"
    )
    print(
        f"posing: round trip {pose['roundtrip_ms_median']:.1f} ms "
        f"(server {pose['server_ms_median']:.1f} ms), "
        f"on screen {pose['on_screen_ms_median']:.0f} ms median, {pose['on_screen_ms_p90']:.0f} ms p90 "
        f"(target <= 50); max goal error {pose['max_goal_error_mm']:.2f} mm"
    )
    if args.out:
        args.out.write_text(json.dumps({"live": live, "overhead": over, "posing": pose}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
