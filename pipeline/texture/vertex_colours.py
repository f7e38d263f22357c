"""Per-vertex colours of the body blended from the registered camera views (thesis 6.2, case 2).

A vertex is *bound* to a view by :func:`pipeline.texture.binding.bind_vertices`: it projects inside
the image, faces the camera (``<N, V> > 0.05``), is not hidden by another part of the mesh (z-buffer
test), is not a silhouette vertex and, when silhouettes are given, lands on the observed silhouette.
Its colour is the ``<N, V>``-weighted mean of the views it is bound to; vertices no view sees are
coloured by the iterative one-ring filling of 6.2 (:func:`pipeline.texture.fill.one_ring_fill`: 80 %,
60 %, 40 %, 20 % of coloured neighbours, then any, then the nearest coloured vertex). This is what the
colour likelihoods use when the subject has no blended texture (``mocap texture``; see
:func:`pipeline.texture.model_colours.model_colours_lab`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pipeline.texture.binding import BindingConfig, bind_vertices, weld_vertices
from pipeline.texture.blend import fill_welded, vertex_blend
from pipeline.texture.fill import one_ring_adjacency, one_ring_fill


def vertex_colours(
    vertices: np.ndarray,
    faces: np.ndarray,
    cameras: Sequence,
    images: np.ndarray,
    masks: np.ndarray | None = None,
    *,
    depth_tolerance: float = 0.02,
) -> tuple[np.ndarray, np.ndarray]:
    """Blend per-vertex colours from the views.

    Parameters
    ----------
    vertices : (V, 3) posed vertices (the registered pose), metres.
    faces : (F, 3) triangles.
    cameras : Vw cameras of the images' size.
    images : (Vw, H, W, C) float images (e.g. CIELab), sampled bilinearly.
    masks : optional (Vw, H, W) bool observed silhouettes.
    depth_tolerance : how far behind the z-buffer a vertex may lie and still count as visible, metres.

    Returns
    -------
    colours : (V, C) float64.
    seen : (V,) bool, True where at least one view was bound.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    weld = weld_vertices(v, f)
    config = BindingConfig(min_cos=0.05, depth_tolerance=depth_tolerance, background_threshold=0.0)
    binding = bind_vertices(v, f, cameras, masks=masks, weld=weld, config=config)
    imgs = [np.asarray(im, dtype=np.float32) for im in images]
    colours, seen = vertex_blend(binding, imgs)
    filled, _ = fill_welded(weld, colours, seen, v)
    return filled[weld.group], seen


def fill_unseen(colours: np.ndarray, seen: np.ndarray, faces: np.ndarray, max_rounds: int = 50) -> np.ndarray:
    """Colour unseen vertices by the one-ring filling of 6.2 (``max_rounds`` is kept for compatibility:
    the filling runs until every vertex connected to a coloured one is coloured; the rest take the mean)."""
    c = np.asarray(colours, dtype=np.float64)
    indptr, indices = one_ring_adjacency(faces, len(c))
    return one_ring_fill(c, seen, indptr, indices)[0]
