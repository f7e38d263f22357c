"""Mutual information (6.3): maximal for identical images, inversion invariant, drops with misalignment."""

import numpy as np
import pytest

from pipeline.core.errors import InputError
from pipeline.observe import mi as M


def _image(h=64, w=64, seed=0):
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:h, :w]
    img = 50 + 30 * np.sin(xx / 5.0) * np.cos(yy / 7.0) + 5 * rng.standard_normal((h, w))
    return np.clip(img, 0, 100)


def test_mi_of_image_with_itself_is_maximal():
    x = _image()
    self_mi = M.mutual_information(x, x, 32, (0, 100))
    rng = np.random.default_rng(1)
    others = [_image(seed=2), x + 10 * rng.standard_normal(x.shape), np.roll(x, 3, 1), np.full_like(x, 40.0)]
    for o in others:
        assert M.mutual_information(x, o, 32, (0, 100)) < self_mi
    # without Parzen smoothing MI(x, x) is the histogram entropy
    p = np.bincount(M._bin(x.ravel(), 0, 100, 32), minlength=32) / x.size
    ent = -np.sum(p[p > 0] * np.log(p[p > 0]))
    assert M.mutual_information(x, x, 32, (0, 100), sigma=0) == pytest.approx(ent, rel=1e-12)


def test_mi_invariant_to_intensity_inversion():
    x = _image()
    y = np.roll(x, 1, 0) + 2.0 * np.random.default_rng(3).standard_normal(x.shape)
    y = np.clip(y, 0, 99.999)
    a = M.mutual_information(x, y, 32, (0, 100))
    b = M.mutual_information(x, 100.0 - y, 32, (0, 100))
    assert a == pytest.approx(b, rel=1e-9)


def test_mi_drops_with_misalignment():
    x = _image()
    vals = [M.mutual_information(x, np.roll(x, s, 1), 32, (0, 100)) for s in range(6)]
    assert np.all(np.diff(vals) < 0)


def test_mi_energy_batched_matches_reference_and_weights():
    rng = np.random.default_rng(4)
    obs = np.stack([_image(32, 40, 5), rng.uniform(-20, 20, (32, 40)), rng.uniform(-20, 20, (32, 40))], -1)
    syn = np.stack([obs, np.roll(obs, 4, 1), obs[::-1]])
    cfg = M.MIConfig(bins=16, sigma=1.0, weights=(1.0, 0.5, 0.25))
    e = M.mi_energy(obs, syn, cfg)
    for n in range(3):
        ref = -sum(k * M.mutual_information(obs[..., c], syn[n, ..., c], 16, cfg.ranges[c], 1.0)
                   for c, k in enumerate(cfg.weights))
        assert e[n] == pytest.approx(ref, rel=1e-12)
    assert np.argmin(e) == 0
    idx = np.arange(0, 32 * 40, 3)
    e_s = M.mi_energy(obs, syn, cfg, samples=idx)
    assert e_s.shape == (3,) and np.argmin(e_s) == 0
    with pytest.raises(InputError, match="bins"):
        M.MIConfig(bins=1)
    with pytest.raises(InputError, match="synthesised"):
        M.mi_energy(obs, syn[:, :10])


def test_compose_over_background():
    bg = np.zeros((4, 5, 3), np.float32)
    model = np.ones((2, 4, 5, 3))
    mask = np.zeros((2, 4, 5), bool)
    mask[1, 2, 3] = True
    out = M.compose_over_background(model, mask, bg)
    assert out[0].sum() == 0 and out[1, 2, 3].tolist() == [1, 1, 1] and out[1].sum() == 3


def test_joint_energies_compiled_equal_scipy_parzen():
    """The compiled eq. 6.3.2 from joint histograms equals the scipy Parzen window path per channel."""
    rng = np.random.default_rng(7)
    joints = rng.integers(0, 40, (5, 3, 16, 16)) * (rng.random((5, 3, 16, 16)) < 0.3)
    joints[1, 2] = 0  # an empty channel adds nothing
    for cfg in (M.MIConfig(bins=16, sigma=1.0, weights=(1.0, 0.5, 0.25)), M.MIConfig(bins=16, sigma=0.0),
                M.MIConfig(bins=16, sigma=2.3, weights=(0.0, 1.0, 1.0))):
        want = np.zeros(5)
        for c in range(3):
            if cfg.weights[c]:
                want -= cfg.weights[c] * M._mi_from_joint(joints[:, c], cfg.sigma)
        assert np.allclose(M.mi_energy_from_joints(joints, cfg), want, rtol=1e-12, atol=1e-13)


def test_fast_path_equals_synthesised_images():
    """The binned-observation path (covered pixels moved out of the background histogram) gives
    the energies of mi_energy on the model drawn over the background, at every sample."""
    from pipeline.observe import likelihood as L
    from pipeline.observe import synthetic as S
    from pipeline.render.raster import faces_at_samples
    from pipeline.render.scene import Scene

    size = (64, 48)
    v, f = S.ellipsoid_mesh((0.3, 0.15, 0.5))
    cams = S.ring_cameras(3, size, fov=40.0)
    scene = Scene(S.rigid_body(v), cams, f, S.vertex_colours_lab(v), cull_backfaces=True)
    true = np.array([0.02, -0.03, 0.01, 0.2, 0.1, -0.1])
    obs = S.observe(scene, true)
    cfg = M.MIConfig(bins=24, sigma=1.0, weights=(1.0, 0.7, 0.3))
    lik = L.MutualInformationLikelihood(obs, scene, config=cfg)
    poses = true + np.random.default_rng(2).normal(0, 0.05, (7, true.size))
    screen = scene.screen(poses)
    fa = faces_at_samples(screen, scene.faces, lik.samples.rows, cull_backfaces=True)
    assert 0.05 < (fa >= 0).mean() < 0.9  # covered and background samples both exercised
    e = lik.energy_from_screen(screen)
    assert np.allclose(e, lik.energy_reference(screen), rtol=0, atol=1e-12)
    e_all = lik(np.vstack([true, poses]))
    assert np.argmin(e_all) == 0  # the true pose shares the most information
    # shifted by the frame's MI(obs, obs): 0 where the synthesis is the observation, > 0 elsewhere
    assert abs(e_all[0]) < 1e-9 and np.all(e_all[1:] > 1e-3)
    sub = L.MutualInformationLikelihood(obs, scene, n_samples=300)  # sampled pixels: same equality
    assert np.allclose(sub.energy_from_screen(screen), sub.energy_reference(screen), rtol=0, atol=1e-12)
