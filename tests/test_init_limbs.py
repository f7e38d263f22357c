"""Stage 3's limb starts (pipeline.track.init: ``limb_starts``, :func:`limb_start_grid`)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.body.kinematics import joint_positions
from pipeline.body.limits import load_joint_limits
from pipeline.body.loader import capsule_subject
from pipeline.demo import DEMO_CLIP
from pipeline.io.bvh import read_bvh
from pipeline.observe.observations import FrameObservations, ObservationConfig, Observer
from pipeline.synth.cameras import RingRig
from pipeline.synth.session import SynthConfig, make_session
from pipeline.track.init import InitConfig, fit_pose, pose_stage_names
from pipeline.track.limb_search import limb_start_grid
from pipeline.track.overlay import model_silhouettes
from pipeline.track.run import open_session

LONG_SIDE = 160
HAND_MM = 100  # both hands within this (the capsule's arm is ~0.6 m long; missed, the hand is ~0.8 m off)


def test_limb_start_grid_spans_the_limits_and_leaves_out_the_rest():
    lower, upper, rest = np.array([-1.0, 0.0, -0.5]), np.array([2.0, 2.4, 1.0]), np.array([0.0, 0.0, 0.2])
    grid = limb_start_grid(rest, lower, upper, cells=3)
    assert grid.shape == (4**3 - 1, 3)
    assert not np.any(np.all(grid == rest, axis=1))  # the rest start is the stage's own
    assert len(np.unique(grid, axis=0)) == len(grid)
    assert np.all(grid >= lower) and np.all(grid <= upper)
    for d in range(3):  # per DOF: the rest value and the cells' centres
        expected = np.sort(np.r_[rest[d], lower[d] + (upper[d] - lower[d]) * np.array([1, 3, 5]) / 6])
        np.testing.assert_allclose(np.unique(grid[:, d]), expected)


@pytest.fixture(scope="module")
def raised_arm(tmp_path_factory):
    """A capsule performer's observer (4 cameras) and the silhouettes of a pose with the right arm
    raised forward above the shoulder and the elbow bent."""
    body = capsule_subject()
    path = make_session(read_bvh(DEMO_CLIP), tmp_path_factory.mktemp("limbs") / "walk", body=body,
                        config=SynthConfig(frames=3, rig=RingRig(size=(200, 150)), seed=2))  # fmt: skip
    observer = Observer(open_session(path), ObservationConfig(long_side=LONG_SIDE, silhouettes="background"))
    sk = body.skeleton
    names = [d.name for d in sk.dofs]
    pose = sk.zero_pose()
    for n, deg in (("root_yaw", 30), ("r_shoulder_abduction", -20), ("r_shoulder_flexion", 100),
                   ("r_elbow_flexion", 110)):  # fmt: skip
        pose[names.index(n)] = np.radians(deg)
    assert load_joint_limits(sk).contains(pose)
    masks = model_silhouettes(body.pose_vertices(pose[None])[0], body.mesh.faces, observer.cameras)
    return observer, body, pose, FrameObservations(masks)


def test_raised_bent_arm_is_found_from_the_limb_starts(raised_arm):
    """From the rest start alone (``limb_starts=0``, the thesis' hierarchy) the raised forearm is
    missed: the right hand 0.78-0.83 m off on 3 of seeds 0-3, the left on the fourth (its stage 3
    swapped the arms). Stage 5b's starts find both hands (7-35 mm on those seeds)."""
    observer, body, truth, obs = raised_arm
    config = InitConfig(refine_evals=3000, refine_popsize=30, refine_restarts=1, fit_shape=False)
    assert config.limb_starts > 0  # the default
    reported = []
    fp = fit_pose(observer, 0, body, config, np.random.default_rng(0), obs=obs,
                  on_stage=lambda name, e, p: reported.append(name))  # fmt: skip
    assert fp.stages[-1][0] == "limb_starts"
    assert reported == pose_stage_names(config)  # what the init's progress counts
    sk = body.skeleton
    err = np.linalg.norm(joint_positions(fp.pose[None], sk)[0] - joint_positions(truth[None], sk)[0], axis=1)
    hands = 1000 * err[[sk.index("RightHand"), sk.index("LeftHand")]]
    assert hands.max() < HAND_MM, hands
