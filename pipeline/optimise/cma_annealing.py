"""CMA-Annealing (Alg. 9, section 5.4.2): an annealed particle filter whose perturbation covariance is
learnt like CMA-ES's, with a particle velocity towards the weighted mean and the best particle.

As the thesis writes it (the default, ``velocity="thesis"``, ``learning="thesis"``), per layer
``m = 1 .. M`` with particles ``x^i``, the covariance ``P_{m,t}`` (``P_{0,t}`` given), the weighted
mean ``x_bar_m`` (``x_bar_0 = x0``) and the evolution path ``p_c`` (0 at the start):

1-4. evaluate ``E_i``; solve eq. 5.1.2 for ``lambda_m`` so the survival rate is ``alpha_m``
   (:func:`pipeline.optimise.annealing.solve_lambda`); weights ``w_i ∝ exp(-lambda_m E_i)``
   (eq. 5.1.1);
5. resample ``N`` particles ``x_hat^i`` by ``w`` (systematic by default);
6. update the perturbation matrix (Alg. 9 step 6, the rank-mu term about the *current* mean, the
   path without CMA-ES's ``sqrt(c_c (2 - c_c) mu_eff)`` normalisation)::

       x_bar_m = sum_i w_i x^i
       p_c     = (1 - c_c) p_c + c_c (x_bar_m - x_bar_{m-1})
       P_{m,t} = (1 - c_1 - c_mu) P_{m-1,t} + c_1 p_c p_c^T + c_mu sum_i w_i (x^i - x_bar_m)(x^i - x_bar_m)^T

7. ``delta^i ~ N(0, (prod_{j=1}^m alpha_j) P_{m,t})``;
8. velocity, ``r_b ~ U[0, 1]`` per particle, ``x_best`` the best particle evaluated so far::

       v^i = (1 - r_b) (x_bar_m - x_hat^i) / ||x_bar_m - x_hat^i||^2
             + r_b (x_best - x_hat^i) / ||x_best - x_hat^i||^2

   (a term whose attractor coincides with ``x_hat^i`` is 0);
9. ``x^i = x_hat^i + (1 - c_v) delta^i + c_v v^i``, through the perturbation strategy, then the
   bounds rule.

The last layer only evaluates and weights (a run costs exactly ``N M`` evaluations).
``OptimiseResult.covariance`` is the last ``P_{m,t}``, which
:class:`pipeline.optimise.sequential.SequentialOptimiser` blends across frames:
``P_{0,t} = beta P_{0,t-1} + (1 - beta) P_0``. Parameters as the thesis recommends: ``c_c = 0.5``,
``c_1 = c_mu = 1/3``; ``c_v = 0.5`` (the thesis gives only "> 0.5 for fast convergence, < 0.5 for
exploration"). The survival rate is one value per run (``alpha``; "varied from 0.3 to 1" read as the
range to choose from, benchmarks/optimisers/README.md), or a linear schedule (``alpha_end``), or an
explicit sequence (``alphas``).

The first version (``CMAAnnealing.first_version()``), kept as options
-----------------------------------------------------------------------
- ``velocity="blend"``: ``v_i = c_v (a_i (x_bar - x_hat^i) + b_i (x_best - x_hat^i))`` with
  ``a_i ∝ 1/d_mean^2``, ``b_i ∝ 1/d_best^2`` normalised to sum 1 (a fraction of the way to a convex
  blend of the attractors) and ``x^i = x_hat^i + v_i + delta^i`` (the noise not scaled by ``1 - c_v``);
  no ``r_b`` draw.
- ``learning="scale_free"``: covariance learnt in ``y_i = (x^i - x_bar_{m-1}) / sqrt(s_m)``
  (``s_m = prod_{j<m} alpha_j``), the path with CMA-ES's normalisation:
  ``p_c <- (1 - c_c) p_c + sqrt(c_c (2 - c_c) mu_eff) (x_bar_m - x_bar_{m-1}) / sqrt(s_m)``,
  ``P <- (1 - c_1 - c_mu) P + c_1 p_c p_c^T + c_mu sum_i w_i y_i y_i^T``.
- ``alpha=0.3, alpha_end=1.0``: the linear survival-rate schedule 0.3 -> 1.
- (not in either version) ``annealed_scale=False``: perturb with ``P_m`` alone, without Alg. 9's
  ``prod alpha_j`` on a covariance that selection already shrinks.

Measured (benchmarks/optimisers/README.md, benchmarks/track/README.md): 30-D, 200 x 20, final best
on Ackley / Griewank, mean of 30 runs: as written 19.6 / 430, first version 13.5 / 39.2,
``annealed_scale=False`` 18.2 / 201 (medians), CMA-ES 8.8e-4 / 2.9e-3: the thesis' ~1e-7 is not
reproduced. The velocity as written keeps the particle spread at about ``sqrt(c_v)`` in the units of
``x`` (a particle at distance ``d`` moves ``c_v / d``); without it the doubly shrunk covariance
freezes the swarm. Tracking (raster walk_A + jumps_A, 100 x 10, from truth): as written 40.8 mm,
first version 36.1, CMA-ES 24.6, APF 53.0. The initialisation (:mod:`pipeline.track.init`) keeps the
first version, which its figures were tuned with.

Particle 0 of the first layer is ``x0`` itself (the carried best when tracking).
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

VELOCITIES = ("thesis", "blend")
LEARNINGS = ("thesis", "scale_free")


def thesis_velocity(x_hat: np.ndarray, mean: np.ndarray, best: np.ndarray, r_b: np.ndarray) -> np.ndarray:
    """Alg. 9 step 8: ``(1 - r_b)(x_bar - x_hat)/||.||^2 + r_b (x_best - x_hat)/||.||^2``, (N, D).

    A term whose attractor is at ``x_hat`` itself (distance 0) contributes 0.
    """
    out = np.zeros_like(x_hat)
    for target, coef in ((mean, 1.0 - r_b), (best, r_b)):
        to = target - x_hat
        d2 = np.einsum("ij,ij->i", to, to)
        safe = np.where(d2 > 0, d2, 1.0)
        out += np.where(d2 > 0, coef / safe, 0.0)[:, None] * to
    return out


def blend_velocity(x_hat: np.ndarray, mean: np.ndarray, best: np.ndarray, c_v: float) -> np.ndarray:
    """The first version's velocity: ``c_v`` times an inverse-square-weighted blend of the attractors."""
    to_mean, to_best = mean - x_hat, best - x_hat
    d_mean = np.einsum("ij,ij->i", to_mean, to_mean)
    d_best = np.einsum("ij,ij->i", to_best, to_best)
    total = d_mean + d_best
    safe = np.where(total > 0, total, 1.0)
    a = np.where(total > 0, d_best / safe, 0.5)[:, None]  # ∝ 1 / d_mean^2
    return c_v * (a * to_mean + (1.0 - a) * to_best)


@dataclass(frozen=True)
class CMAAnnealing(Optimiser):
    """CMA-Annealing, Alg. 9 (module docstring).

    Parameters
    ----------
    n_particles : N per layer.
    alpha : survival rate of every layer, in (0, 1] (the start of the schedule when ``alpha_end``).
    alpha_end : if given, the survival rate runs linearly from ``alpha`` to this over the layers.
    alphas : explicit per-layer survival rates (overrides both; the last repeats).
    c_c, c_1, c_mu : evolution-path and rank-one / rank-mu learning rates.
    c_v : velocity coefficient in [0, 1].
    velocity : ``"thesis"`` (Alg. 9 steps 8-9) or ``"blend"`` (the first version).
    learning : ``"thesis"`` (Alg. 9 step 6) or ``"scale_free"`` (the first version).
    annealed_scale : perturb with ``(prod alpha_j) P_m`` (Alg. 9 step 7); False: with ``P_m`` alone.
    resampling : scheme name in :mod:`pipeline.optimise.resampling`.
    """

    n_particles: int = 200
    alpha: float = 0.5
    alpha_end: float | None = None
    alphas: tuple[float, ...] | None = None
    c_c: float = 0.5
    c_1: float = 1.0 / 3.0
    c_mu: float = 1.0 / 3.0
    c_v: float = 0.5
    velocity: str = "thesis"
    learning: str = "thesis"
    annealed_scale: bool = True
    resampling: str = "systematic"
    name: ClassVar[str] = "cma_annealing"

    def __post_init__(self) -> None:
        if int(self.n_particles) < 2:
            raise InputError("need at least 2 particles", field="n_particles")
        for f in ("alpha", "alpha_end"):
            v = getattr(self, f)
            if v is not None and not (0.0 < v <= 1.0):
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
        if not (0.0 <= self.c_v <= 1.0):
            raise InputError("must be in [0, 1]", field="c_v")
        if self.velocity not in VELOCITIES:
            raise InputError(f"must be one of {', '.join(VELOCITIES)}, not {self.velocity!r}",
                             field="velocity")
        if self.learning not in LEARNINGS:
            raise InputError(f"must be one of {', '.join(LEARNINGS)}, not {self.learning!r}",
                             field="learning")
        get_scheme(self.resampling)

    @classmethod
    def first_version(cls, n_particles: int = 200, **overrides: object) -> CMAAnnealingFirst:
        """The first version's reading of Alg. 9 (module docstring), e.g. for the initialisation."""
        return CMAAnnealingFirst(n_particles=n_particles, **overrides)

    def schedule(self, n_layers: int) -> np.ndarray:
        """(n_layers,) survival rate ``alpha_m`` of each layer."""
        if self.alphas is not None:
            a = np.asarray(self.alphas)
            return np.concatenate([a, np.full(max(0, n_layers - a.size), a[-1])])[:n_layers]
        if self.alpha_end is None:
            return np.full(n_layers, float(self.alpha))
        if n_layers == 1:
            return np.array([self.alpha])
        return np.linspace(self.alpha, self.alpha_end, n_layers)

    def _run(self, p: Problem) -> OptimiseResult:
        counter, rng, pert, bounds = p.counter, p.rng, p.perturbation, p.bounds
        resample = get_scheme(self.resampling)
        n = int(self.n_particles)
        n_layers = -(-counter.budget // n)
        alphas = self.schedule(n_layers)
        cc, c1, cmu, cv = self.c_c, self.c_1, self.c_mu, self.c_v
        thesis_learning = self.learning == "thesis"

        x = p.start(n)
        P = p.P0.copy()
        scale = 1.0  # prod_{j<m} alpha_j before the update, prod_{j<=m} after (Alg. 9 step 7)
        p_c = np.zeros(p.dim)
        mean_prev = p.x0.copy()
        lambdas, spread, layer_best = [], [], []
        w = np.full(n, 1.0 / n)
        for m in range(n_layers):
            e = counter(x)
            lam = solve_lambda(e, float(alphas[m]))  # eq. 5.1.2
            lambdas.append(lam)
            w = weights_from_energies(e, lam)  # eq. 5.1.1
            mean = w @ x
            spread.append(math.sqrt(float(w @ np.einsum("ij,ij->i", x - mean, x - mean))))
            layer_best.append(float(e.min()))
            if m == n_layers - 1 or counter.exhausted:
                break
            # Alg. 9 step 6: rank-one (evolution path) and rank-mu updates of the perturbation matrix
            if thesis_learning:
                p_c = (1.0 - cc) * p_c + cc * (mean - mean_prev)
                dev = x - mean
            else:
                root_s = math.sqrt(scale)
                mu_eff = 1.0 / float(w @ w)
                p_c = (1.0 - cc) * p_c + math.sqrt(cc * (2.0 - cc) * mu_eff) * (mean - mean_prev) / root_s
                dev = (x - mean_prev) / root_s
            P = (1.0 - c1 - cmu) * P + c1 * np.outer(p_c, p_c) + cmu * ((dev.T * w) @ dev)
            P = 0.5 * (P + P.T)
            if self.annealed_scale:
                scale *= float(alphas[m])
            xr = x[resample(w, rng, n)]  # step 5
            best = counter.best_x if counter.best_x is not None else mean
            if self.velocity == "thesis":
                v = cv * thesis_velocity(xr, mean, best, rng.random(n))  # step 8
                delta = (1.0 - cv) * gaussian_noise(rng, psd_sqrt(scale * P), n)  # step 7
            else:
                v = blend_velocity(xr, mean, best, cv)
                delta = gaussian_noise(rng, psd_sqrt(scale * P), n)
            x = enforce(pert.perturb(xr + v, delta, rng), bounds)  # step 9
            mean_prev = mean
        return p.result(x, w, P, self.name,
                        {"lambdas": np.array(lambdas), "alphas": alphas[: len(lambdas)], "scale": scale,
                         "spread": np.array(spread), "layer_best": np.array(layer_best)})


@dataclass(frozen=True)
class CMAAnnealingFirst(CMAAnnealing):
    """The first version's reading of Alg. 9 (module docstring) as its own registry entry, so the
    tracker and the benchmarks can run it by name; ``CMAAnnealingFirst() == first_version()``."""

    alpha: float = 0.3
    alpha_end: float | None = 1.0
    velocity: str = "blend"
    learning: str = "scale_free"
    name: ClassVar[str] = "cma_annealing_first"
