"""Batched IK (IKSolver.solve_batch) against the per-problem solver and independent references.

The batch takes other iterates than the per-problem loop (no chord steps, lockstep rounds), so the
comparison is on what a solve promises: every goal within tolerance (checked by the skeleton's own
forward kinematics), joints within limits, the same success, and the same q where the problem has
one solution (a closed form, or goals on every body frame). Budget: a few seconds.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from helpers import assert_close, urdf
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from humim.exceptions import InvalidParameter, ShapeError
from humim.ik import IKBatchResult, IKOptions, IKSolver, LineGoal, OrientationGoal, PositionGoal, PostureGoal
from humim.skeleton import Skeleton

TOL = 1e-3  # m: every position goal
EE = ["head", "left_hand", "right_hand"]
LEGS = [f"{s}_{j}" for s in ("left", "right") for j in ("hip_flex", "hip_abd", "hip_rot", "knee", "ankle", "subtalar")]


def _tracker_problems(sk: Skeleton, rng: np.random.Generator, n: int, noise: float, posture: float = 1e-2):
    """The tracker's call: head and hands to FK of random poses, posture toward a noisy start."""
    Q = sk.random(rng, n)
    starts = sk.clamp(Q + rng.normal(0, noise, Q.shape))
    goals = [[*(PositionGoal(f, p) for f, p in zip(EE, sk.frame_positions(q, EE), strict=True)),
              PostureGoal(q0, posture)] for q, q0 in zip(Q, starts, strict=True)]
    return goals, starts


def _max_goal_error(sk: Skeleton, q: np.ndarray, goals) -> float:
    """Largest position-goal error [m] by the skeleton's forward kinematics."""
    pos = [g for g in goals if isinstance(g, PositionGoal)]
    P = sk.frame_positions(q, [g.frame for g in pos])
    return float(np.max(np.linalg.norm(P - np.array([g.target for g in pos]), axis=1)))


def _check(sk: Skeleton, res: IKBatchResult, goals) -> None:
    assert isinstance(res, IKBatchResult) and len(res) == len(goals)
    assert res.q.shape == (len(goals), sk.nq) and not res.q.flags.writeable
    for i, r in enumerate(res):
        assert np.array_equal(res.q[i], r.q)
        assert np.all(np.isfinite(r.q)) and sk.within_limits(r.q, 0.0)
        assert r.success == (r.status == "converged")
        assert len(r.errors) == len(goals[i]) and all(math.isfinite(e) for e in r.errors)


@pytest.mark.parametrize("noise", [0.05, 0.3])
def test_batch_meets_the_goals_the_per_problem_solver_meets(upper_body, rng, noise):
    goals, starts = _tracker_problems(upper_body, rng, 40, noise)
    solver = IKSolver(upper_body, options=IKOptions(max_iterations=30, restarts=0))
    res = solver.solve_batch(goals, starts)
    _check(upper_body, res, goals)
    single = [solver.solve(g, q0) for g, q0 in zip(goals, starts, strict=True)]
    assert [r.success for r in res] == [r.success for r in single]
    assert res.success.mean() >= 0.9
    for i, r in enumerate(res):
        if r.success:
            assert _max_goal_error(upper_body, r.q, goals[i]) <= TOL
            assert max(r.errors[:3]) == pytest.approx(_max_goal_error(upper_body, r.q, goals[i]), abs=1e-12)
        # the cost is the objective with the goals' own weights
        e = upper_body.frame_positions(r.q, EE) - [g.target for g in goals[i][:3]]
        w_obj = float(np.sum(e * e) + 1e-2 * np.sum((r.q - starts[i]) ** 2))
        assert r.cost == pytest.approx(w_obj, rel=1e-9)
        assert r.errors[3] == pytest.approx(math.sqrt(np.mean((r.q - starts[i]) ** 2)), rel=1e-12)


def test_batch_of_one_structure_equals_closed_form(rng):
    """A unique solution (planar arm, elbow branch of the start): batch and per-problem give the closed form."""
    sk = Skeleton.from_urdf(urdf("planar_2link.urdf"))
    L1, L2 = 0.5, 0.3
    z = sk.frame_positions(np.zeros(2), ["tip"])[0, 2]
    goals, truth = [], []
    for _ in range(8):
        r_t, phi = rng.uniform(0.3, 0.75), rng.uniform(-1.5, 2.5)
        x, y = r_t * math.cos(phi), r_t * math.sin(phi)
        t2 = math.acos((x * x + y * y - L1 * L1 - L2 * L2) / (2 * L1 * L2))
        t1 = math.atan2(y, x) - math.atan2(L2 * math.sin(t2), L1 + L2 * math.cos(t2))
        goals.append([PositionGoal("tip", [x, y, z])])
        truth.append([t1, t2])
    solver = IKSolver(sk, options=IKOptions(tol=1e-10, max_iterations=200))
    res = solver.solve_batch(goals, np.tile([0.0, 1.5], (8, 1)))
    _check(sk, res, goals)
    assert res.success.all()
    assert_close(res.q, np.array(truth), 1e-6, "batch against the closed form")


def test_batch_q_equals_per_problem_q_where_the_goals_fix_every_joint(rng):
    """Goals on every body frame pin every joint (full-rank stacked Jacobian) once the rotations about the
    forearms' and the neck's own axes are locked: both solvers find the truth."""
    from humim.skeleton import DEFAULT_URDF

    sk = Skeleton.from_urdf(DEFAULT_URDF, locked_joints=["left_forearm_rotation", "right_forearm_rotation",
                                                         "neck_rotation"])
    frames = [f.name for f in sk.model.frames if f.type == pin.FrameType.BODY and f.parentJoint > 0]
    solver = IKSolver(sk, options=IKOptions(tol=1e-9, max_iterations=100, restarts=0))
    Q = sk.random(rng, 8)
    starts = sk.clamp(Q + rng.normal(0, 0.03, Q.shape))
    goals = []
    for q in Q:
        _, J = solver.residual([PositionGoal(f, np.zeros(3)) for f in frames], q)
        assert np.linalg.matrix_rank(J, tol=1e-6) == sk.nq  # the goals determine q locally
        goals.append([PositionGoal(f, p) for f, p in zip(frames, sk.frame_positions(q, frames), strict=True)])
    res = solver.solve_batch(goals, starts)
    single = np.array([solver.solve(g, q0).q for g, q0 in zip(goals, starts, strict=True)])
    assert res.success.all()
    assert_close(res.q, Q, 1e-6, "batch against the truth")
    assert_close(res.q, single, 1e-6, "batch against the per-problem solver")


def test_mixed_structures_weights_and_kinds(upper_body, rng):
    """Problems of several goal structures, weights per problem, a line goal and an orientation goal."""
    sk = upper_body
    Q = sk.random(rng, 24)
    starts = sk.clamp(Q + rng.normal(0, 0.05, Q.shape))
    cam = np.array([2.5, 0.0, 1.2])
    A = rng.normal(size=(3, 3))
    weights = [1.0, 3.0, np.array([1.0, 0.2, 2.0]), A @ A.T + 0.1 * np.eye(3)]
    goals = []
    for i, q in enumerate(Q):
        P = sk.frame_positions(q, EE)
        kind = i % 3
        if kind == 0:  # positions with weights that differ from problem to problem
            g = [PositionGoal(f, P[k], weight=weights[(i + k) % 4]) for k, f in enumerate(EE)]
        elif kind == 1:  # a hand on a camera ray (the tracker's re-lift)
            g = [PositionGoal("head", P[0]), LineGoal("left_hand", cam, P[1] - cam), PositionGoal("right_hand", P[2])]
        else:  # an orientation goal: solved one by one
            M = sk.frame_placement(q, "right_hand")
            g = [PositionGoal("right_hand", M[:3, 3]), OrientationGoal("right_hand", M[:3, :3])]
        g.append(PostureGoal(starts[i], 1e-3))
        goals.append(g)
    solver = IKSolver(sk, options=IKOptions(max_iterations=60, restarts=2, time_budget=60.0))
    res = solver.solve_batch(goals, starts)
    _check(sk, res, goals)
    for i, r in enumerate(res):
        assert r.success, (i, r.status, r.errors)
        assert r.kinds == tuple(("position", "line", "orientation", "posture")[
            ["PositionGoal", "LineGoal", "OrientationGoal", "PostureGoal"].index(type(g).__name__)] for g in goals[i])
        assert _max_goal_error(sk, r.q, goals[i]) <= TOL
        for g, err in zip(goals[i], r.errors, strict=True):
            if isinstance(g, LineGoal):  # distance of the hand to the ray, by FK
                h = sk.frame_positions(r.q, [g.frame])[0] - g.origin
                dist = np.linalg.norm(h - (h @ g.direction) * g.direction)
                assert err == pytest.approx(dist, abs=1e-12) and dist <= TOL


def test_cold_batch_with_restarts_succeeds_like_the_per_problem_solver(upper_body, rng):
    goals, _ = _tracker_problems(upper_body, rng, 30, 0.0, posture=0.0)
    goals = [g[:3] for g in goals]  # no posture goal: the benchmark's cold problems
    solver = IKSolver(upper_body)
    res = solver.solve_batch(goals)  # from the rest pose
    _check(upper_body, res, goals)
    single = [solver.solve(g) for g in goals]
    assert res.success.all() and all(r.success for r in single)
    assert all(_max_goal_error(upper_body, r.q, g) <= TOL for r, g in zip(res, goals, strict=True))


def test_unreachable_targets_get_a_best_effort_as_good_as_per_problem(upper_body, rng):
    sk = upper_body
    goals = []
    for q in sk.random(rng, 12):
        P = sk.frame_positions(q, [*EE, "left_shoulder"])
        d = P[1] - P[3]
        T = P[:3].copy()
        T[1] = P[3] + d / np.linalg.norm(d) * (1.0 + 0.05 * rng.random())  # the arm is ~0.75 m long
        goals.append([PositionGoal(f, T[k]) for k, f in enumerate(EE)])
    solver = IKSolver(sk, options=IKOptions(max_iterations=200, restarts=0))
    res = solver.solve_batch(goals, np.tile(sk.rest(), (12, 1)))
    _check(sk, res, goals)
    for r, g in zip(res, goals, strict=True):
        s = solver.solve(g, sk.rest())
        assert not r.success and r.status in ("unreachable", "stalled", "max-iterations")
        assert r.cost <= s.cost * 1.01 + 1e-9, (r.cost, s.cost)


@pytest.mark.parametrize("which", ["continuous", "full_body"])
def test_other_skeletons(which, rng):
    if which == "continuous":
        sk, frames = Skeleton.from_urdf(urdf("continuous.urdf")), ["tip"]
    else:
        sk, frames = Skeleton.from_urdf(urdf("full_body.urdf"), locked_joints=LEGS), EE
    Q = sk.random(rng, 10)
    starts = sk.clamp(Q + rng.normal(0, 0.1, Q.shape))
    starts[~np.isfinite(starts)] = 0.0
    goals = [[PositionGoal(f, p) for f, p in zip(frames, sk.frame_positions(q, frames), strict=True)] for q in Q]
    res = IKSolver(sk).solve_batch(goals, starts)
    _check(sk, res, goals)
    assert res.success.all()
    assert all(_max_goal_error(sk, r.q, g) <= TOL for r, g in zip(res, goals, strict=True))
    assert np.all(np.abs(res.q[:, ~np.isfinite(sk.lower)]) <= math.pi)  # continuous angles wrapped


def test_bad_batches_raise_clear_errors(upper_body):
    solver = IKSolver(upper_body)
    ok = [PositionGoal("head", [0.1, 0.0, 0.9])]
    rest = upper_body.rest()
    with pytest.raises(ShapeError, match=r"q0 must have shape \(2, 24\)"):
        solver.solve_batch([ok, ok], rest)
    bad = np.tile(rest, (2, 1))
    bad[1, 5] = np.nan
    with pytest.raises(InvalidParameter, match=rf"q0\[1\] is not finite at joint '{upper_body.joint_names[5]}'"):
        solver.solve_batch([ok, ok], bad)
    with pytest.raises(InvalidParameter, match=r"goals\[1\]: goal 1 is a str"):
        solver.solve_batch([ok, [ok[0], "head"]])  # type: ignore[list-item]
    with pytest.raises(InvalidParameter, match=r"goals\[0\] must be a sequence of goals"):
        solver.solve_batch([ok[0]])  # type: ignore[list-item]
    with pytest.raises(InvalidParameter, match=r"goals\[0\]: solve\(\) needs at least one goal"):
        solver.solve_batch([[]])
    with pytest.raises(ShapeError, match=r"goals\[3\]: PostureGoal.q_ref must have shape \(24,\)"):
        solver.solve_batch([[*ok, PostureGoal(rest)]] * 3 + [[*ok, PostureGoal(rest[:5])]])
    empty = solver.solve_batch([])
    assert empty.q.shape == (0, upper_body.nq) and len(empty) == 0


_SETTINGS = settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@_SETTINGS
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 12), noise=st.sampled_from([0.02, 0.1, 0.3]))
def test_property_batches_of_reachable_targets_are_reached(upper_body, seed, n, noise):
    rng = np.random.default_rng(seed)
    goals, starts = _tracker_problems(upper_body, rng, n, noise, posture=1e-3)
    res = IKSolver(upper_body, options=IKOptions(time_budget=1.0)).solve_batch(goals, starts)
    _check(upper_body, res, goals)
    assert res.success.all(), [(r.status, r.errors) for r in res if not r.success]


def test_posture_pulls_the_joints_the_goals_leave_free(upper_body, rng):
    """Neck rotation does not move the head point: only the posture goal brings it back to q_ref."""
    sk = upper_body
    k = sk.joint_index("neck_rotation")
    Q = sk.random(rng, 10)
    starts = sk.clamp(Q + rng.normal(0, 0.02, Q.shape))
    starts[:, k] = np.clip(Q[:, k] + 0.5, sk.lower[k], sk.upper[k])
    goals = [[*(PositionGoal(f, p) for f, p in zip(EE, sk.frame_positions(q, EE), strict=True)), PostureGoal(q, 1e-2)]
             for q in Q]
    solver = IKSolver(sk, options=IKOptions(restarts=0))
    res = solver.solve_batch(goals, starts)
    single = np.array([solver.solve(g, q0).q for g, q0 in zip(goals, starts, strict=True)])
    assert res.success.all()
    moved = np.abs(starts[:, k] - Q[:, k]) > 0.2
    assert moved.sum() >= 5
    assert np.all(np.abs(res.q[moved, k] - Q[moved, k]) < 0.05)
    assert np.all(np.abs(single[moved, k] - Q[moved, k]) < 0.05)


class _FlatObservation:
    """An observation model that prefers nothing (the tracker's IK is what is tested here)."""

    def prepare(self, image: np.ndarray) -> object:
        return image

    def log_likelihood(self, image: object, Q: np.ndarray) -> np.ndarray:
        return np.zeros(len(Q))


def test_tracker_solves_through_the_batch_like_one_by_one(upper_body):
    """The end-effector tracker's round of IK solves (goals, warm starts, re-lifts onto camera rays):
    ``batch_ik`` reaches what one solve per particle reaches, within the IK tolerance."""
    from humim.camera import Camera
    from humim.trackers import EndEffectorTracker, TrackerSettings

    sk = upper_body
    cam = Camera.look_at([2.5, 0.0, 1.1], [0.0, 0.0, 0.9])
    q0 = sk.rest()
    trk = EndEffectorTracker(sk, cam, _FlatObservation(), q0, TrackerSettings(n_particles=25))
    rng = np.random.default_rng(4)
    S = trk.pf.state + rng.normal(0, 0.03, trk.pf.state.shape)  # proposals 3 cm around the start
    Qp = trk._jitter_joints(rng, trk.pf.aux["q"], 1.0)
    _, d = cam.ray(cam.project(sk.frame_positions(q0, ["left_hand"]))[0] + [20.0, -10.0])
    problems = [trk._goals(S[i], Qp[i], lift={1: d} if i % 5 == 0 else None) for i in range(25)]
    res = trk.solver.solve_batch([g for g, _ in problems], np.array([q for _, q in problems]))
    single = [trk.solver.solve(g, q) for g, q in problems]
    assert sum(r.success for r in res) >= 12  # head targets moved 3 cm are often beyond the neck's reach
    for (g, _), rb, rs in zip(problems, res, single, strict=True):
        assert sk.within_limits(rb.q, 0.0)
        if rs.success:  # what one solve reaches, the batch reaches
            assert rb.success and _max_goal_error(sk, rb.q, g) <= TOL
        else:  # and where neither meets every goal, its best effort is no worse
            assert rb.cost <= rs.cost * 1.05 + 1e-9
    # the tracker's own round: the same end-effector states with either setting, within the IK tolerance
    Sn = {}
    for batch in (True, False):
        t = EndEffectorTracker(sk, cam, _FlatObservation(), q0, TrackerSettings(n_particles=25, batch_ik=batch))
        _, Sn[batch], _ = t._solve_all(np.random.default_rng(1), S, Qp, [0], t.pf.state)
    ok = np.array([r.success for r in single[1:5] + single[6:10]])  # plain particles (no re-lift)
    err = np.abs(Sn[True] - Sn[False]).reshape(25, -1, 3).max(axis=(1, 2))
    assert np.all(err[[1, 2, 3, 4, 6, 7, 8, 9]][ok] <= 2 * TOL)
