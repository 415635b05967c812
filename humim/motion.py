"""Motion models p(s_t | s_{t-1}, s_{t-2}): second-order linear extrapolation plus Gaussian noise.

The model of Engell-Nørregård et al. (VRIPHYS 2009), Eq. 7::

    s_t = s_{t-1} + λ (s_{t-1} - s_{t-2}) + ε,   ε ~ N(0, diag(σ²))

with per-dimension noise σ (d,) and a velocity damping factor λ in [0, 1] (λ = 1 is Eq. 7
exactly, λ = 0 a random walk). It works in any state space: joint angles [rad] (with the URDF box
limits ``lower``/``upper``) or end-effector positions [m, world] (no limits, or an optional box).

Limits: the previous states are clamped into the box before extrapolating and the new state is
clamped after the noise is added. The velocity of the next step, ``s_t - s_{t-1}``, is then the
velocity actually travelled: a joint that reaches its limit stops there instead of carrying a
phantom velocity that keeps pushing it outwards.

:class:`SecondOrderProposal` adapts the model to :class:`humim.filter.ParticleFilter`: each particle
keeps its previous state ``s_{t-1}`` in the aux array ``"prev"`` (resampled with it).
"""

from __future__ import annotations

import math
from dataclasses import KW_ONLY, dataclass

import numpy as np

from .exceptions import InvalidParameter, ShapeError
from .filter import Particles

__all__ = ["SecondOrderMotion", "SecondOrderProposal"]


def _vector(value: object, name: str, *, allow_inf: bool = False) -> np.ndarray:
    try:
        a = np.atleast_1d(np.asarray(value, dtype=float))
    except (TypeError, ValueError) as e:
        raise InvalidParameter(f"SecondOrderMotion.{name} is not numeric: {value!r}") from e
    if a.ndim != 1:
        raise ShapeError(f"SecondOrderMotion.{name} must be a scalar or shape (d,), got {a.shape}")
    if np.any(np.isnan(a)) or (not allow_inf and not np.all(np.isfinite(a))):
        raise InvalidParameter(f"SecondOrderMotion.{name} must be {'' if allow_inf else 'finite and '}"
                               f"not NaN: {a.tolist()}")
    a = a.copy()
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class SecondOrderMotion:
    """Second-order (constant-velocity) motion with Gaussian noise and optional box limits.

    Attributes:
        sigma: noise standard deviation per dimension, (d,) or a scalar for every dimension
            [state units: rad or m per step].
        lower, upper: optional box limits (d,) (scalars broadcast; ``-inf``/``inf`` allowed).
        damping: velocity factor λ in [0, 1]; 1 = pure Eq. 7, 0 = random walk.
    """

    sigma: np.ndarray
    _: KW_ONLY
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None
    damping: float = 1.0

    def __post_init__(self) -> None:
        sigma = _vector(self.sigma, "sigma")
        if np.any(sigma < 0):
            raise InvalidParameter(f"SecondOrderMotion.sigma must be >= 0, got {sigma.tolist()}")
        object.__setattr__(self, "sigma", sigma)
        lo = None if self.lower is None else _vector(self.lower, "lower", allow_inf=True)
        hi = None if self.upper is None else _vector(self.upper, "upper", allow_inf=True)
        sizes = {a.size for a in (sigma, lo, hi) if a is not None and a.size != 1}
        if len(sizes) > 1:
            raise ShapeError(
                f"SecondOrderMotion: sigma, lower and upper have different sizes {sorted(sizes)}")
        if lo is not None and hi is not None:
            lo_b, hi_b = np.broadcast_arrays(lo, hi)
            if np.any(lo_b > hi_b):
                bad = np.flatnonzero(lo_b > hi_b).tolist()
                raise InvalidParameter(f"SecondOrderMotion: lower > upper in dimension(s) {bad}")
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)
        d = self.damping
        if isinstance(d, bool) or not isinstance(d, int | float) or not 0.0 <= float(d) <= 1.0:
            raise InvalidParameter(f"SecondOrderMotion.damping must be a number in [0, 1], got {d!r}")
        object.__setattr__(self, "damping", float(d))

    @property
    def dim(self) -> int | None:
        """State dimension d, or None if every parameter is a scalar (any d)."""
        sizes = [a.size for a in (self.sigma, self.lower, self.upper) if a is not None and a.size != 1]
        return sizes[0] if sizes else None

    @property
    def has_limits(self) -> bool:
        """Whether a box is set."""
        return self.lower is not None or self.upper is not None

    def _check(self, s: np.ndarray, name: str) -> np.ndarray:
        a = np.asarray(s, dtype=float)
        if a.ndim != 2:
            raise ShapeError(f"SecondOrderMotion: {name} must have shape (N, d), got {a.shape}")
        d = self.dim
        if d is not None and a.shape[1] != d:
            raise ShapeError(f"SecondOrderMotion: {name} has dimension {a.shape[1]}, the model has {d}")
        return a

    def clamp(self, s: np.ndarray) -> np.ndarray:
        """States clamped into the box (a copy; unchanged if no limits)."""
        out = np.array(s, dtype=float)
        if self.lower is not None:
            np.maximum(out, self.lower, out=out)
        if self.upper is not None:
            np.minimum(out, self.upper, out=out)
        return out

    def within_limits(self, s: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """(N,) whether each state (N, d) lies in the box (within ``tol``)."""
        s = np.asarray(s, dtype=float)
        ok = np.ones(s.shape[:-1], dtype=bool)
        if self.lower is not None:
            ok &= np.all(s >= self.lower - tol, axis=-1)
        if self.upper is not None:
            ok &= np.all(s <= self.upper + tol, axis=-1)
        return ok

    def mean(self, s_prev: np.ndarray, s_prev2: np.ndarray) -> np.ndarray:
        """Prediction ``s1 + λ (s1 - s2)`` (N, d) from the clamped previous states (not clamped itself)."""
        s1 = self._check(s_prev, "s_prev")
        s2 = np.broadcast_to(np.asarray(s_prev2, dtype=float), s1.shape)
        if self.has_limits:
            s1, s2 = self.clamp(s1), self.clamp(s2)
        return s1 + self.damping * (s1 - s2)

    def sample(self, rng: np.random.Generator, s_prev: np.ndarray, s_prev2: np.ndarray) -> np.ndarray:
        """Draw s_t (N, d) given s_{t-1} (N, d) and s_{t-2} (N, d) or (d,); clamped to the box."""
        m = self.mean(s_prev, s_prev2)
        s = m + np.broadcast_to(self.sigma, m.shape) * rng.standard_normal(m.shape)
        return self.clamp(s) if self.has_limits else s

    def logpdf(self, s: np.ndarray, s_prev: np.ndarray, s_prev2: np.ndarray) -> np.ndarray:
        """(N,) log N(s; mean(s_prev, s_prev2), diag σ²) -- the *unclamped* Gaussian density.

        Clamped samples put a point mass on the box faces that this density ignores. Dimensions
        with σ = 0 contribute 0 if ``s`` equals the mean there (within 1e-12) and ``-inf`` otherwise.
        """
        m = self.mean(s_prev, s_prev2)
        x = np.broadcast_to(np.asarray(s, dtype=float), m.shape)
        sig = np.broadcast_to(self.sigma, m.shape)
        r = x - m
        pos = sig > 0
        safe = np.where(pos, sig, 1.0)
        terms = np.where(pos, -0.5 * (r / safe) ** 2 - np.log(safe) - 0.5 * math.log(2 * math.pi), 0.0)
        out = terms.sum(axis=1)
        off = np.any(~pos & (np.abs(r) > 1e-12), axis=1)
        out[off] = -np.inf
        return out


@dataclass(frozen=True)
class SecondOrderProposal:
    """A :class:`humim.filter.Proposal` sampling :class:`SecondOrderMotion`.

    Each particle keeps its previous state s_{t-1} in ``aux[prev_key]`` (N, d); ``sample`` returns
    particles whose state is s_t and whose ``aux[prev_key]`` is the old state. Other aux arrays are
    kept. Start with :meth:`initial_aux` (zero velocity) or any (N, d) previous states.
    """

    motion: SecondOrderMotion
    prev_key: str = "prev"

    def initial_aux(self, state: np.ndarray) -> dict[str, np.ndarray]:
        """Aux for :meth:`ParticleFilter.initialize` giving zero initial velocity: ``{prev_key: state}``."""
        return {self.prev_key: np.array(state, dtype=float)}

    def sample(self, rng: np.random.Generator, particles: Particles) -> Particles:
        """Particles at t from particles at t-1 (state s_{t-1}, ``aux[prev_key]`` s_{t-2})."""
        if self.prev_key not in particles.aux:
            raise InvalidParameter(
                f"SecondOrderProposal: particles have no aux array {self.prev_key!r} (previous state); "
                f"have {sorted(particles.aux)}; initialize the filter with aux=proposal.initial_aux(x0)")
        s1 = particles.state
        if self.motion.has_limits:
            s1 = self.motion.clamp(s1)
        new = self.motion.sample(rng, s1, particles.aux[self.prev_key])
        return particles.with_state(new, **{self.prev_key: s1.copy()})
