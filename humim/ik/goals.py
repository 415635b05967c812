"""IK goals: what a solve asks for, with their weights validated (and factored) once, at construction.

Residuals (rows of the stacked goal vector) and units:

* :class:`PositionGoal`: F(q) - target, 3 rows [m], world axes.
* :class:`OrientationGoal`: log(R R_target^T) (3 rows [rad]) or the two-axis form (6 rows, unitless).
* :class:`LineGoal`: the vector from the nearest point of a ray to the frame (3 rows [m]).
* :class:`PostureGoal`: sum_i w_i (q_i - q_ref_i)^2, a diagonal quadratic pull [1/rad^2].

A weight W (scalar, per-axis vector or SPD matrix) enters the cost as e^T W e = |S e|^2 with S^T S = W;
each goal keeps S in ``_s`` (a float, a (3,) vector or an upper-triangular (3, 3) factor) and its
structure key in ``_key`` (type, frame, form: what a solver caches its buffers under).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, Union

import numpy as np

from ..exceptions import InvalidParameter, ShapeError

__all__ = ["Goal", "LineGoal", "OrientationGoal", "PositionGoal", "PostureGoal"]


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
