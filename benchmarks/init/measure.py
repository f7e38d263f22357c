"""`mocap init` on sessions with a known subject: fitted standing height against the truth, and time.

    PYTHONPATH=TREE python benchmarks/init/measure.py --label NAME --json OUT.json --work DIR \
        SESSION [SESSION ...] [-- mocap init options]

Runs ``run_init`` (the code of whichever tree PYTHONPATH names, so the same script measures the
baseline and the change) on every SESSION into ``DIR/<label>/<session name>``, and appends one record
per session to OUT.json: truth (``SESSION/gt/subject.json``), fitted height and error, start height,
shape frames, wall and CPU seconds (``time.process_time``: all threads of this process, so less
sensitive to the shared machine's load than the wall clock). A SUBJECT already there is re-used
(its record read back), so an interrupted series resumes.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    extra: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1 :]
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sessions", nargs="+", type=Path)
    ap.add_argument("--label", required=True)
    ap.add_argument("--json", type=Path, required=True)
    ap.add_argument("--work", type=Path, required=True)
    args = ap.parse_args(argv)

    from pipeline.commands import init as init_command
    from pipeline.track.init import run_init

    parser = argparse.ArgumentParser()
    init_command.add_arguments(parser)
    tree = Path(init_command.__file__).resolve().parents[2]
    rev = subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"], capture_output=True,
                         text=True).stdout.strip()  # fmt: skip
    if not rev and (tree / "REV").is_file():  # a snapshot of a commit (git archive) with its REV
        rev = (tree / "REV").read_text().strip()
    records = json.loads(args.json.read_text()) if args.json.is_file() else []
    for session in args.sessions:
        out = args.work / args.label / session.name
        opts = parser.parse_args([str(session), "--out", str(out), *extra])
        config = init_command.config_from_args(opts)
        done = out / "init" / "record.json"
        if done.is_file():
            rec = json.loads(done.read_text())
        else:
            if out.exists():
                shutil.rmtree(out)
            w0, c0 = time.perf_counter(), time.process_time()
            summary = run_init(session, out, frame=opts.frame, body=opts.body, config=config,
                               shape_space=opts.shape_space)  # fmt: skip
            wall, cpu = time.perf_counter() - w0, time.process_time() - c0
            fit = summary.get("shape_fit") or {}
            truth = summary.get("true_height_m")
            rec = {
                "label": args.label,
                "tree": str(tree),
                "rev": rev,
                "session": session.name,
                "options": extra,
                "true_height_m": truth,
                "height_m": summary["standing_height_m"],
                "error_mm": None if truth is None else 1000.0 * (summary["standing_height_m"] - truth),
                "features": summary["features"],
                "start_height_m": fit.get("start_height_m"),
                "frames": fit.get("frames"),
                "rounds": [
                    {k: r[k] for k in ("round", "energy_before", "energy_shape", "energy", "features")}
                    for r in fit.get("rounds", [])
                ],
                "wall_s": wall,
                "cpu_s": cpu,
            }
            done.write_text(json.dumps(rec, indent=1))
        records = [r for r in records if not (r["label"] == rec["label"] and r["session"] == rec["session"])]
        records.append(rec)
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(records, indent=1))
        err = "-" if rec["error_mm"] is None else f"{rec['error_mm']:+.1f} mm"
        line = f"{args.label:14s} {session.name:34s} height {rec['height_m']:.3f}"
        line += f" (true {rec['true_height_m']}) {err}  wall {rec['wall_s']:.0f} s cpu {rec['cpu_s']:.0f} s"
        print(f"{line} frames {rec['frames']}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
