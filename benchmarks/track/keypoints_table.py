#!/usr/bin/env python
# Usage: python benchmarks/track/keypoints_table.py RESULTS.json... > table.md
"""The README's keypoint table from ``mocap bench track --json`` files (one or several, merged by
configuration and session): MPJPE mean +- std (max) per session, frames over 60 mm, the ratio to the
``triangulate`` baseline, and the MPJPE over the joints a landmark stands on (no hips / chest / neck
centre), for every configuration."""

import json
import sys

import numpy as np

COMPOSED = ("Hips", "Spine1", "Neck")  # joints the baseline builds from several landmarks' mean
BASELINE = "triangulate"


def load(paths: list[str]) -> dict[str, dict[str, dict]]:
    runs: dict[str, dict[str, dict]] = {}
    for p in paths:
        with open(p) as fh:
            for rec in json.load(fh)["configs"]:
                for row in rec["per_session"]:
                    runs.setdefault(rec["config"], {})[row["session"].split("_cycles")[0]] = row
    return runs


def main() -> None:
    runs = load(sys.argv[1:])
    sessions = list(next(iter(runs.values())))
    base = runs.get(BASELINE, {})
    print("| configuration | " + " | ".join(sessions) + " | mean | frames > 60 mm |")
    print("|---" * (len(sessions) + 3) + "|")
    for name, per in runs.items():
        cells, over, means = [], 0, []
        for s in sessions:
            r = per.get(s)
            if r is None or r["mpjpe_mean_mm"] is None:
                cells.append("-")
                continue
            ratio = ""
            if name != BASELINE and s in base:
                ratio = f"; x{r['mpjpe_mean_mm'] / base[s]['mpjpe_mean_mm']:.2f}"
            mean, std, top = r["mpjpe_mean_mm"], r["mpjpe_std_mm"], r["mpjpe_max_mm"]
            cells.append(f"{mean:.1f} +- {std:.1f} ({top:.1f}{ratio})")
            means.append(r["mpjpe_mean_mm"])
            if r.get("per_frame_mm"):
                over += int(np.sum(np.asarray(r["per_frame_mm"]) > 60.0))
        print(f"| {name} | " + " | ".join(cells) + f" | {np.mean(means):.1f} | {over} |")
    print()
    print("Over the 13 joints a landmark stands on (without " + ", ".join(COMPOSED) + "), mean mm:")
    print()
    print("| configuration | " + " | ".join(sessions) + " |")
    print("|---" * (len(sessions) + 1) + "|")
    for name, per in runs.items():
        cells = []
        for s in sessions:
            pj = (per.get(s) or {}).get("per_joint_mean_mm")
            cells.append("-" if not pj else f"{np.mean([v for j, v in pj.items() if j not in COMPOSED]):.1f}")
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
