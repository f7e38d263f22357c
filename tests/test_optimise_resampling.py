"""Resampling schemes (A.2) and the effective sample size (eq. 3.3.6): properties and statistics."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pipeline.core.errors import InputError
from pipeline.optimise import resampling

SCHEMES = list(resampling.SCHEMES)

weights_st = arrays(np.float64, st.integers(1, 60),
                    elements=st.one_of(st.just(0.0), st.floats(1e-12, 1e6))).filter(lambda w: w.sum() > 0)


@pytest.mark.parametrize("scheme", SCHEMES)
@settings(max_examples=80, deadline=None)
@given(w=weights_st, seed=st.integers(0, 2**32 - 1), extra=st.integers(-5, 5))
def test_indexes_in_range_and_counts_sum_to_num(scheme, w, seed, extra):
    num = max(1, w.size + extra)
    idx = resampling.SCHEMES[scheme](w, np.random.default_rng(seed), num)
    assert idx.shape == (num,)
    assert idx.dtype.kind == "i"
    assert idx.min() >= 0 and idx.max() < w.size, f"{scheme}: index out of [0, {w.size})"
    c = resampling.counts(idx, w.size)
    assert c.sum() == num
    assert np.all(c[w == 0] == 0), f"{scheme}: a zero-weight particle was drawn"


@pytest.mark.parametrize("scheme", ["systematic", "stratified", "residual"])
@settings(max_examples=60, deadline=None)
@given(w=weights_st, seed=st.integers(0, 2**32 - 1))
def test_low_variance_schemes_keep_floor_counts(scheme, w, seed):
    """Residual copies floor(N w) deterministically; systematic stays within floor/ceil of N w."""
    n = w.size
    expected = n * w / w.sum()
    c = resampling.counts(resampling.SCHEMES[scheme](w, np.random.default_rng(seed)), n)
    if scheme == "residual":
        assert np.all(c >= np.floor(expected) - 1e-9)
    if scheme == "systematic":
        assert np.all(c >= np.floor(expected - 1e-9)) and np.all(c <= np.ceil(expected + 1e-9))


@pytest.mark.parametrize("scheme", SCHEMES)
def test_unbiased_counts(scheme):
    """E[count_i] = N w_i: mean over 2000 draws within 4 standard errors."""
    rng = np.random.default_rng(1)
    w = rng.random(12) ** 3
    w /= w.sum()
    draws = np.array([resampling.counts(resampling.SCHEMES[scheme](w, rng), 12) for _ in range(2000)])
    mean = draws.mean(axis=0)
    se = np.maximum(draws.std(axis=0), 0.05) / np.sqrt(len(draws))
    assert np.all(np.abs(mean - 12 * w) < 4 * se + 1e-3), (scheme, mean, 12 * w)


def test_effective_sample_size():
    assert resampling.effective_sample_size(np.ones(7)) == pytest.approx(7.0)
    assert resampling.effective_sample_size(np.r_[1.0, np.zeros(9)]) == pytest.approx(1.0)
    w = np.array([0.5, 0.25, 0.25])
    assert resampling.effective_sample_size(w) == pytest.approx(1 / (0.25 + 0.0625 + 0.0625))


@pytest.mark.parametrize("bad", [np.array([]), np.array([1.0, -1.0]), np.array([0.0, 0.0]),
                                 np.array([1.0, np.nan])])
def test_bad_weights_raise(bad):
    with pytest.raises(InputError, match="weights"):
        resampling.systematic(bad, np.random.default_rng(0))


def test_unknown_scheme():
    with pytest.raises(InputError, match="resampling"):
        resampling.get_scheme("roulette")
