#!/usr/bin/env python
# Usage: PYTHONPATH=<checkout> python benchmarks/track/widened_table.py BEFORE AFTER [--json PATH] > table.md
"""The README's widened-set table (issue 16 item 4) from two folders of ``mocap track`` outputs laid out
as ``mocap bench track`` writes them (``WORK/out/<config>/<session>/``): per session the MPJPE mean and
worst frame (as written, i.e. RTS-smoothed), the frames over 60 mm, the frames the tracker searched again
from turned headings and kept (``recovered`` in ``pose.npz``), seconds per frame, and the fitted standing
height of the subject the run used (``SUBJECT/init/summary.json``) against the true one. A session whose
before and after are the same folder (a link: no frame was searched again and kept, so the two runs are
the same poses bit for bit) is marked as one run."""

import argparse
import json
from pathlib import Path

import numpy as np

from pipeline.bench.track import _per_frame_mm


def rows(folder: Path) -> dict[str, dict]:
    out = {}
    for run in sorted(p for p in folder.iterdir() if (p / "report.json").is_file()):
        rep = json.loads((run / "report.json").read_text())
        per_frame = np.array(_per_frame_mm(run / "joints.csv", Path(rep["session"])))
        pose = np.load(run / "pose.npz")
        summary = json.loads((Path(rep["subject"]) / "init" / "summary.json").read_text())
        out[run.name] = {
            "folder": str(run.resolve()),
            "mean_mm": float(per_frame.mean()),
            "max_mm": float(per_frame.max()),
            "worst_frame": int(per_frame.argmax()),
            "over_60": int((per_frame > 60).sum()),
            "recovered_frames": [int(f) for f in pose["frames"][pose["recovered"]]]
            if "recovered" in pose
            else [],
            "s_per_frame": float(
                np.mean(json.loads((run / "timings.json").read_text())["per_frame_seconds"])
            ),
            "evals_per_frame": rep["totals"]["evaluations"] / max(rep["totals"]["frames"], 1),
            "anchor_frame": rep.get("anchor_frame"),
            "height_m": summary["standing_height_m"],
            "true_height_m": summary.get("true_height_m"),
            "per_frame_mm": [round(float(x), 1) for x in per_frame],
        }
    return out


parser = argparse.ArgumentParser()
parser.add_argument("before", type=Path)
parser.add_argument("after", type=Path)
parser.add_argument("--json")
args = parser.parse_args()
before, after = rows(args.before), rows(args.after)
print(
    "| session | before: MPJPE mm (worst frame) | > 60 mm | after: MPJPE mm (worst frame) | > 60 mm "
    "| recovered frames | s / frame before, after | fitted height (true) |"
)
print("|---|---|---|---|---|---|---|---|")
for name in before:
    b, a = before[name], after.get(name)
    short = name.split("_raster")[0]
    cells = [f"{b['mean_mm']:.1f} ({b['max_mm']:.0f} at {b['worst_frame']})", str(b["over_60"])]
    if a is not None and a["folder"] == b["folder"]:  # one run: no frame was searched again and kept
        cells += ["= before", "", "none kept", f"{b['s_per_frame']:.2f} (one run)"]
    elif a is None:
        cells += ["-", "-", "-", f"{b['s_per_frame']:.2f}, -"]
    else:
        rec = ", ".join(str(f) for f in a["recovered_frames"]) or "none"
        cells += [f"**{a['mean_mm']:.1f}** ({a['max_mm']:.0f} at {a['worst_frame']})", str(a["over_60"]), rec,
                  f"{b['s_per_frame']:.2f}, {a['s_per_frame']:.2f}"]  # fmt: skip
    print(f"| {short} | " + " | ".join(cells) + f" | {b['height_m']:.3f} ({b['true_height_m']:.3f}) |")
common = [n for n in before if n in after]
if common:
    mb = np.mean([before[n]["mean_mm"] for n in common])
    ma = np.mean([after[n]["mean_mm"] for n in common])
    ob = sum(before[n]["over_60"] for n in common)
    oa = sum(after[n]["over_60"] for n in common)
    print(f"| **mean** ({len(common)} sessions) | **{mb:.1f}** | {ob} | **{ma:.1f}** | {oa} | | | |")
if args.json:
    Path(args.json).write_text(json.dumps({"before": before, "after": after}, indent=1))
