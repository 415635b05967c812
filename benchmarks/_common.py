"""Helpers shared by the tracking benchmarks (not a benchmark itself: ``humim bench`` skips ``_*.py``)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any


def linked_copy(clip: Path, out: Path, without: str) -> Path:
    """A new clip folder ``out`` of symlinks to every file of ``clip`` except ``without`` (a file name)."""
    out.mkdir(parents=True)
    for f in clip.iterdir():
        if f.name != without:
            (out / f.name).symlink_to(f.resolve())
    return out


def run_jobs(func: Callable[[Any], dict], jobs: Sequence[Any], n_jobs: int) -> list[dict]:
    """``[func(job) for job in jobs]``, in ``n_jobs`` processes when > 1 (results in job order)."""
    if n_jobs == 1:
        return [func(job) for job in jobs]
    with ProcessPoolExecutor(n_jobs) as pool:
        return list(pool.map(func, jobs))
