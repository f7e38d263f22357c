"""Tracking forwards and backwards from an anchor frame, and smoothing the stitched record."""

from dataclasses import replace

import numpy as np
import pytest

from pipeline.body.kinematics import joint_positions
from pipeline.body.loader import load_body
from pipeline.core.errors import InputError
from pipeline.demo import DEMO_CLIP
from pipeline.evaluate.metrics import mpjpe
from pipeline.io.bvh import read_bvh
from pipeline.io.joints_csv import read_joints_csv
from pipeline.observe.observations import ObservationConfig, Observer
from pipeline.synth.cameras import RingRig
from pipeline.synth.session import SynthConfig, make_session
from pipeline.track.bidirectional import smooth_record, track_both_ways
from pipeline.track.run import open_session
from pipeline.track.tracker import TrackConfig, Tracker

SMALL = TrackConfig(particles=40, layers=5, long_side=200, seed=1)


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    out = tmp_path_factory.mktemp("both_ways") / "walk"
    path = make_session(read_bvh(DEMO_CLIP), out, config=SynthConfig(frames=4, start=20,
                        rig=RingRig(size=(200, 150)), seed=2))  # fmt: skip
    gt = np.load(path / "gt" / "poses.npz")
    body = load_body(path / "gt" / "subject")
    body = replace(body, initial_pose=gt["poses"][list(gt["frames"]).index(2)])  # initialised at frame 2
    session = open_session(path)
    tracker = Tracker(Observer(session, ObservationConfig(long_side=200)), body, SMALL, fps=session.fps)
    return path, body, tracker


def test_both_ways_is_a_forward_and_a_backward_run_stitched_at_the_anchor(setup):
    path, body, tracker = setup
    rec = track_both_ways(tracker, [3, 0, 1, 2], anchor=2)
    assert rec.frames == [0, 1, 2, 3]
    fwd, bwd = tracker.run([2, 3]), tracker.run([2, 1, 0])
    np.testing.assert_allclose(np.array(rec.poses), np.array([bwd.poses[2], bwd.poses[1], *fwd.poses]))
    assert rec.evals == [fwd.evals[0]] * 4  # the anchor tracked once: the backward pass starts from its state
    gt = read_joints_csv(path / "gt" / "joints.csv")
    sk = body.skeleton
    res = mpjpe(joint_positions(np.array(rec.poses), sk), np.array(rec.frames), sk.joint_names, gt.positions,
                gt.frames, gt.names)  # fmt: skip
    # a small budget (40 x 5): as test_track's forward run, well below a lost track (measured 77, 88
    # backwards, 43, 53 forwards)
    assert res.per_frame_mm.mean() < 90.0 and res.per_frame_mm.max() < 120.0, res.per_frame_mm
    smoothed = smooth_record(rec, sk)
    assert smoothed.frames == rec.frames and smoothed.energy == rec.energy
    moved = np.abs(np.array(smoothed.poses) - np.array(rec.poses))
    assert np.all(np.isfinite(moved)) and moved.max() < 0.5


def test_the_anchor_must_be_tracked(setup):
    with pytest.raises(InputError, match="anchor"):
        track_both_ways(setup[2], [0, 1, 2], anchor=5)
