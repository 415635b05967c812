"""Real two-view footage: the detector against its own two-view triangulation, and MediaPipe's monocular 3-D.

Run: ``humim bench real [--data DIR] [--out DIR] [--redetect] [--result DIR --result-view cam01]``
(needs ``pip install 'humim[detect]'`` the first time; detections are cached in ``--out``).

Data: a folder with two synchronised, calibrated views of one person: ``Calib.qca.txt`` (read by
``humim.calib.read_calibration``) and ``<camera>.mp4`` for two of its cameras (``--views``); made for
Pose2Sim's Demo_SinglePerson (cameras cam01, cam02; the ``pose2sim`` package ships it, BSD-3-Clause).
``--data`` defaults to ``$HUMIM_REAL_DATA``, else ``data/real/pose2sim_demo`` in the source tree.

What it reports, per humim keypoint (head = ears' midpoint, shoulders, elbows, wrists, hands = index and
pinky knuckles' midpoint, pelvis = hips' midpoint: humim.detect.KEYPOINT_LANDMARKS; medians over the frames
where both views see it):

1. swaps: the frames where :func:`humim.detect.repair_swaps` exchanged left and right in each view, and
   there the distance [px] of the keypoints to the epipolar lines of the other view's, as detected and
   repaired;
2. ``detector``: the detector's disagreement with the triangulation of both views' (repaired) detections:
   reprojection error per view [px];
3. ``mediapipe_world_<view>``: MediaPipe's monocular world landmarks of one view as a peer: rotated into
   the world by that camera's rotation, translated per frame to best fit its own 2-D detections, then
   projected into the OTHER view against the detector there [px], and against the triangulation [mm];
   first 20 vs last 20 frames beside.

4. ``humim_<config>_<view>`` (``--track SEEDS``, default 2): humim itself, tracking each view alone as a
   user would (``humim track <view>.mp4 --camera Calib.qca.txt:<view>``: its detector, root decision,
   first pose, body fit; and with one use of the detections turned off at a time, :data:`TRACK_CONFIGS`),
   scored like the peer: in the OTHER view against
   the detector there [px] and against the triangulation [mm], medians over seeds, first 20 vs last 20
   frames, and frames/s.

:func:`score_track` scores any 3-D keypoint track the same way; :func:`score_result` reads a humim result
folder (poses.csv, world metres) tracked on one view (``--result``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
#: humim's keypoints that the comparison reports (skeleton.STANDARD_KEYPOINTS less neck).
KEYPOINTS = ("head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
             "left_hand", "right_hand", "pelvis")
#: Detections below this confidence are not used (triangulation, fits, comparisons).
MIN_CONFIDENCE = 0.5
#: Frames compared at the start and at the end of a track.
EDGE_FRAMES = 20


# ---------------------------------------------------------------------------------------------- geometry
def triangulate(cam_a: Any, cam_b: Any, uv_a: np.ndarray, uv_b: np.ndarray) -> np.ndarray:
    """World points (..., 3) [m] from pixels (..., 2) of the same points in two cameras (linear, OpenCV's
    DLT on undistorted normalised coordinates); NaN where either pixel is NaN."""
    import cv2

    shape = uv_a.shape[:-1]
    a, b = uv_a.reshape(-1, 2), uv_b.reshape(-1, 2)
    ok = np.isfinite(a).all(axis=1) & np.isfinite(b).all(axis=1)
    out = np.full((len(a), 3), np.nan)
    if ok.any():
        xa, xb = cam_a.undistort_pixels(a[ok]), cam_b.undistort_pixels(b[ok])
        X = cv2.triangulatePoints(np.c_[cam_a.R, cam_a.t], np.c_[cam_b.R, cam_b.t], xa.T, xb.T)
        out[ok] = (X[:3] / X[3]).T
    return out.reshape(*shape, 3)


def epipolar_distance(cam_a: Any, cam_b: Any, uv_a: np.ndarray, uv_b: np.ndarray) -> np.ndarray:
    """Distance [px, about] of pixels uv_b (n, 2) of camera b to the epipolar lines of uv_a (n, 2) of camera
    a, measured in b's undistorted image (normalised distance times b's focal length)."""
    ok = np.isfinite(uv_a).all(axis=1) & np.isfinite(uv_b).all(axis=1)
    out = np.full(len(uv_a), np.nan)
    if not ok.any():
        return out
    xa = np.c_[cam_a.undistort_pixels(uv_a[ok]), np.ones(ok.sum())]
    xb = np.c_[cam_b.undistort_pixels(uv_b[ok]), np.ones(ok.sum())]
    R = cam_b.R @ cam_a.R.T
    t = cam_b.t - R @ cam_a.t
    E = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]]) @ R
    lines = xa @ E.T
    out[ok] = np.abs((lines * xb).sum(axis=1)) / np.linalg.norm(lines[:, :2], axis=1) * cam_b.K[0, 0]
    return out


def place_world_landmarks(cam: Any, world: np.ndarray, uv: np.ndarray, conf: np.ndarray) -> np.ndarray:
    """MediaPipe world landmarks (T, k, 3) [m, hip-centred, camera-like axes] placed in the world: rotated by
    the camera's rotation (camera -> world) and translated per frame by the d that best fits the detections
    (T, k, 2) of that camera (confidence-weighted pixel residuals: a linear solution, refined by
    least squares). NaN in frames with fewer than 3 confident landmarks."""
    from scipy.optimize import least_squares

    T = len(world)
    out = np.full(world.shape, np.nan)
    for t in range(T):
        W, x, c = world[t], uv[t], conf[t]
        ok = (c >= MIN_CONFIDENCE) & np.isfinite(x).all(axis=1) & np.isfinite(W).all(axis=1)
        if ok.sum() < 3:
            continue
        W, x, w = W[ok], x[ok], np.sqrt(c[ok])
        n = cam.undistort_pixels(x)
        # (W + d) parallel to (n, 1): d_x - n_x d_z = n_x W_z - W_x, d_y - n_y d_z = n_y W_z - W_y
        A = np.zeros((2 * len(W), 3))
        A[0::2, 0], A[1::2, 1] = 1.0, 1.0
        A[0::2, 2], A[1::2, 2] = -n[:, 0], -n[:, 1]
        rhs = np.empty(2 * len(W))
        rhs[0::2] = n[:, 0] * W[:, 2] - W[:, 0]
        rhs[1::2] = n[:, 1] * W[:, 2] - W[:, 1]
        ww = np.repeat(w, 2)
        d0 = np.linalg.lstsq(A * ww[:, None], rhs * ww, rcond=None)[0]
        if d0[2] <= 0.1:
            d0 = np.array([0.0, 0.0, 3.0])
        res = least_squares(lambda d, W=W, x=x, w=w: ((cam.project_camera(W + d) - x) * w[:, None]).ravel(), d0)
        p_cam = world[t] + res.x
        out[t] = (p_cam - cam.t) @ cam.R  # R.T (p - t)
    return out


def keypoints_from_landmarks(names: list[str], points: np.ndarray) -> dict[str, np.ndarray]:
    """humim's keypoints (T, 3) from landmark tracks (T, k, 3) by :data:`humim.detect.KEYPOINT_LANDMARKS`."""
    from humim.detect import KEYPOINT_LANDMARKS

    out = {}
    for kp in KEYPOINTS:
        idx = [names.index(s) for s in KEYPOINT_LANDMARKS[kp] if s in names]
        if idx:
            out[kp] = points[:, idx].mean(axis=1)
    return out


# ---------------------------------------------------------------------------------------------- scoring
def _stats(err: np.ndarray, frames: np.ndarray) -> dict[str, float | int | None]:
    """Median, mean and count of the finite errors; medians of the first and last EDGE_FRAMES frames."""
    ok = np.isfinite(err)

    def med(m: np.ndarray) -> float | None:
        return round(float(np.median(err[m & ok])), 1) if (m & ok).any() else None

    first = frames < frames.min() + EDGE_FRAMES
    last = frames > frames.max() - EDGE_FRAMES
    return {"median": med(np.ones_like(ok)), "mean": round(float(err[ok].mean()), 1) if ok.any() else None,
            "n": int(ok.sum()), "first20": med(first), "last20": med(last)}


def score_track(keypoints: Mapping[str, np.ndarray], frames: np.ndarray, other_cam: Any, other: Any,
                triangulated: Mapping[str, np.ndarray]) -> dict[str, dict[str, Any]]:
    """Score a 3-D keypoint track tracked on one view.

    Args:
        keypoints: humim keypoint name -> (T, 3) world positions [m] (NaN where unknown).
        frames: (T,) video frame index of each row.
        other_cam: the camera of the view the track was NOT given.
        other: that view's :class:`humim.detect.Detections` (repaired).
        triangulated: keypoint name -> (N, 3) [m] triangulated from both views (indexed by frame).

    Returns:
        per keypoint and ``overall`` (all keypoints pooled): ``px_other_view`` (projection into the other
        view against the detector there [px]) and ``mm_3d`` (distance to the triangulation [mm]), each
        with median, mean, n, and the medians of the first and last 20 frames.
    """
    out: dict[str, dict[str, Any]] = {}
    pooled_px, pooled_mm, pooled_f = [], [], []
    for name, X in keypoints.items():
        if name not in triangulated:
            continue
        uv, conf = other.keypoint(name)
        inside = frames < len(uv)
        f = frames[inside]
        Xf = X[inside]
        px = np.linalg.norm(other_cam.project(Xf) - uv[f], axis=1)
        px[conf[f] < MIN_CONFIDENCE] = np.nan
        mm = 1000 * np.linalg.norm(Xf - triangulated[name][f], axis=1)
        out[name] = {"px_other_view": _stats(px, f), "mm_3d": _stats(mm, f)}
        pooled_px.append(px)
        pooled_mm.append(mm)
        pooled_f.append(f)
    if pooled_f:
        f = np.concatenate(pooled_f)
        out["overall"] = {"px_other_view": _stats(np.concatenate(pooled_px), f),
                          "mm_3d": _stats(np.concatenate(pooled_mm), f)}
    return out


def score_result(result: str | Path, tracked_view: str, cameras: Mapping[str, Any],
                 detections: Mapping[str, Any], triangulated: Mapping[str, np.ndarray]) -> dict[str, dict[str, Any]]:
    """:func:`score_track` for a humim result folder (poses.csv keypoints in world metres) tracked on
    ``tracked_view``, scored in the other one. For the integrator: humim's own rows beside MediaPipe's."""
    from humim.export import read_poses

    track = read_poses(result)
    other = next(v for v in cameras if v != tracked_view)
    kps = {k: track.keypoint(k) for k in KEYPOINTS if k in track.keypoint_names}
    return score_track(kps, track.frame, cameras[other], detections[other], triangulated)


# ---------------------------------------------------------------------------------------------- run
def _detections(video: Path, cache: Path, redetect: bool) -> tuple[Any, float | None]:
    """Raw detections of one view, from the cache when it is there (ms/frame when detected now)."""
    from humim.detect import detect_video, read_keypoints2d, write_keypoints2d

    if cache.is_file() and not redetect:
        return read_keypoints2d(cache), None
    t0 = time.perf_counter()
    det = detect_video(video, progress=True, label=f"detect {video.stem}")
    ms = 1000 * (time.perf_counter() - t0) / len(det)
    write_keypoints2d(cache, det)
    return det, ms


def load_cameras(path: Path, sizes: Mapping[str, tuple[int, int]]) -> dict[str, Any]:
    """name -> :class:`humim.camera.Camera` of a calibration file, read by ``humim.calib`` and fitted to each
    video's (width, height) in ``sizes``."""
    from humim.camera import Camera
    from humim.exceptions import HumimError

    try:
        from humim import calib
    except ImportError as e:
        raise HumimError("humim bench real needs humim.calib (the calibration reader) to read "
                         f"{path}") from e
    got = calib.read_calibration(path)
    cams = getattr(got, "cameras", got)
    return {n: c if isinstance(c, Camera) else calib.to_camera(c, path, size=sizes.get(n))
            for n, c in cams.items()}


def track_views(data: Path, out: Path, views: tuple[str, str], seeds: int, particles: int,
                configs: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, list[Path]]]:
    """humim's own runs: each view tracked alone (``humim track <view>.mp4 --camera Calib.qca.txt:<view>``,
    its detector and everything else as a user gets them), per configuration (name -> track_clip
    options) and seed; returns config -> view -> result folders. The detections of a view's first run
    are reused by its other runs (the same video)."""
    from dataclasses import replace

    from humim.io import load_clip
    from humim.observation import KeypointParams, LikelihoodParams
    from humim.pipeline import track_clip
    from humim.trackers import TrackerSettings

    done: dict[str, dict[str, list[Path]]] = {}
    for name, options in configs.items():
        for v in views:
            for seed in range(seeds):
                res = out / f"humim_{name}_{v}_seed{seed}"
                cached = out / f"humim_{v}_keypoints2d.npz"
                opts = {k: o for k, o in options.items() if k not in ("settings", "keypoints")}
                if cached.is_file() and "detections" not in opts:
                    opts["detections"] = cached
                settings = TrackerSettings(n_particles=particles, seed=seed, **options.get("settings", {}))
                params = replace(LikelihoodParams(), keypoints=KeypointParams(**options.get("keypoints", {})))
                t0 = time.perf_counter()
                clip = load_clip(data / f"{v}.mp4", scene=f"{data / 'Calib.qca.txt'}:{v}")
                track_clip(clip, res, settings=settings, observation_params=params, progress=False, **opts)
                if not cached.is_file() and (res / "keypoints2d.npz").is_file():
                    cached.write_bytes((res / "keypoints2d.npz").read_bytes())
                print(f"  humim {name} {v} seed {seed}: {time.perf_counter() - t0:.0f} s", file=sys.stderr)
                done.setdefault(name, {}).setdefault(v, []).append(res)
    return done


def _median_rows(rows: list[dict[str, dict[str, Any]]]) -> dict[str, dict[str, Any]]:
    """Per keypoint, the median over runs of each statistic of :func:`score_track`'s rows."""
    out: dict[str, dict[str, Any]] = {}
    for kp in rows[0]:
        out[kp] = {}
        for what in rows[0][kp]:
            out[kp][what] = {stat: (round(float(np.median([r[kp][what][stat] for r in rows
                                                            if r[kp][what][stat] is not None])), 1)
                                    if any(r[kp][what][stat] is not None for r in rows) else None)
                             for stat in rows[0][kp][what]}
    return out


def run(data: Path, out: Path, views: tuple[str, str], *, cameras: Mapping[str, Any] | None = None,
        redetect: bool = False, result: Path | None = None, result_view: str | None = None,
        track: int = 0, particles: int = 25, configs: tuple[str, ...] = ("default",)) -> dict[str, Any]:
    """The whole comparison; ``cameras`` (name -> Camera) defaults to :func:`load_cameras` of Calib.qca.txt.
    ``track``: seeds of humim's own runs on each view (0: none), scored in the other view; medians over
    seeds beside each seed's overall numbers."""
    from humim.detect import repair_swaps
    from humim.exceptions import ClipError
    from humim.io import open_video

    if cameras is None:
        sizes = {}
        for v in views:
            with open_video(data / f"{v}.mp4") as r:
                sizes[v] = r.size
        cameras = load_cameras(data / "Calib.qca.txt", sizes)
    missing = [v for v in views if v not in cameras]
    if missing:
        raise ClipError(f"{data / 'Calib.qca.txt'}: no camera {missing}; cameras: {sorted(cameras)}")
    cams = {v: cameras[v] for v in views}
    out.mkdir(parents=True, exist_ok=True)
    raw, rep, timing = {}, {}, {}
    for v in views:
        raw[v], ms = _detections(data / f"{v}.mp4", out / f"keypoints2d_{v}.npz", redetect)
        if ms is not None:
            timing[v] = round(ms, 1)
        rep[v] = repair_swaps(raw[v])
    a, b = views
    T = min(len(raw[a]), len(raw[b]))
    names = rep[a].names
    res: dict[str, Any] = {"data": data.name, "views": list(views), "frames": T, "detect_ms_per_frame": timing}

    # 1. swaps, checked against the other view's epipolar lines
    swaps = {}
    arms = ("left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist")
    for v, o in ((a, b), (b, a)):
        fr = np.flatnonzero(rep[v].swapped[:T])
        row: dict[str, Any] = {"frames": fr.tolist()}
        if fr.size:
            for name in arms:
                i = names.index(name)
                d_raw = epipolar_distance(cams[o], cams[v], rep[o].uv[fr, i], raw[v].uv[fr, i])
                d_rep = epipolar_distance(cams[o], cams[v], rep[o].uv[fr, i], rep[v].uv[fr, i])
                row[name] = {"raw_px": round(float(np.nanmedian(d_raw)), 1),
                             "repaired_px": round(float(np.nanmedian(d_rep)), 1)}
        swaps[v] = row
    res["swaps"] = swaps

    # 2. triangulation of both (repaired) views; the detector's reprojection error per view
    ca, cb = rep[a].confidence[:T], rep[b].confidence[:T]
    ua, ub = rep[a].uv[:T].copy(), rep[b].uv[:T].copy()
    weak = (ca < MIN_CONFIDENCE) | (cb < MIN_CONFIDENCE)
    ua[weak], ub[weak] = np.nan, np.nan
    X = triangulate(cams[a], cams[b], ua, ub)  # (T, 33, 3)
    tri = keypoints_from_landmarks(names, X)
    det_rows: dict[str, Any] = {}
    pooled: dict[str, list[np.ndarray]] = {v: [] for v in views}
    for kp, Xk in tri.items():
        det_rows[kp] = {}
        for v in views:
            uv, conf = rep[v].keypoint(kp)
            err = np.linalg.norm(cams[v].project(Xk) - uv[:T], axis=1)
            det_rows[kp][f"px_{v}"] = _stats(err, np.arange(T))
            pooled[v].append(err)
    det_rows["overall"] = {f"px_{v}": _stats(np.concatenate(e), np.tile(np.arange(T), len(e)))
                           for v, e in pooled.items()}
    res["detector"] = det_rows

    # 3. MediaPipe's world landmarks of each view as a peer, scored in the other view
    frames = np.arange(T)
    for v in views:
        if rep[v].world is None:
            continue
        placed = place_world_landmarks(cams[v], rep[v].world[:T], rep[v].uv[:T], rep[v].confidence[:T])
        kps = keypoints_from_landmarks(names, placed)
        o = b if v == a else a
        res[f"mediapipe_world_{v}"] = score_track(kps, frames, cams[o], rep[o], tri)
    if result is not None:
        if result_view not in cams:
            raise ClipError(f"--result-view must be one of {list(views)}, got {result_view!r}")
        res[f"humim_{result_view}"] = score_result(result, result_view, cams, rep, tri)
    if track:
        runs = track_views(data, out, views, track, particles, {c: TRACK_CONFIGS[c] for c in configs})
        for name, per_view in runs.items():
            for v, folders in per_view.items():
                rows = [score_result(f, v, cams, rep, tri) for f in folders]
                med = _median_rows(rows)
                med["overall"]["seeds"] = [{k: r["overall"][k]["median"] for k in ("px_other_view", "mm_3d")}
                                           for r in rows]
                med["overall"]["frames_per_second"] = [
                    round(json.loads((f / "summary.json").read_text())["frames_per_second"], 1) for f in folders]
                res[f"humim_{name}_{v}"] = med
    return res


#: humim's own configurations tracked by ``--track``: name -> track_clip options, ``settings``
#: (TrackerSettings fields) and ``keypoints`` (KeypointParams fields). Each but the first turns one use of
#: the detections off, to measure its effect (the detections themselves are needed: without init.json
#: the first pose is found from them).
TRACK_CONFIGS: dict[str, dict[str, Any]] = {
    "default": {},  # what `humim track <view>.mp4 --camera Calib.qca.txt:<view>` does
    "model_body": {"body": "model"},  # the URDF's own body, not fitted
    "no_keypoint_term": {"keypoints": {"alpha": 0.0}},  # the 2-D keypoints out of the likelihood
    "directions": {"keypoints": {"alpha_direction": 2.0}},  # the detector's 3-D arm directions in (off by default)
    "no_keypoint_jumps": {"settings": {"keypoint_fraction": 0.0}},  # no proposals on the detected rays
}


def _print(res: dict[str, Any]) -> None:
    a, b = res["views"]
    print(f"\nreal footage {res['data']}: views {a}, {b}, {res['frames']} frames; "
          f"detector ms/frame (incl. decoding): {res['detect_ms_per_frame'] or 'cached'}")
    for v, row in res["swaps"].items():
        fr = row["frames"]
        print(f"swaps repaired in {v}: {len(fr)} frames {fr if len(fr) < 40 else str(fr[:40])[:-1] + ', ...]'}")
        for name, d in row.items():
            if name != "frames":
                print(f"  {name:15s} off the other view's epipolar lines: {d['raw_px']:7.1f} px as detected, "
                      f"{d['repaired_px']:6.1f} px repaired")
    print(f"\n{'keypoint':15s} | detector vs triangulation [px]  | " + " | ".join(
        f"MediaPipe world {v} -> {b if v == a else a} [px] / 3-D [mm] (first20 -> last20)"
        for v in (a, b) if f"mediapipe_world_{v}" in res))
    for kp in [*KEYPOINTS, "overall"]:
        cells = []
        d = res["detector"].get(kp)
        cells.append(f"{a} {d[f'px_{a}']['median']:5.1f}  {b} {d[f'px_{b}']['median']:5.1f}" if d else " " * 20)
        for v in (a, b):
            m = res.get(f"mediapipe_world_{v}", {}).get(kp)
            if m:
                px, mm = m["px_other_view"], m["mm_3d"]
                cells.append(f"{px['median']:6.1f} px / {mm['median']:6.1f} mm "
                             f"({px['first20']} -> {px['last20']} px, {mm['first20']} -> {mm['last20']} mm)")
        print(f"{kp:15s} | {cells[0]:30s} | " + " | ".join(cells[1:]))
    for key in res:
        if key.startswith("humim_"):
            rows = res[key]
            o = rows["overall"]
            print(f"\n{key}: overall {o['px_other_view']['median']} px in the other view "
                  f"(first20 {o['px_other_view']['first20']} -> last20 {o['px_other_view']['last20']}), "
                  f"{o['mm_3d']['median']} mm 3-D (first20 {o['mm_3d']['first20']} -> last20 {o['mm_3d']['last20']})"
                  + (f"; per seed {o['seeds']}, {o.get('frames_per_second')} frames/s" if "seeds" in o else ""))
            print("  " + ", ".join(f"{kp} {m['px_other_view']['median']} px / {m['mm_3d']['median']} mm"
                                   for kp, m in rows.items() if kp != "overall"))


def _configs(text: str) -> tuple[str, ...]:
    from humim.exceptions import HumimError

    names = tuple(c.strip() for c in text.split(",") if c.strip())
    bad = [c for c in names if c not in TRACK_CONFIGS]
    if bad:
        raise HumimError(f"--configs: unknown {bad}; known: {', '.join(TRACK_CONFIGS)}")
    return names


def main(argv: list[str] | None = None) -> int:
    """Entry point (``humim bench real``)."""
    p = argparse.ArgumentParser(prog="humim bench real", description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, default=None,
                   help="folder with Calib.qca.txt and <view>.mp4 (default: $HUMIM_REAL_DATA, else "
                        "data/real/pose2sim_demo in the source tree)")
    p.add_argument("--views", default="cam01,cam02", help="the two cameras (default cam01,cam02)")
    p.add_argument("--out", type=Path, default=ROOT / "runs" / "real", help="cache of the detections per view")
    p.add_argument("--redetect", action="store_true", help="run the detector again even when cached")
    p.add_argument("--result", type=Path, default=None, help="a humim result folder tracked on one view")
    p.add_argument("--result-view", default=None, help="the view --result was tracked on")
    p.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "results" / "real.json")
    p.add_argument("--track", type=int, default=2, metavar="SEEDS",
                   help="track each view with humim (its default set-up and without detections), this many seeds "
                        "(0: only the detector's rows; default 2)")
    p.add_argument("--particles", type=int, default=25, help="particles of humim's runs (default 25)")
    p.add_argument("--configs", default=",".join(TRACK_CONFIGS),
                   help=f"humim's configurations to track (default all: {', '.join(TRACK_CONFIGS)})")
    args = p.parse_args(argv)
    from benchmarks._common import run_record
    from humim.exceptions import HumimError

    data = args.data
    if data is None:
        env = os.environ.get("HUMIM_REAL_DATA")
        data = Path(env) if env else ROOT / "data" / "real" / "pose2sim_demo"
        if not data.is_dir():
            print(f"humim bench real: skipped: no data at {data} (give --data DIR or set HUMIM_REAL_DATA: a folder "
                  "with Calib.qca.txt and cam01.mp4, cam02.mp4, e.g. Pose2Sim's Demo_SinglePerson)")
            return 0
    views = tuple(v.strip() for v in args.views.split(","))
    if len(views) != 2:
        raise HumimError(f"--views needs two camera names, got {args.views!r}")
    for f in [data / "Calib.qca.txt", *(data / f"{v}.mp4" for v in views)]:
        if not f.is_file():
            raise HumimError(f"humim bench real: {f} not found (--data must hold Calib.qca.txt and "
                             f"{', '.join(v + '.mp4' for v in views)})")
    res = run(data, args.out, views, redetect=args.redetect, result=args.result, result_view=args.result_view,
              track=args.track, particles=args.particles, configs=_configs(args.configs))
    _print(res)
    res["measured"] = run_record("real", argv)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(res, indent=1))
        print(f"\n-> {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
