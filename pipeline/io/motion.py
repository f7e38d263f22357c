"""Plain skeleton and motion objects for motion files (BVH, ASF/AMC), independent of any file format.

Conventions
-----------
- A :class:`Skeleton` is a tree of :class:`Joint` in topological order: joint 0 is the root and every
  parent comes before its children.
- A joint sits at the *head* of its bone. ``offset`` is its rest position relative to its parent joint,
  expressed in the parent's rest frame, in the file's length unit (``Skeleton.scale`` metres per unit).
  In the rest pose every joint frame is aligned with the file frame, so offsets are also file-frame
  vectors (BVH OFFSET; ASF ``direction * length`` of the parent bone).
- Channels use the BVH spelling: ``Xposition Yposition Zposition Xrotation Yrotation Zrotation``, plus
  ``length`` for the ASF ``l`` dof. :class:`Motion` holds one column per channel, in skeleton order
  (joint by joint, each joint's channels in its declared order). Angles are **degrees**, lengths are
  file units.
- The local rotation of joint ``j`` at one frame is ``R_j = A_j E_j A_j^T`` (``axis_mode="frame"``, the
  ASF bone axis and the BVH case with ``A = I``) or ``R_j = A_j E_j`` (``axis_mode="offset"``, the ASF
  root's pre-set orientation), where ``E_j`` composes the joint's rotation channels:

  * ``extrinsic=False`` (BVH): intrinsic, rotating axes, ``E = R_c1 R_c2 R_c3`` in channel order, so
    ``Zrotation Xrotation Yrotation`` is ``euler_to_matrix(angles, "ZXY")``;
  * ``extrinsic=True`` (ASF/AMC): static axes, applied in the listed order, ``E = R_c3 R_c2 R_c1``, so
    ``dof rx ry rz`` is ``Rz Ry Rx`` (the Acclaim rule: rotations about fixed axes in the given order).

  ``A_j = euler_to_matrix(axis, axis_order, extrinsic=True)`` from the ASF ``axis`` line (degrees),
  the identity for BVH joints.
- The local translation is ``offset`` with its position channels applied: ``translation="replace"``
  (BVH: a position channel *replaces* that component of the offset, as Blender's importer and bvhio
  read it) or ``translation="add"`` (ASF: ``offset + A_j t``). A ``length`` channel (ASF ``l``) moves the
  joint's children and end site along their rest offsets by that many units.
- World joint positions are ``p_j = p_parent + G_parent (local translation)``, ``G_j = G_parent R_j``
  (eq. 4.2, ``wP = prod T(theta_i) bP``) in the file frame, then mapped to the world of DESIGN.md
  section 3: metres, Z up, ``(x, y, z)_file -> scale * (x, -z, y)`` as Blender's BVH importer does by
  default (``axis_forward='-Z', axis_up='Y'``).
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pipeline.core.errors import InputError

log = logging.getLogger(__name__)

POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
LENGTH_CHANNEL = "length"
ALL_CHANNELS = POSITION_CHANNELS + ROTATION_CHANNELS + (LENGTH_CHANNEL,)
_CANONICAL = {c.lower(): c for c in ALL_CHANNELS}

#: metres per unit for the length-unit names accepted by ``--scale`` and the readers/writers.
# The largest magnitude a channel value may have (degrees, or length units): no joint turns through a
# million degrees and no performer moves a million units (10 km in cm) from the origin. Larger values
# (1e308 and the like) are corrupt data; the readers refuse them naming the file, line and channel.
MAX_CHANNEL_VALUE = 1.0e6

LENGTH_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254, "inch": 0.0254}


def parse_length_unit(unit: str | float, name: str = "scale") -> float:
    """Metres per file unit from a unit name (``m``, ``cm``, ``mm``, ``in``) or a positive number.

    Raises
    ------
    InputError naming ``name`` when the unit is unknown or not a positive finite number.
    """
    if isinstance(unit, str):
        key = unit.strip().lower()
        if key in LENGTH_UNITS:
            return LENGTH_UNITS[key]
        try:
            value = float(key)
        except ValueError:
            raise InputError(
                f"unknown length unit {unit!r}; expected one of {', '.join(LENGTH_UNITS)} "
                "or a number of metres per unit",
                field=name,
            ) from None
    else:
        value = float(unit)
    if not (np.isfinite(value) and value > 0):
        raise InputError(f"metres per unit must be a positive number, got {unit!r}", field=name)
    return value


def canonical_channel(name: str) -> str | None:
    """The canonical spelling of a channel name (case-insensitive), or None if it is not one."""
    return _CANONICAL.get(name.lower())


def _vec3(value: Any, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise InputError(f"expected 3 finite numbers, got {value!r}", field=name)
    arr = arr.copy()
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Joint:
    """One joint of a file skeleton (module docstring for the conventions).

    Attributes
    ----------
    name : joint name as in the file.
    parent : index of the parent joint, -1 for the root.
    offset : (3,) float64, rest position relative to the parent joint, file length units.
    channels : channel names (BVH spelling, module docstring), in the order of the motion columns.
    end_site : (3,) float64 or None, the bone's end relative to this joint (BVH End Site; for ASF bones
        ``direction * length``), file length units.
    extrinsic : rotation channels compose about static axes (ASF) instead of rotating axes (BVH).
    axis : (3,) float64, ASF local-axis angles in degrees (zeros for BVH).
    axis_order : order of ``axis`` (static axes), e.g. ``"XYZ"``.
    axis_mode : ``"frame"`` (``A E A^T``, ASF bones) or ``"offset"`` (``A E``, ASF root orientation).
    translation : ``"replace"`` (BVH) or ``"add"`` (ASF) use of position channels.
    limits : per-channel ``(low, high)`` (degrees or file units) from an ASF, or empty.
    """

    name: str
    parent: int
    offset: np.ndarray
    channels: tuple[str, ...] = ()
    end_site: np.ndarray | None = None
    extrinsic: bool = False
    axis: np.ndarray = field(default_factory=lambda: np.zeros(3))
    axis_order: str = "XYZ"
    axis_mode: str = "frame"
    translation: str = "replace"
    limits: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name or any(c.isspace() for c in self.name):
            raise InputError(f"joint name must be a non-empty word, got {self.name!r}", field="name")
        object.__setattr__(self, "offset", _vec3(self.offset, f"{self.name}.offset"))
        if self.end_site is not None:
            object.__setattr__(self, "end_site", _vec3(self.end_site, f"{self.name}.end_site"))
        object.__setattr__(self, "axis", _vec3(self.axis, f"{self.name}.axis"))
        chans = []
        for c in self.channels:
            canon = canonical_channel(c)
            if canon is None:
                raise InputError(
                    f"unknown channel {c!r}; expected one of {', '.join(ALL_CHANNELS)}",
                    field=f"{self.name}.channels",
                )
            chans.append(canon)
        if len(set(chans)) != len(chans):
            raise InputError(f"repeated channel in {chans}", field=f"{self.name}.channels")
        object.__setattr__(self, "channels", tuple(chans))
        order = self.axis_order.upper()
        if len(order) != 3 or set(order) - set("XYZ"):
            raise InputError(
                f"axis order must be 3 letters of XYZ, got {self.axis_order!r}",
                field=f"{self.name}.axis_order",
            )
        object.__setattr__(self, "axis_order", order)
        if self.axis_mode not in ("frame", "offset"):
            raise InputError(
                f"must be 'frame' or 'offset', got {self.axis_mode!r}", field=f"{self.name}.axis_mode"
            )
        if self.translation not in ("replace", "add"):
            raise InputError(
                f"must be 'replace' or 'add', got {self.translation!r}", field=f"{self.name}.translation"
            )
        object.__setattr__(self, "_has_axis", bool(np.any(self.axis != 0.0)))
        if self.limits and len(self.limits) != len(self.channels):
            raise InputError(
                f"{len(self.limits)} limits for {len(self.channels)} channels", field=f"{self.name}.limits"
            )

    @property
    def rotation_channels(self) -> tuple[str, ...]:
        """The rotation channels in declared order."""
        return tuple(c for c in self.channels if c in ROTATION_CHANNELS)

    @property
    def rotation_order(self) -> str:
        """Axis letters of the rotation channels in declared order, e.g. ``"ZXY"`` (may be shorter than 3)."""
        return "".join(c[0] for c in self.rotation_channels)

    @property
    def has_axis(self) -> bool:
        """True when the joint has a non-zero ASF local axis."""
        return self._has_axis  # type: ignore[attr-defined]

    def replace(self, **changes: Any) -> Joint:
        """A copy with some fields changed (validated again, like a new joint)."""
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A file skeleton: joints in topological order, the length unit, and format details.

    Attributes
    ----------
    joints : the joints, root first, parents before children.
    scale : metres per file length unit (0.01 for a centimetre BVH).
    name : skeleton name (ASF ``:name``), may be empty.
    meta : format details kept for faithful rewriting (e.g. ASF version, units, bone ids, documentation).
    """

    joints: tuple[Joint, ...]
    scale: float = 0.01
    name: str = ""
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        joints = tuple(self.joints)
        if not joints:
            raise InputError("a skeleton needs at least one joint", field="joints")
        object.__setattr__(self, "joints", joints)
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise InputError(
                f"must be a positive number of metres per unit, got {self.scale!r}", field="scale"
            )
        seen: dict[str, int] = {}
        for i, j in enumerate(joints):
            if not isinstance(j, Joint):
                raise InputError(f"joints[{i}] is not a Joint", field="joints")
            if (i == 0) != (j.parent == -1) or j.parent >= i:
                raise InputError(
                    f"joint {j.name!r} (index {i}) has parent {j.parent}: the root must be first and "
                    "every parent must come before its children",
                    field="joints",
                )
            if j.name in seen:
                raise InputError(f"duplicate joint name {j.name!r}", field="joints")
            seen[j.name] = i
        object.__setattr__(self, "_index", seen)
        starts = np.cumsum([0] + [len(j.channels) for j in joints])
        object.__setattr__(self, "_starts", tuple(int(s) for s in starts))

    @property
    def names(self) -> list[str]:
        """Joint names in skeleton order."""
        return [j.name for j in self.joints]

    @property
    def parents(self) -> np.ndarray:
        """(J,) int parent indices, -1 for the root."""
        return np.array([j.parent for j in self.joints], dtype=np.int64)

    @property
    def num_channels(self) -> int:
        """Total number of motion columns."""
        return self._starts[-1]  # type: ignore[attr-defined]

    def index(self, name: str) -> int:
        """Index of the joint called ``name``; raises KeyError if absent."""
        return self._index[name]  # type: ignore[attr-defined]

    def channel_slice(self, joint: int) -> slice:
        """The motion columns of joint index ``joint``."""
        s = self._starts  # type: ignore[attr-defined]
        return slice(s[joint], s[joint + 1])

    def children(self, joint: int) -> list[int]:
        """Indices of the direct children of joint ``joint``."""
        return [i for i, j in enumerate(self.joints) if j.parent == joint]

    def column_names(self) -> list[str]:
        """``joint.channel`` for every motion column."""
        return [f"{j.name}.{c}" for j in self.joints for c in j.channels]

    def replace(self, **changes: Any) -> Skeleton:
        """A copy with some fields changed."""
        kw = {"joints": self.joints, "scale": self.scale, "name": self.name, "meta": self.meta}
        kw.update(changes)
        return Skeleton(**kw)


@dataclass(frozen=True, eq=False)
class Motion:
    """Per-frame channel values of a skeleton.

    Attributes
    ----------
    skeleton : the skeleton the columns belong to.
    values : (F, C) float64, one row per frame, one column per channel (``Skeleton.column_names``);
        degrees and file length units.
    frame_time : seconds per frame (> 0).
    """

    skeleton: Skeleton
    values: np.ndarray
    frame_time: float

    def __post_init__(self) -> None:
        values = np.asarray(self.values, dtype=np.float64)
        if values.ndim != 2 or values.shape[1] != self.skeleton.num_channels:
            raise InputError(
                f"expected shape (F, {self.skeleton.num_channels}) for the skeleton's channels, "
                f"got {values.shape}",
                field="values",
            )
        if not np.all(np.isfinite(values)):
            f, c = (int(i) for i in np.argwhere(~np.isfinite(values))[0])
            raise InputError(
                f"non-finite value at frame {f}, channel {self.skeleton.column_names()[c]}", field="values"
            )
        object.__setattr__(self, "values", values)
        if not (np.isfinite(self.frame_time) and self.frame_time > 0):
            raise InputError(
                f"must be a positive number of seconds, got {self.frame_time!r}", field="frame_time"
            )

    @property
    def num_frames(self) -> int:
        """Number of frames F."""
        return int(self.values.shape[0])

    @property
    def fps(self) -> float:
        """Frames per second."""
        return 1.0 / self.frame_time

    def joint_values(self, name: str) -> np.ndarray:
        """(F, k) values of the channels of joint ``name``."""
        return self.values[:, self.skeleton.channel_slice(self.skeleton.index(name))]

    def frames(self, start: int | None = None, stop: int | None = None) -> Motion:
        """The frames ``start:stop`` (Python slice semantics) as a new Motion."""
        return Motion(self.skeleton, self.values[start:stop].copy(), self.frame_time)


def parse_frame_range(text: str, num_frames: int, name: str = "frames") -> tuple[int, int]:
    """``"A:B"`` (either side optional, Python slice semantics, 0-based) to ``(start, stop)``."""
    try:
        a, b = text.split(":")
        sl = slice(int(a) if a.strip() else None, int(b) if b.strip() else None)
    except ValueError:
        raise InputError(
            f"expected A:B with integers (0-based, B exclusive), got {text!r}", field=name
        ) from None
    start, stop, _ = sl.indices(num_frames)
    if stop <= start:
        raise InputError(f"{text!r} selects no frame of {num_frames}", field=name)
    return start, stop


def make_euler_continuous(angles: np.ndarray, order: str) -> np.ndarray:
    """Make Euler angles continuous frame to frame without changing the rotations they describe.

    For each frame after the first, chooses among the equivalent angle triples (each angle plus a
    multiple of 360 degrees, and the second branch: Tait-Bryan ``(a+180, 180-b, c+180)``, proper Euler
    ``(a+180, -b, c+180)``) the one closest to the previous frame's result, as Blender's exporter does
    with ``to_euler(order, previous)``.

    Parameters
    ----------
    angles : (F, ..., 3) float64, degrees, in the axis order of ``order``; frames first, any number of
        independent series (e.g. joints) after.
    order : the 3-letter order (only whether it is Tait-Bryan or proper Euler matters).

    Returns
    -------
    (F, ..., 3) float64 degrees.
    """
    ang = np.array(angles, dtype=np.float64, copy=True)
    if ang.ndim < 2 or ang.shape[-1] != 3:
        raise InputError(f"expected shape (F, ..., 3), got {ang.shape}", field="angles")
    proper = order[0] == order[2]
    alt = ang + 180.0
    alt[..., 1] = -ang[..., 1] if proper else 180.0 - ang[..., 1]
    for f in range(1, ang.shape[0]):
        prev = ang[f - 1]
        a = ang[f] + 360.0 * np.round((prev - ang[f]) / 360.0)
        b = alt[f] + 360.0 * np.round((prev - alt[f]) / 360.0)
        use_b = np.sum((b - prev) ** 2, axis=-1) < np.sum((a - prev) ** 2, axis=-1)
        ang[f] = np.where(use_b[..., None], b, a)
    return ang
