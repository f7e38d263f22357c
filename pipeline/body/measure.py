"""Measurements on body meshes, batched over bodies: height, weight, tape-measure circumferences.

Thesis 4.3.2: the features the shape space regresses on are measured, not generated. For bodies on
the floor (:func:`on_floor`, min z = 0): standing height (m); weight = closed-surface volume
(divergence theorem, :func:`mesh_volume`) x :data:`BODY_DENSITY`; chest / waist / hip circumferences
as a tape measure takes them, the perimeter of the convex hull of a horizontal slice of the torso
(:func:`slice_circumference`) at the mean height of landmark vertices (:func:`measure_landmarks`);
``shape`` = waist / hip. Readable references sit beside the fast versions
(:func:`mesh_volume_reference`, :func:`hull_perimeter_reference`).

Conventions: world frame, metres, Z up; vertex arrays ``(N, V, 3)`` hold the body surface first
(``n_body`` vertices), then any helper vertices.
"""

from __future__ import annotations

import numpy as np

BODY_DENSITY = 1010.0  # kg/m^3
# Bones whose vertices are not part of the torso for the tape measures (arms, head, lower legs).
_NOT_TORSO = ("Arm", "ForeArm", "Hand", "Thumb", "Finger", "Neck", "Head", "Leg", "Foot", "Toe")


def is_torso_bone(name: str) -> bool:
    """True for the rig bones whose vertices the tape measures slice (hips, spine, shoulders, thighs)."""
    core = name.removeprefix("Left").removeprefix("Right").removeprefix("L").removeprefix("R")
    if name in ("LeftUpLeg", "RightUpLeg"):
        return True
    return not any(core.startswith(k) or core.endswith(k) for k in _NOT_TORSO)


def quads_to_triangles(quads: np.ndarray) -> np.ndarray:
    """(F, 4) quads -> (2F, 3) triangles (split along the 0-2 diagonal, orientation kept)."""
    q = np.asarray(quads)
    return np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])


def mesh_volume(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Enclosed volume of closed triangle meshes (divergence theorem), batched.

    ``V = 1/6 sum_f a_f . (b_f x c_f)``; the hm08 body group is closed (no boundary edges), so the
    sum is the body's volume whatever the origin.

    Parameters
    ----------
    vertices : (N, V, 3) or (V, 3), metres.
    triangles : (F, 3) int, consistently oriented.

    Returns
    -------
    (N,) or scalar, m^3 (absolute value).
    """
    v = np.asarray(vertices, dtype=np.float64)
    a, b, c = v[..., triangles[:, 0], :], v[..., triangles[:, 1], :], v[..., triangles[:, 2], :]
    return np.abs(np.einsum("...fi,...fi->...", a, np.cross(b, c)) / 6.0)


def mesh_volume_reference(vertices: np.ndarray, triangles: np.ndarray) -> float:
    """Readable per-triangle reference of :func:`mesh_volume` for one mesh."""
    total = 0.0
    for i, j, k in triangles:
        total += float(np.dot(vertices[i], np.cross(vertices[j], vertices[k])))
    return abs(total) / 6.0


def unique_edges(faces: np.ndarray) -> np.ndarray:
    """(E, 2) sorted unique edges of polygon ``faces`` (F, n)."""
    f = np.asarray(faces)
    e = np.concatenate([f[:, [i, (i + 1) % f.shape[1]]] for i in range(f.shape[1])])
    return np.unique(np.sort(e, axis=1), axis=0)


def slice_circumference(vertices: np.ndarray, edges: np.ndarray, level: np.ndarray) -> np.ndarray:
    """Tape-measure circumference at height ``level``: perimeter of the convex hull of the slice.

    The horizontal plane ``z = level`` cuts ``edges``; the intersection points' 2-D convex hull is
    what a tape around the body follows (it bridges concavities, e.g. between the breasts).

    Parameters
    ----------
    vertices : (N, V, 3) metres.
    edges : (E, 2) the edges to slice (restrict them to the torso to leave the arms out).
    level : (N,) slice heights, metres.

    Returns
    -------
    (N,) metres (NaN where the plane misses the edges).
    """
    v = np.asarray(vertices, dtype=np.float64)
    level = np.asarray(level, dtype=np.float64).reshape(-1, 1)
    za, zb = v[:, edges[:, 0], 2] - level, v[:, edges[:, 1], 2] - level
    cross = (za * zb) < 0
    out = np.full(v.shape[0], np.nan)
    for n in range(v.shape[0]):
        sel = np.nonzero(cross[n])[0]
        if sel.size < 3:
            continue
        t = (za[n, sel] / (za[n, sel] - zb[n, sel]))[:, None]
        pa, pb = v[n, edges[sel, 0], :2], v[n, edges[sel, 1], :2]
        pts = pa + t * (pb - pa)
        out[n] = hull_perimeter(pts)
    return out


def hull_perimeter(points: np.ndarray) -> float:
    """Perimeter of the 2-D convex hull of ``points (P, 2)`` (scipy's Qhull if present, else own)."""
    try:
        from scipy.spatial import ConvexHull
    except ImportError:  # Blender's bundled Python has numpy but no scipy
        return hull_perimeter_reference(points)
    return float(ConvexHull(points).area)  # in 2-D, Qhull's "area" is the perimeter


def hull_perimeter_reference(points: np.ndarray) -> float:
    """Andrew's monotone chain convex hull, then its perimeter: readable reference."""
    pts = sorted(map(tuple, np.asarray(points, dtype=np.float64)))
    if len(pts) < 3:
        return 0.0

    def half(seq):
        chain: list[tuple[float, float]] = []
        for p in seq:
            while (
                len(chain) >= 2
                and (
                    (chain[-1][0] - chain[-2][0]) * (p[1] - chain[-2][1])
                    - (chain[-1][1] - chain[-2][1]) * (p[0] - chain[-2][0])
                )
                <= 0
            ):
                chain.pop()
            chain.append(p)
        return chain

    hull = np.asarray(half(pts)[:-1] + half(pts[::-1])[:-1])
    return float(np.linalg.norm(hull - np.roll(hull, -1, axis=0), axis=1).sum())


def on_floor(vertices: np.ndarray, n_body_vertices: int) -> np.ndarray:
    """Translate bodies ``(..., V, 3)`` along z so that the lowest body vertex is at z = 0."""
    v = np.array(vertices, dtype=np.float64)
    v[..., 2] -= v[..., :n_body_vertices, 2].min(axis=-1)[..., None]
    return v


def measure_bodies(
    vertices: np.ndarray,
    n_body: int,
    triangles: np.ndarray,
    torso_edges: np.ndarray,
    measure_sets: tuple[np.ndarray, ...],
) -> dict[str, np.ndarray]:
    """Standing height, weight and chest / waist / hip circumferences of bodies on the floor.

    Parameters
    ----------
    vertices : (N, V, 3) metres, floor at z = 0.
    n_body : number of body-surface vertices (first in ``vertices``).
    triangles : (F, 3) of the closed body surface.
    torso_edges : (E, 2) edges for the tape measures.
    measure_sets : chest, waist, hip landmark vertex sets (their mean z is the slice level).

    Returns
    -------
    dict of (N,) arrays: ``height`` (m), ``volume`` (m^3), ``weight`` (kg), ``chest``, ``waist``,
    ``hip`` (m), ``shape`` (waist / hip).
    """
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim == 2:
        v = v[None]
    body = v[:, :n_body]
    out = {"height": body[..., 2].max(axis=1) - body[..., 2].min(axis=1)}
    out["volume"] = mesh_volume(body, triangles)
    out["weight"] = out["volume"] * BODY_DENSITY
    for name, s in zip(("chest", "waist", "hip"), measure_sets, strict=True):
        out[name] = slice_circumference(body, torso_edges, body[:, s, 2].mean(axis=1))
    out["shape"] = out["waist"] / out["hip"]
    return out


def measure_landmarks(deltas: dict[str, np.ndarray], count: int = 40) -> tuple[np.ndarray, ...]:
    """The ``count`` vertices each measure target moves most: their mean height is the slice level."""
    return tuple(np.argsort(-np.linalg.norm(deltas[k], axis=1))[:count] for k in ("chest", "waist", "hip"))
