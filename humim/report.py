"""Clinical report of a result folder: angles, repetitions, normal ranges, snapshots -> ``report.html``.

:func:`analyze` reads ``poses.csv`` / ``summary.json`` of a result folder, computes the clinical
angles (:mod:`humim.angles`), filters them and summarises the session (:mod:`humim.clinical`).
:func:`write_report` renders a self-contained HTML page (plots as embedded base64 PNG, made with
matplotlib, the optional ``report`` extra) with the repetition table, the normal adult ranges
shaded, overlay snapshots at the extremes of motion (when the clip is given: video frames with
the estimated keypoints projected through the clip's camera) and the settings used.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .angles import ANGLE_SIGNS, SIDES, AngleSeries, KeypointMap, SegmentMap, axis_name, body_axes, compute_angles
from .clinical import (
    DEFAULT_CUTOFF_HZ,
    RepetitionSettings,
    SessionSummary,
    fill_gaps,
    filter_angles,
    normal_range,
    sampling_rate,
    session_summary,
)
from .exceptions import ClipError, HumimError, HumimWarning, InvalidFrame
from .export import (
    ABSURD,
    BODY_JSON,
    CLINICAL_JSON,
    POSES_CSV,
    REPORT_HTML,
    PoseTrack,
    atomic_write_text,
    drop_implausible,
    read_poses,
    read_summary,
    write_json,
)
from .skeleton import DEFAULT_END_EFFECTORS, DEFAULT_REST, DEFAULT_URDF, Skeleton

#: Keypoint pairs drawn as bones on the snapshots (those present in the track).
BONES: tuple[tuple[str, str], ...] = (
    ("pelvis", "neck"), ("neck", "head"), ("neck", "left_shoulder"), ("neck", "right_shoulder"),
    ("left_shoulder", "left_elbow"), ("left_elbow", "left_wrist"), ("left_wrist", "left_hand"),
    ("right_shoulder", "right_elbow"), ("right_elbow", "right_wrist"), ("right_wrist", "right_hand"),
)

#: Plot groups: title -> angle families (left and right drawn together).
PLOT_GROUPS: dict[str, tuple[str, ...]] = {
    "Shoulder": ("shoulder_flexion", "shoulder_abduction", "shoulder_internal_rotation"),
    "Elbow and forearm": ("elbow_flexion", "forearm_pronation"),
    "Trunk": ("trunk_flexion", "trunk_lateral_bend", "trunk_rotation"),
    "Neck": ("neck_flexion", "neck_lateral_bend", "neck_rotation"),
}
SIDE_COLOURS = {"left": "#1f77b4", "right": "#d62728", None: "#2ca02c"}
NORMAL_COLOUR = "#b8e6b8"


def _require_matplotlib() -> Any:
    try:
        import matplotlib

        matplotlib.use("Agg", force=True)
        import matplotlib.pyplot as plt
    except ImportError as e:
        raise HumimError("the report needs matplotlib: pip install 'humim[report]'") from e
    return plt


# ---------------------------------------------------------------------------------------------- analysis
@dataclass
class Analysis:
    """Everything the report shows.

    Attributes:
        folder: result folder; track: its poses; summary: its summary.json (or {}).
        skeleton: the skeleton used for frame-based angles (None: keypoints only).
        fps: frame rate [Hz]; raw, angles: unfiltered and filtered angles [deg].
        session: repetition / asymmetry / normal-range summary of the filtered angles.
        settings: analysis settings (filter, method, repetition detection).
        notes: what limited the analysis (clip not found, no clinical angles and why, ...), as warned.
    """

    folder: Path
    track: PoseTrack
    summary: dict[str, Any]
    skeleton: Skeleton | None
    fps: float
    raw: AngleSeries
    angles: AngleSeries
    session: SessionSummary
    settings: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def result_fps(track: PoseTrack, summary: dict[str, Any]) -> float:
    """Frame rate: summary.json ``fps`` / ``fps_video`` (also under ``settings``), else the time column."""
    for d in (summary, summary.get("settings") or {}):
        for k in ("fps", "fps_video"):
            v = d.get(k) if isinstance(d, dict) else None
            if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v > 0:
                return float(v)
    return sampling_rate(track.time)


#: A skeleton is the result's when its forward kinematics puts the keypoints within this of poses.csv [m].
FK_TOLERANCE = 0.01


def keypoint_mismatch(skeleton: Skeleton, track: PoseTrack, rows: int = 9) -> float:
    """Distance [m] between the skeleton's keypoints at the track's q and the track's keypoints: the
    largest over the keypoints, median over up to ``rows`` frames spread over the track whose values are
    finite and plausible (a few edited or damaged rows do not decide); 0 when nothing can be compared."""
    common = [n for n in track.keypoint_names if n in skeleton.keypoints]
    if not common or not set(skeleton.joint_names) <= set(track.joint_names):
        return 0.0
    cols = [track.joint_names.index(n) for n in skeleton.joint_names]
    kcols = [track.keypoint_names.index(n) for n in common]
    Q, K = track.q[:, cols], track.keypoints[:, kcols]
    with np.errstate(invalid="ignore"):
        usable = np.isfinite(Q).all(axis=1) & (np.abs(Q) <= ABSURD).all(axis=1) \
            & (np.isfinite(K) & (np.abs(K) <= ABSURD)).all(axis=(1, 2))
    good = np.flatnonzero(usable)
    if not good.size:
        return 0.0
    picks = good[np.unique(np.linspace(0, good.size - 1, min(rows, good.size)).round().astype(int))]
    frames = [skeleton.keypoints[n] for n in common]
    off = [float(np.max(np.linalg.norm(skeleton.frame_positions(Q[i], frames) - K[i], axis=1))) for i in picks]
    return float(np.median(off))


def _tracked(make: Callable[[str], Skeleton], summary: dict[str, Any] | None, folder: str | Path | None) -> Skeleton:
    """The skeleton as the run tracked it: ``make(root)`` with summary.json's root mode (``root.mode``:
    fixed or free), and the fitted body of the folder's body.json when there is one."""
    root = (summary or {}).get("root")
    mode = root.get("mode") if isinstance(root, dict) else root
    sk = make(mode if mode in ("fixed", "free") else "fixed")
    body = Path(folder) / BODY_JSON if folder is not None else None
    if body is not None and body.is_file():
        from .body import BodyShape, apply_body

        sk = apply_body(sk, BodyShape.load(body))
    return sk


def resolve_skeleton(track: PoseTrack, clip: str | Path | None = None, summary: dict[str, Any] | None = None,
                     folder: str | Path | None = None) -> Skeleton | None:
    """The skeleton of a result: the clip's (scene.json ``urdf``), else the default model if joints match;
    with the root mode summary.json names and the body fitted by the run (``folder``/body.json).

    Without ``clip``, summary.json's ``clip`` path is tried as given (relative to the working
    directory), then relative to ``folder`` and to ``folder``'s parent (where ``humim track`` puts a
    result next to its clip). A given ``clip`` without scene.json, or whose URDF cannot be loaded, is
    a ClipError; a summary.json clip that is not found, cannot be loaded or whose joints are not the
    track's is reported (HumimWarning naming the paths tried) before falling back to the default
    model, or to None (keypoint angles only) when the track's joints are not the default model's.
    """
    candidates: list[Path] = []
    named = None
    if clip is not None:
        if not (Path(clip) / "scene.json").is_file():
            raise ClipError(f"{clip}: no scene.json (the clip folder gives the skeleton's URDF)")
        candidates.append(Path(clip))
    elif summary and isinstance(summary.get("clip"), str) and summary["clip"]:
        named = Path(summary["clip"])
        candidates.append(named)
        if folder is not None and not named.is_absolute():
            candidates += [Path(folder) / named, Path(folder).resolve().parent / named]
    problem = None
    for c in candidates:
        if not (c / "scene.json").is_file():
            continue
        from .io import load_clip

        try:
            sk = _tracked(load_clip(c, validate=False).skeleton, summary, folder)
        except HumimError as e:
            if clip is not None:
                raise
            problem = f"its skeleton could not be loaded ({e})"
            break
        missing = sorted(set(sk.joint_names) - set(track.joint_names))
        off = keypoint_mismatch(sk, track)
        if not missing and off <= FK_TOLERANCE:
            return sk
        why = (f"its URDF has joints that are not in poses.csv ({', '.join(missing[:5])}"
               f"{', ...' if len(missing) > 5 else ''})" if missing else
               f"its URDF puts the keypoints {off:.3g} m away from poses.csv's")
        if clip is not None:
            raise ClipError(f"{c}: {why}: not the skeleton of this result")
        problem = why
        break
    else:
        plain = bool(summary) and str(summary.get("urdf", "")) == str(DEFAULT_URDF.resolve())
        if named is not None and not plain:  # a plain video's folder has no scene.json: the default model
            tried = list(dict.fromkeys(str(c.absolute()) for c in candidates))
            problem = f"it was not found (tried {', '.join(tried)})"
    sk = _tracked(lambda root: Skeleton.from_urdf(DEFAULT_URDF, end_effectors=DEFAULT_END_EFFECTORS,
                                                  rest=DEFAULT_REST, root=root), summary, folder)
    ok = set(sk.joint_names) <= set(track.joint_names)
    off = keypoint_mismatch(sk, track) if ok else 0.0
    where = f"{Path(folder) / 'summary.json'}" if folder is not None else "summary.json"
    fallback = "no skeleton: angles from keypoints only, no BVH" if not ok or off > FK_TOLERANCE else \
        "using the default model"
    hint = "give the clip folder: humim report DIR CLIP, humim export DIR --clip CLIP"
    if problem is not None:
        warnings.warn(f"{where}: clip {str(named)!r}: {problem}; {fallback} (to use its URDF, {hint})",
                      HumimWarning, stacklevel=2)
    elif off > FK_TOLERANCE:
        warnings.warn(f"the default model has the result's joints but puts its keypoints {off:.3g} m away from "
                      f"poses.csv's: not its skeleton; {fallback} ({hint})", HumimWarning, stacklevel=2)
    return sk if ok and off <= FK_TOLERANCE else None


#: How to give the mappings (in the report and in warnings).
MAPPING_HINT = ("give the skeleton's names with --segments '{\"thorax\": FRAME, \"pelvis\": FRAME, \"head\": "
                "FRAME, \"left_humerus\": FRAME, ...}' (frame-based angles) or --keypoint-map '{\"neck\": KEYPOINT, "
                "...}' (keypoint-based), as JSON or a JSON file; fields not given keep humim's names, null skips a "
                "segment")


#: A time cell this far from ``frame / fps`` (plus the file's own offset) is absurd and replaced [s].
TIME_TOLERANCE = 1.0


def _checked_time(track: PoseTrack, fps: float, source: str) -> PoseTrack:
    """The track with time cells that are not finite or absurd (over :data:`TIME_TOLERANCE` from
    ``frame / fps`` plus the median offset of the others) replaced by that value (HumimWarning)."""
    t = np.asarray(track.time, dtype=float)
    expected = track.frame / fps
    finite = np.isfinite(t)
    offset = float(np.median(t[finite] - expected[finite])) if finite.any() else 0.0
    with np.errstate(invalid="ignore"):
        bad = ~finite | (np.abs(t - expected - offset) > TIME_TOLERANCE)
    if not bad.any():
        return track
    i = int(np.flatnonzero(bad)[0])
    warnings.warn(f"{source}: {int(bad.sum())} time cell(s) not finite or absurd (e.g. frame {int(track.frame[i])}: "
                  f"{t[i]:.4g} s) replaced by frame / fps ({fps:.4g} frames/s)", HumimWarning, stacklevel=3)
    return PoseTrack(track.joint_names, track.keypoint_names, track.frame, np.where(bad, expected + offset, t),
                     track.q, track.keypoints)


def load_result(folder: str | Path, clip: str | Path | None = None
                ) -> tuple[PoseTrack, dict[str, Any], float, Skeleton | None]:
    """(track, summary, fps, skeleton) of a result folder for the report and the exports.

    poses.csv without rows is a ClipError; values no pose can have (non-finite, absurd, outside the
    URDF limits of the skeleton found by :func:`resolve_skeleton`) are set to NaN and warned about
    (:func:`humim.export.drop_implausible`), as are absurd time cells (replaced by frame / fps).
    """
    folder = Path(folder)
    source = str(folder / POSES_CSV)
    track = read_poses(folder)
    if len(track) == 0:
        raise ClipError(f"{source}: a header but no rows, no frame to use")
    summary = read_summary(folder)
    fps = result_fps(track, summary)
    track = _checked_time(track, fps, source)
    skeleton = resolve_skeleton(track, clip, summary, folder)
    return drop_implausible(track, skeleton, source), summary, fps, skeleton


def track_angles(track: PoseTrack, skeleton: Skeleton | None, *, method: str = "auto",
                 segments: SegmentMap | None = None, kmap: KeypointMap | None = None) -> AngleSeries:
    """:func:`humim.angles.compute_angles` of a track with missing (NaN) cells: NaN exactly where an
    angle depends on a missing value, the other angles of that frame kept.

    Missing joint values and keypoint coordinates are interpolated over time for the computation
    (:func:`humim.clinical.fill_gaps`), then every angle that depends on one of them is set back to
    NaN in that frame. Which angles depend on which joint / keypoint is found by moving it (0.1 rad,
    5 cm) in one frame and seeing which angles change, so it holds for any skeleton. A joint or
    keypoint missing in every frame leaves the angles that depend on it NaN throughout.
    """
    q, kp = np.array(track.q, dtype=float), np.array(track.keypoints, dtype=float)
    bad_q, bad_k = ~np.isfinite(q), ~np.isfinite(kp).all(axis=-1)
    if not (bad_q.any() or bad_k.any()):
        return compute_angles(track, skeleton, method=method, segments=segments, kmap=kmap)
    for j in np.flatnonzero(bad_q.any(axis=0)):
        q[:, j] = fill_gaps(q[:, j])[0] if (~bad_q[:, j]).any() else 0.0
    for k in np.flatnonzero(bad_k.any(axis=0)):
        for c in range(3):
            kp[:, k, c] = fill_gaps(np.where(bad_k[:, k], np.nan, kp[:, k, c]))[0] if (~bad_k[:, k]).any() else 0.0

    def angles_of(Q: np.ndarray, K: np.ndarray, rows: slice) -> AngleSeries:
        part = PoseTrack(track.joint_names, track.keypoint_names, track.frame[rows], track.time[rows], Q, K)
        return compute_angles(part, skeleton, method=method, segments=segments, kmap=kmap)

    a = angles_of(q, kp, slice(None))
    values = a.values.copy()
    i0 = slice(0, 1)
    base = angles_of(q[i0], kp[i0], i0).values[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", HumimWarning)  # the probes repeat compute_angles' warnings
        for j in np.flatnonzero(bad_q.any(axis=0)):
            moved = q[i0].copy()
            moved[0, j] += 0.1 if moved[0, j] <= 0 else -0.1
            dep = ~np.isclose(angles_of(moved, kp[i0], i0).values[0], base, atol=1e-9, equal_nan=True)
            values[np.ix_(bad_q[:, j], dep)] = np.nan
        for k in np.flatnonzero(bad_k.any(axis=0)):
            moved = kp[i0].copy()
            moved[0, k] += 0.05
            dep = ~np.isclose(angles_of(q[i0], moved, i0).values[0], base, atol=1e-9, equal_nan=True)
            values[np.ix_(bad_k[:, k], dep)] = np.nan
    return AngleSeries(np.asarray(track.time, dtype=float), a.names, values, a.method)


def analyze(folder: str | Path, clip: str | Path | None = None, *, cutoff: float | None = DEFAULT_CUTOFF_HZ,
            method: str = "auto", repetitions: RepetitionSettings | None = None,
            segments: SegmentMap | None = None, kmap: KeypointMap | None = None) -> Analysis:
    """Angles, filtering and session summary of a result folder.

    Args:
        folder: result folder with poses.csv (and summary.json).
        clip: the clip folder (for its URDF); optional.
        cutoff: low-pass cutoff [Hz] (None or 0: no filtering).
        method: ``auto`` / ``frames`` / ``keypoints`` (see :func:`humim.angles.compute_angles`).
        repetitions: repetition detection settings.
        segments, kmap: which skeleton frames / keypoints are the anatomical segments (default
            humim's model's names). When the default names are not in the skeleton / track, the
            analysis has no clinical angles and says why in ``notes`` (also a HumimWarning);
            a map that is given and does not fit is an InvalidFrame error.
    """
    folder = Path(folder)
    with warnings.catch_warnings(record=True) as caught:  # shown in the report too
        warnings.simplefilter("always", HumimWarning)
        track, summary, fps, skeleton = load_result(folder, clip)
        try:
            raw = track_angles(track, skeleton, method=method, segments=segments, kmap=kmap)
        except InvalidFrame as e:
            if segments is not None or kmap is not None:
                raise
            warnings.warn(f"clinical angles not computed: {e}; {MAPPING_HINT}", HumimWarning, stacklevel=2)
            raw = AngleSeries(np.asarray(track.time, dtype=float), [], np.zeros((len(track), 0)), "none")
    for w in caught:
        warnings.warn(w.message, w.category, stacklevel=2)
    notes = [str(w.message) for w in caught if issubclass(w.category, HumimWarning)]
    angles = filter_angles(raw, fps, cutoff) if cutoff and raw.names else raw
    rep = repetitions or RepetitionSettings()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", HumimWarning)  # already reported by compute_angles
        axes = body_axes(track.keypoints, track.keypoint_names, kmap)
    settings = {"filter": {"type": "Butterworth low-pass, zero lag (sosfiltfilt)", "order": 4,
                           "cutoff_hz": cutoff} if cutoff else None,
                "method": raw.method, "fps": fps,
                "skeleton": str(skeleton.urdf_path) if skeleton is not None and skeleton.urdf_path else None,
                "world_up": axis_name(axes[:, 2]) if axes is not None else None,
                **({"notes": notes} if notes else {})}
    session = session_summary(angles, fps=fps, settings=rep, extra_settings=settings)
    return Analysis(folder, track, summary, skeleton, fps, raw, angles, session, settings, notes)


# ---------------------------------------------------------------------------------------------- plots
def _png(fig: Any) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _label(family: str) -> str:
    return family.replace("_", " ")


def plot_group(an: Analysis, title: str, families: Sequence[str]) -> str | None:
    """Base64 PNG of one plot group (one panel per angle family, left/right), or None if all NaN."""
    plt = _require_matplotlib()
    panels = []
    for fam in families:
        cols = [(s, f"{s}_{fam}") for s in SIDES] if not fam.startswith(("trunk", "neck")) else [(None, fam)]
        cols = [(s, c) for s, c in cols if c in an.angles and np.isfinite(an.angles[c]).any()]
        if cols:
            panels.append((fam, cols))
    if not panels:
        return None
    fig, axes = plt.subplots(len(panels), 1, figsize=(9, 2.3 * len(panels)), sharex=True, squeeze=False)
    t = an.angles.time
    for ax, (fam, cols) in zip(axes[:, 0], panels, strict=True):
        nr = normal_range(fam)
        if nr is not None:
            lo = nr.low if nr.low is not None else 0.0
            hi = nr.high if nr.high is not None else 0.0
            ax.axhspan(lo, hi, color=NORMAL_COLOUR, alpha=0.45, lw=0, label="normal range")
        for side, c in cols:
            ax.plot(t, an.angles[c], color=SIDE_COLOURS[side], lw=1.6, label=side or fam.split("_")[0])
            summ = an.session.angles.get(c)
            if summ is not None and summ.repetitions:
                pk = [r.peak_frame for r in summ.repetitions]
                ax.plot(t[pk], an.angles[c][pk], "v", color=SIDE_COLOURS[side], ms=6)
        vals = np.concatenate([an.angles[c] for _, c in cols])
        vals = vals[np.isfinite(vals)]
        if vals.size:
            pad = max(5.0, 0.1 * float(np.ptp(vals)))
            ax.set_ylim(float(vals.min()) - pad, float(vals.max()) + pad)
        ax.set_ylabel(f"{_label(fam)} [deg]", fontsize=8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right", ncol=3)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(title)
    return _png(fig)


# ---------------------------------------------------------------------------------------------- snapshots
def snapshot_frames(an: Analysis, n: int = 4) -> list[tuple[int, str]]:
    """(row index, caption) of up to n frames at the extremes of the most-moving angles.

    Angles with repetitions come first (largest mean excursion first), then the others by range.
    """
    ranked = sorted(((s.count > 0, s.mean_excursion or s.range, name) for name, s in an.session.angles.items()
                     if math.isfinite(s.range)), reverse=True)
    out: list[tuple[int, str]] = []
    for _, _, name in ranked:
        x = an.angles[name]
        if not np.isfinite(x).any():
            continue
        for which, idx in (("max", int(np.nanargmax(x))), ("min", int(np.nanargmin(x)))):
            if all(abs(idx - i) > 2 for i, _ in out):
                cap = f"{_label(name)} {which} {x[idx]:.0f} deg at t = {an.angles.time[idx]:.2f} s"
                out.append((idx, cap))
            if len(out) >= n:
                return sorted(out)
    return sorted(out)


def draw_keypoints(image: np.ndarray, uv: dict[str, np.ndarray]) -> np.ndarray:
    """Copy of a BGR image with keypoints (name -> pixel) and the :data:`BONES` between them."""
    import cv2

    out = image.copy()
    for a, b in BONES:
        if a in uv and b in uv and np.isfinite(uv[a]).all() and np.isfinite(uv[b]).all():
            cv2.line(out, tuple(int(round(v)) for v in uv[a]), tuple(int(round(v)) for v in uv[b]),
                     (40, 230, 40), 2, cv2.LINE_AA)
    for name, p in uv.items():
        if np.isfinite(p).all():
            colour = (255, 80, 30) if name.startswith("left") else (30, 30, 230) if name.startswith("right") \
                else (0, 200, 255)
            cv2.circle(out, tuple(int(round(v)) for v in p), 4, colour, -1, cv2.LINE_AA)
    return out


def snapshots(an: Analysis, clip: str | Path, n: int = 4, width: int = 360) -> list[tuple[str, str]]:
    """(base64 PNG, caption) overlays of video frames at the extremes of motion."""
    import cv2

    from .camera import Camera
    from .io import find_video

    clip = Path(clip)
    camera = Camera.from_json(clip / "scene.json")
    video = find_video(clip)
    picks = snapshot_frames(an, n)
    want = {int(an.track.frame[i]): (i, cap) for i, cap in picks}
    images: dict[int, np.ndarray] = {}
    if video.is_dir():
        from .io import open_video

        with open_video(video) as reader:
            for k, img in reader:
                if k in want:
                    images[k] = img
                if len(images) == len(want):
                    break
    else:
        cap = cv2.VideoCapture(str(video))
        try:
            k, last = 0, max(want) if want else -1
            while k <= last:
                ok, img = cap.read()
                if not ok:
                    break
                if k in want:
                    images[k] = img
                k += 1
        finally:
            cap.release()
    out = []
    for f, (i, caption) in sorted(want.items()):
        if f not in images:
            warnings.warn(f"{video}: frame {f} could not be read for the report", RuntimeWarning,
                          stacklevel=2)
            continue
        kp = an.track.keypoints[i]
        uv_all, depth = camera.project_with_depth(kp)
        uv = {nm: (uv_all[j] if depth[j] > 0.05 else np.full(2, np.nan))
              for j, nm in enumerate(an.track.keypoint_names)}
        img = draw_keypoints(images[f], uv)
        s = width / img.shape[1]
        img = cv2.resize(img, (width, max(1, int(round(img.shape[0] * s)))), interpolation=cv2.INTER_AREA)
        ok, buf = cv2.imencode(".png", img)
        if ok:
            out.append((base64.b64encode(buf.tobytes()).decode("ascii"), f"frame {f}: {caption}"))
    return out


# ---------------------------------------------------------------------------------------------- HTML
def _fmt(v: Any, nd: int = 1) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return html.escape(str(v))


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]], cls: str = "") -> str:
    h = "".join(f"<th>{html.escape(c)}</th>" for c in header)
    body = "".join("<tr>" + "".join(f"<td>{_fmt(v)}</td>" for v in r) + "</tr>" for r in rows)
    return f'<table class="{cls}"><thead><tr>{h}</tr></thead><tbody>{body}</tbody></table>'


def _flatten(d: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """Nested dict -> (dotted key, value) rows; long lists summarised."""
    if isinstance(d, dict) and d:
        out: list[tuple[str, Any]] = []
        for k, v in d.items():
            out += _flatten(v, f"{prefix}.{k}" if prefix else str(k))
        return out
    if isinstance(d, list) and len(d) > 8:
        return [(prefix, f"[{len(d)} values]")]
    if isinstance(d, list | bool | dict) or d is None:
        return [(prefix, json.dumps(d))]
    return [(prefix, d)]


CSS = """
body{font-family:system-ui,Segoe UI,Helvetica,Arial,sans-serif;margin:24px;color:#222;max-width:1100px}
h1{font-size:22px;margin-bottom:4px} h2{font-size:17px;margin-top:28px;border-bottom:1px solid #ddd}
table{border-collapse:collapse;font-size:12px;margin:8px 0} th,td{border:1px solid #ccc;padding:3px 7px}
th{background:#f0f3f7} td{text-align:right} td:first-child{text-align:left}
.snaps{display:flex;flex-wrap:wrap;gap:10px} figure{margin:0} figcaption{font-size:11px;max-width:360px}
.note{font-size:12px;color:#555} img.plot{max-width:100%}
.warn{font-size:13px;background:#fff6e0;border:1px solid #e0b84d;padding:6px 12px;margin:10px 0}
"""


def input_notes(summary: dict[str, Any], rows: int | None = None) -> list[str]:
    """What the tracking run's summary.json says about input that limits trust in the result
    (plain-text sentences for the report; empty when there is nothing to say). ``rows``: the rows of
    poses.csv, to say when summary.json counts others."""
    notes = []
    if not summary:
        notes.append("There is no summary.json: whether the tracking run finished, and how many frames the clip "
                     "has, is not known; this report covers the frames in poses.csv.")
    elif "running" in summary:
        notes.append("summary.json says the tracking run had not finished (it was stopped, or is still running): "
                     "this report covers the frames in poses.csv, perhaps only part of the clip.")
    elif summary.get("complete") is False:
        done, total = summary.get("frames_done"), summary.get("frames_total")
        why = summary.get("error") or "no error recorded"
        notes.append(f"The tracking run stopped after {done} of {total} frames ({why}); this report covers "
                     "the frames done.")
    elif rows is not None and summary.get("complete") is True and summary.get("frames_done") != rows:
        notes.append(f"summary.json says {summary.get('frames_done')} frames were tracked, but poses.csv has {rows} "
                     "rows: the two may not belong together (an edited or copied file?).")
    bg = str(summary.get("background") or "")
    if bg.startswith("median"):
        notes.append("The clip had no background.png: the empty scene was estimated from the video "
                     f"({bg}). Expect about twice the 2-D error of a run with a recorded empty scene.")
    if bg.startswith("background.png, translated"):
        notes.append(f"The camera moved after background.png was taken: {bg.split(', ', 1)[1]}. Sharp edges of "
                     "the scene may still show as foreground; record the empty scene again if the camera is moved.")
    if summary.get("mask_note"):
        notes.append(f"The tracker warned that {summary['mask_note']}.")
    ref = summary.get("init_refinement") or {}
    if ref.get("applied"):
        notes.append(f"init.json's pose was corrected on the first frame (joints moved "
                     f"{float(ref.get('joint_change_rms_deg', 0.0)):.1f} deg rms): check that init.json "
                     "describes the first frame.")
    keys = summary.get("keyframes") or []
    if keys:
        notes.append(f"The tracker was restarted at {len(keys)} keyframe(s) "
                     f"({len(summary.get('keyframes_refined') or [])} corrected on their frame).")
    return notes


def _filter_text(f: dict[str, Any] | None) -> str:
    if not f:
        return "none"
    return f"{f.get('type')}, order {f.get('order')}, cutoff {f.get('cutoff_hz')} Hz"


def render_html(an: Analysis, snaps: Sequence[tuple[str, str]] = ()) -> str:
    """The report page (self-contained HTML)."""
    name = html.escape(an.folder.name)
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>humim report: {name}"
             f"</title><style>{CSS}</style></head><body>"]
    parts.append(f"<h1>humim clinical report — {html.escape(an.folder.name)}</h1>")
    parts.append(f"<p class='note'>{len(an.track)} frames at {an.fps:.3g} frames/s "
                 f"({an.session.duration:.1f} s); angles from {html.escape(an.raw.method)}; "
                 f"filter: {html.escape(_filter_text(an.settings.get('filter')))}.</p>")
    notes = input_notes(an.summary, len(an.track))
    notes[:0] = [n[0].upper() + n[1:] + "." for n in an.notes]
    if notes:
        parts.append("<div class='warn'><b>About the input</b><ul>"
                     + "".join(f"<li>{html.escape(n)}</li>" for n in notes) + "</ul></div>")
    # session table
    rows = []
    for name, s in an.session.angles.items():
        nr = normal_range(name)
        normal = f"{_fmt(nr.low, 0)} to {_fmt(nr.high, 0)}" if nr else "–"
        rows.append([name, s.count, s.min, s.max, s.range, s.mean_excursion, s.mean_duration,
                     s.max_peak_speed, normal, s.percent_of_normal_high, s.percent_of_normal_low])
    parts.append("<h2>Session summary</h2>")
    parts.append(_table(["angle", "repetitions", "min [deg]", "max [deg]", "range [deg]",
                         "mean excursion [deg]", "mean duration [s]", "peak speed [deg/s]",
                         "normal range [deg]", "% normal (+)", "% normal (−)"], rows, "summary"))
    parts.append("<p class='note'>Normal adult ranges: American Academy of Orthopaedic Surgeons (1965), "
                 "Greene &amp; Heckman, <i>The Clinical Measurement of Joint Motion</i> (AAOS 1994), "
                 "Norkin &amp; White, <i>Measurement of Joint Motion</i> (5th ed., 2016). Signs: "
                 + "; ".join(f"{html.escape(k.replace('_', ' '))}: {html.escape(v)}"
                             for k, v in ANGLE_SIGNS.items())
                 + ".</p>")
    if an.session.asymmetry:
        parts.append("<h2>Left / right asymmetry</h2>")
        parts.append(_table(["angle", "left [deg]", "right [deg]", "right − left [deg]",
                             "symmetry index [%]", "left reps", "right reps"],
                            [[a.angle, a.left, a.right, a.difference, a.symmetry_index, a.left_count,
                              a.right_count] for a in an.session.asymmetry]))
    # repetitions
    rep_rows = [[name, r.index + 1, r.start_time, r.end_time, r.duration, r.min, r.max, r.excursion,
                 r.peak_speed] for name, s in an.session.angles.items() for r in s.repetitions]
    parts.append("<h2>Repetitions</h2>")
    parts.append(_table(["angle", "#", "start [s]", "end [s]", "duration [s]", "min [deg]", "max [deg]",
                         "excursion [deg]", "peak speed [deg/s]"], rep_rows, "reps") if rep_rows
                 else "<p>No repetitions detected.</p>")
    # plots
    parts.append("<h2>Angles over time</h2><p class='note'>Shaded band: normal adult range; triangles: "
                 "repetition peaks. Left side blue, right side red.</p>")
    for title, fams in PLOT_GROUPS.items():
        png = plot_group(an, title, fams)
        if png:
            parts.append(f"<img class='plot' alt='{html.escape(title)}' src='data:image/png;base64,{png}'>")
    if snaps:
        parts.append("<h2>Snapshots at the extremes of motion</h2><div class='snaps'>")
        for png, cap in snaps:
            parts.append(f"<figure><img alt='snapshot' src='data:image/png;base64,{png}'>"
                         f"<figcaption>{html.escape(cap)}</figcaption></figure>")
        parts.append("</div>")
    parts.append("<h2>Settings</h2>")
    parts.append("<h3 style='font-size:14px'>Analysis</h3>")
    parts.append(_table(["setting", "value"], _flatten({k: v for k, v in an.settings.items() if k != "notes"})))
    if an.summary:
        parts.append("<h3 style='font-size:14px'>Tracking (summary.json)</h3>")
        parts.append(_table(["setting", "value"], _flatten(an.summary)))
    parts.append("</body></html>")
    return "\n".join(parts)


def write_report(folder: str | Path, clip: str | Path | None = None, *, out: str | Path | None = None,
                 cutoff: float | None = DEFAULT_CUTOFF_HZ, method: str = "auto",
                 repetitions: RepetitionSettings | None = None, n_snapshots: int = 4,
                 segments: SegmentMap | None = None, kmap: KeypointMap | None = None) -> Path:
    """Analyse a result folder and write ``report.html`` (default: in the folder) and ``clinical.json``.

    Without clinical angles (see :func:`analyze`) the report is still written, saying why at the top.
    """
    _require_matplotlib()
    an = analyze(folder, clip, cutoff=cutoff, method=method, repetitions=repetitions, segments=segments,
                 kmap=kmap)
    snaps = snapshots(an, clip, n_snapshots) if clip is not None else []
    out = Path(out) if out is not None else an.folder / REPORT_HTML
    atomic_write_text(out, render_html(an, snaps))
    write_json(out.parent / CLINICAL_JSON, an.session.to_json())
    return out
