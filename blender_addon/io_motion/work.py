"""BVH and ASF/AMC import and export between files and Blender armatures (the operators' work).

Parse, model, write (STYLE.md habit 2): the pipeline's readers and FK turn a file into a
:class:`..rigdata.RigArrays` (in-process, or in the preferences' Pipeline Python), and
:mod:`..adapters` turns that into an armature with an action; export goes the other way. Errors are
``ValueError`` / ``OSError`` with one clear message; the operators report them.
"""

from __future__ import annotations

import os

import bpy
import numpy as np

from .. import adapters, backend, preferences, rigdata


def read_rig(
    context: bpy.types.Context, filepath: str, asf: str = "", units: str = "", fps: float = 0.0
) -> rigdata.RigArrays:
    """Read a motion file into arrays with the pipeline, in-process when importable.

    An AMC's rate is ``fps``, else the one it states (``# fps N``), else the scene's."""
    if not os.path.isfile(filepath):
        raise FileNotFoundError(f"{filepath}: no such file")
    default_fps = adapters.scene_fps(context.scene)
    if backend.pipeline_in_process():
        return rigdata.read_motion(filepath, asf=asf or None, units=units or None, fps=fps or None,
                                   default_fps=default_fps)
    prefs = preferences.get_preferences(context)
    python = backend.pipeline_python(prefs.python_path if prefs else "")
    out = os.path.join(preferences.cache_folder(context, "motions"), "read.npz")
    argv = ["read-motion", filepath, out] + (["--asf", asf] if asf else [])
    argv += (["--units", units] if units else []) + (["--fps", str(fps)] if fps else [])
    argv += ["--default-fps", repr(default_fps)]
    backend.run_worker(python, argv)
    return rigdata.RigArrays.load(out)


def load(
    context: bpy.types.Context,
    filepath: str,
    report=None,
    asf: str = "",
    units: str = "",
    fps: float = 0.0,
    scale: float = 1.0,
    file_frame_start: int = 0,
    file_frame_end: int = 0,
    frame_start: int = 1,
    update_scene_fps: bool = True,
    use_selected_mesh: bool = True,
    rotation_mode: str = "QUATERNION",
) -> bpy.types.Object:
    """Import ``filepath`` (.bvh, or .amc with its .asf) as an animated armature.

    Parameters
    ----------
    fps : frame rate of an AMC (0: the rate it states, ``# fps N`` as ours do, else the scene's);
        ignored for BVH.
    file_frame_start, file_frame_end : the file's frames to import (0-based, end exclusive; 0 = all).
    frame_start : the scene frame of the first imported frame; the scene's range is set to the clip.
    rotation_mode : ``"QUATERNION"`` or a Blender Euler order (``"XYZ"`` ...) for the bone keys.
    use_selected_mesh : when a mesh is selected, the new armature deforms it (Armature modifier,
        vertex groups named as the joints, e.g. the MakeHuman ``cmu_mb`` subject).
    """
    mesh_ob = None
    if use_selected_mesh:
        active = context.view_layer.objects.active
        cands = [o for o in context.selected_objects if o.type == "MESH"]
        mesh_ob = active if (active is not None and active.type == "MESH" and active.select_get()) else (
            cands[0] if cands else None)
    rig = read_rig(context, filepath, asf=asf, units=units, fps=fps)
    if file_frame_start or file_frame_end:
        rig = rig.sliced(file_frame_start, file_frame_end or None)
    if scale != 1.0:
        rig = rig.scaled(scale)
    if mesh_ob is not None:
        rig = rest_like_mesh(rig, mesh_ob)
    name = os.path.splitext(os.path.basename(filepath))[0]
    arm = adapters.build_armature(context, rig, name=name, frame_start=frame_start,
                                  update_scene_fps=update_scene_fps, rotation_mode=rotation_mode)
    if mesh_ob is not None:
        matched, total = adapters.attach_mesh(mesh_ob, arm)
        if report is not None:
            level = {"INFO"} if matched else {"WARNING"}
            report(level, f"{mesh_ob.name}: {matched} of {total} vertex groups follow bones of {arm.name}")
    if report is not None:
        report({"INFO"}, f"imported {rig.n_frames} frames of {len(rig.names)} joints at {rig.fps:g} fps")
    return arm


def rest_like_mesh(rig: rigdata.RigArrays, mesh_ob: bpy.types.Object) -> rigdata.RigArrays:
    """``rig`` with its rest root where the mesh's current armature has its root bone (the rest the
    mesh was bound in), so the new armature moves the mesh from that rest; an ASF ``root`` also takes
    that bone's name when the mesh has a vertex group of that name and none called ``root``."""
    mod = next((m for m in mesh_ob.modifiers if m.type == "ARMATURE" and m.object is not None), None)
    if mod is None:
        return rig
    roots = [b for b in mod.object.data.bones if b.parent is None]
    if len(roots) != 1:
        return rig
    root = roots[0]
    groups = {g.name for g in mesh_ob.vertex_groups}
    rename = None
    if rig.names[0] not in groups and root.name in groups and root.name not in rig.names:
        rename = root.name
    if rename is None and rig.names[0] != root.name:
        return rig  # another skeleton: its own rest
    mw = np.array(mod.object.matrix_world)
    head = mw[:3, :3] @ np.array(root.head_local) + mw[:3, 3]
    return rig.rest_moved_to(head, rename)


def save(
    context: bpy.types.Context,
    filepath: str,
    report=None,
    fmt: str = "",
    frame_start: int = 0,
    frame_end: int = 0,
) -> list[str]:
    """Export the active armature's animation over the scene frames ``frame_start..frame_end``
    (inclusive; 0 = the range of its action, else the scene's) as BVH or ASF/AMC; returns the files
    written."""
    arm = context.view_layer.objects.active
    if arm is None or arm.type != "ARMATURE":
        raise ValueError("select an armature to export")
    action = arm.animation_data.action if arm.animation_data else None
    if action is not None and not (frame_start or frame_end):
        lo, hi = action.frame_range
        frame_start, frame_end = int(round(lo)), int(round(hi))
    rig = adapters.armature_to_rig(context, arm, frame_start or None, frame_end or None)
    if backend.pipeline_in_process():
        written = rigdata.write_motion(rig, filepath, fmt=fmt or None)
    else:
        prefs = preferences.get_preferences(context)
        python = backend.pipeline_python(prefs.python_path if prefs else "")
        tmp = os.path.join(preferences.cache_folder(context, "motions"), "write.npz")
        rig.save(tmp)
        backend.run_worker(python, ["write-motion", tmp, filepath] + (["--format", fmt] if fmt else []))
        base = os.path.splitext(filepath)[0]
        written = [p for p in (filepath, base + ".asf", base + ".amc") if os.path.isfile(p)]
    if report is not None:
        report({"INFO"}, f"wrote {', '.join(os.path.basename(p) for p in written)} ({rig.n_frames} frames)")
    return written
