"""The person before tracking (pipeline.setup_person) and the frame masks, with detections made from the
truth of synthetic clips (exact projections, then with the detector's typical faults)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from humim.detect import BLAZEPOSE_NAMES, Detections, write_keypoints2d
from humim.exceptions import ClipError
from humim.fitting import decide_root
from humim.io import load_clip
from humim.metrics import evaluate
from humim.observation import KeypointEvidence, KeypointParams
from humim.pipeline import FrameMasks, track_clip
from humim.synth import SynthSettings, make_clip

pytestmark = pytest.mark.slow

#: landmark -> truth keypoint it is made from (the hips both at the pelvis, the ears at the head)
ON = {"left_ear": "head", "right_ear": "head", "left_shoulder": "left_shoulder", "right_shoulder": "right_shoulder",
      "left_elbow": "left_elbow", "right_elbow": "right_elbow", "left_wrist": "left_wrist",
      "right_wrist": "right_wrist", "left_index": "left_hand", "left_pinky": "left_hand",
      "right_index": "right_hand", "right_pinky": "right_hand", "left_hip": "pelvis", "right_hip": "pelvis"}


def truth_detections(clip: Path, noise_px: float = 0.0, seed: int = 0) -> Detections:
    """BlazePose-named detections at the truth keypoints' projections (+ Gaussian noise)."""
    c = load_clip(clip)
    tr = c.truth
    rng = np.random.default_rng(seed)
    T, k = len(tr.keypoints), len(BLAZEPOSE_NAMES)
    uv = np.full((T, k, 2), np.nan)
    conf = np.zeros((T, k))
    for j, n in enumerate(BLAZEPOSE_NAMES):
        if n in ON and ON[n] in tr.keypoint_names:
            p = tr.keypoints[:, tr.keypoint_names.index(ON[n])]
            uv[:, j] = c.camera.project(p) + rng.normal(0.0, noise_px, (T, 2))
            conf[:, j] = 0.95
    return Detections(list(BLAZEPOSE_NAMES), uv, conf, image_size=(c.camera.width, c.camera.height),
                      detector="truth")


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_clip(tmp_path_factory.mktemp("person") / "abduction",
                     SynthSettings(seconds=2.0, fps=15, width=320, height=240, motion="shoulder_abduction", seed=4,
                                   video="png"), progress=False)


def test_root_decision_from_detections() -> None:
    T = 40
    uv = np.full((T, len(BLAZEPOSE_NAMES), 2), np.nan)
    conf = np.zeros((T, len(BLAZEPOSE_NAMES)))
    names = list(BLAZEPOSE_NAMES)

    def put(name: str, xy: np.ndarray, c: float = 0.95) -> None:
        uv[:, names.index(name)] = xy
        conf[:, names.index(name)] = c

    base = np.array([300.0, 200.0])
    for side, dx in (("left", 20.0), ("right", -20.0)):
        put(f"{side}_shoulder", base + [dx, 0.0])
        put(f"{side}_hip", base + [0.6 * dx, 100.0])
    assert decide_root(names, uv, conf)[0] == "fixed"  # seated, still
    moving = np.linspace(0, 40, T)[:, None] * [1.0, 0.0]
    for side in ("left", "right"):
        for part in ("shoulder", "hip"):
            uv[:, names.index(f"{side}_{part}")] += moving
    mode, why = decide_root(names, uv, conf)
    assert mode == "free" and "moves" in why
    for side, dx in (("left", 10.0), ("right", -10.0)):  # legs well below the hips: standing
        put(f"{side}_knee", base + moving + [dx, 190.0])
        put(f"{side}_ankle", base + moving + [dx, 280.0])
    assert "stands" in decide_root(names, uv, conf)[1]
    for side in ("left", "right"):  # the same legs, guessed (low confidence): not standing, but still moving
        conf[:, names.index(f"{side}_ankle")] = 0.5
    assert "moves" in decide_root(names, uv, conf)[1]
    assert decide_root(names, np.full_like(uv, np.nan), np.zeros_like(conf))[0] == "fixed"


def test_detections_track_a_clip_and_summary_says_what_was_estimated(clip: Path, tmp_path: Path) -> None:
    """With near-exact detections (1 px noise) the tracker follows the clip in the image to within the
    detections' own error plus the model's 1-2 px, and in 3-D better than holding the first pose (one view
    still leaves depth open: perfect keypoints leave ~100 mm); summary.json records the root decision,
    the detections and what was estimated."""
    det = truth_detections(clip, noise_px=1.0)
    out = tmp_path / "kp"
    s = track_clip(clip, out, detections=det, body="model", progress=False)
    m = evaluate(out, clip)
    c = load_clip(clip)
    sk = c.skeleton()
    still = sk.keypoint_positions(sk.q_from_dict(c.init["joints"]))
    idx = [c.truth.keypoint_names.index(n) for n in sk.keypoints]
    static_mm = 1000 * float(np.mean(np.linalg.norm(c.truth.keypoints[:, idx] - still[None], axis=2)))
    assert s.root["mode"] == "fixed" and s.root["decided_by"].startswith("detections")
    assert s.detections["frames_with_person"] == len(det) and s.detections["source"] == "given"
    assert s.estimated == [] and m.mean_2d_error_px < 3.0 and m.mean_3d_error_mm < 0.8 * static_mm
    saved = json.loads((out / "summary.json").read_text())
    assert saved["body"]["source"].startswith("the model's own")


def test_without_init_json_the_first_pose_is_found(clip: Path, tmp_path: Path) -> None:
    folder = tmp_path / "noinit"
    import shutil

    shutil.copytree(clip, folder)
    truth = load_clip(folder).truth
    (folder / "init.json").unlink()
    write_keypoints2d(folder / "keypoints2d.npz", truth_detections(folder))
    s = track_clip(folder, tmp_path / "out", body="model", max_frames=3, progress=False)
    assert "first pose" in s.estimated
    init = json.loads((tmp_path / "out" / "init_estimated.json").read_text())["joints"]
    sk = load_clip(folder).skeleton()
    q = sk.q_from_dict(init)
    err = np.linalg.norm(sk.keypoint_positions(q) - truth.keypoints[0][[truth.keypoint_names.index(n)
                                                                          for n in sk.keypoints]], axis=1)
    assert err.max() < 0.08  # every keypoint within 8 cm of the truth from the detections alone
    (folder / "keypoints2d.npz").unlink()
    with pytest.raises(ClipError, match=r"init\.json does not exist and the first pose cannot be found"):
        track_clip(folder, tmp_path / "out2", detections=False, progress=False)


def test_frame_masks_leave_out_legs_and_bystanders(clip: Path) -> None:
    c = load_clip(clip)
    sk = c.skeleton()
    names = list(BLAZEPOSE_NAMES)
    uv = np.full((1, len(names), 2), np.nan)
    conf = np.zeros((1, len(names)))
    pts = {"left_shoulder": (180, 80), "right_shoulder": (140, 80), "left_hip": (172, 140), "right_hip": (148, 140),
           "left_knee": (175, 185), "right_knee": (145, 185), "left_ankle": (175, 230), "right_ankle": (145, 230)}
    for n, p in pts.items():
        uv[0, names.index(n)] = p
        conf[0, names.index(n)] = 0.9
    det = Detections(names, uv, conf)
    work = c.camera.scaled(0.5)
    m = FrameMasks(sk, work, c.camera, det, segmentation=False)(0)
    assert m["ignore"].shape == (work.height, work.width)
    assert m["ignore"][int(205 * 0.5), int(175 * 0.5)] and not m["ignore"][int(80 * 0.5), int(160 * 0.5)]
    box = m["person"]
    assert box[int(100 * 0.5), int(160 * 0.5)] and not box[5, 2]
    assert FrameMasks(sk, work, c.camera, None, segmentation=True)(0) == {}


def test_keypoint_evidence_floor_point_and_directions(clip: Path) -> None:
    """A standing person's feet on a known floor give the point under the pelvis; metric landmarks give
    the arm segments' directions in the world, and the direction term is 0 for a pose that matches them."""
    c = load_clip(clip)
    sk = c.skeleton("free")
    names = list(BLAZEPOSE_NAMES)
    cam = c.camera
    feet = np.array([0.1, 0.0, -0.85])  # a floor 0.92 m below the pelvis (ankles 0.07 m above it)
    P = {"left_hip": [0, 0.1, 0.0], "right_hip": [0, -0.1, 0.0], "left_shoulder": [0, 0.18, 0.5],
         "right_shoulder": [0, -0.18, 0.5], "left_knee": [0.05, 0.1, -0.45], "right_knee": [0.05, -0.1, -0.45],
         "left_ankle": [0.1, 0.1, -0.85], "right_ankle": [0.1, -0.1, -0.85]}
    uv = np.full((len(names), 2), np.nan)
    conf = np.zeros(len(names))
    for n, p in P.items():
        uv[names.index(n)] = cam.project(np.array(p, float)[None])[0]
        conf[names.index(n)] = 0.95
    ev = KeypointEvidence(sk, cam, names, KeypointParams(alpha_direction=2.0), floor=-0.92, up=sk.up)
    t = ev.frame(uv, conf)
    assert t.floor_point is not None
    np.testing.assert_allclose(t.floor_point, feet, atol=1e-6)
    assert KeypointEvidence(sk, cam, names).frame(uv, conf).floor_point is None  # no floor given
    # directions: landmarks in camera axes; the model's own arm at q gives them exactly
    q = sk.rest()
    kp = dict(zip(sk.keypoints, sk.keypoint_positions(q), strict=True))
    world = np.full((len(names), 3), np.nan)
    for n in ("left_shoulder", "left_elbow", "left_wrist", "right_shoulder", "right_elbow", "right_wrist"):
        world[names.index(n)] = cam.to_camera(kp[n][None])[0]
        uv[names.index(n)] = cam.project(kp[n][None])[0]
        conf[names.index(n)] = 0.95
    t = ev.frame(uv, conf, world)
    assert t.directions is not None and t.direction_weight[0].sum() == pytest.approx(4 * 0.95)
    pts = sk.frame_positions(q, ev.frame_ids)[None]
    flipped = q.copy()
    flipped[sk.joint_index("left_elbow_flexion")] += 1.0
    costs = ev.cost(t, np.stack([pts[0], sk.frame_positions(flipped, ev.frame_ids)]))
    assert costs[1] > costs[0] + 1.0


@pytest.mark.skipif(not __import__("humim.detect", fromlist=["x"]).detector_available(),
                    reason="MediaPipe is not installed (optional extra: pip install 'humim[detect]')")
def test_a_plain_video_alone_gives_joint_angles(tmp_path: Path) -> None:
    """`humim track VIDEO --out DIR` with nothing but the video of a person raising both arms forward and up
    to 150 deg: the camera is placed, the first pose and the body found, and angles.csv reaches a
    shoulder elevation of at least 140 deg on both sides (the issue's target for a real video of arms
    raised overhead); summary.json lists what was estimated."""
    from humim.cli import main

    clip = make_clip(tmp_path / "flex", SynthSettings(seconds=4.0, fps=15, width=480, height=360,
                                                      motion="shoulder_flexion", seed=31), progress=False)
    video = tmp_path / "alone" / "patient.mp4"
    video.parent.mkdir()
    video.write_bytes((clip / "video.mp4").read_bytes())
    out = tmp_path / "res"
    assert main(["track", str(video), "--out", str(out)]) == 0
    assert main(["export", str(out), "--format", "angles"]) == 0
    import csv

    rows = list(csv.DictReader((out / "angles.csv").open()))
    for side in ("left", "right"):
        values = [float(r[f"{side}_shoulder_elevation"]) for r in rows if r[f"{side}_shoulder_elevation"]]
        assert max(values) >= 140.0, (side, max(values))
    s = json.loads((out / "summary.json").read_text())
    assert {"first pose", "body (segment lengths)"} <= set(s["estimated"])
    assert any(e.startswith("camera placement") for e in s["estimated"])
    assert (out / "scene_estimated.json").is_file() and (out / "init_estimated.json").is_file()


def test_the_person_is_found_again_after_frames_without_them(clip: Path, tmp_path: Path) -> None:
    """Frames 12-17 show the empty scene (no person, no detection): they are flagged, and at the first
    frame with the person back the tracker starts again from the detections, so the frames after the
    gap are tracked as well as those before it (the 2-D error there within 2 px of before)."""
    import shutil

    import cv2

    folder = tmp_path / "gap"
    shutil.copytree(clip, folder)
    empty = cv2.imread(str(folder / "background.png"))
    frames = sorted((folder / "frames").iterdir())
    for f in frames[12:18]:
        cv2.imwrite(str(f), empty)
    det = truth_detections(folder, noise_px=1.0)
    det.uv[12:18] = np.nan
    det.confidence[12:18] = 0.0
    out = tmp_path / "out"
    s = track_clip(folder, out, detections=det, body="model", progress=False)
    assert s.reliability["reacquired_at"] == [18], s.reliability
    m = evaluate(out, folder)
    before, after = np.nanmean(m.errors_2d_px[:12]), np.nanmean(m.errors_2d_px[18:])
    assert after < before + 2.0, (before, after)


def test_reacquire_restarts_only_when_the_detections_explain_the_frame_better(clip: Path) -> None:
    """After a gap the tracker restarts from the detections' first pose only if that pose explains the frame
    better than the track's own: from a pose far off (the rest pose at frame 20 of an abduction) it restarts;
    from the true pose, with detections shifted 12 px off the person, it keeps the track (None)."""
    import cv2

    from humim.fitting import FitSettings, first_pose
    from humim.observation import LikelihoodParams, ObservationModel
    from humim.pipeline import reacquire

    c = load_clip(clip)
    sk = c.skeleton("fixed")
    t = 20
    truth_q = c.truth.q[t]
    frames = sorted((clip / "frames").iterdir())
    image = cv2.imread(str(frames[t]))
    det = truth_detections(clip, noise_px=1.0)
    ev = KeypointEvidence(sk, c.camera, det.names, KeypointParams())
    obs = ObservationModel(sk, c.camera, cv2.imread(str(frames[0])), c.truth.q[0], background=c.background,
                           params=LikelihoodParams(), keypoints=ev)
    kp = ev.frame(det.uv[t], det.confidence[t])
    prepared = obs.prepare(image, kp)
    rest = sk.rest()
    again = reacquire(sk, c.camera, ev, kp, rest, obs, prepared, rest)
    assert again is not None
    assert np.linalg.norm(sk.keypoint_positions(again) - sk.keypoint_positions(truth_q), axis=1).mean() < \
        np.linalg.norm(sk.keypoint_positions(rest) - sk.keypoint_positions(truth_q), axis=1).mean()
    shifted = ev.frame(det.uv[t] + [12.0, 0.0], det.confidence[t])
    off = first_pose(sk, c.camera, ev, shifted, rest, settings=FitSettings()).q
    lik = obs.log_likelihood(obs.prepare(image, shifted), np.stack([off, truth_q]))
    assert lik[1] > lik[0]  # the premise: the true pose explains this frame better than the shifted fit
    assert reacquire(sk, c.camera, ev, shifted, rest, obs, obs.prepare(image, shifted), truth_q) is None
