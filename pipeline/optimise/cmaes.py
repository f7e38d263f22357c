"""CMA-ES, the covariance matrix adaptation evolution strategy (Alg. 8), with ask/tell.

Alg. 8 in full (Hansen's tutorial formulation, the notation of the thesis):

- population ``lambda = 4 + floor(3 ln n)``, parents ``mu = floor(lambda / 2)``;
- recombination weights ``w_i ∝ ln((lambda + 1) / 2) - ln i``, ``i = 1..mu``, normalised; variance
  effective selection mass ``mu_eff = 1 / sum w_i^2``;
- step-size control ``c_sigma = (mu_eff + 2) / (n + mu_eff + 5)``,
  ``d_sigma = 1 + 2 max(0, sqrt((mu_eff - 1) / (n + 1)) - 1) + c_sigma``;
- covariance ``c_c = (4 + mu_eff / n) / (n + 4 + 2 mu_eff / n)``, ``c_1 = 2 / ((n + 1.3)^2 + mu_eff)``,
  ``c_mu = min(1 - c_1, alpha_mu (mu_eff - 2 + 1 / mu_eff) / ((n + 2)^2 + alpha_mu mu_eff / 2))``
  with ``alpha_mu = 2``;
- sampling ``x_k = m + sigma B D z_k``, ``z_k ~ N(0, I)``, with ``C = B D^2 B^T``;
- mean ``m <- m + c_m sigma y_w``, ``y_w = sum_i w_i y_{i:lambda}`` (``c_m = 1``);
- evolution paths ``p_sigma <- (1 - c_sigma) p_sigma + sqrt(c_sigma (2 - c_sigma) mu_eff) C^{-1/2} y_w``,
  ``p_c <- (1 - c_c) p_c + h_sigma sqrt(c_c (2 - c_c) mu_eff) y_w`` with the stall indicator
  ``h_sigma``;
- ``C <- (1 - c_1 - c_mu + (1 - h_sigma) c_1 c_c (2 - c_c)) C + c_1 p_c p_c^T
  + c_mu sum_i w_i y_{i:lambda} y_{i:lambda}^T`` (rank-one + rank-mu);
- ``sigma <- sigma exp((c_sigma / d_sigma) (|p_sigma| / E|N(0, I)| - 1))``;
- eigendecomposition ``C = B D^2 B^T`` after every update (cheap for n <= 100).

Choices
-------
- From the common interface: ``sigma_0 = sqrt(trace(P0) / n)`` and ``C_0 = P0 / sigma_0^2``, mean ``x0``.
- Bounds: a sample is repaired by the bounds rule before evaluation and the *repaired* step
  ``y = (x_repaired - m) / sigma`` enters the updates (so the mean never leaves the box). Samples go
  through the perturbation strategy with the noise ``sigma B D z`` (tangent moves of 3-DOF joints);
  the updates use the resulting step likewise.
- Infinite energies rank last and get no recombination weight (the weights of the finite parents
  are renormalised); a generation without a finite energy halves sigma and changes nothing else.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from pipeline.core.errors import InputError
from pipeline.optimise.base import Optimiser, OptimiseResult, Problem
from pipeline.optimise.bounds import enforce


@dataclass(frozen=True)
class CMAParameters:
    """The strategy parameters of Alg. 8 for dimension ``n`` (see the module docstring)."""

    n: int
    popsize: int
    mu: int
    weights: np.ndarray
    mu_eff: float
    c_sigma: float
    d_sigma: float
    c_c: float
    c_1: float
    c_mu: float
    chi_n: float

    @classmethod
    def default(cls, n: int, popsize: int | None = None, alpha_mu: float = 2.0) -> CMAParameters:
        lam = int(popsize) if popsize else 4 + int(math.floor(3.0 * math.log(n)))
        if lam < 2:
            raise InputError("population must have at least 2 members", field="popsize")
        mu = lam // 2
        w = math.log((lam + 1) / 2.0) - np.log(np.arange(1, mu + 1))
        w = w / w.sum()
        mu_eff = float(1.0 / np.sum(w**2))
        c_sigma = (mu_eff + 2.0) / (n + mu_eff + 5.0)
        d_sigma = 1.0 + 2.0 * max(0.0, math.sqrt((mu_eff - 1.0) / (n + 1.0)) - 1.0) + c_sigma
        c_c = (4.0 + mu_eff / n) / (n + 4.0 + 2.0 * mu_eff / n)
        c_1 = 2.0 / ((n + 1.3) ** 2 + mu_eff)
        c_mu = min(1.0 - c_1,
                   alpha_mu * (mu_eff - 2.0 + 1.0 / mu_eff) / ((n + 2.0) ** 2 + alpha_mu * mu_eff / 2.0))
        chi_n = math.sqrt(n) * (1.0 - 1.0 / (4.0 * n) + 1.0 / (21.0 * n * n))
        return cls(n, lam, mu, w, mu_eff, c_sigma, d_sigma, c_c, c_1, c_mu, chi_n)


class CMAESState:
    """The changing state of one CMA-ES run, with ``ask`` / ``tell``.

    Parameters
    ----------
    mean : (n,) initial mean.
    sigma : initial step size.
    C : (n, n) initial covariance (shape; ``sigma^2 C`` is the search covariance).
    params : strategy parameters.
    rng : random generator.
    """

    def __init__(self, mean: np.ndarray, sigma: float, C: np.ndarray, params: CMAParameters,
                 rng: np.random.Generator) -> None:
        self.p = params
        self.rng = rng
        self.mean = np.array(mean, dtype=np.float64)
        self.sigma = float(sigma)
        self.C = 0.5 * (C + C.T)
        self.p_sigma = np.zeros(params.n)
        self.p_c = np.zeros(params.n)
        self.generation = 0
        self._decompose()

    def _decompose(self) -> None:
        vals, self.B = np.linalg.eigh(self.C)
        vals = np.maximum(vals, 1e-300)
        self.D = np.sqrt(vals)
        self.inv_sqrt_C = (self.B / self.D) @ self.B.T  # C^{-1/2} = B D^-1 B^T

    def ask(self) -> np.ndarray:
        """(lambda, n) steps ``y_k = B D z_k`` (the sample is ``mean + sigma y_k``)."""
        z = self.rng.standard_normal((self.p.popsize, self.p.n))
        return (z * self.D) @ self.B.T

    def tell(self, y: np.ndarray, energies: np.ndarray) -> None:
        """Update from the steps ``y`` (lambda, n) actually taken and their energies (lambda,)."""
        p = self.p
        order = np.argsort(energies, kind="stable")[: p.mu]
        w = p.weights.copy()
        w[~np.isfinite(energies[order])] = 0.0
        if w.sum() <= 0:
            self.sigma *= 0.5
            self.generation += 1
            return
        w /= w.sum()
        y_sel = y[order]
        y_w = w @ y_sel
        self.mean = self.mean + self.sigma * y_w  # c_m = 1
        cs, cc = p.c_sigma, p.c_c
        self.p_sigma = (1 - cs) * self.p_sigma + math.sqrt(cs * (2 - cs) * p.mu_eff) * (self.inv_sqrt_C @ y_w)
        norm_ps = float(np.linalg.norm(self.p_sigma))
        threshold = (1.4 + 2 / (p.n + 1)) * p.chi_n
        h_sigma = norm_ps / math.sqrt(1 - (1 - cs) ** (2 * (self.generation + 1))) < threshold
        self.p_c = (1 - cc) * self.p_c + h_sigma * math.sqrt(cc * (2 - cc) * p.mu_eff) * y_w
        delta = (1 - h_sigma) * cc * (2 - cc)
        rank_mu = (y_sel.T * w) @ y_sel
        self.C = ((1 - p.c_1 - p.c_mu + p.c_1 * delta) * self.C + p.c_1 * np.outer(self.p_c, self.p_c)
                  + p.c_mu * rank_mu)
        self.C = 0.5 * (self.C + self.C.T)
        self.sigma *= math.exp((cs / p.d_sigma) * (norm_ps / p.chi_n - 1))
        self.generation += 1
        self._decompose()


@dataclass(frozen=True)
class CMAES(Optimiser):
    """CMA-ES (Alg. 8) behind the common interface; carried ``particles`` are not used (every run
    starts its mean at ``x0`` with the search covariance ``P0``).

    Parameters
    ----------
    popsize : lambda; None for ``4 + floor(3 ln n)``.
    alpha_mu : the rank-mu learning-rate constant (2).
    """

    popsize: int | None = None
    alpha_mu: float = 2.0
    name: ClassVar[str] = "cmaes"

    def __post_init__(self) -> None:
        if self.popsize is not None and int(self.popsize) < 2:
            raise InputError("must be at least 2", field="popsize")
        if not (self.alpha_mu > 0):
            raise InputError("must be positive", field="alpha_mu")

    def _run(self, p: Problem) -> OptimiseResult:
        counter, rng, pert, bounds, x0, P0 = p.counter, p.rng, p.perturbation, p.bounds, p.x0, p.P0
        n = p.dim
        params = CMAParameters.default(n, self.popsize, self.alpha_mu)
        sigma0 = math.sqrt(max(float(np.trace(P0)) / n, 1e-300))
        state = CMAESState(x0, sigma0, P0 / sigma0**2, params, rng)
        x = np.broadcast_to(x0, (params.popsize, n)).copy()
        e = np.full(params.popsize, np.inf)
        while not counter.exhausted:
            y = state.ask()
            base = np.broadcast_to(state.mean, y.shape).copy()
            x = enforce(pert.perturb(base, state.sigma * y, rng), bounds)
            before = counter.n_evals
            e = counter(x)
            if counter.n_evals - before < params.popsize:
                break  # a partial last generation is evaluated but not used for an update
            state.tell((x - state.mean) / state.sigma, e)
        w = np.zeros(params.popsize)
        order = np.argsort(e, kind="stable")[: params.mu]
        w[order] = params.weights * np.isfinite(e[order])
        if w.sum() <= 0:
            w[:] = 1.0
        return p.result(x, w, state.sigma**2 * state.C, self.name,
                        {"sigma": state.sigma, "mean": state.mean.copy(), "generations": state.generation})
