"""A limb searched from a grid of starts over its joint limits: init's stage 5b and the tracker's
per-frame limb search (beyond the thesis).

Both the init and the tracker move every DOF from a start near the answer with a step of a few
tenths of a radian, so a limb whose true pose lies in another basin stays where it is although the
true pose scores lower: in the init a raised or strongly bent limb (crouch_F frame 0: the right
forearm 528 mm off, :mod:`pipeline.track.init`, stage 5b), in tracking a forearm lost in a fast arm
swing that the next frames keep (walk_A frames 38-50: the right arm 50-57 mm MPJPE; the tracked
pose with the true right arm's four DOFs scores 0.53-0.61 against the tracked 0.59-0.71, so the
search fails, not the likelihood; ``benchmarks/track/README.md``, "Session 9").

:func:`limb_restarts` screens a grid (:func:`limb_start_grid`) over a limb's ball joint and hinge,
the rest of the body held, at the widest layer of a relaxed energy (one evaluation per start), fits
the best starts and keeps a result where the sharp energy is lower. With ``gate`` a limb's starts
are fitted only where the grid's best already scores below the limb as it is at that layer: the
init measured that such a gate keeps 84-93 % of the gain for a third of the fits
(``benchmarks/init/README.md``, "Gating"); the tracker, which runs this on every frame, uses it.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Collection, Sequence

import numpy as np

from pipeline.core.errors import InputError
from pipeline.observe.likelihood import Likelihood
from pipeline.optimise import Bounds

log = logging.getLogger(__name__)

# a limb: its ball joint (the DOFs named JOINT_*) and the hinge below it
LIMBS: dict[str, str] = {"l_shoulder": "l_elbow_flexion", "r_shoulder": "r_elbow_flexion",
                         "l_hip": "l_knee_flexion", "r_hip": "r_knee_flexion"}  # fmt: skip


def limb_groups(skeleton, joints: Sequence[str] = tuple(LIMBS)) -> list[tuple[list[int], int]]:
    """The DOF indices ``(ball joint DOFs, hinge)`` of each limb named in ``joints`` (keys of
    :data:`LIMBS`), in that order."""
    names = [d.name for d in skeleton.dofs]
    out = []
    for joint in joints:
        if joint not in LIMBS:
            raise InputError(f"unknown limb {joint!r}; choose from {', '.join(LIMBS)}", field="limbs")
        group = [i for i, n in enumerate(names) if n.startswith(joint + "_")]
        if not group or LIMBS[joint] not in names:
            raise InputError(f"the skeleton has no DOFs for the limb {joint!r}", field="limbs")
        out.append((group, names.index(LIMBS[joint])))
    return out


def limb_start_grid(rest: np.ndarray, lower: np.ndarray, upper: np.ndarray, cells: int = 3) -> np.ndarray:
    """Starts for a limb's DOFs (a ball joint and its hinge) spread over their joint limits: every
    combination of, per DOF, its ``rest`` value and the centres of ``cells`` equal cells of its
    range ``lower..upper`` (the shoulder's: the arm across the body, out to the side, above the
    shoulder; behind, forward, overhead; the elbow straight, half and strongly bent), the all-rest
    combination left out: ``(cells + 1) ** len(rest) - 1`` rows. Nothing in it depends on a session.
    The rest values matter: on walk_A's lost right arm (frames 38-45) the grid without them (the
    centres only, 81 starts) found no start below the tracked arm, the grid with them every time."""
    rest, lower, upper = (np.asarray(a, dtype=np.float64) for a in (rest, lower, upper))
    centres = lower[:, None] + (upper - lower)[:, None] * (np.arange(cells) + 0.5)[None] / cells
    values = np.concatenate([rest[:, None], centres], axis=1)  # (n, cells + 1), the rest first
    idx = np.stack(np.meshgrid(*[np.arange(cells + 1)] * len(rest), indexing="ij"), -1).reshape(-1, len(rest))
    return values[np.arange(len(rest))[None], idx][1:]


def limb_restarts(
    score: Likelihood,
    relaxed: Likelihood,
    pose: np.ndarray,
    energy: float,
    limbs: list[tuple[list[int], int]],
    pose_stage: Callable[[np.ndarray, list[int], np.ndarray], tuple[np.ndarray, float]],
    starts: int,
    bounds: Bounds,
    sigma: float = 0.35,
    *,
    cells: int = 3,
    held: Collection[int] = (),
    gate: bool = False,
    label: str = "init",
) -> tuple[np.ndarray, float]:
    """Every limb (ball joint DOFs, hinge) of the fitted ``pose`` (``energy`` by ``score``) from
    ``starts`` more starts, the rest of the body held where it is.

    The grid of :func:`limb_start_grid` (``cells`` per DOF; the DOFs in ``held`` kept at the pose's
    value in every start, free in the fit) is scored by ``relaxed`` at its first layer, one
    evaluation per start, the best ``starts`` of it fitted by ``pose_stage`` (from a step
    of ``sigma`` rad), and a result kept where ``score`` is lower. With ``gate`` only the starts that
    score below the limb as it is (at that first layer) are fitted. The limbs in turn, each on the
    pose the previous left. Returns the pose and its ``score``."""
    best = (pose.copy(), float(energy))
    for group, hinge in limbs:
        act = [*group, hinge]
        spread = [a for a in act if a not in held]  # the DOFs the grid spans; the held keep the pose's
        grid = limb_start_grid(np.zeros(len(spread)), bounds.lower[spread], bounds.upper[spread], cells)
        if len(spread) < len(act):  # the all-rest row differs from the pose where a DOF is held
            grid = np.concatenate([np.zeros((1, len(spread))), grid])
        cands = np.repeat(best[0][None], len(grid), axis=0)
        cands[:, spread] = grid
        relaxed.set_layer(0)  # where the fit starts: the widest basins
        screen = relaxed(cands)
        here, had = float(relaxed(best[0][None])[0]), best[1]
        for k in np.argsort(screen, kind="stable")[:starts]:
            if gate and not screen[k] < here:
                break
            p, _ = pose_stage(cands[k], act, np.full(len(act), sigma))
            e = float(score(p[None])[0])
            if e < best[1]:
                best = (p, e)
        # (the gate measured in benchmarks/init/README.md: the screen's best against the fitted limb)
        log.debug("%s: limb starts %d: first layer fitted %.4f, best start %.4f; energy %.4f -> %.4f",
                  label, group[0], here, float(screen.min()), had, best[1])  # fmt: skip
    return best


class SubsetEnergy:
    """``energy`` over the ``active`` DOFs of ``base`` (the others held), with ``set_layer``
    forwarded: the layered energy of a limb's fit."""

    def __init__(self, likelihood: Likelihood, base: np.ndarray, active: Sequence[int]) -> None:
        self.likelihood = likelihood
        self.base = np.asarray(base, dtype=np.float64)
        self.active = np.asarray(active, dtype=np.int64)

    def set_layer(self, layer: int) -> None:
        self.likelihood.set_layer(layer)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        full = np.repeat(self.base[None], len(x), axis=0)
        full[:, self.active] = x
        return self.likelihood(full)


__all__ = ["LIMBS", "SubsetEnergy", "limb_groups", "limb_restarts", "limb_start_grid"]
