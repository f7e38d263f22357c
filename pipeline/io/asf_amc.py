"""Acclaim ASF (skeleton) and AMC (motion) files: readers and writers.

Conventions (Acclaim ASF v1.10, as written by Vicon BodyBuilder and the CMU database)
-------------------------------------------------------------------------------------
- ``:units``: ``mass`` (kept), ``length`` (a multiplier: file lengths are inches times ``length``, so
  metres per file unit are ``0.0254 / length``; the spec's example ``2.54`` means centimetres, CMU's
  ``0.45`` means 1/0.45 inch), ``angle deg|rad``. AMC files may say ``:DEGREES`` / ``:RADIANS``.
- ``:root``: ``order`` lists the root's AMC values and the order of its rotations about fixed axes;
  ``axis`` is the order of the pre-set ``orientation``; ``position`` is the pre-set position.
- A bone has a ``direction`` (unit vector in the global rest frame), a ``length``, an ``axis`` (its
  local frame, Euler angles about fixed axes in the given order), ``dof`` (subset of ``rx ry rz tx ty tz
  l`` in AMC order) and ``limits`` per dof. Its AMC rotation ``M`` (fixed axes, dof order, so
  ``rx ry rz`` is ``Rz Ry Rx``) acts in its local frame: ``L = C M C^-1``; the bone's segment
  ``direction * length`` is rotated by its own ``L`` and all its ancestors'.
- Comments (``#`` to end of line), commas and parentheses count as whitespace; CRLF is accepted.

The :class:`~pipeline.io.motion.Skeleton` of an ASF has one joint per bone at the bone's head (the
parent's end; the root's children start at the root) with ``end_site = direction * length``, plus the
root joint named ``root``; this is the same layout as the CMU BVH conversions (``LeftUpLeg`` at the head
of ``lfemur``). Joints are marked ``extrinsic=True, translation="add"`` and carry their ``axis``.

Writing any other motion (e.g. from a BVH) as ASF/AMC converts it: each BVH joint becomes a bone with
the joint's rotation (intrinsic ``Z X Y`` channels become ``dof ry rx rz``, exactly), a bone whose
children start at different places gets zero length and a dof-less connector bone per child (named
``parent-child``), as CMU's ``lhipjoint``. Only the length multiplier of the ASF is chosen by the
writer (``2.54``, centimetres, unless the skeleton came from an ASF).

:func:`parse_amc` is fast when every frame lists the same bones in the same order (the usual case):
numpy converts each bone's column block in one call; otherwise, and to report errors with file and
line, it runs the line-by-line :func:`parse_amc_reference`, which is also the reference it is tested
against.
"""

from __future__ import annotations

import logging
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.core.atomic import atomic_write
from pipeline.core.errors import InputError, MissingInputError
from pipeline.core.text import read_text
from pipeline.io.bvh import dfs_sorted, to_bvh_motion
from pipeline.io.motion import (
    MAX_CHANNEL_VALUE,
    POSITION_CHANNELS,
    ROTATION_CHANNELS,
    Joint,
    Motion,
    Skeleton,
    parse_length_unit,
)

log = logging.getLogger(__name__)

INCH = 0.0254
DEFAULT_FRAME_TIME = 1.0 / 120.0  # CMU AMC files are 120 fps; AMC has no field for the rate
# The rate where our writer puts it and the reader looks: a header comment ending 'fps N' (every AMC
# reader skips comments, so no other tool breaks on it), or a ':SAMPLES-PER-SECOND N' / ':FRAME-RATE N'
# header keyword.
_RATE = re.compile(
    r"^(?:#.*\bfps\s*[:=]?|:SAMPLES-PER-SECOND|:FRAME-RATE)\s*([0-9]*\.?[0-9]+(?:[eE][-+]?\d+)?)\s*$",
    re.IGNORECASE,
)

_DOF_TO_CHANNEL = {
    "rx": "Xrotation",
    "ry": "Yrotation",
    "rz": "Zrotation",
    "tx": "Xposition",
    "ty": "Yposition",
    "tz": "Zposition",
    "l": "length",
}
_CHANNEL_TO_DOF = {v: k for k, v in _DOF_TO_CHANNEL.items()}


# ------------------------------------------------------------------------------------------------ ASF


_WS = re.compile(r"[,()]")


def _asf_lines(text: str) -> list[tuple[int, list[str], str]]:
    """(line number, tokens, raw line) of every non-empty line, comments removed."""
    out = []
    for n, raw in enumerate(text.split("\n"), start=1):
        line = raw.split("#", 1)[0]
        tok = _WS.sub(" ", line).split()
        if tok:
            out.append((n, tok, raw.rstrip("\r")))
    return out


@dataclass
class _Bone:
    name: str
    line: int
    id: str = ""
    direction: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    length: float = 0.0
    axis: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    axis_order: str = "XYZ"
    dofs: list[str] = field(default_factory=list)
    limits: list[tuple[float, float]] = field(default_factory=list)
    extra: list[str] = field(default_factory=list)


def _num(tok: str, what: str, path: str | None, line: int) -> float:
    try:
        v = float(tok)
    except ValueError:
        raise InputError(f"expected a number for {what}, found {tok!r}", path=path, line=line) from None
    if np.isnan(v):
        raise InputError(f"expected a number for {what}, found {tok!r}", path=path, line=line)
    return v


def _nums(
    tok: list[str], count: int, what: str, path: str | None, line: int, finite: bool = True
) -> list[float]:
    if len(tok) < count:
        raise InputError(f"expected {count} numbers for {what}, found {len(tok)}", path=path, line=line)
    vals = [_num(t, what, path, line) for t in tok[:count]]
    if finite and not all(np.isfinite(vals)):
        raise InputError(f"expected finite numbers for {what}", path=path, line=line)
    return vals


def _add_limits(bone: _Bone, tok: list[str], path: str | None, line: int) -> None:
    if not tok or len(tok) % 2:
        raise InputError(
            f"bone {bone.name!r}: expected limits as pairs (low high), found {' '.join(tok)!r}",
            path=path,
            line=line,
        )
    vals = [_num(t, "limits", path, line) for t in tok]
    bone.limits.extend((vals[a], vals[a + 1]) for a in range(0, len(vals), 2))
    if len(bone.limits) > len(bone.dofs):
        raise InputError(
            f"bone {bone.name!r}: more limits than dofs ({len(bone.dofs)})", path=path, line=line
        )


def _order(tok: str, path: str | None, line: int) -> str:
    o = tok.upper()
    if len(o) != 3 or set(o) != set("XYZ"):
        raise InputError(f"expected an axis order such as XYZ, found {tok!r}", path=path, line=line)
    return o


class _AsfReader:
    """The state of one ASF parse: one method per section reads that section's lines."""

    def __init__(self, path: str | None) -> None:
        self.path = path
        self.meta: dict[str, Any] = {
            "format": "asf",
            "version": "1.10",
            "name": "",
            "mass": 1.0,
            "length": 1.0,
            "angle": "deg",
            "documentation": [],
            "ids": {},
            "directions": {},
            "extra": {},
        }
        self.root: dict[str, Any] = {
            "order": ["TX", "TY", "TZ", "RX", "RY", "RZ"],
            "axis": "XYZ",
            "position": [0.0, 0.0, 0.0],
            "orientation": [0.0, 0.0, 0.0],
        }
        self.bones: dict[str, _Bone] = {}
        self.bone_list: list[_Bone] = []
        self.hierarchy: list[tuple[int, str, list[str]]] = []
        self.section: str | None = None
        self.current: _Bone | None = None  # the bone between 'begin' and 'end'
        self.pending_limits = 0  # limit pairs still expected on the following lines
        self.seen: set[str] = set()

    def read(self, lines: list[tuple[int, list[str], str]]) -> None:
        """Dispatch every line to the reader of its section."""
        readers = {
            ":units": self.units,
            ":documentation": self.documentation,
            ":root": self.root_line,
            ":bonedata": self.bonedata,
            ":hierarchy": self.hierarchy_line,
        }
        for ln, tok, raw in lines:
            if tok[0].startswith(":"):
                self.start_section(ln, tok)
                if not (tok[0].lower() == ":units" and len(tok) > 1):
                    continue
                tok = tok[1:]  # a unit on the same line as :units
            reader = readers.get(self.section) if self.section is not None else None
            if reader is not None:
                reader(ln, tok, raw)
            elif self.section is None:
                raise InputError(
                    f"expected an ASF keyword such as :version, found {tok[0]!r}", path=self.path, line=ln
                )
        self.check_complete(lines[-1][0] if lines else 1)

    def start_section(self, ln: int, tok: list[str]) -> None:
        """A ``:keyword`` line: ``:version``, ``:name``, ``:units``, ``:documentation``, ``:root``,
        ``:bonedata``, ``:hierarchy`` (others are ignored)."""
        key = tok[0].lower()
        if self.current is not None:
            raise InputError(
                f"bone {self.current.name!r} has no 'end'", path=self.path, line=self.current.line
            )
        self.section = key
        if key == ":version" and len(tok) > 1:
            self.meta["version"] = tok[1]
        elif key == ":name":
            self.meta["name"] = " ".join(tok[1:])
        elif key in (":root", ":bonedata", ":hierarchy"):
            self.seen.add(key)
        elif key not in (":units", ":documentation"):
            log.debug("%s:%d: ignoring section %s", self.path, ln, key)

    def units(self, ln: int, tok: list[str], raw: str) -> None:
        """``:units``: ``mass``, ``length`` (positive numbers), ``angle deg|rad``."""
        key = tok[0].lower()
        if key in ("mass", "length"):
            self.meta[key] = _num(tok[1] if len(tok) > 1 else "", f"units {key}", self.path, ln)
            if self.meta[key] <= 0:
                raise InputError(f"units {key} must be positive", path=self.path, line=ln)
        elif key == "angle":
            unit = tok[1].lower() if len(tok) > 1 else ""
            if unit not in ("deg", "rad"):
                raise InputError(
                    f"expected 'angle deg' or 'angle rad', found {raw.strip()!r}", path=self.path, line=ln
                )
            self.meta["angle"] = unit
        else:
            log.debug("%s:%d: ignoring unit %s", self.path, ln, key)

    def documentation(self, ln: int, tok: list[str], raw: str) -> None:
        """``:documentation``: kept verbatim."""
        self.meta["documentation"].append(raw.strip())

    def root_line(self, ln: int, tok: list[str], raw: str) -> None:
        """``:root``: ``order``, ``axis``, ``position``, ``orientation``."""
        key = tok[0].lower()
        if key == "order":
            order = [t.upper() for t in tok[1:]]
            bad = [t for t in order if t.lower() not in _DOF_TO_CHANNEL or t.lower() == "l"]
            if bad or len(set(order)) != len(order):
                raise InputError(
                    f"expected root order tokens from TX TY TZ RX RY RZ, found {' '.join(tok[1:])!r}",
                    path=self.path,
                    line=ln,
                )
            self.root["order"] = order
        elif key == "axis":
            self.root["axis"] = _order(tok[1] if len(tok) > 1 else "", self.path, ln)
        elif key in ("position", "orientation"):
            self.root[key] = _nums(tok[1:], 3, f"root {key}", self.path, ln)
        else:
            raise InputError(
                f"expected order, axis, position or orientation in :root, found {tok[0]!r}",
                path=self.path,
                line=ln,
            )

    def bonedata(self, ln: int, tok: list[str], raw: str) -> None:
        """``:bonedata``: ``begin``, the bone's fields (limits may continue on the next lines), ``end``."""
        key = tok[0].lower()
        if key == "begin":
            if self.current is not None:
                raise InputError(
                    f"'begin' inside bone {self.current.name!r}: expected 'end'", path=self.path, line=ln
                )
            self.current = _Bone(name="", line=ln)
            self.pending_limits = 0
            return
        bone = self.current
        if bone is None:
            raise InputError(f"expected 'begin' in :bonedata, found {tok[0]!r}", path=self.path, line=ln)
        if self.pending_limits:
            _add_limits(bone, tok, self.path, ln)
            self.pending_limits = len(bone.dofs) - len(bone.limits)
        elif key == "end":
            self.end_bone(bone, ln)
        else:
            self.bone_field(bone, ln, tok, raw)

    def end_bone(self, bone: _Bone, ln: int) -> None:
        """``end``: the bone is complete; check its name and limits and keep it."""
        if not bone.name:
            raise InputError("bone without a name", path=self.path, line=bone.line)
        if bone.name in self.bones or bone.name == "root":
            raise InputError(f"duplicate bone name {bone.name!r}", path=self.path, line=bone.line)
        if len(bone.limits) not in (0, len(bone.dofs)):
            raise InputError(
                f"bone {bone.name!r}: {len(bone.limits)} limits for {len(bone.dofs)} dofs",
                path=self.path,
                line=ln,
            )
        self.bones[bone.name] = bone
        self.bone_list.append(bone)
        self.current = None

    def bone_field(self, bone: _Bone, ln: int, tok: list[str], raw: str) -> None:
        """One field of a bone: ``id``, ``name``, ``direction``, ``length``, ``axis``, ``dof``, ``limits``."""
        key, path = tok[0].lower(), self.path
        if key == "id":
            bone.id = tok[1] if len(tok) > 1 else ""
        elif key == "name":
            if len(tok) < 2:
                raise InputError("expected a bone name after 'name'", path=path, line=ln)
            bone.name = tok[1]
        elif key == "direction":
            bone.direction = _nums(tok[1:], 3, "direction", path, ln)
        elif key == "length":
            bone.length = _nums(tok[1:], 1, "length", path, ln)[0]
            if bone.length < 0:
                raise InputError("bone length must not be negative", path=path, line=ln)
        elif key == "axis":
            bone.axis = _nums(tok[1:], 3, "axis", path, ln)
            bone.axis_order = _order(tok[4] if len(tok) > 4 else "", path, ln)
        elif key == "dof":
            dofs = [t.lower() for t in tok[1:]]
            bad = [t for t in dofs if t not in _DOF_TO_CHANNEL]
            if bad or len(set(dofs)) != len(dofs):
                raise InputError(
                    f"expected dofs from rx ry rz tx ty tz l, found {' '.join(tok[1:])!r}", path=path, line=ln
                )
            bone.dofs = dofs
        elif key == "limits":
            _add_limits(bone, tok[1:], path, ln)
            self.pending_limits = len(bone.dofs) - len(bone.limits)
        else:
            bone.extra.append(raw.strip())  # bodymass, cofmass, ...: kept verbatim

    def hierarchy_line(self, ln: int, tok: list[str], raw: str) -> None:
        """``:hierarchy``: ``parent child child ...`` lines between ``begin`` and ``end``."""
        if tok[0].lower() in ("begin", "end"):
            return
        self.hierarchy.append((ln, tok[0], tok[1:]))

    def check_complete(self, last_line: int) -> None:
        """No bone left open, and the three sections every ASF has were there."""
        if self.current is not None:
            raise InputError(
                f"file ends inside bone {self.current.name or '?'!r}: expected 'end' (truncated?)",
                path=self.path,
                line=last_line,
            )
        for what in (":root", ":bonedata", ":hierarchy"):
            if what not in self.seen:
                raise InputError(
                    f"no {what} section: not an ASF file, or truncated", path=self.path, line=last_line
                )

    def tree(self) -> tuple[dict[str, str], dict[str, list[str]]]:
        """``parent_of`` and ``children`` from ``:hierarchy``, every name checked against ``:bonedata``."""
        children: dict[str, list[str]] = {}
        parent_of: dict[str, str] = {}
        for ln, par, kids in self.hierarchy:
            if par != "root" and par not in self.bones:
                raise InputError(
                    f"hierarchy names bone {par!r}, which :bonedata does not define", path=self.path, line=ln
                )
            for k in kids:
                if k not in self.bones:
                    raise InputError(
                        f"hierarchy names bone {k!r}, which :bonedata does not define",
                        path=self.path,
                        line=ln,
                    )
                if k in parent_of:
                    raise InputError(f"bone {k!r} has two parents", path=self.path, line=ln)
                parent_of[k] = par
                children.setdefault(par, []).append(k)
        return parent_of, children

    def joints(self) -> list[Joint]:
        """The root joint and one joint per bone, depth first from the root (module docstring)."""
        parent_of, children = self.tree()
        to_deg = 1.0 if self.meta["angle"] == "deg" else 180.0 / np.pi
        root = self.root
        joints = [
            Joint(
                "root",
                -1,
                np.array(root["position"]),
                tuple(_DOF_TO_CHANNEL[t.lower()] for t in root["order"]),
                extrinsic=True,
                axis=np.array(root["orientation"]) * to_deg,
                axis_order=root["axis"],
                axis_mode="offset",
                translation="add",
            )
        ]
        index = {"root": 0}
        segment = {"root": np.zeros(3)}
        stack = list(reversed(children.get("root", [])))
        while stack:
            name = stack.pop()
            b = self.bones[name]
            d = np.array(b.direction)
            norm = np.linalg.norm(d)
            seg = d / norm * b.length if norm > 0 else np.zeros(3)
            limits = tuple(
                (lo * to_deg, hi * to_deg) if x.startswith("r") else (lo, hi)
                for x, (lo, hi) in zip(b.dofs, b.limits, strict=False)
            )
            joints.append(
                Joint(
                    name,
                    index[parent_of[name]],
                    segment[parent_of[name]],
                    tuple(_DOF_TO_CHANNEL[x] for x in b.dofs),
                    seg,
                    extrinsic=True,
                    axis=np.array(b.axis) * to_deg,
                    axis_order=b.axis_order,
                    axis_mode="frame",
                    translation="add",
                    limits=limits,
                )
            )
            index[name] = len(joints) - 1
            segment[name] = seg
            self.meta["ids"][name] = b.id
            self.meta["directions"][name] = (list(b.direction), b.length)
            if b.extra:
                self.meta["extra"][name] = b.extra
            stack.extend(reversed(children.get(name, [])))
        missing = [b.name for b in self.bone_list if b.name not in index]
        if missing:
            raise InputError(
                f"bone {missing[0]!r} is not connected to the root in :hierarchy",
                path=self.path,
                line=self.bones[missing[0]].line,
            )
        return joints


def parse_asf(
    text: str, *, path: str | os.PathLike | None = None, scale: str | float | None = None
) -> Skeleton:
    """Parse ASF text into a :class:`Skeleton` (see the module docstring for the layout).

    Parameters
    ----------
    text : the whole ASF file.
    path : used in error messages.
    scale : override the metres per file unit (default: from ``:units length``).

    Raises
    ------
    InputError naming the file, line and what was expected.
    """
    reader = _AsfReader(None if path is None else os.fspath(path))
    reader.read(_asf_lines(text))
    joints = reader.joints()
    meta = reader.meta
    sc = parse_length_unit(scale, "scale") if scale is not None else INCH / meta["length"]
    return Skeleton(tuple(joints), scale=sc, name=meta["name"], meta=meta)


def read_asf(path: str | os.PathLike, *, scale: str | float | None = None) -> Skeleton:
    """Read an ASF file (see :func:`parse_asf`)."""
    return parse_asf(read_text(path), path=path, scale=scale)


# ------------------------------------------------------------------------------------------------ AMC


def _amc_layout(skeleton: Skeleton) -> dict[str, tuple[int, int]]:
    """Bone name -> (first column, number of values) for every joint with channels."""
    out = {}
    for j, joint in enumerate(skeleton.joints):
        sl = skeleton.channel_slice(j)
        if sl.stop > sl.start:
            out[joint.name] = (sl.start, sl.stop - sl.start)
    return out


def _amc_body(text: str, path: str | None) -> tuple[list[str], int, bool | None]:
    """Lines after the header, the line number of the first, and the angle unit the header states."""
    lines = text.split("\n")
    radians = None
    i = 0
    while i < len(lines):
        s = lines[i].strip()
        if not s or s.startswith("#"):
            i += 1
            continue
        if s.startswith(":"):
            k = s.upper()
            if k.startswith(":RADIANS"):
                radians = True
            elif k.startswith(":DEGREES"):
                radians = False
            i += 1
            continue
        break
    return lines[i:], i + 1, radians


def stated_frame_time(text: str) -> float | None:
    """Seconds per frame that an AMC's header states (``# fps 30``, ``:SAMPLES-PER-SECOND 30``), or None.

    Only the header (the lines before the first frame number) is read.
    """
    for raw in text.split("\n"):
        s = raw.strip()
        if s and not (s.startswith("#") or s.startswith(":")):
            break
        m = _RATE.match(s)
        if m and float(m.group(1)) > 0:
            return 1.0 / float(m.group(1))
    return None


def _angle_factor(skeleton: Skeleton, radians: bool | None) -> float:
    if radians is None:
        radians = skeleton.meta.get("angle", "deg") == "rad"
    return 180.0 / np.pi if radians else 1.0


def _rotation_columns(skeleton: Skeleton) -> np.ndarray:
    return np.array([c in ROTATION_CHANNELS for j in skeleton.joints for c in j.channels], dtype=bool)


def parse_amc_reference(
    text: str,
    skeleton: Skeleton,
    *,
    path: str | os.PathLike | None = None,
    asf_path: str | os.PathLike | None = None,
    frame_time: float | None = None,
) -> Motion:
    """Line-by-line AMC reader: accepts bones in any order per frame; names file and line on errors."""
    if frame_time is None:
        frame_time = stated_frame_time(text) or DEFAULT_FRAME_TIME
    spath = None if path is None else os.fspath(path)
    layout = _amc_layout(skeleton)
    lines, first, radians = _amc_body(text, spath)
    rows: list[np.ndarray] = []
    seen: set[str] = set()
    row: np.ndarray | None = None
    frame_line = first

    def finish() -> None:
        if row is None:
            return
        missing = [b for b in layout if b not in seen]
        if missing:
            raise InputError(
                f"frame {len(rows) + 1} (line {frame_line}) has no values for bone {missing[0]!r}; "
                "expected every bone with dofs in every frame (:FULLY-SPECIFIED)",
                path=spath,
                line=frame_line,
            )
        rows.append(row)

    for k, raw in enumerate(lines):
        tok = raw.split()
        ln = first + k
        if not tok or tok[0].startswith("#"):
            continue
        if len(tok) == 1 and tok[0].isdigit():
            finish()
            row = np.zeros(skeleton.num_channels)
            seen = set()
            frame_line = ln
            continue
        if row is None:
            raise InputError(f"expected a frame number, found {raw.strip()[:40]!r}", path=spath, line=ln)
        name = tok[0]
        if name not in layout:
            known = "the ASF" + (f" ({os.fspath(asf_path)})" if asf_path else "")
            what = "defines no dofs for" if name in skeleton.names else "has no bone"
            raise InputError(
                f"bone {name!r}: {known} {what} it; expected one of {', '.join(layout)}", path=spath, line=ln
            )
        if name in seen:
            raise InputError(f"bone {name!r} appears twice in one frame", path=spath, line=ln)
        start, count = layout[name]
        if len(tok) - 1 != count:
            raise InputError(
                f"bone {name!r}: expected {count} values (its dofs), found {len(tok) - 1}",
                path=spath,
                line=ln,
            )
        for c, t in enumerate(tok[1:]):
            try:
                v = float(t)
            except ValueError:
                raise InputError(
                    f"bone {name!r}: expected a number for value {c + 1}, found {t[:40]!r}",
                    path=spath,
                    line=ln,
                ) from None
            if not np.isfinite(v):
                raise InputError(
                    f"bone {name!r}: expected a finite number for value {c + 1}, found {t!r}",
                    path=spath,
                    line=ln,
                )
            if abs(v) > MAX_CHANNEL_VALUE:
                channel = skeleton.joints[skeleton.index(name)].channels[c]
                raise InputError(
                    f"bone {name!r}: value {c + 1} ({channel}) is {t[:40]}, beyond any motion "
                    f"(|value| <= {MAX_CHANNEL_VALUE:g})",
                    path=spath,
                    line=ln,
                )
            row[start + c] = v
        seen.add(name)
    finish()
    if not rows:
        raise InputError(
            "no frames: expected a frame number (1, 2, ...) followed by one line per bone",
            path=spath,
            line=first + len(lines) - 1,
        )
    values = np.array(rows).reshape(len(rows), skeleton.num_channels)
    f = _angle_factor(skeleton, radians)
    if f != 1.0:
        values[:, _rotation_columns(skeleton)] *= f
    return Motion(skeleton, values, frame_time)


def parse_amc(
    text: str,
    skeleton: Skeleton,
    *,
    path: str | os.PathLike | None = None,
    asf_path: str | os.PathLike | None = None,
    frame_time: float | None = None,
) -> Motion:
    """Parse AMC text against its ASF skeleton (fast path when every frame has the same layout).

    Parameters
    ----------
    text : the whole AMC file.
    skeleton : from :func:`read_asf` (or any skeleton whose joints with channels are the AMC's bones).
    path, asf_path : used in error messages.
    frame_time : seconds per frame; None: the rate the header states (:func:`stated_frame_time`), else
        1/120 s (CMU).

    Raises
    ------
    InputError naming the file, line and what was expected (e.g. a bone the ASF lacks).
    """
    if frame_time is None:
        frame_time = stated_frame_time(text) or DEFAULT_FRAME_TIME
    layout = _amc_layout(skeleton)
    lines, first, radians = _amc_body(text, None if path is None else os.fspath(path))
    motion = _parse_amc_fast(lines, skeleton, layout)
    if motion is None:
        return parse_amc_reference(text, skeleton, path=path, asf_path=asf_path, frame_time=frame_time)
    values = motion
    f = _angle_factor(skeleton, radians)
    if f != 1.0:
        values[:, _rotation_columns(skeleton)] *= f
    return Motion(skeleton, values, frame_time)


def _parse_amc_fast(
    lines: list[str], skeleton: Skeleton, layout: dict[str, tuple[int, int]]
) -> np.ndarray | None:
    while lines and not lines[-1].strip():
        lines = lines[:-1]
    if not lines:
        return None
    # block layout from the first frame
    if not lines[0].strip().isdigit():
        return None
    order = []
    for raw in lines[1:]:
        s = raw.strip()
        if not s or s.isdigit():
            break
        order.append(s.split(None, 1)[0])
    if sorted(order) != sorted(layout) or len(order) == 0:
        return None
    block = len(order) + 1
    if len(lines) % block:
        return None
    nframes = len(lines) // block
    try:
        numbers = np.array([int(s) for s in lines[0::block]])
    except ValueError:
        return None
    if not np.array_equal(numbers, numbers[0] + np.arange(nframes)):
        return None
    values = np.empty((nframes, skeleton.num_channels))
    for i, name in enumerate(order):
        prefix = name + " "
        slot = "\n".join(lines[i + 1 :: block])
        # every line of slot i must start with the bone's name: count them at C speed
        if not slot.startswith(prefix) or slot.count("\n" + prefix) != nframes - 1:
            return None
        numbers = slot[len(prefix) :].replace("\n" + prefix, "\n")
        start, count = layout[name]
        try:  # the C reader also checks that every line has the same number of values
            flat = np.loadtxt(numbers.split("\n"), dtype=np.float64, ndmin=2, comments=None)
        except ValueError:
            return None
        if flat.shape != (nframes, count) or not np.all(np.abs(flat) <= MAX_CHANNEL_VALUE):  # NaN too
            return None
        values[:, start : start + count] = flat
    return values


def read_amc(
    path: str | os.PathLike,
    asf: str | os.PathLike | Skeleton | None = None,
    *,
    frame_time: float | None = None,
    scale: str | float | None = None,
) -> Motion:
    """Read an AMC file with its ASF.

    Parameters
    ----------
    path : the AMC file.
    asf : the ASF file or an already read skeleton; default the single ``.asf`` beside the AMC.
    frame_time : seconds per frame (default: the rate the file states, else 1/120 s, CMU).
    scale : override the ASF's metres per unit.
    """
    asf_path = None
    if isinstance(asf, Skeleton):
        skeleton = asf
    else:
        asf_path = Path(asf) if asf is not None else find_asf(path)
        skeleton = read_asf(asf_path, scale=scale)
    return parse_amc(read_text(path), skeleton, path=path, asf_path=asf_path, frame_time=frame_time)


def find_asf(amc_path: str | os.PathLike) -> Path:
    """The ASF for an AMC: same stem, else the single ``.asf`` in its folder (DESIGN.md section 3)."""
    amc = Path(amc_path)
    same = amc.with_suffix(".asf")
    if same.is_file():
        return same
    found = sorted(p for p in amc.parent.glob("*") if p.suffix.lower() == ".asf")
    if len(found) == 1:
        return found[0]
    if not found:
        raise MissingInputError("no .asf beside this AMC; pass the skeleton with --asf PATH", path=amc)
    raise InputError(
        f"{len(found)} .asf files beside this AMC ({', '.join(p.name for p in found)}); "
        "choose one with --asf PATH",
        path=amc,
    )


# ---------------------------------------------------------------------------------------------- writing


def _is_asf_native(skeleton: Skeleton) -> bool:
    j0 = skeleton.joints[0]
    if j0.name != "root" or not j0.extrinsic or j0.translation != "add" or j0.axis_mode != "offset":
        return False
    if "length" in j0.channels:
        return False
    for j in skeleton.joints[1:]:
        if not (j.extrinsic and j.translation == "add" and j.axis_mode == "frame" and j.end_site is not None):
            return False
        parent = skeleton.joints[j.parent]
        expect = np.zeros(3) if j.parent == 0 else parent.end_site
        if expect is None or not np.allclose(j.offset, expect, rtol=0, atol=1e-9):
            return False
    return True


def to_asf_motion(motion: Motion) -> Motion:
    """Re-express any motion with ASF/AMC semantics (module docstring); ASF motions pass unchanged."""
    if _is_asf_native(motion.skeleton):
        return motion
    bvh = to_bvh_motion(dfs_sorted(motion), order=None, units=motion.skeleton.scale)
    skel = bvh.skeleton
    n = bvh.num_frames
    joints: list[Joint] = []
    columns: list[np.ndarray] = []
    names = {"root"}
    new_index: dict[int, int] = {}
    attach: dict[int, int] = {}  # old joint -> new joint index its children hang from (segment end)
    seg_of: dict[int, np.ndarray] = {}

    def unique(name: str) -> str:
        base, k = name, 1
        while name in names:
            name = f"{base}.{k}"
            k += 1
        names.add(name)
        return name

    def rot_dofs(joint: Joint, cols: np.ndarray) -> tuple[list[str], list[np.ndarray]]:
        chans, vals = [], []
        for k in reversed(range(len(joint.channels))):  # intrinsic ABC == extrinsic CBA
            c = joint.channels[k]
            if c in ROTATION_CHANNELS:
                chans.append(c)
                vals.append(cols[:, k])
        return chans, vals

    for j, joint in enumerate(skel.joints):
        cols = bvh.values[:, skel.channel_slice(j)]
        kids = skel.children(j)
        kid_offsets = [skel.joints[k].offset for k in kids]
        if not kids:
            seg = joint.end_site if joint.end_site is not None else np.zeros(3)
        elif all(np.allclose(o, kid_offsets[0], rtol=0, atol=1e-12) for o in kid_offsets):
            seg = kid_offsets[0].copy()
        else:
            seg = np.zeros(3)
        rc, rv = rot_dofs(joint, cols)
        if joint.parent < 0:
            pos = {c: cols[:, k] for k, c in enumerate(joint.channels) if c in POSITION_CHANNELS}
            tv = [pos.get(c, np.full(n, joint.offset[a])) for a, c in enumerate(POSITION_CHANNELS)]
            joints.append(
                Joint(
                    "root",
                    -1,
                    np.zeros(3),
                    tuple(POSITION_CHANNELS) + tuple(rc),
                    extrinsic=True,
                    axis_mode="offset",
                    translation="add",
                )
            )
            columns.extend(tv + rv)
            new_index[j] = 0
            seg = np.zeros(3)  # the root's children start at the root
        else:
            parent_new = attach[joint.parent]
            parent_seg = seg_of[joint.parent]
            if not np.allclose(joint.offset, parent_seg, rtol=0, atol=1e-12):
                # a connector bone from the parent's head (or end) to this joint, no dofs
                cname = unique(f"{skel.joints[joint.parent].name}-{joint.name}")
                joints.append(
                    Joint(
                        cname,
                        parent_new,
                        parent_seg,
                        (),
                        joint.offset - parent_seg,
                        extrinsic=True,
                        translation="add",
                    )
                )
                parent_new = len(joints) - 1
                parent_seg = joint.offset
            pc, pv = [], []
            pos = [
                (a, k)
                for k, c in enumerate(joint.channels)
                for a, pc_ in enumerate(POSITION_CHANNELS)
                if c == pc_
            ]
            if pos:  # BVH replaces the offset; ASF adds to it
                for a, k in pos:
                    pc.append(POSITION_CHANNELS[a])
                    pv.append(cols[:, k] - joint.offset[a])
            joints.append(
                Joint(
                    unique(joint.name),
                    parent_new,
                    parent_seg,
                    tuple(pc + rc),
                    seg,
                    extrinsic=True,
                    translation="add",
                )
            )
            columns.extend(pv + rv)
            new_index[j] = len(joints) - 1
        attach[j] = new_index[j]
        seg_of[j] = seg
    values = np.stack(columns, axis=1) if columns else np.zeros((n, 0))
    meta = {
        "format": "asf",
        "name": skel.name or "mocap",
        "length": INCH / skel.scale,
        "angle": "deg",
        "mass": 1.0,
    }
    return Motion(
        Skeleton(tuple(joints), scale=skel.scale, name=skel.name, meta=meta), values, motion.frame_time
    )


def _g(x: float) -> str:
    return f"{x + 0.0:.10g}"


def format_asf(skeleton: Skeleton, *, units: str | float | None = None) -> str:
    """ASF text of an ASF-native skeleton (use :func:`to_asf_motion` first for others).

    ``units`` chooses the length unit (metres per unit); default: the skeleton's own.
    """
    if not _is_asf_native(skeleton):
        raise InputError(
            "skeleton is not in ASF form; convert the motion with to_asf_motion first", field="skeleton"
        )
    meta = skeleton.meta
    scale = skeleton.scale if units is None else parse_length_unit(units, "units")
    factor = skeleton.scale / scale
    length_mult = INCH / scale
    rad = meta.get("angle", "deg") == "rad"
    ang = (lambda v: v * np.pi / 180.0) if rad else (lambda v: v)
    out = [
        "# ASF written by mocap-pipeline (pipeline.io.asf_amc)",
        f":version {meta.get('version', '1.10')}",
        f":name {skeleton.name or meta.get('name') or 'mocap'}",
        ":units",
        f"  mass {float(meta.get('mass', 1.0)):g}",
        f"  length {length_mult:.10g}",
        f"  angle {'rad' if rad else 'deg'}",
        ":documentation",
    ]
    doc = meta.get("documentation") or ["written by mocap-pipeline"]
    out += [f"  {d}" for d in doc]
    root = skeleton.joints[0]
    out += [
        ":root",
        "   order " + " ".join(_CHANNEL_TO_DOF[c].upper() for c in root.channels),
        f"   axis {root.axis_order}",
        "   position " + " ".join(_g(v * factor) for v in root.offset),
        "   orientation " + " ".join(_g(ang(v)) for v in root.axis),
        ":bonedata",
    ]
    ids = meta.get("ids", {})
    dirs = meta.get("directions", {})
    extra = meta.get("extra", {})
    for i, j in enumerate(skeleton.joints[1:], start=1):
        seg = j.end_site * factor  # type: ignore[operator]
        length = float(np.linalg.norm(seg))
        d0 = dirs.get(j.name)
        if d0 is not None and np.allclose(
            np.array(d0[0]) / max(np.linalg.norm(d0[0]), 1e-300) * d0[1] * factor, seg, rtol=0, atol=1e-9
        ):
            direction, length = np.array(d0[0]), d0[1] * factor
        else:
            direction = seg / length if length > 0 else np.array([0.0, 1.0, 0.0])
        out += [
            "  begin",
            f"     id {ids.get(j.name) or i}",
            f"     name {j.name}",
            "     direction " + " ".join(f"{v:.10g}" for v in direction),
            f"     length {length:.10g}",
            "     axis " + " ".join(_g(ang(v)) for v in j.axis) + f"  {j.axis_order}",
        ]
        if j.channels:
            out.append("    dof " + " ".join(_CHANNEL_TO_DOF[c] for c in j.channels))
            if j.limits:
                for k, (c, (lo, hi)) in enumerate(zip(j.channels, j.limits, strict=True)):
                    if c in ROTATION_CHANNELS:
                        lo, hi = ang(lo), ang(hi)
                    else:
                        lo, hi = lo * factor, hi * factor
                    out.append(("    limits " if k == 0 else "           ") + f"({lo:g} {hi:g})")
        out += [f"     {e}" for e in extra.get(j.name, [])]
        out.append("  end")
    out += [":hierarchy", "  begin"]
    for p in range(len(skeleton.joints)):
        kids = skeleton.children(p)
        if kids:
            out.append(f"    {skeleton.joints[p].name} " + " ".join(skeleton.joints[k].name for k in kids))
    out.append("  end")
    return "\n".join(out) + "\n"


def format_amc(motion: Motion, *, units: str | float | None = None) -> str:
    """AMC text of an ASF-native motion (``:FULLY-SPECIFIED``, frames numbered from 1, ``%.6f``)."""
    skel = motion.skeleton
    scale = skel.scale if units is None else parse_length_unit(units, "units")
    factor = skel.scale / scale
    rad = skel.meta.get("angle", "deg") == "rad"
    values = motion.values.copy()
    rot = _rotation_columns(skel)
    if rad:
        values[:, rot] *= np.pi / 180.0
    lin = np.array(
        [c in POSITION_CHANNELS or c == "length" for j in skel.joints for c in j.channels], dtype=bool
    )
    values[:, lin] *= factor
    values = values + 0.0
    pieces = []
    for j, joint in enumerate(skel.joints):
        sl = skel.channel_slice(j)
        if sl.stop > sl.start:
            pieces.append((joint.name + " " + " ".join(["%.6f"] * (sl.stop - sl.start)), sl))
    fmt = "\n".join(["%d"] + [p[0] for p in pieces])
    order = np.concatenate([np.arange(sl.start, sl.stop) for _, sl in pieces]) if pieces else np.zeros(0, int)
    vals = values[:, order].tolist()
    body = "\n".join(fmt % (f + 1, *row) for f, row in enumerate(vals))
    head = f"# AMC written by mocap-pipeline (pipeline.io.asf_amc), fps {motion.fps:.10g}\n" + (
        ":FULLY-SPECIFIED\n"
    ) + (
        ":RADIANS\n" if rad else ":DEGREES\n"
    )
    return head + body + ("\n" if body else "")


def write_asf_amc(
    asf_path: str | os.PathLike,
    amc_path: str | os.PathLike,
    motion: Motion,
    *,
    units: str | float | None = None,
) -> None:
    """Write a motion as an ASF + AMC pair (converted by :func:`to_asf_motion`), each atomically.

    Both texts are formatted before either file is written, so a failure leaves neither behind.
    """
    m = to_asf_motion(motion)
    asf_text = format_asf(m.skeleton, units=units)
    amc_text = format_amc(m, units=units)
    with atomic_write(asf_path, "w") as fh:
        fh.write(asf_text)
    try:
        with atomic_write(amc_path, "w") as fh:
            fh.write(amc_text)
    except BaseException:
        Path(asf_path).unlink(missing_ok=True)
        raise
