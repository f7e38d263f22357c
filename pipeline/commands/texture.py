"""``mocap texture SESSION --subject SUBJECT [--frames ...] [--poses PATH]`` (issue #8, thesis 6.2)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("session", type=Path, help="SESSION folder (calibration + frames or videos)")
    parser.add_argument("--subject", type=Path, required=True, help="SUBJECT folder (MakeHuman subject)")
    parser.add_argument(
        "--frames",
        default=None,
        help="frames to blend: A:B, A:B:S or 0,10,20 (default: the first; more frames, more coverage)",
    )
    parser.add_argument(
        "--poses",
        type=Path,
        help="poses of the frames: a tracking OUT/pose.npz or SESSION/gt/poses.npz (default: the "
        "subject's initial pose for frame 0, the session's gt/poses.npz for other frames)",
    )
    parser.add_argument("--calibration", type=Path, help="calibration file if not SESSION/calibration.toml")
    parser.add_argument("--out", type=Path, help="texture file (default SUBJECT/texture.png)")
    parser.add_argument("--inpaint", action="store_true", help="inpaint unseen texels with OpenCV")
    parser.add_argument(
        "--no-background-check", action="store_true",
        help="skip the registration-error check against the background colour",
    )  # fmt: skip
    parser.add_argument(
        "--background-threshold", type=float, default=6.0,
        help="CIEDE2000 below which a vertex matches the background and is unbound (default 6)",
    )  # fmt: skip
    parser.add_argument(
        "--min-cos", type=float, default=0.1, help="smallest <N, V> of a bound vertex (default 0.1)"
    )
    parser.add_argument("--no-preview", action="store_true", help="skip texture_preview.png")
    parser.add_argument(
        "--full-mesh", type=int, nargs="?", const=1024, default=0, metavar="SIZE",
        help="also write texture_full.png on the full mesh's MakeHuman UVs (for Blender), SIZE texels "
        "square (default 1024)",
    )  # fmt: skip


def run(args: argparse.Namespace) -> int:
    from pipeline.core.progress import ProgressBar
    from pipeline.texture.binding import BindingConfig
    from pipeline.texture.session import texture_session

    config = BindingConfig(min_cos=args.min_cos, background_threshold=args.background_threshold)
    summary = texture_session(
        args.session, args.subject, frames=args.frames, poses=args.poses, calibration=args.calibration,
        config=config, background_check=not args.no_background_check, inpaint=args.inpaint, out=args.out,
        preview=not args.no_preview, full_mesh=args.full_mesh, progress=ProgressBar("texture", unit="steps"),
    )  # fmt: skip
    cov = summary["coverage"]
    print(
        f"texture -> {summary['files']['texture']} ({len(summary['frames'])} frames x "
        f"{len(summary['cameras'])} cameras): {100 * cov['texels_common_image']:.1f} % of texels from "
        f"common images, {100 * cov['texels_bound_vertices']:.1f} % from bound vertices, "
        f"{100 * cov['texels_filled']:.1f} % filled; {100 * cov['vertices_bound']:.1f} % of vertices bound"
    )
    errs = ", ".join(f"{k} {v:.1f}" for k, v in summary["reprojection_ciede2000_median"].items())
    print(f"re-rendered vs real images, median CIEDE2000 over the subject's pixels (frame "
          f"{summary['frames'][0]}): {errs}")  # fmt: skip
    if "full_mesh" in summary["files"]:
        print(f"full-mesh texture (MakeHuman UVs) -> {summary['files']['full_mesh']}")
    if "preview" in summary["files"]:
        print(f"preview -> {summary['files']['preview']}")
    return 0
