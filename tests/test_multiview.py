"""Several views and depth: triangulation against exact projections, the depth term against closed forms and an
independent renderer's z-buffer, the multi-view likelihood against the sum of its views, the multi-camera clip
contract (io), and the tracker's jumps to keypoints located in 3-D."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from humim.camera import Camera
from humim.exceptions import ClipError, InvalidParameter, ShapeError
from humim.multiview import MultiFrame, MultiViewObservation, Points3D, triangulate, triangulate_keypoints
from humim.observation import FrameKeypoints, ObservationModel
from humim.observation.depth import DepthParams, DepthTerm, check_depth, keypoint_depth_offsets, points_from_depth
from humim.skeleton import Skeleton

TARGET = np.array([0.0, 0.0, 0.4])


def ring_cameras(n: int, *, dist: bool = False, size: tuple[int, int] = (320, 240)) -> list[Camera]:
    """n cameras 2.2 m from TARGET, 45 deg apart about z, the second onward with a lens of their own."""
    cams = []
    for i in range(n):
        a = math.radians(45.0 * i)
        eye = TARGET + 2.2 * np.array([math.cos(a), math.sin(a), 0.0]) + [0, 0, 0.3]
        d = np.array([-0.15, 0.04, 0.001, -0.001, 0.0]) if dist and i else None
        cams.append(Camera.look_at(eye, TARGET, width=size[0], height=size[1], hfov_deg=55 + 5 * i, dist=d))
    return cams


# ---------------------------------------------------------------------------------------------- triangulation
@pytest.mark.parametrize("n_views", [2, 3])
@pytest.mark.parametrize("dist", [False, True])
def test_triangulate_recovers_points_from_their_exact_projections(rng: np.random.Generator, n_views: int,
                                                                  dist: bool) -> None:
    """Exact pixels (lens distortion included) give back the points within 1e-6 m (cv2.undistortPoints
    iterates to 1e-12) and reproject within 1e-4 px."""
    cams = ring_cameras(n_views, dist=dist)
    X = TARGET + rng.uniform(-0.4, 0.4, (12, 3))
    uv = np.stack([c.project(X) for c in cams])
    got, res = triangulate(cams, uv, np.ones(uv.shape[:2]))
    assert np.abs(got - X).max() < 1e-6
    assert np.nanmax(res) < 1e-4


def test_triangulate_needs_two_views_per_point(rng: np.random.Generator) -> None:
    cams = ring_cameras(3)
    X = TARGET + rng.uniform(-0.3, 0.3, (3, 3))
    uv = np.stack([c.project(X) for c in cams])
    w = np.ones((3, 3))
    w[1:, 0] = 0.0  # point 0 seen by one camera only
    w[2, 1] = 0.0  # point 1 by two
    uv[1:, 0] = np.nan  # (and its unseen pixels may be anything)
    got, res = triangulate(cams, uv, w)
    assert np.isnan(got[0]).all() and np.isnan(res[:, 0]).all()
    assert np.abs(got[1:] - X[1:]).max() < 1e-6
    assert np.isnan(res[2, 1])
    with pytest.raises(ShapeError):
        triangulate(cams, uv[:2], w)


def _frame(uv: np.ndarray, w: np.ndarray, uv_s: np.ndarray | None = None, sigma: float = 4.0) -> FrameKeypoints:
    return FrameKeypoints(uv, w, sigma, uv if uv_s is None else uv_s, w)


def test_triangulate_keypoints_reads_a_swapped_view_the_way_the_geometry_agrees() -> None:
    """Keypoints (left, right) x 3; the second view's detector took left for right: as read the pairs do not
    meet, exchanged they do, so the points come back exactly, and with the first view as read (its side)."""
    cams = ring_cameras(2)
    X = np.array([[0.1, 0.25, 0.5], [0.1, -0.25, 0.5], [0.3, 0.2, 0.6], [0.3, -0.2, 0.6], [0.0, 0.15, 0.2],
                  [0.0, -0.15, 0.2]])
    swap = [1, 0, 3, 2, 5, 4]
    a, b = cams[0].project(X), cams[1].project(X)
    w = np.ones(6)
    frames = [_frame(a, w, a[swap]), _frame(b[swap], w, b)]  # view 1 as read is exchanged
    got = triangulate_keypoints(cams, frames)
    assert got is not None and got.source == "triangulation"
    assert got.n_located == 6
    assert np.abs(got.points - X).max() < 1e-6
    assert got.residual.max() < 1e-3


def test_triangulate_keypoints_drops_a_view_that_disagrees() -> None:
    """Three views, one keypoint 60 px off in the third, along the epipolar line of the second (so views 2 and 3
    agree on a wrong point): the pair most views agree with wins, and it is triangulated from the first two
    (exact); with only two views a keypoint they disagree on by far more than their σ is dropped."""
    cams = ring_cameras(3)
    X = TARGET + np.array([[0.1, 0.2, 0.1], [0.0, -0.2, 0.2], [0.05, 0.0, 0.35]])
    uv = [c.project(X) for c in cams]
    uv[2][1] += [60.0, 0.0]
    w = np.ones(3)
    got = triangulate_keypoints(cams, [_frame(u, w) for u in uv])
    assert got is not None and got.n_located == 3
    assert np.abs(got.points - X).max() < 1e-6
    # two views: a shift along the epipolar line (horizontal here) is a consistent other point; across it, not
    uv[2][1] += [-60.0, 60.0]
    two = triangulate_keypoints(cams[1:], [_frame(u, w) for u in uv[1:]])
    assert two is not None and two.weight[1] == 0 and np.isnan(two.points[1]).all()
    assert two.weight[0] > 0 and two.weight[2] > 0
    assert triangulate_keypoints(cams[:2], [_frame(uv[0], w), None]) is None


# ---------------------------------------------------------------------------------------------- depth term
@pytest.fixture(scope="module")
def front() -> Camera:
    return Camera.look_at(TARGET + [2.2, 0.0, 0.3], TARGET, width=320, height=240, hfov_deg=60)


@pytest.fixture(scope="module")
def rendered(upper_body: Skeleton, front: Camera) -> tuple[np.ndarray, np.ndarray]:
    """(q, exact depth [m, 0 where nothing]) of the model at a pose with the arms forward, from the synthetic
    renderer's ray caster (an independent drawing of the body: tapered capsules, ellipsoid head)."""
    from humim.synth import Renderer

    sk = upper_body.copy()
    q = sk.q_from_dict({"left_shoulder_flexion": 0.9, "right_shoulder_flexion": 0.5, "left_elbow_flexion": 0.6,
                        "right_elbow_flexion": 1.2})
    z = Renderer(sk, front).render_layers(q).depth
    return q, np.where(np.isfinite(z), z, 0.0).astype(np.float32)


def test_depth_term_closed_forms(upper_body: Skeleton, front: Camera) -> None:
    """No reading anywhere: every sample costs hole_cost ρ(-τ); a wall nearer than every limb: every sample is
    occluded, ρ(-τ); so the cost is α · L · that, whatever the pose (within the image)."""
    p = DepthParams()
    term = DepthTerm(upper_body, front, p)
    L = len(upper_body.limbs)
    rho_occ = math.log1p(p.occlusion**2 / (2 * p.sigma**2))
    Q = np.stack([upper_body.rest(), upper_body.q_from_dict({"left_shoulder_abduction": 0.8})])
    holes = term.cost(np.zeros((front.height, front.width), np.float32), Q)
    np.testing.assert_allclose(holes, p.alpha * L * p.hole_cost * rho_occ, rtol=1e-6)
    wall = term.cost(np.full((front.height, front.width), 0.5, np.float32), Q)
    np.testing.assert_allclose(wall, p.alpha * L * rho_occ, rtol=1e-6)
    assert np.all(DepthTerm(upper_body, front, DepthParams(alpha=0)).cost(np.zeros((240, 320)), Q) == 0)


def test_depth_term_box_surface_faces_the_camera(upper_body: Skeleton, front: Camera) -> None:
    """A box limb's samples sit on the box face toward the camera: at rest the thorax box (0.21 m deep along
    the camera's axis, seen from the front) is half its depth, 0.105 m, nearer than its axis, not its capsule
    radius (0.13 m)."""
    sk = upper_body
    term = DepthTerm(sk, front)
    l = [lb.name for lb in sk.limbs].index("thorax")
    q = sk.rest()
    uv, z = term.samples(q[None])
    R, t = sk.frame_placements_batch(q[None], [sk.frame_id(sk.limbs[l].frame)])
    lb = sk.limbs[l]
    axis = R[0, 0] @ (lb.start + 0.5 * (lb.end - lb.start)) + t[0, 0]  # middle sample's axis point
    ray = axis - front.center
    along = float(ray @ front.axis) / np.linalg.norm(ray)
    half = 0.5 * lb.size[0]  # the box's extent along world x (the camera looks along -x)
    expected = front.depth(axis[None])[0] - half / (abs(ray[0]) / np.linalg.norm(ray)) * along
    assert z[0, l, 2] == pytest.approx(expected, abs=1e-9)


def test_depth_term_prefers_the_rendered_pose(upper_body: Skeleton, front: Camera,
                                              rendered: tuple[np.ndarray, np.ndarray]) -> None:
    """Against the renderer's z-buffer, the rendered pose costs less than the same pose with a hand pushed
    10 cm along its camera ray (same image position: what one view cannot see), and at that pose the median
    residual of the samples with a reading is within 1 cm (capsules vs tapered capsules)."""
    from humim.ik import IKSolver, LineGoal, PositionGoal, PostureGoal

    q, depth = rendered
    sk = upper_body.copy()
    term = DepthTerm(sk, front)
    hand = sk.end_effectors["left_hand"]
    p = sk.frame_positions(q, [hand])[0]
    d = (p - front.center) / np.linalg.norm(p - front.center)
    moved = []
    for s in (-0.1, 0.1):
        goals = [PositionGoal(hand, p + s * d, 1.0), PostureGoal(q, 1e-3)]
        for role in ("head", "right_hand"):
            f = sk.end_effectors[role]
            goals.append(PositionGoal(f, sk.frame_positions(q, [f])[0], 1.0))
        qm = IKSolver(sk).solve(goals, q).q
        assert np.linalg.norm(sk.frame_positions(qm, [hand])[0] - (p + s * d)) < 0.01
        moved.append(qm)
    cost = term.cost(depth, np.stack([q, *moved]))
    assert cost[0] < cost[1] - 3 and cost[0] < cost[2] - 3  # nats
    uv, z = term.samples(q[None])
    iu, iv = np.rint(uv[0, ..., 0]).astype(int), np.rint(uv[0, ..., 1]).astype(int)
    ok = (iu >= 0) & (iu < front.width) & (iv >= 0) & (iv < front.height)
    obs = depth[iv[ok], iu[ok]]
    e = (obs - z[0][ok])[obs > 0]
    assert np.median(np.abs(e)) < 0.01
    _ = LineGoal  # (imported with the others)


def test_check_depth_and_points_from_depth(front: Camera) -> None:
    """A wall at z = 2 m: a keypoint's point is its ray at 2 m plus its offset; holes, NaN and negative readings
    are no reading; a window that is mostly holes gives no point."""
    wall = np.full((front.height, front.width), 2.0, np.float32)
    uv = np.array([[160.0, 120.0], [40.5, 200.0], [10.0, 10.0], [500.0, 10.0]])
    w = np.array([1.0, 0.8, 1.0, 1.0])
    holed = wall.copy()
    holed[5:16, 5:16] = 0.0
    pts, pw = points_from_depth(front, uv, w, holed, np.array([0.05, 0.0, 0.0, 0.0]))
    for i, off in ((0, 0.05), (1, 0.0)):
        assert front.depth(pts[i][None])[0] == pytest.approx(2.0 + off, abs=1e-9)
        assert np.abs(front.project(pts[i][None])[0] - uv[i]).max() < 1e-6
    assert np.isnan(pts[2:]).all() and (pw[2:] == 0).all() and pw[1] == 0.8
    bad = wall.copy()
    bad[0, 0], bad[0, 1] = np.nan, -3.0
    clean = check_depth(bad, front)
    assert clean.dtype == np.float32 and clean[0, 0] == 0 and clean[0, 1] == 0
    with pytest.raises(ShapeError, match="240, 320"):
        check_depth(wall[:10], front)


def test_keypoint_depth_offsets_are_inside_the_limbs(upper_body: Skeleton) -> None:
    """The hand frame sits inside the hand box's capsule, the head frame inside the skull; a point on no limb
    (offset 0) is possible for other models: offsets are in [0, the largest radius]."""
    names = ["head", "left_hand", "left_elbow"]
    off = keypoint_depth_offsets(upper_body, upper_body.frame_ids([upper_body.keypoints[n] for n in names]))
    assert np.all(off >= 0) and np.all(off <= max(lb.radius for lb in upper_body.limbs))
    assert off[1] > 0.01 and off[2] > 0.02


def test_depth_params_are_checked() -> None:
    with pytest.raises(InvalidParameter, match="sigma"):
        DepthParams(sigma=0.0)
    with pytest.raises(InvalidParameter, match="samples"):
        DepthParams(samples=0)


# ---------------------------------------------------------------------------------------------- multi-view model
@pytest.fixture(scope="module")
def two_views(upper_body: Skeleton) -> tuple[list[ObservationModel], list[np.ndarray], np.ndarray]:
    """Two observation models of a rendered pose (front and 45 deg), with their images."""
    from humim.synth import Renderer

    sk = upper_body.copy()
    q = sk.q_from_dict({"left_shoulder_abduction": 0.7, "right_elbow_flexion": 1.0})
    cams = ring_cameras(2)
    models, images = [], []
    for c in cams:
        r = Renderer(sk, c, seed=3)
        img, _ = r.render(q)
        bg = r.background
        models.append(ObservationModel(sk, c, img, q, background=bg))
        images.append(img)
    return models, images, q


def test_multiview_likelihood_is_the_sum_of_its_views(two_views, rng: np.random.Generator) -> None:
    models, images, q = two_views
    mv = MultiViewObservation(models, names=["front", "left45"])
    frame = mv.prepare(images)
    assert isinstance(frame, MultiFrame) and mv.prepare(frame) is frame
    Q = np.stack([q, *(models[0].skeleton.clamp(q + 0.1 * rng.standard_normal(q.shape)) for _ in range(5))])
    total = mv.log_likelihood(frame, Q)
    parts = [m.log_likelihood(f, Q) for m, f in zip(models, frame.views, strict=True)]
    np.testing.assert_allclose(total, parts[0] + parts[1], rtol=1e-12)
    terms = mv.terms(frame, Q)
    np.testing.assert_allclose(sum(terms.values()), total, rtol=1e-9)
    assert np.all(terms["depth"] == 0)
    d = mv.distances(frame, Q)
    s = [m.distances(f, Q)["silhouette"] for m, f in zip(models, frame.views, strict=True)]
    np.testing.assert_allclose(d["silhouette"], 0.5 * (s[0] + s[1]))
    assert int(np.argmax(total)) == 0  # the rendered pose wins
    with pytest.raises(ShapeError, match="2 images"):
        mv.prepare(images[:1])
    with pytest.raises(ShapeError, match="MultiFrame"):
        mv.log_likelihood(frame.views[0], Q)
    with pytest.raises(InvalidParameter, match="depth terms"):
        MultiViewObservation(models, [None])


def test_blob_points_meet_at_the_hands(two_views) -> None:
    """The hands' skin-coloured blobs of two views, paired and triangulated, include a point within 6 cm of each
    hand (blob centroids at the working resolution: 4 px ~ 2 cm at 2.2 m, and the visible skin differs between
    views); computed once per frame; one view gives none."""
    models, images, q = two_views
    sk = models[0].skeleton
    hand_limbs = [i for i, lb in enumerate(sk.limbs) if "hand" in lb.name]
    mv = MultiViewObservation(models)
    frame = mv.prepare(images)
    P, S = mv.blob_points(frame, hand_limbs)
    hands = sk.frame_positions(q, [sk.end_effectors[r] for r in ("left_hand", "right_hand")])
    assert len(P) >= 2 and np.all(np.diff(S) <= 0)
    assert np.all(np.linalg.norm(P[:, None] - hands[None], axis=-1).min(axis=0) < 0.06)
    assert mv.blob_points(frame, hand_limbs)[0] is P
    one = MultiViewObservation(models[:1])
    assert len(one.blob_points(one.prepare(images[:1]), hand_limbs)[0]) == 0


def test_blob_points_from_depth(two_views, upper_body: Skeleton) -> None:
    """One view with its depth (the renderer's z-buffer): the hands' blobs at their readings, pushed the hand's
    depth inside the body farther, come within 6 cm of the hands."""
    from humim.synth import Renderer

    models, images, q = two_views
    sk = models[0].skeleton
    hand_limbs = [i for i, lb in enumerate(sk.limbs) if "hand" in lb.name]
    z = Renderer(sk, models[0].camera, seed=3).render_layers(q).depth
    depth = np.where(np.isfinite(z), z, 0.0).astype(np.float32)
    one = MultiViewObservation(models[:1], [DepthTerm(sk, models[0].camera)])
    frame = one.prepare(images[:1], depth=[depth])
    P, _ = one.blob_points(frame, hand_limbs)
    hands = sk.frame_positions(q, [sk.end_effectors[r] for r in ("left_hand", "right_hand")])
    assert np.all(np.linalg.norm(P[:, None] - hands[None], axis=-1).min(axis=0) < 0.06)


# ---------------------------------------------------------------------------------------------- tracker jumps
def test_end_effector_tracker_jumps_to_points_located_in_3d(upper_body: Skeleton, two_views) -> None:
    """With a frame whose left hand and elbow are located in 3-D, keypoint_fraction of the particles put the
    left hand there (a flat likelihood keeps them all), and none jumps without located points."""
    from dataclasses import replace

    from humim.observation import KeypointEvidence
    from humim.trackers import EndEffectorTracker, TrackerSettings

    models, images, q = two_views
    sk = models[0].skeleton
    names = ["left_wrist", "left_elbow", "left_index", "left_pinky", "left_ear", "right_ear"]
    ev = KeypointEvidence(sk, models[0].camera, names)
    model = ObservationModel(sk, models[0].camera, images[0], q, background=None, keypoints=ev)

    class Flat(MultiViewObservation):
        """The same frames, a flat likelihood: the particles show the proposal alone."""

        def log_likelihood(self, frame: MultiFrame, Q: np.ndarray) -> np.ndarray:
            return np.zeros(len(np.atleast_2d(Q)))

    mv = Flat([model])
    target = sk.frame_positions(q, [sk.end_effectors["left_hand"]])[0] + [0.0, 0.08, 0.12]  # reachable
    elbow = sk.frame_positions(q, [sk.keypoints["left_elbow"]])[0]
    pts = np.full((ev.n_model, 3), np.nan)
    wts = np.zeros(ev.n_model)
    for name, x in (("left_hand", target), ("left_elbow", elbow)):
        pts[ev.model_names.index(name)] = x
        wts[ev.model_names.index(name)] = 1.0
    base = mv.prepare([images[0]])
    frame = MultiFrame(base.views, base.depth, Points3D(pts, wts, np.zeros(ev.n_model)))
    s = replace(TrackerSettings(n_particles=20, seed=1, keypoint_fraction=0.5), detection_fraction=0.0)
    trk = EndEffectorTracker(sk, models[0].camera, mv, q, s)
    trk.step(base)  # frame 0: weighed at q
    trk.step(frame)
    hands = sk.frame_placements_batch(trk.pf.aux["q"], [sk.frame_id(sk.end_effectors["left_hand"])])[1][:, 0]
    near = np.linalg.norm(hands - target, axis=1) < 0.01
    assert trk.keypoint_jumps == 10 and 5 <= near.sum() <= 15  # 0.5 x 20 jumped; the flat weights keep ~them
    quiet = EndEffectorTracker(sk, models[0].camera, mv, q, s)
    quiet.step(base)
    quiet.step(base)
    assert quiet.keypoint_jumps == 0


# ---------------------------------------------------------------------------------------------- the clip contract
def _multi_clip(folder: Path, names: tuple[str, ...] = ("front", "side"), frames: int = 3,
                depth: bool = True) -> Path:
    """A tiny multi-camera clip by hand (not the synthesiser): scene.json 'cameras', videos/, backgrounds/,
    depth/<name>/."""
    from humim.io import VideoWriter

    cams = ring_cameras(len(names), size=(64, 48))
    folder.mkdir(parents=True, exist_ok=True)
    scene = {"cameras": {n: c.to_json() for n, c in zip(names, cams, strict=True)}, "fps": 10}
    (folder / "scene.json").write_text(json.dumps(scene))
    (folder / "init.json").write_text(json.dumps({"joints": {}}))
    for n, c in zip(names, cams, strict=True):
        (folder / "videos").mkdir(exist_ok=True)
        (folder / "backgrounds").mkdir(exist_ok=True)
        with VideoWriter(folder / "videos" / f"{n}.avi", 10, (c.width, c.height)) as w:
            for i in range(frames):
                w.write(np.full((c.height, c.width, 3), 40 * i, np.uint8))
        cv2.imwrite(str(folder / "backgrounds" / f"{n}.png"), np.zeros((c.height, c.width, 3), np.uint8))
        if depth:
            d = folder / "depth" / n
            d.mkdir(parents=True, exist_ok=True)
            for i in range(frames):
                cv2.imwrite(str(d / f"{i:06d}.png"), np.full((c.height, c.width), 1500 + i, np.uint16))
    return folder


def test_load_views_reads_the_multi_camera_contract(tmp_path: Path) -> None:
    from humim.io import load_clip, load_views, scene_cameras

    folder = _multi_clip(tmp_path / "clip")
    assert scene_cameras(folder / "scene.json") == ["front", "side"]
    first = load_clip(folder)  # a multi-camera clip read as one camera: the first
    assert first.camera_name == "front" and first.views == ["front", "side"]
    assert first.video == folder / "videos" / "front.avi" and first.background is not None
    views = load_views(folder, ["side", "front"])
    assert [v.camera_name for v in views] == ["side", "front"]
    assert views[0].camera.width == 64 and views[0].depth == folder / "depth" / "side"
    d = views[0].depth_frames()
    assert len(d) == 3 and d[2].dtype == np.float32 and float(d[2][0, 0]) == pytest.approx(1.502)
    with pytest.raises(ClipError, match="no camera 'back'"):
        load_views(folder, ["back"])
    with pytest.raises(ClipError, match="named twice"):
        load_views(folder, ["front", "front"])


def test_multi_camera_contract_errors_name_the_file(tmp_path: Path) -> None:
    from humim.io import load_views

    folder = _multi_clip(tmp_path / "clip")
    (folder / "videos" / "side.avi").unlink()
    with pytest.raises(ClipError, match=r"no video of camera 'side' \(looked for videos/side.mp4"):
        load_views(folder)
    folder = _multi_clip(tmp_path / "clip2")
    cv2.imwrite(str(folder / "depth" / "front" / "000001.png"), np.zeros((48, 64, 3), np.uint8))
    reader = load_views(folder)[0].depth_frames()
    with pytest.raises(ClipError, match="000001.png: a depth image must be a single-channel 16-bit PNG"):
        reader[1]
    cv2.imwrite(str(folder / "depth" / "front" / "000002.png"), np.zeros((10, 64), np.uint16))
    with pytest.raises(ClipError, match="000002.png: depth image is 64x10, its camera is 64x48"):
        reader[2]
    with pytest.raises(ClipError, match="no depth image for frame 7"):
        reader[7]
    scene = json.loads((folder / "scene.json").read_text())
    scene["cameras"] = []
    (folder / "scene.json").write_text(json.dumps(scene))
    with pytest.raises(ClipError, match="'cameras' must be an object"):
        load_views(folder)


def test_a_single_camera_clip_is_one_view(tmp_path: Path) -> None:
    from humim.io import VideoWriter, load_views, write_scene

    cam = ring_cameras(1, size=(64, 48))[0]
    write_scene(tmp_path, cam, 10)
    with VideoWriter(tmp_path / "video.avi", 10, (64, 48)) as w:
        w.write(np.zeros((48, 64, 3), np.uint8))
    views = load_views(tmp_path)
    assert len(views) == 1 and views[0].camera_name is None and views[0].depth is None
    with pytest.raises(ClipError, match="holds one camera"):
        load_views(tmp_path, ["a", "b"])


# ---------------------------------------------------------------------------------------------- end to end
@pytest.fixture(scope="module")
def synth_views(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A rendered clip with three cameras and depth (humim synth --cameras 3 --depth), 1.6 s at 320x240."""
    from humim.synth import SynthSettings, make_clip

    return make_clip(tmp_path_factory.mktemp("views") / "abduction",
                     SynthSettings(seconds=1.6, fps=10, width=320, height=240, motion="shoulder_abduction", seed=2,
                                   cameras=3, depth=True, video="png"), progress=False)


@pytest.mark.slow
def test_track_views_with_perfect_keypoints_is_metric(synth_views: Path, tmp_path: Path) -> None:
    """Two views with perfect 2-D keypoints (the truth's projections, triangulated exactly): the 3-D error of
    head, hands and elbows stays within 40 mm (one view with the same keypoints leaves depth open: it is the
    reference, and worse); the result folder says which views were used; humim eval reads the clip."""
    from helpers import load_benchmark

    from humim.io import load_views
    from humim.metrics import evaluate
    from humim.pipeline import track_views
    from humim.trackers import TrackerSettings

    bench = load_benchmark("views")
    views = load_views(synth_views, ["front", "left45"])
    det = {c.camera_name: bench.truth_detections(c) for c in views}
    s = TrackerSettings(n_particles=15, seed=0)
    two = track_views(views, tmp_path / "two", settings=s, detections=det, progress=False, depth=False)
    one = track_views(views[:1], tmp_path / "one", settings=s, detections={"front": det["front"]},
                      progress=False, depth=False)
    assert two.views["names"] == ["front", "left45"] and two.views["depth"] == []
    assert two.views["keypoints_located_per_frame"] >= 8  # head, shoulders, elbows, wrists, hands, pelvis
    assert one.views["keypoints_located_per_frame"] == 0
    e2 = evaluate(tmp_path / "two", synth_views).mean_3d_error_mm_head_hands_elbows
    e1 = evaluate(tmp_path / "one", synth_views).mean_3d_error_mm_head_hands_elbows
    assert e2 < 40.0 and e2 < e1
    summary = json.loads((tmp_path / "two" / "summary.json").read_text())
    assert summary["complete"] and set(summary["views"]["per_view"]) == {"front", "left45"}
    from humim.observation import KeypointParams

    # detections in two views: the keypoint term weighs alpha_views; one view's keeps alpha
    assert summary["views"]["keypoint_alpha"] == KeypointParams().alpha_views != KeypointParams().alpha
    one_summary = json.loads((tmp_path / "one" / "summary.json").read_text())
    assert one_summary["views"]["keypoint_alpha"] == KeypointParams().alpha


@pytest.mark.slow
def test_track_views_with_depth_and_the_cli(synth_views: Path, tmp_path: Path) -> None:
    """humim track on a multi-camera clip: --views front --depth tracks one camera with its depth images
    (summary.json says so, the depth term is in the settings), with --overlay the views side by side."""
    from humim.cli import main

    out = tmp_path / "rgbd"
    assert main(["track", str(synth_views), "--out", str(out), "--views", "front", "--depth", "--particles", "10",
                 "--no-detect", "--max-frames", "6", "--no-refine-init"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["views"]["names"] == ["front"] and summary["views"]["depth"] == ["front"]
    assert summary["settings"]["depth"]["sigma"] == DepthParams().sigma and summary["frames_done"] == 6
    out2 = tmp_path / "two"
    assert main(["track", str(synth_views), "--out", str(out2), "--views", "front,left", "--no-depth",
                 "--particles", "8", "--no-detect", "--max-frames", "3", "--overlay", "--no-refine-init"]) == 0
    from humim.io import open_video

    with open_video(out2 / "overlay.mp4") as r:
        assert r.size == (640, 240)  # two 320x240 views side by side
    summary2 = json.loads((out2 / "summary.json").read_text())
    assert summary2["views"]["depth"] == []
    # as track_clip's: per-frame uncertainty and flags, poses.csv smoothed, the frames as tracked kept
    assert summary2["reliability"]["frames"] == 3 and summary2["reliability"]["raw"] == "poses_raw.csv"
    from humim.pipeline import _VIEWS_SMOOTHING

    # smoothed within the keypoints (docs/views.md), and summary.json says how
    sm = summary2["reliability"]["smoothing"]
    assert sm["accel"] in _VIEWS_SMOOTHING.ladder and sm["guard"]["tolerance"] == _VIEWS_SMOOTHING.tolerance
    assert sm["tried"][-1]["accel"] == sm["accel"]
    from humim.export import read_poses

    track = read_poses(out2 / "poses.csv")
    assert track.sd is not None and np.all(np.isfinite(track.sd)) and np.all(track.sd > 0)
    assert (out2 / "poses_raw.csv").is_file()


def test_measure_body_recovers_segment_factors(upper_body: Skeleton) -> None:
    """Keypoints of a body with known factors, at several poses, as if triangulated: the measured length factors
    come back (arm segments exactly: their keypoints are the segment's ends; shoulder width and trunk, measured
    across the shoulders and to their midpoint, within 2 %); a segment seen in too few frames keeps 1."""
    from humim.body import BodyShape, apply_body
    from humim.multiview import MIN_BODY_FRAMES, measure_body

    truth = BodyShape(1.0, {"upper_arm": 1.12, "forearm": 0.9, "shoulder_width": 1.06, "trunk": 0.95})
    body = apply_body(upper_body, truth)
    names = ["head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
             "left_hand", "right_hand", "pelvis"]
    rng = np.random.default_rng(3)
    points = []
    for _ in range(8):
        q = body.clamp(body.rest() + 0.3 * rng.standard_normal(body.nq))
        P = body.frame_positions(q, [body.keypoints[n] for n in names])
        points.append(Points3D(P, np.ones(len(names)), np.zeros(len(names))))
    shape, notes = measure_body(upper_body, names, points)
    for seg in ("upper_arm", "forearm"):
        assert shape.lengths[seg] == pytest.approx(truth.lengths[seg], rel=1e-6)
    for seg in ("shoulder_width", "trunk"):
        assert shape.lengths[seg] == pytest.approx(truth.lengths[seg], rel=0.02)
    assert notes["upper_arm"]["frames"] == 16  # both sides
    few, _ = measure_body(upper_body, names, points[: MIN_BODY_FRAMES - 1])
    assert "trunk" not in few.lengths and few.lengths["upper_arm"] == pytest.approx(1.12, rel=1e-6)


@pytest.mark.slow
def test_track_views_finds_the_person_again_after_frames_without_them(synth_views: Path, tmp_path: Path) -> None:
    """Frames 6-9 of every view show the empty scene (no person, no detection): they are flagged no_person
    (no pose in poses.csv), and at frame 10, the person back, the tracker starts again from the reference
    view's detections (as track_clip does), so the frames after the gap are tracked about as well as before."""
    import shutil

    import cv2
    from helpers import load_benchmark

    from humim.export import read_poses
    from humim.io import load_views
    from humim.metrics import evaluate
    from humim.pipeline import track_views
    from humim.trackers import TrackerSettings

    folder = tmp_path / "gap"
    shutil.copytree(synth_views, folder)
    bench = load_benchmark("views")
    det = {}
    for c in load_views(folder, ["front", "left45"]):
        empty = cv2.imread(str(folder / "backgrounds" / f"{c.camera_name}.png"))
        for f in sorted((folder / "frames" / c.camera_name).iterdir())[6:10]:
            cv2.imwrite(str(f), empty)
        d = bench.truth_detections(c)
        d.uv[6:10] = np.nan
        d.confidence[6:10] = 0.0
        det[c.camera_name] = d
    out = tmp_path / "out"
    from humim.exceptions import HumimWarning

    with pytest.warns(HumimWarning, match="frame 6: no person visible"):
        s = track_views(folder, out, views=["front", "left45"], settings=TrackerSettings(n_particles=15, seed=0),
                        detections=det, progress=False, depth=False, body="model")
    assert s.reliability["reacquired_at"] == [10], s.reliability
    assert s.reliability["no_person_runs"] == [[6, 9]], s.reliability
    track = read_poses(out / "poses.csv")
    assert np.all(np.isnan(track.q[6:10])) and np.all(np.isfinite(track.q[10:]))
    m = evaluate(out, folder)
    before, after = np.nanmean(m.errors_2d_px[:6]), np.nanmean(m.errors_2d_px[10:])
    assert after < before + 3.0, (before, after)
