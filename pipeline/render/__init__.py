"""Batched rasteriser: silhouettes, depth, colour, texture and part-label images of many poses at once,
and fused render-and-score kernels for the likelihoods (thesis chapters 6-7, DESIGN.md section 10).

- :mod:`~pipeline.render.scene`: world meshes -> screen vertices for every view (``project_vertices``,
  ``Projector``; the projection itself is :func:`pipeline.camera.model.project_points`) and
  ``Scene``, the likelihoods' renderer: poses -> screen vertices, silhouettes, colour images,
  colours at chosen pixels.
- :mod:`~pipeline.render.raster`: the z-buffer rasteriser (conventions: pixel centres, fill rule,
  culling, winding).
- :mod:`~pipeline.render.fused`: render-and-score kernels (XOR, distance-map sums, Lab L2).
- :mod:`~pipeline.render.reference`: the slow, readable rasteriser the fast one is tested against.

Typical use in a likelihood::

    screen = project_vertices(posed_vertices, cameras)          # (N, Vw, V, 3)
    target = silhouette_target(obs_masks, dist_maps)            # once per frame / layer
    s = fused_silhouette_scores(screen, faces, target=target)   # dict of (N, Vw) arrays
"""

from pipeline.render.fused import (
    ColourTarget,
    SilhouetteTarget,
    colour_target,
    fused_colour_scores,
    fused_silhouette_scores,
    silhouette_target,
)
from pipeline.render.raster import (
    DEFAULT_NEAR,
    MODES,
    render,
    render_colour,
    render_depth,
    render_labels,
    render_silhouette,
    render_textured,
    render_visibility,
)
from pipeline.render.scene import (
    Projector,
    Scene,
    face_labels_from_vertex_labels,
    flatten_views,
    project_vertices,
)

__all__ = [
    "DEFAULT_NEAR",
    "MODES",
    "ColourTarget",
    "Projector",
    "Scene",
    "SilhouetteTarget",
    "colour_target",
    "face_labels_from_vertex_labels",
    "flatten_views",
    "fused_colour_scores",
    "fused_silhouette_scores",
    "project_vertices",
    "render",
    "render_colour",
    "render_depth",
    "render_labels",
    "render_silhouette",
    "render_textured",
    "render_visibility",
    "silhouette_target",
]
