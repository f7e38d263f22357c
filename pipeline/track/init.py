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
5b. (beyond the thesis; ``limb_starts``) every upper arm and thigh from several starts, the rest of
   the body where stage 5 left it: a grid over the limb's joint limits (ball joint and hinge, the
   rest pose's values and the centres of three cells per DOF: :func:`limb_start_grid`) scored at
   stage 3's first layer, the best ``limb_starts`` fitted by CMA-Annealing with the hinge free, a
   result kept where stage 5's energy is lower; then, if a limb moved, one more stage-5 run
   (:func:`limb_restarts`). Stages 3-4 start every limb from the rest pose with a 0.35-0.4 rad step
   and stage 5 searches the whole pose with the same step, so a raised or strongly bent limb is out
   of their reach although the true pose has the lower energy (crouch_F frame 0, the true body:
   right forearm 528 mm, hand 576 mm off; squat_D the left hand 527 mm; walk_A the right hand
   183 mm). The starts run after stage 5, not inside stage 3: there the rest of the body is still
   in the rest pose (crouch_F: the legs straight in a deep crouch, the heading 64 degrees off) and
   the limb's energy is the other limbs' mismatch; two starts per limb inside stage 3 left crouch_F's
   arm where it was (benchmarks/init/README.md). The front / back twin of a shape frame (stage 6)
   gets the same starts before the two are compared, and so does every wide refit of a shape
   frame's pose on a new body (before round 2; a frame left out, on the final body);
6. the shape features (height, weight, muscle, gender, body shape for a MakeHuman body; height for a
   capsule body) fitted over several frames at once (:mod:`pipeline.track.shape_fit`; issue 16): the
   fitted frame and ``shape_frames - 1`` more chosen across the take, spread in time and unlike in
   silhouette, each posed by stages 1-5 on the start body; then ``shape_rounds`` rounds of a shape
   step (CMA-ES on the mean of their XOR energies, the poses held, the root heights free) and a
   height profile (heights ``shape_probe`` apart, halved every round, every frame's whole pose
   refitted in small ranges by stage 5's CMA-ES at each; the minimum of a parabola through them).
   Before it, every shape frame's pose is tried against its front / back twin (turned 180
   degrees, left and right swapped, refined by stage 5: :func:`turned_pose`), the lower XOR kept;
   frames whose pose still fits twice as badly as the median frame's are left out of the shape. The
   thesis fits the shape on the one frame (fig. 4.19, columns 5-6) with the pose in small ranges:
   there a bent knee reads as a short leg, and a budget of 144 bodies moved the height 2 mm.

The needle body (``--body needle``, thesis 4.3.1) runs stages 1-6 on the capsule body, then
:func:`fit_needle_body`: the needles fitted over the shape frames and the poses refitted on the
needle body, in rounds (the capsule's arms can settle inside its torso). Both stand on MakeHuman's
skeleton for their height (:mod:`pipeline.body.proportions`: the shape space population's joints
regressed on its height), where the template scaled to the height stood before: the needle fit
only moves the radii, so the joints stayed where the template puts them inside the body, and MPJPE
(against the MakeHuman rig's joints) charged the difference every frame. On the raster walk's
1.80 m subject the template put the Spine 124 mm, Spine1 76 mm, Neck 55 mm, hips 34 mm, knees 51 mm
lower than the rig (relative to the Hips joint), 82 mm over the 16 evaluation joints, the regression
9 mm (7 mm at 2.00 m, 8 mm at 1.50 m), and the needle body tracked at 1.79x the data-driven body's
MPJPE (benchmarks/track/README.md, "The needle body"). The capsule's torso is moved forward to
the torso's middle (MakeHuman's spine joints sit in its back: ``HeightProportions.capsule_parts``),
and the needles start from the population's body for the height, read along them, the fits holding
their departure from it: from round cross-sections the needle torso stayed centred on the spine and
the tracked skeleton stood in front of the truth. On that walk (20 frames, three seeds) the needle
body tracked at 1.56x the data-driven body's MPJPE with MakeHuman's skeleton (1.79x before it),
1.48x on main 8674a66, 0.99x with the prior (squat_D: 1.67x -> 0.92x; benchmarks/track/README.md,
"session 8"). The thesis' needle model has its skeleton given (4.4.1). Without a shape
space (not fetched) the template stays, with a log line; the capsule body of ``--body capsule``
keeps it (its synthetic test sessions are rendered with it).

The relaxed energy guides the pose stages but is not used for the shape: its coverage term rewards
bodies larger than the outline (a 72 kg demo performer fitted 150 kg), while the XOR is unbiased
once the pose fits. The shape frames' silhouettes are subtracted at the frames' resolution and
area-averaged to the fit's (:class:`pipeline.track.shape_fit.SharpSilhouettes`): subtracted on the
downscaled image they are 17 % too large at 240 px and the body came out ~30 kg heavy. The height
starts from a high quantile of the silhouettes' apparent heights over the take
(:func:`pipeline.track.shape_fit.start_height`), with no offset: the fit moves it.

Cost: stages 1-5 cost about ``(9 + 3 * headings) * particles * layers + restarts * refine_evals``
energy evaluations per frame (~1.2 ms of CPU each, nearly independent of the resolution), the
fitted frame with ``refine_restarts`` runs of stage 5, the other shape frames one; stage 5b
``4 * (255 + limb_starts * particles * layers)`` more (the grid's 4^4 - 1 starts per limb) and
``refine_evals`` where a limb moved, on the frame and again on its front / back twin (at the
defaults 4,860 + 10,000 each: crouch_F, squat_D and walk_A frame 0 48-52 k -> 63-66 k, +29-31 %
of a frame's stages 1-5 and 1.2-1.3x their CPU time); each shape round
``shape_evals`` bodies (~7 ms + 1.2 ms per frame each) and about ``6 * shape_frames *
shape_pose_evals`` pose evaluations (the profile's five heights and its parabola's minimum). The
defaults: about 0.35 M evaluations before stage 5b; 5b ran 20 times in a crouch_F init with
``--anchor auto`` (16 with the stage-5 run after a move): +257 k.

With 2D landmarks (``SESSION/keypoints/``, ``mocap segment``; issue #15) the landmarks of the frame
are triangulated (RANSAC over views) and seed the root position, the heading and the limbs
(:func:`pipeline.track.keypoint_seed.seed_pose`) before stage 1; stage 2 then refines that one
heading instead of trying four, and the pose stages add the keypoint term to the silhouette energy.
At the end the landmark offsets in the bones' frames are fitted on the shape frames
(:func:`pipeline.observe.landmark_model.fit_offsets`, ``SUBJECT/keypoint_offsets.npz``).

After every stage the model contour is drawn over each camera image (``SUBJECT/init/NN_stage.png``,
like fig. 4.19), and after every shape round over each shape frame's images
(``SUBJECT/init/shape/roundR_frameFFFFFF.png``).
"""

from __future__ import annotations

import logging
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from pipeline.body.limits import load_joint_limits
from pipeline.body.loader import Body, capsule_subject, load_body, save_capsule_subject
from pipeline.body.needle import NeedleLayout, needle_layout, save_needle_subject
from pipeline.body.needle_fit import fit_needles
from pipeline.body.primitives import capsule_body
from pipeline.body.proportions import HeightProportions, load_height_proportions
from pipeline.body.skeleton import load_skeleton
from pipeline.core.atomic import check_output_path
from pipeline.core.errors import InputError
from pipeline.core.progress import Progress, report
from pipeline.observe import SILHOUETTE_SOURCES
from pipeline.observe.keypoints import SessionKeypoints, load_session_keypoints
from pipeline.observe.landmark_model import default_offsets, fit_offsets, save_offsets
from pipeline.observe.likelihood import LIKELIHOODS, Likelihood, WeightedSum, make_likelihood
from pipeline.observe.observations import FrameObservations, ObservationConfig, Observer
from pipeline.optimise import CMAES, Bounds, CMAAnnealing
from pipeline.render.scene import Scene
from pipeline.track.anchor import AnchorConfig, FixedShape, plan_candidates, select_anchor, write_anchor
from pipeline.track.keypoint_seed import frame_landmarks, seed_pose
from pipeline.track.limb_search import SubsetEnergy, limb_groups, limb_restarts
from pipeline.track.overlay import contour_overlay, model_silhouettes, write_png
from pipeline.track.shape_fit import (
    MAX_PROBE,
    MAX_SHAPE_FRAMES,
    MIN_SHAPE_EVALS,
    JointShapeEnergy,
    ShapeFitSettings,
    SharpSilhouettes,
    candidate_frames,
    choose_frames,
    fit_shape,
    silhouette_centre,
    silhouette_edge_height,
    start_height,
    survey,
    usable_frames,
)
from pipeline.track.tracker import LayeredEnergy

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class InitConfig:
    """Settings of :func:`initialise`.

    Attributes
    ----------
    particles : CMA-Annealing particles per stage layer.
    layers : layers per stage.
    refine_evals, refine_popsize, refine_sigma, refine_restarts : the whole-pose CMA-ES stage:
        evaluations per run, population, initial step (radians; 3 cm for the root position), runs
        from the same start (the best is kept; one run on the shape frames other than the fitted
        one); ``refine_evals=0`` skips the stage.
    fit_energy : likelihood of the whole-pose and shape stages: ``xor`` or ``silhouette`` (relaxed).
    long_side : image resolution (longer side) for the fit.
    fit_shape : run the shape stages.
    shape_frames : frames the shape is fitted over (the fitted one included; 1 = that frame only).
    shape_rounds : rounds of shape step + pose step.
    shape_evals : bodies evaluated per shape step (CMA-ES; each scored on all shape frames).
    shape_pose_evals : whole-pose evaluations (CMA-ES) per frame and height of the shape rounds'
        height profile (0: none).
    shape_pose_sigma : radians; the initial step of those pose refits (small ranges, thesis 4.4.2; the
        root position a tenth of it in metres).
    shape_probe : metres; the height step of the first round's height profile (halved every round;
        0: no profile; :func:`pipeline.track.shape_fit.height_profile`).
    needle_rounds : ``--body needle``: rounds of needle fit + pose refit on the needle body
        (:func:`fit_needle_body`).
    limb_starts : stage 5b: starts per upper arm and thigh tried after stage 5 (0: none, the thesis'
        hierarchy alone): the best of :func:`limb_start_grid` at the first (smoothest) layer, each
        fitted by CMA-Annealing with the limb's ball joint and hinge free (:func:`limb_restarts`).
    seed : random seed.
    silhouettes : where the observed silhouettes come from (:data:`SILHOUETTE_SOURCES`).
    landmarks : use ``SESSION/keypoints/`` where the session has them (the seed, the keypoint term,
        the fitted offsets); False fits to the silhouettes alone, as the thesis does.
    """

    particles: int = 60
    layers: int = 8
    long_side: int = 240
    refine_evals: int = 10_000
    refine_popsize: int = 60
    refine_sigma: float = 0.35
    refine_restarts: int = 3
    fit_shape: bool = True
    shape_frames: int = 4
    shape_rounds: int = 2
    shape_evals: int = 600
    shape_pose_evals: int = 5_000
    shape_probe: float = 0.04
    shape_pose_sigma: float = 0.1
    fit_energy: str = "xor"
    needle_rounds: int = 2
    limb_starts: int = 2
    seed: int = 0
    silhouettes: str = "auto"
    landmarks: bool = True

    def __post_init__(self) -> None:
        if self.silhouettes not in SILHOUETTE_SOURCES:
            raise InputError(
                f"must be one of {', '.join(SILHOUETTE_SOURCES)}, not {self.silhouettes!r}",
                field="silhouettes",
            )
        for name in ("particles", "layers"):
            if int(getattr(self, name)) < 2 and name.endswith("particles"):
                raise InputError("need at least 2 particles", field=name)
            if int(getattr(self, name)) < 1:
                raise InputError("must be at least 1", field=name)
        if self.refine_evals < 0 or self.refine_restarts < 1 or self.refine_popsize < 2:
            raise InputError("refine_evals >= 0, refine_restarts >= 1, refine_popsize >= 2", field="refine")
        if not self.refine_sigma > 0:
            raise InputError(f"must be positive, got {self.refine_sigma}", field="refine_sigma")
        if self.fit_energy not in ("xor", "silhouette"):
            raise InputError(f"must be 'xor' or 'silhouette', not {self.fit_energy!r}", field="fit_energy")
        if not 1 <= self.shape_frames <= MAX_SHAPE_FRAMES:
            raise InputError(
                f"must be in 1..{MAX_SHAPE_FRAMES}, got {self.shape_frames}", field="shape_frames"
            )
        if self.shape_rounds < 1:
            raise InputError(f"must be at least 1, got {self.shape_rounds}", field="shape_rounds")
        if self.shape_evals < MIN_SHAPE_EVALS:
            raise InputError(
                f"must be at least {MIN_SHAPE_EVALS}, got {self.shape_evals}", field="shape_evals"
            )
        if self.shape_pose_evals < 0:
            raise InputError(f"must be >= 0, got {self.shape_pose_evals}", field="shape_pose_evals")
        if self.limb_starts < 0:
            raise InputError(f"must be >= 0, got {self.limb_starts}", field="limb_starts")
        if self.needle_rounds < 0:
            raise InputError(f"must be >= 0, got {self.needle_rounds}", field="needle_rounds")
        if not self.shape_pose_sigma > 0:
            raise InputError(f"must be positive, got {self.shape_pose_sigma}", field="shape_pose_sigma")
        if not 0.0 <= self.shape_probe <= MAX_PROBE:
            raise InputError(f"must be in [0, {MAX_PROBE}] m, got {self.shape_probe}", field="shape_probe")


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

    def standing_height(self, body: Body, features: np.ndarray) -> float:
        """The standing height of the body (metres): its mesh's extent in z."""
        verts = body.mesh.vertices
        return float(verts[:, 2].max() - verts[:, 2].min())


class CapsuleShape(ShapeModel):
    """The capsule test body; its only shape feature is the standing height (metres).

    ``proportions``: where given (``--body needle``), the rest skeleton of a height is MakeHuman's
    expected one (:class:`pipeline.body.proportions.HeightProportions`), else the template scaled
    uniformly to it (the capsule test sessions are rendered with the template's proportions)."""

    names = ("height",)

    def __init__(self, proportions: HeightProportions | None = None) -> None:
        self.lower, self.upper, self.start = np.array([1.4]), np.array([2.05]), np.array([1.75])
        self._skeleton = load_skeleton()
        self.proportions = proportions

    def make(self, features: np.ndarray) -> Body:
        if self.proportions is not None:
            sk = self.proportions.skeleton(float(features[0]), self._skeleton)
            mesh = capsule_body(sk, parts=self.proportions.capsule_parts())
            return Body(sk, mesh, "capsule", sk.zero_pose())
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
        self._maps: dict | None = None

    def _subject(self, features: np.ndarray, iterations: int = 0):
        from pipeline.body import subject as subj

        feats = {
            n: float(v) for n, v in zip(self.names, np.clip(features, self.lower, self.upper), strict=True)
        }
        return subj.make_subject(self.space, feats, iterations=iterations)

    def make(self, features: np.ndarray) -> Body:
        """The tracking body of ``features`` (clipped to the ranges): ``p = M f`` (eq. 4.3.2.1), the
        body on the floor, its proxy and joints. Everything but the floor contact is linear in ``p``,
        so the proxy vertices and joint positions come from maps built once (:meth:`_linear_maps`):
        ~2 ms a body against ~26 ms through :func:`make_subject` (the same body to 1e-9 m;
        tests/test_init_shape.py), which is what lets the shape fit afford a real budget."""
        if self._maps is None:
            self._maps = self._linear_maps()
        m = self._maps
        f = np.clip(np.asarray(features, dtype=np.float64), self.lower, self.upper)
        fv = self.space.feature_vector(dict(zip(self.names, map(float, f), strict=True)))
        p = self.space.weights_from_features(fv)
        floor = float(np.min(m["floor_z"] + p @ m["floor_dz"]))
        verts = m["proxy"] + np.tensordot(p, m["proxy_d"], axes=1)
        joints = m["joints"] + np.tensordot(p, m["joints_d"], axes=1)
        verts[:, 2] -= floor
        joints[:, 2] -= floor
        pos = np.array(self._skeleton.rest_positions)
        pos[m["joint_rows"]] = joints[m["joint_cols"]]
        sk = self._skeleton.with_rest_positions(pos)
        return Body(sk, replace(m["mesh"], vertices=verts), "makehuman", sk.zero_pose())

    def _linear_maps(self) -> dict:
        """Maps from the PCA weights to the proxy vertices and the joints (as in
        :func:`pipeline.body.proxy.make_proxy`, :func:`pipeline.body.subject.joint_table` and
        :meth:`Subject.skeleton`, which they replace in :meth:`make`), and the body's z for the floor."""
        from pipeline.body import proxy as px
        from pipeline.body.subject import joint_table

        space = self.space
        template = self._subject(self.start)
        mesh = px.make_proxy(template, atlas=False).body_mesh()
        nb = space.n_body_vertices
        binding = space.proxy
        corner = template.triangles[np.asarray(binding["tri"])]  # (Vp, 3) body vertices per proxy vertex
        bary = np.asarray(binding["bary"], dtype=np.float64)

        def proxy_of(v: np.ndarray) -> np.ndarray:  # (..., V, 3) -> (..., Vp, 3)
            return np.einsum("...pcx,pc->...px", v[..., corner, :], bary)

        def joints_of(v: np.ndarray) -> tuple[tuple[str, ...], np.ndarray]:
            heads, tails = space.joints.ends(v)
            return joint_table(space.joints.bone_names, heads, tails)

        names, joints = joints_of(space.mean)
        joints_d = np.stack([joints_of(c)[1] for c in space.components])
        rows = [j for j, n in enumerate(self._skeleton.joint_names) if n in names]
        cols = [names.index(self._skeleton.joint_names[j]) for j in rows]
        return {
            "mesh": mesh,
            "proxy": proxy_of(space.mean[:nb]),
            "proxy_d": proxy_of(space.components[:, :nb]),
            "joints": joints,
            "joints_d": joints_d,
            "joint_rows": np.array(rows, dtype=int),
            "joint_cols": np.array(cols, dtype=int),
            "floor_z": space.mean[:nb, 2].copy(),
            "floor_dz": space.components[:, :nb, 2].copy(),
        }

    def standing_height(self, body: Body, features: np.ndarray) -> float:
        """The measured standing height of the full MakeHuman body (the proxy's top is ~1 mm lower)."""
        return float(self._subject(features).measured["height"])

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


@dataclass
class InitResult:
    """Outcome of :func:`initialise`."""

    body: Body
    features: np.ndarray
    pose: np.ndarray
    stages: list[dict]
    offsets: np.ndarray | None = None  # (L, 3) landmark offsets fitted at the pose (with keypoints)
    shape_fit: dict | None = None  # the multi-frame shape fit: frames, per-frame poses, rounds


@dataclass
class FramePose:
    """A frame's pose from the hierarchy (:func:`fit_pose`): ``stages`` as (name, energy, pose)."""

    frame: int
    pose: np.ndarray
    energy: float
    obs: FrameObservations
    stages: list[tuple[str, float, np.ndarray]]
    landmarks: np.ndarray | None = None  # (33, 3) triangulated, where the session has keypoints
    seeded: bool = False  # the pose started from the landmarks


def _with_keypoints(
    lik: Likelihood,
    obs: FrameObservations,
    scene: Scene,
    fp_keypoints,
    frame: int,
    cameras,
    skeleton,
    layers: int | None = None,
) -> Likelihood:
    """``lik`` plus the keypoint term (its registry weight) when the frame's pose was seeded."""
    if fp_keypoints is None:
        return lik
    xy, vis = fp_keypoints.frame(frame)
    kp = make_likelihood("keypoints", obs, scene, layers=layers, xy=xy, visibility=vis, cameras=cameras,
                         skeleton=skeleton)  # fmt: skip
    return WeightedSum([(1.0, lik), (LIKELIHOODS["keypoints"].weight, kp)])


def whole_pose(
    lik: Likelihood,
    start: np.ndarray,
    bounds: Bounds,
    skeleton,
    *,
    evals: int,
    restarts: int,
    sigma: float,
    popsize: int,
    rng: np.random.Generator,
    sigma_root: float = 0.03,
) -> tuple[np.ndarray, float]:
    """CMA-ES (Alg. 8) over the whole pose from ``start``, ``restarts`` runs; the best wins (stage 5).

    The stages of the hierarchy fit a few DOFs at a time with the others held, which leaves couplings
    out of reach (the pelvis placed while the legs were straight, a swinging leg whose thigh cannot
    move back while its calf is straight); one search over all DOFs with a wide step (0.35 rad) and a
    large population finds them (demo walk, frame 0: 96 -> 22 mm)."""
    steps = np.array([sigma_root if d.name.startswith("root_t") else sigma for d in skeleton.dofs])
    best = (float(lik(start[None])[0]), start)
    for _ in range(restarts):
        res = CMAES(popsize=popsize).run(lik, start, np.diag(steps**2), budget=evals, bounds=bounds, rng=rng)
        if res.energy < best[0]:
            best = (float(res.energy), res.x.copy())
    return best[1], best[0]


def fit_pose(
    observer: Observer,
    frame: int,
    body: Body,
    config: InitConfig,
    rng: np.random.Generator,
    *,
    obs: FrameObservations | None = None,
    keypoints: SessionKeypoints | None = None,
    height: float | None = None,
    refine_restarts: int | None = None,
    on_stage: Callable[[str, float, np.ndarray], None] | None = None,
) -> FramePose:
    """The pose of ``frame`` for ``body`` by stages 1-5 of the module docstring (seeded by the
    session's 2D landmarks when ``keypoints`` is given). ``height``: the start standing height, to
    start the root that far up when the silhouettes' top is above it (a performer in the air);
    ``refine_restarts`` overrides the whole-pose stage's runs; ``on_stage(name, energy, pose)``
    after every stage; ``obs`` the frame's silhouettes (default ``observer``'s)."""
    obs = observer.observe(frame, colour=False) if obs is None else obs
    cams = observer.cameras
    full_cams = observer.session.cameras
    landmarks = frame_landmarks(keypoints, full_cams, frame) if keypoints is not None else None
    centre = silhouette_centre(obs, cams)
    lift = 0.0
    if height is not None:
        top = silhouette_edge_height(obs, cams, centre, "top")
        if top is not None:
            # a performer in the air: start the root that far up (the top reads a few cm low)
            lift = max(0.0, top - height)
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
            log.info("init: frame %d: pose seeded from the landmarks (RMS %.0f mm)", frame, 1000 * seeded[1])
    kp_source = keypoints if seeded is not None else None
    stages: list[tuple[str, float, np.ndarray]] = []
    dof = {d.name: i for i, d in enumerate(sk.dofs)}

    def done(name: str, p: np.ndarray, e: float) -> None:
        stages.append((name, float(e), p.copy()))
        if on_stage is not None:
            on_stage(name, float(e), p)

    def relaxed() -> Likelihood:
        """The energy of stages 1-4: the relaxed silhouette energy in ``config.layers`` layers."""
        scene = Scene(body.pose_vertices, cams, body.mesh.faces, cull_backfaces=body.mesh.is_closed)
        return _with_keypoints(make_likelihood("silhouette", obs, scene, layers=config.layers), obs, scene,
                               kp_source, frame, full_cams, sk, config.layers)  # fmt: skip

    def pose_stage(start: np.ndarray, active: list[int], sigma: np.ndarray) -> tuple[np.ndarray, float]:
        return anneal_dofs(relaxed(), start, active, sigma, bounds, config, rng)

    root_t = [dof["root_tx"], dof["root_ty"], dof["root_tz"]]
    root_r = [dof["root_yaw"], dof["root_pitch"], dof["root_roll"]]
    groups3 = [
        [i for i, d in enumerate(sk.dofs) if d.name.startswith(p)]
        for p in ("neck", "l_shoulder", "r_shoulder", "l_hip", "r_hip")
    ]
    hinges = [dof[n] for n in ("l_elbow_flexion", "r_elbow_flexion", "l_knee_flexion", "r_knee_flexion")]

    pose, e = pose_stage(pose, root_t, np.array([0.15, 0.15, 0.08]))
    done("torso_translation", pose, e)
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
        done(name, pose, e)
    scene = Scene(body.pose_vertices, cams, body.mesh.faces, cull_backfaces=body.mesh.is_closed)
    lik = _with_keypoints(make_likelihood(config.fit_energy, obs, scene), obs, scene, kp_source, frame,
                          full_cams, sk)  # fmt: skip
    lik.set_layer(config.layers - 1)
    if config.refine_evals > 0:
        pose, e = whole_pose(
            lik, pose, bounds, sk, evals=config.refine_evals, popsize=config.refine_popsize, rng=rng,
            restarts=config.refine_restarts if refine_restarts is None else refine_restarts,
            sigma=config.refine_sigma,
        )  # fmt: skip
        done("whole_pose", pose, e)
    if config.limb_starts > 0:
        e_now = float(lik(pose[None])[0])  # stage 5's energy (stage 4's when there is no stage 5)
        pose, e = limb_stage(lik, relaxed, pose, e_now, sk, bounds, config, rng)
        done("limb_starts", pose, e)  # reported when nothing moved too: the progress counts it
    return FramePose(frame, pose, stages[-1][1], obs, stages, landmarks, seeded is not None)


def anneal_dofs(
    lik: Likelihood,
    start: np.ndarray,
    active: list[int],
    sigma: np.ndarray,
    bounds: Bounds,
    config: InitConfig,
    rng: np.random.Generator,
) -> tuple[np.ndarray, float]:
    """A stage of the hierarchy: CMA-Annealing (Alg. 9) over the ``active`` DOFs of ``start`` on the
    layered energy ``lik``, the other DOFs held; the result and its energy at the sharpest layer."""
    act = np.array(active)
    res = CMAAnnealing.first_version(config.particles).run(  # its figures were tuned with it
        LayeredEnergy(SubsetEnergy(lik, start, act)),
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


def limb_stage(
    score: Likelihood,
    relaxed: Callable[[], Likelihood],
    pose: np.ndarray,
    energy: float,
    skeleton,
    bounds: Bounds,
    config: InitConfig,
    rng: np.random.Generator,
) -> tuple[np.ndarray, float]:
    """Stage 5b (module docstring) on ``pose`` (``energy`` by ``score``, stage 5's energy; ``relaxed()``
    makes stage 3's): :func:`limb_restarts` over the upper arms and thighs with their hinges, then,
    where a limb moved, one more stage-5 run. Returns the pose and its ``score``."""
    limbs = limb_groups(skeleton)  # the upper arms and thighs

    def stage(start: np.ndarray, active: list[int], sigma: np.ndarray) -> tuple[np.ndarray, float]:
        return anneal_dofs(relaxed(), start, active, sigma, bounds, config, rng)

    found = limb_restarts(score, relaxed(), pose, energy, limbs, stage, config.limb_starts, bounds)
    if found[1] >= energy:
        return pose, energy
    if config.refine_evals > 0:  # a limb moved: the whole pose again from there (one run)
        polished = whole_pose(score, found[0], bounds, skeleton, evals=config.refine_evals, restarts=1,
                              rng=rng, popsize=config.refine_popsize, sigma=config.refine_sigma)  # fmt: skip
        if polished[1] < found[1]:
            return polished
    return found


def relaxed_energy(body: Body, cams, obs: FrameObservations, layers: int) -> Callable[[], Likelihood]:
    """A maker of stages 1-4's energy for ``body`` against ``obs`` (the relaxed silhouettes in
    ``layers`` layers, no keypoint term): what :func:`limb_stage` anneals a limb on."""

    def make() -> Likelihood:
        scene = Scene(body.pose_vertices, cams, body.mesh.faces, cull_backfaces=body.mesh.is_closed)
        return make_likelihood("silhouette", obs, scene, layers=layers)

    return make


def turned_pose(pose: np.ndarray, skeleton) -> np.ndarray:
    """``pose`` turned 180 degrees about the vertical, mirrored left to right: the left and right limbs'
    angles swapped (their conventions are anatomical, the same sign on both sides), the torso's roll
    and the neck's side bend and turn negated. For an upright torso (pitch 0) its joints are the
    original's mirrored in the body's frontal plane, left and right names swapped
    (tests/test_init_shape.py; with the torso pitched they are not, and stage 5 has more to do): the
    other front / back hypothesis, whose outline a silhouette barely tells from the first one's."""
    names = [d.name for d in skeleton.dofs]
    out = pose.copy()
    out[names.index("root_yaw")] += np.pi
    for i, n in enumerate(names):
        if n.startswith("l_"):
            j = names.index("r_" + n[2:])
            out[i], out[j] = pose[j], pose[i]
    for n in ("root_roll", "neck_lateral_bend", "neck_rotation"):
        out[names.index(n)] = -pose[names.index(n)]
    return out


def _turned_around(
    fp: FramePose, body: Body, cams, config: InitConfig, rng: np.random.Generator
) -> FramePose:
    """A shape frame's pose against its front / back twin (:func:`turned_pose`, refined by stage 5's
    CMA-ES): the lower XOR wins.

    The heading stage keeps the better of two opposite headings, but on the limbs' rest pose; a
    frame whose heading came out reversed has its knees and elbows bent the wrong way, fits at
    several times the XOR of the others (armup_C frames 0 and 9, crouch_F frame 12, jumps_B frame
    51: 0.24-0.34 against 0.05-0.11 for the true pose), and the body fitted to it grows and shrinks
    to cover them (benchmarks/init/README.md)."""
    sk = body.skeleton
    limits = load_joint_limits(sk)
    bounds = Bounds(limits.lower, limits.upper)
    scene = Scene(body.pose_vertices, cams, body.mesh.faces, cull_backfaces=body.mesh.is_closed)
    lik = make_likelihood(config.fit_energy, fp.obs, scene)
    lik.set_layer(config.layers - 1)
    start = np.clip(turned_pose(fp.pose, sk), bounds.lower, bounds.upper)
    pose, e = whole_pose(lik, start, bounds, sk, evals=config.refine_evals, restarts=1,
                         sigma=config.refine_sigma, popsize=config.refine_popsize, rng=rng)  # fmt: skip
    if config.limb_starts > 0:  # the twin's limbs from several starts too (stage 5b)
        pose, e = limb_stage(lik, relaxed_energy(body, cams, fp.obs, config.layers), pose, e, sk, bounds,
                             config, rng)  # fmt: skip
    e_now = float(lik(fp.pose[None])[0])
    log.info("init: frame %d: XOR %.4f, turned around %.4f%s", fp.frame, e_now, e,
             " (kept)" if e < e_now else "")  # fmt: skip
    if e >= e_now:
        return fp
    return replace(fp, pose=pose, energy=float(e), stages=[*fp.stages, ("turned_around", float(e), pose)])


def pose_stage_names(config: InitConfig) -> list[str]:
    """Names of the stages :func:`fit_pose` reports, in order."""
    names = ["torso_translation", "torso_rotation", "neck", "l_shoulder", "r_shoulder", "l_hip", "r_hip",
             "forearms_calves"]  # fmt: skip
    names += ["whole_pose"] if config.refine_evals > 0 else []
    return names + (["limb_starts"] if config.limb_starts > 0 else [])


def _surveys(shape: ShapeModel, config: InitConfig) -> bool:
    """Whether :func:`initialise` surveys the take (for the shape frames or the start height)."""
    return "height" in shape.names or (config.fit_shape and config.shape_frames > 1)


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
    """Fit shape and pose to ``frame`` by the hierarchy of the module docstring, the shape over
    ``config.shape_frames`` frames of the take (:mod:`pipeline.track.shape_fit`); seeded by the
    session's 2D landmarks when ``keypoints`` is given."""
    config = config or InitConfig()
    cams = observer.cameras
    full_cams = observer.session.cameras
    silhouette_centre(observer.observe(frame, colour=False), cams)  # the fitted frame must be seen
    frames = [frame]
    start = shape.start.copy()
    start_h = None
    chosen_by = "the fitted frame"
    if _surveys(shape, config):
        n = observer.session.n_frames
        sv = survey(observer, candidate_frames(usable_frames(observer), frame))
        if "height" in shape.names:
            start_h = start_height(sv.heights)
            if start_h is not None:
                k = shape.names.index("height")
                start[k] = float(np.clip(start_h, shape.lower[k], shape.upper[k]))
        if config.fit_shape and config.shape_frames > 1:
            frames = choose_frames(sv.frames, sv.descriptors, frame, config.shape_frames, span=n - 1)
            chosen_by = f"farthest-point over {len(sv.frames)} surveyed frames"
    log.info("init: shape frames %s (%s), start height %s", frames, chosen_by,
             "-" if start_h is None else f"{start_h:.3f} m")  # fmt: skip
    features = start.copy()
    body = shape.make(features)
    rng = np.random.default_rng(config.seed)
    stages: list[dict] = []
    per_pose = pose_stage_names(config)
    rounds = config.shape_rounds if config.fit_shape else 0
    n_stages = len(frames) * len(per_pose) + rounds
    done = [0]
    images = observer.images(frame) if snapshots is not None else None

    def sheet(f: int, obs: FrameObservations, p: np.ndarray, imgs=None) -> np.ndarray:
        verts = body.pose_vertices(p[None])[0]
        imgs = observer.images(f) if imgs is None else imgs
        return contour_overlay(imgs, model_silhouettes(verts, body.mesh.faces, cams), obs.masks)

    def tick(name: str) -> None:
        done[0] += 1
        report(progress, done[0], n_stages, name)

    def record(name: str, energy: float, p: np.ndarray, obs: FrameObservations) -> None:
        """A stage of the fitted frame: summary entry, snapshot, log."""
        stages.append(
            {
                "stage": name,
                "energy": float(energy),
                "features": dict(zip(shape.names, map(float, features), strict=True)),
            }
        )
        log.info("init stage %-22s energy %.4f", name, energy)
        if snapshots is not None and images is not None:
            write_png(snapshots / f"{len(stages):02d}_{name}.png", sheet(frame, obs, p, images))

    fits: list[FramePose] = []
    # the shape needs silhouettes that are not inflated, and its few frames afford finer ones
    sharp = SharpSilhouettes(observer) if config.fit_shape else None
    for i, f in enumerate(frames):
        obs_f = sharp.observe(f) if sharp is not None else observer.observe(f, colour=False)

        def on_stage(name: str, e: float, p: np.ndarray, i=i, obs_f=obs_f) -> None:
            if i == 0:
                record(name, e, p, obs_f)
            tick(name if i == 0 else f"frame {frames[i]}: {name}")

        # the fitted frame gets the whole-pose stage's restarts; the others one run (the shape
        # rounds refine every frame's pose again)
        fp = fit_pose(observer, f, body, config, rng, obs=obs_f, keypoints=keypoints, height=start_h,
                      refine_restarts=None if i == 0 else 1, on_stage=on_stage)  # fmt: skip
        if config.fit_shape and config.refine_evals > 0 and not fp.seeded:
            fp = _turned_around(fp, body, cams, config, rng)
            if i == 0 and fp.stages[-1][0] == "turned_around":
                record("turned_around", fp.energy, fp.pose, obs_f)
        fits.append(fp)
    poses = np.stack([fp.pose for fp in fits])
    shape_record = None
    if config.fit_shape:
        sk = body.skeleton
        tz = sk.dof_index("root_tz")
        liks = []
        for fp in fits:
            scene = Scene(body.pose_vertices, cams, body.mesh.faces, cull_backfaces=body.mesh.is_closed)
            # the XOR (module docstring): the relaxed coverage term favours large bodies
            lik = make_likelihood(config.fit_energy, fp.obs, scene)
            lik.set_layer(config.layers - 1)
            liks.append(lik)
        energy = JointShapeEnergy(shape, liks, cams, poses, tz)
        shape_dir = snapshots / "shape" if snapshots is not None else None
        if shape_dir is not None:
            shape_dir.mkdir(parents=True, exist_ok=True)

        def refine(
            k: int, new_body: Body, p: np.ndarray, gen: np.random.Generator, local: bool = True
        ) -> tuple[np.ndarray, float]:
            """Frame k's pose refitted on ``new_body`` from ``p`` by the stage-5 CMA-ES: in small ranges
            (``local``, the height profile) or with stage 5's wide step and budget."""
            fp = fits[k]
            limits = load_joint_limits(new_body.skeleton)
            scene = Scene(
                new_body.pose_vertices, cams, new_body.mesh.faces, cull_backfaces=new_body.mesh.is_closed
            )
            kp = keypoints if fp.seeded else None
            lik = _with_keypoints(make_likelihood(config.fit_energy, fp.obs, scene), fp.obs, scene, kp,
                                  fp.frame, full_cams, new_body.skeleton)  # fmt: skip
            lik.set_layer(config.layers - 1)
            if config.shape_pose_evals == 0:
                return p, float(lik(p[None])[0])
            bounds = Bounds(limits.lower, limits.upper)
            if not local:
                p, e = whole_pose(lik, p, bounds, new_body.skeleton, evals=config.refine_evals,
                                  restarts=1, sigma=config.refine_sigma, popsize=config.refine_popsize,
                                  rng=gen)  # fmt: skip
                if config.limb_starts > 0 and not fp.seeded:  # stage 5b on the new body too
                    relaxed = relaxed_energy(new_body, cams, fp.obs, config.layers)
                    p, e = limb_stage(lik, relaxed, p, e, new_body.skeleton, bounds, config, gen)
                return p, e
            # the pose adjusted in small ranges with the shape (thesis 4.4.2)
            return whole_pose(
                lik, p, bounds, new_body.skeleton, evals=config.shape_pose_evals, restarts=1,
                sigma=config.shape_pose_sigma, popsize=config.refine_popsize, rng=gen,
                sigma_root=0.1 * config.shape_pose_sigma,
            )  # fmt: skip

        def on_round(r: int, feats: np.ndarray, ps: np.ndarray, per_frame: np.ndarray) -> None:
            nonlocal body, features
            features = feats
            body = shape.make(features)
            record(f"shape_{r}", float(per_frame[0]), ps[0], fits[0].obs)
            if shape_dir is not None:
                for k, fp in enumerate(fits):
                    write_png(shape_dir / f"round{r}_frame{fp.frame:06d}.png", sheet(fp.frame, fp.obs, ps[k]))
            tick(f"shape round {r}")

        settings = ShapeFitSettings(
            rounds=config.shape_rounds, evals=config.shape_evals, probe=config.shape_probe
        )
        features, poses, rounds_rec = fit_shape(energy, features, settings, rng, refine, on_round)
        body = shape.make(features)
        shape_record = {
            "frames": [int(f) for f in frames],
            "chosen_by": chosen_by,
            "start_height_m": start_h,
            "start_features": dict(zip(shape.names, map(float, start), strict=True)),
            "per_frame": [
                {
                    "frame": int(fp.frame),
                    "seeded": fp.seeded,
                    "pose_energy": fp.energy,
                    "energy": float(rounds_rec[-1]["per_frame"][k]),
                    "pose": [float(x) for x in poses[k]],
                }
                for k, fp in enumerate(fits)
            ],
            "rounds": rounds_rec,
            "settings": {
                "rounds": config.shape_rounds,
                "evals": config.shape_evals,
                "pose_evals": config.shape_pose_evals,
                "pose_sigma": config.shape_pose_sigma,
                "probe_m": config.shape_probe,
            },
        }
    pose = poses[0]
    offsets = None
    with_lm = [k for k, fp in enumerate(fits) if fp.landmarks is not None]
    if with_lm:
        # the landmark offsets from every shape frame with landmarks (one pose does not decide them)
        offsets = fit_offsets(poses[with_lm], body.skeleton, np.stack([fits[k].landmarks for k in with_lm]))
    return InitResult(body, features, pose, stages, offsets, shape_record)


@dataclass
class NeedleInit:
    """Outcome of :func:`fit_needle_body`: the needle ``layout`` and ``lengths``, the ``body``, the
    shape frames' ``poses`` on it (the fitted frame first), one record per round."""

    layout: NeedleLayout
    lengths: np.ndarray
    body: Body
    frames: list[int]
    poses: np.ndarray
    rounds: list[dict]
    infos: list


def fit_needle_body(
    observer: Observer,
    frame: int,
    result: InitResult,
    config: InitConfig,
    *,
    keypoints: SessionKeypoints | None = None,
    progress: Progress | None = None,
    snapshots: Path | None = None,
    proportions: HeightProportions | None = None,
) -> NeedleInit:
    """The needle body (thesis 4.3.1) fitted with the data-driven body's stages (issue 16).

    ``result`` is :func:`initialise` on the capsule body (:class:`CapsuleShape`): its pose hierarchy
    (stages 1-5, seeded by the landmarks where the session has them) on the shape frames, and its
    height fitted over them. Then ``rounds`` rounds of

    1. the needles (eq. 4.3.1, Powell) fitted over all the shape frames at once, their poses held
       (:func:`pipeline.body.needle_fit.fit_discrete` with several poses), to the frames' sharp
       silhouettes (:class:`SharpSilhouettes`; the downscaled subtraction makes a fat body);
    2. every shape frame's pose refitted on the needle body: the whole-pose CMA-ES (stage 5) from its
       pose, and in the first round also the whole hierarchy (stages 1-5) from scratch; the lower XOR
       wins. The capsule's limbs are round and its torso generic: on the raster walk its arms settled
       inside the torso (elbows 250 mm off) where the needle body's hierarchy finds them;

    and a last needle fit on the final poses. The thesis fits the needles to one frame with the pose
    known (4.4.1); with the pose estimated, one frame's errors go into the needles and back.
    ``frame``: the fitted frame (the only one when ``config.fit_shape`` is off).

    ``proportions`` (MakeHuman's skeleton for the height, which ``result.body`` stands on): the
    needles then start from the population's body for the fitted height
    (:meth:`HeightProportions.surface`, read along every needle:
    :meth:`~pipeline.body.needle.NeedleLayout.prior_lengths`) instead of round cross-sections, the
    poses of round 0 are refitted on that body before any needle fit, and the fits' smoothness and
    ordering terms hold the departure from it (:func:`pipeline.body.needle_fit.discrete_energy_terms`).
    Silhouettes cannot tell a skeleton moved forward from a torso thicker in front: from round
    cross-sections about the joints (MakeHuman's spine sits in the back of the torso, its middle
    50-75 mm in front of Spine1 for the raster subjects) the fitted needle torso came out centred on
    the spine and the tracked skeleton stood in front of the truth (raster walk: Hips 28 mm, Spine1
    50 mm, the hip joints 20-39 mm; benchmarks/track/README.md, session 8).
    """
    rounds = config.needle_rounds
    sk = result.body.skeleton
    cams = observer.cameras
    shape_fit = result.shape_fit or {}
    per_frame = shape_fit.get("per_frame") or []
    frames = [int(r["frame"]) for r in per_frame] or [int(frame)]  # the fitted frame first
    poses = np.stack([np.asarray(r["pose"], dtype=np.float64) for r in per_frame] or [result.pose])
    seeded = [bool(r.get("seeded")) for r in per_frame] or [False]
    sharp = SharpSilhouettes(observer)
    frames_obs = [sharp.observe(f) for f in frames]
    masks = np.stack([o.masks for o in frames_obs])
    layout = needle_layout(sk)
    limits = load_joint_limits(sk)
    bounds = Bounds(limits.lower, limits.upper)
    rng = np.random.default_rng(config.seed + 1)
    lengths = None
    records: list[dict] = []
    infos = []
    height = float(sk.rest_positions[:, 2].max())
    steps = rounds * (len(frames) + 1) + 1
    done = [0]

    def tick(name: str) -> None:
        done[0] += 1
        report(progress, done[0], steps, name)

    def xor_of(body: Body, k: int) -> Likelihood:
        scene = Scene(body.pose_vertices, cams, body.mesh.faces, cull_backfaces=body.mesh.is_closed)
        kp = keypoints if seeded[k] else None  # the keypoint term where the frame was seeded (as init)
        lik = _with_keypoints(make_likelihood(config.fit_energy, frames_obs[k], scene), frames_obs[k], scene,
                              kp, frames[k], observer.session.cameras, sk)  # fmt: skip
        lik.set_layer(config.layers - 1)
        return lik

    prior = None
    if proportions is not None and proportions.surface_intercept is not None:
        prior = layout.prior_lengths(*proportions.surface(float(result.features[0])))
        lengths = prior
    for r in range(rounds + 1):
        if r > 0 or prior is None:  # with a prior body, round 0 refits the poses on it first
            lengths, fit = fit_needles(layout, poses, cams, masks, lengths=lengths, prior=prior)
            infos = fit
        tick(f"needles round {r}")
        body = Body(sk, layout.mesh(lengths), "needle", poses[0])
        if r == rounds:
            break
        xor_frames = (fit[-1].xor_frames or [fit[-1].xor_after]) if infos else None
        record = {"round": r, "xor_frames": xor_frames, "prior": prior is not None, "frames": []}
        for k, f in enumerate(frames):
            lik = xor_of(body, k)
            before = float(lik(poses[k][None])[0])
            evals = config.refine_evals if k == 0 else config.shape_pose_evals
            p, e = poses[k], before
            if evals > 0:
                p, e = whole_pose(lik, poses[k], bounds, sk, evals=evals, restarts=1, rng=rng,
                                  sigma=config.refine_sigma, popsize=config.refine_popsize)  # fmt: skip
            source = "whole_pose"
            if r == 0:
                fp = fit_pose(observer, f, body, config, rng, obs=frames_obs[k], keypoints=keypoints,
                              height=height, refine_restarts=None if k == 0 else 1)  # fmt: skip
                e_h = float(lik(fp.pose[None])[0])
                if e_h < e:
                    p, e, source = fp.pose, e_h, "hierarchy"
            poses[k] = p
            record["frames"].append({"frame": f, "energy_before": before, "energy": e, "from": source})
            log.info("needle round %d, frame %d: XOR %.4f -> %.4f (%s)", r, f, before, e, source)
            tick(f"needle round {r}: frame {f} pose")
        records.append(record)
    if snapshots is not None:
        verts = body.pose_vertices(poses[:1])[0]
        write_png(snapshots / "needle.png",
                  contour_overlay(observer.images(frames[0]), model_silhouettes(verts, body.mesh.faces, cams),
                                  frames_obs[0].masks))  # fmt: skip
    return NeedleInit(layout, lengths, body, frames, poses, records, infos)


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
    elif body == "capsule":
        shape = CapsuleShape()
    elif body == "needle":
        # the needle body (4.3.1): the capsule's stages, then its needles and the poses on it
        # (fit_needle_body), on MakeHuman's skeleton for the height where the shape space is here
        shape = CapsuleShape(load_height_proportions(shape_space))
    else:
        raise InputError(f"body must be pca, capsule or needle, not {body!r}", field="--body")
    out = Path(out)
    check_output_path(out, "--out")
    session.check_frames(frame, frame + 1)  # the fitted frame of every camera, and the plates
    observer = Observer(
        session, ObservationConfig(long_side=config.long_side, silhouettes=config.silhouettes)
    )
    # the frames the shape and its start are read from, surveyed across the take
    surveyed = candidate_frames(usable_frames(observer), frame) if _surveys(shape, config) else [frame]
    observer.check_frames(surveyed)  # their masks, where they are used
    if all(src.kind == "images" for src in session.sources):
        for f in surveyed:
            session.check_frames(f, f + 1)
    else:
        session.check_frames(0, max(surveyed) + 1)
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
        needle = None
        if body == "needle":
            props = shape.proportions if isinstance(shape, CapsuleShape) else None
            needle = fit_needle_body(observer, frame, result, config, keypoints=keypoints, progress=progress,
                                     snapshots=snaps, proportions=props)  # fmt: skip
            result.pose = needle.poses[0]
            extra = {"frames": needle.frames, "rounds": needle.rounds,
                     "stages": [i.to_dict() for i in needle.infos]}  # fmt: skip
            save_needle_subject(needle.layout, needle.lengths, out, result.pose, extra=extra)
            result.body = load_body(out)
        else:
            shape.save(result.body, result.features, result.pose, out)
        if result.offsets is not None:
            save_offsets(out, result.offsets)
        summary = {
            "frame": frame,
            "body": body,
            "features": dict(zip(shape.names, map(float, result.features), strict=True)),
            "standing_height_m": shape.standing_height(result.body, result.features),
            "stages": result.stages,
            "shape_fit": result.shape_fit,
            "silhouettes": observer.silhouette_report(),
            "landmarks": keypoints is not None,
        }
        if needle is not None:
            summary["needle_fit"] = {"frames": needle.frames, "rounds": needle.rounds}
        choice = None
        if anchor is not None:

            def fit(f: int, cfg: InitConfig) -> np.ndarray:  # the pose stages alone, the body held
                return initialise(observer, f, FixedShape(result.body), cfg, keypoints=keypoints).pose

            if needle is not None:  # the frames posed at the init's budget on the final body
                posed = dict(zip(needle.frames, needle.poses, strict=True))
            else:
                posed = {int(r["frame"]): np.asarray(r["pose"], dtype=np.float64)
                         for r in (result.shape_fit or {}).get("per_frame", [])}  # fmt: skip
            choice = select_anchor(observer, result.body, frame, result.pose, anchor, fit, config,
                                   anchor_frames, known=posed, progress=anchor_progress)  # fmt: skip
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
