"""``humim init``: the first pose by interactive IK through the clip's camera (without a browser).

References: the camera's own projection and rays (a pinned frame must project onto its pixel and
lie on its ray), the documented default camera geometry, the clip contract that
``humim.pipeline.initial_pose`` reads back.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from viewer_http import api_get, api_post, post_ok

from humim.camera import Camera
from humim.cli import main
from humim.cli.init import CHEST_FRACTION, DEFAULT_DISTANCE, default_camera, load_setup, read_frame
from humim.exceptions import ClipError, InvalidParameter
from humim.io import write_scene
from humim.pipeline import initial_pose
from humim.skeleton import Skeleton
from humim.viewer.posing import ImageView, PosingSession
from humim.viewer.server import ViewerServer

#: A pinned frame's projection and its pixel [px]: the IK's 1 mm at 2-3 m is 0.2-0.3 px here.
PIN_TOL_PX = 0.5
#: A pinned frame's distance from its ray [m] (the IK's tolerance).
RAY_TOL_M = 1e-3


@pytest.fixture
def setup(upper_body: Skeleton) -> tuple[Skeleton, Camera, np.ndarray]:
    sk = upper_body.copy()
    cam = default_camera(sk, sk.rest(), 320, 240)
    return sk, cam, np.full((240, 320, 3), 100, np.uint8)


def test_default_camera_geometry(upper_body: Skeleton) -> None:
    """2.5 m in front (+x) of the pelvis, at shoulder height, the chest at the image centre, hfov 60 deg."""
    sk = upper_body
    q = sk.rest()
    cam = default_camera(sk, q, 640, 480)
    pelvis, ls, rs = sk.frame_positions(q, ["pelvis", "left_shoulder", "right_shoulder"])
    shoulder_z = 0.5 * (ls[2] + rs[2])
    np.testing.assert_allclose(cam.center, [pelvis[0] + DEFAULT_DISTANCE, pelvis[1], shoulder_z], atol=1e-12)
    chest = pelvis + [0, 0, CHEST_FRACTION * (shoulder_z - pelvis[2])]
    np.testing.assert_allclose(cam.project(chest), [319.5, 239.5], atol=1e-9)
    assert np.degrees(2 * np.arctan(320 / cam.K[0, 0])) == pytest.approx(60.0)
    # the person faces the camera: the left hand (+y) appears on the image's right, the head above the pelvis
    uv = cam.project(sk.frame_positions(q, ["left_hand", "right_hand", "head", "pelvis"]))
    assert uv[0, 0] > 319.5 > uv[1, 0] and uv[2, 1] < uv[3, 1]


def test_pin_puts_the_frame_on_its_pixel_ray(setup: tuple[Skeleton, Camera, np.ndarray]) -> None:
    sk, cam, img = setup
    with ViewerServer(port=0, home="/viewer/pose.html") as srv:
        session = PosingSession(srv, sk, view=ImageView(cam, img))
        model = api_get(srv, "model")
        assert [h["name"] for h in model["state"]["handles"]] == [
            "head", "left_hand", "right_hand", "left_elbow", "right_elbow"]
        assert model["view"]["width"] == 320 and model["goals"] == []
        rh0 = cam.project(sk.frame_positions(session.q, ["right_hand"])[0])
        target = rh0 + [-20.0, -30.0]
        state = post_ok(srv, "pin", {"handle": "right_hand", "uv": target.tolist()})
        p = sk.frame_positions(session.q, ["right_hand"])[0]
        np.testing.assert_allclose(cam.project(p), target, atol=PIN_TOL_PX)
        o, d = cam.ray(target)
        assert np.linalg.norm(np.cross(p - o, d)) < RAY_TOL_M
        h = next(h for h in state["handles"] if h["name"] == "right_hand")
        assert h["pinned"] and h["error_px"] < PIN_TOL_PX and h["pin_depth"] is None
        # a second handle keeps the first one on its pixel
        lh = cam.project(sk.frame_positions(session.q, ["left_hand"])[0]) + [15.0, -25.0]
        post_ok(srv, "pin", {"handle": "left_hand", "uv": lh.tolist()})
        uv = cam.project(sk.frame_positions(session.q, ["right_hand", "left_hand"]))
        np.testing.assert_allclose(uv, [target, lh], atol=PIN_TOL_PX)
        # depth: an explicit distance along the ray, then a step; the pixel stays
        post_ok(srv, "pin", {"handle": "right_hand", "depth": 2.2})
        p = sk.frame_positions(session.q, ["right_hand"])[0]
        assert np.linalg.norm(p - cam.center) == pytest.approx(2.2, abs=RAY_TOL_M)
        post_ok(srv, "pin", {"handle": "right_hand", "depth_step": -0.1})
        p = sk.frame_positions(session.q, ["right_hand"])[0]
        assert np.linalg.norm(p - cam.center) == pytest.approx(2.1, abs=2 * RAY_TOL_M)
        np.testing.assert_allclose(cam.project(p), target, atol=PIN_TOL_PX)
        assert sk.within_limits(session.q)
        # unpin: the pose stays, the pin goes
        q = session.q.copy()
        state = post_ok(srv, "unpin", {"handle": "right_hand"})
        np.testing.assert_array_equal(session.q, q)
        assert not next(h for h in state["handles"] if h["name"] == "right_hand")["pinned"]
        post_ok(srv, "unpin", {"handle": "*"})
        assert session.pins == {}


@pytest.mark.parametrize(
    ("payload", "word"),
    [
        ({"handle": "tail", "uv": [1, 2]}, "tail"),
        ({"handle": "right_hand", "uv": [1]}, "uv"),
        ({"handle": "right_hand", "uv": [1e9, 0]}, "uv"),
        ({"handle": "right_hand", "uv": ["a", 0]}, "uv"),
        ({"handle": "right_hand", "depth": -1}, "depth"),
        ({"handle": "right_hand", "depth": 1.0, "depth_step": 0.1}, "not both"),
        ({"handle": "right_hand", "depth_step": 100}, "depth_step"),
        ({"handle": None}, "handle"),
    ],
)
def test_bad_pins_get_400_and_change_nothing(setup: tuple[Skeleton, Camera, np.ndarray], payload: dict,
                                             word: str) -> None:
    sk, cam, img = setup
    with ViewerServer(port=0) as srv:
        session = PosingSession(srv, sk, view=ImageView(cam, img))
        q0 = session.q.copy()
        status, out = api_post(srv, "pin", payload)
        assert status == 400 and word in out["error"]
        np.testing.assert_array_equal(session.q, q0)
        assert session.pins == {}


def test_save_writes_the_clip_contract(setup: tuple[Skeleton, Camera, np.ndarray], tmp_path: Path) -> None:
    sk, cam, img = setup
    out = tmp_path / "sub" / "init.json"
    with ViewerServer(port=0) as srv:
        session = PosingSession(srv, sk, view=ImageView(cam, img), save_to=out)
        target = cam.project(sk.frame_positions(session.q, ["head"])[0]) + [10.0, 5.0]
        post_ok(srv, "pin", {"handle": "head", "uv": target.tolist()})
        answer = post_ok(srv, "save", {"path": "/etc/evil"})  # the page cannot choose where
    assert answer["path"] == str(out) and not Path("/etc/evil").exists()
    data = json.loads(out.read_text())
    assert list(data) == ["joints"] and list(data["joints"]) == sk.joint_names
    np.testing.assert_allclose(initial_pose(sk, data), session.q, atol=1e-12)
    assert not list(out.parent.glob(".*.tmp"))  # written atomically


def test_save_is_absent_without_an_output(setup: tuple[Skeleton, Camera, np.ndarray]) -> None:
    sk, cam, img = setup
    with ViewerServer(port=0) as srv:
        PosingSession(srv, sk, view=ImageView(cam, img))
        assert api_post(srv, "save", {})[0] == 404


def test_image_must_match_the_camera(setup: tuple[Skeleton, Camera, np.ndarray]) -> None:
    _, cam, _ = setup
    with pytest.raises(InvalidParameter, match="320x240"):
        ImageView(cam, np.zeros((100, 100, 3), np.uint8))


# ---------------------------------------------------------------------------- reading the inputs
def _frames(folder: Path, n: int, size: tuple[int, int] = (160, 120)) -> Path:
    folder.mkdir(parents=True)
    for i in range(n):
        cv2.imwrite(str(folder / f"{i:04d}.png"), np.full((size[1], size[0], 3), 40 + 50 * i, np.uint8))
    return folder


def test_read_frame_picks_the_frame_and_names_a_missing_one(tmp_path: Path) -> None:
    frames = _frames(tmp_path / "frames", 3)
    assert read_frame(frames, 2)[0, 0, 0] == 140
    with pytest.raises(ClipError, match="has 3 frames, so no frame 3"):
        read_frame(frames, 3)


def test_load_setup_camera_from_scene_json_and_default(tmp_path: Path, upper_body: Skeleton) -> None:
    frames = _frames(tmp_path / "video", 2)
    # no camera: the documented default for the frame's size
    s = load_setup(frames, frame=1)
    assert (s.camera.width, s.camera.height) == (160, 120) and s.frame == 1 and s.image[0, 0, 0] == 90
    np.testing.assert_allclose(s.camera.K, default_camera(upper_body, upper_body.rest(), 160, 120).K)
    assert "default" in s.camera_source
    # --camera scene.json (and --init): that camera and that pose
    cam = Camera.look_at([2.0, 0.5, 0.6], [0.0, 0.0, 0.3], width=160, height=120)
    (tmp_path / "sc").mkdir()
    write_scene(tmp_path / "sc", cam, 10.0)
    init = tmp_path / "start.json"
    init.write_text(json.dumps({"joints": {"right_elbow_flexion": 1.0}}))
    s = load_setup(frames, camera=tmp_path / "sc" / "scene.json", init=init)
    np.testing.assert_allclose(s.camera.R, cam.R)
    assert s.q0[s.skeleton.joint_index("right_elbow_flexion")] == pytest.approx(1.0)


def test_cli_init_prints_its_url_and_names_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    frames = _frames(tmp_path / "video", 2)
    out = tmp_path / "init.json"
    assert main(["init", str(frames), "--out", str(out), "--port", "0", "--seconds", "0.3"]) == 0
    cap = capsys.readouterr()
    assert re.search(r"^http://127\.0\.0\.1:\d+/viewer/pose\.html\?token=[\w-]{20,}$", cap.out, re.M), cap.out
    assert "nothing saved" in cap.err and not out.exists()
    assert main(["init", str(frames), "--frame", "5", "--out", str(out), "--port", "0", "--seconds", "0"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no frame 5" in err[0]
    assert main(["init", str(tmp_path / "nope.mp4"), "--out", str(out)]) == 1
    assert "not found" in capsys.readouterr().err
