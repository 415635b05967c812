"""Tracking from an inexact init.json, with and without the refinement on the first frame.

Run ``python benchmarks/init_robustness.py`` (or ``humim bench init_robustness``). A real init.json
is never exact. This perturbs every joint of each clip's init.json by Gaussian noise (``--noise``
levels [rad], ``--draws`` draws each), tracks the first ``--frames`` frames with EE-25 (``--seeds``
seeds) once starting exactly at the perturbed pose (``InitRefinement(iterations=0)``) and once with
the default :class:`humim.trackers.InitRefinement`, and prints per clip and level the medians over
draws and seeds of the mean 3-D error over head, hands and elbows (mm) and of the mean 2-D error
(px). Clips: four of ``benchmarks/tracking_suite.py``, the 35-joint full-body test URDF with
barrel distortion, and shoulder abduction seen from 20 degrees to the side with distortion
(640x480, 15 fps). ``--jobs 2`` runs two tracks at once. Writes
``benchmarks/results/init_robustness.json``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from benchmarks._common import linked_copy, run_jobs, run_record  # noqa: E402
from benchmarks.tracking_suite import CLIPS as SUITE_CLIPS  # noqa: E402
from humim.metrics import evaluate  # noqa: E402
from humim.pipeline import track_clip  # noqa: E402
from humim.synth import SynthSettings, make_clip  # noqa: E402
from humim.trackers import InitRefinement, TrackerSettings  # noqa: E402

#: name -> settings of the clips: four of the tracking suite's and two unseen set-ups
CLIPS: dict[str, SynthSettings] = {
    **{name: SUITE_CLIPS[name] for name in ("routine (benchmark clip)", "shoulder flexion", "reach across",
                                            "routine, seed 7")},
    "full-body URDF, distortion": SynthSettings(seconds=10.0, motion="routine", seed=3,
                                                urdf=str(ROOT / "tests" / "urdfs" / "full_body.urdf"),
                                                dist=(-0.2, 0.05, 0.0, 0.0, 0.0)),
    "abduction from 20 deg, distortion": SynthSettings(seconds=10.0, motion="shoulder_abduction", seed=4,
                                                       camera_azimuth_deg=20.0, dist=(-0.1, 0.02, 0.0, 0.0)),
}


def perturbed_copy(clip: Path, out: Path, sigma: float, draw: int) -> Path:
    """A copy of the clip folder whose init.json joints are off by N(0, sigma^2) [rad] each (seeded by draw)."""
    linked_copy(clip, out, "init.json")
    init = json.loads((clip / "init.json").read_text())
    rng = np.random.default_rng(1000 + draw)
    init["joints"] = {n: float(v) + sigma * float(rng.standard_normal()) for n, v in init["joints"].items()}
    init.pop("end_effectors", None)  # else the IK would bring the head and hands back to their true positions
    (out / "init.json").write_text(json.dumps(init))
    return out


def _run(job: tuple[str, float, int, int, bool, Path, int, Path]) -> dict:
    cname, sigma, draw, seed, refine, clip, frames, out = job
    init = InitRefinement() if refine else InitRefinement(iterations=0)
    summary = track_clip(clip, out, settings=TrackerSettings(seed=seed, init_refinement=init), progress=False,
                         max_frames=frames)
    m = evaluate(out, clip)
    r = {"clip": cname, "noise": sigma, "draw": draw, "seed": seed, "refined": refine,
         "applied": bool(summary.init_refinement and summary.init_refinement["applied"]),
         "error_mm": m.mean_3d_error_mm_head_hands_elbows, "error_px": m.mean_2d_error_px}
    print(f"  {cname:34s} noise={sigma} draw={draw} seed={seed} refine={int(refine)} {r['error_mm']:7.1f} mm "
          f"{r['error_px']:5.1f} px", file=sys.stderr, flush=True)
    return r


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; returns an exit code."""
    p = argparse.ArgumentParser(prog="benchmarks/init_robustness.py", description=__doc__.splitlines()[0])
    p.add_argument("--noise", default="0.1,0.2", help="per-joint noise levels on init.json [rad], comma-separated")
    p.add_argument("--draws", type=int, default=2, help="noise draws per level")
    p.add_argument("--seeds", type=int, default=2, help="tracker seeds per draw")
    p.add_argument("--frames", type=int, default=100, help="frames tracked per clip")
    p.add_argument("--jobs", type=int, default=1, help="tracks run at once")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "init_robustness.json")
    a = p.parse_args(argv)
    try:
        levels = [float(x) for x in a.noise.split(",")]
    except ValueError:
        raise SystemExit(f"--noise must be comma-separated numbers [rad], got {a.noise!r}") from None
    if a.jobs < 1 or a.draws < 1 or a.seeds < 1 or a.frames < 2 or any(not s >= 0 for s in levels):
        raise SystemExit("--jobs, --draws, --seeds must be >= 1, --frames >= 2, --noise >= 0")
    with tempfile.TemporaryDirectory(prefix="humim-init-") as tmp:
        work = Path(tmp)
        jobs = []
        for i, (cname, settings) in enumerate(CLIPS.items()):
            clip = make_clip(work / f"clip{i}", settings, progress=False)
            for sigma in levels:
                for draw in range(a.draws):
                    noisy = perturbed_copy(clip, work / f"clip{i}-{sigma}-{draw}", sigma, draw)
                    jobs += [(cname, sigma, draw, seed, refine, noisy, a.frames,
                              work / f"out-{i}-{sigma}-{draw}-{seed}-{int(refine)}")
                             for seed in range(a.seeds) for refine in (False, True)]
        rows = run_jobs(_run, jobs, a.jobs)
    print(f"\nEE-25, first {a.frames} frames, medians over {a.draws} draws x {a.seeds} seeds\n")
    print("| clip | init.json noise (rad) | as given: 3-D (mm) | 2-D (px) | refined: 3-D (mm) | 2-D (px) |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    table = []
    for cname in CLIPS:
        for sigma in levels:
            t = {"clip": cname, "noise": sigma}
            for refine, tag in ((False, "given"), (True, "refined")):
                rs = [r for r in rows if r["clip"] == cname and r["noise"] == sigma and r["refined"] == refine]
                t[f"{tag}_mm"] = statistics.median(r["error_mm"] for r in rs)
                t[f"{tag}_px"] = statistics.median(r["error_px"] for r in rs)
            table.append(t)
            print(f"| {cname} | {sigma:g} | {t['given_mm']:.1f} | {t['given_px']:.1f} | {t['refined_mm']:.1f} | "
                  f"{t['refined_px']:.1f} |")
    for sigma in levels:
        ts = [t for t in table if t["noise"] == sigma]
        m = {k: statistics.fmean(t[k] for t in ts) for k in ("given_mm", "given_px", "refined_mm", "refined_px")}
        print(f"| **mean** | **{sigma:g}** | **{m['given_mm']:.1f}** | **{m['given_px']:.1f}** | "
              f"**{m['refined_mm']:.1f}** | **{m['refined_px']:.1f}** |")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps({"frames": a.frames, "table": table, "runs": rows,
                                 "measured": run_record("init_robustness", argv)}, indent=2))
    print(f"wrote {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
