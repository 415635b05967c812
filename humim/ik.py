"""Inverse kinematics with box joint limits: projected gradient and projected Levenberg–Marquardt.

Problem (Engell-Nørregård et al., VRIPHYS 2009)::

    min_q  sum_k (F_k(q) - g_k)^T W_k (F_k(q) - g_k)  +  sum_p (q - q_p)^T diag(w_p) (q - q_p)
    s.t.   lower <= q <= upper

``q`` is humim's joint vector (:mod:`humim.skeleton`), F_k the goal features (frame positions,
orientations, distances to a ray), W_k symmetric positive definite weights. The box constraint is
enforced by projection P(q) = clip(q, lower, upper) at every step, and each step is a backtracking
(Armijo) line search along the projection arc q(a) = P(q + a d).

Methods (``IKOptions.method``):

* ``"gradient"``: d = -grad f, the plain gradient projection of the paper.
* ``"lm"`` (default): projected Levenberg–Marquardt. Variables at a bound whose gradient points
  outward form the active set and are held; on the free ones d solves
  (J^T W J + diag(w_p) + mu I) d = -grad f / 2 with mu = nu * damping * f (Levenberg–Marquardt
  damping proportional to the cost, nu adapted by the line search). Same box-constrained
  projected family, same projection-arc line search, far fewer iterations. After a unit step,
  up to three simplified-Newton ("chord") steps reuse the factorisation while the cost falls
  fast (each needs forward kinematics only).

The solver stops as soon as every goal is within tolerance. Goals come first: with ``lm``, a
posture pull that holds reachable goals away from tolerance (a biased optimum: unit steps that no
longer halve the goal cost) is weakened a hundredfold each time it is detected.

Cold starts can end in local minima: ``IKOptions.restarts`` extra starts (the start point perturbed,
then uniform in the limits) are tried within ``time_budget`` seconds, and the best result is kept.
Restarts are skipped when a position target lies beyond the reach of its chain (sum of the link
lengths from the first moving joint), which is then reported as ``"unreachable"`` at once.

Errors reported per goal: metres for position and line goals, radians for orientation goals
(the angle of R_target^T R), and the RMS deviation [rad] from q_ref for posture goals.

For many solves with the same goal structure (a particle filter), build one :class:`IKSolver` and
call :meth:`IKSolver.solve`: frame ids, buffers and the plan are cached per goal structure, and
matrix weights are validated and factored once (memoised by value; W = w I counts as a scalar).
Position goals with unit weights (+ one posture goal) run an inlined copy of the LM loop with the
same iterates. Typical cost on the 24-DoF body: ~0.06 ms warm, ~0.2 ms cold (benchmarks/ik.py).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal, Union

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dposv, dpotrs

from .exceptions import InvalidFrame, InvalidParameter, ShapeError
from .skeleton import Skeleton

try:  # np.count_nonzero without its Python wrapper (5x cheaper on small arrays)
    from numpy._core.multiarray import count_nonzero as _count_nonzero
except ImportError:  # numpy < 2
    _count_nonzero = np.count_nonzero

__all__ = [
    "IKOptions",
    "IKResult",
    "IKSolver",
    "LineGoal",
    "OrientationGoal",
    "PositionGoal",
    "PostureGoal",
    "Goal",
    "solve_ik",
    "STATUSES",
]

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


# ---------------------------------------------------------------------------- weights and checks
def _vector(value: object, n: int, what: str) -> np.ndarray:
    """float64 array of shape (n,), finite, else a humim error naming ``what``."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as e:
        raise InvalidParameter(f"{what} must be numeric, got {value!r}") from e
    if a.shape != (n,):
        raise ShapeError(f"{what} must have shape ({n},), got {a.shape}")
    if not np.isfinite(a).all():
        raise InvalidParameter(f"{what} must be finite, got {a}")
    return a


_SQRT_CACHE: dict[bytes, float | np.ndarray] = {}  # validated SPD weight (bytes) -> sqrt factor (read-only)


def _sqrt_weight(weight: object, dim: int, what: str) -> float | np.ndarray:
    """S with S^T S = W for a scalar, (dim,) vector or (dim, dim) SPD weight.

    Returns a float for a scalar weight, a (dim,) vector for a diagonal one, a (dim, dim) upper
    triangular matrix (Cholesky factor) for a full one.
    """
    if isinstance(weight, int | float | np.floating | np.integer) and not isinstance(weight, bool):
        w = float(weight)
        if not (math.isfinite(w) and w > 0.0):
            raise InvalidParameter(f"{what} must be a finite positive number, got {weight!r}")
        return math.sqrt(w)
    try:
        a = np.asarray(weight, dtype=float)
    except (TypeError, ValueError) as e:
        raise InvalidParameter(f"{what} must be a number, a ({dim},) vector or a ({dim},{dim}) matrix") from e
    if a.ndim == 0:
        return _sqrt_weight(float(a), dim, what)
    if a.shape == (dim, dim):  # the same matrix weight is typically passed call after call: memoised
        cached = _SQRT_CACHE.get(a.tobytes())
        if cached is not None:
            return cached
    if not np.isfinite(a).all():
        raise InvalidParameter(f"{what} must be finite, got {a}")
    if a.shape == (dim,):
        if np.any(a <= 0):
            raise InvalidParameter(f"{what} must be positive on every axis, got {a}")
        return np.sqrt(a)
    if a.shape == (dim, dim):
        if a[0, 0] > 0 and np.array_equal(a, a[0, 0] * np.eye(dim)):  # w I: a scalar weight
            sw = math.sqrt(float(a[0, 0]))
            _SQRT_CACHE[a.tobytes()] = sw  # type: ignore[assignment]
            return sw
        if not np.allclose(a, a.T, rtol=1e-9, atol=1e-12):
            raise InvalidParameter(f"{what} must be a symmetric (SPD) matrix, got {a.tolist()}")
        try:
            L = np.linalg.cholesky(a)
        except np.linalg.LinAlgError:
            raise InvalidParameter(f"{what} must be positive definite (SPD), got {a.tolist()}") from None
        S = np.ascontiguousarray(L.T)
        S.setflags(write=False)
        if len(_SQRT_CACHE) >= 256:
            _SQRT_CACHE.clear()
        _SQRT_CACHE[a.tobytes()] = S
        return S
    raise ShapeError(
        f"{what} must be a scalar, a ({dim},) vector or a ({dim},{dim}) SPD matrix, got shape {a.shape}"
    )


def _point(value: object, goal: object, name: str) -> np.ndarray:
    """A read-only copy of a finite 3-vector, field ``name`` of ``goal`` (named in the error messages)."""
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError) as e:
        raise InvalidParameter(f"{_goal_name(goal)}.{name} must be a numeric 3-vector, got {value!r}") from e
    if a.shape != (3,):
        raise ShapeError(f"{_goal_name(goal)}.{name} must have shape (3,), got {a.shape}")
    x, y, z = a.tolist()
    if not math.isfinite(x + y + z) and not np.isfinite(a).all():
        raise InvalidParameter(f"{_goal_name(goal)}.{name} must be finite, got {a}")
    a.setflags(write=False)
    return a


def _goal_name(goal: object) -> str:
    """``PositionGoal('head')``: how error messages name a goal (built only when an error is raised)."""
    return f"{type(goal).__name__}({goal.frame!r})"  # type: ignore[attr-defined]


# ---------------------------------------------------------------------------- goals
@dataclass(frozen=True, eq=False, init=False)
class PositionGoal:
    """The origin of ``frame`` at world point ``target`` [m].

    ``weight``: scalar, (3,) per world axis, or (3, 3) SPD matrix W (e.g. small along a camera's
    depth axis: W = R_cam^T diag(1, 1, 0.01) R_cam). Units 1/m^2 relative to other goals.
    """

    frame: str
    target: np.ndarray
    weight: float | np.ndarray = 1.0
    _s: float | np.ndarray = field(init=False, repr=False, compare=False)

    def __init__(self, frame: str, target: np.ndarray, weight: float | np.ndarray = 1.0) -> None:
        # written out: the generated frozen __init__ routes every field through object.__setattr__,
        # a third of the cost of a goal (built per solve by the trackers)
        d = self.__dict__
        d["frame"] = frame
        d["target"] = _point(target, self, "target")
        d["weight"] = weight
        if weight.__class__ is float and 0.0 < weight < math.inf:  # the common case, kept cheap
            d["_s"] = math.sqrt(weight)
        else:
            d["_s"] = _sqrt_weight(weight, 3, f"{_goal_name(self)}.weight")
        d["_key"] = (type(self), frame, None)  # plan-cache key (IKSolver._plan_key), not a dataclass field


@dataclass(frozen=True, eq=False)
class OrientationGoal:
    """The orientation of ``frame`` equal to ``rotation`` (3x3, frame -> world).

    ``form="log"``: residual log(R R_target^T) in world axes (3 rows, [rad]); ``weight`` scalar,
    (3,) or (3, 3) SPD. ``form="axes"``: the paper's two-axis form, residual R e_a - R_target e_a
    for the two frame axes ``axes`` (6 rows, unitless); the weight applies to each axis residual.
    """

    frame: str
    rotation: np.ndarray
    weight: float | np.ndarray = 1.0
    form: Literal["log", "axes"] = "log"
    axes: tuple[int, int] = (0, 2)
    _s: float | np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        what = f"OrientationGoal({self.frame!r})"
        try:
            R = np.array(self.rotation, dtype=float)
        except (TypeError, ValueError) as e:
            raise InvalidParameter(f"{what}.rotation must be a 3x3 matrix") from e
        if R.shape != (3, 3):
            raise ShapeError(f"{what}.rotation must have shape (3, 3), got {R.shape}")
        if not np.isfinite(R).all():
            raise InvalidParameter(f"{what}.rotation must be finite")
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise InvalidParameter(f"{what}.rotation is not a rotation matrix (R^T R != I or det < 0)")
        R.setflags(write=False)
        object.__setattr__(self, "rotation", R)
        if self.form not in ("log", "axes"):
            raise InvalidParameter(f"{what}.form must be 'log' or 'axes', got {self.form!r}")
        ax = tuple(int(a) for a in self.axes)
        if len(ax) != 2 or ax[0] == ax[1] or not all(0 <= a <= 2 for a in ax):
            raise InvalidParameter(f"{what}.axes must be two distinct frame axes in 0..2, got {self.axes!r}")
        object.__setattr__(self, "axes", ax)
        object.__setattr__(self, "_s", _sqrt_weight(self.weight, 3, f"{what}.weight"))
        object.__setattr__(self, "_key", (type(self), self.frame, self.form))  # plan-cache key


@dataclass(frozen=True, eq=False)
class LineGoal:
    """The origin of ``frame`` on the ray origin + s * direction, s >= 0 (world, [m]).

    E.g. a camera ray through an image point. Residual: the vector from the nearest ray point to
    the frame (3 rows, [m]; the component along the ray is zero in front of the origin).
    """

    frame: str
    origin: np.ndarray
    direction: np.ndarray
    weight: float | np.ndarray = 1.0
    _s: float | np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        what = f"LineGoal({self.frame!r})"
        object.__setattr__(self, "origin", _point(self.origin, self, "origin"))
        d = _vector(self.direction, 3, f"{what}.direction")
        nrm = float(np.linalg.norm(d))
        if nrm < 1e-12:
            raise InvalidParameter(f"{what}.direction must be a non-zero vector")
        d = d / nrm
        d.setflags(write=False)
        object.__setattr__(self, "direction", d)
        object.__setattr__(self, "_s", _sqrt_weight(self.weight, 3, f"{what}.weight"))
        object.__setattr__(self, "_key", (type(self), self.frame, None))  # plan-cache key


@dataclass(frozen=True, eq=False)
class PostureGoal:
    """A small pull toward ``q_ref`` (nq,): cost sum_i w_i (q_i - q_ref_i)^2, ``weight`` [1/rad^2].

    Keeps joints the other goals leave free from drifting (and makes the problem well posed). A
    weight w biases the reached goals by about w * |q - q_ref| / sigma_min(J)^2 metres: keep it
    small (1e-4 .. 1e-2) relative to position weights of 1. With ``method="lm"`` the goals take
    priority: when the pull holds reachable goals out of tolerance it is weakened (module docstring).
    """

    q_ref: np.ndarray
    weight: float | np.ndarray = 1e-3

    def __post_init__(self) -> None:
        try:
            q = np.array(self.q_ref, dtype=float)
        except (TypeError, ValueError) as e:
            raise InvalidParameter("PostureGoal.q_ref must be a numeric vector") from e
        if q.ndim != 1:
            raise ShapeError(f"PostureGoal.q_ref must be a vector (nq,), got shape {q.shape}")
        if not math.isfinite(sum(q.tolist())) and not np.isfinite(q).all():
            raise InvalidParameter("PostureGoal.q_ref must be finite")
        q.setflags(write=False)
        object.__setattr__(self, "q_ref", q)
        object.__setattr__(self, "_key", (type(self), None, None))  # plan-cache key
        w = self.weight
        if w.__class__ is float and 0.0 <= w < math.inf:  # the common case, kept cheap
            return
        w = np.array(w, dtype=float)
        if w.ndim not in (0, 1) or (w.ndim == 1 and w.shape != q.shape):
            raise ShapeError(f"PostureGoal.weight must be a scalar or have shape {q.shape}, got {w.shape}")
        if not np.isfinite(w).all() or np.any(w < 0):
            raise InvalidParameter(f"PostureGoal.weight must be finite and >= 0, got {self.weight!r}")


Goal = Union[PositionGoal, OrientationGoal, LineGoal, PostureGoal]  # noqa: UP007 - runtime alias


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
        seed: seed of the restart generator (the same seed gives the same results).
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
        cost: final objective value.
        time: wall-clock time of the solve [s].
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


# ---------------------------------------------------------------------------- the solver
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


class _Plan:
    """Per goal structure: frame ids, row slices, buffers, weight layout, reach data."""

    __slots__ = (
        "S_key",
        "S_cached",
        "fast",
        "bufs",
        "views",
        "goal_kinds",
        "kinds",
        "fids",
        "rows",
        "m",
        "e_raw",
        "J_raw",
        "e",
        "J",
        "JT",
        "scalar_s",
        "S_full",
        "unit",
        "task_idx",
        "posture_idx",
        "anchors",
        "reach",
        "pos_idx",
        "pos_only",
    )

    def __init__(self, solver: IKSolver, goals: Sequence[Goal]) -> None:
        sk = solver.skeleton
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
        self.fids = fids
        self.rows = rows
        self.m = m
        self.task_idx = task_idx
        self.posture_idx = posture_idx
        n = sk.nq
        self.e_raw = np.zeros(m)
        self.J_raw = np.zeros((m, n))
        self.e = self.e_raw
        self.J = self.J_raw
        self.JT = self.J_raw.T
        self.scalar_s = np.ones(m)
        self.S_full: np.ndarray | None = None
        self.S_key: tuple | None = None  # weight objects S_cached was built from
        self.S_cached: np.ndarray | None = None
        self.unit = True
        self.pos_idx = [k for k, kd in enumerate(kinds) if kd == "position"]
        self.pos_only = all(kd == "position" for kd in kinds)
        self.views = [(fid, self.e_raw[a:b], self.J_raw[a:b]) for fid, (a, b) in zip(fids, rows, strict=True)]
        self.fast = None  # (evaluate, items, posture state, e buffer) of IKSolver._make_fast_evaluate
        Hbuf = np.empty((n, n))
        self.bufs = (Hbuf, np.einsum("ii->i", Hbuf))  # normal matrix and a view of its diagonal
        # reach: a point fixed in the world on each chain and the longest distance the frame can be from it
        model = sk.model
        self.anchors, self.reach = [], []
        for fid in fids:
            fr = model.frames[fid]
            chain = [j for j in model.supports[fr.parentJoint] if j > 0]
            if not chain:
                self.anchors.append(None)
                self.reach.append(0.0)
                continue
            # the first moving joint of the chain hangs from the world: its origin never moves
            first = chain[0]
            total = sum(float(np.linalg.norm(model.jointPlacements[j].translation)) for j in chain[1:])
            total += float(np.linalg.norm(fr.placement.translation))
            self.anchors.append(tuple(float(v) for v in model.jointPlacements[first].translation))
            self.reach.append(total)


class IKSolver:
    """A reusable IK solver for one skeleton (see the module docstring for the maths).

    ``solve(goals, q0)`` validates cheaply, caches frame ids and buffers per goal structure (goal
    types and frames) and allocates no Pinocchio data per call. Not thread-safe: one solver per
    thread (it uses ``skeleton.copy()``'s own data).
    """

    def __init__(self, skeleton: Skeleton, *, options: IKOptions | None = None) -> None:
        self.skeleton = skeleton.copy()
        self.options = options if options is not None else IKOptions()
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
        self._rng = np.random.default_rng(self.options.seed)
        self._plans: dict[tuple, _Plan] = {}
        self._to_pin = self.skeleton.to_pinocchio
        self._diag = np.arange(n) * (n + 1)
        self._continuous = ~np.isfinite(self.lower)
        self._has_continuous = bool(self._continuous.any())
        self._ftask = [0.0]  # goal (non-posture) part of the last evaluated cost
        # the fast evaluators read frame positions through live views of data.oMf (pinocchio >= 3)
        self._fast_ok = _translations_are_views(self.data)
        self._use_unit_path = self._fast_ok  # the inlined loop for unit-weight position goals (tests turn it off)
        # what _run_lm_unit needs, in one tuple (one unpacking instead of many attribute lookups)
        self._unit_ctx = (
            self.model, self.data, None if self.skeleton._plain else self._to_pin, self._lo, self._hi, self._diag,
            pin.computeJointJacobians, pin.forwardKinematics, pin.updateFramePlacement, pin.getFrameJacobian,
            _LWA, np.subtract, np.maximum, np.minimum, _count_nonzero,
        )

    # ------------------------------------------------------------------ public
    def solve(self, goals: Sequence[Goal], q0: np.ndarray | None = None) -> IKResult:
        """Solve for ``goals`` from ``q0`` (default: the rest pose); q0 is clamped into the limits."""
        t0 = time.perf_counter()
        opt = self.options
        key = self._plan_key(goals)
        plan = self._plans.get(key)
        if plan is None:
            if not goals:
                raise InvalidParameter("solve() needs at least one goal")
            plan = _Plan(self, goals)
            self._plans[key] = plan
        n = self.n
        if plan.fast is not None and plan.unit and self._use_unit_path and opt.method == "lm":
            r = self._solve_unit(plan, goals, q0, t0)
            if r is not None:
                return r
        if q0 is None:
            q = self.skeleton.rest()
        else:
            try:
                q = np.array(q0, dtype=float)
            except (TypeError, ValueError) as e:
                raise InvalidParameter(f"q0 must be a numeric vector of shape ({n},)") from e
            if q.shape != (n,):
                raise ShapeError(
                    f"q0 must have shape ({n},) (joints {self.skeleton.joint_names[:3]}...), got {q.shape}"
                )
            if not math.isfinite(sum(q.tolist())) and not np.isfinite(q).all():
                bad = [self.skeleton.joint_names[i] for i in np.flatnonzero(~np.isfinite(q))]
                raise InvalidParameter(f"q0 is not finite at joints {bad}")
            np.maximum(q, self._lo, out=q)
            np.minimum(q, self._hi, out=q)
        self._prepare(plan, goals)
        max_it = opt.iterations
        if opt.method != "lm":
            run = self._run_gradient
        elif plan.pos_only and plan.unit and self._use_unit_path:
            run = self._run_lm_unit
        else:
            run = self._run_lm
        q_best, f_best, status, iters = run(plan, q, max_it)
        if status != "converged":  # the reach test only matters (and is only paid) after a failed start
            if not self._beyond_reach(plan):
                if opt.restarts > 0:
                    return self._finish_with_restarts(plan, goals, q, q_best, f_best, status, iters, t0)
            else:
                status = "unreachable"
        return self._result(plan, goals, q_best, status, iters, 1, t0, True, f_best)

    def _solve_unit(self, plan: _Plan, goals: Sequence[Goal], q0: np.ndarray | None, t0: float) -> IKResult | None:
        """:meth:`solve` for unit-weight position goals (+ one posture goal) when the plan is warm.

        The same steps with less Python: returns None (use the general path) when a goal has a
        non-unit weight, a restart is needed, or an input needs a detailed error message.
        """
        n = self.n
        items = plan.fast[1]
        posture = None
        k = 0
        for g in goals:
            if g.__class__ is PositionGoal:
                if g._s.__class__ is not float or g._s != 1.0:
                    return None
                items[k][1] = g.target
                k += 1
            elif posture is None:
                posture = g
            else:
                return None
        if q0 is None:
            return None
        q = np.array(q0, dtype=float)
        if q.shape != (n,) or not math.isfinite(sum(q.tolist())):
            return None  # the general path raises the detailed error
        np.maximum(q, self._lo, out=q)
        np.minimum(q, self._hi, out=q)
        pst = plan.fast[2]
        if posture is not None:
            if posture.q_ref.shape != (n,):
                return None
            w = posture.weight
            if w.__class__ is float:
                wp = np.full(n, w)
                has = w > 0.0
            else:
                wp = np.full(n, float(w)) if np.ndim(w) == 0 else np.array(w, dtype=float)
                has = bool(np.any(wp > 0))
            self._has_posture = has
            self._wp, self._qref = wp, posture.q_ref
            pst[0], pst[1], pst[2] = has, wp, posture.q_ref
        else:
            self._has_posture = False
            pst[0] = False
        self._goals = [g for g in goals if g.__class__ is PositionGoal] if posture is not None else goals
        self._pos_only = True
        self._tol2 = self.options.tol ** 2
        self._atol = self.options.angle_tol
        self._evaluate = plan.fast[0]  # type: ignore[method-assign]
        qb, fb, status, iters = self._run_lm_unit(plan, q, self.options.iterations)
        if status != "converged":
            if not self._beyond_reach(plan):
                if self.options.restarts > 0:
                    return self._finish_with_restarts(plan, goals, q, qb, fb, status, iters, t0)
            else:
                status = "unreachable"
        e = plan.e_raw.tolist()
        tol2 = self._tol2
        errs = []
        ok = True
        for i in range(0, len(e), 3):
            e2 = e[i] * e[i] + e[i + 1] * e[i + 1] + e[i + 2] * e[i + 2]
            errs.append(math.sqrt(e2))
            if e2 > tol2:
                ok = False
        if posture is not None:
            dq = qb - posture.q_ref
            errs.append(math.sqrt(float(dq @ dq) / n))
            if plan.goal_kinds[-1] != "posture":  # posture not last: fall back to the general layout
                return self._result(plan, goals, qb, status, iters, 1, t0, True, fb)
        if ok:
            status = "converged"
        elif status == "converged":
            status = "stalled"
        qb.setflags(write=False)
        r = object.__new__(IKResult)
        r.__dict__.update(q=qb, success=ok, status=status, iterations=iters, errors=tuple(errs), cost=fb,
                          time=time.perf_counter() - t0, starts=1, kinds=plan.goal_kinds)
        return r

    def _finish_with_restarts(self, plan: _Plan, goals: Sequence[Goal], q: np.ndarray, q_best: np.ndarray,
                              f_best: float, status: str, iters: int, t0: float) -> IKResult:
        """The restart loop of :meth:`solve`, after a failed first start."""
        opt = self.options
        n = self.n
        if opt.method != "lm":
            run = self._run_gradient
        elif plan.pos_only and plan.unit and self._use_unit_path:
            run = self._run_lm_unit
        else:
            run = self._run_lm
        starts = 1
        total_it = iters
        current = True
        deadline = t0 + opt.time_budget
        all_stationary = status == "unreachable"
        for k in range(opt.restarts):
            if time.perf_counter() > deadline:
                break
            if k == 0:
                qs = q + self._rng.normal(0.0, 0.3, n)
                np.minimum(np.maximum(qs, self._rand_lo, out=qs), self._rand_hi, out=qs)
            else:
                qs = self._rng.uniform(self._rand_lo, self._rand_hi)
            qk, fk, sk, ik = run(plan, qs, opt.iterations)
            starts += 1
            total_it += ik
            all_stationary = all_stationary and sk == "unreachable"
            current = False
            if sk == "converged" or fk < f_best:
                q_best, f_best, status = qk, fk, sk
                current = True
            if sk == "converged":
                break
        if status != "converged" and all_stationary:
            status = "unreachable"
        return self._result(plan, goals, q_best, status, total_it, starts, t0, current, f_best)

    def residual(self, goals: Sequence[Goal], q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Weighted residual S (F(q) - g) (m,) and its Jacobian S dF/dq (m, nq) of the non-posture goals.

        The objective is |S (F - g)|^2 plus the posture terms; rows follow the goal order (3 per position
        or line goal, 3 or 6 per orientation goal). For diagnostics and tests.
        """
        q = self.skeleton.check_q(q)
        key = self._plan_key(goals)
        plan = self._plans.get(key) or _Plan(self, goals)
        self._plans[key] = plan
        self._prepare(plan, goals)
        self._evaluate(plan, q, True)
        return plan.e.copy(), plan.J.copy()

    @staticmethod
    def _plan_key(goals: Sequence[Goal]) -> tuple:
        """The goal structure (types, frames, orientation forms) that a plan is cached under."""
        try:
            return tuple([g._key for g in goals])  # precomputed when the goals are built
        except AttributeError:  # not a goal: _Plan raises the error
            return tuple((type(g), getattr(g, "frame", None), getattr(g, "form", None)) for g in goals)

    def reset_rng(self, seed: int | None = None) -> None:
        """Restart the restart generator (``options.seed`` by default)."""
        self._rng = np.random.default_rng(self.options.seed if seed is None else seed)

    # ------------------------------------------------------------------ setup per call
    def _prepare(self, plan: _Plan, goals: Sequence[Goal]) -> None:
        """Targets, weights and the posture term of this call into the plan's layout."""
        n = self.n
        gl = [goals[i] for i in plan.task_idx] if plan.posture_idx else list(goals)
        self._goals = gl
        all_scalar, unit = True, True
        for g in gl:
            gs = g._s
            if gs.__class__ is not float:
                all_scalar = unit = False
                break
            if gs != 1.0:
                unit = False
        if unit:
            plan.unit = True
            plan.S_full = None
            plan.e, plan.J = plan.e_raw, plan.J_raw
        else:
            self._prepare_weights(plan, gl, all_scalar)
        self._pos_only = plan.pos_only
        if len(plan.posture_idx) == 1:
            pg = goals[plan.posture_idx[0]]
            if pg.q_ref.shape != (n,):
                raise ShapeError(
                    f"PostureGoal.q_ref must have shape ({n},) for this skeleton, got {pg.q_ref.shape}"
                )
            w = pg.weight
            wp = np.full(n, float(w)) if np.ndim(w) == 0 else np.array(w, dtype=float)  # own copy
            self._has_posture = bool(np.any(wp > 0))
            self._wp = wp
            self._qref = pg.q_ref
        elif plan.posture_idx:
            wp = np.zeros(n)
            qw = np.zeros(n)
            for i in plan.posture_idx:
                pg = goals[i]
                if pg.q_ref.shape != (n,):
                    raise ShapeError(
                        f"PostureGoal.q_ref must have shape ({n},) for this skeleton, got {pg.q_ref.shape}"
                    )
                w = np.broadcast_to(np.asarray(pg.weight, dtype=float), (n,))
                wp += w
                qw += w * pg.q_ref
            self._has_posture = bool(np.any(wp > 0))
            self._wp = wp
            self._qref = np.divide(qw, wp, out=np.zeros(n), where=wp > 0)
        else:
            self._has_posture = False
        self._tol2 = self.options.tol**2
        self._atol = self.options.angle_tol
        if plan.pos_only and self._fast_ok:
            self._make_fast_evaluate(plan)
        else:
            self.__dict__.pop("_evaluate", None)  # the generic method

    @staticmethod
    def _prepare_weights(plan: _Plan, gl: list, all_scalar: bool) -> None:
        """Weighted-residual layout: a row scale vector, or block-diagonal S for matrix weights."""
        if plan.e is plan.e_raw:
            plan.e = np.zeros(plan.m)
            plan.J = np.zeros_like(plan.J_raw)
        plan.unit = False
        s = plan.scalar_s
        full = False
        for g, (a, b) in zip(gl, plan.rows, strict=True):
            gs = g._s
            if isinstance(gs, float):
                s[a:b] = gs
            elif gs.ndim == 1:
                for o in range(a, b, 3):
                    s[o : o + 3] = gs
            else:
                full = True
        if not full:
            plan.S_full = None
            return
        key = tuple(g._s for g in gl)
        if plan.S_key is not None and all(x is y for x, y in zip(key, plan.S_key, strict=True)):
            plan.S_full = plan.S_cached  # the same weight objects as last call (memoised factors)
            return
        S = np.zeros((plan.m, plan.m))
        for g, (a, b) in zip(gl, plan.rows, strict=True):
            gs = g._s
            if isinstance(gs, float):
                S[a:b, a:b] = np.eye(b - a) * gs
            else:
                blk = np.diag(gs) if gs.ndim == 1 else gs
                for o in range(a, b, 3):
                    S[o : o + 3, o : o + 3] = blk
        plan.S_full = S
        plan.S_key, plan.S_cached = key, S

    def _beyond_reach(self, plan: _Plan) -> bool:
        """True when a position target is farther from its chain's fixed anchor than the chain can reach."""
        tol = self.options.tol
        goals = self._goals
        for k in plan.pos_idx:
            p = plan.anchors[k]
            if p is None:
                continue
            tx, ty, tz = goals[k].target.tolist()
            x, y, z = tx - p[0], ty - p[1], tz - p[2]
            r = plan.reach[k] + tol
            if x * x + y * y + z * z > r * r:
                return True
        return False

    # ------------------------------------------------------------------ kinematics and cost
    def _make_fast_evaluate(self, plan: _Plan) -> None:
        """Bind a lean evaluator for position-only goals with scalar weights (the tracker's case).

        Built once per plan and weight layout; each call only refreshes the targets and posture.
        """
        fast = plan.fast
        if fast is not None and fast[3] is plan.e:
            evaluate, items, pst = fast[0], fast[1], fast[2]
            for item, g in zip(items, self._goals, strict=True):
                item[1] = g.target
        else:
            evaluate, items, pst = self._build_fast_evaluate(plan)
            plan.fast = (evaluate, items, pst, plan.e)
        if self._has_posture:
            pst[0], pst[1], pst[2] = True, self._wp, self._qref
        else:
            pst[0] = False
        self._evaluate = evaluate  # type: ignore[method-assign]

    def _build_fast_evaluate(self, plan: _Plan):  # noqa: ANN202 - internal closure factory
        model, data = self.model, self.data
        plain = self.skeleton._plain
        to_pin = self._to_pin
        cjj, fk = pin.computeJointJacobians, pin.forwardKinematics
        ufp, gfj, lwa = pin.updateFramePlacement, pin.getFrameJacobian, _LWA
        # data.oMf[fid].translation is a live view into data: updateFramePlacement refreshes it in place
        items = [
            [fid, g.target, ev, Jv, data.oMf[fid].translation]
            for (fid, ev, Jv), g in zip(plan.views, self._goals, strict=True)
        ]
        e_raw, J_raw, ew, Jw = plan.e_raw, plan.J_raw, plan.e, plan.J
        unit = plan.unit
        s = plan.scalar_s
        s_col = s[:, None]
        mul, sub, dot = np.multiply, np.subtract, np.dot
        cell = self._ftask
        pst: list = [False, None, None]  # posture on, weights (nq,), reference (nq,)

        def evaluate(_plan: _Plan, q: np.ndarray, jac: bool) -> float:
            qp = q if plain else to_pin(q)
            if jac:
                cjj(model, data, qp)
                for fid, t, ev, Jv, T in items:
                    ufp(model, data, fid)
                    sub(T, t, out=ev)
                    Jv[:] = gfj(model, data, fid, lwa)[:3]
            else:
                fk(model, data, qp)
                for fid, t, ev, _Jv, T in items:
                    ufp(model, data, fid)
                    sub(T, t, out=ev)
            if not unit:
                S = plan.S_full
                if S is None:
                    mul(e_raw, s, out=ew)
                    if jac:
                        mul(J_raw, s_col, out=Jw)
                else:
                    dot(S, e_raw, out=ew)
                    if jac:
                        dot(S, J_raw, out=Jw)
            f = float(ew.dot(ew))
            if pst[0]:
                cell[0] = f
                dq = q - pst[2]
                f += float(pst[1].dot(dq * dq))
            return f

        return evaluate, items, pst

    def _evaluate(self, plan: _Plan, q: np.ndarray, jac: bool) -> float:
        """Residual into plan.e_raw / plan.e and, if jac, Jacobian into plan.J_raw / plan.J; the cost.

        plan.e and plan.J are the weighted (S e, S J) residual and Jacobian (aliases of the raw
        buffers when every weight is 1).
        """
        model, data = self.model, self.data
        qp = self._to_pin(q)
        e, J = plan.e_raw, plan.J_raw
        if jac:
            pin.computeJointJacobians(model, data, qp)
        else:
            pin.forwardKinematics(model, data, qp)
        self._evaluate_general(plan, jac)
        if plan.S_full is not None:
            np.dot(plan.S_full, e, out=plan.e)
            if jac:
                np.dot(plan.S_full, J, out=plan.J)
        elif not plan.unit:
            np.multiply(e, plan.scalar_s, out=plan.e)
            if jac:
                np.multiply(J, plan.scalar_s[:, None], out=plan.J)
        ew = plan.e
        f = float(ew.dot(ew))
        if self._has_posture:
            self._ftask[0] = f
            dq = q - self._qref
            f += float(self._wp.dot(dq * dq))
        return f

    def _evaluate_general(self, plan: _Plan, jac: bool) -> None:
        model, data = self.model, self.data
        e, J = plan.e_raw, plan.J_raw
        for g, kind, fid, (a, b) in zip(self._goals, plan.kinds, plan.fids, plan.rows, strict=True):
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
                    e[a : a + 3] = u0 - g.rotation[:, i0]
                    e[a + 3 : b] = u1 - g.rotation[:, i1]
                    if jac:
                        Ja = pin.getFrameJacobian(model, data, fid, _LWA)[3:]
                        J[a : a + 3] = -pin.skew(u0) @ Ja
                        J[a + 3 : b] = -pin.skew(u1) @ Ja

    def _errors(self, plan: _Plan) -> list[float]:
        """Per task goal error (m or rad) from the buffers of the last evaluation."""
        e = plan.e_raw
        if self._pos_only:
            E = e.reshape(-1, 3)
            return np.sqrt(np.einsum("ij,ij->i", E, E)).tolist()
        out = []
        for g, kind, fid, (a, _b) in zip(self._goals, plan.kinds, plan.fids, plan.rows, strict=True):
            if kind == "orientation":
                R = pin.updateFramePlacement(self.model, self.data, fid).rotation
                c = (float(np.trace(g.rotation.T @ R)) - 1.0) * 0.5
                out.append(math.acos(max(-1.0, min(1.0, c))))
            else:
                x, y, z = float(e[a]), float(e[a + 1]), float(e[a + 2])
                out.append(math.sqrt(x * x + y * y + z * z))
        return out

    def _met(self, plan: _Plan) -> bool:
        """All task goals within tolerance, judged on the unweighted residual of the last evaluation."""
        if self._pos_only:
            e = plan.e_raw.tolist()
            tol2 = self._tol2
            for i in range(0, len(e), 3):
                x, y, z = e[i], e[i + 1], e[i + 2]
                if x * x + y * y + z * z > tol2:
                    return False
            return True
        tol, atol = self.options.tol, self._atol
        for kind, err in zip(plan.kinds, self._errors(plan), strict=True):
            if err > (atol if kind == "orientation" else tol):
                return False
        return True

    def _gradient(self, plan: _Plan, q: np.ndarray) -> np.ndarray:
        """Half gradient of the cost: J^T W (F - g) + diag(w_p)(q - q_ref)."""
        g = plan.e @ plan.J
        if self._has_posture:
            g += self._wp * (q - self._qref)
        return g

    def _project(self, x: np.ndarray, out: np.ndarray) -> np.ndarray:
        np.maximum(x, self._lo, out=out)
        return np.minimum(out, self._hi, out=out)

    def _stationary(self, q: np.ndarray, g: np.ndarray, tol: float = 1e-12) -> bool:
        pg = q - np.minimum(np.maximum(q - g, self._lo), self._hi)
        return float(np.abs(pg).max()) <= tol

    # ------------------------------------------------------------------ methods
    def _run_lm(self, plan: _Plan, q: np.ndarray, max_it: int) -> tuple[np.ndarray, float, str, int]:
        """Projected Levenberg–Marquardt from q. Returns (q, cost, status, iterations).

        Each full iteration factors H = J^T W J + diag(w_p) + mu I on the free variables and
        line-searches along the projection arc; after a full (unit) step is accepted, up to
        ``_CHORD`` simplified-Newton steps reuse that factorisation (and Jacobian) while the cost
        keeps falling fast; they are accepted only if the cost drops by ``_CHORD_RATE``.
        On return the evaluation buffers hold the returned q.
        """
        opt = self.options
        lo, hi = self._lo, self._hi
        diag = self._diag
        mu = max(opt.damping, opt.min_damping)
        nu = 1.0
        mu_min = opt.min_damping
        posture = self._has_posture
        wp, qref = (self._wp, self._qref) if posture else (None, None)
        evaluate = self._evaluate
        cell = self._ftask
        ft_prev = math.inf
        alpha = 0.0
        q = q.copy()
        qt = np.empty(self.n)  # q and qt swap roles; the returned one belongs to the result
        Hbuf, Hdiag = plan.bufs
        f = evaluate(plan, q, True)
        have_jac = True
        stall = 0
        it = 0
        while it < max_it:
            if self._met(plan):
                return q, f, "converged", it
            if not have_jac:
                f = evaluate(plan, q, True)
                have_jac = True
            if posture:
                # goals first: a posture pull that holds the goals off (a biased optimum) is weakened
                ft_task = cell[0]
                if alpha == 1.0 and ft_task > _POSTURE_RATE * ft_prev:  # unit steps: the local regime
                    wp *= _POSTURE_SHRINK
                    dq = q - qref
                    f = ft_task + float(wp.dot(dq * dq))
                ft_prev = ft_task
            mu = max(nu * opt.damping * f, mu_min)
            J = plan.J
            g = plan.e.dot(J)
            H = J.T.dot(J, out=Hbuf)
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
            if np.count_nonzero(at_lo) or np.count_nonzero(at_hi):
                act = (at_lo & (g > 0.0)) | (at_hi & (g < 0.0))
                has_act = np.count_nonzero(act) > 0
            if has_act:
                g_free = np.where(act, 0.0, g)
                H[act, :] = 0.0
                H[:, act] = 0.0
                H.flat[diag[act]] = 1.0
            else:
                g_free = g
            accepted = False
            alpha = 1.0
            ft = f
            L = H
            for _retry in range(6):
                L, d, info = dposv(H, g_free)  # L: upper Cholesky factor (the defaults; keywords cost f2py 0.5 us)
                if info != 0:
                    Hdiag += 9.0 * mu
                    mu *= 10.0
                    if has_act:
                        H.flat[diag[act]] = 1.0
                    continue
                alpha = 1.0
                for _bt in range(10):
                    if alpha == 1.0:
                        np.subtract(q, d, out=qt)
                    else:
                        np.subtract(q, alpha * d, out=qt)
                    np.maximum(qt, lo, out=qt)
                    np.minimum(qt, hi, out=qt)
                    ft = evaluate(plan, qt, False)
                    if ft <= f + 2.0 * _ARMIJO * float(g.dot(qt - q)):  # Armijo along the projection arc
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
                evaluate(plan, q, True)
                q2, f2, ok = self._gradient_step(plan, q, f, g)
                if not ok:
                    evaluate(plan, q, True)
                    return q, f, ("unreachable" if self._stationary(q, g, 1e-9) else "stalled"), it
                q, f = q2, f2
                continue
            nu = max(nu * _NU_DOWN, 1.0) if alpha == 1.0 else nu * 4.0
            decrease = f - ft
            q, qt = qt, q
            f = ft
            have_jac = False
            if decrease <= _STALL_DECREASE * f:
                stall += 1
                if stall >= 3:
                    evaluate(plan, q, True)
                    status = "converged" if self._met(plan) else "unreachable"
                    return q, f, status, it
                continue
            stall = 0
            if alpha != 1.0:
                continue
            # simplified-Newton (chord) steps with the same Jacobian and factorisation
            for _c in range(_CHORD):
                if it >= max_it or self._met(plan):
                    break
                gc = plan.e.dot(J)
                if posture:
                    gc += wp * (q - qref)
                if has_act:
                    gc[act] = 0.0
                dc, _info = dpotrs(L, gc)  # upper factor (the default)
                np.subtract(q, dc, out=qt)
                np.maximum(qt, lo, out=qt)
                np.minimum(qt, hi, out=qt)
                fc = evaluate(plan, qt, False)
                if fc >= f:
                    evaluate(plan, q, True)  # rejected: buffers back at q, with a fresh Jacobian
                    have_jac = True
                    break
                q, qt = qt, q
                it += 1
                fast = fc <= _CHORD_RATE * f
                f = fc
                if not fast:  # accepted, but the Jacobian is too stale to go on with it
                    break
        if not have_jac:
            evaluate(plan, q, False)
        if self._met(plan):
            return q, f, "converged", it
        return q, f, "max-iterations", it

    def _run_lm_unit(self, plan: _Plan, q: np.ndarray, max_it: int) -> tuple[np.ndarray, float, str, int]:
        """:meth:`_run_lm` for position goals with unit weights (the tracker's call), kinematics inlined.

        Same iterates as :meth:`_run_lm` (tests check they agree); only Python overhead is removed.
        """
        model, data, to_pin, lo, hi, diag, cjj, fk, ufp, gfj, lwa, sub, vmax, vmin, cnz = self._unit_ctx
        # items: [frame id, target, residual view, Jacobian view, live view of data.oMf[fid].translation]
        items = plan.fast[1]
        e, J, JT = plan.e_raw, plan.J_raw, plan.JT
        m = plan.m
        tol2 = self._tol2
        opt = self.options
        damping, mu_min = opt.damping, opt.min_damping
        posture = self._has_posture
        wp, qref = (self._wp, self._qref) if posture else (None, None)
        Hbuf, Hdiag = plan.bufs
        nu = 1.0
        ft_prev = math.inf
        alpha = 0.0
        ft_task = 0.0
        q = q.copy()
        qt = np.empty(self.n)

        # evaluation at q with the Jacobian
        cjj(model, data, q if to_pin is None else to_pin(q))
        for fid, t, ev, Jv, T in items:
            ufp(model, data, fid)
            sub(T, t, out=ev)
            Jv[:] = gfj(model, data, fid, lwa)[:3]
        f = float(e.dot(e))
        if posture:
            ft_task = f
            dq = q - qref
            f += float(wp.dot(dq * dq))
        have_jac = True
        stall = 0
        it = 0
        while it < max_it:
            el = e.tolist()
            for i in range(0, m, 3):
                if el[i] * el[i] + el[i + 1] * el[i + 1] + el[i + 2] * el[i + 2] > tol2:
                    break
            else:
                return q, f, "converged", it
            if not have_jac:
                cjj(model, data, q if to_pin is None else to_pin(q))
                for fid, t, ev, Jv, T in items:
                    ufp(model, data, fid)
                    sub(T, t, out=ev)
                    Jv[:] = gfj(model, data, fid, lwa)[:3]
                f = float(e.dot(e))
                if posture:
                    ft_task = f
                    dq = q - qref
                    f += float(wp.dot(dq * dq))
                have_jac = True
            if posture:
                if alpha == 1.0 and ft_task > _POSTURE_RATE * ft_prev:
                    wp *= _POSTURE_SHRINK
                    dq = q - qref
                    f = ft_task + float(wp.dot(dq * dq))
                ft_prev = ft_task
            mu = max(nu * damping * f, mu_min)
            g = e.dot(J)
            H = JT.dot(J, out=Hbuf)
            if posture:
                g += wp * (q - qref)
                Hdiag += wp + mu
            else:
                Hdiag += mu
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
            ft = f
            L = H
            for _retry in range(6):
                L, d, info = dposv(H, g_free)  # upper factor, H kept (the defaults)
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
                    vmax(qt, lo, out=qt)
                    vmin(qt, hi, out=qt)
                    fk(model, data, qt if to_pin is None else to_pin(qt))
                    for fid, t, ev, _Jv, T in items:
                        ufp(model, data, fid)
                        sub(T, t, out=ev)
                    ft = float(e.dot(e))
                    if posture:
                        ft_task = ft
                        dq = qt - qref
                        ft += float(wp.dot(dq * dq))
                    if ft <= f + 2.0 * _ARMIJO * float(g.dot(qt - q)):
                        accepted = True
                        break
                    alpha *= 0.25
                if accepted:
                    break
                Hdiag += 9.0 * mu
                mu *= 10.0
                if has_act:
                    H.flat[diag[act]] = 1.0
            it += 1
            if not accepted:
                # the rare fallback runs the generic code (buffers restored at q first)
                f = self._evaluate(plan, q, True)
                q2, f2, ok = self._gradient_step(plan, q, f, g)
                if not ok:
                    self._evaluate(plan, q, True)
                    return q, f, ("unreachable" if self._stationary(q, g, 1e-9) else "stalled"), it
                q, f = q2, f2
                if posture:
                    ft_task = self._ftask[0]
                continue
            nu = max(nu * _NU_DOWN, 1.0) if alpha == 1.0 else nu * 4.0
            decrease = f - ft
            q, qt = qt, q
            f = ft
            have_jac = False
            if decrease <= _STALL_DECREASE * f:
                stall += 1
                if stall >= 3:
                    f = self._evaluate(plan, q, True)
                    status = "converged" if self._met(plan) else "unreachable"
                    return q, f, status, it
                continue
            stall = 0
            if alpha != 1.0:
                continue
            for _c in range(_CHORD):
                if it >= max_it:
                    break
                el = e.tolist()
                for i in range(0, m, 3):
                    if el[i] * el[i] + el[i + 1] * el[i + 1] + el[i + 2] * el[i + 2] > tol2:
                        break
                else:
                    return q, f, "converged", it
                gc = e.dot(J)
                if posture:
                    gc += wp * (q - qref)
                if has_act:
                    gc[act] = 0.0
                dc, _info = dpotrs(L, gc)
                sub(q, dc, out=qt)
                vmax(qt, lo, out=qt)
                vmin(qt, hi, out=qt)
                fk(model, data, qt if to_pin is None else to_pin(qt))
                for fid, t, ev, _Jv, T in items:
                    ufp(model, data, fid)
                    sub(T, t, out=ev)
                fc = float(e.dot(e))
                fc_task = fc
                if posture:
                    dq = qt - qref
                    fc += float(wp.dot(dq * dq))
                if fc >= f:
                    f = self._evaluate(plan, q, True)  # rejected: buffers back at q, with a fresh Jacobian
                    if posture:
                        ft_task = self._ftask[0]
                    have_jac = True
                    break
                ft_task = fc_task
                q, qt = qt, q
                it += 1
                fast = fc <= _CHORD_RATE * f
                f = fc
                if not fast:
                    break
        if not have_jac:
            f = self._evaluate(plan, q, False)
        if self._met(plan):
            return q, f, "converged", it
        return q, f, "max-iterations", it

    def _gradient_step(
        self, plan: _Plan, q: np.ndarray, f: float, g: np.ndarray, alpha0: float = 1.0
    ) -> tuple[np.ndarray, float, bool]:
        """One Armijo projected-gradient step; the buffers hold the accepted point when ok."""
        alpha = alpha0
        qt = np.empty(self.n)
        for _ in range(60):
            self._project(q - alpha * g, qt)
            step = qt - q
            if not np.any(step):
                return q, f, False
            ft = self._evaluate(plan, qt, True)
            if ft <= f + 2.0 * _ARMIJO * float(g @ step):
                return qt, ft, True
            alpha *= 0.5
        return q, f, False

    def _run_gradient(self, plan: _Plan, q: np.ndarray, max_it: int) -> tuple[np.ndarray, float, str, int]:
        """Plain gradient projection with Armijo backtracking along the projection arc."""
        q = q.copy()
        f = self._evaluate(plan, q, True)
        alpha = 1.0
        stall = 0
        for it in range(max_it):
            if self._met(plan):
                return q, f, "converged", it
            g = self._gradient(plan, q)
            if self._stationary(q, g, 1e-14):
                return q, f, "unreachable", it
            q2, f2, ok = self._gradient_step(plan, q, f, g, alpha0=alpha * 4.0)
            if not ok:
                self._evaluate(plan, q, True)
                return q, f, "stalled", it + 1
            # next trial step length: four times the accepted one
            denom = float(np.abs(g).max())
            alpha = max(float(np.abs(q2 - q).max()) / denom if denom > 0 else 1.0, 1e-12)
            decrease = f - f2
            q, f = q2, f2
            if decrease <= 1e-14 * f:
                stall += 1
                if stall >= 5:
                    return q, f, ("converged" if self._met(plan) else "unreachable"), it + 1
            else:
                stall = 0
        if self._met(plan):
            return q, f, "converged", max_it
        return q, f, "max-iterations", max_it

    # ------------------------------------------------------------------ result
    def _result(
        self,
        plan: _Plan,
        goals: Sequence[Goal],
        q: np.ndarray,
        status: str,
        iters: int,
        starts: int,
        t0: float,
        current: bool = False,
        f: float = 0.0,
    ) -> IKResult:
        """The result for q (owned by the caller's run, so it is returned without a copy)."""
        self._project(q, q)  # a no-op for the runs' outputs; guarantees the limits
        if self._has_continuous:
            q[:] = np.where(self._continuous, np.mod(q + math.pi, 2 * math.pi) - math.pi, q)
            current = False
        if not math.isfinite(sum(q.tolist())):  # cannot happen with finite inputs; never return NaN
            self._project(np.nan_to_num(q, nan=0.0), q)
            current = False
        if not current:
            f = self._evaluate(plan, q, False)
        tol, atol = self.options.tol, self._atol
        if self._pos_only and not plan.posture_idx:
            e = plan.e_raw.tolist()
            errs = [
                math.sqrt(e[i] * e[i] + e[i + 1] * e[i + 1] + e[i + 2] * e[i + 2])
                for i in range(0, len(e), 3)
            ]
            ok = max(errs) <= tol
        else:
            errs = [0.0] * len(goals)
            ok = True
            for gi, kind, err in zip(plan.task_idx, plan.kinds, self._errors(plan), strict=True):
                errs[gi] = err
                if err > (atol if kind == "orientation" else tol):
                    ok = False
            for gi in plan.posture_idx:
                dq = q - goals[gi].q_ref
                errs[gi] = math.sqrt(float(dq @ dq) / self.n)
        if ok:
            status = "converged"
        elif status == "converged":
            status = "stalled"
        q.setflags(write=False)
        # the frozen dataclass's __init__ would route every field through object.__setattr__
        r = object.__new__(IKResult)
        r.__dict__.update(
            q=q,
            success=ok,
            status=status,
            iterations=iters,
            errors=tuple(errs),
            cost=f,
            time=time.perf_counter() - t0,
            starts=starts,
            kinds=plan.goal_kinds,
        )
        return r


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
    """Solve one IK problem (a convenience wrapper around :class:`IKSolver`).

    Args:
        skeleton: the skeleton.
        goals: PositionGoal / OrientationGoal / LineGoal / PostureGoal objects.
        q0: start configuration (nq,), default the rest pose.
        method: ``"lm"`` or ``"gradient"``.
        tol: position tolerance [m].
        options: full options (overrides method, tol and kwargs when given).
        **kwargs: other :class:`IKOptions` fields (angle_tol, max_iterations, damping, restarts, ...).
    """
    if options is None:
        try:
            options = IKOptions(method=method, tol=tol, **kwargs)  # type: ignore[arg-type]
        except TypeError as e:
            raise InvalidParameter(f"solve_ik: {e}") from None
    return IKSolver(skeleton, options=options).solve(goals, q0)
