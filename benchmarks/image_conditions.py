"""Tracking under the image conditions of real cameras and scenes: perturbed copies of one clip.

Run ``python benchmarks/image_conditions.py`` (or ``humim bench image_conditions``). Renders one
synthetic clip (the routine, 640x480, ``--seconds`` long), makes copies whose frames and/or
background.png are perturbed as a webcam or a room would (exposure and colour differences between
background.png and the video, flicker, compression, noise, blur, camera shake, things in the scene
that background.png lacks, the person's shadow, a moved camera, a dim room, clothes of the
background's colour), and tracks each with EE-25 (``--seeds`` seeds) three ways: from the exact
init.json, and from init.json with ``--init-noise`` rad of Gaussian noise on every joint (as
``benchmarks/init_robustness.py``, one draw) with the default initial-pose refinement and without
it. Prints per condition the medians over seeds of the mean 3-D error over all keypoints (mm) and
of the mean 2-D error (px), how often the refinement was applied, and frame 0's silhouette
mismatch 1 - Dice at the exact pose (the tracker warns above 0.3). The copies are lossless PNG
frames, so the clean copy reproduces the clip. ``--jobs 2`` runs two tracks at once. Writes
``benchmarks/results/image_conditions.json``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks._common import run_jobs, run_record  # noqa: E402
from benchmarks.init_robustness import perturbed_copy as noisy_init_copy  # noqa: E402
from humim.exceptions import HumimWarning  # noqa: E402
from humim.io import VideoWriter, find_video, load_truth, open_video  # noqa: E402
from humim.metrics import evaluate  # noqa: E402
from humim.pipeline import track_clip  # noqa: E402
from humim.synth import SynthSettings, make_clip  # noqa: E402
from humim.trackers import InitRefinement, TrackerSettings  # noqa: E402

Frames = np.ndarray  # (T, H, W, 3) uint8 BGR
#: A perturbation: (frames, background, silhouettes (T, H, W) bool) -> (frames, background or None).
Perturbation = Callable[[Frames, np.ndarray, np.ndarray], tuple[Frames, np.ndarray | None]]


def _u8(x: np.ndarray) -> np.ndarray:
    return np.clip(np.asarray(x, dtype=np.float32) + 0.5, 0, 255).astype(np.uint8)


def _each(fn: Callable[[np.ndarray, int], np.ndarray], on_background: bool = False) -> Perturbation:
    """Apply ``fn(frame, index)`` to every frame (and to background.png as frame 0 if asked)."""
    def p(F: Frames, bg: np.ndarray, S: np.ndarray) -> tuple[Frames, np.ndarray]:
        return np.stack([fn(f, i) for i, f in enumerate(F)]), (fn(bg, 0) if on_background else bg)
    return p


def _background_only(fn: Callable[[np.ndarray], np.ndarray]) -> Perturbation:
    return lambda F, bg, S: (F, fn(bg))


def _jpeg(q: int) -> Callable[[np.ndarray, int], np.ndarray]:
    return lambda f, i: cv2.imdecode(cv2.imencode(".jpg", f, [cv2.IMWRITE_JPEG_QUALITY, q])[1], cv2.IMREAD_COLOR)


def _noise(sigma: float) -> Callable[[np.ndarray, int], np.ndarray]:
    rng = np.random.default_rng(123)
    return lambda f, i: _u8(f + rng.normal(0.0, sigma, f.shape))


def _shake(a: int) -> Callable[[np.ndarray, int], np.ndarray]:
    rng = np.random.default_rng(7)
    shifts = rng.integers(-a, a + 1, size=(100_000, 2))

    def fn(f: np.ndarray, i: int) -> np.ndarray:
        M = np.float32([[1, 0, shifts[i, 0]], [0, 1, shifts[i, 1]]])
        return cv2.warpAffine(f, M, (f.shape[1], f.shape[0]), borderMode=cv2.BORDER_REPLICATE)
    return fn


def _paste_behind(F: Frames, S: np.ndarray, box: tuple[int, int, int, int], colour: tuple[int, int, int],
                  frames: range | None = None, moving: bool = False) -> Frames:
    """A box of ``colour`` behind the person (pixels of the silhouette keep the person)."""
    out = F.copy()
    T, H, W = S.shape
    x0, y0, w, h = box
    for i in frames or range(T):
        if moving:  # a thing crossing the background
            x0 = int(20 + (W - 40 - w) * (0.5 - 0.5 * np.cos(2 * np.pi * i / T)))
        xs, ys = slice(max(x0, 0), min(x0 + w, W)), slice(max(y0, 0), min(y0 + h, H))
        patch = out[i, ys, xs]
        patch[~S[i, ys, xs]] = colour
    return out


def _body_box(S: np.ndarray) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) [px] of the person in frame 0."""
    ys, xs = np.nonzero(S[0])
    return int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max())


def _object_beside_arm(F: Frames, bg: np.ndarray, S: np.ndarray) -> tuple[Frames, np.ndarray]:
    x0, y0, x1, y1 = _body_box(S)
    w, h = (x1 - x0) // 4, (y1 - y0) // 3
    return _paste_behind(F, S, (x0 - w // 2, (y0 + y1) // 2 - h // 4, w, h), (40, 160, 40)), bg


def _moving_object(F: Frames, bg: np.ndarray, S: np.ndarray) -> tuple[Frames, np.ndarray]:
    return _paste_behind(F, S, (0, 60, 40, 40), (30, 30, 200), moving=True), bg


def _occluder(F: Frames, bg: np.ndarray, S: np.ndarray) -> tuple[Frames, np.ndarray]:
    x0, y0, x1, y1 = _body_box(S)
    out = F.copy()
    T = len(F)
    for i in range(T // 2 - 5, T // 2 + 5):  # a box in front of the trunk for 10 frames
        cv2.rectangle(out[i], ((x0 + x1) // 2 - (x1 - x0) // 4, (y0 + y1) // 2), ((x0 + x1) // 2 + (x1 - x0) // 4,
                      (y0 + y1) // 2 + (y1 - y0) // 4), (90, 110, 130), -1)
    return out, bg


def _shadow(dx: int, dy: int, k: float) -> Perturbation:
    """The person's shadow on the wall: the silhouette shifted, blurred, darkening the background only."""
    def p(F: Frames, bg: np.ndarray, S: np.ndarray) -> tuple[Frames, np.ndarray]:
        H, W = S.shape[1:]
        M = np.float32([[1, 0, dx], [0, 1, dy]])
        out = []
        for f, s in zip(F, S, strict=True):
            m = cv2.GaussianBlur(cv2.warpAffine(s.astype(np.float32), M, (W, H)), (0, 0), 6) * (1 - s)
            out.append(_u8(f * (1 - (1 - k) * m[..., None])))
        return np.stack(out), bg
    return p


def _low_contrast(a: float) -> Perturbation:
    """The person blended by ``a`` toward the background behind them (clothes of the wall's colour)."""
    def p(F: Frames, bg: np.ndarray, S: np.ndarray) -> tuple[Frames, np.ndarray]:
        b = bg.astype(np.float32)
        out = []
        for f, s in zip(F, S, strict=True):
            ff = f.astype(np.float32)
            r = np.median((ff[~s] + 1) / (b[~s] + 1), axis=0)  # this frame's exposure against background.png
            out.append(_u8(np.where(s[..., None], (1 - a) * ff + a * b * r, ff)))
        return np.stack(out), bg
    return p


def _gain(g: float | list[float]) -> Callable[[np.ndarray, int], np.ndarray]:
    gg = np.asarray(g, np.float32)
    return lambda f, i: _u8(f * gg)


#: name -> perturbation; background.png is left as rendered unless the name says otherwise.
CONDITIONS: dict[str, Perturbation] = {
    "clean (lossless copy)": lambda F, bg, S: (F, bg),
    "video 0.8x as bright as background.png": _each(_gain(0.8)),
    "colour cast (B x1.3, R x0.7)": _each(_gain([1.3, 1.0, 0.7])),
    "flicker +-10 %": _each(lambda f, i: _u8(f * (1.0 + 0.1 * np.cos(np.pi * i + 0.3 * np.sin(0.2 * i))))),
    "JPEG quality 20": _each(_jpeg(20)),
    "noise sigma 15": _each(_noise(15.0)),
    "blur sigma 4": _each(lambda f, i: cv2.GaussianBlur(f, (0, 0), 4.0)),
    "camera shake +-3 px": _each(_shake(3)),
    "a thing moving in the background": _moving_object,
    "occluder over the trunk, 10 frames": _occluder,
    "object beside the arm, not in background.png": _object_beside_arm,
    "shadow on the wall (x0.6)": _shadow(35, 10, 0.6),
    "shadow on the wall (x0.4)": _shadow(35, 10, 0.4),
    "background.png 2.5x darker": _background_only(lambda b: _u8(b * 0.4)),
    "background.png from a camera moved 6 px": _background_only(
        lambda b: cv2.warpAffine(b, np.float32([[1, 0, 6], [0, 1, 3]]), (b.shape[1], b.shape[0]),
                                 borderMode=cv2.BORDER_REPLICATE)),
    "dim room (video and background.png x0.35)": _each(_gain(0.35), on_background=True),
    "clothes 75 % toward the background": _low_contrast(0.75),
}


def perturbed_copy(clip: Path, out: Path, name: str) -> Path:
    """``clip`` with frames and background.png perturbed by CONDITIONS[name], as a lossless frames/ clip."""
    with open_video(find_video(clip)) as r:
        F = r.read_all()
    bg = cv2.imread(str(clip / "background.png"), cv2.IMREAD_COLOR)
    truth = load_truth(clip / "truth.npz")
    S = np.stack([truth.silhouette(i) for i in range(len(F))])
    F2, bg2 = CONDITIONS[name](F, bg, S)
    out.mkdir(parents=True)
    for f in ("scene.json", "init.json", "truth.npz"):
        shutil.copy(clip / f, out / f)
    with VideoWriter(out / "frames", 15.0, (F.shape[2], F.shape[1])) as w:
        for f in F2:
            w.write(f)
    if bg2 is not None:
        cv2.imwrite(str(out / "background.png"), bg2)
    return out


MODES = ("exact init.json", "noisy init.json, refined", "noisy init.json, as given")


def _run(job: tuple[str, int, str, Path, Path]) -> dict:
    name, seed, mode, clip, out = job
    refine = mode != MODES[2]
    settings = TrackerSettings(seed=seed, init_refinement=InitRefinement() if refine else InitRefinement(iterations=0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", HumimWarning)  # the poor-mask warning: recorded in summary.json
        summary = track_clip(clip, out, settings=settings, progress=False)
    m = evaluate(out, clip)
    s = json.loads((out / "summary.json").read_text())
    return {"condition": name, "seed": seed, "mode": mode, "error_mm": m.mean_3d_error_mm,
            "error_mm_head_hands_elbows": m.mean_3d_error_mm_head_hands_elbows, "error_px": m.mean_2d_error_px,
            "frames_per_second": summary.frames_per_second, "mask_warning": bool(s.get("mask_note")),
            "refined": bool((s.get("init_refinement") or {}).get("applied")),
            "mismatch": (s.get("init_refinement") or {}).get("silhouette_mismatch_before")}


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; returns an exit code."""
    p = argparse.ArgumentParser(prog="benchmarks/image_conditions.py", description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=6.0, help="length of the clip [s]")
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--init-noise", type=float, default=0.1, help="noise on init.json's joints [rad]")
    p.add_argument("--jobs", type=int, default=1, help="tracks run at once")
    p.add_argument("--only", default=None, help="comma-separated substrings of condition names")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "image_conditions.json")
    a = p.parse_args(argv)
    names = [n for n in CONDITIONS if a.only is None or any(s.strip() in n for s in a.only.split(","))]
    if not names:
        p.error(f"--only {a.only!r} matches no condition; conditions: {'; '.join(CONDITIONS)}")
    with tempfile.TemporaryDirectory(prefix="humim-imgcond-") as tmp:
        work = Path(tmp)
        base = make_clip(work / "base", SynthSettings(seconds=a.seconds, seed=1), progress=False)
        clips = {n: perturbed_copy(base, work / f"c{i}", n) for i, n in enumerate(names)}
        noisy = {n: noisy_init_copy(c, work / f"n{i}", a.init_noise, 0) for i, (n, c) in enumerate(clips.items())}
        jobs = [(n, s, m, (clips if m == MODES[0] else noisy)[n], work / f"r{i}-{s}-{k}")
                for i, n in enumerate(names) for k, m in enumerate(MODES) for s in range(a.seeds)]
        rows = run_jobs(_run, jobs, a.jobs)
    print(f"\nEE-25, {a.seconds:g} s routine clip, medians over {a.seeds} seeds; 3-D error over all keypoints (mm) / "
          f"2-D (px); noisy init.json: {a.init_noise:g} rad per joint\n")
    print(f"| condition | frame 0: 1 - Dice | {' | '.join(MODES)} | refined (of runs) |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    table = []
    for n in names:
        cells = {}
        for m in MODES:
            rs = [x for x in rows if x["condition"] == n and x["mode"] == m]
            cells[m] = [statistics.median(x["error_mm"] for x in rs), statistics.median(x["error_px"] for x in rs)]
        exact = [x for x in rows if x["condition"] == n and x["mode"] == MODES[0]]
        mismatch = statistics.median(x["mismatch"] for x in exact)
        refined = [x["refined"] for x in rows if x["condition"] == n and x["mode"] == MODES[1]]
        table.append({"condition": n, "mismatch": mismatch, **cells, "noisy_refined": sum(refined)})
        print(f"| {n} | {mismatch:.2f} | " + " | ".join(f"{cells[m][0]:.1f} / {cells[m][1]:.1f}" for m in MODES)
              + f" | {sum(refined)}/{len(refined)} |")
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps({"table": table, "runs": rows, "seconds": a.seconds, "seeds": a.seeds,
                                 "init_noise": a.init_noise, "measured": run_record("image_conditions", argv)},
                                indent=2))
    print(f"wrote {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
