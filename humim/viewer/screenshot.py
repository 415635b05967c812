"""Screenshot of the live viewer in headless Chromium (regenerates ``docs/viewer.png``).

``python -m humim.viewer.screenshot [OUT.png] [--width W --height H]``: the default skeleton in a
bent pose (orange), a ground-truth pose (green), hand goals (magenta) and the camera's frustum,
beside a 640x480 frame drawn from the camera (the truth's limbs projected onto a gradient).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from ..camera import Camera
from ..skeleton import Skeleton
from .browser import find_chromium, launch, wait_displayed
from .live import LiveViewer
from .scene import SceneStyle


def synthetic_frame(sk: Skeleton, cam: Camera, q: np.ndarray) -> np.ndarray:
    """A BGR frame with the skeleton's capsules at q projected by the camera (far limbs first)."""
    import cv2

    img = np.empty((cam.height, cam.width, 3), np.uint8)
    img[:] = np.linspace(70, 150, cam.height, dtype=np.uint8)[:, None, None]
    A, B, r = sk.copy().limb_segments(q)
    order = np.argsort(-cam.depth(0.5 * (A + B)))
    f = cam.K[0, 0]
    for i in order:
        a, b = cam.project(np.stack([A[i], B[i]]))
        w = max(2, int(2 * f * r[i] / max(cam.depth(0.5 * (A[i] + B[i])), 0.1)))
        cv2.line(img, tuple(int(v) for v in a), tuple(int(v) for v in b), (60, 110, 200), w, cv2.LINE_AA)
    return img


def main(argv: list[str] | None = None) -> int:
    """Write the screenshot; returns 0, or 1 without a Chromium."""
    ap = argparse.ArgumentParser(prog="python -m humim.viewer.screenshot", description=__doc__.split("\n")[0])
    ap.add_argument("out", nargs="?", type=Path, default=Path("docs/viewer.png"))
    ap.add_argument("--width", type=int, default=1100)
    ap.add_argument("--height", type=int, default=640)
    args = ap.parse_args(argv)
    if find_chromium() is None:
        print("no Chromium found (apt-get install chromium, or set HUMIM_CHROMIUM)", file=sys.stderr)
        return 1
    from playwright.sync_api import sync_playwright

    sk = Skeleton.default()
    cam = Camera.look_at([2.5, 0.3, 0.7], [0.2, 0.0, 0.4])
    q = sk.rest()
    for name, dv in (
        ("right_shoulder_flexion", 0.7),
        ("right_elbow_flexion", 0.3),
        ("left_shoulder_abduction", 0.4),
        ("neck_rotation", 0.3),
        ("lumbar_flexion", 0.1),
    ):
        q[sk.joint_index(name)] += dv
    truth = q.copy()
    truth[sk.joint_index("right_shoulder_flexion")] += 0.15
    goals = dict(zip(("left_hand", "right_hand"), sk.frame_positions(truth, ["left_hand", "right_hand"]), strict=True))
    with (
        LiveViewer(
            sk,
            cam,
            port=0,
            print_url=False,
            style=SceneStyle(fit_camera=True, view_azimuth_deg=-28, view_elevation_deg=28),
        ) as lv,
        sync_playwright() as pw,
    ):
        browser = launch(pw)
        page = browser.new_page(viewport={"width": args.width, "height": args.height})
        page.goto(lv.server.page_url(lv.server.home, bg=1, aa=1))
        page.wait_for_function("window.humim && humim.connected", timeout=20000)
        lv.update(synthetic_frame(sk, cam, truth), q, goals=goals, truth_q=truth)
        wait_displayed(page, 1, 20000, "the screenshot scene")
        page.wait_for_timeout(300)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(args.out))
        browser.close()
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
