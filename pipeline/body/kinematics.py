"""Forward kinematics of the body skeleton, batched over poses (thesis eq. 4.2).

A point ``bP`` fixed in joint ``j``'s frame is at ``wP = T_root T_1 ... T_j bP`` in the world, the
product running down the chain from the root to ``j`` (eq. 4.2), with the local transforms

    T_j(theta) = [ R_rest_local_j  R_dof_j(theta) | o_j ]        (4x4, homogeneous)
                 [ 0                               | 1   ]

where ``R_rest_local_j`` is joint ``j``'s rest frame in its parent's rest frame, ``o_j`` its rest
offset from the parent in the parent's frame (``BodySkeleton.rest_local_offsets``) and
``R_dof_j = R_e1(s1 q1) R_e2(s2 q2) ...`` its DOF rotations (intrinsic, see
:mod:`pipeline.body.skeleton`). The root's ``T`` holds its rest frame, rest position plus the
translation DOFs ``pose[:, 0:3]``, and its rotation DOFs.

``forward_kinematics`` returns the world transforms ``W_j = T_root ... T_j``: columns 0-2 are the
joint frame's axes in world, column 3 the joint position (metres). At pose 0, ``W_j`` is
``[rest_rotations[j] | rest_positions[j]]``. Skinning wants ``W_j(theta) W_j(0)^-1`` instead
(:func:`skinning_transforms`).
"""

from __future__ import annotations

import numpy as np

from pipeline.body.skeleton import BodySkeleton
from pipeline.core.errors import InputError
from pipeline.core.rotations import (
    axis_rotation,
    matrix_to_euler,
    matrix_to_quaternion,
    quaternion_mean,
    quaternion_to_matrix,
)

try:
    import numba

    _HAVE_NUMBA = True
except ImportError:  # pragma: no cover - numba is a pinned dependency
    _HAVE_NUMBA = False


def _mm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3x3 products in component-major layout: ``a``, ``b`` of shape (3, 3, ...) -> (3, 3, ...).

    Batched ``np.matmul`` on (N, 3, 3) stacks is slow (~1 us per product); nine contiguous
    component vectors multiply-add ~50x faster.
    """
    return a[:, 0, None] * b[None, 0] + a[:, 1, None] * b[None, 1] + a[:, 2, None] * b[None, 2]


def _mv(a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Matrix-vector products in component-major layout: (3, 3, ...) x (3, ...) -> (3, ...)."""
    return a[:, 0] * v[0] + a[:, 1] * v[1] + a[:, 2] * v[2]


def _axis_rotation_soa(axis: int, angle: np.ndarray) -> np.ndarray:
    """Elementary rotations about axis 0/1/2 in component-major layout, (3, 3, N)."""
    n = angle.shape[0]
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros((3, 3, n))
    j, k = (axis + 1) % 3, (axis + 2) % 3
    out[axis, axis] = 1.0
    out[j, j] = c
    out[k, k] = c
    out[k, j] = s
    out[j, k] = -s
    return out


def _dof_rotations_soa(poses: np.ndarray, skeleton: BodySkeleton) -> list[np.ndarray | None]:
    out: list[np.ndarray | None] = []
    for idx in skeleton.joint_dofs:
        m = None
        for i in idx:
            d = skeleton.dofs[i]
            r = _axis_rotation_soa(d.axis, d.sign * poses[:, i])
            m = r if m is None else _mm(m, r)
        out.append(m)
    return out


def dof_rotations(poses: np.ndarray, skeleton: BodySkeleton) -> np.ndarray:
    """Each joint's DOF rotation ``R_dof_j(theta)`` (identity for joints without rotation DOFs).

    Parameters
    ----------
    poses : (N, D) float64 pose vectors.
    skeleton : the skeleton that defines the DOFs.

    Returns
    -------
    (N, J, 3, 3) float64.
    """
    poses = skeleton.check_poses(poses)
    out = np.broadcast_to(np.eye(3), (poses.shape[0], skeleton.n_joints, 3, 3)).copy()
    for j, m in enumerate(_dof_rotations_soa(poses, skeleton)):
        if m is not None:
            out[:, j] = np.moveaxis(m, -1, 0)
    return out


def _bone_scale(bone_lengths: np.ndarray | None, skeleton: BodySkeleton, n: int) -> np.ndarray | None:
    """(J, N) factors that stretch each rest offset to the requested bone length, or None."""
    if bone_lengths is None:
        return None
    lengths = np.asarray(bone_lengths, dtype=np.float64)
    J = skeleton.n_joints
    if lengths.shape not in ((J,), (n, J)) or not np.all(np.isfinite(lengths)):
        raise InputError(f"expected finite ({J},) or ({n}, {J}), got {lengths.shape}", field="bone_lengths")
    rest = skeleton.bone_lengths
    zero = rest < 1e-12  # the root (entry ignored) and any zero-length bone
    fixed = zero.copy()
    fixed[0] = False
    if np.any(np.abs(np.broadcast_to(lengths, (n, J))[:, fixed]) > 1e-12):
        raise InputError("a bone of zero rest length cannot be given a length", field="bone_lengths")
    scale = np.where(zero, 1.0, lengths / np.where(zero, 1.0, rest))
    return np.broadcast_to(scale, (n, J)).T


def forward_kinematics(
    poses: np.ndarray,
    skeleton: BodySkeleton,
    bone_lengths: np.ndarray | None = None,
    *,
    method: str = "auto",
) -> np.ndarray:
    """World transforms of every joint for a batch of poses (eq. 4.2), batched over poses.

    Parameters
    ----------
    poses : (N, D) float64 pose vectors (a single (D,) pose is accepted as N = 1).
    skeleton : :class:`~pipeline.body.skeleton.BodySkeleton`; its rest positions give the bone
        directions and, unless ``bone_lengths`` is given, the bone lengths.
    bone_lengths : optional (J,) or (N, J) float64 metres, each joint's distance from its parent
        (root entry ignored): stretches every bone along its rest direction, per pose if (N, J).
        Equivalent to ``skeleton.with_bone_lengths(lengths)``; for skinning use that skeleton, whose
        rest transforms match.
    method : ``"auto"`` (numba when importable), ``"numba"`` (a compiled serial loop over poses and
        joints; ~15x faster than numpy for 200 poses) or ``"numpy"`` (vectorised over poses, one
        joint at a time). Both agree with
        :func:`forward_kinematics_reference` to rounding.

    Returns
    -------
    (N, J, 4, 4) float64 homogeneous world-from-joint transforms (rotation = the joint frame's axes in
    world, translation = joint position in metres).
    """
    poses = skeleton.check_poses(poses)
    n = poses.shape[0]
    scale = _bone_scale(bone_lengths, skeleton, n)
    if method not in ("auto", "numba", "numpy"):
        raise InputError(f"method must be 'auto', 'numba' or 'numpy', not {method!r}", field="method")
    if method == "numpy" or not _HAVE_NUMBA:
        return _fk_numpy(poses, skeleton, scale)
    starts, dof_idx, dof_axis, dof_sign = _dof_table(skeleton)
    out = np.empty((n, skeleton.n_joints, 4, 4))
    _fk_kernel(
        np.ascontiguousarray(poses),
        np.ascontiguousarray(skeleton.parents),
        np.ascontiguousarray(skeleton.rest_local_rotations),
        np.ascontiguousarray(skeleton.rest_local_offsets),
        starts,
        dof_idx,
        dof_axis,
        dof_sign,
        np.ones((skeleton.n_joints, 1)) if scale is None else np.ascontiguousarray(scale),
        out,
    )
    return out


def _dof_table(skeleton: BodySkeleton) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rotation DOFs per joint as compressed rows: joint j uses entries starts[j]:starts[j+1]."""
    idx = [i for dofs in skeleton.joint_dofs for i in dofs]
    starts = np.cumsum([0] + [len(d) for d in skeleton.joint_dofs]).astype(np.int64)
    return (
        starts,
        np.array(idx, dtype=np.int64),
        np.array([skeleton.dofs[i].axis for i in idx], dtype=np.int64),
        np.array([skeleton.dofs[i].sign for i in idx], dtype=np.float64),
    )


if _HAVE_NUMBA:

    @numba.njit(cache=True)
    def _fk_kernel(
        poses, parents, local_rot, offsets, starts, dof_idx, dof_axis, dof_sign, scale, out
    ):  # pragma: no cover
        n_poses = poses.shape[0]
        n_joints = parents.shape[0]
        per_pose_scale = scale.shape[1] > 1
        m = np.empty((3, 3))
        for n in range(n_poses):
            for j in range(n_joints):
                for a in range(3):
                    for b in range(3):
                        m[a, b] = local_rot[j, a, b]
                # post-multiply by the DOF rotations R_e1(s1 q1) R_e2(s2 q2) ...: each elementary
                # rotation about axis i mixes columns i+1 and i+2
                for r in range(starts[j], starts[j + 1]):
                    ang = dof_sign[r] * poses[n, dof_idx[r]]
                    c = np.cos(ang)
                    s = np.sin(ang)
                    cj = (dof_axis[r] + 1) % 3
                    ck = (dof_axis[r] + 2) % 3
                    for a in range(3):
                        x = m[a, cj]
                        y = m[a, ck]
                        m[a, cj] = c * x + s * y
                        m[a, ck] = -s * x + c * y
                p = parents[j]
                sc = scale[j, n] if per_pose_scale else scale[j, 0]
                if p < 0:
                    for a in range(3):
                        for b in range(3):
                            out[n, j, a, b] = m[a, b]
                        out[n, j, a, 3] = offsets[j, a] + poses[n, a]
                else:
                    for a in range(3):
                        for b in range(3):
                            out[n, j, a, b] = (
                                out[n, p, a, 0] * m[0, b]
                                + out[n, p, a, 1] * m[1, b]
                                + out[n, p, a, 2] * m[2, b]
                            )
                        out[n, j, a, 3] = out[n, p, a, 3] + sc * (
                            out[n, p, a, 0] * offsets[j, 0]
                            + out[n, p, a, 1] * offsets[j, 1]
                            + out[n, p, a, 2] * offsets[j, 2]
                        )
                out[n, j, 3, 0] = 0.0
                out[n, j, 3, 1] = 0.0
                out[n, j, 3, 2] = 0.0
                out[n, j, 3, 3] = 1.0


def _fk_numpy(poses: np.ndarray, skeleton: BodySkeleton, scale: np.ndarray | None) -> np.ndarray:
    """Vectorised numpy forward kinematics (component-major arrays, one joint at a time)."""
    n = poses.shape[0]
    J = skeleton.n_joints
    local_rot = skeleton.rest_local_rotations[..., None]  # (J, 3, 3, 1)
    offsets = skeleton.rest_local_offsets  # (J, 3)
    rdof = _dof_rotations_soa(poses, skeleton)
    # component-major working arrays: rotations (J, 3, 3, N), positions (J, 3, N)
    world_rot = np.empty((J, 3, 3, n))
    world_pos = np.empty((J, 3, n))
    world_rot[0] = local_rot[0] if rdof[0] is None else _mm(local_rot[0], rdof[0])
    world_pos[0] = offsets[0][:, None] + poses[:, 0:3].T
    parents = skeleton.parents
    for j in range(1, J):
        p = parents[j]
        # eq. 4.2: W_j = W_p T_j
        off = offsets[j][:, None] if scale is None else offsets[j][:, None] * scale[j]
        world_pos[j] = world_pos[p] + _mv(world_rot[p], off)
        local = local_rot[j] if rdof[j] is None else _mm(local_rot[j], rdof[j])
        world_rot[j] = _mm(world_rot[p], local)
    out = np.zeros((n, J, 4, 4))
    out[..., :3, :3] = np.moveaxis(world_rot, -1, 0)
    out[..., :3, 3] = np.moveaxis(world_pos, -1, 0)
    out[..., 3, 3] = 1.0
    return out


def forward_kinematics_reference(
    poses: np.ndarray, skeleton: BodySkeleton, bone_lengths: np.ndarray | None = None
) -> np.ndarray:
    """Readable per-pose reference of :func:`forward_kinematics`: eq. 4.2 with explicit 4x4 products.

    Same parameters and result; slow (a Python loop over poses and joints). Kept to test the
    vectorised version against.
    """
    poses = skeleton.check_poses(poses)
    J = skeleton.n_joints
    out = np.zeros((poses.shape[0], J, 4, 4))
    if bone_lengths is not None:
        lengths = np.broadcast_to(np.asarray(bone_lengths, dtype=np.float64), (poses.shape[0], J))
    for n, pose in enumerate(poses):
        for j in range(J):
            # the local transform T_j(theta)
            r = np.eye(3)
            for i in skeleton.joint_dofs[j]:
                d = skeleton.dofs[i]
                r = r @ axis_rotation("XYZ"[d.axis], d.sign * pose[i])
            t = np.eye(4)
            p = skeleton.parents[j]
            if p < 0:
                t[:3, :3] = skeleton.rest_rotations[j] @ r
                t[:3, 3] = skeleton.rest_positions[j] + pose[0:3]
                out[n, j] = t
            else:
                rp = skeleton.rest_rotations[p]
                t[:3, :3] = rp.T @ skeleton.rest_rotations[j] @ r
                bone = skeleton.rest_positions[j] - skeleton.rest_positions[p]
                if bone_lengths is not None and np.linalg.norm(bone) > 1e-12:
                    bone = bone / np.linalg.norm(bone) * lengths[n, j]
                t[:3, 3] = rp.T @ bone
                out[n, j] = out[n, p] @ t  # wP = T_root ... T_p T_j bP
    return out


def joint_positions(poses: np.ndarray, skeleton: BodySkeleton) -> np.ndarray:
    """World joint positions for a batch of poses.

    Parameters
    ----------
    poses : (N, D) float64 pose vectors.
    skeleton : the skeleton.

    Returns
    -------
    (N, J, 3) float64, metres, world frame.
    """
    return forward_kinematics(poses, skeleton)[..., :3, 3]


def rest_transforms(skeleton: BodySkeleton) -> np.ndarray:
    """``W_j(0)``: the world transforms of the rest pose, (J, 4, 4) float64."""
    out = np.zeros((skeleton.n_joints, 4, 4))
    out[:, :3, :3] = skeleton.rest_rotations
    out[:, :3, 3] = skeleton.rest_positions
    out[:, 3, 3] = 1.0
    return out


def skinning_transforms(world: np.ndarray, skeleton: BodySkeleton) -> np.ndarray:
    """Transforms that carry rest-pose points to the posed body: ``W_j(theta) W_j(0)^-1`` (eq. 4.3).

    Parameters
    ----------
    world : (N, J, 4, 4) float64, from :func:`forward_kinematics`.
    skeleton : the skeleton ``world`` was computed with.

    Returns
    -------
    (N, J, 4, 4) float64; identity for every joint at pose 0.
    """
    rest = rest_transforms(skeleton)
    inv = np.zeros_like(rest)
    rt = np.swapaxes(rest[:, :3, :3], -1, -2)
    inv[:, :3, :3] = rt
    inv[:, :3, 3] = -(rt @ rest[:, :3, 3, None])[..., 0]
    inv[:, 3, 3] = 1.0
    world = np.asarray(world, dtype=np.float64)
    if world.ndim != 4 or world.shape[1:] != (skeleton.n_joints, 4, 4):
        raise InputError(f"expected (N, {skeleton.n_joints}, 4, 4), got {world.shape}", field="world")
    n = world.shape[0]
    out = np.empty_like(world)
    # one (4N x 4) @ (4 x 4) product per joint: much faster than a batched matmul of 4x4 stacks
    for j in range(skeleton.n_joints):
        out[:, j] = (world[:, j].reshape(4 * n, 4) @ inv[j]).reshape(n, 4, 4)
    return out


def _joint_rotation_matrices(angles: np.ndarray, axes: str, signs: np.ndarray) -> np.ndarray:
    """(M, k) DOF angles of one joint -> (M, 3, 3) rotations ``R_e1(s1 q1) ... R_ek(sk qk)``."""
    m = None
    for c in range(len(axes)):
        r = axis_rotation(axes[c], signs[c] * angles[:, c])
        m = r if m is None else m @ r
    return m


def pose_mean(poses: np.ndarray, skeleton: BodySkeleton, weights: np.ndarray | None = None) -> np.ndarray:
    """Rotation-aware weighted mean of pose vectors (e.g. a particle filter's posterior mean).

    Translations and 1-DOF joints are averaged linearly. Each joint with 2 or 3 rotation DOFs is
    averaged as a rotation: its DOF angles become matrices, their weighted quaternion mean
    (:func:`pipeline.core.rotations.quaternion_mean`) is decomposed back into the joint's DOFs with
    the heaviest pose as the reference branch, so the result is continuous with the poses and
    correct across the +-pi wrap (the mean of yaw 179 and -179 degrees is 180, not 0). For a 2-DOF
    joint the mean rotation is projected onto its two DOFs (the twist about the missing axis is
    dropped).

    Parameters
    ----------
    poses : (M, D) float64 pose vectors.
    skeleton : the skeleton defining the DOFs.
    weights : (M,) non-negative weights, normalised here; uniform if ``None``.

    Returns
    -------
    (D,) float64 mean pose.
    """
    poses = skeleton.check_poses(poses)
    m = poses.shape[0]
    if weights is None:
        w = np.full(m, 1.0 / m)
    else:
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != (m,) or np.any(w < 0) or not np.all(np.isfinite(w)) or w.sum() <= 0:
            raise InputError(f"expected ({m},) non-negative weights with a positive sum", field="weights")
        w = w / w.sum()
    out = w @ poses
    best = poses[int(np.argmax(w))]
    for idx in skeleton.joint_dofs:
        if len(idx) < 2:
            continue
        idx = list(idx)
        axes = "".join("XYZ"[skeleton.dofs[i].axis] for i in idx)
        signs = np.array([skeleton.dofs[i].sign for i in idx])
        mats = _joint_rotation_matrices(poses[:, idx], axes, signs)
        mean = quaternion_to_matrix(quaternion_mean(matrix_to_quaternion(mats), w))
        order = axes + "".join(sorted((c for c in "XYZ" if c not in axes), key=lambda c: c == "Z"))
        ref = np.zeros(3)
        ref[: len(idx)] = signs * best[idx]
        ang = matrix_to_euler(mean, order, reference=ref)
        out[idx] = ang[: len(idx)] * signs
    return out
