"""Gradual sampling (6.4, Alg. 12): schedules, NEP per block, subdivision, sample sets."""

import numpy as np
import pytest

from pipeline.core.errors import InputError
from pipeline.observe import gradual as G


def test_beta_and_blur_schedules():
    cfg = G.GradualConfig(beta_first=0.02, beta_last=0.32, layers=5, blur_first=2.0, blur_layers=2)
    betas = [cfg.beta(m) for m in range(5)]
    np.testing.assert_allclose(betas, [0.02, 0.04, 0.08, 0.16, 0.32])
    assert [cfg.blur_sigma(m) for m in range(4)] == [2.0, 1.0, 0.0, 0.0]
    with pytest.raises(InputError, match="beta_first"):
        G.GradualConfig(beta_first=0)
    with pytest.raises(InputError, match="min_block"):
        G.GradualConfig(block=8, min_block=16)


def test_blocks_tile_the_image():
    b = G.initial_blocks(50, 70, 16)
    assert (b[:, 2] * b[:, 3]).sum() == 50 * 70
    cover = np.zeros((50, 70), int)
    for y0, x0, h, w in b:
        cover[y0 : y0 + h, x0 : x0 + w] += 1
    assert (cover == 1).all()


def test_block_statistics_against_direct_means():
    rng = np.random.default_rng(0)
    e = rng.random((5, 32, 48))
    b = G.initial_blocks(32, 48, 16)
    s = G.block_statistics(e, b)
    for i, (y0, x0, h, w) in enumerate(b):
        per = e[:, y0 : y0 + h, x0 : x0 + w].mean(axis=(1, 2))
        assert s[i] == pytest.approx(per.mean() + per.std())


def test_nep_total_follows_beta_and_centroid_decay():
    b = G.initial_blocks(96, 128, 16)
    nep = G.points_per_block(b, np.ones(len(b)), 0.1, None, 50.0, 1)
    assert abs(nep.sum() - 0.1 * 96 * 128) < len(b)  # rounding only
    near = G.points_per_block(b, np.ones(len(b)), 0.1, (64.0, 48.0), 20.0, 0)
    centre = np.argmin(np.hypot(b[:, 1] + 8 - 64, b[:, 0] + 8 - 48))
    corner = 0
    assert near[centre] > near[corner]
    busy = np.ones(len(b))
    busy[5] = 10
    assert G.points_per_block(b, busy, 0.1, None, 50.0, 1)[5] > 5 * nep[5]


def test_sampler_draws_in_blocks_subdivides_and_grows():
    s = G.GradualSampler(96, 128, G.GradualConfig(block=16, min_block=4), rng=0)
    idx0 = s.indices
    assert len(np.unique(idx0)) == len(idx0) and idx0.min() >= 0 and idx0.max() < 96 * 128
    assert s.fraction == pytest.approx(0.03, abs=0.01)
    # weights make the sample sum an unbiased estimate of the full sum
    img = np.random.default_rng(1).random(96 * 128)
    est = [np.sum(G.GradualSampler(96, 128, rng=k).weights * img[G.GradualSampler(96, 128, rng=k).indices])
           for k in range(5)]
    assert np.mean(est) == pytest.approx(img.sum(), rel=0.05)
    # errors concentrated in one region: its blocks split and collect more samples
    err = np.zeros((4, 96, 128))
    err[:, 32:64, 64:96] = np.random.default_rng(2).random((4, 32, 32))
    n_blocks = len(s.blocks)
    s.update(err)
    assert len(s.blocks) > n_blocks
    s.set_layer(5, centroid=(80.0, 48.0))
    m = s.mask
    assert m[32:64, 64:96].mean() > 4 * m.mean() * 0.5
    assert s.fraction > 0.03
    s.set_layer(9)
    assert s.fraction == pytest.approx(0.3, rel=0.5)
    with pytest.raises(InputError, match="errors"):
        s.update(np.zeros((2, 5, 5)))


def test_update_from_sample_values():
    s = G.GradualSampler(64, 64, rng=3)
    vals = np.ones((3, len(s.indices)))
    s.update(vals)
    assert np.all(np.isfinite(s.stats))
