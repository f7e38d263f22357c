"""``mocap texture`` on a synthetic session of a MakeHuman subject with a known texture (issue #8).

The session comes from ``mocap synth`` (4 cameras); the truth is the performer's garment albedo,
Lambert-shaded for the pose as the raster renderer shades it, at the full-mesh point under every
texel of the proxy's atlas (tests/texture_helpers.py). Sensor noise and the per-camera gains stay in
the images, so the texture is compared with the shaded truth, not with a noise-free copy.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from shared_folder import SHARED_DATA, needs_shared

from pipeline.body import proxy as px
from pipeline.body import subject as subj
from pipeline.body.proxy import load_proxy
from pipeline.cli import main
from pipeline.demo import DEMO_CLIP
from pipeline.observe.colour import delta_e_ciede2000, rgb_to_lab
from pipeline.texture.blend import CASE_BOUND, CASE_COMMON, rasterise_atlas
from pipeline.texture.session import load_cases, load_texture

sys.path.insert(0, str(Path(__file__).parent))
from texture_helpers import true_points_colours, true_texel_colours  # noqa: E402

DATA = SHARED_DATA


def _subject(space, folder: Path) -> Path:
    s = subj.make_subject(space, {"height": 1.75, "weight": 70})
    subj.save_subject(s, folder)
    px.save_proxy(px.make_proxy(s), folder)
    return folder


def _session(tmp: Path, space, size: str, frames: int) -> tuple[Path, Path]:
    subject = _subject(space, tmp / "made")
    session = tmp / "session"
    rc = main(["synth", str(DEMO_CLIP), "--out", str(session), "--subject", str(subject), "--size", size,
               "--frames", str(frames), "--start", "20", "--seed", "5"])  # fmt: skip
    assert rc == 0
    return session, session / "gt" / "subject"


@pytest.fixture(scope="module")
def synth(small_shape_space, tmp_path_factory):
    return _session(tmp_path_factory.mktemp("tex"), small_shape_space, "320x240", 1)


def test_texture_matches_the_shaded_truth(synth, capsys):
    session, subject = synth
    assert main(["texture", str(session), "--subject", str(subject)]) == 0
    assert "of texels from common images" in capsys.readouterr().out
    doc = json.loads((subject / "texture.json").read_text())
    assert doc["frames"] == [0] and doc["poses"] == "subject initial_pose"
    assert (subject / "texture_preview.png").is_file()
    proxy = load_proxy(subject)
    atlas = rasterise_atlas(proxy.uvs, proxy.triangles, proxy.atlas_size)
    tex, cases = load_texture(subject), load_cases(subject)
    assert ((cases > 0) == atlas.covered).all()
    ty, tx = np.nonzero(atlas.covered)
    pick = np.random.default_rng(0).choice(len(ty), 6000, replace=False)
    texels = np.stack([ty[pick], tx[pick]], axis=1)
    pose = np.load(session / "gt" / "poses.npz")["poses"][0]
    truth = true_texel_colours(session, proxy, atlas, texels, pose)
    blended = tex[ty[pick], tx[pick]]
    de = delta_e_ciede2000(rgb_to_lab(blended, np.float64), rgb_to_lab(truth, np.float64))
    case = cases[ty[pick], tx[pick]]
    common, seen = case == CASE_COMMON, (case == CASE_COMMON) | (case == CASE_BOUND)
    coverage = doc["coverage"]["texels_common_image"]
    assert abs(coverage - common.mean()) < 0.03  # the sample agrees with the reported coverage
    print(f"coverage {100 * coverage:.1f} % (+ {100 * doc['coverage']['texels_bound_vertices']:.1f} % from "
          f"bound vertices); median CIEDE2000: common images {np.median(de[common]):.2f}, seen "
          f"{np.median(de[seen]):.2f}, unseen {np.median(de[~seen]):.2f}")  # fmt: skip
    assert np.median(de[seen]) < 3.0
    assert 0.5 < coverage < 0.95
    assert np.median(de[common]) < 3.0
    assert np.median(de[~seen]) < 12.0  # filled, not left black: far better than a grey guess
    grey = delta_e_ciede2000(np.array([50.0, 0, 0]), rgb_to_lab(truth, np.float64))
    assert np.median(de[~seen]) < np.median(grey[~seen])


def test_model_colours_for_the_tracker(synth):
    from pipeline.body.loader import load_body
    from pipeline.io.session import Session
    from pipeline.texture.model_colours import model_colours_lab
    from pipeline.texture.vertex_colours import vertex_colours

    session, subject = synth
    if not (subject / "texture.png").is_file():
        assert main(["texture", str(session), "--subject", str(subject), "--no-preview"]) == 0
    lab = model_colours_lab(subject)
    body = load_body(subject)
    assert lab.shape == (body.mesh.n_vertices, 3) and np.isfinite(lab).all()
    assert 0 <= lab[:, 0].min() and lab[:, 0].max() <= 100
    truth = rgb_to_lab(true_points_colours(session, body.mesh.vertices, body.initial_pose), np.float64)
    # the first-frame vertex blend the tracker uses without a texture, for comparison
    s = Session.open(session)
    verts = body.pose_vertices(body.initial_pose[None])[0]
    images = np.stack([rgb_to_lab(s.frame(c, 0)) for c in range(s.n_cameras)])
    flat, seen = vertex_colours(verts, body.mesh.faces, s.cameras, images)
    de_tex = delta_e_ciede2000(lab, truth)
    de_flat = delta_e_ciede2000(flat, truth)
    print(f"model colours vs truth, median CIEDE2000 on seen / unseen vertices: from the texture "
          f"{np.median(de_tex[seen]):.2f} / {np.median(de_tex[~seen]):.2f}, first-frame vertex blend "
          f"{np.median(de_flat[seen]):.2f} / {np.median(de_flat[~seen]):.2f}")  # fmt: skip
    assert np.median(de_tex[seen]) < 4.0
    assert np.median(de_flat[seen]) < 4.0


def test_cli_refuses_bad_input(synth, tmp_path, capsys):
    session, subject = synth
    assert main(["texture", str(session), "--subject", str(subject), "--frames", "5"]) == 2
    assert "frames" in capsys.readouterr().err
    assert main(["texture", str(session), "--subject", str(tmp_path)]) == 2
    assert "subject" in capsys.readouterr().err
    bad = tmp_path / "pose.npz"
    np.savez(bad, poses=np.zeros((1, 3)))
    assert main(["texture", str(session), "--subject", str(subject), "--poses", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "pose.npz" in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_more_frames_more_coverage(small_shape_space, tmp_path):
    session, subject = _session(tmp_path, small_shape_space, "640x480", 4)
    assert main(["texture", str(session), "--subject", str(subject), "--out", str(tmp_path / "one.png")]) == 0
    one = json.loads((tmp_path / "one.json").read_text())["coverage"]
    poses = session / "gt" / "poses.npz"
    assert main(["texture", str(session), "--subject", str(subject), "--frames", "0:4", "--poses",
                 str(poses)]) == 0  # fmt: skip
    four = json.loads((subject / "texture.json").read_text())["coverage"]
    assert four["texels_common_image"] > one["texels_common_image"]
    assert four["images"] == 16
    proxy = load_proxy(subject)
    atlas = rasterise_atlas(proxy.uvs, proxy.triangles, proxy.atlas_size)
    ty, tx = np.nonzero(atlas.covered)
    pick = np.random.default_rng(1).choice(len(ty), 6000, replace=False)
    texels = np.stack([ty[pick], tx[pick]], axis=1)
    pose = np.load(poses)["poses"][0]
    truth = rgb_to_lab(true_texel_colours(session, proxy, atlas, texels, pose), np.float64)
    report = []
    for name in ("one", "texture"):
        tex = load_texture(tmp_path / f"{name}.png" if name == "one" else subject)
        cases = load_cases(tmp_path / "one_cases.png" if name == "one" else subject)
        de = delta_e_ciede2000(rgb_to_lab(tex[ty[pick], tx[pick]], np.float64), truth)
        seen = np.isin(cases[ty[pick], tx[pick]], [CASE_COMMON, CASE_BOUND])
        report.append((name, seen.mean(), np.median(de[seen]), np.median(de[~seen])))
        assert np.median(de[seen]) < 3.0  # the later frames' shading differs a little from frame 0's
    print("640x480, frames used / seen share / median CIEDE2000 seen, unseen:", report)


POSE2SIM = DATA / "capture" / "pose2sim_demo"


@pytest.mark.slow
@needs_shared("capture/pose2sim_demo")
def test_real_capture_videos_and_estimated_backgrounds(small_shape_space, tmp_path):
    """The real Pose2Sim capture: videos, cameras cropped by the codec, no clean plates.

    The subject is a made one placed by hand where ``mocap init`` put the performer of frame 0 (root
    translation and heading; limbs at rest), so this checks the plumbing on real data, not the colours.
    """
    from pipeline.body.loader import load_body

    subject = _subject(small_shape_space, tmp_path / "subject")
    doc = json.loads((subject / "subject.json").read_text())
    pose = np.zeros(25)
    pose[:6] = [-1.29, -0.09, 0.06, 3.10, -0.08, -0.03]  # from `mocap init --no-shape`, frame 0
    doc["initial_pose"] = pose.tolist()
    (subject / "subject.json").write_text(json.dumps(doc))
    assert np.allclose(load_body(subject).initial_pose, pose)
    assert main(["texture", str(POSE2SIM), "--subject", str(subject)]) == 0
    out = json.loads((subject / "texture.json").read_text())
    assert out["cameras"] == ["cam01", "cam02", "cam03", "cam04"]
    assert out["coverage"]["texels_common_image"] > 0.15
    assert out["coverage"]["binding"]["registered"] < out["coverage"]["binding"]["not_silhouette"]
    tex = load_texture(subject)
    assert tex.shape[:2] == tuple(load_proxy(subject).atlas_size)[::-1]


def test_texture_carried_to_the_full_mesh(synth, tmp_path):
    """``--full-mesh``: the full mesh with MakeHuman UVs and the transferred texture looks like the proxy."""
    from pipeline.body.loader import load_body
    from pipeline.body.skinning import skin_mesh
    from pipeline.body.subject import load_subject, subject_body_mesh
    from pipeline.io.session import Session
    from pipeline.render.raster import render_textured, render_visibility
    from pipeline.render.scene import project_vertices

    session, subject = synth
    out = tmp_path / "t.png"
    assert main(["texture", str(session), "--subject", str(subject), "--out", str(out), "--no-preview",
                 "--full-mesh", "256"]) == 0  # fmt: skip
    full_tex = load_texture(tmp_path / "t_full.png")
    assert full_tex.shape == (256, 256, 3)
    body = load_body(subject)
    proxy = load_proxy(subject)
    full = subject_body_mesh(load_subject(subject), uvs=True)
    cam = Session.open(session).cameras[0]
    pf = project_vertices(skin_mesh(full, body.initial_pose[None], body.skeleton)[0], [cam])[0]
    pp = project_vertices(body.pose_vertices(body.initial_pose[None])[0], [cam])[0]
    a = render_textured(pf, full.faces, cam.size, full.uvs, full_tex)
    b = render_textured(pp, proxy.triangles, cam.size, proxy.uvs, load_texture(out))
    both = (render_visibility(pf, full.faces, cam.size, depth=False)[0] >= 0) & (
        render_visibility(pp, proxy.triangles, cam.size, depth=False)[0] >= 0)
    de = delta_e_ciede2000(rgb_to_lab(np.clip(a[both], 0, 1), np.float64),
                           rgb_to_lab(np.clip(b[both], 0, 1), np.float64))  # fmt: skip
    assert both.sum() > 1000 and np.median(de) < 3.0, np.median(de)
