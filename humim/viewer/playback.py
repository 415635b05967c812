"""Playback of a finished result: ``humim view RESULT_DIR CLIP_DIR``.

The page ``/viewer/play.html`` has a time slider and play/pause; it posts the frame index to
``/api/frame`` and the server answers after pushing that frame's skeleton (``poses.csv``), video
frame and ground truth (``truth.npz`` when the clip has one) in one update, so image and
skeleton always match. While playing, the page asks for the frame due at the current time and
waits until the previous one is on screen (frames are skipped, never queued).
Video frames are decoded once at start-up and kept as JPEG bytes (about 40 kB per 640x480 frame).
"""

from __future__ import annotations

import functools
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..camera import Camera
from ..exceptions import ClipError, InvalidParameter
from ..export import PoseTrack, read_poses
from ..skeleton import Skeleton
from .posing import serve
from .scene import SceneStyle, SkeletonScene, encode_jpeg, set_property
from .server import ViewerServer, json_int


def map_joints(names: list[str], values: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """(T, nq) joint matrix in the skeleton's q order from columns ``names`` (missing: rest pose)."""
    values = np.atleast_2d(np.asarray(values, dtype=float))
    out = np.tile(skeleton.rest(), (len(values), 1))
    col = {n: i for i, n in enumerate(names)}
    for k, n in enumerate(skeleton.joint_names):
        if n in col:
            out[:, k] = values[:, col[n]]
    return out


@dataclass
class PlaybackData:
    """Everything the playback page shows.

    Attributes:
        skeleton: the clip's skeleton.
        camera: the clip's camera.
        fps: frames per second.
        video_index: (T,) video frame index of each poses.csv row.
        time: (T,) seconds.
        q: (T, nq) estimated joints, skeleton order.
        truth_q: (T, nq) ground truth or None.
        jpeg: per row, the JPEG bytes of its video frame (None when the video has no such frame).
        cameras: the further cameras of a multi-camera clip (the views the result was tracked with, after the
            first), shown beside the first.
        extra_jpeg: per further camera, per row, its frame's JPEG bytes (or None).
    """

    skeleton: Skeleton
    camera: Camera
    fps: float
    video_index: np.ndarray
    time: np.ndarray
    q: np.ndarray
    truth_q: np.ndarray | None
    jpeg: list[bytes | None]
    cameras: list[Camera] = field(default_factory=list)
    extra_jpeg: list[list[bytes | None]] = field(default_factory=list)


def load_playback(
    result_dir: str | Path,
    clip_dir: str | Path,
    *,
    max_frames: int | None = None,
    style: SceneStyle | None = None,
) -> PlaybackData:
    """Read ``result_dir/poses.csv`` and the clip (camera, skeleton, video, truth). A multi-camera clip shows
    the views the result was tracked with (summary.json ``views``; all of the clip's otherwise), the first
    as the main one."""
    from ..export import read_summary
    from ..io import load_clip, load_views

    style = style or SceneStyle()
    track: PoseTrack = read_poses(result_dir)
    if len(track) == 0:
        raise ClipError(f"{Path(result_dir) / 'poses.csv'}: no rows")
    clip = load_clip(clip_dir)
    others = []
    if clip.views:
        names = (read_summary(result_dir).get("views") or {}).get("names") or clip.views
        names = [n for n in names if n in clip.views] or clip.views
        views = load_views(clip_dir, names, validate=False)
        clip, others = views[0], views[1:]
    sk = clip.skeleton()
    missing = [n for n in sk.joint_names if n not in track.joint_names]
    if len(missing) == len(sk.joint_names):
        raise ClipError(
            f"{Path(result_dir) / 'poses.csv'}: none of its joints {track.joint_names[:5]}... belong to "
            f"{sk.urdf_path} ({sk.joint_names[:5]}...)"
        )
    n = len(track) if max_frames is None else min(len(track), int(max_frames))
    q = map_joints(track.joint_names, track.q[:n], sk)
    vidx = track.frame[:n].astype(int)
    truth_q = None
    if clip.truth is not None:
        tq = map_joints(clip.truth.joint_names, clip.truth.q, sk)
        ok = vidx < len(tq)
        if ok.all():
            truth_q = tq[vidx]
    wanted = {int(v): i for i, v in enumerate(vidx)}
    last = max(wanted) if wanted else -1

    def decode(c: Any, label: str) -> list[bytes | None]:
        jpeg: list[bytes | None] = [None] * n
        t0 = time.perf_counter()
        with c.frames() as reader:
            for i, img in reader:
                if i in wanted:
                    jpeg[wanted[i]] = encode_jpeg(img, style.jpeg_quality, style.max_image_width)
                    done = sum(1 for j in jpeg if j is not None)
                    if done % 50 == 0:
                        print(f"humim view: decoded {done}/{n} frames{label} "
                              f"({done / (time.perf_counter() - t0):.0f} frames/s)", file=sys.stderr, flush=True)
                if i >= last:
                    break
        return jpeg

    jpeg = decode(clip, f" of {clip.camera_name}" if clip.camera_name else "")
    extra = [decode(c, f" of {c.camera_name}") for c in others]
    return PlaybackData(sk, clip.camera, clip.fps, vidx, track.time[:n].astype(float), q, truth_q, jpeg,
                        [c.camera for c in others], extra)


class PlaybackSession:
    """JSON endpoints of the playback page: ``GET /api/clip`` (the clip's frames and times) and
    ``POST /api/frame`` ``{"index": row}`` (show that row; 400 for anything but an integer row)."""

    def __init__(self, server: ViewerServer, data: PlaybackData, *, style: SceneStyle | None = None) -> None:
        self.server = server
        self.data = data
        self.scene = SkeletonScene(data.skeleton, data.camera, style=style, cameras=data.cameras)
        self.index = -1
        self._seq = 0
        server.send(self.scene.setup_commands())
        server.add_api("clip", self.api_clip, read_only=True)
        server.add_api("frame", self.api_frame)
        self.show(0)

    def __len__(self) -> int:
        return len(self.data.q)

    def show(self, index: int) -> int:
        """Push row ``index`` (skeleton, frame, truth) in one update; returns its sequence number."""
        if not 0 <= index < len(self):
            raise InvalidParameter(f"frame index {index} outside 0..{len(self) - 1}")
        d = self.data
        q = d.q[index]
        skeleton = f"{self.scene.root}/skeleton"
        if np.isfinite(q).all():
            cmds = [set_property(skeleton, "visible", True), *self.scene.pose_commands(q)]
        else:  # no person visible there: poses.csv gives no pose (docs/trust.md), the skeleton is hidden
            cmds = [set_property(skeleton, "visible", False)]
        cmds += self.scene.truth_commands(None if d.truth_q is None else d.truth_q[index])
        cmds += [self.scene.frame_command(frames[index], view=v) for v, frames in enumerate(d.extra_jpeg, start=1)
                 if frames[index] is not None]
        img = d.jpeg[index]
        self.index = index
        self._seq += 1
        if img is not None:
            scene = self.scene
            self.server.send_update(
                cmds,
                self._seq,
                time.time(),
                scene.image_path,
                jpeg=img,
                image_command=functools.partial(scene.frame_command, img),
                index=int(index),
            )
        else:
            self.server.send_update(cmds, self._seq, time.time(), index=int(index))
        return self._seq

    def api_clip(self, payload: dict[str, Any]) -> dict[str, Any]:
        d = self.data
        return {
            "n": len(self),
            "fps": d.fps,
            "time": d.time.tolist(),
            "video_index": d.video_index.tolist(),
            "truth": d.truth_q is not None,
            "index": self.index,
            "joints": d.skeleton.joint_names,
        }

    def api_frame(self, payload: dict[str, Any]) -> dict[str, Any]:
        index = json_int(payload.get("index", 0), "/api/frame: 'index'", lo=0, hi=len(self) - 1)
        seq = self.show(index)
        return {
            "index": index,
            "seq": seq,
            "time": float(self.data.time[index]),
            "q": [float(v) if np.isfinite(v) else None for v in self.data.q[index]],
        }


def serve_playback(
    result_dir: str | Path,
    clip_dir: str | Path,
    *,
    host: str = "127.0.0.1",
    port: int | None = None,
    seconds: float | None = None,
    max_frames: int | None = None,
) -> int:
    """Serve the playback page until interrupted (or ``seconds``); prints the URL on stdout."""
    data = load_playback(result_dir, clip_dir, max_frames=max_frames)
    with ViewerServer(host=host, port=port, home="/viewer/play.html") as server:
        PlaybackSession(server, data)
        truth = " with ground truth" if data.truth_q is not None else ""
        serve(server, f"humim view: {len(data.q)} frames at {data.fps:g} frames/s{truth}; Ctrl-C to stop", seconds)
    return 0
