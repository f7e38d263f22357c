#!/usr/bin/env python
"""Seconds per frame of the tracker at 200 x 10 x 4 views, 320 px, CMA-ES, per likelihood, from the
session's true subject: one warm-up frame (compilation, first-frame set-up), then frames 1-3. Run once
per checkout (PYTHONPATH) on the same machine back to back and compare the ratios. Besides the wall
clock it records the process CPU time per frame (all threads), which a loaded machine disturbs less.

Usage: speed_bench.py SESSION OUT.json [--no-recover] [--no-limbs] [--frames N] LIKELIHOOD [LIKELIHOOD ...]

``--frames N``: time frames 1..N (default 3); the limb search runs on every second frame, so an even
N weighs it as a long run does.

``--no-recover``: no drift search (``TrackConfig.recover``), so that every frame costs its 2000
evaluations and the seconds compare the likelihoods alone (a tree whose drift test fires on every
frame, as the MI energy of eq. 6.3.2 as printed made it, would otherwise pay 5x the evaluations).
``--no-limbs``: no limb search (``TrackConfig.limb_search=()``, the tracker without the arms'
grid; only for trees that have it): with and without it in the same tree gives its cost.
The script is the same for both trees: run this copy with PYTHONPATH at each checkout.
"""

import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

from pipeline.track.run import track_session
from pipeline.track.tracker import TrackConfig

session, out = sys.argv[1], sys.argv[2]
args = sys.argv[3:]
n_frames = 3
if "--frames" in args:
    k = args.index("--frames")
    n_frames = int(args[k + 1])
    del args[k : k + 2]
names = [a for a in args if a not in ("--no-recover", "--no-limbs")]
recover = "--no-recover" not in sys.argv[3:]
limbs = {"limb_search": ()} if "--no-limbs" in sys.argv[3:] else {}
subject = str(Path(session) / "gt" / "subject")
results = {}
with tempfile.TemporaryDirectory() as tmp:
    for lik in names:
        cfg = TrackConfig(particles=200, layers=10, likelihoods=lik, optimiser="cmaes", long_side=320, seed=0,
                          recover=recover, **limbs)
        warm, run = Path(tmp) / "warm", Path(tmp) / "run"
        for folder in (warm, run):
            shutil.rmtree(folder, ignore_errors=True)
        track_session(session, subject, warm, cfg, frames="0:1")
        cpu = time.process_time()
        rep = track_session(session, subject, run, cfg, frames=f"1:{1 + n_frames}")
        results[lik] = {"s_per_frame": rep["totals"]["seconds_per_frame"],
                        "cpu_s_per_frame": (time.process_time() - cpu) / n_frames,
                        "mpjpe_mm": rep["evaluation"]["mpjpe_mean_mm"]}  # fmt: skip
        print(lik, results[lik], flush=True)
Path(out).write_text(json.dumps(results, indent=1), encoding="utf-8")
