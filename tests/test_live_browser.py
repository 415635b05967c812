"""``humim live``'s page in headless Chromium: the therapist's and the patient's views show the angles and the
repetition count as they happen; the page steers the exercise, ends the session, and closing it ends it too."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_live import abduction_poses

from humim.camera import Camera
from humim.io import read_image
from humim.live import LiveFeedback, LiveSession, LiveSettings, open_session_viewer
from humim.skeleton import Skeleton
from humim.synth import SynthSettings, make_clip
from humim.viewer.browser import wait_displayed

pytestmark = pytest.mark.browser

LOAD_TIMEOUT_MS = 20000
VIEWPORT = {"width": 1280, "height": 720}


def test_live_page_shows_angles_and_the_count(browser: Any, upper_body: Skeleton) -> None:
    """Three right-shoulder abductions fed at 30 updates/s: on screen, the patient's count is 3, its big number
    is the angle of the last frame, and the therapist's table has every angle with its count; the exercise
    chosen in the page is followed; a bad choice is refused with its reason; End session calls stop."""
    cam = Camera.look_at([2.5, 0.3, 0.7], [0.2, 0.0, 0.4], width=320, height=240)
    fb = LiveFeedback(upper_body)
    stopped: list[str] = []
    t, q = abduction_poses(upper_body, 3, 15.0)
    img = np.full((240, 320, 3), 90, np.uint8)
    viewer = open_session_viewer(upper_body, cam, fb, stop=stopped.append, port=0, source="test", fps=15.0)
    page = browser.new_page(viewport=VIEWPORT)
    try:
        page.goto(viewer.url, timeout=LOAD_TIMEOUT_MS)
        page.wait_for_function("window.humim && humim.connected && humim.live", timeout=LOAD_TIMEOUT_MS)
        page.wait_for_function("document.querySelectorAll('#angles tbody tr').length > 0", timeout=LOAD_TIMEOUT_MS)
        for i, (ti, qi) in enumerate(zip(t, q, strict=True)):
            fb.add(float(ti), qi)
            if i == len(t) - 1:
                fb.finish()
            info = fb.info()
            info.update(frame=i, time=float(ti), stats={"received": i + 1, "tracked": i + 1, "dropped": 0,
                                                        "dropped_percent": 0.0, "fps": 15.0})
            viewer.update(img, qi, info=info)
            time.sleep(1 / 30)
        assert viewer.flush(10.0)
        last = len(t) - 1
        page.wait_for_function(f"humim.live.last && humim.live.last.frame === {last}", timeout=LOAD_TIMEOUT_MS)
        shown = page.evaluate("humim.live.shown")
        patient = {k: page.inner_text(f"#p-{k}") for k in ("exercise", "value", "count")}
        rows = page.evaluate("""() => Object.fromEntries([...document.querySelectorAll('#angles tbody tr')].map(
            (tr) => [tr.id.slice(4), [...tr.querySelectorAll('td')].map((td) => td.textContent)]))""")
        count_box = page.eval_on_selector("#p-count", "(e) => e.getBoundingClientRect().height")
        frame_px = page.evaluate("""() => { const c = document.getElementById('frame-view');
            return [c.width, c.height, ...c.getContext('2d').getImageData(c.width / 2, c.height / 2, 1, 1).data]; }""")
        # the therapist picks the exercise and its target in the page
        page.select_option("#exercise-angle", "left_elbow_flexion")
        page.fill("#target-lo", "10")
        page.fill("#target-hi", "40")
        page.click("#apply")
        page.wait_for_function("document.getElementById('control-status').textContent.includes('left_elbow')")
        refused = page.evaluate("api('exercise', {angle: 'elbow'}).then(() => 'accepted', (e) => e.message)")
        page.click("#end")
        page.wait_for_function("document.getElementById('control-status').textContent.startsWith('ending')")
    finally:
        page.close()
        viewer.close()
    value = fb.current["right_shoulder_abduction"]
    assert patient == {"exercise": "right shoulder abduction", "value": f"{round(value)}°", "count": "3"}
    assert shown > 10  # updates drawn as they came, not only the last
    assert count_box > 80  # large: the patient reads it from a distance (viewport 720 px high)
    # the therapist's 2-D view shows the frame (grey 90, through JPEG) at its own size
    assert frame_px[:2] == [320, 240] and all(abs(v - 90) <= 3 for v in frame_px[2:5]), frame_px
    assert set(rows) == set(fb.names)
    label, now, lo, hi, reps = rows["right_shoulder_abduction"]
    assert (label, reps) == ("right shoulder abduction", "3")
    assert lo == f"{round(min(fb.values['right_shoulder_abduction']))}°"
    assert hi == f"{round(max(fb.values['right_shoulder_abduction']))}°"
    assert all(r[1].endswith("°") or r[1] == "–" for r in rows.values())
    assert fb.exercise.angle == "left_elbow_flexion" and fb.exercise.target == (10.0, 40.0)
    assert "unknown exercise angle 'elbow'" in refused
    assert stopped == ["ended from the page"]


@pytest.mark.slow
def test_closing_the_page_ends_the_session(browser: Any, tmp_path_factory: pytest.TempPathFactory) -> None:
    """A --realtime session of a 12 s clip with the page open: closing the page ends it within the grace time,
    well before the video's end, with the result written."""
    clip = make_clip(tmp_path_factory.mktemp("live_page") / "clip",
                     SynthSettings(seconds=12.0, fps=15, width=320, height=240, motion="shoulder_abduction", seed=5),
                     progress=False)
    ready = threading.Event()
    urls: list[str] = []

    def on_viewer(v: Any) -> None:
        urls.append(v.url)
        ready.set()

    settings = LiveSettings(realtime=True, port=0, detect=False, close_grace=1.0, progress=False,
                            background=read_image(clip / "background.png")[0])
    session = LiveSession(clip / "video.mp4", tmp_path_factory.mktemp("live_page") / "res",
                          camera=str(clip / "scene.json"), init=clip / "init.json", settings=settings,
                          on_viewer=on_viewer)
    result: dict[str, Any] = {}
    th = threading.Thread(target=lambda: result.update(session.run()))
    th.start()
    try:
        assert ready.wait(60), "the page never came up"
        page = browser.new_page(viewport=VIEWPORT)
        page.goto(urls[0], timeout=LOAD_TIMEOUT_MS)
        wait_displayed(page, 2, LOAD_TIMEOUT_MS, "the live session")
        page.close()
        t_closed = time.monotonic()
        th.join(30)
        ended_in = time.monotonic() - t_closed
    finally:
        session.stop("test over")
        th.join(30)
    assert result["live"]["ended_by"] == "the page was closed"
    assert ended_in < 1.0 + 3.0
    assert result["frames_received"] < 12 * 15 and result["complete"]
    out = Path(result["out"])
    assert (out / "poses.csv").is_file() and len((out / "poses.csv").read_text().splitlines()) == \
        1 + result["frames_tracked"]
