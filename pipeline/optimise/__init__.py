"""Nature-inspired optimisers of the tracker (thesis chapter 5) behind one interface, and their registry.

Minimise a batched energy ``E(X: (N, D)) -> (N,)`` from ``x0`` and an initial perturbation
covariance ``P0``, within :class:`Bounds`, with an evaluation budget and an ``rng``::

    from pipeline.optimise import Bounds, CMAAnnealing, SequentialOptimiser, TangentPerturbation

    result = CMAAnnealing(n_particles=200).run(energy, x0, P0, budget=2000, bounds=bounds, rng=0)
    result.x, result.energy, result.particles, result.weights, result.history
    result = minimise(energy, x0, P0, method="apf", budget=2000, rng=0)   # by registry name

    # tracking: one call per frame, particles and covariance carried across frames
    seq = SequentialOptimiser(CMAAnnealing(n_particles=200), x0, P0, budget=2000, beta=0.5,
                              bounds=bounds, perturbation=TangentPerturbation(((3, 4, 5), ...)))
    for t in frames:
        res = seq.step(energy_of_frame(t), rng=rng)   # seq.state is the checkpointable carry

Registry
--------
:data:`METHODS` maps each method's one name to its class, a label, a one-line description, the
field that sets its population and whether the tracker offers it. ``mocap track --optimiser``
(:data:`TRACKER_METHODS`), the tracker, ``mocap bench optimisers`` and :func:`minimise` read it,
so a method added here appears in all of them.

Modules, lowest first
---------------------
- :mod:`.bounds`: joint limits and the reflect / clip rule;
- :mod:`.perturbation`: how noise moves particles (additive, tangent space of 3-DOF joints, A.4.4);
- :mod:`.resampling`: resampling schemes (A.2) and the effective sample size (eq. 3.3.6);
- :mod:`.sampling`: Gaussian noise and the first layer of particles;
- :mod:`.base`: the interface: the energy, its evaluation counter, the result, the
  :class:`Optimiser` base with the one ``run`` setup;
- the methods, one a module: :mod:`.particle_filter` (Alg. 4), :mod:`.annealing` (the annealed
  particle filter, Alg. 5, eqs. 5.1.1-5.1.2), :mod:`.pso` (Alg. 6), :mod:`.cmaes` (Alg. 8),
  :mod:`.cma_annealing` (Alg. 9) with its readable twin :mod:`.cma_annealing_reference`;
- :mod:`.sequential`: the tracking form, the state carried across frames (Alg. 9, across frames);
- :mod:`.functions`: the benchmark functions (eqs. 5.4.1-5.4.4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.core.errors import InputError
from pipeline.optimise.annealing import AnnealedParticleFilter, solve_lambda, survival_rate
from pipeline.optimise.base import Energy, EnergyCounter, Optimiser, OptimiseResult
from pipeline.optimise.bounds import Bounds
from pipeline.optimise.cma_annealing import CMAAnnealing, CMAAnnealingFirst
from pipeline.optimise.cmaes import CMAES
from pipeline.optimise.particle_filter import ParticleFilter
from pipeline.optimise.perturbation import AdditivePerturbation, Perturbation, TangentPerturbation
from pipeline.optimise.pso import ParticleSwarm
from pipeline.optimise.sequential import SequentialOptimiser, TrackingState


@dataclass(frozen=True)
class Method:
    """One entry of :data:`METHODS`.

    Attributes
    ----------
    cls : the optimiser class (a frozen dataclass; ``cls()`` gives its defaults).
    label : short name for tables and plots.
    description : one line for help texts.
    population : the field of ``cls`` that sets its population: ``"n_particles"`` (particles per
        layer or iteration) or ``"popsize"`` (samples per generation).
    tracker : offered by the tracker (``mocap track --optimiser``).
    """

    cls: type[Optimiser]
    label: str
    description: str
    population: str
    tracker: bool

    def make(self, population: int) -> Optimiser:
        """The optimiser with ``population`` particles / samples and every other parameter default."""
        return self.cls(**{self.population: population})


# Every method by its one name; the tracker's order of preference (its default first).
METHODS: dict[str, Method] = {
    "cmaes": Method(CMAES, "CMA-ES", "CMA-ES, the covariance matrix adaptation evolution strategy (Alg. 8)",
                    "popsize", tracker=True),
    "cma_annealing": Method(CMAAnnealing, "CMA-Annealing",
                            "CMA-Annealing, annealing with a learnt covariance (Alg. 9)", "n_particles",
                            tracker=True),
    "cma_annealing_first": Method(CMAAnnealingFirst, "CMA-Annealing (first version)",
                                  "CMA-Annealing as first read (blend velocity, scale-free learning, "
                                  "alpha 0.3 -> 1)", "n_particles", tracker=True),
    "apf": Method(AnnealedParticleFilter, "APF", "the annealed particle filter (Alg. 5)", "n_particles",
                  tracker=True),
    "pso": Method(ParticleSwarm, "PSO", "particle swarm optimisation (Alg. 6)", "n_particles", tracker=False),
    "pf": Method(ParticleFilter, "PF", "the SIR particle filter (Alg. 4)", "n_particles", tracker=False),
}

TRACKER_METHODS: tuple[str, ...] = tuple(name for name, m in METHODS.items() if m.tracker)
"""The names the tracker offers (``mocap track --optimiser``), its default first."""


def minimise(
    energy: Energy,
    x0: object,
    P0: object,
    *,
    method: str = "cma_annealing",
    budget: int = 2000,
    bounds: Bounds | None = None,
    rng: np.random.Generator | int | None = None,
    perturbation: Perturbation | None = None,
    **config: object,
) -> OptimiseResult:
    """Minimise ``energy`` with the method of that name in :data:`METHODS`.

    ``config`` holds the method's parameters (the fields of its dataclass, e.g. ``n_particles``).
    """
    if method not in METHODS:
        raise InputError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}", field="method")
    opt = METHODS[method].cls(**config)
    return opt.run(energy, x0, P0, budget=budget, bounds=bounds, rng=rng, perturbation=perturbation)


__all__ = [
    "CMAES",
    "METHODS",
    "TRACKER_METHODS",
    "AdditivePerturbation",
    "AnnealedParticleFilter",
    "Bounds",
    "CMAAnnealing",
    "CMAAnnealingFirst",
    "EnergyCounter",
    "Method",
    "OptimiseResult",
    "Optimiser",
    "ParticleFilter",
    "ParticleSwarm",
    "Perturbation",
    "SequentialOptimiser",
    "TangentPerturbation",
    "TrackingState",
    "minimise",
    "solve_lambda",
    "survival_rate",
]
