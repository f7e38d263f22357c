"""A simple articulated test body: closed capsules along the bones, rigidly skinned.

``capsule_body(skeleton)`` builds a :class:`~pipeline.body.mesh.BodyMesh` of 19 parts (pelvis,
abdomen, chest, neck, head, shoulders, upper arms, forearms, hands, thighs, calves, feet), each a
closed capsule: a tapered tube with elliptic cross-section between two hemispherical (elliptic)
caps. Every part is rigidly bound (weight 1) to the joint whose bone it covers, so skinning it with
:func:`pipeline.body.skinning.skin_mesh` moves each capsule rigidly and neighbouring capsules
overlap at the joints. About 2.7k triangles with the defaults; every part is a closed, consistently
oriented genus-0 surface (faces counter-clockwise seen from outside).

It stands in for the MakeHuman proxy in renderer and likelihood tests; radii are for a ~1.75 m
person and scale with the skeleton's height.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from pipeline.body.mesh import BodyMesh
from pipeline.body.skeleton import BodySkeleton
from pipeline.core.errors import InputError

REFERENCE_HEIGHT = 1.75  # metres: the radii below are for this stature


@dataclass(frozen=True)
class CapsulePart:
    """One capsule of the test body.

    Attributes
    ----------
    name : part name (``BodyMesh.part_names``).
    joint : the joint it is skinned to.
    start, end : joints whose rest positions are the capsule's axis end points.
    radius_start, radius_end : tube radius at the two ends, metres (for a 1.75 m person).
    width : scale of the cross-section across the body (the axis perpendicular to the bone and to
        the depth axis), 1 = circular.
    start_offset, end_offset : added to the end points, metres, world rest frame.
    inset_end : pull the end point in by ``radius_end`` so the cap ends at ``end`` (tips: head
        top, finger tips, toes).
    """

    name: str
    joint: str
    start: str
    end: str
    radius_start: float
    radius_end: float
    width: float = 1.0
    start_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    end_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inset_end: bool = False


DEFAULT_PARTS: tuple[CapsulePart, ...] = (
    CapsulePart("pelvis", "Hips", "Hips", "Spine", 0.115, 0.11, width=1.4),
    CapsulePart("abdomen", "Spine", "Spine", "Spine1", 0.105, 0.11, width=1.35),
    CapsulePart("chest", "Spine1", "Spine1", "Neck", 0.115, 0.11, width=1.45, inset_end=True),
    CapsulePart("neck", "Neck", "Neck", "Head", 0.055, 0.05),
    CapsulePart(
        "head",
        "Head",
        "Head",
        "HeadEnd",
        0.085,
        0.09,
        width=0.9,
        start_offset=(0.0, -0.015, 0.0),
        inset_end=True,
    ),
    CapsulePart("l_shoulder", "LeftShoulder", "LeftShoulder", "LeftArm", 0.05, 0.055),
    CapsulePart("r_shoulder", "RightShoulder", "RightShoulder", "RightArm", 0.05, 0.055),
    CapsulePart("l_upper_arm", "LeftArm", "LeftArm", "LeftForeArm", 0.05, 0.042),
    CapsulePart("r_upper_arm", "RightArm", "RightArm", "RightForeArm", 0.05, 0.042),
    CapsulePart("l_forearm", "LeftForeArm", "LeftForeArm", "LeftHand", 0.04, 0.03),
    CapsulePart("r_forearm", "RightForeArm", "RightForeArm", "RightHand", 0.04, 0.03),
    CapsulePart("l_hand", "LeftHand", "LeftHand", "LeftHandEnd", 0.03, 0.025, width=0.6, inset_end=True),
    CapsulePart("r_hand", "RightHand", "RightHand", "RightHandEnd", 0.03, 0.025, width=0.6, inset_end=True),
    CapsulePart("l_thigh", "LeftUpLeg", "LeftUpLeg", "LeftLeg", 0.085, 0.055),
    CapsulePart("r_thigh", "RightUpLeg", "RightUpLeg", "RightLeg", 0.085, 0.055),
    CapsulePart("l_calf", "LeftLeg", "LeftLeg", "LeftFoot", 0.055, 0.038),
    CapsulePart("r_calf", "RightLeg", "RightLeg", "RightFoot", 0.055, 0.038),
    CapsulePart(
        "l_foot",
        "LeftFoot",
        "LeftFoot",
        "LeftToeEnd",
        0.04,
        0.03,
        width=1.2,
        start_offset=(0.0, 0.03, -0.04),
        inset_end=True,
    ),
    CapsulePart(
        "r_foot",
        "RightFoot",
        "RightFoot",
        "RightToeEnd",
        0.04,
        0.03,
        width=1.2,
        start_offset=(0.0, 0.03, -0.04),
        inset_end=True,
    ),
)


def capsule_mesh(
    p0: np.ndarray,
    p1: np.ndarray,
    r0: float,
    r1: float,
    *,
    width: float = 1.0,
    segments: int = 12,
    cap_rings: int = 3,
    body_rings: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """A closed tapered capsule from ``p0`` to ``p1``.

    Parameters
    ----------
    p0, p1 : (3,) float64 axis end points (centres of the two caps), metres.
    r0, r1 : radii at ``p0`` and ``p1``, metres.
    width : cross-section scale along the "width" axis (see :class:`CapsulePart`).
    segments : vertices around each ring (>= 3).
    cap_rings : rings per cap, the equator included (>= 1).
    body_rings : extra rings along the tube between the two equators (>= 0).

    Returns
    -------
    vertices : (V, 3) float64 with ``V = segments * (2 cap_rings + body_rings) + 2``.
    faces : (F, 3) int32 with ``F = 2 segments (2 cap_rings + body_rings)``, counter-clockwise seen
        from outside.
    """
    if segments < 3 or cap_rings < 1 or body_rings < 0:
        raise InputError("need segments >= 3, cap_rings >= 1, body_rings >= 0", field="segments")
    p0 = np.asarray(p0, dtype=np.float64)
    p1 = np.asarray(p1, dtype=np.float64)
    axis = p1 - p0
    length = np.linalg.norm(axis)
    if length < 1e-9:
        raise InputError("capsule end points coincide", field="p1")
    u = axis / length
    # depth axis: world Y made perpendicular to the bone (world Z for bones along Y, e.g. feet)
    ref = np.array([0.0, 1.0, 0.0]) if abs(u[1]) < 0.8 else np.array([0.0, 0.0, 1.0])
    depth = ref - np.dot(ref, u) * u
    depth /= np.linalg.norm(depth)
    across = np.cross(depth, u)  # (across, depth, u) is right-handed
    phi = 2.0 * np.pi * np.arange(segments) / segments
    ring_dirs = width * np.cos(phi)[:, None] * across + np.sin(phi)[:, None] * depth  # (S, 3)

    rings = []  # (centre, radius scale of ring_dirs, along-axis offset)
    for i in range(cap_rings):  # start cap, from near the pole to the equator
        lat = -0.5 * np.pi + 0.5 * np.pi * (i + 1) / cap_rings
        rings.append(p0 + r0 * np.sin(lat) * u + 0.0 * u + np.cos(lat) * r0 * ring_dirs)
    for i in range(body_rings):
        t = (i + 1) / (body_rings + 1)
        rings.append(p0 + t * axis + ((1 - t) * r0 + t * r1) * ring_dirs)
    for i in range(cap_rings):  # end cap, from the equator towards the pole
        lat = 0.5 * np.pi * i / cap_rings
        rings.append(p1 + r1 * np.sin(lat) * u + np.cos(lat) * r1 * ring_dirs)
    S = segments
    R = len(rings)
    verts = np.concatenate([np.stack(rings).reshape(-1, 3), [p0 - r0 * u], [p1 + r1 * u]])
    south, north = R * S, R * S + 1
    faces = []
    j = np.arange(S)
    jn = (j + 1) % S
    # Ring vertices turn counter-clockwise seen from the +u end (across -> depth, and
    # across x depth = u). Seen from outside the tube, a quad (r, j) (r, j+1) (r+1, j+1) (r+1, j)
    # then runs counter-clockwise.
    for r in range(R - 1):
        a, b = r * S + j, r * S + jn
        c, d = (r + 1) * S + jn, (r + 1) * S + j
        faces.append(np.stack([a, b, c], axis=1))
        faces.append(np.stack([a, c, d], axis=1))
    faces.append(np.stack([np.full(S, south), jn, j], axis=1))  # start pole fan, seen from -u
    top = (R - 1) * S
    faces.append(np.stack([np.full(S, north), top + j, top + jn], axis=1))
    return verts, np.concatenate(faces).astype(np.int32)


def capsule_body(
    skeleton: BodySkeleton,
    radii: Mapping[str, float | tuple[float, float]] | None = None,
    *,
    segments: int = 12,
    cap_rings: int = 3,
    body_rings: int = 0,
    parts: tuple[CapsulePart, ...] = DEFAULT_PARTS,
) -> BodyMesh:
    """The capsule test body for a skeleton's rest pose.

    Parameters
    ----------
    skeleton : supplies the joint positions (any proportions: radii scale with its height).
    radii : optional overrides per part name, one radius or (start, end) radii in metres (used as
        given, not scaled).
    segments, cap_rings, body_rings : tessellation of each capsule (:func:`capsule_mesh`);
        the defaults give 19 x 144 = 2736 triangles.
    parts : the capsules to build (default :data:`DEFAULT_PARTS`).

    Returns
    -------
    :class:`~pipeline.body.mesh.BodyMesh` skinned to ``skeleton.joint_names`` with K = 1.
    """
    radii = dict(radii or {})
    unknown = set(radii) - {p.name for p in parts}
    if unknown:
        raise InputError(f"unknown part names {sorted(unknown)}", field="radii")
    pos = skeleton.rest_positions
    height = float(pos[:, 2].max() - min(0.0, pos[:, 2].min()))
    scale = height / REFERENCE_HEIGHT if height > 0 else 1.0
    all_v, all_f, all_j, all_p = [], [], [], []
    offset = 0
    for k, part in enumerate(parts):
        p0 = pos[skeleton.index(part.start)] + scale * np.asarray(part.start_offset)
        p1 = pos[skeleton.index(part.end)] + scale * np.asarray(part.end_offset)
        if part.name in radii:
            given = radii[part.name]
            r0, r1 = given if isinstance(given, tuple) else (given, given)
        else:
            r0, r1 = scale * part.radius_start, scale * part.radius_end
        if part.inset_end:
            d = p1 - p0
            p1 = p1 - r1 * d / np.linalg.norm(d)
        v, f = capsule_mesh(
            p0, p1, r0, r1, width=part.width, segments=segments, cap_rings=cap_rings, body_rings=body_rings
        )
        all_v.append(v)
        all_f.append(f + offset)
        all_j.append(np.full(len(v), skeleton.index(part.joint)))
        all_p.append(np.full(len(v), k))
        offset += len(v)
    V = offset
    return BodyMesh(
        vertices=np.concatenate(all_v),
        faces=np.concatenate(all_f),
        skin_indices=np.concatenate(all_j)[:, None],
        skin_weights=np.ones((V, 1)),
        vertex_parts=np.concatenate(all_p),
        part_names=tuple(p.name for p in parts),
        joint_names=skeleton.joint_names,
        name="capsule_body",
    )
