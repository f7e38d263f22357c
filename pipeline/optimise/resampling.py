"""Resampling schemes for particle filters (appendix A.2) and the effective sample size (eq. 3.3.6).

Each scheme takes normalised weights ``w : (N,)`` (non-negative, summing to 1) and returns ``M``
parent indexes (``M = N`` by default) in ``[0, N)``; parent ``i`` is drawn about ``M w_i`` times:

- multinomial: ``M`` independent draws from the categorical distribution ``w``;
- stratified: one uniform draw in each of the ``M`` strata ``[j/M, (j+1)/M)``;
- systematic: one uniform ``u`` and the comb ``(u + j) / M`` (lowest variance of the four here,
  the default of the filters);
- residual: ``floor(M w_i)`` copies deterministically, the remainder multinomially from the residuals.

Indexes come back sorted ascending (multinomial and residual included), so that children of one
parent are adjacent.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from pipeline.core.errors import InputError

Resampler = Callable[[np.ndarray, np.random.Generator, int | None], np.ndarray]


def _check(weights: np.ndarray, num: int | None) -> tuple[np.ndarray, int]:
    w = np.asarray(weights, dtype=np.float64).reshape(-1)
    if w.size == 0:
        raise InputError("need at least one weight", field="weights")
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise InputError("weights must be finite and non-negative", field="weights")
    s = w.sum()
    if s <= 0:
        raise InputError("weights sum to zero", field="weights")
    m = w.size if num is None else int(num)
    if m < 1:
        raise InputError(f"must be positive, not {num!r}", field="num")
    return w / s, m


def _cumulative(w: np.ndarray) -> np.ndarray:
    c = np.cumsum(w)
    c[-1] = 1.0  # guard against round-off: every u < 1 finds a parent
    return c


def _search(c: np.ndarray, u: np.ndarray) -> np.ndarray:
    # side="right": u exactly on a boundary c[i] belongs to parent i + 1, so zero weights never win
    return np.minimum(np.searchsorted(c, u, side="right"), c.size - 1)


def multinomial(weights: np.ndarray, rng: np.random.Generator, num: int | None = None) -> np.ndarray:
    """Multinomial resampling: ``num`` i.i.d. draws, (num,) int64 sorted indexes."""
    w, m = _check(weights, num)
    return np.sort(_search(_cumulative(w), rng.random(m)))


def stratified(weights: np.ndarray, rng: np.random.Generator, num: int | None = None) -> np.ndarray:
    """Stratified resampling: ``u_j = (j + U_j) / M`` with independent ``U_j ~ U[0, 1)``."""
    w, m = _check(weights, num)
    u = (np.arange(m) + rng.random(m)) / m
    return _search(_cumulative(w), u)


def systematic(weights: np.ndarray, rng: np.random.Generator, num: int | None = None) -> np.ndarray:
    """Systematic resampling: ``u_j = (j + U) / M`` with one ``U ~ U[0, 1)``."""
    w, m = _check(weights, num)
    u = (np.arange(m) + rng.random()) / m
    return _search(_cumulative(w), u)


def residual(weights: np.ndarray, rng: np.random.Generator, num: int | None = None) -> np.ndarray:
    """Residual resampling: ``floor(M w_i)`` copies of each, the rest multinomially from the residuals."""
    w, m = _check(weights, num)
    # a small tolerance keeps whole copies whole: M w_i = 0.99999999999 from normalisation rounding
    # is one copy, not zero (found by hypothesis with equal weights)
    counts = np.floor(m * w + 1e-9).astype(np.int64)
    if counts.sum() > m:
        counts = np.floor(m * w).astype(np.int64)
    rest = m - int(counts.sum())
    if rest > 0:
        resid = np.maximum(m * w - counts, 0.0)
        extra = _search(_cumulative(resid / resid.sum()), rng.random(rest))
        counts += np.bincount(extra, minlength=w.size)
    return np.repeat(np.arange(w.size), counts)


SCHEMES: dict[str, Resampler] = {
    "multinomial": multinomial,
    "stratified": stratified,
    "systematic": systematic,
    "residual": residual,
}


def get_scheme(name: str) -> Resampler:
    """The resampling function called ``name`` (one of :data:`SCHEMES`)."""
    if name not in SCHEMES:
        raise InputError(f"unknown scheme {name!r}; choose one of {', '.join(SCHEMES)}", field="resampling")
    return SCHEMES[name]


def effective_sample_size(weights: np.ndarray) -> float:
    """``N_eff = 1 / sum_i w_i^2`` for normalised weights (eq. 3.3.6); in ``[1, N]``."""
    w = np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    return float(1.0 / np.dot(w, w))


def counts(indexes: np.ndarray, n: int) -> np.ndarray:
    """(n,) number of children of each parent for the given indexes."""
    return np.bincount(np.asarray(indexes, dtype=np.int64), minlength=n)
