"""Calibration import (humim.calib, ``humim calib``): each reader against its format's documented layout
(fixtures in tests/calib/, README there), against OpenCV's own writer and projection, and the real
Qualisys calibration of Pose2Sim's demo against Pose2Sim's conversion and a triangulation of the person."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest
from helpers import TESTS_DIR, assert_close
from hypothesis import given, settings
from hypothesis import strategies as st

from humim.calib import (
    FIT_TOLERANCE_PX,
    CameraCalibration,
    fit_brown_conrady,
    is_calibration,
    pick_camera,
    read_calibration,
    scene_from_calibration,
    split_camera_arg,
    to_camera,
)
from humim.camera import Camera
from humim.cli import main
from humim.exceptions import ClipError, HumimWarning
from humim.io import load_clip

CALIB = TESTS_DIR / "calib"
QCA = CALIB / "pose2sim_demo.qca.txt"

#: Hand-picked pixels (full resolution) of three points on the person in frame 0 of the demo's cam01.mp4 and
#: cam02.mp4 (1080x1920): the marker on top of the cap, the sternum marker, the navel. Picked on 6x / 2x zooms,
#: so each is good to ~2 px.
DEMO_PICKS = {
    "cap": ((503.0, 334.0), (532.0, 396.0)),
    "sternum": ((463.5, 491.5), (554.0, 534.0)),
    "navel": ((455.0, 685.0), (570.0, 700.0)),
}


def _project_cv2(cam: CameraCalibration, X: np.ndarray) -> np.ndarray:
    """Reference projection of world points (n, 3) by OpenCV with the camera's own lens model."""
    rvec = cv2.Rodrigues(cam.R)[0]
    pts = X.reshape(-1, 1, 3).astype(float)
    if cam.model == "fisheye":
        return cv2.fisheye.projectPoints(pts, rvec, cam.t, cam.K, cam.dist.reshape(4, 1))[0].reshape(-1, 2)
    return cv2.projectPoints(pts, rvec, cam.t, cam.K, cam.dist)[0].reshape(-1, 2)


def _points_in_view(camera: Camera, rng: np.random.Generator, n: int = 200, margin: float = 0.0) -> np.ndarray:
    """World points whose pixels fill the image of ``camera`` (rays through random pixels, 1-5 m deep)."""
    px = rng.uniform([margin, margin], [camera.width - 1 - margin, camera.height - 1 - margin], size=(n, 2))
    origin, d = camera.ray(px)
    depth = rng.uniform(1.0, 5.0, size=(n, 1))
    return origin + d * depth / (d @ camera.R[2])[:, None]


def _video(path: Path, size: tuple[int, int], fps: float = 60.0) -> Path:
    """A two-frame grey MJPG video of ``size`` (width, height)."""
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, size)
    for _ in range(2):
        w.write(np.full((size[1], size[0], 3), 90, np.uint8))
    w.release()
    return path


# ---------------------------------------------------------------------------------------------- Qualisys
def test_qualisys_reads_as_pose2sim_converts_it() -> None:
    """The .qca.txt of the demo against Pose2Sim's own conversion of it (pose2sim_demo.toml)."""
    q = read_calibration(QCA)
    p = read_calibration(CALIB / "pose2sim_demo.toml")
    assert q.kind == "Qualisys .qca.txt" and q.units == "mm"
    assert list(q.cameras) == ["cam01", "cam02"] == list(p.cameras)
    for name in q.cameras:
        a, b = q.cameras[name], p.cameras[name]
        assert a.size == b.size == (1088, 1920)
        assert_close(a.K, b.K, 1e-9, f"{name} K")
        assert_close(a.dist[:4], b.dist, 1e-15, f"{name} dist")  # Pose2Sim writes k1 k2 p1 p2 (k3 = 0 here)
        assert_close(cv2.Rodrigues(a.R)[0].ravel(), cv2.Rodrigues(b.R)[0].ravel(), 1e-8, f"{name} rotation")
        assert_close(a.t, b.t, 1e-9, f"{name} translation [m]")


def test_qualisys_documented_conversion() -> None:
    """Read the attributes of the file ourselves and apply the documented conversion (docs/calibration.md)."""
    import xml.etree.ElementTree as ET

    calib = read_calibration(QCA)
    for el in ET.parse(QCA).getroot().iter("camera"):
        cam = calib.cameras[el.get("serial")]
        it, fov, tr = el.find("intrinsic").attrib, el.find("fov_video").attrib, el.find("transform").attrib
        assert cam.K[0, 0] == float(it["focalLengthU"]) / 64 and cam.K[1, 1] == float(it["focalLengthV"]) / 64
        assert cam.K[0, 2] == float(it["centerPointU"]) / 64 - float(fov["left"])
        assert cam.K[1, 2] == float(it["centerPointV"]) / 64 - float(fov["top"])
        assert_close(cam.dist, [float(it[k]) / 64 for k in ("radialDistortion1", "radialDistortion2",
                                                            "tangentalDistortion1", "tangentalDistortion2",
                                                            "radialDistortion3")], 0.0, "dist / 64")
        M = np.array([[float(tr[f"r{i}{j}"]) for j in "123"] for i in "123"])
        assert_close(cam.R, np.diag([1, -1, -1]) @ M, 1e-15, "R = diag(1, -1, -1) M")
        assert_close(cam.center, [float(tr[k]) / 1000 for k in "xyz"], 1e-12, "centre [m]")


def _triangulate(cams: list[Camera], pixels: list[tuple[float, float]]) -> np.ndarray:
    """Linear (DLT) triangulation on undistorted normalised coordinates."""
    rows = []
    for cam, px in zip(cams, pixels, strict=True):
        x, y = cam.undistort_pixels(np.array(px))[0]
        P = np.c_[cam.R, cam.t]
        rows += [x * P[2] - P[0], y * P[2] - P[1]]
    X = np.linalg.svd(np.array(rows))[2][-1]
    return X[:3] / X[3]


def test_qualisys_demo_triangulates_the_person() -> None:
    """Both cameras fitted to the 1080x1920 videos: hand-picked points on the person triangulate with a few px
    of residual, at heights of a standing person in a z-up world (the cameras agree on the geometry)."""
    calib = read_calibration(QCA)
    with pytest.warns(HumimWarning, match="calibrated at 1088x1920 px but the video is 1080x1920"):
        cams = [to_camera(calib.cameras[n], QCA, (1080, 1920)) for n in ("cam01", "cam02")]
    heights = {}
    for name, picks in DEMO_PICKS.items():
        X = _triangulate(cams, list(picks))
        residual = [float(np.linalg.norm(c.project(X) - px)) for c, px in zip(cams, picks, strict=True)]
        assert max(residual) < 4.0, f"{name}: reprojection residuals {residual} px"
        assert all(c.depth(X) > 1.0 for c in cams)
        heights[name] = X
    z = {k: float(v[2]) for k, v in heights.items()}
    assert 1.6 < z["cap"] < 1.9 and 1.3 < z["sternum"] < 1.5 and 0.9 < z["navel"] < 1.15, z
    spread = np.ptp(np.array([v[:2] for v in heights.values()]), axis=0)
    assert np.all(spread < 0.15), f"the three points are not above one another: {spread} m"
    # the check can fail: the rotation read by columns (the Qualisys camera -> world convention) does not triangulate
    bad = [Camera(c.K, np.diag([1, -1, -1]) @ (np.diag([1, -1, -1]) @ c.R).T,
                  -np.diag([1, -1, -1]) @ (np.diag([1, -1, -1]) @ c.R).T @ c.center, c.width, c.height, c.dist)
           for c in cams]
    X = _triangulate(bad, list(DEMO_PICKS["sternum"]))
    assert max(float(np.linalg.norm(c.project(X) - px)) for c, px in zip(bad, DEMO_PICKS["sternum"],
                                                                         strict=True)) > 20.0


def test_load_clip_takes_a_qca_for_a_plain_video(tmp_path: Path) -> None:
    """``load_clip(video, scene=FILE)`` (``humim track VIDEO --camera FILE``): the camera named like the video,
    fitted to its frame size, fps from the video; ``FILE:NAME`` picks another."""
    frames = tmp_path / "cam02"
    frames.mkdir()
    for i in range(2):
        cv2.imwrite(str(frames / f"{i:03d}.png"), np.full((1920, 1080, 3), 90, np.uint8))
    video = _video(tmp_path / "cam02.avi", (1080, 1920))
    with pytest.warns(HumimWarning, match="cam02' was calibrated at 1088x1920"):
        clip = load_clip(video, scene=QCA, validate=False)
    ref = read_calibration(QCA).cameras["cam02"]
    assert (clip.camera.width, clip.camera.height) == (1080, 1920) and clip.fps == 60.0
    assert_close(clip.camera.K, ref.K, 0.0, "K kept (crop)")
    assert_close(clip.camera.center, ref.center, 1e-12, "centre")
    with pytest.warns(HumimWarning):
        other = load_clip(video, scene=f"{QCA}:cam01", validate=False)
    assert_close(other.camera.center, read_calibration(QCA).cameras["cam01"].center, 1e-12, "cam01")
    # a folder of frames named otherwise: two cameras, none named like it -> the error lists them
    with pytest.raises(ClipError, match=r"holds 2 cameras \(cam01, cam02\): pick one, e.g. --camera .*:cam01"):
        load_clip(frames.rename(tmp_path / "side"), scene=QCA, validate=False)
    with pytest.raises(ClipError, match="no camera 'cam9'; cameras: cam01, cam02"):
        load_clip(video, scene=f"{QCA}:cam9", validate=False)


# -------------------------------------------------------------------------------------------------- TOML
def test_toml_the_physiotherapists_file_is_read_not_parsed_as_json(tmp_path: Path) -> None:
    """The reported bug: a Pose2Sim Calib.toml given as the camera answered 'invalid JSON at line 1 column 2'."""
    video = _video(tmp_path / "cam01.avi", (1088, 1920))
    with warnings.catch_warnings():
        warnings.simplefilter("error", HumimWarning)  # the calibrated size: nothing to doubt
        clip = load_clip(video, scene=CALIB / "pose2sim_demo.toml", validate=False)
    assert clip.camera.width == 1088 and clip.fps == 60.0
    assert_close(clip.camera.center, read_calibration(QCA).cameras["cam01"].center, 1e-7, "cam01 centre")


def test_anipose_toml_units_and_fisheye() -> None:
    path = CALIB / "anipose_calibration.toml"
    with pytest.warns(HumimWarning) as rec:
        read_calibration(path)
    assert [str(w.message).split(": ", 1)[1] for w in rec] == [
        f"camera {n!r} is {d} m from the world origin: are its translations in millimetres? (read as m; "
        "`humim calib import --units mm` converts)" for n, d in (("A", 3354), ("B", 3231))]
    with warnings.catch_warnings():
        warnings.simplefilter("error", HumimWarning)
        calib = read_calibration(path, units="mm")
    a, b = calib.cameras["A"], calib.cameras["B"]
    assert_close(a.center, [3.0, 0.0, 1.5], 1e-9, "A centre")
    assert_close(b.center, [0.0, 3.0, 1.2], 1e-9, "B centre")
    assert a.model == "opencv" and b.model == "fisheye" and a.key == "cam_0"
    # both look at (0, 0, 1): it projects to the principal point
    for cam in (a, b):
        assert_close(_project_cv2(cam, np.array([[0.0, 0.0, 1.0]]))[0], cam.K[:2, 2], 1e-6, cam.name)


_K_TOML = "matrix = [[1000, 0, 320], [0, 1000, 240], [0, 0, 1]]\n"


@pytest.mark.parametrize(("text", "message"), [
    ('[cam_1]\nname = "c1"\n' + _K_TOML + "distortions = [0.1, 0.0, 0.0]\nrotation = [0, 0, 0]\n"
     "translation = [0, 0, 1]\n",
     r"calib.toml: \[cam_1\] \(camera 'c1'\): 'distortions' has 3 coefficients"),
    ("[cam_1]\nsize = [640, 480]\n", r"\[cam_1\]: missing 'matrix'"),
    ("[cam_1]\n" + _K_TOML + "rotation = [0, 0, 0]\n", "'rotation' without 'translation'"),
    ("[cam_1]\nmatrix = [[1000, 0, 320], [0, 1000, 240]]\n", r"'matrix' must have shape \(3, 3\), got \(2, 3\)"),
    ("[cam_1]\n" + _K_TOML + "size = [640, 0]\n", r"'size' must be \[width, height\] in whole pixels"),
    ("[cam_1]\n" + _K_TOML + 'fisheye = "yes"\n', "'fisheye' must be true or false"),
    ('[cam_1]\nname = "x"\n', r"no camera table in this TOML .* tables found: \[cam_1\]"),
    ("[cam_1\nname = 1\n", r"calib.toml: invalid TOML: .*line 1"),
])
def test_toml_errors_name_file_section_and_field(tmp_path: Path, text: str, message: str) -> None:
    p = tmp_path / "calib.toml"
    p.write_text(text)
    with pytest.raises(ClipError, match=message):
        read_calibration(p)


@settings(max_examples=25, deadline=None)
@given(rvec=st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
       tvec=st.lists(st.floats(-2.0, 2.0), min_size=2, max_size=2),
       f=st.floats(800.0, 2000.0), k1=st.floats(-0.3, 0.3, allow_subnormal=False),
       p=st.floats(-1e-3, 1e-3, allow_subnormal=False))
def test_toml_round_trip_projects_as_opencv(tmp_path_factory: pytest.TempPathFactory, rvec: list[float],
                                            tvec: list[float], f: float, k1: float, p: float) -> None:
    """Any camera written in the Pose2Sim layout projects through humim as cv2.projectPoints does (lenses whose
    distortion does not fold inside the 1280x720 image: f >= 800 px keeps r^2 <= 0.84 there)."""
    t = [tvec[0], tvec[1], 4.0]
    K = [[f, 0.0, 640.0], [0.0, f, 360.0], [0.0, 0.0, 1.0]]
    dist = [k1, 0.2 * k1 * k1, p, -p]
    path = tmp_path_factory.mktemp("toml") / "Calib.toml"
    path.write_text(f'[cam_1]\nname = "c"\nsize = [1280.0, 720.0]\nmatrix = {K}\ndistortions = {dist}\n'
                    f"rotation = {rvec}\ntranslation = {t}\nfisheye = false\n\n[metadata]\nadjusted = false\n")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", HumimWarning)  # random poses may see the world sideways
        cal = read_calibration(path).cameras["c"]
        cam = to_camera(cal, path)
    rng = np.random.default_rng(0)
    X = _points_in_view(cam, rng, n=50, margin=200)
    ref = cv2.projectPoints(X, np.array(rvec), np.array(t), np.array(K), np.array(dist))[0].reshape(-1, 2)
    assert_close(cam.project(X), ref, 1e-6, "pixels")


# ------------------------------------------------------------------------------------------------ OpenCV
def test_opencv_calibration_sample_yaml() -> None:
    """OpenCV's calibration sample output: intrinsics, no world pose (the per-view board poses are not one)."""
    path = CALIB / "opencv_calibration.yml"
    calib = read_calibration(path)
    cam = calib.cameras["opencv_calibration"]
    assert calib.kind == "OpenCV FileStorage YAML" and cam.size == (1280, 720) and not cam.posed
    assert cam.K[0, 0] == pytest.approx(912.12345678901234) and cam.K[1, 2] == pytest.approx(359.87654321098765)
    assert_close(cam.dist, [-0.24512345678901234, 0.087654321098765432, 1.2345678901234567e-03,
                            -6.5432109876543210e-04, -1.2345678901234567e-02], 1e-17, "dist")
    assert any("extrinsic_parameters" in n for n in cam.notes)
    with pytest.raises(ClipError, match=r"camera 'opencv_calibration' has no pose \(rvec/tvec"):
        to_camera(cam, path)


def test_opencv_tutorial_xml_with_pose_and_rational_model() -> None:
    path = CALIB / "out_camera_data.xml"
    cam = read_calibration(path).cameras["out_camera_data"]
    assert cam.dist.size == 8 and cam.posed and cam.size == (1280, 720)
    assert_close(cam.center, [3.0, 0.0, 1.5], 1e-9, "centre")
    camera = to_camera(cam, path)  # k4 = 0.01 of the rational model: fitted well below the silent threshold
    X = _points_in_view(camera, np.random.default_rng(1))
    err = np.linalg.norm(camera.project(X) - _project_cv2(cam, X), axis=1)
    assert err.max() < 0.05, err.max()


def test_ros_camera_info_yaml() -> None:
    cam = read_calibration(CALIB / "ros_camera_info.yaml").cameras["narrow_stereo"]
    assert cam.size == (640, 480) and not cam.posed and cam.model == "opencv"
    assert_close(cam.K, [[612.3, 0, 318.9], [0, 611.8, 241.2], [0, 0, 1]], 0.0, "K")
    assert_close(cam.dist, [0.081, -0.172, 0.0011, -0.0007, 0.0], 0.0, "dist")


def test_easymocap_intri_and_extri_are_read_together() -> None:
    for name in ("intri.yml", "extri.yml"):
        calib = read_calibration(CALIB / "easymocap" / name)
        assert list(calib.cameras) == ["01", "02"]
        c1, c2 = calib.cameras["01"], calib.cameras["02"]
        assert_close(c1.center, [2.5, -1.0, 1.4], 1e-9, "01")
        assert_close(c2.center, [2.0, 2.0, 2.0], 1e-9, "02")
        assert c1.K[0, 0] == 914.0 and c2.K[0, 0] == 920.0 and c1.size is None
    with pytest.raises(ClipError, match="camera '01': the file gives no image size: pass the video's"):
        to_camera(c1, "intri.yml")
    assert to_camera(c1, "intri.yml", (1280, 720)).width == 1280


@pytest.mark.parametrize("ext", [".yml", ".xml", ".json"])
def test_filestorage_written_by_opencv_round_trips(tmp_path: Path, ext: str) -> None:
    """A camera written by cv2.FileStorage (the reference writer of the format) projects as cv2 projects it."""
    K = np.array([[800.0, 0.0, 330.0], [0.0, 790.0, 250.0], [0.0, 0.0, 1.0]])
    dist = np.array([[-0.2], [0.05], [0.001], [-0.002], [0.01]])
    rvec, tvec = np.array([[0.3], [-0.2], [0.1]]), np.array([[0.1], [-0.05], [3.0]])
    path = tmp_path / f"cam{ext}"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", dist)
    fs.write("rvec", rvec)
    fs.write("tvec", tvec)
    fs.release()
    assert is_calibration(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", HumimWarning)  # this camera's world is not z up
        cam = to_camera(read_calibration(path).cameras["cam"], path)
    X = _points_in_view(cam, np.random.default_rng(2), n=50)
    ref = cv2.projectPoints(X, rvec, tvec, K, dist)[0].reshape(-1, 2)
    assert_close(cam.project(X), ref, 1e-6, "pixels")


def test_opencv_units_and_layout_errors(tmp_path: Path) -> None:
    def write(text: str, name: str = "c.yml") -> Path:
        p = tmp_path / name
        p.write_text(text)
        return p

    head = "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n"
    K = ("K: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
         "   data: [ 500., 0., 320., 0., 500., 240., 0., 0., 1. ]\n")
    rt = "rvec: [ 1.5707963, 0., 0. ]\ntvec: [ 0., 1000., 3000. ]\n"  # a level camera 3 m away looking along +y
    with warnings.catch_warnings():
        warnings.simplefilter("error", HumimWarning)
        mm = read_calibration(write(head + K + rt), units="mm").cameras["c"]
    assert_close(mm.center, [0.0, -3.0, 1.0], 1e-6, "centre [m] from mm")
    with pytest.raises(ClipError, match=r"'K' says rows x cols = 3x3 but its data holds 2 numbers"):
        read_calibration(write(head + "K: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1., 2. ]\n"))
    with pytest.raises(ClipError, match=r"c.yml: no camera matrix: expected one of camera_matrix, .* \(fields found: "
                                        r"image_width, image_height\)"):
        read_calibration(write(head))
    with pytest.raises(ClipError, match="'rvec' without a translation"):
        read_calibration(write(head + K + "rvec: [ 0., 0., 0. ]\n"))
    with pytest.raises(ClipError, match="'D' has 6 coefficients; OpenCV's model takes 4, 5, 8, 12, 14"):
        read_calibration(write(head + K + "D: [ 0., 0., 0., 0., 0., 0. ]\n"))
    with pytest.raises(ClipError, match="'distortion_model' 'weird' is not a lens model"):
        read_calibration(write(head + K + "distortion_model: weird\n"))
    with pytest.raises(ClipError, match=r"c.yml: OpenCV FileStorage cannot parse it: line 3: Incorrect indentation"):
        read_calibration(write("%YAML:1.0\nimage_width: 640\n  K: [1,2\n"))
    with pytest.raises(ClipError, match=r"'image_width/image_height' must be \[width, height\] in whole pixels"):
        read_calibration(write("%YAML:1.0\nimage_width: 640.5\nimage_height: 480\n" + K))
    with pytest.raises(ClipError, match=r"camera 'c': camera field 'K' must have bottom row \[0, 0, 1\]"):
        to_camera(read_calibration(write(head + "K: [ 500., 0., 320., 0., 500., 240., 1., 0., 1. ]\n" + rt),
                                   units="mm").cameras["c"], "c.yml")


def test_unknown_files_get_one_line_listing_the_formats(tmp_path: Path) -> None:
    p = tmp_path / "notes.txt"
    p.write_text("hello world\n")
    with pytest.raises(ClipError, match=r"notes.txt: not a calibration file humim reads \(supported: humim "
                                        r"scene.json; OpenCV FileStorage .*Qualisys .qca.txt\)") as e:
        read_calibration(p)
    assert "\n" not in str(e.value)
    p.write_text("<?xml version='1.0'?>\n<project><a/></project>\n")
    with pytest.raises(ClipError, match=r"XML root <project> is not a calibration humim reads \(supported:"):
        read_calibration(p)
    p.write_text("<calibration><cameras><camera serial='c1'><fov_video left='0' top='0' right='9' bottom='9'/>"
                 "<intrinsic focalLengthU='640'/></camera></cameras></calibration>")
    with pytest.raises(ClipError, match="camera 'c1': <intrinsic> has no attribute 'focalLengthV'"):
        read_calibration(p)
    with pytest.raises(ClipError, match="cannot read"):
        read_calibration(tmp_path / "missing.toml")


# --------------------------------------------------------------------------------------- lens models
def test_fisheye_fit_matches_opencv_within_its_reported_error() -> None:
    """A mild fisheye (70 deg) fitted by [k1, k2, p1, p2, k3]: humim's projection agrees with cv2.fisheye
    everywhere in the image within the error the fit reports, which is under the tolerance."""
    cam = read_calibration(CALIB / "anipose_calibration.toml", units="mm").cameras["B"]
    coef, err = cam.opencv_distortion(cam.size)
    assert 0.05 < err < FIT_TOLERANCE_PX  # not exact (equidistant, not perspective), but close
    with pytest.warns(HumimWarning, match=r"fisheye \(k1..k4\) lens model approximated by .*\(off by at most"):
        camera = to_camera(cam, "anipose_calibration.toml")
    X = _points_in_view(camera, np.random.default_rng(3), n=300)
    diff = np.linalg.norm(camera.project(X) - _project_cv2(cam, X), axis=1)
    assert diff.max() <= err + 0.02, (diff.max(), err)


def test_wide_fisheye_and_strong_rational_lenses_are_refused() -> None:
    K = np.array([[300.0, 0.0, 639.5], [0.0, 300.0, 359.5], [0.0, 0.0, 1.0]])  # 130 deg across
    wide = CameraCalibration("wide", K, np.array([0.05, 0.01, 0.0, 0.0]), "fisheye", np.eye(3), np.array([0, 0, 1.0]),
                             (1280, 720))
    with pytest.raises(ClipError, match=r"camera 'wide': its fisheye \(k1..k4\) lens model is not representable .* "
                                        r"off by \d+\.\d px"):
        to_camera(wide, "f.toml")
    K2 = np.array([[700.0, 0.0, 639.5], [0.0, 700.0, 359.5], [0.0, 0.0, 1.0]])
    rational = CameraCalibration("r", K2, np.array([0.5, 0.0, 0, 0, 0, 0.9, 0.6, 0.4]), "opencv", np.eye(3),
                                 np.array([0, 0, 1.0]), (1280, 720))
    coef, err = fit_brown_conrady(rational.K, rational.dist, "opencv", (1280, 720))
    assert err > FIT_TOLERANCE_PX
    with pytest.raises(ClipError, match="8-coefficient OpenCV lens model is not representable"):
        to_camera(rational, "r.yml")


def test_exact_models_are_passed_through() -> None:
    K = np.array([[700.0, 0.0, 320.0], [0.0, 700.0, 240.0], [0.0, 0.0, 1.0]])
    for d, want in (([0.1, -0.2, 0.001, 0.002], [0.1, -0.2, 0.001, 0.002, 0.0]),
                    ([0.1, -0.2, 0.001, 0.002, 0.03] + [0.0] * 9, [0.1, -0.2, 0.001, 0.002, 0.03])):
        cam = CameraCalibration("c", K, np.array(d), "opencv")
        coef, err = cam.opencv_distortion((640, 480))
        assert err == 0.0
        assert_close(coef, want, 0.0, f"{len(d)} coefficients")


# ----------------------------------------------------------------------------------- sizes and picking
def test_fit_to_size_crops_scales_or_refuses() -> None:
    cam = read_calibration(CALIB / "pose2sim_demo.toml").cameras["cam01"]
    with pytest.warns(HumimWarning, match="intrinsics scaled by 0.5"):
        half = to_camera(cam, "x", (544, 960))
    full = to_camera(cam, "x")
    X = _points_in_view(full, np.random.default_rng(4), n=30)
    # a pixel centre u of the full image is at (u + 0.5) / 2 - 0.5 in the half-size one
    assert_close(half.project(X), (full.project(X) + 0.5) / 2 - 0.5, 1e-9, "half-size pixels")
    with pytest.raises(ClipError, match=r"calibrated at 1088x1920 px but the video is 1920x1080 \(another aspect"):
        to_camera(cam, "x", (1920, 1080))


def test_pick_camera_by_name_or_video_name() -> None:
    names = ["cam1", "cam10", "Side"]
    assert pick_camera(names, "side", "f") == "Side"
    assert pick_camera(names, None, "f", video="/data/cam10.mp4") == "cam10"
    assert pick_camera(names, None, "f", video="trial_cam1_take2.mp4") == "cam1"
    with pytest.raises(ClipError, match=r"f holds 3 cameras \(cam1, cam10, Side\)"):
        pick_camera(names, None, "f", video="front.mp4")
    assert pick_camera(["only"], None, "f", video="front.mp4") == "only"


def test_split_camera_arg(tmp_path: Path) -> None:
    p = tmp_path / "calib.toml"
    p.write_text("")
    assert split_camera_arg(f"{p}:cam01") == (p, "cam01")
    assert split_camera_arg(p) == (p, None)
    odd = tmp_path / "a:b.toml"
    odd.write_text("")
    assert split_camera_arg(odd) == (odd, None)


def test_scene_json_with_cameras_picks_one(tmp_path: Path) -> None:
    calib = read_calibration(QCA)
    with pytest.warns(HumimWarning):
        scene = scene_from_calibration(calib, size=(1080, 1920))
    assert set(scene) == {"cameras"} and list(scene["cameras"]) == ["cam01", "cam02"]
    (tmp_path / "scene.json").write_text(json.dumps({**scene, "fps": 30}))
    frames = tmp_path / "frames" / "cam02"
    frames.mkdir(parents=True)
    for i in range(2):
        cv2.imwrite(str(frames / f"{i}.png"), np.zeros((1920, 1080, 3), np.uint8) + 60)
    clip = load_clip(frames, scene=tmp_path / "scene.json", validate=False)
    assert_close(clip.camera.center, calib.cameras["cam02"].center, 1e-12, "picked by the folder's name")
    assert clip.fps == 30
    clip = load_clip(frames, scene=f"{tmp_path / 'scene.json'}:cam01", validate=False)
    assert_close(clip.camera.center, calib.cameras["cam01"].center, 1e-12, "picked by name")


# --------------------------------------------------------------------------------------------------- CLI
def test_cli_import_and_show(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "scene.json"
    assert main(["calib", "import", str(QCA), "--camera", "cam01", "--width", "1080", "--height", "1920",
                 "--out", str(out)]) == 0
    scene = json.loads(out.read_text())
    assert set(scene) == {"camera"} and scene["camera"]["width"] == 1080
    assert_close(Camera.from_json(scene["camera"]).center, read_calibration(QCA).cameras["cam01"].center, 1e-12, "c")
    assert "camera cam01 from" in capsys.readouterr().out
    assert main(["calib", "import", str(CALIB / "anipose_calibration.toml"), "--units", "mm", "--out",
                 str(tmp_path)]) == 0
    assert list(json.loads(out.read_text())["cameras"]) == ["A", "B"]
    capsys.readouterr()
    assert main(["calib", "import", str(QCA), "--camera", "cam3", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no camera 'cam3'; cameras: cam01, cam02" in err
    assert main(["calib", "show", str(QCA)]) == 0
    shown = capsys.readouterr().out
    for text in ("Qualisys .qca.txt, 2 cameras", "size 1088x1920 px, field of view 35.9 x 59.5 deg",
                 "focal fx 1681.24, fy 1681.08 px", "centre in world (1.460, -1.909, 1.897) m", "(exact)"):
        assert text in shown, text
    assert main(["calib", "show", str(CALIB / "easymocap" / "intri.yml"), "--width", "1280"]) == 1
    assert "--width and --height go together" in capsys.readouterr().err
