"""Shared pytest fixtures: ``rng`` (seeded generator) and ``upper_body`` (the default skeleton)."""

from __future__ import annotations

import numpy as np
import pytest

from humim.skeleton import Skeleton


@pytest.fixture
def rng() -> np.random.Generator:
    """A fresh, seeded generator per test (seed 0): tests are reproducible and independent."""
    return np.random.default_rng(0)


@pytest.fixture(scope="session")
def upper_body() -> Skeleton:
    """The bundled 24-DoF upper body, loaded once per session.

    Shared: do not mutate it; call ``upper_body.copy()`` for a skeleton with its own Pinocchio data
    when a test runs kinematics concurrently or needs isolation.
    """
    return Skeleton.default()
