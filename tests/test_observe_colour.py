"""Colour conversions and differences (thesis 6.2.1) against published data, OpenCV and scikit-image."""

from pathlib import Path

import cv2
import numpy as np
import pytest
import skimage.color as skc

from pipeline.core.errors import InputError
from pipeline.observe import colour as C

SHARMA = Path(__file__).parent / "data" / "ciede2000_sharma2005.csv"


@pytest.fixture(scope="module")
def sharma():
    d = np.loadtxt(SHARMA, delimiter=",", comments="#")
    assert d.shape == (34, 8)
    return d[:, 1:4], d[:, 4:7], d[:, 7]


def test_ciede2000_matches_sharma_table_to_1e4(sharma):
    a, b, expected = sharma
    got = C.delta_e_ciede2000(a, b)
    err = np.abs(got - expected)
    assert err.max() < 1e-4, f"worst pair {err.argmax() + 1}: {got[err.argmax()]} vs {expected[err.argmax()]}"
    # symmetric in its arguments
    np.testing.assert_allclose(C.delta_e_ciede2000(b, a), got, atol=1e-12)


def _turn_hue(lab: np.ndarray, angle: float) -> np.ndarray:
    """``lab`` (N, 3) with its a*b* plane turned by ``angle`` radians: same L* and chroma, hue moved."""
    c, s = np.cos(angle), np.sin(angle)
    out = np.array(lab, dtype=np.float64)
    out[:, 1], out[:, 2] = c * lab[:, 1] - s * lab[:, 2], s * lab[:, 1] + c * lab[:, 2]
    return out


def test_ciede2000_agrees_with_skimage_away_from_the_180_degree_ties(sharma):
    """Where the hues of a pair are exactly 180 degrees apart (Sharma's pairs 10 and 14) the mean hue
    has two values and CIEDE2000 jumps between them; which one a library lands on depends on the last
    bit of its trigonometry (numpy's SIMD code differs between CPUs). So skimage must agree to 1e-9
    everywhere else, and at a tie give one of the two one-sided limits, either one."""
    a, b, expected = sharma
    ours, sk = C.delta_e_ciede2000(a, b), skc.deltaE_ciede2000(a, b)
    below = C.delta_e_ciede2000(a, _turn_hue(b, -1e-7))
    above = C.delta_e_ciede2000(a, _turn_hue(b, 1e-7))
    ties = np.abs(above - below) > 1e-3  # a 1e-7 rad turn of one hue crosses the branch cut
    assert (np.flatnonzero(ties) + 1).tolist() == [10, 14]
    np.testing.assert_allclose(ours[~ties], sk[~ties], atol=1e-9)
    for i in np.flatnonzero(ties):
        limits = (below[i], above[i])
        assert min(abs(expected[i] - x) for x in limits) < 1e-4, f"pair {i + 1}: Sharma is neither limit"
        assert min(abs(sk[i] - x) for x in limits) < 1e-4, f"pair {i + 1}: skimage {sk[i]} vs {limits}"


def test_ciede2000_random_pairs_agree_with_skimage():
    rng = np.random.default_rng(3)
    a = np.column_stack([rng.uniform(0, 100, 500), rng.uniform(-90, 90, (500, 2))])
    b = a + rng.normal(0, 8, a.shape)
    np.testing.assert_allclose(C.delta_e_ciede2000(a, b), skc.deltaE_ciede2000(a, b), atol=1e-9)


def test_cie94_agrees_with_skimage_and_hand_value():
    rng = np.random.default_rng(4)
    a = np.column_stack([rng.uniform(0, 100, 300), rng.uniform(-90, 90, (300, 2))])
    b = a + rng.normal(0, 10, a.shape)
    np.testing.assert_allclose(C.delta_e_cie94(a, b), skc.deltaE_ciede94(a, b), atol=1e-9)
    # hand computation: pure chroma change on the a axis, C1 = 50: dC = 10, SC = 1 + 0.045 * 50
    assert C.delta_e_cie94([50, 50, 0], [50, 40, 0]) == pytest.approx(10 / 3.25, abs=1e-12)
    # pure lightness change is unweighted (SL = 1)
    assert C.delta_e_cie94([60, 20, 5], [50, 20, 5]) == pytest.approx(10.0, abs=1e-12)


def test_lab_l2_baseline():
    assert C.delta_e_lab([50, 3, 4], [50, 0, 0]) == pytest.approx(5.0)
    assert C.delta_e([1, 2, 3], [1, 2, 3], "lab") == 0.0
    with pytest.raises(InputError, match="metric"):
        C.delta_e([0, 0, 0], [0, 0, 0], "cie2001")


def test_rgb_to_lab_against_opencv_float32_and_skimage():
    rng = np.random.default_rng(0)
    rgb = rng.random((4000, 3)).astype(np.float32)
    ours = C.rgb_to_lab(rgb, np.float64)
    # OpenCV's float path interpolates from tables: differences reach ~0.6 on dark colours
    cvl = cv2.cvtColor(rgb[None], cv2.COLOR_RGB2Lab)[0]
    assert np.abs(ours - cvl).max() < 1.0
    assert np.median(np.abs(ours - cvl)) < 0.1
    # scikit-image uses the same equations with a white point rounded differently (0.95047, 1.08883)
    np.testing.assert_allclose(ours, skc.rgb2lab(rgb.astype(np.float64)), atol=0.01)


def test_rgb_to_lab_known_values_and_uint8():
    lab = C.rgb_to_lab(np.array([[1.0, 1, 1], [0, 0, 0], [1, 0, 0]]), np.float64)
    np.testing.assert_allclose(lab[0], [100, 0, 0], atol=1e-3)
    np.testing.assert_allclose(lab[1], [0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(lab[2], [53.24, 80.09, 67.20], atol=0.02)  # sRGB red, D65
    u8 = np.array([[255, 0, 0], [12, 200, 30]], np.uint8)
    np.testing.assert_allclose(C.rgb_to_lab(u8), C.rgb_to_lab(u8.astype(np.float64) / 255), atol=1e-5)
    # the linear segment of f (eq. 6.2.8): very dark colours stay finite and continuous
    dark = np.linspace(0, 0.02, 50)[:, None].repeat(3, 1)
    assert np.all(np.diff(C.rgb_to_lab(dark, np.float64)[:, 0]) > 0)


def test_fast_kernel_matches_reference_and_round_trip():
    rng = np.random.default_rng(1)
    img = rng.random((30, 40, 3))
    np.testing.assert_allclose(C.rgb_to_lab_fast(img), C.rgb_to_lab(img), atol=1e-4)
    u8 = rng.integers(0, 256, (20, 3), dtype=np.uint8)
    np.testing.assert_allclose(C.rgb_to_lab_fast(u8), C.rgb_to_lab(u8), atol=1e-4)
    np.testing.assert_allclose(C.lab_to_rgb(C.rgb_to_lab(img, np.float64)), img, atol=1e-9)
    with pytest.raises(InputError, match="rgb"):
        C.rgb_to_lab_fast(np.zeros((4, 2)))


def test_compiled_ciede2000_matches_sharma_table(sharma):
    a, b, expected = sharma
    got = np.array([C.ciede2000_mean_fast(a[i][None, None], b[i][None])[0] for i in range(34)])
    assert np.abs(got - expected).max() < 1e-4
    rng = np.random.default_rng(8)
    obs = np.column_stack([rng.uniform(0, 100, 300), rng.uniform(-80, 80, (300, 2))])
    syn = obs[None] + rng.normal(0, 6, (5, 300, 3))
    np.testing.assert_allclose(C.ciede2000_mean_fast(syn, obs), C.delta_e_ciede2000(syn, obs[None]).mean(1),
                               rtol=1e-12)
    # pixels that show the background are scored once, with the same result
    bg = np.column_stack([rng.uniform(0, 100, 300), rng.uniform(-80, 80, (300, 2))])
    missed = rng.random((5, 300)) < 0.4
    syn[missed] = np.broadcast_to(bg, syn.shape)[missed]
    want = C.delta_e_ciede2000(syn, obs[None]).mean(1)
    np.testing.assert_allclose(C.ciede2000_mean_fast(syn, obs, bg), want, rtol=1e-12)
    with pytest.raises(InputError, match="background"):
        C.ciede2000_mean_fast(syn, obs, bg[:10])
