"""The common optimiser interface: bounds rules, energy bookkeeping, perturbation strategies, tracking."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.core import rotations
from pipeline.core.errors import InputError
from pipeline.optimise import METHODS, TRACKER_METHODS, minimise
from pipeline.optimise.annealing import AnnealedParticleFilter
from pipeline.optimise.base import EnergyCounter, check_problem
from pipeline.optimise.bounds import Bounds, reflect
from pipeline.optimise.cma_annealing import CMAAnnealing
from pipeline.optimise.functions import sphere
from pipeline.optimise.perturbation import AdditivePerturbation, TangentPerturbation
from pipeline.optimise.sequential import SequentialOptimiser, TrackingState


@settings(max_examples=200, deadline=None)
@given(x=st.floats(-1e4, 1e4), lo=st.floats(-10, 10), w=st.floats(1e-3, 10))
def test_reflect_lands_inside_and_matches_mirror(x, lo, w):
    hi = lo + w
    y = float(reflect(np.array([x]), np.array([lo]), np.array([hi]))[0])
    assert lo - 1e-9 * max(1, abs(x)) <= y <= hi + 1e-9 * max(1, abs(x))
    if lo <= x <= hi:
        assert y == x
    elif hi < x <= hi + w:  # one mirror at the upper limit
        assert y == pytest.approx(2 * hi - x, abs=1e-9)
    elif lo - w <= x < lo:
        assert y == pytest.approx(2 * lo - x, abs=1e-9)


def test_reflect_half_bounded_and_clip():
    b = Bounds(np.array([0.0, -np.inf]), np.array([np.inf, 1.0]))
    y = b.apply(np.array([[-2.0, 5.0], [3.0, -7.0]]))
    np.testing.assert_array_equal(y, [[2.0, -3.0], [3.0, -7.0]])
    c = Bounds(np.array([0.0, 0.0]), np.array([1.0, 1.0]), rule="clip")
    np.testing.assert_array_equal(c.apply(np.array([[-2.0, 0.5], [3.0, 1.0]])), [[0.0, 0.5], [1.0, 1.0]])
    # reflection keeps a Gaussian's density continuous: no mass piles up exactly on the limit
    x = np.random.default_rng(0).normal(0.0, 1.0, (20000, 1))
    r = Bounds.box(0.0, 5.0, 1).apply(x)
    assert np.mean(r == 0.0) < 1e-3 and np.mean(Bounds.box(0.0, 5.0, 1, "clip").apply(x) == 0.0) > 0.4


def test_bounds_validation():
    with pytest.raises(InputError, match="lower"):
        Bounds(np.array([1.0]), np.array([0.0]))
    with pytest.raises(InputError, match="rule"):
        Bounds(np.zeros(2), np.ones(2), rule="wrap")
    with pytest.raises(InputError, match="upper"):
        Bounds(np.zeros(2), np.ones(3))


def test_check_problem():
    x0, P0 = check_problem([1.0, 2.0], [0.1, 0.2], None)
    np.testing.assert_array_equal(P0, np.diag([0.1, 0.2]))
    with pytest.raises(InputError, match="P0"):
        check_problem([1.0, 2.0], np.array([[1.0, 2.0], [0.0, 1.0]]), None)
    with pytest.raises(InputError, match="P0"):
        check_problem([1.0, 2.0], -np.eye(2), None)
    with pytest.raises(InputError, match="x0"):
        check_problem([np.nan, 2.0], np.eye(2), None)
    with pytest.raises(InputError, match="bounds"):
        check_problem([1.0, 2.0], np.eye(2), Bounds.box(0, 1, 3))


def test_energy_counter_budget_history_and_nan():
    calls = []

    def energy(x):
        calls.append(len(x))
        v = sphere(x)
        v[0] = np.nan
        return v

    c = EnergyCounter(energy, 2, 7)
    x = np.arange(10.0).reshape(5, 2)
    e1 = c(x)
    assert math.isinf(e1[0]) and e1[1] == sphere(x[1:2])[0]
    e2 = c(x[::-1])
    assert calls == [5, 2] and c.exhausted and c.n_evals == 7
    assert np.all(np.isinf(e2[2:])), "rows past the budget must not be evaluated"
    h = c.history()
    assert h.shape == (7,) and np.all(np.diff(h) <= 0) and math.isinf(h[0])
    assert h[-1] == c.best_energy == min(sphere(x[1:])[0], sphere(x[::-1][1:2])[0])
    with pytest.raises(InputError, match="energy"):
        EnergyCounter(lambda x: np.zeros(3), 2, 5)(np.zeros((2, 2)))
    with pytest.raises(InputError, match="-inf"):
        EnergyCounter(lambda x: np.full(len(x), -np.inf), 2, 5)(np.zeros((2, 2)))


def test_tangent_perturbation_is_a_body_frame_rotation():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(50, 7)) * [1, 0.5, 1, 9, 1, 0.4, 1]
    n = rng.normal(size=(50, 7)) * 0.2
    tp = TangentPerturbation(((0, 1, 2), (4, 5, 6)), order="ZXY")
    y = tp.perturb(x, n, rng)
    for idx in ([0, 1, 2], [4, 5, 6]):
        # the noise of the angle about axis "ZXY"[k] is the rotation-vector component about that axis
        rotvec = n[:, idx][:, [1, 2, 0]]  # (x, y, z) components = noise of the X, Y, Z angles
        want = rotations.euler_to_matrix(x[:, idx], "ZXY") @ rotations.axis_angle_to_matrix(rotvec)
        np.testing.assert_allclose(rotations.euler_to_matrix(y[:, idx], "ZXY"), want, atol=1e-12)
        assert np.all(np.abs(y[:, idx] - x[:, idx]) < 1.5), "Euler angles must stay near the old ones"
    np.testing.assert_allclose(y[:, 3], x[:, 3] + n[:, 3])
    # parent-frame variant and extrinsic angles
    tp2 = TangentPerturbation(((0, 1, 2),), order="XYZ", extrinsic=True, frame="parent")
    y2 = tp2.perturb(x, n, rng)
    rot = rotations.euler_to_matrix(x[:, :3], "XYZ", extrinsic=True)
    want = rotations.axis_angle_to_matrix(n[:, :3]) @ rot
    np.testing.assert_allclose(rotations.euler_to_matrix(y2[:, :3], "XYZ", extrinsic=True), want, atol=1e-12)
    with pytest.raises(InputError, match="triples"):
        TangentPerturbation(((0, 1),))
    with pytest.raises(InputError, match="triples"):
        TangentPerturbation(((0, 1, 2), (2, 3, 4)))


def test_optimiser_with_tangent_hook_finds_a_rotation():
    """Recover a 3-DOF rotation (plus one additive DOF) through the tangent perturbation."""
    target = rotations.euler_to_matrix(np.array([0.7, -0.4, 1.1]), "ZXY")

    def energy(x):
        r = rotations.euler_to_matrix(x[:, :3], "ZXY")
        return np.sum((r - target) ** 2, axis=(1, 2)) + (x[:, 3] - 0.3) ** 2

    # the first version: the thesis' velocity keeps a spread of ~sqrt(c_v) (cma_annealing docstring)
    res = CMAAnnealing.first_version(60).run(energy, np.zeros(4), np.eye(4) * 0.3, budget=1200, rng=3,
                                           perturbation=TangentPerturbation(((0, 1, 2),)))
    assert res.energy < 1e-3


def test_minimise_dispatch_and_unknown_method():
    r = minimise(sphere, np.ones(3), np.eye(3) * 0.1, method="cmaes", budget=300, rng=0)
    assert r.method == "cmaes" and r.n_evals == 300
    with pytest.raises(InputError, match="method"):
        minimise(sphere, np.ones(3), np.eye(3), method="nelder-mead")


def test_registry_names_every_method_once_and_the_tracker_its_three():
    for name, method in METHODS.items():
        assert method.cls.name == name, f"{method.cls.__name__} is named {method.cls.name!r}, not {name!r}"
        assert method.description and "\n" not in method.description, name
        opt = method.make(7)
        assert getattr(opt, method.population) == 7, f"{name}: make(7) did not set {method.population}"
        r = minimise(sphere, np.ones(3), np.eye(3) * 0.1, method=name, budget=60, rng=0)
        assert r.method == name and r.n_evals <= 60
    assert set(METHODS) == {"pf", "apf", "pso", "cmaes", "cma_annealing", "cma_annealing_first"}
    assert TRACKER_METHODS == ("cmaes", "cma_annealing", "cma_annealing_first", "apf"), \
        "mocap track --optimiser changed its choices"


def test_the_track_command_offers_the_registry_s_tracker_methods():
    import argparse

    from pipeline.commands import track

    parser = argparse.ArgumentParser()
    track.add_arguments(parser)
    action = next(a for a in parser._actions if a.dest == "optimiser")
    assert tuple(action.choices) == TRACKER_METHODS and action.default == "cmaes"
    for name in TRACKER_METHODS:
        assert METHODS[name].description in action.help


def test_sequential_optimiser_carries_particles_and_blends_covariance():
    d = 5
    P0 = np.eye(d) * 0.04
    seq = SequentialOptimiser(CMAAnnealing(n_particles=40), np.zeros(d), P0, budget=400, beta=0.7,
                              bounds=Bounds.box(-3, 3, d))
    targets = [np.full(d, 0.1 * t) for t in range(4)]
    rng = np.random.default_rng(0)
    for t, c in enumerate(targets):
        res = seq.step(lambda x, c=c: sphere(x - c), rng=rng)
        st_ = seq.state
        assert st_.frame == t + 1
        np.testing.assert_allclose(st_.covariance, 0.7 * res.covariance + 0.3 * P0)  # P_{0,t} blend
        np.testing.assert_array_equal(st_.particles, res.particles)
        assert res.energy < 0.05
    # the next frame starts from the carried best pose (particle 0 of the first layer)
    first = []
    seq.step(lambda x: (first.append(x.copy()), sphere(x))[1], rng=1)
    np.testing.assert_array_equal(first[0][0], st_.x)
    # checkpoint round trip
    again = TrackingState.from_arrays(seq.state.to_arrays())
    np.testing.assert_array_equal(again.particles, seq.state.particles)
    assert again.frame == seq.state.frame == 5
    with pytest.raises(InputError, match="beta"):
        SequentialOptimiser(CMAAnnealing(), np.zeros(2), np.eye(2), budget=10, beta=1.5)


def test_sequential_apf_with_motion_prediction_shift():
    d = 3
    seq = SequentialOptimiser(AnnealedParticleFilter(n_particles=30), np.zeros(d), np.eye(d) * 0.01,
                              budget=300, beta=0.0)
    seq.step(lambda x: sphere(x - 0.2), rng=0)
    prev = seq.state.x.copy()
    np.testing.assert_array_equal(seq.state.covariance, np.eye(d) * 0.01)  # beta = 0: always P_0
    first = []
    shift = np.array([0.1, -0.2, 0.3])
    seq.step(lambda x: (first.append(x.copy()), sphere(x))[1], rng=1, shift=shift)
    np.testing.assert_allclose(first[0][0], prev + shift)
    assert np.abs(first[0].mean(axis=0) - (prev + shift)).max() < 0.1


def test_additive_is_default():
    rng = np.random.default_rng(0)
    x, n = rng.normal(size=(3, 2)), rng.normal(size=(3, 2))
    np.testing.assert_array_equal(AdditivePerturbation().perturb(x, n, rng), x + n)


def test_tangent_perturbation_with_per_joint_orders_and_signs():
    from pipeline.core import rotations

    rng = np.random.default_rng(3)
    pert = TangentPerturbation(((0, 1, 2), (3, 4, 5)), orders=("XYZ", "YXZ"), signs=((-1, 1, 1), (1, -1, 1)))
    x = rng.normal(scale=0.4, size=(20, 6))
    n = rng.normal(scale=0.1, size=(20, 6))
    y = pert.perturb(x, n, rng)
    for cols, order, sg in (((0, 1, 2), "XYZ", (-1, 1, 1)), ((3, 4, 5), "YXZ", (1, -1, 1))):
        c, s = list(cols), np.array(sg)
        rotvec = np.zeros((len(x), 3))
        for k, axis in enumerate(order):
            rotvec[:, "XYZ".index(axis)] = s[k] * n[:, c[k]]
        want = rotations.euler_to_matrix(x[:, c] * s, order) @ rotations.axis_angle_to_matrix(rotvec)
        got = rotations.euler_to_matrix(y[:, c] * s, order)
        np.testing.assert_allclose(got, want, atol=1e-10)
    np.testing.assert_allclose(pert.perturb(x, np.zeros_like(n), rng), x, atol=1e-12)
