"""Interactive posing: drag end-effector goals in the browser, the IK poses the skeleton.

:class:`PosingSession` holds the skeleton, an :class:`~humim.ik.IKSolver` (no restarts: each
change is a warm start from the current q, with a weak posture term toward it, so the pose moves
continuously), the goals (role -> frame, target [m, world], weight, enabled) and the current q.
It serves JSON endpoints on a :class:`~humim.viewer.server.ViewerServer` (every call carries the
server's token; state changes are POSTs with a JSON body; every field is checked before anything
is stored, bad input gets 400 with a one-line reason):

* ``GET /api/model`` — joints with limits, goals with slider ranges, the URDFs offered, the state.
* ``POST /api/goals`` ``{"goals": [{"role", "target"?, "weight"?, "enabled"?}, ...]}`` — edit goals,
  solve, update the scene; answers the state.
* ``POST /api/joint`` ``{"name", "value"}`` — set one joint directly (rad), no IK.
* ``POST /api/reset`` — rest pose, goals on the end-effectors (and no pins). ``POST /api/snap`` —
  goals onto the current end-effector positions.
* ``POST /api/load`` ``{"urdf", "end_effectors"?: "role=frame,..."}`` — swap the URDF: ``urdf`` is
  one of the names ``/api/model`` lists under ``urdfs`` (files named on the command line, URDFs in
  the ``--urdf-dir`` folder) or empty for the default model; any other value gets one generic
  refusal (it never tells an existing file from a missing one).
* ``GET /api/state``.

Seen through a camera (``view``, ``humim init``): the page shows the video frame behind the
skeleton from the camera's centre and the *handles* (head, hands, elbows: :data:`HANDLE_NAMES` that
exist). Dragging a handle onto a pixel pins its frame to that pixel's camera ray
(:class:`~humim.ik.LineGoal`; the other joints held by the posture term), and a depth control moves
it along the ray (then a :class:`~humim.ik.PositionGoal` at that distance from the camera centre):

* ``POST /api/pin`` ``{"handle", "uv"?: [u, v] px, "depth"?: m, "depth_step"?: m}`` — pin a handle
  (``uv`` default: where it is now; ``depth`` is the distance from the camera centre along the ray,
  ``depth_step`` changes it from the handle's current one; neither: free along the ray, or the pin's
  depth when it has one), solve.
* ``POST /api/unpin`` ``{"handle"}`` (``"*"``: all).
* ``POST /api/save`` — write the pose to the init.json named on the command line
  (``{"joints": {name: rad}}``, every joint), never to a path from the page.

A state is ``{"q": {name: rad}, "goals": [{"role", "frame", "target", "weight", "enabled",
"error_mm", "position"}], "success", "status", "solve_ms", "server_ms", "seq"}`` (seen through a
camera, also ``"handles": [{"name", "frame", "uv", "depth", "pinned", "pin_uv", "pin_depth",
"error_px"}]``); ``seq`` is acknowledged by the page once the pose is on screen.
"""

from __future__ import annotations

import json
import math
import os
import sys
import threading
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..camera import Camera
from ..exceptions import ClipError, InvalidParameter
from ..skeleton import DEFAULT_REST, DEFAULT_URDF, Skeleton
from .scene import SceneStyle, SkeletonScene
from .server import ViewerServer, json_bool, json_number, json_str, json_vector

#: Slider half-range around the rest position of each end-effector [m].
GOAL_RANGE = 0.6
#: Weight of the posture term toward the current q [1/rad^2] (keeps untouched joints still).
POSTURE_WEIGHT = 1e-4
#: Largest goal coordinate accepted [m] (larger is a unit mistake, and would overflow the errors in mm).
MAX_COORD = 1000.0
#: Largest goal weight accepted.
MAX_WEIGHT = 1e6
#: Largest joint value accepted before clamping into the limits [rad or m].
MAX_JOINT_VALUE = 1e3
#: Most goal edits in one request.
MAX_EDITS = 64
#: Handles seen through a camera, in this order, when the skeleton has such a role or keypoint.
HANDLE_NAMES = ("head", "left_hand", "right_hand", "left_elbow", "right_elbow")
#: Distances from the camera centre a pinned handle may be put at [m].
DEPTH_RANGE = (0.1, 50.0)
#: Largest single depth change [m].
MAX_DEPTH_STEP = 2.0
#: Most URDFs listed from the ``--urdf-dir`` folder.
MAX_LISTED_URDFS = 500
#: The one answer to a URDF the server does not offer (never tells an existing file from a missing one).
URDF_REFUSAL = (
    "/api/load: 'urdf' is not one of the URDFs this server offers (see 'urdfs' in /api/model; "
    "start humim pose with --urdf FILE or --urdf-dir DIR to offer more)"
)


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


class UrdfChoices:
    """The URDFs a posing page may load: files named on the command line and the ``*.urdf`` under a folder.

    The page names one by its label (:meth:`labels`); :meth:`resolve` maps a label back to its file
    and refuses anything else with :data:`URDF_REFUSAL`, whatever exists on disk.
    """

    def __init__(self, files: Iterable[str | Path] = (), folder: str | Path | None = None) -> None:
        self.files = [Path(f).expanduser().resolve() for f in files]
        self.folder = None if folder is None else Path(folder).expanduser().resolve()
        if self.folder is not None and not self.folder.is_dir():
            raise InvalidParameter(f"--urdf-dir {folder}: not a folder")

    def mapping(self) -> dict[str, Path]:
        """label -> file, rescanning the folder (files added while the server runs appear)."""
        out: dict[str, Path] = {str(f): f for f in self.files}
        if self.folder is not None:
            n = 0
            for p in sorted(self.folder.rglob("*.urdf")):
                real = p.resolve()
                if not real.is_file() or not real.is_relative_to(self.folder):
                    continue  # a link out of the folder is not offered
                out.setdefault(p.relative_to(self.folder).as_posix(), real)
                n += 1
                if n >= MAX_LISTED_URDFS:
                    break
        return out

    def labels(self) -> list[str]:
        """The names the page may send as ``urdf`` ("" is the default model)."""
        return ["", *self.mapping()]

    def resolve(self, label: str | None) -> Path | None:
        """The file of a label (None for the default model); InvalidParameter(:data:`URDF_REFUSAL`) otherwise."""
        if label is None or label == "":
            return None
        path = self.mapping().get(label)
        if path is None:
            raise InvalidParameter(URDF_REFUSAL)
        return path


@dataclass(frozen=True)
class ImageView:
    """The posing page seen through a camera over one video frame (``humim init``).

    Attributes:
        camera: the clip's camera (world frame of the URDF).
        image: the frame, BGR uint8 (camera.height, camera.width, 3).
        frame: its index in the video.
        source: where it comes from (shown on the page).
    """

    camera: Camera
    image: np.ndarray = field(repr=False)
    frame: int = 0
    source: str = ""

    def __post_init__(self) -> None:
        img = np.asarray(self.image)
        if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
            raise InvalidParameter(f"ImageView image must be a BGR uint8 (H, W, 3) array, got {img.dtype} {img.shape}")
        if img.shape[:2] != (self.camera.height, self.camera.width):
            raise InvalidParameter(
                f"ImageView image is {img.shape[1]}x{img.shape[0]} but the camera is {self.camera.width}x"
                f"{self.camera.height}"
            )


@dataclass
class Pin:
    """A handle held on the camera ray through pixel ``uv`` (free along it, or at ``depth`` m from the centre)."""

    uv: np.ndarray
    depth: float | None = None


@dataclass
class GoalState:
    """One end-effector goal of the posing page."""

    role: str
    frame: str
    target: np.ndarray
    weight: float = 1.0
    enabled: bool = True
    center: np.ndarray | None = None  # slider centre [m, world]


def handle_frames(skeleton: Skeleton) -> dict[str, str]:
    """Handle name -> frame for :data:`HANDLE_NAMES` the skeleton has (end-effector role, keypoint or frame)."""
    out = {}
    for name in HANDLE_NAMES:
        frame = skeleton.end_effectors.get(name) or skeleton.keypoints.get(name)
        if frame is None and name in skeleton.frame_names:
            frame = name
        if frame is not None:
            out[name] = frame
    return out


class PosingSession:
    """State and JSON endpoints of the posing page (see the module docstring).

    Args:
        server: the viewer server to register the endpoints on.
        skeleton: the model posed.
        style: scene colours and sizes.
        urdfs: the URDFs ``/api/load`` may switch to (default: only the default model).
        view: look through this camera over this frame, with handles (``humim init``); None: the
            orbit view with goal sliders (``humim pose``).
        q0: starting joint vector (default: the rest pose).
        save_to: init.json ``/api/save`` writes (None: no saving).
    """

    def __init__(
        self,
        server: ViewerServer,
        skeleton: Skeleton,
        *,
        style: SceneStyle | None = None,
        urdfs: UrdfChoices | None = None,
        view: ImageView | None = None,
        q0: np.ndarray | None = None,
        save_to: str | Path | None = None,
    ) -> None:
        self.server = server
        self.style = style
        self.urdfs = urdfs or UrdfChoices()
        self.view = view
        self.save_to = None if save_to is None else Path(save_to)
        self.saved: list[Path] = []
        self._lock = threading.Lock()
        self.timings: list[dict[str, float]] = []
        self._seq = 0
        self._set_skeleton(skeleton, q0)
        endpoints: list[tuple[str, Any, bool]] = [
            ("model", self.api_model, True),
            ("state", self.api_state, True),
            ("goals", self.api_goals, False),
            ("joint", self.api_joint, False),
            ("reset", self.api_reset, False),
            ("snap", self.api_snap, False),
            ("load", self.api_load, False),
        ]
        if view is not None:
            endpoints += [("pin", self.api_pin, False), ("unpin", self.api_unpin, False)]
        if self.save_to is not None:
            endpoints.append(("save", self.api_save, False))
        for name, fn, read_only in endpoints:
            server.add_api(name, fn, read_only=read_only)

    # ------------------------------------------------------------------ model
    def _set_skeleton(self, skeleton: Skeleton, q0: np.ndarray | None = None) -> None:
        from ..ik import IKOptions, IKSolver

        q = skeleton.rest() if q0 is None else skeleton.clamp(skeleton.check_q(np.asarray(q0, dtype=float), "q0"))
        self.skeleton = skeleton.copy()
        self.solver = IKSolver(skeleton, options=IKOptions(restarts=0, max_iterations=60))
        camera = self.view.camera if self.view is not None else None
        self.scene = SkeletonScene(skeleton, camera, style=self.style, through_camera=camera is not None)
        self.q = q
        self.handles = handle_frames(self.skeleton) if self.view is not None else {}
        self.pins: dict[str, Pin] = {}
        if self.view is None:
            pos = self.skeleton.frame_positions(self.q, list(skeleton.end_effectors.values()))
            self.goals = {
                role: GoalState(role, frame, pos[i].copy(), center=pos[i].copy())
                for i, (role, frame) in enumerate(skeleton.end_effectors.items())
            }
        else:
            self.goals = {}  # seen through the camera the handles are the goals
        self.last: dict[str, Any] = {"success": True, "status": "rest" if q0 is None else "start", "solve_ms": 0.0}
        self.server.send(self.scene.setup_commands())
        if self.view is not None:
            self.server.send(self.scene.frame_command(self.view.image))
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

    def handle_state(self) -> list[dict[str, Any]]:
        """Per handle: its pixel (camera projection) and distance from the camera centre now, and its pin."""
        if self.view is None or not self.handles:
            return []
        cam = self.view.camera
        pos = self.skeleton.frame_positions(self.q, list(self.handles.values()))
        uv = cam.project(pos)
        out = []
        for i, (name, frame) in enumerate(self.handles.items()):
            pin = self.pins.get(name)
            out.append(
                {
                    "name": name,
                    "frame": frame,
                    "uv": uv[i].tolist(),
                    "depth": float(np.linalg.norm(pos[i] - cam.center)),
                    "in_front": bool(cam.depth(pos[i]) > 0),
                    "pinned": pin is not None,
                    "pin_uv": None if pin is None else pin.uv.tolist(),
                    "pin_depth": None if pin is None else pin.depth,
                    "error_px": None if pin is None else float(np.linalg.norm(uv[i] - pin.uv)),
                }
            )
        return out

    def state(self) -> dict[str, Any]:
        """The current state (see the module docstring)."""
        err = self.errors()
        pos = (
            self.skeleton.frame_positions(self.q, [g.frame for g in self.goals.values()])
            if self.goals
            else np.zeros((0, 3))
        )
        out = {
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
        if self.view is not None:
            out["handles"] = self.handle_state()
        return out

    # ------------------------------------------------------------------ actions
    def _pin_goals(self) -> list[Any]:
        from ..ik import LineGoal, PositionGoal

        if self.view is None:
            return []
        goals: list[Any] = []
        for name, pin in self.pins.items():
            origin, direction = self.view.camera.ray(pin.uv)
            frame = self.handles[name]
            if pin.depth is None:
                goals.append(LineGoal(frame, origin, direction))
            else:
                goals.append(PositionGoal(frame, origin + pin.depth * direction))
        return goals

    def solve(self) -> None:
        """Run the IK from the current q toward the enabled goals and pins, and update the scene."""
        from ..ik import PositionGoal, PostureGoal

        goals = [PositionGoal(g.frame, g.target, g.weight) for g in self.goals.values() if g.enabled and g.weight > 0]
        goals += self._pin_goals()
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

    def _timed(self, t0: float) -> dict[str, Any]:
        out = self.state()
        out["server_ms"] = 1000 * (time.perf_counter() - t0)
        self.timings.append({"solve_ms": out["solve_ms"], "server_ms": out["server_ms"]})
        del self.timings[:-1000]
        return out

    def set_goals(self, edits: list[Any]) -> dict[str, Any]:
        """Apply goal edits ``{"role", "target"?, "weight"?, "enabled"?}``, solve, return the state.

        Every edit is checked before any is applied (InvalidParameter naming the edit and field).
        """
        t0 = time.perf_counter()
        if len(edits) > MAX_EDITS:
            raise InvalidParameter(f"at most {MAX_EDITS} goal edits per request, got {len(edits)}")
        checked: list[tuple[GoalState, np.ndarray | None, float | None, bool | None]] = []
        for k, e in enumerate(edits):
            if not isinstance(e, Mapping):
                raise InvalidParameter(f"goals[{k}] must be an object {{'role', 'target'?, 'weight'?, 'enabled'?}}")
            role = json_str(e.get("role"), f"goals[{k}].role", max_len=200)
            if role not in self.goals:
                raise InvalidParameter(f"unknown goal role {role!r}; have {sorted(self.goals)}")
            target = e.get("target")
            weight = e.get("weight")
            enabled = e.get("enabled")
            checked.append(
                (
                    self.goals[role],
                    None if target is None else json_vector(target, 3, f"goal {role!r}: target [m]", bound=MAX_COORD),
                    None if weight is None else json_number(weight, f"goal {role!r}: weight", lo=0, hi=MAX_WEIGHT),
                    None if enabled is None else json_bool(enabled, f"goal {role!r}: enabled"),
                )
            )
        for g, target, weight, enabled in checked:
            if target is not None:
                g.target = target
            if weight is not None:
                g.weight = weight
            if enabled is not None:
                g.enabled = enabled
        self.solve()
        return self._timed(t0)

    def set_joint(self, name: Any, value: Any) -> dict[str, Any]:
        """Set one joint [rad] (clamped into its limits) without IK."""
        i = self.skeleton.joint_index(json_str(name, "'name'", max_len=200))
        v = json_number(value, f"joint {name!r}: 'value'", lo=-MAX_JOINT_VALUE, hi=MAX_JOINT_VALUE)
        q = self.q.copy()
        q[i] = v
        self.q = self.skeleton.clamp(q)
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

    def pin(self, handle: Any, uv: Any = None, depth: Any = None, depth_step: Any = None) -> dict[str, Any]:
        """Pin a handle to the ray through pixel ``uv`` (at ``depth`` m, or moved by ``depth_step`` m), solve."""
        t0 = time.perf_counter()
        if self.view is None:
            raise InvalidParameter("/api/pin needs a camera view (humim init)")
        name = json_str(handle, "'handle'", max_len=200)
        if name not in self.handles:
            raise InvalidParameter(f"unknown handle {name!r}; have {list(self.handles)}")
        cam = self.view.camera
        old = self.pins.get(name)
        p = self.skeleton.frame_positions(self.q, [self.handles[name]])[0]
        if uv is not None:
            px = json_vector(uv, 2, "'uv' [px]", bound=1e6)
            w, h = cam.width, cam.height
            if not (-w <= px[0] <= 2 * w and -h <= px[1] <= 2 * h):
                raise InvalidParameter(f"'uv' {px.tolist()} is too far outside the {w}x{h} image")
        elif old is not None:
            px = old.uv
        else:
            if cam.depth(p) <= 0:
                raise InvalidParameter(f"handle {name!r} is behind the camera: drag it onto the image")
            px = cam.project(p)
        if depth is not None and depth_step is not None:
            raise InvalidParameter("give 'depth' or 'depth_step', not both")
        new_depth = old.depth if old is not None else None
        if depth is not None:
            new_depth = json_number(depth, "'depth' [m]", lo=DEPTH_RANGE[0], hi=DEPTH_RANGE[1])
        elif depth_step is not None:
            step = json_number(depth_step, "'depth_step' [m]", lo=-MAX_DEPTH_STEP, hi=MAX_DEPTH_STEP)
            origin, direction = cam.ray(px)
            along = float((p - origin) @ direction)  # where the handle is along the ray now
            new_depth = float(np.clip(along + step, *DEPTH_RANGE))
        self.pins[name] = Pin(np.asarray(px, dtype=float), new_depth)
        self.solve()
        return self._timed(t0)

    def unpin(self, handle: Any) -> dict[str, Any]:
        """Release a handle (``"*"``: all); the pose stays."""
        name = json_str(handle, "'handle'", max_len=200)
        if name == "*":
            self.pins.clear()
        elif name in self.handles:
            self.pins.pop(name, None)
        else:
            raise InvalidParameter(f"unknown handle {name!r}; have {list(self.handles)}")
        self._push()
        return self.state()

    def init_json(self) -> dict[str, Any]:
        """The pose in the clip contract's init.json form: every joint by name (locked ones too) [rad]."""
        return {"joints": {**self.skeleton.q_to_dict(self.q), **self.skeleton.locked_joints}}

    def save(self) -> dict[str, Any]:
        """Write :meth:`init_json` to ``save_to`` (atomically: a temporary file renamed)."""
        if self.save_to is None:
            raise InvalidParameter("this server was started without an output file")
        path = self.save_to
        data = self.init_json()
        tmp = path.with_name(f".{path.name}.tmp")
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp.write_text(json.dumps(data, indent=2) + "\n")
            os.replace(tmp, path)
        except OSError as e:
            raise ClipError(f"cannot write {path}: {e.strerror or e}") from e
        self.saved.append(path)
        print(f"humim: saved {path} ({len(data['joints'])} joints)", file=sys.stderr, flush=True)
        return {"path": str(path), "joints": len(data["joints"]), "saved": len(self.saved)}

    def model(self) -> dict[str, Any]:
        """Joints (name, lower, upper), goals with slider ranges, the URDFs offered, the view, and the state."""
        sk = self.skeleton
        lo = np.where(np.isfinite(sk.lower), sk.lower, -math.pi)
        hi = np.where(np.isfinite(sk.upper), sk.upper, math.pi)
        out: dict[str, Any] = {
            "urdf": str(sk.urdf_path) if sk.urdf_path else None,
            "urdfs": self.urdfs.labels(),
            "joints": [{"name": n, "lower": float(lo[i]), "upper": float(hi[i])} for i, n in enumerate(sk.joint_names)],
            "goals": [
                {
                    "role": r,
                    "frame": g.frame,
                    "range": [[float(c - GOAL_RANGE), float(c + GOAL_RANGE)] for c in g.center],
                }
                for r, g in self.goals.items()
            ],
            "view": None,
            "save_to": None if self.save_to is None else str(self.save_to),
            "state": self.state(),
        }
        if self.view is not None:
            out["view"] = {
                **self.scene.camera_view(),
                "frame": self.view.frame,
                "source": self.view.source,
                "depth_range": list(DEPTH_RANGE),
            }
        return out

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
            return self.set_joint(payload.get("name"), payload.get("value"))

    def api_reset(self, payload: dict[str, Any]) -> dict[str, Any]:
        with self._lock:
            self.q = self.skeleton.rest()
            self.pins.clear()
            self.last = {"success": True, "status": "rest", "solve_ms": 0.0}
            return self.snap()

    def api_snap(self, payload: dict[str, Any]) -> dict[str, Any]:
        with self._lock:
            return self.snap()

    def api_pin(self, payload: dict[str, Any]) -> dict[str, Any]:
        with self._lock:
            return self.pin(payload.get("handle"), payload.get("uv"), payload.get("depth"), payload.get("depth_step"))

    def api_unpin(self, payload: dict[str, Any]) -> dict[str, Any]:
        with self._lock:
            return self.unpin(payload.get("handle"))

    def api_save(self, payload: dict[str, Any]) -> dict[str, Any]:
        with self._lock:
            return self.save()

    def api_load(self, payload: dict[str, Any]) -> dict[str, Any]:
        urdf = payload.get("urdf")
        if urdf is not None:
            urdf = json_str(urdf, "'urdf'")
        ee_text = payload.get("end_effectors")
        if ee_text is not None:
            ee_text = json_str(ee_text, "'end_effectors'")
        path = self.urdfs.resolve(urdf)  # before anything else touches the disk
        ee = parse_end_effectors(ee_text or None)
        sk = load_skeleton(path, ee)
        with self._lock:
            self._set_skeleton(sk)
            return self.model()


def serve_posing(
    urdf: str | Path | None = None,
    *,
    end_effectors: Mapping[str, str] | None = None,
    urdf_dir: str | Path | None = None,
    host: str = "127.0.0.1",
    port: int | None = None,
    seconds: float | None = None,
) -> int:
    """Run the posing page until interrupted (or ``seconds``); prints the URL (with its token) on stdout."""
    urdfs = UrdfChoices([urdf] if urdf is not None else [], urdf_dir)
    sk = load_skeleton(urdf, end_effectors)
    with ViewerServer(host=host, port=port, home="/viewer/pose.html") as server:
        PosingSession(server, sk, urdfs=urdfs)
        serve(
            server, f"humim pose: {sk.urdf_path} ({sk.nq} joints, goals {sorted(sk.end_effectors)}); Ctrl-C to stop",
            seconds,
        )
    return 0


def serve(server: ViewerServer, banner: str, seconds: float | None) -> None:
    """Print the page's URL (with its token) on stdout and ``banner`` on stderr, then serve until Ctrl-C
    (or for ``seconds``)."""
    print(server.url, flush=True)
    print(banner, file=sys.stderr, flush=True)
    deadline = None if seconds is None else time.monotonic() + seconds
    try:
        while deadline is None or time.monotonic() < deadline:
            time.sleep(0.2 if deadline is None else max(0.0, min(0.2, deadline - time.monotonic())))
    except KeyboardInterrupt:
        pass
