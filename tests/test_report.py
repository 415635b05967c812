"""Clinical report (humim.report, humim report): content, snapshots, settings, and rendering in Chromium."""

from __future__ import annotations

import base64
import json
import re
import shutil
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from helpers import finished
from test_angles import yup_urdf

from humim.camera import Camera
from humim.cli import main
from humim.exceptions import HumimError, HumimWarning
from humim.export import PoseTrack, write_json, write_poses
from humim.report import BONES, analyze, write_report
from humim.skeleton import Skeleton

FPS = 20.0
N_REPS = 3
CHROMIUM = "/usr/bin/chromium"
LEFT_RGB, RIGHT_RGB = (0x1F, 0x77, 0xB4), (0xD6, 0x27, 0x28)  # report.SIDE_COLOURS


def flexion_exercise(sk: Skeleton, n_reps: int = N_REPS, period: float = 2.0, movement: str = "flexion") -> PoseTrack:
    """Both shoulders flex (``movement="abduction"``: abduct) 0 -> 100 deg (right) / 80 deg (left) and back, n times,
    elbows bent 30 deg. (One camera measures shoulder flexion poorly, abduction well: the report calls the first
    not reliable, the second reliable.)"""
    t = np.arange(0, n_reps * period + 1.0, 1 / FPS)
    phase = np.clip(t - 0.5, 0, n_reps * period)
    wave = 0.5 * (1 - np.cos(2 * np.pi * phase / period))
    Q = np.zeros((len(t), sk.nq))  # anatomical neutral: clinical flexion = the flexion joint here
    Q[:, [sk.joint_index("left_elbow_flexion"), sk.joint_index("right_elbow_flexion")]] = np.radians(30)
    Q[:, sk.joint_index(f"right_shoulder_{movement}")] = np.radians(100 * wave)
    Q[:, sk.joint_index(f"left_shoulder_{movement}")] = np.radians(80 * wave)
    kp = np.array([sk.keypoint_positions(q) for q in Q])
    return PoseTrack(sk.joint_names, list(sk.keypoints), np.arange(len(t)), t, Q, kp)


@pytest.fixture(scope="module")
def result_and_clip(tmp_path_factory) -> tuple[Path, Path]:
    sk = Skeleton.default()
    root = tmp_path_factory.mktemp("report")
    res, clip = root / "result", root / "clip"
    res.mkdir()
    clip.mkdir()
    tr = flexion_exercise(sk, movement="abduction")
    write_poses(res / "poses.csv", tr)
    write_json(res / "summary.json", finished(len(tr), tracker="end_effector", fps_video=FPS,
                                               settings={"particles": 25, "seed": 7}))
    make_clip(clip, len(tr))
    return res, clip


def make_clip(clip: Path, n: int, **scene: object) -> Path:
    """A clip folder: scene.json (camera, fps and ``scene`` fields, e.g. urdf, keypoints), n grey frames."""
    clip.mkdir(parents=True, exist_ok=True)
    cam = Camera.look_at([2.4, -0.4, 0.6], [0, 0, 0.3], width=320, height=240)
    (clip / "scene.json").write_text(json.dumps({"camera": cam.to_json(), "fps": FPS, **scene}))
    vw = cv2.VideoWriter(str(clip / "video.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), FPS, (320, 240))
    for _ in range(n):
        vw.write(np.full((240, 320, 3), 100, np.uint8))  # plain grey: anything else is the overlay
    vw.release()
    return clip


def renamed_model(folder: Path) -> tuple[Path, dict[str, str]]:
    """The default URDF with its thorax link called 'chest', and keypoints without a neck: neither
    humim's segment names nor its keypoint names fit. Returns (urdf, scene.json keypoints)."""
    folder.mkdir(parents=True, exist_ok=True)
    urdf = folder / "chest.urdf"
    urdf.write_text(Path(Skeleton.default().urdf_path).read_text().replace('"thorax"', '"chest"'))
    return urdf, {k: v for k, v in Skeleton.default().keypoints.items() if k != "neck"}


def _images(html: str) -> list[bytes]:
    return [base64.b64decode(m) for m in re.findall(r"data:image/png;base64,([A-Za-z0-9+/=]+)", html)]


def test_report_content(result_and_clip):
    res, clip = result_and_clip
    assert main(["report", str(res), str(clip)]) == 0
    html = (res / "report.html").read_text()
    # self-contained: no external resources
    assert not re.search(r"(src|href)=['\"]?(https?:|file:|/)", html)
    imgs = _images(html)
    assert len(imgs) >= 4 + 4  # plot groups (shoulder, elbow, trunk, neck) + snapshots
    for b in imgs:
        assert b[:8] == b"\x89PNG\r\n\x1a\n"
    # repetition table: exactly N_REPS abduction repetitions per side
    reps = html.split("<h2>Repetitions</h2>")[1].split("<h2>")[0]
    for side in ("left", "right"):
        assert re.findall(rf"<tr><td>{side}_shoulder_abduction</td><td>(\d)</td>", reps) == ["1", "2", "3"]
    summary = json.loads((res / "clinical.json").read_text())
    assert summary["angles"]["right_shoulder_abduction"]["count"] == N_REPS
    assert summary["angles"]["right_shoulder_abduction"]["reliable"] is True
    assert summary["angles"]["right_shoulder_abduction"]["max"] == pytest.approx(100, abs=1.0)
    (asym,) = [a for a in summary["asymmetry"] if a["angle"] == "shoulder_abduction"]
    assert asym["difference"] == pytest.approx(20, abs=1.0)
    # settings from summary.json and the analysis
    assert "settings.particles" in html and "Butterworth" in html and "end_effector" in html
    assert "Norkin" in html and "Greene" in html


def test_snapshots_show_projected_skeleton(result_and_clip):
    res, clip = result_and_clip
    an = analyze(res, clip)
    from humim.report import snapshot_frames, snapshots

    picks = snapshot_frames(an, 4)
    assert any("shoulder abduction max" in c for _, c in picks)
    snaps = snapshots(an, clip, 4, width=320)  # same size as the video: pixels line up with the camera
    assert len(snaps) == 4
    cam = Camera.from_json(clip / "scene.json")
    for png, cap in snaps:
        img = cv2.imdecode(np.frombuffer(base64.b64decode(png), np.uint8), cv2.IMREAD_COLOR)
        assert img.shape == (240, 320, 3)
        f = int(cap.split(":")[0].split()[1])
        kp = an.track.keypoints[f]
        uv = cam.project(kp)
        # the elbow-to-wrist bone's midpoint is drawn in green (BGR 40, 230, 40) on the grey frame
        i, j = an.track.keypoint_names.index("right_elbow"), an.track.keypoint_names.index("right_wrist")
        u, v = np.round(0.5 * (uv[i] + uv[j])).astype(int)
        patch = img[v - 2: v + 3, u - 2: u + 3].reshape(-1, 3).astype(int)
        assert (np.abs(patch - [40, 230, 40]).sum(axis=1) < 60).any(), cap
    grey = (np.abs(img.astype(int) - 100).sum(axis=2) < 12).mean()
    assert 0.8 < grey < 0.999  # mostly the grey frame, plus the overlay
    assert ("right_elbow", "right_wrist") in BONES


def test_keypoints_only_result(tmp_path):
    """A result whose joints are not the default model's falls back to keypoint angles."""
    sk = Skeleton.default()
    tr = flexion_exercise(sk, 2)
    tr.joint_names = [f"j{i}" for i in range(len(tr.joint_names))]
    write_poses(tmp_path / "poses.csv", tr)
    an = analyze(tmp_path)
    assert an.skeleton is None and an.raw.method == "keypoints"
    assert an.fps == pytest.approx(FPS)  # from the time column (no summary.json)
    assert an.session.angles["right_shoulder_flexion"].count == 2
    assert write_report(tmp_path).is_file()


def test_missing_matplotlib_is_a_clear_error(result_and_clip, monkeypatch):
    res, _ = result_and_clip
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(HumimError, match=r"pip install 'humim\[report\]'"):
        write_report(res, out=res / "x.html")


@pytest.mark.browser
def test_report_renders_in_chromium(result_and_clip, tmp_path):
    if not Path(CHROMIUM).exists() or shutil.which(CHROMIUM) is None:
        pytest.skip("chromium not installed at /usr/bin/chromium")
    playwright = pytest.importorskip("playwright.sync_api")
    res, clip = result_and_clip
    page_file = write_report(res, clip, out=tmp_path / "report.html")
    shot = tmp_path / "shot.png"
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--disable-gpu"])
        try:
            page = browser.new_page(viewport={"width": 1000, "height": 800})
            page.goto(page_file.as_uri())
            page.wait_for_load_state("load")
            n_img = page.evaluate("Array.from(document.images)"
                                  ".filter(i => i.complete && i.naturalWidth > 0).length")
            page.screenshot(path=str(shot), full_page=True)
        finally:
            browser.close()
    assert n_img >= 8  # every embedded PNG decoded
    img = cv2.imread(str(shot))[..., ::-1].astype(int)  # RGB
    assert img.shape[0] > 1500  # a long page, not an error stub
    assert img.std() > 20  # not blank

    def count(rgb: tuple[int, int, int], tol: int = 40) -> int:
        return int((np.abs(img - rgb).sum(axis=2) < tol).sum())

    assert count(LEFT_RGB) > 500 and count(RIGHT_RGB) > 500  # left / right angle curves
    # no normal-range band filling the plots (it used to cover every panel); the limits are lines, drawn where
    # they fall within a panel (here none: 0-100 deg of flexion against -60 / 180)
    assert count((223, 244, 223), 12) < 500


def test_input_notes_in_the_report(result_and_clip, tmp_path):
    """summary.json facts that limit trust (no background.png, a corrected init.json, keyframes, a
    run that stopped early) are stated at the top of the report; a clean run states none."""
    from humim.report import input_notes

    res, _ = result_and_clip
    assert input_notes(json.loads((res / "summary.json").read_text())) == []
    summary = {"tracker": "end-effector", "fps_video": FPS, "complete": False, "frames_done": 40,
               "frames_total": 61, "error": "ClipError: frame 40 unreadable",
               "background": "median of the video; 8.2 % of the image filled in",
               "init_refinement": {"applied": True, "gain_nats": 9.9, "joint_change_rms_deg": 6.04},
               "keyframes": [10, 20], "keyframes_refined": [20]}
    notes = input_notes(summary)
    assert len(notes) == 4
    assert "40 of 61 frames" in notes[0] and "frame 40 unreadable" in notes[0]
    assert "no background.png" in notes[1] and "8.2 %" in notes[1]
    assert "6.0 deg rms" in notes[2]
    assert "2 keyframe(s) (1 corrected" in notes[3]
    out = tmp_path / "r"
    out.mkdir()
    (out / "poses.csv").write_bytes((res / "poses.csv").read_bytes())
    write_json(out / "summary.json", summary)
    write_report(out)
    page = (out / "report.html").read_text()
    assert "About the input" in page and "no background.png" in page and "6.0 deg rms" in page
    moved = input_notes({"background": "background.png, translated by (-6.0, -3.0) px onto the video (camera moved)",
                         "mask_note": "frame 0's foreground mask matches the body poorly (1 - Dice = 0.54)"})
    assert "camera moved after background.png" in moved[0] and "(-6.0, -3.0) px" in moved[0]
    assert "1 - Dice = 0.54" in moved[1]


def test_report_for_a_skeleton_without_humims_names(tmp_path, capsys):
    """Another URDF: the report is still written, without clinical angles, saying which frame / keypoint
    is missing and how to name them (was: SegmentMap.thorax: unknown frame 'thorax', no report)."""
    urdf, kps = renamed_model(tmp_path / "model")
    sk = Skeleton.from_urdf(urdf, keypoints=kps)
    tr = flexion_exercise(sk, 2)
    res = tmp_path / "result"
    write_poses(res / "poses.csv", tr)
    clip = make_clip(tmp_path / "clip", len(tr), urdf=str(urdf), keypoints=kps)
    write_json(res / "summary.json", finished(len(tr), fps_video=FPS, clip=str(clip)))
    assert main(["report", str(res)]) == 0
    err = capsys.readouterr().err
    assert "warning: clinical angles not computed: frame-based angles: SegmentMap.thorax: unknown frame " \
           "'thorax'" in err and "KeypointMap.neck: unknown keypoint 'neck'" in err and "--segments" in err
    page = (res / "report.html").read_text()
    assert "Clinical angles not computed" in page and "--keypoint-map" in page
    assert json.loads((res / "clinical.json").read_text())["angles"] == {}
    assert main(["report", str(res), "--segments", '{"thorax": "chest"}']) == 0
    an = json.loads((res / "clinical.json").read_text())
    assert an["settings"]["method"] == "frames"
    assert an["angles"]["right_shoulder_flexion"]["count"] == 2
    assert main(["report", str(res), "--segments", '{"thorax": "torso"}']) == 1  # a given map must fit
    assert "SegmentMap.thorax: unknown frame 'torso'" in capsys.readouterr().err


def test_summary_clip_resolved_or_said(tmp_path, monkeypatch, capsys):
    """summary.json's clip is relative to the working directory at track time: also tried next to the
    result; when not found, the paths tried are named (was: the default model, silently)."""
    (tmp_path / "model").mkdir()
    urdf = yup_urdf(tmp_path / "model")  # the default's joints: only its keypoints tell it from the default
    sk = Skeleton.from_urdf(urdf, keypoints=Skeleton.default().keypoints)
    tr = flexion_exercise(sk, 2)
    res = tmp_path / "work" / "clip_r"
    write_poses(res / "poses.csv", tr)
    write_json(res / "summary.json", finished(len(tr), fps_video=FPS, clip="clip"))
    make_clip(tmp_path / "work" / "clip", len(tr), urdf=str(urdf))
    monkeypatch.chdir(tmp_path)
    an = analyze(res)
    assert an.skeleton is not None and an.skeleton.urdf_path == urdf
    assert an.raw.method == "frames" and an.settings["skeleton"] == str(urdf)
    shutil.rmtree(tmp_path / "work" / "clip")
    with pytest.warns(HumimWarning, match=r"summary.json: clip 'clip': it was not found \(tried .*clip, "
                                          r".*clip_r/clip, .*work/clip\); no skeleton"):
        an = analyze(res)
    assert an.skeleton is None and "it was not found" in an.notes[0]
    assert main(["report", str(res), str(tmp_path / "work")]) == 1  # a given clip without scene.json
    assert "no scene.json" in capsys.readouterr().err


def test_angles_are_missing_only_where_a_missing_value_counts():
    """A dropped left elbow value blanks the left elbow flexion of that frame, not the right side's or
    the shoulders' (which do not depend on it); every other value equals the clean track's angles."""
    from humim.angles import compute_angles
    from humim.report import track_angles

    sk = Skeleton.default()
    tr = flexion_exercise(sk, 1)
    ref = compute_angles(tr, sk)
    q = tr.q.copy()
    q[10, sk.joint_index("left_elbow_flexion")] = np.nan
    got = track_angles(PoseTrack(tr.joint_names, tr.keypoint_names, tr.frame, tr.time, q, tr.keypoints), sk)
    blank = ~np.isfinite(got.values) & np.isfinite(ref.values)
    assert sorted({got.names[j] for _, j in zip(*np.nonzero(blank), strict=True)}) == ["left_elbow_flexion"]
    assert np.flatnonzero(blank.any(axis=1)).tolist() == [10]
    np.testing.assert_allclose(got.values[~blank], ref.values[~blank], atol=1e-9, equal_nan=True)


def test_the_tracked_body_is_the_results_skeleton(tmp_path):
    """A run that fitted a body (body.json in the result) moved the keypoints off the bare URDF's: the
    skeleton is rebuilt with it, so the limits, the frame-based angles and the BVH still apply."""
    from humim.body import BodyShape, apply_body
    from humim.report import resolve_skeleton

    body = BodyShape(scale=1.12)
    sk = apply_body(Skeleton.default(), body)
    tr = flexion_exercise(sk, 1)
    res = tmp_path / "r"
    write_poses(res / "poses.csv", tr)
    summary = finished(len(tr), fps_video=FPS, root={"mode": "fixed", "decided_by": "given"})
    write_json(res / "summary.json", summary)
    with pytest.warns(HumimWarning, match="not its skeleton"):
        assert resolve_skeleton(tr, None, summary, res) is None  # the bare model: keypoints 12 % off
    body.save(res / "body.json")
    got = resolve_skeleton(tr, None, summary, res)
    assert got is not None
    np.testing.assert_allclose(got.keypoint_positions(tr.q[5]), tr.keypoints[5], atol=1e-9)


def test_report_says_how_far_to_trust_it(tmp_path):
    """With poses.csv's uncertainty and flags: clinical.json says per angle whether it is reliable (a clean,
    certain abduction exercise: the abduction is; forearm rotation from one camera is not), frames without a
    person get no angle and are said, the title is the clip's, the settings keep their digits, and no local
    path of the machine reaches the page."""
    sk = Skeleton.default()
    tr = flexion_exercise(sk, movement="abduction")
    T = len(tr)
    q, kp = tr.q.copy(), tr.keypoints.copy()
    hidden = slice(60, 70)  # frames 60-69: no person visible
    q[hidden], kp[hidden] = np.nan, np.nan
    flags = [()] * T
    flags[60:70] = [("no_person",)] * 10
    flags[10:14] = [("left_hand_lost",)] * 4
    sd = np.full(q.shape, np.radians(1.0))
    sd[hidden] = np.nan
    res, clip = tmp_path / "result", tmp_path / "session_12"
    write_poses(res / "poses.csv", PoseTrack(tr.joint_names, tr.keypoint_names, tr.frame, tr.time, q, kp, sd, flags))
    make_clip(clip, T)
    write_json(res / "summary.json", finished(T, tracker="end-effector", fps_video=FPS, clip=str(clip.resolve()),
                                              out=str(res.resolve()),
                                              settings={"ee_sigma": 0.05, "ik": {"tolerance": 0.001}},
                                              background="background.png", estimated=["body (segment lengths)"],
                                              reliability={"frames": T, "no_person_frames": 10}))
    out = write_report(res, clip)
    page = out.read_text()
    js = json.loads((res / "clinical.json").read_text())
    a = js["angles"]
    assert a["right_shoulder_abduction"]["reliable"] is True and a["right_shoulder_abduction"]["count"] == N_REPS
    assert a["left_forearm_pronation"]["reliable"] is False and a["left_forearm_pronation"]["reasons"]
    assert all(isinstance(v["reliable"], bool) for v in an_angles(js))
    assert js["frames"]["without_person"] == 10 and js["title"].startswith("Movement report: session_12")
    an = analyze(res, clip)
    assert np.isnan(an.angles["right_shoulder_abduction"][60:70]).all()
    assert np.isfinite(an.angles["right_shoulder_abduction"][:60]).all()
    box = page.split("How far to trust this")[1].split("</div>")[0]
    assert "No person was visible in 10 frames (60–69)" in box and "body (segment lengths)" in box
    assert "Reliable here:" in box and "right shoulder abduction" in box.split("Reliable here:")[1].split(".")[0]
    assert "<h1>Movement report: session_12 (result result)</h1>" in page
    assert "<td>0.05</td>" in page and "<td>0.001</td>" in page  # not rounded to 0.1 and 0.0
    assert str(tmp_path) not in page and str(tmp_path.resolve()) not in page
    assert "max as % of normal</b>" in page  # the columns are explained on the page


def an_angles(js: dict) -> list[dict]:
    return list(js["angles"].values())


def test_a_summary_clip_that_is_not_a_clip_is_said_so(tmp_path):
    tr = flexion_exercise(Skeleton.default(), 1)
    res = tmp_path / "result"
    write_poses(res / "poses.csv", tr)
    (tmp_path / "notaclip").mkdir()
    write_json(res / "summary.json", finished(len(tr), fps_video=FPS, clip=str(tmp_path / "notaclip")))
    with pytest.warns(HumimWarning, match=r"notaclip exists but is not a clip folder \(no scene.json\)"):
        analyze(res)
