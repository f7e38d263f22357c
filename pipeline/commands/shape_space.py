"""``mocap shape-space build``: generate MakeHuman bodies in Blender and fit the PCA shape space.

The Blender part is a Blender job (:mod:`pipeline.core.blender_job`: ``python -m
blender_addon.builders.shape_set``, bpy as a module), so ``pipeline`` itself never imports bpy. The
result is cached in ``$MOCAP_CACHE/shape_space.npz`` and rebuilt only when asked (``--force`` or a new
``--out``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pipeline.body import assets
from pipeline.body import shape_space as ss
from pipeline.core.blender_job import run_job
from pipeline.core.errors import InputError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("action", choices=["build", "info"], help="build the shape space / print its report")
    parser.add_argument("--grid", type=int, default=3, help="levels per property (3 -> 6561 bodies)")
    parser.add_argument("--subset", type=int, default=None, help="random subset of that many grid bodies")
    parser.add_argument("--seed", type=int, default=0, help="seed of the subset and the held-out split")
    parser.add_argument("--components", type=int, default=25, help="principal components kept")
    parser.add_argument("--out", type=Path, default=None, help="default: $MOCAP_CACHE/shape_space.npz")
    parser.add_argument("--force", action="store_true", help="rebuild even if the output exists")


def run(args: argparse.Namespace) -> int:
    out = args.out if args.out is not None else ss.default_path()
    if args.action == "info":
        space = ss.load(out)
        print(json.dumps({k: v for k, v in space.info.items() if k != "targets"}, indent=1))
        return 0
    if args.grid < 1 or args.components < 1:
        raise InputError("must be at least 1", field="--grid/--components")
    assets.verify_assets(full=False)  # says to run `mocap assets fetch` if needed
    if out.is_file() and not args.force:
        print(f"shape space already built: {out} (use --force to rebuild)")
        return 0
    run_job(ss.build_job(out, args.grid, args.subset, args.seed, args.components))
    space = ss.load(out)
    info = space.info
    print(
        f"{info['bodies']} bodies, {space.n_components} components explain "
        f"{100 * info['variance_explained']:.3f} % of the variance; held-out mean vertex error "
        f"{info['heldout_mean_vertex_error_mm']:.2f} mm; built in {info['build_seconds']:.1f} s -> {out}"
    )
    return 0
