"""Particle swarm optimisation (Alg. 6).

Every particle ``i`` keeps a position ``x_i``, a velocity ``v_i`` and its personal best ``p_i``; the
swarm shares the global best ``g``. Per iteration (Alg. 6)::

    v_i <- w v_i + c_l r_1 (p_i - x_i) + c_g r_2 (g - x_i),    r_1, r_2 ~ U[0, 1)^D
    x_i <- x_i + v_i

with the cognitive (local) and social (global) coefficients ``c_l = c_g = 2`` by default.

Choices where the thesis text is not at hand
--------------------------------------------
- Inertia ``w`` decreases linearly from 0.9 to 0.4 over the run (Shi & Eberhart's schedule, the usual
  partner of ``c_l = c_g = 2``); a single number gives a constant inertia.
- The swarm starts around ``x0`` with N(0, P0) spread (particle 0 at ``x0``) and zero velocities.
- Velocities are clamped per coordinate to ``v_max``: half the bound width where both limits are
  finite, else ``4 sqrt(P0_jj)``.
- The move ``x + v`` goes through the perturbation strategy (so 3-DOF joints move in their tangent
  space), then the bounds rule; a coordinate that was reflected at a limit has its velocity reversed.
- Result particles are the personal bests (uniform weights): that is what a next frame should
  start from.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from pipeline.core.errors import InputError
from pipeline.optimise.base import Optimiser, OptimiseResult, Problem
from pipeline.optimise.bounds import enforce


@dataclass(frozen=True)
class ParticleSwarm(Optimiser):
    """Particle swarm optimisation, Alg. 6.

    Parameters
    ----------
    n_particles : swarm size N.
    inertia : ``(w_start, w_end)`` linear schedule over the run, or a constant.
    c_local, c_global : cognitive and social acceleration coefficients ``c_l``, ``c_g``.
    """

    n_particles: int = 40
    inertia: float | tuple[float, float] = (0.9, 0.4)
    c_local: float = 2.0
    c_global: float = 2.0
    name: ClassVar[str] = "pso"

    def __post_init__(self) -> None:
        if int(self.n_particles) < 2:
            raise InputError("need at least 2 particles", field="n_particles")
        w = np.atleast_1d(np.asarray(self.inertia, dtype=np.float64))
        if w.size not in (1, 2) or not np.all(np.isfinite(w)) or np.any(w < 0):
            raise InputError("must be a non-negative number or a (start, end) pair", field="inertia")
        if not np.isscalar(self.inertia):
            object.__setattr__(self, "inertia", (float(w[0]), float(w[-1])))
        for name in ("c_local", "c_global"):
            if not (getattr(self, name) >= 0):
                raise InputError("must be non-negative", field=name)

    def _run(self, p: Problem) -> OptimiseResult:
        counter, rng, pert, bounds, x0, P0 = p.counter, p.rng, p.perturbation, p.bounds, p.x0, p.P0
        n, d = int(self.n_particles), p.dim
        n_iter = -(-counter.budget // n)
        w_sched = np.atleast_1d(np.asarray(self.inertia, dtype=np.float64))
        inertia = np.linspace(w_sched[0], w_sched[-1], n_iter)
        vmax = 4.0 * np.sqrt(np.maximum(np.diag(P0), 0.0))
        if bounds is not None:
            finite = np.isfinite(bounds.width)
            vmax = np.where(finite, 0.5 * np.where(finite, bounds.width, 0.0), vmax)
        x = p.start(n)
        v = np.zeros((n, d))
        pbest = x.copy()
        pbest_e = np.full(n, np.inf)
        for it in range(n_iter):
            e = counter(x)
            better = e < pbest_e
            pbest[better] = x[better]
            pbest_e[better] = e[better]
            if counter.exhausted:
                break
            g = counter.best_x if counter.best_x is not None else x0
            r1 = rng.random((n, d))
            r2 = rng.random((n, d))
            v = inertia[it] * v + self.c_local * r1 * (pbest - x) + self.c_global * r2 * (g - x)  # Alg. 6
            np.clip(v, -vmax, vmax, out=v)
            moved = pert.perturb(x, v, rng)
            x_new = enforce(moved, bounds)
            v = np.where(x_new != moved, -v, v)  # reflected at a limit: bounce
            x = x_new
        return p.result(pbest, np.full(n, 1.0 / n), P0, self.name, {"n_iterations": it + 1})
