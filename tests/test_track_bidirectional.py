"""Tracking forwards and backwards from an anchor frame, and smoothing the stitched record."""

import json
import shutil
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest

from pipeline.body.kinematics import joint_positions
from pipeline.body.loader import load_body
from pipeline.body.skeleton import load_skeleton
from pipeline.core.errors import InputError
from pipeline.demo import DEMO_CLIP
from pipeline.evaluate.metrics import mpjpe
from pipeline.io.bvh import read_bvh
from pipeline.io.joints_csv import read_joints_csv
from pipeline.observe.observations import ObservationConfig, Observer
from pipeline.synth.cameras import RingRig
from pipeline.synth.session import SynthConfig, make_session
from pipeline.track.anchor import AnchorChoice, write_anchor
from pipeline.track.bidirectional import smooth_record, track_both_ways
from pipeline.track.run import open_session, track_session
from pipeline.track.tracker import TrackConfig, Tracker, TrackRecord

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
    # the anchor tracked once: the backward pass starts from its state
    assert rec.evals == [bwd.evals[2], bwd.evals[1], *fwd.evals]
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


@pytest.fixture(scope="module")
def anchored(setup, tmp_path_factory):
    """The session's true subject with its anchor at frame 2 (as `mocap init --anchor` writes it)."""
    path = setup[0]
    subject = tmp_path_factory.mktemp("anchored") / "subject"
    shutil.copytree(path / "gt" / "subject", subject)
    truth = np.load(path / "gt" / "poses.npz")["poses"]
    write_anchor(subject, AnchorChoice(2, truth[2]), 0, truth[0], path)
    return subject


def _frames_of(seen: list) -> Callable:
    return lambda done, total, message: seen.append((done, total, int(message.split()[1])))


def test_a_two_way_run_tracks_every_frame_once_in_order(setup):
    seen = []
    rec = setup[2].run(range(4), anchor=2, progress=_frames_of(seen))
    assert seen == [(1, 4, 2), (2, 4, 3), (3, 4, 1), (4, 4, 0)]  # forwards from the anchor, then back
    assert rec.frames == [0, 1, 2, 3] and len(rec.poses) == len(rec.spread) == len(rec.reinitialised) == 4


def test_a_two_way_run_resumes_without_redoing_or_losing_frames(setup, anchored, tmp_path):
    path = setup[0]
    full = track_session(path, anchored, tmp_path / "full", SMALL)
    assert (full["direction"], full["anchor_frame"], full["smoothing"]) == ("both", 2, "rts")
    assert full["evaluation_unsmoothed"]["mpjpe_mean_mm"] > 0 and full["frames"] == [0, 1, 2, 3]
    expected = json.loads((tmp_path / "full" / "report.json").read_text())
    for cut in (1, 2, 3):  # inside the forward pass, at the turn, inside the backward pass
        out = tmp_path / f"cut{cut}"

        def stop(done, total, message, cut=cut):
            if done == cut:
                raise KeyboardInterrupt

        with pytest.raises(KeyboardInterrupt):
            track_session(path, anchored, out, SMALL, progress=stop)
        with pytest.raises(InputError, match="tracking both ways from frame 2"):
            track_session(path, anchored, out, SMALL, resume=True, direction="forward")
        seen = []
        track_session(path, anchored, out, SMALL, resume=True, progress=_frames_of(seen))
        assert [f for _, _, f in seen] == [2, 3, 1, 0][cut:], cut  # only the frames not yet tracked
        assert json.loads((out / "report.json").read_text()) == expected, cut
        poses = np.load(out / "pose.npz")["poses"]
        np.testing.assert_array_equal(poses, np.load(tmp_path / "full" / "pose.npz")["poses"])


def test_forward_starts_from_the_subjects_pose_of_the_first_frame(setup, anchored, tmp_path):
    path = setup[0]
    rep = track_session(path, anchored, tmp_path / "f", SMALL, direction="forward", smooth="none")
    assert (rep["direction"], rep["anchor_frame"], rep["smoothing"]) == ("forward", None, "none")
    assert "evaluation_unsmoothed" not in rep
    # from frame 1 the subject knows no pose: its anchor's, as before anchors (no refusal)
    rep = track_session(path, anchored, tmp_path / "g", SMALL, frames="1:4", smooth="none")
    assert rep["direction"] == "both" and rep["anchor_frame"] == 2
    with pytest.raises(InputError, match="--smooth"):
        track_session(path, anchored, tmp_path / "h", SMALL, smooth="kalman")


def _record(poses: np.ndarray, spread: np.ndarray) -> TrackRecord:
    n = len(poses)
    rows = {"poses": list(poses), "best": list(poses), "spread": list(spread), "energy": [0.1] * n}
    return TrackRecord(
        frames=list(range(n)), evals=[1] * n, seconds=[0.0] * n, reinitialised=[False] * n, **rows
    )


def test_smoothing_keeps_a_fast_swing_and_fills_a_lost_frame():
    # a run at 30 fps: the forearm swings 1.4 rad peak to peak in 0.6 s (up to 7 rad/s), the thigh
    # 1.0 rad in 0.7 s, the root moves 3 m/s; the particle spread as CMA-ES leaves it (raster jumps
    # session: 0.01-0.03 rad, the root 3-5 mm) and the estimates off by as much; frame 30 is lost: the
    # forearm 0.9 rad off, its particles spread wide
    sk = load_skeleton()
    dof = {d.name: i for i, d in enumerate(sk.dofs)}
    t = np.arange(60) / 30.0
    truth = np.zeros((60, sk.n_dofs))
    elbow, hip = dof["r_elbow_flexion"], dof["r_hip_flexion"]
    truth[:, elbow] = 0.8 + 0.7 * np.sin(2 * np.pi * t / 0.6)
    truth[:, hip] = 0.5 * np.sin(2 * np.pi * t / 0.7)
    truth[:, dof["root_tx"]] = 3.0 * t
    spread = np.full_like(truth, 0.02)
    spread[:, :3] = 0.004
    noisy = truth + np.random.default_rng(0).normal(size=truth.shape) * spread
    noisy[30, elbow] += 0.9
    spread[30] = 0.4
    smoothed = np.array(smooth_record(_record(noisy, spread), sk).poses)
    for k in (elbow, hip):  # the swing keeps its amplitude
        assert np.ptp(smoothed[5:-5, k]) > 0.95 * np.ptp(truth[5:-5, k]), k
    assert abs(smoothed[30, elbow] - truth[30, elbow]) < 0.1  # the lost frame filled from its neighbours
    kept = np.r_[0:30, 31:60]
    raw_err = np.sqrt(np.mean((noisy[kept] - truth[kept]) ** 2))
    assert np.sqrt(np.mean((smoothed[kept] - truth[kept]) ** 2)) < raw_err  # and the noise not amplified
