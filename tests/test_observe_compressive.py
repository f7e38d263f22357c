"""Compressive evaluation (7.3): Haar wavelets, K-sparse selection, distance-preserving measurements."""

import itertools

import numpy as np
import pytest
import pywt

from pipeline.core.errors import InputError
from pipeline.observe import compressive as cs


def test_haar_is_orthonormal_and_8_levels():
    rng = np.random.default_rng(0)
    imgs = rng.standard_normal((3, 64, 80))
    w = cs.haar_coefficients(imgs)
    assert w.shape == (3, 256 * 256)  # zero-padded to multiples of 2**8
    np.testing.assert_allclose(np.linalg.norm(w, axis=1), np.linalg.norm(imgs.reshape(3, -1), axis=1))
    d = np.linalg.norm(w[0] - w[1])
    assert d == pytest.approx(np.linalg.norm(imgs[0] - imgs[1]))
    coeffs = pywt.wavedec2(np.pad(imgs[0], ((0, 192), (0, 176))), "haar", mode="periodization", level=8)
    assert len(coeffs) == 9  # approximation + 8 detail levels
    np.testing.assert_allclose(w[0, :1], coeffs[0].ravel())
    # a constant image is one approximation coefficient
    wc = cs.haar_coefficients(np.ones((256, 256)))
    assert np.count_nonzero(np.abs(wc) > 1e-9) == 1


def test_k_sparse_keeps_largest():
    w = np.array([[0.1, -5, 3, 0.2, -0.3], [1, 2, 3, 4, 5]])
    np.testing.assert_array_equal(cs.k_sparse(w, 2), [[0, -5, 3, 0, 0], [0, 0, 0, 4, 5]])
    np.testing.assert_array_equal(cs.k_sparse(w, 9), w)
    assert not cs.k_sparse(w, 0).any()


def test_measurement_counts():
    # M >= 4 ln P / (eps^2/2 - eps^3/3): P = 20 points, eps = 0.3 -> 333
    assert cs.jl_measurements(20, 0.3) == 333
    assert cs.jl_measurements(20, 0.3, n=100) == 100
    assert cs.sparse_measurements(100, 10000, c=2.0) == int(np.ceil(2 * 100 * np.log(100)))
    assert cs.sparse_measurements(30000, 76800) == int(np.ceil(2 * 30000 * np.log(76800 / 30000)))
    with pytest.raises(InputError, match="eps"):
        cs.jl_measurements(10, 1.5)


@pytest.mark.parametrize("kind", ["gaussian", "structured", "sparse"])
def test_pairwise_distances_within_lemma_bound(kind):
    n, k, p, eps = 4096, 40, 20, 0.3
    m = cs.jl_measurements(p, eps)
    rng = np.random.default_rng(7)
    pts = np.zeros((p, n))
    for i in range(p):
        pts[i, rng.choice(n, k, replace=False)] = rng.standard_normal(k)
    make = {"gaussian": cs.GaussianMeasurement, "structured": cs.StructuredMeasurement,
            "sparse": cs.SparseSignMeasurement}[kind]
    phi = make(m, n, rng)
    y = phi(pts)
    assert y.shape == (p, m)
    ratios = [np.linalg.norm(y[i] - y[j]) ** 2 / np.linalg.norm(pts[i] - pts[j]) ** 2
              for i, j in itertools.combinations(range(p), 2)]
    assert min(ratios) > 1 - eps and max(ratios) < 1 + eps, (min(ratios), max(ratios))
    # and the spread is genuinely random, not an identity in disguise
    assert np.std(ratios) > 0.01


def test_rows_orthogonal_and_no_dense_matrix_for_large_sizes():
    g = cs.GaussianMeasurement(50, 400, 0)
    np.testing.assert_allclose(g.matrix @ g.matrix.T, (400 / 50) * np.eye(50), atol=1e-9)
    s = cs.StructuredMeasurement(50, 400, 0)
    rows = s(np.eye(400)).T  # (M, N) as a matrix, only for the test
    np.testing.assert_allclose(rows @ rows.T, (400 / 50) * np.eye(50), atol=1e-9)
    big = cs.make_measurement(30000, 76800, 0)
    assert isinstance(big, cs.StructuredMeasurement)
    assert big.signs.nbytes + big.rows.nbytes < 2e6
    with pytest.raises(InputError, match="dense"):
        cs.GaussianMeasurement(30000, 76800, 0)
    sp = cs.make_measurement(2000, 65536, 0, kind="sparse")
    assert isinstance(sp, cs.SparseSignMeasurement) and sp.rows.shape == (65536, 8)
    assert all(len(set(r)) == 8 for r in sp.rows[:500])  # distinct rows per column
    basis = np.zeros((50, 65536))
    basis[np.arange(50), np.arange(50) * 1000] = 1.0
    np.testing.assert_allclose(np.linalg.norm(sp(basis), axis=1), 1.0)  # unit columns


def test_schedule_follows_thesis_levels():
    s = cs.CompressiveSchedule(scale_to_image=False)
    n = 320 * 240
    assert [s.k(m, n) for m in range(10)] == [2805] * 3 + [4345] * 2 + [12086] * 3 + [30000] * 2
    scaled = cs.CompressiveSchedule()
    assert scaled.k(0, 160 * 120) == round(2805 / 4)
    assert all(scaled.m(m, n) <= n for m in range(10))
    with pytest.raises(InputError, match="ks"):
        cs.CompressiveSchedule(ks=(5, 3))


def test_single_level_is_the_thesis_k_and_m():
    # 7.3.2: M = (4 + 2 beta) / (sigma^2/2 + sigma^3/3) ln(#Q) with #Q = 2521260, sigma 0.1, beta 1
    assert cs.THESIS_SINGLE_M == 16583
    s = cs.single_level(layers=10)
    n = 512 * 256
    assert {s.k(m, n, 320 * 240) for m in range(10)} == {30000}
    assert {s.m(m, n, 320 * 240) for m in range(10)} == {16583}
    assert s.m(0, n, 100 * 80) == 100 * 80  # never more measurements than pixels
    with pytest.raises(InputError, match="m_fixed"):
        cs.CompressiveSchedule(m_fixed=0)


def test_compressive_energy_minimum_at_alignment():
    h, w = 64, 64
    yy, xx = np.mgrid[:h, :w]
    obs = 30.0 * ((xx - 32) ** 2 + (yy - 32) ** 2 < 100)
    shifts = np.arange(-6, 7)
    models = np.stack([30.0 * ((xx - 32 - s) ** 2 + (yy - 32) ** 2 < 100) for s in shifts])
    k = 300
    n = 256 * 256
    phi = cs.StructuredMeasurement(cs.sparse_measurements(k, n), n, 0)
    y_obs = phi(cs.k_sparse(cs.haar_coefficients(obs), k))
    e = cs.compressive_energy(y_obs, phi(cs.k_sparse(cs.haar_coefficients(models), k)))
    assert shifts[np.argmin(e)] == 0 and e[shifts == 0][0] == pytest.approx(0.0, abs=1e-12)
    assert e[0] > e[3] > e[6]
    diff = cs.difference_image(np.ones((2, 2, 3)), np.zeros((2, 2, 3)))
    np.testing.assert_array_equal(diff, np.ones((2, 2)))


def test_fast_haar_k_sparse_matches_reference():
    rng = np.random.default_rng(5)
    imgs = np.zeros((2, 3, 50, 70))
    imgs[..., 10:40, 20:50] = rng.standard_normal((2, 3, 30, 30))
    np.testing.assert_allclose(cs.haar_k_sparse(imgs, 0), cs.haar_coefficients(imgs), atol=1e-12)
    fast = cs.haar_k_sparse(imgs, 300)
    np.testing.assert_allclose(fast, cs.k_sparse(cs.haar_coefficients(imgs), 300), atol=1e-12)
    assert (np.count_nonzero(fast, axis=-1) == 300).all()
    # fewer non-zeros than K: nothing dropped
    tiny = np.zeros((1, 16, 16))
    tiny[0, 3, 4] = 1.0
    np.testing.assert_allclose(cs.haar_k_sparse(tiny, 100), cs.haar_coefficients(tiny), atol=1e-12)


def test_schedule_measurements_use_pixel_count():
    s = cs.CompressiveSchedule()
    n, p = 256 * 256, 160 * 120
    k0, k9 = s.k(0, n, p), s.k(9, n, p)
    assert (k0, k9) == (round(2805 * p / 76800), 7500)
    assert s.m(0, n, p) == int(np.ceil(k0 * np.log(p / k0)))
    assert s.m(9, n, p) / p == pytest.approx(7500 * np.log(p / 7500) / p, abs=1e-4)


def test_sparse_pairs_path_matches_dense():
    rng = np.random.default_rng(9)
    imgs = np.zeros((2, 2, 60, 90), np.float32)
    imgs[..., 12:44, 30:71] = rng.standard_normal((2, 2, 32, 41))
    n = cs.haar_coefficients(imgs[0, 0]).shape[-1]
    for k in (7, 500, 10**6):
        idx, val = cs.haar_k_sparse_pairs(imgs, min(k, n))
        np.testing.assert_allclose(cs.pairs_to_dense(idx, val, n), cs.haar_k_sparse(imgs, k), atol=1e-5)
    phi = cs.SparseSignMeasurement(300, n, 0)
    idx, val = cs.haar_k_sparse_pairs(imgs, 400)
    np.testing.assert_allclose(phi.apply_pairs(idx, val), phi(cs.pairs_to_dense(idx, val, n)), atol=1e-9)
    empty_idx, empty_val = cs.haar_k_sparse_pairs(np.zeros((1, 20, 20)), 5)
    assert not empty_val.any()


def _unfused(d, k, phi, y_obs):
    """The two-step reference of the fused kernel: pairs, measurement, eq. 7.3.4 per view."""
    y = phi.apply_pairs(*cs.haar_k_sparse_pairs(d, k))
    return np.stack([cs.compressive_energy(y_obs[v], y[:, v]) for v in range(d.shape[1])], axis=1)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_fused_sparse_energy_matches_unfused(dtype):
    rng = np.random.default_rng(11)
    n_img, vw, h, w = 5, 3, 60, 90
    d = np.zeros((n_img, vw, h, w), dtype)
    for i in range(n_img):  # boxes of different sizes and places, one image empty
        if i == 2:
            continue
        y0, x0 = rng.integers(0, 30, 2)
        d[i, :, y0 : y0 + 25, x0 : x0 + 40] = rng.standard_normal((vw, 25, 40))
    n = cs.haar_coefficients(d[0, 0]).shape[-1]
    obs = np.zeros((vw, h, w))
    obs[:, 10:50, 20:70] = rng.standard_normal((vw, 40, 50))
    for k, m in ((7, 40), (300, 900), (10**5, 2000)):  # K below, near and above the non-zeros
        k = min(k, n)
        phi = cs.SparseSignMeasurement(m, n, rng)
        y_obs = phi.apply_pairs(*cs.haar_k_sparse_pairs(obs, k))
        ref = _unfused(d, k, phi, y_obs)
        np.testing.assert_allclose(cs.fused_sparse_energy(d, k, phi, y_obs), ref, rtol=1e-12, atol=1e-14)
        # the model-over-sentinel form: difference against the background where covered
        bg = rng.uniform(0, 100, (vw, h, w)).astype(dtype)
        cover = d != 0
        img = np.where(cover, d + bg, dtype(-1000.0)).astype(dtype)
        diff = np.where(img > -500.0, img - bg[None], dtype(0.0))
        got = cs.fused_sparse_energy(img, k, phi, y_obs, background=bg, cover=-500.0)
        np.testing.assert_allclose(got, _unfused(diff, k, phi, y_obs), rtol=1e-12, atol=1e-14)
    with pytest.raises(InputError, match="phi"):
        cs.fused_sparse_energy(np.zeros((1, vw, 300, 300)), 5, phi, y_obs)  # 512 x 512 padded
    with pytest.raises(InputError, match="y_obs"):
        cs.fused_sparse_energy(d, 5, phi, y_obs[:2])
