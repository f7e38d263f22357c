"""A subject's body from intuitive features: mesh, joint centres, bone lengths, skin weights, boxes.

Thesis 4.3.2.1: the features ``f = (height, weight, muscle, gender, shape, 1)`` give PCA weights
``p = M f``; the body is ``mean + sum_k p_k c_k`` on the floor. Because the regression is a
least-squares fit, the measured height / weight / shape of that body differ slightly from the request;
:func:`make_subject` corrects the request by the measured residual a few times (fixed-point iteration
on ``f``), so the measured standing height lands within millimetres of the request.

Conventions: world frame, metres, Z up, floor at z = 0, the body faces -Y (its left is +X), rest
pose = MakeHuman's A-pose. Joints follow :mod:`pipeline.body.skeleton` (CMU MotionBuilder names);
a joint's position is the head of the ``cmu_mb`` bone of that name, placed by the rig's helper
vertices (CUBE = mean of a joint cube's vertices).

Folder layout written by :func:`save_subject`::

    SUBJECT/subject.json   features (requested and measured), PCA weights, joints, bone lengths, boxes
    SUBJECT/mesh.npz       vertices, faces, UVs, skin weights (per skeleton joint and per rig bone)
    SUBJECT/mesh.obj       rest pose, metres, Z up, for anyone to inspect
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.body import measure
from pipeline.body import shape_space as ss
from pipeline.body.mesh import BodyMesh, top_k_weights
from pipeline.body.proxy import load_proxy
from pipeline.body.segments import BONE_TO_JOINT, END_SITES, SEGMENT_BONES, SEGMENT_JOINT
from pipeline.body.skeleton import load_skeleton
from pipeline.core.atomic import atomic_save, atomic_write
from pipeline.core.errors import InputError, MissingInputError

log = logging.getLogger(__name__)

SUBJECT_FORMAT = 1
ITERATED = ("height", "weight", "shape")  # measured features the request is corrected for


def parse_features(text: str) -> dict[str, float]:
    """``"height=1.80,weight=70,gender=1"`` -> dict; unknown names and bad numbers raise InputError."""
    out: dict[str, float] = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep:
            raise InputError(f"expected name=value, got {item!r}", field="--features")
        if name not in ss.FEATURES:
            raise InputError(
                f"unknown feature {name!r} (known: {', '.join(ss.FEATURES)})", field="--features"
            )
        try:
            out[name] = float(value)
        except ValueError:
            raise InputError(f"{value!r} is not a number", field=name) from None
    return out


def feature_ranges(space: ss.ShapeSpace) -> dict[str, tuple[float, float]]:
    """Allowed range of every feature: the span of the synthesised population."""
    return {
        n: (float(lo), float(hi))
        for n, lo, hi in zip(ss.FEATURES, space.feature_low, space.feature_high, strict=True)
    }


def check_features(space: ss.ShapeSpace, features: dict[str, float]) -> dict[str, float]:
    """Raise InputError naming the allowed range when a feature is unknown or out of range."""
    ranges = feature_ranges(space)
    for name, value in features.items():
        if name not in ranges:
            raise InputError(f"unknown feature {name!r} (known: {', '.join(ss.FEATURES)})", field="features")
        lo, hi = ranges[name]
        if not (np.isfinite(value) and lo - 1e-9 <= value <= hi + 1e-9):
            unit = ss.FEATURE_UNITS[name]
            raise InputError(
                f"{value!r} is outside the allowed range [{lo:.2f}, {hi:.2f}] ({unit})", field=name
            )
    return features


@dataclass(frozen=True, eq=False)
class Subject:
    """One subject's body in the rest pose (see the module docstring for the conventions).

    Attributes
    ----------
    features : the requested features (missing ones filled with the population mean).
    measured : measured features of the mesh (height, weight, volume, chest, waist, hip, shape).
    pca_weights : (K,) PCA weights of the body.
    vertices : (V, 3) float64 body-surface vertices, metres.
    faces : (F, 4) int quads; face_uvs : (F, 4) int; uvs : (T, 2) MakeHuman's UVs.
    bone_names : (B,) cmu_mb bones; bone_heads, bone_tails : (B, 3) metres.
    joint_names : (J,) skeleton joints; joint_positions : (J, 3) metres (rest heads).
    rig_weights : (V, B) skin weights per rig bone; joint_weights : (V, J) grouped onto skeleton joints.
    segments : (V,) int index into ``segment_names`` of each vertex's dominant segment.
    segment_names : tracked segments (:data:`SEGMENT_BONES`).
    extra : in-memory extras (``proxy_binding`` from the shape space); not written to subject.json.
    """

    features: dict
    measured: dict
    pca_weights: np.ndarray
    vertices: np.ndarray
    faces: np.ndarray
    face_uvs: np.ndarray
    uvs: np.ndarray
    bone_names: tuple[str, ...]
    bone_parents: np.ndarray
    bone_rolls: np.ndarray
    bone_heads: np.ndarray
    bone_tails: np.ndarray
    joint_names: tuple[str, ...]
    joint_positions: np.ndarray
    rig_weights: np.ndarray
    joint_weights: np.ndarray
    segments: np.ndarray
    segment_names: tuple[str, ...] = tuple(SEGMENT_BONES)
    extra: dict = field(default_factory=dict)

    @property
    def triangles(self) -> np.ndarray:
        """(2F, 3) triangles of the quads."""
        return measure.quads_to_triangles(self.faces)

    def bone_lengths(self) -> dict[str, float]:
        """Length of each skeleton bone (joint to parent), metres."""
        sk = self.skeleton(load_skeleton())
        return {n: float(x) for n, x in zip(sk.joint_names, sk.bone_lengths, strict=True)}

    def skeleton(self, skeleton=None):
        """The 25-DOF skeleton with this subject's proportions (``BodySkeleton.with_rest_positions``)."""
        sk = skeleton if skeleton is not None else load_skeleton()
        pos = np.array(sk.rest_positions)
        names = list(self.joint_names)
        for j, name in enumerate(sk.joint_names):
            if name in names:
                pos[j] = self.joint_positions[names.index(name)]
        return sk.with_rest_positions(pos)

    def skin_weights_for(self, skeleton) -> np.ndarray:
        """Skin weights (V, J) over ``skeleton``'s joints (a joint it lacks passes to its ancestor)."""
        out = np.zeros((self.vertices.shape[0], skeleton.n_joints))
        for j, name in enumerate(self.joint_names):
            target = name
            while target not in skeleton.joint_names:
                parent = _SKELETON_PARENT.get(target)
                if parent is None:
                    raise InputError(f"skeleton has no joint for {name!r}", field="skeleton")
                target = parent
            out[:, skeleton.joint_names.index(target)] += self.joint_weights[:, j]
        return out

    def segment_boxes(self, skeleton=None) -> dict[str, dict]:
        """Per segment: rest-pose world AABB and the box in the segment joint's rest frame (metres)."""
        sk = self.skeleton(skeleton)
        out = {}
        for s, name in enumerate(self.segment_names):
            v = self.vertices[self.segments == s]
            if not len(v):
                continue
            j = sk.joint_names.index(SEGMENT_JOINT[name])
            local = (v - sk.rest_positions[j]) @ sk.rest_rotations[j]
            out[name] = {
                "joint": SEGMENT_JOINT[name],
                "vertices": int(len(v)),
                "world_min": v.min(0).tolist(),
                "world_max": v.max(0).tolist(),
                "local_min": local.min(0).tolist(),
                "local_max": local.max(0).tolist(),
            }
        return out


_SKELETON_PARENT = {
    "Spine": "Hips",
    "Spine1": "Spine",
    "LeftShoulder": "Spine1",
    "RightShoulder": "Spine1",
    "LeftToeBase": "LeftFoot",
    "RightToeBase": "RightFoot",
    "Neck": "Spine1",
}


def joint_table(
    bone_names: tuple[str, ...],
    heads: np.ndarray,
    tails: np.ndarray,
) -> tuple[tuple[str, ...], np.ndarray]:
    """Skeleton joint positions from rig bone ends: heads of same-named bones, tails for end sites."""
    names: list[str] = []
    pos: list[np.ndarray] = []
    for b, name in enumerate(bone_names):
        if name in set(BONE_TO_JOINT.values()):
            names.append(name)
            pos.append(heads[b])
    for end, bone in END_SITES.items():
        if bone in bone_names:
            names.append(end)
            pos.append(tails[bone_names.index(bone)])
    return tuple(names), np.asarray(pos)


def _group_weights(rig_weights: np.ndarray, bone_names: tuple[str, ...], joint_names: tuple[str, ...]):
    jw = np.zeros((rig_weights.shape[0], len(joint_names)))
    seg = np.zeros((rig_weights.shape[0], len(SEGMENT_BONES)))
    seg_of = {b: i for i, bones in enumerate(SEGMENT_BONES.values()) for b in bones}
    for b, name in enumerate(bone_names):
        jw[:, joint_names.index(BONE_TO_JOINT[name])] += rig_weights[:, b]
        seg[:, seg_of[name]] += rig_weights[:, b]
    return jw, np.argmax(seg, axis=1)


def body_from_weights(space: ss.ShapeSpace, weights: np.ndarray):
    """Vertices on the floor (V_all, 3) and measured features of PCA weights (K,)."""
    v = measure.on_floor(space.vertices(weights), space.n_body_vertices)
    m = {k: float(x[0]) for k, x in space.measure(v[None]).items()}
    return v, m


def make_subject(
    space: ss.ShapeSpace,
    features: dict[str, float] | None = None,
    *,
    iterations: int = 6,
    tolerance: float = 5e-4,
) -> Subject:
    """Subject body from features (thesis 4.3.2.1), with the measured height/weight/shape corrected.

    Parameters
    ----------
    space : the shape space (:func:`pipeline.body.shape_space.load`).
    features : any of ``height`` (m), ``weight`` (kg), ``muscle`` (0..1), ``gender`` (0 female ..
        1 male), ``shape`` (waist/hip ratio); missing ones take the population mean.
    iterations : corrections of the request by the measured residual (0 = plain ``p = M f``).
    tolerance : stop when the height residual is below this (metres).
    """
    features = check_features(space, dict(features or {}))
    target = space.feature_vector(features)
    f = target.copy()
    iters = [ss.FEATURES.index(k) for k in ITERATED]
    p = space.weights_from_features(f)
    verts, meas = body_from_weights(space, p)
    for _ in range(iterations):
        resid = np.array([target[i] - meas[ss.FEATURES[i]] for i in iters])
        if abs(resid[0]) < tolerance and abs(resid[1]) < 0.05 and abs(resid[2]) < 1e-3:
            break
        f[iters] += resid
        p = space.weights_from_features(f)
        verts, meas = body_from_weights(space, p)
    nb = space.n_body_vertices
    heads, tails = space.joints.ends(verts)
    bones = space.joints.bone_names
    jnames, jpos = joint_table(bones, heads, tails)
    jw, seg = _group_weights(space.skin_weights, bones, jnames)
    requested = {n: float(target[i]) for i, n in enumerate(ss.FEATURES)}
    return Subject(
        features=requested,
        measured=meas,
        pca_weights=p,
        vertices=verts[:nb],
        faces=space.faces,
        face_uvs=space.face_uvs,
        uvs=space.uvs,
        bone_names=bones,
        bone_parents=space.joints.parents,
        bone_rolls=space.joints.rolls,
        bone_heads=heads,
        bone_tails=tails,
        joint_names=jnames,
        joint_positions=jpos,
        rig_weights=space.skin_weights,
        joint_weights=jw,
        segments=seg,
        extra={"proxy_binding": space.proxy},
    )


# --------------------------------------------------------------------------------------------------
# Files


def write_obj(
    path: str | os.PathLike,
    vertices: np.ndarray,
    faces: np.ndarray,
    uvs: np.ndarray | None = None,
    face_uvs: np.ndarray | None = None,
    comment: str = "",
) -> None:
    """Write a Wavefront OBJ (metres, Z up as stored; 1-based indices) atomically."""
    with atomic_write(path, "w") as f:
        if comment:
            f.write(f"# {comment}\n")
        f.write("".join(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in vertices))
        if uvs is not None and face_uvs is not None:
            f.write("".join(f"vt {u:.6f} {v:.6f}\n" for u, v in uvs))
            for fv, ft in zip(faces + 1, face_uvs + 1, strict=True):
                f.write("f " + " ".join(f"{a}/{b}" for a, b in zip(fv, ft, strict=True)) + "\n")
        else:
            f.write("".join("f " + " ".join(str(a) for a in fv) + "\n" for fv in faces + 1))


def save_subject(subject: Subject, folder: str | os.PathLike, *, skeleton=None) -> Path:
    """Write ``subject.json``, ``mesh.npz`` and ``mesh.obj`` into ``folder`` (each atomically)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    sk = subject.skeleton(skeleton)
    atomic_save(
        folder / "mesh.npz",
        lambda f: np.savez_compressed(
            f,
            vertices=subject.vertices,
            faces=subject.faces.astype(np.int32),
            face_uvs=subject.face_uvs.astype(np.int32),
            uvs=subject.uvs,
            bone_names=np.asarray(subject.bone_names),
            bone_parents=subject.bone_parents,
            bone_rolls=subject.bone_rolls,
            bone_heads=subject.bone_heads,
            bone_tails=subject.bone_tails,
            joint_names=np.asarray(subject.joint_names),
            joint_positions=subject.joint_positions,
            rig_weights=subject.rig_weights.astype(np.float32),
            joint_weights=subject.joint_weights.astype(np.float32),
            segments=subject.segments.astype(np.int16),
            segment_names=np.asarray(subject.segment_names),
            pca_weights=subject.pca_weights,
        ),
    )
    write_obj(
        folder / "mesh.obj",
        subject.vertices,
        subject.faces,
        subject.uvs,
        subject.face_uvs,
        comment="mocap subject, rest pose, metres, Z up",
    )
    doc = {
        "format": SUBJECT_FORMAT,
        "features": subject.features,
        "measured": subject.measured,
        "pca_weights": [float(x) for x in subject.pca_weights],
        "joints": {
            n: [float(c) for c in p]
            for n, p in zip(subject.joint_names, subject.joint_positions, strict=True)
        },
        "skeleton_rest_positions": {
            n: [float(c) for c in p] for n, p in zip(sk.joint_names, sk.rest_positions, strict=True)
        },
        "bone_lengths": {n: float(x) for n, x in zip(sk.joint_names, sk.bone_lengths, strict=True)},
        "segment_boxes": subject.segment_boxes(skeleton),
        "initial_pose": [0.0] * sk.n_dofs,
        "units": {"length": "m", "weight": "kg", "up": "+Z", "forward": "-Y"},
    }
    with atomic_write(folder / "subject.json", "w") as f:
        json.dump(doc, f, indent=1)
    return folder


def load_subject(folder: str | os.PathLike) -> Subject:
    """Read a subject folder written by :func:`save_subject`."""
    folder = Path(folder)
    mesh_path, json_path = folder / "mesh.npz", folder / "subject.json"
    for p in (mesh_path, json_path):
        if not p.is_file():
            raise MissingInputError("not a subject folder; make one with `mocap subject make`", path=p)
    try:
        doc = json.loads(json_path.read_text(encoding="utf-8"))
        z = np.load(mesh_path, allow_pickle=False)
        return Subject(
            features=doc["features"],
            measured=doc["measured"],
            pca_weights=z["pca_weights"],
            vertices=z["vertices"],
            faces=z["faces"].astype(np.int64),
            face_uvs=z["face_uvs"].astype(np.int64),
            uvs=z["uvs"],
            bone_names=tuple(str(s) for s in z["bone_names"]),
            bone_parents=z["bone_parents"],
            bone_rolls=z["bone_rolls"],
            bone_heads=z["bone_heads"],
            bone_tails=z["bone_tails"],
            joint_names=tuple(str(s) for s in z["joint_names"]),
            joint_positions=z["joint_positions"],
            rig_weights=z["rig_weights"].astype(np.float64),
            joint_weights=z["joint_weights"].astype(np.float64),
            segments=z["segments"].astype(np.int64),
            segment_names=tuple(str(s) for s in z["segment_names"]),
        )
    except (KeyError, ValueError, OSError) as exc:
        raise InputError(f"unreadable subject ({exc})", path=folder) from None


# --------------------------------------------------------------------------------------------------
# Skinnable meshes (pipeline.body.mesh.BodyMesh) and the one-call loader


def split_uv_seams(faces: np.ndarray, face_uvs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Duplicate vertices along UV seams: (source vertex (Vs,), source uv (Vs,), faces (F, n) into Vs)."""
    pairs = np.stack([np.asarray(faces).ravel(), np.asarray(face_uvs).ravel()], axis=1)
    uniq, inverse = np.unique(pairs, axis=0, return_inverse=True)
    return uniq[:, 0], uniq[:, 1], inverse.reshape(np.shape(faces))


def subject_body_mesh(subject: Subject, *, uvs: bool = False, k: int = 4):
    """The full mesh as a :class:`pipeline.body.mesh.BodyMesh` (triangles, top-``k`` weights).

    With ``uvs=True`` vertices are split along MakeHuman's UV seams so every vertex has one UV.
    """
    faces, verts, weights, parts, uv = (
        subject.faces,
        subject.vertices,
        subject.joint_weights,
        subject.segments,
        None,
    )
    if uvs:
        src, src_uv, faces = split_uv_seams(subject.faces, subject.face_uvs)
        verts, weights, parts, uv = verts[src], weights[src], parts[src], subject.uvs[src_uv]
    idx, w = top_k_weights(weights, k)
    return BodyMesh(
        vertices=verts,
        faces=measure.quads_to_triangles(faces),
        skin_indices=idx,
        skin_weights=w,
        vertex_parts=parts,
        part_names=subject.segment_names,
        joint_names=subject.joint_names,
        uvs=uv,
        name="subject",
    )


def load_tracking_body(folder: str | os.PathLike, *, full: bool = False, skeleton=None, k: int = 4):
    """A subject's skinnable mesh and skeleton: ``(BodyMesh, BodySkeleton)``.

    The proxy (``proxy.npz``, about 2.5k triangles, xatlas UVs) by default, the full mesh with
    ``full=True``; the skeleton is ``skeleton`` (default: the shipped 25-DOF one) with the subject's
    rest joint positions. Posed vertices for poses ``(N, D)``:
    ``pipeline.body.skinning.skin_mesh(mesh, poses, skeleton) -> (N, V, 3)``.
    """
    subject = load_subject(folder)
    sk = subject.skeleton(skeleton)
    if full:
        return subject_body_mesh(subject, uvs=True, k=k), sk
    return load_proxy(folder).body_mesh(k=k), sk
