"""Batched z-buffer triangle rasteriser compiled with numba (the tracker's image synthesis, thesis 6-7).

Conventions (shared, rule for rule, with :mod:`pipeline.render.reference`)
------------------------------------------------------------------------
Screen space
    ``screen (..., V, 3) float64``: pixel x, pixel y (OpenCV: pixel centres at integer coordinates,
    origin at the top-left pixel's centre, y down) and the vertex's camera-frame depth z (metres,
    > 0 in front of the camera). :func:`pipeline.render.scene.project_vertices` makes them.
Snapping
    Vertices are snapped to fixed point with :data:`SUBPIXEL_BITS` = 8 fractional bits
    (``X = floor(x * 256 + 0.5)``); every coverage decision below is exact integer arithmetic on the
    snapped coordinates, so the compiled kernels and the numpy reference agree bit for bit.
Coverage and fill rule
    A pixel centre is inside a triangle when all three edge functions ``w_i = a_i X + b_i Y + c_i``
    (oriented so that the interior is positive) are > 0, or == 0 on a *top* or *left* edge
    (Direct3D / OpenGL top-left rule: a left edge has ``a_i > 0``, i.e. the interior lies to its right;
    a top edge is horizontal, ``a_i == 0``, with the interior below it, ``b_i > 0``). Two triangles
    sharing an edge therefore never both draw, and never both miss, a pixel centre on it.
    Degenerate (zero-area) triangles draw nothing.
Span filling
    For each row of the bounding box the covered x-range follows from the three edge inequalities
    by exact integer division; no pixel outside the span is visited.
Culling
    Triangles with a vertex at ``z <= near`` (behind or too close to the camera), a non-finite
    coordinate, or a coordinate beyond :data:`GUARD_PX` pixels are *culled, not clipped*: the body
    is always well in front of the cameras, and clipping would need the camera frame. Scenery
    that surrounds a camera (a room) must be tessellated finely so that only small triangles near
    the camera plane are lost (they are outside the view anyway). With
    ``cull_backfaces`` a triangle whose screen winding shows its back is dropped; faces are taken to
    be counter-clockwise seen from outside (Blender / OpenGL winding), which in a y-down image means
    signed area ``(x1-x0)(y2-y0) - (y1-y0)(x2-x0) < 0`` for a front face. For a closed mesh this
    gives the same silhouette, faster.
Depth and attributes
    Barycentric weights are the edge functions; depth and attributes are interpolated perspective-
    correctly: ``1/z = sum_i w_i / z_i / A`` is affine in screen space and an attribute is
    ``sum_i w_i a_i / z_i / sum_i w_i / z_i``. The z-buffer keeps the largest ``1/z`` (nearest);
    on an exact tie the face drawn first (lower index) stays.
Batching
    ``screen`` may have any leading shape (poses x views flattened or not); images come back with
    the same leading shape. Work is split over the numba thread pool (``numba.set_num_threads``)
    in interleaved chunks of renders, each chunk owning its scratch buffers.

Textures
    UV ``(u, v)`` has u to the right and v *up* (Blender / OpenGL), texel centres at
    ``((i + 0.5) / Wt, 1 - (j + 0.5) / Ht)``; lookups are bilinear, clamped to the edge.

Kernels are compiled with ``cache=True``; ``fastmath`` is deliberately off so that depth ties
resolve identically here and in the reference. Measured on the 2-core development machine (CPU
time, proxy body at 320x240) while choosing this design: ``inline="always"`` on the per-triangle
helpers saves 25-40 %; exact int64 floor division per row beat both a float reciprocal with an
exact correction step and skipping divisions for edges that do not cut the row; per-view slices
and scalar accumulators in the fused kernels save ~30 % over a generic K-map loop.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np
from numba import njit, prange

from pipeline.core.errors import InputError
from pipeline.core.validate import as_array, check_shape

SUBPIXEL_BITS = 8
SUBPIXEL = 1 << SUBPIXEL_BITS
GUARD_PX = float(1 << 20)
DEFAULT_NEAR = 1e-3
MODES = ("silhouette", "depth", "colour", "textured", "label")

__all__ = [
    "DEFAULT_NEAR",
    "GUARD_PX",
    "MODES",
    "SampleRows",
    "SUBPIXEL",
    "SUBPIXEL_BITS",
    "faces_at_samples",
    "render",
    "render_colour",
    "render_depth",
    "render_labels",
    "render_silhouette",
    "render_textured",
    "render_visibility",
    "sample_rows",
    "visible_faces_at",
]


# --------------------------------------------------------------------------------------------------
# Shared compiled helpers (used by the fused kernels too)
# --------------------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def snap_vertices(sv, near, X, Y, IZ, ok):  # pragma: no cover - compiled
    """Snap one render's vertices ``sv (V, 3)`` into ``X, Y`` (int64 fixed point), ``IZ = 1/z``."""
    S = float(SUBPIXEL)
    for i in range(sv.shape[0]):
        x = sv[i, 0]
        y = sv[i, 1]
        z = sv[i, 2]
        # NaN fails every comparison, so it is culled here too.
        if z > near and abs(x) <= GUARD_PX and abs(y) <= GUARD_PX and z < np.inf:
            ok[i] = True
            X[i] = np.int64(math.floor(x * S + 0.5))
            Y[i] = np.int64(math.floor(y * S + 0.5))
            IZ[i] = 1.0 / z
        else:
            ok[i] = False
            X[i] = 0
            Y[i] = 0
            IZ[i] = 0.0


@njit(cache=True, inline="always")
def edge_setup(X, Y, i0, i1, i2, cull, w, h):  # pragma: no cover - compiled
    """Edge functions of triangle ``(i0, i1, i2)``, oriented with a positive interior.

    Returns ``(valid, xmin, xmax, ymin, ymax, a0, b0, c0, k0, a1, b1, c1, k1, a2, b2, c2, k2, area)``;
    ``w_j = a_j X + b_j Y + c_j`` is the weight of corner ``j`` and a pixel is inside when every
    ``w_j >= k_j`` (``k_j = 0`` on top-left edges, 1 elsewhere).
    """
    S = SUBPIXEL
    x0 = X[i0]
    y0 = Y[i0]
    x1 = X[i1]
    y1 = Y[i1]
    x2 = X[i2]
    y2 = Y[i2]
    area = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
    z = np.int64(0)
    if area == 0 or (cull and area > 0):
        return False, 0, -1, 0, -1, z, z, z, z, z, z, z, z, z, z, z, z, z
    xlo = min(x0, min(x1, x2))
    xhi = max(x0, max(x1, x2))
    ylo = min(y0, min(y1, y2))
    yhi = max(y0, max(y1, y2))
    # ceil / floor of the fixed-point bounds in pixels (arithmetic shifts floor, also for negatives)
    xmin = max((xlo + (S - 1)) >> SUBPIXEL_BITS, 0)
    xmax = min(xhi >> SUBPIXEL_BITS, w - 1)
    ymin = max((ylo + (S - 1)) >> SUBPIXEL_BITS, 0)
    ymax = min(yhi >> SUBPIXEL_BITS, h - 1)
    if xmin > xmax or ymin > ymax:
        return False, 0, -1, 0, -1, z, z, z, z, z, z, z, z, z, z, z, z, z
    # E(P, Q, R) = (Qx - Px)(Ry - Py) - (Qy - Py)(Rx - Px) = a Rx + b Ry + c
    a0 = y1 - y2
    b0 = x2 - x1
    a1 = y2 - y0
    b1 = x0 - x2
    a2 = y0 - y1
    b2 = x1 - x0
    if area < 0:
        a0 = -a0
        b0 = -b0
        a1 = -a1
        b1 = -b1
        a2 = -a2
        b2 = -b2
        area = -area
    c0 = -(a0 * x1 + b0 * y1)
    c1 = -(a1 * x2 + b1 * y2)
    c2 = -(a2 * x0 + b2 * y0)
    k0 = np.int64(0) if (a0 > 0 or (a0 == 0 and b0 > 0)) else np.int64(1)
    k1 = np.int64(0) if (a1 > 0 or (a1 == 0 and b1 > 0)) else np.int64(1)
    k2 = np.int64(0) if (a2 > 0 or (a2 == 0 and b2 > 0)) else np.int64(1)
    return True, xmin, xmax, ymin, ymax, a0, b0, c0, k0, a1, b1, c1, k1, a2, b2, c2, k2, area


@njit(cache=True, inline="always")
def row_span(y, xmin, xmax, a0, b0, c0, k0, a1, b1, c1, k1, a2, b2, c2, k2):  # pragma: no cover
    """Covered x-range ``[xl, xr]`` of row ``y`` (empty when ``xl > xr``) and the edge values at ``xl``.

    Solves ``a_j S x + (b_j S y + c_j) >= k_j`` for x exactly (floor division on int64).
    """
    S = SUBPIXEL
    ys = np.int64(y) * S
    base0 = b0 * ys + c0
    base1 = b1 * ys + c1
    base2 = b2 * ys + c2
    xl = np.int64(xmin)
    xr = np.int64(xmax)
    st = a0 * S
    if st > 0:
        xl = max(xl, -((base0 - k0) // st))
    elif st < 0:
        xr = min(xr, (base0 - k0) // (-st))
    elif base0 < k0:
        xr = xl - 1
    st = a1 * S
    if st > 0:
        xl = max(xl, -((base1 - k1) // st))
    elif st < 0:
        xr = min(xr, (base1 - k1) // (-st))
    elif base1 < k1:
        xr = xl - 1
    st = a2 * S
    if st > 0:
        xl = max(xl, -((base2 - k2) // st))
    elif st < 0:
        xr = min(xr, (base2 - k2) // (-st))
    elif base2 < k2:
        xr = xl - 1
    return xl, xr, a0 * S * xl + base0, a1 * S * xl + base1, a2 * S * xl + base2


@njit(cache=True, inline="always")
def depth_setup(IZ, i0, i1, i2, area, a0, a1, a2):  # pragma: no cover - compiled
    """Per-triangle constants of the interpolated depth: the corners' ``1/z``, ``1/area`` and the
    edge values' steps per pixel, ``(iz0, iz1, iz2, ra, s0, s1, s2)``."""
    return IZ[i0], IZ[i1], IZ[i2], 1.0 / float(area), a0 * SUBPIXEL, a1 * SUBPIXEL, a2 * SUBPIXEL


@njit(cache=True, inline="always")
def corner_weights(X, Y, i0, i1, i2, px, py):  # pragma: no cover - compiled
    """Oriented edge values ``(w0, w1, w2, area)`` of a triangle at pixel ``(px, py)`` (exact ints)."""
    S = SUBPIXEL
    x0 = X[i0]
    y0 = Y[i0]
    x1 = X[i1]
    y1 = Y[i1]
    x2 = X[i2]
    y2 = Y[i2]
    area = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
    sign = np.int64(1) if area > 0 else np.int64(-1)
    PX = np.int64(px) * S
    PY = np.int64(py) * S
    w0 = sign * ((x2 - x1) * (PY - y1) - (y2 - y1) * (PX - x1))
    w1 = sign * ((x0 - x2) * (PY - y2) - (y0 - y2) * (PX - x2))
    w2 = sign * ((x1 - x0) * (PY - y0) - (y1 - y0) * (PX - x0))
    return w0, w1, w2, sign * area


def n_chunks(n_items: int) -> int:
    """How many interleaved chunks to split ``n_items`` renders into (a few per numba thread).

    Computed in Python and passed to the kernels: calling ``numba.get_num_threads`` inside a
    kernel would stop numba from caching it.
    """
    return max(1, min(int(n_items), 4 * numba.get_num_threads()))


# --------------------------------------------------------------------------------------------------
# Image-writing kernels
# --------------------------------------------------------------------------------------------------


@njit(parallel=True, cache=True)
def _silhouette_kernel(sv, faces, w, h, cull, near, out, nc):  # pragma: no cover - compiled
    B = sv.shape[0]
    V = sv.shape[1]
    F = faces.shape[0]
    for c in prange(nc):
        X = np.empty(V, np.int64)
        Y = np.empty(V, np.int64)
        IZ = np.empty(V, np.float64)
        ok = np.empty(V, np.bool_)
        for b in range(c, B, nc):
            img = out[b]
            img[:] = 0
            snap_vertices(sv[b], near, X, Y, IZ, ok)
            for t in range(F):
                i0 = faces[t, 0]
                i1 = faces[t, 1]
                i2 = faces[t, 2]
                if not (ok[i0] and ok[i1] and ok[i2]):
                    continue
                (valid, xmin, xmax, ymin, ymax, a0, b0, c0, k0, a1, b1, c1, k1, a2, b2, c2, k2,
                 area) = edge_setup(X, Y, i0, i1, i2, cull, w, h)
                if not valid:
                    continue
                for y in range(ymin, ymax + 1):
                    xl, xr, w0, w1, w2 = row_span(y, xmin, xmax, a0, b0, c0, k0, a1, b1, c1, k1,
                                                  a2, b2, c2, k2)
                    for x in range(xl, xr + 1):
                        img[y, x] = 1


@njit(cache=True, inline="always")
def bilinear(tex, u, v, out, k0):  # pragma: no cover - compiled
    """Bilinear, clamp-to-edge sample of ``tex (Ht, Wt, C)`` at UV ``(u, v)`` into ``out[k0:k0+C]``.

    UV convention (Blender / OpenGL): u = 0 at the left edge, v = 0 at the *bottom* edge of the
    texture image; texel centres at ``((i + 0.5) / Wt, 1 - (j + 0.5) / Ht)``.
    """
    ht = tex.shape[0]
    wt = tex.shape[1]
    fx = u * wt - 0.5
    fy = (1.0 - v) * ht - 0.5
    x0 = math.floor(fx)
    y0 = math.floor(fy)
    tx = fx - x0
    ty = fy - y0
    xa = min(max(int(x0), 0), wt - 1)
    xb = min(max(int(x0) + 1, 0), wt - 1)
    ya = min(max(int(y0), 0), ht - 1)
    yb = min(max(int(y0) + 1, 0), ht - 1)
    for k in range(tex.shape[2]):
        top = tex[ya, xa, k] * (1.0 - tx) + tex[ya, xb, k] * tx
        bot = tex[yb, xa, k] * (1.0 - tx) + tex[yb, xb, k] * tx
        out[k0 + k] = top * (1.0 - ty) + bot * ty


@njit(cache=True, inline="always")
def zbuffer_pass(svb, faces, near, cull, w, h, X, Y, IZ, ok,  # pragma: no cover - compiled
                 stamp, zbuf, fbuf, plist, cur):
    """Z-buffered raster pass of one render (shared by the render and fused colour kernels).

    Leaves the visible face ``fbuf[p]`` and its interpolated 1/z ``zbuf[p]`` at every covered pixel
    ``p``; ``stamp[p] == cur`` marks the pixels covered in this render and ``plist[:n]`` lists them,
    so no buffer is cleared between renders. Returns ``n``.
    """
    F = faces.shape[0]
    snap_vertices(svb, near, X, Y, IZ, ok)
    n = 0
    for t in range(F):
        i0 = faces[t, 0]
        i1 = faces[t, 1]
        i2 = faces[t, 2]
        if not (ok[i0] and ok[i1] and ok[i2]):
            continue
        (valid, xmin, xmax, ymin, ymax, a0, b0, c0, k0, a1, b1, c1, k1, a2, b2, c2, k2,
         area) = edge_setup(X, Y, i0, i1, i2, cull, w, h)
        if not valid:
            continue
        iz0, iz1, iz2, ra, s0, s1, s2 = depth_setup(IZ, i0, i1, i2, area, a0, a1, a2)
        for y in range(ymin, ymax + 1):
            xl, xr, w0, w1, w2 = row_span(y, xmin, xmax, a0, b0, c0, k0, a1, b1, c1, k1,
                                          a2, b2, c2, k2)
            row = y * w
            for p in range(row + xl, row + xr + 1):
                iz = (float(w0) * iz0 + float(w1) * iz1 + float(w2) * iz2) * ra
                if stamp[p] != cur:
                    stamp[p] = cur
                    zbuf[p] = iz
                    fbuf[p] = t
                    plist[n] = p
                    n += 1
                elif iz > zbuf[p]:
                    zbuf[p] = iz
                    fbuf[p] = t
                w0 += s0
                w1 += s1
                w2 += s2
    return n


@njit(parallel=True, cache=True)
def _render_kernel(sv, faces, w, h, cull, near, mode, corner_attr, tex, background, labels,
                   out_face, out_depth, out_label, out_attr, nc):  # pragma: no cover - compiled
    """Z-buffered render of B images; each output is skipped when its array has length 0.

    ``mode`` 0: no attributes, 1: interpolate per-corner ``corner_attr (F, 3, C)``,
    2: interpolate per-corner UVs ``corner_attr (F, 3, 2)`` and sample ``tex (Ht, Wt, C)``.
    The raster pass keeps a z-buffer and the list of covered pixels (stamped per render, so no
    buffer is cleared); the resolve pass then fills the outputs and interpolates only at the
    covered pixels.
    """
    B = sv.shape[0]
    V = sv.shape[1]
    hw = h * w
    C = out_attr.shape[3]
    want_face = out_face.shape[0] > 0
    want_depth = out_depth.shape[0] > 0
    want_label = out_label.shape[0] > 0
    want_attr = out_attr.shape[0] > 0
    for c in prange(nc):
        X = np.empty(V, np.int64)
        Y = np.empty(V, np.int64)
        IZ = np.empty(V, np.float64)
        ok = np.empty(V, np.bool_)
        stamp = np.zeros(hw, np.int32)
        zbuf = np.empty(hw, np.float64)
        fbuf = np.empty(hw, np.int32)
        plist = np.empty(hw, np.int32)
        val = np.empty(max(C, 1), np.float64)
        # one background image per chunk, copied (contiguously) into each render's output
        bgimg = np.empty(hw * C if want_attr else 0, np.float32)
        for p in range(bgimg.shape[0] // max(C, 1)):
            for k in range(C):
                bgimg[p * C + k] = background[k]
        for b in range(c, B, nc):
            cur = np.int32(b + 1)
            n = zbuffer_pass(sv[b], faces, near, cull, w, h, X, Y, IZ, ok, stamp, zbuf, fbuf, plist, cur)
            # resolve: background everywhere, then the covered pixels
            if want_face:
                of = out_face[b].reshape(hw)
                of[:] = -1
            if want_depth:
                od = out_depth[b].reshape(hw)
                od[:] = np.inf
            if want_label:
                ol = out_label[b].reshape(hw)
                ol[:] = -1
            if want_attr:
                out_attr[b].reshape(hw * C)[:] = bgimg
                oa = out_attr[b].reshape(hw, C)
            for j in range(n):
                p = plist[j]
                t = fbuf[p]
                if want_face:
                    of[p] = t
                if want_depth:
                    od[p] = 1.0 / zbuf[p]
                if want_label:
                    ol[p] = labels[t]
                if want_attr:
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
                    if mode == 1:
                        for k in range(C):
                            oa[p, k] = (p0 * corner_attr[t, 0, k] + p1 * corner_attr[t, 1, k]
                                        + p2 * corner_attr[t, 2, k]) * r
                    else:
                        u = (p0 * corner_attr[t, 0, 0] + p1 * corner_attr[t, 1, 0]
                             + p2 * corner_attr[t, 2, 0]) * r
                        v = (p0 * corner_attr[t, 0, 1] + p1 * corner_attr[t, 1, 1]
                             + p2 * corner_attr[t, 2, 1]) * r
                        bilinear(tex, u, v, val, 0)
                        for k in range(C):
                            oa[p, k] = val[k]


# --------------------------------------------------------------------------------------------------
# Python API
# --------------------------------------------------------------------------------------------------


def _size(size: Sequence[int]) -> tuple[int, int]:
    try:
        w, h = (int(s) for s in size)
    except (TypeError, ValueError):
        raise InputError(f"expected (width, height), got {size!r}", field="size") from None
    if w < 1 or h < 1 or w * h > (1 << 30):
        raise InputError(f"image size {w}x{h} is out of range", field="size")
    return w, h


def prepare_screen(screen: object, name: str = "screen") -> tuple[np.ndarray, tuple[int, ...]]:
    """``screen (..., V, 3)`` as a contiguous ``(B, V, 3)`` float64 array plus the leading shape.

    Non-finite coordinates are allowed (their triangles are culled), so no finiteness check is paid.
    """
    arr = as_array(screen, name, dtype=np.float64, finite=False)
    if arr.ndim < 2 or arr.shape[-1] != 3:
        raise InputError(f"expected shape (..., V, 3), got {arr.shape}", field=name)
    lead = arr.shape[:-2]
    return np.ascontiguousarray(arr.reshape((-1,) + arr.shape[-2:])), lead


def prepare_faces(faces: object, n_vertices: int, name: str = "faces") -> np.ndarray:
    """Faces ``(F, 3)`` as contiguous int32, checked against the vertex count."""
    arr = np.asarray(faces)
    if arr.dtype.kind not in "iu":
        raise InputError(f"expected integer vertex indices, got dtype {arr.dtype}", field=name)
    check_shape(arr, name, (None, 3))
    if arr.size and (arr.min() < 0 or arr.max() >= n_vertices):
        raise InputError(f"vertex index out of range [0, {n_vertices})", field=name)
    return np.ascontiguousarray(arr, dtype=np.int32)


def _check_near(near: float) -> float:
    near = float(near)
    if not (near >= 0.0 and np.isfinite(near)):
        raise InputError(f"near must be a finite distance >= 0, got {near}", field="near")
    return near


def corner_values(values: object, faces: np.ndarray, n_vertices: int, name: str) -> np.ndarray:
    """Per-vertex ``(V, C)`` or per-corner ``(F, 3, C)`` values as contiguous ``(F, 3, C)`` float64."""
    arr = as_array(values, name, dtype=np.float64)
    if arr.ndim == 2 and arr.shape[0] == n_vertices:
        arr = arr[faces]
    elif not (arr.ndim == 3 and arr.shape[:2] == (faces.shape[0], 3)):
        raise InputError(
            f"expected per-vertex ({n_vertices}, C) or per-corner ({faces.shape[0]}, 3, C), got {arr.shape}",
            field=name,
        )
    return np.ascontiguousarray(arr)


def _background(background: object, channels: int) -> np.ndarray:
    bg = np.broadcast_to(as_array(background, "background", dtype=np.float64), (channels,))
    return np.ascontiguousarray(bg)


def _run(
    sv: np.ndarray, f: np.ndarray, w: int, h: int, cull: bool, near: float, *, mode: int = 0,
    corner_attr: np.ndarray | None = None, tex: np.ndarray | None = None,
    background: np.ndarray | None = None, labels: np.ndarray | None = None,
    out_face: np.ndarray | None = None, out_depth: np.ndarray | None = None,
    out_label: np.ndarray | None = None, out_attr: np.ndarray | None = None,
) -> None:
    """Call :func:`_render_kernel` with zero-length placeholders for the outputs not wanted."""
    _render_kernel(
        sv, f, w, h, bool(cull), _check_near(near), mode,
        np.zeros((1, 3, 1)) if corner_attr is None else corner_attr,
        np.zeros((1, 1, 1)) if tex is None else tex,
        np.zeros(1) if background is None else background,
        np.zeros(1, np.int32) if labels is None else labels,
        np.empty((0, h, w), np.int32) if out_face is None else out_face,
        np.empty((0, h, w), np.float32) if out_depth is None else out_depth,
        np.empty((0, h, w), np.int32) if out_label is None else out_label,
        np.empty((0, h, w, 1), np.float32) if out_attr is None else out_attr,
        n_chunks(len(sv)),
    )


def render_silhouette(
    screen: object, faces: object, size: Sequence[int], *, cull_backfaces: bool = False,
    near: float = DEFAULT_NEAR,
) -> np.ndarray:
    """Binary silhouettes of many renders (no z-buffer: coverage is all a silhouette needs).

    Parameters
    ----------
    screen : (..., V, 3) float, pixel x, pixel y, camera depth z (metres); see module conventions.
    faces : (F, 3) int vertex indices, counter-clockwise seen from outside.
    size : (width, height) in pixels.
    cull_backfaces : drop back faces (same silhouette for closed meshes, fewer triangles).
    near : triangles with a vertex at ``z <= near`` are culled.

    Returns
    -------
    (..., H, W) uint8, 1 where covered.
    """
    sv, lead = prepare_screen(screen)
    f = prepare_faces(faces, sv.shape[1])
    w, h = _size(size)
    out = np.empty((sv.shape[0], h, w), np.uint8)
    _silhouette_kernel(sv, f, w, h, bool(cull_backfaces), _check_near(near), out, n_chunks(len(sv)))
    return out.reshape(lead + (h, w))


def render_visibility(
    screen: object, faces: object, size: Sequence[int], *, cull_backfaces: bool = False,
    near: float = DEFAULT_NEAR, depth: bool = True,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Z-buffered visibility: the visible face index and depth at every pixel.

    Returns
    -------
    face_ids : (..., H, W) int32, index of the visible face, -1 on the background.
    depth : (..., H, W) float32 camera-frame z (metres), ``inf`` on the background; ``None`` when
        ``depth=False``.
    """
    sv, lead = prepare_screen(screen)
    f = prepare_faces(faces, sv.shape[1])
    w, h = _size(size)
    face_img = np.empty((sv.shape[0], h, w), np.int32)
    depth_img = np.empty((sv.shape[0] if depth else 0, h, w), np.float32)
    _run(sv, f, w, h, cull_backfaces, near, out_face=face_img, out_depth=depth_img)
    return face_img.reshape(lead + (h, w)), (depth_img.reshape(lead + (h, w)) if depth else None)


@njit(cache=True, inline="always")
def nearest_at_samples(xs, lo, hi, xl, xr, w0, w1, w2, s0, s1, s2, iz0, iz1, iz2, ra, t, fb,
                       zbuf):  # pragma: no cover - compiled
    """Z-test triangle ``t`` at the samples ``xs[lo:hi]`` (x ascending) of a row whose covered span is
    ``[xl, xr]`` with edge values ``w0, w1, w2`` at ``xl`` (steps ``s0, s1, s2`` per pixel).

    The z-buffer of :func:`zbuffer_pass` kept only at the samples: the same integer edge values, the
    same 1/z and the same tie rule (the face drawn first stays), into ``fb`` (face, -1 = none yet)
    and ``zbuf`` (1/z).
    """
    # the first sample at or right of xl by bisection: a dense sample set (a whole box of pixels, as
    # MI's) has a row's worth of samples left of a small triangle's span
    a, b = lo, hi
    while a < b:
        m = (a + b) >> 1
        if xs[m] < xl:
            a = m + 1
        else:
            b = m
    for k in range(a, hi):
        x = xs[k]
        if x > xr:
            break
        d = x - xl
        iz = (float(w0 + s0 * d) * iz0 + float(w1 + s1 * d) * iz1 + float(w2 + s2 * d) * iz2) * ra
        if fb[k] < 0 or iz > zbuf[k]:
            zbuf[k] = iz
            fb[k] = t


@njit(parallel=True, cache=True)
def _faces_at_samples_kernel(sv, faces, view, w, h, cull, near, row_ptr, sample_x, out,
                             nc):  # pragma: no cover - compiled
    # A triangle's row span visits the samples of that row (``row_ptr[v, y]:row_ptr[v, y + 1]``, x
    # ascending) instead of every pixel.
    B = sv.shape[0]
    V = sv.shape[1]
    F = faces.shape[0]
    S = sample_x.shape[1]
    for c in prange(nc):
        X = np.empty(V, np.int64)
        Y = np.empty(V, np.int64)
        IZ = np.empty(V, np.float64)
        ok = np.empty(V, np.bool_)
        zbuf = np.empty(S, np.float64)
        for b in range(c, B, nc):
            v = view[b]
            fb = out[b]
            xs = sample_x[v]
            for k in range(S):
                fb[k] = -1
            snap_vertices(sv[b], near, X, Y, IZ, ok)
            for t in range(F):
                i0 = faces[t, 0]
                i1 = faces[t, 1]
                i2 = faces[t, 2]
                if not (ok[i0] and ok[i1] and ok[i2]):
                    continue
                (valid, xmin, xmax, ymin, ymax, a0, b0, c0, k0, a1, b1, c1, k1, a2, b2, c2, k2,
                 area) = edge_setup(X, Y, i0, i1, i2, cull, w, h)
                if not valid:
                    continue
                iz0, iz1, iz2, ra, s0, s1, s2 = depth_setup(IZ, i0, i1, i2, area, a0, a1, a2)
                for y in range(ymin, ymax + 1):
                    lo = row_ptr[v, y]
                    hi = row_ptr[v, y + 1]
                    if lo == hi:
                        continue
                    xl, xr, w0, w1, w2 = row_span(y, xmin, xmax, a0, b0, c0, k0, a1, b1, c1, k1,
                                                  a2, b2, c2, k2)
                    if xl > xr:
                        continue
                    nearest_at_samples(xs, lo, hi, xl, xr, w0, w1, w2, s0, s1, s2, iz0, iz1, iz2, ra, t,
                                       fb, zbuf)


@dataclass(frozen=True)
class SampleRows:
    """Per-view pixel sample sets sorted into rows, the form the sample z-buffer kernels read.

    Build it once per frame with :func:`sample_rows`.

    Attributes
    ----------
    order : per view, (S_v,) int64: ``pixels[v][order[v]]`` is the view's set in ascending flat index.
    sample_x : (Vw, S_max) int64 x of the sorted samples (zero-padded).
    sample_y : (Vw, S_max) int64 y of the sorted samples (zero-padded).
    row_ptr : (Vw, H + 1) int64: the samples of row ``y`` are ``row_ptr[v, y]:row_ptr[v, y + 1]``.
    counts : (Vw,) int64 samples per view.
    size : (width, height).
    """

    order: tuple[np.ndarray, ...]
    sample_x: np.ndarray
    sample_y: np.ndarray
    row_ptr: np.ndarray
    counts: np.ndarray
    size: tuple[int, int]

    @property
    def n_views(self) -> int:
        return len(self.order)


def sample_rows(pixels: Sequence[object], size: Sequence[int]) -> SampleRows:
    """Sort per-view flat pixel indices ``y * width + x`` (any order, no duplicates) into rows."""
    w, h = _size(size)
    idx = [np.asarray(p, dtype=np.int64).ravel() for p in pixels]
    for v, p in enumerate(idx):
        if p.size and (p.min() < 0 or p.max() >= w * h):
            raise InputError(f"view {v}: pixel indices outside [0, {w * h})", field="pixels")
    vw = len(idx)
    smax = max(1, max((len(p) for p in idx), default=0))
    order = tuple(np.argsort(p, kind="stable") for p in idx)
    sample_x = np.zeros((vw, smax), np.int64)
    sample_y = np.zeros((vw, smax), np.int64)
    row_ptr = np.zeros((vw, h + 1), np.int64)
    for v, (p, o) in enumerate(zip(idx, order, strict=True)):
        sp = p[o]
        sample_x[v, : len(sp)] = sp % w
        sample_y[v, : len(sp)] = sp // w
        row_ptr[v] = np.searchsorted(sp // w, np.arange(h + 1), side="left")
    counts = np.array([len(p) for p in idx], np.int64)
    return SampleRows(order, sample_x, sample_y, row_ptr, counts, (w, h))


def subset_columns(rows: SampleRows, sub: SampleRows) -> list[np.ndarray] | None:
    """Per view, the positions in ``rows``' sorted samples of ``sub``'s sorted samples, or ``None``
    when ``sub`` is not a subset of ``rows`` (view by view). With it, a z-buffer taken at ``rows``
    (:func:`faces_at_samples`) serves ``sub`` too: ``face_at[..., v, cols[v]]``."""
    if rows.n_views != sub.n_views or tuple(rows.size) != tuple(sub.size):
        return None
    w = rows.size[0]
    out = []
    for v in range(rows.n_views):
        a = rows.sample_y[v, : rows.counts[v]] * w + rows.sample_x[v, : rows.counts[v]]
        b = sub.sample_y[v, : sub.counts[v]] * w + sub.sample_x[v, : sub.counts[v]]
        pos = np.searchsorted(a, b)
        if len(b) and (pos.max() >= len(a) or not np.array_equal(a[pos], b)):
            return None
        out.append(pos.astype(np.int64))
    return out


def gather_columns(face_at: np.ndarray, cols: Sequence[np.ndarray], width: int) -> np.ndarray:
    """``face_at (..., Vw, S)`` at the per-view positions ``cols`` (:func:`subset_columns`), padded with -1
    to ``width`` samples."""
    out = np.full(face_at.shape[:-1] + (width,), -1, np.int32)
    for v, c in enumerate(cols):
        out[..., v, : len(c)] = face_at[..., v, c]
    return out


def faces_at_samples(
    screen: object, faces: object, rows: SampleRows, *, cull_backfaces: bool = False,
    near: float = DEFAULT_NEAR,
) -> np.ndarray:
    """The visible face at the sorted samples of ``rows``: ``(N, Vw, S_max)`` int32, -1 = background.

    Entry ``[i, v, k]`` belongs to sample ``k`` of view ``v`` in ascending pixel order (the order
    of ``rows.sample_x``); entries past ``rows.counts[v]`` are -1. :func:`visible_faces_at` returns
    the same in the caller's order.
    """
    sv = as_array(screen, "screen", dtype=np.float64)
    if sv.ndim != 4 or sv.shape[3] != 3:
        raise InputError(f"expected (N, Vw, V, 3), got {sv.shape}", field="screen")
    n, vw, nv, _ = sv.shape
    if rows.n_views != vw:
        raise InputError(f"expected {vw} pixel sets (one per view), got {rows.n_views}", field="pixels")
    f = prepare_faces(faces, nv)
    w, h = rows.size
    flat = np.ascontiguousarray(sv.reshape(n * vw, nv, 3))
    view = np.tile(np.arange(vw, dtype=np.int32), n)
    out = np.empty((n * vw, rows.sample_x.shape[1]), np.int32)
    _faces_at_samples_kernel(flat, f, view, w, h, bool(cull_backfaces), _check_near(near), rows.row_ptr,
                             rows.sample_x, out, n_chunks(len(flat)))  # fmt: skip
    return out.reshape(n, vw, -1)


def visible_faces_at(
    screen: object, faces: object, size: Sequence[int], pixels: Sequence[object], *,
    cull_backfaces: bool = False, near: float = DEFAULT_NEAR,
) -> list[np.ndarray]:
    """The visible face at a few pixels of each view, without rendering whole images.

    The same z-buffer as :func:`render_visibility` (``render_visibility(...)[0][..., pixels]``, tested
    equal), but a triangle's row spans visit only the sample pixels of the row, so the cost falls
    with the sample count (gradual sampling and the colour measures read ~2-3 % of the pixels).

    Parameters
    ----------
    screen : (N, Vw, V, 3) screen vertices of N poses in Vw views.
    faces : (F, 3) int faces.
    size : (width, height).
    pixels : per view, (S_v,) int flat pixel indices ``y * width + x`` (any order, no duplicates).

    Returns
    -------
    per view, (N, S_v) int32 visible face index at each pixel, -1 where the background shows.
    """
    sv = as_array(screen, "screen", dtype=np.float64)
    if sv.ndim != 4 or sv.shape[3] != 3:
        raise InputError(f"expected (N, Vw, V, 3), got {sv.shape}", field="screen")
    if len(pixels) != sv.shape[1]:
        raise InputError(f"expected {sv.shape[1]} pixel sets (one per view), got {len(pixels)}",
                         field="pixels")
    rows = sample_rows(pixels, size)
    res = faces_at_samples(sv, faces, rows, cull_backfaces=cull_backfaces, near=near)
    result = []
    for v, o in enumerate(rows.order):
        got = np.empty((sv.shape[0], len(o)), np.int32)
        got[:, o] = res[:, v, : len(o)]
        result.append(got)
    return result


def render_depth(
    screen: object, faces: object, size: Sequence[int], *, cull_backfaces: bool = False,
    near: float = DEFAULT_NEAR,
) -> np.ndarray:
    """Depth images ``(..., H, W) float32`` (camera z in metres, ``inf`` background)."""
    sv, lead = prepare_screen(screen)
    f = prepare_faces(faces, sv.shape[1])
    w, h = _size(size)
    depth_img = np.empty((sv.shape[0], h, w), np.float32)
    _run(sv, f, w, h, cull_backfaces, near, out_depth=depth_img)
    return depth_img.reshape(lead + (h, w))


def render_labels(
    screen: object, faces: object, size: Sequence[int], face_labels: object, *,
    cull_backfaces: bool = False, near: float = DEFAULT_NEAR,
) -> np.ndarray:
    """Part-label images ``(..., H, W) int32``: ``face_labels[visible face]``, -1 on the background.

    ``face_labels`` is ``(F,)`` ints; per-vertex labels convert with
    :func:`pipeline.render.scene.face_labels_from_vertex_labels`.
    """
    sv, lead = prepare_screen(screen)
    f = prepare_faces(faces, sv.shape[1])
    w, h = _size(size)
    fl = np.asarray(face_labels)
    if fl.dtype.kind not in "iu":
        raise InputError(f"expected integer labels, got dtype {fl.dtype}", field="face_labels")
    check_shape(fl, "face_labels", (f.shape[0],))
    out = np.empty((sv.shape[0], h, w), np.int32)
    _run(sv, f, w, h, cull_backfaces, near, labels=np.ascontiguousarray(fl, dtype=np.int32), out_label=out)
    return out.reshape(lead + (h, w))


def render_colour(
    screen: object, faces: object, size: Sequence[int], colours: object, *, background: object = 0.0,
    cull_backfaces: bool = False, near: float = DEFAULT_NEAR,
) -> np.ndarray:
    """Per-vertex (or per-corner) colour images, perspective-correct (RGB, CIELab, any C channels).

    Parameters
    ----------
    colours : (V, C) per vertex or (F, 3, C) per face corner.
    background : scalar or (C,) value of uncovered pixels.

    Returns
    -------
    (..., H, W, C) float32.
    """
    sv, lead = prepare_screen(screen)
    f = prepare_faces(faces, sv.shape[1])
    attr = corner_values(colours, f, sv.shape[1], "colours")
    w, h = _size(size)
    out = np.empty((sv.shape[0], h, w, attr.shape[2]), np.float32)
    _run(sv, f, w, h, cull_backfaces, near, mode=1, corner_attr=attr,
         background=_background(background, attr.shape[2]), out_attr=out)
    return out.reshape(lead + out.shape[1:])


def render_textured(
    screen: object, faces: object, size: Sequence[int], uvs: object, texture: object, *,
    background: object = 0.0, cull_backfaces: bool = False, near: float = DEFAULT_NEAR,
) -> np.ndarray:
    """Textured images: perspective-correct UVs, bilinear clamp-to-edge texture lookup.

    Parameters
    ----------
    uvs : (V, 2) per vertex or (F, 3, 2) per face corner (seams need per-corner UVs); u to the
        right, v up (Blender / OpenGL), both in [0, 1] across the texture.
    texture : (Ht, Wt, C) or (Ht, Wt) image, any float or integer dtype (values are used as is).
    background : scalar or (C,) value of uncovered pixels.

    Returns
    -------
    (..., H, W, C) float32.
    """
    sv, lead = prepare_screen(screen)
    f = prepare_faces(faces, sv.shape[1])
    uv = corner_values(uvs, f, sv.shape[1], "uvs")
    if uv.shape[2] != 2:
        raise InputError(f"expected 2 UV coordinates per corner, got {uv.shape[2]}", field="uvs")
    tex = as_array(texture, "texture", dtype=np.float64)
    if tex.ndim == 2:
        tex = tex[:, :, None]
    if tex.ndim != 3 or tex.shape[0] < 1 or tex.shape[1] < 1:
        raise InputError(f"expected (Ht, Wt, C) texture, got {tex.shape}", field="texture")
    tex = np.ascontiguousarray(tex)
    w, h = _size(size)
    out = np.empty((sv.shape[0], h, w, tex.shape[2]), np.float32)
    _run(sv, f, w, h, cull_backfaces, near, mode=2, corner_attr=uv, tex=tex,
         background=_background(background, tex.shape[2]), out_attr=out)
    return out.reshape(lead + out.shape[1:])


def render(screen: object, faces: object, size: Sequence[int], mode: str, **kwargs: object) -> np.ndarray:
    """Dispatch on ``mode`` (one of :data:`MODES`) to the ``render_*`` function of that name.

    Extra keyword arguments go to that function: ``colours`` (colour), ``uvs`` and ``texture``
    (textured), ``face_labels`` (label), ``background``, ``cull_backfaces``, ``near``.
    """
    fns = {
        "silhouette": render_silhouette,
        "depth": render_depth,
        "colour": render_colour,
        "textured": render_textured,
        "label": render_labels,
    }
    if mode not in fns:
        raise InputError(f"unknown mode {mode!r}; expected one of {', '.join(MODES)}", field="mode")
    if mode == "label":
        return render_labels(screen, faces, size, kwargs.pop("face_labels"), **kwargs)
    if mode == "colour":
        return render_colour(screen, faces, size, kwargs.pop("colours"), **kwargs)
    if mode == "textured":
        return render_textured(screen, faces, size, kwargs.pop("uvs"), kwargs.pop("texture"), **kwargs)
    return fns[mode](screen, faces, size, **kwargs)
