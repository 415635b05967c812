"""Several cameras and depth: the multi-camera clip contract, per-camera lenses and placements, and a
depth sensor's noise, quantisation and holes against closed forms."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from humim.camera import Camera
from humim.io import open_video
from humim.skeleton import Skeleton
from humim.synth import CAMERA_RIG, DepthSensor, DepthSimulator, Renderer, SynthSettings, make_clip
from humim.synth.clip import DEFAULT_TARGET
from humim.synth.depth import clean_depth

SENSOR = DepthSensor()


def _plane_depth(cam: Camera, n: np.ndarray, d: float) -> np.ndarray:
    """Exact depth map [m] of the plane n . X = d (camera frame): z = d / (n . (x/z, y/z, 1))."""
    u, v = np.meshgrid(np.arange(cam.width, dtype=float), np.arange(cam.height, dtype=float))
    xy = cam.undistort_pixels(np.stack([u.ravel(), v.ravel()], axis=1)).reshape(cam.height, cam.width, 2)
    den = n[0] * xy[..., 0] + n[1] * xy[..., 1] + n[2]
    with np.errstate(divide="ignore"):
        return np.where(den > 1e-9, d / den, np.inf)


@pytest.fixture(scope="module")
def cam() -> Camera:
    return Camera.look_at([0, 0, 0], [1, 0, 0], width=320, height=240, hfov_deg=60)


# ---------------------------------------------------------------------------------------------- depth model
@pytest.mark.parametrize("z", [1.0, 2.0, 3.0])
def test_depth_noise_and_quantisation_grow_with_depth_squared(cam: Camera, z: float) -> None:
    """A wall facing the camera at z: readings scatter by sqrt(sigma^2 + step^2 / 12) with sigma = 1.5 mm z^2 and
    the disparity step 2.87 mm z^2 (Khoshelham & Elberink 2012), unbiased, and take values one step apart."""
    sim = DepthSimulator(cam, DepthSensor(dropout=0.0))
    mm = sim(np.full((cam.height, cam.width), z), np.random.default_rng(1)).astype(float)
    inner = mm[2:-2, 2:-2]
    assert (inner > 0).all()  # a frontal wall in range has no holes
    sigma, step = 1.5 * z * z, 1000 * SENSOR.quant_k * z * z
    assert SENSOR.sigma(1.0) == pytest.approx(1.5e-3) and SENSOR.sigma(2.0) == pytest.approx(6e-3)
    assert step == pytest.approx(2.874 * z * z, rel=1e-3)
    expected = math.sqrt(sigma**2 + step**2 / 12)
    assert inner.std() == pytest.approx(expected, rel=0.08)
    assert inner.mean() == pytest.approx(1000 * z, abs=0.02 * step + 0.3)
    levels = np.unique(inner)
    gaps = np.diff(levels)
    assert np.median(gaps) == pytest.approx(step, abs=1.0)  # whole mm of a disparity step


def test_depth_out_of_range_and_grazing_surfaces_have_no_reading(cam: Camera) -> None:
    sim = DepthSimulator(cam, DepthSensor(dropout=0.0))
    rng = np.random.default_rng(0)
    assert not sim(np.full((240, 320), 0.3), rng).any()  # nearer than 0.5 m
    assert not sim(np.full((240, 320), 5.0), rng).any()  # beyond 4.5 m
    assert not sim(np.full((240, 320), np.inf), rng).any()  # nothing there
    for tilt, readable in ((60.0, True), (80.0, False)):  # a wall turned about the vertical axis
        n = np.array([math.sin(math.radians(tilt)), 0.0, math.cos(math.radians(tilt))])
        z = _plane_depth(cam, n, 2.0 * n[2])  # through (0, 0, 2 m) at the image centre
        mm = sim(z, rng)
        centre = mm[110:130, 150:170]
        assert (centre > 0).mean() > (0.99 if readable else -1), tilt
        if not readable:
            assert (centre == 0).all(), tilt  # seen 80 deg from its normal: beyond grazing_deg = 75


def test_projector_shadow_is_left_of_a_near_object(cam: Camera) -> None:
    """A slab at 2 m before a wall at 4 m: a band f b (1/2 - 1/4) px wide left of the slab has no reading
    (the projector, 7.5 cm to the camera's right, cannot light it); the right side has none beyond the edge."""
    z = np.full((240, 320), 4.0)
    z[:, 150:200] = 2.0
    sim = DepthSimulator(cam, DepthSensor(dropout=0.0))
    mm = sim(z, np.random.default_rng(0))
    row = mm[120]
    width = cam.K[0, 0] * SENSOR.baseline * (1 / 2.0 - 1 / 4.0)
    holes_left = np.flatnonzero(row[100:150] == 0)
    assert len(holes_left) == pytest.approx(width, abs=1.5)
    assert holes_left.max() == 49  # ... ending at the slab
    holes_right = np.flatnonzero(row[200:250] == 0)
    assert len(holes_right) <= 1  # only the discontinuity's own pixel
    assert (row[151:199] > 0).all() and abs(np.median(row[151:199]) - 2000) < 10


def test_depth_edges_have_no_reading(cam: Camera) -> None:
    z = np.full((240, 320), 3.0)
    z[100:140, 100:140] = 2.9  # a 10 cm step
    s = DepthSensor(dropout=0.0, baseline=0.0)
    holes = DepthSimulator(cam, s).holes(z)
    assert holes[120, [99, 100, 139, 140]].all() and holes[[99, 100, 139, 140], 120].all()
    assert not holes[120, 101:139].any() and not holes[120, 60:98].any()
    z[100:140, 100:140] = 2.99  # 1 cm: below edge_jump (3 cm) and edge_rel (2 % = 6 cm)
    assert not DepthSimulator(cam, s).holes(z)[1:-1, 1:-1].any()


def test_clean_depth_is_the_body_where_it_covers_the_pixel() -> None:
    mask = np.zeros((4, 5), bool)
    mask[1:3, 1:3] = True
    body = np.full((4, 5), 2.0, np.float32)
    room = np.full((4, 5), 3.5, np.float32)
    out = clean_depth(body, mask, room)
    assert (out[mask] == 2.0).all() and (out[~mask] == 3.5).all()
    assert np.isinf(clean_depth(body, mask, None)[~mask]).all()


# ---------------------------------------------------------------------------------------------- clips
@pytest.mark.slow
def test_depth_clip_is_registered_to_the_video(tmp_path: Path) -> None:
    """depth/NNNNNN.png: 16-bit mm, one per frame; on the body (away from its edges) it is the ray-cast depth
    within 4 sigma and a quantisation step; the same seed gives the same readings."""
    s = SynthSettings(seconds=0.4, fps=10.0, width=160, height=120, motion="waving", video="png", depth=True,
                      noise_sigma=0.0, illumination_drift=0.0)
    clip = make_clip(tmp_path / "d", s, progress=False)
    files = sorted((clip / "depth").glob("*.png"))
    assert [f.name for f in files] == [f"{i:06d}.png" for i in range(4)]
    d0 = cv2.imread(str(files[0]), cv2.IMREAD_UNCHANGED)
    assert d0.dtype == np.uint16 and d0.shape == (120, 160)
    scene = json.loads((clip / "scene.json").read_text())
    cam = Camera.from_json(scene["camera"])
    from humim.io import load_clip

    c = load_clip(clip)
    layers = Renderer(c.skeleton(), cam, seed=0).render_layers(c.truth.q[0])
    body = cv2.erode(layers.mask.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    z = layers.depth[body]
    err = d0[body].astype(float) - 1000 * z
    tol = 4 * 1.5 * z**2 + 0.5 * 1000 * SENSOR.quant_k * z**2 + 0.5
    good = d0[body] > 0
    assert good.mean() > 0.9 and (np.abs(err[good]) < tol[good]).all()
    edge = cv2.dilate(layers.mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & ~body & \
        ~cv2.erode(layers.mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    assert (d0[edge] == 0).mean() > 0.5  # the silhouette's rim: a discontinuity (or grazing): no reading
    again = make_clip(tmp_path / "e", s, progress=False)
    for f in files:
        np.testing.assert_array_equal(cv2.imread(str(f), cv2.IMREAD_UNCHANGED),
                                      cv2.imread(str(again / "depth" / f.name), cv2.IMREAD_UNCHANGED))


@pytest.mark.slow
def test_multi_camera_clip_contract(tmp_path: Path) -> None:
    """scene.json "cameras" (no "camera"), videos/<name>.mp4, backgrounds/<name>.png, depth/<name>/; the cameras
    stand around the person at their azimuths with their own lenses; every view sees the person."""
    s = SynthSettings(seconds=0.5, fps=10.0, width=160, height=120, motion="shoulder_abduction", cameras=3,
                      depth=True, illumination_drift=0.0)
    clip = make_clip(tmp_path / "m", s, progress=False)
    scene = json.loads((clip / "scene.json").read_text())
    assert "camera" not in scene and list(scene["cameras"]) == [r[0] for r in CAMERA_RIG[:3]]
    assert scene["fps"] == 10.0 and not (clip / "video.mp4").exists() and not (clip / "background.png").exists()
    cams = {n: Camera.from_json(c) for n, c in scene["cameras"].items()}
    sk = Skeleton.default()
    truth = np.load(clip / "truth.npz")
    kp = truth["keypoints"]
    assert kp.shape[0] == 5 and "silhouettes" not in truth.files  # unchanged contract; masks are per view
    focals = set()
    for (name, az, hfov, dist, _), cam in zip(CAMERA_RIG[:3], cams.values(), strict=True):
        frames = open_video(clip / "videos" / f"{name}.mp4").read_all()
        assert frames.shape == (5, 120, 160, 3)
        bg = cv2.imread(str(clip / "backgrounds" / f"{name}.png"))
        assert bg.shape == (120, 160, 3)
        assert len(list((clip / "depth" / name).glob("*.png"))) == 5
        v = cam.center - DEFAULT_TARGET
        assert math.degrees(math.atan2(v[1], v[0])) == pytest.approx(az, abs=1e-6)  # around the chest
        want = 60.0 if hfov is None else hfov
        assert cam.K[0, 0] == pytest.approx(80.0 / math.tan(math.radians(want) / 2))
        assert (cam.dist is None) == (dist is None)
        focals.add(round(cam.K[0, 0], 6))
        uv = cam.project(kp[2])
        assert cam.in_image(uv).all(), name
        diff = np.abs(frames[2].astype(int) - bg.astype(int)).max(axis=2)
        _, mask = Renderer(sk, cam, seed=0).render(truth["q"][2])
        away = cv2.dilate(mask.astype(np.uint8), np.ones((7, 7), np.uint8)) == 0
        assert diff[mask].mean() > 20 and diff[away].mean() < 4, name  # the person over this view's background
    assert len(focals) == 3
    init = json.loads((clip / "init.json").read_text())
    assert set(init["joints"]) == set(truth["joint_names"].tolist())


@pytest.mark.slow
def test_one_camera_after_three_leaves_no_stale_views(tmp_path: Path) -> None:
    out = tmp_path / "c"
    make_clip(out, SynthSettings(seconds=0.2, fps=10.0, width=64, height=48, cameras=2, depth=True), progress=False)
    make_clip(out, SynthSettings(seconds=0.2, fps=10.0, width=64, height=48), progress=False)
    assert sorted(p.name for p in out.iterdir()) == ["background.png", "init.json", "scene.json", "synth.json",
                                                     "truth.npz", "truth_body.json", "video.mp4"]
