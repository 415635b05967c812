"""Does the likelihood prefer the true pose to the poses a tracker ends up at? (acceptance metric)

Run ``python benchmarks/likelihood_tracking.py``. For each synthetic motion (humim.synth, clips
cached in ``--cache``) an :class:`ObservationModel` is built from the clip's first frame, then on
every ``--step``-th frame the log-likelihood of the ground-truth pose is compared with

* **depth**: the truth with one hand moved ``±--offsets`` metres along its camera ray, the arm
  re-solved by IK (head and the other hand held; the monocular depth ambiguity: the hand's image
  position does not change, only the arm's foreshortening and the elbow's image position do);
* **lateral**: the same hand moved ``--lateral`` metres across the ray (image-plane error,
  for scale: what an error a camera *does* see costs);
* **tracked**: the estimate of the end-effector tracker (``--particles`` particles, default
  settings otherwise) run on the clip with the same model, on every frame (not only every step).

Printed per motion: ``win%`` = how often the truth out-scores the alternative, ``gap`` = median
of log p(truth) - log p(alternative) [nats] (positive: the truth wins), the tracker's mean 3-D error
[mm] over head, hands, elbows and its median effective sample size. A faithful, unbiased
likelihood has depth win% near 100 with a positive gap that grows with the offset, and a tracked
win% near 100 (the tracker's errors are then the filter's search, not the scorer's bias).
"""

from __future__ import annotations

import argparse
import ast
import importlib.util
import statistics
import sys
import time
from dataclasses import fields
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if importlib.util.find_spec("humim") is None:  # run from a checkout without an installed package
    sys.path.insert(0, str(ROOT))

from humim.ik import IKOptions, IKSolver, PositionGoal, PostureGoal  # noqa: E402
from humim.io import load_clip  # noqa: E402
from humim.observation import LikelihoodParams, ObservationModel  # noqa: E402
from humim.skeleton import Skeleton  # noqa: E402
from humim.synth import SynthSettings, make_clip  # noqa: E402
from humim.trackers import EE_ROLES, TrackerSettings, make_tracker  # noqa: E402

MOTIONS = ("shoulder_flexion", "reach_forward", "hand_to_head", "elbow_flexion", "waving", "reach_across",
           "shoulder_abduction", "routine")
KEYPOINTS = ("head", "left_hand", "right_hand", "left_elbow", "right_elbow")


def _parse_params(items: list[str]) -> LikelihoodParams:
    names = {f.name for f in fields(LikelihoodParams)}
    kw: dict[str, object] = {}
    for it in items:
        k, _, v = it.partition("=")
        if k not in names:
            raise SystemExit(f"unknown LikelihoodParams field {k!r}")
        try:
            kw[k] = ast.literal_eval(v)
        except (ValueError, SyntaxError):
            kw[k] = v  # a string option, e.g. distance=sliced
    return LikelihoodParams(**kw)


def _clip(cache: Path, motion: str, seconds: float, fps: float, seed: int) -> Path:
    folder = cache / f"{motion}_s{seed}_{seconds:g}s_{fps:g}fps"
    if not (folder / "truth.npz").is_file():
        make_clip(folder, SynthSettings(seconds=seconds, fps=fps, width=320, height=240, motion=motion,
                                        seed=seed), progress=False)
    return folder


def _perturb(solver: IKSolver, sk: Skeleton, q: np.ndarray, role: int, shift: np.ndarray) -> np.ndarray:
    frames = [sk.end_effectors[r] for r in EE_ROLES]
    g = sk.frame_positions(q, frames)
    g[role] = g[role] + shift
    goals = [PositionGoal(f, g[k]) for k, f in enumerate(frames)] + [PostureGoal(q, 1e-3)]
    return solver.solve(goals, q).q


def evaluate_motion(folder: Path, args: argparse.Namespace, params: LikelihoodParams) -> dict[str, float]:
    """Scores of one clip (see the module docstring)."""
    clip = load_clip(folder)
    sk = clip.skeleton()
    cam = clip.camera
    with clip.frames() as reader:
        frames = [img for _, img in reader]
    truth = clip.truth.q
    model = ObservationModel(sk, cam, frames[0], truth[0], background=clip.background, params=params)
    solver = IKSolver(sk, options=IKOptions(max_iterations=100))
    rng = np.random.default_rng(args.seed)
    depth_gap: dict[float, list[float]] = {d: [] for d in args.offsets}
    lat_gap: list[float] = []
    for t in range(args.step, len(frames), args.step) if args.step > 0 else ():
        q = truth[t]
        prepared = model.prepare(frames[t])
        Q = [q]
        tags: list[tuple[str, float]] = []
        for role in (1, 2):  # the hands
            p = sk.frame_positions(q, [sk.end_effectors[EE_ROLES[role]]])[0]
            ray = p - cam.center
            ray /= np.linalg.norm(ray)
            for d in args.offsets:
                for s in (-1.0, 1.0):
                    Q.append(_perturb(solver, sk, q, role, s * d * ray))
                    tags.append(("depth", d))
            side = np.cross(ray, rng.normal(size=3))
            side /= np.linalg.norm(side)
            Q.append(_perturb(solver, sk, q, role, args.lateral * side))
            tags.append(("lateral", args.lateral))
        ll = model.log_likelihood(prepared, np.array(Q))
        for (kind, d), v in zip(tags, ll[1:], strict=True):
            (depth_gap[d] if kind == "depth" else lat_gap).append(float(ll[0] - v))
    out: dict[str, float] = {}
    for d, g in depth_gap.items() if args.step > 0 else ():
        a = np.array(g)
        out[f"depth{d:g}_win"] = 100.0 * float((a > 0).mean())
        out[f"depth{d:g}_gap"] = float(np.median(a))
    if args.step > 0:
        a = np.array(lat_gap)
        out["lat_win"], out["lat_gap"] = 100.0 * float((a > 0).mean()), float(np.median(a))
    if args.particles > 0:
        settings = TrackerSettings(n_particles=args.particles, seed=args.seed)
        trk = make_tracker("end-effector", sk, cam, model, truth[0], settings)
        gaps, best, errs, ess = [], [], [], []
        kp_t = clip.truth.keypoints
        names = list(clip.truth.keypoint_names)
        idx = [names.index(k) for k in KEYPOINTS]
        kp_frames = [sk.keypoints[k] for k in KEYPOINTS]
        for t, img in enumerate(frames):
            st = trk.step(img)
            if args.update_rate > 0:
                model.update_model(img, st.q, args.update_rate)
            ll = model.log_likelihood(img, np.stack([truth[t], st.q]))
            gaps.append(float(ll[0] - ll[1]))
            best.append(float(ll[0] - st.max_log_likelihood))
            errs.append(float(np.linalg.norm(sk.frame_positions(st.q, kp_frames) - kp_t[t, idx], axis=1).mean()))
            ess.append(st.ess)
        a = np.array(gaps[1:])
        out["trk_win"], out["trk_gap"] = 100.0 * float((a > 0).mean()), float(np.median(a))
        out["best_win"] = 100.0 * float((np.array(best[1:]) > 0).mean())
        out["trk_mm"] = 1000.0 * float(np.mean(errs))
        out["trk_ess"] = float(statistics.median(ess[1:]))
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the table; returns 0."""
    p = argparse.ArgumentParser(prog="benchmarks/likelihood_tracking.py", description=__doc__.splitlines()[0])
    p.add_argument("--motions", default=",".join(MOTIONS), help="comma-separated humim.synth motion names")
    p.add_argument("--seconds", type=float, default=4.0)
    p.add_argument("--fps", type=float, default=15.0)
    p.add_argument("--clip-seed", type=int, default=1)
    p.add_argument("--cache", type=Path, default=Path("/tmp/humim_likelihood_tracking"),
                   help="folder of the rendered clips (reused)")
    p.add_argument("--step", type=int, default=5, help="frame stride of the perturbation tests (0: none)")
    p.add_argument("--offsets", default="0.1,0.2", help="depth offsets [m]")
    p.add_argument("--lateral", type=float, default=0.05, help="lateral offset [m]")
    p.add_argument("--particles", type=int, default=25, help="tracker particles (0: no tracking)")
    p.add_argument("--update-rate", type=float, default=0.0,
                   help="call model.update_model(frame, estimate, rate) after every tracked frame")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="LikelihoodParams override (repeatable)")
    args = p.parse_args(argv)
    args.offsets = [float(x) for x in args.offsets.split(",") if x.strip()]
    params = _parse_params(args.param)
    args.cache.mkdir(parents=True, exist_ok=True)
    motions = [m for m in args.motions.split(",") if m.strip()]
    rows = []
    t0 = time.perf_counter()
    for i, m in enumerate(motions):
        folder = _clip(args.cache, m, args.seconds, args.fps, args.clip_seed)
        rows.append((m, evaluate_motion(folder, args, params)))
        print(f"  {m} done ({i + 1}/{len(motions)}, {time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    keys = list(rows[0][1])
    print(f"{'motion':20s} " + " ".join(f"{k:>11s}" for k in keys))
    for m, r in rows:
        print(f"{m:20s} " + " ".join(f"{r[k]:11.1f}" for k in keys))
    print(f"{'median':20s} " + " ".join(f"{statistics.median(r[k] for _, r in rows):11.1f}" for k in keys))
    print("win = % of cases where log p(truth) > log p(alternative); gap = median log p(truth) - log p(alt) "
          "[nats]; depth<d>: a hand moved ±d m along its camera ray (IK); lat: moved across it; trk: the "
          "end-effector tracker's estimate; best_win: % of frames where the truth beats every particle "
          "(trk_mm: mean 3-D error head/hands/elbows, trk_ess: median ESS)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
