"""Tracking clips that have no background.png: the video's median, plain or completed.

Run ``python benchmarks/no_background.py`` (or ``humim bench no_background``). The clip contract makes
background.png optional; without it the background is the per-pixel median of the video, which
still shows whatever part of the person never moved (a seated patient's trunk and head), so the
background terms of the likelihood miss them. This tracks four clips of
``benchmarks/tracking_suite.py`` with EE-25 (``--seeds`` seeds, first ``--frames`` frames) three
ways: with their background.png; with the plain median as background.png; and without
background.png, where :func:`humim.pipeline.track_clip` completes the median
(:func:`humim.observation.complete_background`). Prints per clip the medians over seeds of the
mean 3-D error over head, hands and elbows (mm) and of the mean 2-D error (px). Writes
``benchmarks/results/no_background.json``.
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

import cv2  # noqa: E402

from benchmarks._common import linked_copy, run_jobs, run_record  # noqa: E402
from benchmarks.tracking_suite import CLIPS as SUITE_CLIPS  # noqa: E402
from humim.io import load_clip  # noqa: E402
from humim.metrics import evaluate  # noqa: E402
from humim.pipeline import track_clip  # noqa: E402
from humim.synth import SynthSettings, make_clip  # noqa: E402
from humim.trackers import TrackerSettings  # noqa: E402

CLIPS: dict[str, SynthSettings] = {name: SUITE_CLIPS[name] for name in (
    "routine (benchmark clip)", "shoulder flexion", "reach across", "routine, seed 7")}
MODES = ("background.png", "plain median", "completed median")


def variant(clip: Path, out: Path, mode: str) -> Path:
    """A copy of the clip folder (symlinks) whose background is the rendered one, the plain median, or none."""
    if mode == "background.png":
        return clip
    linked_copy(clip, out, "background.png")
    if mode == "plain median":
        cv2.imwrite(str(out / "background.png"), load_clip(out).estimate_background())
    return out


def _run(job: tuple[str, str, int, Path, int, Path]) -> dict:
    cname, mode, seed, clip, frames, out = job
    s = track_clip(clip, out, settings=TrackerSettings(seed=seed), progress=False, max_frames=frames)
    m = evaluate(out, clip)
    r = {"clip": cname, "mode": mode, "seed": seed, "background": s.background,
         "error_mm": m.mean_3d_error_mm_head_hands_elbows, "error_px": m.mean_2d_error_px}
    print(f"  {cname:34s} {mode:17s} seed={seed} {r['error_mm']:7.1f} mm {r['error_px']:5.1f} px",
          file=sys.stderr, flush=True)
    return r


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; returns an exit code."""
    p = argparse.ArgumentParser(prog="benchmarks/no_background.py", description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--frames", type=int, default=150, help="frames tracked per clip")
    p.add_argument("--jobs", type=int, default=1, help="tracks run at once")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "no_background.json")
    a = p.parse_args(argv)
    if a.jobs < 1 or a.seeds < 1 or a.frames < 2:
        raise SystemExit("--jobs and --seeds must be >= 1, --frames >= 2")
    with tempfile.TemporaryDirectory(prefix="humim-nobg-") as tmp:
        work = Path(tmp)
        jobs = []
        for i, (cname, settings) in enumerate(CLIPS.items()):
            clip = make_clip(work / f"clip{i}", settings, progress=False)
            for j, mode in enumerate(MODES):
                c = variant(clip, work / f"clip{i}-{j}", mode)
                jobs += [(cname, mode, seed, c, a.frames, work / f"out-{i}-{j}-{seed}") for seed in range(a.seeds)]
        rows = run_jobs(_run, jobs, a.jobs)
    print(f"\nEE-25, first {a.frames} frames, medians over {a.seeds} seeds (3-D mm / 2-D px)\n")
    print("| clip | " + " | ".join(MODES) + " |")
    print("| --- |" + " ---: |" * len(MODES))
    table = []
    for cname in [*CLIPS, "mean"]:
        cells = []
        for mode in MODES:
            if cname == "mean":
                ts = [t for t in table if t["mode"] == mode]
                mm, px = statistics.fmean(t["error_mm"] for t in ts), statistics.fmean(t["error_px"] for t in ts)
            else:
                rs = [r for r in rows if r["clip"] == cname and r["mode"] == mode]
                mm, px = statistics.median(r["error_mm"] for r in rs), statistics.median(r["error_px"] for r in rs)
                table.append({"clip": cname, "mode": mode, "error_mm": mm, "error_px": px})
            cells.append(f"{mm:.1f} / {px:.1f}")
        print(f"| {cname} | " + " | ".join(cells) + " |")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps({"frames": a.frames, "table": table, "runs": rows,
                                 "measured": run_record("no_background", argv)}, indent=2))
    print(f"wrote {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
