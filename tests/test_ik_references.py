"""Cross-checks of humim's kinematics and IK against mink (MuJoCo) and a bare daqp QP differential-IK loop."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from helpers import assert_close, load_benchmark, urdf

from humim.ik import IKOptions, IKSolver, PositionGoal
from humim.skeleton import Skeleton

mujoco = pytest.importorskip("mujoco")
pytest.importorskip("mink")
pytest.importorskip("qpsolvers")

bench = load_benchmark("ik")

FK_ENGINES_TOL = 1e-9  # m: two float64 engines on the same URDF (measured ~1e-15)
TOL = 1e-3  # m: success threshold of every position goal
LEGS = [
    f"{s}_{j}"
    for s in ("left", "right")
    for j in ("hip_flex", "hip_abd", "hip_rot", "knee", "ankle", "subtalar")
]
EE = ["head", "left_hand", "right_hand"]


def _models():
    full_locked = Skeleton.from_urdf(
        urdf("full_body.urdf"), locked_joints={n: 0.2 for n in LEGS[:6]} | {n: 0.0 for n in LEGS[6:]}
    )  # some legs locked away from zero: tests folding the value into the origin
    return [
        ("upper_body", Skeleton.default()),
        ("full_body_locked", full_locked),
        ("yup_arm", Skeleton.from_urdf(urdf("yup_arm.urdf"))),
    ]


MODELS = _models()


@pytest.mark.parametrize(("name", "sk"), MODELS, ids=[m[0] for m in MODELS])
def test_forward_kinematics_agrees_with_mujoco(name, sk, rng):
    model = bench.mujoco_model(sk)
    data = mujoco.MjData(model)
    jmap = bench.JointMap(sk, model)
    links = {f.name for f in sk.model.frames if f.type == pin.FrameType.BODY}
    bodies = [f for f in EE + ["left_forearm", "right_upper_arm", "chest", "thorax"] if f in links]
    assert len(bodies) >= 4
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in bodies]
    assert min(ids) >= 0
    for q in sk.random(rng, 10):
        data.qpos[:] = jmap.to_mj(q)
        mujoco.mj_kinematics(model, data)
        assert_close(data.xpos[ids], sk.frame_positions(q, bodies), FK_ENGINES_TOL, f"{name} FK")
        for b, bid in zip(bodies, ids, strict=True):
            R_mj = data.xmat[bid].reshape(3, 3)
            assert_close(R_mj, sk.frame_placement(q, b)[:3, :3], FK_ENGINES_TOL, f"{name} {b} rotation")


def _problems(sk: Skeleton, rng: np.random.Generator, n: int, noise: float):
    frames = sk.require_end_effectors()
    Q = sk.random(rng, n)
    T = np.array([sk.frame_positions(q, frames) for q in Q])
    starts = sk.clamp(Q + rng.normal(0, noise, Q.shape))
    return frames, T, starts


@pytest.mark.parametrize(("name", "sk"), MODELS[:2], ids=[m[0] for m in MODELS[:2]])
def test_reachable_problems_solved_by_humim_mink_and_qp(name, sk, rng):
    frames, T, starts = _problems(sk, rng, 8, noise=0.15)
    humim = bench.HumimBench(sk, frames, IKOptions(restarts=0))
    mink = bench.MinkBench(sk, frames)
    qp = bench.QPLoopBench(sk, frames)
    for targets, q0 in zip(T, starts, strict=True):
        for label, solver in (("humim", humim), ("mink", mink), ("qp", qp)):
            q, _ = solver.solve(targets, q0)
            err, viol = bench.evaluate(sk, frames, q, targets)
            assert err <= TOL, f"{name}: {label} missed by {err:.2e} m"
            assert viol <= bench.LIMIT_SLACK, f"{name}: {label} violates limits by {viol:.2e}"


def _unreachable_targets(sk: Skeleton, rng: np.random.Generator, n: int):
    """Hand targets pushed 0.5 m beyond the reach of their arm, head target reachable."""
    frames = EE
    out = []
    for q in sk.random(rng, n):
        P = sk.frame_positions(q, frames + ["left_shoulder", "right_shoulder"])
        T = P[:3].copy()
        for k, sh in ((1, 3), (2, 4)):
            d = P[k] - P[sh]
            T[k] = P[sh] + d / np.linalg.norm(d) * 1.2  # the arm is ~0.75 m long
        out.append(T)
    return frames, out


def test_unreachable_humim_residual_no_worse_than_mink(upper_body, rng):
    frames, problems = _unreachable_targets(upper_body, rng, 5)
    humim = IKSolver(upper_body, options=IKOptions(max_iterations=300))
    mink = bench.MinkBench(upper_body, frames, max_iterations=300)
    rest = upper_body.rest()
    for T in problems:
        r = humim.solve([PositionGoal(f, T[k]) for k, f in enumerate(frames)], rest)
        assert not r.success and r.status == "unreachable"
        assert upper_body.within_limits(r.q, 0.0)
        q_mink, _ = mink.solve(T, rest)
        cost_h = float(np.sum((upper_body.frame_positions(r.q, frames) - T) ** 2))
        cost_m = float(np.sum((upper_body.frame_positions(q_mink, frames) - T) ** 2))
        assert cost_h == pytest.approx(r.cost, rel=1e-9)
        # no worse than mink, up to 1e-6 relative (both converge to the same stationary point)
        assert cost_h <= cost_m * (1 + 1e-6) + 1e-12, (cost_h, cost_m)


def test_planar_arm_humim_equals_qp_reference(rng):
    """A unique solution: humim and the QP loop agree on q itself, not only on the goal error."""
    sk = Skeleton.from_urdf(urdf("planar_2link.urdf"))
    humim = bench.HumimBench(sk, ["tip"], IKOptions(tol=1e-9))
    qp = bench.QPLoopBench(sk, ["tip"], tol=1e-9, damping=1e-9, max_iterations=200)
    for q_true in sk.random(rng, 6):
        q_true[1] = abs(q_true[1]) + 0.1  # elbow in [0.1, 3]: away from the straight-arm singularity
        q_true = sk.clamp(q_true)
        T = sk.frame_positions(q_true, ["tip"])
        q_h, _ = humim.solve(T, np.array([0.0, 1.5]))
        q_q, _ = qp.solve(T, np.array([0.0, 1.5]))
        assert_close(q_h, q_q, 1e-6, "humim vs QP")
        assert_close(q_h, q_true, 1e-6, "humim vs truth")
