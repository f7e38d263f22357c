"""Issue #17's defects of the Blender add-on, each reproduced for real in bpy 5.0.1 (headless).

Oracles: colours sampled on the subject mesh in Blender against the body region they were painted
on; the pipeline's FK against Blender's pose-bone heads; the pipeline's registries against the panel's
choices; a Python without numpy running ``scripts/track.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.blender
bpy = pytest.importorskip("bpy")

import blender_helpers  # noqa: E402

addon, scene = blender_helpers.addon, blender_helpers.scene  # the fixtures, for this module's tests
make_subject_folder = blender_helpers.make_subject_folder


@pytest.fixture(scope="module")
def subject_dir(tmp_path_factory, small_shape_space, mocap_assets):
    """A subject made by ``mocap subject make`` (mesh, proxy with its xatlas atlas)."""
    return make_subject_folder(tmp_path_factory.mktemp("subject17") / "subject", mocap_assets)


# ------------------------------------------------------------------ texture on the full mesh

REGIONS = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])  # head+chest, belly+hips, legs


def _region(z: np.ndarray) -> np.ndarray:
    return np.where(z > 1.15, 0, np.where(z > 0.75, 1, 2))


def _paint_proxy_texture(subject_dir, size: int = 256) -> None:
    """``texture.png`` in the proxy's atlas, each texel coloured by the height of its surface point."""
    from pipeline.body.proxy import load_proxy
    from pipeline.texture.blend import rasterise_atlas
    from pipeline.texture.fill import fill_gutter
    from pipeline.texture.session import save_png

    proxy = load_proxy(subject_dir)
    atlas = rasterise_atlas(proxy.uvs, proxy.triangles, (size, size))
    ty, tx = np.nonzero(atlas.covered)
    tri = proxy.triangles[atlas.face[ty, tx]]
    z = np.einsum("kj,kj->k", atlas.bary[ty, tx], proxy.vertices[tri][..., 2])
    tex = np.zeros((size, size, 3))
    tex[ty, tx] = REGIONS[_region(z)]
    save_png(subject_dir / "texture.png", fill_gutter(tex, atlas.covered))


def _mesh_colours(mesh_ob) -> tuple[np.ndarray, np.ndarray]:
    """(face centre heights (F,), colour of the material's image at each face's UV centroid (F, 3))."""
    me = mesh_ob.data
    mat = me.materials[0]
    image = next(n for n in mat.node_tree.nodes if n.type == "TEX_IMAGE").image
    w, h = image.size
    px = np.empty(w * h * image.channels, dtype=np.float32)
    image.pixels.foreach_get(px)
    px = px.reshape(h, w, image.channels)[..., :3]  # row 0 = bottom (v = 0)
    uv = np.empty(len(me.loops) * 2, dtype=np.float32)
    me.uv_layers.active.data.foreach_get("uv", uv)
    uv = uv.reshape(-1, 2)
    co = np.empty(len(me.vertices) * 3, dtype=np.float32)
    me.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    z, colours = [], []
    for poly in me.polygons:
        loops = list(poly.loop_indices)
        u, v = uv[loops].mean(axis=0)
        colours.append(px[min(h - 1, int(v * h)), min(w - 1, int(u * w))])
        z.append(co[list(poly.vertices), 2].mean())
    return np.array(z), np.array(colours)


def test_subject_in_blender_wears_the_texture_where_it_was_painted(scene, subject_dir):
    """The texture blended on the proxy's atlas shows on the full mesh where it belongs (issue #17:
    it was put on the full mesh's MakeHuman UVs, shirt colours on the legs)."""
    _paint_proxy_texture(subject_dir)
    scene.mocap.subject.subject_dir = str(subject_dir)
    assert bpy.ops.mocap.make_subject(from_folder=True) == {"FINISHED"}
    from blender_addon.subject import work

    mesh, _ = work.subject_objects(bpy.context)
    assert mesh.data.materials, "the subject has no textured material"
    z, colours = _mesh_colours(mesh)
    want = _region(z)
    far = np.abs(z[:, None] - np.array([1.15, 0.75])[None]).min(axis=1) > 0.05  # away from the borders
    got = np.argmin(np.linalg.norm(colours[:, None] - REGIONS[None], axis=-1), axis=1)
    agree = (got == want)[far].mean()
    print(f"faces whose sampled colour is their region's: {100 * agree:.1f} % of {far.sum()}")
    assert agree > 0.95


# ---------------------------------------- the Track panel offers what mocap track does


def test_track_panel_choices_are_the_cli_registries(scene):
    from blender_addon import choices
    from pipeline.observe.likelihood import LIKELIHOODS
    from pipeline.optimise import METHODS, TRACKER_METHODS

    registry = tuple((n, METHODS[n].label, METHODS[n].description) for n in TRACKER_METHODS)
    assert choices.FALLBACK_OPTIMISERS == registry  # the list used when pipeline is not importable
    assert choices.FALLBACK_LIKELIHOODS == tuple(LIKELIHOODS)
    t = scene.mocap.track
    prop = t.bl_rna.properties
    assert [i.identifier for i in prop["optimiser"].enum_items] == list(TRACKER_METHODS)
    assert {i.identifier for i in prop["likelihood"].enum_items} == set(LIKELIHOODS)
    assert t.optimiser == "cmaes" == TRACKER_METHODS[0]  # mocap track's default, and best


def test_track_operator_argv_is_what_mocap_track_parses(scene, tmp_path):
    """The panel's settings become a command line the CLI's own parser takes, CMA-ES and popsize too."""
    import argparse
    from types import SimpleNamespace

    from blender_addon.track.operators import MOCAP_OT_track
    from pipeline.commands import track as track_cmd

    m = scene.mocap
    (tmp_path / "session").mkdir()
    (tmp_path / "subject").mkdir()
    m.session.session_dir, m.subject.subject_dir = str(tmp_path / "session"), str(tmp_path / "subject")
    m.track.out_dir = str(tmp_path / "out")
    m.track.optimiser, m.track.popsize = "cmaes", 24
    m.track.likelihood = {"silhouette", "ciede2000"}
    op = SimpleNamespace(resume=False)
    argv = MOCAP_OT_track.job_argv(op, bpy.context)
    parser = argparse.ArgumentParser()
    track_cmd.add_arguments(parser)
    args = parser.parse_args(argv[1:])
    assert (args.optimiser, args.popsize, args.likelihood) == ("cmaes", 24, "silhouette+ciede2000")
    m.track.optimiser = "apf"
    assert "--popsize" not in MOCAP_OT_track.job_argv(op, bpy.context)
    m.track.optimiser, m.track.particles, m.track.layers = "cmaes", 4, 2  # a budget below the population
    with pytest.raises(RuntimeError, match="Population 24 is more than particles x layers"):
        bpy.ops.mocap.track()


# ------------------------------------------------------------------ polls, poll messages, timeouts, reloads


def test_every_operator_has_a_poll_and_greyed_buttons_say_why(scene):
    from blender_addon import _classes

    ops = [c for c in _classes() if issubclass(c, bpy.types.Operator)]
    assert len(ops) >= 13
    missing = [c.bl_idname for c in ops if "poll" not in {k for b in c.__mro__ for k in vars(b)}]
    assert not missing, f"operators without poll: {missing}"
    # greyed with a reason: Track with no folders chosen, Look Through with no camera, Cancel with no job
    for op, words in ((bpy.ops.mocap.track, "session folder"), (bpy.ops.mocap.look_through, "camera"),
                      (bpy.ops.mocap.cancel_job, "No Mocap job"), (bpy.ops.mocap.export_bvh, "armature"),
                      (bpy.ops.mocap.export_subject, "armature")):
        assert not op.poll()
        with pytest.raises(RuntimeError, match=words):
            op()


def _sleeper(tmp_path):
    """An executable standing in for a Pipeline Python that never finishes (a real process)."""
    import stat

    hang = tmp_path / "python"
    hang.write_text("#!/bin/sh\nsleep 30\n")
    hang.chmod(hang.stat().st_mode | stat.S_IEXEC)
    return str(hang)


def test_a_running_job_greys_its_button_and_a_file_load_ends_it(scene, tmp_path):
    from blender_addon import backend

    job = backend.PipelineJob(_sleeper(tmp_path), ["track"], str(tmp_path / "j.log"))
    backend.JOBS["track"] = job
    m = scene.mocap
    m.session.session_dir = m.subject.subject_dir = m.track.out_dir = str(tmp_path)
    assert not bpy.ops.mocap.track.poll()
    with pytest.raises(RuntimeError, match="track job is running"):
        bpy.ops.mocap.track()
    bpy.ops.wm.read_homefile(use_empty=True)  # File > New: the old file's job operators are gone
    assert not backend.JOBS and job.poll() is not None


def test_worker_has_a_timeout(tmp_path):
    """A Pipeline Python that hangs cannot hang Blender: the worker is stopped and reported."""
    import inspect

    from blender_addon import backend

    default = inspect.signature(backend.run_worker).parameters["timeout"].default
    assert isinstance(default, float) and 0 < default < 3600
    with pytest.raises(backend.BackendError, match="took over"):
        backend.run_worker(_sleeper(tmp_path), ["read-subject", "x", "y"], timeout=0.5)


# ------------------------------------------------------------------ scripts/track.py under a bare Python


def test_track_script_without_numpy_says_how_to_set_up_blender(tmp_path):
    """A Python without the pipeline's packages (``-S``: no site-packages, as a stock Blender's Python
    has no OpenCV) gets one line saying what to do, and a non-zero status (a traceback and 0 before)."""
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "scripts" / "track.py"
    proc = subprocess.run([sys.executable, "-S", str(script), str(tmp_path), "--subject", str(tmp_path),
                           "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=60)
    lines = [ln for ln in (proc.stderr + proc.stdout).splitlines() if ln.strip()]
    assert proc.returncode == 2
    assert len(lines) == 1, lines
    assert "numpy" in lines[0] and "--python-exit-code" in lines[0] and "--python-use-system-env" in lines[0]
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------ ASF/AMC drives the subject like BVH


def _posed_subject(subject_dir, motion_path: str, frame: int) -> tuple[np.ndarray, list[str]]:
    """Load the subject, import ``motion_path`` onto it; (evaluated vertices at ``frame``, reports)."""
    from blender_addon.io_motion import work
    from blender_addon.subject import work as subject_work

    bpy.ops.wm.read_factory_settings(use_empty=True)
    subject_work.load_subject_folder(bpy.context, str(subject_dir))
    mesh = subject_work.select_subject_mesh(bpy.context)
    reports: list[str] = []
    work.load(bpy.context, motion_path, report=lambda level, msg: reports.append(msg))
    bpy.context.scene.frame_set(frame)
    ev = mesh.evaluated_get(bpy.context.evaluated_depsgraph_get())
    verts = np.array([v.co[:] for v in ev.to_mesh().vertices])
    ev.to_mesh_clear()
    return verts, reports


def test_our_asf_amc_drives_the_subject_as_our_bvh_does(scene, subject_dir, tmp_path):
    """Issue #17: the ASF root sat at the origin, not at the Hips, so the Hips group followed no bone
    and the mesh floated ~0.95 m; and our 25 fps AMC came in at 120 fps."""
    from pipeline.body.subject import load_subject
    from pipeline.io.asf_amc import write_asf_amc
    from pipeline.io.bvh import write_bvh
    from pipeline.track.export import poses_to_motion

    sk = load_subject(subject_dir).skeleton()
    poses = np.random.default_rng(3).normal(0.0, 0.25, (4, sk.n_dofs))
    poses[:, :3] = [0.2, 0.1, 0.0]
    motion = poses_to_motion(poses, sk, fps=25.0)
    write_bvh(tmp_path / "m.bvh", motion)
    write_asf_amc(tmp_path / "m.asf", tmp_path / "m.amc", motion)
    want, _ = _posed_subject(subject_dir, str(tmp_path / "m.bvh"), 3)
    got, reports = _posed_subject(subject_dir, str(tmp_path / "m.amc"), 3)
    bound = next(r for r in reports if "vertex groups follow" in r).split(":")[1].split()
    assert bound[0] == bound[2], reports  # every vertex group follows a bone
    assert bpy.context.scene.render.fps / bpy.context.scene.render.fps_base == pytest.approx(25.0)
    err = np.linalg.norm(got - want, axis=1)
    print(f"AMC vs BVH on the subject: vertices differ by max {1000 * err.max():.3f} mm")
    assert err.max() < 1e-3


def test_an_amc_without_a_rate_takes_the_scenes(scene, tmp_path):
    from pipeline.io.asf_amc import write_asf_amc
    from pipeline.io.motion import Joint, Motion, Skeleton

    pos = ("Xposition", "Yposition", "Zposition")
    rot = ("Zrotation", "Xrotation", "Yrotation")
    sk = Skeleton([Joint("Hips", -1, [0, 90, 0], pos + rot), Joint("Head", 0, [0, 60, 0], rot,
                                                                   end_site=[0, 20, 0])])
    write_asf_amc(tmp_path / "m.asf", tmp_path / "m.amc", Motion(sk, np.zeros((5, 9)), 1 / 30))
    text = (tmp_path / "m.amc").read_text().replace(", fps 30\n", "\n")  # as other tools write it
    (tmp_path / "m.amc").write_text(text)
    scene.render.fps, scene.render.fps_base = 24, 1.0
    assert bpy.ops.mocap.import_amc(filepath=str(tmp_path / "m.amc")) == {"FINISHED"}
    assert scene.render.fps == 24  # not CMU's 120


# ------------------------------------------------------------------ subjects from the shape space


def _space_path(mocap_assets):
    from pipeline.body import shape_space as ss

    return str(mocap_assets.parent / f"shape_space_grid2_v{ss.FORMAT_VERSION}.npz")


def test_shape_space_subject_follows_every_bone_of_a_tracked_bvh(scene, small_shape_space, mocap_assets,
                                                                 tmp_path):
    """Issue #17: Make Subject gave the 31-bone cmu_mb rig; motion.bvh drives 21, the rest stayed at
    rest (a spike from the left hand). Now the rig is the tracking skeleton: every group follows."""
    from blender_addon.subject import work
    from pipeline.body.subject import make_subject
    from pipeline.io.bvh import write_bvh
    from pipeline.track.export import poses_to_motion

    st = scene.mocap.subject
    st.shape_space_path = _space_path(mocap_assets)
    st.height = 1.75
    assert bpy.ops.mocap.make_subject() == {"FINISHED"}
    mesh, arm = work.subject_objects(bpy.context)
    sk = make_subject(small_shape_space, work.features_of(st), iterations=0).skeleton()
    poses = np.random.default_rng(8).normal(0.0, 0.3, (3, sk.n_dofs))
    write_bvh(tmp_path / "motion.bvh", poses_to_motion(poses, sk, fps=30.0))
    work.select_subject_mesh(bpy.context)
    reports: list[str] = []
    from blender_addon.io_motion import work as io_work

    moved = io_work.load(bpy.context, str(tmp_path / "motion.bvh"), report=lambda lv, m: reports.append(m))
    assert {b.name for b in arm.data.bones} <= {b.name for b in moved.data.bones}
    bound = next(r for r in reports if "vertex groups follow" in r).split(":")[1].split()
    assert bound[0] == bound[2], reports
    # no spike: every posed vertex stays near the posed skeleton
    bpy.context.scene.frame_set(2)
    ev = mesh.evaluated_get(bpy.context.evaluated_depsgraph_get())
    posed = np.array([v.co[:] for v in ev.to_mesh().vertices])
    ev.to_mesh_clear()
    heads = np.array([moved.matrix_world @ b.head for b in moved.pose.bones])
    tails = np.array([moved.matrix_world @ b.tail for b in moved.pose.bones])
    t = np.clip(np.einsum("vbk,bk->vb", posed[:, None] - heads[None], tails - heads)
                / np.maximum(np.einsum("bk,bk->b", tails - heads, tails - heads), 1e-12), 0, 1)
    near = np.linalg.norm(posed[:, None] - (heads + t[..., None] * (tails - heads)), axis=-1).min(axis=1)
    assert near.max() < 0.25, f"a vertex {near.max():.2f} m from every bone"


def test_subject_operators_work_through_the_pipeline_python(scene, small_shape_space, mocap_assets,
                                                           monkeypatch):
    """Blender's own Python without the pipeline: Load Shape Space, Make Subject and the live sliders
    go through the Pipeline Python preference's worker, as Track does (a real subprocess)."""
    import sys
    from types import SimpleNamespace

    from blender_addon import backend, preferences
    from blender_addon.subject import work

    st = scene.mocap.subject
    st.shape_space_path = _space_path(mocap_assets)
    st.height = 1.70
    assert bpy.ops.mocap.make_subject() == {"FINISHED"}
    direct = np.array([v.co[:] for v in work.subject_objects(bpy.context)[0].data.vertices])
    work.remove_subject(bpy.context)
    # now as in a Blender whose Python cannot import the pipeline
    monkeypatch.setattr(backend, "pipeline_in_process", lambda: False)
    for name in ("pipeline.body.shape_space", "pipeline.body.subject", "pipeline.body"):
        monkeypatch.setitem(sys.modules, name, None)  # import pipeline.body... raises ImportError
    monkeypatch.setattr(preferences, "get_preferences",
                        lambda context=None: SimpleNamespace(python_path=sys.executable, cache_dir=""))
    assert bpy.ops.mocap.load_shape_space() == {"FINISHED"}
    assert bpy.ops.mocap.make_subject() == {"FINISHED"}
    mesh, _ = work.subject_objects(bpy.context)
    got = np.array([v.co[:] for v in mesh.data.vertices])
    assert np.abs(got - direct).max() < 1e-5
    st.live = True
    st.height = 1.85  # the slider reshapes through the worker
    taller = np.array([v.co[:] for v in mesh.data.vertices])
    assert np.ptp(taller[:, 2]) > np.ptp(got[:, 2]) + 0.05
