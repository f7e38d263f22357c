"""The subject body in Blender: a rigged, skinned mesh from the shape space, reshaped by features.

The shape space (``shape_space.npz``, :mod:`pipeline.body.shape_space`) gives the vertices of a body
from the features ``(height, weight, muscle, gender, shape)`` (eq. 4.3.2.1, ``p = M f``) and its joint
centres (joint helper means). Here they become a mesh (body proper, quads, MakeHuman UVs) with one
vertex group per bone of the tracking skeleton (the joints of a tracked ``motion.bvh``), deformed by an
armature whose bones sit on the subject's joints. Reshaping moves both the vertices and the rest
bones. The arrays come from the pipeline in-process when it imports inside Blender, else from the
preferences' Pipeline Python (:mod:`..rigdata`'s worker).

A subject folder (``subject.json`` with ``features``) is loaded the same way with its features.
"""

from __future__ import annotations

import json
import os

import bpy
import numpy as np

SUBJECT_TAG = "mocap_subject"  # custom property on the subject's mesh and armature
_SPACES: dict[str, object] = {}  # shape spaces by path, loaded once per session


def load_space(path: str = ""):
    """The shape space at ``path`` (``""``: the pipeline's cached default), memoised."""
    from pipeline.body import shape_space

    key = bpy.path.abspath(path) if path else str(shape_space.default_path())
    if key not in _SPACES:
        _SPACES[key] = shape_space.load(key)
    return _SPACES[key]


def forget_space(path: str = "") -> None:
    """Drop a memoised shape space (after it was rebuilt)."""
    from pipeline.body import shape_space

    _SPACES.pop(bpy.path.abspath(path) if path else str(shape_space.default_path()), None)


def describe_space(space) -> str:
    """One line: components, variance explained and the features' ranges of a shape space."""
    from .. import rigdata

    return rigdata.describe_space(space)


def _worker_python(context: bpy.types.Context) -> str:
    from .. import backend, preferences

    prefs = preferences.get_preferences(context)
    return backend.pipeline_python(prefs.python_path if prefs else "")


def describe(context: bpy.types.Context, path: str = "") -> str:
    """:func:`describe_space` of the shape space at ``path``, in-process or by the Pipeline Python."""
    from .. import backend

    if backend.pipeline_in_process():
        forget_space(path)
        return describe_space(load_space(path))
    return backend.run_worker(_worker_python(context), ["describe-space", _space_path(path)]).strip()


def _space_path(path: str) -> str:
    """``path`` made absolute; "" stays "" (the worker then takes the pipeline's default)."""
    return bpy.path.abspath(path) if path else ""


def subject_body(context: bpy.types.Context, path: str, features: dict[str, float]) -> dict[str, np.ndarray]:
    """The subject of ``features`` from the shape space at ``path`` as rig arrays
    (:func:`..rigdata.space_subject`), in-process when the pipeline imports here, else computed by
    the preferences' Pipeline Python (as the Track operator's jobs are)."""
    from .. import backend, preferences, rigdata

    if backend.pipeline_in_process():
        return rigdata.space_subject(load_space(path), features)
    out = os.path.join(preferences.cache_folder(context, "subjects"), "space_subject.npz")
    backend.run_worker(_worker_python(context), ["space-subject", _space_path(path), out,
                                                 "--features", json.dumps(features)])
    return rigdata.load_arrays(out)


def features_of(settings) -> dict[str, float]:
    return {"height": settings.height, "weight": settings.weight, "muscle": settings.muscle,
            "gender": settings.gender, "shape": settings.shape}


def body_from_features(space, features: dict[str, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices (V, 3), bone heads (B, 3), bone tails (B, 3)) in metres, feet on the floor."""
    from pipeline.body.measure import on_floor

    f = space.feature_vector(features)
    f[:-1] = np.clip(f[:-1], space.feature_low, space.feature_high)  # stay inside the population
    verts = on_floor(space.vertices(space.weights_from_features(f)), space.n_body_vertices)
    heads, tails = space.joints.ends(verts)
    return verts, heads, tails


def subject_objects(context: bpy.types.Context) -> tuple[bpy.types.Object | None, bpy.types.Object | None]:
    """(mesh, armature) of the scene's Mocap subject, or None."""
    mesh = next((o for o in context.scene.objects if o.type == "MESH" and o.get(SUBJECT_TAG)), None)
    arm = next((o for o in context.scene.objects if o.type == "ARMATURE" and o.get(SUBJECT_TAG)), None)
    return mesh, arm


def remove_subject(context: bpy.types.Context) -> None:
    """Delete the scene's current subject (mesh and armature), before loading another."""
    for ob in subject_objects(context):
        if ob is not None:
            bpy.data.objects.remove(ob, do_unlink=True)


def select_subject_mesh(context: bpy.types.Context) -> bpy.types.Object | None:
    """Select the subject mesh (so an imported motion drives it); returns it."""
    mesh, _ = subject_objects(context)
    if mesh is not None:
        for o in context.selected_objects:
            o.select_set(False)
        mesh.select_set(True)
        context.view_layer.objects.active = mesh
    return mesh


def build_rigged_mesh(
    context: bpy.types.Context,
    name: str,
    vertices: np.ndarray,
    faces: np.ndarray,
    bone_names,
    parents: np.ndarray,
    heads: np.ndarray,
    tails: np.ndarray,
    weights: np.ndarray,
    rolls: np.ndarray | None = None,
    uvs: np.ndarray | None = None,
    face_uvs: np.ndarray | None = None,
) -> tuple[bpy.types.Object, bpy.types.Object]:
    """A mesh (metres, Z up) deformed by a new armature: one vertex group per bone from ``weights``.

    Parameters
    ----------
    vertices : (V, 3); faces : (F, k) vertex indices (quads or triangles).
    bone_names : B names; parents : (B,) int, -1 for roots, parents first.
    heads, tails : (B, 3) rest bone ends; rolls : (B,) radians or None.
    weights : (V, B) skin weights. uvs : (T, 2) and face_uvs : (F, k), optional UV map.
    """
    from ..adapters import ensure_object_mode

    ensure_object_mode(context)
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(np.asarray(vertices, dtype=np.float64).tolist(), [], np.asarray(faces).tolist())
    if uvs is not None and face_uvs is not None:
        uv = mesh.uv_layers.new(name="UVMap")
        loop_uvs = np.asarray(uvs)[np.asarray(face_uvs).reshape(-1)]
        uv.data.foreach_set("uv", loop_uvs.astype(np.float32).ravel())
    mesh.update()
    mesh_ob = bpy.data.objects.new(name, mesh)
    arm = bpy.data.armatures.new(name + "Rig")
    arm_ob = bpy.data.objects.new(name + "Rig", arm)
    coll = context.collection or context.scene.collection
    coll.objects.link(arm_ob)
    coll.objects.link(mesh_ob)
    context.view_layer.objects.active = arm_ob
    bpy.ops.object.mode_set(mode="EDIT")
    ebs = []
    for b, bname in enumerate(bone_names):
        eb = arm.edit_bones.new(bname)
        eb.head, eb.tail = heads[b].tolist(), tails[b].tolist()
        if np.linalg.norm(tails[b] - heads[b]) < 1e-3:
            eb.tail = (heads[b] + np.array([0.0, 0.0, 0.02])).tolist()
        eb.roll = float(rolls[b]) if rolls is not None else 0.0
        if parents[b] >= 0:
            eb.parent = ebs[parents[b]]
        ebs.append(eb)
    bpy.ops.object.mode_set(mode="OBJECT")
    weights = np.asarray(weights, dtype=np.float64)
    for k, bname in enumerate(bone_names):
        w = weights[:, k]
        idx = np.nonzero(w > 0)[0]
        if len(idx):
            g = mesh_ob.vertex_groups.new(name=bname)
            for value in np.unique(w[idx]):  # one call per distinct weight
                g.add(idx[w[idx] == value].tolist(), float(value), "REPLACE")
    mod = mesh_ob.modifiers.new("Armature", "ARMATURE")
    mod.object = arm_ob
    mesh_ob.parent = arm_ob
    mesh_ob[SUBJECT_TAG] = arm_ob[SUBJECT_TAG] = True
    return mesh_ob, arm_ob


def build_subject(context: bpy.types.Context, path: str, features: dict[str, float],
                  name: str = "Subject") -> tuple[bpy.types.Object, bpy.types.Object]:
    """A new rigged subject from the shape space at ``path``: the tracking skeleton's bones on its
    joints, its skin weights (every bone of a tracked ``motion.bvh`` has one)."""
    return _build_from_arrays(context, subject_body(context, path, features), name)


def _build_from_arrays(context: bpy.types.Context, arrays: dict[str, np.ndarray],
                       name: str) -> tuple[bpy.types.Object, bpy.types.Object]:
    from .. import rigdata

    names, parents, heads, tails, weights = rigdata.tracking_bones(
        [str(n) for n in arrays["joint_names"]], arrays["parents"], arrays["positions"], arrays["weights"])
    return build_rigged_mesh(context, name, arrays["vertices"], arrays["faces"], names, parents,
                             heads, tails, weights, uvs=arrays["uvs"], face_uvs=arrays["face_uvs"])


def load_subject_folder(context: bpy.types.Context, folder: str,
                        name: str = "Subject") -> tuple[bpy.types.Object, bpy.types.Object]:
    """A subject folder (``mocap subject make`` / ``mocap init``) as a rigged, skinned mesh whose bones
    are the tracking skeleton's joints, so a tracked ``motion.bvh`` drives every vertex."""
    from .. import backend, preferences, rigdata

    folder = bpy.path.abspath(folder)
    if not os.path.isfile(os.path.join(folder, "subject.json")):
        raise FileNotFoundError(f"{folder}: no subject.json here (run 'mocap subject make' or Fit "
                                "Automatically)")
    if backend.pipeline_in_process():
        arrays = rigdata.read_subject(folder)
    else:
        prefs = preferences.get_preferences(context)
        python = backend.pipeline_python(prefs.python_path if prefs else "")
        out = os.path.join(preferences.cache_folder(context, "subjects"), "subject.npz")
        backend.run_worker(python, ["read-subject", folder, out])
        arrays = rigdata.load_arrays(out)
    mesh_ob, arm_ob = _build_from_arrays(context, arrays, name)
    texture = subject_texture(context, folder)
    if texture:
        mesh_ob.data.materials.append(textured_material(name + "Skin", texture))
    return mesh_ob, arm_ob


def subject_texture(context: bpy.types.Context, folder: str) -> str:
    """The subject's texture on the full mesh's UVs (``texture_full.png``, made from the proxy-atlas
    ``texture.png`` when needed, :func:`..rigdata.full_mesh_texture`); "" when there is none. A folder
    without a proxy has no proxy atlas: its ``texture.png`` is taken as on the mesh's UVs."""
    from .. import backend, preferences, rigdata

    atlas = os.path.join(folder, "texture.png")
    if not os.path.isfile(atlas):
        full = os.path.join(folder, rigdata.FULL_TEXTURE)
        return full if os.path.isfile(full) else ""
    if not os.path.isfile(os.path.join(folder, "proxy.npz")):
        return atlas  # no proxy, so no proxy atlas: the texture is on the mesh's own UVs
    if backend.pipeline_in_process():
        return rigdata.full_mesh_texture(folder)
    prefs = preferences.get_preferences(context)
    python = backend.pipeline_python(prefs.python_path if prefs else "")
    backend.run_worker(python, ["full-texture", folder])
    return os.path.join(folder, rigdata.FULL_TEXTURE)


def textured_material(name: str, image_path: str) -> bpy.types.Material:
    """A material showing ``image_path`` through the mesh's UV map (the subject's blended texture)."""
    mat = bpy.data.materials.new(name)
    if not mat.node_tree:  # Blender < 5 makes node trees on request only
        mat.use_nodes = True
    nodes = mat.node_tree.nodes
    bsdf = next(n for n in nodes if n.type == "BSDF_PRINCIPLED")
    tex = nodes.new("ShaderNodeTexImage")
    tex.image = bpy.data.images.load(image_path, check_existing=True)
    mat.node_tree.links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    return mat


def reshape(context: bpy.types.Context, path: str, features: dict[str, float]) -> bool:
    """Move the subject mesh's vertices (and its rest bones) to the body of ``features`` from the
    shape space at ``path``; False when the scene's subject is not a body of that space."""
    from .. import rigdata

    mesh_ob, arm_ob = subject_objects(context)
    if mesh_ob is None:
        return False
    arrays = subject_body(context, path, features)
    verts = np.asarray(arrays["vertices"])
    if len(mesh_ob.data.vertices) != len(verts):
        return False
    mesh_ob.data.vertices.foreach_set("co", verts.astype(np.float32).ravel())
    mesh_ob.data.update()
    if arm_ob is not None and context.mode == "OBJECT":
        names, _, heads, tails, _ = rigdata.tracking_bones(
            [str(n) for n in arrays["joint_names"]], arrays["parents"], arrays["positions"],
            arrays["weights"][:1])
        active = context.view_layer.objects.active
        context.view_layer.objects.active = arm_ob
        bpy.ops.object.mode_set(mode="EDIT")
        for b, bname in enumerate(names):
            eb = arm_ob.data.edit_bones.get(bname)
            if eb is not None:
                eb.head, eb.tail = heads[b].tolist(), tails[b].tolist()
        bpy.ops.object.mode_set(mode="OBJECT")
        context.view_layer.objects.active = active
    return True


def read_subject_features(subject_dir: str) -> dict[str, float]:
    """The ``features`` of ``SUBJECT/subject.json``."""
    path = os.path.join(bpy.path.abspath(subject_dir), "subject.json")
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no subject here (run 'mocap subject make' or Fit Automatically)")
    with open(path, encoding="utf-8") as fh:
        data = json.load(fh)
    feats = data.get("features")
    if not isinstance(feats, dict):
        raise ValueError(f"{path}: no 'features' table")
    return {k: float(v) for k, v in feats.items()}
