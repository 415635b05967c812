"""Synthetic clip folders with exact ground truth (the clip contract of docs/clip-format.md)."""

from __future__ import annotations

import json
import math
import sys
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..camera import Camera
from ..exceptions import HumimWarning, InvalidParameter
from ..io import Truth, VideoWriter, save_truth, write_scene
from ..skeleton import DEFAULT_URDF, Skeleton
from .background import load_background_image, procedural_background
from .motions import make_motion
from .render import Layers, Renderer


@dataclass(frozen=True)
class SynthSettings:
    """Settings of :func:`make_clip`.

    Attributes:
        seconds: clip length [s].
        fps: frame rate [1/s].
        width, height: image size [px].
        motion: a name of :func:`humim.synth.motion_names` or a joint-trajectory CSV path.
        background: photograph path (resized / cropped to the image), or None for the procedural room.
        seed: seeds appearance, room, idle sway, noise (same seed, same clip).
        urdf: URDF path, or None for the default seated upper body.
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


#: Where the default camera looks: the seated person's chest [m, world].
DEFAULT_TARGET = np.array([0.0, 0.0, 0.38])
#: Default camera distance for the default model [m] (webcam on a table about 2 m away).
DEFAULT_DISTANCE = 2.2


def load_skeleton(urdf: str | Path | None) -> Skeleton:
    """The default model, or a URDF with standard end-effector names where they exist."""
    if urdf is None or Path(urdf).resolve() == DEFAULT_URDF.resolve():
        return Skeleton.default()
    return Skeleton.from_urdf(urdf)


def _forward_axis(up: np.ndarray) -> np.ndarray:
    """World axis the person faces: +x for a z-up model (REP 103), else the first axis normal to up."""
    for axis in (np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), np.array([0, 1.0, 0])):
        if abs(axis @ up) < 0.5:
            return axis
    return np.array([1.0, 0, 0])


def default_camera(skeleton: Skeleton, settings: SynthSettings = SynthSettings()) -> Camera:
    """Webcam-like camera in front of the person (or ``camera_azimuth_deg`` around), looking at the chest.

    For the default model the target is :data:`DEFAULT_TARGET`; otherwise the camera is placed
    from the bounding box of the limbs at rest, along ``Skeleton.up`` and the facing axis.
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
            A, B, r = skeleton.limb_segments(skeleton.rest())
            pts = np.concatenate([A, B])
            rr = np.concatenate([r, r])[:, None]
            lo, hi = (pts - rr).min(0), (pts + rr).max(0)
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
        import cv2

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


def make_clip(out_dir: str | Path, settings: SynthSettings = SynthSettings(), *, progress: bool = True) -> Path:
    """Render a synthetic clip folder: video, background.png, scene.json, init.json, truth.npz.

    Deterministic by ``settings.seed``. Returns the folder. Progress (frames, frames/s) goes to
    stderr when ``progress``.
    """
    out = Path(out_dir)
    rng = np.random.default_rng(settings.seed)
    seeds = rng.integers(0, 2**31 - 1, size=4)
    sk = load_skeleton(settings.urdf)
    cam = default_camera(sk, settings)
    Q = make_motion(settings.motion, sk, settings.seconds, settings.fps, seed=int(seeds[0]), idle=settings.idle)
    n = len(Q)
    renderer = Renderer(sk, cam, seed=int(seeds[1]), illumination_drift=settings.illumination_drift)
    if settings.background is not None:
        bg = load_background_image(settings.background, cam.width, cam.height)
    else:
        bg = procedural_background(cam, seed=int(seeds[2]), skeleton=sk, raycaster=renderer.raycaster)
    renderer.background = bg
    out.mkdir(parents=True, exist_ok=True)
    noise = _Noise(settings.noise_sigma, cam.width, cam.height, np.random.default_rng(int(seeds[3])))
    video_path = out / ("frames" if settings.video == "png" else f"video.{settings.video}")
    for stale in ("video.mp4", "video.avi"):  # outputs of an earlier run into the same folder
        if (out / stale).exists() and out / stale != video_path:
            (out / stale).unlink()
    if (out / "frames").is_dir():
        for f in (out / "frames").glob("*.png"):
            f.unlink()
        if video_path != out / "frames" and not any((out / "frames").iterdir()):
            (out / "frames").rmdir()
    t0 = time.perf_counter()
    last = t0
    masks = np.empty((n, cam.height, (cam.width + 7) // 8), np.uint8)
    with VideoWriter(video_path, settings.fps, (cam.width, cam.height)) as writer:
        for i in range(n):
            t = i / settings.fps
            if settings.motion_blur:
                subs = []
                for f in (-0.25, 0.0, 0.25):  # shutter open for half the frame interval
                    j = i + f
                    j0 = int(np.clip(math.floor(j), 0, n - 1))
                    j1 = min(j0 + 1, n - 1)
                    a = float(np.clip(j - j0, 0, 1))
                    subs.append(renderer.render_layers((1 - a) * Q[j0] + a * Q[j1], t))
                layers = Layers.average(subs)
            else:
                layers = renderer.render_layers(Q[i], t)
            writer.write(noise(renderer.composite(layers, t)))
            masks[i] = np.packbits(layers.mask, axis=1)
            now = time.perf_counter()
            if progress and (now - last > 0.5 or i == n - 1):
                last = now
                print(
                    f"\rsynth: {i + 1}/{n} frames ({(i + 1) / (now - t0):.1f} frames/s)",
                    end="",
                    file=sys.stderr,
                    flush=True,
                )
    if progress:
        print(file=sys.stderr)
    import cv2

    # background.png goes through the same codec as the video (as if grabbed from the camera's own
    # video of the empty scene): otherwise the codec's colour conversion biases it by 1-5 levels
    bg_file = bg if settings.video == "png" else _through_codec(bg, out / f"_background.{settings.video}", settings.fps)
    cv2.imwrite(str(out / "background.png"), bg_file)
    default = sk.urdf_path is not None and sk.urdf_path.resolve() == DEFAULT_URDF.resolve()
    lacking = [r for r in ("head", "left_hand", "right_hand") if r not in sk.end_effectors]
    if lacking or not sk.keypoints:
        warnings.warn(f"{sk.urdf_path}: no frame of the standard name for {lacking or 'any keypoint'}: "
                      f"{out / 'scene.json'} gets no mapping for them and truth.npz has "
                      f"{len(sk.keypoints)} keypoint(s); add 'end_effectors' (and 'keypoints') to scene.json "
                      "to track it with the end-effector tracker and score it", HumimWarning, stacklevel=2)
    write_scene(
        out,
        cam,
        settings.fps,
        urdf=None if default else Path(sk.urdf_path).resolve(),
        end_effectors=sk.end_effectors,
        keypoints=None if default else sk.keypoints,
    )
    ee_names = list(sk.end_effectors)
    ee_pos = sk.frame_positions(Q[0], [sk.end_effectors[r] for r in ee_names])
    init = {
        "joints": sk.q_to_dict(Q[0]),
        "end_effectors": {r: [float(v) for v in p] for r, p in zip(ee_names, ee_pos, strict=True)},
    }
    (out / "init.json").write_text(json.dumps(init, indent=2) + "\n")
    kp_names = list(sk.keypoints)
    kp = np.stack([sk.keypoint_positions(q) for q in Q])
    save_truth(out / "truth.npz", Truth(list(sk.joint_names), Q, kp_names, kp, masks, cam.width))
    meta = {k: v for k, v in asdict(settings).items()}
    meta["frames"] = n
    meta["render_seconds"] = round(time.perf_counter() - t0, 3)
    (out / "synth.json").write_text(json.dumps(meta, indent=2) + "\n")
    return out


__all__ = ["SynthSettings", "make_clip", "default_camera", "load_skeleton", "procedural_background"]
