"""The needle body on a synthetic session: fit_needle_subject (mocap init --body needle) and tracking."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pipeline.body.loader import load_body
from pipeline.demo import DEMO_CLIP
from pipeline.io.bvh import read_bvh
from pipeline.synth.cameras import RingRig
from pipeline.synth.session import SynthConfig, make_session
from pipeline.track.needle_init import fit_needle_subject
from pipeline.track.run import track_session
from pipeline.track.tracker import TrackConfig


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    out = tmp_path_factory.mktemp("needle") / "walk"
    config = SynthConfig(frames=2, start=20, rig=RingRig(size=(200, 150)), seed=3)
    return make_session(read_bvh(DEMO_CLIP), out, config=config)


@pytest.fixture(scope="module")
def fitted(session, tmp_path_factory):
    pose = np.load(session / "gt" / "poses.npz")["poses"][0]
    truth = load_body(session / "gt" / "subject")
    out = tmp_path_factory.mktemp("subject") / "needle"
    result = fit_needle_subject(
        session, 0, pose, skeleton=truth.skeleton, method="lm", long_side=200, out=out
    )
    return result, out, pose


def test_fit_from_the_session_observations_saves_a_needle_subject(fitted, session):
    result, out, pose = fitted
    xor = result.xor_per_view
    assert len(xor) == 4  # one count per view
    # (uniform needles per disk make the torso round: the continuous fit need not beat the elliptic
    # starting profile on the whole body, only come close to the silhouettes)
    body = load_body(out)
    assert body.kind == "needle"
    np.testing.assert_allclose(body.initial_pose, pose)
    doc = json.loads((out / "subject.json").read_text())
    assert doc["body"] == "needle" and doc["fit"]["stages"][0]["xor_after"] == xor
    # the fitted body covers the observed silhouettes closely (background subtraction, 200x150)
    masks = np.stack(list(_true_masks(session)))
    assert sum(xor) < 0.25 * masks.sum()


def _true_masks(session: Path):
    import cv2

    from pipeline.observe.observations import tracking_size

    for cam in ("cam_0", "cam_1", "cam_2", "cam_3"):
        m = cv2.imread(str(session / "gt" / "masks" / cam / "000000.png"), cv2.IMREAD_GRAYSCALE)
        yield cv2.resize(m, tracking_size(m.shape[::-1], 200), interpolation=cv2.INTER_AREA) > 127


def test_mocap_track_accepts_a_needle_subject(fitted, session, tmp_path):
    _, out, _ = fitted
    report = track_session(session, out, tmp_path, TrackConfig(particles=20, layers=3, long_side=200, seed=1),
                           frames="0:2")  # fmt: skip
    assert json.loads((tmp_path / "report.json").read_text())["body"] == "needle"
    assert (tmp_path / "motion.bvh").is_file()
    assert report["evaluation"]["mpjpe_mean_mm"] < 120.0


@pytest.mark.slow
def test_needles_fit_a_makehuman_silhouette(small_shape_space, tmp_path):
    """The data-driven body's silhouette (full MakeHuman mesh) fitted by needles; XOR reported per view."""
    from pipeline.body.needle import needle_layout
    from pipeline.body.needle_fit import PosedNeedles, fit_needles, xor_per_view
    from pipeline.body.subject import make_subject, save_subject
    from pipeline.render.raster import render_silhouette
    from pipeline.render.scene import project_vertices

    save_subject(make_subject(small_shape_space, {"height": 1.75}), tmp_path / "mh")
    truth = load_body(tmp_path / "mh", mesh="full")
    cams = RingRig(size=(320, 240)).cameras()
    pose = truth.skeleton.zero_pose()
    masks = render_silhouette(project_vertices(truth.pose_vertices(pose[None]), cams), truth.mesh.faces,
                              (320, 240))[0]  # fmt: skip
    layout = needle_layout(truth.skeleton)
    L, infos = fit_needles(layout, pose, cams, masks, method="powell")
    before, after = infos[0].xor_before, infos[0].xor_after
    assert len(after) == 4 and after == xor_per_view(PosedNeedles(layout, pose, cams).silhouettes(L), masks)
    assert sum(after) < 0.7 * sum(before)
    assert sum(after) < 0.12 * masks.sum()  # the residual non-overlap is a few percent of the silhouette


def test_bench_needle_reports_xor_and_speed(session, tmp_path, capsys):
    from pipeline.cli import main

    out = tmp_path / "bench.json"
    assert main(["bench", "needle", "--session", str(session), "--methods", "lm",
                 "--overlay", str(tmp_path / "ov"), "--json", str(out)]) == 0  # fmt: skip
    record = json.loads(out.read_text())
    assert len(record["fits"]["lm"]["xor_per_view"]) == 4
    assert record["bodies"][0]["xor_per_view"] == [0, 0, 0, 0]  # the capsule body rendered the session
    assert (tmp_path / "ov" / "needle_lm_xor.png").is_file()
    assert "CPU / powell" in capsys.readouterr().out
