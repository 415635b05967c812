"""The viewer in a real browser: headless Chromium (SwiftShader WebGL) driven by Playwright.

Checks pixels of screenshots, not just that a page loaded: the video frame's distinctive colour
and the skeleton's colour must be on screen, the frame must appear upright, and a scripted
slider change on the posing page must move the hand on screen and on the server.
"""

from __future__ import annotations

import io
import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from humim.camera import Camera
from humim.skeleton import Skeleton
from humim.viewer import LiveViewer, ViewerServer
from humim.viewer.browser import CHROMIUM_ARGS, find_chromium, wait_displayed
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


def _open(page: Any, url: str, ready: str, what: str) -> None:
    """Load a page, wait until ``ready`` (JS) holds and its first update is on screen, then two more frames."""
    page.goto(url, timeout=LOAD_TIMEOUT_MS)
    page.wait_for_function(f"window.humim && {ready}", timeout=LOAD_TIMEOUT_MS)
    wait_displayed(page, 1, LOAD_TIMEOUT_MS, what)
    page.wait_for_timeout(250)


def test_pose_page_slider_moves_the_hand(browser: Any) -> None:
    with ViewerServer(port=0, home="/viewer/pose.html") as server:
        session = PosingSession(server, load_skeleton(None))
        sk = session.skeleton
        j = sk.model.frames[sk.frame_id("right_hand")].parentJoint
        node = f"{session.scene.root}/skeleton/j{j}"
        page = browser.new_page(viewport={"width": 1100, "height": 650})
        try:
            _open(page, server.url, "humim.pose && humim.pose.model", "the posing page")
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


# ---------------------------------------------------------------------------- a hostile page in the browser
ATTACK_PAGE = r"""<!DOCTYPE html><html><body><script>
// A page of another site trying what a web page can: a link/<img>, a no-cors POST, a CORS JSON POST
// (preflighted), reading the state, a text/plain form POST, the websocket. `token` is what a leak would give.
const args = new URLSearchParams(location.search);
const base = args.get("viewer"), token = args.get("token") || "";
const tq = token ? `?token=${token}` : "";
const body = JSON.stringify({ name: "left_elbow_flexion", value: 0.3 });
const out = {};
async function run() {
  await new Promise((res) => { const i = new Image(); i.onload = i.onerror = res;
    i.src = `${base}/api/joint?name=left_elbow_flexion&value=0.3${token ? "&token=" + token : ""}`; });
  try { await fetch(`${base}/api/joint${tq}`, { method: "POST", mode: "no-cors", body }); out.nocors = "sent"; }
  catch (e) { out.nocors = "failed"; }
  try { const r = await fetch(`${base}/api/joint`, { method: "POST", body,
          headers: { "Content-Type": "application/json", "X-Humim-Token": token } }); out.cors = r.status; }
  catch (e) { out.cors = "blocked"; }
  try { const r = await fetch(`${base}/api/state${tq}`); out.read = await r.text(); }
  catch (e) { out.read = "blocked"; }
  await new Promise((res) => {
    const f = document.createElement("iframe"); f.name = "sink"; document.body.appendChild(f);
    const form = document.createElement("form");
    form.method = "POST"; form.enctype = "text/plain"; form.target = "sink"; form.action = `${base}/api/joint${tq}`;
    const inp = document.createElement("input");
    inp.name = '{"name": "left_elbow_flexion", "value": 0.3, "pad": "'; inp.value = '"}';
    form.appendChild(inp); document.body.appendChild(form);
    f.onload = () => setTimeout(res, 100); form.submit(); setTimeout(res, 3000);
  });
  out.ws = await new Promise((res) => {
    const ws = new WebSocket(`${base.replace("http:", "ws:")}/${tq}`); let n = 0;
    ws.onmessage = () => { n += 1; }; ws.onopen = () => setTimeout(() => res("open, messages " + n), 500);
    ws.onerror = () => res("error"); setTimeout(() => res("timeout"), 5000);
  });
  window.done = out;
}
run();
</script></body></html>"""


#: Chromium flag turning off its Private Network Access checks (as in browsers that have none).
NO_PRIVATE_NETWORK_CHECKS = (
    "--disable-features=PrivateNetworkAccessSendPreflights,PrivateNetworkAccessRespectPreflightResults,"
    "BlockInsecurePrivateNetworkRequests,LocalNetworkAccessChecks"
)


@pytest.fixture
def attacker_site() -> Iterator[int]:
    """Another site on another loopback port, serving ATTACK_PAGE (what any page on the web can do)."""
    import http.server
    import threading

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            data = ATTACK_PAGE.encode()
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data)

        def log_message(self, *args: Any) -> None:
            pass

    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    t = threading.Thread(target=srv.serve_forever, daemon=True)
    t.start()
    yield srv.server_address[1]
    srv.shutdown()
    srv.server_close()


@pytest.mark.parametrize("leaked", [False, True], ids=["no-token", "leaked-token"])
def test_page_of_another_site_cannot_drive_or_read_the_viewer(browser: Any, attacker_site: int, leaked: bool) -> None:
    """A page on another loopback port tries fetch / img / form / websocket against ``humim pose``: the pose
    stays, nothing is read, and the server's refusal log shows each request arrived and was refused."""
    import urllib.parse

    with ViewerServer(port=0, home="/viewer/pose.html") as server:
        session = PosingSession(server, load_skeleton(None))
        q0 = session.q.copy()
        page = browser.new_page()
        try:
            query = urllib.parse.urlencode({"viewer": server.base_url, "token": server.token if leaked else ""})
            page.goto(f"http://127.0.0.1:{attacker_site}/attack.html?{query}", timeout=LOAD_TIMEOUT_MS)
            page.wait_for_function("window.done", timeout=20000)
            out = page.evaluate("window.done")
        finally:
            page.close()
        refused = list(server.refusals)
    np.testing.assert_array_equal(session.q, q0)
    assert out["read"] == "blocked" and out["cors"] == "blocked", out  # no CORS grant, nothing readable
    assert out["ws"] in ("error", "timeout"), out
    seen = {(method, path) for _, method, path, _ in refused}
    assert ("GET", "/api/joint") in seen  # the <img>
    assert ("POST", "/api/joint") in seen  # the no-cors fetch and the form
    assert ("OPTIONS", "/api/joint") in seen  # the preflight of the JSON POST (never granted)
    assert ("GET", "/") in seen  # the websocket handshake
    reasons = " ".join(r for *_, r in refused)
    assert ("Origin" in reasons and "POST" in reasons) if leaked else "token" in reasons


def test_dns_rebinding_page_is_refused(browser: Any) -> None:
    """DNS rebinding: a page of evil.example whose name then resolves to 127.0.0.1 is same-origin with the
    viewer's port, so the browser lets it read answers - but every one is a 403 naming the Host."""
    with ViewerServer(port=0, home="/viewer/pose.html") as server:
        session = PosingSession(server, load_skeleton(None))
        q0 = session.q.copy()
        port, token = server.port, server.token
        # evil.example resolves to 127.0.0.1. Chromium's own Private Network Access check would already stop
        # a public page reaching loopback; Firefox and Safari have none, so it is off here: the viewer alone
        # must refuse.
        rebound = browser.browser_type.launch(
            executable_path=CHROMIUM,
            headless=True,
            args=[*CHROMIUM_ARGS, "--host-resolver-rules=MAP evil.example 127.0.0.1", NO_PRIVATE_NETWORK_CHECKS],
        )
        try:
            page = rebound.new_page()
            script = f"""<!DOCTYPE html><html><body><script>
              const out = {{}};
              (async () => {{
                for (const p of ["/api/state", "/api/state?token={token}", "/viewer/pose.html", "/static/"]) {{
                  try {{ const r = await fetch(p); out[p] = [r.status, await r.text()]; }}
                  catch (e) {{ out[p] = ["failed", String(e)]; }}
                }}
                try {{ const r = await fetch("/api/joint?token={token}", {{method: "POST",
                        headers: {{"Content-Type": "application/json"}},
                        body: JSON.stringify({{name: "left_elbow_flexion", value: 0.3}})}});
                      out.post = [r.status, await r.text()]; }} catch (e) {{ out.post = ["failed", String(e)]; }}
                out.ws = await new Promise((res) => {{
                  const ws = new WebSocket("ws://evil.example:{port}/?token={token}");
                  ws.onopen = () => res("open"); ws.onerror = () => res("error");
                  setTimeout(() => res("timeout"), 5000);
                }});
                window.done = out;
              }})();
            </script></body></html>"""
            # the first DNS answer: the attacker's server (this route); later requests reach 127.0.0.1
            page.route(
                f"http://evil.example:{port}/attack.html",
                lambda route: route.fulfill(status=200, content_type="text/html", body=script),
            )
            page.goto(f"http://evil.example:{port}/attack.html", timeout=LOAD_TIMEOUT_MS)
            page.wait_for_function("window.done", timeout=20000)
            out = page.evaluate("window.done")
        finally:
            rebound.close()
    np.testing.assert_array_equal(session.q, q0)
    for key in ("/api/state", "/api/state?token=" + token, "/viewer/pose.html", "/static/", "post"):
        status, text = out[key]
        assert status == 403 and f"evil.example:{port}" in text and "Host" in text, (key, out[key])
    assert out["ws"] == "error", out


def test_page_without_its_token_says_so(browser: Any) -> None:
    with ViewerServer(port=0, home="/viewer/pose.html") as server:
        PosingSession(server, load_skeleton(None))
        page = browser.new_page()
        try:
            page.goto(server.base_url + "/viewer/pose.html", timeout=LOAD_TIMEOUT_MS)
            page.wait_for_selector("#humim-banner", timeout=LOAD_TIMEOUT_MS)
            banner = page.inner_text("#humim-banner")
            page.wait_for_function("document.getElementById('status').textContent.startsWith('error')")
            status = page.inner_text("#status")
        finally:
            page.close()
    assert "token" in banner and "token" in status


# ---------------------------------------------------------------------------- humim init: drag a hand onto a pixel
#: Image markers (pixel centre, BGR colour) in the corners, away from the person: they give the image -> screen map.
MARKERS = (((40, 40), (0, 0, 255)), ((600, 40), (0, 255, 0)), ((40, 440), (255, 0, 0)), ((600, 440), (255, 255, 0)))
#: The dropped pixel and the hand's projection after the IK: within this many image pixels.
DROP_TOL_PX = 3.0


def _marker_centroids(shot: np.ndarray) -> np.ndarray:
    """Screen centres (x, y) [CSS px] of the four marker squares: the largest blob of each colour."""
    import cv2

    r, g, b = (shot[..., k].astype(int) for k in range(3))
    masks = [
        (r > 190) & (g < 80) & (b < 80),  # red
        (g > 190) & (r < 80) & (b < 80),  # green
        (b > 190) & (r < 80) & (g < 80),  # blue
        (g > 190) & (b > 190) & (r < 80),  # cyan (the skeleton's markers are yellow, its limbs orange)
    ]
    out = []
    for m in masks:
        n, labels, stats, centroids = cv2.connectedComponentsWithStats(m.astype(np.uint8))
        assert n > 1, "a marker of the video frame is not on screen"
        k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        assert stats[k, cv2.CC_STAT_AREA] > 20, "a marker of the video frame is not on screen"
        out.append(centroids[k] + 0.5)  # pixel i covers [i, i + 1)
    return np.array(out)


def test_init_page_drag_puts_the_hand_on_the_dropped_pixel(browser: Any, tmp_path: Path) -> None:
    """``humim init``'s page: drag the right hand onto a pixel of the video frame; the IK brings the hand's
    projection there, the wheel moves it along its ray without moving it in the image, Save writes an
    init.json that humim.pipeline.initial_pose accepts. The drag's screen points come from the frame's own
    markers as rendered (a homography image -> screen), not from the page's code."""
    import cv2

    from humim.cli.init import default_camera
    from humim.pipeline import initial_pose
    from humim.viewer.posing import ImageView

    sk = load_skeleton(None)
    q0 = sk.rest()
    cam = default_camera(sk, q0, 640, 480)
    img = np.full((480, 640, 3), 110, np.uint8)
    for (u, v), colour in MARKERS:
        img[v - 4 : v + 5, u - 4 : u + 5] = colour
    out_path = tmp_path / "init.json"
    with ViewerServer(port=0, home="/viewer/pose.html") as server:
        session = PosingSession(server, sk, view=ImageView(cam, img, 0, "test"), save_to=out_path)
        page = browser.new_page(viewport={"width": 1100, "height": 650})
        try:
            _open(page, server.url, "humim.pose && humim.pose.view", "the init page")
            H, _ = cv2.findHomography(np.array([m[0] for m in MARKERS], float), _marker_centroids(screenshot(page)))

            def to_screen(uv: np.ndarray) -> tuple[float, float]:
                p = H @ np.r_[uv, 1.0]
                return float(p[0] / p[2]), float(p[1] / p[2])

            # the handles the page draws sit on the handles' pixels (as the rendered frame maps them)
            circles = page.evaluate(
                """() => { const r = humim.viewer.renderer.domElement.getBoundingClientRect();
                   return [...document.querySelectorAll('#overlay circle')].map(
                       c => [r.left + Number(c.getAttribute('cx')), r.top + Number(c.getAttribute('cy'))]); }"""
            )
            handles_uv = cam.project(sk.frame_positions(session.q, list(session.handles.values())))
            assert len(circles) == len(handles_uv) == 5
            for c, uv in zip(circles, handles_uv, strict=True):
                assert np.hypot(*(np.array(c) - to_screen(uv))) < 1.5, (c, to_screen(uv))
            hand0 = cam.project(sk.frame_positions(session.q, ["right_hand"])[0])
            target = hand0 + np.array([-45.0, -70.0])  # up and outwards in the image
            page.mouse.move(*to_screen(hand0))
            page.mouse.down()
            page.mouse.move(*to_screen(target), steps=8)
            page.mouse.up()
            idle = "humim.pose.queue.length === 0 && !humim.pose.inflight"
            page.wait_for_function(idle, timeout=10000)
            pin_uv = session.pins["right_hand"].uv.copy()
            hand1 = cam.project(sk.frame_positions(session.q, ["right_hand"])[0])
            d1 = float(np.linalg.norm(sk.frame_positions(session.q, ["right_hand"])[0] - cam.center))
            # the rendered hand (its keypoint sphere in the three.js scene) is over the dropped pixel
            j = sk.model.frames[sk.frame_id("right_hand")].parentJoint
            drawn = _hand_pixel(page, f"{session.scene.root}/skeleton/j{j}/kp_right_hand")
            # the wheel over the hand: farther along the ray
            page.mouse.move(*to_screen(hand1))
            page.mouse.wheel(0, 120)
            page.wait_for_function(f"humim.pose.state.handles.find(h => h.name === 'right_hand').pin_depth > {d1}")
            page.wait_for_function(idle, timeout=10000)
            p2 = sk.frame_positions(session.q, ["right_hand"])[0]
            page.click("#save")
            page.wait_for_function("humim.pose.saved", timeout=10000)
            errors = page.evaluate("humim.pose.errors")
        finally:
            page.close()
    assert errors == 0
    assert np.linalg.norm(pin_uv - target) < DROP_TOL_PX, (pin_uv, target)  # the page's pixel is the dropped one
    assert np.linalg.norm(hand1 - target) < DROP_TOL_PX, (hand1, target)  # the IK put the hand there
    assert np.hypot(drawn[0] - to_screen(target)[0], drawn[1] - to_screen(target)[1]) < 2 * DROP_TOL_PX
    assert np.linalg.norm(cam.project(p2) - target) < DROP_TOL_PX  # the wheel kept it on its ray...
    assert np.linalg.norm(p2 - cam.center) > d1 + 0.02  # ...and moved it farther
    data = json.loads(out_path.read_text())
    assert set(data) == {"joints"} and list(data["joints"]) == sk.joint_names
    np.testing.assert_allclose(initial_pose(sk, data), session.q, atol=1e-12)


def test_stock_meshcat_page_connects_with_its_token(browser: Any, upper_body: Skeleton) -> None:
    """meshcat's own page (``/static/?token=...``) still connects and gets the scene; without the token it cannot."""
    with LiveViewer(upper_body, None, port=0, print_url=False) as lv:
        page = browser.new_page(viewport=VIEWPORT)
        try:
            page.goto(lv.server.page_url("/static/"), timeout=LOAD_TIMEOUT_MS)
            assert lv.server.wait_clients(1, 20.0, humim=False), "the stock page did not connect"
            page.wait_for_function("viewer.connection.readyState === WebSocket.OPEN", timeout=LOAD_TIMEOUT_MS)
            page.goto(lv.server.base_url + "/static/", timeout=LOAD_TIMEOUT_MS)
            page.wait_for_function("viewer.connection.readyState === WebSocket.CLOSED", timeout=LOAD_TIMEOUT_MS)
        finally:
            page.close()
