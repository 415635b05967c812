"""Unit tests of the observation model on hand-made images.

The reference for limb projection is an independent exact renderer: every pixel's ray (through
Camera.ray, which undoes lens distortion) is tested against each capsule (a ray hits a capsule iff
its distance to the segment is below the radius), nearest hit wins.
"""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import pytest

from humim.camera import Camera
from humim.exceptions import InvalidParameter, ShapeError
from humim.observation import (
    LikelihoodParams,
    LimbProjector,
    ObservationModel,
    PreparedFrame,
    foreground_mask,
    median_background,
)
from humim.observation.features import COLOUR_GRID, TEXTURE_GRID, colour_codes, colour_points, texture_points
from humim.skeleton import Skeleton

#: Polygon outline vs exact capsule silhouette at ~160 px width: pixel quantisation of limbs only a
#: few pixels wide limits per-limb IoU; the whole silhouette is larger and matches better.
UNION_IOU_MIN = 0.9
LIMB_IOU_MIN = 0.75


@pytest.fixture(scope="module")
def skeleton() -> Skeleton:
    return Skeleton.default()


def make_camera(width: int = 320, height: int = 240, dist: list[float] | None = None) -> Camera:
    return Camera.look_at([2.6, 0.4, 0.6], [0.0, 0.0, 0.35], width=width, height=height, hfov_deg=50.0,
                          dist=dist)


def raycast_labels(camera: Camera, A: np.ndarray, B: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(H, W) labels: 0 background, l + 1 the nearest capsule hit by the pixel's ray."""
    H, W = camera.height, camera.width
    vv, uu = np.mgrid[0:H, 0:W]
    C, d = camera.ray(np.stack([uu.ravel(), vv.ravel()], 1).astype(float))
    best = np.full(len(d), np.inf)
    lab = np.zeros(len(d), int)
    for l in range(len(A)):
        w = A[l] - C
        u = B[l] - A[l]
        wp = w[None] - (d @ w)[:, None] * d
        up = u[None] - (d @ u)[:, None] * d
        uu2 = np.sum(up * up, 1)
        s = np.where(uu2 > 1e-12, np.clip(-np.sum(wp * up, 1) / np.maximum(uu2, 1e-12), 0, 1), 0.5)
        dist = np.linalg.norm(wp + s[:, None] * up, axis=1)
        z = d @ w + s * (d @ u) - np.sqrt(np.maximum(radii[l] ** 2 - dist ** 2, 0))
        better = (dist < radii[l]) & (z < best) & (z > 0)
        best[better] = z[better]
        lab[better] = l + 1
    return lab.reshape(H, W)


def limb_colours(L: int) -> np.ndarray:
    hsv = np.zeros((L, 1, 3), np.uint8)
    hsv[:, 0, 0] = (np.arange(L) * 7 * 180 // L) % 180
    hsv[:, 0, 1] = 200
    hsv[:, 0, 2] = 210
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[:, 0].astype(float)


def make_background(camera: Camera, rng: np.random.Generator) -> np.ndarray:
    H, W = camera.height, camera.width
    bg = rng.integers(40, 220, size=(H // 8 + 1, W // 8 + 1, 3)).astype(np.uint8)
    bg = cv2.resize(bg, (W, H), interpolation=cv2.INTER_LINEAR)
    return np.clip(bg.astype(float) + rng.normal(0, 4, bg.shape), 0, 255).astype(np.uint8)


def render(camera: Camera, skeleton: Skeleton, q: np.ndarray, background: np.ndarray,
           rng: np.random.Generator, gain: float = 1.0) -> np.ndarray:
    """Limbs in distinct colours with stripes across the limb axis and noise, over the background."""
    A, B, r = skeleton.limb_segments(q)
    lab = raycast_labels(camera, A, B, r)
    img = background.astype(float).copy()
    body = lab > 0
    cols = limb_colours(len(A))
    vv, uu = np.mgrid[0:camera.height, 0:camera.width]
    stripes = 0.8 + 0.2 * (np.sin(0.9 * uu + 0.4 * vv) > 0)
    img[body] = cols[lab[body] - 1] * stripes[body][:, None]
    img[body] += rng.normal(0, 6, size=(int(body.sum()), 3))
    return np.clip(img * gain, 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def scene(skeleton: Skeleton) -> dict:
    rng = np.random.default_rng(0)
    cam = make_camera()
    bg = make_background(cam, rng)
    q0 = skeleton.rest()
    ref = render(cam, skeleton, q0, bg, rng)
    q1 = q0.copy()
    q1[skeleton.joint_index("left_shoulder_flexion")] += 0.5
    q1[skeleton.joint_index("right_elbow_flexion")] += 0.4
    img1 = render(cam, skeleton, q1, bg, rng)
    model = ObservationModel(skeleton, cam, ref, q0, background=bg)
    return {"camera": cam, "bg": bg, "q0": q0, "ref": ref, "q1": q1, "img1": img1, "model": model}


# ---------------------------------------------------------------------------------------------- features
def test_polar_grid_centres_fall_in_their_cells() -> None:
    for grid in (COLOUR_GRID, TEXTURE_GRID):
        c = grid.centres
        r = np.linalg.norm(c, axis=1)
        a = np.arctan2(c[:, 1], c[:, 0])
        np.testing.assert_array_equal(grid.cells(r, a), np.arange(grid.n_cells))
        assert grid.n_cells == 1 + grid.n_sectors * (len(grid.ring_edges) - 1)


def test_colour_is_brightness_invariant_and_grey_is_centre() -> None:
    rng = np.random.default_rng(1)
    hsv = np.stack([rng.integers(0, 180, (30, 30)), rng.integers(90, 256, (30, 30)),
                    rng.integers(150, 256, (30, 30))], -1).astype(np.uint8)
    img = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)
    darker = np.round(img * 0.6).astype(np.uint8)  # V >= 90 stays above dark_value
    same = colour_codes(img) == colour_codes(darker)
    assert same.mean() > 0.9  # 8-bit rounding moves a few pixels across cell borders
    grey = np.full((5, 5, 3), 128, np.uint8)
    assert np.all(colour_codes(grey) == 0)
    s, _ = colour_points(np.zeros((2, 2, 3), np.uint8))
    assert np.all(s == 0)


def test_texture_log_gradient_is_gain_invariant() -> None:
    x = np.linspace(0, 6 * math.pi, 64)
    img = (100 + 60 * np.sin(x)[None, :] * np.ones((64, 1))).astype(np.float64)
    a = np.repeat(img[..., None], 3, axis=2).astype(np.uint8)
    b = np.round(a * 0.5).astype(np.uint8)
    ra, aa = texture_points(a, log_offset=0.0)
    rb, _ = texture_points(b, log_offset=0.0)
    inner = (slice(2, -2), slice(2, -2))
    assert np.median(np.abs(ra[inner] - rb[inner])) < 0.03  # 8-bit rounding of the darker copy
    # vertical stripes: gradient along x, double angle 0 (or 2 pi) where the gradient is strong
    strong = ra[inner] > 0.3
    assert np.all(np.cos(aa[inner][strong]) > 0.95)


# ---------------------------------------------------------------------------------------------- projection
@pytest.mark.parametrize("dist", [None, [-0.25, 0.08, 0.001, -0.001, 0.0]], ids=["pinhole", "distorted"])
def test_projection_matches_exact_raycast(skeleton: Skeleton, dist: list[float] | None) -> None:
    cam = make_camera(160, 120, dist)
    proj = LimbProjector(cam)
    rng = np.random.default_rng(2)
    Q = np.vstack([skeleton.rest(), skeleton.clamp(skeleton.rest() + rng.normal(0, 0.4, (2, skeleton.nq)))])
    A, B, r = skeleton.limb_segments_batch(Q)
    uv, depth, valid = proj.project(A, B, r)
    assert valid.all()
    labels = proj.paint(uv, depth, valid)
    expected = proj.expected_pixels(uv)
    for n in range(len(Q)):
        ref = raycast_labels(cam, A[n], B[n], r)
        ours = labels[n]
        iou = ((ours > 0) & (ref > 0)).sum() / ((ours > 0) | (ref > 0)).sum()
        assert iou > UNION_IOU_MIN
        for l in range(len(r)):  # each limb alone, without occlusion
            c = np.zeros((cam.height, cam.width), np.uint8)
            cv2.fillConvexPoly(c, proj.fixed_point(uv[n, l]), 1, cv2.LINE_8, proj.shift)
            ref_l = raycast_labels(cam, A[n, l:l + 1], B[n, l:l + 1], r[l:l + 1]) > 0
            if ref_l.sum() < 15:
                continue
            assert (c.astype(bool) & ref_l).sum() / (c.astype(bool) | ref_l).sum() > LIMB_IOU_MIN
            # Steiner estimate of painted pixels within 20 % (pixel quantisation of thin limbs)
            assert c.sum() == pytest.approx(expected[n, l], rel=0.2)


def test_paint_window_equals_crop_of_full_image(skeleton: Skeleton) -> None:
    cam = make_camera(160, 120)
    proj = LimbProjector(cam)
    rng = np.random.default_rng(3)
    Q = skeleton.clamp(skeleton.rest() + rng.normal(0, 0.3, (3, skeleton.nq)))
    uv, depth, valid = proj.project(*skeleton.limb_segments_batch(Q))
    full = proj.paint(uv, depth, valid)
    # a window holding every outline vertex (as the likelihood uses it): identical pixels
    x0, y0 = np.floor(uv.min(axis=(0, 1, 2))).astype(int) - 1
    x1, y1 = np.ceil(uv.max(axis=(0, 1, 2))).astype(int) + 2
    assert x0 > 0 and y0 > 0 and x1 < cam.width and y1 < cam.height
    win = proj.paint(uv, depth, valid, origin=(x0, y0), size=(x1 - x0, y1 - y0))
    np.testing.assert_array_equal(win, full[:, y0:y1, x0:x1])
    assert full.sum() == win.sum()  # nothing painted outside the window


def test_nearer_limb_owns_overlap() -> None:
    cam = make_camera(160, 120)
    proj = LimbProjector(cam)
    towards = cam.center / np.linalg.norm(cam.center)
    a0 = np.array([0.0, -0.3, 0.35])
    b0 = np.array([0.0, 0.3, 0.35])
    a1 = np.array([0.0, 0.0, 0.1]) + 0.4 * towards  # vertical capsule nearer the camera
    b1 = np.array([0.0, 0.0, 0.6]) + 0.4 * towards
    for order in ([0, 1], [1, 0]):
        A = np.array([[a0, a1][i] for i in order])[None]
        B = np.array([[b0, b1][i] for i in order])[None]
        r = np.array([0.05, 0.05])
        uv, depth, valid = proj.project(A, B, r)
        lab = proj.paint(uv, depth, valid)[0]
        near_label = order.index(1) + 1
        centre = np.round(cam.project(0.5 * (a1 + b1))).astype(int)  # where the capsules cross
        ref = raycast_labels(cam, A[0], B[0], r)
        assert ref[centre[1], centre[0]] == near_label
        assert lab[centre[1], centre[0]] == near_label
        both = (ref > 0)
        assert (lab[both] == ref[both]).mean() > 0.85


def raycast_box(camera: Camera, centre: np.ndarray, axes: np.ndarray, half: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels whose ray meets the box (slab method, independent of the projector)."""
    H, W = camera.height, camera.width
    vv, uu = np.mgrid[0:H, 0:W]
    C, d = camera.ray(np.stack([uu.ravel(), vv.ravel()], 1).astype(float))
    o = (C - centre) @ axes  # ray origin and direction in box coordinates
    dd = d @ axes
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half - o) / dd
        t2 = (half - o) / dd
    lo = np.nanmax(np.minimum(t1, t2), axis=1)
    hi = np.nanmin(np.maximum(t1, t2), axis=1)
    return ((lo <= hi) & (hi > 0)).reshape(H, W)


@pytest.mark.parametrize("dist", [None, [-0.25, 0.08, 0.001, -0.001, 0.0]], ids=["pinhole", "distorted"])
def test_box_outline_matches_exact_raycast(dist: list[float] | None) -> None:
    """The hull of the projected corners is the box's silhouette (exact up to pixel quantisation and
    the straight hull edges between distorted corners)."""
    cam = make_camera(160, 120, dist)
    proj = LimbProjector(cam)
    rng = np.random.default_rng(14)
    half = np.array([[0.1, 0.15, 0.19], [0.04, 0.015, 0.066]])  # a torso and a flat hand
    for _ in range(4):
        rot = [np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(2)]
        axes = np.array([r * np.sign(np.linalg.det(r)) for r in rot])[None]
        centre = np.array([[0.0, 0.0, 0.4], [0.1, 0.3, 0.6]])[None] + rng.normal(0, 0.05, (1, 2, 3))
        uv, depth, valid = proj.box_outlines(centre, axes, half, rounding=0.0)
        assert valid.all() and uv.shape[:2] == (1, 2) and 4 <= uv.shape[2] <= 8
        for l in range(2):
            c = np.zeros((cam.height, cam.width), np.uint8)
            cv2.fillConvexPoly(c, proj.fixed_point(uv[0, l]), 1, cv2.LINE_8, proj.shift)
            ref = raycast_box(cam, centre[0, l], axes[0, l], half[l])
            iou = (c.astype(bool) & ref).sum() / (c.astype(bool) | ref).sum()
            assert iou > LIMB_IOU_MIN, (l, iou)
            assert c.sum() == pytest.approx(proj.expected_pixels(uv)[0, l], rel=0.2)
    # the fully bevelled box lies between the box and its inscribed ellipsoid (every bevel plane is
    # tangent to it): points of the ellipsoid project inside the outline, up to the 0.5 px inset
    uv_r, _, _ = proj.box_outlines(centre, axes, half, rounding=1.0)
    assert np.all(proj.polygon_area(uv_r) < proj.polygon_area(uv))
    u = rng.normal(size=(400, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    for l in range(2):
        pts = cam.project(centre[0, l] + (u * half[l]) @ axes[0, l].T)
        poly = uv_r[0, l].astype(np.float32)
        inside = [cv2.pointPolygonTest(poly, (float(x), float(y)), True) for x, y in pts]
        assert min(inside) > -0.75, (l, min(inside))
    with pytest.raises(InvalidParameter):
        proj.box_outlines(centre, axes, half, rounding=1.5)


def test_limb_behind_camera_is_invalid() -> None:
    cam = make_camera(160, 120)
    proj = LimbProjector(cam)
    behind = cam.center + 0.5 * (cam.center - np.array([0.0, 0.0, 0.35]))
    A = np.array([[behind, [0.0, 0.0, 0.3]]])
    B = np.array([[behind + [0, 0, 0.1], [0.0, 0.0, 0.5]]])
    uv, depth, valid = proj.project(A, B, np.array([0.05, 0.05]))
    assert valid.tolist() == [[False, True]]
    assert proj.outside_fraction(uv, valid)[0, 0] == 1.0


# ---------------------------------------------------------------------------------------------- background
def test_foreground_mask_and_median() -> None:
    rng = np.random.default_rng(4)
    bg = rng.integers(0, 256, (20, 30, 3)).astype(np.uint8)
    img = bg.copy()
    img[5:10, 5:15, 1] = np.clip(img[5:10, 5:15, 1].astype(int) + 60, 0, 255).astype(np.uint8)
    img[5:10, 5:15, 1] = np.where(bg[5:10, 5:15, 1] > 190, 0, img[5:10, 5:15, 1])
    ref = np.abs(img.astype(int) - bg.astype(int)).max(axis=2) > 25
    np.testing.assert_array_equal(foreground_mask(img, bg, 25, gain_compensation=False), ref)
    np.testing.assert_array_equal(foreground_mask(img, bg, 25), ref)  # median gain is exactly 1 here
    assert ref[5:10, 5:15].all() and not ref[10:].any()
    # a global exposure change of +30 %: compensated, only the object remains foreground
    smooth = cv2.GaussianBlur(bg, (0, 0), 3)
    scene = smooth.copy()
    scene[5:10, 5:15] = (20, 240, 20)
    bright = np.clip(scene * 1.3, 0, 255).astype(np.uint8)
    bright[5:10, 5:15] = (20, 240, 20)
    obj = np.zeros(bg.shape[:2], bool)
    obj[5:10, 5:15] = True
    np.testing.assert_array_equal(foreground_mask(bright, smooth, 25), obj)
    assert foreground_mask(bright, smooth, 25, gain_compensation=False).mean() > 0.5
    # a background.png taken 2.5x darker than the video (another exposure): compensated as well
    dark = np.clip(0.4 * smooth.astype(np.float32) + 0.5, 0, 255).astype(np.uint8)
    scene_only = scene.copy()
    m = foreground_mask(scene_only, dark, 25)
    assert m[obj].all() and m[~obj].mean() < 0.02
    frames = [bg.copy() for _ in range(4)] + [img]
    np.testing.assert_array_equal(median_background(frames), bg)
    with pytest.raises(ShapeError):
        foreground_mask(img, bg[:-1])


# ---------------------------------------------------------------------------------------------- model
def test_reference_frame_matches_its_model(scene: dict) -> None:
    m = scene["model"]
    d = m.distances(scene["ref"], scene["q0"])
    # the reference pose on the reference frame: observed histograms are the model exactly
    vis = d["visible"][0]
    np.testing.assert_allclose(d["colour"][0] * (vis > 0.999), 0.0, atol=1e-12)
    assert m.limb_has_model.all()


def test_log_likelihood_finite_for_any_pose_in_limits(scene: dict, skeleton: Skeleton) -> None:
    m = scene["model"]
    rng = np.random.default_rng(5)
    Q = np.vstack([skeleton.random(rng, 150), skeleton.lower, skeleton.upper])
    ll = m.log_likelihood(scene["img1"], Q)
    assert ll.shape == (len(Q),)
    assert np.all(np.isfinite(ll))
    p = m.params
    L = len(skeleton.limbs)
    # every distance is in [0, 1]: the energy is bounded
    bound = (p.alpha_colour + p.alpha_texture + p.alpha_background) * L + p.alpha_missed + p.alpha_silhouette
    assert np.all(ll >= -p.scale * bound - 1e-9)
    assert np.all(ll <= 1e-12)


def test_terms_sum_and_prepare_reuse(scene: dict, skeleton: Skeleton) -> None:
    m = scene["model"]
    rng = np.random.default_rng(6)
    Q = skeleton.clamp(scene["q1"] + rng.normal(0, 0.2, (70, skeleton.nq)))  # > one chunk of 64
    prepared = m.prepare(scene["img1"])
    assert isinstance(prepared, PreparedFrame)
    ll = m.log_likelihood(prepared, Q)
    np.testing.assert_allclose(ll, m.log_likelihood(scene["img1"], Q), rtol=0, atol=1e-12)
    t = m.terms(prepared, Q)
    assert set(t) == {"colour", "texture", "background", "keypoints"}
    np.testing.assert_allclose(t["colour"] + t["texture"] + t["background"], ll, atol=1e-9)
    # batch results equal one-at-a-time results
    np.testing.assert_allclose([m.log_likelihood(prepared, q)[0] for q in Q[:5]], ll[:5], atol=1e-12)


def test_truth_beats_perturbations_on_handmade_scene(scene: dict, skeleton: Skeleton) -> None:
    m = scene["model"]
    rng = np.random.default_rng(7)
    q1 = scene["q1"]
    prepared = m.prepare(scene["img1"])
    Q = skeleton.clamp(q1 + math.radians(15) * rng.choice([-1, 1], size=(20, skeleton.nq)))
    truth = m.terms(prepared, q1)
    pert = m.terms(prepared, Q)
    for name in ("colour", "background"):
        assert truth[name][0] > pert[name].max(), name
    assert truth["texture"][0] > pert["texture"].mean()


def test_limb_outside_image_is_penalised(scene: dict, skeleton: Skeleton) -> None:
    m = scene["model"]
    q = scene["q1"].copy()
    # a camera zoomed in 3x: the head, the arms and the pelvis leave the frame
    cam = scene["camera"]
    tight = Camera(cam.K * np.array([[3, 1, 1], [1, 3, 1], [1, 1, 1]]), cam.R, cam.t, cam.width, cam.height)
    mt = ObservationModel(skeleton, tight, scene["ref"], scene["q0"], background=scene["bg"])
    d = mt.distances(scene["img1"], q)
    assert d["outside"].max() > 0.5
    out = d["outside"] > 0.99
    assert np.all(d["colour"][out] == 1.0) and np.all(d["background"][out] == 1.0)
    assert np.all(np.isfinite(mt.log_likelihood(scene["img1"], q)))
    # in the original camera everything is inside
    assert m.distances(scene["img1"], q)["outside"].max() == 0.0


@pytest.mark.parametrize("distance", ["exact", "marginal"])
def test_other_distance_options_agree_in_preference(scene: dict, skeleton: Skeleton, distance: str) -> None:
    params = LikelihoodParams(distance=distance)  # type: ignore[arg-type]
    m = ObservationModel(skeleton, scene["camera"], scene["ref"], scene["q0"], background=scene["bg"],
                         params=params)
    rng = np.random.default_rng(8)
    q1 = scene["q1"]
    Q = np.vstack([q1, skeleton.clamp(q1 + math.radians(20) * rng.choice([-1, 1], size=(4, skeleton.nq)))])
    d = m.distances(scene["img1"], Q)
    assert np.all((d["colour"] >= 0) & (d["colour"] <= 1))
    c = m.terms(scene["img1"], Q)["colour"]
    assert c[0] > c[1:].max()


def test_illumination_change_keeps_colour_preference(scene: dict, skeleton: Skeleton) -> None:
    """A darker frame (gain 0.7) still prefers the truth by colour (hue/saturation are gain-free)."""
    rng = np.random.default_rng(9)
    m = scene["model"]
    q1 = scene["q1"]
    dark = render(scene["camera"], skeleton, q1, scene["bg"], rng, gain=0.7)
    Q = np.vstack([q1, skeleton.clamp(q1 + math.radians(15) * rng.choice([-1, 1], size=(10, skeleton.nq)))])
    c = m.terms(dark, Q)["colour"]
    assert c[0] > c[1:].max()


def test_update_model(scene: dict, skeleton: Skeleton) -> None:
    m = ObservationModel(skeleton, scene["camera"], scene["ref"], scene["q0"], background=scene["bg"])
    before = m.model_colour.copy()
    m.update_model(scene["img1"], scene["q1"], rate=0.0)
    np.testing.assert_array_equal(m.model_colour, before)
    m.update_model(scene["img1"], scene["q1"], rate=1.0, min_visible=0.0)
    d = m.distances(scene["img1"], scene["q1"])
    upd = ~np.isclose(m.model_colour, before).all(axis=1)
    assert upd.any()
    vis = d["visible"][0] > 0.999
    np.testing.assert_allclose(d["colour"][0][upd & vis], 0.0, atol=1e-12)
    with pytest.raises(InvalidParameter):
        m.update_model(scene["img1"], scene["q1"], rate=1.5)


def test_input_validation(scene: dict, skeleton: Skeleton) -> None:
    m = scene["model"]
    with pytest.raises(ShapeError, match="camera is 320x240"):
        m.log_likelihood(scene["img1"][:100], scene["q1"])
    with pytest.raises(ShapeError):
        m.log_likelihood(scene["img1"], np.zeros((3, skeleton.nq + 1)))
    bad = np.tile(scene["q1"], (3, 1))
    bad[1, 2] = np.nan
    with pytest.raises(InvalidParameter, match="rows \\[1\\]"):
        m.log_likelihood(scene["img1"], bad)
    other = ObservationModel(skeleton, scene["camera"], scene["ref"], scene["q0"],
                             params=LikelihoodParams(work_width=100))
    with pytest.raises(ShapeError, match="another model"):
        m.log_likelihood(other.prepare(scene["img1"]), scene["q1"])
    with pytest.raises(InvalidParameter, match="alpha_colour"):
        LikelihoodParams(alpha_colour=-1.0)
    with pytest.raises(InvalidParameter, match="distance"):
        LikelihoodParams(distance="bogus")  # type: ignore[arg-type]


def test_no_background_disables_background_term(scene: dict, skeleton: Skeleton) -> None:
    m = ObservationModel(skeleton, scene["camera"], scene["ref"], scene["q0"])
    t = m.terms(scene["img1"], np.vstack([scene["q0"], scene["q1"]]))
    np.testing.assert_array_equal(t["background"], 0.0)
    assert t["colour"][1] > t["colour"][0]  # img1 shows q1


def test_silhouette_distance_is_one_minus_dice(scene: dict, skeleton: Skeleton) -> None:
    """d_S from the per-limb counts equals 1 - Dice of the painted model silhouette and the mask."""
    m = scene["model"]
    rng = np.random.default_rng(15)
    Q = np.vstack([scene["q1"], skeleton.clamp(scene["q1"] + rng.normal(0, 0.2, (3, skeleton.nq)))])
    prepared = m.prepare(scene["img1"])
    d = m.distances(prepared, Q)
    uv, depth, valid, _, _ = m._outlines(Q)
    labels = m.projector.paint(uv, depth, valid)
    fg = prepared.foreground
    for n in range(len(Q)):
        body = labels[n] > 0
        dice = 2 * (body & fg).sum() / (body.sum() + fg.sum())
        assert d["silhouette"][n] == pytest.approx(1 - dice, abs=1e-12)
    assert d["silhouette"][0] < d["silhouette"][1:].min()


def test_depth_error_along_the_ray_is_penalised(scene: dict, skeleton: Skeleton) -> None:
    """Monocular depth cue: the left hand moved 15 cm along its camera ray (IK keeps its image
    position) changes the arm's foreshortening; the silhouette term must prefer the truth."""
    from humim.ik import PositionGoal, PostureGoal, solve_ik

    m = scene["model"]
    q1 = scene["q1"]
    frames = [skeleton.end_effectors[r] for r in ("head", "left_hand", "right_hand")]
    g = skeleton.frame_positions(q1, frames)
    ray = g[1] - scene["camera"].center
    ray /= np.linalg.norm(ray)
    Q = [q1]
    for s in (-0.15, 0.15):
        t = g.copy()
        t[1] += s * ray
        res = solve_ik(skeleton, [PositionGoal(f, t[k]) for k, f in enumerate(frames)] + [PostureGoal(q1, 1e-3)],
                       q1)
        # the image position of the hand hardly changes (< 1.5 px at 320 px): only the arm's shape does
        moved = scene["camera"].project(skeleton.frame_positions(res.q, frames[1:2]))
        assert np.linalg.norm(moved - scene["camera"].project(g[1:2])) < 1.5
        Q.append(res.q)
    d = m.distances(scene["img1"], np.array(Q))
    assert d["silhouette"][0] < d["silhouette"][1:].min()
    ll = m.log_likelihood(scene["img1"], np.array(Q))
    assert ll[0] > ll[1:].max()


def test_scale_multiplies_log_likelihood(scene: dict, skeleton: Skeleton) -> None:
    m2 = ObservationModel(skeleton, scene["camera"], scene["ref"], scene["q0"], background=scene["bg"],
                          params=replace(scene["model"].params, scale=0.5 * scene["model"].params.scale))
    Q = np.vstack([scene["q0"], scene["q1"]])
    np.testing.assert_allclose(m2.log_likelihood(scene["img1"], Q),
                               0.5 * scene["model"].log_likelihood(scene["img1"], Q), rtol=1e-12)


def test_complete_background_fills_in_a_person_who_never_moved() -> None:
    """A 'person' (a textured block) that stays put in every frame is in the median; inside the
    person mask those pixels are inpainted from the scene around them (a smooth gradient, so
    within a few levels of it), while the pixels a moving part uncovered keep the median, and
    nothing outside the mask changes."""
    from humim.observation import complete_background

    h, w = 120, 160
    yy, xx = np.mgrid[0:h, 0:w]
    scene = np.dstack([40 + xx, 60 + yy, 200 - xx // 2]).astype(np.uint8)
    rng = np.random.default_rng(0)
    texture = rng.integers(0, 255, (40, 30, 3), dtype=np.uint8)
    frames = []
    for t in range(9):
        f = scene.copy()
        f[40:80, 60:90] = texture  # the still trunk
        f[20:35, 100 + 5 * t:115 + 5 * t] = 255  # a moving hand
        frames.append(f)
    median = median_background(frames)
    person = np.zeros((h, w), bool)
    person[35:85, 55:95] = True  # the trunk, dilated
    person[15:40, 95:120] = True  # where the hand was in the first frame
    filled, frac = complete_background(median, frames[0], person)
    trunk = (slice(40, 80), slice(60, 90))
    assert np.abs(median[trunk].astype(int) - scene[trunk]).mean() > 50  # the median shows the person
    assert np.abs(filled[trunk].astype(int) - scene[trunk]).mean() < 8  # filled in from the scene
    np.testing.assert_array_equal(filled[~person], median[~person])
    np.testing.assert_array_equal(filled[20:35, 100:105], median[20:35, 100:105])  # the hand moved away there
    assert 40 * 30 / (h * w) <= frac <= person.mean()
    with pytest.raises(ShapeError, match="person mask"):
        complete_background(median, frames[0], person[:-1])


def test_align_background_finds_a_moved_camera_and_leaves_a_still_one() -> None:
    """Phase correlation recovers a translation of background.png against the video to 0.1 px, with
    a person in the frame left out; below 1 px (a still camera) the background is returned as is."""
    from humim.observation import align_background

    rng = np.random.default_rng(2)
    scene = cv2.GaussianBlur(rng.integers(0, 256, (120, 160, 3)).astype(np.uint8), (0, 0), 2)
    M = np.float32([[1, 0, 5], [0, 1, -3]])
    moved = cv2.warpAffine(scene, M, (160, 120), borderMode=cv2.BORDER_REFLECT)  # the video's view
    person = np.zeros((120, 160), bool)
    person[30:90, 60:100] = True
    frame = moved.copy()
    frame[person] = (20, 200, 40)
    aligned, (dx, dy) = align_background(scene, frame, person)
    assert abs(dx - 5) < 0.1 and abs(dy + 3) < 0.1
    inner = np.s_[10:-10, 10:-10]
    assert cv2.absdiff(aligned, moved)[inner][~person[inner]].max() <= 2
    same, shift = align_background(moved, frame, person)
    assert shift == (0.0, 0.0) and same is moved


def test_align_background_does_not_move_a_plain_wall() -> None:
    """A textureless scene carries no evidence of a shift: phase correlation peaks at random there
    (measured: 0.01 against 0.47 on textured rooms), and the background is left alone."""
    from humim.observation import align_background

    for seed in range(3):
        rng = np.random.default_rng(seed)
        wall = np.full((240, 320, 3), 180.0)
        bg = np.clip(wall + rng.normal(0, 3, wall.shape), 0, 255).astype(np.uint8)
        frame = np.clip(wall + rng.normal(0, 3, wall.shape), 0, 255).astype(np.uint8)
        cv2.rectangle(frame, (130, 50), (190, 235), (60, 80, 120), -1)
        out, shift = align_background(bg, frame, max_shift=0.5)  # only the peak test can refuse
        assert shift == (0.0, 0.0) and out is bg
