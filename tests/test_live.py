"""Live mode (humim.live, ``humim live``): the drop policy, capture, feedback, whole sessions and their endings.

The sessions play short synthetic clips as a camera would deliver them (``--realtime``); the result folder
is checked against its own counts (every frame received is tracked, skipped during the set-up, or dropped)
and against the clip's ground truth.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from humim.angles import compute_angles
from humim.cli import main
from humim.clinical import RepetitionSettings, detect_repetitions
from humim.detect import BLAZEPOSE_NAMES, Detections, exchange_sides
from humim.export import PoseTrack, read_poses, read_summary, write_poses
from humim.io import VideoWriter, load_clip
from humim.live import (
    CaptureThread,
    Exercise,
    Frame,
    FrameSource,
    LatestFrame,
    LiveFeedback,
    SwapFilter,
    frame_runs,
)
from humim.skeleton import Skeleton
from humim.synth import SynthSettings, make_clip

# ---------------------------------------------------------------------------------------------- the mailbox


@settings(max_examples=200, deadline=None)
@given(st.lists(st.sampled_from(["put", "take"]), max_size=60))
def test_latest_frame_keeps_only_the_newest(ops: list[str]) -> None:
    """Against a model: take() gives the last item put since the previous take; every other put is dropped."""
    box: LatestFrame[int] = LatestFrame()
    waiting: int | None = None
    n_put = dropped = taken = 0
    for op in ops:
        if op == "put":
            if waiting is not None:
                dropped += 1
            waiting = n_put
            box.put(n_put)
            n_put += 1
        else:
            got = box.take(timeout=0)
            assert got == waiting
            if waiting is not None:
                taken += 1
            waiting = None
    assert (box.put_count, box.taken, box.dropped, box.pending) == (n_put, taken, dropped, waiting is not None)
    assert box.put_count == box.taken + box.dropped + int(box.pending)


def test_slow_consumer_gets_the_newest_frame() -> None:
    """A producer every 2 ms, a consumer taking every 25 ms: it gets what was put last (never an older item,
    never a queue), and the counts add up."""
    box: LatestFrame[int] = LatestFrame()
    last_put = [-1]
    done = threading.Event()

    def produce() -> None:
        for i in range(250):
            box.put(i)
            last_put[0] = i
            time.sleep(0.002)
        done.set()
        box.close()

    th = threading.Thread(target=produce)
    th.start()
    got: list[tuple[int, int]] = []
    while True:
        before = last_put[0]
        item = box.take(timeout=5.0)
        if item is None:
            break
        got.append((item, before))
        time.sleep(0.025)
    th.join()
    values = [v for v, _ in got]
    assert values == sorted(set(values)), "items out of order or repeated"
    # what was taken was at least as new as everything put before take() was called (a put may race in after)
    assert all(v >= before for v, before in got)
    assert 250 > len(values) > 0 and box.dropped > 150
    assert box.put_count == 250 == box.taken + box.dropped + int(box.pending)
    assert values[-1] == 249  # the newest survives to the end


def test_closed_mailbox_wakes_the_consumer() -> None:
    box: LatestFrame[int] = LatestFrame()
    threading.Timer(0.05, box.close).start()
    t0 = time.monotonic()
    assert box.take(timeout=5.0) is None
    assert time.monotonic() - t0 < 2.0


def test_frame_runs() -> None:
    assert frame_runs([]) == []
    assert frame_runs([0, 1, 2, 5, 7, 8]) == [[0, 2], [5, 5], [7, 8]]
    assert frame_runs([3]) == [[3, 3]]


# ---------------------------------------------------------------------------------------------- capture
def numbered_video(path: Path, n: int, fps: float) -> Path:
    """A video whose frame i is uniformly grey level 10 * i (decodes within a few levels)."""
    with VideoWriter(path, fps, (64, 48)) as w:
        for i in range(n):
            w.write(np.full((48, 64, 3), 10 * i, np.uint8))
    return path


def frame_number(img: np.ndarray) -> int:
    return int(round(float(img.mean()) / 10))


def test_capture_frame_by_frame_drops_nothing(tmp_path: Path) -> None:
    video = numbered_video(tmp_path / "v.avi", 20, 25.0)
    box: LatestFrame[Frame] = LatestFrame()
    cap = CaptureThread(FrameSource(video), box, pace="every")
    cap.start()
    got = []
    while (f := box.take(timeout=5.0)) is not None:
        got.append(f)
        time.sleep(0.01)  # a slow consumer
    cap.join(5.0)
    assert [f.index for f in got] == list(range(20))
    assert [frame_number(f.image) for f in got] == list(range(20))
    assert [f.t_video for f in got] == pytest.approx([i / 25.0 for i in range(20)])
    assert box.dropped == 0 and cap.ended_by == "end of the video" and cap.error is None


def test_capture_in_real_time_gives_the_frame_due_now(tmp_path: Path) -> None:
    """A 50 frames/s file played as a camera, a consumer taking every 60 ms: each frame taken is the one due
    at that moment (give or take the frame being put), and the others are dropped."""
    fps = 50.0
    video = numbered_video(tmp_path / "v.avi", 25, fps)
    box: LatestFrame[Frame] = LatestFrame()
    cap = CaptureThread(FrameSource(video), box, pace="realtime")
    cap.start()
    got = []
    while (f := box.take(timeout=5.0)) is not None:
        due = (time.time() - cap.t0) * fps
        got.append((f, due))
        time.sleep(0.06)
    cap.join(5.0)
    idx = [f.index for f, _ in got]
    assert idx == sorted(set(idx)) and idx[-1] == 24
    assert all(frame_number(f.image) == f.index for f, _ in got)
    # frame i is put at i / fps: the one taken is the newest put (its index the frames due, floor) or, when a
    # put races the take, one older; never several frames old (no queue)
    assert all(due - 2 <= f.index <= due + 0.5 for f, due in got), [(f.index, round(due, 1)) for f, due in got]
    assert 4 <= len(got) <= 12
    assert box.put_count == 25 == box.taken + box.dropped + int(box.pending)


def test_source_errors_name_the_source(tmp_path: Path) -> None:
    from humim.exceptions import ClipError

    with pytest.raises(ClipError, match="not a video file, and not a camera index"):
        FrameSource(tmp_path / "nothing.mp4")
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"not a video")
    with pytest.raises(ClipError, match="bad.mp4"):
        FrameSource(bad)


# ---------------------------------------------------------------------------------------------- swaps
def person_detection(t: int, swapped: bool = False) -> Detections:
    """One frame of BlazePose-named detections of a person facing the camera (their left on the image's right),
    drifting 2 px a frame; ``swapped``: the detector's left/right labels exchanged."""
    at = {"nose": (320, 100), "left_eye": (330, 90), "right_eye": (310, 90), "left_shoulder": (380, 180),
          "right_shoulder": (260, 180), "left_elbow": (400, 260), "right_elbow": (240, 260),
          "left_wrist": (405, 330), "right_wrist": (235, 330), "left_hip": (350, 350), "right_hip": (290, 350)}
    names = list(BLAZEPOSE_NAMES)
    uv = np.full((1, len(names), 2), np.nan)
    conf = np.zeros((1, len(names)))
    for n, (u, v) in at.items():
        uv[0, names.index(n)] = (u + 2 * t, v)
        conf[0, names.index(n)] = 0.9
    det = Detections(names, uv, conf, image_size=(640, 480))
    return exchange_sides(det, np.array([True])) if swapped else det


def test_swap_filter_undoes_a_swap_of_the_newest_frame() -> None:
    sf = SwapFilter(window=30)
    for t in range(10):
        out = sf(person_detection(t))
        np.testing.assert_array_equal(out.uv, person_detection(t).uv)  # consistent labels are left alone
    swapped = person_detection(10, swapped=True)
    out = sf(swapped)
    i = list(BLAZEPOSE_NAMES).index("left_shoulder")
    assert swapped.uv[0, i, 0] < 320 < out.uv[0, i, 0]  # back on the image's right, where the person's left is
    np.testing.assert_array_equal(out.uv, person_detection(10).uv)
    assert sf.swapped == 1
    np.testing.assert_array_equal(sf(person_detection(11)).uv, person_detection(11).uv)  # the next, labelled right
    assert sf.swapped == 1


# ---------------------------------------------------------------------------------------------- feedback
def abduction_poses(sk: Skeleton, reps: int, fps: float, seconds_per_rep: float = 2.0) -> tuple[np.ndarray,
                                                                                                  np.ndarray]:
    """(time (T,), q (T, nq)): ``reps`` right-shoulder abductions 0 -> 90 deg -> 0 with 1 s of rest before and after."""
    n_rep = int(round(seconds_per_rep * fps))
    rest = int(round(fps))
    profile = np.r_[np.zeros(rest), np.tile(0.5 - 0.5 * np.cos(np.linspace(0, 2 * np.pi, n_rep, endpoint=False)), reps),
                    np.zeros(rest)]
    q = np.tile(sk.rest(), (len(profile), 1))
    q[:, sk.joint_index("right_shoulder_abduction")] = np.radians(90.0) * profile
    return np.arange(len(profile)) / fps, q


def test_feedback_angles_and_counts_match_the_offline_analysis(upper_body: Skeleton) -> None:
    """Frame by frame, the live angles are compute_angles' (as humim report computes them) and the count at
    the end is detect_repetitions' on the whole series; a repetition counts once it has come back to rest."""
    fps = 15.0
    t, q = abduction_poses(upper_body, 3, fps)
    fb = LiveFeedback(upper_body, Exercise("right_shoulder_abduction", (80.0, 100.0)))
    counts = []
    for ti, qi in zip(t, q, strict=True):
        cur = fb.add(float(ti), qi)
        counts.append(fb.info()["exercise"]["count"])
    fb.finish()
    kp = np.stack([upper_body.keypoint_positions(qi) for qi in q])
    track = PoseTrack(upper_body.joint_names, list(upper_body.keypoints), np.arange(len(t)), t, q, kp)
    ref = compute_angles(track, upper_body)
    name = "right_shoulder_abduction"
    np.testing.assert_allclose(fb.values[name], ref[name], atol=1e-9)
    assert cur[name] == pytest.approx(ref[name][-1], abs=1e-9)
    offline = detect_repetitions(ref[name], fps, RepetitionSettings(), time=t)
    info = fb.info()["exercise"]
    assert len(offline) == 3 and info["count"] == 3 and fb.counts[name] == 3
    assert info["in_target"] == 3 and info["last_peak"] == pytest.approx(90.0, abs=1.0)
    assert fb.rest[name] == "low" and info["target_source"] == "set by the therapist"
    # counts grow one by one, each after the arm came down (2 s per repetition after 1 s of rest)
    first = [int(np.argmax(np.asarray(counts) >= k)) / fps for k in (1, 2, 3)]
    assert all(1.0 + 2.0 * k - 0.8 <= ti <= 1.0 + 2.0 * k + 0.6 for k, ti in zip((1, 2, 3), first, strict=True)), first
    # the other angles do not move: no repetitions there
    assert sum(fb.counts.values()) == 3


def test_feedback_follows_the_angle_moving_most(upper_body: Skeleton) -> None:
    t, q = abduction_poses(upper_body, 2, 15.0)
    fb = LiveFeedback(upper_body)
    for ti, qi in zip(t, q, strict=True):
        fb.add(float(ti), qi)
    info = fb.info()["exercise"]
    assert info["angle"] == "right_shoulder_abduction" and info["auto"]
    assert info["target_source"] == "normal adult range" and info["target"] == [0.0, 180.0]
    fb.set_exercise(Exercise("left_elbow_flexion"))
    assert fb.info()["exercise"]["angle"] == "left_elbow_flexion"
    with pytest.raises(Exception, match="unknown exercise angle"):
        Exercise("elbow")
    with pytest.raises(Exception, match="LO < HI"):
        Exercise(None, (100.0, 80.0))


# ---------------------------------------------------------------------------------------------- sessions
@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """10.5 s of seated shoulder abduction (two repetitions, the second back down at 10.3 s), 15 frames/s,
    320x240, mp4."""
    return make_clip(tmp_path_factory.mktemp("live") / "abduction",
                     SynthSettings(seconds=10.5, fps=15, width=320, height=240, motion="shoulder_abduction", seed=3),
                     progress=False)


def live_args(clip: Path, out: Path, *extra: str) -> list[str]:
    return ["live", str(clip / "video.mp4"), "--out", str(out), "--camera", str(clip / "scene.json"), "--init",
            str(clip / "init.json"), "--background", str(clip / "background.png"), "--no-view", *extra]


def expand(runs: list[list[int]]) -> list[int]:
    return [i for a, b in runs for i in range(a, b + 1)]


def check_counts(out: Path) -> dict:
    """The result folder agrees with itself: rows = tracked frames, received = tracked + skipped + dropped."""
    s = read_summary(out)
    track = read_poses(out)
    frames = track.frame.astype(int).tolist()
    assert frames == expand(s["tracked_frames"]) == sorted(set(frames))
    assert len(frames) == s["frames_tracked"] == s["frames_done"]
    assert s["frames_received"] == s["frames_tracked"] + s["frames_skipped_setup"] + s["frames_dropped"]
    assert s["frames_received"] == s["frames_total"]
    assert max(frames) < s["frames_received"]
    fps = s["fps_video"]
    np.testing.assert_allclose(track.time, track.frame / fps, atol=1e-5)  # a file's clock
    assert np.isfinite(track.q).all() and np.isfinite(track.keypoints).all()
    assert s["complete"] and s["error"] is None
    return s


@pytest.mark.slow
def test_realtime_session_writes_a_consistent_result(clip: Path, tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    """``--realtime`` on a synthetic clip, the detector on: a humim track result folder (report works), the
    frame counts add up, and the tracked frames follow the ground truth."""
    from humim.metrics import evaluate

    out = tmp_path / "res"
    assert main(live_args(clip, out, "--realtime")) == 0
    s = check_counts(out)
    n = load_clip(clip).n_frames
    assert s["frames_received"] == n  # the whole video was delivered
    assert s["live"]["pace"] == "realtime" and s["live"]["ended_by"] == "end of the video"
    assert s["frames_skipped_setup"] >= s["live"]["setup_frames"] - 1  # the set-up's frames (but the first)
    assert s["detections"]["source"] == "given" and "BlazePose" in s["detections"]["detector"]
    assert (out / "setup" / "video.avi").is_file()
    assert load_clip(out / "setup", scene=clip / "scene.json").n_frames == s["live"]["setup_frames"]
    m = evaluate(out, clip)
    assert m.n_frames == s["frames_tracked"]
    # it follows the person: better than standing still at the first pose on the same frames. How many frames
    # drop, and so how well it tracks, depends on the machine's load (3-6 px with every frame, 16 px against
    # 23 px standing still seen with most frames dropped); test_frame_by_frame_is_humim_track checks the poses
    track = read_poses(out)
    still = PoseTrack(track.joint_names, track.keypoint_names, track.frame, track.time,
                      np.repeat(track.q[:1], len(track), 0), np.repeat(track.keypoints[:1], len(track), 0))
    write_poses(tmp_path / "still" / "poses.csv", still)
    baseline = evaluate(tmp_path / "still", clip)
    assert m.mean_2d_error_px < 0.8 * baseline.mean_2d_error_px, (m.mean_2d_error_px, baseline.mean_2d_error_px)
    fb = s["live"]["feedback"]
    assert fb["method"] == "frames" and set(fb["repetitions"]) >= {"right_shoulder_abduction"}
    printed = capsys.readouterr().out
    assert f"tracked {s['frames_tracked']} of {n} frames received" in printed
    assert main(["report", str(out)]) == 0
    assert (out / "report.html").is_file()


@pytest.mark.slow
def test_frame_by_frame_session_tracks_every_frame(clip: Path, tmp_path: Path) -> None:
    """A file without --realtime: every frame tracked (the set-up's too), none dropped; the two repetitions
    of the clip are counted as they happen, as the report counts them afterwards."""
    from humim.report import analyze

    out = tmp_path / "res"
    assert main(live_args(clip, out, "--exercise", "right_shoulder_abduction", "--no-detect")) == 0
    s = check_counts(out)
    n = load_clip(clip).n_frames
    assert s["frames_tracked"] == s["frames_received"] == n
    assert s["frames_dropped"] == s["frames_skipped_setup"] == 0 and s["tracked_frames"] == [[0, n - 1]]
    live_count = s["live"]["feedback"]["repetitions"]["right_shoulder_abduction"]
    report_count = analyze(out).session.angles["right_shoulder_abduction"].count
    assert live_count == report_count == 2
    assert s["live"]["feedback"]["exercise"] == {"angle": "right_shoulder_abduction", "auto": False,
                                                 "target": [0.0, 180.0], "count": 2}


@pytest.mark.slow
def test_frame_by_frame_is_humim_track(clip: Path, tmp_path: Path) -> None:
    """The live pipeline frame by frame (the detector on, run on the frames as they come) gives humim track's
    poses on the same frames: the same set-up, the same detections, the same steps."""
    from humim.pipeline import track_clip

    assert main(live_args(clip, tmp_path / "live", "--max-frames", "30")) == 0
    track_clip(load_clip(clip), tmp_path / "track", max_frames=30, progress=False)
    live, track = read_poses(tmp_path / "live"), read_poses(tmp_path / "track")
    np.testing.assert_array_equal(live.frame, track.frame)
    np.testing.assert_allclose(live.q, track.q, rtol=0, atol=1e-9)
    assert read_summary(tmp_path / "live")["detections"]["frames_with_person"] > 0


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_signal_ends_the_session_with_everything_written(clip: Path, tmp_path: Path, sig: int) -> None:
    """Ctrl-C / SIGTERM mid-session: exit 0, poses.csv and summary.json say what was tracked until then."""
    out = tmp_path / "res"
    args = [sys.executable, "-m", "humim", *live_args(clip, out, "--realtime", "--no-detect")]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            poses = out / "poses.csv"
            if poses.is_file() and len(poses.read_text().splitlines()) > 1 + 5:
                break
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()
        t_sig = time.monotonic()
        proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=30)
        ended_in = time.monotonic() - t_sig
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, stderr
    assert ended_in < 5.0  # after the frame being tracked, not at the end of the video
    s = check_counts(out)
    assert s["live"]["ended_by"] == ("Ctrl-C" if sig == signal.SIGINT else "SIGTERM")
    assert s["frames_received"] < load_clip(clip).n_frames
    assert "ended by" in stdout and "Traceback" not in stderr


def test_bad_source_is_a_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["live", str(tmp_path / "none.mp4"), "--out", str(tmp_path / "res"), "--no-view"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "none.mp4" in err[0] and "camera index" in err[0]
    assert main(["live", "0", "--out", str(tmp_path / "res"), "--target", "a,b", "--no-view"]) == 1
    assert "--target" in capsys.readouterr().err
    if not Path("/dev/video9").exists():
        assert main(["live", "9", "--out", str(tmp_path / "res"), "--no-view"]) == 1
        err = capsys.readouterr().err.strip().splitlines()  # (OpenCV's own log lines are silenced)
        assert err == ["humim live: error: camera 9: cannot be opened (no such camera, or it is in use)"]
