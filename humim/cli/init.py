"""``humim init VIDEO [--camera scene.json] [--init init.json] [--frame N] --out init.json``: the first pose by hand.

The paper's interactive IK: frame N is shown in the browser as seen through the clip's camera,
with the skeleton drawn over it; dragging the head, hands and elbows onto the person pins each
to its pixel's camera ray (the IK moves the joints, the posture term holds the others), the mouse
wheel moves a pinned point along its ray, and Save writes ``--out`` in the clip contract
(``{"joints": {name: rad}}``, every joint by name), ready for ``humim track --init``.

The camera is ``--camera`` (a scene.json, as for ``humim track --camera``), or the clip folder's
scene.json, else :func:`default_camera`. The server takes any :class:`~humim.camera.Camera`
(:func:`serve_init`), so a better estimate can be passed in.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..camera import Camera
from ..exceptions import ClipError, InvalidParameter
from ..skeleton import Skeleton

#: Default camera when none is given: horizontal field of view [deg], distance in front of the pelvis [m].
DEFAULT_HFOV_DEG = 60.0
DEFAULT_DISTANCE = 2.5
#: Where the default camera looks: this fraction of the way from the pelvis up to the shoulders (the chest).
CHEST_FRACTION = 0.7


def default_camera(
    skeleton: Skeleton,
    q: np.ndarray,
    width: int,
    height: int,
    *,
    hfov_deg: float = DEFAULT_HFOV_DEG,
    distance: float = DEFAULT_DISTANCE,
) -> Camera:
    """A camera ``distance`` m in front of the pelvis at shoulder height, looking at the chest (pose q).

    "In front" is the world +x axis (the person's front, the plain-video world of docs/clip-format.md) made
    perpendicular to the skeleton's up axis; the shoulders are the mean of ``left_shoulder`` and
    ``right_shoulder`` (else 80 % of the skeleton's height above the pelvis); the chest is
    :data:`CHEST_FRACTION` of the way from the pelvis up to the shoulders. Pinhole, no distortion,
    principal point at the image centre, horizontal field of view ``hfov_deg``.
    """
    if not (width > 0 and height > 0):
        raise InvalidParameter(f"default_camera: image size must be positive, got {width}x{height}")
    up = np.asarray(skeleton.up, dtype=float)
    names = set(skeleton.frame_names)
    root = "pelvis" if "pelvis" in names else skeleton.frame_names[1 if len(skeleton.frame_names) > 1 else 0]
    pelvis = skeleton.frame_positions(q, [root])[0]
    shoulders = [n for n in ("left_shoulder", "right_shoulder") if n in names]
    if shoulders:
        height_up = float(np.mean(skeleton.frame_positions(q, shoulders) @ up) - pelvis @ up)
    else:
        all_pos = skeleton.frame_positions(q, list(range(len(skeleton.model.frames))))
        height_up = 0.8 * float((all_pos @ up).max() - pelvis @ up)
    front = np.array([1.0, 0.0, 0.0]) - up[0] * up
    if np.linalg.norm(front) < 1e-6:
        front = np.array([0.0, 1.0, 0.0]) - up[1] * up
    front /= np.linalg.norm(front)
    eye = pelvis + distance * front + height_up * up
    chest = pelvis + CHEST_FRACTION * height_up * up
    return Camera.look_at(eye, chest, up, width=int(width), height=int(height), hfov_deg=hfov_deg)


def read_frame(video: str | Path, index: int) -> np.ndarray:
    """Frame ``index`` (BGR uint8) of a video file or folder of frames; ClipError naming the file if absent."""
    from ..io import open_video

    if isinstance(index, bool) or not isinstance(index, int | np.integer) or index < 0:
        raise InvalidParameter(f"--frame must be an integer >= 0, got {index!r}")
    last = -1
    with open_video(video) as reader:
        if len(reader) and index >= len(reader):
            raise ClipError(f"{video}: has {len(reader)} frames, so no frame {index} (--frame counts from 0)")
        for i, img in reader:
            last = i
            if i == index:
                return img
    raise ClipError(f"{video}: has {last + 1} frames, so no frame {index} (--frame counts from 0)")


@dataclass
class InitSetup:
    """What ``humim init`` poses: the skeleton, the camera, the frame and the starting pose.

    Attributes:
        skeleton: the clip's skeleton (the default model for a plain video).
        camera: the camera the frame is seen through.
        camera_source: where the camera came from (a scene.json, or "default ...").
        image: the frame, BGR uint8.
        frame: its index.
        video: the video file or folder of frames.
        q0: starting joint vector (init.json's pose, else the rest pose).
    """

    skeleton: Skeleton
    camera: Camera
    camera_source: str
    image: np.ndarray
    frame: int
    video: Path
    q0: np.ndarray


def load_setup(
    video: str | Path,
    *,
    camera: str | Path | None = None,
    init: str | Path | None = None,
    frame: int = 0,
) -> InitSetup:
    """Read the video (or clip folder), its camera (``camera`` scene.json, the folder's, else the default) and init."""
    from ..initpose import initial_pose
    from ..io import VIDEO_NAMES, find_video, load_clip, read_json

    video = Path(video)
    folder_scene = video.is_dir() and (video / "scene.json").is_file()
    if camera is not None or folder_scene:
        clip = load_clip(video, scene=camera, init=init)
        sk = clip.skeleton()
        init_data, init_src = clip.init, str(clip.init_path)
        cam: Camera | None = clip.camera
        camera_source = str(clip.scene_path)
        path = clip.video
    else:
        if not video.exists():
            raise ClipError(f"video not found: {video}")
        path = find_video(video) if video.is_dir() and any((video / n).exists() for n in VIDEO_NAMES) else video
        sk = Skeleton.default()
        init_data, init_src = {}, str(init)
        if init is not None:
            if not Path(init).is_file():
                raise ClipError(f"init file not found: {init}")
            init_data = read_json(Path(init))
        cam = None
        camera_source = (
            f"default (hfov {DEFAULT_HFOV_DEG:g} deg, {DEFAULT_DISTANCE:g} m in front of the pelvis at shoulder "
            "height, looking at the chest)"
        )
    q0 = initial_pose(sk, init_data, init_src) if init_data else sk.rest()
    image = read_frame(path, frame)
    if cam is None:
        cam = default_camera(sk, q0, image.shape[1], image.shape[0])
    return InitSetup(sk, cam, camera_source, image, int(frame), Path(path), q0)


def serve_init(
    setup: InitSetup,
    out: str | Path,
    *,
    host: str = "127.0.0.1",
    port: int | None = None,
    seconds: float | None = None,
) -> int:
    """Serve the posing page through ``setup.camera`` until Ctrl-C (or ``seconds``); Save writes ``out``."""
    from ..viewer.posing import ImageView, PosingSession, serve
    from ..viewer.server import ViewerServer

    out = Path(out)
    view = ImageView(setup.camera, setup.image, setup.frame, setup.video.name)
    with ViewerServer(host=host, port=port, home="/viewer/pose.html") as server:
        session = PosingSession(server, setup.skeleton, view=view, q0=setup.q0, save_to=out)
        banner = (
            f"humim init: frame {setup.frame} of {setup.video}, camera {setup.camera_source}; drag the handles, "
            f"press Save to write {out}; Ctrl-C to stop"
        )
        serve(server, banner, seconds)
    if not session.saved:
        print(f"humim init: nothing saved ({out} not written: press Save in the page)", file=sys.stderr)
    return 0


def _run(args: argparse.Namespace) -> int:
    if args.seconds is not None and not (math.isfinite(args.seconds) and args.seconds >= 0):
        raise InvalidParameter(f"--seconds must be >= 0, got {args.seconds}")
    setup = load_setup(args.video, camera=args.camera, init=args.init, frame=args.frame)
    return serve_init(setup, args.out, host=args.host, port=args.port, seconds=args.seconds)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``init`` subcommand."""
    p = sub.add_parser(
        "init",
        help="set the first pose of a video by hand in the browser (drag head, hands, elbows onto the image)",
        description="Show frame N of VIDEO in the browser through the camera, the skeleton drawn over it. Drag "
        "the head, hands and elbows onto the person (the IK moves them along their camera rays), use "
        "the mouse wheel over a handle to move it nearer or farther, and press Save to write --out "
        '({"joints": {name: rad}}, for humim track --init). Prints the URL (with its session token); '
        "serves until Ctrl-C. Listens on 127.0.0.1 only: from another machine use "
        "ssh -L PORT:127.0.0.1:PORT.",
    )
    p.add_argument("video", help="video file, folder of frames, or clip folder (its scene.json gives the camera)")
    p.add_argument("--camera", default=None, help="scene.json with the camera (and URDF), as for humim track")
    p.add_argument("--init", default=None, help="init.json to start from (default: the clip's, else the rest pose)")
    p.add_argument("--frame", type=int, default=0, help="frame to pose (default 0)")
    p.add_argument("--out", required=True, help="init.json to write when Save is pressed")
    p.add_argument("--host", default="127.0.0.1", help="interface to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=None, help="port (default: 7000 or the next free one; 0: any)")
    p.add_argument("--seconds", type=float, default=None, help="exit after this many seconds (for tests)")
    p.set_defaults(func=_run)
