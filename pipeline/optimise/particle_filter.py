"""Generic particle filter: sequential importance resampling (SIR, Alg. 4).

One SIR step (:func:`sir_step`) on a weighted particle set:

1. propagate every particle through the transition model, here a Gaussian perturbation N(0, P);
2. multiply its weight by the likelihood ``exp(-lam E(x))`` of the new position (importance
   weights with the transition as proposal), normalise (in log space);
3. if the effective sample size ``N_eff = 1 / sum w^2`` (eq. 3.3.6) falls below
   ``threshold * N``, resample (``pipeline.optimise.resampling``) and reset the weights to 1/N.

As an optimiser (:class:`ParticleFilter`), SIR steps repeat with a fixed ``P`` and a fixed inverse
temperature ``lam`` until the budget is spent. It is the baseline the annealed filters improve on:
without annealing it explores slowly and its weights degenerate on peaky energies.

Choices
-------
- ``lam`` (the likelihood's inverse temperature, units 1 / energy) defaults to 1.
- The returned particles are the last weighted set (before any resampling of the last step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from pipeline.core.errors import InputError
from pipeline.optimise.base import Optimiser, OptimiseResult, Problem
from pipeline.optimise.bounds import enforce
from pipeline.optimise.resampling import effective_sample_size, get_scheme
from pipeline.optimise.sampling import gaussian_noise, psd_sqrt


def normalise_log_weights(log_w: np.ndarray) -> np.ndarray:
    """Normalised weights from log weights; all ``-inf`` gives uniform weights."""
    log_w = np.asarray(log_w, dtype=np.float64)
    top = log_w.max()
    if not np.isfinite(top):
        return np.full(log_w.shape, 1.0 / log_w.size)
    w = np.exp(log_w - top)
    return w / w.sum()


def sir_step(
    particles: np.ndarray,
    weights: np.ndarray,
    energies: np.ndarray,
    rng: np.random.Generator,
    *,
    lam: float = 1.0,
    threshold: float = 0.5,
    resampling: str = "systematic",
) -> tuple[np.ndarray, np.ndarray, bool]:
    """Weight update and conditional resampling of one SIR step (Alg. 4, steps 2-3).

    Parameters
    ----------
    particles : (N, D) propagated particles.
    weights : (N,) their weights before this observation.
    energies : (N,) their energies (``inf`` = impossible).
    lam : inverse temperature of the likelihood ``exp(-lam E)``.
    threshold : resample when ``N_eff < threshold N`` (eq. 3.3.6).

    Returns
    -------
    particles (N, D), normalised weights (N,), and whether it resampled.
    """
    with np.errstate(divide="ignore"):
        log_w = np.log(np.asarray(weights, dtype=np.float64)) - lam * np.asarray(energies)
    log_w = np.where(np.isnan(log_w), -np.inf, log_w)
    w = normalise_log_weights(log_w)
    n = len(w)
    if effective_sample_size(w) < threshold * n:  # eq. 3.3.6
        idx = get_scheme(resampling)(w, rng, n)
        return particles[idx], np.full(n, 1.0 / n), True
    return particles, w, False


@dataclass(frozen=True)
class ParticleFilter(Optimiser):
    """SIR particle filter used as an optimiser (Alg. 4).

    Parameters
    ----------
    n_particles : N.
    lam : inverse temperature of the likelihood ``exp(-lam E)``, 1 / energy units.
    threshold : resampling threshold on ``N_eff / N`` in [0, 1] (1: resample every step).
    resampling : scheme name in :mod:`pipeline.optimise.resampling`.
    """

    n_particles: int = 200
    lam: float = 1.0
    threshold: float = 0.5
    resampling: str = "systematic"
    name: ClassVar[str] = "pf"

    def __post_init__(self) -> None:
        if int(self.n_particles) < 2:
            raise InputError("need at least 2 particles", field="n_particles")
        if not (self.lam >= 0 and math.isfinite(self.lam)):
            raise InputError("must be finite and non-negative", field="lam")
        if not (0.0 <= self.threshold <= 1.0):
            raise InputError("must be in [0, 1]", field="threshold")
        get_scheme(self.resampling)

    def _run(self, p: Problem) -> OptimiseResult:
        counter, rng, pert, bounds = p.counter, p.rng, p.perturbation, p.bounds
        n = int(self.n_particles)
        factor = psd_sqrt(p.P0)
        x = p.start(n)
        w = np.full(n, 1.0 / n)
        n_resampled = 0
        while True:
            e = counter(x)
            if counter.exhausted:
                with np.errstate(divide="ignore"):
                    w = normalise_log_weights(np.log(w) - self.lam * e)
                break
            x, w, resampled = sir_step(x, w, e, rng, lam=self.lam, threshold=self.threshold,
                                       resampling=self.resampling)
            n_resampled += int(resampled)
            x = enforce(pert.perturb(x, gaussian_noise(rng, factor, n), rng), bounds)  # Alg. 4, step 1
        return p.result(x, w, p.P0, self.name, {"n_resampled": n_resampled})
