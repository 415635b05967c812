"""Limb projection: capsules -> image outlines -> a label image with occlusion.

A limb is a capsule (segment A–B, radius r, world metres; :meth:`Skeleton.limb_segments_batch`).
Its image outline is approximated by a closed polygon of ``2 * n_arc`` points: a half circle of
radius r around B on the side away from A, and one around A on the side away from B, each circle
lying in the plane through the end point perpendicular to the viewing ray (the silhouette of a
sphere of radius r seen from the camera, to first order in r / distance). The points are projected
with :meth:`Camera.project`, so lens distortion bends the outline as it bends the limb.

Box limbs (``Limb.shape == "box"``, e.g. a torso, pelvis or hand given as a URDF box): the capsule
approximation of a box is wrong both ways (too narrow across its widest side, too wide across its
thinnest, e.g. a flat hand seen edge-on), so :meth:`LimbProjector.box_outlines` projects the
box's corner points instead and fills their convex hull (``cv2.convexHull``, padded to a fixed
vertex count by repeating the last vertex). With ``rounding`` r in (0, 1] each corner is cut:
the points are the permutations of (±h_x, ±λ h_y, ±λ h_z) with λ = 1 - r (1 - tan 22.5°),
whose hull is a box with bevelled edges (r = 1: an octagonal section, between the box and its
inscribed ellipsoid), for bodies that a box only bounds.

Occlusion: each configuration's limbs are painted far to near (by the depth of the capsule's
mid point) into a label image (0 = no limb, l + 1 = limb l), so nearer limbs own their pixels.
Painting uses ``cv2.fillConvexPoly`` with sub-pixel vertices (``shift`` fractional bits).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from ..camera import Camera
from ..exceptions import InvalidParameter, ShapeError


def box_points(rounding: float = 0.0) -> np.ndarray:
    """Unit corner points (K, 3) of a box with half sizes 1 (8 corners), or of a bevelled box
    (24 points: the permutations of (±1, ±λ, ±λ), λ = 1 - rounding (1 - tan 22.5°))."""
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
    if rounding <= 0:
        return corners
    lam = 1.0 - rounding * (1.0 - math.tan(math.pi / 8))
    pts = []
    for k in range(3):
        c = corners * lam
        c[:, k] = corners[:, k]
        pts.append(c)
    return np.concatenate(pts)


def pad_polygons(uv: np.ndarray, n_points: int) -> np.ndarray:
    """Polygons (..., P, 2) padded to (..., n_points, 2) by repeating their last vertex."""
    P = uv.shape[-2]
    if n_points < P:
        raise InvalidParameter(f"cannot pad {P}-vertex polygons to {n_points}")
    if n_points == P:
        return uv
    tail = np.repeat(uv[..., -1:, :], n_points - P, axis=-2)
    return np.concatenate([uv, tail], axis=-2)


class LimbProjector:
    """Projects and rasterises capsule limbs for one (working-resolution) camera.

    Args:
        camera: the camera at the working resolution (e.g. ``camera.scaled(0.25)``).
        n_arc: points per half circle (>= 2); the polygon has ``2 * n_arc`` vertices.
        near: a limb with an outline point closer than this depth [m] counts as invisible.
        shift: fractional bits of the polygon vertices passed to OpenCV.
        inset: the outline is drawn this many pixels inside the true one (radius reduced by
            ``inset * depth / f``), because ``cv2.fillConvexPoly`` also fills the pixels the
            boundary touches; 0.5 px makes painted pixel counts match the polygon area.
    """

    def __init__(self, camera: Camera, *, n_arc: int = 5, near: float = 0.05, shift: int = 4,
                 inset: float = 0.5) -> None:
        if n_arc < 2:
            raise InvalidParameter(f"n_arc must be >= 2, got {n_arc}")
        if not 0 <= shift <= 8:
            raise InvalidParameter(f"shift must be in 0..8, got {shift}")
        self.camera = camera
        self.n_arc = int(n_arc)
        self.near = float(near)
        self.shift = int(shift)
        self.inset = float(inset)
        self._f = 0.5 * float(camera.K[0, 0] + camera.K[1, 1])
        phi = np.linspace(-0.5 * math.pi, 0.5 * math.pi, self.n_arc)
        # B half circle: phi in [-90, 90] deg around +w; A half circle: phi + 180 deg (around -w)
        self._cos = np.concatenate([np.cos(phi), np.cos(phi + math.pi)])
        self._sin = np.concatenate([np.sin(phi), np.sin(phi + math.pi)])
        self._at_b = np.arange(2 * self.n_arc) < self.n_arc
        # clamp vertex coordinates far outside the image (keeps int32 fixed point safe)
        self._lim = 4.0 * max(camera.width, camera.height)

    @property
    def n_points(self) -> int:
        """Vertices per limb polygon."""
        return 2 * self.n_arc

    def outline_points(self, A: np.ndarray, B: np.ndarray, radii: np.ndarray, *, inset: float = 0.0
                       ) -> np.ndarray:
        """World outline points (N, L, P, 3) of capsules A, B (N, L, 3) with radii (L,) [m], the
        radius at each end reduced by ``inset`` pixels (at that end's depth), not below 0."""
        A = np.asarray(A, dtype=float)
        B = np.asarray(B, dtype=float)
        if A.shape != B.shape or A.ndim != 3 or A.shape[-1] != 3:
            raise ShapeError(f"A and B must have the same shape (N, L, 3), got {A.shape} and {B.shape}")
        r = np.broadcast_to(np.asarray(radii, dtype=float), A.shape[:2])
        C = self.camera.center
        d = B - A
        E = np.stack([B, A], axis=2)  # (N, L, 2, 3): end point of each half circle
        v = E - C
        v /= np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)
        w = d[:, :, None, :] - np.sum(d[:, :, None, :] * v, axis=-1, keepdims=True) * v
        wn = np.linalg.norm(w, axis=-1, keepdims=True)
        # axis along the viewing ray, or a sphere: any direction perpendicular to the ray
        x_cam = self.camera.R[0]
        alt = x_cam - np.sum(x_cam * v, axis=-1, keepdims=True) * v
        alt /= np.maximum(np.linalg.norm(alt, axis=-1, keepdims=True), 1e-12)
        small = wn < 1e-9
        w = np.where(small, alt, w / np.maximum(wn, 1e-12))
        u = np.cross(v, w)
        # half circle at B uses the B frame (index 0), at A the A frame (index 1)
        sel = np.where(self._at_b, 0, 1)
        Ep, wp, up = E[:, :, sel], w[:, :, sel], u[:, :, sel]  # (N, L, P, 3)
        rr = np.broadcast_to(r[:, :, None], E.shape[:3])
        if inset > 0:
            rr = np.maximum(rr - inset * np.maximum(self.camera.depth(E), 0.0) / self._f, 0.0)
        rr = rr[:, :, sel, None]
        return Ep + rr * (self._cos[None, None, :, None] * wp + self._sin[None, None, :, None] * up)

    def project(self, A: np.ndarray, B: np.ndarray, radii: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Image outlines of capsules.

        Returns:
            uv: (N, L, P, 2) polygon vertices [px, working resolution], ordered around the outline.
            depth: (N, L) depth of each capsule's mid point [m] (painting order).
            valid: (N, L) True when every outline point is in front of the camera (depth > near).
        """
        pts = self.outline_points(A, B, radii, inset=self.inset)
        uv, z = self.camera.project_with_depth(pts)
        valid = np.all(z > self.near, axis=-1)
        mid = 0.5 * (np.asarray(A, dtype=float) + np.asarray(B, dtype=float))
        return uv, self.camera.depth(mid), valid

    def box_outlines(self, centre: np.ndarray, axes: np.ndarray, half: np.ndarray, *,
                     rounding: float = 0.0, n_points: int | None = None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Image outlines of boxes: the convex hull of their projected (bevelled) corner points.

        Args:
            centre: (N, L, 3) world box centres [m]; axes: (N, L, 3, 3) world directions of the
                box edges (columns); half: (L, 3) half edge lengths [m].
            rounding: corner cut in [0, 1] (module docstring); 0 = the exact box.
            n_points: at least this many vertices per returned polygon (default: as many as the
                largest hull of the batch); hulls with fewer vertices repeat their last one.

        Returns uv (N, L, P, 2) ordered convex polygons [px], depth (N, L) of the centres [m],
        valid (N, L) (every corner point deeper than ``near``). The half sizes are reduced by
        ``inset`` pixels at the centre's depth, as for capsules.
        """
        C = np.asarray(centre, dtype=float)
        Ax = np.asarray(axes, dtype=float)
        h = np.asarray(half, dtype=float)
        if C.ndim != 3 or Ax.shape != C.shape + (3,) or h.shape != (C.shape[1], 3):
            raise ShapeError(f"box centre (N, L, 3), axes (N, L, 3, 3), half (L, 3) expected, got "
                             f"{C.shape}, {Ax.shape}, {h.shape}")
        if not 0.0 <= rounding <= 1.0:
            raise InvalidParameter(f"box rounding must be in [0, 1], got {rounding}")
        S = box_points(rounding)
        depth = self.camera.depth(C)
        hh = h[None] - (self.inset * np.maximum(depth, 0.0) / self._f)[..., None]
        hh = np.maximum(hh, 0.0)
        pts = C[:, :, None, :] + np.einsum("nlij,nlkj->nlki", Ax, S[None, None] * hh[:, :, None, :])
        uv, z = self.camera.project_with_depth(pts)
        valid = np.all(z > self.near, axis=-1)
        uv = np.clip(uv, -self._lim, self._lim)
        hull = cv2.convexHull
        hulls = [hull(v, clockwise=False)[:, 0] for v in uv.reshape(-1, len(S), 2).astype(np.float32)]
        P = max(max((len(v) for v in hulls), default=1), 0 if n_points is None else int(n_points))
        res = np.empty((len(hulls), P, 2))
        for i, v in enumerate(hulls):
            m = len(v)
            res[i, :m] = v
            res[i, m:] = v[-1]
        out = res.reshape(uv.shape[:2] + (P, 2))
        return out, depth, valid

    def polygon_area(self, uv: np.ndarray) -> np.ndarray:
        """(N, L) area [px²] of polygons (N, L, P, 2) (shoelace formula, absolute value).

        Of the inset outlines of :meth:`project`: about the number of pixels painted.
        """
        x, y = uv[..., 0], uv[..., 1]
        return 0.5 * np.abs(np.sum(x * np.roll(y, -1, axis=-1) - np.roll(x, -1, axis=-1) * y, axis=-1))

    def axis_angle(self, uv: np.ndarray) -> np.ndarray:
        """(N, L) image angle [rad] of each limb's projected axis (from its A end to its B end), for
        the capsule outlines of :meth:`project` (the likelihood projects A and B instead)."""
        # the mean of each half circle lies on the axis beyond its end point
        d = uv[..., :self.n_arc, :].mean(axis=-2) - uv[..., self.n_arc:, :].mean(axis=-2)
        return np.arctan2(d[..., 1], d[..., 0])

    def expected_pixels(self, uv: np.ndarray) -> np.ndarray:
        """(N, L) pixels a painted (inset) outline covers when unoccluded: the area of the outline
        grown back by ``inset`` (Steiner: A + perimeter * inset + pi * inset²)."""
        per = np.sum(np.linalg.norm(uv - np.roll(uv, -1, axis=-2), axis=-1), axis=-1)
        return self.polygon_area(uv) + per * self.inset + math.pi * self.inset ** 2

    def outside_fraction(self, uv: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """(N, L) fraction of each outline's vertices outside the image (1 for invalid limbs)."""
        inside = self.camera.in_image(uv)
        frac = 1.0 - inside.mean(axis=-1)
        return np.where(valid, frac, 1.0)

    def fixed_point(self, uv: np.ndarray) -> np.ndarray:
        """Vertices as int32 fixed point with ``shift`` fractional bits, clamped far outside the image."""
        lim = self._lim
        return np.round(np.clip(uv, -lim, lim) * (1 << self.shift)).astype(np.int32)

    def paint(self, uv: np.ndarray, depth: np.ndarray, valid: np.ndarray,
              out: np.ndarray | None = None, *, origin: tuple[int, int] = (0, 0),
              size: tuple[int, int] | None = None) -> np.ndarray:
        """Label images (N, H, W) (uint8, or uint16 for > 254 limbs): 0 = background, l + 1 = limb l.

        Limbs are painted far to near; invalid limbs are not painted. ``out`` (N, H, W) is reused
        when given. ``origin`` (x0, y0) and ``size`` (W, H) select a window of the image (default:
        the whole image): pixel (x0, y0) of the image is pixel (0, 0) of the labels.
        """
        N, L = depth.shape
        w, h = (self.camera.width, self.camera.height) if size is None else (int(size[0]), int(size[1]))
        dtype = np.uint8 if L < 255 else np.uint16
        if out is None:
            out = np.zeros((N, h, w), dtype=dtype)
        else:
            if out.shape != (N, h, w) or out.dtype != dtype:
                raise ShapeError(f"out must be {(N, h, w)} {np.dtype(dtype)}, got {out.shape} {out.dtype}")
            out.fill(0)
        P = self.fixed_point(uv - np.asarray(origin, dtype=float)) if any(origin) else self.fixed_point(uv)
        order = np.argsort(-depth, axis=1, kind="stable")
        shift = self.shift
        fill = cv2.fillConvexPoly
        line = cv2.LINE_8
        for n in range(N):
            canvas = out[n]
            pn = P[n]
            vn = valid[n]
            for l in order[n].tolist():
                if vn[l]:
                    fill(canvas, pn[l], l + 1, line, shift)
        return out
