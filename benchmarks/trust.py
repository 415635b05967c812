"""Can the result be trusted? Accuracy, jitter, calibrated uncertainty, ranges and repetitions, measured together.

Usage (``humim bench trust ...`` or ``python benchmarks/trust.py ...``)::

    trust.py [--work DIR] [--clips abd:shoulder_abduction:61 ...] [--seed 2] [--particles 25] [--seconds 12]
             [--detect] [--retrack] [--json OUT] [--table] [--check]

Each clip (``name:motion:seed``, default four held out from the tuning: abduction 61, elbow flexion 62,
shoulder flexion 63, head turns 64) is rendered by ``humim synth`` into ``--work`` when absent and
tracked once (EE-25, ``--seed``; 2-D detections off unless ``--detect``; kept for the next run unless
``--retrack``). Against the clip's truth, per clip:

* 3-D error [mm] (mean over keypoints and frames) of the tracker's frame-by-frame estimate
  (poses_raw.csv) and of the smoothed poses.csv, and the joint angles' jitter (RMS second difference,
  :func:`humim.metrics.jitter_deg`) of both against the truth's;
* the joints' uncertainty: the fraction of (frame, joint) pairs whose true value is within 2 sd of
  poses.csv's, the median sd and the median error [deg];
* per clinical angle, from the report's own analysis (:func:`humim.report.analyze`, the same low-pass
  on the truth's angles): whether the report calls it reliable, and countable, its range [deg] against
  the truth's, repetitions counted against the truth's, the mean error and the fraction of frames
  within 2 sd. An angle is *exercised* when the clip's motion (synth.json) is that exercise
  (:data:`EXERCISES`), *still* when its true 5th-95th percentile range is under 10 deg.

Targets (``--check`` exits 1 when one is missed): every range the report calls reliable within 15 deg of
the truth's; no repetition on a still angle; the exact count on every exercised angle (an exercised
angle the report does not count is a miss); jitter of poses.csv at most 1.5 x the truth's; its 3-D
error no worse than poses_raw.csv's (+1 mm); the truth within 2 sd in at least 85 % of (frame, joint)
pairs.

``--table`` prints the per-angle errors to paste into ``humim.clinical.BENCHMARK_ERROR_DEG``
(:func:`benchmark_table`: the mean over the clips where the angle moves, both sides).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from humim.angles import angles_from_q
from humim.clinical import SUMMARY_ANGLES, detect_repetitions, filter_angles
from humim.export import POSES_RAW_CSV, read_poses, write_json
from humim.io import load_truth
from humim.metrics import evaluate, evaluate_tracks, jitter_deg

DEFAULT_CLIPS = ("abd61:shoulder_abduction:61", "elb62:elbow_flexion:62", "flx63:shoulder_flexion:63",
                 "head64:head_turns:64")
#: The angles each synthetic motion exercises (both sides).
EXERCISES = {"shoulder_abduction": ("shoulder_abduction",), "shoulder_flexion": ("shoulder_flexion",),
             "elbow_flexion": ("elbow_flexion",), "head_turns": ("neck_rotation", "neck_flexion", "neck_lateral_bend")}
STILL_DEG = 10.0
RANGE_TOLERANCE_DEG = 15.0
JITTER_RATIO = 1.5
COVERAGE = 0.85
ERROR_SLACK_MM = 1.0


def _humim(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "humim", *args], check=True, stdout=subprocess.DEVNULL)


def prepare(work: Path, spec: str, *, seconds: float, seed: int, particles: int, detect: bool,
            retrack: bool) -> tuple[Path, Path]:
    """(clip, result) folders of one ``name:motion:seed`` spec, rendered and tracked when absent."""
    name, motion, clip_seed = spec.split(":")
    clip = work / name
    if not (clip / "truth.npz").is_file():
        _humim("synth", str(clip), "--motion", motion, "--seed", clip_seed, "--seconds", str(seconds), "--quiet")
    tag = f"{name}_s{seed}_p{particles}{'_det' if detect else ''}"
    result = work / f"result_{tag}"
    if retrack or not (result / POSES_RAW_CSV).is_file():
        _humim("track", str(clip), "--out", str(result), "--seed", str(seed), "--particles", str(particles),
               *(() if detect else ("--no-detect",)))
    return clip, result


def truth_angles(result: Path, clip: Path, analysis: Any) -> Any:
    """The truth's clinical angles on the result's frames, low-passed as the report's."""
    truth = load_truth(clip / "truth.npz")
    sk = analysis.skeleton
    frames = np.asarray(analysis.track.frame, dtype=int)
    Qt = truth.q[frames][:, [truth.joint_names.index(n) for n in sk.joint_names]]
    a = angles_from_q(sk, Qt, analysis.track.time)
    cutoff = (analysis.settings.get("filter") or {}).get("cutoff_hz")
    return filter_angles(a, analysis.fps, cutoff) if cutoff else a


def measure(result: Path, clip: Path) -> dict[str, Any]:
    """Everything the module docstring lists, for one tracked clip."""
    from humim.camera import Camera
    from humim.report import analyze

    m = evaluate(result, clip)
    raw = read_poses(result / POSES_RAW_CSV)
    truth = load_truth(clip / "truth.npz")
    m_raw = evaluate_tracks(raw, truth, Camera.from_json(clip / "scene.json"))
    jr = jitter_deg(raw.q, truth.q[raw.frame][:, [truth.joint_names.index(n) for n in raw.joint_names]], raw.frame,
                    raw.joint_names)
    an = analyze(result, clip)
    ta = truth_angles(result, clip, an)
    synth = json.loads((clip / "synth.json").read_text()) if (clip / "synth.json").is_file() else {}
    motion = synth.get("motion") or (synth.get("settings") or {}).get("motion")
    exercised = EXERCISES.get(str(motion), ())
    angles: dict[str, Any] = {}
    for n in SUMMARY_ANGLES:
        if n not in an.angles or n not in ta:
            continue
        x, y = an.angles[n], ta[n]
        ok = np.isfinite(x) & np.isfinite(y)
        if not ok.any():
            continue
        s = an.session.angles[n]
        truth_span = float(np.ptp(np.percentile(y[ok], [5, 95])))
        d = np.abs((x - y + 180.0) % 360.0 - 180.0)
        sd = an.sd[n] if an.sd is not None and n in an.sd else None
        within = float(np.mean(d[ok & np.isfinite(sd)] <= 2 * sd[ok & np.isfinite(sd)])) \
            if sd is not None and (ok & np.isfinite(sd)).any() else None
        angles[n] = {
            "reliable": s.reliable, "reasons": s.reasons, "sd_deg": s.sd_deg,
            "range": s.range, "truth_range": float(np.nanmax(y) - np.nanmin(y)),
            "range_error": abs(s.range - float(np.nanmax(y) - np.nanmin(y))),
            "countable": s.countable, "reps": s.count,
            "truth_reps": len(detect_repetitions(y, an.fps, time=an.angles.time)),
            "exercised": (n.split("_", 1)[1] if n.startswith(("left_", "right_")) else n) in exercised,
            "still": truth_span < STILL_DEG,
            "mae_deg": float(np.mean(d[ok])), "within_2sd": within,
        }
    cal = m.calibration
    out = {
        "result": result.name, "clip": clip.name, "frames": m.n_frames,  # names: the folders are this machine's
        "error_3d_mm": {"raw": m_raw.mean_3d_error_mm, "smoothed": m.mean_3d_error_mm},
        "jitter_deg": {"raw": jr.estimate_deg if jr else None, "smoothed": m.jitter.estimate_deg if m.jitter else None,
                       "truth": m.jitter.truth_deg if m.jitter else None},
        "jitter_ratio": {"raw": jr.ratio if jr else None, "smoothed": m.jitter.ratio if m.jitter else None},
        "joints": None if cal is None else {"within_2sd": cal.within_2sd, "median_sd_deg": cal.median_sd_deg,
                                            "median_abs_error_deg": cal.median_abs_error_deg},
        "angles": angles,
    }
    out["targets"] = targets(out)
    return out


def targets(c: dict[str, Any]) -> dict[str, Any]:
    """Which targets one clip meets (see the module docstring)."""
    a = c["angles"]
    bad_range = [n for n, v in a.items() if v["reliable"] and v["range_error"] > RANGE_TOLERANCE_DEG]
    reps_on_still = [n for n, v in a.items() if v["still"] and v["reps"] > 0]
    wrong_counts = [n for n, v in a.items() if v["exercised"] and v["reps"] != v["truth_reps"]]
    jr = c["jitter_ratio"]["smoothed"]
    e = c["error_3d_mm"]
    cov = (c["joints"] or {}).get("within_2sd")
    return {
        "ranges_within_15_deg": not bad_range, "ranges_off": bad_range,
        "no_reps_on_still_angles": not reps_on_still, "reps_on_still": reps_on_still,
        "exact_counts_on_exercised": not wrong_counts, "wrong_counts": wrong_counts,
        "jitter_ok": jr is not None and jr <= JITTER_RATIO,
        "error_ok": e["smoothed"] <= e["raw"] + ERROR_SLACK_MM,
        "coverage_ok": cov is not None and cov >= COVERAGE,
    }


def _print(clips: list[dict[str, Any]]) -> None:
    for c in clips:
        e, j, jt = c["error_3d_mm"], c["jitter_deg"], c["joints"] or {}
        print(f"\n{Path(c['clip']).name} ({c['frames']} frames)")
        print(f"  3-D error raw {e['raw']:.1f} mm -> smoothed {e['smoothed']:.1f} mm; jitter raw {j['raw']:.3f}, "
              f"smoothed {j['smoothed']:.3f}, truth {j['truth']:.3f} deg "
              f"(ratio {c['jitter_ratio']['raw']:.1f} -> {c['jitter_ratio']['smoothed']:.2f})")
        if jt:
            print(f"  joints: truth within 2 sd in {100 * jt['within_2sd']:.1f} %; median sd "
                  f"{jt['median_sd_deg']:.1f} deg, median |error| {jt['median_abs_error_deg']:.1f} deg")
        print(f"  {'angle':34s} {'rel':>3s} {'sd':>5s} {'range':>6s} {'truth':>6s} {'reps':>5s} {'MAE':>5s} "
              f"{'in2sd':>5s}")
        for n, v in c["angles"].items():
            w = "-" if v["within_2sd"] is None else f"{100 * v['within_2sd']:.0f}%"
            sd = "-" if v["sd_deg"] is None else f"{v['sd_deg']:.1f}"
            mark = "E" if v["exercised"] else ("s" if v["still"] else " ")
            rel = "yes" if v["reliable"] else "no"
            print(f"  {n:34s} {rel:>3s} {sd:>5s} {v['range']:6.1f} {v['truth_range']:6.1f} "
                  f"{v['reps']:>2d}/{v['truth_reps']:<2d}{mark} {v['mae_deg']:5.1f} {w:>5s}")
        failed = [k for k, v in c["targets"].items() if isinstance(v, bool) and not v]
        why = {k: c["targets"].get(DETAIL.get(k, ""), "") for k in failed}
        print("  targets: " + ("all met" if not failed else "missed " + ", ".join(f"{k} {why[k]}".strip()
                                                                                  for k in failed)))


#: The list naming what missed each target.
DETAIL = {"ranges_within_15_deg": "ranges_off", "no_reps_on_still_angles": "reps_on_still",
          "exact_counts_on_exercised": "wrong_counts"}


#: An angle counts as moving in a clip when its true range is at least this [deg] (benchmark_table).
MOVING_DEG = 30.0


def benchmark_table(clips: list[dict[str, Any]]) -> dict[str, float]:
    """Per angle family, the error to expect with one camera [deg]: the mean over the clips (both sides) where the
    angle moves (true range >= :data:`MOVING_DEG`), else over all clips: an angle that stays still is easy to get
    right, and says little about how well one camera follows it."""
    moving: dict[str, list[float]] = {}
    every: dict[str, list[float]] = {}
    for c in clips:
        for n, v in c["angles"].items():
            fam = n.split("_", 1)[1] if n.startswith(("left_", "right_")) else n
            every.setdefault(fam, []).append(v["mae_deg"])
            if v["truth_range"] >= MOVING_DEG:
                moving.setdefault(fam, []).append(v["mae_deg"])
    return {k: float(np.mean(moving.get(k) or v)) for k, v in every.items()}


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; prints the tables, optionally writes JSON. Returns an exit status."""
    p = argparse.ArgumentParser(prog="trust", description=__doc__.split("\n\n")[0])
    p.add_argument("--work", default="benchmarks/results/trust_work", help="clips and results are kept here")
    p.add_argument("--clips", nargs="+", default=list(DEFAULT_CLIPS), metavar="NAME:MOTION:SEED")
    p.add_argument("--seconds", type=float, default=12.0, help="clip length [s]")
    p.add_argument("--seed", type=int, default=2, help="tracking seed")
    p.add_argument("--particles", type=int, default=25)
    p.add_argument("--detect", action="store_true", help="track with the 2-D detector (default --no-detect)")
    p.add_argument("--retrack", action="store_true", help="track again even when a result is kept")
    p.add_argument("--json", default=None, help="write the results to this JSON file")
    p.add_argument("--table", action="store_true", help="print the per-angle errors for BENCHMARK_ERROR_DEG")
    p.add_argument("--check", action="store_true", help="exit 1 when a target is missed")
    a = p.parse_args(argv)
    work = Path(a.work)
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    clips = []
    for spec in a.clips:
        clip, result = prepare(work, spec, seconds=a.seconds, seed=a.seed, particles=a.particles, detect=a.detect,
                               retrack=a.retrack)
        clips.append(measure(result, clip))
    _print(clips)
    table = benchmark_table(clips)
    if a.table:
        print("\nBENCHMARK_ERROR_DEG = {" + ", ".join(f'"{k}": {v:.1f}' for k, v in table.items()) + "}")
    met = all(v for c in clips for v in c["targets"].values() if isinstance(v, bool))
    summary = {"clips": clips, "benchmark_error_deg": table, "all_targets_met": met,
               "seconds": time.perf_counter() - t0}
    cov = [c["joints"]["within_2sd"] for c in clips if c["joints"]]
    if cov:
        print(f"\ntruth within 2 sd: {', '.join(f'{100 * v:.1f} %' for v in cov)}; jitter ratio smoothed: "
              + ", ".join(f"{c['jitter_ratio']['smoothed']:.2f}" for c in clips))
    print(f"targets: {'all met' if met else 'NOT all met'} ({summary['seconds']:.0f} s)")
    if a.json:
        write_json(a.json, summary)
    return 1 if (a.check and not met) else 0


if __name__ == "__main__":
    sys.exit(main())

