"""Track a clip end to end: decode, track, write ``poses.csv`` / ``summary.json`` / ``overlay.mp4``.

The result folder follows DESIGN.md. Rows are written and flushed frame by frame, so a run that
fails midway (an unreadable frame, an interrupt) keeps every frame already done, and
``summary.json`` says where and why it stopped.
"""

from __future__ import annotations

import sys
import time
import warnings
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .camera import Camera
from .exceptions import ClipError, HumimError, HumimWarning, InvalidParameter
from .export import POSES_CSV, PosesWriter
from .ik import PositionGoal, PostureGoal, solve_ik
from .io import Clip, VideoWriter, load_clip, read_json
from .observation import LikelihoodParams, ObservationModel, align_background, complete_background
from .results import ResultFolder
from .skeleton import Skeleton
from .trackers import TrackerSettings, make_tracker, refine_initial_pose


@dataclass
class TrackSummary:
    """What a tracking run did (also written as summary.json)."""

    tracker: str
    clip: str
    out: str
    frames_done: int
    frames_total: int
    fps_video: float
    frames_per_second: float
    seconds_per_frame: float
    seconds_total: float
    stage_seconds_per_frame: dict[str, float]
    settings: dict[str, Any]
    complete: bool = True
    error: str | None = None
    outputs: dict[str, str] = field(default_factory=dict)
    keyframes: list[int] = field(default_factory=list)
    init_refinement: dict[str, Any] | None = None
    keyframes_refined: list[int] = field(default_factory=list)
    background: str = ""
    mask_note: str = ""
    joint_names: list[str] = field(default_factory=list)
    keypoint_names: list[str] = field(default_factory=list)


#: an init.json end-effector this far from where the IK could put it is reported [m]
_UNREACHED_WARN = 0.02


def initial_pose(skeleton: Skeleton, init: dict[str, Any], source: str = "init.json") -> np.ndarray:
    """q at the first frame from init.json: ``joints`` (name -> rad) and/or ``end_effectors`` (role -> xyz).

    Joints not named take the rest pose. With end-effector positions, IK finds the pose nearest the
    joints (given ones, else rest) that reaches them. Values outside the joint limits are clamped and
    an end-effector the IK cannot reach within 2 cm is kept as near as it gets; both are reported
    as :class:`~humim.exceptions.HumimWarning` naming the joint or role (degrees given for radians
    show up this way).
    """
    if not isinstance(init, dict) or not (init.get("joints") or init.get("end_effectors")):
        raise ClipError(f"{source}: needs 'joints' {{name: angle}} and/or 'end_effectors' {{name: [x, y, z]}}")
    joints = init.get("joints") or {}
    if not isinstance(joints, dict):
        raise ClipError(f"{source}: 'joints' must be an object name -> angle")
    try:
        q = skeleton.q_from_dict(joints)
    except HumimError as e:
        raise ClipError(f"{source}: {e}") from e
    outside = [(n, q[i], skeleton.lower[i], skeleton.upper[i]) for i, n in enumerate(skeleton.joint_names)
               if not skeleton.lower[i] - 1e-9 <= q[i] <= skeleton.upper[i] + 1e-9]
    if outside:
        listed = ", ".join(f"{n} = {v:g} not in [{lo:.3g}, {hi:.3g}]" for n, v, lo, hi in outside[:6])
        more = f" and {len(outside) - 6} more" if len(outside) > 6 else ""
        hint = " (the values look like degrees; angles are radians)" if any(
            abs(v) > 2 * np.pi for _, v, _, _ in outside) else ""
        warnings.warn(f"{source}: joint value(s) outside the URDF limits, clamped: {listed}{more}{hint}",
                      HumimWarning, stacklevel=2)
    q = skeleton.clamp(q)
    ee = init.get("end_effectors") or {}
    if ee:
        if not isinstance(ee, dict):
            raise ClipError(f"{source}: 'end_effectors' must be an object role -> [x, y, z]")
        goals, roles = [], []
        for role, xyz in ee.items():
            frame = skeleton.end_effectors.get(role, role)
            try:
                skeleton.frame_id(frame)
                target = np.asarray(xyz, dtype=float).reshape(3)
            except (HumimError, ValueError, TypeError) as e:
                raise ClipError(f"{source}: end_effectors[{role!r}]: {e}") from e
            if not np.all(np.isfinite(target)):
                raise ClipError(f"{source}: end_effectors[{role!r}] is not finite: {xyz!r}")
            goals.append(PositionGoal(frame, target, 1.0))
            roles.append(role)
        goals.append(PostureGoal(q, 1e-4))  # the nearest such pose to the given joints (or rest)
        res = solve_ik(skeleton, goals, q)
        q = res.q
        far = [(r, e) for r, e in zip(roles, res.errors, strict=False) if e > _UNREACHED_WARN]
        if far:
            warnings.warn(f"{source}: end-effector(s) out of the skeleton's reach, started as near as it gets: "
                          + ", ".join(f"{r} {100 * e:.0f} cm off" for r, e in far)
                          + " (positions are world metres; check the camera and units)", HumimWarning, stacklevel=2)
    return skeleton.clamp(q)


#: silhouette mismatch 1 - Dice of frame 0 above which the foreground mask is reported as poor
_POOR_MASK = 0.3
_PERSON_MARGIN = 0.01  # dilation of the initial silhouette for the background completion [image widths]
_STILL_FACTOR = 2.5  # median within this many foreground thresholds of frame 0: the person stayed there
_ALIGN_MARGIN = 0.05  # where the person may be while background.png is aligned [image widths]


def _person_region(c: Clip, skeleton: Skeleton, first: np.ndarray, q0: np.ndarray, params: LikelihoodParams,
                   margin: float) -> np.ndarray:
    """(H, W) bool at the camera's size: the initial pose's silhouette dilated by ``margin`` image widths."""
    probe = ObservationModel(skeleton, c.camera, first, q0, params=params)  # no background needed here
    h, w = first.shape[:2]
    person = cv2.resize(probe.silhouette(q0).astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST)
    r = max(1, round(margin * w))
    return cv2.dilate(person, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))) > 0


def _background(c: Clip, skeleton: Skeleton, first: np.ndarray, q0: np.ndarray,
                params: LikelihoodParams) -> tuple[np.ndarray, str]:
    """The clip's background image (BGR, camera size) and a note on where it came from.

    background.png is translated onto the video when the camera has moved by a pixel or more since
    it was taken (:func:`~humim.observation.align_background`, against the median of the first
    second of video, the person's region left out: a median so that camera shake does not count).

    Without background.png: the median of the video, with the pixels where it still shows the
    person filled in from the scene around them (:func:`~humim.observation.complete_background`):
    inside the initial pose's silhouette dilated by 1 % of the image width, where the median is within
    2.5 foreground thresholds of the first frame (a median of a person who sways a little is a
    blurred copy of the person, not within one threshold). ``benchmarks/no_background.py``: on four
    synthetic clips without their background.png this halves the 2-D error of the plain median.
    """
    if c.background is not None:
        with c.frames() as reader:
            frames = [img for (i, img), _ in zip(reader, range(max(3, round(c.fps))), strict=False)]
        ref = np.median(np.stack(frames), axis=0).astype(np.uint8) if len(frames) > 1 else first
        person = _person_region(c, skeleton, first, q0, params, _ALIGN_MARGIN)
        background, (dx, dy) = align_background(c.background, ref, person)
        if dx or dy:
            return background, f"background.png, translated by ({dx:+.1f}, {dy:+.1f}) px onto the video (camera moved)"
        return background, "background.png"
    median = c.estimate_background()
    person = _person_region(c, skeleton, first, q0, params, _PERSON_MARGIN)
    background, filled = complete_background(median, first, person, _STILL_FACTOR * params.fg_threshold)
    return background, (f"median of the video; {100 * filled:.1f} % of the image (where the person never moved) "
                        f"filled in from the scene around it")


def read_keyframes(path: str | Path, skeleton: Skeleton) -> dict[int, np.ndarray]:
    """Known poses from a keyframes file: ``{"frames": {"<frame index>": <as init.json>}}``.

    Each entry, like init.json, gives ``joints`` (name -> rad; joints not named take the rest pose)
    and/or ``end_effectors`` (role -> world xyz [m], solved by IK). Returns frame index -> q (nq,)
    for :func:`track_clip`'s ``keyframes``. Errors name the file and the entry.
    """
    path = Path(path)
    frames = read_json(path).get("frames")
    if not isinstance(frames, dict) or not frames:
        raise ClipError(f"{path}: needs 'frames': {{\"<frame index>\": {{\"joints\": {{...}}}}}}")
    out: dict[int, np.ndarray] = {}
    for key, entry in frames.items():
        if not (isinstance(key, str) and key.isdigit()):
            raise ClipError(f"{path}: frames key {key!r} is not a frame index (0, 1, 2, ...)")
        out[int(key)] = initial_pose(skeleton, entry, f"{path}: frames[{key!r}]")
    return out


def draw_skeleton(image: np.ndarray, camera: Camera, skeleton: Skeleton, q: np.ndarray,
                  color: tuple[int, int, int] = (40, 255, 40)) -> np.ndarray:
    """Overlay of the skeleton at q (limb axes and keypoints, projected through ``camera``) on a copy."""
    out = image.copy()
    A, B, _ = skeleton.limb_segments(q)
    kp = skeleton.keypoint_positions(q)
    ok = camera.depth(np.concatenate([A, B, kp])) > 0.05
    a2, b2, k2 = camera.project(A), camera.project(B), camera.project(kp)
    L = len(A)
    for i in range(L):
        if ok[i] and ok[L + i]:
            cv2.line(out, tuple(np.round(a2[i]).astype(int)), tuple(np.round(b2[i]).astype(int)), color, 2,
                     cv2.LINE_AA)
    for j, p in enumerate(k2):
        if ok[2 * L + j]:
            cv2.circle(out, tuple(np.round(p).astype(int)), 4, (0, 0, 255), -1, cv2.LINE_AA)
    return out


def _progress(done: int, total: int, t0: float, final: bool = False) -> None:
    el = time.perf_counter() - t0
    fps = done / el if el > 0 else 0.0
    end = "\n" if final else "\r"
    print(f"  frame {done}/{total}  {fps:5.1f} frames/s", end=end, file=sys.stderr, flush=True)


def track_clip(
    clip: str | Path | Clip,
    out: str | Path,
    *,
    tracker: str = "end-effector",
    settings: TrackerSettings | None = None,
    overlay: bool = False,
    view: bool = False,
    max_frames: int | None = None,
    progress: bool = True,
    observation_params: Any = None,
    keyframes: Mapping[int, np.ndarray] | None = None,
) -> TrackSummary:
    """Track a clip and write the result folder ``out``. Returns the summary.

    ``keyframes`` (frame index -> joint vector (nq,) [rad], in the skeleton's q order): known poses,
    e.g. corrected by hand; before such a frame the tracker is re-initialised at its pose
    (:meth:`~humim.trackers.EndEffectorTracker.reset`), with the velocity from the keyframe one frame
    earlier if there is one, else at rest. Like init.json's pose, a keyframe is first refined on its
    frame's silhouette (``settings.init_refinement``). summary.json lists the keyframes and those
    the refinement changed.

    Raises ClipError for bad input; a failure after the first frame still leaves poses.csv with
    the frames done and a summary.json with ``complete = false`` and the error, then re-raises.
    ``out`` is written through :class:`humim.results.ResultFolder`: a second run into it is refused
    (ResultBusy), and a result already in it stays until this run has finished (when this run stops
    early, a complete earlier result stays and this run's frames go to ``<out>.incomplete``).
    """
    settings = settings if settings is not None else TrackerSettings()
    if max_frames is not None and (isinstance(max_frames, bool) or not isinstance(max_frames, int | np.integer)
                                   or max_frames < 1):
        raise InvalidParameter(f"max_frames must be a number of frames >= 1, got {max_frames!r}")
    c = clip if isinstance(clip, Clip) else load_clip(clip)
    out = Path(out)
    skeleton = c.skeleton()
    q0 = initial_pose(skeleton, c.require_init(), str(c.init_path or Path(c.folder) / "init.json"))
    keys: dict[int, np.ndarray] = {}
    for t, q in (keyframes or {}).items():
        if isinstance(t, bool) or not isinstance(t, int | np.integer) or t < 0:
            raise InvalidParameter(f"keyframe index must be a frame number >= 0, got {t!r}")
        keys[int(t)] = skeleton.check_q(q, f"keyframe {t}")
    reader = c.frames()
    total = len(reader)
    late = sorted(t for t in keys if t >= total)
    if late:
        raise InvalidParameter(f"keyframe {late[0]} is beyond the video's {total} frames ({c.video})")
    if max_frames is not None:
        total = min(total, int(max_frames))
    it = iter(reader)
    try:
        _, first = next(it)
    except StopIteration:
        raise ClipError(f"{c.video}: the video has no frames") from None
    params = observation_params if observation_params is not None else LikelihoodParams()
    background, background_note = _background(c, skeleton, first, q0, params)
    refinement = silhouette = None
    mask_note = ""  # a warning about frame 0's foreground mask, for summary.json and the report
    if settings.init_refinement.iterations > 0:
        # init.json's pose refined on the first frame's silhouette before any appearance model is learned
        silhouette = ObservationModel(skeleton, c.camera, first, q0, background=background,
                                      params=replace(params, alpha_colour=0.0, alpha_texture=0.0))
        refinement = refine_initial_pose(skeleton, silhouette, first, q0, settings.init_refinement,
                                         np.random.default_rng([settings.seed, 0x1A17]))
        q0 = refinement.q
        if progress and refinement.applied:
            print(f"  initial pose refined on frame 0: {refinement.gain:.1f} nats better, joints moved "
                  f"{refinement.joint_change_deg:.1f} deg rms", file=sys.stderr, flush=True)
        elif progress and refinement.reason.startswith("it explains"):
            print(f"  initial pose not refined: {refinement.reason}", file=sys.stderr, flush=True)
    obs = ObservationModel(skeleton, c.camera, first, q0, background=background, params=params)
    mismatch = float(obs.distances(obs.prepare(first), q0[None])["silhouette"][0])
    if mismatch > _POOR_MASK:
        mask_note = (f"frame 0's foreground mask matches the initial pose's body poorly (1 - Dice = {mismatch:.2f}; "
                     "about 0.1 on a clean synthetic clip): tracking may fail. Likely causes: "
                     f"{'no background.png (the median of the video is used); ' if c.background is None else ''}"
                     "a background.png of another exposure or camera position, a shadow or an object not in it, "
                     "clothes of the background's colour, a dim scene, or an init.json far off")
        warnings.warn(f"{c.video}: {mask_note}", HumimWarning, stacklevel=2)
    trk = make_tracker(tracker, skeleton, c.camera, obs, q0, settings)
    kp_names = list(skeleton.keypoints)
    stage: dict[str, float] = {}
    refined_keys: list[int] = []
    done = 0
    error: str | None = None
    result = ResultFolder(out, frames_total=total)  # locked; an earlier result stays until this one is done
    try:
        writer = PosesWriter(result.path / POSES_CSV, skeleton.joint_names, kp_names)
        ov = VideoWriter(result.path / "overlay.mp4", c.fps, (c.camera.width, c.camera.height)) if overlay else None
    except BaseException:
        result.close()
        raise
    live = None
    if view:
        from .viewer import LiveViewer

        live = LiveViewer(skeleton, c.camera)  # prints its URL
    t0 = time.perf_counter()

    def frames():
        yield 0, first
        yield from it

    try:
        for index, image in frames():
            if done >= total:
                break
            t_dec = time.perf_counter()
            if index in keys:
                qk = keys[index]
                if silhouette is not None:  # a keyframe is refined on its frame like init.json
                    rk = refine_initial_pose(skeleton, silhouette, image, qk, settings.init_refinement,
                                             np.random.default_rng([settings.seed, 0x1A17, index]))
                    qk = rk.q
                    if rk.applied:
                        refined_keys.append(index)
                trk.reset(qk, keys.get(index - 1))
            st = trk.step(image)
            for k, v in st.seconds.items():
                stage[k] = stage.get(k, 0.0) + v
            writer.write(index, index / c.fps, st.q, skeleton.keypoint_positions(st.q))
            if ov is not None:
                ov.write(draw_skeleton(image, c.camera, skeleton, st.q))
            if live is not None:
                truth_q = None
                if c.truth is not None and index < len(c.truth.q) and c.truth.joint_names == skeleton.joint_names:
                    truth_q = c.truth.q[index]
                live.update(image, st.q, truth_q=truth_q)
            done += 1
            stage["output"] = stage.get("output", 0.0) + (time.perf_counter() - t_dec - st.seconds["total"])
            if progress and done % 10 == 0 and done < total:
                _progress(done, total, t0)
    except (HumimError, KeyboardInterrupt) as e:
        error = f"{type(e).__name__}: {e}"
        raise
    finally:
        elapsed = time.perf_counter() - t0
        writer.close()
        if ov is not None:
            ov.close()
        if live is not None:
            live.close()
        if progress:
            _progress(done, total, t0, final=True)
        summary = TrackSummary(
            tracker=tracker, clip=str(Path(c.folder).resolve()), out=str(out), frames_done=done, frames_total=total,
            fps_video=float(c.fps), frames_per_second=done / elapsed if elapsed > 0 else 0.0,
            seconds_per_frame=elapsed / done if done else float("nan"), seconds_total=elapsed,
            stage_seconds_per_frame={k: v / max(done, 1) for k, v in stage.items()},
            settings={**asdict(settings), "ik": asdict(settings.ik)}, complete=error is None and done == total,
            error=error,
            outputs={"poses": POSES_CSV, **({"overlay": "overlay.mp4"} if overlay else {})},
            keyframes=sorted(t for t in keys if t < done),
            init_refinement=None if refinement is None else refinement.to_dict(),
            keyframes_refined=refined_keys,
            background=background_note,
            mask_note=mask_note,
            joint_names=list(skeleton.joint_names),  # poses.csv's columns, named (read_poses splits by them)
            keypoint_names=kp_names,
        )
        result.close(asdict(summary))
    return summary
