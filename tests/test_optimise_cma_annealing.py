"""CMA-Annealing (Alg. 9): the fast version against the readable reference, the literal update
equations on a hand-computed case, and convergence on small Ackley / Griewank / sphere problems."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.core.errors import InputError
from pipeline.optimise.annealing import solve_lambda, survival_rate, weights_from_energies
from pipeline.optimise.bounds import Bounds
from pipeline.optimise.cma_annealing import CMAAnnealing, thesis_velocity
from pipeline.optimise.cma_annealing_reference import cma_annealing_reference, find_lambda, survival
from pipeline.optimise.functions import ackley, griewank, rosenbrock, sphere
from pipeline.optimise.resampling import systematic
from pipeline.optimise.sampling import psd_sqrt


@pytest.mark.parametrize(
    ("fn", "bounds", "config"),
    [
        (rosenbrock, None, CMAAnnealing(n_particles=25)),
        (ackley, Bounds.box(-2.0, 2.0, 5), CMAAnnealing(n_particles=20, c_v=0.8, alpha=0.4, alpha_end=0.9)),
        (sphere, None, CMAAnnealing(n_particles=20, annealed_scale=False, c_v=0.2)),
        (rosenbrock, None, CMAAnnealing.first_version(25)),
        (ackley, Bounds.box(-2.0, 2.0, 5), CMAAnnealing.first_version(20, c_v=0.8, alpha=0.4)),
    ],
)
def test_fast_equals_reference(fn, bounds, config):
    x0 = np.array([0.5, -1.0, 1.5, 0.2, -0.3])
    P0 = np.diag([0.3, 0.2, 0.1, 0.4, 0.2])
    fast = config.run(fn, x0, P0, budget=230, bounds=bounds, rng=np.random.default_rng(9))
    ref = cma_annealing_reference(
        fn, x0, P0, budget=230, rng=np.random.default_rng(9), config=config, bounds=bounds
    )
    np.testing.assert_allclose(fast.info["lambdas"], ref["lambdas"], rtol=1e-8)
    np.testing.assert_allclose(fast.particles, ref["particles"], rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(fast.weights, ref["weights"], rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(fast.covariance, ref["covariance"], rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(fast.x, ref["x"], rtol=1e-9)
    assert fast.energy == pytest.approx(ref["energy"], rel=1e-9)


def test_thesis_velocity_by_hand():
    """Alg. 9 step 8: (1 - r_b)(x_bar - x_hat)/||.||^2 + r_b (x_best - x_hat)/||.||^2."""
    x_hat = np.array([[0.0, 0.0], [2.0, 0.0]])
    mean, best = np.array([2.0, 0.0]), np.array([0.0, 1.0])
    v = thesis_velocity(x_hat, mean, best, np.array([0.25, 0.5]))
    np.testing.assert_allclose(v[0], [0.75 * 2.0 / 4.0, 0.25 * 1.0 / 1.0])
    # the second particle sits on the mean: only the best attracts it, (-2, 1) / 5
    np.testing.assert_allclose(v[1], 0.5 * np.array([-2.0, 1.0]) / 5.0)
    # magnitude falls with distance: twice as far, half the pull
    far = thesis_velocity(np.array([[-2.0, 0.0]]), mean, mean, np.array([0.0]))
    assert np.linalg.norm(far) == pytest.approx(0.5 * np.linalg.norm(v[0, :1] / 0.75))


def test_literal_update_equations_on_a_tiny_case():
    """Two layers of 4 particles in 2-D, every number recomputed from Alg. 9's equations."""
    cfg = CMAAnnealing(n_particles=4, alpha=0.6)
    x0 = np.array([0.3, -0.2])
    carried = np.array([x0, [1.0, 0.5], [-0.4, 0.8], [0.6, -1.1]])
    res = cfg.run(sphere, x0, np.zeros((2, 2)), budget=12, rng=5, particles=carried, weights=np.full(4, 0.25))
    # by hand, replaying the generator: the first layer is the carried set (P0 = 0, each parent once)
    rng = np.random.default_rng(5)
    assert systematic(np.full(4, 0.25), rng, 4).tolist() == [0, 1, 2, 3]
    rng.standard_normal((4, 2))  # the (zero-covariance) first-layer noise
    x, P, p_c, mean_prev, scale, best = carried, np.zeros((2, 2)), np.zeros(2), x0, 1.0, x0
    for _ in range(2):
        e = sphere(x)
        if e.min() < sphere(best[None])[0]:
            best = x[np.argmin(e)]
        w = weights_from_energies(e, solve_lambda(e, 0.6))
        assert survival_rate(e, solve_lambda(e, 0.6)) == pytest.approx(0.6, rel=1e-9)
        mean = w @ x  # x_bar_m
        p_c = 0.5 * p_c + 0.5 * (mean - mean_prev)  # p_c = (1 - c_c) p_c + c_c (x_bar_m - x_bar_{m-1})
        dev = x - mean
        P = P / 3 + np.outer(p_c, p_c) / 3 + sum(w[i] * np.outer(dev[i], dev[i]) for i in range(4)) / 3
        scale *= 0.6  # prod_{j <= m} alpha_j
        x_hat = x[systematic(w, rng, 4)]
        r_b = rng.random(4)
        delta = rng.standard_normal((4, 2)) @ psd_sqrt(scale * P).T
        v = np.array(
            [
                (1 - r_b[i]) * (mean - x_hat[i]) / max(np.sum((mean - x_hat[i]) ** 2), 1e-300)
                + (
                    r_b[i] * (best - x_hat[i]) / np.sum((best - x_hat[i]) ** 2)
                    if np.any(best != x_hat[i])
                    else 0.0
                )
                for i in range(4)
            ]
        )
        x = x_hat + 0.5 * delta + 0.5 * v  # x = x_hat + (1 - c_v) delta + c_v v
        mean_prev = mean
    e = sphere(x)
    np.testing.assert_allclose(res.particles, x, rtol=1e-10)
    np.testing.assert_allclose(res.covariance, P, rtol=1e-10)
    np.testing.assert_allclose(res.weights, weights_from_energies(e, solve_lambda(e, 0.6)), rtol=1e-10)
    assert res.n_evals == 12


def test_reference_lambda_matches_eq_5_1_2():
    e = list(np.random.default_rng(3).exponential(size=40))
    lam = find_lambda(e, 0.3)
    assert survival(e, lam) == pytest.approx(0.3, rel=1e-9)
    assert survival_rate(np.array(e), lam) == pytest.approx(0.3, rel=1e-9)


def test_schedule_and_covariance_invariants():
    opt = CMAAnnealing(n_particles=30)
    np.testing.assert_allclose(opt.schedule(10), np.full(10, 0.5))
    res = opt.run(rosenbrock, np.zeros(4), np.eye(4) * 0.1, budget=300, rng=0)
    np.testing.assert_allclose(res.info["scale"], 0.5**9)  # prod alpha over the 9 perturbed layers
    assert res.info["spread"].shape == res.info["layer_best"].shape == (10,)
    c = res.covariance
    np.testing.assert_allclose(c, c.T)
    assert np.linalg.eigvalsh(c).min() > 0
    lin = CMAAnnealing(alpha=0.3, alpha_end=1.0)
    np.testing.assert_allclose(lin.schedule(10), np.linspace(0.3, 1.0, 10))
    assert CMAAnnealing(alphas=(0.5, 0.6)).schedule(4).tolist() == [0.5, 0.6, 0.6, 0.6]
    assert (
        CMAAnnealing(annealed_scale=False).run(sphere, np.ones(3), np.eye(3), budget=400, rng=0).info["scale"]
        == 1.0
    )


def test_config_validation():
    for kwargs, field in [
        ({"c_1": 0.8, "c_mu": 0.5}, "c_mu"),
        ({"alpha": 0.0}, "alpha"),
        ({"alpha_end": 1.5}, "alpha_end"),
        ({"c_v": -1.0}, "c_v"),
        ({"c_v": 1.5}, "c_v"),
        ({"alphas": (0.5, 2.0)}, "alphas"),
        ({"n_particles": 1}, "n_particles"),
        ({"velocity": "pso"}, "velocity"),
        ({"learning": "x"}, "learning"),
    ]:
        with pytest.raises(InputError, match=field):
            CMAAnnealing(**kwargs)


@pytest.mark.parametrize(
    ("name", "fn", "half", "limit"),
    [
        ("ackley", ackley, 2.0, 0.5),
        ("griewank", griewank, 10.0, 0.07),
        ("sphere", sphere, 1.0, 5e-3),
    ],
)
def test_converges_on_small_benchmarks(name, fn, half, limit):
    """5-D, 50 x 20 from a start in the inner half of the domain: the literal version converges to
    the optimum's basin (measured medians: Ackley 0.2, Griewank 0.04, sphere 2e-3)."""
    d = 5
    out = []
    for s in range(3):
        x0 = np.random.default_rng(s).uniform(-half / 2, half / 2, d)
        start = float(fn(x0[None])[0])
        res = CMAAnnealing(n_particles=50).run(
            fn, x0, np.eye(d) * (2 * half / 6) ** 2, budget=1000, bounds=Bounds.box(-half, half, d), rng=s
        )
        assert res.energy < start
        out.append(res.energy)
    assert np.median(out) < limit, f"{name}: {out}"


def test_velocity_sets_a_spread_floor_of_about_sqrt_cv():
    """Why the literal version stalls (benchmarks/optimisers/README.md): a particle at distance d
    from the attractors moves c_v / d, which overshoots once d < sqrt(c_v); without the velocity the
    doubly shrinking covariance collapses the swarm instead."""
    d = 5
    x0 = np.full(d, 0.5)
    spread = {}
    for cv in (0.5, 0.1, 0.0):
        res = CMAAnnealing(n_particles=50, c_v=cv).run(sphere, x0, np.eye(d) * 0.1, budget=1000, rng=1)
        spread[cv] = res.info["spread"][-1]
    assert 0.3 * np.sqrt(0.5) < spread[0.5] < 3 * np.sqrt(0.5)
    assert 0.3 * np.sqrt(0.1) < spread[0.1] < 3 * np.sqrt(0.1)
    assert spread[0.0] < 1e-2
