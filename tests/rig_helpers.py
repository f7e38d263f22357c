"""Test rigs for retargeting: a humanoid in T-pose or A-pose with any bone names, as head/tail/roll.

The humanoid stands on the floor facing -Y (Blender's front view), Z up, metres; its left is +X.
Bone names are given by a function of the CMU MotionBuilder name, so the same body serves the
Mixamo, MPFB2 and CMU-named maps. ``Extra`` bones (a finger, a twist bone) are not in any map.
"""

from __future__ import annotations

import numpy as np

# CMU name -> (parent CMU name, head, tail); left side only, mirrored below
_CENTRE = {
    "Hips": (None, (0, 0, 1.00), (0, 0, 1.10)),
    "Spine": ("Hips", (0, 0, 1.10), (0, 0, 1.22)),
    "SpineMid": ("Spine", (0, 0, 1.22), (0, 0, 1.34)),
    "Spine1": ("SpineMid", (0, 0, 1.34), (0, 0.01, 1.50)),
    "Neck": ("Spine1", (0, 0.01, 1.50), (0, 0.0, 1.60)),
    "Head": ("Neck", (0, 0.0, 1.60), (0, 0.0, 1.80)),
}
_LEFT = {
    "LeftShoulder": ("Spine1", (0.03, 0.0, 1.45), (0.17, 0.02, 1.46)),
    "LeftArm": ("LeftShoulder", (0.17, 0.02, 1.46), (0.45, 0.02, 1.46)),
    "LeftForeArm": ("LeftArm", (0.45, 0.02, 1.46), (0.70, 0.0, 1.46)),
    "LeftHand": ("LeftForeArm", (0.70, 0.0, 1.46), (0.80, 0.0, 1.46)),
    "LeftFinger": ("LeftHand", (0.80, 0.0, 1.46), (0.85, 0.0, 1.46)),
    "LeftUpLeg": ("Hips", (0.10, 0.0, 0.95), (0.10, -0.01, 0.52)),
    "LeftLeg": ("LeftUpLeg", (0.10, -0.01, 0.52), (0.10, 0.02, 0.08)),
    "LeftFoot": ("LeftLeg", (0.10, 0.02, 0.08), (0.10, -0.12, 0.02)),
    "LeftToeBase": ("LeftFoot", (0.10, -0.12, 0.02), (0.10, -0.20, 0.02)),
}
ARM_BONES = ("LeftArm", "LeftForeArm", "LeftHand", "LeftFinger")


def _mirror(name: str) -> str:
    return name.replace("Left", "Right")


def humanoid(rename=lambda n: n, arms_down_deg: float = 0.0):
    """Bones of a humanoid: (names, parent names, heads (B, 3), tails (B, 3), rolls (B,)).

    Parameters
    ----------
    rename : CMU-style name -> the rig's bone name.
    arms_down_deg : 0 for a T-pose, 45 for an A-pose (arms turned down about the shoulder).
    """
    bones = dict(_CENTRE)
    for n, (p, h, t) in _LEFT.items():
        bones[n] = (p, h, t)
    for n, (p, h, t) in _LEFT.items():
        bones[_mirror(n)] = (
            _mirror(p) if p.startswith("Left") else p,
            (-h[0], h[1], h[2]),
            (-t[0], t[1], t[2]),
        )
    names = list(bones)
    heads = np.array([bones[n][1] for n in names], dtype=float)
    tails = np.array([bones[n][2] for n in names], dtype=float)
    a = np.radians(arms_down_deg)
    for side, sign in (("Left", 1.0), ("Right", -1.0)):
        pivot = heads[names.index(f"{side}Arm")].copy()
        # rotation about the forward axis (Y) taking +X (-X) downwards
        R = np.array([[np.cos(a), 0, sign * np.sin(a)], [0, 1, 0], [-sign * np.sin(a), 0, np.cos(a)]])
        for bn in ARM_BONES:
            i = names.index(bn.replace("Left", side))
            heads[i] = pivot + R @ (heads[i] - pivot)
            tails[i] = pivot + R @ (tails[i] - pivot)
    rolls = np.linspace(-0.6, 0.9, len(names))  # arbitrary rolls: the maths must not depend on them
    parents = [bones[n][0] for n in names]
    return (
        [rename(n) for n in names],
        [None if p is None else rename(p) for p in parents],
        heads,
        tails,
        rolls,
    )


def bone_matrix(head, tail, roll: float) -> np.ndarray:
    """(4, 4) a rest matrix with Y along head->tail, X turned by ``roll`` (any valid frame will do)."""
    y = np.asarray(tail, float) - np.asarray(head, float)
    y /= np.linalg.norm(y)
    ref = np.array([0.0, 0.0, 1.0]) if abs(y[2]) < 0.9 else np.array([0.0, -1.0, 0.0])
    x = np.cross(y, ref)
    x /= np.linalg.norm(x)
    z = np.cross(x, y)
    c, s = np.cos(roll), np.sin(roll)
    x, z = c * x + s * z, -s * x + c * z
    M = np.eye(4)
    M[:3, 0], M[:3, 1], M[:3, 2], M[:3, 3] = x, y, z, head
    return M
