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
