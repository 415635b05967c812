"""Per-pixel appearance codes: hue–saturation colour cells and gradient-orientation texture cells.

Both features map a pixel to a point in a unit disc and quantise the disc with a *polar grid*:
one centre cell plus ``n_sectors`` angular sectors in each of the outer rings. Each cell has a
centre point in the disc (``PolarGrid.centres``), which is the ground position used by the
earth mover's distance (:mod:`humim.observation.emd`).

Colour (illumination-robust): HSV hue ``h`` and saturation ``s`` (both invariant to scaling
the brightness of a pixel) give the point ``s (cos h, sin h)``; grey, white and black pixels
fall in the centre cell whatever their (meaningless) hue, so no hue noise at low saturation.
Dark pixels (V < ``dark_value``) are pulled toward the centre because their chromaticity is
dominated by sensor noise.

Texture: the gradient of ``log(gray + log_offset)`` (invariant to a multiplicative
illumination change), magnitude ``m`` compressed to ``rho = m / (m + m0)`` in [0, 1), and the
*double* orientation angle (unsigned edge orientation, so a dark-to-light and a light-to-dark
edge of the same direction agree): point ``rho (cos 2θ, sin 2θ)``. Flat pixels fall in the
centre cell. The likelihood turns each limb's texture histogram by twice the limb's image-axis
angle (:func:`rotate_sectors`), so orientations are measured relative to the limb and the
model learned in one pose applies in another.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from ..exceptions import InvalidParameter, ShapeError


@dataclass(frozen=True)
class PolarGrid:
    """A polar quantisation of the unit disc.

    Attributes:
        n_sectors: angular sectors per outer ring (sector 0 starts at angle 0).
        ring_edges: increasing radii ``0 < r_1 < ... < r_R = 1`` of the ring boundaries; the
            first ring ``[0, r_1)`` is the single centre cell.
    """

    n_sectors: int
    ring_edges: tuple[float, ...]

    def __post_init__(self) -> None:
        e = np.asarray(self.ring_edges, dtype=float)
        if self.n_sectors < 1 or e.size < 1 or np.any(np.diff(e) <= 0) or e[0] <= 0 or abs(e[-1] - 1) > 1e-12:
            raise InvalidParameter(f"PolarGrid needs n_sectors >= 1 and increasing ring_edges ending at 1, "
                                   f"got n_sectors={self.n_sectors}, ring_edges={self.ring_edges}")

    @property
    def ring_radii(self) -> np.ndarray:
        """(R,) centre radius of each outer ring."""
        e = np.asarray(self.ring_edges, dtype=float)
        return 0.5 * (e[:-1] + e[1:])

    @property
    def n_cells(self) -> int:
        """Number of cells: 1 centre + n_sectors x (number of rings - 1)."""
        return 1 + self.n_sectors * (len(self.ring_edges) - 1)

    @cached_property
    def centres(self) -> np.ndarray:
        """(n_cells, 2) cell centre points in the disc (centre cell at the origin)."""
        e = np.concatenate([[0.0], np.asarray(self.ring_edges, dtype=float)])
        pts = [np.zeros(2)]
        for k in range(1, len(self.ring_edges)):
            r = 0.5 * (e[k] + e[k + 1])
            for s in range(self.n_sectors):
                a = 2 * math.pi * (s + 0.5) / self.n_sectors
                pts.append(np.array([r * math.cos(a), r * math.sin(a)]))
        return np.array(pts)

    def cells(self, radius: np.ndarray, angle: np.ndarray) -> np.ndarray:
        """Cell index (int32, same shape) of points given in polar form (radius in [0, 1], angle [rad])."""
        edges = np.asarray(self.ring_edges, dtype=float)[:-1]
        ring = np.searchsorted(edges, np.clip(radius, 0.0, 1.0), side="right")  # 0 = centre
        sector = np.floor(np.mod(angle, 2 * math.pi) * (self.n_sectors / (2 * math.pi))).astype(np.int32)
        sector = np.minimum(sector, self.n_sectors - 1)
        return np.where(ring == 0, 0, 1 + (ring - 1) * self.n_sectors + sector).astype(np.int32)


#: Default colour grid: 12 hue sectors x 3 saturation rings + grey centre = 37 cells.
COLOUR_GRID = PolarGrid(12, (0.15, 0.4, 0.7, 1.0))
#: Default texture grid: 12 orientation sectors (of the double angle) x 2 magnitude rings + flat = 25 cells.
TEXTURE_GRID = PolarGrid(12, (0.3, 0.6, 1.0))


def rotate_sectors(hist: np.ndarray, grid: PolarGrid, turn: np.ndarray) -> np.ndarray:
    """Histograms (..., n_cells) of points turned by ``-turn`` [rad] about the disc centre.

    Mass moves between the sectors of each ring: by ``turn / sector_width`` sectors, split
    linearly between the two nearest sectors when not a whole number (a smooth function of
    ``turn``). Used to express texture orientations relative to a limb's image axis.
    """
    S = grid.n_sectors
    R = len(grid.ring_edges) - 1
    h = np.asarray(hist, dtype=float)
    if h.shape[-1] != grid.n_cells:
        raise ShapeError(f"histograms must have {grid.n_cells} cells, got {h.shape[-1]}")
    if R == 0:
        return h.copy()
    t = np.asarray(turn, dtype=float) * (S / (2 * math.pi))
    t0 = np.floor(t)
    a = (t - t0)[..., None, None]
    rings = h[..., 1:].reshape(*h.shape[:-1], R, S)
    idx0 = (np.arange(S) + t0[..., None].astype(np.int64)) % S  # (..., S): new sector s <- old s + t0
    idx0 = np.broadcast_to(idx0[..., None, :], rings.shape)
    g0 = np.take_along_axis(rings, idx0, axis=-1)
    g1 = np.take_along_axis(rings, (idx0 + 1) % S, axis=-1)
    out = np.empty_like(h)
    out[..., 0] = h[..., 0]
    out[..., 1:] = ((1 - a) * g0 + a * g1).reshape(*h.shape[:-1], R * S)
    return out


def _check_bgr(image: np.ndarray) -> np.ndarray:
    a = np.asarray(image)
    if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
        raise ShapeError(f"image must be an (H, W, 3) uint8 BGR array, got shape {a.shape} dtype {a.dtype}")
    return a


def colour_points(image: np.ndarray, *, dark_value: float = 40.0) -> tuple[np.ndarray, np.ndarray]:
    """(radius, angle) of each pixel in the hue–saturation disc; radius = saturation in [0, 1].

    Args:
        image: (H, W, 3) uint8 BGR.
        dark_value: V (0-255) below which saturation is scaled down by V / dark_value.
    """
    hsv = cv2.cvtColor(_check_bgr(image), cv2.COLOR_BGR2HSV_FULL)  # H in 0..255 for 0..360 deg
    hue = hsv[..., 0].astype(np.float32) * np.float32(2 * math.pi / 256)
    sat = hsv[..., 1].astype(np.float32) / 255.0
    if dark_value > 0:
        sat *= np.minimum(hsv[..., 2].astype(np.float32) / np.float32(dark_value), 1.0)
    return sat, hue


def texture_points(image: np.ndarray, *, magnitude_scale: float = 0.08,
                   log_offset: float = 16.0) -> tuple[np.ndarray, np.ndarray]:
    """(radius, double angle) of each pixel's log-intensity gradient.

    Args:
        image: (H, W, 3) uint8 BGR.
        magnitude_scale: m0 [log-intensity / px]: gradient magnitude that maps to radius 0.5.
        log_offset: added to the 0-255 gray value before the log (limits dark noise).
    """
    gray = cv2.cvtColor(_check_bgr(image), cv2.COLOR_BGR2GRAY).astype(np.float32)
    lg = np.log(gray + np.float32(log_offset))
    gx = cv2.Sobel(lg, cv2.CV_32F, 1, 0, ksize=3, scale=0.125, borderType=cv2.BORDER_REPLICATE)
    gy = cv2.Sobel(lg, cv2.CV_32F, 0, 1, ksize=3, scale=0.125, borderType=cv2.BORDER_REPLICATE)
    m = np.sqrt(gx * gx + gy * gy)
    rho = m / (m + np.float32(magnitude_scale))
    angle2 = np.arctan2(2 * gx * gy, gx * gx - gy * gy)  # = 2 * atan2(gy, gx) mod 2 pi
    return rho, angle2


def colour_codes(image: np.ndarray, grid: PolarGrid = COLOUR_GRID, *, dark_value: float = 40.0) -> np.ndarray:
    """(H, W) int32 colour cell index of each pixel."""
    r, a = colour_points(image, dark_value=dark_value)
    return grid.cells(r, a)


def texture_codes(image: np.ndarray, grid: PolarGrid = TEXTURE_GRID, *, magnitude_scale: float = 0.08,
                  log_offset: float = 16.0) -> np.ndarray:
    """(H, W) int32 texture cell index of each pixel."""
    r, a = texture_points(image, magnitude_scale=magnitude_scale, log_offset=log_offset)
    return grid.cells(r, a)
