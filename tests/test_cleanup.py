"""Clean clips: two-bone IK, foot-contact detection, pinning and the low-pass (pipeline.track)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.core.errors import InputError
from pipeline.core.resources import asset_path
from pipeline.io.bvh import read_bvh
from pipeline.io.motion import Motion
from pipeline.io.motion_fk import forward_kinematics
from pipeline.track.cleanup import CleanConfig, clean_motion
from pipeline.track.contacts import ContactConfig, detect_contacts, foot_slide, pin_targets, runs
from pipeline.track.leg_ik import leg_rotations, two_bone_ik
from pipeline.track.smoothing import lowpass, lowpass_motion


def test_two_bone_ik_reaches_keeps_lengths_and_the_knee_plane():
    rng = np.random.default_rng(1)
    F = 200
    hip = rng.normal(size=(F, 3))
    knee = hip + rng.normal(size=(F, 3)) * 0.3
    ankle = knee + rng.normal(size=(F, 3)) * 0.3
    a, b = np.linalg.norm(knee - hip, axis=1), np.linalg.norm(ankle - knee, axis=1)
    # reachable targets: somewhere at a distance in (|a - b|, a + b) from the hip
    d = np.abs(a - b) + (0.1 + 0.8 * rng.random(F)) * (a + b - np.abs(a - b))
    u = rng.normal(size=(F, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    target = hip + d[:, None] * u
    k2, a2 = two_bone_ik(hip, knee, ankle, target)
    np.testing.assert_allclose(a2, target, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(k2 - hip, axis=1), a, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(a2 - k2, axis=1), b, atol=1e-9)
    normal = np.cross(target - hip, knee - hip)  # the plane of hip, target and the old knee
    np.testing.assert_allclose(np.sum(normal * (k2 - hip), axis=1), 0.0, atol=1e-9)
    # the rotations move the old bones onto the new ones
    eye = np.broadcast_to(np.eye(3), (F, 3, 3))
    thigh, shin = leg_rotations(hip, knee, ankle, k2, a2, eye, eye)
    np.testing.assert_allclose(np.einsum("fij,fj->fi", thigh, knee - hip), k2 - hip, atol=1e-9)
    np.testing.assert_allclose(np.einsum("fij,fj->fi", shin, ankle - knee), a2 - k2, atol=1e-9)


def test_unreachable_target_stretches_the_leg_towards_it():
    hip, knee, ankle = np.zeros((1, 3)), np.array([[0, 0, -0.4]]), np.array([[0, 0.05, -0.8]])
    k2, a2 = two_bone_ik(hip, knee, ankle, np.array([[0.0, 0.0, -2.0]]))
    assert a2[0, 2] < -0.8 and abs(a2[0, 0]) < 1e-9 and abs(a2[0, 1]) < 1e-9


def _steps(F=120, fps=30.0, rng=None):
    """A foot that stands for 20 frames, swings for 10 (arc of 0.15 m, 0.6 m forward), repeatedly."""
    rng = np.random.default_rng(rng)
    foot = np.zeros((F, 3))
    stance, x, truth = [], 0.0, []
    f = 0
    while f < F:
        a, b = f, min(f + 20, F)
        foot[a:b] = (x, 0.0, 0.08)
        truth.append((a, b))
        f = b
        t = np.linspace(0, 1, 12)[1:-1]
        n = min(len(t), F - f)
        foot[f : f + n, 0] = x + 0.6 * t[:n]
        foot[f : f + n, 2] = 0.08 + 0.15 * np.sin(np.pi * t[:n])
        f += n
        x += 0.6
    del stance
    return foot + rng.normal(scale=0.004, size=foot.shape), truth, fps


def test_contacts_found_from_height_and_speed():
    foot, truth, fps = _steps(rng=2)
    found = detect_contacts(foot, fps)
    assert len(found) == len(truth)
    for (a, b), (ta, tb) in zip(found, truth, strict=True):
        assert abs(a - ta) <= 2 and abs(b - tb) <= 2
    # a foot in the air all the time (a high, fast foot) has no contact
    air = foot.copy()
    air[:, 0] = np.arange(len(foot)) * 0.1
    assert detect_contacts(air, fps) == []


def test_pin_targets_hold_the_foot_and_blend_back():
    foot, truth, fps = _steps(rng=3)
    found = detect_contacts(foot, fps)
    target = pin_targets(foot, found, blend=4)
    assert foot_slide(target, found).max() < 1e-9
    far = np.ones(len(foot), bool)
    for a, b in found:
        far[max(a - 5, 0) : b + 5] = False
    np.testing.assert_array_equal(target[far], foot[far])


def test_runs():
    assert runs(np.array([0, 1, 1, 0, 1], bool)) == [(1, 3), (4, 5)]


@pytest.fixture(scope="module")
def walk30() -> Motion:
    m = read_bvh(asset_path("demo", "walk_12_01.bvh"))
    return Motion(m.skeleton, m.values[::4], m.frame_time * 4)  # 30 fps, as the tracker writes


def _slid(m: Motion, deg: float = 4.0, hz: float = 1.5) -> Motion:
    """The walk with the thighs swaying (a slow sinusoid on a hip channel): the planted feet slide."""
    v = m.values.copy()
    t = np.arange(m.num_frames) / m.fps
    for name in ("LeftUpLeg", "RightUpLeg"):
        col = m.skeleton.channel_slice(m.skeleton.index(name)).start
        v[:, col] += deg * np.sin(2 * np.pi * hz * t)
    return Motion(m.skeleton, v, m.frame_time)


def test_pinning_removes_foot_slide_and_touches_only_the_legs(walk30):
    slid = _slid(walk30)
    res = clean_motion(slid)
    n_contacts = sum(len(c) for c in res.contacts.values())
    assert n_contacts >= 2
    before = np.concatenate(list(res.slide_before.values()))
    after = np.concatenate(list(res.slide_after.values()))
    assert before.mean() > 20.0  # mm per contact: the sway makes the feet slide
    assert after.mean() < 0.1 * before.mean()
    # joints outside the legs keep their channels; bone lengths are unchanged
    skel = res.motion.skeleton
    legs = {"LeftUpLeg", "LeftLeg", "LeftFoot", "RightUpLeg", "RightLeg", "RightFoot"}
    for j, joint in enumerate(skel.joints):
        if joint.name not in legs:
            cols = skel.channel_slice(j)
            np.testing.assert_allclose(res.motion.values[:, cols], slid.values[:, cols], atol=1e-9)
    p0 = forward_kinematics(slid.skeleton, slid.values)
    p1 = forward_kinematics(skel, res.motion.values)
    for a, b in (("LeftUpLeg", "LeftLeg"), ("LeftLeg", "LeftFoot")):
        i, k = skel.index(a), skel.index(b)
        np.testing.assert_allclose(np.linalg.norm(p1[:, k] - p1[:, i], axis=1),
                                   np.linalg.norm(p0[:, k] - p0[:, i], axis=1), atol=1e-9)  # fmt: skip


def test_no_feet_and_no_lowpass_is_the_identity(walk30):
    res = clean_motion(walk30, CleanConfig(feet=False))
    np.testing.assert_allclose(forward_kinematics(res.motion.skeleton, res.motion.values),
                               forward_kinematics(walk30.skeleton, walk30.values), atol=1e-9)  # fmt: skip


def test_lowpass_removes_jitter_keeps_slow_motion(walk30):
    rng = np.random.default_rng(4)
    t = np.arange(300) / 30.0
    slow = np.sin(2 * np.pi * 0.5 * t)
    noisy = slow + rng.normal(scale=0.05, size=t.shape)
    out = lowpass(noisy, 30.0, 4.0)
    # white noise keeps ~sqrt(4 / 15) of its std below 4 Hz (Nyquist 15 Hz): ~0.5
    assert np.std(out - slow) < 0.6 * np.std(noisy - slow)
    with pytest.raises(InputError, match="half the frame rate"):
        lowpass(noisy, 30.0, 20.0)
    # on a motion: jitter of the channels goes down, the walk stays
    v = walk30.values + rng.normal(scale=1.0, size=walk30.values.shape)
    m = lowpass_motion(Motion(walk30.skeleton, v, walk30.frame_time), 6.0)
    p_true = forward_kinematics(walk30.skeleton, walk30.values)
    p_noisy = forward_kinematics(walk30.skeleton, v)
    p_filt = forward_kinematics(m.skeleton, m.values)
    assert np.abs(p_filt - p_true).mean() < 0.7 * np.abs(p_noisy - p_true).mean()


def test_bad_settings_name_the_field():
    with pytest.raises(InputError, match="contact.speed"):
        ContactConfig(speed=-1)
    with pytest.raises(InputError, match="lowpass"):
        CleanConfig(lowpass=-3)


def test_mocap_clean_on_a_track_folder_and_on_a_clip(walk30, tmp_path, capsys):
    import json

    from pipeline.cli import main
    from pipeline.io.bvh import write_bvh

    out = tmp_path / "OUT"
    out.mkdir()
    write_bvh(out / "motion.bvh", _slid(walk30))
    assert main(["clean", str(out), "--lowpass", "6"]) == 0
    for name in ("motion.bvh", "motion.asf", "motion.amc", "joints.csv", "clean.json"):
        assert (out / "clean" / name).is_file(), name
    rep = json.loads((out / "clean" / "clean.json").read_text())
    assert rep["settings"]["lowpass_hz"] == 6.0
    assert rep["slide_after"]["mean_mm"] < 0.1 * rep["slide_before"]["mean_mm"]
    cleaned = read_bvh(out / "clean" / "motion.bvh")
    assert cleaned.num_frames == walk30.num_frames
    # a clip: --out is required; bad input is one line and status 2, nothing written
    assert main(["clean", str(out / "motion.bvh")]) == 2
    assert main(["clean", str(out / "motion.bvh"), "--out", str(tmp_path / "c.bvh"), "--lowpass", "40"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("mocap clean: error:") and "lowpass" in err[-1]
    assert not (tmp_path / "c.bvh").exists()
    assert main(["clean", str(tmp_path)]) == 2  # a folder without motion.bvh
    assert main(["clean", str(out / "motion.bvh"), "--out", str(tmp_path / "c.bvh")]) == 0
    assert (tmp_path / "c.bvh").is_file() and (tmp_path / "c.clean.json").is_file()
