"""MPJPE metrics (DESIGN.md section 9): zero on identical input, a known offset gives that offset."""

import json

import numpy as np
import pytest

from pipeline.core.errors import InputError
from pipeline.evaluate.metrics import EVALUATION_JOINTS, format_table, mpjpe
from pipeline.evaluate.plots import plot_mpjpe


def _random_joints(rng, frames=12):
    return rng.normal(size=(frames, len(EVALUATION_JOINTS), 3))


def test_identical_input_gives_zero():
    rng = np.random.default_rng(0)
    gt = _random_joints(rng)
    frames = np.arange(len(gt))
    res = mpjpe(gt, frames, EVALUATION_JOINTS, gt, frames, EVALUATION_JOINTS)
    assert res.mean == 0.0 and res.max == 0.0 and res.share_over_100mm == 0.0


def test_known_offset_gives_that_offset():
    rng = np.random.default_rng(1)
    gt = _random_joints(rng)
    frames = np.arange(len(gt))
    offset = np.array([0.03, -0.04, 0.0])  # 50 mm
    res = mpjpe(gt + offset, frames, EVALUATION_JOINTS, gt, frames, EVALUATION_JOINTS)
    assert res.mean == pytest.approx(50.0, abs=1e-9)
    assert res.std == pytest.approx(0.0, abs=1e-9)
    assert all(v == pytest.approx(50.0) for v in res.per_joint_mm.values())


def test_frames_and_joints_are_matched_by_number_and_name():
    rng = np.random.default_rng(2)
    gt = _random_joints(rng, 10)
    # prediction: frames 5..14 only, joints in reverse order, plus an extra joint
    names = list(reversed(EVALUATION_JOINTS)) + ["LeftToeBase"]
    pred = np.concatenate([gt[:, ::-1], np.zeros((10, 1, 3))], axis=1)
    pred[:, : len(EVALUATION_JOINTS)] += [0.2, 0, 0]  # 200 mm everywhere
    res = mpjpe(pred[5:], np.arange(5, 10), names, gt, np.arange(10), EVALUATION_JOINTS)
    assert list(res.frames) == [5, 6, 7, 8, 9]
    assert res.mean == pytest.approx(200.0)
    assert res.share_over_100mm == 1.0
    record = res.to_dict()
    json.dumps(record)
    assert record["frames"] == 5 and "Hips" in format_table(res)


def test_missing_joint_and_nan_are_clear_errors():
    rng = np.random.default_rng(3)
    gt = _random_joints(rng, 3)
    f = np.arange(3)
    with pytest.raises(InputError, match="lacks joint"):
        mpjpe(gt[:, 1:], f, EVALUATION_JOINTS[1:], gt, f, EVALUATION_JOINTS)
    bad = gt.copy()
    bad[1, 2, 0] = np.nan
    with pytest.raises(InputError, match="non-finite"):
        mpjpe(bad, f, EVALUATION_JOINTS, gt, f, EVALUATION_JOINTS)
    with pytest.raises(InputError, match="no frame in common"):
        mpjpe(gt, f + 10, EVALUATION_JOINTS, gt, f, EVALUATION_JOINTS)


def test_plot_writes_png(tmp_path):
    rng = np.random.default_rng(4)
    gt = _random_joints(rng, 20)
    f = np.arange(20)
    res = mpjpe(gt + rng.normal(scale=0.05, size=gt.shape), f, EVALUATION_JOINTS, gt, f, EVALUATION_JOINTS)
    out = tmp_path / "err.png"
    plot_mpjpe(res, out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_evaluate_prints_table_writes_json_and_plot(tmp_path, capsys):
    from pipeline.cli import main
    from pipeline.io.joints_csv import JointPositions, write_joints_csv

    rng = np.random.default_rng(5)
    gt = _random_joints(rng, 6)
    frames = np.arange(6)
    write_joints_csv(tmp_path / "gt.csv", JointPositions(EVALUATION_JOINTS, gt, frames))
    out = tmp_path / "out"
    write_joints_csv(out / "joints.csv", JointPositions(EVALUATION_JOINTS, gt + [0, 0, 0.012], frames))
    rc = main(
        ["evaluate", str(out), "--gt", str(tmp_path / "gt.csv"), "--json", str(tmp_path / "e.json"), "--plot"]
    )
    assert rc == 0
    assert "12.0 +- 0.0 mm" in capsys.readouterr().out
    assert json.loads((tmp_path / "e.json").read_text())["mpjpe_mean_mm"] == pytest.approx(12.0)
    assert (out / "mpjpe.png").is_file()
    assert main(["evaluate", str(tmp_path / "missing"), "--gt", str(tmp_path / "gt.csv")]) == 2
