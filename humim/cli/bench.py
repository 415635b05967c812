"""``humim bench NAME [args]``: run ``benchmarks/NAME.py`` (its ``main(argv)``) from the source tree."""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path

from ..exceptions import HumimError

BENCH_DIR = Path(__file__).resolve().parents[2] / "benchmarks"


def _available() -> list[str]:
    return sorted(p.stem for p in BENCH_DIR.glob("*.py") if not p.stem.startswith("_"))


def _run(args: argparse.Namespace) -> int:
    names = _available() if args.name == "all" else [args.name]
    for name in names:
        path = BENCH_DIR / f"{name}.py"
        if not path.is_file():
            raise HumimError(f"unknown benchmark {name!r}; available: {', '.join(_available()) or 'none'} "
                             f"(looked in {BENCH_DIR}; benchmarks run from a source checkout)")
        spec = importlib.util.spec_from_file_location(f"humim_bench_{name}", path)
        mod = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
        sys.modules[spec.name] = mod  # type: ignore[union-attr]
        spec.loader.exec_module(mod)  # type: ignore[union-attr]
        rc = mod.main(list(args.args))
        if rc:
            return int(rc)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``bench`` subcommand."""
    p = sub.add_parser("bench", help="run a benchmark from benchmarks/ (ik, likelihood, tracking, synth, "
                                     "model_mismatch, live, views, all)")
    p.add_argument("name", help="benchmark name (file stem in benchmarks/), or 'all'")
    p.add_argument("args", nargs=argparse.REMAINDER, help="arguments passed to the benchmark")
    p.set_defaults(func=_run)
