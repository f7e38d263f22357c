"""Fitting the needle lengths to silhouettes with the pose known (thesis 4.3.1, 4.4.1).

Two energies, two optimisers (scipy):

- **Discrete** (eq. 4.3.1): ``E(L) = sum_views sum_pixels (S_model(L) - S_obs)^2
  + lambda sum_adjacent ((l_i - l_j) / sigma)^2``, subject to ``C_min < L < C_max`` and the ordering
  constraints ``L < C'L``, minimised by Powell's method (``scipy.optimize.minimize(method="Powell")``
  with bounds). Here ``C'`` compares every needle with its neighbours around the disk and along the
  axis: ``l_i < max_ratio * l_j`` for adjacent ``(i, j)``; Powell takes no general constraints, so
  they enter as a quadratic penalty. With a prior shape ``p`` (``prior=``: the population's body
  for the height, :meth:`pipeline.body.needle.NeedleLayout.prior_lengths`) the smoothness is of
  ``l - p`` and the ordering of ``l / p`` (:func:`discrete_energy_terms`); deviation from eq. 4.3.1,
  whose terms pull every disk towards a circle about its bone: silhouettes cannot tell a skeleton
  moved forward from a torso thicker in front, and MakeHuman's spine sits in the back of the torso.
  The silhouette term is a pixel count of the XOR of binary
  silhouettes (the squared difference of 0/1 images), so the energy is piecewise constant; Powell's
  derivative-free line searches cope with that. Segments are fitted one at a time (block
  coordinates), rendering only the segment over the fixed silhouette of the others and scoring only
  its region of interest.
- **Continuous** (eq. 4.3.2): with uniform needles per disk (one radius ``r_d`` per disk), the
  contour generator points of each disk for each camera (4.3.1.1, closed form) project to image
  points ``x_dvs(r)``; each is matched to the silhouette contour where its projected needle,
  prolonged, leaves the observed silhouette (Bresenham's line). ``E(r) = sum rho_H(e_dvs(r))
  + mu sum_adjacent ((r_d - r_d+1) / sigma)^2`` with ``e`` the signed pixel distance along the
  needle line to the correspondence and ``rho_H`` the Huber function (eq. 4.3.3, threshold
  ``huber`` pixels). Minimised by ``scipy.optimize.least_squares``: ``method="trf"`` with
  ``loss="huber"``, ``f_scale=huber`` and the bounds (the default), or ``method="lm"``
  (Levenberg-Marquardt proper, MINPACK), which takes neither robust losses nor bounds: the residuals
  are then mapped to ``sign(e) sqrt(2 rho_H(e))`` (same sum of squares as the Huber energy) and the
  radii clipped to the bounds afterwards. Correspondences are re-found and the problem re-solved
  ``outer_iterations`` times (the contour points move with ``r``). Correspondences are dropped when
  the contour point is occluded by another segment of the current model, when another segment lies
  just outside it, or when they are further than ``max_distance`` pixels away.

Posed vertices are affine in the lengths: ``X = A + (G L) * B`` (pipeline/body/needle.py), so each
energy evaluation is a projection and a render of the changed segment, no skinning.

:func:`fit_needles` runs them in sequence; ``mocap init --body needle`` calls it through
:func:`pipeline.track.needle_init.fit_needle_subject`.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numba
import numpy as np
from scipy.optimize import least_squares, minimize

from pipeline.body.mesh import BodyMesh
from pipeline.body.needle import NeedleLayout, contour_correspondence, disk_basis
from pipeline.body.skinning import skin_mesh
from pipeline.camera.model import Camera, common_size
from pipeline.core.errors import InputError
from pipeline.core.progress import Progress, report
from pipeline.render.raster import render_labels, render_silhouette
from pipeline.render.scene import Projector, project_vertices

log = logging.getLogger(__name__)

METHODS = ("powell", "lm", "lm+powell")


@dataclass(frozen=True)
class NeedleFitConfig:
    """Settings of the needle fits.

    Attributes
    ----------
    c_min, c_max : bounds on every needle length, metres (``C_min < L < C_max``).
    max_ratio : ordering constraints ``l_i < max_ratio l_j`` for adjacent needles (``L < C'L``).
    smoothness : discrete-energy weight ``lambda`` of ``((l_i - l_j) / sigma)^2``, pixels.
    sigma : length scale of the smoothness terms, metres.
    ordering_weight : penalty weight of violated ordering constraints, pixels per ``(excess/sigma)^2``.
    rounds : passes over the segments (block coordinate descent) in the discrete fit.
    xtol, ftol : Powell's tolerances (metres; relative energy).
    max_evaluations : Powell's evaluation budget per segment and round.
    margin : region-of-interest margin around a segment, pixels.
    huber : Huber threshold of eq. 4.3.3, pixels.
    continuous_smoothness : weight ``mu`` of the continuous smoothness term.
    outer_iterations : correspondence updates of the continuous fit.
    lsq_method : ``"trf"`` (Huber loss and bounds) or ``"lm"`` (see the module docstring).
    max_distance : correspondences further than this from their contour point are dropped, pixels.
    sparse_jacobian : give ``"trf"`` the Jacobian's sparsity (a contour residual depends on one disk
        radius), so finite differences perturb many radii per evaluation; ``False`` = dense
        differences (one evaluation per radius), as a plain implementation would do.
    """

    c_min: float = 0.004
    c_max: float = 0.30
    max_ratio: float = 1.8
    smoothness: float = 0.5
    sigma: float = 0.01
    ordering_weight: float = 50.0
    rounds: int = 1
    xtol: float = 5e-4
    ftol: float = 1e-3
    max_evaluations: int = 4000
    margin: int = 4
    huber: float = 1.5
    continuous_smoothness: float = 0.5
    outer_iterations: int = 4
    lsq_method: str = "trf"
    max_distance: float = 12.0
    sparse_jacobian: bool = True

    def __post_init__(self) -> None:
        if not 0 < self.c_min < self.c_max:
            raise InputError(f"need 0 < c_min < c_max, got {self.c_min}, {self.c_max}", field="c_min")
        if self.max_ratio <= 1:
            raise InputError(f"must exceed 1, got {self.max_ratio}", field="max_ratio")
        for name in ("smoothness", "continuous_smoothness", "ordering_weight"):
            if getattr(self, name) < 0:
                raise InputError(f"must be >= 0, got {getattr(self, name)}", field=name)
        if self.sigma <= 0 or self.huber <= 0 or self.max_distance <= 0:
            raise InputError("sigma, huber and max_distance must be positive", field="sigma")
        if self.rounds < 1 or self.outer_iterations < 1 or self.max_evaluations < 10:
            raise InputError("rounds, outer_iterations >= 1 and max_evaluations >= 10", field="rounds")
        if self.lsq_method not in ("trf", "lm"):
            raise InputError(f"must be 'trf' or 'lm', not {self.lsq_method!r}", field="lsq_method")


@dataclass
class FitInfo:
    """What a fit did: wall and CPU time (s), energy evaluations, per-view XOR pixel counts before / after.

    CPU time (``time.process_time``) is the fairer speed measure on a shared machine.
    """

    method: str
    seconds: float = 0.0
    cpu_seconds: float = 0.0
    evaluations: int = 0
    xor_before: list[int] = field(default_factory=list)
    xor_after: list[int] = field(default_factory=list)
    segments: list[str] = field(default_factory=list)
    xor_frames: list[list[int]] = field(default_factory=list)  # per frame of a multi-frame fit

    def to_dict(self) -> dict:
        return {
            "method": self.method,
            "seconds": round(self.seconds, 4),
            "cpu_seconds": round(self.cpu_seconds, 4),
            "evaluations": self.evaluations,
            "xor_before": self.xor_before,
            "xor_after": self.xor_after,
            "segments": self.segments,
            **({"xor_frames": self.xor_frames} if len(self.xor_frames) > 1 else {}),
        }


class PosedNeedles:
    """A needle layout posed once: vertices ``A + (G L) * B`` for any lengths, projected per view.

    Parameters
    ----------
    layout : the needle layout (rest pose).
    pose : (D,) pose vector of ``layout.skeleton``.
    cameras : the views (their ``size`` is the image size).
    weights : ``"rigid"`` or ``"smooth"`` skin weights.
    """

    def __init__(
        self, layout: NeedleLayout, pose: np.ndarray, cameras: Sequence[Camera], weights: str = "rigid"
    ):
        self.layout = layout
        self.cameras = list(cameras)
        if not self.cameras:
            raise InputError("no cameras given", field="cameras")
        self.size = common_size(self.cameras)
        pose = layout.skeleton.check_poses(pose, "pose")[:1]
        idx, w = layout.skin(weights)

        def posed(points: np.ndarray) -> np.ndarray:
            mesh = BodyMesh(points, layout.faces, idx, w, layout.vertex_segments, layout.part_names,
                            layout.skeleton.joint_names)  # fmt: skip
            return skin_mesh(mesh, pose, layout.skeleton)[0]

        self.A = posed(layout.vertex_origin)
        self.B = posed(layout.vertex_origin + layout.vertex_direction) - self.A
        self.face_parts = layout.vertex_segments[layout.faces[:, 0]]
        # per disk: posed centre and (unit) normal, for the contour generator
        centres, normals = [], []
        for k in range(len(layout.segments)):
            c = layout.disk_centres[k]
            n = layout.disk_axes[k]
            seg_idx, seg_w = self._disk_skin(k, idx, w)
            m = BodyMesh(np.concatenate([c, c + n]), np.zeros((0, 3), np.int32),
                         np.concatenate([seg_idx, seg_idx]), np.concatenate([seg_w, seg_w]),
                         np.zeros(2 * len(c), np.int32), ("d",), layout.skeleton.joint_names)  # fmt: skip
            pc = skin_mesh(m, pose, layout.skeleton)[0]
            centres.append(pc[: len(c)])
            d = pc[len(c) :] - pc[: len(c)]
            normals.append(d / np.linalg.norm(d, axis=1, keepdims=True))
        self.disk_centres = np.concatenate(centres)
        self.disk_normals = np.concatenate(normals)
        self.disk_segments = np.concatenate(
            [np.full(s.n_disks, k) for k, s in enumerate(layout.segments)]
        ).astype(np.int64)

    def _disk_skin(self, k: int, idx: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        start = int(np.flatnonzero(self.layout.vertex_segments == k)[0])
        S = self.layout.segments[k].n_slices
        rows = start + S * np.arange(self.layout.segments[k].n_disks)
        return idx[rows], w[rows]

    def vertices(self, lengths: np.ndarray, vertex_ids: np.ndarray | None = None) -> np.ndarray:
        """(V, 3) posed vertices (or those of ``vertex_ids``) for (N,) lengths."""
        if vertex_ids is None:
            return self.A + (self.layout.gather @ lengths)[:, None] * self.B
        g = self.layout.gather[vertex_ids] @ lengths
        return self.A[vertex_ids] + g[:, None] * self.B[vertex_ids]

    def screen(self, lengths: np.ndarray, vertex_ids: np.ndarray | None = None) -> np.ndarray:
        """(n_views, V, 3) screen vertices (pixel x, y, depth)."""
        return project_vertices(self.vertices(lengths, vertex_ids), self.cameras)

    def silhouettes(self, lengths: np.ndarray, faces: np.ndarray | None = None) -> np.ndarray:
        """(n_views, H, W) uint8 model silhouettes (all faces, or ``faces``)."""
        f = self.layout.faces if faces is None else faces
        return render_silhouette(self.screen(lengths), f, self.size, cull_backfaces=True)

    def labels(self, lengths: np.ndarray) -> np.ndarray:
        """(n_views, H, W) int32 visible segment per pixel, -1 on the background."""
        return render_labels(self.screen(lengths), self.layout.faces, self.size, self.face_parts)


def xor_per_view(model: np.ndarray, observed: np.ndarray) -> list[int]:
    """Pixel count of ``model XOR observed`` in each view (the residual non-overlap)."""
    return [int(np.count_nonzero((m > 0) != (o > 0))) for m, o in zip(model, observed, strict=True)]


def _check_masks(masks: object, cameras: Sequence[Camera]) -> np.ndarray:
    m = np.asarray(masks)
    w, h = cameras[0].size
    if m.shape != (len(cameras), h, w):
        raise InputError(f"expected ({len(cameras)}, {h}, {w}) masks, got {m.shape}", field="masks")
    return (m > 0).astype(np.float64)


def _crop(img: np.ndarray, corner: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``size = (w, h)`` window of ``img`` at ``corner = (x0, y0)``, zero outside the image."""
    w, h = size
    x0, y0 = int(corner[0]), int(corner[1])
    out = np.zeros((h, w), dtype=np.float64)
    part = img[y0 : y0 + h, x0 : x0 + w]
    out[: part.shape[0], : part.shape[1]] = part
    return out


def _serial(fn):
    """Decorator: run ``fn`` under :func:`_serial_numba`."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with _serial_numba():
            return fn(*args, **kwargs)

    return wrapper


@contextlib.contextmanager
def _serial_numba():
    """Run the renderer on one numba thread: the fits render tiny images one at a time, where the
    parallel launch costs far more than the work (~20 ms on busy cores against < 0.1 ms)."""
    n = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(n)


def _segment_ids(layout: NeedleLayout, segments: Sequence[str] | None) -> list[int]:
    if segments is None:
        return list(range(len(layout.segments)))
    return [layout.segment_index(s) for s in segments]


# --------------------------------------------------------------------------------------------------
# Discrete energy (eq. 4.3.1) by Powell's method
# --------------------------------------------------------------------------------------------------


def _pairs_within(layout: NeedleLayout, sl: slice) -> np.ndarray:
    pairs = layout.disk_neighbours()
    keep = (pairs[:, 0] >= sl.start) & (pairs[:, 0] < sl.stop)
    return pairs[keep] - sl.start


def discrete_energy_terms(
    lengths: np.ndarray, pairs: np.ndarray, config: NeedleFitConfig, prior: np.ndarray | None = None
) -> tuple[float, float]:
    """Smoothness and ordering-penalty terms of eq. 4.3.1 for one segment's needles (pixels).

    With ``prior`` (the segment's (n,) prior lengths, e.g. the population's body for the height:
    :meth:`pipeline.body.needle.NeedleLayout.surface_lengths`) both are of the needles' departure from
    the prior shape instead of from a round cross-section: the smoothness of ``l - p`` and the
    ordering constraints on ``l / p`` (deviation from eq. 4.3.1: its terms pull every disk towards a
    circle about the bone, i.e. the joints to the middle of the flesh, where MakeHuman's spine sits
    in the back of the torso; see :func:`pipeline.track.init.fit_needle_body`)."""
    x = lengths if prior is None else lengths - prior
    a, b = x[pairs[:, 0]], x[pairs[:, 1]]
    smooth = config.smoothness * float(np.sum(((a - b) / config.sigma) ** 2))
    # ordering constraints L < C'L, both directions of every adjacent pair (of L / prior with a prior)
    a, b = lengths[pairs[:, 0]], lengths[pairs[:, 1]]
    if prior is not None:
        pa, pb = prior[pairs[:, 0]], prior[pairs[:, 1]]
        excess = np.concatenate([a - config.max_ratio * b * pa / pb, b - config.max_ratio * a * pb / pa])
    else:
        excess = np.concatenate([a - config.max_ratio * b, b - config.max_ratio * a])
    order = config.ordering_weight * float(np.sum((np.maximum(excess, 0.0) / config.sigma) ** 2))
    return smooth, order


def segment_energy(
    posed: PosedNeedles,
    lengths: np.ndarray,
    k: int,
    obs: np.ndarray,
    config: NeedleFitConfig,
    projector: Projector | None = None,
    prior: np.ndarray | None = None,
) -> tuple[Callable[[np.ndarray], float], list[int]]:
    """The discrete energy eq. 4.3.1 of segment ``k``'s needles, the others fixed at ``lengths``
    (``prior``: (N,) prior lengths of all needles, :func:`discrete_energy_terms`).

    Renders only the segment (over the fixed silhouette of the others) and scores only its region of
    interest: the segment's bounding box at lengths ``min(c_max, 1.5 L + 3 cm)`` plus ``margin``, so
    it differs from :func:`discrete_energy_reference` by a constant while the segment stays inside.

    Returns
    -------
    energy : ``x (n_k,) -> float``, pixels; count : a one-element list counting the calls.
    """
    layout = posed.layout
    cameras = posed.cameras
    projector = projector or Projector(cameras)
    W, H = posed.size
    L = lengths
    sl = layout.segment_slices[k]
    vids = np.flatnonzero(layout.vertex_segments == k)
    fmask = posed.face_parts == k
    local = np.full(layout.vertex_origin.shape[0], -1, np.int64)
    local[vids] = np.arange(len(vids))
    seg_faces = local[layout.faces[fmask]].astype(np.int32)
    others = render_silhouette(posed.screen(L), layout.faces[~fmask], posed.size, cull_backfaces=True)
    # region of interest: the segment's bounding box at generous lengths, plus a margin; one
    # size for all views (the renderer batches views), each view shifted to its own corner
    big = L.copy()
    big[sl] = np.minimum(config.c_max, 1.5 * L[sl] + 0.03)
    pts = posed.screen(big, vids)[..., :2]
    lo = np.floor(pts.min(axis=1)).astype(int) - config.margin  # (n_views, 2)
    hi = np.ceil(pts.max(axis=1)).astype(int) + config.margin + 1
    lo = np.clip(lo, 0, [W - 1, H - 1])
    hi = np.clip(hi, lo + 1, [W, H])
    roi = tuple(int(x) for x in (hi - lo).max(axis=0))  # (rw, rh)
    obs_roi = np.stack([_crop(obs[v], lo[v], roi) for v in range(len(cameras))])
    oth_roi = np.stack([_crop(others[v], lo[v], roi) for v in range(len(cameras))])
    # pixels of the ROI outside the image count for nothing
    valid = np.stack([_crop(np.ones((H, W)), lo[v], roi) for v in range(len(cameras))])
    shift = np.concatenate([lo, np.zeros((len(cameras), 1))], axis=1)[:, None, :]
    pairs = _pairs_within(layout, sl)
    seg_prior = None if prior is None else np.asarray(prior, dtype=np.float64)[sl]
    A, B = posed.A[vids], posed.B[vids]
    G = layout.gather[vids][:, sl]  # a segment's vertices depend on its own needles only
    count = [0]

    def energy(
        x: np.ndarray,
        *,
        A=A,
        B=B,
        G=G,
        seg_faces=seg_faces,
        roi=roi,
        shift=shift,
        obs_roi=obs_roi,
        oth_roi=oth_roi,
        valid=valid,
        pairs=pairs,
        count=count,
        seg_prior=seg_prior,
    ) -> float:
        count[0] += 1
        verts = A + (G @ x)[:, None] * B
        sil = render_silhouette(projector(verts) - shift, seg_faces, roi, cull_backfaces=True)
        model = np.maximum(sil, oth_roi)
        e = float(np.sum(valid * (model - obs_roi) ** 2))  # eq. 4.3.1, silhouette term
        smooth, order = discrete_energy_terms(x, pairs, config, seg_prior)
        return e + smooth + order

    return energy, count


def discrete_energy_reference(
    posed: PosedNeedles,
    lengths: np.ndarray,
    k: int,
    obs: np.ndarray,
    config: NeedleFitConfig,
    prior: np.ndarray | None = None,
) -> float:
    """Eq. 4.3.1 for segment ``k`` the slow, plain way: render the whole body into full images and sum
    the squared silhouette differences everywhere, plus the segment's smoothness and ordering terms."""
    model = posed.silhouettes(lengths).astype(np.float64)
    sl = posed.layout.segment_slices[k]
    seg_prior = None if prior is None else np.asarray(prior, dtype=np.float64)[sl]
    smooth, order = discrete_energy_terms(lengths[sl], _pairs_within(posed.layout, sl), config, seg_prior)
    return float(np.sum((model - obs) ** 2)) + smooth + order


def _frames(
    layout: NeedleLayout, pose: np.ndarray, cameras: Sequence[Camera], masks: object
) -> tuple[np.ndarray, list[np.ndarray]]:
    """The fit's frames: (F, D) poses and F stacks of (n_views, H, W) 0/1 masks. One frame is a
    (D,) pose with (n_views, H, W) masks; several are (F, D) poses with (F, n_views, H, W) masks."""
    poses = layout.skeleton.check_poses(pose, "pose")
    m = np.asarray(masks)
    if np.ndim(pose) == 1:
        m = m[None]
    if m.ndim != 4 or len(m) != len(poses):
        raise InputError(f"expected masks for {len(poses)} frame(s), got shape {m.shape}", field="masks")
    return poses, [_check_masks(f, cameras) for f in m]


@_serial
def fit_discrete(
    layout: NeedleLayout,
    lengths: np.ndarray,
    pose: np.ndarray,
    cameras: Sequence[Camera],
    masks: np.ndarray,
    *,
    segments: Sequence[str] | None = None,
    config: NeedleFitConfig | None = None,
    progress: Progress | None = None,
    prior: np.ndarray | None = None,
) -> tuple[np.ndarray, FitInfo]:
    """Fit needle lengths by Powell's method on the discrete energy eq. 4.3.1, segment by segment.

    Parameters
    ----------
    layout : the needle layout (the skeleton with the subject's proportions).
    lengths : (N,) starting needle lengths, metres.
    pose : (D,) the known pose, or (F, D) the known poses of F frames: the energy is then the mean
        of eq. 4.3.1 over the frames (one body for all, so that no one pose decides a needle: a
        needle hidden or foreshortened in one frame is seen in another; issue 16).
    cameras : the views; masks : (n_views, H, W) observed silhouettes (non-zero = foreground), or
        (F, n_views, H, W) with F poses.
    segments : names of the segments to fit (default all, in layout order).
    config : :class:`NeedleFitConfig`.
    prior : optional (N,) prior lengths: the smoothness and ordering terms then hold the departure
        from this shape (:func:`discrete_energy_terms`).

    Returns
    -------
    lengths : (N,) fitted lengths; info : :class:`FitInfo` (``xor_before`` / ``xor_after`` of the
    first frame; ``xor_frames`` per frame and view after the fit).
    """
    config = config or NeedleFitConfig()
    cameras = list(cameras)
    poses, obs = _frames(layout, pose, cameras, masks)
    L = np.clip(layout.check_lengths(lengths), config.c_min, config.c_max)
    if prior is not None:
        prior = np.clip(layout.check_lengths(prior, "prior"), config.c_min, config.c_max)
    posed = [PosedNeedles(layout, p, cameras) for p in poses]
    info = FitInfo("powell", segments=[layout.part_names[k] for k in _segment_ids(layout, segments)])
    info.xor_before = xor_per_view(posed[0].silhouettes(L), obs[0])
    t0, c0 = time.perf_counter(), time.process_time()
    seg_ids = _segment_ids(layout, segments)
    projector = Projector(cameras)
    total = config.rounds * len(seg_ids)
    done = 0
    for _ in range(config.rounds):
        for k in seg_ids:
            sl = layout.segment_slices[k]
            terms = [
                segment_energy(pf, L, k, of, config, projector, prior)
                for pf, of in zip(posed, obs, strict=True)
            ]

            # the mean over the frames of eq. 4.3.1 (one frame: eq. 4.3.1 itself)
            def energy(x: np.ndarray, terms=terms) -> float:
                return sum(e(x) for e, _ in terms) / len(terms)

            res = minimize(
                energy,
                L[sl],
                method="Powell",
                bounds=[(config.c_min, config.c_max)] * (sl.stop - sl.start),
                options={"xtol": config.xtol, "ftol": config.ftol, "maxfev": config.max_evaluations},
            )
            L[sl] = np.clip(res.x, config.c_min, config.c_max)
            info.evaluations += terms[0][1][0]
            done += 1
            log.debug("powell %s: E %.1f after %d evaluations", layout.part_names[k], res.fun, terms[0][1][0])
            report(progress, done, total, f"needles {layout.part_names[k]}")
    info.seconds = time.perf_counter() - t0
    info.cpu_seconds = time.process_time() - c0
    info.xor_frames = [xor_per_view(pf.silhouettes(L), of) for pf, of in zip(posed, obs, strict=True)]
    info.xor_after = info.xor_frames[0]
    return L, info


# --------------------------------------------------------------------------------------------------
# Continuous energy (eq. 4.3.2) by Levenberg-Marquardt / trust-region least squares
# --------------------------------------------------------------------------------------------------


class _DiskContours:
    """Projected contour generator points of a fixed set of posed disks as their radii change.

    The closed form of :func:`pipeline.body.needle.disk_contour_points` with everything that does not
    depend on the radii (disk frames, projected optical centres, their distances and directions)
    computed once; ``__call__(r)`` returns the contour points (n_views, n, 2, 2) in pixels (NaN where
    a disk has fewer than two), the projected disk centres (n_views, n, 2) and the counts (n_views, n).
    """

    def __init__(self, posed: PosedNeedles, disks: np.ndarray) -> None:
        self.c = posed.disk_centres[disks]
        n = posed.disk_normals[disks]
        self.u, self.w = disk_basis(n)
        o = np.stack([cam.center for cam in posed.cameras])  # (V, 3)
        oc = o[:, None, :] - self.c[None]
        q = oc - np.sum(oc * n, axis=-1, keepdims=True) * n  # o' - c, (V, n, 3)
        self.D = np.linalg.norm(q, axis=-1)
        self.phi = np.arctan2(np.sum(q * self.w, axis=-1), np.sum(q * self.u, axis=-1))
        self.proj = Projector(posed.cameras)
        self.centres_px = self.proj(self.c)[..., :2]

    def __call__(self, r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ratio = r[None] / self.D
        count = np.where(ratio < 1.0, 2, np.where(ratio == 1.0, 1, 0))
        alpha = np.arccos(np.minimum(ratio, 1.0))
        th = np.stack([self.phi + alpha, self.phi - alpha], axis=-1)  # (V, n, 2)
        pts = self.c[None, :, None] + r[None, :, None, None] * (
            np.cos(th)[..., None] * self.u[None, :, None] + np.sin(th)[..., None] * self.w[None, :, None]
        )
        V, n = th.shape[:2]
        px = np.empty((V, n, 2, 2))
        for v, cam in enumerate(self.proj.cameras):
            px[v] = cam.project(pts[v])
        px[count < 2] = np.nan
        return px, self.centres_px, count


def huber(e: np.ndarray, delta: float) -> np.ndarray:
    """The Huber function of eq. 4.3.3: ``e^2 / 2`` for ``|e| <= delta``, else ``delta (|e| - delta / 2)``."""
    a = np.abs(e)
    return np.where(a <= delta, 0.5 * e * e, delta * (a - 0.5 * delta))


@_serial
def fit_continuous(
    layout: NeedleLayout,
    lengths: np.ndarray,
    pose: np.ndarray,
    cameras: Sequence[Camera],
    masks: np.ndarray,
    *,
    segments: Sequence[str] | None = None,
    config: NeedleFitConfig | None = None,
    progress: Progress | None = None,
) -> tuple[np.ndarray, FitInfo]:
    """Fit one radius per disk (uniform needles) by least squares on the continuous energy eq. 4.3.2.

    Same parameters and returns as :func:`fit_discrete`; the needles of every fitted disk come back
    equal (the disk's radius), those of other segments unchanged.
    """
    config = config or NeedleFitConfig()
    cameras = list(cameras)
    obs = _check_masks(masks, cameras) > 0
    L = np.clip(layout.check_lengths(lengths), config.c_min, config.c_max)
    posed = PosedNeedles(layout, pose, cameras)
    seg_ids = _segment_ids(layout, segments)
    info = FitInfo(f"continuous-{config.lsq_method}", segments=[layout.part_names[k] for k in seg_ids])
    info.xor_before = xor_per_view(posed.silhouettes(L), obs)
    t0, c0 = time.perf_counter(), time.process_time()
    disks = np.flatnonzero(np.isin(posed.disk_segments, seg_ids))
    radii_all = layout.disk_radii(L)
    r = radii_all[disks].copy()
    seg_of = posed.disk_segments[disks]
    adjacent = np.flatnonzero(seg_of[:-1] == seg_of[1:])  # consecutive disks of one segment
    sq_mu = np.sqrt(2.0 * config.continuous_smoothness) / config.sigma
    count = [0]
    contours = _DiskContours(posed, disks)
    for it in range(config.outer_iterations):
        radii_all[disks] = r
        L_now = L.copy()
        for k in seg_ids:
            sl = layout.segment_slices[k]
            L_now[sl] = layout.uniform_lengths(radii_all)[sl]
        labels = posed.labels(L_now)
        px, ctr, cnt = contours(r)
        corr, dirs, ok = np.zeros(px.shape), np.zeros(px.shape), np.zeros(px.shape[:3], bool)
        H, W = obs.shape[1:]
        for v in range(len(cameras)):
            for i in range(len(disks)):
                if cnt[v, i] < 2:
                    continue
                k = seg_of[i]
                for s in range(2):
                    p = px[v, i, s]
                    d = p - ctr[v, i]
                    n = float(np.hypot(*d))
                    if not np.isfinite(n) or n < 0.5:
                        continue
                    d /= n
                    inner = np.rint(p - 1.0 * d).astype(int)
                    outer = np.rint(p + 2.0 * d).astype(int)
                    if not (
                        0 <= inner[0] < W and 0 <= inner[1] < H and 0 <= outer[0] < W and 0 <= outer[1] < H
                    ):
                        continue
                    if labels[v, inner[1], inner[0]] != k:  # occluded by another segment
                        continue
                    if labels[v, outer[1], outer[0]] not in (-1, k):  # another segment lies beyond
                        continue
                    c = contour_correspondence(obs[v], ctr[v, i], p, n + 3.0 * config.max_distance)
                    if c is None or abs(float((p - c) @ d)) > config.max_distance:
                        continue
                    corr[v, i, s], dirs[v, i, s], ok[v, i, s] = c, d, True
        if not ok.any():
            log.warning("continuous needle fit: no usable correspondences")
            break
        sel = np.nonzero(ok)

        def residuals(x: np.ndarray, sel=sel, corr=corr, dirs=dirs) -> np.ndarray:
            count[0] += 1
            p, _, _ = contours(x)
            e = np.sum((p[sel] - corr[sel]) * dirs[sel], axis=-1)  # signed distance along the needle
            e = np.nan_to_num(e, nan=0.0)
            if config.lsq_method == "lm":  # sign(e) sqrt(2 rho_H(e)): the Huber energy as squares
                e = np.sign(e) * np.sqrt(2.0 * huber(e, config.huber))
            sm = sq_mu * (x[adjacent] - x[adjacent + 1])
            return np.concatenate([e, sm])

        if config.lsq_method == "trf":
            # each contour residual depends on its own disk's radius only, a smoothness residual on
            # two: the sparsity lets the finite differences perturb many radii at once
            n_e = len(sel[0])
            sparsity = np.zeros((n_e + len(adjacent), len(disks)), dtype=np.int8)
            sparsity[np.arange(n_e), sel[1]] = 1
            sparsity[n_e + np.arange(len(adjacent)), adjacent] = 1
            sparsity[n_e + np.arange(len(adjacent)), adjacent + 1] = 1
            sparse = {"jac_sparsity": sparsity, "tr_solver": "lsmr"} if config.sparse_jacobian else {}
            res = least_squares(
                residuals, r, method="trf", loss="huber", f_scale=config.huber,
                bounds=(config.c_min, config.c_max), x_scale=0.01, diff_step=1e-4, **sparse,
            )  # fmt: skip
        else:
            res = least_squares(residuals, r, method="lm", x_scale=0.01, diff_step=1e-4)
        step = float(np.max(np.abs(np.clip(res.x, config.c_min, config.c_max) - r)))
        r = np.clip(res.x, config.c_min, config.c_max)
        report(progress, it + 1, config.outer_iterations, "continuous needle fit")
        log.debug("continuous fit iteration %d: %d correspondences, step %.2e m", it, len(sel[0]), step)
        if step < 1e-5:
            break
    radii_all[disks] = r
    uni = layout.uniform_lengths(radii_all)
    for k in seg_ids:
        sl = layout.segment_slices[k]
        L[sl] = uni[sl]
    info.seconds = time.perf_counter() - t0
    info.cpu_seconds = time.process_time() - c0
    info.evaluations = count[0]
    info.xor_after = xor_per_view(posed.silhouettes(L), obs)
    return L, info


# --------------------------------------------------------------------------------------------------
# Both fits in sequence
# --------------------------------------------------------------------------------------------------


def fit_needles(
    layout: NeedleLayout,
    pose: np.ndarray,
    cameras: Sequence[Camera],
    masks: np.ndarray,
    *,
    method: str = "powell",
    lengths: np.ndarray | None = None,
    segments: Sequence[str] | None = None,
    config: NeedleFitConfig | None = None,
    progress: Progress | None = None,
    prior: np.ndarray | None = None,
) -> tuple[np.ndarray, list[FitInfo]]:
    """Run the fit(s) ``method`` (``"powell"``, ``"lm"`` or ``"lm+powell"``) from ``lengths``
    (default the layout's initial profile, or ``prior`` where given: the discrete fit's smoothness
    and ordering terms then hold the departure from it); returns the lengths and the per-stage
    infos. With (F, D) poses and (F, n_views, H, W) masks the discrete fit scores all F frames
    (:func:`fit_discrete`); the continuous one, whose correspondences belong to one pose, fits the first."""
    if method not in METHODS:
        raise InputError(f"method must be one of {METHODS}, not {method!r}", field="method")
    if lengths is not None:
        L = layout.check_lengths(lengths)
    else:
        L = layout.initial_lengths() if prior is None else layout.check_lengths(prior, "prior")
    infos = []
    if method in ("lm", "lm+powell"):
        poses, obs = _frames(layout, pose, cameras, masks)
        L, info = fit_continuous(layout, L, poses[0], cameras, obs[0], segments=segments, config=config,
                                 progress=progress)  # fmt: skip
        infos.append(info)
    if method in ("powell", "lm+powell"):
        L, info = fit_discrete(layout, L, pose, cameras, masks, segments=segments, config=config,
                               progress=progress, prior=prior)  # fmt: skip
        infos.append(info)
    return L, infos
