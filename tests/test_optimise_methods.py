"""Every optimiser behind the common interface: determinism, budget, bounds, inf/NaN energies."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.optimise.annealing import AnnealedParticleFilter
from pipeline.optimise.bounds import Bounds
from pipeline.optimise.cma_annealing import CMAAnnealing
from pipeline.optimise.cmaes import CMAES
from pipeline.optimise.functions import rosenbrock, sphere
from pipeline.optimise.particle_filter import ParticleFilter, sir_step
from pipeline.optimise.pso import ParticleSwarm

OPTIMISERS = {
    "pf": ParticleFilter(n_particles=30),
    "apf": AnnealedParticleFilter(n_particles=30),
    "pso": ParticleSwarm(n_particles=20),
    "cmaes": CMAES(),
    "cma_annealing": CMAAnnealing(n_particles=30),
}
D = 6
X0 = np.linspace(-1.0, 1.5, D)
P0 = np.eye(D) * 0.25
BOUNDS = Bounds.box(-2.0, 2.0, D)


@pytest.mark.parametrize("name", OPTIMISERS)
def test_deterministic_for_a_seed(name):
    opt = OPTIMISERS[name]
    a = opt.run(rosenbrock, X0, P0, budget=600, bounds=BOUNDS, rng=42)
    b = opt.run(rosenbrock, X0, P0, budget=600, bounds=BOUNDS, rng=42)
    c = opt.run(rosenbrock, X0, P0, budget=600, bounds=BOUNDS, rng=43)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.particles, b.particles)
    np.testing.assert_array_equal(a.history, b.history)
    assert not np.array_equal(a.particles, c.particles), "a different seed must give a different run"


@pytest.mark.parametrize("name", OPTIMISERS)
def test_budget_bounds_history_and_result(name):
    opt = OPTIMISERS[name]
    seen = []

    def energy(x):
        seen.append(x.copy())
        return rosenbrock(x)

    res = opt.run(energy, X0, P0, budget=517, bounds=BOUNDS, rng=0)
    allx = np.concatenate(seen)
    assert res.n_evals == len(allx) == 517, "must use exactly the budget"
    assert np.all(BOUNDS.contains(allx)), "every evaluated point must respect the bounds"
    assert np.all(BOUNDS.contains(res.particles))
    assert res.history.shape == (517,) and np.all(np.diff(res.history) <= 0)
    assert res.energy == res.history[-1] == rosenbrock(res.x)[0]
    assert res.weights.shape == (len(res.particles),) and res.weights.sum() == pytest.approx(1.0)
    assert res.covariance.shape == (D, D)
    assert res.energy < rosenbrock(X0)[0], "must improve on the start"


@pytest.mark.parametrize("name", OPTIMISERS)
def test_never_nan_when_energy_returns_inf_or_nan(name):
    """Half the space is impossible (inf), some evaluations fail (NaN): the result stays finite."""
    opt = OPTIMISERS[name]
    calls = [0]

    def energy(x):
        calls[0] += 1
        e = sphere(x - 0.5)
        e[x[:, 0] > 0.8] = np.inf
        e[::7] = np.nan
        return e

    res = opt.run(energy, X0, P0, budget=500, bounds=BOUNDS, rng=1)
    for arr in (res.x, res.particles, res.weights, res.covariance, res.history[np.isfinite(res.history)]):
        assert not np.any(np.isnan(arr))
    assert np.isfinite(res.energy) and res.x[0] <= 0.8


@pytest.mark.parametrize("name", OPTIMISERS)
def test_all_inf_energy_returns_x0(name):
    res = OPTIMISERS[name].run(lambda x: np.full(len(x), np.inf), X0, P0, budget=120, rng=0)
    assert res.energy == np.inf
    np.testing.assert_array_equal(res.x, X0)
    assert not np.any(np.isnan(res.particles)) and not np.any(np.isnan(res.weights))


@pytest.mark.parametrize("name", ["pso", "cmaes"])
def test_converges_on_a_sphere(name):
    res = OPTIMISERS[name].run(lambda x: sphere(x - 0.3), X0, P0, budget=3000, rng=5)
    assert res.energy < {"pso": 1e-3, "cmaes": 1e-10}[name]


@pytest.mark.parametrize(("config", "factor"), [
    (CMAAnnealing.first_version, 0.5),  # measured ratios 0.25 (sphere), 0.35 (ellipsoid)
    (CMAAnnealing, 0.75),  # the thesis' reading: measured 0.24 and 0.63
])
def test_cma_annealing_beats_apf_in_the_tracking_regime(config, factor):
    """10 layers (the tracker's 200 x 10): the learnt covariance and the velocity make CMA-Annealing
    converge further than the annealed particle filter, whose final spread is fixed by its schedule."""
    d25 = 25
    c = 10.0 ** np.linspace(0, 2, d25)
    cases = {
        "6-D sphere": (lambda x: sphere(x - 0.3), X0, P0, 300, 0.02),
        "25-D ellipsoid": (lambda x: ((x - 0.3) ** 2) @ c, np.linspace(-1.0, 1.5, d25), np.eye(d25) * 0.25,
                           200, 50.0),
    }
    for case, (f, x0, p0, n, limit) in cases.items():
        apf = np.median([AnnealedParticleFilter(n_particles=n).run(f, x0, p0, budget=10 * n, rng=s).energy
                        for s in range(5)])
        ca = np.median([config(n_particles=n).run(f, x0, p0, budget=10 * n, rng=s).energy
                        for s in range(5)])
        assert ca < factor * apf, f"{case}: CMA-Annealing {ca} vs APF {apf}"
        assert ca < limit


@pytest.mark.parametrize("name", ["pf", "apf", "pso", "cma_annealing"])
def test_carried_particles_start_the_next_run(name):
    opt = OPTIMISERS[name]
    carried = np.random.default_rng(0).normal(size=(50, D)) * 0.01 + 1.0
    first = []
    opt.run(lambda x: (first.append(x.copy()), sphere(x))[1], np.ones(D), P0 * 1e-4, budget=60, rng=0,
            particles=carried, weights=np.full(50, 0.02))
    assert np.abs(first[0] - 1.0).max() < 0.2, "first layer must be drawn around the carried particles"


def test_sir_step_resamples_only_below_threshold():
    rng = np.random.default_rng(0)
    x = np.arange(10.0)[:, None]
    w = np.full(10, 0.1)
    _, w1, r1 = sir_step(x, w, np.zeros(10), rng, threshold=0.5)
    assert not r1 and np.allclose(w1, 0.1)
    e = np.r_[0.0, np.full(9, 50.0)]
    x2, w2, r2 = sir_step(x, w, e, rng, threshold=0.5)
    assert r2 and np.all(x2 == 0.0) and np.allclose(w2, 0.1)
