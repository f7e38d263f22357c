"""The widened benchmark set of ``mocap bench sessions`` (#16) and the floor patterns it uses.

- Every benchmark session's definition is usable: its clip is there, ``start`` plus 60 frames lies
  inside the clip as a session takes it (T-pose dropped, 30 fps), its subject is inside the shape
  space's ranges, its garments and floor exist; the widened set spans what it claims (1.50-2.00 m,
  both genders, low-contrast garments, floors other than the checker).
- Widened sessions render with the raster renderer at a tiny size, with ground truth, and the ones
  named for their start really start so, measured on the ground-truth joints: ``crouch_F`` and
  ``squat_D`` with the pelvis low and the knees bent, ``armup_C_grey`` with a hand above the head.
- The floor patterns: the same seed gives the same performer on every floor; ``plain`` is one colour,
  ``planks`` boards of many shades, ``checker`` as before.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from shared_folder import SHARED_DATA, needs_shared

from pipeline.bench.sessions import ALL_SESSIONS, SUBJECTS, WIDENED_SESSIONS
from pipeline.body.loader import load_body
from pipeline.cli import main
from pipeline.commands.convert import load_motion
from pipeline.core.errors import InputError
from pipeline.io.joints_csv import read_joints_csv
from pipeline.synth.appearance import FLOORS, GARMENT_SETS, make_appearance
from pipeline.synth.raster_render import make_room, render_plates
from pipeline.synth.session import SynthConfig, clip_frames

CMU = "cmu"


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cos = np.sum(a * b, -1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


@needs_shared("cmu/01_01.bvh", "cmu/12_01.bvh", "cmu/131_01_3dsmax_naming.bvh")
def test_every_session_definition_is_usable(small_shape_space):
    from pipeline.body.subject import check_features, feature_ranges, parse_features

    names = [s.name for s in ALL_SESSIONS]
    assert len(set(names)) == len(names)
    lengths = {}
    for spec in ALL_SESSIONS:
        if spec.clip not in lengths:
            motion = load_motion(SHARED_DATA / CMU / spec.clip)
            lengths[spec.clip] = clip_frames(motion, SynthConfig(frames=None, fps=30.0)).num_frames
        assert 0 <= spec.start and spec.start + 60 <= lengths[spec.clip], (spec.name, lengths[spec.clip])
        assert spec.garments in GARMENT_SETS and spec.floor in FLOORS, spec.name
        check_features(small_shape_space, parse_features(SUBJECTS[spec.subject]))  # raises if outside
    assert lengths["01_01.bvh"] == 688  # 2751 frames at 120 fps after the T-pose frame
    # what the widened set claims to span
    feats = [parse_features(SUBJECTS[s.subject]) for s in WIDENED_SESSIONS]
    heights = [f["height"] for f in feats]
    assert min(heights) <= 1.50 and max(heights) >= 2.00
    assert max(heights) <= feature_ranges(small_shape_space)["height"][1] + 1e-3
    assert {f["gender"] for f in feats} == {0.0, 1.0}
    assert {s.garments for s in WIDENED_SESSIONS} - {"random"}, "no low-contrast garments"
    assert {s.floor for s in WIDENED_SESSIONS} - {"checker"}, "only checkered floors"
    assert {s.clip for s in WIDENED_SESSIONS} >= {"01_01.bvh", "131_01_3dsmax_naming.bvh"}


def test_a_subject_outside_the_shape_space_is_refused(small_shape_space):
    from pipeline.body.subject import check_features, parse_features

    # the 2.05 m is past the shape space's tallest body: refused with the range, not clamped
    with pytest.raises(InputError, match="outside the allowed range"):
        check_features(small_shape_space, parse_features("height=2.05,weight=100,gender=1"))


@pytest.fixture(scope="module")
def widened(tmp_path_factory, small_shape_space, mocap_assets):
    from pipeline.body import shape_space as ss

    if not (SHARED_DATA / CMU / "131_01_3dsmax_naming.bvh").is_file():
        pytest.skip("needs ../shared/data/cmu")
    tmp = tmp_path_factory.mktemp("widened")
    space = mocap_assets.parent / f"shape_space_grid2_v{ss.FORMAT_VERSION}.npz"
    args = [
        "bench",
        "sessions",
        "--renderer",
        "raster",
        "--frames",
        "2",
        "--size",
        "96x72",
        "--only",
        "crouch_F,armup_C_grey,squat_D",
        "--cache",
        str(tmp / "cache"),
        "--shape-space",
        str(space),
        "--data",
        str(SHARED_DATA / CMU),
        "--json",
        str(tmp / "r.json"),
    ]
    assert main(args) == 0
    rows = json.loads((tmp / "r.json").read_text())["sessions"]
    return {r["name"]: r for r in rows}


def _frame0(row):
    from pathlib import Path

    folder = Path(row["path"])
    gt = read_joints_csv(folder / "gt" / "joints.csv")
    skeleton = load_body(folder / "gt" / "subject").skeleton
    return {n: gt.positions[0, i] for i, n in enumerate(gt.names)}, skeleton


def test_widened_sessions_render_with_ground_truth(widened):
    from pathlib import Path

    assert set(widened) == {"crouch_F", "armup_C_grey", "squat_D"}
    for name, row in widened.items():
        folder = Path(row["path"])
        assert row["frames"] == 2 and row["cameras"] == 4, name
        doc = json.loads((folder / "gt" / "subject.json").read_text())
        spec = next(s for s in WIDENED_SESSIONS if s.name == name)
        assert doc["floor"] == spec.floor and doc["garment_set"] == spec.garments
        assert doc["clip_frames"] == [spec.start, spec.start + 2]
        mask = cv2.imread(str(folder / "gt" / "masks" / "cam_0" / "000001.png"), cv2.IMREAD_GRAYSCALE)
        image = cv2.imread(str(folder / "cam_0" / "000001.png"))
        assert mask.shape == (72, 96) and image.shape == (72, 96, 3)
        assert np.count_nonzero(mask) > 50, name  # the performer is in view
        gt = read_joints_csv(folder / "gt" / "joints.csv")
        assert gt.positions.shape[0] == 2 and np.isfinite(gt.positions).all()


@pytest.mark.parametrize("name", ["crouch_F", "squat_D"])
def test_crouched_sessions_start_crouched(widened, name):
    joints, skeleton = _frame0(widened[name])
    rest = {n: skeleton.rest_positions[i] for i, n in enumerate(skeleton.joint_names)}
    feet = min(joints["LeftFoot"][2], joints["RightFoot"][2])
    standing = rest["Hips"][2] - min(rest["LeftFoot"][2], rest["RightFoot"][2])
    assert (joints["Hips"][2] - feet) / standing < 0.8  # 0.47 (crouch_F) and 0.72 (squat_D) scanned
    knees = [
        _angle(joints[s + "Leg"] - joints[s + "UpLeg"], joints[s + "Foot"] - joints[s + "Leg"])
        for s in ("Left", "Right")
    ]
    assert min(knees) > 60.0, knees  # both knees bent (standing: ~20)


def test_arm_up_session_starts_with_a_hand_above_the_head(widened):
    joints, _ = _frame0(widened["armup_C_grey"])
    hand = max(joints["LeftHand"][2], joints["RightHand"][2])
    assert hand > joints["Head"][2] + 0.02
    down = np.array([0.0, 0.0, -1.0])
    elev = max(_angle(joints[s + "ForeArm"] - joints[s + "Arm"], down) for s in ("Left", "Right"))
    assert elev > 100.0  # the upper arm above horizontal


def test_floor_patterns():
    from pipeline.synth.cameras import RingRig

    cams = RingRig(count=1, size=(96, 72)).cameras()
    plates = {f: render_plates(make_room(7, pattern=f), cams)[0] for f in FLOORS}
    # the lower middle of the image is floor in the ring's cameras
    floor = {f: p[50:70, 20:76].reshape(-1, 3) for f, p in plates.items()}
    assert np.ptp(floor["plain"], axis=0).max() < 1e-3  # one colour
    shades = {f: len(np.unique(np.round(v, 3), axis=0)) for f, v in floor.items()}
    assert shades["checker"] <= 2 < shades["planks"], shades
    # the floor draws the same numbers whatever its pattern: the walls are the same
    walls = {f: p[2:10] for f, p in plates.items()}
    np.testing.assert_array_equal(walls["plain"], walls["checker"])
    np.testing.assert_array_equal(walls["planks"], walls["checker"])
    with pytest.raises(InputError, match="floor"):
        SynthConfig(floor="carpet")


def test_the_same_seed_gives_the_same_performer_on_every_floor():
    from pipeline.body.loader import capsule_subject

    body = capsule_subject()
    rgb = []
    for f in FLOORS:
        rng = np.random.default_rng(3)
        make_room(rng, pattern=f)
        rgb.append(make_appearance(body.mesh, body.skeleton, rng).vertex_rgb)
    for other in rgb[1:]:
        np.testing.assert_array_equal(other, rgb[0])
