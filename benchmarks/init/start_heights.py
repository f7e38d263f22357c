"""The start height of `mocap init` on sessions with a known subject: the former start (median of the
apparent heights over the first 60 frames + 5 cm) against quantiles of the apparent heights over the
take (:func:`pipeline.track.shape_fit.start_height`), as the init surveys them.

    PYTHONPATH=. python benchmarks/init/start_heights.py SESSION [SESSION ...] [--json OUT.json]

Per session: the true standing height (``SESSION/gt/subject.json``) and each start's error in metres.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from pipeline.observe.observations import ObservationConfig, Observer
from pipeline.track.run import open_session
from pipeline.track.shape_fit import START_QUANTILE, candidate_frames, start_height, survey, usable_frames

FORMER_OFFSET = 0.05  # the former HEIGHT_OFFSET
FORMER_FRAMES = 60  # ... read over the first 60 frames, every 3rd


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sessions", nargs="+", type=Path)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--resolution", type=int, default=240)
    args = ap.parse_args()
    rows = []
    for path in args.sessions:
        session = open_session(path)
        observer = Observer(session, ObservationConfig(long_side=args.resolution))
        truth = json.loads((path / "gt" / "subject.json").read_text())["measured_height_m"]
        take = survey(observer, candidate_frames(usable_frames(observer), 0))
        first = survey(observer, range(0, min(session.n_frames, FORMER_FRAMES), 3))
        h = take.heights[np.isfinite(take.heights)]
        row = {
            "session": path.name,
            "true_height_m": truth,
            "former": float(np.median(first.heights[np.isfinite(first.heights)])) + FORMER_OFFSET - truth,
            "median": float(np.median(h)) - truth,
            "q75": float(np.quantile(h, 0.75)) - truth,
            "start": start_height(take.heights) - truth,
            "max": float(np.max(h)) - truth,
        }
        rows.append(row)
        line = f"{path.name:34s} true {truth:.3f}  former {row['former']:+.3f}  median {row['median']:+.3f}"
        line += f"  q75 {row['q75']:+.3f}  q{START_QUANTILE:.2f} (start) {row['start']:+.3f}"
        line += f"  max {row['max']:+.3f}"
        print(line, flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
