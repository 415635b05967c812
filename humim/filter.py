"""A generic sequential importance resampling (SIR) particle filter; it knows nothing of skeletons.

Overview
--------
The model is two objects (particles' ``FeynmanKac`` / ``SMC`` split), written as Protocols so that
tests and trackers can pass plain classes:

* a :class:`Proposal` with ``sample(rng, particles) -> Particles | ndarray`` that moves every
  particle from time t-1 to t (for a bootstrap filter: the motion model);
* an :class:`Observation` with ``log_likelihood(obs, particles) -> (N,)``.

Particles are a :class:`Particles` object: the state ``(N, d)`` plus an optional dict ``aux`` of
per-particle arrays ``{name: (N, ...)}`` (e.g. each particle's previous state for a second-order
motion model, or its own warm-start joint vector). Resampling takes the state and every aux array
with the same ancestor indices, so aux data always follows its particle.

One filter step (:meth:`ParticleFilter.step`) is predict -> weigh -> estimate -> resample-if-needed;
each piece is also a public method so a tracker may interleave its own work.

Weights
-------
Log-weights are accumulated and normalised with log-sum-exp (max subtraction), so a sharp likelihood
(log-likelihoods around -1e6) never underflows. ``-inf`` (and ``NaN``, counted in
``FilterStep.n_invalid``) log-likelihoods give a particle zero weight. If *every* particle has zero
weight, :class:`DegenerateWeights` is raised by default (``FilterOptions(on_degenerate="raise")``);
with ``on_degenerate="keep"`` the frame's likelihood is ignored instead (weights stay as they were
before weighing: uniform after a resampling) and the step is flagged ``degenerate=True`` with a
``-inf`` evidence increment. ``+inf`` log-likelihoods are a bug in the observation model and raise
:class:`~humim.exceptions.InvalidParameter`.

With normalised weights ``W_{t-1}`` carried over from the previous step, the log-evidence increment
is ``log sum_i W_{t-1,i} exp(loglik_i)`` -- the log of the mean likelihood right after a resampling.

Resampling
----------
Schemes are pure functions ``(W (N,), M, rng) -> ancestor indices (M,)`` in a registry
(:data:`RESAMPLING_SCHEMES`, :func:`register_resampling`): ``systematic`` (default),
``multinomial``, ``residual`` and ``stratified``. The filter resamples when
``ESS < ess_threshold * N``; ``ess_threshold=1`` resamples every step, ``0`` never.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .exceptions import HumimError, InvalidParameter, ShapeError

__all__ = [
    "RESAMPLING_SCHEMES",
    "DegenerateWeights",
    "Estimate",
    "FilterOptions",
    "FilterStep",
    "Observation",
    "ParticleFilter",
    "Particles",
    "Proposal",
    "ess",
    "log_ess",
    "logsumexp",
    "multinomial",
    "normalize_log_weights",
    "register_resampling",
    "resample",
    "resampling_names",
    "residual",
    "stratified",
    "systematic",
]


class DegenerateWeights(HumimError, FloatingPointError):
    """Every particle got zero weight (all log-likelihoods ``-inf`` or ``NaN``)."""


# ---------------------------------------------------------------------------------------- weights
def logsumexp(a: np.ndarray) -> float:
    """``log(sum(exp(a)))`` computed stably; ``-inf`` if every entry is ``-inf`` (or ``a`` is empty)."""
    a = np.asarray(a, dtype=float)
    if a.size == 0:
        return -math.inf
    m = float(np.max(a))
    if not math.isfinite(m):
        return m  # -inf (all zero) or +inf / nan, which propagate
    return m + math.log(float(np.sum(np.exp(a - m))))


def normalize_log_weights(log_weights: np.ndarray) -> tuple[np.ndarray, float]:
    """Normalise log-weights with log-sum-exp.

    Args:
        log_weights: (N,) unnormalised log-weights; ``-inf`` entries mean zero weight. Not modified.

    Returns:
        ``(log_W, log_total)``: normalised log-weights (N,) (``logsumexp(log_W) == 0``) and
        ``log(sum(exp(log_weights)))``.

    Raises:
        DegenerateWeights: every entry is ``-inf`` or ``NaN``.
    """
    lw = np.array(log_weights, dtype=float)  # a copy: never mutate the caller's array
    lw[np.isnan(lw)] = -np.inf
    m = float(np.max(lw)) if lw.size else -math.inf
    if not math.isfinite(m):
        if m == math.inf:
            raise InvalidParameter("log-weights contain +inf")
        raise DegenerateWeights(f"all {lw.size} log-weights are -inf or NaN: no particle has positive weight")
    shifted = lw - m  # exact for entries near the max (Sterbenz), so no precision is lost at -1e6
    log_sum = math.log(float(np.sum(np.exp(shifted))))
    return shifted - log_sum, m + log_sum


def ess(weights: np.ndarray) -> float:
    """Effective sample size ``(sum W)^2 / sum W^2`` of (N,) non-negative weights (scale-invariant)."""
    w = np.asarray(weights, dtype=float)
    s2 = float(np.sum(w * w))
    if not s2 > 0:
        raise InvalidParameter("ess: weights are all zero (or not finite)")
    return float(np.sum(w)) ** 2 / s2


def log_ess(log_weights: np.ndarray) -> float:
    """ESS computed from (N,) log-weights (normalised or not) without leaving the log domain."""
    lw = np.asarray(log_weights, dtype=float)
    return math.exp(2 * logsumexp(lw) - logsumexp(2 * lw))


# ------------------------------------------------------------------------------------- resampling
ResamplingScheme = Callable[[np.ndarray, int, np.random.Generator], np.ndarray]

#: Registered resampling schemes, name -> pure function ``(W (N,), M, rng) -> ancestors (M,)``.
RESAMPLING_SCHEMES: dict[str, ResamplingScheme] = {}


def register_resampling(name: str) -> Callable[[ResamplingScheme], ResamplingScheme]:
    """Decorator adding a scheme ``f(W, M, rng) -> (M,) int indices`` to :data:`RESAMPLING_SCHEMES`."""

    def deco(f: ResamplingScheme) -> ResamplingScheme:
        RESAMPLING_SCHEMES[name] = f
        return f

    return deco


def resampling_names() -> tuple[str, ...]:
    """Names of the registered resampling schemes."""
    return tuple(RESAMPLING_SCHEMES)


def _check_scheme(name: str) -> ResamplingScheme:
    try:
        return RESAMPLING_SCHEMES[name]
    except (KeyError, TypeError):
        raise InvalidParameter(
            f"unknown resampling scheme {name!r}; valid names: {', '.join(RESAMPLING_SCHEMES)}"
        ) from None


def _normalized(W: np.ndarray, M: int) -> np.ndarray:
    w = np.asarray(W, dtype=float)
    if w.ndim != 1 or w.size == 0:
        raise ShapeError(f"resampling weights must have shape (N,) with N >= 1, got {w.shape}")
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise InvalidParameter("resampling weights must be finite and non-negative")
    total = float(w.sum())
    if not total > 0:
        raise InvalidParameter("resampling weights sum to zero")
    if isinstance(M, bool) or not isinstance(M, int | np.integer) or M < 1:
        raise InvalidParameter(f"number of resampled particles M must be a positive integer, got {M!r}")
    return w / total


def _inverse_cdf(w: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Indices i with C[i-1] <= u < C[i] for uniforms ``u`` in [0, 1), C the cumulative weights."""
    cdf = np.cumsum(w)
    cdf /= cdf[-1]  # exactly 1 at the end; trailing zero-weight particles keep empty intervals
    return np.minimum(np.searchsorted(cdf, u, side="right"), w.size - 1)


@register_resampling("systematic")
def systematic(W: np.ndarray, M: int, rng: np.random.Generator) -> np.ndarray:
    """Systematic resampling: one uniform, M evenly spaced points ``(U + m) / M``.

    Particle i gets ``floor(M W_i)`` or ``ceil(M W_i)`` offspring (lowest variance of the four).
    """
    w = _normalized(W, M)
    return _inverse_cdf(w, (rng.random() + np.arange(M)) / M)


@register_resampling("stratified")
def stratified(W: np.ndarray, M: int, rng: np.random.Generator) -> np.ndarray:
    """Stratified resampling: one uniform in each of the M strata ``[m/M, (m+1)/M)``."""
    w = _normalized(W, M)
    return _inverse_cdf(w, (rng.random(M) + np.arange(M)) / M)


@register_resampling("multinomial")
def multinomial(W: np.ndarray, M: int, rng: np.random.Generator) -> np.ndarray:
    """Multinomial resampling: M independent draws from the categorical distribution W."""
    w = _normalized(W, M)
    return _inverse_cdf(w, rng.random(M))


@register_resampling("residual")
def residual(W: np.ndarray, M: int, rng: np.random.Generator) -> np.ndarray:
    """Residual resampling: ``floor(M W_i)`` deterministic copies, the rest multinomial on the residuals."""
    w = _normalized(W, M)
    mw = M * w
    counts = np.floor(mw).astype(np.int64)
    while counts.sum() > M:  # round-off guard (M W_i rounded up to an integer); practically never runs
        counts[np.argmax(counts - mw)] -= 1
    idx = np.repeat(np.arange(w.size), counts)
    rest = M - int(counts.sum())
    if rest > 0:
        res = np.maximum(mw - counts, 0.0)
        if not res.sum() > 0:
            res = w
        idx = np.concatenate([idx, _inverse_cdf(res / res.sum(), rng.random(rest))])
    return idx


def resample(name: str, W: np.ndarray, M: int, rng: np.random.Generator) -> np.ndarray:
    """Ancestor indices (M,) drawn from weights W (N,) with the scheme ``name``.

    Raises:
        InvalidParameter: unknown scheme (the message lists the valid names), bad weights or M.
    """
    return _check_scheme(name)(W, M, rng)


# -------------------------------------------------------------------------------------- particles
@dataclass
class Particles:
    """A particle set: states plus per-particle auxiliary arrays that travel with them.

    Attributes:
        state: (N, d) particle states (the filtered quantity; the estimate is taken over it).
        aux: name -> (N, ...) per-particle arrays (anything indexed by particle).
    """

    state: np.ndarray
    aux: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.state = np.asarray(self.state, dtype=float)
        if self.state.ndim != 2 or self.state.shape[0] == 0:
            raise ShapeError(f"particle states must have shape (N, d) with N >= 1, got {self.state.shape}")
        self.aux = {str(k): np.asarray(v) for k, v in dict(self.aux).items()}
        for k, v in self.aux.items():
            if v.ndim == 0 or v.shape[0] != self.n:
                raise ShapeError(f"aux array {k!r} must have shape ({self.n}, ...), got {v.shape}")

    @property
    def n(self) -> int:
        """Number of particles N."""
        return int(self.state.shape[0])

    @property
    def dim(self) -> int:
        """State dimension d."""
        return int(self.state.shape[1])

    def __len__(self) -> int:
        return self.n

    def take(self, indices: np.ndarray) -> Particles:
        """New particle set made of particles ``indices`` (M,) (state and every aux array; copies)."""
        idx = np.asarray(indices, dtype=np.int64)
        return Particles(self.state[idx], {k: v[idx] for k, v in self.aux.items()})

    def copy(self) -> Particles:
        """Deep copy."""
        return Particles(self.state.copy(), {k: v.copy() for k, v in self.aux.items()})

    def with_state(self, state: np.ndarray, **aux: np.ndarray) -> Particles:
        """Same particles with a new state (N, d) and some aux arrays replaced or added (others kept)."""
        new_aux = dict(self.aux)
        new_aux.update(aux)
        out = Particles(state, new_aux)
        if out.n != self.n:
            raise ShapeError(f"new particle states have {out.n} rows, expected {self.n}")
        return out


# ---------------------------------------------------------------------------------------- protocols
@runtime_checkable
class Proposal(Protocol):
    """Moves particles from time t-1 to t (for a bootstrap filter: samples the motion model)."""

    def sample(self, rng: np.random.Generator, particles: Particles) -> Particles | np.ndarray:
        """New particles: a :class:`Particles` (state and aux), or just the new (N, d) state (aux kept)."""
        ...


@runtime_checkable
class Observation(Protocol):
    """Scores particles against an observation."""

    def log_likelihood(self, obs: Any, particles: Particles) -> np.ndarray:
        """(N,) log p(obs | particle); ``-inf`` for impossible particles."""
        ...


# ------------------------------------------------------------------------------------------ options
DEGENERATE_POLICIES = ("raise", "keep")


@dataclass(frozen=True)
class FilterOptions:
    """Settings of :class:`ParticleFilter`.

    Attributes:
        resampling: name of a registered resampling scheme (see :func:`resampling_names`).
        ess_threshold: resample when ``ESS < ess_threshold * N``; in [0, 1]; 1 = every step, 0 = never.
        on_degenerate: what to do when every particle has zero likelihood: ``"raise"``
            :class:`DegenerateWeights`, or ``"keep"`` the previous weights and flag the step.
    """

    resampling: str = "systematic"
    ess_threshold: float = 0.5
    on_degenerate: str = "raise"

    def __post_init__(self) -> None:
        _check_scheme(self.resampling)
        thr = self.ess_threshold
        if isinstance(thr, bool) or not isinstance(thr, int | float) or not 0.0 <= float(thr) <= 1.0:
            raise InvalidParameter(f"FilterOptions.ess_threshold must be a number in [0, 1], got {thr!r}")
        object.__setattr__(self, "ess_threshold", float(thr))
        if self.on_degenerate not in DEGENERATE_POLICIES:
            raise InvalidParameter(f"FilterOptions.on_degenerate must be one of {DEGENERATE_POLICIES}, "
                                   f"got {self.on_degenerate!r}")


# ------------------------------------------------------------------------------------------ results
def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Estimate:
    """Point estimates of the current weighted particle set.

    Attributes:
        mean: (d,) weighted mean state.
        map: (d,) state of the maximum-weight particle.
        map_index: index of that particle in the particle set it was computed from.
        map_aux: that particle's aux entries (copies).
    """

    mean: np.ndarray
    map: np.ndarray
    map_index: int
    map_aux: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass(frozen=True)
class FilterStep:
    """Summary of one filter step.

    Attributes:
        t: time index (number of predictions made since :meth:`ParticleFilter.initialize`).
        ess: effective sample size after weighing, before resampling.
        resampled: whether the particles were resampled at the end of the step.
        mean: (d,) weighted mean state (before resampling).
        map: (d,) maximum-weight particle state.
        map_index: index of the MAP particle in the particle set *before* resampling (see
            ``ancestors`` to follow it; ``map_aux`` holds its aux arrays).
        log_evidence_increment: ``log sum_i W_{t-1,i} p(obs | particle i)`` (log mean likelihood after
            a resampling); ``-inf`` for a degenerate step.
        max_log_likelihood: largest finite particle log-likelihood (``-inf`` if none).
        n_invalid: number of particles with a ``-inf`` or ``NaN`` log-likelihood.
        degenerate: every particle had zero likelihood and the weights were kept.
        map_aux: aux entries of the MAP particle.
        ancestors: (N,) ancestor indices if resampled, else None.
    """

    t: int
    ess: float
    resampled: bool
    mean: np.ndarray
    map: np.ndarray
    map_index: int
    log_evidence_increment: float
    max_log_likelihood: float
    n_invalid: int = 0
    degenerate: bool = False
    map_aux: dict[str, np.ndarray] = field(default_factory=dict)
    ancestors: np.ndarray | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary (no ancestors, no aux)."""
        return {"t": self.t, "ess": self.ess, "resampled": self.resampled, "mean": self.mean.tolist(),
                "map": self.map.tolist(), "map_index": self.map_index,
                "log_evidence_increment": self.log_evidence_increment,
                "max_log_likelihood": self.max_log_likelihood, "n_invalid": self.n_invalid,
                "degenerate": self.degenerate}


# ------------------------------------------------------------------------------------------- filter
def _as_rng(rng: np.random.Generator | int) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, int | np.integer) and not isinstance(rng, bool):
        return np.random.default_rng(int(rng))
    raise InvalidParameter(
        f"rng must be a numpy.random.Generator or an integer seed, got {type(rng).__name__}")


class ParticleFilter:
    """Sequential importance resampling filter over a :class:`Proposal` and an :class:`Observation`.

    Usage::

        pf = ParticleFilter(proposal, observation, n_particles=500, rng=np.random.default_rng(0))
        pf.initialize(x0)                   # (N, d), or one state (d,) copied to all particles
        for obs in frames:
            step = pf.step(obs)             # predict, weigh, estimate, resample if ESS is low

    or the pieces ``predict()``, ``weigh(obs)``, ``estimate()``, ``resample_if_needed()``.

    Args:
        proposal: moves particles one time step.
        observation: scores particles (may be None if log-likelihoods are always passed to :meth:`weigh`).
        n_particles: number of particles N.
        options: :class:`FilterOptions`.
        rng: the only source of randomness (proposal and resampling), or an integer seed.
    """

    def __init__(
        self,
        proposal: Proposal,
        observation: Observation | None,
        *,
        n_particles: int,
        options: FilterOptions | None = None,
        rng: np.random.Generator | int,
    ) -> None:
        if isinstance(n_particles, bool) or not isinstance(n_particles, int | np.integer) or n_particles < 1:
            raise InvalidParameter(f"n_particles must be a positive integer, got {n_particles!r}")
        if not callable(getattr(proposal, "sample", None)):
            raise InvalidParameter(f"proposal {type(proposal).__name__} has no sample(rng, particles) method")
        if observation is not None and not callable(getattr(observation, "log_likelihood", None)):
            raise InvalidParameter(
                f"observation {type(observation).__name__} has no log_likelihood(obs, particles) method")
        self.proposal = proposal
        self.observation = observation
        self.n_particles = int(n_particles)
        self.options = options if options is not None else FilterOptions()
        if not isinstance(self.options, FilterOptions):
            raise InvalidParameter(f"options must be FilterOptions, got {type(self.options).__name__}")
        self.rng = _as_rng(rng)
        self._particles: Particles | None = None
        self._lw = np.full(self.n_particles, -math.log(self.n_particles))
        self._ll: np.ndarray | None = None
        self._weigh_info: dict[str, Any] = {}
        self._ancestors: np.ndarray | None = None
        self.t = 0
        self.log_evidence = 0.0

    # ------------------------------------------------------------------ state
    def initialize(
        self,
        particles: np.ndarray | Particles,
        aux: Mapping[str, np.ndarray] | None = None,
        log_weights: np.ndarray | None = None,
    ) -> None:
        """Set the initial particles (time t = 0) with uniform (or given) weights.

        Args:
            particles: (N, d) states, or a single state (d,) copied to every particle, or a
                :class:`Particles`.
            aux: per-particle arrays {name: (N, ...)}; if ``particles`` is a single state, each aux
                value is one particle's value and is copied to every particle.
            log_weights: optional (N,) initial log-weights (normalised here).
        """
        n = self.n_particles
        if isinstance(particles, Particles):
            p = particles.copy()
            if aux:
                p = p.with_state(p.state, **{k: np.array(v) for k, v in aux.items()})
        else:
            s = np.asarray(particles, dtype=float)
            aux = dict(aux or {})
            if s.ndim == 1:
                s = np.tile(s, (n, 1))
                aux = {k: np.repeat(np.asarray(v)[None], n, axis=0) for k, v in aux.items()}
            p = Particles(s.copy(), {k: np.array(v) for k, v in aux.items()})
        if p.n != n:
            raise ShapeError(f"initialize: got {p.n} particles, the filter has n_particles={n}")
        if not np.all(np.isfinite(p.state)):
            raise InvalidParameter("initialize: particle states must be finite")
        self._particles = p
        if log_weights is None:
            self._lw = np.full(n, -math.log(n))
        else:
            lw = np.asarray(log_weights, dtype=float)
            if lw.shape != (n,):
                raise ShapeError(f"initialize: log_weights must have shape ({n},), got {lw.shape}")
            self._lw = normalize_log_weights(lw)[0]
        self._ll = None
        self._weigh_info = {}
        self._ancestors = None
        self.t = 0
        self.log_evidence = 0.0

    def _require(self) -> Particles:
        if self._particles is None:
            raise HumimError("ParticleFilter: call initialize(particles) first")
        return self._particles

    @property
    def particles(self) -> Particles:
        """The current particle set (state (N, d) and aux)."""
        return self._require()

    @property
    def state(self) -> np.ndarray:
        """(N, d) current particle states."""
        return self._require().state

    @property
    def aux(self) -> dict[str, np.ndarray]:
        """Current per-particle aux arrays."""
        return self._require().aux

    @property
    def weights(self) -> np.ndarray:
        """(N,) normalised weights (a copy)."""
        return np.exp(self._lw)

    @property
    def log_weights(self) -> np.ndarray:
        """(N,) normalised log-weights (a copy)."""
        return self._lw.copy()

    @property
    def log_likelihood(self) -> np.ndarray | None:
        """(N,) log-likelihoods of the last :meth:`weigh` (NaN replaced by -inf), or None."""
        return None if self._ll is None else self._ll.copy()

    @property
    def ess(self) -> float:
        """Effective sample size of the current weights."""
        return log_ess(self._lw)

    def set_particles(self, state: np.ndarray | None = None, **aux: np.ndarray) -> None:
        """Replace the state (N, d) and/or some aux arrays of the current particles (weights kept)."""
        p = self._require()
        self._particles = p.with_state(p.state if state is None else state, **aux)

    def weighted_mean(self, values: np.ndarray) -> np.ndarray:
        """Weighted mean over particles of any (N, ...) array (e.g. an aux array)."""
        v = np.asarray(values, dtype=float)
        if v.ndim == 0 or v.shape[0] != self.n_particles:
            raise ShapeError(
                f"weighted_mean: values must have shape ({self.n_particles}, ...), got {v.shape}")
        return np.tensordot(np.exp(self._lw), v, axes=(0, 0))

    # ------------------------------------------------------------------ pieces
    def predict(self) -> Particles:
        """Move the particles one step with the proposal; increments ``t``. Returns the new particles."""
        p = self._require()
        out = self.proposal.sample(self.rng, p)
        if isinstance(out, Particles):
            new = out
            if new.n != self.n_particles:
                raise ShapeError(f"proposal returned {new.n} particles, expected {self.n_particles}")
        else:
            new = p.with_state(np.asarray(out, dtype=float))
        if new.state.shape[1] != p.dim:
            raise ShapeError(f"proposal returned states of dimension {new.state.shape[1]}, expected {p.dim}")
        self._particles = new
        self._ancestors = None
        self.t += 1
        return new

    def weigh(
        self,
        obs: Any = None,
        *,
        log_likelihood: np.ndarray | None = None,
        log_correction: np.ndarray | None = None,
    ) -> np.ndarray:
        """Multiply the weights by the likelihood of ``obs``; returns the normalised weights (N,).

        Args:
            obs: the observation passed to ``observation.log_likelihood(obs, particles)``.
            log_likelihood: precomputed (N,) log-likelihoods (then ``obs`` and the observation model
                are not used).
            log_correction: optional (N,) extra log-weight, e.g. ``log p(x|x') - log q(x|x')`` of a
                non-bootstrap proposal (added to the weights, not to ``max_log_likelihood``).

        Raises:
            DegenerateWeights: every particle has zero likelihood and ``on_degenerate="raise"``.
            InvalidParameter: a ``+inf`` log-likelihood.
        """
        p = self._require()
        n = self.n_particles
        if log_likelihood is None:
            if self.observation is None:
                raise InvalidParameter("weigh: no observation model; pass log_likelihood=")
            log_likelihood = self.observation.log_likelihood(obs, p)
        ll = np.array(log_likelihood, dtype=float)  # a copy: the caller's array is never modified
        if ll.shape != (n,):
            raise ShapeError(f"log-likelihoods must have shape ({n},), got {ll.shape}")
        if np.any(ll == np.inf):
            bad = np.flatnonzero(ll == np.inf)[:10].tolist()
            raise InvalidParameter(f"log-likelihood is +inf for particle(s) {bad} at t={self.t}")
        n_nan = int(np.isnan(ll).sum())
        ll[np.isnan(ll)] = -np.inf
        n_invalid = int(np.sum(ll == -np.inf))
        self._ll = ll
        finite = ll[np.isfinite(ll)]
        max_ll = float(finite.max()) if finite.size else -math.inf
        # subtract the max first: log-likelihoods of -1e6 would otherwise lose ~1e-10 in the sum
        lw = self._lw + (ll - max_ll if finite.size else ll)
        if log_correction is not None:
            c = np.asarray(log_correction, dtype=float)
            if c.shape != (n,):
                raise ShapeError(f"log_correction must have shape ({n},), got {c.shape}")
            if np.any(c == np.inf):
                raise InvalidParameter(f"log_correction is +inf at t={self.t}")
            lw = lw + np.where(np.isnan(c), -np.inf, c)
        shift = logsumexp(lw)
        degenerate = not math.isfinite(shift)
        total = shift + max_ll if not degenerate else shift
        if degenerate:
            if self.options.on_degenerate == "raise":
                raise DegenerateWeights(
                    f"all {n} particles have zero likelihood at t={self.t} ({n_nan} NaN, "
                    f"{n_invalid - n_nan} -inf log-likelihoods); use FilterOptions(on_degenerate='keep') "
                    f"to ignore such frames")
            inc = -math.inf
        else:
            self._lw = lw - shift
            inc = total
        self.log_evidence += inc
        self._weigh_info = {"log_evidence_increment": inc, "max_log_likelihood": max_ll,
                            "n_invalid": n_invalid, "degenerate": degenerate, "ess": log_ess(self._lw)}
        return np.exp(self._lw)

    def estimate(self) -> Estimate:
        """Weighted mean and maximum-weight particle of the current weighted particles."""
        p = self._require()
        W = np.exp(self._lw)
        i = int(np.argmax(self._lw))
        return Estimate(_frozen(W @ p.state), _frozen(p.state[i]), i,
                        {k: _frozen(v[i]) for k, v in p.aux.items()})

    def resample(self) -> np.ndarray:
        """Resample now (state and aux with the same ancestors); weights become uniform. Returns ancestors."""
        p = self._require()
        idx = resample(self.options.resampling, np.exp(self._lw), self.n_particles, self.rng)
        self._particles = p.take(idx)
        self._lw = np.full(self.n_particles, -math.log(self.n_particles))
        self._ancestors = idx
        return idx

    def needs_resampling(self) -> bool:
        """Whether ``ESS < ess_threshold * N`` (always for threshold 1, never for 0)."""
        thr = self.options.ess_threshold
        if thr <= 0.0:
            return False
        return thr >= 1.0 or self.ess < thr * self.n_particles

    def resample_if_needed(self) -> bool:
        """Resample if :meth:`needs_resampling`; returns whether it did."""
        if self.needs_resampling():
            self.resample()
            return True
        return False

    # ------------------------------------------------------------------ whole steps
    def step(self, obs: Any = None, *, log_likelihood: np.ndarray | None = None) -> FilterStep:
        """One step: predict, weigh ``obs``, estimate, resample if needed."""
        self.predict()
        return self.update(obs, log_likelihood=log_likelihood)

    def update(self, obs: Any = None, *, log_likelihood: np.ndarray | None = None) -> FilterStep:
        """Weigh, estimate and resample-if-needed without predicting (e.g. for the frame at t = 0)."""
        self.weigh(obs, log_likelihood=log_likelihood)
        est = self.estimate()
        info = self._weigh_info
        resampled = self.resample_if_needed()
        return FilterStep(
            t=self.t, ess=float(info["ess"]), resampled=resampled, mean=est.mean, map=est.map,
            map_index=est.map_index, log_evidence_increment=float(info["log_evidence_increment"]),
            max_log_likelihood=float(info["max_log_likelihood"]), n_invalid=int(info["n_invalid"]),
            degenerate=bool(info["degenerate"]), map_aux=est.map_aux,
            ancestors=_frozen(self._ancestors) if resampled and self._ancestors is not None else None,
        )

    def run(self, observations: Iterable[Any]) -> Iterator[FilterStep]:
        """Yield :meth:`step` for every observation."""
        for obs in observations:
            yield self.step(obs)
