"""The ``humim`` command. Each subcommand lives in ``humim/cli/<name>.py`` with a ``register(subparsers)``."""

from __future__ import annotations

import argparse
import importlib
import os
import re
import signal
import sys
import threading
import warnings
from collections.abc import Sequence

from ..exceptions import HumimError, HumimWarning

#: Subcommand modules, in the order ``humim --help`` lists them.
COMMANDS = ("demo", "synth", "detect", "init", "track", "live", "calib", "eval", "view", "pose", "report", "export",
            "bench", "ik")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every available subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="humim", description="3-D human motion from one ordinary camera (URDF skeleton, IK, particle filter)."
    )
    from .. import __version__

    parser.add_argument("--version", action="version", version=f"humim {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as e:
            if e.name == f"{__name__}.{name}":
                continue  # subcommand not part of this build
            raise
        mod.register(sub)
    return parser


_NUMBER_LIST = re.compile(r"-[0-9.][0-9.eE+-]*(,[-+]?[0-9.][0-9.eE+-]*)+")


def _join_negative_lists(argv: list[str]) -> list[str]:
    """``--dist -0.35,0.12,0,0,0`` -> ``--dist=-0.35,...``: argparse takes a value starting with '-'
    for an option unless it looks like one negative number, so comma lists of numbers (a barrel
    lens's k1 < 0) would be refused."""
    out: list[str] = []
    for a in argv:
        if out and out[-1].startswith("--") and "=" not in out[-1] and _NUMBER_LIST.fullmatch(a):
            out[-1] = f"{out[-1]}={a}"
        else:
            out.append(a)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script and of ``python -m humim``."""
    parser = build_parser()
    args = parser.parse_args(_join_negative_lists(list(sys.argv[1:] if argv is None else argv)))
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    default_show = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):  # noqa: ANN001, ANN202
        if not issubclass(category, HumimWarning | RuntimeWarning):
            return default_show(message, category, filename, lineno, file, line)
        # one line per warning, like the errors, not Python's "file:line: Category:" format
        print(f"humim {args.command}: warning: {message}", file=sys.stderr, flush=True)

    def terminated(signum, frame):  # noqa: ANN001, ANN202
        # SIGTERM (kill, a job scheduler) unwinds like Ctrl-C, so a run keeps its summary.json
        raise KeyboardInterrupt(f"terminated by signal {signum}")

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, terminated)
    try:
        with warnings.catch_warnings():
            warnings.showwarning = show
            warnings.simplefilter("always", HumimWarning)
            return int(args.func(args) or 0)
    except HumimError as e:
        print(f"humim {args.command}: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"humim {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # stdout was closed by its reader (e.g. `humim eval ... | head`): not an error of humim's;
        # point stdout at devnull so that the interpreter's final flush does not raise again
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, as a shell reports a killed pipeline stage
