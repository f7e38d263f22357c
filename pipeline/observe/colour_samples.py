"""CIEDE2000 of the model at sampled pixels, from the visible faces, in one compiled pass (thesis 6.2).

The colour term of the tracker (:class:`pipeline.observe.likelihood.ColourDeltaE`) compares, at a
fixed set of sample pixels per view, the synthesised colour (the model's vertex colours in CIELab,
drawn over the background) with the observed one by CIEDE2000 (Sharma, Wu & Dalal 2005; the
thesis' 6.2.1 measure). Per render the steps are: the visible face at each sample (the z-buffer at
the samples only, :func:`pipeline.render.raster.faces_at_samples`, or fused with the silhouette pass,
:func:`pipeline.render.fused.fused_silhouette_scores` with ``samples``), then, here, in one loop:
perspective-correct interpolation of the vertex colours
(:func:`pipeline.render.scene.perspective_weights`) and the colour difference against the
observation (:func:`pipeline.observe.colour.ciede2000_scalar`), summed per render. No ``(N, S, 3)``
colour array is written, and a sample where the background shows costs one load: its difference
``CIEDE2000(background, observed)`` is the same for every render, computed once per frame.

Conventions
-----------
- Samples are per view, sorted by flat pixel index (:class:`pipeline.render.raster.SampleRows`);
  the sum runs in that order, so the result equals
  ``ciede2000_mean_fast(Scene.colours_at(...), observed, background)`` for sorted sample sets bit
  for bit (tested), and the numpy ``delta_e_ciede2000`` on full colour renders to float rounding.
- Colours are CIELab float64; the mean is over each view's samples (``counts[v]``).

Maintenance note: numba's on-disk cache of the kernel here is keyed on this file only; the helpers
it inlines live in ``render/scene.py`` and ``observe/colour.py`` (see ``render/fused.py``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numba as nb
import numpy as np

from pipeline.core.errors import InputError
from pipeline.observe.colour import ciede2000_scalar
from pipeline.render.raster import SampleRows, n_chunks, sample_rows
from pipeline.render.scene import perspective_weights

__all__ = ["ColourSamples", "ciede2000_at_samples", "colour_samples"]


@dataclass(frozen=True)
class ColourSamples:
    """The observation at a frame's colour sample pixels, kernel-ready (build with :func:`colour_samples`).

    Attributes
    ----------
    rows : the per-view sample pixels sorted into rows.
    observed : (Vw, S_max, 3) float64 observed Lab at the sorted samples (zero-padded).
    background : (Vw, S_max, 3) float64 background Lab there (the synthesised image where the model
        misses a sample).
    background_de : (Vw, S_max) float64 ``CIEDE2000(background, observed)`` per sample.
    """

    rows: SampleRows
    observed: np.ndarray
    background: np.ndarray
    background_de: np.ndarray


@nb.njit(cache=True)
def _pairs_kernel(x, y, counts, out):  # pragma: no cover - numba
    for v in range(x.shape[0]):
        for k in range(counts[v]):
            out[v, k] = ciede2000_scalar(
                x[v, k, 0], x[v, k, 1], x[v, k, 2], y[v, k, 0], y[v, k, 1], y[v, k, 2]
            )


def colour_samples(
    observed: np.ndarray, background: np.ndarray, pixels: Sequence[np.ndarray], size: Sequence[int]
) -> ColourSamples:
    """Gather the observation at each view's sample pixels.

    Parameters
    ----------
    observed, background : (Vw, H*W, 3) or (Vw, H, W, 3) Lab images of the frame (observed image,
        the background the model is drawn over).
    pixels : per view, (S_v,) int flat pixel indices ``y * W + x`` (any order, no duplicates).
    size : (width, height).
    """
    rows = sample_rows(pixels, size)
    w, h = rows.size
    vw = rows.n_views
    obs = np.asarray(observed).reshape(vw, -1, 3) if np.ndim(observed) >= 3 else np.asarray(observed)
    bg = np.asarray(background).reshape(vw, -1, 3) if np.ndim(background) >= 3 else np.asarray(background)
    for name, a in (("observed", obs), ("background", bg)):
        if a.shape != (vw, w * h, 3):
            raise InputError(f"expected ({vw}, {h}, {w}, 3) Lab images, got {np.shape(a)}", field=name)
    smax = rows.sample_x.shape[1]
    o = np.zeros((vw, smax, 3))
    b = np.zeros((vw, smax, 3))
    for v, order in enumerate(rows.order):
        idx = np.asarray(pixels[v], dtype=np.int64).ravel()[order]
        o[v, : len(idx)] = obs[v][idx]
        b[v, : len(idx)] = bg[v][idx]
    de = np.zeros((vw, smax))
    _pairs_kernel(b, o, rows.counts, de)
    return ColourSamples(rows, o, b, de)


@nb.njit(cache=True, parallel=True)
def _ciede2000_at_samples_kernel(
    face_at, sv, view, faces, colours, sample_x, sample_y, counts, obs, bg_de, out, nc
):  # pragma: no cover - numba
    B = sv.shape[0]
    for c in nb.prange(nc):
        for b in range(c, B, nc):
            v = view[b]
            svb = sv[b]
            fb = face_at[b]
            acc = 0.0
            for k in range(counts[v]):
                f = fb[k]
                if f < 0:  # the background shows: its difference is the same for every render
                    acc += bg_de[v, k]
                    continue
                i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
                q0, q1, q2, qs = perspective_weights(
                    svb, i0, i1, i2, float(sample_x[v, k]), float(sample_y[v, k])
                )
                l1 = (q0 * colours[i0, 0] + q1 * colours[i1, 0] + q2 * colours[i2, 0]) / qs
                a1 = (q0 * colours[i0, 1] + q1 * colours[i1, 1] + q2 * colours[i2, 1]) / qs
                b1 = (q0 * colours[i0, 2] + q1 * colours[i1, 2] + q2 * colours[i2, 2]) / qs
                acc += ciede2000_scalar(l1, a1, b1, obs[v, k, 0], obs[v, k, 1], obs[v, k, 2])
            out[b] = acc / max(counts[v], 1)


def ciede2000_at_samples(
    face_at: np.ndarray, screen: np.ndarray, faces: np.ndarray, colours: np.ndarray, samples: ColourSamples
) -> np.ndarray:
    """Mean CIEDE2000 of the model over each view's samples, per render.

    Parameters
    ----------
    face_at : (N, Vw, S_max) int32 visible face at the sorted samples, -1 = background
        (:func:`pipeline.render.raster.faces_at_samples`).
    screen : (N, Vw, V, 3) screen vertices of the same renders.
    faces : (F, 3) int faces; colours : (V, 3) per-vertex model colours, CIELab.
    samples : the frame's :class:`ColourSamples`.

    Returns
    -------
    (N, Vw) float64: ``1/S_v sum_k dE00(c_model(p_k), c_obs(p_k))``, the model over the background.
    """
    sv = np.asarray(screen, dtype=np.float64)
    fa = np.asarray(face_at)
    rows = samples.rows
    if sv.ndim != 4 or sv.shape[3] != 3 or sv.shape[1] != rows.n_views:
        raise InputError(f"expected (N, {rows.n_views}, V, 3), got {sv.shape}", field="screen")
    n, vw, nv, _ = sv.shape
    if fa.shape != (n, vw, rows.sample_x.shape[1]) or fa.dtype != np.int32:
        raise InputError(
            f"expected ({n}, {vw}, {rows.sample_x.shape[1]}) int32, got {fa.shape} {fa.dtype}",
            field="face_at",
        )
    cols = np.ascontiguousarray(colours, dtype=np.float64)
    if cols.shape != (nv, 3):
        raise InputError(f"expected ({nv}, 3) Lab vertex colours, got {cols.shape}", field="colours")
    f = np.ascontiguousarray(faces, dtype=np.int32)
    flat = np.ascontiguousarray(sv.reshape(n * vw, nv, 3))
    view = np.tile(np.arange(vw, dtype=np.int32), n)
    out = np.empty(n * vw)
    _ciede2000_at_samples_kernel(np.ascontiguousarray(fa.reshape(n * vw, -1)), flat, view, f, cols,
                                 rows.sample_x, rows.sample_y, rows.counts, samples.observed,
                                 samples.background_de, out, n_chunks(n * vw))  # fmt: skip
    return out.reshape(n, vw)
