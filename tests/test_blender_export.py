"""``mocap export`` and the panel's Export Subject: FBX / glTF through Blender's exporters (issue #17).

Oracle: the pipeline's FK of the tracked poses (what ``motion.bvh`` and ``joints.csv`` say) against the
bone heads of the file re-imported with Blender's own importers (``import_scene.fbx`` / ``gltf``), on
every frame; the re-imported mesh is skinned (vertex groups, Armature modifier) and textured.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

pytestmark = pytest.mark.blender
bpy = pytest.importorskip("bpy")

from blender_helpers import make_subject_folder  # noqa: E402

import blender_addon  # noqa: E402

FPS = 25.0
N_FRAMES = 6


@pytest.fixture(scope="module")
def track_out(tmp_path_factory, small_shape_space, mocap_assets):
    """A ``mocap track``-shaped output folder: motion.bvh of random poses, report.json naming a
    subject made by ``mocap subject make`` and textured (texture.png on its proxy atlas)."""
    from pipeline.body.kinematics import joint_positions
    from pipeline.body.subject import load_subject
    from pipeline.io.bvh import write_bvh
    from pipeline.texture.session import save_png
    from pipeline.track.export import poses_to_motion

    root = tmp_path_factory.mktemp("export17")
    make_subject_folder(root / "subject", mocap_assets, height=1.70)
    rng = np.random.default_rng(17)
    save_png(root / "subject" / "texture.png", rng.uniform(0.0, 1.0, (64, 64, 3)))
    sk = load_subject(root / "subject").skeleton()
    poses = rng.normal(0.0, 0.3, (N_FRAMES, sk.n_dofs))
    poses[:, :3] = np.linspace([0.0, 0.0, 0.0], [0.5, -0.3, 0.05], N_FRAMES)
    out = root / "out"
    out.mkdir()
    write_bvh(out / "motion.bvh", poses_to_motion(poses, sk, fps=FPS))
    (out / "report.json").write_text(json.dumps({"subject": str(root / "subject"), "fps": FPS}))
    return out, sk, joint_positions(poses, sk)


def _reimport(path) -> bpy.types.Object:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.context.scene.render.fps = int(FPS)
    if path.suffix == ".fbx":
        assert bpy.ops.import_scene.fbx(filepath=str(path), anim_offset=0.0) == {"FINISHED"}
    else:
        assert bpy.ops.import_scene.gltf(filepath=str(path)) == {"FINISHED"}
    return next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")


def _joint_error_mm(arm, sk, want, first_frame: int) -> tuple[float, float]:
    from blender_addon import adapters

    names = [n for n in sk.joint_names if n in arm.pose.bones]
    cols = [sk.joint_names.index(n) for n in names]
    assert len(names) >= 16, names
    got = adapters.pose_bone_heads(bpy.context, arm, range(first_frame, first_frame + N_FRAMES), names)
    err = np.linalg.norm(got - want[:, cols], axis=-1) * 1000.0
    return float(err.max()), float(err.mean())


# FBX keeps Blender's frame numbers (frame f at time f / fps; the importer's anim_offset 0 keeps them);
# glTF starts the clip at time 0, which its importer puts on frame 1.
@pytest.mark.parametrize("fmt,first", [("fbx", 1), ("glb", 1)])
def test_mocap_export_round_trips_through_blenders_importers(track_out, tmp_path, fmt, first, capsys):
    from pipeline import cli

    out, sk, want = track_out
    path = tmp_path / f"subject.{fmt}"
    assert cli.main(["-q", "export", str(out), "--format", fmt, "--out", str(path)]) == 0
    assert "textured" in capsys.readouterr().out
    assert path.is_file() and not list(tmp_path.glob("*.part*"))
    arm = _reimport(path)
    worst, mean = _joint_error_mm(arm, sk, want, first)
    print(f"{fmt} round trip: joint position difference max {worst:.4f} mm, mean {mean:.4f} mm")
    assert worst < 0.5
    mesh = next(o for o in bpy.context.scene.objects if o.type == "MESH" and o.vertex_groups)
    mod = next(m for m in mesh.modifiers if m.type == "ARMATURE")
    assert mod.object == arm and len(mesh.vertex_groups) >= 16
    images = [n.image for m in mesh.data.materials for n in m.node_tree.nodes if n.type == "TEX_IMAGE"]
    assert images and images[0].size[0] > 0  # the texture travelled in the file
    bpy.context.scene.frame_set(first + N_FRAMES - 1)  # and the skin follows the bones
    ev = mesh.evaluated_get(bpy.context.evaluated_depsgraph_get())
    posed = np.array([v.co[:] for v in ev.to_mesh().vertices])
    ev.to_mesh_clear()
    rest = np.array([v.co[:] for v in mesh.data.vertices])
    assert np.linalg.norm(posed - rest, axis=1).mean() > 0.05


def test_mocap_export_refuses_bad_input_with_one_line(tmp_path, capsys):
    from pipeline import cli

    (tmp_path / "motion.bvh").write_text("HIERARCHY\n")
    assert cli.main(["export", str(tmp_path), "--format", "fbx", "--out", str(tmp_path / "a.fbx")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "report.json" in err[0]
    assert cli.main(["export", str(tmp_path), "--out", str(tmp_path / "a.obj")]) == 2
    assert "--format" in capsys.readouterr().err
    assert not list(tmp_path.glob("a.*"))


def test_panel_exports_the_scene_subject(track_out, tmp_path):
    """Export Subject (the panel's button) writes what the scene shows: subject + driving armature."""
    from blender_addon.io_motion import work
    from blender_addon.subject import work as subject_work

    if not hasattr(bpy.types.Scene, "mocap"):
        blender_addon.register()
    out, sk, want = track_out
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert not bpy.ops.mocap.export_subject.poll()  # nothing to export yet
    subject_work.load_subject_folder(bpy.context, str(out.parent / "subject"))
    subject_work.select_subject_mesh(bpy.context)
    work.load(bpy.context, str(out / "motion.bvh"))
    subject_work.select_subject_mesh(bpy.context)
    assert bpy.ops.mocap.export_subject.poll()
    path = tmp_path / "panel.glb"
    assert bpy.ops.mocap.export_subject(filepath=str(path), file_format="glb") == {"FINISHED"}
    worst, _ = _joint_error_mm(_reimport(path), sk, want, 1)
    assert worst < 0.5
