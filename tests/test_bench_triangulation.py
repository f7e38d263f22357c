"""The triangulation baseline of ``mocap bench track`` (issue 15): the landmarks triangulated per frame
with no body model, on a synthetic session whose true joints are projected as noisy fake landmarks;
the configuration registry; the refusal of keypoint configurations on a session without landmarks."""

import json

import numpy as np
import pytest

from pipeline.bench import track as bench_track
from pipeline.bench.triangulation import (
    JOINT_DEFINITIONS,
    JOINT_NAMES,
    TriangulationConfig,
    fill_gaps,
    landmark_joints,
    run_baseline,
)
from pipeline.cli import main
from pipeline.core.errors import InputError
from pipeline.demo import DEMO_CLIP
from pipeline.evaluate.metrics import EVALUATION_JOINTS
from pipeline.io.bvh import read_bvh
from pipeline.io.joints_csv import read_joints_csv
from pipeline.io.session import Session
from pipeline.observe.keypoints import (
    LANDMARKS,
    N_LANDMARKS,
    CameraKeypoints,
    landmark_index,
    write_camera_keypoints,
)
from pipeline.synth.cameras import RingRig
from pipeline.synth.session import SynthConfig, make_session
from pipeline.track.tracker import TrackConfig

FRAMES = 6
NOISE_PX = 0.5
DIRECT = ("LeftUpLeg", "LeftLeg", "LeftFoot", "RightUpLeg", "RightLeg", "RightFoot", "LeftArm",
          "LeftForeArm", "LeftHand", "RightArm", "RightForeArm", "RightHand", "Head")  # fmt: skip


def true_landmarks(gt) -> np.ndarray:
    """(F, 33, 3) landmarks placed on the true joints: hips on the thigh heads, knees, ankles,
    shoulders, elbows, wrists on theirs, the ears 7 cm either side of the head along the shoulder
    line (so that their mid-point is the head joint); the other landmarks NaN."""
    j = {n: gt.positions[:, i] for i, n in enumerate(gt.names)}
    out = np.full((len(gt.frames), N_LANDMARKS, 3), np.nan)
    for side, s in (("left", "Left"), ("right", "Right")):
        for lm, joint in (("hip", "UpLeg"), ("knee", "Leg"), ("ankle", "Foot"), ("shoulder", "Arm"),
                          ("elbow", "ForeArm"), ("wrist", "Hand")):  # fmt: skip
            out[:, landmark_index(f"{side}_{lm}")] = j[s + joint]
    across = j["LeftArm"] - j["RightArm"]
    across /= np.linalg.norm(across, axis=-1, keepdims=True)
    out[:, landmark_index("left_ear")] = j["Head"] + 0.07 * across
    out[:, landmark_index("right_ear")] = j["Head"] - 0.07 * across
    return out


def write_landmarks(root, points, rng, *, shift=None, hide=None):
    """keypoints/<cam>.npz: ``points`` (F, 33, 3) projected with Gaussian pixel noise; ``shift`` =
    {camera: world offset} puts another person in that view; ``hide`` = {(frame, landmark): camera
    that keeps it} removes a landmark from the other views."""
    session = Session.open(root)
    for c, cam in enumerate(session.cameras):
        p = points + (np.asarray(shift[c]) if shift and c in shift else 0.0)
        safe = np.nan_to_num(p)
        xy = cam.project(safe.reshape(-1, 3)).reshape(p.shape[:2] + (2,))
        xy = xy + rng.normal(0, NOISE_PX, xy.shape)
        xy[~np.isfinite(p).all(-1)] = np.nan
        for (f, name), keep in (hide or {}).items():
            if c != keep:
                xy[f, landmark_index(name)] = np.nan
        vis = np.where(np.isfinite(xy[..., 0]), 0.9, 0.0)
        kp = CameraKeypoints(cam.name, cam.size, np.arange(len(p)), xy.astype(np.float32), vis)
        write_camera_keypoints(root / "keypoints" / f"{cam.name}.npz", kp)
    return session


def view_of(root, dest):
    """A session folder sharing ``root``'s images and truth, without its landmarks."""
    dest.mkdir()
    (dest / "calibration.toml").write_bytes((root / "calibration.toml").read_bytes())
    for item in root.iterdir():
        if item.name.startswith("cam_") or item.name in ("gt", "background"):
            (dest / item.name).symlink_to(item)
    return dest


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    root = tmp_path_factory.mktemp("tri") / "walk"
    make_session(
        read_bvh(DEMO_CLIP),
        root,
        config=SynthConfig(frames=FRAMES, start=20, rig=RingRig(size=(200, 150)), seed=2),
    )
    gt = read_joints_csv(root / "gt" / "joints.csv")
    return root, gt, true_landmarks(gt)


def test_joint_definitions_cover_the_evaluation_joints():
    assert sorted(JOINT_NAMES) == sorted(EVALUATION_JOINTS) and len(JOINT_NAMES) == len(set(JOINT_NAMES))
    for joint, names, why in JOINT_DEFINITIONS:
        assert names and all(n in LANDMARKS for n in names) and why, joint
    pts = np.arange(2 * N_LANDMARKS * 3, dtype=float).reshape(2, N_LANDMARKS, 3)
    pts[1, landmark_index("left_ear")] = np.nan
    joints = landmark_joints(pts)
    hips = JOINT_NAMES.index("Hips")
    np.testing.assert_allclose(
        joints[0, hips], 0.5 * (pts[0, landmark_index("left_hip")] + pts[0, landmark_index("right_hip")])
    )
    head = JOINT_NAMES.index("Head")
    assert np.isnan(joints[1, head]).all() and np.isfinite(np.delete(joints[1], head, 0)).all()


def test_fill_gaps_interpolates_inside_and_holds_the_ends():
    t = np.full((5, 2, 3), np.nan)
    t[1, 0], t[3, 0] = 1.0, 3.0
    out = fill_gaps(t)
    np.testing.assert_allclose(out[:, 0, 0], [1, 1, 2, 3, 3])
    assert np.isnan(out[:, 1]).all()  # never seen: stays missing


def test_baseline_recovers_the_landmark_joints_and_rejects_another_person(walk, tmp_path):
    root, gt, points = walk
    expected = landmark_joints(points)  # what the definitions make of exact landmarks
    clean = view_of(root, tmp_path / "clean")
    write_landmarks(clean, points, np.random.default_rng(0))
    rep = run_baseline(clean, tmp_path / "out_clean", frames=f"0:{FRAMES}")
    got = read_joints_csv(tmp_path / "out_clean" / "joints.csv")
    assert got.names == JOINT_NAMES and got.positions.shape == (FRAMES, 16, 3)
    err = np.linalg.norm(got.positions - expected, axis=-1)
    assert err.max() < 0.03 and err.mean() < 0.012  # half-pixel noise at 200x150
    # against the truth: the joints a landmark stands on are as close; the composed ones (hips,
    # chest, neck centres) are off by the definition's gap, which is what the baseline measures
    per = rep["evaluation"]["per_joint_mean_mm"]
    assert max(per[j] for j in DIRECT) < 20.0  # a pixel is ~3 cm here
    gap = np.linalg.norm(expected - gt.positions[:, [gt.names.index(j) for j in JOINT_NAMES]], axis=-1)
    for j in ("Hips", "Spine1", "Neck"):
        k = JOINT_NAMES.index(j)
        assert per[j] == pytest.approx(1000 * gap[:, k].mean(), abs=12.0), j
    assert rep["missing"]["frames_with_a_missing_joint"] == 0
    # camera 2 follows another person 1.2 m to the side: outvoted by RANSAC, the joints barely move
    other = view_of(root, tmp_path / "other")
    write_landmarks(other, points, np.random.default_rng(0), shift={2: [1.2, 0.4, 0.0]})
    run_baseline(other, tmp_path / "out_other", frames=f"0:{FRAMES}")
    moved = read_joints_csv(tmp_path / "out_other" / "joints.csv").positions
    assert np.linalg.norm(moved - expected, axis=-1).max() < 0.04


def test_a_joint_seen_in_one_view_is_counted_missing_and_filled(walk, tmp_path):
    root, _, points = walk
    s = view_of(root, tmp_path / "s")
    write_landmarks(s, points, np.random.default_rng(3), hide={(3, "left_knee"): 1})
    rep = run_baseline(s, tmp_path / "out", TriangulationConfig(), frames=f"0:{FRAMES}")
    assert rep["missing"] == {"frames_with_a_missing_joint": 1, "per_joint_frames": {"LeftLeg": 1},
                              "never_triangulated": []}  # fmt: skip
    knee = read_joints_csv(tmp_path / "out" / "joints.csv").positions[:, JOINT_NAMES.index("LeftLeg")]
    np.testing.assert_allclose(knee[3], 0.5 * (knee[2] + knee[4]), atol=1e-6)  # interpolated (%.6f file)
    # the filtered form low-passes the joint tracks: still near, not equal
    filt = run_baseline(s, tmp_path / "f", TriangulationConfig(lowpass_hz=6.0), frames=f"0:{FRAMES}")
    assert filt["settings"]["lowpass_hz"] == 6.0 and filt["evaluation"]["mpjpe_mean_mm"] < 60.0


def test_bench_track_runs_the_baseline_in_one_command(walk, tmp_path, capsys):
    root, _, points = walk
    s = view_of(root, tmp_path / "s")
    write_landmarks(s, points, np.random.default_rng(0))
    out = tmp_path / "r.json"
    args = ["bench", "track", "--json", str(out), "--sessions", str(s), "--frames", str(FRAMES),
            "--configs", "triangulate", "triangulate_filtered", "--work", str(tmp_path / "w")]  # fmt: skip
    assert main(args) == 0
    recs = {r["config"]: r for r in json.loads(out.read_text())["configs"]}
    assert set(recs) == {"triangulate", "triangulate_filtered"}
    row = recs["triangulate"]["per_session"][0]
    assert row["session"] == "s" and row["frames_missing"] == 0 and 0 < row["mpjpe_mean_mm"] < 60.0
    assert (
        recs["triangulate"]["mpjpe_mean_mm"] == row["mpjpe_mean_mm"]
        and recs["triangulate"]["evals_per_frame"] == 0
    )
    assert not (tmp_path / "w" / "init").exists()  # no init, no subject
    assert "triangulate" in capsys.readouterr().out


def test_config_registry():
    for name, kw in bench_track.CONFIGS.items():
        cfg = TrackConfig(**kw)
        keypoints = name in ("cmaes_silhouette_keypoints", "cmaes_keypoints")
        assert cfg.needs_keypoints == keypoints == bench_track.needs_landmarks(name), name
        # the thesis' configurations: background subtraction, landmarks never used
        assert (cfg.silhouettes, cfg.reinit) == (("auto", True) if keypoints else ("background", False)), name
        assert bench_track.uses_landmarks(name) == keypoints, name
    assert TrackConfig(**bench_track.CONFIGS["cmaes_silhouette_keypoints"]).likelihoods == (
        "silhouette",
        "keypoints",
    )
    assert TrackConfig(**bench_track.CONFIGS["cmaes_keypoints"]).likelihoods == ("keypoints",)
    for name, kw in bench_track.BASELINES.items():
        TriangulationConfig(**kw)
        assert bench_track.needs_landmarks(name) and name not in bench_track.CONFIGS
    with pytest.raises(InputError, match="lowpass_hz"):
        TriangulationConfig(lowpass_hz=0.0)
    with pytest.raises(SystemExit):  # an unknown configuration is refused by the parser
        main(["bench", "track", "--configs", "triangulate_magic"])


def test_bench_track_refuses_a_bad_anchor_before_any_work(walk, tmp_path, capsys):
    root, _, _ = walk
    s = view_of(root, tmp_path / "s")
    work = tmp_path / "w"
    args = ["bench", "track", "--sessions", str(s), "--frames", "4", "--work", str(work),
            "--configs", "cmaes_silhouette", "--anchor", "sometimes"]  # fmt: skip
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "--anchor" in err and "sometimes" in err
    assert not work.exists()


def test_keypoint_configs_refuse_a_session_without_landmarks(walk, tmp_path, capsys):
    root, _, points = walk
    bare = view_of(root, tmp_path / "bare")
    work = tmp_path / "w"
    base = ["bench", "track", "--sessions", str(bare), "--frames", "4", "--work", str(work), "--configs"]
    for configs in (["cmaes_silhouette", "cmaes_silhouette_keypoints"], ["triangulate"]):
        code = main(base + configs)
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1, err
        assert str(bare) in err[0] and "run `mocap segment" in err[0] and configs[-1] in err[0]
        assert not work.exists()  # refused before any init or tracking
    # landmarks for frames 0-2 only: the frames it lacks are named
    part = view_of(root, tmp_path / "part")
    write_landmarks(part, points[:3], np.random.default_rng(0))
    assert main(["bench", "track", "--sessions", str(part), "--frames", "4", "--configs", "triangulate"]) == 2
    err = capsys.readouterr().err
    assert "1 frame(s) of 0:4 have no landmarks (first 3)" in err and "--frames 0:4" in err


def test_init_without_landmarks_ignores_them(walk, tmp_path):
    from pipeline.track.init import InitConfig, run_init

    root, _, points = walk
    s = view_of(root, tmp_path / "s")
    write_landmarks(s, points, np.random.default_rng(0))
    small = dict(particles=6, layers=2, refine_evals=0, fit_shape=False)
    for landmarks in (False, True):
        out = tmp_path / f"subject_{landmarks}"
        summary = run_init(s, out, body="capsule", config=InitConfig(landmarks=landmarks, **small))
        assert summary["landmarks"] is landmarks
        assert (out / "keypoint_offsets.npz").is_file() is landmarks  # offsets are fitted to landmarks only


def test_bench_track_gives_each_config_its_evidence(walk, tmp_path):
    # a session with masks (here its true ones) and landmarks: the keypoint configuration tracks on
    # the masks and uses the landmarks, the thesis' one on background subtraction without them
    root, _, points = walk
    s = view_of(root, tmp_path / "s")
    (s / "masks").symlink_to(root / "gt" / "masks")
    write_landmarks(s, points, np.random.default_rng(0))
    out = tmp_path / "r.json"
    args = ["bench", "track", "--json", str(out), "--sessions", str(s), "--frames", "3", "--from-truth",
            "--particles", "20", "--layers", "2", "--resolution", "200", "--work", str(tmp_path / "w"),
            "--configs", "cmaes_silhouette_keypoints", "cmaes_silhouette"]  # fmt: skip
    assert main(args) == 0
    recs = {r["config"]: r["per_session"][0] for r in json.loads(out.read_text())["configs"]}
    kp, thesis = recs["cmaes_silhouette_keypoints"], recs["cmaes_silhouette"]
    assert (kp["silhouettes"], kp["landmarks"]) == ("masks", True)
    assert (thesis["silhouettes"], thesis["landmarks"]) == ("plate", False)
    # the per-frame series is read back from joints.csv (%.6f m: positions to 0.5 um), the mean from
    # the poses in memory: they agree to the file's precision, about 1e-3 mm (not to 1e-6 relative)
    for r in (kp, thesis):
        assert len(r["per_frame_mm"]) == 3
        assert np.mean(r["per_frame_mm"]) == pytest.approx(r["mpjpe_mean_mm"], rel=0, abs=1e-3)
