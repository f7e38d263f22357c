"""Apply a source armature's motion to a target rig (the operator's work).

Blender state is read into arrays (:class:`pipeline.body.rig_retarget.SourceMotion` from the source's
posed bones on every frame, :class:`~pipeline.body.rig_retarget.TargetRig` from the target's rest
bones), the pipeline's numpy retargeting computes the pose-bone bases, and these are keyed on a new
action of the target. The maths runs in-process when the pipeline is importable in Blender, else in
the preferences' Pipeline Python (``python -m pipeline.body.rig_retarget IN.npz OUT.npz``).
"""

from __future__ import annotations

import json
import os
import subprocess

import bpy
import numpy as np

from .. import adapters, backend, preferences, rigdata

AUTO = "AUTO"


def map_items() -> list[tuple[str, str, str]]:
    """Enum items of the shipped name maps (the pipeline's registry), "Detect" first."""
    items = [(AUTO, "Detect", "the map that names most of the target's bones")]
    if backend.pipeline_in_process():
        from pipeline.body.rig_retarget import name_maps  # noqa: PLC0415

        items += [(n, m.label, m.description) for n, m in name_maps().items()]
    return items


def target_arrays(arm_ob: bpy.types.Object) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
    """The target's rest bones, parents first: names, parents (B,), rest matrices (B, 4, 4), lengths."""
    bones = adapters._parents_first(arm_ob.data.bones)
    index = {b.name: i for i, b in enumerate(bones)}
    parents = np.array([index[b.parent.name] if b.parent else -1 for b in bones])
    rest = np.array([np.array(b.matrix_local) for b in bones])
    lengths = np.array([b.length for b in bones])
    return [b.name for b in bones], parents, rest, lengths


def _solve(payload: dict) -> dict[str, np.ndarray]:
    """``solve_arrays`` of the pipeline on ``payload``, in-process or by the worker."""
    if backend.pipeline_in_process():
        from pipeline.body.rig_retarget import solve_arrays  # noqa: PLC0415

        return solve_arrays(payload)
    prefs = preferences.get_preferences(bpy.context)
    python = backend.pipeline_python(prefs.python_path if prefs else "")
    folder = preferences.cache_folder(bpy.context, "retarget")
    inp, out = os.path.join(folder, "in.npz"), os.path.join(folder, "out.npz")
    np.savez(inp, **payload)
    proc = subprocess.run([python, "-m", "pipeline.body.rig_retarget", inp, out], capture_output=True,
                          text=True, timeout=600, check=False)  # fmt: skip
    if proc.returncode != 0:
        lines = [ln for ln in (proc.stderr or "").splitlines() if ln.strip()]
        raise backend.BackendError(lines[-1] if lines else f"retarget worker failed ({proc.returncode})")
    with np.load(out) as z:
        return {k: np.array(z[k]) for k in z.files}


def apply_motion(
    context: bpy.types.Context,
    source: bpy.types.Object,
    target: bpy.types.Object,
    name_map: str = AUTO,
    frame_start: int = 0,
    frame_end: int = 0,
    report=None,
) -> bpy.types.Action:
    """Bake ``source``'s motion on scene frames ``frame_start..frame_end`` (0: its action's range,
    else the scene's) onto ``target`` as a new action; returns it.

    Mapped bones get quaternion keys on every frame (the topmost mapped bone also location keys);
    the other bones of the target are set to their rest pose relative to their parent.
    """
    if source is target:
        raise ValueError("choose a target rig other than the source armature")
    for ob, what in ((source, "source"), (target, "target")):
        if ob is None or ob.type != "ARMATURE":
            raise ValueError(f"the {what} must be an armature")
    action = source.animation_data.action if source.animation_data else None
    if action is not None and not (frame_start or frame_end):
        lo, hi = action.frame_range
        frame_start, frame_end = int(round(lo)), int(round(hi))
    adapters.ensure_object_mode(context)
    rig = adapters.armature_to_rig(context, source, frame_start or None, frame_end or None)
    names, parents, rest, lengths = target_arrays(target)
    payload = {
        "source_names": np.array(rig.names, dtype=str), "source_parents": rig.parents,
        "rest_heads": rig.rest_heads, "rest_tails": rig.rest_tails, "positions": rig.positions,
        "deltas": rig.deltas(), "target_names": np.array(names, dtype=str), "target_parents": parents,
        "target_rest": rest, "target_lengths": lengths, "target_world": np.array(target.matrix_world),
        "map_name": np.array("" if name_map == AUTO else name_map),
    }  # fmt: skip
    solved = _solve(payload)
    basis = solved["basis"]
    driven = np.flatnonzero(solved["driven"])
    fs = frame_start or context.scene.frame_start
    frames = fs + np.arange(rig.n_frames, dtype=np.float64)
    quats = rigdata.continuous_quaternions(
        rigdata.matrix_to_quaternion(rigdata.orthonormalise(basis[..., :3, :3]))
    )
    new = bpy.data.actions.new(f"{target.name}_{source.name}")
    if target.animation_data is None:
        target.animation_data_create()
    target.animation_data.action = new
    for i in set(range(len(names))) - set(driven.tolist()):  # bones without keys: at rest on their parent
        pb = target.pose.bones[names[i]]
        pb.location, pb.scale = (0.0, 0.0, 0.0), (1.0, 1.0, 1.0)
        pb.rotation_quaternion, pb.rotation_euler = (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        pb.rotation_axis_angle = (0.0, 0.0, 1.0, 0.0)
    for i in driven:
        pb = target.pose.bones[names[i]]
        pb.rotation_mode = "QUATERNION"
        path = f'pose.bones["{bpy.utils.escape_identifier(names[i])}"]'
        for k in range(4):
            adapters._set_keys(adapters._new_fcurve(target, new, f"{path}.rotation_quaternion", k, names[i]),
                               frames, quats[:, i, k])  # fmt: skip
        if np.abs(basis[:, i, :3, 3]).max() > 1e-7:
            for k in range(3):
                adapters._set_keys(adapters._new_fcurve(target, new, f"{path}.location", k, names[i]),
                                   frames, basis[:, i, k, 3])  # fmt: skip
    target["mocap_retargeted_from"] = source.name
    target["mocap_name_map"] = str(solved["map_name"])
    # which source segment each driven bone follows: [bone, joint, tip joint or ""] (direction_errors)
    target["mocap_segments"] = json.dumps(
        [
            [names[b], rig.names[j], rig.names[k] if k >= 0 else ""]
            for b, (j, k) in enumerate(solved["segments"])
            if j >= 0
        ]
    )
    if report is not None:
        report(
            {"INFO"},
            f"{target.name}: {len(driven)} bones follow {source.name} over {rig.n_frames} "
            f"frames (name map {solved['map_name']})",
        )
    return new


def direction_errors(context: bpy.types.Context, source: bpy.types.Object, target: bpy.types.Object,
                     frames) -> dict[str, np.ndarray]:  # fmt: skip
    """Degrees between each driven target bone and its source segment on scene ``frames``, as Blender
    shows them (world head-to-tail of the pose bones), after :func:`apply_motion` on this pair.

    A source segment runs from the joint that drives the bone to the joint that drives the bone's
    next driven descendant, or along the joint's own bone for end bones.
    """
    if "mocap_segments" not in target:
        raise ValueError(f"{target.name} has no motion applied by Apply Motion to Rig")
    segments = json.loads(target["mocap_segments"])
    out = {bone: np.empty(len(frames)) for bone, _, _ in segments}
    mt, ms = target.matrix_world, source.matrix_world
    for i, f in enumerate(frames):
        context.scene.frame_set(int(f))
        for bone, joint, tip in segments:
            pb = target.pose.bones[bone]
            d_t = np.array(mt @ pb.tail) - np.array(mt @ pb.head)
            sj = source.pose.bones[joint]
            end = source.pose.bones[tip].head if tip else sj.tail
            d_s = np.array(ms @ end) - np.array(ms @ sj.head)
            sin = np.linalg.norm(np.cross(d_t, d_s))
            out[bone][i] = np.degrees(np.arctan2(sin, float(d_t @ d_s)))
    return out
