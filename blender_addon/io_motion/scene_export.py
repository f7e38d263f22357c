"""FBX and glTF export of the skinned, textured subject with its animation, through Blender's exporters.

Two callers (issue #17, DESIGN.md section 8):

- ``mocap export OUT --format fbx|glb --out FILE`` runs this module as a Blender job
  (:mod:`pipeline.core.blender_job`): :func:`main` builds the scene from a ``mocap track`` output folder
  (the subject the command found in ``OUT/report.json``, loaded as the add-on's Load Subject does, driven by
  ``OUT/motion.bvh``) and exports it;
- the panel's *Export FBX / glTF* button exports the scene's subject and the armature that drives it
  (:func:`export_subject`), as the user sees them.

Files: Blender's ``io_scene_fbx`` (``bpy.ops.export_scene.fbx``: Y up, -Z forward, the axes Blender's
own importer and other tools read; leaf bones off; the animation baked per frame; the texture
embedded) and ``io_scene_gltf2`` (``bpy.ops.export_scene.gltf``: binary ``.glb`` or ``.gltf``, skin and
animation sampled per frame). Frame ``f`` of the motion is scene frame ``frame_start + f`` at the
motion's rate.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from collections.abc import Sequence

import bpy

from .. import adapters

log = logging.getLogger(__name__)

FORMATS = ("fbx", "glb", "gltf")  # the file kinds export_subject writes, by extension


def format_of(path: str, fmt: str = "") -> str:
    """The export format: ``fmt`` when given, else from the extension of ``path``."""
    fmt = (fmt or os.path.splitext(path)[1].lstrip(".")).lower()
    if fmt not in FORMATS:
        raise ValueError(f"{path}: unknown export format {fmt!r} (use one of {', '.join(FORMATS)})")
    return fmt


def driving_armature(mesh_ob: bpy.types.Object) -> bpy.types.Object | None:
    """The armature of the mesh's (first) Armature modifier, or None."""
    mod = next((m for m in mesh_ob.modifiers if m.type == "ARMATURE"), None)
    return None if mod is None else mod.object


def export_subject(
    context: bpy.types.Context,
    mesh_ob: bpy.types.Object,
    arm_ob: bpy.types.Object,
    filepath: str,
    fmt: str = "",
) -> str:
    """Write the mesh skinned to ``arm_ob`` with ``arm_ob``'s action to ``filepath``; returns the format.

    The mesh is parented to the armature while exporting (Blender's exporters write a skin for a mesh
    whose Armature modifier names the armature; FBX also wants the parent link), then put back. The
    scene's frame range is what is exported.
    """
    fmt = format_of(filepath, fmt)
    adapters.ensure_object_mode(context)
    parent, world = mesh_ob.parent, mesh_ob.matrix_world.copy()
    if parent is not arm_ob:
        mesh_ob.parent = arm_ob
        mesh_ob.matrix_world = world
    try:
        return _export(context, mesh_ob, arm_ob, filepath, fmt)
    finally:
        if parent is not arm_ob:  # the user's scene as it was
            mesh_ob.parent = parent
            mesh_ob.matrix_world = world


def _export(
    context: bpy.types.Context, mesh_ob: bpy.types.Object, arm_ob: bpy.types.Object, filepath: str, fmt: str
) -> str:
    for ob in context.selected_objects:
        ob.select_set(False)
    for ob in (arm_ob, mesh_ob):
        ob.hide_set(False)
        ob.select_set(True)
    context.view_layer.objects.active = arm_ob
    folder = os.path.dirname(os.path.abspath(filepath))
    os.makedirs(folder, exist_ok=True)
    base, ext = os.path.splitext(os.path.abspath(filepath))
    tmp = f"{base}.part{ext}"  # written beside it, then renamed: nothing half-written under the name
    if fmt == "fbx":
        result = bpy.ops.export_scene.fbx(
            filepath=tmp, use_selection=True, object_types={"ARMATURE", "MESH"}, add_leaf_bones=False,
            bake_anim=True, bake_anim_use_all_actions=False, bake_anim_use_nla_strips=False,
            bake_anim_simplify_factor=0.0, path_mode="COPY", embed_textures=True,
            axis_forward="-Z", axis_up="Y",
        )  # fmt: skip
    else:
        result = bpy.ops.export_scene.gltf(
            filepath=tmp, export_format="GLB" if fmt == "glb" else "GLTF_SEPARATE", use_selection=True,
            export_skins=True, export_animations=True, export_force_sampling=True,
            export_animation_mode="ACTIONS", export_image_format="AUTO",
        )  # fmt: skip
    if result != {"FINISHED"}:
        raise OSError(f"{filepath}: Blender's {fmt} exporter did not finish ({result})")
    os.replace(tmp, filepath)
    return fmt


def build_scene(
    context: bpy.types.Context, out: str, subject: str
) -> tuple[bpy.types.Object, bpy.types.Object]:
    """Empty the scene, load the subject and drive it by ``OUT/motion.bvh``; returns (mesh, armature)."""
    from ..subject import work as subject_work
    from . import work

    motion = os.path.join(out, "motion.bvh")
    if not os.path.isfile(motion):
        raise FileNotFoundError(f"{motion}: no tracked motion here (run 'mocap track' first)")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    context = bpy.context
    mesh_ob, rest_arm = subject_work.load_subject_folder(context, subject)
    subject_work.select_subject_mesh(context)
    arm_ob = work.load(context, motion, update_scene_fps=True, use_selected_mesh=True)
    bpy.data.objects.remove(rest_arm, do_unlink=True)
    arm_ob.name = arm_ob.data.name = "SubjectRig"  # the motion's armature replaces the rest rig
    mesh_ob.parent = arm_ob
    return mesh_ob, arm_ob


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m blender_addon.io_motion.scene_export OUT FILE --subject S [--format F]``."""
    parser = argparse.ArgumentParser(prog="scene_export", description=__doc__.splitlines()[0])
    parser.add_argument("out", help="a 'mocap track' output folder")
    parser.add_argument("file", help="the file to write (.fbx, .glb, .gltf)")
    parser.add_argument("--format", default="", choices=("", *FORMATS))
    parser.add_argument(
        "--subject", required=True, help="subject folder (mocap export: from OUT/report.json)"
    )
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    try:
        fmt = format_of(args.file, args.format)
        mesh_ob, arm_ob = build_scene(bpy.context, args.out, args.subject)
        export_subject(bpy.context, mesh_ob, arm_ob, args.file, fmt)
    except (ValueError, OSError) as exc:
        log.error("%s", exc)
        return 2
    scene = bpy.context.scene
    print(
        json.dumps(
            {
                "file": os.path.abspath(args.file),
                "format": fmt,
                "bones": len(arm_ob.data.bones),
                "vertices": len(mesh_ob.data.vertices),
                "frames": scene.frame_end - scene.frame_start + 1,
                "fps": scene.render.fps / scene.render.fps_base,
                "textured": bool(mesh_ob.data.materials),
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
