"""humim.reliability: the observability term against a finite-difference Jacobian, and each flag on frames made
to raise it (the tracker's step and the prepared frame are stand-ins with the attributes read)."""

from __future__ import annotations

import math
import warnings
from types import SimpleNamespace

import numpy as np
import pytest
from helpers import fd_jacobian

from humim.camera import Camera
from humim.exceptions import HumimWarning, InvalidParameter
from humim.reliability import (
    FLAGS,
    FrameReliability,
    ReliabilitySettings,
    flags_for,
    observability_sd,
    prior_sd,
)


@pytest.fixture(scope="module")
def camera() -> Camera:
    return Camera.look_at([3.0, 0.0, 1.0], [0.0, 0.0, 0.9], width=640, height=480, hfov_deg=60)


def test_observability_sd_is_the_laplace_covariance(upper_body, camera):
    sk = upper_body.copy()
    q = sk.rest()
    fids = [sk.frame_id(f) for f in sk.keypoints.values()]
    prior = 0.4 * prior_sd(sk)
    sigma = 4.0

    def pixels(x: np.ndarray) -> np.ndarray:
        return camera.project(sk.frame_positions(x, fids)).ravel()

    J = fd_jacobian(pixels, q, h=1e-6)  # independent: numerical, through the camera's own projection
    expected = np.sqrt(np.diag(np.linalg.inv(J.T @ J / sigma**2 + np.diag(prior ** -2.0))))
    got = observability_sd(sk, camera, q, fids, sigma, prior)
    np.testing.assert_allclose(got, expected, rtol=1e-4)
    # forearm rotation moves no keypoint off its axis much: it keeps about its prior; shoulder abduction of
    # an arm hanging in front of a frontal camera moves the elbow sideways: well observed
    i_rot, i_abd = sk.joint_index("left_forearm_rotation"), sk.joint_index("left_shoulder_abduction")
    assert got[i_rot] > 0.5 * prior[i_rot]
    assert got[i_abd] < 0.3 * prior[i_abd]


def test_observability_sd_adds_the_information_of_further_cameras(upper_body, camera):
    """Two synchronised cameras: the Laplace covariance of both Jacobians stacked (finite differences), never
    wider than one camera's; a side camera pins what the frontal one sees only along its axis."""
    sk = upper_body.copy()
    q = sk.rest()
    fids = [sk.frame_id(f) for f in sk.keypoints.values()]
    prior, sigma = 0.4 * prior_sd(sk), 4.0
    side = Camera.look_at([0.0, 3.0, 1.0], [0.0, 0.0, 0.9], width=640, height=480, hfov_deg=60)
    J = np.concatenate([fd_jacobian(lambda x, c=c: c.project(sk.frame_positions(x, fids)).ravel(), q, h=1e-6)
                        for c in (camera, side)])
    expected = np.sqrt(np.diag(np.linalg.inv(J.T @ J / sigma**2 + np.diag(prior ** -2.0))))
    both = observability_sd(sk, [camera, side], q, fids, sigma, prior)
    np.testing.assert_allclose(both, expected, rtol=1e-4)
    one = observability_sd(sk, camera, q, fids, sigma, prior)
    assert np.all(both <= one + 1e-12)
    i_flex = sk.joint_index("left_shoulder_flexion")  # moves the hanging elbow along the frontal camera's axis
    assert both[i_flex] < 0.5 * one[i_flex]


def _step(q, sd=None, ess=25.0, ll=-30.0):
    return SimpleNamespace(q=q, sd=sd, ess=ess, max_log_likelihood=ll)


def _frame(n_fg, keypoints=None, has_mask=True):
    return SimpleNamespace(n_foreground=n_fg, has_mask=has_mask, keypoints=keypoints)


def test_flags_no_person_low_ess_and_summary(upper_body, camera):
    sk = upper_body.copy()
    q = sk.rest()
    kp = sk.keypoint_positions(q)
    rel = FrameReliability(sk, camera, None, 25, 15.0)
    for t in range(10):  # a person, steady
        a = rel(t, _step(q, np.full(sk.nq, 0.01)), _frame(2000 + 10 * t), kp)
        assert a.flags == () and a.reliable
        assert a.sd.shape == (sk.nq,) and np.all(a.sd > 0) and np.all(a.sd <= prior_sd(sk) + 1e-12)
    with pytest.warns(HumimWarning, match="frame 10: no person visible"):
        assert rel(10, _step(q), _frame(30), kp).flags == ("no_person",)  # the empty scene
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # one warning per run of frames, not per frame
        assert "no_person" in rel(11, _step(q), _frame(20), kp).flags
    assert rel(12, _step(q, ess=1.0), _frame(2050), kp).flags == ("low_ess",)
    # a frame whose mask fills far more than a person and whose likelihood falls far: a black frame
    with pytest.warns(HumimWarning, match="frame 13"):
        assert "no_person" in rel(13, _step(q, ll=-300.0), _frame(60000), kp).flags
    s = rel.summary()
    assert s["frames"] == 14 and s["no_person_frames"] == 3 and s["no_person_runs"] == [[10, 11], [13, 13]]
    assert s["flagged"]["low_ess"] == 1 and s["frames_flagged"] == 4 and set(s["flagged"]) == set(FLAGS)
    # the likelihood deficit widens the uncertainty: fit_deg_per_nat degrees per nat below the running level
    a = rel(14, _step(q, np.zeros(sk.nq), ll=-30.0 - 20.0), _frame(2100), kp)
    b = rel(15, _step(q, np.zeros(sk.nq)), _frame(2100), kp)
    i = sk.joint_index("lumbar_lateral")
    assert a.details["likelihood_deficit"] == pytest.approx(20.0, abs=0.5)
    assert a.flags == () and b.flags == ()
    assert rel(16, _step(q, ll=-30.0 - 45.0), _frame(2100), kp).flags == ("poor_fit",)  # 45 nats below: lost
    k = ReliabilitySettings().fit_deg_per_nat
    assert a.sd[i] ** 2 - b.sd[i] ** 2 == pytest.approx(math.radians(k * a.details["likelihood_deficit"]) ** 2,
                                                        rel=0.05)


def test_flags_hand_lost_and_depth_motion(upper_body, camera):
    sk = upper_body.copy()
    q = sk.rest()
    kp = sk.keypoint_positions(q)
    model = ["left_wrist", "right_wrist"]
    obs = SimpleNamespace(limb_names=[lb.name for lb in sk.limbs], keypoints=SimpleNamespace(model_names=model))
    hands = {s: [i for i, n in enumerate(obs.limb_names) if n.startswith(f"{s}_hand")] for s in ("left", "right")}

    def distances(prepared, Q):
        bg = np.zeros(len(obs.limb_names))
        bg[hands["left"]] = 0.9  # the left hand's pixels mostly outside the foreground
        return {"silhouette": np.array([0.1]), "visible": np.ones((1, len(bg))), "background": bg[None]}

    obs.distances = distances
    rel = FrameReliability(sk, camera, obs, 25, 15.0, detections=True)
    seen = SimpleNamespace(n_detected=2, weight=np.array([0.0, 1.0]))  # the left wrist not detected
    a = rel(0, _step(q), _frame(2000, seen), kp)
    assert a.flags == ("left_hand_lost",)
    # the left hand moving 0.6 m/s along the camera axis (away from it: world -x here)
    moved = kp.copy()
    left = [list(sk.keypoints).index(k) for k in ("left_hand", "left_wrist", "left_elbow")]
    moved[left] += np.array([-0.6 / 15.0, 0.0, 0.0])
    both = SimpleNamespace(n_detected=2, weight=np.array([1.0, 1.0]))
    assert rel(1, _step(q), _frame(2000, both), moved).flags == ("left_depth_motion",)
    assert flags_for("left_elbow_flexion", ("left_depth_motion", "right_hand_lost", "low_ess")) == \
        ["left_depth_motion", "low_ess"]
    assert flags_for("neck_rotation", ("left_depth_motion", "no_person")) == ["no_person"]


def test_settings_are_checked():
    with pytest.raises(InvalidParameter, match="sigma_px"):
        ReliabilitySettings(sigma_px=0)
    with pytest.raises(InvalidParameter, match="min_ess"):
        ReliabilitySettings(min_ess=1.5)
