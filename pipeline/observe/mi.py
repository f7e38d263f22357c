"""Mutual information between the observed and the synthesised image (thesis 6.3).

The synthesised image is the model rendered over the mean background (so background pixels agree by
construction and the body's pixels carry the information). For each CIELab channel ``c`` the joint
density of (observed, synthesised) values is a Parzen-window estimate: values are binned into
``bins`` bins over the channel's range, the joint histogram is smoothed with a Gaussian window of
``sigma`` bins (the Parzen kernel on the binned data), and

``MI_c = sum_{u,v} p(u, v) log(p(u, v) / (p(u) p(v)))``  (nats).

The energy (eq. 6.3.2) is ``E = -(k_L MI_L + k_a MI_a + k_b MI_b)``: lower is better.

Properties the tests check: ``MI(x, x)`` is the largest ``MI(x, .)`` (it equals the smoothed entropy
of ``x``), it is unchanged by an intensity inversion ``y -> range_max + range_min - y`` (a bijection of
the bins), and it drops as the synthesised image is shifted away from alignment.

Channel ranges: ``L`` in [0, 100], ``a`` and ``b`` in [-110, 110] by default.

Fast path (:func:`mi_samples`, :func:`mi_joint_at_faces`, :func:`mi_energy_from_joints`): the
tracker evaluates hundreds of poses per layer against one observation. Everything about the
observation is binned once per frame: the observed value's bin at each pixel, the background's bin
there, and the joint histogram of a render that covers nothing (observed against background). A
pose's joint histogram is that one with each covered pixel moved from its (observed, background)
cell to its (observed, model) cell, so the work per pose follows the pixels the model covers, and
the model's colour there is interpolated from the visible face straight into the histogram (no
synthesised image). The counts are those of :func:`mi_energy` on the synthesised image, exactly
(tested).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numba as nb
import numpy as np
from scipy import ndimage

from pipeline.core.errors import InputError
from pipeline.render.raster import sample_rows
from pipeline.render.scene import perspective_weights

log = logging.getLogger(__name__)

LAB_RANGES = ((0.0, 100.0), (-110.0, 110.0), (-110.0, 110.0))


@dataclass(frozen=True)
class MIConfig:
    """Settings of the mutual-information energy (eq. 6.3.2).

    Attributes
    ----------
    bins : histogram bins per channel.
    sigma : Parzen window (Gaussian) width in bins; 0 = plain histogram.
    weights : ``(k_L, k_a, k_b)``.
    ranges : value range per channel.
    """

    bins: int = 32
    sigma: float = 1.0
    weights: tuple[float, float, float] = (1.0, 1.0, 1.0)
    ranges: tuple[tuple[float, float], ...] = LAB_RANGES

    def __post_init__(self) -> None:
        if not (isinstance(self.bins, int) and 2 <= self.bins <= 1024):
            raise InputError(f"must be an int in [2, 1024], got {self.bins!r}", field="bins")
        if not (np.isfinite(self.sigma) and self.sigma >= 0):
            raise InputError(f"must be finite and >= 0, got {self.sigma!r}", field="sigma")
        if len(self.weights) != 3 or not all(np.isfinite(w) and w >= 0 for w in self.weights):
            raise InputError(f"expected 3 finite weights >= 0, got {self.weights!r}", field="weights")
        if len(self.ranges) != 3 or not all(hi > lo for lo, hi in self.ranges):
            raise InputError(f"expected 3 (low, high) ranges, got {self.ranges!r}", field="ranges")


def _bin(values: np.ndarray, lo: float, hi: float, bins: int) -> np.ndarray:
    q = np.floor((np.asarray(values, dtype=np.float64) - lo) * (bins / (hi - lo))).astype(np.int64)
    return np.clip(q, 0, bins - 1)


def _mi_from_joint(joint: np.ndarray, sigma: float) -> np.ndarray:
    """MI (nats) of joint histograms ``(..., B, B)`` after Parzen smoothing."""
    j = joint.astype(np.float64)
    if sigma > 0:
        j = ndimage.gaussian_filter(j, sigma=[0] * (j.ndim - 2) + [sigma, sigma], mode="constant")
    total = j.sum(axis=(-2, -1), keepdims=True)
    p = j / np.maximum(total, 1e-300)
    px = p.sum(-1, keepdims=True)
    py = p.sum(-2, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(p > 0, p * (np.log(p) - np.log(px) - np.log(py)), 0.0)
    return t.sum(axis=(-2, -1))


def mutual_information(
    x: np.ndarray, y: np.ndarray, bins: int = 32, value_range: tuple[float, float] = (0.0, 1.0),
    sigma: float = 1.0,
) -> float:
    """Parzen-window mutual information (nats) of two equally shaped single-channel arrays (reference)."""
    x = np.asarray(x).ravel()
    y = np.asarray(y).ravel()
    if x.shape != y.shape:
        raise InputError(f"shapes differ: {x.shape} vs {y.shape}", field="y")
    lo, hi = value_range
    bx = _bin(x, lo, hi, bins)
    by = _bin(y, lo, hi, bins)
    joint = np.bincount(bx * bins + by, minlength=bins * bins).reshape(bins, bins)
    return float(_mi_from_joint(joint, sigma))


@nb.njit(cache=True, parallel=True)
def _joint_hist_batch(obs_bins, syn_bins, bins, out):  # pragma: no cover - numba
    n = syn_bins.shape[0]
    p = syn_bins.shape[1]
    for k in nb.prange(n):
        for i in range(p):
            out[k, obs_bins[i], syn_bins[k, i]] += 1


def mi_energy(
    observed_lab: np.ndarray,
    synthesised_lab: np.ndarray,
    config: MIConfig | None = None,
    samples: np.ndarray | None = None,
) -> np.ndarray:
    """MI energy eq. 6.3.2 of N synthesised images against one observation.

    Parameters
    ----------
    observed_lab : (H, W, 3) float Lab, the observed image.
    synthesised_lab : (N, H, W, 3) float Lab, the model rendered over the mean background.
    config : bins, Parzen width and channel weights.
    samples : optional 1-D int array of flat pixel indices to use (a gradual-sampling set);
        all pixels when ``None``.

    Returns
    -------
    (N,) float64, ``-(k_L MI_L + k_a MI_a + k_b MI_b)`` in nats.
    """
    config = config or MIConfig()
    obs = np.asarray(observed_lab)
    syn = np.asarray(synthesised_lab)
    if syn.ndim == 3:
        syn = syn[None]
    if obs.ndim != 3 or syn.shape[1:] != obs.shape:
        raise InputError(f"synthesised shape {syn.shape} does not match observed {obs.shape}",
                         field="synthesised_lab")
    n = syn.shape[0]
    o = obs.reshape(-1, 3)
    s = syn.reshape(n, -1, 3)
    if samples is not None:
        idx = np.asarray(samples, dtype=np.int64)
        o = o[idx]
        s = s[:, idx]
    b = config.bins
    energy = np.zeros(n)
    for c in range(3):
        k = config.weights[c]
        if k == 0:
            continue
        lo, hi = config.ranges[c]
        ob = _bin(o[:, c], lo, hi, b)
        sb = _bin(s[:, :, c], lo, hi, b)
        joint = np.zeros((n, b, b), dtype=np.int64)
        _joint_hist_batch(ob, np.ascontiguousarray(sb), b, joint)
        energy -= k * _mi_from_joint(joint, config.sigma)
    return energy


def compose_over_background(
    model_lab: np.ndarray, model_mask: np.ndarray, background_lab: np.ndarray
) -> np.ndarray:
    """The synthesised image of 6.3: model colours where the mask is set, mean background elsewhere.

    ``model_lab (N, H, W, 3)``, ``model_mask (N, H, W)``, ``background_lab (H, W, 3)`` -> (N, H, W, 3).
    """
    mask = np.asarray(model_mask, dtype=bool)[..., None]
    return np.where(mask, model_lab, np.asarray(background_lab)[None]).astype(np.float32)


@dataclass(frozen=True)
class MISamples:
    """One frame's observation at the MI pixels, binned (:func:`mi_samples`).

    ``obs_bins`` / ``bg_bins``: (Vw, S_max, 3) int64 bins of the observed / background values at the
    sorted samples of ``rows`` (a :class:`pipeline.render.raster.SampleRows`); ``bg_joint``: (Vw, 3, B, B)
    int64, the joint histogram (observed, background) over each view's samples; ``obs_joint``: the
    same shape, the observation against itself (its ``MI(obs, obs)``, the largest MI any synthesis
    reaches); ``lo`` / ``scale``: the binning ``floor((value - lo) * scale)`` per channel.
    """

    rows: object
    obs_bins: np.ndarray
    bg_bins: np.ndarray
    bg_joint: np.ndarray
    obs_joint: np.ndarray
    lo: np.ndarray
    scale: np.ndarray


def mi_samples(observed: np.ndarray, background: np.ndarray, pixels, size,
               config: MIConfig | None = None) -> MISamples:
    """Bin a frame's observation and background at each view's pixels, once per frame.

    ``observed``, ``background``: (Vw, H*W, 3) or (Vw, H, W, 3) Lab; ``pixels``: per view, flat
    indices; ``size``: (width, height).
    """
    config = config or MIConfig()
    rows = sample_rows(pixels, size)
    vw = rows.n_views
    w, h = rows.size
    obs = np.asarray(observed, dtype=np.float64).reshape(vw, -1, 3)
    bg = np.asarray(background, dtype=np.float64).reshape(vw, -1, 3)
    if obs.shape[1] != w * h or bg.shape[1] != w * h:
        raise InputError(f"expected {vw} Lab images of {w}x{h}, got {np.shape(observed)} / "
                         f"{np.shape(background)}", field="observed")
    b = config.bins
    smax = rows.sample_x.shape[1]
    ob = np.zeros((vw, smax, 3), np.int64)
    bb = np.zeros((vw, smax, 3), np.int64)
    joint = np.zeros((vw, 3, b, b), np.int64)
    self_joint = np.zeros_like(joint)
    for v, order in enumerate(rows.order):
        idx = np.asarray(pixels[v], dtype=np.int64).ravel()[order]
        for c, (lo, hi) in enumerate(config.ranges):
            ob[v, : len(idx), c] = _bin(obs[v, idx, c], lo, hi, b)
            bb[v, : len(idx), c] = _bin(bg[v, idx, c], lo, hi, b)
            np.add.at(joint[v, c], (ob[v, : len(idx), c], bb[v, : len(idx), c]), 1)
            np.add.at(self_joint[v, c], (ob[v, : len(idx), c], ob[v, : len(idx), c]), 1)
    lo = np.array([r[0] for r in config.ranges], dtype=np.float64)
    scale = np.array([b / (r[1] - r[0]) for r in config.ranges], dtype=np.float64)
    return MISamples(rows, ob, bb, joint, self_joint, lo, scale)


@nb.njit(cache=True, parallel=True)
def _mi_joint_kernel(face_at, sv, faces, colours, sample_x, sample_y, counts, obs_bins, bg_bins, bg_joint,
                     lo, scale, bins, out):  # pragma: no cover - numba
    n, vw = face_at.shape[0], face_at.shape[1]
    nch = out.shape[2]
    for t in nb.prange(n * vw):
        i = t // vw
        v = t - i * vw
        o = out[i, v]
        o[:, :, :] = bg_joint[v]
        svi = sv[i, v]
        for s in range(counts[v]):
            f = face_at[i, v, s]
            if f < 0:
                continue
            i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
            q0, q1, q2, qs = perspective_weights(svi, i0, i1, i2, float(sample_x[v, s]),
                                                 float(sample_y[v, s]))
            for c in range(nch):
                val = (q0 * colours[i0, c] + q1 * colours[i1, c] + q2 * colours[i2, c]) / qs
                q = np.floor((val - lo[c]) * scale[c])  # the binning of _bin
                k = 0 if q < 0 else (bins - 1 if q > bins - 1 else int(q))
                ob = obs_bins[v, s, c]
                o[c, ob, bg_bins[v, s, c]] -= 1
                o[c, ob, k] += 1


def mi_joint_at_faces(face_at: np.ndarray, screen: np.ndarray, faces: np.ndarray, colours: np.ndarray,
                      samples: MISamples) -> np.ndarray:
    """Joint histograms ``(N, Vw, 3, B, B)`` int64 of the observation against each render's synthesised
    image (the model over the background) at ``samples``, from the visible face ``face_at (N, Vw, S_max)``
    at each sorted sample (-1: background; :func:`pipeline.render.raster.faces_at_samples`)."""
    fa = np.ascontiguousarray(face_at, dtype=np.int32)
    sv = np.ascontiguousarray(screen, dtype=np.float64)
    n, vw = fa.shape[:2]
    b = samples.bg_joint.shape[-1]
    out = np.empty((n, vw, 3, b, b), np.int64)
    r = samples.rows
    _mi_joint_kernel(fa, sv, np.ascontiguousarray(faces, dtype=np.int64),
                     np.ascontiguousarray(colours, dtype=np.float64), r.sample_x, r.sample_y, r.counts,
                     samples.obs_bins, samples.bg_bins, samples.bg_joint, samples.lo, samples.scale, b, out)
    return out


def parzen_kernel(sigma: float) -> np.ndarray:
    """The 1-D Gaussian window of :func:`scipy.ndimage.gaussian_filter` (radius ``int(4 sigma + 0.5)``)."""
    r = int(4.0 * float(sigma) + 0.5)
    x = np.arange(-r, r + 1, dtype=np.float64)
    k = np.exp(-0.5 * (x / sigma) ** 2)
    return k / k.sum()


@nb.njit(cache=True)
def _convolve_rows(src, kernel, r, out):  # pragma: no cover - numba
    """``out[u] = src[u] * kernel`` along each row, zero outside (``mode="constant"``)."""
    b = src.shape[1]
    for u in range(src.shape[0]):
        for v in range(b):
            acc = 0.0
            for t in range(-r, r + 1):
                vv = v + t
                if 0 <= vv < b:
                    acc += kernel[t + r] * src[u, vv]
            out[u, v] = acc


@nb.njit(cache=True, parallel=True)
def _mi_energy_kernel(joints, kernel, weights, out):  # pragma: no cover - numba
    n, nch, b = joints.shape[0], joints.shape[1], joints.shape[2]
    r = kernel.shape[0] // 2
    for i in nb.prange(n):
        tmp = np.empty((b, b))
        sm = np.empty((b, b))
        px = np.empty(b)
        py = np.empty(b)
        e = 0.0
        for c in range(nch):
            if weights[c] == 0.0:
                continue
            # separable Parzen smoothing, zero outside the histogram (gaussian_filter, mode="constant")
            _convolve_rows(joints[i, c], kernel, r, tmp)
            _convolve_rows(tmp.T, kernel, r, sm.T)
            total = sm.sum()
            if total <= 0.0:
                continue
            for u in range(b):
                px[u] = 0.0
                py[u] = 0.0
            for u in range(b):
                for v in range(b):
                    p = sm[u, v] / total
                    sm[u, v] = p
                    px[u] += p
                    py[v] += p
            # sum p log(p / (px py)) = sum p log p - sum px log px - sum py log py (the marginals
            # are the sums of p, and cells with p = 0 add nothing to any of the three)
            mi = 0.0
            for u in range(b):
                for v in range(b):
                    p = sm[u, v]
                    if p > 0.0:
                        mi += p * np.log(p)
            for u in range(b):
                if px[u] > 0.0:
                    mi -= px[u] * np.log(px[u])
                if py[u] > 0.0:
                    mi -= py[u] * np.log(py[u])
            e -= weights[c] * mi
        out[i] = e


def mi_energy_from_joints(joints: np.ndarray, config: MIConfig | None = None) -> np.ndarray:
    """Eq. 6.3.2 from joint histograms ``(..., 3, B, B)``: ``-(k_L MI_L + k_a MI_a + k_b MI_b)``.

    Compiled, one histogram per thread; the same numbers as :func:`_mi_from_joint` per channel (the
    Parzen window of scipy's ``gaussian_filter``; tested)."""
    config = config or MIConfig()
    j = np.asarray(joints)
    lead = j.shape[:-3]
    flat = np.ascontiguousarray(j.reshape((-1,) + j.shape[-3:]), dtype=np.float64)
    kernel = parzen_kernel(config.sigma) if config.sigma > 0 else np.ones(1)
    out = np.empty(flat.shape[0])
    _mi_energy_kernel(flat, kernel, np.asarray(config.weights, dtype=np.float64), out)
    return out.reshape(lead)
