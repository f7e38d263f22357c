"""CMA-Annealing (Alg. 9): the fast version against the readable reference, and its invariants."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.core.errors import InputError
from pipeline.optimise.annealing import survival_rate
from pipeline.optimise.bounds import Bounds
from pipeline.optimise.cma_annealing import CMAAnnealing
from pipeline.optimise.cma_annealing_reference import cma_annealing_reference, find_lambda, survival
from pipeline.optimise.functions import ackley, rosenbrock


@pytest.mark.parametrize(("fn", "bounds", "config"), [
    (rosenbrock, None, CMAAnnealing(n_particles=25)),
    (ackley, Bounds.box(-2.0, 2.0, 5), CMAAnnealing(n_particles=20, c_v=0.8, alpha_start=0.4)),
])
def test_fast_equals_reference(fn, bounds, config):
    x0 = np.array([0.5, -1.0, 1.5, 0.2, -0.3])
    P0 = np.diag([0.3, 0.2, 0.1, 0.4, 0.2])
    fast = config.run(fn, x0, P0, budget=230, bounds=bounds, rng=np.random.default_rng(9))
    ref = cma_annealing_reference(fn, x0, P0, budget=230, rng=np.random.default_rng(9), config=config,
                                  bounds=bounds)
    np.testing.assert_allclose(fast.info["lambdas"], ref["lambdas"], rtol=1e-8)
    np.testing.assert_allclose(fast.particles, ref["particles"], rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(fast.weights, ref["weights"], rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(fast.covariance, ref["covariance"], rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(fast.x, ref["x"], rtol=1e-9)
    assert fast.energy == pytest.approx(ref["energy"], rel=1e-9)


def test_reference_lambda_matches_eq_5_1_2():
    e = list(np.random.default_rng(3).exponential(size=40))
    lam = find_lambda(e, 0.3)
    assert survival(e, lam) == pytest.approx(0.3, rel=1e-9)
    assert survival_rate(np.array(e), lam) == pytest.approx(0.3, rel=1e-9)


def test_schedule_and_covariance_invariants():
    opt = CMAAnnealing(n_particles=30)
    np.testing.assert_allclose(opt.schedule(10), np.linspace(0.3, 1.0, 10))
    res = opt.run(rosenbrock, np.zeros(4), np.eye(4) * 0.1, budget=300, rng=0)
    np.testing.assert_allclose(res.info["alphas"], np.linspace(0.3, 1.0, 10))
    np.testing.assert_allclose(res.info["scale"], np.prod(np.linspace(0.3, 1.0, 10)[:-1]))
    c = res.covariance
    np.testing.assert_allclose(c, c.T)
    assert np.linalg.eigvalsh(c).min() > 0
    assert CMAAnnealing(alphas=(0.5, 0.6)).schedule(4).tolist() == [0.5, 0.6, 0.6, 0.6]


def test_config_validation():
    for kwargs, field in [({"c_1": 0.8, "c_mu": 0.5}, "c_mu"), ({"alpha_start": 0.0}, "alpha_start"),
                          ({"c_v": -1.0}, "c_v"), ({"alphas": (0.5, 2.0)}, "alphas"),
                          ({"n_particles": 1}, "n_particles")]:
        with pytest.raises(InputError, match=field):
            CMAAnnealing(**kwargs)
