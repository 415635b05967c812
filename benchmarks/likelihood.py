"""Cost of the observation model p(I | q) per particle, with the split between its stages.

Run ``python benchmarks/likelihood.py`` (or ``humim bench likelihood``). A 640x480 frame of the
default seated person is rendered by humim.synth (and JPEG-compressed like a video frame); the
model is built from it at the true pose; then batches of 25, 100 and 1000 particles (the truth
plus Gaussian joint noise of 0.15 rad, clamped) are scored ``--repeats`` times. Reported: median
time per particle of a whole ``log_likelihood(prepared, Q)`` call, its split into forward
kinematics (Skeleton.limb_segments_batch), projection + painting of the label images,
histograms (bincount) and distances + energy; and the once-per-frame ``prepare`` time (downscale,
colour/texture codes, foreground mask), which a tracker pays once however many particles it scores;
and, as a load-independent figure, the ratio of the whole call to forward kinematics alone on the
same batch measured back to back.
Target: median <= 0.5 ms per particle at 100 particles, one core.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import cv2  # noqa: E402

from humim.observation import LikelihoodParams, ObservationModel  # noqa: E402
from humim.skeleton import Skeleton  # noqa: E402
from humim.synth import Renderer, SynthSettings, default_camera  # noqa: E402

STAGES = ("kinematics", "projection", "histograms", "distances")
TARGET_MS = 0.5


def _scene(width: int, height: int, seed: int) -> tuple[Skeleton, object, np.ndarray, np.ndarray, np.ndarray]:
    sk = Skeleton.default()
    cam = default_camera(sk, SynthSettings(width=width, height=height))
    r = Renderer(sk, cam, seed=seed)
    q = sk.rest()
    q[sk.joint_index("left_shoulder_abduction")] += 0.6
    q[sk.joint_index("right_elbow_flexion")] += 0.5
    img, _ = r.render(q)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
    return sk, cam, cv2.imdecode(buf, cv2.IMREAD_COLOR), r.background, q


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; returns an exit code (0; 1 with ``--check`` when over the target)."""
    p = argparse.ArgumentParser(prog="benchmarks/likelihood.py", description=__doc__.splitlines()[0])
    p.add_argument("--batches", default="25,100,1000", help="comma-separated particle counts")
    p.add_argument("--repeats", type=int, default=7, help="repeats per batch size (median reported)")
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--work-width", type=int, default=LikelihoodParams().work_width,
                   help="working resolution width [px]")
    p.add_argument("--distance", default=LikelihoodParams().distance, choices=["sliced", "marginal", "exact"],
                   help="histogram distance (LikelihoodParams.distance)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", type=Path, default=None, help="also write the results to this JSON file")
    p.add_argument("--check", action="store_true", help=f"exit 1 if 100 particles cost > {TARGET_MS} ms each")
    args = p.parse_args(argv)
    batches = [int(b) for b in args.batches.split(",") if b.strip()]

    sk, cam, frame, background, q = _scene(args.width, args.height, args.seed)
    params = LikelihoodParams(work_width=args.work_width, distance=args.distance)
    model = ObservationModel(sk, cam, frame, q, background=background, params=params)
    rng = np.random.default_rng(args.seed)
    ref_sk = sk.copy()
    wc = model.work_camera
    print(f"likelihood benchmark: {args.width}x{args.height} input, working {wc.width}x{wc.height}, "
          f"{len(sk.limbs)} limbs, {args.repeats} repeats, medians", file=sys.stderr)

    prep = []
    for _ in range(max(args.repeats, 5)):
        t0 = time.perf_counter()
        prepared = model.prepare(frame)
        prep.append(time.perf_counter() - t0)
    prepare_ms = 1e3 * statistics.median(prep)

    rows = []
    for n in batches:
        Q = np.vstack([q, sk.clamp(q + rng.normal(0.0, 0.15, (n - 1, sk.nq)))])
        model.log_likelihood(prepared, Q)  # warm-up (allocations, caches)
        totals, ratios, stages = [], [], {s: [] for s in STAGES}
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            ref_sk.limb_segments_batch(Q)  # reference workload, same moment (shared, noisy machine)
            t_ref = time.perf_counter() - t0
            model.timings.clear()
            t0 = time.perf_counter()
            ll = model.log_likelihood(prepared, Q)
            totals.append(time.perf_counter() - t0)
            ratios.append(totals[-1] / t_ref)
            for s in STAGES:
                stages[s].append(model.timings.get(s, 0.0))
        assert np.all(np.isfinite(ll))
        row = {"particles": n, "ms_per_particle": 1e3 * statistics.median(totals) / n,
               "ms_per_call": 1e3 * statistics.median(totals), "ratio_to_fk": statistics.median(ratios)}
        for s in STAGES:
            row[f"{s}_ms_per_particle"] = 1e3 * statistics.median(stages[s]) / n
        rows.append(row)
        print(f"  {n} particles done", file=sys.stderr)

    head = (f"{'particles':>9} {'ms/particle':>11} {'ms/call':>9} {'x FK':>6} "
            + " ".join(f"{s:>11}" for s in STAGES))
    print(head)
    for r in rows:
        print(f"{r['particles']:>9} {r['ms_per_particle']:>11.4f} {r['ms_per_call']:>9.2f} "
              f"{r['ratio_to_fk']:>6.2f} " + " ".join(f"{r[f'{s}_ms_per_particle']:>11.4f}" for s in STAGES))
    print("x FK: time of log_likelihood / time of Skeleton.limb_segments_batch (forward kinematics "
          "alone) on the same batch, measured back to back (robust to machine load)")
    print(f"prepare (once per frame): {prepare_ms:.2f} ms")
    at100 = next((r for r in rows if r["particles"] == 100), None)
    verdict = None
    if at100 is not None:
        per = at100["ms_per_particle"] + prepare_ms / 100
        verdict = per <= TARGET_MS
        print(f"100 particles incl. prepare: {per:.3f} ms/particle (target <= {TARGET_MS} ms): "
              f"{'OK' if verdict else 'OVER'}")
    if args.json is not None:
        args.json.write_text(json.dumps({"input": [args.width, args.height],
                                         "working": [model.work_camera.width, model.work_camera.height],
                                         "prepare_ms": prepare_ms, "rows": rows,
                                         "params": params.to_dict()}, indent=2))
    return 1 if (args.check and verdict is False) else 0


if __name__ == "__main__":
    raise SystemExit(main())
