"""Person masks in the session format (SESSION/masks/<cam>/<frame:06d>.png) and ``--silhouettes``."""

import cv2
import numpy as np
import pytest

from pipeline.camera.calibration import write_calibration
from pipeline.cli import main
from pipeline.core.errors import InputError
from pipeline.io.session import Session
from pipeline.observe.observations import ObservationConfig, Observer
from pipeline.synth.cameras import RingRig

W, H, FRAMES = 64, 48, 3


def _png(path, img):
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), img)


def _person(frame):
    m = np.zeros((H, W), np.uint8)
    m[10:40, 4 + 20 * frame : 18 + 20 * frame] = 255  # moves on: the temporal median is the plate
    return m


@pytest.fixture
def session_dir(tmp_path):
    """Two cameras, three frames; cam_0 has masks, cam_1 a clean plate."""
    rig = RingRig(count=2, size=(W, H))
    write_calibration(tmp_path / "calibration.toml", rig.calibration(fps=30.0))
    rng = np.random.default_rng(0)
    plate = rng.integers(60, 200, (H, W, 3), dtype=np.uint8)
    for cam in ("cam_0", "cam_1"):
        for f in range(FRAMES):
            img = plate.copy()
            img[_person(f) > 0] = (200, 30, 40)
            _png(tmp_path / cam / f"{f:06d}.png", img)
    _png(tmp_path / "background" / "cam_1.png", plate)
    for f in range(FRAMES):
        _png(tmp_path / "masks" / "cam_0" / f"{f:06d}.png", _person(f))
    return tmp_path


def test_masks_are_found_and_read(session_dir):
    s = Session.open(session_dir)
    assert s.has_masks("cam_0") and not s.has_masks("cam_1")
    assert sorted(s.mask_paths[0]) == [0, 1, 2]
    m = s.mask("cam_0", 2)
    assert m.dtype == bool and m.shape == (H, W)
    np.testing.assert_array_equal(m, _person(2) > 127)
    # 8-bit grey, > 127 is the person: 127 is not, 128 is
    grey = np.full((H, W), 127, np.uint8)
    grey[0, 0] = 128
    _png(session_dir / "masks" / "cam_0" / "000001.png", grey)
    m1 = Session.open(session_dir).mask(0, 1)
    assert m1.sum() == 1 and m1[0, 0]


def test_mask_of_the_wrong_size_is_refused_naming_file_and_frame(session_dir, capsys):
    _png(session_dir / "masks" / "cam_0" / "000001.png", np.zeros((H, W + 2), np.uint8))
    with pytest.raises(InputError, match=r"frame 1: mask is 66x48 but camera cam_0 frames are 64x48") as e:
        Session.open(session_dir)
    assert "masks/cam_0/000001.png" in str(e.value)
    # the CLI: one line, exit 2, nothing written
    out = session_dir / "SUBJECT"
    assert main(["init", str(session_dir), "--out", str(out), "--body", "capsule"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "000001.png" in err[0] and "frame 1" in err[0]
    assert not out.exists()


def test_missing_mask_frames_are_refused_before_work(session_dir):
    (session_dir / "masks" / "cam_0" / "000001.png").unlink()
    s = Session.open(session_dir)  # a folder may cover part of the clip (segment --frames A:B)
    s.check_masks(0, [0, 2])
    with pytest.raises(InputError, match=r"frame 1: mask missing") as e:
        s.check_masks(0, range(FRAMES))
    assert "masks/cam_0/000001.png" in str(e.value)
    obs = Observer(s, ObservationConfig(long_side=W, smooth_radius=0.0))
    with pytest.raises(InputError, match="frame 1"):
        obs.check_frames(range(FRAMES))
    with pytest.raises(InputError, match="frame 1"):
        obs.observe(1)
    # an empty masks folder is refused outright
    for f in (0, 2):
        (session_dir / "masks" / "cam_0" / f"{f:06d}.png").unlink()
    with pytest.raises(InputError, match="holds no masks"):
        Session.open(session_dir)


def test_silhouette_sources_auto_masks_background(session_dir):
    s = Session.open(session_dir)
    cfg = dict(long_side=W, smooth_radius=0.0)
    auto = Observer(s, ObservationConfig(**cfg))
    assert auto.sources == ["masks", "plate"]
    bg = Observer(s, ObservationConfig(silhouettes="background", **cfg))
    assert bg.sources == ["median", "plate"]
    with pytest.raises(InputError, match="camera cam_1 has no masks"):
        Observer(s, ObservationConfig(silhouettes="masks", **cfg))
    with pytest.raises(InputError, match="silhouettes"):
        ObservationConfig(silhouettes="mask")
    # auto: cam_0's silhouette is its mask (here the mask is deliberately not the image's person)
    _png(session_dir / "masks" / "cam_0" / "000002.png", _person(0))
    auto = Observer(Session.open(session_dir), ObservationConfig(**cfg))
    obs = auto.observe(2, colour=False)
    np.testing.assert_array_equal(obs.masks[0], _person(0) > 0)
    truth = _person(2) > 0
    assert (obs.masks[1] & truth).sum() / (obs.masks[1] | truth).sum() > 0.95  # background subtraction
    rep = auto.silhouette_report()
    assert rep["silhouettes"] == "auto"
    assert rep["cameras"]["cam_0"] == {"source": "masks"}
    assert rep["cameras"]["cam_1"]["source"] == "plate" and 0 <= rep["cameras"]["cam_1"]["shadow_removed"] < 1
    # background: masks ignored; the median of three frames of a moving person is the plate
    obs_bg = Observer(Session.open(session_dir), ObservationConfig(silhouettes="background", **cfg)).observe(
        2
    )
    assert (obs_bg.masks[0] & truth).sum() / (obs_bg.masks[0] | truth).sum() > 0.8
