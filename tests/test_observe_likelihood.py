"""Batched likelihoods on synthetic renders: shapes, layers, combination, and 1-DOF sweeps.

The fast sweeps use a rigid ellipsoid (6 DOFs) rendered by the real rasteriser from 4 cameras at
80x60; every likelihood must have its minimum at the true value of each swept DOF, within one step
(3.3 cm / 10 deg). The articulated body sweeps live in test_observe_sweeps_body.py.
"""

import numpy as np
import pytest

from pipeline.core.errors import InputError
from pipeline.observe import likelihood as L
from pipeline.observe import synthetic as S
from pipeline.observe.observations import FrameObservations
from pipeline.observe.sweep import standard_offsets, sweep_dof
from pipeline.render.scene import Scene

SIZE = (80, 60)


@pytest.fixture(scope="module")
def frame():
    v, f = S.ellipsoid_mesh((0.3, 0.15, 0.5))
    cams = S.ring_cameras(4, SIZE, fov=40.0)
    scene = Scene(S.rigid_body(v), cams, f, S.vertex_colours_lab(v))
    true = np.array([0.02, -0.03, 0.01, 0.2, 0.1, -0.1])
    return scene, S.observe(scene, true), true


def _all(scene, obs):
    return {
        "xor": L.SilhouetteXOR(obs, scene),
        "silhouette": L.RelaxedSilhouette(obs, scene),
        "colour": L.ColourLab(obs, scene),
        "ciede2000": L.ColourDeltaE(obs, scene, n_samples=800),
        "cie94": L.ColourCIE94(obs, scene, n_samples=800),
        "mi": L.MutualInformationLikelihood(obs, scene),
        "gradual": L.GradualSampling(obs, scene),
        "compressive": L.CompressiveLikelihood(obs, scene),
        "compressive_single": L.CompressiveSingleLevel(obs, scene),
    }


def test_energies_batched_and_zero_at_truth(frame):
    scene, obs, true = frame
    liks = _all(scene, obs)
    poses = np.stack([true, true + 0.05])
    for name, lik in liks.items():
        e = lik(poses)
        assert e.shape == (2,), name
        assert e[0] < e[1], name
    for name in ("xor", "colour", "ciede2000", "cie94", "compressive", "compressive_single"):
        assert liks[name](true)[0] == pytest.approx(0.0, abs=1e-5), name


@pytest.mark.parametrize("dof", [0, 2, 3, 5])
def test_sweeps_minimum_at_truth(frame, dof):
    scene, obs, true = frame
    kind = "translation" if dof < 3 else "rotation"
    off = standard_offsets(kind, 7)
    step = off[1] - off[0]
    for name, lik in _all(scene, obs).items():
        # the relaxed energy deliberately widens its basin in early layers (its optimum then leans
        # towards a model grown into the relaxation ramp); at the last layer it is exact
        lik.set_layer(9)
        r = sweep_dof(lik, true, dof, off)
        assert abs(r.argmin_offset) <= step + 1e-12, (name, dof, r.energies)
        # the energy rises towards both ends of the sweep
        assert r.energies[0] > r.energies.min() and r.energies[-1] > r.energies.min(), (name, dof)


def test_layers_change_relaxation_sampling_and_sparsity(frame):
    scene, obs, true = frame
    rel = L.RelaxedSilhouette(obs, scene)
    e0 = rel(true + 0.03)
    rel.set_layer(9)
    assert rel.m == 0.0 and rel(true + 0.03) != e0
    gs = L.GradualSampling(obs, scene)
    f0 = gs.fraction
    gs(np.repeat(true[None], 4, 0) + np.random.default_rng(0).normal(0, 0.03, (4, 6)))
    gs.set_layer(9)
    assert gs.fraction > 3 * f0
    gc = L.GradualSampling(obs, scene, colour_weight=1.0)
    e = gc(np.stack([true, true + 0.04]))
    assert e[0] < e[1]
    gc.set_layer(9)
    assert gc(true)[0] == pytest.approx(0.0, abs=1e-9)
    cs = L.CompressiveLikelihood(obs, scene)
    k0 = cs.k
    cs.set_layer(9)
    assert cs.k > 5 * k0 and cs.m <= cs.n_coeffs


def test_weighted_sum_equals_sum_of_terms(frame):
    scene, obs, true = frame
    a, b = L.SilhouetteXOR(obs, scene), L.ColourLab(obs, scene)
    both = L.WeightedSum([(1.0, a), (0.01, b)])
    poses = true + np.random.default_rng(1).normal(0, 0.02, (5, 6))
    np.testing.assert_allclose(both(poses), a(poses) + 0.01 * b(poses), rtol=1e-12)
    both.set_layer(3)
    assert a.layer == 3 and b.layer == 3


def test_fused_xor_matches_full_render(frame):
    scene, obs, true = frame
    poses = true + np.random.default_rng(2).normal(0, 0.03, (6, 6))
    e = L.SilhouetteXOR(obs, scene)(poses)
    sil = scene.silhouettes(scene.screen(poses))
    ref = ((sil ^ obs.masks[None]).sum((2, 3)) / obs.masks.sum((1, 2))[None]).mean(1)
    np.testing.assert_allclose(e, ref, rtol=1e-12)


def test_bad_inputs(frame):
    scene, obs, _ = frame
    with pytest.raises(InputError, match="lab"):
        L.ColourLab(FrameObservations(masks=obs.masks), scene)
    with pytest.raises(InputError, match="poses"):
        L.SilhouetteXOR(obs, scene)(np.full((2, 6), np.nan))
    with pytest.raises(InputError, match="likelihood"):
        L.make_likelihood("chamfer2", obs, scene)
    with pytest.raises(InputError, match="masks"):
        FrameObservations(masks=np.zeros(5))


def test_observations_from_images_recover_silhouettes(frame):
    from pipeline.observe.colour import lab_to_rgb

    scene, obs, true = frame
    imgs = [lab_to_rgb(im) for im in obs.lab]
    bgs = [lab_to_rgb(bg) for bg in obs.background_lab]
    got = FrameObservations.from_images(imgs, bgs, smooth_radius=1.0)
    inter = (got.masks & obs.masks).sum()
    union = (got.masks | obs.masks).sum()
    assert inter / union > 0.95
    np.testing.assert_allclose(got.lab, obs.lab, atol=0.05)
    # the energies agree with those of the exact observation near the truth
    poses = np.repeat(true[None], 5, 0)
    poses[:, 0] += np.linspace(0, 0.08, 5)
    a = L.SilhouetteXOR(obs, scene)(poses)
    b = L.SilhouetteXOR(got, scene)(poses)
    assert np.all(np.diff(a) > 0) and np.all(np.diff(b) > 0)
    assert np.abs(a - b).max() < 0.1
    with pytest.raises(InputError, match="backgrounds"):
        FrameObservations.from_images(imgs, bgs[:2])


def test_reweighted_best(frame):
    scene, obs, true = frame
    cheap = L.SilhouetteXOR(obs, scene)
    costly = L.ColourDeltaE(obs, scene, n_samples=500)
    rw = L.ReweightedBest(cheap, costly, k=3, weight=0.1)
    poses = true + np.random.default_rng(5).normal(0, 0.03, (8, 6))
    poses[0] = true
    e = rw(poses)
    c = cheap(poses)
    best = np.argsort(c)[:3]
    np.testing.assert_allclose(e[best], c[best] + 0.1 * costly(poses[best]), rtol=1e-12)
    others = np.setdiff1d(np.arange(8), best)
    assert np.all(e[others] >= c[others])
    assert np.argmin(e) == 0


def test_colours_at_pixels_match_full_colour_render(frame):
    scene, obs, true = frame
    lik = L.ColourDeltaE(obs, scene, n_samples=600)
    poses = true + np.random.default_rng(6).normal(0, 0.03, (4, 6))
    screen = scene.screen(poses)
    fast = lik.synthesised(screen)
    ref = lik.synthesised_reference(screen)
    for f, r in zip(fast, ref, strict=True):
        # same visibility (the rasteriser's z-buffer), same snapped interpolation: float32 rounding only
        assert np.abs(f - r).max() < 1e-3
    # the compiled mean CIEDE2000 equals the reference formula on these pixels
    from pipeline.observe.colour import ciede2000_mean_fast, delta_e_ciede2000

    o = lik._obs_flat[0][lik.pixels[0]]
    np.testing.assert_allclose(ciede2000_mean_fast(fast[0], o), delta_e_ciede2000(fast[0], o[None]).mean(1),
                               rtol=1e-12)


def test_make_likelihood_layers(frame):
    scene, obs, _ = frame
    rel = L.make_likelihood("silhouette", obs, scene, layers=4)
    assert rel.schedule.layers == 4
    rel.set_layer(3)
    assert rel.m == 0.0
    comp = L.make_likelihood("compressive", obs, scene, layers=4, measurement="sparse")
    comp.set_layer(3)
    assert comp.schedule.level(3) == 3 and isinstance(comp.phi, L.cs.SparseSignMeasurement)
    assert L.make_likelihood("gradual", obs, scene, layers=4).config.layers == 4
    single = L.make_likelihood("compressive_single", obs, scene, layers=4)
    ms = []
    for layer in range(4):
        single.set_layer(layer)
        ms.append((single.k, single.m))
    assert len(set(ms)) == 1 and ms[0][1] == min(SIZE[0] * SIZE[1], L.cs.THESIS_SINGLE_M)
    assert single.schedule.layers == 4
    with pytest.raises(InputError, match="layers"):
        L.make_likelihood("silhouette", obs, scene, layers=0)


def test_compressive_fused_sparse_path_matches_unfused(frame, monkeypatch):
    scene, obs, true = frame
    poses = true + np.random.default_rng(4).normal(0, 0.04, (6, 6))
    for cls in (L.CompressiveLikelihood, L.CompressiveSingleLevel):
        lik = cls(obs, scene, measurement="sparse")
        for layer in (0, 9):
            lik.set_layer(layer)
            fused = lik(poses)
            with monkeypatch.context() as mp:  # the unfused reference: pairs, apply_pairs, eq. 7.3.4
                mp.setattr(L.cs, "fused_sparse_energy", lambda d, k, phi, y_obs, background=None,
                           cover=0.0: _unfused_energy(d, k, phi, y_obs, background, cover))
                ref = lik(poses)
            np.testing.assert_allclose(fused, ref, rtol=1e-12, err_msg=f"{cls.name} layer {layer}")
            assert fused.min() < fused.max()


def _unfused_energy(img, k, phi, y_obs, background, cover):
    d = img if background is None else np.where(img > cover, img - background[None], np.float32(0.0))
    y = phi.apply_pairs(*L.cs.haar_k_sparse_pairs(d, k))
    return np.stack([L.cs.compressive_energy(y_obs[v], y[:, v]) for v in range(d.shape[1])], axis=1)
