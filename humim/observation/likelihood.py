"""The observation model p(I | pose) (Engell-Nørregård et al. 2009, Sec. 3.2; Hauberg et al. 2009).

For a joint configuration q every limb l of :attr:`Skeleton.limbs` is projected into a region R_l
of the image (with occlusion between limbs, :mod:`.projection`) at a *working resolution* (the
image downscaled to ``params.work_width`` pixels wide; the cost does not grow with the video
size). A limb's outline is its capsule's, except for ``shape == "box"`` limbs (torso, pelvis,
hands of the default model), whose outline is the convex hull of their projected, slightly
bevelled box corners (``params.box_outlines``, ``params.box_rounding``): the capsule of a box is
too narrow across its wide side (uncovered torso sides) and too wide across its thin side (a
flat hand seen edge-on), and both biased the background terms against the true pose. Then

    -log p(I | q) = k · ( sum_l [ α_C d_C,l² + α_T d_T,l² + α_B d_B,l² ] + α_M d_M² + α_S d_S )
                                                                                 (Eqs. 8–9, + d_S)

* d_C,l — EMD between the hue–saturation histogram of R_l and the limb's model histogram;
* d_T,l — EMD between the gradient-orientation/magnitude histogram of R_l (orientation relative
  to the limb's projected axis) and its model;
  (both: sliced EMD over the polar grids of :mod:`.features`, in [0, 1]; see :mod:`.emd`);
* d_B,l — fraction of R_l's pixels that the foreground mask calls background (per limb);
* d_M — whole body: fraction of the foreground mask that no limb covers;
* d_S — whole-body silhouette mismatch, 1 - Dice(model silhouette, foreground mask) =
  (model pixels on background + foreground pixels no limb covers) / (model pixels + foreground
  pixels), used *linearly*: every mismatched pixel costs the same wherever it is. This is the
  term that sees monocular depth: a hand moved along its camera ray (IK re-solving the arm)
  keeps its image position but changes the arm's foreshortening and the elbow's image position,
  i.e. some tens of pixels of a limb silhouette. The squared per-limb fractions d_B,l² and d_M²
  are nearly flat near their minimum (a 20-pixel error in a 1000-pixel body moves d_M² by ~1e-3),
  so on their own they barely penalise a too-short or too-long forearm.
* k = ``params.scale``, an inverse temperature (see Scale below).

Occlusion and the image border: with ``v_l`` = visible pixels / projected area (in [0, 1]) and
``o_l`` = fraction of the outline outside the image,

    d_X,l = o_l · 1 + (1 - o_l) · (v_l · d_X,l^obs + (1 - v_l) · d_occ)     for X = C, T
    d_B,l = o_l · 1 + (1 - o_l) · v_l · d_B,l^obs

so a limb outside the image costs the maximum distance 1 (penalised, never an error), and the
occluded part of a limb costs d_occ: by default the mean distance of the configuration's visible
limbs (weighted by visible pixels), so hiding a limb behind the body is neither rewarded nor
penalised by the appearance terms (the silhouette term still sees it); a configuration
with no visible limb gets d_occ = 1. All distances lie in [0, 1], so the energy is finite for
every pose.

Model histograms are learned from a reference image (usually the first frame) at the initial
pose; :meth:`ObservationModel.update_model` blends in new observations slowly.

Weights (defaults, measured with ``benchmarks/likelihood_tracking.py`` on 8 synthetic motions):
the silhouette carries the geometry (α_S = 300), the appearance terms are kept but lowered
(α_C = 100, α_T = 20; per-limb histograms of limbs a few pixels wide at the working resolution
drift with foreshortening and shading, ±0.5–1 nat of noise that used to swamp the depth cue),
α_B = 1, α_M = 0 (subsumed by d_S). With these, the true pose out-scores a hand moved 10 cm along
its camera ray in ~99 % of frames (was ~86 %) and 20 cm in 100 % (was ~97 %), and out-scores the
end-effector tracker's estimate in 100 % of frames (was ~94 %; 56–73 % on elbow/shoulder flexion
and abduction).

Scale: k sets how peaked p(I | q) is without changing the ranking. At the default k = 1 a hand
10 cm off in depth costs ~5 nats, 20 cm ~13 nats, 5 cm sideways ~11 nats, and moving all 24
joints of the default model by ±5° ~74 nats (±15°: ~140, ±30°: ~165); a 25-particle end-effector
filter then has a median ESS of ~1.8 (the previous model: ~2.5). k = 0.25 keeps more diversity
(ESS ~5.6; k = 0.1: ~10) but did not track better with the end-effector tracker's default
proposal (mean 3-D error over 4 clips x 6 seeds: 206 mm at k = 0.25, 191 mm at k = 1, 205 mm for
the previous model), whose failures are in its search (depth drift the particles never explore),
not in the scorer: the truth out-scores every particle in every frame. Lower k when the proposal
explores more (more particles, larger depth noise, annealing).

Cost: :meth:`ObservationModel.prepare` does all per-pixel work once per frame (downscale, HSV,
gradients, foreground mask) and stores one integer bin code per pixel and feature. Scoring a
batch then needs, per chunk of configurations: batch forward kinematics, the outlines of all
limbs (vectorised), ``cv2.fillConvexPoly`` into small label images covering only the outlines'
bounding box, and a single ``np.bincount`` giving every limb's colour, texture and foreground
counts for the whole chunk; the distances are vectorised over configurations and limbs.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np

from ..camera import Camera
from ..exceptions import InvalidParameter, ShapeError
from ..skeleton import Skeleton
from .background import foreground_mask
from .emd import SlicedEMD, emd_exact, polar_marginal_emd
from .features import COLOUR_GRID, TEXTURE_GRID, PolarGrid, colour_codes, rotate_sectors, texture_codes
from .keypoints import FrameKeypoints, KeypointEvidence, KeypointParams
from .projection import LimbProjector, pad_polygons

TERMS = ("colour", "texture", "background")


@dataclass(frozen=True)
class LikelihoodParams:
    """Parameters of the observation model.

    Attributes:
        alpha_colour: α_C, weight of d_C² per limb [nats].
        alpha_texture: α_T, weight of d_T² per limb [nats].
        alpha_background: α_B, weight of d_B² per limb [nats].
        alpha_missed: α_M, weight of the whole-body missed-foreground term d_M² [nats].
        alpha_silhouette: α_S, weight of the whole-body silhouette mismatch d_S (linear, not
            squared) [nats]: d_S = (model pixels on background + foreground pixels no limb
            covers) / (model pixels + foreground pixels) = 1 - Dice(model silhouette, mask). Every
            mismatched pixel costs the same, so a too-short (foreshortened) or too-long projected
            limb is penalised in proportion to the pixels it gets wrong, whatever the limb's size.
        scale: overall factor on log p (an inverse temperature) [1]: the α's fix the ranking of
            poses, ``scale`` how peaked p is, i.e. how much diversity a particle filter keeps.
            Recommended: 1 (default) for the end-effector tracker with its default proposal and
            25 particles (median ESS ~1.8); 0.25 keeps ESS ~5-6 of 25, 0.1 ~10 (module docstring).
        box_outlines: project ``shape == "box"`` limbs as the hull of their (bevelled) box corners
            (:meth:`LimbProjector.box_outlines`) instead of their capsule approximation.
        box_rounding: corner bevel of box outlines in [0, 1] (0 = sharp box; 1 = octagonal section).
        work_width: working image width [px]; the input is area-downscaled to it (never upscaled).
        occluded_distance: distance d_occ in [0, 1] given to the occluded part of a limb (colour,
            texture); None (default): the mean observed distance of the configuration's visible
            limb pixels, which makes occlusion neither rewarded nor penalised.
        fg_threshold: background subtraction threshold (max BGR abs difference, 0-255 levels).
        fg_open_px: radius of a morphological opening of the foreground mask (0 = none).
        fg_gain_compensation: scale the background by the frame's global per-channel gain first
            (illumination drift, auto-exposure; see :mod:`.background`).
        dark_value: V level (0-255) below which saturation is damped (dark pixels are grey).
        texture_scale: gradient magnitude [log-intensity / px at the working resolution] mapped to
            texture radius 0.5.
        n_directions: directions of the sliced EMD.
        distance: "sliced" (default, vectorised: sliced EMD over the 2-D polar histograms),
            "marginal" (circular EMD of the hue / orientation marginal + linear EMD of the
            saturation / edge-strength marginal, vectorised) or "exact" (cv2.EMD of the 2-D
            histograms per limb and particle; slow, for reference).
        n_arc: outline points per half circle of a capsule.
        shift: fractional bits of polygon vertices.
        min_model_pixels: a limb with fewer visible pixels in the reference frame gets the whole
            body's histogram as its model.
        chunk: configurations rasterised at once (bounds memory: chunk x H x W bytes).
        colour_grid, texture_grid: the polar histogram grids.
        keypoints: :class:`~humim.observation.keypoints.KeypointParams` of the 2-D detection term (used
            by the :class:`KeypointEvidence` the pipeline builds).
    """

    alpha_colour: float = 100.0
    alpha_texture: float = 20.0
    alpha_background: float = 1.0
    alpha_missed: float = 0.0
    alpha_silhouette: float = 300.0
    scale: float = 1.0
    box_outlines: bool = True
    box_rounding: float = 0.5
    work_width: int = 160
    occluded_distance: float | None = None
    fg_threshold: float = 25.0
    fg_open_px: int = 0
    fg_gain_compensation: bool = True
    dark_value: float = 40.0
    texture_scale: float = 0.08
    n_directions: int = 4
    distance: Literal["sliced", "marginal", "exact"] = "sliced"
    n_arc: int = 5
    shift: int = 4
    min_model_pixels: int = 4
    chunk: int = 64
    colour_grid: PolarGrid = field(default=COLOUR_GRID)
    texture_grid: PolarGrid = field(default=TEXTURE_GRID)
    keypoints: KeypointParams = field(default_factory=KeypointParams)

    def __post_init__(self) -> None:
        for name in ("alpha_colour", "alpha_texture", "alpha_background", "alpha_missed", "alpha_silhouette",
                     "scale", "fg_threshold", "dark_value"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise InvalidParameter(f"LikelihoodParams.{name} must be finite and >= 0, got {v!r}")
        if self.occluded_distance is not None and not 0 <= self.occluded_distance <= 1:
            raise InvalidParameter(f"LikelihoodParams.occluded_distance must be in [0, 1], "
                                   f"got {self.occluded_distance}")
        if not 0.0 <= self.box_rounding <= 1.0:
            raise InvalidParameter(f"LikelihoodParams.box_rounding must be in [0, 1], got {self.box_rounding}")
        if self.texture_scale <= 0:
            raise InvalidParameter(f"LikelihoodParams.texture_scale must be > 0, got {self.texture_scale}")
        for name in ("work_width", "n_directions", "chunk"):
            if int(getattr(self, name)) < 1:
                raise InvalidParameter(f"LikelihoodParams.{name} must be >= 1, got {getattr(self, name)}")
        if self.distance not in ("sliced", "marginal", "exact"):
            raise InvalidParameter(f"LikelihoodParams.distance must be 'sliced', 'marginal' or 'exact', "
                                   f"got {self.distance!r}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict (for summary.json)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, PolarGrid):
                out[f.name] = {"n_sectors": v.n_sectors, "ring_edges": list(v.ring_edges)}
            elif isinstance(v, KeypointParams):
                out[f.name] = asdict(v)
            else:
                out[f.name] = v
        return out


@dataclass(frozen=True)
class PreparedFrame:
    """A frame preprocessed once for scoring many configurations.

    Attributes:
        image: (h, w, 3) uint8 BGR at the working resolution.
        codes: (3, h*w) int32 per-pixel bin codes: colour cell, texture cell + n_colour,
            foreground flag + n_colour + n_texture (so one bincount gives all histograms).
        foreground: (h, w) bool foreground mask (all False without a background).
        n_foreground: number of foreground pixels (outside ``ignore``).
        keypoints: the frame's 2-D detections matched to the model (None: no detections).
        has_mask: the frame has a foreground mask (a background, or a person mask given): the
            silhouette terms are scored.
        ignore: (h, w) bool pixels the silhouette terms leave out (foreground the model cannot explain:
            the legs of a person tracked with an upper-body model, a bystander), or None.
    """

    image: np.ndarray = field(repr=False)
    codes: np.ndarray = field(repr=False)
    foreground: np.ndarray = field(repr=False)
    n_foreground: int
    keypoints: FrameKeypoints | None = field(default=None, repr=False)
    has_mask: bool = True
    ignore: np.ndarray | None = field(default=None, repr=False)


@dataclass
class _Observed:
    """Per-limb counts of a batch (internal)."""

    colour: np.ndarray  # (N, L, Cc) counts
    texture: np.ndarray  # (N, L, Ct), orientations relative to the limb's image axis
    fg: np.ndarray  # (N, L) foreground pixels in the limb region
    n: np.ndarray  # (N, L) pixels in the limb region
    area: np.ndarray  # (N, L) expected pixels of the limb without occlusion
    outside: np.ndarray  # (N, L) outline fraction outside the image
    keypoints: np.ndarray | None = None  # (N, M, 3) world positions of the detected model keypoints
    ignored: np.ndarray | None = None  # (N, L) pixels of the limb region that the silhouette terms leave out


class ObservationModel:
    """p(I | q) for a skeleton seen by a calibrated camera.

    Args:
        skeleton: the skeleton (its ``limbs`` are the capsules scored).
        camera: the video's camera (full resolution).
        reference_image: (H, W, 3) uint8 BGR frame in which the person is at ``reference_q``.
        reference_q: (nq,) joint vector of the reference frame.
        background: (H, W, 3) uint8 BGR empty-scene image, or None (then the background terms are 0).
        params: :class:`LikelihoodParams`.
        keypoints: 2-D detections matched to the skeleton (:class:`~humim.observation.keypoints.KeypointEvidence`),
            scored in frames prepared with their detections (:meth:`prepare`); None: no keypoint term.

    Attributes:
        timings: seconds spent per stage ("kinematics", "projection", "histograms", "distances")
            accumulated over calls (reset with ``timings.clear()``); for benchmarks.
    """

    def __init__(self, skeleton: Skeleton, camera: Camera, reference_image: np.ndarray,
                 reference_q: np.ndarray, *, background: np.ndarray | None = None,
                 params: LikelihoodParams | None = None, keypoints: KeypointEvidence | None = None) -> None:
        self.params = params = params if params is not None else LikelihoodParams()
        self.keypoints = keypoints
        self.skeleton = skeleton.copy()
        if not self.skeleton.limbs:
            raise InvalidParameter(f"skeleton {skeleton!r} has no limbs to score")
        self.camera = camera
        factor = min(1.0, params.work_width / camera.width)
        self.work_camera = camera.scaled(factor) if factor < 1.0 else camera
        self.projector = LimbProjector(self.work_camera, n_arc=params.n_arc, shift=params.shift)
        self.n_limbs = len(self.skeleton.limbs)
        self.limb_names = [lb.name for lb in self.skeleton.limbs]
        self.n_colour = params.colour_grid.n_cells
        self.n_texture = params.texture_grid.n_cells
        self._n_codes = self.n_colour + self.n_texture + 3  # foreground code: 0 background, 1 foreground, 2 ignored
        self._sliced_c = SlicedEMD(params.colour_grid.centres, params.n_directions)
        self._sliced_t = SlicedEMD(params.texture_grid.centres, params.n_directions)
        self._bg_small = None if background is None else self._downscale(background, "background")
        self._init_geometry()
        self.timings: dict[str, float] = {}
        ref = self.prepare(reference_image)
        q0 = self.skeleton.check_q(reference_q, "reference_q")
        obs = self._observe(ref, q0[None])
        self.model_colour, self.model_texture, self.limb_has_model = self._model_from(obs)
        self.timings.clear()

    def _init_geometry(self) -> None:
        sk = self.skeleton
        limbs = sk.limbs
        fids = np.array([sk.frame_id(lb.frame) for lb in limbs], dtype=int)
        uniq, inv = np.unique(fids, return_inverse=True)
        self._fids = [int(u) for u in uniq]
        self._n_limb_frames = len(self._fids)
        if self.keypoints is not None:  # one batch of kinematics for the limbs and the detected keypoints
            self._fids += list(self.keypoints.frame_ids)
        self._limb_frame = inv
        self._start = np.array([lb.start for lb in limbs], dtype=float).reshape(-1, 3)
        self._end = np.array([lb.end for lb in limbs], dtype=float).reshape(-1, 3)
        self._radii = np.array([lb.radius for lb in limbs], dtype=float)
        box = [i for i, lb in enumerate(limbs) if self.params.box_outlines and lb.shape == "box"
               and len(lb.size) == 3 and min(lb.size) > 0]
        self._box = np.array(box, dtype=int)
        self._box_c = np.array([limbs[i].T_frame_shape[:3, 3] for i in box]).reshape(-1, 3)
        self._box_R = np.array([limbs[i].T_frame_shape[:3, :3] for i in box]).reshape(-1, 3, 3)
        self._box_half = 0.5 * np.array([limbs[i].size for i in box], dtype=float).reshape(-1, 3)

    def _outlines(self, Q: np.ndarray, keypoints: list[np.ndarray] | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Batch kinematics and limb outlines: uv (N, L, P, 2), depth, valid, axis angle (N, L),
        seconds spent in kinematics. The detected keypoints' world positions (N, M, 3) are appended to
        ``keypoints`` when given."""
        t0 = time.perf_counter()
        R, t = self.skeleton.frame_placements_batch(Q, self._fids)
        if keypoints is not None:
            keypoints.append(t[:, self._n_limb_frames:])
        Rl, tl = R[:, self._limb_frame], t[:, self._limb_frame]
        A = np.einsum("nlij,lj->nli", Rl, self._start) + tl
        B = np.einsum("nlij,lj->nli", Rl, self._end) + tl
        t_kin = time.perf_counter() - t0
        proj = self.projector
        uv, depth, valid = proj.project(A, B, self._radii)
        if len(self._box):
            bi = self._box
            Rb, tb = Rl[:, bi], tl[:, bi]
            Cb = np.einsum("nlij,lj->nli", Rb, self._box_c) + tb
            Axb = np.einsum("nlij,ljk->nlik", Rb, self._box_R)
            uvb, db, vb = proj.box_outlines(Cb, Axb, self._box_half, rounding=self.params.box_rounding,
                                            n_points=proj.n_points)
            uv = pad_polygons(uv, uvb.shape[2]).copy()
            uv[:, bi] = uvb
            depth[:, bi] = db
            valid[:, bi] = vb
        cam = self.work_camera
        d = cam.project(B) - cam.project(A)
        axis = np.arctan2(d[..., 1], d[..., 0])
        return uv, depth, valid, axis, t_kin

    # ------------------------------------------------------------------ construction from a clip
    @classmethod
    def from_clip(cls, clip_dir: str | Path, *, params: LikelihoodParams | None = None) -> ObservationModel:
        """Model of a clip folder: scene.json camera, init.json pose, first frame, background.png
        (or the per-pixel median of the video when absent)."""
        from ..exceptions import ClipError
        from ..io import load_clip

        clip = load_clip(clip_dir)
        skeleton = clip.skeleton()
        from ..initpose import initial_pose

        q0 = initial_pose(skeleton, clip.require_init(), str(clip.init_path or Path(clip.folder) / "init.json"))
        with clip.frames() as reader:
            first = next((img for _, img in reader), None)
        if first is None:
            raise ClipError(f"{clip.video}: the video has no frames")
        background = clip.background_or_estimate()
        return cls(skeleton, clip.camera, first, q0, background=background, params=params)

    # ------------------------------------------------------------------ frames
    def _downscale(self, image: np.ndarray, what: str) -> np.ndarray:
        a = np.asarray(image)
        if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
            raise ShapeError(f"{what} must be an (H, W, 3) uint8 BGR array, got {a.shape} {a.dtype}")
        if a.shape[:2] != (self.camera.height, self.camera.width):
            raise ShapeError(f"{what} is {a.shape[1]}x{a.shape[0]} but the camera is "
                             f"{self.camera.width}x{self.camera.height}")
        w, h = self.work_camera.width, self.work_camera.height
        if (w, h) == (a.shape[1], a.shape[0]):
            return np.ascontiguousarray(a)
        return cv2.resize(a, (w, h), interpolation=cv2.INTER_AREA)

    def prepare(self, image: np.ndarray | PreparedFrame, keypoints: FrameKeypoints | None = None, *,
                foreground: np.ndarray | None = None, ignore: np.ndarray | None = None,
                person: np.ndarray | None = None) -> PreparedFrame:
        """Preprocess a frame once: downscale, colour and texture codes, foreground mask.

        ``keypoints``: the frame's detections (:meth:`KeypointEvidence.frame`), scored when the model
        has a :class:`KeypointEvidence`. ``foreground``: a person mask (bool, any size: resized to the
        working resolution) used instead of background subtraction; ``ignore``: pixels (bool, any size)
        the silhouette terms leave out (foreground the model cannot explain); ``person``: where the person
        may be (bool, any size): foreground blobs that do not reach it (a bystander, a thing moving in the
        background) are left out too."""
        if isinstance(image, PreparedFrame):
            wc = self.work_camera
            hp, wp = image.foreground.shape
            if (hp, wp) != (wc.height, wc.width):
                raise ShapeError(f"prepared frame is {wp}x{hp}, this model works at {wc.width}x{wc.height} "
                                 "(prepared by another model?)")
            return image
        p = self.params
        small = self._downscale(image, "image")
        cc = colour_codes(small, p.colour_grid, dark_value=p.dark_value)
        tc = texture_codes(small, p.texture_grid, magnitude_scale=p.texture_scale)
        if foreground is not None:
            fg = self._mask(foreground, "foreground")
        elif self._bg_small is not None:
            fg = foreground_mask(small, self._bg_small, p.fg_threshold, open_px=p.fg_open_px,
                                 gain_compensation=p.fg_gain_compensation)
        else:
            fg = np.zeros(small.shape[:2], dtype=bool)
        fg_code = fg.astype(np.int32)
        ign = None if ignore is None else self._mask(ignore, "ignore")
        if person is not None and fg.any():
            n_cc, lab = cv2.connectedComponents(fg.astype(np.uint8), connectivity=8)
            keep = np.zeros(n_cc, dtype=bool)
            keep[np.unique(lab[self._mask(person, "person") & fg])] = True
            keep[0] = False
            away = fg & ~keep[lab]
            ign = away if ign is None else ign | away
        if ign is not None:
            fg_code[ign] = 2
            fg = fg & ~ign
        codes = np.stack([cc.ravel(), tc.ravel() + self.n_colour,
                          fg_code.ravel() + self.n_colour + self.n_texture]).astype(np.int32)
        return PreparedFrame(small, codes, fg, int(fg.sum()), keypoints,
                             foreground is not None or self._bg_small is not None, ign)

    def _mask(self, mask: np.ndarray, what: str) -> np.ndarray:
        """A bool mask (any size) at the working resolution."""
        m = np.asarray(mask)
        if m.ndim != 2:
            raise ShapeError(f"{what} mask must be a 2-D (h, w) array, got shape {m.shape}")
        w, h = self.work_camera.width, self.work_camera.height
        if m.shape != (h, w):
            m = cv2.resize(m.astype(np.uint8) * 255, (w, h), interpolation=cv2.INTER_AREA) >= 128
        return m.astype(bool)

    # ------------------------------------------------------------------ scoring
    def _check_Q(self, Q: np.ndarray) -> np.ndarray:
        Q = np.asarray(Q, dtype=float)
        if Q.ndim == 1:
            Q = Q[None]
        if Q.ndim != 2 or Q.shape[1] != self.skeleton.nq:
            raise ShapeError(f"Q must have shape (N, {self.skeleton.nq}), got {Q.shape}")
        if not np.all(np.isfinite(Q)):
            bad = np.flatnonzero(~np.all(np.isfinite(Q), axis=1))[:5].tolist()
            raise InvalidParameter(f"Q has non-finite values in rows {bad}")
        return Q

    def _tick(self, key: str, t0: float) -> float:
        t1 = time.perf_counter()
        self.timings[key] = self.timings.get(key, 0.0) + (t1 - t0)
        return t1

    def _observe(self, frame: PreparedFrame, Q: np.ndarray) -> _Observed:
        L, T = self.n_limbs, self._n_codes
        Cc, Ct = self.n_colour, self.n_texture
        N = len(Q)
        h, w = self.work_camera.height, self.work_camera.width
        counts = np.empty((N, L, T), dtype=np.int64)
        area = np.empty((N, L))
        outside = np.empty((N, L))
        axis = np.empty((N, L))
        chunk = int(self.params.chunk)
        codes = frame.codes.reshape(3, h, w)
        kps: list[np.ndarray] | None = [] if self.keypoints is not None and frame.keypoints is not None else None
        for s in range(0, N, chunk):
            t0 = time.perf_counter()
            Qc = Q[s:s + chunk]
            n = len(Qc)
            uv, depth, valid, axis_c, t_kin = self._outlines(Qc, kps)
            self.timings["kinematics"] = self.timings.get("kinematics", 0.0) + t_kin
            t0 += t_kin
            area[s:s + n] = np.where(valid, self.projector.expected_pixels(uv), 0.0)
            outside[s:s + n] = self.projector.outside_fraction(uv, valid)
            axis[s:s + n] = axis_c
            # paint only the bounding box of this chunk's outlines (within the image)
            if valid.any():
                pts = uv[valid]
                x0, y0 = np.maximum(np.floor(pts.min(axis=(0, 1))).astype(int), 0)
                x1 = min(int(np.ceil(pts[..., 0].max())) + 1, w)
                y1 = min(int(np.ceil(pts[..., 1].max())) + 1, h)
            else:
                x0 = y0 = x1 = y1 = 0
            if x1 <= x0 or y1 <= y0:
                counts[s:s + n] = 0
                t0 = self._tick("projection", t0)
                continue
            labels = self.projector.paint(uv, depth, valid, origin=(x0, y0), size=(x1 - x0, y1 - y0))
            t0 = self._tick("projection", t0)
            # one bincount for all histograms of the chunk: bin = ((particle (L+1) + label) T + code)
            crop = codes[:, y0:y1, x0:x1].reshape(3, -1)
            lab = labels.reshape(n, -1).astype(np.int32) * T
            lab += (np.arange(n, dtype=np.int32) * ((L + 1) * T))[:, None]
            idx = lab[:, None, :] + crop[None]
            c = np.bincount(idx.ravel(), minlength=n * (L + 1) * T).reshape(n, L + 1, T)
            counts[s:s + n] = c[:, 1:]
            self._tick("histograms", t0)
        t0 = time.perf_counter()
        texture = rotate_sectors(counts[..., Cc:Cc + Ct], self.params.texture_grid, 2.0 * axis)
        self._tick("histograms", t0)
        return _Observed(counts[..., :Cc], texture, counts[..., Cc + Ct + 1].astype(float),
                         counts[..., :Cc].sum(axis=-1).astype(float), area, outside,
                         np.concatenate(kps) if kps else None, counts[..., Cc + Ct + 2].astype(float))

    def _model_from(self, obs: _Observed) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = obs.n[0]
        ok = n >= self.params.min_model_pixels
        hc = obs.colour[0].astype(float)
        ht = obs.texture[0].astype(float)
        if not ok.any():
            raise InvalidParameter("reference frame: no limb is visible at reference_q (check the camera, "
                                   "the initial pose and the image)")
        body_c = hc[ok].sum(axis=0)
        body_t = ht[ok].sum(axis=0)
        hc[~ok] = body_c
        ht[~ok] = body_t
        return (hc / hc.sum(axis=1, keepdims=True), ht / ht.sum(axis=1, keepdims=True), ok)

    def _emd(self, counts: np.ndarray, n: np.ndarray, model: np.ndarray, sliced: SlicedEMD,
             grid: PolarGrid) -> np.ndarray:
        has = n > 0
        p = np.where(has[..., None], counts / np.maximum(n, 1)[..., None], model[None])
        if self.params.distance == "marginal":
            return polar_marginal_emd(p, model[None], grid.n_sectors, grid.ring_radii)
        points = grid.centres
        if self.params.distance == "sliced":
            out = np.empty(n.shape)
            step = 128  # bounds the (rows, L, K, C) temporaries (cache-sized)
            for s in range(0, len(p), step):
                out[s:s + step] = sliced(p[s:s + step], model[None], normalised=True)
            return out
        span = np.max(np.linalg.norm(points[:, None] - points[None], axis=-1))
        d = np.zeros(n.shape)
        for i, j in zip(*np.nonzero(has), strict=True):
            d[i, j] = emd_exact(p[i, j], model[j], points) / span
        return d

    def distances(self, image: np.ndarray | PreparedFrame, Q: np.ndarray) -> dict[str, np.ndarray]:
        """Per-limb distances in [0, 1] of configurations Q (N, nq) (or (nq,)).

        Returns dict: "colour", "texture", "background" (N, L) (after the occlusion / border mixing
        of the module docstring), "missed" d_M (N,), "silhouette" d_S (N,), the raw "visible"
        v_l, "outside" o_l (N, L), and "keypoints" (N,): -log p_K of the frame's detections [nats]
        (:mod:`.keypoints`; 0 without detections).
        """
        frame = self.prepare(image)
        Q = self._check_Q(Q)
        obs = self._observe(frame, Q)
        t0 = time.perf_counter()
        p = self.params
        n = obs.n
        vis = np.clip(n / np.maximum(obs.area * (1.0 - obs.outside), 1.0), 0.0, 1.0)
        o = obs.outside
        dc = self._emd(obs.colour, n, self.model_colour, self._sliced_c, p.colour_grid)
        dt = self._emd(obs.texture, n, self.model_texture, self._sliced_t, p.texture_grid)
        if p.occluded_distance is None:
            wv = vis * (1 - o) * (n > 0)
            sw = np.maximum(wv.sum(axis=1, keepdims=True), 1e-9)
            occ_c = np.where(sw > 1e-6, (wv * dc).sum(axis=1, keepdims=True) / sw, 1.0)
            occ_t = np.where(sw > 1e-6, (wv * dt).sum(axis=1, keepdims=True) / sw, 1.0)
        else:
            occ_c = occ_t = p.occluded_distance
        out = {
            "colour": o + (1 - o) * (vis * dc + (1 - vis) * occ_c),
            "texture": o + (1 - o) * (vis * dt + (1 - vis) * occ_t),
            "visible": vis,
            "outside": o,
        }
        if frame.has_mask:
            n_s = n - obs.ignored if obs.ignored is not None else n  # the limb's pixels the silhouette counts
            d_b = np.where(n_s > 0, 1.0 - obs.fg / np.maximum(n_s, 1.0), 0.0)
            out["background"] = o + (1 - o) * vis * d_b
            nf = frame.n_foreground
            out["missed"] = np.clip((nf - obs.fg.sum(axis=1)) / max(nf, 1), 0.0, 1.0)
            fg_in = obs.fg.sum(axis=1)
            model_px = n_s.sum(axis=1)
            out["silhouette"] = np.clip((model_px - fg_in + nf - fg_in) / np.maximum(model_px + nf, 1.0),
                                        0.0, 1.0)
        else:
            out["background"] = np.zeros_like(dc)
            out["missed"] = np.zeros(len(Q))
            out["silhouette"] = np.zeros(len(Q))
        if obs.keypoints is not None:
            out["keypoints"] = self.keypoints.cost(frame.keypoints, obs.keypoints)  # type: ignore[union-attr]
        else:
            out["keypoints"] = np.zeros(len(Q))
        self._tick("distances", t0)
        return out

    def terms(self, image: np.ndarray | PreparedFrame, Q: np.ndarray) -> dict[str, np.ndarray]:
        """Each term's log-likelihood contribution (N,): "colour" = -k α_C Σ_l d_C², "texture",
        "background" = -k (α_B Σ_l d_B² + α_M d_M² + α_S d_S), "keypoints" = -k (-log p_K) (k =
        ``params.scale``). Their sum is :meth:`log_likelihood`."""
        d = self.distances(image, Q)
        p = self.params
        k = p.scale
        return {
            "colour": -k * p.alpha_colour * np.sum(d["colour"] ** 2, axis=1),
            "texture": -k * p.alpha_texture * np.sum(d["texture"] ** 2, axis=1),
            "background": -k * (p.alpha_background * np.sum(d["background"] ** 2, axis=1)
                                + p.alpha_missed * d["missed"] ** 2 + p.alpha_silhouette * d["silhouette"]),
            "keypoints": -k * d["keypoints"],
        }

    def log_likelihood(self, image: np.ndarray | PreparedFrame, Q: np.ndarray) -> np.ndarray:
        """log p(I | q) up to a constant, (N,) for Q (N, nq) (or (1,) for (nq,)); finite for any finite Q.

        ``image`` is a BGR frame at the camera's size or a :class:`PreparedFrame` from :meth:`prepare`.
        """
        t = self.terms(image, Q)
        return t["colour"] + t["texture"] + t["background"] + t["keypoints"]

    def silhouette(self, q: np.ndarray) -> np.ndarray:
        """(h, w) bool mask, at the working resolution, of the pixels some limb covers at pose q (nq,)."""
        q = self.skeleton.check_q(q, "q")
        uv, depth, valid, _, _ = self._outlines(q[None])
        return self.projector.paint(uv, depth, valid)[0] > 0

    # ------------------------------------------------------------------ detection (data-driven proposals)
    def colour_blobs(self, image: np.ndarray | PreparedFrame, limbs: list[int] | np.ndarray, *,
                     max_blobs: int = 4, min_ratio: float = 2.0,
                     min_pixels: int = 2) -> tuple[np.ndarray, np.ndarray]:
        """Image regions whose colour looks like the given limbs' model (e.g. the hands' skin).

        Per foreground pixel, the ratio r = p(colour | limbs' model histograms) / p(colour | all
        foreground pixels of this frame); pixels with r >= ``min_ratio`` are grouped into
        8-connected blobs of at least ``min_pixels`` pixels (working resolution), scored by the sum
        of r. Without a background model every pixel counts as foreground.

        Returns (uv (k, 2) blob centroids [px, full-resolution image], score (k,)), best first,
        k <= ``max_blobs`` (possibly 0).
        """
        frame = self.prepare(image)
        idx = np.asarray(limbs, dtype=int).ravel()
        if idx.size == 0 or idx.min() < 0 or idx.max() >= self.n_limbs:
            raise InvalidParameter(f"limb indices must be in [0, {self.n_limbs}), got {idx.tolist()}")
        h, w = frame.foreground.shape
        cc = frame.codes[0]
        fg = frame.foreground.ravel() if frame.n_foreground > 0 else np.ones(h * w, dtype=bool)
        p_fg = np.bincount(cc[fg], minlength=self.n_colour).astype(float)
        p_fg /= max(p_fg.sum(), 1.0)
        p_limb = self.model_colour[idx].mean(axis=0)
        ratio = p_limb / np.maximum(p_fg, 1e-3)
        r = np.where(fg, ratio[cc], 0.0).reshape(h, w)
        mask = (r >= min_ratio).astype(np.uint8)
        n, lab, stats, cent = cv2.connectedComponentsWithStats(mask, connectivity=8)
        if n <= 1:
            return np.zeros((0, 2)), np.zeros(0)
        score = np.bincount(lab.ravel(), weights=r.ravel(), minlength=n)[1:]
        ok = stats[1:, cv2.CC_STAT_AREA] >= min_pixels
        order = [i for i in np.argsort(-score) if ok[i]][:max_blobs]
        f = self.camera.width / self.work_camera.width  # working -> full-resolution pixels
        uv = (cent[1:][order] + 0.5) * f - 0.5
        return uv.reshape(-1, 2), score[order]

    # ------------------------------------------------------------------ model update
    def update_model(self, image: np.ndarray | PreparedFrame, q: np.ndarray, rate: float = 0.05,
                     *, min_visible: float = 0.5) -> None:
        """Blend the histograms observed at pose q into the model: m <- (1 - rate) m + rate h.

        Only limbs at least ``min_visible`` visible, inside the image and with
        ``min_model_pixels`` pixels are updated.
        """
        if not 0.0 <= rate <= 1.0:
            raise InvalidParameter(f"update rate must be in [0, 1], got {rate}")
        frame = self.prepare(image)
        q = self.skeleton.check_q(q, "q")
        obs = self._observe(frame, q[None])
        n = obs.n[0]
        vis = n / np.maximum(obs.area[0] * (1.0 - obs.outside[0]), 1.0)
        ok = (n >= self.params.min_model_pixels) & (vis >= min_visible) & (obs.outside[0] == 0)
        if not ok.any():
            return
        hc = obs.colour[0][ok] / n[ok][:, None]
        ht = obs.texture[0][ok] / n[ok][:, None]
        mc, mt = self.model_colour.copy(), self.model_texture.copy()
        mc[ok] = (1 - rate) * mc[ok] + rate * hc
        mt[ok] = (1 - rate) * mt[ok] + rate * ht
        self.model_colour, self.model_texture = mc, mt
        self.limb_has_model = self.limb_has_model | ok
