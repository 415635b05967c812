"""Tracking people who are not the model: bodies x seeds, seated and standing, exact body vs fitted.

Run ``python benchmarks/model_mismatch.py`` (or ``humim bench model_mismatch``). For every body of
:data:`BODIES` (the presets of :mod:`humim.synth.people`: the model itself, 1.50 m and 1.95 m tall, slim,
broad, long and short arms, long legs, loose clothes, drawn as ellipsoids), every seed and both postures
of :data:`POSTURES` (seated: the upper-body routine, fixed root; standing: the full body stepping 0.60 m
forward and back while raising the arms, free root), one clip is rendered (640x480, 15 fps), then tracked
with EE-25 twice by :func:`humim.pipeline.track_clip`:

* ``exact``: ``body=`` the clip's truth_body.json (the tracker knows the person's body);
* ``fitted``: ``body="fit"``: the tracker starts from the URDF's own body and must fit it (the default,
  ``body=None``, fits it only when nothing says who is filmed: a free root, no init.json, a plain video);
* ``model`` (only with ``--modes``): ``body="model"``, the URDF's own body, not fitted (what a
  ``track_clip`` without ``body=`` does: the reference before body fitting).

One table per (posture, mode): per body, the medians over seeds of the mean 3-D keypoint error (mm, over
every keypoint and frame), the mean 2-D error (px), the fraction of frames with head and both hands
within 20 px, the root (pelvis) position error (mm; standing clips) and, for ``fitted``, the mean absolute
error of the fitted segment lengths against the truth (%, from summary.json ``"body"``). Results JSON in
benchmarks/results/model_mismatch.json. ``--jobs 2`` renders and tracks two clips at once.
"""

from __future__ import annotations

import argparse
import inspect
import json
import math
import statistics
import sys
import tempfile
import warnings
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from benchmarks._common import run_jobs, run_record  # noqa: E402
from humim.body import BodyShape, apply_body, segment_lengths  # noqa: E402
from humim.export import write_json  # noqa: E402
from humim.io import load_clip  # noqa: E402
from humim.metrics import HEAD_HANDS, evaluate  # noqa: E402
from humim.synth import PRESETS, SynthSettings, make_clip  # noqa: E402
from humim.synth.clip import load_skeleton, resolve_urdf  # noqa: E402

#: The bodies compared (keys of humim.synth.people.PRESETS; their one-line descriptions say what differs).
BODIES: tuple[str, ...] = ("model", "short", "tall", "slim", "broad", "long_arms", "short_arms", "long_legs", "loose",
                           "ellipsoids")
#: posture -> (motion, seconds) of its clips
POSTURES: dict[str, tuple[str, float]] = {
    "seated": ("routine", 20.0),
    "standing": ("step+shoulder_abduction", 12.7),
}
MODES = ("exact", "fitted", "model")
DEFAULT_MODES = ("exact", "fitted")
#: head and hands within this reprojection error count as on target [px]
ON_TARGET_PX = 20.0
COLUMNS = ("error_mm", "error_px", "on_target", "root_mm", "segments_pct")


def clip_settings(posture: str, body: str, seed: int, *, seconds: float | None = None, width: int = 640,
                  height: int = 480, fps: float = 15.0) -> SynthSettings:
    """The synthetic clip of one (posture, body, seed)."""
    motion, length = POSTURES[posture]
    person = PRESETS[body]
    return SynthSettings(seconds=seconds or length, fps=fps, width=width, height=height, motion=motion, seed=seed,
                         body=None if body == "model" else person.body,
                         appearance=None if body == "model" else person.appearance)


def segment_errors_pct(fitted: BodyShape, truth: BodyShape, posture: str) -> dict[str, float]:
    """Per segment, 100 (fitted / true - 1) of the segment lengths [m] of the posture's model."""
    base = load_skeleton(resolve_urdf(None, POSTURES[posture][0]), "fixed")
    a, b = segment_lengths(apply_body(base, fitted)), segment_lengths(apply_body(base, truth))
    return {k: 100.0 * (a[k] / b[k] - 1.0) for k in b if k in a and b[k] > 0}


def run_metrics(result: Path, clip: Path, posture: str, mode: str) -> dict[str, Any]:
    """The row of one tracked clip (see the module docstring)."""
    m = evaluate(result, clip)
    names = list(m.keypoints)  # the columns of errors_2d_px
    cols = [names.index(k) for k in HEAD_HANDS if k in names]
    on = float(np.mean(np.all(np.nan_to_num(m.errors_2d_px[:, cols], nan=np.inf) < ON_TARGET_PX, axis=1))) \
        if len(cols) == len(HEAD_HANDS) else math.nan
    row: dict[str, Any] = {"error_mm": m.mean_3d_error_mm, "error_px": m.mean_2d_error_px, "on_target": on,
                           "root_mm": m.keypoints["pelvis"].mean_3d_mm if posture == "standing" and
                           "pelvis" in m.keypoints else math.nan, "segments_pct": math.nan, "segments": {}}
    summary = json.loads((result / "summary.json").read_text())
    note = summary.get("body")
    row["body_source"] = note.get("source", "") if isinstance(note, dict) else ""
    if mode == "fitted" and isinstance(note, dict) and note.get("fitted", True):
        fitted = BodyShape.from_json({k: note[k] for k in ("scale", "lengths", "girths") if k in note},
                                     f"{result / 'summary.json'} body")
        errs = segment_errors_pct(fitted, BodyShape.load(clip / "truth_body.json"), posture)
        row["segments"] = errs
        row["segments_pct"] = float(np.mean(np.abs(list(errs.values())))) if errs else math.nan
    row["seconds_per_frame"] = summary.get("seconds_per_frame", math.nan)
    return row


def _make(job: tuple[str, str, int, Path, dict]) -> dict:
    posture, body, seed, folder, kw = job
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        make_clip(folder, clip_settings(posture, body, seed, **kw), progress=False)
    return {"posture": posture, "body": body, "seed": seed, "clip": str(folder)}


def _track(job: tuple[str, str, int, str, Path, Path, int]) -> dict:
    from humim.pipeline import track_clip
    from humim.trackers import TrackerSettings

    posture, body, seed, mode, clip, out, particles = job
    truth = BodyShape.load(clip / "truth_body.json")
    given = {"exact": truth, "fitted": "fit", "model": "model"}[mode]
    kw = {"body": given} if supports_body() else {}  # without body=, track_clip uses the URDF's body ("model")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        # validate=False: load_clip checks init.json against a fixed-root skeleton, which lacks a free root's joints
        c = load_clip(clip, validate=False)
        track_clip(c, out, settings=TrackerSettings(n_particles=particles, seed=seed), progress=False, **kw)
    row = {"posture": posture, "body": body, "seed": seed, "mode": mode, **run_metrics(out, clip, posture, mode)}
    print(f"  {posture:8s} {body:11s} seed={seed} {mode:6s} {row['error_mm']:7.1f} mm {row['error_px']:6.1f} px "
          f"{100 * row['on_target']:5.1f} % on target", file=sys.stderr, flush=True)
    return row


def _median(values: list[float]) -> float:
    v = [x for x in values if isinstance(x, int | float) and math.isfinite(x)]
    return statistics.median(v) if v else math.nan


def tables(rows: list[dict]) -> dict[str, list[dict]]:
    """``"<posture>, <mode>"`` -> per body (in :data:`BODIES` order, then others) the medians over seeds."""
    out: dict[str, list[dict]] = {}
    order = {b: i for i, b in enumerate(BODIES)}
    for posture in POSTURES:
        for mode in MODES:
            sel = [r for r in rows if r["posture"] == posture and r["mode"] == mode]
            if not sel:
                continue
            bodies = sorted({r["body"] for r in sel}, key=lambda b: (order.get(b, len(order)), b))
            out[f"{posture}, {mode}"] = [
                {"body": b, "seeds": sum(r["body"] == b for r in sel),
                 **{c: _median([r[c] for r in sel if r["body"] == b]) for c in COLUMNS}} for b in bodies]
    return out


def _cell(v: float, fmt: str) -> str:
    return "-" if not math.isfinite(v) else format(v, fmt)


def format_tables(tabs: dict[str, list[dict]]) -> str:
    """Markdown tables of :func:`tables`."""
    lines: list[str] = []
    for name, rows in tabs.items():
        lines += [f"\n**{name}** (medians over seeds)\n",
                  "| body | 3-D error (mm) | 2-D error (px) | head+hands < 20 px | root error (mm) "
                  "| segments (abs %) |",
                  "| --- | ---: | ---: | ---: | ---: | ---: |"]
        for r in rows:
            lines.append(f"| {r['body']} | {_cell(r['error_mm'], '.1f')} | {_cell(r['error_px'], '.1f')} | "
                         f"{_cell(100 * r['on_target'], '.0f')} % | {_cell(r['root_mm'], '.1f')} | "
                         f"{_cell(r['segments_pct'], '.1f')} |")
    return "\n".join(lines)


def supports_body() -> bool:
    """True when :func:`humim.pipeline.track_clip` takes ``body=``."""
    from humim.pipeline import track_clip

    return "body" in inspect.signature(track_clip).parameters


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; returns an exit code."""
    p = argparse.ArgumentParser(prog="benchmarks/model_mismatch.py", description=__doc__.splitlines()[0])
    p.add_argument("--bodies", default=",".join(BODIES), help=f"comma-separated presets (default {','.join(BODIES)})")
    p.add_argument("--postures", default=",".join(POSTURES), help="seated,standing")
    p.add_argument("--modes", default=",".join(DEFAULT_MODES), help=f"some of {','.join(MODES)}")
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--particles", type=int, default=25)
    p.add_argument("--seconds", type=float, default=None, help="clip length [s] (default per posture)")
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--jobs", type=int, default=1, help="clips rendered / tracked at once")
    p.add_argument("--keep", type=Path, default=None, help="keep the clips and results in this folder")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "model_mismatch.json")
    a = p.parse_args(argv)
    bodies = [b for b in a.bodies.split(",") if b]
    unknown = [b for b in bodies if b not in PRESETS]
    postures = [q for q in a.postures.split(",") if q]
    if unknown or not bodies:
        raise SystemExit(f"--bodies: unknown {unknown}; presets: {', '.join(PRESETS)}")
    if [q for q in postures if q not in POSTURES] or not postures:
        raise SystemExit(f"--postures must be some of {', '.join(POSTURES)}, got {a.postures!r}")
    modes = [m for m in a.modes.split(",") if m]
    if [m for m in modes if m not in MODES] or not modes:
        raise SystemExit(f"--modes must be some of {', '.join(MODES)}, got {a.modes!r}")
    if a.jobs < 1 or a.seeds < 1:
        raise SystemExit("--jobs and --seeds must be >= 1")
    if not supports_body() and set(modes) != {"model"}:
        raise SystemExit("benchmarks/model_mismatch.py needs humim.pipeline.track_clip(..., body=BodyShape | 'model' | "
                         "None), which this build does not have yet (only --modes model runs without it)")
    kw = {"seconds": a.seconds, "width": a.width, "height": a.height}
    with tempfile.TemporaryDirectory(prefix="humim-mismatch-") as tmp:
        work = a.keep or Path(tmp)
        jobs = [(q, b, s, work / f"{q}-{b}-{s}", kw) for q in postures for b in bodies for s in range(a.seeds)]
        print(f"rendering {len(jobs)} clips", file=sys.stderr, flush=True)
        clips = run_jobs(_make, jobs, a.jobs)
        tjobs = [(c["posture"], c["body"], c["seed"], mode, Path(c["clip"]), Path(c["clip"] + f"-{mode}"),
                  a.particles) for c in clips for mode in modes]
        rows = run_jobs(_track, tjobs, a.jobs)
    tabs = tables(rows)
    print(f"\nEE-{a.particles}, {a.seeds} seed(s), {a.width}x{a.height}, clips of {a.seconds or 'default'} s")
    print(format_tables(tabs))
    a.out.parent.mkdir(parents=True, exist_ok=True)
    write_json(a.out, {"bodies": {b: PRESETS[b].description for b in bodies}, "postures": POSTURES,
                       "seconds": a.seconds, "size": [a.width, a.height], "particles": a.particles,
                       "seeds": a.seeds, "modes": modes, "body_api": supports_body(),
                       "tables": tabs, "runs": rows, "measured": run_record("model_mismatch", argv)})
    print(f"wrote {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
