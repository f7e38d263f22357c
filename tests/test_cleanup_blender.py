"""Clean Clip in real Blender (bpy 5.0.1, headless): a walk whose planted feet slide, imported with
the add-on, cleaned by the operator; the clean armature's feet, as Blender evaluates them, slide
far less during the contacts, and the mesh-driving armature is the clean one."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = [pytest.mark.blender, pytest.mark.usefixtures("addon")]
bpy = pytest.importorskip("bpy")

from addon_fixture import addon  # noqa: E402, F401

from blender_addon import adapters  # noqa: E402
from pipeline.core.resources import asset_path  # noqa: E402
from pipeline.io.bvh import read_bvh, write_bvh  # noqa: E402
from pipeline.io.motion import Motion  # noqa: E402
from pipeline.track.contacts import detect_contacts, foot_slide  # noqa: E402


def _slid_walk(path) -> None:
    m = read_bvh(asset_path("demo", "walk_12_01.bvh"))
    v = m.values[::4].copy()  # 30 fps
    t = np.arange(len(v)) / 30.0
    for name in ("LeftUpLeg", "RightUpLeg"):
        v[:, m.skeleton.channel_slice(m.skeleton.index(name)).start] += 4.0 * np.sin(2 * np.pi * 1.5 * t)
    write_bvh(path, Motion(m.skeleton, v, m.frame_time * 4))


def test_clean_clip_operator_pins_the_feet(tmp_path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    _slid_walk(tmp_path / "slid.bvh")
    assert bpy.ops.mocap.import_bvh(filepath=str(tmp_path / "slid.bvh")) == {"FINISHED"}
    raw = bpy.context.view_layer.objects.active
    bpy.ops.mesh.primitive_cube_add()
    cube = bpy.context.view_layer.objects.active
    cube.modifiers.new("Armature", "ARMATURE").object = raw
    bpy.context.view_layer.objects.active = raw
    assert bpy.ops.mocap.clean_motion.poll()
    assert bpy.ops.mocap.clean_motion(lowpass=6.0) == {"FINISHED"}
    clean = bpy.context.view_layer.objects.active
    assert clean is not raw and clean.name.endswith("_clean")
    assert cube.modifiers["Armature"].object is clean
    frames = range(bpy.context.scene.frame_start, bpy.context.scene.frame_end + 1)
    feet = ["LeftFoot", "RightFoot"]
    before = adapters.pose_bone_heads(bpy.context, raw, frames, feet)
    after = adapters.pose_bone_heads(bpy.context, clean, frames, feet)
    b_all, a_all = [], []
    for k in range(2):
        contacts = detect_contacts(before[:, k], 30.0)
        assert contacts
        b_all.append(foot_slide(before[:, k], contacts))
        a_all.append(foot_slide(after[:, k], contacts))
    b, a = np.concatenate(b_all), np.concatenate(a_all)
    print(f"\nBlender-evaluated foot slide per contact: {b.mean():.1f} -> {a.mean():.1f} mm")
    assert a.mean() < 0.25 * b.mean()


def test_clean_clip_poll_says_why():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert not bpy.ops.mocap.clean_motion.poll()


def test_clean_clip_defaults_are_the_pipelines():
    """The operator's and its work function's defaults are `mocap clean`'s (ContactConfig): the
    add-on repeats them (it must run where the pipeline is not importable), so they must not drift."""
    import inspect

    from blender_addon.cleanup import work
    from pipeline.track.contacts import ContactConfig

    d = ContactConfig()
    props = bpy.ops.mocap.clean_motion.get_rna_type().properties
    pairs = {"contact_height": d.height, "contact_speed": d.speed, "blend": d.blend}
    for name, want in pairs.items():
        assert props[name].default == pytest.approx(want), name
        assert inspect.signature(work.clean_armature).parameters[name].default == pytest.approx(want), name
