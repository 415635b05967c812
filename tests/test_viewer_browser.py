"""The viewer in a real browser: headless Chromium (SwiftShader WebGL) driven by Playwright.

Checks pixels of screenshots, not just that a page loaded: the video frame's distinctive colour
and the skeleton's colour must be on screen, the frame must appear upright, and a scripted
slider change on the posing page must move the hand on screen and on the server.
"""

from __future__ import annotations

import io
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from humim.camera import Camera
from humim.skeleton import Skeleton
from humim.viewer import LiveViewer, ViewerServer
from humim.viewer.browser import find_chromium, launch, wait_displayed
from humim.viewer.posing import PosingSession, load_skeleton

pytestmark = pytest.mark.browser

CHROMIUM = find_chromium()
VIEWPORT = {"width": 800, "height": 500}
#: Page load + first WebGL frame takes 2-4 s on software rendering; 20 s flags a real hang.
LOAD_TIMEOUT_MS = 20000
#: Minimum share of screenshot pixels of the video frame's colour / the skeleton's colour. The
#: plane covers ~10 % and the skeleton ~5 % of the default view; 1 % / 0.5 % fail if either is absent.
MIN_FRAME_SHARE = 0.01
MIN_SKELETON_SHARE = 0.005
#: IK success tolerance [mm].
IK_TOL_MM = 1.0


@pytest.fixture(scope="session")
def browser() -> Iterator[Any]:
    """One Playwright + Chromium for the whole session (Playwright allows one instance per process)."""
    if CHROMIUM is None:
        pytest.skip("no Chromium found (apt-get install chromium, or set HUMIM_CHROMIUM); CI installs it")
    pw_mod = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")
    pw = pw_mod.sync_playwright().start()
    b = launch(pw, CHROMIUM)
    yield b
    b.close()
    pw.stop()


def screenshot(page: Any) -> np.ndarray:
    """RGB uint8 screenshot of the page."""
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB"))


def cyan_mask(rgb: np.ndarray) -> np.ndarray:
    """Pixels of the test frame's cyan (BGR (255, 255, 0)) after JPEG and an unlit material."""
    r, g, b = (rgb[..., k].astype(int) for k in range(3))
    return (r < 70) & (g > 200) & (b > 200)


def red_mask(rgb: np.ndarray) -> np.ndarray:
    r, g, b = (rgb[..., k].astype(int) for k in range(3))
    return (r > 200) & (g < 70) & (b < 70)


def orange_mask(rgb: np.ndarray) -> np.ndarray:
    """Lit skeleton pixels (0xFF8000 under meshcat's lights): red clearly above green above blue."""
    r, g, b = (rgb[..., k].astype(int) for k in range(3))
    return (r > 110) & (r - b > 90) & (g > 0.25 * r) & (g < 0.8 * r) & (r - g > 40)


def test_live_page_shows_skeleton_and_video_frame(browser: Any, upper_body: Skeleton, tmp_path: Path) -> None:
    cam = Camera.look_at([2.5, 0.3, 0.7], [0.2, 0.0, 0.4])
    img = np.zeros((480, 640, 3), np.uint8)
    img[:] = (255, 255, 0)  # cyan (BGR)
    img[40:160, 60:260] = (0, 0, 255)  # red patch in the image's top-left corner
    with LiveViewer(upper_body, cam, port=0, print_url=False) as lv:
        page = browser.new_page(viewport=VIEWPORT)
        try:
            page.goto(lv.url, timeout=LOAD_TIMEOUT_MS)
            page.wait_for_function("window.humim && window.humim.connected", timeout=LOAD_TIMEOUT_MS)
            lv.update(img, upper_body.rest(), goals={"right_hand": [0.4, -0.3, 0.3]})
            wait_displayed(page, 1, LOAD_TIMEOUT_MS, "the live update")
            shot = screenshot(page)
        finally:
            page.close()
    n = shot.shape[0] * shot.shape[1]
    cyan, red, orange = cyan_mask(shot), red_mask(shot), orange_mask(shot)
    assert cyan.sum() > MIN_FRAME_SHARE * n, f"video frame not visible: {cyan.sum()} cyan pixels"
    assert orange.sum() > MIN_SKELETON_SHARE * n, f"skeleton not visible: {orange.sum()} orange pixels"
    # upright, not mirrored: the red patch sits in the upper-left part of the frame's bounding box
    ys, xs = np.nonzero(cyan)
    inside = np.zeros_like(red)
    inside[ys.min() : ys.max() + 1, xs.min() : xs.max() + 1] = True
    ry, rx = np.nonzero(red & inside)  # (dark orange skeleton edges may pass as red elsewhere)
    assert len(rx) > 50, "red patch of the frame not visible"
    assert rx.mean() < 0.5 * (xs.min() + xs.max()) and ry.mean() < 0.5 * (ys.min() + ys.max())
    # the skeleton is beside the frame (left of it, as seen from the camera's side)
    oy, ox = np.nonzero(orange)
    assert np.median(ox) < xs.min() + 0.25 * (xs.max() - xs.min())


def _hand_pixel(page: Any, path: str) -> tuple[float, float]:
    """Screen position (px) of a scene node, projected with the page's own three.js camera."""
    return tuple(
        page.evaluate(
            """(path) => {
            const v = humim.viewer;
            const obj = v.scene_tree.find(path.split('/').filter(s => s)).object;
            const p = obj.position.clone();
            obj.getWorldPosition(p);
            p.project(v.camera);
            const r = v.renderer.domElement.getBoundingClientRect();
            return [r.left + (p.x + 1) / 2 * r.width, r.top + (1 - p.y) / 2 * r.height];
        }""",
            path,
        )
    )


def test_pose_page_slider_moves_the_hand(browser: Any) -> None:
    with ViewerServer(port=0, home="/viewer/pose.html") as server:
        session = PosingSession(server, load_skeleton(None))
        sk = session.skeleton
        j = sk.model.frames[sk.frame_id("right_hand")].parentJoint
        node = f"{session.scene.root}/skeleton/j{j}"
        page = browser.new_page(viewport={"width": 1100, "height": 650})
        try:
            page.goto(server.url, timeout=LOAD_TIMEOUT_MS)
            page.wait_for_function("window.humim && humim.pose && humim.pose.model", timeout=LOAD_TIMEOUT_MS)
            wait_displayed(page, 1, LOAD_TIMEOUT_MS, "the posing page")
            page.wait_for_timeout(200)
            before = screenshot(page)
            px0 = _hand_pixel(page, node)
            q0 = session.q.copy()
            x0 = session.goals["right_hand"].target[0]
            t0 = time.perf_counter()
            page.evaluate(
                """(v) => { const s = document.querySelector('#goal-right_hand .ax2');
                                      s.value = v; s.dispatchEvent(new Event('input')); }""",
                float(session.goals["right_hand"].target[2] + 0.2),
            )
            try:
                page.wait_for_function(
                    "humim.pose.times.length > 0 && humim.pose.times[0].shown !== null", timeout=10000
                )
            except Exception as e:
                raise AssertionError(
                    f"the slider change was not shown within 10 s: {page.evaluate('humim.pose')}"
                ) from e
            elapsed = time.perf_counter() - t0
            page.wait_for_timeout(100)
            after = screenshot(page)
            px1 = _hand_pixel(page, node)
            status = page.inner_text("#status")
        finally:
            page.close()
    assert np.abs(session.q - q0).max() > 0.05, "the server's q did not change"
    errs = session.errors()
    assert errs["right_hand"] * 1000 < IK_TOL_MM, errs
    assert session.goals["right_hand"].target[0] == pytest.approx(x0)  # only z was moved
    assert "round trip" in status
    assert np.hypot(px1[0] - px0[0], px1[1] - px0[1]) > 10, "the hand did not move on screen"
    # the screenshots differ around the hand's old and new positions
    h, w = before.shape[:2]
    for x, y in (px0, px1):
        ys, xs = (
            slice(max(0, int(y) - 20), min(h, int(y) + 20)),
            slice(max(0, int(x) - 20), min(w, int(x) + 20)),
        )
        diff = np.abs(before[ys, xs].astype(int) - after[ys, xs].astype(int)).sum(axis=2)
        assert (diff > 60).sum() > 30, f"no visible change near the hand at {x:.0f}, {y:.0f}"
    assert elapsed < 10


def test_play_page_plays_frames_in_sync(browser: Any, upper_body: Skeleton, tmp_path: Path) -> None:
    """Play runs to the last frame; the frame on screen is the one whose skeleton the server sent."""
    import cv2

    from humim.export import PoseTrack, write_poses
    from humim.io import write_scene
    from humim.viewer.playback import PlaybackSession, load_playback

    n = 6
    colours = [(255, 255, 0), (0, 0, 255), (0, 255, 0), (255, 0, 0), (255, 255, 0), (0, 255, 255)]  # BGR
    clip = tmp_path / "clip"
    (clip / "frames").mkdir(parents=True)
    cam = Camera.look_at([2.5, 0.3, 0.7], [0.2, 0.0, 0.4], width=160, height=120)
    write_scene(clip, cam, 10.0)
    for i in range(n):
        cv2.imwrite(str(clip / "frames" / f"{i:04d}.png"), np.full((120, 160, 3), colours[i], np.uint8))
    q = np.tile(upper_body.rest(), (n, 1))
    q[:, upper_body.joint_index("right_shoulder_flexion")] += np.linspace(0, 1.0, n)
    kp = np.stack([upper_body.keypoint_positions(qi) for qi in q])
    write_poses(
        tmp_path / "res" / "poses.csv",
        PoseTrack(upper_body.joint_names, list(upper_body.keypoints), np.arange(n), np.arange(n) / 10, q, kp),
    )
    data = load_playback(tmp_path / "res", clip)
    with ViewerServer(port=0, home="/viewer/play.html") as server:
        session = PlaybackSession(server, data)
        page = browser.new_page(viewport=VIEWPORT)
        try:
            page.goto(server.url, timeout=LOAD_TIMEOUT_MS)
            page.wait_for_function("window.humim && humim.play && humim.play.info", timeout=LOAD_TIMEOUT_MS)
            wait_displayed(page, 1, LOAD_TIMEOUT_MS, "the playback page")
            page.click("#play")
            try:
                page.wait_for_function(f"humim.play.shown === {n - 1} && !humim.play.playing", timeout=10000)
            except Exception as e:
                state = page.evaluate(
                    "JSON.stringify({play: humim.play, lastSeq: humim.lastSeq, shown: humim.displayed})"
                )
                raise AssertionError(f"playback did not reach the last frame in 10 s: {state}") from e
            shot = screenshot(page)
            label = page.inner_text("#label")
        finally:
            page.close()
    assert session.index == n - 1
    assert f"({n}/{n})" in label
    # the last frame is yellow (BGR (0, 255, 255)); the first one (cyan) must be gone
    r, g, b = (shot[..., k].astype(int) for k in range(3))
    yellow = (r > 200) & (g > 200) & (b < 70)
    assert yellow.sum() > MIN_FRAME_SHARE * r.size, "the last frame is not on screen"
    assert cyan_mask(shot).sum() < 0.1 * yellow.sum(), "an old frame is still on screen"
