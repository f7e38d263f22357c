"""Pose vectors of the body skeleton -> a file :class:`~pipeline.io.motion.Motion` (BVH, ASF/AMC).

The exported skeleton has the body's joints with their rest offsets (the subject's proportions) and
*identity rest orientations*: a joint's channels are the rotation that takes its rest-pose
orientation to the posed one, relative to its parent, in the file's axes (Y up,
``(x, y, z)_world = (x, -z, y)_file``, DESIGN.md section 3). Joints named ``...End`` (tips without
DOFs) become BVH End Sites. Root position channels carry the absolute pelvis position, so the BVH's
forward kinematics reproduces :func:`pipeline.body.kinematics.joint_positions` exactly, which is what
Blender's importer then shows (tested).
"""

from __future__ import annotations

import numpy as np

from pipeline.body.kinematics import forward_kinematics
from pipeline.body.skeleton import BodySkeleton
from pipeline.core.rotations import matrix_to_euler
from pipeline.io.motion import Joint, Motion, Skeleton, make_euler_continuous
from pipeline.io.motion_fk import FILE_TO_WORLD, world_to_file

ROTATION = ("Zrotation", "Xrotation", "Yrotation")  # intrinsic "ZXY", the BVH writer's default
POSITION = ("Xposition", "Yposition", "Zposition")


def _is_tip(skeleton: BodySkeleton, j: int) -> bool:
    return skeleton.joint_names[j].endswith("End") and not skeleton.children[j]


def file_skeleton(skeleton: BodySkeleton, scale: float = 0.01) -> tuple[Skeleton, list[int]]:
    """The file skeleton for ``skeleton`` and the body joint index of each file joint.

    Parameters
    ----------
    skeleton : the body skeleton (its rest positions become the offsets).
    scale : metres per file length unit (0.01: centimetres).
    """
    keep = [j for j in range(skeleton.n_joints) if not _is_tip(skeleton, j)]
    new_index = {j: i for i, j in enumerate(keep)}
    rest = skeleton.rest_positions
    joints = []
    for j in keep:
        p = int(skeleton.parents[j])
        offset = rest[j] if p < 0 else rest[j] - rest[p]
        tips = [c for c in skeleton.children[j] if _is_tip(skeleton, c)]
        end = world_to_file(rest[tips[0]] - rest[j], scale) if tips else None
        joints.append(
            Joint(
                name=skeleton.joint_names[j],
                parent=-1 if p < 0 else new_index[p],
                offset=world_to_file(offset, scale),
                channels=(POSITION + ROTATION) if p < 0 else ROTATION,
                end_site=end,
            )
        )
    return Skeleton(tuple(joints), scale=scale, name=skeleton.name), keep


def poses_to_motion(poses: np.ndarray, skeleton: BodySkeleton, fps: float, scale: float = 0.01) -> Motion:
    """A file motion whose forward kinematics equals the body's for every pose.

    Parameters
    ----------
    poses : (F, D) pose vectors.
    skeleton : the body skeleton.
    fps : frame rate.
    scale : metres per file unit.

    Returns
    -------
    :class:`Motion` with ``Zrotation Xrotation Yrotation`` channels (Euler angles continuous frame to
    frame) and root position channels.
    """
    poses = skeleton.check_poses(poses)
    fskel, keep = file_skeleton(skeleton, scale)
    world = forward_kinematics(poses, skeleton)  # (F, J, 4, 4)
    # rotation from the rest orientation to the posed one, world axes: G_j = W_j R_rest_j^T
    glob = world[..., :3, :3] @ np.swapaxes(skeleton.rest_rotations, -1, -2)[None]
    cols = []
    for i, j in enumerate(keep):
        p = int(skeleton.parents[j])
        local = glob[:, j] if p < 0 else np.swapaxes(glob[:, p], -1, -2) @ glob[:, j]
        in_file = FILE_TO_WORLD.T @ local @ FILE_TO_WORLD
        ang = np.degrees(matrix_to_euler(in_file, "ZXY"))
        ang = make_euler_continuous(ang, "ZXY")
        if i == 0:
            cols.append(world_to_file(world[:, j, :3, 3], scale))
        cols.append(ang)
    return Motion(fskel, np.concatenate(cols, axis=1), 1.0 / float(fps))
