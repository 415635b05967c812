"""Video I/O and the clip folder contract: readers, writers, load_clip and its error messages."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from humim.camera import Camera
from humim.exceptions import ClipError, HumimWarning, InvalidParameter
from humim.io import DEFAULT_HFOV, Clip, Truth, VideoWriter, load_clip, load_truth, open_video, save_truth, write_scene
from humim.skeleton import DEFAULT_URDF

W, H, N = 96, 64, 12
#: MJPG / mp4v are lossy; frames of smooth content come back within this mean abs error [grey levels]
LOSSY_MEAN = 6.0


def _frames(n: int = N, seed: int = 0) -> list[np.ndarray]:
    """Smooth frames (gradients + a moving disc) that survive lossy compression."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W]
    out = []
    base = rng.uniform(60, 200, 3)
    for i in range(n):
        img = np.empty((H, W, 3), np.uint8)
        for c in range(3):
            img[..., c] = np.clip(base[c] + 40 * np.sin(xx / 17.0 + c) + 30 * np.cos(yy / 11.0), 0, 255)
        cv2.circle(img, (10 + 5 * i, H // 2), 8, (20, 240, 30), -1)
        out.append(img)
    return out


def _camera() -> Camera:
    return Camera.look_at([2.2, 0.0, 0.7], [0.0, 0.0, 0.4], width=W, height=H, hfov_deg=60)


def _write_clip(folder: Path, *, video: str = "video.avi", frames: list[np.ndarray] | None = None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    frames = frames if frames is not None else _frames()
    if video == "frames":
        (folder / "frames").mkdir()
        for i, f in enumerate(frames):
            cv2.imwrite(str(folder / "frames" / f"{i:04d}.png"), f)
    else:
        with VideoWriter(folder / video, 15.0, (W, H)) as w:
            for f in frames:
                w.write(f)
    write_scene(folder, _camera(), 15.0)
    return folder


@pytest.mark.parametrize("suffix", [".avi", ".mp4"])
def test_video_round_trip(tmp_path: Path, suffix: str) -> None:
    frames = _frames()
    path = tmp_path / f"v{suffix}"
    with VideoWriter(path, 12.5, (W, H)) as w:
        for f in frames:
            w.write(f)
    with open_video(path) as r:
        assert r.size == (W, H)
        assert len(r) == N
        assert r.fps == pytest.approx(12.5, rel=1e-3)
        got = r.read_all()
    assert got.shape == (N, H, W, 3) and got.dtype == np.uint8
    err = np.abs(got.astype(float) - np.stack(frames)).mean()
    assert err < LOSSY_MEAN, err
    # the moving disc is where it was written (frame order kept)
    for i in (0, N - 1):
        assert got[i, H // 2, 10 + 5 * i, 1] > 180


def test_frame_folder_is_lossless_and_sorted(tmp_path: Path) -> None:
    frames = _frames()
    d = tmp_path / "frames"
    d.mkdir()
    for i in reversed(range(N)):  # creation order must not matter, names do
        cv2.imwrite(str(d / f"img_{i:03d}.png"), frames[i])
    (d / "notes.txt").write_text("ignored")
    r = open_video(d, fps=10.0)
    assert len(r) == N and r.size == (W, H) and r.fps == 10.0
    got = [img for _, img in r]
    np.testing.assert_array_equal(np.stack(got), np.stack(frames))


def test_corrupt_frame_in_folder_names_file_and_index(tmp_path: Path) -> None:
    d = tmp_path / "frames"
    d.mkdir()
    for i, f in enumerate(_frames()):
        cv2.imwrite(str(d / f"{i:03d}.png"), f)
    (d / "005.png").write_bytes(b"not a png at all")
    r = open_video(d)
    seen = []
    with pytest.raises(ClipError, match=r"005\.png: frame 5"):
        for i, _ in r:
            seen.append(i)
    assert seen == [0, 1, 2, 3, 4]


def test_frame_of_other_size_in_folder(tmp_path: Path) -> None:
    d = tmp_path / "frames"
    d.mkdir()
    for i, f in enumerate(_frames(4)):
        cv2.imwrite(str(d / f"{i:03d}.png"), f if i != 2 else cv2.resize(f, (W // 2, H // 2)))
    with pytest.raises(ClipError, match=r"frame 2 has size 48x32, expected 96x64"):
        open_video(d).read_all()


def test_truncated_video_raises_with_frame_index(tmp_path: Path) -> None:
    path = tmp_path / "v.avi"
    with VideoWriter(path, 15.0, (W, H)) as w:
        for f in _frames(20):
            w.write(f)
    data = path.read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(ClipError, match=r"cut\.avi: frame \d+ cannot be decoded .*20 frames"):
        open_video(cut).read_all()


def test_reader_errors(tmp_path: Path) -> None:
    with pytest.raises(ClipError, match="not found"):
        open_video(tmp_path / "missing.mp4")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ClipError, match="no frames"):
        open_video(tmp_path / "empty")
    (tmp_path / "junk.mp4").write_bytes(b"\x00" * 1000)
    with pytest.raises(ClipError, match="cannot open"):
        open_video(tmp_path / "junk.mp4")


def test_writer_errors(tmp_path: Path) -> None:
    with pytest.raises(ClipError, match="unsupported video suffix"):
        VideoWriter(tmp_path / "v.gif", 15, (W, H))
    with pytest.raises(ClipError, match="does not exist"):
        VideoWriter(tmp_path / "no" / "v.mp4", 15, (W, H))
    with pytest.raises(InvalidParameter, match="fps"):
        VideoWriter(tmp_path / "v.mp4", 0, (W, H))
    with (
        VideoWriter(tmp_path / "v.avi", 15, (W, H)) as w,
        pytest.raises(InvalidParameter, match="frame 0 is 32x32"),
    ):
        w.write(np.zeros((32, 32, 3), np.uint8))


def test_load_clip_defaults(tmp_path: Path) -> None:
    folder = _write_clip(tmp_path / "clip", video="frames")
    clip = load_clip(folder)
    assert isinstance(clip, Clip)
    assert clip.video == folder / "frames"
    assert clip.urdf == DEFAULT_URDF
    assert clip.end_effectors == {"head": "head", "left_hand": "left_hand", "right_hand": "right_hand"}
    assert clip.background is None and clip.truth is None and clip.init == {}
    assert clip.fps == 15.0 and clip.n_frames == N
    np.testing.assert_allclose(clip.camera.K, _camera().K)
    sk = clip.skeleton()
    assert sk.nq == 24
    assert clip.frames().fps == 15.0


def test_estimate_background_is_the_median(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    bg = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    frames = []
    for i in range(9):  # a square visits each pixel in fewer than half of the frames
        f = bg.copy()
        f[10:30, 8 * i : 8 * i + 16] = (255, 0, 255)
        frames.append(f)
    folder = _write_clip(tmp_path / "clip", video="frames", frames=frames)
    est = load_clip(folder).estimate_background()
    np.testing.assert_array_equal(est, bg)


def test_load_clip_reads_all_contract_files(tmp_path: Path) -> None:
    folder = _write_clip(tmp_path / "clip")
    bg = _frames(1)[0]
    cv2.imwrite(str(folder / "background.png"), bg)
    (folder / "init.json").write_text(
        json.dumps(
            {
                "joints": {"left_elbow_flexion": 1.0, "neck_rotation": -0.2},
                "end_effectors": {"head": [0.0, 0.0, 0.7]},
            }
        )
    )
    T = 5
    save_truth(
        folder / "truth.npz",
        Truth(["neck_rotation"], np.zeros((T, 1)), ["head", "left_hand"], np.ones((T, 2, 3))),
    )
    clip = load_clip(folder)
    np.testing.assert_array_equal(clip.background, bg)
    assert clip.init["joints"]["left_elbow_flexion"] == 1.0
    np.testing.assert_array_equal(clip.init["end_effectors"]["head"], [0.0, 0.0, 0.7])
    q0 = clip.init_q()
    assert q0[clip.skeleton().joint_index("left_elbow_flexion")] == 1.0
    assert clip.truth.keypoint("left_hand").shape == (T, 3)
    assert clip.truth.joint("neck_rotation").shape == (T,)


def test_locked_joints_take_init_values(tmp_path: Path) -> None:
    folder = _write_clip(tmp_path / "clip")
    scene = json.loads((folder / "scene.json").read_text())
    scene["locked_joints"] = ["lumbar_rotation", "left_wrist_deviation"]
    (folder / "scene.json").write_text(json.dumps(scene))
    (folder / "init.json").write_text(json.dumps({"joints": {"lumbar_rotation": 0.3}}))
    sk = load_clip(folder).skeleton()
    assert sk.nq == 22
    assert sk.locked_joints["lumbar_rotation"] == pytest.approx(0.3)
    assert "lumbar_rotation" not in sk.joint_names


def _edit_scene(folder: Path, **changes: object) -> None:
    scene = json.loads((folder / "scene.json").read_text())
    for k, v in changes.items():
        if v is None:
            scene.pop(k, None)
        else:
            scene[k] = v
    (folder / "scene.json").write_text(json.dumps(scene))


def test_load_clip_errors_name_file_and_field(tmp_path: Path) -> None:
    good = _write_clip(tmp_path / "good")

    def fresh(name: str) -> Path:
        d = tmp_path / name
        shutil.copytree(good, d)
        return d

    with pytest.raises(ClipError, match="clip folder not found"):
        load_clip(tmp_path / "nothing")
    d = fresh("no_scene")
    (d / "scene.json").unlink()
    plain = load_clip(d)  # no scene.json: an uncalibrated camera of the default field of view, to be placed
    assert plain.camera_estimated and plain.scene_path is None and plain.urdf == DEFAULT_URDF
    assert plain.camera.K[0, 0] == pytest.approx(0.5 * plain.camera.width / np.tan(np.radians(DEFAULT_HFOV) / 2))
    with pytest.raises(ClipError, match=r"--hfov: hfov must be in \[1, 170\]"):
        load_clip(d, hfov=300)
    with pytest.raises(ClipError, match="the camera is calibrated"):
        load_clip(good, hfov=50)
    d = fresh("bad_json")
    (d / "scene.json").write_text('{"camera": {"K": [1, 2,}')
    with pytest.raises(ClipError, match=r"scene\.json: invalid JSON at line 1"):
        load_clip(d)
    d = fresh("no_camera_t")
    cam = _camera().to_json()
    del cam["t"]
    _edit_scene(d, camera=cam)
    with pytest.raises(ClipError, match=r"scene\.json: 'camera'.*missing field.*'t'"):
        load_clip(d)
    d = fresh("bad_K")
    cam = _camera().to_json()
    cam["K"] = [[1, 0], [0, 1]]
    _edit_scene(d, camera=cam)
    with pytest.raises(ClipError, match=r"'camera'.*'K'"):
        load_clip(d)
    d = fresh("size")
    cam = _camera().to_json()
    cam["width"] = 640
    _edit_scene(d, camera=cam)
    with pytest.raises(ClipError, match=r"video\.avi: frames are 96x64 but .*scene\.json 'camera' says .*640x64"):
        load_clip(d)
    d = fresh("no_video")
    (d / "video.avi").unlink()
    with pytest.raises(ClipError, match="no video"):
        load_clip(d)
    d = fresh("fps")
    _edit_scene(d, fps=-3)
    with pytest.raises(ClipError, match="'fps'"):
        load_clip(d)
    d = fresh("urdf")
    _edit_scene(d, urdf="missing.urdf")
    with pytest.raises(ClipError, match=r"'urdf' file not found: .*missing\.urdf"):
        load_clip(d)
    d = fresh("ee")
    _edit_scene(d, end_effectors={"head": "no_such_frame"})
    with pytest.raises(ClipError, match=r"scene\.json: unknown frame 'no_such_frame'"):
        load_clip(d)
    d = fresh("init_joint")
    (d / "init.json").write_text(json.dumps({"joints": {"left_elbow_flexionn": 1.0}}))
    with pytest.raises(ClipError, match=r"init\.json: 'joints': unknown joint 'left_elbow_flexionn'.*left_elbow"):
        load_clip(d)
    d = fresh("init_value")
    (d / "init.json").write_text(json.dumps({"joints": {"left_elbow_flexion": "bent"}}))
    with pytest.raises(ClipError, match=r"init\.json: 'joints'\.left_elbow_flexion must be a finite number"):
        load_clip(d)
    d = fresh("init_ee")
    (d / "init.json").write_text(json.dumps({"end_effectors": {"head": [0, 1]}}))
    with pytest.raises(ClipError, match=r"init\.json: 'end_effectors'\.head must be \[x, y, z\]"):
        load_clip(d)
    d = fresh("truth")
    np.savez(d / "truth.npz", q=np.zeros((3, 2)))
    with pytest.raises(ClipError, match=r"truth\.npz: missing array\(s\) \['keypoint_names', 'keypoints'\]"):
        load_truth(d / "truth.npz")
    with pytest.warns(HumimWarning, match=r"truth\.npz: missing array\(s\).*used without its ground truth"):
        assert load_clip(d).truth is None
    d = fresh("truth_shape")
    np.savez(
        d / "truth.npz",
        joint_names=np.array(["a", "b"]),
        q=np.zeros((3, 3)),
        keypoint_names=np.array(["head"]),
        keypoints=np.zeros((3, 1, 3)),
    )
    with pytest.raises(ClipError, match=r"'q' must have shape \(3, 2\)"):
        load_truth(d / "truth.npz")
    d = fresh("background")
    cv2.imwrite(str(d / "background.png"), np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(ClipError, match=r"background\.png: image is 10x10"):
        load_clip(d)


def test_plain_video_with_external_scene_and_init(tmp_path: Path) -> None:
    folder = _write_clip(tmp_path / "clip")
    cv2.imwrite(str(folder / "background.png"), _frames(1)[0])
    ext = tmp_path / "elsewhere"
    ext.mkdir()
    (folder / "scene.json").rename(ext / "cam.json")
    (ext / "start.json").write_text(json.dumps({"joints": {"neck_rotation": 0.25}}))
    alone = load_clip(folder / "video.avi", hfov=70)  # a plain video needs nothing else
    assert alone.camera_estimated and alone.background is None and alone.truth is None
    assert alone.camera.K[0, 0] == pytest.approx(0.5 * alone.camera.width / np.tan(np.radians(35)))
    clip = load_clip(folder / "video.avi", scene=ext / "cam.json", init=ext / "start.json")
    assert clip.video == folder / "video.avi" and clip.n_frames == N
    assert clip.init["joints"] == {"neck_rotation": 0.25}
    assert clip.background is None  # only a clip folder brings background.png / truth.npz
    # a clip folder whose scene.json is given explicitly
    clip2 = load_clip(folder, scene=ext / "cam.json")
    assert clip2.background is not None and clip2.scene_path == ext / "cam.json"
    (ext / "bad.json").write_text(json.dumps({"joints": {"nope": 1.0}}))
    with pytest.raises(ClipError, match=r"bad\.json: 'joints': unknown joint 'nope'"):
        load_clip(folder, scene=ext / "cam.json", init=ext / "bad.json")
    with pytest.raises(ClipError, match="scene file not found"):
        load_clip(folder, scene=ext / "missing.json")
    # a bare folder of frames with an external scene.json
    frames = tmp_path / "frames_only"
    frames.mkdir()
    for i, f in enumerate(_frames(3)):
        cv2.imwrite(str(frames / f"{i}.png"), f)
    assert load_clip(frames, scene=ext / "cam.json").n_frames == 3


def test_truth_of_keypoints_only_and_frame_indices_round_trip(tmp_path: Path) -> None:
    """One truth.npz reader for clips and for `humim eval`: q is optional, `frame` survives a round trip."""
    kp = np.random.default_rng(0).normal(size=(4, 2, 3))
    save_truth(tmp_path / "a.npz", Truth([], np.zeros((4, 0)), ["head", "left_hand"], kp, frame=np.arange(10, 14)))
    t = load_truth(tmp_path / "a.npz")
    assert t.joint_names == [] and t.q.shape == (4, 0)
    np.testing.assert_array_equal(t.frame, np.arange(10, 14))
    np.testing.assert_array_equal(t.keypoints, kp)
    assert t.path == tmp_path / "a.npz"
    save_truth(tmp_path / "b.npz", Truth(["j"], np.zeros((4, 1)), ["head", "left_hand"], kp))
    with np.load(tmp_path / "b.npz") as z:
        assert "frame" not in z.files  # default row = frame
    np.savez(tmp_path / "c.npz", keypoint_names=np.array(["head"]), keypoints=np.zeros((2, 1, 3)),
             frame=np.array([0.5, 1.5]))
    with pytest.raises(ClipError, match=r"c\.npz: 'frame' must be \(2,\) integer frame indices"):
        load_truth(tmp_path / "c.npz")


def test_unpadded_frame_names_are_read_in_natural_order(tmp_path: Path) -> None:
    frames = _frames()
    d = tmp_path / "frames"
    d.mkdir()
    for i, f in enumerate(frames):  # frame_1 ... frame_12: lexicographic order would put frame_10 second
        cv2.imwrite(str(d / f"frame_{i + 1}.png"), f)
    (d / "notes.txt").write_text("ignored")
    got = open_video(d, fps=10.0).read_all()
    np.testing.assert_array_equal(got, np.stack(frames))


def test_16_bit_png_frames_and_background_use_the_full_range(tmp_path: Path) -> None:
    def to16(img: np.ndarray) -> np.ndarray:  # v * 257 + 128 -> v by 255/65535, v + 1 for v >= 128 by >> 8
        return np.minimum(img.astype(np.int64) * 257 + 128, 65535).astype(np.uint16)

    frames = _frames(3)
    folder = _write_clip(tmp_path / "clip", video="frames", frames=frames)
    for i, f in enumerate(frames):
        cv2.imwrite(str(folder / "frames" / f"{i:04d}.png"), to16(f))
    cv2.imwrite(str(folder / "background.png"), to16(cv2.cvtColor(frames[0], cv2.COLOR_BGR2GRAY)))
    clip = load_clip(folder)
    np.testing.assert_array_equal(clip.frames().read_all(), np.stack(frames))
    np.testing.assert_array_equal(clip.background, cv2.cvtColor(cv2.cvtColor(frames[0], cv2.COLOR_BGR2GRAY),
                                                                cv2.COLOR_GRAY2BGR))


def test_nearly_black_first_frame_warns(tmp_path: Path) -> None:
    d = tmp_path / "frames12"
    d.mkdir()
    for i, f in enumerate(_frames(3)):  # 12-bit camera data in 16-bit PNGs: max 4095 of 65535
        cv2.imwrite(str(d / f"{i:03d}.png"), f.astype(np.uint16) * 16)
    with pytest.warns(HumimWarning, match=r"frames12/000\.png: frame 0 is nearly black \(max value 1[56] of 255.*"
                                         r"12-bit data in a 16-bit PNG\?"):
        r = open_video(d)
    assert r.read_all().max() <= 16  # scaled as every 16-bit file, not stretched per frame


def test_unknown_scene_fields_warn_with_a_suggestion(tmp_path: Path) -> None:
    folder = _write_clip(tmp_path / "clip")
    scene = json.loads((folder / "scene.json").read_text())
    scene["end_efectors"] = scene.pop("end_effectors")
    scene["locked_joint"] = ["lumbar_rotation"]
    scene["camera"]["distortion"] = [0.1, 0, 0, 0, 0]
    scene["made_by"] = "another tool"
    (folder / "scene.json").write_text(json.dumps(scene))
    with pytest.warns(HumimWarning) as record:
        clip = load_clip(folder)
    messages = [str(w.message) for w in record]
    sp = folder / "scene.json"
    assert f"{sp}: unknown field 'end_efectors' is ignored; did you mean 'end_effectors'?" in messages
    assert f"{sp}: unknown field 'locked_joint' is ignored; did you mean 'locked_joints'?" in messages
    assert f"{sp}: 'camera': unknown field 'distortion' is ignored; did you mean 'dist'?" in messages
    assert any(m.startswith(f"{sp}: unknown field 'made_by' is ignored; known fields: camera, fps") for m in messages)
    assert clip.locked_joints == [] and clip.camera.dist is None  # not refused, not applied


def test_missing_fps_of_a_frame_folder_says_missing(tmp_path: Path) -> None:
    folder = _write_clip(tmp_path / "clip", video="frames")
    _edit_scene(folder, fps=None)
    with pytest.raises(ClipError, match=r"scene\.json: 'fps' is missing and .*frames does not store a frame rate"):
        load_clip(folder)


def test_require_init_says_init_json_does_not_exist(tmp_path: Path) -> None:
    folder = _write_clip(tmp_path / "clip")
    with pytest.raises(ClipError, match=r"clip/init\.json does not exist: tracking needs the pose at the first frame"):
        load_clip(folder).require_init()
    (folder / "init.json").write_text(json.dumps({"joints": {"neck_rotation": 0.1}}))
    assert load_clip(folder).require_init() == {"joints": {"neck_rotation": 0.1}}


def test_corrupt_truth_npz_cannot_be_read_as_npz(tmp_path: Path) -> None:
    folder = _write_clip(tmp_path / "clip")
    (folder / "truth.npz").write_bytes(b"junk\n")
    with pytest.raises(ClipError, match=r"clip/truth\.npz: cannot be read as a \.npz \(not a NumPy zip archive"):
        load_truth(folder / "truth.npz")
    with pytest.warns(HumimWarning, match=r"cannot be read as a \.npz.*used without its ground truth"):
        assert load_clip(folder).truth is None  # tracking does not need it
    data = (tmp_path / "good.npz")
    save_truth(data, Truth([], np.zeros((2, 0)), ["head"], np.zeros((2, 1, 3))))
    (folder / "truth.npz").write_bytes(data.read_bytes()[:-40])  # truncated
    with pytest.raises(ClipError, match=r"truth\.npz: cannot be read as a \.npz"):
        load_truth(folder / "truth.npz")


@pytest.mark.parametrize("suffix", [".mp4", ".avi"])
def test_odd_sized_frames_are_padded_for_the_codec_not_cropped(tmp_path: Path, suffix: str) -> None:
    """mp4v/MJPG drop an odd last row/column: the writer pads it (an overlay of a 641x479 clip loses nothing)."""
    img = np.zeros((49, 65, 3), np.uint8)
    img[:, -1] = 255  # the last column, which a codec would drop
    img[-1, :] = 255
    path = tmp_path / f"odd{suffix}"
    with VideoWriter(path, 10.0, (65, 49)) as w:
        assert w.coded_size == (66, 50)
        for _ in range(3):
            w.write(img)
    with open_video(path) as r:
        assert r.size == (66, 50)
        frame = next(iter(r))[1]
    assert frame[:, 64:].mean() > 200 and frame[48:, :].mean() > 200 and frame[:40, :40].mean() < 30
