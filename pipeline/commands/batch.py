"""``mocap batch MANIFEST [--address ADDR] [--workers N] [--resume]`` (issue #18)."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

INSTALL_HINT = "mocap batch needs Ray: pip install mocap-pipeline[batch]"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("manifest", type=Path, help="batch.toml: takes, performers, settings, output")
    parser.add_argument(
        "--address",
        help="join a running Ray cluster: auto, HOST:PORT or ray://HOST:10001 (default: an embedded runtime)",
    )
    parser.add_argument(
        "--workers", type=int, help="CPUs of the embedded runtime (default all); ignored with --address"
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="skip finished takes, continue the others from their checkpoints",
    )


def run(args: argparse.Namespace) -> int:
    from pipeline.batch.manifest import load_manifest
    from pipeline.batch.report import format_table
    from pipeline.core.errors import InputError

    if args.workers is not None and args.workers < 1:
        raise InputError(f"must be at least 1, got {args.workers}", field="--workers")
    manifest = load_manifest(args.manifest)  # refuse a bad manifest before any work
    try:
        import ray  # noqa: F401  (heavy and optional: only this command needs it)
    except ImportError:
        print(f"mocap batch: error: {INSTALL_HINT}", file=sys.stderr)
        return 2
    from pipeline.batch.graph import run_batch

    verbose = logging.getLogger().getEffectiveLevel() <= logging.DEBUG
    summary = run_batch(
        manifest, address=args.address, workers=args.workers, resume=args.resume, verbose=verbose
    )
    print(format_table(summary["takes"]))
    counts = ", ".join(f"{n} {status}" for status, n in summary["counts"].items())
    print(
        f"{len(summary['takes'])} takes ({counts}) in {summary['wall_s']:.0f} s -> "
        f"{manifest.output / 'batch_report.json'}"
    )
    return 1 if summary["counts"].get("failed") else 0
