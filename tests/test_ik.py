"""IK tests: closed forms, finite-difference goal Jacobians, limits, statuses, bad inputs, properties.

Budget: a few seconds (hypothesis examples kept modest).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest
from helpers import FD_TOL, assert_close, fd_jacobian, urdf
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from humim.exceptions import InvalidFrame, InvalidParameter, ShapeError
from humim.ik import (
    IKOptions,
    IKResult,
    IKSolver,
    LineGoal,
    OrientationGoal,
    PositionGoal,
    PostureGoal,
    solve_ik,
)
from humim.skeleton import Skeleton

TOL = 1e-3  # m: the success threshold of the issue
ANGLE_TOL = math.radians(1.0)
CLOSED_FORM_TOL = 1e-6  # rad: solving to 1e-10 m on a 0.8 m arm pins the angles far below this
EE = ["head", "left_hand", "right_hand"]
L1, L2 = 0.5, 0.3  # planar_2link.urdf


def _goals(sk: Skeleton, q: np.ndarray, frames=EE) -> list[PositionGoal]:
    P = sk.frame_positions(q, frames)
    return [PositionGoal(f, P[k]) for k, f in enumerate(frames)]


def _check_result(sk: Skeleton, r: IKResult) -> None:
    assert r.q.shape == (sk.nq,)
    assert np.all(np.isfinite(r.q))
    assert sk.within_limits(r.q, 0.0), "result outside the joint limits"
    assert r.status in ("converged", "max-iterations", "stalled", "unreachable")
    assert r.success == (r.status == "converged")
    assert all(math.isfinite(e) for e in r.errors)


# ---------------------------------------------------------------------------- closed forms
@pytest.mark.parametrize("method", ["lm", "gradient"])
def test_planar_two_link_closed_form(method, rng):
    sk = Skeleton.from_urdf(urdf("planar_2link.urdf"))
    base_z = sk.frame_positions(np.zeros(2), ["tip"])[0, 2]
    opts = IKOptions(method=method, tol=1e-10, max_iterations=20000)
    for _ in range(4):
        r_t = rng.uniform(0.3, 0.75)
        phi = rng.uniform(-1.5, 2.5)
        x, y = r_t * math.cos(phi), r_t * math.sin(phi)
        # elbow in [0, 3]: the unique solution with sin(theta2) >= 0
        c2 = (x * x + y * y - L1 * L1 - L2 * L2) / (2 * L1 * L2)
        t2 = math.acos(c2)
        t1 = math.atan2(y, x) - math.atan2(L2 * math.sin(t2), L1 + L2 * math.cos(t2))
        assert -3.0 < t1 < 3.0  # the closed-form solution is within the shoulder limits
        r = solve_ik(sk, [PositionGoal("tip", [x, y, base_z])], np.array([0.0, 1.5]), options=opts)
        _check_result(sk, r)
        assert r.success
        assert_close(r.q, [t1, t2], CLOSED_FORM_TOL, f"closed form at ({x:.3f}, {y:.3f})")


def test_planar_unreachable_points_the_arm_at_the_target():
    """Beyond reach the best effort is the straight arm pointing at the target (closed form too)."""
    sk = Skeleton.from_urdf(urdf("planar_2link.urdf"))
    z = sk.frame_positions(np.zeros(2), ["tip"])[0, 2]
    phi = 0.7
    target = [2.0 * math.cos(phi), 2.0 * math.sin(phi), z]
    r = solve_ik(sk, [PositionGoal("tip", target)], np.array([0.0, 1.0]))
    _check_result(sk, r)
    assert not r.success and r.status == "unreachable"
    # the cost is flat near the optimum (it changes by O(dq^2)), so q is pinned only loosely
    assert_close(r.q, [phi, 0.0], 1e-2, "stretched toward the target")
    assert r.errors[0] == pytest.approx(2.0 - (L1 + L2), abs=1e-6)


# ---------------------------------------------------------------------------- goal Jacobians
def _goal_set(sk: Skeleton, q: np.ndarray, rng: np.random.Generator) -> list:
    R = sk.frame_placement(q, "left_hand")[:3, :3]
    A = rng.normal(size=(3, 3))
    W = A @ A.T + 0.1 * np.eye(3)  # a full SPD weight
    p = sk.frame_positions(q, ["right_hand"])[0]
    return [
        PositionGoal("head", rng.normal(size=3), weight=W),
        PositionGoal("neck", rng.normal(size=3), weight=np.array([1.0, 2.0, 0.5])),
        OrientationGoal("left_hand", R @ pin.exp3(0.3 * rng.normal(size=3)), weight=2.0),
        OrientationGoal("right_wrist", pin.exp3(rng.normal(size=3)), form="axes", axes=(0, 1)),
        LineGoal("right_hand", p + np.array([0.5, -1.0, 0.2]), np.array([0.3, 1.0, 0.1])),  # frame in front
        LineGoal("left_elbow", p + np.array([-2.0, 0.0, 0.0]), np.array([-1.0, 0.2, 0.0])),  # frame behind
        PostureGoal(sk.rest(), weight=1e-2),
    ]


def test_goal_jacobians_match_finite_differences(upper_body, rng):
    solver = IKSolver(upper_body)
    for q in upper_body.random(rng, 3):
        goals = _goal_set(upper_body, q, rng)
        e, J = solver.residual(goals, q)
        assert e.shape == (3 + 3 + 3 + 6 + 3 + 3,)
        J_fd = fd_jacobian(lambda x, goals=goals: solver.residual(goals, x)[0], q)
        assert_close(J, J_fd, FD_TOL, "weighted goal Jacobian")


def test_line_goal_residual_is_distance_to_ray(upper_body, rng):
    q = upper_body.random(rng)
    p = upper_body.frame_positions(q, ["left_hand"])[0]
    o, d = np.array([3.0, 0.0, 1.0]), np.array([-1.0, 0.3, 0.1])
    d_unit = d / np.linalg.norm(d)
    e, _ = IKSolver(upper_body).residual([LineGoal("left_hand", o, d)], q)
    v = p - o
    expected = v - max(v @ d_unit, 0.0) * d_unit
    assert_close(e, expected, 1e-12, "line residual")


# ---------------------------------------------------------------------------- solving
def test_reachable_problems_cold_and_warm(upper_body, rng):
    solver = IKSolver(upper_body)
    for q_true in upper_body.random(rng, 20):
        goals = _goals(upper_body, q_true)
        for q0 in (None, upper_body.clamp(q_true + rng.normal(0, 0.05, upper_body.nq))):
            r = solver.solve(goals, q0)
            _check_result(upper_body, r)
            assert r.success, (r.status, r.errors)
            assert max(r.errors) <= TOL
            assert_close(upper_body.frame_positions(r.q, EE), [g.target for g in goals], TOL, "FK of result")


def test_orientation_and_position_goals(upper_body, rng):
    for q_true in upper_body.random(rng, 5):
        M = upper_body.frame_placement(q_true, "right_hand")
        goals = [
            PositionGoal("right_hand", M[:3, 3]),
            OrientationGoal("right_hand", M[:3, :3]),
            PositionGoal("head", upper_body.frame_positions(q_true, ["head"])[0]),
        ]
        q0 = upper_body.clamp(q_true + rng.normal(0, 0.2, upper_body.nq))
        r = solve_ik(upper_body, goals, q0)
        _check_result(upper_body, r)
        assert r.success, (r.status, r.errors)
        assert r.orientation_error <= ANGLE_TOL and r.position_error <= TOL
        R = upper_body.frame_placement(r.q, "right_hand")[:3, :3]
        assert np.linalg.norm(pin.log3(R.T @ M[:3, :3])) <= ANGLE_TOL


def test_two_axis_orientation_form(upper_body, rng):
    q_true = upper_body.random(rng)
    R = upper_body.frame_placement(q_true, "left_hand")[:3, :3]
    r = solve_ik(
        upper_body,
        [OrientationGoal("left_hand", R, form="axes")],
        upper_body.clamp(q_true + rng.normal(0, 0.2, upper_body.nq)),
    )
    assert r.success and r.errors[0] <= ANGLE_TOL


def test_line_goal_puts_the_hand_on_a_camera_ray(upper_body, rng):
    q_true = upper_body.random(rng)
    p = upper_body.frame_positions(q_true, ["left_hand"])[0]
    cam = np.array([2.5, 0.3, 1.2])
    r = solve_ik(upper_body, [LineGoal("left_hand", cam, p - cam), PostureGoal(upper_body.rest(), 1e-4)])
    _check_result(upper_body, r)
    assert r.success
    h = upper_body.frame_positions(r.q, ["left_hand"])[0]
    d = (p - cam) / np.linalg.norm(p - cam)
    assert np.linalg.norm((h - cam) - ((h - cam) @ d) * d) <= TOL and (h - cam) @ d > 0


def test_depth_weighted_position_goal(upper_body, rng):
    """A weight ~0 along a camera's depth axis leaves depth free: the goal is met up to depth."""
    q_true = upper_body.random(rng)
    target = upper_body.frame_positions(q_true, ["right_hand"])[0]
    depth = np.array([1.0, 0.0, 0.0])
    W = np.eye(3) - (1 - 1e-6) * np.outer(depth, depth)
    r = solve_ik(upper_body, [PositionGoal("right_hand", target, weight=W)], tol=1e-6, restarts=0)
    h = upper_body.frame_positions(r.q, ["right_hand"])[0]
    lateral = (h - target) - ((h - target) @ depth) * depth
    assert np.linalg.norm(lateral) <= 1e-3


def test_matrix_weights_are_memoised_and_identity_is_scalar(upper_body, rng):
    """W = I (as the tracker passes it) solves exactly like weight 1; equal SPD matrices share a factor."""
    q_true = upper_body.random(rng)
    P = upper_body.frame_positions(q_true, EE)
    q0 = upper_body.clamp(q_true + rng.normal(0, 0.05, upper_body.nq))
    r1 = solve_ik(upper_body, [PositionGoal(f, P[k], np.eye(3)) for k, f in enumerate(EE)], q0)
    r2 = solve_ik(upper_body, [PositionGoal(f, P[k]) for k, f in enumerate(EE)], q0)
    assert_close(r1.q, r2.q, 0.0, "identity weight")
    W = np.diag([1.0, 1.0, 0.1])
    g1, g2 = PositionGoal("head", P[0], W), PositionGoal("head", P[0], W.copy())
    assert g1._s is g2._s
    assert_close(g1._s.T @ g1._s, W, 1e-12, "Cholesky factor")


def test_posture_goal_pulls_toward_the_reference(upper_body, rng):
    """Goals leave 15 of 24 joints free; the posture term picks the solution near q_ref."""
    n_better = 0
    for q_true in upper_body.random(rng, 5):
        q_ref = upper_body.clamp(q_true + rng.normal(0, 0.05, upper_body.nq))
        goals = _goals(upper_body, q_true)
        r = solve_ik(upper_body, [*goals, PostureGoal(q_ref, weight=1e-2)])  # cold start at the rest pose
        r0 = solve_ik(upper_body, goals)
        assert r.success and r0.success
        assert r.errors[-1] == pytest.approx(math.sqrt(np.mean((r.q - q_ref) ** 2)))
        n_better += r.errors[-1] < 0.5 * math.sqrt(np.mean((r0.q - q_ref) ** 2))
    assert n_better >= 4


def test_posture_bias_is_small(upper_body, rng):
    """A weak posture pull moves the reached goals by far less than the tolerance."""
    q_true = upper_body.random(rng)
    goals = [*_goals(upper_body, q_true), PostureGoal(upper_body.rest(), weight=1e-4)]
    r = solve_ik(upper_body, goals, q_true, tol=1e-9, max_iterations=200)  # iterate to the biased optimum
    assert max(r.errors[:3]) < 0.2 * TOL


def test_unreachable_goal_gives_best_effort(upper_body):
    rest = upper_body.rest()
    shoulder = upper_body.frame_positions(rest, ["left_shoulder"])[0]
    target = shoulder + np.array([0.0, 3.0, 0.0])  # 3 m beyond the shoulder: out of reach
    r = solve_ik(upper_body, [PositionGoal("left_hand", target)], rest)
    _check_result(upper_body, r)
    assert not r.success and r.status == "unreachable"
    h_rest = upper_body.frame_positions(rest, ["left_hand"])[0]
    assert r.errors[0] < np.linalg.norm(h_rest - target) - 0.3  # it moved a long way toward the target


def test_gradient_method_warm(upper_body, rng):
    q_true = upper_body.random(rng)
    q0 = upper_body.clamp(q_true + rng.normal(0, 0.03, upper_body.nq))
    r = solve_ik(upper_body, _goals(upper_body, q_true), q0, method="gradient")
    _check_result(upper_body, r)
    assert r.success and r.iterations > 1


def test_continuous_joints_and_locked_legs(rng):
    for path, locked in (
        (urdf("continuous.urdf"), ()),
        (
            urdf("full_body.urdf"),
            [
                f"{s}_{j}"
                for s in ("left", "right")
                for j in ("hip_flex", "hip_abd", "hip_rot", "knee", "ankle", "subtalar")
            ],
        ),
    ):
        sk = Skeleton.from_urdf(path, locked_joints=locked)
        frames = ["tip"] if "tip" in sk.frame_names else EE
        solver = IKSolver(sk)
        for q_true in sk.random(rng, 5):
            r = solver.solve(_goals(sk, q_true, frames))
            _check_result(sk, r)
            assert r.success, (path.stem, r.status, r.errors)
            assert np.all(np.abs(r.q[~np.isfinite(sk.lower)]) <= math.pi)  # continuous angles wrapped


def test_solver_reuse_matches_fresh_solver(upper_body, rng):
    """Cached plans per goal structure must not leak state between different structures."""
    solver = IKSolver(upper_body, options=IKOptions(restarts=0))
    q_true = upper_body.random(rng)
    a = _goals(upper_body, q_true)
    b = [*_goals(upper_body, q_true, ["left_hand"]), PostureGoal(upper_body.rest(), 1e-3)]
    M = upper_body.frame_placement(q_true, "head")
    c = [OrientationGoal("head", M[:3, :3]), PositionGoal("right_hand", a[2].target, weight=[1, 2, 3])]
    for goals in (a, b, c, a, c, b):
        r1 = solver.solve(goals)
        r2 = IKSolver(upper_body, options=IKOptions(restarts=0)).solve(goals)
        assert_close(r1.q, r2.q, 0.0, "reused solver")
        assert r1.errors == r2.errors


def test_position_goal_jacobians_match_finite_differences(upper_body, rng):
    """Position goals are evaluated through live views of Pinocchio's frame placements (the fast evaluator):
    its residual is S (FK - target) and its Jacobian matches finite differences, for every weight kind."""
    A = rng.normal(size=(3, 3))
    weights = [1.0, 2.5, np.array([1.0, 0.5, 3.0]), A @ A.T + 0.1 * np.eye(3)]
    solver = IKSolver(upper_body)
    for q in upper_body.random(rng, 3):
        targets = rng.normal(size=(3, 3))
        for w in weights:
            goals = [PositionGoal(f, t, weight=w) for f, t in zip(EE, targets, strict=True)]
            e, J = solver.residual(goals, q)
            raw = (upper_body.frame_positions(q, EE) - targets).ravel()
            W = np.kron(np.eye(3), np.diag(w) if np.ndim(w) == 1 else (w if np.ndim(w) == 2 else w * np.eye(3)))
            assert e @ e == pytest.approx(raw @ W @ raw, rel=1e-12)
            J_fd = fd_jacobian(lambda x, goals=goals: solver.residual(goals, x)[0], q)
            assert_close(J, J_fd, FD_TOL, f"position goal Jacobian, weight {w!r}")


def _objective(sk: Skeleton, q: np.ndarray, frames, targets: np.ndarray, q_ref: np.ndarray, w: float) -> float:
    """sum |FK(q) - target|^2 + w |q - q_ref|^2, by the skeleton's own forward kinematics."""
    e = sk.frame_positions(q, frames) - targets
    return float(np.sum(e * e) + w * np.sum((q - q_ref) ** 2))


def test_cost_is_the_objective_with_the_goals_own_weights(upper_body, rng):
    """A posture pull that holds the goals off is weakened inside the solve; the reported cost is still the
    objective with the weight the caller gave (it used to be the weakened one, up to 1e4 times smaller)."""
    w = 0.05  # strong enough, with q_ref 0.4 rad away, to hold reachable goals off until it is weakened
    for q_true in upper_body.random(rng, 10):
        P = upper_body.frame_positions(q_true, EE)
        q_ref = upper_body.clamp(q_true + rng.normal(0, 0.4, upper_body.nq))
        goals = [*(PositionGoal(f, P[k]) for k, f in enumerate(EE)), PostureGoal(q_ref, w)]
        for opts in (IKOptions(restarts=0), IKOptions(max_iterations=4, restarts=2, time_budget=60.0)):
            r = solve_ik(upper_body, goals, q_ref, options=opts)
            assert r.cost == pytest.approx(_objective(upper_body, r.q, EE, P, q_ref, w), rel=1e-9)


def _restart_points(sk: Skeleton, q: np.ndarray, seed: int, k: int) -> list[np.ndarray]:
    """The documented restart rule: start 1 = q + N(0, 0.3 rad), later ones uniform in the limits."""
    gen = np.random.default_rng(seed)
    out = []
    for i in range(k):
        qs = q + gen.normal(0.0, 0.3, sk.nq) if i == 0 else gen.uniform(sk.lower, sk.upper)
        out.append(np.clip(qs, sk.lower, sk.upper))
    return out


def test_restarts_are_independent_starts(upper_body, rng):
    """Every start solves the caller's problem: the result is the first converged (else the cheapest, by the
    caller's objective) of single-start solves from the restart points. The posture weight weakened in one
    start used to carry into the next ones."""
    opts = IKOptions(max_iterations=4, restarts=3, time_budget=60.0, seed=5)
    single = IKSolver(upper_body, options=IKOptions(max_iterations=4, restarts=0))
    checked = 0
    for q_true in upper_body.random(rng, 12):
        solver = IKSolver(upper_body, options=opts)  # a fresh one: only what happens within a solve is tested
        P = upper_body.frame_positions(q_true, EE)
        q_ref = upper_body.clamp(q_true + rng.normal(0, 0.4, upper_body.nq))
        goals = [*(PositionGoal(f, P[k]) for k, f in enumerate(EE)), PostureGoal(q_ref, 0.05)]
        r = solver.solve(goals, q_ref)
        if r.starts == 1:
            continue
        first = single.solve(goals, q_ref)
        runs = [single.solve(goals, s) for s in _restart_points(upper_body, q_ref, opts.seed, r.starts - 1)]
        done = [x for x in runs if x.success]
        best = done[0] if done else min([first, *runs], key=lambda x: x.cost)
        assert_close(r.q, best.q, 0.0, "result of the restarts")
        checked += 1
    assert checked >= 3


def test_restarts_are_seeded(upper_body, rng):
    goals = _goals(upper_body, upper_body.random(rng))
    opts = IKOptions(max_iterations=2, restarts=3, time_budget=10.0, seed=7)  # forces restarts
    r1, r2 = solve_ik(upper_body, goals, options=opts), solve_ik(upper_body, goals, options=opts)
    assert r1.starts == r2.starts == 4
    assert_close(r1.q, r2.q, 0.0, "same seed, same result")


def test_answers_do_not_depend_on_earlier_solves(upper_body, rng):
    """A reused solver (and solve_ik's cached one) reseeds its restarts per solve: the same call gives the
    same answer as a fresh solver whatever was solved before."""
    opts = IKOptions(max_iterations=3, restarts=3, time_budget=60.0, seed=2)  # restarts happen
    problems = [(_goals(upper_body, q), None) for q in upper_body.random(rng, 4)]
    fresh = [IKSolver(upper_body, options=opts).solve(g, q0) for g, q0 in problems]
    assert any(r.starts > 1 for r in fresh)
    reused = IKSolver(upper_body, options=opts)
    for order in (range(4), reversed(range(4))):
        for i in order:
            g, q0 = problems[i]
            for r in (reused.solve(g, q0), solve_ik(upper_body, g, q0, options=opts)):
                assert_close(r.q, fresh[i].q, 0.0, f"problem {i}")
                assert r.starts == fresh[i].starts and r.cost == fresh[i].cost


def test_solve_ik_is_served_by_one_solver_per_skeleton_options_and_thread(upper_body, rng):
    import threading

    from humim.ik.solver import _cached_solver

    opts = IKOptions(restarts=0)
    assert _cached_solver(upper_body, opts) is _cached_solver(upper_body, IKOptions(restarts=0))
    assert _cached_solver(upper_body, opts) is not _cached_solver(upper_body, IKOptions(restarts=1))
    assert _cached_solver(upper_body, opts) is not _cached_solver(upper_body.copy(), opts)
    problems = [(_goals(upper_body, q), upper_body.clamp(q + rng.normal(0, 0.1, upper_body.nq)))
                for q in upper_body.random(rng, 20)]
    expected = [IKSolver(upper_body, options=opts).solve(g, q0).q for g, q0 in problems]
    seen: dict[int, object] = {}
    answers: dict[int, list] = {}

    def work(t: int) -> None:
        seen[t] = _cached_solver(upper_body, opts)
        answers[t] = [solve_ik(upper_body, g, q0, options=opts).q for _ in range(3) for g, q0 in problems]

    threads = [threading.Thread(target=work, args=(t,)) for t in range(2)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert seen[0] is not seen[1] and seen[0] is not _cached_solver(upper_body, opts)
    for t in range(2):
        for k, q in enumerate(answers[t]):
            assert_close(q, expected[k % len(problems)], 0.0, f"thread {t}, solve {k}")


def test_solve_ik_follows_a_changed_skeleton(rng):
    """solve_ik serves the skeleton as it is now: a model edited in place, replaced limits."""
    sk = Skeleton.default()  # this test edits it
    q_true = sk.random(rng)
    goals = _goals(sk, q_true)
    q0 = sk.clamp(q_true + rng.normal(0, 0.05, sk.nq))
    before = solve_ik(sk, goals, q0)
    # the left upper arm 5 cm shorter, edited in place
    j = sk.model.getJointId("left_elbow_flexion")
    M = sk.model.jointPlacements[j].copy()
    M.translation = M.translation * (1 - 0.05 / np.linalg.norm(M.translation))
    sk.model.jointPlacements[j] = M
    after = solve_ik(sk, goals, q0)
    assert_close(after.q, IKSolver(sk).solve(goals, q0).q, 0.0, "solve_ik after the model edit")
    assert not np.array_equal(after.q, before.q)
    assert np.linalg.norm(sk.frame_positions(after.q, EE) - [g.target for g in goals], axis=1).max() <= TOL
    # limits that exclude the solution found (a new read-only array, as Skeleton keeps them)
    i = int(np.argmax(after.q - sk.lower))
    upper = sk.upper.copy()
    upper[i] = 0.5 * (sk.lower[i] + after.q[i])
    upper.setflags(write=False)
    sk.upper = upper
    r = solve_ik(sk, goals, q0)
    assert r.q[i] <= upper[i]
    assert_close(r.q, IKSolver(sk).solve(goals, q0).q, 0.0, "solve_ik after the limits changed")


def test_reach_test_follows_a_model_edited_in_place(rng):
    """A target beyond the arm is 'unreachable' at once (no restarts); lengthen the forearm in place and the
    same solver tries it (restarts run): the reach data is recomputed for the model as it is now."""
    sk = Skeleton.default()  # this test edits it
    solver = IKSolver(sk, options=IKOptions(max_iterations=1, restarts=2, time_budget=60.0))  # starts fail
    P = sk.frame_positions(sk.rest(), ["left_hand", "left_shoulder"])
    d = (P[0] - P[1]) / np.linalg.norm(P[0] - P[1])
    goal = [PositionGoal("left_hand", P[1] + 1.5 * d)]  # the arm is ~0.75 m long, the trunk ~0.5 m
    r = solver.solve(goal)
    assert r.status == "unreachable" and r.starts == 1
    j = sk.model.getJointId("left_wrist_flexion")
    M = sk.model.jointPlacements[j].copy()
    M.translation = M.translation * (1 + 1.5 / np.linalg.norm(M.translation))  # a 1.5 m longer forearm
    sk.model.jointPlacements[j] = M
    r = solver.solve(goal)
    assert r.status != "unreachable" and r.starts == 3
def test_result_is_frozen(upper_body):
    r = solve_ik(upper_body, _goals(upper_body, upper_body.rest()))
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.success = False  # type: ignore[misc]
    with pytest.raises(ValueError):
        r.q[0] = 1.0
    assert r.status == "converged" and r.iterations == 0 and r.time > 0


# ---------------------------------------------------------------------------- bad inputs
def test_bad_inputs_raise_clear_errors(upper_body):
    rest = upper_body.rest()
    ok = PositionGoal("head", [0.0, 0.0, 1.0])
    with pytest.raises(InvalidFrame, match="unknown frame 'hed'.*valid frames: .*head"):
        solve_ik(upper_body, [PositionGoal("hed", [0.0, 0.0, 1.0])])
    with pytest.raises(InvalidParameter, match="finite"):
        PositionGoal("head", [0.0, np.nan, 1.0])
    with pytest.raises(ShapeError, match=r"shape \(3,\)"):
        PositionGoal("head", [0.0, 1.0])
    with pytest.raises(InvalidParameter, match="positive definite"):
        PositionGoal("head", [0, 0, 1], weight=np.diag([1.0, -1.0, 1.0]))
    with pytest.raises(InvalidParameter, match="symmetric"):
        PositionGoal("head", [0, 0, 1], weight=np.array([[1.0, 0.5, 0], [0, 1, 0], [0, 0, 1]]))
    with pytest.raises(InvalidParameter, match="positive"):
        PositionGoal("head", [0, 0, 1], weight=-1.0)
    with pytest.raises(InvalidParameter, match="rotation matrix"):
        OrientationGoal("head", 2 * np.eye(3))
    with pytest.raises(InvalidParameter, match="non-zero"):
        LineGoal("head", [0, 0, 0], [0, 0, 0])
    with pytest.raises(ShapeError, match=r"q0 must have shape \(24,\)"):
        solve_ik(upper_body, [ok], np.zeros(23))
    with pytest.raises(InvalidParameter, match="q0 is not finite at joints"):
        solve_ik(upper_body, [ok], np.full(24, np.inf))
    with pytest.raises(ShapeError, match="PostureGoal.q_ref"):
        solve_ik(upper_body, [ok, PostureGoal(rest[:5])])
    with pytest.raises(InvalidParameter, match="method"):
        IKOptions(method="newton")  # type: ignore[arg-type]
    with pytest.raises(InvalidParameter, match="tol"):
        IKOptions(tol=0.0)
    with pytest.raises(InvalidParameter, match="expected PositionGoal"):
        solve_ik(upper_body, [ok, "head"])  # type: ignore[list-item]
    with pytest.raises(InvalidParameter, match="unexpected keyword"):
        solve_ik(upper_body, [ok], restart=3)
    with pytest.raises(InvalidParameter, match="at least one goal"):
        solve_ik(upper_body, [])


# ---------------------------------------------------------------------------- properties
_SETTINGS = settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@_SETTINGS
@given(seed=st.integers(0, 2**32 - 1), warm=st.booleans())
def test_property_random_reachable_targets_are_reached(upper_body, seed, warm):
    rng = np.random.default_rng(seed)
    q_true = upper_body.random(rng)
    q0 = upper_body.clamp(q_true + rng.normal(0, 0.1, upper_body.nq)) if warm else None
    r = solve_ik(upper_body, _goals(upper_body, q_true), q0, time_budget=1.0)
    _check_result(upper_body, r)
    assert r.success, (seed, r.status, r.errors)


_finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    targets=st.lists(st.tuples(_finite, _finite, _finite), min_size=3, max_size=3),
    q0=st.lists(st.floats(-50, 50, allow_nan=False), min_size=24, max_size=24),
    w=st.floats(1e-6, 1e6),
    posture=st.booleans(),
)
def test_property_any_finite_input_gives_finite_in_limit_result(upper_body, targets, q0, w, posture):
    goals = [PositionGoal(f, t, weight=w) for f, t in zip(EE, targets, strict=True)]
    if posture:
        goals.append(PostureGoal(np.asarray(q0), weight=1e-3))
    r = solve_ik(upper_body, goals, np.asarray(q0), max_iterations=30, restarts=1, time_budget=0.01)
    _check_result(upper_body, r)
    assert math.isfinite(r.cost)


# ---------------------------------------------------------------------------- free root
@pytest.fixture(scope="module")
def free_body() -> Skeleton:
    from humim.skeleton import DEFAULT_END_EFFECTORS, DEFAULT_REST, DEFAULT_URDF

    return Skeleton.from_urdf(DEFAULT_URDF, end_effectors=DEFAULT_END_EFFECTORS, rest=DEFAULT_REST, root="free")


def test_restarts_perturb_a_free_root_near_the_start(free_body, rng):
    """The root's virtual joints (+-10 m, +-2 pi) are never drawn in their limits: every restart puts them
    at the start plus N(0, 0.1 m) / N(0, 0.3 rad); the body's joints follow the usual rule."""
    sk = free_body
    root = sk.root_joints
    assert root.size == 6
    body = np.setdiff1d(np.arange(sk.nq), root)
    solver = IKSolver(sk)
    q = sk.rest()
    q[root] = [1.5, -2.0, 0.3, 0.8, 0.2, -0.1]
    gen = np.random.default_rng(0)
    S = np.array([[solver._restart_starts(q, gen, k) for k in range(4)] for _ in range(400)])  # (400, 4, nq)
    dev = S[:, :, root] - q[root]
    sigma = np.array([0.1, 0.1, 0.1, 0.3, 0.3, 0.3])
    for k in range(4):
        # N(0, sigma) per root joint: sample std within 15 % (400 draws: 3.5 standard errors)
        np.testing.assert_allclose(dev[:, k].std(axis=0), sigma, rtol=0.15)
        assert np.all(np.abs(dev[:, k]) <= 5 * sigma)
    # restart 0 perturbs the body by N(0, 0.3 rad); later ones are uniform in the limits
    lo, hi = sk.lower[body], sk.upper[body]
    spread = (S[:, 1:, body] - lo) / (hi - lo)
    np.testing.assert_allclose(spread.reshape(-1, body.size).std(axis=0), 1 / math.sqrt(12), rtol=0.15)
    assert np.all(sk.within_limits(s, 0.0) for s in S.reshape(-1, sk.nq))


def test_free_root_targets_far_from_the_base_are_not_called_unreachable(free_body, rng):
    """The reach test counts the root's prismatic travel: a body moved 3 m away is reached (restarts run)."""
    sk = free_body
    q_true = sk.random(rng)
    q_true[sk.root_joints[:3]] = [3.0, 0.5, 0.0]
    goals = _goals(sk, q_true)
    r = solve_ik(sk, goals, max_iterations=2, restarts=2, time_budget=60.0)  # the first start cannot finish
    assert r.starts == 3 and r.status != "unreachable"
    r = solve_ik(sk, goals)  # from the rest pose, 3 m off
    _check_result(sk, r)
    assert r.success, (r.status, r.errors)


def test_free_root_cold_solves_keep_the_root_near_the_start(free_body, rng):
    sk = free_body
    for q_true in sk.random(rng, 8):
        q_true[sk.root_joints] += rng.normal(0, [0.1, 0.1, 0.05, 0.2, 0.1, 0.1])
        q0 = sk.rest()
        r = solve_ik(sk, _goals(sk, q_true), q0, max_iterations=15, restarts=8, time_budget=60.0)
        _check_result(sk, r)
        assert r.success, (r.status, r.errors, r.starts)
        assert np.all(np.abs(r.q[sk.root_joints[:3]] - q0[sk.root_joints[:3]]) < 0.6)
