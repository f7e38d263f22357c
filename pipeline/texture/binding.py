"""Vertex-to-image binding for texture blending (thesis 6.2).

An *image* here is one camera at one frame: texture blending may use several frames, each with its own
posed mesh, so every quantity below is indexed by image ``m = 0 .. M-1`` (a camera may appear in
several images). A vertex is **bound** to image ``m`` when

1. it projects inside the image and in front of the camera,
2. its normal faces the camera: ``<N, V_m> > min_cos`` with ``V_m`` the unit vector from the vertex to
   the camera centre,
3. no other part of the mesh occludes it: its depth is within ``depth_tolerance`` of the z-buffer of the
   mesh at its pixel,
4. it is not a *silhouette vertex*: no triangle of its fan faces away from the camera (such vertices
   sit on the contour, where small registration errors sample the background), and
5. (registration-error check) the image at the vertex, after a median filter and a 3x3 Gaussian, does
   not match the background colour there (CIEDE2000 below ``background_threshold``): a vertex that
   sees the background was misregistered.

Meshes split along UV seams (the proxy's xatlas atlas) carry several copies of a seam vertex; normals,
fans and one-rings are computed on the *welded* mesh (copies at the same position are one vertex), so
the copies are bound identically and the seams do not show.

Conventions: vertices in metres (world frame), images RGB ``uint8`` or float in [0, 1], screen
coordinates as :func:`pipeline.render.scene.project_vertices` makes them (OpenCV pixels, y down).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.core.errors import InputError
from pipeline.render.raster import render_depth
from pipeline.render.scene import project_vertices
from pipeline.texture.fill import one_ring_adjacency

log = logging.getLogger(__name__)

__all__ = [
    "Binding",
    "BindingConfig",
    "Weld",
    "bind_vertices",
    "filtered_image",
    "sample_bilinear",
    "weld_vertices",
]


@dataclass(frozen=True)
class BindingConfig:
    """Settings of the vertex-to-image binding.

    Attributes
    ----------
    min_cos : smallest ``<N, V>`` of a bound vertex (0.1 ~ 84 degrees from the viewing direction).
    depth_tolerance : how far behind the z-buffer a vertex may lie and still be visible, metres.
    silhouette_vertices : exclude vertices with a fan triangle facing away (condition 4).
    background_threshold : CIEDE2000 below which the filtered image matches the background colour and
        the vertex is unbound (condition 5); 0 switches the check off.
    median_ksize : aperture of the median filter before the registration check (odd, >= 3).
    """

    min_cos: float = 0.1
    depth_tolerance: float = 0.02
    silhouette_vertices: bool = True
    background_threshold: float = 6.0
    median_ksize: int = 3

    def __post_init__(self) -> None:
        if not -1.0 <= self.min_cos < 1.0:
            raise InputError(f"min_cos must be in [-1, 1), got {self.min_cos}", field="min_cos")
        if not (self.depth_tolerance >= 0 and np.isfinite(self.depth_tolerance)):
            raise InputError(f"must be a finite distance >= 0, got {self.depth_tolerance}",
                             field="depth_tolerance")
        if not (self.background_threshold >= 0 and np.isfinite(self.background_threshold)):
            raise InputError(f"must be >= 0, got {self.background_threshold}", field="background_threshold")
        if self.median_ksize < 3 or self.median_ksize % 2 == 0:
            raise InputError(f"must be odd and >= 3, got {self.median_ksize}", field="median_ksize")


@dataclass(frozen=True, eq=False)
class Weld:
    """Copies of a vertex (same position) merged: the welded mesh's topology.

    Attributes
    ----------
    group : (V,) int, welded vertex of each vertex (0 .. G-1).
    faces : (F, 3) int, the triangles over welded vertices.
    indptr, indices : CSR one-ring adjacency of the welded vertices (neighbours of ``g`` are
        ``indices[indptr[g]:indptr[g + 1]]``, each once).
    """

    group: np.ndarray
    faces: np.ndarray
    indptr: np.ndarray
    indices: np.ndarray

    @property
    def n_groups(self) -> int:
        """G, the number of welded vertices."""
        return len(self.indptr) - 1

    def neighbours(self, g: int) -> np.ndarray:
        """One-ring of welded vertex ``g``."""
        return self.indices[self.indptr[g] : self.indptr[g + 1]]


def weld_vertices(vertices: np.ndarray, faces: np.ndarray, decimals: int = 9) -> Weld:
    """Weld vertices at the same position (rounded to ``decimals`` metres digits) into one.

    Parameters
    ----------
    vertices : (V, 3) rest-pose vertices (copies along UV seams are exact duplicates).
    faces : (F, 3) triangles.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    _, group = np.unique(np.round(v, decimals), axis=0, return_inverse=True)
    group = group.reshape(-1)
    wf = group[f]
    n = int(group.max()) + 1 if len(group) else 0
    indptr, indices = one_ring_adjacency(wf, n)
    return Weld(group, wf, indptr, indices)


def welded_normals(posed: np.ndarray, weld: Weld) -> tuple[np.ndarray, np.ndarray]:
    """Unit vertex normals (area weighted, over the welded mesh) and unit face normals.

    Parameters
    ----------
    posed : (M, V, 3) posed vertices.

    Returns
    -------
    vertex_normals : (M, V, 3); face_normals : (M, F, 3).
    """
    G = weld.n_groups
    M = posed.shape[0]
    gv = np.zeros((M, G, 3))
    gv[:, weld.group] = posed  # copies share a position
    a, b, c = (gv[:, weld.faces[:, k]] for k in range(3))
    fn = np.cross(b - a, c - a)  # length = 2 x area
    acc = np.zeros((M, G, 3))
    for k in range(3):
        for m in range(M):
            np.add.at(acc[m], weld.faces[:, k], fn[m])
    acc /= np.maximum(np.linalg.norm(acc, axis=-1, keepdims=True), 1e-300)
    fn /= np.maximum(np.linalg.norm(fn, axis=-1, keepdims=True), 1e-300)
    return acc[:, weld.group], fn


def filtered_image(image: np.ndarray, median_ksize: int = 3) -> np.ndarray:
    """The image after a median filter and a 3x3 Gaussian (registration-error check), float32 [0, 1]."""
    img = np.asarray(image)
    if img.dtype != np.uint8:
        img = np.clip(np.rint(np.asarray(img, dtype=np.float64) * 255.0), 0, 255).astype(np.uint8)
    img = cv2.medianBlur(np.ascontiguousarray(img), int(median_ksize))
    img = cv2.GaussianBlur(img, (3, 3), 0)
    return img.astype(np.float32) / 255.0


def sample_bilinear(image: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples of ``image (H, W, C)`` float at pixel coordinates ``x, y (K,)`` -> (K, C).

    Pixel centres are at integer coordinates (OpenCV); samples outside clamp to the border.
    """
    img = np.ascontiguousarray(image, dtype=np.float32)
    mx = np.ascontiguousarray(np.asarray(x, dtype=np.float32).reshape(-1, 1))
    my = np.ascontiguousarray(np.asarray(y, dtype=np.float32).reshape(-1, 1))
    out = np.empty((mx.shape[0], img.shape[2]), np.float32)
    # cv2.remap refuses maps longer than SHRT_MAX in one dimension: go in chunks
    step = 32000
    for s in range(0, mx.shape[0], step):
        r = cv2.remap(img, mx[s : s + step], my[s : s + step], cv2.INTER_LINEAR,
                      borderMode=cv2.BORDER_REPLICATE)
        out[s : s + step] = r.reshape(-1, img.shape[2])
    return out


@dataclass(frozen=True, eq=False)
class Binding:
    """Which vertex is bound to which image, and with what weight.

    Attributes
    ----------
    valid : (M, V) bool, vertex bound to image ``m`` (all five conditions).
    weight : (M, V) float64, ``<N, V_m>`` where valid, else 0 (the blending weight of 6.2).
    screen : (M, V, 3) float64 pixel x, pixel y, camera depth of each vertex in each image.
    normals : (M, V, 3) unit vertex normals in each image's pose (welded).
    counts : dict of per-condition counts of (image, vertex) pairs that passed (for the log / report).
    """

    valid: np.ndarray
    weight: np.ndarray
    screen: np.ndarray
    normals: np.ndarray
    counts: dict

    @property
    def bound(self) -> np.ndarray:
        """(V,) bool, bound to at least one image."""
        return self.valid.any(axis=0)


def _image(images, m: int, cam) -> np.ndarray:
    a = np.asarray(images[m])
    w, h = cam.size
    if a.shape != (h, w, 3):
        raise InputError(f"image {m} is {a.shape}, camera {cam.name} needs ({h}, {w}, 3)", field="images")
    return a


def bind_vertices(
    posed: np.ndarray,
    faces: np.ndarray,
    cameras: Sequence,
    *,
    images: Sequence[np.ndarray] | None = None,
    backgrounds: Sequence[np.ndarray | None] | None = None,
    masks: Sequence[np.ndarray] | None = None,
    weld: Weld | None = None,
    config: BindingConfig | None = None,
) -> Binding:
    """Bind the vertices of posed meshes to images (module docstring, conditions 1-5).

    Parameters
    ----------
    posed : (M, V, 3) posed vertices per image (the same pose repeated for the cameras of one frame),
        or (V, 3) for one pose seen by every camera.
    faces : (F, 3) triangles, counter-clockwise seen from outside.
    cameras : M cameras (``pipeline.camera.model.Camera``), image ``m`` seen by ``cameras[m]``.
    images : M RGB images ``(H, W, 3)`` (uint8 or float [0, 1]) for the registration-error check; any
        sequence (read one at a time, so a lazy one keeps memory low).
    backgrounds : M background images (clean plates or estimates) of the same sizes; ``None`` entries
        (or ``None``) skip the check for those images.
    masks : optional M observed silhouettes ``(H, W)`` bool: a vertex whose pixel is off the silhouette
        is unbound (the same check as condition 5 when the silhouettes are already known).
    weld : the welded topology (default: :func:`weld_vertices` of ``posed[0]``).
    config : :class:`BindingConfig`.

    Returns
    -------
    :class:`Binding`.
    """
    config = config or BindingConfig()
    cameras = list(cameras)
    M = len(cameras)
    if M == 0:
        raise InputError("no cameras given", field="cameras")
    p = np.asarray(posed, dtype=np.float64)
    if p.ndim == 2:
        p = np.broadcast_to(p, (M,) + p.shape)
    if p.ndim != 3 or p.shape[0] != M or p.shape[2] != 3:
        raise InputError(f"expected ({M}, V, 3) posed vertices, got {np.shape(posed)}", field="posed")
    f = np.asarray(faces, dtype=np.int64)
    weld = weld or weld_vertices(p[0], f)
    V = p.shape[1]
    normals, face_normals = welded_normals(p, weld)
    if images is not None and len(images) != M:
        raise InputError(f"expected {M} images (one per camera entry), got {len(images)}", field="images")
    bgs = list(backgrounds) if backgrounds is not None else [None] * M
    if len(bgs) != M:
        raise InputError(f"expected {M} backgrounds, got {len(bgs)}", field="backgrounds")

    valid = np.zeros((M, V), bool)
    weight = np.zeros((M, V))
    screen = np.zeros((M, V, 3))
    counts = {k: 0 for k in ("inside", "facing", "unoccluded", "not_silhouette", "registered")}
    gcentroid = np.zeros((weld.n_groups, 3))
    for m, cam in enumerate(cameras):
        w, h = cam.size
        image = _image(images, m, cam) if images is not None else None
        sv = project_vertices(p[m], [cam])[0]  # (V, 3)
        screen[m] = sv
        x, y, z = sv[:, 0], sv[:, 1], sv[:, 2]
        inside = (z > 0) & (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)
        # condition 2: <N, V> with V towards the camera centre
        view = cam.center[None] - p[m]
        view /= np.maximum(np.linalg.norm(view, axis=1, keepdims=True), 1e-12)
        cos = np.einsum("ij,ij->i", normals[m], view)
        facing = cos > config.min_cos
        # condition 3: z-buffer of the whole mesh
        depth = render_depth(sv, f, (w, h))
        px = np.rint(x).clip(0, w - 1).astype(np.int64)
        py = np.rint(y).clip(0, h - 1).astype(np.int64)
        unoccluded = z <= depth[py, px] + config.depth_tolerance
        ok = inside & facing & unoccluded
        counts["inside"] += int(inside.sum())
        counts["facing"] += int((inside & facing).sum())
        counts["unoccluded"] += int(ok.sum())
        # condition 4: a fan triangle faces away -> silhouette vertex
        if config.silhouette_vertices:
            gcentroid[weld.group] = p[m]
            cen = gcentroid[weld.faces].mean(axis=1)  # (F, 3)
            away = np.einsum("ij,ij->i", face_normals[m], cam.center[None] - cen) <= 0
            gsil = np.zeros(weld.n_groups, bool)
            for k in range(3):
                gsil[weld.faces[away, k]] = True
            ok &= ~gsil[weld.group]
        counts["not_silhouette"] += int(ok.sum())
        # condition 5: registration-error check against the background colour
        if image is not None and bgs[m] is not None and config.background_threshold > 0 and ok.any():
            from pipeline.observe.colour import delta_e_ciede2000, rgb_to_lab

            fimg = filtered_image(image, config.median_ksize)
            fbg = filtered_image(bgs[m], config.median_ksize)
            idx = np.flatnonzero(ok)
            a = rgb_to_lab(sample_bilinear(fimg, x[idx], y[idx]), np.float64)
            b = rgb_to_lab(sample_bilinear(fbg, x[idx], y[idx]), np.float64)
            ok[idx[delta_e_ciede2000(a, b) < config.background_threshold]] = False
        if masks is not None:
            mk = np.asarray(masks[m], dtype=bool)
            if mk.shape != (h, w):
                raise InputError(f"mask {m} is {mk.shape}, camera {cam.name} needs ({h}, {w})", field="masks")
            ok &= mk[py, px]
        counts["registered"] += int(ok.sum())
        valid[m] = ok
        weight[m] = np.where(ok, cos, 0.0)
    log.debug("binding counts over %d images: %s", M, counts)
    return Binding(valid, weight, screen, normals, counts)
