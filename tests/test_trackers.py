"""Trackers and the tracking pipeline on short synthetic clips with exact ground truth."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from humim.exceptions import ClipError, InvalidParameter, ShapeError
from humim.export import read_poses
from humim.io import load_clip
from humim.metrics import evaluate
from humim.pipeline import initial_pose, track_clip
from humim.skeleton import DEFAULT_URDF
from humim.synth import SynthSettings, make_clip
from humim.trackers import TrackerSettings

pytestmark = pytest.mark.slow

#: Clip used by most tests: 3 s of shoulder abduction, small images so each run takes ~1 s.
CLIP_SETTINGS = SynthSettings(seconds=3.0, fps=15, width=320, height=240, motion="shoulder_abduction", seed=3,
                              video="png")


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_clip(tmp_path_factory.mktemp("clip") / "abduction", CLIP_SETTINGS, progress=False)


def _static_baseline(clip: Path, out: Path) -> dict:
    """Metrics of 'tracking' that holds the init pose in every frame: what no tracker at all scores."""
    from humim.export import PosesWriter

    c = load_clip(clip)
    sk = c.skeleton()
    q0 = initial_pose(sk, c.init)
    with PosesWriter(out / "poses.csv", sk.joint_names, list(sk.keypoints)) as w:
        for i in range(len(c.truth.q)):
            w.write(i, i / c.fps, q0, sk.keypoint_positions(q0))
    return evaluate(out, clip).to_dict()


EVAL_KEYPOINTS = ("head", "left_hand", "right_hand", "left_elbow", "right_elbow")


def _mean_2d(metrics: dict) -> float:
    kp = dict(metrics["keypoints"])
    return float(np.mean([kp[k]["mean_2d_px"] for k in EVAL_KEYPOINTS]))


def test_end_effector_tracker_follows_clip(clip: Path, tmp_path: Path) -> None:
    summary = track_clip(clip, tmp_path / "ee", settings=TrackerSettings(n_particles=25, seed=0), progress=False)
    assert summary.complete and summary.frames_done == summary.frames_total == 45
    m = evaluate(tmp_path / "ee", clip).to_dict()
    (tmp_path / "static").mkdir()
    base = _static_baseline(clip, tmp_path / "static")
    # Head, hands and elbows move ~20 px on average from their first-frame position in this clip
    # (~0.2 m). A tracker that follows the motion must be far better in the image, where a single
    # camera observes it directly: at most half the static error and under 10 px (3 % of the image
    # width); in 3-D (depth is weakly observed monocularly) it must still beat the static pose.
    err2d, base2d = _mean_2d(m), _mean_2d(base)
    assert err2d < min(10.0, base2d / 2), (err2d, base2d)
    assert m["mean_3d_error_mm_head_hands_elbows"] < base["mean_3d_error_mm_head_hands_elbows"]
    poses = read_poses(tmp_path / "ee")
    c = load_clip(clip)
    sk = c.skeleton()
    assert np.all(poses.q >= sk.lower - 1e-9) and np.all(poses.q <= sk.upper + 1e-9)
    assert np.all(np.isfinite(poses.q)) and np.all(np.isfinite(poses.keypoints))
    s = json.loads((tmp_path / "ee" / "summary.json").read_text())
    assert s["complete"] and s["frames_per_second"] > 0 and s["settings"]["n_particles"] == 25


def test_same_seed_same_result(clip: Path, tmp_path: Path) -> None:
    kw = dict(max_frames=12, progress=False)
    track_clip(clip, tmp_path / "a", settings=TrackerSettings(n_particles=10, seed=5), **kw)
    track_clip(clip, tmp_path / "b", settings=TrackerSettings(n_particles=10, seed=5), **kw)
    track_clip(clip, tmp_path / "c", settings=TrackerSettings(n_particles=10, seed=6), **kw)
    a, b, c = (read_poses(tmp_path / x) for x in "abc")
    np.testing.assert_array_equal(a.q, b.q)
    assert not np.array_equal(a.q[1:], c.q[1:])


def test_full_pose_tracker_runs_within_limits(clip: Path, tmp_path: Path) -> None:
    summary = track_clip(clip, tmp_path / "fp", tracker="full-pose", max_frames=10,
                         settings=TrackerSettings(n_particles=200, seed=1), progress=False)
    assert summary.frames_done == 10
    poses = read_poses(tmp_path / "fp")
    sk = load_clip(clip).skeleton()
    assert np.all(poses.q >= sk.lower - 1e-12) and np.all(poses.q <= sk.upper + 1e-12)
    m = evaluate(tmp_path / "fp", clip).to_dict()
    assert m["mean_2d_error_px"] < 15.0  # first 10 frames: the arms have barely left the init pose


def test_overlay_video_written(clip: Path, tmp_path: Path) -> None:
    track_clip(clip, tmp_path / "ov", settings=TrackerSettings(n_particles=5), max_frames=5, overlay=True,
               progress=False)
    cap = cv2.VideoCapture(str(tmp_path / "ov" / "overlay.mp4"))
    n = 0
    while True:
        ok, img = cap.read()
        if not ok:
            break
        n += 1
        assert img.shape == (240, 320, 3)
    assert n == 5


def test_init_from_end_effectors_only(clip: Path) -> None:
    c = load_clip(clip)
    sk = c.skeleton()
    q_true = c.truth.q[0]
    ee = {role: sk.frame_positions(q_true, [f])[0].tolist() for role, f in sk.end_effectors.items()}
    q = initial_pose(sk, {"end_effectors": ee})
    reached = sk.frame_positions(q, list(sk.end_effectors.values()))
    np.testing.assert_allclose(reached, np.array(list(ee.values())), atol=2e-3)  # IK tolerance 1 mm + posture


def test_init_with_joints_and_end_effectors_reaches_the_end_effectors(clip: Path) -> None:
    """Both given: IK from the given joints to the given end-effectors (they used to be ignored)."""
    c = load_clip(clip)
    sk = c.skeleton()
    joints = sk.q_to_dict(c.truth.q[0])
    ee = {role: sk.frame_positions(c.truth.q[0], [f])[0] for role, f in sk.end_effectors.items()}
    np.testing.assert_array_equal(initial_pose(sk, {"joints": joints, "end_effectors": ee}), c.truth.q[0])
    moved = dict(ee, left_hand=ee["left_hand"] + np.array([0.05, 0.0, 0.05]))
    q = initial_pose(sk, {"joints": joints, "end_effectors": {r: v.tolist() for r, v in moved.items()}})
    np.testing.assert_allclose(sk.frame_positions(q, [sk.end_effectors["left_hand"]])[0], moved["left_hand"],
                               atol=2e-3)
    right = [sk.joint_index(n) for n in sk.joint_names if n.startswith("right_")]
    np.testing.assert_allclose(q[right], c.truth.q[0][right], atol=0.03)  # the other arm stays (1 mm tol)


def test_init_values_outside_limits_and_unreachable_targets_are_warned(clip: Path) -> None:
    from humim.exceptions import HumimWarning

    sk = load_clip(clip).skeleton()
    with pytest.warns(HumimWarning, match=r"init\.json: joint value.*clamped: left_elbow_flexion = 4 not in"):
        q = initial_pose(sk, {"joints": {"left_elbow_flexion": 4.0}})
    assert q[sk.joint_index("left_elbow_flexion")] == sk.upper[sk.joint_index("left_elbow_flexion")]
    with pytest.warns(HumimWarning, match="look like degrees"):
        initial_pose(sk, {"joints": {"left_elbow_flexion": 45.0, "left_shoulder_abduction": 30.0}})
    with pytest.warns(HumimWarning, match=r"out of the skeleton's reach.*left_hand \d+ cm off"):
        initial_pose(sk, {"end_effectors": {"left_hand": [5.0, 5.0, 5.0]}})


def test_track_clip_rejects_bad_max_frames_and_clears_stale_outputs(clip: Path, tmp_path: Path) -> None:
    from humim.exceptions import HumimWarning

    for bad in (0, -3, 2.5, True):
        with pytest.raises(InvalidParameter, match="max_frames"):
            track_clip(clip, tmp_path / "x", max_frames=bad, progress=False)
    out = tmp_path / "res"
    track_clip(clip, out, max_frames=2, progress=False)
    summary = json.loads((out / "summary.json").read_text())
    assert Path(summary["clip"]).is_absolute()  # the report finds the clip from any working directory
    (out / "metrics.json").write_text("{}")
    (out / "notes.txt").write_text("mine")
    with pytest.warns(HumimWarning, match="replaced the earlier result; removed its metrics.json"):
        track_clip(clip, out, max_frames=2, progress=False)
    assert not (out / "metrics.json").exists() and (out / "notes.txt").exists()


def _copy_clip(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def test_missing_scene_json_is_named(clip: Path, tmp_path: Path) -> None:
    bad = _copy_clip(clip, tmp_path / "bad")
    (bad / "scene.json").unlink()
    with pytest.raises(ClipError, match="scene.json"):
        track_clip(bad, tmp_path / "out", progress=False)


def test_video_size_must_match_camera(clip: Path, tmp_path: Path) -> None:
    bad = _copy_clip(clip, tmp_path / "bad")
    scene = json.loads((bad / "scene.json").read_text())
    scene["camera"]["width"] = 640
    (bad / "scene.json").write_text(json.dumps(scene))
    with pytest.raises(ClipError, match="320x240"):
        track_clip(bad, tmp_path / "out", progress=False)


def test_init_naming_unknown_joint(clip: Path, tmp_path: Path) -> None:
    bad = _copy_clip(clip, tmp_path / "bad")
    init = json.loads((bad / "init.json").read_text())
    init["joints"]["left_elbow_flex"] = 0.3
    (bad / "init.json").write_text(json.dumps(init))
    with pytest.raises(ClipError, match="left_elbow_flex"):
        track_clip(bad, tmp_path / "out", progress=False)


def test_unreadable_frame_midway_keeps_done_frames(clip: Path, tmp_path: Path) -> None:
    bad = _copy_clip(clip, tmp_path / "bad")
    frames = sorted((bad / "frames").iterdir())
    frames[20].write_bytes(b"not a png")
    out = tmp_path / "out"
    with pytest.raises(ClipError, match=frames[20].name):
        track_clip(bad, out, settings=TrackerSettings(n_particles=5), progress=False)
    poses = read_poses(out)
    assert len(poses) == 20 and list(poses.frame) == list(range(20))
    s = json.loads((out / "summary.json").read_text())
    assert not s["complete"] and s["frames_done"] == 20 and frames[20].name in s["error"]


def test_bad_settings_rejected() -> None:
    with pytest.raises(InvalidParameter, match="n_particles"):
        TrackerSettings(n_particles=0)
    with pytest.raises(InvalidParameter, match="ee_sigma"):
        TrackerSettings(ee_sigma=float("nan"))
    with pytest.raises(InvalidParameter, match="detection_fraction"):
        TrackerSettings(detection_fraction=1.5)


def _tracker_on(clip: Path, **settings: object):  # noqa: ANN202 - test helper
    from humim.observation import ObservationModel
    from humim.trackers import EndEffectorTracker

    c = load_clip(clip)
    sk = c.skeleton()
    q0 = initial_pose(sk, c.init)
    with c.frames() as reader:
        frames = [img for _, img in reader]
    obs = ObservationModel(sk, c.camera, frames[0], q0, background=c.background)
    return EndEffectorTracker(sk, c.camera, obs, q0, TrackerSettings(**settings)), frames, c


def test_detection_jump_lands_on_the_blob_ray_at_the_particles_depth(clip: Path) -> None:
    """A hand sent to a blob projects onto the blob and keeps its proposed depth along the ray."""
    trk, frames, c = _tracker_on(clip, seed=0)
    cam = c.camera
    state = trk.pf.state[0].copy()
    uv = cam.project_camera(state.reshape(-1, 3))[1] + np.array([25.0, -15.0])  # 25 px right, 15 up
    _, d = cam.ray(uv)
    moved = trk._onto_rays(state, {1: d})
    np.testing.assert_allclose(cam.project_camera(moved.reshape(-1, 3))[1], uv, atol=1e-6)
    np.testing.assert_array_equal(moved[[0, 1, 2, 6, 7, 8]], state[[0, 1, 2, 6, 7, 8]])  # others untouched
    # the nearest ray point: the move is perpendicular to the ray
    dc = cam.R @ d
    assert abs(float((moved[3:6] - state[3:6]) @ dc)) < 1e-9


def test_jumped_hands_reach_their_blob_and_restart_at_rest(clip: Path) -> None:
    """With every particle jumping (fraction 1), a lost left hand is solved back onto its blob in
    the image, and its Eq. 7 velocity is zeroed (previous position := new position)."""
    trk, frames, c = _tracker_on(clip, seed=0, detection_fraction=1.0)
    cam = c.camera
    trk._prepared = trk.observation.prepare(frames[0])
    uv, _ = trk._blobs()
    S = trk.pf.state.copy()
    px = cam.project_camera(S[0].reshape(-1, 3))
    own = uv[np.argmin(np.linalg.norm(uv - px[1], axis=1))]
    _, d = cam.ray(px[1] + np.array([0.0, 40.0]))
    lost = np.array([trk._onto_rays(s, {1: d}) for s in S])
    Qn, Sn, prev = trk._solve_all(np.random.default_rng(1), lost, trk.pf.aux["q"], [1], lost)
    hand_px = cam.project_camera(Sn[:, 3:6])
    assert np.all(np.linalg.norm(hand_px - own, axis=1) < 3.0), hand_px
    np.testing.assert_array_equal(prev[:, 3:6], Sn[:, 3:6])
    np.testing.assert_array_equal(prev[:, [0, 1, 2, 6, 7, 8]], lost[:, [0, 1, 2, 6, 7, 8]])
    assert trk.detection_jumps == len(S)


def test_jump_from_rest_relifts_the_arm_onto_the_blob_ray(clip: Path) -> None:
    """A re-lifted jump puts the hand on the blob's camera ray (at the depth IK reaches) with that
    arm's joints solved from the rest pose; the head and the other arm keep their targets/joints."""
    trk, frames, c = _tracker_on(clip, seed=0)
    cam, sk = c.camera, trk.skeleton
    assert sk.joint_names[int(trk._arm_idx[1][0])].startswith("left_")
    assert {sk.joint_names[int(i)] for i in trk._arm_idx[1]} == {n for n in sk.joint_names if n.startswith("left_")}
    state, q = trk.pf.state[0].copy(), trk.pf.aux["q"][0].copy()
    q[trk._arm_idx[1]] += 0.4  # a wrong left arm, far from rest
    state = trk._to_state(sk.frame_positions(q, trk.frames))
    uv = cam.project_camera(state.reshape(-1, 3))[1] + np.array([10.0, 30.0])
    o, d = cam.ray(uv)
    qn, sn = trk._solve(state, q, lift={1: d})
    hand = trk._to_world(sn)[1]
    r = hand - o
    assert np.linalg.norm(r - (r @ d) * d) < 2e-3  # on the ray (IK tolerance 1 mm per axis)
    np.testing.assert_allclose(cam.project_camera(sn.reshape(-1, 3))[1], uv, atol=1.0)
    np.testing.assert_allclose(sn[[0, 1, 2, 6, 7, 8]], state[[0, 1, 2, 6, 7, 8]], atol=2e-3)  # head, right hand
    arm = trk._arm_idx[1]
    rest = sk.rest()[arm]
    assert np.linalg.norm(qn[arm] - rest) < 0.5 * np.linalg.norm(q[arm] - rest)  # solved from rest, not from q
    with pytest.raises(InvalidParameter, match="jump_from_rest"):
        TrackerSettings(jump_from_rest=-0.1)


def test_blob_choice_skips_the_face_and_the_other_hand(clip: Path) -> None:
    """In the first frame the blobs are the face and both hands; a hand moved off its blob is only
    sent to its own hand's blob(s), never to the face or the other hand."""
    trk, frames, c = _tracker_on(clip, seed=0)
    cam = c.camera
    trk._prepared = trk.observation.prepare(frames[0])
    uv, score = trk._blobs()
    state = trk.pf.state[0]
    rng = np.random.default_rng(0)
    for k in (1, 2):
        px = cam.project_camera(state.reshape(-1, 3))
        own = set(np.flatnonzero(np.linalg.norm(uv - px[k], axis=1) < 0.1 * cam.width).tolist())  # palm, fingers
        off = px[k] + np.array([0.0, 40.0])  # 40 px lower, same depth
        _, d = cam.ray(off)
        lost = trk._onto_rays(state, {k: d})
        picks = {trk._pick_blob(rng, uv, score, lost, k) for _ in range(50)}
        assert own and picks <= own, (k, picks, uv.round().tolist(), px.round().tolist())


def test_other_urdf_with_renamed_frames(tmp_path: Path) -> None:
    """Any URDF: end-effector frames under other names, mapped in scene.json."""
    text = DEFAULT_URDF.read_text()
    for old, new in (('"head"', '"cranium_centre"'), ('"left_hand"', '"l_palm"'), ('"right_hand"', '"r_palm"')):
        text = text.replace(old, new)
    urdf = tmp_path / "renamed.urdf"
    urdf.write_text(text)
    from humim.exceptions import HumimWarning

    with pytest.warns(HumimWarning, match="add 'end_effectors'"):  # what the mapping below supplies
        clip = make_clip(tmp_path / "clip", SynthSettings(seconds=1.0, fps=15, width=240, height=180,
                                                          motion="waving", urdf=str(urdf), video="png"),
                         progress=False)
    scene = json.loads((clip / "scene.json").read_text())
    scene["end_effectors"] = {"head": "cranium_centre", "left_hand": "l_palm", "right_hand": "r_palm"}
    (clip / "scene.json").write_text(json.dumps(scene))
    summary = track_clip(clip, tmp_path / "out", settings=TrackerSettings(n_particles=8), progress=False)
    assert summary.complete
    m = evaluate(tmp_path / "out", clip).to_dict()
    assert np.isfinite(m["mean_2d_error_px"]) and m["mean_2d_error_px"] < 15.0


def test_search_options_deterministic_and_within_limits(clip: Path, tmp_path: Path) -> None:
    """Annealing layers, joint noise before IK, depth weighting and a likelihood temperature together."""
    from humim.observation import LikelihoodParams

    s = TrackerSettings(n_particles=8, seed=2, layers=2, partitioned=False, ee_joint_sigma=0.03, depth_weight=0.2,
                        estimate="map")
    kw = dict(settings=s, max_frames=8, progress=False, observation_params=LikelihoodParams(scale=0.5))
    track_clip(clip, tmp_path / "a", **kw)
    track_clip(clip, tmp_path / "b", **kw)
    a, b = read_poses(tmp_path / "a"), read_poses(tmp_path / "b")
    np.testing.assert_array_equal(a.q, b.q)
    sk = load_clip(clip).skeleton()
    assert np.all(a.q >= sk.lower - 1e-9) and np.all(a.q <= sk.upper + 1e-9)
    with pytest.raises(InvalidParameter, match="layers"):
        TrackerSettings(layers=0)


def test_two_d_oracle_of_the_tracking_benchmark(clip: Path, tmp_path: Path) -> None:
    """The benchmark's 2-D oracle puts head and hands on their true camera rays (< 0.5 px off).

    With 3 px of detector noise per axis (a mean distance of 3 * sqrt(pi / 2) = 3.8 px, Rayleigh)
    its reprojection error of those keypoints grows to about that.
    """
    from helpers import load_benchmark

    bench = load_benchmark("tracking")
    kps = ("head", "left_hand", "right_hand")
    exact = bench.run_oracle(clip, kps, 0.0, 0, None, tmp_path)
    m = evaluate(tmp_path / "oracle-head+left_hand+right_hand-px0-s0", clip)
    for k in kps:
        assert m.keypoints[k].mean_2d_px < 0.5, (k, m.keypoints[k].mean_2d_px)
    noisy = bench.run_oracle(clip, kps, 3.0, 0, None, tmp_path)
    mn = evaluate(tmp_path / "oracle-head+left_hand+right_hand-px3-s0", clip)
    hand_px = [mn.keypoints[k].mean_2d_px for k in kps]
    assert 1.5 < float(np.mean(hand_px)) < 6.0, hand_px
    assert exact["frames"] == noisy["frames"] == len(load_clip(clip).truth.q)
    assert np.isfinite(exact["error_mm"]) and exact["error_mm"] > 0


def test_cli_tracking_options_reach_the_settings(clip: Path, tmp_path: Path, capsys) -> None:
    """``humim track --jump-from-rest 0 --depth-weight 0.5`` ends up in summary.json's settings; a bad
    value is refused with the setting's name."""
    from humim.cli import main

    out = tmp_path / "out"
    assert main(["track", str(clip), "--out", str(out), "--particles", "4", "--max-frames", "3",
                 "--jump-from-rest", "0", "--depth-weight", "0.5"]) == 0
    s = json.loads((out / "summary.json").read_text())["settings"]
    assert s["jump_from_rest"] == 0.0 and s["depth_weight"] == 0.5 and s["n_particles"] == 4
    assert main(["track", str(clip), "--out", str(tmp_path / "bad"), "--jump-from-rest", "2"]) != 0
    assert "jump_from_rest must be in [0, 1]" in capsys.readouterr().err


@pytest.mark.parametrize("kind", ["end-effector", "full-pose"])
def test_reset_restarts_every_particle_at_the_known_pose(clip: Path, kind: str) -> None:
    """reset(q, q_prev) puts every particle at q with the velocity of q_prev -> q and uniform
    weights; the next step weighs them without a motion step (as the first frame: the full-pose
    estimate is q exactly, the end-effector tracker's partitioned rounds move it a little), and
    the frame counter goes on."""
    from humim.trackers import make_tracker

    trk0, frames, c = _tracker_on(clip, seed=0)
    sk, truth = trk0.skeleton, c.truth.q
    trk = make_tracker(kind, sk, c.camera, trk0.observation, truth[0], TrackerSettings(n_particles=30, seed=2))
    for t in range(4):
        trk.step(frames[t])
    trk.reset(truth[8], truth[7])
    Q = trk.pf.aux["q"] if kind == "end-effector" else trk.pf.state
    np.testing.assert_allclose(Q, np.repeat(sk.clamp(truth[8])[None], 30, axis=0), atol=1e-12)
    if kind == "end-effector":
        want = trk._to_state(sk.frame_positions(truth[7], trk._fids))
    else:
        want = sk.clamp(truth[7])
    np.testing.assert_allclose(trk.pf.aux["prev"], np.repeat(want[None], 30, axis=0), atol=1e-12)
    np.testing.assert_allclose(trk.pf.weights, 1 / 30)
    st = trk.step(frames[8])
    assert st.t == 4
    names = ("head", "left_hand", "right_hand")
    err = np.linalg.norm(sk.frame_positions(st.q, names) - sk.frame_positions(truth[8], names), axis=1)
    if kind == "full-pose":
        np.testing.assert_allclose(st.q, sk.clamp(truth[8]), atol=1e-12)
    else:  # one partitioned round per hand moves it by ~ee_sigma (2 cm) from the known pose
        assert err.max() < 0.06, err
    with pytest.raises(ShapeError, match="reset pose"):
        trk.reset(truth[8][:-1])


def test_keyframes_reinitialise_the_tracker_and_are_recorded(clip: Path, tmp_path: Path) -> None:
    """track_clip(keyframes=...) restarts the tracker at the keyframe poses (the full-pose tracker
    then reports them exactly), lists them in summary.json, and the end-effector tracker follows
    the clip better between them than without (the truth every 5 frames)."""
    truth = load_clip(clip).truth.q
    keys = {t: truth[t] for t in range(0, len(truth), 5)}
    kw = dict(settings=TrackerSettings(n_particles=10, seed=1), progress=False)
    track_clip(clip, tmp_path / "k", keyframes=keys, **kw)
    track_clip(clip, tmp_path / "n", **kw)
    track_clip(clip, tmp_path / "f", tracker="full-pose", keyframes=keys, max_frames=12,
               settings=TrackerSettings(n_particles=50, seed=1), progress=False)
    poses = read_poses(tmp_path / "f")
    sk = load_clip(clip).skeleton()
    idx = [sk.joint_index(n) for n in poses.joint_names]
    for t in (0, 5, 10):
        np.testing.assert_allclose(poses.q[t], sk.clamp(keys[t])[idx], atol=1e-9)
    assert json.loads((tmp_path / "f" / "summary.json").read_text())["keyframes"] == [0, 5, 10]
    assert json.loads((tmp_path / "k" / "summary.json").read_text())["keyframes"] == sorted(keys)
    assert json.loads((tmp_path / "n" / "summary.json").read_text())["keyframes"] == []
    assert json.loads((tmp_path / "k" / "summary.json").read_text())["keyframes_refined"] == []  # exact poses
    e_k, e_n = (evaluate(tmp_path / x, clip).errors_3d_mm for x in "kn")
    other = [t for t in range(len(truth)) if t not in keys]
    assert e_k[other].mean() < e_n[other].mean()
    with pytest.raises(ShapeError, match="keyframe 3"):
        track_clip(clip, tmp_path / "bad", keyframes={3: truth[3][:5]}, **kw)
    with pytest.raises(InvalidParameter, match="keyframe 999 is beyond"):
        track_clip(clip, tmp_path / "bad", keyframes={999: truth[0]}, **kw)


def test_cli_keyframes_file(clip: Path, tmp_path: Path, capsys) -> None:
    """``humim track --keyframes k.json --no-refine-init`` restarts at the file's poses as given
    (joints by name, others at rest; or end-effector positions) and lists them in summary.json; a
    bad entry is named."""
    from humim.cli import main

    c = load_clip(clip)
    sk = c.skeleton()
    q4 = c.truth.q[4]
    hand = sk.frame_positions(c.truth.q[8], [sk.end_effectors["left_hand"]])[0]
    k = tmp_path / "k.json"
    k.write_text(json.dumps({"frames": {
        "4": {"joints": {n: float(v) for n, v in zip(c.truth.joint_names, q4, strict=True)}},
        "8": {"end_effectors": {"left_hand": hand.tolist()}}}}))
    out = tmp_path / "out"
    assert main(["track", str(clip), "--out", str(out), "--tracker", "full-pose", "--particles", "20",
                 "--max-frames", "10", "--keyframes", str(k), "--no-refine-init"]) == 0  # the poses as given
    assert json.loads((out / "summary.json").read_text())["keyframes"] == [4, 8]
    poses = read_poses(out)
    idx = [sk.joint_index(n) for n in poses.joint_names]
    np.testing.assert_allclose(poses.q[4], sk.clamp(q4)[idx], atol=1e-9)
    q8 = np.zeros(sk.nq)
    q8[idx] = poses.q[8]
    assert np.linalg.norm(sk.frame_positions(q8, [sk.end_effectors["left_hand"]])[0] - hand) < 2e-3
    k.write_text(json.dumps({"frames": {"x": {"joints": {}}}}))
    assert main(["track", str(clip), "--out", str(tmp_path / "bad"), "--keyframes", str(k)]) != 0
    assert "frames key 'x' is not a frame index" in capsys.readouterr().err
    k.write_text(json.dumps({"frames": {"2": {"joints": {"no_such_joint": 0.1}}}}))
    assert main(["track", str(clip), "--out", str(tmp_path / "bad"), "--keyframes", str(k)]) != 0
    err = capsys.readouterr().err
    assert "frames['2']" in err and "no_such_joint" in err


def test_tracking_suite_truth_keyframes(clip: Path) -> None:
    """The suite's --reset-every keyframes are the clip's true poses, in the skeleton's q order."""
    from helpers import load_benchmark

    suite = load_benchmark("tracking_suite")
    keys = suite.truth_keyframes(clip, 20)
    c = load_clip(clip)
    sk = c.skeleton()
    assert sorted(keys) == [0, 20, 40]
    for t, q in keys.items():
        for name in ("left_elbow_flexion", "right_shoulder_abduction", "neck_rotation"):
            assert q[sk.joint_index(name)] == c.truth.q[t, c.truth.joint_names.index(name)]


def _silhouette_model(clip: Path, q: np.ndarray):  # noqa: ANN202 - test helper
    from dataclasses import replace

    from humim.observation import LikelihoodParams, ObservationModel

    c = load_clip(clip)
    first = next(iter(c.frames()))[1]
    params = replace(LikelihoodParams(), alpha_colour=0.0, alpha_texture=0.0)
    return ObservationModel(c.skeleton(), c.camera, first, q, background=c.background, params=params), first


def _noisy_init(clip: Path, sigma: float, seed: int) -> np.ndarray:
    c = load_clip(clip)
    sk = c.skeleton()
    return sk.clamp(initial_pose(sk, c.init) + sigma * np.random.default_rng(seed).standard_normal(sk.nq))


def test_refine_initial_pose_corrects_a_noisy_init(clip: Path) -> None:
    """From init.json + 0.15 rad of noise per joint (6 draws), the silhouette search lowers the
    energy by more than min_gain, never worsens the reprojection of head, hands and elbows and on
    average cuts it to under a third (what the silhouette sees), and brings them on average at least
    40 % closer in 3-D (depth is seen less well); within the limits; the same seed, the same pose.
    Measured: 15.1 -> 2.6 px and 134 -> 51 mm."""
    from humim.trackers import InitRefinement, refine_initial_pose

    c = load_clip(clip)
    sk, cam = c.skeleton(), c.camera
    names = [sk.keypoints[k] for k in EVAL_KEYPOINTS]
    truth = sk.frame_positions(c.truth.q[0], names)

    def errors(q: np.ndarray) -> tuple[float, float]:
        p = sk.frame_positions(q, names)
        return (float(np.linalg.norm(p - truth, axis=1).mean()),
                float(np.linalg.norm(cam.project(p) - cam.project(truth), axis=1).mean()))

    before, after = [], []
    for seed in range(1, 7):
        q_init = _noisy_init(clip, 0.15, seed)
        sil, first = _silhouette_model(clip, q_init)
        r = refine_initial_pose(sk, sil, first, q_init, InitRefinement(), np.random.default_rng(0))
        assert r.applied and r.gain > InitRefinement().min_gain and r.joint_change_deg > 0
        assert sk.within_limits(r.q)
        before.append(errors(q_init))
        after.append(errors(r.q))
        assert after[-1][1] < before[-1][1]
    b, a = np.mean(before, axis=0), np.mean(after, axis=0)
    assert a[1] < b[1] / 3 and a[0] < 0.6 * b[0], (b, a)
    r2 = refine_initial_pose(sk, sil, first, q_init, InitRefinement(), np.random.default_rng(0))
    np.testing.assert_array_equal(r.q, r2.q)


def test_refine_initial_pose_refuses_to_chase_foreground_that_is_not_the_person(clip: Path) -> None:
    """An object beside the hand that background.png lacks: pulling the arm onto it "gains" more than
    min_gain, but explains the mask only a little better (1 - Dice falls by less than 20 %, against
    30-77 % for an init.json that is off), so init.json's exact pose is kept, and the reason said."""
    import cv2

    from humim.trackers import InitRefinement, refine_initial_pose

    c = load_clip(clip)
    sk, cam = c.skeleton(), c.camera
    q0 = initial_pose(sk, c.init)
    sil, first = _silhouette_model(clip, q0)
    u, v = cam.project(sk.frame_positions(q0, [sk.keypoints["right_hand"]]))[0].astype(int)
    img = first.copy()
    cv2.rectangle(img, (u - 18, v - 25), (u - 6, v + 10), (40, 160, 40), -1)  # a green box by the right hand
    r = refine_initial_pose(sk, sil, img, q0, InitRefinement(), np.random.default_rng(0))
    assert r.gain > InitRefinement().min_gain and not r.applied
    assert 0.8 * r.mismatch_before < r.mismatch_after < r.mismatch_before and "foreground mask" in r.reason
    np.testing.assert_array_equal(r.q, q0)
    r = refine_initial_pose(sk, sil, img, q0, InitRefinement(min_mismatch_reduction=0.0), np.random.default_rng(0))
    assert r.applied  # what the test guards against


def test_a_poor_first_frame_mask_is_warned_and_reported(clip: Path, tmp_path: Path) -> None:
    from humim.exceptions import HumimWarning
    from humim.report import input_notes

    bad = _copy_clip(clip, tmp_path / "bad")
    bg = cv2.imread(str(bad / "background.png"))
    cv2.imwrite(str(bad / "background.png"), bg[:, ::-1])  # the empty scene of another place (mirrored)
    with pytest.warns(HumimWarning, match=r"foreground mask matches the initial pose's body poorly"):
        track_clip(bad, tmp_path / "out", max_frames=2, progress=False)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert "1 - Dice" in summary["mask_note"]
    assert any("foreground mask" in n for n in input_notes(summary))
    track_clip(clip, tmp_path / "good", max_frames=2, progress=False)
    assert json.loads((tmp_path / "good" / "summary.json").read_text())["mask_note"] == ""


def test_refine_initial_pose_keeps_an_exact_init(clip: Path) -> None:
    """On the exact first-frame pose the search finds less than min_gain (the silhouette model's
    mismatch with the rendered body), so the pose is kept; iterations=0 does nothing."""
    from humim.trackers import InitRefinement, refine_initial_pose

    c = load_clip(clip)
    sk = c.skeleton()
    q0 = initial_pose(sk, c.init)
    sil, first = _silhouette_model(clip, q0)
    r = refine_initial_pose(sk, sil, first, q0, InitRefinement(), np.random.default_rng(0))
    assert not r.applied and r.gain < InitRefinement().min_gain
    np.testing.assert_array_equal(r.q, sk.clamp(q0))
    off = refine_initial_pose(sk, sil, first, q0, InitRefinement(iterations=0), np.random.default_rng(0))
    assert not off.applied and off.gain == 0.0
    for bad in (dict(iterations=-1), dict(candidates=0), dict(step=0.0), dict(prior_sigma=float("nan")),
                dict(min_gain=-1.0)):
        with pytest.raises(InvalidParameter, match="InitRefinement"):
            InitRefinement(**bad)


def test_track_clip_refines_a_noisy_init(clip: Path, tmp_path: Path, capsys) -> None:
    """A clip whose init.json is 0.15 rad off per joint: track_clip refines it (summary.json says so)
    and tracks better in the image than when starting exactly at init.json
    (``humim track --no-refine-init``)."""
    from humim.cli import main

    noisy = _copy_clip(clip, tmp_path / "noisy")
    sk = load_clip(clip).skeleton()
    q = _noisy_init(clip, 0.15, 1)
    (noisy / "init.json").write_text(json.dumps({"joints": dict(zip(sk.joint_names, q.tolist(), strict=True))}))
    kw = ["--particles", "25", "--seed", "0"]
    assert main(["track", str(noisy), "--out", str(tmp_path / "r"), *kw]) == 0
    assert "initial pose refined on frame 0" in capsys.readouterr().err
    assert main(["track", str(noisy), "--out", str(tmp_path / "n"), "--no-refine-init", *kw]) == 0
    s_r, s_n = (json.loads((tmp_path / x / "summary.json").read_text()) for x in "rn")
    assert s_r["init_refinement"]["applied"] and s_r["init_refinement"]["gain_nats"] > 3
    assert s_n["init_refinement"] is None and s_n["settings"]["init_refinement"]["iterations"] == 0
    e_r, e_n = (_mean_2d(evaluate(tmp_path / x, noisy).to_dict()) for x in "rn")
    assert e_r < e_n, (e_r, e_n)


def test_inexact_keyframes_are_refined_on_their_frame(clip: Path, tmp_path: Path) -> None:
    """Keyframes 0.15 rad off per joint are refined on their own frame's silhouette like init.json:
    summary.json lists them, and the full-pose tracker's pose there (the refined keyframe) reprojects
    head, hands and elbows closer to the truth than the keyframe given."""
    c = load_clip(clip)
    sk, cam = c.skeleton(), c.camera
    rng = np.random.default_rng(7)
    keys = {t: sk.clamp(c.truth.q[t] + 0.15 * rng.standard_normal(sk.nq)) for t in (10, 20)}
    track_clip(clip, tmp_path / "f", tracker="full-pose", keyframes=keys, max_frames=25,
               settings=TrackerSettings(n_particles=50, seed=1), progress=False)
    s = json.loads((tmp_path / "f" / "summary.json").read_text())
    assert s["keyframes"] == [10, 20] and s["keyframes_refined"] == [10, 20]
    poses = read_poses(tmp_path / "f")
    idx = [sk.joint_index(n) for n in poses.joint_names]
    names = [sk.keypoints[k] for k in EVAL_KEYPOINTS]
    for t, qk in keys.items():
        q = np.zeros(sk.nq)
        q[idx] = poses.q[t]
        truth_uv = cam.project(sk.frame_positions(c.truth.q[t], names))
        err = [np.linalg.norm(cam.project(sk.frame_positions(x, names)) - truth_uv, axis=1).mean() for x in (qk, q)]
        assert err[1] < 0.5 * err[0], (t, err)


def test_clip_without_background_png_gets_a_completed_median(clip: Path, tmp_path: Path) -> None:
    """Without background.png and without the detector's person masks, the median of the video is used,
    with the still person filled in (summary.json says how much); the first frame's foreground mask
    against it matches the one against the clip's true empty scene far better than against the plain
    median (which misses the still trunk and head), and tracking runs. With the detector's person masks
    no background is estimated (they are the foreground)."""
    from humim.detect import detector_available
    from humim.io import load_clip as load
    from humim.observation import LikelihoodParams, foreground_mask
    from humim.pipeline import _background

    bare = _copy_clip(clip, tmp_path / "bare")
    true_bg = cv2.imread(str(bare / "background.png"))
    (bare / "background.png").unlink()
    s = track_clip(bare, tmp_path / "out", settings=TrackerSettings(n_particles=5, seed=0), max_frames=3,
                   progress=False, detections=False)
    assert s.complete and s.background.startswith("median of the video")
    if detector_available():
        masked = track_clip(bare, tmp_path / "masked", settings=TrackerSettings(n_particles=5, seed=0), max_frames=3,
                            progress=False)
        assert masked.background.startswith("none: the detector's person masks")
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["background"] == s.background
    c = load(bare)
    sk = c.skeleton()
    first = next(iter(c.frames()))[1]
    q0 = initial_pose(sk, c.init)
    completed, _ = _background(c, sk, first, q0, LikelihoodParams())
    median = c.estimate_background()
    assert np.any(completed != median, axis=2).mean() > 0.01
    want = foreground_mask(first, true_bg)

    def iou(b: np.ndarray) -> float:
        got = foreground_mask(first, b)
        return float((got & want).sum() / (got | want).sum())

    plain, done = iou(median), iou(completed)
    assert done > plain + 0.2 and done > 0.6, (plain, done)
    assert track_clip(clip, tmp_path / "with", settings=TrackerSettings(n_particles=5), max_frames=2,
                      progress=False).background == "background.png"


def test_missing_init_json_is_named_as_missing(clip: Path, tmp_path: Path) -> None:
    bad = _copy_clip(clip, tmp_path / "bad")
    (bad / "init.json").unlink()
    with pytest.raises(ClipError, match=r"init\.json does not exist and the first pose cannot be found: no 2-D "
                                         r"detections .*Give init\.json .*humim\[detect\]"):
        track_clip(bad, tmp_path / "out", detections=False, progress=False)


def test_image_conditions_benchmark_perturbs_what_it_says(clip: Path, tmp_path: Path) -> None:
    """The clean copy is the clip (lossless frames); an object missing from background.png changes
    only pixels behind the person; a darker background.png leaves the video alone."""
    from helpers import load_benchmark

    from humim.io import find_video, load_truth, open_video

    bench = load_benchmark("image_conditions")
    with open_video(find_video(clip)) as r:
        F = r.read_all()
    S = np.stack([load_truth(clip / "truth.npz").silhouette(i) for i in range(len(F))])
    bg = cv2.imread(str(clip / "background.png"))

    def frames(name: str) -> tuple[np.ndarray, np.ndarray]:
        out = bench.perturbed_copy(clip, tmp_path / name.split()[0], name)
        with open_video(out / "frames") as r:
            return r.read_all(), cv2.imread(str(out / "background.png"))

    F1, bg1 = frames("clean (lossless copy)")
    np.testing.assert_array_equal(F1, F)
    np.testing.assert_array_equal(bg1, bg)
    F2, bg2 = frames("object beside the arm, not in background.png")
    changed = np.any(F2 != F, axis=-1)
    assert changed.any() and not (changed & S).any()
    np.testing.assert_array_equal(bg2, bg)
    F3, bg3 = frames("background.png 2.5x darker")
    np.testing.assert_array_equal(F3, F)
    assert abs(bg3.mean() - 0.4 * bg.mean()) < 1.0


def test_background_png_from_a_moved_camera_is_aligned(clip: Path, tmp_path: Path) -> None:
    moved = _copy_clip(clip, tmp_path / "moved")
    bg = cv2.imread(str(moved / "background.png"))
    M = np.float32([[1, 0, 4], [0, 1, 2]])
    cv2.imwrite(str(moved / "background.png"), cv2.warpAffine(bg, M, (bg.shape[1], bg.shape[0]),
                                                              borderMode=cv2.BORDER_REPLICATE))
    import re

    summary = track_clip(moved, tmp_path / "out", max_frames=2, progress=False)
    m = re.match(r"background\.png, translated by \(([-+.\d]+), ([-+.\d]+)\) px", summary.background)
    assert m and abs(float(m[1]) + 4) < 0.3 and abs(float(m[2]) + 2) < 0.3, summary.background
    assert track_clip(clip, tmp_path / "still", max_frames=1, progress=False).background == "background.png"
