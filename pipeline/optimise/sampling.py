"""Gaussian draws of the optimisers and their first layer of particles.

Every optimiser turns one ``standard_normal((N, D))`` draw into N(0, P) noise through a factor
``A`` with ``A A^T = P`` (:func:`psd_sqrt`, :func:`gaussian_noise`). The first layer
(:func:`starting_particles`) is ``x0`` and ``N - 1`` perturbed copies of it, or, when tracking, a
systematic resample of the particles carried from the last frame, perturbed (the temporal model
``p(x_t | x_{t-1})``).
"""

from __future__ import annotations

import numpy as np

from pipeline.core.errors import InputError
from pipeline.core.validate import as_array
from pipeline.optimise.bounds import Bounds, enforce
from pipeline.optimise.perturbation import Perturbation
from pipeline.optimise.resampling import systematic


def psd_sqrt(cov: np.ndarray) -> np.ndarray:
    """A (D, D) factor ``A`` with ``A @ A.T == cov`` for a symmetric PSD ``cov``.

    The lower Cholesky factor when ``cov`` is positive definite (cheap: the per-layer cost), else
    ``V sqrt(max(L, 0))`` from the symmetric eigendecomposition (semi-definite, e.g. a zero
    variance for a locked joint).
    """
    sym = 0.5 * (cov + cov.T)
    try:
        return np.linalg.cholesky(sym)
    except np.linalg.LinAlgError:
        vals, vecs = np.linalg.eigh(sym)
        return vecs * np.sqrt(np.maximum(vals, 0.0))


def gaussian_noise(rng: np.random.Generator, factor: np.ndarray, n: int) -> np.ndarray:
    """(n, D) samples of N(0, factor factor^T) from one ``standard_normal((n, D))`` draw."""
    return rng.standard_normal((n, factor.shape[0])) @ factor.T


def starting_particles(
    x0: np.ndarray,
    P0: np.ndarray,
    n: int,
    rng: np.random.Generator,
    perturbation: Perturbation,
    bounds: Bounds | None,
    particles: np.ndarray | None = None,
    weights: np.ndarray | None = None,
) -> np.ndarray:
    """The first layer's (n, D) particles, in bounds; particle 0 is ``x0`` itself.

    Without carried ``particles``: ``x0`` and ``n - 1`` copies perturbed by N(0, P0) (one draw of
    ``n`` rows, row 0 zeroed). With them (tracking, the temporal model ``p(x_t | x_{t-1})``): ``n``
    parents drawn by systematic resampling of the carried set by ``weights`` (uniform if None), each
    perturbed by N(0, P0); the carried best ``x0`` is kept unperturbed as particle 0.
    """
    if particles is None:
        base = np.broadcast_to(x0, (n, x0.size)).copy()
        noise = gaussian_noise(rng, psd_sqrt(P0), n)
        noise[0] = 0.0
        return enforce(perturbation.perturb(base, noise, rng), bounds)
    p = as_array(particles, "particles")  # carried particles: (N, D) finite float64
    if p.ndim != 2 or p.shape[1] != x0.size or p.shape[0] < 1:
        raise InputError(f"expected shape (N, {x0.size}), got {p.shape}", field="particles")
    w = np.full(len(p), 1.0 / len(p)) if weights is None else np.asarray(weights, dtype=np.float64)
    if w.shape != (len(p),):
        raise InputError(f"expected shape ({len(p)},), got {w.shape}", field="weights")
    parents = p[systematic(w, rng, n)]
    noise = gaussian_noise(rng, psd_sqrt(P0), n)
    out = enforce(perturbation.perturb(parents, noise, rng), bounds)
    out[0] = x0
    return out
