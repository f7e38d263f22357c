"""Tracking (issue #7): outputs, resume = uninterrupted run, refusals before any work, accuracy."""

import numpy as np
import pytest
from shared_folder import shared_file

from pipeline.body.loader import load_body
from pipeline.cli import main
from pipeline.core.errors import InputError
from pipeline.demo import DEMO_CLIP
from pipeline.io.bvh import read_bvh
from pipeline.io.joints_csv import read_joints_csv
from pipeline.io.motion_fk import motion_positions
from pipeline.synth.cameras import RingRig
from pipeline.synth.session import SynthConfig, make_session
from pipeline.track.run import track_session
from pipeline.track.tracker import TrackConfig

SMALL = TrackConfig(particles=40, layers=5, long_side=200, seed=1)


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    out = tmp_path_factory.mktemp("track") / "walk"
    config = SynthConfig(frames=4, start=20, rig=RingRig(size=(200, 150)), seed=2)
    return make_session(read_bvh(DEMO_CLIP), out, config=config)


@pytest.fixture(scope="module")
def tracked(session, tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    report = track_session(session, session / "gt" / "subject", out, SMALL, frames="0:4")
    return out, report


def test_outputs_exist_and_agree(tracked, session):
    out, report = tracked
    for name in ("motion.bvh", "motion.asf", "motion.amc", "joints.csv", "pose.npz", "report.json"):
        assert (out / name).is_file(), name
    joints = read_joints_csv(out / "joints.csv")
    assert joints.positions.shape[0] == 4
    bvh = read_bvh(out / "motion.bvh")
    pos = motion_positions(bvh)
    for k, name in enumerate(bvh.skeleton.names):
        np.testing.assert_allclose(pos[:, k], joints.positions[:, joints.names.index(name)], atol=1e-5)
    # the frame's budget; on every second frame the arms' grids (the limb search) and a fit per arm
    # whose gate opened; a drifting frame (from the third on) adds one run per turned heading
    per_frame = report["per_frame"]["evaluations"]
    budget, grids = 40 * 5, 2 * ((SMALL.limb_cells + 1) ** 3 + 1)  # + the arm as tracked
    searched = {budget + grids + k * (SMALL.limb_evals + 1) for k in range(3)}  # + the fit's score
    assert SMALL.limb_every == 2 and per_frame[0] in searched and per_frame[1] == budget
    allowed = searched | {budget}
    assert set(per_frame) <= allowed | {e + budget * len(SMALL.recover_headings) for e in allowed}
    assert report["totals"]["evaluations"] == sum(per_frame)
    assert len(report["per_frame"]["seconds"]) == 4


def test_tracking_follows_the_walk(tracked):
    _, report = tracked
    # a small budget (40 x 5) on 4 frames from the true initial pose: well below a lost track
    assert report["evaluation"]["mpjpe_mean_mm"] < 90.0


def test_the_settings_record_the_optimiser(tracked):
    _, report = tracked
    assert report["settings"]["optimiser"] == "cmaes"
    assert report["settings"]["popsize"] == 40
    assert report["settings"]["limb_search"] == ["l_shoulder", "r_shoulder"]
    assert report["settings"]["limb_every"] == 2


@pytest.mark.slow
def test_cmaes_tracks_the_demo_walk_better_than_cma_annealing(tmp_path):
    # the demo's setting (MakeHuman performer rendered with the full mesh, 4 cameras 320x240,
    # 200 x 10 evaluations per frame, from the true subject and first pose): CMA-Annealing drifts from
    # the second frame on, CMA-ES follows (tracker.py docstring: 18 against 84 mm over 12 frames)
    from pipeline.demo import DEMO_CLIP, make_performer

    body, render = make_performer(tmp_path / "performer")
    session = make_session(
        read_bvh(DEMO_CLIP), tmp_path / "session", body=body, render_body=render,
        config=SynthConfig(frames=12, rig=RingRig(size=(320, 240)), seed=0),
    )  # fmt: skip
    errors = {}
    for opt in ("cmaes", "cma_annealing"):
        rep = track_session(session, session / "gt" / "subject", tmp_path / opt, TrackConfig(optimiser=opt))
        errors[opt] = rep["evaluation"]["mpjpe_mean_mm"]
    assert errors["cmaes"] < 35.0, errors
    assert errors["cmaes"] < 0.6 * errors["cma_annealing"], errors


def test_popsize_is_checked():
    with pytest.raises(InputError, match="popsize|particles x layers"):
        TrackConfig(particles=10, layers=2, popsize=50)
    with pytest.raises(InputError, match="cmaes"):
        TrackConfig(optimiser="pso")


def test_resume_gives_the_same_result(session, tracked, tmp_path):
    out, _ = tracked
    track_session(session, session / "gt" / "subject", tmp_path, SMALL, frames="0:2")
    track_session(session, session / "gt" / "subject", tmp_path, SMALL, frames="0:4", resume=True)
    a = np.load(out / "pose.npz")["poses"]
    b = np.load(tmp_path / "pose.npz")["poses"]
    np.testing.assert_array_equal(a, b)


def test_resume_refuses_other_settings(session, tracked, tmp_path):
    track_session(session, session / "gt" / "subject", tmp_path, SMALL, frames="0:1")
    other = TrackConfig(particles=41, layers=5, long_side=200, seed=1)
    with pytest.raises(InputError, match="other settings"):
        track_session(session, session / "gt" / "subject", tmp_path, other, frames="0:2", resume=True)


def test_refusals_before_any_work(session, tmp_path, capsys):
    subject = str(session / "gt" / "subject")
    assert (
        main(
            [
                "track",
                str(session),
                "--subject",
                subject,
                "--out",
                str(tmp_path / "a"),
                "--likelihood",
                "magic",
            ]
        )
        == 2
    )
    assert "unknown likelihood" in capsys.readouterr().err
    assert (
        main(["track", str(session), "--subject", str(tmp_path / "none"), "--out", str(tmp_path / "b")]) == 2
    )
    assert "subject" in capsys.readouterr().err
    assert (
        main(["track", str(session), "--subject", subject, "--out", str(tmp_path / "c"), "--frames", "9:12"])
        == 2
    )
    assert "selects no frame" in capsys.readouterr().err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_subject_folder_round_trip(session):
    body = load_body(session / "gt" / "subject")
    assert body.kind == "capsule"
    gt = np.load(session / "gt" / "poses.npz")["poses"]
    np.testing.assert_allclose(body.initial_pose, gt[0])


def test_init_fits_height_and_refuses_bad_input(session, tmp_path, capsys):
    import json

    from pipeline.track.init import InitConfig, run_init

    config = InitConfig(particles=20, layers=4, shape_frames=2, shape_rounds=2, shape_evals=200,
                        shape_pose_evals=1000)  # fmt: skip
    summary = run_init(session, tmp_path / "subject", body="capsule", config=config)
    assert abs(summary["standing_height_m"] - summary["true_height_m"]) < 0.08
    assert len(list((tmp_path / "subject" / "init").glob("*.png"))) == len(summary["stages"])
    body = load_body(tmp_path / "subject")
    assert body.initial_pose.shape == (25,)
    assert json.loads((tmp_path / "subject" / "init" / "summary.json").read_text())["body"] == "capsule"
    assert (
        main(["init", str(session), "--out", str(tmp_path / "s2"), "--body", "capsule", "--frame", "99"]) == 2
    )
    assert "outside" in capsys.readouterr().err


def test_start_height_of_a_jump(tmp_path):
    # CMU 01_01 from frame 390 at 30 fps (the jumps benchmark start): in the air at frame 0, so the
    # top of its silhouettes reads well above the standing height; the start height read over the
    # take (a high quantile of the apparent heights, no offset) is within a few centimetres of it
    import json

    from pipeline.observe.observations import ObservationConfig, Observer
    from pipeline.track.run import open_session
    from pipeline.track.shape_fit import silhouette_centre, silhouette_edge_height, start_height, survey

    config = SynthConfig(frames=21, start=390, rig=RingRig(size=(320, 240)), seed=3)
    path = make_session(read_bvh(shared_file("cmu/01_01.bvh")), tmp_path / "jump", config=config)
    truth = json.loads((path / "gt" / "subject.json").read_text())["measured_height_m"]
    observer = Observer(open_session(path), ObservationConfig(long_side=240))
    obs = observer.observe(0, colour=False)
    top0 = silhouette_edge_height(obs, observer.cameras, silhouette_centre(obs, observer.cameras), "top")
    height = start_height(survey(observer, range(0, 21, 2)).heights)
    assert top0 - truth > 0.08  # the premise: frame 0 is in the air
    assert abs(height - truth) < 0.08, (height, truth)


def test_quick_demo_runs_end_to_end(tmp_path, capsys):
    assert main(["demo", "--quick", "--frames", "3", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "MPJPE" in out and "motion.bvh" in out
    assert (tmp_path / "tracked" / "motion.bvh").is_file()


def test_overlay_writes_contours_and_reports_iou(session, tmp_path):
    report = track_session(session, session / "gt" / "subject", tmp_path, SMALL, frames="0:2", overlay=True)
    assert (tmp_path / "overlay" / "000001.png").is_file() and (tmp_path / "overlay" / "energy.png").is_file()
    iou = report["silhouette_iou"]
    assert set(iou["per_camera"]) == {"cam_0", "cam_1", "cam_2", "cam_3"}
    assert 0.5 < iou["mean"] <= 1.0  # tracked from the true first pose: the model overlaps the performer
