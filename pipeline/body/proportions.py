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
hips' width by gender the largest) is the spread a height alone cannot tell.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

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

    def positions(self, height: float) -> np.ndarray:
        """(J, 3) joint positions for a standing height (metres)."""
        h = float(height)
        if not np.isfinite(h) or h <= 0.0:
            raise InputError(f"expected a positive height, got {height!r}", field="height")
        return self.intercept + h * self.slope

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
    return HeightProportions(tuple(names), coef[0].reshape(j, 3), coef[1].reshape(j, 3),
                             (float(heights.min()), float(heights.max())), residual)  # fmt: skip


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
