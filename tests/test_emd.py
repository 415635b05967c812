"""Earth mover's distances against a brute-force transport linear program (scipy linprog)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import linprog

from humim.exceptions import InvalidParameter
from humim.observation.emd import SlicedEMD, emd_1d, emd_circular, emd_exact, polar_marginal_emd
from humim.observation.features import COLOUR_GRID, TEXTURE_GRID, PolarGrid, rotate_sectors

#: linprog (HiGHS) solves to ~1e-9; the closed forms are exact in float64.
LP_TOL = 1e-7
#: cv2.EMD works in float32.
CV_TOL = 2e-4


def emd_lp(p: np.ndarray, q: np.ndarray, D: np.ndarray) -> float:
    """min_F sum F_ij D_ij s.t. rows sum to p, columns to q, F >= 0 (p, q normalised)."""
    p = p / p.sum()
    q = q / q.sum()
    n, m = len(p), len(q)
    A_eq = np.zeros((n + m, n * m))
    for i in range(n):
        A_eq[i, i * m:(i + 1) * m] = 1
    for j in range(m):
        A_eq[n + j, j::m] = 1
    res = linprog(D.ravel(), A_eq=A_eq, b_eq=np.concatenate([p, q]), bounds=(0, None), method="highs")
    assert res.status == 0
    return float(res.fun)


def _hists(rng: np.random.Generator, n: int, sparse: bool = False) -> tuple[np.ndarray, np.ndarray]:
    p = rng.random(n)
    q = rng.random(n)
    if sparse:
        p[rng.random(n) < 0.5] = 0
        q[rng.random(n) < 0.5] = 0
        p[0] += 0.1
        q[-1] += 0.1
    return p, q


@pytest.mark.parametrize("seed", range(5))
def test_emd_1d_matches_lp(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 7
    p, q = _hists(rng, n, sparse=seed % 2 == 1)
    x = np.arange(n, dtype=float)
    assert emd_1d(p, q) == pytest.approx(emd_lp(p, q, np.abs(x[:, None] - x[None])), abs=LP_TOL)
    # arbitrary, unsorted positions
    x = rng.normal(size=n)
    assert emd_1d(p, q, x) == pytest.approx(emd_lp(p, q, np.abs(x[:, None] - x[None])), abs=LP_TOL)


@pytest.mark.parametrize("seed", range(5))
def test_emd_circular_matches_lp(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    n = 8
    p, q = _hists(rng, n, sparse=seed % 2 == 0)
    i = np.arange(n)
    k = np.abs(i[:, None] - i[None])
    D = np.minimum(k, n - k) * (2 * math.pi / n)  # arc length between bin centres
    assert emd_circular(p, q, 2 * math.pi) == pytest.approx(emd_lp(p, q, D), abs=LP_TOL)


def test_emd_circular_wraps_around() -> None:
    # mass in the last bin vs the first: one bin apart on the circle, not n - 1
    p = np.array([0, 0, 0, 0, 0, 1.0])
    q = np.array([1.0, 0, 0, 0, 0, 0])
    assert emd_circular(p, q, 6.0) == pytest.approx(1.0)
    assert emd_1d(p, q) == pytest.approx(5.0)


def test_emd_batched_shapes() -> None:
    rng = np.random.default_rng(3)
    P = rng.random((4, 3, 6))
    Q = rng.random((4, 3, 6))
    d = emd_1d(P, Q)
    assert d.shape == (4, 3)
    assert d[2, 1] == pytest.approx(float(emd_1d(P[2, 1], Q[2, 1])))


@pytest.mark.parametrize("grid", [COLOUR_GRID, TEXTURE_GRID, PolarGrid(5, (0.5, 1.0))],
                         ids=["colour", "texture", "g5"])
def test_sliced_emd_is_mean_of_exact_projected_lps(grid: PolarGrid) -> None:
    """Each direction's term is the exact 1-D EMD of the projected cell centres (an LP on them)."""
    rng = np.random.default_rng(7)
    pts = grid.centres
    C = len(pts)
    p, q = _hists(rng, C, sparse=True)
    K = 3
    sl = SlicedEMD(pts, K, normalise=False)
    ref = []
    for k in range(K):
        x = pts @ sl.directions[k]
        ref.append(emd_lp(p, q, np.abs(x[:, None] - x[None])))
    assert float(sl(p, q)) == pytest.approx(float(np.mean(ref)), abs=LP_TOL)


@pytest.mark.parametrize("seed", range(4))
def test_sliced_emd_bounded_by_2d_emd(seed: int) -> None:
    """Projections are 1-Lipschitz: sliced EMD <= the 2-D EMD (Euclidean ground distance)."""
    rng = np.random.default_rng(20 + seed)
    pts = COLOUR_GRID.centres
    p, q = _hists(rng, len(pts), sparse=True)
    D = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    full = emd_lp(p, q, D)
    sl = SlicedEMD(pts, 4, normalise=False)
    assert float(sl(p, q)) <= full + LP_TOL
    # and it is not trivially small: at least 2/pi of the 2-D EMD is typical; require a loose 0.3
    assert float(sl(p, q)) >= 0.3 * full


@pytest.mark.parametrize("seed", range(3))
def test_emd_exact_matches_lp(seed: int) -> None:
    rng = np.random.default_rng(40 + seed)
    pts = TEXTURE_GRID.centres
    p, q = _hists(rng, len(pts), sparse=True)
    D = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    assert emd_exact(p, q, pts) == pytest.approx(emd_lp(p, q, D), abs=CV_TOL)


def test_sliced_normalised_range_and_identity() -> None:
    pts = COLOUR_GRID.centres
    sl = SlicedEMD(pts, 4)
    rng = np.random.default_rng(5)
    p = rng.random(len(pts))
    assert float(sl(p, p)) == pytest.approx(0.0, abs=1e-12)
    # all mass between two antipodal outer cells: every direction's normalised term <= 1
    a = np.zeros(len(pts))
    b = np.zeros(len(pts))
    a[-1] = 1
    b[-1 - COLOUR_GRID.n_sectors // 2] = 1
    d = float(sl(a, b))
    assert 0 < d <= 1


def test_zero_mass_rejected() -> None:
    with pytest.raises(InvalidParameter, match="zero mass"):
        emd_1d(np.zeros(4), np.ones(4))
    with pytest.raises(InvalidParameter):
        emd_circular(np.array([1.0, -1.0, 1.0]), np.ones(3))


def test_rotate_sectors_matches_rotating_points() -> None:
    """Turning a histogram by whole sectors equals binning the turned points; fractions interpolate."""
    grid = TEXTURE_GRID
    rng = np.random.default_rng(9)
    r = rng.random(2000)
    a = rng.uniform(0, 2 * math.pi, 2000)
    h = np.bincount(grid.cells(r, a), minlength=grid.n_cells).astype(float)
    step = 2 * math.pi / grid.n_sectors
    for k in (1, 5, -3):
        turned = np.bincount(grid.cells(r, a - k * step), minlength=grid.n_cells).astype(float)
        np.testing.assert_allclose(rotate_sectors(h, grid, np.array(k * step)), turned, atol=1e-9)
    half = rotate_sectors(h, grid, np.array(0.5 * step))
    np.testing.assert_allclose(half, 0.5 * (h + rotate_sectors(h, grid, np.array(step))), atol=1e-9)
    assert half.sum() == pytest.approx(h.sum())
    np.testing.assert_allclose(rotate_sectors(h, grid, np.array(2 * math.pi)), h, atol=1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_polar_marginal_emd_matches_lps(seed: int) -> None:
    """Angle marginal (radius-weighted) by a circular LP, radius marginal by a linear LP."""
    grid = COLOUR_GRID
    rng = np.random.default_rng(60 + seed)
    p, q = _hists(rng, grid.n_cells, sparse=seed == 1)
    S, rr = grid.n_sectors, grid.ring_radii
    floor = 1e-3

    def marg(h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h = h / h.sum()
        rings = h[1:].reshape(len(rr), S)
        return (rings * rr[:, None]).sum(0) + floor / S, np.r_[h[0], rings.sum(1)]

    (pa, pr), (qa, qr) = marg(p), marg(q)
    i = np.arange(S)
    k = np.abs(i[:, None] - i[None])
    d_ang = emd_lp(pa, qa, np.minimum(k, S - k) / S) / 0.5
    pos = np.r_[0.0, rr]
    d_rad = emd_lp(pr, qr, np.abs(pos[:, None] - pos[None])) / pos.max()
    got = float(polar_marginal_emd(p, q, S, rr, weight_floor=floor))
    assert got == pytest.approx(0.5 * (d_ang + d_rad), abs=LP_TOL)
    assert 0.0 <= got <= 1.0
