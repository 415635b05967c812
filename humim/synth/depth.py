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
        self.xn = np.asarray(normalised[0], np.float32)
        self.yn = np.asarray(normalised[1], np.float32)
        self.focal = float(camera.K[0, 0])
        self._u = np.arange(camera.width, dtype=np.float32)[None, :]

    def holes(self, z: np.ndarray) -> np.ndarray:
        """(H, W) bool: where the sensor gives no reading of the exact depth map ``z`` [m] (before noise)."""
        s = self.sensor
        zz = np.asarray(z, np.float32)
        valid = np.isfinite(zz) & (zz > 0)
        zz = np.where(valid, zz, np.float32(np.inf))
        holes = ~valid
        # (b) depth discontinuities between 4-neighbours (inf - inf and inf - finite count as jumps)
        with np.errstate(invalid="ignore"):
            jh = ~(np.abs(zz[:, 1:] - zz[:, :-1]) <= np.maximum(s.edge_jump, s.edge_rel * np.minimum(zz[:, 1:],
                                                                                                     zz[:, :-1])))
            jv = ~(np.abs(zz[1:] - zz[:-1]) <= np.maximum(s.edge_jump, s.edge_rel * np.minimum(zz[1:], zz[:-1])))
        holes[:, 1:] |= jh
        holes[:, :-1] |= jh
        holes[1:] |= jv
        holes[:-1] |= jv
        # (a) projector shadows: another surface nearer the projector on the same projector ray
        if s.baseline > 0:
            up = self._u - np.float32(self.focal * s.baseline) / zz  # projector column (inf depth: no disparity)
            right_min = np.minimum.accumulate(up[:, ::-1], axis=1)[:, ::-1]
            holes[:, :-1] |= valid[:, :-1] & (right_min[:, 1:] < up[:, :-1] - 0.5)
        # (c) grazing angles: n = dP/du x dP/dv of the back-projected points P = z (x/z, y/z, 1), interior pixels
        with np.errstate(invalid="ignore", over="ignore"):
            px, py = self.xn * zz, self.yn * zz
            ax, ay, az = px[1:-1, 2:] - px[1:-1, :-2], py[1:-1, 2:] - py[1:-1, :-2], zz[1:-1, 2:] - zz[1:-1, :-2]
            bx, by, bz = px[2:, 1:-1] - px[:-2, 1:-1], py[2:, 1:-1] - py[:-2, 1:-1], zz[2:, 1:-1] - zz[:-2, 1:-1]
            nx, ny, nz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
            cx, cy, cz = px[1:-1, 1:-1], py[1:-1, 1:-1], zz[1:-1, 1:-1]
            dot = nx * cx + ny * cy + nz * cz
            c2 = np.float32(math.cos(math.radians(s.grazing_deg)) ** 2)
            graze = ~(dot * dot >= c2 * (nx * nx + ny * ny + nz * nz) * (cx * cx + cy * cy + cz * cz))
        holes[1:-1, 1:-1] |= graze & valid[1:-1, 1:-1]
        # (d) range
        holes |= ~((zz >= s.min_range) & (zz <= s.max_range))
        return holes

    def __call__(self, z: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Sensor reading (H, W) uint16 [mm] of the exact depth map ``z`` (H, W) [m, camera z; inf: nothing]."""
        s = self.sensor
        z = np.asarray(z, np.float32)
        if z.shape != (self.camera.height, self.camera.width):
            raise InvalidParameter(f"depth map is {z.shape}, camera is {self.camera.height}x{self.camera.width}")
        holes = self.holes(z)
        zf = np.where(holes, np.float32(1.0), z)
        noisy = zf + rng.standard_normal(zf.shape, dtype=np.float32) * np.float32(s.sigma_1m) * zf * zf
        if s.quant_k > 0:
            k = np.float32(s.quant_k)
            disparity = np.rint(1.0 / (k * np.maximum(noisy, np.float32(1e-3))))
            noisy = 1.0 / (k * np.maximum(disparity, np.float32(1.0)))
        if s.dropout > 0:
            holes |= rng.random(zf.shape, dtype=np.float32) < s.dropout
        mm = np.rint(noisy * np.float32(1000.0))
        mm[holes | ~(mm > 0) | (mm > MAX_MM)] = 0
        return mm.astype(np.uint16)


def clean_depth(body_depth: np.ndarray, body_mask: np.ndarray, background_depth: np.ndarray | None) -> np.ndarray:
    """Exact depth [m] of each pixel: the body where its silhouette covers the pixel centre, else the room
    (inf where nothing is known, e.g. a photograph background)."""
    bg = np.full(body_mask.shape, np.inf, np.float32) if background_depth is None else background_depth
    return np.where(body_mask, body_depth, bg).astype(np.float32)
