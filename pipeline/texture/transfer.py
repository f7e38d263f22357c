"""Carry the proxy's blended texture over to the full MakeHuman mesh's own UV layout.

``mocap texture`` blends onto the tracking proxy's xatlas atlas; Blender shows the full mesh, whose
UVs are MakeHuman's. Every texel of the full mesh's atlas is a point on the full surface (rest pose);
its closest point on the proxy surface (:func:`pipeline.body.proxy.bind_to_surface`) has proxy-atlas
coordinates, where the proxy texture is sampled bilinearly. Texels outside the MakeHuman charts take
the nearest chart texel (:func:`pipeline.texture.fill.fill_gutter`).
"""

from __future__ import annotations

import numpy as np

from pipeline.body.proxy import bind_to_surface, interpolate
from pipeline.core.errors import InputError
from pipeline.texture.binding import sample_bilinear
from pipeline.texture.blend import rasterise_atlas
from pipeline.texture.fill import fill_gutter

__all__ = ["transfer_texture"]


def transfer_texture(
    texture: np.ndarray,
    source_vertices: np.ndarray,
    source_faces: np.ndarray,
    source_uvs: np.ndarray,
    target_vertices: np.ndarray,
    target_faces: np.ndarray,
    target_uvs: np.ndarray,
    size: tuple[int, int] = (1024, 1024),
    *,
    chunk: int = 40000,
) -> np.ndarray:
    """Resample ``texture`` from a source mesh's atlas onto a target mesh's atlas (rest poses, same body).

    Parameters
    ----------
    texture : (Hs, Ws, C) float texture on the source atlas (v up = image top).
    source_vertices, source_faces, source_uvs : the proxy (V, 3), (F, 3), (V, 2).
    target_vertices, target_faces, target_uvs : the full mesh, split along its UV seams.
    size : (W, H) of the target atlas in texels.
    chunk : texels bound to the source surface at a time (memory).

    Returns
    -------
    (H, W, C) float64 texture on the target atlas.
    """
    tex = np.asarray(texture, dtype=np.float64)
    if tex.ndim != 3:
        raise InputError(f"expected (H, W, C), got {tex.shape}", field="texture")
    atlas = rasterise_atlas(target_uvs, target_faces, size)
    ty, tx = np.nonzero(atlas.covered)
    tf = np.asarray(target_faces, dtype=np.int64)[atlas.face[ty, tx]]
    pts = np.einsum("kj,kjc->kc", atlas.bary[ty, tx], np.asarray(target_vertices, dtype=np.float64)[tf])
    hs, ws = tex.shape[:2]
    values = np.empty((len(pts), tex.shape[2]))
    src_faces = np.asarray(source_faces, dtype=np.int64)
    for s in range(0, len(pts), chunk):
        tri, bary, _ = bind_to_surface(pts[s : s + chunk], source_vertices, src_faces)
        uv = interpolate(np.asarray(source_uvs, dtype=np.float64), src_faces, tri, bary)
        values[s : s + chunk] = sample_bilinear(tex.astype(np.float32), uv[:, 0] * ws - 0.5,
                                                (1.0 - uv[:, 1]) * hs - 0.5)  # fmt: skip
    out = np.zeros((atlas.face.shape[0], atlas.face.shape[1], tex.shape[2]))
    out[ty, tx] = values
    return fill_gutter(out, atlas.covered)
