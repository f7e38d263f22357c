"""Synthetic sessions (issue #6): ground truth agrees with the pictures, and runs are reproducible."""

import cv2
import numpy as np
import pytest

from pipeline.camera.calibration import read_calibration
from pipeline.cli import main
from pipeline.core.errors import InputError
from pipeline.demo import DEMO_CLIP
from pipeline.evaluate.metrics import EVALUATION_JOINTS
from pipeline.io.bvh import read_bvh
from pipeline.io.joints_csv import read_joints_csv
from pipeline.io.session import Session
from pipeline.synth.cameras import RingRig
from pipeline.synth.session import SynthConfig, make_session

WALK = DEMO_CLIP  # the shipped demo clip (CMU 12_01, frames 1-150)


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth") / "walk"
    config = SynthConfig(frames=4, start=10, rig=RingRig(size=(240, 180)), seed=3)
    make_session(read_bvh(WALK), out, config=config, clip_name="12_01.bvh")
    return out


def test_layout_loads_as_a_session(session):
    s = Session.open(session)
    assert s.n_frames == 4 and len(s.cameras) == 4
    assert s.frame(0, 0).shape == (180, 240, 3)
    assert s.background(0) is not None
    gt = read_joints_csv(session / "gt" / "joints.csv")
    assert set(EVALUATION_JOINTS) <= set(gt.names)
    assert gt.positions.shape[0] == 4
    assert (session / "gt" / "subject" / "subject.json").is_file()


def test_joints_project_inside_the_silhouettes(session):
    calib = read_calibration(session / "calibration.toml")
    gt = read_joints_csv(session / "gt" / "joints.csv")
    cols = [gt.names.index(j) for j in EVALUATION_JOINTS]
    kernel = np.ones((3, 3), np.uint8)
    for cam in calib:
        for f in range(gt.positions.shape[0]):
            mask = cv2.imread(str(session / "gt" / "masks" / cam.name / f"{f:06d}.png"), cv2.IMREAD_GRAYSCALE)
            mask = cv2.dilate((mask > 0).astype(np.uint8), kernel)
            px = np.rint(cam.project(gt.positions[f, cols])).astype(int)
            inside = mask[px[:, 1].clip(0, 179), px[:, 0].clip(0, 239)] > 0
            assert inside.all(), (cam.name, f, [EVALUATION_JOINTS[i] for i in np.flatnonzero(~inside)])
            # the performer differs from the clean plate where the mask says so
            img = cv2.imread(str(session / cam.name / f"{f:06d}.png")).astype(int)
            plate = cv2.imread(str(session / "background" / f"{cam.name}.png")).astype(int)
            diff = np.abs(img - plate).max(axis=2)
            assert np.mean(diff[mask == 0] > 30) < 0.01
            assert mask.sum() > 200


def test_same_seed_same_session(session, tmp_path):
    config = SynthConfig(frames=4, start=10, rig=RingRig(size=(240, 180)), seed=3)
    again = make_session(read_bvh(WALK), tmp_path / "again", config=config)
    for name in ("cam_2/000003.png", "background/cam_1.png", "gt/joints.csv"):
        assert (again / name).read_bytes() == (session / name).read_bytes(), name
    other = make_session(
        read_bvh(WALK),
        tmp_path / "other",
        config=SynthConfig(frames=1, start=10, rig=RingRig(size=(240, 180)), seed=4),
    )
    assert (other / "cam_0/000000.png").read_bytes() != (session / "cam_0/000000.png").read_bytes()


def test_existing_output_is_refused_and_nothing_is_left_behind(session, tmp_path, capsys):
    with pytest.raises(InputError, match="already exists"):
        make_session(read_bvh(WALK), session, config=SynthConfig(frames=1))
    rc = main(["synth", str(WALK), "--out", str(tmp_path / "s"), "--frames", "1", "--start", "100000"])
    assert rc == 2
    assert "past the clip's end" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
