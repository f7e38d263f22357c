"""BVH (Biovision Hierarchy) motion files: reader and writer.

Conventions (DESIGN.md section 3)
---------------------------------
- The file frame is Y up; offsets and position channels are in a length unit the file does not state:
  centimetres by default (``units="cm"``; also ``"m"``, ``"mm"``, ``"in"`` or metres per unit as a
  number). The :class:`~pipeline.io.motion.Skeleton` keeps file units and records ``scale``.
- Rotation channels are degrees, composed about rotating axes in the order the file declares them:
  ``Zrotation Xrotation Yrotation`` is ``R = Rz Rx Ry`` (intrinsic ``"ZXY"``), per joint.
- Position channels replace the matching offset component (the root's are its absolute position).
- The writer uses ``Zrotation Xrotation Yrotation`` by default (``order=None`` keeps each joint's
  declared channels, bit for bit), fixed ``%.6f``, ``"\\n"`` line ends, tabs, and keeps Euler angles
  continuous frame to frame. It writes through :func:`pipeline.core.atomic.atomic_write`.

Reading is fast and streams: the file is read line by line, the MOTION block converted by numpy a chunk
of lines at a time (only the frames asked for are kept, so memory grows with those alone); line-by-line
checking that names the file, line, joint and channel runs only when a chunk fails. The hierarchy is
parsed with an explicit stack (any depth). Values beyond :data:`~pipeline.io.motion.MAX_CHANNEL_VALUE`
are refused. :func:`parse_bvh_reference` is the
slow readable line-by-line reader the fast one is tested against.
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

import numpy as np

from pipeline.core.atomic import atomic_write
from pipeline.core.errors import InputError
from pipeline.core.text import check_regular_file, decode_text, read_text
from pipeline.io.motion import (
    MAX_CHANNEL_VALUE,
    POSITION_CHANNELS,
    ROTATION_CHANNELS,
    Joint,
    Motion,
    Skeleton,
    canonical_channel,
    make_euler_continuous,
    parse_frame_range,
    parse_length_unit,
)
from pipeline.io.motion_fk import local_transforms

log = logging.getLogger(__name__)

DEFAULT_ORDER = "ZXY"


# --------------------------------------------------------------------------------------------- reading


@dataclass
class _Node:
    name: str
    parent: int
    offset: list[float] | None = None
    channels: list[str] = field(default_factory=list)
    end_site: list[float] | None = None
    line: int = 0


class _Header:
    """Token lines of the HIERARCHY block with 1-based line numbers."""

    def __init__(self, lines: list[str], path: str | None, first_line: int = 1) -> None:
        self.items = [(first_line + i, ln.split()) for i, ln in enumerate(lines)]
        self.items = [(n, t) for n, t in self.items if t]
        self.pos = 0
        self.path = path
        self.last_line = first_line + len(lines) - 1

    def error(self, message: str, line: int | None = None) -> InputError:
        return InputError(message, path=self.path, line=line)

    def next(self, expected: str) -> tuple[int, list[str]]:
        if self.pos >= len(self.items):
            raise self.error(f"file ends early (truncated?): expected {expected}", self.last_line)
        item = self.items[self.pos]
        self.pos += 1
        return item


def _floats(tokens: list[str], count: int, what: str, header: _Header, line: int) -> list[float]:
    if len(tokens) != count:
        raise header.error(f"expected {count} numbers after {what}, found {len(tokens)}", line)
    try:
        vals = [float(t) for t in tokens]
    except ValueError:
        bad = next(t for t in tokens if not _is_float(t))
        raise header.error(f"expected a number after {what}, found {bad!r}", line) from None
    if not all(np.isfinite(vals)):
        raise header.error(f"expected finite numbers after {what}, found {' '.join(tokens)}", line)
    return vals


def _is_float(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _open_joint(header: _Header, nodes: list[_Node], parent: int, name: str, line: int) -> int:
    nodes.append(_Node(name=name, parent=parent, line=line))
    ln, tok = header.next("'{'")
    if tok != ["{"]:
        raise header.error(f"expected '{{' after JOINT {name}, found {' '.join(tok)!r}", ln)
    return len(nodes) - 1


def _parse_channels(header: _Header, node: _Node, tok: list[str], ln: int) -> None:
    if len(tok) < 2 or not tok[1].isdigit():
        raise header.error("expected CHANNELS N followed by N channel names", ln)
    n = int(tok[1])
    if len(tok) - 2 != n:
        raise header.error(f"CHANNELS {n} lists {len(tok) - 2} channel names", ln)
    for c in tok[2:]:
        canon = canonical_channel(c)
        if canon is None or canon == "length":
            raise header.error(
                f"unknown channel {c!r}; expected Xposition Yposition Zposition Xrotation Yrotation "
                "Zrotation",
                ln,
            )
        if canon in node.channels:
            raise header.error(f"channel {c} repeated", ln)
        node.channels.append(canon)


def _parse_end_site(header: _Header, node: _Node, tok: list[str], ln: int) -> None:
    if len(tok) < 2 or tok[1].upper() != "SITE":
        raise header.error(f"expected 'End Site', found {' '.join(tok)!r}", ln)
    ln2, tok2 = header.next("'{' after End Site")
    if tok2 != ["{"]:
        raise header.error(f"expected '{{' after End Site, found {' '.join(tok2)!r}", ln2)
    ln3, tok3 = header.next("OFFSET in End Site")
    if tok3[0].upper() != "OFFSET":
        raise header.error(f"expected OFFSET in End Site, found {' '.join(tok3)!r}", ln3)
    node.end_site = _floats(tok3[1:], 3, "OFFSET", header, ln3)
    ln4, tok4 = header.next("'}' closing End Site")
    if tok4 != ["}"]:
        raise header.error(f"expected '}}' closing End Site, found {' '.join(tok4)!r}", ln4)


def _parse_hierarchy(header: _Header, root: str, line: int) -> list[_Node]:
    """The joints of the ROOT block, depth first, with an explicit stack (any depth, no recursion)."""
    nodes: list[_Node] = []
    stack = [_open_joint(header, nodes, -1, root, line)]
    while stack:
        me = stack[-1]
        node = nodes[me]
        ln, tok = header.next(f"'}}' closing joint {node.name}")
        key = tok[0].upper()
        if key == "OFFSET":
            node.offset = _floats(tok[1:], 3, "OFFSET", header, ln)
        elif key == "CHANNELS":
            _parse_channels(header, node, tok, ln)
        elif key == "JOINT":
            if len(tok) < 2:
                raise header.error("expected a joint name after JOINT", ln)
            stack.append(_open_joint(header, nodes, me, " ".join(tok[1:]), ln))
        elif key == "END":
            _parse_end_site(header, node, tok, ln)
        elif key == "}":
            if node.offset is None:
                raise header.error(f"joint {node.name} has no OFFSET", node.line)
            stack.pop()
        else:
            raise header.error(
                f"expected OFFSET, CHANNELS, JOINT, End Site or '}}' in joint {node.name}, "
                f"found {' '.join(tok)!r}",
                ln,
            )
    return nodes


_MOTION_RE = re.compile(r"[ \t]*MOTION[ \t\r]*", re.IGNORECASE)

# (1-based line number, line) pairs: the file is read through these, so that a large file streams
NumberedLines = Iterator[tuple[int, str]]


def _split_sections(lines: NumberedLines, path: str | None) -> tuple[list[str], int]:
    """Header lines (up to MOTION) and the MOTION line's number; ``lines`` is left just after it."""
    head: list[str] = []
    started = False
    for ln, line in lines:
        if not started:
            if not line.strip():
                head.append(line)
                continue
            first = line.split(None, 1)[0]
            if first.upper() != "HIERARCHY":
                what = f"expected 'HIERARCHY' at the start of a BVH file, found {first[:40]!r}"
                raise InputError(what, path=path, line=ln)
            started = True
        if _MOTION_RE.fullmatch(line):
            return head, ln
        head.append(line)
    if not started:
        raise InputError("expected 'HIERARCHY' at the start of a BVH file, found ''", path=path, line=1)
    raise InputError(
        "no MOTION section: expected 'MOTION' after the HIERARCHY block (truncated file?)",
        path=path,
        line=len(head),
    )


def _parse_header(lines: NumberedLines, path: str | None) -> tuple[list[_Node], int, float, int]:
    """Joints, declared frame count, frame time, and the line number of 'Frame Time'."""
    head_lines, motion_line = _split_sections(lines, path)
    header = _Header(head_lines, path)
    header.next("HIERARCHY")
    ln, tok = header.next("ROOT")
    if tok[0].upper() != "ROOT" or len(tok) < 2:
        raise header.error(f"expected 'ROOT name', found {' '.join(tok)!r}", ln)
    nodes = _parse_hierarchy(header, " ".join(tok[1:]), ln)
    if header.pos < len(header.items):
        ln, tok = header.items[header.pos]
        if tok[0].upper() == "ROOT":
            raise header.error("a second ROOT: only single-skeleton BVH files are supported", ln)
        raise header.error(f"expected MOTION after the hierarchy, found {' '.join(tok)!r}", ln)
    # Frames: N / Frame Time: t
    meta = []
    for ln, line in lines:
        if line.strip():
            meta.append((ln, line.strip()))
            if len(meta) == 2:
                break
    if len(meta) < 1:
        raise InputError("file ends after MOTION: expected 'Frames: N'", path=path, line=motion_line)
    ln, s = meta[0]
    m = re.fullmatch(r"frames\s*:\s*(\S+)", s, re.IGNORECASE)
    if not m or not m.group(1).isdigit():
        raise InputError(f"expected 'Frames: N' with a whole number N, found {s[:60]!r}", path=path, line=ln)
    nframes = int(m.group(1))
    if len(meta) < 2:
        raise InputError("file ends after Frames: expected 'Frame Time: seconds'", path=path, line=ln)
    ln, s = meta[1]
    m = re.fullmatch(r"frame\s+time\s*:\s*(\S+)", s, re.IGNORECASE)
    frame_time = float(m.group(1)) if m and _is_float(m.group(1)) else float("nan")
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise InputError(
            f"expected 'Frame Time: seconds' with a positive number, found {s[:60]!r}", path=path, line=ln
        )
    return nodes, nframes, frame_time, ln


def _build_skeleton(nodes: list[_Node], scale: float, path: str | None) -> Skeleton:
    joints = []
    seen: set[str] = set()
    for n in nodes:
        if n.name in seen:
            raise InputError(f"duplicate joint name {n.name!r}", path=path, line=n.line)
        seen.add(n.name)
        joints.append(
            Joint(
                n.name.replace(" ", "_"),
                n.parent,
                np.array(n.offset),
                tuple(n.channels),
                None if n.end_site is None else np.array(n.end_site),
            )
        )
    return Skeleton(tuple(joints), scale=scale, meta={"format": "bvh"})


def _line_error(
    tok: list[str], ln: int, frame: int, columns: list[str], path: str | None, last: bool
) -> InputError | None:
    """What is wrong with one frame line, or None (the slow path, only after the fast one failed)."""
    nchan = len(columns)
    if len(tok) != nchan:
        hint = " (truncated file?)" if len(tok) < nchan and last else ""
        return InputError(
            f"frame {frame}: expected {nchan} values (one per channel), found {len(tok)}{hint}",
            path=path,
            line=ln,
        )
    for c, t in enumerate(tok):
        try:
            v = float(t)
        except ValueError:
            return InputError(
                f"frame {frame}: expected a number for value {c + 1}, found {t[:40]!r} ({columns[c]})",
                path=path,
                line=ln,
            )
        if not np.isfinite(v):
            return InputError(
                f"frame {frame}: expected a finite number for value {c + 1}, found {t!r} ({columns[c]})",
                path=path,
                line=ln,
            )
        if abs(v) > MAX_CHANNEL_VALUE:
            return InputError(
                f"frame {frame}: value {c + 1} ({columns[c]}) is {t[:40]}, beyond any motion "
                f"(|value| <= {MAX_CHANNEL_VALUE:g})",
                path=path,
                line=ln,
            )
    return None


def _motion_error(
    numbered: list[tuple[int, str]],
    frame0: int,
    nframes: int,
    columns: list[str],
    path: str | None,
    last: bool,
) -> InputError | None:
    """Locate the first problem in the frame lines ``numbered`` (frame ``frame0`` first)."""
    for k, (ln, line) in enumerate(numbered):
        frame = frame0 + k
        if frame >= nframes:
            return InputError(f"more frame lines than 'Frames: {nframes}' declares", path=path, line=ln)
        err = _line_error(line.split(), ln, frame, columns, path, last and k == len(numbered) - 1)
        if err is not None:
            return err
    return None  # numbers float() reads and numpy does not (e.g. "1_000")


def _ends_early(frame: int, nframes: int, path: str | None, line: int) -> InputError:
    return InputError(
        f"file ends after {frame} frames: expected {nframes} frames ('Frames: {nframes}'; truncated file?)",
        path=path,
        line=line,
    )


_CHUNK = 4096  # frame lines converted per numpy call: bounded memory whatever the file's length


def _read_frames(
    lines: NumberedLines,
    nframes: int,
    skeleton: Skeleton,
    path: str | None,
    keep: tuple[int, int],
    last_line: int,
) -> np.ndarray:
    """The MOTION values of frames ``keep[0]`` to ``keep[1] - 1``; every frame line is checked.

    Fast path: numpy converts a chunk of lines at once; when a chunk fails, the line-by-line checker
    names the file, line, joint and channel.
    """
    columns = skeleton.column_names()
    nchan = len(columns)
    start, stop = keep
    kept: list[np.ndarray] = []
    frame = 0
    chunk: list[tuple[int, str]] = []

    def convert(chunk: list[tuple[int, str]], last: bool) -> None:
        nonlocal frame
        values = None
        if frame + len(chunk) <= nframes and nchan > 0:
            try:
                values = np.loadtxt([s for _, s in chunk], dtype=np.float64, ndmin=2, comments=None)
            except ValueError:
                values = None
            if values is not None and (
                values.shape != (len(chunk), nchan)
                or not np.all(np.abs(values) <= MAX_CHANNEL_VALUE)  # False for NaN too
            ):
                values = None
        if values is None:
            err = _motion_error(chunk, frame, nframes, columns, path, last)
            if err is not None:
                raise err
            values = np.array([[float(t) for t in s.split()] for _, s in chunk]).reshape(len(chunk), nchan)
        lo, hi = max(start - frame, 0), min(stop - frame, len(chunk))
        if lo < hi:
            kept.append(values[lo:hi])
        frame += len(chunk)

    for ln, line in lines:
        last_line = ln
        if line.strip():
            chunk.append((ln, line))
            if len(chunk) == _CHUNK:
                convert(chunk, False)
                chunk = []
    if chunk:
        convert(chunk, True)
    if frame != nframes:
        raise _ends_early(frame, nframes, path, last_line)
    return np.concatenate(kept) if kept else np.zeros((0, nchan))


def _frame_range(frames: str | tuple[int, int] | None, nframes: int) -> tuple[int, int]:
    if frames is None:
        return 0, nframes
    if isinstance(frames, str):
        return parse_frame_range(frames, nframes, "--frames")
    return frames


def _parse_lines(
    lines: NumberedLines,
    path: str | os.PathLike | None,
    units: str | float,
    frames: str | tuple[int, int] | None,
) -> Motion:
    spath = None if path is None else os.fspath(path)
    scale = parse_length_unit(units, "units")
    nodes, nframes, frame_time, meta_line = _parse_header(lines, spath)
    skeleton = _build_skeleton(nodes, scale, spath)
    keep = _frame_range(frames, nframes)
    values = _read_frames(lines, nframes, skeleton, spath, keep, meta_line)
    return Motion(skeleton, values, frame_time)


def _numbered(lines: Iterable[str]) -> NumberedLines:
    for i, line in enumerate(lines):
        yield i + 1, line.rstrip("\r\n")


def parse_bvh(
    text: str,
    *,
    path: str | os.PathLike | None = None,
    units: str | float = "cm",
    frames: str | tuple[int, int] | None = None,
) -> Motion:
    """Parse BVH text into a :class:`Motion` (fast path: numpy converts the MOTION block in chunks).

    Parameters
    ----------
    text : the whole file.
    path : used in error messages.
    units : the file's length unit (``"cm"`` default, ``"m"``, ``"mm"``, ``"in"`` or metres per unit).
    frames : keep only these frames: ``"A:B"`` (0-based, B exclusive, as ``--frames``) or
        ``(start, stop)``; every frame line is still checked.

    Raises
    ------
    InputError naming the file, line and what was expected (for a bad value: the joint and channel).
    """
    if text.startswith("\ufeff"):
        text = text[1:]
    return _parse_lines(_numbered(text.split("\n")), path, units, frames)


def read_bvh(
    path: str | os.PathLike, *, units: str | float = "cm", frames: str | tuple[int, int] | None = None
) -> Motion:
    """Read a BVH file (see :func:`parse_bvh`), streaming: memory grows with the frames kept only."""
    check_regular_file(path)
    with open(path, "rb") as fh:
        head = fh.read(1 << 16)
        if b"\r" in head and b"\n" not in head:  # old Mac line ends: the text reader converts them
            return parse_bvh(read_text(path), path=path, units=units, frames=frames)
        fh.seek(0)
        texts = (decode_text(raw) if i == 0 else raw.decode("utf-8", "replace") for i, raw in enumerate(fh))
        return _parse_lines(_numbered(texts), path, units, frames)


def parse_bvh_reference(
    text: str, *, path: str | os.PathLike | None = None, units: str | float = "cm"
) -> Motion:
    """Slow readable reference reader: the MOTION block line by line with ``float()`` per token."""
    spath = None if path is None else os.fspath(path)
    lines = _numbered(text.removeprefix("\ufeff").split("\n"))
    nodes, nframes, frame_time, meta_line = _parse_header(lines, spath)
    skeleton = _build_skeleton(nodes, parse_length_unit(units, "units"), spath)
    columns = skeleton.column_names()
    rows = []
    last = meta_line
    numbered = [(ln, line) for ln, line in lines if line.strip()]
    for k, (ln, line) in enumerate(numbered):
        last = ln
        if len(rows) >= nframes:
            raise InputError(f"more frame lines than 'Frames: {nframes}' declares", path=spath, line=ln)
        tok = line.split()
        err = _line_error(tok, ln, len(rows), columns, spath, k == len(numbered) - 1)
        if err is not None:
            raise err
        rows.append([float(t) for t in tok])
    if len(rows) != nframes:
        raise _ends_early(len(rows), nframes, spath, last)
    return Motion(skeleton, np.array(rows, dtype=np.float64).reshape(nframes, len(columns)), frame_time)


# --------------------------------------------------------------------------------------------- writing


def _is_bvh_native(joint: Joint, skeleton: Skeleton) -> bool:
    """True when the joint's channels mean the same in a BVH file (no conversion needed)."""
    if joint.has_axis or "length" in joint.channels:
        return False
    if joint.extrinsic and len(joint.rotation_channels) > 1:
        return False
    if joint.translation == "add" and any(c in POSITION_CHANNELS for c in joint.channels):
        return False
    if joint.parent >= 0 and "length" in skeleton.joints[joint.parent].channels:
        return False
    return True


def to_bvh_motion(motion: Motion, order: str | None = DEFAULT_ORDER, units: str | float = "cm") -> Motion:
    """Re-express a motion with BVH semantics, in ``units``, with rotation channels in ``order``.

    Joints whose channels already mean the same in BVH and are in ``order`` (or ``order=None``) keep
    their values exactly; the others get their local rotations converted to intrinsic Euler angles in
    ``order`` (``matrix_to_euler``, then made continuous frame to frame). The root always gets
    ``Xposition Yposition Zposition``; other joints get position channels only where their local
    translation changes over the frames (e.g. 6-channel joints).

    Parameters
    ----------
    motion : any motion (e.g. from an ASF/AMC pair).
    order : 3-letter intrinsic order for the written rotation channels, or None to keep each joint's.
    units : length unit of the result.

    Returns
    -------
    A Motion whose skeleton has ``meta["format"] == "bvh"`` and ``scale`` of ``units``.
    """
    skel = motion.skeleton
    out_scale = parse_length_unit(units, "units")
    factor = skel.scale / out_scale
    if order is not None:
        order = order.upper()
        if len(order) != 3 or set(order) != set("XYZ"):
            raise InputError(
                f"expected a 3-letter order using X, Y and Z once each, got {order!r}", field="order"
            )
    n = motion.num_frames
    plans = []  # per joint: ("keep", channels, values) or ("convert", order, position_values|None)
    need_local = False
    for j, joint in enumerate(skel.joints):
        cols = motion.values[:, skel.channel_slice(j)]
        native = _is_bvh_native(joint, skel)
        keep_rot = native and (order is None or joint.rotation_order in (order, ""))
        if keep_rot and (joint.parent >= 0 or all(c in joint.channels for c in POSITION_CHANNELS)):
            chans = list(joint.channels)
            vals = [cols[:, k] * (factor if c in POSITION_CHANNELS else 1.0) for k, c in enumerate(chans)]
            if not joint.rotation_channels and (order is not None or joint.parent < 0):
                chans += [f"{a}rotation" for a in (order or DEFAULT_ORDER)]
                vals += [np.zeros(n)] * 3
            plans.append(("keep", chans, vals))
        else:
            need_local = True
            jorder = order or (
                joint.rotation_order
                if len(set(joint.rotation_order)) == 3 and not joint.extrinsic
                else DEFAULT_ORDER
            )
            plans.append(("convert", jorder, native and joint.rotation_order == jorder))
    rot = trans = None
    euler: dict[int, np.ndarray] = {}
    if need_local:
        rot, trans = local_transforms(skel, motion.values)
        groups: dict[str, list[int]] = {}
        for j, plan in enumerate(plans):
            if plan[0] == "convert" and not plan[2]:
                groups.setdefault(plan[1], []).append(j)
        for gorder, idx in groups.items():
            ang = _matrix_to_euler_degrees(rot[:, idx], gorder)  # (F, G, 3)
            for g, j in enumerate(idx):
                euler[j] = ang[:, g]
    joints: list[Joint] = []
    columns: list[np.ndarray] = []
    for j, (joint, plan) in enumerate(zip(skel.joints, plans, strict=True)):
        end = None if joint.end_site is None else joint.end_site * factor
        if plan[0] == "keep":
            joints.append(Joint(joint.name, joint.parent, joint.offset * factor, tuple(plan[1]), end))
            columns.extend(plan[2])
            continue
        _, jorder, keep_values = plan
        chans, vals = [], []
        t = trans[:, j] * factor  # type: ignore[index]
        offset = joint.offset * factor
        if joint.parent < 0 or not np.allclose(t, offset[None, :], rtol=0, atol=1e-9):
            chans += list(POSITION_CHANNELS)
            vals += [t[:, 0], t[:, 1], t[:, 2]]
            if joint.parent < 0:
                offset = np.zeros(3)
        if keep_values:
            cols = motion.values[:, skel.channel_slice(j)]
            for k, c in enumerate(joint.channels):
                if c in ROTATION_CHANNELS:
                    chans.append(c)
                    vals.append(cols[:, k])
        else:
            ang = euler[j]
            chans += [f"{a}rotation" for a in jorder]
            vals += [ang[:, 0], ang[:, 1], ang[:, 2]]
        if "length" in joint.channels:
            end = None  # a stretching end site is not expressible in BVH; dropped
        joints.append(Joint(joint.name, joint.parent, offset, tuple(chans), end))
        columns.extend(vals)
    values = np.stack(columns, axis=1) if columns else np.zeros((n, 0))
    skeleton = Skeleton(tuple(joints), scale=out_scale, name=skel.name, meta={"format": "bvh"})
    return Motion(skeleton, values, motion.frame_time)


def _matrix_to_euler_degrees(matrices: np.ndarray, order: str) -> np.ndarray:
    """(F, ..., 3, 3) rotations to continuous intrinsic Euler angles (F, ..., 3) in degrees."""
    from pipeline.core.rotations import matrix_to_euler  # noqa: PLC0415 (added by the rotations module)

    ang = np.degrees(matrix_to_euler(matrices, order, extrinsic=False))
    return make_euler_continuous(ang, order)


def _fmt(v: np.ndarray) -> str:
    return " ".join(f"{x:.6f}" for x in v)


def format_bvh(motion: Motion, *, units: str | float = "cm", order: str | None = DEFAULT_ORDER) -> str:
    """BVH text of a motion (see :func:`write_bvh`)."""
    m = to_bvh_motion(motion, order=order, units=units)
    skel = m.skeleton
    out: list[str] = ["HIERARCHY"]

    kids = _children(skel)
    stack: list[tuple[int, int, bool]] = [(0, 0, False)]  # (joint, depth, closing); no recursion
    while stack:
        j, depth, closing = stack.pop()
        joint = skel.joints[j]
        ind = "\t" * min(depth, _MAX_INDENT)
        if closing:
            if joint.end_site is not None:
                out.append(f"{ind}\tEnd Site")
                out.append(f"{ind}\t{{")
                out.append(f"{ind}\t\tOFFSET {_fmt(joint.end_site)}")
                out.append(f"{ind}\t}}")
            out.append(f"{ind}}}")
            continue
        out.append(f"{ind}{'ROOT' if joint.parent < 0 else 'JOINT'} {joint.name}")
        out.append(f"{ind}{{")
        out.append(f"{ind}\tOFFSET {_fmt(joint.offset)}")
        out.append(f"{ind}\tCHANNELS {len(joint.channels)}" + "".join(f" {c}" for c in joint.channels))
        stack.append((j, depth, True))
        stack.extend((k, depth + 1, False) for k in reversed(kids[j]))

    if _dfs_order(skel) != list(range(len(skel.joints))):
        raise InputError("joints are not in depth-first order; BVH columns would not match", field="joints")
    out.append("MOTION")
    out.append(f"Frames: {m.num_frames}")
    out.append(f"Frame Time: {m.frame_time:.10g}")
    row = " ".join(["%.6f"] * skel.num_channels)
    values = m.values + 0.0  # no "-0.000000" from negative zeros
    out.extend(row % tuple(r) for r in values.tolist())
    return "\n".join(out) + "\n"


_MAX_INDENT = 64  # tabs: deeper joints are written at this indentation (a 10,000-deep chain stays small)


def _children(skel: Skeleton) -> list[list[int]]:
    kids: list[list[int]] = [[] for _ in skel.joints]
    for i, j in enumerate(skel.joints):
        if j.parent >= 0:
            kids[j.parent].append(i)
    return kids


def _dfs_order(skel: Skeleton) -> list[int]:
    kids = _children(skel)
    order: list[int] = []
    stack = [0]
    while stack:  # depth first without recursion
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(kids[j]))
    return order


def dfs_sorted(motion: Motion) -> Motion:
    """The same motion with joints re-ordered depth-first (the order BVH columns require)."""
    skel = motion.skeleton
    order = _dfs_order(skel)
    if order == list(range(len(skel.joints))):
        return motion
    new_index = {old: new for new, old in enumerate(order)}
    joints = []
    cols = []
    for old in order:
        j = skel.joints[old]
        joints.append(j.replace(parent=-1 if j.parent < 0 else new_index[j.parent]))
        cols.append(motion.values[:, skel.channel_slice(old)])
    return Motion(skel.replace(joints=tuple(joints)), np.concatenate(cols, axis=1), motion.frame_time)


def write_bvh(
    path: str | os.PathLike, motion: Motion, *, units: str | float = "cm", order: str | None = DEFAULT_ORDER
) -> None:
    """Write a motion as BVH (atomically: a temporary file renamed into place).

    Parameters
    ----------
    path : output file.
    motion : any motion (BVH or ASF/AMC semantics; converted by :func:`to_bvh_motion`).
    units : length unit of the file (default centimetres).
    order : rotation channel order written for every joint (default ``"ZXY"``: ``Zrotation Xrotation
        Yrotation``), or None to keep each joint's declared channels and values exactly.
    """
    text = format_bvh(dfs_sorted(motion), units=units, order=order)
    with atomic_write(path, "w") as fh:
        fh.write(text)
