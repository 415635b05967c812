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
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .angles import ANGLE_SIGNS, SIDES, AngleSeries, compute_angles
from .clinical import (
    DEFAULT_CUTOFF_HZ,
    RepetitionSettings,
    SessionSummary,
    filter_angles,
    normal_range,
    sampling_rate,
    session_summary,
)
from .exceptions import ClipError, HumimError
from .export import SUMMARY_JSON, PoseTrack, read_poses
from .skeleton import Skeleton

REPORT_HTML = "report.html"
CLINICAL_JSON = "clinical.json"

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


def read_summary(folder: str | Path) -> dict[str, Any]:
    """summary.json of a result folder as a dict ({} when absent)."""
    p = Path(folder) / SUMMARY_JSON
    if not p.is_file():
        return {}
    try:
        data = json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise ClipError(f"{p}: invalid JSON at line {e.lineno}: {e.msg}") from e
    return data if isinstance(data, dict) else {}


def result_fps(track: PoseTrack, summary: dict[str, Any]) -> float:
    """Frame rate: summary.json ``fps`` / ``fps_video`` (also under ``settings``), else the time column."""
    for d in (summary, summary.get("settings") or {}):
        for k in ("fps", "fps_video"):
            v = d.get(k) if isinstance(d, dict) else None
            if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v > 0:
                return float(v)
    return sampling_rate(track.time)


def resolve_skeleton(track: PoseTrack, clip: str | Path | None = None, summary: dict[str, Any] | None = None,
                     folder: str | Path | None = None) -> Skeleton | None:
    """The skeleton of a result: the clip's (scene.json ``urdf``), else the default model if joints match.

    Without ``clip``, summary.json's ``clip`` path is tried (as given, then relative to ``folder``).
    """
    candidates: list[Path] = []
    if clip is not None:
        candidates.append(Path(clip))
    elif summary and isinstance(summary.get("clip"), str):
        candidates.append(Path(summary["clip"]))
        if folder is not None and not Path(summary["clip"]).is_absolute():
            candidates.append(Path(folder) / summary["clip"])
    for c in candidates:
        if (c / "scene.json").is_file():
            from .io import load_clip

            try:
                sk = load_clip(c, validate=False).skeleton()
            except HumimError:
                if clip is not None:
                    raise
                continue
            if set(sk.joint_names) <= set(track.joint_names):
                return sk
    sk = Skeleton.default()
    return sk if set(sk.joint_names) <= set(track.joint_names) else None


def analyze(folder: str | Path, clip: str | Path | None = None, *, cutoff: float | None = DEFAULT_CUTOFF_HZ,
            method: str = "auto", repetitions: RepetitionSettings | None = None) -> Analysis:
    """Angles, filtering and session summary of a result folder.

    Args:
        folder: result folder with poses.csv (and summary.json).
        clip: the clip folder (for its URDF); optional.
        cutoff: low-pass cutoff [Hz] (None or 0: no filtering).
        method: ``auto`` / ``frames`` / ``keypoints`` (see :func:`humim.angles.compute_angles`).
        repetitions: repetition detection settings.
    """
    folder = Path(folder)
    track = read_poses(folder)
    if len(track) == 0:
        raise ClipError(f"{folder / 'poses.csv'}: no frames")
    summary = read_summary(folder)
    fps = result_fps(track, summary)
    skeleton = resolve_skeleton(track, clip, summary, folder)
    raw = compute_angles(track, skeleton, method=method)
    angles = filter_angles(raw, fps, cutoff) if cutoff else raw
    rep = repetitions or RepetitionSettings()
    settings = {"filter": {"type": "Butterworth low-pass, zero lag (sosfiltfilt)", "order": 4,
                           "cutoff_hz": cutoff} if cutoff else None,
                "method": raw.method, "fps": fps,
                "skeleton": str(skeleton.urdf_path) if skeleton is not None and skeleton.urdf_path else None}
    session = session_summary(angles, fps=fps, settings=rep, extra_settings=settings)
    return Analysis(folder, track, summary, skeleton, fps, raw, angles, session, settings)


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


def input_notes(summary: dict[str, Any]) -> list[str]:
    """What the tracking run's summary.json says about input that limits trust in the result
    (plain-text sentences for the report; empty when there is nothing to say)."""
    notes = []
    if summary.get("complete") is False:
        done, total = summary.get("frames_done"), summary.get("frames_total")
        why = summary.get("error") or "no error recorded"
        notes.append(f"The tracking run stopped after {done} of {total} frames ({why}); this report covers "
                     "the frames done.")
    bg = str(summary.get("background") or "")
    if bg.startswith("median"):
        notes.append("The clip had no background.png: the empty scene was estimated from the video "
                     f"({bg}). Expect about twice the 2-D error of a run with a recorded empty scene.")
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
    notes = input_notes(an.summary)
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
    parts.append(_table(["setting", "value"], _flatten(an.settings)))
    if an.summary:
        parts.append("<h3 style='font-size:14px'>Tracking (summary.json)</h3>")
        parts.append(_table(["setting", "value"], _flatten(an.summary)))
    parts.append("</body></html>")
    return "\n".join(parts)


def write_report(folder: str | Path, clip: str | Path | None = None, *, out: str | Path | None = None,
                 cutoff: float | None = DEFAULT_CUTOFF_HZ, method: str = "auto",
                 repetitions: RepetitionSettings | None = None, n_snapshots: int = 4) -> Path:
    """Analyse a result folder and write ``report.html`` (default: in the folder) and ``clinical.json``."""
    _require_matplotlib()
    an = analyze(folder, clip, cutoff=cutoff, method=method, repetitions=repetitions)
    snaps = snapshots(an, clip, n_snapshots) if clip is not None else []
    out = Path(out) if out is not None else an.folder / REPORT_HTML
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(render_html(an, snaps), encoding="utf-8")
    from .export import write_json

    write_json(out.parent / CLINICAL_JSON, an.session.to_json())
    return out
