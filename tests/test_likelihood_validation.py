"""Validation of p(I | q) on synthetic clips with exact ground truth (humim.synth).

The clip is rendered by humim.synth (its own ray caster, textures, lighting drift, sensor noise,
mp4 compression) — nothing of the observation model is shared with the renderer except the
skeleton. Perturbations move *every* joint by ±δ (random signs), clamped to the limits.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from humim.exceptions import InvalidParameter
from humim.io import load_clip
from humim.observation import ObservationModel
from humim.synth import SynthSettings, make_clip

DEGREES = (5, 15, 30)
N_DIRECTIONS = 16
FRAMES = (0, 5, 10, 15, 19, 22, 25, 28, 31)
SWEEP_JOINTS = ("left_shoulder_flexion", "left_shoulder_abduction", "left_elbow_flexion",
                "right_shoulder_flexion", "right_shoulder_abduction", "right_elbow_flexion")
#: Sweep tolerances [deg]. At the 160-px working width one pixel is ~1.6 cm at the person's
#: distance, i.e. ~4 deg of elbow flexion for a 25 cm forearm; a limb moving partly along the
#: viewing ray is observed only by foreshortening, so single frames can be off by more:
#: median over frames <= 6 deg, all <= 20 deg.
SWEEP_MEDIAN_TOL = 6.0
SWEEP_MAX_TOL = 20.0
#: A (frame, joint) is swept only if ±5 deg of that joint moves some keypoint's image by at least
#: this many working-resolution pixels: e.g. shoulder flexion with the arm abducted 90 deg swings
#: the arm in depth (the monocular ambiguity), which no image term can resolve.
MIN_OBSERVABLE_PX = 0.75


@pytest.fixture(scope="module")
def clip_data(tmp_path_factory: pytest.TempPathFactory) -> dict:
    folder = make_clip(tmp_path_factory.mktemp("clip") / "routine",
                       SynthSettings(seconds=8, fps=4, width=320, height=240, motion="routine", seed=0),
                       progress=False)
    clip = load_clip(folder)
    with clip.frames() as reader:
        frames = [img for _, img in reader]
    model = ObservationModel.from_clip(folder)
    assert list(clip.truth.joint_names) == model.skeleton.joint_names
    return {"folder": folder, "clip": clip, "frames": frames, "q": clip.truth.q, "model": model}


def _perturbations(model: ObservationModel, q: np.ndarray, deg: float,
                   rng: np.random.Generator) -> np.ndarray:
    sk = model.skeleton
    return sk.clamp(q + math.radians(deg) * rng.choice([-1.0, 1.0], size=(N_DIRECTIONS, sk.nq)))


@pytest.fixture(scope="module")
def perturbation_terms(clip_data: dict) -> dict:
    """(term, deg) -> array (frames, N_DIRECTIONS) of term(truth) - term(perturbed)."""
    m = clip_data["model"]
    rng = np.random.default_rng(11)
    gaps: dict[tuple[str, int], list[np.ndarray]] = {}
    for f in FRAMES:
        prepared = m.prepare(clip_data["frames"][f])
        q = clip_data["q"][f]
        for deg in DEGREES:
            Q = np.vstack([q, _perturbations(m, q, deg, rng)])
            t = m.terms(prepared, Q)
            t["total"] = t["colour"] + t["texture"] + t["background"]
            np.testing.assert_allclose(t["total"], m.log_likelihood(prepared, Q), atol=1e-9)
            for name, v in t.items():
                gaps.setdefault((name, deg), []).append(v[0] - v[1:])
    return {k: np.array(v) for k, v in gaps.items()}


def test_truth_beats_perturbations_and_gap_grows(perturbation_terms: dict) -> None:
    mean_gap = {deg: perturbation_terms["total", deg].mean() for deg in DEGREES}
    assert mean_gap[5] > 0
    assert mean_gap[5] < mean_gap[15] < mean_gap[30], mean_gap
    for deg in DEGREES:
        g = perturbation_terms["total", deg]
        assert np.all(g.mean(axis=1) > 0), (deg, g.mean(axis=1))  # every frame, on average
        assert (g > 0).mean() >= 0.95, (deg, (g > 0).mean())


@pytest.mark.parametrize("term", ["colour", "texture", "background"])
def test_each_term_alone_prefers_truth(perturbation_terms: dict, term: str) -> None:
    for deg in DEGREES:
        g = perturbation_terms[term, deg]
        assert np.all(g.mean(axis=1) > 0), (term, deg, g.mean(axis=1))
        assert (g > 0).mean() >= (0.8 if deg == 5 else 0.9), (term, deg, (g > 0).mean())
    assert perturbation_terms[term, 5].mean() < perturbation_terms[term, 30].mean()


def test_sweep_maximum_near_truth(clip_data: dict) -> None:
    m = clip_data["model"]
    sk = m.skeleton
    cam = m.work_camera
    errors: dict[str, list[float]] = {j: [] for j in SWEEP_JOINTS}
    for f in FRAMES:
        prepared = m.prepare(clip_data["frames"][f])
        q = clip_data["q"][f]
        kp = cam.project(sk.keypoint_positions(q))
        for j in SWEEP_JOINTS:
            i = sk.joint_index(j)
            moved = 0.0
            for s in (-1, 1):
                qs = sk.clamp(q + s * math.radians(5) * np.eye(sk.nq)[i])
                moved = max(moved, float(np.abs(cam.project(sk.keypoint_positions(qs)) - kp).max()))
            if moved < MIN_OBSERVABLE_PX:
                continue
            grid = np.linspace(sk.lower[i], sk.upper[i], 181)  # ~0.8-1.2 deg steps
            Q = np.repeat(q[None], len(grid), axis=0)
            Q[:, i] = grid
            ll = m.log_likelihood(prepared, Q)
            assert np.all(np.isfinite(ll))
            errors[j].append(math.degrees(grid[int(np.argmax(ll))] - q[i]))
    for j, e in errors.items():
        assert len(e) >= 3, (j, "observable in fewer than 3 frames")
        a = np.abs(e)
        assert np.median(a) <= SWEEP_MEDIAN_TOL, (j, np.round(e, 1))
        assert a.max() <= SWEEP_MAX_TOL, (j, np.round(e, 1))


def test_from_clip_equals_manual_construction(clip_data: dict) -> None:
    clip = clip_data["clip"]
    sk = clip.skeleton()
    manual = ObservationModel(sk, clip.camera, clip_data["frames"][0], clip_data["q"][0],
                              background=clip.background)
    Q = clip_data["q"][::7]
    np.testing.assert_allclose(manual.log_likelihood(clip_data["frames"][5], Q),
                               clip_data["model"].log_likelihood(clip_data["frames"][5], Q), atol=1e-9)


def test_from_clip_without_background_png(clip_data: dict, tmp_path: Path) -> None:
    """No background.png: the per-pixel median of the video stands in, and the truth still wins."""
    folder = tmp_path / "nobg"
    shutil.copytree(clip_data["folder"], folder)
    (folder / "background.png").unlink()
    m = ObservationModel.from_clip(folder)
    rng = np.random.default_rng(12)
    for f in (8, 23):
        q = clip_data["q"][f]
        ll = m.log_likelihood(clip_data["frames"][f], np.vstack([q, _perturbations(m, q, 15, rng)]))
        assert (ll[0] > ll[1:]).mean() >= 0.9


def test_distorted_lens_clip(tmp_path: Path) -> None:
    """Barrel distortion: limbs are projected through Camera.project (which distorts), so the
    truth still wins and a shoulder sweep still peaks near the truth."""
    settings = SynthSettings(seconds=1, fps=15, width=320, height=240, motion="routine", seed=1,
                             dist=(-0.3, 0.1, 0.0, 0.0, 0.0))
    folder = make_clip(tmp_path / "dist", settings, progress=False)
    clip = load_clip(folder)
    assert clip.camera.dist is not None
    with clip.frames() as reader:
        frames = [img for _, img in reader]
    m = ObservationModel.from_clip(folder)
    sk = m.skeleton
    rng = np.random.default_rng(13)
    f = len(frames) - 1
    q = clip.truth.q[f]
    ll = m.log_likelihood(frames[f], np.vstack([q, _perturbations(m, q, 5, rng)]))
    assert (ll[0] > ll[1:]).mean() >= 0.9
    i = sk.joint_index("left_shoulder_abduction")
    grid = np.linspace(sk.lower[i], sk.upper[i], 181)
    Q = np.repeat(q[None], len(grid), axis=0)
    Q[:, i] = grid
    err = math.degrees(grid[int(np.argmax(m.log_likelihood(frames[f], Q)))] - q[i])
    assert abs(err) <= SWEEP_MEDIAN_TOL


#: Depth test: a hand moved this far along its camera ray (IK re-solving the arm, the hand's image
#: position unchanged) must score below the truth in at least DEPTH_WIN_MIN of the cases. The
#: only cue is the arm's foreshortening (tens of working-resolution pixels of silhouette). On this
#: clip (36 cases) the capsule-only model with squared per-limb background fractions won 89 %;
#: box outlines + the linear silhouette term win 100 %; 0.95 allows one loss in 36.
DEPTH_OFFSET_M = 0.1
DEPTH_WIN_MIN = 0.95


def test_truth_beats_depth_errors_along_the_camera_ray(clip_data: dict) -> None:
    from humim.ik import IKOptions, IKSolver, PositionGoal, PostureGoal

    m = clip_data["model"]
    sk = m.skeleton
    cam = clip_data["clip"].camera
    solver = IKSolver(sk, options=IKOptions(max_iterations=100))
    roles = [sk.end_effectors[r] for r in ("head", "left_hand", "right_hand")]
    wins, gaps = [], []
    for f in FRAMES:
        q = clip_data["q"][f]
        g = sk.frame_positions(q, roles)
        Q = [q]
        for k in (1, 2):
            ray = (g[k] - cam.center) / np.linalg.norm(g[k] - cam.center)
            for s in (-1.0, 1.0):
                t = g.copy()
                t[k] = t[k] + s * DEPTH_OFFSET_M * ray
                goals = [PositionGoal(fr, t[i]) for i, fr in enumerate(roles)] + [PostureGoal(q, 1e-3)]
                Q.append(solver.solve(goals, q).q)
        ll = m.log_likelihood(clip_data["frames"][f], np.array(Q))
        wins.extend(ll[0] > ll[1:])
        gaps.extend(ll[0] - ll[1:])
    assert np.mean(wins) >= DEPTH_WIN_MIN, (np.mean(wins), np.round(gaps, 2))
    assert np.median(gaps) > 0


def test_colour_blobs_find_the_hands(clip_data: dict) -> None:
    """Hand-coloured blobs (the data-driven proposals of the end-effector tracker) sit on the true hands.

    In at least 90 % of the (frame, hand) pairs of an 8 s routine clip (a hand can be hidden behind
    the body or the other hand), some blob lies within 6 px (320x240 image; one working pixel is
    2 px) of the true hand; at most 6 blobs are returned, best first.
    """
    m, clip = clip_data["model"], clip_data["clip"]
    sk = m.skeleton
    hands = [i for i, lb in enumerate(sk.limbs) if lb.name in ("left_hand_link", "right_hand_link")]
    names = clip.truth.keypoint_names
    found = total = 0
    for f, img in enumerate(clip_data["frames"]):
        uv, score = m.colour_blobs(img, hands, max_blobs=6)
        assert uv.shape == (len(score), 2) and len(score) <= 6
        assert np.all(np.diff(score) <= 0)
        for hand in ("left_hand", "right_hand"):
            p = clip.camera.project(clip.truth.keypoints[f, names.index(hand)][None])[0]
            total += 1
            found += bool(len(uv)) and float(np.min(np.linalg.norm(uv - p, axis=1))) < 6.0
    assert found >= 0.9 * total, f"hands found in {found} of {total} frame-hands"
    with pytest.raises(InvalidParameter, match="limb indices"):
        m.colour_blobs(clip_data["frames"][0], [len(sk.limbs)])
