"""Retarget a motion clip (BVH or ASF/AMC, CMU naming) onto the 25-DOF body skeleton.

The source clip is put through its own forward kinematics (pipeline/io/motion_fk.py) into the world
frame of DESIGN.md section 3. For every frame we then look for the pose vector of our skeleton whose
bone *directions* match the source's (bones mapped by name), by bounded non-linear least squares
warm-started from the previous frame:

- torso: pelvis -> chest direction, the hip line (right hip -> left hip) and the shoulder line;
- head: chest -> neck and neck -> head directions;
- limbs: upper arm, forearm, thigh and calf directions (the forearm / calf also fix the twist of the
  upper arm / thigh when the elbow / knee is bent);
- a small pull of every angle towards the previous frame resolves what the joints leave free (head
  twist, twist of a straight limb).

Root translation follows the source pelvis scaled by the ratio of leg lengths (subject / source), so
the pelvis-height relation and stride are kept; the clip's mean horizontal position is moved to the
origin (the centre of the camera ring) and the height is set so the feet stand on the floor.
Joint limits bound the solution, so ground truth is always a pose the tracker can represent.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping

import numpy as np
from scipy.optimize import least_squares

from pipeline.body.kinematics import joint_positions
from pipeline.body.limits import JointLimits
from pipeline.body.skeleton import BodySkeleton
from pipeline.core.errors import InputError
from pipeline.core.progress import Progress, report
from pipeline.io.motion import Motion
from pipeline.io.motion_fk import motion_positions

log = logging.getLogger(__name__)

# Our joint -> names the same place has in common exporters (CMU BVH / MotionBuilder, CMU ASF,
# 3ds Max biped-style, Mixamo after its "mixamorig:" prefix is stripped, DAZ).
ALIASES: Mapping[str, tuple[str, ...]] = {
    "Hips": ("Hips", "root", "hip", "Pelvis"),
    "Spine1": ("Spine1", "thorax", "Chest2", "Chest", "chest", "Spine2"),
    "Neck": ("Neck", "lowerneck", "neck"),
    "Head": ("Head", "head"),
    "LeftArm": ("LeftArm", "lhumerus", "LeftShoulder_", "lShldr", "LeftUpperArm"),
    "LeftForeArm": ("LeftForeArm", "lradius", "LeftElbow", "lForeArm"),
    "LeftHand": ("LeftHand", "lwrist", "LeftWrist", "lHand"),
    "RightArm": ("RightArm", "rhumerus", "RightShoulder_", "rShldr", "RightUpperArm"),
    "RightForeArm": ("RightForeArm", "rradius", "RightElbow", "rForeArm"),
    "RightHand": ("RightHand", "rwrist", "RightWrist", "rHand"),
    "LeftUpLeg": ("LeftUpLeg", "lfemur", "LeftHip", "lThigh", "LeftUpperLeg"),
    "LeftLeg": ("LeftLeg", "ltibia", "LeftKnee", "lShin", "LeftLowerLeg"),
    "LeftFoot": ("LeftFoot", "lfoot", "LeftAnkle", "lFoot"),
    "RightUpLeg": ("RightUpLeg", "rfemur", "RightHip", "rThigh", "RightUpperLeg"),
    "RightLeg": ("RightLeg", "rtibia", "RightKnee", "rShin", "RightLowerLeg"),
    "RightFoot": ("RightFoot", "rfoot", "RightAnkle", "rFoot"),
}

# (from, to) joint pairs whose directions are matched, with weights.
BONES: tuple[tuple[str, str, float], ...] = (
    ("Hips", "Spine1", 2.0),
    ("RightUpLeg", "LeftUpLeg", 2.0),
    ("RightArm", "LeftArm", 1.5),
    ("Spine1", "Neck", 1.0),
    ("Neck", "Head", 1.0),
    ("LeftArm", "LeftForeArm", 1.0),
    ("LeftForeArm", "LeftHand", 1.0),
    ("RightArm", "RightForeArm", 1.0),
    ("RightForeArm", "RightHand", 1.0),
    ("LeftUpLeg", "LeftLeg", 1.0),
    ("LeftLeg", "LeftFoot", 1.0),
    ("RightUpLeg", "RightLeg", 1.0),
    ("RightLeg", "RightFoot", 1.0),
)
SMOOTHNESS = 0.05  # weight of the pull towards the previous frame's angles (per radian)


# our upper limb joint -> the joint its bone ends at (whose parent it is in every exporter's skeleton)
_UPPER_OF = {"LeftArm": "LeftForeArm", "RightArm": "RightForeArm", "LeftUpLeg": "LeftLeg",
             "RightUpLeg": "RightLeg"}


def _strip(name: str) -> str:
    return name.split(":")[-1].split("|")[-1]


def map_joints(source_names: list[str], parents: list[int] | None = None) -> dict[str, int]:
    """Our joint name -> index of the source joint at the same place, for every joint we can map.

    By name first (:data:`ALIASES`). With ``parents`` (the source's parent index per joint), an
    upper arm or thigh no name matched is the parent of the elbow / knee that was matched: the 3ds Max
    naming of CMU 131_01 calls the upper arm ``LeftShoulder`` (the clavicle is ``LeftCollar``),
    which in the MotionBuilder naming is the clavicle, so the name cannot decide.

    Raises
    ------
    InputError naming the joints that cannot be found.
    """
    stripped = [_strip(n) for n in source_names]
    lower = [s.lower() for s in stripped]
    found: dict[str, int] = {}
    for ours, names in ALIASES.items():
        for cand in names:
            if cand in stripped:
                found[ours] = stripped.index(cand)
                break
            if cand.lower() in lower:
                found[ours] = lower.index(cand.lower())
                break
    if parents is not None:
        for upper, lower_limb in _UPPER_OF.items():
            if upper not in found and lower_limb in found and parents[found[lower_limb]] >= 0:
                found[upper] = int(parents[found[lower_limb]])
    needed = {a for a, _, _ in BONES} | {b for _, b, _ in BONES}
    missing = sorted(needed - set(found))
    if missing:
        raise InputError(
            f"cannot map joint(s) {', '.join(missing)} of the body onto the clip's joints "
            f"({', '.join(source_names[:12])}...)",
            field="joints",
        )
    return found


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _leg_length(pos: np.ndarray, idx: Mapping[str, int]) -> float:
    return float(
        np.linalg.norm(pos[..., idx["LeftUpLeg"], :] - pos[..., idx["LeftLeg"], :], axis=-1).mean()
        + np.linalg.norm(pos[..., idx["LeftLeg"], :] - pos[..., idx["LeftFoot"], :], axis=-1).mean()
    )


def retarget(
    motion: Motion,
    skeleton: BodySkeleton,
    limits: JointLimits,
    *,
    centre: bool = True,
    progress: Progress | None = None,
) -> np.ndarray:
    """Pose vectors of ``skeleton`` that reproduce ``motion`` frame by frame.

    Parameters
    ----------
    motion : the source clip (any frame rate; resample before calling).
    skeleton : the subject's body skeleton (its rest positions set the proportions).
    limits : joint limits bounding the solution.
    centre : move the clip's mean horizontal pelvis position to the world origin.
    progress : optional callback ``(done, total, message)``.

    Returns
    -------
    (F, D) float64 pose vectors.
    """
    src = motion_positions(motion)  # (F, Js, 3) metres, world
    idx = map_joints(list(motion.skeleton.names), [j.parent for j in motion.skeleton.joints])
    ours = {n: skeleton.index(n) for n in idx}
    pairs_src = np.array([[idx[a], idx[b]] for a, b, _ in BONES])
    pairs_our = np.array([[ours[a], ours[b]] for a, b, _ in BONES])
    weights = np.repeat(np.array([w for _, _, w in BONES]), 3)
    target_dirs = _unit(src[:, pairs_src[:, 1]] - src[:, pairs_src[:, 0]])  # (F, B, 3)

    rest = skeleton.rest_positions
    our_idx = {n: i for n, i in ours.items()}
    ratio = _leg_length(rest, our_idx) / max(_leg_length(src, idx), 1e-9)
    pelvis = src[:, idx["Hips"]] * ratio  # scaled source pelvis path
    if centre:
        pelvis[:, :2] -= pelvis[:, :2].mean(axis=0)

    D = skeleton.n_dofs
    lo, hi = limits.lower.copy(), limits.upper.copy()
    rot = np.arange(3, D)
    lo_r, hi_r = lo[rot], hi[rot]
    F = motion.num_frames
    out = np.zeros((F, D))
    prev = np.clip(np.zeros(len(rot)), lo_r, hi_r)
    eps = 1e-6

    for f in range(F):
        trans = pelvis[f] - rest[0]
        tgt = target_dirs[f]

        def residual(q: np.ndarray, trans=trans, tgt=tgt, prev=prev) -> np.ndarray:
            return _residuals(q[None], trans, tgt, prev)[0]

        def jac(q: np.ndarray, trans=trans, tgt=tgt, prev=prev) -> np.ndarray:
            qs = np.repeat(q[None], len(q) + 1, axis=0)
            qs[1:] += eps * np.eye(len(q))
            r = _residuals(qs, trans, tgt, prev)
            return ((r[1:] - r[0]) / eps).T

        def _residuals(qs: np.ndarray, trans, tgt, prev) -> np.ndarray:
            poses = np.zeros((len(qs), D))
            poses[:, 0:3] = trans
            poses[:, 3:] = qs
            p = joint_positions(poses, skeleton)
            d = _unit(p[:, pairs_our[:, 1]] - p[:, pairs_our[:, 0]])
            r_dir = ((d - tgt[None]) * weights.reshape(-1, 3)[None]).reshape(len(qs), -1)
            return np.concatenate([r_dir, SMOOTHNESS * (qs - prev[None])], axis=1)

        # Solve for the offset from the middle of the joint ranges: least_squares sizes its first
        # trust region by |x0|, which would be tiny for a start near the zero pose.
        mid = 0.5 * (lo_r + hi_r)
        x0 = np.clip(prev, lo_r + 1e-9, hi_r - 1e-9) - mid
        sol = least_squares(
            lambda z, mid=mid: residual(z + mid),
            x0,
            jac=lambda z, mid=mid: jac(z + mid),
            bounds=(lo_r - mid, hi_r - mid),
            method="trf",
            xtol=1e-8,
            max_nfev=60,
        )
        out[f, 0:3] = trans
        out[f, 3:] = sol.x + mid
        prev = out[f, 3:]
        report(progress, f + 1, F, "retargeting")

    # feet on the floor: the lower foot joint stands, on the median frame, at its rest height
    feet = [skeleton.index("LeftFoot"), skeleton.index("RightFoot")]
    z = joint_positions(out, skeleton)[:, feet, 2].min(axis=1)
    out[:, 2] += rest[feet, 2].min() - float(np.median(z))
    return out


def resample(motion: Motion, fps: float) -> Motion:
    """The clip at ``fps`` frames per second (channels interpolated linearly, Euler angles unwrapped).

    Linear interpolation of Euler channels is adequate between frames at 120 fps mocap rates.
    """
    if not fps > 0:
        raise InputError(f"fps must be positive, got {fps}", field="fps")
    if abs(motion.fps - fps) < 1e-9:
        return motion
    t_src = np.arange(motion.num_frames) * motion.frame_time
    n = int(np.floor(t_src[-1] * fps + 1e-9)) + 1
    t = np.arange(n) / fps
    vals = np.unwrap(np.radians(motion.values), axis=0)  # unwrap is harmless on translations in this scale
    vals = np.degrees(vals)
    # translations must not be unwrapped: take them untouched
    rot_cols = _rotation_columns(motion)
    vals[:, ~rot_cols] = motion.values[:, ~rot_cols]
    res = np.stack([np.interp(t, t_src, vals[:, c]) for c in range(vals.shape[1])], axis=1)
    return Motion(motion.skeleton, res, 1.0 / fps)


def _rotation_columns(motion: Motion) -> np.ndarray:
    cols = np.zeros(motion.skeleton.num_channels, dtype=bool)
    k = 0
    for joint in motion.skeleton.joints:
        for ch in joint.channels:
            cols[k] = ch.endswith("rotation")
            k += 1
    return cols
