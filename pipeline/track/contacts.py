"""Foot contacts of a motion: detection from height and speed, pin weights, and foot sliding.

Conventions: world frame, metres, Z up, floor at z = 0 (DESIGN.md section 3); ``foot`` is the
(F, 3) trajectory of one foot joint (the ankle, ``LeftFoot`` / ``RightFoot``) at ``fps`` frames per
second. A contact is a run of frames ``[start, stop)``.

A frame is in contact when the foot is low and slow (the usual detector of mocap clean-up tools):
``z < z_floor + height`` and ``|v| < speed``, with ``z_floor`` the foot's 5th-percentile height over
the clip (its standing height above the sole) and ``v`` the central-difference velocity, both of
the trajectory low-passed at ``smooth`` Hz (tracked feet jitter by centimetres from frame to frame,
which alone reads as 0.5-1 m/s). Runs shorter than ``min_frames`` are dropped and gaps shorter
than ``min_frames`` closed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.core.errors import InputError
from pipeline.core.validate import as_array
from pipeline.track.smoothing import lowpass


@dataclass(frozen=True)
class ContactConfig:
    """Contact detection and pinning.

    Parameters
    ----------
    height : metres above the foot's floor level that still count as contact.
    speed : metres per second below which a low foot counts as planted.
    min_frames : shortest contact kept, and longest gap closed (frames).
    blend : frames over which the pin fades in before and out after a contact.
    smooth : cutoff (Hz) of the low-pass applied to the trajectory before detection; 0 = none.
    """

    height: float = 0.05
    speed: float = 0.5
    min_frames: int = 3
    blend: int = 4
    smooth: float = 4.0

    def __post_init__(self) -> None:
        for name in ("height", "speed"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"must be a positive number, got {v!r}", field=f"contact.{name}")
        if int(self.min_frames) < 1:
            raise InputError(f"must be at least 1, got {self.min_frames!r}", field="contact.min_frames")
        if not (np.isfinite(self.smooth) and self.smooth >= 0):
            raise InputError(f"must be 0 (off) or a frequency, got {self.smooth!r}", field="contact.smooth")
        if int(self.blend) < 0:
            raise InputError(f"must be 0 or more, got {self.blend!r}", field="contact.blend")


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[start, stop)`` of every run of True in a (F,) bool array."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    edges = np.flatnonzero(m[1:] != m[:-1])
    return [(int(a), int(b)) for a, b in zip(edges[0::2], edges[1::2], strict=True)]


def detect_contacts(
    foot: np.ndarray, fps: float, config: ContactConfig | None = None
) -> list[tuple[int, int]]:
    """Contact runs of one foot (module docstring).

    Parameters
    ----------
    foot : (F, 3) float64, metres, world frame.
    fps : frames per second.

    Returns
    -------
    ``[(start, stop), ...]`` sorted, non-overlapping.
    """
    config = config or ContactConfig()
    foot = as_array(foot, "foot", shape=(None, 3))
    if len(foot) < 2:
        return []
    if config.smooth > 0 and len(foot) > 3:
        foot = lowpass(foot, fps, min(config.smooth, 0.45 * fps))
    z = foot[:, 2]
    floor = np.percentile(z, 5)
    speed = np.linalg.norm(np.gradient(foot, axis=0), axis=1) * fps
    mask = (z < floor + config.height) & (speed < config.speed)
    k = int(config.min_frames)
    out: list[tuple[int, int]] = []
    for a, b in runs(mask):
        if out and a - out[-1][1] < k:  # close short gaps
            out[-1] = (out[-1][0], b)
        else:
            out.append((a, b))
    return [(a, b) for a, b in out if b - a >= k]


def pin_weights(n_frames: int, contacts: list[tuple[int, int]], blend: int) -> tuple[np.ndarray, np.ndarray]:
    """How much each frame follows which contact's pin.

    Returns
    -------
    weight : (F,) float64 in [0, 1]: 1 inside a contact, a smoothstep ramp over ``blend`` frames on
        either side, 0 elsewhere.
    owner : (F,) int, the contact each frame's weight belongs to (-1: none).
    """
    weight, owner = np.zeros(n_frames), np.full(n_frames, -1)
    f = np.arange(n_frames)
    for i, (a, b) in enumerate(contacts):
        # distance in frames outside [a, b - 1]; smoothstep 3t^2 - 2t^3 of 1 - dist / (blend + 1)
        dist = np.maximum(a - f, f - (b - 1)).clip(min=0)
        t = np.clip(1.0 - dist / (blend + 1.0), 0.0, 1.0)
        w = t * t * (3.0 - 2.0 * t)
        take = w > weight
        weight[take], owner[take] = w[take], i
    return weight, owner


def pin_targets(foot: np.ndarray, contacts: list[tuple[int, int]], blend: int) -> np.ndarray:
    """Where the foot should be: each contact's mean position, blended with the motion's own path.

    Parameters
    ----------
    foot : (F, 3) float64, the foot's trajectory.

    Returns
    -------
    (F, 3) float64 targets (equal to ``foot`` away from contacts).
    """
    foot = as_array(foot, "foot", shape=(None, 3))
    weight, owner = pin_weights(len(foot), contacts, blend)
    pins = np.array([foot[a:b].mean(axis=0) for a, b in contacts]).reshape(-1, 3)
    out = foot.copy()
    hit = owner >= 0
    out[hit] = (1.0 - weight[hit, None]) * foot[hit] + weight[hit, None] * pins[owner[hit]]
    return out


def foot_slide(foot: np.ndarray, contacts: list[tuple[int, int]]) -> np.ndarray:
    """Horizontal slide of the foot during each contact: path length in the floor plane, millimetres.

    Parameters
    ----------
    foot : (F, 3) float64, metres.

    Returns
    -------
    (C,) float64, mm per contact.
    """
    foot = as_array(foot, "foot", shape=(None, 3))
    out = [np.linalg.norm(np.diff(foot[a:b, :2], axis=0), axis=1).sum() * 1000.0 for a, b in contacts]
    return np.asarray(out, dtype=np.float64)
