"""Render-and-score kernels: each render is rasterised and scored in one pass, no image is written.

The likelihoods of thesis chapter 6 compare a synthetic image of the body with the observation of
the same view. For the tracker's 200 particles x 10 layers x 4 views per frame that comparison is
the inner loop, so here it is fused with the rasteriser (DESIGN.md section 10). The rasterisation
rules (fill rule, snapping, culling, perspective-correct interpolation) are those of
:mod:`pipeline.render.raster`; only covered pixels are touched:

- silhouette XOR (6.1): ``xor = |obs| - |model & obs| + |model & ~obs|``, with ``|obs|`` counted
  once per view, so a render costs only its own pixels;
- distance-map (chamfer) sums (6.1, eq. 6.1.1): ``sum_{p in model} D_k(p)`` for any number K of
  per-view float maps the caller supplies (distance to the observed silhouette, its relaxation ...);
- colour difference (6.2.1, the L2-in-Lab baseline): ``sum_p ||I_model(p) - I_obs(p)||^2`` over all
  pixels, the model drawn over a background image, computed as
  ``sum_all ||bg - obs||^2 - sum_{p in model} ||bg - obs||^2 + sum_{p in model} ||c(p) - obs||^2``;
- all restricted to a pixel sample set per view (gradual sampling, 6.4 / Alg. 12).

Results are sums and pixel counts; the caller normalises. Scores are per render, in the order of
the rows of ``screen`` (or ``(N, Vw)`` when ``screen`` is ``(N, Vw, V, 3)``).

Maintenance note: numba's on-disk cache of these kernels is keyed on *this* file only; the raster
helpers they inline live in ``raster.py``. After editing those helpers, delete
``pipeline/render/__pycache__/*.nbi`` and ``*.nbc`` (a fresh checkout has no cache).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from pipeline.core.errors import InputError
from pipeline.core.validate import as_array
from pipeline.render.raster import (
    DEFAULT_NEAR,
    SampleRows,
    _check_near,
    corner_values,
    corner_weights,
    depth_setup,
    edge_setup,
    n_chunks,
    nearest_at_samples,
    prepare_faces,
    prepare_screen,
    row_span,
    snap_vertices,
    zbuffer_pass,
)

__all__ = [
    "ColourTarget",
    "SilhouetteTarget",
    "colour_target",
    "fused_colour_scores",
    "fused_silhouette_scores",
    "silhouette_target",
]

# Pixel codes of a target view: 0 = not sampled, 1 = sampled background, 2 = sampled observed.
_SKIP, _BG, _FG = 0, 1, 2


@dataclass(frozen=True)
class SilhouetteTarget:
    """Kernel-ready observation of ``Vw`` views for :func:`fused_silhouette_scores`.

    Build it once per frame (or per annealing layer) with :func:`silhouette_target`.

    Attributes
    ----------
    code : (Vw, H*W) uint8, 0 = pixel not in the sample set, 1 = sampled, not observed, 2 = sampled
        and inside the observed silhouette.
    maps : (Vw, K2, H*W) float32 distance maps summed over model pixels, zero-padded to an even
        K2 >= 2 planes (the kernel reads them two at a time).
    n_maps : the number K of real maps (0 allowed).
    squeeze : the maps were given as one (Vw, H, W) map: scores return ``dist_sum`` as (B,).
    obs_area : (Vw,) int64 sampled observed pixels per view.
    n_pixels : (Vw,) int64 sampled pixels per view.
    size : (width, height).
    """

    code: np.ndarray
    maps: np.ndarray
    obs_area: np.ndarray
    n_pixels: np.ndarray
    size: tuple[int, int]
    n_maps: int = 0
    squeeze: bool = False

    def __post_init__(self) -> None:
        w, h = self.size
        n = self.code.shape[0]
        if self.code.shape != (n, w * h) or self.code.dtype != np.uint8:
            raise InputError(f"expected ({n}, {w * h}) uint8, got {self.code.shape}", field="code")
        if (self.maps.ndim != 3 or self.maps.shape[0] != n or self.maps.shape[2] != w * h
                or self.maps.shape[1] < max(2, self.n_maps) or self.maps.shape[1] % 2
                or self.maps.dtype != np.float32):
            raise InputError(f"expected ({n}, K2, {w * h}) float32, K2 even >= 2, got {self.maps.shape}",
                             field="maps")
        for name in ("obs_area", "n_pixels"):
            if getattr(self, name).shape != (n,):
                raise InputError(f"expected ({n},)", field=name)

    @property
    def n_views(self) -> int:
        return int(self.code.shape[0])


@dataclass(frozen=True)
class ColourTarget:
    """Kernel-ready observed images for :func:`fused_colour_scores` (see :func:`colour_target`).

    Attributes
    ----------
    code : (Vw, H*W) uint8, 0 = pixel not sampled, 1 = sampled, 2 = sampled and inside the
        observed silhouette (when observed masks were given).
    image : (Vw, H*W, C) float32 observed image (e.g. CIELab).
    bg_cost : (Vw, H*W) float64 ``||background - image||^2`` per pixel.
    bg_total : (Vw,) float64 sum of ``bg_cost`` over the sampled pixels.
    n_pixels : (Vw,) int64 sampled pixels per view.
    size : (width, height).
    obs_area : (Vw,) int64 sampled observed-silhouette pixels, or None without observed masks.
    """

    code: np.ndarray
    image: np.ndarray
    bg_cost: np.ndarray
    bg_total: np.ndarray
    n_pixels: np.ndarray
    size: tuple[int, int]
    obs_area: np.ndarray | None = None

    def __post_init__(self) -> None:
        w, h = self.size
        n = self.code.shape[0]
        if self.code.shape != (n, w * h):
            raise InputError(f"expected ({n}, {w * h}), got {self.code.shape}", field="code")
        if self.image.ndim != 3 or self.image.shape[:2] != (n, w * h):
            raise InputError(f"expected ({n}, {w * h}, C), got {self.image.shape}", field="image")
        if self.bg_cost.shape != (n, w * h):
            raise InputError(f"expected ({n}, {w * h}), got {self.bg_cost.shape}", field="bg_cost")

    @property
    def n_views(self) -> int:
        return int(self.code.shape[0])


def _sample_mask(sample: object, n_views: int, h: int, w: int) -> np.ndarray:
    """Sample set as a (Vw, H*W) bool mask.

    Accepts ``None`` (every pixel), a (Vw, H, W) mask, or one entry per view: ``None`` (every pixel
    of that view), an (H, W) bool mask, or a 1-D array of flat pixel indices ``y * W + x``.
    """
    if sample is None:
        return np.ones((n_views, h * w), bool)
    if isinstance(sample, np.ndarray) and sample.ndim == 3:
        if sample.shape != (n_views, h, w):
            raise InputError(f"expected ({n_views}, {h}, {w}), got {sample.shape}", field="sample_masks")
        return sample.reshape(n_views, h * w).astype(bool)
    seq = list(sample)  # type: ignore[call-overload]
    if len(seq) != n_views:
        raise InputError(f"expected one entry per view ({n_views}), got {len(seq)}", field="sample_masks")
    out = np.zeros((n_views, h * w), bool)
    for v, entry in enumerate(seq):
        if entry is None:
            out[v] = True
            continue
        idx = np.asarray(entry)
        if idx.dtype == bool and idx.shape == (h, w):
            out[v] = idx.reshape(-1)
            continue
        if idx.dtype.kind not in "iu" or idx.ndim != 1:
            raise InputError(f"expected an ({h}, {w}) bool mask or 1-D integer flat pixel indices "
                             "(y * W + x)", field=f"sample_masks[{v}]")
        if idx.size and (idx.min() < 0 or idx.max() >= h * w):
            raise InputError(f"pixel index out of range [0, {h * w})", field=f"sample_masks[{v}]")
        out[v, idx] = True
    return out


def silhouette_target(
    obs_masks: object, dist_maps: object = None, sample_masks: object = None
) -> SilhouetteTarget:
    """Prepare observed silhouettes (and distance maps, sample sets) for :func:`fused_silhouette_scores`.

    Parameters
    ----------
    obs_masks : (Vw, H, W) bool / uint8, nonzero inside the observed silhouette.
    dist_maps : None, (Vw, H, W) or (Vw, K, H, W) float maps summed over the model's pixels.
    sample_masks : None (every pixel), (Vw, H, W) bool, or a sequence of Vw entries, each None (the
        whole view), an (H, W) bool mask or a 1-D array of flat pixel indices ``y * W + x`` (the
        sample sets of gradual sampling).
    """
    obs = np.asarray(obs_masks)
    if obs.ndim != 3:
        raise InputError(f"expected (Vw, H, W), got {obs.shape}", field="obs_masks")
    n, h, w = obs.shape
    obs = obs.reshape(n, h * w) != 0
    samp = _sample_mask(sample_masks, n, h, w)
    code = np.where(samp, np.where(obs, _FG, _BG), _SKIP).astype(np.uint8)
    squeeze = False
    if dist_maps is None:
        maps = np.zeros((n, 0, h * w), np.float32)
    else:
        maps = as_array(dist_maps, "dist_maps", dtype=np.float32)
        if maps.shape == (n, h, w):
            squeeze = True
            maps = maps[:, None]
        if maps.ndim != 4 or maps.shape[0] != n or maps.shape[2:] != (h, w):
            raise InputError(f"expected ({n}, {h}, {w}) or ({n}, K, {h}, {w}), got {maps.shape}",
                             field="dist_maps")
        maps = maps.reshape(n, maps.shape[1], h * w)
    k = maps.shape[1]
    padded = np.zeros((n, max(2, k + k % 2), h * w), np.float32)
    padded[:, :k] = maps
    return SilhouetteTarget(
        code=np.ascontiguousarray(code), maps=padded, obs_area=(code == _FG).sum(1).astype(np.int64),
        n_pixels=samp.sum(1).astype(np.int64), size=(w, h), n_maps=k, squeeze=squeeze,
    )


def colour_target(
    obs_images: object, background: object, sample_masks: object = None, obs_masks: object = None
) -> ColourTarget:
    """Prepare observed images for :func:`fused_colour_scores`.

    Parameters
    ----------
    obs_images : (Vw, H, W, C) float observed images (CIELab float32 for the Lab L2 baseline).
    background : (Vw, H, W, C) background images the model is drawn over (e.g. the clean plates).
    sample_masks : as in :func:`silhouette_target`.
    obs_masks : optional (Vw, H, W) observed silhouettes: the same pass then also returns the
        silhouette ``overlap`` and ``xor`` (one rasterisation for a colour + silhouette energy).
    """
    img = as_array(obs_images, "obs_images", dtype=np.float32)
    if img.ndim != 4:
        raise InputError(f"expected (Vw, H, W, C), got {img.shape}", field="obs_images")
    n, h, w, c = img.shape
    bg = as_array(background, "background", dtype=np.float32)
    if bg.shape != img.shape:
        raise InputError(f"expected {img.shape} like obs_images, got {bg.shape}", field="background")
    samp = _sample_mask(sample_masks, n, h, w)
    code = samp.astype(np.uint8)
    obs_area = None
    if obs_masks is not None:
        obs = np.asarray(obs_masks)
        if obs.shape != (n, h, w):
            raise InputError(f"expected ({n}, {h}, {w}), got {obs.shape}", field="obs_masks")
        code = np.where(samp, np.where(obs.reshape(n, h * w) != 0, _FG, _BG), _SKIP).astype(np.uint8)
        obs_area = (code == _FG).sum(1).astype(np.int64)
    img = np.ascontiguousarray(img.reshape(n, h * w, c))
    cost = ((bg.reshape(n, h * w, c).astype(np.float64) - img) ** 2).sum(-1)
    return ColourTarget(
        code=np.ascontiguousarray(code), image=img, bg_cost=np.ascontiguousarray(cost),
        bg_total=np.where(samp, cost, 0.0).sum(1), n_pixels=samp.sum(1).astype(np.int64), size=(w, h),
        obs_area=obs_area,
    )


# --------------------------------------------------------------------------------------------------
# Kernels
# --------------------------------------------------------------------------------------------------


@njit(parallel=True, cache=True)
def _silhouette_score_kernel(sv, faces, view, w, h, cull, near, code, maps, nmaps, out_area, out_overlap,
                             out_dist, row_ptr, sample_x, out_face, nc):  # pragma: no cover - compiled
    # ``maps`` is (Vw, 2, H*W) with ``nmaps`` (0, 1, 2) of its planes in use: two scalar accumulators
    # keep the per-pixel work in registers (a general K loop measured 30 % slower).
    # With ``out_face`` (B, S) (length 0: not wanted) the same triangle setup and row spans also keep
    # the z-buffer at the sample pixels of ``row_ptr`` / ``sample_x`` (raster.faces_at_samples).
    B = sv.shape[0]
    V = sv.shape[1]
    F = faces.shape[0]
    vis = out_face.shape[0] > 0
    S = out_face.shape[1]
    for c in prange(nc):
        X = np.empty(V, np.int64)
        Y = np.empty(V, np.int64)
        IZ = np.empty(V, np.float64)
        ok = np.empty(V, np.bool_)
        stamp = np.zeros(h * w, np.int32)  # pixel p is covered by render b iff stamp[p] == b + 1
        zbuf = np.empty(S, np.float64)
        for b in range(c, B, nc):
            cur = np.int32(b + 1)
            v = view[b]
            cv = code[v]
            m0 = maps[v, 0]
            m1 = maps[v, 1]
            if vis:
                fb = out_face[b]
                xs = sample_x[v]
                for k in range(S):
                    fb[k] = -1
            snap_vertices(sv[b], near, X, Y, IZ, ok)
            area = 0
            overlap = 0
            d0 = 0.0
            d1 = 0.0
            for t in range(F):
                i0 = faces[t, 0]
                i1 = faces[t, 1]
                i2 = faces[t, 2]
                if not (ok[i0] and ok[i1] and ok[i2]):
                    continue
                (valid, xmin, xmax, ymin, ymax, a0, b0, c0, k0, a1, b1, c1, k1, a2, b2, c2, k2,
                 tri_area) = edge_setup(X, Y, i0, i1, i2, cull, w, h)
                if not valid:
                    continue
                if vis:
                    iz0, iz1, iz2, ra, s0, s1, s2 = depth_setup(IZ, i0, i1, i2, tri_area, a0, a1, a2)
                for y in range(ymin, ymax + 1):
                    xl, xr, w0, w1, w2 = row_span(y, xmin, xmax, a0, b0, c0, k0, a1, b1, c1, k1,
                                                  a2, b2, c2, k2)
                    row = y * w
                    for p in range(row + xl, row + xr + 1):
                        if stamp[p] != cur:
                            stamp[p] = cur
                            cd = cv[p]
                            if cd != 0:
                                area += 1
                                if cd == 2:
                                    overlap += 1
                                if nmaps > 0:
                                    d0 += m0[p]
                                    if nmaps > 1:
                                        d1 += m1[p]
                    if vis and xl <= xr:
                        lo = row_ptr[v, y]
                        hi = row_ptr[v, y + 1]
                        if lo < hi:
                            nearest_at_samples(xs, lo, hi, xl, xr, w0, w1, w2, s0, s1, s2, iz0, iz1, iz2,
                                               ra, t, fb, zbuf)
            out_area[b] = area
            out_overlap[b] = overlap
            out_dist[b, 0] = d0
            out_dist[b, 1] = d1


@njit(parallel=True, cache=True)
def _colour_score_kernel(sv, faces, view, w, h, cull, near, corner_attr, code, image, bg_cost,
                         out_area, out_overlap, out_fg, out_bgsub, nc):  # pragma: no cover - compiled
    B = sv.shape[0]
    V = sv.shape[1]
    C = corner_attr.shape[2]
    for c in prange(nc):
        X = np.empty(V, np.int64)
        Y = np.empty(V, np.int64)
        IZ = np.empty(V, np.float64)
        ok = np.empty(V, np.bool_)
        stamp = np.zeros(h * w, np.int32)
        zbuf = np.empty(h * w, np.float64)
        fbuf = np.empty(h * w, np.int32)
        plist = np.empty(h * w, np.int32)
        for b in range(c, B, nc):
            cur = np.int32(b + 1)
            v = view[b]
            cv = code[v]
            img = image[v]
            bgc = bg_cost[v]
            n = zbuffer_pass(sv[b], faces, near, cull, w, h, X, Y, IZ, ok, stamp, zbuf, fbuf, plist, cur)
            # Resolve pass over the covered pixels only: perspective-correct colour of the visible face.
            cnt = 0
            overlap = 0
            fg = 0.0
            bgsub = 0.0
            for j in range(n):
                p = plist[j]
                cd = cv[p]
                if cd == 0:
                    continue
                if cd == 2:
                    overlap += 1
                t = fbuf[p]
                i0 = faces[t, 0]
                i1 = faces[t, 1]
                i2 = faces[t, 2]
                y = p // w
                x = p - y * w
                w0, w1, w2, area = corner_weights(X, Y, i0, i1, i2, x, y)
                p0 = float(w0) * IZ[i0]
                p1 = float(w1) * IZ[i1]
                p2 = float(w2) * IZ[i2]
                r = 1.0 / (p0 + p1 + p2)
                d2 = 0.0
                for k in range(C):
                    col = (p0 * corner_attr[t, 0, k] + p1 * corner_attr[t, 1, k]
                           + p2 * corner_attr[t, 2, k]) * r
                    d = col - img[p, k]
                    d2 += d * d
                cnt += 1
                fg += d2
                bgsub += bgc[p]
            out_area[b] = cnt
            out_overlap[b] = overlap
            out_fg[b] = fg
            out_bgsub[b] = bgsub


# --------------------------------------------------------------------------------------------------
# Python API
# --------------------------------------------------------------------------------------------------


def _batch(
    screen: object, view_index: object, n_views: int
) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
    sv, lead = prepare_screen(screen)
    if view_index is None:
        if len(lead) != 2 or lead[1] != n_views:
            raise InputError(
                f"without view_index, screen must be (N, {n_views}, V, 3) (one row per view); "
                f"got leading shape {lead}", field="view_index")
        view = np.tile(np.arange(n_views, dtype=np.int32), lead[0])
    else:
        view = np.asarray(view_index)
        if view.dtype.kind not in "iu" or view.shape != (sv.shape[0],):
            raise InputError(f"expected ({sv.shape[0]},) integer view indices, got {view.shape}",
                             field="view_index")
        if view.size and (view.min() < 0 or view.max() >= n_views):
            raise InputError(f"view index out of range [0, {n_views})", field="view_index")
        view = np.ascontiguousarray(view, dtype=np.int32)
    return sv, view, lead


def fused_silhouette_scores(
    screen: object,
    faces: object,
    view_index: object = None,
    obs_masks: object = None,
    dist_maps: object = None,
    sample_masks: object = None,
    *,
    target: SilhouetteTarget | None = None,
    cull_backfaces: bool = False,
    near: float = DEFAULT_NEAR,
    samples: SampleRows | None = None,
) -> dict[str, np.ndarray]:
    """Silhouette XOR and distance-map sums of many renders, rendered and scored in one pass.

    Parameters
    ----------
    screen : (B, V, 3) screen vertices of B renders (pixel x, y, camera z), or (N, Vw, V, 3).
    faces : (F, 3) int faces.
    view_index : (B,) int view of each render; omit for (N, Vw, V, 3) input.
    obs_masks, dist_maps, sample_masks : per-view observation, see :func:`silhouette_target`;
        or pass a prepared ``target`` instead (cheaper when called many times per frame).
    cull_backfaces : skip back faces (the same silhouette for closed meshes, faster).
    near : triangles with a vertex at ``z <= near`` are culled.
    samples : per-view sample pixels (:func:`pipeline.render.raster.sample_rows`) at which the same
        pass also finds the visible face (the colour measures' z-buffer, one triangle setup for both).

    Returns
    -------
    dict of arrays with the leading shape of the renders (B,) or (N, Vw):

    - ``model_area`` int64: sampled pixels the model covers;
    - ``overlap`` int64: of those, inside the observed silhouette;
    - ``xor`` int64: sampled pixels in exactly one of model and observation;
    - ``obs_area`` int64, ``n_pixels`` int64: sampled observed pixels / sampled pixels of the view;
    - ``dist_sum`` float64, trailing (K,): sum of each distance map over the model's sampled pixels
      (no trailing axis when the maps were given as one (Vw, H, W) map);
    - with ``samples``: ``faces_at`` int32, trailing (S_max,): the visible face at each sorted sample
      of the render's view, -1 on the background (equal to :func:`pipeline.render.raster.faces_at_samples`).
    """
    if target is None:
        if obs_masks is None:
            raise InputError("give obs_masks or a prepared target", field="obs_masks")
        target = silhouette_target(obs_masks, dist_maps, sample_masks)
    sv, view, lead = _batch(screen, view_index, target.n_views)
    f = prepare_faces(faces, sv.shape[1])
    w, h = target.size
    B = sv.shape[0]
    K = target.n_maps
    near = _check_near(near)
    area = np.empty(B, np.int64)
    overlap = np.empty(B, np.int64)
    dist = np.zeros((B, K), np.float64)
    pair = np.empty((B, 2), np.float64)
    if samples is None:
        row_ptr, sample_x = np.zeros((1, 1), np.int64), np.zeros((1, 1), np.int64)
        face_at = np.empty((0, 1), np.int32)
    else:
        if samples.n_views != target.n_views or tuple(samples.size) != (w, h):
            raise InputError(f"samples of {samples.n_views} views at {samples.size}, the target has "
                             f"{target.n_views} at {(w, h)}", field="samples")
        row_ptr, sample_x = samples.row_ptr, samples.sample_x
        face_at = np.empty((B, sample_x.shape[1]), np.int32)
    # Two maps per pass; more than two maps cost one more pass per further pair.
    for k0 in range(0, max(K, 1), 2):
        nk = min(2, K - k0)
        maps = target.maps if target.maps.shape[1] == 2 else np.ascontiguousarray(target.maps[:, k0 : k0 + 2])
        # the sample visibility rides on the first pass only
        out_face = face_at if k0 == 0 else np.empty((0, 1), np.int32)
        _silhouette_score_kernel(sv, f, view, w, h, bool(cull_backfaces), near, target.code, maps, nk,
                                 area, overlap, pair, row_ptr, sample_x, out_face, n_chunks(B))
        dist[:, k0 : k0 + nk] = pair[:, :nk]
    obs_area = target.obs_area[view]
    out = {
        "model_area": area,
        "overlap": overlap,
        "xor": obs_area - 2 * overlap + area,  # |obs| - |m & obs| + |m & ~obs|
        "obs_area": obs_area,
        "n_pixels": target.n_pixels[view],
        "dist_sum": dist[:, 0] if target.squeeze else dist,
    }
    if samples is not None:
        out["faces_at"] = face_at
    return {k: a.reshape(lead + a.shape[1:]) for k, a in out.items()}


def fused_colour_scores(
    screen: object,
    faces: object,
    colours: object,
    view_index: object = None,
    obs_images: object = None,
    background: object = None,
    sample_masks: object = None,
    *,
    target: ColourTarget | None = None,
    cull_backfaces: bool = False,
    near: float = DEFAULT_NEAR,
) -> dict[str, np.ndarray]:
    """Sum of squared colour differences of the model (drawn over the background) and the observation.

    Parameters
    ----------
    screen, faces, view_index : as in :func:`fused_silhouette_scores`.
    colours : (V, C) per-vertex or (F, 3, C) per-corner model colours (store them in CIELab).
    obs_images, background, sample_masks : see :func:`colour_target`; or a prepared ``target``.

    Returns
    -------
    dict of arrays with the leading shape of the renders:

    - ``ssd`` float64: ``sum_p ||I_model(p) - I_obs(p)||^2`` over the sampled pixels, where the
      synthetic image is the z-buffered model over the background image;
    - ``fg_ssd`` float64: the same sum over the model's sampled pixels only;
    - ``model_area`` int64, ``n_pixels`` int64: sampled pixels the model covers / of the view;
    - with a target made with ``obs_masks``: ``overlap``, ``xor`` and ``obs_area`` as in
      :func:`fused_silhouette_scores`, from the same pass.
    """
    if target is None:
        if obs_images is None or background is None:
            raise InputError("give obs_images and background, or a prepared target", field="obs_images")
        target = colour_target(obs_images, background, sample_masks)
    sv, view, lead = _batch(screen, view_index, target.n_views)
    f = prepare_faces(faces, sv.shape[1])
    attr = corner_values(colours, f, sv.shape[1], "colours")
    if attr.shape[2] != target.image.shape[2]:
        raise InputError(f"{attr.shape[2]} colour channels, the observation has {target.image.shape[2]}",
                         field="colours")
    w, h = target.size
    B = sv.shape[0]
    area = np.empty(B, np.int64)
    overlap = np.empty(B, np.int64)
    fg = np.empty(B, np.float64)
    bgsub = np.empty(B, np.float64)
    _colour_score_kernel(sv, f, view, w, h, bool(cull_backfaces), _check_near(near), attr, target.code,
                         target.image, target.bg_cost, area, overlap, fg, bgsub, n_chunks(B))
    out = {
        "ssd": target.bg_total[view] - bgsub + fg,
        "fg_ssd": fg,
        "model_area": area,
        "n_pixels": target.n_pixels[view],
    }
    if target.obs_area is not None:
        obs_area = target.obs_area[view]
        out.update(overlap=overlap, xor=obs_area - 2 * overlap + area, obs_area=obs_area)
    return {k: a.reshape(lead + a.shape[1:]) for k, a in out.items()}
