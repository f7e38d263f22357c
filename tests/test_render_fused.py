"""Fused render-and-score kernels against scores computed from rendered images."""

from __future__ import annotations

import numpy as np
import pytest
from render_helpers import ring_cameras, uv_sphere

from pipeline.core.errors import InputError
from pipeline.render import (
    colour_target,
    flatten_views,
    fused_colour_scores,
    fused_silhouette_scores,
    project_vertices,
    render_colour,
    render_silhouette,
    silhouette_target,
)
from pipeline.render.reference import colour_scores_reference, render_reference, silhouette_scores_reference

SIZE = (48, 36)


@pytest.fixture(scope="module")
def scene():
    v, f = uv_sphere(7, 10, 0.4)
    # two spheres: overlapping projections exercise the "count each pixel once" logic
    v2, f2 = uv_sphere(6, 9, 0.25, centre=(0.3, 0.1, 0.2))
    v, f = np.vstack([v, v2]), np.vstack([f, f2 + len(v)])
    rng = np.random.default_rng(5)
    posed = v[None] + rng.normal(0, 0.1, (5, 1, 3))
    cams = ring_cameras(SIZE)
    screen = project_vertices(posed, cams)  # (5, 3, V, 3)
    obs = render_silhouette(project_vertices(v[None] + 0.05, cams), f, SIZE)[0]  # (3, H, W)
    dist = rng.uniform(0, 5, (3, 3, SIZE[1], SIZE[0])).astype(np.float32)
    samples = rng.random((3, SIZE[1], SIZE[0])) < 0.4
    return dict(v=v, f=f, screen=screen, obs=obs, dist=dist, samples=samples, rng=rng)


@pytest.mark.parametrize("n_maps", [0, 1, 2, 3])
@pytest.mark.parametrize("sampled", [False, True])
def test_silhouette_scores_match_rendered_masks(scene, n_maps, sampled):
    flat, view = flatten_views(scene["screen"])
    masks = render_silhouette(flat, scene["f"], SIZE)
    dist = scene["dist"][:, :n_maps] if n_maps else None
    samp = scene["samples"] if sampled else None
    got = fused_silhouette_scores(flat, scene["f"], view, scene["obs"], dist, samp)
    ref = silhouette_scores_reference(masks, view, scene["obs"], dist, samp)
    for key in ("model_area", "overlap", "xor", "obs_area", "n_pixels"):
        np.testing.assert_array_equal(got[key], ref[key], err_msg=key)
    if n_maps:
        np.testing.assert_allclose(got["dist_sum"], ref["dist_sum"], rtol=1e-6)
    assert got["xor"].min() > 0 and got["overlap"].min() > 0


def test_silhouette_scores_culling_view_layout_and_index_samples(scene):
    f, screen = scene["f"], scene["screen"]
    idx = [np.flatnonzero(s) for s in scene["samples"]]
    a = fused_silhouette_scores(screen, f, obs_masks=scene["obs"], dist_maps=scene["dist"][:, 0],
                                sample_masks=idx)
    target = silhouette_target(scene["obs"], scene["dist"][:, 0], scene["samples"])
    b = fused_silhouette_scores(screen, f, target=target, cull_backfaces=True)
    assert a["xor"].shape == (5, 3) and a["dist_sum"].shape == (5, 3)
    np.testing.assert_array_equal(a["xor"], b["xor"])
    np.testing.assert_allclose(a["dist_sum"], b["dist_sum"], rtol=1e-9)
    mixed = [scene["samples"][0], idx[1], None]  # a mask, indices, the whole view
    m = fused_silhouette_scores(screen, f, obs_masks=scene["obs"], sample_masks=mixed)
    full = fused_silhouette_scores(screen, f, obs_masks=scene["obs"])
    np.testing.assert_array_equal(m["xor"][:, :2], a["xor"][:, :2])
    np.testing.assert_array_equal(m["xor"][:, 2], full["xor"][:, 2])
    # against the numpy reference rasteriser, one render
    m = render_reference(screen[2, 1], f, SIZE, "silhouette")
    s = scene["samples"][1]
    assert a["xor"][2, 1] == ((m > 0) ^ (scene["obs"][1] > 0))[s].sum()
    # a pose far outside the image covers nothing: xor = |obs|
    off = screen.copy()
    off[..., 0] += 1000
    c = fused_silhouette_scores(off, f, target=target)
    np.testing.assert_array_equal(c["xor"], c["obs_area"])
    assert np.all(c["model_area"] == 0)


@pytest.mark.parametrize("sampled", [False, True])
def test_colour_scores_match_rendered_images(scene, sampled):
    rng = np.random.default_rng(7)
    flat, view = flatten_views(scene["screen"])
    f = scene["f"]
    lab = rng.uniform([0, -50, -50], [100, 50, 50], (len(scene["v"]), 3))
    obs = rng.uniform(0, 100, (3, SIZE[1], SIZE[0], 3)).astype(np.float32)
    bg = rng.uniform(0, 100, (3, SIZE[1], SIZE[0], 3)).astype(np.float32)
    samp = scene["samples"] if sampled else None
    got = fused_colour_scores(flat, f, lab, view, obs, bg, samp)
    images = render_colour(flat, f, SIZE, lab)
    masks = render_silhouette(flat, f, SIZE)
    ref = colour_scores_reference(images, masks, view, obs, bg, samp)
    np.testing.assert_array_equal(got["model_area"], ref["model_area"])
    np.testing.assert_array_equal(got["n_pixels"], ref["n_pixels"])
    # the reference squares float32 image values; the kernel uses the float64 interpolation
    np.testing.assert_allclose(got["fg_ssd"], ref["fg_ssd"], rtol=1e-4)
    np.testing.assert_allclose(got["ssd"], ref["ssd"], rtol=1e-5)
    # prepared target and culling give the same numbers; with observed masks the same pass gives the XOR
    tgt = colour_target(obs, bg, samp, obs_masks=scene["obs"])
    again = fused_colour_scores(scene["screen"], f, lab, target=tgt, cull_backfaces=True)
    np.testing.assert_allclose(again["ssd"].ravel(), got["ssd"], rtol=1e-12)
    sil = silhouette_scores_reference(masks, view, scene["obs"], None, samp)
    for key in ("overlap", "xor", "obs_area"):
        np.testing.assert_array_equal(again[key].ravel(), sil[key], err_msg=key)
    assert "xor" not in got


def test_colour_score_is_zero_for_the_observed_render(scene):
    f = scene["f"]
    lab = np.random.default_rng(8).uniform(0, 100, (len(scene["v"]), 3))
    screen = scene["screen"][:1]
    bg = np.full((3, SIZE[1], SIZE[0], 3), 50.0, np.float32)
    obs = render_colour(screen[0], f, SIZE, lab, background=50.0)
    r = fused_colour_scores(screen, f, lab, obs_images=obs, background=bg)
    assert np.all(r["ssd"] < 1e-6) and np.all(r["model_area"] > 100)


def test_fused_bad_input(scene):
    flat, view = flatten_views(scene["screen"])
    with pytest.raises(InputError, match="view_index"):
        fused_silhouette_scores(flat, scene["f"], view + 3, scene["obs"])
    with pytest.raises(InputError, match="view_index"):
        fused_silhouette_scores(flat, scene["f"], None, scene["obs"])
    with pytest.raises(InputError, match="dist_maps"):
        fused_silhouette_scores(flat, scene["f"], view, scene["obs"], np.zeros((3, 5, 5)))
    with pytest.raises(InputError, match="sample_masks"):
        fused_silhouette_scores(flat, scene["f"], view, scene["obs"], None, [np.array([10**6])] * 3)
    with pytest.raises(InputError, match="background"):
        fused_colour_scores(flat, scene["f"], np.zeros((len(scene["v"]), 3)), view,
                            np.zeros((3, 36, 48, 3)), np.zeros((3, 36, 48, 2)))
