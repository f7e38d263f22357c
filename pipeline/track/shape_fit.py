"""The body shape of ``mocap init`` fitted over several frames at once (thesis 4.4.2; issue 16, item 4).

The thesis estimates "height, weight, gender, shape and muscular tone" on the initialisation frame
with the pose held in small ranges (4.4.2, fig. 4.19, columns 5-6). One pose does not decide a
shape: a bent knee reads as a shorter leg, arms against the body hide their length, a heading seen
edge-on hides the shoulders' width. So the shape is fitted against several frames spread over the
take, each with its own pose:

- :func:`survey`: candidate frames spread evenly over the take; per frame a silhouette descriptor
  (per view the outline's aspect ratio, spreads and fill: it changes with the heading and the limb
  configuration) and the apparent height (top of the silhouettes above the floor);
- :func:`choose_frames`: the fitted frame, then greedily the candidate farthest from the frames
  already chosen in descriptor and time (farthest-point sampling), so the frames differ in pose and
  are spread over the take, never neighbours;
- :func:`start_height`: a start for the height feature that a crouch does not pull down (a high
  quantile of the apparent heights over the take, not the median of the first frames);
- :class:`JointShapeEnergy`: the mean over the frames of the per-frame silhouette XOR energies of one
  body posed per frame (the root height of every frame free: a longer leg lifts the hips);
- :func:`robust_frames`: the frames whose pose fits no worse than twice the median frame's; the
  others (a pose the hierarchy missed) are left out of the shape;
- :func:`height_profile`: the joint energy along the height, every frame's pose refitted in small
  ranges at each height tried (thesis 4.4.2: "the pose configuration is also adjusted but
  constrained to small search ranges"), its minimum read from a parabola through the heights;
- :func:`fit_shape`: CMA-ES (Alg. 8) on the joint energy with the poses held (the root heights
  free), then the height profile, alternately for a number of rounds, the profile's step halved
  each round.

Costs (measured, benchmarks/init/README.md): a MakeHuman body costs ~7 ms to make (the linear maps
of :meth:`pipeline.track.init.MakeHumanShape.make`), a frame's XOR ~1 ms per body at 240 px; a shape
step of ``evals`` bodies over ``K`` frames costs ``evals * (7 + K) ms`` and a height of the profile
``K * pose_evals`` XOR evaluations (~1 ms each).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from pipeline.camera.model import triangulate
from pipeline.core.errors import InputError
from pipeline.observe.observations import FrameObservations, Observer
from pipeline.optimise import CMAES, Bounds
from pipeline.render.scene import project_vertices

log = logging.getLogger(__name__)

MAX_SHAPE_FRAMES = 16  # frames the shape may be fitted over (each costs a pose hierarchy)
MIN_SHAPE_EVALS = 8  # bodies per shape step, at least (CMA-ES needs a generation or two)
MAX_PROBE = 0.3  # metres: the largest height probe of fit_shape
SURVEY_FRAMES = 48  # candidate frames surveyed over the take (evenly spaced)
START_QUANTILE = 0.9  # start_height: quantile of the apparent heights over the take
SHARP_FACTOR = 4.0  # SharpSilhouettes: subtract at up to this many times the fit's resolution
TIME_WEIGHT = 2.0  # choose_frames: distance of the take's two ends, in robust descriptor units
PROFILE_POINTS = 5  # height_profile: heights per stencil
OUTLIER_FACTOR = 2.0  # robust_frames: a frame fitting this many times worse than the median is left out


# --------------------------------------------------------------------------------------------------
# Surveying the take and choosing the frames


def silhouette_centre(obs: FrameObservations, cameras: Sequence) -> np.ndarray:
    """World point triangulated from the centroids of the observed silhouettes (metres)."""
    px = []
    for m in obs.masks:
        ys, xs = np.nonzero(m)
        px.append([xs.mean(), ys.mean()] if len(xs) else [np.nan, np.nan])
    point = triangulate(list(cameras), np.array(px)[:, None, :])[0]
    if not np.all(np.isfinite(point)):
        raise InputError("the performer is visible in fewer than two views; cannot initialise", field="frame")
    return point


def silhouette_edge_height(
    obs: FrameObservations, cameras: Sequence, centre: np.ndarray, edge: str = "top"
) -> float | None:
    """Height (metres) of the top (``edge="top"``) or the bottom (``"bottom"``) of the performer: per
    view, the ray through the highest / lowest silhouette pixel meets the vertical line through
    ``centre``; the median over the views (``None`` when fewer than two views see enough)."""
    heights = []
    for m, cam in zip(obs.masks, cameras, strict=True):
        ys, xs = np.nonzero(m)
        if len(ys) < 20:
            continue
        row = ys.min() if edge == "top" else ys.max()
        # the upper edge of the top pixel, the lower edge of the bottom one
        px = np.array([xs[ys == row].mean(), row - 0.5 if edge == "top" else row + 0.5])
        origin, d = cam.back_project_rays(px)
        # closest point of the ray to the vertical line through the centre (horizontal distance)
        o, dh = origin[:2] - centre[:2], d[:2]
        denom = float(dh @ dh)
        if denom < 1e-12:
            continue
        t = -float(o @ dh) / denom
        if t > 0:
            heights.append(float(origin[2] + t * d[2]))
    return float(np.median(heights)) if len(heights) >= 2 else None


class SharpSilhouettes:
    """Silhouettes at the fit resolution made by background subtraction at a finer one.

    Background subtraction on the downscaled image counts every mixed edge pixel that differs enough
    from the plate as the performer: on the raster walk (320x240 frames) the silhouettes at 240 px
    cover 17 % more than the true masks (XOR 0.18), at 160 px 25 %, and a body fitted to them comes
    out ~30 kg heavy. Subtracted at the frames' resolution and area-averaged down (> 1/2), they
    cover 2 % more (XOR 0.03). The init's few frames afford that: up to ``factor`` times the fit's
    longer side (the frames' own size where smaller). Cameras with masks (``SESSION/masks``) are
    area-averaged down already and come as they are.
    """

    def __init__(self, observer: Observer, factor: float = SHARP_FACTOR) -> None:
        self.observer = observer
        native = max(max(c.size) for c in observer.session.cameras)
        fit = max(observer.size)
        fine = int(min(native, factor * fit))
        subtracting = any(s != "masks" for s in observer.sources)
        self.fine = (
            Observer(observer.session, replace(observer.config, long_side=fine))
            if subtracting and fine > 1.05 * fit
            else None
        )

    def observe(self, frame: int) -> FrameObservations:
        """The silhouettes of ``frame`` at the fit resolution (no colour)."""
        if self.fine is None:
            return self.observer.observe(frame, colour=False)
        fine = self.fine.observe(frame, colour=False).masks
        coarse = (
            self.observer.observe(frame, colour=False).masks if "masks" in self.observer.sources else None
        )
        out = []
        for i, m in enumerate(fine):
            if coarse is not None and self.observer.sources[i] == "masks":
                out.append(coarse[i])
            else:
                out.append(
                    cv2.resize(m.astype(np.float32), self.observer.size, interpolation=cv2.INTER_AREA) > 0.5
                )
        return FrameObservations(np.stack(out), None, None)


def silhouette_descriptor(masks: Sequence[np.ndarray], min_pixels: int = 20) -> np.ndarray:
    """(4 V,) per view ``log(width / height)`` of the outline's box, the x and y standard deviations
    of its pixels over the box height, and the share of the box it fills; NaN for a view that sees
    fewer than ``min_pixels``. Scale-free (distance to the camera cancels)."""
    out = []
    for m in masks:
        ys, xs = np.nonzero(m)
        if len(ys) < min_pixels:
            out.extend([np.nan] * 4)
            continue
        h = float(ys.max() - ys.min() + 1)
        w = float(xs.max() - xs.min() + 1)
        out.extend([np.log(w / h), float(xs.std()) / h, float(ys.std()) / h, len(ys) / (w * h)])
    return np.asarray(out, dtype=np.float64)


@dataclass
class Survey:
    """Candidate frames of a take: ``frames`` (N,), ``descriptors`` (N, 4 V), ``heights`` (N,) the
    apparent heights (NaN where unreadable)."""

    frames: np.ndarray
    descriptors: np.ndarray
    heights: np.ndarray = field(default_factory=lambda: np.zeros(0))


def survey(observer, frames: Sequence[int]) -> Survey:
    """Descriptor and apparent height of every frame of ``frames`` where at least two views see the
    performer (the others are left out)."""
    kept, desc, heights = [], [], []
    for f in frames:
        obs = observer.observe(int(f), colour=False)
        try:
            centre = silhouette_centre(obs, observer.cameras)
        except InputError:
            continue
        top = silhouette_edge_height(obs, observer.cameras, centre, "top")
        bottom = silhouette_edge_height(obs, observer.cameras, centre, "bottom")
        kept.append(int(f))
        desc.append(silhouette_descriptor(obs.masks))
        heights.append(np.nan if top is None else top - max(bottom if bottom is not None else 0.0, 0.0))
    n_desc = 4 * len(observer.cameras)
    return Survey(
        np.asarray(kept, dtype=int),
        np.asarray(desc, dtype=np.float64).reshape(len(kept), n_desc),
        np.asarray(heights, dtype=np.float64),
    )


def candidate_frames(usable: Sequence[int], anchor: int, count: int = SURVEY_FRAMES) -> list[int]:
    """``count`` of the ``usable`` frames spread evenly over them (all of them when fewer), and
    ``anchor``."""
    usable = sorted({int(f) for f in usable})
    if len(usable) > count:
        usable = [usable[int(round(i))] for i in np.linspace(0, len(usable) - 1, count)]
    return sorted(set(usable) | {int(anchor)})


def usable_frames(observer) -> list[int]:
    """Frames every camera can give a silhouette of: where a camera's silhouettes are its masks
    (which may cover part of the take, ``mocap segment --frames``), the frames it has masks of."""
    frames = set(range(observer.session.n_frames))
    for i, src in enumerate(observer.sources):
        if src == "masks":
            frames &= set(observer.session.mask_paths[i] or {})
    return sorted(frames)


def choose_frames(
    frames: Sequence[int], descriptors: np.ndarray, anchor: int, n: int, *, span: int | None = None
) -> list[int]:
    """``anchor`` and ``n - 1`` more of ``frames``: farthest-point sampling in descriptor and time.

    Descriptors are standardised per column by the median and the median absolute deviation and
    clipped to +-3 (an odd silhouette does not win on one extreme value); unseen views (NaN) count
    as the column's median. The distance of two frames is the RMS of their descriptor differences
    plus :data:`TIME_WEIGHT` times their distance in time over ``span`` (default the surveyed
    range), so a frame both far in time and unlike the chosen ones wins; frames within
    ``span / (4 n)`` of a chosen one are never taken (no neighbours).
    """
    frames = np.asarray(frames, dtype=int)
    if anchor not in set(frames.tolist()):
        raise InputError(f"frame {anchor} is not among the surveyed frames", field="frame")
    d = np.asarray(descriptors, dtype=np.float64).reshape(len(frames), -1)
    med = np.nanmedian(d, axis=0) if len(d) else np.zeros(d.shape[1])
    med = np.where(np.isfinite(med), med, 0.0)
    d = np.where(np.isfinite(d), d, med)
    mad = np.median(np.abs(d - med), axis=0)
    scale = np.where(mad > 1e-9, 1.4826 * mad, 1.0)
    z = np.clip((d - med) / scale, -3.0, 3.0)
    span = float(span if span is not None else max(int(frames.max() - frames.min()), 1))
    t = frames / max(span, 1.0)
    chosen = [int(np.flatnonzero(frames == anchor)[0])]
    min_gap = 1.0 / (4.0 * max(n, 1))
    while len(chosen) < n:
        dz = np.sqrt(np.mean((z[:, None, :] - z[None, chosen, :]) ** 2, axis=2))  # (N, C)
        dt = np.abs(t[:, None] - t[None, chosen])
        score = np.min(dz + TIME_WEIGHT * dt, axis=1)
        score[np.min(dt, axis=1) < min_gap] = -np.inf
        best = int(np.argmax(score))
        if not np.isfinite(score[best]):
            break  # a short take: no frame left that is not a neighbour
        chosen.append(best)
    return [int(frames[i]) for i in chosen]


def start_height(heights: np.ndarray, quantile: float = START_QUANTILE) -> float | None:
    """A start for the height feature from the apparent heights over the take (metres), or None.

    The silhouettes' top reads a standing performer's height 2-7 cm low (the head top of a moving
    person, pixel sampling) and a crouching one's far lower, raised arms or a jump read high. The
    median of the first frames (the former start, with an empirical +5 cm) follows a crouch: on a
    1.82 m performer crouched most of the take it started 39 cm low. A high quantile over the whole
    take reads the moments the performer stands tallest: 15 cm low on that take, -6..+7 cm on the
    walks and jumps (benchmarks/init/README.md). The fit decides the height; this is only its start.
    """
    h = np.asarray(heights, dtype=np.float64)
    h = h[np.isfinite(h)]
    return float(np.quantile(h, quantile)) if len(h) else None


# --------------------------------------------------------------------------------------------------
# The joint energy and the alternation


class JointShapeEnergy:
    """Mean over frames of the per-frame energies of one body shape, each frame with its own pose
    (weighted by ``weights``, default 1: :func:`fit_shape` sets 0 for the frames it leaves out).

    ``x`` rows are ``(features, root heights of the K frames)``: the root height (``root_tz``, a
    displacement from the rest hips) follows the shape, since a longer leg under a bent knee lifts
    the feet. ``likelihoods[k]`` scores screen coordinates against frame k (``energy_from_screen``),
    ``cameras`` are the fit's cameras, ``poses`` (K, D) the frames' poses, ``tz`` the index of
    ``root_tz``. ``per_frame`` (N, K) holds the last call's per-frame energies.
    """

    def __init__(self, shape, likelihoods: Sequence, cameras: Sequence, poses: np.ndarray, tz: int) -> None:
        self.shape = shape
        self.likelihoods = list(likelihoods)
        self.cameras = list(cameras)
        self.poses = np.asarray(poses, dtype=np.float64)
        if self.poses.ndim != 2 or len(self.poses) != len(self.likelihoods):
            raise InputError(
                f"need one pose per frame: {len(self.likelihoods)} frames, poses {self.poses.shape}",
                field="poses",
            )
        self.tz = int(tz)
        self.n_features = len(shape.names)
        self.per_frame = np.zeros((0, len(self.likelihoods)))
        self.weights = np.ones(len(self.likelihoods))  # of the frames in the mean (0: left out)

    @property
    def n_frames(self) -> int:
        return len(self.likelihoods)

    def x0(self, features: np.ndarray) -> np.ndarray:
        return np.concatenate([np.asarray(features, dtype=np.float64), self.poses[:, self.tz]])

    def posed(self, row: np.ndarray) -> np.ndarray:
        """The frames' poses with the root heights of ``row``."""
        p = self.poses.copy()
        p[:, self.tz] = row[self.n_features :]
        return p

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.atleast_2d(np.asarray(x, dtype=np.float64))
        k = self.n_frames
        verts = []
        for row in x:
            body = self.shape.make(row[: self.n_features])
            verts.append(body.pose_vertices(self.posed(row)))  # (K, V, 3)
        verts = np.stack(verts)  # (N, K, V, 3)
        out = np.empty((len(x), k))
        for f, lik in enumerate(self.likelihoods):
            out[:, f] = lik.energy_from_screen(project_vertices(verts[:, f], self.cameras))
        self.per_frame = out
        w = np.asarray(self.weights, dtype=np.float64)
        return out @ w / w.sum()


@dataclass(frozen=True)
class ShapeFitSettings:
    """Budget of :func:`fit_shape`: ``rounds`` of a shape step of ``evals`` bodies (CMA-ES, initial
    step ``sigma`` times each feature's range in the first round, ``sigma / 3`` after; the root
    heights ``sigma_tz`` metres), then a height profile (:func:`height_profile`) with ``points``
    heights ``probe`` metres apart in the first round (``probe / 2`` in the second, and so on; 0: no
    profile), every frame's pose refitted at each."""

    rounds: int = 2
    evals: int = 600
    probe: float = 0.04
    sigma: float = 0.15
    sigma_tz: float = 0.02
    tz_range: float = 0.15
    points: int = PROFILE_POINTS

    def __post_init__(self) -> None:
        if self.rounds < 1:
            raise InputError(f"must be at least 1, got {self.rounds}", field="shape_rounds")
        if self.evals < MIN_SHAPE_EVALS:
            raise InputError(f"must be at least {MIN_SHAPE_EVALS}, got {self.evals}", field="shape_evals")
        if not 0.0 <= self.probe <= MAX_PROBE:
            raise InputError(f"must be in [0, {MAX_PROBE}] m, got {self.probe}", field="shape_probe")
        if self.points < 3 or self.points % 2 == 0:
            raise InputError(f"must be odd and at least 3, got {self.points}", field="points")


def parabola_minimum(x: np.ndarray, y: np.ndarray) -> float | None:
    """Where the least-squares parabola through ``(x, y)`` has its minimum, or None where it opens
    downwards or the minimum lies outside ``[min x, max x]``."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if len(x) < 3:
        return None
    c = x.mean()
    a, b, _ = np.polyfit(x - c, y, 2)
    if not a > 0:
        return None
    v = c - b / (2.0 * a)
    return float(v) if x.min() <= v <= x.max() else None


def robust_frames(per_frame: np.ndarray, factor: float = OUTLIER_FACTOR) -> np.ndarray:
    """(K,) bool: the frames whose energy is at most ``factor`` times the median of the frames'.

    A frame whose pose the hierarchy missed (a leg crossed over, an arm inside the torso) fits its
    silhouettes several times worse than the others (jumps_B frame 51: XOR 0.32 against 0.06-0.11
    for the other frames and for the true body in the true pose on every frame); a body fitted to it
    grows to cover the missed limb (benchmarks/init/README.md). Such frames are left out of the shape.
    """
    e = np.asarray(per_frame, dtype=np.float64)
    med = float(np.median(e))
    return e <= factor * med if med > 0 else np.ones(len(e), dtype=bool)


@dataclass
class Profile:
    """The joint energy along the height (:func:`height_profile`): ``heights`` (P,) metres, ``energies``
    (P,), ``poses`` (P, K, D), ``per_frame`` (P, K); ``best`` the index of the chosen height."""

    heights: list[float] = field(default_factory=list)
    energies: list[float] = field(default_factory=list)
    poses: list[np.ndarray] = field(default_factory=list)
    per_frame: list[np.ndarray] = field(default_factory=list)
    vertex: float | None = None
    best: int = 0


def height_profile(
    energy: JointShapeEnergy,
    features: np.ndarray,
    step: float,
    points: int,
    posed_at: Callable[[np.ndarray], tuple[np.ndarray, float, np.ndarray]],
    max_shift: float = MAX_PROBE,
) -> Profile:
    """The joint energy as a function of the height feature, the other features held and every
    frame's pose refitted at each height (``posed_at(features) -> (poses, energy, per_frame)``).

    ``points`` heights ``step`` apart centred on the current one; while the lowest is at an end
    (and the shape space's bound is not), the stencil moves there (up to ``max_shift`` from the
    start). The height is then the minimum of the least-squares parabola through the ``points``
    heights around the lowest (the lowest sample where it has no minimum among them), the poses
    refitted there.

    Why a profile: the poses fitted on a body make up for its height (a short body reaches the
    outline with straighter legs and a tilted pelvis), so with the poses held the shape step keeps
    the height it started from, and a few probes move it in whole steps (before: +-4 cm, then +-8 or
    +-2: jumps_B ended 1.1 cm tall, armup_C 3 cm short). The parabola reads the minimum between the
    steps; its points share the pose refits' random numbers, so their differences are the height's.
    """
    shape = energy.shape
    h = shape.names.index("height")
    lo, hi = float(shape.lower[h]), float(shape.upper[h])
    prof = Profile()
    done: dict[float, int] = {}

    def at(height: float) -> int:
        height = float(np.clip(height, lo, hi))
        key = round(height, 5)
        if key not in done:
            f = features.copy()
            f[h] = height
            poses, e, per = posed_at(f)
            done[key] = len(prof.heights)
            prof.heights.append(height)
            prof.energies.append(float(e))
            prof.poses.append(poses)
            prof.per_frame.append(per)
        return done[key]

    start = float(features[h])
    centre = start
    half = (points - 1) // 2
    while True:
        idx = [at(centre + j * step) for j in range(-half, half + 1)]
        best = min(idx, key=lambda i: prof.energies[i])
        hb = prof.heights[best]
        at_end = best in (idx[0], idx[-1]) and lo + 1e-6 < hb < hi - 1e-6
        if not at_end or abs(hb - start) + half * step > max_shift + 1e-9:
            break
        centre = hb
    near = sorted(range(len(prof.heights)), key=lambda i: abs(prof.heights[i] - hb))[:points]
    xs, ys = np.array(prof.heights)[near], np.array(prof.energies)[near]
    v = parabola_minimum(xs, ys)
    prof.best = best
    if v is not None:
        # the vertex, whatever its own energy: the held poses were fitted (searched wide) on the
        # centre's body and only adjusted in small ranges elsewhere, so single samples favour the
        # centre (armup_C, round 2: centre 1.485 m at 0.1440, the vertex 1.497 m at 0.1459; true 1.500)
        prof.vertex = v
        prof.best = at(v)
    return prof


def _poser(
    energy: JointShapeEnergy,
    refine_pose: Callable[..., tuple[np.ndarray, float]],
    held: np.ndarray,
    features: np.ndarray,
    used: np.ndarray,
    seeds: np.ndarray,
) -> Callable[[np.ndarray], tuple[np.ndarray, float, np.ndarray]]:
    """``posed_at(features) -> (poses, joint energy, per-frame energies)`` for :func:`height_profile`:
    the ``held`` poses (fitted on the body of ``features``) with the hips moved by the change of the
    rest hips' height, then the ``used`` frames refitted, frame k with the generator ``seeds[k]``."""
    hips = energy.shape.make(features).skeleton.rest_positions[0, 2]

    def posed_at(f: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
        body = energy.shape.make(f)
        poses = held.copy()
        poses[:, energy.tz] -= body.skeleton.rest_positions[0, 2] - hips
        for k in np.flatnonzero(used):
            poses[k] = refine_pose(int(k), body, poses[k], np.random.default_rng(seeds[k]))[0]
        energy.poses = poses
        e = float(energy(energy.x0(f)[None])[0])
        return poses, e, energy.per_frame[0].copy()

    return posed_at


def fit_shape(
    energy: JointShapeEnergy,
    features: np.ndarray,
    settings: ShapeFitSettings,
    rng: np.random.Generator,
    refine_pose: Callable[..., tuple[np.ndarray, float]] | None = None,
    on_round: Callable[[int, np.ndarray, np.ndarray, np.ndarray], None] | None = None,
) -> tuple[np.ndarray, np.ndarray, list[dict]]:
    """Rounds of: the shape step (CMA-ES on ``energy`` with the poses held, root heights free), then
    the height profile (:func:`height_profile`: ``refine_pose(k, body, pose, rng, local=True) ->
    (pose, energy)`` for every frame k at each height tried, a search in small ranges); the height of
    least joint energy wins, and the profile's step halves every round. Every round after the first
    starts with every frame's pose searched wide (``local=False``) on the last round's body.

    Frames whose pose fits several times worse than the others' (:func:`robust_frames`, after the
    pose fits and after every round) are left out of the shape step and of the profile: their
    weight in ``energy`` is 0 and their poses are refitted on the final body only.

    Returns the features, the (K, D) poses and one record per round: the joint energy after the shape
    step and after the profile, the profile's heights and energies, the per-frame energies, the
    frames left out, the features and the evaluations of the shape step. ``on_round(round, features,
    poses, per_frame_energies)`` is called after every round.
    """
    shape = energy.shape
    features = np.clip(np.asarray(features, dtype=np.float64), shape.lower, shape.upper)
    span = shape.upper - shape.lower
    h = shape.names.index("height") if "height" in shape.names else None
    step = settings.probe if (refine_pose is not None and h is not None) else 0.0
    records: list[dict] = []
    k_all = energy.n_frames
    energy(energy.x0(features)[None])
    used = robust_frames(energy.per_frame[0])
    for r in range(settings.rounds):
        if r > 0 and refine_pose is not None:
            # every frame's pose searched wide again on the body of the last round: the poses were
            # fitted on the start body, which may be 10 cm off, and a small range keeps them there
            body = shape.make(features)
            energy.poses = np.stack(
                [refine_pose(k, body, energy.poses[k], rng, local=False)[0] for k in range(k_all)]
            )
            energy(energy.x0(features)[None])
            used = robust_frames(energy.per_frame[0])
        energy.weights = used.astype(np.float64)
        left_out = [k for k in range(k_all) if not used[k]]
        if left_out:
            per = energy.per_frame[0]
            log.info("shape round %d: frames %s left out (energy %s, median %.4f)", r + 1, left_out,
                     np.round(per[left_out], 4), float(np.median(per)))  # fmt: skip
        x0 = energy.x0(features)
        tz0 = energy.poses[:, energy.tz]
        lo = np.concatenate([shape.lower, tz0 - settings.tz_range])
        hi = np.concatenate([shape.upper, tz0 + settings.tz_range])
        sigma_f = settings.sigma if r == 0 else settings.sigma / 3.0
        sigma = np.concatenate([sigma_f * span, np.full(k_all, settings.sigma_tz)])
        e0 = float(energy(x0[None])[0])
        res = CMAES().run(energy, x0, sigma**2, budget=settings.evals, bounds=Bounds(lo, hi), rng=rng)
        if res.energy < e0:
            features = np.asarray(res.x[: energy.n_features], dtype=np.float64)
            energy.poses = energy.posed(res.x)
        e_shape = float(energy(energy.x0(features)[None])[0])
        per_shape = energy.per_frame[0].copy()
        held = energy.poses.copy()
        profile_rec: list[dict] = []
        if step > 0:
            seeds = rng.integers(0, 2**63, size=k_all)  # common random numbers along the profile
            posed_at = _poser(energy, refine_pose, held, features, used, seeds)
            prof = height_profile(energy, features, step, settings.points, posed_at)
            features = features.copy()
            features[h] = prof.heights[prof.best]
            energy.poses = prof.poses[prof.best]
            profile_rec = [{"height": float(a), "energy": float(b)} for a, b in
                           zip(prof.heights, prof.energies, strict=True)]  # fmt: skip
            log.info("shape round %d: height profile %s -> %.3f m (parabola %s)", r + 1,
                     ", ".join(f"{p['height']:.3f} m: {p['energy']:.4f}" for p in profile_rec), features[h],
                     "-" if prof.vertex is None else f"{prof.vertex:.3f} m")  # fmt: skip
            step /= 2.0
        last = r == settings.rounds - 1
        if last and left_out and refine_pose is not None:
            # the frames left out get their poses on the final body (they take no part in the shape)
            body = shape.make(features)
            poses = energy.poses.copy()
            for k in left_out:
                poses[k] = refine_pose(k, body, poses[k], rng, local=False)[0]
            energy.poses = poses
        e_pose = float(energy(energy.x0(features)[None])[0])
        per_frame = energy.per_frame[0].copy()
        records.append(
            {
                "round": r + 1,
                "energy_before": e0,
                "energy_shape": e_shape,
                "energy": e_pose,
                "profile": profile_rec,
                "left_out": left_out,
                "per_frame_shape": [float(e) for e in per_shape],
                "per_frame": [float(e) for e in per_frame],
                "features": dict(zip(shape.names, map(float, features), strict=True)),
                "evals": int(res.n_evals),
            }
        )
        log.info("shape round %d: joint energy %.4f -> %.4f (shape) -> %.4f (poses)", r + 1, e0, e_shape,
                 e_pose)  # fmt: skip
        if on_round is not None:
            on_round(r + 1, features, energy.poses.copy(), per_frame)
        used = robust_frames(per_frame)
    energy.weights = np.ones(k_all)
    return features, energy.poses.copy(), records
