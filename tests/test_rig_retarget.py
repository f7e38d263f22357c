"""Retargeting maths (pipeline.body.rig_retarget) without Blender: name maps, rest-pose alignment,
bone directions against the source, on the shipped CMU walk."""

from __future__ import annotations

import numpy as np
import pytest
from rig_helpers import bone_matrix, humanoid
from shared_folder import SHARED_DATA, needs_shared

from pipeline.body.rig_retarget import (
    NameMap,
    SourceMotion,
    TargetRig,
    bone_direction_errors,
    detect_name_map,
    name_maps,
    read_name_map,
    retarget,
)
from pipeline.core.errors import InputError
from pipeline.core.resources import asset_path
from pipeline.core.rotations import rotation_between

MIXAMO = {"SpineMid": "Spine1", "Spine1": "Spine2", "LeftFinger": "LeftHandIndex1",
          "RightFinger": "RightHandIndex1"}  # fmt: skip


def mixamo_name(n: str) -> str:
    return "mixamorig:" + MIXAMO.get(n, n)


@pytest.fixture(scope="module")
def walk() -> SourceMotion:
    from blender_addon.rigdata import read_motion

    rig = read_motion(str(asset_path("demo", "walk_12_01.bvh")))
    return SourceMotion(rig.names, rig.parents, rig.rest_heads, rig.rest_tails, rig.positions, rig.deltas())


def target_rig(rename=lambda n: n, arms_down_deg=0.0) -> TargetRig:
    names, parents, heads, tails, rolls = humanoid(rename, arms_down_deg)
    idx = {n: i for i, n in enumerate(names)}
    rest = np.array([bone_matrix(h, t, r) for h, t, r in zip(heads, tails, rolls, strict=True)])
    par = [-1 if p is None else idx[p] for p in parents]
    return TargetRig(names, par, rest, np.linalg.norm(tails - heads, axis=1))


def test_rotation_between_takes_a_onto_b_including_opposite():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    b[0] = -a[0]
    b[1] = 3 * a[1]
    R = rotation_between(a, b)
    got = np.einsum("nij,nj->ni", R, a / np.linalg.norm(a, axis=1, keepdims=True))
    np.testing.assert_allclose(got, b / np.linalg.norm(b, axis=1, keepdims=True), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)


def test_shipped_maps_load_and_detect_their_rig():
    maps = name_maps()
    assert {"rigify_metarig", "mixamo", "mpfb2_default", "cmu_mb"} <= set(maps)
    names = target_rig(mixamo_name).names
    assert detect_name_map(names).name == "mixamo"
    assert maps["mixamo"].resolve(names)["mixamorig:Spine2"] == "Spine1"
    with pytest.raises(InputError, match="no name map fits"):
        detect_name_map(["Bone", "Bone.001"])


def test_bad_name_map_names_the_file_and_field(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[rig]\nlabel = "x"\n[bones]\nHips = 3\n')
    with pytest.raises(InputError, match=r"bad\.toml.*bones"):
        read_name_map(bad)


@pytest.mark.parametrize("arms_down", [0.0, 45.0])
def test_retargeted_bones_follow_the_cmu_walk(walk, arms_down):
    target = target_rig(mixamo_name, arms_down)
    bone_map = name_maps()["mixamo"].resolve(target.names)
    res = retarget(walk, target, bone_map)
    err = bone_direction_errors(res.pose, target, res, walk)
    assert len(err) == len(bone_map) == 21
    worst = max(float(e.max()) for e in err.values())
    assert worst < 1e-6, {k: float(v.max()) for k, v in err.items()}
    # the basis reproduces the pose by Blender's rule P = P_parent B_parent^-1 B L
    B, P, L = target.rest, res.pose, res.basis
    for b, p in enumerate(target.parents):
        want = B[b] @ L[:, b] if p < 0 else P[:, p] @ np.linalg.inv(B[p]) @ B[b] @ L[:, b]
        np.testing.assert_allclose(want, P[:, b], atol=1e-9)
    # unmapped bones (fingers, Mixamo's Spine1) keep their rest pose relative to their parent
    f = target.names.index("mixamorig:LeftHandIndex1")
    np.testing.assert_allclose(L[:, f, :3, :3], np.broadcast_to(np.eye(3), (walk.positions.shape[0], 3, 3)),
                               atol=1e-9)  # fmt: skip


def test_ignoring_the_rest_difference_would_fail(walk):
    """Copying the source's local rotations onto an A-pose target leaves the arms ~45 degrees off:
    the check above can fail, and the rest alignment is what passes it."""
    target = target_rig(mixamo_name, 45.0)
    bone_map = name_maps()["mixamo"].resolve(target.names)
    res = retarget(walk, target, bone_map)
    naive = res.pose.copy()
    a = target.names.index("mixamorig:LeftArm")
    j = walk.names.index("LeftArm")
    naive[:, a, :3, :3] = walk.deltas[:, j] @ target.rest[a, :3, :3]
    err = bone_direction_errors(naive, target, res, walk)["mixamorig:LeftArm"]
    assert err.min() > 30.0


def test_hips_follow_the_source_scaled_by_leg_length(walk):
    target = target_rig(mixamo_name)
    res = retarget(walk, target, name_maps()["mixamo"].resolve(target.names))
    h, j = target.names.index("mixamorig:Hips"), walk.names.index("Hips")
    src = walk.positions[:, j] - walk.rest_heads[j]
    got = res.pose[:, h, :3, 3] - target.heads[h]
    scale = np.linalg.norm(got[-1] - got[0]) / np.linalg.norm(src[-1] - src[0])
    legs_t = np.linalg.norm(target.heads[target.names.index("mixamorig:LeftFoot")]
                            - target.heads[target.names.index("mixamorig:LeftUpLeg")])  # fmt: skip
    legs_s = np.linalg.norm(walk.rest_heads[walk.names.index("LeftFoot")]
                            - walk.rest_heads[walk.names.index("LeftUpLeg")])  # fmt: skip
    assert scale == pytest.approx(legs_t / legs_s, rel=1e-9)


def test_target_object_transform_is_taken_out(walk):
    """A Mixamo FBX import: armature rotated 90 degrees about X and scaled 0.01 (cm bones)."""
    target0 = target_rig(mixamo_name)
    bone_map = name_maps()["mixamo"].resolve(target0.names)
    Tw = np.eye(4)
    Tw[:3, :3] = 0.01 * np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])  # armature Y up -> world Z up
    inv = np.linalg.inv(Tw)
    rest = inv[None] @ target0.rest
    rest[:, :3, :3] /= np.linalg.norm(rest[:, :3, :3], axis=1, keepdims=True)  # unit axes
    target = TargetRig(target0.names, target0.parents, rest, target0.lengths * 100)
    res = retarget(walk, target, bone_map, target_world=Tw)
    err = bone_direction_errors(res.pose, target, res, walk, target_world=Tw)
    assert max(float(e.max()) for e in err.values()) < 1e-6
    h = target.names.index("mixamorig:Hips")
    world_hips = res.pose[:, h, :3, 3] @ Tw[:3, :3].T + Tw[:3, 3]
    res0 = retarget(walk, target0, bone_map)
    np.testing.assert_allclose(world_hips, res0.pose[:, h, :3, 3], atol=1e-9)


def test_name_map_needs_bones():
    with pytest.raises(InputError, match="lists no bones"):
        NameMap("x", "x", "", {})


def test_worker_entry_matches_in_process(walk, tmp_path):
    """``python -m pipeline.body.rig_retarget IN OUT`` (the add-on's path when Blender's Python lacks
    the pipeline) gives the in-process result; bad input is one line and status 2."""
    import os
    import subprocess
    import sys

    from pipeline.body.rig_retarget import solve_arrays

    target = target_rig(mixamo_name, 45.0)
    arrays = {
        "source_names": np.array(walk.names), "source_parents": walk.parents, "rest_heads": walk.rest_heads,
        "rest_tails": walk.rest_tails, "positions": walk.positions[:10], "deltas": walk.deltas[:10],
        "target_names": np.array(target.names), "target_parents": target.parents, "target_rest": target.rest,
        "target_lengths": target.lengths, "target_world": np.eye(4), "map_name": np.array(""),
    }  # fmt: skip
    np.savez(tmp_path / "in.npz", **arrays)
    env = dict(os.environ, PYTHONPATH=str(asset_path().parent))
    cmd = [
        sys.executable,
        "-m",
        "pipeline.body.rig_retarget",
        str(tmp_path / "in.npz"),
        str(tmp_path / "out.npz"),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    assert proc.returncode == 0, proc.stderr
    want = solve_arrays(arrays)
    with np.load(tmp_path / "out.npz") as z:
        np.testing.assert_allclose(z["basis"], want["basis"], atol=1e-12)
        assert str(z["map_name"]) == "mixamo" and z["driven"].sum() == 21
    arrays["map_name"] = np.array("nosuchrig")
    np.savez(tmp_path / "in.npz", **arrays)
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "unknown name map 'nosuchrig'" in proc.stderr


@needs_shared("cmu/12_01.bvh")
def test_full_cmu_12_01_onto_rigify_like_a_pose_rig():
    """The whole CMU 12_01 walk (shared data) onto an A-pose rig named as Rigify's metarig."""
    from blender_addon.rigdata import read_motion

    rig = read_motion(str(SHARED_DATA / "cmu" / "12_01.bvh"))
    src = SourceMotion(rig.names, rig.parents, rig.rest_heads, rig.rest_tails, rig.positions, rig.deltas())
    rigify = {v: k for k, v in name_maps()["rigify_metarig"].bones.items()}
    target = target_rig(lambda n: rigify.get(n, n), 45.0)
    res = retarget(src, target, name_maps()["rigify_metarig"].resolve(target.names))
    err = bone_direction_errors(res.pose, target, res, src)
    assert len(err) == 21 and rig.n_frames > 100
    assert max(float(e.max()) for e in err.values()) < 1e-6
