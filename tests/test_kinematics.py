"""Forward kinematics (eq. 4.2): rest pose, agreement with the per-pose reference, geometry."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pipeline.body.kinematics import (
    dof_rotations,
    forward_kinematics,
    forward_kinematics_reference,
    joint_positions,
    pose_mean,
    skinning_transforms,
)
from pipeline.body.limits import load_joint_limits
from pipeline.body.skeleton import load_skeleton
from pipeline.core.errors import InputError
from pipeline.core.rotations import axis_rotation

SKEL = load_skeleton()
FULL = load_skeleton(optional=("all",))


def _pose(**angles_deg: float) -> np.ndarray:
    p = SKEL.zero_pose()
    for name, deg in angles_deg.items():
        p[SKEL.dof_index(name)] = np.radians(deg)
    return p


def _at(pose: np.ndarray, joint: str) -> np.ndarray:
    return joint_positions(pose, SKEL)[0, SKEL.index(joint)]


def test_zero_pose_is_the_rest_pose():
    w = forward_kinematics(SKEL.zero_pose(3), SKEL)
    assert w.shape == (3, SKEL.n_joints, 4, 4)
    np.testing.assert_allclose(
        w[..., :3, 3], np.broadcast_to(SKEL.rest_positions, (3, SKEL.n_joints, 3)), atol=1e-15
    )
    np.testing.assert_allclose(w[0, :, :3, :3], SKEL.rest_rotations, atol=1e-15)
    np.testing.assert_allclose(skinning_transforms(w, SKEL), np.broadcast_to(np.eye(4), w.shape), atol=1e-14)


@pytest.mark.parametrize("skel", [SKEL, FULL], ids=["base", "all-optional"])
def test_vectorised_matches_reference(skel):
    rng = np.random.default_rng(0)
    poses = load_joint_limits(skel).sample(40, rng)
    poses[:5] = rng.normal(0, 3.0, (5, skel.n_dofs))  # far outside the limits too
    fast = forward_kinematics(poses, skel)
    ref = forward_kinematics_reference(poses, skel)
    np.testing.assert_allclose(fast, ref, atol=1e-12)
    np.testing.assert_allclose(forward_kinematics(poses, skel, method="numpy"), ref, atol=1e-12)
    np.testing.assert_allclose(forward_kinematics(poses, skel, method="numba"), ref, atol=1e-12)
    r = fast[..., :3, :3]
    np.testing.assert_allclose(r @ np.swapaxes(r, -1, -2), np.broadcast_to(np.eye(3), r.shape), atol=1e-12)
    # dof_rotations is the DOF part of each local transform
    rd = dof_rotations(poses, skel)
    j = skel.index("LeftForeArm")
    p = skel.parents[j]
    local = np.swapaxes(fast[:, p, :3, :3], -1, -2) @ fast[:, j, :3, :3]
    np.testing.assert_allclose(local, skel.rest_local_rotations[j] @ rd[:, j], atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(arrays(np.float64, (4, 25), elements=st.floats(-7, 7, allow_nan=False)))
def test_bone_lengths_are_preserved(poses):
    pos = joint_positions(poses, SKEL)
    parents = SKEL.parents[1:]
    lengths = np.linalg.norm(pos[:, 1:] - pos[:, parents], axis=-1)
    np.testing.assert_allclose(lengths, np.broadcast_to(SKEL.bone_lengths[1:], lengths.shape), atol=1e-12)


def test_elbow_flexion_90_puts_the_hand_in_front_of_the_elbow():
    forearm = SKEL.bone_lengths[SKEL.index("LeftHand")]
    for side in ("l", "r"):
        arm = "Left" if side == "l" else "Right"
        p = _pose(**{f"{side}_elbow_flexion": 90})
        # the upper arm lies in the frontal (XZ) plane, so a right-angle flexion points the forearm
        # straight forwards (-Y); nothing else moves
        np.testing.assert_allclose(
            _at(p, f"{arm}Hand") - _at(p, f"{arm}ForeArm"), [0, -forearm, 0], atol=1e-12
        )
        np.testing.assert_allclose(_at(p, f"{arm}ForeArm"), SKEL.rest_positions[SKEL.index(f"{arm}ForeArm")])


def test_anatomical_signs():
    rest = SKEL.rest_positions
    at = {n: rest[SKEL.index(n)] for n in SKEL.joint_names}
    # shoulder abduction raises the hand sideways on both sides; +45 from the A-pose = horizontal arm
    hl = _at(_pose(l_shoulder_abduction=45), "LeftHand")
    hr = _at(_pose(r_shoulder_abduction=45), "RightHand")
    np.testing.assert_allclose(hl[2], at["LeftArm"][2], atol=1e-12)
    np.testing.assert_allclose(hr[2], at["RightArm"][2], atol=1e-12)
    assert hl[0] > at["LeftHand"][0] and hr[0] < at["RightHand"][0]
    # shoulder and hip flexion move the limb forwards (-Y), knee flexion the foot backwards (+Y)
    for side, name in (("l", "Left"), ("r", "Right")):
        assert _at(_pose(**{f"{side}_shoulder_flexion": 30}), f"{name}Hand")[1] < at[f"{name}Hand"][1] - 0.1
        assert _at(_pose(**{f"{side}_hip_flexion": 30}), f"{name}Leg")[1] < at[f"{name}Leg"][1] - 0.1
        assert _at(_pose(**{f"{side}_knee_flexion": 30}), f"{name}Foot")[1] > at[f"{name}Foot"][1] + 0.1
        # abduction of the hip moves the knee outwards
        out = _at(_pose(**{f"{side}_hip_abduction": 20}), f"{name}Leg")[0] - at[f"{name}Leg"][0]
        assert out * (1 if side == "l" else -1) > 0.1
        # internal rotation with the elbow bent swings the hand towards the midline
        bent = {f"{side}_elbow_flexion": 90}
        h0 = _at(_pose(**bent), f"{name}Hand")
        h1 = _at(_pose(**bent, **{f"{side}_shoulder_rotation": 30}), f"{name}Hand")
        assert abs(h1[0]) < abs(h0[0]) - 0.05
    # neck flexion: head forwards; lateral bend and rotation: to the left (+X)
    assert _at(_pose(neck_flexion=30), "HeadEnd")[1] < at["HeadEnd"][1] - 0.05
    assert _at(_pose(neck_lateral_bend=30), "HeadEnd")[0] > 0.05
    nose = np.array([0.0, -0.1, 0.0])  # a point in front of the head, in the head's frame
    w = forward_kinematics(_pose(neck_rotation=90), SKEL)[0, SKEL.index("Head")]
    np.testing.assert_allclose((w[:3, :3] @ nose)[:2], [0.1, 0.0], atol=1e-12)
    # root pitch leans forwards, roll to the left
    assert _at(_pose(root_pitch=20), "HeadEnd")[1] < -0.2
    assert _at(_pose(root_roll=20), "HeadEnd")[0] > 0.2


def test_root_yaw_and_translation_are_rigid_motions():
    p = _pose(root_yaw=90)
    p[0:3] = [1.0, 2.0, 0.5]
    pos = joint_positions(p, SKEL)[0]
    hips = SKEL.rest_positions[0]
    expected = (axis_rotation("Z", np.pi / 2) @ (SKEL.rest_positions - hips).T).T + hips + [1.0, 2.0, 0.5]
    np.testing.assert_allclose(pos, expected, atol=1e-12)
    # the person now faces +X: the left hand is at +Y
    assert pos[SKEL.index("LeftHand"), 1] > 2.3


def test_scaled_skeleton_scales_positions():
    tall = SKEL.scaled(1.2)
    rng = np.random.default_rng(1)
    poses = load_joint_limits(SKEL).sample(5, rng)
    poses[:, 0:3] = 0.0
    a = joint_positions(poses, SKEL) - SKEL.rest_positions[0] * [1, 1, 0]
    b = joint_positions(poses, tall) - tall.rest_positions[0] * [1, 1, 0]
    np.testing.assert_allclose(b, 1.2 * a, atol=1e-12)


def test_bone_lengths_per_pose():
    rng = np.random.default_rng(3)
    poses = load_joint_limits(SKEL).sample(6, rng)
    lengths = SKEL.bone_lengths * rng.uniform(0.8, 1.2, (6, SKEL.n_joints))
    fast = forward_kinematics(poses, SKEL, bone_lengths=lengths)
    np.testing.assert_allclose(fast, forward_kinematics_reference(poses, SKEL, lengths), atol=1e-12)
    np.testing.assert_allclose(forward_kinematics(poses, SKEL, lengths, method="numpy"), fast, atol=1e-12)
    one = forward_kinematics(poses, SKEL, lengths[0])
    np.testing.assert_allclose(one, forward_kinematics(poses, SKEL, lengths[0], method="numpy"), atol=1e-12)
    for i in range(6):
        one = forward_kinematics(poses[i], SKEL.with_bone_lengths(lengths[i]))[0]
        np.testing.assert_allclose(fast[i], one, atol=1e-12)
    pos = fast[..., :3, 3]
    got = np.linalg.norm(pos[:, 1:] - pos[:, SKEL.parents[1:]], axis=-1)
    zero = SKEL.bone_lengths[1:] < 1e-12
    np.testing.assert_allclose(got[:, ~zero], lengths[:, 1:][:, ~zero], atol=1e-12)
    with pytest.raises(InputError, match="bone_lengths"):
        forward_kinematics(poses, SKEL, bone_lengths=lengths[:, :-1])


def test_bad_poses():
    with pytest.raises(InputError, match="poses"):
        forward_kinematics(np.zeros((2, 24)), SKEL)
    bad = SKEL.zero_pose(2)
    bad[1, 4] = np.nan
    with pytest.raises(InputError, match="non-finite"):
        joint_positions(bad, SKEL)


def test_10000_poses_fast():
    rng = np.random.default_rng(2)
    poses = rng.normal(0, 0.5, (10_000, 25))
    t0 = time.perf_counter()
    forward_kinematics_reference(poses[:100], SKEL)
    per_pose_ref = (time.perf_counter() - t0) / 100
    t0 = time.perf_counter()
    out = forward_kinematics(poses, SKEL)
    per_pose_fast = (time.perf_counter() - t0) / 10_000
    assert out.shape == (10_000, SKEL.n_joints, 4, 4)
    # batched FK is at least 20x faster per pose than the readable loop (typically 100-400x)
    assert per_pose_fast * 20 < per_pose_ref, (per_pose_fast, per_pose_ref)
    with pytest.raises(InputError, match="method"):
        forward_kinematics(poses[:2], SKEL, method="cuda")


def test_pose_mean_is_rotation_aware():
    rng = np.random.default_rng(4)
    base = load_joint_limits(SKEL).sample(1, rng)[0]
    base[3] = np.pi - 0.01  # heading next to the +-pi wrap
    np.testing.assert_allclose(pose_mean(np.tile(base, (5, 1)), SKEL), base, atol=1e-12)
    # yaw 179 and -179 degrees: the mean heading is 180, where a linear mean would say 0
    two = np.tile(SKEL.zero_pose(), (2, 1))
    two[:, 3] = np.radians([179.0, -179.0])
    assert abs(abs(pose_mean(two, SKEL)[3]) - np.pi) < 1e-9
    # poses spread symmetrically about a pose (tangent steps +-d at every joint) average back to it
    from pipeline.core.rotations import perturb_euler

    d = rng.normal(0, 0.1, (20, 3))
    cloud = np.tile(base, (40, 1))
    for joint in ("Hips", "Neck", "LeftArm", "RightUpLeg"):
        idx = list(SKEL.joint_dofs[SKEL.index(joint)])
        order = "".join("XYZ"[SKEL.dofs[i].axis] for i in idx)
        signs = np.array([SKEL.dofs[i].sign for i in idx])
        steps = np.concatenate([d, -d])
        cloud[:, idx] = perturb_euler(np.tile(base[idx] * signs, (40, 1)), 1.0, order, delta=steps) * signs
    mean = pose_mean(cloud, SKEL)
    rot_dofs = [
        i
        for i, dof in enumerate(SKEL.dofs)
        if dof.kind == "rotation" and len(SKEL.joint_dofs[dof.joint]) == 3
    ]
    np.testing.assert_allclose(mean[rot_dofs], base[rot_dofs], atol=1e-9)
    # weights: all weight on one pose returns it
    w = np.zeros(40)
    w[7] = 1.0
    np.testing.assert_allclose(pose_mean(cloud, SKEL, w), cloud[7], atol=1e-9)
    with pytest.raises(InputError, match="weights"):
        pose_mean(cloud, SKEL, -w)
    # 2-DOF joints (optional wrists, ankles) too
    full = load_joint_limits(FULL).sample(3, rng)
    np.testing.assert_allclose(pose_mean(np.tile(full[0], (4, 1)), FULL), full[0], atol=1e-12)
