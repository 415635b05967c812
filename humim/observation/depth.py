"""A registered depth image as evidence: each limb's expected depth against the depth camera's reading.

A depth camera registered to a colour camera (same K, distortion, R, t: docs/clip-format.md) says how far
every pixel is along the camera's z. One view leaves a limb's distance open (a hand moved along its camera
ray keeps its image position); the depth image closes it. For a configuration q, each limb l (the capsule
A_l B_l of radius r_l of :attr:`Skeleton.limbs`) is sampled at ``samples`` points along its axis, each moved
by r_l toward the camera (the capsule's surface facing it); a sample s projects at pixel u_s with an expected
depth z_s, and the image there reads d_s. With e_s = d_s - z_s,

    -log p_D(D | q) = α_D Σ_l (1 / S) Σ_s ρ(e_s),     ρ(e) = log(1 + e² / (2 σ²))   for e >= -τ
                                                      ρ(e) = ρ(-τ)                    for e < -τ   (occluded)
                                                      ρ    = ρ_hole                   no reading, outside

* robust: ρ is a Cauchy loss, so a sample on the wrong side of a silhouette edge (the wall behind the arm,
  e_s of metres) costs a few nats, not its squared metres;
* occlusion: a reading nearer than the limb by more than τ is something in front of it (another limb, a
  table): the sample costs ρ(-τ), as much as being τ in front, neither rewarded nor free;
* holes (0 = no reading: projector shadows, depth edges, grazing surfaces, out of range) and samples
  outside the image cost ``hole_cost`` (a fraction of ρ(-τ)): the pose that puts a limb on valid readings
  at the right depth wins, and one that hides limbs in holes gains little.

Samples are looked up at full resolution (nearest pixel), so the cost is S·L lookups per configuration,
no per-pixel work per frame besides reading the image. :func:`points_from_depth` turns detected 2-D
keypoints into 3-D points with the same image (proposals for the tracker).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..camera import Camera
from ..exceptions import InvalidParameter, ShapeError
from ..skeleton import Skeleton


@dataclass(frozen=True)
class DepthParams:
    """Parameters of the depth term.

    Attributes:
        alpha: α_D, nats per limb at ρ = 1 [nats]; 0 disables the term.
        sigma: σ, the depth residual one nat-ish of ρ stands for [m] (sensor noise, quantisation and
            the body's surface against the model's capsules: a few cm).
        occlusion: τ, a reading this much nearer than the limb is an occluder [m].
        hole_cost: cost of a sample without a reading (or outside the image), as a fraction of ρ(-τ) [1].
        samples: S, samples per limb along its axis.
        min_depth: readings nearer than this are no readings [m].
    """

    alpha: float = 10.0
    sigma: float = 0.03
    occlusion: float = 0.1
    hole_cost: float = 0.3
    samples: int = 5
    min_depth: float = 0.1

    def __post_init__(self) -> None:
        for name in ("alpha", "hole_cost", "min_depth"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise InvalidParameter(f"DepthParams.{name} must be finite and >= 0, got {v!r}")
        for name in ("sigma", "occlusion"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InvalidParameter(f"DepthParams.{name} must be finite and > 0 [m], got {v!r}")
        if isinstance(self.samples, bool) or not isinstance(self.samples, int) or self.samples < 1:
            raise InvalidParameter(f"DepthParams.samples must be an int >= 1, got {self.samples!r}")


def check_depth(depth: np.ndarray, camera: Camera, what: str = "depth image") -> np.ndarray:
    """A depth image (H, W) [m, float; 0 or NaN = no reading] of ``camera``'s size, as float32 with 0 for holes."""
    d = np.asarray(depth)
    if d.ndim != 2 or d.shape != (camera.height, camera.width):
        raise ShapeError(f"{what} must be ({camera.height}, {camera.width}) metres for a {camera.width}x"
                         f"{camera.height} camera, got shape {d.shape}")
    d = d.astype(np.float32, copy=False)
    bad = ~np.isfinite(d) | (d < 0)
    if bad.any():
        d = np.where(bad, 0.0, d).astype(np.float32)
    return d


class DepthTerm:
    """-log p_D of configurations against one depth camera (module docstring).

    Args:
        skeleton: the tracked skeleton (its ``limbs`` are sampled).
        camera: the depth camera (registered: the colour camera's K, distortion, R, t), full resolution.
        params: :class:`DepthParams`.
    """

    def __init__(self, skeleton: Skeleton, camera: Camera, params: DepthParams | None = None) -> None:
        self.params = params = params if params is not None else DepthParams()
        self.skeleton = skeleton
        self.camera = camera
        limbs = skeleton.limbs
        if not limbs:
            raise InvalidParameter(f"skeleton {skeleton!r} has no limbs for the depth term")
        fids = np.array([skeleton.frame_id(lb.frame) for lb in limbs], dtype=int)
        uniq, inv = np.unique(fids, return_inverse=True)
        self._fids = [int(u) for u in uniq]
        self._inv = inv
        t = (np.arange(params.samples) + 0.5) / params.samples
        S = np.array([lb.start for lb in limbs], dtype=float).reshape(-1, 3)
        E = np.array([lb.end for lb in limbs], dtype=float).reshape(-1, 3)
        # (L, S, 3) sample points along each limb's axis, in its frame
        self._local = S[:, None] + t[None, :, None] * (E - S)[:, None]
        self._radius = np.array([lb.radius for lb in limbs], dtype=float)
        # box limbs (torso, pelvis, hands of the default model): the surface facing the camera is the box's, not
        # its capsule's (a capsule is too deep across a box's thin side): per sample, the box-frame position
        box = [i for i, lb in enumerate(limbs) if lb.shape == "box" and len(lb.size) == 3 and min(lb.size) > 0]
        self._box = np.array(box, dtype=int)
        if box:
            Rs = np.array([limbs[i].T_frame_shape[:3, :3] for i in box])  # frame <- box
            cs = np.array([limbs[i].T_frame_shape[:3, 3] for i in box])
            self._box_R = Rs
            self._box_local = np.einsum("bji,bsj->bsi", Rs, self._local[box] - cs[:, None])  # samples in box axes
            self._box_half = 0.5 * np.array([limbs[i].size for i in box], dtype=float)
        s, tau = params.sigma, params.occlusion
        self._rho_occ = float(np.log1p(tau * tau / (2 * s * s)))
        self.n_limbs = len(limbs)

    def samples(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (N, L, S, 2) [px] and expected depths (N, L, S) [m] of the limbs' camera-facing surface
        samples for configurations Q (N, nq)."""
        R, t = self.skeleton.frame_placements_batch(Q, self._fids)
        R, t = R[:, self._inv], t[:, self._inv]
        P = np.einsum("nlij,lsj->nlsi", R, self._local) + t[:, :, None]  # (N, L, S, 3) world
        cam = self.camera
        Pc = cam.to_camera(P)
        n = np.linalg.norm(Pc, axis=-1, keepdims=True)
        u = Pc / np.maximum(n, 1e-9)  # camera centre -> sample (camera axes)
        off = np.broadcast_to(self._radius[None, :, None], Pc.shape[:-1]).copy()
        if len(self._box):
            b = self._box
            # the ray toward the camera, -u, in each box's axes: world <- camera is R^T, frame <- world R_l^T
            u_world = -u[:, b] @ cam.R  # (N, B, S, 3)
            u_box = np.einsum("nbji,nbsj->nbsi", R[:, b], u_world)
            u_box = np.einsum("bji,nbsj->nbsi", self._box_R, u_box)
            p = self._box_local[None]
            h = self._box_half[None, :, None]
            with np.errstate(divide="ignore", invalid="ignore"):
                exit_ = np.where(np.abs(u_box) > 1e-9, (h - np.sign(u_box) * p) / np.abs(u_box), np.inf)
            off[:, b] = np.clip(exit_.min(axis=-1), 0.0, None)
        Pc = Pc - off[..., None] * u  # the limb's surface toward the camera centre
        return cam.project_camera(Pc), Pc[..., 2]

    def cost(self, depth: np.ndarray, Q: np.ndarray) -> np.ndarray:
        """-log p_D [nats] (N,) of configurations Q (N, nq) against a depth image (H, W) [m, 0 = no reading]
        (:func:`check_depth`'d: the pipeline reads it once per frame)."""
        p = self.params
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        if p.alpha == 0:
            return np.zeros(len(Q))
        uv, z = self.samples(Q)
        cam = self.camera
        iu = np.rint(uv[..., 0]).astype(np.int64)
        iv = np.rint(uv[..., 1]).astype(np.int64)
        inside = (iu >= 0) & (iu < cam.width) & (iv >= 0) & (iv < cam.height) & (z > p.min_depth)
        d = np.zeros(z.shape, dtype=np.float32)
        d[inside] = depth[iv[inside], iu[inside]]
        valid = inside & (d > p.min_depth)
        e = d - z
        rho = np.log1p(e * e / (2 * p.sigma * p.sigma))
        rho = np.where(e < -p.occlusion, self._rho_occ, rho)
        rho = np.where(valid, rho, p.hole_cost * self._rho_occ)
        return p.alpha * rho.mean(axis=-1).sum(axis=-1)


def keypoint_depth_offsets(skeleton: Skeleton, frame_ids: Sequence[int]) -> np.ndarray:
    """Per keypoint frame, how far inside the body it sits [m]: the largest r_l - dist(keypoint, A_l B_l) of
    the limbs that contain it at rest (0 for a keypoint on no limb). A depth reading at a keypoint's pixel is
    the body's surface; the keypoint is about this much farther."""
    q = skeleton.rest()
    A, B, r = skeleton.limb_segments(q)
    P = skeleton.frame_positions(q, list(frame_ids))
    out = np.zeros(len(P))
    for i, x in enumerate(P):
        ab = B - A
        t = np.clip(np.einsum("lk,lk->l", x - A, ab) / np.maximum(np.einsum("lk,lk->l", ab, ab), 1e-12), 0, 1)
        dist = np.linalg.norm(A + t[:, None] * ab - x, axis=1)
        inside = r - dist
        out[i] = max(0.0, float(inside.max())) if len(inside) else 0.0
    return out


def points_from_depth(camera: Camera, uv: np.ndarray, weight: np.ndarray, depth: np.ndarray,
                      offsets: np.ndarray, *, window: int = 2, percentile: float = 25.0,
                      min_depth: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """3-D points of detected keypoints from a registered depth image.

    For each keypoint with ``weight`` > 0 at pixel ``uv`` (M, 2), the readings of the (2 ``window`` + 1)²
    pixels around it (holes left out) give its surface depth (their ``percentile``: the nearer readings,
    so a keypoint at a silhouette edge reads the body rather than the wall behind it), pushed ``offsets``
    (M,) [m] farther (the keypoint inside the limb), then the keypoint's camera ray at that depth.

    Returns (points (M, 3) [m, world], NaN where unknown; weights (M,), 0 where unknown).
    """
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    w = np.asarray(weight, dtype=float).reshape(-1)
    M = len(uv)
    out = np.full((M, 3), np.nan)
    ow = np.zeros(M)
    H, W = depth.shape
    for m in range(M):
        if not (w[m] > 0 and np.all(np.isfinite(uv[m]))):
            continue
        u, v = (int(round(float(c))) for c in uv[m])
        if not (0 <= u < W and 0 <= v < H):
            continue
        patch = depth[max(0, v - window):v + window + 1, max(0, u - window):u + window + 1]
        vals = patch[patch > min_depth]
        if vals.size < max(1, patch.size // 4):
            continue
        z = float(np.percentile(vals, percentile)) + float(offsets[m])
        xy = camera.undistort_pixels(uv[m][None])[0]
        p_cam = np.array([xy[0] * z, xy[1] * z, z])
        out[m] = camera.R.T @ (p_cam - camera.t)
        ow[m] = w[m]
    return out, ow
