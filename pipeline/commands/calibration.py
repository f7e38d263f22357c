"""``mocap calibration convert|align``: other tools' calibrations in, the world the right way up (#17).

``mocap calibration convert IN OUT [--format F] [--units U]``
    IN: a calibration file or folder of any format :func:`pipeline.camera.importers.load_calibration`
    reads (anipose, Pose2Sim, Qualisys, caliscope, EasyMocap, a FreeMoCap recording folder). OUT: a
    ``.toml`` file, or a SESSION folder: ``OUT/calibration.toml`` plus, for a FreeMoCap recording,
    ``OUT/videos/<camera>.<ext>`` linked to its synchronized videos, so that OUT is a session.

``mocap calibration align SESSION [--frames A:B] [--out FILE]``
    Floor at z = 0 and +Z up, from the performer's feet and head over the frames
    (:mod:`pipeline.track.world_align`, :mod:`pipeline.camera.align`); writes
    ``SESSION/calibration.toml`` (the old one kept as ``calibration.unaligned.toml``) or FILE.
"""

from __future__ import annotations

import argparse
import logging
import os
import shutil
from pathlib import Path

import numpy as np

from pipeline.core.errors import InputError

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from pipeline.camera.calibration import UNIT_SCALE
    from pipeline.camera.importers import FORMATS

    sub = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    conv = sub.add_parser("convert", help="any supported calibration -> calibration.toml (or a session)")
    conv.add_argument(
        "input", type=Path, metavar="IN", help="calibration file or folder, FreeMoCap recording"
    )
    conv.add_argument("output", type=Path, metavar="OUT", help="a .toml file, or a SESSION folder")
    conv.add_argument("--format", choices=FORMATS, help="the input's format (default: detected)")
    conv.add_argument(
        "--units",
        choices=sorted(UNIT_SCALE),
        help="length unit of the input's translations (default: its own)",
    )
    align = sub.add_parser("align", help="floor at z = 0 and +Z up, from the performer's feet")
    align.add_argument("session", type=Path, help="SESSION folder (calibration + frames or videos)")
    align.add_argument("--frames", default=":", help="A:B frames to look at (default all; at most 60 used)")
    align.add_argument("--out", type=Path, help="write here instead of SESSION/calibration.toml")
    align.add_argument(
        "--force", action="store_true", help="write even when the silhouettes give weak evidence"
    )


def run(args: argparse.Namespace) -> int:
    return _convert(args) if args.action == "convert" else _align(args)


def _convert(args: argparse.Namespace) -> int:
    from pipeline.camera.calibration import write_calibration
    from pipeline.camera.importers import FREEMOCAP_VIDEOS, freemocap_videos, load_calibration

    calib = load_calibration(args.input, format=args.format, units=args.units)
    out: Path = args.output
    if out.suffix.lower() == ".toml":
        write_calibration(out, calib)
        print(f"{len(calib)} cameras ({', '.join(calib.names)}) -> {out}")
        return 0
    if out.exists() and not out.is_dir():
        raise InputError("exists and is not a folder; name a .toml file or a session folder", path=out)
    videos = {}
    if calib.metadata.get("source") == "freemocap" and (Path(args.input) / FREEMOCAP_VIDEOS).is_dir():
        videos = freemocap_videos(args.input, calib)
    write_calibration(out / "calibration.toml", calib)
    for name, video in videos.items():
        link = out / "videos" / f"{name}{video.suffix.lower()}"
        link.parent.mkdir(parents=True, exist_ok=True)
        if link.is_symlink() or link.exists():
            link.unlink()
        os.symlink(video.resolve(), link)
    print(f"{len(calib)} cameras ({', '.join(calib.names)}) -> {out / 'calibration.toml'}"
          + (f", {len(videos)} videos linked in {out / 'videos'}" if videos else ""))  # fmt: skip
    return 0


def _align(args: argparse.Namespace) -> int:
    from pipeline.camera.align import check_evidence, floor_frame, transform_calibration
    from pipeline.camera.calibration import write_calibration
    from pipeline.camera.importers import find_calibration_file
    from pipeline.core.progress import ProgressBar
    from pipeline.io.motion import parse_frame_range
    from pipeline.track.run import open_session
    from pipeline.track.world_align import feet_and_heads

    with open_session(args.session) as session:  # as tracking opens it (codec padding tolerated)
        start, stop = parse_frame_range(args.frames, session.n_frames)
        frames = np.unique(np.linspace(start, stop - 1, min(60, stop - start)).round().astype(int)).tolist()
        feet, heads = feet_and_heads(session, frames, progress=ProgressBar("align", unit="frames"))
        calib = session.file_calibration
    frame = floor_frame(feet, heads)
    if not args.force:
        check_evidence(frame, len(frames))
    aligned = transform_calibration(calib, frame.A, frame.b)
    target = args.out
    if target is None:
        source = find_calibration_file(args.session)
        target = Path(args.session) / "calibration.toml"
        keep = target.with_name("calibration.unaligned.toml")
        if source == target and not keep.exists():
            shutil.copyfile(target, keep)  # the original stays; the new file replaces it atomically
    write_calibration(target, aligned)
    print(f"tilt {frame.tilt_deg:.1f} deg, floor {frame.floor_offset_m:+.3f} m ({frame.method}, "
          f"{frame.n_points} frames) -> {target}")  # fmt: skip
    return 0
