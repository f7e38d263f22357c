"""Zero-phase low-pass filtering of a motion's curves (Butterworth, forward and backward).

``scipy.signal.butter`` designs an order-``order`` low-pass at ``cutoff`` Hz for the motion's frame
rate; ``scipy.signal.filtfilt`` runs it forwards and backwards (no lag, squared magnitude response).
Position channels are filtered as they are; each joint's rotation is filtered as its local
quaternion (signs made continuous frame to frame, renormalised after), which is free of the Euler
wrap-arounds and gimbal flips that filtering angle channels directly would smear. The motion must
be BVH-native (:func:`pipeline.io.bvh.to_bvh_motion`): rotation channels are intrinsic Euler angles.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import butter, filtfilt

from pipeline.core.errors import InputError
from pipeline.core.rotations import (
    euler_to_matrix,
    matrix_to_euler,
    matrix_to_quaternion,
    quaternion_to_matrix,
)
from pipeline.io.motion import POSITION_CHANNELS, Motion, make_euler_continuous


def lowpass(values: np.ndarray, fps: float, cutoff: float, order: int = 2) -> np.ndarray:
    """Zero-phase Butterworth low-pass of ``values`` (F, ...) along frames.

    Raises
    ------
    InputError if ``cutoff`` is not below the Nyquist frequency ``fps / 2``.
    """
    if not (0 < cutoff < fps / 2):
        raise InputError(f"must be between 0 and half the frame rate ({fps / 2:g} Hz), got {cutoff:g}",
                         field="lowpass")  # fmt: skip
    b, a = butter(order, cutoff / (fps / 2))
    padlen = min(3 * max(len(a), len(b)), len(values) - 1)
    return filtfilt(b, a, values, axis=0, padlen=padlen)


def continuous_signs(q: np.ndarray) -> np.ndarray:
    """(F, ..., 4) quaternions with signs flipped so each is in the previous frame's hemisphere."""
    q = np.array(q, dtype=np.float64, copy=True)
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    flips = np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)
    q[1:] *= flips[..., None]
    return q


def lowpass_motion(motion: Motion, cutoff: float, order: int = 2) -> Motion:
    """The motion with every channel low-passed at ``cutoff`` Hz (module docstring)."""
    if motion.num_frames < 4:
        return motion
    skel = motion.skeleton
    values = motion.values.copy()
    for j, joint in enumerate(skel.joints):
        cols = skel.channel_slice(j)
        rot = [cols.start + k for k, c in enumerate(joint.channels) if c.endswith("rotation")]
        pos = [cols.start + k for k, c in enumerate(joint.channels) if c in POSITION_CHANNELS]
        if pos:
            values[:, pos] = lowpass(values[:, pos], motion.fps, cutoff, order)
        if len(rot) == 3:
            ordr = joint.rotation_order
            q = continuous_signs(matrix_to_quaternion(euler_to_matrix(np.radians(values[:, rot]), ordr)))
            q = lowpass(q, motion.fps, cutoff, order)
            q /= np.linalg.norm(q, axis=-1, keepdims=True)
            angles = np.degrees(matrix_to_euler(quaternion_to_matrix(q), ordr))
            values[:, rot] = make_euler_continuous(angles, ordr)
        elif rot:
            values[:, rot] = lowpass(values[:, rot], motion.fps, cutoff, order)
    return Motion(skel, values, motion.frame_time)
