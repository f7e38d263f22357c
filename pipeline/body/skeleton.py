"""The body skeleton as data: joints, parents, rest positions and frames, and the pose-vector DOFs.

The default skeleton (``assets/skeleton.toml``) is the 25-DOF model of DESIGN.md section 4 with the
CMU MotionBuilder joint names of MakeHuman's ``cmu_mb`` rig.

Conventions
-----------
- World: metres, right-handed, Z up, floor at z = 0; the body faces -Y, its left is +X.
- Joint ``j``'s position is the head of the bone of that name; ``rest_positions[j]`` is where it is
  at pose 0. Joints are ordered parents before children (``parents[j] < j``; the root has -1).
- Every joint has a **rest frame** ``rest_rotations[j]`` (3x3, world from joint): the world axes for
  ``frame = "world"`` joints, or for ``frame = "bone"`` joints the world axes turned by the shortest
  rotation that points the local -Z axis from the joint to its ``frame_child``. Rotation DOFs turn
  about the axes of this frame, which makes them anatomical (flexion / abduction / twist).
- **Pose vector** ``(N, D)`` float64 (``D = 25`` plus the enabled optional groups, appended in file
  order). Pose 0 is the rest pose.

  * DOFs 0-2: root translation = displacement of the Hips joint from its rest position (metres,
    world axes). "Offset" rather than absolute so that the zero pose is the rest pose and a subject's
    rest proportions can change without changing the meaning of a pose; the absolute pelvis
    position is ``rest_positions[0] + pose[:, 0:3]``.
  * Other DOFs: radians. A joint with DOFs ``q1..qk`` (listed order) and signed axes ``s_i e_i``
    turns by ``R = R_e1(s1 q1) ... R_ek(sk qk)``: intrinsic Euler angles in the joint's
    ``rotation_order`` (pipeline/core/rotations.py), with signs chosen so that a positive angle is
    the named anatomical motion on both sides of the body (see each DOF's ``meaning``).

- ``rest_angles`` are the anatomical angles of the rest pose itself, measured from the anatomical
  neutral (all segments with world-aligned frames: arms hanging, legs straight down): the A-pose has
  ~45 degrees of shoulder abduction. :mod:`pipeline.body.limits` subtracts them to put anatomical
  joint ranges into pose coordinates.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from pipeline.core import rotations as rot
from pipeline.core.errors import InputError
from pipeline.core.resources import asset_path
from pipeline.core.text import read_toml

log = logging.getLogger(__name__)

DEFAULT_SKELETON_PATH = asset_path("skeleton.toml")
N_BASE_DOFS = 25
OPTIONAL_GROUPS = ("spine", "wrists", "ankles")
EVALUATION_JOINTS = (
    "Hips",
    "LeftUpLeg",
    "LeftLeg",
    "LeftFoot",
    "RightUpLeg",
    "RightLeg",
    "RightFoot",
    "Spine1",
    "Neck",
    "Head",
    "LeftArm",
    "LeftForeArm",
    "LeftHand",
    "RightArm",
    "RightForeArm",
    "RightHand",
)


@dataclass(frozen=True)
class Dof:
    """One degree of freedom of the pose vector.

    Attributes
    ----------
    name : unique name, e.g. ``"l_elbow_flexion"``.
    joint : index of the joint it acts on.
    kind : ``"rotation"`` (radians, about ``axis`` of the joint's rest frame) or ``"translation"``
        (metres, along world ``axis``; root only).
    axis : 0, 1, 2 for X, Y, Z.
    sign : +1 or -1; the joint turns by ``sign * angle`` about ``axis``.
    group : ``"base"`` or the optional group it belongs to.
    meaning : what a positive value does, in words.
    """

    name: str
    joint: int
    kind: str
    axis: int
    sign: float
    group: str = "base"
    meaning: str = ""

    def __post_init__(self) -> None:
        if self.kind not in ("rotation", "translation"):
            raise InputError(f"kind must be 'rotation' or 'translation', not {self.kind!r}", field=self.name)
        if self.axis not in (0, 1, 2):
            raise InputError(f"axis must be 0, 1 or 2, not {self.axis!r}", field=self.name)
        if self.sign not in (1.0, -1.0):
            raise InputError(f"sign must be +1 or -1, not {self.sign!r}", field=self.name)

    @property
    def axis_label(self) -> str:
        """Signed axis as written in skeleton.toml, e.g. ``"-X"``."""
        return ("+" if self.sign > 0 else "-") + "XYZ"[self.axis]


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a)
    a.setflags(write=False)
    return a


def shortest_arc(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Rotation matrix of the smallest rotation taking unit vector ``src`` to unit vector ``dst``.

    Parameters
    ----------
    src, dst : (3,) float64 unit vectors.

    Returns
    -------
    (3, 3) float64; for opposite vectors, a half turn about an axis perpendicular to ``src``.
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    cross = np.cross(src, dst)
    s = np.linalg.norm(cross)
    c = float(np.dot(src, dst))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        perp = np.cross(src, [1.0, 0.0, 0.0])
        if np.linalg.norm(perp) < 1e-6:
            perp = np.cross(src, [0.0, 1.0, 0.0])
        return rot.axis_angle_to_matrix(np.pi * perp / np.linalg.norm(perp))
    return rot.axis_angle_to_matrix(cross / s * np.arctan2(s, c))


@dataclass(frozen=True, eq=False)
class BodySkeleton:
    """A kinematic tree with rest positions, rest frames and the DOFs of the pose vector.

    Build it with :func:`load_skeleton`; give it a subject's proportions with
    :meth:`with_rest_positions` or :meth:`with_bone_lengths`. Arrays are read-only; derived
    properties are computed once. Equality and hashing are by identity.

    Attributes
    ----------
    name : skeleton name.
    joint_names : (J,) names, parents before children.
    parents : (J,) int64, parent index, -1 for the root (joint 0).
    rest_positions : (J, 3) float64, metres, world frame: joint heads at pose 0.
    frame_children : (J,) int64, the child whose direction defines a ``"bone"`` rest frame, or -1 for
        a world-aligned rest frame.
    dofs : (D,) :class:`Dof`, in pose-vector order.
    groups : the optional DOF groups that are enabled.
    evaluation_joint_names : the 16 evaluation joints (DESIGN.md section 4).
    rotation_orders : (J,) the joint's Euler order as declared (``""`` when none declared).
    source : the file it was loaded from, if any.

    Derived (computed on construction)
    ----------------------------------
    rest_rotations : (J, 3, 3) float64, world-from-joint rest frames.
    rest_angles : (D,) float64, anatomical angle of each rotation DOF at pose 0 (0 for translations).
    """

    name: str
    joint_names: tuple[str, ...]
    parents: np.ndarray
    rest_positions: np.ndarray
    frame_children: np.ndarray
    dofs: tuple[Dof, ...]
    groups: tuple[str, ...] = ()
    evaluation_joint_names: tuple[str, ...] = EVALUATION_JOINTS
    rotation_orders: tuple[str, ...] = ()
    source: str | None = None
    rest_rotations: np.ndarray = field(init=False, repr=False)
    rest_angles: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        names = tuple(self.joint_names)
        J = len(names)
        if J == 0:
            raise InputError("a skeleton needs at least one joint", field="joint_names")
        if len(set(names)) != J:
            dup = sorted({n for n in names if names.count(n) > 1})
            raise InputError(f"duplicate joint names {dup}", field="joint_names")
        parents = np.asarray(self.parents, dtype=np.int64)
        if parents.shape != (J,):
            raise InputError(f"expected shape ({J},), got {parents.shape}", field="parents")
        if parents[0] != -1 or np.any(parents[1:] < 0) or np.any(parents[1:] >= np.arange(1, J)):
            raise InputError(
                "joint 0 must be the root (-1) and every other parent must come earlier", field="parents"
            )
        pos = np.asarray(self.rest_positions, dtype=np.float64)
        if pos.shape != (J, 3) or not np.all(np.isfinite(pos)):
            raise InputError(f"expected finite shape ({J}, 3), got {pos.shape}", field="rest_positions")
        fc = np.asarray(self.frame_children, dtype=np.int64)
        if fc.shape != (J,):
            raise InputError(f"expected shape ({J},), got {fc.shape}", field="frame_children")
        for j in range(J):
            if fc[j] >= 0 and (fc[j] >= J or parents[fc[j]] != j):
                raise InputError(
                    f"frame child of {names[j]} must be one of its children", field="frame_children"
                )
        orders = tuple(self.rotation_orders) if self.rotation_orders else ("",) * J
        if len(orders) != J:
            raise InputError(f"expected {J} entries, got {len(orders)}", field="rotation_orders")
        dofs = tuple(self.dofs)
        dof_names = [d.name for d in dofs]
        if len(set(dof_names)) != len(dof_names):
            raise InputError("duplicate DOF names", field="dofs")
        for d in dofs:
            if not 0 <= d.joint < J:
                raise InputError(f"joint index {d.joint} out of range", field=d.name)
            if d.kind == "translation" and d.joint != 0:
                raise InputError("only the root joint may translate", field=d.name)
        # translation DOFs must be the first three (pose[:, 0:3]), one per world axis
        trans = [i for i, d in enumerate(dofs) if d.kind == "translation"]
        if (
            trans != [0, 1, 2]
            or [dofs[i].axis for i in trans] != [0, 1, 2]
            or any(dofs[i].sign != 1.0 for i in trans)
        ):
            raise InputError("DOFs 0-2 must be the root translations along +X, +Y, +Z", field="dofs")
        for j in range(J):
            mine = [d for d in dofs if d.joint == j and d.kind == "rotation"]
            letters = "".join("XYZ"[d.axis] for d in mine)
            if orders[j] and mine and letters != orders[j][: len(letters)]:
                raise InputError(
                    f"DOF axes {letters!r} of {names[j]} disagree with its rotation order {orders[j]!r}",
                    field="dofs",
                )
        missing = [n for n in self.evaluation_joint_names if n not in names]
        if missing:
            raise InputError(
                f"evaluation joints missing from the skeleton: {missing}", field="evaluation_joints"
            )
        for g in self.groups:
            if g not in OPTIONAL_GROUPS:
                raise InputError(f"unknown optional group {g!r} (known: {OPTIONAL_GROUPS})", field="groups")

        # rest frames: world-aligned, or local -Z along the bone to the frame child
        rest_rot = np.tile(np.eye(3), (J, 1, 1))
        for j in range(J):
            if fc[j] >= 0:
                bone = pos[fc[j]] - pos[j]
                length = np.linalg.norm(bone)
                if length < 1e-9:
                    raise InputError(f"{names[j]} and its frame child coincide", field="rest_positions")
                rest_rot[j] = shortest_arc(np.array([0.0, 0.0, -1.0]), bone / length)
        set_ = object.__setattr__
        set_(self, "joint_names", names)
        set_(self, "parents", _readonly(parents))
        set_(self, "rest_positions", _readonly(pos))
        set_(self, "frame_children", _readonly(fc))
        set_(self, "dofs", dofs)
        set_(self, "groups", tuple(self.groups))
        set_(self, "evaluation_joint_names", tuple(self.evaluation_joint_names))
        set_(self, "rotation_orders", orders)
        set_(self, "rest_rotations", _readonly(rest_rot))
        set_(self, "rest_angles", _readonly(self._compute_rest_angles()))

    # ---- sizes and lookups -----------------------------------------------------------------------

    @property
    def n_joints(self) -> int:
        """J, the number of joints (end sites included)."""
        return len(self.joint_names)

    @property
    def n_dofs(self) -> int:
        """D, the length of the pose vector."""
        return len(self.dofs)

    @cached_property
    def dof_names(self) -> tuple[str, ...]:
        """(D,) DOF names in pose-vector order."""
        return tuple(d.name for d in self.dofs)

    @cached_property
    def evaluation_joints(self) -> np.ndarray:
        """(16,) int64 indices of the evaluation joints, in ``evaluation_joint_names`` order."""
        return _readonly(
            np.array([self.joint_names.index(n) for n in self.evaluation_joint_names], dtype=np.int64)
        )

    @cached_property
    def dof_joints(self) -> np.ndarray:
        """(D,) int64, the joint each DOF acts on."""
        return _readonly(np.array([d.joint for d in self.dofs], dtype=np.int64))

    @cached_property
    def joint_dofs(self) -> tuple[tuple[int, ...], ...]:
        """(J,) tuples of the rotation-DOF indices of each joint, in the order they are applied."""
        out: list[list[int]] = [[] for _ in range(self.n_joints)]
        for i, d in enumerate(self.dofs):
            if d.kind == "rotation":
                out[d.joint].append(i)
        return tuple(tuple(x) for x in out)

    @cached_property
    def children(self) -> tuple[tuple[int, ...], ...]:
        """(J,) tuples of child joint indices."""
        out: list[list[int]] = [[] for _ in range(self.n_joints)]
        for j, p in enumerate(self.parents):
            if p >= 0:
                out[p].append(j)
        return tuple(tuple(x) for x in out)

    @cached_property
    def bone_lengths(self) -> np.ndarray:
        """(J,) float64 metres: distance from each joint to its parent (0 for the root)."""
        p = self.parents.copy()
        p[0] = 0
        return _readonly(np.linalg.norm(self.rest_positions - self.rest_positions[p], axis=-1))

    @cached_property
    def rest_local_offsets(self) -> np.ndarray:
        """(J, 3) float64 metres: each joint's rest position in its parent's rest frame (eq. 4.2 ``bP``);
        the root's entry is its world rest position."""
        out = self.rest_positions.copy()
        for j in range(1, self.n_joints):
            p = self.parents[j]
            out[j] = self.rest_rotations[p].T @ (self.rest_positions[j] - self.rest_positions[p])
        return _readonly(out)

    @cached_property
    def rest_local_rotations(self) -> np.ndarray:
        """(J, 3, 3) float64: each joint's rest frame in its parent's rest frame (the root's: in world)."""
        out = self.rest_rotations.copy()
        for j in range(1, self.n_joints):
            out[j] = self.rest_rotations[self.parents[j]].T @ self.rest_rotations[j]
        return _readonly(out)

    def index(self, joint: str) -> int:
        """Index of a joint by name (:class:`InputError` naming it if absent)."""
        try:
            return self.joint_names.index(joint)
        except ValueError:
            raise InputError(f"no joint named {joint!r}", field="joint") from None

    def dof_index(self, name: str) -> int:
        """Index of a DOF by name (:class:`InputError` naming it if absent)."""
        try:
            return self.dof_names.index(name)
        except ValueError:
            raise InputError(f"no DOF named {name!r}", field="dof") from None

    def zero_pose(self, n: int | None = None) -> np.ndarray:
        """The rest pose: ``(D,)`` zeros, or ``(n, D)`` when ``n`` is given."""
        return np.zeros(self.n_dofs if n is None else (n, self.n_dofs))

    def check_poses(self, poses: object, name: str = "poses") -> np.ndarray:
        """``poses`` as a finite ``(N, D)`` float64 array (a single ``(D,)`` pose becomes ``(1, D)``)."""
        arr = np.asarray(poses, dtype=np.float64)
        if arr.ndim == 1:
            arr = arr[None]
        if arr.ndim != 2 or arr.shape[1] != self.n_dofs:
            raise InputError(f"expected shape (N, {self.n_dofs}), got {np.shape(poses)}", field=name)
        if not np.all(np.isfinite(arr)):
            raise InputError("non-finite pose value", field=name)
        return arr

    def describe(self) -> str:
        """The DOF table as text: index, name, joint, signed axis, rest angle, meaning."""
        groups = ", ".join(self.groups) or "-"
        lines = [f"{self.name}: {self.n_joints} joints, {self.n_dofs} DOFs (optional groups: {groups})"]
        for i, d in enumerate(self.dofs):
            rest = f"{np.degrees(self.rest_angles[i]):7.2f} deg" if d.kind == "rotation" else "    -     "
            joint = self.joint_names[d.joint]
            lines.append(f"{i:3d}  {d.name:26s} {joint:14s} {d.axis_label}  rest {rest}  {d.meaning}")
        return "\n".join(lines)

    # ---- variants --------------------------------------------------------------------------------

    def with_rest_positions(self, positions: np.ndarray) -> BodySkeleton:
        """The same skeleton with a subject's proportions.

        Parameters
        ----------
        positions : (J, 3) float64, metres, world frame: the subject's joint heads in the rest pose
            (same joint order as ``joint_names``). Rest frames and rest angles are recomputed from them.

        Returns
        -------
        A new :class:`BodySkeleton`; DOFs and names are unchanged.
        """
        pos = np.asarray(positions, dtype=np.float64)
        if pos.shape != (self.n_joints, 3):
            raise InputError(f"expected shape ({self.n_joints}, 3), got {pos.shape}", field="positions")
        return BodySkeleton(
            name=self.name,
            joint_names=self.joint_names,
            parents=self.parents,
            rest_positions=pos,
            frame_children=self.frame_children,
            dofs=self.dofs,
            groups=self.groups,
            evaluation_joint_names=self.evaluation_joint_names,
            rotation_orders=self.rotation_orders,
            source=self.source,
        )

    def with_bone_lengths(self, lengths: np.ndarray) -> BodySkeleton:
        """The same skeleton with every bone stretched to a given length along its rest direction.

        Parameters
        ----------
        lengths : (J,) float64 metres, distance of each joint from its parent (the root's entry is
            ignored; the root keeps its rest position). Positive for bones of non-zero rest length.

        Returns
        -------
        A new :class:`BodySkeleton` (joint directions, and so rest frames, unchanged).
        """
        lengths = np.asarray(lengths, dtype=np.float64)
        if lengths.shape != (self.n_joints,) or not np.all(np.isfinite(lengths)) or np.any(lengths[1:] < 0):
            raise InputError(
                f"expected ({self.n_joints},) non-negative lengths, got {lengths.shape}", field="lengths"
            )
        old = self.rest_positions
        new = old.copy()
        for j in range(1, self.n_joints):
            p = self.parents[j]
            bone = old[j] - old[p]
            norm = np.linalg.norm(bone)
            if norm < 1e-12:
                if lengths[j] > 1e-12:
                    raise InputError(f"bone {self.joint_names[j]} has no rest direction", field="lengths")
                new[j] = new[p]
            else:
                new[j] = new[p] + bone / norm * lengths[j]
        return self.with_rest_positions(new)

    def scaled(self, factor: float) -> BodySkeleton:
        """Uniformly scaled about the floor point below the root (a taller/shorter person)."""
        origin = np.array([self.rest_positions[0, 0], self.rest_positions[0, 1], 0.0])
        return self.with_rest_positions(origin + factor * (self.rest_positions - origin))

    # ---- helpers ---------------------------------------------------------------------------------

    def _compute_rest_angles(self) -> np.ndarray:
        """Anatomical angles of the rest pose: the joint's rest frame relative to its parent's,
        decomposed into its own DOFs.

        The relative rotation is decomposed as intrinsic Euler angles in the order of the joint's
        DOFs, completed by the missing axes with Z (the bone axis of "bone" frames) last, so that for
        1- and 2-DOF joints the twist about the bone, which no DOF can express, does not leak into
        the flexion angles (exact when the rest bend lies in the DOF's plane, as for a hinge).
        """
        out = np.zeros(len(self.dofs))
        local = self.rest_local_rotations
        for j, idx in enumerate(self.joint_dofs):
            if not idx:
                continue
            m = local[j]
            if np.allclose(m, np.eye(3), atol=1e-15):
                continue
            axes = "".join("XYZ"[self.dofs[i].axis] for i in idx)
            rest = sorted((c for c in "XYZ" if c not in axes), key=lambda c: c == "Z")
            ang = rot.matrix_to_euler(m, axes + "".join(rest))
            out[list(idx)] = ang[: len(idx)] * np.array([self.dofs[i].sign for i in idx])
        return out


# ---- loading ------------------------------------------------------------------------------------


def _parse_axis(text: object, path: str, where: str) -> tuple[int, float]:
    if not isinstance(text, str) or len(text) != 2 or text[0] not in "+-" or text[1].upper() not in "XYZ":
        raise InputError(f"axis must be '+X', '-Y', ... not {text!r}", path=path, field=where)
    return "XYZ".index(text[1].upper()), 1.0 if text[0] == "+" else -1.0


def load_skeleton(path: str | os.PathLike | None = None, *, optional: Iterable[str] = ()) -> BodySkeleton:
    """Read a skeleton definition (``assets/skeleton.toml`` by default).

    Parameters
    ----------
    path : a skeleton TOML file; ``None`` for the shipped default.
    optional : optional DOF groups to enable (``"spine"``, ``"wrists"``, ``"ankles"``, or ``"all"``);
        their DOFs are appended after DOF 24 in file order.

    Returns
    -------
    :class:`BodySkeleton`.

    Raises
    ------
    MissingInputError if the file does not exist; InputError naming the file and field when it is
    malformed or inconsistent.
    """
    p = Path(DEFAULT_SKELETON_PATH if path is None else path)
    spath = str(p)
    doc = read_toml(p, "skeleton definition not found")
    groups = tuple(OPTIONAL_GROUPS if "all" in tuple(optional) else optional)
    for g in groups:
        if g not in OPTIONAL_GROUPS:
            raise InputError(
                f"unknown optional group {g!r} (known: {', '.join(OPTIONAL_GROUPS)})", field="optional"
            )

    head = doc.get("skeleton", {})
    if head.get("root_translation", "offset") != "offset":
        raise InputError(
            "only root_translation = 'offset' is supported", path=p, field="skeleton.root_translation"
        )
    joints = doc.get("joints")
    if not isinstance(joints, list) or not joints:
        raise InputError("no [[joints]] entries", path=p, field="joints")
    names: list[str] = []
    parents: list[int] = []
    positions: list[Sequence[float]] = []
    frame_child_names: list[str | None] = []
    orders: list[str] = []
    hinges: dict[int, str] = {}
    for k, entry in enumerate(joints):
        where = f"joints[{k}]"
        name = entry.get("name")
        if not isinstance(name, str) or not name:
            raise InputError("missing name", path=p, field=f"{where}.name")
        where = f"joints[{k}] ({name})"
        parent = entry.get("parent", "")
        if k == 0:
            if parent:
                raise InputError(
                    'the first joint must be the root (parent = "")', path=p, field=f"{where}.parent"
                )
            parents.append(-1)
        else:
            if parent not in names:
                raise InputError(
                    f"parent {parent!r} is not an earlier joint", path=p, field=f"{where}.parent"
                )
            parents.append(names.index(parent))
        pos = entry.get("head")
        try:
            pos_arr = np.asarray(pos, dtype=np.float64)
        except (TypeError, ValueError):
            pos_arr = np.zeros(0)
        if pos_arr.shape != (3,) or not np.all(np.isfinite(pos_arr)):
            raise InputError(f"head must be 3 numbers, got {pos!r}", path=p, field=f"{where}.head")
        positions.append(pos_arr)
        frame = entry.get("frame", "world")
        if frame == "bone":
            child = entry.get("frame_child")
            if not isinstance(child, str):
                raise InputError("frame = 'bone' needs frame_child", path=p, field=f"{where}.frame_child")
            frame_child_names.append(child)
        elif frame == "world":
            frame_child_names.append(None)
        else:
            raise InputError(
                f"frame must be 'world' or 'bone', not {frame!r}", path=p, field=f"{where}.frame"
            )
        order = entry.get("rotation_order", "")
        if order and (not isinstance(order, str) or any(c not in "XYZ" for c in order) or len(order) > 3):
            raise InputError(f"bad rotation_order {order!r}", path=p, field=f"{where}.rotation_order")
        if len(order) == 3 and order not in rot.ALL_ORDERS:
            raise InputError(
                f"rotation_order must be one of {rot.ALL_ORDERS}", path=p, field=f"{where}.rotation_order"
            )
        if "hinge_axis" in entry:
            ax, _ = _parse_axis(entry["hinge_axis"], spath, f"{where}.hinge_axis")
            hinges[k] = entry["hinge_axis"]
            order = order or "XYZ"[ax]
        orders.append(order)
        names.append(name)
    frame_children = []
    for k, child in enumerate(frame_child_names):
        if child is None:
            frame_children.append(-1)
        elif child not in names or parents[names.index(child)] != k:
            raise InputError(
                f"frame_child {child!r} is not a child of {names[k]}",
                path=p,
                field=f"joints[{k}].frame_child",
            )
        else:
            frame_children.append(names.index(child))

    entries = doc.get("dofs")
    if not isinstance(entries, list) or not entries:
        raise InputError("no [[dofs]] entries", path=p, field="dofs")
    base: list[Dof] = []
    extra: list[Dof] = []
    for k, entry in enumerate(entries):
        name = entry.get("name")
        where = f"dofs[{k}]" + (f" ({name})" if name else "")
        if not isinstance(name, str) or not name:
            raise InputError("missing name", path=p, field=where)
        jname = entry.get("joint")
        if jname not in names:
            raise InputError(f"unknown joint {jname!r}", path=p, field=f"{where}.joint")
        j = names.index(jname)
        axis, sign = _parse_axis(entry.get("axis"), spath, f"{where}.axis")
        kind = entry.get("kind", "rotation")
        group = entry.get("group", "base")
        if group == "base":
            if entry.get("index") != len(base):
                raise InputError(
                    f"base DOFs must be listed in index order; expected index {len(base)}",
                    path=p,
                    field=f"{where}.index",
                )
        elif group not in OPTIONAL_GROUPS:
            raise InputError(f"unknown group {group!r}", path=p, field=f"{where}.group")
        try:
            dof = Dof(
                name=name,
                joint=j,
                kind=kind,
                axis=axis,
                sign=sign,
                group=group,
                meaning=str(entry.get("meaning", "")),
            )
        except InputError as exc:
            raise InputError(exc.message, path=p, field=where) from None
        if group == "base":
            base.append(dof)
        elif group in groups:
            extra.append(dof)
    if len(base) != N_BASE_DOFS:
        raise InputError(f"expected {N_BASE_DOFS} base DOFs, found {len(base)}", path=p, field="dofs")
    for j, hinge in hinges.items():
        mine = [d for d in base + extra if d.joint == j and d.kind == "rotation"]
        if len(mine) != 1 or mine[0].axis_label != hinge:
            raise InputError(
                f"hinge_axis {hinge} disagrees with the joint's DOFs",
                path=p,
                field=f"joints[{j}] ({names[j]}).hinge_axis",
            )
    try:
        skel = BodySkeleton(
            name=str(head.get("name", p.stem)),
            joint_names=tuple(names),
            parents=np.array(parents),
            rest_positions=np.array(positions),
            frame_children=np.array(frame_children),
            dofs=tuple(base + extra),
            groups=groups,
            evaluation_joint_names=tuple(head.get("evaluation_joints", EVALUATION_JOINTS)),
            rotation_orders=tuple(orders),
            source=spath,
        )
    except InputError as exc:
        raise InputError(exc.message, path=p, field=exc.field) from None
    log.debug("loaded skeleton %s: %d joints, %d DOFs from %s", skel.name, skel.n_joints, skel.n_dofs, p)
    return skel
