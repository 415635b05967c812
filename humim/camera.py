"""Pinhole camera with optional OpenCV lens distortion.

Frames: ``R, t`` map world points into the camera frame, ``x_cam = R @ x_world + t``; the camera
frame has OpenCV axes (x right, y down, z forward). Pixels: (u, v) with u to the right, v down,
(0, 0) at the centre of the top-left pixel. Distortion: OpenCV's ``[k1, k2, p1, p2, k3]``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from .exceptions import ClipError, InvalidParameter, ShapeError

#: Depth [m] below which a point counts as behind the camera (projection is clamped there).
MIN_DEPTH = 1e-3


#: Fields of the ``camera`` object of scene.json (docs/clip-format.md).
CAMERA_FIELDS = ("K", "dist", "R", "t", "width", "height")
#: Largest deviation from a rotation (max |RᵀR - I|, |det R - 1|) accepted in ``R`` and re-orthonormalised.
#: A rotation printed with 3 decimals deviates by up to 2.0e-3 (median 8e-4), with 2 decimals by 5e-3 to 2e-2.
R_TOLERANCE = 2.5e-3
#: Relative tolerance of the fixed entries of ``K`` (bottom row [0, 0, 1], K[1][0] = 0).
K_TOLERANCE = 1e-9
#: Largest r² = (x/z)² + (y/z)² where a fold of the distortion is looked for (r = 1e4: 89.994 deg off the
#: axis); beyond, no lens is calibrated and a fold there is taken as none.
FOLD_U_MAX = 1e8
#: Field of view [deg] (horizontal and vertical, through the lens) a camera may have; outside it the
#: focal length (or the distortion) is wrong for the image size: a pinhole lens model cannot see 170 deg
#: or more, and under 1 deg a person 3 m away would be 5 cm tall.
FOV_RANGE_DEG = (1.0, 170.0)
#: How far the principal point (cx, cy) may lie outside the image [fraction of its width / height]
#: (outside the image itself: warned; beyond this margin: refused).
PRINCIPAL_MARGIN = 0.25
#: Radial scale of the lens at the image's corners (distorted / undistorted radius): outside the first
#: range the distortion is refused, outside the second warned (calibrated lenses for which this pinhole
#: model is meant stay within about 0.6-1.3).
DISTORTION_REFUSED = (0.25, 4.0)
DISTORTION_WARNED = (0.5, 2.0)


def _bad_leaf(value: Any, where: str = "") -> str | None:
    """Description of the first element of a nested list that is not a number (None when all are)."""
    if isinstance(value, list | tuple):
        for i, v in enumerate(value):
            bad = _bad_leaf(v, f"{where}[{i}]")
            if bad:
                return bad
        return None
    if isinstance(value, np.ndarray):
        return None if value.dtype.kind in "iuf" else f"{where or 'the array'} has dtype {value.dtype}"
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | float | np.integer | np.floating):
        return f"element {where} is {value!r} ({type(value).__name__})" if where else f"got {value!r}"
    return None


def _arr(value: Any, shape: tuple[int, ...] | None, name: str) -> np.ndarray:
    """``value`` as a float array of ``shape`` (None: any); InvalidParameter / ShapeError naming the camera field."""
    bad = _bad_leaf(value)
    if bad:
        raise InvalidParameter(f"camera field {name!r} must hold numbers, {bad}")
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as e:  # ragged nested lists
        raise ShapeError(f"camera field {name!r} must have shape {shape}, got ragged lists {value!r}") from e
    if shape is not None and a.shape != shape:
        raise ShapeError(f"camera field {name!r} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InvalidParameter(f"camera field {name!r} is not finite: {a.tolist()}")
    return a


def _size(value: Any, name: str) -> int:
    """Image width or height [px]: a positive integer (not a bool)."""
    ok = isinstance(value, int | np.integer) or (isinstance(value, float) and value.is_integer())
    if isinstance(value, bool | np.bool_) or not ok or value <= 0:
        raise InvalidParameter(f"camera field {name!r} must be a positive integer [px], got {value!r}")
    return int(value)


def _check_K(K: np.ndarray) -> None:
    """Bottom row [0, 0, 1], K[1][0] = 0, positive focal lengths (skew K[0][1] allowed)."""
    tol = K_TOLERANCE * max(1.0, float(np.abs(K).max()))
    if np.abs(K[2] - [0.0, 0.0, 1.0]).max() > tol:
        hint = ""
        if np.abs(K[:, 2] - [0.0, 0.0, 1.0]).max() <= tol and np.any(np.abs(K[2, :2]) > tol):
            hint = ("; it looks transposed (MATLAB IntrinsicMatrix layout, cx, cy in the bottom row): "
                    "use its transpose, K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]")
        raise InvalidParameter(f"camera field 'K' must have bottom row [0, 0, 1], got {K[2].tolist()}{hint}")
    if abs(K[1, 0]) > tol:
        raise InvalidParameter(f"camera field 'K' must have K[1][0] = 0 (K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]), "
                               f"got {float(K[1, 0])}")
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InvalidParameter(f"camera field 'K' must have positive focal lengths, got {K.tolist()}")


def _rotation(R: np.ndarray) -> np.ndarray:
    """``R`` re-orthonormalised (nearest rotation) when within R_TOLERANCE of one; InvalidParameter otherwise."""
    det = float(np.linalg.det(R))
    if det < 0:
        raise InvalidParameter(f"camera field 'R' is mirrored (det R = {det:.6g}), not a rotation matrix: "
                               "a left-handed axis convention?")
    dev = max(float(np.abs(R.T @ R - np.eye(3)).max()), abs(det - 1.0))
    if dev > R_TOLERANCE:
        raise InvalidParameter(f"camera field 'R' is not a rotation matrix: deviates from RᵀR = I, det R = 1 by "
                               f"{dev:.3g} (at most {R_TOLERANCE:g} is accepted and re-orthonormalised)")
    if dev > 1e-12:
        U, _, Vt = np.linalg.svd(R)
        R = U @ Vt  # nearest rotation (Frobenius norm); det = +1 as det R > 0
    return R


@dataclass(frozen=True)
class Camera:
    """A calibrated camera.

    Attributes:
        K: 3x3 intrinsics [px].
        R: 3x3 rotation world -> camera (re-orthonormalised when given within R_TOLERANCE of one).
        t: (3,) translation world -> camera [m].
        width, height: image size [px].
        dist: OpenCV distortion ``(k1, k2, p1, p2, k3)`` or None for an ideal pinhole.
    """

    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    width: int
    height: int
    dist: np.ndarray | None = field(default=None)

    def __post_init__(self) -> None:
        object.__setattr__(self, "K", _arr(self.K, (3, 3), "K"))
        object.__setattr__(self, "R", _rotation(_arr(self.R, (3, 3), "R")))
        object.__setattr__(self, "t", _arr(self.t, (3,), "t"))
        if self.dist is not None:
            d = _arr(self.dist, None, "dist").ravel()
            if d.size not in (4, 5):
                raise ShapeError(f"camera field 'dist' must be [k1, k2, p1, p2(, k3)], got {self.dist!r}")
            d = np.concatenate([d, np.zeros(5 - d.size)])
            object.__setattr__(self, "dist", None if not np.any(d) else d)
        _check_K(self.K)
        object.__setattr__(self, "width", _size(self.width, "width"))
        object.__setattr__(self, "height", _size(self.height, "height"))

    # ------------------------------------------------------------------ construction
    @classmethod
    def look_at(
        cls,
        eye: np.ndarray,
        target: np.ndarray,
        up: np.ndarray = (0.0, 0.0, 1.0),
        *,
        width: int = 640,
        height: int = 480,
        hfov_deg: float = 60.0,
        dist: np.ndarray | None = None,
    ) -> Camera:
        """Camera at ``eye`` [m, world] looking at ``target``, image 'up' along the world ``up``."""
        eye = np.asarray(eye, dtype=float)
        z = np.asarray(target, dtype=float) - eye
        if np.linalg.norm(z) < 1e-9:
            raise InvalidParameter("look_at: eye and target coincide")
        z /= np.linalg.norm(z)
        upv = np.asarray(up, dtype=float)
        x = np.cross(z, upv)  # right = forward x up  (y down = -up)
        if np.linalg.norm(x) < 1e-9:
            raise InvalidParameter("look_at: viewing direction is parallel to 'up'")
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.stack([x, y, z])
        f = 0.5 * width / math.tan(0.5 * math.radians(hfov_deg))
        K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]])
        return cls(K, R, -R @ eye, width, height, dist)

    @classmethod
    def from_fov(cls, width: int, height: int, hfov_deg: float, *, eye: np.ndarray = (3.0, 0.0, 0.0),
                 target: np.ndarray = (0.0, 0.0, 0.0), up: np.ndarray = (0.0, 0.0, 1.0)) -> Camera:
        """A pinhole camera of horizontal field of view ``hfov_deg`` [deg] (principal point at the image
        centre, square pixels, no distortion) at ``eye`` looking at ``target`` [m, world]: the camera a
        plain video is given before its placement is estimated."""
        if not (isinstance(hfov_deg, int | float) and 1.0 <= hfov_deg <= 170.0):
            raise InvalidParameter(f"hfov must be in [1, 170] degrees, got {hfov_deg!r}")
        return cls.look_at(eye, target, up, width=_size(width, "width"), height=_size(height, "height"),
                           hfov_deg=float(hfov_deg))

    @classmethod
    def from_json(cls, data: dict[str, Any] | str | Path) -> Camera:
        """From the ``camera`` object of a scene.json (or a path to a scene.json / camera json)."""
        src = ""  # a dict: the caller names the file
        if isinstance(data, str | Path):
            src = f"{data}: "
            try:
                data = json.loads(Path(data).read_text())
            except (OSError, json.JSONDecodeError) as e:
                raise ClipError(f"cannot read camera from {data}: {e}") from e
            if isinstance(data, dict):
                data = data.get("camera", data)
        if not isinstance(data, dict):
            raise ClipError(f"{src}'camera' must be an object, got {type(data).__name__}")
        missing = [k for k in CAMERA_FIELDS if k != "dist" and k not in data]
        if missing:
            raise ClipError(f"{src}camera is missing field(s) {missing}")
        try:
            return cls(data["K"], data["R"], data["t"], data["width"], data["height"], data.get("dist"))
        except InvalidParameter as e:
            raise ClipError(f"{src}{e}") from e

    def to_json(self) -> dict[str, Any]:
        """The ``camera`` object of scene.json."""
        out: dict[str, Any] = {"K": self.K.tolist(), "R": self.R.tolist(), "t": self.t.tolist(),
                               "width": self.width, "height": self.height}
        if self.dist is not None:
            out["dist"] = self.dist.tolist()
        return out

    def scaled(self, factor: float) -> Camera:
        """The same camera for an image resized by ``factor`` (e.g. 0.5 for half resolution)."""
        S = np.diag([factor, factor, 1.0])
        K = S @ self.K
        # pixel centres: u' = f*(u + 0.5) - 0.5
        K[0, 2] = factor * (self.K[0, 2] + 0.5) - 0.5
        K[1, 2] = factor * (self.K[1, 2] + 0.5) - 0.5
        w = max(1, round(self.width * factor))
        h = max(1, round(self.height * factor))
        return Camera(K, self.R, self.t, w, h, self.dist)

    # ------------------------------------------------------------------ geometry
    @property
    def center(self) -> np.ndarray:
        """Optical centre in world coordinates [m]."""
        return -self.R.T @ self.t

    @property
    def axis(self) -> np.ndarray:
        """Unit optical axis (camera z) in world coordinates."""
        return self.R[2].copy()

    @property
    def T_world_cam(self) -> np.ndarray:
        """4x4 camera -> world placement."""
        T = np.eye(4)
        T[:3, :3] = self.R.T
        T[:3, 3] = self.center
        return T

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """World points (..., 3) -> camera-frame points (..., 3)."""
        return np.asarray(points, dtype=float) @ self.R.T + self.t

    def depth(self, points: np.ndarray) -> np.ndarray:
        """Depth along the optical axis [m] of world points (..., 3) -> (...)."""
        return np.asarray(points, dtype=float) @ self.R[2] + self.t[2]

    @cached_property
    def fold_radius2(self) -> float:
        """r² = (x/z)² + (y/z)² beyond which the radial distortion r(1 + k1 r² + k2 r⁴ + k3 r⁶) stops
        growing (inf if it never does): the smallest positive root of 1 + 3 k1 u + 5 k2 u² + 7 k3 u³."""
        if self.dist is None:
            return math.inf
        k1, k2, _, _, k3 = (float(v) for v in self.dist)
        # a term that stays under 1e-12 up to u = FOLD_U_MAX cannot place a root there: dropped, so that
        # tiny coefficients (1e-300) do not overflow the companion matrix of np.roots
        coef = [c if abs(c) * FOLD_U_MAX**n >= 1e-12 else 0.0 for n, c in ((3, 7 * k3), (2, 5 * k2), (1, 3 * k1))]
        roots = np.roots([*coef, 1.0]) if any(coef) else []
        pos = [r.real for r in np.atleast_1d(roots) if abs(r.imag) < 1e-12 and 0 < r.real <= FOLD_U_MAX]
        return min(pos) if pos else math.inf

    def _radial(self, r: float) -> float:
        """Distorted radius r (1 + k1 r² + k2 r⁴ + k3 r⁶) of an undistorted normalised radius r."""
        k1, k2, _, _, k3 = (float(v) for v in self.dist) if self.dist is not None else (0.0,) * 5
        u = r * r
        return r * (1 + u * (k1 + u * (k2 + u * k3)))

    def _undistorted_radius(self, rd: float) -> float:
        """The undistorted normalised radius whose :meth:`_radial` is ``rd`` (within the fold radius;
        call only when ``rd`` is reached there)."""
        if self.dist is None:
            return rd
        hi = math.sqrt(self.fold_radius2) if math.isfinite(self.fold_radius2) else max(rd, 1.0)
        while not math.isfinite(self.fold_radius2) and self._radial(hi) < rd:
            hi *= 2.0
        lo = 0.0
        for _ in range(80):  # bisection: the radial map is increasing on [0, fold radius]
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if self._radial(mid) < rd else (lo, mid)
        return 0.5 * (lo + hi)

    def plausibility(self) -> list[str]:
        """Check that the camera can be a real one for its image size; returns doubts to warn about.

        Refused (InvalidParameter naming the field): a horizontal or vertical field of view through
        the lens outside :data:`FOV_RANGE_DEG` (``K``, or ``dist`` when the distortion makes it so);
        a principal point farther than :data:`PRINCIPAL_MARGIN` outside the image (``K``); a
        distortion that folds back inside the image (beyond :attr:`fold_radius2` the model maps
        farther points nearer the centre), or scales the image corners by a factor outside
        :data:`DISTORTION_REFUSED` (``dist``). Warned: a principal point outside the image, a corner
        scale outside :data:`DISTORTION_WARNED`, fx and fy more than 2x apart. Tangential terms
        (p1, p2) are left out of the distortion checks.
        """
        K, W, H = self.K, self.width, self.height
        fx, fy, s, cx, cy = float(K[0, 0]), float(K[1, 1]), float(K[0, 1]), float(K[0, 2]), float(K[1, 2])
        doubts = []
        for c, size, axis in ((cx, W, "cx"), (cy, H, "cy")):
            if not -0.5 - PRINCIPAL_MARGIN * size <= c <= size - 0.5 + PRINCIPAL_MARGIN * size:
                raise InvalidParameter(f"camera field 'K': principal point {axis} = {c:g} px is far outside the "
                                       f"{W}x{H} image (cx, cy are pixel coordinates, near the image centre)")
            if not -0.5 <= c <= size - 0.5:
                doubts.append(f"field 'K': principal point {axis} = {c:g} px is outside the {W}x{H} image")

        def normalised(u: float, v: float) -> tuple[float, float]:
            y = (v - cy) / fy
            return (u - cx - s * y) / fx, y

        corners = [normalised(u, v) for u in (-0.5, W - 0.5) for v in (-0.5, H - 0.5)]
        r_corner = max(math.hypot(x, y) for x, y in corners)
        if self.dist is not None:
            rf = math.sqrt(self.fold_radius2)
            if math.isfinite(rf) and r_corner >= self._radial(rf):
                raise InvalidParameter(
                    f"camera field 'dist' {self.dist.tolist()} folds back inside the image: the lens model "
                    f"reaches at most {self._radial(rf):.3g} (normalised radius) and the image corners are at "
                    f"{r_corner:.3g}; points beyond would be drawn nearer the centre (not a calibrated lens?)")
            scale = r_corner / self._undistorted_radius(r_corner)
            if not DISTORTION_REFUSED[0] <= scale <= DISTORTION_REFUSED[1]:
                raise InvalidParameter(
                    f"camera field 'dist' {self.dist.tolist()} scales the image corners by {scale:.3g} (a real "
                    f"lens: about 0.6-1.3; at most {DISTORTION_REFUSED[0]:g}-{DISTORTION_REFUSED[1]:g} is accepted)")
            if not DISTORTION_WARNED[0] <= scale <= DISTORTION_WARNED[1]:
                doubts.append(f"field 'dist' scales the image corners by {scale:.3g}: a very strong distortion")
        for name, a, b in (("horizontal", normalised(-0.5, cy)[0], normalised(W - 0.5, cy)[0]),
                           ("vertical", normalised(cx, -0.5)[1], normalised(cx, H - 0.5)[1])):
            rad = (math.atan(math.copysign(self._undistorted_radius(abs(b)), b))
                   - math.atan(math.copysign(self._undistorted_radius(abs(a)), a)))
            fov = math.degrees(rad)
            if not FOV_RANGE_DEG[0] <= fov <= FOV_RANGE_DEG[1]:
                field_ = "dist" if self.dist is not None and FOV_RANGE_DEG[0] <= math.degrees(
                    math.atan(b) - math.atan(a)) <= FOV_RANGE_DEG[1] else "K"
                raise InvalidParameter(
                    f"camera field {field_!r}: {name} field of view {fov:.3g} deg for a {W}x{H} image (fx = {fx:g}, "
                    f"fy = {fy:g} px); a camera sees {FOV_RANGE_DEG[0]:g}-{FOV_RANGE_DEG[1]:g} deg: focal lengths "
                    "are in pixels of this image")
        if not 0.5 <= fx / fy <= 2.0:
            doubts.append(f"field 'K': fx = {fx:g} and fy = {fy:g} px are more than 2x apart (pixels are about square)")
        return doubts

    def _distort(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """OpenCV's 5-coefficient model; beyond :attr:`fold_radius2` (far outside the view of a
        calibrated lens, or a point near the camera plane) the polynomial folds back toward the
        image centre, so there the point is distorted as at the fold radius and scaled radially
        outward: projections stay monotonic in the angle off the axis and never re-enter the image."""
        k1, k2, p1, p2, k3 = self.dist  # type: ignore[misc]
        r2 = x * x + y * y
        u_max = self.fold_radius2
        folds = math.isfinite(u_max)  # (on the per-particle projection path: no extra work otherwise)
        if folds:
            scale = np.sqrt(u_max / np.maximum(r2, u_max))  # 1 inside the fold
            x, y, r2 = x * scale, y * scale, r2 * scale * scale
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return (xd / scale, yd / scale) if folds else (xd, yd)

    def project_camera(self, p_cam: np.ndarray) -> np.ndarray:
        """Camera-frame points (..., 3) -> pixels (..., 2). Depths below MIN_DEPTH are clamped."""
        p = np.asarray(p_cam, dtype=float)
        z = np.maximum(p[..., 2], MIN_DEPTH)
        x, y = p[..., 0] / z, p[..., 1] / z
        if self.dist is not None:
            x, y = self._distort(x, y)
        K = self.K
        return np.stack([K[0, 0] * x + K[0, 1] * y + K[0, 2], K[1, 1] * y + K[1, 2]], axis=-1)

    def project(self, points: np.ndarray) -> np.ndarray:
        """World points (..., 3) [m] -> pixels (..., 2). Use :meth:`depth` to see which are in front."""
        pts = np.asarray(points, dtype=float)
        if pts.shape[-1:] != (3,):
            raise ShapeError(f"points must have shape (..., 3), got {pts.shape}")
        return self.project_camera(self.to_camera(pts))

    def project_with_depth(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(pixels (..., 2), depth (...)) of world points (..., 3)."""
        p = self.to_camera(points)
        return self.project_camera(p), p[..., 2]

    def undistort_pixels(self, pixels: np.ndarray) -> np.ndarray:
        """Normalised image coordinates (n, 2) (x/z, y/z) of pixels (n, 2), undoing distortion."""
        px = np.asarray(pixels, dtype=float).reshape(-1, 2)
        if self.dist is None:
            Kinv = np.linalg.inv(self.K)
            h = np.c_[px, np.ones(len(px))] @ Kinv.T
            return h[:, :2] / h[:, 2:3]
        import cv2

        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
        und = cv2.undistortPoints(px.reshape(-1, 1, 2), self.K, self.dist, None, None, criteria=crit)
        return und.reshape(-1, 2)

    def ray(self, pixel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World ray through pixel(s): (origin (3,), unit directions (2,)->(3,) or (n, 2)->(n, 3))."""
        px = np.asarray(pixel, dtype=float)
        single = px.ndim == 1
        xy = self.undistort_pixels(px)
        d_cam = np.c_[xy, np.ones(len(xy))]
        d = d_cam @ self.R  # R.T @ d_cam for each row
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return self.center, (d[0] if single else d)

    def in_image(self, uv: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Boolean mask of pixels (..., 2) inside the image (with ``margin`` px inside the border)."""
        uv = np.asarray(uv)
        return ((uv[..., 0] >= -0.5 + margin) & (uv[..., 0] <= self.width - 0.5 - margin)
                & (uv[..., 1] >= -0.5 + margin) & (uv[..., 1] <= self.height - 0.5 - margin))
