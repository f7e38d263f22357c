"""2D landmarks as evidence (issue #15, items 3-4): the keypoints format and its refusals, RANSAC over
views, the keypoint energy's minimum at the true pose, the landmark seed, tracking with the term."""

import dataclasses

import numpy as np
import pytest

from pipeline.body.kinematics import joint_positions
from pipeline.body.limits import load_joint_limits
from pipeline.body.loader import load_body
from pipeline.cli import main
from pipeline.core.errors import InputError
from pipeline.demo import DEMO_CLIP
from pipeline.io.bvh import read_bvh
from pipeline.io.session import Session
from pipeline.observe.keypoints import (
    N_LANDMARKS,
    CameraKeypoints,
    load_session_keypoints,
    read_camera_keypoints,
    write_camera_keypoints,
)
from pipeline.observe.landmark_model import (
    MIRRORS,
    MODEL_INDICES,
    default_offsets,
    fit_offsets,
    inconsistent_views,
    model_points,
    relabel_mirrored,
    triangulate_ransac,
)
from pipeline.observe.likelihood import LIKELIHOODS, make_likelihood
from pipeline.observe.observations import ObservationConfig, Observer
from pipeline.optimise import Bounds
from pipeline.render.scene import Scene
from pipeline.synth.cameras import RingRig
from pipeline.synth.session import SynthConfig, make_session
from pipeline.track.keypoint_seed import seed_pose, seen_volume
from pipeline.track.run import track_session
from pipeline.track.tracker import TrackConfig, Tracker

NOISE_PX = 1.0


def fake_landmarks(session_root, poses, skeleton, rng, noise=NOISE_PX, shift=None):
    """Write keypoints/<cam>.npz: the true model points (joint centres, default offsets) projected,
    plus Gaussian pixel noise; ``shift`` = {camera index: world offset} puts "another person" there."""
    s = Session.open(session_root)
    pts = model_points(poses, skeleton, default_offsets(skeleton))
    for c, cam in enumerate(s.cameras):
        p = pts + (0 if shift is None or c not in shift else np.asarray(shift[c]))
        xy = np.full((len(poses), N_LANDMARKS, 2), np.nan, np.float32)
        xy[:, MODEL_INDICES] = cam.project(p) + rng.normal(0, noise, p.shape[:2] + (2,))
        vis = np.where(np.isfinite(xy[..., 0]), 0.9, 0.0)
        kp = CameraKeypoints(cam.name, cam.size, np.arange(len(poses)), xy, vis)
        write_camera_keypoints(session_root / "keypoints" / f"{cam.name}.npz", kp)
    return s


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    root = tmp_path_factory.mktemp("kp") / "walk"
    make_session(
        read_bvh(DEMO_CLIP),
        root,
        config=SynthConfig(frames=4, start=20, rig=RingRig(size=(200, 150)), seed=2),
    )
    body = load_body(root / "gt" / "subject")
    poses = np.load(root / "gt" / "poses.npz")["poses"]
    session = fake_landmarks(root, poses, body.skeleton, np.random.default_rng(0))
    return root, session, body, poses


def test_keypoints_round_trip_and_refusals(walk, tmp_path):
    root, session, _, _ = walk
    kp = load_session_keypoints(root, session.cameras, session.n_frames)
    assert kp.xy.shape == (4, 4, N_LANDMARKS, 2) and kp.names == tuple(session.names)
    one = read_camera_keypoints(root / "keypoints" / "cam_0.npz")
    np.testing.assert_allclose(one.xy, kp.xy[0], equal_nan=True)
    # a keypoints file for a camera the calibration lacks (another camera count): one line naming it
    bad = tmp_path / "s"
    (bad / "keypoints").mkdir(parents=True)
    for c in session.cameras:
        write_camera_keypoints(
            bad / "keypoints" / f"{c.name}.npz", read_camera_keypoints(root / "keypoints" / f"{c.name}.npz")
        )
    extra = CameraKeypoints("cam_4", (200, 150), one.frames, one.xy, one.visibility)
    write_camera_keypoints(bad / "keypoints" / "cam_4.npz", extra)
    with pytest.raises(InputError, match=r"cam_4\.npz.*calibration does not have \(4 cameras"):
        load_session_keypoints(bad, session.cameras, session.n_frames)
    (bad / "keypoints" / "cam_4.npz").unlink()
    (bad / "keypoints" / "cam_3.npz").unlink()
    with pytest.raises(InputError, match=r"cam_3\.npz.*no keypoints file"):
        load_session_keypoints(bad, session.cameras, session.n_frames)
    wrong = CameraKeypoints("cam_3", (400, 300), one.frames, one.xy, one.visibility)
    write_camera_keypoints(bad / "keypoints" / "cam_3.npz", wrong)
    with pytest.raises(InputError, match=r"cam_3\.npz: size: landmarks are for 400x300"):
        load_session_keypoints(bad, session.cameras, session.n_frames)
    (bad / "keypoints" / "cam_3.npz").write_bytes(b"not an npz")
    with pytest.raises(InputError, match=r"cam_3\.npz: unreadable"):
        load_session_keypoints(bad, session.cameras, session.n_frames)
    with pytest.raises(InputError, match="xy has shape"):
        CameraKeypoints(
            "cam_0", (200, 150), [0, 1], np.zeros((1, N_LANDMARKS, 2)), np.zeros((2, N_LANDMARKS))
        )


def test_ransac_drops_the_view_that_follows_another_person(walk, tmp_path):
    root, session, body, poses = walk
    kp = load_session_keypoints(root, session.cameras, session.n_frames)
    pts, inl, err = triangulate_ransac(session.cameras, *kp.frame(1))
    truth = model_points(poses[1:2], body.skeleton, default_offsets(body.skeleton))[0]
    assert np.nanmax(np.linalg.norm(pts[MODEL_INDICES] - truth, axis=-1)) < 0.06  # 1 px at 200x150
    assert not inconsistent_views(inl, kp.frame(1)[1]).any()
    # camera 2 sees "another person" 1.2 m to the side: its landmarks are outliers, the point is right
    other = tmp_path / "other"
    other.mkdir()
    for name in ("calibration.toml",):
        (other / name).write_bytes((root / name).read_bytes())
    for c in session.names:
        (other / c).symlink_to(root / c)
    s2 = fake_landmarks(other, poses, body.skeleton, np.random.default_rng(1), shift={2: [1.2, 0.4, 0.0]})
    kp2 = load_session_keypoints(other, s2.cameras, s2.n_frames)
    pts2, inl2, _ = triangulate_ransac(s2.cameras, *kp2.frame(1))
    assert inconsistent_views(inl2, kp2.frame(1)[1]).tolist() == [False, False, True, False]
    assert np.nanmax(np.linalg.norm(pts2[MODEL_INDICES] - truth, axis=-1)) < 0.08


def test_a_view_with_left_and_right_swapped_is_relabelled_not_dropped(walk, tmp_path):
    root, session, body, poses = walk
    # the true landmarks, the cameras zoomed 2x so that the person fills 60 % of the image diagonal
    # as on the Pose2Sim capture (at the ring rig's 30 % a swapped hip moves less than the 3 % inlier
    # distance); nothing is rendered
    cams = [dataclasses.replace(c, K=c.K * [[2], [2], [1]]) for c in session.cameras]
    pts = model_points(poses[1:2], body.skeleton, default_offsets(body.skeleton))[0]
    xy = np.full((4, N_LANDMARKS, 2), np.nan)
    xy[:, MODEL_INDICES] = [c.project(pts) for c in cams]
    xy += np.random.default_rng(3).normal(0, NOISE_PX, xy.shape)
    vis = np.where(np.isfinite(xy[..., 0]), 0.9, 0.0)
    _, _, none = relabel_mirrored(cams, xy, vis)
    assert none == [None] * 4  # consistent views stay as they are
    for kind, view in (("body", 2), ("arms", 0)):
        swapped = xy.copy()
        swapped[view] = xy[view, MIRRORS[kind]]
        _, inl, _ = triangulate_ransac(cams, swapped, vis)
        assert inl[view].sum() < inl[view ^ 1].sum()  # swapped landmarks are outliers ...
        fixed, fixed_vis, applied = relabel_mirrored(cams, swapped, vis)
        assert applied == [kind if c == view else None for c in range(4)]  # ... until relabelled
        np.testing.assert_array_equal(fixed, xy)
        np.testing.assert_array_equal(fixed_vis, vis)
    # a view on another person does not improve by swapping: left for inconsistent_views to drop
    other = tmp_path / "other"
    other.mkdir()
    (other / "calibration.toml").write_bytes((root / "calibration.toml").read_bytes())
    for c in session.names:
        (other / c).symlink_to(root / c)
    s2 = fake_landmarks(other, poses, body.skeleton, np.random.default_rng(1), shift={2: [1.2, 0.4, 0.0]})
    kp2 = load_session_keypoints(other, s2.cameras, s2.n_frames)
    xy2, vis2, applied = relabel_mirrored(s2.cameras, *kp2.frame(1))
    assert applied == [None] * 4
    _, inl2, _ = triangulate_ransac(s2.cameras, xy2, vis2)
    assert inconsistent_views(inl2, vis2).tolist() == [False, False, True, False]


def test_keypoint_energy_is_lowest_at_the_true_pose(walk):
    root, session, body, poses = walk
    observer = Observer(session, ObservationConfig(long_side=200))
    kp = load_session_keypoints(root, session.cameras, session.n_frames)
    obs = observer.observe(2, colour=False)
    scene = Scene(body.pose_vertices, observer.cameras, body.mesh.faces)
    xy, vis = kp.frame(2)
    lik = make_likelihood(
        "keypoints",
        obs,
        scene,
        layers=10,
        xy=xy,
        visibility=vis,
        cameras=session.cameras,
        skeleton=body.skeleton,
    )
    lik.set_layer(9)
    truth = poses[2]
    e_true = float(lik(truth[None])[0])
    rng = np.random.default_rng(3)
    # every DOF moved alone by +-0.15 rad (5 cm for the root translation): all cost more
    steps = np.where(np.arange(truth.size) < 3, 0.05, 0.15)
    around = np.concatenate([truth + np.diag(steps), truth - np.diag(steps)])
    e_around = lik(around)
    # (a twist about a bone through its landmarks, e.g. a hip rotation with the knee straight, moves no
    # landmark: the noise decides there; every step that moves some landmark by 2 cm must cost more)
    off = default_offsets(body.skeleton)
    shift = np.linalg.norm(
        model_points(around, body.skeleton, off) - model_points(truth[None], body.skeleton, off), axis=-1
    ).max(1)
    assert (shift > 0.02).sum() >= 30
    assert np.all(e_around[shift > 0.02] > e_true)
    # random poses around the truth: none lower, and the energy grows with the joint error
    cloud = truth + rng.normal(0, 1, (200, truth.size)) * np.where(np.arange(truth.size) < 3, 0.03, 0.1)
    e_cloud = lik(cloud)
    assert e_cloud.min() > e_true
    err = np.linalg.norm(
        joint_positions(cloud, body.skeleton) - joint_positions(truth[None], body.skeleton), axis=-1
    ).mean(1)
    assert np.corrcoef(err, e_cloud)[0, 1] > 0.6
    # the scale: with its registry weight, a near miss costs about what the relaxed silhouette adds
    sil = make_likelihood("silhouette", obs, scene, layers=10)
    sil.set_layer(9)
    rise_sil = float(np.median(sil(cloud)) - sil(truth[None])[0])
    rise_kp = LIKELIHOODS["keypoints"].weight * float(np.median(e_cloud) - e_true)
    assert 0.25 < rise_kp / rise_sil < 4.0, (rise_kp, rise_sil)


def test_seed_from_triangulated_landmarks_recovers_the_pose(walk):
    root, session, body, poses = walk
    sk = body.skeleton
    kp = load_session_keypoints(root, session.cameras, session.n_frames)
    limits = load_joint_limits(sk)
    bounds = Bounds(limits.lower, limits.upper)
    pts = triangulate_ransac(session.cameras, *kp.frame(0))[0]
    pose, rms = seed_pose(sk, pts, default_offsets(sk), bounds)  # from the rest pose, heading unknown
    mpjpe = np.linalg.norm(joint_positions(pose[None], sk) - joint_positions(poses[:1], sk), axis=-1)
    assert rms < 0.05
    assert float(mpjpe[0, sk.evaluation_joints].mean()) < 0.05
    # the offsets fitted at the true pose on the landmarks of a body whose landmarks sit 3 cm off
    off = default_offsets(sk) + np.array([0.0, 0.0, 0.03])
    shifted = np.full((1, N_LANDMARKS, 3), np.nan)
    shifted[0, MODEL_INDICES] = model_points(poses[:1], sk, off)[0]
    np.testing.assert_allclose(fit_offsets(poses[:1], sk, shifted), off, atol=1e-6)
    # ... but at most MAX_OFFSET from the default
    shifted[0, MODEL_INDICES] += 1.0
    assert (
        np.linalg.norm(fit_offsets(poses[:1], sk, shifted) - default_offsets(sk), axis=-1).max()
        <= 0.12 + 1e-9
    )


def test_root_volume_is_where_two_cameras_see(walk):
    _, session, _, _ = walk
    lo, hi = seen_volume(session.cameras, 1.0, margin=0.0)
    assert np.all(lo < 0) and np.all(hi > 0)  # the performer's area at the ring's centre
    # random points at 1 m: those two cameras see lie in the box; the box is no larger than they are
    pts = np.random.default_rng(0).uniform(-20, 20, (20000, 3))
    pts[:, 2] = 1.0
    count = sum(
        ((d > 0) & (px[:, 0] >= 0) & (px[:, 0] <= c.width - 1) & (px[:, 1] >= 0) & (px[:, 1] <= c.height - 1))
        for c in session.cameras
        for px, d in [c.project_with_depth(pts)]
    )
    seen = pts[count >= 2, :2]
    assert np.all(seen >= lo - 0.05) and np.all(seen <= hi + 0.05)
    np.testing.assert_allclose(seen.min(0), lo, atol=0.8)  # (random points miss the thin corners)
    np.testing.assert_allclose(seen.max(0), hi, atol=0.8)


def test_tracking_with_keypoints_and_its_refusal(walk, tmp_path, capsys):
    root, session, _, _ = walk
    cfg = TrackConfig(particles=40, layers=5, long_side=200, seed=1, likelihoods=("silhouette", "keypoints"))
    report = track_session(root, root / "gt" / "subject", tmp_path / "kp", cfg, frames="0:3")
    assert report["evaluation"]["mpjpe_mean_mm"] < 60.0
    assert report["keypoints"]["median_px"] < 3.0  # 200x150 images, 1 px landmark noise
    # without landmarks: one line naming what to run, exit 2, before any tracking
    bare = tmp_path / "bare"
    bare.mkdir()
    (bare / "calibration.toml").write_bytes((root / "calibration.toml").read_bytes())
    for c in session.names:
        (bare / c).symlink_to(root / c)
    code = main(
        [
            "track",
            str(bare),
            "--subject",
            str(root / "gt" / "subject"),
            "--out",
            str(tmp_path / "o"),
            "--likelihood",
            "silhouette+keypoints",
            "--particles",
            "10",
            "--layers",
            "2",
            "--popsize",
            "5",
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "run `mocap segment SESSION` first" in err[0]
    assert not (tmp_path / "o" / "motion.bvh").exists()


def test_a_lost_track_restarts_from_the_landmark_seed(walk):
    root, session, body, poses = walk
    start = poses[0].copy()
    start[body.skeleton.dof_index("root_yaw")] += np.pi  # facing backwards, 0.6 m off: lost from the start
    start[0] += 0.6
    lost = dataclasses.replace(body, initial_pose=start)
    observer = Observer(session, ObservationConfig(long_side=200))
    kp = load_session_keypoints(root, session.cameras, session.n_frames)
    errors = {}
    for reinit in (False, True):
        cfg = TrackConfig(particles=10, layers=4, popsize=10, long_side=200, seed=1, reinit=reinit)
        tracker = Tracker(observer, lost, cfg, keypoints=kp)
        record = tracker.run([0])
        pred = joint_positions(record.arrays(body.skeleton.n_dofs)["poses"], body.skeleton)
        errors[reinit] = float(
            np.linalg.norm(pred - joint_positions(poses[:1], body.skeleton), axis=-1).mean()
        )
        assert tracker.reinitialised == ([0] if reinit else [])
    # 40 evaluations only: the seed (about 20 mm) is refined a little on the silhouettes
    assert errors[True] < 0.12 and errors[True] < errors[False] / 3, errors


def test_keypoint_errors_need_no_image(walk):
    # the report's per-frame landmark distances: the same as the likelihood's on the frame's
    # observations, and no frame is observed (read, subtracted, distance-mapped) again for them
    root, session, body, poses = walk
    observer = Observer(session, ObservationConfig(long_side=200))
    kp = load_session_keypoints(root, session.cameras, session.n_frames)
    tracker = Tracker(observer, body, TrackConfig(long_side=200), keypoints=kp)
    rng = np.random.default_rng(5)
    trial = poses[2][None] + rng.normal(0, 0.05, (3, poses.shape[1]))
    obs = observer.observe(2, colour=False)
    scene = Scene(body.pose_vertices, observer.cameras, tracker.faces, cull_backfaces=tracker.cull)
    xy, vis = kp.frame(2)
    lik = make_likelihood("keypoints", obs, scene, xy=xy, visibility=vis, cameras=session.cameras,
                          skeleton=body.skeleton, offsets=tracker.offsets)  # fmt: skip
    reference = lik.pixel_errors(trial)
    calls = []
    observe = observer.observe
    observer.observe = lambda *a, **k: calls.append(a) or observe(*a, **k)
    got = tracker.keypoint_errors(trial, 2)
    assert calls == []
    np.testing.assert_allclose(got, reference, equal_nan=True)
    at_truth = tracker.keypoint_errors(poses[2][None], 2)
    assert np.isfinite(got).sum() > 20 and np.nanmedian(got[0]) > np.nanmedian(at_truth)
