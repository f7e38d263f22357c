"""Linear blend skinning, the thesis' skeletal subspace deformation (eq. 4.3), batched over poses.

A rest-pose vertex ``v_0`` goes to

    v_d = ( sum_i w_i T_i(theta) T_rest_i^-1 ) v_0                       (eq. 4.3)

where ``T_i(theta)`` is joint ``i``'s world transform in the pose and ``T_rest_i`` in the rest pose;
the product ``T_i(theta) T_rest_i^-1`` is :func:`pipeline.body.kinematics.skinning_transforms`.

Weights come in two forms: dense ``(V, J)``, or sparse top-``K`` ``(V, K)`` joint indices plus
``(V, K)`` weights (what :class:`~pipeline.body.mesh.BodyMesh` stores). Three implementations give
the same numbers: a numba kernel (the default for sparse weights, a serial loop), a numpy
path (blended 3x4 matrices, chunked over poses) and a per-pose readable reference.
"""

from __future__ import annotations

import logging

import numpy as np

from pipeline.body.kinematics import forward_kinematics, skinning_transforms
from pipeline.body.mesh import BodyMesh
from pipeline.body.skeleton import BodySkeleton
from pipeline.core.errors import InputError

log = logging.getLogger(__name__)

try:
    import numba

    _HAVE_NUMBA = True
except ImportError:  # pragma: no cover - numba is a pinned dependency
    _HAVE_NUMBA = False

_CHUNK_FLOATS = 4_000_000  # numpy path: blend at most this many matrix entries at once (~32 MB)


def _check(vertices: np.ndarray, transforms: np.ndarray, weights: np.ndarray, indices: np.ndarray | None):
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise InputError(f"expected (V, 3), got {v.shape}", field="vertices")
    t = np.asarray(transforms, dtype=np.float64)
    if t.ndim == 3:
        t = t[None]
    if t.ndim != 4 or t.shape[-2:] != (4, 4):
        raise InputError(f"expected (N, J, 4, 4), got {t.shape}", field="transforms")
    w = np.asarray(weights, dtype=np.float64)
    J = t.shape[1]
    if indices is None:
        if w.shape != (v.shape[0], J):
            raise InputError(
                f"dense weights must be (V, J) = ({v.shape[0]}, {J}), got {w.shape}", field="weights"
            )
        idx = None
    else:
        idx = np.asarray(indices)
        if idx.shape != w.shape or idx.ndim != 2 or idx.shape[0] != v.shape[0]:
            raise InputError(
                f"indices and weights must both be (V, K), got {idx.shape}, {w.shape}", field="indices"
            )
        if idx.size and (idx.min() < 0 or idx.max() >= J):
            raise InputError(f"joint indices must be in [0, {J})", field="indices")
        idx = idx.astype(np.int64)
    return v, t, w, idx


def linear_blend_skinning(
    vertices: np.ndarray,
    transforms: np.ndarray,
    weights: np.ndarray,
    indices: np.ndarray | None = None,
    *,
    method: str = "auto",
) -> np.ndarray:
    """Skin rest-pose vertices with per-joint transforms (eq. 4.3).

    Parameters
    ----------
    vertices : (V, 3) float64, rest pose, metres.
    transforms : (N, J, 4, 4) float64 skinning transforms ``T_i(theta) T_rest_i^-1``
        (:func:`~pipeline.body.kinematics.skinning_transforms`); a single (J, 4, 4) is N = 1.
    weights : (V, J) dense weights, or (V, K) weights of the joints in ``indices``.
    indices : (V, K) int joint indices for sparse weights; ``None`` for dense weights.
    method : ``"auto"`` (numba for sparse weights, numpy for dense), ``"numba"`` or ``"numpy"``.

    Returns
    -------
    (N, V, 3) float64 posed vertices, metres.
    """
    v, t, w, idx = _check(vertices, transforms, weights, indices)
    if method not in ("auto", "numba", "numpy"):
        raise InputError(f"method must be 'auto', 'numba' or 'numpy', not {method!r}", field="method")
    if idx is None:
        if method == "numba":
            nz = w > 0
            k = max(1, int(nz.sum(axis=1).max()))
            order = np.argsort(-w, axis=1)[:, :k]
            idx = order
            w = np.take_along_axis(w, order, axis=1)
        else:
            return _lbs_dense_numpy(v, t, w)
    if method == "numpy" or not _HAVE_NUMBA:
        return _lbs_sparse_numpy(v, t, w, idx)
    out = np.empty((t.shape[0], v.shape[0], 3))
    # writeable C-contiguous arrays: numba compiles (and caches) a separate kernel for read-only ones
    req = ["C", "W"]
    _lbs_kernel(
        np.require(v, requirements=req),
        np.require(idx, np.int64, req),
        np.require(w, requirements=req),
        np.require(t, requirements=req),
        out,
    )
    return out


def _lbs_dense_numpy(v: np.ndarray, t: np.ndarray, w: np.ndarray) -> np.ndarray:
    n, V = t.shape[0], v.shape[0]
    out = np.empty((n, V, 3))
    step = max(1, _CHUNK_FLOATS // max(1, 12 * V))
    for s in range(0, n, step):
        m = np.einsum("vj,njab->nvab", w, t[s : s + step, :, :3, :])  # blended (., V, 3, 4)
        out[s : s + step] = np.einsum("nvab,vb->nva", m[..., :3], v) + m[..., 3]
    return out


def _lbs_sparse_numpy(v: np.ndarray, t: np.ndarray, w: np.ndarray, idx: np.ndarray) -> np.ndarray:
    n, V = t.shape[0], v.shape[0]
    out = np.empty((n, V, 3))
    step = max(1, _CHUNK_FLOATS // max(1, 12 * V))
    for s in range(0, n, step):
        tt = t[s : s + step, :, :3, :]
        m = np.zeros((tt.shape[0], V, 3, 4))
        for k in range(idx.shape[1]):
            m += w[None, :, k, None, None] * tt[:, idx[:, k]]
        out[s : s + step] = np.einsum("nvab,vb->nva", m[..., :3], v) + m[..., 3]
    return out


if _HAVE_NUMBA:
    # Serial on purpose: on the shared 2-core machines a parallel launch costs ~20 ms when the cores
    # are busy, far more than skinning a 2.5k-triangle proxy for 200 poses (~1 ms serial).
    @numba.njit(cache=True)
    def _lbs_kernel(v, idx, w, t, out):  # pragma: no cover - compiled
        n_poses = t.shape[0]
        n_verts = v.shape[0]
        n_k = idx.shape[1]
        for n in range(n_poses):
            for i in range(n_verts):
                x, y, z = v[i, 0], v[i, 1], v[i, 2]
                ox = 0.0
                oy = 0.0
                oz = 0.0
                for k in range(n_k):
                    wk = w[i, k]
                    if wk == 0.0:
                        continue
                    j = idx[i, k]
                    ox += wk * (t[n, j, 0, 0] * x + t[n, j, 0, 1] * y + t[n, j, 0, 2] * z + t[n, j, 0, 3])
                    oy += wk * (t[n, j, 1, 0] * x + t[n, j, 1, 1] * y + t[n, j, 1, 2] * z + t[n, j, 1, 3])
                    oz += wk * (t[n, j, 2, 0] * x + t[n, j, 2, 1] * y + t[n, j, 2, 2] * z + t[n, j, 2, 3])
                out[n, i, 0] = ox
                out[n, i, 1] = oy
                out[n, i, 2] = oz


def linear_blend_skinning_reference(
    vertices: np.ndarray, transforms: np.ndarray, weights: np.ndarray, indices: np.ndarray | None = None
) -> np.ndarray:
    """Readable per-pose reference of :func:`linear_blend_skinning`: eq. 4.3 literally.

    For every pose, the blended 4x4 matrix ``sum_i w_i T_i`` is applied to each homogeneous vertex.
    Same parameters and result; slow.
    """
    v, t, w, idx = _check(vertices, transforms, weights, indices)
    if idx is not None:  # to dense (V, J)
        dense = np.zeros((v.shape[0], t.shape[1]))
        for k in range(idx.shape[1]):
            np.add.at(dense, (np.arange(v.shape[0]), idx[:, k]), w[:, k])
        w = dense
    homo = np.concatenate([v, np.ones((v.shape[0], 1))], axis=1)
    out = np.empty((t.shape[0], v.shape[0], 3))
    for n in range(t.shape[0]):
        for i in range(v.shape[0]):
            blended = np.zeros((4, 4))
            for j in np.flatnonzero(w[i]):
                blended += w[i, j] * t[n, j]  # sum_i w_i T_i(theta) T_rest_i^-1
            out[n, i] = (blended @ homo[i])[:3]
    return out


def skin_mesh(
    mesh: BodyMesh, poses: np.ndarray, skeleton: BodySkeleton, *, method: str = "auto"
) -> np.ndarray:
    """Posed vertices of ``mesh`` for a batch of poses: FK, skinning transforms, LBS.

    Parameters
    ----------
    mesh : the rest-pose mesh; its ``joint_names`` are matched to the skeleton's by name.
    poses : (N, D) float64 pose vectors of ``skeleton``.
    skeleton : the skeleton (with the subject's rest positions, matching the mesh).
    method : see :func:`linear_blend_skinning`.

    Returns
    -------
    (N, V, 3) float64, metres, world frame.
    """
    idx = mesh.remap_joints(skeleton.joint_names)
    transforms = skinning_transforms(forward_kinematics(poses, skeleton), skeleton)
    return linear_blend_skinning(mesh.vertices, transforms, mesh.skin_weights, idx, method=method)
