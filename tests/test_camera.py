"""Camera: closed-form projections, ray round trips and agreement with cv2.projectPoints."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from humim.camera import Camera
from humim.exceptions import ClipError, InvalidParameter

#: float64 algebra on metre / pixel scale numbers
EXACT_PX = 1e-9
#: cv2.undistortPoints is iterative (50 iterations, eps 1e-12): round trips agree to well below 1e-6 px
ITERATIVE_PX = 1e-6
#: cv2.projectPoints computes in float64 like Camera.project
CV2_PX = 1e-8

DIST = np.array([-0.28, 0.09, 0.0012, -0.0008, -0.012])  # a real webcam's barrel distortion


def _camera(dist: np.ndarray | None = None) -> Camera:
    return Camera.look_at([2.0, 0.3, 0.6], [0.0, 0.0, 0.35], width=640, height=480, hfov_deg=62.0, dist=dist)


def _points_in_view(cam: Camera, rng: np.random.Generator, n: int = 200) -> np.ndarray:
    """World points whose undistorted projection is inside the image, 1-4 m deep."""
    u = rng.uniform(20, cam.width - 20, n)
    v = rng.uniform(20, cam.height - 20, n)
    z = rng.uniform(1.0, 4.0, n)
    Kinv = np.linalg.inv(cam.K)
    xy1 = np.c_[u, v, np.ones(n)] @ Kinv.T
    p_cam = xy1 * z[:, None]
    return (p_cam - cam.t) @ cam.R  # R^T (p - t)


def test_known_point_projects_to_expected_pixel() -> None:
    # camera 2 m in front of the origin on +x, looking back along -x, z up, 90 deg hfov: f = w / 2
    cam = Camera.look_at([2.0, 0.0, 0.0], [0.0, 0.0, 0.0], width=640, height=480, hfov_deg=90.0)
    assert cam.K[0, 0] == pytest.approx(320.0, abs=EXACT_PX)
    np.testing.assert_allclose(cam.project(np.zeros(3)), [319.5, 239.5], atol=EXACT_PX)
    # image right is world +y for a camera facing -x (the person's left appears on the right)
    np.testing.assert_allclose(cam.project([0.0, 0.5, 0.0]), [319.5 + 320 * 0.5 / 2.0, 239.5], atol=EXACT_PX)
    # world up is image up (v decreases)
    np.testing.assert_allclose(cam.project([0.0, 0.0, 0.4]), [319.5, 239.5 - 320 * 0.4 / 2.0], atol=EXACT_PX)
    assert cam.depth(np.zeros(3)) == pytest.approx(2.0, abs=EXACT_PX)
    np.testing.assert_allclose(cam.center, [2.0, 0.0, 0.0], atol=EXACT_PX)
    np.testing.assert_allclose(cam.axis, [-1.0, 0.0, 0.0], atol=EXACT_PX)


@pytest.mark.parametrize("dist", [None, DIST], ids=["pinhole", "distorted"])
def test_project_ray_round_trip(dist: np.ndarray | None) -> None:
    cam = _camera(dist)
    rng = np.random.default_rng(1)
    px = np.c_[rng.uniform(0, cam.width - 1, 300), rng.uniform(0, cam.height - 1, 300)]
    origin, dirs = cam.ray(px)
    np.testing.assert_allclose(origin, cam.center, atol=EXACT_PX)
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0, atol=1e-12)
    pts = origin + dirs * rng.uniform(0.5, 5.0, (300, 1))
    tol = EXACT_PX * 1e3 if dist is None else ITERATIVE_PX
    np.testing.assert_allclose(cam.project(pts), px, atol=tol)


@pytest.mark.parametrize("dist", [None, DIST], ids=["pinhole", "distorted"])
def test_agrees_with_cv2_project_points(dist: np.ndarray | None) -> None:
    cam = _camera(dist)
    pts = _points_in_view(cam, np.random.default_rng(2))
    rvec, _ = cv2.Rodrigues(cam.R)
    ref, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), rvec, cam.t, cam.K, np.zeros(5) if dist is None else dist)
    np.testing.assert_allclose(cam.project(pts), ref.reshape(-1, 2), atol=CV2_PX)
    if dist is not None:  # distortion really moves points (the test would notice it being ignored)
        assert np.abs(_camera(None).project(pts) - cam.project(pts)).max() > 5.0


def test_scaled_keeps_pixel_centre_convention() -> None:
    cam = _camera(DIST)
    half = cam.scaled(0.5)
    assert (half.width, half.height) == (320, 240)
    pts = _points_in_view(cam, np.random.default_rng(3), 50)
    np.testing.assert_allclose(half.project(pts), 0.5 * (cam.project(pts) + 0.5) - 0.5, atol=EXACT_PX * 1e3)


def test_json_round_trip_and_errors() -> None:
    cam = _camera(DIST)
    back = Camera.from_json(cam.to_json())
    for a in ("K", "R", "t", "dist"):
        np.testing.assert_array_equal(getattr(back, a), getattr(cam, a))
    assert (back.width, back.height) == (cam.width, cam.height)
    bad = cam.to_json()
    del bad["R"]
    with pytest.raises(ClipError, match="R"):
        Camera.from_json(bad)
    rot = cam.to_json()
    rot["R"] = (2 * np.eye(3)).tolist()
    with pytest.raises(ClipError, match="rotation"):
        Camera.from_json(rot)
    with pytest.raises(InvalidParameter):
        Camera.look_at([0, 0, 1], [0, 0, 0], width=64, height=48)  # looking along 'up'


def test_look_at_puts_target_at_principal_point() -> None:
    cam = Camera.look_at([1.7, -0.4, 0.9], [0.1, 0.2, 0.3], width=320, height=240, hfov_deg=55)
    np.testing.assert_allclose(cam.project([0.1, 0.2, 0.3]), [159.5, 119.5], atol=1e-9)
    assert cam.K[0, 0] == pytest.approx(160 / math.tan(math.radians(27.5)), rel=1e-12)


def _edited(**changes: object) -> dict:
    data = _camera().to_json()
    data.update(changes)
    return data


def test_R_printed_with_few_decimals_is_reorthonormalised_and_far_or_mirrored_R_refused() -> None:
    R = _camera().R
    for decimals in (3, 4, 5):  # calibration output printed with a few decimals
        cam = Camera.from_json(_edited(R=np.round(R, decimals).tolist()))
        np.testing.assert_allclose(cam.R.T @ cam.R, np.eye(3), atol=1e-12)
        assert np.linalg.det(cam.R) == pytest.approx(1.0, abs=1e-12)
        assert np.abs(cam.R - R).max() < 10 ** -decimals
    with pytest.raises(ClipError, match=r"'R' is not a rotation matrix: deviates .* by 0\.0\d+ \(at most 0\.0025"):
        Camera.from_json(_edited(R=np.round(R, 2).tolist()))
    with pytest.raises(ClipError, match=r"'R' is mirrored \(det R = -1\)"):
        Camera.from_json(_edited(R=(np.diag([1.0, 1.0, -1.0]) @ R).tolist()))
    with pytest.raises(ClipError, match=r"'R' is mirrored"):  # near-mirror within the tolerance: still refused
        Camera.from_json(_edited(R=np.round(np.diag([-1.0, 1.0, 1.0]) @ R, 4).tolist()))


def test_K_layout_is_checked() -> None:
    K = _camera().K
    with pytest.raises(ClipError, match=r"'K' must have bottom row \[0, 0, 1\], got \[319\.5, 239\.5, 1\.0\]; "
                                        r"it looks transposed \(MATLAB IntrinsicMatrix"):
        Camera.from_json(_edited(K=K.T.tolist()))
    bottom = K.copy()
    bottom[2] = [0.0, 0.0, 2.0]
    with pytest.raises(ClipError, match=r"'K' must have bottom row \[0, 0, 1\], got \[0\.0, 0\.0, 2\.0\]$"):
        Camera.from_json(_edited(K=bottom.tolist()))
    lower = K.copy()
    lower[1, 0] = 3.0
    with pytest.raises(ClipError, match=r"'K' must have K\[1\]\[0\] = 0 .*got 3\.0"):
        Camera.from_json(_edited(K=lower.tolist()))
    neg = K.copy()
    neg[1, 1] = -neg[1, 1]
    with pytest.raises(ClipError, match="positive focal lengths"):
        Camera.from_json(_edited(K=neg.tolist()))
    skew = K.copy()
    skew[0, 1] = 0.8
    assert Camera.from_json(_edited(K=skew.tolist())).K[0, 1] == 0.8


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("dist", [0.1, "x", 0, 0, 0], r"'dist' must hold numbers, element \[1\] is 'x'"),
        ("dist", "-0.2,0.1,0,0,0", r"'dist' must hold numbers, got '-0\.2,0\.1,0,0,0'"),
        ("dist", {"k1": -0.2}, r"'dist' must hold numbers, got \{'k1': -0\.2\}"),
        ("dist", [0.1, None, 0, 0, 0], r"'dist' must hold numbers, element \[1\] is None"),
        ("dist", [0.1, 0.2, 0.0], r"'dist' must be \[k1, k2, p1, p2\(, k3\)\]"),
        ("K", [[554, 0, 319.5], [0, 554, "239.5"], [0, 0, 1]], r"'K' must hold numbers, element \[1\]\[2\] is '239"),
        ("K", [[554, 0, 319.5], [0, 554, 239.5], [0, 0]], r"'K' must have shape \(3, 3\), got ragged"),
        ("R", None, r"'R' must hold numbers, got None"),
        ("R", "identity", r"'R' must hold numbers, got 'identity'"),
        ("t", {"x": 1, "y": 0, "z": 2}, r"'t' must hold numbers, got \{'x'"),
        ("t", [0, True, 2], r"'t' must hold numbers, element \[1\] is True"),
        ("width", True, r"'width' must be a positive integer \[px\], got True"),
        ("height", "480", r"'height' must be a positive integer \[px\], got '480'"),
        ("width", 640.5, r"'width' must be a positive integer \[px\], got 640\.5"),
        ("height", 0, r"'height' must be a positive integer \[px\], got 0"),
    ],
)
def test_malformed_fields_are_named(field: str, value: object, message: str) -> None:
    with pytest.raises(ClipError, match=message):
        Camera.from_json(_edited(**{field: value}))


def test_integral_float_size_and_short_dist_accepted() -> None:
    cam = Camera.from_json(_edited(width=640.0, dist=[0.1, 0.0, 0.0, 0.0]))
    assert cam.width == 640 and isinstance(cam.width, int)
    np.testing.assert_array_equal(cam.dist, [0.1, 0, 0, 0, 0])


def test_strong_distortion_never_folds_points_back_into_the_image() -> None:
    """Barrel k1 < 0 with k3 < 0: the polynomial r(1 + k1 r² + k2 r⁴ + k3 r⁶) turns back at r² = fold_radius2
    (a limb far off-axis, or near the camera plane, would land inside the image); projections stay
    monotonic in the off-axis angle, and equal OpenCV's inside the fold."""
    import cv2

    cam = Camera.look_at([2.0, 0.0, 1.0], [0.0, 0.0, 1.0], width=640, height=480, hfov_deg=60,
                         dist=[-0.35, 0.12, 0.001, -0.001, -0.02])
    u = cam.fold_radius2
    k1, k2, k3 = -0.35, 0.12, -0.02
    assert 1 + 3 * k1 * u + 5 * k2 * u**2 + 7 * k3 * u**3 == pytest.approx(0.0, abs=1e-9)
    ang = np.radians(np.linspace(0.0, 89.0, 179))
    P = np.stack([np.tan(ang) * np.cos(0.3), np.tan(ang) * np.sin(0.3), np.ones_like(ang)], axis=1)
    uv = cam.project_camera(P)
    r = np.linalg.norm(uv - cam.K[:2, 2], axis=1)
    assert np.all(np.diff(r) > 0)
    inside = np.tan(ang) ** 2 < u
    ref, _ = cv2.projectPoints(P[inside].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cam.K, cam.dist)
    np.testing.assert_allclose(uv[inside], ref.reshape(-1, 2), atol=1e-9)
    assert Camera.look_at([2.0, 0.0, 1.0], [0.0, 0.0, 1.0], width=64, height=48, hfov_deg=60,
                          dist=[0.1, 0.0, 0.0, 0.0, 0.0]).fold_radius2 == math.inf


@pytest.mark.parametrize(("hfov", "ok"), [(1.5, True), (60.0, True), (169.0, True), (0.5, False), (171.0, False)])
def test_plausibility_field_of_view(hfov: float, ok: bool) -> None:
    """hfov = 2 atan(W / 2 fx) for a centred principal point: 1-170 deg accepted, else 'K' refused."""
    cam = Camera.look_at([2.0, 0.0, 1.0], [0.0, 0.0, 1.0], width=640, height=480, hfov_deg=hfov)
    if ok:
        assert cam.plausibility() == []
    else:
        with pytest.raises(InvalidParameter, match=rf"camera field 'K': horizontal field of view {hfov:.3g} deg"):
            cam.plausibility()


def test_plausibility_principal_point_and_aspect() -> None:
    base = Camera.look_at([2.0, 0.0, 1.0], [0.0, 0.0, 1.0], width=640, height=480, hfov_deg=60)

    def with_K(**entries: float) -> Camera:
        K = base.K.copy()
        for name, v in entries.items():
            K[{"fx": (0, 0), "fy": (1, 1), "cx": (0, 2), "cy": (1, 2)}[name]] = v
        return Camera(K, base.R, base.t, 640, 480)

    assert with_K(cx=639.5, cy=0.0).plausibility() == []  # on the image's edge
    assert "principal point cx = 700 px is outside the 640x480 image" in with_K(cx=700.0).plausibility()[0]
    with pytest.raises(InvalidParameter, match=r"principal point cy = -130 px is far outside"):
        with_K(cy=-130.0).plausibility()  # more than 25 % of 480 above the image
    assert "more than 2x apart" in with_K(fy=base.K[1, 1] * 2.5).plausibility()[0]


def test_plausibility_distortion_fold_and_scale() -> None:
    """The radial map r -> r (1 + k1 r² + k2 r⁴ + k3 r⁶) must grow over the whole image (it peaks at the
    fold radius) and scale the corners by 0.25-4."""
    def cam(dist: list[float]) -> Camera:
        return Camera.look_at([2.0, 0.0, 1.0], [0.0, 0.0, 1.0], width=640, height=480, hfov_deg=60, dist=dist)

    assert cam(list(DIST)).plausibility() == [] and cam([-0.25, 0.08, 0, 0, 0]).plausibility() == []
    corner = math.hypot(320, 240) / cam([0.1, 0, 0, 0, 0]).K[0, 0]  # normalised radius of the corners, 0.72
    k1 = -0.8  # folds at r = sqrt(1 / (3 * 0.8)) = 0.645, where r_d = 0.43 < 0.72
    assert math.sqrt(cam([k1, 0, 0, 0, 0]).fold_radius2) == pytest.approx(math.sqrt(1 / 2.4))
    with pytest.raises(InvalidParameter, match=r"camera field 'dist' .* folds back inside the image: the lens model "
                                               r"reaches at most 0.43 .* corners are at 0.722"):
        cam([k1, 0, 0, 0, 0]).plausibility()
    # k1 > 0 never folds; the corner's undistorted radius r solves r (1 + k1 r²) = 0.722
    for k1, verdict in ((10.0, "warned"), (1e6, "refused")):
        r = np.roots([k1, 0.0, 1.0, -corner])
        scale = corner / float(r[np.abs(r.imag) < 1e-12].real[0])
        if verdict == "warned":
            assert 2.0 < scale < 4.0
            assert f"scales the image corners by {scale:.3g}" in cam([k1, 0, 0, 0, 0]).plausibility()[0]
        else:
            with pytest.raises(InvalidParameter, match=rf"scales the image corners by {scale:.3g}"):
                cam([k1, 0, 0, 0, 0]).plausibility()


def test_tiny_distortion_coefficients_do_not_overflow_the_fold_search() -> None:
    """k = 1e-310 (a calibration file's round-off, or a generated one) made np.roots' companion matrix
    overflow (LinAlgError from project); such terms cannot fold the lens within 90 deg: no fold."""
    cam = Camera.look_at([2.0, 0.0, 1.0], [0.0, 0.0, 1.0], width=640, height=480, hfov_deg=60,
                         dist=[5e-157, 1e-310, 0.0, 0.0, -1e-315])
    assert cam.fold_radius2 == math.inf and cam.plausibility() == []
    assert np.isfinite(cam.project(np.array([[0.0, 0.3, 1.2]]))).all()
    folding = Camera.look_at([2.0, 0.0, 1.0], [0.0, 0.0, 1.0], width=640, height=480, hfov_deg=60,
                             dist=[-0.35, 0.12, 0.0, 0.0, -0.02])
    assert folding.fold_radius2 < 10  # a real fold is still found
