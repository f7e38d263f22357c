"""A subject from features: accuracy of the controls, files, proxy, bad input (small shape space)."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from pipeline.body import proxy as px
from pipeline.body import shape_space as ss
from pipeline.body import subject as subj
from pipeline.cli import main
from pipeline.core.errors import InputError


@pytest.fixture(scope="module")
def space(small_shape_space):
    return small_shape_space


@pytest.mark.parametrize("height", [1.60, 1.75, 1.90])
def test_requested_height_is_measured_height(space, height):
    s = subj.make_subject(space, {"height": height})
    v = s.vertices
    assert v[:, 2].min() == pytest.approx(0.0, abs=1e-9)  # on the floor
    assert abs(np.ptp(v[:, 2]) - height) < 0.015  # measured standing height within 1.5 cm


def test_weight_moves_measured_weight_and_waist(space):
    subs = [subj.make_subject(space, {"height": 1.75, "weight": w}) for w in (55.0, 70.0, 85.0)]
    weights = [s.measured["weight"] for s in subs]
    waists = [s.measured["waist"] for s in subs]
    assert np.all(np.diff(weights) > 5) and np.all(np.diff(waists) > 0)
    assert weights == pytest.approx([55.0, 70.0, 85.0], abs=1.0)


@pytest.mark.parametrize("feature", ["muscle", "gender"])
def test_muscle_and_gender_move_their_measure(space, feature):
    """The body's muscle tone / gender as estimated from its shape rises with the request."""
    i = ss.FEATURES.index(feature)
    est = [
        space.estimate_features(subj.make_subject(space, {"height": 1.75, feature: x}).pca_weights)[i]
        for x in (0.0, 0.5, 1.0)
    ]
    assert np.all(np.diff(est) > 0.2), est


def test_gender_changes_the_figure(space):
    f, m = (subj.make_subject(space, {"height": 1.75, "weight": 70, "gender": g}) for g in (0.0, 1.0))

    # a male body at the same height and weight: broader shoulders relative to the hips
    def shoulder_width(s):
        j = dict(zip(s.joint_names, s.joint_positions, strict=True))
        return j["LeftArm"][0] - j["RightArm"][0]

    assert shoulder_width(m) / m.measured["hip"] > shoulder_width(f) / f.measured["hip"]


def test_skeleton_gets_subject_proportions(space):
    tall, short = (subj.make_subject(space, {"height": h}) for h in (1.9, 1.6))
    sk_t, sk_s = tall.skeleton(), short.skeleton()
    i = sk_t.joint_names.index("LeftLeg")
    assert sk_t.bone_lengths[i] > sk_s.bone_lengths[i] * 1.08  # longer thighs
    j = dict(zip(tall.joint_names, tall.joint_positions, strict=True))
    np.testing.assert_allclose(sk_t.rest_positions[sk_t.joint_names.index("Head")], j["Head"])
    # every joint (end sites aside: MakeHuman's head-tail cube sits above the skull) is inside the body's box
    inner = np.array([not n.endswith("End") for n in tall.joint_names])
    lo, hi = tall.vertices.min(0), tall.vertices.max(0)
    assert np.all((tall.joint_positions[inner] >= lo) & (tall.joint_positions[inner] <= hi))


def test_cli_writes_subject_folder(space, tmp_path, monkeypatch):
    path = ss.save(space, tmp_path / "space.npz")
    out = tmp_path / "S"
    code = main(
        [
            "subject",
            "make",
            "--features",
            "height=1.80,weight=78,gender=1,muscle=0.7",
            "--out",
            str(out),
            "--shape-space",
            str(path),
        ]
    )
    assert code == 0
    doc = json.loads((out / "subject.json").read_text())
    assert doc["features"]["height"] == 1.80 and abs(doc["measured"]["height"] - 1.80) < 0.015
    assert len(doc["pca_weights"]) == space.n_components
    assert set(doc["segment_boxes"]) >= {"torso", "head", "left_thigh", "right_forearm"}
    assert doc["bone_lengths"]["LeftLeg"] > 0.3
    back = subj.load_subject(out)
    np.testing.assert_allclose(back.vertices, subj.make_subject(space, doc["features"]).vertices, atol=1e-9)
    # mesh.obj: metres, Z up, same vertices
    v = np.array(
        [line.split()[1:] for line in (out / "mesh.obj").read_text().splitlines() if line.startswith("v ")],
        float,
    )
    np.testing.assert_allclose(v, back.vertices, atol=1e-6)
    prox = px.load_proxy(out)
    assert 2000 <= len(prox.triangles) <= 3000
    np.testing.assert_allclose(prox.joint_weights.sum(axis=1), 1.0, atol=1e-5)
    assert prox.uvs.min() >= 0.0 and prox.uvs.max() <= 1.0 and prox.atlas_size[0] > 0
    # proxy vertices lie on the full surface
    _, _, dist = px.bind_to_surface(prox.vertices, back.vertices, back.triangles)
    assert dist.max() < 1e-4


@pytest.mark.parametrize(
    "text,match",
    [
        ("height=2.6", r"height: 2.6 is outside the allowed range \[1\.\d\d, 2\.\d\d\] \(m\)"),
        ("hieght=1.8", "unknown feature 'hieght'"),
        ("gender=male", "'male' is not a number"),
    ],
)
def test_bad_features_exit_2_with_one_line(space, tmp_path, capsys, text, match):
    path = ss.save(space, tmp_path / "space.npz")
    assert (
        main(
            ["subject", "make", "--features", text, "--out", str(tmp_path / "S"), "--shape-space", str(path)]
        )
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert re.search(match, err[0]), err[0]
    assert not (tmp_path / "S").exists()


def test_missing_assets_say_what_to_run(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("MOCAP_CACHE", str(tmp_path / "empty"))
    assert main(["subject", "make", "--features", "height=1.8", "--out", str(tmp_path / "S")]) == 2
    assert "mocap assets fetch" in capsys.readouterr().err


def test_parse_features():
    assert subj.parse_features("height=1.8, weight=70") == {"height": 1.8, "weight": 70.0}
    with pytest.raises(InputError, match="name=value"):
        subj.parse_features("height")


def test_bench_body_runs_and_agrees(space, tmp_path):
    import argparse

    from pipeline.bench import body as bench

    s = subj.make_subject(space, {"height": 1.75})
    subj.save_subject(s, tmp_path)
    px.save_proxy(px.make_proxy(s), tmp_path)
    args = argparse.Namespace(subject=tmp_path, poses=50, repeat=1, seed=0)
    result = bench.run(args)
    assert result["max_abs_difference_m"] < 1e-9 and result["speedup"] > 1.0


def test_closest_point_on_triangles_against_dense_sampling():
    rng = np.random.default_rng(3)
    a, b, c = (rng.normal(size=(40, 3)) for _ in range(3))
    p = rng.normal(size=(40, 3)) * 2
    bary, dist = px.closest_point_barycentric(p, a, b, c)
    assert np.all(bary >= -1e-12) and np.allclose(bary.sum(1), 1)
    u, v = np.meshgrid(np.linspace(0, 1, 301), np.linspace(0, 1, 301))
    keep = (u + v) <= 1
    u, v = u[keep], v[keep]
    samples = a[:, None] + u[None, :, None] * (b - a)[:, None] + v[None, :, None] * (c - a)[:, None]
    brute = np.linalg.norm(samples - p[:, None], axis=2).min(axis=1)
    assert np.all(dist <= brute + 1e-12) and np.all(brute - dist < 0.01)
