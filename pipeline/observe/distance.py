"""Distance maps by fast marching, and the relaxed silhouette energy (thesis 6.1).

Fast marching (Alg. 11) solves the eikonal equation ``|grad T| = 1 / F`` on the pixel grid (unit
spacing, 4-neighbour first-order upwind stencil) outward from a set of *known* pixels. With ``F = 1``
the arrival time ``T`` is a distance in pixels. Two implementations compute the same numbers:

- :func:`fast_marching_reference`: the algorithm as written, a Python ``heapq`` loop (slow, readable);
- :func:`fast_marching`: the same in numba with an array binary heap (fast), tested equal to 1e-12.

Initialisation
--------------
``known`` pixels start frozen with ``times`` (0 for plain source pixels). :func:`interface_times`
gives the sub-pixel start values scikit-fmm uses for a level set ``phi`` (the distance to the zero
crossing by linear interpolation along each axis, combined as ``1/d^2 = sum 1/d_axis^2``), so that
:func:`signed_distance` and ``skfmm.distance(phi, order=1)`` compute the same arrival times.

Distance maps used by the likelihoods (arrays ``(H, W)`` float32, pixels):

- ``outside_distance(mask)``: 0 on the silhouette, the arrival time from it outside (``D_s`` of
  eq. 6.1.1: how far a model pixel lies outside the observed silhouette);
- ``inside_distance(mask)``: 0 off the silhouette, the arrival time from the background inside.

``method="fmm"`` (our marcher), ``"edt"`` (exact Euclidean distance,
``scipy.ndimage.distance_transform_edt``) or ``"skfmm"``. First-order fast marching overestimates
oblique distances: for a point source by 21 % at the diagonal neighbour (``1 + 1/sqrt 2`` instead of
``sqrt 2``) and by at most about 1.4 px at 70 px (measured in the tests); along a straight
axis-aligned boundary it equals the exact distance. ``signed_distance`` agrees with
``skfmm.distance(order=1)`` to 1e-12. Speed at 320x240 here: EDT ~4 ms, our marcher ~60-80 ms,
so the likelihoods default to ``"edt"`` for their per-frame maps; the marcher serves the arrival
times that need a speed map or a restricted domain.
"""

from __future__ import annotations

import heapq
import logging
from dataclasses import dataclass

import numba as nb
import numpy as np
from scipy import ndimage

from pipeline.core.errors import InputError

log = logging.getLogger(__name__)

_FAR, _TRIAL, _KNOWN = 0, 1, 2


def _solve_quadratic(ta: float, tb: float, f: float) -> float:
    """Upwind update at a pixel from the smallest known neighbours along x (``ta``) and y (``tb``).

    Solves ``(T - ta)^2 + (T - tb)^2 = 1/f^2`` for ``T >= max(ta, tb)``; falls back to the
    one-sided ``min(ta, tb) + 1/f`` when the neighbours are too far apart (eq. of Alg. 11, step 3).
    """
    h = 1.0 / f
    lo, hi = (ta, tb) if ta <= tb else (tb, ta)
    if hi == np.inf or hi - lo >= h:
        return lo + h
    s = lo + hi
    return 0.5 * (s + np.sqrt(s * s - 2.0 * (lo * lo + hi * hi - h * h)))


def _neighbour_min(t: np.ndarray, state: np.ndarray, i: int, j: int) -> tuple[float, float]:
    h, w = t.shape
    ta = np.inf
    if j > 0 and state[i, j - 1] == _KNOWN:
        ta = t[i, j - 1]
    if j < w - 1 and state[i, j + 1] == _KNOWN:
        ta = min(ta, t[i, j + 1])
    tb = np.inf
    if i > 0 and state[i - 1, j] == _KNOWN:
        tb = t[i - 1, j]
    if i < h - 1 and state[i + 1, j] == _KNOWN:
        tb = min(tb, t[i + 1, j])
    return float(ta), float(tb)


def _check_inputs(known: np.ndarray, times: np.ndarray | None, speed: np.ndarray | float,
                  allowed: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    known = np.asarray(known, dtype=bool)
    if known.ndim != 2:
        raise InputError(f"expected a (H, W) mask, got shape {known.shape}", field="known")
    if not known.any():
        raise InputError("no known (source) pixel: the arrival time is undefined", field="known")
    t0 = np.zeros(known.shape) if times is None else np.asarray(times, dtype=np.float64)
    if t0.shape != known.shape:
        raise InputError(f"expected shape {known.shape}, got {t0.shape}", field="times")
    f = np.broadcast_to(np.asarray(speed, dtype=np.float64), known.shape)
    if np.any(f <= 0) or not np.all(np.isfinite(f)):
        raise InputError("speed must be finite and > 0 everywhere", field="speed")
    ok = np.ones(known.shape, bool) if allowed is None else np.asarray(allowed, dtype=bool)
    if ok.shape != known.shape:
        raise InputError(f"expected shape {known.shape}, got {ok.shape}", field="allowed")
    return known, t0, np.ascontiguousarray(f), ok | known


def fast_marching_reference(
    known: np.ndarray,
    times: np.ndarray | None = None,
    speed: np.ndarray | float = 1.0,
    allowed: np.ndarray | None = None,
) -> np.ndarray:
    """Fast marching (Alg. 11), the readable reference.

    Parameters
    ----------
    known : (H, W) bool, the initially frozen pixels (sources).
    times : (H, W) float, start times of the known pixels (0 where ``None``).
    speed : scalar or (H, W) float > 0, the front speed ``F`` (pixels per unit time).
    allowed : (H, W) bool, pixels the front may enter (all where ``None``); others stay ``inf``.

    Returns
    -------
    (H, W) float64 arrival times; ``inf`` where the front never arrives.
    """
    known, t0, f, ok = _check_inputs(known, times, speed, allowed)
    h, w = known.shape
    t = np.full((h, w), np.inf)
    state = np.full((h, w), _FAR, dtype=np.int8)
    t[known] = t0[known]
    state[known] = _KNOWN
    heap: list[tuple[float, int, int]] = []

    def update(i: int, j: int) -> None:
        if state[i, j] == _KNOWN or not ok[i, j]:
            return
        ta, tb = _neighbour_min(t, state, i, j)
        cand = _solve_quadratic(ta, tb, f[i, j])
        if cand < t[i, j]:
            t[i, j] = cand
            state[i, j] = _TRIAL
            heapq.heappush(heap, (cand, i, j))

    # step 1-2: the narrow band around the known set
    for i, j in zip(*np.nonzero(known), strict=True):
        for di, dj in ((0, -1), (0, 1), (-1, 0), (1, 0)):
            ni, nj = i + di, j + dj
            if 0 <= ni < h and 0 <= nj < w:
                update(ni, nj)
    # step 3: freeze the smallest trial time, update its neighbours, repeat
    while heap:
        tv, i, j = heapq.heappop(heap)
        if state[i, j] == _KNOWN or tv > t[i, j]:
            continue  # stale heap entry
        state[i, j] = _KNOWN
        for di, dj in ((0, -1), (0, 1), (-1, 0), (1, 0)):
            ni, nj = i + di, j + dj
            if 0 <= ni < h and 0 <= nj < w:
                update(ni, nj)
    return t


# ------------------------------------------------------------------------------------------------
# numba version: same algorithm, array binary heap with lazy deletion
# ------------------------------------------------------------------------------------------------


@nb.njit(cache=True)
def _heap_push(hk, hi, n, key, idx):  # pragma: no cover - numba
    k = n
    hk[k] = key
    hi[k] = idx
    while k > 0:
        p = (k - 1) >> 1
        if hk[p] <= hk[k]:
            break
        hk[p], hk[k] = hk[k], hk[p]
        hi[p], hi[k] = hi[k], hi[p]
        k = p
    return n + 1


@nb.njit(cache=True)
def _heap_pop(hk, hi, n):  # pragma: no cover - numba
    key = hk[0]
    idx = hi[0]
    n -= 1
    hk[0] = hk[n]
    hi[0] = hi[n]
    k = 0
    while True:
        c = 2 * k + 1
        if c >= n:
            break
        if c + 1 < n and hk[c + 1] < hk[c]:
            c += 1
        if hk[k] <= hk[c]:
            break
        hk[c], hk[k] = hk[k], hk[c]
        hi[c], hi[k] = hi[k], hi[c]
        k = c
    return key, idx, n


@nb.njit(cache=True)
def _update(t, state, f, ok, i, j, hk, hi, n):  # pragma: no cover - numba
    h, w = t.shape
    if state[i, j] == 2 or not ok[i, j]:
        return n
    ta = np.inf
    if j > 0 and state[i, j - 1] == 2:
        ta = t[i, j - 1]
    if j < w - 1 and state[i, j + 1] == 2:
        ta = min(ta, t[i, j + 1])
    tb = np.inf
    if i > 0 and state[i - 1, j] == 2:
        tb = t[i - 1, j]
    if i < h - 1 and state[i + 1, j] == 2:
        tb = min(tb, t[i + 1, j])
    hh = 1.0 / f[i, j]
    lo = min(ta, tb)
    hi_ = max(ta, tb)
    if hi_ == np.inf or hi_ - lo >= hh:
        cand = lo + hh
    else:
        s = lo + hi_
        cand = 0.5 * (s + np.sqrt(s * s - 2.0 * (lo * lo + hi_ * hi_ - hh * hh)))
    if cand < t[i, j]:
        t[i, j] = cand
        state[i, j] = 1
        n = _heap_push(hk, hi, n, cand, i * w + j)
    return n


@nb.njit(cache=True)
def _march(t, state, f, ok):  # pragma: no cover - numba
    h, w = t.shape
    cap = 4 * h * w + 4
    hk = np.empty(cap)
    hi = np.empty(cap, dtype=np.int64)
    n = 0
    for i in range(h):
        for j in range(w):
            if state[i, j] == 2:
                if j > 0:
                    n = _update(t, state, f, ok, i, j - 1, hk, hi, n)
                if j < w - 1:
                    n = _update(t, state, f, ok, i, j + 1, hk, hi, n)
                if i > 0:
                    n = _update(t, state, f, ok, i - 1, j, hk, hi, n)
                if i < h - 1:
                    n = _update(t, state, f, ok, i + 1, j, hk, hi, n)
    while n > 0:
        key, idx, n = _heap_pop(hk, hi, n)
        i = idx // w
        j = idx - i * w
        if state[i, j] == 2 or key > t[i, j]:
            continue
        state[i, j] = 2
        if j > 0:
            n = _update(t, state, f, ok, i, j - 1, hk, hi, n)
        if j < w - 1:
            n = _update(t, state, f, ok, i, j + 1, hk, hi, n)
        if i > 0:
            n = _update(t, state, f, ok, i - 1, j, hk, hi, n)
        if i < h - 1:
            n = _update(t, state, f, ok, i + 1, j, hk, hi, n)


def fast_marching(
    known: np.ndarray,
    times: np.ndarray | None = None,
    speed: np.ndarray | float = 1.0,
    allowed: np.ndarray | None = None,
) -> np.ndarray:
    """Fast marching (Alg. 11), numba version of :func:`fast_marching_reference` (same arguments)."""
    known, t0, f, ok = _check_inputs(known, times, speed, allowed)
    t = np.full(known.shape, np.inf)
    t[known] = t0[known]
    state = np.where(known, np.int8(_KNOWN), np.int8(_FAR))
    _march(t, state, f, np.ascontiguousarray(ok))
    return t


# ------------------------------------------------------------------------------------------------
# level sets, distance maps
# ------------------------------------------------------------------------------------------------


def interface_times(phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels next to the zero level set of ``phi`` and their unsigned distance to it.

    Along each axis the crossing with a neighbour of opposite sign is found by linear interpolation
    (``d = phi_i / (phi_i - phi_n)``, the nearer side kept); the axes combine as
    ``1/d^2 = sum_axes 1/d_axis^2`` (scikit-fmm's first-order initialisation). Pixels with
    ``phi == 0`` get 0.

    Returns
    -------
    known : (H, W) bool, the interface pixels.
    times : (H, W) float64, their distance (pixels), 0 elsewhere.
    """
    phi = np.asarray(phi, dtype=np.float64)
    inv = np.zeros(phi.shape)
    zero = phi == 0
    for axis in (0, 1):
        dmin = np.full(phi.shape, np.inf)
        for shift in (1, -1):
            nb_ = np.roll(phi, shift, axis=axis)
            valid = np.ones(phi.shape, bool)
            edge = [slice(None)] * 2
            edge[axis] = 0 if shift == 1 else -1
            valid[tuple(edge)] = False
            cross = valid & (phi * nb_ < 0)
            with np.errstate(divide="ignore", invalid="ignore"):
                d = np.where(cross, phi / (phi - nb_), np.inf)
            dmin = np.minimum(dmin, d)
        with np.errstate(divide="ignore"):
            inv += np.where(np.isfinite(dmin), 1.0 / dmin**2, 0.0)
    known = (inv > 0) | zero
    with np.errstate(divide="ignore"):
        times = np.where(zero, 0.0, np.where(inv > 0, 1.0 / np.sqrt(inv), 0.0))
    return known, times


def signed_distance(phi: np.ndarray) -> np.ndarray:
    """Signed distance to the zero level set of ``phi`` by fast marching (negative where ``phi < 0``).

    Computes the same arrival times as ``skfmm.distance(phi, order=1)``.
    """
    phi = np.asarray(phi, dtype=np.float64)
    if phi.ndim != 2:
        raise InputError(f"expected (H, W), got shape {phi.shape}", field="phi")
    known, times = interface_times(phi)
    if not known.any():
        raise InputError("phi has no zero crossing", field="phi")
    out = np.empty(phi.shape)
    for sign, region in ((1.0, phi >= 0), (-1.0, phi < 0)):
        t = fast_marching(known & region, times, allowed=region)
        out[region] = sign * t[region]
    return out


_METHODS = ("fmm", "edt", "skfmm")


def outside_distance(mask: np.ndarray, method: str = "fmm") -> np.ndarray:
    """Distance (pixels, float32) from each pixel to the nearest silhouette pixel; 0 on the silhouette.

    ``method``: ``"fmm"`` (arrival time of our marcher from the silhouette pixels), ``"edt"``
    (exact Euclidean, pixel centre to pixel centre) or ``"skfmm"`` (scikit-fmm travel time from the
    same source pixels). An empty mask gives a map of ``inf``.
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2:
        raise InputError(f"expected a (H, W) mask, got shape {mask.shape}", field="mask")
    if method not in _METHODS:
        raise InputError(f"unknown method {method!r}; choose one of {_METHODS}", field="method")
    if not mask.any():
        return np.full(mask.shape, np.inf, dtype=np.float32)
    if mask.all():
        return np.zeros(mask.shape, dtype=np.float32)
    if method == "edt":
        return ndimage.distance_transform_edt(~mask).astype(np.float32)
    if method == "skfmm":
        return _skfmm_from_sources(mask).astype(np.float32)
    return fast_marching(mask).astype(np.float32)


def inside_distance(mask: np.ndarray, method: str = "fmm") -> np.ndarray:
    """Distance from each silhouette pixel to the nearest background pixel; 0 off the silhouette."""
    return outside_distance(~np.asarray(mask, dtype=bool), method=method)


def _skfmm_from_sources(sources: np.ndarray) -> np.ndarray:
    """Outside distance by scikit-fmm (first order), for cross-checks.

    scikit-fmm marches from a level set, not from pixels: the zero crossing of
    ``phi = -0.5 / +0.5`` (sources / rest) lies half a pixel outside the source pixels, so its
    distance plus 0.5 approximates the distance to the source pixel centres (exactly so along
    straight axis-aligned fronts; within the first-order error elsewhere). 0 on the sources.
    """
    import skfmm

    phi = np.where(sources, -0.5, 0.5)
    d = np.asarray(skfmm.distance(phi, order=1)) + 0.5
    return np.where(sources, 0.0, np.maximum(d, 0.0))


# ------------------------------------------------------------------------------------------------
# relaxation and the relaxed silhouette energy (eq. 6.1.1)
# ------------------------------------------------------------------------------------------------


def relax(mask: np.ndarray, m: float, dist_out: np.ndarray | None = None) -> np.ndarray:
    """Relaxed silhouette ``rel(y, m)``: 1 on the silhouette, falling linearly to 0 at ``m`` pixels out.

    ``rel(y, m)(p) = max(0, 1 - D_s(p) / m)`` with ``D_s`` the outside distance (fast-marching
    arrival time) of ``y``; ``m = 0`` gives the hard silhouette back. float32 (H, W).
    """
    mask = np.asarray(mask, dtype=bool)
    if not (np.isfinite(m) and m >= 0):
        raise InputError(f"relaxation must be finite and >= 0, got {m!r}", field="m")
    if m == 0:
        return mask.astype(np.float32)
    d = outside_distance(mask) if dist_out is None else np.asarray(dist_out)
    return np.clip(1.0 - d / m, 0.0, 1.0).astype(np.float32)


@dataclass(frozen=True)
class RelaxationSchedule:
    """Relaxation width ``m`` per annealing layer (6.1): wide early, hard silhouettes at the end.

    ``m(layer) = m_first * (1 - layer / (layers - 1)) ** power`` pixels, at the observation's
    resolution; ``layers`` is the number of annealing layers.
    """

    m_first: float = 8.0
    layers: int = 10
    power: float = 1.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.m_first) and self.m_first >= 0):
            raise InputError(f"must be finite and >= 0, got {self.m_first!r}", field="m_first")
        if not (isinstance(self.layers, int) and self.layers >= 1):
            raise InputError(f"must be an int >= 1, got {self.layers!r}", field="layers")
        if not (np.isfinite(self.power) and self.power > 0):
            raise InputError(f"must be > 0, got {self.power!r}", field="power")

    def m(self, layer: int) -> float:
        """Relaxation width (pixels) at annealing layer ``layer`` (0-based, clipped to the range)."""
        if self.layers == 1:
            return 0.0
        frac = min(max(layer, 0), self.layers - 1) / (self.layers - 1)
        return float(self.m_first * (1.0 - frac) ** self.power)


def relaxed_silhouette_energy(
    model: np.ndarray,
    dist_out: np.ndarray,
    relaxed: np.ndarray,
    alpha: float = 1.0,
) -> np.ndarray:
    """Relaxed silhouette energy, eq. 6.1.1: ``1/Nv sum_v D_s(v) + alpha D_c(rel(y, m), x)``.

    Parameters
    ----------
    model : (N, H, W) bool, model silhouettes ``x`` (the ``Nv`` model pixels are its samples ``v``).
    dist_out : (H, W) float, ``D_s``: outside distance of the observed silhouette ``y`` (pixels).
    relaxed : (H, W) float in [0, 1], ``rel(y, m)``.
    alpha : weight of the coverage term.

    Returns
    -------
    (N,) float64. The first term is the mean distance of model pixels outside the observation
    (pixels); ``D_c(r, x) = sum_p r(p) (1 - x(p)) / sum_p r(p)`` is the share of the relaxed
    observation the model leaves uncovered (0 when covered, 1 when the model misses it entirely).
    An empty model silhouette scores its first term as the image diagonal.
    """
    x = np.asarray(model, dtype=bool)
    if x.ndim == 2:
        x = x[None]
    n = x.shape[0]
    flat = x.reshape(n, -1)
    d = np.asarray(dist_out, dtype=np.float64).ravel()
    r = np.asarray(relaxed, dtype=np.float64).ravel()
    nv = flat.sum(1)
    ds = flat.astype(np.float64) @ np.where(np.isfinite(d), d, 0.0)
    diag = float(np.hypot(*x.shape[1:]))
    term1 = np.where(nv > 0, ds / np.maximum(nv, 1), diag)
    rsum = max(float(r.sum()), 1e-12)
    term2 = (rsum - flat.astype(np.float64) @ r) / rsum
    return term1 + alpha * term2
