#!/usr/bin/env python
"""Seconds per batch of 200 poses x the session's views for each likelihood, on a real frame.

The poses are the true pose of frame 5 (``SESSION/gt/poses.npz``) perturbed by N(0, 0.03) on the
true subject (``SESSION/gt/subject``); each likelihood is built as the tracker builds it
(``Tracker.likelihood``, background subtraction) and timed at annealing layers 0 and 9, median of 3.
Unlike ``mocap bench likelihood`` (a synthetic capsule frame) this measures the session's own
silhouettes, pixel sets and body. Run once per checkout (PYTHONPATH) back to back and compare.

Usage: NUMBA_NUM_THREADS=1 PYTHONPATH=<checkout> python benchmarks/track/likelihood_cost.py SESSION \
           silhouette,silhouette+ciede2000,mi,silhouette+ciede2000+mi,compressive,compressive_single
"""

import sys
import time

import numpy as np

from pipeline.body.loader import load_body
from pipeline.observe.observations import ObservationConfig, Observer
from pipeline.track.run import open_session
from pipeline.track.tracker import TrackConfig, Tracker

sess = sys.argv[1]
names = sys.argv[2].split(",")
session = open_session(sess)
body = load_body(f"{sess}/gt/subject")
gt = np.load(f"{sess}/gt/poses.npz")
pose = gt["poses"][5]
rng = np.random.default_rng(0)
poses = pose[None] + rng.normal(0, 0.03, (200, pose.size))
for name in names:
    cfg = TrackConfig(likelihoods=name, silhouettes="background")
    observer = Observer(session, ObservationConfig(long_side=cfg.long_side, silhouettes=cfg.silhouettes))
    tracker = Tracker(observer, body, cfg, fps=session.fps)
    t0 = time.perf_counter()
    lik = tracker.likelihood(5)
    built = time.perf_counter() - t0
    for layer in (0, 9):
        lik.set_layer(layer)
        lik(poses[:10])  # compilation, caches
        ts = []
        for _ in range(3):
            a = time.perf_counter()
            e = lik(poses)
            ts.append(time.perf_counter() - a)
        print(f"{name:30s} build {built:.3f} s  layer {layer}: {np.median(ts):.3f} s / {len(poses)} poses"
              f"  E[0] = {e[0]:.4f}", flush=True)
