"""Background subtraction with shadow tolerance, clean-up and fast-marching smoothing (6.1)."""

import numpy as np
import pytest
from scipy import ndimage

from pipeline.core.errors import InputError
from pipeline.observe import silhouette as S
from pipeline.observe.colour import lab_to_rgb, rgb_to_lab


def _scene(h=80, w=100):
    yy, xx = np.mgrid[:h, :w]
    bg = np.stack([0.5 + 0.2 * np.sin(xx / 9.0), 0.55 + 0.1 * np.cos(yy / 7.0), 0.45 + 0 * xx], -1)
    body = (np.abs(xx - 50) < 12) & (np.abs(yy - 40) < 25)
    img = bg.copy()
    img[body] = [0.8, 0.2, 0.25]  # a red shirt
    # a cast shadow beside the body: the background darkened, its chroma kept (Lab L down by 30)
    shadow = (xx > 62) & (xx < 85) & (yy > 55) & (yy < 70)
    lab = rgb_to_lab(img, np.float64)
    lab[shadow, 0] -= 30
    img = lab_to_rgb(lab)
    return img, bg, body, shadow


def test_background_subtraction_keeps_body_and_rejects_shadow():
    img, bg, body, shadow = _scene()
    m = S.subtract_background(img, bg)
    assert (m & body).sum() / body.sum() > 0.99
    assert (m & shadow).sum() == 0
    # without the shadow tolerance the shadow would be foreground: the tolerance does something
    raw = S.foreground_lab(rgb_to_lab(img), rgb_to_lab(bg), S.BackgroundConfig(shadow_lightness=0))
    assert (raw & shadow).sum() / shadow.sum() > 0.9


def test_noise_removed_and_holes_filled():
    img, bg, body, _ = _scene()
    rng = np.random.default_rng(0)
    img = img.copy()
    near_body = ndimage.binary_dilation(body, iterations=2)
    speckle = (rng.random(body.shape) < 0.003) & ~near_body
    assert speckle.sum() > 10
    img[speckle] = [0.1, 0.9, 0.1]
    hole = np.zeros_like(body)
    hole[38:41, 48:51] = True
    img[hole] = bg[hole]
    m = S.subtract_background(img, bg)
    assert (m & ~body).sum() == 0
    assert m[hole].all()


def test_temporal_median_recovers_plate():
    rng = np.random.default_rng(1)
    plate = rng.integers(0, 255, (20, 30, 3), dtype=np.uint8)
    frames = np.repeat(plate[None], 7, 0)
    for t in range(7):  # a performer walking through: each pixel covered in at most 2 frames
        frames[t, :, 4 * t : 4 * t + 6] = 255
    np.testing.assert_array_equal(S.temporal_median(frames), plate)
    with pytest.raises(InputError, match="frames"):
        S.temporal_median(plate)


@pytest.mark.parametrize("method", ["edt", "fmm"])
def test_outward_then_inward_smoothing(method):
    yy, xx = np.mgrid[:80, :80]
    rect = (np.abs(xx - 40) <= 15) & (np.abs(yy - 40) <= 20)
    noisy = rect.copy()
    noisy[40, 25:56] = False  # a one-pixel crack across the body
    noisy[30:33, 30:33] = False  # a small hole
    noisy[50:52, 55] = False  # a dent on the outline
    out = S.smooth_silhouette(noisy, 3.0, method)
    if method == "edt":
        np.testing.assert_array_equal(out, rect)  # convex outline restored exactly, gaps closed
    else:
        # first-order marching overestimates oblique distances: only the 4 corner pixels round off
        diff = np.argwhere(out != rect)
        assert len(diff) <= 4 and all(tuple(p) in {(20, 25), (20, 55), (60, 25), (60, 55)} for p in diff)
        assert out[40, 25:56].all() and out[30:33, 30:33].all() and out[50:52, 55].all()
    assert not S.smooth_silhouette(noisy, 0.0)[40, 30]
    with pytest.raises(InputError, match="radius"):
        S.smooth_silhouette(noisy, -1)


def _noisy_plate(rng, h=80, w=100, sigma=1.2, correlated=False):
    """A light grey plate in Lab with noise of ``sigma`` Lab units per channel (white, or blurred
    into blobs a few pixels wide and rescaled to the same per-pixel level)."""
    noise = rng.normal(0.0, 1.0, (h, w, 3))
    if correlated:
        noise = ndimage.gaussian_filter(noise, (2.0, 2.0, 0))
        noise /= noise.std()
    plate = np.zeros((h, w, 3), np.float32)
    plate[..., 0] = 70.0
    return plate, (sigma * noise).astype(np.float32)


def test_region_test_finds_a_garment_within_the_pixel_noise():
    rng = np.random.default_rng(7)
    plate, noise = _noisy_plate(rng)
    frame = plate + noise
    yy, xx = np.mgrid[:80, :100]
    shirt = (np.abs(xx - 30) < 10) & (np.abs(yy - 40) < 20)
    frame[shirt] += np.array([-3.0, 1.5, -1.5], np.float32)  # |d| = 3.7: under the 6.0 threshold
    red = (np.abs(xx - 75) < 8) & (np.abs(yy - 40) < 8)
    frame[red] = [50.0, 60.0, 40.0]  # a high-contrast patch: the region test must not grow it
    pixel_only = S.classify(frame, plate, S.BackgroundConfig(region_window=0, shadow_lightness=0))
    both = S.classify(frame, plate, S.BackgroundConfig(shadow_lightness=0))
    changed_px = pixel_only.foreground | pixel_only.shadow
    changed = both.foreground | both.shadow
    assert changed_px[shirt].mean() < 0.3  # the per-pixel test misses the low-contrast shirt
    assert changed[shirt].mean() > 0.8  # (the rest: the clean-up's closing)
    plain = ~ndimage.binary_dilation(shirt | red, iterations=1)
    assert changed[plain].mean() < 0.005, "the region test calls noise changed"
    assert both.weak[shirt].mean() > 0.6 and not both.weak[red].any()
    assert changed[red].all() and not changed[ndimage.binary_dilation(red, iterations=2) & ~red].any()


@pytest.mark.parametrize("correlated", [False, True])
def test_region_test_threshold_follows_the_noise_of_the_window_mean(correlated):
    """Blobby (correlated) noise averages down less than white noise: the threshold is measured
    on the window mean itself, so plain plate stays unchanged either way."""
    rng = np.random.default_rng(11)
    plate, noise = _noisy_plate(rng, sigma=2.0, correlated=correlated)
    false = S.region_changed(noise, 5, 2.3, 5.0)
    assert false.mean() < 0.003
    mean = S.cv2.boxFilter(noise, S.cv2.CV_32F, (5, 5))
    ratio = S.difference_noise(mean, floor=0.0) / S.difference_noise(noise, floor=0.0)
    assert (ratio > 0.5) if correlated else (ratio < 0.3)  # white: about 1/5


def _loop_scene():
    """A torso, an arm bent into a loop (plate seen through it), and an arm two pixels from the
    torso (plate seen between them); Lab images on a flat plate."""
    h, w = 90, 90
    plate = np.zeros((h, w, 3), np.float32)
    plate[..., 0] = 70.0
    body = np.zeros((h, w), bool)
    body[20:80, 30:45] = True  # torso
    body[20:26, 45:75] = True  # the arm's loop: top, side, bottom
    body[20:50, 69:75] = True
    body[44:50, 45:75] = True
    body[30:70, 47:51] = False  # (nothing)
    body[55:80, 47:51] = True  # an arm hanging two pixels from the torso (columns 45, 46)
    frame = plate.copy()
    frame[body] = [40.0, 30.0, 20.0]
    return frame, plate, body


def test_clean_up_keeps_the_plate_between_arm_and_body():
    frame, plate, body = _loop_scene()
    c = S.classify(frame, plate, S.BackgroundConfig())
    guided = S.clean_mask(c.foreground, S.BackgroundConfig(), plate=c.unchanged)
    blind = S.clean_mask(c.foreground, S.BackgroundConfig())
    loop = np.zeros_like(body)
    loop[26:44, 45:69] = True
    gap = np.zeros_like(body)
    gap[58:78, 45:47] = True
    assert blind[loop].all() and blind[gap].mean() > 0.5  # an unguided clean-up paints them over
    assert not guided[loop].any() and not guided[gap].any()
    assert (guided == body).all()
    # a gap that is not clear plate (a garment near the threshold) is still closed
    frame2 = frame.copy()
    frame2[gap] = plate[gap] + [4.0, 0.0, 0.0]  # under the threshold (6), over half of it
    c2 = S.classify(frame2, plate, S.BackgroundConfig(region_window=0))
    assert S.clean_mask(c2.foreground, S.BackgroundConfig(), plate=c2.unchanged)[gap].mean() > 0.9


def test_opening_restores_the_outline_and_removes_specks():
    yy, xx = np.mgrid[:60, :60]
    body = np.hypot(xx - 30, yy - 30) <= 12
    body[30, 42:45] = True  # a wrist one pixel wide, two pixels beyond the disc
    specks = np.zeros_like(body)
    specks[5, 5] = specks[50, 8:10] = specks[8, 52] = True
    cfg = S.BackgroundConfig(min_area=0, close_radius=0, fill_holes=False)
    out = S.clean_mask(body | specks, cfg)
    assert not out[specks].any()
    assert (out == body).all()
    plain = S.cv2.morphologyEx((body | specks).astype(np.uint8), S.cv2.MORPH_OPEN, S._disc(1)) > 0
    assert not plain[30, 43:45].any()  # the plain opening takes the wrist
