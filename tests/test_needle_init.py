"""`mocap init --body needle` end to end (issue 16): the data-driven body's stages for the needle body.

A MakeHuman performer (the small shape space) walks in front of four 200x150 cameras; the needle init
fits the pose on the capsule body, then the needles over the shape frames and the poses again on the
needle body (:func:`pipeline.track.init.fit_needle_body`). Before, the needles were fitted to one
frame's silhouettes subtracted at the fit's resolution (inflated at the edges) with the capsule's
pose held.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from pipeline.body import proxy as px
from pipeline.body import subject as subj
from pipeline.body.kinematics import joint_positions
from pipeline.body.loader import load_body
from pipeline.body.needle_fit import xor_per_view
from pipeline.demo import DEMO_CLIP
from pipeline.io.bvh import read_bvh
from pipeline.io.joints_csv import read_joints_csv
from pipeline.observe.observations import tracking_size
from pipeline.synth.cameras import RingRig
from pipeline.synth.session import SynthConfig, make_session
from pipeline.track.init import InitConfig, run_init
from pipeline.track.overlay import model_silhouettes

LONG_SIDE = 160
# measured on this session (2026-12-17): the old path (capsule pose held, needles on one inflated
# frame) 116.6 mm at init (hands 234-375 mm) and 0.279 of the true silhouettes' area in XOR; this
# path 88.3 mm and 0.238. At this budget the pose is a coin toss per seed (InitConfig.seed 0-2,
# 2026-12-18): main 8674a66 94.3 / 83.9 / 96.7 mm, the needles started from the population's body
# 107.1 / 64.5 / 94.6 (the hands 130-340 mm either way), so the bound sits between those and the old
# path's
POSE_BOUND_MM = 110.0
XOR_SHARE = 0.26
# a small budget: the stages and rounds all run, in a few seconds each
CONFIG = InitConfig(particles=20, layers=4, refine_evals=2000, refine_restarts=1, shape_frames=2,
                    shape_rounds=1, shape_evals=8, shape_pose_evals=0, shape_probe=0.0,
                    long_side=LONG_SIDE)  # fmt: skip


@pytest.fixture(scope="module")
def walk(tmp_path_factory, small_shape_space):
    root = tmp_path_factory.mktemp("needle_init")
    s = subj.make_subject(small_shape_space, {"height": 1.80, "weight": 80.0, "gender": 1.0})
    subj.save_subject(s, root / "performer")
    px.save_proxy(px.make_proxy(s), root / "performer")
    body, full = load_body(root / "performer"), load_body(root / "performer", mesh="full")
    config = SynthConfig(frames=12, start=20, rig=RingRig(size=(200, 150)), seed=4)
    return make_session(read_bvh(DEMO_CLIP), root / "walk", body=body, render_body=full, config=config)


def _true_masks(session, frame: int, cams) -> np.ndarray:
    out = []
    for cam in cams:
        m = cv2.imread(str(session / "gt" / "masks" / cam.name / f"{frame:06d}.png"), cv2.IMREAD_GRAYSCALE)
        out.append(cv2.resize(m, tracking_size(m.shape[::-1], LONG_SIDE), interpolation=cv2.INTER_AREA) > 127)
    return np.stack(out)


@pytest.mark.slow  # ~70 CPU-s (the old path ~20 s): three needle fits and a hierarchy per frame
def test_needle_init_fits_pose_and_needles_over_the_shape_frames(walk, tmp_path):
    from pipeline.observe.observations import ObservationConfig, Observer
    from pipeline.track.run import open_session

    summary = run_init(walk, tmp_path / "needle", body="needle", config=CONFIG)
    body = load_body(tmp_path / "needle")
    assert body.kind == "needle"
    fit = summary["needle_fit"]
    assert fit["frames"] == summary["shape_fit"]["frames"] and len(fit["frames"]) == 2
    assert [r["round"] for r in fit["rounds"]] == [0, 1]
    assert all(len(r["frames"]) == 2 for r in fit["rounds"])
    doc = json.loads((tmp_path / "needle" / "subject.json").read_text())
    assert len(doc["fit"]["stages"][-1]["xor_frames"]) == 2  # the last needle fit scored both frames
    # the pose of the fitted frame: within the bound the old path (capsule pose, one frame) missed
    gt = read_joints_csv(walk / "gt" / "joints.csv")
    j = joint_positions(body.initial_pose[None], body.skeleton)[0]
    err = [np.linalg.norm(j[body.skeleton.index(n)] - gt.positions[0, k]) for k, n in enumerate(gt.names)]
    assert 1000 * np.mean(err) < POSE_BOUND_MM, 1000 * np.mean(err)
    # the needle body covers the true silhouettes closely (the old one was fitted to inflated ones)
    cams = Observer(open_session(walk), ObservationConfig(long_side=LONG_SIDE)).cameras
    model = model_silhouettes(body.pose_vertices(body.initial_pose[None])[0], body.mesh.faces, cams)
    truth = _true_masks(walk, 0, cams)
    assert sum(xor_per_view(model, truth)) < XOR_SHARE * truth.sum()
