"""Accuracy of clinical angles: tracked poses vs ground truth, mean absolute error per angle [deg].

Usage (``humim bench angles ...`` or ``python benchmarks/angles.py ...``)::

    angles.py RESULT_DIR CLIP_DIR [--method auto|frames|keypoints] [--cutoff HZ] [--json OUT] [--check]
    angles.py --selftest [--noise-deg 3] [--noise-mm 0] [--seconds 30] [--seed 0] [--check]

RESULT_DIR holds a tracker's ``poses.csv`` (+ ``summary.json``); CLIP_DIR its clip with ``truth.npz``
(and ``scene.json`` naming the URDF). Truth angles come from ``truth.npz`` q through the same
skeleton (frame-based); tracked angles from the result (frame-based when its joints match the
skeleton, else keypoints; ``--method`` forces one). Frames are matched by the ``frame`` column.
Also reported: repetition counts (tracked vs truth) of shoulder flexion, shoulder abduction and
elbow flexion, and whether the targets hold (MAE <= 5 deg for these three, both sides, after the
same low-pass on both; repetition counts exact for those the clip exercises, i.e. whose truth
excursion is >= EXERCISED_DEG). ``--check`` makes a missed target exit with status 1.

``--selftest`` builds a synthetic exercise session on the default model (shoulder flexion and
abduction, elbow flexion repetitions) and "tracks" it as truth plus Gaussian joint noise
(``--noise-deg``) and/or keypoint noise (``--noise-mm``), to test the pipeline.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from humim.angles import AngleSeries, angles_from_q, compute_angles
from humim.clinical import DEFAULT_CUTOFF_HZ, detect_repetitions, filter_angles
from humim.export import PoseTrack, read_poses, write_json, write_poses
from humim.report import read_summary, resolve_skeleton, result_fps
from humim.skeleton import Skeleton

#: Angles whose MAE target is 5 deg (both sides), and whose repetitions must be counted exactly.
TARGET_ANGLES = ("shoulder_flexion", "shoulder_abduction", "elbow_flexion")
TARGET_MAE_DEG = 5.0
#: Repetition counts are a target only for angles the clip exercises: truth excursion (5th-95th
#: percentile range) at least this large [deg]; e.g. abduction during a flexion exercise is not.
EXERCISED_DEG = 30.0
#: Angles reported (both sides where bilateral).
REPORTED = (
    "trunk_flexion", "trunk_lateral_bend", "trunk_rotation",
    "neck_flexion", "neck_lateral_bend", "neck_rotation",
    *(f"{s}_{a}" for s in ("left", "right") for a in ("shoulder_flexion", "shoulder_abduction",
                                                      "shoulder_internal_rotation", "elbow_flexion",
                                                      "forearm_pronation")),
)


def mae(tracked: AngleSeries, truth: AngleSeries) -> dict[str, float | None]:
    """Mean absolute error [deg] per angle over frames where both are defined (differences in +-180)."""
    out: dict[str, float | None] = {}
    for n in REPORTED:
        if n not in tracked or n not in truth:
            continue
        d = (tracked[n] - truth[n] + 180.0) % 360.0 - 180.0
        d = d[np.isfinite(d)]
        out[n] = float(np.mean(np.abs(d))) if d.size else None
    return out


def evaluate(result: str | Path, clip: str | Path, *, method: str = "auto",
             cutoff: float | None = DEFAULT_CUTOFF_HZ, skeleton: Skeleton | None = None) -> dict[str, Any]:
    """Angle errors of a result folder against its clip's truth.npz (see the module docstring)."""
    from humim.io import load_truth

    result, clip = Path(result), Path(clip)
    track = read_poses(result)
    summary = read_summary(result)
    fps = result_fps(track, summary)
    truth = load_truth(clip / "truth.npz")
    sk = skeleton or resolve_skeleton(track, clip if (clip / "scene.json").is_file() else None, summary)
    if sk is None:
        sk = Skeleton.default()
    missing = [n for n in sk.joint_names if n not in truth.joint_names]
    if missing:
        raise ValueError(f"{clip / 'truth.npz'}: joints {missing[:5]} of {sk!r} missing")
    frames = np.asarray(track.frame, dtype=int)
    if frames.max() >= len(truth.q):
        raise ValueError(f"{result}: frame {frames.max()} beyond truth's {len(truth.q)} frames")
    Qt = truth.q[frames][:, [truth.joint_names.index(n) for n in sk.joint_names]]
    truth_angles = angles_from_q(sk, Qt, track.time)
    tracked = compute_angles(track, sk, method=method)
    if cutoff:
        tracked_f = filter_angles(tracked, fps, cutoff)
        truth_f = filter_angles(truth_angles, fps, cutoff)
    else:
        tracked_f, truth_f = tracked, truth_angles
    errors = mae(tracked, truth_angles)
    errors_filtered = mae(tracked_f, truth_f)
    reps = {}
    for s in ("left", "right"):
        for a in TARGET_ANGLES:
            n = f"{s}_{a}"
            x = truth_f[n][np.isfinite(truth_f[n])]
            excursion = float(np.ptp(np.percentile(x, [5, 95]))) if x.size else 0.0
            reps[n] = {"tracked": len(detect_repetitions(tracked_f[n], fps, time=track.time)),
                       "truth": len(detect_repetitions(truth_f[n], fps, time=track.time)),
                       "exercised": excursion >= EXERCISED_DEG, "truth_excursion_deg": excursion}
    targets = {}
    for s in ("left", "right"):
        for a in TARGET_ANGLES:
            n = f"{s}_{a}"
            e = errors_filtered.get(n)
            r = reps[n]
            targets[n] = {"mae_deg": e, "mae_ok": e is not None and e <= TARGET_MAE_DEG,
                          "reps_ok": (r["tracked"] == r["truth"]) if r["exercised"] else True}
    return {"result": str(result), "clip": str(clip), "frames": len(track), "fps": fps,
            "method": tracked.method,
            "cutoff_hz": cutoff, "mae_deg": errors, "mae_deg_filtered": errors_filtered, "repetitions": reps,
            "targets": targets,
            "all_targets_met": all(v["mae_ok"] and v["reps_ok"] for v in targets.values())}


# ---------------------------------------------------------------------------------------------- selftest
def synthetic_session(sk: Skeleton, seconds: float = 30.0, fps: float = 30.0
                      ) -> tuple[np.ndarray, np.ndarray]:
    """(time (T,), Q (T, nq)) of an exercise session: flexion, abduction and elbow repetitions in turn."""
    t = np.arange(0, seconds, 1 / fps)
    Q = np.zeros((len(t), sk.nq))
    third = seconds / 3

    def reps(joint: str, amp_deg: float, start: float, period: float = 2.0, base: float = 0.0) -> None:
        ph = np.clip(t - start, 0, third - 1.0)
        n_full = math.floor((third - 1.0) / period)
        ph = np.minimum(ph, n_full * period)
        wave = 0.5 * (1 - np.cos(2 * np.pi * ph / period))
        Q[:, sk.joint_index(joint)] += np.radians(base + amp_deg * wave)

    for s, k in (("left", 0.85), ("right", 1.0)):
        Q[:, sk.joint_index(f"{s}_elbow_flexion")] = np.radians(20)
        reps(f"{s}_shoulder_flexion", 120 * k, 0.5)
        reps(f"{s}_shoulder_abduction", 90 * k, third + 0.5)
        reps(f"{s}_elbow_flexion", 100 * k, 2 * third + 0.5)
    return t, sk.clamp(Q)


def selftest(noise_deg: float = 3.0, noise_mm: float = 0.0, seconds: float = 30.0, seed: int = 0,
             method: str = "auto", cutoff: float | None = DEFAULT_CUTOFF_HZ) -> dict[str, Any]:
    """Pipeline check: truth vs truth + noise on the default model (no video needed)."""
    rng = np.random.default_rng(seed)
    sk = Skeleton.default()
    fps = 30.0
    t, Q = synthetic_session(sk, seconds, fps)
    kp = np.array([sk.keypoint_positions(q) for q in Q])
    Qn = sk.clamp(Q + rng.normal(0, math.radians(noise_deg), Q.shape)) if noise_deg else Q
    kpn = np.array([sk.keypoint_positions(q) for q in Qn]) if noise_deg else kp.copy()
    if noise_mm:
        kpn = kpn + rng.normal(0, noise_mm / 1000, kpn.shape)
    with tempfile.TemporaryDirectory(prefix="humim_angles_") as d:
        res, clip = Path(d) / "result", Path(d) / "clip"
        clip.mkdir(parents=True)
        names = list(sk.keypoints)
        np.savez_compressed(clip / "truth.npz", joint_names=np.array(sk.joint_names), q=Q,
                            keypoint_names=np.array(names), keypoints=kp)
        write_poses(res / "poses.csv", PoseTrack(sk.joint_names, names, np.arange(len(t)), t, Qn, kpn))
        write_json(res / "summary.json", {"tracker": "selftest", "fps_video": fps,
                                          "settings": {"noise_deg": noise_deg, "noise_mm": noise_mm,
                                                       "seed": seed}})
        out = evaluate(res, clip, method=method, cutoff=cutoff, skeleton=sk)
    out["selftest"] = {"noise_deg": noise_deg, "noise_mm": noise_mm, "seconds": seconds, "seed": seed}
    return out


def _print(out: dict[str, Any]) -> None:
    print(f"angles: {out['frames']} frames at {out['fps']:.3g} fps, method {out['method']}, "
          f"low-pass {out['cutoff_hz']} Hz")
    print(f"{'angle':34s} {'MAE raw':>8s} {'MAE filt':>8s}   reps tracked/truth")
    for n, e in out["mae_deg"].items():
        ef = out["mae_deg_filtered"].get(n)
        r = out["repetitions"].get(n)
        rs = f"   {r['tracked']}/{r['truth']}{'' if r['exercised'] else ' (not exercised)'}" if r else ""
        fmt = lambda v: f"{v:8.2f}" if v is not None else "     n/a"  # noqa: E731
        print(f"{n:34s} {fmt(e)} {fmt(ef)}{rs}")
    print(f"targets (MAE <= {TARGET_MAE_DEG} deg filtered, reps exact): "
          f"{'met' if out['all_targets_met'] else 'NOT met'}")


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; prints a table, optionally writes JSON. Returns an exit status."""
    p = argparse.ArgumentParser(prog="angles", description=__doc__.split("\n\n")[0])
    p.add_argument("result", nargs="?", help="result folder (poses.csv)")
    p.add_argument("clip", nargs="?", help="clip folder (truth.npz, scene.json)")
    p.add_argument("--selftest", action="store_true", help="truth vs truth + noise on a synthetic session")
    p.add_argument("--noise-deg", type=float, default=3.0, help="selftest: joint noise sd [deg]")
    p.add_argument("--noise-mm", type=float, default=0.0, help="selftest: keypoint noise sd [mm]")
    p.add_argument("--seconds", type=float, default=30.0, help="selftest: session length [s]")
    p.add_argument("--seed", type=int, default=0, help="selftest: random seed")
    p.add_argument("--method", choices=("auto", "frames", "keypoints"), default="auto")
    p.add_argument("--cutoff", type=float, default=DEFAULT_CUTOFF_HZ, help="low-pass cutoff [Hz], 0 = none")
    p.add_argument("--json", default=None, help="write the results to this JSON file")
    p.add_argument("--check", action="store_true", help="exit 1 when a target is missed")
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    if a.selftest:
        out = selftest(a.noise_deg, a.noise_mm, a.seconds, a.seed, a.method, a.cutoff or None)
    else:
        if not (a.result and a.clip):
            p.error("give RESULT_DIR CLIP_DIR, or --selftest")
        out = evaluate(a.result, a.clip, method=a.method, cutoff=a.cutoff or None)
    out["seconds"] = time.perf_counter() - t0
    _print(out)
    print(f"({out['seconds']:.1f} s)", file=sys.stderr)
    if a.json:
        write_json(a.json, out)
    return 1 if (a.check and not out["all_targets_met"]) else 0


if __name__ == "__main__":
    sys.exit(main())
