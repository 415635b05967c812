"""Synthetic clips: ray-cast geometry against closed forms, silhouettes against ground truth,
the clip contract, determinism, motions, other URDFs."""

from __future__ import annotations

import csv
import json
import math
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from humim.camera import Camera
from humim.exceptions import ClipError, InvalidParameter
from humim.io import load_clip
from humim.skeleton import Skeleton
from humim.synth import (
    Material,
    Renderer,
    SynthSettings,
    default_camera,
    make_clip,
    make_motion,
    motion_names,
)
from humim.synth.clip import DEFAULT_TARGET
from humim.synth.motions import ROUTINE, min_jerk, self_penetration
from humim.synth.render import Raycaster, static_primitive

#: noise sigma 2 plus mp4v compression: mean |video - background| away from the body [grey levels]
BG_MEAN_TOL = 4.0
#: ... and its 99th percentile (compression rings near edges, noise tails)
BG_P99_TOL = 16.0
#: the sphere's silhouette is anti-aliased: pixel-count area within 1.5 % of the analytic disc
AREA_RTOL = 0.015

TINY_URDF = """<?xml version="1.0"?>
<robot name="tiny">
  <link name="base">
    <visual><origin xyz="0 0 0.25"/><geometry><box size="0.2 0.3 0.5"/></geometry></visual>
  </link>
  <joint name="neck" type="revolute"><parent link="base"/><child link="skull"/><origin xyz="0 0 0.55"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <link name="skull">
    <collision><origin xyz="0 0 0.1"/><geometry><sphere radius="0.1"/></geometry></collision>
  </link>
  <joint name="head_fixed" type="fixed"><parent link="skull"/><child link="head"/>
    <origin xyz="0 0 0.1"/></joint>
  <link name="head"/>
  <joint name="l_sh" type="revolute"><parent link="base"/><child link="l_arm"/><origin xyz="0 0.2 0.45"/>
    <axis xyz="1 0 0"/><limit lower="-0.5" upper="2.5" effort="1" velocity="1"/></joint>
  <link name="l_arm">
    <collision><origin xyz="0 0 -0.2"/><geometry><cylinder radius="0.04" length="0.4"/></geometry></collision>
  </link>
  <joint name="l_hand_fixed" type="fixed"><parent link="l_arm"/><child link="left_hand"/>
    <origin xyz="0 0 -0.42"/></joint>
  <link name="left_hand"/>
  <joint name="r_sh" type="revolute"><parent link="base"/><child link="r_arm"/><origin xyz="0 -0.2 0.45"/>
    <axis xyz="-1 0 0"/><limit lower="-0.5" upper="2.5" effort="1" velocity="1"/></joint>
  <link name="r_arm">
    <collision><origin xyz="0 0 -0.2"/><geometry><cylinder radius="0.04" length="0.4"/></geometry></collision>
  </link>
  <joint name="r_hand_fixed" type="fixed"><parent link="r_arm"/><child link="right_hand"/>
    <origin xyz="0 0 -0.42"/></joint>
  <link name="right_hand"/>
</robot>
"""

SMALL = dict(seconds=2.0, fps=15.0, width=320, height=240)


@pytest.fixture(scope="module")
def skeleton() -> Skeleton:
    return Skeleton.default()


@pytest.fixture(scope="module")
def small_clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2 s waving clip without illumination drift (so background.png is the video's background)."""
    out = tmp_path_factory.mktemp("clip") / "wave"
    return make_clip(out, SynthSettings(**SMALL, motion="waving", illumination_drift=0.0), progress=False)


def _plain(color: tuple[float, float, float]) -> Material:
    return Material(color, "plain", color, 0.05, 0.0)


# ---------------------------------------------------------------------------------------------- geometry
def test_sphere_silhouette_and_depth_match_closed_form() -> None:
    cam = Camera.look_at([2.0, 0.0, 0.0], [0.0, 0.0, 0.0], width=320, height=240, hfov_deg=60)
    rc = Raycaster(cam)
    rng = np.random.default_rng(0)
    r = 0.2
    sphere = static_primitive("ball", np.zeros(3), np.zeros(3), r, r, _plain((200, 100, 50)), rng)
    layers = rc.render([sphere], [sphere.T_frame_prim])
    f = cam.K[0, 0]
    d = 2.0
    rho = f * r / math.sqrt(d * d - r * r)  # silhouette of a sphere on the optical axis: a disc
    assert layers.alpha.sum() == pytest.approx(math.pi * rho * rho, rel=AREA_RTOL)
    assert layers.mask.sum() == pytest.approx(math.pi * rho * rho, rel=AREA_RTOL)
    # depth at the centre pixels: the front of the sphere (float32 arithmetic)
    c = layers.depth[119:121, 159:161]
    np.testing.assert_allclose(c, d - r, atol=2e-4)
    # alpha is 1 inside, 0 outside, fractional only on a thin rim
    frac = (layers.alpha > 0) & (layers.alpha < 1)
    assert frac.sum() < 2 * 2 * math.pi * rho


def test_capsule_silhouette_width_and_length() -> None:
    cam = Camera.look_at([3.0, 0.0, 0.0], [0.0, 0.0, 0.0], width=400, height=300, hfov_deg=50)
    rc = Raycaster(cam)
    rng = np.random.default_rng(0)
    a, b, r = np.array([0.0, -0.3, 0.0]), np.array([0.0, 0.3, 0.0]), 0.05
    cap = static_primitive("bar", a, b, r, r, _plain((50, 200, 50)), rng)
    layers = rc.render([cap], [cap.T_frame_prim])
    rows = np.flatnonzero(layers.mask.any(axis=1))
    cols = np.flatnonzero(layers.mask.any(axis=0))
    f = cam.K[0, 0]
    # width of the image of a cylinder at distance 3: 2 f r / sqrt(d^2 - r^2) (tangent rays)
    assert len(rows) == pytest.approx(2 * f * r / math.sqrt(9 - r * r), abs=1.5)
    u_end = cam.project(b + [0, r, 0])[0]
    u_start = cam.project(a - [0, r, 0])[0]
    assert len(cols) == pytest.approx(u_end - u_start, abs=2.0)


def test_z_buffer_nearer_solid_wins() -> None:
    cam = Camera.look_at([2.0, 0.0, 0.0], [0.0, 0.0, 0.0], width=160, height=120, hfov_deg=60)
    rc = Raycaster(cam)
    rng = np.random.default_rng(0)
    red, blue = (40.0, 40.0, 220.0), (220.0, 40.0, 40.0)
    far = static_primitive("far", np.array([-0.3, 0.0, 0.0]), np.array([-0.3, 0.0, 0.0]), 0.25, 0.25, _plain(red), rng)
    near = static_primitive("near", np.array([0.3, 0.05, 0.0]), np.array([0.3, 0.05, 0.0]), 0.1, 0.1, _plain(blue), rng)
    for order in ([far, near], [near, far]):  # drawing order must not matter
        layers = rc.render(order, [p.T_frame_prim for p in order])
        u, v = cam.project(np.array([0.3, 0.05, 0.0])).round().astype(int)
        px = layers.color[v, u]
        assert px[0] > px[2], "the nearer (blue) sphere must cover the farther (red) one"
        assert layers.depth[v, u] == pytest.approx(2.0 - 0.3 - 0.1, abs=5e-3)
        u2, v2 = cam.project(np.array([-0.3, -0.15, 0.1])).round().astype(int)
        assert layers.color[v2, u2][2] > layers.color[v2, u2][0]


def test_distortion_is_honoured() -> None:
    dist = np.array([-0.3, 0.1, 0.0, 0.0, 0.0])
    cam_d = Camera.look_at([2.0, 0.0, 0.0], [0.0, 0.0, 0.0], width=320, height=240, hfov_deg=70, dist=dist)
    cam_p = Camera.look_at([2.0, 0.0, 0.0], [0.0, 0.0, 0.0], width=320, height=240, hfov_deg=70)
    c = np.array([0.0, 0.9, 0.55])  # far off-axis: distortion moves it by many pixels
    rng = np.random.default_rng(0)
    ball = static_primitive("ball", c, c, 0.04, 0.04, _plain((255, 255, 255)), rng)
    layers = Raycaster(cam_d).render([ball], [ball.T_frame_prim])
    ys, xs = np.nonzero(layers.mask)
    centroid = np.array([xs.mean(), ys.mean()])
    assert np.linalg.norm(cam_d.project(c) - cam_p.project(c)) > 6
    np.testing.assert_allclose(centroid, cam_d.project(c), atol=1.0)


@pytest.mark.parametrize("azimuth", [45.0, 90.0, -60.0])
def test_camera_azimuth_moves_the_camera_around_the_person(skeleton: Skeleton, azimuth: float) -> None:
    """The camera circles the chest about the up axis at the same distance and height, still framing it."""
    front = default_camera(skeleton, SynthSettings(width=320, height=240))
    cam = default_camera(skeleton, SynthSettings(width=320, height=240, camera_azimuth_deg=azimuth))
    target = DEFAULT_TARGET
    a, b = front.center - target, cam.center - target
    np.testing.assert_allclose(a[2], b[2], atol=1e-9)  # same height
    np.testing.assert_allclose(np.linalg.norm(a[:2]), np.linalg.norm(b[:2]), atol=1e-9)  # same distance
    ang = math.degrees(math.atan2(b[1], b[0]) - math.atan2(a[1], a[0]))
    assert ang == pytest.approx(azimuth, abs=1e-6)  # +: toward the person's left (+y)
    uv = cam.project(skeleton.keypoint_positions(skeleton.rest()))
    assert np.all(cam.in_image(uv))
    np.testing.assert_allclose(cam.project(target[None])[0], [159.5, 119.5], atol=1e-6)  # looks at the chest


# ---------------------------------------------------------------------------------------------- body
def test_renderer_truth_keypoints_inside_silhouette_every_frame(skeleton: Skeleton) -> None:
    cam = default_camera(skeleton, SynthSettings(width=320, height=240))
    renderer = Renderer(skeleton, cam, seed=1)
    Q = make_motion("routine", skeleton, 45.0, 15.0)[::9]  # every exercise, 75 frames
    for i, q in enumerate(Q):
        img, mask = renderer.render(q, t=i * 0.6)
        assert img.shape == (240, 320, 3) and img.dtype == np.uint8 and mask.dtype == bool
        uv = cam.project(skeleton.keypoint_positions(q))
        assert np.all(cam.in_image(uv)), f"frame {i}: keypoints leave the image"
        ui, vi = np.rint(uv).astype(int).T
        inside = mask[vi, ui]
        names = [n for n, ok in zip(skeleton.keypoints, inside, strict=True) if not ok]
        assert inside.all(), f"frame {i}: keypoints {names} outside the silhouette"


def test_default_renderer_looks_like_the_person(skeleton: Skeleton) -> None:
    cam = default_camera(skeleton, SynthSettings(width=320, height=240))
    renderer = Renderer(skeleton, cam, seed=0)
    q = skeleton.rest()
    img, mask = renderer.render(q)
    prims = {p.name: p.part for p in renderer.prims}
    assert prims["skull_1"] == "head" and prims["left_hand_link"] == prims["right_hand_link"] == "hand"
    assert prims["left_upper_arm"] == prims["right_upper_arm"] == "sleeve"
    # skin colour on the face, shirt colour on the chest: hue differs clearly
    kp = dict(zip(skeleton.keypoints, cam.project(skeleton.keypoint_positions(q)), strict=True))
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV).astype(int)
    face = kp["head"].round().astype(int)
    chest = (0.5 * (kp["left_shoulder"] + kp["right_shoulder"]) + [0, 20]).round().astype(int)
    h_face, h_chest = hsv[face[1], face[0], 0], hsv[chest[1], chest[0], 0]
    assert abs(h_face - h_chest) > 40  # OpenCV hue 0-180: orange skin vs blue shirt
    # the body is a compact blob of sensible size (about 6 % of the image at 2.2 m)
    assert 0.03 < mask.mean() < 0.35
    n_labels, _ = cv2.connectedComponents(mask.astype(np.uint8))
    assert n_labels == 2  # background + one connected person


def test_renders_are_left_right_symmetric_at_symmetric_pose(skeleton: Skeleton) -> None:
    # camera on the sagittal axis: a symmetric pose gives a mirror-symmetric silhouette
    cam = Camera.look_at([2.2, 0.0, 0.4], [0.0, 0.0, 0.4], width=321, height=240, hfov_deg=60)
    renderer = Renderer(skeleton, cam, seed=0)
    q = skeleton.q_from_dict({"left_shoulder_abduction": 1.2, "right_shoulder_abduction": 1.2})
    _, mask = renderer.render(q)
    mirrored = mask[:, ::-1]
    assert (mask ^ mirrored).sum() < 0.01 * mask.sum()


# ---------------------------------------------------------------------------------------------- clips
@pytest.mark.slow
def test_clip_contract_loads_back(small_clip: Path, skeleton: Skeleton) -> None:
    clip = load_clip(small_clip)
    s = SynthSettings(**SMALL, motion="waving", illumination_drift=0.0)
    assert clip.fps == 15.0 and clip.n_frames == 30
    assert clip.video.name == "video.mp4"
    np.testing.assert_allclose(clip.camera.K, default_camera(skeleton, s).K)
    assert clip.background is not None and clip.background.shape == (240, 320, 3)
    truth = clip.truth
    assert truth is not None and truth.q.shape == (30, 24) and truth.joint_names == skeleton.joint_names
    assert {
        "head",
        "left_hand",
        "right_hand",
        "left_elbow",
        "right_elbow",
        "left_shoulder",
        "right_shoulder",
    } <= set(truth.keypoint_names)
    assert truth.keypoints.shape == (30, len(truth.keypoint_names), 3)
    sk = clip.skeleton()
    # truth keypoints are forward kinematics of truth q
    for i in (0, 17, 29):
        np.testing.assert_allclose(truth.keypoints[i], sk.keypoint_positions(truth.q[i]), atol=1e-12)
        assert sk.within_limits(truth.q[i])
    # init.json: joints and end-effector positions at frame 0
    np.testing.assert_allclose(clip.init_q(), truth.q[0], atol=1e-12)
    for role, p in clip.init["end_effectors"].items():
        np.testing.assert_allclose(p, truth.keypoint(role)[0], atol=1e-12)
    scene = json.loads((small_clip / "scene.json").read_text())
    assert "urdf" not in scene and set(scene["camera"]) >= {"K", "R", "t", "width", "height"}
    frames = clip.frames().read_all()
    assert frames.shape == (30, 240, 320, 3)


@pytest.mark.slow
def test_background_equals_video_where_body_absent(small_clip: Path) -> None:
    clip = load_clip(small_clip)
    renderer = Renderer(clip.skeleton(), clip.camera, background=clip.background)
    kernel = np.ones((7, 7), np.uint8)
    for i, img in clip.frames():
        _, mask = renderer.render(clip.truth.q[i])
        np.testing.assert_array_equal(clip.truth.silhouette(i), mask)  # stored masks = rendered ones
        # every frame: the truth.npz keypoints project into the rendered silhouette
        uv = np.rint(clip.camera.project(clip.truth.keypoints[i])).astype(int)
        assert mask[uv[:, 1], uv[:, 0]].all(), i
        if i % 6:
            continue
        away = cv2.dilate(mask.astype(np.uint8), kernel) == 0
        diff = np.abs(img.astype(float) - clip.background.astype(float)).max(axis=2)
        assert diff[away].mean() < BG_MEAN_TOL, i
        assert np.percentile(diff[away], 99) < BG_P99_TOL, i
        # ... and the body really is drawn over it
        assert diff[mask].mean() > 20, i


@pytest.mark.slow
def test_same_seed_same_clip_other_seed_other_clip(tmp_path: Path) -> None:
    s = SynthSettings(seconds=1.0, fps=10.0, width=160, height=120, motion="elbow_flexion", seed=3)
    a = load_clip(make_clip(tmp_path / "a", s, progress=False))
    b = load_clip(make_clip(tmp_path / "b", s, progress=False))
    c = load_clip(make_clip(tmp_path / "c", SynthSettings(**{**s.__dict__, "seed": 4}), progress=False))
    fa, fb, fc = (x.frames().read_all() for x in (a, b, c))
    np.testing.assert_array_equal(fa, fb)
    np.testing.assert_array_equal(a.truth.q, b.truth.q)
    np.testing.assert_array_equal(a.background, b.background)
    assert np.abs(fa.astype(int) - fc).mean() > 1.0
    assert not np.array_equal(a.truth.q, c.truth.q)  # idle sway differs


@pytest.mark.slow
def test_non_default_urdf_clip(tmp_path: Path) -> None:
    urdf = tmp_path / "tiny.urdf"
    urdf.write_text(TINY_URDF)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # exercises do not fit this model: random motion (warned)
        out = make_clip(
            tmp_path / "clip",
            SynthSettings(seconds=1.0, fps=10.0, width=160, height=120, urdf=str(urdf), motion="waving"),
            progress=False,
        )
    clip = load_clip(out)
    assert clip.urdf == urdf.resolve()
    sk = clip.skeleton()
    assert sorted(sk.joint_names) == ["l_sh", "neck", "r_sh"]
    assert set(clip.truth.keypoint_names) >= {"head", "left_hand", "right_hand"}
    renderer = Renderer(sk, clip.camera)
    assert sum(p.part == "head" for p in renderer.prims) == 1
    for q in clip.truth.q:
        assert sk.within_limits(q)
        _, mask = renderer.render(q)
        uv = clip.camera.project(sk.keypoint_positions(q)[[list(sk.keypoints).index("head")]])
        u, v = np.rint(uv[0]).astype(int)
        assert mask[v, u]
        assert 0.02 < mask.mean() < 0.6  # the whole model is framed by the automatic camera


@pytest.mark.slow
def test_avi_png_video_distortion_blur_and_photo_background(tmp_path: Path) -> None:
    photo = tmp_path / "photo.jpg"
    rng = np.random.default_rng(0)
    cv2.imwrite(str(photo), cv2.GaussianBlur(rng.integers(0, 255, (300, 500, 3), dtype=np.uint8), (9, 9), 3))
    s = SynthSettings(
        seconds=0.5,
        fps=10.0,
        width=160,
        height=120,
        background=str(photo),
        video="avi",
        motion_blur=True,
        dist=(-0.2, 0.05, 0.0, 0.0, 0.0),
    )
    clip = load_clip(make_clip(tmp_path / "avi", s, progress=False))
    assert clip.video.name == "video.avi" and clip.camera.dist is not None
    assert clip.frames().read_all().shape == (5, 120, 160, 3)
    s2 = SynthSettings(
        seconds=0.5, fps=10.0, width=160, height=120, video="png", noise_sigma=0.0, illumination_drift=0.0
    )
    clip2 = load_clip(make_clip(tmp_path / "png", s2, progress=False))
    assert clip2.video.name == "frames"
    renderer = Renderer(clip2.skeleton(), clip2.camera, background=clip2.background, seed=0)
    frame0 = next(iter(clip2.frames()))[1]
    _, mask = renderer.render(clip2.truth.q[0])
    away = cv2.dilate(mask.astype(np.uint8), np.ones((5, 5), np.uint8)) == 0
    np.testing.assert_array_equal(frame0[away], clip2.background[away])  # lossless, noiseless


def test_small_clip_is_fast_enough(tmp_path: Path) -> None:
    import time

    t0 = time.perf_counter()
    make_clip(tmp_path / "c", SynthSettings(**SMALL, motion="reach_forward"), progress=False)
    # the target is < 2 s on an idle core; the bound is loose because CI cores are shared
    assert time.perf_counter() - t0 < 8.0


# ---------------------------------------------------------------------------------------------- motions
@pytest.mark.parametrize("name", [n for n in motion_names() if n != "random"])
def test_motions_within_limits_smooth_and_without_self_penetration(name: str, skeleton: Skeleton) -> None:
    fps = 15.0
    Q = make_motion(name, skeleton, 45.0 if name == "routine" else None, fps, seed=2)
    assert Q.shape[1] == skeleton.nq and np.all(np.isfinite(Q))
    assert all(skeleton.within_limits(q) for q in Q)
    vel = np.diff(Q, axis=0) * fps
    assert np.abs(vel).max() < 4.5, "faster than a seated exercise (waving peaks near 220 deg/s)"
    acc = np.diff(Q, 2, axis=0) * fps * fps
    # minimum-jerk peak acceleration is 5.77 A / T^2: the fastest move (a 40 deg wave in 0.35 s) gives 33
    assert np.abs(acc).max() < 40.0, "jerky or too fast for a seated exercise"
    depth, frame, pair = self_penetration(skeleton, Q)
    assert depth <= 0.0, f"{name}: limbs {pair} interpenetrate by {depth * 1000:.0f} mm at frame {frame}"


def test_routine_is_about_45_s_and_covers_every_exercise(skeleton: Skeleton) -> None:
    Q = make_motion("routine", skeleton, 45.0, 15.0)
    assert len(Q) == 675
    assert {e for e, _, _ in ROUTINE} >= {
        "shoulder_abduction",
        "shoulder_flexion",
        "elbow_flexion",
        "reach_forward",
        "reach_across",
        "hand_to_head",
        "waving",
        "head_turns",
    }
    kp = list(skeleton.keypoints)
    P = np.stack([skeleton.keypoint_positions(q) for q in Q[::3]])
    lh, rh, head = P[:, kp.index("left_hand")], P[:, kp.index("right_hand")], P[:, kp.index("head")]
    assert max(lh[:, 2].max(), rh[:, 2].max()) > head[:, 2].max()  # an arm overhead
    assert max(lh[:, 0].max(), rh[:, 0].max()) > 0.55  # a reach toward the camera (depth)
    assert rh[:, 1].max() > 0.1 or lh[:, 1].min() < -0.1  # a hand across the midline
    yaw = Q[:, skeleton.joint_index("neck_rotation")]
    assert yaw.max() > 0.6 and yaw.min() < -0.6  # head turns


def test_min_jerk_profile() -> None:
    tau = np.linspace(0, 1, 101)
    s = min_jerk(tau)
    assert s[0] == 0 and s[-1] == pytest.approx(1.0)
    ds = np.gradient(s, tau)
    assert abs(ds[0]) < 1e-3 and abs(ds[-1]) < 1e-3 and ds.max() == pytest.approx(1.875, rel=1e-3)


def test_csv_replay_resamples_by_time(tmp_path: Path, skeleton: Skeleton) -> None:
    path = tmp_path / "m.csv"
    t = np.arange(0, 2.0001, 1 / 30)
    elbow = 0.5 + 0.4 * np.sin(t)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["frame", "time", "left_elbow_flexion", "head_x"])
        for i, (ti, e) in enumerate(zip(t, elbow, strict=True)):
            w.writerow([i, ti, e, 0.0])
    Q = make_motion(str(path), skeleton, None, 15.0)
    assert len(Q) == 31
    np.testing.assert_allclose(
        Q[:, skeleton.joint_index("left_elbow_flexion")], 0.5 + 0.4 * np.sin(np.arange(31) / 15), atol=1e-9
    )
    np.testing.assert_allclose(Q[:, skeleton.joint_index("neck_rotation")], skeleton.rest()[14])
    bad = tmp_path / "bad.csv"
    bad.write_text("time,left_elbow_flexionn\n0,1\n")
    with pytest.raises(ClipError, match=r"bad\.csv: column 'left_elbow_flexionn'.*unknown joint"):
        make_motion(str(bad), skeleton, None, 15.0)
    with pytest.raises(InvalidParameter, match="unknown motion 'jumping'"):
        make_motion("jumping", skeleton, 5.0, 15.0)


def test_other_urdf_motion_maps_by_name_or_falls_back(tmp_path: Path) -> None:
    urdf = tmp_path / "tiny.urdf"
    urdf.write_text(TINY_URDF)
    sk = Skeleton.from_urdf(urdf)
    with pytest.warns(UserWarning, match="random"):
        Q = make_motion("shoulder_abduction", sk, 4.0, 15.0)
    assert Q.shape == (60, 3) and all(sk.within_limits(q) for q in Q)
    assert np.ptp(Q, axis=0).max() > 0.2  # it moves
    assert np.abs(np.diff(Q, 2, axis=0)).max() * 225 < 25.0  # smoothly


def test_remaking_into_the_same_folder_leaves_no_stale_video(tmp_path: Path) -> None:
    out = tmp_path / "clip"
    make_clip(out, SynthSettings(seconds=1.0, fps=10.0, width=64, height=48, video="png"), progress=False)
    make_clip(out, SynthSettings(seconds=0.5, fps=10.0, width=64, height=48, video="png"), progress=False)
    assert len(list((out / "frames").glob("*.png"))) == 5
    make_clip(out, SynthSettings(seconds=0.5, fps=10.0, width=64, height=48, video="avi"), progress=False)
    assert not (out / "frames").exists()
    assert load_clip(out).n_frames == 5


def test_settings_that_would_write_a_clip_humim_cannot_read_are_refused() -> None:
    """An odd size in mp4/avi (the codec drops a row or column, so the video no longer matches scene.json)."""
    with pytest.raises(InvalidParameter, match=r"641x479: mp4 needs an even width and height"):
        SynthSettings(width=641, height=479)
    with pytest.raises(InvalidParameter, match="avi needs an even"):
        SynthSettings(width=320, height=241, video="avi")
    SynthSettings(width=641, height=479, video="png")  # lossless frames keep any size
    for bad in (0.0, -10.0, 180.0):
        with pytest.raises(InvalidParameter, match="hfov_deg"):
            SynthSettings(hfov_deg=bad)


def test_clip_of_a_urdf_without_standard_frames_says_what_scene_json_lacks(tmp_path: Path) -> None:
    from humim.exceptions import HumimWarning

    urdf = tmp_path / "renamed.urdf"
    urdf.write_text(TINY_URDF.replace('"head"', '"Head"').replace('"left_hand"', '"L_Hand"'))
    assert urdf.read_text() != TINY_URDF
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        make_clip(tmp_path / "clip", SynthSettings(seconds=0.5, fps=10.0, width=64, height=48, urdf=str(urdf),
                                                   motion="waving", video="png"), progress=False)
    msgs = [str(w.message) for w in caught if issubclass(w.category, HumimWarning)]
    assert any("['head', 'left_hand']" in m and "add 'end_effectors'" in m for m in msgs), msgs
