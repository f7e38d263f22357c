"""Retargeting CMU clips onto the 25-DOF skeleton, and the virtual camera ring."""

import numpy as np
import pytest
from shared_folder import SHARED_DATA, needs_shared

from pipeline.body.kinematics import joint_positions
from pipeline.body.limits import load_joint_limits
from pipeline.body.skeleton import load_skeleton
from pipeline.camera.calibration import read_calibration, write_calibration
from pipeline.core.errors import InputError
from pipeline.demo import DEMO_CLIP
from pipeline.io.bvh import read_bvh
from pipeline.io.motion_fk import motion_positions
from pipeline.synth.cameras import RingRig
from pipeline.synth.retarget import BONES, map_joints, resample, retarget


@pytest.fixture(scope="module")
def walk():
    return resample(read_bvh(DEMO_CLIP), 30.0).frames(20, 32)


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_retarget_reproduces_limb_directions(walk):
    skel = load_skeleton()
    limits = load_joint_limits(skel)
    poses = retarget(walk, skel, limits)
    assert poses.shape == (walk.num_frames, 25)
    assert limits.contains(poses).all()
    ours = joint_positions(poses, skel)
    src = motion_positions(walk)
    idx = map_joints(walk.skeleton.names)
    # every limb bone points where the clip's bone points, within 12 degrees
    for a, b, _ in BONES[5:]:
        d_src = _unit(src[:, idx[b]] - src[:, idx[a]])
        d_our = _unit(ours[:, skel.index(b)] - ours[:, skel.index(a)])
        angle = np.degrees(np.arccos(np.clip((d_src * d_our).sum(-1), -1, 1)))
        assert angle.max() < 12.0, (a, b, angle.max())
    # feet on the floor: the lower ankle is near its rest height
    feet = [skel.index("LeftFoot"), skel.index("RightFoot")]
    low = ours[:, feet, 2].min(axis=1)
    assert np.all(np.abs(low - skel.rest_positions[feet, 2].min()) < 0.05)


def test_resample_keeps_duration(walk):
    clip = read_bvh(DEMO_CLIP)
    r = resample(clip, 30.0)
    assert r.fps == pytest.approx(30.0)
    assert abs((r.num_frames - 1) / 30.0 - (clip.num_frames - 1) / clip.fps) < 1 / 30.0
    np.testing.assert_allclose(r.values[0], clip.values[0])
    # 120 fps -> 30 fps (the file says 0.0083333 s, so not exactly frame 12)
    np.testing.assert_allclose(r.values[3], clip.values[12], atol=2e-3)


def test_unmappable_clip_is_a_clear_error():
    with pytest.raises(InputError, match="cannot map joint"):
        map_joints(["root", "spine", "tail"])


def test_ring_cameras_see_the_volume_and_round_trip(tmp_path):
    rig = RingRig(count=4, size=(320, 240))
    calib = rig.calibration(fps=30)
    volume = np.array([[x, y, z] for x in (-0.8, 0.8) for y in (-0.8, 0.8) for z in (0.0, 1.9)])
    for cam in calib:
        px, depth = cam.project_with_depth(volume)
        assert np.all(depth > 1.0)
        assert np.all((px >= 0) & (px <= [319, 239]))
    write_calibration(tmp_path / "calibration.toml", calib)
    assert read_calibration(tmp_path / "calibration.toml").allclose(calib, atol=1e-9)
    with pytest.raises(InputError, match="cameras"):
        RingRig(count=0)


@needs_shared("cmu/131_01_3dsmax_naming.bvh")
def test_3ds_max_naming_maps_the_upper_arm_by_the_skeleton():
    # 131_01 names the clavicle LeftCollar and the upper arm LeftShoulder (MotionBuilder's clavicle name)
    clip = read_bvh(SHARED_DATA / "cmu" / "131_01_3dsmax_naming.bvh")
    names = list(clip.skeleton.names)
    with pytest.raises(InputError, match="LeftArm, RightArm"):
        map_joints(names)  # by name alone the upper arms cannot be found
    idx = map_joints(names, [j.parent for j in clip.skeleton.joints])
    assert names[idx["LeftArm"]] == "LeftShoulder" and names[idx["RightArm"]] == "RightShoulder"
    assert names[idx["LeftUpLeg"]] == "LeftHip" and names[idx["Spine1"]] == "Chest2"
    # and the retargeted limbs point where the clip's do (frames with the arm raised, 30 fps 55-62)
    part = resample(clip, 30.0).frames(55, 62)
    skel = load_skeleton()
    ours = joint_positions(retarget(part, skel, load_joint_limits(skel)), skel)
    src = motion_positions(part)
    for a, b, _ in BONES[5:]:
        d_src = _unit(src[:, idx[b]] - src[:, idx[a]])
        d_our = _unit(ours[:, skel.index(b)] - ours[:, skel.index(a)])
        angle = np.degrees(np.arccos(np.clip((d_src * d_our).sum(-1), -1, 1)))
        assert angle.max() < 15.0, (a, b, angle.max())
