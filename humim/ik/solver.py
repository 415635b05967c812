"""The IK solver: one projected Levenberg–Marquardt loop (and the paper's plain gradient projection).

See :mod:`humim.ik` for the problem and the method. This module holds the per-skeleton solver
(:class:`IKSolver`), its per-goal-structure plans (frame ids, buffers, and the *evaluator* of the
residual and Jacobian), the options and results, and :func:`solve_ik`, which serves every call from a
solver cached per skeleton, options and thread.

The evaluator is what makes a solve fast, not a second copy of the loop: for position goals (any
weights) it reads frame positions through live views of Pinocchio's ``data.oMf`` and fills
preallocated residual and Jacobian buffers; other goal kinds go through a general loop. The LM loop
sees only ``evaluate(q, jac) -> cost`` and ``met()``.
"""

from __future__ import annotations

import math
import threading
import time
import weakref
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dposv, dpotrs

from ..exceptions import InvalidFrame, InvalidParameter, ShapeError
from ..skeleton import Skeleton
from .goals import Goal, LineGoal, OrientationGoal, PositionGoal, PostureGoal

if TYPE_CHECKING:
    from .batch import IKBatchResult

try:  # np.count_nonzero without its Python wrapper (5x cheaper on small arrays)
    from numpy._core.multiarray import count_nonzero as _count_nonzero
except ImportError:  # numpy < 2
    _count_nonzero = np.count_nonzero

#: Possible values of :attr:`IKResult.status`.
STATUSES = ("converged", "max-iterations", "stalled", "unreachable")

_LWA = pin.LOCAL_WORLD_ALIGNED
_ARMIJO = 1e-4  # sufficient-decrease constant of the line search
_NU_DOWN = 0.3  # damping factor after a unit step (mu = nu * damping * cost, nu >= 1)
_POSTURE_RATE = 0.5  # posture weights shrink (x _POSTURE_SHRINK) when a unit step cuts the goal cost by less
_POSTURE_SHRINK = 0.01
_CHORD = 3  # simplified-Newton steps per factorisation
_STALL_DECREASE = 1e-6  # a relative cost decrease this small (3 steps running) counts as no progress
_CHORD_RATE = 0.25  # a chord step must cut the cost to this fraction (the error by half)
_RESTART_SIGMA = 0.3  # [rad] the first restart: the start perturbed by N(0, 0.3 rad) per joint
_ROOT_SIGMA_M = 0.1  # [m] every restart: a free root's translations perturbed by N(0, 0.1 m) around the start
_ROOT_SIGMA_RAD = 0.3  # [rad] ... and its rotations by N(0, 0.3 rad)
_MAX_PLANS = 64  # goal structures cached per solver


# ---------------------------------------------------------------------------- options and result
@dataclass(frozen=True)
class IKOptions:
    """Settings of :class:`IKSolver`.

    Attributes:
        method: ``"lm"`` (projected Levenberg–Marquardt, default) or ``"gradient"`` (plain
            gradient projection).
        tol: position / line goal tolerance [m] (success and stopping).
        angle_tol: orientation goal tolerance [rad] (default 1 degree).
        max_iterations: per start; None: 100 for ``lm``, 5000 for ``gradient``.
        damping: Levenberg–Marquardt damping per unit of cost: mu = nu * damping * f with f the
            current objective [m^2] and nu >= 1 adapted by the line search (``lm`` only).
        min_damping: floor of mu (keeps the normal matrix invertible when goals leave joints free).
        restarts: extra starts after a failed one (0 for none).
        time_budget: wall-clock budget [s] for the restarts (the first start always runs fully).
        seed: seed of the restarts' random starts. Every solve draws them from a generator freshly
            seeded with it, so an answer depends only on the goals, the start and the options, never
            on what the solver solved before.
    """

    method: Literal["lm", "gradient"] = "lm"
    tol: float = 1e-3
    angle_tol: float = math.radians(1.0)
    max_iterations: int | None = None
    damping: float = 0.05
    min_damping: float = 1e-6
    restarts: int = 8
    time_budget: float = 0.05
    seed: int = 0

    def __post_init__(self) -> None:
        if self.method not in ("lm", "gradient"):
            raise InvalidParameter(f"IKOptions.method must be 'lm' or 'gradient', got {self.method!r}")
        for name in ("tol", "angle_tol"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InvalidParameter(f"IKOptions.{name} must be a finite positive number, got {v!r}")
        for name in ("damping", "min_damping", "time_budget"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise InvalidParameter(f"IKOptions.{name} must be a finite number >= 0, got {v!r}")
        if self.max_iterations is not None and (
            not isinstance(self.max_iterations, int) or self.max_iterations < 1
        ):
            raise InvalidParameter(
                f"IKOptions.max_iterations must be a positive int or None, got {self.max_iterations!r}"
            )
        if not isinstance(self.restarts, int) or self.restarts < 0:
            raise InvalidParameter(f"IKOptions.restarts must be an int >= 0, got {self.restarts!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int | np.integer):
            raise InvalidParameter(f"IKOptions.seed must be an int, got {self.seed!r}")

    @property
    def iterations(self) -> int:
        """Iteration cap per start."""
        if self.max_iterations is not None:
            return self.max_iterations
        return 100 if self.method == "lm" else 5000


@dataclass(frozen=True)
class IKResult:
    """Outcome of one IK solve.

    Attributes:
        q: joint vector (nq,), always within the limits and finite.
        success: every position/line goal within ``tol`` [m] and orientation goal within
            ``angle_tol`` [rad], all joints within limits.
        status: ``"converged"``, ``"max-iterations"``, ``"stalled"`` (no descent possible before
            reaching the goals, not a stationary point) or ``"unreachable"`` (a target beyond the
            reach of its chain, or every start ended at a stationary point away from the goals).
        iterations: accepted steps (full and simplified-Newton) over all starts.
        errors: per goal, in the order given: position/line error [m], orientation error [rad],
            posture RMS deviation [rad].
        cost: the objective at q, with the goals' own weights (module docstring of :mod:`humim.ik`).
        time: wall-clock time of the solve [s] (in a batch: the batch's time over its size).
        starts: number of starts tried (1 + restarts used).
    """

    q: np.ndarray
    success: bool
    status: str
    iterations: int
    errors: tuple[float, ...]
    cost: float
    time: float
    starts: int = 1
    kinds: tuple[str, ...] = field(default=(), repr=False)

    @property
    def position_error(self) -> float:
        """Largest position/line goal error [m] (0 if none)."""
        return max(
            (e for e, k in zip(self.errors, self.kinds, strict=True) if k in ("position", "line")),
            default=0.0,
        )

    @property
    def orientation_error(self) -> float:
        """Largest orientation goal error [rad] (0 if none)."""
        return max(
            (e for e, k in zip(self.errors, self.kinds, strict=True) if k == "orientation"), default=0.0
        )


def _make_result(q: np.ndarray, success: bool, status: str, iterations: int, errors: tuple[float, ...],
                 cost: float, seconds: float, starts: int, kinds: tuple[str, ...]) -> IKResult:
    """An IKResult without the frozen dataclass's per-field object.__setattr__ (built once per solve)."""
    q.setflags(write=False)
    r = object.__new__(IKResult)
    r.__dict__.update(q=q, success=success, status=status, iterations=iterations, errors=errors, cost=cost,
                      time=seconds, starts=starts, kinds=kinds)
    return r


# ---------------------------------------------------------------------------- plans and evaluators
def _translations_are_views(data: pin.Data) -> bool:
    """True when ``data.oMf[i].translation`` is a writable view into ``data`` (checked by writing through it)."""
    try:
        T = data.oMf[0].translation
        old = float(T[0])
        T[0] = old + 1.0
        live = float(data.oMf[0].translation[0]) == old + 1.0
        T[0] = old
    except (TypeError, ValueError, AttributeError, IndexError):
        return False
    return live


def _posture_terms(goals: Sequence[Goal], idx: Sequence[int], n: int) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The posture goals ``goals[idx]`` as one term w (n,), q_ref (n,) (sum of weights, weighted mean of
    references), or (None, None) when they pull nothing. ShapeError naming q_ref for another skeleton."""
    if not idx:
        return None, None
    for i in idx:
        if goals[i].q_ref.shape != (n,):
            raise ShapeError(f"PostureGoal.q_ref must have shape ({n},) for this skeleton, got {goals[i].q_ref.shape}")
    if len(idx) == 1:
        pg = goals[idx[0]]
        w = pg.weight
        if w.__class__ is float:
            return (np.full(n, w), pg.q_ref) if w > 0.0 else (None, None)
        wp = np.array(np.broadcast_to(np.asarray(w, dtype=float), (n,)))
        return (wp, pg.q_ref) if wp.any() else (None, None)
    wp = np.zeros(n)
    qw = np.zeros(n)
    for i in idx:
        w = np.broadcast_to(np.asarray(goals[i].weight, dtype=float), (n,))
        wp += w
        qw += w * goals[i].q_ref
    if not wp.any():
        return None, None
    return wp, np.divide(qw, wp, out=np.zeros(n), where=wp > 0)


class _Plan:
    """Per goal structure (goal types, frames, forms): row layout, buffers and the evaluator.

    ``bind(goals)`` writes one solve's targets and weights into the layout. Then ``evaluate(q, jac)``
    fills ``e_raw`` (the residual F(q) - g, unweighted), ``e`` = S e_raw and, with ``jac``, ``J_raw``
    and ``J`` = S J_raw (aliases of the raw buffers when every weight is 1), and returns the goal cost
    |S e|^2 (posture terms are the loop's); ``met()`` says whether the last evaluation has every goal
    within tolerance.
    """

    def __init__(self, solver: IKSolver, goals: Sequence[Goal]) -> None:
        sk = solver.skeleton
        self.model, self.data = solver.model, solver.data
        self.to_pin = None if sk._plain else sk.to_pinocchio
        self.tol, self.atol = solver.options.tol, solver.options.angle_tol
        kinds, fids, rows, task_idx, posture_idx = [], [], [], [], []
        m = 0
        for i, g in enumerate(goals):
            if isinstance(g, PostureGoal):
                posture_idx.append(i)
                continue
            if isinstance(g, PositionGoal):
                kind, dim = "position", 3
            elif isinstance(g, LineGoal):
                kind, dim = "line", 3
            elif isinstance(g, OrientationGoal):
                kind, dim = "orientation", (3 if g.form == "log" else 6)
            else:
                raise InvalidParameter(
                    f"goal {i} is a {type(g).__name__}, expected PositionGoal, OrientationGoal, "
                    "LineGoal or PostureGoal"
                )
            if not isinstance(g.frame, str):
                raise InvalidParameter(f"goal {i}: frame must be a frame name (str), got {g.frame!r}")
            try:
                fid = sk.frame_id(g.frame)
            except InvalidFrame as e:
                raise InvalidFrame(g.frame, e.valid) from None
            kinds.append(kind)
            fids.append(fid)
            rows.append((m, m + dim))
            task_idx.append(i)
            m += dim
        self.kinds = tuple(kinds)
        gk = ["posture"] * len(goals)
        for i, kd in zip(task_idx, kinds, strict=True):
            gk[i] = kd
        self.goal_kinds = tuple(gk)
        self.fids, self.rows, self.m = fids, rows, m
        self.task_idx, self.posture_idx = task_idx, posture_idx
        self.pos_only = all(kd == "position" for kd in kinds)
        self.pos_idx = [k for k, kd in enumerate(kinds) if kd == "position"]
        n = sk.nq
        self.n = n
        self.e_raw = np.zeros(m)
        self.J_raw = np.zeros((m, n))
        self.e, self.J, self.JT = self.e_raw, self.J_raw, self.J_raw.T
        self.scalar_s = np.ones(m)  # per-row weight factors (scalar and per-axis weights)
        self.S_full: np.ndarray | None = None  # block-diagonal S when a weight is a full matrix
        self._S_key: tuple | None = None  # the weight objects S_full was built from
        self.mode = 0  # weighting: 0 every weight 1, 1 per-row factors, 2 full S
        Hbuf = np.empty((n, n))
        self.bufs = (Hbuf, np.einsum("ii->i", Hbuf))  # normal matrix and a view of its diagonal
        self.goals: list = []  # this solve's task goals (the general evaluator and the reach test read them)
        self._reach: tuple[list, list, pin.Model] | None = None  # anchors, reach, the model they were computed for
        self._masks: np.ndarray | None = None
        # position goals read frame positions through live views of data.oMf (pinocchio >= 3)
        self.fast = self.pos_only and solver._views_live
        self.items: list[list] = []
        if self.fast:
            self.items = [[fid, None, self.e_raw[a:b], self.J_raw[a:b], self.data.oMf[fid].translation]
                          for fid, (a, b) in zip(fids, rows, strict=True)]
        self.evaluate = self._build_evaluator()
        self.met = self._build_met()

    # ------------------------------------------------------------------ per solve
    def bind(self, goals: Sequence[Goal]) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Targets and weights of this solve into the layout; returns the posture term (w, q_ref) or (None, None)."""
        gl = [goals[i] for i in self.task_idx] if self.posture_idx else goals
        self.goals = gl
        mode = 0
        for g in gl:
            gs = g._s
            if gs.__class__ is not float:
                mode = 2 if gs.ndim == 2 else max(mode, 1)
            elif gs != 1.0:
                mode = max(mode, 1)
        if mode:
            self._bind_weights(gl, mode)
        if mode != self.mode:
            if mode == 0:
                self.e, self.J = self.e_raw, self.J_raw
            elif self.e is self.e_raw:
                self.e, self.J = np.zeros(self.m), np.zeros_like(self.J_raw)
            self.JT = self.J.T
            self.mode = mode
            self.evaluate = self._build_evaluator()
        if self.fast:
            for item, g in zip(self.items, gl, strict=True):
                item[1] = g.target
        return _posture_terms(goals, self.posture_idx, self.n)

    def _bind_weights(self, gl: Sequence[Goal], mode: int) -> None:
        """Row factors (scalar and per-axis weights) or the block-diagonal S (a full matrix weight)."""
        if mode == 1:
            s = self.scalar_s
            for g, (a, b) in zip(gl, self.rows, strict=True):
                gs = g._s
                if gs.__class__ is float:
                    s[a:b] = gs
                else:
                    for o in range(a, b, 3):
                        s[o:o + 3] = gs
            return
        key = tuple(g._s for g in gl)
        if self._S_key is not None and all(x is y for x, y in zip(key, self._S_key, strict=True)):
            return  # the same weight objects as last call (memoised factors)
        S = np.zeros((self.m, self.m))
        for g, (a, b) in zip(gl, self.rows, strict=True):
            gs = g._s
            if gs.__class__ is float:
                S[a:b, a:b] = np.eye(b - a) * gs
            else:
                blk = np.diag(gs) if gs.ndim == 1 else gs
                for o in range(a, b, 3):
                    S[o:o + 3, o:o + 3] = blk
        self.S_full, self._S_key = S, key

    # ------------------------------------------------------------------ the evaluator
    def _build_evaluator(self):  # noqa: ANN202 - returns the evaluate(q, jac) -> float closure
        """``evaluate(q, jac)`` for this plan's goal kinds and weighting (rebuilt when the weighting changes)."""
        model, data, to_pin = self.model, self.data, self.to_pin
        e_raw, J_raw, ew, Jw = self.e_raw, self.J_raw, self.e, self.J
        mode, s, s_col = self.mode, self.scalar_s, self.scalar_s[:, None]
        plan = self
        mul, dot = np.multiply, np.dot

        def weigh(jac: bool) -> None:
            if mode == 1:
                mul(e_raw, s, out=ew)
                if jac:
                    mul(J_raw, s_col, out=Jw)
            else:
                S = plan.S_full
                dot(S, e_raw, out=ew)
                if jac:
                    dot(S, J_raw, out=Jw)

        if self.fast:
            items = self.items
            cjj, fk, ufp, gfj, lwa, sub = (pin.computeJointJacobians, pin.forwardKinematics,
                                          pin.updateFramePlacement, pin.getFrameJacobian, _LWA, np.subtract)

            def evaluate(q: np.ndarray, jac: bool) -> float:
                qp = q if to_pin is None else to_pin(q)
                if jac:
                    cjj(model, data, qp)
                    for fid, t, ev, Jv, T in items:
                        ufp(model, data, fid)  # refreshes the live view T in place
                        sub(T, t, out=ev)
                        Jv[:] = gfj(model, data, fid, lwa)[:3]
                else:
                    fk(model, data, qp)
                    for fid, t, ev, _Jv, T in items:
                        ufp(model, data, fid)
                        sub(T, t, out=ev)
                if mode:
                    weigh(jac)
                return float(ew.dot(ew))

            return evaluate

        general = self._evaluate_general

        def evaluate(q: np.ndarray, jac: bool) -> float:
            qp = q if to_pin is None else to_pin(q)
            if jac:
                pin.computeJointJacobians(model, data, qp)
            else:
                pin.forwardKinematics(model, data, qp)
            general(jac)
            if mode:
                weigh(jac)
            return float(ew.dot(ew))

        return evaluate

    def _evaluate_general(self, jac: bool) -> None:
        """Residual rows (and Jacobian rows) of every goal kind, after forward kinematics."""
        model, data = self.model, self.data
        e, J = self.e_raw, self.J_raw
        for g, kind, fid, (a, b) in zip(self.goals, self.kinds, self.fids, self.rows, strict=True):
            M = pin.updateFramePlacement(model, data, fid)
            if kind == "position":
                e[a:b] = M.translation - g.target
                if jac:
                    J[a:b] = pin.getFrameJacobian(model, data, fid, _LWA)[:3]
            elif kind == "line":
                v = M.translation - g.origin
                d = g.direction
                s = float(d @ v)
                if s > 0.0:
                    e[a:b] = v - s * d
                    if jac:
                        Jp = pin.getFrameJacobian(model, data, fid, _LWA)[:3]
                        J[a:b] = Jp - np.outer(d, d @ Jp)
                else:
                    e[a:b] = v
                    if jac:
                        J[a:b] = pin.getFrameJacobian(model, data, fid, _LWA)[:3]
            else:
                R = M.rotation
                if g.form == "log":
                    Rerr = R @ g.rotation.T
                    e[a:b] = pin.log3(Rerr)
                    if jac:
                        Ja = pin.getFrameJacobian(model, data, fid, _LWA)[3:]
                        J[a:b] = pin.Jlog3(Rerr) @ Rerr.T @ Ja
                else:
                    i0, i1 = g.axes
                    u0, u1 = R[:, i0], R[:, i1]
                    e[a:a + 3] = u0 - g.rotation[:, i0]
                    e[a + 3:b] = u1 - g.rotation[:, i1]
                    if jac:
                        Ja = pin.getFrameJacobian(model, data, fid, _LWA)[3:]
                        J[a:a + 3] = -pin.skew(u0) @ Ja
                        J[a + 3:b] = -pin.skew(u1) @ Ja

    def _build_met(self):  # noqa: ANN202 - returns the met() -> bool closure
        """``met()``: every task goal within tolerance at the last evaluation (unweighted residual)."""
        tol, atol, kinds, errors = self.tol, self.atol, self.kinds, self.errors
        if not self.pos_only:
            return lambda: all(err <= (atol if kind == "orientation" else tol)
                               for kind, err in zip(kinds, errors(), strict=True))
        e_raw, tol2, m = self.e_raw, tol * tol, self.m

        def met() -> bool:
            el = e_raw.tolist()
            for i in range(0, m, 3):
                if el[i] * el[i] + el[i + 1] * el[i + 1] + el[i + 2] * el[i + 2] > tol2:
                    return False
            return True

        return met

    def errors(self) -> list[float]:
        """Per task goal error [m or rad] of the last evaluation (unweighted)."""
        e = self.e_raw
        if self.pos_only:
            el = e.tolist()
            return [math.sqrt(el[i] * el[i] + el[i + 1] * el[i + 1] + el[i + 2] * el[i + 2])
                    for i in range(0, len(el), 3)]
        out = []
        for g, kind, fid, (a, _b) in zip(self.goals, self.kinds, self.fids, self.rows, strict=True):
            if kind == "orientation":
                R = self.data.oMf[fid].rotation
                c = (float(np.trace(g.rotation.T @ R)) - 1.0) * 0.5
                out.append(math.acos(max(-1.0, min(1.0, c))))
            else:
                x, y, z = e[a:a + 3].tolist()
                out.append(math.sqrt(x * x + y * y + z * z))
        return out

    def support_masks(self) -> np.ndarray:
        """(K, n): 1 where joint (q column) i moves the frame of task goal k, else 0 (computed once)."""
        if self._masks is None:
            model = self.model
            masks = np.zeros((len(self.fids), self.n))
            for k, fid in enumerate(self.fids):
                for j in model.supports[model.frames[fid].parentJoint]:
                    if j > 0:
                        masks[k, model.joints[j].idx_v] = 1.0
            self._masks = masks
        return self._masks

    # ------------------------------------------------------------------ reach
    def beyond_reach(self, lower: np.ndarray, upper: np.ndarray, skeleton: Skeleton) -> bool:
        """True when a position target of this solve lies farther from its chain's fixed anchor than the
        chain reaches (link lengths, plus the travel of its prismatic joints), i.e. it cannot be met."""
        if self._reach is None or not self._reach[2] == self.model:  # computed for the model as it is now
            self._reach = (*self._reach_data(lower, upper, skeleton), pin.Model(self.model))
        anchors, reach, _ = self._reach
        tol = self.tol
        for k in self.pos_idx:
            p = anchors[k]
            if p is None:
                continue
            tx, ty, tz = self.goals[k].target.tolist()
            x, y, z = tx - p[0], ty - p[1], tz - p[2]
            r = reach[k] + tol
            if x * x + y * y + z * z > r * r:
                return True
        return False

    def _reach_data(self, lower: np.ndarray, upper: np.ndarray, skeleton: Skeleton) -> tuple[list, list]:
        """Per goal: a world point fixed on its chain (the first moving joint's origin) and the chain's reach [m]."""
        model = self.model
        anchors: list = []
        reach: list = []
        for fid in self.fids:
            fr = model.frames[fid]
            chain = [j for j in model.supports[fr.parentJoint] if j > 0]
            if not chain:
                anchors.append(None)
                reach.append(0.0)
                continue
            # the first moving joint of the chain hangs from the world: its origin never moves
            total = sum(float(np.linalg.norm(model.jointPlacements[j].translation)) for j in chain[1:])
            total += float(np.linalg.norm(fr.placement.translation))
            for j in chain:  # a prismatic joint moves everything after it by up to max(|lower|, |upper|)
                if model.joints[j].shortname().startswith("JointModelP"):
                    k = skeleton.joint_index(model.names[j])
                    total += max(abs(float(lower[k])), abs(float(upper[k])))
            anchors.append(tuple(float(v) for v in model.jointPlacements[chain[0]].translation))
            reach.append(total)
        return anchors, reach


# ---------------------------------------------------------------------------- the solver
class IKSolver:
    """A reusable IK solver for one skeleton (see :mod:`humim.ik` for the maths).

    ``solve(goals, q0)`` validates cheaply, caches frame ids, buffers and the evaluator per goal
    structure (goal types and frames) and allocates no Pinocchio data per call; ``solve_batch``
    solves many problems at once (:mod:`humim.ik.batch`). Answers depend only on the goals, the start
    and the options (the restarts are reseeded per solve). Not thread-safe: one solver per thread (it
    runs kinematics in ``skeleton.copy()``'s own data); it serves the skeleton as it was when built.
    """

    def __init__(self, skeleton: Skeleton, *, options: IKOptions | None = None) -> None:
        self.skeleton = skeleton.copy()
        self.options = options if options is not None else IKOptions()
        if not isinstance(self.options, IKOptions):
            raise InvalidParameter(f"options must be an IKOptions, got {type(self.options).__name__}")
        self.model = self.skeleton.model
        self.data = self.skeleton.data
        n = self.skeleton.nq
        self.n = n
        self.lower = np.array(self.skeleton.lower, dtype=float)
        self.upper = np.array(self.skeleton.upper, dtype=float)
        # continuous joints have no limits: project onto a finite box of +-1e9 (no-op in practice)
        self._lo = np.where(np.isfinite(self.lower), self.lower, -1e9)
        self._hi = np.where(np.isfinite(self.upper), self.upper, 1e9)
        self._rand_lo = np.where(np.isfinite(self.lower), self.lower, -math.pi)
        self._rand_hi = np.where(np.isfinite(self.upper), self.upper, math.pi)
        self._diag = np.arange(n) * (n + 1)
        self._continuous = ~np.isfinite(self.lower)
        self._has_continuous = bool(self._continuous.any())
        # a free root's virtual joints: restarts perturb them near the start instead of sampling their wide limits
        self._root = np.asarray(self.skeleton.root_joints, dtype=int).copy()
        model = self.model
        self._root_sigma = np.array([
            _ROOT_SIGMA_M if model.joints[model.getJointId(self.skeleton.joint_names[k])].shortname()
            .startswith("JointModelP") else _ROOT_SIGMA_RAD for k in self._root.tolist()])
        self._plans: dict[tuple, _Plan] = {}
        self._views_live = _translations_are_views(self.data)
        self._run = self._run_lm if self.options.method == "lm" else self._run_gradient

    # ------------------------------------------------------------------ public
    def solve(self, goals: Sequence[Goal], q0: np.ndarray | None = None) -> IKResult:
        """Solve for ``goals`` from ``q0`` (nq,) [rad] (default: the rest pose); q0 is clamped into the limits."""
        t0 = time.perf_counter()
        plan = self._plan(goals)
        q = self._start(q0)
        wp, qref = plan.bind(goals)
        opt = self.options
        q_best, ft, status, iters = self._run(plan, q, wp, qref, opt.iterations)
        starts, current = 1, True
        if status != "converged":  # the reach test only matters (and is only paid) after a failed start
            if plan.beyond_reach(self.lower, self.upper, self.skeleton):
                status = "unreachable"
            elif opt.restarts > 0:
                q_best, ft, status, iters, starts, current = self._restarts(
                    plan, q, wp, qref, q_best, ft, status, iters, t0)
        return self._result(plan, goals, q_best, ft, status, iters, starts, t0, current, wp, qref)

    def solve_batch(self, goals: Sequence[Sequence[Goal]], q0: np.ndarray | None = None) -> IKBatchResult:
        """Solve N problems at once: ``goals[i]`` from ``q0[i]`` ((N, nq) [rad], default the rest pose).

        The same answers as N calls of :meth:`solve` within its tolerance (not the same iterates):
        problems of one goal structure advance together, with their kinematics, Jacobians and
        Levenberg–Marquardt steps computed for the whole batch. See :mod:`humim.ik.batch`.
        """
        from .batch import solve_batch

        return solve_batch(self, goals, q0)

    def residual(self, goals: Sequence[Goal], q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Weighted residual S (F(q) - g) (m,) and its Jacobian S dF/dq (m, nq) of the non-posture goals.

        The objective is |S (F - g)|^2 plus the posture terms; rows follow the goal order (3 per position
        or line goal, 3 or 6 per orientation goal). For diagnostics and tests.
        """
        q = self.skeleton.check_q(q)
        plan = self._plan(goals)
        plan.bind(goals)
        plan.evaluate(q, True)
        return plan.e.copy(), plan.J.copy()

    # ------------------------------------------------------------------ setup per call
    def _plan(self, goals: Sequence[Goal]) -> _Plan:
        """The plan of this goal structure (types, frames, orientation forms), built on first use."""
        try:
            key = tuple([g._key for g in goals])  # precomputed when the goals are built
        except AttributeError:  # not a goal: _Plan raises the error
            key = tuple((type(g), getattr(g, "frame", None), getattr(g, "form", None)) for g in goals)
        plan = self._plans.get(key)
        if plan is None:
            if not goals:
                raise InvalidParameter("solve() needs at least one goal")
            plan = _Plan(self, goals)
            if len(self._plans) >= _MAX_PLANS:
                self._plans.clear()
            self._plans[key] = plan
        return plan

    def _start(self, q0: np.ndarray | None) -> np.ndarray:
        """A validated copy of q0 (nq,) clamped into the limits, or the rest pose."""
        n = self.n
        if q0 is None:
            return self.skeleton.rest()
        try:
            q = np.array(q0, dtype=float)
        except (TypeError, ValueError) as e:
            raise InvalidParameter(f"q0 must be a numeric vector of shape ({n},)") from e
        if q.shape != (n,) or not math.isfinite(sum(q.tolist())):
            self.skeleton.check_q(q, "q0")  # the error naming the shape or the joints (a huge finite sum passes)
        np.maximum(q, self._lo, out=q)
        return np.minimum(q, self._hi, out=q)

    # ------------------------------------------------------------------ restarts
    def _restart_starts(self, q: np.ndarray, rng: np.random.Generator, k: int) -> np.ndarray:
        """Start point of restart k (0, 1, ...) after a failed start from q (nq,).

        Restart 0 perturbs q by N(0, 0.3 rad) per joint, later ones are uniform within the limits
        (continuous joints in [-pi, pi]). A free root's virtual joints (``Skeleton.root_joints``) are
        never drawn in their wide limits: every restart puts them at q plus N(0, 0.1 m) for a
        translation and N(0, 0.3 rad) for a rotation, so the body stays where the start put it.
        """
        if k == 0:
            qs = q + rng.normal(0.0, _RESTART_SIGMA, self.n)
        else:
            qs = rng.uniform(self._rand_lo, self._rand_hi)
        if self._root.size:
            qs[self._root] = q[self._root] + self._root_sigma * rng.standard_normal(self._root.size)
        return np.minimum(np.maximum(qs, self._rand_lo, out=qs), self._rand_hi, out=qs)

    def _restarts(self, plan: _Plan, q: np.ndarray, wp: np.ndarray | None, qref: np.ndarray | None,
                  q_best: np.ndarray, ft_best: float, status: str, iters: int, t0: float
                  ) -> tuple[np.ndarray, float, str, int, int, bool]:
        """Restarts after a failed first start from q; keeps the best result by the caller's objective.

        Returns (q, goal cost, status, iterations, starts, whether the buffers hold q).
        """
        opt = self.options
        rng = np.random.default_rng(opt.seed)  # per solve: the answer never depends on earlier solves
        f_best = ft_best + _posture_cost(wp, qref, q_best)
        starts, total_it, current = 1, iters, True
        deadline = t0 + opt.time_budget
        all_stationary = status == "unreachable"
        for k in range(opt.restarts):
            if time.perf_counter() > deadline:
                break
            qk, ftk, sk, ik = self._run(plan, self._restart_starts(q, rng, k), wp, qref, opt.iterations)
            starts += 1
            total_it += ik
            all_stationary = all_stationary and sk == "unreachable"
            fk = ftk + _posture_cost(wp, qref, qk)
            current = False
            if sk == "converged" or fk < f_best:
                q_best, ft_best, f_best, status = qk, ftk, fk, sk
                current = True
            if sk == "converged":
                break
        if status != "converged" and all_stationary:
            status = "unreachable"
        return q_best, ft_best, status, total_it, starts, current

    # ------------------------------------------------------------------ methods
    def _run_lm(self, plan: _Plan, q: np.ndarray, wp: np.ndarray | None, qref: np.ndarray | None,
                max_it: int) -> tuple[np.ndarray, float, str, int]:
        """Projected Levenberg–Marquardt from q (nq,). Returns (q, goal cost at q, status, iterations).

        Each full iteration factors H = J^T W J + diag(w_p) + mu I on the free variables and
        line-searches along the projection arc; after a unit step is accepted, up to ``_CHORD``
        simplified-Newton steps reuse that factorisation (and Jacobian) while the cost keeps
        falling fast (each must cut it to ``_CHORD_RATE``). ``wp``, ``qref``: the posture term
        (None: none); its weakening is local to this start, the caller's weights are never changed.
        On return the evaluation buffers hold the returned q.
        """
        opt = self.options
        lo, hi, diag = self._lo, self._hi, self._diag
        damping, mu_min = opt.damping, opt.min_damping
        evaluate, met = plan.evaluate, plan.met
        e, J, JT = plan.e, plan.J, plan.JT
        Hbuf, Hdiag = plan.bufs
        sub, vmax, vmin, cnz = np.subtract, np.maximum, np.minimum, _count_nonzero
        posture = wp is not None
        nu = 1.0
        ft_prev = math.inf
        alpha = 0.0
        q = q.copy()
        qt = np.empty(self.n)  # q and qt swap roles; the returned one belongs to the result

        def trial(x: np.ndarray) -> tuple[float, float]:
            """x projected into the limits (in place); its goal cost and cost (with this start's posture weight)."""
            vmax(x, lo, out=x)
            vmin(x, hi, out=x)
            ftx = evaluate(x, False)
            if posture:
                dx = x - qref
                return ftx, ftx + float(wp.dot(dx * dx))
            return ftx, ftx

        ft = f = evaluate(q, True)
        if posture:
            dq = q - qref
            f += float(wp.dot(dq * dq))
        have_jac = True
        stall = 0
        it = 0
        while it < max_it:
            if met():
                return q, ft, "converged", it
            if not have_jac:
                ft = f = evaluate(q, True)
                if posture:
                    dq = q - qref
                    f += float(wp.dot(dq * dq))
                have_jac = True
            if posture:
                # goals first: a posture pull that holds the goals off (a biased optimum) is weakened
                if alpha == 1.0 and ft > _POSTURE_RATE * ft_prev:  # unit steps: the local regime
                    wp = wp * _POSTURE_SHRINK  # a new array: the caller's weights stay as given
                    dq = q - qref
                    f = ft + float(wp.dot(dq * dq))
                ft_prev = ft
            mu = max(nu * damping * f, mu_min)
            g = e.dot(J)
            H = JT.dot(J, out=Hbuf)
            if posture:
                g += wp * (q - qref)
                Hdiag += wp + mu
            else:
                Hdiag += mu
            # active set: variables at a bound whose gradient points outward are held
            at_lo = q <= lo
            at_hi = q >= hi
            has_act = False
            act = at_lo
            if cnz(at_lo) or cnz(at_hi):
                act = (at_lo & (g > 0.0)) | (at_hi & (g < 0.0))
                has_act = cnz(act) > 0
            if has_act:
                g_free = np.where(act, 0.0, g)
                H[act, :] = 0.0
                H[:, act] = 0.0
                H.flat[diag[act]] = 1.0
            else:
                g_free = g
            accepted = False
            alpha = 1.0
            ftt = fn = f
            L = H
            for _retry in range(6):
                L, d, info = dposv(H, g_free)  # upper Cholesky factor, H kept (the defaults: keywords cost 0.5 us)
                if info != 0:
                    Hdiag += 9.0 * mu
                    mu *= 10.0
                    if has_act:
                        H.flat[diag[act]] = 1.0
                    continue
                alpha = 1.0
                for _bt in range(10):
                    if alpha == 1.0:
                        sub(q, d, out=qt)
                    else:
                        sub(q, alpha * d, out=qt)
                    ftt, fn = trial(qt)
                    if fn <= f + 2.0 * _ARMIJO * float(g.dot(qt - q)):  # Armijo along the projection arc
                        accepted = True
                        break
                    alpha *= 0.25
                if accepted:
                    break
                # raise the damping (a shorter, more gradient-like step) and retry
                Hdiag += 9.0 * mu
                mu *= 10.0
                if has_act:
                    H.flat[diag[act]] = 1.0
            it += 1
            if not accepted:
                ft = evaluate(q, True)  # buffers back at q
                step = self._gradient_step(plan, q, f, g, wp, qref)
                if step is None:
                    evaluate(q, True)
                    return q, ft, ("unreachable" if self._stationary(q, g, 1e-9) else "stalled"), it
                q, ft, f = step
                continue
            nu = max(nu * _NU_DOWN, 1.0) if alpha == 1.0 else nu * 4.0
            decrease = f - fn
            q, qt = qt, q
            ft, f = ftt, fn
            have_jac = False
            if decrease <= _STALL_DECREASE * f:
                stall += 1
                if stall >= 3:
                    return q, ft, ("converged" if met() else "unreachable"), it
                continue
            stall = 0
            if alpha != 1.0:
                continue
            # simplified-Newton (chord) steps with the same Jacobian and factorisation
            for _c in range(_CHORD):
                if it >= max_it or met():
                    break
                gc = e.dot(J)
                if posture:
                    gc += wp * (q - qref)
                if has_act:
                    gc[act] = 0.0
                dc, _info = dpotrs(L, gc)  # upper factor (the default)
                sub(q, dc, out=qt)
                ftc, fc = trial(qt)
                if fc >= f:
                    ft = evaluate(q, True)  # rejected: buffers back at q, with a fresh Jacobian
                    have_jac = True
                    break
                q, qt = qt, q
                it += 1
                fast = fc <= _CHORD_RATE * f
                ft, f = ftc, fc
                if not fast:  # accepted, but the Jacobian is too stale to go on with it
                    break
        return q, ft, ("converged" if met() else "max-iterations"), it

    def _gradient_step(self, plan: _Plan, q: np.ndarray, f: float, g: np.ndarray, wp: np.ndarray | None,
                       qref: np.ndarray | None, alpha0: float = 1.0) -> tuple[np.ndarray, float, float] | None:
        """One Armijo projected-gradient step from q (cost f, half gradient g): (q, goal cost, cost) or None.

        The evaluation buffers hold the accepted point (and an unknown trial point on None).
        """
        alpha = alpha0
        qt = np.empty(self.n)
        for _ in range(60):
            self._project(q - alpha * g, qt)
            step = qt - q
            if not np.any(step):
                return None
            ft = plan.evaluate(qt, True)
            fn = ft + _posture_cost(wp, qref, qt)
            if fn <= f + 2.0 * _ARMIJO * float(g @ step):
                return qt, ft, fn
            alpha *= 0.5
        return None

    def _run_gradient(self, plan: _Plan, q: np.ndarray, wp: np.ndarray | None, qref: np.ndarray | None,
                      max_it: int) -> tuple[np.ndarray, float, str, int]:
        """Plain gradient projection with Armijo backtracking along the projection arc."""
        q = q.copy()
        ft = plan.evaluate(q, True)
        f = ft + _posture_cost(wp, qref, q)
        alpha = 1.0
        stall = 0
        for it in range(max_it):
            if plan.met():
                return q, ft, "converged", it
            g = plan.e @ plan.J
            if wp is not None:
                g += wp * (q - qref)
            if self._stationary(q, g, 1e-14):
                return q, ft, "unreachable", it
            step = self._gradient_step(plan, q, f, g, wp, qref, alpha0=alpha * 4.0)
            if step is None:
                plan.evaluate(q, True)
                return q, ft, "stalled", it + 1
            q2, ft, f2 = step
            # next trial step length: four times the accepted one
            denom = float(np.abs(g).max())
            alpha = max(float(np.abs(q2 - q).max()) / denom if denom > 0 else 1.0, 1e-12)
            decrease = f - f2
            q, f = q2, f2
            if decrease <= 1e-14 * f:
                stall += 1
                if stall >= 5:
                    return q, ft, ("converged" if plan.met() else "unreachable"), it + 1
            else:
                stall = 0
        return q, ft, ("converged" if plan.met() else "max-iterations"), max_it

    def _project(self, x: np.ndarray, out: np.ndarray) -> np.ndarray:
        np.maximum(x, self._lo, out=out)
        return np.minimum(out, self._hi, out=out)

    def _stationary(self, q: np.ndarray, g: np.ndarray, tol: float = 1e-12) -> bool:
        pg = q - np.minimum(np.maximum(q - g, self._lo), self._hi)
        return float(np.abs(pg).max()) <= tol

    # ------------------------------------------------------------------ result
    def _result(self, plan: _Plan, goals: Sequence[Goal], q: np.ndarray, ft: float, status: str, iters: int,
                starts: int, t0: float, current: bool, wp: np.ndarray | None, qref: np.ndarray | None,
                seconds: float | None = None) -> IKResult:
        """The result for q (owned by the caller's run, so it is returned without a copy).

        ``current``: the evaluation buffers hold q (else it is evaluated again). The cost uses the
        goals' own weights, whatever the loop weakened.
        """
        if not current:  # the runs' outputs are projected already
            self._project(q, q)
        if not math.isfinite(sum(q.tolist())):  # cannot happen with finite inputs; never return NaN
            self._project(np.nan_to_num(q, nan=0.0), q)
            current = False
        if self._has_continuous:  # the angle in [-pi, pi): the same kinematics, so the buffers stay valid
            q[:] = np.where(self._continuous, np.mod(q + math.pi, 2 * math.pi) - math.pi, q)
        if not current:
            ft = plan.evaluate(q, False)
        terr = plan.errors()
        if plan.pos_only:
            ok = not terr or max(terr) <= plan.tol
        else:
            ok = all(err <= (plan.atol if kind == "orientation" else plan.tol)
                     for kind, err in zip(plan.kinds, terr, strict=True))
        if plan.posture_idx:
            errs = [0.0] * len(goals)
            for gi, err in zip(plan.task_idx, terr, strict=True):
                errs[gi] = err
            n = self.n
            for gi in plan.posture_idx:
                dq = q - goals[gi].q_ref
                errs[gi] = math.sqrt(float(dq.dot(dq)) / n)
        else:
            errs = terr
        if ok:
            status = "converged"
        elif status == "converged":
            status = "stalled"
        return _make_result(q, ok, status, iters, tuple(errs), ft + _posture_cost(wp, qref, q),
                            time.perf_counter() - t0 if seconds is None else seconds, starts, plan.goal_kinds)


def _posture_cost(wp: np.ndarray | None, qref: np.ndarray | None, q: np.ndarray) -> float:
    """sum_i w_i (q_i - q_ref_i)^2 (0 without a posture term)."""
    if wp is None:
        return 0.0
    dq = q - qref
    return float(wp.dot(dq * dq))


# ---------------------------------------------------------------------------- solve_ik
_CACHE = threading.local()  # per thread: WeakKeyDictionary skeleton -> {IKOptions: _Cached}
_OPTIONS: dict[tuple, IKOptions] = {}  # solve_ik's keyword arguments -> validated options
_MAX_CACHED = 16  # solvers per skeleton and thread (distinct options)


class _Cached:
    """A cached solver and the skeleton state it was built from."""

    __slots__ = ("solver", "state")

    def __init__(self, skeleton: Skeleton, options: IKOptions) -> None:
        self.solver = IKSolver(skeleton, options=options)
        self.state = _skeleton_state(skeleton)

    def serves(self, skeleton: Skeleton) -> bool:
        return self.state == _skeleton_state(skeleton)


def _skeleton_state(sk: Skeleton) -> tuple:
    """What a solver copies from a skeleton: its attributes by identity (the cached solver keeps them alive),
    the root joints and the model's size by value. A model edited in place needs nothing more: the solver
    runs the kinematics of the skeleton's own model, and what it derives from it (the reach test's data)
    it checks against the model by value when it uses it."""
    m = sk.model
    return (id(m), id(sk.lower), id(sk.upper), id(sk._rest), id(sk._frame_ids), sk.nq, m.njoints, m.nframes,
            tuple(np.asarray(sk.root_joints).tolist()))


def _cached_solver(skeleton: Skeleton, options: IKOptions) -> IKSolver:
    """The calling thread's solver for this skeleton and these options, built on first use.

    Rebuilt when the skeleton changed since (a replaced model or one of another size, limits, rest pose,
    root joints; a model edited in place is served as it is now); a second thread gets its own solver;
    the entries die with the skeleton.
    """
    try:
        per_skeleton = _CACHE.solvers
    except AttributeError:
        per_skeleton = _CACHE.solvers = weakref.WeakKeyDictionary()
    entries = per_skeleton.get(skeleton)
    if entries is None:
        entries = per_skeleton[skeleton] = {}
    hit = entries.get(options)
    if hit is not None and hit.serves(skeleton):
        return hit.solver
    if len(entries) >= _MAX_CACHED:
        entries.clear()
    hit = entries[options] = _Cached(skeleton, options)
    return hit.solver


def _options(method: str, tol: float, kwargs: dict) -> IKOptions:
    """IKOptions from solve_ik's arguments, memoised (validation costs more than a typical warm solve's overhead)."""
    try:
        key = (method, tol, *sorted(kwargs.items()))
        opts = _OPTIONS.get(key)
    except TypeError:  # an unhashable value: IKOptions says what is wrong with it
        key, opts = None, None
    if opts is None:
        try:
            opts = IKOptions(method=method, tol=tol, **kwargs)  # type: ignore[arg-type]
        except TypeError as e:
            raise InvalidParameter(f"solve_ik: {e}") from None
        if key is not None:
            if len(_OPTIONS) >= 256:
                _OPTIONS.clear()
            _OPTIONS[key] = opts
    return opts


def solve_ik(
    skeleton: Skeleton,
    goals: Sequence[Goal],
    q0: np.ndarray | None = None,
    *,
    method: Literal["lm", "gradient"] = "lm",
    tol: float = 1e-3,
    options: IKOptions | None = None,
    **kwargs: object,
) -> IKResult:
    """Solve one IK problem.

    As fast as a reused :class:`IKSolver`: the call is served by a solver cached per skeleton,
    options and thread (rebuilt when the skeleton changes), and the answer does not depend on
    earlier calls.

    Args:
        skeleton: the skeleton.
        goals: PositionGoal / OrientationGoal / LineGoal / PostureGoal objects.
        q0: start configuration (nq,) [rad], default the rest pose.
        method: ``"lm"`` or ``"gradient"``.
        tol: position tolerance [m].
        options: full options (overrides method, tol and kwargs when given).
        **kwargs: other :class:`IKOptions` fields (angle_tol, max_iterations, damping, restarts, ...).
    """
    if options is None:
        options = _options(method, tol, kwargs)
    elif not isinstance(options, IKOptions):
        raise InvalidParameter(f"solve_ik: options must be an IKOptions, got {type(options).__name__}")
    return _cached_solver(skeleton, options).solve(goals, q0)
