"""Readable reference of CMA-Annealing (Alg. 9), particle by particle, for checking the fast version.

Same algorithm, parameters (both readings: the thesis' and the first version's) and random-number
consumption as
:class:`pipeline.optimise.cma_annealing.CMAAnnealing` (whose docstring explains the steps), written
with explicit loops and plain formulas: survival rate by bisection on ``lambda`` in linear space,
weights as a loop, covariance updates as sums of outer products, systematic resampling as the
textbook comb walk. Normal draws become noise through the same factor
:func:`pipeline.optimise.sampling.psd_sqrt` (Cholesky, else eigh), so both turn the same draws into the
same noise. Slow; additive perturbation and systematic resampling only. Tests run both on
the same seed and compare.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.optimise.bounds import Bounds
from pipeline.optimise.cma_annealing import CMAAnnealing
from pipeline.optimise.sampling import psd_sqrt


def survival(energies: list[float], lam: float) -> float:
    """Eq. 5.1.2 for finite ``energies``: ``(sum w)^2 / (N sum w^2)``, ``w = exp(-lam (E - min E))``."""
    e_min = min(energies)
    w = [math.exp(-lam * (e - e_min)) for e in energies]
    return sum(w) ** 2 / (len(w) * sum(v * v for v in w))


def find_lambda(energies: list[float], alpha: float) -> float:
    """Bisection for ``survival(lambda) = alpha`` (survival decreases with lambda)."""
    finite = [e for e in energies if math.isfinite(e)]
    if len(finite) < 2 or alpha >= 1.0 or max(finite) == min(finite):
        return 0.0
    lo, hi = 0.0, 1.0
    while survival(finite, hi) > alpha:
        hi *= 2.0
        if hi > 1e300:
            return hi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if survival(finite, mid) > alpha:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def systematic_walk(weights: list[float], u0: float) -> list[int]:
    """Systematic resampling: walk the comb ``(j + u0) / N`` along the cumulative weights."""
    n = len(weights)
    out, i, cum = [], 0, weights[0]
    for j in range(n):
        u = (j + u0) / n
        while u >= cum and i < n - 1:
            i += 1
            cum += weights[i]
        out.append(i)
    return out


def cma_annealing_reference(
    energy,
    x0: np.ndarray,
    P0: np.ndarray,
    *,
    budget: int,
    rng: np.random.Generator,
    config: CMAAnnealing | None = None,
    bounds: Bounds | None = None,
) -> dict:
    """Run Alg. 9 plainly; returns ``{"x", "energy", "particles", "weights", "covariance", "lambdas"}``.

    ``energy`` is the batched energy (called one particle at a time here, as a (1, D) batch).
    """
    config = CMAAnnealing() if config is None else config
    d = len(x0)
    n = config.n_particles
    n_layers = -(-budget // n)
    alphas = config.schedule(n_layers)
    best_x, best_e = np.array(x0, dtype=float), math.inf
    evals = 0

    def evaluate(particles: np.ndarray) -> list[float]:
        nonlocal best_x, best_e, evals
        out = []
        for p in particles:
            if evals >= budget:
                out.append(math.inf)
                continue
            e = float(energy(p[None, :])[0])
            e = math.inf if math.isnan(e) else e
            evals += 1
            if e < best_e:
                best_e, best_x = e, p.copy()
            out.append(e)
        return out

    def in_bounds(p: np.ndarray) -> np.ndarray:
        return p if bounds is None else bounds.apply(p)

    # first layer: x0 and N - 1 perturbed copies
    z = rng.standard_normal((n, d))
    A = psd_sqrt(P0)
    x = np.array([in_bounds(x0 + (A @ z[i] if i > 0 else 0.0)) for i in range(n)])
    P = np.array(P0, dtype=float)
    s = 1.0
    p_c = np.zeros(d)
    mean_prev = np.array(x0, dtype=float)
    lambdas = []
    w = [1.0 / n] * n
    cc, c1, cmu, cv = config.c_c, config.c_1, config.c_mu, config.c_v
    for m in range(n_layers):
        energies = evaluate(x)  # Alg. 9 step 2
        lam = find_lambda(energies, float(alphas[m]))  # step 3, eq. 5.1.2
        lambdas.append(lam)
        finite = [e for e in energies if math.isfinite(e)]
        e_min = min(finite) if finite else 0.0
        raw = [math.exp(-lam * (e - e_min)) if math.isfinite(e) else 0.0 for e in energies]
        total = sum(raw)
        w = [r / total for r in raw] if total > 0 else [1.0 / n] * n  # step 4, eq. 5.1.1
        if m == n_layers - 1 or evals >= budget:
            break
        mean = sum(w[i] * x[i] for i in range(n))  # step 6: x_bar_m = sum w_i x_i
        rank_mu = np.zeros((d, d))
        if config.learning == "thesis":
            p_c = (1 - cc) * p_c + cc * (mean - mean_prev)
            for i in range(n):
                rank_mu += w[i] * np.outer(x[i] - mean, x[i] - mean)
        else:  # the first version: scale-free, CMA-ES's path normalisation
            mu_eff = 1.0 / sum(v * v for v in w)
            p_c = (1 - cc) * p_c + math.sqrt(cc * (2 - cc) * mu_eff) * (mean - mean_prev) / math.sqrt(s)
            for i in range(n):
                y = (x[i] - mean_prev) / math.sqrt(s)
                rank_mu += w[i] * np.outer(y, y)
        P = (1 - c1 - cmu) * P + c1 * np.outer(p_c, p_c) + cmu * rank_mu
        P = 0.5 * (P + P.T)
        if config.annealed_scale:
            s *= float(alphas[m])  # prod_{j <= m} alpha_j
        parents = systematic_walk(w, rng.random())  # step 5
        r_b = rng.random(n) if config.velocity == "thesis" else None
        z = rng.standard_normal((n, d))
        A = psd_sqrt(s * P)  # step 7: delta ~ N(0, (prod alpha) P_m)
        new = []
        for i, k in enumerate(parents):
            xi = x[k]
            if config.velocity == "thesis":
                # step 8: attraction weakening with the squared distance; step 9
                v = np.zeros(d)
                for target, coef in ((mean, 1.0 - r_b[i]), (best_x, r_b[i])):
                    dist2 = float(np.sum((target - xi) ** 2))
                    if dist2 > 0:
                        v += coef * (target - xi) / dist2
                new.append(in_bounds(xi + (1 - cv) * (A @ z[i]) + cv * v))
            else:
                d_mean = float(np.sum((mean - xi) ** 2))
                d_best = float(np.sum((best_x - xi) ** 2))
                if d_mean + d_best > 0:
                    a, b = d_best / (d_mean + d_best), d_mean / (d_mean + d_best)
                else:
                    a = b = 0.5
                v = cv * (a * (mean - xi) + b * (best_x - xi))
                new.append(in_bounds(xi + v + A @ z[i]))
        x = np.array(new)
        mean_prev = mean
    return {"x": best_x, "energy": best_e, "particles": x, "weights": np.array(w), "covariance": P,
            "lambdas": np.array(lambdas)}
