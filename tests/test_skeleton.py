"""Skeleton definition (assets/skeleton.toml), its loader, and joint limits (assets/joint_limits.toml)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pipeline.body.limits import JointLimits, load_joint_limits
from pipeline.body.skeleton import (
    DEFAULT_SKELETON_PATH,
    EVALUATION_JOINTS,
    BodySkeleton,
    load_skeleton,
)
from pipeline.core.errors import InputError, MissingInputError

SKEL = load_skeleton()
FULL = load_skeleton(optional=("all",))


def test_default_skeleton_has_the_design_dof_table():
    assert SKEL.n_dofs == 25
    joint_of = [SKEL.joint_names[d.joint] for d in SKEL.dofs]
    expected = (
        ["Hips"] * 6
        + ["Neck"] * 3
        + ["LeftArm"] * 3
        + ["LeftForeArm"]
        + ["RightArm"] * 3
        + ["RightForeArm"]
        + ["LeftUpLeg"] * 3
        + ["LeftLeg"]
        + ["RightUpLeg"] * 3
        + ["RightLeg"]
    )
    assert joint_of == expected
    assert [d.kind for d in SKEL.dofs[:3]] == ["translation"] * 3
    assert all(d.kind == "rotation" for d in SKEL.dofs[3:])
    # 3-DOF joints declare their Euler order, hinges their axis
    assert SKEL.rotation_orders[SKEL.index("LeftArm")] == "YXZ"
    assert SKEL.rotation_orders[SKEL.index("LeftForeArm")] == "X"


def test_describe_lists_every_dof():
    text = FULL.describe()
    assert len(text.splitlines()) == FULL.n_dofs + 1
    assert "l_elbow_flexion" in text and "LeftForeArm" in text and "-X" in text


def test_evaluation_joints_and_names():
    for name in EVALUATION_JOINTS:
        assert name in SKEL.joint_names
    assert len(SKEL.evaluation_joints) == 16
    assert [SKEL.joint_names[i] for i in SKEL.evaluation_joints] == list(EVALUATION_JOINTS)
    for name in ("Spine", "LeftShoulder", "RightShoulder", "LeftToeBase", "RightToeBase"):
        assert name in SKEL.joint_names
    assert np.all(SKEL.parents[1:] < np.arange(1, SKEL.n_joints))


def test_rest_pose_is_a_standing_175m_person_facing_minus_y():
    pos = SKEL.rest_positions
    top = pos[SKEL.index("HeadEnd"), 2]
    assert 1.70 < top < 1.80
    assert pos[:, 2].min() >= 0.0 and pos[:, 2].min() < 0.05  # feet on the floor
    left, right = SKEL.index("LeftHand"), SKEL.index("RightHand")
    assert pos[left, 0] > 0.3 and pos[right, 0] < -0.3  # the person's left is +X
    toe, ankle = SKEL.index("LeftToeEnd"), SKEL.index("LeftFoot")
    assert pos[toe, 1] < pos[ankle, 1] - 0.1  # toes point to -Y: facing -Y
    # left/right mirror images
    for j, name in enumerate(SKEL.joint_names):
        if name.startswith("Left"):
            k = SKEL.index("Right" + name[4:])
            np.testing.assert_allclose(pos[k], pos[j] * [-1, 1, 1], atol=1e-12)
    # A-pose: the arm is 45 degrees below horizontal, so the rest pose has 45 degrees of abduction
    arm = pos[SKEL.index("LeftForeArm")] - pos[SKEL.index("LeftArm")]
    assert np.degrees(np.arctan2(-arm[2], arm[0])) == pytest.approx(45.0, abs=0.1)
    assert np.degrees(SKEL.rest_angles[SKEL.dof_index("l_shoulder_abduction")]) == pytest.approx(
        45.0, abs=0.1
    )
    assert np.degrees(SKEL.rest_angles[SKEL.dof_index("r_shoulder_abduction")]) == pytest.approx(
        45.0, abs=0.1
    )


def test_bone_frames_point_minus_z_along_the_bone():
    for j in range(SKEL.n_joints):
        c = SKEL.frame_children[j]
        if c < 0:
            np.testing.assert_allclose(SKEL.rest_rotations[j], np.eye(3))
            continue
        bone = SKEL.rest_positions[c] - SKEL.rest_positions[j]
        np.testing.assert_allclose(
            SKEL.rest_rotations[j] @ [0, 0, -1], bone / np.linalg.norm(bone), atol=1e-12
        )
        # local Y stays in the sagittal direction for limbs (hinge axes are then anatomical)
        assert abs((SKEL.rest_rotations[j] @ [0, 1, 0])[1]) > 0.99


def test_optional_groups_append_dofs():
    assert FULL.n_dofs == 25 + 3 + 4 + 4
    assert FULL.dof_names[:25] == SKEL.dof_names
    wrists = load_skeleton(optional=("wrists",))
    assert wrists.n_dofs == 29
    assert wrists.dof_names[25:] == (
        "l_wrist_flexion",
        "l_wrist_radial_deviation",
        "r_wrist_flexion",
        "r_wrist_radial_deviation",
    )
    with pytest.raises(InputError, match="unknown optional group"):
        load_skeleton(optional=("tail",))


def test_with_rest_positions_gives_new_proportions():
    tall = SKEL.scaled(1.1)
    assert tall.rest_positions[SKEL.index("HeadEnd"), 2] == pytest.approx(1.1 * 1.75, abs=1e-9)
    np.testing.assert_allclose(tall.bone_lengths, 1.1 * SKEL.bone_lengths, atol=1e-12)
    np.testing.assert_allclose(tall.rest_rotations, SKEL.rest_rotations, atol=1e-12)
    pos = SKEL.rest_positions.copy()
    pos[SKEL.index("LeftHand")] += [0.0, -0.05, 0.0]  # wrist forwards: a slightly bent elbow at rest
    bent = SKEL.with_rest_positions(pos)
    assert bent.dof_names == SKEL.dof_names
    forearm = SKEL.bone_lengths[SKEL.index("LeftHand")]
    assert bent.rest_angles[SKEL.dof_index("l_elbow_flexion")] == pytest.approx(
        np.arctan2(0.05, forearm), abs=1e-9
    )
    pos[SKEL.index("LeftForeArm")] += [0.0, -0.1, 0.0]  # elbow forwards of that: hyperextended
    assert SKEL.with_rest_positions(pos).rest_angles[SKEL.dof_index("l_elbow_flexion")] < 0
    with pytest.raises(InputError, match="positions"):
        SKEL.with_rest_positions(pos[:-1])
    assert not SKEL.rest_positions.flags.writeable


def test_with_bone_lengths():
    lengths = SKEL.bone_lengths.copy()
    lengths[SKEL.index("LeftForeArm")] = 0.35  # a longer left upper arm
    longer = SKEL.with_bone_lengths(lengths)
    np.testing.assert_allclose(longer.bone_lengths[1:], lengths[1:], atol=1e-12)
    np.testing.assert_allclose(longer.rest_rotations, SKEL.rest_rotations, atol=1e-12)
    moved = np.linalg.norm(longer.rest_positions - SKEL.rest_positions, axis=1) > 1e-9
    below = {SKEL.joint_names[j] for j in np.flatnonzero(moved)}
    assert below == {"LeftForeArm", "LeftHand", "LeftHandEnd"}
    np.testing.assert_allclose(
        SKEL.with_bone_lengths(SKEL.bone_lengths).rest_positions, SKEL.rest_positions, atol=1e-12
    )
    with pytest.raises(InputError, match="lengths"):
        SKEL.with_bone_lengths(-lengths)


def _write_variant(tmp_path: Path, old: str, new: str) -> Path:
    text = DEFAULT_SKELETON_PATH.read_text()
    assert old in text
    out = tmp_path / "skeleton.toml"
    out.write_text(text.replace(old, new, 1))
    return out


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ('parent = "LeftArm"', 'parent = "LeftElbow"', "is not an earlier joint"),
        ('axis = "-X"\nmeaning = "left elbow', 'axis = "+X"\nmeaning = "left elbow', "hinge_axis"),
        ('rotation_order = "YXZ"', 'rotation_order = "XYZ"', "rotation order"),
        ("index = 7", "index = 8", "index order"),
        ("head = [0.0, 0.0, 0.98]", "head = [0.0, 0.98]", "head must be 3 numbers"),
        ('"Spine1", "Neck", "Head",', '"Spine1", "Neck", "Skull",', "evaluation joints missing"),
        ('axis = "+Z"\nmeaning = "heading', 'axis = "Z"\nmeaning = "heading', "axis must be"),
    ],
)
def test_bad_skeleton_files_name_file_and_field(tmp_path, old, new, message):
    path = _write_variant(tmp_path, old, new)
    with pytest.raises(InputError, match=message) as info:
        load_skeleton(path)
    assert str(path) in str(info.value)


def test_missing_skeleton_file(tmp_path):
    with pytest.raises(MissingInputError):
        load_skeleton(tmp_path / "nope.toml")


def test_skeleton_validates_directly():
    with pytest.raises(InputError, match="parents"):
        BodySkeleton(
            name="x",
            joint_names=("a", "b"),
            parents=np.array([-1, 1]),
            rest_positions=np.zeros((2, 3)),
            frame_children=np.array([-1, -1]),
            dofs=SKEL.dofs[:3],
            evaluation_joint_names=(),
        )


# ---- joint limits --------------------------------------------------------------------------------

LIMITS = load_joint_limits(SKEL)
FULL_LIMITS = load_joint_limits(FULL)


def test_limits_cover_every_dof_and_contain_the_rest_pose():
    assert LIMITS.n_dofs == 25 and FULL_LIMITS.n_dofs == FULL.n_dofs
    assert LIMITS.dof_names == SKEL.dof_names
    assert LIMITS.contains(SKEL.zero_pose())
    assert FULL_LIMITS.contains(FULL.zero_pose())
    assert all(s for s in FULL_LIMITS.sources)
    assert "NASA-STD-3000" in LIMITS.sources[SKEL.dof_index("l_elbow_flexion")]


def test_limits_are_anatomical_minus_rest_angle():
    i = SKEL.dof_index("l_shoulder_abduction")
    # anatomical [-30, 180] degrees, rest pose already at 45 degrees of abduction
    assert np.degrees(LIMITS.lower[i]) == pytest.approx(-75.0, abs=0.1)
    assert np.degrees(LIMITS.upper[i]) == pytest.approx(135.0, abs=0.1)
    k = SKEL.dof_index("l_knee_flexion")
    assert LIMITS.lower[k] <= 0.0 and np.degrees(LIMITS.upper[k]) > 100
    assert LIMITS.upper[0] - LIMITS.lower[0] >= 20.0  # root translation: wide


poses_strategy = arrays(np.float64, (7, 25), elements=st.floats(-50, 50, allow_nan=False))


@settings(max_examples=40, deadline=None)
@given(poses_strategy)
def test_clip_reflect_contains_properties(x):
    clipped = LIMITS.clip(x)
    reflected = LIMITS.reflect(x)
    assert np.all(LIMITS.contains(clipped))
    assert np.all(LIMITS.contains(reflected, atol=1e-12))
    np.testing.assert_array_equal(LIMITS.clip(clipped), clipped)
    inside = LIMITS.contains(x)
    np.testing.assert_array_equal(reflected[inside], x[inside])
    np.testing.assert_array_equal(LIMITS.violation(clipped), 0.0)


def test_reflect_mirrors_at_the_bound():
    lim = JointLimits(np.array([0.0, -1.0]), np.array([1.0, 1.0]))
    out = lim.reflect(np.array([[1.25, -1.5], [-0.25, 3.5], [2.5, 5.0]]))
    np.testing.assert_allclose(out, [[0.75, -0.5], [0.25, -0.5], [0.5, 1.0]])


def test_limits_errors(tmp_path):
    with pytest.raises(InputError, match="lower >= upper"):
        JointLimits(np.array([1.0]), np.array([0.0]))
    text = (Path(DEFAULT_SKELETON_PATH).parent / "joint_limits.toml").read_text()
    bad = tmp_path / "limits.toml"
    bad.write_text(text.replace('dof = "l_knee_flexion"', 'dof = "l_knee_bend"'))
    with pytest.raises(InputError, match="no limits for DOF 'l_knee_flexion'"):
        load_joint_limits(SKEL, bad)
    bad.write_text(text.replace("upper = 142.0", "upper = -142.0", 1))
    with pytest.raises(InputError, match="lower < upper") as info:
        load_joint_limits(SKEL, bad)
    assert "l_elbow_flexion" in str(info.value)
    with pytest.raises(MissingInputError):
        load_joint_limits(SKEL, tmp_path / "none.toml")


def test_sample_is_inside_and_reproducible():
    a = LIMITS.sample(100, rng=3)
    np.testing.assert_array_equal(a, LIMITS.sample(100, rng=3))
    assert np.all(LIMITS.contains(a))
