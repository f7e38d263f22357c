"""Observed silhouettes: background subtraction in CIELab, clean-up, fast-marching smoothing (6.1).

Conventions
-----------
- Images are ``(H, W, 3)`` sRGB (uint8 or float in [0, 1]) or already CIELab float32 (``lab=True``).
- Masks are ``(H, W)`` bool, ``True`` on the performer.

Background subtraction (:func:`subtract_background`) compares each pixel with the clean plate (or the
temporal median of the frames, :func:`temporal_median`) in CIELab. A pixel is *background* when its
colour difference is below ``threshold``, or when it looks like a shadow or an illumination change:
chroma (``a, b``) nearly unchanged (``|d(a, b)| <= chroma_tolerance``) while the lightness moved by
at most ``shadow_lightness`` darker or ``highlight_lightness`` brighter. Morphological clean-up
(:func:`clean_mask`) opens and closes with a small disc, drops small components and fills holes.
:func:`smooth_silhouette` is the fast-marching outward-then-inward smoothing of fig. 6.2 a-c: the
front moves ``radius`` pixels outward from the noisy silhouette (filling gaps and dents), then
``radius`` pixels back inward from the grown one's outside, which restores the outline where it was
smooth.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.core.errors import InputError
from pipeline.observe.colour import delta_e_lab, rgb_to_lab_fast
from pipeline.observe.distance import inside_distance, outside_distance

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BackgroundConfig:
    """Settings of :func:`subtract_background` (CIELab units).

    Attributes
    ----------
    threshold : Lab distance above which a pixel is foreground (unless a shadow / highlight).
    chroma_tolerance : largest change of ``(a, b)`` a shadow or illumination change may cause.
    shadow_lightness : largest drop of ``L`` explained as a shadow.
    highlight_lightness : largest rise of ``L`` explained as an illumination change.
    open_radius, close_radius : radii (pixels) of the clean-up discs (0 = skip).
    min_area : components smaller than this many pixels are removed (0 = keep all).
    fill_holes : fill enclosed holes of the mask.
    """

    threshold: float = 12.0
    chroma_tolerance: float = 6.0
    shadow_lightness: float = 35.0
    highlight_lightness: float = 15.0
    open_radius: int = 1
    close_radius: int = 2
    min_area: int = 50
    fill_holes: bool = True

    def __post_init__(self) -> None:
        for name in ("threshold", "chroma_tolerance", "shadow_lightness", "highlight_lightness"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise InputError(f"must be finite and >= 0, got {v!r}", field=name)
        for name in ("open_radius", "close_radius", "min_area"):
            v = getattr(self, name)
            if not (isinstance(v, int | np.integer) and v >= 0):
                raise InputError(f"must be an int >= 0, got {v!r}", field=name)


def _to_lab(image: np.ndarray, lab: bool, name: str) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3:
        raise InputError(f"expected (H, W, 3), got shape {image.shape}", field=name)
    return image.astype(np.float32, copy=False) if lab else rgb_to_lab_fast(image)


def temporal_median(frames: np.ndarray) -> np.ndarray:
    """Background estimate: the per-pixel temporal median of ``frames (T, H, W, C)`` (same dtype)."""
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[0] < 1:
        raise InputError(f"expected (T, H, W, C) frames, got shape {frames.shape}", field="frames")
    return np.median(frames, axis=0).astype(frames.dtype)


def foreground_lab(image_lab: np.ndarray, background_lab: np.ndarray, config: BackgroundConfig) -> np.ndarray:
    """Raw foreground mask from Lab images, with the shadow / illumination tolerance (no clean-up)."""
    d = image_lab.astype(np.float32) - background_lab.astype(np.float32)
    dist = np.sqrt(np.sum(d * d, axis=-1))
    chroma = np.hypot(d[..., 1], d[..., 2])
    dl = d[..., 0]
    lighting = (chroma <= config.chroma_tolerance) & (dl >= -config.shadow_lightness) & (
        dl <= config.highlight_lightness
    )
    return (dist > config.threshold) & ~lighting


def _disc(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def clean_mask(mask: np.ndarray, config: BackgroundConfig | None = None) -> np.ndarray:
    """Morphological clean-up: opening, closing, small components removed, holes filled."""
    config = config or BackgroundConfig()
    m = np.asarray(mask, dtype=bool).astype(np.uint8)
    if config.open_radius:
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, _disc(config.open_radius))
    if config.close_radius:
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, _disc(config.close_radius))
    if config.min_area:
        n, labels, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
        keep = np.zeros(n, bool)
        keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= config.min_area
        m = keep[labels].astype(np.uint8)
    if config.fill_holes:
        m = fill_holes(m.astype(bool)).astype(np.uint8)
    return m.astype(bool)


def fill_holes(mask: np.ndarray) -> np.ndarray:
    """Fill the background regions that do not touch the image border."""
    mask = np.asarray(mask, dtype=bool)
    bg = (~mask).astype(np.uint8)
    n, labels = cv2.connectedComponents(bg, connectivity=4)
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    outside = np.isin(labels, border) & (bg > 0)
    return ~outside


def subtract_background(
    image: np.ndarray,
    background: np.ndarray,
    config: BackgroundConfig | None = None,
    lab: bool = False,
) -> np.ndarray:
    """Foreground silhouette of ``image`` against a clean plate ``background``.

    Parameters
    ----------
    image, background : (H, W, 3) sRGB (uint8 / float in [0, 1]) or Lab float when ``lab``.
    config : thresholds and clean-up settings.

    Returns
    -------
    (H, W) bool mask.
    """
    config = config or BackgroundConfig()
    il = _to_lab(image, lab, "image")
    bl = _to_lab(background, lab, "background")
    if il.shape != bl.shape:
        raise InputError(f"background shape {bl.shape} differs from image shape {il.shape}",
                         field="background")
    return clean_mask(foreground_lab(il, bl, config), config)


def smooth_silhouette(mask: np.ndarray, radius: float, method: str = "edt") -> np.ndarray:
    """Fast-marching outward-then-inward smoothing of a noisy silhouette (6.1, fig. 6.2 a-c).

    Step (a -> b): the front travels ``radius`` pixels outward from the silhouette: every pixel with
    arrival time ``<= radius + 1/2`` joins it (gaps and dents narrower than ``2 radius`` close).
    Step (b -> c): the front travels back inward from the grown silhouette's outside: pixels reached
    within ``radius + 1/2`` leave it (the half pixel makes one-pixel notches on straight edges
    close). The result is the closing by a disc of ``radius``
    (exact with ``method="edt"``, first-order with ``"fmm"``); convex outlines come back unchanged.
    """
    if not (np.isfinite(radius) and radius >= 0):
        raise InputError(f"must be finite and >= 0, got {radius!r}", field="radius")
    mask = np.asarray(mask, dtype=bool)
    if radius == 0 or not mask.any():
        return mask.copy()
    reach = radius + 0.5  # pixels are squares: a centre within r + 1/2 is touched by the front
    grown = outside_distance(mask, method=method) <= reach
    if grown.all():
        return grown
    return inside_distance(grown, method=method) > reach


def lab_difference(image_lab: np.ndarray, background_lab: np.ndarray) -> np.ndarray:
    """Per-pixel L2 Lab difference between an image and its background ``(H, W)`` float32."""
    return delta_e_lab(image_lab, background_lab).astype(np.float32)
