"""``mocap bench real`` (issue #15, item 5): runs on footage without ground truth, measured against the
session's masks and landmarks. On a synthetic session whose masks and landmarks are the truth, the true
motion scores as the truth and a motion a metre off leaves the person on every frame."""

import json

import cv2
import numpy as np
import pytest

from pipeline.body.loader import load_body
from pipeline.cli import main
from pipeline.core.atomic import save_npz
from pipeline.demo import DEMO_CLIP
from pipeline.io.bvh import read_bvh
from pipeline.io.session import Session
from pipeline.observe.keypoints import N_LANDMARKS, CameraKeypoints, write_camera_keypoints
from pipeline.observe.landmark_model import MODEL_INDICES, default_offsets, model_points
from pipeline.synth.cameras import RingRig
from pipeline.synth.session import SynthConfig, make_session

N_FRAMES = 3


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    """A walk whose SESSION/masks are the true masks and keypoints the true landmarks, the true motion
    as one run and the same motion 1 m to the side as another."""
    root = tmp_path_factory.mktemp("real") / "walk"
    config = SynthConfig(frames=N_FRAMES, start=20, rig=RingRig(size=(192, 144)), seed=2)
    make_session(read_bvh(DEMO_CLIP), root, config=config)
    session = Session.open(root)
    subject = root / "gt" / "subject"
    body = load_body(subject)
    poses = np.load(root / "gt" / "poses.npz")["poses"]
    pts = model_points(poses, body.skeleton, default_offsets(body.skeleton))
    for cam in session.cameras:
        (root / "masks" / cam.name).mkdir(parents=True)
        for f in range(N_FRAMES):
            name = f"{cam.name}/{f:06d}.png"
            (root / "masks" / name).write_bytes((root / "gt" / "masks" / name).read_bytes())
        xy = np.full((N_FRAMES, N_LANDMARKS, 2), np.nan, np.float32)
        xy[:, MODEL_INDICES] = cam.project(pts)
        vis = np.where(np.isfinite(xy[..., 0]), 0.9, 0.0)
        kp = CameraKeypoints(cam.name, cam.size, np.arange(N_FRAMES), xy, vis)
        write_camera_keypoints(root / "keypoints" / f"{cam.name}.npz", kp)
    runs = {}
    for label, shift in (("true", 0.0), ("off", 1.0)):
        out = root.parent / label
        moved = poses.copy()
        moved[:, 0] += shift  # root_tx, metres
        save_npz(out / "pose.npz", {"frames": np.arange(N_FRAMES), "poses": moved})
        (out / "timings.json").write_text(json.dumps({"per_frame_seconds": [2.0, 3.0, 4.0]}))
        runs[label] = out
    return root, subject, runs


def test_the_true_motion_scores_as_the_truth_and_one_off_leaves_the_person(real, tmp_path, capsys):
    root, subject, runs = real
    sheet = tmp_path / "sheet.jpg"
    out = tmp_path / "real.json"
    argv = ["bench", "real", str(root), "--run", "a", str(subject), str(runs["true"]),
            "--run", "b", str(subject), str(runs["off"]), "--sheet", str(sheet), "--step", "2",
            "--tile", "96", "--json", str(out)]  # fmt: skip
    assert main(argv) == 0
    doc = json.loads(out.read_text())
    true, off = doc["runs"]
    assert true["label"] == "a" and true["frames"] == N_FRAMES == off["frames"]
    # the rendered true mesh against the renderer's own masks (the renderer's mesh is finer)
    assert true["iou_mean"] > 0.8 and min(true["iou_per_camera"].values()) > 0.75
    assert true["keypoint_median_px"] < 0.5 and true["frames_left"] == 0
    assert off["iou_mean"] < 0.1 and off["keypoint_median_px"] > 20
    assert off["frames_left"] == N_FRAMES and off["frames_left_list"] == [0, 1, 2]
    assert true["seconds_per_frame"] == 3.0
    assert doc["triangulated"]["keypoint_median_px"] < 0.1  # exact landmarks triangulate exactly
    table = capsys.readouterr().out
    assert "IoU cam_0 / cam_1 / cam_2 / cam_3" in table and "contact sheet" in table
    # the sheet: frames 0 and 2 (rows), 4 cameras x 2 runs (tiles 96 px high), a header
    image = cv2.imread(str(sheet))
    assert image is not None and image.shape[0] == 22 + 2 * 96 + 3
    assert doc["sheet"]["frames"] == [0, 2]


def test_refusals_name_what_is_missing(real, tmp_path, capsys):
    root, subject, runs = real
    assert main(["bench", "real", str(root), "--run", "a", str(subject), str(tmp_path / "none")]) == 2
    assert "pose.npz" in capsys.readouterr().err
    bare = tmp_path / "bare"
    bare.mkdir()
    (bare / "calibration.toml").write_bytes((root / "calibration.toml").read_bytes())
    for c in ("cam_0", "cam_1", "cam_2", "cam_3"):
        (bare / c).symlink_to(root / c)
    assert main(["bench", "real", str(bare), "--run", "a", str(subject), str(runs["true"])]) == 2
    assert "no masks: run `mocap segment SESSION` first" in capsys.readouterr().err
