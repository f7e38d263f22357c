"""Analytic two-bone inverse kinematics (hip - knee - ankle), batched over frames.

The hip stays; the ankle moves to the target (or as near as the leg reaches); the knee stays in
the plane through hip, target and its old position (the leg's swivel is kept). Bone lengths are
those of the input (they are constant in a motion's FK). With ``a = |K - H|``, ``b = |A - K|``,
``d = |T - H|`` (clamped to ``[|a - b|, a + b]``), the law of cosines gives the hip angle
``cos(alpha) = (a^2 + d^2 - b^2) / (2 a d)`` and ``K' = H + a (cos(alpha) u + sin(alpha) n)`` with
``u`` the unit hip-to-target direction and ``n`` the unit part of ``K - H`` normal to ``u``.

The rotations that realise it: the thigh turns by the smallest rotation taking ``K - H`` onto
``K' - H``; the shin (after inheriting the thigh's turn) by the smallest rotation taking it onto
``A' - K'``. Everything is in one frame (world, metres).
"""

from __future__ import annotations

import numpy as np

from pipeline.core.rotations import rotation_between
from pipeline.core.validate import as_array

_EPS = 1e-6


def two_bone_ik(
    hip: np.ndarray, knee: np.ndarray, ankle: np.ndarray, target: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """New knee and ankle positions (module docstring).

    Parameters
    ----------
    hip, knee, ankle, target : (F, 3) float64.

    Returns
    -------
    knee, ankle : (F, 3) float64; ``ankle == target`` where the leg reaches it.
    """
    H, K, A, T = (as_array(v, n, shape=(None, 3)) for v, n in
                  ((hip, "hip"), (knee, "knee"), (ankle, "ankle"), (target, "target")))  # fmt: skip
    a = np.linalg.norm(K - H, axis=1)
    b = np.linalg.norm(A - K, axis=1)
    ht = T - H
    dist = np.linalg.norm(ht, axis=1)
    u = ht / np.maximum(dist, _EPS)[:, None]
    d = np.clip(dist, np.abs(a - b) + _EPS, a + b - _EPS)
    cos_alpha = np.clip((a * a + d * d - b * b) / (2.0 * a * d), -1.0, 1.0)
    n = (K - H) - np.sum((K - H) * u, axis=1, keepdims=True) * u
    n_len = np.linalg.norm(n, axis=1)
    # a straight leg has no bend plane: bend towards the old knee's forward side (any normal of u)
    fallback = np.cross(u, np.eye(3)[np.argmin(np.abs(u), axis=1)])
    n = np.where((n_len > _EPS)[:, None], n / np.maximum(n_len, _EPS)[:, None], fallback)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    sin_alpha = np.sqrt(1.0 - cos_alpha**2)
    new_knee = H + a[:, None] * (cos_alpha[:, None] * u + sin_alpha[:, None] * n)
    new_ankle = H + d[:, None] * u
    return new_knee, new_ankle


def leg_rotations(
    hip: np.ndarray,
    knee: np.ndarray,
    ankle: np.ndarray,
    new_knee: np.ndarray,
    new_ankle: np.ndarray,
    thigh: np.ndarray,
    shin: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """World rotations of thigh and shin after :func:`two_bone_ik` (module docstring).

    Parameters
    ----------
    hip, knee, ankle : (F, 3) the old joint positions; new_knee, new_ankle : (F, 3) the new ones.
    thigh, shin : (F, 3, 3) the old world rotations of the thigh (hip joint) and shin (knee joint).

    Returns
    -------
    thigh, shin : (F, 3, 3) new world rotations.
    """
    turn_thigh = rotation_between(knee - hip, new_knee - hip)
    carried = np.einsum("fij,fj->fi", turn_thigh, ankle - knee)  # the shin after the thigh's turn
    turn_shin = rotation_between(carried, new_ankle - new_knee)
    return turn_thigh @ thigh, turn_shin @ turn_thigh @ shin
