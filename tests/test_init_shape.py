"""The multi-frame shape fit of `mocap init` (issue 16, item 4): frame choice, the joint energy, the
start height, the options' refusals, and the fitted height of a known subject without an offset."""

import json

import numpy as np
import pytest

from pipeline.body.loader import capsule_subject
from pipeline.cli import main
from pipeline.core.errors import InputError
from pipeline.demo import DEMO_CLIP
from pipeline.io.bvh import read_bvh
from pipeline.observe.likelihood import make_likelihood
from pipeline.observe.observations import ObservationConfig, Observer
from pipeline.render.scene import Scene
from pipeline.synth.cameras import RingRig
from pipeline.synth.session import SynthConfig, make_session
from pipeline.track.init import CapsuleShape, InitConfig, run_init
from pipeline.track.run import open_session
from pipeline.track.shape_fit import (
    MAX_PROBE,
    JointShapeEnergy,
    ShapeFitSettings,
    SharpSilhouettes,
    candidate_frames,
    choose_frames,
    fit_shape,
    height_profile,
    parabola_minimum,
    robust_frames,
    silhouette_descriptor,
    start_height,
)

TALL = 1.90  # the capsule performer of the sessions here: not the capsule's 1.75 m start


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    """A 1.90 m capsule performer walking, 12 frames, 4 cameras at 200x150, with its true poses."""
    out = tmp_path_factory.mktemp("shape") / "walk"
    config = SynthConfig(frames=12, start=20, rig=RingRig(size=(200, 150)), seed=4)
    path = make_session(read_bvh(DEMO_CLIP), out, body=capsule_subject(height=TALL), config=config)
    return path


# ------------------------------------------------------------------------------------------------
# choosing the frames


def test_choose_frames_spreads_in_time_and_pose():
    # 40 frames: a standing pose for 0-29 (with a little noise), arms out (another descriptor) 30-34
    rng = np.random.default_rng(0)
    frames = np.arange(40)
    desc = rng.normal(0.0, 0.01, size=(40, 8))
    desc[30:35] += 1.0
    chosen = choose_frames(frames, desc, anchor=5, n=4)
    assert chosen[0] == 5 and len(chosen) == 4 and len(set(chosen)) == 4
    assert any(30 <= f < 35 for f in chosen)  # the unlike pose is taken
    gaps = np.diff(sorted(chosen))
    assert gaps.min() >= 40 / (4 * 4)  # never neighbours
    assert max(chosen) - min(chosen) >= 25  # spread over the take


def test_choose_frames_ignores_one_extreme_silhouette():
    # a segmentation blob in one view of one frame (4 of 16 columns absurd) does not beat time spread
    rng = np.random.default_rng(1)
    frames = np.arange(0, 60, 2)
    desc = rng.normal(0.0, 0.01, size=(len(frames), 16))
    desc[3, :4] = 1e6
    chosen = choose_frames(frames, desc, anchor=0, n=2)
    assert chosen[1] >= 50  # towards the far end of the take (the blob is clipped to 3 MADs)


def test_choose_frames_short_take_and_bad_anchor():
    chosen = choose_frames(np.arange(3), np.zeros((3, 4)), anchor=0, n=4)
    assert chosen[0] == 0 and sorted(chosen) == [0, 1, 2]  # all there is, the far end first
    with pytest.raises(InputError, match="not among"):
        choose_frames(np.arange(3), np.zeros((3, 4)), anchor=7, n=2)


def test_candidate_frames_cover_the_usable_frames():
    c = candidate_frames(range(1000), anchor=500, count=10)
    assert 500 in c and c[0] == 0 and c[-1] == 999 and len(c) == 11
    assert candidate_frames([4, 5, 6], anchor=5) == [4, 5, 6]


def test_silhouette_descriptor_is_scale_free():
    m = np.zeros((2, 120, 160), dtype=bool)
    m[0, 20:80, 40:60] = True
    m[1, 40:100, 60:80] = True  # the same box elsewhere
    big = np.zeros((2, 240, 320), dtype=bool)
    big[0, 40:160, 80:120] = True
    big[1, 80:200, 120:160] = True
    d, d2 = silhouette_descriptor(m), silhouette_descriptor(big)
    np.testing.assert_allclose(d[:4], d[4:])
    np.testing.assert_allclose(d, d2, atol=0.01)
    assert np.isnan(silhouette_descriptor(np.zeros((1, 10, 10), dtype=bool))).all()


def test_start_height_does_not_follow_a_crouch():
    # 1.80 m performer read 5 cm low while standing, 45 cm low crouched for 70 % of the take
    heights = np.r_[np.full(14, 1.35), np.full(6, 1.75), [np.nan]]
    assert np.nanmedian(heights) < 1.4  # what the median of the frames gave
    assert abs(start_height(heights) - 1.75) < 1e-9
    assert start_height(np.array([np.nan])) is None


def test_sharp_silhouettes_are_not_inflated(walk):
    # background subtraction on the downscaled frames takes the mixed edge pixels as the performer;
    # subtracted at the frames' size and area-averaged down, the silhouettes match the true masks
    import cv2

    session = open_session(walk)
    observer = Observer(session, ObservationConfig(long_side=100))
    sharp = SharpSilhouettes(observer)
    assert sharp.fine is not None and max(sharp.fine.size) == 200
    errors = {"coarse": [], "sharp": []}
    for f in (0, 6):
        truth = np.stack([
            cv2.resize((cv2.imread(str(walk / "gt" / "masks" / c.name / f"{f:06d}.png"), 0) > 127).astype(
                np.float32), observer.size, interpolation=cv2.INTER_AREA) > 0.5
            for c in session.cameras
        ])  # fmt: skip
        for name, masks in (
            ("coarse", observer.observe(f, colour=False).masks),
            ("sharp", sharp.observe(f).masks),
        ):
            errors[name].append(np.logical_xor(masks, truth).sum() / truth.sum())
    assert np.mean(errors["sharp"]) < 0.75 * np.mean(errors["coarse"]), errors
    same = SharpSilhouettes(Observer(session, ObservationConfig(long_side=200)))
    assert same.fine is None  # at the frames' own size there is nothing finer


# ------------------------------------------------------------------------------------------------
# the joint energy


def test_joint_energy_is_the_mean_of_the_frames_xor(walk):
    session = open_session(walk)
    observer = Observer(session, ObservationConfig(long_side=200))
    poses = np.load(walk / "gt" / "poses.npz")["poses"]
    shape = CapsuleShape()
    frames = [0, 5, 10]
    body = shape.make(np.array([TALL]))
    tz = body.skeleton.dof_index("root_tz")
    liks = []
    for f in frames:
        obs = observer.observe(f, colour=False)
        liks.append(make_likelihood("xor", obs, Scene(body.pose_vertices, observer.cameras, body.mesh.faces)))
    energy = JointShapeEnergy(shape, liks, observer.cameras, poses[frames], tz)
    x = np.stack([energy.x0([h]) for h in (TALL, 1.75, 2.0)])
    e = energy(x)
    alone = [lik(poses[f][None])[0] for lik, f in zip(liks, frames, strict=True)]
    np.testing.assert_allclose(energy.per_frame[0], alone, rtol=1e-9)
    np.testing.assert_allclose(e[0], np.mean(alone), rtol=1e-9)
    assert e[0] < e[1] and e[0] < e[2]  # the true height fits the frames best
    # the root heights are free per frame: raising one frame's root moves that frame's energy only
    up = energy.x0([TALL])
    up[1 + 1] += 0.1
    energy(up[None])
    changed = ~np.isclose(energy.per_frame[0], alone)
    assert changed.tolist() == [False, True, False]
    with pytest.raises(InputError, match="one pose per frame"):
        JointShapeEnergy(shape, liks, observer.cameras, poses[:2], tz)


def _walk_energy(walk, frames, poses=None):
    """The joint XOR of the capsule walk's ``frames`` (true poses unless ``poses``), start body 1.75 m."""
    session = open_session(walk)
    observer = Observer(session, ObservationConfig(long_side=200))
    truth = np.load(walk / "gt" / "poses.npz")["poses"]
    shape = CapsuleShape()
    body = shape.make(np.array([1.75]))
    liks = [
        make_likelihood("xor", observer.observe(f, colour=False), Scene(body.pose_vertices, observer.cameras,
                                                                        body.mesh.faces))
        for f in frames
    ]  # fmt: skip
    tz = body.skeleton.dof_index("root_tz")
    held = truth[frames] if poses is None else poses
    return shape, JointShapeEnergy(shape, liks, observer.cameras, held, tz)


def test_parabola_minimum_is_the_vertex_inside_the_samples():
    x = np.linspace(1.70, 1.86, 5)
    assert parabola_minimum(x, 3.0 * (x - 1.813) ** 2 + 0.1) == pytest.approx(1.813, abs=1e-9)
    # least squares: the vertex of a noisy parabola stays close
    noise = np.random.default_rng(0).normal(0.0, 1e-5, size=5)
    assert parabola_minimum(x, (x - 1.79) ** 2 + noise) == pytest.approx(1.79, abs=2e-3)
    assert parabola_minimum(x, -((x - 1.78) ** 2)) is None  # a maximum
    assert parabola_minimum(x, (x - 1.95) ** 2) is None  # the minimum beyond the samples
    assert parabola_minimum(x[:2], x[:2]) is None


def test_robust_frames_leave_out_a_missed_pose():
    used = robust_frames(np.array([0.06, 0.32, 0.09, 0.11]))  # jumps_B's frames, 51 the missed one
    np.testing.assert_array_equal(used, [True, False, True, True])
    assert robust_frames(np.array([0.1, 0.12, 0.15])).all()
    assert robust_frames(np.zeros(3)).all()


def test_height_profile_walks_to_the_minimum_between_its_steps():
    # an energy whose minimum (1.913 m) is beyond the first stencil (1.67-1.83 m, step 4 cm) and
    # between two steps: the stencil moves, and the parabola reads the minimum to a millimetre
    shape = CapsuleShape()
    calls = []

    def posed_at(f):
        calls.append(float(f[0]))
        e = 2.0 * (f[0] - 1.913) ** 2 + 0.05
        return np.zeros((2, 25)), e, np.array([e, e])

    class Energy:
        pass

    energy = Energy()
    energy.shape = shape
    prof = height_profile(energy, np.array([1.75]), 0.04, 5, posed_at)
    assert prof.heights[prof.best] == pytest.approx(1.913, abs=1e-3)
    assert prof.vertex == pytest.approx(1.913, abs=1e-3)
    assert len(calls) == len(set(np.round(calls, 5)))  # no height refitted twice
    assert max(calls) <= 1.75 + MAX_PROBE + 1e-9
    # at the shape space's bound the stencil stops there
    prof = height_profile(energy, np.array([2.0]), 0.04, 5, lambda f: (None, float((f[0] - 2.3) ** 2), None))
    assert prof.heights[prof.best] == pytest.approx(shape.upper[0])


def test_fit_shape_finds_the_height_the_held_poses_keep(walk):
    # poses that "hold" any height (a refit that keeps them, as poses fitted on a short body do): the
    # shape step alone cannot leave the 1.75 m start; the height profile finds the true 1.90 m
    frames = [0, 6, 11]
    shape, energy = _walk_energy(walk, frames)
    calls = []

    def keep(k, body, pose, rng, local=True):
        calls.append(k)
        return pose, 0.0

    settings = ShapeFitSettings(rounds=2, evals=40, probe=0.04, sigma=1e-6)  # the shape step stays put
    features, out, records = fit_shape(energy, np.array([1.75]), settings, np.random.default_rng(0), keep)
    # within issue 16's 1.5 cm (from a start 15 cm short); 1.04 cm on the silhouettes of the soft outline
    assert abs(features[0] - TALL) < 0.015, records
    first = [p["height"] for p in records[0]["profile"]]
    assert first[:5] == pytest.approx([1.67, 1.71, 1.75, 1.79, 1.83], abs=1e-4)  # then moved up
    assert max(first) > 1.83
    assert np.diff(sorted(p["height"] for p in records[1]["profile"])).min() < 0.021  # the step halved
    assert len(calls) % len(frames) == 0 and out.shape == (3, 25)
    assert records[-1]["energy"] <= records[0]["energy_before"]


def test_fit_shape_leaves_a_missed_pose_out(walk):
    # one frame's pose badly wrong (turned 90 degrees, a leg kicked up): its XOR is several times the
    # others', it takes no part in the shape, and the height is still found
    frames = [0, 6, 11]
    truth = np.load(walk / "gt" / "poses.npz")["poses"][frames]
    bad = truth.copy()
    sk = CapsuleShape().make(np.array([1.75])).skeleton
    bad[1, sk.dof_index("root_yaw")] += np.pi / 2
    bad[1, sk.dof_index("l_hip_flexion")] += 1.2
    shape, energy = _walk_energy(walk, frames, bad)
    seen = []

    def keep(k, body, pose, rng, local=True):
        seen.append(k)
        return pose, 0.0

    settings = ShapeFitSettings(rounds=2, evals=40, probe=0.04, sigma=1e-6)
    features, out, records = fit_shape(energy, np.array([1.75]), settings, np.random.default_rng(0), keep)
    assert records[0]["left_out"] == [1] and records[1]["left_out"] == [1]
    assert records[0]["per_frame"][1] > 2 * np.median(records[0]["per_frame"])
    assert seen.count(1) == 2  # searched wide before round 2 and on the final body, never in the profile
    # within issue 16's 1.5 cm (from a start 15 cm short); 1.04 cm on the silhouettes of the soft outline
    assert abs(features[0] - TALL) < 0.015, records
    np.testing.assert_array_equal(energy.weights, 1.0)  # restored


def test_turned_pose_is_the_frontal_mirror_with_left_and_right_swapped():
    from pipeline.body.kinematics import joint_positions
    from pipeline.body.limits import load_joint_limits
    from pipeline.track.init import facing, turned_pose

    sk = capsule_subject(height=TALL).skeleton
    limits = load_joint_limits(sk)
    names = list(sk.joint_names)
    swap = [names.index(n.replace("Left", "#").replace("Right", "Left").replace("#", "Right")) for n in names]
    rng = np.random.default_rng(5)
    for _ in range(5):
        pose = rng.uniform(limits.lower, limits.upper)
        pose[sk.dof_index("root_pitch")] = 0.0  # upright (the mirror is exact then)
        turned = turned_pose(pose, sk)
        a, b = joint_positions(np.stack([pose, turned]), sk)
        hips, front = a[names.index("Hips")], facing(pose, sk)
        mirrored = a - 2.0 * ((a - hips) @ front)[:, None] * front
        np.testing.assert_allclose(b[swap], mirrored, atol=1e-9)
        assert float(facing(turned, sk) @ front) == pytest.approx(-1.0)  # it faces the other way
        back = turned_pose(turned, sk)
        back[sk.dof_index("root_yaw")] -= 2.0 * np.pi
        np.testing.assert_allclose(back, pose, atol=1e-12)  # twice turned is the pose


def test_fast_makehuman_bodies_match_make_subject(small_shape_space, mocap_assets):
    from conftest import SMALL_GRID

    from pipeline.body import proxy as px
    from pipeline.body import shape_space as ss
    from pipeline.track.init import MakeHumanShape

    shape = MakeHumanShape(mocap_assets.parent / f"shape_space_grid{SMALL_GRID}_v{ss.FORMAT_VERSION}.npz")
    rng = np.random.default_rng(3)
    for _ in range(3):
        f = rng.uniform(shape.lower, shape.upper)
        body = shape.make(f)
        s = shape._subject(f)
        mesh = px.make_proxy(s, atlas=False).body_mesh()
        np.testing.assert_allclose(body.mesh.vertices, mesh.vertices, atol=1e-9)
        np.testing.assert_allclose(body.skeleton.rest_positions, s.skeleton().rest_positions, atol=1e-9)
        assert abs(shape.standing_height(body, f) - s.measured["height"]) < 1e-12


# ------------------------------------------------------------------------------------------------
# options


@pytest.mark.parametrize(
    "option, value, field",
    [
        ("--shape-frames", "0", "shape_frames"),
        ("--shape-frames", "17", "shape_frames"),
        ("--shape-rounds", "0", "shape_rounds"),
        ("--shape-evals", "3", "shape_evals"),
        ("--shape-pose-evals", "-1", "shape_pose_evals"),
        ("--shape-probe", "-0.01", "shape_probe"),
        ("--shape-probe", "0.5", "shape_probe"),
    ],
)
def test_bad_shape_options_are_refused_before_any_work(walk, tmp_path, capsys, option, value, field):
    out = tmp_path / "subject"
    assert main(["init", str(walk), "--out", str(out), "--body", "capsule", option, value]) == 2
    assert field in capsys.readouterr().err
    assert not out.exists()
    with pytest.raises(InputError) as err:
        InitConfig(**{field: float(value) if field == "shape_probe" else int(value)})
    assert err.value.field == field


# ------------------------------------------------------------------------------------------------
# the fit


@pytest.mark.slow
def test_the_height_comes_out_of_the_fit(walk, tmp_path):
    # a 1.90 m capsule performer, no offset: the multi-frame fit finds the height; the summary records
    # the frames, their energies, and per-frame snapshots. The poses need a real budget for the height
    # to be seen: at 20 x 4 particles and 600 pose evaluations per frame the joint XOR stayed at 0.29 and
    # its minimum sat at 1.83 m (4 rounds as 2); at this budget XOR 0.19 and 1.906 m (start 1.84 m)
    config = InitConfig(particles=60, layers=6, refine_evals=6000, refine_restarts=1, shape_frames=3,
                        shape_rounds=2, shape_evals=300, shape_pose_evals=3000, long_side=200)  # fmt: skip
    summary = run_init(walk, tmp_path / "subject", body="capsule", config=config)
    fit = summary["shape_fit"]
    assert abs(summary["standing_height_m"] - summary["true_height_m"]) < 0.015, summary["standing_height_m"]
    assert len(fit["frames"]) == 3 and fit["frames"][0] == 0 and len(set(fit["frames"])) == 3
    assert len(fit["per_frame"]) == 3 and all(np.isfinite(p["energy"]) for p in fit["per_frame"])
    assert [r["round"] for r in fit["rounds"]] == [1, 2]
    assert fit["rounds"][-1]["energy"] <= fit["rounds"][0]["energy_before"]
    shots = sorted(p.name for p in (tmp_path / "subject" / "init" / "shape").glob("*.png"))
    assert shots == [f"round{r}_frame{f:06d}.png" for r in (1, 2) for f in sorted(fit["frames"])]
    on_disk = json.loads((tmp_path / "subject" / "init" / "summary.json").read_text())
    assert on_disk["shape_fit"]["frames"] == fit["frames"]
