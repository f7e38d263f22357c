"""The data-driven body: a PCA shape space of MakeHuman bodies controlled by intuitive features.

Thesis 4.3.2 / 4.3.2.1. A population of bodies is synthesised from MakeHuman's macro targets
(:mod:`pipeline.body.macros`); Blender loads the base mesh and the targets as shape keys
(``blender_addon/builders/shape_set.py``) and hands their arrays to :func:`fit`, which is pure numpy:

- every body is ``x = basis + sum_t w_t d_t`` with the target weights ``w`` from MakeHuman's macro
  interpolation, put on the floor (min z = 0);
- measured features per body (:mod:`pipeline.body.measure`): standing height (m), weight, chest /
  waist / hip circumferences, plus the generating gender and muscle values;
- the rig's bone ends follow every body (:mod:`pipeline.body.rig_placement`);
- PCA (mean, SVD, variances; 25 components by default);
- the linear regression ``M = P F+`` (eq. 4.3.2.1) from the feature vector
  ``f = (height, weight, muscle, gender, shape, 1)`` to the PCA weights ``p = M f``, and delta-feature
  editing ``dp = M df``.

:func:`save` / :func:`load` keep it in ``shape_space.npz`` (:data:`FORMAT_VERSION`).

Conventions: world frame, metres, Z up (MakeHuman's ``(x, y, z)`` decimetres map to
``(x, -z, y) * 0.1``). Vertex arrays of the shape space hold the body proper first
(``n_body_vertices``) followed by the joint helper vertices the rig uses to place bone ends.
``shape`` is the waist-to-hip circumference ratio.
"""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.body.assets import cache_dir
from pipeline.body.macros import MEASURE_TARGETS, PROPERTIES, PROPERTY_RANGES
from pipeline.body.measure import (
    is_torso_bone,
    measure_bodies,
    measure_landmarks,
    quads_to_triangles,
    unique_edges,
)
from pipeline.body.rig_placement import JointPlacement, rig_vertex_sets
from pipeline.core.atomic import atomic_save
from pipeline.core.blender_job import BlenderJob
from pipeline.core.errors import InputError, MissingInputError
from pipeline.core.progress import Progress, report
from pipeline.core.validate import as_rng

log = logging.getLogger(__name__)

FEATURES = ("height", "weight", "muscle", "gender", "shape")
FEATURE_UNITS = {
    "height": "m",
    "weight": "kg",
    "muscle": "0..1",
    "gender": "0 female .. 1 male",
    "shape": "waist/hip ratio",
}
FORMAT_VERSION = 1


# --------------------------------------------------------------------------------------------------
# The shape space


@dataclass(frozen=True, eq=False)
class ShapeSpace:
    """PCA shape space with the feature regression (thesis 4.3.2 / 4.3.2.1).

    Attributes
    ----------
    mean : (V, 3) float64 mean vertices, metres (body proper first, then joint helper vertices).
    components : (K, V, 3) float64 orthonormal principal directions (as flattened vectors).
    variances : (K,) variance of the population along each component, m^2.
    n_body_vertices : vertices ``[:n_body_vertices]`` are the body surface.
    faces : (F, 4) int quads of the body surface.
    face_uvs : (F, 4) int indices into ``uvs``; uvs : (T, 2) MakeHuman's UVs.
    joints : :class:`JointPlacement` of the cmu_mb rig (indices into the V vertices).
    skin_bones : (B,) rig bone names of the skin weights; skin_weights : (n_body_vertices, B).
    regression : (K, 6) ``M`` with ``p = M (height, weight, muscle, gender, shape, 1)``.
    inverse_regression : (5, K + 1) least-squares estimate of the features from ``(p, 1)``; gives a
        body's muscle tone and gender "as it looks" (the generating values are not measurable).
    feature_low, feature_high, feature_mean : (5,) ranges and means of the population's features.
    torso_edges : (E, 2) edges sliced for the tape measures; measure_sets : 3 vertex sets whose mean
        height is the chest / waist / hip slice level.
    info : build report (variance explained, held-out error, timing, grid).
    proxy : the tracking proxy's topology bound to the body surface: ``triangles`` (Fp, 3) over proxy
        vertices, ``tri`` (Vp,) index into ``quads_to_triangles(faces)``, ``bary`` (Vp, 3).
    population : the synthesised bodies' ``properties`` (N, 8), ``features`` (N, 5) and PCA
        ``weights`` (N, K), where kept.
    """

    mean: np.ndarray
    components: np.ndarray
    variances: np.ndarray
    n_body_vertices: int
    faces: np.ndarray
    face_uvs: np.ndarray
    uvs: np.ndarray
    joints: JointPlacement
    skin_bones: tuple[str, ...]
    skin_weights: np.ndarray
    regression: np.ndarray
    inverse_regression: np.ndarray
    feature_low: np.ndarray
    feature_high: np.ndarray
    feature_mean: np.ndarray
    torso_edges: np.ndarray
    measure_sets: tuple[np.ndarray, ...]
    info: dict = field(default_factory=dict)
    population: dict = field(default_factory=dict)
    proxy: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        v = self.mean.shape[0]
        if self.mean.shape != (v, 3):
            raise InputError(f"expected (V, 3), got {self.mean.shape}", field="mean")
        if self.components.ndim != 3 or self.components.shape[1:] != (v, 3):
            raise InputError(f"expected (K, {v}, 3), got {self.components.shape}", field="components")
        k = self.components.shape[0]
        if self.variances.shape != (k,) or self.regression.shape != (k, len(FEATURES) + 1):
            raise InputError("variances / regression do not match the components", field="regression")
        if self.skin_weights.shape != (self.n_body_vertices, len(self.skin_bones)):
            raise InputError("skin weights do not match the body vertices", field="skin_weights")

    @property
    def n_components(self) -> int:
        return int(self.components.shape[0])

    def vertices(self, weights: np.ndarray) -> np.ndarray:
        """Vertices ``(..., V, 3)`` of PCA weights ``(..., K)``: ``mean + sum_k p_k c_k``."""
        p = np.asarray(weights, dtype=np.float64)
        return self.mean + np.tensordot(p, self.components, axes=([-1], [0]))

    def project(self, vertices: np.ndarray) -> np.ndarray:
        """PCA weights ``(..., K)`` of vertices ``(..., V, 3)``."""
        d = np.asarray(vertices, dtype=np.float64) - self.mean
        return np.tensordot(d, self.components, axes=([-2, -1], [1, 2]))

    def feature_vector(self, features: dict[str, float]) -> np.ndarray:
        """``(height, weight, muscle, gender, shape, 1)``; missing features take the population mean."""
        f = np.append(self.feature_mean.copy(), 1.0)
        for name, value in features.items():
            f[FEATURES.index(name)] = value
        return f

    def weights_from_features(self, features: np.ndarray) -> np.ndarray:
        """``p = M f`` (eq. 4.3.2.1) for feature vectors ``(..., 6)``."""
        return np.asarray(features, dtype=np.float64) @ self.regression.T

    def estimate_features(self, weights: np.ndarray) -> np.ndarray:
        """Features ``(..., 5)`` estimated from PCA weights ``(..., K)`` (inverse regression)."""
        p = np.asarray(weights, dtype=np.float64)
        return p @ self.inverse_regression[:, :-1].T + self.inverse_regression[:, -1]

    def edit(self, weights: np.ndarray, delta_features: np.ndarray) -> np.ndarray:
        """Delta-feature editing ``p' = p + M df`` with ``df (..., 5)`` (no constant term)."""
        df = np.asarray(delta_features, dtype=np.float64)
        return np.asarray(weights, dtype=np.float64) + df @ self.regression[:, :-1].T

    def measure(self, vertices: np.ndarray) -> dict[str, np.ndarray]:
        """Measured features of bodies ``(N, V, 3)`` (already on the floor); see :func:`measure_bodies`."""
        return measure_bodies(
            vertices,
            self.n_body_vertices,
            quads_to_triangles(self.faces),
            self.torso_edges,
            self.measure_sets,
        )


# --------------------------------------------------------------------------------------------------
# Building the shape space: the steps of fit


def _place_joints(
    rig: dict, base_faces: np.ndarray, face_groups: np.ndarray, gid: dict[str, int], n_body: int, n_base: int
) -> tuple[JointPlacement, np.ndarray]:
    """The rig's joint placement over the shape-space vertices, and those vertices' base-mesh indices.

    The shape-space vertex order is the body surface (``n_body`` vertices) followed by the helper
    vertices the rig places bone ends with; returns the placement and ``keep`` (base-mesh index of
    every shape-space vertex).
    """

    def group_vertices(name: str) -> np.ndarray:
        if name not in gid:
            raise InputError(f"rig names helper {name!r}, not in the base mesh", field="cube_name")
        return np.unique(np.asarray(base_faces)[face_groups == gid[name]])

    names, parents, rolls, sets0 = rig_vertex_sets(rig, group_vertices)
    helper = np.setdiff1d(np.unique(np.concatenate(sets0)), np.arange(n_body))
    keep = np.concatenate([np.arange(n_body), helper])  # shape-space vertex order
    remap = np.full(n_base, -1, dtype=np.int64)
    remap[keep] = np.arange(keep.size)
    joints = JointPlacement(
        tuple(names), np.asarray(parents), np.asarray(rolls), tuple(remap[s] for s in sets0)
    )
    return joints, keep


def _skin_weights(skin: dict, skin_bones: tuple[str, ...], n_body: int) -> np.ndarray:
    """(n_body, B) skin weights over the rig bones from ``weights.cmu_mb.json``, rows normalised."""
    skin_w = np.zeros((n_body, len(skin_bones)))
    for b, pairs in skin["weights"].items():
        if b not in skin_bones:
            continue
        a = np.asarray(pairs, dtype=np.float64).reshape(-1, 2)
        vi = a[:, 0].astype(np.int64)
        ok = vi < n_body
        skin_w[vi[ok], skin_bones.index(b)] += a[ok, 1]
    skin_w /= np.maximum(skin_w.sum(axis=1, keepdims=True), 1e-12)
    return skin_w


def _torso_edges(faces: np.ndarray, skin_bones: tuple[str, ...], skin_w: np.ndarray) -> np.ndarray:
    """(E, 2) edges between torso vertices (dominant bone a torso bone): what the tape measures slice."""
    torso_bone = np.array([is_torso_bone(b) for b in skin_bones])
    torso_v = torso_bone[np.argmax(skin_w, axis=1)]
    edges = unique_edges(faces)
    return edges[torso_v[edges[:, 0]] & torso_v[edges[:, 1]]]


def _tape_measure_sets(deltas: np.ndarray, target_names: list[str], n_body: int) -> tuple[np.ndarray, ...]:
    """Chest, waist, hip landmark vertex sets: the vertices each ``measure-*-circ-incr`` target moves most."""
    measure_d = {
        k: deltas[target_names.index(f"torso/{s}-incr.target.gz"), :n_body]
        for k, s in MEASURE_TARGETS.items()
        if f"torso/{s}-incr.target.gz" in target_names
    }
    if len(measure_d) != 3:
        raise InputError("the population must vary chest, waist and hip", field="properties")
    return measure_landmarks(measure_d)


def _measure_population(
    b_s: np.ndarray,
    d_s: np.ndarray,
    w_all: np.ndarray,
    n_body: int,
    triangles: np.ndarray,
    torso_edges: np.ndarray,
    measure_sets: tuple[np.ndarray, ...],
    chunk: int,
    progress: Progress | None,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Every body ``x_i = basis + W_i D + s_i e_z`` put on the floor and measured, ``chunk`` at a time.

    Returns the floor shifts ``s`` (N,) and the measured features (:func:`measure_bodies`), (N,) each.
    """
    n, vs = w_all.shape[0], b_s.shape[0]
    floor = np.empty(n)
    feats = {k: np.empty(n) for k in ("height", "volume", "weight", "chest", "waist", "hip", "shape")}
    for start in range(0, n, chunk):
        stop = min(n, start + chunk)
        x = b_s + (w_all[start:stop] @ d_s[:-1]).reshape(stop - start, vs, 3)
        floor[start:stop] = -x[:, :n_body, 2].min(axis=1)
        x[..., 2] += floor[start:stop, None]
        m = measure_bodies(x, n_body, triangles, torso_edges, measure_sets)
        for k in feats:
            feats[k][start:stop] = m[k]
        report(progress, stop, 2 * n, "measuring bodies")
    return floor, feats


def _pca(
    w_ext: np.ndarray, d_s: np.ndarray, b_s: np.ndarray, train: np.ndarray, n_components: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """PCA (thesis 4.3.2) of the training bodies: SVD of the centred data ``X_c = W_c D`` via ``D^T = Q R``.

    Exact and small: the bodies are combinations of the T + 1 keys ``d_s``, so the SVD is of
    ``W_c R^T`` (N x (T + 1)) instead of the N x 3V data.

    Returns
    -------
    w_mean : (T + 1,) mean key weights; mean_flat : (3 vs,) mean body.
    comps : (K, 3 vs) orthonormal principal directions; variances_all : every component's variance.
    proj : (N, K) PCA weights of every body (training or not).
    """
    w_mean = w_ext[train].mean(axis=0)
    q, r = np.linalg.qr(d_s.T)
    _, sing, vt = np.linalg.svd((w_ext[train] - w_mean) @ r.T, full_matrices=False)
    k = min(n_components, vt.shape[0])
    comps = vt[:k] @ q.T  # (K, 3 vs) orthonormal rows
    variances_all = sing**2 / max(len(train) - 1, 1)
    mean_flat = b_s.ravel() + w_mean @ d_s
    proj = (w_ext - w_mean) @ (d_s @ comps.T)  # (N, K) PCA weights of every body
    return w_mean, mean_flat, comps, variances_all, proj


def _heldout_error(
    w_ext: np.ndarray,
    w_mean: np.ndarray,
    d_s: np.ndarray,
    comps: np.ndarray,
    proj: np.ndarray,
    hold: np.ndarray,
    n_body: int,
    chunk: int,
) -> float:
    """Mean vertex error (mm) of the held-out bodies' PCA reconstruction (NaN when none is held out)."""
    if not len(hold):
        return float("nan")
    vs = d_s.shape[1] // 3
    errs = []
    for start in range(0, len(hold), chunk):
        idx = hold[start : start + chunk]
        resid = (w_ext[idx] - w_mean) @ d_s - proj[idx] @ comps
        errs.append(np.linalg.norm(resid.reshape(len(idx), vs, 3)[:, :n_body], axis=2).mean(axis=1))
    return float(np.concatenate(errs).mean() * 1000.0)


def _feature_matrix(feats: dict[str, np.ndarray], properties: np.ndarray) -> np.ndarray:
    """(6, N) ``F``: measured height, weight, generating muscle and gender, measured shape, 1."""
    n = len(feats["height"])
    return np.stack(
        [
            feats["height"],
            feats["weight"],
            properties[:, PROPERTIES.index("muscle")],
            properties[:, PROPERTIES.index("gender")],
            feats["shape"],
            np.ones(n),
        ]
    )


def _regressions(proj: np.ndarray, fmat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``M = P F+`` (eq. 4.3.2.1) and the inverse regression of the features from ``(p, 1)``."""
    n = proj.shape[0]
    regression = proj.T @ np.linalg.pinv(fmat)
    inverse = fmat[:-1] @ np.linalg.pinv(np.concatenate([proj.T, np.ones((1, n))]))
    return regression, inverse


def fit(
    basis: np.ndarray,
    deltas: np.ndarray,
    target_names: list[str],
    target_weights: np.ndarray,
    properties: np.ndarray,
    *,
    base_faces: np.ndarray,
    base_face_uvs: np.ndarray,
    uvs: np.ndarray,
    face_groups: np.ndarray,
    group_names: tuple[str, ...],
    rig: dict,
    skin: dict,
    n_components: int = 25,
    holdout: float = 0.1,
    rng: np.random.Generator | int | None = 0,
    chunk: int = 256,
    progress: Progress | None = None,
) -> ShapeSpace:
    """Build the shape space from the base mesh and target arrays that Blender extracted.

    Parameters
    ----------
    basis : (V0, 3) base mesh vertices, world metres (all hm08 vertices, helpers included).
    deltas : (T, V0, 3) target offsets (shape key minus basis), world metres.
    target_names : the T target names (for the record); target_weights : (N, T) per body.
    properties : (N, 8) generating property values (:data:`pipeline.body.macros.PROPERTIES`).
    base_faces, base_face_uvs, uvs, face_groups, group_names : the base mesh (see ``BaseMesh``).
    rig : the ``rig.cmu_mb.json`` dict; skin : the ``weights.cmu_mb.json`` dict.
    n_components : principal components kept (25 in the thesis).
    holdout : fraction of bodies left out of the PCA fit to measure the reconstruction error.
    rng : split generator or seed; chunk : bodies per batch; progress : callback.
    """
    t0 = time.perf_counter()
    basis = np.asarray(basis, dtype=np.float64)
    deltas = np.asarray(deltas, dtype=np.float64)
    w_all = np.asarray(target_weights, dtype=np.float64)
    n, t = w_all.shape
    if deltas.shape != (t, *basis.shape):
        raise InputError(f"expected ({t}, {basis.shape[0]}, 3) deltas, got {deltas.shape}", field="deltas")
    gid = {g: i for i, g in enumerate(group_names)}
    body_gi = gid["body"]
    faces = np.asarray(base_faces)[face_groups == body_gi]
    n_body = int(faces.max()) + 1

    # The rig, the skin weights and the tape measures, on the body surface + helper vertices.
    joints, keep = _place_joints(rig, base_faces, face_groups, gid, n_body, basis.shape[0])
    vs = keep.size
    skin_bones = joints.bone_names
    skin_w = _skin_weights(skin, skin_bones, n_body)
    torso_edges = _torso_edges(faces, skin_bones, skin_w)
    measure_sets = _tape_measure_sets(deltas, target_names, n_body)

    # Every body x_i = basis + W_i D + s_i e_z (s_i puts it on the floor): low rank, exact (T + 1 keys).
    b_s = basis[keep]
    d_s = np.concatenate([deltas[:, keep].reshape(t, -1), np.tile([0.0, 0.0, 1.0], vs)[None]], axis=0)
    floor, feats = _measure_population(
        b_s, d_s, w_all, n_body, quads_to_triangles(faces), torso_edges, measure_sets, chunk, progress
    )
    w_ext = np.concatenate([w_all, floor[:, None]], axis=1)

    # PCA on a training split, the held-out bodies measure the reconstruction error.
    gen = as_rng(rng)
    n_hold = int(round(holdout * n)) if n >= 20 else 0
    perm = gen.permutation(n)
    hold, train = np.sort(perm[:n_hold]), np.sort(perm[n_hold:])
    w_mean, mean_flat, comps, variances_all, proj = _pca(w_ext, d_s, b_s, train, n_components)
    k = comps.shape[0]
    hold_err = _heldout_error(w_ext, w_mean, d_s, comps, proj, hold, n_body, chunk)
    report(progress, 2 * n, 2 * n, "PCA done")

    # Regression M = P F+ (eq. 4.3.2.1) over all bodies.
    fmat = _feature_matrix(feats, properties)
    regression, inverse = _regressions(proj, fmat)
    info = {
        "format": FORMAT_VERSION,
        "bodies": int(n),
        "train_bodies": int(len(train)),
        "heldout_bodies": int(n_hold),
        "targets": list(target_names),
        "variance_explained": float(variances_all[:k].sum() / variances_all.sum()),
        "heldout_mean_vertex_error_mm": hold_err,
        "fit_seconds": time.perf_counter() - t0,
        "feature_units": FEATURE_UNITS,
        "property_ranges": PROPERTY_RANGES,
    }
    log.info(
        "shape space: %d bodies, %d components explain %.4f of the variance, held-out error %.2f mm",
        n,
        k,
        info["variance_explained"],
        hold_err,
    )
    f5 = fmat[:-1].T
    return ShapeSpace(
        mean=mean_flat.reshape(vs, 3),
        components=comps.reshape(k, vs, 3),
        variances=variances_all[:k],
        n_body_vertices=n_body,
        faces=faces,
        face_uvs=np.asarray(base_face_uvs)[face_groups == body_gi],
        uvs=np.asarray(uvs),
        joints=joints,
        skin_bones=skin_bones,
        skin_weights=skin_w,
        regression=regression,
        inverse_regression=inverse,
        feature_low=f5.min(axis=0),
        feature_high=f5.max(axis=0),
        feature_mean=f5.mean(axis=0),
        torso_edges=torso_edges,
        measure_sets=measure_sets,
        info=info,
        population={"properties": np.asarray(properties), "features": f5, "weights": proj},
    )


# --------------------------------------------------------------------------------------------------
# Storage


def default_path(cache: str | os.PathLike | None = None) -> Path:
    """Cached shape space: ``<cache>/shape_space.npz``."""
    return (Path(cache) if cache is not None else cache_dir()) / "shape_space.npz"


def save(space: ShapeSpace, path: str | os.PathLike) -> Path:
    """Write ``shape_space.npz`` atomically (float32 geometry, float64 regression)."""
    idx, offs = space.joints.flat()
    ms_idx = np.concatenate(space.measure_sets)
    ms_off = np.cumsum([0] + [len(s) for s in space.measure_sets])
    arrays = dict(
        mean=space.mean.astype(np.float32),
        components=space.components.astype(np.float32),
        variances=space.variances,
        n_body_vertices=np.int64(space.n_body_vertices),
        faces=space.faces.astype(np.int32),
        face_uvs=space.face_uvs.astype(np.int32),
        uvs=space.uvs.astype(np.float32),
        joint_bones=np.asarray(space.joints.bone_names),
        joint_parents=space.joints.parents,
        joint_rolls=space.joints.rolls,
        joint_set_indices=idx,
        joint_set_offsets=offs,
        skin_bones=np.asarray(space.skin_bones),
        skin_weights=space.skin_weights.astype(np.float32),
        regression=space.regression,
        inverse_regression=space.inverse_regression,
        feature_names=np.asarray(FEATURES),
        feature_low=space.feature_low,
        feature_high=space.feature_high,
        feature_mean=space.feature_mean,
        torso_edges=space.torso_edges.astype(np.int32),
        measure_set_indices=ms_idx,
        measure_set_offsets=ms_off,
        info=np.asarray(json.dumps(space.info)),
    )
    if space.proxy:
        arrays.update(
            proxy_triangles=space.proxy["triangles"],
            proxy_tri=space.proxy["tri"],
            proxy_bary=space.proxy["bary"],
        )
    pop = space.population
    if pop:
        arrays.update(
            population_properties=pop["properties"],
            population_features=pop["features"],
            population_weights=pop["weights"],
        )
    atomic_save(path, lambda f: np.savez_compressed(f, **arrays))
    return Path(path)


def load(path: str | os.PathLike | None = None) -> ShapeSpace:
    """Read ``shape_space.npz`` (default: the cached one); the error says how to build it."""
    path = Path(path) if path is not None else default_path()
    if not path.is_file():
        raise MissingInputError(
            "no shape space; run `mocap shape-space build` (after `mocap assets fetch`)", path=path
        )
    try:
        z = np.load(path, allow_pickle=False)
        info = json.loads(str(z["info"]))
        if info.get("format") != FORMAT_VERSION:
            raise InputError(
                f"shape space format {info.get('format')} (expected {FORMAT_VERSION}); "
                "rebuild with `mocap shape-space build`",
                path=path,
            )
        sets_idx, sets_off = z["joint_set_indices"], z["joint_set_offsets"]
        sets = tuple(sets_idx[a:b] for a, b in zip(sets_off[:-1], sets_off[1:], strict=True))
        ms = tuple(
            z["measure_set_indices"][a:b]
            for a, b in zip(z["measure_set_offsets"][:-1], z["measure_set_offsets"][1:], strict=True)
        )
        joints = JointPlacement(
            tuple(str(s) for s in z["joint_bones"]), z["joint_parents"], z["joint_rolls"], sets
        )
        space = ShapeSpace(
            mean=z["mean"].astype(np.float64),
            components=z["components"].astype(np.float64),
            variances=z["variances"],
            n_body_vertices=int(z["n_body_vertices"]),
            faces=z["faces"].astype(np.int64),
            face_uvs=z["face_uvs"].astype(np.int64),
            uvs=z["uvs"].astype(np.float64),
            joints=joints,
            skin_bones=tuple(str(s) for s in z["skin_bones"]),
            skin_weights=z["skin_weights"].astype(np.float64),
            regression=z["regression"],
            inverse_regression=z["inverse_regression"],
            feature_low=z["feature_low"],
            feature_high=z["feature_high"],
            feature_mean=z["feature_mean"],
            torso_edges=z["torso_edges"].astype(np.int64),
            measure_sets=ms,
            info=info,
            population={
                "properties": z["population_properties"],
                "features": z["population_features"],
                "weights": z["population_weights"],
            }
            if "population_properties" in z.files
            else {},
            proxy={
                "triangles": z["proxy_triangles"].astype(np.int64),
                "tri": z["proxy_tri"].astype(np.int64),
                "bary": z["proxy_bary"],
            }
            if "proxy_triangles" in z.files
            else {},
        )
        return space
    except (KeyError, ValueError, OSError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(
            f"unreadable shape space ({exc}); rebuild with `mocap shape-space build`", path=path
        ) from None


def build_job(
    out: Path, grid: int, subset: int | None, seed: int, components: int, *extra: str
) -> BlenderJob:
    """The Blender job that builds the shape space into ``out`` (``extra``: more builder arguments)."""
    args = ["--grid", str(grid), "--seed", str(seed), "--components", str(components), "--out", str(out)]
    if subset is not None:
        args += ["--subset", str(subset)]
    return BlenderJob("shape space build", "blender_addon.builders.shape_set", (*args, *extra))
