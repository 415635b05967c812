"""Track a clip end to end: decode, track, write ``poses.csv`` / ``summary.json`` / ``overlay.mp4``.

The result folder follows docs/clip-format.md. Rows are written and flushed frame by frame, so a run that
fails midway (an unreadable frame, an interrupt) keeps every frame already done, and
``summary.json`` says where and why it stopped.
"""

from __future__ import annotations

import functools
import sys
import time
import warnings
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .body import BodyShape, apply_body
from .camera import Camera
from .exceptions import ClipError, HumimError, HumimWarning, InvalidParameter
from .export import KEYPOINTS2D_NPZ, POSES_CSV, POSES_RAW_CSV, PosesWriter, write_json
from .fitting import (
    FitSettings,
    body_frames,
    decide_root,
    detector_body_prior,
    first_pose,
    fit_body,
    fit_pose,
    place_camera,
)
from .initpose import init_from_degrees as init_from_degrees
from .initpose import initial_pose as initial_pose  # humim.pipeline.initial_pose, as before
from .initpose import read_keyframes as read_keyframes
from .io import Clip, VideoWriter, load_clip, write_scene
from .observation import (
    FrameKeypoints,
    KeypointEvidence,
    LikelihoodParams,
    ObservationModel,
    align_background,
    complete_background,
)
from .reliability import FrameReliability, ReliabilitySettings
from .results import ResultFolder, closes_result_folders
from .skeleton import Skeleton
from .smoothing import KeypointGuard, SmoothingSettings, smooth_track, smooth_within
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
    root: dict[str, str] = field(default_factory=dict)
    body: dict[str, Any] = field(default_factory=dict)
    detections: dict[str, Any] = field(default_factory=dict)
    estimated: list[str] = field(default_factory=list)
    video: str = ""
    urdf: str = ""
    reliability: dict[str, Any] = field(default_factory=dict)
    views: dict[str, Any] = field(default_factory=dict)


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


def scene_background(c: Clip, det: Any, skeleton: Skeleton, first: np.ndarray, q0: np.ndarray,
                      params: LikelihoodParams) -> tuple[np.ndarray | None, str]:
    """The background image the observation model subtracts (BGR, camera size), or None, and a note on where it came
    from: the clip's background.png aligned onto the video, else the video's median completed where the person
    stood (:func:`_background`); None when the detector's person masks ``det.segmentation`` are the foreground of
    every frame (:class:`FrameMasks`: no background.png and detections with masks)."""
    if c.background is None and det is not None and det.segmentation is not None:
        return None, "none: the detector's person masks are the foreground"
    return _background(c, skeleton, first, q0, params)


def draw_skeleton(image: np.ndarray, camera: Camera, skeleton: Skeleton, q: np.ndarray,
                  color: tuple[int, int, int] = (40, 255, 40), note: str = "") -> np.ndarray:
    """Overlay of the skeleton at q (limb axes and keypoints, projected through ``camera``) on a copy;
    ``note``: a line written at the top (e.g. what was estimated rather than given)."""
    out = image.copy()
    if note:
        scale = max(0.35, out.shape[1] / 1600)
        cv2.putText(out, note, (8, int(22 * scale / 0.5)), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(out, note, (8, int(22 * scale / 0.5)), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1,
                    cv2.LINE_AA)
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


#: The body is fitted on ``FitSettings.frames`` frames (:func:`humim.fitting.fit_body`), chosen among the
#: first :data:`_BODY_SECONDS` seconds.
_BODY_SECONDS = 10.0
#: After frames without a person, the tracker starts again from the detections of the first frame with this
#: many model keypoints detected (:func:`humim.fitting.first_pose`).
REACQUIRE_KEYPOINTS = 6
#: ... when that frame's fit explains it better than the track's own pose by this many nats (a poor fit, as
#: :class:`humim.reliability.ReliabilitySettings` ``poor_fit_nats`` flags it: the track has lost the person).
REACQUIRE_MARGIN = ReliabilitySettings().poor_fit_nats


def reacquire(skeleton: Skeleton, camera: Camera, evidence: KeypointEvidence, keypoints: FrameKeypoints,
              last_good: np.ndarray, observation: Any, prepared: Any, current: np.ndarray) -> np.ndarray | None:
    """The pose to restart the tracker from when the person is back after frames flagged ``no_person``: the
    first pose the frame's detections give (:func:`humim.fitting.first_pose`, from ``last_good``, the last pose
    before the gap), or None unless it explains the prepared frame clearly better than the track's own
    ``current`` pose (nq,): by :data:`REACQUIRE_MARGIN` nats of ``observation.log_likelihood``. The person may
    never have left (a detector that missed a visible person while the fit was poor); one frame's fit then
    explains the image about as well as the track (one view cannot tell their depths apart) and a restart
    would only throw away what the track knows."""
    found = first_pose(skeleton, camera, evidence, keypoints, last_good, settings=FitSettings())
    ll = observation.log_likelihood(prepared, np.stack([found.q, np.asarray(current, dtype=float)]))
    return found.q if float(ll[0]) > float(ll[1]) + REACQUIRE_MARGIN else None


#: The default model's height [m] (``scripts/make_upper_body_urdf.py``): a plain video's scale prior.
MODEL_HEIGHT = 1.75


@dataclass
class Person:
    """What :func:`setup_person` found: the skeleton to track (root mode and body applied), the camera
    (placed when it was estimated), the first pose (nq,) [rad], the detections (or None) and their
    per-frame matches, what summary.json says about each, and the clip as tracked."""

    skeleton: Skeleton
    camera: Camera
    q0: np.ndarray
    evidence: KeypointEvidence | None
    targets: list[FrameKeypoints | None]
    detections: Any
    root: dict[str, str]
    body: dict[str, Any]
    detection_note: dict[str, Any]
    estimated: list[str]
    init_source: str
    clip: Clip  # the clip as tracked


def load_detections(c: Clip, detections: Any, out: Path | None, *, progress: bool = True,
                    max_frames: int | None = None) -> tuple[Any, dict[str, Any]]:
    """The clip's 2-D detections and a note on where they came from.

    ``detections``: a :class:`~humim.detect.Detections`, a keypoints2d.npz path, False (none), or None:
    the clip's keypoints2d.npz if there is one, else humim's detector when it is installed (written
    to ``out``/keypoints2d.npz for later runs), else none. Left/right swaps are repaired
    (:func:`humim.detect.repair_swaps`) unless the file already marks repaired frames.
    """
    from . import detect

    note: dict[str, Any] = {}
    if detections is False:
        return None, {"source": "none (turned off)"}
    if detections is None:
        cached = out / "keypoints2d.npz" if out is not None else None
        if c.keypoints2d is not None:
            detections = c.keypoints2d
        elif cached is not None and cached.is_file() and _same_video(cached, c):
            detections = cached
        elif detect.detector_available():
            if progress:
                print(f"  detecting 2-D keypoints ({detect.INSTALL_HINT.split()[-1]} detector)", file=sys.stderr,
                      flush=True)
            # the person mask too when there is no background.png (FrameMasks uses it as the foreground)
            broken: list[str] = []

            def readable() -> Iterator[tuple[int, np.ndarray]]:
                """The video's frames up to the first that cannot be decoded (the tracker reports it)."""
                try:
                    yield from c.frames()
                except ClipError as e:
                    broken.append(str(e))

            with detect.PoseDetector(world=True, segmentation=c.background is None) as det:
                found = detect.detect_video(readable(), detector=det, max_frames=max_frames, progress=progress,
                                            label="  detect")
            if broken:
                note["stopped"] = broken[0]
            if out is not None:
                detect.write_keypoints2d(out / "keypoints2d.npz", found)
            detections, note["source"] = found, f"humim detect ({found.detector})"
        else:
            return None, {"source": f"none (no keypoints2d.npz, and no detector: {detect.INSTALL_HINT})"}
    if isinstance(detections, str | Path):
        note["source"] = str(detections)
        detections = detect.read_keypoints2d(detections, _npz_camera(detections, c))
    note.setdefault("source", "given")
    if len(detections) < c.n_frames and (max_frames is None or len(detections) < max_frames):
        warnings.warn(f"{note['source']}: detections for {len(detections)} frames, the video has {c.n_frames}: "
                      "the frames after them are tracked without", HumimWarning, stacklevel=2)
    if detections.swapped is None:
        detections = detect.repair_swaps(detections)
        note["swaps_repaired"] = int(detections.swapped.sum())
    note["frames_with_person"] = int((detections.confidence.max(axis=1) > 0).sum()) if len(detections) else 0
    note["frames"] = len(detections)
    note["detector"] = detections.detector
    return detections, note


def _npz_camera(path: str | Path, c: Clip) -> str | None:
    """The camera of a keypoints2d.npz that is this clip's: its ``uv_<camera>`` for a camera of a multi-camera
    clip when the file has it, else None (the unnamed ``uv``)."""
    from . import detect

    if c.camera_name is None:
        return None
    try:
        return c.camera_name if c.camera_name in detect.keypoints2d_cameras(path) else None
    except HumimError:
        return None  # read_keypoints2d says what is wrong with the file


def _same_video(path: Path, c: Clip) -> bool:
    """Whether a cached keypoints2d.npz was made from this clip's video (frame count and size)."""
    from . import detect

    try:
        d = detect.read_keypoints2d(path, _npz_camera(path, c))
    except HumimError:
        return False
    return len(d) == c.n_frames and d.image_size in (None, (c.camera.width, c.camera.height))


def setup_person(c: Clip, first: np.ndarray, params: LikelihoodParams, *, detections: Any = None,
                 out: Path | None = None, root: str | None = None, body: BodyShape | str | None = None,
                 height: float | None = None, progress: bool = True, max_frames: int | None = None,
                 fit: FitSettings | None = None) -> Person:
    """The person before tracking: detections, root mode, first pose, body, and (for a plain video) the
    camera's placement.

    * root: ``root`` if given, else scene.json's, else decided from the detections
      (:func:`humim.fitting.decide_root`; "fixed" without detections, as for a seated patient);
    * first pose: init.json when the clip has one; else found from frame 0's detections
      (:func:`humim.fitting.first_pose`, arm configurations scored by the silhouette of frame 0 against
      the median of the video); a plain video's camera is placed then (:func:`humim.fitting.place_camera`:
      the world at the pelvis);
    * body: a :class:`~humim.body.BodyShape` as given, ``"model"`` for the URDF's own, ``"fit"``: fitted to
      the detections of up to 8 frames of the first 10 s (:func:`humim.fitting.fit_body`; the size prior
      from ``height`` [m] when given, else from the detector's metric landmarks, else the model's), or
      None: "fit" when the set-up says nothing of the person (no init.json, or a plain video), else
      "model".
    """
    fit = fit or FitSettings()
    det, det_note = load_detections(c, detections, out, progress=progress, max_frames=max_frames)
    estimated: list[str] = []
    if root is not None and root not in ("fixed", "free"):
        raise InvalidParameter(f"root must be 'fixed' or 'free', got {root!r}")
    if root is not None:
        root_note = {"mode": root, "decided_by": "given"}
    elif c.root is not None:
        root_note = {"mode": c.root, "decided_by": "scene.json"}
    elif det is not None:
        mode, why = decide_root(det.names, det.uv, det.confidence)
        root_note = {"mode": mode, "decided_by": f"detections: {why}"}
    else:
        root_note = {"mode": "fixed", "decided_by": "no detections: the root stays where the model puts it"}
    mode = root_note["mode"]
    camera = c.camera
    skeleton = c.skeleton(mode)
    floor = None if c.camera_estimated else c.floor
    evidence = KeypointEvidence(skeleton, camera, det.names, params.keypoints, floor=floor, up=skeleton.up) \
        if det is not None else None
    n = len(det) if det is not None else 0
    targets: list[FrameKeypoints | None] = [
        _targets(evidence, det, t) if evidence is not None and t < n else None
        for t in range(max(n, 1))]
    init_path = c.init_path or Path(c.folder) / "init.json"
    if init_path.is_file():
        q0 = initial_pose(skeleton, c.init, str(init_path))
        init_source = str(init_path)
        if c.camera_estimated:
            camera, q0 = _place_at_given_pose(c, det, targets, q0, params, fit, str(init_path))
            estimated += ["camera placement (the world at the pelvis at frame 0, for init.json's pose)",
                          f"camera intrinsics (horizontal field of view {_hfov(camera):.0f} deg)"]
            evidence = KeypointEvidence(skeleton, camera, det.names, params.keypoints, up=skeleton.up)
            targets = [_targets(evidence, det, t) if t < n else None for t in range(max(n, 1))]
        elif evidence is not None and targets[0] is not None and targets[0].n_detected:
            # init.json's pose is known: how far the detector is off on this video is measured there
            bias = evidence.calibrate(targets[0], skeleton.frame_positions(q0, evidence.frame_ids))
            targets = [_targets(evidence, det, t) if t < n else None for t in range(max(n, 1))]
            det_note["bias_at_frame0_torso_lengths"] = dict(zip(evidence.model_names, bias.round(3).tolist(),
                                                                 strict=True))
    else:
        if evidence is None or targets[0] is None or targets[0].n_detected < 4:
            why = "no 2-D detections" if evidence is None else "no person detected in frame 0"
            raise ClipError(f"{init_path} does not exist and the first pose cannot be found: {why} "
                            f"({det_note['source']}). Give init.json ({{\"joints\": {{name: angle}}}}, "
                            "docs/clip-format.md), or install the detector: pip install 'humim[detect]'")
        # the first pose is found with a free root (where the person is, and how far), then the root kept
        # or dropped; arm configurations are scored by frame 0's silhouette against the video's median
        free = skeleton if mode == "free" else c.skeleton("free")
        # frame 0's silhouette: the detector's person mask when it has one (no background needed), else the
        # median of the video against it
        person_mask = {"foreground": det.mask(0)} if det.segmentation is not None and c.background is None else {}
        median = c.background if c.background is not None else (None if person_mask else c.estimate_background(60))
        silhouette = replace(params, alpha_colour=0.0, alpha_texture=0.0)
        q_start = free.rest()
        for _ in range(2 if c.camera_estimated else 1):
            ev_free = KeypointEvidence(free, camera, det.names, params.keypoints, floor=floor, up=free.up)
            sil = ObservationModel(free, camera, first, free.rest(), background=median, params=silhouette,
                                   keypoints=ev_free)
            t0_free = _targets(ev_free, det, 0)
            prepared = sil.prepare(first, t0_free, **person_mask)
            found = first_pose(free, camera, ev_free, t0_free, q_start,
                               score=lambda Q, sil=sil, prepared=prepared: sil.log_likelihood(prepared, Q),
                               settings=fit)
            q_start = found.q
            if c.camera_estimated and "first pose" not in estimated:
                # the world at the person: the camera placed where the free root found them, then again
                camera, q_start = place_camera(free, camera, found.q)
                estimated += ["camera placement (the world at the pelvis at frame 0)",
                              f"camera intrinsics (horizontal field of view {_hfov(camera):.0f} deg)", "first pose"]
        if c.camera_estimated:
            evidence = KeypointEvidence(skeleton, camera, det.names, params.keypoints, up=skeleton.up)
            targets = [_targets(evidence, det, t) if t < n else None for t in range(max(n, 1))]
        else:
            estimated.append("first pose")
        q0 = found.q if mode == "free" else np.delete(found.q, free.root_joints)
        init_source = "found from frame 0's detections"
    body_note: dict[str, Any]
    if body is None:
        # fitted for a person the set-up knows nothing about (no init.json, a plain video); a person with an
        # init.json in a calibrated scene keeps the model's body unless asked ("fit"):
        # the detector's landmarks sit a few cm from where the model puts its joints (MediaPipe's elbows
        # measured ~10 % of the upper arm toward the shoulder), which would bias such a fit more than
        # proportions differ
        auto_fit = not init_path.is_file() or c.camera_estimated
        body = "fit" if auto_fit else "model"
    if isinstance(body, BodyShape):
        skeleton = apply_body(skeleton, body)
        body_note = {**body.to_json(skeleton), "fitted": False, "source": "given"}
    elif body == "model" or evidence is None:
        body_note = {"fitted": False, "source": "the model's own (URDF)" if body == "model" else
                     "the model's own (URDF): no detections to fit it to"}
    elif body == "fit":
        limit = min(len(targets), int(_BODY_SECONDS * c.fps) if c.fps else len(targets))
        if max_frames is not None:
            limit = min(limit, max_frames)
        frames = body_frames(evidence, targets[:limit], fit.frames)
        if 0 not in frames or len(frames) < 2:
            body_note = {"fitted": False, "source": "the model's own (URDF): too few frames with detections"}
        else:
            scale = 1.0 if height is None else float(height) / MODEL_HEIGHT
            # a plain video's camera was placed for the model's size: its scale is the prior's, not fitted
            prior = None
            if height is None and det.world is not None:  # the detector's metric landmarks: a size prior
                got = detector_body_prior(skeleton, det.names, det.world, det.confidence)
                if got is not None:
                    prior = got[0]
            given_root = init_path.is_file() and not c.camera_estimated and skeleton.root_joints.size
            fitted = fit_body(skeleton, camera, evidence, frames, [targets[i] for i in frames], q0, scale=scale,
                              fit_scale=False if (height is not None or c.camera_estimated) else
                              (True if given_root else None), settings=fit, prior=prior,
                              hold_root=bool(given_root) and frames[0] == 0)
            skeleton = apply_body(skeleton, fitted.body)
            q0 = fitted.q[frames.index(0)]
            body_note = {**fitted.to_dict(), "source": "fitted to the detections" + (
                " (size prior: the detector's metric landmarks)" if prior is not None else "")}
            if prior is not None:
                body_note["prior"] = prior.to_json()
            estimated.append("body (segment lengths)")
    else:
        raise InvalidParameter(f"body must be a BodyShape, 'fit', 'model' or None (decided), got {body!r}")
    return Person(skeleton, camera, skeleton.clamp(q0), evidence, targets, det, root_note, body_note, det_note,
                  estimated, init_source, c)


#: Landmark chains of the legs, drawn as the foreground a legless (upper-body) model cannot explain.
_LEG_CHAINS = (("left_hip", "left_knee", "left_ankle", "left_foot_index"),
               ("right_hip", "right_knee", "right_ankle", "right_foot_index"))
_LEG_RADIUS = 0.3  # of the thigh's image length [1]
_PERSON_MARGIN_BOX = 0.3  # the detected person's box is widened by this fraction of its larger side


class FrameMasks:
    """Per frame, what the silhouette terms see besides the foreground mask (from the detections):

    * ``foreground``: the detector's person mask (when it has one and the clip has no background.png:
      the median of a video of a moving person is a poor background, and a bystander is not the person);
    * ``ignore``: the legs (hip -> knee -> ankle -> toes, :data:`_LEG_RADIUS` of the thigh's length wide)
      when the model has none (a standing person tracked with an upper-body URDF);
    * ``person``: the detected person's box widened by :data:`_PERSON_MARGIN_BOX`: foreground blobs
      outside it (a bystander, something moving) are left out.

    Returns keyword arguments for :meth:`~humim.observation.ObservationModel.prepare`.
    """

    def __init__(self, skeleton: Skeleton, work: Camera, camera: Camera, det: Any, *, segmentation: bool) -> None:
        self.det = det
        self.work = (work.width, work.height)
        self.factor = work.width / camera.width
        names = list(det.names) if det is not None else []
        legs = ("left_knee", "right_knee", "left_ankle", "right_ankle")
        self.legless = not any(k in skeleton.keypoints for k in legs)
        self.chains = [[names.index(n) for n in chain if n in names] for chain in _LEG_CHAINS]
        self.segmentation = bool(segmentation and det is not None and det.segmentation is not None)

    def __call__(self, t: int) -> dict[str, np.ndarray]:
        det = self.det
        if det is None or t >= len(det):
            return {}
        out: dict[str, np.ndarray] = {}
        if self.segmentation:
            out["foreground"] = det.mask(t, self.work)
        uv, c = det.uv[t] * self.factor, det.confidence[t]
        ok = (c >= 0.3) & np.isfinite(uv).all(axis=1)
        if not ok.any():
            return out
        w, h = self.work
        if self.legless:
            m = np.zeros((h, w), np.uint8)
            for chain in self.chains:
                pts = [uv[i] for i in chain if ok[i]]
                if len(pts) >= 2:
                    r = max(2, round(_LEG_RADIUS * float(np.linalg.norm(pts[1] - pts[0]))))
                    for a, b in zip(pts[:-1], pts[1:], strict=True):
                        cv2.line(m, tuple(np.round(a).astype(int)), tuple(np.round(b).astype(int)), 1, 2 * r)
            if m.any():
                out["ignore"] = m > 0
        lo, hi = uv[ok].min(axis=0), uv[ok].max(axis=0)
        pad = _PERSON_MARGIN_BOX * float(max(hi - lo))
        box = np.zeros((h, w), bool)
        x0, y0 = np.maximum(np.floor(lo - pad).astype(int), 0)
        x1, y1 = np.minimum(np.ceil(hi + pad).astype(int) + 1, [w, h])
        box[y0:y1, x0:x1] = True
        out["person"] = box
        return out


def write_estimates(out: Path, c: Clip, person: Person) -> None:
    """What was estimated rather than given, as files the user can check and pass back: body.json
    (--body), scene_estimated.json (--camera), init_estimated.json (--init)."""
    if person.body.get("fitted"):
        BodyShape.from_json({k: person.body[k] for k in ("scale", "lengths", "girths")}).save(out / "body.json")
    if c.camera_estimated:
        write_scene(out, person.camera, c.fps, name="scene_estimated.json")
    if person.init_source.startswith("found"):
        sk = person.skeleton
        q = person.q0
        joints = {n: float(v) for n, v in zip(sk.joint_names, q, strict=True)}
        write_json(out / "init_estimated.json", {"joints": joints})


def _place_at_given_pose(c: Clip, det: Any, targets: list[FrameKeypoints | None], q0: np.ndarray,
                         params: LikelihoodParams, fit: FitSettings, source: str) -> tuple[Camera, np.ndarray]:
    """A plain video with an init.json (joints, e.g. from ``humim init``): the person placed in front of
    the uncalibrated camera where frame 0's detections say, in init.json's pose (the free root alone
    fitted, the joints held), then the world put at their pelvis (:func:`humim.fitting.place_camera`).
    Returns the camera and the pose (nq,) of the clip's skeleton."""
    if det is None or targets[0] is None or targets[0].n_detected < 4:
        raise ClipError(f"{source}: a plain video's camera is placed from frame 0's 2-D detections, and there are "
                        "none: pass the camera with --camera (a scene.json or calibration), or install the detector "
                        "(pip install 'humim[detect]')")
    free = c.skeleton("free")
    joints = np.setdiff1d(np.arange(free.nq), free.root_joints)
    q = np.zeros(free.nq)
    q[joints] = q0[:len(joints)] if len(q0) == len(joints) else np.delete(q0, free.root_joints)
    sigma = np.full(free.nq, 1e-3)  # the joints as init.json gives them
    sigma[free.root_joints] = fit.root_sigma
    ev = KeypointEvidence(free, c.camera, det.names, params.keypoints, up=free.up)
    placed = fit_pose(free, c.camera, ev, _targets(ev, det, 0), q, fit, sigma=sigma)
    camera, q_world = place_camera(free, c.camera, placed.q)
    return camera, (q_world if q0.shape == (free.nq,) else np.delete(q_world, free.root_joints))


def _targets(evidence: KeypointEvidence, det: Any, t: int) -> FrameKeypoints:
    """Frame t's detections matched to the model (with the detector's metric landmarks when it has them)."""
    return evidence.frame(det.uv[t], det.confidence[t], None if det.world is None else det.world[t])


def _hfov(camera: Camera) -> float:
    return float(np.degrees(2 * np.arctan(0.5 * camera.width / camera.K[0, 0])))


@closes_result_folders  # the result folder opened below is settled and unlocked however track_clip ends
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
    detections: Any = None,
    body: BodyShape | str | None = None,
    root: str | None = None,
    height: float | None = None,
) -> TrackSummary:
    """Track a clip and write the result folder ``out``. Returns the summary.

    The person is set up first (:func:`setup_person`): ``detections`` (None: the clip's keypoints2d.npz,
    else humim's detector when installed; False: none; or a Detections / path), ``root`` ("fixed",
    "free", None: scene.json's or decided), ``body`` ("fit", "model", a :class:`~humim.body.BodyShape`,
    or None: decided), ``height`` [m] (the person's, for a plain video's scale); a clip
    without init.json gets its first pose from the detections, a video without a calibrated camera its
    camera placed at the person. summary.json says what was estimated; the fitted body is written to
    ``body.json``, an estimated camera to ``scene_estimated.json`` and an estimated first pose to
    ``init_estimated.json`` (reusable as ``--body``, ``--camera``, ``--init``).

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
    reader = c.frames()
    total = len(reader)
    if max_frames is not None:
        total = min(total, int(max_frames))
    # locked; an earlier result stays until this one is done; its detections are reused (humim.results)
    result = ResultFolder(out, frames_total=total, reuse=(KEYPOINTS2D_NPZ,))
    it = iter(reader)
    try:
        _, first = next(it)
    except StopIteration:
        raise ClipError(f"{c.video}: the video has no frames") from None
    params = observation_params if observation_params is not None else LikelihoodParams()
    person = setup_person(c, first, params, detections=detections, out=result.path, root=root, body=body, height=height,
                          progress=progress, max_frames=max_frames)
    c = replace(person.clip, camera=person.camera)  # placed, for a plain video
    skeleton, q0, evidence, targets = person.skeleton, person.q0, person.evidence, person.targets
    keys: dict[int, np.ndarray] = {}
    for t, q in (keyframes or {}).items():
        if isinstance(t, bool) or not isinstance(t, int | np.integer) or t < 0:
            raise InvalidParameter(f"keyframe index must be a frame number >= 0, got {t!r}")
        keys[int(t)] = skeleton.check_q(q, f"keyframe {t}")
    late = sorted(t for t in keys if t >= len(reader))
    if late:
        raise InvalidParameter(f"keyframe {late[0]} is beyond the video's {len(reader)} frames ({c.video})")
    write_estimates(result.path, c, person)

    def frame_keypoints(t: int) -> FrameKeypoints | None:
        return targets[t] if t < len(targets) else None

    background, background_note = scene_background(c, person.detections, skeleton, first, q0, params)
    factor = min(1.0, params.work_width / c.camera.width)
    masks = FrameMasks(skeleton, c.camera.scaled(factor) if factor < 1 else c.camera, c.camera, person.detections,
                       segmentation=c.background is None)
    refinement = silhouette = None
    mask_note = ""  # a warning about frame 0's foreground mask, for summary.json and the report
    if settings.init_refinement.iterations > 0:
        # init.json's pose refined on the first frame's silhouette before any appearance model is learned (the
        # silhouette only: a pose found from the detections already fits them, and init.json's is the user's)
        silhouette = ObservationModel(skeleton, c.camera, first, q0, background=background,
                                      params=replace(params, alpha_colour=0.0, alpha_texture=0.0))
        prepared0 = silhouette.prepare(first, **masks(0))
        refinement = refine_initial_pose(skeleton, silhouette, prepared0, q0, settings.init_refinement,
                                         np.random.default_rng([settings.seed, 0x1A17]))
        q0 = refinement.q
        if progress and refinement.applied:
            print(f"  initial pose refined on frame 0: {refinement.gain:.1f} nats better, joints moved "
                  f"{refinement.joint_change_deg:.1f} deg rms", file=sys.stderr, flush=True)
        elif progress and refinement.reason.startswith("it explains"):
            print(f"  initial pose not refined: {refinement.reason}", file=sys.stderr, flush=True)
    obs = ObservationModel(skeleton, c.camera, first, q0, background=background, params=params, keypoints=evidence)
    mismatch = float(obs.distances(obs.prepare(first, **masks(0)), q0[None])["silhouette"][0])
    if mismatch > _POOR_MASK:
        mask_note = (f"frame 0's foreground mask matches the initial pose's body poorly (1 - Dice = {mismatch:.2f}; "
                     "about 0.1 on a clean synthetic clip): tracking may fail. Likely causes: "
                     f"{'no background.png (the median of the video is used); ' if c.background is None else ''}"
                     "a background.png of another exposure or camera position, a shadow or an object not in it, "
                     "clothes of the background's colour, a dim scene, or an init.json far off")
        warnings.warn(f"{c.video}: {mask_note}", HumimWarning, stacklevel=2)
    if settings.keypoint_fraction is None:  # jumps to detections without a background plate (TrackerSettings)
        settings = replace(settings, keypoint_fraction=settings.detection_fraction if c.background is None else 0.0)
    trk = make_tracker(tracker, skeleton, c.camera, obs, q0, settings)
    kp_names = list(skeleton.keypoints)
    stage: dict[str, float] = {}
    refined_keys: list[int] = []
    done = 0
    error: str | None = None
    # per frame: uncertainty and flags (humim.reliability); poses.csv smoothed when the run ends, the frames
    # as tracked kept in poses_raw.csv (humim.smoothing)
    trust = FrameReliability(skeleton, c.camera, obs, settings.n_particles, c.fps, detections=evidence is not None)
    writer = PosesWriter(result.path / POSES_CSV, skeleton.joint_names, kp_names, raw=result.path / POSES_RAW_CSV,
                         finish=functools.partial(smooth_track, fps=c.fps, keypoints_of=skeleton.keypoint_positions,
                                                  lower=skeleton.lower, upper=skeleton.upper, known=sorted(keys)))
    ov = VideoWriter(result.path / "overlay.mp4", c.fps, (c.camera.width, c.camera.height)) if overlay else None
    overlay_note = ("estimated, not given: " + "; ".join(e.split(" (")[0] for e in person.estimated)) \
        if person.estimated else ""
    live = None
    if view:
        from .viewer import LiveViewer

        live = LiveViewer(skeleton, c.camera)  # prints its URL
    t0 = time.perf_counter()
    absent = False  # frames without a person since the last one with them
    last_good = current = q0
    reacquired: list[int] = []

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
                    rk = refine_initial_pose(skeleton, silhouette, silhouette.prepare(image, **masks(index)), qk,
                                             settings.init_refinement,
                                             np.random.default_rng([settings.seed, 0x1A17, index]))
                    qk = rk.q
                    if rk.applied:
                        refined_keys.append(index)
                trk.reset(qk, keys.get(index - 1))
            t_prep = time.perf_counter()
            prepared = obs.prepare(image, frame_keypoints(index), **masks(index))
            t_prep = time.perf_counter() - t_prep
            if index not in keys and absent and evidence is not None and (kp := frame_keypoints(index)) is not None \
                    and kp.n_detected >= REACQUIRE_KEYPOINTS:
                # the person is back after frames without them: start again from where the detections say
                again = reacquire(skeleton, c.camera, evidence, kp, last_good, obs, prepared, current)
                if again is not None:
                    trk.reset(again)
                    reacquired.append(index)
                absent = False
            st = trk.step(prepared)
            for k, v in st.seconds.items():
                stage[k] = stage.get(k, 0.0) + v
            stage["prepare"] = stage.get("prepare", 0.0) + t_prep
            t_rel = time.perf_counter()
            kp_est = skeleton.keypoint_positions(st.q)
            assessed = trust(index, st, prepared, kp_est)
            rel = time.perf_counter() - t_rel
            stage["reliability"] = stage.get("reliability", 0.0) + rel
            writer.write(index, index / c.fps, st.q, kp_est, assessed.sd, assessed.flags)
            current = st.q
            if "no_person" in assessed.flags:
                absent = True
            elif not absent:
                last_good = st.q
            if ov is not None:
                ov.write(draw_skeleton(image, c.camera, skeleton, st.q, note=overlay_note))
            if live is not None:
                truth_q = None
                if c.truth is not None and index < len(c.truth.q) and c.truth.joint_names == skeleton.joint_names:
                    truth_q = c.truth.q[index]
                live.update(image, st.q, truth_q=truth_q)
            done += 1
            stage["output"] = stage.get("output", 0.0) + (time.perf_counter() - t_dec - st.seconds["total"] - t_prep
                                                          - rel)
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
            root=person.root,
            body=person.body,
            detections=person.detection_note,
            estimated=person.estimated,
            video=str(Path(c.video).resolve()),
            urdf=str(Path(c.urdf).resolve()),
            reliability={**trust.summary(), "reacquired_at": reacquired,
                         "raw": POSES_RAW_CSV if writer.finished is not None else None,
                         "smoothing": asdict(SmoothingSettings()) if writer.finished is not None else None},
        )
        result.close(asdict(summary))
    return summary


# ---------------------------------------------------------------------------------------------- several views
#: With several views (or depth) the motion noise along the reference camera's axis is the same as across it:
#: that axis is observed now (TrackerSettings.ee_depth_sigma keeps one camera's particles from drifting in depth).
_OBSERVED_DEPTH = True
#: ... and the elbows are tracked beside head and hands (TrackerSettings.track_elbows): the views see them.
_TRACK_ELBOWS = True
#: ... and poses.csv is smoothed as much as the keypoints, now measured, allow (:func:`humim.smoothing.smooth_within`):
#: one camera's estimate wanders in depth for many frames and its heavy smoothing (accel 0.15) takes some of that
#: out, but with the depth seen the estimate follows the motion, and that smoothing lags it (docs/views.md).
_VIEWS_SMOOTHING = KeypointGuard()


def tile_views(images: Sequence[np.ndarray], height: int | None = None) -> np.ndarray:
    """The views' images side by side (BGR), each scaled to ``height`` (default the first's) [px]."""
    h = int(height or images[0].shape[0])
    out = []
    for img in images:
        if img.shape[0] != h:
            w = max(1, round(img.shape[1] * h / img.shape[0]))
            img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
        out.append(img)
    return np.concatenate(out, axis=1)


def _view_detections(clips: Sequence[Clip], detections: Any, out: Path, progress: bool, max_frames: int | None
                     ) -> tuple[list[Any], list[dict[str, Any]]]:
    """Each view's detections and note (:func:`load_detections` per view): ``detections`` False (none), a
    keypoints2d.npz holding ``uv_<camera>`` per view, a mapping camera name -> Detections or path, or None (the
    clip's keypoints2d.npz, an earlier run's in ``out``, else humim's detector per view). Detections found now
    are written to ``out``/keypoints2d.npz, one ``uv_<camera>`` per view."""
    from . import detect

    dets, notes, found = [], [], {}
    cached = out / KEYPOINTS2D_NPZ
    several = len(clips) > 1
    for c in clips:
        name = c.camera_name or "camera"
        given = detections.get(name) if isinstance(detections, Mapping) else detections
        if given is None:
            if cached.is_file() and _same_video(cached, c) and (_npz_camera(cached, c) or not several):
                given = cached  # an earlier run's, reused
            elif c.keypoints2d is not None and (_npz_camera(c.keypoints2d, c) or c.camera_name is None):
                given = c.keypoints2d
            elif detect.detector_available():
                given = found[name] = _run_detector(c, progress, max_frames)
            else:
                given = False
        elif isinstance(given, str | Path) and several and not isinstance(detections, Mapping) \
                and not _npz_camera(given, c):  # one file for every view: it must hold this camera's
            raise ClipError(f"{given}: no detections of camera {name!r} (uv_{name}, confidence_{name}); "
                            f"{len(clips)} views need one per camera")
        det, note = load_detections(c, given, None, progress=progress, max_frames=max_frames)
        if name in found:
            note["source"] = f"humim detect ({found[name].detector})"
        elif given is False and detections is None:
            note["source"] = f"none (no keypoints2d.npz for this camera, and no detector: {detect.INSTALL_HINT})"
        dets.append(det)
        notes.append(note)
    if found:
        detect.write_keypoints2d(cached, {n: d for n, d in zip([c.camera_name or "camera" for c in clips], dets,
                                                                strict=True) if d is not None})
    return dets, notes


def _run_detector(c: Clip, progress: bool, max_frames: int | None) -> Any:
    """humim's detector over one view's video (the person mask too without a background image)."""
    from . import detect

    if progress:
        print(f"  detecting 2-D keypoints in {c.camera_name or c.video.name}", file=sys.stderr, flush=True)
    with detect.PoseDetector(world=True, segmentation=c.background is None) as det:
        return detect.detect_video(c.frames(), detector=det, max_frames=max_frames, progress=progress,
                                   label=f"  detect {c.camera_name or ''}".rstrip())


def _view_evidence(c: Clip, skeleton: Skeleton, det: Any, params: LikelihoodParams, q0: np.ndarray,
                   calibrate: bool) -> tuple[KeypointEvidence | None, list[FrameKeypoints | None], list[float]]:
    """A view's keypoint evidence for the tracked skeleton and its per-frame matches; with ``calibrate`` (a
    known first pose) the detector's bias at frame 0 is measured as :func:`setup_person` does."""
    if det is None:
        return None, [None], []
    ev = KeypointEvidence(skeleton, c.camera, det.names, params.keypoints, floor=c.floor, up=skeleton.up)
    n = len(det)
    targets: list[FrameKeypoints | None] = [_targets(ev, det, t) for t in range(n)] or [None]
    bias: list[float] = []
    if calibrate and targets[0] is not None and targets[0].n_detected:
        bias = ev.calibrate(targets[0], skeleton.frame_positions(q0, ev.frame_ids)).round(3).tolist()
        targets = [_targets(ev, det, t) for t in range(n)]
    return ev, targets, bias


def _measured_body(clips: Sequence[Clip], dets: Sequence[Any], params: LikelihoodParams, body: Any,
                   root: str | None, max_frames: int | None) -> tuple[BodyShape, dict[str, Any]] | None:
    """With detections in two or more views, the body measured from their triangulation
    (:func:`humim.multiview.measure_body` over the frames of the first :data:`_BODY_SECONDS`) when it would be
    fitted (``body`` "fit", or None and nothing says who is filmed: no init.json, or a free root, as
    :func:`setup_person` decides); else None."""
    from .multiview import measure_body, triangulate_keypoints

    used = [(c, d) for c, d in zip(clips, dets, strict=True) if d is not None]
    if len(used) < 2 or not (body is None or body == "fit"):
        return None
    c0 = clips[0]
    if body is None:
        mode = root or c0.root or (decide_root(dets[0].names, dets[0].uv, dets[0].confidence)[0]
                                   if dets[0] is not None else "fixed")
        init_path = c0.init_path or Path(c0.folder) / "init.json"
        if init_path.is_file() and mode != "free" and not c0.camera_estimated:
            return None
    sk = c0.skeleton()
    evs = [KeypointEvidence(sk, c.camera, d.names, params.keypoints) for c, d in used]
    n = min(len(d) for _, d in used)
    n = min(n, int(_BODY_SECONDS * c0.fps) if c0.fps else n)
    if max_frames is not None:
        n = min(n, max_frames)
    points = [triangulate_keypoints([c.camera for c, _ in used], [_targets(e, d, t) for e, (_, d) in
                                                                  zip(evs, used, strict=True)]) for t in range(n)]
    shape, notes = measure_body(sk, evs[0].model_names, points)
    return (shape, notes) if shape.lengths else None


@closes_result_folders
def track_views(
    clip: str | Path | Sequence[Clip],
    out: str | Path,
    *,
    views: Sequence[str] | None = None,
    depth: bool | None = None,
    tracker: str = "end-effector",
    settings: TrackerSettings | None = None,
    overlay: bool = False,
    view: bool = False,
    max_frames: int | None = None,
    progress: bool = True,
    observation_params: LikelihoodParams | None = None,
    depth_params: Any = None,
    detections: Any = None,
    body: BodyShape | str | None = None,
    root: str | None = None,
    height: float | None = None,
) -> TrackSummary:
    """Track a clip seen by several synchronised cameras (and/or a depth camera); write the result folder ``out``.

    ``clip``: a multi-camera clip folder (scene.json ``"cameras"``, ``videos/<name>.mp4``,
    ``backgrounds/<name>.png``, ``depth/<name>/``: docs/clip-format.md) or a single-camera one, or its views
    (:func:`humim.io.load_views`). ``views``: the cameras to use, in order (default all); the first is the
    reference view (the tracker's state is in its camera frame, the person is set up in it:
    :func:`setup_person`). ``depth``: use the views' depth images (None: when the clip has them; True:
    required). ``detections``: as :func:`track_clip`'s, per view (a keypoints2d.npz with ``uv_<camera>``, a
    mapping camera -> Detections or path, False, or None: the clip's, else humim's detector on every view).

    Every view's observation model scores the same particles and their log-likelihoods add
    (:class:`humim.multiview.MultiViewObservation`); with detections in two or more views the model keypoints
    are triangulated (with depth: read off the depth image) and the end-effector tracker's jumps go to those
    3-D points. The result folder is :func:`track_clip`'s (poses.csv in world metres, summary.json with
    ``views``: the cameras, their backgrounds and detections); ``overlay.mp4`` shows the views side by side.
    """
    from .io import load_views
    from .multiview import MultiViewObservation
    from .observation.depth import DepthParams, DepthTerm

    settings = settings if settings is not None else TrackerSettings()
    if max_frames is not None and (isinstance(max_frames, bool) or not isinstance(max_frames, int | np.integer)
                                   or max_frames < 1):
        raise InvalidParameter(f"max_frames must be a number of frames >= 1, got {max_frames!r}")
    clips = list(clip) if not isinstance(clip, str | Path) else load_views(clip, list(views) if views else None)
    if not clips:
        raise InvalidParameter("track_views needs at least one view")
    if not isinstance(clip, str | Path) and views:
        by_name = {c.camera_name: c for c in clips}
        missing = [v for v in views if v not in by_name]
        if missing:
            raise InvalidParameter(f"views {missing} not among the clips given ({', '.join(map(str, by_name))})")
        clips = [by_name[v] for v in views]
    names = [c.camera_name or "camera" for c in clips]
    if any(c.camera_estimated for c in clips):
        raise ClipError(f"{clips[0].folder}: several views need calibrated cameras (scene.json 'cameras')")
    use_depth = [c.depth is not None for c in clips] if depth is None else [bool(depth)] * len(clips)
    if depth:
        lacking = [n for n, c in zip(names, clips, strict=True) if c.depth is None]
        if len(lacking) == len(clips):
            raise ClipError(f"{clips[0].folder}: no depth images for {', '.join(lacking)} (depth/ or depth/<camera>/)")
        use_depth = [c.depth is not None for c in clips]
    out = Path(out)
    readers = [c.frames() for c in clips]
    total = min(len(r) for r in readers)
    if max_frames is not None:
        total = min(total, int(max_frames))
    result = ResultFolder(out, frames_total=total, reuse=(KEYPOINTS2D_NPZ,))
    its = [iter(r) for r in readers]
    firsts = []
    for c, it in zip(clips, its, strict=True):
        try:
            firsts.append(next(it)[1])
        except StopIteration:
            raise ClipError(f"{c.video}: the video has no frames") from None
    params = observation_params if observation_params is not None else LikelihoodParams()
    dparams = depth_params if depth_params is not None else DepthParams()
    dets, det_notes = _view_detections(clips, detections, result.path, progress, max_frames)
    if sum(d is not None for d in dets) >= 2:  # keypoints located in 3-D: their term weighs more (KeypointParams)
        params = replace(params, keypoints=replace(params.keypoints, alpha=params.keypoints.alpha_views))
    measured = _measured_body(clips, dets, params, body, root, max_frames)
    if measured is not None:
        body = measured[0]
    person = setup_person(clips[0], firsts[0], params, detections=dets[0] if dets[0] is not None else False,
                          out=None, root=root, body=body, height=height, progress=progress, max_frames=max_frames)
    person.detection_note.update({k: v for k, v in det_notes[0].items() if k not in person.detection_note})
    if det_notes[0].get("source"):
        person.detection_note["source"] = det_notes[0]["source"]  # (setup_person saw them as given)
    clips[0] = person.clip
    if measured is not None:
        person.body = {**measured[0].to_json(), "fitted": True, "segments": measured[1],
                       "source": f"measured from the detections triangulated in {sum(d is not None for d in dets)} "
                                 "views (segment lengths: medians over the first frames)"}
        person.estimated.append("body (segment lengths, from the views' triangulated detections)")
    skeleton, q0 = person.skeleton, person.q0
    known_first = not person.init_source.startswith("found")
    evidence: list[KeypointEvidence | None] = [person.evidence]
    targets: list[list[FrameKeypoints | None]] = [person.targets]
    view_notes: dict[str, Any] = {names[0]: {"detections": person.detection_note}}
    for c, det, note, name in zip(clips[1:], dets[1:], det_notes[1:], names[1:], strict=True):
        ev, tg, bias = _view_evidence(c, skeleton, det, params, q0, known_first)
        if bias and ev is not None:
            note["bias_at_frame0_torso_lengths"] = dict(zip(ev.model_names, bias, strict=True))
        evidence.append(ev)
        targets.append(tg)
        view_notes[name] = {"detections": note}
    write_estimates(result.path, clips[0], person)

    def frame_keypoints(v: int, t: int) -> FrameKeypoints | None:
        return targets[v][t] if t < len(targets[v]) else None

    backgrounds, masks = [], []
    for c, first, det, name in zip(clips, firsts, dets, names, strict=True):
        bg, note = scene_background(c, det, skeleton, first, q0, params)
        backgrounds.append(bg)
        view_notes[name]["background"] = note
        factor = min(1.0, params.work_width / c.camera.width)
        masks.append(FrameMasks(skeleton, c.camera.scaled(factor) if factor < 1 else c.camera, c.camera, det,
                                segmentation=c.background is None))
    depth_readers = [c.depth_frames() if u else None for c, u in zip(clips, use_depth, strict=True)]

    def depth_at(t: int) -> list[np.ndarray | None]:
        return [r[t] if r is not None and t < len(r) else None for r in depth_readers]

    def prepare(model: MultiViewObservation, images: Sequence[np.ndarray], t: int) -> Any:
        return model.prepare(images, [frame_keypoints(v, t) for v in range(len(clips))],
                             masks=[m(t) for m in masks], depth=depth_at(t))

    refinement = None
    mask_note = ""
    if settings.init_refinement.iterations > 0:
        sil_params = replace(params, alpha_colour=0.0, alpha_texture=0.0)
        silhouette = MultiViewObservation(
            [ObservationModel(skeleton, c.camera, f, q0, background=bg, params=sil_params)
             for c, f, bg in zip(clips, firsts, backgrounds, strict=True)], names=names)
        refinement = refine_initial_pose(skeleton, silhouette, prepare(silhouette, firsts, 0), q0,
                                         settings.init_refinement, np.random.default_rng([settings.seed, 0x1A17]))
        q0 = refinement.q
        if progress and refinement.applied:
            print(f"  initial pose refined on frame 0 of {len(clips)} views: {refinement.gain:.1f} nats better, "
                  f"joints moved {refinement.joint_change_deg:.1f} deg rms", file=sys.stderr, flush=True)
    models = [ObservationModel(skeleton, c.camera, f, q0, background=bg, params=params, keypoints=ev)
              for c, f, bg, ev in zip(clips, firsts, backgrounds, evidence, strict=True)]
    depth_terms = [DepthTerm(skeleton, c.camera, dparams) if u else None for c, u in zip(clips, use_depth, strict=True)]
    obs = MultiViewObservation(models, depth_terms, names)
    frame0 = prepare(obs, firsts, 0)
    mismatch = obs.distances(frame0, q0[None])
    per_view = [float(m.distances(f, q0[None])["silhouette"][0]) for m, f in zip(models, frame0.views, strict=True)]
    for name, d in zip(names, per_view, strict=True):
        view_notes[name]["silhouette_mismatch_frame0"] = round(d, 3)
    if float(mismatch["silhouette"][0]) > _POOR_MASK:
        worst = names[int(np.argmax(per_view))]
        mask_note = (f"frame 0's foreground masks match the initial pose's body poorly (1 - Dice = "
                     f"{', '.join(f'{n} {d:.2f}' for n, d in zip(names, per_view, strict=True))}; about 0.1 on a "
                     f"clean synthetic clip; worst: {worst}): tracking may fail (see track_clip's causes)")
        warnings.warn(f"{clips[0].folder}: {mask_note}", HumimWarning, stacklevel=2)
    located = frame0.points3d is not None or (sum(d is not None for d in dets) >= 2) or (
        dets[0] is not None and use_depth[0])
    if settings.keypoint_fraction is None:  # jumps to the keypoints located in 3-D; to rays as track_clip decides
        settings = replace(settings, keypoint_fraction=settings.detection_fraction if located or
                           clips[0].background is None else 0.0)
    if _OBSERVED_DEPTH and (len(clips) > 1 or any(use_depth)):
        settings = replace(settings, ee_depth_sigma=settings.ee_sigma)
        if settings.track_elbows is None:
            settings = replace(settings, track_elbows=_TRACK_ELBOWS)
    trk = make_tracker(tracker, skeleton, clips[0].camera, obs, q0, settings)
    kp_names = list(skeleton.keypoints)
    stage: dict[str, float] = {}
    done = 0
    error: str | None = None
    n_located = 0
    # per frame: uncertainty (every view's information) and flags (the reference view's mask, detections and
    # hand terms); poses.csv smoothed when the run ends, as tracked in poses_raw.csv -- as in track_clip
    trust = FrameReliability(skeleton, clips[0].camera, models[0], settings.n_particles, clips[0].fps,
                             detections=evidence[0] is not None, more_cameras=[c.camera for c in clips[1:]])
    smoothing: dict[str, Any] = {}  # what the smoothing did, for summary.json

    def finish(track: Any) -> Any:
        """poses.csv from the frames as tracked: with several views or depth, smoothed within the keypoints."""
        kw = {"keypoints_of": skeleton.keypoint_positions, "lower": skeleton.lower, "upper": skeleton.upper}
        if len(clips) > 1 or any(use_depth):
            smoothed, chosen = smooth_within(track, clips[0].fps, _VIEWS_SMOOTHING, **kw)
            smoothing.update({**chosen.to_dict(), "guard": asdict(_VIEWS_SMOOTHING)})
            return smoothed
        smoothing.update(asdict(SmoothingSettings()))
        return smooth_track(track, clips[0].fps, **kw)

    writer = PosesWriter(result.path / POSES_CSV, skeleton.joint_names, kp_names, raw=result.path / POSES_RAW_CSV,
                         finish=finish)
    h0 = clips[0].camera.height
    ov = None
    if overlay:
        size = tile_views(firsts, h0).shape[1::-1]
        ov = VideoWriter(result.path / "overlay.mp4", clips[0].fps, (int(size[0]), int(size[1])))
    live = None
    if view:
        from .viewer import LiveViewer

        live = LiveViewer(skeleton, clips[0].camera, cameras=[c.camera for c in clips[1:]])
    t0 = time.perf_counter()
    absent = False  # frames without a person since the last one with them (as track_clip)
    last_good = current = q0
    reacquired: list[int] = []

    def frames() -> Iterator[tuple[int, list[np.ndarray]]]:
        yield 0, firsts
        for got in zip(*its, strict=False):
            yield got[0][0], [img for _, img in got]

    try:
        for index, images in frames():
            if done >= total:
                break
            t_dec = time.perf_counter()
            frame = frame0 if index == 0 else prepare(obs, images, index)
            if absent and evidence[0] is not None and (kp := frame_keypoints(0, index)) is not None \
                    and kp.n_detected >= REACQUIRE_KEYPOINTS:
                # the person is back: start again from where the reference view's detections say
                again = reacquire(skeleton, clips[0].camera, evidence[0], kp, last_good, obs, frame, current)
                if again is not None:
                    trk.reset(again)
                    reacquired.append(index)
                absent = False
            n_located += frame.points3d.n_located if frame.points3d is not None else 0
            st = trk.step(frame)
            for k, v in st.seconds.items():
                stage[k] = stage.get(k, 0.0) + v
            stage["prepare"] = stage.get("prepare", 0.0) + (time.perf_counter() - t_dec - st.seconds["total"])
            t_out = time.perf_counter()
            kp_est = skeleton.keypoint_positions(st.q)
            assessed = trust(index, st, frame.views[0], kp_est)
            writer.write(index, index / clips[0].fps, st.q, kp_est, assessed.sd, assessed.flags)
            current = st.q
            if "no_person" in assessed.flags:
                absent = True
            elif not absent:
                last_good = st.q
            if ov is not None:
                ov.write(tile_views([draw_skeleton(img, c.camera, skeleton, st.q, note=name)
                                     for img, c, name in zip(images, clips, names, strict=True)], h0))
            if live is not None:
                truth = clips[0].truth
                truth_q = truth.q[index] if truth is not None and index < len(truth.q) and \
                    truth.joint_names == skeleton.joint_names else None
                live.update(images[0], st.q, truth_q=truth_q, images=images[1:])
            done += 1
            stage["output"] = stage.get("output", 0.0) + time.perf_counter() - t_out
            if progress and done % 10 == 0 and done < total:
                _progress(done, total, t0)
    except (HumimError, KeyboardInterrupt) as e:
        error = f"{type(e).__name__}: {e}"
        raise
    finally:
        elapsed = time.perf_counter() - t0
        writer.close()
        for r in readers:
            r.close()
        if ov is not None:
            ov.close()
        if live is not None:
            live.close()
        if progress:
            _progress(done, total, t0, final=True)
        c0 = clips[0]
        for name, c, u in zip(names, clips, use_depth, strict=True):
            view_notes[name].update({"video": str(c.video), "depth": str(c.depth) if u and c.depth else None})
        summary = TrackSummary(
            tracker=tracker, clip=str(Path(c0.folder).resolve()), out=str(out), frames_done=done, frames_total=total,
            fps_video=float(c0.fps), frames_per_second=done / elapsed if elapsed > 0 else 0.0,
            seconds_per_frame=elapsed / done if done else float("nan"), seconds_total=elapsed,
            stage_seconds_per_frame={k: v / max(done, 1) for k, v in stage.items()},
            settings={**asdict(settings), "ik": asdict(settings.ik), "depth": asdict(dparams) if any(use_depth)
                      else None},
            complete=error is None and done == total, error=error,
            outputs={"poses": POSES_CSV, **({"overlay": "overlay.mp4"} if overlay else {})},
            init_refinement=None if refinement is None else refinement.to_dict(),
            background=view_notes[names[0]]["background"], mask_note=mask_note,
            joint_names=list(skeleton.joint_names), keypoint_names=kp_names, root=person.root, body=person.body,
            detections=person.detection_note, estimated=person.estimated, video=str(Path(c0.video).resolve()),
            urdf=str(Path(c0.urdf).resolve()),
            views={"names": names, "reference": names[0], "depth": [n for n, u in zip(names, use_depth, strict=True)
                                                                    if u],
                   "keypoints_located_per_frame": n_located / max(done, 1), "per_view": view_notes,
                   "keypoint_alpha": params.keypoints.alpha},
            reliability={**trust.summary(), "reacquired_at": reacquired,
                         "raw": POSES_RAW_CSV if writer.finished is not None else None,
                         "smoothing": smoothing if writer.finished is not None else None},
        )
        result.close(asdict(summary))
    return summary
