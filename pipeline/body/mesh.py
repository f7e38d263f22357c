"""``BodyMesh``: a skinnable triangle mesh of the body in its rest pose.

Produced by :func:`pipeline.body.primitives.capsule_body` (a test body of capsules) and by the
subject model (the MakeHuman proxy and full mesh); consumed by skinning
(:mod:`pipeline.body.skinning`), the renderer and the likelihoods.

Conventions: vertices in metres, world frame of the skeleton's rest pose (Z up, facing -Y); faces
counter-clockwise seen from outside (right-hand normals point out of the body); skin weights as the
``K`` most influential joints per vertex (indices into ``joint_names``, weights summing to 1);
:func:`top_k_weights` turns dense ``(V, J)`` weights into that form.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.core.errors import InputError


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class BodyMesh:
    """A rest-pose body mesh with linear-blend skin weights.

    Attributes
    ----------
    vertices : (V, 3) float64, metres, rest pose, world frame.
    faces : (F, 3) int32 vertex indices, counter-clockwise seen from outside.
    skin_indices : (V, K) int32 indices into ``joint_names`` (unused slots: any valid index, weight 0).
    skin_weights : (V, K) float64, non-negative, each row sums to 1.
    vertex_parts : (V,) int32 index into ``part_names`` (body part of each vertex).
    part_names : names of the body parts (``"head"``, ``"l_forearm"`` ...).
    joint_names : the skeleton joints ``skin_indices`` refer to (match by name when skinning).
    uvs : optional (V, 2) float64 texture coordinates in [0, 1] (seams duplicate vertices).
    name : free text.
    """

    vertices: np.ndarray
    faces: np.ndarray
    skin_indices: np.ndarray
    skin_weights: np.ndarray
    vertex_parts: np.ndarray
    part_names: tuple[str, ...]
    joint_names: tuple[str, ...]
    uvs: np.ndarray | None = None
    name: str = ""

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != 3 or not np.all(np.isfinite(v)):
            raise InputError(f"expected finite (V, 3), got {v.shape}", field="vertices")
        V = v.shape[0]
        f = np.asarray(self.faces)
        if f.ndim != 2 or f.shape[1] != 3 or (f.size and (f.min() < 0 or f.max() >= V)):
            raise InputError(f"expected (F, 3) indices in [0, {V}), got shape {f.shape}", field="faces")
        f = f.astype(np.int32)
        idx = np.asarray(self.skin_indices)
        w = np.asarray(self.skin_weights, dtype=np.float64)
        if idx.ndim != 2 or idx.shape[0] != V or w.shape != idx.shape:
            raise InputError(
                f"expected (V, K) with V = {V}, got {idx.shape} and {w.shape}", field="skin_weights"
            )
        J = len(self.joint_names)
        if idx.size and (idx.min() < 0 or idx.max() >= J):
            raise InputError(f"indices must be in [0, {J})", field="skin_indices")
        if np.any(w < 0) or not np.allclose(w.sum(axis=1), 1.0, atol=1e-6):
            raise InputError("weights must be non-negative and sum to 1 per vertex", field="skin_weights")
        parts = np.asarray(self.vertex_parts)
        if parts.shape != (V,) or (V and (parts.min() < 0 or parts.max() >= len(self.part_names))):
            raise InputError(
                f"expected (V,) indices into {len(self.part_names)} part names", field="vertex_parts"
            )
        uvs = None
        if self.uvs is not None:
            uvs = np.asarray(self.uvs, dtype=np.float64)
            if uvs.shape != (V, 2):
                raise InputError(f"expected ({V}, 2), got {uvs.shape}", field="uvs")
            uvs = _frozen(uvs)
        s = object.__setattr__
        s(self, "vertices", _frozen(v))
        s(self, "faces", _frozen(f))
        s(self, "skin_indices", _frozen(idx.astype(np.int32)))
        s(self, "skin_weights", _frozen(w))
        s(self, "vertex_parts", _frozen(parts.astype(np.int32)))
        s(self, "part_names", tuple(self.part_names))
        s(self, "joint_names", tuple(self.joint_names))
        s(self, "uvs", uvs)

    @property
    def n_vertices(self) -> int:
        """V."""
        return self.vertices.shape[0]

    @property
    def n_faces(self) -> int:
        """F."""
        return self.faces.shape[0]

    @property
    def is_closed(self) -> bool:
        """Whether the surface is closed and consistently oriented once seam-split vertices are welded
        (every edge in exactly two faces, once in each direction).

        Then a camera outside the body sees front faces first along every ray, so drawing front faces
        only (``Scene(cull_backfaces=True)``) gives the same silhouettes and the same visible surface
        at about half the rasterisation cost (the MakeHuman proxy, the capsule body)."""
        if self.n_faces == 0:
            return False
        # weld: vertices at the same rest position (UV seams duplicate them) become one
        _, weld = np.unique(np.round(self.vertices, 9), axis=0, return_inverse=True)
        f = weld.reshape(-1)[self.faces]
        directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
        if np.any(directed[:, 0] == directed[:, 1]):
            return False  # a degenerate face after welding
        _, d_count = np.unique(directed, axis=0, return_counts=True)
        _, u_count = np.unique(np.sort(directed, axis=1), axis=0, return_counts=True)
        return bool(np.all(d_count == 1) and np.all(u_count == 2))

    @property
    def face_parts(self) -> np.ndarray:
        """(F,) int32 body part of each face (that of its first vertex)."""
        return self.vertex_parts[self.faces[:, 0]]

    def dense_weights(self) -> np.ndarray:
        """(V, J) float64 skin weight matrix."""
        out = np.zeros((self.n_vertices, len(self.joint_names)))
        np.add.at(
            out,
            (np.repeat(np.arange(self.n_vertices), self.skin_indices.shape[1]), self.skin_indices.ravel()),
            self.skin_weights.ravel(),
        )
        return out

    def face_normals(self, vertices: np.ndarray | None = None) -> np.ndarray:
        """Unit face normals (right-hand rule), (F, 3), or (N, F, 3) for posed (N, V, 3) vertices."""
        v = self.vertices if vertices is None else np.asarray(vertices, dtype=np.float64)
        a, b, c = (v[..., self.faces[:, i], :] for i in range(3))
        n = np.cross(b - a, c - a)
        return n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-300)

    def vertex_normals(self, vertices: np.ndarray | None = None) -> np.ndarray:
        """Unit vertex normals (area-weighted face normals), (V, 3), or (N, V, 3) for posed vertices."""
        v = self.vertices if vertices is None else np.asarray(vertices, dtype=np.float64)
        a, b, c = (v[..., self.faces[:, i], :] for i in range(3))
        fn = np.cross(b - a, c - a)  # length = 2 x area
        out = np.zeros(v.shape)
        lead = v.shape[:-2]
        flat = out.reshape((-1,) + v.shape[-2:])
        fnf = fn.reshape((-1,) + fn.shape[-2:])
        for i in range(3):
            for k in range(flat.shape[0]):
                np.add.at(flat[k], self.faces[:, i], fnf[k])
        out = flat.reshape(lead + v.shape[-2:])
        return out / np.maximum(np.linalg.norm(out, axis=-1, keepdims=True), 1e-300)

    def volume(self, vertices: np.ndarray | None = None) -> np.ndarray | float:
        """Signed enclosed volume (m^3; positive for outward-facing closed meshes), () or (N,)."""
        v = self.vertices if vertices is None else np.asarray(vertices, dtype=np.float64)
        a, b, c = (v[..., self.faces[:, i], :] for i in range(3))
        return np.sum(np.einsum("...i,...i->...", a, np.cross(b, c)), axis=-1) / 6.0

    def remap_joints(self, joint_names: tuple[str, ...] | list[str]) -> np.ndarray:
        """``skin_indices`` expressed as indices into another joint list (matched by name).

        Raises InputError naming a skinned joint that ``joint_names`` lacks.
        """
        lookup = {n: i for i, n in enumerate(joint_names)}
        used = np.unique(self.skin_indices)
        table = np.zeros(len(self.joint_names), dtype=np.int32)
        for j in used:
            name = self.joint_names[j]
            if name not in lookup:
                raise InputError(
                    f"mesh is skinned to joint {name!r}, which the skeleton lacks", field="joint_names"
                )
            table[j] = lookup[name]
        return table[self.skin_indices]


def top_k_weights(weights: np.ndarray, k: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` largest weights per row of dense ``(V, J)`` weights, renormalised: (idx, w), (V, k)."""
    w = np.asarray(weights, dtype=np.float64)
    k = min(k, w.shape[1])
    idx = np.argsort(-w, axis=1, kind="stable")[:, :k]
    top = np.take_along_axis(w, idx, axis=1)
    top /= np.maximum(top.sum(axis=1, keepdims=True), 1e-300)
    return idx.astype(np.int32), top
