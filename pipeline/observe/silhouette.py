"""Observed silhouettes: background subtraction in CIELab, clean-up, fast-marching smoothing (6.1).

Conventions
-----------
- Images are ``(H, W, 3)`` sRGB (uint8 or float in [0, 1]) or already CIELab float32 (``lab=True``).
- Masks are ``(H, W)`` bool, ``True`` on the performer.

Background subtraction (:func:`subtract_background`) compares each pixel with the clean plate (or the
temporal median of the frames, :func:`temporal_median`) in CIELab. A pixel is *changed* when its
colour difference exceeds the camera's threshold: ``threshold``, or ``noise_factor`` times the robust
noise level of this frame's difference to the plate (:func:`difference_noise`), whichever is larger;
or when the region test (:func:`region_changed`) finds it in a patch whose mean difference stands
above that mean's own measured noise (a grey shirt on a grey wall: a few Lab units, under the
per-pixel threshold, but over a whole window).
A changed pixel is a *shadow* (or an illumination change), not the performer, by one of two rules
(``shadow_rule``):

- ``"texture"`` (default): the change must look like the plate seen under less (or more) light:
  the lightness ratio ``(L + 16) / (L_bg + 16)`` within ``[shadow_ratio, highlight_ratio]`` and at
  most ``shadow_lightness`` darker / ``highlight_lightness`` brighter, the chroma what that ratio
  predicts from the plate's, or the plate's own
  (``min(|ab - r ab_bg|, |ab - ab_bg|) <= chroma_tolerance``), and, where the plate has
  texture (gradient energy over ``texture_snr`` times noise in a ``texture_window`` window), that
  texture kept: over the window the frame is the plate times a ratio that varies smoothly (a
  plane: the penumbra of an area light, several lights' shadows multiplied) at least as well as it
  is a plane of its own (``texture_model="penumbra"``, :func:`penumbra_explains`), or, the earlier
  test, the frame's lightness gradients regressed on the plate's keep at least ``texture_kept`` of
  the ratio's share of them (``"gradient"``). A shadow keeps the floor's texture; a garment
  replaces it. Grey-on-grey legs fail one of these tests and stay. On a flat plate nothing
  in one view tells a shadow from a flat garment of the same colour; :mod:`pipeline.observe.shadows`
  then asks the other views whether the floor point behind the pixel is darkened there too (a
  shadow lies on the floor; a leg does not).
- ``"lightness"``: the earlier rule, chroma within ``chroma_tolerance`` and ``L`` at most
  ``shadow_lightness`` darker or ``highlight_lightness`` brighter (removes grey-on-grey garments).

The outline of the cleaned silhouette keeps only the pixels the performer covers more than half
of (:func:`soft_outline`: the coverage of a two-colour mix of the plate and the colour just inside).

Morphological clean-up
(:func:`clean_mask`) opens (then restores the outline the opening took off the kept body), closes
with a small disc, drops small components and fills holes; closing and hole filling never add
pixels that are clearly the plate (the plate seen between an arm and the body stays out).
:func:`smooth_silhouette` is the fast-marching outward-then-inward smoothing of fig. 6.2 a-c: the
front moves ``radius`` pixels outward from the noisy silhouette (filling gaps and dents), then
``radius`` pixels back inward from the grown one's outside, which restores the outline where it was
smooth.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.core.errors import InputError
from pipeline.observe.colour import delta_e_lab, rgb_to_lab_fast
from pipeline.observe.distance import inside_distance, outside_distance

log = logging.getLogger(__name__)


SHADOW_RULES = ("texture", "lightness")
TEXTURE_MODELS = ("penumbra", "gradient")


@dataclass(frozen=True)
class BackgroundConfig:
    """Settings of :func:`subtract_background` (CIELab units).

    Attributes
    ----------
    threshold : smallest Lab distance above which a pixel is changed (foreground unless a shadow).
    noise_factor : the threshold is at least this many robust noise levels of the frame-vs-plate
        difference (:func:`difference_noise`), so a noisy camera gets a higher one (0 = fixed).
    shadow_rule : ``"texture"`` (ratio, predicted chroma, kept texture) or ``"lightness"`` (the earlier
        fixed darkening window).
    chroma_tolerance : largest chroma departure a shadow or illumination change may cause.
    shadow_lightness : largest drop of ``L`` explained as a shadow (0 = no shadows).
    highlight_lightness : largest rise of ``L`` explained as an illumination change.
    shadow_ratio, highlight_ratio : range of ``(L + 16) / (L_bg + 16)`` a lighting change may cause
        (``"texture"`` rule).
    texture_window : side of the window (pixels, odd) of the texture test.
    texture_model : how the texture test tells a shadow on a textured plate from a garment:
        ``"penumbra"`` (default: the plate times a ratio that varies as a plane over the window
        explains the frame at least as well as a plane of its own, :func:`penumbra_explains`; a
        soft shadow's edge and overlapping shadows of several lights pass) or ``"gradient"`` (the
        frame's gradients keep ``texture_kept`` of the plate's, scaled by the ratio, which one
        constant ratio per window assumes).
    texture_kept : ``"gradient"`` model: on a textured plate a shadow keeps at least this share of
        the plate's gradients (scaled by the lightness ratio; :func:`texture_kept`).
    texture_snr : the plate counts as textured where its gradient energy exceeds this many times
        (squared) that of the noise.
    region_window : side (pixels, odd) of the window of the region test: a pixel is also changed
        where the mean difference over the window exceeds ``noise_factor`` times that mean's own
        noise level (and ``region_threshold``) and the pixel's difference lies nearer that mean than
        zero; this finds garments whose colour is within the per-pixel noise of the plate's (0 = off).
    region_threshold : smallest mean Lab difference the region test calls changed (default 2.3, the
        just noticeable difference of CIELab).
    outline_alpha : a pixel of the silhouette's outline stays only if its estimated coverage
        (:func:`soft_outline`: the alpha of a two-colour mix of the plate and the performer's
        colour just inside) exceeds this (0 = keep the outline as the subtraction found it).
    open_radius, close_radius : radii (pixels) of the clean-up discs (0 = skip).
    min_area : components smaller than this many pixels are removed (0 = keep all).
    fill_holes : fill enclosed holes of the mask.
    """

    threshold: float = 6.0
    noise_factor: float = 5.0
    shadow_rule: str = "texture"
    chroma_tolerance: float = 6.0
    shadow_lightness: float = 35.0
    highlight_lightness: float = 15.0
    shadow_ratio: float = 0.45
    highlight_ratio: float = 1.2
    texture_window: int = 7
    texture_model: str = "penumbra"
    texture_kept: float = 0.5
    texture_snr: float = 8.0
    region_window: int = 5
    region_threshold: float = 2.3
    outline_alpha: float = 0.5
    open_radius: int = 1
    close_radius: int = 2
    min_area: int = 50
    fill_holes: bool = True

    def __post_init__(self) -> None:
        for name in ("threshold", "noise_factor", "chroma_tolerance", "shadow_lightness",
                     "highlight_lightness", "shadow_ratio", "texture_snr"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise InputError(f"must be finite and >= 0, got {v!r}", field=name)
        if self.shadow_rule not in SHADOW_RULES:
            raise InputError(f"must be one of {', '.join(SHADOW_RULES)}, not {self.shadow_rule!r}",
                             field="shadow_rule")
        if not (np.isfinite(self.highlight_ratio) and self.highlight_ratio >= 1.0 > self.shadow_ratio):
            raise InputError(f"need shadow_ratio < 1 <= highlight_ratio, got {self.shadow_ratio}, "
                             f"{self.highlight_ratio}", field="highlight_ratio")
        if not 0.0 <= self.outline_alpha < 1.0:
            raise InputError(f"must be in [0, 1), got {self.outline_alpha!r}", field="outline_alpha")
        if self.texture_model not in TEXTURE_MODELS:
            raise InputError(f"must be one of {', '.join(TEXTURE_MODELS)}, not {self.texture_model!r}",
                             field="texture_model")
        if not 0.0 < self.texture_kept <= 1.0:
            raise InputError(f"must be in (0, 1], got {self.texture_kept}", field="texture_kept")
        if not (isinstance(self.texture_window, int | np.integer) and self.texture_window >= 3
                and self.texture_window % 2 == 1):
            raise InputError(f"must be an odd int >= 3, got {self.texture_window!r}", field="texture_window")
        if not (isinstance(self.region_window, int | np.integer) and self.region_window >= 0
                and (self.region_window == 0 or self.region_window % 2 == 1)):
            raise InputError(f"must be 0 or an odd int, got {self.region_window!r}", field="region_window")
        if not (np.isfinite(self.region_threshold) and self.region_threshold > 0):
            raise InputError(f"must be finite and > 0, got {self.region_threshold!r}",
                             field="region_threshold")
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


@dataclass(frozen=True)
class Classified:
    """One view's pixels sorted by :func:`classify` (all ``(H, W)``).

    Attributes
    ----------
    foreground : changed and not explained by lighting.
    shadow : changed, explained as a shadow / illumination change.
    unchanged : clearly the plate (difference under half the threshold).
    ratio : lightness ratio ``(L + 16) / (L_bg + 16)`` of the frame to the plate.
    textured : the plate has texture there (the texture test decided; ``"texture"`` rule only).
    threshold : the threshold used (Lab units); noise : the robust noise level of the difference.
    weak : changed by the region test only (the pixel's own difference is under the threshold), or
        None.
    """

    foreground: np.ndarray
    shadow: np.ndarray
    unchanged: np.ndarray
    ratio: np.ndarray
    textured: np.ndarray
    threshold: float
    noise: float
    weak: np.ndarray | None = None

    @property
    def shadow_fraction(self) -> float:
        """Share of the changed pixels the shadow rule took out of the silhouette."""
        changed = int(self.foreground.sum() + self.shadow.sum())
        return float(self.shadow.sum() / changed) if changed else 0.0


def difference_noise(diff: np.ndarray, floor: float = 0.5) -> float:
    """Robust noise level (Lab units) of a frame-vs-plate difference ``(H, W, 3)``: per channel
    ``1.4826 MAD`` (the normal-consistent median absolute deviation; the performer covers a minority
    of the pixels), the root mean square over the channels, at least ``floor``."""
    d = diff.reshape(-1, 3)
    if len(d) > 40_000:  # a strided sample is as good for a median
        d = d[:: len(d) // 20_000]
    med = np.median(d, axis=0)
    mad = 1.4826 * np.median(np.abs(d - med), axis=0)
    return float(max(floor, np.sqrt(np.mean(mad**2))))


def _crop_around(rows: np.ndarray, cols: np.ndarray, shape: tuple[int, ...], pad: int
                 ) -> tuple[slice, slice]:
    """The bounding box of pixels ``(rows, cols)`` grown by ``pad`` pixels, clipped to ``shape``: a
    window filter of half-width ``<= pad`` at those pixels sees the same values in the crop."""
    return (slice(max(0, int(rows.min()) - pad), min(shape[0], int(rows.max()) + pad + 1)),
            slice(max(0, int(cols.min()) - pad), min(shape[1], int(cols.max()) + pad + 1)))


def _window_sum(x: np.ndarray, size: int) -> np.ndarray:
    return cv2.boxFilter(x, cv2.CV_32F, (size, size), normalize=False, borderType=cv2.BORDER_REFLECT)


def texture_kept(image_l: np.ndarray, background_l: np.ndarray, window: int, noise: float = 0.0,
                 changed: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """How much of the plate's texture a frame keeps, per pixel, and the plate's gradient energy.

    The frame's lightness gradients ``gI`` are regressed on the plate's ``gB`` over a window:
    ``beta = sum(gI . gB) / sum(|gB|^2)``. A shadow scales the texture (``beta`` near the lightness
    ratio); a garment replaces it (``beta`` near 0). Edges that are not the plate's (a shadow's own
    outline, a garment's outline: ``|gI|^2 > 4 |gB|^2 + 9 * 24 noise^2``) are left out of both
    sums, so neither pulls ``beta`` up or down; unlike the normalised cross-correlation the
    regression is not lowered by the shadow's outline. So are pixels not ``changed``: the plain
    plate beside a garment's edge would otherwise lend the garment its texture.

    Parameters
    ----------
    image_l, background_l : (H, W) float32 lightness.
    window : odd window side, pixels.
    noise : noise level of the lightness (L units), for the outlier test.
    changed : (H, W) bool, the pixels that differ from the plate (default all).

    Returns
    -------
    beta : (H, W) float32 regression coefficient.
    energy : (H, W) float32 mean ``|gB|^2`` over the window's pixels that enter the regression
        (Sobel units): the plate's texture the test can see (none beside a shadow's outline where
        the texture lies outside the shadow; the floor test decides there).
    inlier : (H, W) bool, the pixels that entered the sums (changed, not an edge that is not the
        plate's): the pixels :func:`penumbra_explains` fits its models to.
    """
    gi = [cv2.Sobel(image_l, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(image_l, cv2.CV_32F, 0, 1, ksize=3)]
    gb = [cv2.Sobel(background_l, cv2.CV_32F, 1, 0, ksize=3),
          cv2.Sobel(background_l, cv2.CV_32F, 0, 1, ksize=3)]
    ee_i = gi[0] * gi[0] + gi[1] * gi[1]
    ee_b = gb[0] * gb[0] + gb[1] * gb[1]
    inlier = ee_i <= 4.0 * ee_b + 9.0 * 24.0 * noise**2
    if changed is not None:
        inlier &= changed
    weight = inlier.astype(np.float32)
    sib = _window_sum(weight * (gi[0] * gb[0] + gi[1] * gb[1]), window)
    sbb_in = _window_sum(weight * ee_b, window)
    beta = sib / np.maximum(sbb_in, 1e-6)
    return beta.astype(np.float32), (sbb_in / float(window * window)).astype(np.float32), inlier


def _plane_rss(values: Sequence[np.ndarray], weights: np.ndarray, window: int,
               at: tuple[np.ndarray, np.ndarray]) -> list[np.ndarray]:
    """Weighted least-squares residuals of planes ``a + b x + c y`` fitted to each of ``values``
    (one weight image for all: one normal matrix) over the ``window`` x ``window`` box around each
    pixel ``at`` (rows, columns): per value image ``(N,)`` float64."""
    h, w = weights.shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    wt = weights.astype(np.float64)

    def box(x: np.ndarray) -> np.ndarray:
        return cv2.boxFilter(x, cv2.CV_64F, (window, window), normalize=False,
                             borderType=cv2.BORDER_CONSTANT)[at]

    basis = (np.ones_like(wt), xx - xx[at].mean(), yy - yy[at].mean())  # 1, x, y
    m = {(i, j): box(wt * basis[i] * basis[j]) for i in range(3) for j in range(i, 3)}
    ridge = 1e-9 * np.maximum(m[0, 0] + m[1, 1] + m[2, 2], 1e-12)
    a, b, c, d, e, f = m[0, 0] + ridge, m[0, 1], m[0, 2], m[1, 1] + ridge, m[1, 2], m[2, 2] + ridge
    # the symmetric 3 x 3 normal matrix inverted by its cofactors (batched: no per-pixel solve)
    cof = {(0, 0): d * f - e * e, (0, 1): c * e - b * f, (0, 2): b * e - c * d,
           (1, 1): a * f - c * c, (1, 2): b * c - a * e, (2, 2): a * d - b * b}
    det = a * cof[0, 0] + b * cof[0, 1] + c * cof[0, 2]
    out = []
    for x in values:
        x = np.asarray(x, np.float64)
        r = [box(wt * basis[i] * x) for i in range(3)]
        quad = sum((1 if i == j else 2) * r[i] * r[j] * cof[i, j] for i in range(3) for j in range(i, 3))
        out.append(np.maximum(box(wt * x * x) - quad / np.where(det > 0, det, np.inf), 0.0))
    return out


def penumbra_explains(image_l: np.ndarray, background_l: np.ndarray, window: int, use: np.ndarray,
                      at: tuple[np.ndarray, np.ndarray], min_texture: float = 0.0
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Whether a soft shadow explains the frame's lightness around pixels ``at`` better than a garment.

    Two models of ``L + 16`` over the window, each with three parameters, fitted to the pixels
    ``use`` (changed, not the outline of something that is not the plate's): a *shadow*, the
    plate's ``L_bg + 16`` times a ratio that varies as a plane (the penumbra of an area light, and
    where several lights' shadows overlap their product, is smooth at this scale), and a *garment*,
    a plane of its own. A shadow keeps the plate's texture scaled by the ratio; a garment
    replaces it. The two models differ only where the plate itself is no plane over those pixels:
    the test decides where the plate's own residual from a plane exceeds ``min_texture`` (Lab L)
    RMS per pixel, and there says shadow where the shadow's residual is no larger.

    Returns
    -------
    decided, explained : (N,) bool for the pixels ``at``.
    """
    if not len(at[0]):
        return np.zeros(0, bool), np.zeros(0, bool)
    box_ = _crop_around(at[0], at[1], image_l.shape, window // 2)  # the work where it is asked
    at = (at[0] - box_[0].start, at[1] - box_[1].start)
    ip = image_l[box_].astype(np.float64) + 16.0
    bp = background_l[box_].astype(np.float64) + 16.0
    u = use[box_].astype(np.float64)
    (rss_shadow,) = _plane_rss([ip / bp], u * bp * bp, window, at)  # sum bp^2 (ratio - plane)^2
    rss_garment, rss_plate = _plane_rss([ip, bp], u, window, at)
    count = cv2.boxFilter(u, cv2.CV_64F, (window, window), normalize=False,
                          borderType=cv2.BORDER_CONSTANT)[at]
    decided = rss_plate > min_texture**2 * np.maximum(count - 3.0, 0.0)  # 3 parameters fitted
    return decided, rss_shadow <= rss_garment


def region_changed(diff: np.ndarray, window: int, threshold: float, noise_factor: float) -> np.ndarray:
    """Pixels that belong to a region whose mean colour differs from the plate's (``(H, W)`` bool).

    The difference ``diff (H, W, 3)`` averaged over a ``window`` x ``window`` box, ``m``, has its
    own robust noise level ``s_m`` (:func:`difference_noise` of the averaged image: about
    ``1 / window`` of the per-pixel one where the noise is white, more where it is correlated, so
    measuring it keeps the test honest for any camera). A region is changed where
    ``|m| > max(threshold, noise_factor s_m)``; of its pixels, those whose own difference lies nearer
    ``m`` than zero along ``m``'s direction (``d . m / |m| > |m| / 2``, the two-class decision
    between "plate" and "the region's colour") are changed: so the test does not grow a
    high-contrast silhouette by half a window, where the window holds the performer but the pixel
    is plate.
    """
    mean = cv2.boxFilter(diff, cv2.CV_32F, (window, window), borderType=cv2.BORDER_REFLECT)
    noise = difference_noise(mean, floor=0.0)
    norm = np.sqrt(np.sum(mean * mean, axis=-1))
    along = np.sum(diff * mean, axis=-1) / np.maximum(norm, 1e-6)
    return (norm > max(threshold, noise_factor * noise)) & (along > 0.5 * norm)


def classify(image_lab: np.ndarray, background_lab: np.ndarray, config: BackgroundConfig) -> Classified:
    """Sort one view's pixels into performer, shadow / lighting and plate (no clean-up, one view).

    The ``"texture"`` rule (module docstring): a shadow scales the plate's lightness by a ratio
    ``r = (L + 16) / (L_bg + 16)`` in ``[shadow_ratio, highlight_ratio]``, scales its chroma by the
    same ratio (CIELab's cube root makes ``L + 16`` and ``(a, b)`` scale alike under a change of
    illuminant intensity), and keeps its texture (gradient correlation) where it has any.
    """
    il = image_lab.astype(np.float32, copy=False)
    bl = background_lab.astype(np.float32, copy=False)
    d = il - bl
    noise = difference_noise(d)
    thr = max(config.threshold, config.noise_factor * noise)
    dist = np.sqrt(np.sum(d * d, axis=-1))
    changed = dist > thr
    unchanged = dist <= 0.5 * thr
    weak = np.zeros_like(changed)
    if config.region_window:
        region = region_changed(d, config.region_window, config.region_threshold, config.noise_factor)
        weak = region & ~changed
        changed |= region
        unchanged &= ~region
    dl = d[..., 0]
    ratio = (il[..., 0] + 16.0) / (bl[..., 0] + 16.0)
    textured = np.zeros(dl.shape, bool)
    if config.shadow_rule == "lightness":
        chroma = np.hypot(d[..., 1], d[..., 2])
        lighting = (chroma <= config.chroma_tolerance) & (dl >= -config.shadow_lightness) & (
            dl <= config.highlight_lightness
        )
    else:
        predicted = bl[..., 1:] * ratio[..., None]  # the plate's chroma under the changed light
        chroma = np.minimum(  # that, or kept as it was (cameras' tone curves sit between the two)
            np.hypot(il[..., 1] - predicted[..., 0], il[..., 2] - predicted[..., 1]),
            np.hypot(d[..., 1], d[..., 2]),
        )
        lighting = (
            (ratio >= config.shadow_ratio) & (ratio <= config.highlight_ratio)
            & (dl >= -config.shadow_lightness) & (dl <= config.highlight_lightness)
            & (chroma <= max(config.chroma_tolerance, 2.0 * noise))
        )  # fmt: skip
        beta, energy, inlier = texture_kept(il[..., 0], bl[..., 0], config.texture_window, noise, changed)
        # a 3x3 Sobel pair on white noise of std s has E|g|^2 = 24 s^2 (its taps' squares sum to 12)
        textured = energy > (config.texture_snr**2) * 24.0 * noise**2
        if config.texture_model == "penumbra":
            at = np.nonzero(lighting & textured & changed)
            decided, explained = penumbra_explains(il[..., 0], bl[..., 0], config.texture_window, inlier,
                                                   at, min_texture=2.0 * noise)
            textured[at] = decided  # (a plate that is a plane over the changed pixels tells nothing)
            shadowlike = np.zeros(dl.shape, bool)
            shadowlike[at] = explained
            lighting &= ~textured | shadowlike
        else:
            kept = beta / np.maximum(ratio, 1e-3)  # 1 for a shadow, 0 for a garment
            lighting &= ~textured | (kept >= config.texture_kept)  # (a shadow's own edge may add more)
    shadow = changed & lighting
    return Classified(changed & ~lighting, shadow, unchanged, ratio, textured, thr, noise, weak)


def foreground_lab(image_lab: np.ndarray, background_lab: np.ndarray, config: BackgroundConfig) -> np.ndarray:
    """Raw foreground mask from Lab images, with the shadow / illumination rule (no clean-up)."""
    return classify(image_lab, background_lab, config).foreground


def _disc(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def clean_mask(mask: np.ndarray, config: BackgroundConfig | None = None,
               plate: np.ndarray | None = None) -> np.ndarray:
    """Morphological clean-up: opening, closing, small components removed, holes filled.

    ``plate`` : (H, W) bool, pixels that are clearly the background (:attr:`Classified.unchanged`).
    Closing and hole filling never add them: they fill the gaps the subtraction left (a shadow
    candidate, a garment near the threshold), not the plate seen between an arm and the body or
    through the loop of two arms (a closing by a fixed disc, or filling every enclosed region,
    would paint those over on a small silhouette). Holes no larger than the closing's disc are
    filled all the same (a speck of garment the colour of the plate).

    The opening is followed by ``open_radius + 1`` steps of reconstruction (3 x 3 geodesic
    dilation inside the raw mask): what the opening took off the outline of the kept body (its
    corners, a wrist one pixel wide) comes back; specks away from it stay out.
    """
    config = config or BackgroundConfig()
    m = np.asarray(mask, dtype=bool).astype(np.uint8)
    allowed = None if plate is None else ~np.asarray(plate, dtype=bool)
    if config.open_radius:
        raw = m
        m = cv2.morphologyEx(m, cv2.MORPH_OPEN, _disc(config.open_radius))
        for _ in range(config.open_radius + 1):
            m = raw & cv2.dilate(m, np.ones((3, 3), np.uint8))
    if config.close_radius:
        closed = cv2.morphologyEx(m, cv2.MORPH_CLOSE, _disc(config.close_radius))
        m = closed if allowed is None else (m | (closed & allowed)).astype(np.uint8)
    if config.min_area:
        n, labels, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
        keep = np.zeros(n, bool)
        keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= config.min_area
        m = keep[labels].astype(np.uint8)
    if config.fill_holes:
        filled = fill_holes(m.astype(bool))
        if allowed is not None:  # a hole no bigger than the closing's disc is noise, plate or not
            holes = (filled & ~m.astype(bool)).astype(np.uint8)
            n, labels, stats, _ = cv2.connectedComponentsWithStats(holes, connectivity=4)
            small = stats[:, cv2.CC_STAT_AREA] <= int(_disc(max(1, config.close_radius)).sum())
            small[0] = False
            filled = m.astype(bool) | (filled & (allowed | small[labels]))
        m = filled
    return m.astype(bool)


def soft_outline(mask: np.ndarray, image_lab: np.ndarray, background_lab: np.ndarray,
                 min_contrast: float, alpha: float = 0.5, window: int = 5, noise: float = 0.0,
                 confidence: float = 2.0) -> np.ndarray:
    """The silhouette without the outline pixels the performer covers less than ``alpha`` of.

    A pixel on the outline of a camera image (anti-aliased, or area-averaged to the tracking
    resolution) mixes the performer's colour ``F`` and the plate's ``B``: ``I = a F + (1 - a) B``
    (the compositing equation, read in CIELab: locally linear enough for the decision). ``B`` is the
    plate at the pixel; ``F`` the mean colour of the silhouette's interior (pixels of ``mask`` whose
    3 x 3 neighbourhood is all in it) over a ``window`` x ``window`` box. The least-squares
    coverage is ``a = (I - B) . (F - B) / |F - B|^2``; an outline pixel (of ``mask``, with a
    4-neighbour outside it) leaves the silhouette when ``a`` is clearly under ``alpha`` (by
    ``confidence`` times its noise, ``noise / |F - B|``) and the mix explains it (the residual
    ``|I - B - a (F - B)|`` at most ``min_contrast / 2``: a garment's piping of another shade is not
    a mix): the subtraction calls a pixel changed when the performer adds as little as
    ``threshold / |F - B|`` of a high-contrast colour to it, so without this the silhouette is grown
    by the part-covered rim. Pixels where ``|F - B| < min_contrast`` (twice the change threshold:
    below it the change test keeps only pixels more than half covered anyway) or with no interior
    pixel in the window (a limb one or two pixels wide) keep their place. One pixel deep; nothing is
    added.

    Parameters
    ----------
    mask : (H, W) bool silhouette.
    image_lab, background_lab : (H, W, 3) float32 CIELab frame and plate.
    min_contrast : smallest ``|F - B|`` (Lab units) at which the coverage is estimated (twice the
        change threshold).
    alpha : the coverage an outline pixel must exceed.
    window : side (pixels, odd) of the box ``F`` is averaged over.
    noise, confidence : the frame's noise level (Lab units) and how many of its levels ``a`` must
        lie under ``alpha``.

    Returns
    -------
    (H, W) bool, a subset of ``mask``.
    """
    full = np.asarray(mask, dtype=bool)
    if not full.any():
        return full.copy()
    rows, cols = np.nonzero(full)
    crop = _crop_around(rows, cols, full.shape, window // 2 + 2)  # the work where the mask is
    mask, image_lab, background_lab = full[crop], image_lab[crop], background_lab[crop]
    m8 = mask.astype(np.uint8)
    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    outline = mask & (cv2.erode(m8, cross, borderType=cv2.BORDER_REPLICATE) == 0)
    inner = cv2.erode(m8, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE).astype(np.float32)
    count = _window_sum(inner, window)
    ys, xs = np.nonzero(outline & (count > 0))
    fsum = _window_sum(image_lab.astype(np.float32) * inner[..., None], window)
    f = fsum[ys, xs] / count[ys, xs, None]
    b = background_lab[ys, xs].astype(np.float32)
    fb = f - b
    norm2 = np.sum(fb * fb, axis=1)
    a = np.sum((image_lab[ys, xs] - b) * fb, axis=1) / np.maximum(norm2, 1e-6)
    # the estimate's noise along F - B is noise / |F - B|: only pixels clearly under alpha leave
    drop = (norm2 >= min_contrast**2) & (a <= alpha - confidence * noise / np.sqrt(np.maximum(norm2, 1e-6)))
    # and only pixels the two-colour mix explains (the residual under the change test's threshold,
    # min_contrast / 2): a garment pixel of another shade than its neighbours' mean is not a mix
    r = (image_lab[ys, xs] - b) - np.clip(a, 0.0, 1.0)[:, None] * fb
    drop &= np.sum(r * r, axis=1) <= (0.5 * min_contrast) ** 2
    out = full.copy()
    out[ys[drop] + crop[0].start, xs[drop] + crop[1].start] = False
    return out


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
    c = classify(il, bl, config)
    return clean_mask(c.foreground, config, plate=c.unchanged)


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
