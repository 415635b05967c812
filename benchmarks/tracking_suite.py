"""End-effector tracker settings compared over several synthetic clips (not only the benchmark's one).

Run ``python benchmarks/tracking_suite.py`` (or ``humim bench tracking_suite``). Makes five clips
(the tracking benchmark's default 20 s routine, 10 s of shoulder flexion, 10 s of reaching across,
10 s of random motion, and a second 20 s routine with another seed; 640x480, 15 fps), tracks each
with EE-25 for several seeds under every variant given, and prints, per clip and variant, the
median over seeds of the mean 3-D error over head, hands and elbows (mm), of the mean 2-D error
(px) and of the time per frame, then the mean of those medians over the clips. A variant is a name
and TrackerSettings overrides, e.g. ``--variant nojump:detection_fraction=0`` (the default
variants: the current defaults; hand jumps that keep the particle's depth and arm only; no hand
jumps; neither jumps nor joint noise before IK). ``--jobs 2`` runs two tracks at once (the
accuracy is the same, the times per frame are then those of a loaded machine). This is where the
README's cross-clip figures come from.

``--reset-every N`` restarts the tracker at the true pose every N frames (keyframes,
:func:`humim.pipeline.track_clip`) and reports the errors over the other frames only: how well the
tracker *follows* from a correct pose, as opposed to how well it recovers once wrong.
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

from benchmarks._common import run_jobs, run_record  # noqa: E402
from humim.io import load_clip  # noqa: E402
from humim.metrics import HEAD_HANDS_ELBOWS, evaluate  # noqa: E402
from humim.pipeline import track_clip  # noqa: E402
from humim.synth import SynthSettings, make_clip  # noqa: E402
from humim.trackers import TrackerSettings  # noqa: E402

#: name -> settings of the clips (the first is the tracking benchmark's default clip)
CLIPS: dict[str, SynthSettings] = {
    "routine (benchmark clip)": SynthSettings(seconds=20.0),
    "shoulder flexion": SynthSettings(seconds=10.0, motion="shoulder_flexion", seed=1),
    "reach across": SynthSettings(seconds=10.0, motion="reach_across", seed=2),
    "random": SynthSettings(seconds=10.0, motion="random", seed=5),
    "routine, seed 7": SynthSettings(seconds=20.0, motion="routine", seed=7),
}

DEFAULT_VARIANTS = ("default:", "jumps keep depth and arm:jump_from_rest=0", "no jumps:detection_fraction=0",
                    "no jumps, no joint noise:detection_fraction=0,ee_joint_sigma=0")


def parse_variant(text: str) -> tuple[str, dict[str, float]]:
    """``name:key=value,key=value`` -> (name, overrides); values are numbers."""
    name, _, rest = text.partition(":")
    overrides: dict[str, float] = {}
    for item in filter(None, (s.strip() for s in rest.split(","))):
        key, eq, value = item.partition("=")
        if not eq or key not in TrackerSettings.__dataclass_fields__:
            raise SystemExit(f"bad variant item {item!r}: expected key=value with a TrackerSettings field")
        overrides[key] = float(value)
    return name or "default", overrides


def truth_keyframes(clip: Path, every: int) -> dict[int, np.ndarray]:
    """The clip's true joint vectors (in its skeleton's q order) at frames 0, every, 2 every, ..."""
    c = load_clip(clip)
    sk = c.skeleton()
    col = [c.truth.joint_names.index(n) for n in sk.joint_names]
    return {t: c.truth.q[t, col] for t in range(0, len(c.truth.q), every)}


def _run(job: tuple[str, dict[str, float], str, Path, int, int, Path, int]) -> dict:
    """Track one clip with one variant and seed; returns the row of the results."""
    vname, overrides, cname, clip, seed, particles, out, reset_every = job
    ts = TrackerSettings(n_particles=particles, seed=seed, **overrides)
    keys = truth_keyframes(clip, reset_every) if reset_every else None
    summary = track_clip(clip, out, settings=ts, progress=False, keyframes=keys)
    m = evaluate(out, clip)
    rows = np.setdiff1d(np.arange(len(m.errors_3d_mm)), list(keys or ()))
    cols = [i for i, k in enumerate(m.keypoints) if k in HEAD_HANDS_ELBOWS]
    r = {"variant": vname, "overrides": overrides, "clip": cname, "seed": seed,
         "error_mm": float(np.nanmean(m.errors_3d_mm[np.ix_(rows, cols)])),
         "error_px": float(np.nanmean(m.errors_2d_px[rows])),
         "seconds_per_frame": summary.seconds_per_frame}
    print(f"  {vname:28s} {cname:26s} seed={seed} {r['error_mm']:7.1f} mm {r['error_px']:6.1f} px "
          f"{1e3 * r['seconds_per_frame']:6.1f} ms/frame", file=sys.stderr, flush=True)
    return r


def main(argv: list[str] | None = None) -> int:
    """Run the suite; returns an exit code."""
    p = argparse.ArgumentParser(prog="benchmarks/tracking_suite.py", description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=4)
    p.add_argument("--particles", type=int, default=25)
    p.add_argument("--variant", action="append", default=None,
                   help="name:key=value,... (TrackerSettings overrides); repeatable")
    p.add_argument("--jobs", type=int, default=1, help="tracks run at once (default 1: clean timings)")
    p.add_argument("--reset-every", type=int, default=0, metavar="N",
                   help="restart at the true pose every N frames; errors over the other frames (0: never)")
    p.add_argument("--out", type=Path, default=None,
                   help="results JSON (default benchmarks/results/tracking_suite.json, or tracking_suite_resetN.json)")
    a = p.parse_args(argv)
    if a.jobs < 1:
        raise SystemExit(f"--jobs must be >= 1, got {a.jobs}")
    if a.reset_every < 0 or a.reset_every == 1:
        raise SystemExit(f"--reset-every must be 0 (never) or >= 2, got {a.reset_every}")
    if a.out is None:
        name = f"tracking_suite_reset{a.reset_every}.json" if a.reset_every else "tracking_suite.json"
        a.out = ROOT / "benchmarks" / "results" / name
    variants = [parse_variant(v) for v in (a.variant or DEFAULT_VARIANTS)]
    with tempfile.TemporaryDirectory(prefix="humim-suite-") as tmp:
        work = Path(tmp)
        clips = {}
        for i, (name, settings) in enumerate(CLIPS.items()):
            clips[name] = make_clip(work / f"clip{i}", settings, progress=False)
        jobs = [(vname, overrides, cname, clip, seed, a.particles, work / f"out-{i}-{j}-{seed}", a.reset_every)
                for i, (vname, overrides) in enumerate(variants)
                for j, (cname, clip) in enumerate(clips.items()) for seed in range(a.seeds)]
        rows = run_jobs(_run, jobs, a.jobs)
    table = []
    for vname, _ in variants:
        for cname in CLIPS:
            rs = [r for r in rows if r["variant"] == vname and r["clip"] == cname]
            table.append({"variant": vname, "clip": cname, "seeds": len(rs),
                          **{k: statistics.median(r[k] for r in rs)
                             for k in ("error_mm", "error_px", "seconds_per_frame")}})
    reset = f", restarted at the true pose every {a.reset_every} frames (errors over the others)" \
        if a.reset_every else ""
    print(f"\nEE-{a.particles}, medians over {a.seeds} seeds{reset}\n")
    print("| variant | clip | 3-D error (mm) | 2-D error (px) | s/frame |")
    print("| --- | --- | ---: | ---: | ---: |")
    for t in table:
        print(f"| {t['variant']} | {t['clip']} | {t['error_mm']:.1f} | {t['error_px']:.1f} | "
              f"{t['seconds_per_frame']:.3f} |")
    summary = {}
    for vname, _ in variants:
        ts = [t for t in table if t["variant"] == vname]
        summary[vname] = {k: statistics.fmean(t[k] for t in ts) for k in ("error_mm", "error_px", "seconds_per_frame")}
        s = summary[vname]
        print(f"| **{vname}** | **mean over the {len(ts)} clips** | **{s['error_mm']:.1f}** | "
              f"**{s['error_px']:.1f}** | **{s['seconds_per_frame']:.3f}** |")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps({"reset_every": a.reset_every, "table": table, "summary": summary, "runs": rows,
                                 "measured": run_record("tracking_suite", argv)}, indent=2))
    print(f"wrote {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
