"""MakeHuman's skeleton for a height (pipeline/body/proportions.py), which the needle body stands on."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from pipeline.body import subject as subj
from pipeline.body.proportions import height_proportions, load_height_proportions
from pipeline.body.skeleton import load_skeleton
from pipeline.core.errors import InputError
from pipeline.track.init import CapsuleShape

# the joints whose placement MPJPE charged the needle body for (hips, spine, neck, legs)
PLACED = ("Spine", "Spine1", "Neck", "Head", "LeftUpLeg", "RightUpLeg", "LeftLeg", "RightLeg", "LeftFoot",
          "RightFoot")  # fmt: skip
# mean distance (relative to the Hips joint) allowed from a MakeHuman body of the same height: the
# spread of the other features at one height is ~10 mm (the population's residual); the template
# scaled to the height is 70-80 mm off on these joints
MEAN_MM = 25.0


def _placement_error_mm(skeleton, truth) -> np.ndarray:
    def rel(sk):
        return sk.rest_positions - sk.rest_positions[sk.index("Hips")]

    a, b = rel(skeleton), rel(truth)
    return np.array([1000 * np.linalg.norm(a[skeleton.index(n)] - b[truth.index(n)]) for n in PLACED])


@pytest.mark.parametrize("features", [
    {"height": 1.55, "weight": 50.0, "gender": 0.0},
    {"height": 1.95, "weight": 110.0, "gender": 1.0, "muscle": 1.0},
])  # fmt: skip
def test_needle_skeleton_has_makehuman_proportions(small_shape_space, features):
    # a short light woman and a tall heavy man (features far from the population mean) of the
    # shape space; the needle body's capsule stages are given only the height
    truth_subject = subj.make_subject(small_shape_space, features)
    height = truth_subject.measured["height"]
    truth = truth_subject.skeleton(load_skeleton())
    made = CapsuleShape(height_proportions(small_shape_space)).make(np.array([height]))
    err = _placement_error_mm(made.skeleton, truth)
    assert made.kind == "capsule"
    assert err.mean() < MEAN_MM, dict(zip(PLACED, err.round(), strict=True))
    # the template scaled uniformly to the height (the capsule test body, and the needle body before)
    # misplaces them: this is what the test tells apart
    old = _placement_error_mm(CapsuleShape().make(np.array([height])).skeleton, truth)
    assert old.mean() > 2 * MEAN_MM, dict(zip(PLACED, old.round(), strict=True))
    # the standing height stays the fitted feature: the mesh's top within 2 cm of it
    assert abs(CapsuleShape().standing_height(made, np.array([height])) - height) < 0.02


def test_height_regression_follows_the_population(small_shape_space):
    hp = height_proportions(small_shape_space)
    low, high = hp.height_range
    assert low < 1.6 and high > 1.9
    head = hp.joint_names.index("HeadEnd")
    # taller bodies: the head end rises with the height, about one for one
    assert 0.9 < hp.slope[head, 2] < 1.1
    pos = hp.positions(1.8)
    assert pos.shape == (len(hp.joint_names), 3) and np.all(np.isfinite(pos))
    assert np.all(hp.residual < 0.06)
    with pytest.raises(InputError):
        hp.positions(float("nan"))


def test_without_a_shape_space_the_template_stays(tmp_path, caplog):
    with caplog.at_level(logging.INFO, logger="pipeline.body.proportions"):
        assert load_height_proportions(tmp_path / "absent.npz") is None
    assert "template skeleton" in caplog.text


def _middle_offset_mm(vertices: np.ndarray, skeleton, joint: str) -> float:
    """Forward offset (world y) of the body's front-back middle from ``joint``, on the middle strip."""
    p = skeleton.rest_positions[skeleton.index(joint)]
    band = vertices[(np.abs(vertices[:, 2] - p[2]) < 0.025) & (np.abs(vertices[:, 0]) < 0.08), 1]
    return 1000 * (0.5 * (band.min() + band.max()) - p[1])


def test_the_capsule_torso_stands_where_makehuman_s_torso_does(small_shape_space):
    # MakeHuman's spine joints sit in the back: a torso capsule centred on them stands behind the body
    truth = subj.make_subject(small_shape_space, {"height": 1.75})
    truth_sk = truth.skeleton(load_skeleton())
    hp = height_proportions(small_shape_space)
    made = CapsuleShape(hp).make(np.array([truth.measured["height"]]))
    centred = CapsuleShape().make(np.array([truth.measured["height"]]))  # the default parts
    for joint in ("Spine", "Spine1"):
        want = _middle_offset_mm(truth.vertices, truth_sk, joint)
        assert want < -30.0, want  # the middle is in front of the joint (-Y is forwards)
        assert abs(_middle_offset_mm(made.mesh.vertices, made.skeleton, joint) - want) < 20.0
        assert abs(_middle_offset_mm(centred.mesh.vertices, centred.skeleton, joint) - want) > 30.0


def test_the_surface_is_the_population_s_regressed_on_height(small_shape_space):
    # the fast path (the PCA weights regressed, then mapped) against the population's bodies
    # formed one by one and regressed vertex by vertex (a subset of the vertices)
    space = small_shape_space
    hp = height_proportions(space)
    pop = space.population
    weights, heights = np.asarray(pop["weights"]), np.asarray(pop["features"])[:, 0]
    nb = space.n_body_vertices
    pick = np.random.default_rng(3).choice(nb, 200, replace=False)
    floors = np.array([np.min(space.mean[:nb, 2] + w @ space.components[:, :nb, 2]) for w in weights])
    bodies = np.stack([space.mean[pick] + np.tensordot(w, space.components[:, pick], axes=1)
                       for w in weights])  # fmt: skip
    bodies[..., 2] -= floors[:, None]
    design = np.stack([np.ones_like(heights), heights], axis=1)
    coef, *_ = np.linalg.lstsq(design, bodies.reshape(len(heights), -1), rcond=None)
    for h in (1.6, 1.8, 1.95):
        verts, tris = hp.surface(h)
        np.testing.assert_allclose(verts[pick], (coef[0] + h * coef[1]).reshape(-1, 3), atol=1e-9)
        assert tris.shape[1] == 3 and tris.max() < len(verts)
        assert abs(verts[:, 2].max() - h) < 0.02  # it stands as tall as the height
    with pytest.raises(InputError):
        hp.surface(-1.0)


def test_needle_prior_puts_the_torso_in_front_of_the_spine(small_shape_space):
    # the population's body read along the needles: every torso needle is read from the surface,
    # and the front needles (-Y) are longer than the back ones at Spine1, as MakeHuman's torso is
    from pipeline.body.needle import needle_layout

    hp = height_proportions(small_shape_space)
    sk = hp.skeleton(1.75, load_skeleton())
    layout = needle_layout(sk)
    verts, tris = hp.surface(1.75)
    k = layout.segment_index("torso")
    seg = layout.segments[k]
    hit = layout.surface_lengths(verts, tris)[layout.segment_slices[k]].reshape(seg.n_disks, seg.n_slices)
    assert np.all(np.isfinite(hit))
    q = seg.n_slices // 4  # slice q points along +depth (+Y, the back), 3q along -Y (the front)
    chest = np.argmin(np.abs(layout.disk_centres[k][:, 2] - sk.rest_positions[sk.index("Spine1"), 2]))
    assert hit[chest, 3 * q] > hit[chest, q] + 0.04, hit[chest]
