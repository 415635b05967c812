"""The viewer with several cameras: every camera's frustum at its pose and its frame on a plane beside the skeleton
(scene, live viewer, playback of a multi-camera result)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import umsgpack
from viewer_http import api_get, post_ok

from humim.camera import Camera
from humim.exceptions import InvalidParameter
from humim.skeleton import Skeleton
from humim.viewer import LiveViewer, SkeletonScene, ViewerServer
from humim.viewer.scene import pixel_to_plane

TARGET = np.array([0.0, 0.0, 0.4])


def _cameras() -> list[Camera]:
    """front (640x480), 45 deg to the left (320x240), and the left side (480x640 portrait)."""
    out = []
    for az, (w, h) in ((0.0, (640, 480)), (45.0, (320, 240)), (90.0, (480, 640))):
        a = np.radians(az)
        out.append(Camera.look_at(TARGET + 2.2 * np.array([np.cos(a), np.sin(a), 0.0]) + [0, 0, 0.3], TARGET,
                                  width=w, height=h, hfov_deg=60))
    return out


def test_every_camera_gets_a_frustum_and_an_upright_plane_in_a_row(upper_body: Skeleton) -> None:
    """The further cameras' planes have their own aspect, the first plane's height and orientation, stand in a row
    beside it toward the first camera's right without overlapping it (seen from the first camera), and their
    frustums and frames are in the setup commands; frame_command(view=i) replaces plane i's image."""
    cams = _cameras()
    scene = SkeletonScene(upper_body, cams[0], cameras=cams[1:])
    assert len(scene.extra_planes) == 2
    right = cams[0].R[0]
    edges = [(scene.T_world_plane[:3, 3] @ right - scene.plane_w / 2, scene.T_world_plane[:3, 3] @ right
              + scene.plane_w / 2)]
    for cam, (T, w, h) in zip(cams[1:], scene.extra_planes, strict=True):
        assert w / h == pytest.approx(cam.width / cam.height) and h == pytest.approx(scene.plane_h)
        np.testing.assert_allclose(T[:3, :3], scene.T_world_plane[:3, :3], atol=1e-12)
        c = T[:3, 3] @ right
        edges.append((c - w / 2, c + w / 2))
    for (_, hi), (lo, _) in zip(edges[:-1], edges[1:], strict=True):
        assert lo > hi  # each plane to the right of the previous one, with a gap
    # the second plane's pixels are upright as the first camera sees them
    T, w, h = scene.extra_planes[0]
    tl, br = (np.c_[pixel_to_plane(np.array([[0.0, 0.0], [319.0, 239.0]]), 320, 240, w, h), np.ones(2)] @ T.T)[:, :3]
    (u0, v0), (u1, v1) = cams[0].project(np.stack([tl, br]))
    assert u0 < u1 and v0 < v1
    setup = scene.setup_commands()
    paths = {c.get("path") for c in setup}
    for i in (1, 2):
        assert f"{scene.root}/camera{i}/frustum" in paths and f"{scene.root}/frame{i}/image" in paths
    cmd = scene.frame_command(np.zeros((240, 320, 3), np.uint8), view=1)
    assert cmd["path"] == f"{scene.root}/frame1/image"
    assert cmd["object"]["geometries"][0]["width"] == pytest.approx(w)
    umsgpack.packb(cmd)
    with pytest.raises(InvalidParameter, match="view 3"):
        scene.frame_command(np.zeros((4, 4, 3), np.uint8), view=3)
    with pytest.raises(InvalidParameter, match="first camera"):
        SkeletonScene(upper_body, None, cameras=cams[1:])


def test_live_viewer_sends_every_cameras_frame(upper_body: Skeleton) -> None:
    """LiveViewer(cameras=...).update(image, q, images=[...]) puts the further frames into the update; a missing
    one keeps its plane; more images than cameras is an error."""
    cams = _cameras()
    with LiveViewer(upper_body, cams[0], cameras=cams[1:], port=0, print_url=False) as lv:
        img = np.zeros((480, 640, 3), np.uint8)
        lv.update(img, upper_body.rest(), images=[np.zeros((240, 320, 3), np.uint8), None])
        with lv._cond:
            item = lv._latest
        assert item is not None and item[6][0] is not None and item[6][1] is None
        with pytest.raises(InvalidParameter, match="3 further images for 2 further cameras"):
            lv.update(img, upper_body.rest(), images=[None, None, None])


def test_playback_of_a_multi_camera_result_shows_its_views(tmp_path: Path, upper_body: Skeleton) -> None:
    """humim view RESULT CLIP of a result tracked with two of a clip's three cameras: the main plane is the first
    view's, the other view's frames are decoded and pushed with each row."""
    from humim.export import PoseTrack, write_json, write_poses
    from humim.viewer.playback import PlaybackSession, load_playback

    cams = _cameras()
    names = ("front", "left45", "left")
    clip = tmp_path / "clip"
    scene = {"cameras": {n: c.to_json() for n, c in zip(names, cams, strict=True)}, "fps": 10.0}
    clip.mkdir()
    (clip / "scene.json").write_text(json.dumps(scene))
    n = 3
    for name, c in zip(names, cams, strict=True):
        d = clip / "frames" / name
        d.mkdir(parents=True)
        for i in range(n):
            cv2.imwrite(str(d / f"{i:04d}.png"), np.full((c.height, c.width, 3), 60 + 30 * i, np.uint8))
    sk = upper_body
    q = np.tile(sk.rest(), (n, 1))
    kp = np.stack([sk.keypoint_positions(qi) for qi in q])
    res = tmp_path / "result"
    write_poses(res / "poses.csv", PoseTrack(sk.joint_names, list(sk.keypoints), np.arange(n), np.arange(n) / 10.0,
                                             q, kp))
    write_json(res / "summary.json", {"complete": True, "frames_done": n, "frames_total": n,
                                      "views": {"names": ["left", "front"]}})
    data = load_playback(res, clip)
    assert data.camera.width == 480 and [c.width for c in data.cameras] == [640]  # left first, then front
    assert len(data.extra_jpeg) == 1 and all(j is not None for j in data.extra_jpeg[0])
    with ViewerServer(port=0, home="/viewer/play.html") as srv:
        session = PlaybackSession(srv, data)
        assert api_get(srv, "clip")["n"] == n
        post_ok(srv, "frame", {"index": 2})
        assert len(session.scene.extra_planes) == 1
