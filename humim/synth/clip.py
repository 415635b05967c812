"""Synthetic clip folders with exact ground truth (the clip contract of docs/clip-format.md)."""

from __future__ import annotations

import json
import math
import sys
import time
import warnings
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from ..body import BodyShape, apply_body
from ..camera import Camera
from ..exceptions import HumimWarning, InvalidParameter
from ..io import Truth, VideoWriter, save_truth, write_scene
from ..skeleton import DEFAULT_END_EFFECTORS, DEFAULT_REST, DEFAULT_URDF, Skeleton
from .background import SceneLayout, load_background_image, procedural_background_depth
from .depth import DepthSensor, DepthSimulator, clean_depth
from .motions import make_motion
from .people import Appearance
from .render import Layers, Renderer
from .root_motions import posture

#: The bundled standing full body (scripts/make_upper_body_urdf.py): the default model's upper body on legs.
FULL_BODY_URDF = DEFAULT_URDF.parent / "full_body.urdf"
#: Names accepted for ``SynthSettings.urdf`` besides a path.
BUNDLED_MODELS = {"upper_body": DEFAULT_URDF, "full_body": FULL_BODY_URDF}
#: Camera placements of a multi-camera clip, in order: (name, azimuth about the person [deg], 0 = in front,
#: + toward the person's left), and each one's lens: (horizontal field of view [deg] or None for the
#: settings', distortion (k1, k2, p1, p2, k3) or None, height above the default [m]).
CAMERA_RIG: tuple[tuple[str, float, float | None, tuple[float, ...] | None, float], ...] = (
    ("front", 0.0, None, None, 0.0),
    ("left45", 45.0, 52.0, (-0.12, 0.03, 0.0, 0.0, 0.0), 0.15),
    ("left", 90.0, 70.0, (-0.26, 0.08, 0.0, 0.0, 0.0), -0.1),
    ("right45", -45.0, 56.0, (-0.05, 0.01, 0.001, -0.001, 0.0), 0.35),
    ("right", -90.0, 64.0, (-0.18, 0.04, 0.0, 0.0, 0.0), 0.05),
    ("back_left", 135.0, 60.0, None, 0.25),
    ("back_right", -135.0, 48.0, (-0.08, 0.02, 0.0, 0.0, 0.0), 0.0),
    ("back", 180.0, 66.0, (-0.2, 0.05, 0.0, 0.0, 0.0), 0.4),
)


@dataclass(frozen=True)
class SynthSettings:
    """Settings of :func:`make_clip`.

    Attributes:
        seconds: clip length [s].
        fps: frame rate [1/s].
        width, height: image size [px].
        motion: a name of :func:`humim.synth.motion_names` or of :func:`humim.synth.root_motion_names`
            (standing motions, seated shifts, ``<motion>+<exercise>``), or a joint-trajectory CSV path.
        background: photograph path (resized / cropped to the image), or None for the procedural room.
        seed: seeds appearance, room, idle sway, noise (same seed, same clip).
        urdf: URDF path, ``"upper_body"`` or ``"full_body"`` (the bundled models), or None for the default
            seated upper body (the full body for the standing motions).
        noise_sigma: sensor noise standard deviation [8-bit grey levels].
        motion_blur: average 3 sub-frames over half the frame interval (shutter 180 deg).
        illumination_drift: relative amplitude of slow global light changes (0.05 = ±5 %).
        camera_distance: camera to target distance [m] (None: fit the skeleton's bounding box).
        camera_height: camera height above the target [m] (looks slightly down).
        camera_azimuth_deg: camera position around the person about the up axis [deg]: 0 in front,
            90 at the person's left side (for the default model +y), -90 at the right.
        hfov_deg: horizontal field of view [deg].
        dist: lens distortion (k1, k2, p1, p2, k3) applied to the camera, or None.
        video: ``"mp4"`` (mp4v), ``"avi"`` (MJPG) or ``"png"`` (a frames/ folder, lossless).
        idle: amplitude of the idle sway [deg].
        body: the rendered person's body as factors of the URDF's (None: the URDF's own body).
        appearance: clothes, skin, fit and drawing style (None: the default clothes, tight capsules).
        root: ``"fixed"`` or ``"free"`` (the pelvis moves; q holds :data:`humim.skeleton.ROOT_JOINTS`);
            None: free for the motions that move the root, else fixed.
        cameras: number of synchronised cameras around the person (:data:`CAMERA_RIG`; 1: the monocular clip).
        depth: also write a registered depth image per frame and camera (16-bit PNG, mm, 0 = no reading).
        depth_sensor: the depth sensor's noise, quantisation and holes.
    """

    seconds: float = 45.0
    fps: float = 15.0
    width: int = 640
    height: int = 480
    motion: str = "routine"
    background: str | None = None
    seed: int = 0
    urdf: str | None = None
    noise_sigma: float = 2.0
    motion_blur: bool = False
    illumination_drift: float = 0.04
    camera_distance: float | None = None
    camera_height: float = 0.3
    camera_azimuth_deg: float = 0.0
    hfov_deg: float = 60.0
    dist: tuple[float, ...] | None = None
    video: str = "mp4"
    idle: float = 1.0
    body: BodyShape | None = None
    appearance: Appearance | None = None
    root: str | None = None
    cameras: int = 1
    depth: bool = False
    depth_sensor: DepthSensor = DepthSensor()

    def __post_init__(self) -> None:
        if not (self.seconds > 0 and self.fps > 0):
            raise InvalidParameter(f"seconds and fps must be positive, got {self.seconds}, {self.fps}")
        if self.width < 16 or self.height < 16:
            raise InvalidParameter(f"image size {self.width}x{self.height} is too small (min 16x16)")
        if self.video not in ("mp4", "avi", "png"):
            raise InvalidParameter(f"video must be 'mp4', 'avi' or 'png', got {self.video!r}")
        if self.video != "png" and (self.width % 2 or self.height % 2):
            raise InvalidParameter(f"image size {self.width}x{self.height}: {self.video} needs an even width and "
                                   "height (its codec drops the odd row or column, and the video would not match "
                                   "scene.json); use an even size or video='png'")
        if not 1.0 <= self.hfov_deg <= 170.0:
            raise InvalidParameter(f"hfov_deg must be in [1, 170] degrees, got {self.hfov_deg!r}")
        if not math.isfinite(self.camera_azimuth_deg):
            raise InvalidParameter(f"camera_azimuth_deg must be finite, got {self.camera_azimuth_deg}")
        if self.noise_sigma < 0 or self.illumination_drift < 0:
            raise InvalidParameter("noise_sigma and illumination_drift must be >= 0")
        if self.root not in (None, "fixed", "free"):
            raise InvalidParameter(f"root must be 'fixed', 'free' or None (decided by the motion), got {self.root!r}")
        if isinstance(self.cameras, bool) or not isinstance(self.cameras, int) or \
                not 1 <= self.cameras <= len(CAMERA_RIG):
            raise InvalidParameter(f"cameras must be 1..{len(CAMERA_RIG)}, got {self.cameras!r}")
        if self.body is not None and not isinstance(self.body, BodyShape):
            raise InvalidParameter(f"body must be a humim.body.BodyShape, got {type(self.body).__name__}")
        stance = posture(self.motion)
        if stance is not None and self.root == "fixed":
            raise InvalidParameter(f"motion {self.motion!r} moves the root: it needs root='free' (or None)")


#: Where the default camera looks: the seated person's chest [m, world].
DEFAULT_TARGET = np.array([0.0, 0.0, 0.38])
#: Default camera distance for the default model [m] (webcam on a table about 2 m away).
DEFAULT_DISTANCE = 2.2


def resolve_urdf(urdf: str | Path | None, motion: str = "routine") -> Path:
    """The URDF path of ``SynthSettings.urdf``: a bundled model's name, a path, or None for the default
    (the full body for standing motions, else the seated upper body)."""
    if urdf is None:
        return FULL_BODY_URDF if posture(motion) == "standing" else DEFAULT_URDF
    if str(urdf) in BUNDLED_MODELS:
        return BUNDLED_MODELS[str(urdf)]
    return Path(urdf)


def load_skeleton(urdf: str | Path | None, root: str = "fixed") -> Skeleton:
    """The default model, or a URDF with standard end-effector names where they exist; a bundled model
    (``"upper_body"``, ``"full_body"``) gets the default model's rest pose and end-effectors."""
    path = resolve_urdf(urdf)
    bundled = any(path.resolve() == p.resolve() for p in BUNDLED_MODELS.values())
    if bundled and root == "fixed" and path.resolve() == DEFAULT_URDF.resolve():
        return Skeleton.default()
    if bundled:
        return Skeleton.from_urdf(path, end_effectors=DEFAULT_END_EFFECTORS, rest=DEFAULT_REST, root=root)
    return Skeleton.from_urdf(path, root=root)


def _forward_axis(up: np.ndarray) -> np.ndarray:
    """World axis the person faces: +x for a z-up model (REP 103), else the first axis normal to up."""
    for axis in (np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), np.array([0, 1.0, 0])):
        if abs(axis @ up) < 0.5:
            return axis
    return np.array([1.0, 0, 0])


def _limb_points(skeleton: Skeleton, Q: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Capsule end points (n, 3) and radii (n,) of every limb at rest, or over the frames Q (up to 60 of them)."""
    if Q is None:
        A, B, r = skeleton.limb_segments(skeleton.rest())
        return np.concatenate([A, B]), np.concatenate([r, r])
    Qs = np.asarray(Q)[np.unique(np.linspace(0, len(Q) - 1, min(len(Q), 60)).round().astype(int))]
    A, B, r = skeleton.limb_segments_batch(Qs)
    rr = np.broadcast_to(r, A.shape[:2])
    return np.concatenate([A.reshape(-1, 3), B.reshape(-1, 3)]), np.concatenate([rr.ravel(), rr.ravel()])


def default_camera(skeleton: Skeleton, settings: SynthSettings = SynthSettings(),
                   Q: np.ndarray | None = None) -> Camera:
    """Webcam-like camera in front of the person (or ``camera_azimuth_deg`` around), looking at the chest.

    For the default model the target is :data:`DEFAULT_TARGET`; otherwise the camera is placed
    from the bounding box of the limbs at rest (or over the motion ``Q``, frames x nq, when the root
    moves), along ``Skeleton.up`` and the facing axis, so that the whole person stays in view.
    """
    up = skeleton.up
    fwd = _forward_axis(up)
    a = math.radians(settings.camera_azimuth_deg)
    view = math.cos(a) * fwd + math.sin(a) * np.cross(up, fwd)  # from the target to the camera: fwd about up
    default = skeleton.urdf_path is not None and skeleton.urdf_path.resolve() == DEFAULT_URDF.resolve()
    aspect = settings.height / settings.width
    tan_h = math.tan(math.radians(settings.hfov_deg) / 2)
    if default:
        target = DEFAULT_TARGET
        distance = settings.camera_distance or DEFAULT_DISTANCE
    else:
        if skeleton.limbs:
            pts, rr = _limb_points(skeleton, Q)
            lo, hi = (pts - rr[:, None]).min(0), (pts + rr[:, None]).max(0)
        else:
            pts = skeleton.frame_positions(skeleton.rest(), list(range(len(skeleton.model.frames))))
            lo, hi = pts.min(0) - 0.05, pts.max(0) + 0.05
        ext = hi - lo
        target = 0.5 * (lo + hi)
        side = np.cross(up, view)
        h_ext = float(np.abs(ext) @ np.abs(up))  # extents of the box seen along view
        w_ext = float(np.abs(ext) @ np.abs(side))
        d_ext = float(np.abs(ext) @ np.abs(view))
        fit = max(0.5 * h_ext / (tan_h * aspect), 0.5 * w_ext / tan_h) * 1.4
        distance = settings.camera_distance or max(0.5, fit + 0.5 * d_ext)
    eye = target + distance * view + settings.camera_height * (distance / DEFAULT_DISTANCE) * up
    return Camera.look_at(
        eye,
        target,
        up,
        width=settings.width,
        height=settings.height,
        hfov_deg=settings.hfov_deg,
        dist=None if settings.dist is None else np.array(settings.dist),
    )


class _Noise:
    """Sensor noise from a bank of Gaussian noise windowed at random offsets (fast, seeded)."""

    PAD = 48

    def __init__(self, sigma: float, width: int, height: int, rng: np.random.Generator) -> None:
        self.rng = rng
        self.sigma = sigma
        if sigma > 0:
            n = np.rint(rng.normal(0.0, sigma, (height + self.PAD, width + self.PAD, 3)))
            self.pos = np.clip(n, 0, 255).astype(np.uint8)
            self.neg = np.clip(-n, 0, 255).astype(np.uint8)
        self.w, self.h = width, height

    def __call__(self, img: np.ndarray) -> np.ndarray:
        if self.sigma <= 0:
            return img
        dy, dx = (int(v) for v in self.rng.integers(0, self.PAD, size=2))
        sl = (slice(dy, dy + self.h), slice(dx, dx + self.w))
        return cv2.subtract(cv2.add(img, self.pos[sl]), self.neg[sl])


def _through_codec(img: np.ndarray, tmp: Path, fps: float) -> np.ndarray:
    """``img`` encoded and decoded by the video codec of ``tmp``'s suffix (middle of 3 frames)."""
    from ..io import open_video

    try:
        with VideoWriter(tmp, fps, (img.shape[1], img.shape[0])) as w:
            for _ in range(3):
                w.write(img)
        with open_video(tmp) as r:
            frames = r.read_all()
        return frames[len(frames) // 2]
    finally:
        tmp.unlink(missing_ok=True)


def _lowest_and_back(skeleton: Skeleton, Q: np.ndarray | None, up: np.ndarray, fwd: np.ndarray
                     ) -> tuple[float, float]:
    """(lowest point along ``up``, hindmost point along ``fwd``) of the drawn body over Q (or at rest) [m].

    Boxes (feet, pelvis, torso) are drawn as elliptic capsules whose section fills the box: their extent
    along ``up`` is exact, that of the capsule approximation (:class:`~humim.skeleton.Limb`) is not."""
    Qs = [skeleton.rest()] if Q is None else np.asarray(Q)[
        np.unique(np.linspace(0, len(Q) - 1, min(len(Q), 60)).round().astype(int))]
    low, back = np.inf, np.inf
    for q in Qs:
        skeleton.forward(q)
        for lb in skeleton.limbs:
            M = skeleton.data.oMf[skeleton.frame_id(lb.frame)]
            if lb.shape in ("box", "mesh") and len(lb.size) == 3:
                R = M.rotation @ lb.T_frame_shape[:3, :3]
                c = M.act(lb.T_frame_shape[:3, 3])
                half = 0.5 * np.asarray(lb.size)
                low = min(low, float(c @ up - np.abs(up @ R) @ half))
                back = min(back, float(c @ fwd - np.abs(fwd @ R) @ half))
            else:
                for p in (M.act(lb.start), M.act(lb.end)):
                    low = min(low, float(p @ up) - lb.radius)
                    back = min(back, float(p @ fwd) - lb.radius)
    return low, back


def scene_layout(skeleton: Skeleton, cameras: list[Camera], Q: np.ndarray | None, seated: bool,
                 scale: float = 1.0) -> SceneLayout:
    """The room of a clip, in the scene frame of the first camera (x toward it, z up, origin at the pelvis
    at q = 0): a seated person gets the chair and static legs (scaled by ``scale``); anyone else stands on
    the floor at the lowest point of the body over the motion, the back wall 1.2 m behind its hindmost
    point. The walls are moved out to keep every camera inside the room."""
    up = skeleton.up
    v = cameras[0].center - up * (cameras[0].center @ up)
    fwd = v / np.linalg.norm(v) if np.linalg.norm(v) > 1e-6 else _forward_axis(up)
    side_axis = np.cross(up, fwd)
    if seated:
        lay = SceneLayout(floor=-0.52 * scale, person_scale=scale)
    else:
        low, back = _lowest_and_back(skeleton, Q, up, fwd)
        lay = SceneLayout(floor=low, wall=back - 1.2, chair=False, legs=False)
    wall = min([lay.wall, *(float(c.center @ fwd) - 0.5 for c in cameras)])
    side = max([lay.side, *(abs(float(c.center @ side_axis)) + 0.5 for c in cameras)])
    ceiling = max([lay.ceiling, *(float(c.center @ up) + 0.4 for c in cameras)])
    return SceneLayout(lay.floor, wall, side, ceiling, lay.chair, lay.legs, lay.person_scale)


def rig_cameras(skeleton: Skeleton, settings: SynthSettings, Q: np.ndarray | None = None) -> dict[str, Camera]:
    """Name -> camera of the clip: ``settings.cameras`` placements of :data:`CAMERA_RIG` around the person
    (the first with the settings' own lens and azimuth, the others turned from it by their azimuth, each with
    its own field of view, distortion and height), each framing the person by :func:`default_camera`."""
    out: dict[str, Camera] = {}
    for name, az, hfov, dist, dh in CAMERA_RIG[: settings.cameras]:
        s = replace(settings, camera_azimuth_deg=settings.camera_azimuth_deg + az,
                    hfov_deg=settings.hfov_deg if hfov is None else hfov,
                    dist=settings.dist if hfov is None else dist, camera_height=settings.camera_height + dh)
        out[name] = default_camera(skeleton, s, Q)
    return out


def _clear(folder: Path, suffixes: tuple[str, ...] = (".png", ".mp4", ".avi")) -> None:
    """Remove what an earlier run wrote into ``folder`` (files of ``suffixes``, sub-folders of them), then the
    folder itself if empty."""
    if not folder.is_dir():
        return
    for f in folder.iterdir():
        if f.is_dir():
            _clear(f, suffixes)
        elif f.suffix in suffixes:
            f.unlink()
    if not any(folder.iterdir()):
        folder.rmdir()


def _outputs(out: Path, names: list[str], settings: SynthSettings) -> tuple[dict[str, Path], dict[str, Path],
                                                                              dict[str, Path]]:
    """(video, background.png, depth folder) per camera name; stale outputs of another layout removed."""
    ext = None if settings.video == "png" else settings.video
    for stale in ("videos", "backgrounds", "frames", "depth"):
        _clear(out / stale)
    if len(names) == 1:
        n = names[0]
        video = {n: out / ("frames" if ext is None else f"video.{ext}")}
        bg = {n: out / "background.png"}
        depth = {n: out / "depth"}
    else:
        video = {n: (out / "frames" / n) if ext is None else (out / "videos" / f"{n}.{ext}") for n in names}
        bg = {n: out / "backgrounds" / f"{n}.png" for n in names}
        depth = {n: out / "depth" / n for n in names}
        (out / "background.png").unlink(missing_ok=True)
        (out / "backgrounds").mkdir()
        if ext is not None:
            (out / "videos").mkdir()
    for stale in ("video.mp4", "video.avi"):  # outputs of an earlier run into the same folder
        if (out / stale).exists() and (out / stale) not in video.values():
            (out / stale).unlink()
    return video, bg, depth


def _write_scene(out: Path, cameras: dict[str, Camera], fps: float, *, urdf: Path | None,
                 end_effectors: dict[str, str], keypoints: dict[str, str] | None, root: str,
                 floor: float | None = None) -> None:
    """scene.json: io.write_scene's, with ``"cameras"`` instead of ``"camera"`` for several, ``"root"`` and
    ``"floor"`` (the ground's height along the world's up axis [m])."""
    first = next(iter(cameras.values()))
    path = write_scene(out, first, fps, urdf=urdf, end_effectors=end_effectors, keypoints=keypoints)
    if len(cameras) == 1 and root == "fixed" and floor is None:
        return
    scene = json.loads(path.read_text())
    if len(cameras) > 1:
        scene = {("cameras" if k == "camera" else k): ({n: c.to_json() for n, c in cameras.items()}
                                                       if k == "camera" else v) for k, v in scene.items()}
    if root == "free":
        scene["root"] = "free"
    if floor is not None:
        scene["floor"] = round(float(floor), 9)
    path.write_text(json.dumps(scene, indent=2) + "\n")


def make_clip(out_dir: str | Path, settings: SynthSettings = SynthSettings(), *, progress: bool = True) -> Path:
    """Render a synthetic clip folder: video, background.png, scene.json, init.json, truth.npz,
    truth_body.json (and depth/ with ``settings.depth``; videos/, backgrounds/ with several cameras).

    Deterministic by ``settings.seed``. Returns the folder. Progress (frames, frames/s) goes to
    stderr when ``progress``. docs/synth.md describes the files.
    """
    out = Path(out_dir)
    rng = np.random.default_rng(settings.seed)
    seeds = rng.integers(0, 2**31 - 1, size=4)
    stance = posture(settings.motion)
    root = settings.root or ("free" if stance else "fixed")
    base = load_skeleton(resolve_urdf(settings.urdf, settings.motion), root)
    sk = base if settings.body is None else apply_body(base, settings.body)
    Q = make_motion(settings.motion, sk, settings.seconds, settings.fps, seed=int(seeds[0]), idle=settings.idle)
    n = len(Q)
    moving = root == "free"
    cams = rig_cameras(sk, settings, Q if moving else None)
    names = list(cams)
    cam = cams[names[0]]
    looks = settings.appearance or Appearance()
    renderer = Renderer(sk, cam, seed=int(seeds[1]), illumination_drift=settings.illumination_drift,
                        appearance=looks.materials(), outfit=looks.outfit)
    default = sk.urdf_path is not None and sk.urdf_path.resolve() == DEFAULT_URDF.resolve()
    full = sk.urdf_path is not None and sk.urdf_path.resolve() == FULL_BODY_URDF.resolve()
    layout = None  # the room procedural_background makes for the skeleton (as before layouts were chosen here)
    if moving or settings.body is not None or len(cams) > 1 or full:
        layout = scene_layout(sk, list(cams.values()), Q if moving else None, seated=default,
                              scale=1.0 if settings.body is None else settings.body.scale)
    views = {names[0]: renderer, **{nm: renderer.for_camera(c) for nm, c in list(cams.items())[1:]}}
    backgrounds: dict[str, np.ndarray] = {}
    bg_depth: dict[str, np.ndarray | None] = {}
    forward = None
    if layout is not None:
        v = cam.center - sk.up * (cam.center @ sk.up)
        forward = v / np.linalg.norm(v)
    for nm, c in cams.items():
        if settings.background is not None:
            backgrounds[nm], bg_depth[nm] = load_background_image(settings.background, c.width, c.height), None
        else:
            backgrounds[nm], bg_depth[nm] = procedural_background_depth(
                c, seed=int(seeds[2]), skeleton=sk, raycaster=views[nm].raycaster, layout=layout, forward=forward)
        views[nm].background = backgrounds[nm]
    out.mkdir(parents=True, exist_ok=True)
    video_paths, bg_paths, depth_dirs = _outputs(out, names, settings)
    noises = {names[0]: _Noise(settings.noise_sigma, cam.width, cam.height, np.random.default_rng(int(seeds[3])))}
    for k, nm in enumerate(names[1:], start=1):
        noises[nm] = _Noise(settings.noise_sigma, cams[nm].width, cams[nm].height,
                            np.random.default_rng([settings.seed, 0xCA, k]))
    grids = {nm: views[nm].raycaster.grid for nm in names}
    depth_sim = {nm: DepthSimulator(c, settings.depth_sensor, (grids[nm].xn, grids[nm].yn))
                 for nm, c in cams.items()} if settings.depth else {}
    depth_rng = np.random.default_rng([settings.seed, 0xDE9])
    for d in depth_dirs.values() if settings.depth else ():
        d.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    last = t0
    masks = np.empty((n, cam.height, (cam.width + 7) // 8), np.uint8)
    writers = {nm: VideoWriter(video_paths[nm], settings.fps, (c.width, c.height)) for nm, c in cams.items()}
    try:
        for i in range(n):
            t = i / settings.fps
            for nm, view in views.items():
                if settings.motion_blur:
                    subs = []
                    for f in (-0.25, 0.0, 0.25):  # shutter open for half the frame interval
                        j = i + f
                        j0 = int(np.clip(math.floor(j), 0, n - 1))
                        j1 = min(j0 + 1, n - 1)
                        a = float(np.clip(j - j0, 0, 1))
                        subs.append(view.render_layers((1 - a) * Q[j0] + a * Q[j1], t))
                    layers = Layers.average(subs)
                else:
                    layers = view.render_layers(Q[i], t)
                writers[nm].write(noises[nm](view.composite(layers, t)))
                if nm == names[0]:
                    masks[i] = np.packbits(layers.mask, axis=1)
                if settings.depth:
                    z = clean_depth(layers.depth, layers.mask, bg_depth[nm])
                    cv2.imwrite(str(depth_dirs[nm] / f"{i:06d}.png"), depth_sim[nm](z, depth_rng))
            now = time.perf_counter()
            if progress and (now - last > 0.5 or i == n - 1):
                last = now
                print(
                    f"\rsynth: {i + 1}/{n} frames ({(i + 1) / (now - t0):.1f} frames/s)",
                    end="",
                    file=sys.stderr,
                    flush=True,
                )
    finally:
        for w in writers.values():
            w.close()
    if progress:
        print(file=sys.stderr)
    # background.png goes through the same codec as the video (as if grabbed from the camera's own
    # video of the empty scene): otherwise the codec's colour conversion biases it by 1-5 levels
    for nm in names:
        bg = backgrounds[nm]
        bg_file = bg if settings.video == "png" else _through_codec(bg, out / f"_background.{settings.video}",
                                                                   settings.fps)
        cv2.imwrite(str(bg_paths[nm]), bg_file)
    lacking = [r for r in ("head", "left_hand", "right_hand") if r not in sk.end_effectors]
    if lacking or not sk.keypoints:
        warnings.warn(f"{sk.urdf_path}: no frame of the standard name for {lacking or 'any keypoint'}: "
                      f"{out / 'scene.json'} gets no mapping for them and truth.npz has "
                      f"{len(sk.keypoints)} keypoint(s); add 'end_effectors' (and 'keypoints') to scene.json "
                      "to track it with the end-effector tracker and score it", HumimWarning, stacklevel=2)
    standing = stance == "standing" or full  # the feet on the ground: scene.json says where
    floor = _lowest_and_back(sk, Q, sk.up, _forward_axis(sk.up))[0] if standing else None
    _write_scene(out, cams, settings.fps, urdf=None if default else Path(sk.urdf_path).resolve(),
                 end_effectors=sk.end_effectors, keypoints=None if default else sk.keypoints, root=root, floor=floor)
    ee_names = list(sk.end_effectors)
    ee_pos = sk.frame_positions(Q[0], [sk.end_effectors[r] for r in ee_names])
    init = {
        "joints": sk.q_to_dict(Q[0]),
        "end_effectors": {r: [float(v) for v in p] for r, p in zip(ee_names, ee_pos, strict=True)},
    }
    (out / "init.json").write_text(json.dumps(init, indent=2) + "\n")
    kp_names = list(sk.keypoints)
    kp = np.stack([sk.keypoint_positions(q) for q in Q])
    sil = masks if len(cams) == 1 else None  # the silhouettes are the (only) camera's
    save_truth(out / "truth.npz", Truth(list(sk.joint_names), Q, kp_names, kp, sil, cam.width if sil is not None
                                        else 0))
    (settings.body or BodyShape()).save(out / "truth_body.json", base)
    meta = {k: v for k, v in asdict(settings).items()}
    meta.update(frames=n, root=root, cameras=names, model=str(sk.urdf_path),
                render_seconds=round(time.perf_counter() - t0, 3))
    (out / "synth.json").write_text(json.dumps(meta, indent=2) + "\n")
    return out


__all__ = ["SynthSettings", "make_clip", "default_camera", "load_skeleton", "rig_cameras", "resolve_urdf"]
