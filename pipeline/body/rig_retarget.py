"""Retargeting a motion onto another rig (Rigify, Mixamo, MPFB2, any humanoid with a name map).

The source is a skeleton with its animation (the tracker's ``motion.bvh``, a CMU clip, any armature
read as arrays); the target is a rest rig: bone heads, tails and rest frames, as Blender keeps them.
A **name map** (``assets/rig_maps/<name>.toml``) says which target bone follows which source joint
(CMU MotionBuilder names, DESIGN.md section 4); unlisted target bones keep their rest pose relative
to their parent.

Conventions
-----------
- Everything is in one frame, the target armature's space (metres or whatever the target uses);
  :func:`retarget` maps the source there with ``target_world`` (the armature object's matrix).
- Source: world positions ``p_j(f)`` of the joint heads and world rotation *deltas*
  ``D_j(f) = G_j(f) G_j(rest)^T`` (how each joint frame turned from rest), the quantities of
  ``blender_addon.rigdata.RigArrays``; source rest heads and tails.
- Target: rest matrices ``B_b`` (4, 4) of the bones (Blender's ``Bone.matrix_local``: the bone's Y axis
  runs head to tail), parents before children.
- Output: armature-space pose matrices ``P_b(f)`` and the pose-bone basis ``L_b(f)`` with
  ``P_b = P_parent B_parent^-1 B_b L_b`` (Blender's rule for bones that inherit rotation).

Rest-pose difference (our rest is MakeHuman's A-pose, most targets stand in a T-pose): each mapped
bone gets the rest alignment ``A_b``, the smallest rotation taking the target bone's rest direction
onto the source segment's rest direction, and its frame turns as the source's did::

    W_b(f) = C_b(f) D_j(f) A_b B_b         (world rotation of target bone b, j = map[b])

``C_b(f)`` is the smallest rotation taking ``D_j(f) v_j`` onto the source segment ``v_j(f)`` (from
``p_j`` to the head of the joint mapped to b's next mapped descendant); it is the identity when the
segment is rigid in ``j``'s frame and corrects segments that span unmapped source joints. So the
target bone points exactly along the source segment, and twists as the source joint does. Heads
follow by the target's own forward kinematics (its bone lengths); the topmost mapped bone (the
hips) moves as the source root, scaled by the ratio of leg lengths (eq. 4.2 for the chain).
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.core.errors import InputError
from pipeline.core.resources import asset_path
from pipeline.core.rotations import rotation_between
from pipeline.core.text import read_toml
from pipeline.core.validate import as_array

MAPS_FOLDER = ("rig_maps",)


@dataclass(frozen=True)
class NameMap:
    """Which target bone follows which source joint.

    Parameters
    ----------
    name : the map's name (its file stem, e.g. ``"mixamo"``).
    label : shown in the add-on's list.
    description : one line.
    bones : target bone name (without prefix) -> source joint name.
    prefixes : name prefixes stripped from the target's bone names before matching (Mixamo).
    """

    name: str
    label: str
    description: str
    bones: Mapping[str, str]
    prefixes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not self.bones:
            raise InputError("the name map lists no bones", field=f"{self.name}.bones")

    def resolve(self, target_bones: Sequence[str]) -> dict[str, str]:
        """Target bone (full name, as in the rig) -> source joint, for the bones of this map present."""
        out = {}
        for full in target_bones:
            for prefix in ("", *self.prefixes):
                if prefix and not full.startswith(prefix):
                    continue
                key = full[len(prefix) :]
                if key in self.bones:
                    out[full] = self.bones[key]
                    break
        return out


def read_name_map(path: str | Path) -> NameMap:
    """A name map from its TOML file (``[rig] label, description, prefixes``; ``[bones] target = source``)."""
    path = Path(path)
    doc = read_toml(path, "no such name map")
    rig = doc.get("rig", {})
    bones = doc.get("bones")
    if not isinstance(bones, dict) or not all(isinstance(v, str) for v in bones.values()):
        raise InputError('needs a [bones] table of target = "SourceJoint" strings', path=path, field="bones")
    prefixes = rig.get("prefixes", [])
    if not isinstance(prefixes, list) or not all(isinstance(p, str) for p in prefixes):
        raise InputError("must be a list of strings", path=path, field="rig.prefixes")
    return NameMap(path.stem, str(rig.get("label", path.stem)), str(rig.get("description", "")),
                   dict(bones), tuple(prefixes))  # fmt: skip


def name_maps() -> dict[str, NameMap]:
    """The shipped name maps, by name: the one registry the add-on's list and :func:`detect_name_map` read."""
    folder = asset_path(*MAPS_FOLDER)
    return {p.stem: read_name_map(p) for p in sorted(folder.glob("*.toml"))}


def detect_name_map(target_bones: Sequence[str], maps: Mapping[str, NameMap] | None = None) -> NameMap:
    """The map that names most of ``target_bones`` (ties: the first by name).

    Raises
    ------
    InputError if no map names at least 6 of the bones.
    """
    maps = name_maps() if maps is None else maps
    scored = sorted(maps.values(), key=lambda m: (-len(m.resolve(target_bones)), m.name))
    if not scored or len(scored[0].resolve(target_bones)) < 6:
        raise InputError(
            f"no name map fits this rig (known: {', '.join(sorted(maps))}); choose one or add "
            f"assets/{'/'.join(MAPS_FOLDER)}/<rig>.toml",
            field="target",
        )
    return scored[0]


@dataclass(frozen=True, eq=False)
class TargetRig:
    """A target armature at rest, in its own armature space.

    Parameters
    ----------
    names : B bone names, parents before children.
    parents : (B,) int, -1 for roots.
    rest : (B, 4, 4) float64, rest matrices ``B_b`` (Blender ``Bone.matrix_local``).
    lengths : (B,) float64, bone lengths (head to tail).
    """

    names: tuple[str, ...]
    parents: np.ndarray
    rest: np.ndarray
    lengths: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        names = tuple(self.names)
        n = len(names)
        object.__setattr__(self, "names", names)
        parents = np.asarray(self.parents, dtype=np.int64)
        if parents.shape != (n,) or any(p >= i or p < -1 for i, p in enumerate(parents)):
            raise InputError("need one parent per bone, each before its child", field="TargetRig.parents")
        object.__setattr__(self, "parents", parents)
        object.__setattr__(self, "rest", as_array(self.rest, "TargetRig.rest", shape=(n, 4, 4)))
        lengths = np.ones(n) if self.lengths is None else self.lengths
        object.__setattr__(self, "lengths", as_array(lengths, "TargetRig.lengths", shape=(n,)))

    @property
    def heads(self) -> np.ndarray:
        return self.rest[:, :3, 3]

    @property
    def tails(self) -> np.ndarray:
        return self.heads + self.rest[:, :3, 1] * self.lengths[:, None]


@dataclass(frozen=True, eq=False)
class SourceMotion:
    """The motion to retarget, in the world frame.

    Parameters
    ----------
    names : J joint names; parents : (J,) int.
    rest_heads, rest_tails : (J, 3) float64, rest positions of the joints and their bone tips.
    positions : (F, J, 3) float64, joint positions per frame.
    deltas : (F, J, 3, 3) float64, ``D_j(f)``: world rotation of each joint frame from rest.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    rest_heads: np.ndarray
    rest_tails: np.ndarray
    positions: np.ndarray
    deltas: np.ndarray

    def __post_init__(self) -> None:
        J = len(self.names)
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "parents", np.asarray(self.parents, dtype=np.int64))
        for name, shape in (("rest_heads", (J, 3)), ("rest_tails", (J, 3)), ("positions", (None, J, 3)),
                            ("deltas", (None, J, 3, 3))):  # fmt: skip
            object.__setattr__(self, name, as_array(getattr(self, name), f"SourceMotion.{name}", shape=shape))
        if self.positions.shape[0] != self.deltas.shape[0]:
            raise InputError("positions and deltas need the same frames", field="SourceMotion.deltas")


@dataclass(frozen=True, eq=False)
class Retargeted:
    """The result: pose matrices and bases of every target bone, and which source joint drives it.

    Parameters
    ----------
    pose : (F, B, 4, 4) armature-space pose matrices ``P_b(f)``.
    basis : (F, B, 4, 4) pose-bone bases ``L_b(f)`` (Blender ``matrix_basis``).
    driven : target bone index -> source joint index (the mapped bones).
    segments : target bone index -> (source joint, source joint or -1): the source segment each
        mapped bone points along (-1: the joint's own rest bone).
    """

    pose: np.ndarray
    basis: np.ndarray
    driven: dict[int, int]
    segments: dict[int, tuple[int, int]]


def _children(parents: np.ndarray) -> list[list[int]]:
    kids: list[list[int]] = [[] for _ in parents]
    for i, p in enumerate(parents):
        if p >= 0:
            kids[p].append(i)
    return kids


def _next_mapped(
    b: int, kids: list[list[int]], mapped: set[int], tails: np.ndarray, heads: np.ndarray
) -> int:
    """The nearest mapped descendant of bone ``b`` (fewest generations, then closest head to b's tail)."""
    level = list(kids[b])
    while level:
        hits = [c for c in level if c in mapped]
        if hits:
            return min(hits, key=lambda c: float(np.linalg.norm(heads[c] - tails[b])))
        level = [g for c in level for g in kids[c]]
    return -1


def _leg_length(heads: np.ndarray, hip: int, ankle: int) -> float:
    return float(np.linalg.norm(heads[ankle] - heads[hip]))


def retarget(
    source: SourceMotion,
    target: TargetRig,
    bone_map: Mapping[str, str],
    target_world: np.ndarray | None = None,
) -> Retargeted:
    """Retarget ``source`` onto ``target`` (see the module docstring for the formulas).

    Parameters
    ----------
    source : the motion, world frame.
    target : the rest rig, armature space.
    bone_map : target bone name -> source joint name (:meth:`NameMap.resolve`).
    target_world : (4, 4) the target armature's object matrix (world from armature space); identity
        by default. Its scale divides the source's lengths.

    Returns
    -------
    :class:`Retargeted`.
    """
    Tw = np.eye(4) if target_world is None else as_array(target_world, "target_world", shape=(4, 4))
    Tinv = np.linalg.inv(Tw)
    U, S, Vt = np.linalg.svd(Tw[:3, :3])
    Rw = U @ Vt  # the object's rotation (scale removed)
    src_index = {n: i for i, n in enumerate(source.names)}
    tgt_index = {n: i for i, n in enumerate(target.names)}
    driven: dict[int, int] = {}
    for tname, sname in bone_map.items():
        if tname in tgt_index and sname in src_index:
            driven[tgt_index[tname]] = src_index[sname]
    if not driven:
        raise InputError("no target bone is mapped to a source joint", field="bone_map")

    def to_target(p: np.ndarray) -> np.ndarray:
        return p @ Tinv[:3, :3].T + Tinv[:3, 3]

    pos = to_target(source.positions)  # (F, J, 3), target armature space
    rest_h, rest_t = to_target(source.rest_heads), to_target(source.rest_tails)
    D = Rw.T @ source.deltas @ Rw  # rotation deltas expressed in armature axes
    F, nB = pos.shape[0], len(target.names)
    B = target.rest
    Brot = B[:, :3, :3]
    heads, tails = target.heads, target.tails
    kids = _children(target.parents)
    mapped = set(driven)

    # W_b(f) = C_b(f) D_j(f) A_b B_b (module docstring), mapped bones
    W = np.empty((F, nB, 3, 3))
    segments: dict[int, tuple[int, int]] = {}
    for b in range(nB):
        p = int(target.parents[b])
        if b not in driven:
            # unmapped: rigid on its parent, as at rest (roots: at rest)
            W[:, b] = Brot[b] if p < 0 else W[:, p] @ (Brot[p].T @ Brot[b])
            continue
        j = driven[b]
        c = _next_mapped(b, kids, mapped, tails, heads)
        k = driven[c] if c >= 0 else -1
        v0 = rest_h[k] - rest_h[j] if k >= 0 else rest_t[j] - rest_h[j]
        if np.linalg.norm(v0) < 1e-9:  # coincident joints (CMU LowerBack at Hips): the joint's own bone
            k, v0 = -1, rest_t[j] - rest_h[j]
        segments[b] = (j, k)
        A = rotation_between(Brot[b][:, 1], v0)  # rest alignment: A-pose vs T-pose
        moved = D[:, j] @ v0  # (F, 3), where the segment points if rigid in j's frame
        now = pos[:, k] - pos[:, j] if k >= 0 else moved
        C = rotation_between(moved, now)
        W[:, b] = C @ D[:, j] @ A @ Brot[b]

    # heads: the target's own lengths (eq. 4.2), topmost mapped bones move with their source joint
    scale = _root_scale(source, target, driven, rest_h)
    P = np.zeros((F, nB, 4, 4))
    P[..., 3, 3] = 1.0
    P[..., :3, :3] = W
    for b in range(nB):
        p = int(target.parents[b])
        if b in driven and not _has_mapped_ancestor(b, target.parents, mapped):
            j = driven[b]
            P[:, b, :3, 3] = heads[b] + scale * (pos[:, j] - rest_h[j])
        elif p < 0:
            P[:, b, :3, 3] = heads[b]
        else:
            off = Brot[p].T @ (heads[b] - heads[p])  # head of b in p's rest frame
            P[:, b, :3, 3] = P[:, p, :3, 3] + W[:, p] @ off
    return Retargeted(P, pose_basis(P, B, target.parents), driven, segments)


def _has_mapped_ancestor(b: int, parents: np.ndarray, mapped: set[int]) -> bool:
    p = int(parents[b])
    while p >= 0:
        if p in mapped:
            return True
        p = int(parents[p])
    return False


def _root_scale(source: SourceMotion, target: TargetRig, driven: dict[int, int], rest_h: np.ndarray) -> float:
    """Target hip-to-ankle distance over the source's (1 if the legs are not both mapped)."""
    inv = {j: b for b, j in driven.items()}
    src = {n: i for i, n in enumerate(source.names)}
    for hip, ankle in (("LeftUpLeg", "LeftFoot"), ("RightUpLeg", "RightFoot")):
        if hip in src and ankle in src and src[hip] in inv and src[ankle] in inv:
            s = _leg_length(rest_h, src[hip], src[ankle])
            t = _leg_length(target.heads, inv[src[hip]], inv[src[ankle]])
            if s > 1e-9:
                return t / s
    return 1.0


def pose_basis(pose: np.ndarray, rest: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """Pose-bone bases from armature-space pose matrices: ``L_b = B_b^-1 B_parent P_parent^-1 P_b``
    (roots: ``B_b^-1 P_b``).

    Parameters
    ----------
    pose : (F, B, 4, 4); rest : (B, 4, 4); parents : (B,) int.
    """
    rest_inv = np.linalg.inv(rest)
    rel = np.array([np.eye(4) if p < 0 else rest[p] for p in parents])  # B_parent (identity for roots)
    pose_par = np.stack([np.broadcast_to(np.eye(4), pose.shape[:1] + (4, 4)) if p < 0 else
                         np.linalg.inv(pose[:, p]) for p in parents], axis=1)  # fmt: skip
    return rest_inv[None] @ rel[None] @ pose_par @ pose


def bone_direction_errors(
    pose: np.ndarray,
    target: TargetRig,
    result: Retargeted,
    source: SourceMotion,
    target_world: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Angle (degrees, per frame) between each mapped target bone, posed, and its source segment.

    Parameters
    ----------
    pose : (F, B, 4, 4) armature-space pose matrices of the target *as read back* (e.g. from Blender).

    Returns
    -------
    target bone name -> (F,) degrees.
    """
    Tw = np.eye(4) if target_world is None else np.asarray(target_world, dtype=np.float64)
    out = {}
    for b, (j, k) in result.segments.items():
        d_t = pose[:, b, :3, 1]  # a bone's Y axis runs head to tail
        d_t = d_t @ Tw[:3, :3].T
        if k >= 0:
            d_s = source.positions[:, k] - source.positions[:, j]
        else:
            d_s = source.deltas[:, j] @ (source.rest_tails[j] - source.rest_heads[j])
        sin = np.linalg.norm(np.cross(d_t, d_s), axis=-1)
        out[target.names[b]] = np.degrees(np.arctan2(sin, np.sum(d_t * d_s, axis=-1)))
    return out


def solve_arrays(arrays: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """:func:`retarget` on plain arrays (what the Blender add-on sends, in-process or by the worker).

    Keys in: ``source_names, source_parents, rest_heads, rest_tails, positions, deltas,
    target_names, target_parents, target_rest, target_lengths, target_world, map_name`` ("": detect).
    Keys out: ``basis`` (F, B, 4, 4), ``pose`` (F, B, 4, 4), ``driven`` (B,) bool, ``segments``
    (B, 2) int (:attr:`Retargeted.segments`; -2 for bones not mapped), ``map_name``.
    """
    source = SourceMotion(
        [str(n) for n in arrays["source_names"]], arrays["source_parents"], arrays["rest_heads"],
        arrays["rest_tails"], arrays["positions"], arrays["deltas"],
    )  # fmt: skip
    target = TargetRig([str(n) for n in arrays["target_names"]], arrays["target_parents"],
                       arrays["target_rest"], arrays["target_lengths"])  # fmt: skip
    wanted = str(arrays.get("map_name", ""))
    maps = name_maps()
    if wanted and wanted not in maps:
        raise InputError(f"unknown name map {wanted!r}; known: {', '.join(sorted(maps))}", field="map_name")
    nmap = maps[wanted] if wanted else detect_name_map(target.names, maps)
    res = retarget(source, target, nmap.resolve(target.names), arrays.get("target_world"))
    driven = np.zeros(len(target.names), dtype=bool)
    driven[list(res.driven)] = True
    seg = np.full((len(target.names), 2), -2, dtype=np.int64)
    for b, jk in res.segments.items():
        seg[b] = jk
    return {"basis": res.basis, "pose": res.pose, "driven": driven, "segments": seg,
            "map_name": np.array(nmap.name)}  # fmt: skip


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m pipeline.body.rig_retarget IN.npz OUT.npz``: :func:`solve_arrays` for the add-on's
    worker path (a Blender whose Python lacks the pipeline). Errors: one line on stderr, status 2."""
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) != 2:
        print("usage: python -m pipeline.body.rig_retarget IN.npz OUT.npz", file=sys.stderr)
        return 2
    try:
        with np.load(args[0], allow_pickle=False) as z:
            out = solve_arrays({k: z[k] for k in z.files})
        tmp = args[1] + ".tmp.npz"
        np.savez(tmp, **out)
        Path(tmp).replace(args[1])
    except (ValueError, OSError, KeyError) as exc:
        print(f"retarget: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
