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
