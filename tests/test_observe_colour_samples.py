"""The fused colour-sample kernels against their references.

- ``ciede2000_at_samples`` (visible face -> interpolated model colour -> CIEDE2000, one pass) on
  Sharma, Wu & Dalal's 34 published pairs, on background samples, and bit for bit against the
  separate passes it replaces (``Scene.colours_at`` + ``ciede2000_mean_fast``), and to float32
  rounding against the numpy ``delta_e_ciede2000`` on full colour renders;
- the silhouette pass that also keeps the z-buffer at the samples equals the two passes apart;
- a ``WeightedSum`` of a silhouette and a CIEDE2000 term gives the sum of the terms bit for bit.
"""

from pathlib import Path

import numpy as np
import pytest

from pipeline.core.errors import InputError
from pipeline.observe import likelihood as L
from pipeline.observe import synthetic as S
from pipeline.observe.colour import ciede2000_mean_fast, delta_e_ciede2000
from pipeline.observe.colour_samples import ciede2000_at_samples, colour_samples
from pipeline.render.fused import fused_silhouette_scores
from pipeline.render.raster import faces_at_samples, sample_rows
from pipeline.render.scene import Scene

SIZE = (80, 60)
SHARMA = Path(__file__).parent / "data" / "ciede2000_sharma2005.csv"


@pytest.fixture(scope="module")
def frame():
    v, f = S.ellipsoid_mesh((0.3, 0.15, 0.5))
    cams = S.ring_cameras(4, SIZE, fov=40.0)
    scene = Scene(S.rigid_body(v), cams, f, S.vertex_colours_lab(v), cull_backfaces=True)
    true = np.array([0.02, -0.03, 0.01, 0.2, 0.1, -0.1])
    return scene, S.observe(scene, true), true


def _poses(true, n, seed):
    return true + np.random.default_rng(seed).normal(0, 0.03, (n, true.size))


def test_sharma_pairs_through_the_kernel():
    """A flat-coloured triangle (Sharma's first colour) seen at one sample per view against an observed
    pixel of the second colour: the kernel's mean is the published difference; a sample off the
    triangle scores the background against the observation."""
    d = np.loadtxt(SHARMA, delimiter=",", comments="#")
    lab1, lab2, expected = d[:, 1:4], d[:, 4:7], d[:, 7]
    n = len(d)
    w, h = 16, 12
    faces = np.array([[0, 1, 2]], np.int32)
    tri = np.array([[1.0, 1.0, 2.0], [14.0, 1.5, 2.5], [2.0, 10.0, 3.0]])  # pixel x, y, depth
    screen = np.broadcast_to(tri, (1, n, 3, 3)).copy()
    inside, outside = 4 * w + 4, 11 * w + 15
    obs = np.zeros((n, h * w, 3))
    bg = np.zeros((n, h * w, 3))
    obs[:, inside] = lab2
    obs[:, outside] = lab2
    bg[:, outside] = lab1[::-1]
    for i in range(n):  # one view per pair: the triangle wears colour lab1[i]
        samples = colour_samples(obs[i : i + 1], bg[i : i + 1], [np.array([outside, inside])], (w, h))
        fa = faces_at_samples(screen[:, i : i + 1], faces, samples.rows)
        assert fa.tolist() == [[[0, -1]]]  # sorted: the inside sample first
        e = ciede2000_at_samples(fa, screen[:, i : i + 1], faces, np.repeat(lab1[i][None], 3, 0), samples)
        want = 0.5 * (expected[i] + delta_e_ciede2000(lab1[::-1][i], lab2[i]))
        assert abs(e[0, 0] - want) < 1e-4, f"pair {i + 1}"


def test_colour_term_equals_the_separate_passes_bit_for_bit(frame):
    scene, obs, true = frame
    lik = L.ColourDeltaE(obs, scene, n_samples=700)
    poses = _poses(true, 9, 3)
    screen = scene.screen(poses)
    syn = lik.synthesised(screen)  # visibility + interpolation, then CIEDE2000 apart (the former path)
    old = np.mean([ciede2000_mean_fast(s, lik._obs_flat[v][lik.pixels[v]], lik._bg_flat[v][lik.pixels[v]])
                   for v, s in enumerate(syn)], axis=0)  # fmt: skip
    got = lik(poses)
    assert np.array_equal(got, old)
    # and the numpy formula on full colour renders (float32 images: rounding only)
    ref = lik.synthesised_reference(screen)
    want = np.mean([delta_e_ciede2000(r, lik._obs_flat[v][lik.pixels[v]][None]).mean(1)
                    for v, r in enumerate(ref)], axis=0)  # fmt: skip
    np.testing.assert_allclose(got, want, rtol=1e-4)
    assert got.min() > 0 and lik(true)[0] == pytest.approx(0.0, abs=1e-5)


def test_silhouette_pass_with_samples_equals_the_two_passes(frame):
    scene, obs, true = frame
    screen = scene.screen(_poses(true, 7, 4))
    rng = np.random.default_rng(5)
    pixels = [rng.choice(SIZE[0] * SIZE[1], 900 - 100 * v, replace=False) for v in range(4)]  # unsorted
    rows = sample_rows(pixels, SIZE)
    sil = L.RelaxedSilhouette(obs, scene)
    for cull in (False, True):
        plain = fused_silhouette_scores(screen, scene.faces, target=sil.target, cull_backfaces=cull)
        both = fused_silhouette_scores(
            screen, scene.faces, target=sil.target, cull_backfaces=cull, samples=rows
        )
        for k, a in plain.items():
            assert np.array_equal(both[k], a), k
        fa = faces_at_samples(screen, scene.faces, rows, cull_backfaces=cull)
        assert np.array_equal(both["faces_at"], fa)
        assert 0.01 < (fa[:, 0, : rows.counts[0]] >= 0).mean() < 0.99  # both cases are exercised
        assert np.all(fa[:, 1, rows.counts[1] :] == -1)  # padding past a view's samples


@pytest.mark.parametrize("silhouette", [L.RelaxedSilhouette, L.SilhouetteXOR])
def test_weighted_sum_shares_the_pass_and_equals_its_terms(frame, silhouette):
    scene, obs, true = frame
    sil, col = silhouette(obs, scene), L.ColourDeltaE(obs, scene, n_samples=600)
    both = L.WeightedSum([(1.0, sil), (0.05, col)])
    assert both.shared_pass is not None and both.shared_pass[0] == 0
    assert [j for j, _ in both.shared_pass[2]] == [1]
    poses = _poses(true, 6, 6)
    for layer in (0, 9):
        both.set_layer(layer)
        assert np.array_equal(both(poses), 0.0 + 1.0 * sil(poses) + 0.05 * col(poses))


def test_weighted_sum_shares_the_pass_with_mi_and_colour(frame):
    """Silhouette + CIEDE2000 + MI: one raster pass at MI's pixels, CIEDE2000 reading its subset."""
    scene, obs, true = frame
    sil, col, mi = L.RelaxedSilhouette(obs, scene), L.ColourDeltaE(obs, scene, n_samples=600), \
        L.MutualInformationLikelihood(obs, scene)
    three = L.WeightedSum([(1.0, sil), (0.05, col), (1.0, mi)])
    i, rows, readers = three.shared_pass
    assert i == 0 and rows is mi.samples.rows
    assert dict(readers)[2] is None and dict(readers)[1] is not None  # colour reads MI's columns
    poses = _poses(true, 6, 6)
    for layer in (0, 9):
        three.set_layer(layer)
        want = 0.0 + 1.0 * sil(poses) + 0.05 * col(poses) + 1.0 * mi(poses)
        assert np.allclose(three(poses), want, rtol=0, atol=1e-12)
    cie94 = L.ColourDeltaE(obs, scene, metric="cie94", n_samples=600)
    assert L.WeightedSum([(1.0, sil), (0.05, cie94)]).shared_pass is None  # CIE94 keeps its own path


def test_bad_inputs(frame):
    scene, obs, true = frame
    lik = L.ColourDeltaE(obs, scene, n_samples=300)
    screen = scene.screen(true[None])
    fa = faces_at_samples(screen, scene.faces, lik.samples.rows)
    with pytest.raises(InputError, match="face_at"):
        ciede2000_at_samples(fa[:, :, :-1], screen, scene.faces, scene.colours, lik.samples)
    with pytest.raises(InputError, match="colours"):
        ciede2000_at_samples(fa, screen, scene.faces, scene.colours[:, :2], lik.samples)
    with pytest.raises(InputError, match="observed"):
        colour_samples(obs.lab[:, :-1], obs.background_lab, lik.pixels, SIZE)
    with pytest.raises(InputError, match="pixels"):
        sample_rows([np.array([SIZE[0] * SIZE[1]])], SIZE)
    with pytest.raises(InputError, match="samples"):
        fused_silhouette_scores(
            screen,
            scene.faces,
            target=L.SilhouetteXOR(obs, scene).target,
            samples=sample_rows(lik.pixels[:2], SIZE),
        )


def test_subset_columns_gather_the_sub_z_buffer(frame):
    from pipeline.render.raster import gather_columns, subset_columns

    scene, obs, true = frame
    rng = np.random.default_rng(5)
    big = [rng.choice(SIZE[0] * SIZE[1], 900, replace=False) for _ in range(4)]
    small = [rng.choice(b, 100 + 50 * v, replace=False) for v, b in enumerate(big)]
    rb, rs = sample_rows(big, SIZE), sample_rows(small, SIZE)
    cols = subset_columns(rb, rs)
    screen = scene.screen(_poses(true, 3, 1))
    fa_big = faces_at_samples(screen, scene.faces, rb, cull_backfaces=True)
    got = gather_columns(fa_big, cols, rs.sample_x.shape[1])
    assert np.array_equal(got, faces_at_samples(screen, scene.faces, rs, cull_backfaces=True))
    outside = [np.setdiff1d(np.arange(SIZE[0] * SIZE[1]), b)[:1] for b in big]
    other = [np.append(s, o) for s, o in zip(small, outside, strict=True)]
    assert subset_columns(rb, sample_rows(other, SIZE)) is None  # a pixel outside the big set
