"""``mocap evaluate OUT --gt SESSION/gt/joints.csv [--plot] [--json PATH]`` (DESIGN.md section 9)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pipeline.core.errors import MissingInputError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out", type=Path, help="a tracking OUT folder (its joints.csv) or a joints.csv file")
    parser.add_argument("--gt", type=Path, required=True, help="ground-truth joints.csv")
    parser.add_argument(
        "--plot",
        nargs="?",
        const=True,
        default=None,
        metavar="PNG",
        help="write an error-per-frame plot (default OUT/mpjpe.png)",
    )
    parser.add_argument("--json", type=Path, help="write the figures as JSON")


def run(args: argparse.Namespace) -> int:
    from pipeline.core.atomic import atomic_write
    from pipeline.evaluate.metrics import format_table, mpjpe
    from pipeline.io.joints_csv import read_joints_csv

    pred_path = args.out / "joints.csv" if args.out.is_dir() else args.out
    if not pred_path.is_file():
        raise MissingInputError("no joints.csv to evaluate (run `mocap track` first)", path=pred_path)
    pred = read_joints_csv(pred_path)
    gt = read_joints_csv(args.gt)
    result = mpjpe(pred.positions, pred.frames, pred.names, gt.positions, gt.frames, gt.names)
    print(format_table(result))
    if args.json:
        with atomic_write(args.json) as fh:
            json.dump(result.to_dict(), fh, indent=1)
    if args.plot:
        from pipeline.evaluate.plots import plot_mpjpe

        png = Path(args.plot) if isinstance(args.plot, str) else pred_path.parent / "mpjpe.png"
        plot_mpjpe(result, png)
        print(f"plot -> {png}")
    return 0
