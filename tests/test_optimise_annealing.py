"""Eq. 5.1.2 solved for lambda_m, and the annealed particle filter (Alg. 5)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pipeline.core.errors import InputError
from pipeline.optimise.annealing import AnnealedParticleFilter, solve_lambda, survival_rate
from pipeline.optimise.functions import sphere


def survival_plain(e: np.ndarray, lam: float) -> float:
    """Eq. 5.1.2 in the plainest form (for moderate lam * E only)."""
    w = np.exp(-lam * (e - e.min()))
    return float(w.sum() ** 2 / (len(w) * (w * w).sum()))


@settings(max_examples=60, deadline=None)
@given(
    e=arrays(np.float64, st.integers(2, 300), elements=st.floats(-1e6, 1e6)),
    alpha=st.floats(0.001, 0.999),
)
def test_lambda_solves_eq_5_1_2_to_1e9_relative(e, alpha):
    k = np.count_nonzero(e == e.min())
    assume(k / e.size < alpha * (1 - 1e-6))  # reachable target
    gaps = e - e.min()
    assume(gaps[gaps > 0].min() > 1e-200 * max(1.0, np.abs(e).max()))  # lambda must be representable
    lam = solve_lambda(e, alpha)
    assert lam >= 0 and math.isfinite(lam)
    got = survival_rate(e, lam)
    assert abs(got / alpha - 1) < 1e-9, f"survival {got!r} for target {alpha!r}"


def test_log_space_agrees_with_plain_formula():
    e = np.random.default_rng(0).gamma(2.0, 3.0, 200)
    for alpha in (0.1, 0.3, 0.5, 0.9):
        lam = solve_lambda(e, alpha)
        assert survival_plain(e, lam) == pytest.approx(alpha, rel=1e-9)


def test_survival_is_monotone_in_lambda():
    e = np.random.default_rng(2).random(50) * 10
    s = [survival_rate(e, lam) for lam in np.geomspace(1e-4, 1e3, 60)]
    assert np.all(np.diff(s) <= 1e-15) and s[0] == pytest.approx(1, abs=1e-6) and s[-1] < 0.05


def test_edge_cases():
    assert solve_lambda(np.array([3.0, 3.0, 3.0]), 0.5) == 0.0  # all equal: every lambda works
    assert solve_lambda(np.array([1.0, 2.0]), 1.0) == 0.0
    # a single minimum among 4: survival >= 1/4, so 0.2 is unreachable -> huge lambda
    lam = solve_lambda(np.array([0.0, 1.0, 1.0, 1.0]), 0.2)
    assert survival_rate(np.array([0.0, 1.0, 1.0, 1.0]), lam) == pytest.approx(0.25)
    # infinite energies are ignored
    e = np.array([1.0, 2.0, np.inf, 3.0, np.inf, 0.5])
    lam = solve_lambda(e, 0.6)
    assert survival_rate(e[np.isfinite(e)], lam) == pytest.approx(0.6, rel=1e-9)
    with pytest.raises(InputError, match="alpha"):
        solve_lambda(e, 0.0)


def test_apf_layers_use_the_target_survival_rate():
    opt = AnnealedParticleFilter(n_particles=50, alpha=(0.3, 0.5, 0.7))
    seen = []

    def energy(x):
        v = sphere(x)
        seen.append(v)
        return v

    res = opt.run(energy, np.full(4, 2.0), np.eye(4), budget=250, rng=0)
    assert res.n_evals == 250 and len(seen) == 5
    for e, lam, alpha in zip(seen, res.info["lambdas"], [0.3, 0.5, 0.7, 0.7, 0.7], strict=True):
        assert survival_rate(e, lam) == pytest.approx(alpha, rel=1e-9)
    assert res.energy < sphere(np.full(4, 2.0))[0]


def test_apf_config_validation():
    with pytest.raises(InputError, match="alpha"):
        AnnealedParticleFilter(alpha=1.5)
    with pytest.raises(InputError, match="n_particles"):
        AnnealedParticleFilter(n_particles=1)
    with pytest.raises(InputError, match="resampling"):
        AnnealedParticleFilter(resampling="x")
