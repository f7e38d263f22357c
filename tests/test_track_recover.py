"""A drifting frame searched again from turned headings (issue 16 item 4, ``TrackConfig.recover``)."""

import numpy as np
import pytest

from pipeline.body.loader import load_body
from pipeline.core.errors import InputError
from pipeline.demo import DEMO_CLIP
from pipeline.io.bvh import read_bvh
from pipeline.observe.observations import ObservationConfig, Observer
from pipeline.optimise import SequentialOptimiser
from pipeline.synth.cameras import RingRig
from pipeline.synth.session import SynthConfig, make_session
from pipeline.track.run import open_session
from pipeline.track.tracker import TrackConfig, Tracker, drifting

SMALL = TrackConfig(particles=40, layers=5, long_side=200, seed=1, silhouettes="background")


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    out = tmp_path_factory.mktemp("recover") / "walk"
    make_session(
        read_bvh(DEMO_CLIP), out, config=SynthConfig(frames=2, start=20, rig=RingRig(size=(200, 150)), seed=3)
    )
    session = open_session(out)
    body = load_body(out / "gt" / "subject")
    truth = np.load(out / "gt" / "poses.npz")["poses"]
    observer = Observer(session, ObservationConfig(long_side=SMALL.long_side, silhouettes="background"))
    return session, body, truth, observer


def _tracker_and_search(setup, config):
    session, body, truth, observer = setup
    tracker = Tracker(observer, body, config, fps=session.fps)
    seq = SequentialOptimiser(tracker._optimiser(), body.initial_pose, tracker.P0,
                              budget=config.particles * config.layers, bounds=tracker.bounds)  # fmt: skip
    return tracker, seq, truth


def test_drifting_needs_two_frames_and_the_ratio():
    assert not drifting(10.0, [1.0], 1.3)  # one frame is no median
    assert drifting(1.4, [1.0, 1.0, 5.0], 1.3)  # the median, not the mean
    assert not drifting(1.2, [1.0, 0.9, 1.1], 1.3)


def test_a_heading_turned_by_45_degrees_is_found_again(setup):
    tracker, seq, truth = _tracker_and_search(setup, SMALL)
    yaw = [d.name for d in tracker.body.skeleton.dofs].index("root_yaw")
    lik = tracker.likelihood(1)
    lik.set_layer(SMALL.layers - 1)
    wrong = truth[1].copy()
    wrong[yaw] += np.pi / 4
    e_wrong, e_true = (float(v) for v in lik(np.stack([wrong, truth[1]])))
    assert e_true < e_wrong  # the rendered energy tells the two apart
    again, spent = tracker._recover(seq, 1, wrong, e_wrong, lik)
    assert spent == len(SMALL.recover_headings) * SMALL.particles * SMALL.layers
    assert again is not None
    pose, energy, _ = again
    assert energy < e_wrong
    assert abs(pose[yaw] - truth[1, yaw]) < 0.15  # back within ~9 degrees of the true heading
    assert seq.state is not None and seq.state.frame == 1  # the next frame starts from the recovered pose


def test_no_recovery_keeps_the_state(setup):
    tracker, seq, truth = _tracker_and_search(setup, SMALL)
    lik = tracker.likelihood(1)
    lik.set_layer(SMALL.layers - 1)
    before = seq.state
    again, _ = tracker._recover(seq, 1, truth[1], -1.0, lik)  # no energy is below -1
    assert again is None and seq.state is before


def test_settings_are_checked():
    with pytest.raises(InputError):
        TrackConfig(recover_energy=1.0)
    with pytest.raises(InputError):
        TrackConfig(recover_headings=(0.1, float("nan")))
    assert TrackConfig(recover_headings=[0.5]).recover_headings == (0.5,)
