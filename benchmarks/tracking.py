"""The paper's experiment: end-effector vs full-pose tracker, error against time per frame.

Run ``python benchmarks/tracking.py`` (or ``humim bench tracking``). On one default synthetic clip
and several seeds, tracks with full-pose (FP) and end-effector (EE) particle filters at several
particle counts, evaluates each run against the clip's ground truth and prints: mean 3-D error
over head, hands and elbows (mm), mean 2-D error (px), fraction of frames tracked, seconds per
frame (whole pipeline) — medians over seeds — and the speed-up of EE-25 over FP-5000 and over the
cheapest FP configuration that matches its accuracy, all measured in this one run. Long
configurations run on the first ``--fp-frames`` frames only; every configuration runs on those
frames too, so that the comparison (and the plot) is on the same frames; the table says which.

It also runs 2-D *oracles* (``run_oracle``; ``--no-oracle`` skips them): IK on the true image
positions of head and hands (and elbows), with the trackers' minimal-change prior for depth. They
read the truth, so they are not trackers: they measure how much 3-D error is left when only
those image positions are known and depth comes from the prior. They are not a floor for a
tracker: the silhouette also shows depth (foreshortened limbs), and the end-effector tracker with
its arm re-lifts (``TrackerSettings.jump_from_rest``) is more accurate than all of them.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks._common import run_record  # noqa: E402
from humim.metrics import evaluate  # noqa: E402
from humim.pipeline import track_clip  # noqa: E402
from humim.synth import SynthSettings, make_clip  # noqa: E402
from humim.trackers import EE_ROLES, TrackerSettings  # noqa: E402


def _parse_counts(text: str) -> list[int]:
    return [int(x) for x in text.split(",") if x.strip()]


def run_config(clip: Path, kind: str, n: int, seed: int, frames: int | None, work: Path,
               depth_weight: float = 1.0) -> dict:
    out = work / f"{kind}-{n}-s{seed}-d{depth_weight:g}"
    settings = TrackerSettings(n_particles=n, seed=seed, depth_weight=depth_weight)
    t0 = time.perf_counter()
    summary = track_clip(clip, out, tracker=kind, settings=settings, max_frames=frames, progress=False)
    wall = time.perf_counter() - t0
    m = evaluate(out, clip).to_dict()
    return {
        "tracker": kind, "particles": n, "seed": seed, "frames": summary.frames_done,
        "depth_weight": depth_weight,
        "seconds_per_frame": summary.seconds_per_frame, "wall_seconds": wall,
        "error_mm": m["mean_3d_error_mm_head_hands_elbows"], "error_px": m["mean_2d_error_px"],
        "tracked_fraction": m["fraction_tracked"], "stages": summary.stage_seconds_per_frame,
    }


ORACLE_POSTURE_WEIGHT = 1e-2  # the end-effector tracker's default PostureGoal weight


def run_oracle(clip: Path, keypoints: tuple[str, ...], pixel_noise: float, seed: int, frames: int | None,
               work: Path) -> dict:
    """What the 2-D keypoints alone give: IK on the *true* image positions of ``keypoints``.

    Not a tracker (it reads truth.npz). Per frame, each keypoint's frame must lie on the camera ray
    through its true projection (plus ``pixel_noise`` px of Gaussian noise: a detector's error),
    a LineGoal; depth is left to the same minimal-change prior the end-effector tracker uses (a
    PostureGoal toward the previous frame's solution), starting from init.json. Its 3-D error is
    what depth ambiguity costs with perfect (or detector-grade) keypoints and no other image evidence.
    """
    from humim.export import PosesWriter
    from humim.ik import IKOptions, IKSolver, LineGoal, PostureGoal
    from humim.io import load_clip
    from humim.pipeline import initial_pose

    c = load_clip(clip)
    sk, cam, truth = c.skeleton(), c.camera, c.truth
    frame_of = dict(sk.keypoints)
    frame_of.update(zip(("head", "left_hand", "right_hand"), sk.require_end_effectors(
        ("head", "left_hand", "right_hand")), strict=True))
    cols = [truth.keypoint_names.index(k) for k in keypoints]
    solver = IKSolver(sk, options=IKOptions(max_iterations=50, restarts=0))
    rng = np.random.default_rng(seed)
    q = initial_pose(sk, c.init)
    n = len(truth.q) if frames is None else min(frames, len(truth.q))
    label = "+".join(keypoints)
    out = work / f"oracle-{label}-px{pixel_noise:g}-s{seed}"
    t0 = time.perf_counter()
    with PosesWriter(out / "poses.csv", sk.joint_names, list(sk.keypoints)) as w:
        for t in range(n):
            uv = cam.project(truth.keypoints[t, cols]) + pixel_noise * rng.standard_normal((len(cols), 2))
            origin, dirs = cam.ray(uv)
            goals: list = [LineGoal(frame_of[k], origin, d) for k, d in zip(keypoints, dirs, strict=True)]
            goals.append(PostureGoal(q, ORACLE_POSTURE_WEIGHT))
            q = solver.solve(goals, q).q
            w.write(t, t / c.fps, q, sk.keypoint_positions(q))
    wall = time.perf_counter() - t0
    m = evaluate(out, clip).to_dict()
    return {
        "tracker": f"oracle ({label}, {pixel_noise:g} px)", "particles": 0, "seed": seed, "frames": n,
        "depth_weight": 1.0, "seconds_per_frame": wall / max(n, 1), "wall_seconds": wall,
        "error_mm": m["mean_3d_error_mm_head_hands_elbows"], "error_px": m["mean_2d_error_px"],
        "tracked_fraction": m["fraction_tracked"], "stages": {},
    }


def _median(rows: list[dict], key: str) -> float:
    return float(statistics.median(r[key] for r in rows))


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; returns an exit code."""
    p = argparse.ArgumentParser(prog="benchmarks/tracking.py", description=__doc__.splitlines()[0])
    p.add_argument("--clip", type=Path, default=None, help="clip folder (default: make the default clip)")
    p.add_argument("--seconds", type=float, default=20.0, help="length of the generated default clip [s]")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--ee", type=_parse_counts, default=[10, 25, 50, 100], help="EE particle counts")
    p.add_argument("--fp", type=_parse_counts, default=[100, 500, 1000, 5000], help="FP particle counts")
    p.add_argument("--fp-frames", type=int, default=60,
                   help="every configuration runs on the first N frames (the same-frames comparison)")
    p.add_argument("--long", type=int, default=1000,
                   help="FP configurations with at least this many particles run on the first part only")
    p.add_argument("--depth-weight", type=float, default=None,
                   help="also run EE-25 with this depth weight (the paper's proposed improvement)")
    p.add_argument("--no-oracle", dest="oracle", action="store_false",
                   help="skip the 2-D oracle rows (IK on the true image positions, depth from the prior)")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "tracking.json")
    p.add_argument("--plot", type=Path, default=ROOT / "docs" / "tracking.png")
    p.add_argument("--from-json", type=Path, default=None,
                   help="do not track: summarise the runs of an earlier --out file again")
    p.add_argument("--ik-compare", action="store_true",
                   help="only time the end-effector tracker's IK: EE-25 with one IK solve per particle "
                   "(TrackerSettings.batch_ik=False) against the batched solves, alternating, on one clip "
                   "(written to tracking_ik.json beside --out)")
    p.add_argument("--clip-seed", type=int, default=11,
                   help="--ik-compare: seed of the generated clip (one the tests do not use)")
    a = p.parse_args(argv)
    a.argv = argv
    if a.ik_compare:
        return _ik_compare(a)
    if a.from_json is not None:
        earlier = json.loads(a.from_json.read_text())
        rows, a.measured = earlier["runs"], earlier.get("measured")  # the runs' own record, not this summary's
    else:
        rows = _run_all(a)
        a.measured = run_record("tracking", argv)
    return _summarise(a, rows)


def _ik_compare(a: argparse.Namespace) -> int:
    """EE-25 with per-particle IK solves and with batched ones, same clip and seeds, alternating runs.

    Prints medians over seeds of the whole pipeline's wall time and CPU time per frame (the CPU time
    is less disturbed by other jobs on a shared machine), the predict (IK) and likelihood stages, and
    the 3-D / 2-D errors of ``humim eval``; the speed-ups are medians of the per-seed ratios.
    """
    rows: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="humim-bench-") as tmp:
        work = Path(tmp)
        clip = a.clip or make_clip(work / "clip", SynthSettings(seconds=a.seconds, seed=a.clip_seed), progress=False)
        for seed in range(a.seeds):
            for batch in (False, True):
                out = work / f"ee25-s{seed}-{'batch' if batch else 'single'}"
                settings = TrackerSettings(n_particles=25, seed=seed, batch_ik=batch)
                c0, w0 = time.process_time(), time.perf_counter()
                summary = track_clip(clip, out, tracker="end-effector", settings=settings, progress=False)
                cpu, wall = time.process_time() - c0, time.perf_counter() - w0
                m = evaluate(out, clip).to_dict()
                n = max(summary.frames_done, 1)
                st = summary.stage_seconds_per_frame
                rows.append({"ik": "batch" if batch else "per-particle", "seed": seed, "frames": summary.frames_done,
                             "wall_ms_per_frame": 1e3 * wall / n, "cpu_ms_per_frame": 1e3 * cpu / n,
                             "frames_per_second": n / wall, "predict_ms": 1e3 * st["predict"],
                             "likelihood_ms": 1e3 * st["likelihood"], "prepare_ms": 1e3 * st["prepare"],
                             "error_mm": m["mean_3d_error_mm_head_hands_elbows"], "error_px": m["mean_2d_error_px"]})
                r = rows[-1]
                print(f"  {r['ik']:12s} seed={seed} {r['wall_ms_per_frame']:6.1f} ms/frame wall, "
                      f"{r['cpu_ms_per_frame']:6.1f} cpu (predict {r['predict_ms']:5.1f}, "
                      f"likelihood {r['likelihood_ms']:5.1f}) "
                      f"{r['error_mm']:6.1f} mm {r['error_px']:5.1f} px", file=sys.stderr)
    keys = ("wall_ms_per_frame", "cpu_ms_per_frame", "frames_per_second", "predict_ms", "likelihood_ms", "prepare_ms",
            "error_mm", "error_px")
    table = {mode: {k: _median([r for r in rows if r["ik"] == mode], k) for k in keys}
             for mode in ("per-particle", "batch")}
    pairs = [(next(r for r in rows if r["ik"] == "per-particle" and r["seed"] == s),
              next(r for r in rows if r["ik"] == "batch" and r["seed"] == s)) for s in range(a.seeds)]
    verdict = {f"speedup_{k}": statistics.median(o[k] / b[k] for o, b in pairs)
               for k in ("wall_ms_per_frame", "cpu_ms_per_frame", "predict_ms")}
    print(f"\nEE-25, {rows[0]['frames']} frames, {a.seeds} seeds (medians)")
    print("| IK | wall ms/frame | frames/s | CPU ms/frame | predict ms | likelihood ms | prepare ms | 3-D mm "
          "| 2-D px |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for mode, t in table.items():
        print(f"| {mode} | {t['wall_ms_per_frame']:.1f} | {t['frames_per_second']:.1f} | {t['cpu_ms_per_frame']:.1f} | "
              f"{t['predict_ms']:.1f} | {t['likelihood_ms']:.1f} | {t['prepare_ms']:.1f} | {t['error_mm']:.1f} | "
              f"{t['error_px']:.1f} |")
    print(json.dumps(verdict, indent=2))
    out = a.out.with_name("tracking_ik.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"clip_seed": a.clip_seed, "seconds": a.seconds, "table": table, "runs": rows,
                               "verdict": verdict, "measured": run_record("tracking", a.argv)}, indent=2))
    print(f"wrote {out}", file=sys.stderr)
    return 0


def _run_all(a: argparse.Namespace) -> list[dict]:
    """Track every configuration for every seed; returns one row per run."""
    with tempfile.TemporaryDirectory(prefix="humim-bench-") as tmp:
        work = Path(tmp)
        clip = a.clip
        if clip is None:
            clip = make_clip(work / "clip", SynthSettings(seconds=a.seconds), progress=False)
        rows: list[dict] = []
        # every configuration on the first part (the same frames for all: the fair comparison, and the
        # plot), and those below --long particles also on the whole clip
        configs = [("end-effector", n, a.fp_frames) for n in a.ee]
        configs += [("full-pose", n, a.fp_frames) for n in a.fp]
        configs += [("end-effector", n, None) for n in a.ee]
        configs += [("full-pose", n, None) for n in a.fp if n < a.long]
        for kind, n, frames in configs:
            for seed in range(a.seeds):
                r = run_config(clip, kind, n, seed, frames, work)
                r["part"] = frames is not None
                rows.append(r)
                print(f"  {kind:12s} N={n:5d} seed={seed} frames={r['frames']:4d} "
                      f"{r['error_mm']:7.1f} mm {r['error_px']:6.1f} px {r['seconds_per_frame'] * 1e3:9.1f} ms/frame",
                      file=sys.stderr)
        if a.oracle:
            # what perfect / detector-grade 2-D keypoints give with the same prior as EE (no image evidence of depth)
            for kps, px in ((("head", "left_hand", "right_hand"), 0.0), (("head", "left_hand", "right_hand"), 3.0),
                            (("head", "left_hand", "right_hand", "left_elbow", "right_elbow"), 0.0)):
                for frames in (a.fp_frames, None):
                    for seed in range(a.seeds if px > 0 else 1):
                        r = run_oracle(clip, kps, px, seed, frames, work)
                        r["part"] = frames is not None
                        rows.append(r)
                        print(f"  {r['tracker']:40s} seed={seed} frames={r['frames']:4d} {r['error_mm']:7.1f} mm "
                              f"{r['error_px']:6.1f} px", file=sys.stderr)
        if a.depth_weight is not None:
            for seed in range(a.seeds):
                r = run_config(clip, "end-effector", 25, seed, None, work, depth_weight=a.depth_weight)
                r["part"] = False
                rows.append(r)
    return rows


def _speedup_ceilings(rows: list[dict], fp_big: dict) -> dict[str, float]:
    """Upper bounds on EE-25's speed-up over the biggest FP configuration, from this run's stage timings.

    EE-25 (first part, median over seeds) without its IK and video decoding: its observation
    ``prepare``, ``likelihood``, ``filter`` and ``output`` seconds per frame. ``..._one_round``: the
    same with the likelihood of one weighing round of 25 configurations instead of the partitioned
    rounds (one per end-effector). FP's time is its whole seconds per frame.
    """
    ee = [r for r in rows if r["tracker"] == "end-effector" and r["particles"] == 25 and r["part"]
          and r["depth_weight"] == 1.0]
    if not ee or not all("stages" in r for r in ee):
        return {}
    st = {k: statistics.median(r["stages"][k] for r in ee) for k in ("prepare", "likelihood", "filter", "output")}
    rounds = max(TrackerSettings().layers, len(EE_ROLES)) if TrackerSettings().partitioned else TrackerSettings().layers
    fixed = st["prepare"] + st["filter"] + st["output"]
    fp = fp_big["seconds_per_frame"]
    return {
        "ee25_rounds_per_frame": rounds,
        "ceiling_speedup_ee25_without_ik_and_decode": fp / (fixed + st["likelihood"]),
        "ceiling_speedup_ee25_one_round_without_ik_and_decode": fp / (fixed + st["likelihood"] / rounds),
    }


def _summarise(a: argparse.Namespace, rows: list[dict]) -> int:
    """Print the table and verdict, write the JSON and the plot."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["tracker"], r["particles"], r["part"], r["depth_weight"]), []).append(r)
    table = []
    for (kind, n, part, dw), rs in groups.items():
        table.append({
            "tracker": kind, "particles": n, "frames": rs[0]["frames"], "part_of_clip": part, "depth_weight": dw,
            "error_mm": _median(rs, "error_mm"), "error_px": _median(rs, "error_px"),
            "tracked_fraction": _median(rs, "tracked_fraction"),
            "seconds_per_frame": _median(rs, "seconds_per_frame"), "seeds": len(rs),
        })
    print("\n| tracker | particles | frames | 3-D error head+hands+elbows (mm) | 2-D error (px) | tracked | s/frame |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for t in table:
        name = t["tracker"] + (f" (depth weight {t['depth_weight']:g})" if t["depth_weight"] != 1.0 else "")
        frames = f"{t['frames']}" + (" (first part)" if t["part_of_clip"] else "")
        print(f"| {name} | {t['particles'] or '—'} | {frames} | {t['error_mm']:.1f} | {t['error_px']:.1f} | "
              f"{100 * t['tracked_fraction']:.0f}% | {t['seconds_per_frame']:.4f} |")

    def find(kind: str, n: int, part: bool) -> dict | None:
        return next((t for t in table if t["tracker"] == kind and t["particles"] == n
                     and t["part_of_clip"] == part and t["depth_weight"] == 1.0), None)

    verdict: dict = {}
    ee_part = find("end-effector", 25, True)
    ee_whole = find("end-effector", 25, False)
    fp_big = find("full-pose", max(a.fp), max(a.fp) >= a.long)
    if ee_part and fp_big:
        verdict["speedup_ee25_over_fp_max"] = fp_big["seconds_per_frame"] / ee_part["seconds_per_frame"]
        verdict["ee25_error_mm_first_part"] = ee_part["error_mm"]
        verdict[f"fp{max(a.fp)}_error_mm_first_part"] = fp_big["error_mm"]
        verdict.update(_speedup_ceilings(rows, fp_big))
    # matched accuracy: the cheapest FP configuration at least as accurate as EE-25 on the same frames
    for label, ee, part in (("first_part", ee_part, True), ("whole_clip", ee_whole, False)):
        if ee is None:
            continue
        fps = [t for t in table if t["tracker"] == "full-pose" and t["depth_weight"] == 1.0
               and t["part_of_clip"] == part]
        better = [t for t in fps if t["error_mm"] <= ee["error_mm"]]
        if better:
            cheapest = min(better, key=lambda t: t["seconds_per_frame"])
            verdict[f"{label}_cheapest_fp_as_accurate_as_ee25"] = cheapest["particles"]
            verdict[f"{label}_speedup_at_matched_accuracy"] = cheapest["seconds_per_frame"] / ee["seconds_per_frame"]
        elif fps:
            slowest = max(fps, key=lambda t: t["seconds_per_frame"])
            verdict[f"{label}_cheapest_fp_as_accurate_as_ee25"] = f"> {slowest['particles']} (none tried)"
            verdict[f"{label}_speedup_at_matched_accuracy_at_least"] = (
                slowest["seconds_per_frame"] / ee["seconds_per_frame"])
    for t in table:  # the 2-D oracle rows (keypoints only, no silhouette)
        if t["tracker"].startswith("oracle"):
            verdict[f"{t['tracker']}_{'first_part' if t['part_of_clip'] else 'whole_clip'}_error_mm"] = t["error_mm"]
    ee_full = find("end-effector", 25, False)
    if ee_full:
        verdict["ee25_frames_per_second"] = 1.0 / ee_full["seconds_per_frame"]
    print("\n" + json.dumps(verdict, indent=2))
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps({"table": table, "runs": rows, "verdict": verdict, "measured": a.measured}, indent=2))
    print(f"wrote {a.out}", file=sys.stderr)
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 4))
        for kind, marker in (("end-effector", "o"), ("full-pose", "s")):
            pts = sorted((t for t in table if t["tracker"] == kind and t["depth_weight"] == 1.0
                          and t["part_of_clip"]), key=lambda t: t["particles"])
            ax.plot([t["seconds_per_frame"] for t in pts], [t["error_mm"] for t in pts], marker=marker,
                    label=f"{kind} (first {a.fp_frames} frames)")
            for t in pts:
                ax.annotate(str(t["particles"]), (t["seconds_per_frame"], t["error_mm"]), fontsize=8)
        for t in table:
            if t["tracker"].startswith("oracle") and t["part_of_clip"] and "0 px" in t["tracker"]:
                ax.axhline(t["error_mm"], ls="--", lw=0.8, color="grey")
                label = t["tracker"].split("(")[1].split(",")[0].replace("left_hand+right_hand", "hands")
                label = "2-D oracle: true " + label.replace("left_elbow+right_elbow", "elbows")
                ax.annotate(label, (0.01, t["error_mm"]), xycoords=("axes fraction", "data"), fontsize=7,
                            color="grey", va="bottom", ha="left")
        ax.set_xscale("log")
        ax.set_xlabel("seconds per frame (whole pipeline)")
        ax.set_ylabel("mean 3-D error, head+hands+elbows (mm)")
        ax.legend()
        ax.grid(True, which="both", alpha=0.3)
        fig.tight_layout()
        a.plot.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(a.plot, dpi=110)
        print(f"wrote {a.plot}", file=sys.stderr)
    except ImportError:
        print("matplotlib not installed: no plot (pip install humim[report])", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
