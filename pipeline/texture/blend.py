"""Texture blending from the camera images onto the subject's UV atlas (thesis 6.2).

The atlas is rasterised once with the project's own renderer (pipeline/render/raster.py): the UV
triangles are fed to it as screen triangles (``x = u W - 0.5``, ``y = (1 - v) H - 0.5``, so texel
``(i, j)`` has its centre at ``((i + 0.5) / W, 1 - (j + 0.5) / H)``, the convention of
:func:`pipeline.render.raster.bilinear`) at a constant depth, which gives every texel its triangle and,
through the per-corner attributes ``(1, 0, 0), (0, 1, 0), (0, 0, 1)``, its barycentric coordinates.

Every triangle then falls into one of the three cases of 6.2:

1. its three vertices share at least one valid image (:mod:`pipeline.texture.binding`): every texel
   is the blend of the pixels of all common images, weighted by ``<N, V_i>`` with the normal
   interpolated per texel and ``V_i`` the unit vector from the texel's surface point to camera ``i``;
2. all three vertices are bound, but to no common image: every vertex takes its own weighted blend
   (the pixels at its projection in its valid images) and the texels interpolate the three colours
   barycentrically;
3. some vertex is unbound: unbound vertices are coloured by the iterative one-ring filling
   (:func:`pipeline.texture.fill.one_ring_fill`) and the texels interpolate as in case 2.

Several frames blend together by treating every (frame, camera) pair as one image with its own pose.
Colours are blended as sRGB values in [0, 1]; the texture is sRGB.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.core.errors import InputError
from pipeline.render.raster import render_colour, render_visibility
from pipeline.render.scene import project_vertices
from pipeline.texture.binding import Binding, Weld, sample_bilinear, weld_vertices
from pipeline.texture.fill import THRESHOLDS, fill_gutter, inpaint_texels, one_ring_fill

log = logging.getLogger(__name__)

__all__ = [
    "AtlasRaster",
    "TextureResult",
    "blend_texels_reference",
    "blend_texture",
    "rasterise_atlas",
    "uv_to_screen",
    "vertex_blend",
]

CASE_NONE, CASE_COMMON, CASE_BOUND, CASE_FILLED = 0, 1, 2, 3


def uv_to_screen(uvs: np.ndarray, size: tuple[int, int], depth: float = 1.0) -> np.ndarray:
    """Atlas UVs ``(V, 2)`` (u right, v up, [0, 1]) -> the rasteriser's screen coordinates ``(V, 3)``."""
    w, h = size
    uv = np.asarray(uvs, dtype=np.float64)
    return np.stack([uv[:, 0] * w - 0.5, (1.0 - uv[:, 1]) * h - 0.5, np.full(len(uv), depth)], axis=1)


@dataclass(frozen=True, eq=False)
class AtlasRaster:
    """Which triangle covers each texel of the atlas, and where in it.

    Attributes
    ----------
    face : (H, W) int32 triangle index, -1 outside every chart.
    bary : (H, W, 3) float64 barycentric coordinates of the texel centre (0 outside).
    size : (W, H) in texels.
    """

    face: np.ndarray
    bary: np.ndarray
    size: tuple[int, int]

    @property
    def covered(self) -> np.ndarray:
        """(H, W) bool, texels inside some triangle."""
        return self.face >= 0


def rasterise_atlas(uvs: np.ndarray, faces: np.ndarray, size: Sequence[int]) -> AtlasRaster:
    """Rasterise the UV triangles into the atlas (module docstring) with the project's renderer.

    Parameters
    ----------
    uvs : (V, 2) per-vertex atlas coordinates in [0, 1]; faces : (F, 3); size : (W, H) texels.
    """
    w, h = (int(s) for s in size)
    if w < 1 or h < 1:
        raise InputError(f"atlas size must be positive, got {size}", field="atlas_size")
    f = np.asarray(faces)
    screen = uv_to_screen(uvs, (w, h))
    face, _ = render_visibility(screen, f, (w, h), depth=False)
    corner = np.broadcast_to(np.eye(3), (len(f), 3, 3))
    bary = render_colour(screen, f, (w, h), corner, background=0.0).astype(np.float64)
    bary /= np.maximum(bary.sum(axis=2, keepdims=True), 1e-12)
    bary[face < 0] = 0.0
    return AtlasRaster(face, bary, (w, h))


def _to_float(image: np.ndarray) -> np.ndarray:
    a = np.asarray(image)
    if a.dtype == np.uint8:
        return a.astype(np.float32) / 255.0
    return np.asarray(a, dtype=np.float32)


def vertex_blend(
    binding: Binding, images: Sequence[np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """Every bound vertex's own ``<N, V_i>``-weighted blend of the pixels at its projections (case 2).

    Parameters
    ----------
    binding : from :func:`pipeline.texture.binding.bind_vertices` over the M images.
    images : the M images (uint8 RGB, or float: sampled as they are, e.g. CIELab).

    Returns
    -------
    colours : (V, 3) float64 (0 where unbound); bound : (V,) bool.
    """
    M, V = binding.valid.shape
    acc = np.zeros((V, 3))
    wsum = np.zeros(V)
    for m in range(M):
        idx = np.flatnonzero(binding.valid[m])
        if not len(idx):
            continue
        s = binding.screen[m, idx]
        w = binding.weight[m, idx]
        acc[idx] += w[:, None] * sample_bilinear(_to_float(images[m]), s[:, 0], s[:, 1])
        wsum[idx] += w
    bound = wsum > 0
    out = np.zeros((V, 3))
    out[bound] = acc[bound] / wsum[bound, None]
    return out, bound


def fill_welded(
    weld: Weld,
    colours: np.ndarray,
    bound: np.ndarray,
    rest: np.ndarray,
    *,
    thresholds: Sequence[float] = THRESHOLDS,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-vertex colours averaged over each welded vertex, the unbound ones filled (6.2 case 3).

    Parameters
    ----------
    weld : the welded mesh (:func:`pipeline.texture.binding.weld_vertices`).
    colours : (V, C) per-vertex colours (case 2); rows where ``bound`` is False are ignored.
    bound : (V,) bool, vertices with colours of their own.
    rest : (V, 3) vertex positions, metres (the nearest coloured one fills what the rings do not reach).
    thresholds : the one-ring filling's passes (:func:`pipeline.texture.fill.one_ring_fill`).

    Returns
    -------
    colours : (G, C) float64 per welded vertex; stage : (G,) int, the filling pass that coloured it.
    """
    G = weld.n_groups
    acc = np.zeros((G, colours.shape[1]))
    cnt = np.zeros(G)
    np.add.at(acc, weld.group[bound], colours[bound])
    np.add.at(cnt, weld.group[bound], 1.0)
    known = cnt > 0
    acc[known] /= cnt[known, None]
    pos = np.zeros((G, 3))
    pos[weld.group] = rest
    return one_ring_fill(acc, known, weld.indptr, weld.indices, thresholds=thresholds, positions=pos)


@dataclass(frozen=True, eq=False)
class TextureResult:
    """A blended texture and how it came about.

    Attributes
    ----------
    texture : (H, W, 3) float64 sRGB in [0, 1], gutters filled.
    case : (H, W) int8 per texel: 0 outside the charts, 1 blended from common images, 2 interpolated
        from bound vertices, 3 from filled vertices (6.2 cases).
    vertex_colours : (V, 3) float64 sRGB per vertex after the one-ring filling.
    vertex_bound : (V,) bool, bound to some image.
    fill_stage : (V,) int8 the filling pass of each vertex (-1 bound; see :func:`one_ring_fill`).
    stats : coverage figures (shares of chart texels per case, of vertices bound, images used).
    """

    texture: np.ndarray
    case: np.ndarray
    vertex_colours: np.ndarray
    vertex_bound: np.ndarray
    fill_stage: np.ndarray
    stats: dict


def blend_texture(
    posed: np.ndarray,
    faces: np.ndarray,
    uvs: np.ndarray,
    cameras: Sequence,
    images: Sequence[np.ndarray],
    binding: Binding,
    atlas: AtlasRaster,
    *,
    weld: Weld | None = None,
    thresholds: Sequence[float] = THRESHOLDS,
    inpaint: bool = False,
    inpaint_radius: float = 3.0,
) -> TextureResult:
    """Blend the images onto the atlas (module docstring: the three cases of 6.2).

    Parameters
    ----------
    posed : (M, V, 3) posed vertices per image (metres).
    faces : (F, 3) triangles; uvs : (V, 2) atlas coordinates (u right, v up).
    cameras : M cameras; images : M RGB images (uint8 or float [0, 1]) of the cameras' sizes.
    binding : :func:`pipeline.texture.binding.bind_vertices` of the same images.
    atlas : :func:`rasterise_atlas` of ``uvs``.
    weld : welded topology (default from ``posed[0]``).
    thresholds : one-ring filling shares (6.2: 80 %, 60 %, 40 %, 20 %).
    inpaint : replace the texels of case 3 (no camera saw them) by OpenCV inpainting from the seen ones
        instead of the barycentric interpolation of filled vertex colours.
    inpaint_radius : inpainting neighbourhood, texels.

    Returns
    -------
    :class:`TextureResult`.
    """
    cameras = list(cameras)
    M = len(cameras)
    p = np.asarray(posed, dtype=np.float64)
    if p.ndim != 3 or p.shape[0] != M:
        raise InputError(f"expected ({M}, V, 3) posed vertices, got {p.shape}", field="posed")
    if binding.valid.shape != p.shape[:2]:
        raise InputError("the binding was made for other images or another mesh", field="binding")
    f = np.asarray(faces, dtype=np.int64)
    weld = weld or weld_vertices(p[0], f)
    imgs = list(images)  # converted one at a time below: M full-size float copies would not fit
    if len(imgs) != M:
        raise InputError(f"expected {M} images, got {len(imgs)}", field="images")
    V = p.shape[1]

    # per-vertex colours: case 2 (own blend), case 3 (one-ring filling on the welded mesh)
    vcol, vbound = vertex_blend(binding, imgs)
    gcol, gstage = fill_welded(weld, vcol, vbound, p[0], thresholds=thresholds)
    vertex_colours = gcol[weld.group]
    fill_stage = gstage[weld.group]

    # texels
    H, W = atlas.face.shape
    ty, tx = np.nonzero(atlas.covered)
    tface = atlas.face[ty, tx].astype(np.int64)
    tbary = atlas.bary[ty, tx]
    K = len(tface)
    corners = f[tface]  # (K, 3)
    tex_vals = np.einsum("kj,kjc->kc", tbary, vertex_colours[corners])  # cases 2/3: barycentric
    tri_bound = vbound[f].all(axis=1)
    case_t = np.where(tri_bound[tface], CASE_BOUND, CASE_FILLED).astype(np.int8)

    acc = np.zeros((K, 3))
    wsum = np.zeros(K)
    for m, cam in enumerate(cameras):
        common = binding.valid[m][f].all(axis=1)  # (F,) triangle's three vertices bound to image m
        sel = np.flatnonzero(common[tface])
        if not len(sel):
            continue
        cb = tbary[sel]
        cc = corners[sel]
        pts = np.einsum("kj,kjc->kc", cb, p[m][cc])
        nrm = np.einsum("kj,kjc->kc", cb, binding.normals[m][cc])
        nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
        view = cam.center[None] - pts
        view /= np.maximum(np.linalg.norm(view, axis=1, keepdims=True), 1e-12)
        w = np.maximum(np.einsum("kc,kc->k", nrm, view), 1e-3)  # <N, V_i>, interpolated normal
        sv = project_vertices(pts, [cam])[0]
        acc[sel] += w[:, None] * sample_bilinear(_to_float(imgs[m]), sv[:, 0], sv[:, 1])
        wsum[sel] += w
    seen = wsum > 0
    tex_vals[seen] = acc[seen] / wsum[seen, None]
    case_t[seen] = CASE_COMMON

    texture = np.zeros((H, W, 3))
    texture[ty, tx] = tex_vals
    case = np.zeros((H, W), np.int8)
    case[ty, tx] = case_t
    if inpaint and (case == CASE_FILLED).any() and seen.any():
        texture = inpaint_texels(texture, case == CASE_FILLED, inpaint_radius)
    texture = fill_gutter(np.clip(texture, 0.0, 1.0), atlas.covered)
    n = max(K, 1)
    stats = {
        "images": M,
        "chart_texels": int(K),
        "texels_common_image": float((case_t == CASE_COMMON).sum() / n),
        "texels_bound_vertices": float((case_t == CASE_BOUND).sum() / n),
        "texels_filled": float((case_t == CASE_FILLED).sum() / n),
        "vertices_bound": float(vbound.mean()) if V else 0.0,
        "welded_vertices_filled": {
            **{f"{int(100 * t)}%": int((gstage == i).sum()) for i, t in enumerate(thresholds)},
            "any": int((gstage == len(thresholds)).sum()),
            "rest": int((gstage == len(thresholds) + 1).sum()),
        },
        "binding": dict(binding.counts),
        "inpainted": bool(inpaint),
    }
    log.info(
        "texture: %.1f %% of chart texels from common images, %.1f %% from bound vertices, %.1f %% filled",
        100 * stats["texels_common_image"],
        100 * stats["texels_bound_vertices"],
        100 * stats["texels_filled"],
    )
    return TextureResult(texture, case, vertex_colours, vbound, fill_stage, stats)


def blend_texels_reference(
    texels: np.ndarray,
    posed: np.ndarray,
    faces: np.ndarray,
    cameras: Sequence,
    images: Sequence[np.ndarray],
    binding: Binding,
    atlas: AtlasRaster,
    vertex_colours: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`blend_texture`'s texel colours written texel by texel (the readable reference, slow).

    Parameters
    ----------
    texels : (K, 2) int (row, column) atlas texels inside the charts.
    vertex_colours : (V, 3) the per-vertex colours after the filling (``TextureResult.vertex_colours``).

    Returns
    -------
    colours : (K, 3) float64; case : (K,) int8 (1, 2 or 3).
    """
    f = np.asarray(faces, dtype=np.int64)
    bound = binding.valid.any(axis=0)
    out = np.zeros((len(texels), 3))
    case = np.zeros(len(texels), np.int8)
    for k, (row, col) in enumerate(np.asarray(texels)):
        t = int(atlas.face[row, col])
        b = atlas.bary[row, col]
        tri = f[t]
        acc, wsum = np.zeros(3), 0.0
        for m, cam in enumerate(cameras):
            if not all(binding.valid[m, i] for i in tri):
                continue  # case 1 needs an image common to the triangle's three vertices
            point = sum(b[j] * posed[m][tri[j]] for j in range(3))
            normal = sum(b[j] * binding.normals[m][tri[j]] for j in range(3))
            normal = normal / np.linalg.norm(normal)
            view = cam.center - point
            w = max(float(normal @ view) / float(np.linalg.norm(view)), 1e-3)  # <N, V_i>
            px = project_vertices(point[None], [cam])[0, 0]
            acc += w * sample_bilinear(_to_float(images[m]), px[:1], px[1:2])[0]
            wsum += w
        if wsum > 0:
            out[k], case[k] = acc / wsum, CASE_COMMON
        else:
            out[k] = sum(b[j] * vertex_colours[tri[j]] for j in range(3))
            case[k] = CASE_BOUND if all(bound[i] for i in tri) else CASE_FILLED
    return out, case
