"""``mocap convert IN OUT``: motion files between BVH, ASF/AMC and joints.csv (DESIGN.md sections 3, 7, 8).

- IN: ``.bvh`` (length unit ``--scale``, default cm), ``.amc`` (with ``--asf PATH``, default the single
  ``.asf`` beside it; ``--fps``, default the rate it states (``# ... fps N``), else 120 as CMU), or
  ``.asf`` alone (its rest pose, one frame).
- OUT: ``.bvh`` (``--out-scale``, default cm; rotation channels ``--order``, default ZXY, ``keep`` keeps
  the input's), ``.asf`` or ``.amc`` (both ``OUT.asf`` and ``OUT.amc`` are written), or ``.csv``
  (``joints.csv``: ``frame,joint,x,y,z``, the FK of the input in metres, world frame Z up).
- ``--frames A:B`` keeps frames A to B-1 (0-based).

Bad input is one line naming the file, line and what was expected, exit status 2, and no output file.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np

from pipeline.core.atomic import check_output_path
from pipeline.core.errors import InputError
from pipeline.io.motion import Motion, parse_frame_range

log = logging.getLogger(__name__)

MOTION_INPUTS = (".bvh", ".amc", ".asf")
OUTPUTS = (".bvh", ".amc", ".asf", ".csv")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", metavar="IN", help="motion file: .bvh, .amc (+ its .asf) or .asf")
    parser.add_argument(
        "output", metavar="OUT", help="output: .bvh, .amc/.asf (both written) or .csv (joints.csv)"
    )
    parser.add_argument(
        "--asf", metavar="PATH", help="skeleton of an .amc input (default: the .asf beside it)"
    )
    parser.add_argument(
        "--scale",
        metavar="UNIT",
        default=None,
        help="length unit of the input: m, cm, mm, in or metres per unit "
        "(BVH default cm; ASF default from its :units)",
    )
    parser.add_argument(
        "--out-scale",
        metavar="UNIT",
        default=None,
        help="length unit of a BVH or ASF output (BVH default cm; ASF default the input's)",
    )
    parser.add_argument(
        "--order", default="ZXY", help="rotation channel order of a BVH output, e.g. ZXY (default) or 'keep'"
    )
    parser.add_argument(
        "--fps", type=float, default=None,
        help="frame rate of an .amc input (default: the rate it states, '# fps N', else 120)",
    )  # fmt: skip
    parser.add_argument("--frames", metavar="A:B", help="keep frames A..B-1 (0-based)")


def load_motion(
    path: str | Path,
    *,
    asf: str | Path | None = None,
    scale: str | None = None,
    fps: float | None = None,
    frames: str | None = None,
) -> Motion:
    """Read a motion file by its extension (see the module docstring); ``frames`` is ``--frames``
    (a BVH keeps only those frames while it streams, so a large file needs little memory)."""
    from pipeline.io.asf_amc import DEFAULT_FRAME_TIME, read_amc, read_asf  # noqa: PLC0415
    from pipeline.io.bvh import read_bvh  # noqa: PLC0415

    path = Path(path)
    ext = path.suffix.lower()
    if ext == ".bvh":
        if asf is not None:
            raise InputError("--asf only applies to an .amc input", field="--asf")
        return read_bvh(path, units=scale or "cm", frames=frames)
    if fps is not None and not (np.isfinite(fps) and fps > 0):
        raise InputError(f"must be a positive number, got {fps}", field="--fps")
    frame_time = None if fps is None else 1.0 / fps  # None: the rate the AMC states, else 120
    if ext == ".amc":
        return _keep_frames(read_amc(path, asf, frame_time=frame_time, scale=scale), frames)
    if ext == ".asf":
        skel = read_asf(path, scale=scale)
        return _keep_frames(
            Motion(skel, np.zeros((1, skel.num_channels)), frame_time or DEFAULT_FRAME_TIME), frames
        )
    if ext == ".csv":
        raise InputError(
            "joints.csv holds positions only; converting it to a motion needs inverse kinematics, "
            "which convert does not do",
            path=path,
        )
    raise InputError(
        f"unknown input type {ext or '(none)'!r}; expected one of {', '.join(MOTION_INPUTS)}", path=path
    )


def _keep_frames(motion: Motion, frames: str | None) -> Motion:
    if not frames:
        return motion
    start, stop = parse_frame_range(frames, motion.num_frames, "--frames")
    return motion.frames(start, stop)


def save_motion(
    motion: Motion, path: str | Path, *, out_scale: str | None = None, order: str | None = "ZXY"
) -> list[Path]:
    """Write a motion by the extension of ``path``; returns the files written."""
    from pipeline.io.asf_amc import write_asf_amc  # noqa: PLC0415
    from pipeline.io.bvh import write_bvh  # noqa: PLC0415
    from pipeline.io.joints_csv import write_joints_csv  # noqa: PLC0415

    path = Path(path)
    ext = path.suffix.lower()
    if ext == ".bvh":
        write_bvh(path, motion, units=out_scale or "cm", order=order)
        return [path]
    if ext in (".amc", ".asf"):
        asf, amc = path.with_suffix(".asf"), path.with_suffix(".amc")
        write_asf_amc(asf, amc, motion, units=out_scale)
        return [asf, amc]
    if ext == ".csv":
        if out_scale is not None:
            raise InputError("joints.csv is always in metres", field="--out-scale")
        write_joints_csv(path, motion)
        return [path]
    raise InputError(
        f"unknown output type {ext or '(none)'!r}; expected one of {', '.join(OUTPUTS)}", path=path
    )


def run(args: argparse.Namespace) -> int:
    out = Path(args.output)
    if out.suffix.lower() not in OUTPUTS:  # check before reading a large input
        raise InputError(
            f"unknown output type {out.suffix or '(none)'!r}; expected one of {', '.join(OUTPUTS)}", path=out
        )
    targets = {out.resolve()}
    if out.suffix.lower() in (".asf", ".amc"):
        targets |= {out.with_suffix(".asf").resolve(), out.with_suffix(".amc").resolve()}
    if Path(args.input).resolve() in targets:
        raise InputError("output would overwrite the input", path=out)
    check_output_path(out, "OUT")
    order = None if str(args.order).lower() == "keep" else args.order
    motion = load_motion(args.input, asf=args.asf, scale=args.scale, fps=args.fps, frames=args.frames)
    written = save_motion(motion, out, out_scale=args.out_scale, order=order)
    print(
        f"wrote {', '.join(str(p) for p in written)}: {motion.num_frames} frames, "
        f"{len(motion.skeleton.joints)} joints, {motion.fps:g} fps"
    )
    return 0
