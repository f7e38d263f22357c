"""Blender's own BVH importer and exporter (bpy 5.0.1, headless) as real clients of our BVH files.

- A BVH we write, imported by ``bpy.ops.import_anim.bvh`` with its default axes (``axis_forward='-Z',
  axis_up='Y'``) and ``global_scale=0.01`` (cm -> m), gives pose-bone heads (``matrix_world @
  pose_bone.head`` after ``scene.frame_set``) within 1 mm of our FK in the DESIGN.md world, every frame.
- A BVH written by ``bpy.ops.export_anim.bvh`` is read by us with the positions Blender evaluates.
  Blender's exporter writes armature space as is (no axis conversion, so the file is Z up); our FK in
  the file frame, in metres, must match the armature-space pose-bone heads.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from shared_folder import SHARED_DATA

pytestmark = pytest.mark.blender
bpy = pytest.importorskip("bpy")

from pipeline.io.asf_amc import read_amc  # noqa: E402
from pipeline.io.bvh import read_bvh, write_bvh  # noqa: E402
from pipeline.io.motion_fk import forward_kinematics  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
DATA = SHARED_DATA
DEMO = REPO / "assets" / "demo" / "walk_12_01.bvh"
TOL = 1e-3  # metres: the 1 mm


def _import(path: Path) -> bpy.types.Object:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    result = bpy.ops.import_anim.bvh(
        filepath=str(path),
        global_scale=0.01,
        frame_start=1,
        use_fps_scale=False,
        update_scene_fps=False,
        update_scene_duration=True,
        axis_forward="-Z",
        axis_up="Y",
        rotate_mode="NATIVE",
    )
    assert result == {"FINISHED"}
    obj = bpy.context.object
    assert obj.type == "ARMATURE"
    return obj


def _heads(obj: bpy.types.Object, names: list[str], frames: int, world: bool = True) -> np.ndarray:
    scene = bpy.context.scene
    out = np.empty((frames, len(names), 3))
    for f in range(frames):
        scene.frame_set(1 + f)  # BVH frame f is scene frame frame_start + f
        mw = obj.matrix_world
        for k, n in enumerate(names):
            head = obj.pose.bones[n].head
            out[f, k] = tuple(mw @ head) if world else tuple(head)
    return out


def _motions():
    yield "demo walk (ZYX channels, rewritten as ZXY)", read_bvh(DEMO).frames(0, 40)
    if DATA.is_dir():
        yield "CMU 01_01.amc (ASF axes, converted)", read_amc(DATA / "cmu" / "01_01.amc").frames(200, 230)
        yield (
            "3ds Max naming, mixed orders",
            read_bvh(DATA / "cmu" / "131_01_3dsmax_naming.bvh").frames(0, 25),
        )


@pytest.mark.parametrize("order", ["ZXY", None])
def test_blender_imports_our_bvh_at_our_fk_positions(order, tmp_path):
    for label, motion in _motions():
        path = tmp_path / "ours.bvh"
        write_bvh(path, motion, order=order)
        mine = read_bvh(path)
        ours = forward_kinematics(mine.skeleton, mine.values)  # world: metres, Z up
        obj = _import(path)
        assert sorted(b.name for b in obj.pose.bones) == sorted(mine.skeleton.names)
        theirs = _heads(obj, mine.skeleton.names, mine.num_frames)
        err = np.linalg.norm(theirs - ours, axis=-1)
        assert err.max() < TOL, f"{label}: {err.max() * 1000:.4f} mm (frame {np.argmax(err.max(1))})"


@pytest.mark.parametrize("rotate_mode", ["NATIVE", "XYZ", "YZX"])
def test_we_read_blenders_exported_bvh_at_blenders_positions(rotate_mode, tmp_path):
    motion = read_bvh(DEMO).frames(0, 30)
    src = tmp_path / "ours.bvh"
    write_bvh(src, motion)
    obj = _import(src)
    out = tmp_path / "blender.bvh"
    result = bpy.ops.export_anim.bvh(
        filepath=str(out),
        global_scale=100.0,
        frame_start=1,
        frame_end=motion.num_frames,
        rotate_mode=rotate_mode,
    )
    assert result == {"FINISHED"}
    theirs = read_bvh(out)  # centimetres
    assert theirs.num_frames == motion.num_frames
    if rotate_mode != "NATIVE":
        assert {j.rotation_order for j in theirs.skeleton.joints} == {rotate_mode}
    names = theirs.skeleton.names
    ours = forward_kinematics(theirs.skeleton, theirs.values, world=False) * theirs.skeleton.scale
    blender = _heads(obj, names, motion.num_frames, world=False)  # armature space (identity object)
    err = np.linalg.norm(blender - ours, axis=-1)
    assert err.max() < TOL, f"{rotate_mode}: {err.max() * 1000:.4f} mm"
