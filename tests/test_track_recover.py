"""A drifting frame searched again from turned headings (issue 16 item 4, ``TrackConfig.recover``)."""

import numpy as np
import pytest

from pipeline.body.kinematics import joint_positions
from pipeline.body.loader import load_body
from pipeline.body.skeleton import load_skeleton
from pipeline.commands.track import limb_settings
from pipeline.core.errors import InputError
from pipeline.demo import DEMO_CLIP
from pipeline.io.bvh import read_bvh
from pipeline.observe.observations import ObservationConfig, Observer
from pipeline.optimise import SequentialOptimiser
from pipeline.synth.cameras import RingRig
from pipeline.synth.session import SynthConfig, make_session
from pipeline.track.limb_search import limb_groups
from pipeline.track.run import open_session
from pipeline.track.tracker import DriftWatch, TrackConfig, Tracker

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


def _watch(energies, recovered=None):
    return DriftWatch.replay(1.3, energies, recovered or [False] * len(energies))


def test_drifting_needs_two_frames_and_the_ratio():
    assert not _watch([1.0]).drifting(10.0)  # one frame is no median
    assert _watch([1.0, 1.0, 5.0], [False, False, True]).drifting(1.4)  # the median, not the mean
    assert not _watch([1.0, 0.9, 1.1]).drifting(1.2)


def test_a_level_at_or_below_zero_flags_no_frame():
    # energies with a negative offset (MI as printed, eq. 6.3.2): the ratio test would flag almost all
    watch = _watch([-0.8, -0.9, -0.85])
    assert watch.level() < 0 and not watch.usable()
    assert not watch.drifting(-0.5) and not watch.drifting(5.0)
    assert not _watch([0.0, 0.0]).drifting(1.0)  # a perfect pass has no scale to compare with
    assert _watch([0.5, 0.5]).usable() and _watch([0.5, 0.5]).drifting(0.7)


def test_a_search_in_vain_raises_the_level_until_the_rise_is_over():
    # frame 3 drifts (1.5 > 1.3 x 1.0) and its search finds nothing better: 1.5 is what the pose scores
    watch = _watch([1.0, 1.0, 1.0, 1.5])
    assert watch.level() == 1.5
    assert not watch.drifting(1.6)  # the same rise is not searched again ...
    assert watch.drifting(1.3 * 1.5 + 0.01)  # ... unless it rises by the ratio once more
    watch.add(1.2, False)  # still above the median: the level stays
    assert watch.level() == 1.5
    watch.add(1.0, False)  # back at the median: the rise is over
    assert watch.level() == 1.0 and watch.drifting(1.4)


def test_a_kept_search_does_not_raise_the_level():
    # frame 3's search found a better pose (its energy is the one after the search)
    assert _watch([1.0, 1.0, 1.0, 1.45], [False, False, False, True]).level() == 1.0
    assert _watch([1.0, 1.0, 1.0, 1.45], [False, False, False, False]).level() == 1.45


def test_the_watch_built_frame_by_frame_is_the_replayed_one():
    rng = np.random.default_rng(0)
    energies = list(1.0 + 0.6 * rng.random(40))
    recovered = list(rng.random(40) < 0.2)
    watch = DriftWatch(1.3)
    for k, (e, r) in enumerate(zip(energies, recovered, strict=True)):
        assert watch == _watch(energies[:k], recovered[:k])  # a resumed run rebuilds the same watch
        watch.add(e, r)
    assert watch.floor is not None or any(_watch(energies[:k], recovered[:k]).floor for k in range(40))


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


def test_a_lost_arm_is_found_again_from_the_grid(setup):
    # the tracker's limb search (TrackConfig.limb_search): the true pose with the right arm swung
    # forward and bent is put back near the true arm by the grid, the rest of the pose untouched
    tracker, seq, truth = _tracker_and_search(setup, SMALL)
    names = [d.name for d in tracker.body.skeleton.dofs]
    arm = [names.index(n) for n in ("r_shoulder_abduction", "r_shoulder_flexion", "r_shoulder_rotation",
                                    "r_elbow_flexion")]  # fmt: skip
    lik = tracker.likelihood(1)
    lik.set_layer(SMALL.layers - 1)
    wrong = truth[1].copy()
    wrong[arm] = [0.0, 1.4, 0.0, 0.8 * tracker.bounds.upper[arm[3]]]  # swung forward, strongly bent
    wrong = tracker.bounds.apply(wrong[None])[0]
    e_wrong = float(lik(wrong[None])[0])
    seq.state = None
    seq.step(lambda x: lik(x), rng=0)  # a carried state to move
    x_before = seq.state.x.copy()
    pose, energy, evals = tracker._limb_search(seq, 1, wrong, e_wrong, lik)
    assert energy < e_wrong
    assert evals >= 2 * (SMALL.limb_cells + 1) ** 3  # both arms screened (the twist held)
    kept = [k for k in range(len(names)) if k not in arm]
    np.testing.assert_array_equal(pose[kept], wrong[kept])
    sk = tracker.body.skeleton
    hand = sk.joint_names.index("RightHand")

    def hand_error(p):
        at = joint_positions(np.stack([p, truth[1]]), sk)[:, hand]
        return np.linalg.norm(at[0] - at[1])

    assert hand_error(wrong) > 0.25 and hand_error(pose) < 0.10, (hand_error(wrong), hand_error(pose))
    np.testing.assert_allclose(seq.state.x, tracker.bounds.apply((x_before + pose - wrong)[None])[0])


def test_no_limb_search_without_a_better_start(setup):
    tracker, seq, truth = _tracker_and_search(setup, SMALL)
    lik = tracker.likelihood(1)
    lik.set_layer(SMALL.layers - 1)
    e_true = float(lik(truth[1][None])[0])
    pose, energy, _ = tracker._limb_search(seq, 1, truth[1], e_true, lik)
    assert energy <= e_true and np.abs(pose - truth[1]).max() < 0.2


def test_limb_settings_are_checked():
    with pytest.raises(InputError):
        TrackConfig(limb_search=("l_elbow",))
    with pytest.raises(InputError):
        TrackConfig(limb_search=("l_shoulder", "l_shoulder"))
    with pytest.raises(InputError):
        TrackConfig(limb_every=0)
    assert TrackConfig(limb_search=[]).limb_search == ()
    ns = type("A", (), {"limb_search": " none", "limb_every": 3})()
    assert limb_settings(ns) == {"limb_search": (), "limb_every": 3}
    ns.limb_search = "r_hip, l_shoulder"
    assert limb_settings(ns)["limb_search"] == ("r_hip", "l_shoulder")
    sk = load_skeleton()
    ((group, hinge),) = limb_groups(sk, ["r_hip"])
    names = [d.name for d in sk.dofs]
    assert [names[k] for k in group] == ["r_hip_flexion", "r_hip_abduction", "r_hip_rotation"]
    assert names[hinge] == "r_knee_flexion"
