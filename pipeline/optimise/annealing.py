"""Simulated-annealing particle filter (annealed particle filter, Alg. 5) and the survival-rate solver.

Per layer ``m = 1 .. M`` (Alg. 5):

1. evaluate the energies ``E_i`` of the ``N`` particles;
2. choose ``lambda_m`` so that the particle **survival rate** equals the target ``alpha_m``
   (eq. 5.1.2)::

       alpha(lambda) = (sum_i w_i)^2 / (N sum_i w_i^2),   w_i = exp(-lambda E_i)   (eq. 5.1.1)

   i.e. ``N_eff / N`` of the weights (eq. 3.3.6);
3. weight ``w_i ∝ exp(-lambda_m E_i)`` (eq. 5.1.1) and resample ``N`` particles;
4. perturb them with N(0, P_m), ``P_m = alpha_m P_{m-1}`` (``P_0`` the initial covariance).

The last layer only evaluates and weights, so a run costs exactly ``N M`` evaluations; ``M`` is
``ceil(budget / N)`` (a last partial layer evaluates only what the budget leaves).

Checked line by line against Alg. 5 and section 5.1.1: steps 1-6 as written, the survival rate fixed
per run (``alpha_m = ... = alpha_1 = alpha_desired``, "survival rates are fixed") and
``P_m = alpha_m P_{m-1} = (prod_{j<=m} alpha_j) P_0``, so the first perturbation is already
``alpha_1 P_0``. The one difference: Alg. 5 perturbs after the last layer's resampling too; those
particles would never be evaluated, so the last layer stops after weighting.

Choices the text leaves open
----------------------------
- ``alpha`` is a constant 0.5 by default (Deutscher's usual value; the thesis gives none for Alg. 5)
  or a per-layer sequence.
- :func:`solve_lambda` works on ``d_i = (E_i - min E) / mean(E - min E)`` (shift and scale do not
  change the weights' shape; scaling makes ``lambda`` O(1)), in the variable ``u = log(lambda)``,
  on the log survival rate ``g(u) = 2 LSE(-lambda d) - log N - LSE(-2 lambda d)`` which decreases
  monotonically from 0 (lambda = 0) to ``log(k / N)`` (``k`` = number of particles at the minimum):
  safeguarded Newton inside a bisection bracket, to ``|g - log alpha| < 1e-13``. A target at or below
  ``k / N`` cannot be reached; the largest bracketed lambda is returned (only the minima survive).
- Particles with infinite energy get weight 0 and the survival rate is computed over the finite ones.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from pipeline.core.errors import InputError
from pipeline.optimise.base import Optimiser, OptimiseResult, Problem
from pipeline.optimise.bounds import enforce
from pipeline.optimise.resampling import get_scheme
from pipeline.optimise.sampling import gaussian_noise, psd_sqrt

log = logging.getLogger(__name__)

_LAMBDA_MAX = 1e300
_U_MIN, _U_MAX = -40.0, 700.0  # lambda * mean(E - min E) in [4e-18, 1e304]


def _lse(a: np.ndarray) -> float:
    amax = a.max()
    return float(amax + math.log(np.exp(a - amax).sum()))


def weights_from_energies(energies: np.ndarray, lam: float) -> np.ndarray:
    """Normalised ``w_i ∝ exp(-lam E_i)`` (eq. 5.1.1) computed stably; ``inf`` energies get 0.

    With no finite energy the weights are uniform.
    """
    finite = np.isfinite(energies)
    w = np.zeros(energies.shape)
    if not finite.any():
        return np.full(energies.shape, 1.0 / energies.size)
    e = energies[finite]
    d = e - e.min()
    if not math.isfinite(lam):
        w[finite] = (d == 0.0).astype(np.float64)
        return w / w.sum()
    if lam > 1e100:  # lam * d may overflow to inf (weight 0): expected, not worth a warning
        with np.errstate(over="ignore"):
            w[finite] = np.exp(-lam * d)
    else:
        w[finite] = np.exp(-lam * d)
    return w / w.sum()


def survival_rate(energies: np.ndarray, lam: float) -> float:
    """Survival rate ``(sum w)^2 / (N sum w^2)`` of ``w_i = exp(-lam E_i)`` (eq. 5.1.2).

    Computed in log space over the finite energies (``N`` = their number).
    """
    e = np.asarray(energies, dtype=np.float64)
    e = e[np.isfinite(e)]
    if e.size == 0:
        return 1.0
    a = -lam * (e - e.min())
    return math.exp(2.0 * _lse(a) - math.log(e.size) - _lse(2.0 * a))


def solve_lambda(energies: np.ndarray, alpha: float) -> float:
    """``lambda >= 0`` whose weights ``exp(-lambda E)`` have survival rate ``alpha`` (eq. 5.1.2).

    Parameters
    ----------
    energies : (N,) float64; infinite entries are ignored.
    alpha : target survival rate in (0, 1]; 1 gives ``lambda = 0``.

    Returns
    -------
    lambda in units of 1 / energy (module docstring for the method and the unreachable case).
    """
    if not (0.0 < alpha <= 1.0):
        raise InputError(f"must be in (0, 1], not {alpha!r}", field="alpha")
    e = np.asarray(energies, dtype=np.float64)
    e = e[np.isfinite(e)]
    if e.size < 2 or alpha >= 1.0:
        return 0.0
    d = e - e.min()
    scale = d.mean()
    if not scale > 0.0:
        return 0.0  # all equal: every lambda gives survival 1
    d = d / scale
    n = d.size
    target = math.log(alpha)
    log_n = math.log(n)

    def g_and_slope(u: float) -> tuple[float, float]:
        lam = math.exp(u)
        w1 = np.exp(-lam * d)  # d >= 0 with min 0: no overflow, s1 >= 1
        s1 = float(w1.sum())
        w2 = w1 * w1
        s2 = float(w2.sum())
        g = 2.0 * math.log(s1) - log_n - math.log(s2)
        # dg/dlambda = -2 (E_w[d] - E_{w^2}[d]);  dg/du = lambda dg/dlambda
        slope = -2.0 * lam * (float(w1 @ d) / s1 - float(w2 @ d) / s2)
        return g, slope

    lo, hi = _U_MIN, _U_MAX
    k = int(np.count_nonzero(d == 0.0))
    if k / n >= alpha:
        # survival -> k / N as lambda -> inf: the target cannot be reached; only the minima survive
        log.debug("survival rate %.3g unreachable (floor %d / %d)", alpha, k, n)
        return math.exp(min(hi - math.log(scale), math.log(_LAMBDA_MAX)))
    # start from the small-lambda expansion g ~ -lambda^2 Var(d)
    var = float(d @ d) / n - 1.0  # d has mean 1
    u = 0.5 * math.log(-target / var) if var > 0 else 0.0
    u = min(max(u, lo + 1.0), hi - 1.0)
    for _ in range(200):
        g, slope = g_and_slope(u)
        h = g - target
        if abs(h) < 1e-13:
            break
        if h > 0.0:
            lo = u  # survival still too high: lambda must grow
        else:
            hi = u
        if hi - lo < 1e-15:
            break
        u_new = u - h / slope if slope < -1e-300 and abs(h) < 1e300 * -slope else 0.5 * (lo + hi)
        if not (lo < u_new < hi):
            u_new = 0.5 * (lo + hi)
        u = u_new
    return math.exp(min(u - math.log(scale), math.log(_LAMBDA_MAX)))


@dataclass(frozen=True)
class AnnealedParticleFilter(Optimiser):
    """Simulated-annealing (annealed) particle filter, Alg. 5.

    Parameters
    ----------
    n_particles : N per layer.
    alpha : survival rate per layer in (0, 1]: a constant or a sequence (one per layer; the last
        value repeats if the budget allows more layers).
    resampling : scheme name in :mod:`pipeline.optimise.resampling`.
    """

    n_particles: int = 200
    alpha: float | tuple[float, ...] = 0.5
    resampling: str = "systematic"
    name: ClassVar[str] = "apf"

    def __post_init__(self) -> None:
        if int(self.n_particles) < 2:
            raise InputError("need at least 2 particles", field="n_particles")
        alphas = np.atleast_1d(np.asarray(self.alpha, dtype=np.float64))
        if alphas.size == 0 or np.any(~(alphas > 0)) or np.any(alphas > 1):
            raise InputError("survival rates must be in (0, 1]", field="alpha")
        get_scheme(self.resampling)
        if not np.isscalar(self.alpha):
            object.__setattr__(self, "alpha", tuple(float(a) for a in alphas))

    def alphas(self, n_layers: int) -> np.ndarray:
        """(n_layers,) survival rate of each layer."""
        a = np.atleast_1d(np.asarray(self.alpha, dtype=np.float64))
        return np.concatenate([a, np.full(max(0, n_layers - a.size), a[-1])])[:n_layers]

    def _run(self, p: Problem) -> OptimiseResult:
        counter, rng, pert, bounds = p.counter, p.rng, p.perturbation, p.bounds
        resample = get_scheme(self.resampling)
        n = int(self.n_particles)
        n_layers = -(-counter.budget // n)
        alphas = self.alphas(n_layers)
        x = p.start(n)
        factor = psd_sqrt(p.P0)
        lambdas = []
        w = np.full(n, 1.0 / n)
        for m in range(n_layers):
            e = counter(x)
            lam = solve_lambda(e, float(alphas[m]))  # eq. 5.1.2
            lambdas.append(lam)
            w = weights_from_energies(e, lam)  # eq. 5.1.1
            if m == n_layers - 1 or counter.exhausted:
                break
            idx = resample(w, rng, n)
            factor = factor * math.sqrt(alphas[m])  # P_m = alpha_m P_{m-1}
            x = enforce(pert.perturb(x[idx], gaussian_noise(rng, factor, n), rng), bounds)
        return p.result(x, w, p.P0, self.name,
                        {"lambdas": np.array(lambdas), "alphas": alphas[: len(lambdas)]})
