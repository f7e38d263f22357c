"""Sequential Bayesian tracking of the 25-DOF pose (thesis chapter 3, Alg. 5 / Alg. 9).

Per frame ``t``:

1. **Predict** with the temporal model ``p(x_t | x_{t-1})``: a random walk whose per-DOF standard
   deviations form the base perturbation covariance ``P_0`` (``constant_velocity`` additionally shifts
   the carried particles by the last frame-to-frame change).
2. **Update** by an optimiser over the image likelihood of the frame, ``particles x layers``
   evaluations, joint limits enforced by reflection (pipeline/optimise/bounds.py): CMA-ES (Alg. 8,
   the default: a population of ``popsize`` for ``particles x layers / popsize`` generations,
   restarted every frame from the last estimate with the blended covariance), the annealed particle
   filter (Alg. 5) or CMA-Annealing (Alg. 9). The likelihood follows the annealing layer (relaxation
   width 6.1, gradual sampling 6.4, compressive sparsity 7.3); CMA-ES walks through the layers in
   its first generations, one per generation, and spends the rest at the sharpest (splitting the
   generations evenly over the layers did worse on the demo walk: 21 / 28 mm against 18 / 25 mm
   for seeds 0 / 1). CMA-ES is the default because it tracks far better at the same budget:
   on the demo walk from the true first pose, 200 x 10 evaluations per frame, 18 mm over 24 frames
   against 84 mm over 12 frames for CMA-Annealing (which drifts from the second frame on).
3. **Estimate** the pose as the weighted posterior mean of the final particles, rotation-aware: each
   3-DOF joint is averaged as a rotation (quaternion mean) and turned back into the joint's angles near
   the best particle; hinges and translations are averaged directly. The weighted spread of the
   particles is kept per DOF as the frame's uncertainty.

With 2D landmarks (``SESSION/keypoints/``, ``mocap segment``) the tracker can add the keypoint term
(``--likelihood silhouette+keypoints``) and re-initialises a lost frame (issue #15): when the tracked
pose's median landmark distance exceeds ``reinit_share`` of the image diagonal, or its energy exceeds
``reinit_energy`` times the median of the frames so far, the frame is searched again from the pose
seeded by the triangulated landmarks (:mod:`pipeline.track.keypoint_seed`) and the better result kept.
The root translation never leaves the box that at least two cameras see at pelvis height.

Without landmarks a frame that drifts off the performer is **searched again from turned headings**
(``recover``, issue 16 item 4): when its final-layer energy exceeds ``recover_energy`` times the
median energy of the frames this pass tracked before it (raised to the energy of a frame searched
again in vain while the rise lasts: :class:`DriftWatch`), the frame's search (the same optimiser and
budget, a fresh start from ``P_0``) is run again from the estimate turned about the vertical by each
of ``recover_headings``, and the lowest final-layer energy wins (the old estimate included, so a
recovery never raises the frame's energy). This is the recursive filter's prediction step given
more than one hypothesis when the one it had failed (chapter 3: the posterior is multimodal; 4.4.2
starts the torso from several headings for the same reason). Measured on the widened raster set
(benchmarks/track/README.md, "The widened set"): in a fast half-turn the search lags behind the
turning body (the random walk's ``root_r`` step is 0.06 rad a frame, the turn up to 0.13), and once
the heading is 20-30 degrees behind, the silhouettes pull the limbs into a wrong fit that the next
frames keep; the true pose's energy is then far lower than the tracked one's (0.26 against 0.80 at
turn_E_beige's frame 29), so it is the search, not the likelihood, that fails, and the energy rise
shows it. The thesis tracks the one hypothesis forwards; this search beyond it took turn_E_beige from
86.0 to 23.3 mm and turnback_G from 71.5 to 32.6 mm (silhouettes + CIEDE2000), at four more frame
budgets on a drifting frame only.

Every frame's arms are also **searched again from a grid of starts** (``limb_search``, beyond the
thesis; :mod:`pipeline.track.limb_search`): before the drift test, each arm of the estimate is
moved to the ``(limb_cells + 1) ** 3`` starts of the joint-limit grid that init's stage 5b uses (over
the shoulder's abduction and flexion and the elbow; the shoulder's twist held where the frame left
it), scored at the widest layer; where the best start scores below the arm as tracked, it is fitted
by a small CMA-ES over the arm's four DOFs (``limb_evals`` evaluations through the layers) and kept
where the final-layer energy is lower; the carried state moves with it. A lost forearm is a
search failure, not a likelihood one: on walk_A the tracker lost the right arm over frames 38-50
(50-57 mm MPJPE) while the tracked pose with the true arm's DOFs scores lower on every one of those
frames (0.53-0.61 against 0.59-0.71), and the random walk's step (0.05-0.1 rad a frame) does not
jump back. On those frames the grid puts the arm back (54-56 -> 19-24 mm); the grid over all four DOFs
(255 starts an arm) does the same, at twice the cost. The cost is 130 evaluations a frame searched (the
two grids, 6 % of 2000) plus 160 per arm whose gate opens; by default every second frame is searched
(``limb_every = 2``): a lost arm stays lost for many frames, and on the four sessions and the widened
set every second frame did as well as every frame (20.6 against 21.3 mm and 27.0 against 27.5 mm;
22.4 and 30.4 without the search) at half the cost (benchmarks/track/README.md, "Session 9").

Every frame is followed by a checkpoint (``OUT/checkpoint.npz``, written atomically, results only:
the same bytes whenever the results are the same; its wall-clock seconds go to ``OUT/timings.json``);
``resume`` continues from it and gives the same result as an uninterrupted run, because each frame's
random numbers come from its own generator ``default_rng([seed, frame])``. The checkpoint holds the
settings' fingerprint (seed included), and a resume with other settings is refused.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
import zipfile
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from pipeline.body.kinematics import pose_mean
from pipeline.body.limits import load_joint_limits
from pipeline.body.loader import Body
from pipeline.core.atomic import atomic_write, save_npz
from pipeline.core.errors import InputError
from pipeline.core.progress import Progress, report
from pipeline.observe import SILHOUETTE_SOURCES
from pipeline.observe.keypoints import SessionKeypoints
from pipeline.observe.landmark_model import default_offsets
from pipeline.observe.likelihood import (
    LIKELIHOODS,
    KeypointReprojection,
    Likelihood,
    WeightedSum,
    landmark_pixel_errors,
    landmark_targets,
    make_likelihood,
)
from pipeline.observe.observations import Observer
from pipeline.optimise import (
    CMAES,
    METHODS,
    TRACKER_METHODS,
    Bounds,
    Optimiser,
    SequentialOptimiser,
    TangentPerturbation,
    TrackingState,
)
from pipeline.render.scene import Scene
from pipeline.track.keypoint_seed import frame_landmarks, root_bounds, seed_pose
from pipeline.track.limb_search import LIMBS, SubsetEnergy, limb_groups, limb_restarts

log = logging.getLogger(__name__)

OPTIMISERS = TRACKER_METHODS  # the registry's tracker methods (pipeline.optimise.METHODS)

# Random-walk standard deviation per DOF group at 30 fps (scaled by fps ratio and noise_scale).
SIGMA_30FPS = {
    "root_t": 0.04,  # metres
    "root_r": 0.06,  # radians
    "neck": 0.08,
    "shoulder": 0.15,
    "elbow": 0.2,
    "hip": 0.12,
    "knee": 0.2,
}


def _dof_group(name: str) -> str:
    if name.startswith("root_t"):
        return "root_t"
    if name.startswith("root_"):
        return "root_r"
    for key in ("neck", "shoulder", "elbow", "hip", "knee"):
        if key in name:
            return key
    return "neck"


def parse_likelihoods(text: str | Sequence[str]) -> tuple[str, ...]:
    """``"silhouette+colour"`` (or a list) -> validated names."""
    names = tuple(n.strip() for n in (text.replace(",", "+").split("+") if isinstance(text, str) else text))
    names = tuple(n for n in names if n)
    if not names:
        raise InputError("no likelihood given", field="likelihood")
    for n in names:
        if n not in LIKELIHOODS:
            raise InputError(
                f"unknown likelihood {n!r}; choose from {', '.join(LIKELIHOODS)}", field="likelihood"
            )
    return names


@dataclass(frozen=True)
class TrackConfig:
    """Settings of a tracking run (defaults: the thesis' 200 particles x 10 layers).

    Attributes
    ----------
    particles : particles per layer.
    layers : annealing layers per frame (evaluations per frame = particles x layers).
    likelihoods : names from :data:`pipeline.observe.likelihood.LIKELIHOODS`, summed with their weights.
    optimiser : a name of :data:`OPTIMISERS`: ``"cmaes"`` (Alg. 8), ``"cma_annealing"`` (Alg. 9 as
        written), ``"cma_annealing_first"`` (Alg. 9 as first read) or ``"apf"`` (Alg. 5).
    popsize : CMA-ES population per generation (``cmaes``, and any method whose population is a
        ``popsize``; the budget stays particles x layers).
    temporal : ``"random_walk"`` or ``"constant_velocity"``.
    noise_scale : multiplies the random-walk standard deviations.
    beta : across-frame covariance blend of Alg. 9, ``P_{0,t} = beta P_{0,t-1} + (1 - beta) P_0``.
    estimate : ``"mean"`` (weighted posterior mean, rotation-aware) or ``"best"`` (best particle).
    long_side : tracking image resolution (longer side, pixels).
    perturbation : ``"additive"`` (Gaussian noise on the angles) or ``"tangent"`` (3-DOF joints turned
        in the tangent space of their rotation, A.4.4).
    seed : random seed; frame ``t`` uses ``default_rng([seed, t])``.
    silhouettes : where the observed silhouettes come from, one of
        :data:`pipeline.observe.observations.SILHOUETTE_SOURCES` (``auto``: each camera's masks where
        present, else its clean plate, else the temporal median).
    reinit : re-initialise lost frames from the landmark seed (needs ``SESSION/keypoints/``).
    reinit_share : a frame is lost when its median landmark distance exceeds this share of the
        image diagonal (0.03: 66 px at 1080x1920, about 16 cm at 3.5 m) ...
    reinit_energy : ... or its energy this many times the median energy of the frames before.
    recover : search a drifting frame again from turned headings (module docstring); used where the
        landmark re-initialisation is not (no landmarks, or ``reinit`` off).
    recover_energy : a frame drifts when its energy exceeds this many times the median energy of the
        frames this pass tracked before it (at least two of them), or of the last frame searched again
        in vain while the energy stays above that median (:class:`DriftWatch`).
    recover_headings : radians; the turns about the vertical the frame is searched again from.
    limb_search : limbs (keys of :data:`pipeline.track.limb_search.LIMBS`) searched again on every
        frame from a grid over their joint limits (module docstring); ``()``: none, the thesis' tracker.
    limb_every : the limb search runs on every ``limb_every``-th frame of a pass (the anchor's first);
        2, the default, tracked as well as 1 on the four sessions and the widened set at half the cost.
    limb_cells : grid cells per DOF of a limb (``(cells + 1) ** 3`` starts over the ball joint's
        bend and the hinge, the twist held where the frame left it; one evaluation each).
    limb_evals : evaluations of a limb's fit from its best start (CMA-ES over the limb's four DOFs).
    """

    particles: int = 200
    layers: int = 10
    likelihoods: tuple[str, ...] = ("silhouette",)
    optimiser: str = "cmaes"
    popsize: int = 40
    temporal: str = "random_walk"
    noise_scale: float = 1.0
    beta: float = 0.5
    estimate: str = "mean"
    long_side: int = 320
    perturbation: str = "additive"
    seed: int = 0
    silhouettes: str = "auto"
    reinit: bool = True
    reinit_share: float = 0.03
    reinit_energy: float = 3.0
    recover: bool = True
    recover_energy: float = 1.3
    recover_headings: tuple[float, ...] = (-np.pi / 4, -np.pi / 8, np.pi / 8, np.pi / 4)
    limb_search: tuple[str, ...] = ("l_shoulder", "r_shoulder")
    limb_every: int = 2
    limb_cells: int = 3
    limb_evals: int = 160

    def __post_init__(self) -> None:
        if self.silhouettes not in SILHOUETTE_SOURCES:
            raise InputError(f"must be one of {', '.join(SILHOUETTE_SOURCES)}, not {self.silhouettes!r}",
                             field="silhouettes")
        if not 2 <= self.particles <= 100_000:
            raise InputError(f"must be in [2, 100000], got {self.particles}", field="particles")
        if not 1 <= self.layers <= 1000:
            raise InputError(f"must be in [1, 1000], got {self.layers}", field="layers")
        object.__setattr__(self, "likelihoods", parse_likelihoods(self.likelihoods))
        if self.optimiser not in OPTIMISERS:
            raise InputError(
                f"must be one of {', '.join(OPTIMISERS)}, not {self.optimiser!r}", field="optimiser"
            )
        if not 2 <= self.popsize <= self.particles * self.layers:
            raise InputError(
                f"must be in [2, particles x layers = {self.particles * self.layers}], got {self.popsize}",
                field="popsize",
            )
        if self.temporal not in ("random_walk", "constant_velocity"):
            raise InputError(
                f"must be 'random_walk' or 'constant_velocity', not {self.temporal!r}", field="temporal"
            )
        if self.estimate not in ("mean", "best"):
            raise InputError(f"must be 'mean' or 'best', not {self.estimate!r}", field="estimate")
        if self.perturbation not in ("additive", "tangent"):
            raise InputError(
                f"must be 'additive' or 'tangent', not {self.perturbation!r}", field="perturbation"
            )
        if not self.noise_scale > 0:
            raise InputError(f"must be positive, got {self.noise_scale}", field="noise_scale")
        if not (self.reinit_share > 0 and self.reinit_energy > 1):
            raise InputError("reinit_share must be > 0 and reinit_energy > 1", field="reinit")
        object.__setattr__(self, "recover_headings", tuple(float(a) for a in self.recover_headings))
        if not self.recover_energy > 1 or not all(np.isfinite(self.recover_headings)):
            raise InputError("recover_energy must be > 1 and recover_headings finite", field="recover")
        object.__setattr__(self, "limb_search", tuple(str(j) for j in self.limb_search))
        unknown = [j for j in self.limb_search if j not in LIMBS]
        if unknown or len(set(self.limb_search)) != len(self.limb_search):
            raise InputError(f"limbs must be distinct names from {', '.join(LIMBS)}; got {self.limb_search}",
                             field="limb_search")  # fmt: skip
        if not 1 <= self.limb_every <= 1000:
            raise InputError(f"must be in [1, 1000], got {self.limb_every}", field="limb_every")
        if not 1 <= self.limb_cells <= 4:
            raise InputError(f"must be in [1, 4], got {self.limb_cells}", field="limb_cells")
        if not 8 <= self.limb_evals <= 100_000:
            raise InputError(f"must be in [8, 100000], got {self.limb_evals}", field="limb_evals")

    @property
    def cmaes_popsize(self) -> int:
        """The CMA-ES population used: ``popsize``, smaller where the budget would give under four
        generations."""
        return max(2, min(self.popsize, self.particles * self.layers // 4))

    @property
    def needs_keypoints(self) -> bool:
        return any(LIKELIHOODS[n].keypoints for n in self.likelihoods)

    @property
    def needs_colour(self) -> bool:
        return any(LIKELIHOODS[n].colour for n in self.likelihoods)

    def fingerprint(self) -> str:
        """A hash of the settings that change results (resume refuses a different one)."""
        return hashlib.sha256(json.dumps(asdict(self), sort_keys=True).encode()).hexdigest()[:16]


class LayeredEnergy:
    """Batched energy for the optimiser that moves the likelihood to layer ``m`` on its m-th call.

    The annealed optimisers evaluate one batch of particles per layer, so the call count is the layer.
    CMA-ES evaluates one batch per generation: its first ``layers`` generations walk through the
    schedule and the rest stay at the last (sharpest) layer.
    """

    def __init__(self, likelihood: Likelihood, layers: int | None = None) -> None:
        self.likelihood = likelihood
        self.calls = 0
        self.layers = layers

    def __call__(self, poses: np.ndarray) -> np.ndarray:
        # past the last layer the settings stay (set_layer would redo the same relaxation maps, or
        # draw a new compressive measurement matrix every generation)
        if self.layers is None or self.calls < self.layers:
            self.likelihood.set_layer(self.calls)
        self.calls += 1
        return self.likelihood(poses)


def joint_perturbation(skeleton) -> TangentPerturbation:
    """Perturb every 3-DOF joint in the tangent space of its current rotation (A.4.4), not additively
    on its Euler angles; translations and hinges stay additive."""
    triples, orders, signs = [], [], []
    for dofs in skeleton.joint_dofs:
        if len(dofs) == 3:
            triples.append(tuple(dofs))
            orders.append("".join("XYZ"[skeleton.dofs[d].axis] for d in dofs))
            signs.append(tuple(skeleton.dofs[d].sign for d in dofs))
    return TangentPerturbation(tuple(triples), orders=tuple(orders), signs=tuple(signs))


def weighted_spread(particles: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(D,) weighted standard deviation of the particles per DOF."""
    w = weights / weights.sum()
    mu = w @ particles
    return np.sqrt(np.maximum(w @ (particles - mu) ** 2, 0.0))


@dataclass
class TrackRecord:
    """What a run produced so far (also the checkpoint's content)."""

    frames: list[int] = field(default_factory=list)
    poses: list[np.ndarray] = field(default_factory=list)
    best: list[np.ndarray] = field(default_factory=list)
    spread: list[np.ndarray] = field(default_factory=list)
    energy: list[float] = field(default_factory=list)
    evals: list[int] = field(default_factory=list)
    seconds: list[float] = field(default_factory=list)
    reinitialised: list[bool] = field(default_factory=list)  # searched again from the landmark seed
    recovered: list[bool] = field(default_factory=list)  # searched again from turned headings, kept

    def arrays(self, dim: int) -> dict[str, np.ndarray]:
        def stack(x: list[np.ndarray]) -> np.ndarray:
            return np.stack(x) if x else np.zeros((0, dim))

        return {
            "frames": np.asarray(self.frames, dtype=np.int64),
            "poses": stack(self.poses),
            "best": stack(self.best),
            "spread": stack(self.spread),
            "energy": np.asarray(self.energy, dtype=np.float64),
            "evals": np.asarray(self.evals, dtype=np.int64),
            "seconds": np.asarray(self.seconds, dtype=np.float64),
            "reinitialised": np.asarray(self.reinitialised, dtype=bool),
            "recovered": np.asarray(self.recovered, dtype=bool),
        }

    def reordered(self, frames: Sequence[int]) -> TrackRecord:
        """The record with its rows in the order of ``frames`` (each a frame of the record)."""
        row = {f: i for i, f in enumerate(self.frames)}
        idx = [row[int(f)] for f in frames]
        return TrackRecord(*([getattr(self, name)[i] for i in idx] for name in _RECORD_FIELDS))

    @classmethod
    def from_arrays(cls, z: dict[str, np.ndarray]) -> TrackRecord:
        n = len(z["frames"])
        return cls(
            frames=[int(f) for f in z["frames"]],
            poses=list(z["poses"]),
            best=list(z["best"]),
            spread=list(z["spread"]),
            energy=[float(e) for e in z["energy"]],
            evals=[int(e) for e in z["evals"]],
            seconds=[float(s) for s in z["seconds"]],
            reinitialised=[bool(r) for r in z["reinitialised"]] if "reinitialised" in z else [False] * n,
            recovered=[bool(r) for r in z["recovered"]] if "recovered" in z else [False] * n,
        )


_RECORD_FIELDS = ("frames", "poses", "best", "spread", "energy", "evals", "seconds", "reinitialised",
                  "recovered")


class Tracker:
    """Tracks a body through a session's frames (module docstring).

    Parameters
    ----------
    observer : the session's frames at tracking resolution (:class:`Observer`).
    body : the subject (skeleton + tracking mesh, initial pose).
    config : :class:`TrackConfig`.
    fps : the session's frame rate (scales the random walk); 30 if unknown.
    model_colours : (V, 3) CIELab colours of the mesh vertices (colour likelihoods); when ``None`` and
        colour is needed they are blended from the first tracked frame at the initial pose.
    keypoints : the session's 2D landmarks (the keypoint term, re-initialisation), or None.
    offsets : (L, 3) the subject's landmark offsets (``SUBJECT/keypoint_offsets.npz``), default
        :func:`~pipeline.observe.landmark_model.default_offsets`.
    """

    def __init__(
        self,
        observer: Observer,
        body: Body,
        config: TrackConfig,
        *,
        fps: float | None = None,
        model_colours: np.ndarray | None = None,
        keypoints: SessionKeypoints | None = None,
        offsets: np.ndarray | None = None,
    ) -> None:
        if config.needs_keypoints and keypoints is None:
            raise InputError(
                "--likelihood keypoints needs SESSION/keypoints/<cam>.npz: run `mocap segment SESSION` first",
                path=observer.session.root,
            )
        self.observer = observer
        self.keypoints = keypoints
        self.offsets = default_offsets(body.skeleton) if offsets is None else np.asarray(offsets)
        self.reinitialised: list[int] = []
        self.body = body
        self.config = config
        self.fps = float(fps or 30.0)
        sk = body.skeleton
        limits = load_joint_limits(sk)
        # the root stays where two cameras see it (a body whose evidence is lost drifted 9 m before)
        self.bounds = root_bounds(Bounds(limits.lower, limits.upper), sk, observer.session.cameras)
        sig = (
            np.array([SIGMA_30FPS[_dof_group(d.name)] for d in sk.dofs])
            * config.noise_scale
            * 30.0
            / self.fps
        )
        self.P0 = np.diag(sig**2)
        self.model_colours = model_colours
        self.faces = np.ascontiguousarray(body.mesh.faces)
        # a closed surface: front faces only, the same images at about half the raster cost
        self.cull = body.mesh.is_closed

    def _optimiser(self) -> Optimiser:
        """The configured method from the registry, its other parameters at their defaults: a
        generation of ``cmaes_popsize`` samples, or ``particles`` particles per layer."""
        method = METHODS[self.config.optimiser]
        cfg = self.config
        return method.make(cfg.cmaes_popsize if method.population == "popsize" else cfg.particles)

    def likelihood(self, frame: int) -> Likelihood:
        """The combined likelihood of one frame."""
        obs = self.observer.observe(frame, colour=self.config.needs_colour)
        if self.config.needs_colour and self.model_colours is None:
            self.model_colours = self._blend_colours(obs)
        scene = Scene(self.body.pose_vertices, self.observer.cameras, self.faces, colours=self.model_colours,
                      cull_backfaces=self.cull)
        terms = []
        for name in self.config.likelihoods:
            extra = self._keypoint_arguments(frame) if LIKELIHOODS[name].keypoints else {}
            lik = make_likelihood(name, obs, scene, layers=self.config.layers, **extra)
            terms.append((LIKELIHOODS[name].weight, lik))
        return terms[0][1] if len(terms) == 1 and terms[0][0] == 1.0 else WeightedSum(terms)

    def _keypoint_arguments(self, frame: int) -> dict:
        xy, vis = self.keypoints.frame(frame)
        return {"xy": xy, "visibility": vis, "cameras": self.observer.session.cameras,
                "skeleton": self.body.skeleton, "offsets": self.offsets}

    def keypoint_errors(self, poses: np.ndarray, frame: int) -> np.ndarray:
        """(N, Vw, L) full-resolution pixel distances of the model's landmark points (NaN: unused).
        No image is read (the frame's landmarks and the cameras are all it takes)."""
        a = self._keypoint_arguments(frame)
        observed, weights = landmark_targets(a["xy"], a["visibility"])
        return landmark_pixel_errors(poses, observed, weights, a["cameras"], a["skeleton"], a["offsets"])

    def _lost(self, pose: np.ndarray, frame: int, energy: float, history: list[float]) -> bool:
        err = self.keypoint_errors(pose[None], frame)[0]
        diag = np.array([float(np.hypot(*c.size)) for c in self.observer.session.cameras])
        share = err / diag[:, None]
        if np.isfinite(share).sum() >= 6 and float(np.nanmedian(share)) > self.config.reinit_share:
            return True
        return len(history) >= 3 and energy > self.config.reinit_energy * float(np.median(history))

    def _reinitialise(self, seq: SequentialOptimiser, frame: int, est: np.ndarray, energy: float,
                      lik: Likelihood) -> tuple[np.ndarray, float, object] | None:
        """Search ``frame`` again from the landmark seed; the result if it is better, else None.

        Better means a lower frame energy plus keypoint term (the term is added for the comparison
        when the tracker's likelihood lacks it: silhouettes alone cannot tell a body turned round)."""
        points = frame_landmarks(self.keypoints, self.observer.session.cameras, frame)
        seeded = seed_pose(self.body.skeleton, points, self.offsets, self.bounds, start=est)
        if seeded is None:
            return None
        kept_state, kept_x0 = seq.state, seq.x0
        seq.state, seq.x0 = None, seeded[0]
        rng = np.random.default_rng([self.config.seed, frame, 1])
        res = seq.step(LayeredEnergy(lik, self.config.layers), rng=rng)
        seq.x0 = kept_x0
        new = self._estimate(res)
        lik.set_layer(self.config.layers - 1)
        e = float(lik(new[None])[0])
        extra = 0.0, 0.0
        if not self.config.needs_keypoints:
            scene = Scene(self.body.pose_vertices, self.observer.cameras, self.faces,
                          cull_backfaces=self.cull)
            kp = KeypointReprojection(lik.obs, scene, **self._keypoint_arguments(frame))
            kp.set_layer(self.config.layers - 1)
            w = LIKELIHOODS["keypoints"].weight
            k_old, k_new = kp(np.stack([est, new]))
            extra = w * float(k_old), w * float(k_new)
        if e + extra[1] >= energy + extra[0]:
            seq.state = kept_state
            return None
        seq.state = replace(seq.state, frame=(kept_state.frame if kept_state is not None else 0) + 1)
        return new, e, res

    def _recover(self, seq: SequentialOptimiser, frame: int, est: np.ndarray, energy: float,
                 lik: Likelihood) -> tuple[tuple[np.ndarray, float, object] | None, int]:
        """Search ``frame`` again from ``est`` turned about the vertical by each of the configured
        headings (fresh starts from ``P_0``, the frame's budget each); the best result if its
        final-layer energy is below ``energy`` (else None), and the evaluations spent."""
        after, kept_x0 = seq.state, seq.x0
        yaw = [d.name for d in self.body.skeleton.dofs].index("root_yaw")
        best, spent = None, 0
        for k, turn in enumerate(self.config.recover_headings):
            start = est.copy()
            start[yaw] += turn
            seq.state, seq.x0 = None, self.bounds.apply(start[None])[0]
            res = seq.step(LayeredEnergy(lik, self.config.layers),
                           rng=np.random.default_rng([self.config.seed, frame, 2, k]))  # fmt: skip
            spent += int(res.n_evals)
            new = self._estimate(res)
            lik.set_layer(self.config.layers - 1)
            e = float(lik(new[None])[0])
            if e < (energy if best is None else best[1]):
                best = (new, e, res, seq.state)
        seq.x0 = kept_x0
        if best is None:
            seq.state = after
            return None, spent
        new, e, res, state = best
        seq.state = replace(state, frame=(after.frame if after is not None else 1))
        return (new, e, res), spent

    def _limb_search(self, seq: SequentialOptimiser, frame: int, est: np.ndarray, energy: float,
                     lik: Likelihood) -> tuple[np.ndarray, float, int]:
        """Search each of ``limb_search``'s limbs of ``est`` again from a grid of starts over its joint
        limits (module docstring); the pose, its final-layer energy (never above ``energy``) and the
        evaluations spent. A changed pose moves the carried state by the same change."""
        cfg = self.config
        limbs = limb_groups(self.body.skeleton, cfg.limb_search)
        counted = _Counted(lik)
        rng = np.random.default_rng([cfg.seed, frame, 3])
        popsize = max(4, min(16, cfg.limb_evals // max(cfg.layers, 1)))

        def fit(start: np.ndarray, active: list[int], sigma: np.ndarray) -> tuple[np.ndarray, float]:
            sub = SubsetEnergy(counted, start, active)
            res = CMAES(popsize=popsize).run(
                LayeredEnergy(sub, cfg.layers), start[active], np.diag(sigma**2), budget=cfg.limb_evals,
                bounds=Bounds(self.bounds.lower[active], self.bounds.upper[active]), rng=rng,
            )  # fmt: skip
            out = start.copy()
            out[active] = res.x
            return out, float("nan")  # scored by limb_restarts at the final layer

        final = _FinalLayer(counted, cfg.layers - 1)
        names = [d.name for d in self.body.skeleton.dofs]
        held = {k for group, _ in limbs for k in group if names[k].endswith("_rotation")}  # the twist
        new, e = limb_restarts(final, counted, est, energy, limbs, fit, 1, self.bounds, cells=cfg.limb_cells,
                               held=held, gate=True, label=f"frame {frame}")  # fmt: skip
        if e < energy and seq.state is not None:
            delta = new - est
            st = seq.state
            seq.state = replace(st, x=self.bounds.apply((st.x + delta)[None])[0],
                                particles=self.bounds.apply(st.particles + delta[None]))  # fmt: skip
        lik.set_layer(cfg.layers - 1)
        return (new, e, counted.n) if e < energy else (est, energy, counted.n)

    def _estimate(self, res) -> np.ndarray:
        if self.config.estimate == "mean":
            est = pose_mean(res.particles, self.body.skeleton, res.weights)
            return self.bounds.apply(est[None])[0]
        return res.x.copy()

    def _blend_colours(self, obs) -> np.ndarray:
        from pipeline.texture.vertex_colours import vertex_colours

        verts = self.body.pose_vertices(self.body.initial_pose[None])[0]
        colours, seen = vertex_colours(verts, self.faces, self.observer.cameras, obs.lab, obs.masks)
        log.info("model colours blended from the first frame: %.0f %% of vertices seen", 100 * seen.mean())
        return colours

    def run(
        self,
        frames: Sequence[int],
        *,
        checkpoint: Path | None = None,
        resume: bool = False,
        progress: Progress | None = None,
        anchor: int | None = None,
    ) -> TrackRecord:
        """Track ``frames`` (in order); checkpoint after each; continue a checkpoint with ``resume``.

        With ``anchor`` (one of ``frames``; issue 16, item 4) the frames from the anchor on are tracked
        forwards, then those before it backwards from the anchor: the backward pass starts from the
        tracking state just after the anchor frame (as a run ``[anchor, anchor - 1, ...]`` would), so
        the anchor is tracked once; the body's ``initial_pose`` must be the anchor's pose. The record
        comes back in the order of ``frames``; the checkpoint holds it in tracking order.
        """
        frames = [int(f) for f in frames]
        if not frames:
            raise InputError("no frames to track", field="frames")
        order, split = tracking_order(frames, anchor)
        two_way = split < len(order)
        sk = self.body.skeleton
        record = TrackRecord()
        seq = SequentialOptimiser(
            self._optimiser(), self.body.initial_pose, self.P0,
            budget=self.config.particles * self.config.layers, beta=self.config.beta, bounds=self.bounds,
            perturbation=joint_perturbation(sk) if self.config.perturbation == "tangent" else None,
        )  # fmt: skip
        anchor_state, first = None, (order[0] if two_way else None)
        if resume and checkpoint is not None and checkpoint.is_file():
            record, state, anchor_state, colours = self._load_checkpoint(checkpoint, order, first)
            seq.state = state
            if colours is not None:
                self.model_colours = colours
            log.info("resuming after frame %d (%d done)", record.frames[-1], len(record.frames))
        done = set(record.frames)
        watch: DriftWatch | None = None
        warned_level = False
        for i, f in enumerate(order):
            if f in done:
                continue
            if i == split:  # the backward pass: from the state the anchor frame left
                seq.state = anchor_state
                warned_level = False
            past = list(range(i)) if i < split else [0, *range(split, i)]  # this pass's frames so far
            t0 = time.perf_counter()
            lik = self.likelihood(f)
            energy = LayeredEnergy(lik, self.config.layers)
            shift = None
            if self.config.temporal == "constant_velocity" and len(past) >= 2:
                shift = record.poses[past[-1]] - record.poses[past[-2]]
            kept_state = seq.state
            res = seq.step(energy, rng=np.random.default_rng([self.config.seed, f]), shift=shift)
            est = self._estimate(res)
            # the best energy of the final layer's settings (layers relax differently, 6.1)
            lik.set_layer(self.config.layers - 1)
            e_final = float(lik(est[None])[0])
            again_from_seed = False
            history = [record.energy[k] for k in past]
            if (self.keypoints is not None and self.config.reinit
                    and self._lost(est, f, e_final, history)):
                after = seq.state
                seq.state = kept_state  # restart the frame, not the next one, from the seed
                again = self._reinitialise(seq, f, est, e_final, lik)
                if again is None:
                    seq.state = after
                else:
                    est, e_final, res = again
                    self.reinitialised.append(f)
                    again_from_seed = True
                    log.info("frame %d: track lost; re-initialised from the landmarks (E=%.3g)", f, e_final)
            extra_evals = 0
            nth = i if i < split else i - split + 1  # the frame's place in its pass (the anchor's is 0)
            if self.config.limb_search and nth % self.config.limb_every == 0:  # before the drift test:
                # a lost forearm raises the energy too
                before = e_final
                est, e_final, extra_evals = self._limb_search(seq, f, est, e_final, lik)
                if e_final < before:
                    log.info("frame %d: a limb found again from the grid of starts: energy %.4g -> %.4g",
                             f, before, e_final)  # fmt: skip
            recovered = False
            seeded = self.keypoints is not None and self.config.reinit  # the landmarks re-initialise
            if watch is None or i == split or len(watch.energies) != len(past):
                watch = DriftWatch.replay(self.config.recover_energy, history,
                                          [record.recovered[k] for k in past])  # fmt: skip
            if (self.config.recover and not seeded and not warned_level and watch.level() is not None
                    and not watch.usable()):
                warned_level = True
                log.warning("frame %d: the pass's median energy is %.3g (<= 0), so the drift test "
                            "(E > %.2f x the median) cannot tell a lost frame; no frame of this pass is "
                            "searched again. The likelihood's energy should be >= 0.",
                            f, watch.level(), self.config.recover_energy)  # fmt: skip
            if self.config.recover and not seeded and watch.drifting(e_final):
                level = watch.level()
                again, spent = self._recover(seq, f, est, e_final, lik)
                extra_evals += spent
                if again is not None:
                    log.info("frame %d: energy %.3g, %.2fx the pass's level; found again from a turned "
                             "heading (E=%.3g)", f, e_final, e_final / level, again[1])  # fmt: skip
                    est, e_final, res = again
                    recovered = True
                else:
                    log.info("frame %d: energy %.3g, %.2fx the pass's level; no turned heading does better",
                             f, e_final, e_final / level)  # fmt: skip
            watch.add(e_final, recovered)
            record.frames.append(f)
            record.poses.append(est)
            record.best.append(res.x.copy())
            record.spread.append(weighted_spread(res.particles, res.weights))
            record.energy.append(e_final)
            record.evals.append(int(res.n_evals) + extra_evals)
            record.seconds.append(time.perf_counter() - t0)
            record.reinitialised.append(again_from_seed)
            record.recovered.append(recovered)
            if i == 0 and two_way:
                anchor_state = seq.state
            if checkpoint is not None:
                self._save_checkpoint(checkpoint, record, seq.state, first, anchor_state)
            report(progress, i + 1, len(order), f"frame {f} E={record.energy[-1]:.3g}")
        return record.reordered(frames) if two_way else record

    # ---- checkpoints ------------------------------------------------------------------------------

    def _save_checkpoint(
        self,
        path: Path,
        record: TrackRecord,
        state: TrackingState | None,
        anchor: int | None = None,
        anchor_state: TrackingState | None = None,
    ) -> None:
        arrays = record.arrays(self.body.skeleton.n_dofs)
        if state is not None:
            arrays.update({f"state_{k}": v for k, v in state.to_arrays().items()})
        if anchor is not None:  # a two-way run: where its backward pass starts
            arrays["anchor"] = np.asarray(anchor, dtype=np.int64)
            if anchor_state is not None:
                arrays.update({f"anchor_state_{k}": v for k, v in anchor_state.to_arrays().items()})
        if self.model_colours is not None:
            arrays["model_colours"] = self.model_colours
        arrays["fingerprint"] = np.asarray(self.config.fingerprint())
        seconds = arrays.pop("seconds")
        save_npz(path, arrays)
        with atomic_write(timings_path(path)) as fh:
            json.dump({"per_frame_seconds": seconds.tolist()}, fh)

    def _load_checkpoint(
        self, path: Path, order: list[int], anchor: int | None
    ) -> tuple[TrackRecord, TrackingState | None, TrackingState | None, np.ndarray | None]:
        try:
            z = dict(np.load(path, allow_pickle=False))
            z["seconds"] = _checkpoint_seconds(path, len(z["frames"]))
        except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as exc:
            why = " ".join(str(exc).split())[:80]
            raise InputError(f"unreadable checkpoint ({why}); remove it to start afresh", path=path) from None
        if str(z.get("fingerprint")) != self.config.fingerprint():
            raise InputError(
                "checkpoint was written with other settings; rerun with the same options or without --resume",
                path=path,
            )
        written = int(z["anchor"]) if "anchor" in z else None
        if written != anchor:
            was = f"both ways from frame {written}" if written is not None else "forwards"
            raise InputError(f"checkpoint was written tracking {was}; rerun with the same --direction and "
                             "subject, or without --resume", path=path)  # fmt: skip
        record = TrackRecord.from_arrays(z)
        if record.frames and record.frames != order[: len(record.frames)]:
            raise InputError("checkpoint covers other frames than --frames asks for", path=path)

        def state_of(prefix: str) -> TrackingState | None:
            n = len(prefix)
            keys = {k[n:]: v for k, v in z.items() if k.startswith(prefix)}
            return TrackingState.from_arrays(keys) if "x" in keys else None

        anchor_state = state_of("anchor_state_")
        if anchor is not None and record.frames and anchor_state is None:
            raise InputError("checkpoint lacks the anchor's state; remove it to start afresh", path=path)
        return record, state_of("state_"), anchor_state, z.get("model_colours")


class _Counted:
    """A likelihood that counts the poses it scores (the limb search's evaluations)."""

    def __init__(self, likelihood: Likelihood) -> None:
        self.likelihood = likelihood
        self.n = 0

    def set_layer(self, layer: int) -> None:
        self.likelihood.set_layer(layer)

    def __call__(self, poses: np.ndarray) -> np.ndarray:
        self.n += len(poses)
        return self.likelihood(poses)


class _FinalLayer:
    """A likelihood scored at one layer whatever layer it was left at (the sharpest: what the
    tracker compares a frame's poses by)."""

    def __init__(self, likelihood, layer: int) -> None:
        self.likelihood = likelihood
        self.layer = layer

    def __call__(self, poses: np.ndarray) -> np.ndarray:
        self.likelihood.set_layer(self.layer)
        return self.likelihood(poses)


@dataclass
class DriftWatch:
    """Which frames of a tracking pass drift (``TrackConfig.recover``; module docstring).

    A frame drifts when its energy exceeds ``ratio`` times the pass's level: the median energy of the
    pass's earlier frames (two at least), raised to the energy of the last frame searched again in vain,
    until a frame's energy falls back to the median. A search that finds nothing better says that the
    tracked pose is the best the search can find at that energy: the performer's pose is one the body
    model fits less well (in the air, arms over the head), not a lost track. Without the raised level
    every frame of such a stretch is searched again: on the 60-frame Cycles jumps 8 and 17 frames, 1 of
    them kept, for 1.53x and 2.13x the evaluations per frame (benchmarks/track/README.md). The level is
    a function of the pass's energies and of which frames a search changed, so a resumed run rebuilds it
    from the checkpoint's record (:meth:`replay`) and gives the same result.
    """

    ratio: float
    energies: list[float] = field(default_factory=list)
    floor: float | None = None

    @classmethod
    def replay(cls, ratio: float, energies: Sequence[float], recovered: Sequence[bool]) -> DriftWatch:
        """The watch after the pass's frames with these energies (after any search) and recoveries."""
        watch = cls(ratio)
        for e, r in zip(energies, recovered, strict=True):
            watch.add(float(e), bool(r))
        return watch

    def level(self) -> float | None:
        """The energy a frame is compared with (None before the pass has two frames)."""
        if len(self.energies) < 2:
            return None
        median = float(np.median(self.energies))
        return median if self.floor is None else max(median, self.floor)

    def usable(self) -> bool:
        """Whether the ratio test means anything: the level is above 0. The test assumes energies
        >= 0 with 0 for a perfect synthesis (every likelihood here). A level <= 0 (a term with a
        negative offset, such as eq. 6.3.2 as printed) would make nearly every frame drift; the watch
        then flags none, and the tracker says so once per pass."""
        level = self.level()
        return level is not None and level > 0.0

    def drifting(self, energy: float) -> bool:
        return self.usable() and energy > self.ratio * float(self.level())

    def add(self, energy: float, recovered: bool) -> None:
        """Record a tracked frame: its final energy, and whether a search from turned headings was kept.
        A frame that drifts but was not changed by a search was searched in vain (the tracker searches
        every drifting frame)."""
        if self.drifting(energy) and not recovered:
            self.floor = energy
        elif self.floor is not None and self.energies and energy <= float(np.median(self.energies)):
            self.floor = None  # the rise is over
        self.energies.append(energy)


def tracking_order(frames: Sequence[int], anchor: int | None) -> tuple[list[int], int]:
    """The order :meth:`Tracker.run` tracks ``frames`` in and where its backward pass starts: ``anchor``
    and the frames after it, then the frames before it, nearest first (``anchor=None``: as given)."""
    frames = [int(f) for f in frames]
    if anchor is None:
        return frames, len(frames)
    if int(anchor) not in frames:
        raise InputError(f"anchor frame {anchor} is not among the frames to track", field="anchor")
    k = frames.index(int(anchor))
    return frames[k:] + frames[:k][::-1], len(frames) - k


def timings_path(checkpoint: Path) -> Path:
    """``timings.json`` beside a checkpoint: the seconds per frame, kept apart from the results."""
    return checkpoint.with_name("timings.json")


def _checkpoint_seconds(checkpoint: Path, n: int) -> np.ndarray:
    """The seconds of the checkpoint's frames (NaN where the timings are lost; results do not need them)."""
    try:
        doc = json.loads(timings_path(checkpoint).read_text(encoding="utf-8"))
        seconds = [float(s) for s in doc["per_frame_seconds"][:n]]
    except (OSError, ValueError, KeyError, TypeError):
        seconds = []
    return np.asarray(seconds + [float("nan")] * (n - len(seconds)), dtype=np.float64)


__all__ = [
    "OPTIMISERS",
    "LayeredEnergy",
    "TrackConfig",
    "TrackRecord",
    "Tracker",
    "DriftWatch",
    "joint_perturbation",
    "parse_likelihoods",
    "tracking_order",
    "weighted_spread",
]
