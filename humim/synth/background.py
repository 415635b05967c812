"""Backgrounds: a procedural indoor scene ray-cast through the camera, or a photograph.

The procedural scene is built in a *scene frame* (x towards the camera, y to the person's left,
z up, origin at the person's hips) and placed in the world by ``up`` and ``forward``: a back wall
with a skirting board, side walls, ceiling, a plank floor, a bookshelf with books, a framed
picture, a door, a window, a plant, and for the seated default model a chair and the person's
legs (the URDF is an upper body; the legs are static scene content, so they are part of the
background image as they would be in a median-estimated background).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..camera import Camera
from ..exceptions import ClipError
from ..skeleton import Skeleton
from .render import DEFAULT_MATERIALS, Material, Raycaster, static_primitive


def load_background_image(path: str | Path, width: int, height: int) -> np.ndarray:
    """A photograph resized to cover ``width`` x ``height`` and centre-cropped (BGR uint8)."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise ClipError(f"{path}: background image not found or not decodable")
    h, w = img.shape[:2]
    f = max(width / w, height / h)
    nw, nh = max(width, round(w * f)), max(height, round(h * f))
    img = cv2.resize(img, (nw, nh), interpolation=cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR)
    x0, y0 = (nw - width) // 2, (nh - height) // 2
    return np.ascontiguousarray(img[y0 : y0 + height, x0 : x0 + width])


@dataclass(frozen=True)
class SceneLayout:
    """Where the room is, in the scene frame (metres).

    Attributes:
        floor: floor height (z) below the hips.
        wall: x of the back wall (negative: behind the person).
        side: |y| of the side walls.
        ceiling: ceiling height.
        chair, legs: draw a chair and seated legs (default model).
        person_scale: size of the seated person's legs and of the chair, relative to the 1.75 m model
            (the floor is given separately).
    """

    floor: float = -0.52
    wall: float = -1.45
    side: float = 2.3
    ceiling: float = 2.1
    chair: bool = True
    legs: bool = True
    person_scale: float = 1.0


def _boxes(rng: np.random.Generator, lay: SceneLayout) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(lo, hi, colour BGR 0-1) axis-aligned boxes of the furniture, scene frame."""
    f, w = lay.floor, lay.wall
    out = []

    def box(lo: tuple[float, float, float], hi: tuple[float, float, float], col: tuple[float, float, float]) -> None:
        out.append((np.array(lo, float), np.array(hi, float), np.array(col, float) / 255))

    # bookshelf against the back wall, on the person's left (image right)
    y0, y1, depth, top = 0.75, 1.55, 0.32, f + 1.55
    wood = (60, 95, 140)
    box((w, y0, f), (w + depth, y0 + 0.03, top), wood)
    box((w, y1 - 0.03, f), (w + depth, y1, top), wood)
    box((w, y0, top - 0.03), (w + depth, y1, top), wood)
    box((w, y0, f), (w + 0.02, y1, top), (50, 80, 120))
    levels = np.linspace(f + 0.05, top - 0.05, 5)
    for z in levels[:-1]:
        box((w, y0, z - 0.02), (w + depth, y1, z), wood)
        y = y0 + 0.04
        while y < y1 - 0.08:
            bw = rng.uniform(0.025, 0.06)
            bh = rng.uniform(0.18, 0.27)
            col = tuple(rng.uniform(30, 220, size=3))
            box((w + 0.03, y, z), (w + rng.uniform(0.2, 0.28), y + bw, z + bh), col)
            y += bw + rng.uniform(0.0, 0.012)
    # door on the right side of the back wall (image left)
    box((w, -2.05, f), (w + 0.03, -1.2, f + 2.0), (170, 190, 205))
    box((w + 0.03, -1.32, f + 0.95), (w + 0.07, -1.27, f + 1.0), (120, 150, 170))
    # low cabinet with a plant pot
    box((w, -0.95, f), (w + 0.4, -0.35, f + 0.55), (120, 120, 128))
    box((w + 0.1, -0.75, f + 0.55), (w + 0.3, -0.55, f + 0.72), (60, 80, 170))
    # radiator under the window
    box((w, 0.0, f + 0.12), (w + 0.08, 0.6, f + 0.55), (225, 228, 230))
    return out


def _wall_texture(y: np.ndarray, z: np.ndarray, lay: SceneLayout, noise: np.ndarray) -> np.ndarray:
    base = np.array([175, 198, 210], np.float32) / 255  # warm light paint (BGR)
    col = base * (1 + 0.05 * noise)[..., None]
    skirting = z < lay.floor + 0.1
    col[skirting] = np.array([230, 232, 235], np.float32) / 255
    # window (bright) and frame, picture with frame
    win = (y > -0.05) & (y < 0.65) & (z > lay.floor + 0.75) & (z < lay.floor + 1.75)
    frame = win & (
        (np.abs(y - 0.3) < 0.02)
        | (y < -0.02)
        | (y > 0.62)
        | (z < lay.floor + 0.78)
        | (z > lay.floor + 1.72)
        | (np.abs(z - (lay.floor + 1.25)) < 0.02)
    )
    sky = np.array([235, 225, 205], np.float32) / 255
    col[win] = sky * (1 + 0.04 * noise[win])[..., None] + np.float32(0.05) * (z[win] - lay.floor - 0.75)[:, None]
    col[frame] = np.array([245, 245, 245], np.float32) / 255
    pic = (y > -1.1) & (y < -0.45) & (z > lay.floor + 1.05) & (z < lay.floor + 1.5)
    inner = pic & (y > -1.07) & (y < -0.48) & (z > lay.floor + 1.08) & (z < lay.floor + 1.47)
    col[pic] = np.array([40, 60, 90], np.float32) / 255
    yy, zz = y[inner], z[inner]
    art = np.stack(
        [0.35 + 0.25 * np.sin(9 * yy), 0.55 + 0.2 * np.sin(7 * zz + 3 * yy), 0.45 + 0.3 * np.sin(5 * zz)],
        axis=-1,
    )
    col[inner] = art.astype(np.float32)
    return col


def _floor_texture(x: np.ndarray, y: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    plank_w = 0.14
    k = np.floor(y / plank_w).astype(np.int64)
    offs = rng.uniform(0, 3, size=64)
    tone = rng.uniform(0.85, 1.1, size=64)
    kk = k % 64
    xs = x + offs[kk]
    seam = (np.abs(((y / plank_w) % 1.0) - 0.5) > 0.47) | (np.abs((xs / 1.2) % 1.0 - 0.5) > 0.495)
    grain = 0.5 + 0.5 * np.sin(xs * 40 + 2 * np.sin(xs * 5 + kk))
    base = np.array([70, 115, 160], np.float32) / 255
    col = base[None] * (tone[kk] * (0.9 + 0.12 * grain))[:, None]
    col[seam] *= 0.6
    return col.astype(np.float32)


def procedural_background(
    camera: Camera,
    *,
    seed: int = 0,
    skeleton: Skeleton | None = None,
    raycaster: Raycaster | None = None,
    layout: SceneLayout | None = None,
    up: np.ndarray | None = None,
    forward: np.ndarray | None = None,
    origin: np.ndarray | None = None,
) -> np.ndarray:
    """Render the procedural room through ``camera`` (BGR uint8, camera size).

    The scene frame is placed by ``origin`` (hips), ``up`` and ``forward`` (towards the camera); by
    default from the skeleton (``Skeleton.up``; forward = horizontal direction to the camera).
    Chair and legs are drawn only for the default model's layout (a skeleton with a ``pelvis`` frame
    and z up), unless ``layout`` says otherwise. :func:`procedural_background_depth` also returns the depth.
    """
    return procedural_background_depth(camera, seed=seed, skeleton=skeleton, raycaster=raycaster, layout=layout,
                                       up=up, forward=forward, origin=origin)[0]


def procedural_background_depth(
    camera: Camera,
    *,
    seed: int = 0,
    skeleton: Skeleton | None = None,
    raycaster: Raycaster | None = None,
    layout: SceneLayout | None = None,
    up: np.ndarray | None = None,
    forward: np.ndarray | None = None,
    origin: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`procedural_background` and its depth: (BGR uint8 (H, W, 3), float32 (H, W) depth along the
    camera's z [m] of the room surface seen at each pixel centre)."""
    rng = np.random.default_rng([seed, 7])
    up_v = np.asarray(up if up is not None else (skeleton.up if skeleton is not None else (0, 0, 1)), float)
    up_v /= np.linalg.norm(up_v)
    if origin is None:
        origin = np.zeros(3)
    origin = np.asarray(origin, float)
    if forward is None:
        v = camera.center - origin
        v = v - up_v * (v @ up_v)
        forward = v if np.linalg.norm(v) > 1e-6 else np.cross(up_v, [0, 1, 0])
    fwd = np.asarray(forward, float)
    fwd = fwd - up_v * (fwd @ up_v)
    fwd /= np.linalg.norm(fwd)
    W = np.stack([fwd, np.cross(up_v, fwd), up_v], axis=1)  # scene -> world rotation
    default_like = skeleton is not None and "pelvis" in skeleton.frame_names and np.allclose(up_v, [0, 0, 1])
    if layout is None:
        layout = SceneLayout(chair=default_like, legs=default_like)
        if not default_like and skeleton is not None and skeleton.limbs:
            # another model: it stands (or sits) on the floor, the wall 1.2 m behind it
            A, B, r = skeleton.limb_segments(skeleton.rest())
            pts = np.concatenate([A, B]) - origin
            rr = np.concatenate([r, r])
            low = float((pts @ up_v - rr).min())
            back = float((pts @ fwd - rr).min())
            layout = SceneLayout(floor=low - 0.005, wall=back - 1.2, chair=False, legs=False)
    lay = layout
    H, Wd = camera.height, camera.width
    rc = raycaster if raycaster is not None else Raycaster(camera)
    dirs_w = rc.grid.world_dirs  # (H*W, 3)
    d = (dirs_w @ W).astype(np.float64)  # scene-frame directions
    o = W.T @ (camera.center - origin)
    n = d.shape[0]
    t_best = np.full(n, np.inf)
    col = np.zeros((n, 3), np.float32)
    nrm = np.zeros((n, 3), np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        planes = [  # (axis, value, normal sign)
            (2, lay.floor, 1.0),
            (0, lay.wall, 1.0),
            (1, lay.side, -1.0),
            (1, -lay.side, 1.0),
            (2, lay.ceiling, -1.0),
        ]
        t_planes = []
        for axis, val, _sgn in planes:
            t = (val - o[axis]) / d[:, axis]
            t = np.where(t > 1e-6, t, np.inf)
            t_planes.append(t)
        T = np.stack(t_planes)
        which = np.argmin(T, axis=0)
        t_best = T[which, np.arange(n)]
    P = o + t_best[:, None] * d
    noise_wall = cv2.resize(
        rng.uniform(-1, 1, (6, 8)).astype(np.float32), (Wd, H), interpolation=cv2.INTER_CUBIC
    ).ravel()
    for k, (axis, _val, sgn) in enumerate(planes):
        sel = which == k
        if not np.any(sel):
            continue
        nv = np.zeros(3, np.float32)
        nv[axis] = sgn
        nrm[sel] = nv
        Ps = P[sel]
        if k == 0:
            col[sel] = _floor_texture(Ps[:, 0], Ps[:, 1], rng)
        elif k == 1:
            col[sel] = _wall_texture(Ps[:, 1], Ps[:, 2], lay, noise_wall[sel])
        elif k in (2, 3):
            col[sel] = (np.array([165, 190, 200], np.float32) / 255) * (1 + 0.04 * noise_wall[sel])[:, None]
        else:
            col[sel] = np.array([235, 238, 240], np.float32) / 255
    # furniture boxes (slab method)
    boxes = _boxes(rng, lay)
    if lay.chair:
        k = lay.person_scale
        seat_z = -0.085 * k
        chair_col = (40, 45, 55)
        boxes += [
            (
                np.array([-0.27 * k, -0.24 * k, seat_z - 0.05 * k]),
                np.array([0.22 * k, 0.24 * k, seat_z]),
                np.array([90, 60, 140], float) / 255,
            ),
            (np.array([-0.31 * k, -0.22 * k, seat_z]), np.array([-0.25 * k, 0.22 * k, 0.42 * k]),
             np.array([85, 58, 130]) / 255),
        ]
        for lx in (-0.29, 0.18):
            for ly in (-0.22, 0.2):
                boxes.append(
                    (
                        np.array([k * lx, k * ly, lay.floor]),
                        np.array([k * (lx + 0.03), k * (ly + 0.03), seat_z - 0.05 * k]),
                        np.array(chair_col, float) / 255,
                    )
                )
    Tw = np.eye(4)
    Tw[:3, :3] = W
    Tw[:3, 3] = origin
    t_img = t_best.reshape(H, Wd)
    d_img = d.reshape(H, Wd, 3)
    col_img = col.reshape(H, Wd, 3)
    nrm_img = nrm.reshape(H, Wd, 3)
    corner_sel = np.array([[i & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)], bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        for lo, hi, c in boxes:
            corners = np.where(corner_sel, hi, lo)
            pw = corners @ W.T + origin
            zc = camera.depth(pw)
            if np.all(zc <= 1e-3):
                continue
            if np.any(zc < 0.05):
                x0, y0, x1, y1 = 0, 0, Wd, H
            else:
                uv = camera.project(pw)
                x0 = int(np.clip(np.floor(uv[:, 0].min()) - 2, 0, Wd))
                x1 = int(np.clip(np.ceil(uv[:, 0].max()) + 3, 0, Wd))
                y0 = int(np.clip(np.floor(uv[:, 1].min()) - 2, 0, H))
                y1 = int(np.clip(np.ceil(uv[:, 1].max()) + 3, 0, H))
            if x1 <= x0 or y1 <= y0:
                continue
            dw = d_img[y0:y1, x0:x1]
            inv = 1.0 / dw
            t1 = (lo - o) * inv
            t2 = (hi - o) * inv
            tmin = np.minimum(t1, t2)
            tmax = np.maximum(t1, t2)
            tn = tmin.max(axis=2)
            tf = tmax.min(axis=2)
            tb = t_img[y0:y1, x0:x1]
            hit = (tn <= tf) & (tf > 0) & (tn > 0) & (tn < tb)
            if not np.any(hit):
                continue
            ax = np.argmax(tmin[hit], axis=1)
            nv = np.zeros((int(hit.sum()), 3), np.float32)
            nv[np.arange(len(ax)), ax] = -np.sign(dw[hit][np.arange(len(ax)), ax])
            tb[hit] = tn[hit]
            nrm_img[y0:y1, x0:x1][hit] = nv
            col_img[y0:y1, x0:x1][hit] = c.astype(np.float32)
    P = o + t_best[:, None] * d
    # shading: directional light (the renderer's, camera axes -> scene) + ambient + corner occlusion
    L_cam = np.asarray(rc.lighting.direction, float)
    L = W.T @ (camera.R.T @ (L_cam / np.linalg.norm(L_cam)))
    ndl = np.clip(nrm @ L.astype(np.float32), 0, None)
    ao = 1 - 0.25 * np.exp(-np.maximum(P[:, 2] - lay.floor, 0) / 0.25) * np.exp(
        -np.maximum(P[:, 0] - lay.wall, 0) / 0.25
    )
    dist_fall = 1 / (1 + 0.015 * np.nan_to_num(t_best, posinf=50.0) ** 2)
    shade = (0.55 + 0.45 * ndl) * ao * (0.85 + 0.15 * dist_fall)
    img = col * shade[:, None].astype(np.float32)
    img = img.reshape(H, Wd, 3)
    depth = (np.nan_to_num(t_best, posinf=1e6) * (dirs_w @ camera.R[2])).reshape(H, Wd).astype(np.float32)
    # static capsules: the person's legs and shoes
    if lay.legs:
        prims = []
        trousers = DEFAULT_MATERIALS["trousers"]
        shoes = DEFAULT_MATERIALS["shoes"]
        k = lay.person_scale
        for sy in (-1, 1):
            hip = k * np.array([0.0, sy * 0.095, -0.005])
            knee = k * np.array([0.43, sy * 0.115, 0.0])
            ankle = np.array([0.47 * k, sy * 0.12 * k, lay.floor + 0.09 * k])
            toe = np.array([0.66 * k, sy * 0.13 * k, lay.floor + 0.04 * k])
            prims.append(static_primitive("thigh", hip, knee, 0.085 * k, 0.06 * k, trousers, rng))
            prims.append(static_primitive("shin", knee, ankle, 0.055 * k, 0.042 * k, trousers, rng))
            prims.append(
                static_primitive("shoe", ankle + k * np.array([-0.03, 0, -0.03]), toe, 0.05 * k, 0.042 * k, shoes, rng,
                                 flatten=(0.7, 1.0))
            )
        layers = rc.render(prims, [Tw @ p.T_frame_prim for p in prims])
        front = layers.alpha > 0
        front &= layers.depth < depth
        a = np.where(front, layers.alpha, 0)[..., None]
        img = img * (1 - a) + np.where(front[..., None], layers.color, 0)
        depth = np.where(layers.mask & (layers.depth < depth), layers.depth, depth)
    out = np.clip(img * 255 + 0.5, 0, 255).astype(np.uint8)
    return cv2.GaussianBlur(out, (3, 3), 0.6), depth


def default_material(part: str) -> Material:
    """The default material of a body part (see :data:`humim.synth.render.DEFAULT_MATERIALS`)."""
    return DEFAULT_MATERIALS.get(part, DEFAULT_MATERIALS["other"])
