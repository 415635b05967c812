"""More than one camera, and depth: the same clips tracked with 1 view, 2 views, 3 views and 1 view + depth.

Run ``humim bench views`` (or ``python benchmarks/views.py``). Synthetic clips are rendered with three
cameras and a depth sensor (``humim synth OUT --cameras 3 --depth``: ``front``, ``left45`` 45 deg toward the
person's left, ``left`` at 90 deg, each with its own lens; docs/synth.md), of the model itself and of
people who are not the model (``--random-body SEED``), doing the clinical exercises of :data:`MOTIONS`. Each
clip is tracked (EE-25, :func:`humim.pipeline.track_views`, as a user would: the clip's background images,
humim's detector on every view when it is installed, the body the set-up decides; ``--detections truth``:
perfect 2-D keypoints instead, ``none``: without) in every configuration of :data:`CONFIGS`:

* ``1 view``: ``front`` alone (what :func:`humim.pipeline.track_clip` does);
* ``2 views``: ``front`` + ``left45`` (a second camera 45 deg to the side);
* ``3 views``: ``front`` + ``left45`` + ``left``;
* ``1 view + depth``: ``front`` with its registered depth images.

Per configuration, medians over the clips of: the 3-D error (mm, head, hands and elbows, and every
keypoint: humim.metrics), the 2-D error in ``front`` (px), the clinical angles' mean absolute error (deg,
shoulder flexion, shoulder abduction, elbow flexion, both sides, low-passed as ``humim report`` does:
benchmarks/angles.py) and whether the repetition counts of the exercised angles are exact, and frames/s
(the whole pipeline, measured in the same run for every configuration: the ratios matter on a shared
machine); the likelihood's cost per frame per view beside it (``likelihood_ms_per_view``).

Real footage (``--data DIR``: a folder with ``Calib.qca.txt`` and ``cam01.mp4``, ``cam02.mp4``, e.g. Pose2Sim's
Demo_SinglePerson): both views tracked together (``track_views`` of the two plain videos with their
calibration), scored against the triangulation of both views' detections (benchmarks/real.py): 3-D error
[mm] and each view's reprojection error against its detector [px]. Both views are used for tracking, so
neither is an independent check view: both views' errors are reported, and the 3-D reference (the
detections' triangulation) is independent of humim's silhouettes, not of the detector.

Results JSON in benchmarks/results/views.json. ``--jobs 2`` renders and tracks two clips at once.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
import time
import warnings
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from benchmarks._common import run_jobs, run_record  # noqa: E402

#: The exercises tracked (clinical angles and repetitions), and how long each clip is [s].
MOTIONS: dict[str, float] = {"shoulder_flexion": 13.0, "shoulder_abduction": 12.0, "elbow_flexion": 12.0,
                             "reach_forward": 15.4}
#: The people: "model" (the tracked model itself) or "random:<seed>" (``humim synth --random-body SEED``).
BODIES = ("model", "random:1")
#: configuration -> (views, depth)
CONFIGS: dict[str, tuple[tuple[str, ...], bool]] = {
    "1 view": (("front",), False),
    "2 views": (("front", "left45"), False),
    "3 views": (("front", "left45", "left"), False),
    "1 view + depth": (("front",), True),
}
#: The clinical angles of the targets (both sides).
ANGLES = ("shoulder_flexion", "shoulder_abduction", "elbow_flexion")
#: Targets of issue #16: configuration -> (3-D error [mm], angle MAE [deg]).
TARGETS = {"2 views": (30.0, 5.0), "1 view + depth": (40.0, 7.0)}
REAL_TARGET_MM = 60.0


def clip_settings(motion: str, body: str, seed: int, *, seconds: float | None = None, width: int = 640,
                  height: int = 480, fps: float = 15.0) -> Any:
    """The synthetic clip of one (motion, body): three cameras and depth."""
    from humim.synth import SynthSettings
    from humim.synth.people import random_person

    person = None
    if body.startswith("random:"):
        person = random_person(int(body.split(":", 1)[1]))
    elif body != "model":
        raise SystemExit(f"--bodies: {body!r} is neither 'model' nor 'random:<seed>'")
    return SynthSettings(seconds=seconds or MOTIONS.get(motion, 12.0), fps=fps, width=width, height=height,
                         motion=motion, seed=seed, cameras=3, depth=True,
                         body=None if person is None else person.body,
                         appearance=None if person is None else person.appearance)


def _make(job: tuple[str, str, int, Path, dict]) -> dict:
    from humim.synth import make_clip

    motion, body, seed, folder, kw = job
    if not (folder / "truth.npz").is_file():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            make_clip(folder, clip_settings(motion, body, seed, **kw), progress=False)
    return {"motion": motion, "body": body, "seed": seed, "clip": str(folder)}


#: BlazePose landmark -> the truth keypoint it is put at by ``--detections truth`` (perfect 2-D keypoints: the
#: hips both at the pelvis, the ears at the head, the hand's knuckles at the hand frame)
TRUTH_LANDMARKS = {"left_ear": "head", "right_ear": "head", "left_shoulder": "left_shoulder",
                   "right_shoulder": "right_shoulder", "left_elbow": "left_elbow", "right_elbow": "right_elbow",
                   "left_wrist": "left_wrist", "right_wrist": "right_wrist", "left_index": "left_hand",
                   "left_pinky": "left_hand", "right_index": "right_hand", "right_pinky": "right_hand",
                   "left_hip": "pelvis", "right_hip": "pelvis"}


def truth_detections(clip: Any, noise_px: float = 0.0, seed: int = 0) -> Any:
    """Detections of one camera of a synthetic clip (:class:`humim.io.Clip`) at the exact projections of the
    truth keypoints (+ Gaussian noise [px]): perfect 2-D keypoints, BlazePose-named, confidence 0.95."""
    from humim.detect import BLAZEPOSE_NAMES, Detections

    tr = clip.truth
    rng = np.random.default_rng([seed, sum(map(ord, clip.camera_name or ""))])
    T, k = len(tr.keypoints), len(BLAZEPOSE_NAMES)
    uv = np.full((T, k, 2), np.nan)
    conf = np.zeros((T, k))
    for j, n in enumerate(BLAZEPOSE_NAMES):
        if n in TRUTH_LANDMARKS and TRUTH_LANDMARKS[n] in tr.keypoint_names:
            p = tr.keypoints[:, tr.keypoint_names.index(TRUTH_LANDMARKS[n])]
            uv[:, j] = clip.camera.project(p) + rng.normal(0.0, noise_px, (T, 2))
            conf[:, j] = 0.95
    return Detections(list(BLAZEPOSE_NAMES), uv, conf, image_size=(clip.camera.width, clip.camera.height),
                      detector="truth" + (f" + {noise_px:g} px" if noise_px else ""))


def apply_overrides(settings: Any, params: Any, dparams: Any, overrides: dict[str, Any]) -> tuple[Any, Any, Any]:
    """``key=value`` overrides onto TrackerSettings, LikelihoodParams (``lik.<f>``, ``kp.<f>`` for its
    KeypointParams) and DepthParams (``depth.<f>``)."""
    for key, value in overrides.items():
        if key.startswith("kp."):
            params = replace(params, keypoints=replace(params.keypoints, **{key[3:]: value}))
        elif key.startswith("lik."):
            params = replace(params, **{key[4:]: value})
        elif key.startswith("depth."):
            dparams = replace(dparams, **{key[6:]: value})
        elif key in {f.name for f in fields(settings)}:
            settings = replace(settings, **{key: value})
        else:
            raise SystemExit(f"--set {key}: not a TrackerSettings field (or lik./kp./depth. ones)")
    return settings, params, dparams


def angle_row(result: Path, clip: Path) -> dict[str, Any]:
    """MAE [deg] (low-passed) of the target angles, both sides, and whether exercised repetitions are exact."""
    from benchmarks.angles import evaluate

    out = evaluate(result, clip)
    row: dict[str, Any] = {}
    for a in ANGLES:
        vals = [out["mae_deg_filtered"].get(f"{s}_{a}") for s in ("left", "right")]
        vals = [v for v in vals if v is not None]
        row[f"{a}_deg"] = float(np.mean(vals)) if vals else math.nan
    reps = [r for r in out["repetitions"].values() if r["exercised"]]
    row["reps_exact"] = all(r["tracked"] == r["truth"] for r in reps) if reps else None
    row["reps"] = {k: [r["tracked"], r["truth"]] for k, r in out["repetitions"].items() if r["exercised"]}
    return row


def _track(job: tuple) -> dict:
    from humim.metrics import evaluate
    from humim.observation import LikelihoodParams
    from humim.observation.depth import DepthParams
    from humim.pipeline import track_views
    from humim.trackers import TrackerSettings

    clip_row, config, out, particles, seed, overrides, detect, max_frames = job
    clip = Path(clip_row["clip"])
    views, depth = CONFIGS[config]
    settings, params, dparams = apply_overrides(TrackerSettings(n_particles=particles, seed=seed),
                                                LikelihoodParams(), DepthParams(), overrides)
    detections: Any = {"detector": None, "none": False}.get(detect)
    if detect == "truth":
        from humim.io import load_views

        detections = {c.camera_name: truth_detections(c) for c in load_views(clip, list(views), validate=False)}
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = track_views(clip, out, views=list(views), depth=depth, settings=settings, observation_params=params,
                        depth_params=dparams, progress=False, detections=detections, max_frames=max_frames)
    wall = time.perf_counter() - t0
    m = evaluate(out, clip)
    row = {**clip_row, "config": config, "seed_tracker": seed, "error_mm": m.mean_3d_error_mm_head_hands_elbows,
           "error_all_mm": m.mean_3d_error_mm, "error_px": m.mean_2d_error_px,
           "frames_per_second": s.frames_per_second, "wall_seconds": wall, "frames": s.frames_done,
           "likelihood_ms_per_view": 1000 * s.stage_seconds_per_frame.get("likelihood", math.nan) / len(views),
           "stages_ms": {k: round(1000 * v, 2) for k, v in s.stage_seconds_per_frame.items()},
           "located_per_frame": s.views.get("keypoints_located_per_frame"),
           "detections": s.detections.get("source", "")}
    row.update(angle_row(out, clip))
    print(f"  {clip_row['motion']:18s} {clip_row['body']:9s} {config:15s} {row['error_mm']:6.1f} mm "
          f"{row['error_px']:5.1f} px  flex {row['shoulder_flexion_deg']:5.1f} "
          f"abd {row['shoulder_abduction_deg']:5.1f} "
          f"elbow {row['elbow_flexion_deg']:5.1f} deg  reps {row['reps_exact']}  {row['frames_per_second']:4.1f} fps",
          file=sys.stderr, flush=True)
    return row


COLUMNS = ("error_mm", "error_all_mm", "error_px", "shoulder_flexion_deg", "shoulder_abduction_deg",
           "elbow_flexion_deg", "frames_per_second", "likelihood_ms_per_view")


def _median(values: list[Any]) -> float:
    v = [x for x in values if isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)]
    return statistics.median(v) if v else math.nan


def table(rows: list[dict]) -> list[dict]:
    """Per configuration (in :data:`CONFIGS` order) the medians over clips, and the repetitions exact."""
    out = []
    for config in CONFIGS:
        sel = [r for r in rows if r["config"] == config]
        if not sel:
            continue
        reps = [r["reps_exact"] for r in sel if r["reps_exact"] is not None]
        row = {"config": config, "clips": len(sel), **{c: _median([r[c] for r in sel]) for c in COLUMNS},
               "reps_exact": f"{sum(reps)}/{len(reps)}" if reps else "-",
               "error_mm_mean": float(np.mean([r["error_mm"] for r in sel]))}
        if config in TARGETS:
            mm, deg = TARGETS[config]
            row["targets_met"] = bool(row["error_mm"] <= mm and all(row[f"{a}_deg"] <= deg for a in ANGLES)
                                      and (not reps or all(reps)))
        out.append(row)
    return out


def _cell(v: Any, fmt: str) -> str:
    return "-" if not isinstance(v, int | float) or not math.isfinite(v) else format(v, fmt)


def format_table(tab: list[dict]) -> str:
    """Markdown table of :func:`table`."""
    lines = ["| configuration | clips | 3-D head/hands/elbows (mm) | 3-D all (mm) | 2-D front (px) | shoulder flexion "
             "(deg) | shoulder abduction (deg) | elbow flexion (deg) | reps exact | frames/s | likelihood ms/view "
             "| targets |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]
    for r in tab:
        met = {True: "met", False: "NOT met"}.get(r.get("targets_met"), "")
        lines.append(f"| {r['config']} | {r['clips']} | {_cell(r['error_mm'], '.1f')} | "
                     f"{_cell(r['error_all_mm'], '.1f')} | {_cell(r['error_px'], '.1f')} | "
                     f"{_cell(r['shoulder_flexion_deg'], '.1f')} | {_cell(r['shoulder_abduction_deg'], '.1f')} | "
                     f"{_cell(r['elbow_flexion_deg'], '.1f')} | {r['reps_exact']} | "
                     f"{_cell(r['frames_per_second'], '.1f')} | {_cell(r['likelihood_ms_per_view'], '.1f')} | {met} |")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------- likelihood cost
def likelihood_cost(clip: Path, repeats: int = 15, particles: int = 75) -> dict[str, Any]:
    """Seconds to score ``particles`` configurations (a frame's 3 partitioned rounds of 25) with 1, 2 and 3 views
    and with 1 view + depth, medians of ``repeats`` interleaved runs, and each against 1 view (same run)."""
    from humim.io import load_views
    from humim.multiview import MultiViewObservation
    from humim.observation import ObservationModel
    from humim.observation.depth import DepthTerm
    from humim.pipeline import initial_pose

    clips = load_views(clip, ["front", "left45", "left"])
    sk = clips[0].skeleton()
    q0 = initial_pose(sk, clips[0].init)
    firsts = []
    for c in clips:
        with c.frames() as r:
            firsts.append(next(iter(r))[1])
    models = [ObservationModel(sk, c.camera, f, q0, background=c.background) for c, f in zip(clips, firsts,
                                                                                             strict=True)]
    rng = np.random.default_rng(0)
    Q = sk.clamp(q0 + 0.05 * rng.standard_normal((particles, sk.nq)))
    setups = {"1 view": MultiViewObservation(models[:1]), "2 views": MultiViewObservation(models[:2]),
              "3 views": MultiViewObservation(models[:3]),
              "1 view + depth": MultiViewObservation(models[:1], [DepthTerm(sk, clips[0].camera)])}
    depth0 = clips[0].depth_frames()[0]
    frames = {k: m.prepare(firsts[:m.n_views], depth=[depth0] if k.endswith("depth") else None)
              for k, m in setups.items()}
    times: dict[str, list[float]] = {k: [] for k in setups}
    for _ in range(repeats):
        for k, m in setups.items():
            t0 = time.perf_counter()
            m.log_likelihood(frames[k], Q)
            times[k].append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in times.items()}
    return {"particles": particles, "repeats": repeats,
            "ms": {k: round(1000 * v, 2) for k, v in med.items()},
            "ratio_to_1_view": {k: round(v / med["1 view"], 2) for k, v in med.items()}}


# ---------------------------------------------------------------------------------------------- real footage
def run_real(data: Path, work: Path, particles: int, seeds: int, max_frames: int | None,
             overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """Both views of real footage tracked together, scored against the triangulation of the detections."""
    from benchmarks.real import MIN_CONFIDENCE, keypoints_from_landmarks, load_cameras, triangulate
    from humim.detect import read_keypoints2d, repair_swaps
    from humim.export import read_poses
    from humim.io import load_clip, open_video
    from humim.pipeline import track_views
    from humim.trackers import TrackerSettings

    views = ("cam01", "cam02")
    calib = data / "Calib.qca.txt"
    sizes = {}
    for v in views:
        with open_video(data / f"{v}.mp4") as r:
            sizes[v] = r.size
    cams = load_cameras(calib, sizes)
    work.mkdir(parents=True, exist_ok=True)
    dets = {}
    for v in views:  # the detector's output, cached (benchmarks/real.py caches the same files)
        cache = work / f"keypoints2d_{v}.npz"
        if not cache.is_file():
            from humim.detect import detect_video, write_keypoints2d

            write_keypoints2d(cache, detect_video(data / f"{v}.mp4", progress=True, label=f"detect {v}"))
        dets[v] = repair_swaps(read_keypoints2d(cache))
    T = min(len(d) for d in dets.values())
    ua, ub = dets[views[0]].uv[:T].copy(), dets[views[1]].uv[:T].copy()
    weak = (dets[views[0]].confidence[:T] < MIN_CONFIDENCE) | (dets[views[1]].confidence[:T] < MIN_CONFIDENCE)
    ua[weak], ub[weak] = np.nan, np.nan
    tri = keypoints_from_landmarks(dets[views[0]].names, triangulate(cams[views[0]], cams[views[1]], ua, ub))
    from humim.observation import LikelihoodParams
    from humim.observation.depth import DepthParams

    runs = []
    tag = "-".join(f"{k}{v}" for k, v in (overrides or {}).items()).replace("/", "_")
    for seed in range(seeds):
        out = work / f"both-seed{seed}{tag}"
        settings, params, dparams = apply_overrides(TrackerSettings(n_particles=particles, seed=seed),
                                                    LikelihoodParams(), DepthParams(), overrides or {})
        clips = []
        for v in views:
            c = load_clip(data / f"{v}.mp4", scene=f"{calib}:{v}")
            c.camera_name = v
            clips.append(c)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            s = track_views(clips, out, settings=settings, observation_params=params, depth_params=dparams,
                            progress=False, detections={v: work / f"keypoints2d_{v}.npz" for v in views},
                            max_frames=max_frames)
        track = read_poses(out)
        f = np.asarray(track.frame, dtype=int)
        f = f[f < T]
        mm, px = [], {v: [] for v in views}
        per_kp = {}
        for kp, X in tri.items():
            if kp not in track.keypoint_names:
                continue
            est = track.keypoint(kp)[: len(f)]
            e = 1000 * np.linalg.norm(est - X[f], axis=1)
            per_kp[kp] = float(np.nanmedian(e)) if np.isfinite(e).any() else math.nan
            mm.append(e)
            for v in views:
                uv, conf = dets[v].keypoint(kp)
                r = np.linalg.norm(cams[v].project(est) - uv[f], axis=1)
                r[conf[f] < MIN_CONFIDENCE] = np.nan
                px[v].append(r)
        allmm = np.concatenate(mm)
        runs.append({"seed": seed, "frames": s.frames_done, "frames_per_second": s.frames_per_second,
                     "mm_3d_median": float(np.nanmedian(allmm)), "mm_3d_mean": float(np.nanmean(allmm)),
                     **{f"px_{v}_median": float(np.nanmedian(np.concatenate(px[v]))) for v in views},
                     "per_keypoint_mm_median": per_kp})
        print(f"  real both views seed {seed}: {runs[-1]['mm_3d_median']:.1f} mm (median; mean "
              f"{runs[-1]['mm_3d_mean']:.1f}) against the triangulation, "
              + ", ".join(f"{v} {runs[-1][f'px_{v}_median']:.1f} px" for v in views)
              + f", {s.frames_per_second:.1f} frames/s", file=sys.stderr, flush=True)
    med = {k: _median([r[k] for r in runs]) for k in runs[0] if k not in ("seed", "per_keypoint_mm_median")}
    return {"data": data.name, "views": list(views), "frames": T, "seeds": seeds, "median_over_seeds": med,
            "target_mm": REAL_TARGET_MM, "target_met": bool(med["mm_3d_median"] <= REAL_TARGET_MM), "runs": runs}


def _parse_set(items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, _, value = item.partition("=")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; returns an exit code."""
    p = argparse.ArgumentParser(prog="benchmarks/views.py", description=__doc__.splitlines()[0])
    p.add_argument("--motions", default=",".join(MOTIONS), help=f"comma-separated (default {','.join(MOTIONS)})")
    p.add_argument("--bodies", default=",".join(BODIES), help="'model' and/or 'random:<seed>' (default "
                                                             f"{','.join(BODIES)})")
    p.add_argument("--configs", default=",".join(CONFIGS), help=f"some of: {'; '.join(CONFIGS)} (comma-separated)")
    p.add_argument("--seconds", type=float, default=None, help="clip length [s] (default per motion)")
    p.add_argument("--seeds", type=int, default=1, help="tracker seeds per clip (default 1)")
    p.add_argument("--particles", type=int, default=25)
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    p.add_argument("--detections", choices=("detector", "none", "truth"), default="detector",
                   help="2-D detections: humim's detector on every view (default, as a user tracks), none, or the "
                        "truth keypoints' exact projections (perfect keypoints)")
    p.add_argument("--no-detect", action="store_true", help="the same as --detections none")
    p.add_argument("--max-frames", type=int, default=None, help="track only the first N frames of each clip")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a TrackerSettings field (or lik.<f>, kp.<f>, depth.<f>), e.g. keypoint_fraction=0")
    p.add_argument("--jobs", type=int, default=1, help="clips tracked at once")
    p.add_argument("--keep", type=Path, default=None, help="keep (and reuse) the clips and results in this folder")
    p.add_argument("--data", type=Path, default=None,
                   help="real two-view footage (Calib.qca.txt, cam01.mp4, cam02.mp4) to track with both views")
    p.add_argument("--real-seeds", type=int, default=2)
    p.add_argument("--real-frames", type=int, default=None, help="track only the first N frames of the real footage")
    p.add_argument("--no-synth", action="store_true", help="only the real footage")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "views.json")
    a = p.parse_args(argv)
    configs = [c.strip() for c in a.configs.split(",") if c.strip()]
    bad = [c for c in configs if c not in CONFIGS]
    if bad:
        raise SystemExit(f"--configs: unknown {bad}; known: {', '.join(CONFIGS)}")
    overrides = _parse_set(a.set)
    res: dict[str, Any] = {"particles": a.particles, "size": [a.width, a.height], "overrides": overrides,
                           "detections": "none" if a.no_detect else a.detections,
                           "configs": {k: {"views": list(v), "depth": d} for k, (v, d) in CONFIGS.items()
                                       if k in configs}}
    with tempfile.TemporaryDirectory(prefix="humim-views-") as tmp:
        work = a.keep or Path(tmp)
        if not a.no_synth:
            motions = [m for m in a.motions.split(",") if m]
            bodies = [b for b in a.bodies.split(",") if b]
            kw = {"seconds": a.seconds, "width": a.width, "height": a.height}
            jobs = [(m, b, 0, work / f"{m}-{b.replace(':', '')}", kw) for m in motions for b in bodies]
            print(f"rendering {len(jobs)} clips (3 cameras + depth)", file=sys.stderr, flush=True)
            clips = run_jobs(_make, jobs, a.jobs)
            tag = "-".join(f"{k}{v}" for k, v in overrides.items()).replace("/", "_")
            detect = "none" if a.no_detect else a.detections
            tag += {"none": "-nodet", "truth": "-truthdet"}.get(detect, "")
            tag += f"-f{a.max_frames}" if a.max_frames else ""
            tjobs = [(c, config, Path(c["clip"] + f"-{config.replace(' ', '').replace('+', '_')}-s{seed}{tag}"),
                      a.particles, seed, overrides, detect, a.max_frames)
                     for c in clips for config in configs for seed in range(a.seeds)]
            rows = run_jobs(_track, tjobs, a.jobs)
            tab = table(rows)
            cost = likelihood_cost(Path(clips[0]["clip"]))
            res["likelihood_cost"] = cost
            print(f"\nEE-{a.particles}, {len(clips)} clips x {a.seeds} seed(s), {a.width}x{a.height}"
                  + (f", overrides {overrides}" if overrides else ""))
            print(format_table(tab))
            print(f"likelihood of {cost['particles']} configurations (median of {cost['repeats']}): "
                  + ", ".join(f"{k} {v:.1f} ms ({cost['ratio_to_1_view'][k]:.2f}x)" for k, v in cost["ms"].items()))
            res.update({"motions": motions, "bodies": bodies, "table": tab, "runs": rows})
        if a.data is not None:
            real = run_real(a.data, work / "real", a.particles, a.real_seeds, a.real_frames, overrides)
            med = real["median_over_seeds"]
            print(f"\nreal footage {real['data']}, both views: {med['mm_3d_median']:.1f} mm (median over frames and "
                  f"keypoints, median over {real['seeds']} seeds) against the triangulation of the detections; "
                  f"reprojection {med['px_cam01_median']:.1f} px (cam01), {med['px_cam02_median']:.1f} px (cam02); "
                  f"{med['frames_per_second']:.1f} frames/s; target <= {REAL_TARGET_MM:g} mm "
                  f"{'met' if real['target_met'] else 'NOT met'}")
            res["real"] = real
    res["measured"] = run_record("views", argv)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    from humim.export import write_json

    write_json(a.out, res)  # numpy values converted, NaN as null
    print(f"wrote {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
