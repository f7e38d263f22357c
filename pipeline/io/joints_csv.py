"""``joints.csv``: per-frame world joint positions (DESIGN.md sections 6 and 7).

Format: a header ``frame,joint,x,y,z`` then one row per frame and joint, frames 0-based and ascending,
joints in the same order in every frame, positions in metres in the world frame (Z up), ``%.6f``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.core.atomic import atomic_write
from pipeline.core.errors import InputError, MissingInputError
from pipeline.core.validate import as_array
from pipeline.io.motion import Motion
from pipeline.io.motion_fk import motion_positions

HEADER = "frame,joint,x,y,z"


@dataclass(frozen=True, eq=False)
class JointPositions:
    """World joint positions of a clip.

    Attributes
    ----------
    names : the J joint names.
    positions : (F, J, 3) float64, metres, world frame (Z up).
    frames : (F,) int64 frame numbers (0-based).
    """

    names: tuple[str, ...]
    positions: np.ndarray
    frames: np.ndarray

    def __post_init__(self) -> None:
        names = tuple(self.names)
        if len(set(names)) != len(names):
            raise InputError("joint names must be unique", field="names")
        for n in names:
            if not n or "," in n or any(c.isspace() for c in n):
                raise InputError(f"joint name {n!r} cannot be written in a CSV cell", field="names")
        pos = as_array(self.positions, "positions", shape=(None, len(names), 3))
        frames = np.asarray(self.frames, dtype=np.int64)
        if frames.shape != (pos.shape[0],):
            raise InputError(
                f"expected {pos.shape[0]} frame numbers, got shape {frames.shape}", field="frames"
            )
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "frames", frames)


def from_motion(motion: Motion) -> JointPositions:
    """FK of a motion: every joint of its skeleton, world metres."""
    return JointPositions(
        tuple(motion.skeleton.names), motion_positions(motion), np.arange(motion.num_frames)
    )


def format_joints_csv(joints: JointPositions) -> str:
    """CSV text (module docstring)."""
    f, j = joints.positions.shape[:2]
    frames = np.repeat(joints.frames, j).tolist()
    names = list(joints.names) * f
    xyz = (joints.positions.reshape(-1, 3) + 0.0).tolist()
    rows = [f"{fr},{n},{x:.6f},{y:.6f},{z:.6f}" for fr, n, (x, y, z) in zip(frames, names, xyz, strict=True)]
    return HEADER + "\n" + "".join(r + "\n" for r in rows)


def write_joints_csv(path: str | os.PathLike, joints: JointPositions | Motion) -> None:
    """Write ``joints.csv`` atomically (a Motion is put through FK first)."""
    if isinstance(joints, Motion):
        joints = from_motion(joints)
    text = format_joints_csv(joints)
    with atomic_write(path, "w") as fh:
        fh.write(text)


def parse_joints_csv(text: str, *, path: str | os.PathLike | None = None) -> JointPositions:
    """Parse ``joints.csv`` text; errors name the file, line and what was expected."""
    lines = text.replace("\r\n", "\n").split("\n")
    if not lines or lines[0].strip().replace(" ", "").lower() != HEADER:
        raise InputError(f"expected the header {HEADER!r}", path=path, line=1)
    frames: list[int] = []
    names: list[str] = []
    by_frame: list[list[tuple[float, float, float]]] = []
    name_index: dict[str, int] = {}
    current = None
    k = 0
    for ln, raw in enumerate(lines[1:], start=2):
        s = raw.strip()
        if not s:
            continue
        cells = [c.strip() for c in s.split(",")]
        if len(cells) != 5:
            raise InputError(
                f"expected 5 comma-separated values (frame,joint,x,y,z), found {len(cells)}",
                path=path,
                line=ln,
            )
        try:
            fr = int(cells[0])
        except ValueError:
            raise InputError(
                f"expected a whole frame number, found {cells[0]!r}", path=path, line=ln
            ) from None
        try:
            xyz = tuple(float(c) for c in cells[2:])
        except ValueError:
            raise InputError(
                f"expected numbers for x, y, z, found {','.join(cells[2:])!r}", path=path, line=ln
            ) from None
        if not all(np.isfinite(xyz)):
            raise InputError(f"expected finite x, y, z, found {','.join(cells[2:])!r}", path=path, line=ln)
        name = cells[1]
        if fr != current:
            if current is not None and fr <= current:
                raise InputError(
                    f"frame {fr} after frame {current}: expected ascending frames", path=path, line=ln
                )
            if by_frame and len(by_frame[-1]) != len(names):
                raise InputError(
                    f"frame {current} has {len(by_frame[-1])} joints, expected {len(names)}",
                    path=path,
                    line=ln - 1,
                )
            current = fr
            frames.append(fr)
            by_frame.append([])
            k = 0
        if len(frames) == 1:
            if name in name_index:
                raise InputError(f"joint {name!r} twice in frame {fr}", path=path, line=ln)
            name_index[name] = len(names)
            names.append(name)
        elif k >= len(names) or names[k] != name:
            want = names[k] if k < len(names) else "a new frame"
            raise InputError(
                f"expected joint {want!r} (same order in every frame), found {name!r}", path=path, line=ln
            )
        by_frame[-1].append(xyz)  # type: ignore[arg-type]
        k += 1
    if by_frame and len(by_frame[-1]) != len(names):
        raise InputError(
            f"frame {current} has {len(by_frame[-1])} joints, expected {len(names)} (truncated?)",
            path=path,
            line=len(lines),
        )
    pos = np.array(by_frame, dtype=np.float64).reshape(len(frames), len(names), 3)
    return JointPositions(tuple(names), pos, np.array(frames, dtype=np.int64))


def read_joints_csv(path: str | os.PathLike) -> JointPositions:
    """Read ``joints.csv`` (see :func:`parse_joints_csv`)."""
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except FileNotFoundError:
        raise MissingInputError("no such file", path=path) from None
    return parse_joints_csv(text, path=path)


def select(joints: JointPositions, names: Sequence[str]) -> JointPositions:
    """The named joints only, in the given order."""
    missing = [n for n in names if n not in joints.names]
    if missing:
        raise InputError(f"no joint {missing[0]!r}; have {', '.join(joints.names)}", field="names")
    idx = [joints.names.index(n) for n in names]
    return JointPositions(tuple(names), joints.positions[:, idx], joints.frames)
