"""``mocap track SESSION --subject SUBJECT --out OUT`` (issue #7)."""

from __future__ import annotations

import argparse
from pathlib import Path

from pipeline.observe import SILHOUETTE_SOURCES
from pipeline.optimise import METHODS, TRACKER_METHODS
from pipeline.track import DIRECTIONS, SMOOTHING


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("session", type=Path, help="SESSION folder (calibration + frames or videos)")
    parser.add_argument(
        "--subject", type=Path, required=True, help="SUBJECT folder (mocap init / subject make)"
    )
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument(
        "--particles", type=int, default=200,
        help="particles per layer (default 200); evaluations per frame = particles x layers",
    )  # fmt: skip
    parser.add_argument("--layers", type=int, default=10, help="annealing layers per frame (default 10)")
    parser.add_argument(
        "--likelihood",
        default="silhouette",
        help="silhouette|xor|colour|ciede2000|cie94|mi|gradual|compressive|compressive_single|keypoints, "
        "combinable with + (default silhouette; keypoints needs SESSION/keypoints/ from mocap segment)",
    )
    parser.add_argument(
        "--no-reinit", action="store_true",
        help="never restart a lost frame from the landmark seed (with SESSION/keypoints/ it does by default)",
    )  # fmt: skip
    parser.add_argument(
        "--no-recover", action="store_true",
        help="never search a drifting frame again from turned headings (default: it does, without landmarks)",
    )  # fmt: skip
    add_limb_arguments(parser)
    parser.add_argument(
        "--optimiser",
        choices=TRACKER_METHODS,
        default="cmaes",
        help="; ".join(f"{name}: {METHODS[name].description}" for name in TRACKER_METHODS)
        + " (default cmaes)",
    )
    parser.add_argument(
        "--popsize", type=int, default=40, help="CMA-ES population per generation (default 40)"
    )
    parser.add_argument("--temporal", choices=["random_walk", "constant_velocity"], default="random_walk")
    parser.add_argument(
        "--perturbation",
        choices=["additive", "tangent"],
        default="additive",
        help="angle noise added to Euler angles, or 3-DOF joints turned in the tangent space",
    )
    parser.add_argument("--noise", type=float, default=1.0, help="scale of the random-walk noise (default 1)")
    parser.add_argument(
        "--resolution", type=int, default=320, help="longer image side for tracking (default 320)"
    )
    parser.add_argument(
        "--silhouettes", choices=SILHOUETTE_SOURCES, default="auto",
        help="auto: each camera's SESSION/masks where present, else its clean plate, else the temporal "
        "median; masks: masks only; background: background subtraction only (default auto)",
    )  # fmt: skip
    parser.add_argument("--frames", default=":", help="A:B frame range, 0-based, B exclusive (default all)")
    parser.add_argument(
        "--direction", choices=DIRECTIONS, default="auto",
        help="forward: from the first frame; both: forwards and backwards from the subject's anchor frame "
        "(mocap init --anchor); auto: both when the anchor is inside --frames after its first (default auto)",
    )  # fmt: skip
    parser.add_argument(
        "--smooth", choices=SMOOTHING, default="rts",
        help="rts: smooth the tracked poses, each frame weighted by its particle spread; none (default rts)",
    )  # fmt: skip
    parser.add_argument("--calibration", type=Path, help="calibration file if not SESSION/calibration.toml")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.npz")
    parser.add_argument("--overlay", action="store_true", help="write contour overlays and an energy plot")


def add_limb_arguments(parser: argparse.ArgumentParser) -> None:
    """``--limb-search`` and ``--limb-every`` (TrackConfig.limb_search, limb_every), shared with the bench."""
    parser.add_argument(
        "--limb-search", default=None, metavar="LIMBS",
        help="limbs searched again from a grid over their joint limits while tracking, comma-separated "
        "from l_shoulder,r_shoulder,l_hip,r_hip, or none (default l_shoulder,r_shoulder: the arms)",
    )  # fmt: skip
    parser.add_argument("--limb-every", type=int, default=None, metavar="N",
                        help="search the limbs on every N-th frame (default 2)")  # fmt: skip


def limb_settings(args: argparse.Namespace) -> dict:
    """TrackConfig keywords of the limb options that were given (the defaults otherwise)."""
    out: dict = {}
    if getattr(args, "limb_search", None) is not None:
        text = args.limb_search.strip()
        names = tuple(j.strip() for j in text.split(",") if j.strip())
        out["limb_search"] = () if text.lower() == "none" else names
    if getattr(args, "limb_every", None) is not None:
        out["limb_every"] = args.limb_every
    return out


def config_from_args(args: argparse.Namespace):
    from pipeline.track.tracker import TrackConfig

    return TrackConfig(
        particles=args.particles,
        layers=args.layers,
        likelihoods=args.likelihood,
        optimiser=args.optimiser,
        popsize=args.popsize,
        temporal=args.temporal,
        noise_scale=args.noise,
        perturbation=args.perturbation,
        long_side=args.resolution,
        seed=args.seed,
        reinit=not args.no_reinit,
        recover=not args.no_recover,
        silhouettes=args.silhouettes,
        **limb_settings(args),
    )


def track_from_args(args: argparse.Namespace, progress=None, *, resume: bool | None = None) -> dict:
    """``track_session`` with the parsed options (also used by ``mocap batch``); returns the report."""
    from pipeline.track.run import track_session

    config = config_from_args(args)  # refuse bad settings before opening anything
    return track_session(
        args.session,
        args.subject,
        args.out,
        config,
        frames=args.frames,
        resume=args.resume if resume is None else resume,
        overlay=args.overlay,
        calibration=args.calibration,
        progress=progress,
        direction=args.direction,
        smooth=args.smooth,
    )


def run(args: argparse.Namespace) -> int:
    from pipeline.core.progress import ProgressBar

    report = track_from_args(args, ProgressBar("track", unit="frames"))
    t = report["totals"]
    how = f"both ways from frame {report['anchor_frame']}" if report["direction"] == "both" else "forwards"
    how += ", smoothed" if report["smoothing"] == "rts" else ""
    spf = t["seconds_per_frame"]
    print(f"tracked {t['frames']} frames ({how}), {spf:.2f} s per frame -> {args.out}/motion.bvh")
    kp = report.get("keypoints")
    if kp and kp["median_px"] is not None:
        line = f"keypoints: model landmarks a median {kp['median_px']:.1f} px from the detected ones"
        if kp["reinitialised_frames"]:
            line += f"; re-initialised frames {kp['reinitialised_frames']}"
        print(line)
    if "silhouette_iou" in report:
        print(f"silhouette IoU (model vs foreground) {report['silhouette_iou']['mean']:.3f}")
    ev = report.get("evaluation")
    if ev:
        mean, std, worst = ev["mpjpe_mean_mm"], ev["mpjpe_std_mm"], ev["mpjpe_max_mm"]
        line = f"MPJPE {mean:.1f} +- {std:.1f} mm (max {worst:.1f} mm)"
        raw = report.get("evaluation_unsmoothed")
        if raw:
            line += f"; before smoothing {raw['mpjpe_mean_mm']:.1f} mm (max {raw['mpjpe_max_mm']:.1f} mm)"
        print(line)
    return 0
