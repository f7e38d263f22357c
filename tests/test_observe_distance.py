"""Fast marching (Alg. 11) against its reference, scikit-fmm and the exact EDT; relaxed energy eq. 6.1.1."""

import numpy as np
import pytest
import skfmm
from scipy import ndimage

from pipeline.core.errors import InputError
from pipeline.observe import distance as D


def _blobs(shape=(40, 50), seed=1):
    rng = np.random.default_rng(seed)
    m = np.zeros(shape, bool)
    m[10:25, 15:30] = True
    m[rng.random(shape) < 0.01] = True
    return m


def test_fast_matches_reference_exactly():
    m = _blobs()
    np.testing.assert_array_equal(D.fast_marching(m), D.fast_marching_reference(m))
    rng = np.random.default_rng(2)
    speed = 0.5 + rng.random(m.shape)
    allowed = rng.random(m.shape) > 0.1
    a = D.fast_marching_reference(m, speed=speed, allowed=allowed)
    b = D.fast_marching(m, speed=speed, allowed=allowed)
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)
    assert np.isinf(a[~allowed & ~m]).all()


def test_straight_front_equals_exact_distance():
    src = np.zeros((30, 40), bool)
    src[:, 5] = True
    np.testing.assert_allclose(D.fast_marching(src), ndimage.distance_transform_edt(~src), atol=1e-12)


def test_point_source_first_order_error_bounds():
    p = np.zeros((101, 101), bool)
    p[50, 50] = True
    t = D.fast_marching(p)
    e = ndimage.distance_transform_edt(~p)
    assert t[50, 51] == 1.0 and t[51, 51] == pytest.approx(1 + 1 / np.sqrt(2))
    assert np.all(t >= e - 1e-9)  # first-order marching never underestimates here
    assert (t - e).max() < 1.4  # documented: at most ~1.3 px over 70 px
    rel = (t - e)[e > 0] / e[e > 0]
    assert rel.max() < 0.21 and np.median(rel) < 0.05


def test_signed_distance_equals_scikit_fmm():
    yy, xx = np.mgrid[:60, :70]
    phi = np.hypot(yy - 30.3, xx - 33.7) - 12.2
    np.testing.assert_allclose(D.signed_distance(phi), skfmm.distance(phi, order=1), atol=1e-9)
    phi2 = np.where(_blobs(), -0.5, 0.5)
    np.testing.assert_allclose(D.signed_distance(phi2), skfmm.distance(phi2, order=1), atol=1e-9)
    # and the marcher's distance to a circle is close to the true one
    assert np.abs(D.signed_distance(phi) - phi).max() < 1.0


def test_outside_distance_methods_agree_within_first_order_error():
    m = np.zeros((120, 160), bool)
    m[30:90, 50:100] = True
    edt = D.outside_distance(m, "edt")
    for method in ("fmm", "skfmm"):
        d = D.outside_distance(m, method)
        assert d.dtype == np.float32 and np.all(d[m] == 0)
        assert np.abs(d - edt).max() < 1.5, method
    # axis-aligned neighbours of the rectangle are exact
    assert D.outside_distance(m, "fmm")[60, 110] == pytest.approx(11.0)
    assert np.isinf(D.outside_distance(np.zeros((5, 5), bool))).all()
    assert (D.inside_distance(m)[60, 75] == 25.0) and D.inside_distance(m)[0, 0] == 0
    with pytest.raises(InputError, match="method"):
        D.outside_distance(m, "chamfer")
    with pytest.raises(InputError, match="known"):
        D.fast_marching(np.zeros((4, 4), bool))


def test_relaxation_and_schedule():
    m = np.zeros((40, 40), bool)
    m[15:25, 15:25] = True
    r = D.relax(m, 4.0)
    assert r[20, 20] == 1 and r[20, 26] == pytest.approx(0.5) and r[20, 29] == 0
    np.testing.assert_array_equal(D.relax(m, 0), m.astype(np.float32))
    s = D.RelaxationSchedule(m_first=8.0, layers=5)
    assert [s.m(i) for i in range(5)] == [8.0, 6.0, 4.0, 2.0, 0.0]
    assert s.m(99) == 0.0
    with pytest.raises(InputError, match="layers"):
        D.RelaxationSchedule(layers=0)


def test_relaxed_energy_minimum_and_terms():
    h = w = 60
    yy, xx = np.mgrid[:h, :w]
    disc = lambda cx, r=10: np.hypot(xx - cx, yy - 30) <= r  # noqa: E731
    obs = disc(30)
    d = D.outside_distance(obs)
    rel = D.relax(obs, 6.0, d)
    shifts = np.arange(-8, 9)
    model = np.stack([disc(30 + s) for s in shifts])
    e = D.relaxed_silhouette_energy(model, d, rel, alpha=1.0)
    assert shifts[np.argmin(e)] == 0
    assert np.all(np.diff(e[shifts >= 0]) > 0) and np.all(np.diff(e[shifts <= 0]) < 0)
    # an exact, hard match costs nothing; a model inside the observation pays only coverage
    assert D.relaxed_silhouette_energy(obs, d, D.relax(obs, 0), 1.0)[0] == pytest.approx(0.0)
    small = disc(30, 5)
    e_small = D.relaxed_silhouette_energy(small, d, D.relax(obs, 0), 1.0)[0]
    assert e_small == pytest.approx(1 - small.sum() / obs.sum())
