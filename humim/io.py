"""Video in and out, and the clip folder contract (docs/clip-format.md).

* :func:`open_video` reads a video file (``.mp4``/``.avi``/... through ``cv2.VideoCapture``) or a
  folder of PNG/JPEG frames (in natural name order: frame_2 before frame_10) as BGR ``uint8`` images;
  16-bit PNGs are scaled to 8 bits over the full range (x 255/65535).
* :class:`VideoWriter` writes BGR ``uint8`` frames (mp4v for ``.mp4``, MJPG for ``.avi``).
* :func:`load_clip` reads and validates a clip folder into a :class:`Clip`.

Every malformed input raises :class:`~humim.exceptions.ClipError` naming the file and the field or
frame at fault.
"""

from __future__ import annotations

import difflib
import json
import math
import re
import warnings
import zipfile
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .calib import calibration_scene, is_calibration, pick_camera, select_camera, split_camera_arg
from .camera import CAMERA_FIELDS, Camera
from .exceptions import ClipError, HumimError, HumimWarning, InvalidFrame, InvalidParameter
from .skeleton import DEFAULT_END_EFFECTORS, DEFAULT_REST, DEFAULT_URDF, FULL_BODY_URDF, ROOT_JOINTS, Skeleton

#: File suffixes read from a folder of frames.
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")
#: Video file names looked for in a clip folder, in order.
VIDEO_NAMES = ("video.mp4", "video.avi", "video.mov", "video.mkv", "frames")
#: Codec per video suffix for :class:`VideoWriter`.
FOURCC = {".mp4": "mp4v", ".avi": "MJPG", ".mov": "mp4v", ".mkv": "MJPG"}
#: Top-level fields of scene.json (docs/clip-format.md); others are warned about.
SCENE_FIELDS = ("camera", "fps", "urdf", "end_effectors", "locked_joints", "keypoints", "root", "package_path",
                "floor")
#: Field of view [deg] along the image's longer side that a plain video's camera is given when nothing says
#: otherwise: a laptop or USB webcam's (typically 55-78 deg horizontally) and a phone's main camera (about
#: 63-70 deg along its long side) are near it. A portrait video (taller than wide) thus gets about 36 deg
#: horizontally.
DEFAULT_HFOV = 60.0
#: The 2-D detections a clip folder may hold (docs/clip-format.md).
KEYPOINTS2D = "keypoints2d.npz"
#: A first frame whose brightest value is below this [grey level, 0-255] is warned about (too dark to track).
DARK_MAX = 32


def natural_key(name: str) -> tuple[tuple[tuple[str, int], ...], str]:
    """Sort key comparing runs of digits as numbers: ``frame_2`` before ``frame_10`` (ties: by name)."""
    parts = re.split(r"(\d+)", name)  # text, digits, text, ..., text
    numbers = [int(n) for n in parts[1::2]] + [-1]
    return tuple(zip(parts[0::2], numbers, strict=True)), name


def read_image(path: Path) -> tuple[np.ndarray, int] | None:
    """A PNG/JPEG/BMP as BGR uint8 (H, W, 3) and its stored bit depth (8 or 16); None when undecodable.

    Grey images become 3 channels, alpha is dropped; 16-bit images are scaled by 255/65535 (the same
    for every image, so frames and background stay comparable).
    """
    img = cv2.imread(str(path), cv2.IMREAD_ANYDEPTH | cv2.IMREAD_ANYCOLOR)
    if img is None:
        return None
    bits = 8 * img.dtype.itemsize
    if img.dtype == np.uint16:
        img = cv2.convertScaleAbs(img, alpha=255.0 / 65535.0)
    elif img.dtype != np.uint8:
        raise ClipError(f"{path}: unsupported pixel type {img.dtype} (use 8- or 16-bit PNG/JPEG)")
    if img.ndim == 2 or img.shape[2] == 1:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    elif img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    return img, bits


_warned: set[str] = set()


def _warn_once(message: str, stacklevel: int) -> None:
    """HumimWarning with ``message``, once per process (a clip's video is opened several times per run)."""
    if message not in _warned:
        _warned.add(message)
        warnings.warn(message, HumimWarning, stacklevel=stacklevel + 1)


def warn_unknown_fields(data: Mapping[str, Any], known: tuple[str, ...], where: str) -> None:
    """HumimWarning for each key of ``data`` not in ``known`` (ignored, not refused), suggesting the closest one."""
    lower = {k.lower(): k for k in known}
    for key in data:
        if key in known:
            continue
        k = str(key).lower()
        close = [lower[c] for c in difflib.get_close_matches(k, lower, n=1)]
        close = close or [v for c, v in lower.items() if len(c) > 2 and (k.startswith(c) or c.startswith(k))]
        hint = f"; did you mean {close[0]!r}?" if close else f"; known fields: {', '.join(known)}"
        _warn_once(f"{where}: unknown field {key!r} is ignored{hint}", stacklevel=3)


# ---------------------------------------------------------------------------------------------- reading
class VideoReader:
    """Frames of a video file or of a folder of images, as BGR uint8 (H, W, 3) arrays.

    Iterating yields ``(index, image)``. A frame that cannot be decoded before the expected
    frame count raises :class:`ClipError` naming the file and frame index (a truncated or corrupt
    video is never a silent early stop).
    """

    def __init__(self, path: str | Path, *, fps: float | None = None) -> None:
        self.path = Path(path)
        self._cap: cv2.VideoCapture | None = None
        self._files: list[Path] | None = None
        self._bits = 8
        self._dark_checked = False
        if self.path.is_dir():
            files = sorted((p for p in self.path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES),
                           key=lambda p: natural_key(p.name))
            if not files:
                raise ClipError(f"{self.path}: folder holds no frames ({'/'.join(IMAGE_SUFFIXES)})")
            self._files = files
            first = self._read_file(0)
            self._size = (first.shape[1], first.shape[0])
            self._warn_if_dark(first, files[0], self._bits)
            self._count = len(files)
            self._fps = float(fps) if fps else 0.0
        elif self.path.is_file():
            cap = cv2.VideoCapture(str(self.path))
            if not cap.isOpened():
                raise ClipError(f"{self.path}: OpenCV cannot open this video (unknown format or corrupt file)")
            w = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
            h = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
            if w <= 0 or h <= 0:
                cap.release()
                raise ClipError(f"{self.path}: video reports no frame size")
            self._cap = cap
            self._size = (w, h)
            n = cap.get(cv2.CAP_PROP_FRAME_COUNT)
            self._count = int(n) if math.isfinite(n) and n > 0 else 0
            f = cap.get(cv2.CAP_PROP_FPS)
            self._fps = float(fps) if fps else (float(f) if math.isfinite(f) and f > 0 else 0.0)
        else:
            raise ClipError(f"video not found: {self.path}")

    # ------------------------------------------------------------------ properties
    @property
    def size(self) -> tuple[int, int]:
        """(width, height) of the frames [px]."""
        return self._size

    @property
    def fps(self) -> float:
        """Frames per second as stored in the file (0.0 when unknown, e.g. a folder of frames)."""
        return self._fps

    def __len__(self) -> int:
        """Frame count (from the container header for video files: best effort)."""
        return self._count

    def __enter__(self) -> VideoReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Release the video file."""
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    # ------------------------------------------------------------------ frames
    def _read_file(self, i: int) -> np.ndarray:
        assert self._files is not None
        p = self._files[i]
        got = read_image(p)
        if got is None:
            raise ClipError(f"{p}: frame {i} cannot be decoded (corrupt or not an image)")
        img, self._bits = got
        return img

    def _warn_if_dark(self, img: np.ndarray, where: Path, bits: int) -> None:
        """Warn once when the first frame is nearly black (max below DARK_MAX of 255)."""
        self._dark_checked = True
        top = int(img.max())
        if top < DARK_MAX:
            hint = "12-bit data in a 16-bit PNG? scale it to the full 16-bit range" if bits == 16 else \
                "underexposed video?"
            _warn_once(f"{where}: frame 0 is nearly black (max value {top} of 255 after conversion to 8 bits): "
                       f"{hint}", stacklevel=3)

    def _check(self, img: np.ndarray, i: int, where: Path) -> np.ndarray:
        if img.ndim == 2:
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        if (img.shape[1], img.shape[0]) != self._size:
            raise ClipError(
                f"{where}: frame {i} has size {img.shape[1]}x{img.shape[0]}, expected {self._size[0]}x{self._size[1]}"
            )
        return img

    def __iter__(self) -> Iterator[tuple[int, np.ndarray]]:
        if self._files is not None:
            for i in range(len(self._files)):
                yield i, self._check(self._read_file(i), i, self._files[i])
            return
        if self._cap is None:
            raise ClipError(f"{self.path}: reader is closed")
        self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
        i = 0
        while True:
            ok, img = self._cap.read()
            if not ok or img is None:
                if i < self._count:
                    raise ClipError(
                        f"{self.path}: frame {i} cannot be decoded (the header announces "
                        f"{self._count} frames: truncated or corrupt video)"
                    )
                break
            if i == 0 and not self._dark_checked:
                self._warn_if_dark(img, self.path, 8)
            yield i, self._check(img, i, self.path)
            i += 1
        if i == 0:
            raise ClipError(f"{self.path}: video holds no decodable frame")
        self._count = max(self._count, i)

    def read_all(self, max_frames: int | None = None) -> np.ndarray:
        """All frames (or the first ``max_frames``) as one (T, H, W, 3) uint8 array."""
        frames = []
        for i, img in self:
            if max_frames is not None and i >= max_frames:
                break
            frames.append(img)
        if not frames:
            raise ClipError(f"{self.path}: no frames")
        return np.stack(frames)


def open_video(path: str | Path, *, fps: float | None = None) -> VideoReader:
    """Open a video file or a folder of PNG/JPEG frames (``fps`` overrides the stored rate)."""
    return VideoReader(path, fps=fps)


# ---------------------------------------------------------------------------------------------- writing
class VideoWriter:
    """Write BGR uint8 frames of a fixed size to a video file (context manager).

    The codec follows the suffix: ``mp4v`` for ``.mp4``/``.mov``, ``MJPG`` for ``.avi``/``.mkv``.
    These codecs need an even width and height (they drop an odd last row or column): an odd-sized
    frame is written padded by one replicated row/column instead (:attr:`coded_size`), so no pixel
    is lost. A folder path (no suffix) writes numbered PNG frames of the exact size instead.
    """

    def __init__(self, path: str | Path, fps: float, size: tuple[int, int]) -> None:
        self.path = Path(path)
        self.size = (int(size[0]), int(size[1]))
        self.fps = float(fps)
        if not (self.fps > 0 and math.isfinite(self.fps)):
            raise InvalidParameter(f"VideoWriter {self.path}: fps must be positive, got {fps}")
        if self.size[0] <= 0 or self.size[1] <= 0:
            raise InvalidParameter(f"VideoWriter {self.path}: bad frame size {size}")
        self.count = 0
        self.coded_size = self.size  #: size of the frames in the file [px]
        self._writer: cv2.VideoWriter | None = None
        suffix = self.path.suffix.lower()
        if suffix == "":
            self.path.mkdir(parents=True, exist_ok=True)
            return
        if suffix not in FOURCC:
            raise ClipError(f"{self.path}: unsupported video suffix {suffix!r}; use one of {sorted(FOURCC)}")
        if not self.path.parent.is_dir():
            raise ClipError(f"{self.path}: folder {self.path.parent} does not exist")
        self.coded_size = (self.size[0] + self.size[0] % 2, self.size[1] + self.size[1] % 2)
        w = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*FOURCC[suffix]), self.fps, self.coded_size)
        if not w.isOpened():
            raise ClipError(
                f"{self.path}: OpenCV cannot open a {FOURCC[suffix]} video writer "
                f"(codec missing from this OpenCV build, or the file is not writable)"
            )
        self._writer = w

    def write(self, img: np.ndarray) -> None:
        """Append one BGR uint8 (H, W, 3) frame."""
        if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
            raise InvalidParameter(f"{self.path}: frames must be uint8 (H, W, 3), got {img.dtype} {img.shape}")
        if (img.shape[1], img.shape[0]) != self.size:
            raise InvalidParameter(
                f"{self.path}: frame {self.count} is {img.shape[1]}x{img.shape[0]}, "
                f"writer expects {self.size[0]}x{self.size[1]}"
            )
        if self._writer is not None:
            dw, dh = self.coded_size[0] - self.size[0], self.coded_size[1] - self.size[1]
            if dw or dh:
                img = cv2.copyMakeBorder(img, 0, dh, 0, dw, cv2.BORDER_REPLICATE)
            self._writer.write(np.ascontiguousarray(img))
        else:
            cv2.imwrite(str(self.path / f"{self.count:06d}.png"), img)
        self.count += 1

    def close(self) -> None:
        """Finish the file."""
        if self._writer is not None:
            self._writer.release()
            self._writer = None

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------------------------------------- clips
@dataclass
class Truth:
    """Ground truth of a synthetic clip (``truth.npz``).

    Attributes:
        joint_names: names of the columns of ``q`` (empty for a truth of keypoints only).
        q: (T, nq) joint values [rad or m].
        keypoint_names: names of the rows of ``keypoints``.
        keypoints: (T, k, 3) world positions [m].
        silhouettes: optional (T, H, ceil(W / 8)) uint8, the body masks bit-packed along the rows
            (``np.packbits(mask, axis=1)``); :meth:`silhouette` unpacks one. Extra array of humim's
            synthetic clips, not required by the contract.
        width: W of the silhouettes [px] (0 without them).
        frame: (T,) video frame index of each row (``arange(T)`` unless the file has ``frame``).
        path: the file read, if any.
    """

    joint_names: list[str]
    q: np.ndarray
    keypoint_names: list[str]
    keypoints: np.ndarray
    silhouettes: np.ndarray | None = None
    width: int = 0
    frame: np.ndarray | None = None
    path: Path | None = None

    def __post_init__(self) -> None:
        if self.frame is None:
            self.frame = np.arange(len(self.keypoints), dtype=np.int64)

    def silhouette(self, i: int) -> np.ndarray:
        """Body mask (H, W) bool of row i (pixel centre inside the rendered body)."""
        if self.silhouettes is None:
            raise ClipError("this truth.npz has no 'silhouettes'")
        return np.unpackbits(self.silhouettes[i], axis=1, count=self.width).astype(bool)

    def keypoint(self, name: str) -> np.ndarray:
        """(T, 3) trajectory of one keypoint [m, world]."""
        try:
            return self.keypoints[:, self.keypoint_names.index(name)]
        except ValueError:
            raise InvalidFrame(name, self.keypoint_names, what="keypoint") from None

    def joint(self, name: str) -> np.ndarray:
        """(T,) trajectory of one joint."""
        try:
            return self.q[:, self.joint_names.index(name)]
        except ValueError:
            raise InvalidFrame(name, self.joint_names, what="joint") from None


def load_truth(path: str | Path) -> Truth:
    """Read a ``truth.npz``: ``keypoint_names``, ``keypoints`` (T, k, 3) [m, world]; ``joint_names``
    and ``q`` (T, nq) together or not at all; optional ``frame`` (T,) frame indices and humim's
    ``silhouettes``. ClipError naming the file and the array at fault."""
    path = Path(path)
    if not path.is_file():
        raise ClipError(f"no ground truth: {path} does not exist (only synthetic clips have truth.npz)")
    if not zipfile.is_zipfile(path):  # np.load would take it for a pickle and say so
        raise ClipError(f"{path}: cannot be read as a .npz (not a NumPy zip archive: corrupt, truncated or "
                        "another format)")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as e:  # noqa: BLE001 - zipfile/pickle/OS errors all mean "unreadable"
        raise ClipError(f"{path}: cannot be read as a .npz ({e})") from e
    missing = [k for k in ("keypoint_names", "keypoints") if k not in arrays]
    if missing:
        raise ClipError(f"{path}: missing array(s) {missing}; has {sorted(arrays)}")

    def numeric(name: str) -> np.ndarray:
        try:
            return np.asarray(arrays[name], dtype=float)
        except (TypeError, ValueError) as e:
            raise ClipError(f"{path}: '{name}' is not numeric ({e})") from None

    kp = numeric("keypoints")
    kn = [str(n) for n in np.atleast_1d(arrays["keypoint_names"])]
    if kp.ndim != 3 or kp.shape[1:] != (len(kn), 3):
        raise ClipError(f"{path}: 'keypoints' must have shape (frames, {len(kn)}, 3) to match 'keypoint_names', "
                        f"got {kp.shape}")
    T = kp.shape[0]
    if "q" in arrays or "joint_names" in arrays:
        if "q" not in arrays or "joint_names" not in arrays:
            raise ClipError(f"{path}: 'q' and 'joint_names' must come together; has {sorted(arrays)}")
        q = numeric("q")
        jn = [str(n) for n in np.atleast_1d(arrays["joint_names"])]
        if q.ndim != 2 or q.shape != (T, len(jn)):
            raise ClipError(f"{path}: 'q' must have shape ({T}, {len(jn)}) to match 'keypoints' and 'joint_names', "
                            f"got {q.shape}")
    else:
        q, jn = np.zeros((T, 0)), []
    frame = None
    if "frame" in arrays:
        frame = np.asarray(arrays["frame"]).ravel()
        if frame.shape != (T,) or not np.issubdtype(frame.dtype, np.integer):
            raise ClipError(f"{path}: 'frame' must be ({T},) integer frame indices, got {frame.dtype} {frame.shape}")
        frame = frame.astype(np.int64)
    sil = arrays.get("silhouettes")
    sil_w = int(arrays["silhouette_width"]) if "silhouette_width" in arrays else 0
    if sil is not None:
        sil = np.asarray(sil, dtype=np.uint8)
        if sil.ndim != 3 or sil.shape[0] != T or sil_w <= 0:
            raise ClipError(f"{path}: 'silhouettes' must have shape ({T}, H, W/8) with 'silhouette_width'")
    return Truth(jn, q, kn, kp, sil, sil_w, frame, path)


def save_truth(path: str | Path, truth: Truth) -> None:
    """Write a ``truth.npz``."""
    np.savez_compressed(
        path,
        joint_names=np.array(truth.joint_names),
        q=truth.q,
        keypoint_names=np.array(truth.keypoint_names),
        keypoints=truth.keypoints,
        **({} if np.array_equal(truth.frame, np.arange(len(truth.keypoints))) else {"frame": truth.frame}),
        **(
            {"silhouettes": truth.silhouettes, "silhouette_width": np.array(truth.width)}
            if truth.silhouettes is not None
            else {}
        ),
    )


def read_json(path: Path) -> dict[str, Any]:
    """A JSON object from a file; ClipError naming the file (and line) when unreadable or not an object."""
    try:
        data = json.loads(path.read_text())
    except OSError as e:
        raise ClipError(f"{path}: cannot read ({e})") from e
    except json.JSONDecodeError as e:
        raise ClipError(f"{path}: invalid JSON at line {e.lineno} column {e.colno}: {e.msg}") from e
    if not isinstance(data, dict):
        raise ClipError(f"{path}: top level must be a JSON object")
    return data


def read_scene(path: Path, camera: str | None = None, video: Path | None = None) -> dict[str, Any]:
    """scene.json, or a calibration file (OpenCV, Pose2Sim/anipose TOML, Qualisys: :mod:`humim.calib`) turned
    into one for ``video`` (its frame size fits the camera, its name picks one of several); ``camera`` names the
    camera to use of a calibration or of a scene.json with ``"cameras"``."""
    if is_calibration(path):
        size = None
        if video is not None:
            with open_video(video) as reader:
                size = reader.size
        return calibration_scene(path, camera, video=video, size=size)
    return select_camera(read_json(path), camera, path, video)


def _str_map(value: Any, path: Path, name: str) -> dict[str, str]:
    if not isinstance(value, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in value.items()):
        raise ClipError(f"{path}: {name!r} must be an object name -> frame name, got {value!r}")
    return dict(value)


def find_video(folder: Path) -> Path:
    """The clip's video: ``video.mp4``, ``video.avi`` (or another ``video.*``) or ``frames/``."""
    for name in VIDEO_NAMES:
        p = folder / name
        if p.exists():
            return p
    others = sorted(p for p in folder.glob("video.*") if p.is_file())
    if others:
        return others[0]
    raise ClipError(f"{folder}: no video (looked for {', '.join(VIDEO_NAMES)})")


def scene_cameras(path: Path) -> list[str]:
    """The camera names of a scene.json with ``"cameras"`` (a multi-camera clip), in file order; [] for a
    scene.json with one ``"camera"``, a calibration file, or a file that is not there (its reader reports it)."""
    if not path.is_file() or is_calibration(path):
        return []
    cams = read_json(path).get("cameras")
    if cams is None:
        return []
    if not isinstance(cams, dict) or not cams:
        raise ClipError(f"{path}: 'cameras' must be an object name -> camera, got {cams!r}")
    return [str(n) for n in cams]


def find_view_video(folder: Path, name: str) -> Path:
    """Camera ``name``'s video of a multi-camera clip: ``videos/<name>.mp4`` (or another suffix) or
    ``frames/<name>/``."""
    for p in [*(folder / "videos" / f"{name}{ext}" for ext in (".mp4", ".avi", ".mov", ".mkv")),
              folder / "frames" / name]:
        if p.exists():
            return p
    others = sorted(p for p in (folder / "videos").glob(f"{name}.*") if p.is_file()) \
        if (folder / "videos").is_dir() else []
    if others:
        return others[0]
    raise ClipError(f"{folder}: no video of camera {name!r} (looked for videos/{name}.mp4 and frames/{name}/)")


def find_depth(folder: Path, camera: str | None = None) -> Path | None:
    """The depth images of a clip's camera: ``depth/<camera>/`` of a multi-camera clip, ``depth/`` of a
    single-camera one; None when there are none."""
    d = folder / "depth" if camera is None else folder / "depth" / camera
    if d.is_dir() and any(p.suffix.lower() == ".png" for p in d.iterdir()):
        return d
    return None


def load_views(folder: str | Path, views: list[str] | None = None, *, init: str | Path | None = None,
               validate: bool = True) -> list[Clip]:
    """The cameras of a multi-camera clip folder (scene.json ``"cameras"``, docs/clip-format.md), each a
    :class:`Clip` of its own video, background and depth (the same model, init.json, truth and fps).

    ``views``: camera names to load, in that order (default: all, in scene.json's order); a single-camera
    clip gives one. Frame counts that differ are warned about (the shortest video bounds the tracking).

    Raises:
        ClipError: naming the file and field at fault, or the camera that is not in scene.json.
    """
    folder = Path(folder)
    scene = folder / "scene.json"
    names = scene_cameras(scene) if folder.is_dir() else []
    if not names:
        if views and len(views) > 1:
            raise ClipError(f"{scene}: holds one camera ('camera'), not the {len(views)} asked for "
                            f"({', '.join(views)})")
        return [load_clip(folder, init=init, validate=validate)]
    chosen = [pick_camera(names, v, scene) for v in views] if views else names
    if len(set(chosen)) != len(chosen):
        raise ClipError(f"{scene}: a camera is named twice in {', '.join(chosen)}")
    clips = [load_clip(folder, scene=f"{scene}:{n}", init=init, validate=validate and i == 0)
             for i, n in enumerate(chosen)]
    counts = {c.camera_name: c.n_frames for c in clips}
    if len(set(counts.values())) > 1:
        _warn_once(f"{folder}: the cameras' videos hold different frame counts "
                   f"({', '.join(f'{n} {k}' for n, k in counts.items())}): tracked up to the shortest", stacklevel=2)
    return clips


class DepthReader:
    """Registered depth images of one camera: a folder of 16-bit PNGs (millimetres along the camera's z,
    0 = no reading), one per video frame in natural name order. ``reader[i]`` is frame i's depth as
    float32 metres (H, W), 0 where there is no reading. ClipError naming the file when one is not a 16-bit
    single-channel image of the camera's size."""

    def __init__(self, folder: str | Path, size: tuple[int, int]) -> None:
        self.folder = Path(folder)
        self.size = (int(size[0]), int(size[1]))
        if not self.folder.is_dir():
            raise ClipError(f"depth images not found: {self.folder}")
        self.files = sorted((p for p in self.folder.iterdir() if p.suffix.lower() == ".png"),
                            key=lambda p: natural_key(p.name))
        if not self.files:
            raise ClipError(f"{self.folder}: holds no depth images (16-bit PNG, millimetres)")

    def __len__(self) -> int:
        return len(self.files)

    def __getitem__(self, i: int) -> np.ndarray:
        if not 0 <= i < len(self.files):
            raise ClipError(f"{self.folder}: no depth image for frame {i} ({len(self.files)} images)")
        p = self.files[i]
        img = cv2.imread(str(p), cv2.IMREAD_ANYDEPTH | cv2.IMREAD_ANYCOLOR)
        if img is None:
            raise ClipError(f"{p}: depth image of frame {i} cannot be decoded")
        if img.dtype != np.uint16 or img.ndim != 2:
            raise ClipError(f"{p}: a depth image must be a single-channel 16-bit PNG of millimetres, got "
                            f"{img.dtype} with {1 if img.ndim == 2 else img.shape[2]} channel(s)")
        if (img.shape[1], img.shape[0]) != self.size:
            raise ClipError(f"{p}: depth image is {img.shape[1]}x{img.shape[0]}, its camera is "
                            f"{self.size[0]}x{self.size[1]} (depth must be registered to the colour camera)")
        return img.astype(np.float32) * np.float32(0.001)


@dataclass
class Clip:
    """A clip folder, validated (the file contract: docs/clip-format.md).

    Attributes:
        folder: the clip folder.
        video: path of ``video.mp4`` / ``video.avi`` or of the ``frames/`` folder.
        camera: the calibrated camera (world = the URDF's world frame).
        fps: frames per second (scene.json; falls back to the video's own rate).
        urdf: resolved URDF path (the default model when scene.json has no ``urdf``).
        end_effectors: role -> frame name.
        locked_joints: joints held at their init.json values (or neutral).
        keypoints: reported name -> frame, or None for the model's standard keypoints.
        init: ``{"joints": {name: value}, "end_effectors": {name: [x, y, z]}}`` (keys optional).
        background: empty-scene image (BGR uint8, camera size) or None when background.png is absent.
        truth: ground truth (synthetic clips) or None.
        n_frames: frame count reported by the video (best effort).
        scene_path, init_path: the scene.json and init.json read (init.json may not exist); scene_path
            is None for a plain video without one.
        root: scene.json ``root`` ("fixed" or "free"), or None when it does not say.
        camera_estimated: the camera is not calibrated: a plain video's camera of :data:`DEFAULT_HFOV`
            (or the field of view given), to be placed by the tracker.
        package_path: scene.json ``package_path``: folders searched for the URDF's ``package://`` meshes.
        floor: scene.json ``floor``: the height of the ground along the world's up axis [m] (e.g. 0 in a
            motion-capture lab whose origin is on the floor), or None when unknown.
        camera_name: the camera of a multi-camera clip (scene.json ``"cameras"``) this clip is, or None.
        views: every camera of a multi-camera clip, in scene.json's order ([] for one camera);
            :func:`load_views` loads them all.
        depth: the folder of this camera's registered depth images (``depth/`` or ``depth/<name>/``), or None.
    """

    folder: Path
    video: Path
    camera: Camera
    fps: float
    urdf: Path
    end_effectors: dict[str, str]
    locked_joints: list[str] = field(default_factory=list)
    keypoints: dict[str, str] | None = None
    init: dict[str, Any] = field(default_factory=dict)
    background: np.ndarray | None = field(default=None, repr=False)
    truth: Truth | None = field(default=None, repr=False)
    n_frames: int = 0
    scene_path: Path | None = None
    init_path: Path | None = None
    root: str | None = None
    floor: float | None = None
    camera_estimated: bool = False
    package_path: list[str] = field(default_factory=list)
    camera_name: str | None = None
    views: list[str] = field(default_factory=list)
    depth: Path | None = None
    _skeletons: dict[str, Skeleton] = field(default_factory=dict, repr=False, compare=False)

    def skeleton(self, root: str = "fixed") -> Skeleton:
        """A fresh Skeleton of the clip's URDF with its end-effectors, locked joints and keypoints;
        ``root``: "fixed" or "free" (:meth:`humim.skeleton.Skeleton.from_urdf`)."""
        if root not in self._skeletons:
            self._skeletons[root] = _build_skeleton(self, root)
        return self._skeletons[root].copy()

    @property
    def keypoints2d(self) -> Path | None:
        """The clip's 2-D detections file (``keypoints2d.npz`` beside the video), or None."""
        p = self.folder / KEYPOINTS2D
        return p if p.is_file() else None

    def frames(self) -> VideoReader:
        """A reader over the clip's video frames."""
        return open_video(self.video, fps=self.fps)

    def depth_frames(self) -> DepthReader:
        """A reader of the clip's registered depth images (ClipError when it has none)."""
        if self.depth is None:
            raise ClipError(f"{self.folder}: no depth images (depth/ or depth/<camera>/ of 16-bit PNG millimetres)")
        return DepthReader(self.depth, (self.camera.width, self.camera.height))

    def require_init(self) -> dict[str, Any]:
        """:attr:`init`, or ClipError when init.json does not exist (tracking needs the first-frame pose)."""
        path = self.init_path or self.folder / "init.json"
        if not path.is_file():
            raise ClipError(f"{path} does not exist: tracking needs the pose at the first frame, "
                            "{\"joints\": {name: angle}} and/or {\"end_effectors\": {name: [x, y, z]}}")
        return self.init

    def init_q(self) -> np.ndarray:
        """Joint vector of init.json ``joints`` (other joints at the rest pose)."""
        sk = self.skeleton()
        return sk.q_from_dict(self.init.get("joints", {}))

    def estimate_background(self, max_frames: int = 150) -> np.ndarray:
        """Per-pixel median of up to ``max_frames`` frames spread over the video (BGR uint8)."""
        with self.frames() as reader:
            n = len(reader)
            step = max(1, n // max_frames) if n else 1
            frames = [img for i, img in reader if i % step == 0][:max_frames]
        if not frames:
            raise ClipError(f"{self.video}: no frames to estimate a background from")
        return np.median(np.stack(frames), axis=0).astype(np.uint8)

    def background_or_estimate(self, max_frames: int = 150) -> np.ndarray:
        """background.png when present, else :meth:`estimate_background`."""
        return self.background if self.background is not None else self.estimate_background(max_frames)


def _build_skeleton(clip: Clip, root: str = "fixed") -> Skeleton:
    scene = clip.scene_path or clip.folder / "scene.json"
    init_path = clip.init_path or clip.folder / "init.json"
    joints = clip.init.get("joints", {})
    locked = {n: (float(joints[n]) if n in joints else None) for n in clip.locked_joints}
    default = clip.urdf.resolve() in (DEFAULT_URDF.resolve(), FULL_BODY_URDF.resolve())  # the bundled bodies
    try:
        sk = Skeleton.from_urdf(
            clip.urdf,
            end_effectors=clip.end_effectors,
            locked_joints=locked,
            keypoints=clip.keypoints,
            rest=DEFAULT_REST if default else None,
            root=root,
            package_dirs=clip.package_path,
        )
    except InvalidFrame as e:
        raise ClipError(f"{scene}: {e}") from e
    except HumimError as e:
        raise ClipError(f"{scene}: 'urdf' {clip.urdf}: {e}") from e
    for name in joints:
        if name in sk.locked_joints or (name in ROOT_JOINTS and root == "fixed"):
            continue  # a free root's joints in init.json are for a free root (a fixed one ignores them)
        try:
            sk.joint_index(name)
        except InvalidFrame as e:
            raise ClipError(f"{init_path}: 'joints': {e}") from e
    return sk


def _parse_init(path: Path) -> dict[str, Any]:
    if not path.exists():
        return {}
    data = read_json(path)
    unknown = sorted(set(data) - {"joints", "end_effectors"})
    if unknown:
        raise ClipError(f"{path}: unknown field(s) {unknown}; expected 'joints' and/or 'end_effectors'")
    out: dict[str, Any] = {}
    if "joints" in data:
        j = data["joints"]
        if not isinstance(j, dict):
            raise ClipError(f"{path}: 'joints' must be an object name -> angle")
        for k, v in j.items():
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ClipError(f"{path}: 'joints'.{k} must be a finite number, got {v!r}")
        out["joints"] = {str(k): float(v) for k, v in j.items()}
    if "end_effectors" in data:
        e = data["end_effectors"]
        if not isinstance(e, dict):
            raise ClipError(f"{path}: 'end_effectors' must be an object role -> [x, y, z]")
        ee = {}
        for k, v in e.items():
            ok = isinstance(v, list) and len(v) == 3 and all(
                isinstance(x, int | float) and not isinstance(x, bool) for x in v)
            a = np.asarray(v, dtype=float) if ok else None
            if a is None or not np.all(np.isfinite(a)):
                raise ClipError(f"{path}: 'end_effectors'.{k} must be [x, y, z] in metres, got {v!r}")
            ee[str(k)] = a
        out["end_effectors"] = ee
    return out


def load_clip(
    folder: str | Path,
    *,
    scene: str | Path | None = None,
    init: str | Path | None = None,
    validate: bool = True,
    hfov: float | None = None,
) -> Clip:
    """Read and validate a clip folder, or a plain video (with a scene.json or calibration, or nothing).

    Args:
        folder: the clip folder (video, scene.json, optional background.png, init.json, truth.npz,
            keypoints2d.npz), or a video file / folder of frames.
        scene: scene.json to use instead of the folder's, or a calibration file (:func:`read_scene`),
            with ``:NAME`` for one camera of several (``calib.toml:cam01``). A plain video (or a clip
            folder) without one gets an uncalibrated camera of field of view ``hfov`` (default
            :data:`DEFAULT_HFOV`), ``camera_estimated`` set: the tracker then places it.
        init: init.json to use instead of the folder's.
        validate: also load the URDF and check end-effectors, keypoints and init.json joint names.
        hfov: horizontal field of view [deg] of an uncalibrated camera (with a scene: refused).

    Raises:
        ClipError: naming the file and field at fault.
    """
    folder = Path(folder)
    plain_video: Path | None = None
    if folder.is_file():
        plain_video, folder = folder, folder.parent
    elif not folder.is_dir():
        raise ClipError(f"clip folder not found: {folder}")
    elif (
        scene is not None
        and not (folder / "scene.json").exists()
        and not any((folder / n).exists() for n in VIDEO_NAMES)
    ):
        plain_video = folder  # a folder of frames with an external scene.json
    scene_path, scene_camera = split_camera_arg(scene) if scene is not None else (folder / "scene.json", None)
    if scene is None and (plain_video is not None or not scene_path.is_file()):
        return _uncalibrated_clip(plain_video or find_video(folder), folder, init, hfov, validate)
    if hfov is not None:
        raise ClipError(f"{scene_path}: the camera is calibrated; --hfov applies to a video without a scene.json")
    if not scene_path.is_file():
        raise ClipError(f"scene file not found: {scene_path}")
    init_path = Path(init) if init is not None else folder / "init.json"
    if init is not None and not init_path.is_file():
        raise ClipError(f"init file not found: {init_path}")
    views = scene_cameras(scene_path) if plain_video is None else []
    camera_name = None
    if views:  # a multi-camera clip: one of its cameras (the first unless named), videos/<name>.mp4
        camera_name = pick_camera(views, scene_camera, scene_path) if scene_camera is not None else views[0]
        video = find_view_video(folder, camera_name)
    else:
        video = plain_video if plain_video is not None else find_video(folder)
    scene = read_scene(scene_path, camera_name or scene_camera, video)
    warn_unknown_fields(scene, SCENE_FIELDS, str(scene_path))
    if "camera" not in scene:
        raise ClipError(f"{scene_path}: missing field 'camera'")
    if isinstance(scene["camera"], dict):
        warn_unknown_fields(scene["camera"], CAMERA_FIELDS, f"{scene_path}: 'camera'")
    try:
        camera = Camera.from_json(scene["camera"])
        doubts = camera.plausibility()  # a focal length, principal point or lens no camera has
    except (ClipError, InvalidParameter) as e:
        raise ClipError(f"{scene_path}: 'camera': {e}") from e
    for doubt in doubts:
        _warn_once(f"{scene_path}: 'camera' {doubt}", stacklevel=2)
    reader = open_video(video)
    try:
        if reader.size != (camera.width, camera.height):
            raise ClipError(
                f"{video}: frames are {reader.size[0]}x{reader.size[1]} but {scene_path} 'camera' "
                f"says width x height = {camera.width}x{camera.height}"
            )
        n_frames, video_fps = len(reader), reader.fps
    finally:
        reader.close()
    if "fps" not in scene and not video_fps:
        raise ClipError(f"{scene_path}: 'fps' is missing and {video} does not store a frame rate; add \"fps\": F")
    fps = scene.get("fps", video_fps)
    if isinstance(fps, bool) or not isinstance(fps, int | float) or not (math.isfinite(fps) and fps > 0):
        raise ClipError(f"{scene_path}: 'fps' must be a positive number, got {scene.get('fps')!r}")
    if "urdf" in scene and scene["urdf"] is not None:
        if not isinstance(scene["urdf"], str):
            raise ClipError(f"{scene_path}: 'urdf' must be a path string, got {scene['urdf']!r}")
        urdf = Path(scene["urdf"])
        if not urdf.is_absolute():
            urdf = folder / urdf if (folder / urdf).is_file() else scene_path.parent / urdf
        if not urdf.is_file():
            raise ClipError(f"{scene_path}: 'urdf' file not found: {urdf}")
        urdf = urdf.resolve()
    else:
        urdf = DEFAULT_URDF
    is_default = urdf.resolve() == DEFAULT_URDF.resolve()
    if "end_effectors" in scene:
        ee = _str_map(scene["end_effectors"], scene_path, "end_effectors")
    elif is_default:
        ee = dict(DEFAULT_END_EFFECTORS)
    else:
        ee = {}
    locked = scene.get("locked_joints", [])
    if not isinstance(locked, list) or not all(isinstance(n, str) for n in locked):
        raise ClipError(f"{scene_path}: 'locked_joints' must be a list of joint names, got {locked!r}")
    keypoints = _str_map(scene["keypoints"], scene_path, "keypoints") if scene.get("keypoints") is not None else None
    root = scene.get("root")
    if root is not None and root not in ("fixed", "free"):
        raise ClipError(f"{scene_path}: 'root' must be \"fixed\" (a seated patient) or \"free\" (a standing or "
                        f"moving person), got {root!r}")
    package_path = scene.get("package_path", [])
    if isinstance(package_path, str):
        package_path = [package_path]
    if not isinstance(package_path, list) or not all(isinstance(d, str) for d in package_path):
        raise ClipError(f"{scene_path}: 'package_path' must be a folder or a list of folders, got {package_path!r}")
    package_path = [str(d if Path(d).is_absolute() else scene_path.parent / d) for d in package_path]
    floor = scene.get("floor")
    bad_floor = isinstance(floor, bool) or not isinstance(floor, int | float) or not math.isfinite(floor)
    if floor is not None and bad_floor:
        raise ClipError(f"{scene_path}: 'floor' must be the ground's height along the world's up axis [m], "
                        f"got {floor!r}")
    init = _parse_init(init_path)
    background = None
    bg_path = folder / "backgrounds" / f"{camera_name}.png" if camera_name is not None else folder / "background.png"
    if plain_video is None and bg_path.exists():
        got = read_image(bg_path)
        if got is None:
            raise ClipError(f"{bg_path}: cannot be decoded as an image")
        background = got[0]
        if (background.shape[1], background.shape[0]) != (camera.width, camera.height):
            raise ClipError(
                f"{bg_path}: image is {background.shape[1]}x{background.shape[0]} but {scene_path} "
                f"'camera' says {camera.width}x{camera.height}"
            )
    truth_path = folder / "truth.npz"
    truth = None
    if plain_video is None and truth_path.exists():
        try:
            truth = load_truth(truth_path)
        except ClipError as e:  # only `humim eval` needs the truth: tracking goes on without it
            _warn_once(f"{e}; the clip is used without its ground truth", stacklevel=2)
    clip = Clip(
        folder=folder,
        video=video,
        camera=camera,
        fps=float(fps),
        urdf=urdf,
        end_effectors=ee,
        locked_joints=list(locked),
        keypoints=keypoints,
        init=init,
        background=background,
        truth=truth,
        n_frames=n_frames,
        scene_path=scene_path,
        init_path=init_path,
        root=root,
        floor=None if floor is None else float(floor),
        package_path=package_path,
        camera_name=camera_name,
        views=views,
        depth=None if plain_video is not None else find_depth(folder, camera_name),
    )
    if validate:
        sk = clip.skeleton(root or "fixed")
        for role in init.get("end_effectors", {}):
            if role not in sk.end_effectors and role not in sk.frame_names:
                raise ClipError(
                    f"{init_path}: 'end_effectors'.{role}: unknown end-effector role; "
                    f"scene.json maps {sorted(sk.end_effectors)}"
                )
        if truth is not None:
            _check_truth(truth, sk, truth_path)
    return clip


def _uncalibrated_clip(video: Path, folder: Path, init: str | Path | None, hfov: float | None,
                       validate: bool) -> Clip:
    """A video with no scene.json: the default model, a camera of field of view ``hfov`` (to be placed)."""
    init_path = Path(init) if init is not None else folder / "init.json"
    if init is not None and not init_path.is_file():
        raise ClipError(f"init file not found: {init_path}")
    with open_video(video) as reader:
        (w, h), n_frames, fps = reader.size, len(reader), reader.fps
    if not fps:
        raise ClipError(f"{video}: the video stores no frame rate (a folder of frames?): pass a scene.json with "
                        "\"fps\", or a video file")
    if hfov is None:  # the default field of view is the longer side's
        hfov = DEFAULT_HFOV if w >= h else math.degrees(2 * math.atan(math.tan(math.radians(DEFAULT_HFOV) / 2) * w / h))
    try:
        camera = Camera.from_fov(w, h, hfov)
    except InvalidParameter as e:
        raise ClipError(f"--hfov: {e}") from None
    clip = Clip(folder=folder, video=video, camera=camera, fps=float(fps), urdf=DEFAULT_URDF,
                end_effectors=dict(DEFAULT_END_EFFECTORS), init=_parse_init(init_path), n_frames=n_frames,
                scene_path=None, init_path=init_path, camera_estimated=True)
    if validate:
        clip.skeleton()
    return clip


def _check_truth(truth: Truth, sk: Skeleton, path: Path) -> None:
    unknown = [n for n in truth.joint_names if n not in sk.joint_names and n not in sk.locked_joints
               and n not in ROOT_JOINTS]
    if unknown:
        raise ClipError(f"{path}: 'joint_names' {unknown} are not joints of {sk.urdf_path}")


def write_scene(
    folder: str | Path,
    camera: Camera,
    fps: float,
    *,
    urdf: str | Path | None = None,
    end_effectors: Mapping[str, str] | None = None,
    locked_joints: list[str] | None = None,
    keypoints: Mapping[str, str] | None = None,
    name: str = "scene.json",
) -> Path:
    """Write ``scene.json`` (or ``name``; ``urdf`` omitted for the default model). Returns its path."""
    scene: dict[str, Any] = {"camera": camera.to_json(), "fps": float(fps)}
    if urdf is not None:
        scene["urdf"] = str(urdf)
    scene["end_effectors"] = dict(end_effectors if end_effectors is not None else DEFAULT_END_EFFECTORS)
    if locked_joints:
        scene["locked_joints"] = list(locked_joints)
    if keypoints is not None:
        scene["keypoints"] = dict(keypoints)
    path = Path(folder) / name
    path.write_text(json.dumps(scene, indent=2) + "\n")
    return path
