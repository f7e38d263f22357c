"""Batched image likelihoods ``E(poses (N, D)) -> (N,)`` over the views of one frame (thesis 6-7).

Each likelihood owns the observations of one frame (:class:`FrameObservations`: per view the
silhouette, its distance maps, the CIELab image and the background) and a :class:`Scene` that turns
poses into screen-space vertices of the body mesh for every view. Energies are averaged over views;
lower is better. Cheap measures (silhouette XOR, distance-map sums, L2 in Lab) use the fused
render-and-score kernels of :mod:`pipeline.render.fused` (no image is written); the others render
model images (:func:`pipeline.render.raster.render_colour`) and restrict the expensive part to a
support region or a pixel sample set (DESIGN.md section 10).

Layer awareness: :meth:`Likelihood.set_layer` moves the relaxation width (6.1), the gradual-sampling
sets and blur (6.4) and the compressive sparsity (7.3) to annealing layer ``m``.

Energies (per view ``v``, then the mean over views):

- ``silhouette``  :class:`SilhouetteXOR`: ``|x xor y| / |y|`` (model ``x``, observation ``y``);
- ``relaxed``     :class:`RelaxedSilhouette`: eq. 6.1.1, ``1/Nv sum_{p in x} D_s(p) +
  alpha D_c(rel(y, m), x)`` (see :func:`pipeline.observe.distance.relaxed_silhouette_energy`);
- ``colour``      :class:`ColourLab`: mean squared Lab difference between the model drawn over the
  background and the observed image (the L2-in-Lab baseline, 6.2.1);
- ``ciede2000`` / ``cie94`` :class:`ColourDeltaE`: mean colour difference at sampled pixels;
- ``mi``          :class:`MutualInformationLikelihood`: eq. 6.3.2 on the support pixels;
- ``gradual``     :class:`GradualSampling`: silhouette XOR (optionally + colour) on the gradual
  sample sets (Alg. 12);
- ``compressive`` :class:`CompressiveLikelihood`: eq. 7.3.4 with the multilevel schedule 7.3.6;
- :class:`WeightedSum`: ``sum_i w_i E_i``, sharing one scene;
- :class:`ReweightedBest`: a cheap energy for all poses, a costly one for the ``k`` best.

A likelihood is wired to the renderer through :class:`Scene`: a callable ``vertices(poses) ->
(N, V, 3)`` (FK + skinning of the body mesh), the cameras, the faces and per-vertex Lab colours.
Any other renderer fits by subclassing :class:`Scene` (``screen``, ``silhouettes``,
``colour_images``).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numba as nb
import numpy as np

from pipeline.errors import InputError
from pipeline.observe import compressive as cs
from pipeline.observe.colour import ciede2000_mean_fast, delta_e, rgb_to_lab_fast
from pipeline.observe.distance import RelaxationSchedule, outside_distance, relax
from pipeline.observe.gradual import GradualConfig, GradualSampler, blur
from pipeline.observe.mi import MIConfig, mi_energy
from pipeline.observe.silhouette import BackgroundConfig, clean_mask, foreground_lab, smooth_silhouette
from pipeline.validate import as_rng

log = logging.getLogger(__name__)

_SENTINEL_L = -1000.0  # background L of model renders: marks uncovered pixels


# ------------------------------------------------------------------------------------------------
# observations and scene
# ------------------------------------------------------------------------------------------------


@dataclass
class FrameObservations:
    """The observations of one frame, stacked over ``Vw`` views.

    Attributes
    ----------
    masks : (Vw, H, W) bool observed silhouettes.
    lab : (Vw, H, W, 3) float32 observed images in CIELab, or ``None`` (silhouette-only).
    background_lab : (Vw, H, W, 3) float32 mean backgrounds in CIELab, or ``None``.
    distance_method : ``"edt"`` (exact, fast) or ``"fmm"`` for the outside distance maps.
    """

    masks: np.ndarray
    lab: np.ndarray | None = None
    background_lab: np.ndarray | None = None
    distance_method: str = "edt"
    _dist: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        m = np.asarray(self.masks)
        if m.ndim == 2:
            m = m[None]
        if m.ndim != 3:
            raise InputError(f"expected (Vw, H, W) masks, got {m.shape}", field="masks")
        self.masks = m.astype(bool)
        for name in ("lab", "background_lab"):
            a = getattr(self, name)
            if a is None:
                continue
            a = np.asarray(a, dtype=np.float32)
            if a.ndim == 3:
                a = a[None]
            if a.shape != self.masks.shape + (3,):
                raise InputError(f"expected {self.masks.shape + (3,)}, got {a.shape}", field=name)
            setattr(self, name, np.ascontiguousarray(a))

    @classmethod
    def from_images(cls, images: Sequence[np.ndarray], backgrounds: Sequence[np.ndarray],
                    config: BackgroundConfig | None = None, smooth_radius: float = 2.0,
                    distance_method: str = "edt") -> FrameObservations:
        """Observations from camera images and clean plates (or temporal medians), one per view.

        ``images``, ``backgrounds``: per view ``(H, W, 3)`` sRGB (uint8 or float in [0, 1]). The
        silhouettes come from background subtraction in CIELab with the shadow tolerance, clean-up
        and the outward-then-inward smoothing (6.1); images and backgrounds are kept in Lab.
        """
        if len(images) != len(backgrounds) or not len(images):
            raise InputError(f"{len(images)} images but {len(backgrounds)} backgrounds", field="backgrounds")
        cfg = config or BackgroundConfig()
        labs = [rgb_to_lab_fast(np.asarray(im)) for im in images]
        bgs = [rgb_to_lab_fast(np.asarray(bg)) for bg in backgrounds]
        masks = []
        for v, (il, bl) in enumerate(zip(labs, bgs, strict=True)):
            if il.shape != bl.shape:
                raise InputError(f"view {v}: image {il.shape} and background {bl.shape} differ",
                                 field="backgrounds")
            m = clean_mask(foreground_lab(il, bl, cfg), cfg)
            masks.append(smooth_silhouette(m, smooth_radius) if smooth_radius > 0 else m)
        return cls(masks=np.stack(masks), lab=np.stack(labs), background_lab=np.stack(bgs),
                   distance_method=distance_method)

    @property
    def n_views(self) -> int:
        return int(self.masks.shape[0])

    @property
    def size(self) -> tuple[int, int]:
        """(width, height)."""
        return int(self.masks.shape[2]), int(self.masks.shape[1])

    @property
    def dist_out(self) -> np.ndarray:
        """(Vw, H, W) float32 outside distance of each observed silhouette (``D_s``), cached."""
        if self._dist is None:
            h, w = self.masks.shape[1:]
            diag = float(np.hypot(h, w))
            d = np.stack([outside_distance(m, self.distance_method) for m in self.masks])
            self._dist = np.where(np.isfinite(d), d, diag).astype(np.float32)
        return self._dist

    def require_colour(self, who: str) -> None:
        if self.lab is None or self.background_lab is None:
            raise InputError(f"{who} needs the observed Lab images and backgrounds", field="lab")

    def support(self, margin: float = 0.15) -> list[np.ndarray]:
        """Per view, flat indices of the observed silhouette's bounding box grown by ``margin``."""
        h, w = self.masks.shape[1:]
        out = []
        for m in self.masks:
            ys, xs = np.nonzero(m)
            if len(ys) == 0:
                out.append(np.arange(h * w))
                continue
            my, mx = int(margin * h), int(margin * w)
            y0, y1 = max(0, ys.min() - my), min(h, ys.max() + 1 + my)
            x0, x1 = max(0, xs.min() - mx), min(w, xs.max() + 1 + mx)
            yy, xx = np.mgrid[y0:y1, x0:x1]
            out.append((yy * w + xx).ravel().astype(np.int64))
        return out


class Scene:
    """Poses -> screen vertices of the body mesh in every view (the likelihoods' renderer callback).

    Parameters
    ----------
    vertices : callable ``(N, D) poses -> (N, V, 3)`` world vertices (metres), e.g. FK + skinning.
    cameras : sequence of Vw objects with ``project_with_depth(points) -> (pixels, depth)``
        (:class:`pipeline.camera.model.Camera`) and equal ``size``.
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
        sizes = {tuple(c.size) for c in self.cameras}
        if len(sizes) != 1:
            raise InputError(f"all views must have one image size, got {sorted(sizes)}", field="cameras")
        self.size = sizes.pop()
        self.faces = np.ascontiguousarray(np.asarray(faces, dtype=np.int32))
        self.colours = None if colours is None else np.asarray(colours, dtype=np.float64)
        self.cull_backfaces = cull_backfaces
        # distortion-free pinhole cameras project in a compiled loop; others through the camera
        self._pinhole = None
        if all(not getattr(c, "fisheye", False) and not np.any(getattr(c, "dist", np.zeros(5)))
               for c in self.cameras):
            self._pinhole = (np.stack([np.asarray(c.R, dtype=np.float64) for c in self.cameras]),
                             np.stack([np.asarray(c.t, dtype=np.float64) for c in self.cameras]),
                             np.stack([np.asarray(c.K, dtype=np.float64) for c in self.cameras]))

    @property
    def n_views(self) -> int:
        return len(self.cameras)

    def screen(self, poses: np.ndarray) -> np.ndarray:
        """``(N, D)`` poses -> ``(N, Vw, V, 3)`` screen vertices (pixel x, pixel y, depth)."""
        verts = np.asarray(self.vertices(poses), dtype=np.float64)
        if verts.ndim == 2:
            verts = verts[None]
        if self._pinhole is not None:
            out = np.empty((verts.shape[0], self.n_views, verts.shape[1], 3))
            _project_pinhole(np.ascontiguousarray(verts), *self._pinhole, out)
            return out
        return self.screen_reference(verts)

    def screen_reference(self, verts: np.ndarray) -> np.ndarray:
        """``(N, V, 3)`` world vertices -> screen vertices by each camera's own ``project_with_depth``."""
        out = np.empty((verts.shape[0], self.n_views, verts.shape[1], 3))
        for v, cam in enumerate(self.cameras):
            px, z = cam.project_with_depth(verts)
            out[:, v, :, :2] = px
            out[:, v, :, 2] = z
        return out

    def silhouettes(self, screen: np.ndarray) -> np.ndarray:
        """``(N, Vw, V, 3)`` -> ``(N, Vw, H, W)`` bool model silhouettes."""
        from pipeline.render.raster import render_silhouette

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
        from pipeline.render.raster import render_visibility

        if self.colours is None:
            raise InputError("the scene has no model colours", field="colours")
        n, vw = screen.shape[:2]
        w, _ = self.size
        cols = np.ascontiguousarray(self.colours, dtype=np.float64)
        out = [np.empty((n, len(pixels[v]), cols.shape[1])) for v in range(vw)]
        for a in range(0, n, chunk):
            sub = screen[a : a + chunk]
            face_img, _ = render_visibility(sub, self.faces, self.size, cull_backfaces=self.cull_backfaces,
                                            depth=False)
            for v in range(vw):
                fi = np.ascontiguousarray(face_img[:, v].reshape(len(sub), -1))
                bg = np.ascontiguousarray(backgrounds[v], dtype=np.float64)
                idx = np.ascontiguousarray(pixels[v], dtype=np.int64)
                _colours_at_pixels(fi, np.ascontiguousarray(sub[:, v]), self.faces, cols, idx, w, bg,
                                   out[v][a : a + chunk])
        return out

    def colour_images(self, screen: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(N, Vw, V, 3)`` -> Lab images ``(N, Vw, H, W, 3)`` float32 and coverage ``(N, Vw, H, W)``."""
        from pipeline.render.raster import render_colour

        if self.colours is None:
            raise InputError("the scene has no model colours", field="colours")
        img = render_colour(screen, self.faces, self.size, self.colours,
                            background=np.array([_SENTINEL_L, 0.0, 0.0]), cull_backfaces=self.cull_backfaces)
        return img, img[..., 0] > _SENTINEL_L / 2


@nb.njit(cache=True, parallel=True)
def _project_pinhole(verts, R, t, K, out):  # pragma: no cover - numba
    n, nv = verts.shape[0], verts.shape[1]
    for i in nb.prange(n):
        for c in range(R.shape[0]):
            for j in range(nv):
                x, y, z = verts[i, j, 0], verts[i, j, 1], verts[i, j, 2]
                cx = R[c, 0, 0] * x + R[c, 0, 1] * y + R[c, 0, 2] * z + t[c, 0]
                cy = R[c, 1, 0] * x + R[c, 1, 1] * y + R[c, 1, 2] * z + t[c, 1]
                cz = R[c, 2, 0] * x + R[c, 2, 1] * y + R[c, 2, 2] * z + t[c, 2]
                u = cx / cz
                v = cy / cz
                out[i, c, j, 0] = K[c, 0, 0] * u + K[c, 0, 1] * v + K[c, 0, 2]
                out[i, c, j, 1] = K[c, 1, 1] * v + K[c, 1, 2]
                out[i, c, j, 2] = cz


@nb.njit(cache=True, parallel=True)
def _colours_at_pixels(face_img, screen, faces, colours, pix, width, bg, out):  # pragma: no cover - numba
    """Perspective-correct vertex-colour interpolation at pixel centres ``pix`` of visible faces."""
    n = face_img.shape[0]
    c = colours.shape[1]
    for i in nb.prange(n):
        for s in range(pix.shape[0]):
            p = pix[s]
            f = face_img[i, p]
            if f < 0:
                for k in range(c):
                    out[i, s, k] = bg[s, k]
                continue
            px = float(p % width)
            py = float(p // width)
            i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
            # vertices snapped to the rasteriser's 1/256 pixel grid, as it interpolates
            x0 = np.floor(screen[i, i0, 0] * 256.0 + 0.5) / 256.0
            y0 = np.floor(screen[i, i0, 1] * 256.0 + 0.5) / 256.0
            x1 = np.floor(screen[i, i1, 0] * 256.0 + 0.5) / 256.0
            y1 = np.floor(screen[i, i1, 1] * 256.0 + 0.5) / 256.0
            x2 = np.floor(screen[i, i2, 0] * 256.0 + 0.5) / 256.0
            y2 = np.floor(screen[i, i2, 1] * 256.0 + 0.5) / 256.0
            z0, z1, z2 = screen[i, i0, 2], screen[i, i1, 2], screen[i, i2, 2]
            den = (y1 - y2) * (x0 - x2) + (x2 - x1) * (y0 - y2)
            if den == 0.0:
                w0 = w1 = 1.0 / 3.0
            else:
                w0 = ((y1 - y2) * (px - x2) + (x2 - x1) * (py - y2)) / den
                w1 = ((y2 - y0) * (px - x2) + (x0 - x2) * (py - y2)) / den
            w2 = 1.0 - w0 - w1
            q0, q1, q2 = w0 / z0, w1 / z1, w2 / z2
            qs = q0 + q1 + q2
            for k in range(c):
                out[i, s, k] = (q0 * colours[i0, k] + q1 * colours[i1, k] + q2 * colours[i2, k]) / qs


def _poses(poses: np.ndarray) -> np.ndarray:
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim == 1:
        p = p[None]
    if p.ndim != 2 or not np.all(np.isfinite(p)):
        raise InputError(f"expected finite (N, D) poses, got shape {p.shape}", field="poses")
    return p


# ------------------------------------------------------------------------------------------------
# likelihoods
# ------------------------------------------------------------------------------------------------


class Likelihood:
    """Base class: ``__call__(poses (N, D)) -> (N,)`` energies; ``set_layer(m)`` for the schedules.

    Subclasses implement :meth:`energy_from_screen` (``(N, Vw, V, 3)`` screen vertices -> ``(N,)``),
    so that :class:`WeightedSum` projects the mesh once for all its terms.
    """

    name = "likelihood"

    def __init__(self, obs: FrameObservations, scene: Scene) -> None:
        if scene.n_views != obs.n_views:
            raise InputError(f"scene has {scene.n_views} views, observations {obs.n_views}", field="scene")
        if tuple(scene.size) != obs.size:
            raise InputError(f"scene image size {scene.size} differs from observations {obs.size}",
                             field="scene")
        self.obs = obs
        self.scene = scene
        self.layer = 0

    def set_layer(self, layer: int) -> None:
        """Move the layer-dependent settings to annealing layer ``layer`` (0-based)."""
        self.layer = int(layer)

    def __call__(self, poses: np.ndarray) -> np.ndarray:
        return self.energy_from_screen(self.scene.screen(_poses(poses)))

    def energy_from_screen(self, screen: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError


class SilhouetteXOR(Likelihood):
    """``|x xor y| / |y|`` per view, fused (no image written); optional sample sets per view."""

    name = "silhouette"

    def __init__(self, obs: FrameObservations, scene: Scene, sample_sets: Sequence[np.ndarray] | None = None):
        super().__init__(obs, scene)
        self._target(sample_sets)

    def _target(self, sample_sets: Sequence[np.ndarray] | None) -> None:
        from pipeline.render.fused import silhouette_target

        self.target = silhouette_target(self.obs.masks, None, sample_sets)

    def energy_from_screen(self, screen: np.ndarray) -> np.ndarray:
        from pipeline.render.fused import fused_silhouette_scores

        r = fused_silhouette_scores(screen, self.scene.faces, target=self.target,
                                    cull_backfaces=self.scene.cull_backfaces)
        return np.mean(r["xor"] / np.maximum(r["obs_area"], 1), axis=1)


class RelaxedSilhouette(Likelihood):
    """Eq. 6.1.1 with the relaxation ``m`` following the annealing layer (fused distance-map sums).

    Maps summed over the model's pixels: ``D_s`` (outside distance of the observation) and
    ``rel(y, m)``; ``D_c = (sum rel - sum_{x} rel) / sum rel``.
    """

    name = "relaxed"

    def __init__(self, obs: FrameObservations, scene: Scene, alpha: float = 5.0,
                 schedule: RelaxationSchedule | None = None) -> None:
        super().__init__(obs, scene)
        self.alpha = float(alpha)
        self.schedule = schedule or RelaxationSchedule()
        self.set_layer(0)

    def set_layer(self, layer: int) -> None:
        from pipeline.render.fused import silhouette_target

        super().set_layer(layer)
        self.m = self.schedule.m(self.layer)
        d = self.obs.dist_out
        self.relaxed = np.stack([relax(mk, self.m, dk) for mk, dk in zip(self.obs.masks, d, strict=True)])
        self.target = silhouette_target(self.obs.masks, np.stack([d, self.relaxed], axis=1))
        self.rel_total = self.relaxed.reshape(self.obs.n_views, -1).sum(1).astype(np.float64)

    def energy_from_screen(self, screen: np.ndarray) -> np.ndarray:
        from pipeline.render.fused import fused_silhouette_scores

        r = fused_silhouette_scores(screen, self.scene.faces, target=self.target,
                                    cull_backfaces=self.scene.cull_backfaces)
        area = r["model_area"]
        w, h = self.obs.size
        term1 = np.where(area > 0, r["dist_sum"][..., 0] / np.maximum(area, 1), float(np.hypot(w, h)))
        rt = np.maximum(self.rel_total, 1e-12)[None]
        term2 = (rt - r["dist_sum"][..., 1]) / rt
        return np.mean(term1 + self.alpha * term2, axis=1)


class ColourLab(Likelihood):
    """L2 in Lab (6.2.1 baseline): mean over pixels of ``||I_model - I_obs||^2``, model over background."""

    name = "colour"

    def __init__(self, obs: FrameObservations, scene: Scene, sample_sets: Sequence[np.ndarray] | None = None):
        super().__init__(obs, scene)
        obs.require_colour("ColourLab")
        if scene.colours is None:
            raise InputError("ColourLab needs model colours (Lab) in the scene", field="colours")
        self._target(sample_sets)

    def _target(self, sample_sets: Sequence[np.ndarray] | None) -> None:
        from pipeline.render.fused import colour_target

        self.target = colour_target(self.obs.lab, self.obs.background_lab, sample_sets)

    def energy_from_screen(self, screen: np.ndarray) -> np.ndarray:
        from pipeline.render.fused import fused_colour_scores

        r = fused_colour_scores(screen, self.scene.faces, self.scene.colours, target=self.target,
                                cull_backfaces=self.scene.cull_backfaces)
        return np.mean(r["ssd"] / np.maximum(r["n_pixels"], 1), axis=1)


class _Synthesising(Likelihood):
    """Shared: model images over the mean background, evaluated at per-view pixel index sets."""

    def __init__(self, obs: FrameObservations, scene: Scene, n_samples: int | None = None,
                 margin: float = 0.15, rng: np.random.Generator | int | None = 0) -> None:
        super().__init__(obs, scene)
        obs.require_colour(type(self).__name__)
        if scene.colours is None:
            raise InputError(f"{type(self).__name__} needs model colours (Lab) in the scene", field="colours")
        g = as_rng(rng)
        self.pixels = []
        for idx in obs.support(margin):
            if n_samples is not None and n_samples < len(idx):
                idx = np.sort(g.choice(idx, size=n_samples, replace=False))
            self.pixels.append(idx)
        vw = obs.n_views
        self._obs_flat = obs.lab.reshape(vw, -1, 3)
        self._bg_flat = obs.background_lab.reshape(vw, -1, 3)

    def synthesised(self, screen: np.ndarray) -> list[np.ndarray]:
        """Per view ``(N, S_v, 3)`` Lab of the model over the background at the view's pixels."""
        bgs = [self._bg_flat[v][idx] for v, idx in enumerate(self.pixels)]
        return self.scene.colours_at(screen, self.pixels, bgs)

    def synthesised_reference(self, screen: np.ndarray) -> list[np.ndarray]:
        """:meth:`synthesised` from full colour renders (the slow, readable path)."""
        img, cov = self.scene.colour_images(screen)
        n, vw = img.shape[:2]
        out = []
        for v in range(vw):
            idx = self.pixels[v]
            m = img[:, v].reshape(n, -1, 3)[:, idx]
            c = cov[:, v].reshape(n, -1)[:, idx]
            out.append(np.where(c[..., None], m, self._bg_flat[v][idx][None]))
        return out


class ColourDeltaE(_Synthesising):
    """Mean CIEDE2000 (or CIE94) difference at ``n_samples`` sampled support pixels per view."""

    def __init__(self, obs: FrameObservations, scene: Scene, metric: str = "ciede2000",
                 n_samples: int | None = 2000, margin: float = 0.15,
                 rng: np.random.Generator | int | None = 0) -> None:
        super().__init__(obs, scene, n_samples, margin, rng)
        delta_e(np.zeros(3), np.zeros(3), metric)  # validates the name
        self.metric = metric
        self.name = metric

    def energy_from_screen(self, screen: np.ndarray) -> np.ndarray:
        syn = self.synthesised(screen)
        if self.metric == "ciede2000":
            e = [ciede2000_mean_fast(s, self._obs_flat[v][self.pixels[v]]) for v, s in enumerate(syn)]
        else:
            e = [delta_e(s, self._obs_flat[v][self.pixels[v]][None], self.metric).mean(1)
                 for v, s in enumerate(syn)]
        return np.mean(e, axis=0)


class MutualInformationLikelihood(_Synthesising):
    """Eq. 6.3.2, ``-(k_L MI_L + k_a MI_a + k_b MI_b)``, on the support (or sampled) pixels."""

    name = "mi"

    def __init__(self, obs: FrameObservations, scene: Scene, config: MIConfig | None = None,
                 n_samples: int | None = None, margin: float = 0.15,
                 rng: np.random.Generator | int | None = 0) -> None:
        super().__init__(obs, scene, n_samples, margin, rng)
        self.config = config or MIConfig()

    def energy_from_screen(self, screen: np.ndarray) -> np.ndarray:
        syn = self.synthesised(screen)
        e = []
        for v, s in enumerate(syn):
            o = self._obs_flat[v][self.pixels[v]]
            e.append(mi_energy(o[:, None, :], s[:, :, None, :], self.config))
        return np.mean(e, axis=0)


class GradualSampling(Likelihood):
    """Gradual sampling (6.4, Alg. 12): fused silhouette XOR (+ colour) on the sample sets.

    Per view ``E_v = |x xor y|_S / |y|_S + colour_weight * mean_S ||I_model - I_obs||^2 / 100^2``
    over the current sample set ``S`` (the colour term in units of a full-range lightness error).

    At each :meth:`set_layer` the block statistics are refreshed from XOR error images of up to
    ``n_stat`` of the poses evaluated last, the busiest blocks subdivide, and new sample sets are
    drawn around the projected body centroid; observations are blurred in the first layers.
    """

    name = "gradual"

    def __init__(self, obs: FrameObservations, scene: Scene, config: GradualConfig | None = None,
                 colour_weight: float = 0.0, n_stat: int = 16,
                 rng: np.random.Generator | int | None = 0) -> None:
        super().__init__(obs, scene)
        self.config = config or GradualConfig()
        self.colour_weight = float(colour_weight)
        if self.colour_weight:
            obs.require_colour("GradualSampling with colour")
        self.n_stat = int(n_stat)
        g = as_rng(rng)
        w, h = obs.size
        self.samplers = [GradualSampler(h, w, self.config, g) for _ in range(obs.n_views)]
        self._last_screen: np.ndarray | None = None
        self.set_layer(0)

    def _centroids(self) -> list[tuple[float, float] | None]:
        if self._last_screen is None:
            out = []
            for m in self.obs.masks:
                ys, xs = np.nonzero(m)
                out.append((float(xs.mean()), float(ys.mean())) if len(xs) else None)
            return out
        c = self._last_screen[..., :2].mean(axis=(0, 2))  # (Vw, 2): projected body centroid
        return [(float(x), float(y)) for x, y in c]

    def set_layer(self, layer: int) -> None:
        from pipeline.render.fused import colour_target, silhouette_target

        super().set_layer(layer)
        if self._last_screen is not None:
            sub = self._last_screen[: self.n_stat]
            model = self.scene.silhouettes(sub)  # (n, Vw, H, W)
            for v, s in enumerate(self.samplers):
                s.update(model[:, v] ^ self.obs.masks[v][None])
        cents = self._centroids()
        for s, c in zip(self.samplers, cents, strict=True):
            s.set_layer(self.layer, c)
        sets = [s.indices for s in self.samplers]
        sigma = self.config.blur_sigma(self.layer)
        masks = self.obs.masks
        if sigma > 0:
            masks = np.stack([blur(m.astype(np.float32), sigma) > 0.5 for m in masks])
        self.target = silhouette_target(masks, None, sets)
        if self.colour_weight:
            lab = self.obs.lab if sigma == 0 else np.stack([blur(im, sigma) for im in self.obs.lab])
            self.colour = colour_target(lab, self.obs.background_lab, sets)

    @property
    def fraction(self) -> float:
        """Mean share of the image's pixels in the current sample sets."""
        return float(np.mean([s.fraction for s in self.samplers]))

    def energy_from_screen(self, screen: np.ndarray) -> np.ndarray:
        from pipeline.render.fused import fused_colour_scores, fused_silhouette_scores

        self._last_screen = screen
        r = fused_silhouette_scores(screen, self.scene.faces, target=self.target,
                                    cull_backfaces=self.scene.cull_backfaces)
        e = r["xor"] / np.maximum(r["obs_area"], 1)
        if self.colour_weight:
            c = fused_colour_scores(screen, self.scene.faces, self.scene.colours, target=self.colour,
                                    cull_backfaces=self.scene.cull_backfaces)
            e = e + self.colour_weight * c["ssd"] / np.maximum(c["n_pixels"], 1) / 1e4
        return np.mean(e, axis=1)


class CompressiveLikelihood(_Synthesising):
    """Compressive evaluation (7.3): Haar coefficients of difference images, K-sparse, measured.

    Per view the observed difference image (``observed - background``, Lab ``L``) is transformed,
    K-sparsified and measured once per layer; each model image (model over the background) is
    treated the same and compared by eq. 7.3.4. ``K`` and ``M`` follow :class:`CompressiveSchedule`.
    ``measurement``: ``"auto"`` (QR'd Gaussian when small, else the random-sign DCT), ``"gaussian"``,
    ``"dct"`` or ``"sparse"`` (sparse JL, ``O(K s)`` per image: several times faster at 320x240).
    """

    name = "compressive"

    def __init__(self, obs: FrameObservations, scene: Scene, schedule: cs.CompressiveSchedule | None = None,
                 channel: str = "L", measurement: str = "auto",
                 rng: np.random.Generator | int | None = 0) -> None:
        super().__init__(obs, scene, None, margin=1.0, rng=rng)
        if measurement not in cs.MEASUREMENTS:
            raise InputError(f"unknown measurement {measurement!r}; choose one of {cs.MEASUREMENTS}",
                             field="measurement")
        self.measurement = measurement
        self.schedule = schedule or cs.CompressiveSchedule()
        self.channel = channel
        self.rng = as_rng(rng)
        w, h = obs.size
        d_obs = cs.difference_image(obs.lab, obs.background_lab, channel)  # (Vw, H, W)
        cs.difference_image(obs.lab[:1], obs.background_lab[:1], channel)  # validates the channel
        self._w_obs = cs.haar_coefficients(d_obs)  # (Vw, Nc)
        self.n_coeffs = int(self._w_obs.shape[-1])
        self.set_layer(0)

    def set_layer(self, layer: int) -> None:
        super().set_layer(layer)
        n = self.n_coeffs
        w, h = self.obs.size
        self.k = self.schedule.k(self.layer, n, w * h)
        self.m = self.schedule.m(self.layer, n, w * h)
        self.phi = cs.make_measurement(self.m, n, self.rng, kind=self.measurement)
        self._y_obs = self.phi(cs.k_sparse(self._w_obs, self.k))

    @property
    def fraction(self) -> float:
        """Measurements per pixel: ``M / (H W)`` (the share of the image's size that is compared)."""
        w, h = self.obs.size
        return self.m / (w * h)

    def energy_from_screen(self, screen: np.ndarray) -> np.ndarray:
        from pipeline.render.raster import render_colour

        n, vw = screen.shape[:2]
        ch = {"L": 0}.get(self.channel)
        out = np.empty((n, vw))
        chunk = max(1, 64 // vw)  # bounded memory: coefficient vectors are (chunk, Vw, Hp Wp)
        for a in range(0, n, chunk):
            sub = screen[a : a + chunk]
            if ch is not None:  # one channel is all the difference image needs
                img = render_colour(sub, self.scene.faces, self.scene.size,
                                    self.scene.colours[:, ch : ch + 1], background=np.array([_SENTINEL_L]),
                                    cull_backfaces=self.scene.cull_backfaces)
                cov = img[..., 0] > _SENTINEL_L / 2
                bg = self.obs.background_lab[None, ..., ch]
                d = np.where(cov, img[..., 0] - bg, np.float32(0.0))
            else:
                img, cov = self.scene.colour_images(sub)
                syn = np.where(cov[..., None], img, self.obs.background_lab[None])
                d = cs.difference_image(syn, self.obs.background_lab[None], self.channel)
            if isinstance(self.phi, cs.SparseSignMeasurement):  # never builds the dense coefficients
                y = self.phi.apply_pairs(*cs.haar_k_sparse_pairs(d, self.k))
            else:
                y = self.phi(cs.haar_k_sparse(d, self.k))  # (n, Vw, M)
            for v in range(vw):
                out[a : a + chunk, v] = cs.compressive_energy(self._y_obs[v], y[:, v])
        return out.mean(axis=1)


class WeightedSum(Likelihood):
    """``sum_i w_i E_i`` over likelihoods of one frame sharing one scene (projected once)."""

    name = "sum"

    def __init__(self, terms: Sequence[tuple[float, Likelihood]]) -> None:
        if not terms:
            raise InputError("need at least one term", field="terms")
        first = terms[0][1]
        for _, t in terms:
            if t.scene is not first.scene:
                raise InputError("all terms must share one Scene", field="terms")
        super().__init__(first.obs, first.scene)
        self.terms = [(float(w), t) for w, t in terms]

    def set_layer(self, layer: int) -> None:
        super().set_layer(layer)
        for _, t in self.terms:
            t.set_layer(layer)

    def energy_from_screen(self, screen: np.ndarray) -> np.ndarray:
        return sum(w * t.energy_from_screen(screen) for w, t in self.terms)


class ReweightedBest(Likelihood):
    """A cheap energy for every pose, an expensive one (e.g. CIEDE2000) only for the ``k`` best.

    ``E = E_cheap + w E_costly`` for the ``k`` poses with the lowest cheap energy; every other pose
    gets ``E_cheap + w max(E_costly of the k best)``, so the expensive term re-orders the best
    particles without favouring the ones it did not look at (DESIGN.md section 10).
    """

    name = "reweighted"

    def __init__(self, cheap: Likelihood, costly: Likelihood, k: int = 10, weight: float = 1.0) -> None:
        if costly.scene is not cheap.scene:
            raise InputError("both likelihoods must share one Scene", field="costly")
        if not (isinstance(k, int) and k >= 1):
            raise InputError(f"must be an int >= 1, got {k!r}", field="k")
        super().__init__(cheap.obs, cheap.scene)
        self.cheap, self.costly, self.k, self.weight = cheap, costly, k, float(weight)

    def set_layer(self, layer: int) -> None:
        super().set_layer(layer)
        self.cheap.set_layer(layer)
        self.costly.set_layer(layer)

    def energy_from_screen(self, screen: np.ndarray) -> np.ndarray:
        e = np.asarray(self.cheap.energy_from_screen(screen), dtype=np.float64)
        best = np.argsort(e, kind="stable")[: self.k]
        extra = np.asarray(self.costly.energy_from_screen(screen[best]), dtype=np.float64)
        out = e + self.weight * extra.max()
        out[best] = e[best] + self.weight * extra
        return out


LIKELIHOODS: dict[str, type[Likelihood]] = {
    "silhouette": SilhouetteXOR,
    "relaxed": RelaxedSilhouette,
    "colour": ColourLab,
    "ciede2000": ColourDeltaE,
    "mi": MutualInformationLikelihood,
    "gradual": GradualSampling,
    "compressive": CompressiveLikelihood,
}


def make_likelihood(name: str, obs: FrameObservations, scene: Scene, layers: int | None = None,
                    **kwargs: object) -> Likelihood:
    """Build a likelihood by name (one of :data:`LIKELIHOODS`).

    ``layers``: the number of annealing layers of the optimiser, when not the default 10; it sets
    the layer count of the relaxation, gradual-sampling and compressive schedules (unless the
    caller passes its own ``schedule`` / ``config``).
    """
    try:
        cls = LIKELIHOODS[name]
    except KeyError:
        raise InputError(f"unknown likelihood {name!r}; choose one of {sorted(LIKELIHOODS)}",
                         field="likelihood") from None
    if layers is not None:
        if not (isinstance(layers, int) and layers >= 1):
            raise InputError(f"must be an int >= 1, got {layers!r}", field="layers")
        if cls is RelaxedSilhouette and "schedule" not in kwargs:
            kwargs["schedule"] = RelaxationSchedule(layers=layers)
        elif cls is GradualSampling and "config" not in kwargs:
            kwargs["config"] = GradualConfig(layers=layers, blur_layers=min(3, max(layers - 1, 0)))
        elif cls is CompressiveLikelihood and "schedule" not in kwargs:
            kwargs["schedule"] = cs.CompressiveSchedule(layers=layers)
    return cls(obs, scene, **kwargs)  # type: ignore[arg-type]
