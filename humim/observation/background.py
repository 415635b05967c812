"""Background subtraction: a foreground mask from |frame - background|.

The mask is computed at the working resolution (after area averaging, which suppresses sensor and
compression noise). A pixel is foreground when the largest absolute difference over the three
BGR channels exceeds ``threshold`` (0-255 levels). With gain compensation (default) the
background is first scaled per channel by the median ratio frame / background over the image
(most pixels are background, so this is the global illumination or exposure change; clipped to
GAIN_RANGE, [0.25, 4]), so slow light drift, webcam auto-exposure and a background.png taken at
another exposure do not turn the whole frame into foreground (``benchmarks/image_conditions.py``:
with [0.5, 2], a background.png 2.5x darker than the video made 8 body areas of false foreground,
and 122 instead of 74 mm). When a clip has no ``background.png``, the background is the per-pixel
median of (a subsample of) the video's frames; where the person does not move during the video (a seated
patient's trunk and head) that median shows the person, not the scene, and
:func:`complete_background` fills those pixels in from the scene around them.
"""

from __future__ import annotations

from collections.abc import Iterable

import cv2
import numpy as np

from ..exceptions import InvalidParameter, ShapeError

#: Range of the per-channel gain frame / background that gain compensation applies [1].
GAIN_RANGE = (0.25, 4.0)


def foreground_mask(image: np.ndarray, background: np.ndarray, threshold: float = 25.0,
                    *, open_px: int = 0, gain_compensation: bool = True) -> np.ndarray:
    """Boolean (H, W) foreground mask of a BGR uint8 image against a background of the same size.

    Args:
        image, background: (H, W, 3) uint8 BGR.
        threshold: max-over-channels absolute difference (0-255) above which a pixel is foreground.
        open_px: if > 0, a morphological opening with a (2 open_px + 1)² square removes specks.
        gain_compensation: scale the background by the per-channel median ratio first.
    """
    a = np.asarray(image)
    b = np.asarray(background)
    if a.shape != b.shape or a.ndim != 3 or a.shape[2] != 3:
        raise ShapeError(f"image {a.shape} and background {b.shape} must be equal (H, W, 3) arrays")
    if threshold < 0:
        raise InvalidParameter(f"foreground threshold must be >= 0, got {threshold}")
    if gain_compensation:
        af = a.reshape(-1, 3).astype(np.float32)
        bf = b.reshape(-1, 3).astype(np.float32)
        gain = np.clip(np.median((af + 1.0) / (bf + 1.0), axis=0), GAIN_RANGE[0], GAIN_RANGE[1])
        if np.any(np.abs(gain - 1.0) > 1e-3):
            b = np.clip(b.astype(np.float32) * gain + 0.5, 0, 255).astype(np.uint8)
    diff = cv2.absdiff(a, b).max(axis=2)
    mask = diff > threshold
    if open_px > 0:
        k = np.ones((2 * open_px + 1, 2 * open_px + 1), np.uint8)
        mask = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, k).astype(bool)
    return mask


def median_background(frames: Iterable[np.ndarray], max_frames: int = 60) -> np.ndarray:
    """Per-pixel median (uint8 BGR) of up to ``max_frames`` frames (every frame of a short clip;
    for longer iterables the first ``max_frames`` are used)."""
    stack = []
    for f in frames:
        stack.append(np.asarray(f))
        if len(stack) >= max_frames:
            break
    if not stack:
        raise InvalidParameter("median_background: no frames")
    shapes = {s.shape for s in stack}
    if len(shapes) != 1:
        raise ShapeError(f"median_background: frames differ in shape: {sorted(shapes)}")
    return np.median(np.stack(stack), axis=0).round().astype(np.uint8)


def complete_background(median: np.ndarray, first: np.ndarray, person: np.ndarray, threshold: float = 25.0,
                        *, radius: int = 5) -> tuple[np.ndarray, float]:
    """Fill in the part of a median background that shows a person who never moved off it.

    ``person`` (H, W) bool: where the person may be in the first frame (e.g. the initial pose's
    silhouette, dilated to allow for an inexact pose). There, a median pixel that matches the first
    frame (max-over-channels difference <= ``threshold``, 0-255) shows the person; those pixels are
    inpainted (``cv2.inpaint``, Telea, ``radius`` px) from the scene around them. Elsewhere in the
    person's region the person moved away at some point, and the median there is the scene.

    Returns the completed background (H, W, 3) uint8 BGR and the fraction of the image filled in.
    """
    m = np.asarray(median)
    f = np.asarray(first)
    pm = np.asarray(person, dtype=bool)
    if m.shape != f.shape or m.ndim != 3 or m.shape[2] != 3 or pm.shape != m.shape[:2]:
        raise ShapeError(f"median {m.shape}, first frame {f.shape} must be equal (H, W, 3) arrays and the person "
                         f"mask {pm.shape} (H, W)")
    unknown = pm & (cv2.absdiff(m, f).max(axis=2) <= threshold)
    if not unknown.any():
        return m.copy(), 0.0
    filled = cv2.inpaint(np.ascontiguousarray(m, dtype=np.uint8), unknown.astype(np.uint8), int(radius),
                         cv2.INPAINT_TELEA)
    return filled, float(unknown.mean())


#: A background.png shifted by less than this from the video is left as it is [px].
MIN_ALIGN_SHIFT = 1.0
#: Least phase-correlation peak for a shift to be trusted: textured synthetic rooms give 0.47-0.49, a
#: plain noisy wall (no evidence of a shift) 0.01 with a random shift.
MIN_ALIGN_RESPONSE = 0.1


def align_background(background: np.ndarray, first: np.ndarray, person: np.ndarray | None = None,
                     *, max_shift: float = 0.05) -> tuple[np.ndarray, tuple[float, float]]:
    """``background`` translated onto ``first`` when the camera moved a little between the two.

    A background.png taken from a camera nudged by a few pixels turns every edge of the scene into
    foreground (``benchmarks/image_conditions.py``: 6 px gave 98 instead of 70 mm). The shift is
    found by phase correlation of the two grey images (Hanning-windowed; pixels where ``person``
    (H, W) bool may be are replaced by the background's own, so that the person does not pull the
    estimate), and applied when it is at least MIN_ALIGN_SHIFT px and at most ``max_shift`` of the
    image width, and the correlation peak is at least MIN_ALIGN_RESPONSE (a textureless scene
    shows no shift). Returns the (possibly translated) background (H, W, 3) uint8 and the shift
    (dx, dy) [px] applied ((0, 0) when none).
    """
    b = np.asarray(background)
    f = np.asarray(first)
    if b.shape != f.shape or b.ndim != 3 or b.shape[2] != 3:
        raise ShapeError(f"background {b.shape} and first frame {f.shape} must be equal (H, W, 3) arrays")
    gb = cv2.cvtColor(b, cv2.COLOR_BGR2GRAY).astype(np.float32)
    gf = cv2.cvtColor(f, cv2.COLOR_BGR2GRAY).astype(np.float32)
    if person is not None:
        gf = np.where(np.asarray(person, dtype=bool), gb, gf)
    H, W = gb.shape
    win = cv2.createHanningWindow((W, H), cv2.CV_32F)
    (dx, dy), response = cv2.phaseCorrelate(gb, gf, win)  # gf(x) ~ gb(x - (dx, dy))
    if response < MIN_ALIGN_RESPONSE or not (MIN_ALIGN_SHIFT <= float(np.hypot(dx, dy)) <= max_shift * W):
        return b, (0.0, 0.0)
    M = np.float32([[1, 0, dx], [0, 1, dy]])
    return cv2.warpAffine(b, M, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE), (float(dx), float(dy))
