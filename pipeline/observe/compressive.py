"""Compressive evaluation of image differences in the Haar wavelet domain (thesis 7.3).

Pipeline, per view:

1. difference image against the background (``observed - background``, or the model rendered over
   the background minus the background: non-zero on the body only), one channel (Lab ``L`` by
   default) or the Lab norm;
2. 2-D Haar wavelet transform to 8 levels (PyWavelets, ``mode="periodization"`` on the image
   zero-padded to multiples of 256: exactly orthonormal, so Euclidean distances between images equal
   those between their coefficient vectors);
3. K-sparse selection: the ``K`` largest-magnitude coefficients of each vector are kept;
4. measurement ``y = Phi w`` with ``M`` rows, ``E ||Phi w||^2 = ||w||^2``;
5. single-level likelihood (eq. 7.3.4): ``E = ||y_obs - y_model||^2 / (M sigma^2)`` up to constants,
   the energy of the (compressed) difference, here ``||y_obs - y_model||^2 / ||y_obs||^2`` so that
   it is scale free (0 = identical, 1 = model as far as an empty image).

Measurement matrices (never an unnecessary dense ``M x N`` matrix):

- :class:`GaussianMeasurement`: i.i.d. ``N(0, 1/M)`` rows orthogonalised by QR (Householder) and
  scaled by ``sqrt(N/M)`` — dense, for small ``N`` (tests, coarse images); kept only when
  ``M * N * 8`` bytes is below ``max_dense_bytes``.
- :class:`StructuredMeasurement`: ``Phi = sqrt(N/M) S F D``: random signs ``D``, an orthonormal DCT
  ``F`` (scipy.fft), and ``M`` rows picked at random ``S`` — rows orthonormal like the QR'd Gaussian
  matrix, ``O(N log N)`` time and ``O(N)`` memory.
- :class:`SparseSignMeasurement`: the sparse JL transform, ``s`` entries ``+-1/sqrt(s)`` per column:
  ``O(K s)`` time on a K-sparse vector — the fastest for the likelihood's K-sparse inputs, and the
  likelihood's default. :func:`fused_sparse_energy` runs steps 2-5 for it in one compiled pass
  per image (Haar of the non-zero box, the K largest, measured into one length-``M`` buffer, eq.
  7.3.4), never holding ``(n, Vw, Nc)`` coefficients or ``(n, Vw, M)`` measurements.

Deviation from the thesis: 7.3 measures with a random Gaussian matrix; every operator here is a
Johnson-Lindenstrauss-preserving substitute (a dense Gaussian ``M x N`` matrix is 2-4 GiB at
320x240). Which substitute the likelihood uses was measured, not chosen
(``benchmarks/compressive/measurement_fidelity.py``): on frame 5 of the Cycles walk
``walk_A_cycles_640x480_f60_s6`` (320x240, 4 views), 200 poses around the truth (0.03 noise), the
energies under the DCT and the sparse JL matrix against the exact coefficient distance
``||topK(w_obs) - topK(w_model)||^2 / ||topK(w_obs)||^2``, three matrix draws each:

=====================  =========================  =========================
case (K, M)            DCT: Spearman / med. rel.  sparse: Spearman / med. rel.
=====================  =========================  =========================
multilevel layer 0      0.9989-0.9991 / 0.5-0.7 %  0.9990-0.9994 / 0.6-0.9 %
multilevel layer 9      0.9997-0.9998 / 0.2-0.3 %  0.9995-0.9997 / 0.3-0.6 %
single level            0.9995-0.9996 / 0.3-0.5 %  0.9995-0.9996 / 0.3-0.7 %
0.01 noise, layer 0     0.9967-0.9982 / 0.5-1.2 %  0.9980-0.9981 / 0.7-1.1 %
0.01 noise, layer 9     0.9993-0.9994 / 0.3-0.4 %  0.9985-0.9992 / 0.3-0.4 %
0.01 noise, single      0.9986-0.9990 / 0.5-0.6 %  0.9985-0.9988 / 0.2-0.6 %
=====================  =========================  =========================

Both pick the exact energy's best pose in every draw; the rankings agree equally well, the sparse
relative error is up to ~1.5x the DCT's (still about 1 % at most). On the same frame the fused sparse
path takes 0.31-0.38 s per 200 poses x 4 views against 1.69-1.86 s for the DCT (0.50 s for the
sparse matrix before the fusion; 2-core machine, one numba thread), so it is the default
(``measurement="sparse"``); ``"dct"``, ``"gaussian"`` and ``"auto"`` stay selectable. On this
frame a model image has ~2500 non-zero coefficients (median), fewer than ``K`` at every layer, so
the K-sparse step binds on the observed image only.

Number of measurements (Lemma 7.3.2): we use the Johnson-Lindenstrauss form for a set of ``P`` points
with distortion ``eps`` (Dasgupta & Gupta)::

    M >= 4 ln(P) / (eps^2 / 2 - eps^3 / 3)

and, for K-sparse signals without a fixed point set, the restricted-isometry form
``M >= C K ln(N / K)`` (``sparse_measurements``: C = 2 by default; the schedule uses C = 1 with
``N`` the pixel count). Both are clipped to ``N``. The tests draw ``P`` K-sparse
vectors, measure them, and check every pairwise distance is preserved within ``eps``.

Multilevel schedule (eq. 7.3.6): ``K`` grows with the annealing layer; the thesis used
``K = 2805, 4345, 12086, 30000`` over 10 layers (layers 0-2, 3-5, 6-8, 9), scaled here by the ratio
of our pixel count to the thesis' 320x240 when ``scale_to_image`` is set.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numba as nb
import numpy as np
import pywt
from scipy import fft as sfft

from pipeline.core.errors import InputError
from pipeline.core.validate import as_rng

log = logging.getLogger(__name__)

WAVELET = "haar"
LEVELS = 8
THESIS_KS = (2805, 4345, 12086, 30000)
THESIS_PIXELS = 320 * 240
# Single-level evaluation (7.3.2): the thesis' M for #Q = 2521260 measured images, sigma = 0.1,
# beta = 1, M = (4 + 2 beta) / (sigma^2/2 + sigma^3/3) ln(#Q) = 16583 (its Lemma 7.3.2, as printed),
# with K the largest of its levels at every layer.
THESIS_SINGLE_M = math.ceil((4 + 2 * 1.0) / (0.1**2 / 2 + 0.1**3 / 3) * math.log(2521260))
THESIS_SINGLE_K = 30000


# ------------------------------------------------------------------------------------------------
# wavelets and sparsity
# ------------------------------------------------------------------------------------------------


def padded_shape(height: int, width: int, levels: int = LEVELS) -> tuple[int, int]:
    """Image size rounded up to multiples of ``2**levels`` (the zero padding of :func:`haar_coefficients`)."""
    q = 1 << levels
    return -(-height // q) * q, -(-width // q) * q


def haar_coefficients(images: np.ndarray, levels: int = LEVELS) -> np.ndarray:
    """2-D Haar wavelet coefficients to ``levels`` levels, flattened.

    ``images (..., H, W)`` float -> ``(..., Nc)`` float64. The images are zero-padded to multiples of
    ``2**levels`` first (:func:`padded_shape`), so the transform is exactly orthonormal: norms and
    distances of the (difference) images are those of their coefficient vectors, and the padding
    adds no energy. ``Nc = Hp Wp`` (e.g. 65536 for 160x120, 131072 for 320x240).
    """
    a = np.asarray(images, dtype=np.float64)
    if a.ndim < 2:
        raise InputError(f"expected (..., H, W), got shape {a.shape}", field="images")
    hp, wp = padded_shape(a.shape[-2], a.shape[-1], levels)
    if (hp, wp) != a.shape[-2:]:
        pad = [(0, 0)] * (a.ndim - 2) + [(0, hp - a.shape[-2]), (0, wp - a.shape[-1])]
        a = np.pad(a, pad)
    coeffs = pywt.wavedec2(a, WAVELET, mode="periodization", level=levels, axes=(-2, -1))
    parts = [coeffs[0].reshape(*a.shape[:-2], -1)]
    for det in coeffs[1:]:
        parts.extend(d.reshape(*a.shape[:-2], -1) for d in det)
    return np.concatenate(parts, axis=-1)


@nb.njit(cache=True, inline="always")
def _haar_pairs_one(im, bg, cov, hp, wp, levels, k, out_idx, out_val):  # pragma: no cover - numba
    """The K largest Haar coefficients of one image as (index, value) pairs; returns how many.

    ``im (H, W)``; with ``bg (H, W)`` (non-empty) the image is the difference ``im - bg`` where
    ``im > cov`` and 0 elsewhere (a model rendered over a sentinel, minus the background), else
    ``im`` itself. Unused slots of ``out_idx`` / ``out_val`` are set to 0, 0.
    """
    h, w = im.shape
    diff = bg.shape[0] > 0
    hl = hp >> levels
    wl = wp >> levels
    for j in range(k):
        out_idx[j] = 0
        out_val[j] = 0.0
    # bounding box of the non-zero pixels: difference images are zero off the body, and every
    # coefficient whose support misses the box is zero, so only the box is transformed
    y0, y1, x0, x1 = h, 0, w, 0
    for y in range(h):
        for x in range(w):
            if diff:
                nz = im[y, x] > cov and im[y, x] - bg[y, x] != 0.0
            else:
                nz = im[y, x] != 0.0
            if nz:
                y0 = min(y0, y)
                y1 = max(y1, y + 1)
                x0 = min(x0, x)
                x1 = max(x1, x + 1)
    if y1 == 0:
        return 0
    ry0, ry1 = y0 - (y0 & 1), ((y1 + 1) // 2) * 2
    rx0, rx1 = x0 - (x0 & 1), ((x1 + 1) // 2) * 2
    a = np.empty((ry1, rx1))  # only the box [ry0, ry1) x [rx0, rx1) is ever read or written
    for y in range(ry0, ry1):
        for x in range(rx0, rx1):
            v = 0.0
            if y < h and x < w:
                if not diff:
                    v = im[y, x]
                elif im[y, x] > cov:
                    v = im[y, x] - bg[y, x]
            a[y, x] = v
    cap = 4 * (ry1 - ry0 + 2 * levels) * (rx1 - rx0 + 2 * levels) + 16
    cidx = np.empty(cap, np.int64)
    cval = np.empty(cap)
    c = 0
    off = hl * wl
    offs = np.empty(levels + 1, np.int64)
    for lev in range(levels, 0, -1):
        offs[lev] = off
        off += 3 * (hp >> lev) * (wp >> lev)
    for lev in range(1, levels + 1):
        sw = wp >> lev
        size = (hp >> lev) * sw
        base = offs[lev]
        ny0, ny1, nx0, nx1 = ry0 // 2, ry1 // 2, rx0 // 2, rx1 // 2
        for y in range(ny0, ny1):
            for x in range(nx0, nx1):
                p00 = a[2 * y, 2 * x]
                p01 = a[2 * y, 2 * x + 1]
                p10 = a[2 * y + 1, 2 * x]
                p11 = a[2 * y + 1, 2 * x + 1]
                j = y * sw + x
                v = 0.5 * (p00 + p01 - p10 - p11)  # cH
                if v != 0.0:
                    cidx[c] = base + j
                    cval[c] = v
                    c += 1
                v = 0.5 * (p00 - p01 + p10 - p11)  # cV
                if v != 0.0:
                    cidx[c] = base + size + j
                    cval[c] = v
                    c += 1
                v = 0.5 * (p00 - p01 - p10 + p11)  # cD
                if v != 0.0:
                    cidx[c] = base + 2 * size + j
                    cval[c] = v
                    c += 1
                a[y, x] = 0.5 * (p00 + p01 + p10 + p11)  # cA, in place (read before written)
        if lev == levels:
            for y in range(ny0, ny1):
                for x in range(nx0, nx1):
                    if a[y, x] != 0.0:
                        cidx[c] = y * wl + x
                        cval[c] = a[y, x]
                        c += 1
            break
        # the next level reads an even-aligned box: zero its cells this level did not write
        ry0, ry1 = ny0 - (ny0 & 1), ((ny1 + 1) // 2) * 2
        rx0, rx1 = nx0 - (nx0 & 1), ((nx1 + 1) // 2) * 2
        for y in range(ry0, ry1):
            for x in range(rx0, rx1):
                if y < ny0 or y >= ny1 or x < nx0 or x >= nx1:
                    a[y, x] = 0.0
    if c <= k:
        for j in range(c):
            out_idx[j] = cidx[j]
            out_val[j] = cval[j]
        return c
    # K-sparse: keep the k largest magnitudes, the first of exactly tied ones
    mags = np.abs(cval[:c])
    thr = np.partition(mags, c - k)[c - k]
    above = 0
    for j in range(c):
        if mags[j] > thr:
            above += 1
    ties = k - above
    q = 0
    for j in range(c):
        m = mags[j]
        if m > thr or (m == thr and ties > 0):
            if m == thr:
                ties -= 1
            out_idx[q] = cidx[j]
            out_val[q] = cval[j]
            q += 1
    return q


@nb.njit(cache=True, parallel=True)
def _haar_sparse_kernel(images, hp, wp, levels, k, out):  # pragma: no cover - numba
    no_bg = np.empty((0, 0), images.dtype)
    n_coeffs = hp * wp
    kk = n_coeffs if k <= 0 else min(k, n_coeffs)  # k <= 0: every coefficient
    for i in nb.prange(images.shape[0]):
        o = out[i]
        o[:] = 0.0
        idx = np.empty(kk, np.int64)
        val = np.empty(kk)
        c = _haar_pairs_one(images[i], no_bg, 0.0, hp, wp, levels, kk, idx, val)
        for j in range(c):
            o[idx[j]] = val[j]


def haar_k_sparse(images: np.ndarray, k: int, levels: int = LEVELS) -> np.ndarray:
    """``k_sparse(haar_coefficients(images), k)`` in one compiled pass (``k <= 0``: no selection).

    ``images (..., H, W)`` -> ``(..., Nc)`` float64: the pairs of :func:`haar_k_sparse_pairs`
    scattered; tested equal to the two-step reference (up to the choice among exactly tied
    magnitudes: the first in the order the transform emits them, finest level first).
    """
    a = np.asarray(images, dtype=np.float64)
    if a.ndim < 2:
        raise InputError(f"expected (..., H, W), got shape {a.shape}", field="images")
    lead = a.shape[:-2]
    flat = np.ascontiguousarray(a.reshape((-1,) + a.shape[-2:]))
    hp, wp = padded_shape(a.shape[-2], a.shape[-1], levels)
    out = np.empty((flat.shape[0], hp * wp))
    _haar_sparse_kernel(flat, hp, wp, levels, int(k), out)
    return out.reshape(lead + (hp * wp,))


@nb.njit(cache=True, parallel=True)
def _haar_pairs_kernel(images, hp, wp, levels, k, out_idx, out_val):  # pragma: no cover - numba
    no_bg = np.empty((0, 0), images.dtype)
    for i in nb.prange(images.shape[0]):
        _haar_pairs_one(images[i], no_bg, 0.0, hp, wp, levels, k, out_idx[i], out_val[i])


def haar_k_sparse_pairs(images: np.ndarray, k: int, levels: int = LEVELS) -> tuple[np.ndarray, np.ndarray]:
    """The K-sparse Haar coefficients as ``(indices, values)``, each ``(..., K)`` (unused slots: 0, 0).

    Same numbers as :func:`haar_k_sparse` without the dense ``(..., Nc)`` vectors: only the
    non-zero pixels' bounding box is transformed, and only non-zero coefficients are kept.
    """
    a = np.asarray(images)
    if a.dtype not in (np.float32, np.float64):
        a = a.astype(np.float64)
    if a.ndim < 2:
        raise InputError(f"expected (..., H, W), got shape {a.shape}", field="images")
    if k < 1:
        raise InputError(f"need K >= 1, got {k}", field="k")
    lead = a.shape[:-2]
    flat = np.ascontiguousarray(a.reshape((-1,) + a.shape[-2:]))
    hp, wp = padded_shape(a.shape[-2], a.shape[-1], levels)
    idx = np.empty((flat.shape[0], int(k)), np.int64)
    val = np.empty((flat.shape[0], int(k)))
    _haar_pairs_kernel(flat, hp, wp, levels, int(k), idx, val)
    return idx.reshape(lead + (int(k),)), val.reshape(lead + (int(k),))


def pairs_to_dense(idx: np.ndarray, val: np.ndarray, n: int) -> np.ndarray:
    """Scatter ``(indices, values)`` ``(..., K)`` into dense ``(..., n)`` vectors (unused slots add 0)."""
    idx = np.asarray(idx, dtype=np.int64)
    lead = idx.shape[:-1]
    rows = idx.reshape(-1, idx.shape[-1]) + (np.arange(int(np.prod(lead, dtype=np.int64))) * n)[:, None]
    out = np.zeros(int(np.prod(lead, dtype=np.int64)) * n)
    np.add.at(out, rows.ravel(), np.asarray(val, dtype=np.float64).ravel())
    return out.reshape(lead + (n,))


def k_sparse(w: np.ndarray, k: int) -> np.ndarray:
    """Keep the ``k`` largest-magnitude entries along the last axis, zero the rest (copy)."""
    w = np.asarray(w, dtype=np.float64)
    n = w.shape[-1]
    if k >= n:
        return w.copy()
    if k <= 0:
        return np.zeros_like(w)
    idx = np.argpartition(np.abs(w), n - k, axis=-1)[..., n - k :]
    out = np.zeros_like(w)
    np.put_along_axis(out, idx, np.take_along_axis(w, idx, axis=-1), axis=-1)
    return out


# ------------------------------------------------------------------------------------------------
# number of measurements (Lemma 7.3.2)
# ------------------------------------------------------------------------------------------------


def jl_measurements(n_points: int, eps: float, n: int | None = None) -> int:
    """``M >= 4 ln(P) / (eps^2/2 - eps^3/3)`` (Johnson-Lindenstrauss, Dasgupta & Gupta), clipped to ``n``."""
    if not (0 < eps < 1):
        raise InputError(f"must be in (0, 1), got {eps!r}", field="eps")
    if n_points < 2:
        raise InputError(f"need at least 2 points, got {n_points!r}", field="n_points")
    m = math.ceil(4.0 * math.log(n_points) / (eps * eps / 2.0 - eps**3 / 3.0))
    return m if n is None else min(m, n)


def sparse_measurements(k: int, n: int, c: float = 2.0) -> int:
    """``M = ceil(C K ln(N / K))`` measurements for K-sparse signals of length ``N``, in ``[1, N]``."""
    if not (1 <= k <= n):
        raise InputError(f"need 1 <= K <= N, got K={k}, N={n}", field="k")
    if k == n:
        return n
    return int(min(n, max(1, math.ceil(c * k * math.log(n / k)))))


# ------------------------------------------------------------------------------------------------
# measurement operators
# ------------------------------------------------------------------------------------------------


class GaussianMeasurement:
    """Dense ``M x N`` i.i.d. Gaussian matrix with orthogonalised rows, scaled by ``sqrt(N/M)``.

    Rows are drawn ``N(0, 1/M)`` then orthonormalised by QR (Householder) of the transpose, so
    ``Phi Phi^T = (N/M) I`` and ``E ||Phi w||^2 = ||w||^2``.
    """

    def __init__(self, m: int, n: int, rng: np.random.Generator | int | None = None,
                 max_dense_bytes: int = 256 * 2**20) -> None:
        if not (1 <= m <= n):
            raise InputError(f"need 1 <= M <= N, got M={m}, N={n}", field="m")
        if m * n * 8 > max_dense_bytes:
            raise InputError(
                f"a dense {m} x {n} matrix needs {m * n * 8 / 2**20:.0f} MiB (limit "
                f"{max_dense_bytes / 2**20:.0f} MiB); use StructuredMeasurement", field="m")
        g = as_rng(rng).normal(0.0, 1.0 / math.sqrt(m), size=(n, m))
        q, _ = np.linalg.qr(g)  # (n, m), orthonormal columns
        self.m, self.n = m, n
        self.matrix = (q.T * math.sqrt(n / m)).astype(np.float64)

    def __call__(self, w: np.ndarray) -> np.ndarray:
        """``(..., N) -> (..., M)``."""
        return np.asarray(w, dtype=np.float64) @ self.matrix.T


class StructuredMeasurement:
    """``Phi = sqrt(N/M) S F D``: random signs, orthonormal DCT-II, ``M`` random rows.

    Memory ``O(N)``; time ``O(N log N)`` per vector. Rows are orthonormal before scaling, as for
    :class:`GaussianMeasurement`.
    """

    def __init__(self, m: int, n: int, rng: np.random.Generator | int | None = None) -> None:
        if not (1 <= m <= n):
            raise InputError(f"need 1 <= M <= N, got M={m}, N={n}", field="m")
        g = as_rng(rng)
        self.m, self.n = m, n
        self.signs = g.choice(np.array([-1.0, 1.0]), size=n)
        self.rows = np.sort(g.choice(n, size=m, replace=False))
        self.scale = math.sqrt(n / m)

    def __call__(self, w: np.ndarray) -> np.ndarray:
        """``(..., N) -> (..., M)``."""
        w = np.asarray(w, dtype=np.float64)
        if w.shape[-1] != self.n:
            raise InputError(f"expected length {self.n}, got {w.shape[-1]}", field="w")
        f = sfft.dct(w * self.signs, type=2, norm="ortho", axis=-1, workers=-1)
        return self.scale * f[..., self.rows]


@nb.njit(cache=True, parallel=True)
def _sparse_sign_apply(w, rows, vals, m, out):  # pragma: no cover - numba
    n_vec, n = w.shape
    s = rows.shape[1]
    for i in nb.prange(n_vec):
        for k in range(m):
            out[i, k] = 0.0
        for j in range(n):
            x = w[i, j]
            if x != 0.0:
                for t in range(s):
                    out[i, rows[j, t]] += vals[j, t] * x


@nb.njit(cache=True, parallel=True)
def _sparse_sign_pairs(idx, val, rows, vals, m, out):  # pragma: no cover - numba
    s = rows.shape[1]
    for i in nb.prange(idx.shape[0]):
        for k in range(m):
            out[i, k] = 0.0
        for j in range(idx.shape[1]):
            x = val[i, j]
            if x != 0.0:
                c = idx[i, j]
                for t in range(s):
                    out[i, rows[c, t]] += vals[c, t] * x


@nb.njit(cache=True)
def _repeated_rows(rows):  # pragma: no cover - numba
    """``(n, s)`` -> ``(n,)`` bool: the columns that draw one row twice (the sort of s entries
    and its comparisons, without the temporaries)."""
    n, s = rows.shape
    out = np.zeros(n, np.bool_)
    for j in range(n):
        for a in range(1, s):
            for b in range(a):
                if rows[j, a] == rows[j, b]:
                    out[j] = True
    return out


class SparseSignMeasurement:
    """Sparse random sign matrix: each column has ``s`` non-zeros ``+-1/sqrt(s)`` in distinct rows.

    The sparse Johnson-Lindenstrauss transform (Kane & Nelson 2014): columns have unit norm, so
    ``E ||Phi w||^2 = ||w||^2``, and distances of a point set are kept within ``eps`` for
    ``M = O(eps^-2 log P)``, ``s = O(eps^-1 log P)``. Applied to a K-sparse vector it costs
    ``O(K s)``, independent of ``N``; memory ``O(N s)``. Rows are not exactly orthogonal (unlike
    :class:`GaussianMeasurement` / :class:`StructuredMeasurement`); the tests check the distance
    bound the same way.
    """

    def __init__(self, m: int, n: int, rng: np.random.Generator | int | None = None, s: int = 8) -> None:
        if not (1 <= m <= n):
            raise InputError(f"need 1 <= M <= N, got M={m}, N={n}", field="m")
        s = int(min(max(s, 1), m))
        g = as_rng(rng)
        self.m, self.n, self.s = m, n, s
        # s distinct rows per column, drawn independently per column (duplicates redrawn)
        rows = g.integers(0, m, size=(n, s))
        for _ in range(100):
            dup = _repeated_rows(rows)
            if not dup.any():
                break
            rows[dup] = g.integers(0, m, size=(int(dup.sum()), s))
        else:  # pragma: no cover - only for s close to m
            rows = np.stack([g.choice(m, size=s, replace=False) for _ in range(n)])
        self.rows = np.ascontiguousarray(rows, dtype=np.int64)
        self.vals = np.ascontiguousarray(g.choice(np.array([-1.0, 1.0]), size=(n, s)) / math.sqrt(s))

    def __call__(self, w: np.ndarray) -> np.ndarray:
        """``(..., N) -> (..., M)``."""
        w = np.asarray(w, dtype=np.float64)
        if w.shape[-1] != self.n:
            raise InputError(f"expected length {self.n}, got {w.shape[-1]}", field="w")
        flat = np.ascontiguousarray(w.reshape(-1, self.n))
        out = np.empty((flat.shape[0], self.m))
        _sparse_sign_apply(flat, self.rows, self.vals, self.m, out)
        return out.reshape(w.shape[:-1] + (self.m,))

    def apply_pairs(self, idx: np.ndarray, val: np.ndarray) -> np.ndarray:
        """``Phi w`` for sparse ``w`` given as ``(indices, values)`` ``(..., K)``: ``O(K s)`` each."""
        i = np.ascontiguousarray(np.asarray(idx, dtype=np.int64).reshape(-1, idx.shape[-1]))
        v = np.ascontiguousarray(np.asarray(val, dtype=np.float64).reshape(-1, idx.shape[-1]))
        out = np.empty((i.shape[0], self.m))
        _sparse_sign_pairs(i, v, self.rows, self.vals, self.m, out)
        return out.reshape(idx.shape[:-1] + (self.m,))


@nb.njit(cache=True, parallel=True)
def _fused_sparse_kernel(images, bg, cov, hp, wp, levels, k, rows, vals, y_obs, denom,
                         out):  # pragma: no cover - numba
    n, vw = images.shape[:2]
    m = y_obs.shape[1]
    s = rows.shape[1]
    for t in nb.prange(n * vw):
        i = t // vw
        v = t - i * vw
        idx = np.empty(k, np.int64)
        val = np.empty(k)
        c = _haar_pairs_one(images[i, v], bg[v], cov, hp, wp, levels, k, idx, val)
        y = np.zeros(m)  # y = Phi w, accumulated column by column (as _sparse_sign_pairs)
        for j in range(c):
            x = val[j]
            col = idx[j]
            for q in range(s):
                y[rows[col, q]] += vals[col, q] * x
        e = 0.0
        for q in range(m):  # eq. 7.3.4: ||y_obs - y_model||^2 / ||y_obs||^2
            d = y[q] - y_obs[v, q]
            e += d * d
        out[i, v] = e / denom[v]


def fused_sparse_energy(images: np.ndarray, k: int, phi: SparseSignMeasurement, y_obs: np.ndarray,
                        background: np.ndarray | None = None, cover: float = 0.0,
                        levels: int = LEVELS) -> np.ndarray:
    """Eq. 7.3.4 of K-sparse Haar coefficients measured by a sparse JL matrix, in one compiled pass.

    Equal (to float rounding) to ``compressive_energy(y_obs[v], phi.apply_pairs(*haar_k_sparse_pairs(
    d, k))[:, v])`` per view ``v``, without the ``(n, Vw, K)`` pairs or the ``(n, Vw, M)``
    measurements: each image is transformed on its non-zero box, its ``K`` largest coefficients are
    measured into one length-``M`` buffer and compared with ``y_obs`` at once.

    Parameters
    ----------
    images : (n, Vw, H, W) float32 / float64, the difference images, or with ``background`` the model
        images rendered over a sentinel below ``cover``.
    k : sparsity ``K >= 1``.
    phi : the measurement (``M`` rows, ``N = Hp Wp`` columns).
    y_obs : (Vw, M) the observed measurements.
    background : (Vw, H, W), same dtype as ``images``: the difference is ``images - background``
        where ``images > cover``, else 0.

    Returns
    -------
    (n, Vw) float64 energies.
    """
    a = np.asarray(images)
    if a.dtype not in (np.float32, np.float64):
        a = a.astype(np.float64)
    if a.ndim != 4:
        raise InputError(f"expected (n, Vw, H, W), got shape {a.shape}", field="images")
    if k < 1:
        raise InputError(f"need K >= 1, got {k}", field="k")
    n, vw, h, w = a.shape
    hp, wp = padded_shape(h, w, levels)
    if hp * wp != phi.n:
        raise InputError(f"images give {hp * wp} coefficients, the measurement takes {phi.n}", field="phi")
    y = np.ascontiguousarray(y_obs, dtype=np.float64)
    if y.shape != (vw, phi.m):
        raise InputError(f"expected ({vw}, {phi.m}), got {y.shape}", field="y_obs")
    if background is None:
        bg = np.empty((vw, 0, 0), a.dtype)
    else:
        bg = np.ascontiguousarray(background, dtype=a.dtype)
        if bg.shape != (vw, h, w):
            raise InputError(f"expected ({vw}, {h}, {w}), got {bg.shape}", field="background")
    denom = np.maximum(np.sum(y * y, axis=1), 1e-12)
    out = np.empty((n, vw))
    _fused_sparse_kernel(np.ascontiguousarray(a), bg, a.dtype.type(cover), hp, wp, levels, int(k), phi.rows,
                         phi.vals, y, denom, out)
    return out


MEASUREMENTS = ("auto", "gaussian", "dct", "sparse")


def make_measurement(m: int, n: int, rng: np.random.Generator | int | None = None,
                     max_dense_bytes: int = 64 * 2**20, kind: str = "auto"):
    """A measurement operator ``(..., N) -> (..., M)``.

    ``kind``: ``"gaussian"`` (QR'd dense, only when it fits in ``max_dense_bytes``), ``"dct"``
    (:class:`StructuredMeasurement`), ``"sparse"`` (:class:`SparseSignMeasurement`), or ``"auto"``:
    the Gaussian matrix when it fits, else the structured DCT transform.
    """
    if kind not in MEASUREMENTS:
        raise InputError(f"unknown measurement {kind!r}; choose one of {MEASUREMENTS}", field="kind")
    if kind == "gaussian" or (kind == "auto" and m * n * 8 <= max_dense_bytes):
        return GaussianMeasurement(m, n, rng, max_dense_bytes=max_dense_bytes)
    if kind == "sparse":
        return SparseSignMeasurement(m, n, rng)
    return StructuredMeasurement(m, n, rng)


# ------------------------------------------------------------------------------------------------
# schedule and likelihood
# ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CompressiveSchedule:
    """Multilevel schedule (eq. 7.3.6): sparsity ``K`` per annealing layer.

    Attributes
    ----------
    ks : the sparsity levels, increasing (the thesis: 2805, 4345, 12086, 30000).
    layers : annealing layers; layer ``l`` uses level ``floor(l * len(ks) / layers)``.
    scale_to_image : scale ``K`` by (our pixel count) / (320 x 240).
    c : constant of ``M = C K ln(P/K)`` (1 by default: 37 % of the pixels at the last level, as in
        the thesis' 30000 of 76800 coefficients).
    m_fixed : a fixed number of measurements at every layer instead (the single-level evaluation:
        :func:`single_level`), clipped to the pixel count ``P``.
    """

    ks: tuple[int, ...] = THESIS_KS
    layers: int = 10
    scale_to_image: bool = True
    c: float = 1.0
    m_fixed: int | None = None

    def __post_init__(self) -> None:
        if not self.ks or any(k < 1 for k in self.ks) or list(self.ks) != sorted(self.ks):
            raise InputError(f"expected increasing positive sparsities, got {self.ks!r}", field="ks")
        if not (isinstance(self.layers, int) and self.layers >= 1):
            raise InputError(f"must be an int >= 1, got {self.layers!r}", field="layers")
        if self.m_fixed is not None and not (isinstance(self.m_fixed, int) and self.m_fixed >= 1):
            raise InputError(f"must be an int >= 1, got {self.m_fixed!r}", field="m_fixed")

    def level(self, layer: int) -> int:
        layer = min(max(layer, 0), self.layers - 1)
        return min(len(self.ks) - 1, layer * len(self.ks) // self.layers)

    def k(self, layer: int, n: int, pixels: int | None = None) -> int:
        """Sparsity at ``layer`` for ``n`` coefficients of an image of ``pixels`` pixels (default ``n``)."""
        k = self.ks[self.level(layer)]
        if self.scale_to_image:
            k = round(k * (n if pixels is None else pixels) / THESIS_PIXELS)
        return int(min(max(k, 1), n))

    def m(self, layer: int, n: int, pixels: int | None = None) -> int:
        """Measurements at ``layer``: ``C K ln(P / K)`` with ``P`` the pixel count (default ``n``).

        The zero padding of :func:`haar_coefficients` keeps the signals in a ``P``-dimensional
        subspace of the ``n`` coefficients, so ``P`` (not the padded length) is the dimension in
        the bound; the result is clipped to ``[1, n]``.
        """
        p = n if pixels is None else min(int(pixels), n)
        if self.m_fixed is not None:  # the JL bound does not grow with the image; never beyond P
            return min(p, self.m_fixed)
        k = min(self.k(layer, n, pixels), p)
        return min(n, sparse_measurements(k, p, self.c))


def single_level(layers: int = 10) -> CompressiveSchedule:
    """The thesis' single-level evaluation (eq. 7.3.4 alone): ``K = 30000`` (scaled to the image like
    the multilevel levels) and ``M = 16583`` at every layer."""
    return CompressiveSchedule(ks=(THESIS_SINGLE_K,), layers=layers, m_fixed=THESIS_SINGLE_M)


def difference_image(lab: np.ndarray, background_lab: np.ndarray, channel: str = "L") -> np.ndarray:
    """Difference against the background: ``(..., H, W, 3)`` Lab -> ``(..., H, W)`` float32.

    ``channel``: ``"L"`` (signed lightness difference) or ``"norm"`` (L2 Lab distance).
    """
    d = np.asarray(lab, dtype=np.float32) - np.asarray(background_lab, dtype=np.float32)
    if channel == "L":
        return d[..., 0]
    if channel == "norm":
        return np.sqrt(np.sum(d * d, axis=-1))
    raise InputError(f"unknown channel {channel!r}; choose 'L' or 'norm'", field="channel")


def compressive_energy(y_obs: np.ndarray, y_model: np.ndarray) -> np.ndarray:
    """Single-level likelihood eq. 7.3.4 as an energy: ``||y_obs - y_model||^2 / ||y_obs||^2``.

    ``y_obs (M,)``, ``y_model (N, M)`` -> ``(N,)``.
    """
    d = np.asarray(y_model) - np.asarray(y_obs)[None]
    return np.sum(d * d, axis=-1) / max(float(np.sum(np.asarray(y_obs) ** 2)), 1e-12)
