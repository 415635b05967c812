"""The JSON endpoints of ``humim live``'s page (``/viewer/session.html``): therapist and patient views.

The page itself gets each frame's angles, repetition counts and the exercise with the frame's update
(the ``info`` of :meth:`~humim.viewer.LiveViewer.update`, shown when that update is on screen). The
endpoints, registered on the :class:`~humim.viewer.ViewerServer` by :func:`register_session_api`:

* ``GET /api/session``: what does not change during the session (angle names, labels, sign
  conventions, normal ranges, the source and its frame rate) and the current exercise;
* ``POST /api/exercise`` ``{"angle": NAME or null, "target": [LO, HI] or null}``: the exercise the
  patient view follows (null angle: the angle moving most; null target: its normal adult range) [deg];
* ``POST /api/stop`` ``{}``: end the session (the *End session* button).

Every value is checked before anything changes (a 400 with a one-line reason otherwise), as on the
other pages; the token and origin rules of :mod:`humim.viewer.server` apply.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from ..exceptions import InvalidParameter
from .server import ViewerServer, json_str, json_vector

#: Largest target angle accepted from the page [deg].
MAX_TARGET_DEG = 360.0


def register_session_api(
    server: ViewerServer,
    *,
    angles: Sequence[str],
    describe: Callable[[], dict[str, Any]],
    set_exercise: Callable[[str | None, tuple[float, float] | None], dict[str, Any]],
    stop: Callable[[str], None],
) -> None:
    """Add ``/api/session``, ``/api/exercise`` and ``/api/stop`` to ``server``.

    Args:
        angles: the angle names the page may choose as the exercise.
        describe: returns the JSON object of ``GET /api/session``.
        set_exercise: called with a validated angle (one of ``angles``, or None) and target (LO < HI
            in degrees, or None); returns the exercise as now followed (answered to the page).
        stop: called with the reason when the page asks to end the session.
    """
    names = list(angles)

    def exercise(args: dict[str, Any]) -> dict[str, Any]:
        unknown = sorted(set(args) - {"angle", "target"})
        if unknown:
            raise InvalidParameter(f"exercise: unknown field(s) {unknown}; expected 'angle' and 'target'")
        angle = args.get("angle")
        if angle is not None:
            angle = json_str(angle, "exercise angle", max_len=100)
            if angle not in names:
                raise InvalidParameter(f"unknown exercise angle {angle!r}; valid: {', '.join(names)}")
        target = args.get("target")
        if target is not None:
            lo, hi = json_vector(target, 2, "exercise target", bound=MAX_TARGET_DEG)
            if not lo < hi:
                raise InvalidParameter(f"exercise target must be [LO, HI] with LO < HI [deg], got [{lo:g}, {hi:g}]")
            target = (float(lo), float(hi))
        return set_exercise(angle, target)

    def stop_api(args: dict[str, Any]) -> dict[str, Any]:
        if args:
            raise InvalidParameter(f"stop takes no fields, got {sorted(args)}")
        stop("ended from the page")
        return {"stopping": True}

    server.add_api("session", lambda args: describe(), read_only=True)
    server.add_api("exercise", exercise)
    server.add_api("stop", stop_api)
