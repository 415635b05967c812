"""Per-pixel ray casting of a skeleton's limbs: shaded, textured, anti-aliased, z-buffered.

Every solid is an affine image of a *round cone* (a capsule whose radius changes linearly along
its axis, with spherical end caps): in the primitive's normalised frame ``p_n`` the solid is the
round cone from ``(0, 0, z0)`` (radius ``r0``) to ``(0, 0, z1)`` (radius ``r1``); the camera frame
point is ``p_c = R_cp @ (scale * p_n) + c_cp``. Round limbs have ``scale = 1`` (tapered capsules),
boxes become elliptic-section capsules (torso, pelvis, hands) and the head an ellipsoid
(``z0 == z1``). Rays are cast through the **distorted** pixel centres (the camera's own
``undistort_pixels``), so lens distortion is exact and no remapping is needed.

Hits use the analytic ray / round-cone intersection (Inigo Quilez, "intersectors"); edge coverage
(anti-aliasing) uses the ray's closest approach to the axis, in pixels. Composition keeps, per
pixel, the nearest opaque fragment and the nearest partially covering fragment in front of it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..camera import MIN_DEPTH, Camera
from ..exceptions import InvalidParameter
from ..skeleton import Skeleton, body_part

#: Depth value of empty z-buffer pixels.
FAR = np.float32(np.inf)


# ---------------------------------------------------------------------------------------------- materials
@dataclass(frozen=True)
class Material:
    """Surface appearance of a primitive.

    Attributes:
        color: base colour, BGR 0-255.
        pattern: ``"plain"``, ``"stripes"`` (rings around the axis), ``"long_stripes"`` (along the
            axis), ``"checks"``, ``"noise"`` (fabric-like only), ``"face"`` (skin with hair, eyes, mouth).
        color2: second colour of the pattern (BGR).
        period: pattern period [m].
        noise: amplitude of the fabric-like noise (fraction of the colour).
    """

    color: tuple[float, float, float]
    pattern: str = "plain"
    color2: tuple[float, float, float] = (255.0, 255.0, 255.0)
    period: float = 0.04
    noise: float = 0.08


SKIN = (120.0, 150.0, 205.0)
HAIR = (30.0, 38.0, 55.0)
#: Default clothing: a checked shirt on torso and upper arms (sleeves share it), a knit with
#: rings on the forearms, skin on head, neck and hands, denim trousers.
DEFAULT_MATERIALS: dict[str, Material] = {
    "shirt": Material((150.0, 95.0, 45.0), "checks", (210.0, 205.0, 200.0), 0.05, 0.07),
    "sleeve": Material((150.0, 95.0, 45.0), "checks", (210.0, 205.0, 200.0), 0.05, 0.07),
    "forearm": Material((95.0, 110.0, 120.0), "stripes", (165.0, 175.0, 185.0), 0.035, 0.10),
    "skin": Material(SKIN, "noise", SKIN, 0.05, 0.04),
    "hand": Material((112.0, 140.0, 198.0), "noise", SKIN, 0.05, 0.05),
    "head": Material(SKIN, "face", HAIR, 0.05, 0.03),
    "trousers": Material((95.0, 62.0, 42.0), "noise", (120.0, 85.0, 60.0), 0.02, 0.12),
    "shoes": Material((35.0, 35.0, 40.0), "plain", (60.0, 60.0, 60.0), 0.05, 0.05),
    "other": Material((90.0, 140.0, 90.0), "long_stripes", (160.0, 190.0, 160.0), 0.03, 0.08),
}


#: Parts that are clothes (widened and flared by a loose :class:`Outfit`); skin, head, hands and shoes are not.
GARMENTS = ("shirt", "sleeve", "forearm", "trousers")
#: Primitive styles: tapered capsules and elliptic boxes (humim's own), or ellipsoids (as another renderer draws).
STYLES = ("capsules", "ellipsoids")
FITS = ("tight", "loose")


@dataclass(frozen=True)
class Outfit:
    """How the body is dressed and drawn (the body itself is the skeleton's limbs).

    Attributes:
        fit: ``"tight"`` (clothes on the limbs' surfaces) or ``"loose"``: every garment part
            (:data:`GARMENTS`) is drawn wider than the limb by ``looseness`` (a fraction of its radius),
            flared toward its distal end and lower hem, sags by half its clearance along the world's down
            axis and swings about its proximal end (a few degrees, below 1 Hz), so it does not follow the
            limb exactly.
        looseness: extra radius of loose garments, fraction of the limb radius (ignored when tight).
        style: ``"capsules"`` (tapered capsules, elliptic-section boxes, an ellipsoid head) or
            ``"ellipsoids"`` (every limb an ellipsoid spanning its segment, as a simpler renderer draws people).
    """

    fit: str = "tight"
    looseness: float = 0.3
    style: str = "capsules"

    def __post_init__(self) -> None:
        if self.fit not in FITS:
            raise InvalidParameter(f"Outfit.fit must be one of {FITS}, got {self.fit!r}")
        if self.style not in STYLES:
            raise InvalidParameter(f"Outfit.style must be one of {STYLES}, got {self.style!r}")
        if not (isinstance(self.looseness, int | float) and 0.0 <= self.looseness <= 1.0):
            raise InvalidParameter(f"Outfit.looseness must be in [0, 1] (a fraction of the limb radius), "
                                   f"got {self.looseness!r}")

    @property
    def loose(self) -> float:
        """Extra garment radius as a fraction of the limb's (0 when tight)."""
        return float(self.looseness) if self.fit == "loose" else 0.0


def classify_part(name: str) -> str:
    """Material key of a limb from its (link) name: shirt, sleeve, forearm, skin, hand, head, trousers."""
    n = name.lower()
    rules = (
        (("head", "skull", "face"), "head"),
        (("hand", "palm", "finger", "thumb"), "hand"),
        (("neck",), "skin"),
        (("forearm", "lower_arm", "lowerarm", "radius", "ulna", "elbow", "wrist"), "forearm"),
        (("upper_arm", "upperarm", "humerus", "arm", "shoulder"), "sleeve"),
        (
            (
                "thorax",
                "torso",
                "chest",
                "spine",
                "trunk",
                "abdomen",
                "lumbar",
                "clavicle",
                "back",
                "waist",
                "body",
            ),
            "shirt",
        ),
        (("foot", "toe", "shoe", "ankle"), "shoes"),
        (("pelvis", "hip", "thigh", "leg", "shin", "shank", "knee", "femur", "tibia", "calf", "base"), "trousers"),
    )
    for keys, part in rules:
        if any(k in n for k in keys):
            return part
    return "other"


def _value_noise(rng: np.random.Generator, shape: tuple[int, int], cells: tuple[int, int]) -> np.ndarray:
    """Smooth noise in [-1, 1] of ``shape`` from a coarse random grid (cubic), wrapping in axis 1."""
    import cv2

    g = rng.uniform(-1, 1, size=(cells[0] + 1, cells[1])).astype(np.float32)
    g = np.concatenate([g, g[:, :1]], axis=1)
    return cv2.resize(g, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC).clip(-1, 1)


def make_texture(
    material: Material, length: float, girth: float, rng: np.random.Generator, *, sphere: bool = False
) -> np.ndarray:
    """Albedo map (Ns, Nphi, 3) float32 BGR in 0-1 over (axial s in [0, 1], azimuth phi in [0, 1)).

    ``length`` and ``girth`` [m] are the physical extents of the two texture axes, so pattern
    periods are in metres on the surface.
    """
    ns = int(np.clip(length / 0.004, 16, 256))
    nphi = int(np.clip(girth / 0.004, 32, 256))
    s = (np.arange(ns, dtype=np.float32) + 0.5) / ns
    phi = (np.arange(nphi, dtype=np.float32) + 0.5) / nphi
    S, P = np.meshgrid(s * length, phi * girth, indexing="ij")
    c1 = np.asarray(material.color, dtype=np.float32) / 255
    c2 = np.asarray(material.color2, dtype=np.float32) / 255
    w = np.zeros((ns, nphi), np.float32)  # weight of colour 2
    per = max(material.period, 1e-3)
    if material.pattern == "stripes":
        w = (np.sin(2 * np.pi * S / per) > 0.35).astype(np.float32)
    elif material.pattern == "long_stripes":
        k = max(1, round(girth / per))
        w = (np.sin(2 * np.pi * k * P / girth) > 0.35).astype(np.float32)
    elif material.pattern == "checks":
        k = max(1, round(girth / per))
        a = np.sin(2 * np.pi * S / per) > 0
        b = np.sin(2 * np.pi * k * P / girth) > 0
        w = 0.5 * (a.astype(np.float32) + b.astype(np.float32))
        # thin bright lines, like a tartan
        w = np.where(
            (np.abs(np.sin(2 * np.pi * S / per)) < 0.12) | (np.abs(np.sin(2 * np.pi * k * P / girth)) < 0.12),
            1.0,
            0.45 * w,
        )
    tex = c1[None, None] * (1 - w[..., None]) + c2[None, None] * w[..., None]
    if material.pattern == "face":
        tex = _face(s, phi, c1, c2)
    fine = _value_noise(rng, (ns, nphi), (max(2, ns // 3), max(4, nphi // 3)))
    coarse = _value_noise(rng, (ns, nphi), (3, 6))
    tex *= (1 + material.noise * (0.7 * fine + 0.3 * coarse))[..., None]
    return np.clip(tex, 0, 1).astype(np.float32)


def _face(s: np.ndarray, phi: np.ndarray, skin: np.ndarray, hair: np.ndarray) -> np.ndarray:
    """Head texture on an ellipsoid: s in [0, 1] from chin to crown, phi = 0 facing +x (forward)."""
    S, P = np.meshgrid(s, phi, indexing="ij")
    az = np.where(P > 0.5, P - 1, P) * 2 * np.pi  # azimuth in (-pi, pi], 0 = forward
    tex = np.broadcast_to(skin, S.shape + (3,)).copy()
    back = np.cos(az) < -0.05
    hair_mask = (S > 0.70 - 0.05 * np.cos(az)) | (back & (S > 0.30)) | ((np.abs(az) > 1.2) & (S > 0.52))
    tex[hair_mask] = hair
    dark = np.array([0.12, 0.10, 0.10], np.float32)
    for sgn in (-1, 1):
        eye = ((az - sgn * 0.36) / 0.11) ** 2 + ((S - 0.58) / 0.035) ** 2 < 1
        tex[eye] = dark
        brow = (np.abs(az - sgn * 0.36) < 0.16) & (np.abs(S - 0.655) < 0.012)
        tex[brow] = hair
    mouth = (np.abs(az) < 0.22) & (np.abs(S - 0.33) < 0.014)
    tex[mouth] = np.array([0.35, 0.35, 0.62], np.float32)
    nose = (np.abs(az) < 0.06) & (S > 0.42) & (S < 0.55)
    tex[nose] *= 0.9
    return tex


# ---------------------------------------------------------------------------------------------- primitives
@dataclass
class Primitive:
    """A solid attached to a skeleton frame (or to the world when ``frame_id`` is -1).

    ``T_frame_prim`` places the primitive frame in the skeleton frame; within it the solid is the
    round cone (0,0,z0)-(0,0,z1) with radii r0, r1 scaled by ``scale`` per axis (see module doc).
    """

    name: str
    frame_id: int
    T_frame_prim: np.ndarray
    scale: np.ndarray
    z0: float
    z1: float
    r0: float
    r1: float
    part: str
    texture: np.ndarray = field(repr=False)
    #: loose garments: offset along the world's down axis [m] and swing about the primitive's x axis
    #: through its origin: (amplitude [rad], frequency [Hz], phase [rad])
    sag: float = 0.0
    swing: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def is_sphere(self) -> bool:
        """True when the solid is an ellipsoid (no axis length)."""
        return abs(self.z1 - self.z0) < 1e-9


def _frame_from_axis(a: np.ndarray, b: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Rotation whose z axis is b - a and whose x axis is as close as possible to ``ref``."""
    z = b - a
    n = np.linalg.norm(z)
    z = z / n if n > 1e-12 else np.array([0.0, 0.0, 1.0])
    x = ref - z * (ref @ z)
    if np.linalg.norm(x) < 1e-6:
        x = np.array([1.0, 0, 0]) - z * z[0]
        if np.linalg.norm(x) < 1e-6:
            x = np.array([0.0, 1, 0]) - z * z[1]
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def primitives_from_skeleton(
    skeleton: Skeleton,
    rng: np.random.Generator,
    materials: Mapping[str, Material] | None = None,
    *,
    taper: float = 0.8,
    outfit: Outfit | None = None,
) -> list[Primitive]:
    """Solids for every limb of a skeleton (any URDF): tapered capsules, the head limb as an
    ellipsoid, boxes (torso, pelvis, hands) as elliptic-section capsules; or, with an
    ``outfit`` of style ``"ellipsoids"``, every limb an ellipsoid (see :class:`Outfit`, also for loose clothes).

    The head is the limb nearest to the ``head`` end-effector (or keypoint); ``taper`` is the
    distal / proximal radius ratio of round limbs. Outfits draw no random numbers (the swings' phases
    follow the limb index): a seed gives the same textures whatever the outfit.
    """
    outfit = outfit or Outfit()
    mats = dict(DEFAULT_MATERIALS)
    mats.update(materials or {})
    q0 = skeleton.rest()
    skeleton.forward(q0)
    head_frame = skeleton.end_effectors.get("head", skeleton.keypoints.get("head"))
    head_idx = -1
    hand_idx: set[int] = set()
    if skeleton.limbs:
        A, B, _ = skeleton.limb_segments(q0)

        def nearest(frame: str) -> int:
            p = skeleton.data.oMf[skeleton.frame_id(frame)].translation
            ab = B - A
            s = np.clip(np.einsum("ij,ij->i", p - A, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0, 1)
            d = np.linalg.norm(A + s[:, None] * ab - p, axis=1) - np.array([lb.radius for lb in skeleton.limbs])
            return int(np.argmin(d))

        if head_frame is not None:
            head_idx = nearest(head_frame)
        for role in ("left_hand", "right_hand"):
            fr = skeleton.end_effectors.get(role, skeleton.keypoints.get(role))
            if fr is not None:
                hand_idx.add(nearest(fr))
        skeleton.forward(q0)
    ellipsoids = outfit.style == "ellipsoids"
    prims = []
    for i, lb in enumerate(skeleton.limbs):
        fid = skeleton.frame_id(lb.frame)
        part = "head" if i == head_idx else ("hand" if i in hand_idx else classify_part(lb.name))
        if part == "head" and i != head_idx:
            part = "skin"  # e.g. the neck cylinder of a skull link
        loose = outfit.loose if part in GARMENTS else 0.0
        sag = 0.0
        swing = (0.0, 0.0, 0.0)
        T = np.eye(4)
        if i == head_idx:
            # ellipsoid around the capsule: long semi-axis along the capsule axis
            c = 0.5 * (lb.start + lb.end)
            R = (
                _frame_from_axis(lb.start, lb.end, lb.T_frame_shape[:3, 0])
                if lb.length > 1e-9
                else lb.T_frame_shape[:3, :3]
            )
            T[:3, :3], T[:3, 3] = R, c
            half = 0.5 * lb.length + lb.radius
            scale = np.array([1.08 * lb.radius, 0.9 * lb.radius, 0.95 * half])
            z0 = z1 = 0.0
            r0 = r1 = 1.0
            length, girth = 2 * half, 2 * math.pi * lb.radius
        elif lb.shape in ("box", "mesh") and len(lb.size) == 3:
            ext = np.asarray(lb.size, dtype=float)
            k = int(np.argmax(ext))
            others = [j for j in range(3) if j != k]
            Rs = lb.T_frame_shape[:3, :3]
            R = np.stack([Rs[:, others[0]], Rs[:, others[1]], Rs[:, k]], axis=1)
            if np.linalg.det(R) < 0:
                R[:, 0] *= -1
            T[:3, :3], T[:3, 3] = R, lb.T_frame_shape[:3, 3]
            a = 0.5 * ext[others[0]]
            b = 0.5 * ext[others[1]]
            if part == "hand":
                b = max(b, 0.6 * a * 0.5)  # a hand is a flat but not paper-thin solid
            if loose:  # the cloth stands off the body by a fraction of its smaller half-width
                wider = loose * min(a, b)
                a, b = a + wider, b + wider
                sag = 0.5 * wider
            if ellipsoids:  # an ellipsoid of about the box's silhouette area
                scale = 1.15 * np.array([a, b, 0.5 * ext[k]])
                z0 = z1 = 0.0
                r0 = r1 = 1.0
                length, girth = 2 * scale[2], math.pi * (scale[0] + scale[1])
            else:
                c = 0.45 * min(a, b) + 0.15 * max(a, b)  # rounding of the ends [m]
                half_axis = max(0.5 * ext[k] / c - 1.0, 0.0)
                scale = np.array([a, b, c])
                z0, z1 = -half_axis, half_axis
                r0 = r1 = 1.0
                if part == "shirt" and k == 2:  # torso: narrower at the waist, or a loose shirt's flared hem
                    r0 = 0.9 + loose
                length, girth = ext[k], math.pi * (a + b)
        else:
            # round limb: proximal end (nearer the frame origin) gets the full radius
            a, b = lb.start, lb.end
            if np.linalg.norm(b) < np.linalg.norm(a):
                a, b = b, a
            R = _frame_from_axis(a, b, lb.T_frame_shape[:3, 0])
            L = float(np.linalg.norm(b - a))
            r = lb.radius * (1.0 + loose)
            if loose:  # a sleeve or trouser leg: hangs below the limb, flares, swings (below 1 Hz)
                sag = 0.5 * (r - lb.radius)
                swing = (math.radians(12.0) * loose, 0.6 + 0.3 * ((0.618 * i) % 1.0), 2 * math.pi * ((0.382 * i) % 1.0))
            if ellipsoids:
                T[:3, :3], T[:3, 3] = R, 0.5 * (a + b)
                scale = np.array([r, r, 0.5 * L + 0.7 * r])
                z0 = z1 = 0.0
                r0 = r1 = 1.0
                length, girth = 2 * scale[2], 2 * math.pi * r
            else:
                T[:3, :3], T[:3, 3] = R, a
                # loose: a sleeve's or trouser leg's distal part flares, the proximal one hangs straight
                flare = 1.0 + 0.5 * loose if body_part(lb.name) in ("forearm", "shank") else 1.0
                r1f = (flare if loose else taper) if L > 0.5 * r else 1.0
                scale = np.array([r, r, r])
                z0, z1 = 0.0, L / r
                r0, r1 = 1.0, r1f
                if L < 1e-9:
                    z1, r1 = 0.0, 1.0
                length, girth = L + 2 * r, 2 * math.pi * r
        tex = make_texture(mats.get(part, mats["other"]), length, girth, rng, sphere=(z0 == z1))
        prims.append(
            Primitive(lb.name, fid, T, scale.astype(float), float(z0), float(z1), float(r0), float(r1), part, tex,
                      float(sag), swing)
        )
    return prims


def static_primitive(
    name: str,
    a: np.ndarray,
    b: np.ndarray,
    r0: float,
    r1: float,
    material: Material,
    rng: np.random.Generator,
    *,
    flatten: Sequence[float] = (1.0, 1.0),
    ref: np.ndarray = (0.0, 0.0, 1.0),
) -> Primitive:
    """A world-fixed tapered capsule a -> b (radii r0 at a, r1 at b) [m]; ``flatten`` scales its section."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    T = np.eye(4)
    T[:3, :3] = _frame_from_axis(a, b, np.asarray(ref, dtype=float))
    T[:3, 3] = a
    r = max(r0, r1)
    L = float(np.linalg.norm(b - a))
    scale = np.array([r * flatten[0], r * flatten[1], r])
    tex = make_texture(material, L + 2 * r, 2 * math.pi * r, rng)
    return Primitive(name, -1, T, scale, 0.0, L / r, r0 / r, r1 / r, "static", tex)


# ---------------------------------------------------------------------------------------------- lighting
@dataclass(frozen=True)
class Lighting:
    """Directional light plus ambient term.

    Attributes:
        direction: unit vector *towards* the light, in camera axes (x right, y down, z forward).
        ambient, diffuse: shading = ambient + diffuse * max(0, n . direction).
    """

    direction: tuple[float, float, float] = (-0.45, -0.65, -0.62)
    ambient: float = 0.42
    diffuse: float = 0.72


# ---------------------------------------------------------------------------------------------- renderer
class RayGrid:
    """Unit ray directions (camera frame, float32) through every (distorted) pixel centre."""

    def __init__(self, camera: Camera) -> None:
        self.camera = camera
        w, h = camera.width, camera.height
        u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
        xy = camera.undistort_pixels(np.stack([u.ravel(), v.ravel()], axis=1)).reshape(h, w, 2)
        d = np.concatenate([xy, np.ones((h, w, 1))], axis=2)
        d /= np.linalg.norm(d, axis=2, keepdims=True)
        self.dx = np.ascontiguousarray(d[..., 0], dtype=np.float32)
        self.dy = np.ascontiguousarray(d[..., 1], dtype=np.float32)
        self.dz = np.ascontiguousarray(d[..., 2], dtype=np.float32)
        #: undistorted normalised image coordinates (x/z, y/z) of every pixel centre
        self.xn = np.ascontiguousarray(xy[..., 0], dtype=np.float32)
        self.yn = np.ascontiguousarray(xy[..., 1], dtype=np.float32)
        #: focal length [px] used to convert a distance on the surface into pixels
        self.focal = float(0.5 * (camera.K[0, 0] + camera.K[1, 1]))
        # pixel footprint correction away from the image centre (distortion stretches pixels)
        self.world_dirs = d.reshape(-1, 3) @ camera.R  # (h*w, 3) world unit directions


@dataclass
class Layers:
    """The body layer of one frame.

    ``color_r`` (premultiplied by coverage, 0-1), ``alpha_r`` (coverage) and ``depth_r`` (camera
    depth [m] of the nearest fragment, inf where empty) cover only ``region`` = (y0, y1, x0, x1);
    the properties :attr:`color`, :attr:`alpha`, :attr:`depth` give full-size copies. ``mask``
    (pixel centre inside the silhouette) is full size.
    """

    shape: tuple[int, int]
    region: tuple[int, int, int, int] | None
    color_r: np.ndarray
    alpha_r: np.ndarray
    depth_r: np.ndarray
    mask: np.ndarray

    def _full(self, a: np.ndarray, fill: float, channels: int = 0) -> np.ndarray:
        shape = self.shape + ((channels,) if channels else ())
        out = np.full(shape, fill, np.float32)
        if self.region is not None:
            y0, y1, x0, x1 = self.region
            out[y0:y1, x0:x1] = a
        return out

    @property
    def color(self) -> np.ndarray:
        """(H, W, 3) float32 premultiplied BGR colour in 0-1."""
        return self._full(self.color_r, 0.0, 3)

    @property
    def alpha(self) -> np.ndarray:
        """(H, W) float32 coverage in [0, 1]."""
        return self._full(self.alpha_r, 0.0)

    @property
    def depth(self) -> np.ndarray:
        """(H, W) float32 depth of the nearest fragment [m] (inf: none)."""
        return self._full(self.depth_r, FAR)

    @staticmethod
    def empty(shape: tuple[int, int]) -> Layers:
        """No fragment at all."""
        z = np.zeros((0, 0), np.float32)
        return Layers(shape, None, np.zeros((0, 0, 3), np.float32), z, z, np.zeros(shape, bool))

    @staticmethod
    def average(layers: Sequence[Layers]) -> Layers:
        """Mean colour and coverage of several layers (motion blur); depth and mask of the middle one."""
        mid = layers[len(layers) // 2]
        regions = [lay.region for lay in layers if lay.region is not None]
        if not regions:
            return mid
        r = np.array(regions)
        y0, y1, x0, x1 = int(r[:, 0].min()), int(r[:, 1].max()), int(r[:, 2].min()), int(r[:, 3].max())
        color = np.zeros((y1 - y0, x1 - x0, 3), np.float32)
        alpha = np.zeros((y1 - y0, x1 - x0), np.float32)
        for lay in layers:
            if lay.region is None:
                continue
            a0, a1, b0, b1 = lay.region
            color[a0 - y0 : a1 - y0, b0 - x0 : b1 - x0] += lay.color_r
            alpha[a0 - y0 : a1 - y0, b0 - x0 : b1 - x0] += lay.alpha_r
        color /= len(layers)
        alpha /= len(layers)
        depth = mid.depth[y0:y1, x0:x1]
        return Layers(mid.shape, (y0, y1, x0, x1), color, alpha, depth, mid.mask)


class Raycaster:
    """Renders posed primitives into colour / coverage / depth layers (vectorised numpy)."""

    def __init__(self, camera: Camera, lighting: Lighting | None = None) -> None:
        self.camera = camera
        self.grid = RayGrid(camera)
        self.lighting = lighting or Lighting()
        H, W = camera.height, camera.width
        self._Zo = np.full((H, W), FAR, np.float32)
        self._Co = np.zeros((H, W, 3), np.float32)
        self._Ze = np.full((H, W), FAR, np.float32)
        self._Ce = np.zeros((H, W, 3), np.float32)
        self._Ae = np.zeros((H, W), np.float32)
        self._dirty: tuple[slice, slice] | None = None
        self._atlas_key: tuple[int, ...] | None = None
        self._corner_key: tuple[int, ...] | None = None
        self._corners = np.zeros((0, 16, 3))
        self._atlas: tuple[np.ndarray, np.ndarray] = (
            np.zeros((1, 1, 3), np.float32),
            np.zeros((0, 3), np.float32),
        )
        lx, ly, lz = self.lighting.direction
        ln = math.sqrt(lx * lx + ly * ly + lz * lz)
        self._light = (lx / ln, ly / ln, lz / ln)

    # ------------------------------------------------------------------ one primitive
    def _bboxes(
        self, prims: Sequence[Primitive], R_cp: np.ndarray, c_cp: np.ndarray
    ) -> list[tuple[int, int, int, int] | None]:
        """Pixel bounding boxes (x0, y0, x1, y1) of primitives placed at p_c = R_cp (scale p_n) + c_cp.

        The corners of the boxes around both end spheres (in the normalised frame) bound the solid;
        their projections bound its image (plus a margin for distortion).
        """
        cam = self.camera
        key = tuple(id(p) for p in prims)
        if self._corner_key != key:
            sel = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
            corners = []
            for p in prims:
                r = max(p.r0, p.r1)
                c = np.concatenate([sel * r + [0, 0, p.z0], sel * r + [0, 0, p.z1]]) * p.scale
                corners.append(c)
            self._corners = np.stack(corners)  # (n, 16, 3), scaled primitive frame
            self._corner_key = key
        pc = np.einsum("kij,knj->kni", R_cp, self._corners) + c_cp[:, None, :]
        zmin = pc[..., 2].min(axis=1)
        uv = cam.project_camera(pc)
        lo, hi = uv.min(axis=1), uv.max(axis=1)
        margin = 3 + 0.03 * (hi - lo)
        x0 = np.floor(lo[:, 0] - margin[:, 0]).clip(0, cam.width)
        y0 = np.floor(lo[:, 1] - margin[:, 1]).clip(0, cam.height)
        x1 = (np.ceil(hi[:, 0] + margin[:, 0]) + 1).clip(0, cam.width)
        y1 = (np.ceil(hi[:, 1] + margin[:, 1]) + 1).clip(0, cam.height)
        out: list[tuple[int, int, int, int] | None] = []
        for k in range(len(prims)):
            if pc[k, :, 2].max() < MIN_DEPTH:
                out.append(None)
            elif zmin[k] < 0.05:
                out.append((0, 0, cam.width, cam.height))
            elif x1[k] <= x0[k] or y1[k] <= y0[k]:
                out.append(None)
            else:
                out.append((int(x0[k]), int(y0[k]), int(x1[k]), int(y1[k])))
        return out

    def _candidates(
        self, p: Primitive, R_cp: np.ndarray, c_cp: np.ndarray, bbox: tuple[int, int, int, int]
    ) -> np.ndarray | None:
        """Flat indices of the bbox pixels whose rays may meet the primitive (conservative).

        2-D test against the pinhole image of the axis in normalised image coordinates (a straight
        segment): a sphere of radius rw whose centre has normalised radius rho projects within
        rw (1 + rho) / (z - rw) of the centre's image.
        """
        x0, y0, x1, y1 = bbox
        g = self.grid
        W = self.camera.width
        rw = float(p.scale.max()) * max(p.r0, p.r1)
        pa = R_cp @ (p.scale * np.array([0.0, 0.0, p.z0])) + c_cp
        pb = R_cp @ (p.scale * np.array([0.0, 0.0, p.z1])) + c_cp
        zmin = min(pa[2], pb[2]) - rw
        w = x1 - x0
        if zmin <= 0.02:
            yy, xx = np.mgrid[y0:y1, x0:x1]
            return (yy * W + xx).ravel()
        ax_, ay_ = pa[0] / pa[2], pa[1] / pa[2]
        ux, uy = pb[0] / pb[2] - ax_, pb[1] / pb[2] - ay_
        rho = max(math.hypot(ax_, ay_), math.hypot(ax_ + ux, ay_ + uy))
        rn = rw * (1 + rho) / zmin + 2.5 / g.focal
        X = g.xn[y0:y1, x0:x1] - np.float32(ax_)
        Y = g.yn[y0:y1, x0:x1] - np.float32(ay_)
        l2 = ux * ux + uy * uy
        if l2 > 1e-12:
            tt = (X * np.float32(ux / l2) + Y * np.float32(uy / l2)).clip(0.0, 1.0)
            X -= tt * np.float32(ux)
            Y -= tt * np.float32(uy)
        cand = np.flatnonzero((X * X + Y * Y < np.float32(rn * rn)).ravel())
        if cand.size == 0:
            return None
        return (y0 + cand // w) * W + (x0 + cand % w)

    def _atlas_for(self, prims: Sequence[Primitive]) -> tuple[np.ndarray, np.ndarray]:
        """All textures stacked in one array (rows), and per primitive (row offset, rows, columns)."""
        key = tuple(id(p) for p in prims)
        if self._atlas_key != key:
            nphi = max(p.texture.shape[1] for p in prims)
            rows = sum(p.texture.shape[0] for p in prims)
            atlas = np.zeros((rows, nphi, 3), np.float32)
            info = np.zeros((len(prims), 3), np.float32)
            r = 0
            for k, p in enumerate(prims):
                ns, nph = p.texture.shape[:2]
                atlas[r : r + ns, :nph] = p.texture
                info[k] = (r, ns, nph)
                r += ns
            self._atlas_key = key
            self._atlas = (atlas, info)
        return self._atlas

    def _shade(
        self, tab: np.ndarray, pid: np.ndarray, gidx: np.ndarray, atlas: np.ndarray, gain: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Ray-cast all candidate pixels of all primitives at once (see module doc).

        Returns (pixel indices, primitive ids, coverage, camera depth, colour) of the fragments
        with non-zero coverage, still ordered by primitive.
        """
        g = self.grid
        dx, dy, dz = g.dx.reshape(-1)[gidx], g.dy.reshape(-1)[gidx], g.dz.reshape(-1)[gidx]
        P = np.take(tab.T, pid, axis=1)
        ex = P[0] * dx + P[1] * dy + P[2] * dz
        ey = P[3] * dx + P[4] * dy + P[5] * dz
        ez = P[6] * dx + P[7] * dy + P[8] * dz
        inv = 1.0 / np.sqrt(ex * ex + ey * ey + ez * ez)
        ex *= inv
        ey *= inv
        ez *= inv
        ox, oy, oz, z0, L, ra, rb, secf = P[9], P[10], P[11], P[12], P[16], P[14], P[15], P[17]
        # ---- closest approach of the ray to the axis A(s) = (0, 0, z0 + s L), s in [0, 1]:
        # minimise |A - o|^2 - (e.(A - o))^2 (coverage, and depth / normal of edge fragments)
        ax = oz - z0
        e_o = ex * ox + ey * oy + ez * oz
        s = (ax + ez * (ez * z0 - e_o)) / (np.maximum(L, 1e-6) * np.maximum(1.0 - ez * ez, 1e-6))
        np.clip(s, 0.0, 1.0, out=s)
        az_ = z0 + s * L
        t_ca = ez * az_ - e_o
        qx = ox + t_ca * ex
        qy = oy + t_ca * ey
        qz = oz + t_ca * ez - az_
        dist = np.sqrt(qx * qx + qy * qy + qz * qz)
        depth_ca = np.maximum(t_ca * inv * dz, MIN_DEPTH)
        alpha = 0.5 - (dist - (ra + (rb - ra) * s)) * secf / depth_ca
        np.clip(alpha, 0.0, 1.0, out=alpha)
        sel = np.flatnonzero(alpha > 0.002)
        if sel.size < 0.95 * alpha.size:
            gidx, pid, alpha = gidx[sel], pid[sel], alpha[sel]
            ex, ey, ez, inv, e_o, qx, qy, qz, dz, t_ca = (a[sel] for a in (ex, ey, ez, inv, e_o, qx, qy, qz, dz, t_ca))
            P = np.take(tab.T, pid, axis=1)
        ox, oy, oz, z0, z1, ra, rb, L, sph = P[9], P[10], P[11], P[12], P[13], P[14], P[15], P[16], P[18]
        # ---- exact first intersection with the round cone (Quilez) or the sphere (L = 0)
        ax = oz - z0
        rr = ra - rb
        m0 = L * L
        m1 = L * ax
        oxy = ox * ox + oy * oy
        m5 = oxy + ax * ax
        obz = oz - z1
        m7 = oxy + obz * obz
        m2 = L * ez
        m3 = e_o - ez * z0
        m6 = e_o - ez * z1
        d2 = m0 - rr * rr
        k2 = d2 - m2 * m2
        k1 = d2 * m3 - m1 * m2 + m2 * (rr * ra)
        k0 = d2 * m5 - m1 * m1 + m1 * rr * ra * 2.0 - m0 * ra * ra
        h = k1 * k1 - k0 * k2
        ok2 = np.abs(k2) > 1e-12
        with np.errstate(divide="ignore", invalid="ignore"):
            tb = (-np.sqrt(np.maximum(h, 0)) - k1) / np.where(ok2, k2, 1.0)
        yb = m1 - ra * rr + tb * m2
        body = (h > 0) & (yb > 0) & (yb < d2) & ok2 & (sph < 0.5)
        h1 = m3 * m3 - m5 + ra * ra
        h2 = m6 * m6 - m7 + rb * rb
        t1 = np.where(h1 > 0, -m3 - np.sqrt(np.maximum(h1, 0)), np.inf)
        t2 = np.where(h2 > 0, -m6 - np.sqrt(np.maximum(h2, 0)), np.inf)
        use2 = t2 < t1
        tc = np.where(use2, t2, t1)
        hit = body | np.isfinite(tc)
        tn = np.where(hit, np.where(body, tb, tc), t_ca)
        px = ox + tn * ex
        py = oy + tn * ey
        pz = oz + tn * ez
        # normals (normalised frame): body d2 (p - pa) - ba y; caps p - centre; misses: silhouette
        pz0 = pz - z0
        nx = np.where(hit, np.where(body, px * d2, px), qx)
        ny = np.where(hit, np.where(body, py * d2, py), qy)
        nz = np.where(hit, np.where(body, pz0 * d2 - L * yb, np.where(use2, pz - z1, pz0)), qz)
        s_tex = np.where(sph > 0.5, 0.5 + 0.5 * pz0 / ra, pz0 / np.maximum(L, 1e-6))
        np.clip(s_tex, 0.0, 1.0, out=s_tex)
        depth = np.maximum(tn * inv * dz, MIN_DEPTH).astype(np.float32, copy=False)
        # normal to camera frame: n_c ∝ R_cp S^-1 n_n; Lambert + ambient
        ncx = P[19] * nx + P[20] * ny + P[21] * nz
        ncy = P[22] * nx + P[23] * ny + P[24] * nz
        ncz = P[25] * nx + P[26] * ny + P[27] * nz
        lx, ly, lz = self._light
        ndl = (ncx * lx + ncy * ly + ncz * lz) / (np.sqrt(ncx * ncx + ncy * ncy + ncz * ncz) + 1e-12)
        shade = self.lighting.ambient + self.lighting.diffuse * np.maximum(ndl, 0.0)
        shade *= gain
        # texture: rows = axial position, columns = azimuth
        nphi = P[30]
        phi = np.arctan2(py, px) * np.float32(1.0 / (2 * math.pi))
        pi = ((phi + 1.0) * nphi).astype(np.int32) % nphi.astype(np.int32)  # phi + 1 > 0: floor
        si = (P[28] + s_tex * (P[29] - 1) + 0.5).astype(np.int32)
        col = atlas[si, pi] * shade[:, None]
        return gidx, pid, alpha, depth, col

    # ------------------------------------------------------------------ frame
    def render(self, prims: Sequence[Primitive], placements: Sequence[np.ndarray], *, gain: float = 1.0) -> Layers:
        """Render primitives with world placements (4x4 T_world_prim each) into full-size layers."""
        cam = self.camera
        Zo, Co, Ze, Ce, Ae = self._Zo, self._Co, self._Ze, self._Ce, self._Ae
        if self._dirty is not None:  # reset only what the previous frame touched
            sl = self._dirty
            Zo[sl] = FAR
            Ze[sl] = FAR
            Ae[sl] = 0.0
            Co[sl] = 0.0
        H, W = cam.height, cam.width
        self._dirty = None
        if not prims:
            return Layers.empty((H, W))
        atlas, info = self._atlas_for(prims)
        tab = np.zeros((len(prims), 31), np.float32)
        tab[:, 28:31] = info
        ux0, uy0, ux1, uy1 = W, H, 0, 0
        parts, ids = [], []
        Tw = np.stack(placements)
        R_all = np.einsum("ij,kjl->kil", cam.R, Tw[:, :3, :3])
        c_all = Tw[:, :3, 3] @ cam.R.T + cam.t
        for k, (p, bbox) in enumerate(zip(prims, self._bboxes(prims, R_all, c_all), strict=True)):
            if bbox is None:
                continue
            R_cp, c_cp = R_all[k], c_all[k]
            gi = self._candidates(p, R_cp, c_cp, bbox)
            if gi is None:
                continue
            x0, y0, x1, y1 = bbox
            ux0, uy0, ux1, uy1 = min(ux0, x0), min(uy0, y0), max(ux1, x1), max(uy1, y1)
            Sinv = 1.0 / p.scale
            tab[k, 0:9] = (Sinv[:, None] * R_cp.T).ravel()  # camera -> normalised frame
            tab[k, 9:12] = -(Sinv * (R_cp.T @ c_cp))  # camera centre in the normalised frame
            sph = p.is_sphere
            tab[k, 12:19] = (
                p.z0,
                p.z1,
                p.r0,
                p.r1,
                0.0 if sph else p.z1 - p.z0,
                0.5 * float(p.scale[0] + p.scale[1]) * self.grid.focal,
                1.0 if sph else 0.0,
            )
            tab[k, 19:28] = (R_cp * Sinv[None, :]).ravel()  # normals back to the camera frame
            parts.append(gi)
            ids.append(np.full(gi.size, k, np.int32))
        if not parts:
            return Layers.empty((H, W))
        gidx, pid, alpha, z, col = self._shade(tab, np.concatenate(ids), np.concatenate(parts), atlas, gain)
        # z-buffer, primitive by primitive (fragments are grouped by primitive)
        Zf, Zef, Aef = Zo.reshape(-1), Ze.reshape(-1), Ae.reshape(-1)
        Cf, Cef = Co.reshape(-1, 3), Ce.reshape(-1, 3)
        bounds = np.searchsorted(pid, np.arange(len(prims) + 1))
        for k in range(len(prims)):
            b0, b1 = bounds[k], bounds[k + 1]
            if b1 <= b0:
                continue
            gk, ak, zk, ck = gidx[b0:b1], alpha[b0:b1], z[b0:b1], col[b0:b1]
            zc = Zf[gk]
            full = ak >= 0.999
            front = zk < zc
            upd = full & front
            gi = gk[upd]
            Zf[gi] = zk[upd]
            Cf[gi] = ck[upd]
            part = ~full & front & (zk < Zef[gk])
            gp = gk[part]
            Zef[gp] = zk[part]
            Aef[gp] = ak[part]
            Cef[gp] = ck[part]
        sl = (slice(uy0, uy1), slice(ux0, ux1))
        self._dirty = sl
        zo, co, ze, ce, ae = Zo[sl], Co[sl], Ze[sl], Ce[sl], Ae[sl]
        opaque = zo < FAR
        edge = ze < zo
        ae = np.where(edge, ae, np.float32(0.0))
        # premultiplied colour: edge fragment over the opaque one (co is 0 where nothing is opaque)
        color = co + ae[..., None] * (ce - co)
        alpha_r = np.where(opaque, np.float32(1.0), ae)
        depth_r = np.where(edge, ze, zo)
        mask = np.zeros((H, W), bool)
        mask[sl] = opaque | (ae >= 0.5)
        return Layers((H, W), (uy0, uy1, ux0, ux1), color, alpha_r, depth_r, mask)


# ---------------------------------------------------------------------------------------------- renderer
class Renderer:
    """Renders a skeleton (any URDF) through a camera: ``render(q, t) -> (image BGR uint8, mask)``.

    Args:
        skeleton: the skeleton whose ``limbs`` are drawn.
        camera: the camera (distortion honoured).
        seed: seeds textures (and the default background).
        appearance: part name (shirt, sleeve, forearm, skin, hand, head, trousers, other) ->
            :class:`Material`, overriding :data:`DEFAULT_MATERIALS`.
        background: BGR uint8 image of the camera size; default a procedural indoor scene.
        lighting: light; ``illumination_drift`` is the relative amplitude of slow global light changes.
        outfit: fit and style of the drawn body (:class:`Outfit`; default tight capsules).
    """

    def __init__(
        self,
        skeleton: Skeleton,
        camera: Camera,
        *,
        seed: int = 0,
        appearance: Mapping[str, Material] | None = None,
        background: np.ndarray | None = None,
        lighting: Lighting | None = None,
        illumination_drift: float = 0.0,
        outfit: Outfit | None = None,
    ) -> None:
        self.skeleton = skeleton.copy()
        self.camera = camera
        rng = np.random.default_rng(seed)
        self.prims = primitives_from_skeleton(self.skeleton, rng, appearance, outfit=outfit)
        self._down = -self.skeleton.up
        self.raycaster = Raycaster(camera, lighting)
        self.illumination_drift = float(illumination_drift)
        self._drift_phase = rng.uniform(0, 2 * math.pi, size=3)
        self._background = background
        self._seed = seed
        if background is not None and background.shape[:2] != (camera.height, camera.width):
            raise InvalidParameter(
                f"background is {background.shape[1]}x{background.shape[0]}, camera is {camera.width}x{camera.height}"
            )

    def for_camera(self, camera: Camera, background: np.ndarray | None = None) -> Renderer:
        """The same person (primitives, textures, light drift) seen through another camera."""
        other = object.__new__(Renderer)
        other.__dict__.update(self.__dict__)
        other.skeleton = self.skeleton.copy()
        other.camera = camera
        other.raycaster = Raycaster(camera, self.raycaster.lighting)
        other._background = None
        if background is not None:
            other.background = background
        return other

    @property
    def background(self) -> np.ndarray:
        """The empty-scene image (BGR uint8), built on first use when not given."""
        if self._background is None:
            from .background import procedural_background

            self._background = procedural_background(
                self.camera, seed=self._seed, skeleton=self.skeleton, raycaster=self.raycaster
            )
        return self._background

    @background.setter
    def background(self, image: np.ndarray) -> None:
        if image.shape[:2] != (self.camera.height, self.camera.width) or image.dtype != np.uint8:
            raise InvalidParameter(
                f"background must be uint8 {self.camera.width}x{self.camera.height}, got {image.dtype} {image.shape}"
            )
        self._background = image

    def gain(self, t: float) -> float:
        """Global illumination factor at time t [s] (1 without drift)."""
        if self.illumination_drift == 0:
            return 1.0
        a, b, c = self._drift_phase
        w = (
            0.6 * math.sin(2 * math.pi * t / 23.0 + a)
            + 0.3 * math.sin(2 * math.pi * t / 9.0 + b)
            + 0.1 * math.sin(2 * math.pi * t / 3.7 + c)
        )
        return 1.0 + self.illumination_drift * w

    def placements(self, q: np.ndarray, t: float = 0.0) -> list[np.ndarray]:
        """World placements (4x4) of every primitive at q and time t [s] (loose garments sag and swing)."""
        sk = self.skeleton
        sk.forward(sk.check_q(q))
        om = sk.data.oMf
        cache: dict[int, np.ndarray] = {}
        out = []
        for p in self.prims:
            Tf = cache.get(p.frame_id)
            if Tf is None:
                Tf = om[p.frame_id].homogeneous
                cache[p.frame_id] = Tf
            T = Tf @ p.T_frame_prim
            if p.swing[0]:
                amp, freq, phase = p.swing
                a = amp * math.sin(2 * math.pi * freq * t + phase)
                c, s = math.cos(a), math.sin(a)
                T = T @ np.array([[1.0, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]])
            if p.sag:
                T[:3, 3] += p.sag * self._down
            out.append(T)
        return out

    def render_layers(self, q: np.ndarray, t: float = 0.0) -> Layers:
        """Body layers (premultiplied colour 0-1, coverage, depth, mask) at q and time t."""
        return self.raycaster.render(self.prims, self.placements(q, t), gain=self.gain(t))

    def render(self, q: np.ndarray, t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(image BGR uint8 (H, W, 3), body silhouette mask bool (H, W)) at q and time t [s]."""
        layers = self.render_layers(q, t)
        return self.composite(layers, t), layers.mask

    def composite(self, layers: Layers, t: float = 0.0) -> np.ndarray:
        """The body layer over the (illumination-scaled) background, BGR uint8."""
        bg = self.background
        g = self.gain(t)
        import cv2

        out = bg.copy() if g == 1.0 else cv2.convertScaleAbs(bg, alpha=g)  # saturating, rounded
        if layers.region is None:
            return out
        y0, y1, x0, x1 = layers.region
        sl = (slice(y0, y1), slice(x0, x1))
        a = layers.alpha_r[..., None]
        region = out[sl].astype(np.float32) * (1 - a) + layers.color_r * 255.0
        out[sl] = np.clip(region + 0.5, 0, 255).astype(np.uint8)
        return out
