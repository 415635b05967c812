"""Helpers shared by the benchmarks (not a benchmark itself: ``humim bench`` skips ``_*.py``)."""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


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


def _git(*args: str) -> str | None:
    try:
        done = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def run_record(name: str, argv: Sequence[str] | None) -> dict[str, Any]:
    """When, where and how a benchmark ran: its results JSON's ``"measured"`` (docs/benchmarks.md shows it).

    ``command``: the ``humim bench`` call that repeats the run (``argv``: the benchmark's arguments,
    ``sys.argv[1:]`` when None); ``date``: UTC, to the minute, when this is called (as the results are
    written); ``commit``: the source tree's git commit (None outside a git checkout) and ``modified``:
    whether tracked files other than benchmarks/results/ and docs/ differed from it; ``cpus`` and the
    1, 5 and 15 min load averages then (the machines are shared: times are comparable within one run).
    """
    args = list(sys.argv[1:] if argv is None else argv)
    status = _git("status", "--porcelain", "--untracked-files=no", "--", ".", ":(exclude)benchmarks/results",
                  ":(exclude)docs")
    return {
        "command": shlex.join(["humim", "bench", name, *args]),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "commit": _git("rev-parse", "--short=10", "HEAD"),
        "modified": bool(status) if status is not None else None,
        "cpus": os.cpu_count(),
        "load_average": [round(x, 1) for x in os.getloadavg()] if hasattr(os, "getloadavg") else None,
    }
