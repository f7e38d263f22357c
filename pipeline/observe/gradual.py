"""Gradual sampling (thesis 6.4, Alg. 12): evaluate the likelihood on a growing set of pixels.

Per view, the image is tiled into square blocks. Each annealing layer ``m`` draws a pixel sample
set: block ``b`` gets ``NEP_b`` pixels (number of evaluation points), chosen uniformly without
replacement inside the block. Our reading of the thesis' equations:

- eq. 6.4.2, the sampling rate schedule: ``beta_m = beta_first (beta_last / beta_first)^(m / (L-1))``
  (geometric from a sparse first layer to a dense last one);
- eq. 6.4.1, the points per block: ``NEP_b = clip(round(beta_m n_b w_b), min_points, n_b)``
  with ``n_b`` the block's pixel count, ``w_b = (1 - u) s_b g_b / wbar + u`` (``wbar`` the
  pixel-weighted mean of ``s g``, ``u = 0.2`` a uniform share so no block is starved), ``s_b``
  the block error statistic and ``g_b = exp(-|c_b - c|^2 / (2 sigma_c^2))`` the Gaussian decay
  from the projected body centroid ``c`` (``sigma_c`` a fraction of the image diagonal); blocks
  that saturate (``NEP_b = n_b``) hand their excess to the others, so the total is ``beta_m`` of
  the image;
- block error statistics: after a layer's evaluation, for each block the mean over particles of the
  per-pixel error and its spread across particles, ``s_b = mean_b + std_b`` (blocks where particles
  disagree carry information); before any statistics ``s_b = 1``;
- block subdivision: blocks whose statistic lies above the ``split_quantile`` of all blocks and
  that are larger than ``min_block`` split into four;
- blurred images in the first layers: the observations are smoothed with a Gaussian of
  ``blur_sigma(m)`` (``blur_first`` pixels at layer 0, falling linearly to 0 at ``blur_layers``).

The sample set is an int64 array of flat pixel indices (sorted) with per-sample weights
``n_b / NEP_b``: a weighted sum over the samples estimates the full-image sum without bias.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.core.errors import InputError
from pipeline.core.validate import as_rng

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class GradualConfig:
    """Settings of gradual sampling (each field in pixels unless said).

    Attributes
    ----------
    block : starting block size.
    min_block : blocks are not split below this size.
    layers : annealing layers ``L``.
    beta_first, beta_last : sampled share of the pixels at the first and last layer (eq. 6.4.2).
    centroid_sigma : width of the Gaussian decay from the body centroid, as a share of the diagonal.
    split_quantile : blocks above this quantile of the statistic split (1 = never).
    min_points : the least number of points per block.
    blur_first : Gaussian blur (sigma) of the observations at layer 0.
    blur_layers : number of first layers that use blurred observations.
    """

    block: int = 16
    min_block: int = 4
    layers: int = 10
    beta_first: float = 0.03
    beta_last: float = 0.3
    centroid_sigma: float = 0.3
    split_quantile: float = 0.8
    min_points: int = 1
    blur_first: float = 2.0
    blur_layers: int = 3

    def __post_init__(self) -> None:
        if not (isinstance(self.block, int) and self.block >= 1):
            raise InputError(f"must be an int >= 1, got {self.block!r}", field="block")
        if not (isinstance(self.min_block, int) and 1 <= self.min_block <= self.block):
            raise InputError(f"must be an int in [1, block], got {self.min_block!r}", field="min_block")
        if not (isinstance(self.layers, int) and self.layers >= 1):
            raise InputError(f"must be an int >= 1, got {self.layers!r}", field="layers")
        for name in ("beta_first", "beta_last"):
            v = getattr(self, name)
            if not (0 < v <= 1):
                raise InputError(f"must be in (0, 1], got {v!r}", field=name)
        if not (self.centroid_sigma > 0):
            raise InputError(f"must be > 0, got {self.centroid_sigma!r}", field="centroid_sigma")
        if not (0 <= self.split_quantile <= 1):
            raise InputError(f"must be in [0, 1], got {self.split_quantile!r}", field="split_quantile")
        if not (isinstance(self.min_points, int) and self.min_points >= 0):
            raise InputError(f"must be an int >= 0, got {self.min_points!r}", field="min_points")
        if not (self.blur_first >= 0 and isinstance(self.blur_layers, int) and self.blur_layers >= 0):
            raise InputError("blur_first must be >= 0 and blur_layers an int >= 0", field="blur_first")

    def beta(self, layer: int) -> float:
        """Sampling rate ``beta_m`` at annealing layer ``layer`` (eq. 6.4.2)."""
        if self.layers == 1:
            return self.beta_last
        frac = min(max(layer, 0), self.layers - 1) / (self.layers - 1)
        return float(self.beta_first * (self.beta_last / self.beta_first) ** frac)

    def blur_sigma(self, layer: int) -> float:
        """Gaussian blur of the observations at ``layer`` (0 = full resolution)."""
        if layer >= self.blur_layers or self.blur_first == 0:
            return 0.0
        return float(self.blur_first * (1.0 - layer / self.blur_layers))


def blur(image: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian blur of an ``(H, W)`` or ``(H, W, C)`` float image (copy; ``sigma = 0``: unchanged)."""
    image = np.asarray(image, dtype=np.float32)
    if sigma <= 0:
        return image.copy()
    return cv2.GaussianBlur(image, (0, 0), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_REPLICATE)


def initial_blocks(height: int, width: int, block: int) -> np.ndarray:
    """Tile an image into blocks ``(B, 4)`` int64 rows ``(y0, x0, h, w)`` (edge blocks clipped)."""
    ys = np.arange(0, height, block)
    xs = np.arange(0, width, block)
    y0, x0 = np.meshgrid(ys, xs, indexing="ij")
    y0 = y0.ravel()
    x0 = x0.ravel()
    hh = np.minimum(block, height - y0)
    ww = np.minimum(block, width - x0)
    return np.stack([y0, x0, hh, ww], 1).astype(np.int64)


def block_statistics(errors: np.ndarray, blocks: np.ndarray) -> np.ndarray:
    """Block error statistic ``s_b = mean_b + std_b`` from per-particle error images.

    ``errors (N, H, W)`` float (e.g. XOR or colour difference per pixel), ``blocks (B, 4)`` -> ``(B,)``:
    each block's mean error per particle, then its mean over particles plus its spread across them.
    """
    e = np.asarray(errors, dtype=np.float64)
    if e.ndim == 2:
        e = e[None]
    # summed-area table per particle: block sums in O(1) each
    sat = np.zeros((e.shape[0], e.shape[1] + 1, e.shape[2] + 1))
    sat[:, 1:, 1:] = e.cumsum(1).cumsum(2)
    y0, x0, h, w = blocks.T
    s = sat[:, y0 + h, x0 + w] - sat[:, y0, x0 + w] - sat[:, y0 + h, x0] + sat[:, y0, x0]
    per = s / (h * w)
    return per.mean(0) + per.std(0)


def subdivide(
    blocks: np.ndarray, stats: np.ndarray, quantile: float, min_block: int
) -> tuple[np.ndarray, np.ndarray]:
    """Split blocks whose statistic is above ``quantile`` (and larger than ``min_block``) into four.

    Returns the new blocks and their inherited statistics.
    """
    if quantile >= 1 or len(blocks) == 0:
        return blocks, stats
    thr = np.quantile(stats, quantile)
    split = (stats > thr) & (blocks[:, 2] >= 2 * min_block) & (blocks[:, 3] >= 2 * min_block)
    keep_b, keep_s = blocks[~split], stats[~split]
    parts, pstats = [keep_b], [keep_s]
    for (y0, x0, h, w), s in zip(blocks[split], stats[split], strict=True):
        h1, w1 = h // 2, w // 2
        kids = np.array([[y0, x0, h1, w1], [y0, x0 + w1, h1, w - w1],
                         [y0 + h1, x0, h - h1, w1], [y0 + h1, x0 + w1, h - h1, w - w1]], dtype=np.int64)
        parts.append(kids)
        pstats.append(np.full(4, s))
    return np.concatenate(parts), np.concatenate(pstats)


def points_per_block(
    blocks: np.ndarray, stats: np.ndarray, beta: float, centroid: tuple[float, float] | None,
    sigma_px: float, min_points: int, mix: float = 0.2,
) -> np.ndarray:
    """``NEP_b`` of eq. 6.4.1 for each block ``(B,)`` int64 (see the module docstring)."""
    n_b = (blocks[:, 2] * blocks[:, 3]).astype(np.float64)
    s = np.maximum(np.asarray(stats, dtype=np.float64), 0.0) + 1e-6
    if centroid is None:
        g = np.ones(len(blocks))
    else:
        cy = blocks[:, 0] + 0.5 * blocks[:, 2] - 0.5
        cx = blocks[:, 1] + 0.5 * blocks[:, 3] - 0.5
        d2 = (cx - centroid[0]) ** 2 + (cy - centroid[1]) ** 2
        g = np.exp(-d2 / (2.0 * sigma_px**2))
    w = s * g
    w = w / max(float(np.sum(w * n_b) / np.sum(n_b)), 1e-300)
    w = (1.0 - mix) * w + mix  # a uniform share keeps every block explored
    target = beta * float(n_b.sum())
    nep = beta * n_b * w
    for _ in range(8):  # blocks saturate at n_b: hand their excess to the others
        full = nep >= n_b
        nep = np.minimum(nep, n_b)
        short = target - float(nep.sum())
        free = float(nep[~full].sum())
        if short <= 0.5 or free <= 0:
            break
        nep[~full] *= 1.0 + short / free
    nep = np.round(nep)
    return np.clip(nep, min_points, n_b).astype(np.int64)


def sample_block_pixels(
    blocks: np.ndarray, nep: np.ndarray, width: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Draw ``nep[b]`` distinct pixels in each block: sorted flat indices and weights ``n_b / NEP_b``."""
    idx_parts, w_parts = [], []
    for (y0, x0, h, w), k in zip(blocks, nep, strict=True):
        if k <= 0:
            continue
        n = int(h * w)
        pick = rng.choice(n, size=int(k), replace=False) if k < n else np.arange(n)
        yy = y0 + pick // w
        xx = x0 + pick % w
        idx_parts.append(yy * width + xx)
        w_parts.append(np.full(len(pick), n / len(pick)))
    if not idx_parts:
        return np.zeros(0, np.int64), np.zeros(0)
    idx = np.concatenate(idx_parts).astype(np.int64)
    wts = np.concatenate(w_parts)
    order = np.argsort(idx, kind="stable")
    return idx[order], wts[order]


class GradualSampler:
    """Per-view gradual sampling state (Alg. 12): blocks, statistics, the current sample set.

    Parameters
    ----------
    height, width : image size (pixels).
    config : :class:`GradualConfig`.
    rng : random generator or seed.

    Usage per annealing layer: ``set_layer(m, centroid)`` draws the sample set (``indices``,
    ``weights``, ``mask``); after evaluating the particles, ``update(errors)`` feeds the per-pixel
    error images ``(N, H, W)`` (or their values at the samples, ``(N, S)``) back as block statistics
    and subdivides the busiest blocks for the next layer.
    """

    def __init__(self, height: int, width: int, config: GradualConfig | None = None,
                 rng: np.random.Generator | int | None = None) -> None:
        self.config = config or GradualConfig()
        self.height, self.width = int(height), int(width)
        self.rng = as_rng(rng)
        self.blocks = initial_blocks(self.height, self.width, self.config.block)
        self.stats = np.ones(len(self.blocks))
        self.layer = 0
        self.centroid: tuple[float, float] | None = None
        self.indices = np.zeros(0, np.int64)
        self.weights = np.zeros(0)
        self.set_layer(0)

    @property
    def mask(self) -> np.ndarray:
        """The current sample set as an ``(H, W)`` bool mask."""
        m = np.zeros(self.height * self.width, bool)
        m[self.indices] = True
        return m.reshape(self.height, self.width)

    @property
    def fraction(self) -> float:
        """Share of the image's pixels in the current sample set."""
        return len(self.indices) / (self.height * self.width)

    def set_layer(self, layer: int, centroid: tuple[float, float] | None = None) -> None:
        """Draw the sample set of annealing layer ``layer``; ``centroid`` = projected body centre (x, y)."""
        self.layer = int(layer)
        if centroid is not None:
            self.centroid = (float(centroid[0]), float(centroid[1]))
        cfg = self.config
        sigma = cfg.centroid_sigma * float(np.hypot(self.height, self.width))
        nep = points_per_block(self.blocks, self.stats, cfg.beta(self.layer), self.centroid, sigma,
                               cfg.min_points)
        self.indices, self.weights = sample_block_pixels(self.blocks, nep, self.width, self.rng)

    def update(self, errors: np.ndarray) -> None:
        """Feed back per-pixel errors of the evaluated particles and subdivide busy blocks.

        ``errors``: ``(N, H, W)`` full error images, or ``(N, S)`` values at the current samples
        (blocks then use the samples that fell inside them).
        """
        e = np.asarray(errors, dtype=np.float64)
        if e.ndim == 2 and e.shape[1] == len(self.indices) and e.shape != (self.height, self.width):
            full = np.zeros((e.shape[0], self.height * self.width))
            cnt = np.zeros(self.height * self.width)
            full[:, self.indices] = e
            cnt[self.indices] = 1
            stats_sum = block_statistics(full.reshape(-1, self.height, self.width), self.blocks)
            frac = block_statistics(cnt.reshape(1, self.height, self.width), self.blocks)
            # block mean over sampled pixels only: scale by the sampled share (std term approximate)
            self.stats = np.where(frac > 0, stats_sum / np.maximum(frac, 1e-12), self.stats)
        else:
            if e.ndim == 2:
                e = e[None]
            if e.shape[1:] != (self.height, self.width):
                raise InputError(f"expected (N, {self.height}, {self.width}) or (N, S), got {e.shape}",
                                 field="errors")
            self.stats = block_statistics(e, self.blocks)
        self.blocks, self.stats = subdivide(self.blocks, self.stats, self.config.split_quantile,
                                            self.config.min_block)
