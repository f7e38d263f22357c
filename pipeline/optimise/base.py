"""The one interface of every optimiser: the batched energy, its evaluation counter, the result.

Interface
---------
Every optimiser minimises a **batched energy** ``energy(X: (N, D)) -> (N,)`` (float64, lower is
better; ``inf`` marks an impossible pose, ``NaN`` is read as ``inf``) from an initial position
``x0 : (D,)`` and an initial perturbation covariance ``P0 : (D, D)``, within ``bounds``
(:mod:`pipeline.optimise.bounds`), using at most ``budget`` energy evaluations (one evaluation = one
row of ``X``), with an explicit ``rng`` and a ``perturbation`` strategy
(:mod:`pipeline.optimise.perturbation`)::

    result = CMAAnnealing(n_particles=40).run(energy, x0, P0, budget=4000, bounds=bounds, rng=0)

and returns an :class:`OptimiseResult`: the best point ever evaluated, the final particle set with
its normalised weights, and ``history[k - 1]`` = the best energy among the first ``k`` evaluations
(exact per evaluation, not per batch). Optimisers are frozen dataclasses holding their static
parameters, subclasses of :class:`Optimiser`: its ``run`` checks the problem and builds the
:class:`Problem` (counter, rng, bounds, perturbation, carried particles) that the method's ``_run``
works on; everything that changes lives inside ``_run`` or in the carried
:class:`pipeline.optimise.sequential.TrackingState`.

Budget rule
-----------
A batch is evaluated only up to the remaining budget: when fewer than ``N`` evaluations remain, the
first rows are evaluated and the rest get ``+inf`` (never passed to ``energy``); the optimiser then
stops. So ``result.n_evals == budget`` whenever the algorithm does not stop earlier.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from pipeline.core.errors import InputError
from pipeline.core.validate import as_array, as_rng
from pipeline.optimise.bounds import Bounds
from pipeline.optimise.perturbation import AdditivePerturbation, Perturbation
from pipeline.optimise.sampling import starting_particles

Energy = Callable[[np.ndarray], np.ndarray]
"""A batched energy: ``(N, D) float64 -> (N,) float64`` (lower is better, ``inf`` allowed)."""


class EnergyCounter:
    """Wraps an energy: enforces the budget, maps NaN to inf, tracks the best point and the history.

    Parameters
    ----------
    energy : the batched energy.
    dim : D.
    budget : maximum number of evaluations (rows).
    """

    def __init__(self, energy: Energy, dim: int, budget: int) -> None:
        if not callable(energy):
            raise InputError("must be callable: (N, D) -> (N,)", field="energy")
        if int(budget) < 1:
            raise InputError(f"must be a positive number of evaluations, not {budget!r}", field="budget")
        self.energy = energy
        self.dim = int(dim)
        self.budget = int(budget)
        self.n_evals = 0
        self.best_x: np.ndarray | None = None
        self.best_energy = math.inf
        self._chunks: list[np.ndarray] = []

    @property
    def remaining(self) -> int:
        return self.budget - self.n_evals

    @property
    def exhausted(self) -> bool:
        return self.n_evals >= self.budget

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Evaluate rows of ``x`` (N, D) up to the remaining budget; the others get ``+inf``."""
        n = x.shape[0]
        k = min(n, self.remaining)
        e = np.full(n, math.inf)
        if k <= 0:
            return e
        values = np.asarray(self.energy(x[:k] if k < n else x), dtype=np.float64).reshape(-1)
        if values.shape != (k,):
            raise InputError(f"energy returned shape {values.shape} for {k} poses, expected ({k},)",
                             field="energy")
        if np.any(values == -math.inf):
            raise InputError("energy returned -inf (energies must be finite or +inf)", field="energy")
        values = np.where(np.isnan(values), math.inf, values)
        e[:k] = values
        running = np.minimum.accumulate(values)
        if running[-1] < self.best_energy:
            i = int(np.argmin(values))
            self.best_energy = float(values[i])
            self.best_x = np.array(x[i], dtype=np.float64)
        self._chunks.append(running)
        self.n_evals += k
        return e

    def history(self) -> np.ndarray:
        """(n_evals,) float64: entry ``k - 1`` is the best energy among the first ``k`` evaluations."""
        if not self._chunks:
            return np.zeros(0)
        return np.minimum.accumulate(np.concatenate(self._chunks))


@dataclass(frozen=True)
class OptimiseResult:
    """What every optimiser returns.

    Attributes
    ----------
    x : (D,) float64, the best point evaluated (``x0`` if no evaluation was finite).
    energy : its energy (``inf`` if no evaluation was finite).
    particles : (N, D) float64, the final particle set (population / swarm).
    weights : (N,) float64, their normalised weights (sum 1; uniform where the method has none).
    history : (n_evals,) float64, best energy among the first ``k`` evaluations at index ``k - 1``.
    n_evals : number of energy evaluations used.
    covariance : (D, D) float64, the final learnt (shape) covariance the method would carry to the
        next frame (``P_m`` of the last layer; the blend input ``P_{0,t-1}``).
    method : the optimiser's name.
    info : method-specific diagnostics (e.g. ``lambdas`` per layer, final step size).
    """

    x: np.ndarray
    energy: float
    particles: np.ndarray
    weights: np.ndarray
    history: np.ndarray
    n_evals: int
    covariance: np.ndarray
    method: str
    info: dict = field(default_factory=dict)

    @property
    def mean(self) -> np.ndarray:
        """(D,) weighted mean of the final particles."""
        return self.weights @ self.particles

    def best_at(self, evals: int | Sequence[int] | np.ndarray) -> np.ndarray:
        """Best energy after ``evals`` evaluations (clamped to ``[1, n_evals]``)."""
        k = np.clip(np.asarray(evals, dtype=np.int64), 1, max(self.n_evals, 1))
        if self.n_evals == 0:
            return np.full(k.shape, math.inf)
        return self.history[k - 1]


def make_result(
    counter: EnergyCounter,
    x0: np.ndarray,
    particles: np.ndarray,
    weights: np.ndarray,
    covariance: np.ndarray,
    method: str,
    info: dict | None = None,
) -> OptimiseResult:
    """Assemble an :class:`OptimiseResult` from the counter and the final population."""
    w = np.asarray(weights, dtype=np.float64)
    s = w.sum()
    w = w / s if np.isfinite(s) and s > 0 else np.full(len(w), 1.0 / len(w))
    best = counter.best_x if counter.best_x is not None else np.array(x0, dtype=np.float64)
    return OptimiseResult(
        x=best,
        energy=float(counter.best_energy),
        particles=np.array(particles, dtype=np.float64),
        weights=w,
        history=counter.history(),
        n_evals=counter.n_evals,
        covariance=np.array(covariance, dtype=np.float64),
        method=method,
        info=dict(info or {}),
    )


def check_problem(x0: object, P0: object, bounds: Bounds | None) -> tuple[np.ndarray, np.ndarray]:
    """Validate ``x0`` (D,) and ``P0`` (D, D) (a (D,) vector is read as a diagonal of variances)."""
    x0 = as_array(x0, "x0").reshape(-1)
    d = x0.size
    if d == 0:
        raise InputError("must have at least one coordinate", field="x0")
    P0 = as_array(P0, "P0")
    if P0.ndim == 1:
        if P0.shape != (d,):
            raise InputError(f"expected {d} variances, got {P0.shape}", field="P0")
        P0 = np.diag(P0)
    if P0.shape != (d, d):
        raise InputError(f"expected shape ({d}, {d}), got {P0.shape}", field="P0")
    if not np.allclose(P0, P0.T, rtol=1e-10, atol=1e-12 * max(1.0, float(np.abs(P0).max()))):
        raise InputError("must be symmetric", field="P0")
    P0 = 0.5 * (P0 + P0.T)
    if np.linalg.eigvalsh(P0)[0] < -1e-12 * max(1.0, float(np.abs(P0).max())):
        raise InputError("must be positive semi-definite", field="P0")
    if bounds is not None and bounds.dim != d:
        raise InputError(f"bounds have {bounds.dim} coordinates, x0 has {d}", field="bounds")
    return x0, P0


@dataclass(frozen=True)
class Problem:
    """One run's checked inputs: what every optimiser's ``_run`` starts from.

    Attributes
    ----------
    counter : the energy wrapped in its :class:`EnergyCounter` (budget, best point, history).
    x0 : (D,) float64, the initial position.
    P0 : (D, D) float64, the initial perturbation covariance (symmetric PSD).
    bounds : the box constraints, or None.
    rng : the run's random generator.
    perturbation : the perturbation strategy (additive unless one is given).
    particles, weights : (N, D) and (N,) carried from the last frame, or None.
    """

    counter: EnergyCounter
    x0: np.ndarray
    P0: np.ndarray
    bounds: Bounds | None
    rng: np.random.Generator
    perturbation: Perturbation
    particles: np.ndarray | None = None
    weights: np.ndarray | None = None

    @property
    def dim(self) -> int:
        """D, the number of coordinates."""
        return int(self.x0.size)

    def start(self, n: int) -> np.ndarray:
        """The first layer's (n, D) particles (:func:`pipeline.optimise.sampling.starting_particles`)."""
        return starting_particles(self.x0, self.P0, n, self.rng, self.perturbation, self.bounds,
                                  self.particles, self.weights)

    def result(self, particles: np.ndarray, weights: np.ndarray, covariance: np.ndarray, method: str,
               info: dict | None = None) -> OptimiseResult:
        """The run's :class:`OptimiseResult` (:func:`make_result` with this counter and ``x0``)."""
        return make_result(self.counter, self.x0, particles, weights, covariance, method, info)


class Optimiser:
    """Base of every optimiser dataclass: the one ``run`` signature and its setup.

    A subclass sets ``name`` (its key in :data:`pipeline.optimise.OPTIMISERS`) and implements
    ``_run(problem) -> OptimiseResult``, the algorithm itself.
    """

    name: ClassVar[str]

    def run(
        self,
        energy: Energy,
        x0: object,
        P0: object,
        *,
        budget: int,
        bounds: Bounds | None = None,
        rng: np.random.Generator | int | None = None,
        perturbation: Perturbation | None = None,
        particles: np.ndarray | None = None,
        weights: np.ndarray | None = None,
    ) -> OptimiseResult:
        """Minimise ``energy`` from ``x0`` with initial covariance ``P0`` (module docstring).

        Parameters
        ----------
        energy : the batched energy ``(N, D) -> (N,)``.
        x0 : (D,) initial position.
        P0 : (D, D) initial perturbation covariance, or (D,) variances (its diagonal).
        budget : maximum number of energy evaluations (rows).
        bounds : box constraints and their rule, or None (unbounded).
        rng : generator or seed of every random draw.
        perturbation : how noise moves particles (:class:`AdditivePerturbation` if None).
        particles, weights : (N, D) particles and (N,) weights carried from the last frame
            (tracking); the first layer resamples them (methods without particles ignore them).
        """
        x0, P0 = check_problem(x0, P0, bounds)
        rng = as_rng(rng)
        counter = EnergyCounter(energy, x0.size, budget)
        return self._run(Problem(counter, x0, P0, bounds, rng, perturbation or AdditivePerturbation(),
                                 particles, weights))

    def _run(self, problem: Problem) -> OptimiseResult:
        raise NotImplementedError(f"{type(self).__name__} does not implement _run")
