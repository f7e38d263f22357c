"""CMA-Annealing (Alg. 9, section 5.4): an annealed particle filter whose perturbation covariance is
learnt like CMA-ES's, with a particle velocity towards the weighted mean and the best particle.

Per layer ``m = 0 .. M - 1`` (Alg. 9), with particles ``x_i``, the learnt covariance ``P_m``
(``P_0`` given), the annealing scale ``s_m = prod_{j < m} alpha_j`` (``s_0 = 1``), the weighted mean
``mu_m`` and the evolution path ``p_c`` (0 at the start):

1. evaluate ``E_i``; solve eq. 5.1.2 for ``lambda_m`` so the survival rate is ``alpha_m``
   (:func:`pipeline.optimise.annealing.solve_lambda`); weights ``w_i ∝ exp(-lambda_m E_i)``
   (eq. 5.1.1); ``mu_m = sum_i w_i x_i``; ``mu_eff = 1 / sum w_i^2``;
2. covariance learning in the scale-free coordinates ``y_i = (x_i - mu_{m-1}) / sqrt(s_m)``
   (``mu_{-1} = x0``), rank-one and rank-mu updates with ``c_c = 0.5``, ``c_1 = c_mu = 1/3``::

       p_c     <- (1 - c_c) p_c + sqrt(c_c (2 - c_c) mu_eff) (mu_m - mu_{m-1}) / sqrt(s_m)
       P_{m+1} <- (1 - c_1 - c_mu) P_m + c_1 p_c p_c^T + c_mu sum_i w_i y_i y_i^T

3. resample ``N`` particles by ``w`` (systematic by default);
4. velocity towards the weighted mean and the best particle found so far ``x_b``, weighted by inverse
   squared distance (the nearer attractor pulls harder)::

       a_i = d_b^2 / (d_mu^2 + d_b^2),  b_i = d_mu^2 / (d_mu^2 + d_b^2)   (∝ 1/d_mu^2, 1/d_b^2)
       v_i = c_v (a_i (mu_m - x_i) + b_i (x_b - x_i))

5. perturb: ``x_i <- x_i + v_i + n_i``, ``n_i ~ N(0, s_{m+1} P_{m+1})``, ``s_{m+1} = s_m alpha_m``
   (the covariance ``(prod alpha_j) P_m`` of Alg. 9), through the perturbation strategy, then the
   bounds rule.

The last layer only evaluates and weights. ``OptimiseResult.covariance`` is the last learnt
``P_m`` (scale-free), which :class:`pipeline.optimise.sequential.SequentialOptimiser` blends across frames:
``P_{0,t} = beta P_{0,t-1} + (1 - beta) P_0``.

Choices where the thesis text is not at hand
--------------------------------------------
- Survival-rate schedule: linear in the layer index from ``alpha_start = 0.3`` to ``alpha_end = 1``
  (a sequence may be given instead). With ``alpha = 1`` the weights are uniform (``lambda = 0``).
- ``c_v = 0.5``; the velocity uses the resampled particle's position; ``x_b`` is the best particle
  evaluated so far in this run (the elite), so the best-so-far is always among the attractors.
- Particle 0 of the first layer is ``x0`` itself (the carried best when tracking).

:mod:`pipeline.optimise.cma_annealing_reference` is the same algorithm written particle by particle
for reading; the tests check that both give the same result for the same seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from pipeline.core.errors import InputError
from pipeline.optimise.annealing import solve_lambda, weights_from_energies
from pipeline.optimise.base import Optimiser, OptimiseResult, Problem
from pipeline.optimise.bounds import enforce
from pipeline.optimise.resampling import get_scheme
from pipeline.optimise.sampling import gaussian_noise, psd_sqrt


@dataclass(frozen=True)
class CMAAnnealing(Optimiser):
    """CMA-Annealing, Alg. 9 (module docstring).

    Parameters
    ----------
    n_particles : N per layer.
    alpha_start, alpha_end : survival rates of the first and last layer (linear schedule).
    alphas : explicit per-layer survival rates (overrides the linear schedule; the last repeats).
    c_c, c_1, c_mu : evolution-path and rank-one / rank-mu learning rates.
    c_v : velocity coefficient.
    resampling : scheme name in :mod:`pipeline.optimise.resampling`.
    """

    n_particles: int = 200
    alpha_start: float = 0.3
    alpha_end: float = 1.0
    alphas: tuple[float, ...] | None = None
    c_c: float = 0.5
    c_1: float = 1.0 / 3.0
    c_mu: float = 1.0 / 3.0
    c_v: float = 0.5
    resampling: str = "systematic"
    name: ClassVar[str] = "cma_annealing"

    def __post_init__(self) -> None:
        if int(self.n_particles) < 2:
            raise InputError("need at least 2 particles", field="n_particles")
        for f in ("alpha_start", "alpha_end"):
            if not (0.0 < getattr(self, f) <= 1.0):
                raise InputError("must be in (0, 1]", field=f)
        if self.alphas is not None:
            a = np.asarray(self.alphas, dtype=np.float64).reshape(-1)
            if a.size == 0 or np.any(~(a > 0)) or np.any(a > 1):
                raise InputError("survival rates must be in (0, 1]", field="alphas")
            object.__setattr__(self, "alphas", tuple(float(v) for v in a))
        for f in ("c_c", "c_1", "c_mu"):
            if not (0.0 <= getattr(self, f) <= 1.0):
                raise InputError("must be in [0, 1]", field=f)
        if self.c_1 + self.c_mu > 1.0:
            raise InputError("c_1 + c_mu must not exceed 1", field="c_mu")
        if not (self.c_v >= 0 and math.isfinite(self.c_v)):
            raise InputError("must be finite and non-negative", field="c_v")
        get_scheme(self.resampling)

    def schedule(self, n_layers: int) -> np.ndarray:
        """(n_layers,) survival rate ``alpha_m`` of each layer."""
        if self.alphas is not None:
            a = np.asarray(self.alphas)
            return np.concatenate([a, np.full(max(0, n_layers - a.size), a[-1])])[:n_layers]
        if n_layers == 1:
            return np.array([self.alpha_start])
        return np.linspace(self.alpha_start, self.alpha_end, n_layers)

    def _run(self, p: Problem) -> OptimiseResult:
        counter, rng, pert, bounds = p.counter, p.rng, p.perturbation, p.bounds
        resample = get_scheme(self.resampling)
        n = int(self.n_particles)
        n_layers = -(-counter.budget // n)
        alphas = self.schedule(n_layers)
        cc, c1, cmu, cv = self.c_c, self.c_1, self.c_mu, self.c_v

        x = p.start(n)
        P = p.P0.copy()
        scale = 1.0  # s_m = prod_{j<m} alpha_j
        p_c = np.zeros(p.dim)
        mean_prev = p.x0.copy()
        lambdas = []
        w = np.full(n, 1.0 / n)
        for m in range(n_layers):
            e = counter(x)
            lam = solve_lambda(e, float(alphas[m]))  # eq. 5.1.2
            lambdas.append(lam)
            w = weights_from_energies(e, lam)  # eq. 5.1.1
            if m == n_layers - 1 or counter.exhausted:
                break
            mean = w @ x
            mu_eff = 1.0 / float(w @ w)
            # Alg. 9: rank-one (evolution path) and rank-mu updates of the perturbation covariance
            root_s = math.sqrt(scale)
            p_c = (1.0 - cc) * p_c + math.sqrt(cc * (2.0 - cc) * mu_eff) * (mean - mean_prev) / root_s
            y = (x - mean_prev) / root_s
            P = (1.0 - c1 - cmu) * P + c1 * np.outer(p_c, p_c) + cmu * ((y.T * w) @ y)
            P = 0.5 * (P + P.T)
            scale *= float(alphas[m])
            # resample, velocity towards the weighted mean and the best particle, perturb
            xr = x[resample(w, rng, n)]
            best = counter.best_x if counter.best_x is not None else mean
            to_mean = mean - xr
            to_best = best - xr
            d_mean = np.einsum("ij,ij->i", to_mean, to_mean)
            d_best = np.einsum("ij,ij->i", to_best, to_best)
            total = d_mean + d_best
            safe = np.where(total > 0, total, 1.0)
            a = np.where(total > 0, d_best / safe, 0.5)[:, None]  # ∝ 1 / d_mean^2
            v = cv * (a * to_mean + (1.0 - a) * to_best)
            noise = gaussian_noise(rng, psd_sqrt(scale * P), n)  # N(0, (prod alpha) P_m)
            x = enforce(pert.perturb(xr + v, noise, rng), bounds)
            mean_prev = mean
        return p.result(x, w, P, self.name,
                        {"lambdas": np.array(lambdas), "alphas": alphas[: len(lambdas)], "scale": scale})
