"""``mocap init SESSION --out SUBJECT [--frame 0] [--body pca|capsule|needle]`` (thesis 4.4.2)."""

from __future__ import annotations

import argparse
from pathlib import Path

from pipeline.observe import SILHOUETTE_SOURCES


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("session", type=Path, help="SESSION folder")
    parser.add_argument("--out", type=Path, required=True, help="SUBJECT folder to write")
    parser.add_argument("--frame", type=int, default=0, help="frame to fit (default 0)")
    parser.add_argument(
        "--body", choices=["pca", "capsule", "needle"], default="pca",
        help="pca: MakeHuman shape space (needs `mocap assets fetch`); capsule: the asset-free test body",
    )  # fmt: skip
    parser.add_argument("--particles", type=int, default=60, help="particles per stage layer (default 60)")
    parser.add_argument("--layers", type=int, default=8, help="layers per stage (default 8)")
    parser.add_argument(
        "--refine-evals", type=int, default=10_000,
        help="evaluations of each whole-pose CMA-ES run (default 10000; 0 = the thesis' hierarchy only)",
    )  # fmt: skip
    parser.add_argument("--refine-restarts", type=int, default=3, help="whole-pose CMA-ES runs (default 3)")
    parser.add_argument(
        "--limb-starts", type=int, default=2,
        help="starts per upper arm and thigh after the whole pose (default 2; 0: none)",
    )  # fmt: skip
    parser.add_argument("--no-shape", action="store_true", help="keep the mean shape, fit the pose only")
    parser.add_argument(
        "--shape-frames", type=int, default=4,
        help="frames the shape is fitted over, the fitted one included, chosen across the take "
        "(default 4; 1 = the fitted frame only; each costs a pose fit)",
    )  # fmt: skip
    parser.add_argument(
        "--shape-rounds", type=int, default=2,
        help="rounds of shape step + height probes with the poses refitted (default 2)",
    )  # fmt: skip
    parser.add_argument(
        "--shape-evals", type=int, default=600,
        help="bodies tried per shape round, each scored on all shape frames (default 600)",
    )  # fmt: skip
    parser.add_argument(
        "--shape-pose-evals", type=int, default=5_000,
        help="whole-pose evaluations per shape frame and height of the shape rounds' height profile "
        "(default 5000; 0: none)",
    )  # fmt: skip
    parser.add_argument(
        "--shape-probe", type=float, default=0.04,
        help="metres: the height step of the first shape round's height profile, halved every round, "
        "the poses refitted at every height (default 0.04; 0 = none)",
    )  # fmt: skip
    parser.add_argument(
        "--resolution", type=int, default=240, help="longer image side for the fit (default 240)"
    )
    parser.add_argument("--shape-space", type=Path, help="shape_space.npz (default: the cached one)")
    parser.add_argument("--calibration", type=Path, help="calibration file if not SESSION/calibration.toml")
    parser.add_argument(
        "--silhouettes", choices=SILHOUETTE_SOURCES, default="auto",
        help="auto: each camera's SESSION/masks where present, else its clean plate, else the temporal "
        "median; masks: masks only; background: background subtraction only (default auto)",
    )  # fmt: skip
    parser.add_argument(
        "--no-landmarks", action="store_true",
        help="ignore SESSION/keypoints/: fit to the silhouettes alone, as the thesis does",
    )  # fmt: skip
    parser.add_argument(
        "--anchor", default="auto",
        help="the frame tracking starts from: auto = the lowest-energy frame on the ground among "
        "candidates spread over the take (the pose refitted there, the body held); frame = the fitted "
        "--frame; or a frame number (default auto)",
    )  # fmt: skip
    parser.add_argument(
        "--anchor-candidates", type=int, default=8, help="frames --anchor auto tries (default 8)"
    )
    parser.add_argument(
        "--anchor-frames", default=":", help="A:B frames --anchor auto chooses among (default all)"
    )
    parser.add_argument("--seed", type=int, default=0)


def config_from_args(args: argparse.Namespace):
    from pipeline.track.init import InitConfig

    return InitConfig(
        particles=args.particles, layers=args.layers, long_side=args.resolution,
        fit_shape=not args.no_shape, refine_evals=args.refine_evals, refine_restarts=args.refine_restarts,
        shape_frames=args.shape_frames, shape_rounds=args.shape_rounds, shape_evals=args.shape_evals,
        shape_pose_evals=args.shape_pose_evals, shape_probe=args.shape_probe, seed=args.seed,
        silhouettes=args.silhouettes, landmarks=not args.no_landmarks, limb_starts=args.limb_starts,
    )  # fmt: skip


def anchor_from_args(args: argparse.Namespace):
    from pipeline.track.anchor import parse_anchor

    return parse_anchor(args.anchor, candidates=args.anchor_candidates, span=args.anchor_frames)


def _bar_from_first_call(label: str, unit: str):
    """A progress bar whose clock starts at its first report (the anchor's, after the whole init)."""
    from pipeline.core.progress import ProgressBar

    bar = None

    def progress(done: int, total: int, message: str = "") -> None:
        nonlocal bar
        bar = bar or ProgressBar(label, unit=unit)
        bar(done, total, message)

    return progress


def run(args: argparse.Namespace) -> int:
    from pipeline.core.progress import ProgressBar
    from pipeline.track.init import run_init

    config = config_from_args(args)
    anchor = anchor_from_args(args)
    summary = run_init(
        args.session, args.out, frame=args.frame, body=args.body, config=config,
        shape_space=args.shape_space, calibration=args.calibration,
        progress=ProgressBar("init", unit="stages"), anchor=anchor,
        anchor_progress=_bar_from_first_call("anchor", "frames"),
    )  # fmt: skip
    line = f"subject -> {args.out}: standing height {summary['standing_height_m']:.3f} m"
    if "true_height_m" in summary:
        line += f" (true {summary['true_height_m']:.3f} m)"
    print(line)
    fit = summary.get("shape_fit")
    if fit:
        print(f"shape fitted over frames {', '.join(map(str, fit['frames']))}")
    if "anchor" in summary:
        a = summary["anchor"]
        print(f"anchor frame {a['anchor_frame']} of {len(a['candidates'])} candidates: tracking starts there")
    print(f"stage images -> {args.out}/init/")
    return 0
