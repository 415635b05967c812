"""Batched IK: many problems of one goal structure advanced together (a particle filter's particles).

:meth:`IKSolver.solve_batch` groups the problems by goal structure. A group of at least
``_MIN_BATCH`` problems whose goals are position, line and posture goals (any weights) runs the
projected Levenberg–Marquardt of :mod:`humim.ik.solver` in lockstep: each round evaluates every
unfinished problem (Pinocchio's ``computeJointJacobians`` once per problem, its joint Jacobians and
frame positions copied out; the frame Jacobians J_k = (v + w x p_k) over the joints supporting
frame k, the residuals and the steps then computed for the whole group in numpy), and each problem
keeps its own damping, posture weakening, line search, stall count and status, as in the per-problem
loop.

Where it differs from that loop (the answers agree within tolerance, not iterate for iterate):

* no simplified-Newton (chord) steps: every trial point is evaluated with its Jacobian, which in
  the batch costs hardly more than its forward kinematics;
* with fewer goal rows m than joints n (3 position goals: m = 9, n = 24) the step solves the m x m
  system of the Woodbury identity, (J^T J + D)^-1 = D^-1 - D^-1 J^T (I + J D^-1 J^T)^-1 J D^-1 with
  D = diag(w_p) + mu I, instead of the n x n one;
* the problems still running when only ``_HANDOFF`` remain, those whose line search fails after
  every damping increase, and the restarts of failed ones are finished by the per-problem solver.

Other goal kinds (orientation goals) and small groups are solved one by one with
:meth:`IKSolver.solve`.

Cost (24 DoF, 3 position goals and a posture goal): a round costs ~5 us of Pinocchio and copies per
running problem plus ~0.15 ms of numpy calls whatever the group's size, against ~30-40 us per
iteration of the per-problem loop. The batch pays off while many problems run, i.e. in the first
few iterations; the problems that need many (targets out of reach, about a fifth of the tracker's
solves) are handed to the per-problem loop when ``_HANDOFF`` remain. Measured: ``benchmarks/ik.py``
(``humim-batch``, per-problem means against ``solve_ik``) and ``benchmarks/tracking.py --ik-compare``
(the end-effector tracker's predict stage and whole frame).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from ..exceptions import InvalidParameter, ShapeError
from .goals import Goal
from .solver import (
    _ARMIJO,
    _NU_DOWN,
    _POSTURE_RATE,
    _POSTURE_SHRINK,
    _STALL_DECREASE,
    IKResult,
    _make_result,
    _Plan,
    _posture_cost,
    _posture_terms,
)

if TYPE_CHECKING:
    from .solver import IKSolver

_MIN_BATCH = 4  # smaller groups are solved one by one (the per-problem loop is faster there)
_HANDOFF = 5  # when this few problems of a group are left, the per-problem loop finishes them
_BATCH_KINDS = frozenset(("position", "line"))
_ALPHAS = 0.25 ** np.arange(10)  # the line search's step lengths
_SKEW_IDX = np.array([[0, 2, 1], [2, 0, 0], [1, 0, 0]])  # [p]x = p[_SKEW_IDX] * _SKEW_SIGN
_SKEW_SIGN = np.array([[0.0, -1.0, 1.0], [1.0, 0.0, -1.0], [-1.0, 1.0, 0.0]])


@dataclass(frozen=True)
class IKBatchResult:
    """Outcome of :meth:`IKSolver.solve_batch`: one :class:`IKResult` per problem, in order.

    Attributes:
        q: (N, nq) joint vectors [rad] (row i is ``results[i].q``), read-only.
        results: the per-problem results (``time`` of each: its group's time over the group's size).
        time: wall-clock time of the whole batch [s].
    """

    q: np.ndarray
    results: tuple[IKResult, ...]
    time: float

    def __len__(self) -> int:
        return len(self.results)

    def __getitem__(self, i: int) -> IKResult:
        return self.results[i]

    def __iter__(self) -> Iterator[IKResult]:
        return iter(self.results)

    @property
    def success(self) -> np.ndarray:
        """(N,) bool: every goal of problem i met."""
        return np.array([r.success for r in self.results], dtype=bool)

    @property
    def iterations(self) -> np.ndarray:
        """(N,) int: accepted steps per problem."""
        return np.array([r.iterations for r in self.results], dtype=int)


def solve_batch(solver: IKSolver, goals: Sequence[Sequence[Goal]], q0: np.ndarray | None = None) -> IKBatchResult:
    """Solve ``goals[i]`` from ``q0[i]`` for every i (see :meth:`IKSolver.solve_batch`)."""
    t0 = time.perf_counter()
    n = solver.n
    if isinstance(goals, str | bytes) or not isinstance(goals, Sequence):
        raise InvalidParameter(f"solve_batch: goals must be a sequence of goal lists, got {type(goals).__name__}")
    N = len(goals)
    Q0 = _starts(solver, q0, N)
    plans: dict[int, tuple[_Plan, list[int]]] = {}
    for i, gl in enumerate(goals):
        if isinstance(gl, str | bytes) or not isinstance(gl, Sequence):
            raise InvalidParameter(f"solve_batch: goals[{i}] must be a sequence of goals, got {type(gl).__name__}")
        try:
            plan = solver._plan(gl)
        except InvalidParameter as e:
            raise type(e)(f"goals[{i}]: {e}") from None
        plans.setdefault(id(plan), (plan, []))[1].append(i)
    results: list[IKResult | None] = [None] * N
    for plan, idx in plans.values():
        if len(idx) >= _MIN_BATCH and plan.m and set(plan.kinds) <= _BATCH_KINDS:
            _Group(solver, plan, [goals[i] for i in idx], Q0[idx], idx).run(results, idx)
        else:
            for i in idx:
                results[i] = solver.solve(goals[i], Q0[i])
    Q = np.array([r.q for r in results]).reshape(N, n)
    Q.setflags(write=False)
    return IKBatchResult(Q, tuple(results), time.perf_counter() - t0)  # type: ignore[arg-type]


def _starts(solver: IKSolver, q0: np.ndarray | None, N: int) -> np.ndarray:
    """(N, nq) validated starts clamped into the limits (the rest pose for None)."""
    n = solver.n
    if q0 is None:
        return np.tile(solver.skeleton.rest(), (N, 1))
    try:
        Q = np.array(q0, dtype=float)
    except (TypeError, ValueError) as e:
        raise InvalidParameter(f"solve_batch: q0 must be a numeric array of shape ({N}, {n})") from e
    if Q.shape != (N, n):
        raise ShapeError(f"solve_batch: q0 must have shape ({N}, {n}) (one start per problem), got {Q.shape}")
    bad = ~np.isfinite(Q)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise InvalidParameter(f"solve_batch: q0[{i}] is not finite at joint {solver.skeleton.joint_names[j]!r}")
    return np.minimum(np.maximum(Q, solver._lo), solver._hi)


class _Group:
    """One goal structure's problems in lockstep: their layout, batched kinematics and LM rounds."""

    def __init__(self, solver: IKSolver, plan: _Plan, goals: list[Sequence[Goal]], Q0: np.ndarray,
                 out_idx: list[int]) -> None:
        self.solver, self.plan, self.goals, self.Q0 = solver, plan, goals, Q0
        self.t0 = time.perf_counter()
        sk = solver.skeleton
        B, n = Q0.shape
        K = len(plan.fids)
        self.B, self.n, self.K, self.m = B, n, K, 3 * K
        self.masks = plan.support_masks()[None, :, None, :]  # (1, K, 1, n): the joints that move each goal frame
        task = [[gl[i] for i in plan.task_idx] for gl in goals]
        self.line = [k for k, kd in enumerate(plan.kinds) if kd == "line"]
        pos = [k for k, kd in enumerate(plan.kinds) if kd == "position"]
        self.T = np.zeros((B, K, 3))  # position targets (line slots: the ray origins)
        for k in pos:
            self.T[:, k] = [t[k].target for t in task]
        for k in self.line:
            self.T[:, k] = [t[k].origin for t in task]
        self.D = np.array([[t[k].direction for k in self.line] for t in task]).reshape(B, len(self.line), 3)
        # weights: per goal slot None (all unit), one (3, 3) factor shared by the group, or (B, 3, 3)
        self.S = [self._factor([t[k]._s for t in task]) for k in range(K)]
        self.weighted = any(s is not None for s in self.S)
        # posture: (B, n) weights and references (zero weight for a problem without one)
        self.WP, self.QR, self.has_posture = self._posture(goals, plan.posture_idx, out_idx)
        self.posture = bool(self.has_posture.any())
        self.fids = plan.fids
        self.views = [solver.data.oMf[f].translation for f in plan.fids] if solver._views_live else None
        self.to_pin = None if sk._plain else sk.to_pinocchio
        self.tol2 = solver.options.tol ** 2
        self.eye_m, self.eye_n = np.eye(self.m), np.eye(n)
        self.P = np.zeros((B, K, 3))  # frame positions [m] and joint Jacobians (6, n) of each problem's last kinematics
        self.Jw = np.zeros((B, 6, n))
        self.P_rows, self.Jw_rows = list(self.P.reshape(B, 3 * K)), list(self.Jw)  # per-problem views

    def _posture(self, goals: list[Sequence[Goal]], idx: list[int], out_idx: list[int]
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(B, n) posture weights and references and (B,) whether each problem has a posture term."""
        B, n = self.B, self.n
        if len(idx) == 1:  # one PostureGoal: stacked directly (the tracker's case)
            pg = [gl[idx[0]] for gl in goals]
            if all(g.weight.__class__ is float for g in pg) and all(g.q_ref.shape == (n,) for g in pg):
                w = np.array([g.weight for g in pg])
                return np.repeat(w[:, None], n, axis=1), np.array([g.q_ref for g in pg]), w > 0.0
        WP, QR, has = np.zeros((B, n)), np.zeros((B, n)), np.zeros(B, dtype=bool)
        for i, gl in enumerate(goals):
            try:
                wp, qr = _posture_terms(gl, idx, n)
            except InvalidParameter as e:
                raise type(e)(f"goals[{out_idx[i]}]: {e}") from None
            if wp is not None:
                WP[i], QR[i], has[i] = wp, qr, True
        return WP, QR, has

    @staticmethod
    def _factor(factors: list) -> np.ndarray | None:
        """The weight factors S of one goal slot over the group: None (all 1), a shared (3, 3), or (B, 3, 3)."""
        first = factors[0]
        if all(s.__class__ is float for s in factors):
            if all(s == first for s in factors):
                return None if first == 1.0 else first * np.eye(3)
            return np.array(factors)[:, None, None] * np.eye(3)
        full = [s * np.eye(3) if s.__class__ is float else (np.diag(s) if s.ndim == 1 else s) for s in factors]
        if all(s is first for s in factors):  # one weight object (a memoised factor): shared
            return full[0]
        return np.array(full)

    # ------------------------------------------------------------------ batched evaluation
    def evaluate(self, Q: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Residuals of every problem of the group, after the kinematics of problems ``idx`` at their rows of Q
        (B, n) (the others keep their last kinematics): raw (B, m), weighted (B, m), weighted Jacobian
        (B, m, n) and goal cost (B,)."""
        solver = self.solver
        model, data, DJ, views, to_pin = solver.model, solver.data, solver.data.J, self.views, self.to_pin
        cjj, ufp, copyto, cat = pin.computeJointJacobians, pin.updateFramePlacement, np.copyto, np.concatenate
        P, Jw, fids, P_rows, Jw_rows = self.P, self.Jw, self.fids, self.P_rows, self.Jw_rows
        for i in idx.tolist():
            cjj(model, data, Q[i] if to_pin is None else to_pin(Q[i]))
            copyto(Jw_rows[i], DJ)
            if views is None:
                for k, fid in enumerate(fids):
                    P[i, k] = ufp(model, data, fid).translation
            else:
                for fid in fids:
                    ufp(model, data, fid)  # refreshes its live view
                cat(views, out=P_rows[i])
        # frame Jacobians (LOCAL_WORLD_ALIGNED, linear rows): v - [p]x w over the joints supporting the frame
        skew = P[:, :, _SKEW_IDX] * _SKEW_SIGN  # (B, K, 3, 3)
        J = (Jw[:, None, :3] - np.matmul(skew, Jw[:, None, 3:])) * self.masks  # (B, K, 3, n)
        E = P - self.T
        if self.line:  # the vector from the ray's nearest point; in front of the origin the along-ray part goes
            li, d = self.line, self.D
            v = E[:, li]
            s = np.einsum("bkc,bkc->bk", v, d)
            front = (s > 0.0)[..., None]
            E[:, li] = np.where(front, v - s[..., None] * d, v)
            Jl = J[:, li]
            dJ = np.einsum("bkc,bkcn->bkn", d, Jl)
            J[:, li] = np.where(front[..., None], Jl - d[..., None] * dJ[:, :, None, :], Jl)
        B, m = self.B, self.m
        Er = E.reshape(B, m)
        if self.weighted:
            E = E.copy()
            for k, S in enumerate(self.S):
                if S is not None:
                    E[:, k] = np.einsum("...ij,...j->...i", S, E[:, k])
                    J[:, k] = np.matmul(S, J[:, k])
        Ew = E.reshape(B, m)
        return Er, Ew, J.reshape(B, m, self.n), np.einsum("bm,bm->b", Ew, Ew)

    def met(self, Er: np.ndarray) -> np.ndarray:
        """(B,) bool: every goal within tolerance, from raw residuals (B, m)."""
        E = Er.reshape(len(Er), self.K, 3)
        return np.all(np.einsum("bkc,bkc->bk", E, E) <= self.tol2, axis=1)

    def step(self, J: np.ndarray, G: np.ndarray, Dg: np.ndarray) -> np.ndarray:
        """d (B, n) with (J^T J + diag(Dg)) d = G for each problem (J, G already zero on held joints)."""
        b, m, n = J.shape
        JT = J.transpose(0, 2, 1)
        if m < n:  # Woodbury: an m x m system per problem
            Dinv = 1.0 / Dg
            JD = J * Dinv[:, None, :]
            A = np.matmul(JD, JT)
            A += self.eye_m
            x = np.linalg.solve(A, np.matmul(JD, G[:, :, None]))
            return Dinv * (G - np.matmul(JT, x)[:, :, 0])
        H = np.matmul(JT, J)
        H += Dg[:, :, None] * self.eye_n
        return np.linalg.solve(H, G[:, :, None])[:, :, 0]

    # ------------------------------------------------------------------ the rounds
    def run(self, results: list, out_idx: list[int]) -> None:
        """Solve every problem of the group; writes its IKResult into ``results[out_idx[i]]``.

        Each round takes one trial point per running problem: a new Levenberg–Marquardt step after an
        accepted one, else the next (quarter) step of its line search, or after ten of those the step
        again with ten times the damping (the per-problem loop's order of trials, without chord steps).
        The step is recomputed every round from the problem's state, which a rejected trial leaves as it
        was, so a line search goes on along the same direction.
        """
        solver = self.solver
        opt = solver.options
        lo, hi = solver._lo, solver._hi
        damping, mu_min, max_it, tol2 = opt.damping, opt.min_damping, opt.iterations, self.tol2
        posture = self.posture
        B, K = self.B, self.K
        copyto, where, einsum, matmul = np.copyto, np.where, np.einsum, np.matmul
        QR = self.QR
        WP = self.WP.copy()  # weakened per problem, as in the per-problem loop; self.WP stays the caller's
        Q = self.Q0.copy()
        active = np.ones(B, dtype=bool)
        idx = np.arange(B)
        Er, E, J, ft = self.evaluate(Q, idx)
        Er = Er.copy()
        E = Er if E.base is Er.base else E.copy()  # E aliases Er when every weight is 1
        Er3 = Er.reshape(B, K, 3)
        f = ft + einsum("bn,bn->b", WP, (Q - QR) ** 2) if posture else ft.copy()
        ft_prev = ft.copy()
        mud = np.full(B, damping)  # nu * damping; mu = max(nu * damping * f, mu_min) * boost
        boost = np.ones(B)  # 10 ** (damping increases after failed line searches of this iteration)
        bt = np.zeros(B, dtype=int)  # rejected trials of the current line search: alpha = 0.25 ** bt
        retry = np.zeros(B, dtype=int)
        it = np.zeros(B, dtype=int)
        stall = np.zeros(B, dtype=int)
        stop = it >= max_it  # out of iterations or stalled
        side = (Q <= lo).astype(float) - (Q >= hi)  # +1 at a lower bound, -1 at an upper one
        status = [""] * B
        handoff: list[int] = []  # finished by the per-problem loop
        while True:
            conv = einsum("bkc,bkc->bk", Er3, Er3).max(axis=1) <= tol2
            out = (conv | stop) & active
            if out.any():
                for g in np.flatnonzero(out).tolist():
                    status[g] = "converged" if conv[g] else ("unreachable" if stall[g] >= 3 else "max-iterations")
                active &= ~out
                idx = np.flatnonzero(active)
                if idx.size <= _HANDOFF:
                    handoff.extend(idx.tolist())
                    break
            mu = np.maximum(mud * f, mu_min)
            mu *= boost
            G = matmul(E[:, None, :], J)[:, 0]
            if posture:
                G += WP * (Q - QR)
            held = G * side > 0.0  # at a bound with the gradient pointing outward: held there
            if held.any():
                G[held] = 0.0
                Jf = J * ~held[:, None, :]
            else:
                Jf = J
            d = self.step(Jf, G, WP + mu[:, None])
            Qt = Q - _ALPHAS[bt][:, None] * d
            np.maximum(Qt, lo, out=Qt)
            np.minimum(Qt, hi, out=Qt)
            er, e, jt, ftt = self.evaluate(Qt, idx)
            fn = ftt + einsum("bn,bn->b", WP, (Qt - QR) ** 2) if posture else ftt
            acc = fn <= f + 2.0 * _ARMIJO * einsum("bn,bn->b", G, Qt - Q)  # Armijo along the projection arc
            acc &= active
            rej = active & ~acc
            if acc.any():
                unit = acc & (bt == 0)
                mud = where(unit, np.maximum(mud * _NU_DOWN, damping), where(acc, mud * 4.0, mud))
                stall = where(acc, where(f - fn <= _STALL_DECREASE * fn, stall + 1, 0), stall)
                it += acc
                stop = (it >= max_it) | (stall >= 3)
                a2 = acc[:, None]
                copyto(Q, Qt, where=a2)
                copyto(Er, er, where=a2)
                if E is not Er:
                    copyto(E, e, where=a2)
                copyto(J, jt, where=acc[:, None, None])
                ft = where(acc, ftt, ft)
                f = where(acc, fn, f)
                side = (Q <= lo).astype(float) - (Q >= hi)
                if posture:  # goals first: weaken a pull that holds the goals off (the next iteration's start)
                    shrink = unit & (ft > _POSTURE_RATE * ft_prev)
                    if shrink.any():
                        WP[shrink] *= _POSTURE_SHRINK
                        f = where(shrink, ft + einsum("bn,bn->b", WP, (Q - QR) ** 2), f)
                    ft_prev = where(acc, ft, ft_prev)
                boost[acc] = 1.0
                bt[acc] = 0
                retry[acc] = 0
            if rej.any():
                bt += rej
                spent = rej & (bt >= 10)
                if spent.any():  # raise the damping (a shorter, more gradient-like step) and retry
                    boost[spent] *= 10.0
                    bt[spent] = 0
                    retry += spent
                    lost = spent & (retry >= 6)  # no descent even so: the per-problem loop's fallback takes over
                    if lost.any():
                        it += lost
                        handoff.extend(np.flatnonzero(lost).tolist())
                        active &= ~lost
                        idx = np.flatnonzero(active)
                        if idx.size <= _HANDOFF:
                            handoff.extend(idx.tolist())
                            break
        self._results(results, out_idx, Q, ft, status, it, Er, WP, handoff)

    def _results(self, results: list, out_idx: list[int], Q: np.ndarray, ft: np.ndarray, status: list[str],
                 it: np.ndarray, Er: np.ndarray, WP: np.ndarray, handoff: list[int]) -> None:
        """Finish the handed-off problems, run restarts for failed ones, and build every IKResult."""
        solver, plan = self.solver, self.plan
        opt = solver.options
        handed = set(handoff)
        seconds = (time.perf_counter() - self.t0) / self.B
        tol, n = opt.tol, self.n
        for g in range(self.B):
            goals = self.goals[g]
            wp_u, qref = (self.WP[g], self.QR[g]) if self.has_posture[g] else (None, None)
            st, iters, q = status[g], int(it[g]), Q[g].copy()
            if g in handed or st != "converged":
                t_g = time.perf_counter()
                plan.bind(goals)  # the plan's buffers now serve problem g
                ftg, current, st_g = float(ft[g]), False, st
                if g in handed:
                    wp_now = WP[g] if self.has_posture[g] else None
                    q, ftg, st_g, it2 = solver._run(plan, q, wp_now, qref, max(opt.iterations - iters, 1))
                    iters += it2
                    current = True
                starts = 1
                if st_g != "converged":
                    if plan.beyond_reach(solver.lower, solver.upper, solver.skeleton):
                        st_g = "unreachable"
                    elif opt.restarts > 0:
                        q, ftg, st_g, iters, starts, current = solver._restarts(
                            plan, self.Q0[g], wp_u, qref, q, ftg, st_g, iters, t_g)
                results[out_idx[g]] = solver._result(plan, goals, q, ftg, st_g, iters, starts, t_g, current,
                                                     wp_u, qref, seconds=seconds + time.perf_counter() - t_g)
                continue
            # converged in the batch: errors from its last residual
            er = Er[g].tolist()
            terr = [math.sqrt(er[i] * er[i] + er[i + 1] * er[i + 1] + er[i + 2] * er[i + 2])
                    for i in range(0, len(er), 3)]
            ok = max(terr) <= tol
            if solver._has_continuous:
                q = np.where(solver._continuous, np.mod(q + math.pi, 2 * math.pi) - math.pi, q)
            if plan.posture_idx:
                errs = [0.0] * len(goals)
                for gi, err in zip(plan.task_idx, terr, strict=True):
                    errs[gi] = err
                for gi in plan.posture_idx:
                    dq = q - goals[gi].q_ref
                    errs[gi] = math.sqrt(float(dq.dot(dq)) / n)
            else:
                errs = terr
            results[out_idx[g]] = _make_result(q, ok, "converged" if ok else "stalled", iters, tuple(errs),
                                               float(ft[g]) + _posture_cost(wp_u, qref, q), seconds, 1,
                                               plan.goal_kinds)
