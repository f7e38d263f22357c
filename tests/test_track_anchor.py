"""The anchor frame (pipeline/track/anchor.py): candidates, the ground test, the choice, subject.json."""

import json
from dataclasses import replace

import numpy as np
import pytest

from pipeline.body.loader import capsule_subject, load_body
from pipeline.body.start_poses import StartPoses, read_start_poses
from pipeline.cli import main
from pipeline.core.errors import InputError
from pipeline.demo import DEMO_CLIP
from pipeline.io.bvh import read_bvh
from pipeline.observe.observations import ObservationConfig, Observer
from pipeline.synth.cameras import RingRig
from pipeline.synth.session import SynthConfig, make_session
from pipeline.track.anchor import (
    AnchorConfig,
    candidate_frames,
    choose_anchor,
    lowest_foot,
    on_ground,
    parse_anchor,
    plan_direction,
    select_anchor,
)
from pipeline.track.init import InitConfig, run_init
from pipeline.track.run import open_session


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """4 frames of the demo walk: frame 1 lifted 0.31 m into the air, a large blob (a second person,
    a reflection) in one view of frames 0 and 3; frame 2 is the only clean frame on the ground."""
    import cv2

    motion = read_bvh(DEMO_CLIP)
    values = motion.values.copy()
    values[82:87, motion.skeleton.column_names().index("Hips.Yposition")] += 30.0  # source 84 = frame 1
    config = SynthConfig(frames=4, start=20, rig=RingRig(size=(200, 150)), seed=2)
    path = make_session(
        replace(motion, values=values), tmp_path_factory.mktemp("anchor") / "walk", config=config
    )
    for f in (0, 3):
        img = cv2.imread(str(path / "cam_0" / f"{f:06d}.png"))
        img[10:140, 5:60] = (250, 40, 200)
        cv2.imwrite(str(path / "cam_0" / f"{f:06d}.png"), img)
    return path


def test_candidates_are_spread_over_the_take_and_include_the_fitted_frame():
    assert candidate_frames(0, 60, 8) == [0, 8, 17, 25, 34, 42, 51, 59]
    assert candidate_frames(0, 60, 8, fitted=30) == [0, 8, 17, 25, 30, 42, 51, 59]  # 34 gave way
    assert candidate_frames(10, 13, 8) == [10, 11, 12]
    assert candidate_frames(0, 60, 4, fitted=70) == [0, 20, 39, 59]  # outside the span: not added


def test_the_ground_test_and_the_choice():
    energies = [0.05, 0.20, 0.15, 0.30, 0.18]
    heights = [0.25, 0.01, 0.0, 0.02, -0.01]  # the lowest energy is in the air
    assert on_ground(heights, energies).tolist() == [False, True, True, True, True]
    assert choose_anchor(energies, heights) == 2
    # a calibration whose floor is 1 m below z = 0: the take's own lowest feet are the floor
    assert choose_anchor(energies, [h - 1.0 for h in heights]) == 2
    # the raster jumps session, 8 candidates (cheap fits): frames 0 and 59 in the air; the worst fits
    # (42, 51) sank their feet 10 cm below the others (and 10 cm below the truth), which a plain
    # minimum or a low percentile would take for the floor, leaving out 17 and 25
    energies = [0.094, 0.239, 0.175, 0.184, 0.212, 0.391, 0.348, 0.179]
    heights = [0.187, 0.013, -0.065, -0.057, -0.094, -0.197, -0.193, 0.228]
    assert on_ground(heights, energies).tolist() == [False, True, True, True, True, False, False, False]
    assert choose_anchor(energies, heights) == 2


def test_lowest_foot_follows_the_root():
    body = capsule_subject()
    pose = body.skeleton.zero_pose()
    up = pose.copy()
    up[2] += 0.3
    low, high = lowest_foot(body, np.stack([pose, up]))
    assert 0.0 <= low < 0.01 and high == pytest.approx(low + 0.3)


def test_selection_picks_the_clean_frame_on_the_ground(session):
    truth = np.load(session / "gt" / "poses.npz")["poses"]
    body = load_body(session / "gt" / "subject")
    observer = Observer(open_session(session), ObservationConfig(long_side=200))
    fits = []

    def fit(frame, cfg):  # the init's pose stages, here replaced by the true pose of the frame
        fits.append((frame, cfg.refine_evals))
        return truth[frame]

    init = InitConfig(refine_evals=500)
    choice = select_anchor(observer, body, 0, truth[0], AnchorConfig(candidates=4), fit, init, [0, 1, 2, 3])
    rows = {c["frame"]: c for c in choice.candidates}
    assert rows[1]["lowest_foot_m"] > 0.25 and not rows[1]["on_ground"]  # in the air
    assert rows[1]["energy"] < rows[0]["energy"] and rows[2]["energy"] < rows[3]["energy"]  # the blobs
    assert choice.frame == 2
    np.testing.assert_array_equal(choice.pose, truth[2])
    # candidates at the cheap budget, the fitted frame kept as it is, the chosen one fitted again in full
    assert fits == [(1, 150), (2, 150), (3, 150), (2, 500)]  # 3/10 of the init's whole-pose run
    assert choice.refit == {"energy": rows[2]["energy"], "kept": False}


def test_frames_posed_in_full_are_candidates_as_they_are(session):
    truth = np.load(session / "gt" / "poses.npz")["poses"]
    body = load_body(session / "gt" / "subject")
    observer = Observer(open_session(session), ObservationConfig(long_side=200))
    fits = []

    def fit(frame, cfg):  # a cheap fit that gets the pose wrong: the hips 20 cm off
        fits.append(frame)
        wrong = truth[frame].copy()
        wrong[0] += 0.2
        return wrong

    init = InitConfig(refine_evals=500)
    # frame 2 is not among the spread frames, but the shape fit posed it in full: it is a candidate
    choice = select_anchor(observer, body, 0, truth[0], AnchorConfig(candidates=3), fit, init, [0, 1, 3],
                           known={2: truth[2]})  # fmt: skip
    assert [c["frame"] for c in choice.candidates] == [0, 1, 2, 3]
    assert fits == [1, 3]  # no cheap fit of a frame posed in full
    assert choice.frame == 2 and choice.refit is None  # and no second fit of it
    np.testing.assert_array_equal(choice.pose, truth[2])


def test_init_writes_the_anchor_and_track_goes_both_ways_from_it(session, tmp_path):
    subject = tmp_path / "subject"
    config = InitConfig(particles=8, layers=2, refine_evals=120, refine_restarts=1, fit_shape=False,
                        long_side=200)  # fmt: skip
    anchor = AnchorConfig(candidates=4)
    summary = run_init(session, subject, body="capsule", config=config, anchor=anchor)
    doc = json.loads((subject / "subject.json").read_text())
    frames = [c["frame"] for c in summary["anchor"]["candidates"]]
    assert frames == [0, 1, 2, 3] and doc["fitted_frame"] == 0 and doc["anchor_frame"] in frames
    assert summary["anchor"]["anchor_frame"] == doc["anchor_frame"]
    body = load_body(subject)
    known = read_start_poses(subject, body.initial_pose)
    assert known.anchor_frame == doc["anchor_frame"]
    assert sorted(known.poses) == sorted({0, doc["anchor_frame"]})
    np.testing.assert_array_equal(known.poses[0], doc["fitted_pose"])
    saved = json.loads((subject / "init" / "summary.json").read_text())
    assert saved["anchor"]["candidates"] == summary["anchor"]["candidates"]
    # --anchor frame: the fitted frame is the anchor, and forward tracking starts from its pose
    plain = tmp_path / "plain"
    run_init(session, plain, body="capsule", config=config, anchor=None)
    doc = json.loads((plain / "subject.json").read_text())
    assert doc["anchor_frame"] == doc["fitted_frame"] == 0 and doc["initial_pose"] == doc["fitted_pose"]


def test_the_direction_plan(session, tmp_path):
    pose = np.zeros(25)
    here = StartPoses(2, 0, {2: pose + 1, 0: pose}, str(session.resolve()))
    assert plan_direction("auto", here, session, 0, 4).anchor == 2
    assert plan_direction("both", here, session, 0, 4).direction == "both"
    fwd = plan_direction("forward", here, session, 0, 4)
    assert fwd.anchor is None and fwd.start_pose is pose  # the fitted frame's pose at the first frame
    assert plan_direction("auto", here, session, 2, 4).direction == "forward"  # the anchor starts the range
    assert plan_direction("auto", here, session, 3, 4).start_pose is None  # no pose known at frame 3
    other = StartPoses(2, 2, {2: pose}, str(tmp_path))  # a subject fitted on another take
    assert plan_direction("auto", other, session, 0, 4).direction == "forward"
    with pytest.raises(InputError, match="another session"):
        plan_direction("both", other, session, 0, 4)
    with pytest.raises(InputError, match="outside the tracked frames 3:4"):
        plan_direction("both", here, session, 3, 4)
    with pytest.raises(InputError, match="no anchor frame"):
        plan_direction("both", StartPoses(), session, 0, 4)
    with pytest.raises(InputError, match="--direction"):
        plan_direction("sideways", here, session, 0, 4)


def test_anchor_options_are_checked():
    assert parse_anchor("frame") is None and parse_anchor("auto") == AnchorConfig()
    assert parse_anchor("12", candidates=3).frame == 12
    for bad, field in (("soon", "--anchor"), ("-3", "--anchor")):
        with pytest.raises(InputError, match=field):
            parse_anchor(bad)
    with pytest.raises(InputError, match="--anchor-candidates"):
        AnchorConfig(candidates=1)


def test_cli_refusals_write_nothing(session, tmp_path, capsys):
    def refused(argv, words):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert words in err and err.strip().count("\n") == 0, err

    s, out = str(session), tmp_path / "s"
    refused(["init", s, "--out", str(out), "--body", "capsule", "--anchor", "9"], "outside 0..3")
    refused(["init", s, "--out", str(out), "--body", "capsule", "--anchor", "later"], "--anchor")
    refused(["init", s, "--out", str(out), "--body", "capsule", "--anchor-frames", "3:1"], "--anchor-frames")
    assert not out.exists()
    gt = str(session / "gt" / "subject")  # made before anchors: no anchor_frame
    refused(["track", s, "--subject", gt, "--out", str(tmp_path / "t"), "--direction", "both"], "no anchor")
    assert not (tmp_path / "t").exists()
