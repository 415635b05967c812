"""2-D keypoint evidence and the fits built on it, against closed-form cases and exact projections."""

from __future__ import annotations

import math

import numpy as np
import pytest

from humim.body import BodyShape, apply_body, segment_lengths
from humim.camera import Camera
from humim.fitting import FitSettings, first_pose, fit_body, fit_pose, place_camera
from humim.observation import KeypointEvidence, KeypointParams, ObservationModel
from humim.observation.keypoints import mirror_name
from humim.skeleton import DEFAULT_END_EFFECTORS, DEFAULT_REST, DEFAULT_URDF, Skeleton

#: A detector vocabulary (BlazePose's names, in its order)
NAMES = ["nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye", "right_eye_outer",
         "left_ear", "right_ear", "mouth_left", "mouth_right", "left_shoulder", "right_shoulder", "left_elbow",
         "right_elbow", "left_wrist", "right_wrist", "left_pinky", "right_pinky", "left_index", "right_index",
         "left_thumb", "right_thumb", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
         "left_heel", "right_heel", "left_foot_index", "right_foot_index"]
#: landmark -> the default model's keypoint it sits on in these tests
ON = {"left_ear": "head", "right_ear": "head", "left_shoulder": "left_shoulder", "right_shoulder": "right_shoulder",
      "left_elbow": "left_elbow", "right_elbow": "right_elbow", "left_wrist": "left_wrist",
      "right_wrist": "right_wrist",
      "left_index": "left_hand", "left_pinky": "left_hand", "right_index": "right_hand", "right_pinky": "right_hand",
      "left_hip": "pelvis", "right_hip": "pelvis"}


def _camera(width: int = 640, height: int = 480) -> Camera:
    return Camera.look_at([2.4, 0.1, 0.75], [0.0, 0.0, 0.4], width=width, height=height, hfov_deg=60)


def detections(sk: Skeleton, cam: Camera, q: np.ndarray, conf: float = 0.9) -> tuple[np.ndarray, np.ndarray]:
    """Landmarks exactly where the model's keypoints project at q (the others undetected)."""
    uv = np.full((len(NAMES), 2), np.nan)
    c = np.zeros(len(NAMES))
    pos = sk.keypoint_positions(q)
    names = list(sk.keypoints)
    for j, n in enumerate(NAMES):
        if n in ON and ON[n] in names:
            uv[j] = cam.project(pos[names.index(ON[n])][None])[0]
            c[j] = conf
    return uv, c


@pytest.fixture(scope="module")
def sk() -> Skeleton:
    return Skeleton.default()


def test_matching_and_swap(sk: Skeleton) -> None:
    cam = _camera()
    ev = KeypointEvidence(sk, cam, NAMES)
    assert ev.model_names == ["head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist",
                              "right_wrist", "left_hand", "right_hand", "pelvis"]
    uv, c = detections(sk, cam, sk.rest())
    c[NAMES.index("left_index")] = 0.2  # one of the hand's two landmarks below min_confidence: no left hand
    t = ev.frame(uv, c)
    w = dict(zip(ev.model_names, t.weight, strict=True))
    assert w["left_hand"] == 0 and w["right_hand"] == pytest.approx(0.9) and t.n_detected == 9
    # swapped: left reads the right landmarks
    i, j = ev.model_names.index("left_elbow"), ev.model_names.index("right_elbow")
    np.testing.assert_allclose(t.uv_swapped[i], t.uv[j])
    assert mirror_name("left_x") == "right_x" and mirror_name("nose") == "nose"
    # sigma: a fraction of the torso (shoulder centre to hip centre) in pixels
    sh = 0.5 * (uv[11] + uv[12])
    hip = 0.5 * (uv[23] + uv[24])
    assert t.sigma == pytest.approx(KeypointParams().sigma_torso * np.linalg.norm(sh - hip))


def test_cost_is_zero_at_the_detections_robust_far_and_tolerates_swaps(sk: Skeleton) -> None:
    cam = _camera()
    p = KeypointParams()
    ev = KeypointEvidence(sk, cam, NAMES, p)
    q = sk.rest()
    uv, c = detections(sk, cam, q)
    t = ev.frame(uv, c)
    pts = sk.frame_positions(q, ev.frame_ids)[None]
    assert ev.cost(t, pts)[0] == pytest.approx(0.0, abs=1e-12)
    # one keypoint moved d px: alpha * c * log(1 + d^2 / (2 sigma^2)) exactly, growing only logarithmically
    k = ev.model_names.index("left_hand")
    for d in (3.0, 30.0, 300.0):
        moved = uv.copy()
        moved[[NAMES.index("left_index"), NAMES.index("left_pinky")]] += [d, 0.0]
        got = ev.cost(ev.frame(moved, c), pts)[0]
        assert got == pytest.approx(min(p.alpha * 0.9 * math.log1p(d * d / (2 * t.sigma ** 2)),
                                        p.swap_penalty + p.alpha * 0.9 * _swapped_cost(ev, t, pts, k, d)), rel=1e-9)
    # detections with left and right exchanged cost just the swap penalty
    mirrored = uv[[NAMES.index(mirror_name(n)) for n in NAMES]]
    assert ev.cost(ev.frame(mirrored, c), pts)[0] == pytest.approx(p.swap_penalty)


def _swapped_cost(ev: KeypointEvidence, t, pts: np.ndarray, k: int, d: float) -> float:
    """Reference: the swapped reading's cost with keypoint k moved by d px (sum over keypoints / (alpha c))."""
    uv = ev.camera.project(pts[0])
    us = t.uv_swapped.copy()
    us[ev.model_names.index(mirror_name(ev.model_names[k]))] += [d, 0.0]
    return float(np.sum(np.log1p(np.sum((uv - us) ** 2, axis=1) / (2 * t.sigma ** 2))))


def test_observation_model_adds_the_keypoint_term(sk: Skeleton, rng: np.random.Generator) -> None:
    cam = _camera(320, 240)
    q = sk.rest()
    img = np.full((240, 320, 3), 128, np.uint8)
    ev = KeypointEvidence(sk, cam, NAMES)
    with_kp = ObservationModel(sk, cam, img, q, keypoints=ev)
    plain = ObservationModel(sk, cam, img, q)
    Q = sk.clamp(q + rng.normal(0, 0.2, (70, sk.nq)))  # more than one chunk
    uv, c = detections(sk, cam, sk.clamp(q + 0.1))
    t = ev.frame(uv, c)
    pts = np.stack([sk.frame_positions(x, ev.frame_ids) for x in Q])
    np.testing.assert_allclose(with_kp.log_likelihood(with_kp.prepare(img, t), Q),
                               plain.log_likelihood(img, Q) - ev.cost(t, pts), atol=1e-9)
    np.testing.assert_allclose(with_kp.log_likelihood(img, Q), plain.log_likelihood(img, Q), atol=1e-12)


def test_fit_pose_recovers_a_pose_from_its_projections(sk: Skeleton, rng: np.random.Generator) -> None:
    cam = _camera()
    ev = KeypointEvidence(sk, cam, NAMES)
    for _ in range(3):
        truth = sk.clamp(sk.rest() + rng.normal(0, 0.25, sk.nq))
        t = ev.frame(*detections(sk, cam, truth))
        f = fit_pose(sk, cam, ev, t, sk.clamp(truth + rng.normal(0, 0.05, sk.nq)))
        assert f.error_px < 0.5 and not f.swapped and f.n_keypoints == 10


def test_first_pose_from_rest_finds_seated_exercise_poses(sk: Skeleton) -> None:
    """Arms raised sideways, forward, one bent: the first pose from the rest pose reaches every keypoint
    within 1.5 px, and the 3-D keypoints within 6 cm, choosing arm configurations by the silhouette
    stand-in here: the distance to the truth in joint space (the real score is the likelihood)."""
    cam = _camera()
    ev = KeypointEvidence(sk, cam, NAMES)
    poses = [{"left_shoulder_abduction": 1.6, "right_shoulder_abduction": 1.5},
             {"left_shoulder_flexion": 1.4, "right_elbow_flexion": 1.9, "right_shoulder_flexion": 0.5}]
    for p in poses:
        truth = sk.q_from_dict(p)
        t = ev.frame(*detections(sk, cam, truth))
        fp = first_pose(sk, cam, ev, t, sk.rest(), score=lambda Q, truth=truth: -np.sum((Q - truth) ** 2, axis=1))
        assert fp.fit.error_px < 1.5
        err = np.linalg.norm(sk.keypoint_positions(fp.q) - sk.keypoint_positions(truth), axis=1)
        assert err.max() < 0.06, dict(zip(sk.keypoints, err.round(3), strict=True))
        assert set(fp.chosen) == {"left", "right"}


def test_fit_body_recovers_segment_lengths(sk: Skeleton, rng: np.random.Generator) -> None:
    """A person with other proportions seen in 8 poses, from a calibrated camera, fixed root: every fitted
    segment length within 3 % of the truth, and the reprojection error falls to under a pixel."""
    cam = _camera()
    body = BodyShape(1.06, {"upper_arm": 0.92, "forearm": 1.08, "shoulder_width": 1.1, "trunk": 0.95})
    person = apply_body(sk, body)
    ev = KeypointEvidence(sk, cam, NAMES)
    Q = [person.q_from_dict({"left_shoulder_abduction": a, "right_shoulder_flexion": f, "left_elbow_flexion": e,
                             "right_elbow_flexion": 1.2 - e}) for a, f, e in rng.uniform([0.2, 0.2, 0.2],
                                                                                         [1.6, 1.4, 1.2], (8, 3))]
    targets = [ev.frame(*detections(person, cam, q)) for q in Q]
    fit = fit_body(sk, cam, ev, list(range(8)), targets, Q[0] + 0.05)
    truth = segment_lengths(person)
    for seg in ("upper_arm", "forearm", "shoulder_width", "trunk"):
        assert fit.lengths_m[seg] == pytest.approx(truth[seg], rel=0.03), seg
    assert fit.scale_fitted and fit.error_px < 1.0 < fit.error_before_px


def test_place_camera_puts_the_world_at_the_pelvis() -> None:
    free = Skeleton.from_urdf(DEFAULT_URDF, end_effectors=DEFAULT_END_EFFECTORS, rest=DEFAULT_REST, root="free")
    cam = Camera.from_fov(640, 480, 60.0)
    q = free.rest()
    q[:6] = [0.4, -0.2, 0.1, 0.5, 0.1, -0.05]
    new_cam, q0 = place_camera(free, cam, q)
    assert np.all(q0[:6] == 0)
    # the person projects the same in both worlds
    pts, pts0 = free.keypoint_positions(q), free.keypoint_positions(q0)
    np.testing.assert_allclose(new_cam.project(pts0), cam.project(pts), atol=1e-9)
    assert Camera.from_fov(640, 480, 90.0).K[0, 0] == pytest.approx(320.0)


def test_fit_settings_are_checked() -> None:
    with pytest.raises(Exception, match="pose_sigma"):
        FitSettings(pose_sigma=0)
    with pytest.raises(Exception, match="hfov"):
        Camera.from_fov(640, 480, 200.0)


@pytest.mark.parametrize("cls, field", [
    ("humim.fitting:FitSettings", "pose_sigma"),
    ("humim.observation.keypoints:KeypointParams", "alpha"),
    ("humim.reliability:ReliabilitySettings", "sigma_px"),
    ("humim.smoothing:SmoothingSettings", "accel"),
    ("humim.observation.likelihood:LikelihoodParams", "alpha_colour"),
])
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -1.0, "1", True])
def test_settings_refuse_non_numbers_naming_class_and_field(cls, field, bad):
    import importlib

    from humim.exceptions import InvalidParameter

    mod, name = cls.split(":")
    with pytest.raises(InvalidParameter, match=rf"{name}\.{field} must be a finite number"):
        getattr(importlib.import_module(mod), name)(**{field: bad})
