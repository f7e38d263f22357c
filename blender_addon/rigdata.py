"""Plain arrays exchanged between the pipeline and Blender: rigs with animation, and cameras.

This module never imports bpy (it also runs as a worker script in another Python, see
:func:`main`), and imports the pipeline only inside the functions that read or write files.

Conventions
-----------
- World frame: metres, right-handed, Z up (DESIGN.md section 3); BVH / ASF files are mapped to it by
  the pipeline's readers and FK, ``(x, y, z)_file -> (x, -z, y)``.
- A :class:`RigArrays` holds, per joint, the world position of its head and the world orientation of
  its joint frame, at rest and on every frame. Joint frames are whatever the file defines (BVH: world
  aligned at rest; ASF: the bone's ``axis``); only the change from rest, ``D_j(f) = R_j(f) R_j^T(rest)``,
  reaches Blender, so the conversion does not depend on that choice.
- Blender bones: ``B_b`` is the bone's rest matrix in armature space (``Bone.matrix_local``), ``P_b(f)``
  the posed matrix (``PoseBone.matrix``), and ``P_b = P_parent B_parent^-1 B_b L_b`` with ``L_b`` the
  pose-bone basis (``matrix_basis``), for bones that inherit rotation and are not connected.
- Quaternions ``(w, x, y, z)``, scalar first (Blender's order).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

MIN_BONE_LENGTH = 0.01  # metres; Blender deletes zero-length bones


@dataclass(frozen=True, eq=False)
class RigArrays:
    """A skeleton with its animation, as arrays in the world frame.

    Parameters
    ----------
    names : J joint names, parents before children.
    parents : (J,) int, index of each joint's parent, -1 for roots.
    rest_heads : (J, 3) float64, metres, joint positions at rest.
    rest_tails : (J, 3) float64, metres, where each joint's bone points at rest (child joint or end site).
    rest_rotations : (J, 3, 3) float64, world orientation of each joint frame at rest.
    positions : (F, J, 3) float64, metres, joint positions per frame.
    rotations : (F, J, 3, 3) float64, world orientation of each joint frame per frame.
    fps : frames per second of the motion.
    source : the file it came from ("" if none).
    """

    names: tuple[str, ...]
    parents: np.ndarray
    rest_heads: np.ndarray
    rest_tails: np.ndarray
    rest_rotations: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray
    fps: float
    source: str = ""
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.names)
        J = len(names)
        object.__setattr__(self, "names", names)
        if len(set(names)) != J:
            raise ValueError("RigArrays.names: joint names must be unique")
        parents = np.asarray(self.parents, dtype=np.int64).reshape(-1)
        if parents.shape != (J,) or any(p >= i or p < -1 for i, p in enumerate(parents)):
            raise ValueError("RigArrays.parents: need one parent index per joint, each before its child")
        object.__setattr__(self, "parents", parents)
        for name, shape in (("rest_heads", (J, 3)), ("rest_tails", (J, 3)), ("rest_rotations", (J, 3, 3))):
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            if arr.shape != shape or not np.isfinite(arr).all():
                raise ValueError(f"RigArrays.{name}: expected finite {shape}, got {arr.shape}")
            object.__setattr__(self, name, arr)
        pos = np.asarray(self.positions, dtype=np.float64)
        rot = np.asarray(self.rotations, dtype=np.float64)
        if pos.ndim != 3 or pos.shape[1:] != (J, 3) or rot.shape != pos.shape[:2] + (3, 3):
            raise ValueError(
                f"RigArrays.positions/rotations: expected (F, {J}, 3) and (F, {J}, 3, 3), "
                f"got {pos.shape} and {rot.shape}"
            )
        if not (np.isfinite(pos).all() and np.isfinite(rot).all()):
            raise ValueError("RigArrays.positions/rotations: values must be finite")
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "rotations", rot)
        if not (float(self.fps) > 0):
            raise ValueError(f"RigArrays.fps: must be positive, got {self.fps!r}")
        object.__setattr__(self, "fps", float(self.fps))

    @property
    def n_frames(self) -> int:
        return int(self.positions.shape[0])

    def deltas(self) -> np.ndarray:
        """(F, J, 3, 3) rotation of every joint frame from rest, ``D = R(f) R(rest)^T``."""
        return self.rotations @ np.swapaxes(self.rest_rotations, -1, -2)[None]

    def sliced(self, start: int = 0, stop: int | None = None, step: int = 1) -> RigArrays:
        """The frames ``start:stop:step`` (fps divided by ``step``)."""
        sl = slice(start, stop, step)
        pos, rot = self.positions[sl], self.rotations[sl]
        if pos.shape[0] == 0:
            raise ValueError(f"frames {start}:{stop} select nothing from {self.n_frames} frames")
        return RigArrays(self.names, self.parents, self.rest_heads, self.rest_tails, self.rest_rotations,
                         pos, rot, self.fps / step, self.source, dict(self.extra))

    def scaled(self, factor: float) -> RigArrays:
        """Lengths multiplied by ``factor`` about the world origin."""
        return RigArrays(self.names, self.parents, self.rest_heads * factor, self.rest_tails * factor,
                         self.rest_rotations, self.positions * factor, self.rotations, self.fps,
                         self.source, dict(self.extra))

    def rest_moved_to(self, root_head: np.ndarray, root_name: str | None = None) -> RigArrays:
        """The same motion with the rest pose translated so the root's rest head is ``root_head``
        (and the root renamed ``root_name``); the animated heads and rotations stay.

        An ASF skeleton's rest has its ``root`` at the origin, while a mesh to drive was bound with
        the hips at standing height: the armature's rest must be the mesh's, or the mesh moves by the
        difference (issue #17: a subject floating 0.95 m up, its hips group bound to no bone).
        """
        shift = np.asarray(root_head, dtype=np.float64).reshape(3) - self.rest_heads[0]
        names = list(self.names)
        if root_name:
            names[0] = root_name
        return RigArrays(tuple(names), self.parents, self.rest_heads + shift, self.rest_tails + shift,
                         self.rest_rotations, self.positions, self.rotations, self.fps, self.source,
                         dict(self.extra))

    def save(self, path: str) -> None:
        """Write to ``path`` (.npz), atomically."""
        tmp = path + ".tmp.npz"
        np.savez(tmp, names=np.array(self.names, dtype=str), parents=self.parents,
                 rest_heads=self.rest_heads, rest_tails=self.rest_tails,
                 rest_rotations=self.rest_rotations, positions=self.positions, rotations=self.rotations,
                 fps=self.fps, source=self.source)
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: str) -> RigArrays:
        with np.load(path, allow_pickle=False) as z:
            return cls([str(n) for n in z["names"]], z["parents"], z["rest_heads"], z["rest_tails"],
                       z["rest_rotations"], z["positions"], z["rotations"], float(z["fps"]),
                       str(z["source"]))


# ------------------------------------------------------------------ geometry helpers


def default_tails(
    heads: np.ndarray, parents: np.ndarray, ends: dict[int, np.ndarray] | None = None
) -> np.ndarray:
    """Bone tails for joints: the only child's head, else the end site, else the mean of the children,
    else continuing the parent's direction; never shorter than :data:`MIN_BONE_LENGTH`.

    Parameters
    ----------
    heads : (J, 3) metres.
    parents : (J,) int, -1 for roots.
    ends : joint index -> (3,) end-site position (metres), for leaves.
    """
    heads = np.asarray(heads, dtype=np.float64)
    ends = ends or {}
    J = len(heads)
    children: list[list[int]] = [[] for _ in range(J)]
    for j, p in enumerate(parents):
        if p >= 0:
            children[p].append(j)
    tails = heads.copy()
    for j in range(J):
        cand = None
        if len(children[j]) == 1:
            cand = heads[children[j][0]]
        elif j in ends:
            cand = np.asarray(ends[j], dtype=np.float64)
        elif children[j]:
            cand = heads[children[j]].mean(axis=0)
        if cand is None or np.linalg.norm(cand - heads[j]) < MIN_BONE_LENGTH:
            p = parents[j]
            direction = heads[j] - heads[p] if p >= 0 else np.array([0.0, 0.0, 1.0])
            norm = np.linalg.norm(direction)
            direction = direction / norm if norm > 1e-9 else np.array([0.0, 0.0, 1.0])
            length = max(0.5 * norm, 5 * MIN_BONE_LENGTH) if p >= 0 else 0.1
            cand = heads[j] + direction * length
        tails[j] = cand
    return tails


def matrix_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Rotation matrices to unit quaternions ``(w, x, y, z)`` (Shepperd's method, batched).

    Parameters
    ----------
    R : (..., 3, 3) rotation matrices.

    Returns
    -------
    (..., 4) quaternions with ``w >= 0``.
    """
    R = np.asarray(R, dtype=np.float64)
    m = R.reshape(-1, 3, 3)
    tr = np.trace(m, axis1=1, axis2=2)
    diag = np.stack([m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    q = np.empty((len(m), 4))
    case = np.where(tr > diag.max(axis=1), -1, diag.argmax(axis=1))
    s = np.sqrt(np.maximum(1.0 + tr, 1e-300)) * 2
    i = case == -1
    q[i, 0] = 0.25 * s[i]
    q[i, 1] = (m[i, 2, 1] - m[i, 1, 2]) / s[i]
    q[i, 2] = (m[i, 0, 2] - m[i, 2, 0]) / s[i]
    q[i, 3] = (m[i, 1, 0] - m[i, 0, 1]) / s[i]
    for k in range(3):
        i = case == k
        a, b = (k + 1) % 3, (k + 2) % 3
        s = np.sqrt(np.maximum(1.0 + m[i, k, k] - m[i, a, a] - m[i, b, b], 1e-300)) * 2
        q[i, 0] = (m[i, b, a] - m[i, a, b]) / s
        q[i, 1 + k] = 0.25 * s
        q[i, 1 + a] = (m[i, a, k] + m[i, k, a]) / s
        q[i, 1 + b] = (m[i, b, k] + m[i, k, b]) / s
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1
    return q.reshape(R.shape[:-2] + (4,))


def continuous_quaternions(q: np.ndarray) -> np.ndarray:
    """Flip signs along axis 0 (frames) so consecutive quaternions are in the same hemisphere."""
    q = np.array(q, dtype=np.float64, copy=True)
    for f in range(1, len(q)):
        flip = np.sum(q[f] * q[f - 1], axis=-1) < 0
        q[f][flip] *= -1
    return q


def orthonormalise(R: np.ndarray) -> np.ndarray:
    """Nearest rotation matrices (SVD), batched; removes scale from Blender bone matrices."""
    U, _, Vt = np.linalg.svd(np.asarray(R, dtype=np.float64))
    d = np.sign(np.linalg.det(U @ Vt))
    U[..., :, -1] *= d[..., None]
    return U @ Vt


def posed_bone_matrices(rig: RigArrays, bone_rest: np.ndarray) -> np.ndarray:
    """Armature-space pose matrices ``P_b(f)`` that put every bone's head on its joint.

    Parameters
    ----------
    rig : the animation (armature object at the world origin, unscaled).
    bone_rest : (J, 4, 4) rest matrices ``B_b`` of the bones, in the order of ``rig.names``.

    Returns
    -------
    (F, J, 4, 4): rotation ``D_j(f) B_b[:3, :3]``, translation ``positions[f, j]``.
    """
    bone_rest = np.asarray(bone_rest, dtype=np.float64)
    F, J = rig.positions.shape[:2]
    P = np.zeros((F, J, 4, 4))
    P[..., :3, :3] = rig.deltas() @ bone_rest[None, :, :3, :3]
    P[..., :3, 3] = rig.positions
    P[..., 3, 3] = 1.0
    return P


def pose_basis(rig: RigArrays, bone_rest: np.ndarray) -> np.ndarray:
    """Pose-bone basis matrices ``L_b(f) = B_b^-1 B_parent P_parent^-1 P_b`` (roots: ``B_b^-1 P_b``).

    Returns
    -------
    (F, J, 4, 4) float64, one ``matrix_basis`` per frame and bone.
    """
    bone_rest = np.asarray(bone_rest, dtype=np.float64)
    P = posed_bone_matrices(rig, bone_rest)
    B_inv = np.linalg.inv(bone_rest)
    P_inv = np.linalg.inv(P)
    L = np.empty_like(P)
    for j, p in enumerate(rig.parents):
        if p < 0:
            L[:, j] = B_inv[j] @ P[:, j]
        else:
            L[:, j] = B_inv[j] @ bone_rest[p] @ P_inv[:, p] @ P[:, j]
    return L


# ------------------------------------------------------------------ pipeline side (files)


def rest_values(skeleton) -> np.ndarray:
    """(1, C) channel values of a file skeleton's rest pose: rotations 0, every joint at its offset
    (a BVH position channel *replaces* the offset, so it gets the offset's component)."""
    from pipeline.io.motion import POSITION_CHANNELS  # noqa: PLC0415

    row = np.zeros(skeleton.num_channels)
    for j, joint in enumerate(skeleton.joints):
        cols = skeleton.channel_slice(j)
        for k, ch in enumerate(joint.channels):
            if ch in POSITION_CHANNELS and joint.translation == "replace":
                row[cols.start + k] = joint.offset[POSITION_CHANNELS.index(ch)]
    return row[None]


def rig_from_motion(motion, source: str = "") -> RigArrays:
    """A pipeline :class:`pipeline.io.motion.Motion` to arrays, by the pipeline's FK
    (:func:`pipeline.io.motion_fk.forward_kinematics`, world frame, metres, Z up)."""
    from pipeline.io.motion_fk import forward_kinematics  # noqa: PLC0415

    sk = motion.skeleton
    J = len(sk.joints)
    rest_p, rest_g = forward_kinematics(
        sk, rest_values(sk), world=True, end_sites=True, return_rotations=True
    )
    with_end = [j for j, joint in enumerate(sk.joints) if joint.end_site is not None]
    ends = {j: rest_p[0, J + k] for k, j in enumerate(with_end)}
    heads = rest_p[0, :J]
    pos, rot = forward_kinematics(sk, motion.values, world=True, return_rotations=True)
    return RigArrays(sk.names, sk.parents, heads, default_tails(heads, sk.parents, ends), rest_g[0],
                     pos, rot, motion.fps, source)


def motion_from_rig(rig: RigArrays, scale: float = 0.01, order: str = "ZXY"):
    """Arrays to a BVH-style pipeline :class:`Motion` (joint frames world-aligned at rest).

    Offsets are the rest head differences and end sites the tails of leaf bones, mapped to the file
    frame (Y up, ``scale`` metres per unit, centimetres by default); the root has position channels;
    every joint has rotation channels in ``order`` (intrinsic), continuous frame to frame. Its FK
    reproduces ``rig.positions`` (tested).
    """
    from pipeline.core.rotations import matrix_to_euler  # noqa: PLC0415
    from pipeline.io.motion import Joint, Motion, Skeleton, make_euler_continuous  # noqa: PLC0415
    from pipeline.io.motion_fk import FILE_TO_WORLD, world_to_file  # noqa: PLC0415

    J = len(rig.names)
    children = [[c for c in range(J) if rig.parents[c] == j] for j in range(J)]
    rot_channels = tuple(f"{a}rotation" for a in order)
    joints = []
    for j, name in enumerate(rig.names):
        p = rig.parents[j]
        offset = world_to_file(rig.rest_heads[j] - (rig.rest_heads[p] if p >= 0 else 0.0), scale)
        end = world_to_file(rig.rest_tails[j] - rig.rest_heads[j], scale) if not children[j] else None
        chans = (("Xposition", "Yposition", "Zposition") if p < 0 else ()) + rot_channels
        joints.append(Joint(name.replace(" ", "_"), int(p), offset, chans, end_site=end))
    skeleton = Skeleton(tuple(joints), scale=scale, name=rig.source)
    # world rotation of each joint frame (rest = world aligned): D_j; in the file frame M^T D M
    G = FILE_TO_WORLD.T @ rig.deltas() @ FILE_TO_WORLD
    cols = []
    for j in range(J):
        p = rig.parents[j]
        local = G[:, j] if p < 0 else np.swapaxes(G[:, p], -1, -2) @ G[:, j]
        angles = np.degrees(matrix_to_euler(local, order))
        angles = make_euler_continuous(angles, order)
        if p < 0:
            cols.append(world_to_file(rig.positions[:, j], scale))
        cols.append(angles)
    values = np.concatenate(cols, axis=1)
    return Motion(skeleton, values, 1.0 / rig.fps)


def read_motion(
    path: str, asf: str | None = None, units: str | None = None, fps: float | None = None,
    default_fps: float | None = None,
) -> RigArrays:
    """Read a BVH or an AMC (+ ASF) file with the pipeline's readers and run its FK.

    Parameters
    ----------
    path : ``.bvh`` or ``.amc`` (its ``.asf`` is ``asf`` or the single one beside it).
    asf : skeleton file for an AMC.
    units : BVH length unit (``"cm"`` default, ``"m"``, ``"mm"``); ignored for ASF/AMC.
    fps : frame rate of an AMC; None: the rate the file states (``# fps N``), else ``default_fps``,
        else 120 (CMU); ignored for BVH.
    """
    motion = _read_motion_file(path, asf, units, fps, default_fps)
    return rig_from_motion(motion, source=os.path.abspath(path))


def write_motion(rig: RigArrays, path: str, fmt: str | None = None) -> list[str]:
    """Write ``rig``'s animation as BVH (``.bvh``) or ASF/AMC (``.amc`` / ``.asf``) with the pipeline's
    writers; returns the files written."""
    return _write_motion_file(motion_from_rig(rig), path, fmt)


def _read_motion_file(path: str, asf: str | None, units: str | None, fps: float | None = None,
                      default_fps: float | None = None):
    ext = os.path.splitext(path)[1].lower()
    if ext == ".bvh":
        from pipeline.io.bvh import read_bvh  # noqa: PLC0415

        return read_bvh(path, units=units or "cm")
    if ext == ".amc":
        from pipeline.core.text import read_text  # noqa: PLC0415
        from pipeline.io.asf_amc import read_amc, stated_frame_time  # noqa: PLC0415

        if fps:
            frame_time = 1.0 / fps
        else:  # the rate the file states, else the caller's default (Blender: the scene's), else 120
            frame_time = stated_frame_time(read_text(path)) or (1.0 / default_fps if default_fps else None)
        return read_amc(path, asf or None, frame_time=frame_time)
    raise ValueError(f"{path}: unknown motion format {ext!r}; expected .bvh or .amc")


def _write_motion_file(motion, path: str, fmt: str | None, units: str = "cm") -> list[str]:
    fmt = (fmt or os.path.splitext(path)[1].lstrip(".")).lower()
    base = os.path.splitext(path)[0]
    if fmt == "bvh":
        from pipeline.io.bvh import write_bvh  # noqa: PLC0415

        write_bvh(base + ".bvh", motion, units=units)
        return [base + ".bvh"]
    if fmt in ("amc", "asf"):
        from pipeline.io.asf_amc import write_asf_amc  # noqa: PLC0415

        write_asf_amc(base + ".asf", base + ".amc", motion)
        return [base + ".asf", base + ".amc"]
    raise ValueError(f"{path}: unknown motion format {fmt!r}; expected bvh or amc")


@dataclass(frozen=True, eq=False)
class CameraArrays:
    """Cameras as arrays (OpenCV convention, DESIGN.md section 3).

    Parameters
    ----------
    names : C camera names.
    sizes : (C, 2) int, width, height in pixels.
    K : (C, 3, 3) intrinsics (pixels; pixel centres at integers).
    dist : (C, 5) distortion ``[k1, k2, p1, p2, k3]``.
    R : (C, 3, 3) world -> camera rotations.
    t : (C, 3) world -> camera translations, metres.
    fps : frame rate from the calibration's metadata (0 if unknown).
    """

    names: tuple[str, ...]
    sizes: np.ndarray
    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    fps: float = 0.0

    def save(self, path: str) -> None:
        tmp = path + ".tmp.npz"
        np.savez(tmp, names=np.array(self.names, dtype=str), sizes=self.sizes, K=self.K, dist=self.dist,
                 R=self.R, t=self.t, fps=self.fps)
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: str) -> CameraArrays:
        with np.load(path, allow_pickle=False) as z:
            return cls(tuple(str(n) for n in z["names"]), z["sizes"], z["K"], z["dist"], z["R"], z["t"],
                       float(z["fps"]))

    @classmethod
    def from_cameras(cls, cameras: Sequence, fps: float = 0.0) -> CameraArrays:
        """From pipeline :class:`pipeline.camera.model.Camera` objects."""
        return cls(
            tuple(c.name for c in cameras),
            np.array([c.size for c in cameras], dtype=np.int64),
            np.array([c.K for c in cameras]),
            np.array([c.dist for c in cameras]),
            np.array([c.R for c in cameras]),
            np.array([c.t for c in cameras]),
            float(fps or 0.0),
        )


def read_cameras(path: str) -> CameraArrays:
    """Read any calibration the pipeline imports (anipose ``calibration.toml``, Pose2Sim, Qualisys,
    caliscope, EasyMocap) into :class:`CameraArrays`."""
    try:
        from pipeline.camera.importers import load_calibration  # noqa: PLC0415
    except ImportError:  # importers not available: the anipose format only
        from pipeline.camera.calibration import read_calibration as load_calibration  # noqa: PLC0415
    calib = load_calibration(path)
    cams = calib.cameras.values() if isinstance(calib.cameras, dict) else calib.cameras
    fps = calib.metadata.get("fps", 0.0) if hasattr(calib, "metadata") else 0.0
    return CameraArrays.from_cameras(list(cams), fps=float(fps or 0.0))


def tracking_bones(joint_names, parents, positions, weights):
    """Bones of the tracking skeleton as the tracker's BVH has them: tip joints (``...End`` without
    children) are not bones but their parent's tail (BVH End Sites), and their skin weights go to
    the parent, so every vertex group has a bone in an imported tracked motion.

    Returns
    -------
    (names, parents (B,), heads (B, 3), tails (B, 3), weights (V, B)).
    """
    parents = np.asarray(parents)
    positions = np.asarray(positions, dtype=np.float64)
    weights = np.array(weights, dtype=np.float64)
    J = len(joint_names)
    has_child = np.zeros(J, bool)
    has_child[parents[parents >= 0]] = True
    tip = np.array([n.endswith("End") and not has_child[j] for j, n in enumerate(joint_names)])
    keep = np.nonzero(~tip)[0]
    index = {int(j): i for i, j in enumerate(keep)}
    ends = {}
    for j in np.nonzero(tip)[0]:
        p = int(parents[j])
        weights[:, p] += weights[:, j]
        ends.setdefault(index[p], positions[j])
    new_parents = np.array([index[int(parents[j])] if parents[j] >= 0 else -1 for j in keep])
    heads = positions[keep]
    return ([joint_names[j] for j in keep], new_parents, heads, default_tails(heads, new_parents, ends),
            weights[:, keep])


def read_subject(folder: str) -> dict[str, np.ndarray]:
    """A subject folder (:func:`pipeline.body.subject.load_subject`) as arrays for Blender: the mesh
    (``vertices`` (V, 3), ``faces`` (F, 4), ``uvs``, ``face_uvs``) and the tracking skeleton with this
    subject's proportions (``joint_names``, ``parents``, ``positions`` (J, 3)) with skin ``weights``
    (V, J)."""
    from pipeline.body.subject import load_subject  # noqa: PLC0415

    return subject_arrays(load_subject(folder))


def subject_arrays(subject) -> dict[str, np.ndarray]:
    """A :class:`pipeline.body.subject.Subject` as the arrays of :func:`read_subject`."""
    sk = subject.skeleton()
    return {"vertices": np.asarray(subject.vertices, dtype=np.float64), "faces": np.asarray(subject.faces),
            "uvs": np.asarray(subject.uvs), "face_uvs": np.asarray(subject.face_uvs),
            "joint_names": np.array(sk.joint_names, dtype=str), "parents": np.asarray(sk.parents),
            "positions": np.asarray(sk.rest_positions, dtype=np.float64),
            "weights": np.asarray(subject.skin_weights_for(sk), dtype=np.float64)}


def space_subject(space, features: dict[str, float]) -> dict[str, np.ndarray]:
    """The subject of ``features`` from a shape space (a ``ShapeSpace`` or its path), as the arrays of
    :func:`read_subject`: the body ``p = M f`` (eq. 4.3.2.1, features clipped to the population's
    ranges, no measured-residual correction, so the sliders answer at once) rigged with the tracking
    skeleton, so a tracked ``motion.bvh`` drives every bone (issue #17: the 31-bone ``cmu_mb`` rig left
    ten bones at rest)."""
    from pipeline.body import shape_space as ss  # noqa: PLC0415
    from pipeline.body.subject import feature_ranges, make_subject  # noqa: PLC0415

    if isinstance(space, (str, os.PathLike)):
        space = ss.load(space or ss.default_path())
    ranges = feature_ranges(space)
    clipped = {k: float(np.clip(v, *ranges[k])) if k in ranges else float(v) for k, v in features.items()}
    return subject_arrays(make_subject(space, clipped, iterations=0))


def describe_space(space) -> str:
    """One line: components, variance explained and the features' ranges of a shape space (or path)."""
    from pipeline.body import shape_space as ss  # noqa: PLC0415

    if isinstance(space, (str, os.PathLike)):
        space = ss.load(space or ss.default_path())
    ranges = ", ".join(f"{n} {lo:.3g}..{hi:.3g}" for n, lo, hi in
                       zip(ss.FEATURES, space.feature_low, space.feature_high, strict=True))
    share = space.info.get("variance_explained")
    explained = f" ({100 * share:.1f} % of the variance)" if share is not None else ""
    return f"{space.n_components} components{explained}; {ranges}"


FULL_TEXTURE = "texture_full.png"  # SUBJECT/texture.png (proxy atlas) on the full mesh's MakeHuman UVs
FULL_TEXTURE_SIZE = 0  # texels: 0 = as many as texture.png has


def full_mesh_texture(folder: str, size: int = FULL_TEXTURE_SIZE) -> str:
    """``SUBJECT/texture_full.png``, made from ``SUBJECT/texture.png`` when missing or older; its path.

    ``mocap texture`` blends onto the tracking proxy's xatlas atlas; the mesh Blender shows is the full
    MakeHuman mesh with MakeHuman's UVs, so the texture is carried over to those UVs first
    (:func:`pipeline.texture.session.write_full_mesh_texture`).
    """
    full = os.path.join(folder, FULL_TEXTURE)
    atlas = os.path.join(folder, "texture.png")
    if os.path.isfile(full) and (
        not os.path.isfile(atlas) or os.path.getmtime(full) >= os.path.getmtime(atlas)
    ):
        return full
    from pipeline.texture.session import write_full_mesh_texture  # noqa: PLC0415

    return str(write_full_mesh_texture(folder, full, size=size))


def save_arrays(path: str, arrays: dict[str, np.ndarray]) -> None:
    tmp = path + ".tmp.npz"
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


def load_arrays(path: str) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


# ------------------------------------------------------------------ worker (another interpreter)


def main(argv: Sequence[str] | None = None) -> int:
    """``python rigdata.py read-motion IN OUT.npz [--asf A] [--units U]`` /
    ``write-motion IN.npz OUT [--format bvh|amc]`` / ``read-cameras IN OUT.npz`` /
    ``read-subject SUBJECT OUT.npz`` / ``space-subject SPACE OUT.npz --features JSON`` /
    ``describe-space SPACE`` / ``full-texture SUBJECT [--size N]``.

    Used by the add-on when the pipeline is installed in another Python (preferences' Pipeline
    Python). Errors print one line on stderr and exit 2.
    """
    parser = argparse.ArgumentParser(prog="rigdata")
    sub = parser.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("read-motion")
    p.add_argument("inp")
    p.add_argument("out")
    p.add_argument("--asf")
    p.add_argument("--units")
    p.add_argument("--fps", type=float)
    p.add_argument("--default-fps", type=float)
    p = sub.add_parser("write-motion")
    p.add_argument("inp")
    p.add_argument("out")
    p.add_argument("--format")
    p = sub.add_parser("read-cameras")
    p.add_argument("inp")
    p.add_argument("out")
    p = sub.add_parser("read-subject")
    p.add_argument("inp")
    p.add_argument("out")
    p = sub.add_parser("space-subject")
    p.add_argument("inp")
    p.add_argument("out")
    p.add_argument("--features", default="{}", help="JSON object of features")
    p = sub.add_parser("describe-space")
    p.add_argument("inp")
    p = sub.add_parser("full-texture")
    p.add_argument("inp")
    p.add_argument("--size", type=int, default=FULL_TEXTURE_SIZE)
    args = parser.parse_args(argv)
    try:
        if args.cmd == "read-motion":
            read_motion(args.inp, asf=args.asf, units=args.units, fps=args.fps,
                        default_fps=args.default_fps).save(args.out)
        elif args.cmd == "write-motion":
            for name in write_motion(RigArrays.load(args.inp), args.out, fmt=args.format):
                print(name)
        elif args.cmd == "read-subject":
            save_arrays(args.out, read_subject(args.inp))
        elif args.cmd == "space-subject":
            save_arrays(args.out, space_subject(args.inp, json.loads(args.features)))
        elif args.cmd == "describe-space":
            print(describe_space(args.inp))
        elif args.cmd == "full-texture":
            print(full_mesh_texture(args.inp, args.size))
        else:
            read_cameras(args.inp).save(args.out)
    except (ValueError, OSError, ImportError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
