"""Rotations: Euler angles (12 orders), axis-angle / exponential map, quaternions, tangent perturbation.

Conventions (thesis appendix A.4)
---------------------------------
- Matrices are 3x3 rotation matrices acting on column vectors: ``v_parent = R @ v_child``.
- Angles are radians unless a function says otherwise.
- An order string names the axes in the order the angles are given: ``"ZXY"`` with angles
  ``(a, b, c)`` means a rotation of ``a`` about Z, ``b`` about X, ``c`` about Y.
- **intrinsic** (rotating axes, the BVH / ASF convention, the default): ``R = R_Z(a) R_X(b) R_Y(c)``;
  each rotation is about the axis as already moved by the previous ones.
- **extrinsic** (static axes): rotate about the fixed Z first, then fixed X, then fixed Y:
  ``R = R_Y(c) R_X(b) R_Z(a)``. Extrinsic ``"ZXY"`` equals intrinsic ``"YXZ"`` with reversed angles.
- All 12 orders are supported: 6 Tait-Bryan (``XYZ``, ``XZY``, ``YXZ``, ``YZX``, ``ZXY``, ``ZYX``) and
  6 proper Euler (``XYX``, ``XZX``, ``YXY``, ``YZY``, ``ZXZ``, ``ZYZ``).
- Quaternions are ``(w, x, y, z)``, scalar first.

- Axis-angle / rotation vectors: ``r = theta * a`` with unit axis ``a`` and ``theta`` in ``[0, pi]``
  (the log map returns this principal value); ``axis_angle_to_matrix`` is the exponential map
  ``exp([r]x)`` (Rodrigues, thesis A.4.3).
- ``[v]x`` is the skew (cross-product) matrix, ``[v]x @ u == np.cross(v, u)``.
- Tangent perturbation (thesis A.4.4, Schmidt & Niemann): ``R' = R exp([d]x)``, ``d`` a 3-vector in
  the tangent space at ``R`` expressed in the rotated (body) frame.

Euler decomposition (thesis A.4.2): ``matrix_to_euler`` returns the middle angle in ``[-pi/2, pi/2]``
(Tait-Bryan) or ``[0, pi]`` (proper Euler) and the outer angles in ``[-pi, pi]``. At gimbal lock
(middle angle at +-pi/2 for Tait-Bryan, 0 or pi for proper Euler) only the sum/difference of the outer
angles is defined: the third intrinsic angle (the first extrinsic one) is set to 0, or to the
reference's value when ``reference`` is given, and the other outer angle takes the whole rotation.
With ``reference`` the result is the equivalent triple nearest the reference (any range).

Functions
---------
Euler: ``euler_to_matrix``, ``matrix_to_euler``, ``euler_closest``, ``axis_rotation``.
Axis-angle: ``axis_angle_to_matrix`` (exp), ``matrix_to_axis_angle`` (log), ``skew``.
Quaternions: ``quaternion_to_matrix``, ``matrix_to_quaternion``, ``quaternion_multiply``,
``quaternion_conjugate``, ``quaternion_normalize``, ``quaternion_canonical``,
``axis_angle_to_quaternion``, ``quaternion_to_axis_angle``, ``slerp``, ``quaternion_mean``.
Matrices: ``rotation_mean``, ``rotation_angle``.
Tangent space (A.4.4): ``perturb_rotation``, ``perturb_euler``, ``tangent_basis``, ``tangent_plane_step``.

Everything is batched: leading dimensions broadcast, ``(..., 3)`` angles to ``(..., 3, 3)`` matrices.
"""

from __future__ import annotations

import numpy as np

AXES = {"X": 0, "Y": 1, "Z": 2}
TAIT_BRYAN = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
PROPER_EULER = ("XYX", "XZX", "YXY", "YZY", "ZXZ", "ZYZ")
ALL_ORDERS = TAIT_BRYAN + PROPER_EULER


def _check_order(order: str) -> str:
    order = order.upper()
    if order not in ALL_ORDERS:
        raise ValueError(f"rotation order must be one of {', '.join(ALL_ORDERS)}, not {order!r}")
    return order


def axis_rotation(axis: str | int, angle: np.ndarray) -> np.ndarray:
    """Elementary rotation matrices about one coordinate axis.

    Parameters
    ----------
    axis : ``"X"``, ``"Y"``, ``"Z"`` or 0, 1, 2.
    angle : (...) float64, radians.

    Returns
    -------
    (..., 3, 3) float64.
    """
    i = AXES[axis.upper()] if isinstance(axis, str) else int(axis)
    angle = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(angle.shape + (3, 3))
    j, k = (i + 1) % 3, (i + 2) % 3
    out[..., i, i] = 1.0
    out[..., j, j] = c
    out[..., k, k] = c
    out[..., k, j] = s
    out[..., j, k] = -s
    return out


def euler_to_matrix(angles: np.ndarray, order: str = "ZXY", *, extrinsic: bool = False) -> np.ndarray:
    """Euler angles to rotation matrices.

    Parameters
    ----------
    angles : (..., 3) float64, radians, in the order the axes are named in ``order``.
    order : one of the 12 orders (module docstring).
    extrinsic : static axes if True, rotating (intrinsic) axes if False (default).

    Returns
    -------
    (..., 3, 3) float64 rotation matrices.
    """
    order = _check_order(order)
    angles = np.asarray(angles, dtype=np.float64)
    if angles.shape[-1:] != (3,):
        raise ValueError(f"angles must have shape (..., 3), got {angles.shape}")
    mats = [axis_rotation(order[i], angles[..., i]) for i in range(3)]
    if extrinsic:
        return mats[2] @ mats[1] @ mats[0]
    return mats[0] @ mats[1] @ mats[2]


# --------------------------------------------------------------------------------------------------
# Euler angles: matrix -> angles (thesis A.4.2)
# --------------------------------------------------------------------------------------------------

_GIMBAL_EPS = 1e-15


def _order_axes(order: str) -> tuple[int, int, int, float, bool]:
    """Axis indices ``(i, j, k)`` of an intrinsic order, its parity sign and whether it is proper Euler.

    For Tait-Bryan ``k`` is the third named axis; for proper Euler (``i j i``) ``k`` is the axis that
    is not named. ``sign`` is +1 when ``(i, j, k)`` is a cyclic permutation of ``(0, 1, 2)``.
    """
    i, j = AXES[order[0]], AXES[order[1]]
    k = 3 - i - j
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    return i, j, k, sign, order[0] == order[2]


def _as_matrices(matrix: np.ndarray, name: str = "matrix") -> np.ndarray:
    matrix = np.asarray(matrix, dtype=np.float64)
    if matrix.shape[-2:] != (3, 3):
        raise ValueError(f"{name} must have shape (..., 3, 3), got {matrix.shape}")
    return matrix


def matrix_to_euler(
    matrix: np.ndarray,
    order: str = "ZXY",
    *,
    extrinsic: bool = False,
    reference: np.ndarray | None = None,
) -> np.ndarray:
    """Rotation matrices to Euler angles, the inverse of :func:`euler_to_matrix` (thesis A.4.2).

    Parameters
    ----------
    matrix : (..., 3, 3) float64 rotation matrices.
    order : one of the 12 orders (module docstring).
    extrinsic : static axes if True, rotating (intrinsic) axes if False (default).
    reference : optional (..., 3) angles, radians. When given, the result is the representation of
        the same rotation closest to ``reference`` (the other Euler branch and 2 pi wraps are tried,
        and at gimbal lock the free angle is taken from ``reference``), so a sequence of
        decompositions stays continuous. See :func:`euler_closest`.

    Returns
    -------
    (..., 3) float64 angles in radians, in the order named by ``order``.
    """
    order = _check_order(order)
    mat = _as_matrices(matrix)
    if extrinsic:
        # extrinsic "ABC" (a, b, c) == intrinsic "CBA" (c, b, a)
        ref = None if reference is None else np.asarray(reference, dtype=np.float64)[..., ::-1]
        return matrix_to_euler(mat, order[::-1], extrinsic=False, reference=ref)[..., ::-1]
    i, j, k, s, proper = _order_axes(order)
    m = mat
    if proper:
        # R = R_i(a) R_j(b) R_i(c):  R[i,i] = cos b, R[i,j] = sin b sin c, R[i,k] = s sin b cos c,
        # R[j,i] = sin a sin b, R[k,i] = -s cos a sin b
        sb = np.hypot(m[..., i, j], m[..., i, k])
        b = np.arctan2(sb, m[..., i, i])
        c = np.arctan2(m[..., i, j], s * m[..., i, k])
        locked = sb < _GIMBAL_EPS
    else:
        # R = R_i(a) R_j(b) R_k(c):  R[i,k] = s sin b, R[j,k] = -s sin a cos b, R[k,k] = cos a cos b,
        # R[i,j] = -s cos b sin c, R[i,i] = cos b cos c
        cb = np.hypot(m[..., i, i], m[..., i, j])
        b = np.arctan2(s * m[..., i, k], cb)
        c = np.arctan2(-s * m[..., i, j], m[..., i, i])
        locked = cb < _GIMBAL_EPS
    if reference is not None:
        ref = np.broadcast_to(np.asarray(reference, dtype=np.float64), np.shape(b) + (3,))
        c = np.where(locked, ref[..., 2], c)
    else:
        ref = None
        c = np.where(locked, 0.0, c)
    # Given c, the first angle follows exactly from column j of R R_last(-c) = R_i(a) R_j(b), which
    # is R_i(a) e_j = cos a e_j + s sin a e_k. This is well conditioned even at (and near) gimbal lock,
    # where only a +- c is defined and c has been fixed above (thesis A.4.2).
    mm = m @ axis_rotation(order[2], -c)
    a = np.arctan2(s * mm[..., k, j], mm[..., j, j])
    angles = np.stack(np.broadcast_arrays(a, b, c), axis=-1)
    if ref is not None:
        angles = euler_closest(angles, ref, order, _locked=locked)
    return angles


def _wrap_near(x: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """``x + 2 pi n`` closest to ``ref``."""
    return x + 2.0 * np.pi * np.round((ref - x) / (2.0 * np.pi))


def euler_closest(
    angles: np.ndarray, reference: np.ndarray, order: str = "ZXY", *, _locked: np.ndarray | None = None
) -> np.ndarray:
    """The Euler triple equivalent to ``angles`` (same rotation) that is closest to ``reference``.

    Every rotation has two Euler branches: Tait-Bryan ``(a + pi, pi - b, c + pi)``, proper Euler
    ``(a + pi, -b, c + pi)``, and each angle may be shifted by ``2 pi``. This picks the branch and the
    wraps that minimise the Euclidean distance to ``reference``; it is the same for intrinsic and
    extrinsic angles (the branches are symmetric in the first and last angle).

    Parameters
    ----------
    angles, reference : (..., 3) float64, radians.
    order : the order both are given in.

    Returns
    -------
    (..., 3) float64 angles describing the same rotations as ``angles``.
    """
    order = _check_order(order)
    angles = np.asarray(angles, dtype=np.float64)
    ref = np.broadcast_to(np.asarray(reference, dtype=np.float64), angles.shape)
    proper = order[0] == order[2]
    alt = angles + np.pi
    alt[..., 1] = -angles[..., 1] if proper else np.pi - angles[..., 1]
    best = None
    best_d = None
    for cand in (angles, alt):
        c = _wrap_near(cand, ref)
        d = np.sum((c - ref) ** 2, axis=-1)
        if best is None:
            best, best_d = c, d
        else:
            take = d < best_d
            best = np.where(take[..., None], c, best)
            best_d = np.where(take, d, best_d)
    if _locked is not None and np.any(_locked):
        # at gimbal lock the branch flip changes the free angle; keep the unflipped (reference-fixed) one
        keep = _wrap_near(angles, ref)
        best = np.where(np.asarray(_locked)[..., None], keep, best)
    return best


# --------------------------------------------------------------------------------------------------
# Axis-angle: exponential and log maps (thesis A.4.3)
# --------------------------------------------------------------------------------------------------


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices ``[v]x`` with ``[v]x @ u == cross(v, u)``.

    Parameters
    ----------
    v : (..., 3) float64.

    Returns
    -------
    (..., 3, 3) float64.
    """
    v = np.asarray(v, dtype=np.float64)
    out = np.zeros(v.shape + (3,))
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    out[..., 0, 1], out[..., 0, 2] = -z, y
    out[..., 1, 0], out[..., 1, 2] = z, -x
    out[..., 2, 0], out[..., 2, 1] = -y, x
    return out


def axis_angle_to_matrix(rotvec: np.ndarray) -> np.ndarray:
    """Exponential map: rotation vectors ``r = theta * a`` to matrices (Rodrigues, thesis A.4.3).

    ``R = I + sin(theta) [a]x + (1 - cos(theta)) [a]x^2``, evaluated as
    ``I + A [r]x + B [r]x^2`` with ``A = sin(t)/t`` and ``B = (1 - cos(t))/t^2`` and their Taylor
    series for small ``t``, so it is exact to rounding at and near ``theta = 0``.

    Parameters
    ----------
    rotvec : (..., 3) float64, radians (any length; not limited to ``pi``).

    Returns
    -------
    (..., 3, 3) float64 rotation matrices.
    """
    r = np.asarray(rotvec, dtype=np.float64)
    if r.shape[-1:] != (3,):
        raise ValueError(f"rotvec must have shape (..., 3), got {r.shape}")
    t2 = np.sum(r * r, axis=-1)
    t = np.sqrt(t2)
    small = t < 1e-4
    ts = np.where(small, 1.0, t)
    a = np.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, np.sin(ts) / ts)
    b = np.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, (1.0 - np.cos(ts)) / (ts * ts))
    k = skew(r)
    return np.eye(3) + a[..., None, None] * k + b[..., None, None] * (k @ k)


def matrix_to_axis_angle(matrix: np.ndarray) -> np.ndarray:
    """Log map: rotation matrices to rotation vectors ``theta * a`` with ``theta`` in ``[0, pi]``.

    Thesis A.4.3. ``theta = atan2(|w|, (tr R - 1)/2)`` with ``w = vee(R - R^T)/2 = sin(theta) a``
    (well conditioned for every angle). Three regimes:

    - ``theta ~ 0``: ``r = w * theta / sin(theta)`` with the Taylor series of ``t/sin t``.
    - general: the same formula.
    - ``theta ~ pi`` (``sin theta`` too small to give the axis): the axis comes from the symmetric
      part, ``(R + R^T)/2 = cos(theta) I + (1 - cos(theta)) a a^T``: the row of ``a a^T`` with the
      largest diagonal, normalised, with its sign taken from ``w`` (arbitrary but fixed when
      ``theta = pi`` exactly, where ``a`` and ``-a`` are the same rotation).

    Parameters
    ----------
    matrix : (..., 3, 3) float64 rotation matrices.

    Returns
    -------
    (..., 3) float64 rotation vectors, radians.
    """
    m = _as_matrices(matrix)
    w = 0.5 * np.stack(
        [m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], axis=-1
    )
    sin_t = np.linalg.norm(w, axis=-1)
    cos_t = np.clip(0.5 * (np.trace(m, axis1=-2, axis2=-1) - 1.0), -1.0, 1.0)
    theta = np.arctan2(sin_t, cos_t)
    small = theta < 1e-4
    ts = np.where(small, 1.0, theta)
    safe_sin = np.where(sin_t > 0, sin_t, 1.0)  # sin_t == 0 only at theta = 0 or pi (handled below)
    factor = np.where(small, 1.0 + theta**2 / 6.0 + 7.0 * theta**4 / 360.0, ts / safe_sin)
    out = w * factor[..., None]
    near_pi = theta > np.pi - 1e-2
    if np.any(near_pi):
        mp = m[near_pi]
        cp = cos_t[near_pi]
        sym = 0.5 * (mp + np.swapaxes(mp, -1, -2))
        aat = (sym - cp[:, None, None] * np.eye(3)) / (1.0 - cp)[:, None, None]
        diag = np.diagonal(aat, axis1=-2, axis2=-1)
        row = np.argmax(diag, axis=-1)
        axis = aat[np.arange(len(row)), row] / np.sqrt(diag[np.arange(len(row)), row])[:, None]
        sgn = np.sign(np.sum(axis * w[near_pi], axis=-1))
        sgn[sgn == 0] = 1.0
        axis = axis * sgn[:, None]
        axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
        out[near_pi] = axis * theta[near_pi][:, None]
    return out


# --------------------------------------------------------------------------------------------------
# Quaternions (w, x, y, z)
# --------------------------------------------------------------------------------------------------


def _as_quaternions(q: np.ndarray, name: str = "q") -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    if q.shape[-1:] != (4,):
        raise ValueError(f"{name} must have shape (..., 4), got {q.shape}")
    return q


def quaternion_normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternions, (..., 4); the sign is kept."""
    q = _as_quaternions(q)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quaternion_canonical(q: np.ndarray) -> np.ndarray:
    """``q`` or ``-q`` (the same rotation), whichever has ``w > 0``; for ``w == 0`` the one whose
    first non-zero component is positive. (..., 4)."""
    q = _as_quaternions(q)
    nz = q != 0
    first = np.take_along_axis(q, np.argmax(nz, axis=-1)[..., None], axis=-1)
    return np.where(first < 0, -q, q)


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(w, x, y, z)`` to rotation matrices, (..., 4) -> (..., 3, 3).

    Non-unit input is normalised first.
    """
    q = quaternion_normalize(q)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(q.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - w * z)
    out[..., 0, 2] = 2 * (x * z + w * y)
    out[..., 1, 0] = 2 * (x * y + w * z)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - w * x)
    out[..., 2, 0] = 2 * (x * z - w * y)
    out[..., 2, 1] = 2 * (y * z + w * x)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out


def matrix_to_quaternion(matrix: np.ndarray) -> np.ndarray:
    """Rotation matrices to unit quaternions with ``w >= 0``, (..., 3, 3) -> (..., 4).

    Shepperd's method: of the four candidates (from ``w``, ``x``, ``y`` or ``z`` being largest) the
    best conditioned one is used per matrix, so the result is accurate for every rotation.
    """
    m = _as_matrices(matrix)
    tr = np.trace(m, axis1=-2, axis2=-1)
    d = np.stack([tr, m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]], axis=-1)
    best = np.argmax(d, axis=-1)
    q = np.empty(m.shape[:-2] + (4,))
    # candidate 0: w largest
    c0 = np.stack(
        [1 + tr, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]],
        axis=-1,
    )
    c1 = np.stack(
        [
            m[..., 2, 1] - m[..., 1, 2],
            1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
            m[..., 0, 1] + m[..., 1, 0],
            m[..., 0, 2] + m[..., 2, 0],
        ],
        axis=-1,
    )
    c2 = np.stack(
        [
            m[..., 0, 2] - m[..., 2, 0],
            m[..., 0, 1] + m[..., 1, 0],
            1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2],
            m[..., 1, 2] + m[..., 2, 1],
        ],
        axis=-1,
    )
    c3 = np.stack(
        [
            m[..., 1, 0] - m[..., 0, 1],
            m[..., 0, 2] + m[..., 2, 0],
            m[..., 1, 2] + m[..., 2, 1],
            1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2],
        ],
        axis=-1,
    )
    cands = np.stack([c0, c1, c2, c3], axis=-2)  # (..., 4 candidates, 4)
    q = np.take_along_axis(cands, best[..., None, None], axis=-2)[..., 0, :]
    return quaternion_canonical(quaternion_normalize(q))


def quaternion_multiply(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Hamilton product ``q1 q2`` (rotation ``q2`` first, then ``q1``), broadcast, (..., 4)."""
    a = _as_quaternions(q1, "q1")
    b = _as_quaternions(q2, "q2")
    w1, x1, y1, z1 = np.moveaxis(a, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=-1,
    )


def quaternion_conjugate(q: np.ndarray) -> np.ndarray:
    """``(w, -x, -y, -z)``: the inverse rotation of a unit quaternion, (..., 4)."""
    q = _as_quaternions(q)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def axis_angle_to_quaternion(rotvec: np.ndarray) -> np.ndarray:
    """Rotation vectors to unit quaternions ``(cos(t/2), sin(t/2) a)``, (..., 3) -> (..., 4)."""
    r = np.asarray(rotvec, dtype=np.float64)
    t = np.linalg.norm(r, axis=-1, keepdims=True)
    small = t < 1e-6
    # sin(t/2)/t with its Taylor series near 0
    k = np.where(small, 0.5 - t * t / 48.0, np.sin(0.5 * t) / np.where(small, 1.0, t))
    return np.concatenate([np.cos(0.5 * t), k * r], axis=-1)


def quaternion_to_axis_angle(q: np.ndarray) -> np.ndarray:
    """Unit quaternions to rotation vectors with angle in ``[0, pi]``, (..., 4) -> (..., 3)."""
    q = quaternion_canonical(quaternion_normalize(q))
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    t = 2.0 * np.arctan2(s, q[..., :1])
    small = s < 1e-8
    k = np.where(small, 2.0 / np.maximum(q[..., :1], 1e-300), t / np.where(small, 1.0, s))
    return k * v


def slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """Spherical linear interpolation between unit quaternions along the shorter arc.

    Parameters
    ----------
    q0, q1 : (..., 4) unit quaternions (broadcast).
    t : (...) or scalar in [0, 1]; 0 gives ``q0``, 1 gives ``q1`` (or ``-q1``, the same rotation).

    Returns
    -------
    (..., 4) unit quaternions.
    """
    a = quaternion_normalize(q0)
    b = quaternion_normalize(q1)
    t = np.asarray(t, dtype=np.float64)[..., None]
    dot = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(dot < 0, -b, b)
    dot = np.abs(dot)
    omega = np.arccos(np.clip(dot, -1.0, 1.0))
    so = np.sin(omega)
    near = so < 1e-8
    safe = np.where(near, 1.0, so)
    wa = np.where(near, 1.0 - t, np.sin((1.0 - t) * omega) / safe)
    wb = np.where(near, t, np.sin(t * omega) / safe)
    return quaternion_normalize(wa * a + wb * b)


def quaternion_mean(q: np.ndarray, weights: np.ndarray | None = None, *, axis: int = -2) -> np.ndarray:
    """Weighted mean rotation of unit quaternions (Markley et al. 2007).

    The mean is the unit eigenvector of the largest eigenvalue of ``M = sum_i w_i q_i q_i^T``: it
    maximises ``sum_i w_i (q . q_i)^2`` (minimises the weighted chordal distance of the rotation
    matrices), is independent of each ``q_i``'s sign, and is what a particle filter's posterior mean
    over 3-DOF rotations should use instead of averaging Euler angles.

    Parameters
    ----------
    q : (..., M, 4) quaternions (the M samples along ``axis``).
    weights : (..., M) non-negative weights (normalised here); uniform if ``None``.
    axis : the sample axis of ``q`` (default -2).

    Returns
    -------
    (..., 4) unit quaternions with ``w >= 0``.
    """
    q = quaternion_normalize(np.moveaxis(_as_quaternions(q), axis, -2))
    m = q.shape[-2]
    if weights is None:
        w = np.full(q.shape[:-1], 1.0 / m)
    else:
        w = np.broadcast_to(np.asarray(weights, dtype=np.float64), q.shape[:-1])
        if np.any(w < 0) or not np.all(np.isfinite(w)):
            raise ValueError("weights must be finite and non-negative")
        total = w.sum(axis=-1, keepdims=True)
        if np.any(total <= 0):
            raise ValueError("weights must not all be zero")
        w = w / total
    mat = np.einsum("...m,...mi,...mj->...ij", w, q, q)
    _, vecs = np.linalg.eigh(mat)
    return quaternion_canonical(vecs[..., :, -1])


def rotation_mean(matrices: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Weighted mean of rotation matrices via :func:`quaternion_mean`, (..., M, 3, 3) -> (..., 3, 3)."""
    return quaternion_to_matrix(quaternion_mean(matrix_to_quaternion(matrices), weights))


def rotation_angle(r1: np.ndarray, r2: np.ndarray) -> np.ndarray:
    """Geodesic distance (radians, in [0, pi]) between rotation matrices, broadcast, (...)."""
    rel = np.swapaxes(_as_matrices(r1), -1, -2) @ _as_matrices(r2)
    return np.linalg.norm(matrix_to_axis_angle(rel), axis=-1)


# --------------------------------------------------------------------------------------------------
# Tangent-space perturbation of a 3-DOF rotation (thesis A.4.4, Schmidt & Niemann)
# --------------------------------------------------------------------------------------------------


def perturb_rotation(
    matrix: np.ndarray,
    scale: float | np.ndarray,
    rng: np.random.Generator | int | None = None,
    *,
    delta: np.ndarray | None = None,
) -> np.ndarray:
    """Perturb rotations within the tangent space at each rotation: ``R' = R exp([d]x)`` (A.4.4).

    Sampling an increment in the 3-dimensional tangent space at the current rotation (rather than
    adding noise to Euler angles) treats every direction alike and has no gimbal-lock singularity:
    the thesis' use of Schmidt & Niemann's tangent-hyperplane parametrisation. ``d`` is expressed in
    the rotated (body) frame; its length is the rotation angle of the step.

    Parameters
    ----------
    matrix : (..., 3, 3) rotation matrices.
    scale : standard deviation of each component of ``d`` (radians); scalar or broadcastable to
        (..., 3) for per-axis scales.
    rng : ``numpy.random.Generator``, seed or ``None`` (ignored when ``delta`` is given).
    delta : optional (..., 3) tangent vectors to apply instead of random ones (then ``scale``
        multiplies them).

    Returns
    -------
    (..., 3, 3) perturbed rotation matrices.
    """
    m = _as_matrices(matrix)
    if delta is None:
        gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        d = gen.standard_normal(m.shape[:-2] + (3,))
    else:
        d = np.broadcast_to(np.asarray(delta, dtype=np.float64), m.shape[:-2] + (3,))
    d = d * np.asarray(scale, dtype=np.float64)
    return m @ axis_angle_to_matrix(d)


def perturb_euler(
    angles: np.ndarray,
    scale: float | np.ndarray,
    order: str = "ZXY",
    rng: np.random.Generator | int | None = None,
    *,
    extrinsic: bool = False,
    delta: np.ndarray | None = None,
) -> np.ndarray:
    """Perturb Euler angles through the tangent space: euler -> matrix -> ``R exp([d]x)`` -> euler.

    The result is decomposed with the input as reference, so the angles stay continuous with the
    input (no 2 pi jumps or branch flips; at gimbal lock the free angle keeps its value), which is
    what a particle filter needs to keep particles in one connected cloud in pose space.

    Parameters
    ----------
    angles : (..., 3) Euler angles, radians, in ``order``.
    scale : standard deviation of the tangent step per component, radians (scalar or (..., 3)).
    order : Euler order of ``angles``.
    rng : Generator, seed or ``None``.
    extrinsic : static axes if True (module docstring).
    delta : optional fixed tangent vectors (..., 3), see :func:`perturb_rotation`.

    Returns
    -------
    (..., 3) perturbed Euler angles, radians.
    """
    ang = np.asarray(angles, dtype=np.float64)
    m = euler_to_matrix(ang, order, extrinsic=extrinsic)
    moved = perturb_rotation(m, scale, rng, delta=delta)
    return matrix_to_euler(moved, order, extrinsic=extrinsic, reference=ang)


def tangent_basis(q: np.ndarray) -> np.ndarray:
    """Orthonormal basis of the tangent hyperplane of the unit-quaternion sphere at ``q``.

    Schmidt & Niemann (2001): the columns are the Hamilton products ``q (0, e_i)``, i.e.
    ``(-x, w, z, -y)``, ``(-y, -z, w, x)``, ``(-z, y, -x, w)``: unit, orthogonal to ``q`` and to each
    other; moving along column ``i`` turns the rotation about its own (body) axis ``i``.

    Parameters
    ----------
    q : (..., 4) unit quaternions.

    Returns
    -------
    (..., 4, 3) float64.
    """
    q = quaternion_normalize(q)
    w, x, y, z = np.moveaxis(q, -1, 0)
    cols = [np.stack(c, axis=-1) for c in ((-x, w, z, -y), (-y, -z, w, x), (-z, y, -x, w))]
    return np.stack(cols, axis=-1)


def tangent_plane_step(q: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Schmidt & Niemann's hyperplane parametrisation: ``q' = normalise(q + B(q) d / 2)``.

    To first order this equals ``q (cos |d|/2, sin(|d|/2) d/|d|)``, i.e. the body-frame step of
    :func:`perturb_rotation` with tangent vector ``d``; it is the form an optimiser can use when
    it wants a 3-parameter chart around the current rotation.

    Parameters
    ----------
    q : (..., 4) unit quaternions.
    d : (..., 3) tangent coordinates, radians (for small steps).

    Returns
    -------
    (..., 4) unit quaternions.
    """
    basis = tangent_basis(q)
    step = np.einsum("...ij,...j->...i", basis, np.asarray(d, dtype=np.float64))
    return quaternion_normalize(quaternion_normalize(q) + 0.5 * step)


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking direction ``a`` onto direction ``b`` (swing only, no twist), batched.

    ``R = exp(theta [n]x)`` with ``n = a x b / |a x b|`` and ``theta = atan2(|a x b|, a . b)``; for
    opposite directions the axis is any one perpendicular to ``a``.

    Parameters
    ----------
    a, b : (..., 3) float64, non-zero vectors (any lengths), broadcast against each other.

    Returns
    -------
    (..., 3, 3) float64 rotations with ``R a / |a| = b / |b|``.
    """
    a, b = np.broadcast_arrays(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
    if a.shape[-1:] != (3,):
        raise ValueError(f"a and b must have shape (..., 3), got {a.shape}")
    na, nb = np.linalg.norm(a, axis=-1), np.linalg.norm(b, axis=-1)
    if np.any(na < 1e-12) or np.any(nb < 1e-12):
        raise ValueError("rotation_between: zero-length direction")
    ua, ub = a / na[..., None], b / nb[..., None]
    cross = np.cross(ua, ub)
    s = np.linalg.norm(cross, axis=-1)
    c = np.sum(ua * ub, axis=-1)
    theta = np.arctan2(s, c)
    # axis: a x b, or (opposite directions) a perpendicular of a built from its smallest component
    perp = np.cross(ua, np.eye(3)[np.argmin(np.abs(ua), axis=-1)])
    axis = np.where((s > 1e-9)[..., None], cross, perp)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    return axis_angle_to_matrix(axis * theta[..., None])
