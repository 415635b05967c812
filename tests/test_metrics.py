"""Tests of humim.metrics and ``humim eval`` on hand-made result and clip folders."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from helpers import finished

from humim.camera import Camera
from humim.cli import main
from humim.exceptions import ClipError
from humim.export import PoseTrack, write_json, write_poses
from humim.metrics import evaluate, format_table, load_truth

#: poses.csv stores 9 significant digits: ~1e-9 m on metre-scale coordinates = 1e-6 mm; project
#: through f ~ 550 px at 3 m depth: ~2e-7 px. Tolerances sit a decade above.
TOL_MM = 1e-5
TOL_PX = 1e-5

KP = ["head", "left_hand", "right_hand", "left_elbow", "right_elbow", "left_shoulder"]
JOINTS = ["j_a", "j_b", "j_c"]
T = 12


def make_camera(dist=None) -> Camera:
    return Camera.look_at([3.0, 0.4, 1.3], [0.0, 0.0, 1.0], width=640, height=480, hfov_deg=60, dist=dist)


def make_clip(path, rng, camera=None, *, frames=None):
    path.mkdir(parents=True, exist_ok=True)
    kp = np.array([0.0, 0.0, 1.0]) + rng.uniform(-0.3, 0.3, size=(T, len(KP), 3))
    q = rng.uniform(-1, 1, size=(T, len(JOINTS)))
    arrays = dict(joint_names=np.array(JOINTS), q=q, keypoint_names=np.array(KP), keypoints=kp)
    if frames is not None:
        arrays["frame"] = np.asarray(frames)
    np.savez(path / "truth.npz", **arrays)
    cam = camera or make_camera()
    (path / "scene.json").write_text(json.dumps({"camera": cam.to_json(), "fps": 30}))
    return kp, q, cam


def write_result(path, kp, q, frames=None, *, kp_names=KP, joint_names=JOINTS, summary=None):
    frames = np.arange(len(kp)) if frames is None else np.asarray(frames)
    track = PoseTrack(list(joint_names), list(kp_names), frames, frames / 30.0, q, kp)
    write_poses(path / "poses.csv", track)
    if summary is not None:
        write_json(path / "summary.json", summary)


@pytest.fixture
def rng():
    return np.random.default_rng(0)


def test_constant_offset_gives_exact_error(tmp_path, rng):
    kp, q, _ = make_clip(tmp_path / "clip", rng)
    write_result(tmp_path / "res", kp + [0.010, 0.0, 0.0], q, summary={"fps": 12.5})
    m = evaluate(tmp_path / "res", tmp_path / "clip")
    assert m.n_frames == T and set(m.keypoints) == set(KP)
    for e in m.keypoints.values():
        assert e.mean_3d_mm == pytest.approx(10.0, abs=TOL_MM)
        assert e.median_3d_mm == pytest.approx(10.0, abs=TOL_MM)
        assert e.max_3d_mm == pytest.approx(10.0, abs=TOL_MM)
    assert m.mean_3d_error_mm == pytest.approx(10.0, abs=TOL_MM)
    assert m.mean_3d_error_mm_head_hands_elbows == pytest.approx(10.0, abs=TOL_MM)
    assert m.fraction_tracked == 1.0
    assert m.mean_joint_error_deg == pytest.approx(0.0, abs=1e-6)
    assert m.fps == 12.5 and m.seconds_per_frame == pytest.approx(0.08)


def test_aggregates_over_keypoint_groups(tmp_path, rng):
    kp, q, _ = make_clip(tmp_path / "clip", rng)
    offsets_mm = {"head": 10, "left_hand": 20, "right_hand": 20, "left_elbow": 30, "right_elbow": 30,
                  "left_shoulder": 100}
    est = kp.copy()
    for j, k in enumerate(KP):  # offsets along random unit directions per frame
        d = rng.normal(size=(T, 3))
        est[:, j] += offsets_mm[k] / 1000 * d / np.linalg.norm(d, axis=1, keepdims=True)
    write_result(tmp_path / "res", est, q)
    m = evaluate(tmp_path / "res", tmp_path / "clip")
    assert m.mean_3d_error_mm_head_hands_elbows == pytest.approx((10 + 20 + 20 + 30 + 30) / 5, abs=TOL_MM)
    assert m.mean_3d_error_mm == pytest.approx(210 / 6, abs=TOL_MM)
    assert m.keypoints["left_shoulder"].mean_3d_mm == pytest.approx(100, abs=TOL_MM)
    assert m.fps is None


@pytest.mark.parametrize("dist", [None, [0.08, -0.05, 0.001, -0.002, 0.01]])
def test_reprojection_error_against_direct_computation(tmp_path, rng, dist):
    cam = make_camera(dist)
    kp, q, _ = make_clip(tmp_path / "clip", rng, cam)
    est = kp + rng.normal(scale=0.02, size=kp.shape)
    write_result(tmp_path / "res", est, q)
    m = evaluate(tmp_path / "res", tmp_path / "clip")
    est = np.array([[float(f"{v:.9g}") for v in row] for row in est.reshape(-1, 3)]).reshape(est.shape)

    def project(p):
        if dist is None:  # closed-form pinhole
            pc = p @ cam.R.T + cam.t
            return np.stack([cam.K[0, 0] * pc[..., 0] / pc[..., 2] + cam.K[0, 2],
                             cam.K[1, 1] * pc[..., 1] / pc[..., 2] + cam.K[1, 2]], axis=-1)
        rvec, _ = cv2.Rodrigues(cam.R)
        uv, _ = cv2.projectPoints(p.reshape(-1, 1, 3), rvec, cam.t, cam.K, np.asarray(dist, float))
        return uv.reshape(*p.shape[:-1], 2)

    err = np.linalg.norm(project(est) - project(kp), axis=-1)  # (T, k)
    for j, k in enumerate(KP):
        assert m.keypoints[k].mean_2d_px == pytest.approx(err[:, j].mean(), abs=TOL_PX)
        assert m.keypoints[k].median_2d_px == pytest.approx(np.median(err[:, j]), abs=TOL_PX)
    assert m.mean_2d_error_px == pytest.approx(err.mean(), abs=TOL_PX)
    assert m.mean_2d_error_px > 1.0  # the test is not vacuous: 2 cm at 3 m is several pixels


def test_fraction_tracked_threshold_and_nonfinite(tmp_path, rng):
    kp, q, _ = make_clip(tmp_path / "clip", rng)
    est = kp.copy()
    est[0:3, KP.index("head"), 2] += 0.150  # frames 0-2 lost (head 150 mm off)
    est[:, KP.index("left_hand"), 1] += 0.099  # 99 mm: still tracked
    est[5, KP.index("right_hand")] = np.nan  # a lost frame written as NaN
    est[7, KP.index("left_shoulder"), 0] += 1.0  # not a head/hand keypoint: does not matter
    write_result(tmp_path / "res", est, q)
    m = evaluate(tmp_path / "res", tmp_path / "clip")
    assert m.fraction_tracked == pytest.approx((T - 4) / T)
    assert m.n_nonfinite == 1 and m.keypoints["right_hand"].n_frames == T - 1
    assert math.isfinite(m.mean_3d_error_mm)
    assert m.keypoints["right_hand"].mean_3d_mm == pytest.approx(0.0, abs=TOL_MM)
    m2 = evaluate(tmp_path / "res", tmp_path / "clip", tracked_threshold_mm=98.0)
    assert m2.fraction_tracked == 0.0  # the left hand is now over the threshold in every frame


def test_frame_matching_and_joint_errors(tmp_path, rng):
    kp, q, _ = make_clip(tmp_path / "clip", rng)
    frames = [3, 4, 5, 6, 7, 40]  # frame 40 has no truth
    est_kp = np.concatenate([kp[3:8], kp[:1]]) + [0.0, 0.0, 0.004]
    dq = np.array([0.01, -0.02, 2 * math.pi - 0.05])  # last: same angle minus 0.05 rad (wrapped)
    est_q = np.concatenate([q[3:8], q[:1]]) + dq
    # the result reports its keypoints in another order, one extra keypoint and one joint unknown to truth
    order = [2, 0, 1, 5, 4, 3]
    extra = np.zeros((6, 1, 3))
    write_result(tmp_path / "res", np.concatenate([est_kp[:, order], extra], axis=1),
                 np.c_[est_q, np.zeros(6)], frames,
                 kp_names=[KP[i] for i in order] + ["nose"], joint_names=[*JOINTS, "j_extra"])
    m = evaluate(tmp_path / "res", tmp_path / "clip")
    assert m.n_frames == 5 and m.n_frames_result == 6
    assert m.frames.tolist() == [3, 4, 5, 6, 7]
    assert any("no ground truth" in n for n in m.notes)
    assert m.mean_3d_error_mm == pytest.approx(4.0, abs=TOL_MM)
    assert set(m.joints) == set(JOINTS)
    for name, d in zip(JOINTS, [0.01, 0.02, 0.05], strict=True):
        assert m.joints[name].mean_abs_deg == pytest.approx(math.degrees(d), abs=1e-5)
    assert m.mean_joint_error_deg == pytest.approx(math.degrees(0.08 / 3), abs=1e-5)


def test_truth_frame_array_is_used(tmp_path, rng):
    kp, q, _ = make_clip(tmp_path / "clip", rng, frames=np.arange(100, 100 + T))
    write_result(tmp_path / "res", kp[2:5] + [0.0, 0.003, 0.0], q[2:5], frames=[102, 103, 104])
    m = evaluate(tmp_path / "res", tmp_path / "clip")
    assert m.n_frames == 3 and m.mean_3d_error_mm == pytest.approx(3.0, abs=TOL_MM)
    assert load_truth(tmp_path / "clip").frame[0] == 100


def test_errors_name_the_file(tmp_path, rng):
    kp, q, _ = make_clip(tmp_path / "clip", rng)
    write_result(tmp_path / "res", kp, q)
    (tmp_path / "empty").mkdir()
    with pytest.raises(ClipError, match=r"empty/truth\.npz does not exist"):
        evaluate(tmp_path / "res", tmp_path / "empty")
    with pytest.raises(ClipError, match=r"nores/poses\.csv does not exist"):
        evaluate(tmp_path / "nores", tmp_path / "clip")
    # missing array
    bad = tmp_path / "bad"
    bad.mkdir()
    np.savez(bad / "truth.npz", keypoint_names=np.array(KP))
    with pytest.raises(ClipError, match=r"bad/truth\.npz: missing array\(s\) \['keypoints'\]"):
        evaluate(tmp_path / "res", bad)
    np.savez(bad / "truth.npz", keypoint_names=np.array(KP), keypoints=np.zeros((T, 2, 3)))
    with pytest.raises(ClipError, match="'keypoints' must have shape"):
        evaluate(tmp_path / "res", bad)
    # missing scene.json
    np.savez(bad / "truth.npz", keypoint_names=np.array(KP), keypoints=kp)
    with pytest.raises(ClipError, match=r"bad/scene\.json does not exist"):
        evaluate(tmp_path / "res", bad)
    # no common keypoint (nor joint)
    write_result(tmp_path / "res2", kp[:, :2], q, kp_names=["nose", "tail"], joint_names=["x", "y", "z"])
    with pytest.raises(ClipError, match=r"no keypoint of .*res2.*\['nose', 'tail'\].*truth\.npz"):
        evaluate(tmp_path / "res2", tmp_path / "clip")
    # no common frame
    write_result(tmp_path / "res3", kp[:2], q[:2], frames=[50, 51])
    with pytest.raises(ClipError, match=r"no frame of .*res3 \(frames 50\.\.51\).*frames 0\.\.11"):
        evaluate(tmp_path / "res3", tmp_path / "clip")


def test_cli_prints_table_and_writes_metrics_json(tmp_path, rng, capsys):
    kp, q, _ = make_clip(tmp_path / "clip", rng)
    write_result(tmp_path / "res", kp + [0.010, 0.0, 0.0], q, summary=finished(T, timing={"seconds_per_frame": 0.25}))
    assert main(["eval", str(tmp_path / "res"), str(tmp_path / "clip")]) == 0
    out = capsys.readouterr().out
    assert "left_elbow" in out and "10.0" in out and "frames/s: 4.00" in out
    data = json.loads((tmp_path / "res" / "metrics.json").read_text())
    assert data["mean_3d_error_mm"] == pytest.approx(10.0, abs=TOL_MM)
    assert data["keypoints"]["head"]["median_3d_mm"] == pytest.approx(10.0, abs=TOL_MM)
    assert data["fraction_tracked"] == 1.0 and data["fps"] == pytest.approx(4.0)
    assert "errors_3d_mm" not in data
    # --per-frame, --out, and CLIP taken from summary.json
    write_json(tmp_path / "res" / "summary.json", finished(T, clip=str(tmp_path / "clip")))
    out_path = tmp_path / "m.json"
    assert main(["eval", str(tmp_path / "res"), "--per-frame", "--out", str(out_path)]) == 0
    data = json.loads(out_path.read_text())
    assert np.allclose(data["errors_3d_mm"], 10.0, atol=TOL_MM) and data["frames"] == list(range(T))
    # errors: exit code 1 and the file named on stderr
    assert main(["eval", str(tmp_path / "res"), str(tmp_path / "nowhere")]) == 1
    err = capsys.readouterr().err
    assert "humim eval: error: no ground truth: clip folder" in err and "nowhere/truth.npz" in err


def test_format_table_lists_everything(tmp_path, rng):
    kp, q, _ = make_clip(tmp_path / "clip", rng)
    write_result(tmp_path / "res", kp + [0.0, 0.0, 0.2], q)
    text = format_table(evaluate(tmp_path / "res", tmp_path / "clip"))
    for k in [*KP, "all keypoints", "head+hands+elbows", "frames tracked", "0.0 %", *JOINTS]:
        assert k in text


def test_cli_closed_stdout_is_not_a_traceback() -> None:
    """`humim eval ... | head` closes stdout early: exit 141 (128 + SIGPIPE) and no traceback."""
    import subprocess
    import sys

    code = ("import humim.cli.eval as e\n"
            "def boom(args):\n"
            "    raise BrokenPipeError(32, 'Broken pipe')\n"
            "e._run = boom\n"
            "from humim.cli import main\n"
            "raise SystemExit(main(['eval', 'result', 'clip']))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 141, r.stderr
    assert "Traceback" not in r.stderr


def test_cli_sigterm_unwinds_like_ctrl_c(tmp_path: Path) -> None:
    """SIGTERM (kill, a scheduler) runs the command's clean-up (the tracker's summary.json) and exits 130."""
    import subprocess
    import sys

    flag = tmp_path / "cleaned_up"
    code = ("import os, signal, time\n"
            "import humim.cli.eval as e\n"
            "def run(args):\n"
            "    try:\n"
            "        os.kill(os.getpid(), signal.SIGTERM)\n"
            "        time.sleep(30)\n"
            "    finally:\n"
            f"        open({str(flag)!r}, 'w').close()\n"
            "e._run = run\n"
            "from humim.cli import main\n"
            "raise SystemExit(main(['eval', 'result', 'clip']))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 130, r.stderr
    assert flag.exists() and "interrupted" in r.stderr and "Traceback" not in r.stderr


def test_cli_takes_negative_number_lists() -> None:
    """`--dist -0.35,0.12,0,0,-0.02` (a barrel lens) is a value, not an unknown option."""
    from humim.cli import _join_negative_lists, build_parser

    argv = ["synth", "out", "--dist", "-0.35,0.12,0,0,-0.02", "--seed", "-1"]
    assert _join_negative_lists(argv) == ["synth", "out", "--dist=-0.35,0.12,0,0,-0.02", "--seed", "-1"]
    args = build_parser().parse_args(_join_negative_lists(argv))
    assert args.seed == -1 and "-0.35" in str(args.dist)


def test_joint_angles_alone_are_scored_when_no_keypoint_matches(tmp_path, rng, capsys):
    """A skeleton without the standard frames has no keypoints to compare; its joint angles still are."""
    kp, q, _ = make_clip(tmp_path / "clip", rng)
    write_result(tmp_path / "res", np.zeros((T, 0, 3)), q + np.radians(2.0), kp_names=[], summary=finished(T))
    m = evaluate(tmp_path / "res", tmp_path / "clip")
    assert m.mean_joint_error_deg == pytest.approx(2.0, abs=1e-5) and not m.keypoints
    assert math.isnan(m.mean_3d_error_mm) and any("joint-angle errors only" in n for n in m.notes)
    assert main(["eval", str(tmp_path / "res"), str(tmp_path / "clip")]) == 0
    assert "joint angles: mean abs error 2.00" in capsys.readouterr().out
    write_result(tmp_path / "res2", np.zeros((T, 0, 3)), q, kp_names=[], joint_names=["x", "y", "z"])
    with pytest.raises(ClipError, match="and no joint either"):
        evaluate(tmp_path / "res2", tmp_path / "clip")


def test_evaluating_against_another_clip_than_the_tracked_one_is_noted(tmp_path, rng):
    kp, q, _ = make_clip(tmp_path / "clip", rng)
    make_clip(tmp_path / "other", rng)
    write_result(tmp_path / "res", kp, q, summary={"clip": str((tmp_path / "other").resolve())})
    m = evaluate(tmp_path / "res", tmp_path / "clip")
    assert "was tracked on" in m.notes[0] and str(tmp_path / "other") in m.notes[0]
    write_result(tmp_path / "res2", kp, q, summary={"clip": str((tmp_path / "clip").resolve())})
    assert not any("tracked on" in n for n in evaluate(tmp_path / "res2", tmp_path / "clip").notes)


def test_absurd_estimates_count_as_not_tracked(tmp_path, rng):
    """A keypoint at 1e308 m made a mean error of inf (metrics.json: null); it is left out and counted,
    like a NaN estimate."""
    kp, q, _ = make_clip(tmp_path / "clip", rng)
    est = kp.copy()
    est[3, 0, 1] = 1e308
    write_result(tmp_path / "res", est, q, summary=finished(T))
    m = evaluate(tmp_path / "res", tmp_path / "clip")
    assert m.n_nonfinite == 1 and m.mean_3d_error_mm == pytest.approx(0.0, abs=TOL_MM)
    assert any("1 non-finite (or beyond 1000 m) keypoint estimate(s) left out" in n for n in m.notes)


def test_jitter_and_uncertainty_calibration_closed_forms(tmp_path, rng):
    """An estimate = truth + alternating +-a has second differences of +-4a (jitter 4a, the truth's 0 for a
    linear truth); the raw file beside it is scored too; sd columns give the fraction within 2 sd exactly."""
    from humim.metrics import second_differences

    kp, _, _ = make_clip(tmp_path / "clip", rng)
    t = np.arange(T)
    q_true = np.c_[0.01 * t, 0.02 * t, 0.5 * np.sin(0.3 * t)]  # the third joint curves: a truth with jitter
    truth = dict(np.load(tmp_path / "clip" / "truth.npz"))
    truth["q"] = q_true
    np.savez(tmp_path / "clip" / "truth.npz", **truth)
    a = np.radians(1.0)
    wiggle = a * (-1.0) ** t
    q_est = q_true + wiggle[:, None]
    sd = np.full(q_est.shape, 0.55 * a)  # the error a is 1.8 sd: within 2 sd
    sd[::3, 0] = a / 4  # ... except every third frame of joint j_a (error 4 sd)
    res = tmp_path / "res"
    write_poses(res / "poses.csv", PoseTrack(JOINTS, KP, t, t / 30.0, q_est, kp, sd, [()] * T))
    write_poses(res / "poses_raw.csv", PoseTrack(JOINTS, KP, t, t / 30.0, q_est + wiggle[:, None], kp))
    m = evaluate(res, tmp_path / "clip")
    truth_d2 = second_differences(q_true, t)
    expected_truth = np.degrees(np.sqrt(np.nanmean(truth_d2**2)))
    ours = second_differences(q_est, t) - truth_d2  # = +-4a exactly on every interior frame
    np.testing.assert_allclose(np.abs(ours[1:-1]), 4 * a, rtol=1e-6)
    assert m.jitter.truth_deg == pytest.approx(expected_truth, rel=1e-6)
    assert m.jitter.n_triples == 3 * (T - 2)
    assert m.jitter.per_joint["j_a"][0] == pytest.approx(4.0, rel=1e-5)  # linear truth: 4a = 4 deg
    assert m.jitter.raw_deg > m.jitter.estimate_deg  # the raw estimate wiggles twice as much
    assert m.jitter.ratio == pytest.approx(m.jitter.estimate_deg / m.jitter.truth_deg)
    n_out = len(range(0, T, 3))
    assert m.calibration.within_2sd == pytest.approx(1 - n_out / (3 * T), abs=1e-12)
    assert m.calibration.median_abs_error_deg == pytest.approx(1.0, rel=1e-6)
    assert m.calibration.per_joint["j_b"][0] == 1.0
    assert "jitter" in format_table(m) and "within 2 sd" in format_table(m)
