"""MakeHuman's joint placement for a standing height: the shape space's skeleton regressed on height.

The capsule and needle bodies (pipeline/body/primitives.py, pipeline/body/needle.py) are fitted to
the images by their height and radii only, so their joints sit wherever their rest skeleton puts
them inside the body, and MPJPE (against the MakeHuman rig's joints, the product's skeleton
definition: DESIGN.md) charges every frame for the difference. The hand-made template
(``assets/skeleton.toml``) scaled uniformly to the height put, on the raster walk (1.80 m), the
Spine 124 mm, Spine1 76 mm, Neck 55 mm, the hip joints 34 mm and the knees 51 mm lower than the
MakeHuman rig's (relative to the Hips joint), the hips 20 mm narrower: the needle body tracked at
1.79x the data-driven body's MPJPE (benchmarks/track/README.md, "The needle body"), the hips 48 mm
against 6 mm. The thesis' needle model has its skeleton given (4.4.1: "the true pose of the skeleton
is assumed to be known"), so it never had to place joints.

:func:`height_proportions` gives instead the population's expected skeleton at a height: every
joint coordinate of the shape space's synthesised bodies (thesis 4.3.2; the bodies on the floor,
their joints from the rig placement as in :func:`pipeline.body.subject.make_subject`) regressed
linearly on the bodies' measured standing height, by least squares. Over the population the other
features (weight, muscle, gender, shape) vary independently of the height, so the regression is
their average at that height rather than one arbitrary body; its residual (a few mm to ~2 cm, the
hips' width by gender the largest) is the spread a height alone cannot tell. Against the
ground-truth subjects of the raster sessions the regression is 9.4 mm from the rig's joints over the
16 evaluation joints at 1.80 m, 6.6 mm at 2.00 m, 8.4 mm at 1.50 m (the template: 82, 86, 80 mm).

MakeHuman's spine joints sit in the back of the torso (the body's front-back middle is 49 mm in
front of Spine and Spine1 for the population's mean at 1.80 m, 66-78 mm for the 80 kg raster
subject), so a capsule torso centred on them stands behind the body and the silhouettes pull the
whole skeleton forward: :meth:`HeightProportions.capsule_parts` moves the torso capsules by the
population's mean offset (:func:`_torso_centres`). On the raster walk that lowered the tracked
needle body's torso and leg joints from 26.9 to 23.9 mm, the mean of three seeds
(benchmarks/track/README.md, "session 7").

:meth:`HeightProportions.surface` is the population's body surface regressed on height the same way
(the PCA weights regressed, then mapped: the vertices are linear in them), so the skeleton for a
height sits inside it as MakeHuman's rig sits inside its bodies. The needle body starts from it and
its fit holds the departure from it (:func:`pipeline.track.init.fit_needle_body`): read along the
needles (:meth:`pipeline.body.needle.NeedleLayout.prior_lengths`) it gives the torso 40-60 mm more
in front of the spine than behind, where round cross-sections about the joints gave the fitted needle
torso a centre 5-10 mm from the spine and the tracked skeleton stood 24 mm (Hips) to 44 mm (Spine1)
in front of the truth (benchmarks/track/README.md, "session 8").
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from pipeline.body.measure import quads_to_triangles
from pipeline.body.primitives import DEFAULT_PARTS, CapsulePart
from pipeline.body.primitives import REFERENCE_HEIGHT as PRIMITIVE_HEIGHT
from pipeline.body.skeleton import BodySkeleton
from pipeline.core.errors import InputError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class HeightProportions:
    """Joint positions linear in the standing height: ``positions(h) = intercept + h * slope``.

    Attributes
    ----------
    joint_names : the rig's joint names (skeleton joints, CMU MotionBuilder names).
    intercept, slope : (J, 3) metres and metres per metre; world frame, Z up, on the floor.
    height_range : (low, high) standing heights of the population, metres.
    residual : (J,) RMS distance of the population's joints from the regression, metres.
    """

    joint_names: tuple[str, ...]
    intercept: np.ndarray
    slope: np.ndarray
    height_range: tuple[float, float]
    residual: np.ndarray
    torso_centres: dict[str, float] = field(default_factory=dict)
    surface_intercept: np.ndarray | None = None
    surface_slope: np.ndarray | None = None
    surface_triangles: np.ndarray | None = None

    def capsule_parts(self) -> tuple[CapsulePart, ...]:
        """The capsule body's parts with the torso capsules moved forward to the torso's middle
        (:data:`pipeline.body.primitives.DEFAULT_PARTS` otherwise): MakeHuman's spine joints sit in
        the back, and a capsule centred on them stands 66-78 mm behind the body's middle at the
        spine (1.80 m / 80 kg raster subject), which the silhouettes pay for by moving the whole
        skeleton forward (tracked Spine1 49 mm, Hips 26 mm ahead on the raster walk)."""
        parts = []
        for part in DEFAULT_PARTS:
            if part.start in self.torso_centres and part.end in self.torso_centres:
                # offsets are for a REFERENCE_HEIGHT body (capsule_body scales them to the skeleton)
                y0, y1 = (PRIMITIVE_HEIGHT * self.torso_centres[j] for j in (part.start, part.end))
                part = replace(part, start_offset=(0.0, y0, 0.0), end_offset=(0.0, y1, 0.0))
            parts.append(part)
        return tuple(parts)

    def positions(self, height: float) -> np.ndarray:
        """(J, 3) joint positions for a standing height (metres)."""
        h = float(height)
        if not np.isfinite(h) or h <= 0.0:
            raise InputError(f"expected a positive height, got {height!r}", field="height")
        return self.intercept + h * self.slope

    def surface(self, height: float) -> tuple[np.ndarray, np.ndarray]:
        """The population's body surface regressed on height, in the rest pose on the floor, the
        same regression as the joints (so :meth:`skeleton` sits inside it as MakeHuman's rig sits in
        its bodies): (V, 3) vertices, metres, and (F, 3) int triangles. ``InputError`` where the
        shape space gave no surface."""
        if self.surface_intercept is None or self.surface_slope is None or self.surface_triangles is None:
            raise InputError("these proportions hold no body surface", field="surface")
        h = float(height)
        if not np.isfinite(h) or h <= 0.0:
            raise InputError(f"expected a positive height, got {height!r}", field="height")
        return self.surface_intercept + h * self.surface_slope, self.surface_triangles

    def skeleton(self, height: float, skeleton: BodySkeleton) -> BodySkeleton:
        """``skeleton`` with the rest positions of ``height`` for the joints named here (the others,
        none for the 25-DOF skeleton, keep theirs)."""
        pos = np.array(skeleton.rest_positions)
        table = self.positions(height)
        for j, name in enumerate(skeleton.joint_names):
            if name in self.joint_names:
                pos[j] = table[self.joint_names.index(name)]
        return skeleton.with_rest_positions(pos)


def height_proportions(space) -> HeightProportions:
    """The regression of the shape space population's joints on its measured standing height.

    ``space``: a :class:`pipeline.body.shape_space.ShapeSpace` with its population (its bodies' PCA
    weights and measured features; stored since format 1)."""
    from pipeline.body.subject import joint_table

    pop = space.population
    if not pop or "weights" not in pop or "features" not in pop:
        raise InputError("the shape space keeps no population to regress on", field="population")
    weights = np.asarray(pop["weights"], dtype=np.float64)
    heights = np.asarray(pop["features"], dtype=np.float64)[:, 0]  # FEATURES[0] = "height", measured
    if weights.shape[0] < 3 or np.ptp(heights) <= 0.0:
        raise InputError("the population must hold bodies of several heights", field="population")
    # the bone ends are means of vertex sets, linear in the PCA weights: ends(mean) + p . ends(c_k)
    nb = space.n_body_vertices
    names, j_mean = joint_table(space.joints.bone_names, *space.joints.ends(space.mean))
    bones = space.joints.bone_names
    j_comp = np.stack([joint_table(bones, *space.joints.ends(c))[1] for c in space.components])
    joints = j_mean + np.tensordot(weights, j_comp, axes=1)  # (N, J, 3)
    floor = np.min(space.mean[:nb, 2] + weights @ space.components[:, :nb, 2], axis=1)
    joints[..., 2] -= floor[:, None]  # on the floor, as make_subject puts the bodies
    design = np.stack([np.ones_like(heights), heights], axis=1)
    coef, *_ = np.linalg.lstsq(design, joints.reshape(len(heights), -1), rcond=None)
    fitted = (design @ coef).reshape(joints.shape)
    residual = np.sqrt(np.mean(np.sum((joints - fitted) ** 2, axis=-1), axis=0))
    j = joints.shape[1]
    centres = _torso_centres(space, weights, floor, heights, names, joints)
    # the surface by the same least squares, without forming the (N, V, 3) population: the
    # vertices are linear in the weights, so their regression is the weights' regressed
    pinv = np.linalg.pinv(design)  # (2, N)
    w_coef, f_coef = pinv @ weights, pinv @ floor  # (2, K), (2,)
    surf = np.stack([c0 * space.mean[:nb] + np.tensordot(wc, space.components[:, :nb], axes=1)
                     for c0, wc in zip((1.0, 0.0), w_coef, strict=True)])  # fmt: skip
    surf[..., 2] -= f_coef[:, None]
    tris = quads_to_triangles(space.faces).astype(np.int64)
    return HeightProportions(tuple(names), coef[0].reshape(j, 3), coef[1].reshape(j, 3),
                             (float(heights.min()), float(heights.max())), residual, centres,
                             surf[0], surf[1], tris)  # fmt: skip


TORSO_JOINTS = ("Hips", "Spine", "Spine1", "Neck")
STRIP_HALF_WIDTH = 0.08  # metres: the torso's middle strip, |x| below it (the arms hang further out)
BAND_HALF_HEIGHT = 0.025  # metres: the slice of the strip at a joint's height


def _torso_centres(space, weights, floor, heights, names, joints) -> dict[str, float]:
    """The forward (world y) offset of the body's front-back middle from each torso joint, at the
    joint's height on the body's middle strip, as a fraction of the standing height: the mean over
    the population. Only the strip's vertices of the mean body are followed through the bodies."""
    nb = space.n_body_vertices
    strip = np.flatnonzero(np.abs(space.mean[:nb, 0]) < STRIP_HALF_WIDTH)
    verts = space.mean[strip] + np.tensordot(weights, space.components[:, strip], axes=1)  # (N, S, 3)
    verts[..., 2] -= floor[:, None]
    out = {}
    for name in TORSO_JOINTS:
        if name not in names:
            continue
        j = joints[:, names.index(name)]  # (N, 3)
        offs = []
        for i in range(len(heights)):
            band = verts[i, np.abs(verts[i, :, 2] - j[i, 2]) < BAND_HALF_HEIGHT, 1]
            if band.size:
                offs.append((0.5 * (band.min() + band.max()) - j[i, 1]) / heights[i])
        if offs:
            out[name] = float(np.mean(offs))
    return out


def load_height_proportions(path: str | os.PathLike | None = None) -> HeightProportions | None:
    """:func:`height_proportions` of the shape space at ``path`` (default: the cached one), or
    ``None`` with a log line where it has not been fetched / built (the template skeleton stays)."""
    from pipeline.body import shape_space as ss

    p = Path(path) if path is not None else ss.default_path()
    if not p.is_file():
        log.info("no shape space at %s: the capsule / needle body keeps the template skeleton "
                 "(assets/skeleton.toml scaled to the height), not MakeHuman's proportions", p)  # fmt: skip
        return None
    return height_proportions(ss.load(p))
