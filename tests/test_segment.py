"""``mocap segment`` (issue #15, item 2): masks + landmarks written whole and resumable, its refusals
(MediaPipe missing, a video that fails mid-way), and MediaPipe on the real Pose2Sim capture."""

import shutil
import sys

import cv2
import numpy as np
import pytest
from shared_folder import shared_file

from pipeline.body.loader import load_body
from pipeline.cli import main
from pipeline.core.errors import InputError
from pipeline.demo import DEMO_CLIP
from pipeline.io.bvh import read_bvh
from pipeline.io.session import Session
from pipeline.observe.keypoints import N_LANDMARKS, load_session_keypoints, read_camera_keypoints
from pipeline.observe.landmark_model import MODEL_INDICES, default_offsets, model_points, triangulate_ransac
from pipeline.observe.segment import Detection, mask_path, segment_session
from pipeline.synth.cameras import RingRig
from pipeline.synth.session import SynthConfig, make_session

N_FRAMES = 6


class TruthDetector:
    """A stand-in detector for the writing logic: the true landmarks of the synthetic session's
    camera (projected model points) and the true mask (bright pixels are not used: the session's
    gt/masks), one instance per camera, frames in order."""

    def __init__(self, landmarks, masks):
        self.landmarks, self.masks, self.k = landmarks, masks, 0

    def detect(self, rgb):
        xy = np.full((N_LANDMARKS, 2), np.nan, np.float32)
        xy[MODEL_INDICES] = self.landmarks[self.k]
        mask = self.masks[self.k].astype(np.float32)
        self.k += 1
        return Detection(xy, np.where(np.isfinite(xy[:, 0]), 0.9, 0.0).astype(np.float32), mask)

    def close(self):
        pass


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    root = tmp_path_factory.mktemp("seg") / "walk"
    make_session(
        read_bvh(DEMO_CLIP),
        root,
        config=SynthConfig(frames=N_FRAMES, start=20, rig=RingRig(size=(160, 120)), seed=2),
    )
    return root


def factory_for(root, session, start=0):
    body = load_body(root / "gt" / "subject")
    poses = np.load(root / "gt" / "poses.npz")["poses"]
    pts = model_points(poses, body.skeleton, default_offsets(body.skeleton))
    made = []

    def make():
        c = len(made)
        cam = session.cameras[c]
        masks = [
            cv2.imread(str(root / "gt" / "masks" / cam.name / f"{f:06d}.png"), 0) > 127
            for f in range(N_FRAMES)
        ]
        d = TruthDetector(cam.project(pts), masks)
        d.k = start
        made.append(d)
        return d

    return make


def video_session(root, tmp_path, truncate: bool):
    """The walk with cam_1 as an MJPG video (truncated after about half of its frames if asked)."""
    out = tmp_path / ("cut" if truncate else "whole")
    (out / "videos").mkdir(parents=True)
    (out / "calibration.toml").write_bytes((root / "calibration.toml").read_bytes())
    for c in ("cam_0", "cam_2", "cam_3"):
        (out / c).symlink_to(root / c)
    video = out / "videos" / "cam_1.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30, (160, 120))
    for f in range(N_FRAMES):
        w.write(cv2.imread(str(root / "cam_1" / f"{f:06d}.png")))
    w.release()
    if truncate:
        data = video.read_bytes()
        video.write_bytes(data[: int(len(data) * 0.55)])
    return out


def test_segment_writes_masks_and_keypoints_and_resumes(walk, tmp_path):
    session = Session.open(walk)
    out = segment_session(session, range(0, 3), detector_factory=factory_for(walk, session))
    assert out["frames"] == 3 and out["skipped"] == 0 and not any(out["dropped"].values())
    for cam in session.cameras:
        for f in range(3):
            m = cv2.imread(str(mask_path(walk, cam.name, f)), cv2.IMREAD_UNCHANGED)
            truth = cv2.imread(str(walk / "gt" / "masks" / cam.name / f"{f:06d}.png"), 0)
            assert m.dtype == np.uint8 and m.shape == (cam.height, cam.width)
            np.testing.assert_array_equal(m > 127, truth > 127)
        assert not mask_path(walk, cam.name, 3).exists()
    kp = load_session_keypoints(walk, session.cameras, session.n_frames)
    assert np.isfinite(kp.xy[:, :3, MODEL_INDICES]).all() and np.isnan(kp.xy[:, 3:]).all()
    # a second run over 0:5 does frames 3 and 4 only
    again = segment_session(session, range(0, 5), detector_factory=factory_for(walk, session, start=3))
    assert again["frames"] == 2 and again["skipped"] == 3
    assert read_camera_keypoints(walk / "keypoints" / "cam_0.npz").frames.tolist() == [0, 1, 2, 3, 4]
    assert not list(walk.rglob("*.tmp"))


def test_a_view_on_another_person_is_dropped(walk, tmp_path):
    session = Session.open(walk)
    base = factory_for(walk, session)
    made = []

    def shifted():
        d = base()
        made.append(d)
        if len(made) == 3:  # camera 2 follows someone 40 px to the side: landmarks and mask
            d.landmarks = d.landmarks + np.array([40.0, 0.0])
            d.masks = [np.roll(m, 40, axis=1) for m in d.masks]
        return d

    root = tmp_path / "s"
    root.mkdir()
    (root / "calibration.toml").write_bytes((walk / "calibration.toml").read_bytes())
    for c in session.names:
        (root / c).symlink_to(walk / c)
    s2 = Session.open(root)
    out = segment_session(s2, range(0, 2), detector_factory=shifted)
    assert out["dropped"] == {"cam_0": 0, "cam_1": 0, "cam_2": 2, "cam_3": 0}
    assert not any(out["masks_kept"].values())
    kp = load_session_keypoints(root, s2.cameras, s2.n_frames)
    assert np.isnan(kp.xy[2, :2]).all() and np.isfinite(kp.xy[[0, 1, 3], :2][:, :, MODEL_INDICES]).all()
    # the dropped view's mask is held from its previous frame (empty at the first): never the other person
    assert not (cv2.imread(str(mask_path(root, "cam_2", 0)), 0) > 127).any()
    assert not (cv2.imread(str(mask_path(root, "cam_2", 1)), 0) > 127).any()
    assert (cv2.imread(str(mask_path(root, "cam_1", 0)), 0) > 127).any()
    pts = triangulate_ransac(s2.cameras, *kp.frame(0))[0]
    assert np.isfinite(pts[MODEL_INDICES]).all()


class LockedDetector:
    """Knows each frame by its image; until ``reset()`` it follows a wrong pose (its landmarks 40 px
    aside), as MediaPipe's video mode does after a bad first detection."""

    def __init__(self, images, landmarks, masks, locked, stuck=False):
        self.images, self.landmarks, self.masks, self.locked = images, landmarks, masks, locked
        self.stuck, self.resets = stuck, 0  # stuck: wrong whatever it is told

    def detect(self, rgb):
        k = next(i for i, im in enumerate(self.images) if np.array_equal(im, rgb))
        xy = np.full((N_LANDMARKS, 2), np.nan, np.float32)
        xy[MODEL_INDICES] = self.landmarks[k] + (40.0 if self.locked else 0.0)
        vis = np.where(np.isfinite(xy[:, 0]), 0.9, 0.0).astype(np.float32)
        return Detection(xy, vis, self.masks[k].astype(np.float32))

    def reset(self):
        self.locked = self.stuck
        self.resets += 1

    def close(self):
        pass


def test_a_view_locked_on_a_wrong_pose_is_detected_again(walk, tmp_path):
    root = tmp_path / "s"
    root.mkdir()
    (root / "calibration.toml").write_bytes((walk / "calibration.toml").read_bytes())
    session = Session.open(walk)
    for c in session.names:
        (root / c).symlink_to(walk / c)
    s2 = Session.open(root)
    body = load_body(walk / "gt" / "subject")
    pts = model_points(
        np.load(walk / "gt" / "poses.npz")["poses"], body.skeleton, default_offsets(body.skeleton)
    )
    made = []

    def make(stuck=()):
        c = len(made)
        cam = s2.cameras[c]
        masks = [
            cv2.imread(str(walk / "gt" / "masks" / cam.name / f"{f:06d}.png"), 0) > 127 for f in range(3)
        ]
        images = [s2.frame(c, f) for f in range(3)]
        made.append(
            LockedDetector(images, cam.project(pts), masks, locked=c in (2, *stuck), stuck=c in stuck)
        )
        return made[-1]

    out = segment_session(s2, range(0, 3), detector_factory=make)
    # camera 2 disagreed at frame 0, was reset and looked again: kept, nothing dropped
    assert out["redetected"] == {"cam_0": 0, "cam_1": 0, "cam_2": 1, "cam_3": 0}
    assert not any(out["dropped"].values()) and [d.resets for d in made] == [0, 0, 1, 0]
    kp = load_session_keypoints(root, s2.cameras, s2.n_frames)
    truth = s2.cameras[2].project(pts[:3])
    np.testing.assert_allclose(kp.xy[2, :3][:, MODEL_INDICES], truth, atol=1e-3)
    assert (cv2.imread(str(mask_path(root, "cam_2", 0)), 0) > 127).any()  # its own mask, not a held one
    # camera 1 stays on its wrong pose: its landmarks are dropped, but its mask holds the person the
    # other views triangulate, so it is kept rather than the previous (at frame 0: empty) one
    for p in (root / "keypoints", root / "masks"):
        shutil.rmtree(p)
    made.clear()
    out = segment_session(s2, range(0, 3), detector_factory=lambda: make(stuck=(1,)))
    assert (
        out["dropped"]["cam_1"] == 3 and out["masks_kept"]["cam_1"] == 3 and out["redetected"]["cam_2"] == 1
    )
    kp = load_session_keypoints(root, s2.cameras, s2.n_frames)
    assert np.isnan(kp.xy[1, :3]).all()
    for f in range(3):
        truth = cv2.imread(str(walk / "gt" / "masks" / "cam_1" / f"{f:06d}.png"), 0) > 127
        np.testing.assert_array_equal(cv2.imread(str(mask_path(root, "cam_1", f)), 0) > 127, truth)


def test_a_video_that_fails_midway_leaves_whole_files(walk, tmp_path):
    root = video_session(walk, tmp_path, truncate=True)
    session = Session.open(root)
    assert session.n_frames == N_FRAMES
    with pytest.raises(InputError, match=r"cam_1\.avi.*frame \d"):
        segment_session(session, range(N_FRAMES), detector_factory=factory_for(walk, session))
    done = read_camera_keypoints(root / "keypoints" / "cam_0.npz").frames.tolist()
    assert 0 < len(done) < N_FRAMES and done == list(range(len(done)))
    for c in session.names:  # every camera holds exactly the frames done, masks too
        assert read_camera_keypoints(root / "keypoints" / f"{c}.npz").frames.tolist() == done
        assert sorted(p.name for p in (root / "masks" / c).iterdir()) == [f"{f:06d}.png" for f in done]
    assert not list(root.rglob("*.tmp"))


def test_without_mediapipe_one_line_and_exit_2(walk, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "mediapipe", None)  # as if the [segment] extra were not installed
    monkeypatch.setitem(sys.modules, "mediapipe.python.solutions", None)
    root = tmp_path / "s"
    root.mkdir()
    (root / "calibration.toml").write_bytes((walk / "calibration.toml").read_bytes())
    for c in ("cam_0", "cam_1", "cam_2", "cam_3"):
        (root / c).symlink_to(walk / c)
    code = main(["segment", str(root), "--frames", "0:2"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert "pip install 'mocap-pipeline[segment]'" in err[0]
    assert sorted(p.name for p in root.iterdir()) == ["calibration.toml", "cam_0", "cam_1", "cam_2", "cam_3"]


@pytest.mark.slow
def test_mediapipe_on_the_real_capture(tmp_path):
    pytest.importorskip("mediapipe")
    demo = shared_file("capture/pose2sim_demo/videos")
    root = tmp_path / "p2s"
    root.mkdir()
    (root / "videos").symlink_to(demo)
    (root / "calibration").symlink_to(demo.parent / "calibration")
    assert main(["segment", str(root), "--frames", "0:2"]) == 0
    session = Session.open(root, allow_crop=8)
    kp = load_session_keypoints(root, session.cameras, session.n_frames)
    for c, cam in enumerate(session.cameras):
        for f in range(2):
            mask = cv2.imread(str(mask_path(root, cam.name, f)), 0) > 127
            assert mask.shape == (cam.height, cam.width)
            xy, vis = kp.xy[c, f], kp.visibility[c, f]
            use = vis > 0.5
            assert use.sum() >= 15
            ij = np.round(xy[use]).astype(int)
            ij[:, 0] = ij[:, 0].clip(0, cam.width - 1)
            ij[:, 1] = ij[:, 1].clip(0, cam.height - 1)
            inside = mask[ij[:, 1], ij[:, 0]]
            assert inside.mean() > 0.85, (cam.name, f, inside.mean())
    # the performer, not cam01's second person: every view agrees with the triangulated landmarks
    for f in range(2):
        pts, inliers, err = triangulate_ransac(session.cameras, *kp.frame(f))
        hips = [23, 24]
        assert np.isfinite(pts[hips]).all()
        assert inliers[:, hips].all(), (f, err[:, hips])
        assert np.nanmedian(err[0]) < 40.0  # cam01, full-resolution pixels
