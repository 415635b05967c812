"""Viewer without a browser: axes conventions, scene layout, loopback server, shutdown, protocol, sessions.

References are independent of the code under test: the camera's own projection, the skeleton's
own capsule end points, the rotation meshcat's JavaScript applies (read from its bundle), the
operating system's view of sockets, threads and child processes.
"""

from __future__ import annotations

import asyncio
import json
import re
import socket
import struct
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import psutil
import pytest
import umsgpack
from helpers import URDF_DIR
from viewer_http import api_get, api_post, post_ok, ws_url

from humim.camera import Camera
from humim.exceptions import InvalidParameter
from humim.skeleton import Skeleton
from humim.viewer import LiveViewer, SkeletonScene, ViewerServer
from humim.viewer.posing import PosingSession, UrdfChoices, load_skeleton, parse_end_effectors
from humim.viewer.scene import (
    R_CV_GL,
    image_plane_pose,
    pixel_to_plane,
    rotation_between,
    scene_to_threejs,
)
from humim.viewer.server import meshcat_assets_dir

#: Exact geometry in float64 (a few rounding steps through 4x4 products).
GEOM_TOL = 1e-9
#: Pixel round trip through a plane and back through the projection [px].
PIXEL_TOL = 1e-6
#: IK success tolerance [mm] (IKOptions.tol = 1 mm).
IK_TOL_MM = 1.0
#: Generous bound on the posing round trip on a loaded 2-core machine [s]; benchmarks/viewer.py measures it.
POSE_RTT_BOUND = 0.5


@pytest.fixture
def camera() -> Camera:
    # off-axis principal point and unequal focal lengths so that a wrong axis or centre shows
    cam = Camera.look_at([2.4, 0.5, 0.9], [0.2, 0.0, 0.4], width=640, height=480, hfov_deg=55)
    K = cam.K.copy()
    K[1, 1] *= 1.1
    K[0, 2] += 17.0
    K[1, 2] -= 9.0
    return Camera(K, cam.R, cam.t, 640, 480)


# ---------------------------------------------------------------------------- axes conventions
def test_image_plane_pixels_project_back_to_themselves(camera: Camera) -> None:
    """A pixel placed on the frustum's image plane (OpenCV -> three.js plane axes) projects to itself."""
    T, w, h = image_plane_pose(camera, 0.7)
    uv = np.array([[0.0, 0.0], [639.0, 0.0], [0.0, 479.0], [320.5, 100.25], [17.0, 400.0]])
    local = pixel_to_plane(uv, camera.width, camera.height, w, h)
    world = (np.c_[local, np.ones(len(uv))] @ T.T)[:, :3]
    np.testing.assert_allclose(camera.project(world), uv, atol=PIXEL_TOL)
    np.testing.assert_allclose(camera.depth(world), 0.7, atol=GEOM_TOL)


def test_known_world_point_lies_on_its_pixel_ray(camera: Camera) -> None:
    """A known world point, its pixel on the image plane and the optical centre are collinear."""
    X = np.array([0.3, -0.1, 0.5])
    uv = camera.project(X)
    T, w, h = image_plane_pose(camera, 0.5)
    p = T @ np.r_[pixel_to_plane(uv, camera.width, camera.height, w, h), 1.0]
    a, b = p[:3] - camera.center, X - camera.center
    assert np.linalg.norm(np.cross(a, b)) / (np.linalg.norm(a) * np.linalg.norm(b)) < GEOM_TOL
    assert a @ b > 0  # in front of the camera, not behind


def test_cv_to_gl_axes() -> None:
    """OpenCV (x right, y down, z forward) -> three.js camera/plane (x right, y up, z towards the viewer)."""
    np.testing.assert_array_equal(R_CV_GL @ [1, 0, 0], [1, 0, 0])
    np.testing.assert_array_equal(R_CV_GL @ [0, 1, 0], [0, -1, 0])  # image down = plane -y
    np.testing.assert_array_equal(R_CV_GL @ [0, 0, 1], [0, 0, -1])  # looking direction = -z
    assert np.linalg.det(R_CV_GL) == pytest.approx(1.0)


def test_scene_to_threejs_matches_meshcat_rotation() -> None:
    """meshcat's JS rotates its scene by rotateX(-pi/2): scene (x, y, z) is drawn at three.js (x, z, -y)."""
    bundle = (meshcat_assets_dir() / "main.min.js").read_text(errors="replace")
    assert re.search(r"rotateX\(-Math\.PI/2\)", bundle), "meshcat's scene rotation changed: revisit scene.py"
    c, s = np.cos(-np.pi / 2), np.sin(-np.pi / 2)
    Rx = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    p = np.array([[1.0, 2.0, 3.0], [-0.5, 0.25, 4.0]])
    np.testing.assert_allclose(scene_to_threejs(p), p @ Rx.T, atol=GEOM_TOL)
    np.testing.assert_allclose(scene_to_threejs([0.0, 0.0, 1.0]), [0.0, 1.0, 0.0], atol=GEOM_TOL)  # z up -> y up


def test_rotation_between(rng: np.random.Generator) -> None:
    for _ in range(20):
        a, b = rng.normal(size=3), rng.normal(size=3)
        R = rotation_between(a, b)
        np.testing.assert_allclose(R @ (a / np.linalg.norm(a)), b / np.linalg.norm(b), atol=GEOM_TOL)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=GEOM_TOL)
    R = rotation_between([0, 0, 1.0], [0, 0, -1.0])  # half turn
    np.testing.assert_allclose(R @ [0, 0, 1.0], [0, 0, -1.0], atol=GEOM_TOL)
    assert np.linalg.det(R) == pytest.approx(1.0)


# ---------------------------------------------------------------------------- scene layout
def _matrix(cmd: dict) -> np.ndarray:
    return np.array(cmd["matrix"], dtype=float).reshape(4, 4).T  # meshcat sends column-major


def test_scene_nodes_reproduce_the_skeleton_limbs(upper_body: Skeleton, rng: np.random.Generator) -> None:
    """Node transform (oMi) x static child placement = the limb capsules of Skeleton.limb_segments."""
    scene = SkeletonScene(upper_body)
    setup = {c["path"]: c for c in scene.setup_commands() if c["type"] == "set_transform"}
    sk = upper_body.copy()
    for _ in range(3):
        q = sk.random(rng)
        nodes = {c["path"]: _matrix(c) for c in scene.pose_commands(q)}
        A, B, r = sk.limb_segments(q)
        for i, limb in enumerate(sk.limbs):
            j = sk.model.frames[sk.frame_id(limb.frame)].parentJoint
            base = f"{scene.root}/skeleton/j{j}"
            T_cap0 = nodes[base] @ _matrix(setup[f"{base}/cap0_{limb.name}"])
            T_cap1 = nodes[base] @ _matrix(setup[f"{base}/cap1_{limb.name}"])
            np.testing.assert_allclose(T_cap0[:3, 3], A[i], atol=GEOM_TOL, err_msg=limb.name)
            np.testing.assert_allclose(T_cap1[:3, 3], B[i], atol=GEOM_TOL, err_msg=limb.name)
            if np.linalg.norm(B[i] - A[i]) > 1e-6:  # the cylinder's y axis runs from A to B
                T_cyl = nodes[base] @ _matrix(setup[f"{base}/limb_{limb.name}"])
                np.testing.assert_allclose(T_cyl[:3, 3], 0.5 * (A[i] + B[i]), atol=GEOM_TOL)
                d = (B[i] - A[i]) / np.linalg.norm(B[i] - A[i])
                np.testing.assert_allclose(T_cyl[:3, 1], d, atol=1e-7)


def test_keypoint_spheres_sit_on_the_keypoints(upper_body: Skeleton, rng: np.random.Generator) -> None:
    scene = SkeletonScene(upper_body)
    setup = {c["path"]: c for c in scene.setup_commands() if c["type"] == "set_transform"}
    q = upper_body.random(rng)
    nodes = {c["path"]: _matrix(c) for c in scene.pose_commands(q)}
    sk = upper_body.copy()
    P = sk.keypoint_positions(q)
    for k, (name, frame) in enumerate(sk.keypoints.items()):
        j = sk.model.frames[sk.frame_id(frame)].parentJoint
        base = f"{scene.root}/skeleton/j{j}"
        np.testing.assert_allclose((nodes[base] @ _matrix(setup[f"{base}/kp_{name}"]))[:3, 3], P[k], atol=GEOM_TOL)


def test_video_plane_is_upright_beside_the_skeleton(upper_body: Skeleton, camera: Camera) -> None:
    """The plane faces the camera, image top-left appears top-left from the camera, and it is centred away."""
    scene = SkeletonScene(upper_body, camera)
    T = scene.T_world_plane
    w, h = scene.plane_w, scene.plane_h
    assert w / h == pytest.approx(camera.width / camera.height)
    np.testing.assert_allclose(T[:3, 2], -camera.axis, atol=GEOM_TOL)  # normal towards the camera
    corners = pixel_to_plane(np.array([[0.0, 0.0], [639.0, 479.0]]), 640, 480, w, h)
    tl, br = (np.c_[corners, np.ones(2)] @ T.T)[:, :3]
    (u_tl, v_tl), (u_br, v_br) = camera.project(np.stack([tl, br]))
    assert u_tl < u_br and v_tl < v_br  # not mirrored, not upside down
    # content centred for meshcat's fixed orbit target, up axis = +z
    np.testing.assert_allclose(scene.T_scene_world[:3, :3] @ upper_body.up, [0, 0, 1], atol=GEOM_TOL)
    np.testing.assert_allclose((scene.T_scene_world @ np.r_[scene.center, 1])[:3], 0, atol=GEOM_TOL)
    # the plane does not overlap the skeleton seen from the camera
    A, B, r = upper_body.copy().limb_segments(upper_body.rest())
    u_sk = camera.project(np.r_[A, B])[:, 0]
    assert u_sk.max() < min(u_tl, u_br)


def test_commands_pack_and_hold_only_python_floats(upper_body: Skeleton, camera: Camera) -> None:
    """Everything packs with umsgpack (meshcat rejects float32 scalars) and round-trips."""
    scene = SkeletonScene(upper_body, camera)
    img = np.zeros((480, 640, 3), np.uint8)
    cmds = [
        *scene.setup_commands(),
        *scene.pose_commands(upper_body.rest()),
        scene.frame_command(img),
        *scene.goal_commands({"a": np.float32([0.1, 0.2, 0.3])}),
        *scene.truth_commands(upper_body.rest()),
    ]
    for c in cmds:
        data = umsgpack.packb(c)
        assert umsgpack.unpackb(data)["type"] == c["type"]
    frame = scene.frame_command(img)
    url = frame["object"]["images"][0]["url"]
    assert url.startswith("data:image/jpeg;base64,")
    assert frame["object"]["geometries"][0]["type"] == "PlaneGeometry"


def test_goal_commands_add_and_remove(upper_body: Skeleton) -> None:
    scene = SkeletonScene(upper_body)
    c1 = scene.goal_commands({"a": [0, 0, 1.0], "b": [0, 1.0, 0]})
    assert sum(c["type"] == "set_object" for c in c1) == 2
    c2 = scene.goal_commands([[0, 0, 2.0]])
    assert [c["type"] for c in c2] == ["set_transform", "delete"]
    np.testing.assert_allclose(_matrix(c2[0])[:3, 3], [0, 0, 2.0])


# ---------------------------------------------------------------------------- server: loopback, shutdown
def _non_loopback_address() -> str | None:
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.connect(("10.255.255.255", 1))  # no packet is sent for UDP connect
            addr = s.getsockname()[0]
    except OSError:
        return None
    return None if addr.startswith("127.") or addr == "0.0.0.0" else addr


def _assert_port_free(port: int) -> None:
    """Nothing listens on the port: a new listener can take it (SO_REUSEADDR only skips TIME_WAIT)."""
    assert not [
        c
        for c in psutil.Process().net_connections(kind="tcp")
        if c.status == psutil.CONN_LISTEN and c.laddr.port == port
    ]
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", port))
        s.listen()


def test_server_binds_loopback_only() -> None:
    with ViewerServer(port=0) as srv:
        assert all(s.getsockname()[0] == "127.0.0.1" for s in srv._sockets)
        conns = [
            c
            for c in psutil.Process().net_connections(kind="tcp")
            if c.status == psutil.CONN_LISTEN and c.laddr.port == srv.port
        ]
        assert conns and all(c.laddr.ip == "127.0.0.1" for c in conns)
        with socket.create_connection(("127.0.0.1", srv.port), timeout=2):
            pass
        other = _non_loopback_address()
        if other is not None:
            with pytest.raises(OSError):
                socket.create_connection((other, srv.port), timeout=2).close()
        assert srv.url == f"http://127.0.0.1:{srv.port}/viewer/live.html?token={srv.token}"


def test_server_shuts_down_cleanly() -> None:
    proc = psutil.Process()
    threads_before = set(threading.enumerate())
    children_before = proc.children(recursive=True)
    srv = ViewerServer(port=0)
    port = srv.port
    urllib.request.urlopen(srv.base_url + "/viewer/live.html", timeout=5).read()
    assert proc.children(recursive=True) == children_before  # no server subprocess (unlike meshcat)
    srv.close()
    srv.close()  # idempotent
    assert not srv._thread.is_alive()
    assert set(threading.enumerate()) <= threads_before  # no thread left behind
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", port), timeout=1).close()
    _assert_port_free(port)


def test_http_routes() -> None:
    with ViewerServer(port=0, home="/viewer/pose.html", api={"echo": lambda p: {"got": p}}) as srv:
        base = srv.base_url
        for path in (
            "/viewer/live.html",
            "/viewer/pose.html",
            "/viewer/play.html",
            "/viewer/humim.js",
            "/static/main.min.js",
            "/static/",
        ):
            assert urllib.request.urlopen(base + path, timeout=5).status == 200, path
        r = urllib.request.urlopen(base + "/", timeout=5)  # plain GET of the websocket route
        assert r.url.endswith("/viewer/pose.html")
        assert post_ok(srv, "echo", {"x": [1, 2]}) == {"got": {"x": [1, 2]}}
        status, out = api_post(srv, "nope", {})
        assert status == 404 and "echo" in out["error"]


def test_bad_port_is_rejected() -> None:
    with pytest.raises(InvalidParameter, match="port"):
        ViewerServer(port=70000)


# ---------------------------------------------------------------------------- protocol (websocket client)
def _parse_batch(msg: bytes) -> tuple[dict, list[dict]]:
    """(header, commands) of a humim update; header["jpeg_bytes"] holds the in-place frame, if any."""
    assert msg[:1] == b"H"
    (hl,) = struct.unpack("<I", msg[1:5])
    header = json.loads(msg[5 : 5 + hl])
    off, cmds = 5 + hl, []
    if "jpeg" in header:
        header["jpeg_bytes"] = msg[off : off + header["jpeg"]["n"]]
        off += header["jpeg"]["n"]
    while off < len(msg):
        (n,) = struct.unpack("<I", msg[off : off + 4])
        cmds.append(umsgpack.unpackb(msg[off + 4 : off + 4 + n]))
        off += 4 + n
    return header, cmds


def test_live_viewer_protocol_and_flow_control(upper_body: Skeleton, camera: Camera) -> None:
    """A websocket client gets the scene, then one batch per update (frame first); acks pace the sender."""
    from tornado.websocket import websocket_connect

    viewer = LiveViewer(upper_body, camera, port=0, print_url=False, max_rate=100.0, ack_timeout=5.0)
    try:

        async def client() -> tuple[list, list]:
            ws = await websocket_connect(ws_url(viewer.server))
            replay = []
            await ws.write_message(json.dumps({"type": "hello"}))
            for _ in range(500):
                if viewer.server.n_humim_clients:
                    break
                await asyncio.sleep(0.01)
            q = upper_body.rest()
            q[upper_body.joint_index("right_elbow_flexion")] += 0.3
            img = np.zeros((480, 640, 3), np.uint8)
            for _ in range(3):
                viewer.update(img, q, goals={"g": [0.3, -0.2, 0.4]})
            batches = []
            while len(batches) < 1:
                msg = await asyncio.wait_for(ws.read_message(), 10)
                if isinstance(msg, bytes) and msg[:1] == b"H":
                    batches.append(_parse_batch(msg))
                elif isinstance(msg, bytes):
                    replay.append(umsgpack.unpackb(msg))
            # not acknowledged yet: the sender must hold back newer updates
            viewer.update(img, q)
            await asyncio.sleep(0.3)
            held = viewer.stats.sent
            await ws.write_message(json.dumps({"type": "ack", "seq": batches[0][0]["seq"]}))
            while len(batches) < 2:
                msg = await asyncio.wait_for(ws.read_message(), 10)
                if isinstance(msg, bytes) and msg[:1] == b"H":
                    batches.append(_parse_batch(msg))
            ws.close()
            return replay, batches + [held]

        replay, out = asyncio.run(client())
        batches, held = out[:-1], out[-1]
    finally:
        viewer.close()
    paths = {c["path"] for c in replay}
    assert f"{viewer.scene.root}/frame/image" in paths  # the scene replayed to a new client
    header, cmds = batches[0]
    # the client has the plane from the replay: the frame comes as raw JPEG for an in-place texture swap
    assert header["jpeg"]["path"] == viewer.scene.image_path and header["first"] == 0
    assert header["jpeg_bytes"][:2] == b"\xff\xd8"  # JPEG start-of-image marker
    assert any(c["path"].startswith(f"{viewer.scene.root}/goals/") for c in cmds)
    assert held == 1  # one update in flight until the page acknowledged it
    assert batches[1][0]["seq"] == header["seq"] + 1
    assert viewer.stats.updates == 4 and viewer.stats.sent == 2  # latest frame wins


def test_live_viewer_update_is_cheap_and_rate_capped(upper_body: Skeleton, camera: Camera) -> None:
    """update() only stores the newest frame: fast in the caller's thread; sending is capped at max_rate
    for a page that does not acknowledge (stock meshcat), and nothing is sent while nobody watches."""
    from tornado.websocket import websocket_connect

    img = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)
    q = upper_body.rest()

    def feed(lv: LiveViewer, seconds: float) -> tuple[list[float], float]:
        costs = []
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            t = time.perf_counter()
            lv.update(img, q)
            costs.append(time.perf_counter() - t)
            time.sleep(0.001)
        return costs, time.perf_counter() - t0

    with LiveViewer(upper_body, camera, port=0, print_url=False, max_rate=10.0) as lv:
        costs, _ = feed(lv, 0.3)
        assert lv.stats.sent == 0  # no page connected: nothing encoded or sent

        async def watched() -> tuple[list[float], float]:
            ws = await websocket_connect(ws_url(lv.server))

            async def drain() -> None:
                while await ws.read_message() is not None:
                    pass

            task = asyncio.ensure_future(drain())
            out = await asyncio.to_thread(feed, lv, 1.0)
            ws.close()
            await asyncio.wait_for(task, 5)
            return out

        costs2, elapsed = asyncio.run(watched())
        sent = lv.stats.sent
        port = lv.server.port
    # copying a 640x480 frame is ~0.1 ms; 5 ms leaves room for a loaded machine and still shows blocking
    assert np.median(costs + costs2) < 5e-3
    assert len(costs2) > 50
    assert 3 <= sent <= 10.0 * elapsed + 2  # the cap, plus the boundary updates
    assert lv.stats.updates == len(costs) + len(costs2) > sent  # latest frame wins
    _assert_port_free(port)  # closed with the context manager


def test_live_viewer_rejects_bad_q(upper_body: Skeleton) -> None:
    with LiveViewer(upper_body, None, port=0, print_url=False) as lv:
        with pytest.raises(InvalidParameter, match="shape"):
            lv.update(None, np.zeros(3))


# ---------------------------------------------------------------------------- posing session
def test_posing_moves_the_hand_to_the_goal() -> None:
    with ViewerServer(port=0, home="/viewer/pose.html") as srv:
        session = PosingSession(srv, load_skeleton(None))
        model = api_get(srv, "model")
        assert [j["name"] for j in model["joints"]] == session.skeleton.joint_names
        assert {g["role"] for g in model["goals"]} == {"head", "left_hand", "right_hand"}
        rh = next(g for g in model["state"]["goals"] if g["role"] == "right_hand")
        q0 = np.array(list(model["state"]["q"].values()))
        target = np.array(rh["target"]) + [0.05, -0.03, 0.06]
        t0 = time.perf_counter()
        state = post_ok(srv, "goals", {"goals": [{"role": "right_hand", "target": target.tolist()}]})
        rtt = time.perf_counter() - t0
        q1 = np.array(list(state["q"].values()))
        assert np.abs(q1 - q0).max() > 0.01  # the arm moved
        errs = {g["role"]: g["error_mm"] for g in state["goals"]}
        assert max(errs.values()) < IK_TOL_MM, errs
        # independent check: the hand frame at the returned q is at the target
        sk = session.skeleton.copy()
        np.testing.assert_allclose(sk.frame_positions(q1, ["right_hand"])[0], target, atol=IK_TOL_MM / 1000)
        assert sk.within_limits(q1)
        assert rtt < POSE_RTT_BOUND
        # a direct joint edit and an unknown role
        state = post_ok(srv, "joint", {"name": "left_elbow_flexion", "value": 0.5})
        assert state["q"]["left_elbow_flexion"] == pytest.approx(0.5)
        status, out = api_post(srv, "goals", {"goals": [{"role": "tail", "target": [0, 0, 0]}]})
        assert status == 400 and "tail" in out["error"]


def test_posing_swaps_the_urdf() -> None:
    """The page switches to a URDF of the offered folder by its label, and back to the default model."""
    with ViewerServer(port=0) as srv:
        session = PosingSession(srv, load_skeleton(None), urdfs=UrdfChoices(folder=URDF_DIR))
        urdf = URDF_DIR / "planar_2link.urdf"
        assert "planar_2link.urdf" in api_get(srv, "model")["urdfs"]
        model = post_ok(srv, "load", {"urdf": "planar_2link.urdf"})
        sk = Skeleton.from_urdf(urdf)
        assert [j["name"] for j in model["joints"]] == sk.joint_names
        assert model["goals"], "a URDF without standard end-effectors gets its chain tips as goals"
        assert session.skeleton.urdf_path == urdf.resolve()
        model = post_ok(srv, "load", {"urdf": ""})
        assert session.skeleton.nq == Skeleton.default().nq


def test_parse_end_effectors() -> None:
    assert parse_end_effectors("head=skull, left_hand=l") == {"head": "skull", "left_hand": "l"}
    assert parse_end_effectors("") is None
    with pytest.raises(InvalidParameter, match="role=frame"):
        parse_end_effectors("head")


# ---------------------------------------------------------------------------- playback and CLI
def _tiny_result(tmp_path: Path, sk: Skeleton, n: int = 4) -> tuple[Path, Path, np.ndarray]:
    import cv2

    from humim.export import PoseTrack, write_poses
    from humim.io import write_scene

    clip = tmp_path / "clip"
    (clip / "frames").mkdir(parents=True)
    cam = Camera.look_at([2.5, 0.3, 0.7], [0.2, 0.0, 0.4], width=160, height=120)
    write_scene(clip, cam, 10.0)
    for i in range(n):
        img = np.full((120, 160, 3), 40 + 40 * i, np.uint8)  # frame 0 not black (that is warned)
        cv2.imwrite(str(clip / "frames" / f"{i:04d}.png"), img)
    q = np.tile(sk.rest(), (n, 1))
    q[:, sk.joint_index("right_elbow_flexion")] += np.linspace(0, 0.5, n)
    kp = np.stack([sk.keypoint_positions(qi) for qi in q])
    res = tmp_path / "result"
    write_poses(
        res / "poses.csv",
        PoseTrack(sk.joint_names, list(sk.keypoints), np.arange(n), np.arange(n) / 10.0, q, kp),
    )
    return res, clip, q


def test_playback_shows_the_requested_row(tmp_path: Path, upper_body: Skeleton) -> None:
    from humim.viewer.playback import PlaybackSession, load_playback

    res, clip, q = _tiny_result(tmp_path, upper_body)
    data = load_playback(res, clip)
    assert len(data.q) == 4 and all(j is not None for j in data.jpeg)
    np.testing.assert_allclose(data.q, q, atol=1e-8)  # poses.csv keeps 9 significant digits
    with ViewerServer(port=0, home="/viewer/play.html") as srv:
        PlaybackSession(srv, data)
        info = api_get(srv, "clip")
        assert info["n"] == 4 and info["fps"] == 10.0
        out = post_ok(srv, "frame", {"index": 3})
        np.testing.assert_allclose(out["q"], q[3], atol=1e-8)
        assert api_post(srv, "frame", {"index": 9})[0] == 400
    # a frame without a visible person (no pose in poses.csv: NaN) hides the skeleton instead of failing
    data.q[2] = np.nan
    with ViewerServer(port=0, home="/viewer/play.html") as srv:
        session = PlaybackSession(srv, data)
        out = post_ok(srv, "frame", {"index": 2})
        assert out["q"] == [None] * len(q[2])
        assert session.show(1) > 0


def test_cli_view_and_pose_print_their_url(
    tmp_path: Path, upper_body: Skeleton, capsys: pytest.CaptureFixture[str]
) -> None:
    from humim.cli import main

    res, clip, _ = _tiny_result(tmp_path, upper_body, n=2)
    assert main(["view", str(res), str(clip), "--port", "0", "--seconds", "0.2"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"^http://127\.0\.0\.1:\d+/viewer/play\.html\?token=[\w-]{20,}$", out, re.M), out
    assert main(["pose", "--port", "0", "--seconds", "0.2"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"^http://127\.0\.0\.1:\d+/viewer/pose\.html\?token=[\w-]{20,}$", out, re.M), out


def test_stock_meshcat_client_gets_plain_commands(upper_body: Skeleton, camera: Camera) -> None:
    """meshcat's own page (no hello) gets one msgpack command per message, the frame as a full set_object."""
    from tornado.websocket import websocket_connect

    viewer = LiveViewer(upper_body, camera, port=0, print_url=False)
    try:

        async def client() -> list[dict]:
            ws = await websocket_connect(ws_url(viewer.server))
            while viewer.server.n_clients < 1:
                await asyncio.sleep(0.01)
            viewer.update(np.zeros((480, 640, 3), np.uint8), upper_body.rest())
            got: list[dict] = []
            n_images = 0
            while n_images < 2:  # the replayed blank frame, then the update's frame
                msg = await asyncio.wait_for(ws.read_message(), 10)
                assert isinstance(msg, bytes) and msg[:1] != b"H"
                got.append(umsgpack.unpackb(msg))
                n_images += got[-1]["type"] == "set_object" and got[-1]["path"] == viewer.scene.image_path
            ws.close()
            return got

        got = asyncio.run(client())
    finally:
        viewer.close()
    images = [c for c in got if c["type"] == "set_object" and c["path"] == viewer.scene.image_path]
    assert len(images) == 2
    assert images[-1]["object"]["images"][0]["url"].startswith("data:image/jpeg;base64,")
