#!/usr/bin/env python
# Usage: see docs/real_capture.md (run with PYTHONPATH at the checkout).
"""Keypoint term's added cost per frame, interleaved and repeated (min of 7 rounds of 10 calls each):
the tracker's frame likelihood with silhouette vs silhouette+keypoints, 40 poses a call (a CMA-ES
generation), Pose2Sim capture at 320 px."""

import sys
import time

import numpy as np

from pipeline.body.loader import load_body
from pipeline.observe.keypoints import load_session_keypoints
from pipeline.observe.observations import ObservationConfig, Observer
from pipeline.track.run import open_session
from pipeline.track.tracker import TrackConfig, Tracker

session = open_session(sys.argv[1])
body = load_body(sys.argv[2])
kp = load_session_keypoints(session.root, session.cameras, session.n_frames)
obs = Observer(session, ObservationConfig(long_side=320))
X = body.initial_pose + np.random.default_rng(0).normal(0, 0.05, (40, body.initial_pose.size))
liks = {
    n: Tracker(obs, body, TrackConfig(likelihoods=n), fps=60, keypoints=kp).likelihood(0)
    for n in ("silhouette", "silhouette+keypoints")
}
for lik in liks.values():
    lik.set_layer(9)
    lik(X)
best = {n: np.inf for n in liks}
for _ in range(7):
    for n, lik in liks.items():
        t = time.perf_counter()
        for _ in range(10):
            lik(X)
        best[n] = min(best[n], (time.perf_counter() - t) / 10)
a, b = best["silhouette"], best["silhouette+keypoints"]
print(
    f"per call of 40 poses: silhouette {1000 * a:.1f} ms, silhouette+keypoints {1000 * b:.1f} ms, "
    f"added {100 * (b / a - 1):.1f} %"
)
