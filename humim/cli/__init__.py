"""The ``humim`` command. Each subcommand lives in ``humim/cli/<name>.py`` with a ``register(subparsers)``."""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from ..exceptions import HumimError

#: Subcommand modules, in the order ``humim --help`` lists them.
COMMANDS = ("demo", "synth", "track", "eval", "view", "pose", "report", "export", "bench", "ik")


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


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script and of ``python -m humim``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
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
