#!/usr/bin/env python
# Usage: python benchmarks/track/likelihood_table.py RESULT.json... [--json MERGED.json] > table.md
"""The README's likelihood table (issue 16 item 2) from ``mocap bench track --json`` results: per
configuration MPJPE mean +- std (max) on each session, the mean over the sessions, the frames over
60 mm, the wall-clock seconds per frame and its ratio to ``cmaes_silhouette`` (the cheapest
configuration) of the same series. A later file overrides an earlier one for the same configuration.
``--json`` writes the merged records (per-frame errors included) to one file."""

import json
import sys
from pathlib import Path

import numpy as np

BASELINE = "cmaes_silhouette"
LABELS = {
    "silhouette": "relaxed silhouettes (6.1)",
    "lab": "+ L2 in CIELab (6.2.1)",
    "cie94": "+ CIE94 at sampled pixels (6.2)",
    "colour": "+ CIEDE2000 at sampled pixels (6.2)",
    "colour_mi": "+ CIEDE2000 + mutual information (6.3)",
    "gradual": "gradual sampling + CIEDE2000 (6.4)",
    "compressive": "+ compressive, multilevel (7.3.6)",
    "compressive1": "+ compressive, single level (7.3.4)",
}


def load(paths: list[str]) -> dict[str, dict]:
    configs: dict[str, dict] = {}
    for p in paths:
        for rec in json.loads(Path(p).read_text())["configs"]:
            configs[rec["config"]] = rec
    return configs


def main() -> None:
    args = sys.argv[1:]
    out = None
    if "--json" in args:
        k = args.index("--json")
        out, args = args[k + 1], args[:k] + args[k + 2 :]
    configs = load(args)
    if out:
        Path(out).write_text(json.dumps({"configs": list(configs.values())}, indent=1) + "\n")
    sessions = sorted({r["session"].split("_cycles")[0] for c in configs.values() for r in c["per_session"]},
                      key=lambda s: (s.startswith("jumps"), s))  # fmt: skip
    base = configs.get(BASELINE, {}).get("s_per_frame")
    print("| optimiser | likelihood | " + " | ".join(sessions)
          + " | mean | frames > 60 mm | s / frame | x silhouette |")  # fmt: skip
    print("|---" * (len(sessions) + 6) + "|")
    order = list(LABELS)

    def key(n: str) -> tuple:
        lik = n.split("_", 1)[1]
        return (not n.startswith("cmaes"), order.index(lik) if lik in order else len(order))

    for name in sorted(configs, key=key):
        rec = configs[name]
        opt, lik = name.split("_", 1)
        per = {r["session"].split("_cycles")[0]: r for r in rec["per_session"]}
        cells, means, over = [], [], 0
        for s in sessions:
            r = per.get(s)
            if r is None or r.get("mpjpe_mean_mm") is None:
                cells.append("-")
                continue
            cells.append(f"{r['mpjpe_mean_mm']:.1f} +- {r['mpjpe_std_mm']:.1f} ({r['mpjpe_max_mm']:.0f})")
            means.append(r["mpjpe_mean_mm"])
            over += int(np.sum(np.asarray(r.get("per_frame_mm") or []) > 60.0))
        mean = f"**{np.mean(means):.1f}**" if len(means) == len(sessions) else f"({np.mean(means):.1f})"
        spf = rec["s_per_frame"]
        ratio = f"{spf / base:.2f}" if base else "-"
        optimiser = {"cmaes": "CMA-ES (Alg. 8)", "cma": "CMA-Annealing (Alg. 9)", "apf": "APF (Alg. 5)"}[opt]
        print(f"| {optimiser} | {LABELS.get(lik, lik)} | " + " | ".join(cells)
              + f" | {mean} | {over} | {spf:.2f} | {ratio} |")  # fmt: skip


if __name__ == "__main__":
    main()
