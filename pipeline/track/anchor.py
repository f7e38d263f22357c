"""The anchor frame: the frame tracking starts from (issue 16, item 4).

``mocap init`` fits the shape and pose on one frame (``--frame``, thesis 4.4.2). That frame need not be a
good start: on the jumps sessions frame 0 is in the air, and a track that loses the performer in a turn
carries the loss to the end. With ``--anchor auto`` the init then

1. fits the pose alone (the body just fitted, held fixed) on ``candidates`` frames spread evenly over
   the take, by the init's own pose stages (:func:`pipeline.track.init.initialise`, stages 1-5, seeded
   from the landmarks where ``SESSION/keypoints/`` exist) at a sixth of their budget
   (:meth:`AnchorConfig.candidate_config`); the frames the init already posed at its full budget on the
   final body (the fitted frame and the other shape frames) are candidates with those poses, whether
   or not they are among the spread frames. A cheap fit of a frame the shape fit posed well can lose
   to a poor frame: on the widened set's crouch_F (tree 4eb4e84) the cheap fits of shape frames 12 and 29
   scored 0.44 and 0.29 where their shape-fit poses score 0.16 and 0.12, so frame 0 (0.26, its right
   leg and arm on the wrong side: 201 mm) was chosen over frame 29 (34 mm), and the take tracked at
   174 mm;
2. scores every candidate by the init's whole-pose energy, the silhouette XOR (per view XOR over the
   observed area, the mean over views: comparable between frames; the keypoint term is left out because
   not every frame has landmarks), and measures the height of its lowest foot (metres, the lowest
   vertex skinned to a foot or toe bone);
3. keeps the candidates whose lowest foot is on the ground (:func:`on_ground`: within
   ``ground_tolerance`` of the floor z = 0, or of the take's lowest foot height, read from the
   better-fitting half of the candidates, for a floor that is not at z = 0) and picks the one with the
   lowest energy (:func:`choose_anchor`);
4. fits the chosen frame again at the init's full pose budget when its pose is a cheap fit, and keeps
   the better of the two fits.

``SUBJECT/subject.json`` then holds ``anchor_frame`` with ``initial_pose`` (the anchor's pose), the frame
the shape was fitted on as ``fitted_frame`` / ``fitted_pose``, and ``anchor_session`` (the session the
frames belong to); the per-candidate figures go to ``SUBJECT/init/summary.json`` (``anchor``).

``mocap track`` reads them back (:func:`pipeline.body.start_poses.read_start_poses`) and
:func:`plan_direction` decides how to track a frame range: ``both`` (forwards from the anchor to the
last frame, then backwards to the first, :meth:`pipeline.track.tracker.Tracker.run`), ``forward`` (from
the range's first frame, with the subject's pose of that frame when it knows one), or ``auto`` (both
when the anchor lies inside the range after its first frame). Frame numbers are 0-based frames of the
session ``mocap init`` ran on; on another session (a batch's other takes) the subject's frames mean
nothing and tracking goes forwards.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from pipeline.body.loader import Body
from pipeline.body.start_poses import StartPoses, write_start_poses
from pipeline.core.errors import InputError
from pipeline.core.progress import Progress, report
from pipeline.io.motion import parse_frame_range
from pipeline.observe.likelihood import make_likelihood
from pipeline.observe.observations import Observer
from pipeline.render.scene import Scene
from pipeline.track import DIRECTIONS

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class AnchorConfig:
    """How ``mocap init`` chooses the anchor frame (module docstring).

    Attributes
    ----------
    frame : the anchor frame itself (its pose fitted at the init's pose budget), or ``None`` to choose
        it among candidates.
    candidates : frames tried, spread evenly over ``span`` (the fitted frame counts as one when inside).
    span : ``A:B`` frame range of the candidates (0-based, B exclusive; default the whole take).
    ground_tolerance : metres; a candidate's lowest foot within this of the floor is on the ground.
    """

    frame: int | None = None
    candidates: int = 8
    span: str = ":"
    ground_tolerance: float = 0.05

    def __post_init__(self) -> None:
        if self.frame is not None and not (isinstance(self.frame, int) and self.frame >= 0):
            raise InputError(f"must be a frame number >= 0, got {self.frame!r}", field="--anchor")
        if not 2 <= self.candidates <= 1000:
            raise InputError(f"must be in [2, 1000], got {self.candidates}", field="--anchor-candidates")
        if not 0 < self.ground_tolerance < 1:
            raise InputError(f"must be in (0, 1) m, got {self.ground_tolerance}", field="ground_tolerance")

    @staticmethod
    def candidate_config(init_config):
        """The init's settings (an ``InitConfig``) for a candidate: no shape stages, half the particles,
        3/4 of the layers, one whole-pose run of 3/10 of the evaluations (at the init's defaults 30 x 6
        per stage and 3000: about a sixth of its pose budget)."""
        c = init_config
        return replace(c, fit_shape=False, particles=max(2, c.particles // 2),
                       layers=max(1, 3 * c.layers // 4), refine_evals=3 * c.refine_evals // 10,
                       refine_restarts=1)  # fmt: skip


def parse_anchor(text: str, **options) -> AnchorConfig | None:
    """``--anchor`` value: ``auto`` (choose), ``frame`` (the fitted frame, ``None``) or a frame number."""
    text = str(text).strip().lower()
    if text == "frame":
        return None
    if text == "auto":
        return AnchorConfig(**options)
    try:
        frame = int(text)
    except ValueError:
        raise InputError(f"must be auto, frame or a frame number, not {text!r}", field="--anchor") from None
    return AnchorConfig(frame=frame, **options)


class FixedShape:
    """A shape model with no features whose body is ``body`` (for :func:`pipeline.track.init.initialise`:
    the pose stages alone, on a body fitted before)."""

    names: tuple[str, ...] = ()

    def __init__(self, body: Body) -> None:
        self.body = body
        self.lower = self.upper = self.start = np.zeros(0)

    def make(self, features: np.ndarray) -> Body:
        return self.body


def candidate_frames(start: int, stop: int, count: int, fitted: int | None = None) -> list[int]:
    """``count`` frames spread evenly over ``start..stop-1`` (both ends included), the fitted frame
    replacing the nearest of them when it lies inside; sorted, no duplicates."""
    if stop <= start:
        raise InputError(f"empty frame range {start}:{stop}", field="--anchor-frames")
    frames = sorted({int(round(x)) for x in np.linspace(start, stop - 1, min(count, stop - start))})
    if fitted is not None and start <= fitted < stop and fitted not in frames:
        nearest = min(frames, key=lambda f: abs(f - fitted))
        frames = sorted({*frames, fitted} - {nearest})
    return frames


def lowest_foot(body: Body, poses: np.ndarray) -> np.ndarray:
    """(N,) height (metres, z) of the lowest foot of each of ``poses`` (N, D): the lowest vertex whose
    strongest skin weight is on a foot or toe bone (any vertex when the mesh has none)."""
    mesh = body.mesh
    strongest = mesh.skin_indices[np.arange(len(mesh.skin_indices)), np.argmax(mesh.skin_weights, axis=1)]
    feet = np.array([("Foot" in mesh.joint_names[j]) or ("Toe" in mesh.joint_names[j]) for j in strongest])
    z = body.pose_vertices(np.atleast_2d(poses))[:, :, 2]
    return (z[:, feet] if feet.any() else z).min(axis=1)


def on_ground(heights: Sequence[float], energies: Sequence[float], tolerance: float = 0.05) -> np.ndarray:
    """(N,) bool: the lowest foot within ``tolerance`` metres of the floor z = 0, or of the take's lowest
    foot height, read from the better-fitting half of the candidates (energy at most the median): a
    poor fit sinks its feet through the floor (cheap fits of the jumps session: 10 cm below the
    truth) and would pull a plain minimum down, and a synthetic or unaligned session's floor need not
    be at z = 0 (the jumps session's feet stand 6 cm below it)."""
    h = np.asarray(heights, dtype=np.float64)
    e = np.asarray(energies, dtype=np.float64)
    floor = float(h[e <= np.median(e)].min())
    return (np.abs(h) <= tolerance) | (np.abs(h - floor) <= tolerance)


def choose_anchor(energies: Sequence[float], heights: Sequence[float], tolerance: float = 0.05) -> int:
    """Index of the lowest energy among the candidates on the ground (:func:`on_ground`)."""
    e = np.asarray(energies, dtype=np.float64)
    grounded = on_ground(heights, e, tolerance)
    return int(np.flatnonzero(grounded)[np.argmin(e[grounded])])


def pose_energy(observer: Observer, body: Body, frame: int, poses: np.ndarray, init_config) -> np.ndarray:
    """(N,) the init's whole-pose energy (``InitConfig.fit_energy`` at its sharpest layer) of ``poses``
    at ``frame``."""
    obs = observer.observe(int(frame), colour=False)
    scene = Scene(body.pose_vertices, observer.cameras, body.mesh.faces, cull_backfaces=body.mesh.is_closed)
    lik = make_likelihood(init_config.fit_energy, obs, scene)
    lik.set_layer(init_config.layers - 1)
    return np.asarray(lik(np.atleast_2d(poses)), dtype=np.float64)


@dataclass
class AnchorChoice:
    """What :func:`select_anchor` found: the frame, its pose and the candidates' figures."""

    frame: int
    pose: np.ndarray
    candidates: list[dict] = field(default_factory=list)
    refit: dict | None = None

    def summary(self) -> dict:
        return {"anchor_frame": self.frame, "candidates": self.candidates, "refit": self.refit}


def plan_candidates(observer: Observer, config: AnchorConfig, fitted_frame: int) -> list[int]:
    """The frames :func:`select_anchor` will fit: ``config.frame`` (refused outside the take), or the
    candidates over ``config.span`` that every mask-sourced camera has a mask for."""
    n = observer.session.n_frames
    if config.frame is not None:
        if not 0 <= config.frame < n:
            raise InputError(f"frame {config.frame} is outside 0..{n - 1}", field="--anchor")
        return [config.frame]
    start, stop = span_frames(config.span, n)
    frames = usable_frames(observer, candidate_frames(start, stop, config.candidates, fitted_frame))
    return frames or [fitted_frame]


def select_anchor(
    observer: Observer,
    body: Body,
    fitted_frame: int,
    fitted_pose: np.ndarray,
    config: AnchorConfig,
    fit: Callable[[int, object], np.ndarray],
    init_config,
    frames: Sequence[int],
    *,
    known: Mapping[int, np.ndarray] | None = None,
    progress: Progress | None = None,
) -> AnchorChoice:
    """Choose the anchor among ``frames`` (:func:`plan_candidates`; module docstring, steps 1-4).

    Parameters
    ----------
    observer : the init's observer.
    body : the fitted subject (held fixed).
    fitted_frame, fitted_pose : the frame ``mocap init`` fitted and its pose (a candidate as it is).
    config : :class:`AnchorConfig` (``frame`` set: that frame, fitted at the init's pose budget).
    fit : ``fit(frame, init_config)`` -> (D,) pose: the init's pose stages on ``frame`` with ``body``.
    init_config : the init's ``InitConfig`` (its ``fit_energy`` scores the candidates).
    known : more frames' poses fitted at the init's full budget on ``body`` (the shape frames): each
        is a candidate as it is (added to ``frames`` when choosing among candidates).
    progress : over the candidates.
    """
    full = replace(init_config, fit_shape=False)
    cheap = full if config.frame is not None else config.candidate_config(init_config)
    posed = {int(f): np.asarray(p, dtype=np.float64) for f, p in (known or {}).items()}
    posed[int(fitted_frame)] = np.asarray(fitted_pose, dtype=np.float64)
    if config.frame is None:
        frames = sorted({*map(int, frames), *posed})
    poses, energies = [], []
    report(progress, 0, len(frames), f"fitting the pose on {len(frames)} frames")
    for k, f in enumerate(frames):
        pose = posed[f] if f in posed else fit(f, cheap)
        poses.append(pose)
        energies.append(float(pose_energy(observer, body, f, pose, init_config)[0]))
        report(progress, k + 1, len(frames), f"frame {f} E={energies[-1]:.3f}")
    heights = [float(h) for h in lowest_foot(body, np.stack(poses))]
    grounded = on_ground(heights, energies, config.ground_tolerance)
    best = choose_anchor(energies, heights, config.ground_tolerance) if config.frame is None else 0
    rows = zip(frames, energies, heights, grounded, poses, strict=True)
    candidates = [{"frame": int(f), "energy": e, "lowest_foot_m": h, "on_ground": bool(g),
                   "pose": [float(x) for x in p]} for f, e, h, g, p in rows]  # fmt: skip
    choice = AnchorChoice(int(frames[best]), poses[best], candidates)
    if cheap is not full and choice.frame not in posed:
        # a candidate's fit is cheap: fit the chosen frame again at the init's budget, keep the better
        again = fit(choice.frame, full)
        e_again = float(pose_energy(observer, body, choice.frame, again, init_config)[0])
        choice.refit = {"energy": e_again, "kept": e_again < energies[best]}
        if e_again < energies[best]:
            choice.pose = again
    log.info("anchor: frame %d (E=%.3f) of %d candidates", choice.frame, energies[best], len(frames))
    return choice


def span_frames(span: str, n_frames: int) -> tuple[int, int]:
    """``A:B`` -> (start, stop) within the take (a refusal names ``--anchor-frames``)."""
    return parse_frame_range(span, n_frames, name="--anchor-frames")


def usable_frames(observer: Observer, frames: Sequence[int]) -> list[int]:
    """The ``frames`` every camera whose silhouettes are its masks has a mask for (a mask folder may
    cover part of the take)."""
    paths = [observer.session.mask_paths[i] for i, s in enumerate(observer.sources) if s == "masks"]
    return [int(f) for f in frames if all(p is not None and int(f) in p for p in paths)]


# ---- the subject's start poses --------------------------------------------------------------------


def write_anchor(subject: str | os.PathLike, choice: AnchorChoice | None, fitted_frame: int,
                 fitted_pose: np.ndarray, session: str | os.PathLike) -> None:  # fmt: skip
    """Add the anchor (``initial_pose`` = its pose) and the fitted frame to ``SUBJECT/subject.json``
    (``choice=None``: the fitted frame is the anchor)."""
    known = StartPoses(
        anchor_frame=int(fitted_frame if choice is None else choice.frame),
        fitted_frame=int(fitted_frame),
        poses={int(fitted_frame): np.asarray(fitted_pose, dtype=np.float64)},
        session=str(Path(session).resolve()),
    )
    write_start_poses(subject, known, fitted_pose if choice is None else choice.pose)


@dataclass(frozen=True)
class Plan:
    """How :func:`plan_direction` tracks a range: ``direction`` (``forward`` / ``both``), the ``anchor``
    frame of a two-way run (else ``None``) and the pose to start from (``None``: the subject's
    ``initial_pose`` as it is)."""

    direction: str
    anchor: int | None
    start_pose: np.ndarray | None


def plan_direction(
    direction: str, known: StartPoses, session: str | os.PathLike, start: int, stop: int
) -> Plan:
    """The tracking plan of ``--direction`` for frames ``start..stop-1`` (module docstring).

    ``both`` is refused (``InputError`` naming ``--direction``) without an anchor of this session inside
    the range; ``forward`` starts from the subject's pose at ``start`` when it has one, else from its
    ``initial_pose`` (as before anchors, logged when that pose is of another frame)."""
    if direction not in DIRECTIONS:
        raise InputError(f"must be one of {', '.join(DIRECTIONS)}, not {direction!r}", field="--direction")
    same = known.of_session(session)
    anchor = known.anchor_frame if same else None
    inside = anchor is not None and start <= anchor < stop
    if direction == "both":
        if known.anchor_frame is None:
            raise InputError("the subject has no anchor frame (made before anchors or by `mocap subject "
                             "make`): run `mocap init` again, or track --direction forward",
                             field="--direction")  # fmt: skip
        if not same:
            raise InputError(f"the subject's anchor frame is a frame of another session ({known.session}); "
                             "track --direction forward", field="--direction")  # fmt: skip
        if not inside:
            raise InputError(f"the subject's anchor frame {anchor} is outside the tracked frames "
                             f"{start}:{stop}", field="--direction")  # fmt: skip
    if (direction == "both" or direction == "auto") and inside and anchor != start:
        return Plan("both", anchor, None)
    if same and start in known.poses:
        return Plan("forward", None, known.poses[start])
    if anchor is not None and anchor != start:
        log.warning("tracking forwards from frame %d with the subject's pose of frame %d", start, anchor)
    return Plan("forward", None, None)
