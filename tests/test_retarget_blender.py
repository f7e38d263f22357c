"""Apply Motion to Rig in real Blender (bpy 5.0.1, headless): the shipped CMU walk imported with the
add-on, applied to a Rigify human metarig (made by Rigify's own operator), a Mixamo-named T-pose
rig and an MPFB2-named A-pose rig; every driven bone must point along its source segment, as
Blender evaluates the keyed action, within a few degrees (here: 0.5) on every frame."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = [pytest.mark.blender, pytest.mark.usefixtures("addon")]
bpy = pytest.importorskip("bpy")

from addon_fixture import addon  # noqa: E402, F401
from rig_helpers import humanoid  # noqa: E402

from blender_addon.retarget import work  # noqa: E402
from pipeline.core.resources import asset_path  # noqa: E402

FRAMES = 40  # of the demo walk's 120 fps frames
TOL_DEG = 0.5
MIXAMO = {"SpineMid": "Spine1", "Spine1": "Spine2", "LeftFinger": "LeftHandIndex1",
          "RightFinger": "RightHandIndex1"}  # fmt: skip
MPFB = {"Hips": "root", "Spine": "spine04", "SpineMid": "spine03", "Spine1": "spine02", "Neck": "neck01",
        "Head": "head", "LeftShoulder": "clavicle.L", "LeftArm": "upperarm01.L",
        "LeftForeArm": "lowerarm01.L", "LeftHand": "wrist.L", "LeftFinger": "finger1-1.L",
        "LeftUpLeg": "upperleg01.L", "LeftLeg": "lowerleg01.L", "LeftFoot": "foot.L",
        "LeftToeBase": "toe1-1.L"}  # fmt: skip


def _mpfb(n: str) -> str:
    return MPFB[n] if n in MPFB else MPFB[n.replace("Right", "Left")].replace(".L", ".R")


@pytest.fixture
def walk():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    res = bpy.ops.mocap.import_bvh(filepath=str(asset_path("demo", "walk_12_01.bvh")), file_frame_end=FRAMES)
    assert res == {"FINISHED"}
    return bpy.context.view_layer.objects.active


def _build(name: str, rename, arms_down: float, world=None) -> bpy.types.Object:
    names, parents, heads, tails, rolls = humanoid(rename, arms_down)
    data = bpy.data.armatures.new(name)
    ob = bpy.data.objects.new(name, data)
    bpy.context.scene.collection.objects.link(ob)
    if world is not None:
        ob.matrix_world = world
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode="EDIT")
    ebs = {}
    for n, p, h, t, r in zip(names, parents, heads, tails, rolls, strict=True):
        eb = data.edit_bones.new(n)
        eb.head, eb.tail, eb.roll = h.tolist(), t.tolist(), float(r)
        if p is not None:
            eb.parent = ebs[p]
            eb.use_connect = bool(np.allclose(ebs[p].tail, eb.head))
        ebs[n] = eb
    bpy.ops.object.mode_set(mode="OBJECT")
    return ob


def _rigify_metarig() -> bpy.types.Object:
    import addon_utils

    addon_utils.enable("rigify", default_set=True)
    if not hasattr(bpy.ops.object, "armature_human_metarig_add"):
        pytest.skip("this Blender has no Rigify")
    bpy.ops.object.armature_human_metarig_add()
    return bpy.context.view_layer.objects.active


def _apply_and_measure(walk, target, expect_map: str) -> dict[str, np.ndarray]:
    res = bpy.ops.mocap.apply_motion_to_rig(source=walk.name, target=target.name, name_map="AUTO")
    assert res == {"FINISHED"}
    assert target["mocap_name_map"] == expect_map
    frames = np.arange(1, FRAMES + 1)
    return work.direction_errors(bpy.context, walk, target, frames)


def _check(err: dict[str, np.ndarray], n_bones: int) -> None:
    assert len(err) == n_bones
    table = {k: (round(float(v.mean()), 4), round(float(v.max()), 4)) for k, v in err.items()}
    print("\nper-bone angle mean / max (deg):", table)
    assert max(float(v.max()) for v in err.values()) < TOL_DEG, table


def test_rigify_metarig_follows_the_walk(walk):
    target = _rigify_metarig()
    _check(_apply_and_measure(walk, target, "rigify_metarig"), 21)
    # the rig moves: its hips travel with the walk
    bpy.context.scene.frame_set(1)
    a = np.array(target.matrix_world @ target.pose.bones["spine"].head)
    bpy.context.scene.frame_set(FRAMES)
    b = np.array(target.matrix_world @ target.pose.bones["spine"].head)
    assert np.linalg.norm(b - a) > 0.1


def test_mixamo_t_pose_rig_scaled_and_rotated_follows_the_walk(walk):
    # an object transform (turned and scaled, as FBX imports are) is taken out
    from mathutils import Matrix

    def cm(n):
        return "mixamorig:" + MIXAMO.get(n, n)

    target = _build("Mixamo", cm, 0.0)
    target.scale = (1.0, 1.0, 1.0)
    _check(_apply_and_measure(walk, target, "mixamo"), 21)
    target.matrix_world = Matrix.Rotation(1.2, 4, "Z") @ Matrix.Scale(0.5, 4)
    _check(_apply_and_measure(walk, target, "mixamo"), 21)


def test_mpfb2_a_pose_rig_follows_the_walk(walk):
    target = _build("MPFB", _mpfb, 45.0)
    target.pose.bones["finger1-1.L"].rotation_mode = "XYZ"
    target.pose.bones["finger1-1.L"].rotation_euler = (0.5, 0.2, 0.0)  # a left-over pose: reset
    err = _apply_and_measure(walk, target, "mpfb2_default")
    _check(err, 21)
    # unmapped bones stay on their parent: the finger keeps pointing along the wrist
    bpy.context.scene.frame_set(FRAMES // 2)
    w, f = target.pose.bones["wrist.L"], target.pose.bones["finger1-1.L"]
    assert np.allclose(np.array(w.tail), np.array(f.head), atol=1e-5)
    dw, df = (
        np.array(w.tail - w.head, float),
        np.array(f.tail - f.head, float),
    )  # colinear at rest, so also posed
    assert np.degrees(np.arccos(min(1.0, dw @ df / np.linalg.norm(dw) / np.linalg.norm(df)))) < 0.05


def test_operator_refuses_a_rig_no_map_fits(walk):
    data = bpy.data.armatures.new("Plain")
    ob = bpy.data.objects.new("Plain", data)
    bpy.context.scene.collection.objects.link(ob)
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode="EDIT")
    data.edit_bones.new("Bone").tail = (0, 0, 1)
    bpy.ops.object.mode_set(mode="OBJECT")
    with pytest.raises(RuntimeError, match="no name map fits"):
        bpy.ops.mocap.apply_motion_to_rig(source=walk.name, target=ob.name, name_map="AUTO")


def test_tracker_a_pose_output_onto_a_t_pose_rig(tmp_path):
    """The real case: the tracker's BVH (MakeHuman-style A-pose rest, pipeline.track.export) of the
    demo walk, imported with the add-on, applied to a Mixamo-named T-pose rig."""
    from pipeline.body.limits import load_joint_limits
    from pipeline.body.loader import capsule_subject
    from pipeline.io.bvh import read_bvh, write_bvh
    from pipeline.synth.retarget import retarget
    from pipeline.track.export import poses_to_motion

    body = capsule_subject()
    clip = read_bvh(asset_path("demo", "walk_12_01.bvh")).frames(0, FRAMES)
    poses = retarget(clip, body.skeleton, load_joint_limits(body.skeleton))
    path = tmp_path / "motion.bvh"
    write_bvh(path, poses_to_motion(poses, body.skeleton, fps=30.0))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert bpy.ops.mocap.import_bvh(filepath=str(path)) == {"FINISHED"}
    tracked = bpy.context.view_layer.objects.active
    arm = tracked.data.bones["LeftArm"]
    down = np.degrees(np.arcsin(-(arm.tail_local - arm.head_local).normalized().z))
    assert down > 20.0  # the source's arms hang down at rest (A-pose)
    target = _build("Mixamo", lambda n: "mixamorig:" + MIXAMO.get(n, n), 0.0)
    _check(_apply_and_measure(tracked, target, "mixamo"), 21)
