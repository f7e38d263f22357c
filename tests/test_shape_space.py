"""Shape space: MakeHuman macro interpolation, measurements, Blender shape keys, PCA and regression."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.body import assets, macros, measure, rig_placement
from pipeline.body import shape_space as ss
from pipeline.core.errors import InputError

DEFAULT_BODY = [0.5, 0.5, 0.5, 0.5, 0.5, 0.0, 0.0, 0.0]  # MakeHuman's default human, neutral measures


@pytest.fixture(scope="module")
def macro(mocap_assets):
    return macros.read_macro(mocap_assets / "targets/macrodetails/macro.json")


@pytest.fixture(scope="module")
def base(mocap_assets):
    return assets.read_base_obj(mocap_assets / "3dobjs/base.obj")


def _body(root, base, macro, props):
    names, w = macros.population_target_weights(macro, np.array([props]))
    v = base.vertices.copy()
    for name, wt in zip(names, w[0], strict=True):
        idx, d = assets.read_target(root / "targets" / name)
        v[idx] += wt * d
    return assets.mh_to_world(v)


def test_macro_breaks_and_weights(macro):
    age = macro["age"]
    assert age.breaks == (0.0, 0.1875, 0.5, 1.0)
    w = age.weights(np.array([0.0, 0.1875, 0.25, 0.5, 0.75, 1.0]))
    np.testing.assert_allclose(w["baby"], [1, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(w["child"], [0, 1, 0.8, 0, 0, 0])
    np.testing.assert_allclose(w["young"], [0, 0, 0.2, 1, 0.5, 0])
    np.testing.assert_allclose(w["old"], [0, 0, 0, 0, 0.5, 1])
    h = macro["height"].weights(np.array([0.0, 0.25, 0.5, 0.9]))
    assert set(h) == {"minheight", "maxheight"}  # the neutral "" has no target
    np.testing.assert_allclose(h["minheight"], [1, 0.5, 0, 0])
    np.testing.assert_allclose(h["maxheight"], [0, 0, 0, 0.8])


def test_default_human_target_weights(macro):
    names, w = macros.population_target_weights(macro, np.array([DEFAULT_BODY]))
    got = dict(zip(names, w[0], strict=True))
    assert got["macrodetails/caucasian-female-young.target.gz"] == pytest.approx(1 / 6)
    assert got["macrodetails/universal-male-young-averagemuscle-averageweight.target.gz"] == pytest.approx(
        0.5
    )
    assert not any("height/" in n or "torso/" in n for n in names)  # neutral height and measures
    assert sum(v for n, v in got.items() if "universal" in n) == pytest.approx(1.0)


def test_grid_sizes_and_subset():
    assert macros.population_grid(3).shape == (6561, 8)
    g2 = macros.population_grid(2)
    assert g2.shape == (256, 8) and set(np.unique(g2[:, 0])) == {0.0, 1.0}
    sub = macros.population_grid(3, subset=100, rng=1)
    assert sub.shape == (100, 8) and len(np.unique(sub, axis=0)) == 100
    np.testing.assert_array_equal(sub, macros.population_grid(3, subset=100, rng=1))
    with pytest.raises(InputError, match="subset"):
        macros.population_grid(2, subset=1000)


def test_joint_placement_reproduces_mpfb_default_rig(mocap_assets, base, macro):
    """CUBE / MEAN placement on MakeHuman's default human lands on the rig's own default positions."""
    rig = assets.read_json(mocap_assets / "rigs/standard/rig.cmu_mb.json")
    names, parents, _, sets = rig_placement.rig_vertex_sets(rig, base.group_vertices)
    assert names[0] == "Hips" and all(p < i for i, p in enumerate(parents))
    w = _body(mocap_assets, base, macro, DEFAULT_BODY)
    err = [
        np.linalg.norm(w[sets[2 * i + k]].mean(0) - rig[n][("head", "tail")[k]]["default_position"])
        for i, n in enumerate(names)
        for k in (0, 1)
    ]
    assert max(err) < 2e-3, f"joint placement off by {max(err) * 1000:.1f} mm"


def test_volume_against_reference_and_analytic():
    # unit cube as quads, outward orientation
    v = np.array(
        [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float
    )
    quads = np.array([[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]])
    tris = measure.quads_to_triangles(quads)
    scaled = np.stack([v * 2.0 + 5.0, v * 0.5 - 3.0])
    np.testing.assert_allclose(measure.mesh_volume(scaled, tris), [8.0, 0.125])
    rng = np.random.default_rng(0)
    jitter = v + rng.normal(0, 0.05, v.shape)
    assert measure.mesh_volume(jitter, tris) == pytest.approx(measure.mesh_volume_reference(jitter, tris))


def test_hull_perimeter_circle_and_reference():
    t = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    pts = np.c_[0.15 * np.cos(t), 0.15 * np.sin(t)]
    rng = np.random.default_rng(2)
    pts = np.concatenate([pts, rng.uniform(-0.1, 0.1, (300, 2))])  # interior points change nothing
    assert measure.hull_perimeter(pts) == pytest.approx(2 * np.pi * 0.15, rel=1e-5)
    cloud = rng.normal(size=(200, 2))
    assert measure.hull_perimeter(cloud) == pytest.approx(measure.hull_perimeter_reference(cloud))


def test_default_human_measures_are_human(mocap_assets, base, macro):
    w = _body(mocap_assets, base, macro, DEFAULT_BODY)
    body_faces = base.group_faces("body")
    nb = int(body_faces.max()) + 1
    w = measure.on_floor(w, nb)
    assert w[:nb, 2].min() == 0.0
    tri = measure.quads_to_triangles(body_faces)
    assert 1.6 < np.ptp(w[:nb, 2]) < 1.72  # MakeHuman's default is about 1.66 m
    assert 45 < measure.mesh_volume(w[:nb], tri) * measure.BODY_DENSITY < 75


@pytest.mark.blender
def test_blender_shape_key_mix_matches_numpy(mocap_assets):
    """Blender's own evaluation of the shape keys equals the numpy combination the builder uses."""
    from blender_addon.builders import shape_set

    props = np.array([[0.2, 0.6, 0.9, 0.3, 0.4, 0.5, -0.7, 0.2]])
    obj, base, names, weights = shape_set.load_population_keys(mocap_assets, props)
    try:
        basis, keys, deltas = shape_set.key_arrays(obj)
        assert keys == [shape_set.key_name(n) for n in names]
        np.testing.assert_allclose(basis, assets.mh_to_world(base.vertices), atol=1e-6)
        ours = basis + np.tensordot(weights[0], deltas, axes=1)
        blender = shape_set.mix_in_blender(obj, dict(zip(keys, weights[0], strict=True)))
        assert np.abs(blender - ours).max() < 1e-5
        assert np.abs(blender - basis).max() > 0.01  # the mix really moved the body
    finally:
        import bpy

        bpy.data.objects.remove(obj)


def test_small_space_pca_and_regression(small_shape_space):
    s = small_shape_space
    k = s.n_components
    c = s.components.reshape(k, -1)
    np.testing.assert_allclose(c @ c.T, np.eye(k), atol=1e-5)
    assert np.all(np.diff(s.variances) <= 1e-12)
    info = s.info
    assert info["bodies"] == 256 and 0.99 < info["variance_explained"] <= 1.0 + 1e-9
    assert info["heldout_mean_vertex_error_mm"] < 2.0
    f = s.population["features"]
    assert np.all((f[:, 0] > 1.3) & (f[:, 0] < 2.1)), "standing heights of adults, metres"
    # the regression is a least-squares fit: predicted weights reproduce the population's on average
    pred = np.c_[f, np.ones(len(f))] @ s.regression.T
    resid = np.linalg.norm(pred - s.population["weights"], axis=1).mean()
    assert resid < np.linalg.norm(s.population["weights"], axis=1).mean()
    # delta-feature editing: + 10 cm of height raises the measured height by about 10 cm
    p0 = s.weights_from_features(s.feature_vector({}))
    p1 = s.edit(p0, np.array([0.10, 0, 0, 0, 0]))
    h = [s.measure(measure.on_floor(s.vertices(p), s.n_body_vertices)[None])["height"][0] for p in (p0, p1)]
    assert h[1] - h[0] == pytest.approx(0.10, abs=0.01)


def test_save_load_round_trip(small_shape_space, tmp_path):
    path = ss.save(small_shape_space, tmp_path / "s.npz")
    back = ss.load(path)
    np.testing.assert_allclose(back.mean, small_shape_space.mean, atol=1e-6)
    np.testing.assert_allclose(back.regression, small_shape_space.regression)
    assert back.joints.bone_names == small_shape_space.joints.bone_names
    assert len(back.proxy["triangles"]) == len(small_shape_space.proxy["triangles"])


def test_missing_and_corrupt_shape_space(tmp_path):
    with pytest.raises(FileNotFoundError, match="mocap shape-space build"):
        ss.load(tmp_path / "none.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"garbage")
    with pytest.raises(InputError, match="rebuild"):
        ss.load(bad)


@pytest.mark.slow
def test_full_shape_space_figures(mocap_assets):
    """The default 3-level grid (6561 bodies): built once into the cache (about 6 minutes on 2 cores)."""
    from pipeline.body import subject as subj
    from pipeline.core.blender_job import run_job

    path = ss.default_path(mocap_assets.parent)
    try:
        space = ss.load(path)
    except (FileNotFoundError, ValueError):
        run_job(ss.build_job(path, 3, None, 0, 25, "--quiet"))
        space = ss.load(path)
    info = space.info
    if info.get("bodies") != 6561:
        pytest.skip(f"the cached shape space has {info.get('bodies')} bodies, not the default grid")
    assert space.n_components == 25 and info["variance_explained"] > 0.9999
    assert info["heldout_mean_vertex_error_mm"] < 1.0
    for height in (1.60, 1.75, 1.90):
        s = subj.make_subject(space, {"height": height})
        assert abs(s.measured["height"] - height) < 0.015
