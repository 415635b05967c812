"""IK benchmark: humim's public ``solve_ik`` against mink, a bare daqp QP loop and scipy on identical problems.

Problems: targets = forward kinematics of random in-limit configurations, one position goal per
end-effector (head and both hands by default); success = every goal within 1 mm with every joint
within its limits (1e-6 rad slack for the QP solvers' tolerance, violations are reported).
Scenarios: ``cold`` (start at the rest pose) and ``warm`` (truth + N(0, 0.05 rad), clamped).
Every solver's time includes building its goals or setting its targets; ratios are to mink's
median in the same run. ``humim`` and ``humim-posture`` are what users call (``solve_ik``);
``humim-reused`` holds one ``IKSolver`` (the same answers, for comparison); ``humim-batch`` solves
each chunk of problems with one ``IKSolver.solve_batch`` (time per problem: the chunk's over its size).

Run: ``python benchmarks/ik.py [--problems 50] [--out ik.json]`` or ``humim bench ik ...``.
The reference solvers here are also used by ``tests/test_ik_references.py``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks._common import run_record  # noqa: E402
from humim.ik import IKOptions, IKSolver, PositionGoal, PostureGoal, solve_ik  # noqa: E402
from humim.skeleton import Skeleton  # noqa: E402

TOL = 1e-3  # m, success threshold of every position goal
LIMIT_SLACK = 1e-6  # rad: daqp's tolerance lets QP-based solvers overshoot limits by ~1e-6
WARM_NOISE = 0.05  # rad
CHUNK = 25  # problems per solver turn (round robin)


# ---------------------------------------------------------------------------- MuJoCo model of a URDF
def mujoco_urdf_text(urdf_path: str | Path, locked: Mapping[str, float] | None = None) -> str:
    """URDF text MuJoCo compiles like Pinocchio: no geometry, bounded and balanced inertias, static bodies kept,
    locked joints turned fixed with their locked value folded into the joint origin."""
    tree = ET.parse(str(urdf_path))
    robot = tree.getroot()
    for link in robot.iter("link"):
        for tag in ("visual", "collision"):
            for el in link.findall(tag):
                link.remove(el)
    locked = dict(locked or {})
    for joint in robot.iter("joint"):
        name = joint.get("name")
        if name not in locked:
            continue
        value = float(locked[name])
        jtype = joint.get("type")
        axis_el = joint.find("axis")
        axis = np.array(
            [float(v) for v in (axis_el.get("xyz", "1 0 0") if axis_el is not None else "1 0 0").split()]
        )
        axis /= np.linalg.norm(axis)
        origin = joint.find("origin")
        if origin is None:
            origin = ET.SubElement(joint, "origin")
        xyz = np.array([float(v) for v in origin.get("xyz", "0 0 0").split()])
        rpy = [float(v) for v in origin.get("rpy", "0 0 0").split()]
        R = pin.rpy.rpyToMatrix(*rpy)
        if jtype in ("revolute", "continuous"):
            R = R @ pin.AngleAxis(value, axis).toRotationMatrix()
        elif jtype == "prismatic":
            xyz = xyz + R @ axis * value
        origin.set("xyz", " ".join(f"{v:.17g}" for v in xyz))
        origin.set("rpy", " ".join(f"{v:.17g}" for v in pin.rpy.matrixToRpy(R)))
        joint.set("type", "fixed")
        for tag in ("axis", "limit", "dynamics", "mimic", "safety_controller", "calibration"):
            for el in joint.findall(tag):
                joint.remove(el)
    for el in robot.findall("mujoco"):
        robot.remove(el)
    mj = ET.Element("mujoco")
    ET.SubElement(
        mj, "compiler", boundmass="1e-6", boundinertia="1e-9", balanceinertia="true", discardvisual="true",
        fusestatic="false",
    )
    robot.insert(0, mj)
    return ET.tostring(robot, encoding="unicode")


def mujoco_model(skeleton: Skeleton):  # -> mujoco.MjModel
    """MuJoCo model of a skeleton's URDF with the same locked joints."""
    import mujoco

    return mujoco.MjModel.from_xml_string(mujoco_urdf_text(skeleton.urdf_path, skeleton.locked_joints))


class JointMap:
    """humim q <-> MuJoCo qpos, by joint name (the two engines may order joints differently)."""

    def __init__(self, skeleton: Skeleton, model) -> None:
        import mujoco

        adr = []
        for name in skeleton.joint_names:
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid < 0:
                raise KeyError(f"joint {name!r} missing in the MuJoCo model")
            adr.append(int(model.jnt_qposadr[jid]))
        self.adr = np.array(adr)
        self.nq_mj = model.nq

    def to_mj(self, q: np.ndarray) -> np.ndarray:
        out = np.zeros(self.nq_mj)
        out[self.adr] = q
        return out

    def from_mj(self, qpos: np.ndarray) -> np.ndarray:
        return np.asarray(qpos)[self.adr].copy()


# ---------------------------------------------------------------------------- solvers
class HumimBench:
    """humim's public call ``solve_ik`` (any IKOptions); ``posture`` > 0 adds the tracker's PostureGoal toward q0.

    ``reuse``: one ``IKSolver`` held by the caller instead (``solve_ik`` serves the call from a cached
    solver, so the two should time alike).
    """

    def __init__(
        self, skeleton: Skeleton, frames: Sequence[str], options: IKOptions, posture: float = 0.0,
        reuse: bool = False,
    ) -> None:
        self.frames = list(frames)
        self.skeleton, self.options = skeleton, options
        self.solver = IKSolver(skeleton, options=options) if reuse else None
        self.posture = posture

    def _goals(self, targets: np.ndarray, q0: np.ndarray) -> list:
        goals: list = [PositionGoal(f, targets[k]) for k, f in enumerate(self.frames)]
        if self.posture > 0:
            goals.append(PostureGoal(q0, weight=self.posture))
        return goals

    def solve(self, targets: np.ndarray, q0: np.ndarray) -> tuple[np.ndarray, int]:
        goals = self._goals(targets, q0)
        if self.solver is None:
            r = solve_ik(self.skeleton, goals, q0, options=self.options)
        else:
            r = self.solver.solve(goals, q0)
        return np.asarray(r.q), r.iterations


class HumimBatchBench(HumimBench):
    """humim's ``IKSolver.solve_batch``: ``solve_many`` solves a chunk of problems at once."""

    def __init__(self, skeleton: Skeleton, frames: Sequence[str], options: IKOptions, posture: float = 0.0) -> None:
        super().__init__(skeleton, frames, options, posture, reuse=True)

    def solve_many(self, targets: np.ndarray, q0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        res = self.solver.solve_batch([self._goals(t, q) for t, q in zip(targets, q0, strict=True)], q0)
        return np.asarray(res.q), res.iterations


class MinkBench:
    """mink 1.x differential IK loop: FrameTask (position only) per end-effector, ConfigurationLimit, daqp."""

    def __init__(
        self,
        skeleton: Skeleton,
        frames: Sequence[str],
        *,
        max_iterations: int = 100,
        limit_gain: float = 0.95,
        damping: float = 1e-3,
        tol: float = TOL,
    ) -> None:
        import mink
        import mujoco

        self.mink = mink
        self.model = mujoco_model(skeleton)
        self.map = JointMap(skeleton, self.model)
        self.config = mink.Configuration(self.model)
        self.tasks = [mink.FrameTask(f, "body", position_cost=1.0, orientation_cost=0.0) for f in frames]
        self.body_ids = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, f) for f in frames]
        self.limits = [mink.ConfigurationLimit(self.model, gain=limit_gain)]
        self.max_iterations, self.damping, self.tol = max_iterations, damping, tol

    def solve(self, targets: np.ndarray, q0: np.ndarray) -> tuple[np.ndarray, int]:
        mink = self.mink
        for task, t in zip(self.tasks, targets, strict=True):
            task.set_target(mink.SE3.from_translation(np.asarray(t, dtype=float)))
        cfg = self.config
        cfg.update(self.map.to_mj(q0))
        xpos = cfg.data.xpos
        tol2 = self.tol**2
        it = 0
        for it in range(self.max_iterations + 1):  # noqa: B007
            d = xpos[self.body_ids] - targets
            if float(np.max(np.einsum("ij,ij->i", d, d))) <= tol2 or it == self.max_iterations:
                break
            vel = mink.solve_ik(
                cfg, self.tasks, dt=1.0, solver="daqp", damping=self.damping, limits=self.limits
            )
            cfg.integrate_inplace(vel, 1.0)
        return self.map.from_mj(cfg.q), it


class QPLoopBench:
    """Bare differential IK: Pinocchio FK + Jacobians, one box QP on dq per step (qpsolvers + daqp).

    min_dq |e + J dq|^2 + damping |dq|^2  s.t.  lower - q <= dq <= upper - q;  q <- q + dq.
    """

    def __init__(
        self,
        skeleton: Skeleton,
        frames: Sequence[str],
        *,
        max_iterations: int = 100,
        damping: float = 1e-3,
        tol: float = TOL,
    ) -> None:
        import qpsolvers

        self.solve_qp = qpsolvers.solve_qp
        self.sk = skeleton.copy()
        self.fids = self.sk.frame_ids(frames)
        self.max_iterations, self.damping, self.tol = max_iterations, damping, tol
        self.lo = np.where(np.isfinite(self.sk.lower), self.sk.lower, -1e9)
        self.hi = np.where(np.isfinite(self.sk.upper), self.sk.upper, 1e9)

    def solve(self, targets: np.ndarray, q0: np.ndarray) -> tuple[np.ndarray, int]:
        q = np.clip(np.asarray(q0, dtype=float), self.lo, self.hi)
        n = len(q)
        k = len(self.fids)
        reg = self.damping * np.eye(n)
        it = 0
        for it in range(self.max_iterations + 1):  # noqa: B007
            M, Js = self.sk.kinematics(q, self.fids)
            e = np.concatenate([M[i].translation - targets[i] for i in range(k)])
            if (
                max(float(e[3 * i : 3 * i + 3] @ e[3 * i : 3 * i + 3]) for i in range(k)) <= self.tol**2
                or it == self.max_iterations
            ):
                break
            J = np.vstack([Jf[:3] for Jf in Js])
            dq = self.solve_qp(J.T @ J + reg, J.T @ e, lb=self.lo - q, ub=self.hi - q, solver="daqp")
            if dq is None:
                break
            q = np.clip(q + dq, self.lo, self.hi)
        return q, it


class ScipyBench:
    """scipy.optimize.least_squares(method="trf", bounds) on the stacked residual, analytic Jacobian."""

    def __init__(self, skeleton: Skeleton, frames: Sequence[str], *, max_nfev: int = 200) -> None:
        from scipy.optimize import least_squares

        self.least_squares = least_squares
        self.sk = skeleton.copy()
        self.fids = self.sk.frame_ids(frames)
        self.max_nfev = max_nfev
        self.lo = np.where(np.isfinite(self.sk.lower), self.sk.lower, -math.pi)
        self.hi = np.where(np.isfinite(self.sk.upper), self.sk.upper, math.pi)

    def solve(self, targets: np.ndarray, q0: np.ndarray) -> tuple[np.ndarray, int]:
        k = len(self.fids)
        sk, fids = self.sk, self.fids

        def fun(q: np.ndarray) -> np.ndarray:
            M, _ = sk.kinematics(q, fids, jacobians=False)
            return np.concatenate([M[i].translation - targets[i] for i in range(k)])

        def jac(q: np.ndarray) -> np.ndarray:
            _, Js = sk.kinematics(q, fids)
            return np.vstack([Jf[:3] for Jf in Js])

        x0 = np.clip(q0, self.lo + 1e-12, self.hi - 1e-12)
        r = self.least_squares(
            fun, x0, jac=jac, bounds=(self.lo, self.hi), method="trf", max_nfev=self.max_nfev
        )
        return np.clip(r.x, self.lo, self.hi), int(r.nfev)


# ---------------------------------------------------------------------------- benchmark
def make_problems(skeleton: Skeleton, frames: Sequence[str], n: int, seed: int) -> dict[str, np.ndarray]:
    """Random in-limit truths, their end-effector positions, and the warm starts."""
    rng = np.random.default_rng(seed)
    Q = skeleton.random(rng, n)
    T = np.array([skeleton.frame_positions(q, frames) for q in Q])
    warm = skeleton.clamp(Q + rng.normal(0.0, WARM_NOISE, Q.shape))
    return {"q_true": Q, "targets": T, "warm": warm}


def evaluate(
    skeleton: Skeleton, frames: Sequence[str], q: np.ndarray, targets: np.ndarray
) -> tuple[float, float]:
    """(largest goal error [m], largest limit violation [rad]) of a solution, by humim's FK."""
    P = skeleton.frame_positions(q, frames)
    err = float(np.max(np.linalg.norm(P - targets, axis=1)))
    viol = float(max(np.max(skeleton.lower - q), np.max(q - skeleton.upper), 0.0))
    return err, viol


def run_scenario(
    solvers: dict,
    counts: dict[str, int],
    skeleton: Skeleton,
    frames: Sequence[str],
    problems: dict,
    scenario: str,
) -> list[dict]:
    """Solve every problem with every solver and summarise per solver.

    Solvers take turns on chunks of ``CHUNK`` problems (round robin), so that drifts of the machine
    load affect all solvers alike while each solver runs back to back within a chunk (warm caches).
    """
    n = max(counts.values())
    starts = np.tile(skeleton.rest(), (n, 1)) if scenario == "cold" else problems["warm"][:n]
    rec: dict[str, dict[str, list]] = {k: {"t": [], "it": [], "err": [], "viol": []} for k in solvers}
    t_start = time.perf_counter()
    for c0 in range(0, n, CHUNK):
        for name, solver in solvers.items():
            r = rec[name]
            idx = range(c0, min(c0 + CHUNK, counts[name]))
            if hasattr(solver, "solve_many"):  # one call for the chunk: each problem gets the chunk's mean time
                if not idx:
                    continue
                T, Q0 = problems["targets"][idx.start:idx.stop], starts[idx.start:idx.stop].copy()
                t = time.perf_counter()
                Q, its = solver.solve_many(T, Q0)
                dt = (time.perf_counter() - t) / len(idx)
                out = list(zip(Q, its, T, strict=True))
            else:
                out = []
                for i in idx:
                    targets = problems["targets"][i]
                    q0 = starts[i].copy()
                    t = time.perf_counter()
                    q, it = solver.solve(targets, q0)
                    out.append((q, it, targets, time.perf_counter() - t))
            for item in out:
                q, it, targets = item[:3]
                e, v = evaluate(skeleton, frames, q, targets)
                r["t"].append(dt if len(item) == 3 else item[3])
                r["it"].append(it)
                r["err"].append(e)
                r["viol"].append(v)
        done = min(c0 + CHUNK, n)
        el = time.perf_counter() - t_start
        print(f"  {scenario}: {done}/{n} problems ({done / el:.1f} problems/s, all solvers)", file=sys.stderr)
    rows = []
    for name, r in rec.items():
        times_ms = np.array(r["t"]) * 1e3
        errs_a, viols_a = np.array(r["err"]), np.array(r["viol"])
        ok = (errs_a <= TOL) & (viols_a <= LIMIT_SLACK)
        rows.append(
            {
                "solver": name,
                "scenario": scenario,
                "problems": len(times_ms),
                "success_rate": float(ok.mean()),
                "median_ms": float(np.median(times_ms)),
                "p95_ms": float(np.percentile(times_ms, 95)),
                "mean_ms": float(times_ms.mean()),
                "median_iterations": float(np.median(r["it"])),
                "max_limit_violation": float(viols_a.max()),
                "median_error_m": float(np.median(errs_a)),
            }
        )
    return rows


def parse_mapping(text: str) -> dict[str, str]:
    out = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        if "=" not in item:
            raise SystemExit(f"--end-effectors: expected role=frame, got {item!r}")
        k, v = item.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="benchmarks/ik.py", description=__doc__.split("\n")[0])
    ap.add_argument("--urdf", help="URDF file (default: humim's upper body)")
    ap.add_argument(
        "--end-effectors", default="", help="role=frame,... (default head, left_hand, right_hand)"
    )
    ap.add_argument("--lock", default="", help="joints to lock, comma separated")
    ap.add_argument("--problems", type=int, default=500, help="problems per scenario (default 500)")
    ap.add_argument(
        "--gradient-problems",
        type=int,
        default=100,
        help="problems for the slow plain-gradient method (default 100; 0 to skip)",
    )
    ap.add_argument(
        "--solvers",
        default="humim,humim-posture,humim-reused,humim-batch,humim-gradient,mink,mink-undamped,qp-daqp,scipy-trf",
        help="comma-separated subset of humim (solve_ik),humim-posture (+ PostureGoal(q0, 1e-4), the tracker's "
        "call),humim-reused (one IKSolver),humim-batch (IKSolver.solve_batch per chunk),humim-gradient,"
        "mink (solve_ik damping 1e-3),mink-undamped (mink's default 1e-12),qp-daqp,scipy-trf",
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", help="write the results as JSON here")
    args = ap.parse_args(argv)

    if args.urdf:
        ee = parse_mapping(args.end_effectors) or None
        locked = [s.strip() for s in args.lock.split(",") if s.strip()]
        sk = Skeleton.from_urdf(args.urdf, end_effectors=ee, locked_joints=locked)
    else:
        sk = Skeleton.default()
    frames = sk.require_end_effectors(
        list(sk.end_effectors) if sk.end_effectors else ("head", "left_hand", "right_hand")
    )
    n = args.problems
    problems = make_problems(sk, frames, n, args.seed)
    wanted = [s.strip() for s in args.solvers.split(",") if s.strip()]
    makers = {
        "humim": lambda: HumimBench(sk, frames, IKOptions()),
        "humim-posture": lambda: HumimBench(sk, frames, IKOptions(), posture=1e-4),
        "humim-reused": lambda: HumimBench(sk, frames, IKOptions(), reuse=True),
        "humim-batch": lambda: HumimBatchBench(sk, frames, IKOptions()),
        "humim-gradient": lambda: HumimBench(sk, frames, IKOptions(method="gradient", restarts=0)),
        "mink": lambda: MinkBench(sk, frames),
        "mink-undamped": lambda: MinkBench(sk, frames, damping=1e-12),
        "qp-daqp": lambda: QPLoopBench(sk, frames),
        "scipy-trf": lambda: ScipyBench(sk, frames),
    }
    unknown = [w for w in wanted if w not in makers]
    if unknown:
        raise SystemExit(f"unknown solver(s) {unknown}; choose from {list(makers)}")
    print(
        f"IK benchmark: {sk!r}, frames {frames}, {n} problems per scenario, seed {args.seed}", file=sys.stderr
    )
    rows = []
    counts = {name: (min(n, args.gradient_problems) if name == "humim-gradient" else n) for name in wanted}
    counts = {k: v for k, v in counts.items() if v > 0}
    for scenario in ("cold", "warm"):
        solvers = {name: makers[name]() for name in counts}
        for solver in solvers.values():
            solver.solve(problems["targets"][0], sk.rest())  # warm up caches and imports
        rows.extend(run_scenario(solvers, counts, sk, frames, problems, scenario))
    for scenario in ("cold", "warm"):
        ref = next((r for r in rows if r["solver"] == "mink" and r["scenario"] == scenario), None)
        for r in rows:
            if r["scenario"] == scenario:
                r["time_ratio_to_mink"] = (r["median_ms"] / ref["median_ms"]) if ref else None
    hdr = (
        f"{'scenario':<8} {'solver':<15} {'N':>5} {'success':>8} {'median ms':>10} {'p95 ms':>8} "
        f"{'iters':>6} {'max viol':>9} {'t/mink':>7}"
    )
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        ratio = f"{r['time_ratio_to_mink']:.3f}" if r["time_ratio_to_mink"] is not None else "-"
        print(
            f"{r['scenario']:<8} {r['solver']:<15} {r['problems']:>5} {100 * r['success_rate']:>7.1f}% "
            f"{r['median_ms']:>10.3f} {r['p95_ms']:>8.3f} {r['median_iterations']:>6.0f} "
            f"{r['max_limit_violation']:>9.1e} {ratio:>7}"
        )
    if "humim-batch" in counts:
        print(f"(humim-batch: every problem gets its chunk's mean time, {CHUNK} problems per solve_batch call)")
    if args.out:
        info = {
            "urdf": str(sk.urdf_path),
            "nq": sk.nq,
            "frames": frames,
            "locked": list(sk.locked_joints),
            "problems": n,
            "seed": args.seed,
            "tol_m": TOL,
            "warm_noise_rad": WARM_NOISE,
            "limit_slack_rad": LIMIT_SLACK,
            "results": rows,
            "measured": run_record("ik", argv),
        }
        Path(args.out).write_text(json.dumps(info, indent=2))
        print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
