"""Sweep tests on the articulated capsule body (FK + LBS) rendered from 4 cameras at 160x120.

For the known pose ``CAPSULE_TRUE_POSE`` (every DOF away from rest), each likelihood's energy along
each DOF (+-10 cm / +-30 deg) must have its minimum at the true value. Tolerance: one sweep step
(fast test: 5 steps, i.e. 5 cm / 15 deg; slow test: 9 steps, 2.5 cm / 7.5 deg), evaluated at the last
annealing layer (hard silhouettes, full-resolution observations). Measured: every likelihood finds
every one of the 25 DOFs at exactly offset 0 at 9 steps. At the first layer the relaxed energy
(m = 8 px) and the blurred gradual sampling may lean by up to two steps, which the slow test allows.
"""

import numpy as np
import pytest

pytest.importorskip("pipeline.body.primitives")

from pipeline.observe import likelihood as L  # noqa: E402
from pipeline.observe import synthetic as S  # noqa: E402
from pipeline.observe.sweep import standard_offsets, sweep_dof  # noqa: E402

SIZE = (160, 120)


@pytest.fixture(scope="module")
def body_scene():
    scene, true = S.capsule_scene(SIZE, 4)
    return scene, S.observe(scene, true), true


@pytest.fixture()
def body_frame(body_scene):
    # fresh likelihoods per test: gradual sampling keeps state (block statistics, subdivisions)
    scene, obs, true = body_scene
    liks = {
        "xor": L.SilhouetteXOR(obs, scene),
        "silhouette": L.RelaxedSilhouette(obs, scene),
        "colour": L.ColourLab(obs, scene),
        "ciede2000": L.ColourDeltaE(obs, scene, n_samples=1500),
        "mi": L.MutualInformationLikelihood(obs, scene),
        "gradual": L.GradualSampling(obs, scene),
        "compressive": L.CompressiveLikelihood(obs, scene),
        "compressive-dct": L.CompressiveLikelihood(obs, scene, measurement="dct"),
    }
    return scene, obs, true, liks


def _check(liks, true, dofs, steps, layer, tolerance_steps):
    bad = []
    for lik in liks.values():
        lik.set_layer(layer)
    for d in dofs:
        off = standard_offsets("translation" if d < 3 else "rotation", steps)
        step = off[1] - off[0]
        for name, lik in liks.items():
            r = sweep_dof(lik, true, d, off)
            if name in ("silhouette", "gradual") and layer == 0:
                tol = 2
            else:
                tol = tolerance_steps
            if abs(r.argmin_offset) > tol * step + 1e-12:
                bad.append((name, d, r.argmin_offset))
    assert not bad, bad


def test_projection_matches_camera_model(body_frame):
    scene, _, true, _ = body_frame
    verts = scene.vertices(true[None])
    np.testing.assert_allclose(scene.screen(true[None]), scene.screen_reference(verts), atol=1e-9)


def test_body_sweeps_fast(body_frame):
    _, _, true, liks = body_frame
    _check(liks, true, dofs=(0, 3, 20), steps=5, layer=9, tolerance_steps=1)


@pytest.mark.slow
@pytest.mark.parametrize("layer", [9, 0])
def test_body_sweeps_all_dofs(body_frame, layer):
    _, _, true, liks = body_frame
    _check(liks, true, dofs=range(25), steps=9, layer=layer, tolerance_steps=1)
