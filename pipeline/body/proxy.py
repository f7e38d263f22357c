"""The tracking proxy: a decimated body (about 2-3k triangles) with its own skin weights and UV atlas.

The tracker renders thousands of poses per frame, so it draws a proxy, not the 27k-triangle mesh
(DESIGN.md section 10). The proxy's topology is made once per shape space by Blender's Decimate
modifier on the mean body (``blender_addon/builders/shape_set.py``); every proxy vertex is then
*bound* to the full surface (triangle + barycentric coordinates of its closest point on the mean
body), so any subject's proxy follows that subject's shape exactly and inherits the full mesh's skin
weights by the same barycentric interpolation. The UV atlas is made per subject by xatlas (charts,
padding), which splits vertices along chart seams.

Conventions as in :mod:`pipeline.body.subject` (metres, Z up). ``SUBJECT/proxy.npz`` holds
``vertices (Vp, 3)``, ``triangles (Fp, 3)``, ``uvs (Vp, 2)`` (atlas, per vertex after seam splits),
``joint_weights (Vp, J)`` over ``joint_names``, ``source (Vp,)`` (index of the unsplit proxy vertex),
``segments (Vp,)``.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.body.mesh import BodyMesh, top_k_weights
from pipeline.body.segments import SEGMENT_BONES
from pipeline.core.atomic import atomic_save
from pipeline.core.blender_job import BlenderJob, run_job
from pipeline.core.errors import InputError, MissingInputError

log = logging.getLogger(__name__)


def closest_point_barycentric(
    points: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Closest point on triangles ``(a, b, c)`` to ``points`` (all (..., 3)), as barycentrics.

    Ericson's region test (Real-Time Collision Detection, 5.1.5), vectorised.

    Returns
    -------
    bary : (..., 3) barycentric coordinates (sum 1, each >= 0).
    dist : (...,) distance from the point to the closest point.
    """
    p = np.asarray(points, dtype=np.float64)
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = (ab * ap).sum(-1), (ac * ap).sum(-1)
    bp = p - b
    d3, d4 = (ab * bp).sum(-1), (ac * bp).sum(-1)
    cp = p - c
    d5, d6 = (ab * cp).sum(-1), (ac * cp).sum(-1)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v_in, w_in = vb / denom, vc / denom
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    bary = np.stack([1 - v_in - w_in, v_in, w_in], axis=-1)

    # edges and vertices (checked in reverse priority so that the right region wins)
    def put(mask, u, v, w):
        bary[mask] = np.stack([u[mask], v[mask], w[mask]], axis=-1)

    zero, one = np.zeros_like(d1), np.ones_like(d1)
    put((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), zero, 1 - t_bc, t_bc)
    put((vb <= 0) & (d2 >= 0) & (d6 <= 0), 1 - t_ac, zero, t_ac)
    put((vc <= 0) & (d1 >= 0) & (d3 <= 0), 1 - t_ab, t_ab, zero)
    put((d6 >= 0) & (d5 <= d6), zero, zero, one)
    put((d3 >= 0) & (d4 <= d3), zero, one, zero)
    put((d1 <= 0) & (d2 <= 0), one, zero, zero)
    q = bary[..., :1] * a + bary[..., 1:2] * b + bary[..., 2:] * c
    return bary, np.linalg.norm(p - q, axis=-1)


def bind_to_surface(
    points: np.ndarray, vertices: np.ndarray, triangles: np.ndarray, k: int = 16
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bind points to their closest points on a triangle mesh (among the ``k`` nearest triangles).

    Parameters
    ----------
    points : (P, 3); vertices : (V, 3); triangles : (F, 3).

    Returns
    -------
    tri : (P,) triangle index; bary : (P, 3) barycentrics; dist : (P,) distances (metres).
    """
    tris = np.asarray(triangles)
    v = np.asarray(vertices, dtype=np.float64)
    centroids = v[tris].mean(axis=1)
    k = min(k, len(tris))
    pts = np.asarray(points, dtype=np.float64)
    try:
        from scipy.spatial import cKDTree
    except ImportError:  # Blender's bundled Python has no scipy: chunked brute force
        cand = np.concatenate(
            [
                np.argpartition(((pts[i : i + 256, None, :] - centroids[None]) ** 2).sum(-1), k - 1, axis=1)[
                    :, :k
                ]
                for i in range(0, len(pts), 256)
            ]
        )
    else:
        cand = cKDTree(centroids).query(pts, k=k)[1]
    cand = cand.reshape(len(pts), k)
    t = tris[cand]  # (P, k, 3)
    bary, dist = closest_point_barycentric(
        np.asarray(points)[:, None, :], v[t[..., 0]], v[t[..., 1]], v[t[..., 2]]
    )
    best = np.argmin(dist, axis=1)
    rows = np.arange(len(points))
    return cand[rows, best], bary[rows, best], dist[rows, best]


def interpolate(values: np.ndarray, triangles: np.ndarray, tri: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """Barycentric interpolation of per-vertex ``values (V, ...)`` at bound points -> (P, ...)."""
    vals = np.asarray(values)
    corner = vals[np.asarray(triangles)[tri]]  # (P, 3, ...)
    shape = (len(tri), 3) + (1,) * (vals.ndim - 1)
    return (corner * bary.reshape(shape)).sum(axis=1)


@dataclass(frozen=True, eq=False)
class Proxy:
    """A subject's tracking proxy (see the module docstring).

    Attributes
    ----------
    vertices : (Vp, 3) float64 metres, rest pose; triangles : (Fp, 3) int64.
    uvs : (Vp, 2) float64 atlas coordinates in [0, 1]; source : (Vp,) unsplit proxy vertex.
    joint_names : (J,) skeleton joints of the weights; joint_weights : (Vp, J), rows sum to 1.
    segments : (Vp,) dominant segment index (the subject's ``segment_names``).
    atlas_size : (width, height) of the xatlas atlas in texels.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    uvs: np.ndarray
    source: np.ndarray
    joint_names: tuple[str, ...]
    joint_weights: np.ndarray
    segments: np.ndarray
    atlas_size: tuple[int, int] = (0, 0)

    def __post_init__(self) -> None:
        n = self.vertices.shape[0]
        if self.vertices.shape != (n, 3):
            raise InputError(f"expected (Vp, 3), got {self.vertices.shape}", field="vertices")
        if self.joint_weights.shape != (n, len(self.joint_names)):
            raise InputError("weights do not match the vertices / joints", field="joint_weights")
        if self.triangles.ndim != 2 or self.triangles.shape[1] != 3 or self.triangles.max() >= n:
            raise InputError("triangles must be (Fp, 3) indices into the vertices", field="triangles")

    def body_mesh(self, k: int = 4):
        """As a :class:`pipeline.body.mesh.BodyMesh` (top-``k`` weights, atlas UVs)."""
        idx, w = top_k_weights(self.joint_weights, k)
        return BodyMesh(
            vertices=self.vertices,
            faces=self.triangles,
            skin_indices=idx,
            skin_weights=w,
            vertex_parts=self.segments,
            part_names=tuple(SEGMENT_BONES),
            joint_names=self.joint_names,
            uvs=self.uvs,
            name="proxy",
        )

    def weights_for(self, skeleton) -> np.ndarray:
        """Weights (Vp, J') over ``skeleton``'s joints (by name)."""
        out = np.zeros((self.vertices.shape[0], skeleton.n_joints))
        for j, name in enumerate(self.joint_names):
            out[:, skeleton.joint_names.index(name)] += self.joint_weights[:, j]
        return out


def make_atlas(vertices: np.ndarray, triangles: np.ndarray, *, padding: int = 2, resolution: int = 1024):
    """UV atlas by xatlas: returns (vmapping (Vs,), triangles (Fp, 3), uvs (Vs, 2), (w, h))."""
    import xatlas

    atlas = xatlas.Atlas()
    atlas.add_mesh(
        np.ascontiguousarray(vertices, dtype=np.float32), np.ascontiguousarray(triangles, np.uint32)
    )
    pack = xatlas.PackOptions()
    pack.padding = padding
    pack.resolution = resolution
    atlas.generate(pack_options=pack)
    vmap, idx, uvs = atlas[0]
    return vmap.astype(np.int64), idx.astype(np.int64), uvs.astype(np.float64), (atlas.width, atlas.height)


def make_proxy(subject, binding: dict | None = None, *, atlas: bool = True) -> Proxy:
    """The tracking proxy of ``subject`` (a :class:`pipeline.body.subject.Subject`).

    ``binding`` (``triangles``, ``tri``, ``bary``: the proxy topology bound to the full surface)
    defaults to the one stored in the subject's shape space (``subject.extra['proxy_binding']``).
    """
    b = binding if binding is not None else subject.extra.get("proxy_binding")
    if not b:
        raise InputError(
            "the shape space has no proxy binding; rebuild it with `mocap shape-space build`", field="proxy"
        )
    full_tris = subject.triangles
    verts = interpolate(subject.vertices, full_tris, b["tri"], b["bary"])
    weights = interpolate(subject.joint_weights, full_tris, b["tri"], b["bary"])
    weights /= weights.sum(axis=1, keepdims=True)
    seg_onehot = np.eye(len(subject.segment_names))[subject.segments]
    segments = np.argmax(interpolate(seg_onehot, full_tris, b["tri"], b["bary"]), axis=1)
    tris = np.asarray(b["triangles"], dtype=np.int64)
    if atlas:
        vmap, tris, uvs, size = make_atlas(verts, tris)
    else:
        vmap, uvs, size = np.arange(len(verts)), np.zeros((len(verts), 2)), (0, 0)
    return Proxy(
        vertices=verts[vmap],
        triangles=tris,
        uvs=uvs,
        source=vmap,
        joint_names=tuple(subject.joint_names),
        joint_weights=weights[vmap],
        segments=segments[vmap],
        atlas_size=(int(size[0]), int(size[1])),
    )


def save_proxy(proxy: Proxy, folder: str | os.PathLike) -> Path:
    """Write ``folder/proxy.npz`` atomically."""
    path = Path(folder) / "proxy.npz"
    atomic_save(
        path,
        lambda f: np.savez_compressed(
            f,
            vertices=proxy.vertices,
            triangles=proxy.triangles.astype(np.int32),
            uvs=proxy.uvs,
            source=proxy.source.astype(np.int32),
            joint_names=np.asarray(proxy.joint_names),
            joint_weights=proxy.joint_weights.astype(np.float32),
            segments=proxy.segments.astype(np.int16),
            atlas_size=np.asarray(proxy.atlas_size),
        ),
    )
    return path


def load_proxy(folder: str | os.PathLike) -> Proxy:
    """Read ``folder/proxy.npz`` (``folder`` may also be the file itself)."""
    path = Path(folder)
    if path.is_dir():
        path = path / "proxy.npz"
    if not path.is_file():
        raise MissingInputError("no tracking proxy; make the subject with `mocap subject make`", path=path)
    try:
        z = np.load(path, allow_pickle=False)
        return Proxy(
            vertices=z["vertices"],
            triangles=z["triangles"].astype(np.int64),
            uvs=z["uvs"],
            source=z["source"].astype(np.int64),
            joint_names=tuple(str(s) for s in z["joint_names"]),
            joint_weights=z["joint_weights"].astype(np.float64),
            segments=z["segments"].astype(np.int64),
            atlas_size=tuple(int(x) for x in z["atlas_size"]),
        )
    except (KeyError, ValueError, OSError) as exc:
        raise InputError(f"unreadable proxy ({exc})", path=path) from None


def export_blend(subject_folder: str | os.PathLike, *, auto_weights: bool = False) -> Path:
    """Write ``SUBJECT/subject.blend`` (mesh, UVs, cmu_mb armature, weights) with a Blender job."""
    folder = Path(subject_folder)
    out = folder / "subject.blend"
    args = [str(folder), "--out", str(out)] + (["--auto-weights"] if auto_weights else [])
    run_job(BlenderJob(f"writing {out}", "blender_addon.builders.rig", tuple(args)))
    return out
