"""Depth images of a consumer depth camera (Kinect-like structured light), registered to the colour camera.

From the exact depth of every pixel centre (the ray-cast z-buffer: camera z [m], inf where nothing
is seen), :class:`DepthSimulator` makes what such a sensor reports, in 16-bit millimetres (0 = no reading):

* **Noise** growing with depth squared: a Gaussian of standard deviation ``sigma_1m * z**2``
  (1.5 mm at 1 m, 6 mm at 2 m; Khoshelham & Elberink, "Accuracy and resolution of Kinect depth data
  for indoor mapping applications", Sensors 12:1437, 2012: random error 1.5 mm at 1 m to 4 cm at 5 m).
* **Quantisation** in disparity: depth is measured as a disparity in 1/8 px steps, so the depth step is
  ``quant_k * z**2`` (2.9 mm at 1 m, 11.5 mm at 2 m, 7 cm at 5 m as measured by Khoshelham & Elberink;
  ``quant_k = subpixel / (focal * baseline) = (1/8) / (580 px * 0.075 m)``), then rounded to whole mm.
* **Holes**: (a) projector shadows, where the projector (``baseline`` to the right of the camera) cannot
  light a surface because a nearer one is in the way: a band left of every near object, ``f b (1/z_near -
  1/z_far)`` px wide; (b) depth discontinuities: pixels next to a jump larger than ``edge_jump`` (or
  ``edge_rel`` of the depth); (c) grazing surfaces, seen more than ``grazing_deg`` from their normal
  (the silhouette rim of round limbs); (d) out of range (``min_range`` .. ``max_range``); (e) a small
  fraction of random dropouts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..camera import Camera
from ..exceptions import InvalidParameter

#: Largest depth a 16-bit millimetre PNG holds [m].
MAX_MM = 65535


@dataclass(frozen=True)
class DepthSensor:
    """A depth sensor's error model (defaults: a Kinect v1-like structured-light camera; module docstring).

    Attributes:
        sigma_1m: noise standard deviation at 1 m [m]; sigma(z) = sigma_1m z^2 (z in m).
        quant_k: disparity quantisation: depth step quant_k z^2 [m] (0: whole millimetres only).
        baseline: projector to camera distance along the camera's +x [m] (0: no projector shadows).
        min_range, max_range: depths with a reading [m].
        edge_jump, edge_rel: a jump between 4-neighbours larger than max(edge_jump, edge_rel z) [m] leaves
            both pixels without a reading.
        grazing_deg: no reading where the surface normal is more than this from the viewing ray [deg].
        dropout: fraction of pixels randomly without a reading.
    """

    sigma_1m: float = 1.5e-3
    quant_k: float = 0.125 / (580.0 * 0.075)
    baseline: float = 0.075
    min_range: float = 0.5
    max_range: float = 4.5
    edge_jump: float = 0.03
    edge_rel: float = 0.02
    grazing_deg: float = 75.0
    dropout: float = 0.002

    def __post_init__(self) -> None:
        for name in ("sigma_1m", "quant_k", "baseline", "min_range", "edge_jump", "edge_rel", "dropout"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise InvalidParameter(f"DepthSensor.{name} must be a finite number >= 0, got {v!r}")
        if not self.max_range > self.min_range:
            raise InvalidParameter(f"DepthSensor: max_range {self.max_range} must exceed min_range {self.min_range}")
        if not 0 < self.grazing_deg <= 90:
            raise InvalidParameter(f"DepthSensor.grazing_deg must be in (0, 90], got {self.grazing_deg!r}")
        if self.dropout >= 1:
            raise InvalidParameter(f"DepthSensor.dropout must be < 1, got {self.dropout!r}")

    def sigma(self, z: np.ndarray | float) -> np.ndarray | float:
        """Noise standard deviation [m] at depth z [m]."""
        return self.sigma_1m * np.square(z)


class DepthSimulator:
    """Turns exact depth maps of ``camera`` into sensor readings (uint16 mm); see the module docstring."""

    def __init__(self, camera: Camera, sensor: DepthSensor | None = None,
                 normalised: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        self.camera = camera
        self.sensor = sensor or DepthSensor()
        if normalised is None:  # undistorted (x/z, y/z) of every pixel centre
            u, v = np.meshgrid(np.arange(camera.width, dtype=float), np.arange(camera.height, dtype=float))
            xy = camera.undistort_pixels(np.stack([u.ravel(), v.ravel()], axis=1)).reshape(camera.height,
                                                                                           camera.width, 2)
            normalised = (xy[..., 0], xy[..., 1])
        self.xn = np.asarray(normalised[0], np.float64)
        self.yn = np.asarray(normalised[1], np.float64)
        self.focal = float(camera.K[0, 0])
        self._u = np.arange(camera.width, dtype=np.float64)[None, :]

    def holes(self, z: np.ndarray) -> np.ndarray:
        """(H, W) bool: where the sensor gives no reading of the exact depth map ``z`` [m] (before noise)."""
        s = self.sensor
        valid = np.isfinite(z) & (z > 0)
        zz = np.where(valid, z, np.inf)
        holes = ~valid
        # (b) depth discontinuities between 4-neighbours
        thr_h = np.maximum(s.edge_jump, s.edge_rel * np.minimum(zz[:, 1:], zz[:, :-1]))
        thr_v = np.maximum(s.edge_jump, s.edge_rel * np.minimum(zz[1:], zz[:-1]))
        with np.errstate(invalid="ignore"):
            jh = ~(np.abs(zz[:, 1:] - zz[:, :-1]) <= thr_h)  # inf - inf and inf - finite count as jumps
            jv = ~(np.abs(zz[1:] - zz[:-1]) <= thr_v)
        edge = np.zeros_like(holes)
        edge[:, 1:] |= jh
        edge[:, :-1] |= jh
        edge[1:] |= jv
        edge[:-1] |= jv
        holes |= edge
        # (a) projector shadows: another surface nearer the projector on the same projector ray
        if s.baseline > 0:
            with np.errstate(divide="ignore"):
                up = self._u - self.focal * s.baseline / np.where(valid, zz, np.inf)
            right_min = np.minimum.accumulate(up[:, ::-1], axis=1)[:, ::-1]
            ahead = np.full_like(up, np.inf)
            ahead[:, :-1] = right_min[:, 1:]
            holes |= valid & (ahead < up - 0.5)
        # (c) grazing angles: normal from the back-projected points' tangents
        P = np.stack([self.xn * zz, self.yn * zz, zz], axis=-1)
        with np.errstate(invalid="ignore"):
            du = np.zeros_like(P)
            dv = np.zeros_like(P)
            du[:, 1:-1] = P[:, 2:] - P[:, :-2]
            dv[1:-1] = P[2:] - P[:-2]
            n = np.cross(du, dv)
            cos = np.abs(np.einsum("ijk,ijk->ij", n, P)) / (np.linalg.norm(n, axis=-1) * np.linalg.norm(P, axis=-1))
        graze = ~(cos >= math.cos(math.radians(s.grazing_deg)))
        graze[[0, -1], :] = False
        graze[:, [0, -1]] = False
        holes |= graze & valid
        # (d) range
        holes |= ~((zz >= s.min_range) & (zz <= s.max_range))
        return holes

    def __call__(self, z: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Sensor reading (H, W) uint16 [mm] of the exact depth map ``z`` (H, W) [m, camera z; inf: nothing]."""
        s = self.sensor
        z = np.asarray(z, np.float64)
        if z.shape != (self.camera.height, self.camera.width):
            raise InvalidParameter(f"depth map is {z.shape}, camera is {self.camera.height}x{self.camera.width}")
        holes = self.holes(z)
        zf = np.where(holes, 1.0, z)
        noisy = zf + rng.standard_normal(zf.shape) * s.sigma(zf)
        if s.quant_k > 0:
            disparity = np.rint(1.0 / (s.quant_k * np.maximum(noisy, 1e-3)))
            noisy = 1.0 / (s.quant_k * np.maximum(disparity, 1.0))
        if s.dropout > 0:
            holes |= rng.random(zf.shape) < s.dropout
        mm = np.rint(noisy * 1000.0)
        out = np.where(holes | ~(mm > 0) | (mm > MAX_MM), 0, mm)
        return out.astype(np.uint16)


def clean_depth(body_depth: np.ndarray, body_mask: np.ndarray, background_depth: np.ndarray | None) -> np.ndarray:
    """Exact depth [m] of each pixel: the body where its silhouette covers the pixel centre, else the room
    (inf where nothing is known, e.g. a photograph background)."""
    bg = np.full(body_mask.shape, np.inf, np.float32) if background_depth is None else background_depth
    return np.where(body_mask, body_depth, bg).astype(np.float32)
