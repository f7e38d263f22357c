"""Per-vertex CIELab model colours from the blended texture, for the tracker's colour likelihoods.

The tracker's colour and CIEDE2000 likelihoods (pipeline/observe/likelihood.py, ``Scene(colours=...)``)
render the proxy with per-vertex colours, interpolated over each triangle (Gouraud). The colours that
best reproduce the texture under that interpolation are its L2 projection onto the piecewise-linear
functions of the mesh: with ``A (K, V)`` the barycentric weights of every chart texel,
``c = argmin ||A c - t||^2``, i.e. ``(A^T A + lambda I) c = A^T t`` (a tiny ridge keeps vertices of
texel-less slivers defined) and the result is clipped to the texture's range (the projection
rings slightly at sharp edges). ``method="sample"`` instead samples the texture bilinearly at every
vertex's UV (sharper, noisier). Colours are fitted in CIELab, the space the likelihoods compare in.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from scipy import sparse
from scipy.sparse.linalg import splu

from pipeline.core.errors import InputError
from pipeline.observe.colour import rgb_to_lab
from pipeline.texture.blend import AtlasRaster, rasterise_atlas

__all__ = ["model_colours_lab", "texture_vertex_colours"]


def _sample(texture: np.ndarray, uvs: np.ndarray) -> np.ndarray:
    from pipeline.texture.binding import sample_bilinear

    h, w = texture.shape[:2]
    x = np.asarray(uvs)[:, 0] * w - 0.5
    y = (1.0 - np.asarray(uvs)[:, 1]) * h - 0.5
    return sample_bilinear(texture.astype(np.float32), x, y).astype(np.float64)


def texture_vertex_colours(
    texture: np.ndarray,
    uvs: np.ndarray,
    faces: np.ndarray,
    *,
    method: str = "fit",
    atlas: AtlasRaster | None = None,
    ridge: float = 1e-6,
) -> np.ndarray:
    """Per-vertex values of a texture (any channels) for Gouraud rendering (module docstring).

    Parameters
    ----------
    texture : (H, W, C) float texture (the atlas; v up = image top).
    uvs : (V, 2) atlas coordinates; faces : (F, 3).
    method : ``"fit"`` (L2 projection over the chart texels) or ``"sample"`` (bilinear at the UVs).
    atlas : the rasterised atlas (made here when ``None``; must match the texture's size).
    ridge : Tikhonov weight of the fit, relative to the mean diagonal of ``A^T A``.

    Returns
    -------
    (V, C) float64.
    """
    tex = np.asarray(texture, dtype=np.float64)
    if tex.ndim != 3:
        raise InputError(f"expected (H, W, C), got {tex.shape}", field="texture")
    uv = np.asarray(uvs, dtype=np.float64)
    if method == "sample":
        return _sample(tex, uv)
    if method != "fit":
        raise InputError(f"method must be 'fit' or 'sample', not {method!r}", field="method")
    h, w = tex.shape[:2]
    atlas = atlas or rasterise_atlas(uv, faces, (w, h))
    if atlas.face.shape != (h, w):
        raise InputError(f"the atlas is {atlas.size}, the texture {w}x{h}", field="atlas")
    f = np.asarray(faces, dtype=np.int64)
    ty, tx = np.nonzero(atlas.covered)
    corners = f[atlas.face[ty, tx]]  # (K, 3)
    K, V = len(ty), len(uv)
    rows = np.repeat(np.arange(K), 3)
    A = sparse.csr_matrix((atlas.bary[ty, tx].ravel(), (rows, corners.ravel())), shape=(K, V))
    AtA = (A.T @ A).tocsc()
    diag = AtA.diagonal()
    lam = ridge * max(float(diag[diag > 0].mean()) if (diag > 0).any() else 1.0, 1e-12)
    sampled = _sample(tex, uv)  # the ridge pulls texel-less vertices towards their sampled value
    rhs = A.T @ tex[ty, tx] + lam * sampled
    lhs = AtA + lam * sparse.identity(V, format="csc")
    solve = splu(lhs).solve
    rhs = np.asarray(rhs, dtype=np.float64).reshape(V, -1)
    out = np.stack([solve(rhs[:, c]) for c in range(rhs.shape[1])], axis=1)
    # the projection rings a little at sharp edges: keep it within the texture's own range
    flat = tex[ty, tx]
    return np.clip(out, flat.min(axis=0), flat.max(axis=0))


def model_colours_lab(
    subject: str | os.PathLike, *, method: str = "fit", texture: str | os.PathLike | None = None
) -> np.ndarray:
    """CIELab colours ``(Vp, 3)`` of the tracking proxy's vertices from ``SUBJECT/texture.png``.

    The vertex order is that of ``load_body(SUBJECT).mesh`` (the proxy), so the result is what
    ``Tracker(..., model_colours=...)`` / ``Scene(colours=...)`` take.

    Parameters
    ----------
    subject : the SUBJECT folder (with ``proxy.npz`` and ``texture.png``).
    method : ``"fit"`` or ``"sample"`` (:func:`texture_vertex_colours`).
    texture : another texture file of the same atlas.
    """
    from pipeline.body.proxy import load_proxy
    from pipeline.texture.session import load_texture

    proxy = load_proxy(subject)
    tex = load_texture(texture if texture is not None else Path(subject))
    if (tex.shape[1], tex.shape[0]) != tuple(proxy.atlas_size):
        raise InputError(
            f"texture is {tex.shape[1]}x{tex.shape[0]}, the proxy's atlas {proxy.atlas_size[0]}x"
            f"{proxy.atlas_size[1]}; re-run `mocap texture`",
            path=Path(texture) if texture is not None else Path(subject) / "texture.png",
        )
    lab = rgb_to_lab(np.clip(tex, 0.0, 1.0), np.float64)
    return texture_vertex_colours(lab, proxy.uvs, proxy.triangles, method=method)
