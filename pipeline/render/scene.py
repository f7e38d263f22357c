"""From world-space meshes to the rasteriser's screen space, and the likelihoods' renderer callback.

``project_vertices`` takes posed vertices ``(N, V, 3)`` (world frame, metres) and a sequence of
cameras and returns screen vertices ``(N, n_views, V, 3)``: pixel x, pixel y (OpenCV convention,
pixel centres at integers, y down) and camera-frame depth z. A camera is any object with

- ``K`` : (3, 3) intrinsic matrix (skew allowed),
- ``R`` : (3, 3) world-to-camera rotation, or a (3,) Rodrigues vector,
- ``t`` : (3,) translation, ``x_cam = R x_world + t`` (DESIGN.md section 3),
- ``dist`` (optional) : OpenCV distortion ``[k1, k2, p1, p2(, k3)]``,

which is what ``pipeline.camera.model.Camera`` provides (a camera with ``fisheye=True`` is projected
by its own ``project_with_depth``). The projection itself is
:func:`pipeline.camera.model.project_points`, the one implementation of the pipeline;
:class:`Projector` stacks the cameras once for repeated calls. Lens distortion is applied to the
*vertices* (the renderer then draws straight-edged triangles between the distorted vertices); the
body's triangles span a few pixels, so the curvature of their edges is far below a pixel.

:class:`Scene` is what a likelihood renders with: poses -> screen vertices of the body mesh in
every view, model silhouettes, colour images and colours at chosen pixels.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numba as nb
import numpy as np

from pipeline.camera.model import common_size, project_points, project_reference, rodrigues_to_matrix
from pipeline.core.errors import InputError
from pipeline.core.validate import as_array, check_trailing_shape
from pipeline.render.raster import render_colour, render_silhouette, visible_faces_at

__all__ = ["SENTINEL_L", "Projector", "Scene", "camera_arrays", "face_labels_from_vertex_labels",
           "flatten_views", "perspective_weights", "project_vertices"]

SENTINEL_L = -1000.0  # background L of the scene's model renders: marks uncovered pixels


def _rotation(R: object) -> np.ndarray:
    r = np.asarray(R, dtype=np.float64)
    if r.shape == (3, 3):
        return r
    if r.size == 3:  # Rodrigues vector
        return rodrigues_to_matrix(r)
    raise InputError(f"expected a (3, 3) matrix or (3,) Rodrigues vector, got {r.shape}", field="R")


def camera_arrays(cameras: Sequence[object]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Stack the cameras into ``K (C, 3, 3)``, ``R (C, 3, 3)``, ``t (C, 3)``, ``dist (C, 5)``."""
    Ks, Rs, ts, ds = [], [], [], []
    for i, cam in enumerate(cameras):
        try:
            K, R, t = cam.K, cam.R, cam.t  # type: ignore[attr-defined]
        except AttributeError:
            raise InputError("a camera needs K, R and t attributes", field=f"cameras[{i}]") from None
        Ks.append(as_array(K, f"cameras[{i}].K", shape=(3, 3)))
        Rs.append(_rotation(R))
        ts.append(as_array(t, f"cameras[{i}].t", dtype=np.float64).reshape(3))
        d = getattr(cam, "dist", None)
        d = np.zeros(5) if d is None else as_array(d, f"cameras[{i}].dist").reshape(-1)
        if d.size not in (4, 5) and d.size != 0:
            raise InputError(f"expected 4 or 5 distortion coefficients, got {d.size}",
                             field=f"cameras[{i}].dist")
        ds.append(np.concatenate([d, np.zeros(5 - d.size)]))
    if not Ks:
        raise InputError("no cameras given", field="cameras")
    return np.stack(Ks), np.stack(Rs), np.stack(ts), np.stack(ds)


class Projector:
    """The cameras stacked once, for projecting many vertex sets: ``projector(vertices)`` is
    :func:`project_vertices` ``(vertices, cameras)``.

    Parameters
    ----------
    cameras : sequence of n_views cameras (see module docstring).
    """

    def __init__(self, cameras: Sequence[object]) -> None:
        self.cameras = list(cameras)
        self.K, self.R, self.t, self.dist = camera_arrays(self.cameras)
        self.fisheye = [c for c, cam in enumerate(self.cameras) if getattr(cam, "fisheye", False)]

    def __call__(self, vertices: object) -> np.ndarray:
        """(N, V, 3) or (V, 3) world vertices -> (N, n_views, V, 3) (or (n_views, V, 3)) screen vertices."""
        pts = as_array(vertices, "vertices", dtype=np.float64)
        check_trailing_shape(pts, "vertices", (3,))
        single = pts.ndim == 2
        if single:
            pts = pts[None]
        if pts.ndim != 3:
            raise InputError(f"expected (N, V, 3), got {pts.shape}", field="vertices")
        out = project_points(pts, self.K, self.R, self.t, self.dist)
        for c in self.fisheye:
            px, depth = self.cameras[c].project_with_depth(pts)  # type: ignore[attr-defined]
            out[:, c, :, :2] = px
            out[:, c, :, 2] = depth
        return out[0] if single else out


def project_vertices(vertices: object, cameras: Sequence[object]) -> np.ndarray:
    """Project posed vertices into every camera.

    Parameters
    ----------
    vertices : (N, V, 3) or (V, 3) float, world frame, metres.
    cameras : sequence of n_views cameras (see module docstring).

    Returns
    -------
    (N, n_views, V, 3) float64 (or (n_views, V, 3) for (V, 3) input): pixel x, pixel y, camera z
    in metres. Points behind the camera keep their (negative) z, which the rasteriser culls.
    """
    return Projector(cameras)(vertices)


def flatten_views(screen: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(N, n_views, V, 3)`` -> ``(N * n_views, V, 3)`` and the view index ``(N * n_views,)`` of each row."""
    s = np.asarray(screen)
    if s.ndim != 4:
        raise InputError(f"expected (N, n_views, V, 3), got {s.shape}", field="screen")
    n, c = s.shape[:2]
    return s.reshape((n * c,) + s.shape[2:]), np.tile(np.arange(c, dtype=np.int32), n)


def face_labels_from_vertex_labels(faces: object, vertex_labels: object) -> np.ndarray:
    """Per-face part labels ``(F,) int32`` from per-vertex labels: the majority of the three corners,
    the first corner's label when all three differ."""
    f = np.asarray(faces)
    lab = np.asarray(vertex_labels)
    if lab.dtype.kind not in "iu" or lab.ndim != 1:
        raise InputError("expected (V,) integer labels", field="vertex_labels")
    c = lab[f]
    out = c[:, 0].copy()
    two = (c[:, 1] == c[:, 2]) & (c[:, 0] != c[:, 1])
    out[two] = c[two, 1]
    return out.astype(np.int32)


class Scene:
    """Poses -> screen vertices of the body mesh in every view (the likelihoods' renderer callback).

    Parameters
    ----------
    vertices : callable ``(N, D) poses -> (N, V, 3)`` world vertices (metres), e.g. FK + skinning.
    cameras : sequence of Vw cameras (:class:`pipeline.camera.model.Camera`) of equal ``size``,
        projected by :class:`Projector`.
    faces : (F, 3) int triangles, counter-clockwise seen from outside.
    colours : (V, 3) per-vertex model colours in CIELab (needed by the colour measures), or ``None``.
    cull_backfaces : draw front faces only (closed meshes).
    """

    def __init__(self, vertices: Callable[[np.ndarray], np.ndarray], cameras: Sequence, faces: np.ndarray,
                 colours: np.ndarray | None = None, cull_backfaces: bool = False) -> None:
        self.vertices = vertices
        self.cameras = list(cameras)
        if not self.cameras:
            raise InputError("need at least one camera", field="cameras")
        self.size = common_size(self.cameras)
        self.faces = np.ascontiguousarray(np.asarray(faces, dtype=np.int32))
        self.colours = None if colours is None else np.asarray(colours, dtype=np.float64)
        self.cull_backfaces = cull_backfaces
        self.projector = Projector(self.cameras)

    @property
    def n_views(self) -> int:
        return len(self.cameras)

    def screen(self, poses: np.ndarray) -> np.ndarray:
        """``(N, D)`` poses -> ``(N, Vw, V, 3)`` screen vertices (pixel x, pixel y, depth)."""
        verts = np.asarray(self.vertices(poses), dtype=np.float64)
        if verts.ndim == 2:
            verts = verts[None]
        return self.projector(verts)

    def screen_reference(self, verts: np.ndarray) -> np.ndarray:
        """``(N, V, 3)`` world vertices -> screen vertices, one point at a time by
        :func:`pipeline.camera.model.project_reference` (the slow, readable twin of :meth:`screen`)."""
        out = np.empty((verts.shape[0], self.n_views, verts.shape[1], 3))
        for v, cam in enumerate(self.cameras):
            R, t = np.asarray(cam.R, dtype=np.float64), np.asarray(cam.t, dtype=np.float64)
            for i, j in np.ndindex(*verts.shape[:2]):
                out[i, v, j, :2] = project_reference(cam, verts[i, j].tolist())
                out[i, v, j, 2] = R[2] @ verts[i, j] + t[2]
        return out

    def silhouettes(self, screen: np.ndarray) -> np.ndarray:
        """``(N, Vw, V, 3)`` -> ``(N, Vw, H, W)`` bool model silhouettes."""
        return render_silhouette(screen, self.faces, self.size, cull_backfaces=self.cull_backfaces) > 0

    def colours_at(self, screen: np.ndarray, pixels: Sequence[np.ndarray], backgrounds: Sequence[np.ndarray],
                   chunk: int = 32) -> list[np.ndarray]:
        """Model colours drawn over the backgrounds, only at each view's pixel set.

        Parameters
        ----------
        screen : (N, Vw, V, 3) screen vertices.
        pixels : per view, (S_v,) int64 flat pixel indices.
        backgrounds : per view, (S_v, 3) background colours at those pixels.

        Returns
        -------
        per view (N, S_v, 3) float64: z-buffer visibility (the rasteriser's, so coverage is exact),
        then perspective-correct interpolation of the vertex colours at the pixel centres -- no
        colour image is written. Vertices are snapped to the rasteriser's 1/256 pixel grid, so the
        colours equal those of :meth:`colour_images` to float32 rounding (tested).
        """
        if self.colours is None:
            raise InputError("the scene has no model colours", field="colours")
        n, vw = screen.shape[:2]
        w, _ = self.size
        cols = np.ascontiguousarray(self.colours, dtype=np.float64)
        out = [np.empty((n, len(pixels[v]), cols.shape[1])) for v in range(vw)]
        for a in range(0, n, chunk):
            sub = np.ascontiguousarray(screen[a : a + chunk])
            # the z-buffer at the sample pixels only (not whole images): the cost follows the samples
            seen = visible_faces_at(sub, self.faces, self.size, pixels, cull_backfaces=self.cull_backfaces)
            for v in range(vw):
                bg = np.ascontiguousarray(backgrounds[v], dtype=np.float64)
                idx = np.ascontiguousarray(pixels[v], dtype=np.int64)
                _colours_at_pixels(seen[v], np.ascontiguousarray(sub[:, v]), self.faces, cols, idx, w, bg,
                                   out[v][a : a + chunk])
        return out

    def colour_images(self, screen: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(N, Vw, V, 3)`` -> Lab images ``(N, Vw, H, W, 3)`` float32 and coverage ``(N, Vw, H, W)``."""
        if self.colours is None:
            raise InputError("the scene has no model colours", field="colours")
        img = render_colour(screen, self.faces, self.size, self.colours,
                            background=np.array([SENTINEL_L, 0.0, 0.0]), cull_backfaces=self.cull_backfaces)
        return img, img[..., 0] > SENTINEL_L / 2


@nb.njit(cache=True, inline="always")
def perspective_weights(sv, i0, i1, i2, px, py):  # pragma: no cover - numba
    """Perspective-correct corner weights ``(q0, q1, q2, qs)`` of triangle ``(i0, i1, i2)`` of one
    render's screen vertices ``sv (V, 3)`` at pixel centre ``(px, py)``: an attribute there is
    ``(q0 a0 + q1 a1 + q2 a2) / qs``. Vertices are snapped to the rasteriser's 1/256 pixel grid, as
    it interpolates."""
    x0 = np.floor(sv[i0, 0] * 256.0 + 0.5) / 256.0
    y0 = np.floor(sv[i0, 1] * 256.0 + 0.5) / 256.0
    x1 = np.floor(sv[i1, 0] * 256.0 + 0.5) / 256.0
    y1 = np.floor(sv[i1, 1] * 256.0 + 0.5) / 256.0
    x2 = np.floor(sv[i2, 0] * 256.0 + 0.5) / 256.0
    y2 = np.floor(sv[i2, 1] * 256.0 + 0.5) / 256.0
    z0, z1, z2 = sv[i0, 2], sv[i1, 2], sv[i2, 2]
    den = (y1 - y2) * (x0 - x2) + (x2 - x1) * (y0 - y2)
    if den == 0.0:
        w0 = w1 = 1.0 / 3.0
    else:
        w0 = ((y1 - y2) * (px - x2) + (x2 - x1) * (py - y2)) / den
        w1 = ((y2 - y0) * (px - x2) + (x0 - x2) * (py - y2)) / den
    w2 = 1.0 - w0 - w1
    q0, q1, q2 = w0 / z0, w1 / z1, w2 / z2
    return q0, q1, q2, q0 + q1 + q2


@nb.njit(cache=True, parallel=True)
def _colours_at_pixels(face_at, screen, faces, colours, pix, width, bg, out):  # pragma: no cover - numba
    """Perspective-correct vertex-colour interpolation at pixel centres ``pix`` of their visible faces
    ``face_at (n, S)`` (-1: the background ``bg``)."""
    n = face_at.shape[0]
    c = colours.shape[1]
    for i in nb.prange(n):
        for s in range(pix.shape[0]):
            p = pix[s]
            f = face_at[i, s]
            if f < 0:
                for k in range(c):
                    out[i, s, k] = bg[s, k]
                continue
            i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
            q0, q1, q2, qs = perspective_weights(screen[i], i0, i1, i2, float(p % width), float(p // width))
            for k in range(c):
                out[i, s, k] = (q0 * colours[i0, k] + q1 * colours[i1, k] + q2 * colours[i2, k]) / qs
