"""Motions with a moving root: the pelvis goes where each motion's definition says, the feet stay planted
(no foot skating, no floor penetration), seated shifts and combinations with arm exercises, and clips of them."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from humim.body import BodyShape, apply_body, segment_lengths
from humim.exceptions import InvalidParameter
from humim.io import load_clip
from humim.skeleton import ROOT_JOINTS, Skeleton
from humim.synth import FULL_BODY_URDF, PRESETS, SynthSettings, make_clip, make_motion
from humim.synth.clip import load_skeleton
from humim.synth.motions import HANG
from humim.synth.root_motions import MODEL_LEG, ROOT_MOTIONS, root_motion_names

FPS = 15.0
FLOOR = -0.530 * 1.75  # soles of the full body at q = 0 [m]


@pytest.fixture(scope="module")
def standing() -> Skeleton:
    return load_skeleton("full_body", "free")


@pytest.fixture(scope="module")
def motions(standing: Skeleton) -> dict[str, np.ndarray]:
    """The standing motions without idle sway (exactly their keyframes), once per module."""
    return {n: make_motion(n, standing, None, FPS, idle=0.0) for n, (_, p, _) in ROOT_MOTIONS.items()
            if p == "standing"}


def _root(sk: Skeleton, Q: np.ndarray, name: str) -> np.ndarray:
    return Q[:, sk.joint_index(name)]


def _held(x: np.ndarray, value: float, frames: int, tol: float = 1e-6) -> bool:
    """x stays at value for at least ``frames`` consecutive frames."""
    run = best = 0
    for v in x:
        run = run + 1 if abs(v - value) <= tol else 0
        best = max(best, run)
    return best >= frames


def test_root_motions_match_their_definitions(standing: Skeleton, motions: dict[str, np.ndarray]) -> None:
    """The numbers of the motions' descriptions (--list-motions), on the 1.75 m model."""
    x, y = (_root(standing, motions["step"], n) for n in ("root_x", "root_y"))
    assert x.max() == pytest.approx(0.60, abs=1e-9) and _held(x, 0.60, 14)  # 0.60 m forward, 1 s pause there
    assert abs(x[-1]) < 1e-9 and abs(x[0]) < 1e-9 and np.abs(y).max() <= 0.035 + 1e-9  # and back
    y = _root(standing, motions["step_sideways"], "root_y")
    assert _held(y, 0.50, 11) and abs(y[-1]) < 1e-9  # 0.50 m, and back
    assert y.max() == pytest.approx(0.535, abs=1e-9)  # the weight over the left foot before stepping back
    yaw = np.degrees(_root(standing, motions["turn"], "root_yaw"))
    assert yaw.max() == pytest.approx(60.0, abs=1e-7) and yaw.min() == pytest.approx(-60.0, abs=1e-7)
    assert _held(yaw, 60.0, 14, 1e-7) and _held(yaw, -60.0, 14, 1e-7)
    y = _root(standing, motions["weight_shift"], "root_y")
    assert y.max() == pytest.approx(0.08, abs=1e-9) and y.min() == pytest.approx(-0.08, abs=1e-9)
    pitch = np.degrees(_root(standing, motions["lean"], "root_pitch"))
    assert pitch.max() == pytest.approx(25.0, abs=1e-7) and pitch.min() == pytest.approx(-6.0, abs=1e-7)
    lumbar = np.degrees(motions["lean"][:, standing.joint_index("lumbar_lateral")])
    assert lumbar.max() == pytest.approx(20.0, abs=0.01) and lumbar.min() == pytest.approx(-20.0, abs=0.01)
    x, y = (_root(standing, motions["sway"], n) for n in ("root_x", "root_y"))
    assert (x.max(), x.min()) == pytest.approx((0.06, -0.04), abs=1e-9) and np.abs(y).max() == pytest.approx(0.04)
    for name, Q in motions.items():  # every frame within the limits, and smooth
        assert all(standing.within_limits(q) for q in Q), name
        v = np.diff(Q[:, standing.root_joints[:3]], axis=0) * FPS
        assert np.linalg.norm(v, axis=1).max() < 1.0, name  # the pelvis moves below 1 m/s
        # a stepping knee is the fastest joint (64 deg of swing flexion in 0.3 s, as in walking)
        assert np.abs(np.diff(Q, axis=0)).max() * FPS < 8.0, name
        acc = np.diff(Q, 2, axis=0) * FPS**2
        assert np.abs(acc).max() < 150.0, name  # no jump (a one-frame step of 0.1 rad would be 225 rad/s^2)


def test_distances_scale_with_leg_length(standing: Skeleton) -> None:
    tall = apply_body(standing, PRESETS["tall"].body)
    lengths = segment_lengths(tall)
    leg = lengths["thigh"] + lengths["shank"]
    x = _root(tall, make_motion("step", tall, None, FPS, idle=0.0), "root_x")
    assert x.max() == pytest.approx(0.60 * leg / MODEL_LEG, abs=1e-9)
    assert leg / MODEL_LEG == pytest.approx(1.95 / 1.75, rel=1e-3)


def _feet(sk: Skeleton, q: np.ndarray) -> dict[str, tuple[float, np.ndarray]]:
    """Per foot: (height of its lowest point, front-bottom-centre point of its box) [m, world] at q."""
    sk.forward(q)
    out = {}
    for side in ("left", "right"):
        lb = next(lb for lb in sk.limbs if lb.name == f"{side}_foot_link")
        M = sk.data.oMf[sk.frame_id(lb.frame)]
        R = M.rotation @ lb.T_frame_shape[:3, :3]
        c = M.act(lb.T_frame_shape[:3, 3])
        half = 0.5 * np.asarray(lb.size)
        out[side] = (float(c[2] - np.abs(R[2]) @ half), c + R @ (half * [1.0, 0.0, -1.0]))
    return out


@pytest.mark.parametrize("name", ["step", "step_sideways", "turn", "weight_shift", "sway", "lean"])
def test_feet_stay_planted(name: str, standing: Skeleton, motions: dict[str, np.ndarray]) -> None:
    """No foot below the floor; every frame at least one foot's sole front edge on it (within the IK's 2e-5 m);
    a foot on the floor does not slide: its sole's front edge (about which the heel rises) moves < 0.1 mm
    between consecutive frames while down."""
    feet = [_feet(standing, q) for q in motions[name]]
    low = np.array([[f[s][0] for s in ("left", "right")] for f in feet])
    assert low.min() > FLOOR - 1e-4, f"a foot goes {1000 * (FLOOR - low.min()):.2f} mm into the floor"
    edge = {s: np.array([f[s][1] for f in feet]) for s in ("left", "right")}
    down = {s: np.abs(e[:, 2] - FLOOR) < 3e-5 for s, e in edge.items()}
    assert (down["left"] | down["right"]).all(), "a frame with both feet in the air"
    for s, e in edge.items():
        both = down[s][1:] & down[s][:-1]
        slide = np.linalg.norm(np.diff(e[:, :2], axis=0), axis=1)[both]
        assert slide.size and slide.max() < 1e-4, f"{s} foot slides {1000 * slide.max():.2f} mm in one frame"
    if name in ("step", "step_sideways", "turn"):  # feet that step lift off
        for s in ("left", "right"):
            assert (~down[s]).sum() > 5 and (edge[s][:, 2] - FLOOR).max() > 0.03


def test_pelvis_keypoint_is_the_root_translation(standing: Skeleton, motions: dict[str, np.ndarray]) -> None:
    Q = motions["turn"]
    P = np.stack([standing.keypoint_positions(q) for q in Q[::5]])
    root = Q[::5][:, [standing.joint_index(n) for n in ROOT_JOINTS[:3]]]
    np.testing.assert_allclose(P[:, list(standing.keypoints).index("pelvis")], root, atol=1e-12)


def test_seated_shift_moves_the_upper_body_on_the_chair(upper_body: Skeleton) -> None:
    sk = load_skeleton(None, "free")
    Q = make_motion("seated_shift", sk, None, FPS, idle=0.0)
    r = {n: Q[:, sk.joint_index(n)] for n in ROOT_JOINTS}
    assert r["root_x"].max() == pytest.approx(0.03) and r["root_x"].min() == pytest.approx(-0.02)
    assert np.abs(r["root_y"]).max() == pytest.approx(0.025) and np.abs(r["root_z"]).max() <= 0.005 + 1e-12
    assert math.degrees(r["root_pitch"].max()) == pytest.approx(12.0)
    assert math.degrees(np.abs(r["root_roll"]).max()) == pytest.approx(4.0)
    assert math.degrees(np.abs(r["root_yaw"]).max()) == pytest.approx(8.0)
    assert all(sk.within_limits(q) for q in Q)
    # with an arm exercise: the arms raise to 95 deg as in the seated exercise alone, the pelvis as before
    Q2 = make_motion("seated_shift+shoulder_abduction", sk, None, FPS, idle=0.0)
    np.testing.assert_allclose(Q2[:, sk.root_joints], Q[:, sk.root_joints], atol=1e-12)
    assert math.degrees(Q2[:, sk.joint_index("left_shoulder_abduction")].max()) == pytest.approx(95.0, abs=0.01)


def test_combined_motion_is_the_root_motion_plus_the_exercise(standing: Skeleton,
                                                              motions: dict[str, np.ndarray]) -> None:
    Q = make_motion("sway+shoulder_abduction", standing, None, FPS, idle=0.0)
    arms = make_motion("shoulder_abduction", standing, len(Q) / FPS, FPS, idle=0.0, base_pose=HANG)
    legs = [standing.joint_index(f"{s}_{j}") for s in ("left", "right") for j in ("hip_flexion", "knee_flexion")]
    np.testing.assert_allclose(Q[:, standing.root_joints], motions["sway"][:, standing.root_joints], atol=1e-12)
    np.testing.assert_allclose(Q[:, legs], motions["sway"][:, legs], atol=1e-12)
    sh = standing.joint_index("right_shoulder_abduction")
    np.testing.assert_allclose(Q[:, sh], arms[:, sh], atol=1e-12)
    assert math.degrees(Q[:, sh].max()) == pytest.approx(95.0, abs=0.01)


def test_root_motion_errors(upper_body: Skeleton, standing: Skeleton) -> None:
    with pytest.raises(InvalidParameter, match="need the legs"):
        make_motion("step", load_skeleton(None, "free"), 2.0, FPS)
    with pytest.raises(InvalidParameter, match="root='free'"):
        make_motion("sway", Skeleton.from_urdf(FULL_BODY_URDF), 2.0, FPS)
    with pytest.raises(InvalidParameter, match="'jump' is not an arm exercise"):
        make_motion("sway+jump", standing, 2.0, FPS)
    with pytest.raises(InvalidParameter, match="moves the root"):
        SynthSettings(motion="step", root="fixed")
    with pytest.raises(InvalidParameter, match="with a moving root"):
        make_motion("walking", upper_body, 2.0, FPS)
    assert {"stand", "sway", "weight_shift", "step", "step_sideways", "lean", "turn", "seated_shift",
            "standing_routine"} <= set(root_motion_names())


def _load(clip: Path):  # noqa: ANN202 - a Clip
    """load_clip of a moving-root clip, its init.json checked against the skeleton of the clip's own root mode
    (load_clip's own validation builds a fixed-root skeleton, whose joints have no root_x)."""
    c = load_clip(clip, validate=False)
    assert c.root == "free"
    c.skeleton(c.root)  # raises a ClipError naming init.json for a joint the free-root skeleton lacks
    return c


@pytest.mark.slow
def test_standing_clip(tmp_path: Path) -> None:
    """A whole stepping motion (13 s at 5 fps): the camera frames the person throughout, the feet are drawn
    on the floor, the files name the full body and its free root."""
    body = PRESETS["short"].body
    s = SynthSettings(seconds=12.7, fps=5.0, width=160, height=120, motion="step+waving", seed=4, body=body,
                      video="png", noise_sigma=0.0, illumination_drift=0.0)
    clip = make_clip(tmp_path / "c", s, progress=False)
    scene = json.loads((clip / "scene.json").read_text())
    assert Path(scene["urdf"]) == FULL_BODY_URDF.resolve() and scene["root"] == "free"
    assert scene["floor"] == pytest.approx(FLOOR * 1.50 / 1.75, abs=3e-5)  # the soles of a 1.50 m person (IK tol.)
    c = _load(clip)
    truth = c.truth
    assert truth.joint_names[:6] == list(ROOT_JOINTS)
    sk = Skeleton.from_urdf(scene["urdf"], root="free")
    assert truth.joint_names == sk.joint_names
    assert set(json.loads((clip / "init.json").read_text())["joints"]) == set(sk.joint_names)
    assert {"left_knee", "right_ankle", "left_foot", "pelvis", "head"} <= set(truth.keypoint_names)
    assert BodyShape.load(clip / "truth_body.json") == body
    scaled = apply_body(sk, body)
    assert np.ptp(truth.keypoint("pelvis")[:, 0]) == pytest.approx(0.60 * 1.50 / 1.75, abs=0.012)  # + sway
    for i in range(0, len(truth.q), 7):
        np.testing.assert_allclose(truth.keypoints[i], scaled.keypoint_positions(truth.q[i]), atol=1e-12)
        uv = c.camera.project(truth.keypoints[i])
        assert c.camera.in_image(uv, margin=2).all(), f"frame {i}: the person leaves the image"
        p = np.rint(uv).astype(int)
        assert truth.silhouette(i)[p[:, 1], p[:, 0]].all(), i
    # the floor is drawn where the soles are: the pixels just below the feet in the background are floor,
    # same colour family as the floor far in front (brownish planks: red > blue in BGR)
    bg = c.background.astype(int)
    toes = c.camera.project(truth.keypoint("left_foot")[:1] + [0.0, 0.0, -0.03])[0]
    u, v = np.rint(toes).astype(int)
    assert bg[v, u, 2] > bg[v, u, 0]
