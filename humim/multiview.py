"""Several calibrated views of one person (and depth): their observation models summed, their detections
triangulated.

One camera leaves depth open; a second one, or a depth camera, closes it. Each view v has its own
:class:`~humim.observation.ObservationModel` (its camera, background, appearance models learned in its first
frame, its 2-D keypoint term) and optionally a :class:`~humim.observation.depth.DepthTerm`; the views are
synchronised, so the same configurations Q are scored by every one and

    log p(I_1, ..., I_V, D | q) = Σ_v log p(I_v | q) + Σ_v -(-log p_D(D_v | q))

(the views' images are independent given the pose). The cost is the sum of the views' costs: V views cost
V times one view's likelihood (``benchmarks/views.py`` measures it).

With 2-D detections in two or more views, the model keypoints (head, hands, elbows, ...) are triangulated
(:func:`triangulate_keypoints`: linear DLT in undistorted coordinates, each view's left/right reading the one
the geometry agrees with), and with a depth camera they are read off its image
(:func:`humim.observation.depth.points_from_depth`): :class:`Points3D`, which the end-effector tracker's
data-driven jumps go to directly (a hand's 3-D position, not only its camera ray).
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .camera import Camera
from .exceptions import InvalidParameter, ShapeError
from .observation import FrameKeypoints, ObservationModel, PreparedFrame
from .observation.depth import DepthTerm, check_depth, keypoint_depth_offsets, points_from_depth

#: A triangulated keypoint whose reprojection is farther than this many of its views' σ from a detection is
#: dropped (a detector wrong in one view; two views cannot say which).
GATE_SIGMA = 3.0
#: ... and never nearer than this [px] (σ of a small, far person is a few px; detectors are off by more).
GATE_MIN_PX = 12.0
#: Colour blobs of two views are the same thing when they triangulate to a point reprojecting within this
#: fraction of the image width in both (blob centroids: the working resolution's pixels, and a hand's visible
#: skin is not the same region in two views).
BLOB_GATE = 0.03


@dataclass(frozen=True)
class Points3D:
    """Model keypoints located in 3-D in one frame.

    Attributes:
        points: (M, 3) world positions [m] of the :class:`~humim.observation.KeypointEvidence` model keypoints
            (the reference view's ``model_names`` order), NaN where unknown.
        weight: (M,) confidence in [0, 1], 0 where unknown.
        residual: (M,) largest reprojection error over the views used [px] (0 for depth readings).
        source: ``"triangulation"`` or ``"depth"``.
    """

    points: np.ndarray
    weight: np.ndarray
    residual: np.ndarray
    source: str = "triangulation"

    @property
    def n_located(self) -> int:
        """Keypoints located in this frame."""
        return int(np.count_nonzero(self.weight))


def triangulate(cameras: Sequence[Camera], uv: np.ndarray, weight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Weighted linear triangulation (DLT on undistorted normalised coordinates) of M points seen by V cameras.

    Args:
        cameras: the V cameras.
        uv: (V, M, 2) pixels [px] (anything where the weight is 0).
        weight: (V, M) per view and point; a point with fewer than two views of weight > 0 is not triangulated.

    Returns:
        (X (M, 3) world [m], NaN where not triangulated; residual (V, M) reprojection error [px], NaN where the
        view does not see the point).
    """
    uv = np.asarray(uv, dtype=float)
    w = np.asarray(weight, dtype=float)
    V = len(cameras)
    if uv.ndim != 3 or uv.shape[0] != V or uv.shape[2] != 2 or w.shape != uv.shape[:2]:
        raise ShapeError(f"triangulate: uv must be ({V}, M, 2) and weight ({V}, M), got {uv.shape}, {w.shape}")
    M = uv.shape[1]
    w = np.where(np.isfinite(uv).all(axis=-1) & np.isfinite(w) & (w > 0), w, 0.0)
    A = np.zeros((M, 2 * V, 4))
    for v, cam in enumerate(cameras):
        if not w[v].any():
            continue
        xy = np.zeros((M, 2))
        ok = w[v] > 0
        xy[ok] = cam.undistort_pixels(uv[v, ok])
        P = np.c_[cam.R, cam.t]  # (3, 4)
        A[:, 2 * v] = w[v, :, None] * (xy[:, :1] * P[2] - P[0])
        A[:, 2 * v + 1] = w[v, :, None] * (xy[:, 1:] * P[2] - P[1])
    n_views = (w > 0).sum(axis=0)
    X = np.full((M, 3), np.nan)
    ok = n_views >= 2
    if ok.any():
        _, _, Vt = np.linalg.svd(A[ok])
        h = Vt[:, -1]
        good = np.abs(h[:, 3]) > 1e-12
        pts = np.full((int(ok.sum()), 3), np.nan)
        pts[good] = h[good, :3] / h[good, 3:]
        X[ok] = pts
    res = np.full((V, M), np.nan)
    for v, cam in enumerate(cameras):
        seen = (w[v] > 0) & np.isfinite(X).all(axis=1)
        if seen.any():
            front = cam.depth(X[seen]) > 0
            r = np.linalg.norm(cam.project(X[seen]) - uv[v, seen], axis=1)
            res[v, seen] = np.where(front, r, np.inf)
    return X, res


def triangulate_keypoints(cameras: Sequence[Camera], frames: Sequence[FrameKeypoints | None]) -> Points3D | None:
    """The model keypoints of one frame triangulated from every view's matched detections.

    Detectors swap left and right now and then (:class:`~humim.observation.FrameKeypoints` holds both
    readings); the first view is taken as read (its swaps are repaired beforehand) and each other view as read
    or exchanged, whichever reprojects better (a robust sum over keypoints). A keypoint whose reprojection is
    off by more than :data:`GATE_SIGMA` of a view's σ (at least :data:`GATE_MIN_PX`) in some view is
    triangulated again from the views that agree with the best pair of views (the most views within the
    gate, then the least reprojection error: a RANSAC over pairs), and dropped when no two views agree.
    Returns None with fewer than two views' detections.
    """
    V = len(cameras)
    if len(frames) != V:
        raise ShapeError(f"triangulate_keypoints: {V} cameras but {len(frames)} frames of keypoints")
    have = [f is not None and (f.weight.any() or f.weight_swapped.any()) for f in frames]
    if sum(have) < 2:
        return None
    M = len(next(f for f in frames if f is not None).weight)
    gate = np.array([max(GATE_MIN_PX, GATE_SIGMA * f.sigma) if f is not None else 0.0 for f in frames])

    def readings(flips: Sequence[bool]) -> tuple[np.ndarray, np.ndarray]:
        uv = np.zeros((V, M, 2))
        w = np.zeros((V, M))
        for v, f in enumerate(frames):
            if f is None:
                continue
            uv[v], w[v] = (f.uv_swapped, f.weight_swapped) if flips[v] else (f.uv, f.weight)
        return uv, w

    best: tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
    others = [v for v in range(1, V) if have[v]]
    for combo in itertools.product((False, True), repeat=len(others)):
        flips = [False] * V
        for v, f in zip(others, combo, strict=True):
            flips[v] = f
        uv, w = readings(flips)
        X, res = triangulate(cameras, uv, w)
        r = np.where(np.isfinite(res), res, 0.0) / np.maximum(gate, 1e-9)[:, None]
        score = float(np.sum(w * np.log1p(r * r)))
        if best is None or score < best[0]:
            best = (score, X, res, uv, w)
    assert best is not None
    _, X, res, uv, w = best
    w = w.copy()
    off = np.isfinite(res) & (res > gate[:, None])
    if V > 2 and off.any():  # a keypoint off in some view: the pair of views most others agree with
        redo = off.any(axis=0) & ((w > 0).sum(axis=0) > 2)
        best_n = np.zeros(M, dtype=int)
        best_r = np.full(M, np.inf)
        best_in = np.zeros((V, M), dtype=bool)
        for i, j in itertools.combinations(range(V), 2):
            wp = np.zeros_like(w)
            wp[[i, j]] = w[[i, j]]
            Xp, _ = triangulate(cameras, uv, wp)
            rp = np.full((V, M), np.inf)
            ok = np.isfinite(Xp).all(axis=1)
            for v, cam in enumerate(cameras):
                sel = ok & (w[v] > 0)
                if sel.any():
                    front = cam.depth(Xp[sel]) > 0
                    rp[v, sel] = np.where(front, np.linalg.norm(cam.project(Xp[sel]) - uv[v, sel], axis=1), np.inf)
            inl = rp <= gate[:, None]
            n = inl.sum(axis=0)
            r = np.where(inl, rp, 0.0).sum(axis=0)
            better = redo & ((n > best_n) | ((n == best_n) & (r < best_r)))
            best_n, best_r = np.where(better, n, best_n), np.where(better, r, best_r)
            best_in[:, better] = inl[:, better]
        w2 = np.where(best_in, w, 0.0)
        X2, res2 = triangulate(cameras, uv, w2)
        X[redo], res[:, redo], w[:, redo] = X2[redo], res2[:, redo], w2[:, redo]
    still = (np.isfinite(res) & (res > gate[:, None])).any(axis=0)
    located = np.isfinite(X).all(axis=1) & ~still & ((w > 0).sum(axis=0) >= 2)
    weight = np.where(located, np.where(w > 0, w, np.inf).min(axis=0), 0.0)
    weight = np.where(np.isfinite(weight), weight, 0.0)
    residual = np.where(located, np.nanmax(np.where(w > 0, res, np.nan), axis=0, initial=0.0), 0.0)
    return Points3D(np.where(located[:, None], X, np.nan), weight, residual, "triangulation")


#: Segments measured from keypoints located in 3-D: segment -> ((a, b), ...) pairs of model keypoints whose
#: distance it scales, ``mid(x, y)`` the midpoint of two (the detectors have no neck: the trunk is measured from
#: the pelvis to the shoulders' midpoint, the neck from there to the head, the shoulder width across).
MEASURED_SEGMENTS: dict[str, tuple[tuple[str, str], ...]] = {
    "trunk": (("pelvis", "mid(left_shoulder,right_shoulder)"),),
    "neck": (("mid(left_shoulder,right_shoulder)", "head"),),
    "shoulder_width": (("left_shoulder", "right_shoulder"),),
    "upper_arm": (("left_shoulder", "left_elbow"), ("right_shoulder", "right_elbow")),
    "forearm": (("left_elbow", "left_wrist"), ("right_elbow", "right_wrist")),
    "hand": (("left_wrist", "left_hand"), ("right_wrist", "right_hand")),
}
#: A segment is measured from at least this many frames.
MIN_BODY_FRAMES = 5


def _point(name: str, get: Any) -> np.ndarray | None:
    if name.startswith("mid("):
        a, b = name[4:-1].split(",")
        pa, pb = get(a), get(b)
        return None if pa is None or pb is None else 0.5 * (pa + pb)
    return get(name)


def measure_body(skeleton: Any, names: Sequence[str], points: Sequence[Points3D | None]) -> tuple[Any, dict]:
    """The body's segment lengths from keypoints located in 3-D over frames (triangulated from several views):
    per segment of :data:`MEASURED_SEGMENTS`, the median over frames of the distance between its keypoints,
    as a factor of the skeleton's own at q = 0 (within :data:`humim.body.FACTOR_RANGE`; a segment seen in fewer
    than :data:`MIN_BODY_FRAMES` frames keeps 1). ``names``: the model keypoints of ``points`` (the
    :class:`~humim.observation.KeypointEvidence` ``model_names``).

    Returns (a :class:`~humim.body.BodyShape` with scale 1 and those length factors, the measured lengths [m]
    and frame counts per segment).
    """
    from .body import FACTOR_RANGE, BodyShape

    kp = skeleton.keypoints
    q = skeleton.clamp(np.zeros(skeleton.nq))
    index = {n: i for i, n in enumerate(names)}

    def model(n: str) -> np.ndarray | None:
        return skeleton.frame_positions(q, [kp[n]])[0] if n in kp else None

    lengths: dict[str, float] = {}
    notes: dict[str, Any] = {}
    for seg, pairs in MEASURED_SEGMENTS.items():
        meas, ref = [], []
        for a, b in pairs:
            ma, mb = _point(a, model), _point(b, model)
            if ma is None or mb is None:
                continue
            ref.append(float(np.linalg.norm(mb - ma)))
            for p in points:
                if p is None:
                    continue

                def got(n: str, p: Points3D = p) -> np.ndarray | None:
                    i = index.get(n)
                    return p.points[i] if i is not None and p.weight[i] > 0 else None

                pa, pb = _point(a, got), _point(b, got)
                if pa is not None and pb is not None:
                    meas.append(float(np.linalg.norm(pb - pa)))
        if ref and len(meas) >= MIN_BODY_FRAMES and np.mean(ref) > 1e-6:
            m = float(np.median(meas))
            lengths[seg] = float(np.clip(m / float(np.mean(ref)), *FACTOR_RANGE))
            notes[seg] = {"measured_m": round(m, 4), "frames": len(meas)}
    return BodyShape(1.0, lengths, {}), notes


@dataclass(frozen=True)
class MultiFrame:
    """One instant seen by every view, prepared for scoring many configurations.

    Attributes:
        views: each view's :class:`~humim.observation.PreparedFrame` (the first is the reference view's).
        depth: each view's depth image (H, W) [m, 0 = no reading] or None.
        points3d: the model keypoints located in 3-D this frame (triangulated, or from depth), or None.
    """

    views: tuple[PreparedFrame, ...]
    depth: tuple[np.ndarray | None, ...] = field(default=(), repr=False)
    points3d: Points3D | None = None

    @property
    def keypoints(self) -> FrameKeypoints | None:
        """The reference view's detections (the tracker's jumps to camera rays use them)."""
        return self.views[0].keypoints

    @property
    def foreground(self) -> np.ndarray:
        """The reference view's foreground mask."""
        return self.views[0].foreground


class MultiViewObservation:
    """p(I_1..I_V, D | q) of synchronised views: one :class:`~humim.observation.ObservationModel` per view
    (the first is the reference view, whose camera the tracker's state lives in), optional depth terms.

    Offers what the trackers use of an observation model (``prepare``, ``log_likelihood``, ``colour_blobs``,
    ``keypoints``), and ``distances`` / ``terms`` summed (``silhouette``: the views' mean 1 - Dice).

    Args:
        models: the views' observation models (same skeleton).
        depth: per view a :class:`~humim.observation.depth.DepthTerm` or None (default: none).
        names: the views' names (for messages and summaries).
    """

    def __init__(self, models: Sequence[ObservationModel], depth: Sequence[DepthTerm | None] | None = None,
                 names: Sequence[str] | None = None) -> None:
        if not models:
            raise InvalidParameter("MultiViewObservation needs at least one view's ObservationModel")
        self.models = list(models)
        V = len(self.models)
        self.depth_terms: list[DepthTerm | None] = list(depth) if depth is not None else [None] * V
        if len(self.depth_terms) != V:
            raise InvalidParameter(f"MultiViewObservation: {V} views but {len(self.depth_terms)} depth terms")
        self.names = list(names) if names is not None else [f"view{v}" for v in range(V)]
        if len(self.names) != V:
            raise InvalidParameter(f"MultiViewObservation: {V} views but {len(self.names)} names")
        nq = {m.skeleton.nq for m in self.models}
        if len(nq) != 1:
            raise InvalidParameter(f"MultiViewObservation: the views' skeletons differ (nq {sorted(nq)})")
        ref = self.models[0]
        self.skeleton = ref.skeleton
        self.camera = ref.camera
        self.params = ref.params
        self.keypoints = ref.keypoints
        self.cameras = [m.camera for m in self.models]
        evidence = [m.keypoints for m in self.models]
        self._offsets = None
        if ref.keypoints is not None:
            self._offsets = keypoint_depth_offsets(ref.skeleton, ref.keypoints.frame_ids)
        self._evidence = evidence
        self._blob_cache: tuple[Any, tuple[np.ndarray, np.ndarray]] = (None, (np.zeros((0, 3)), np.zeros(0)))
        self._offset_cache: dict[tuple[int, ...], float] = {}
        self.timings: dict[str, float] = {}

    @property
    def n_views(self) -> int:
        """Number of views."""
        return len(self.models)

    @property
    def work_camera(self) -> Camera:
        """The reference view's working-resolution camera."""
        return self.models[0].work_camera

    # ------------------------------------------------------------------ frames
    def prepare(self, images: Sequence[np.ndarray] | MultiFrame, keypoints: Sequence[FrameKeypoints | None] |
                None = None, *, masks: Sequence[dict[str, np.ndarray]] | None = None,
                depth: Sequence[np.ndarray | None] | None = None) -> MultiFrame:
        """Prepare one instant: every view's image (BGR, its camera's size), its detections (or None), its
        masks (keyword arguments of :meth:`ObservationModel.prepare`) and its depth image [m] (or None).
        A :class:`MultiFrame` is returned as it is. The keypoints are located in 3-D: triangulated with
        detections in two or more views, else read off the reference view's depth image."""
        if isinstance(images, MultiFrame):
            return images
        V = self.n_views
        if len(images) != V:
            raise ShapeError(f"expected {V} images (views {', '.join(self.names)}), got {len(images)}")
        kps = list(keypoints) if keypoints is not None else [None] * V
        mks = list(masks) if masks is not None else [{} for _ in range(V)]
        dps = list(depth) if depth is not None else [None] * V
        for what, seq in (("keypoints", kps), ("masks", mks), ("depth images", dps)):
            if len(seq) != V:
                raise ShapeError(f"expected {V} {what} (views {', '.join(self.names)}), got {len(seq)}")
        t0 = time.perf_counter()
        views = tuple(m.prepare(img, k, **mk) for m, img, k, mk in zip(self.models, images, kps, mks, strict=True))
        dimg = tuple(None if d is None else check_depth(d, m.camera, f"view {n}: depth image")
                     for m, d, n in zip(self.models, dps, self.names, strict=True))
        t1 = time.perf_counter()
        points = self.locate(kps, dimg)
        self.timings["prepare"] = self.timings.get("prepare", 0.0) + t1 - t0
        self.timings["locate"] = self.timings.get("locate", 0.0) + time.perf_counter() - t1
        return MultiFrame(views, dimg, points)

    def locate(self, keypoints: Sequence[FrameKeypoints | None], depth: Sequence[np.ndarray | None] = ()
               ) -> Points3D | None:
        """The model keypoints in 3-D: triangulated from the views' detections (two or more views with
        detections), else from the reference view's detections and depth image; None when neither."""
        used = [(c, k) for c, k, e in zip(self.cameras, keypoints, self._evidence, strict=True)
                if k is not None and e is not None]
        if len(used) >= 2:
            got = triangulate_keypoints([c for c, _ in used], [k for _, k in used])
            if got is not None:
                return got
        k0 = keypoints[0] if keypoints else None
        d0 = depth[0] if depth else None
        if k0 is not None and d0 is not None and self._offsets is not None:
            pts, w = points_from_depth(self.camera, k0.uv, k0.weight, d0, self._offsets)
            return Points3D(pts, w, np.zeros(len(w)), "depth")
        return None

    # ------------------------------------------------------------------ scoring
    def _frame(self, frame: MultiFrame | Any) -> MultiFrame:
        if not isinstance(frame, MultiFrame):
            raise ShapeError("MultiViewObservation scores MultiFrames (from its prepare), got "
                             f"{type(frame).__name__}")
        if len(frame.views) != self.n_views:
            raise ShapeError(f"frame has {len(frame.views)} views, this model {self.n_views}")
        return frame

    def terms(self, frame: MultiFrame, Q: np.ndarray) -> dict[str, np.ndarray]:
        """Each term's log-likelihood (N,) summed over the views (:meth:`ObservationModel.terms`: "colour",
        "texture", "background", "keypoints"), and "depth" (the depth terms, 0 without)."""
        frame = self._frame(frame)
        out: dict[str, np.ndarray] = {}
        for m, f in zip(self.models, frame.views, strict=True):
            for k, v in m.terms(f, Q).items():
                out[k] = out[k] + v if k in out else v
        out["depth"] = self.depth_log_likelihood(frame, Q)
        return out

    def depth_log_likelihood(self, frame: MultiFrame, Q: np.ndarray) -> np.ndarray:
        """Σ_v log p_D(D_v | q) (N,) [nats, up to a constant]; 0 without depth."""
        t0 = time.perf_counter()
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        total = np.zeros(len(Q))
        for term, d in zip(self.depth_terms, frame.depth or (None,) * self.n_views, strict=True):
            if term is not None and d is not None:
                total -= self.params.scale * term.cost(d, Q)
        self.timings["depth"] = self.timings.get("depth", 0.0) + time.perf_counter() - t0
        return total

    def log_likelihood(self, frame: MultiFrame, Q: np.ndarray) -> np.ndarray:
        """log p(I_1..I_V, D | q) up to a constant (N,) for Q (N, nq) (or (nq,))."""
        frame = self._frame(frame)
        total = sum(m.log_likelihood(f, Q) for m, f in zip(self.models, frame.views, strict=True))
        return total + self.depth_log_likelihood(frame, Q)

    def distances(self, frame: MultiFrame, Q: np.ndarray) -> dict[str, np.ndarray]:
        """The views' :meth:`ObservationModel.distances`: per-limb arrays and "keypoints" summed, "silhouette"
        and "missed" averaged over the views (each in [0, 1])."""
        frame = self._frame(frame)
        per = [m.distances(f, Q) for m, f in zip(self.models, frame.views, strict=True)]
        out: dict[str, np.ndarray] = {}
        for k in per[0]:
            vals = [d[k] for d in per]
            out[k] = np.mean(vals, axis=0) if k in ("silhouette", "missed", "visible", "outside") else np.sum(
                vals, axis=0)
        return out

    def colour_blobs(self, frame: MultiFrame, limbs: list[int] | np.ndarray, **kwargs: Any
                     ) -> tuple[np.ndarray, np.ndarray]:
        """The reference view's :meth:`ObservationModel.colour_blobs` (pixels of its camera)."""
        frame = self._frame(frame)
        return self.models[0].colour_blobs(frame.views[0], limbs, **kwargs)

    def blob_points(self, frame: MultiFrame, limbs: list[int] | np.ndarray, *, max_blobs: int = 6
                    ) -> tuple[np.ndarray, np.ndarray]:
        """3-D points of the views' colour blobs of ``limbs`` (e.g. the hands' skin:
        :meth:`ObservationModel.colour_blobs`): every blob of the reference view paired with every blob of each
        other view and triangulated, kept when it reprojects within :data:`BLOB_GATE` of the image width in
        both and lies in front of both cameras; and with the reference view's depth image, each of its blobs at
        its reading (:func:`points_from_depth`, pushed the limbs' depth inside the body farther).
        Detection-free proposals of where a hand is, in 3-D.

        Returns (points (K, 3) [m, world], scores (K,): the blob's score, or the geometric mean of the two
        blobs'), best first; K = 0 with one view and no depth. Computed once per frame (the last frame's are
        kept).
        """
        frame = self._frame(frame)
        key = (frame, tuple(int(i) for i in np.ravel(limbs)))
        cached = self._blob_cache[0]
        if cached is not None and cached[0] is frame and cached[1] == key[1]:
            return self._blob_cache[1]
        blobs = [m.colour_blobs(f, limbs, max_blobs=max_blobs) for m, f in zip(self.models, frame.views, strict=True)]
        pts, scores = [], []
        (uv0, s0), cam0 = blobs[0], self.cameras[0]
        d0 = frame.depth[0] if frame.depth else None
        if d0 is not None and len(uv0):  # the reference view's depth: each blob at its reading
            off = np.full(len(uv0), self._hand_offset(limbs))
            X, w = points_from_depth(cam0, uv0, np.ones(len(uv0)), d0, off)
            pts.append(X[w > 0])
            scores.append(s0[w > 0])
        for (uv, sc), cam in zip(blobs[1:], self.cameras[1:], strict=True):
            if not len(uv0) or not len(uv):
                continue
            a = np.repeat(np.arange(len(uv0)), len(uv))
            b = np.tile(np.arange(len(uv)), len(uv0))
            X, res = triangulate([cam0, cam], np.stack([uv0[a], uv[b]]), np.ones((2, len(a))))
            gate = BLOB_GATE * np.array([[cam0.width], [cam.width]])
            ok = np.isfinite(X).all(axis=1) & np.all(np.isfinite(res) & (res <= gate), axis=0)
            pts.append(X[ok])
            scores.append(np.sqrt(s0[a[ok]] * sc[b[ok]]))
        P = np.concatenate(pts) if pts else np.zeros((0, 3))
        S = np.concatenate(scores) if scores else np.zeros(0)
        order = np.argsort(-S)
        out = (P[order], S[order])
        self._blob_cache = (key, out)
        return out

    def _hand_offset(self, limbs: list[int] | np.ndarray) -> float:
        """How deep inside the given limbs their frames sit [m] (:func:`keypoint_depth_offsets`, largest)."""
        sk = self.skeleton
        fids = sorted({sk.frame_id(sk.limbs[int(i)].frame) for i in np.ravel(limbs)})
        key = tuple(fids)
        if key not in self._offset_cache:
            self._offset_cache[key] = float(keypoint_depth_offsets(sk, fids).max()) if fids else 0.0
        return self._offset_cache[key]

    def silhouette(self, q: np.ndarray) -> np.ndarray:
        """The reference view's model silhouette at q (working resolution)."""
        return self.models[0].silhouette(q)

    def update_model(self, frame: MultiFrame, q: np.ndarray, rate: float = 0.05, **kwargs: Any) -> None:
        """Every view's :meth:`ObservationModel.update_model`."""
        frame = self._frame(frame)
        for m, f in zip(self.models, frame.views, strict=True):
            m.update_model(f, q, rate, **kwargs)
