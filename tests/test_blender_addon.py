"""The Blender add-on, run for real in bpy 5.0.1 (headless): registration, cameras, motion import/export.

Oracles: the pipeline's own camera model (``Camera.project``) against Blender's camera matrices
(``Object.calc_matrix_camera`` and ``matrix_world``); the pipeline's FK (``forward_kinematics``) against
Blender's pose-bone heads; Blender's armature modifier (evaluated mesh) against linear blend skinning
written out by hand.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest
from shared_folder import SHARED_DATA, needs_shared

pytestmark = pytest.mark.blender
bpy = pytest.importorskip("bpy")

import blender_helpers  # noqa: E402

import blender_addon  # noqa: E402
from blender_addon import adapters, backend, rigdata  # noqa: E402

DATA = SHARED_DATA
ROT = ("Zrotation", "Xrotation", "Yrotation")


_registered = blender_helpers.registered
addon, scene = blender_helpers.addon, blender_helpers.scene  # the fixtures, for this module's tests


def _skeleton():
    from pipeline.io.motion import Joint, Skeleton

    pos = ("Xposition", "Yposition", "Zposition")
    joints = [
        Joint("Hips", -1, [0, 95, 0], pos + ROT),
        Joint("Spine1", 0, [0, 25, 2], ROT),
        Joint("Head", 1, [0, 35, 3], ROT, end_site=[0, 18, 0]),
        Joint("LeftUpLeg", 0, [9, -6, 0], ROT),
        Joint("LeftLeg", 3, [0, -42, 1], ROT, end_site=[0, -40, -2]),
        Joint("RightUpLeg", 0, [-9, -6, 0], ("Yrotation", "Xrotation", "Zrotation")),
        Joint("RightLeg", 5, [0, -42, 1], ROT, end_site=[0, -40, -2]),
    ]
    return Skeleton(tuple(joints), scale=0.01)


def _motion(frames: int = 12, seed: int = 0):
    from pipeline.io.motion import Motion

    rng = np.random.default_rng(seed)
    sk = _skeleton()
    values = rng.uniform(-50.0, 50.0, (frames, sk.num_channels))
    values[:, :3] = np.array([0.0, 95.0, 0.0]) + rng.uniform(-30, 30, (frames, 3))
    return Motion(sk, values, 1.0 / 30.0)


def _skinned_box_mesh(names, heads, tails) -> bpy.types.Object:
    """A mesh with 8 vertices around every bone, each fully weighted to that bone's vertex group."""
    verts, groups = [], []
    for j, _ in enumerate(names):
        mid = 0.5 * (heads[j] + tails[j])
        for corner in np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).T.reshape(-1, 3):
            verts.append(mid + 0.03 * corner)
            groups.append(j)
    mesh = bpy.data.meshes.new("Skin")
    mesh.from_pydata([v.tolist() for v in verts], [], [])
    ob = bpy.data.objects.new("Skin", mesh)
    bpy.context.scene.collection.objects.link(ob)
    for j, name in enumerate(names):
        g = ob.vertex_groups.new(name=name)
        g.add([i for i, gj in enumerate(groups) if gj == j], 1.0, "REPLACE")
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    ob.select_set(True)
    bpy.context.view_layer.objects.active = ob
    ob["groups"] = groups
    return ob


def _check_skinning(mesh_ob, arm_ob, frames) -> float:
    """Largest distance (m) between Blender's deformed vertices and ``P_b B_b^-1 v`` by hand."""
    rest = np.array([v.co[:] for v in mesh_ob.data.vertices])
    groups = list(mesh_ob["groups"])
    names = [g.name for g in mesh_ob.vertex_groups]
    worst = 0.0
    for f in frames:
        bpy.context.scene.frame_set(int(f))
        dg = bpy.context.evaluated_depsgraph_get()
        ev = mesh_ob.evaluated_get(dg)
        got = np.array([v.co[:] for v in ev.to_mesh().vertices])
        ev.to_mesh_clear()
        for i, j in enumerate(groups):
            pb = arm_ob.pose.bones[names[j]]
            M = np.array(pb.matrix) @ np.linalg.inv(np.array(pb.bone.matrix_local))
            want = M[:3, :3] @ rest[i] + M[:3, 3]
            worst = max(worst, float(np.linalg.norm(got[i] - want)))
        moved = np.abs(got - rest).max()
        assert moved > 1e-3, f"frame {f}: the mesh did not deform"
    return worst


# ------------------------------------------------------------------ registration


def test_register_unregister_twice():
    was = _registered()
    if was:
        blender_addon.unregister()
    for _ in range(2):
        blender_addon.register()
        assert _registered() and hasattr(bpy.types, "MOCAP_OT_import_amc")
        assert hasattr(bpy.types, "MOCAP_PT_main") and hasattr(bpy.types, "MOCAP_PT_io")
        assert bpy.context.scene.mocap.track.particles == 200
        menus = (bpy.types.TOPBAR_MT_file_import, bpy.types.TOPBAR_MT_file_export)
        assert blender_addon.io_motion.menu_import in menus[0]._dyn_ui_initialize()
        assert blender_addon.io_motion.menu_export in menus[1]._dyn_ui_initialize()
        blender_addon.unregister()
        assert not _registered() and not hasattr(bpy.types, "MOCAP_OT_import_amc")
        assert blender_addon.io_motion.menu_import not in menus[0]._dyn_ui_initialize()
    if was:
        blender_addon.register()


def test_every_panel_sits_in_the_mocap_tab(addon):
    """The sub-panels take their place from one mixin (ui.MocapSubPanel): each registered panel is in
    the 3D view's side bar, tab Mocap, and each but the main one is a child of the main panel."""
    panels = [getattr(bpy.types, n) for n in dir(bpy.types) if n.startswith("MOCAP_PT_")]
    names = {p.bl_idname for p in panels}
    assert {"MOCAP_PT_main", "MOCAP_PT_session", "MOCAP_PT_subject", "MOCAP_PT_track", "MOCAP_PT_io",
            "MOCAP_PT_retarget", "MOCAP_PT_clean"} <= names  # fmt: skip
    for p in panels:
        assert (p.bl_space_type, p.bl_region_type, p.bl_category) == ("VIEW_3D", "UI", "Mocap"), p.bl_idname
        assert getattr(p, "bl_parent_id", "") == ("" if p.bl_idname == "MOCAP_PT_main" else "MOCAP_PT_main")


def test_manifest_follows_extension_rules():
    import tomllib

    root = Path(blender_addon.__file__).parent
    m = tomllib.loads((root / "blender_manifest.toml").read_text())
    assert m["schema_version"] == "1.0.0" and m["type"] == "add-on"
    assert m["blender_version_min"] == "4.2.0" and m["license"] == ["SPDX:GPL-3.0-or-later"]
    assert m["permissions"]["files"]
    for path in root.rglob("*.py"):
        text = path.read_text()
        assert "sys.path" not in text.replace("no sys.path", ""), f"{path}: sys.path edit in the add-on"
        assert "pip install" not in text, path


# ------------------------------------------------------------------ cameras


def _test_cameras():
    from pipeline.camera.model import Camera

    a = Camera.look_at([4.0, -3.0, 1.6], [0.0, 0.0, 1.0], size=(640, 480), name="cam_a")
    K = np.array([[820.0, 0.0, 291.3], [0.0, 820.0, 262.8], [0.0, 0.0, 1.0]])  # off-centre
    a = dataclasses.replace(a, K=K)
    b = Camera.look_at([-2.5, 3.5, 2.2], [0.2, 0.1, 0.9], size=(480, 720), name="cam_b")
    Kb = np.array([[900.0, 0.0, 228.0], [0.0, 860.0, 377.5], [0.0, 0.0, 1.0]])  # portrait, fx != fy
    return [a, dataclasses.replace(b, K=Kb)]


def _blender_project(cam_ob, points: np.ndarray) -> np.ndarray:
    """Pixels (our convention: centres at integers) of world points through Blender's own matrices."""
    scene = bpy.context.scene
    w, h = scene.render.resolution_x, scene.render.resolution_y
    dg = bpy.context.evaluated_depsgraph_get()
    P = np.array(cam_ob.calc_matrix_camera(dg, x=w, y=h, scale_x=scene.render.pixel_aspect_x,
                                           scale_y=scene.render.pixel_aspect_y))
    V = np.linalg.inv(np.array(cam_ob.matrix_world))
    hom = np.c_[points, np.ones(len(points))] @ (P @ V).T
    ndc = hom[:, :2] / hom[:, 3:4]
    return np.c_[(ndc[:, 0] + 1) / 2 * w - 0.5, (1 - ndc[:, 1]) / 2 * h - 0.5]


def test_cameras_project_like_the_camera_model(scene, tmp_path):
    from pipeline.camera.calibration import Calibration, write_calibration

    cams = _test_cameras()
    write_calibration(tmp_path / "calibration.toml", Calibration(tuple(cams), {"fps": 25.0}))
    scene.mocap.session.calibration_path = str(tmp_path / "calibration.toml")
    assert bpy.ops.mocap.open_session() == {"FINISHED"}
    assert scene.render.fps / scene.render.fps_base == pytest.approx(25.0)
    rng = np.random.default_rng(1)
    points = rng.uniform([-0.8, -0.8, 0.0], [0.8, 0.8, 2.0], (200, 3))
    for cam in cams:
        assert bpy.ops.mocap.look_through(camera=cam.name) == {"FINISHED"}
        assert (scene.render.resolution_x, scene.render.resolution_y) == cam.size
        ours = cam.project(points)
        theirs = _blender_project(bpy.data.objects[cam.name], points)
        err = np.abs(ours - theirs).max()
        assert err < 0.5, f"{cam.name}: Blender's camera is {err:.3f} px away from our model"
        assert err < 1e-2  # in practice float32 rounding only


def test_open_session_shows_footage(scene, tmp_path):
    import cv2

    from pipeline.camera.calibration import Calibration, write_calibration

    cams = _test_cameras()
    write_calibration(tmp_path / "calibration.toml", Calibration(tuple(cams)))
    for cam in cams:
        (tmp_path / cam.name).mkdir()
        for f in range(3):
            img = np.full((cam.height, cam.width, 3), 40 * f, np.uint8)
            cv2.imwrite(str(tmp_path / cam.name / f"{f:06d}.png"), img)
    scene.mocap.session.session_dir = str(tmp_path)
    assert bpy.ops.mocap.open_session() == {"FINISHED"}
    for cam in cams:
        data = bpy.data.objects[cam.name].data
        assert data.show_background_images and len(data.background_images) == 1
        bg = data.background_images[0]
        assert bg.image.source == "SEQUENCE" and bg.image_user.frame_duration == 3
        assert tuple(bg.image.size) == cam.size


# ------------------------------------------------------------------ motions


def test_armature_heads_follow_fk_and_drive_a_skinned_mesh(scene):
    from pipeline.io.motion_fk import forward_kinematics

    motion = _motion(frames=10)
    rig = rigdata.rig_from_motion(motion)
    mesh = _skinned_box_mesh(rig.names, rig.rest_heads, rig.rest_tails)
    arm = adapters.build_armature(bpy.context, rig, frame_start=1)
    assert adapters.attach_mesh(mesh, arm) == (len(rig.names), len(rig.names))
    assert (scene.frame_start, scene.frame_end, scene.render.fps) == (1, 10, 30)
    heads = adapters.pose_bone_heads(bpy.context, arm, range(1, 11), rig.names)
    err = np.abs(heads - forward_kinematics(motion.skeleton, motion.values)).max()
    assert err < 1e-5, f"pose-bone heads {err * 1000:.4f} mm from FK"
    assert _check_skinning(mesh, arm, [1, 4, 10]) < 1e-5
    # and back: armature -> arrays -> BVH-style motion reproduces the FK
    back = rigdata.motion_from_rig(adapters.armature_to_rig(bpy.context, arm))
    fk_back = forward_kinematics(back.skeleton, back.values)
    assert np.abs(fk_back - heads).max() < 1e-5


@pytest.mark.parametrize("fmt", ["bvh", "amc"])
def test_import_our_files_heads_match_fk_every_frame(scene, tmp_path, fmt):
    from pipeline.io.asf_amc import read_amc, write_asf_amc
    from pipeline.io.bvh import read_bvh, write_bvh
    from pipeline.io.motion_fk import forward_kinematics

    motion = _motion(frames=15, seed=2)
    if fmt == "bvh":
        path = tmp_path / "take.bvh"
        write_bvh(path, motion)
        again = read_bvh(path)
    else:
        path = tmp_path / "take.amc"
        write_asf_amc(tmp_path / "take.asf", path, motion)
        again = read_amc(path)
    fk = forward_kinematics(again.skeleton, again.values)
    rig = rigdata.rig_from_motion(again)
    mesh = _skinned_box_mesh(rig.names, rig.rest_heads, rig.rest_tails)
    op = bpy.ops.mocap.import_bvh if fmt == "bvh" else bpy.ops.mocap.import_amc
    assert op(filepath=str(path), frame_start=1) == {"FINISHED"}
    arm = bpy.context.view_layer.objects.active
    assert arm.type == "ARMATURE" and mesh.modifiers[0].object == arm
    assert (scene.frame_start, scene.frame_end) == (1, 15)
    heads = adapters.pose_bone_heads(bpy.context, arm, range(1, 16), again.skeleton.names)
    err = np.abs(heads - fk).max()
    assert err < 1e-3, f"{fmt}: pose-bone heads {err * 1000:.3f} mm from our FK"
    # the named joints are where the written motion put them (the ASF adds connector bones)
    src = forward_kinematics(motion.skeleton, motion.values)
    for j, name in enumerate(motion.skeleton.names):
        if name in again.skeleton.names:
            k = again.skeleton.names.index(name)
            assert np.abs(heads[:, k] - src[:, j]).max() < 1e-3, name
    assert _check_skinning(mesh, arm, [1, 8, 15]) < 1e-5


def test_export_bvh_and_asf_amc_round_trip(scene, tmp_path):
    from pipeline.io.asf_amc import read_amc
    from pipeline.io.bvh import read_bvh
    from pipeline.io.motion_fk import forward_kinematics

    rig = rigdata.rig_from_motion(_motion(frames=8, seed=3))
    arm = adapters.build_armature(bpy.context, rig, frame_start=1)
    scene.frame_end = 50  # the export follows the action's 8 frames, not the scene's range
    heads = adapters.pose_bone_heads(bpy.context, arm, range(1, 9), rig.names)
    assert bpy.ops.mocap.export_bvh(filepath=str(tmp_path / "out.bvh")) == {"FINISHED"}
    assert bpy.ops.mocap.export_amc(filepath=str(tmp_path / "out.amc")) == {"FINISHED"}
    assert read_bvh(tmp_path / "out.bvh").fps == pytest.approx(30.0)  # an AMC has no frame rate
    for m in (read_bvh(tmp_path / "out.bvh"), read_amc(tmp_path / "out.amc")):
        fk = forward_kinematics(m.skeleton, m.values)
        assert m.num_frames == 8
        for j, name in enumerate(rig.names):
            k = m.skeleton.names.index(name) if j else 0  # the ASF root is called "root"
            assert np.abs(fk[:, k] - heads[:, j]).max() < 1e-3, name


@needs_shared("cmu/01_01.amc")
def test_cmu_asf_amc_slice_imports_and_plays(scene):
    from pipeline.io.asf_amc import read_amc
    from pipeline.io.motion_fk import forward_kinematics

    # CMU's AMC files do not state their rate (120 fps); without it the scene's rate is taken (#17)
    assert bpy.ops.mocap.import_amc(filepath=str(DATA / "cmu" / "01_01.amc"), file_frame_start=100,
                                    file_frame_end=160, frame_start=1, fps=120.0) == {"FINISHED"}
    arm = bpy.context.view_layer.objects.active
    assert (scene.frame_start, scene.frame_end, scene.render.fps) == (1, 60, 120)
    m = read_amc(DATA / "cmu" / "01_01.amc").frames(100, 160)
    fk = forward_kinematics(m.skeleton, m.values)
    frames = [1, 20, 40, 60]
    heads = adapters.pose_bone_heads(bpy.context, arm, frames, m.skeleton.names)
    assert np.abs(heads - fk[np.array(frames) - 1]).max() < 1e-3
    assert np.linalg.norm(heads[-1] - heads[0], axis=-1).max() > 0.05  # it moves


@needs_shared("cmu/12_01.bvh")
def test_cmu_bvh_imports_and_plays(scene):
    from pipeline.io.bvh import read_bvh
    from pipeline.io.motion_fk import forward_kinematics

    assert bpy.ops.mocap.import_bvh(filepath=str(DATA / "cmu" / "12_01.bvh")) == {"FINISHED"}
    arm = bpy.context.view_layer.objects.active
    m = read_bvh(DATA / "cmu" / "12_01.bvh")
    assert (scene.frame_start, scene.frame_end) == (1, m.num_frames)
    assert scene.render.fps / scene.render.fps_base == pytest.approx(m.fps, rel=1e-3)
    fk = forward_kinematics(m.skeleton, m.values)
    frames = np.linspace(1, m.num_frames, 6).astype(int)
    heads = adapters.pose_bone_heads(bpy.context, arm, frames, m.skeleton.names)
    assert np.abs(heads - fk[frames - 1]).max() < 1e-3
    assert np.linalg.norm(heads[-1, 0] - heads[0, 0]) > 0.5  # the walk travels


# ------------------------------------------------------------------ operators refuse cleanly


def _error_of(op, *args, **kw) -> str:
    with pytest.raises(RuntimeError) as info:
        op(*args, **kw)
    return str(info.value)


def test_operators_refuse_bad_input_with_one_clear_report(scene, tmp_path):
    missing = str(tmp_path / "no_such_session")
    m = scene.mocap
    m.session.session_dir = missing
    m.subject.subject_dir = str(tmp_path / "subject")
    m.track.out_dir = str(tmp_path / "out")
    assert "no_such_session" in _error_of(bpy.ops.mocap.track)
    assert "no_such_session" in _error_of(bpy.ops.mocap.fit_subject)
    assert "no_such_session" in _error_of(bpy.ops.mocap.open_session)
    assert "subject.json" in _error_of(bpy.ops.mocap.make_subject, from_folder=True)
    m.subject.shape_space_path = str(tmp_path / "none.npz")
    assert "shape-space build" in _error_of(bpy.ops.mocap.load_shape_space)
    assert "no such file" in _error_of(bpy.ops.mocap.import_bvh, filepath=str(tmp_path / "x.bvh"))
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 nan\n")
    assert "bad.bvh" in _error_of(bpy.ops.mocap.import_bvh, filepath=str(bad))
    assert "poll" in _error_of(bpy.ops.mocap.export_bvh, filepath=str(tmp_path / "o.bvh"))
    assert not backend.JOBS


def test_worker_subprocess_matches_in_process(tmp_path):
    """The path used when the pipeline lives in another Python: same arrays as in-process."""
    from pipeline.io.bvh import write_bvh

    write_bvh(tmp_path / "a.bvh", _motion(frames=4))
    backend.run_worker(sys.executable, ["read-motion", str(tmp_path / "a.bvh"), str(tmp_path / "a.npz")])
    sub = rigdata.RigArrays.load(str(tmp_path / "a.npz"))
    direct = rigdata.read_motion(str(tmp_path / "a.bvh"))
    assert sub.names == direct.names and np.allclose(sub.positions, direct.positions, atol=1e-12)
    from pipeline.camera.calibration import Calibration, write_calibration

    write_calibration(tmp_path / "calibration.toml", Calibration(tuple(_test_cameras())))
    backend.run_worker(sys.executable, ["read-cameras", str(tmp_path), str(tmp_path / "c.npz")])
    cams = rigdata.CameraArrays.load(str(tmp_path / "c.npz"))
    assert cams.names == ("cam_a", "cam_b") and np.allclose(cams.K[1], _test_cameras()[1].K)
    with pytest.raises(backend.BackendError, match="no_file"):
        backend.run_worker(sys.executable, ["read-motion", str(tmp_path / "no_file.bvh"), "b.npz"])


def test_pipeline_job_reports_the_cli_error_line(tmp_path):
    argv = ["convert", str(tmp_path / "missing.bvh"), str(tmp_path / "o.csv")]
    job = backend.PipelineJob(sys.executable, argv, str(tmp_path / "job.log"))
    assert job.wait(120) != 0
    assert "missing.bvh" in job.error() or "not available" in job.error()
    assert (tmp_path / "job.log").read_text().startswith(sys.executable)


# ------------------------------------------------------------------ packaging and batch scripts

ROOT = Path(__file__).resolve().parents[1]


def _script(name: str):
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"_script_{name}", ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_built_zip_installs_and_enables_as_an_extension(tmp_path):
    """scripts/build_addon.py runs Blender's own extension builder; the zip installs and registers."""
    import os
    import subprocess

    builder = _script("build_addon")
    assert builder.find_blender_ext() is not None  # bpy ships Blender's extension CLI
    assert builder.main(["--output-dir", str(tmp_path)]) == 0
    zips = list(tmp_path.glob("mocap-*.zip"))
    assert len(zips) == 1
    import zipfile

    (tmp_path / "ours").mkdir()
    ours = builder.zip_here(builder.SOURCE, str(tmp_path / "ours"), builder.check_manifest(builder.SOURCE))
    with zipfile.ZipFile(zips[0]) as a, zipfile.ZipFile(ours) as b:  # the fallback packs the same files
        assert sorted(a.namelist()) == sorted(b.namelist()) and "blender_manifest.toml" in a.namelist()
    code = (
        "import bpy, sys, addon_utils\n"
        "bpy.ops.wm.read_factory_settings(use_empty=True)\n"
        f"r = bpy.ops.extensions.package_install_files(filepath={str(zips[0])!r}, repo='user_default',"
        " enable_on_install=True)\n"
        "assert r == {'FINISHED'}, r\n"
        "assert hasattr(bpy.types.Scene, 'mocap') and hasattr(bpy.types, 'MOCAP_OT_track')\n"
        "mod = sys.modules['bl_ext.user_default.mocap']\n"
        "print('CACHE', mod.preferences.cache_folder(bpy.context, 'x'))\n"
        "addon_utils.disable('bl_ext.user_default.mocap')\n"
        "assert not hasattr(bpy.types.Scene, 'mocap')\n"
    )
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env)
    assert run.returncode == 0, run.stderr[-2000:]
    cache = next(line for line in run.stdout.splitlines() if line.startswith("CACHE")).split(" ", 1)[1]
    assert cache.startswith(str(tmp_path / "user")) and "mocap" in cache  # extension_path_user


def test_track_script_refuses_bad_input_with_one_line(tmp_path):
    import subprocess

    run = subprocess.run([sys.executable, str(ROOT / "scripts" / "track.py"), str(tmp_path / "nope"),
                          "--subject", str(tmp_path), "--out", str(tmp_path / "out")],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2
    lines = [ln for ln in run.stderr.splitlines() if ln.strip() and not ln.startswith(("INFO", "WARNING"))]
    assert len(lines) == 1 and "nope" in lines[0] and lines[0].startswith("track.py: error:"), run.stderr


def test_track_script_assembles_a_blend(scene, tmp_path):
    """--blend: cameras with footage and the tracked motion in a saved .blend (tracking itself skipped)."""
    import cv2

    from pipeline.camera.calibration import Calibration, write_calibration
    from pipeline.io.bvh import write_bvh

    track_script = _script("track")
    session, out = tmp_path / "session", tmp_path / "out"
    session.mkdir()
    out.mkdir()
    cams = _test_cameras()
    write_calibration(session / "calibration.toml", Calibration(tuple(cams)))
    for cam in cams:
        (session / cam.name).mkdir()
        for f in range(2):
            black = np.zeros((cam.height, cam.width, 3), np.uint8)
            cv2.imwrite(str(session / cam.name / f"{f:06d}.png"), black)
    write_bvh(out / "motion.bvh", _motion(frames=6))
    blend = tmp_path / "take.blend"
    assert track_script.main([str(session), "--subject", str(tmp_path / "nosubject"), "--out", str(out),
                              "--blend", str(blend), "--no-track"]) == 0
    assert blend.is_file()
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    names = {o.name: o.type for o in bpy.data.objects}
    assert names["cam_a"] == "CAMERA" and names["cam_b"] == "CAMERA" and "ARMATURE" in names.values()
    assert bpy.data.objects["cam_a"].data.background_images[0].image is not None
    assert (bpy.context.scene.frame_start, bpy.context.scene.frame_end) == (1, 6)


# ------------------------------------------------------------------ subject and background jobs


def test_subject_mesh_follows_an_imported_motion(scene, tmp_path):
    """A rigged subject (the builder Load Subject uses) is driven by an imported BVH of its joints."""
    from blender_addon.subject import work as subject_work
    from pipeline.io.bvh import write_bvh

    motion = _motion(frames=5, seed=4)
    rig = rigdata.rig_from_motion(motion)
    box = _skinned_box_mesh(rig.names, rig.rest_heads, rig.rest_tails)
    verts = np.array([v.co[:] for v in box.data.vertices])
    weights = np.zeros((len(verts), len(rig.names)))
    weights[np.arange(len(verts)), list(box["groups"])] = 1.0
    faces = np.arange(len(verts)).reshape(-1, 4)[:, [0, 1, 3, 2]]
    mesh, arm = subject_work.build_rigged_mesh(bpy.context, "Subject", verts, faces, rig.names, rig.parents,
                                               rig.rest_heads, rig.rest_tails, weights)
    mesh["groups"] = box["groups"]
    bpy.data.objects.remove(box, do_unlink=True)
    bpy.context.view_layer.update()
    assert subject_work.subject_objects(bpy.context) == (mesh, arm)
    assert subject_work.select_subject_mesh(bpy.context) == mesh
    write_bvh(tmp_path / "motion.bvh", motion)
    assert bpy.ops.mocap.import_bvh(filepath=str(tmp_path / "motion.bvh")) == {"FINISHED"}
    moved_by = mesh.modifiers["Armature"].object
    assert moved_by != arm and moved_by.type == "ARMATURE"
    assert _check_skinning(mesh, moved_by, [1, 5]) < 1e-5


def test_job_operators_report_the_pipeline_error_line(scene, tmp_path):
    """Fit Automatically runs `mocap init` as a subprocess; a failure comes back as one report."""
    session = tmp_path / "empty_session"
    session.mkdir()
    scene.mocap.session.session_dir = str(session)
    scene.mocap.subject.subject_dir = str(tmp_path / "subject")
    message = _error_of(bpy.ops.mocap.fit_subject)
    assert "init" in message and "log:" in message
    assert not scene.mocap.subject.running and not backend.JOBS
    assert "failed" in scene.mocap.subject.status


def test_progress_records_of_the_cli_are_understood():
    import io

    from pipeline.core import progress

    stream = io.StringIO()
    bar = progress.ProgressBar("track", stream=stream, unit="frame")
    progress.set_mode("json")
    try:
        for done in (0, 3, 7):
            bar._last = -1.0  # draw every call
            bar(done, 7, "frame [1/7] 3/4")  # a message that looks like a bar does not confuse it
    finally:
        progress.set_mode("auto")
    parts = [p for p in stream.getvalue().split("\n") if p.strip()]
    assert [backend.parse_progress(p) for p in parts] == [(0, 7), (3, 7), (7, 7)]
    assert backend.parse_progress("mocap track: error: no frames") is None
    assert backend.parse_progress("track [####....] 3/7 frames") is None  # the bar is for people


def test_invoke_in_background_runs_like_execute(scene, tmp_path):
    scene.mocap.session.session_dir = str(tmp_path / "missing")
    assert "missing" in _error_of(bpy.ops.mocap.track, "INVOKE_DEFAULT")


def test_subject_sliders_reshape_the_mesh_live(scene, small_shape_space, mocap_assets, tmp_path):
    from blender_addon.subject import work as subject_work
    from pipeline.body import shape_space as ss
    from pipeline.body.subject import make_subject, save_subject

    path = mocap_assets.parent / f"shape_space_grid2_v{ss.FORMAT_VERSION}.npz"
    st = scene.mocap.subject
    st.shape_space_path = str(path)
    st.height = 1.70
    assert bpy.ops.mocap.load_shape_space() == {"FINISHED"}
    assert bpy.ops.mocap.make_subject() == {"FINISHED"}
    mesh, arm = subject_work.subject_objects(bpy.context)
    assert mesh is not None and arm is not None and mesh.modifiers["Armature"].object == arm
    space = subject_work.load_space(str(path))

    def verts():
        return np.array([v.co[:] for v in mesh.data.vertices])

    def want():
        body = subject_work.body_from_features(space, subject_work.features_of(st))[0]
        return body[: space.n_body_vertices]

    low = verts()
    assert np.abs(low - want()).max() < 1e-5
    st.height = 1.85  # the update callback reshapes the mesh
    high = verts()
    assert np.abs(high - want()).max() < 1e-5
    assert np.ptp(high[:, 2]) > np.ptp(low[:, 2]) + 0.05
    # a subject folder loads as a mesh skinned to the tracking skeleton's joints
    subject = make_subject(space, {"height": 1.8})
    save_subject(subject, tmp_path / "subject")
    import cv2

    cv2.imwrite(str(tmp_path / "subject" / "texture.png"), np.full((8, 8, 3), 128, np.uint8))
    st.subject_dir = str(tmp_path / "subject")
    assert bpy.ops.mocap.make_subject(from_folder=True) == {"FINISHED"}
    mesh, arm = subject_work.subject_objects(bpy.context)
    sk = subject.skeleton()
    bones = [b.name for b in arm.data.bones]
    assert set(bones) <= set(sk.joint_names) and {g.name for g in mesh.vertex_groups} <= set(bones)
    assert st.height == pytest.approx(subject.features["height"])
    assert mesh.data.materials[0].node_tree.nodes["Image Texture"].image.size[0] == 8  # texture shown
    assert len(mesh.data.uv_layers) == 1


POSE2SIM = DATA / "capture" / "pose2sim_demo"


@needs_shared("capture/pose2sim_demo/videos")
def test_real_pose2sim_session_opens_with_videos(scene):
    """Qualisys calibration + mp4 videos of a real capture: 4 cameras looking at the volume."""
    from pipeline.camera.importers import load_calibration

    reports = []
    from blender_addon.session import work as session_work

    obs = session_work.open_session(bpy.context, str(POSE2SIM),
                                    report=lambda level, msg: reports.append((level, msg)))
    assert [o.name for o in obs] == ["cam01", "cam02", "cam03", "cam04"]
    calib = load_calibration(POSE2SIM)
    for ob, cam in zip(obs, calib.cameras, strict=True):
        bg = ob.data.background_images[0]
        assert bg.image.source == "MOVIE" and bg.image_user.frame_duration == 100
        assert bpy.ops.mocap.look_through(camera=ob.name) == {"FINISHED"}
        origin = _blender_project(ob, np.zeros((1, 3)))[0]
        pinhole = dataclasses.replace(cam, dist=np.zeros(5))  # Blender shows no lens distortion
        assert np.abs(origin - pinhole.project(np.zeros((1, 3)))[0]).max() < 0.5
        assert 0 <= origin[0] < cam.width and 0 <= origin[1] < cam.height
    # cam01 / cam02 videos are 1080 wide, calibrated for 1088: said, not hidden
    size_warnings = [m for level, m in reports if "WARNING" in level and "footage is" in m]
    assert any("cam01" in m for m in size_warnings)


def test_pipeline_job_success_and_progress(tmp_path):
    from pipeline.io.bvh import write_bvh

    write_bvh(tmp_path / "a.bvh", _motion(frames=4))
    job = backend.PipelineJob(sys.executable, ["convert", str(tmp_path / "a.bvh"), str(tmp_path / "a.csv")],
                              str(tmp_path / "job.log"))
    assert job.wait(120) == 0 and job.error() == ""
    assert (tmp_path / "a.csv").read_text().startswith("frame,joint,x,y,z")


@pytest.mark.slow
def test_build_shape_space_job_runs_to_the_end(scene, mocap_assets, tmp_path):
    """The whole job path: subprocess, progress, finish (about 15 s: Blender builds 12 bodies)."""
    from pipeline.body import shape_space as ss

    st = scene.mocap.subject
    st.shape_space_path = str(tmp_path / "space.npz")
    assert bpy.ops.mocap.build_shape_space(grid=2, subset=12, components=5) == {"FINISHED"}
    assert ss.load(tmp_path / "space.npz").n_components == 5
    assert st.status.endswith("done") and st.progress == 1.0 and not st.running


def test_import_keeps_the_scene_rate_and_scales(scene, tmp_path):
    """update_scene_fps=False places 30 fps frames on a 60 fps scene; scale multiplies lengths."""
    from pipeline.io.bvh import write_bvh
    from pipeline.io.motion_fk import forward_kinematics

    motion = _motion(frames=6, seed=5)
    write_bvh(tmp_path / "m.bvh", motion)
    scene.render.fps, scene.render.fps_base = 60, 1.0
    assert bpy.ops.mocap.import_bvh(filepath=str(tmp_path / "m.bvh"), update_scene_fps=False, scale=2.0,
                                    frame_start=10, rotation_mode="ZXY") == {"FINISHED"}
    arm = bpy.context.view_layer.objects.active
    assert scene.render.fps == 60 and (scene.frame_start, scene.frame_end) == (10, 20)
    assert arm.pose.bones["Hips"].rotation_mode == "ZXY"
    heads = adapters.pose_bone_heads(bpy.context, arm, range(10, 21, 2), motion.skeleton.names)
    assert np.abs(heads - 2.0 * forward_kinematics(motion.skeleton, motion.values)).max() < 1e-5


def test_cancel_job_stops_a_running_job(scene, tmp_path):
    assert "poll" in _error_of(bpy.ops.mocap.cancel_job, kind="track")  # nothing running
    job = backend.PipelineJob(sys.executable, ["shape-space", "build", "--grid", "2", "--out",
                                               str(tmp_path / "s.npz")], str(tmp_path / "job.log"))
    backend.JOBS["shape_space"] = job
    try:
        assert bpy.ops.mocap.cancel_job(kind="shape_space") == {"FINISHED"}
        assert job.poll() is not None and job.error() == "cancelled"
        assert not (tmp_path / "s.npz").exists()
    finally:
        backend.JOBS.clear()


def test_tracked_motion_drives_the_loaded_subject(scene, small_shape_space, tmp_path):
    """The tracker's exporter (pose vectors -> BVH) onto a loaded subject: every vertex group follows
    a bone, the heads are the body's FK joints and the mesh deforms."""
    from pipeline.body.kinematics import joint_positions
    from pipeline.body.subject import make_subject, save_subject
    from pipeline.io.bvh import write_bvh
    from pipeline.track.export import poses_to_motion

    subject = make_subject(small_shape_space, {"height": 1.75})
    save_subject(subject, tmp_path / "subject")
    # the worker (pipeline in another Python) gives the same arrays as in-process
    backend.run_worker(sys.executable, ["read-subject", str(tmp_path / "subject"), str(tmp_path / "s.npz")])
    direct = rigdata.read_subject(str(tmp_path / "subject"))
    sub = rigdata.load_arrays(str(tmp_path / "s.npz"))
    assert all(np.array_equal(direct[k], sub[k]) for k in direct)
    scene.mocap.subject.subject_dir = str(tmp_path / "subject")
    assert bpy.ops.mocap.make_subject(from_folder=True) == {"FINISHED"}
    sk = subject.skeleton()
    poses = np.random.default_rng(6).normal(0.0, 0.3, (4, sk.n_dofs))
    poses[:, :3] = [0.1, -0.2, 0.0]
    write_bvh(tmp_path / "motion.bvh", poses_to_motion(poses, sk, fps=25.0))
    from blender_addon.subject import work as subject_work

    mesh = subject_work.select_subject_mesh(bpy.context)
    rest = np.array([v.co[:] for v in mesh.data.vertices])
    assert bpy.ops.mocap.import_bvh(filepath=str(tmp_path / "motion.bvh")) == {"FINISHED"}
    arm = mesh.modifiers["Armature"].object
    names = {b.name for b in arm.data.bones}
    assert all(g.name in names for g in mesh.vertex_groups)
    want = joint_positions(poses, sk)
    got = adapters.pose_bone_heads(bpy.context, arm, range(1, 5), [n for n in sk.joint_names if n in names])
    cols = [j for j, n in enumerate(sk.joint_names) if n in names]
    assert np.abs(got - want[:, cols]).max() < 1e-3
    bpy.context.scene.frame_set(3)
    ev = mesh.evaluated_get(bpy.context.evaluated_depsgraph_get())
    posed = np.array([v.co[:] for v in ev.to_mesh().vertices])
    ev.to_mesh_clear()
    assert np.linalg.norm(posed - rest, axis=1).mean() > 0.02  # the body moved with the skeleton


# ------------------------------------------------------------------ end to end on a tiny synthetic session


@pytest.fixture(scope="module")
def tiny_session(tmp_path_factory, small_shape_space, mocap_assets):
    """A 2-camera, 80x60, 3-frame synthetic session (#6) of a MakeHuman subject, with that subject."""
    from pipeline import cli
    from pipeline.body import shape_space as ss
    from pipeline.demo import DEMO_CLIP

    root = tmp_path_factory.mktemp("tiny")
    space = mocap_assets.parent / f"shape_space_grid2_v{ss.FORMAT_VERSION}.npz"
    assert cli.main(["-q", "subject", "make", "--features", "height=1.75", "--out", str(root / "subject"),
                     "--shape-space", str(space)]) == 0
    assert cli.main(["-q", "synth", str(DEMO_CLIP), "--out", str(root / "session"),
                     "--cameras", "2", "--size", "80x60", "--frames", "3",
                     "--subject", str(root / "subject")]) == 0
    return root


@pytest.mark.slow  # ~1.5 min here: an init and three tracker runs (subprocesses compiling numba kernels)
def test_track_operator_and_batch_script_end_to_end(scene, tiny_session, mocap_assets, tmp_path):
    """Session -> cameras, subject folder -> rigged mesh, Track (mocap track subprocess) -> animated subject;
    then Resume; then scripts/track.py in-process with --blend."""
    m = scene.mocap
    m.session.session_dir = str(tiny_session / "session")
    m.subject.subject_dir = str(tiny_session / "subject")
    m.track.out_dir = str(tmp_path / "out")
    m.track.particles, m.track.layers, m.track.frame_end = 6, 1, 2
    m.track.popsize = 6  # CMA-ES (the default, as mocap track's) samples at most particles x layers
    assert bpy.ops.mocap.open_session() == {"FINISHED"}
    # Fit Automatically: mocap init writes a subject folder, which appears rigged
    from pipeline.body import shape_space as ss

    m.subject.shape_space_path = str(mocap_assets.parent / f"shape_space_grid2_v{ss.FORMAT_VERSION}.npz")
    m.subject.subject_dir = str(tmp_path / "fitted")
    m.subject.fit_particles, m.subject.fit_layers = 4, 1
    assert bpy.ops.mocap.fit_subject() == {"FINISHED"}
    assert (tmp_path / "fitted" / "subject.json").is_file() and m.subject.status.endswith("done")
    from blender_addon.subject import work as subject_work

    assert all(ob is not None for ob in subject_work.subject_objects(bpy.context))
    # track with the synthesised subject
    m.subject.subject_dir = str(tiny_session / "subject")
    assert bpy.ops.mocap.make_subject(from_folder=True) == {"FINISHED"}
    assert bpy.ops.mocap.track() == {"FINISHED"}
    assert (tmp_path / "out" / "motion.bvh").is_file() and m.track.status.endswith("done")
    mesh, subject_arm = subject_work.subject_objects(bpy.context)
    driver = mesh.modifiers["Armature"].object
    assert driver != subject_arm and driver.animation_data.action is not None
    assert (scene.frame_start, scene.frame_end) == (1, 2)
    assert bpy.ops.mocap.track(resume=True) == {"FINISHED"}
    # the batch script: same tracking in-process, then the .blend
    blend = tmp_path / "take.blend"
    script = _script("track")
    assert script.main([str(tiny_session / "session"), "--subject", str(tiny_session / "subject"), "--out",
                        str(tmp_path / "out2"), "--particles", "6", "--layers", "1", "--popsize", "6",
                        "--frames", "0:2", "--blend", str(blend)]) == 0
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    types = sorted(o.type for o in bpy.data.objects)
    assert types.count("CAMERA") == 2 and types.count("ARMATURE") == 2 and types.count("MESH") == 1


def test_import_from_edit_mode(scene, tmp_path):
    from pipeline.io.bvh import write_bvh

    mesh = bpy.data.meshes.new("M")
    mesh.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    ob = bpy.data.objects.new("M", mesh)
    scene.collection.objects.link(ob)
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode="EDIT")
    write_bvh(tmp_path / "m.bvh", _motion(frames=2))
    assert bpy.ops.mocap.import_bvh(filepath=str(tmp_path / "m.bvh"), use_selected_mesh=False) == {"FINISHED"}
    assert bpy.context.view_layer.objects.active.type == "ARMATURE" and bpy.context.mode == "OBJECT"
