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
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numba as nb
import numpy as np
from scipy import ndimage

from pipeline.core.errors import InputError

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
