"""Results out: ``poses.csv`` (joint angles and world keypoints per frame) and ``summary.json``.

``poses.csv`` header: ``frame,time,<joint>...,<keypoint>_x,<keypoint>_y,<keypoint>_z...``; joint
angles in radians (metres for prismatic joints) under their URDF names, keypoints in world
metres, one row per frame. :class:`PosesWriter` writes and flushes row by row, so a run that
fails midway keeps every frame already done.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .exceptions import ClipError

POSES_CSV = "poses.csv"
SUMMARY_JSON = "summary.json"


@dataclass
class PoseTrack:
    """A sequence of poses: what ``poses.csv`` holds.

    Attributes:
        joint_names: joint names, q order.
        keypoint_names: keypoint names.
        frame: (T,) frame indices.
        time: (T,) seconds.
        q: (T, nq) joint values [rad].
        keypoints: (T, k, 3) world positions [m].
    """

    joint_names: list[str]
    keypoint_names: list[str]
    frame: np.ndarray
    time: np.ndarray
    q: np.ndarray
    keypoints: np.ndarray

    def __len__(self) -> int:
        return len(self.frame)

    def keypoint(self, name: str) -> np.ndarray:
        """(T, 3) trajectory of one keypoint."""
        try:
            return self.keypoints[:, self.keypoint_names.index(name)]
        except ValueError:
            raise ClipError(f"no keypoint {name!r} in poses; have {self.keypoint_names}") from None

    def joint(self, name: str) -> np.ndarray:
        """(T,) trajectory of one joint [rad]."""
        try:
            return self.q[:, self.joint_names.index(name)]
        except ValueError:
            raise ClipError(f"no joint {name!r} in poses; have {self.joint_names}") from None


def poses_header(joint_names: Sequence[str], keypoint_names: Sequence[str]) -> list[str]:
    """Column names of poses.csv."""
    cols = ["frame", "time", *joint_names]
    for k in keypoint_names:
        cols += [f"{k}_x", f"{k}_y", f"{k}_z"]
    return cols


class PosesWriter:
    """Incremental poses.csv writer (one flushed row per frame). Use as a context manager."""

    def __init__(self, path: str | Path, joint_names: Sequence[str], keypoint_names: Sequence[str]) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = self.path.open("w", newline="")
        self._w = csv.writer(self._f)
        self._w.writerow(poses_header(joint_names, keypoint_names))
        self._f.flush()
        self.nq = len(joint_names)
        self.nk = len(keypoint_names)
        self.rows = 0

    def write(self, frame: int, time: float, q: np.ndarray, keypoints: np.ndarray) -> None:
        """Append one frame: q (nq,) [rad], keypoints (k, 3) [m, world]."""
        q = np.asarray(q, dtype=float).ravel()
        kp = np.asarray(keypoints, dtype=float).reshape(-1)
        if q.size != self.nq or kp.size != 3 * self.nk:
            raise ValueError(f"poses row has {q.size} joints / {kp.size // 3} keypoints, "
                             f"expected {self.nq} / {self.nk}")
        self._w.writerow([int(frame), f"{time:.6f}", *(f"{v:.9g}" for v in q), *(f"{v:.9g}" for v in kp)])
        self._f.flush()
        self.rows += 1

    def close(self) -> None:
        """Close the file."""
        self._f.close()

    def __enter__(self) -> PosesWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_poses(path: str | Path, track: PoseTrack) -> None:
    """Write a whole PoseTrack to poses.csv."""
    with PosesWriter(path, track.joint_names, track.keypoint_names) as w:
        for i in range(len(track)):
            w.write(int(track.frame[i]), float(track.time[i]), track.q[i], track.keypoints[i])


def read_poses(path: str | Path) -> PoseTrack:
    """Read poses.csv (a file, or a result folder containing one)."""
    path = Path(path)
    if path.is_dir():
        path = path / POSES_CSV
    if not path.is_file():
        raise ClipError(f"no poses file at {path}")
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    if not rows or rows[0][:2] != ["frame", "time"]:
        raise ClipError(f"{path}: header must start with 'frame,time', got {rows[0][:3] if rows else 'nothing'}")
    header = rows[0]
    kp_names = []
    joint_names = []
    i = 2
    while i < len(header):
        h = header[i]
        if h.endswith("_x") and i + 2 < len(header) and header[i + 1] == h[:-2] + "_y" \
                and header[i + 2] == h[:-2] + "_z":
            kp_names.append(h[:-2])
            i += 3
        else:
            if kp_names:
                raise ClipError(f"{path}: joint column {h!r} after keypoint columns")
            joint_names.append(h)
            i += 1
    try:
        data = np.array([[float(v) for v in r] for r in rows[1:] if r], dtype=float).reshape(-1, len(header))
    except ValueError as e:
        raise ClipError(f"{path}: non-numeric value ({e})") from e
    nq = len(joint_names)
    return PoseTrack(
        joint_names, kp_names, data[:, 0].astype(int), data[:, 1], data[:, 2:2 + nq],
        data[:, 2 + nq:].reshape(len(data), len(kp_names), 3),
    )


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return _jsonable(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_json(path: str | Path, data: dict[str, Any]) -> None:
    """Write a JSON file (numpy values converted, non-finite floats as null)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_jsonable(data), indent=2) + "\n")
