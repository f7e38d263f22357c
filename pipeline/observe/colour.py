"""Colour spaces and colour differences (thesis 6.2.1).

Conventions
-----------
- RGB input is sRGB (IEC 61966-2-1), channels last, either ``uint8`` (0-255) or float in ``[0, 1]``.
- CIELab uses the D65 reference white ``(Xn, Yn, Zn) = (0.950456, 1, 1.088754)`` (the white OpenCV
  uses); ``L`` in ``[0, 100]``, ``a``/``b`` roughly ``[-128, 127]``. Outputs are ``float32`` unless
  the caller asks for ``float64``.
- Colour differences take ``(..., 3)`` Lab arrays and broadcast; they return ``(...,)`` float64.

Functions
---------
``srgb_to_linear`` (eq. 6.2.2, the sRGB gamma), ``rgb_to_xyz`` (eq. 6.2.3, the sRGB primaries),
``rgb_to_lab`` (eqs. 6.2.4-6.2.8, the cube-root ``f`` with its linear segment), ``lab_to_rgb``
(the inverse, for synthesising test images), ``delta_e_lab`` (the L2-in-Lab baseline, CIE76),
``delta_e_cie94`` (eq. 6.2.1) and ``delta_e_ciede2000`` (Sharma, Wu & Dalal 2005).
A numba kernel ``rgb_to_lab_fast`` does the same as ``rgb_to_lab`` in one pass without temporaries.
"""

from __future__ import annotations

import logging

import numba as nb
import numpy as np

from pipeline.core.errors import InputError

log = logging.getLogger(__name__)

#: D65 reference white (CIE 1931 2 degree observer), as OpenCV uses it.
D65_WHITE = (0.950456, 1.0, 1.088754)

#: sRGB (linear) to XYZ, D65 (IEC 61966-2-1), eq. 6.2.3.
RGB_TO_XYZ = np.array(
    [
        [0.412453, 0.357580, 0.180423],
        [0.212671, 0.715160, 0.072169],
        [0.019334, 0.119193, 0.950227],
    ]
)
XYZ_TO_RGB = np.linalg.inv(RGB_TO_XYZ)

_EPS = (6.0 / 29.0) ** 3  # 0.008856: below it f is linear (eq. 6.2.8)
_SLOPE = 1.0 / (3.0 * (6.0 / 29.0) ** 2)  # 7.787


def _as_float_rgb(rgb: np.ndarray, name: str = "rgb") -> np.ndarray:
    rgb = np.asarray(rgb)
    if rgb.ndim < 1 or rgb.shape[-1] != 3:
        raise InputError(f"expected (..., 3) RGB, got shape {rgb.shape}", field=name)
    if rgb.dtype == np.uint8:
        return rgb.astype(np.float64) / 255.0
    if rgb.dtype.kind not in "fiu":
        raise InputError(f"expected a numeric RGB array, got dtype {rgb.dtype}", field=name)
    return rgb.astype(np.float64, copy=False)


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """Undo the sRGB gamma (eq. 6.2.2): ``c/12.92`` below 0.04045, ``((c+0.055)/1.055)^2.4`` above."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((np.maximum(c, 0.04045) + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    """Apply the sRGB gamma (inverse of eq. 6.2.2)."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.maximum(c, 0.0031308) ** (1.0 / 2.4) - 0.055)


def rgb_to_xyz(rgb: np.ndarray) -> np.ndarray:
    """sRGB ``(..., 3)`` (uint8 or float in [0, 1]) -> CIE XYZ ``(..., 3)`` float64 (eqs. 6.2.2-6.2.3)."""
    lin = srgb_to_linear(_as_float_rgb(rgb))
    return lin @ RGB_TO_XYZ.T


def _f(t: np.ndarray) -> np.ndarray:
    # eq. 6.2.8: the cube root above (6/29)^3, the linear segment t/(3 (6/29)^2) + 4/29 below
    return np.where(t > _EPS, np.cbrt(t), _SLOPE * t + 4.0 / 29.0)


def _f_inv(f: np.ndarray) -> np.ndarray:
    return np.where(f > 6.0 / 29.0, f**3, (f - 4.0 / 29.0) / _SLOPE)


def xyz_to_lab(xyz: np.ndarray, white: tuple[float, float, float] = D65_WHITE) -> np.ndarray:
    """CIE XYZ -> CIELab float64 (eqs. 6.2.4-6.2.8)."""
    xyz = np.asarray(xyz, dtype=np.float64)
    fx = _f(xyz[..., 0] / white[0])
    fy = _f(xyz[..., 1] / white[1])
    fz = _f(xyz[..., 2] / white[2])
    lab = np.empty(xyz.shape, dtype=np.float64)
    lab[..., 0] = 116.0 * fy - 16.0  # eq. 6.2.5
    lab[..., 1] = 500.0 * (fx - fy)  # eq. 6.2.6
    lab[..., 2] = 200.0 * (fy - fz)  # eq. 6.2.7
    return lab


def rgb_to_lab(rgb: np.ndarray, dtype: type = np.float32) -> np.ndarray:
    """sRGB ``(..., 3)`` -> CIELab ``(..., 3)`` by eqs. 6.2.2-6.2.8 (the readable reference).

    Parameters
    ----------
    rgb : (..., 3) uint8 in 0-255 or float in [0, 1], sRGB.
    dtype : output dtype (float32 by default, float64 for tests).
    """
    return xyz_to_lab(rgb_to_xyz(rgb)).astype(dtype, copy=False)


def lab_to_rgb(lab: np.ndarray) -> np.ndarray:
    """CIELab ``(..., 3)`` -> sRGB float64 in [0, 1] (clipped); the inverse of :func:`rgb_to_lab`."""
    lab = np.asarray(lab, dtype=np.float64)
    fy = (lab[..., 0] + 16.0) / 116.0
    fx = fy + lab[..., 1] / 500.0
    fz = fy - lab[..., 2] / 200.0
    xyz = np.stack([_f_inv(fx) * D65_WHITE[0], _f_inv(fy) * D65_WHITE[1], _f_inv(fz) * D65_WHITE[2]], -1)
    return np.clip(linear_to_srgb(np.clip(xyz @ XYZ_TO_RGB.T, 0.0, 1.0)), 0.0, 1.0)


@nb.njit(cache=True, inline="always")
def _lin(v: float) -> float:  # pragma: no cover - numba
    return v / 12.92 if v <= 0.04045 else ((v + 0.055) / 1.055) ** 2.4


@nb.njit(cache=True, inline="always")
def _fk(t: float) -> float:  # pragma: no cover - numba
    return np.cbrt(t) if t > 0.008856451679035631 else 7.787037037037037 * t + 4.0 / 29.0


@nb.njit(cache=True, parallel=True)
def _rgb_to_lab_kernel(rgb: np.ndarray, scale: float, m: np.ndarray, w: np.ndarray,
                       out: np.ndarray) -> None:  # pragma: no cover - numba
    for i in nb.prange(rgb.shape[0]):
        r = _lin(rgb[i, 0] * scale)
        g = _lin(rgb[i, 1] * scale)
        b = _lin(rgb[i, 2] * scale)
        fx = _fk((m[0, 0] * r + m[0, 1] * g + m[0, 2] * b) / w[0])
        fy = _fk((m[1, 0] * r + m[1, 1] * g + m[1, 2] * b) / w[1])
        fz = _fk((m[2, 0] * r + m[2, 1] * g + m[2, 2] * b) / w[2])
        out[i, 0] = 116.0 * fy - 16.0
        out[i, 1] = 500.0 * (fx - fy)
        out[i, 2] = 200.0 * (fy - fz)


def rgb_to_lab_fast(rgb: np.ndarray) -> np.ndarray:
    """numba version of :func:`rgb_to_lab` (float32 output), tested against it."""
    arr = np.asarray(rgb)
    if arr.ndim < 1 or arr.shape[-1] != 3:
        raise InputError(f"expected (..., 3) RGB, got shape {arr.shape}", field="rgb")
    scale = 1.0 / 255.0 if arr.dtype == np.uint8 else 1.0
    flat = np.ascontiguousarray(arr.reshape(-1, 3))
    out = np.empty(flat.shape, dtype=np.float32)
    _rgb_to_lab_kernel(flat, scale, RGB_TO_XYZ, np.array(D65_WHITE), out)
    return out.reshape(arr.shape)


# --------------------------------------------------------------------------------------------
# Colour differences
# --------------------------------------------------------------------------------------------


def delta_e_lab(lab1: np.ndarray, lab2: np.ndarray) -> np.ndarray:
    """Euclidean distance in Lab (CIE76), the L2-in-Lab baseline. ``(..., 3)`` -> ``(...,)``."""
    d = np.asarray(lab1, dtype=np.float64) - np.asarray(lab2, dtype=np.float64)
    return np.sqrt(np.sum(d * d, axis=-1))


def delta_e_cie94(
    lab1: np.ndarray,
    lab2: np.ndarray,
    k_l: float = 1.0,
    k_c: float = 1.0,
    k_h: float = 1.0,
    k1: float = 0.045,
    k2: float = 0.015,
) -> np.ndarray:
    """CIE94 colour difference (eq. 6.2.1), graphic-arts constants by default.

    ``dE94 = sqrt((dL / (kL SL))^2 + (dC / (kC SC))^2 + (dH / (kH SH))^2)`` with ``SL = 1``,
    ``SC = 1 + K1 C1``, ``SH = 1 + K2 C1`` and ``dH^2 = da^2 + db^2 - dC^2``; ``lab1`` is the
    reference (CIE94 is not symmetric). Textiles use ``k_l=2, k1=0.048, k2=0.014``.
    """
    l1, a1, b1 = np.moveaxis(np.asarray(lab1, dtype=np.float64), -1, 0)
    l2, a2, b2 = np.moveaxis(np.asarray(lab2, dtype=np.float64), -1, 0)
    c1 = np.hypot(a1, b1)
    c2 = np.hypot(a2, b2)
    dl = l1 - l2
    dc = c1 - c2
    dh2 = np.maximum((a1 - a2) ** 2 + (b1 - b2) ** 2 - dc * dc, 0.0)
    sc = 1.0 + k1 * c1
    sh = 1.0 + k2 * c1
    return np.sqrt((dl / k_l) ** 2 + (dc / (k_c * sc)) ** 2 + dh2 / (k_h * sh) ** 2)


def delta_e_ciede2000(
    lab1: np.ndarray, lab2: np.ndarray, k_l: float = 1.0, k_c: float = 1.0, k_h: float = 1.0
) -> np.ndarray:
    """CIEDE2000 colour difference, following Sharma, Wu & Dalal (2005) step by step.

    ``(..., 3)`` Lab pairs -> ``(...,)`` float64. Symmetric in its arguments. Tested against the 34
    pairs of the paper's Table 1 to 1e-4.
    """
    l1, a1, b1 = np.moveaxis(np.asarray(lab1, dtype=np.float64), -1, 0)
    l2, a2, b2 = np.moveaxis(np.asarray(lab2, dtype=np.float64), -1, 0)
    # step 1: C', h'
    c1 = np.hypot(a1, b1)
    c2 = np.hypot(a2, b2)
    cbar = 0.5 * (c1 + c2)
    cbar7 = cbar**7
    g = 0.5 * (1.0 - np.sqrt(cbar7 / (cbar7 + 25.0**7)))
    a1p = (1.0 + g) * a1
    a2p = (1.0 + g) * a2
    c1p = np.hypot(a1p, b1)
    c2p = np.hypot(a2p, b2)
    h1p = np.where((a1p == 0) & (b1 == 0), 0.0, np.degrees(np.arctan2(b1, a1p)) % 360.0)
    h2p = np.where((a2p == 0) & (b2 == 0), 0.0, np.degrees(np.arctan2(b2, a2p)) % 360.0)
    # step 2: dL', dC', dH'
    dlp = l2 - l1
    dcp = c2p - c1p
    zero = c1p * c2p == 0
    dhp = h2p - h1p
    # Hue differences of exactly 180 degrees (pairs 9-14 of Sharma's table) fall in the "<= 180" branch;
    # atan2 rounding can put them 1e-14 either side, so the comparisons carry a small tolerance.
    dhp = np.where(dhp > 180.0 + _HUE_TOL, dhp - 360.0, np.where(dhp < -180.0 - _HUE_TOL, dhp + 360.0, dhp))
    dhp = np.where(zero, 0.0, dhp)
    dHp = 2.0 * np.sqrt(c1p * c2p) * np.sin(np.radians(dhp) / 2.0)
    # step 3: the weighting functions
    lbar = 0.5 * (l1 + l2)
    cbarp = 0.5 * (c1p + c2p)
    hsum = h1p + h2p
    far = np.abs(h1p - h2p) > 180.0 + _HUE_TOL
    hbarp = np.where(far, np.where(hsum < 360.0, (hsum + 360.0) / 2.0, (hsum - 360.0) / 2.0), hsum / 2.0)
    hbarp = np.where(zero, hsum, hbarp)
    t = (
        1.0
        - 0.17 * np.cos(np.radians(hbarp - 30.0))
        + 0.24 * np.cos(np.radians(2.0 * hbarp))
        + 0.32 * np.cos(np.radians(3.0 * hbarp + 6.0))
        - 0.20 * np.cos(np.radians(4.0 * hbarp - 63.0))
    )
    dtheta = 30.0 * np.exp(-(((hbarp - 275.0) / 25.0) ** 2))
    cbarp7 = cbarp**7
    rc = 2.0 * np.sqrt(cbarp7 / (cbarp7 + 25.0**7))
    lb50 = (lbar - 50.0) ** 2
    sl = 1.0 + 0.015 * lb50 / np.sqrt(20.0 + lb50)
    sc = 1.0 + 0.045 * cbarp
    sh = 1.0 + 0.015 * cbarp * t
    rt = -np.sin(np.radians(2.0 * dtheta)) * rc
    fl = dlp / (k_l * sl)
    fc = dcp / (k_c * sc)
    fh = dHp / (k_h * sh)
    return np.sqrt(fl * fl + fc * fc + fh * fh + rt * fc * fh)


_HUE_TOL = 1e-9  # degrees

DELTA_E = {"lab": delta_e_lab, "cie94": delta_e_cie94, "ciede2000": delta_e_ciede2000}


def delta_e(lab1: np.ndarray, lab2: np.ndarray, metric: str = "lab") -> np.ndarray:
    """Colour difference by name: ``"lab"`` (L2), ``"cie94"`` or ``"ciede2000"``."""
    try:
        fn = DELTA_E[metric]
    except KeyError:
        raise InputError(f"unknown colour metric {metric!r}; choose one of {sorted(DELTA_E)}",
                         field="metric") from None
    return fn(lab1, lab2)


# --------------------------------------------------------------------------------------------
# compiled CIEDE2000 (the per-particle inner loop); same steps as delta_e_ciede2000
# --------------------------------------------------------------------------------------------


@nb.njit(cache=True, inline="always")
def _hue(b: float, ap: float) -> float:  # pragma: no cover - numba
    if ap == 0.0 and b == 0.0:
        return 0.0
    h = np.degrees(np.arctan2(b, ap))
    return h + 360.0 if h < 0.0 else h


@nb.njit(cache=True)
def ciede2000_scalar(l1, a1, b1, l2, a2, b2):  # pragma: no cover - numba
    c1 = np.hypot(a1, b1)
    c2 = np.hypot(a2, b2)
    cbar = 0.5 * (c1 + c2)
    cbar2 = cbar * cbar
    cbar7 = cbar2 * cbar2 * cbar2 * cbar
    g = 0.5 * (1.0 - np.sqrt(cbar7 / (cbar7 + 6103515625.0)))  # 25^7
    a1p = (1.0 + g) * a1
    a2p = (1.0 + g) * a2
    c1p = np.hypot(a1p, b1)
    c2p = np.hypot(a2p, b2)
    h1p = _hue(b1, a1p)
    h2p = _hue(b2, a2p)
    dlp = l2 - l1
    dcp = c2p - c1p
    zero = c1p * c2p == 0.0
    dhp = h2p - h1p
    if dhp > 180.0 + 1e-9:
        dhp -= 360.0
    elif dhp < -180.0 - 1e-9:
        dhp += 360.0
    if zero:
        dhp = 0.0
    dHp = 2.0 * np.sqrt(c1p * c2p) * np.sin(np.radians(dhp) / 2.0)
    lbar = 0.5 * (l1 + l2)
    cbarp = 0.5 * (c1p + c2p)
    hsum = h1p + h2p
    if zero:
        hbarp = hsum
    elif abs(h1p - h2p) > 180.0 + 1e-9:
        hbarp = (hsum + 360.0) / 2.0 if hsum < 360.0 else (hsum - 360.0) / 2.0
    else:
        hbarp = hsum / 2.0
    # T of Sharma et al. (2005) eq. 15 from one cos / sin pair of H' by the multiple-angle identities
    # (cos 2h, cos 3h, cos 4h; the constant phase shifts by the sum formula): 1 cos + 1 sin instead of
    # 4 cos per pixel, equal to the direct form to rounding (tested on Sharma's pairs)
    hr = np.radians(hbarp)
    c = np.cos(hr)
    sn = np.sin(hr)
    c2 = 2.0 * c * c - 1.0
    s2 = 2.0 * sn * c
    c3 = c * (4.0 * c * c - 3.0)
    s3 = sn * (3.0 - 4.0 * sn * sn)
    c4 = 2.0 * c2 * c2 - 1.0
    s4 = 2.0 * s2 * c2
    t = (1.0 - 0.17 * (c * _COS30 + sn * _SIN30) + 0.24 * c2 + 0.32 * (c3 * _COS6 - s3 * _SIN6)
         - 0.20 * (c4 * _COS63 + s4 * _SIN63))
    dtheta = 30.0 * np.exp(-(((hbarp - 275.0) / 25.0) ** 2))
    cb2 = cbarp * cbarp
    cbarp7 = cb2 * cb2 * cb2 * cbarp
    rc = 2.0 * np.sqrt(cbarp7 / (cbarp7 + 6103515625.0))
    lb50 = (lbar - 50.0) ** 2
    sl = 1.0 + 0.015 * lb50 / np.sqrt(20.0 + lb50)
    sc = 1.0 + 0.045 * cbarp
    sh = 1.0 + 0.015 * cbarp * t
    rt = -np.sin(np.radians(2.0 * dtheta)) * rc
    fl = dlp / sl
    fc = dcp / sc
    fh = dHp / sh
    return np.sqrt(fl * fl + fc * fc + fh * fh + rt * fc * fh)


_COS30, _SIN30 = float(np.cos(np.radians(30.0))), float(np.sin(np.radians(30.0)))
_COS6, _SIN6 = float(np.cos(np.radians(6.0))), float(np.sin(np.radians(6.0)))
_COS63, _SIN63 = float(np.cos(np.radians(63.0))), float(np.sin(np.radians(63.0)))


@nb.njit(cache=True, parallel=True)
def _ciede2000_mean_kernel(syn, obs, bg, bg_de, out):  # pragma: no cover - numba
    # where a synthesised pixel is the background itself (the model misses it), its difference is the
    # same for every particle: ``bg_de[j]``, computed once per call
    n, s = syn.shape[0], syn.shape[1]
    for i in nb.prange(n):
        acc = 0.0
        for j in range(s):
            l1 = syn[i, j, 0]
            a1 = syn[i, j, 1]
            b1 = syn[i, j, 2]
            if l1 == bg[j, 0] and a1 == bg[j, 1] and b1 == bg[j, 2]:
                acc += bg_de[j]
            else:
                acc += ciede2000_scalar(l1, a1, b1, obs[j, 0], obs[j, 1], obs[j, 2])
        out[i] = acc / max(s, 1)


@nb.njit(cache=True)
def _ciede2000_pairs(x, y, out):  # pragma: no cover - numba
    for j in range(x.shape[0]):
        out[j] = ciede2000_scalar(x[j, 0], x[j, 1], x[j, 2], y[j, 0], y[j, 1], y[j, 2])


def ciede2000_mean_fast(
    synthesised: np.ndarray, observed: np.ndarray, background: np.ndarray | None = None
) -> np.ndarray:
    """Mean CIEDE2000 of ``N`` pixel sets against one: ``(N, S, 3)``, ``(S, 3)`` -> ``(N,)`` (compiled).

    ``background`` (S, 3): the colours a pixel shows where the model misses it (the synthesised
    image's background); such pixels are scored once, not once per particle. Tested equal to
    ``delta_e_ciede2000(synthesised, observed[None]).mean(1)``.
    """
    syn = np.ascontiguousarray(synthesised, dtype=np.float64)
    obs = np.ascontiguousarray(observed, dtype=np.float64)
    if syn.ndim != 3 or syn.shape[2] != 3 or obs.shape != syn.shape[1:]:
        raise InputError(f"expected (N, S, 3) and (S, 3), got {syn.shape} and {obs.shape}", field="observed")
    if background is None:
        bg = np.full(obs.shape, np.nan)  # NaN equals nothing: every pixel is scored
        bg_de = np.zeros(obs.shape[0])
    else:
        bg = np.ascontiguousarray(background, dtype=np.float64)
        if bg.shape != obs.shape:
            raise InputError(f"expected {obs.shape}, got {bg.shape}", field="background")
        bg_de = np.empty(obs.shape[0])
        _ciede2000_pairs(bg, obs, bg_de)
    out = np.empty(syn.shape[0])
    _ciede2000_mean_kernel(syn, obs, bg, bg_de, out)
    return out
