"""``mocap synth --renderer cycles`` (issue #6): Blender Cycles for real, headless, as a subprocess.

- Camera agreement: spheres at known world points, rendered by Cycles through cameras with an
  off-centre principal point, land where ``Camera.project`` puts them (blob centroids within 0.5 px)
  and cover the pixels our z-buffer rasteriser says they cover.
- A tiny session (1 frame, 2 cameras, 160x120, few samples) has the DESIGN.md section 6 layout, its
  masks (our rasteriser) agree with Cycles' own coverage of the body (IoU >= 0.98) and with the
  picture, and every ground-truth joint projects inside the silhouette.
- Differential rendering (the plate times a half-resolution ratio pair, plus a crop around the
  performer; the default) estimates the same image as rendering the whole frame at the same samples:
  the crop lands on the right pixels (a 1 px shift measured 5.7-6.9 mean abs difference on the body,
  aligned 1.4-1.5), the performer's shadow on the floor outside the crop (carried by the pair alone)
  is as deep, no overall bias.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from pipeline.camera.calibration import read_calibration
from pipeline.camera.model import Camera
from pipeline.core.errors import InputError
from pipeline.demo import DEMO_CLIP
from pipeline.evaluate.metrics import EVALUATION_JOINTS
from pipeline.io.bvh import read_bvh
from pipeline.io.joints_csv import read_joints_csv
from pipeline.io.session import Session
from pipeline.synth.cameras import RingRig
from pipeline.synth.cycles_render import (
    CyclesSettings,
    _job_arrays,
    body_masks,
    cycles_available,
    read_alpha,
    run_blender,
)
from pipeline.synth.session import SynthConfig, make_session

pytestmark = [
    pytest.mark.blender,
    pytest.mark.skipif(not cycles_available(), reason="bpy is not installed"),
]



def _sphere(centre: np.ndarray, radius: float, n_lat: int = 12, n_lon: int = 24):
    """A closed UV sphere: vertices (V, 3), faces (F, 3) counter-clockwise seen from outside."""
    lat = np.linspace(0, np.pi, n_lat + 1)[1:-1]
    lon = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    ring = np.stack(np.meshgrid(lat, lon, indexing="ij"), -1).reshape(-1, 2)
    pts = np.stack([np.sin(ring[:, 0]) * np.cos(ring[:, 1]), np.sin(ring[:, 0]) * np.sin(ring[:, 1]),
                    np.cos(ring[:, 0])], -1)
    verts = np.concatenate([[[0, 0, 1]], pts, [[0, 0, -1]]]) * radius + centre
    faces = []
    top, bottom = 0, len(verts) - 1

    def idx(i, j):
        return 1 + i * n_lon + j % n_lon

    for j in range(n_lon):
        faces.append((top, idx(0, j), idx(0, j + 1)))
        faces.append((bottom, idx(n_lat - 2, j + 1), idx(n_lat - 2, j)))
    for i in range(n_lat - 2):
        for j in range(n_lon):
            faces.append((idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)))
            faces.append((idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)))
    return verts, np.asarray(faces, dtype=np.int32)


def test_cycles_cameras_reproduce_the_camera_model(tmp_path):
    size = (160, 120)
    base = RingRig(count=2, size=size, fov=50.0).cameras()
    cams = []
    for k, cam in enumerate(base):  # principal point off the centre, different on each camera
        K = cam.K.copy()
        K[0, 2] += (-11.3, 7.6)[k]
        K[1, 2] += (6.2, -9.4)[k]
        cams.append(Camera(cam.name, size, K, np.zeros(5), cam.R, cam.t))
    centres = np.array([[0.0, 0.0, 1.0], [0.8, -0.5, 1.6], [-0.9, 0.6, 0.4]])
    parts = [_sphere(c, 0.09) for c in centres]
    verts = np.concatenate([v for v, _ in parts])
    offsets = np.cumsum([0] + [len(v) for v, _ in parts[:-1]])
    faces = np.concatenate([f + o for (_, f), o in zip(parts, offsets, strict=True)])
    job = _job_arrays(cams, faces, np.full((len(verts), 3), 0.7), verts[None], np.full((2, 3), 0.5),
                      np.full((4, 3), 0.6), CyclesSettings(samples=1, denoise=False, alpha_frames=(0,)),
                      seed=0, plates=False)
    run_blender(job, tmp_path)
    ours = body_masks(verts, faces, cams)
    for c, cam in enumerate(cams):
        alpha = read_alpha(tmp_path / "alpha" / cam.name / "000000.png") >= 128
        expected = cam.project(centres)
        n, labels, _, centroids = cv2.connectedComponentsWithStats(alpha.astype(np.uint8), connectivity=8)
        assert n - 1 == len(centres), (cam.name, n - 1)
        found = centroids[1:]
        err = np.linalg.norm(found[:, None] - expected[None], axis=-1).min(axis=0)
        assert err.max() < 0.5, (cam.name, err)
        inter = np.count_nonzero(alpha & (ours[c] > 0))
        assert inter / np.count_nonzero(alpha | (ours[c] > 0)) > 0.99, cam.name  # 1.0 measured


@pytest.fixture(scope="module")
def cycles_session(tmp_path_factory):
    out = tmp_path_factory.mktemp("cycles") / "walk"
    config = SynthConfig(
        frames=1, start=12, rig=RingRig(count=2, size=(160, 120)), renderer="cycles", seed=5,
        cycles=CyclesSettings(samples=2, alpha_frames=(0,)),
    )
    make_session(read_bvh(DEMO_CLIP), out, config=config, clip_name="12_01.bvh")
    return out


def test_cycles_session_layout_masks_and_alpha(cycles_session):
    s = Session.open(cycles_session)
    assert s.n_frames == 1 and len(s.cameras) == 2
    assert s.frame(0, 0).shape == (120, 160, 3)
    doc = json.loads((cycles_session / "gt" / "subject.json").read_text())
    assert doc["renderer"] == "cycles"
    info = doc["cycles"]
    assert info["samples"] == 2 and info["seconds_per_image"] > 0
    assert set(info["alpha_iou"]) == {"cam_0/000000", "cam_1/000000"}
    assert min(info["alpha_iou"].values()) >= 0.98, info["alpha_iou"]

    calib = read_calibration(cycles_session / "calibration.toml")
    gt = read_joints_csv(cycles_session / "gt" / "joints.csv")
    cols = [gt.names.index(j) for j in EVALUATION_JOINTS]
    for cam in calib:
        mask_path = cycles_session / "gt" / "masks" / cam.name / "000000.png"
        mask = cv2.imread(str(mask_path), cv2.IMREAD_GRAYSCALE)
        assert mask.sum() > 50 * 255
        grown = cv2.dilate((mask > 0).astype(np.uint8), np.ones((3, 3), np.uint8))
        px = np.rint(cam.project(gt.positions[0, cols])).astype(int)
        assert (grown[px[:, 1].clip(0, 119), px[:, 0].clip(0, 159)] > 0).all(), cam.name
        # the performer is where the mask says: the frame differs from the clean plate inside it
        img = cv2.imread(str(cycles_session / cam.name / "000000.png")).astype(int)
        plate = cv2.imread(str(cycles_session / "background" / f"{cam.name}.png")).astype(int)
        diff = np.abs(img - plate).max(axis=2)
        inner = cv2.erode((mask > 0).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        outer = cv2.dilate((mask > 0).astype(np.uint8), np.ones((7, 7), np.uint8)) == 0
        assert np.median(diff[inner]) > 20, cam.name
        # outside the body only noise, shadows and interreflection: small on average
        assert np.mean(diff[outer]) < 12, cam.name
        # the room is lit and textured, not flat: the plate has structure
        assert plate.std() > 10


def test_crop_box_and_weight():
    from blender_addon.synth_cycles import crop_box, crop_weight

    K = np.array([[100.0, 0, 80], [0, 100.0, 60], [0, 0, 1]])
    pts = np.array([[0.0, 0.0, 2.0], [0.2, 0.1, 2.0]])  # project to (80, 60) and (90, 65)
    assert crop_box(K, np.eye(3), np.zeros(3), pts, (160, 120), 4) == (76, 56, 95, 70)
    assert crop_box(K, np.eye(3), np.zeros(3), pts, (160, 120), 100) == (0, 0, 160, 120)
    assert crop_box(K, np.eye(3), np.array([0, 0, -2.5]), pts, (160, 120), 4) == (0, 0, 160, 120)
    assert crop_box(K, np.eye(3), np.array([5.0, 0, 0]), pts, (160, 120), 4) is None  # off to the right
    w = crop_weight((10, 0, 50, 30), (160, 120), 8)
    assert w.shape == (30, 40)
    assert np.allclose(w[15, 8:32], 1) and np.isclose(w[15, 0], 0.5 / 8) and np.isclose(w[15, -1], 0.5 / 8)
    assert np.isclose(w[0, 20], 1)  # the box touches the top of the image: no ramp there
    assert np.isclose(w[-1, 20], 0.5 / 8)


def test_differential_rendering_agrees_with_direct_rendering(tmp_path):
    from blender_addon.synth_cycles import CROP_MARGIN, crop_box

    cams = RingRig(count=2, size=(160, 120), fov=50.0).cameras()
    parts = [_sphere(np.array([0.0, 0.0, 0.35]), 0.35, 16, 32),  # two spheres on the floor, stacked
             _sphere(np.array([0.15, 0.1, 1.05]), 0.3, 16, 32)]
    verts = np.concatenate([v for v, _ in parts])
    faces = np.concatenate([parts[0][1], parts[1][1] + len(parts[0][0])])
    job = _job_arrays(cams, faces, np.tile([0.8, 0.3, 0.2], (len(verts), 1)), verts[None],
                      np.array([[0.6, 0.58, 0.55], [0.4, 0.4, 0.42]]), np.full((4, 3), 0.7),
                      CyclesSettings(samples=8), seed=3, plates=True)
    timing = run_blender(job, tmp_path / "differential")
    assert timing["mode"] == "differential" and 0 < min(timing["crop_fraction"]) < 0.5
    job["differential"] = np.int64(0)
    assert run_blender(job, tmp_path / "direct")["mode"] == "direct"
    masks = body_masks(verts, faces, cams)
    for c, cam in enumerate(cams):
        def load(kind, *name):
            return cv2.imread(str(tmp_path.joinpath(kind, *name))).astype(float)

        diff, direct = load("differential", cam.name, "000000.png"), load("direct", cam.name, "000000.png")
        plate = load("direct", "background", f"{cam.name}.png")
        body = masks[c] > 0
        assert np.abs(diff - direct).mean() < 3.0, cam.name  # 1.9-2.0 measured: the two renders' noise
        assert abs((diff - direct).mean()) < 1.0, cam.name  # -0.1 to -0.2 measured
        assert np.abs(diff - direct)[body].mean() < 3.0, cam.name  # 1.4-1.5 measured
        # the spheres' shadows and reflections outside the crop, where only the pair carries them
        x0, y0, x1, y1 = crop_box(cam.K, cam.R, cam.t, verts, cam.size, CROP_MARGIN)
        shadow = np.abs(direct - plate).max(axis=2) > 4
        shadow[y0:y1, x0:x1] = False
        assert shadow.sum() > 300, (cam.name, shadow.sum())
        depth_direct, depth_diff = (direct - plate)[shadow].mean(), (diff - plate)[shadow].mean()
        # measured -5.9 / -5.8 and -18.5 / -19.8; without the pair's effect (plate only) -5.9 / -0.7
        assert depth_direct < -3 and abs(depth_diff - depth_direct) < 0.25 * abs(depth_direct), cam.name


def test_cycles_floor_patterns(tmp_path):
    """``plain`` is one colour (only the soft scuff noise), ``planks`` boards of different shades."""
    cams = RingRig(count=1, size=(96, 72), fov=50.0).cameras()
    verts, faces = _sphere(np.array([0.0, 0.0, 1.0]), 0.1)
    wood = np.array([[0.66, 0.50, 0.34], [0.50, 0.36, 0.24]])
    floors = {}
    for pattern in ("plain", "planks"):
        tiles = np.stack([wood[0], wood[0]]) if pattern == "plain" else wood
        job = _job_arrays(cams, faces, np.full((len(verts), 3), 0.7), verts[None], tiles,
                          np.full((4, 3), 0.7), CyclesSettings(samples=2), seed=0, plates=True,
                          floor_pattern=pattern)
        assert str(job["floor_pattern"]) == pattern
        run_blender(job, tmp_path / pattern)
        plate = cv2.imread(str(tmp_path / pattern / "background" / "cam_0.png")).astype(float)
        floors[pattern] = plate[48:70, 8:88]  # the lower part of the ring camera's view is floor
    # the local variation (minus a blur: the lights' slow fall-off is not texture)
    spread = {p: float(np.std(g - cv2.GaussianBlur(g, (0, 0), 3.0)))
              for p, g in ((p, f.mean(axis=2)) for p, f in floors.items())}
    assert spread["planks"] > 2.0 * spread["plain"], spread
    with pytest.raises(InputError, match="floor"):
        _job_arrays(cams, faces, np.full((len(verts), 3), 0.7), verts[None], wood, np.full((4, 3), 0.7),
                    CyclesSettings(), seed=0, plates=True, floor_pattern="carpet")
