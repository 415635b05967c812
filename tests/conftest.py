"""Shared pytest fixtures: ``rng`` (seeded generator), ``upper_body`` (the default skeleton) and ``browser``
(headless Chromium, for the tests marked ``browser``)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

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


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    """One Playwright + Chromium per test module. Playwright allows one running instance per process, and
    while it runs its asyncio loop occupies the main thread (``asyncio.run`` in a later test would fail): each
    browser module starts its own and stops it at the module's end."""
    from humim.viewer.browser import find_chromium, launch

    chromium = find_chromium()
    if chromium is None:
        pytest.skip("no Chromium found (apt-get install chromium, or set HUMIM_CHROMIUM); CI installs it")
    pw_mod = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")
    pw = pw_mod.sync_playwright().start()
    b = launch(pw, chromium)
    yield b
    b.close()
    pw.stop()
