"""Rest skeletons of the needle body against a MakeHuman ground-truth subject (relative to Hips).

For each ground-truth SUBJECT folder: its measured standing height, then per joint the distance
(mm, relative to the Hips joint) from the truth of (a) the template ``assets/skeleton.toml`` scaled
to the height (the capsule / needle body before), (b) MakeHuman's skeleton for the height
(:mod:`pipeline.body.proportions`, the needle body now), and with ``--needle SUBJECT`` (c) a fitted
needle subject's rest skeleton. Usage::

    python benchmarks/track/needle_rest_skeleton.py GT_SUBJECT [GT_SUBJECT ...] [--needle NEEDLE_SUBJECT]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from pipeline.body.loader import capsule_subject, load_body
from pipeline.body.proportions import load_height_proportions
from pipeline.body.skeleton import load_skeleton


def _relative(sk) -> np.ndarray:
    return sk.rest_positions - sk.rest_positions[sk.index("Hips")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("truth", nargs="+", type=Path, help="ground-truth MakeHuman SUBJECT folders")
    ap.add_argument("--needle", type=Path, help="a fitted needle SUBJECT (compared with the first truth)")
    args = ap.parse_args()
    sk0 = load_skeleton()
    hp = load_height_proportions()
    evaluation = [sk0.joint_names[j] if not isinstance(j, str) else j for j in sk0.evaluation_joints]
    for k, folder in enumerate(args.truth):
        truth = load_body(folder).skeleton
        height = float(json.loads((folder / "subject.json").read_text())["measured"]["height"])
        rows = {"template": capsule_subject(sk0, height=height).skeleton}
        if hp is not None:
            rows["makehuman"] = hp.skeleton(height, sk0)
        if args.needle is not None and k == 0:
            rows["needle"] = load_body(args.needle).skeleton
        print(f"\n{folder}: standing height {height:.3f} m; |joint - truth| relative to Hips, mm; "
              f"dz (+ up) in brackets")  # fmt: skip
        print(f"  {'joint':14s}" + "".join(f"{n:>18s}" for n in rows))
        means = dict.fromkeys(rows, 0.0)
        for name in evaluation:
            cells = []
            for label, sk in rows.items():
                d = _relative(sk)[sk.index(name)] - _relative(truth)[truth.index(name)]
                means[label] += 1000 * np.linalg.norm(d) / len(evaluation)
                cells.append(f"{1000 * np.linalg.norm(d):10.0f} ({1000 * d[2]:4.0f})")
            print(f"  {name:14s}" + "".join(f"{c:>18s}" for c in cells))
        print(f"  {'mean (16)':14s}" + "".join(f"{m:18.1f}" for m in means.values()))


if __name__ == "__main__":
    main()
