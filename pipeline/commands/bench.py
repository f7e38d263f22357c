"""``mocap bench NAME [--json PATH]``: NAME one of :data:`BENCHES` (``pipeline/bench/<name>.py``)."""

from __future__ import annotations

import argparse
import importlib
import json
import sys

from pipeline.core.atomic import atomic_write

BENCHES = ("io", "body", "optimisers", "render", "likelihood", "sessions", "silhouettes", "track", "needle",
           "real")  # fmt: skip


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="bench", required=True, metavar="NAME")
    for name in BENCHES:
        p = sub.add_parser(name, help=f"{name} benchmark")
        p.add_argument("--json", metavar="PATH", help="write the results as JSON")
        try:
            module = importlib.import_module(f"pipeline.bench.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"pipeline.bench.{name}":
                raise
            continue
        module.add_arguments(p)


def run(args: argparse.Namespace) -> int:
    try:
        module = importlib.import_module(f"pipeline.bench.{args.bench}")
    except ModuleNotFoundError as exc:
        if exc.name != f"pipeline.bench.{args.bench}":
            raise
        print(f"mocap bench {args.bench}: not available in this version", file=sys.stderr)
        return 2
    result = module.run(args)
    if args.json:
        with atomic_write(args.json) as fh:
            json.dump(result, fh, indent=2)
            fh.write("\n")
    return 0
