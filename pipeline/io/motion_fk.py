"""Forward kinematics of file skeletons (BVH, ASF/AMC), batched over all frames.

Conventions are those of :mod:`pipeline.io.motion`: local rotation ``R_j = A_j E_j A_j^T`` (or ``A_j E_j``),
local translation from the offset and position channels, then the chain of eq. 4.2
(``wP = prod T(theta_i) bP``): ``G_j = G_parent R_j``, ``p_j = p_parent + G_parent t_j``.
Results are in the file frame and units (``world=False``) or in the DESIGN.md world (metres, Z up,
``(x, y, z) -> scale * (x, -z, y)``).

:func:`forward_kinematics` is the batched kernel; :func:`forward_kinematics_reference` is the slow
readable per-frame loop it is tested against.
"""

from __future__ import annotations

import numpy as np

from pipeline.core.rotations import AXES, axis_rotation, euler_to_matrix
from pipeline.core.validate import as_array
from pipeline.io.motion import LENGTH_CHANNEL, POSITION_CHANNELS, Joint, Motion, Skeleton

# file frame (Y up) -> world frame (Z up): (x, y, z) -> (x, -z, y)
FILE_TO_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


_SMALL = 3  # frames up to which forward_kinematics runs the per-frame reference


def file_to_world(points: np.ndarray, scale: float) -> np.ndarray:
    """File-frame points (Y up, file units) to world points (metres, Z up).

    Parameters
    ----------
    points : (..., 3) float64, file units.
    scale : metres per file unit.

    Returns
    -------
    (..., 3) float64, metres: ``scale * (x, -z, y)``.
    """
    p = np.asarray(points, dtype=np.float64)
    return scale * np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def world_to_file(points: np.ndarray, scale: float) -> np.ndarray:
    """Inverse of :func:`file_to_world`: world metres (Z up) to file units (Y up)."""
    p = np.asarray(points, dtype=np.float64) / scale
    return np.stack([p[..., 0], p[..., 2], -p[..., 1]], axis=-1)


def axis_matrix(joint: Joint) -> np.ndarray:
    """The joint's ASF local axis ``A`` (3, 3): static-axis Euler angles ``axis`` in ``axis_order``."""
    if not joint.has_axis:
        return np.eye(3)
    return euler_to_matrix(np.radians(joint.axis), joint.axis_order, extrinsic=True)


def channel_rotation(joint: Joint, degrees: np.ndarray) -> np.ndarray:
    """``E``: the rotation of a joint's rotation channels.

    Parameters
    ----------
    joint : the joint (its rotation channel order and ``extrinsic`` flag).
    degrees : (F, k) float64, the rotation channel values in declared order, degrees.

    Returns
    -------
    (F, 3, 3) float64. Intrinsic: ``R_c1 R_c2 R_c3``; extrinsic: ``R_c3 R_c2 R_c1``.
    """
    return np.ascontiguousarray(_channel_rotation_soa(joint, degrees).transpose(2, 0, 1))


def _channel_rotation_soa(joint: Joint, degrees: np.ndarray) -> np.ndarray:
    """Fast kernel of :func:`channel_rotation` in structure-of-arrays layout (3, 3, F).

    Each elementary rotation is applied as an update of two columns (intrinsic, ``M R``) or two rows
    (extrinsic, ``R M``) of contiguous per-frame vectors instead of a full 3x3 product. Tested against
    :func:`pipeline.core.rotations.euler_to_matrix` for all orders.
    """
    rad = np.radians(np.asarray(degrees, dtype=np.float64)).T  # (k, F)
    n = rad.shape[1]
    out = np.zeros((3, 3, n))
    out[0, 0] = out[1, 1] = out[2, 2] = 1.0
    cos, sin = np.cos(rad), np.sin(rad)
    for k, ax in enumerate(joint.rotation_order):
        i = AXES[ax]
        a, b = (i + 1) % 3, (i + 2) % 3
        c, s = cos[k], sin[k]
        if joint.extrinsic:  # R_i(t) M: rows a, b
            ra, rb = out[a].copy(), out[b].copy()
            out[a] = c * ra - s * rb
            out[b] = s * ra + c * rb
        else:  # M R_i(t): columns a, b
            ca, cb = out[:, a].copy(), out[:, b].copy()
            out[:, a] = c * ca + s * cb
            out[:, b] = c * cb - s * ca
    return out


def _mm_soa(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Batched 3x3 products in (3, 3, F) layout: every term is a contiguous per-frame vector."""
    out = np.empty_like(b)
    for i in range(3):
        for k in range(3):
            out[i, k] = a[i, 0] * b[0, k] + a[i, 1] * b[1, k] + a[i, 2] * b[2, k]
    return out


def _local_soa(skeleton: Skeleton, values: np.ndarray) -> tuple[list[np.ndarray | None], np.ndarray]:
    """Local rotations per joint as (3, 3, F) (None: identity) and translations (J, 3, F)."""
    values = as_array(values, "values", shape=(None, skeleton.num_channels))
    n, nj = values.shape[0], len(skeleton.joints)
    rots: list[np.ndarray | None] = []
    trans = np.empty((nj, 3, n))
    length_of = np.zeros((nj, n))
    for j, joint in enumerate(skeleton.joints):
        cols = values[:, skeleton.channel_slice(j)]
        rot_idx = [k for k, c in enumerate(joint.channels) if c in ("Xrotation", "Yrotation", "Zrotation")]
        a = axis_matrix(joint)
        if rot_idx:
            e = _channel_rotation_soa(joint, cols[:, rot_idx])
            if joint.has_axis:
                e = np.tensordot(a, e, axes=(1, 0))  # A E
                if joint.axis_mode == "frame":
                    e = np.ascontiguousarray(np.tensordot(e, a, axes=(1, 1)).transpose(0, 2, 1))  # (A E) A^T
            rots.append(e)
        elif joint.axis_mode == "offset" and joint.has_axis:
            rots.append(np.repeat(a[:, :, None], n, axis=2))
        else:
            rots.append(None)
        t = np.repeat(joint.offset[:, None], n, axis=1)
        pos = [
            (POSITION_CHANNELS.index(c), k) for k, c in enumerate(joint.channels) if c in POSITION_CHANNELS
        ]
        if pos:
            if joint.translation == "replace":
                for axis, k in pos:
                    t[axis] = cols[:, k]
            else:
                tv = np.zeros((3, n))
                for axis, k in pos:
                    tv[axis] = cols[:, k]
                t += a @ tv
        if joint.parent >= 0:
            lp = length_of[joint.parent]
            norm = float(np.linalg.norm(joint.offset))
            if norm > 0 and np.any(lp):
                t += (joint.offset / norm)[:, None] * lp[None, :]
        if LENGTH_CHANNEL in joint.channels:
            length_of[j] = cols[:, joint.channels.index(LENGTH_CHANNEL)]
        trans[j] = t
    return rots, trans


def _rotations_aos(rots: list[np.ndarray | None], n: int) -> np.ndarray:
    """(F, J, 3, 3) rotations from per-joint (3, 3, F) ones (``None`` stands for the identity)."""
    out = np.empty((n, len(rots), 3, 3))
    for j, r in enumerate(rots):
        out[:, j] = np.eye(3) if r is None else r.transpose(2, 0, 1)
    return out


def local_transforms(skeleton: Skeleton, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations and translations of every joint at every frame.

    Parameters
    ----------
    skeleton : the file skeleton.
    values : (F, C) float64 channel values (degrees, file units).

    Returns
    -------
    rotations : (F, J, 3, 3) float64, ``R_j`` relative to the parent frame.
    translations : (F, J, 3) float64, file units, the joint's position in its parent's frame.
    """
    rots, trans = _local_soa(skeleton, values)
    return _rotations_aos(rots, trans.shape[2]), np.ascontiguousarray(trans.transpose(2, 0, 1))


def _chain_soa(
    skeleton: Skeleton, rots: list[np.ndarray | None], trans: np.ndarray
) -> tuple[list[np.ndarray | None], np.ndarray]:
    """Eq. 4.2 down the tree in (3, 3, F) / (J, 3, F) layout; None stands for the identity."""
    g: list[np.ndarray | None] = []
    p = np.empty_like(trans)
    for j, joint in enumerate(skeleton.joints):
        r = rots[j]
        if joint.parent < 0:
            g.append(r)
            p[j] = trans[j]
            continue
        gp = g[joint.parent]
        t = trans[j]
        if gp is None:
            g.append(r)
            p[j] = p[joint.parent] + t
        else:
            g.append(gp if r is None else _mm_soa(gp, r))
            p[j] = p[joint.parent] + gp[:, 0] * t[0] + gp[:, 1] * t[1] + gp[:, 2] * t[2]
    return g, p


def chain(
    skeleton: Skeleton, rotations: np.ndarray, translations: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Compose local transforms down the tree (eq. 4.2): world rotations (F, J, 3, 3), positions (F, J, 3)."""
    rots = [np.ascontiguousarray(rotations[:, j].transpose(1, 2, 0)) for j in range(rotations.shape[1])]
    g, p = _chain_soa(skeleton, rots, np.ascontiguousarray(translations.transpose(1, 2, 0)))
    return _rotations_aos(g, translations.shape[0]), np.ascontiguousarray(p.transpose(2, 0, 1))


def forward_kinematics(
    skeleton: Skeleton,
    values: np.ndarray,
    *,
    world: bool = True,
    end_sites: bool = False,
    return_rotations: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Joint positions of every frame, batched over frames (eq. 4.2).

    Parameters
    ----------
    skeleton : the file skeleton.
    values : (F, C) float64 channel values (degrees, file units).
    world : DESIGN.md world frame in metres (default) or the file frame in file units.
    end_sites : also return the end sites, appended after the J joints in joint order (only joints
        that have one).
    return_rotations : also return the world rotations (F, J, 3, 3) of the joints (same frame as the
        positions; in the world frame they are ``M G M^T`` with ``M`` the file-to-world axis change).

    Returns
    -------
    positions : (F, J [+ E], 3) float64.
    rotations : (F, J, 3, 3) float64, only with ``return_rotations``.
    """
    if not end_sites and not return_rotations and np.shape(values)[0] <= _SMALL:
        # a few frames: the per-frame loop has less overhead than the batched kernel (same results)
        return forward_kinematics_reference(
            skeleton, as_array(values, "values", shape=(None, skeleton.num_channels)), world=world
        )
    rots, trans = _local_soa(skeleton, values)
    g, p = _chain_soa(skeleton, rots, trans)
    if end_sites:
        extra = []
        for j, joint in enumerate(skeleton.joints):
            if joint.end_site is not None:
                v = np.repeat(joint.end_site[:, None], p.shape[2], axis=1)
                if LENGTH_CHANNEL in joint.channels:
                    norm = float(np.linalg.norm(joint.end_site))
                    lv = np.asarray(values)[:, skeleton.channel_slice(j)][
                        :, joint.channels.index(LENGTH_CHANNEL)
                    ]
                    if norm > 0:
                        v = v + (joint.end_site / norm)[:, None] * lv[None, :]
                gj = g[j]
                extra.append(
                    p[j] + (v if gj is None else gj[:, 0] * v[0] + gj[:, 1] * v[1] + gj[:, 2] * v[2])
                )
        if extra:
            p = np.concatenate([p, np.stack(extra)], axis=0)
    positions = p.transpose(2, 0, 1)
    positions = file_to_world(positions, skeleton.scale) if world else np.ascontiguousarray(positions)
    if not return_rotations:
        return positions
    rot = _rotations_aos(g, positions.shape[0])
    if world:
        rot = FILE_TO_WORLD @ rot @ FILE_TO_WORLD.T
    return positions, rot


def motion_positions(motion: Motion, *, world: bool = True) -> np.ndarray:
    """(F, J, 3) joint positions of a :class:`Motion` (metres, world frame by default)."""
    return forward_kinematics(motion.skeleton, motion.values, world=world)  # type: ignore[return-value]


def forward_kinematics_reference(skeleton: Skeleton, values: np.ndarray, *, world: bool = True) -> np.ndarray:
    """Slow readable reference of :func:`forward_kinematics` (joints only): a loop over frames and joints.

    Parameters and returns as :func:`forward_kinematics` without the options.
    """
    values = np.atleast_2d(np.asarray(values, dtype=np.float64))
    out = np.zeros((values.shape[0], len(skeleton.joints), 3))
    for f, row in enumerate(values):
        world_rot: list[np.ndarray] = []
        world_pos: list[np.ndarray] = []
        stretch: list[float] = []
        for j, joint in enumerate(skeleton.joints):
            ch = dict(zip(joint.channels, row[skeleton.channel_slice(j)], strict=True))
            # E: elementary rotations in declared order, about rotating (BVH) or static (ASF) axes
            e = np.eye(3)
            for c in joint.channels:
                if c.endswith("rotation"):
                    r = axis_rotation(c[0], np.radians(ch[c]))
                    e = r @ e if joint.extrinsic else e @ r
            a = axis_matrix(joint)
            local = a @ e @ a.T if joint.axis_mode == "frame" else a @ e
            t = joint.offset.copy()
            for axis, c in enumerate(POSITION_CHANNELS):
                if c in ch:
                    if joint.translation == "replace":
                        t[axis] = ch[c]
                    else:
                        t = t + a[:, axis] * ch[c]
            if joint.parent >= 0 and stretch[joint.parent] and np.linalg.norm(joint.offset) > 0:
                t = t + stretch[joint.parent] * joint.offset / np.linalg.norm(joint.offset)
            stretch.append(float(ch.get(LENGTH_CHANNEL, 0.0)))
            if joint.parent < 0:
                world_rot.append(local)
                world_pos.append(t)
            else:
                world_rot.append(world_rot[joint.parent] @ local)
                world_pos.append(world_pos[joint.parent] + world_rot[joint.parent] @ t)
        out[f] = np.array(world_pos)
    return file_to_world(out, skeleton.scale) if world else out
