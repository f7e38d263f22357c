"""``mocap segment SESSION [--frames A:B]``: person masks and 2D landmarks (issue #15, item 2)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("session", type=Path, help="SESSION folder (calibration + frames or videos)")
    parser.add_argument("--frames", default=":", help="A:B frame range, 0-based, B exclusive (default all)")
    parser.add_argument("--calibration", type=Path, help="calibration file if not SESSION/calibration.toml")
    parser.add_argument(
        "--threshold", type=float, default=0.5, help="person probability above which a pixel is person"
    )


def run(args: argparse.Namespace) -> int:
    from pipeline.core.errors import InputError
    from pipeline.core.progress import ProgressBar
    from pipeline.io.motion import parse_frame_range
    from pipeline.observe.segment import import_mediapipe_pose, segment_session
    from pipeline.track.run import open_session

    if not 0.0 < args.threshold < 1.0:
        raise InputError(f"must be in (0, 1), got {args.threshold}", field="--threshold")
    import_mediapipe_pose()  # refuse before opening anything when the extra is missing
    with open_session(args.session, calibration=args.calibration) as session:
        start, stop = parse_frame_range(args.frames, session.n_frames)
        summary = segment_session(
            session,
            range(start, stop),
            threshold=args.threshold,
            progress=ProgressBar("segment", unit="frames"),
        )
    dropped = ", ".join(f"{k} {v}" for k, v in summary["dropped"].items() if v) or "none"
    swapped = ", ".join(f"{k} {v}" for k, v in summary.get("relabelled", {}).items() if v) or "none"
    again = ", ".join(f"{k} {v}" for k, v in summary.get("redetected", {}).items() if v) or "none"
    kept = ", ".join(f"{k} {v}" for k, v in summary.get("masks_kept", {}).items() if v) or "none"
    per = summary.get("seconds_per_image")
    print(
        f"segmented {summary['frames']} frames ({summary['skipped']} already done) -> {args.session}/masks, "
        f"{args.session}/keypoints; views detected again (disagreeing with the others): {again}; "
        f"left and right relabelled: {swapped}; views dropped (another person or pose): {dropped}"
        + (f" (their masks kept: {kept})" if kept != "none" else "")
        + (f"; {per:.3f} s per image" if per is not None else "")
    )
    return 0
