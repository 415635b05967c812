"""Inverse kinematics with box joint limits: projected Levenberg–Marquardt and projected gradient.

Problem (Engell-Nørregård et al., VRIPHYS 2009)::

    min_q  sum_k (F_k(q) - g_k)^T W_k (F_k(q) - g_k)  +  sum_p (q - q_p)^T diag(w_p) (q - q_p)
    s.t.   lower <= q <= upper

``q`` is humim's joint vector (:mod:`humim.skeleton`), F_k the goal features (frame positions,
orientations, distances to a ray: :mod:`humim.ik.goals`), W_k symmetric positive definite weights.
The box constraint is enforced by projection P(q) = clip(q, lower, upper) at every step, and each
step is a backtracking (Armijo) line search along the projection arc q(a) = P(q + a d).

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
longer halve the goal cost) is weakened a hundredfold each time it is detected, within that start
only: every start, and the reported cost, use the goals' own weights.

Cold starts can end in local minima: ``IKOptions.restarts`` extra starts (the start point perturbed,
then uniform in the limits; a free root's virtual joints always perturbed near the start) are tried
within ``time_budget`` seconds, and the best result is kept. Restarts are skipped when a position
target lies beyond the reach of its chain (link lengths and prismatic travel from the first moving
joint), which is then reported as ``"unreachable"`` at once.

Errors reported per goal: metres for position and line goals, radians for orientation goals
(the angle of R_target^T R), and the RMS deviation [rad] from q_ref for posture goals.

Entry points: :func:`solve_ik` for one problem (served by a solver cached per skeleton, options and
thread), :class:`IKSolver` to hold one explicitly, :meth:`IKSolver.solve_batch` for many problems at
once (a particle filter's particles: :mod:`humim.ik.batch`). ``benchmarks/ik.py`` measures them.
"""

from .batch import IKBatchResult as IKBatchResult
from .goals import Goal as Goal
from .goals import LineGoal as LineGoal
from .goals import OrientationGoal as OrientationGoal
from .goals import PositionGoal as PositionGoal
from .goals import PostureGoal as PostureGoal
from .solver import STATUSES as STATUSES
from .solver import IKOptions as IKOptions
from .solver import IKResult as IKResult
from .solver import IKSolver as IKSolver
from .solver import solve_ik as solve_ik

__all__ = [
    "IKBatchResult",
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
