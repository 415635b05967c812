"""Live mode: a camera (or a video played as one) in, tracking and feedback on screen as it happens.

The session is three threads joined by one-frame mailboxes (:class:`LatestFrame`) that keep only the
newest item: a frame that arrives while the previous one still waits replaces it and is counted as
dropped. Nothing is ever queued, so however slowly the tracker runs it always works on a frame at
most one frame interval old.

* **capture** (:class:`CaptureThread`): reads the source (``cv2.VideoCapture`` of a camera index or of
  a video file). A camera delivers at its own rate; a file is read either at its own frame rate, as a
  camera would deliver it (``realtime``: frames the tracker cannot take in time are dropped), or
  frame by frame as fast as the tracker takes them (no frame dropped: the offline result of the
  same live pipeline).
* **detector** (:class:`DetectorThread`, when humim's 2-D detector is installed and not turned off):
  MediaPipe BlazePose on the newest captured frame, started only once the tracker has taken the
  previous detection (no detection is wasted on a frame that would be dropped later). MediaPipe
  releases the GIL: it runs beside the tracker on the second core.
* **session** (:class:`LiveSession`, the caller's thread): the person is set up from the first
  second of frames (:func:`humim.pipeline.setup_person`: first pose, body, a plain video's camera),
  then every frame taken is prepared and stepped as :func:`humim.pipeline.track_clip` does
  (detections matched by :meth:`~humim.observation.KeypointEvidence.frame`, masks from
  :class:`~humim.pipeline.FrameMasks`, ``observation.prepare`` then ``tracker.step``), written to
  poses.csv, turned into clinical angles and repetition counts (:class:`LiveFeedback`) and shown in
  the browser (:class:`~humim.viewer.LiveViewer`, at a capped rate: the newest update wins).

The result folder is a ``humim track`` result (poses.csv, summary.json; ``humim report DIR`` makes
the report), plus ``setup/video.avi``, the frames the set-up used. summary.json counts the frames:
``frames_received = frames_tracked + frames_skipped_setup + frames_dropped`` (frames captured while
the person was being set up are skipped, not dropped), and lists the tracked frame indices as
inclusive runs ``[[first, last], ...]``. Ctrl-C, SIGTERM (:meth:`LiveSession.stop`), the page's
*End session* button or closing the page end the session with everything so far written.

Times: ``time.time()`` for capture stamps (the browser reports its lag against the same clock);
poses.csv's ``time`` is the source's clock: index / fps for a file, seconds since the first frame
for a camera.
"""

from __future__ import annotations

import functools
import math
import sys
import threading
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Generic, TypeVar

import cv2
import numpy as np

from .angles import ANGLE_SIGNS, AngleSeries, compute_angles
from .body import BodyShape
from .camera import Camera
from .clinical import SUMMARY_ANGLES, RepetitionSettings, detect_repetitions, normal_range
from .detect import BLAZEPOSE_NAMES, SEGMENTATION_WIDTH, Detections, FramePose, exchange_sides, repair_swaps
from .exceptions import ClipError, HumimError, HumimWarning, InvalidFrame, InvalidParameter
from .export import POSES_CSV, POSES_RAW_CSV, PosesWriter, PoseTrack
from .io import Clip, VideoWriter, load_clip, write_scene
from .observation import KeypointEvidence, LikelihoodParams, ObservationModel, PreparedFrame
from .pipeline import (
    REACQUIRE_KEYPOINTS,
    FrameMasks,
    Person,
    TrackSummary,
    draw_skeleton,
    reacquire,
    scene_background,
    setup_person,
    write_estimates,
)
from .reliability import FrameReliability
from .results import ResultFolder, closes_result_folders
from .skeleton import Skeleton
from .smoothing import SmoothingSettings, smooth_track
from .trackers import TrackerSettings, make_tracker, refine_initial_pose

if TYPE_CHECKING:  # (the viewer is imported only when a page is shown)
    from .viewer import LiveViewer, SceneStyle

T = TypeVar("T")

#: Folder of the result holding the set-up frames as a clip (``video.avi``).
SETUP_DIR = "setup"
#: Without init.json the set-up starts at the first frame with at least PERSON_LANDMARKS of the detector's
#: landmarks above PERSON_CONFIDENCE (a person in view; setup_person needs 4 of the model's keypoints).
PERSON_LANDMARKS = 8
PERSON_CONFIDENCE = 0.5
#: The detector starts its mean detection time plus JIT_SPREAD mean absolute deviations plus JIT_MARGIN [s]
#: before the tracker expects its frame (:class:`DetectorThread`).
JIT_SPREAD = 2.0
JIT_MARGIN = 0.005
#: Silhouette mismatch 1 - Dice of the first frame above which the foreground mask is reported as poor
#: (as :func:`humim.pipeline.track_clip` does).
POOR_MASK = 0.3


# ---------------------------------------------------------------------------------------------- mailbox
class LatestFrame(Generic[T]):
    """A one-item mailbox between two threads: the newest item wins.

    :meth:`put` stores an item, replacing one not yet taken (counted in :attr:`dropped`); :meth:`take`
    waits for an item and removes it. ``put_count = taken + dropped + (1 if an item waits else 0)``.
    :meth:`close` wakes every waiter; :meth:`take` then returns what is left, then None.
    """

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._item: T | None = None
        self._has = False
        self.closed = False
        self.put_count = 0  #: items put
        self.taken = 0  #: items taken
        self.dropped = 0  #: items replaced (or cleared) before anyone took them

    def put(self, item: T) -> None:
        """Store ``item`` (replacing an untaken one); never blocks."""
        with self._cond:
            if self._has:
                self.dropped += 1
            self._item, self._has = item, True
            self.put_count += 1
            self._cond.notify_all()

    def take(self, timeout: float | None = None) -> T | None:
        """The newest item (removed), waiting up to ``timeout`` s; None on timeout or when closed and empty."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cond:
            while not self._has and not self.closed:
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return None
                self._cond.wait(left)
            if not self._has:
                return None
            item, self._item, self._has = self._item, None, False
            self.taken += 1
            self._cond.notify_all()
            return item

    def wait_empty(self, timeout: float | None = None) -> bool:
        """Wait until no item waits (the consumer took it) or the mailbox is closed; False on timeout."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cond:
            while self._has and not self.closed:
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return False
                self._cond.wait(left)
            return True

    def clear(self) -> int:
        """Drop the waiting item, if any (counted as dropped); returns how many were dropped (0 or 1)."""
        with self._cond:
            if not self._has:
                return 0
            self._item, self._has = None, False
            self.dropped += 1
            self._cond.notify_all()
            return 1

    @property
    def pending(self) -> bool:
        """Whether an item waits."""
        return self._has

    def close(self) -> None:
        """No more items will come: wake every waiter."""
        with self._cond:
            self.closed = True
            self._cond.notify_all()


# ---------------------------------------------------------------------------------------------- capture
@dataclass
class Frame:
    """A captured frame.

    Attributes:
        index: its number in the source (0, 1, 2, ... in capture order).
        image: BGR uint8 (H, W, 3).
        t_capture: ``time.time()`` when it was delivered [s].
        t_video: its time on the source's clock [s] (index / fps for a file, since the first frame for a camera).
        pose: the detector's :class:`~humim.detect.FramePose`, once detected (None without a detector).
        detect_seconds: time the detector spent on it [s].
    """

    index: int
    image: np.ndarray
    t_capture: float
    t_video: float
    pose: FramePose | None = None
    detect_seconds: float = 0.0


class FrameSource:
    """A camera (``cv2.VideoCapture(index)``) or a video file, read frame by frame.

    Args:
        source: a camera index (an int, or a string of digits such as ``"0"``) or a video file path.
        fps: frames per second to assume (default: the file's stored rate; a camera's reported rate, else 30).

    Raises ClipError naming the source when it cannot be opened or delivers no frame.
    """

    @staticmethod
    def is_camera_arg(source: str | int | Path) -> bool:
        """Whether ``source`` names a camera (an int, or a string of digits) rather than a file."""
        return isinstance(source, int) or (isinstance(source, str) and source.strip().isdigit())

    def __init__(self, source: str | int | Path, *, fps: float | None = None) -> None:
        self.name = str(source)
        self.is_camera = self.is_camera_arg(source)
        if fps is not None and not (math.isfinite(fps) and fps > 0):
            raise InvalidParameter(f"--fps must be a positive number of frames per second, got {fps!r}")
        if self.is_camera:
            level = cv2.utils.logging.getLogLevel()
            cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)  # (a missing camera: our one line)
            try:
                self.cap = cv2.VideoCapture(int(source))
            finally:
                cv2.utils.logging.setLogLevel(level)
            if not self.cap.isOpened():
                raise ClipError(f"camera {self.name}: cannot be opened (no such camera, or it is in use)")
        else:
            path = Path(source)
            if not path.is_file():
                raise ClipError(f"{path}: not a video file, and not a camera index (0, 1, ...)")
            self.cap = cv2.VideoCapture(str(path))
            if not self.cap.isOpened():
                raise ClipError(f"{path}: OpenCV cannot open this video (unknown format or corrupt file)")
        reported = float(self.cap.get(cv2.CAP_PROP_FPS) or 0.0)
        reported = reported if math.isfinite(reported) and 0 < reported <= 1000 else 0.0
        if fps is not None:
            self.fps = float(fps)
        elif reported:
            self.fps = reported
        elif self.is_camera:
            self.fps = 30.0
        else:
            self.cap.release()
            raise ClipError(f"{self.name}: the video stores no frame rate: give --fps")
        self.size: tuple[int, int] | None = None  #: (width, height) [px], known after the first frame

    def read(self) -> np.ndarray | None:
        """The next frame (BGR uint8), or None at the end of the video / when the camera gives none."""
        ok, img = self.cap.read()
        if not ok or img is None:
            return None
        if img.ndim == 2:
            img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        size = (img.shape[1], img.shape[0])
        if self.size is None:
            self.size = size
        elif size != self.size:
            raise ClipError(f"{self.name}: frame of size {size[0]}x{size[1]}, the first was "
                            f"{self.size[0]}x{self.size[1]}")
        return img

    def close(self) -> None:
        """Release the camera or file."""
        self.cap.release()


class CaptureThread(threading.Thread):
    """Reads a :class:`FrameSource` into a :class:`LatestFrame` on its own thread.

    ``pace``: ``"camera"`` (as the source delivers: a camera), ``"realtime"`` (a file at its own
    frame rate, each frame put at its due time ``t0 + index / fps``) or ``"every"`` (a file frame by
    frame, each put once the previous one was taken: nothing dropped). ``max_frames`` stops after
    that many frames. :attr:`ended_by` says why it stopped; an error is kept in :attr:`error`.
    """

    def __init__(self, source: FrameSource, out: LatestFrame[Frame], *, pace: str = "camera",
                 max_frames: int | None = None) -> None:
        super().__init__(name="humim-capture", daemon=True)
        if pace not in ("camera", "realtime", "every"):
            raise InvalidParameter(f"pace must be 'camera', 'realtime' or 'every', got {pace!r}")
        self.source, self.out, self.pace, self.max_frames = source, out, pace, max_frames
        self._halt = threading.Event()
        self.ended_by = ""
        self.error: BaseException | None = None
        self.t0: float | None = None  #: time.time() of the first frame

    def stop(self) -> None:
        """Ask the thread to stop (it releases the source)."""
        self._halt.set()

    def run(self) -> None:
        src = self.source
        i = 0
        t0_mono = 0.0
        try:
            while not self._halt.is_set():
                if self.max_frames is not None and i >= self.max_frames:
                    self.ended_by = f"{self.max_frames} frames captured (--max-frames)"
                    break
                img = src.read()
                if img is None:
                    self.ended_by = "end of the video" if not src.is_camera else "the camera stopped delivering frames"
                    break
                now_mono = time.monotonic()
                if i == 0:
                    t0_mono = now_mono
                    self.t0 = time.time()
                if self.pace == "realtime":
                    due = t0_mono + i / src.fps
                    while not self._halt.is_set() and time.monotonic() < due:
                        time.sleep(min(0.01, max(0.0, due - time.monotonic())))
                elif self.pace == "every":
                    while not self._halt.is_set() and not self.out.wait_empty(0.1):
                        pass
                if self._halt.is_set():
                    break
                t_cap = time.time()
                t_video = i / src.fps if not src.is_camera else time.monotonic() - t0_mono
                self.out.put(Frame(i, img, t_cap, t_video))
                i += 1
            else:
                self.ended_by = self.ended_by or "stopped"
        except BaseException as e:  # noqa: BLE001 - handed to the session
            self.error = e
            self.ended_by = f"capture failed: {e}"
        finally:
            src.close()
            self.out.close()


class DetectorThread(threading.Thread):
    """Runs humim's 2-D detector on the newest captured frame, one frame ahead of the tracker.

    The detector (:class:`~humim.detect.PoseDetector`, created and used in this thread only) takes a
    frame from ``inbox`` once the tracker has taken the previous detection from ``outbox``, and just in
    time: when the tracker said when it expects the next one (:attr:`expected_take`), detection starts
    that long before it as detection takes (plus a margin), on the newest frame then. A slow tracker
    thus gets a frame about one detection old instead of one tracking step older. Construct,
    :meth:`start`, then :meth:`wait_ready` (MediaPipe takes about a second to start) before capture.
    """

    def __init__(self, inbox: LatestFrame[Frame], outbox: LatestFrame[Frame], *, segmentation: bool) -> None:
        super().__init__(name="humim-detect", daemon=True)
        self.inbox, self.outbox, self.segmentation = inbox, outbox, segmentation
        self._halt = threading.Event()
        self._ready = threading.Event()
        self.error: BaseException | None = None
        self.description = ""
        self.detected = 0
        #: ``time.monotonic()`` at which the tracker expects to take the next detection (0: at once)
        self.expected_take = 0.0
        self.detect_ema = 0.0  #: running mean of the detection time [s]
        self.detect_dev = 0.0  #: running mean absolute deviation of the detection time [s]

    def stop(self) -> None:
        """Ask the thread to stop."""
        self._halt.set()

    def wait_ready(self, timeout: float = 60.0) -> None:
        """Block until the detector runs; raise its start-up error (e.g. MediaPipe not installed)."""
        if not self._ready.wait(timeout):
            raise HumimError(f"the 2-D detector did not start within {timeout:.0f} s")
        if self.error is not None:
            raise self.error

    def run(self) -> None:
        from .detect import PoseDetector

        try:
            det = PoseDetector(world=True, segmentation=self.segmentation)
        except BaseException as e:  # noqa: BLE001 - raised by wait_ready
            self.error = e
            self._ready.set()
            self.outbox.close()
            return
        self.description = det.description
        self._ready.set()
        try:
            while not self._halt.is_set():
                if not self.outbox.wait_empty(0.1):  # the tracker has not taken the last one yet
                    continue
                start = self.expected_take - (self.detect_ema + JIT_SPREAD * self.detect_dev) - JIT_MARGIN
                while not self._halt.is_set() and (wait := start - time.monotonic()) > 0:
                    time.sleep(min(wait, 0.02))
                if self._halt.is_set():
                    break
                frame = self.inbox.take(0.1)
                if frame is None:
                    if self.inbox.closed and not self.inbox.pending:
                        break
                    continue
                t0 = time.perf_counter()
                frame.pose = det(frame.image)
                frame.detect_seconds = dt = time.perf_counter() - t0
                if self.detected:
                    self.detect_dev = 0.8 * self.detect_dev + 0.2 * abs(dt - self.detect_ema)
                    self.detect_ema = 0.8 * self.detect_ema + 0.2 * dt
                else:
                    self.detect_ema, self.detect_dev = dt, 0.25 * dt
                self.detected += 1
                self.outbox.put(frame)
        except BaseException as e:  # noqa: BLE001 - handed to the session
            self.error = e
        finally:
            det.close()
            self.outbox.close()


# ---------------------------------------------------------------------------------------------- feedback
def angle_label(name: str) -> str:
    """``right_shoulder_abduction`` -> ``right shoulder abduction``."""
    return name.replace("_", " ")


def _family(name: str) -> str:
    for side in ("left_", "right_"):
        if name.startswith(side):
            return name[len(side):]
    return name


def _finite(v: float) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


def normal_span(angle: str) -> list[float] | None:
    """[low, high] of an angle's normal adult range [deg] (:func:`humim.clinical.normal_range`; a limit the
    source does not tabulate is 0), or None."""
    nr = normal_range(angle)
    if nr is None:
        return None
    lo = nr.low if nr.low is not None else 0.0
    hi = nr.high if nr.high is not None else 0.0
    return [float(min(lo, hi)), float(max(lo, hi))]


@dataclass
class Exercise:
    """The exercise the patient view follows: an angle (None: the one moving most, chosen as the session
    goes) and its target range [deg] (None: the angle's normal adult range)."""

    angle: str | None = None
    target: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.angle is not None and self.angle not in SUMMARY_ANGLES:
            raise InvalidParameter(f"unknown exercise angle {self.angle!r}; valid: {', '.join(SUMMARY_ANGLES)}")
        if self.target is not None:
            lo, hi = (float(v) for v in self.target)
            if not (math.isfinite(lo) and math.isfinite(hi) and -360 <= lo < hi <= 360):
                raise InvalidParameter(f"exercise target must be two angles LO < HI in degrees, got {self.target!r}")
            self.target = (lo, hi)


class LiveFeedback:
    """Clinical angles and repetition counts of a live session, frame by frame.

    Angles are :func:`humim.angles.compute_angles` of each pose (as ``humim report`` computes them, but
    unfiltered: the report's zero-lag filter needs the future). Repetitions are
    :func:`humim.clinical.detect_repetitions` of each angle's history so far, recounted every
    ``recount_every`` seconds of video, with the rest side decided from the first second (the report
    also looks at the last quarter second, which live is the present). A repetition counts once it has
    come back to rest. Thread-safe: the page changes the exercise while the session adds frames.

    Args:
        skeleton: the tracked skeleton (a copy is used).
        exercise: the patient view's exercise (default: the angle moving most).
        settings: repetition detection settings.
        recount_every: seconds of video between recounts.
    """

    def __init__(self, skeleton: Skeleton, exercise: Exercise | None = None, *,
                 settings: RepetitionSettings | None = None, recount_every: float = 0.5) -> None:
        self.skeleton = skeleton.copy()
        self.kp_names = list(self.skeleton.keypoints)
        self.exercise = exercise or Exercise()
        self.settings = settings or RepetitionSettings()
        self.recount_every = float(recount_every)
        self._lock = threading.Lock()
        self.time: list[float] = []
        self.values: dict[str, list[float]] = {}
        self.current: dict[str, float | None] = {}
        self.range: dict[str, tuple[float, float]] = {}  #: angle -> (min, max) so far [deg]
        self.counts: dict[str, int] = {}
        self.reps: dict[str, list[Any]] = {}
        self.rest: dict[str, str] = {}
        self.spread: dict[str, float] = {}  #: angle -> 5th to 95th percentile range so far [deg]
        self._last_count_t = -math.inf
        self.method = "none"
        self.note = ""
        q0 = self.skeleton.rest()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", HumimWarning)
            try:
                a = self._angles(q0, 0.0, "auto")
                self.method = a.method
                self.names = [n for n in SUMMARY_ANGLES if n in a.names]
            except InvalidFrame as e:
                self.names = []
                self.note = f"no clinical angles for this skeleton: {e}"
        if caught:
            self.note = str(caught[0].message)
        for n in self.names:
            self.values[n] = []

    def _angles(self, q: np.ndarray, t: float, method: str) -> AngleSeries:
        kp = self.skeleton.keypoint_positions(q)[None]
        track = PoseTrack(list(self.skeleton.joint_names), self.kp_names, np.array([0]), np.array([t]), q[None], kp)
        return compute_angles(track, self.skeleton, method=method)

    def add(self, t: float, q: np.ndarray) -> dict[str, float | None]:
        """Angles [deg] of pose q (nq,) at time t [s] (None where undefined); recounts when due."""
        if not self.names:
            return {}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", HumimWarning)  # said once, at construction
            a = self._angles(np.asarray(q, dtype=float), t, self.method)
        with self._lock:
            self.time.append(float(t))
            cur = {}
            for n in self.names:
                v = float(a[n][0])
                self.values[n].append(v)
                cur[n] = _finite(v)
                if cur[n] is not None:
                    lo, hi = self.range.get(n, (v, v))
                    self.range[n] = (min(lo, v), max(hi, v))
            self.current = cur
            if t - self._last_count_t >= self.recount_every:
                self._recount()
                self._last_count_t = t
        return cur

    def _rest_side(self, x: np.ndarray, t: np.ndarray) -> str:
        """"low" or "high": the end of the range so far nearest the first second's median."""
        start = x[t <= t[0] + 1.0]
        start = start[np.isfinite(start)]
        good = x[np.isfinite(x)]
        if not start.size or good.size < 3:
            return "low"
        lo, hi = np.percentile(good, [5, 95])
        ends = float(np.median(start))
        return "high" if (hi - ends) < (ends - lo) else "low"

    def _recount(self) -> None:
        t = np.asarray(self.time)
        if len(t) < 3:
            return
        fs = 1.0 / max(float(np.median(np.diff(t))), 1e-6)
        for n in self.names:
            x = np.asarray(self.values[n])
            side = self._rest_side(x, t)
            reps = detect_repetitions(x, fs, replace(self.settings, rest=side), time=t)
            self.rest[n], self.reps[n], self.counts[n] = side, reps, len(reps)
            good = x[np.isfinite(x)]
            self.spread[n] = float(np.percentile(good, 95) - np.percentile(good, 5)) if good.size >= 3 else 0.0

    def finish(self) -> None:
        """A last recount with every frame."""
        with self._lock:
            self._recount()

    def set_exercise(self, exercise: Exercise) -> None:
        """Follow another exercise (from the page)."""
        with self._lock:
            self.exercise = exercise

    def _chosen(self) -> str | None:
        if self.exercise.angle is not None:
            return self.exercise.angle if self.exercise.angle in self.names else None
        best, key = None, (-1, -1.0)
        for n in self.names:  # (counts and spreads are those of the last recount)
            k = (self.counts.get(n, 0), self.spread.get(n, 0.0))
            if k > key:
                best, key = n, k
        return best

    def target(self, angle: str) -> tuple[list[float] | None, str]:
        """The exercise's target range [deg] and where it comes from."""
        if self.exercise.target is not None:
            return list(self.exercise.target), "set by the therapist"
        span = normal_span(angle)
        return span, "normal adult range" if span is not None else "none"

    def info(self) -> dict[str, Any]:
        """What the live page shows of this moment (JSON-ready, None for undefined values)."""
        with self._lock:
            ex = self._chosen()
            out: dict[str, Any] = {"angles": dict(self.current), "reps": dict(self.counts), "method": self.method,
                                   "range": {n: list(r) for n, r in self.range.items()}}
            if ex is None:
                out["exercise"] = None
                return out
            target, source = self.target(ex)
            reps = self.reps.get(ex, [])
            high = self.rest.get(ex, "low") == "low"  # the excursion goes up from a low rest
            peaks = [r.max if high else r.min for r in reps]
            in_target = sum(1 for p in peaks if target is not None and target[0] <= p <= target[1])
            lo_hi = self.range.get(ex)
            out["exercise"] = {
                "angle": ex, "label": angle_label(ex), "auto": self.exercise.angle is None,
                "value": self.current.get(ex), "count": len(reps), "in_target": in_target,
                "last_peak": _finite(peaks[-1]) if peaks else None,
                "best": None if lo_hi is None else _finite(lo_hi[1] if high else lo_hi[0]),
                "target": target, "target_source": source, "sign": ANGLE_SIGNS.get(_family(ex), ""),
            }
            return out

    def summary(self) -> dict[str, Any]:
        """Counts per angle, the rest sides and the exercise, for summary.json."""
        with self._lock:
            ex = self._chosen()
            return {
                "method": self.method, "note": self.note,
                "repetitions": {n: self.counts.get(n, 0) for n in self.names},
                "rest": dict(self.rest),
                "exercise": None if ex is None else {"angle": ex, "auto": self.exercise.angle is None,
                                                     "target": self.target(ex)[0], "count": self.counts.get(ex, 0)},
                "settings": asdict(self.settings),
            }


def open_session_viewer(skeleton: Skeleton, camera: Camera | None, feedback: LiveFeedback, *,
                        stop: Callable[[str], None],
                        source: str = "", fps: float = 0.0, host: str = "127.0.0.1", port: int | None = None,
                        max_rate: float = 12.0, style: SceneStyle | None = None) -> LiveViewer:
    """The live page (``/viewer/session.html``): a :class:`~humim.viewer.LiveViewer` of ``skeleton`` seen by
    ``camera`` with the session endpoints (:mod:`humim.viewer.session`) reading and steering ``feedback``;
    ``stop(reason)`` is called by the page's *End session* button. Close it when done."""
    from .viewer import LiveViewer, SceneStyle
    from .viewer.session import register_session_api

    # no floor grid by default: in software WebGL it costs a sixth of the page's rendering (benchmarks/live.py)
    viewer = LiveViewer(skeleton, camera, host=host, port=port, max_rate=max_rate, home="/viewer/session.html",
                        print_url=False, style=style if style is not None else SceneStyle(show_grid=False))
    fixed = {
        "source": source, "fps": fps, "angles": feedback.names,
        "labels": {n: angle_label(n) for n in feedback.names},
        "signs": {n: ANGLE_SIGNS.get(_family(n), "") for n in feedback.names},
        "normal": {n: normal_span(n) for n in feedback.names},
        "method": feedback.method, "note": feedback.note,
    }

    def describe() -> dict[str, Any]:
        ex = feedback.exercise
        return {**fixed, "exercise": {"angle": ex.angle, "target": None if ex.target is None else list(ex.target)}}

    def set_exercise(angle: str | None, target: tuple[float, float] | None) -> dict[str, Any]:
        feedback.set_exercise(Exercise(angle, target))
        return describe()["exercise"]

    register_session_api(viewer.server, angles=feedback.names, describe=describe, set_exercise=set_exercise,
                         stop=stop)
    return viewer


# ---------------------------------------------------------------------------------------------- detections
class SwapFilter:
    """Left/right labels of each new detection kept consistent with the recent ones.

    :func:`humim.detect.repair_swaps` (a Viterbi pass over the whole video) run over the last
    ``window`` detections as found: its labelling of the newest one is the causal (filtered) answer.
    """

    def __init__(self, window: int = 30) -> None:
        self.window = max(2, int(window))
        self._uv: list[np.ndarray] = []
        self._conf: list[np.ndarray] = []
        self.swapped = 0

    def seed(self, det: Detections) -> None:
        """Take the frames of ``det`` (a :class:`~humim.detect.Detections`, as detected) as the recent history."""
        for t in range(len(det)):
            self._uv.append(det.uv[t])
            self._conf.append(det.confidence[t])
        del self._uv[:-self.window], self._conf[:-self.window]

    def __call__(self, det: Detections) -> Detections:
        """``det``: a one-frame :class:`~humim.detect.Detections` as detected; returned relabelled if need be."""
        self._uv.append(det.uv[0])
        self._conf.append(det.confidence[0])
        del self._uv[:-self.window], self._conf[:-self.window]
        if len(self._uv) < 2 or det.confidence[0].max() <= 0:
            return det
        hist = Detections(list(det.names), np.array(self._uv), np.array(self._conf))
        if not bool(repair_swaps(hist).swapped[-1]):
            return det
        self.swapped += 1  # (the window keeps the detector's own labels: what repair_swaps expects)
        return exchange_sides(det, np.array([True]))


def frame_detections(pose: FramePose, size: tuple[int, int], description: str) -> Detections:
    """A one-frame :class:`~humim.detect.Detections` of a :class:`~humim.detect.FramePose`."""
    seg = seg_size = None
    if pose.mask is not None:
        seg = np.packbits(pose.mask, axis=1)[None]
        seg_size = (SEGMENTATION_WIDTH, pose.mask.shape[0])
    world = None if pose.world is None else pose.world[None]
    return Detections(list(BLAZEPOSE_NAMES), pose.uv[None], pose.confidence[None], world, seg, seg_size, None,
                      size, description)


def stack_detections(dets: Sequence[Detections]) -> Detections:
    """One :class:`~humim.detect.Detections` of several one-frame ones (same names and options)."""
    d0 = dets[0]

    def cat(key: str) -> np.ndarray | None:
        parts = [getattr(d, key) for d in dets]
        return None if parts[0] is None else np.concatenate(parts)

    return Detections(list(d0.names), cat("uv"), cat("confidence"), cat("world"), cat("segmentation"),
                      d0.segmentation_size, None, d0.image_size, d0.detector)


# ---------------------------------------------------------------------------------------------- session
@dataclass
class LiveSettings:
    """How a live session runs.

    Attributes:
        realtime: a video file is played at its own frame rate as a camera would deliver it (frames the
            tracker cannot take in time are dropped); False: frame by frame, none dropped. A camera is
            always real time.
        fps: frame rate to assume (default: the source's).
        setup_seconds: video time whose frames the set-up uses (first pose, body) [s].
        detect: run humim's 2-D detector (None: when installed; True: required; False: off).
        background: an image of the empty scene (BGR uint8, the camera's size), or None.
        view: show the live page in the browser.
        host, port: where the page is served (port None: 7000 upwards; 0: any free port).
        max_rate: updates per second sent to the page at most.
        end_on_page_close: a page was open and all pages are closed for ``close_grace`` s: the session ends.
        close_grace: seconds a closed page may take to come back (a reload) [s].
        wait_for_page: with a view, wait up to this many seconds for the page to open before tracking
            starts (the frames meanwhile count as set-up) [s]; 0: start at once.
        seconds: end after this much tracking time [s] (None: until the source ends or a stop).
        max_frames: capture at most this many frames.
        exercise: the patient view's exercise and target range.
        progress: print progress (frames, drops, frames/s) on stderr about once a second.
    """

    realtime: bool = False
    fps: float | None = None
    setup_seconds: float = 1.0
    detect: bool | None = None
    background: np.ndarray | None = field(default=None, repr=False)
    view: bool = True
    host: str = "127.0.0.1"
    port: int | None = None
    max_rate: float = 12.0
    end_on_page_close: bool = True
    close_grace: float = 3.0
    wait_for_page: float = 0.0
    seconds: float | None = None
    max_frames: int | None = None
    exercise: Exercise = field(default_factory=Exercise)
    progress: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.setup_seconds) and 0 <= self.setup_seconds <= 60):
            raise InvalidParameter(f"setup_seconds must be in [0, 60] s, got {self.setup_seconds!r}")
        if self.seconds is not None and not self.seconds > 0:
            raise InvalidParameter(f"seconds must be > 0, got {self.seconds!r}")
        if self.max_frames is not None and (isinstance(self.max_frames, bool) or int(self.max_frames) < 1):
            raise InvalidParameter(f"max_frames must be >= 1, got {self.max_frames!r}")
        if not self.close_grace >= 0:
            raise InvalidParameter(f"close_grace must be >= 0 s, got {self.close_grace!r}")


def _smooth_rows(track: PoseTrack, fps: float, **kwargs: Any) -> PoseTrack:
    """:func:`humim.smoothing.smooth_track` at the rate of the rows: its model steps one row at a time, and
    with frames dropped the rows are sparser than the video (1 / their median spacing; the video's rate when
    nothing was dropped, as for ``humim track``)."""
    dt = np.diff(np.asarray(track.time, dtype=float))
    rate = 1.0 / float(np.median(dt)) if dt.size and float(np.median(dt)) > 0 else fps
    return smooth_track(track, min(fps, rate), **kwargs)


def frame_runs(indices: Sequence[int]) -> list[list[int]]:
    """Increasing frame indices as inclusive runs: [0, 1, 2, 5, 7, 8] -> [[0, 2], [5, 5], [7, 8]]."""
    runs: list[list[int]] = []
    for i in indices:
        if runs and i == runs[-1][1] + 1:
            runs[-1][1] = i
        else:
            runs.append([int(i), int(i)])
    return runs


class LiveSession:
    """One live session: set up, track until stopped, write the result folder.

    Args:
        source: camera index or video file (:class:`FrameSource`).
        out: result folder.
        camera: scene.json or a calibration file (``FILE[:NAME]``) for the source, as ``humim track --camera``;
            None: an uncalibrated camera of field of view ``hfov``, placed at the person.
        init: init.json (the first frame's pose; needs ``camera``), or None: found from the detections.
        tracker, tracker_settings: as :func:`humim.pipeline.track_clip`.
        settings: :class:`LiveSettings`.
        root, body, height, hfov, floor, package_path: as ``humim track``.
        observation_params: :class:`~humim.observation.LikelihoodParams`.

    :meth:`run` returns the summary (also summary.json). :meth:`stop` (any thread, or a signal handler)
    ends the session after the frame being tracked. :attr:`viewer` is the page's
    :class:`~humim.viewer.LiveViewer` once the person is set up (None before, or without a view);
    ``on_viewer(viewer)`` is called then.
    """

    def __init__(self, source: str | int | Path, out: str | Path, *, camera: str | None = None,
                 init: str | Path | None = None, tracker: str = "end-effector",
                 tracker_settings: TrackerSettings | None = None, settings: LiveSettings | None = None,
                 root: str | None = None, body: BodyShape | str | None = None, height: float | None = None,
                 hfov: float | None = None,
                 floor: float | None = None, package_path: Sequence[str] = (),
                 observation_params: LikelihoodParams | None = None,
                 on_viewer: Callable[[LiveViewer], None] | None = None) -> None:
        self.source_arg = source
        self.out = Path(out)
        self.camera_arg, self.init_arg = camera, init
        self.tracker_kind = tracker
        self.tracker_settings = tracker_settings or TrackerSettings()
        self.settings = settings or LiveSettings()
        self.root, self.body, self.height, self.hfov = root, body, height, hfov
        self.floor, self.package_path = floor, list(package_path)
        self.params = observation_params or LikelihoodParams()
        self.on_viewer = on_viewer
        self.viewer: LiveViewer | None = None
        self.feedback: LiveFeedback | None = None
        self._halt = threading.Event()
        self.stop_reason = ""
        self._page_seen = False
        self._page_gone: float | None = None
        self.result: ResultFolder | None = None
        self.path = self.out  #: where this session writes (out, or its staging folder while out holds a result)

    # ------------------------------------------------------------------ control
    def stop(self, reason: str = "stopped") -> None:
        """End the session after the current frame (thread- and signal-safe)."""
        if not self._halt.is_set():
            self.stop_reason = reason
        self._halt.set()

    @property
    def stopping(self) -> bool:
        """Whether :meth:`stop` was called."""
        return self._halt.is_set()

    # ------------------------------------------------------------------ helpers
    def _say(self, text: str, end: str = "\n") -> None:
        if self.settings.progress:
            print(text, end=end, file=sys.stderr, flush=True)

    def _detector_wanted(self) -> bool:
        from .detect import INSTALL_HINT, detector_available

        want = self.settings.detect
        if want is False:
            return False
        if detector_available():
            return True
        if want:
            raise HumimError(f"the 2-D detector is not installed: {INSTALL_HINT}")
        return False

    def _take(self, box: LatestFrame[Frame], threads: Sequence[Any]) -> Frame | None:
        """The next frame from ``box``; None once the session stops or the source has ended."""
        while not self._halt.is_set():
            frame = box.take(0.1)
            for th in threads:
                if th.error is not None:
                    raise th.error
            if frame is not None:
                return frame
            if box.closed and not box.pending:
                return None
            self._watch_page()
        return None

    def _watch_page(self) -> None:
        """End the session when every page that was open has been closed for ``close_grace`` s."""
        v = self.viewer
        if v is None or not self.settings.end_on_page_close:
            return
        n = v.server.n_humim_clients
        if n > 0:
            self._page_seen, self._page_gone = True, None
        elif self._page_seen:
            now = time.monotonic()
            if self._page_gone is None:
                self._page_gone = now
            elif now - self._page_gone >= self.settings.close_grace:
                self.stop("the page was closed")

    def _setup_clip(self, frames: list[Frame], fps: float) -> Clip:
        """The set-up frames as a clip folder (``out/setup/video.avi``), loaded as ``humim track`` loads a video."""
        folder = self.path / SETUP_DIR
        folder.mkdir(parents=True, exist_ok=True)
        for name in ("scene.json", "background.png"):  # an earlier session's: this one's camera is not known yet
            (folder / name).unlink(missing_ok=True)
        h, w = frames[0].image.shape[:2]
        with VideoWriter(folder / "video.avi", fps, (w, h)) as vw:
            for f in frames:
                vw.write(f.image)
        c = load_clip(folder, scene=self.camera_arg, init=self.init_arg, hfov=self.hfov)
        if c.n_frames != len(frames):  # the container's count is what setup_person's body fit relies on
            c = replace(c, n_frames=len(frames))
        if self.settings.background is not None:
            bg = self.settings.background
            if bg.shape[:2] != (h, w):
                raise ClipError(f"--background is {bg.shape[1]}x{bg.shape[0]}, the camera's frames are {w}x{h}")
            c = replace(c, background=bg)
        if self.floor is not None:
            c.floor = self.floor
        if self.package_path:
            c.package_path = [*self.package_path, *c.package_path]
        return c

    def _complete_setup_clip(self, c: Clip) -> None:
        """``out/setup`` as a whole clip folder: scene.json (the camera as placed, the URDF) and background.png,
        so that ``humim report DIR`` finds the skeleton and ``humim track DIR/setup`` could run on it."""
        from .skeleton import DEFAULT_URDF

        folder = self.path / SETUP_DIR
        default = Path(c.urdf).resolve() == DEFAULT_URDF.resolve()
        write_scene(folder, c.camera, c.fps, urdf=None if default else Path(c.urdf).resolve(),
                    end_effectors=c.end_effectors, locked_joints=c.locked_joints, keypoints=c.keypoints)
        if c.background is not None:
            cv2.imwrite(str(folder / "background.png"), c.background)

    # ------------------------------------------------------------------ the session
    @closes_result_folders  # the result folder is settled and unlocked however the session ends
    def run(self) -> dict[str, Any]:
        """Run the session to its end; returns the summary written to summary.json.

        Raises ClipError / HumimError for bad input or a failed set-up; once tracking has begun, an
        error still leaves poses.csv and a summary.json (``complete`` false, ``error``) before it is raised.
        """
        st = self.settings
        source = FrameSource(self.source_arg, fps=st.fps)
        # locked; an earlier result in out stays until this session is done (humim.results); self.path is where
        # this session writes (out itself, or its staging folder)
        try:
            self.result = ResultFolder(self.out)
        except BaseException:
            source.close()
            raise
        self.path = self.result.path
        pace = "camera" if source.is_camera else ("realtime" if st.realtime else "every")
        captured: LatestFrame[Frame] = LatestFrame()
        use_detector = self._detector_wanted()
        detected: LatestFrame[Frame] = LatestFrame() if use_detector else captured
        capture = CaptureThread(source, captured, pace=pace, max_frames=st.max_frames)
        threads: list[Any] = [capture]
        detector = None
        if use_detector:
            # the person mask is the foreground when there is no background image (as track_clip does)
            detector = DetectorThread(captured, detected, segmentation=st.background is None)
            detector.start()
            threads.append(detector)
            try:
                detector.wait_ready()
            except BaseException:
                source.close()
                raise
        what = f"camera {source.name}" if source.is_camera else f"{source.name} ({pace}, {source.fps:g} frames/s)"
        self._say(f"humim live: {what}; setting up from the first {st.setup_seconds:g} s")
        capture.start()
        try:
            return self._session(source, capture, detector, captured, detected, threads)
        finally:
            for th in threads:
                th.stop()
            for th in threads:
                th.join(10.0)

    def _session(self, source: FrameSource, capture: CaptureThread, detector: DetectorThread | None,
                 captured: LatestFrame[Frame], detected: LatestFrame[Frame], threads: list[Any]) -> dict[str, Any]:
        st = self.settings
        t_start = time.perf_counter()
        # ---- set-up frames: setup_seconds of video (at least one frame) from the first frame with a person in
        # view when the first pose is to be found from the detections (frames before are skipped)
        need_person = detector is not None and self.init_arg is None
        warm: list[Frame] = []
        waited = 0
        last_say = time.monotonic()
        while True:
            f = self._take(detected, threads)
            if f is None:
                break
            if not warm and need_person and int((f.pose.confidence > PERSON_CONFIDENCE).sum()) < PERSON_LANDMARKS:
                waited += 1
                if time.monotonic() - last_say > 2.0:
                    last_say = time.monotonic()
                    self._say("humim live: waiting for a person in view (the whole upper body, facing the camera)")
                continue
            warm.append(f)
            if f.t_video - warm[0].t_video >= st.setup_seconds:
                break
        if not warm:
            why = capture.ended_by or self.stop_reason or "no frame"
            what = f"no person detected in {waited} frames" if waited else "no frame"
            raise ClipError(f"{source.name}: {what} to set up from ({why})")
        fps = source.fps
        c = self._setup_clip(warm, fps)
        dets = None
        if detector is not None:
            size = (warm[0].image.shape[1], warm[0].image.shape[0])
            dets = stack_detections([frame_detections(f.pose, size, detector.description) for f in warm])
        t_setup0 = time.perf_counter()
        person = setup_person(c, warm[0].image, self.params, detections=dets if dets is not None else False,
                              out=self.path, root=self.root, body=self.body, height=self.height,
                              progress=st.progress)
        c = replace(person.clip, camera=person.camera)  # placed, for a plain video
        write_estimates(self.path, c, person)
        self._complete_setup_clip(c)
        session = _Tracking(self, c, person, warm[0], dets, detector)
        setup_seconds = time.perf_counter() - t_setup0
        self._say(f"humim live: set up in {setup_seconds:.1f} s ({person.init_source}); tracking")
        return session.run(capture, captured, detected, threads, t_start, setup_seconds, warm)


class _Tracking:
    """The tracking part of a :class:`LiveSession` (after the set-up)."""

    def __init__(self, session: LiveSession, c: Clip, person: Person, first: Frame, dets: Detections | None,
                 detector: DetectorThread | None) -> None:
        self.s = session
        self.c = c
        self.person = person
        self.first = first
        self.detector = detector
        params = session.params
        settings = session.tracker_settings
        skeleton, q0 = person.skeleton, person.q0
        self.skeleton = skeleton
        image = first.image
        self.background, self.background_note = scene_background(c, person.detections, skeleton, image, q0, params)
        factor = min(1.0, params.work_width / c.camera.width)
        self.work = c.camera.scaled(factor) if factor < 1 else c.camera
        self.segmentation = c.background is None
        masks0 = FrameMasks(skeleton, self.work, c.camera, person.detections, segmentation=self.segmentation)
        self.refinement = None
        if settings.init_refinement.iterations > 0:
            silhouette = ObservationModel(skeleton, c.camera, image, q0, background=self.background,
                                          params=replace(params, alpha_colour=0.0, alpha_texture=0.0))
            self.refinement = refine_initial_pose(skeleton, silhouette, silhouette.prepare(image, **masks0(0)), q0,
                                                  settings.init_refinement,
                                                  np.random.default_rng([settings.seed, 0x1A17]))
            q0 = self.refinement.q
        self.q0 = q0
        self.evidence: KeypointEvidence | None = person.evidence
        self.obs = ObservationModel(skeleton, c.camera, image, q0, background=self.background, params=params,
                                    keypoints=self.evidence)
        prepared0 = self.obs.prepare(image, person.targets[0] if person.targets else None, **masks0(0))
        self.mask_note = ""
        mismatch = float(self.obs.distances(prepared0, q0[None])["silhouette"][0])
        if mismatch > POOR_MASK:
            self.mask_note = (f"the first frame's foreground mask matches the initial pose's body poorly (1 - Dice = "
                              f"{mismatch:.2f}; about 0.1 on a clean synthetic clip): tracking may fail")
            warnings.warn(f"{session.source_arg}: {self.mask_note}", HumimWarning, stacklevel=2)
        self.prepared0 = prepared0
        self.reacquired: list[int] = []
        if settings.keypoint_fraction is None:  # jumps to detections without a background plate (as track_clip)
            settings = replace(settings, keypoint_fraction=settings.detection_fraction if c.background is None else 0.0)
        self.settings = settings
        self.tracker = make_tracker(session.tracker_kind, skeleton, c.camera, self.obs, q0, settings)
        self.swaps = SwapFilter(window=max(2, round(2.0 * c.fps)))
        if dets is not None:
            self.swaps.seed(dets)  # its recent history: the set-up frames as detected

    def _prepare(self, frame: Frame) -> tuple[PreparedFrame, int]:
        """The frame prepared for the tracker (detections matched, masks), and how many keypoints were detected."""
        if frame.pose is None or self.evidence is None:
            return self.obs.prepare(frame.image), 0
        size = (frame.image.shape[1], frame.image.shape[0])
        det = self.swaps(frame_detections(frame.pose, size, self.detector.description if self.detector else ""))
        kp = self.evidence.frame(det.uv[0], det.confidence[0], None if det.world is None else det.world[0])
        masks = FrameMasks(self.skeleton, self.work, self.c.camera, det, segmentation=self.segmentation)(0)
        return self.obs.prepare(frame.image, kp, **masks), int(kp.n_detected)

    def run(self, capture: CaptureThread, captured: LatestFrame[Frame], detected: LatestFrame[Frame],
            threads: list[Any], t_start: float, setup_seconds: float, warm: list[Frame]) -> dict[str, Any]:
        s, st, skeleton = self.s, self.s.settings, self.skeleton
        n_setup = len(warm)
        backlog = list(warm[1:]) if capture.pace == "every" else []
        out = s.path
        kp_names = list(skeleton.keypoints)
        c = self.c
        # as track_clip: uncertainty and flags per frame, poses.csv smoothed at the end (poses_raw.csv as tracked)
        trust = self.trust = FrameReliability(skeleton, c.camera, self.obs, self.settings.n_particles, c.fps,
                                              detections=self.evidence is not None)
        writer = self.writer = PosesWriter(out / POSES_CSV, skeleton.joint_names, kp_names, raw=out / POSES_RAW_CSV,
                                           finish=functools.partial(_smooth_rows, fps=c.fps,
                                                                    keypoints_of=skeleton.keypoint_positions,
                                                                    lower=skeleton.lower, upper=skeleton.upper))
        feedback = s.feedback = LiveFeedback(skeleton, st.exercise)
        if feedback.note:
            warnings.warn(f"live feedback: {feedback.note}", HumimWarning, stacklevel=2)
        stage: dict[str, float] = {}
        tracked: list[int] = []
        times: list[float] = []
        latency: list[float] = []
        error: str | None = None
        first_live: int | None = None
        step_ema = 0.0  # running mean of a frame's time in this thread, from its take to the next take [s]
        t_track0 = time.perf_counter()
        cpu0 = (time.process_time(), time.thread_time())
        drops0 = (0, 0)
        last_print = t_track0
        viewer = None

        def add(key: str, v: float) -> None:
            stage[key] = stage.get(key, 0.0) + v

        absent = [False]  # frames without a person since the last one with them (as track_clip)
        last_good = [self.q0]
        current = [self.q0]  # the track's last pose

        def step(frame: Frame, prepared: PreparedFrame) -> None:
            ta = time.perf_counter()
            kp_det = prepared.keypoints
            if absent[0] and kp_det is not None and kp_det.n_detected >= REACQUIRE_KEYPOINTS:
                # the person is back after frames without them: start again from where the detections say
                again = reacquire(skeleton, c.camera, self.evidence, kp_det, last_good[0], self.obs, prepared,
                                  current[0])
                if again is not None:
                    self.tracker.reset(again)
                    self.reacquired.append(frame.index)
                absent[0] = False
            res = self.tracker.step(prepared)
            for k, v in res.seconds.items():
                if k not in ("total", "prepare"):  # (the frame comes prepared: its own prepare is a pass-through)
                    add(k, v)
            tb = time.perf_counter()
            add("tracker_other", (tb - ta) - sum(v for k, v in res.seconds.items() if k not in ("total", "prepare")))
            kp_est = skeleton.keypoint_positions(res.q)
            assessed = trust(frame.index, res, prepared, kp_est)
            writer.write(frame.index, frame.t_video, res.q, kp_est, assessed.sd, assessed.flags)
            current[0] = res.q
            if "no_person" in assessed.flags:
                absent[0] = True
            elif not absent[0]:
                last_good[0] = res.q
            add("reliability", time.perf_counter() - tb)
            tb = time.perf_counter()
            tracked.append(frame.index)
            times.append(frame.t_video)
            feedback.add(frame.t_video, res.q)
            tc = time.perf_counter()
            add("feedback", tc - tb)
            if viewer is not None:
                info = feedback.info()
                info.update(frame=frame.index, time=frame.t_video, t_pose=time.time(),
                            stats=self._stats(captured, tracked, first_live, t_track0))
                # the frame with the estimate drawn over it (beside the 3-D skeleton): how well it fits, at a glance
                viewer.update(draw_skeleton(frame.image, self.c.camera, skeleton, res.q), res.q, info=info,
                              t=frame.t_capture)
            add("output", time.perf_counter() - tc)
            latency.append(time.time() - frame.t_capture)

        try:
            step(self.first, self.prepared0)  # the set-up's first frame: its pose is known
            if st.view:
                viewer = s.viewer = self._open_viewer(feedback)
                if s.on_viewer is not None:
                    s.on_viewer(viewer)
                if st.wait_for_page:  # tracking starts when the page is open (the wait is part of the set-up)
                    s._say(f"humim live: waiting up to {st.wait_for_page:g} s for the page")
                    deadline = time.monotonic() + st.wait_for_page
                    while not s.stopping and time.monotonic() < deadline and viewer.server.n_humim_clients == 0:
                        time.sleep(0.05)
            if capture.pace != "every":
                detected.clear()  # a frame captured before the set-up ended: seconds old
            drops0 = (captured.dropped, detected.dropped)
            stage.clear()  # (the set-up's frame is not a live frame: its timings and age are left out)
            latency.clear()
            t_track0 = time.perf_counter()
            cpu0 = (time.process_time(), time.thread_time())
            while not s.stopping:
                if st.seconds is not None and time.perf_counter() - t_track0 >= st.seconds:
                    s.stop(f"{st.seconds:g} s tracked (--seconds)")
                    break
                tw = time.perf_counter()
                # frame by frame (a file, not real time): the set-up's frames are tracked too, then the rest
                frame = backlog.pop(0) if backlog else s._take(detected, threads)
                add("wait", time.perf_counter() - tw)
                s._watch_page()
                if frame is None:
                    break
                t_taken = time.perf_counter()
                if self.detector is not None and step_ema:
                    self.detector.expected_take = time.monotonic() + step_ema
                if first_live is None:
                    first_live = frame.index
                add("detect", frame.detect_seconds)
                t0 = time.perf_counter()
                prepared, _ = self._prepare(frame)
                add("prepare", time.perf_counter() - t0)
                step(frame, prepared)
                now = time.perf_counter()
                step_ema = now - t_taken if not step_ema else 0.8 * step_ema + 0.2 * (now - t_taken)
                if st.progress and now - last_print >= 1.0:
                    last_print = now
                    d = self._stats(captured, tracked, first_live, t_track0)
                    s._say(f"  live: frame {frame.index}, tracked {d['tracked']}, dropped {d['dropped']} "
                           f"({d['dropped_percent']:.0f} %), {d['fps']:.1f} frames/s", end="\r")
        except (HumimError, KeyboardInterrupt) as e:
            error = f"{type(e).__name__}: {e}"
            raise
        finally:
            t_end = time.perf_counter()
            cpu = (time.process_time() - cpu0[0], time.thread_time() - cpu0[1])
            writer.close()
            feedback.finish()
            for th in threads:
                th.stop()
            for th in threads:
                th.join(10.0)
            if viewer is not None:
                viewer.close()
            if st.progress:
                print(file=sys.stderr, flush=True)
            two = detected is not captured  # (a detector between capture and tracking)
            by_stage = {"before_detection": captured.dropped - drops0[0] if two else None,
                        "before_tracking": detected.dropped - drops0[1],
                        "waiting_at_the_end": int(captured.pending) + int(two and detected.pending)}
            summary = self._summary(capture, tracked, times, latency, first_live, stage, error, t_start, t_track0,
                                    t_end, setup_seconds, n_setup, cpu, captured.put_count, by_stage)
            s.result.close(summary)  # (in place of an earlier result only when complete: humim.results)
        return summary

    def _open_viewer(self, feedback: LiveFeedback) -> LiveViewer:
        st = self.s.settings
        viewer = open_session_viewer(self.skeleton, self.c.camera, feedback, stop=self.s.stop,
                                     source=str(self.s.source_arg), fps=float(self.c.fps), host=st.host,
                                     port=st.port, max_rate=st.max_rate)
        print(f"humim live: {viewer.url}", file=sys.stderr, flush=True)
        return viewer

    @staticmethod
    def _stats(captured: LatestFrame[Frame], tracked: list[int], first_live: int | None,
               t0: float) -> dict[str, Any]:
        received = captured.put_count
        live_received = received - first_live if first_live is not None else 0
        live_tracked = len(tracked) - 1
        dropped = max(0, live_received - live_tracked)
        el = time.perf_counter() - t0
        return {"received": received, "tracked": len(tracked), "dropped": dropped,
                "dropped_percent": 100.0 * dropped / live_received if live_received else 0.0,
                "fps": live_tracked / el if el > 0 else 0.0}

    def _summary(self, capture: CaptureThread, tracked: list[int], times: list[float], latency: list[float],
                 first_live: int | None, stage: dict[str, float], error: str | None, t_start: float, t_track0: float,
                 t_end: float, setup_seconds: float, n_setup: int, cpu: tuple[float, float], received: int,
                 by_stage: dict[str, int | None]) -> dict[str, Any]:
        s, c, person = self.s, self.c, self.person
        n = len(tracked)
        first_live = first_live if first_live is not None else received
        skipped = max(0, first_live - 1) if n else received
        dropped = received - n - skipped
        live_tracked = max(0, n - 1)
        el = t_end - t_track0
        busy = sum(v for k, v in stage.items() if k not in ("wait", "detect"))
        per = {k: v / max(live_tracked, 1) for k, v in stage.items()}
        dt = np.diff(np.asarray(times[1:])) if len(times) > 2 else np.array([])
        rows_fps = 1.0 / float(np.median(dt)) if dt.size and np.median(dt) > 0 else None
        settings = self.settings
        ended = s.stop_reason or capture.ended_by or ("error" if error else "")
        ts = TrackSummary(
            tracker=s.tracker_kind, clip=str(s.out.resolve() / SETUP_DIR), out=str(s.out), frames_done=n,
            frames_total=received, fps_video=float(c.fps),
            frames_per_second=live_tracked / el if el > 0 else 0.0,
            seconds_per_frame=busy / live_tracked if live_tracked else float("nan"), seconds_total=t_end - t_start,
            stage_seconds_per_frame=per, settings={**asdict(settings), "ik": asdict(settings.ik)},
            complete=error is None, error=error, outputs={"poses": POSES_CSV, "setup": SETUP_DIR},
            init_refinement=None if self.refinement is None else self.refinement.to_dict(),
            background=self.background_note, mask_note=self.mask_note,
            joint_names=list(self.skeleton.joint_names), keypoint_names=list(self.skeleton.keypoints),
            root=person.root, body=person.body, detections=person.detection_note, estimated=person.estimated,
            video=str(s.out.resolve() / SETUP_DIR / "video.avi") if not FrameSource.is_camera_arg(s.source_arg)
            else f"camera {s.source_arg}", urdf=str(Path(c.urdf).resolve()),
            reliability={**self.trust.summary(), "reacquired_at": self.reacquired,
                         "raw": POSES_RAW_CSV if self.writer.finished is not None else None,
                         "smoothing": asdict(SmoothingSettings()) if self.writer.finished is not None else None},
        )
        fb = s.feedback.summary() if s.feedback is not None else {}
        return {
            **asdict(ts),
            "frames_received": received,
            "frames_tracked": n,
            "frames_skipped_setup": skipped,
            "frames_dropped": dropped,
            "tracked_frames": frame_runs(tracked),
            "live": {
                "source": str(s.source_arg),
                "pace": capture.pace,
                "ended_by": ended,
                "setup_frames": n_setup,
                "setup_seconds": setup_seconds,
                "first_live_frame": first_live,
                "dropped_percent": 100.0 * dropped / max(1, received - first_live),
                # rows of poses.csv per second of video while tracking (1 / their median spacing): the video's
                # rate when nothing is dropped (summary.json "fps_video" is the source's rate, which the report
                # filters at)
                "rows_per_second": rows_fps,
                "dropped_by_stage": by_stage,
                "swaps_repaired": self.swaps.swapped,
                "tracker_capacity_fps": live_tracked / busy if busy > 0 else None,
                "capture_to_pose_ms_median": 1000 * float(np.median(latency)) if latency else None,
                # CPU time while tracking, per tracked frame: the whole process (every thread: capture, the
                # detector's, the page's) and the session's own thread (set-up excluded) [ms]
                "cpu_ms_per_frame": {"process": 1000 * cpu[0] / max(live_tracked, 1),
                                     "session_thread": 1000 * cpu[1] / max(live_tracked, 1)},
                "cpu_cores_busy": cpu[0] / el if el > 0 else None,
                "feedback": fb,
                "viewer": None if self.s.viewer is None else {
                    "updates": self.s.viewer.stats.updates, "sent": self.s.viewer.stats.sent},
            },
        }
