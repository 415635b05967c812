"""Camera calibration files of other tools, read into humim cameras (docs/calibration.md).

Formats (recognised by their content, the file name only breaks ties):

* **OpenCV FileStorage** YAML (``%YAML:1.0``, ``!!opencv-matrix``), XML (``<opencv_storage>``,
  ``type_id="opencv-matrix"``) and JSON: ``camera_matrix``/``K``, ``distortion_coefficients``/``D``,
  ``image_width``/``image_height`` (or ``imageSize``), the pose as ``rvec``/``tvec`` or ``R``/``T``;
  also ROS ``camera_info`` YAML and EasyMocap's ``intri.yml``/``extri.yml`` (``names``, ``K_<name>``...).
* **TOML** of Pose2Sim, Sports2D and anipose: one table per camera with ``name``, ``size``, ``matrix``,
  ``distortions``, ``rotation`` (Rodrigues), ``translation`` and ``fisheye``.
* **Qualisys** ``.qca.txt`` (XML ``<calibration><cameras><camera>``), read as Pose2Sim reads it.

Every camera becomes world -> camera ``R, t`` (``x_cam = R x_world + t``, OpenCV axes, metres) with
OpenCV ``[k1, k2, p1, p2, k3]`` distortion; a lens model humim cannot represent exactly (OpenCV's rational
or thin-prism terms, fisheye) is fitted by that model over the image and refused when the fit is off by
more than :data:`FIT_TOLERANCE_PX` anywhere in the image.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import tomllib
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .camera import Camera
from .exceptions import ClipError, HumimWarning, InvalidParameter

#: Largest error [px] anywhere in the image of the 5-coefficient fit of a lens model humim cannot represent
#: (fisheye, OpenCV's rational / thin-prism / tilted terms); a worse fit is refused.
FIT_TOLERANCE_PX = 1.0
#: A fit better than this [px] everywhere in the image is used without a warning.
FIT_SILENT_PX = 0.05
#: Largest difference [px] between the calibrated and the video's image size read as the same image cropped
#: at its right/bottom edge (codecs pad 1080 rows to 1088: a Qualisys Miqus calibrates 1088, the video has 1080).
CROP_TOLERANCE_PX = 16
#: Translation units humim converts from, as metres per unit.
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
#: A camera farther than this from the world origin [m] is warned about (translations in mm read as m?).
FAR_CAMERA_M = 100.0
#: What the readers understand, for the error on a file of another kind.
SUPPORTED = ("humim scene.json; OpenCV FileStorage YAML/XML/JSON (camera_matrix, distortion_coefficients, "
             "rvec/tvec; also ROS camera_info and EasyMocap intri/extri.yml); Pose2Sim/Sports2D/anipose TOML; "
             "Qualisys .qca.txt")
#: OpenCV distortion vector lengths (cv2.projectPoints): k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4 [tx ty]]]].
OPENCV_DIST_LENGTHS = (4, 5, 8, 12, 14)

# Field names of the OpenCV layouts, in order of preference.
_K_KEYS = ("camera_matrix", "cameraMatrix", "K", "intrinsic_matrix", "intrinsics", "M")
_DIST_KEYS = ("distortion_coefficients", "dist_coeffs", "distCoeffs", "distortion", "D", "dist", "dist_coeff")
_SIZE_KEYS = ("imageSize", "image_size", "cameraResolution", "resolution", "size")
_ROT_KEYS = ("rvec", "R", "rotation", "rotation_vector", "rotation_matrix", "Rot", "r")
_TRANS_KEYS = ("tvec", "T", "t", "translation", "translation_vector")


@dataclass(frozen=True)
class CameraCalibration:
    """One camera of a calibration file, as the file states it (after the format's unit conversions).

    Attributes:
        name: the camera's name (``name``/``serial`` in the file, else its section key, else the file stem).
        K: 3x3 intrinsics [px] at :attr:`size`.
        dist: the lens coefficients of :attr:`model` (empty: none).
        model: ``"opencv"`` (cv2.projectPoints: k1 k2 p1 p2 [k3 [k4 k5 k6 [s1..s4 [tx ty]]]]) or ``"fisheye"``
            (cv2.fisheye: k1 k2 k3 k4 of the equidistant model).
        R: 3x3 world -> camera rotation, or None when the file holds no pose.
        t: (3,) world -> camera translation [m], or None.
        size: (width, height) [px] of the calibrated image, or None when the file does not say.
        key: where the camera is stored in the file (section, serial, key suffix).
        notes: conversions applied while reading, one sentence each (for ``humim calib show``).
    """

    name: str
    K: np.ndarray
    dist: np.ndarray
    model: str = "opencv"
    R: np.ndarray | None = None
    t: np.ndarray | None = None
    size: tuple[int, int] | None = None
    key: str = ""
    notes: tuple[str, ...] = ()

    @property
    def posed(self) -> bool:
        """Whether the file gives the camera's pose in the world."""
        return self.R is not None and self.t is not None

    @property
    def center(self) -> np.ndarray | None:
        """Optical centre in the world [m] (None without a pose)."""
        return None if not self.posed else -self.R.T @ self.t  # type: ignore[union-attr]

    def opencv_distortion(self, size: tuple[int, int]) -> tuple[np.ndarray, float]:
        """OpenCV ``[k1, k2, p1, p2, k3]`` for this lens and the largest error [px] of that model over an image
        of ``size`` (0.0 when exact: 4 or 5 coefficients, or higher terms that are all zero)."""
        d = self.dist
        if self.model == "opencv":
            if d.size == 0:
                return np.zeros(5), 0.0
            if d.size in (4, 5) or not np.any(d[5:]):
                return np.concatenate([d[:5], np.zeros(max(0, 5 - d.size))]), 0.0
        # (a fisheye lens is never exact, even with k1..k4 = 0: its image radius is f * angle, not f * tan(angle))
        return fit_brown_conrady(self.K, d, self.model, size)


@dataclass(frozen=True)
class Calibration:
    """The cameras of one calibration file.

    Attributes:
        path: the file read.
        kind: what it is (e.g. ``"Qualisys .qca.txt"``, ``"OpenCV FileStorage YAML"``, ``"TOML (Pose2Sim/anipose)"``).
        cameras: name -> camera, in file order.
        units: the unit the file's translations were read in (``"m"``, ``"cm"`` or ``"mm"``).
        notes: conversions applied to every camera, one sentence each.
    """

    path: Path
    kind: str
    cameras: dict[str, CameraCalibration]
    units: str = "m"
    notes: tuple[str, ...] = ()

    def get(self, name: str | None = None, *, video: str | Path | None = None) -> CameraCalibration:
        """The camera called ``name``; without a name the only camera, or the one named like ``video``'s file."""
        return self.cameras[pick_camera(list(self.cameras), name, self.path, video)]


# ---------------------------------------------------------------------------------------------- reading
def read_calibration(path: str | Path, *, units: str | None = None) -> Calibration:
    """Read a calibration file of any supported kind (see the module docstring).

    Args:
        path: the file.
        units: unit of the file's translations (``"m"``, ``"cm"``, ``"mm"``); default the format's own
            (metres for OpenCV and TOML, millimetres for Qualisys).

    Raises:
        ClipError: naming the file, the camera and the field at fault, or listing the supported formats.
    """
    path = Path(path)
    if units is not None and units not in UNITS:
        raise InvalidParameter(f"units must be one of {', '.join(UNITS)}, got {units!r}")
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise ClipError(f"calibration file {path}: cannot read ({e.strerror or e})") from e
    text = raw.decode("utf-8", errors="replace").lstrip("\ufeff")
    head = text.lstrip()
    suffix = path.name.lower()
    if head.startswith("<"):
        calib = _read_xml(path, text, units)
    elif head.startswith("{"):
        calib = _opencv_calibration(path, _read_opencv_json(path, text), "OpenCV FileStorage JSON", units)
    elif head.startswith("%YAML") or suffix.endswith((".yml", ".yaml")):
        calib = _opencv_calibration(path, _read_filestorage(path), "OpenCV FileStorage YAML", units)
    else:
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            if suffix.endswith(".toml"):
                raise ClipError(f"{path}: invalid TOML: {e}") from e
            if re.search(r"^\s*[A-Za-z_][\w.-]*\s*:", text, re.MULTILINE):  # "key: value": YAML without header
                calib = _opencv_calibration(path, _read_filestorage(path), "OpenCV FileStorage YAML", units)
            else:
                raise ClipError(f"{path}: not a calibration file humim reads (supported: {SUPPORTED})") from e
        else:
            calib = _read_toml(path, data, units)
    if not calib.cameras:
        raise ClipError(f"{path}: {calib.kind} holds no camera")
    _check_world(calib, explicit=units is not None)
    return calib


def is_calibration(path: str | Path) -> bool:
    """Whether ``path`` is a calibration file for :func:`read_calibration` rather than humim's scene.json
    (a JSON object with ``camera``/``cameras``, or any JSON that is not an OpenCV FileStorage)."""
    path = Path(path)
    try:
        text = path.read_text(errors="replace").lstrip("\ufeff")
    except OSError:
        return False  # the caller's read reports it
    if not text.lstrip().startswith("{"):
        return True
    try:
        data = json.loads(text)
    except json.JSONDecodeError:
        return False  # read_json names the line and column
    if not isinstance(data, dict) or "camera" in data or "cameras" in data:
        return False
    return any(k in data for k in _K_KEYS) or "names" in data or "opencv-matrix" in text


def _warn(message: str) -> None:
    warnings.warn(message, HumimWarning, stacklevel=3)


def _numbers(value: Any, shape: tuple[int, ...] | None, where: str, field: str) -> np.ndarray:
    """``value`` as a finite float array of ``shape`` (None: flattened); ClipError naming ``where`` and ``field``."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as e:
        raise ClipError(f"{where}: {field!r} must hold numbers, got {value!r}") from e
    if shape is None:
        a = a.ravel()
    elif a.shape != shape:
        if a.size == math.prod(shape) and a.ndim <= 2:
            a = a.reshape(shape)  # a 3x1 / 1x3 matrix for a vector, or 9 numbers for a 3x3 matrix
        else:
            raise ClipError(f"{where}: {field!r} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ClipError(f"{where}: {field!r} is not finite: {a.tolist()}")
    return a


def _rotation(value: Any, where: str, field: str) -> np.ndarray:
    """A rotation given as a Rodrigues vector (3) or a 3x3 matrix -> 3x3 matrix."""
    a = _numbers(value, None, where, field)
    if a.size == 3:
        return cv2.Rodrigues(a)[0]
    if a.size == 9:
        return a.reshape(3, 3)
    raise ClipError(f"{where}: {field!r} must be a Rodrigues vector (3 numbers) or a 3x3 matrix, got {value!r}")


def _image_size(value: Any, where: str, field: str) -> tuple[int, int]:
    """(width, height) [px] from [w, h]: positive whole numbers (Pose2Sim writes 1088.0)."""
    a = _numbers(value, None, where, field)
    if a.size != 2 or np.any(a <= 0) or np.any(a != np.round(a)):
        raise ClipError(f"{where}: {field!r} must be [width, height] in whole pixels, got {value!r}")
    return int(a[0]), int(a[1])


def _camera_dist(d: np.ndarray, model: str, where: str, field: str) -> np.ndarray:
    """Check the length of a distortion vector for its model."""
    if model == "fisheye" and d.size != 4:
        raise ClipError(f"{where}: {field!r} of a fisheye camera must be k1, k2, k3, k4 (4 numbers), got {d.size}")
    if model == "opencv" and d.size not in (0, *OPENCV_DIST_LENGTHS):
        raise ClipError(f"{where}: {field!r} has {d.size} coefficients; OpenCV's model takes "
                        f"{', '.join(map(str, OPENCV_DIST_LENGTHS))} (k1 k2 p1 p2 [k3 [k4 k5 k6 [s1..s4 [tx ty]]]])")
    return d


def _check_world(calib: Calibration, explicit: bool) -> None:
    """Warn about cameras implausibly far from the origin (a unit mix-up) and about a world that is not z-up."""
    for cam in calib.cameras.values():
        if not cam.posed:
            continue
        where = f"{calib.path}: camera {cam.name!r}"
        dist = float(np.linalg.norm(cam.center))  # type: ignore[arg-type]
        if dist > FAR_CAMERA_M and not explicit:
            _warn(f"{where} is {dist:.0f} m from the world origin: are its translations in millimetres? "
                  f"(read as {calib.units}; `humim calib import --units mm` converts)")
        up = cam.R[:, 2]  # type: ignore[index]  # world +z seen in the camera frame (x right, y down)
        if up[1] > 0.5:
            _warn(f"{where}: the world's z axis points down in this camera's image; humim's world is z up "
                  f"(is the file's world y-up or z-down, or the camera upside down?)")
        elif abs(up[0]) > 0.85:
            _warn(f"{where}: the world's z axis lies sideways in this camera's image; humim's world is z up "
                  f"(a y-up world, or a video rotated from the calibrated image?)")


# ----------------------------------------------------------------------------------------- OpenCV layouts
def _filestorage_value(node: cv2.FileNode) -> Any:
    """A FileNode as Python: maps -> dict (an OpenCV matrix -> its dict with 'data' a list), seqs -> list."""
    if node.isMap():
        return {k: _filestorage_value(node.getNode(k)) for k in node.keys()}
    if node.isSeq():
        return [_filestorage_value(node.at(i)) for i in range(node.size())]
    if node.isInt():
        return int(node.real())
    if node.isReal():
        return float(node.real())
    if node.isString():
        return node.string()
    return None


def _read_filestorage(path: Path) -> dict[str, Any]:
    """An OpenCV FileStorage file (YAML, XML or JSON) as a Python dict, parsed by cv2.FileStorage."""
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as e:  # parse errors surface as SystemError from the Python binding
        msg = str(e.__cause__ or e)
        m = re.search(r"in function '.*?\((\d+)\): (.*?)'", msg)
        detail = f"line {m.group(1)}: {m.group(2)}" if m else msg.strip().splitlines()[-1]
        raise ClipError(f"{path}: OpenCV FileStorage cannot parse it: {detail}") from e
    try:
        if not fs.isOpened():
            raise ClipError(f"{path}: OpenCV FileStorage cannot open it (supported: {SUPPORTED})")
        root = fs.root()
        if not root.isMap():
            raise ClipError(f"{path}: top level must be a map of named fields")
        return {k: _filestorage_value(root.getNode(k)) for k in root.keys()}
    finally:
        fs.release()


def _read_opencv_json(path: Path, text: str) -> dict[str, Any]:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise ClipError(f"{path}: invalid JSON at line {e.lineno} column {e.colno}: {e.msg}") from e
    if not isinstance(data, dict):
        raise ClipError(f"{path}: top level must be a JSON object")
    if "camera" in data or "cameras" in data:
        raise ClipError(f"{path} is a humim scene.json, not a calibration to import: use it as it is")
    return data


def _matrix(value: Any, where: str, field: str) -> np.ndarray:
    """An OpenCV matrix (``{rows, cols, data}``, as FileStorage and ROS write it) or a plain nested list -> array."""
    if isinstance(value, Mapping):
        if "data" not in value:
            raise ClipError(f"{where}: {field!r} is a map without 'data' (an OpenCV matrix has rows, cols, dt, data)")
        data = _numbers(value["data"], None, where, f"{field}.data")
        rows, cols = value.get("rows"), value.get("cols")
        if isinstance(rows, int | float) and isinstance(cols, int | float):
            if data.size != int(rows) * int(cols):
                raise ClipError(f"{where}: {field!r} says rows x cols = {int(rows)}x{int(cols)} but its data holds "
                                f"{data.size} numbers")
            return data.reshape(int(rows), int(cols))
        return data
    return _numbers(value, None, where, field)  # a plain (nested) list: callers reshape


def _first(data: Mapping[str, Any], keys: Sequence[str], suffix: str = "") -> tuple[str, Any] | None:
    for k in keys:
        if k + suffix in data:
            return k + suffix, data[k + suffix]
    return None


def _opencv_camera(data: Mapping[str, Any], name: str, where: str, suffix: str = "",
                   scale: float = 1.0) -> CameraCalibration:
    """One camera from an OpenCV-style map (``suffix``: EasyMocap's ``_<name>`` on every key)."""
    found = _first(data, _K_KEYS, suffix)
    if found is None:
        keys = ", ".join(map(str, data)) or "none"
        raise ClipError(f"{where}: no camera matrix: expected one of {', '.join(k + suffix for k in _K_KEYS)} "
                        f"(fields found: {keys})")
    k_key, k_val = found
    K = _matrix(k_val, where, k_key)
    if K.size != 9:
        raise ClipError(f"{where}: {k_key!r} must be a 3x3 matrix, got {K.size} numbers")
    K = K.reshape(3, 3)
    notes: list[str] = []
    model = "opencv"
    dm = str(data.get("distortion_model", "")).lower()
    if dm in ("equidistant", "fisheye", "kannala_brandt") or data.get("fisheye_model") in (1, True, "1", "true"):
        model = "fisheye"
    elif dm and dm not in ("plumb_bob", "rational_polynomial", "radtan", "opencv", "pinhole"):
        raise ClipError(f"{where}: 'distortion_model' {dm!r} is not a lens model humim reads "
                        "(plumb_bob, rational_polynomial, equidistant)")
    found = _first(data, _DIST_KEYS, suffix)
    dist = np.zeros(0)
    if found is not None:
        dist = _camera_dist(_matrix(found[1], where, found[0]).ravel(), model, where, found[0])
    size = None
    if f"image_width{suffix}" in data or f"image_height{suffix}" in data:
        size = _image_size([data.get(f"image_width{suffix}"), data.get(f"image_height{suffix}")], where,
                           f"image_width{suffix}/image_height{suffix}")
    elif f"W{suffix}" in data and f"H{suffix}" in data and suffix:
        size = _image_size([data[f"W{suffix}"], data[f"H{suffix}"]], where, f"W{suffix}/H{suffix}")
    elif (found := _first(data, _SIZE_KEYS, suffix)) is not None:
        size = _image_size(_matrix(found[1], where, found[0]), where, found[0])
    R = t = None
    rot, trans = _first(data, _ROT_KEYS, suffix), _first(data, _TRANS_KEYS, suffix)
    if suffix and f"Rot{suffix}" in data:
        rot = (f"Rot{suffix}", data[f"Rot{suffix}"])  # EasyMocap writes both R_ (Rodrigues) and Rot_ (matrix)
    if rot is not None and trans is None and not suffix and ("P" in data or "projection_matrix" in data):
        notes.append(f"{rot[0]!r} is the rectification rotation of a ROS camera_info, not a pose: not used")
        rot = None
    if rot is not None and trans is None:
        raise ClipError(f"{where}: {rot[0]!r} without a translation "
                        f"(expected one of {', '.join(k + suffix for k in _TRANS_KEYS)})")
    if trans is not None and rot is None:
        raise ClipError(f"{where}: {trans[0]!r} without a rotation "
                        f"(expected one of {', '.join(k + suffix for k in _ROT_KEYS)})")
    if rot is not None and trans is not None:
        R = _rotation(_matrix(rot[1], where, rot[0]), where, rot[0])
        t = _numbers(_matrix(trans[1], where, trans[0]), (3,), where, trans[0]) * scale
    elif "extrinsic_parameters" in data:
        notes.append("the per-view board poses (extrinsic_parameters) are not a world pose: not used")
    return CameraCalibration(name=name, K=K, dist=dist, model=model, R=R, t=t, size=size,
                             key=suffix.lstrip("_") or name, notes=tuple(notes))


def _opencv_calibration(path: Path, data: dict[str, Any], kind: str, units: str | None) -> Calibration:
    units = units or "m"
    scale = UNITS[units]
    cameras: dict[str, CameraCalibration] = {}
    names = data.get("names")
    if isinstance(names, list) and names and not any(k in data for k in _K_KEYS):
        # EasyMocap: names + K_<name>, dist_<name> in intri.yml; R_<name>, Rot_<name>, T_<name> in extri.yml
        merged = dict(data)
        pair = {"intri.yml": "extri.yml", "extri.yml": "intri.yml"}
        if path.name in pair and path.with_name(pair[path.name]).is_file():
            merged = {**_read_filestorage(path.with_name(pair[path.name])), **data}
        for n in names:
            n = str(int(n)) if isinstance(n, float) and n.is_integer() else str(n)
            cameras[n] = _opencv_camera(merged, n, f"{path}: camera {n!r}", suffix=f"_{n}", scale=scale)
        return Calibration(path, "EasyMocap intri/extri.yml (OpenCV FileStorage)", cameras, units)
    name = data.get("camera_name") or data.get("name") or path.name.split(".")[0]
    name = str(name)
    cameras[name] = _opencv_camera(data, name, str(path), scale=scale)
    return Calibration(path, kind, cameras, units)


# ------------------------------------------------------------------------------------------------- TOML
_TOML_CAMERA_FIELDS = ("matrix", "distortions", "rotation", "translation", "size")


def _read_toml(path: Path, data: dict[str, Any], units: str | None) -> Calibration:
    """Pose2Sim / Sports2D / anipose: ``[<section>]`` per camera, other tables (``[metadata]``) ignored."""
    units = units or "m"
    scale = UNITS[units]
    cameras: dict[str, CameraCalibration] = {}
    for key, sec in data.items():
        if not isinstance(sec, dict) or not any(f in sec for f in _TOML_CAMERA_FIELDS):
            continue
        where = f"{path}: [{key}]"
        if "matrix" not in sec:
            raise ClipError(f"{where}: missing 'matrix' (the 3x3 intrinsics [px])")
        name = str(sec.get("name", key))
        where = f"{path}: [{key}] (camera {name!r})"
        K = _numbers(sec["matrix"], (3, 3), where, "matrix")
        fisheye = sec.get("fisheye", False)
        if not isinstance(fisheye, bool):
            raise ClipError(f"{where}: 'fisheye' must be true or false, got {fisheye!r}")
        model = "fisheye" if fisheye else "opencv"
        dist = _camera_dist(_numbers(sec.get("distortions", []), None, where, "distortions"), model, where,
                            "distortions")
        size = _image_size(sec["size"], where, "size") if "size" in sec else None
        R = t = None
        if ("rotation" in sec) != ("translation" in sec):
            raise ClipError(f"{where}: {'rotation' if 'rotation' in sec else 'translation'!r} without "
                            f"{'translation' if 'rotation' in sec else 'rotation'!r}")
        if "rotation" in sec:
            R = _rotation(sec["rotation"], where, "rotation")
            t = _numbers(sec["translation"], (3,), where, "translation") * scale
        if name in cameras:
            raise ClipError(f"{where}: a second camera named {name!r}")
        cameras[name] = CameraCalibration(name=name, K=K, dist=dist, model=model, R=R, t=t, size=size, key=key)
    if not cameras:
        tables = ", ".join(f"[{k}]" for k, v in data.items() if isinstance(v, dict)) or "none"
        raise ClipError(f"{path}: no camera table in this TOML (a camera table has {', '.join(_TOML_CAMERA_FIELDS)}; "
                        f"tables found: {tables})")
    return Calibration(path, "TOML (Pose2Sim/Sports2D/anipose)", cameras, units)


# -------------------------------------------------------------------------------------------------- XML
def _read_xml(path: Path, text: str, units: str | None) -> Calibration:
    try:
        root = ET.fromstring(text.encode())
    except ET.ParseError as e:
        line, col = e.position
        raise ClipError(f"{path}: invalid XML at line {line} column {col + 1}") from e
    if root.tag == "opencv_storage":
        return _opencv_calibration(path, _read_filestorage(path), "OpenCV FileStorage XML", units)
    if root.tag == "calibration" and root.find("cameras") is not None:
        return _read_qualisys(path, root, units)
    raise ClipError(f"{path}: XML root <{root.tag}> is not a calibration humim reads (supported: {SUPPORTED})")


def _attr(el: ET.Element | None, name: str, where: str, tag: str) -> float:
    if el is None:
        raise ClipError(f"{where}: no <{tag}> element")
    v = el.get(name)
    if v is None:
        raise ClipError(f"{where}: <{tag}> has no attribute {name!r}")
    try:
        x = float(v)
    except ValueError as e:
        raise ClipError(f"{where}: <{tag}> {name}={v!r} is not a number") from e
    if not math.isfinite(x):
        raise ClipError(f"{where}: <{tag}> {name}={v!r} is not finite")
    return x


#: Qualisys stores the image coordinates of the intrinsics in sub-pixels, 64 per pixel.
QUALISYS_SUBPIXELS = 64.0
#: Qualisys camera axes -> OpenCV's (x right, y down, z forward): a rotation of pi about x.
QUALISYS_TO_OPENCV = np.diag([1.0, -1.0, -1.0])


def _read_qualisys(path: Path, root: ET.Element, units: str | None) -> Calibration:
    """Qualisys .qca.txt, read as Pose2Sim's calib_qca_fun reads it (docs/calibration.md, "Qualisys")."""
    units = units or "mm"
    scale = UNITS[units]
    s = QUALISYS_SUBPIXELS
    cameras: dict[str, CameraCalibration] = {}
    skipped = []
    for i, cam in enumerate(root.find("cameras")):  # type: ignore[union-attr]
        if cam.tag != "camera":
            continue
        name = cam.get("serial") or f"camera{i + 1}"
        if name in cameras:
            name = f"{name}_{i + 1}"
        where = f"{path}: camera {name!r}"
        fov = cam.find("fov_video")
        if fov is None:
            skipped.append(name)
            continue
        left, top = _attr(fov, "left", where, "fov_video"), _attr(fov, "top", where, "fov_video")
        w = _attr(fov, "right", where, "fov_video") - left + 1
        h = _attr(fov, "bottom", where, "fov_video") - top + 1
        it = cam.find("intrinsic")
        fu, fv, cu, cv = (_attr(it, a, where, "intrinsic") / s
                          for a in ("focalLengthU", "focalLengthV", "centerPointU", "centerPointV"))
        K = np.array([[fu, 0.0, cu - left], [0.0, fv, cv - top], [0.0, 0.0, 1.0]])
        # (sic: "tangental"); radialDistortion3 is optional
        k1, k2 = (_attr(it, f"radialDistortion{j}", where, "intrinsic") for j in (1, 2))
        p1, p2 = (_attr(it, f"tangentalDistortion{j}", where, "intrinsic") for j in (1, 2))
        k3 = _attr(it, "radialDistortion3", where, "intrinsic") if it.get("radialDistortion3") else 0.0  # type: ignore[union-attr]
        dist = np.array([k1, k2, p1, p2, k3]) / s
        skew = float(it.get("skew", "0") or 0)  # type: ignore[union-attr]
        if skew:
            _warn(f"{where}: <intrinsic> skew={skew:g} is ignored (Pose2Sim ignores it too)")
        rot = cam.get("viewrotation", "0")
        if rot not in ("0", "", None):
            _warn(f"{where}: viewrotation={rot}: humim reads the calibration in the sensor's orientation; "
                  "a video exported rotated will not match it")
        tr = cam.find("transform")
        M = np.array([[_attr(tr, f"r{r}{c}", where, "transform") for c in (1, 2, 3)] for r in (1, 2, 3)])
        centre = np.array([_attr(tr, a, where, "transform") for a in "xyz"]) * scale
        R = QUALISYS_TO_OPENCV @ M
        if abs(float(np.linalg.det(M)) - 1.0) > 1e-3 or float(np.abs(M @ M.T - np.eye(3)).max()) > 1e-3:
            raise ClipError(f"{where}: <transform> r11..r33 is not a rotation matrix")
        cameras[name] = CameraCalibration(name=name, K=K, dist=dist, model="opencv", R=R, t=-R @ centre,
                                          size=(int(w), int(h)), key=cam.get("serial") or str(i))
    if skipped:
        _warn(f"{path}: camera(s) {', '.join(skipped)} have no <fov_video> (marker-only cameras): left out")
    notes = ("focal lengths and principal point are in 1/64 px: divided by 64; the principal point then minus "
             "the fov_video left/top offset; size = fov_video right - left + 1, bottom - top + 1",
             "distortion k1 k2 p1 p2 k3 divided by 64 too (as Pose2Sim reads it)",
             f"transform r11..r33 read by rows = world -> camera rotation; x y z = camera centre in {units}; "
             "then a rotation of pi about x to OpenCV axes")
    return Calibration(path, "Qualisys .qca.txt", cameras, units, notes)


# ----------------------------------------------------------------------------------- lens model fitting
def _distort_points(K: np.ndarray, dist: np.ndarray, model: str, xy: np.ndarray) -> np.ndarray:
    """Pixels (n, 2) of normalised undistorted points (n, 2) through the lens model, exactly (cv2)."""
    pts = np.c_[xy, np.ones(len(xy))].reshape(-1, 1, 3)
    zero = np.zeros(3)
    if model == "fisheye":
        out = cv2.fisheye.projectPoints(pts, zero, zero, K, dist.reshape(4, 1))[0]
    else:
        out = cv2.projectPoints(pts, zero, zero, K, dist)[0]
    return out.reshape(-1, 2)


def _undistort_points(K: np.ndarray, dist: np.ndarray, model: str, px: np.ndarray) -> np.ndarray:
    """Normalised undistorted points (n, 2) of pixels (n, 2) (iterative, approximate for strong lenses)."""
    p = px.reshape(-1, 1, 2).astype(float)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    if model == "fisheye":
        return cv2.fisheye.undistortPoints(p, K, dist.reshape(4, 1), criteria=crit).reshape(-1, 2)
    return cv2.undistortPoints(p, K, dist, None, None, criteria=crit).reshape(-1, 2)


def fit_brown_conrady(K: np.ndarray, dist: np.ndarray, model: str, size: tuple[int, int],
                      n: int = 33) -> tuple[np.ndarray, float]:
    """OpenCV ``[k1, k2, p1, p2, k3]`` that best reproduces another lens model over an image of ``size``.

    Samples an ``n`` x ``n`` grid of pixels over the whole image, takes their undistorted rays, and fits
    the five coefficients by linear least squares on the pixel positions the original model gives those
    rays (the Brown-Conrady model is linear in its coefficients). Returns them with the largest error [px]
    of humim's projection with them over the grid.
    """
    w, h = size
    u, v = np.meshgrid(np.linspace(-0.5, w - 0.5, n), np.linspace(-0.5, h - 0.5, n))
    xy = _undistort_points(K, dist, model, np.c_[u.ravel(), v.ravel()])
    xy = xy[np.all(np.isfinite(xy), axis=1)]
    target = _distort_points(K, dist, model, xy)  # exact pixels of those rays
    fx, fy, s, cx, cy = K[0, 0], K[1, 1], K[0, 1], K[0, 2], K[1, 2]
    yd = (target[:, 1] - cy) / fy
    xd = (target[:, 0] - cx - s * yd) / fx
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    # rows: x and y equations in pixels; columns k1, k2, p1, p2, k3
    Ax = np.c_[x * r2, x * r2**2, 2 * x * y, r2 + 2 * x * x, x * r2**3] * fx
    Ay = np.c_[y * r2, y * r2**2, r2 + 2 * y * y, 2 * x * y, y * r2**3] * fy
    A = np.r_[Ax, Ay]
    b = np.r_[(xd - x) * fx, (yd - y) * fy]
    coef = np.linalg.lstsq(A, b, rcond=None)[0]
    cam = Camera(K, np.eye(3), np.zeros(3), w, h, coef)
    got = cam.project_camera(np.c_[xy, np.ones(len(xy))])
    err = float(np.max(np.linalg.norm(got - target, axis=1))) if len(xy) else math.inf
    return coef, err


# ----------------------------------------------------------------------------------- cameras and scenes
def to_camera(cam: CameraCalibration, source: str | Path, size: tuple[int, int] | None = None) -> Camera:
    """humim's :class:`~humim.camera.Camera` for a calibrated camera, for a video of ``size`` (width, height).

    ``size`` is needed when the file gives none; when it differs from the calibrated size, the camera is
    fitted to it: up to :data:`CROP_TOLERANCE_PX` per side is taken as the same image cropped (or padded) at
    its right/bottom edge (intrinsics kept), a size of the same aspect ratio as the image scaled; both warn.
    A lens model humim cannot represent exactly is fitted (:func:`fit_brown_conrady`): refused beyond
    :data:`FIT_TOLERANCE_PX`, warned beyond :data:`FIT_SILENT_PX`.

    Raises:
        ClipError: naming ``source``, the camera and the field at fault.
    """
    where = f"{source}: camera {cam.name!r}"
    if not cam.posed:
        raise ClipError(f"{where} has no pose (rvec/tvec, R/T or rotation/translation): a scene needs where the "
                        "camera is in the world (x_cam = R x_world + t, the pose cv2.solvePnP gives)")
    native = cam.size or size
    if native is None:
        raise ClipError(f"{where}: the file gives no image size: pass the video's (--width W --height H)")
    try:
        dist, err = cam.opencv_distortion(native)
    except InvalidParameter as e:  # a malformed K
        raise ClipError(f"{where}: {e}") from e
    label = "fisheye (k1..k4)" if cam.model == "fisheye" else f"{cam.dist.size}-coefficient OpenCV"
    if err > FIT_TOLERANCE_PX:
        raise ClipError(f"{where}: its {label} lens model is not representable by humim's [k1, k2, p1, p2, k3]: "
                        f"the best fit is off by {err:.1f} px in the image (at most {FIT_TOLERANCE_PX:g} px is "
                        "accepted); undistort the video first (cv2.undistort) and use the camera without distortion")
    if err > FIT_SILENT_PX:
        _warn(f"{where}: {label} lens model approximated by [k1, k2, p1, p2, k3] = "
              f"{np.array2string(dist, precision=4)} (off by at most {err:.2f} px in the image)")
    try:
        camera = Camera(cam.K, cam.R, cam.t, native[0], native[1], dist)  # type: ignore[arg-type]
    except InvalidParameter as e:
        raise ClipError(f"{where}: {e}") from e
    if size is None or tuple(size) == tuple(native):
        return camera
    return fit_to_size(camera, (int(size[0]), int(size[1])), where)


def fit_to_size(camera: Camera, size: tuple[int, int], where: str) -> Camera:
    """``camera`` for a video of ``size`` (width, height) [px]: cropped or scaled (see :func:`to_camera`)."""
    (w0, h0), (w, h) = (camera.width, camera.height), size
    if abs(w - w0) <= CROP_TOLERANCE_PX and abs(h - h0) <= CROP_TOLERANCE_PX:
        _warn(f"{where} was calibrated at {w0}x{h0} px but the video is {w}x{h}: taken as the same image "
              "cropped or padded at its right/bottom edge (codec padding), intrinsics kept")
        return dataclasses.replace(camera, width=w, height=h)
    sx, sy = w / w0, h / h0
    if abs(sx - sy) * max(w0, h0) <= 1.0:
        _warn(f"{where} was calibrated at {w0}x{h0} px but the video is {w}x{h}: intrinsics scaled by {sx:.4g}")
        return dataclasses.replace(camera.scaled(sx), width=w, height=h)
    raise ClipError(f"{where} was calibrated at {w0}x{h0} px but the video is {w}x{h} (another aspect ratio: "
                    "neither a crop nor a scaling of the calibrated image)")


def pick_camera(names: Sequence[str], name: str | None, source: str | Path, video: str | Path | None = None) -> str:
    """The camera called ``name``; without one, the only camera or the one the video's file name names
    (``cam01.mp4``, ``cam01_trial.mp4`` -> ``cam01``). ClipError listing the cameras otherwise."""
    listing = ", ".join(names)
    if name is not None:
        if name in names:
            return name
        lower = {n.lower(): n for n in names}
        if name.lower() in lower:
            return lower[name.lower()]
        raise ClipError(f"{source}: no camera {name!r}; cameras: {listing}")
    if len(names) == 1:
        return names[0]
    if video is not None:
        stem = Path(video).name.split(".")[0].lower()
        hits = [n for n in names if n.lower() == stem]
        hits = hits or [n for n in names if re.search(rf"(?<![a-z0-9]){re.escape(n.lower())}(?![a-z0-9])", stem)]
        if len(hits) == 1:
            return hits[0]
    raise ClipError(f"{source} holds {len(names)} cameras ({listing}): pick one, e.g. --camera {source}:{names[0]}")


def scene_from_calibration(calib: Calibration, camera: str | None = None, size: tuple[int, int] | None = None,
                           *, video: str | Path | None = None) -> dict[str, Any]:
    """The camera part of a scene.json: ``{"camera": {...}}`` for one camera (``camera`` named, or picked
    from ``video``'s name, or the file's only one), else ``{"cameras": {name: {...}}}`` for all of them.
    ``size`` is the video's (width, height) (see :func:`to_camera`)."""
    if camera is not None or len(calib.cameras) == 1 or video is not None:
        cam = calib.get(camera, video=video)
        return {"camera": to_camera(cam, calib.path, size).to_json()}
    return {"cameras": {n: to_camera(c, calib.path, size).to_json() for n, c in calib.cameras.items()}}


def select_camera(scene: dict[str, Any], camera: str | None, source: str | Path,
                  video: str | Path | None = None) -> dict[str, Any]:
    """A scene.json with ``"cameras"`` (several cameras) reduced to the one camera ``"camera"`` tracking uses."""
    cams = scene.get("cameras")
    if cams is None:
        if camera is not None:
            raise ClipError(f"{source} holds one camera ('camera'), not several to pick {camera!r} from")
        return scene
    if not isinstance(cams, dict) or not cams:
        raise ClipError(f"{source}: 'cameras' must be an object name -> camera, got {cams!r}")
    if "camera" in scene and camera is None:
        return {k: v for k, v in scene.items() if k != "cameras"}
    name = pick_camera(list(cams), camera, source, video)
    out = {k: v for k, v in scene.items() if k != "cameras"}
    out["camera"] = cams[name]
    return out


def split_camera_arg(value: str | Path) -> tuple[Path, str | None]:
    """``FILE`` or ``FILE:NAME`` (a camera of a calibration holding several) -> (path, name or None)."""
    s = str(value)
    if Path(s).exists() or ":" not in s:
        return Path(s), None
    head, _, name = s.rpartition(":")
    if head and name and "/" not in name and "\\" not in name:
        return Path(head), name
    return Path(s), None


def calibration_scene(path: str | Path, camera: str | None, *, video: str | Path | None,
                      size: tuple[int, int] | None) -> dict[str, Any]:
    """The ``{"camera": ...}`` scene of one camera of a calibration file, for ``video`` of frame ``size``:
    the hook through which ``load_clip(video, scene=FILE)`` and ``humim track --camera FILE[:NAME]`` read them."""
    calib = read_calibration(path)
    return scene_from_calibration(calib, calib.get(camera, video=video).name, size)


# ---------------------------------------------------------------------------------------------- display
def _fit_text(cam: CameraCalibration, size: tuple[int, int]) -> str:
    """`` = [...] (exact)`` / ``(fitted, off by at most E px)`` for :func:`describe`."""
    try:
        d5, err = cam.opencv_distortion(size)
    except InvalidParameter as e:  # a malformed K
        return f": none ({e})"
    fit = "exact" if err == 0.0 else f"fitted, off by at most {err:.3g} px" + \
        (f", more than {FIT_TOLERANCE_PX:g} px: refused" if err > FIT_TOLERANCE_PX else "")
    return f" = {np.array2string(d5, precision=6)} ({fit})"


def describe(calib: Calibration, size: tuple[int, int] | None = None) -> str:
    """What was read, for ``humim calib show``: per camera its size, focal length, field of view, centre in
    the world and distortion (the file's and humim's [k1, k2, p1, p2, k3] with the fit error)."""
    n = len(calib.cameras)
    lines = [f"{calib.path}: {calib.kind}, {n} camera{'s' if n != 1 else ''}, translations read in {calib.units}"]
    lines.extend(f"  note: {note}" for note in calib.notes)
    for cam in calib.cameras.values():
        K = cam.K
        wh = cam.size or size
        lines.append(f"  {cam.name}" + (f"  [{cam.key}]" if cam.key and cam.key != cam.name else ""))
        if wh is not None:
            fov_h = math.degrees(2 * math.atan(wh[0] / (2 * K[0, 0])))
            fov_v = math.degrees(2 * math.atan(wh[1] / (2 * K[1, 1])))
            given = "" if cam.size else " (not in the file: given)"
            lines.append(f"    size {wh[0]}x{wh[1]} px{given}, field of view {fov_h:.1f} x {fov_v:.1f} deg")
        else:
            lines.append("    size: not in the file (pass --width/--height)")
        lines.append(f"    focal fx {K[0, 0]:.2f}, fy {K[1, 1]:.2f} px; principal point ({K[0, 2]:.2f}, "
                     f"{K[1, 2]:.2f}) px" + (f"; skew {K[0, 1]:.3g}" if K[0, 1] else ""))
        if cam.posed:
            c, axis = np.round(cam.center, 3) + 0.0, np.round(cam.R[2], 2) + 0.0  # type: ignore[index]  # no "-0.000"
            lines.append(f"    centre in world ({c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f}) m, looking along "  # type: ignore[index]
                         f"({axis[0]:.2f}, {axis[1]:.2f}, {axis[2]:.2f})")
        else:
            lines.append("    pose: none in the file (a scene needs one)")
        label = "fisheye k1..k4" if cam.model == "fisheye" else f"OpenCV, {cam.dist.size} coefficients"
        lines.append(f"    distortion ({label}): {np.array2string(cam.dist, precision=6) if cam.dist.size else 'none'}")
        if wh is not None:
            lines.append(f"    humim [k1, k2, p1, p2, k3]{_fit_text(cam, wh)}")
        lines.extend(f"    note: {note}" for note in cam.notes)
    return "\n".join(lines)
