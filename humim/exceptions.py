"""Exceptions raised by humim. Every message names the file, field, frame or joint at fault."""

from __future__ import annotations

from collections.abc import Iterable


class HumimError(Exception):
    """Base class of all humim errors."""


class InvalidParameter(HumimError, ValueError):
    """A parameter has a wrong value (NaN, out of range, not SPD, ...)."""


class ShapeError(InvalidParameter):
    """An array has the wrong shape."""


class URDFError(HumimError, ValueError):
    """A URDF file cannot be loaded or uses something humim does not support."""


class ClipError(HumimError, ValueError):
    """A clip folder, video, scene.json or init.json is missing or malformed."""


class ResultBusy(HumimError):
    """Another humim run is writing the same result folder (it holds the folder's lock)."""


class IncompleteResult(ClipError):
    """A result folder whose run did not finish, or whose summary.json is missing or does not match
    poses.csv; ``--allow-incomplete`` uses it anyway (with a warning)."""


class HumimWarning(UserWarning):
    """Input humim accepted but doubts (clamped values, unknown keys, unreachable targets); the
    message names the file, field or joint. The ``humim`` command prints these as one line each."""


def _listing(valid: Iterable[str], limit: int = 60) -> str:
    names = sorted(valid)
    shown = ", ".join(names[:limit])
    return shown + (f", ... ({len(names)} in all)" if len(names) > limit else "")


class InvalidFrame(HumimError, KeyError):
    """An unknown frame name; the message lists the valid ones."""

    def __init__(self, name: str, valid: Iterable[str], what: str = "frame") -> None:
        self.name = name
        self.valid = sorted(valid)
        super().__init__(f"unknown {what} {name!r}; valid {what}s: {_listing(self.valid)}")

    def __str__(self) -> str:  # KeyError would repr() the message
        return str(self.args[0])


class InvalidJoint(InvalidFrame):
    """An unknown joint name; the message lists the valid ones."""

    def __init__(self, name: str, valid: Iterable[str]) -> None:
        super().__init__(name, valid, what="joint")
