"""Interactive posing: drag end-effector goals in the browser, the IK poses the skeleton.

:class:`PosingSession` holds the skeleton, an :class:`~humim.ik.IKSolver` (no restarts: each
change is a warm start from the current q, with a weak posture term toward it, so the pose moves
continuously), the goals (role -> frame, target [m, world], weight, enabled) and the current q.
It serves JSON endpoints on a :class:`~humim.viewer.server.ViewerServer`:

* ``GET /api/model`` — joints with limits, goals with slider ranges, the current state.
* ``POST /api/goals`` ``{"goals": [{"role", "target"?, "weight"?, "enabled"?}, ...]}`` — edit goals,
  solve, update the scene; answers the state.
* ``POST /api/joint`` ``{"name", "value"}`` — set one joint directly (rad), no IK.
* ``POST /api/reset`` — rest pose, goals on the end-effectors. ``POST /api/snap`` — goals onto the
  current end-effector positions.
* ``POST /api/load`` ``{"urdf", "end_effectors"?: "role=frame,..."}`` — swap the URDF (skeleton,
  scene and controls).
* ``GET /api/state``.

A state is ``{"q": {name: rad}, "goals": [{"role", "frame", "target", "weight", "enabled",
"error_mm", "position"}], "success", "status", "solve_ms", "server_ms", "seq"}``; ``seq`` is
acknowledged by the page once the pose is on screen.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import InvalidParameter
from ..skeleton import DEFAULT_REST, DEFAULT_URDF, Skeleton
from .scene import SceneStyle, SkeletonScene
from .server import ViewerServer

#: Slider half-range around the rest position of each end-effector [m].
GOAL_RANGE = 0.6
#: Weight of the posture term toward the current q [1/rad^2] (keeps untouched joints still).
POSTURE_WEIGHT = 1e-4


def parse_end_effectors(text: str | Mapping[str, str] | None) -> dict[str, str] | None:
    """``"role=frame,role=frame"`` (or a mapping) -> dict; None/empty -> None (the URDF's defaults)."""
    if text is None:
        return None
    if isinstance(text, Mapping):
        return {str(k): str(v) for k, v in text.items()} or None
    out: dict[str, str] = {}
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        if "=" not in part:
            raise InvalidParameter(f"--end-effectors entry {part!r} must be role=frame (e.g. left_hand=l_wrist)")
        role, frame = (s.strip() for s in part.split("=", 1))
        if not role or not frame:
            raise InvalidParameter(f"--end-effectors entry {part!r} must be role=frame")
        out[role] = frame
    return out or None


def load_skeleton(urdf: str | Path | None, end_effectors: Mapping[str, str] | None = None) -> Skeleton:
    """The default model (None) or a URDF; with no end-effectors named, the leaf bodies become goals."""
    if urdf is None or Path(urdf).resolve() == DEFAULT_URDF.resolve():
        sk = Skeleton.default()
        if end_effectors:
            sk = Skeleton.from_urdf(DEFAULT_URDF, end_effectors=end_effectors, rest=DEFAULT_REST)
        return sk
    sk = Skeleton.from_urdf(urdf, end_effectors=end_effectors)
    if not sk.end_effectors:
        leaves = _leaf_frames(sk)
        sk = Skeleton.from_urdf(urdf, end_effectors={f: f for f in leaves})
    return sk


def _leaf_frames(sk: Skeleton, limit: int = 6) -> list[str]:
    """Body frames of the joints that have no child joint (chain tips), at most ``limit``."""
    model = sk.model
    parents = set(model.parents[1:])
    tips = [j for j in range(1, model.njoints) if j not in parents]
    out = []
    for j in tips:
        bodies = [f.name for f in model.frames if f.parentJoint == j and str(f.type).endswith("BODY")]
        if bodies:
            out.append(bodies[-1])
    return out[:limit]


@dataclass
class GoalState:
    """One end-effector goal of the posing page."""

    role: str
    frame: str
    target: np.ndarray
    weight: float = 1.0
    enabled: bool = True
    center: np.ndarray | None = None  # slider centre [m, world]


class PosingSession:
    """State and JSON endpoints of the posing page (see the module docstring)."""

    def __init__(self, server: ViewerServer, skeleton: Skeleton, *, style: SceneStyle | None = None) -> None:
        self.server = server
        self.style = style
        self._lock = threading.Lock()
        self.timings: list[dict[str, float]] = []
        self._seq = 0
        self._set_skeleton(skeleton)
        for name, fn in (
            ("model", self.api_model),
            ("state", self.api_state),
            ("goals", self.api_goals),
            ("joint", self.api_joint),
            ("reset", self.api_reset),
            ("snap", self.api_snap),
            ("load", self.api_load),
        ):
            server.add_api(name, fn)

    # ------------------------------------------------------------------ model
    def _set_skeleton(self, skeleton: Skeleton) -> None:
        from ..ik import IKOptions, IKSolver

        self.skeleton = skeleton.copy()
        self.solver = IKSolver(skeleton, options=IKOptions(restarts=0, max_iterations=60))
        self.scene = SkeletonScene(skeleton, None, style=self.style)
        self.q = skeleton.rest()
        pos = self.skeleton.frame_positions(self.q, list(skeleton.end_effectors.values()))
        self.goals = {
            role: GoalState(role, frame, pos[i].copy(), center=pos[i].copy())
            for i, (role, frame) in enumerate(skeleton.end_effectors.items())
        }
        self.last: dict[str, Any] = {"success": True, "status": "rest", "solve_ms": 0.0}
        self.server.send(self.scene.setup_commands())
        self._push()

    def _push(self) -> int:
        cmds = self.scene.pose_commands(self.q)
        cmds += self.scene.goal_commands({r: g.target for r, g in self.goals.items() if g.enabled})
        self._seq += 1
        self.server.send_update(cmds, self._seq, time.time())
        return self._seq

    def errors(self) -> dict[str, float]:
        """Per goal: distance [m] between its frame at the current q and its target."""
        if not self.goals:
            return {}
        pos = self.skeleton.frame_positions(self.q, [g.frame for g in self.goals.values()])
        return {r: float(np.linalg.norm(pos[i] - g.target)) for i, (r, g) in enumerate(self.goals.items())}

    def state(self) -> dict[str, Any]:
        """The current state (see the module docstring)."""
        err = self.errors()
        pos = (
            self.skeleton.frame_positions(self.q, [g.frame for g in self.goals.values()])
            if self.goals
            else np.zeros((0, 3))
        )
        return {
            "q": self.skeleton.q_to_dict(self.q),
            "goals": [
                {
                    "role": r,
                    "frame": g.frame,
                    "target": g.target.tolist(),
                    "weight": g.weight,
                    "enabled": g.enabled,
                    "error_mm": 1000 * err[r],
                    "position": pos[i].tolist(),
                }
                for i, (r, g) in enumerate(self.goals.items())
            ],
            **self.last,
            "seq": self._seq,
        }

    # ------------------------------------------------------------------ actions
    def solve(self) -> None:
        """Run the IK from the current q toward the enabled goals and update the scene."""
        from ..ik import PositionGoal, PostureGoal

        goals = [PositionGoal(g.frame, g.target, g.weight) for g in self.goals.values() if g.enabled and g.weight > 0]
        t0 = time.perf_counter()
        if goals:
            res = self.solver.solve([*goals, PostureGoal(self.q.copy(), POSTURE_WEIGHT)], self.q)
            self.q = np.array(res.q, dtype=float)
            self.last = {
                "success": bool(res.success),
                "status": res.status,
                "iterations": int(res.iterations),
            }
        else:
            self.last = {"success": True, "status": "no goals", "iterations": 0}
        self.last["solve_ms"] = 1000 * (time.perf_counter() - t0)
        self._push()

    def set_goals(self, edits: list[Mapping[str, Any]]) -> dict[str, Any]:
        """Apply goal edits ``{"role", "target"?, "weight"?, "enabled"?}``, solve, return the state."""
        t0 = time.perf_counter()
        for e in edits:
            role = str(e.get("role", ""))
            if role not in self.goals:
                raise InvalidParameter(f"unknown goal role {role!r}; have {sorted(self.goals)}")
            g = self.goals[role]
            if "target" in e and e["target"] is not None:
                t = np.asarray(e["target"], dtype=float).reshape(-1)
                if t.shape != (3,) or not np.all(np.isfinite(t)):
                    raise InvalidParameter(f"goal {role!r}: target must be [x, y, z] in metres, got {e['target']!r}")
                g.target = t
            if "weight" in e and e["weight"] is not None:
                w = float(e["weight"])
                if not (math.isfinite(w) and w >= 0):
                    raise InvalidParameter(f"goal {role!r}: weight must be >= 0, got {w}")
                g.weight = w
            if "enabled" in e and e["enabled"] is not None:
                g.enabled = bool(e["enabled"])
        self.solve()
        out = self.state()
        out["server_ms"] = 1000 * (time.perf_counter() - t0)
        self.timings.append({"solve_ms": out["solve_ms"], "server_ms": out["server_ms"]})
        del self.timings[:-1000]
        return out

    def set_joint(self, name: str, value: float) -> dict[str, Any]:
        """Set one joint [rad] (clamped into its limits) without IK."""
        i = self.skeleton.joint_index(name)
        v = float(value)
        if not math.isfinite(v):
            raise InvalidParameter(f"joint {name!r}: value must be finite, got {value!r}")
        self.q[i] = v
        self.q = self.skeleton.clamp(self.q)
        self.last = {"success": True, "status": "joint set", "solve_ms": 0.0}
        self._push()
        return self.state()

    def snap(self) -> dict[str, Any]:
        """Move every goal onto its end-effector's current position."""
        if self.goals:
            pos = self.skeleton.frame_positions(self.q, [g.frame for g in self.goals.values()])
            for i, g in enumerate(self.goals.values()):
                g.target = pos[i].copy()
        self._push()
        return self.state()

    def model(self) -> dict[str, Any]:
        """Joints (name, lower, upper), goals with slider ranges, the URDF, and the state."""
        sk = self.skeleton
        lo = np.where(np.isfinite(sk.lower), sk.lower, -math.pi)
        hi = np.where(np.isfinite(sk.upper), sk.upper, math.pi)
        return {
            "urdf": str(sk.urdf_path) if sk.urdf_path else None,
            "joints": [{"name": n, "lower": float(lo[i]), "upper": float(hi[i])} for i, n in enumerate(sk.joint_names)],
            "goals": [
                {
                    "role": r,
                    "frame": g.frame,
                    "range": [[float(c - GOAL_RANGE), float(c + GOAL_RANGE)] for c in g.center],
                }
                for r, g in self.goals.items()
            ],
            "state": self.state(),
        }

    # ------------------------------------------------------------------ endpoints (server thread)
    def api_model(self, payload: dict[str, Any]) -> dict[str, Any]:
        with self._lock:
            return self.model()

    def api_state(self, payload: dict[str, Any]) -> dict[str, Any]:
        with self._lock:
            return self.state()

    def api_goals(self, payload: dict[str, Any]) -> dict[str, Any]:
        edits = payload.get("goals")
        if edits is None and "role" in payload:
            edits = [payload]
        if not isinstance(edits, list):
            raise InvalidParameter("POST /api/goals needs {'goals': [{'role': ..., 'target': [x, y, z]}, ...]}")
        with self._lock:
            return self.set_goals(edits)

    def api_joint(self, payload: dict[str, Any]) -> dict[str, Any]:
        with self._lock:
            return self.set_joint(str(payload.get("name", "")), payload.get("value", float("nan")))

    def api_reset(self, payload: dict[str, Any]) -> dict[str, Any]:
        with self._lock:
            self.q = self.skeleton.rest()
            self.last = {"success": True, "status": "rest", "solve_ms": 0.0}
            return self.snap()

    def api_snap(self, payload: dict[str, Any]) -> dict[str, Any]:
        with self._lock:
            return self.snap()

    def api_load(self, payload: dict[str, Any]) -> dict[str, Any]:
        urdf = payload.get("urdf") or None
        ee = parse_end_effectors(payload.get("end_effectors") or None)
        sk = load_skeleton(urdf, ee)
        with self._lock:
            self._set_skeleton(sk)
            return self.model()


def serve_posing(
    urdf: str | Path | None = None,
    *,
    end_effectors: Mapping[str, str] | None = None,
    host: str = "127.0.0.1",
    port: int | None = None,
    seconds: float | None = None,
) -> int:
    """Run the posing page until interrupted (or ``seconds``); prints the URL on stdout."""
    sk = load_skeleton(urdf, end_effectors)
    with ViewerServer(host=host, port=port, home="/viewer/pose.html") as server:
        PosingSession(server, sk)
        print(server.url, flush=True)
        print(
            f"humim pose: {sk.urdf_path} ({sk.nq} joints, goals {sorted(sk.end_effectors)}); Ctrl-C to stop",
            file=sys.stderr,
            flush=True,
        )
        _serve(seconds)
    return 0


def _serve(seconds: float | None) -> None:
    """Sleep until Ctrl-C (or for ``seconds``)."""
    deadline = None if seconds is None else time.monotonic() + seconds
    try:
        while deadline is None or time.monotonic() < deadline:
            time.sleep(0.2 if deadline is None else max(0.0, min(0.2, deadline - time.monotonic())))
    except KeyboardInterrupt:
        pass
