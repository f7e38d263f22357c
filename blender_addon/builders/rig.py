"""Blender side of the rig and skin: armatures placed by a subject's joint centres, skinned meshes.

Two armatures:

- the **cmu_mb armature** (:func:`new_cmu_armature`): MakeHuman's 31-bone CMU MotionBuilder rig with
  the subject's bone heads/tails and the rig's rolls, for artists (the ``.blend`` of the subject),
  skinned with ``weights.cmu_mb.json`` or, as an option, Blender's automatic (heat) weights;
- the **tracking armature** (:func:`new_tracking_armature`): one bone per joint of the 25-DOF
  skeleton, each bone's rest matrix the joint's rest frame, so that a pose vector maps to pose-bone
  rotations one to one (:func:`pose_tracking_armature`). Blender's own FK and Armature modifier then
  deform the mesh: the oracle our batched linear blend skinning is tested against.

Bone frames: a Blender bone's Y axis runs head to tail. Our joint frames point local -Z along the
bone, so bone axes are ``(x, -z, y)`` of the joint frame: ``B_j = [R_j C | p_j]`` with
``C = [e_x, -e_z, e_y]``; a DOF rotation ``R`` in the joint frame is ``C^T R C`` in the bone frame.

Run ``python -m blender_addon.builders.rig SUBJECT [--out SUBJECT/subject.blend] [--auto-weights]``.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix

log = logging.getLogger(__name__)

C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # columns e_x, -e_z, e_y


def _link(obj: bpy.types.Object) -> bpy.types.Object:
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _edit_mode(obj: bpy.types.Object) -> None:
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    bpy.ops.object.mode_set(mode="EDIT")


def new_mesh_object(
    name: str, vertices: np.ndarray, faces: np.ndarray, corner_uvs: np.ndarray | None = None
) -> bpy.types.Object:
    """Mesh object from (V, 3) vertices and (F, n) faces; ``corner_uvs`` (F * n, 2) per face corner."""
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(np.asarray(vertices, dtype=np.float64).tolist(), [], np.asarray(faces).tolist())
    if corner_uvs is not None:
        uv = mesh.uv_layers.new(name="UVMap")
        uv.data.foreach_set("uv", np.asarray(corner_uvs, dtype=np.float32).ravel())
    mesh.update()
    return _link(bpy.data.objects.new(name, mesh))


def add_vertex_groups(obj: bpy.types.Object, names: Sequence[str], weights: np.ndarray) -> None:
    """One vertex group per name with the non-zero weights of ``weights (V, len(names))``."""
    w = np.asarray(weights)
    for j, name in enumerate(names):
        nz = np.flatnonzero(w[:, j] > 0)
        if nz.size == 0:
            continue
        vg = obj.vertex_groups.new(name=name)
        for i in nz:
            vg.add([int(i)], float(w[i, j]), "REPLACE")


def new_tracking_armature(skeleton, name: str = "TrackingSkeleton") -> bpy.types.Object:
    """Armature with one bone per skeleton joint whose rest matrix is ``[R_j C | p_j]``."""
    arm = bpy.data.armatures.new(name)
    obj = _link(bpy.data.objects.new(name, arm))
    _edit_mode(obj)
    children = skeleton.children
    for j, jname in enumerate(skeleton.joint_names):
        eb = arm.edit_bones.new(jname)
        kids = children[j]
        length = max(
            [np.linalg.norm(skeleton.rest_positions[c] - skeleton.rest_positions[j]) for c in kids] + [0.05]
        )
        eb.head = (0.0, 0.0, 0.0)
        eb.tail = (0.0, length, 0.0)
        m = np.eye(4)
        m[:3, :3] = skeleton.rest_rotations[j] @ C
        m[:3, 3] = skeleton.rest_positions[j]
        eb.matrix = Matrix(m.tolist())
        if skeleton.parents[j] >= 0:
            eb.parent = arm.edit_bones[skeleton.joint_names[skeleton.parents[j]]]
            eb.use_connect = False
    bpy.ops.object.mode_set(mode="OBJECT")
    return obj


def pose_tracking_armature(arm_obj: bpy.types.Object, skeleton, pose: np.ndarray) -> None:
    """Set the tracking armature to pose vector ``pose (D,)`` (the pipeline's DOF conventions)."""
    from pipeline.body.kinematics import dof_rotations

    rots = dof_rotations(np.asarray(pose, dtype=np.float64)[None], skeleton)[0]
    for j, jname in enumerate(skeleton.joint_names):
        pb = arm_obj.pose.bones[jname]
        m = np.eye(4)
        m[:3, :3] = C.T @ rots[j] @ C
        if j == 0:  # root translation (world axes) in the root bone's rest frame
            m[:3, 3] = (skeleton.rest_rotations[0] @ C).T @ np.asarray(pose[0:3], dtype=np.float64)
        pb.matrix_basis = Matrix(m.tolist())
    bpy.context.view_layer.update()


def skin_to_armature(
    mesh_obj: bpy.types.Object,
    arm_obj: bpy.types.Object,
    names: Sequence[str] | None = None,
    weights: np.ndarray | None = None,
    *,
    auto: bool = False,
) -> None:
    """Parent ``mesh_obj`` to ``arm_obj`` with an Armature modifier (given weights, or automatic)."""
    if auto:
        for o in bpy.context.view_layer.objects:
            o.select_set(False)
        mesh_obj.select_set(True)
        arm_obj.select_set(True)
        bpy.context.view_layer.objects.active = arm_obj
        bpy.ops.object.parent_set(type="ARMATURE_AUTO")
        return
    add_vertex_groups(mesh_obj, names, weights)
    mod = mesh_obj.modifiers.new("Armature", "ARMATURE")
    mod.object = arm_obj
    mod.use_vertex_groups = True
    mod.use_deform_preserve_volume = False
    mesh_obj.parent = arm_obj


def evaluated_vertices(obj: bpy.types.Object) -> np.ndarray:
    """World positions of the evaluated (deformed) mesh's vertices, (V, 3)."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    depsgraph.update()
    ev = obj.evaluated_get(depsgraph)
    mesh = ev.to_mesh()
    try:
        co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
        mesh.vertices.foreach_get("co", co)
    finally:
        ev.to_mesh_clear()
    co = co.reshape(-1, 3).astype(np.float64)
    mw = np.array(obj.matrix_world)
    return co @ mw[:3, :3].T + mw[:3, 3]


def new_cmu_armature(subject, name: str = "cmu_mb") -> bpy.types.Object:
    """MakeHuman's cmu_mb rig with the subject's bone heads/tails and the rig's rolls."""
    arm = bpy.data.armatures.new(name)
    obj = _link(bpy.data.objects.new(name, arm))
    _edit_mode(obj)
    for b, bname in enumerate(subject.bone_names):
        eb = arm.edit_bones.new(bname)
        eb.head = tuple(subject.bone_heads[b])
        eb.tail = tuple(subject.bone_tails[b])
        eb.roll = float(subject.bone_rolls[b])
        p = int(subject.bone_parents[b])
        if p >= 0:
            eb.parent = arm.edit_bones[subject.bone_names[p]]
            eb.use_connect = bool(np.allclose(subject.bone_tails[p], subject.bone_heads[b]))
    bpy.ops.object.mode_set(mode="OBJECT")
    return obj


def build_subject_blend(folder: Path, out: Path, *, auto_weights: bool = False, fresh: bool = False) -> Path:
    """Write the artist's ``.blend``: full mesh with MakeHuman UVs, cmu_mb armature, weights, proxy.

    Everything in the session is saved, so ``fresh=True`` (what the command line does) first resets
    Blender to an empty file; in-process callers that keep a scene pass ``fresh=False``.
    """
    from pipeline.body.proxy import load_proxy
    from pipeline.body.subject import load_subject

    if fresh:
        bpy.ops.wm.read_factory_settings(use_empty=True)
    subject = load_subject(folder)
    corner_uvs = subject.uvs[subject.face_uvs.ravel()]
    body = new_mesh_object("Body", subject.vertices, subject.faces, corner_uvs)
    arm = new_cmu_armature(subject)
    skin_to_armature(body, arm, subject.bone_names, subject.rig_weights, auto=auto_weights)
    proxy_path = folder / "proxy.npz"
    if proxy_path.is_file():
        prox = load_proxy(folder)
        pobj = new_mesh_object(
            "TrackingProxy", prox.vertices, prox.triangles, prox.uvs[prox.triangles.ravel()]
        )
        skin_to_armature(
            pobj,
            new_tracking_armature(subject.skeleton(), "TrackingSkeleton"),
            prox.joint_names,
            prox.joint_weights,
        )
        pobj.hide_render = True
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp.blend")
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp), check_existing=False, compress=True)
    tmp.replace(out)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--" in argv:
        argv = argv[argv.index("--") + 1 :]
    parser = argparse.ArgumentParser(prog="subject_blend", description="write SUBJECT/subject.blend")
    parser.add_argument("subject", type=Path)
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--auto-weights", action="store_true", help="Blender's automatic (heat) weights")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    from pipeline.core.errors import MocapError

    try:
        out = build_subject_blend(
            args.subject,
            args.out or args.subject / "subject.blend",
            auto_weights=args.auto_weights,
            fresh=True,
        )
    except (MocapError, ValueError, FileNotFoundError) as exc:
        print(f"subject_blend: error: {exc}", file=sys.stderr)
        return 2
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
