#!/usr/bin/env python
# Usage: PYTHONPATH=<checkout> python benchmarks/track/likelihood_table.py RESULT.json|RUN.log... \
#            [--work WORK] [--json MERGED.json] > table.md
"""The README's likelihood table (issue 16 item 2) from ``mocap bench track --json`` results: per
configuration MPJPE mean +- std (max) on each session, the mean over the sessions, the frames over
60 mm, the evaluations per frame (the budget plus the drift searches: the cost that a shared,
loaded machine does not disturb), the wall-clock seconds per frame and its ratio to
``cmaes_silhouette`` (the cheapest configuration) of the same series. A later file overrides an
earlier one for the same configuration.

A run stopped before its end wrote no JSON: give its printed log instead (``RUN.log``, the rows
``mocap bench track`` prints per session) and ``--work`` (its ``--work``), whose
``out/<config>/<session>/joints.csv`` give the per-frame errors. ``--json`` writes the merged
records (per-frame errors included) to one file."""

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


def from_log(path: Path, work: Path | None) -> list[dict]:
    """Records from the rows of a ``mocap bench track`` log (config, session, mean +- std, max, s/frame)."""
    from pipeline.bench.track import CONFIGS, _per_frame_mm

    per: dict[str, list[dict]] = {}
    for line in path.read_text().splitlines():
        f = line.split()
        if len(f) < 8 or f[0] not in CONFIGS or f[3] != "+-":
            continue
        row = {"session": f[1], "mpjpe_mean_mm": float(f[2]), "mpjpe_std_mm": float(f[4]),
               "mpjpe_max_mm": float(f[5]), "s_per_frame": float(f[6])}  # fmt: skip
        if len(f) > 7 and f[7].isdigit():
            row["evals_per_frame"] = int(f[7])
        out = work / "out" / f[0] / f[1] if work is not None else None
        if out is not None and (out / "report.json").is_file():
            session = Path(json.loads((out / "report.json").read_text())["session"])
            row["per_frame_mm"] = _per_frame_mm(out / "joints.csv", session)
        per.setdefault(f[0], []).append(row)
    return [{"config": name, "per_session": rows, "from_log": str(path),
             "s_per_frame": float(np.mean([r["s_per_frame"] for r in rows]))}
            for name, rows in per.items()]  # fmt: skip


def load(paths: list[str], work: Path | None = None) -> dict[str, dict]:
    configs: dict[str, dict] = {}
    for p in paths:
        recs = from_log(Path(p), work) if p.endswith(".log") else json.loads(Path(p).read_text())["configs"]
        for rec in recs:
            if rec["config"] in configs:  # one configuration run as several processes: sessions joined
                prev = configs[rec["config"]]
                seen = {q["session"] for q in prev["per_session"]}
                rows = prev["per_session"] + [r for r in rec["per_session"] if r["session"] not in seen]
                rec = {**prev, "per_session": rows}
                rec["s_per_frame"] = float(np.mean([r["s_per_frame"] for r in rows if "s_per_frame" in r]))
            configs[rec["config"]] = rec
    return configs


def main() -> None:
    args = sys.argv[1:]
    out = work = None
    if "--json" in args:
        k = args.index("--json")
        out, args = args[k + 1], args[:k] + args[k + 2 :]
    if "--work" in args:
        k = args.index("--work")
        work, args = Path(args[k + 1]), args[:k] + args[k + 2 :]
    configs = load(args, work)
    if out:
        Path(out).write_text(json.dumps({"configs": list(configs.values())}, indent=1) + "\n")
    sessions = sorted({r["session"].split("_cycles")[0] for c in configs.values() for r in c["per_session"]},
                      key=lambda s: (s.startswith("jumps"), s))  # fmt: skip
    base = configs.get(BASELINE, {}).get("s_per_frame")
    print("| optimiser | likelihood | " + " | ".join(sessions)
          + " | mean | frames > 60 mm | evals / frame | s / frame | x silhouette |")  # fmt: skip
    print("|---" * (len(sessions) + 7) + "|")
    order = list(LABELS)

    def key(n: str) -> tuple:
        lik = n.split("_", 1)[1]
        return (not n.startswith("cmaes"), order.index(lik) if lik in order else len(order))

    for name in sorted(configs, key=key):
        rec = configs[name]
        opt, lik = name.split("_", 1)
        per = {r["session"].split("_cycles")[0]: r for r in rec["per_session"]}
        cells, means, over, evals = [], [], 0, []
        for s in sessions:
            r = per.get(s)
            if r is None or r.get("mpjpe_mean_mm") is None:
                cells.append("-")
                continue
            cells.append(f"{r['mpjpe_mean_mm']:.1f} +- {r['mpjpe_std_mm']:.1f} ({r['mpjpe_max_mm']:.0f})")
            means.append(r["mpjpe_mean_mm"])
            if r.get("evals_per_frame"):
                evals.append(r["evals_per_frame"])
            over += int(np.sum(np.asarray(r.get("per_frame_mm") or []) > 60.0))
        mean = f"**{np.mean(means):.1f}**" if len(means) == len(sessions) else f"({np.mean(means):.1f})"
        spf = rec["s_per_frame"]
        ratio = f"{spf / base:.2f}" if base else "-"
        optimiser = {"cmaes": "CMA-ES (Alg. 8)", "cma": "CMA-Annealing (Alg. 9)", "apf": "APF (Alg. 5)"}[opt]
        ev = f"{np.mean(evals):.0f}" if evals else "-"
        print(f"| {optimiser} | {LABELS.get(lik, lik)} | " + " | ".join(cells)
              + f" | {mean} | {over} | {ev} | {spf:.2f} | {ratio} |")  # fmt: skip


if __name__ == "__main__":
    main()
