"""Exports of a pose track: ``angles.csv``, ``markers.trc`` (OpenSim) and ``motion.bvh`` (Blender, ...).

Axes of the exported files (TRC and BVH): humim's world is z up, x forward, y left (REP 103);
OpenSim and BVH viewers are y up. Exports use **X = x (forward), Y = z (up), Z = -y (right)**
(a proper rotation, :data:`WORLD_TO_YUP`), i.e. OpenSim's ground frame convention (x forward,
y up, z to the subject's right). A URDF whose world is not z up (e.g. y up) is detected from
the data (:func:`humim.angles.body_axes`: pelvis -> neck snapped to the nearest world axis) and
passed as ``axes``: the exports are then rotated so that the body is still upright in Y
(:func:`export_rotation`). Units: TRC millimetres; BVH centimetres by default (``units="m"`` for
metres); angles.csv degrees.
"""

from __future__ import annotations

import csv
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

from .angles import AngleSeries
from .clinical import fill_gaps
from .exceptions import HumimWarning, InvalidParameter, ShapeError
from .export import ANGLES_CSV, MARKERS_TRC, MOTION_BVH, atomic_file, atomic_write_text  # noqa: F401 (re-exported)
from .skeleton import Skeleton

#: p_yup = WORLD_TO_YUP @ p_world (rows: X = x, Y = z, Z = -y).
WORLD_TO_YUP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])



def export_rotation(axes: np.ndarray | None = None) -> np.ndarray:
    """p_export = R @ p_world for body axes (3x3, columns forward, left, up in world coordinates).

    Rows of R: X = forward, Y = up, Z = right (= -left). ``axes`` None (z up, facing +x) gives
    :data:`WORLD_TO_YUP`.
    """
    if axes is None:
        return WORLD_TO_YUP
    U = np.asarray(axes, dtype=float)
    if U.shape != (3, 3) or not np.allclose(U.T @ U, np.eye(3), atol=1e-9) or np.linalg.det(U) < 0:
        raise InvalidParameter(f"axes must be a proper 3x3 rotation (columns forward, left, up), got {U.tolist()}")
    return WORLD_TO_YUP @ U.T


#: Euler orders tried for each BVH joint (BVH channel order; R = R_first R_second R_third).
BVH_ORDERS = ("ZXY", "ZYX", "YXZ", "YZX", "XYZ", "XZY")
_UNIT_SCALE = {"m": 1.0, "cm": 100.0, "mm": 1000.0}


# ---------------------------------------------------------------------------------------------- angles.csv
def write_angles_csv(path: str | Path, angles: AngleSeries, frames: np.ndarray | None = None) -> Path:
    """``frame,time,<angle>...`` with time in s and angles in degrees (empty cell = undefined), written whole."""
    path = Path(path)
    frames = np.arange(len(angles)) if frames is None else np.asarray(frames)
    if len(angles) == 0:
        raise InvalidParameter(f"{path}: no frame to write")
    with atomic_file(path, newline="") as f:
        w = csv.writer(f)
        w.writerow(["frame", "time", *angles.names])
        for i in range(len(angles)):
            w.writerow([int(frames[i]), f"{angles.time[i]:.6f}",
                         *("" if not math.isfinite(v) else f"{v:.4f}" for v in angles.values[i])])
    return path


def read_angles_csv(path: str | Path) -> tuple[np.ndarray, AngleSeries]:
    """(frames, AngleSeries) from an angles.csv."""
    with Path(path).open(newline="") as f:
        rows = list(csv.reader(f))
    header = rows[0]
    if header[:2] != ["frame", "time"]:
        raise InvalidParameter(f"{path}: header must start with 'frame,time', got {header[:2]}")
    data = np.array([[float(v) if v != "" else math.nan for v in r] for r in rows[1:] if r], dtype=float)
    data = data.reshape(-1, len(header))
    return data[:, 0].astype(int), AngleSeries(data[:, 1], header[2:], data[:, 2:])


# ---------------------------------------------------------------------------------------------- TRC
def write_trc(path: str | Path, keypoints: np.ndarray, names: Sequence[str], rate: float,
              *, time: np.ndarray | None = None, units: str = "mm", axes: np.ndarray | None = None) -> Path:
    """OpenSim marker file (tab separated) of world keypoints (T, k, 3) [m] converted to y-up.

    ``axes``: the body's forward, left, up directions in the world (:func:`export_rotation`; default z up).

    Header: ``PathFileType 4 (X/Y/Z) <file>``, the ``DataRate CameraRate NumFrames NumMarkers Units
    OrigDataRate OrigDataStartFrame OrigNumFrames`` line and its values, marker names, ``X1 Y1 Z1 ...``
    and a blank line; then ``Frame#`` (1-based) and ``Time`` [s] per row. A missing (NaN) marker
    position is left as empty cells, the TRC way of saying a marker was not seen in a frame (OpenSim's
    IK leaves it out of that frame), with a HumimWarning counting them. Written whole (atomic).
    """
    if units not in ("mm", "m"):
        raise InvalidParameter(f"TRC units must be 'mm' or 'm', got {units!r}")
    kp = np.asarray(keypoints, dtype=float)
    if kp.ndim != 3 or kp.shape[1:] != (len(names), 3):
        raise ShapeError(f"keypoints must have shape (T, {len(names)}, 3), got {kp.shape}")
    if not (math.isfinite(rate) and rate > 0):
        raise InvalidParameter(f"TRC rate must be a positive frame rate [Hz], got {rate}")
    path = Path(path)
    T, k = kp.shape[:2]
    if T == 0:
        raise InvalidParameter(f"{path}: no frame to write")
    missing = ~np.isfinite(kp).all(axis=-1)
    if missing.any():
        warnings.warn(f"{path}: {int(missing.sum())} marker position(s) missing in {int(missing.any(axis=1).sum())} "
                      "frame(s), left as empty cells (a missing marker)", HumimWarning, stacklevel=2)
    p = kp @ export_rotation(axes).T * _UNIT_SCALE[units]
    t = np.arange(T) / rate if time is None else np.asarray(time, dtype=float)
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
        f"{rate:.6g}\t{rate:.6g}\t{T}\t{k}\t{units}\t{rate:.6g}\t1\t{T}",
        "\t".join(["Frame#", "Time", *(f"{n}\t\t" for n in names)]).rstrip("\t"),
        "\t".join(["", "", *(f"X{i + 1}\tY{i + 1}\tZ{i + 1}" for i in range(k))]),
        "",
    ]
    for i in range(T):
        vals = ("" if not math.isfinite(v) else f"{v:.5f}" for v in p[i].ravel())
        lines.append("\t".join([str(i + 1), f"{t[i]:.6f}", *vals]))
    return atomic_write_text(path, "\n".join(lines) + "\n")


# ---------------------------------------------------------------------------------------------- BVH
@dataclass
class BvhJoint:
    """One node of the exported BVH hierarchy.

    Attributes:
        name: BVH joint name (the URDF link moved by the last Pinocchio joint of the group).
        parent: index of the parent node (-1 for the root).
        pin_joint: Pinocchio joint id whose frame this node follows (0 = universe for the root).
        offset: (3,) offset from the parent node in the parent's frame [m], humim axes.
        end_site: (3,) End Site offset [m] in this node's frame, or None.
        end_site_keypoint: keypoint name placed at the End Site, or None.
        keypoints: keypoint names located at this node's origin.
    """

    name: str
    parent: int
    pin_joint: int
    offset: np.ndarray
    end_site: np.ndarray | None = None
    end_site_keypoint: str | None = None
    keypoints: tuple[str, ...] = ()


def _body_name(model: pin.Model, joint_id: int) -> str:
    for f in model.frames:
        if (f.parentJoint == joint_id and f.type == pin.FrameType.BODY
                and np.allclose(f.placement.translation, 0) and np.allclose(f.placement.rotation, np.eye(3))):
            return f.name
    return model.names[joint_id]


def bvh_hierarchy(skeleton: Skeleton) -> list[BvhJoint]:
    """The BVH joints of a skeleton: Pinocchio joints, with zero-offset single-child chains merged.

    A Pinocchio joint is merged into its parent when it sits at the parent's origin, is the
    parent's only child and no keypoint hangs on the parent, so the three rotations of e.g. a
    shoulder become one BVH joint with three channels. Keypoints at a node's origin are that
    node; others become the node's End Site (leaf nodes with one such keypoint) or extra
    zero-motion child joints.
    """
    model = skeleton.model
    kp_frames = {name: skeleton.frame_id(fr) for name, fr in skeleton.keypoints.items()}
    kp_on_joint: dict[int, list[str]] = {}
    for name, fid in kp_frames.items():
        kp_on_joint.setdefault(int(model.frames[fid].parentJoint), []).append(name)
    children: dict[int, list[int]] = {j: [] for j in range(model.njoints)}
    for j in range(1, model.njoints):
        children[int(model.parents[j])].append(j)
    merged_into: dict[int, int] = {}  # pinocchio joint -> the group's last joint

    def last_of(j: int) -> int:
        while len(children[j]) == 1:
            c = children[j][0]
            if np.linalg.norm(model.jointPlacements[c].translation) > 1e-9 or kp_on_joint.get(j):
                break
            if not np.allclose(model.jointPlacements[c].rotation, np.eye(3), atol=1e-12):
                break
            merged_into[j] = c
            j = c
        return j

    nodes: list[BvhJoint] = []
    root_name = next((f.name for f in model.frames if f.parentJoint == 0 and f.type == pin.FrameType.BODY),
                     "root")
    nodes.append(BvhJoint(root_name, -1, 0, np.zeros(3)))
    stack = [(c, 0) for c in reversed(children[0])]
    while stack:
        first, parent_node = stack.pop()
        last = last_of(first)
        offset = np.array(model.jointPlacements[first].translation)
        nodes.append(BvhJoint(_body_name(model, last), parent_node, last, offset))
        idx = len(nodes) - 1
        for c in reversed(children[last]):
            stack.append((c, idx))
    # keypoints
    extra: list[BvhJoint] = []
    for i, node in enumerate(nodes):
        names = kp_on_joint.get(node.pin_joint, [])
        at_origin, away = [], []
        for n in names:
            pl = model.frames[kp_frames[n]].placement
            (at_origin if np.linalg.norm(pl.translation) < 1e-9 else away).append(n)
        node.keypoints = tuple(at_origin)
        has_children = any(nd.parent == i for nd in nodes)
        for j, n in enumerate(away):
            off = np.array(model.frames[kp_frames[n]].placement.translation)
            if j == 0 and not has_children:
                node.end_site, node.end_site_keypoint = off, n
            else:
                extra.append(BvhJoint(f"{n}_site", i, -1, off, np.zeros(3), None, (n,)))
    for e in extra:
        nodes.append(e)
    return nodes


def _euler(R: np.ndarray, order: str) -> np.ndarray:
    """Intrinsic Euler angles [deg] (T, 3) in BVH channel order, R = R_a R_b R_c."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gimbal lock warning: the angles still reproduce R
        e = Rotation.from_matrix(R).as_euler(order.upper(), degrees=True)
    return np.unwrap(e, period=360.0, axis=0)


def _filled(Q: np.ndarray, skeleton: Skeleton, path: Path) -> np.ndarray:
    """Q (T, nq) with non-finite values interpolated per joint over time (rest value for a joint with none)."""
    bad = ~np.isfinite(Q)
    if not bad.any():
        return Q
    out = Q.copy()
    rest = skeleton.rest()
    for j in np.flatnonzero(bad.any(axis=0)):
        out[:, j] = fill_gaps(Q[:, j])[0] if (~bad[:, j]).any() else rest[j]
    frames = bad.any(axis=1)
    warnings.warn(f"{path}: {int(bad.sum())} missing joint value(s) in {int(frames.sum())} of {len(Q)} frame(s) "
                  "interpolated from the frames around them (BVH needs a value in every frame)", HumimWarning,
                  stacklevel=3)
    return out


def write_bvh(path: str | Path, skeleton: Skeleton, Q: np.ndarray, rate: float, *, units: str = "cm",
              axes: np.ndarray | None = None) -> Path:
    """BVH animation of joint vectors Q (T, nq) on the skeleton's hierarchy (:func:`bvh_hierarchy`).

    Each BVH joint's frame is its Pinocchio joint frame expressed in y-up axes (:data:`WORLD_TO_YUP`);
    its rotation channels are the rotation relative to the parent node's frame, in the Euler order
    (chosen per joint among :data:`BVH_ORDERS`) whose middle angle stays farthest from +-90 deg
    over the clip. The root has ``Xposition Yposition Zposition`` and three rotations. OFFSETs
    and positions in ``units`` (``cm`` default, or ``m``/``mm``). ``Frame Time`` = 1 / rate.
    ``axes``: the body's forward, left, up directions in the world (:func:`export_rotation`; default z up).
    A BVH has a value in every channel of every frame: missing (NaN) joint values are interpolated
    between the frames around them (held at the ends; a joint with no value at all at its rest
    value), with a HumimWarning counting them. Written whole (atomic).
    """
    if units not in _UNIT_SCALE:
        raise InvalidParameter(f"BVH units must be one of {sorted(_UNIT_SCALE)}, got {units!r}")
    if not (math.isfinite(rate) and rate > 0):
        raise InvalidParameter(f"BVH rate must be a positive frame rate [Hz], got {rate}")
    Q = np.atleast_2d(np.asarray(Q, dtype=float))
    if Q.shape[1] != skeleton.nq:
        raise ShapeError(f"Q must have shape (T, {skeleton.nq}), got {Q.shape}")
    if len(Q) == 0:
        raise InvalidParameter(f"{path}: no frame to write")
    Q = _filled(Q, skeleton, Path(path))
    nodes = bvh_hierarchy(skeleton)
    scale = _UNIT_SCALE[units]
    C = export_rotation(axes)
    T = len(Q)
    # world rotations/positions of every node's Pinocchio joint frame
    R = np.empty((T, len(nodes), 3, 3))
    P = np.empty((T, len(nodes), 3))
    for t, q in enumerate(Q):
        skeleton.forward(q)
        for i, nd in enumerate(nodes):
            if nd.pin_joint < 0:
                R[t, i] = R[t, nd.parent]
                P[t, i] = P[t, nd.parent] + R[t, nd.parent] @ nd.offset
                continue
            M = skeleton.data.oMi[nd.pin_joint]
            R[t, i] = M.rotation
            P[t, i] = M.translation
    Ryup = C @ R @ C.T  # frames in y-up axes: rotation of node frame (y-up coords) in y-up world
    local = np.empty_like(Ryup)
    for i, nd in enumerate(nodes):
        local[:, i] = Ryup[:, i] if nd.parent < 0 else np.swapaxes(Ryup[:, nd.parent], -1, -2) @ Ryup[:, i]
    orders, eulers = [], []
    for i in range(len(nodes)):
        best, best_e, best_m = None, None, np.inf
        for o in BVH_ORDERS:
            e = _euler(local[:, i], o)
            m = float(np.max(np.abs(np.sin(np.radians(e[:, 1])))))  # 1 at gimbal lock
            if m < best_m - 1e-9:
                best, best_e, best_m = o, e, m
        orders.append(best)
        eulers.append(best_e)
    lines = ["HIERARCHY"]

    def emit(i: int, depth: int) -> None:
        nd = nodes[i]
        ind = "  " * depth
        kind = "ROOT" if nd.parent < 0 else "JOINT"
        lines.append(f"{ind}{kind} {nd.name}")
        lines.append(f"{ind}{{")
        off = C @ nd.offset * scale
        lines.append(f"{ind}  OFFSET {off[0]:.6f} {off[1]:.6f} {off[2]:.6f}")
        rot = " ".join(f"{a}rotation" for a in orders[i])
        if nd.parent < 0:
            lines.append(f"{ind}  CHANNELS 6 Xposition Yposition Zposition {rot}")
        else:
            lines.append(f"{ind}  CHANNELS 3 {rot}")
        kids = [j for j, c in enumerate(nodes) if c.parent == i]
        for j in kids:
            emit(j, depth + 1)
        if not kids:
            es = C @ (nd.end_site if nd.end_site is not None else np.zeros(3)) * scale
            lines.append(f"{ind}  End Site")
            lines.append(f"{ind}  {{")
            lines.append(f"{ind}    OFFSET {es[0]:.6f} {es[1]:.6f} {es[2]:.6f}")
            lines.append(f"{ind}  }}")
        lines.append(f"{ind}}}")

    order_dfs: list[int] = []

    def dfs(i: int) -> None:
        order_dfs.append(i)
        for j, c in enumerate(nodes):
            if c.parent == i:
                dfs(j)

    emit(0, 0)
    dfs(0)
    lines += ["MOTION", f"Frames: {T}", f"Frame Time: {1.0 / rate:.8f}"]
    root_pos = (P[:, 0] @ C.T) * scale
    for t in range(T):
        vals = [*root_pos[t]]
        for i in order_dfs:
            vals += list(eulers[i][t])
        lines.append(" ".join(f"{v:.6f}" for v in vals))
    return atomic_write_text(path, "\n".join(lines) + "\n")
