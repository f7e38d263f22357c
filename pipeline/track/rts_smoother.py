"""Two-pass (Rauch-Tung-Striebel) smoothing of a tracked trajectory, weighted by the particle spread.

Issue 16, item 4: a frame where the tracker lost the performer has a wide particle set; the smoother
trusts each frame's estimate in proportion to how concentrated its particles were and fills the
uncertain frames from their neighbours, in both time directions (Gall et al. 2010 use a smoothing
pass to reach 32 mm on HumanEva).

Model, per DOF ``d`` independently (the tracker's DOFs are weakly coupled at 30 fps), a constant
velocity with white acceleration noise (frames ``t``, unit time step)::

    state  s_t = (p_t, v_t),   s_t = F s_{t-1} + w_t,   F = [[1, 1], [0, 1]],
    Q = q_d^2 [[1/4, 1/2], [1/2, 1]]                          (piecewise-constant acceleration)
    measurement  z_t = p_t + n_t,   n_t ~ N(0, (k sigma_{t,d})^2)   sigma = the per-frame spread

Forward Kalman filter, then the RTS backward pass ``s_t|T = s_t|t + G_t (s_{t+1}|T - s_{t+1}|t)``,
``G_t = P_t|t F^T P_{t+1}|t^-1``. ``q_d`` defaults to a robust estimate of the trajectory's own
acceleration (1.4826 x the median absolute second difference), so fast motion is followed rather
than flattened; a constant-velocity prior does not attenuate a steady swing the way a
random-walk (constant-position) prior does. Angle DOFs (``periodic``) are unwrapped before and put
back on their original branch after.

Not to be confused with :mod:`pipeline.track.smoothing` (the clean-up's zero-phase Butterworth
low-pass of a motion's curves): that one treats every frame alike, this one weights each frame by how
sure the tracker was of it.
"""

from __future__ import annotations

import numpy as np

from pipeline.core.errors import InputError


def robust_acceleration(poses: np.ndarray, floor: float = 1e-4) -> np.ndarray:
    """(D,) robust standard deviation of the second difference of ``poses`` (F, D), at least ``floor``."""
    if poses.shape[0] < 3:
        return np.full(poses.shape[1], floor)
    acc = np.diff(poses, n=2, axis=0)
    return np.maximum(1.4826 * np.median(np.abs(acc), axis=0), floor)


def rts_smooth(
    poses: np.ndarray,
    spread: np.ndarray,
    *,
    accel_std: np.ndarray | float | None = None,
    spread_scale: float = 1.0,
    min_std: float = 1e-4,
    periodic: np.ndarray | None = None,
) -> np.ndarray:
    """Smooth a trajectory by the model of the module docstring.

    Parameters
    ----------
    poses : (F, D) float64, the per-frame estimates (radians / metres).
    spread : (F, D) float64, the per-frame particle spread (weighted standard deviation per DOF),
        the measurement standard deviation up to ``spread_scale``.
    accel_std : (D,) or scalar ``q``, the acceleration noise per frame^2; default
        :func:`robust_acceleration` of ``poses``.
    spread_scale : ``k``: measurement std = ``k * spread`` (floored at ``min_std``).
    min_std : floor of the measurement std (a collapsed particle set is not exact).
    periodic : (D,) bool, the angle DOFs to unwrap (default: none).

    Returns
    -------
    (F, D) float64, the smoothed poses.
    """
    z = np.asarray(poses, dtype=np.float64)
    s = np.asarray(spread, dtype=np.float64)
    if z.ndim != 2 or s.shape != z.shape:
        raise InputError(f"poses {z.shape} and spread {s.shape} must both be (F, D)", field="spread")
    if not (np.all(np.isfinite(z)) and np.all(np.isfinite(s)) and np.all(s >= 0)):
        raise InputError("poses must be finite and spread finite and non-negative", field="spread")
    if not spread_scale > 0 or not min_std > 0:
        raise InputError("spread_scale and min_std must be positive", field="spread_scale")
    n, d = z.shape
    if n < 2:
        return z.copy()
    offset = np.zeros_like(z)
    if periodic is not None:
        mask = np.asarray(periodic, dtype=bool)
        if mask.shape != (d,):
            raise InputError(f"expected ({d},) booleans, got {mask.shape}", field="periodic")
        unwrapped = z.copy()
        unwrapped[:, mask] = np.unwrap(z[:, mask], axis=0)
        offset = z - unwrapped  # multiples of 2 pi, to put the result back on z's branch
        z = unwrapped
    q = robust_acceleration(z) if accel_std is None else np.broadcast_to(np.asarray(accel_std, float), (d,))
    q2 = q * q
    r = np.maximum(spread_scale * s, min_std) ** 2  # (F, D) measurement variances
    # filtered means (p, v) and covariances (a = var p, b = cov pv, c = var v), per DOF
    p, v = np.zeros((n, d)), np.zeros((n, d))
    a, b, c = np.zeros((n, d)), np.zeros((n, d)), np.zeros((n, d))
    pp, vp, ap, bp, cp = (np.zeros((n, d)) for _ in range(5))  # predicted
    big = 1e6 * (np.ptp(z, axis=0) + 1.0) ** 2
    pp[0], vp[0], ap[0], bp[0], cp[0] = z[0], 0.0, r[0], 0.0, big
    for t in range(n):
        if t > 0:  # predict: s = F s, P = F P F^T + Q
            pp[t] = p[t - 1] + v[t - 1]
            vp[t] = v[t - 1]
            ap[t] = a[t - 1] + 2 * b[t - 1] + c[t - 1] + 0.25 * q2
            bp[t] = b[t - 1] + c[t - 1] + 0.5 * q2
            cp[t] = c[t - 1] + q2
        gain_p = ap[t] / (ap[t] + r[t])  # K = P H^T / (H P H^T + R), H = [1, 0]
        gain_v = bp[t] / (ap[t] + r[t])
        innov = z[t] - pp[t]
        p[t], v[t] = pp[t] + gain_p * innov, vp[t] + gain_v * innov
        a[t] = (1 - gain_p) * ap[t]
        b[t] = (1 - gain_p) * bp[t]
        c[t] = cp[t] - gain_v * bp[t]
    ps, vs = p.copy(), v.copy()
    for t in range(n - 2, -1, -1):  # RTS: G = P_t|t F^T (P_t+1|t)^-1, 2x2 per DOF
        # P_t|t F^T = [[a + b, b], [b + c, c]]
        m00, m01, m10, m11 = a[t] + b[t], b[t], b[t] + c[t], c[t]
        det = ap[t + 1] * cp[t + 1] - bp[t + 1] ** 2
        det = np.where(np.abs(det) > 1e-300, det, 1e-300)
        i00, i01, i11 = cp[t + 1] / det, -bp[t + 1] / det, ap[t + 1] / det
        g00, g01 = m00 * i00 + m01 * i01, m00 * i01 + m01 * i11
        g10, g11 = m10 * i00 + m11 * i01, m10 * i01 + m11 * i11
        dp, dv = ps[t + 1] - pp[t + 1], vs[t + 1] - vp[t + 1]
        ps[t] = p[t] + g00 * dp + g01 * dv
        vs[t] = v[t] + g10 * dp + g11 * dv
    return ps + offset
