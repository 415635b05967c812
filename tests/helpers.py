"""Test helpers: finite-difference Jacobians, NaN-safe comparisons, paths to the test URDFs."""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np

TESTS_DIR = Path(__file__).resolve().parent
URDF_DIR = TESTS_DIR / "urdfs"
REPO = TESTS_DIR.parent

#: Finite-difference step [rad] and the tolerance it supports (central differences: O(h^2) truncation
#: ~1e-12, rounding ~eps/h ~1e-10, so 1e-5 leaves a wide margin yet catches any wrong column or frame).
FD_STEP = 1e-6
FD_TOL = 1e-5


def fd_jacobian(fun: Callable[[np.ndarray], np.ndarray], q: np.ndarray, h: float = FD_STEP) -> np.ndarray:
    """Central-difference Jacobian d fun / d q, perturbing q + h e_i (q is humim's angle vector)."""
    q = np.asarray(q, dtype=float)
    f0 = np.asarray(fun(q), dtype=float)
    J = np.empty((f0.size, q.size))
    for i in range(q.size):
        dq = np.zeros_like(q)
        dq[i] = h
        J[:, i] = (np.asarray(fun(q + dq)).ravel() - np.asarray(fun(q - dq)).ravel()) / (2 * h)
    return J


def assert_close(actual: np.ndarray, expected: np.ndarray, atol: float, what: str = "") -> None:
    """np.testing.assert_allclose with rtol=0 that also fails on any NaN/inf in either array."""
    a = np.asarray(actual, dtype=float)
    b = np.asarray(expected, dtype=float)
    assert np.all(np.isfinite(a)), f"{what}: actual has non-finite values"
    assert np.all(np.isfinite(b)), f"{what}: expected has non-finite values"
    np.testing.assert_allclose(a, b, rtol=0.0, atol=atol, err_msg=what)


def urdf(name: str) -> Path:
    """Path of a test URDF in tests/urdfs/."""
    p = URDF_DIR / name
    assert p.is_file(), f"missing test URDF {p}"
    return p


def load_benchmark(name: str = "ik") -> ModuleType:
    """Import benchmarks/<name>.py (the IK reference solvers live there)."""
    key = f"humim_bench_{name}"
    if key in sys.modules:
        return sys.modules[key]
    spec = importlib.util.spec_from_file_location(key, REPO / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    sys.modules[key] = mod
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod


def finished(n: int, **fields: object) -> dict[str, object]:
    """summary.json of a run that tracked all of its n frames (as ``humim track`` writes it), plus ``fields``:
    what ``humim eval`` / ``report`` / ``export`` take as a complete result (humim.results)."""
    return {"complete": True, "frames_done": n, "frames_total": n, **fields}
