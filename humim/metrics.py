"""Tracking quality against ground truth: 3-D keypoint errors, 2-D reprojection errors, joint angles.

Inputs (docs/clip-format.md): a result folder with ``poses.csv`` (and optionally ``summary.json``) and a
synthetic clip folder with ``truth.npz`` (``joint_names``, ``q`` (T, nq), ``keypoint_names``,
``keypoints`` (T, k, 3) world metres; optional ``frame`` (T,) frame indices, else row t is frame t)
and ``scene.json`` (the camera).

Definitions (all over the frames present in both poses.csv and truth, matched by frame index;
keypoints and joints matched by name):

* 3-D error of a keypoint in a frame: Euclidean distance estimate-truth [mm]; per keypoint mean,
  median and max over frames.
* 2-D reprojection error: distance [px] between the projections of estimate and truth with the
  clip camera (distortion included; a multi-camera clip's first camera); per keypoint mean and median, and
  overall mean.
* ``mean_3d_error_mm``: mean over every (frame, keypoint) pair; ``..._head_hands_elbows``: the same
  over head, both hands and both elbows (those present).
* ``fraction_tracked``: fraction of frames whose head, left-hand and right-hand errors are all
  below ``tracked_threshold_mm`` (100 mm by default).
* Joint-angle error: ``|wrap(q_est - q_true)|`` in degrees, wrapped to [-180, 180) (correct for
  revolute joints, meaningless for prismatic ones, which the default model does not have).
* Non-finite estimates (a tracker may write NaN for a lost frame), and absurd ones (a coordinate
  beyond :data:`humim.export.ABSURD` = 1 km), are left out of the means and count as not tracked;
  ``n_nonfinite`` counts them.
* Jitter (:func:`jitter_deg`): the RMS of the second difference of the joint angles,
  ``q[t+1] - 2 q[t] + q[t-1]`` [deg], over every joint and every three consecutive frames whose values
  are finite in both the estimate and the truth, for the estimate and for the truth on the same
  frames (a smooth movement has a small one; noise from frame to frame a large one). With the
  tracker's frame-by-frame estimate beside poses.csv (``poses_raw.csv``), its jitter too.
* Uncertainty calibration (when poses.csv has ``<joint>_sd``): the fraction of (frame, joint) pairs
  whose true value is within 2 sd of the estimate, and the median sd beside the median absolute error
  (a calibrated sd is about the size of the error, not much larger).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .camera import Camera
from .exceptions import ClipError, InvalidParameter
from .export import ABSURD, METRICS_JSON, POSES_CSV, POSES_RAW_CSV, SUMMARY_JSON, PoseTrack, read_poses, read_summary
from .io import Truth
from .io import load_truth as _io_load_truth

__all__ = [
    "HEAD_HANDS",
    "HEAD_HANDS_ELBOWS",
    "METRICS_JSON",
    "TRACKED_THRESHOLD_MM",
    "JointError",
    "KeypointError",
    "Metrics",
    "Truth",
    "evaluate",
    "evaluate_tracks",
    "format_table",
    "load_truth",
]

TRUTH_NPZ = "truth.npz"
SCENE_JSON = "scene.json"
#: Keypoints that must all be within the threshold for a frame to count as tracked.
HEAD_HANDS: tuple[str, ...] = ("head", "left_hand", "right_hand")
#: Keypoints of the ``mean_3d_error_mm_head_hands_elbows`` aggregate.
HEAD_HANDS_ELBOWS: tuple[str, ...] = (*HEAD_HANDS, "left_elbow", "right_elbow")
#: Default error [mm] under which head and hands count as tracked.
TRACKED_THRESHOLD_MM = 100.0


def load_truth(clip_dir: str | Path) -> Truth:
    """Read ``truth.npz`` of a clip folder (or the file itself) with :func:`humim.io.load_truth`;
    ClipError naming the file and array."""
    path = Path(clip_dir)
    if path.suffix != ".npz":
        if not path.is_dir():
            raise ClipError(f"no ground truth: clip folder {path} does not exist (looked for "
                            f"{path / TRUTH_NPZ})")
        path = path / TRUTH_NPZ
    return _io_load_truth(path)


def _load_camera(clip_dir: Path) -> Camera:
    scene = clip_dir / SCENE_JSON if clip_dir.is_dir() else clip_dir.parent / SCENE_JSON
    if not scene.is_file():
        raise ClipError(f"no camera: {scene} does not exist (needed for the 2-D reprojection error)")
    from .io import read_json

    cams = read_json(scene).get("cameras")
    if isinstance(cams, dict) and cams:  # a multi-camera clip: the 2-D error is the first camera's
        name, cam = next(iter(cams.items()))
        try:
            return Camera.from_json(cam)
        except ClipError as e:
            raise ClipError(f"{scene}: 'cameras'[{name!r}]: {e}") from e
    return Camera.from_json(scene)


def _find_number(d: dict[str, Any], keys: tuple[str, ...]) -> float | None:
    """First positive finite number under one of ``keys``, at top level or one level down."""
    for scope in [d, *(v for v in d.values() if isinstance(v, dict))]:
        for k in keys:
            v = scope.get(k)
            if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v > 0:
                return float(v)
    return None


def _fps_from_summary(summary: dict[str, Any]) -> tuple[float | None, float | None]:
    fps = _find_number(summary, ("fps", "frames_per_second"))
    spf = _find_number(summary, ("seconds_per_frame",))
    if fps is None and spf is not None:
        fps = 1.0 / spf
    if spf is None and fps is not None:
        spf = 1.0 / fps
    return fps, spf


@dataclass
class KeypointError:
    """Errors of one keypoint over the evaluated frames.

    Attributes:
        mean_3d_mm, median_3d_mm, max_3d_mm: 3-D error statistics [mm].
        mean_2d_px, median_2d_px: reprojection error statistics [px].
        n_frames: frames with a finite estimate.
    """

    mean_3d_mm: float
    median_3d_mm: float
    max_3d_mm: float
    mean_2d_px: float
    median_2d_px: float
    n_frames: int


@dataclass
class JointError:
    """Joint-angle error of one joint: mean and max absolute error [deg]."""

    mean_abs_deg: float
    max_abs_deg: float


@dataclass
class Jitter:
    """RMS second difference of the joint angles [deg] (see the module docstring).

    Attributes:
        estimate_deg: poses.csv's; truth_deg: the truth's on the same frame triples; ratio: their ratio.
        raw_deg: the tracker's frame-by-frame estimate (poses_raw.csv) on the same triples, or None.
        n_triples: (frame triple, joint) pairs counted.
        per_joint: joint -> [estimate, truth] [deg].
    """

    estimate_deg: float
    truth_deg: float
    ratio: float | None
    raw_deg: float | None
    n_triples: int
    per_joint: dict[str, list[float]] = field(default_factory=dict)


@dataclass
class Calibration:
    """How well poses.csv's ``<joint>_sd`` describes its error (see the module docstring).

    Attributes:
        within_2sd: fraction of finite (frame, joint) pairs with |error| <= 2 sd.
        median_sd_deg, median_abs_error_deg: medians over the same pairs [deg].
        n_pairs: pairs counted.
        per_joint: joint -> [within_2sd, median sd, median |error|].
    """

    within_2sd: float
    median_sd_deg: float
    median_abs_error_deg: float
    n_pairs: int
    per_joint: dict[str, list[float]] = field(default_factory=dict)


def _wrap(d: np.ndarray) -> np.ndarray:
    return (d + math.pi) % (2 * math.pi) - math.pi


def second_differences(q: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """(F, n) second differences q[t+1] - 2 q[t] + q[t-1] of rows (F, n) at frame indices ``frames`` (F,):
    NaN where the three frames are not consecutive (or the row is the first or last)."""
    q = np.asarray(q, dtype=float)
    f = np.asarray(frames)
    out = np.full(q.shape, np.nan)
    if len(q) >= 3:
        ok = (f[2:] - f[1:-1] == 1) & (f[1:-1] - f[:-2] == 1)
        d2 = _wrap(q[2:] - q[1:-1]) - _wrap(q[1:-1] - q[:-2])
        out[1:-1] = np.where(ok[:, None], d2, np.nan)
    return out


def jitter_deg(est_q: np.ndarray, true_q: np.ndarray, frames: np.ndarray, names: list[str],
               raw_q: np.ndarray | None = None) -> Jitter | None:
    """:class:`Jitter` of estimated vs true joint values (F, n) [rad] at frames (F,); None without a triple."""
    de, dt = second_differences(est_q, frames), second_differences(true_q, frames)
    ok = np.isfinite(de) & np.isfinite(dt)
    dr = second_differences(raw_q, frames) if raw_q is not None else None
    if dr is not None:
        ok &= np.isfinite(dr)
    if not ok.any():
        return None

    def rms(d: np.ndarray, m: np.ndarray) -> float:
        return float(np.degrees(np.sqrt(np.mean(d[m] ** 2)))) if m.any() else math.nan

    e, t = rms(de, ok), rms(dt, ok)
    per = {n: [rms(de[:, j], ok[:, j]), rms(dt[:, j], ok[:, j])] for j, n in enumerate(names) if ok[:, j].any()}
    return Jitter(e, t, e / t if t > 0 else None, rms(dr, ok) if dr is not None else None, int(ok.sum()), per)


def calibration(err_rad: np.ndarray, sd_rad: np.ndarray, names: list[str]) -> Calibration | None:
    """:class:`Calibration` of signed errors (F, n) [rad] against sd (F, n) [rad]; None without a finite pair."""
    a, sd = np.abs(np.asarray(err_rad, dtype=float)), np.asarray(sd_rad, dtype=float)
    ok = np.isfinite(a) & np.isfinite(sd)
    if not ok.any():
        return None
    per = {n: [float(np.mean(a[ok[:, j], j] <= 2 * sd[ok[:, j], j])), float(np.degrees(np.median(sd[ok[:, j], j]))),
               float(np.degrees(np.median(a[ok[:, j], j])))] for j, n in enumerate(names) if ok[:, j].any()}
    return Calibration(float(np.mean(a[ok] <= 2 * sd[ok])), float(np.degrees(np.median(sd[ok]))),
                       float(np.degrees(np.median(a[ok]))), int(ok.sum()), per)


@dataclass
class Metrics:
    """Result of :func:`evaluate`; :meth:`to_dict` is what ``metrics.json`` holds.

    Attributes:
        result_dir, clip_dir: the folders compared.
        n_frames: frames evaluated (in poses.csv and in truth).
        n_frames_result: rows of poses.csv (frames without truth are not evaluated).
        keypoints: name -> :class:`KeypointError`, for keypoints present in both.
        mean_3d_error_mm: mean over all matched keypoints and frames [mm].
        mean_3d_error_mm_head_hands_elbows: the same over head, hands, elbows (None if none present).
        median_3d_error_mm: median over all matched keypoints and frames [mm].
        mean_2d_error_px: mean reprojection error over all keypoints and frames [px].
        fraction_tracked: fraction of frames with head and both hands within the threshold
            (None if one of them is missing).
        tracked_threshold_mm: that threshold [mm].
        joints: joint name -> :class:`JointError` for joints present in both.
        mean_joint_error_deg: mean absolute joint error over matched joints and frames [deg].
        fps: frames per second of the tracking run (summary.json), or None.
        seconds_per_frame: its inverse, or None.
        jitter: :class:`Jitter` of the joint angles, or None (no joint in both, or no three consecutive frames).
        calibration: :class:`Calibration` of poses.csv's ``<joint>_sd``, or None (no sd columns).
        n_nonfinite: non-finite (frame, keypoint) estimates left out.
        unmatched_keypoints: truth keypoints the result does not report.
        notes: remarks (missing keypoints for an aggregate, frames without truth, ...).
        frames: (F,) evaluated frame indices.
        errors_3d_mm: (F, k) per-frame 3-D errors [mm], columns in ``keypoints`` order.
        errors_2d_px: (F, k) per-frame reprojection errors [px].
    """

    result_dir: str
    clip_dir: str
    n_frames: int
    n_frames_result: int
    keypoints: dict[str, KeypointError]
    mean_3d_error_mm: float
    mean_3d_error_mm_head_hands_elbows: float | None
    median_3d_error_mm: float
    mean_2d_error_px: float
    fraction_tracked: float | None
    tracked_threshold_mm: float
    joints: dict[str, JointError]
    mean_joint_error_deg: float | None
    fps: float | None
    seconds_per_frame: float | None
    jitter: Jitter | None = None
    calibration: Calibration | None = None
    n_nonfinite: int = 0
    unmatched_keypoints: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    frames: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64), repr=False)
    errors_3d_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), repr=False)
    errors_2d_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), repr=False)

    def to_dict(self, *, per_frame: bool = False) -> dict[str, Any]:
        """JSON-friendly dict (per-frame arrays only with ``per_frame=True``)."""
        out = {k: v for k, v in asdict(self).items() if k not in ("frames", "errors_3d_mm", "errors_2d_px")}
        if per_frame:
            out["frames"] = self.frames.tolist()
            out["errors_3d_mm"] = self.errors_3d_mm.tolist()
            out["errors_2d_px"] = self.errors_2d_px.tolist()
        return out


def _nanstat(f: Any, a: np.ndarray) -> float:
    a = a[np.isfinite(a)]
    return float(f(a)) if a.size else math.nan


def evaluate_tracks(
    est: PoseTrack,
    truth: Truth,
    camera: Camera,
    *,
    tracked_threshold_mm: float = TRACKED_THRESHOLD_MM,
    result_dir: str = "",
    clip_dir: str = "",
    raw: PoseTrack | None = None,
) -> Metrics:
    """Metrics of an estimated :class:`PoseTrack` against :class:`Truth` (see the module docstring);
    ``raw``: the tracker's frame-by-frame estimate (poses_raw.csv), for its jitter.

    Raises:
        ClipError: no common keypoint or no common frame.
    """
    if not (isinstance(tracked_threshold_mm, int | float) and tracked_threshold_mm > 0):
        raise InvalidParameter(f"tracked_threshold_mm must be > 0, got {tracked_threshold_mm!r}")
    src = result_dir or "poses"
    tsrc = str(truth.path) if truth.path else "truth"
    notes: list[str] = []
    names = [k for k in est.keypoint_names if k in truth.keypoint_names]
    if not names:
        if not set(est.joint_names) & set(truth.joint_names):
            raise ClipError(f"no keypoint of {src} ({est.keypoint_names}) is in {tsrc} ({truth.keypoint_names}), "
                            "and no joint either")
        notes.append(f"no keypoint of {src} is in {tsrc}: joint-angle errors only")
    unmatched = [k for k in truth.keypoint_names if k not in est.keypoint_names]

    row_of = {int(f): i for i, f in enumerate(truth.frame)}
    est_rows = [i for i, f in enumerate(est.frame) if int(f) in row_of]
    if not est_rows:
        raise ClipError(f"no frame of {src} (frames {_span(est.frame)}) is in {tsrc} "
                        f"(frames {_span(truth.frame)})")
    if len(est_rows) < len(est):
        notes.append(f"{len(est) - len(est_rows)} frame(s) of poses.csv have no ground truth and are ignored")
    er = np.asarray(est_rows)
    tr = np.asarray([row_of[int(est.frame[i])] for i in est_rows])
    frames = est.frame[er].astype(np.int64)

    ei = [est.keypoint_names.index(k) for k in names]
    ti = [truth.keypoint_names.index(k) for k in names]
    p_est = est.keypoints[er][:, ei]  # (F, k, 3)
    p_true = truth.keypoints[tr][:, ti]
    with np.errstate(invalid="ignore"):
        finite = np.all(np.isfinite(p_est) & (np.abs(p_est) <= ABSURD), axis=-1)
    p_est = np.where(finite[..., None], p_est, np.nan)
    err3 = 1000.0 * np.linalg.norm(p_est - p_true, axis=-1)  # (F, k) mm, NaN where the estimate is
    n_nonfinite = int((~finite).sum())
    if n_nonfinite:
        notes.append(f"{n_nonfinite} non-finite (or beyond {ABSURD:g} m) keypoint estimate(s) left out of the means")
    if names:
        uv_est = camera.project(np.where(finite[..., None], p_est, 0.0))
        uv_true = camera.project(p_true)
        err2 = np.linalg.norm(uv_est - uv_true, axis=-1)
    else:
        err2 = np.zeros_like(err3)
    err2[~finite] = np.nan
    behind = int((camera.depth(p_true.reshape(-1, 3)) <= 0).sum())
    if behind:
        notes.append(f"{behind} true keypoint position(s) are behind the camera (2-D error unreliable)")

    per_kp = {
        k: KeypointError(
            mean_3d_mm=_nanstat(np.mean, err3[:, j]), median_3d_mm=_nanstat(np.median, err3[:, j]),
            max_3d_mm=_nanstat(np.max, err3[:, j]), mean_2d_px=_nanstat(np.mean, err2[:, j]),
            median_2d_px=_nanstat(np.median, err2[:, j]), n_frames=int(finite[:, j].sum()))
        for j, k in enumerate(names)
    }
    group = [j for j, k in enumerate(names) if k in HEAD_HANDS_ELBOWS]
    hhe = _nanstat(np.mean, err3[:, group]) if group else None
    if len(group) < len(HEAD_HANDS_ELBOWS):
        notes.append("head+hands+elbows aggregate lacks "
                     f"{[k for k in HEAD_HANDS_ELBOWS if k not in names]}")
    if all(k in names for k in HEAD_HANDS):
        hh = err3[:, [names.index(k) for k in HEAD_HANDS]]
        tracked = float(np.mean(np.all(np.nan_to_num(hh, nan=np.inf) < tracked_threshold_mm, axis=1)))
    else:
        tracked = None
        notes.append(f"fraction_tracked needs {list(HEAD_HANDS)}; missing "
                     f"{[k for k in HEAD_HANDS if k not in names]}")

    joints: dict[str, JointError] = {}
    jerr_all: list[np.ndarray] = []
    common = [(j, name) for j, name in enumerate(est.joint_names) if name in truth.joint_names]
    for j, name in common:
        d = est.q[er, j] - truth.q[tr, truth.joint_names.index(name)]
        d = np.degrees(np.abs((d + math.pi) % (2 * math.pi) - math.pi))
        joints[name] = JointError(_nanstat(np.mean, d), _nanstat(np.max, d))
        jerr_all.append(d)
    if truth.joint_names and not joints:
        notes.append("no joint name of poses.csv matches truth.npz: no joint-angle error")
    jit = cal = None
    if common:
        cols, names_j = [j for j, _ in common], [n for _, n in common]
        tq = truth.q[tr][:, [truth.joint_names.index(n) for n in names_j]]
        raw_q = None
        if raw is not None and list(raw.joint_names) == list(est.joint_names):
            rows = {int(f): i for i, f in enumerate(raw.frame)}
            if all(int(f) in rows for f in frames):
                raw_q = raw.q[[rows[int(f)] for f in frames]][:, cols]
        jit = jitter_deg(est.q[er][:, cols], tq, frames, names_j, raw_q)
        if est.sd is not None:
            cal = calibration(_wrap(est.q[er][:, cols] - tq), est.sd[er][:, cols], names_j)

    summary = read_summary(Path(result_dir)) if result_dir else {}
    fps, spf = _fps_from_summary(summary)
    return Metrics(
        result_dir=str(result_dir), clip_dir=str(clip_dir), n_frames=len(er), n_frames_result=len(est),
        keypoints=per_kp, mean_3d_error_mm=_nanstat(np.mean, err3), mean_3d_error_mm_head_hands_elbows=hhe,
        median_3d_error_mm=_nanstat(np.median, err3), mean_2d_error_px=_nanstat(np.mean, err2),
        fraction_tracked=tracked, tracked_threshold_mm=float(tracked_threshold_mm), joints=joints,
        mean_joint_error_deg=_nanstat(np.mean, np.concatenate(jerr_all)) if jerr_all else None,
        fps=fps, seconds_per_frame=spf, jitter=jit, calibration=cal, n_nonfinite=n_nonfinite,
        unmatched_keypoints=unmatched,
        notes=notes, frames=frames, errors_3d_mm=err3, errors_2d_px=err2,
    )


def _span(frames: np.ndarray) -> str:
    f = np.asarray(frames)
    return "none" if f.size == 0 else f"{int(f.min())}..{int(f.max())}"


def evaluate(
    result_dir: str | Path, clip_dir: str | Path, *, tracked_threshold_mm: float = TRACKED_THRESHOLD_MM
) -> Metrics:
    """Compare ``result_dir/poses.csv`` with ``clip_dir/truth.npz`` (camera from ``clip_dir/scene.json``).

    Frames/s come from ``result_dir/summary.json`` (``fps``, ``frames_per_second`` or
    ``seconds_per_frame``, at top level or one level down) if present; the raw estimate's jitter from
    ``result_dir/poses_raw.csv`` when there is one.

    Raises:
        ClipError: missing poses.csv, truth.npz or scene.json, a malformed file, or no common
            keypoint/frame (the message names the file).
    """
    result_dir, clip_dir = Path(result_dir), Path(clip_dir)
    if not (result_dir / POSES_CSV).is_file():
        raise ClipError(f"no result: {result_dir / POSES_CSV} does not exist")
    est = read_poses(result_dir / POSES_CSV)
    if len(est) == 0:
        raise ClipError(f"{result_dir / POSES_CSV} has no rows")
    truth = load_truth(clip_dir)
    camera = _load_camera(clip_dir)
    raw = read_poses(result_dir / POSES_RAW_CSV) if (result_dir / POSES_RAW_CSV).is_file() else None
    m = evaluate_tracks(est, truth, camera, tracked_threshold_mm=tracked_threshold_mm,
                        result_dir=str(result_dir), clip_dir=str(clip_dir), raw=raw)
    tracked_on = read_summary(result_dir).get("clip")
    folder = clip_dir if clip_dir.is_dir() else clip_dir.parent
    if isinstance(tracked_on, str) and Path(tracked_on).is_absolute() and Path(tracked_on).is_dir() \
            and Path(tracked_on).resolve() != folder.resolve():
        m.notes.insert(0, f"{result_dir / SUMMARY_JSON} says this result was tracked on {tracked_on}, "
                          f"not on {folder}")
    return m


def _f(v: float | None, fmt: str = "8.1f") -> str:
    return "-".rjust(int(fmt.split(".")[0])) if v is None or not math.isfinite(v) else format(v, fmt)


def format_table(metrics: Metrics) -> str:
    """Human-readable table of :class:`Metrics`."""
    m = metrics
    w = max([len("head+hands+elbows"), *(len(k) for k in m.keypoints)])
    lines = [f"{m.result_dir or 'result'} vs {m.clip_dir or 'truth'}: {m.n_frames} frame(s) evaluated "
             f"(of {m.n_frames_result} in poses.csv)",
             f"{'keypoint':<{w}}  {'mean 3D mm':>10}  {'median mm':>10}  {'max mm':>8}  {'mean 2D px':>10}"]
    for k, e in m.keypoints.items():
        lines.append(f"{k:<{w}}  {_f(e.mean_3d_mm, '10.1f')}  {_f(e.median_3d_mm, '10.1f')}  "
                     f"{_f(e.max_3d_mm)}  {_f(e.mean_2d_px, '10.2f')}")
    lines.append(f"{'all keypoints':<{w}}  {_f(m.mean_3d_error_mm, '10.1f')}  "
                 f"{_f(m.median_3d_error_mm, '10.1f')}  {'':>8}  {_f(m.mean_2d_error_px, '10.2f')}")
    lines.append(f"{'head+hands+elbows':<{w}}  {_f(m.mean_3d_error_mm_head_hands_elbows, '10.1f')}")
    if m.fraction_tracked is not None:
        lines.append(f"frames tracked (head and hands < {m.tracked_threshold_mm:g} mm): "
                     f"{100 * m.fraction_tracked:.1f} %")
    if m.joints:
        lines.append(f"joint angles: mean abs error {_f(m.mean_joint_error_deg, '.2f')} deg over "
                     f"{len(m.joints)} joint(s)")
        jw = max(len(k) for k in m.joints)
        lines.append(f"  {'joint':<{jw}}  {'mean deg':>8}  {'max deg':>8}")
        for k, e in m.joints.items():
            lines.append(f"  {k:<{jw}}  {_f(e.mean_abs_deg, '8.2f')}  {_f(e.max_abs_deg, '8.2f')}")
    if m.jitter is not None:
        j = m.jitter
        raw = f", frame by frame (poses_raw.csv) {j.raw_deg:.3f}" if j.raw_deg is not None else ""
        ratio = f" = {j.ratio:.2f} x the truth's" if j.ratio is not None else ""
        lines.append(f"jitter (RMS second difference of joint angles): estimate {j.estimate_deg:.3f} deg{ratio} "
                     f"({j.truth_deg:.3f}){raw}")
    if m.calibration is not None:
        c = m.calibration
        lines.append(f"uncertainty: truth within 2 sd in {100 * c.within_2sd:.1f} % of (frame, joint) pairs; "
                     f"median sd {c.median_sd_deg:.2f} deg, median |error| {c.median_abs_error_deg:.2f} deg")
    fps = f"{m.fps:.2f}" if m.fps is not None else "- (no fps in summary.json)"
    lines.append(f"frames/s: {fps}")
    lines += [f"note: {n}" for n in m.notes]
    return "\n".join(lines)
