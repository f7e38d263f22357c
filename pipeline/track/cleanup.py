"""Clean clips: optional low-pass filter, then feet pinned while in contact (``mocap clean``).

Order: the low-pass (:mod:`pipeline.track.smoothing`, off by default) runs first so that it cannot
move a pinned foot again. Then, per foot (``LeftUpLeg - LeftLeg - LeftFoot`` and the right side),
contacts are detected from the ankle's height and speed (:mod:`pipeline.track.contacts`), the
ankle's target is the contact's mean position with smoothstep blends in and out, and the leg is
solved by analytic two-bone IK (:mod:`pipeline.track.leg_ik`) with the hip and the root untouched.
The foot keeps its world orientation wherever the pin acts (so it does not rock while planted) and
its children follow rigidly. The motion is re-expressed with BVH semantics first
(:func:`pipeline.io.bvh.to_bvh_motion`, channel orders kept); channels of joints that are not
changed keep their values.

Frames: FK in the DESIGN.md world (metres, Z up); local rotations go back to the file frame as
``R_j = G_parent^T G_j`` with ``G = M^T G_world M`` (``M`` the file-to-world axis change).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pipeline.core.errors import InputError
from pipeline.core.rotations import matrix_to_euler
from pipeline.io.bvh import to_bvh_motion
from pipeline.io.motion import Motion, make_euler_continuous
from pipeline.io.motion_fk import FILE_TO_WORLD, forward_kinematics
from pipeline.track.contacts import ContactConfig, detect_contacts, foot_slide, pin_targets, pin_weights
from pipeline.track.leg_ik import leg_rotations, two_bone_ik
from pipeline.track.smoothing import lowpass_motion

LEGS = {"left": ("LeftUpLeg", "LeftLeg", "LeftFoot"), "right": ("RightUpLeg", "RightLeg", "RightFoot")}


@dataclass(frozen=True)
class CleanConfig:
    """What ``mocap clean`` does.

    Parameters
    ----------
    feet : pin the feet while in contact.
    contact : detection and blending (:class:`ContactConfig`).
    lowpass : cutoff of the zero-phase Butterworth low-pass in Hz, 0 = off (the default).
    lowpass_order : Butterworth order (the forward-backward pass doubles it).
    """

    feet: bool = True
    contact: ContactConfig = field(default_factory=ContactConfig)
    lowpass: float = 0.0
    lowpass_order: int = 2

    def __post_init__(self) -> None:
        if not (np.isfinite(self.lowpass) and self.lowpass >= 0):
            raise InputError(
                f"must be 0 (off) or a positive frequency, got {self.lowpass!r}", field="lowpass"
            )
        if int(self.lowpass_order) < 1:
            raise InputError(f"must be at least 1, got {self.lowpass_order!r}", field="lowpass_order")


@dataclass(frozen=True)
class CleanResult:
    """The cleaned motion and what was done.

    Parameters
    ----------
    motion : the result (BVH semantics).
    contacts : foot ("left" / "right") -> ``[(start, stop), ...]`` contact frames.
    slide_before, slide_after : foot -> (C,) mm of horizontal slide per contact, before (after the
        low-pass, if any) and after pinning.
    """

    motion: Motion
    contacts: dict[str, list[tuple[int, int]]]
    slide_before: dict[str, np.ndarray]
    slide_after: dict[str, np.ndarray]

    def summary(self) -> dict:
        """JSON-ready figures: contacts per foot, mean and max slide per contact in mm."""

        def stats(d: dict[str, np.ndarray]) -> dict:
            allv = np.concatenate([v for v in d.values()]) if d else np.zeros(0)
            return {"mean_mm": float(allv.mean()) if allv.size else 0.0,
                    "max_mm": float(allv.max()) if allv.size else 0.0}  # fmt: skip

        return {"contacts": {k: [list(c) for c in v] for k, v in self.contacts.items()},
                "slide_before": stats(self.slide_before), "slide_after": stats(self.slide_after)}  # fmt: skip


def _leg_indices(motion: Motion) -> dict[str, tuple[int, int, int]]:
    names = motion.skeleton.names
    out = {}
    for side, chain in LEGS.items():
        if all(n in names for n in chain):
            idx = tuple(names.index(n) for n in chain)
            parents = motion.skeleton.parents
            if parents[idx[1]] != idx[0] or parents[idx[2]] != idx[1]:
                raise InputError(f"{chain[1]} must be the child of {chain[0]} and {chain[2]} of {chain[1]}",
                                 field="skeleton")  # fmt: skip
            out[side] = idx  # type: ignore[assignment]
    if not out:
        raise InputError(
            "no leg chain LeftUpLeg-LeftLeg-LeftFoot or RightUpLeg-RightLeg-RightFoot (CMU names)",
            field="skeleton",
        )
    return out


def _write_rotations(motion: Motion, values: np.ndarray, joint: int, local_world: np.ndarray) -> None:
    """Set ``joint``'s rotation channels in ``values`` from its local rotation in world axes."""
    local = FILE_TO_WORLD.T @ local_world @ FILE_TO_WORLD
    j = motion.skeleton.joints[joint]
    order = j.rotation_order
    if len(order) != 3:
        raise InputError(f"needs 3 rotation channels to be re-posed, has {order or 'none'}", field=j.name)
    cols = motion.skeleton.channel_slice(joint)
    idx = [cols.start + k for k, c in enumerate(j.channels) if c.endswith("rotation")]
    values[:, idx] = make_euler_continuous(np.degrees(matrix_to_euler(local, order)), order)


def pin_feet(motion: Motion, config: ContactConfig | None = None) -> tuple[Motion, dict, dict, dict]:
    """Feet pinned while in contact (module docstring); returns the motion, contacts, slides before/after."""
    config = config or ContactConfig()
    legs = _leg_indices(motion)
    pos, rot = forward_kinematics(motion.skeleton, motion.values, world=True, return_rotations=True)
    values = motion.values.copy()
    parents = motion.skeleton.parents
    contacts, before, after = {}, {}, {}
    for side, (h, k, a) in legs.items():
        foot = pos[:, a]
        found = detect_contacts(foot, motion.fps, config)
        contacts[side] = found
        before[side] = foot_slide(foot, found)
        if not found:
            after[side] = before[side]
            continue
        target = pin_targets(foot, found, config.blend)
        new_knee, new_ankle = two_bone_ik(pos[:, h], pos[:, k], foot, target)
        thigh, shin = leg_rotations(pos[:, h], pos[:, k], foot, new_knee, new_ankle, rot[:, h], rot[:, k])
        weight, _ = pin_weights(len(foot), found, config.blend)
        act = weight > 0
        parent_of_hip = rot[:, parents[h]] if parents[h] >= 0 else np.broadcast_to(np.eye(3), rot[:, h].shape)
        sl = np.flatnonzero(act)
        vals = values[sl]  # a copy (fancy indexing): written back below
        _write_rotations(motion, vals, h, np.swapaxes(parent_of_hip[sl], -1, -2) @ thigh[sl])
        _write_rotations(motion, vals, k, np.swapaxes(thigh[sl], -1, -2) @ shin[sl])
        _write_rotations(motion, vals, a, np.swapaxes(shin[sl], -1, -2) @ rot[sl, a])
        values[sl] = vals
    out = Motion(motion.skeleton, values, motion.frame_time)
    new_pos = forward_kinematics(out.skeleton, out.values, world=True)
    for side, (_, _, a) in legs.items():
        if contacts[side]:
            after[side] = foot_slide(new_pos[:, a], contacts[side])
    return out, contacts, before, after


def clean_motion(motion: Motion, config: CleanConfig | None = None) -> CleanResult:
    """Low-pass (if asked), then pin the feet (if asked); see the module docstring."""
    config = config or CleanConfig()
    m = to_bvh_motion(motion, order=None, units=motion.skeleton.scale)
    if config.lowpass > 0:
        m = lowpass_motion(m, config.lowpass, config.lowpass_order)
    if not config.feet:
        return CleanResult(m, {}, {}, {})
    m, contacts, before, after = pin_feet(m, config.contact)
    return CleanResult(m, contacts, before, after)
