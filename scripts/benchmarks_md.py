"""Write docs/benchmarks.md from benchmarks/results/*.json: every figure on the page comes from those files.

Run ``python scripts/benchmarks_md.py`` after a benchmark has written (or you have committed) a results file;
``--check`` exits 1 when docs/benchmarks.md is not what this script makes of the results files
(tests/test_benchmarks_md.py runs it). One section per results file, rendered by its benchmark's renderer
(:data:`SPECS`); a file no renderer knows, or one its renderer cannot read, gets a generic section and a
warning on stderr, never a crash. The page depends only on the results files, the benchmarks' docstrings and
the notes below: same files, same page (nothing here reads the clock, the machine or git).

Where a run was made is what its JSON says: benchmarks record ``"measured"`` (command, UTC date, commit,
CPUs, load; ``benchmarks/_common.run_record``). Results written before they did are described by
:data:`PROVENANCE`, notes written for the exact content of one file (its digest): the commit that added it,
the command that made it, and the later changes to the code it exercises that the history shows. A file
whose content changed since loses its note (with a warning): a re-run is described by its own record.
"""

from __future__ import annotations

import argparse
import ast
import fnmatch
import hashlib
import json
import math
import re
import statistics
import sys
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
BENCHMARKS = ROOT / "benchmarks"
PAGE = ROOT / "docs" / "benchmarks.md"
DASH = "—"


# ------------------------------------------------------------------------------------------------ formatting
def is_num(v: Any) -> bool:
    """True for a finite int or float (not a bool)."""
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def num(v: Any, digits: int = 1) -> str:
    """``v`` rounded to ``digits`` decimals, or a dash when it is missing or not a finite number."""
    return f"{v:.{digits}f}" if is_num(v) else DASH


def pct(v: Any, digits: int = 0) -> str:
    """A fraction as a percentage."""
    return f"{100 * v:.{digits}f} %" if is_num(v) else DASH


def ms(seconds: Any, digits: int = 1) -> str:
    """Seconds as milliseconds."""
    return num(1000 * seconds, digits) if is_num(seconds) else DASH


def times(v: Any, digits: int = 1) -> str:
    """A ratio, ``12.3×``."""
    return f"{v:.{digits}f}×" if is_num(v) else DASH


def pair(a: Any, b: Any, digits: int = 1) -> str:
    """``a / b`` (3-D mm / 2-D px cells)."""
    return f"{num(a, digits)} / {num(b, digits)}"


def value(v: Any) -> str:
    """Any JSON value in a table cell: numbers to 3 significant figures, lists joined, objects summarised."""
    if isinstance(v, bool) or v is None:
        return DASH if v is None else str(v).lower()
    if is_num(v):
        return str(v) if isinstance(v, int) else f"{v:.3g}"
    if isinstance(v, float):
        return DASH
    if isinstance(v, str):
        return v
    if isinstance(v, list):
        return ", ".join(value(x) for x in v) if all(not isinstance(x, dict | list) for x in v) \
            else f"list of {len(v)}"
    if isinstance(v, dict):
        return f"object ({', '.join(map(str, v))})" if v else "empty object"
    return str(v)


def cell(v: Any) -> str:
    return str(v).replace("|", "\\|").replace("\n", " ")


def table(header: Sequence[str], rows: Iterable[Sequence[Any]], align: str = "") -> list[str]:
    """A Markdown table; ``align`` has one letter per column, ``l`` or ``r`` (default: first column left,
    the others right)."""
    align = align or "l" + "r" * (len(header) - 1)
    out = ["| " + " | ".join(cell(h) for h in header) + " |",
           "| " + " | ".join("---" if a == "l" else "---:" for a in align) + " |"]
    out += ["| " + " | ".join(cell(c) for c in row) + " |" for row in rows]
    return out + [""]


def median(values: Iterable[Any]) -> float | None:
    v = [x for x in values if is_num(x)]
    return float(statistics.median(v)) if v else None


def fmean(values: Iterable[Any]) -> float | None:
    v = [x for x in values if is_num(x)]
    return float(statistics.fmean(v)) if v else None


def dicts(data: dict, key: str) -> list[dict]:
    """The objects of the list ``data[key]`` (anything else left out); KeyError when there is no such list."""
    v = data.get(key)
    if not isinstance(v, list):
        raise KeyError(f"no list {key!r}")
    return [x for x in v if isinstance(x, dict)]


def objects(data: dict, key: str) -> list[dict]:
    """:func:`dicts`, or [] when there is no such list (optional details, such as the runs behind a table)."""
    return dicts(data, key) if isinstance(data.get(key), list) else []


def first_seen(values: Iterable[Any]) -> list:
    """The distinct values in the order they first appear."""
    out: list = []
    for v in values:
        if v not in out:
            out.append(v)
    return out


def pivot(rows: list[dict], a: str, b: str) -> tuple[list, list, dict[tuple, dict]]:
    """The distinct values of fields ``a`` and ``b`` (in order), and each row by its (a, b)."""
    return (first_seen(t.get(a) for t in rows), first_seen(t.get(b) for t in rows),
            {(t.get(a), t.get(b)): t for t in rows})


def natural(text: str) -> list:
    """Sort key: numbers in names compared as numbers (reset5 before reset30)."""
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", text)]


def digest(data: Any) -> str:
    """The first 16 hex digits of the SHA-256 of the JSON's canonical form (key order and spacing ignored)."""
    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def slug(title: str) -> str:
    """The anchor GitHub makes of a heading."""
    return re.sub(r"[^\w\- ]", "", title.lower()).replace(" ", "-")


# ------------------------------------------------------------------------------------------------ provenance
@dataclass(frozen=True)
class Provenance:
    """What the project's history says about one results file written before benchmarks recorded their runs."""

    digest: str  #: :func:`digest` of the content this note was written for
    date: str  #: when the commit that added this content was made (UTC)
    commit: str  #: that commit, with anything else about where the content comes from
    command: str  #: the command that made it (as the commit's README gave it, matching the JSON's parameters)
    later: tuple[str, ...] = ()  #: later changes to the code the benchmark exercises, one line each
    notes: tuple[str, ...] = ()  #: anything else a reader of these figures must know


#: The initial-pose refinement's mask test, after the results that refined init.json or keyframes without it.
REFINEMENT_TEST = ("`8131a9e` (2026-12-14): the initial-pose refinement (of init.json, and of keyframes) is kept only "
                   "when it also explains the foreground mask at least 20 % better (1 - Dice); these runs predate "
                   "that test.",)
#: Changes of 2026-12-17 to what every synthetic tracking benchmark runs (track_clip with EE-25).
TRACKING_CHANGES_1217 = (
    "`5ca1286` (2026-12-17): the end-effector tracker solves its particles' IK in one batch "
    "(`IKSolver.solve_batch`, `TrackerSettings.batch_ik`, on by default).",
    "`b8989ea` (2026-12-17): the IK became one Levenberg-Marquardt loop with its restarts reseeded per solve.",
    "`53c3d8e`, `80ee0a7` (2026-12-17): `track_clip` gets 2-D keypoint detections (the clip's keypoints2d.npz, "
    "else humim's detector whenever `humim[detect]` is installed, as `make test` installs it) and scores them "
    "in the likelihood. These runs had no keypoint evidence.",
)

PROVENANCE: dict[str, Provenance] = {
    "tracking.json": Provenance(
        digest="eb6e53522764c9ee",
        date="2026-12-14", commit="`52ae258` (the runs; `a7107fe` added the verdict's speed-up ceilings from them)",
        command="humim bench tracking --seeds 2 --depth-weight 0.2", later=TRACKING_CHANGES_1217),
    "tracking_suite.json": Provenance(
        digest="ae82d74ae042123a", date="2026-12-14", commit="`52ae258`", command="humim bench tracking_suite --jobs 2",
        later=TRACKING_CHANGES_1217,
        notes=("Run with `--jobs 2`: two tracks at once, so the times per frame are those of a loaded machine.",)),
    "tracking_suite_reset10.json": Provenance(
        digest="62fd123ab443531f", date="2026-12-14", commit="`f598202`",
        command="humim bench tracking_suite --jobs 2 --reset-every 10 --variant default",
        later=(*REFINEMENT_TEST, *TRACKING_CHANGES_1217),
        notes=("Run with `--jobs 2`: two tracks at once, so the times per frame are those of a loaded machine.",)),
    "tracking_suite_reset30.json": Provenance(
        digest="04f8256b2b57685b", date="2026-12-14", commit="`f598202`",
        command="humim bench tracking_suite --jobs 2 --reset-every 30 --variant default",
        later=(*REFINEMENT_TEST, *TRACKING_CHANGES_1217),
        notes=("Run with `--jobs 2`: two tracks at once, so the times per frame are those of a loaded machine.",)),
    "init_robustness.json": Provenance(
        digest="322c9ceabf2195b7", date="2026-12-14", commit="`98dbf54`",
        command="humim bench init_robustness --jobs 2",
        later=(*REFINEMENT_TEST, *TRACKING_CHANGES_1217)),
    "no_background.json": Provenance(
        digest="d0dfd85f4bd7b512", date="2026-12-14", commit="`8131a9e`", command="humim bench no_background --jobs 2",
        later=(*TRACKING_CHANGES_1217,
               "`80ee0a7`, `79ee124` (2026-12-17): a clip without background.png tracked with humim[detect] "
               "installed takes the detector's person masks as its foreground and estimates no background: the "
               "*completed median* column measures a set-up that such a run no longer uses.")),
    "image_conditions.json": Provenance(
        digest="e816d7c40c76356f", date="2026-12-14", commit="`2a3afd9`",
        command="humim bench image_conditions --jobs 2", later=TRACKING_CHANGES_1217),
    "detect.json": Provenance(
        digest="3eba0a6bcf31fe2e", date="2026-12-17", commit="`7c4557e`", command="humim bench detect"),
}


# ------------------------------------------------------------------------------------------------ sections
@dataclass
class Rendered:
    """What a renderer makes of one results file."""

    title: str
    body: list[str]
    run: str = ""  #: the run's parameters as the JSON gives them, one sentence


@dataclass(frozen=True)
class Spec:
    """One benchmark's results files and how to show them."""

    pattern: str  #: results file names (fnmatch) this renders
    bench: str  #: benchmarks/<bench>.py, run by ``humim bench <bench>``
    about: str  #: what it measures, two or three sentences from its docstring
    render: Callable[[str, dict], Rendered]
    image: str = ""  #: a plot the benchmark writes into docs/ beside its results, shown when it is there
    command: str = ""  #: the command that writes these files with the default options (default: humim bench <bench>)


@dataclass
class Section:
    file: str
    bench: str | None
    title: str
    lines: list[str]
    measured: str
    status: str


@dataclass
class Context:
    """The page being made: where the files are and the warnings so far."""

    results: Path
    benchmarks: Path
    page_dir: Path
    warnings: list[str] = field(default_factory=list)

    def warn(self, message: str) -> None:
        self.warnings.append(message)


# ------------------------------------------------------------------------------------------------ renderers
SOLVERS = {
    "humim": "humim `solve_ik` (default)",
    "humim-posture": "humim `solve_ik` + posture goal",
    "humim-reused": "humim, one `IKSolver` held by the caller",
    "humim-batch": "humim `IKSolver.solve_batch` (chunk's mean)",
    "humim-gradient": "humim gradient projection (the paper's)",
    "mink": "mink (daqp, damping 1e-3)",
    "mink-undamped": "mink, damping 1e-12",
    "qp-daqp": "bare daqp QP loop",
    "scipy-trf": "scipy least_squares trf",
}


def render_ik(name: str, d: dict) -> Rendered:
    rows = dicts(d, "results")
    scenarios = first_seen(r.get("scenario") for r in rows)
    solvers = first_seen(r.get("solver") for r in rows)
    by = {(r.get("solver"), r.get("scenario")): r for r in rows}
    header = ["solver", "problems"]
    for s in scenarios:
        header += [f"{s}: success", f"{s}: median (ms)", f"{s}: p95 (ms)", f"{s}: iterations", f"{s}: time / mink"]
    header.append("largest limit violation (rad)")
    body = []
    for solver in solvers:
        rs = [by.get((solver, s), {}) for s in scenarios]
        row = [SOLVERS.get(solver, str(solver)), " / ".join(value(r.get("problems")) for r in rs)]
        for r in rs:
            row += [pct(r.get("success_rate"), 1), num(r.get("median_ms"), 3), num(r.get("p95_ms"), 3),
                    num(r.get("median_iterations"), 0), num(r.get("time_ratio_to_mink"), 2)]
        viol = [r.get("max_limit_violation") for r in rs if is_num(r.get("max_limit_violation"))]
        row.append(f"{max(viol):.1e}" if viol else DASH)
        body.append(row)
    urdf = Path(str(d.get("urdf", ""))).name or DASH
    locked = d.get("locked") or []
    tol = d.get("tol_m")
    run = (f"URDF `{urdf}` ({value(d.get('nq'))} joints{f', {len(locked)} locked' if locked else ''}), position "
           f"goals on {value(d.get('frames'))}; {value(d.get('problems'))} problems per scenario, seed "
           f"{value(d.get('seed'))}; success = every goal within {num(1000 * tol if is_num(tol) else None)} mm "
           f"and every joint within its limits (+{value(d.get('limit_slack_rad'))} rad); warm starts = truth + "
           f"N(0, {value(d.get('warm_noise_rad'))} rad).")
    return Rendered("Inverse kinematics", table(header, body, "l" + "r" * (len(header) - 1)), run)


def _tracker_label(t: dict) -> str:
    kind = str(t.get("tracker", DASH))
    m = re.fullmatch(r"oracle \((.*), (.*) px\)", kind)
    if m:
        kps = m.group(1).replace("left_hand+right_hand", "hands").replace("left_elbow+right_elbow", "elbows")
        label = "2-D oracle: true " + kps.replace("+", " + ")
        return label + (f", {m.group(2)} px noise" if m.group(2) not in ("0", "0.0") else "")
    dw = t.get("depth_weight", 1.0)
    return kind + (f", depth weight {dw:g}" if is_num(dw) and dw != 1.0 else "")


def render_tracking(name: str, d: dict) -> Rendered:
    rows = dicts(d, "table")
    rows = sorted(rows, key=lambda t: not t.get("part_of_clip"))  # stable: the first part, then the whole clip
    whole = max((t.get("frames") for t in rows if is_num(t.get("frames"))), default=None)
    body = []
    for t in rows:
        frames = t.get("frames")
        where = f"first {value(frames)}" if t.get("part_of_clip") else f"all {value(frames)}"
        body.append([_tracker_label(t), value(t.get("particles")) if t.get("particles") else DASH, where,
                     num(t.get("error_mm")), num(t.get("error_px")), pct(t.get("tracked_fraction")),
                     ms(t.get("seconds_per_frame")), value(t.get("seeds"))])
    out = table(["tracker", "particles", "frames", "3-D error, head + hands + elbows (mm)", "2-D error (px)",
                 "frames tracked", "time per frame (ms)", "seeds"], body, "llrrrrrr")
    out += ["\"Frames tracked\": head and both hands within 100 mm. The 2-D oracles are not trackers: they read the "
            "truth and solve IK with the named keypoints on the camera rays through their true image positions, "
            "depth left to the trackers' minimal-change prior; their time is that IK alone.", ""]
    out += _tracking_stages(d, rows)
    out += _tracking_verdict(d, rows)
    part = min((t.get("frames") for t in rows if t.get("part_of_clip") and is_num(t.get("frames"))), default=None)
    return Rendered("Tracking: end-effector against full-pose", out,
                    f"One synthetic clip ({value(whole)} frames); every configuration on its first {value(part)} "
                    "frames, the cheaper ones on the whole clip too; medians over seeds (one run for the noiseless "
                    "oracles, which are deterministic).")


def _tracking_stages(d: dict, table_rows: list[dict]) -> list[str]:
    runs = [r for r in objects(d, "runs") if isinstance(r.get("stages"), dict)
            and r.get("stages") and r.get("part")]
    if not runs:
        return []
    fp_max = max((r.get("particles") for r in runs if r.get("tracker") == "full-pose"), default=None)
    groups = [("end-effector", 25), ("full-pose", fp_max)]
    stages = sorted(first_seen(k for r in runs for k in r["stages"]), key=lambda k: k == "total")  # total last
    body = []
    for kind, n in groups:
        rs = [r for r in runs if r.get("tracker") == kind and r.get("particles") == n and r.get("depth_weight", 1) == 1]
        if rs:
            body.append([f"{kind} {n}", *(ms(median(r["stages"].get(s) for r in rs), 2) for s in stages)])
    if not body:
        return []
    return ["Where the time goes on the first part (ms per frame, medians over seeds; `total` is the whole "
            "pipeline's time per frame, decoding included):", "",
            *table(["tracker", *stages], body)]


def _tracking_verdict(d: dict, rows: list[dict]) -> list[str]:
    v = d.get("verdict")
    if not isinstance(v, dict) or not v:
        return []
    fp_max = max((t.get("particles") for t in rows if t.get("tracker") == "full-pose"), default=None)
    rounds = v.get("ee25_rounds_per_frame")
    labels = {
        "speedup_ee25_over_fp_max": (f"FP-{value(fp_max)} time per frame over EE-25's (first part)", times),
        "ceiling_speedup_ee25_without_ik_and_decode": (
            "ceiling of that ratio if EE-25's IK and video decoding cost nothing (from this run's stage times)", times),
        "ceiling_speedup_ee25_one_round_without_ik_and_decode": (
            f"the same ceiling with one weighing round per frame instead of {value(rounds)}", times),
        "first_part_cheapest_fp_as_accurate_as_ee25": ("fewest FP particles as accurate as EE-25, first part", value),
        "first_part_speedup_at_matched_accuracy": ("EE-25's speed-up at matched accuracy, first part", times),
        "first_part_speedup_at_matched_accuracy_at_least": (
            "EE-25's speed-up at matched accuracy, first part (at least)", times),
        "whole_clip_cheapest_fp_as_accurate_as_ee25": ("fewest FP particles as accurate as EE-25, whole clip", value),
        "whole_clip_speedup_at_matched_accuracy": ("EE-25's speed-up at matched accuracy, whole clip", times),
        "whole_clip_speedup_at_matched_accuracy_at_least": (
            "EE-25's speed-up at matched accuracy, whole clip (at least)", times),
        "ee25_frames_per_second": ("EE-25 frames per second, whole clip, whole pipeline", lambda x: num(x, 1)),
    }
    skip = re.compile(r"^(ee25_rounds_per_frame|ee25_error_mm_first_part|fp\d+_error_mm_first_part|oracle .*)$")
    body = []
    for k, x in v.items():
        if k in labels:
            label, fmt = labels[k]
            body.append([label, fmt(x)])
        elif not skip.match(k):
            body.append([f"`{k}`", value(x)])
    return ["What the run concludes (its `verdict`):", "", *table(["quantity", "value"], body)] if body else []


def render_tracking_ik(name: str, d: dict) -> Rendered:
    t = d.get("table")
    if not isinstance(t, dict):
        raise KeyError("no object 'table'")
    cols = [("wall_ms_per_frame", "wall time (ms/frame)"), ("frames_per_second", "frames/s"),
            ("cpu_ms_per_frame", "CPU time (ms/frame)"), ("predict_ms", "predict, the IK (ms)"),
            ("likelihood_ms", "likelihood (ms)"), ("prepare_ms", "prepare (ms)"),
            ("error_mm", "3-D error (mm)"), ("error_px", "2-D error (px)")]
    body = [[mode, *(num(r.get(k)) for k, _ in cols)] for mode, r in t.items() if isinstance(r, dict)]
    out = table(["IK", *(h for _, h in cols)], body)
    verdict = d.get("verdict") if isinstance(d.get("verdict"), dict) else {}
    names = {"speedup_wall_ms_per_frame": "wall time per frame", "speedup_cpu_ms_per_frame": "CPU time per frame",
             "speedup_predict_ms": "predict stage (the IK)"}
    if verdict:
        out += ["Per-particle over batched, medians of the per-seed ratios:", "",
                *table(["time", "ratio"], [[names.get(k, f"`{k}`"), times(x, 2)] for k, x in verdict.items()])]
    runs = objects(d, "runs")
    seeds = len(first_seen(r.get("seed") for r in runs))
    return Rendered("Batched IK in the tracker", out,
                    f"EE-25 on a {value(d.get('seconds'))} s synthetic clip of seed {value(d.get('clip_seed'))}, "
                    f"{seeds} tracker seeds, the two IK modes alternating; medians.")


def render_tracking_suite(name: str, d: dict) -> Rendered:
    rows = dicts(d, "table")
    variants, clips, by = pivot(rows, "variant", "clip")
    runs = objects(d, "runs")
    overrides = {}
    for r in runs:
        overrides.setdefault(r.get("variant"), r.get("overrides"))
    summary = d.get("summary") if isinstance(d.get("summary"), dict) else {}
    out: list[str] = []
    means = []
    for v in variants:
        s = summary.get(v) if isinstance(summary.get(v), dict) else {}
        ts = [t for t in rows if t.get("variant") == v]
        got = {k: s.get(k) if is_num(s.get(k)) else fmean(t.get(k) for t in ts)
               for k in ("error_mm", "error_px", "seconds_per_frame")}
        o = overrides.get(v)
        settings = ", ".join(f"`{k}={x:g}`" if is_num(x) else f"`{k}={x}`" for k, x in o.items()) \
            if isinstance(o, dict) else DASH
        means.append([str(v), settings or "the defaults", num(got["error_mm"]), num(got["error_px"]),
                      ms(got["seconds_per_frame"]), str(len(ts))])
    seeds = first_seen(t.get("seeds") for t in rows)
    if len(variants) > 1:
        out += ["Means over the clips of the per-clip medians:", "",
                *table(["variant", "TrackerSettings", "3-D error (mm)", "2-D error (px)", "time per frame (ms)",
                        "clips"], means, "llrrrr"),
                "Per clip (medians over seeds), 3-D error (mm) / 2-D error (px):", "",
                *table(["clip", *map(str, variants)],
                       [[str(c), *(pair(by.get((v, c), {}).get("error_mm"), by.get((v, c), {}).get("error_px"))
                                   for v in variants)] for c in clips])]
    else:
        v = variants[0] if variants else None
        body = [[str(c), num(by[(v, c)].get("error_mm")), num(by[(v, c)].get("error_px")),
                 ms(by[(v, c)].get("seconds_per_frame")), value(by[(v, c)].get("seeds"))] for c in clips]
        if means:
            body.append(["**mean over the clips**", *(f"**{x}**" for x in means[0][2:5]), ""])
        out += [f"Variant {v!s} ({means[0][1] if means else DASH}), medians over seeds:", "",
                *table(["clip", "3-D error, head + hands + elbows (mm)", "2-D error (px)", "time per frame (ms)",
                        "seeds"], body)]
    reset = d.get("reset_every")
    if is_num(reset) and reset:
        title = f"Tracking suite, restarted at the true pose every {reset:g} frames"
        run = (f"EE-25 on {len(clips)} synthetic clips, restarted at the true pose (zero velocity) every "
               f"{reset:g} frames; the errors are over the other frames only; "
               f"medians over {value(seeds[0] if len(seeds) == 1 else seeds)} seeds.")
    else:
        title = "Tracking suite: end-effector settings over five clips"
        run = (f"EE-25 on {len(clips)} synthetic clips, {len(variants)} variants; medians over "
               f"{value(seeds[0] if len(seeds) == 1 else seeds)} seeds.")
    return Rendered(title, out, run)


def render_init_robustness(name: str, d: dict) -> Rendered:
    rows = dicts(d, "table")
    runs = objects(d, "runs")
    body = []
    for t in rows:
        key = (t.get("clip"), t.get("noise"))
        rs = [r for r in runs if r.get("refined") and (r.get("clip"), r.get("noise")) == key]
        applied = f"{sum(bool(r.get('applied')) for r in rs)}/{len(rs)}" if rs else DASH
        body.append([str(t.get("clip")), num(t.get("noise"), 2), num(t.get("given_mm")), num(t.get("given_px")),
                     num(t.get("refined_mm")), num(t.get("refined_px")), applied])
    for noise in first_seen(t.get("noise") for t in rows):
        ts = [t for t in rows if t.get("noise") == noise]
        body.append(["**mean over the clips**", f"**{num(noise, 2)}**",
                     *(f"**{num(fmean(t.get(k) for t in ts))}**"
                       for k in ("given_mm", "given_px", "refined_mm", "refined_px")), ""])
    draws = len(first_seen(r.get("draw") for r in runs))
    seeds = len(first_seen(r.get("seed") for r in runs))
    return Rendered(
        "An inexact init.json",
        table(["clip", "init.json noise (rad per joint)", "as given: 3-D (mm)", "as given: 2-D (px)",
               "refined: 3-D (mm)", "refined: 2-D (px)", "refinement applied (runs)"], body),
        f"EE-25 on the first {value(d.get('frames'))} frames of each clip; medians over {draws} noise draws × "
        f"{seeds} tracker seeds; 3-D error over head, hands and elbows.")


def render_no_background(name: str, d: dict) -> Rendered:
    rows = dicts(d, "table")
    clips, modes, by = pivot(rows, "clip", "mode")
    body = [[str(c), *(pair(by.get((c, m), {}).get("error_mm"), by.get((c, m), {}).get("error_px")) for m in modes)]
            for c in clips]
    body.append(["**mean over the clips**",
                 *(f"**{pair(fmean(t.get('error_mm') for t in rows if t.get('mode') == m), fmean(t.get('error_px') for t in rows if t.get('mode') == m))}**"  # noqa: E501
                   for m in modes)])
    runs = objects(d, "runs")
    seeds = len(first_seen(r.get("seed") for r in runs))
    return Rendered("No background.png",
                    ["3-D error, head + hands + elbows (mm) / 2-D error (px):", "",
                     *table(["clip", *map(str, modes)], body)],
                    f"EE-25 on the first {value(d.get('frames'))} frames of each clip; medians over {seeds} seeds.")


def render_image_conditions(name: str, d: dict) -> Rendered:
    rows = dicts(d, "table")
    modes = first_seen(k for t in rows for k, x in t.items() if isinstance(x, list) and len(x) == 2)
    runs = objects(d, "runs")
    noisy = next((m for m in modes if "refined" in m), None)
    body = []
    for t in rows:
        n = sum(1 for r in runs if r.get("condition") == t.get("condition") and r.get("mode") == noisy)
        refined = t.get("noisy_refined")
        body.append([str(t.get("condition")), num(t.get("mismatch"), 2),
                     *(pair(*(t.get(m) or [None, None])) for m in modes),
                     f"{value(refined)}/{n}" if n and is_num(refined) else value(refined)])
    return Rendered(
        "Image conditions",
        ["3-D error over all keypoints (mm) / 2-D error (px); \"frame 0: 1 − Dice\" is the silhouette mismatch of "
         "frame 0's foreground mask at the exact pose (the tracker warns above 0.3):", "",
         *table(["condition", "frame 0: 1 − Dice", *map(str, modes), "refinement applied (noisy runs)"], body)],
        f"EE-25 on perturbed lossless copies of one {value(d.get('seconds'))} s synthetic clip; medians over "
        f"{value(d.get('seeds'))} seeds; the noisy init.json has {value(d.get('init_noise'))} rad of noise on every "
        "joint.")


def render_model_mismatch(name: str, d: dict) -> Rendered:
    tabs = d.get("tables")
    if not isinstance(tabs, dict):
        raise KeyError("no object 'tables'")
    out: list[str] = []
    bodies = d.get("bodies")
    if isinstance(bodies, dict) and bodies:
        out += table(["body", "what differs from the model"], [[k, value(x)] for k, x in bodies.items()], "ll")
    for tname, rows in tabs.items():
        if not isinstance(rows, list):
            continue
        out += [f"**{tname}** (medians over seeds):", "",
                *table(["body", "3-D error (mm)", "2-D error (px)", "head + hands within 20 px", "root error (mm)",
                        "segment lengths, mean abs. error", "seeds"],
                       [[str(r.get("body")), num(r.get("error_mm")), num(r.get("error_px")), pct(r.get("on_target")),
                         num(r.get("root_mm")), (num(r.get("segments_pct")) + " %") if is_num(r.get("segments_pct"))
                         else DASH, value(r.get("seeds"))] for r in rows if isinstance(r, dict)])]
    size = d.get("size")
    size_text = f"{size[0]}×{size[1]}" if isinstance(size, list) and len(size) == 2 else DASH
    secs = d.get("seconds")
    return Rendered("People who are not the model", out,
                    f"EE-{value(d.get('particles'))}, {value(d.get('seeds'))} seed(s) per body and posture, "
                    f"{size_text} clips of {value(secs) + ' s' if is_num(secs) else 'the default length'}; "
                    f"modes {value(d.get('modes'))}; 3-D error over every keypoint.")


def render_detect(name: str, d: dict) -> Rendered:
    rows = dicts(d, "rows")
    body = [[str(r.get("source")), value(r.get("size")), value(r.get("frames")), num(r.get("ms_per_frame")),
             num(r.get("cpu_ms_per_frame")), num(r.get("ms_per_frame_with_mask")), num(r.get("reference_ms"), 2),
             times(r.get("ratio_to_reference")), times(r.get("mask_ratio"), 2)] for r in rows]
    out = table(["source", "size", "frames", "detector (ms/frame)", "detector CPU (ms/frame)",
                 "with person mask (ms/frame)", "reference (ms/frame)", "detector / reference", "mask / plain"], body,
                "llrrrrrrr")
    out += ["The reference is OpenCV's BGR→RGB conversion and a resize to 256×256 of the same frames, timed "
            "interleaved with the detector (the least any detector does per frame): compare ratios across "
            "machines, not milliseconds.", ""]
    gil = d.get("gil") if isinstance(d.get("gil"), dict) else {}
    gil_labels = {
        "detector_ms_alone": ("detector alone (ms/frame)", num),
        "detector_ms_beside_busy_thread": ("detector beside a GIL-bound numpy thread (ms/frame)", num),
        "busy_thread_progress_during_detection_vs_sleep": (
            "that thread's progress during a detection, relative to while the caller sleeps", lambda x: num(x, 2)),
        "control_progress_during_gil_holding_call_vs_sleep": (
            "the same during a call that holds the GIL (`sorted()`, the control)", lambda x: num(x, 2)),
    }
    if gil:
        out += ["Does the detector release the GIL (1080×1920 frames)?", "",
                *table(["measure", "value"], [[gil_labels[k][0], gil_labels[k][1](x)] if k in gil_labels
                                              else [f"`{k}`", value(x)] for k, x in gil.items()])]
    ahead = d.get("ahead") if isinstance(d.get("ahead"), dict) else {}
    if ahead:
        out += [f"A consumer doing {value(ahead.get('work_ms'))} ms of GIL-bound work per frame, the detector inline "
                "or on its own thread (`humim.detect.iter_detections(ahead=4)`):", "",
                *table(["detector", "ms per frame"],
                       [["inline (`ahead=0`)", num(ahead.get("ms_per_frame_ahead_0"))],
                        ["ahead (`ahead=4`)", num(ahead.get("ms_per_frame_ahead_4"))],
                        ["speed-up", times(ahead.get("speedup"), 2)]])]
    return Rendered("2-D detector speed", out,
                    f"Detector {value(d.get('detector'))}; {value(d.get('cpus'))} CPUs, load average "
                    f"{value(d.get('load_average_1min'))} (1 min) when it was written.")


def render_live(name: str, d: dict) -> Rendered:
    """benchmarks/live.py: throughput frame by frame (and humim track's), drops and latency played as a camera."""
    out: list[str] = []
    thr = d.get("throughput") if isinstance(d.get("throughput"), dict) else {}
    live_thr = thr.get("live") if isinstance(thr.get("live"), dict) else {}
    track = thr.get("track") if isinstance(thr.get("track"), dict) else {}
    if live_thr:
        rows = []
        for label, r in live_thr.items():
            cpu = r.get("cpu_ms_per_frame") if isinstance(r.get("cpu_ms_per_frame"), dict) else {}
            st = r.get("stages_ms") if isinstance(r.get("stages_ms"), dict) else {}
            other = cpu["process"] - cpu["session_thread"] if is_num(cpu.get("process")) and \
                is_num(cpu.get("session_thread")) else None
            ref = track.get(label) if isinstance(track.get(label), dict) else {}
            rows.append([label, num(r.get("fps"), 2), num(ref.get("fps"), 2), num(cpu.get("session_thread")),
                         num(other), num(st.get("predict")), num(st.get("likelihood")), num(st.get("prepare")),
                         num(st.get("detect")), num(r.get("err_2d_px")), num(r.get("err_3d_mm"), 0)])
        out += ["Frame by frame (a file without `--realtime`: nothing dropped), no page, the 10 s clip:", "",
                *table(["inputs", "live frames/s", "humim track frames/s", "CPU, session thread (ms/frame)",
                        "CPU, other threads (ms/frame)", "predict (ms)", "likelihood (ms)", "prepare (ms)",
                        "detect (ms, own thread)", "2-D error (px)", "3-D error (mm)"], rows, "lrrrrrrrrrr"),
                "humim track's frames/s leaves out its detection pass (made before it tracks). The CPU times are "
                "nearly independent of the machine's load; the wall-clock ones are not.", ""]
    live = d.get("live") if isinstance(d.get("live"), dict) else {}
    if live:
        rows = []
        for label, r in live.items():
            rows.append([label, pct(r["dropped_percent"] / 100) if is_num(r.get("dropped_percent")) else DASH,
                         num(r.get("tracked_fps")), pair(r.get("latency_ms_median"), r.get("latency_ms_p90"), 0),
                         num(r.get("capture_to_pose_shown_ms_median", r.get("capture_to_pose_ms_median")), 0),
                         num(r.get("pose_to_screen_ms_median"), 0), num(r.get("shown_per_s")),
                         num(r.get("browser_cores"), 2), num(r.get("cores_busy"), 2)])
        out += ["Played as a camera delivers it (`--realtime`), 30 s clips at 15 and 30 frames/s:", "",
                *table(["clip, page", "dropped", "frames/s tracked", "capture → screen, median / p90 (ms)",
                        "capture → pose (ms)", "pose → screen (ms)", "updates shown/s", "browser (cores)",
                        "humim (cores)"], rows, "lrrrrrrrr"),
                "Targets (issue #19): at most 5 % dropped at 15 frames/s input, capture → screen median at most "
                "150 ms.", ""]
    load = (d.get("load_before") or [None])[0], (d.get("load_after") or [None])[0]
    return Rendered("Live mode (`humim live`)", out,
                    f"EE tracker with {value(d.get('particles'))} particles, 640×480, set-up "
                    f"{value(d.get('config'))}; load average {num(load[0])} before, {num(load[1])} after (1 min).")


def render_views(name: str, d: dict) -> Rendered:
    """benchmarks/views.py: 1, 2, 3 views and 1 view + depth on the same clips; real footage with both views."""
    out: list[str] = []
    tab = d.get("table")
    if isinstance(tab, list) and tab:
        met = {True: "met", False: "NOT met"}
        out += table(["configuration", "clips", "3-D head/hands/elbows (mm)", "3-D all (mm)", "2-D front (px)",
                      "shoulder flexion (°)", "shoulder abduction (°)", "elbow flexion (°)", "repetitions exact",
                      "frames/s", "likelihood (ms/view)", "targets"],
                     [[str(r.get("config")), value(r.get("clips")), num(r.get("error_mm")), num(r.get("error_all_mm")),
                       num(r.get("error_px")), num(r.get("shoulder_flexion_deg")),
                       num(r.get("shoulder_abduction_deg")), num(r.get("elbow_flexion_deg")),
                       value(r.get("reps_exact")), num(r.get("frames_per_second")),
                       num(r.get("likelihood_ms_per_view")), met.get(r.get("targets_met"), "")]
                      for r in tab if isinstance(r, dict)], "lrrrrrrrrrrl")
        out += ["Medians over the clips (angles: mean absolute error of the low-passed clinical angles, both sides). "
                "Targets (issue #16): 2 views ≤ 30 mm and each angle ≤ 5° with the repetitions exact; 1 view + depth "
                "≤ 40 mm and ≤ 7°; frames/s ≥ 10 with 2 views at 640×480.", ""]
    runs = d.get("runs")
    if isinstance(runs, list) and runs:
        out += ["Per clip:", "",
                *table(["motion", "body", "configuration", "3-D (mm)", "2-D (px)", "flexion (°)", "abduction (°)",
                        "elbow (°)", "repetitions exact", "frames/s"],
                       [[str(r.get("motion")), str(r.get("body")), str(r.get("config")), num(r.get("error_mm")),
                         num(r.get("error_px")), num(r.get("shoulder_flexion_deg")),
                         num(r.get("shoulder_abduction_deg")), num(r.get("elbow_flexion_deg")),
                         value(r.get("reps_exact")), num(r.get("frames_per_second"))]
                        for r in runs if isinstance(r, dict)], "llllrrrrrr")]
    cost = d.get("likelihood_cost") if isinstance(d.get("likelihood_cost"), dict) else {}
    if isinstance(cost.get("ms"), dict) and isinstance(cost.get("ratio_to_1_view"), dict):
        out += [f"The likelihood of {value(cost.get('particles'))} configurations (median of "
                f"{value(cost.get('repeats'))} interleaved runs):", "",
                *table(["configuration", "ms", "against 1 view"],
                       [[k, num(v), times(cost["ratio_to_1_view"].get(k), 2)] for k, v in cost["ms"].items()])]
    real = d.get("real") if isinstance(d.get("real"), dict) else {}
    med = real.get("median_over_seeds") if isinstance(real.get("median_over_seeds"), dict) else {}
    if med:
        views = [str(v) for v in real.get("views") or []]
        out += [f"Real footage `{value(real.get('data'))}`, both views ({', '.join(views)}) tracked together, "
                f"{value(real.get('frames'))} frames, medians over {value(real.get('seeds'))} seeds; 3-D against the "
                "triangulation of both views' detections (independent of humim's silhouettes, not of the detector; "
                "both views are tracked, so neither is a check view):", "",
                *table(["3-D median (mm)", "3-D mean (mm)", *[f"{v} reprojection median (px)" for v in views],
                        "frames/s", f"target ≤ {value(real.get('target_mm'))} mm"],
                       [[num(med.get("mm_3d_median")), num(med.get("mm_3d_mean")),
                         *[num(med.get(f"px_{v}_median")) for v in views], num(med.get("frames_per_second")),
                         {True: "met", False: "NOT met"}.get(real.get("target_met"), DASH)]])]
    size = d.get("size")
    size_text = f"{size[0]}×{size[1]}" if isinstance(size, list) and len(size) == 2 else DASH
    return Rendered("More than one camera, and depth", out,
                    f"EE-{value(d.get('particles'))}, {size_text} per view, detections: {value(d.get('detections'))}; "
                    f"motions {value(d.get('motions'))}, bodies {value(d.get('bodies'))}; overrides "
                    f"{value(d.get('overrides')) if d.get('overrides') else 'none'}.")


REAL_CONFIGS = {
    "default": "humim, default set-up",
    "model_body": "humim, the URDF's own body (not fitted)",
    "no_keypoint_term": "humim, no 2-D keypoint term",
    "no_directions": "humim, no 3-D arm directions",
    "directions": "humim, with the detector's 3-D arm directions (off by default)",
    "no_keypoint_jumps": "humim, no jumps to detected rays",
}


def render_real(name: str, d: dict) -> Rendered:
    views = d.get("views")
    if not (isinstance(views, list) and len(views) == 2):
        raise KeyError("no two 'views'")
    a, b = map(str, views)
    other = {a: b, b: a}
    out: list[str] = []
    swaps = d.get("swaps") if isinstance(d.get("swaps"), dict) else {}
    if swaps:
        arms = first_seen(k for row in swaps.values() if isinstance(row, dict) for k in row if k != "frames")
        body = []
        for v, row in swaps.items():
            if not isinstance(row, dict):
                continue
            fr = row.get("frames") if isinstance(row.get("frames"), list) else []
            body.append([str(v), str(len(fr)), *(
                f"{num(row[k].get('raw_px'))} → {num(row[k].get('repaired_px'))}" if isinstance(row.get(k), dict)
                else DASH for k in arms)])
        out += ["**Left/right swaps repaired** (`humim.detect.repair_swaps`): frames repaired per view, and there the "
                "distance of each keypoint to the other view's epipolar lines (px, median), as detected → repaired:",
                "", *table(["view", "frames repaired", *(k.replace("_", " ") for k in arms)], body)]
    # the peers: MediaPipe's own monocular 3-D and humim's runs, each scored in the view it was not given
    peers = []
    for key, rows in d.items():
        if not isinstance(rows, dict) or not isinstance(rows.get("overall"), dict):
            continue
        if key.startswith("mediapipe_world_"):
            view, label = key[len("mediapipe_world_"):], "MediaPipe's world landmarks, placed by their 2-D fit"
        elif key.startswith("humim_"):
            rest = key[len("humim_"):]
            view = next((v for v in (a, b) if rest == v or rest.endswith("_" + v)), "")
            config = rest[: -len(view) - 1] if rest != view and view else ""
            label = REAL_CONFIGS.get(config, f"humim, {config}" if config else "humim result (`--result`)")
        else:
            continue
        peers.append((view, label, key, rows))
    if peers:
        body = []
        for view, label, _key, rows in sorted(peers, key=lambda p: (p[0], p[2].startswith("humim"))):
            o = rows["overall"]
            px, mm = (o.get(k) if isinstance(o.get(k), dict) else {} for k in ("px_other_view", "mm_3d"))
            seeds = o.get("seeds") if isinstance(o.get("seeds"), list) else []
            fps = o.get("frames_per_second") if isinstance(o.get("frames_per_second"), list) else []
            body.append([f"{view} → {other.get(view, '?')}", label, num(px.get("median")),
                         f"{num(px.get('first20'))} → {num(px.get('last20'))}", num(mm.get("median")),
                         f"{num(mm.get('first20'))} → {num(mm.get('last20'))}",
                         ", ".join(num(s.get("px_other_view")) for s in seeds if isinstance(s, dict)) or DASH,
                         ", ".join(num(f) for f in fps) or DASH])
        out += ["**3-D estimates from one view, checked in the other** (tracked view → checked view): distance of "
                "their projection to the detector in the other view (px) and to the two-view triangulation (mm), "
                "medians over keypoints and frames (and over seeds for humim), first 20 → last 20 frames beside:", "",
                *table(["views", "estimate", "other view (px)", "first 20 → last 20 (px)", "3-D (mm)",
                        "first 20 → last 20 (mm)", "per seed (px)", "frames/s"], body, "llrrrrrr")]
    det = d.get("detector") if isinstance(d.get("detector"), dict) else {}
    if det:
        body = [[kp.replace("_", " "), *(num((row.get(f"px_{v}") or {}).get("median")) for v in (a, b))]
                for kp, row in det.items() if isinstance(row, dict)]
        out += ["**The detector against the triangulation of both views' detections** (reprojection error, px, "
                "median over the frames):", "", *table(["keypoint", f"{a} (px)", f"{b} (px)"], body)]
    per = [(f"mediapipe_world_{a}", f"MediaPipe {a} → {b}"), (f"humim_default_{a}", f"humim {a} → {b}"),
           (f"mediapipe_world_{b}", f"MediaPipe {b} → {a}"), (f"humim_default_{b}", f"humim {b} → {a}")]
    per = [(k, h) for k, h in per if isinstance(d.get(k), dict)]
    if per:
        kps = first_seen(kp for k, _ in per for kp in d[k] if kp != "overall")
        body = []
        for kp in kps:
            cells = []
            for k, _ in per:
                row = d[k].get(kp) if isinstance(d[k].get(kp), dict) else {}
                px, mm = ((row.get(k) or {}).get("median") for k in ("px_other_view", "mm_3d"))
                cells.append(pair(px, mm))
            body.append([kp.replace("_", " "), *cells])
        out += ["**Per keypoint**, MediaPipe's world landmarks and humim's default set-up, other view (px) / 3-D (mm), "
                "medians:", "", *table(["keypoint", *(h for _, h in per)], body)]
    cached = d.get("detect_ms_per_frame")
    det_time = "detections read from the cache" if not cached else \
        "detector " + ", ".join(f"{k} {num(x)} ms/frame" for k, x in cached.items()) if isinstance(cached, dict) else ""
    return Rendered("Real footage: two calibrated views", out,
                    f"Data `{value(d.get('data'))}`, views {a} and {b}, {value(d.get('frames'))} frames; "
                    f"{det_time}.")


# ------------------------------------------------------------------------------------------------ the specs
SPECS: tuple[Spec, ...] = (
    Spec("ik.json", "ik",
         "humim's public `solve_ik` against mink, a bare daqp QP loop and scipy on identical problems: targets are "
         "the forward kinematics of random in-limit poses, one position goal per end-effector, solved from the rest "
         "pose (cold) and from the truth plus noise (warm). Every solver's time includes building its goals; the "
         "ratios are to mink's median in the same run.", render_ik),
    Spec("tracking.json", "tracking",
         "The paper's experiment: the end-effector (EE) and the full-pose (FP) particle filters at several particle "
         "counts on one synthetic clip, scored against its ground truth, with the whole pipeline's time per frame, "
         "and 2-D oracles (IK on the true image positions of head and hands) as references.", render_tracking,
         image="tracking.png"),
    Spec("tracking_ik.json", "tracking",
         "The end-effector tracker's IK (`humim bench tracking --ik-compare`): EE-25 with one IK solve per particle "
         "against the batched solves (`IKSolver.solve_batch`), alternating on one clip, with wall and CPU time per "
         "frame and the errors.", render_tracking_ik, command="humim bench tracking --ik-compare"),
    Spec("tracking_suite.json", "tracking_suite",
         "End-effector tracker settings compared over five synthetic clips (the tracking benchmark's routine, "
         "shoulder flexion, reaching across, random motion, and a second routine; 640×480, 15 fps): per clip and "
         "variant the medians over seeds of the 3-D error over head, hands and elbows, the 2-D error and the time "
         "per frame.", render_tracking_suite),
    Spec("tracking_suite_reset*.json", "tracking_suite",
         "How well the tracker follows from a correct pose, as opposed to how well it recovers once wrong: the "
         "tracking suite restarted at the true pose every N frames (`--reset-every N`, through `track_clip`'s "
         "keyframes), scored on the other frames only.", render_tracking_suite),
    Spec("init_robustness.json", "init_robustness",
         "A real init.json is never exact: every joint of each clip's init.json perturbed by Gaussian noise, tracked "
         "from exactly that pose and after the default refinement of the first frame's pose on its silhouette "
         "(`InitRefinement`). Six clips: four of the tracking suite, the 35-joint full-body test URDF with barrel "
         "distortion, and shoulder abduction seen from 20° to the side.", render_init_robustness),
    Spec("no_background.json", "no_background",
         "Clips without background.png: the background is then the video's per-pixel median, which still shows "
         "whatever part of the person never moved. Four clips of the tracking suite tracked with their "
         "background.png, with the plain median as background.png, and without it (`track_clip` completes the "
         "median by inpainting inside the first pose's silhouette).", render_no_background),
    Spec("image_conditions.json", "image_conditions",
         "Perturbed copies of one clip as a webcam or a room would make them (exposure and colour differences, "
         "flicker, compression, noise, blur, shake, things in the scene, shadows, a moved camera, a dim room, "
         "clothes of the wall's colour), tracked from the exact init.json and from a noisy one, refined (the "
         "default) or as given.", render_image_conditions),
    Spec("model_mismatch.json", "model_mismatch",
         "People who are not the model: bodies of other sizes, proportions and clothes, seated (fixed root) and "
         "standing (stepping, free root), each tracked with EE-25 knowing the true body (`exact`) and fitting it "
         "from the URDF's own (`fitted`, the default).", render_model_mismatch),
    Spec("live*.json", "live",
         "Live mode: the tracker's frames/s in `humim live` frame by frame with and without the detector (humim "
         "track on the same clip as the reference), frames dropped at 15 and 30 frames/s input played as a camera, "
         "with the page open in headless Chromium on the same machine and without, and the latency from a frame's "
         "capture to its skeleton on screen.", render_live),
    Spec("detect.json", "detect",
         "The 2-D detector (MediaPipe BlazePose): time per frame at 640×480 and 1080×1920 against a same-run "
         "reference, with and without the person mask, whether it releases the GIL, and what running it on its "
         "own thread gives a consumer.", render_detect),
    Spec("views*.json", "views",
         "Several cameras and depth: synthetic clips rendered with three cameras and a depth sensor (`front`, "
         "`left45`, `left`), of the model and of a person who is not the model, tracked with 1 view, 2 views, 3 "
         "views and 1 view + depth as a user would (humim's detector on every view; views_truth.json: the truth's "
         "projections as perfect 2-D keypoints instead, the method's ceiling); the real footage with both its views.",
         render_views),
    Spec("real.json", "real",
         "Real footage, two synchronised calibrated views of one person (Pose2Sim's Demo_SinglePerson): the "
         "detector against its own two-view triangulation, MediaPipe's monocular 3-D as a peer, and humim tracking "
         "each view alone as a user would (with one use of the detections turned off at a time), each scored in "
         "the view it was not given.", render_real),
)

#: what to add to a benchmark's command so that it writes the results file this page reads
WRITES = {"ik": "--out benchmarks/results/ik.json"}


# ------------------------------------------------------------------------------------------------ assembly
def docstring_line(benchmarks: Path, bench: str) -> str:
    """The first line of benchmarks/<bench>.py's docstring (read, not imported), or ''."""
    path = benchmarks / f"{bench}.py"
    try:
        doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8")))
    except (OSError, SyntaxError, ValueError):
        return ""
    return doc.strip().splitlines()[0] if doc else ""


def benchmark_names(benchmarks: Path) -> list[str]:
    return sorted(p.stem for p in benchmarks.glob("*.py") if not p.stem.startswith("_"))


def bench_of(stem: str, names: Sequence[str]) -> str | None:
    """The benchmark a results file of this stem comes from: the longest name equal to it or followed by '_'."""
    hits = [n for n in names if stem == n or stem.startswith(n + "_")]
    return max(hits, key=len) if hits else None


def _flat(x: Any) -> bool:
    """A scalar, or a list of scalars."""
    return not isinstance(x, dict | list) or (isinstance(x, list) and all(not isinstance(y, dict | list) for y in x))


def generic(name: str, d: Any) -> Rendered:
    """Top-level scalars as a table, then each top-level object of scalars and list of flat objects as a table;
    anything else named only. ``measured`` is left out (the section's header shows it)."""
    title = Path(name).stem.replace("_", " ")
    if not isinstance(d, dict):
        return Rendered(title, [f"The file holds a JSON {type(d).__name__}, not an object.", ""])
    items = [(k, x) for k, x in d.items() if k != "measured"]
    flat = [(k, x) for k, x in items if _flat(x)]
    out = table(["key", "value"], [[f"`{k}`", value(x)] for k, x in flat], "lr") if flat else []
    for k, x in items:
        if _flat(x):
            continue
        if isinstance(x, dict) and x and all(_flat(y) for y in x.values()):
            out += [f"`{k}`:", "", *table(["key", "value"], [[f"`{j}`", value(y)] for j, y in x.items()], "lr")]
        elif isinstance(x, list) and x and all(isinstance(y, dict) for y in x):
            cols = [c for c in first_seen(c for y in x for c in y) if all(_flat(y.get(c)) for y in x)]
            out += [f"`{k}`" + (f" (the first 30 of {len(x)})" if len(x) > 30 else "") + ":", "",
                    *table(cols, [[value(y.get(c)) for c in cols] for y in x[:30]])] if cols \
                else [f"`{k}`: {value(x)}, not shown.", ""]
        else:
            out += [f"`{k}`: {value(x)}, not shown.", ""]
    return Rendered(title, out or ["(empty)", ""])


def _measured(d: Any, prov: Provenance | None) -> tuple[str | None, str]:
    """(command, where/when sentence) from the JSON's own record, else from the provenance note."""
    rec = d.get("measured") if isinstance(d, dict) else None
    if isinstance(rec, dict):
        where = [f"measured {rec['date']}" if rec.get("date") else "measured (no date recorded)"]
        if rec.get("commit"):
            where.append(f"at commit `{rec['commit']}`" + (" with local changes" if rec.get("modified") else ""))
        load = rec.get("load_average")
        if rec.get("cpus"):
            where.append(f"on {rec['cpus']} CPUs" + (f", load average {' / '.join(num(x) for x in load)} "
                                                      "(1 / 5 / 15 min)" if isinstance(load, list) and load else ""))
        return (str(rec["command"]) if rec.get("command") else None), " ".join(where)
    if prov is not None:
        return prov.command, f"committed {prov.date} in {prov.commit}; the file records no date"
    return None, "the file records no date"


def render_file(path: Path, ctx: Context, names: Sequence[str]) -> Section:
    name = path.name
    spec = next((s for s in SPECS if fnmatch.fnmatchcase(name, s.pattern)), None)
    bench = spec.bench if spec else bench_of(path.stem, names)
    rel = f"benchmarks/results/{name}"
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as e:
        ctx.warn(f"{rel}: not readable JSON ({e}); its section says so")
        return Section(name, bench, Path(name).stem.replace("_", " "),
                       [f"`{rel}` is not readable JSON: {e}.", ""], DASH, "unreadable")
    rendered = None
    if spec is not None:
        try:
            rendered = spec.render(name, d) if isinstance(d, dict) else None
        except (KeyError, TypeError, ValueError, AttributeError, IndexError, ZeroDivisionError,
                statistics.StatisticsError) as e:
            ctx.warn(f"{rel}: the {spec.bench} renderer cannot read it ({type(e).__name__}: {e}); generic section")
        if rendered is None and not isinstance(d, dict):
            ctx.warn(f"{rel}: not a JSON object; generic section")
    else:
        ctx.warn(f"{rel}: no renderer knows this file; generic section (add one to scripts/benchmarks_md.py)")
    about = spec.about if spec and rendered else ""
    if rendered is None:
        rendered = generic(name, d)
        line = docstring_line(ctx.benchmarks, bench) if bench else ""
        about = f"From `benchmarks/{bench}.py`: {line}" if line else ""
    prov = PROVENANCE.get(name)
    if prov is not None and prov.digest != digest(d):
        ctx.warn(f"{rel}: its content changed since its provenance note in scripts/benchmarks_md.py was written "
                 "(note dropped: the file's own 'measured' record, if any, is shown)")
        prov = None
    command, where = _measured(d, prov)
    if command is None:
        command = (spec.command if spec and spec.command else f"humim bench {bench}") if bench else None
        where += "; the options of this run are not recorded"
    lines = [about, ""] if about else []
    facts = []
    if command:
        facts.append(f"* Command: `{command}`")
    facts.append(f"* Results: [`{rel}`](../{rel}), {where}.")
    if rendered.run:
        facts.append(f"* Run: {rendered.run}")
    lines += [*facts, ""]
    for note in prov.notes if prov else ():
        lines += [note, ""]
    if prov and prov.later:
        lines += ["> **Older than later changes.** These results predate changes to the code they exercise "
                  "(from the project's history); they are what that run measured, not what the code gives now. "
                  "Re-run the command to bring them up to date.", ">"]
        lines += [f"> * {c}" for c in prov.later] + [""]
        heads = (re.match(r"(?:`[0-9a-f]{7,}`(?:, )?)+", c) for c in prov.later)  # the commits a line begins with
        hashes = first_seen(h for m in heads if m for h in re.findall(r"[0-9a-f]{7,}", m.group()))
        status = "older than " + ", ".join(hashes)
    elif prov:
        status = "no later change seen in the history"
    else:
        status = "not reviewed against the history"
    body = rendered.body
    if spec and spec.image and rendered is not None and (ctx.page_dir / spec.image).is_file():
        body = [*body, f"![{rendered.title}]({spec.image})", "",
                f"(`docs/{spec.image}`, drawn by the same command.)", ""]
    rec = d.get("measured") if isinstance(d, dict) else None
    when = (str(rec.get("date") or DASH) if isinstance(rec, dict)
            else f"{prov.date} (committed)" if prov else DASH)
    return Section(name, bench, rendered.title, lines + body, when, status)


def render(results: Path = RESULTS, benchmarks: Path = BENCHMARKS, page_dir: Path | None = None
           ) -> tuple[str, list[str]]:
    """The page made of ``results``/*.json, and the warnings met on the way."""
    ctx = Context(results, benchmarks, page_dir or PAGE.parent)
    names = benchmark_names(benchmarks)
    files = sorted(results.glob("*.json"), key=lambda p: natural(p.name))
    order = {s.pattern: i for i, s in enumerate(SPECS)}

    def rank(p: Path) -> tuple:
        i = next((order[s.pattern] for s in SPECS if fnmatch.fnmatchcase(p.name, s.pattern)), len(SPECS))
        return (i, natural(p.name))

    sections = [render_file(p, ctx, names) for p in sorted(files, key=rank)]
    titles: dict[str, int] = {}
    for s in sections:  # headings must differ (their anchors)
        titles[s.title] = titles.get(s.title, 0) + 1
        if titles[s.title] > 1:
            s.title = f"{s.title} ({s.file})"
    out = [
        "# Benchmarks",
        "",
        "<!-- Generated by scripts/benchmarks_md.py from benchmarks/results/*.json: do not edit by hand. -->",
        "",
        "Every figure on this page comes from a results file that a benchmark wrote into `benchmarks/results/`, and "
        "each section gives the command that writes it again. The page is generated from those files by "
        "`python scripts/benchmarks_md.py`, and the test suite checks that it is current.",
        "",
        "The benchmarks ran on shared 2-core machines with other jobs running: absolute times differ by up to "
        "about 2× from one run to the next. Compare times within one section (one run), as ratios; errors in mm "
        "and px do not depend on the load. Unless a column says otherwise, errors are medians over seeds, 3-D "
        "errors in mm against the synthetic clip's ground truth, 2-D errors in px in the tracked image.",
        "",
        "A section marked **Older than later changes** was measured before a change, visible in the project's "
        "history, to the code it exercises: its figures are what that run measured, not necessarily what the code "
        "gives now.",
        "",
    ]
    if sections:
        out += table(["results", "section", "measured", "status"],
                     [[f"`{s.file}`", f"[{s.title}](#{slug(s.title)})", s.measured, s.status] for s in sections],
                     "llll")
    else:
        out += ["No results files in `benchmarks/results/` yet.", ""]
    for s in sections:
        out += [f"## {s.title}", "", *s.lines]
    covered = {s.bench for s in sections}
    missing = [n for n in names if n not in covered]
    if missing:
        out += ["## Benchmarks without a results file", "",
                "These write no results file into `benchmarks/results/` (or none is committed), so this page has no "
                "figures from them:", ""]
        for n in missing:
            line = docstring_line(benchmarks, n)
            extra = f" {WRITES[n]}" if n in WRITES else ""
            out.append(f"* `humim bench {n}{extra}`" + (f": {line}" if line else ""))
        out.append("")
    text = "\n".join(out).rstrip("\n") + "\n"
    return re.sub(r"\n{3,}", "\n\n", text), ctx.warnings


def main(argv: Sequence[str] | None = None) -> int:
    """Write the page (or, with --check, compare it); returns an exit code."""
    p = argparse.ArgumentParser(prog="scripts/benchmarks_md.py", description=__doc__.splitlines()[0])
    p.add_argument("--check", action="store_true", help="exit 1 when the page differs from what it would be")
    p.add_argument("--results", type=Path, default=RESULTS, help="folder of results JSON files")
    p.add_argument("--benchmarks", type=Path, default=BENCHMARKS, help="folder of the benchmarks (their docstrings)")
    p.add_argument("--out", type=Path, default=PAGE, help="the page (default docs/benchmarks.md)")
    a = p.parse_args(argv)
    text, warnings = render(a.results, a.benchmarks)
    for w in warnings:
        print(f"warning: {w}", file=sys.stderr)
    if a.check:
        try:
            current = a.out.read_text(encoding="utf-8")
        except OSError:
            current = None
        if current != text:
            print(f"{a.out} is stale: it is not what scripts/benchmarks_md.py makes of {a.results}; "
                  "run python scripts/benchmarks_md.py and commit the page", file=sys.stderr)
            return 1
        return 0
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(text, encoding="utf-8")
    print(f"wrote {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
