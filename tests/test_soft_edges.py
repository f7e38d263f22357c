"""Soft edges of the observed silhouette: the part-covered outline (matting), the penumbra of a soft
shadow on a textured floor, and the bench's fair IoU against an area-averaged true mask."""

import cv2
import numpy as np
import pytest
from scipy import ndimage

from pipeline.bench.silhouettes import iou
from pipeline.observe import silhouette as S
from pipeline.observe.colour import rgb_to_lab


def _supersampled_disc(size=(80, 100), centre=(41.3, 52.7), radius=17.4, factor=8):
    """(H, W) float coverage of a disc, by area (``factor`` x ``factor`` samples per pixel)."""
    h, w = size
    yy, xx = (np.mgrid[0 : h * factor, 0 : w * factor] + 0.5) / factor - 0.5
    fine = (np.hypot(yy - centre[0], xx - centre[1]) <= radius).astype(np.float32)
    return cv2.resize(fine, (w, h), interpolation=cv2.INTER_AREA)


def _composite(coverage, fg_rgb, bg_rgb, rng, noise=1.0 / 255):
    img = coverage[..., None] * np.asarray(fg_rgb) + (1 - coverage[..., None]) * np.asarray(bg_rgb)
    return np.clip(img + rng.normal(0, noise, img.shape), 0, 1)


def test_soft_outline_keeps_the_pixels_the_performer_covers_more_than_half():
    """An anti-aliased dark disc on a light plate: the change test takes in the rim the disc covers
    a quarter of; the soft outline leaves out those, keeps those covered more than half, adds
    nothing."""
    rng = np.random.default_rng(4)
    cov = _supersampled_disc()
    plate = np.full(cov.shape + (3,), 0.75)
    img = _composite(cov, (0.15, 0.2, 0.3), plate[0, 0], rng)
    il, bl = rgb_to_lab(img), rgb_to_lab(plate + rng.normal(0, 1.0 / 255, plate.shape))
    c = S.classify(il, bl, S.BackgroundConfig(shadow_lightness=0))
    raw = c.foreground
    truth = cov > 0.5
    low = (cov > 0.05) & (cov < 0.4)
    assert raw[low].mean() > 0.5, "the change test alone takes in most of the thin rim"
    soft = S.soft_outline(raw, il, bl, 2.0 * c.threshold, noise=c.noise)
    assert not (soft & ~raw).any()
    assert soft[low].mean() < 0.15
    assert soft[cov >= 0.7].mean() > 0.97
    assert (soft ^ truth).sum() < 0.5 * (raw ^ truth).sum()


def test_soft_outline_keeps_a_hard_edge_of_another_shade_and_low_contrast():
    """A hard-edged garment whose outline is a lighter shade (not a mix of the inside and the plate:
    it does not lie on the line between them) keeps its outline; so does a garment too close to the
    plate's colour for the coverage to be estimated."""
    rng = np.random.default_rng(5)
    h, w = 60, 80
    yy, xx = np.mgrid[0:h, 0:w]
    body = (np.abs(yy - 30) < 15) & (np.abs(xx - 40) < 12)
    ring = body & ~ndimage.binary_erosion(body)
    plate = np.full((h, w, 3), (0.7, 0.7, 0.7))
    img = plate.copy()
    img[body] = (0.2, 0.25, 0.6)
    img[ring] = (0.55, 0.25, 0.2)  # a red piping: far from the blue-grey line
    img = np.clip(img + rng.normal(0, 1.0 / 255, img.shape), 0, 1)
    il, bl = rgb_to_lab(img), rgb_to_lab(plate)
    soft = S.soft_outline(body, il, bl, 12.0, noise=1.0)
    assert soft[ring].all()
    # the same shape 3 Lab units from the plate: no estimate, nothing dropped
    faint = plate.copy()
    faint[body] = 0.68
    soft = S.soft_outline(body, rgb_to_lab(faint), bl, 12.0, noise=1.0)
    assert soft[body].all()


def _checker_floor(h=60, w=80, tile=6):
    yy, xx = np.mgrid[0:h, 0:w]
    grey = np.where(((yy // tile) + (xx // tile)) % 2 == 0, 0.72, 0.45)
    return np.stack([grey, grey, grey * 1.02], -1), xx


def test_penumbra_model_takes_a_soft_shadow_on_a_checker_for_a_shadow():
    """A soft shadow on a checker floor whose light falls from 0.9 to 0.35 across it (the penumbra
    of an area light) is shadow by the penumbra model; a flat garment as dark over the same floor
    is performer."""
    rng = np.random.default_rng(6)
    plate, xx = _checker_floor(h=90, w=120)
    yy = np.mgrid[0:90, 0:120][0]
    region = (yy >= 30) & (yy < 60) & (xx >= 30) & (xx < 90)  # a third of the frame or less
    lin = np.where(plate <= 0.04045, plate / 12.92, ((plate + 0.055) / 1.055) ** 2.4)
    light = np.where(region, 0.9 - 0.55 * (xx - 30) / 59.0, 1.0)[..., None]
    shade = lin * light
    shadow_img = np.where(shade <= 0.0031308, 12.92 * shade, 1.055 * shade ** (1 / 2.4) - 0.055)
    noisy = lambda x: np.clip(x + rng.normal(0, 1.0 / 255, x.shape), 0, 1)  # noqa: E731
    il, bl = rgb_to_lab(noisy(shadow_img)), rgb_to_lab(plate)
    inner = ndimage.binary_erosion(region, iterations=4)
    pen = S.classify(il, bl, S.BackgroundConfig(texture_model="penumbra"))
    assert pen.textured[inner].mean() > 0.9, "the checker is texture the test can see"
    assert pen.shadow[inner].mean() > 0.95
    garment = plate.copy()
    garment[region] = 0.38  # darker than both tiles: each within the shadow rule's ratio window
    gl = rgb_to_lab(noisy(garment))
    cg = S.classify(gl, bl, S.BackgroundConfig(texture_model="penumbra"))
    assert cg.foreground[inner].mean() > 0.9
    with pytest.raises(S.InputError, match="texture_model"):
        S.BackgroundConfig(texture_model="fourier")


def test_penumbra_residuals_are_a_planes_fit():
    """``penumbra_explains`` compares two planes' residuals: a ratio that is exactly a plane times
    a textured plate is explained (residual ~0), a lightness that is exactly a plane is not, and
    on a plate that is a plane itself it does not decide."""
    rng = np.random.default_rng(7)
    h, w = 40, 50
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    plate_l = 50 + 20 * rng.random((h, w)).astype(np.float32)
    ratio = 0.9 - 0.01 * xx + 0.004 * yy
    shadow_l = ratio * (plate_l + 16) - 16
    garment_l = 30 + 0.3 * xx - 0.2 * yy
    use = np.ones((h, w), bool)
    at = np.nonzero(np.ones((h, w), bool)[5:-5, 5:-5])
    at = (at[0] + 5, at[1] + 5)
    decided, explained = S.penumbra_explains(shadow_l, plate_l, 7, use, at, min_texture=2.0)
    assert decided.all() and explained.all()
    decided, explained = S.penumbra_explains(garment_l, plate_l, 7, use, at, min_texture=2.0)
    assert decided.all() and not explained.any()
    # a plate that is itself a plane over the window: nothing to tell the two apart
    flat = 60 + 0.2 * xx
    decided, _ = S.penumbra_explains(0.7 * (flat + 16) - 16, flat, 7, use, at, min_texture=2.0)
    assert not decided.any()


def test_fair_iou_leaves_half_covered_pixels_undecided():
    """Pixels half covered in the area-averaged true mask are right either way; everything else
    counts as before, and with no half-covered pixel the two IoUs agree."""
    cov = np.zeros((4, 6), np.float32)
    cov[1:3, 1:3] = 1.0
    cov[1:3, 3] = 0.5
    mask = cov > 0.25  # takes in the half-covered column
    strict, fair = iou(mask, cov)
    assert fair == 1.0 and strict == pytest.approx(4 / 6)
    mask2 = mask.copy()
    mask2[0, 0] = True  # a wrong pixel counts in both
    strict2, fair2 = iou(mask2, cov)
    assert fair2 == pytest.approx(4 / 5) and strict2 == pytest.approx(4 / 7)
    binary = (cov == 1.0).astype(np.float32)
    assert iou(mask2, binary)[0] == iou(mask2, binary)[1]
