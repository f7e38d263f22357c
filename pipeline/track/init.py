"""Automatic initialisation (thesis 4.4.2): shape and first pose fitted to the images by synthesis.

The energy is the relaxed silhouette mismatch of eq. 6.1.1 over all views, which is the XOR of the
model and image silhouettes made smooth by the distance transform (fig. 4.17). It is minimised by
CMA-Annealing (Alg. 9) in the hierarchy of fig. 4.18:

1. torso translation, from the triangulated centroid of the silhouettes;
2. torso translation + rotation from four headings and, when the performer moves, from the heading
   of the direction of travel; the limbs are fitted for the two best headings and the travel one,
   and where their energies tie, the one facing the direction of travel is kept (silhouettes barely
   tell front from back, and limbs still in the rest pose pull the torso fit off);
3. head, upper arms and thighs, one by one;
4. forearms and calves;
5. (beyond the thesis) the whole pose at once by CMA-ES (Alg. 8) on the plain XOR energy, a wide step
   and restarts: the stages above hold the other DOFs while a group moves, which leaves couplings out
   of reach (on the demo walk the first-frame error goes from 96 mm to 22 mm);
6. the shape features (height, weight, muscle, gender, body shape for a MakeHuman body; height for a
   capsule body) with the pose held, on the XOR energy, then stage 5 again for the new body;
7. shape and the whole pose refined together in small ranges.

The relaxed energy guides the pose stages but is not used for the shape: its coverage term rewards
bodies larger than the outline (a 72 kg demo performer fitted 150 kg), while the XOR is unbiased
once the pose fits (80 kg).

With 2D landmarks (``SESSION/keypoints/``, ``mocap segment``; issue #15) the landmarks of the frame
are triangulated (RANSAC over views) and seed the root position, the heading and the limbs
(:func:`pipeline.track.keypoint_seed.seed_pose`) before stage 1; stage 2 then refines that one
heading instead of trying four, and the pose stages add the keypoint term to the silhouette energy.
At the end the landmark offsets in the bones' frames are fitted on the frame
(:func:`pipeline.observe.landmark_model.fit_offsets`, ``SUBJECT/keypoint_offsets.npz``).

After every stage the model contour is drawn over each camera image (``SUBJECT/init/NN_stage.png``,
like fig. 4.19).
"""

from __future__ import annotations

import logging
import os
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.body.limits import load_joint_limits
from pipeline.body.loader import Body, capsule_subject, load_body, save_capsule_subject
from pipeline.body.skeleton import load_skeleton
from pipeline.camera.model import triangulate
from pipeline.core.atomic import check_output_path
from pipeline.core.errors import InputError
from pipeline.core.progress import Progress, report
from pipeline.observe import SILHOUETTE_SOURCES
from pipeline.observe.keypoints import SessionKeypoints, load_session_keypoints
from pipeline.observe.landmark_model import default_offsets, fit_offsets, save_offsets
from pipeline.observe.likelihood import LIKELIHOODS, Likelihood, WeightedSum, make_likelihood
from pipeline.observe.observations import FrameObservations, ObservationConfig, Observer
from pipeline.optimise import CMAES, Bounds, CMAAnnealing
from pipeline.render.scene import Scene, project_vertices
from pipeline.track.anchor import AnchorConfig, FixedShape, plan_candidates, select_anchor, write_anchor
from pipeline.track.keypoint_seed import frame_landmarks, seed_pose
from pipeline.track.needle_init import fit_needle_subject
from pipeline.track.overlay import contour_overlay, model_silhouettes, write_png
from pipeline.track.tracker import LayeredEnergy

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class InitConfig:
    """Settings of :func:`initialise`.

    Attributes
    ----------
    particles : CMA-Annealing particles per stage layer.
    layers : layers per stage.
    shape_particles, shape_layers : the same for the (costlier) shape stages.
    refine_evals, refine_popsize, refine_sigma, refine_restarts : the whole-pose CMA-ES stage:
        evaluations per run, population, initial step (radians; 3 cm for the root position), runs
        from the same start (the best is kept); ``refine_evals=0`` skips the stage.
    fit_energy : likelihood of the whole-pose and shape stages: ``xor`` or ``silhouette`` (relaxed).
    long_side : image resolution (longer side) for the fit.
    fit_shape : run the shape stages.
    seed : random seed.
    silhouettes : where the observed silhouettes come from (:data:`SILHOUETTE_SOURCES`).
    landmarks : use ``SESSION/keypoints/`` where the session has them (the seed, the keypoint term,
        the fitted offsets); False fits to the silhouettes alone, as the thesis does.
    """

    particles: int = 60
    layers: int = 8
    shape_particles: int = 24
    shape_layers: int = 6
    long_side: int = 240
    refine_evals: int = 10_000
    refine_popsize: int = 60
    refine_sigma: float = 0.35
    refine_restarts: int = 3
    fit_shape: bool = True
    fit_energy: str = "xor"
    seed: int = 0
    silhouettes: str = "auto"
    landmarks: bool = True

    def __post_init__(self) -> None:
        if self.silhouettes not in SILHOUETTE_SOURCES:
            raise InputError(f"must be one of {', '.join(SILHOUETTE_SOURCES)}, not {self.silhouettes!r}",
                             field="silhouettes")
        for name in ("particles", "layers", "shape_particles", "shape_layers"):
            if int(getattr(self, name)) < 2 and name.endswith("particles"):
                raise InputError("need at least 2 particles", field=name)
            if int(getattr(self, name)) < 1:
                raise InputError("must be at least 1", field=name)
        if self.refine_evals < 0 or self.refine_restarts < 1 or self.refine_popsize < 2:
            raise InputError("refine_evals >= 0, refine_restarts >= 1, refine_popsize >= 2", field="refine")
        if not self.refine_sigma > 0:
            raise InputError(f"must be positive, got {self.refine_sigma}", field="refine_sigma")
        if self.fit_energy not in ("xor", "silhouette"):
            raise InputError(f"must be 'xor' or 'silhouette', not {self.fit_energy!r}",
                             field="fit_energy")


HEIGHT_FRAMES = 60  # frames from the fitted one over which the apparent height is read
HEIGHT_OFFSET = 0.05  # standing height - apparent height (apparent_height; 0-6 cm off on 6 sessions)


class ShapeModel:
    """Shape features -> a body. ``names``, ``lower``/``upper`` bounds, ``start`` features, ``make``."""

    names: tuple[str, ...] = ()
    lower: np.ndarray
    upper: np.ndarray
    start: np.ndarray

    def make(self, features: np.ndarray) -> Body:  # pragma: no cover - interface
        raise NotImplementedError

    def save(
        self, body: Body, features: np.ndarray, pose: np.ndarray, folder: Path
    ) -> None:  # pragma: no cover
        raise NotImplementedError


class CapsuleShape(ShapeModel):
    """The capsule test body; its only shape feature is the standing height (metres)."""

    names = ("height",)

    def __init__(self) -> None:
        self.lower, self.upper, self.start = np.array([1.4]), np.array([2.05]), np.array([1.75])
        self._skeleton = load_skeleton()

    def make(self, features: np.ndarray) -> Body:
        return capsule_subject(self._skeleton, height=float(features[0]))

    def save(self, body: Body, features: np.ndarray, pose: np.ndarray, folder: Path) -> None:
        save_capsule_subject(body, folder, pose)


class MakeHumanShape(ShapeModel):
    """MakeHuman bodies of the PCA shape space (#3), driven by its intuitive features."""

    def __init__(self, shape_space_path: str | os.PathLike | None = None) -> None:
        from pipeline.body import shape_space as ss
        from pipeline.body import subject as subj

        path = Path(shape_space_path) if shape_space_path is not None else ss.default_path()
        if not path.is_file():
            from pipeline.body import assets

            assets.verify_assets(full=False)
        self.space = ss.load(path)
        ranges = subj.feature_ranges(self.space)
        self.names = tuple(ranges)
        self.lower = np.array([ranges[n][0] for n in self.names])
        self.upper = np.array([ranges[n][1] for n in self.names])
        mean = subj.make_subject(self.space, {}, iterations=0).features
        self.start = np.clip(np.array([float(mean[n]) for n in self.names]), self.lower, self.upper)
        self._skeleton = load_skeleton()

    def _subject(self, features: np.ndarray, iterations: int = 0):
        from pipeline.body import subject as subj

        feats = {
            n: float(v) for n, v in zip(self.names, np.clip(features, self.lower, self.upper), strict=True)
        }
        return subj.make_subject(self.space, feats, iterations=iterations)

    def make(self, features: np.ndarray) -> Body:
        from pipeline.body import proxy as px

        s = self._subject(features)
        mesh = px.make_proxy(s, atlas=False).body_mesh()
        sk = s.skeleton(self._skeleton)
        return Body(sk, mesh, "makehuman", sk.zero_pose())

    def save(self, body: Body, features: np.ndarray, pose: np.ndarray, folder: Path) -> None:
        import json

        from pipeline.body import proxy as px
        from pipeline.body import subject as subj

        s = self._subject(features)
        subj.save_subject(s, folder)
        px.save_proxy(px.make_proxy(s), folder)
        doc_path = folder / "subject.json"
        doc = json.loads(doc_path.read_text(encoding="utf-8"))
        doc["initial_pose"] = [float(x) for x in pose]
        doc_path.write_text(json.dumps(doc, indent=1), encoding="utf-8")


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


def apparent_height(observer: Observer, frames: Sequence[int]) -> float | None:
    """The height the performer appears to have over ``frames`` (metres): per frame the top of the
    silhouettes minus their bottom where that is above the floor (a performer in the air), the median
    over the frames (robust to arms raised above the head, a crouch, a tucked jump).

    One frame is not enough: on the jumps sessions frame 0 is in the air (toes 0.21-0.24 m up) and
    its top read 0.15-0.17 m above the standing height. Over every 3rd frame of the four 60-frame
    Cycles sessions and the demo walk the median reads 5-11 cm below the standing height (head top
    of a moving person, pixel-centre sampling), the capsule test body 2 cm: :data:`HEIGHT_OFFSET`
    is added.
    """
    readings = []
    for f in frames:
        obs = observer.observe(int(f), colour=False)
        try:
            centre = silhouette_centre(obs, observer.cameras)
        except InputError:
            continue
        top = silhouette_edge_height(obs, observer.cameras, centre, "top")
        bottom = silhouette_edge_height(obs, observer.cameras, centre, "bottom")
        if top is None:
            continue
        readings.append(top - max(bottom if bottom is not None else 0.0, 0.0))
    return float(np.median(readings)) if readings else None


@dataclass
class InitResult:
    """Outcome of :func:`initialise`."""

    body: Body
    features: np.ndarray
    pose: np.ndarray
    stages: list[dict]
    offsets: np.ndarray | None = None  # (L, 3) landmark offsets fitted at the pose (with keypoints)


def initialise(
    observer: Observer,
    frame: int,
    shape: ShapeModel,
    config: InitConfig | None = None,
    *,
    snapshots: Path | None = None,
    progress: Progress | None = None,
    keypoints: SessionKeypoints | None = None,
) -> InitResult:
    """Fit shape and pose to one frame by the hierarchy of the module docstring (seeded by the
    session's 2D landmarks when ``keypoints`` is given)."""
    config = config or InitConfig()
    obs = observer.observe(frame, colour=False)
    cams = observer.cameras
    full_cams = observer.session.cameras
    landmarks = frame_landmarks(keypoints, full_cams, frame) if keypoints is not None else None
    images = observer.images(frame) if snapshots is not None else None
    features = shape.start.copy()
    centre = silhouette_centre(obs, cams)
    lift = 0.0
    if "height" in shape.names:
        # start the shape from the height the silhouettes show over the first frames
        n = observer.session.n_frames
        height = apparent_height(observer, range(frame, min(n, frame + HEIGHT_FRAMES), 3))
        if height is not None:
            k = shape.names.index("height")
            features[k] = float(np.clip(height + HEIGHT_OFFSET, shape.lower[k], shape.upper[k]))
            top = silhouette_edge_height(obs, cams, centre, "top")
            if top is not None:
                # a performer in the air at the fitted frame: start the root that far up
                lift = max(0.0, top + HEIGHT_OFFSET - features[k])
    body = shape.make(features)
    sk = body.skeleton
    limits = load_joint_limits(sk)
    bounds = Bounds(limits.lower, limits.upper)
    pose = sk.zero_pose()
    pose[0:3] = [centre[0] - sk.rest_positions[0, 0], centre[1] - sk.rest_positions[0, 1], lift]
    seeded = None
    if landmarks is not None:
        seeded = seed_pose(sk, landmarks, default_offsets(sk), bounds, start=pose)
        if seeded is None:
            log.warning("frame %d: the hips are not triangulated; initialising from silhouettes only", frame)
        else:
            pose = seeded[0]
            log.info("init: pose seeded from the landmarks (RMS %.0f mm)", 1000 * seeded[1])
    rng = np.random.default_rng(config.seed)
    stages: list[dict] = []
    dof = {d.name: i for i, d in enumerate(sk.dofs)}

    def with_keypoints(lik: Likelihood, scene: Scene, layers: int | None = None) -> Likelihood:
        """``lik`` plus the keypoint term (its registry weight) when the session has landmarks."""
        if seeded is None:
            return lik
        xy, vis = keypoints.frame(frame)
        kp = make_likelihood("keypoints", obs, scene, layers=layers, xy=xy, visibility=vis, cameras=full_cams,
                             skeleton=body.skeleton)  # fmt: skip
        return WeightedSum([(1.0, lik), (LIKELIHOODS["keypoints"].weight, kp)])

    def pose_stage(start: np.ndarray, active: list[int], sigma: np.ndarray) -> tuple[np.ndarray, float]:
        """CMA-Annealing over the ``active`` DOFs of ``start``, the other DOFs held."""
        scene = Scene(body.pose_vertices, cams, body.mesh.faces, cull_backfaces=body.mesh.is_closed)
        lik = with_keypoints(make_likelihood("silhouette", obs, scene, layers=config.layers), scene,
                             config.layers)  # fmt: skip
        act = np.array(active)

        def energy_of(x: np.ndarray) -> np.ndarray:
            full = np.repeat(start[None], len(x), axis=0)
            full[:, act] = x
            return lik(full)

        res = CMAAnnealing.first_version(config.particles).run(  # its figures were tuned with it
            LayeredEnergy(_Adapter(energy_of, lik)),
            start[act],
            np.diag(sigma**2),
            budget=config.particles * config.layers,
            bounds=Bounds(bounds.lower[act], bounds.upper[act]),
            rng=rng,
        )
        out = start.copy()
        out[act] = res.x
        # energies of different layers are not comparable (the relaxation narrows): score the
        # result at the sharpest layer, so headings and stages compare like with like
        lik.set_layer(config.layers - 1)
        return out, float(lik(out[None])[0])

    def whole_pose_stage(start: np.ndarray) -> tuple[np.ndarray, float]:
        """CMA-ES (Alg. 8) over the whole pose on the XOR energy, from ``start``, with restarts; the
        best run wins. The stages above fit a few DOFs at a time with the others held, which leaves
        couplings out of reach (the pelvis placed while the legs were straight, a swinging leg whose
        thigh cannot move back while its calf is straight); one search over all DOFs with a wide
        step (0.35 rad) and a large population finds them (demo walk, frame 0: 96 -> 22 mm)."""
        scene = Scene(body.pose_vertices, cams, body.mesh.faces, cull_backfaces=body.mesh.is_closed)
        lik = with_keypoints(make_likelihood(config.fit_energy, obs, scene), scene)
        lik.set_layer(config.layers - 1)
        sigma = np.array([0.03 if d.name.startswith("root_t") else config.refine_sigma for d in sk.dofs])
        best = (float(lik(start[None])[0]), start)
        for _ in range(config.refine_restarts):
            res = CMAES(popsize=config.refine_popsize).run(
                lik, start, np.diag(sigma**2), budget=config.refine_evals, bounds=bounds, rng=rng
            )
            if res.energy < best[0]:
                best = (float(res.energy), res.x.copy())
        return best[1], best[0]

    def shape_stage(name: str, pose_active: list[int], pose_sigma: float) -> None:
        nonlocal body, features, pose
        # the XOR by default (module docstring): the relaxed coverage term favours large bodies; the
        # XOR favoured smaller ones (-9 cm on the capsule test) only while the limbs were imperfect
        scene = Scene(body.pose_vertices, cams, body.mesh.faces, cull_backfaces=body.mesh.is_closed)
        lik = make_likelihood(config.fit_energy, obs, scene, layers=config.shape_layers)
        k = len(features)
        act = np.array(pose_active, dtype=int)
        lo = np.concatenate([shape.lower, bounds.lower[act]])
        hi = np.concatenate([shape.upper, bounds.upper[act]])

        def energy_of(x: np.ndarray) -> np.ndarray:
            out = np.empty(len(x))
            for i, row in enumerate(x):
                b = shape.make(row[:k])
                p = pose.copy()
                p[act] = row[k:]
                screen = project_vertices(b.pose_vertices(p[None]), cams)
                out[i] = lik.energy_from_screen(screen)[0]
            return out

        span = shape.upper - shape.lower
        sigma = np.concatenate([0.15 * span, np.full(len(act), pose_sigma)])
        x0 = np.concatenate([features, pose[act]])
        res = CMAAnnealing.first_version(config.shape_particles).run(
            LayeredEnergy(_Adapter(energy_of, lik)), x0, np.diag(sigma**2),
            budget=config.shape_particles * config.shape_layers, bounds=Bounds(lo, hi), rng=rng,
        )  # fmt: skip
        features = res.x[:k]
        pose = pose.copy()
        pose[act] = res.x[k:]
        body = shape.make(features)
        _finish(name, res.energy)

    def _finish(name: str, energy: float) -> None:
        stages.append(
            {
                "stage": name,
                "energy": float(energy),
                "features": dict(zip(shape.names, map(float, features), strict=True)),
            }
        )
        log.info("init stage %-22s energy %.4f", name, energy)
        if snapshots is not None and images is not None:
            verts = body.pose_vertices(pose[None])[0]
            sheet = contour_overlay(images, model_silhouettes(verts, body.mesh.faces, cams), obs.masks)
            write_png(snapshots / f"{len(stages):02d}_{name}.png", sheet)
        report(progress, len(stages), n_stages, name)

    root_t = [dof["root_tx"], dof["root_ty"], dof["root_tz"]]
    root_r = [dof["root_yaw"], dof["root_pitch"], dof["root_roll"]]
    groups3 = [
        [i for i, d in enumerate(sk.dofs) if d.name.startswith(p)]
        for p in ("neck", "l_shoulder", "r_shoulder", "l_hip", "r_hip")
    ]
    hinges = [dof[n] for n in ("l_elbow_flexion", "r_elbow_flexion", "l_knee_flexion", "r_knee_flexion")]
    refine = int(config.refine_evals > 0)
    n_stages = 2 + len(groups3) + 1 + refine + ((2 + refine) if config.fit_shape else 0)

    pose, e = pose_stage(pose, root_t, np.array([0.15, 0.15, 0.08]))
    _finish("torso_translation", e)
    # Silhouettes leave the heading ambiguous (front / back with the legs swapped): fit the torso
    # from four headings, then the limbs for the two best distinct ones, and keep the better.
    travel = travel_direction(observer, frame) if seeded is None else None
    sigma_torso = np.array([0.05, 0.05, 0.04, 0.3, 0.1, 0.1])
    candidates = []
    # the landmarks fix the heading (front / back, left / right): refine that one only
    for k in range(4 if seeded is None else 1):
        start = pose.copy()
        start[dof["root_yaw"]] += k * np.pi / 2
        fitted, e = pose_stage(start, root_t + root_r, sigma_torso)
        candidates.append((e, k, fitted))
    candidates.sort(key=lambda c: c[0])
    best_k = candidates[0][1]
    tried = [candidates[0]] + [c for c in candidates[1:] if (c[1] - best_k) % 2 == 0][:1]
    if travel is not None:
        # a third hypothesis: the torso turned to face the direction of travel (limbs in the rest
        # pose pull the torso fit towards headings where the A-pose arms fit the outline)
        start = pose.copy()
        start[dof["root_yaw"]] = heading_towards(pose, travel, sk, dof["root_yaw"])
        fitted, e = pose_stage(start, root_t + root_r, sigma_torso * [1, 1, 1, 0.5, 1, 1])
        tried.append((e, -1, fitted))
    hierarchy = [(sk.dofs[g[0]].name.rsplit("_", 1)[0], g, np.full(len(g), 0.35)) for g in groups3]
    hierarchy.append(("forearms_calves", hinges, np.full(len(hinges), 0.4)))
    results = []
    for e_torso, _, cand in tried:
        steps = [("torso_rotation", cand, e_torso)]
        for name, group, sigma in hierarchy:
            cand, e = pose_stage(cand, group, sigma)
            steps.append((name, cand, e))
        results.append(steps)
    for name, p, e in _pick_heading(results, travel, sk):
        pose = p
        _finish(name, e)
    if config.refine_evals > 0:
        pose, e = whole_pose_stage(pose)
        _finish("whole_pose", e)
    if config.fit_shape:
        shape_stage("shape", root_t, 0.02)
        if config.refine_evals > 0:
            pose, e = whole_pose_stage(pose)
            _finish("whole_pose_2", e)
        all_pose = list(range(sk.n_dofs))
        shape_stage("shape_and_pose", all_pose, 0.04)
        body = shape.make(features)
    offsets = None
    if landmarks is not None:
        offsets = fit_offsets(pose[None], body.skeleton, landmarks[None])
    return InitResult(body, features, pose, stages, offsets)


def travel_direction(
    observer: Observer, frame: int, step: int = 10, min_distance: float = 0.2
) -> np.ndarray | None:
    """Unit horizontal direction the performer moves in around ``frame`` (silhouette centres ``step``
    frames apart), or ``None`` if they move less than ``min_distance`` metres or cannot be seen."""
    n = observer.session.n_frames
    other = frame + step if frame + step < n else frame - step
    if not 0 <= other < n:
        return None
    try:
        a = silhouette_centre(observer.observe(frame, colour=False), observer.cameras)
        b = silhouette_centre(observer.observe(other, colour=False), observer.cameras)
    except InputError:
        return None
    d = (b - a) * (1 if other > frame else -1)
    d[2] = 0.0
    dist = float(np.linalg.norm(d))
    return d / dist if dist >= min_distance else None


def facing(pose: np.ndarray, skeleton) -> np.ndarray:
    """Unit horizontal direction the body faces (the hip line crossed with up)."""
    from pipeline.body.kinematics import joint_positions

    j = joint_positions(pose[None], skeleton)[0]
    left = j[skeleton.index("LeftUpLeg")] - j[skeleton.index("RightUpLeg")]
    f = np.cross(left, [0.0, 0.0, 1.0])
    f[2] = 0.0
    return f / max(float(np.linalg.norm(f)), 1e-12)


def heading_towards(pose: np.ndarray, direction: np.ndarray, skeleton, yaw_index: int) -> float:
    """The root yaw (radians) at which the body faces ``direction`` (other DOFs as in ``pose``)."""
    yaws = np.radians(np.arange(-180.0, 180.0, 5.0))
    scores = []
    for y in yaws:
        p = pose.copy()
        p[yaw_index] = y
        scores.append(float(facing(p, skeleton) @ direction))
    return float(yaws[int(np.argmax(scores))])


def _pick_heading(results: list, travel: np.ndarray | None, skeleton, tie: float = 0.15) -> list:
    """The heading hypothesis with the lowest final energy; where the energies are within ``tie``
    (relative) of each other, silhouettes cannot tell front from back, and the hypothesis facing the
    direction of travel wins (people mostly walk forwards)."""
    ranked = sorted(results, key=lambda r: r[-1][2])
    best = ranked[0]
    if travel is None or len(ranked) < 2:
        return best
    close = [r for r in ranked if r[-1][2] <= best[-1][2] * (1.0 + tie)]
    chosen = max(close, key=lambda r: float(facing(r[-1][1], skeleton) @ travel))
    if chosen is not best:
        log.info(
            "heading: energies tie within %.0f %%; taking the one facing the direction of travel", 100 * tie
        )
    return chosen


class _Adapter:
    """A callable with ``set_layer`` forwarding to the likelihood (for :class:`LayeredEnergy`)."""

    def __init__(self, fn: Callable[[np.ndarray], np.ndarray], lik) -> None:
        self.fn = fn
        self.lik = lik

    def set_layer(self, layer: int) -> None:
        self.lik.set_layer(layer)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.fn(x)


def run_init(
    session_path: str | os.PathLike,
    out: str | os.PathLike,
    *,
    frame: int = 0,
    body: str = "pca",
    config: InitConfig | None = None,
    shape_space: str | os.PathLike | None = None,
    calibration: str | os.PathLike | None = None,
    progress: Progress | None = None,
    anchor: AnchorConfig | None = None,
    anchor_progress: Progress | None = None,
) -> dict:
    """``mocap init``: fit and write a SUBJECT folder; returns a summary. ``anchor``: choose the frame
    tracking starts from (pipeline/track/anchor.py; ``None``: the fitted frame)."""
    import json

    from pipeline.track.run import open_session

    config = config or InitConfig()
    session = open_session(session_path, calibration=calibration)
    if not 0 <= frame < session.n_frames:
        raise InputError(f"frame {frame} is outside 0..{session.n_frames - 1}", field="--frame")
    if body == "pca":
        shape: ShapeModel = MakeHumanShape(shape_space)
    elif body in ("capsule", "needle"):
        # the needle body (4.3.1) takes its pose from the capsule hierarchy, then fits its needles
        shape = CapsuleShape()
    else:
        raise InputError(f"body must be pca, capsule or needle, not {body!r}", field="--body")
    out = Path(out)
    check_output_path(out, "--out")
    session.check_frames(frame, frame + 1)  # the fitted frame of every camera, and the plates
    observer = Observer(
        session, ObservationConfig(long_side=config.long_side, silhouettes=config.silhouettes)
    )
    observer.check_frames([frame])  # its masks, where they are used
    anchor_frames = plan_candidates(observer, anchor, frame) if anchor is not None else []
    if anchor_frames:
        session.check_frames(min(anchor_frames), max(anchor_frames) + 1)
        observer.check_frames(anchor_frames)
    keypoints = load_session_keypoints(session.root, session.cameras, session.n_frames)
    if not config.landmarks:
        keypoints = None
    snaps = out / "init"
    made = out if not out.exists() else (snaps if not snaps.exists() else None)
    snaps.mkdir(parents=True, exist_ok=True)
    try:
        result = initialise(
            observer, frame, shape, config, snapshots=snaps, progress=progress, keypoints=keypoints
        )
        if body == "needle":
            fit_needle_subject(
                observer, frame, result.pose, skeleton=result.body.skeleton, out=out, progress=progress
            )
            result.body = load_body(out)
        else:
            shape.save(result.body, result.features, result.pose, out)
        if result.offsets is not None:
            save_offsets(out, result.offsets)
        verts = result.body.mesh.vertices
        summary = {
            "frame": frame,
            "body": body,
            "features": dict(zip(shape.names, map(float, result.features), strict=True)),
            "standing_height_m": float(verts[:, 2].max() - verts[:, 2].min()),
            "stages": result.stages,
            "silhouettes": observer.silhouette_report(),
            "landmarks": keypoints is not None,
        }
        choice = None
        if anchor is not None:

            def fit(f: int, cfg: InitConfig) -> np.ndarray:  # the pose stages alone, the body held
                return initialise(observer, f, FixedShape(result.body), cfg, keypoints=keypoints).pose

            choice = select_anchor(observer, result.body, frame, result.pose, anchor, fit, config,
                                   anchor_frames, progress=anchor_progress)  # fmt: skip
            summary["anchor"] = choice.summary()
        write_anchor(out, choice, frame, result.pose, session_path)
        gt = Path(session_path) / "gt" / "subject.json"
        if gt.is_file():
            truth = json.loads(gt.read_text(encoding="utf-8"))
            if "measured_height_m" in truth:
                summary["true_height_m"] = truth["measured_height_m"]
        from pipeline.core.atomic import atomic_write

        with atomic_write(out / "init" / "summary.json") as fh:
            json.dump(summary, fh, indent=1)
    except BaseException:  # a failed fit leaves no partial SUBJECT (or SUBJECT/init/) behind
        if made is not None:
            shutil.rmtree(made, ignore_errors=True)
        raise
    return summary
