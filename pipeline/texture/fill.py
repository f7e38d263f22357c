"""Filling what no camera saw (thesis 6.2, case 3) and the atlas around the charts.

- :func:`one_ring_fill`: the iterative one-ring filling of unbound vertices. An uncoloured vertex takes
  the mean colour of its coloured one-ring neighbours once at least 80 % of its neighbours are
  coloured; this repeats until nothing changes, then with 60 %, 40 % and 20 %, then with any coloured
  neighbour. Vertices that still have none (parts of the mesh cut off from every coloured vertex)
  take the colour of the nearest coloured vertex in space, or the mean colour without positions: "the
  remaining triangles". Works on the welded mesh (:class:`pipeline.texture.binding.Weld`).
  :func:`one_ring_fill_reference` is the same, written as plain loops, for the tests.
- :func:`fill_gutter`: texels outside every chart take the colour of the nearest chart texel, so the
  bilinear lookups of the renderer never bleed the empty atlas into the seams.
- :func:`inpaint_texels`: OpenCV inpainting (Telea) of texels no camera saw, as an option.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
from scipy import ndimage

from pipeline.core.errors import InputError

__all__ = [
    "THRESHOLDS",
    "fill_gutter",
    "inpaint_texels",
    "one_ring_adjacency",
    "one_ring_fill",
    "one_ring_fill_reference",
]

#: The filling thresholds of 6.2: share of coloured one-ring neighbours an uncoloured vertex needs.
THRESHOLDS = (0.8, 0.6, 0.4, 0.2)


def one_ring_adjacency(faces: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """CSR one-ring adjacency ``(indptr (n + 1,), indices)`` of a triangle mesh, each neighbour once.

    Parameters
    ----------
    faces : (F, 3) vertex indices; n_vertices : number of vertices (isolated ones get no neighbour).
    """
    f = np.asarray(faces, dtype=np.int64)
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    edges = np.concatenate([edges, edges[:, ::-1]])
    edges = edges[edges[:, 0] != edges[:, 1]]
    edges = np.unique(edges, axis=0)  # sorted by source, then target
    indptr = np.zeros(int(n_vertices) + 1, dtype=np.int64)
    np.add.at(indptr, edges[:, 0] + 1, 1)
    return np.cumsum(indptr), edges[:, 1].copy()


def _check(colours: np.ndarray, known: np.ndarray, indptr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = np.array(colours, dtype=np.float64)
    k = np.array(known, dtype=bool)
    if c.ndim != 2 or k.shape != (c.shape[0],) or len(indptr) != c.shape[0] + 1:
        raise InputError(
            f"colours (G, C), known (G,) and the adjacency (G + 1 offsets) disagree: {c.shape}, {k.shape}, "
            f"{len(indptr)}", field="colours",
        )  # fmt: skip
    return c, k


def one_ring_fill(
    colours: np.ndarray,
    known: np.ndarray,
    indptr: np.ndarray,
    indices: np.ndarray,
    *,
    thresholds: Sequence[float] = THRESHOLDS,
    positions: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Iterative one-ring filling of uncoloured vertices (6.2 case 3; module docstring).

    Parameters
    ----------
    colours : (G, C) colours; rows where ``known`` is False are ignored.
    known : (G,) bool, coloured vertices.
    indptr, indices : CSR one-ring adjacency (``Weld.indptr``, ``Weld.indices``).
    thresholds : the decreasing shares of coloured neighbours (default 80 %, 60 %, 40 %, 20 %); a last
        pass with "any coloured neighbour" always follows.
    positions : optional (G, 3) vertex positions for the last resort (nearest coloured vertex).

    Returns
    -------
    colours : (G, C) float64, every row coloured (unless no vertex was known at all).
    stage : (G,) int8: -1 known from the start, ``i`` filled in pass ``i`` (``len(thresholds)`` = any
        neighbour, ``len(thresholds) + 1`` = the remaining vertices).
    """
    out, done = _check(colours, known, indptr)
    indptr = np.asarray(indptr, dtype=np.int64)
    indices = np.asarray(indices, dtype=np.int64)
    G, C = out.shape
    stage = np.where(done, -1, 127).astype(np.int8)
    if not done.any():
        return out, stage
    deg = np.diff(indptr)
    src = np.repeat(np.arange(G), deg)
    passes = [float(t) for t in thresholds] + [0.0]
    for i, tau in enumerate(passes):
        while not done.all():
            kn = done[indices]
            n_known = np.bincount(src, weights=kn, minlength=G)
            share = n_known / np.maximum(deg, 1)
            take = ~done & (n_known > 0) & (share >= tau - 1e-12)
            if not take.any():
                break
            vals = np.where(kn[:, None], out[indices], 0.0)
            sums = np.stack([np.bincount(src, weights=vals[:, ch], minlength=G) for ch in range(C)], axis=1)
            out[take] = sums[take] / n_known[take, None]
            done = done | take
            stage[take] = i
    rest = ~done
    if rest.any():
        if positions is not None:
            from scipy.spatial import cKDTree

            pos = np.asarray(positions, dtype=np.float64)
            _, j = cKDTree(pos[done]).query(pos[rest])
            out[rest] = out[done][j]
        else:
            out[rest] = out[done].mean(axis=0)
        stage[rest] = len(passes)
    return out, stage


def one_ring_fill_reference(
    colours: np.ndarray,
    known: np.ndarray,
    indptr: np.ndarray,
    indices: np.ndarray,
    *,
    thresholds: Sequence[float] = THRESHOLDS,
    positions: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`one_ring_fill` as plain loops over vertices (the readable reference)."""
    out, done = _check(colours, known, indptr)
    G = out.shape[0]
    stage = np.where(done, -1, 127).astype(np.int8)
    if not done.any():
        return out, stage
    passes = [float(t) for t in thresholds] + [0.0]
    for i, tau in enumerate(passes):
        changed = True
        while changed:
            changed = False
            new = {}
            for g in range(G):
                if done[g]:
                    continue
                ring = [int(n) for n in indices[indptr[g] : indptr[g + 1]]]
                coloured = [n for n in ring if done[n]]
                if coloured and len(coloured) / len(ring) >= tau - 1e-12:
                    new[g] = np.mean([out[n] for n in coloured], axis=0)
            for g, c in new.items():  # simultaneous update: this round sees only last round's colours
                out[g] = c
                done[g] = True
                stage[g] = i
                changed = True
    for g in range(G):
        if not done[g]:
            stage[g] = len(passes)
    rest = np.flatnonzero(stage == len(passes))
    if len(rest):
        have = np.flatnonzero(done)
        for g in rest:
            if positions is not None:
                d = np.linalg.norm(np.asarray(positions)[have] - np.asarray(positions)[g], axis=1)
                out[g] = out[have[np.argmin(d)]]
            else:
                out[g] = out[have].mean(axis=0)
    return out, stage


def fill_gutter(texture: np.ndarray, covered: np.ndarray) -> np.ndarray:
    """Give every texel outside the charts the colour of the nearest covered texel.

    Parameters
    ----------
    texture : (H, W, C) texture; covered : (H, W) bool, texels inside some chart triangle.
    """
    tex = np.array(texture)
    cov = np.asarray(covered, dtype=bool)
    if cov.shape != tex.shape[:2]:
        raise InputError(f"covered {cov.shape} does not match the texture {tex.shape}", field="covered")
    if not cov.any() or cov.all():
        return tex
    _, (iy, ix) = ndimage.distance_transform_edt(~cov, return_indices=True)
    return tex[iy, ix]


def inpaint_texels(texture: np.ndarray, holes: np.ndarray, radius: float = 3.0) -> np.ndarray:
    """Inpaint ``holes (H, W) bool`` of a float [0, 1] ``texture (H, W, 3)`` (OpenCV, Telea's method)."""
    tex = np.asarray(texture)
    mask = np.asarray(holes, dtype=np.uint8)
    if mask.shape != tex.shape[:2]:
        raise InputError(f"holes {mask.shape} does not match the texture {tex.shape}", field="holes")
    if not mask.any():
        return np.array(tex, dtype=np.float64)
    u8 = np.clip(np.rint(tex * 255.0), 0, 255).astype(np.uint8)
    out = cv2.inpaint(u8, mask, float(radius), cv2.INPAINT_TELEA)
    res = np.array(tex, dtype=np.float64)
    res[mask > 0] = out[mask > 0].astype(np.float64) / 255.0
    return res
