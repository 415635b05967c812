"""Earth mover's distances (1-Wasserstein) between histograms.

* :func:`emd_1d` — closed form on a line: ``sum_i |F_i| (x_{i+1} - x_i)`` with ``F`` the cumulative
  difference of the two histograms in the order of the bin positions ``x``.
* :func:`emd_circular` — closed form on a circle with equal bins: ``Δ sum_i |F_i - median(F)|``
  (Rabin, Delon & Gousseau 2011; Werman et al. 1985).
* :class:`SlicedEMD` — for histograms whose bins sit at points of the plane (the polar colour and
  texture grids of :mod:`humim.observation.features`): the mean over ``K`` equally spaced
  directions of the exact 1-D EMD of the histograms projected on each direction (the *sliced*
  Wasserstein distance). Why not the full 2-D EMD: it is a linear program per limb and particle
  (``cv2.EMD`` takes ~20–100 µs for ~40 bins; the tracker needs ~12 limbs x 5000 particles per frame),
  whereas the sliced form is a few vectorised cumulative sums for all limbs and particles at once.
  It is a metric on distributions of the plane, and since each projection is 1-Lipschitz it never
  exceeds the 2-D EMD with Euclidean ground distance (tested). Each 1-D term is exact: mass
  projects to the cell centres' positions, no re-binning.
* :func:`polar_marginal_emd` — the alternative of the papers' 1-D histograms: on a polar grid,
  the circular EMD of the angle marginal (hue, or edge orientation; each cell weighted by its
  radius, i.e. saturation or edge strength, so grey or flat pixels do not vote for an angle)
  plus the linear EMD of the radius marginal (saturation, or edge strength), averaged.
* :func:`emd_exact` — the 2-D EMD with Euclidean ground distance via ``cv2.EMD`` (reference).

All functions normalise each histogram to unit mass first; an all-zero histogram is invalid.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from ..exceptions import InvalidParameter, ShapeError


def _normalise(h: np.ndarray, name: str) -> np.ndarray:
    h = np.asarray(h, dtype=float)
    if np.any(h < 0) or not np.all(np.isfinite(h)):
        raise InvalidParameter(f"histogram {name} must be finite and non-negative")
    s = h.sum(axis=-1, keepdims=True)
    if np.any(s <= 0):
        raise InvalidParameter(f"histogram {name} has zero mass")
    return h / s


def emd_1d(p: np.ndarray, q: np.ndarray, positions: np.ndarray | None = None) -> np.ndarray:
    """EMD between histograms (..., n) on a line; bin i at ``positions[i]`` (default: i, unit spacing).

    Returns (...) in the units of ``positions``.
    """
    p, q = _normalise(p, "p"), _normalise(q, "q")
    if p.shape[-1] != q.shape[-1]:
        raise ShapeError(f"histograms have {p.shape[-1]} and {q.shape[-1]} bins")
    n = p.shape[-1]
    x = np.arange(n, dtype=float) if positions is None else np.asarray(positions, dtype=float)
    if x.shape != (n,):
        raise ShapeError(f"positions must have shape ({n},), got {x.shape}")
    order = np.argsort(x, kind="stable")
    F = np.cumsum((p - q)[..., order], axis=-1)[..., :-1]
    return np.abs(F) @ np.diff(x[order])


def emd_circular(p: np.ndarray, q: np.ndarray, circumference: float = 1.0) -> np.ndarray:
    """EMD between histograms (..., n) of n equal bins on a circle (ground distance = arc length).

    Returns (...) in the units of ``circumference`` (at most half of it).
    """
    p, q = _normalise(p, "p"), _normalise(q, "q")
    if p.shape[-1] != q.shape[-1]:
        raise ShapeError(f"histograms have {p.shape[-1]} and {q.shape[-1]} bins")
    n = p.shape[-1]
    F = np.cumsum(p - q, axis=-1)
    med = np.median(F, axis=-1, keepdims=True)
    return np.abs(F - med).sum(axis=-1) * (circumference / n)


class SlicedEMD:
    """Sliced EMD between histograms over fixed 2-D bin positions, vectorised over leading axes.

    Args:
        points: (C, 2) ground positions of the C bins.
        n_directions: K directions at angles ``pi k / K`` (k = 0..K-1).
        normalise: divide each direction's 1-D EMD by the spread of the projected points along it,
            so the result lies in [0, 1] (1 = all mass moved between the two extreme bins).
    """

    def __init__(self, points: np.ndarray, n_directions: int = 4, *, normalise: bool = True) -> None:
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
            raise ShapeError(f"points must have shape (C >= 2, 2), got {pts.shape}")
        if n_directions < 1:
            raise InvalidParameter(f"n_directions must be >= 1, got {n_directions}")
        ang = math.pi * np.arange(n_directions) / n_directions
        self.directions = np.stack([np.cos(ang), np.sin(ang)], axis=1)  # (K, 2)
        x = pts @ self.directions.T  # (C, K)
        self.order = np.argsort(x, axis=0, kind="stable").T  # (K, C)
        xs = np.take_along_axis(x.T, self.order, axis=1)  # (K, C) sorted
        gaps = np.diff(xs, axis=1)  # (K, C-1)
        if normalise:
            span = xs[:, -1] - xs[:, 0]
            gaps = gaps / np.where(span > 0, span, 1.0)[:, None]
        self.gaps = gaps
        self.points = pts
        self.n_bins = len(pts)

    def __call__(self, p: np.ndarray, q: np.ndarray, *, normalised: bool = False) -> np.ndarray:
        """Distance (...) between histograms p, q (..., C) (broadcast); ``normalised=True`` skips the
        unit-mass normalisation when the caller guarantees it."""
        if not normalised:
            p, q = _normalise(p, "p"), _normalise(q, "q")
        d = np.asarray(p) - np.asarray(q)
        if d.shape[-1] != self.n_bins:
            raise ShapeError(f"histograms must have {self.n_bins} bins, got {d.shape[-1]}")
        F = np.cumsum(d[..., self.order], axis=-1)[..., :-1]  # (..., K, C-1)
        return np.einsum("...kc,kc->...", np.abs(F), self.gaps) / len(self.gaps)


def polar_marginal_emd(p: np.ndarray, q: np.ndarray, n_sectors: int, ring_radii: np.ndarray,
                       *, weight_floor: float = 1e-3) -> np.ndarray:
    """Mean of the normalised circular EMD of the angle marginals and the linear EMD of the radius
    marginals of polar-grid histograms (..., 1 + R * n_sectors) (cell 0 = centre; ring r sector s
    at 1 + r * n_sectors + s), in [0, 1].

    Args:
        ring_radii: (R,) centre radius of each outer ring (the centre cell is at radius 0).
        weight_floor: uniform angle mass added (relative) so a histogram of grey/flat pixels only
            has a defined, uniform angle marginal.
    """
    p, q = _normalise(p, "p"), _normalise(q, "q")
    rr = np.asarray(ring_radii, dtype=float)
    R = len(rr)
    if p.shape[-1] != 1 + R * n_sectors or q.shape[-1] != p.shape[-1]:
        raise ShapeError(f"polar histograms must have {1 + R * n_sectors} cells, "
                         f"got {p.shape[-1]} and {q.shape[-1]}")

    def marginals(h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rings = h[..., 1:].reshape(*h.shape[:-1], R, n_sectors)
        ang = np.einsum("...rs,r->...s", rings, rr) + weight_floor / n_sectors
        rad = np.concatenate([h[..., :1], rings.sum(axis=-1)], axis=-1)
        return ang, rad

    pa, pr = marginals(p)
    qa, qr = marginals(q)
    d_ang = emd_circular(pa, qa, 1.0) / 0.5  # at most half the circumference
    pos = np.concatenate([[0.0], rr])
    d_rad = emd_1d(pr, qr, pos) / (pos.max() - pos.min())
    return 0.5 * (d_ang + d_rad)


def emd_exact(p: np.ndarray, q: np.ndarray, points: np.ndarray) -> float:
    """2-D EMD (Euclidean ground distance) between two histograms (C,) at points (C, 2), via cv2.EMD."""
    p, q = _normalise(p, "p"), _normalise(q, "q")
    pts = np.asarray(points, dtype=np.float32)
    if p.shape != (len(pts),) or q.shape != (len(pts),):
        raise ShapeError(f"histograms must have shape ({len(pts)},), got {p.shape} and {q.shape}")
    sp = np.column_stack([p, pts]).astype(np.float32)[p > 0]
    sq = np.column_stack([q, pts]).astype(np.float32)[q > 0]
    d, _, _ = cv2.EMD(sp, sq, cv2.DIST_L2)
    return float(d)
