"""Batched image likelihoods ``E(poses (N, D)) -> (N,)`` over the views of one frame (thesis 6-7).

Each likelihood reads the observations of one frame
(:class:`~pipeline.observe.observations.FrameObservations`: per view the silhouette, its distance
maps, the CIELab image and the background) and renders through a
:class:`~pipeline.render.scene.Scene` that turns poses into screen-space vertices of the body mesh
for every view. Energies are averaged over views; lower is better. Cheap measures (silhouette XOR,
distance-map sums, L2 in Lab) use the fused render-and-score kernels of :mod:`pipeline.render.fused`
(no image is written); the others render model images (:func:`pipeline.render.raster.render_colour`)
and restrict the expensive part to a support region or a pixel sample set (DESIGN.md section 10).

Layer awareness: :meth:`Likelihood.set_layer` moves the relaxation width (6.1), the gradual-sampling
sets and blur (6.4) and the compressive sparsity (7.3) to annealing layer ``m``.

Energies (per view ``v``, then the mean over views), by their names in :data:`LIKELIHOODS` (the
names of ``mocap track --likelihood``):

- ``silhouette``  :class:`RelaxedSilhouette`: eq. 6.1.1, ``1/Nv sum_{p in x} D_s(p) +
  alpha D_c(rel(y, m), x)`` (see :func:`pipeline.observe.distance.relaxed_silhouette_energy`);
- ``xor``         :class:`SilhouetteXOR`: ``|x xor y| / |y|`` (model ``x``, observation ``y``);
- ``colour``      :class:`ColourLab`: mean squared Lab difference between the model drawn over the
  background and the observed image (the L2-in-Lab baseline, 6.2.1);
- ``ciede2000``   :class:`ColourDeltaE`: mean colour difference at sampled pixels (or CIE94);
- ``mi``          :class:`MutualInformationLikelihood`: eq. 6.3.2 on the support pixels;
- ``gradual``     :class:`GradualSampling`: silhouette XOR (optionally + colour) on the gradual
  sample sets (Alg. 12);
- ``compressive`` :class:`CompressiveLikelihood`: eq. 7.3.4 with the multilevel schedule 7.3.6;
- ``compressive_single``: the same, single level (``K`` and ``M`` fixed, :func:`compressive.single_level`);
- ``cie94``       :class:`ColourDeltaE` with the CIE94 difference instead of CIEDE2000;
- ``keypoints``   :class:`KeypointReprojection`: robust (Geman-McClure), visibility-weighted
  reprojection error of the model's landmark points against the observed 2D landmarks (#15);
- :class:`WeightedSum`: ``sum_i w_i E_i``, sharing one scene;
- :class:`ReweightedBest`: a cheap energy for all poses, a costly one for the ``k`` best.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.core.errors import InputError
from pipeline.core.validate import as_rng
from pipeline.observe import compressive as cs
from pipeline.observe.colour import delta_e
from pipeline.observe.colour_samples import ciede2000_at_samples, colour_samples
from pipeline.observe.distance import RelaxationSchedule, relax
from pipeline.observe.gradual import GradualConfig, GradualSampler, blur
from pipeline.observe.landmark_model import MODEL_INDICES, default_offsets, model_points
from pipeline.observe.mi import MIConfig, mi_energy, mi_energy_from_joints, mi_joint_at_faces, mi_samples
from pipeline.observe.observations import FrameObservations
from pipeline.render.fused import (
    colour_target,
    fused_colour_scores,
    fused_silhouette_scores,
    silhouette_target,
)
from pipeline.render.raster import faces_at_samples, gather_columns, render_colour, subset_columns
from pipeline.render.scene import SENTINEL_L, Scene

log = logging.getLogger(__name__)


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
    uses_screen = True  # False: the energy needs only the poses (no projected mesh)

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
        p = _poses(poses)
        return self.energy_of(p, self.scene.screen(p) if self.uses_screen else None)

    def energy_of(self, poses: np.ndarray, screen: np.ndarray | None) -> np.ndarray:
        """Energies of ``poses`` (N, D) whose projected mesh is ``screen`` (None if not needed)."""
        return self.energy_from_screen(screen)

    def energy_from_screen(self, screen: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError


class SilhouetteXOR(Likelihood):
    """``|x xor y| / |y|`` per view, fused (no image written); optional sample sets per view."""

    name = "xor"

    def __init__(self, obs: FrameObservations, scene: Scene, sample_sets: Sequence[np.ndarray] | None = None):
        super().__init__(obs, scene)
        self._target(sample_sets)

    def _target(self, sample_sets: Sequence[np.ndarray] | None) -> None:
        self.target = silhouette_target(self.obs.masks, None, sample_sets)

    def energy_from_screen(self, screen: np.ndarray) -> np.ndarray:
        r = fused_silhouette_scores(screen, self.scene.faces, target=self.target,
                                    cull_backfaces=self.scene.cull_backfaces)
        return self.energy_from_scores(r)

    def energy_from_scores(self, r: dict[str, np.ndarray]) -> np.ndarray:
        """The energies from :func:`fused_silhouette_scores` of ``self.target`` (a shared pass)."""
        return np.mean(r["xor"] / np.maximum(r["obs_area"], 1), axis=1)


class RelaxedSilhouette(Likelihood):
    """Eq. 6.1.1 with the relaxation ``m`` following the annealing layer (fused distance-map sums).

    Maps summed over the model's pixels: ``D_s`` (outside distance of the observation) and
    ``rel(y, m)``; ``D_c = (sum rel - sum_{x} rel) / sum rel``.
    """

    name = "silhouette"

    def __init__(self, obs: FrameObservations, scene: Scene, alpha: float = 5.0,
                 schedule: RelaxationSchedule | None = None) -> None:
        super().__init__(obs, scene)
        self.alpha = float(alpha)
        self.schedule = schedule or RelaxationSchedule()
        self.set_layer(0)

    def set_layer(self, layer: int) -> None:
        super().set_layer(layer)
        self.m = self.schedule.m(self.layer)
        d = self.obs.dist_out
        self.relaxed = np.stack([relax(mk, self.m, dk) for mk, dk in zip(self.obs.masks, d, strict=True)])
        self.target = silhouette_target(self.obs.masks, np.stack([d, self.relaxed], axis=1))
        self.rel_total = self.relaxed.reshape(self.obs.n_views, -1).sum(1).astype(np.float64)

    def energy_from_screen(self, screen: np.ndarray) -> np.ndarray:
        r = fused_silhouette_scores(screen, self.scene.faces, target=self.target,
                                    cull_backfaces=self.scene.cull_backfaces)
        return self.energy_from_scores(r)

    def energy_from_scores(self, r: dict[str, np.ndarray]) -> np.ndarray:
        """The energies from :func:`fused_silhouette_scores` of ``self.target`` (a shared pass)."""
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
        self.target = colour_target(self.obs.lab, self.obs.background_lab, sample_sets)

    def energy_from_screen(self, screen: np.ndarray) -> np.ndarray:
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
    """Mean CIEDE2000 (or CIE94) difference at ``n_samples`` sampled support pixels per view.

    CIEDE2000 runs compiled from the visible faces at the samples
    (:func:`pipeline.observe.colour_samples.ciede2000_at_samples`); in a :class:`WeightedSum` with a
    silhouette term the visibility comes from that term's raster pass (:meth:`energy_from_faces`).
    """

    def __init__(self, obs: FrameObservations, scene: Scene, metric: str = "ciede2000",
                 n_samples: int | None = 2000, margin: float = 0.15,
                 rng: np.random.Generator | int | None = 0) -> None:
        super().__init__(obs, scene, n_samples, margin, rng)
        delta_e(np.zeros(3), np.zeros(3), metric)  # validates the name
        self.metric = metric
        self.name = metric
        # the observation at the samples and CIEDE2000(background, observed), once per frame
        self.samples = colour_samples(self._obs_flat, self._bg_flat, self.pixels, obs.size) \
            if metric == "ciede2000" else None

    def energy_from_screen(self, screen: np.ndarray) -> np.ndarray:
        if self.samples is not None:
            fa = faces_at_samples(screen, self.scene.faces, self.samples.rows,
                                  cull_backfaces=self.scene.cull_backfaces)
            return self.energy_from_faces(screen, fa)
        syn = self.synthesised(screen)
        e = [delta_e(s, self._obs_flat[v][self.pixels[v]][None], self.metric).mean(1)
             for v, s in enumerate(syn)]
        return np.mean(e, axis=0)

    def energy_from_faces(self, screen: np.ndarray, face_at: np.ndarray) -> np.ndarray:
        """CIEDE2000 energies from the visible faces ``(N, Vw, S_max)`` at ``self.samples.rows``."""
        e = ciede2000_at_samples(face_at, screen, self.scene.faces, self.scene.colours, self.samples)
        return np.mean(np.ascontiguousarray(e.T), axis=0)  # the views' means, in view order


class MutualInformationLikelihood(_Synthesising):
    """Eq. 6.3.2, ``-(k_L MI_L + k_a MI_a + k_b MI_b)``, on the support (or sampled) pixels, plus the
    frame's constant ``sum_c k_c MI_c(obs, obs)`` (per view, then the views' mean).

    Deviation from the thesis, a constant per frame: the energy is the information the synthesised
    image lacks against a perfect one (``MI(x, x)`` is the largest ``MI(x, .)``, the observation's
    smoothed entropy), so it is >= 0 and 0 for a perfect synthesis, like every other term. The poses
    of a frame are ranked and weighted the same (CMA-ES ranks; annealing weights are normalised), but
    the tracker's drift test compares a frame's energy with a multiple of the pass's median, which
    only means something for energies >= 0: with eq. 6.3.2 as printed the sum silhouette + CIEDE2000
    + MI is negative, every frame passed ``E > 1.3 median`` and was searched again (10000
    evaluations a frame instead of 2000, walk_A). The anchor's choice, which compares frames, also
    compares what each frame's fit lacks rather than entropies that differ between frames.
    """

    name = "mi"

    def __init__(self, obs: FrameObservations, scene: Scene, config: MIConfig | None = None,
                 n_samples: int | None = None, margin: float = 0.15,
                 rng: np.random.Generator | int | None = 0) -> None:
        super().__init__(obs, scene, n_samples, margin, rng)
        self.config = config or MIConfig()
        # the observation binned once per frame (pipeline.observe.mi, "Fast path")
        self.samples = mi_samples(self._obs_flat, self._bg_flat, self.pixels, obs.size, self.config)
        # per view sum_c k_c MI_c(obs, obs), the energy's floor moved to 0
        self.offset = -mi_energy_from_joints(self.samples.obs_joint, self.config)  # (Vw,)

    def energy_from_screen(self, screen: np.ndarray) -> np.ndarray:
        fa = faces_at_samples(screen, self.scene.faces, self.samples.rows,
                              cull_backfaces=self.scene.cull_backfaces)
        return self.energy_from_faces(screen, fa)

    def energy_from_faces(self, screen: np.ndarray, face_at: np.ndarray) -> np.ndarray:
        """MI energies from the visible faces ``(N, Vw, S_max)`` at ``self.samples.rows``."""
        joints = mi_joint_at_faces(face_at, screen, self.scene.faces, self.scene.colours, self.samples)
        return (self.offset + mi_energy_from_joints(joints, self.config)).mean(axis=1)

    def energy_reference(self, screen: np.ndarray) -> np.ndarray:
        """The same energies from the synthesised pixels and :func:`mi_energy` (the readable path)."""
        syn = self.synthesised(screen)
        e = []
        for v, s in enumerate(syn):
            o = self._obs_flat[v][self.pixels[v]]
            e.append(self.offset[v] + mi_energy(o[:, None, :], s[:, :, None, :], self.config))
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
    ``measurement``: ``"sparse"`` (the default: sparse JL, evaluated by the fused kernel
    :func:`~pipeline.observe.compressive.fused_sparse_energy`, ~5x faster at 320x240 than the DCT
    and as faithful to the exact coefficient distance: the figures are in
    :mod:`pipeline.observe.compressive`), ``"dct"`` (random-sign DCT), ``"gaussian"`` (QR'd, small
    images only) or ``"auto"`` (Gaussian when small, else the DCT).
    """

    name = "compressive"

    def __init__(self, obs: FrameObservations, scene: Scene, schedule: cs.CompressiveSchedule | None = None,
                 channel: str = "L", measurement: str = "sparse",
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
        # Lab's L: the difference image needs only that channel rendered (else full colour renders)
        self._ch = {"L": 0}.get(channel)
        self._bg_channel = (None if self._ch is None else
                            np.ascontiguousarray(obs.background_lab[..., self._ch], dtype=np.float32))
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
        n, vw = screen.shape[:2]
        ch = self._ch
        fused = isinstance(self.phi, cs.SparseSignMeasurement)
        out = np.empty((n, vw))
        # bounded memory: the unfused paths hold (chunk, Vw, Hp Wp) coefficient vectors, the fused
        # one only the chunk's rendered images
        chunk = max(1, (256 if fused else 64) // vw)
        for a in range(0, n, chunk):
            sub = screen[a : a + chunk]
            if ch is not None:  # one channel is all the difference image needs
                img = render_colour(sub, self.scene.faces, self.scene.size,
                                    self.scene.colours[:, ch : ch + 1], background=np.array([SENTINEL_L]),
                                    cull_backfaces=self.scene.cull_backfaces)[..., 0]
                if fused:  # the difference against the background is taken inside the kernel
                    out[a : a + chunk] = cs.fused_sparse_energy(img, self.k, self.phi, self._y_obs,
                                                                background=self._bg_channel,
                                                                cover=SENTINEL_L / 2)
                    continue
                cov = img > SENTINEL_L / 2
                d = np.where(cov, img - self._bg_channel[None], np.float32(0.0))
            else:
                img, cov = self.scene.colour_images(sub)
                syn = np.where(cov[..., None], img, self.obs.background_lab[None])
                d = cs.difference_image(syn, self.obs.background_lab[None], self.channel)
                if fused:
                    out[a : a + chunk] = cs.fused_sparse_energy(d, self.k, self.phi, self._y_obs)
                    continue
            y = self.phi(cs.haar_k_sparse(d, self.k))  # (n, Vw, M)
            for v in range(vw):
                out[a : a + chunk, v] = cs.compressive_energy(self._y_obs[v], y[:, v])
        return out.mean(axis=1)


def landmark_targets(xy: np.ndarray, visibility: np.ndarray,
                     min_visibility: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """The observed landmarks the model's points are compared with: ``xy (Vw, 33, 2)`` and
    ``visibility (Vw, 33)`` -> ``(Vw, L, 2)`` pixels and ``(Vw, L)`` weights (0: not used)."""
    observed = np.asarray(xy, dtype=np.float64)[:, MODEL_INDICES]
    vis = np.asarray(visibility, dtype=np.float64)[:, MODEL_INDICES]
    w = np.where(np.isfinite(observed).all(-1), vis, 0.0)
    return observed, np.where(w >= min_visibility, w, 0.0)


def landmark_pixel_errors(poses: np.ndarray, observed: np.ndarray, weights: np.ndarray, cameras: Sequence,
                          skeleton, offsets: np.ndarray) -> np.ndarray:
    """(N, Vw, L) full-resolution pixel distances of the model's landmark points from ``observed``
    (:func:`landmark_targets`), NaN where a landmark is not used or behind the camera. Needs no image:
    the tracker's report computes it for every frame without observing the frames again."""
    pts = model_points(_poses(poses), skeleton, offsets)  # (N, L, 3)
    # a few points per view: the camera's numpy steps (world -> camera -> pixels); the parallel
    # kernel of project_points costs more in thread start-up than in work here (14 ms a call)
    out = []
    for v, cam in enumerate(cameras):
        local = cam.world_to_camera(pts)  # (N, L, 3)
        px, depth = cam.camera_points_to_pixels(local), local[..., 2]
        e = np.linalg.norm(px - np.nan_to_num(observed[v])[None], axis=-1)
        e[(depth <= 0) | ~np.isfinite(e)] = np.nan
        out.append(e)
    err = np.stack(out, axis=1)  # (N, Vw, L)
    err[:, weights <= 0] = np.nan
    return err


class KeypointReprojection(Likelihood):
    """Robust reprojection error of the model's landmark points against observed 2D landmarks.

    Per view ``v`` with visible landmarks ``l`` (visibility ``w_vl``, observed pixel ``u_vl`` at
    the camera's full resolution) and model point ``X_l(theta)`` (:func:`model_points`)::

        r_vl = || pi_v(X_l(theta)) - u_vl || / (sigma d_v)          d_v: the image diagonal
        E_v  = sum_l w_vl rho(r_vl) / sum_l w_vl,   rho(r) = r^2 / (1 + r^2)   (Geman-McClure)

    and ``E`` the mean over the views that see any landmark (0 if none does). ``rho`` is bounded by
    1, so a landmark on the wrong person or limb costs at most as much as one missed entirely: with
    ``sigma = 0.02`` (38 px at 1080x1920) a model 10 px off costs 0.07 per landmark, 100 px 0.87.
    Batched over poses (forward kinematics) and landmarks; no rendering.
    ``set_layer`` narrows ``sigma`` from ``sigma_wide`` to ``sigma`` over the first layers, like the
    silhouette relaxation (6.1).

    Parameters
    ----------
    obs, scene : as every likelihood (the scene only for its views; nothing is rendered).
    xy : (Vw, 33, 2) observed pixels (full resolution), NaN where unseen.
    visibility : (Vw, 33) in [0, 1].
    cameras : the Vw full-resolution cameras the pixels belong to.
    skeleton : the body's skeleton; offsets : (L, 3) the model points in their joints' frames
        (:func:`pipeline.observe.landmark_model.fit_offsets`; default :func:`default_offsets`).
    """

    name = "keypoints"
    uses_screen = False

    def __init__(self, obs: FrameObservations, scene: Scene, *, xy: np.ndarray, visibility: np.ndarray,
                 cameras: Sequence, skeleton, offsets: np.ndarray | None = None, sigma: float = 0.02,
                 sigma_wide: float = 0.06, wide_layers: int = 3, min_visibility: float = 0.3) -> None:
        super().__init__(obs, scene)
        xy = np.asarray(xy, dtype=np.float64)
        vis = np.asarray(visibility, dtype=np.float64)
        if xy.shape != (obs.n_views, 33, 2) or vis.shape != (obs.n_views, 33):
            raise InputError(f"keypoints of shape {xy.shape} / {vis.shape} for {obs.n_views} views",
                             field="keypoints")
        if len(cameras) != obs.n_views:
            raise InputError(f"{len(cameras)} cameras for {obs.n_views} views", field="cameras")
        self.skeleton = skeleton
        self.offsets = default_offsets(skeleton) if offsets is None else np.asarray(offsets, dtype=np.float64)
        self.cameras = list(cameras)
        self.observed, self.weights = landmark_targets(xy, vis, min_visibility)  # (Vw, L, 2), (Vw, L)
        self.scale = np.array([float(np.hypot(*c.size)) for c in cameras])  # (Vw,) diagonals
        self.sigma, self.sigma_wide, self.wide_layers = float(sigma), float(sigma_wide), int(wide_layers)
        self.set_layer(0)

    def set_layer(self, layer: int) -> None:
        super().set_layer(layer)
        a = min(1.0, self.layer / max(self.wide_layers, 1))
        self.sigma_now = self.sigma_wide * (1.0 - a) + self.sigma * a

    @property
    def n_seen(self) -> int:
        """Landmark observations with weight (over all views)."""
        return int((self.weights > 0).sum())

    def pixel_errors(self, poses: np.ndarray) -> np.ndarray:
        """(N, Vw, L) distances in full-resolution pixels, NaN where a landmark is not used."""
        return landmark_pixel_errors(poses, self.observed, self.weights, self.cameras, self.skeleton,
                                     self.offsets)  # fmt: skip

    def energy_of(self, poses: np.ndarray, screen: np.ndarray | None) -> np.ndarray:
        err = self.pixel_errors(poses)  # (N, Vw, L)
        r2 = (err / (self.sigma_now * self.scale[None, :, None])) ** 2
        rho = np.where(np.isnan(r2), 1.0, r2 / (1.0 + r2))  # behind the camera: the bound
        w = self.weights[None]
        total = w.sum(-1)  # (1, Vw)
        per_view = (w * rho).sum(-1) / np.maximum(total, 1e-12)
        used = total > 0
        if not used.any():
            return np.zeros(len(err))
        return per_view[:, used[0]].mean(axis=1)

    def energy_from_screen(self, screen: np.ndarray) -> np.ndarray:
        raise InputError("the keypoint energy needs the poses, not only the projected mesh",
                         field="keypoints")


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
        self.uses_screen = any(t.uses_screen for _, t in self.terms)
        # a silhouette term and the terms that read the z-buffer at sample pixels (CIEDE2000, MI)
        # share one raster pass: the silhouette kernel also keeps the visible face at the largest
        # term's samples, and a term whose samples are a subset of those reads its columns (one
        # triangle setup for all; the same energies)
        sil = [i for i, (_, t) in enumerate(self.terms) if isinstance(t, (RelaxedSilhouette, SilhouetteXOR))]
        faced = [i for i, (_, t) in enumerate(self.terms)
                 if isinstance(t, (ColourDeltaE, MutualInformationLikelihood)) and t.samples is not None]
        self.shared_pass: tuple[int, object, list[tuple[int, list[np.ndarray] | None]]] | None = None
        if sil and faced:
            big = max(faced, key=lambda i: int(self.terms[i][1].samples.rows.counts.sum()))
            rows = self.terms[big][1].samples.rows
            readers: list[tuple[int, list[np.ndarray] | None]] = []
            for i in faced:
                cols = None if i == big else subset_columns(rows, self.terms[i][1].samples.rows)
                if i == big or cols is not None:
                    readers.append((i, cols))
            self.shared_pass = (sil[0], rows, readers)

    def set_layer(self, layer: int) -> None:
        super().set_layer(layer)
        for _, t in self.terms:
            t.set_layer(layer)

    def _shared(self, screen: np.ndarray | None) -> dict[int, np.ndarray]:
        if self.shared_pass is None or screen is None:
            return {}
        i, rows, readers = self.shared_pass
        sil = self.terms[i][1]
        r = fused_silhouette_scores(screen, self.scene.faces, target=sil.target,
                                    cull_backfaces=self.scene.cull_backfaces, samples=rows)
        done = {i: sil.energy_from_scores(r)}
        for j, cols in readers:
            t = self.terms[j][1]
            fa = r["faces_at"] if cols is None else \
                gather_columns(r["faces_at"], cols, t.samples.rows.sample_x.shape[1])
            done[j] = t.energy_from_faces(screen, fa)
        return done

    def energy_of(self, poses: np.ndarray, screen: np.ndarray | None) -> np.ndarray:
        done = self._shared(screen)
        return sum(w * (done[i] if i in done else t.energy_of(poses, screen))
                   for i, (w, t) in enumerate(self.terms))

    def energy_from_screen(self, screen: np.ndarray) -> np.ndarray:
        done = self._shared(screen)
        return sum(w * (done[i] if i in done else t.energy_from_screen(screen))
                   for i, (w, t) in enumerate(self.terms))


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


@dataclass(frozen=True)
class LikelihoodEntry:
    """One row of :data:`LIKELIHOODS`.

    Attributes
    ----------
    cls : the likelihood class.
    weight : its weight as a term of the tracker's sum: it brings the terms to comparable magnitudes
        near the optimum (the relaxed silhouette energy is ~0.1-1, the Lab L2 mean ~100-400, the
        CIEDE2000 mean ~5-20, MI energies ~-1..0).
    colour : it needs the observed Lab images and the model colours.
    keypoints : it needs the session's 2D landmarks (``SESSION/keypoints/``, ``mocap segment``).
    """

    cls: type[Likelihood]
    weight: float = 1.0
    colour: bool = False
    keypoints: bool = False


class ColourCIE94(ColourDeltaE):
    """:class:`ColourDeltaE` with the CIE94 difference (6.2: the thesis compares Lab, CIE94, CIEDE2000)."""

    def __init__(self, obs: FrameObservations, scene: Scene, n_samples: int | None = 2000,
                 margin: float = 0.15, rng: np.random.Generator | int | None = 0) -> None:
        super().__init__(obs, scene, "cie94", n_samples, margin, rng)


class CompressiveSingleLevel(CompressiveLikelihood):
    """:class:`CompressiveLikelihood` with the single-level schedule (7.3.2: K = 30000, M = 16583)."""

    name = "compressive_single"

    def __init__(self, obs: FrameObservations, scene: Scene, layers: int = 10, **kwargs: object) -> None:
        super().__init__(obs, scene, schedule=cs.single_level(layers), **kwargs)  # type: ignore[arg-type]


# The one table of likelihood names: ``mocap track --likelihood``, the add-on and the tracker read it.
LIKELIHOODS: dict[str, LikelihoodEntry] = {
    "silhouette": LikelihoodEntry(RelaxedSilhouette),
    "xor": LikelihoodEntry(SilhouetteXOR),
    "colour": LikelihoodEntry(ColourLab, 1.0 / 400.0, colour=True),
    "ciede2000": LikelihoodEntry(ColourDeltaE, 1.0 / 20.0, colour=True),
    "cie94": LikelihoodEntry(ColourCIE94, 1.0 / 20.0, colour=True),
    "mi": LikelihoodEntry(MutualInformationLikelihood, colour=True),
    "gradual": LikelihoodEntry(GradualSampling),
    "compressive": LikelihoodEntry(CompressiveLikelihood, colour=True),
    "compressive_single": LikelihoodEntry(CompressiveSingleLevel, colour=True),
    # bounded per landmark (Geman-McClure). Measured on a 200x150 synthetic walk, 1 px landmark noise,
    # 200 poses around the truth (0.1 rad, 3 cm): the keypoint term rises 0.21-0.19 from the truth, the
    # relaxed silhouette 1.39 (before #12's silhouettes) / 1.74 (after). Weight 3 brings the two within
    # a factor 2-3 of each other (tests/test_keypoints.py). The Pose2Sim figures used weight 2.
    "keypoints": LikelihoodEntry(KeypointReprojection, 3.0, keypoints=True),
}


def make_likelihood(name: str, obs: FrameObservations, scene: Scene, layers: int | None = None,
                    **kwargs: object) -> Likelihood:
    """Build a likelihood by name (one of :data:`LIKELIHOODS`).

    ``layers``: the number of annealing layers of the optimiser, when not the default 10; it sets
    the layer count of the relaxation, gradual-sampling and compressive schedules (unless the
    caller passes its own ``schedule`` / ``config``).
    """
    try:
        cls = LIKELIHOODS[name].cls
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
        elif cls is CompressiveSingleLevel:
            kwargs["layers"] = layers
    return cls(obs, scene, **kwargs)  # type: ignore[arg-type]
