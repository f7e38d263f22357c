#!/usr/bin/env python
# Usage: PYTHONPATH=<checkout> python benchmarks/track/keypoints_table.py WORK... [--json PATH] > table.md
"""The README's keypoint table from the outputs of ``mocap bench track --work WORK`` (its
``WORK/out/<config>/<session>/report.json`` and ``joints.csv``; a later WORK overrides an earlier
one for the same configuration and session): MPJPE mean +- std (max) per session with the ratio to
the ``triangulate`` baseline, frames over 60 mm, the silhouettes used, and the MPJPE over the joints
a landmark stands on (without the hips / chest / neck centres the baseline composes)."""

import json
import sys
from pathlib import Path

import numpy as np

from pipeline.evaluate.metrics import mpjpe
from pipeline.io.joints_csv import read_joints_csv

COMPOSED = ("Hips", "Spine1", "Neck")  # joints the baseline builds from several landmarks' mean
BASELINE = "triangulate"
ORDER = (
    "triangulate",
    "triangulate_filtered",
    "cmaes_silhouette_keypoints",
    "cmaes_keypoints",
    "cmaes_silhouette",
)


def row(folder: Path) -> dict | None:
    rep = json.loads((folder / "report.json").read_text())
    ev = rep.get("evaluation")
    if not ev:
        return None
    per_frame = ev.get("per_frame_mm")
    if per_frame is None:  # a tracked run: its report keeps the summary only
        pred = read_joints_csv(folder / "joints.csv")
        gt = read_joints_csv(Path(rep["session"]) / "gt" / "joints.csv")
        per_frame = mpjpe(
            pred.positions, pred.frames, pred.names, gt.positions, gt.frames, gt.names
        ).per_frame_mm
    cams = rep.get("silhouettes", {}).get("cameras", {})
    return {"mean": ev["mpjpe_mean_mm"], "std": ev["mpjpe_std_mm"], "max": ev["mpjpe_max_mm"],
            "per_frame": np.asarray(per_frame), "per_joint": ev["per_joint_mean_mm"],
            "silhouettes": ",".join(sorted({c["source"] for c in cams.values()})) or "-"}  # fmt: skip


def load(works: list[str]) -> dict[str, dict[str, dict]]:
    runs: dict[str, dict[str, dict]] = {}
    for work in works:
        for rep in sorted(Path(work).glob("out/*/*/report.json")):
            r = row(rep.parent)
            if r is not None:
                runs.setdefault(rep.parent.parent.name, {})[rep.parent.name.split("_cycles")[0]] = r
    return dict(sorted(runs.items(), key=lambda kv: ORDER.index(kv[0]) if kv[0] in ORDER else len(ORDER)))


def main() -> None:
    args = sys.argv[1:]
    out = None
    if "--json" in args:
        k = args.index("--json")
        out, args = args[k + 1], args[:k] + args[k + 2 :]
    runs = load(args)
    if out:
        record: dict = {}
        for name, per in runs.items():
            for s, r in per.items():
                rec = {k: v for k, v in r.items() if k != "per_frame"}
                record.setdefault(name, {})[s] = {**rec, "per_frame_mm": r["per_frame"].tolist()}
        Path(out).write_text(json.dumps(record, indent=1) + "\n")
    sessions = sorted({s for per in runs.values() for s in per}, key=lambda s: (s.startswith("jumps"), s))
    base = runs.get(BASELINE, {})
    print("| configuration | " + " | ".join(sessions) + " | mean | frames > 60 mm | silhouettes |")
    print("|---" * (len(sessions) + 4) + "|")
    for name, per in runs.items():
        cells, means, over = [], [], 0
        for s in sessions:
            r = per.get(s)
            if r is None:
                cells.append("-")
                continue
            ratio = f"; x{r['mean'] / base[s]['mean']:.2f}" if name != BASELINE and s in base else ""
            cells.append(f"{r['mean']:.1f} +- {r['std']:.1f} ({r['max']:.1f}{ratio})")
            means.append(r["mean"])
            over += int(np.sum(r["per_frame"] > 60.0))
        sil = ",".join(sorted({r["silhouettes"] for r in per.values()}))
        print(f"| {name} | " + " | ".join(cells) + f" | {np.mean(means):.1f} | {over} | {sil} |")
    print()
    print("Over the 13 joints a landmark stands on (without " + ", ".join(COMPOSED) + "), mean mm:")
    print()
    print("| configuration | " + " | ".join(sessions) + " |")
    print("|---" * (len(sessions) + 1) + "|")
    for name, per in runs.items():
        cells = []
        for s in sessions:
            pj = (per.get(s) or {}).get("per_joint")
            cells.append("-" if not pj else f"{np.mean([v for j, v in pj.items() if j not in COMPOSED]):.1f}")
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
