"""The needle-based body shape parameterisation (thesis 4.3.1) and its geometry (4.3.1.1).

Every body segment (torso, head & neck, upper arms, forearms, hands, thighs, calves, feet) is a
generalised cylinder about its bone axis: ``n_disks`` disks perpendicular to the axis, and on each
disk ``n_slices`` needles radiating from the axis at uniform angles. The needle lengths
``L = {l_i}`` (metres) are the shape parameters; the needle endpoints, plus one cap vertex beyond
each end disk, are triangulated into a closed surface per segment and skinned to the skeleton by
SSD / linear blend skinning (one-hot "rigid" weights, or "smooth" weights blended across the joints),
so the result is an ordinary :class:`~pipeline.body.mesh.BodyMesh` that the renderer, the skinning and
the tracker take unchanged.

Conventions
-----------
- Rest pose, world frame of the skeleton (metres, Z up, the body faces -Y).
- A segment's axis is the polyline through its ``chain`` of joints, prolonged by ``extend_start``
  before the first joint and ``extend_end`` after the last (negative: shortened), both in metres for a
  1.75 m person and scaled with the skeleton's height. Disks sit at uniform arc length from one end
  of the prolonged axis to the other; each disk's plane is perpendicular to the axis piece it lies on.
- Each disk's in-plane basis is (``across``, ``depth``) with ``(across, depth, axis)`` right-handed,
  ``depth`` being world Y made perpendicular to the axis (world Z for axes along Y, e.g. feet), as in
  :func:`pipeline.body.primitives.capsule_mesh`. Needle ``s`` points along
  ``cos(phi_s) across + sin(phi_s) depth`` with ``phi_s = 2 pi s / n_slices``.
- Flat needle order: segment by segment (``DEFAULT_SEGMENTS`` order), disk by disk from the start,
  slice by slice; :attr:`NeedleLayout.segment_slices` gives each segment's range.
- The cap vertex of an end disk lies on the axis, ``cap`` times the disk's mean needle length beyond
  it, so every vertex is ``centre_v + (G L)_v direction_v``: linear in ``L``
  (:attr:`NeedleLayout.gather`), which the fits exploit (posed vertices are affine in ``L``).

The contour generator of a disk for a camera (4.3.1.1) and the needle-to-silhouette correspondences
(Bresenham's line, 4.3.1) are here too; the shape fits live in :mod:`pipeline.body.needle_fit`.

Needle subject folders (``subject.json`` with ``"body": "needle"``) are written by
:func:`save_needle_subject` and read by :func:`pipeline.body.loader.load_body` (through
:func:`parse_needles`).
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from pipeline.body.mesh import BodyMesh
from pipeline.body.skeleton import BodySkeleton
from pipeline.core.atomic import atomic_write
from pipeline.core.errors import InputError

log = logging.getLogger(__name__)

REFERENCE_HEIGHT = 1.75  # metres: extensions and initial radii below are for this stature
FORMAT_VERSION = 1


@dataclass(frozen=True)
class NeedleSegment:
    """One segment of the needle body.

    Attributes
    ----------
    name : part name (``BodyMesh.part_names``).
    chain : joints whose rest positions the axis polyline runs through (at least two).
    n_disks : disks along the axis (>= 2).
    n_slices : needles per disk (>= 3).
    extend_start, extend_end : prolong (or, negative, shorten) the axis beyond its first / last joint,
        metres for a 1.75 m person.
    cap : cap vertex distance beyond an end disk, as a multiple of that disk's mean needle length.
    axis_from : optional pair of joints ``(a, b)``: the axis then runs straight from the chain's first
        joint in the direction ``a -> b`` (a hand continuing its forearm), for ``length`` metres.
    length : with ``axis_from``, the axis length before the extensions (metres for a 1.75 m person);
        at least the chain's own length. Skeletons disagree on where the hand's end site is
        (MakeHuman's ``cmu_mb`` rig puts it ~4 cm past the wrist, before the fingers).
    profile : initial cross-section, knots ``(fraction of the axis, across radius, depth radius)`` in
        metres for a 1.75 m person, interpolated linearly (an ellipse per disk).
    """

    name: str
    chain: tuple[str, ...]
    n_disks: int = 6
    n_slices: int = 8
    extend_start: float = 0.0
    extend_end: float = 0.0
    cap: float = 0.6
    profile: tuple[tuple[float, float, float], ...] = ((0.0, 0.04, 0.04), (1.0, 0.04, 0.04))
    axis_from: tuple[str, str] | None = None
    length: float = 0.0

    def __post_init__(self) -> None:
        if len(self.chain) < 2:
            raise InputError(f"{self.name}: a chain needs at least two joints", field="chain")
        if self.n_disks < 2:
            raise InputError(f"{self.name}: need n_disks >= 2, got {self.n_disks}", field="n_disks")
        if self.n_slices < 3:
            raise InputError(f"{self.name}: need n_slices >= 3, got {self.n_slices}", field="n_slices")
        if not 0.0 <= self.cap <= 2.0:
            raise InputError(f"{self.name}: cap must be in [0, 2], got {self.cap}", field="cap")
        knots = np.asarray(self.profile, dtype=np.float64)
        if knots.ndim != 2 or knots.shape[1] != 3 or len(knots) < 1 or np.any(knots[:, 1:] <= 0):
            raise InputError(
                f"{self.name}: profile needs (fraction, across, depth) knots > 0", field="profile"
            )
        if np.any(np.diff(knots[:, 0]) < 0):
            raise InputError(f"{self.name}: profile fractions must increase", field="profile")


def _limb(
    name: str, a: str, b: str, r0: float, r1: float, *, disks: int = 6, slices: int = 8, start: float = 0.0
) -> NeedleSegment:
    profile = ((0.0, r0, r0), (1.0, r1, r1))
    return NeedleSegment(name, (a, b), disks, slices, extend_start=start, profile=profile)


def _sides(side: str, pre: str) -> tuple[NeedleSegment, ...]:
    s = side
    return (
        # prolonged into the shoulder so that it covers the deltoid (no separate shoulder segment)
        _limb(f"{pre}_upper_arm", f"{s}Arm", f"{s}ForeArm", 0.05, 0.042, disks=7, start=0.04),
        _limb(f"{pre}_forearm", f"{s}ForeArm", f"{s}Hand", 0.04, 0.03),
        NeedleSegment(
            f"{pre}_hand", (f"{s}Hand", f"{s}HandEnd"), 4, 8, extend_end=-0.01,
            profile=((0.0, 0.02, 0.035), (1.0, 0.015, 0.03)),
            axis_from=(f"{s}ForeArm", f"{s}Hand"), length=0.18,
        ),
        _limb(f"{pre}_thigh", f"{s}UpLeg", f"{s}Leg", 0.085, 0.055, slices=10),
        _limb(f"{pre}_calf", f"{s}Leg", f"{s}Foot", 0.055, 0.038),
        NeedleSegment(
            f"{pre}_foot", (f"{s}Foot", f"{s}ToeBase", f"{s}ToeEnd"), 5, 8, extend_start=0.05,
            extend_end=-0.01, profile=((0.0, 0.035, 0.045), (1.0, 0.04, 0.02)),
        ),
    )  # fmt: skip


DEFAULT_SEGMENTS: tuple[NeedleSegment, ...] = (
    NeedleSegment(
        "torso", ("Hips", "Spine", "Spine1", "Neck"), 8, 12, extend_start=0.05, extend_end=-0.03,
        profile=((0.0, 0.15, 0.10), (0.4, 0.145, 0.10), (0.8, 0.165, 0.11), (1.0, 0.12, 0.09)),
    ),
    NeedleSegment(
        "head", ("Neck", "Head", "HeadEnd"), 6, 10, extend_end=-0.035,
        profile=((0.0, 0.055, 0.055), (0.3, 0.055, 0.055), (0.5, 0.08, 0.09), (1.0, 0.075, 0.085)),
    ),
    *_sides("Left", "l"),
    *_sides("Right", "r"),
)  # fmt: skip


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-300)


def disk_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """In-plane basis ``(across, depth)`` of disks with unit normals ``axis`` (..., 3).

    ``depth`` is world Y made perpendicular to the axis (world Z when the axis is within ~37 degrees
    of Y), ``across = depth x axis``, so ``(across, depth, axis)`` is right-handed.
    """
    axis = np.asarray(axis, dtype=np.float64)
    ref = np.where(np.abs(axis[..., 1:2]) < 0.8, [0.0, 1.0, 0.0], [0.0, 0.0, 1.0])
    depth = _unit(ref - np.sum(ref * axis, axis=-1, keepdims=True) * axis)
    return np.cross(depth, axis), depth


@dataclass(frozen=True, eq=False)
class NeedleLayout:
    """The needle geometry of a skeleton: where every needle starts, points, and which joint moves it.

    Build with :func:`needle_layout`. ``N`` needles, ``V = N + 2 n_segments`` vertices.

    Attributes
    ----------
    skeleton : the skeleton (rest pose) the layout was built on.
    segments : the :class:`NeedleSegment` specs.
    disk_centres : per segment, (K, 3) float64 disk centres, metres.
    disk_axes : per segment, (K, 3) unit disk normals (the local axis direction, start to end).
    disk_joints : per segment, (K,) int64 skeleton joint of each disk (the axis piece's first joint).
    vertex_origin : (V, 3) float64: needle starts (disk centres) and end-disk centres for caps.
    vertex_direction : (V, 3) unit directions: the needle's, or +-axis for caps.
    gather : (V, N) float64, vertex length ``= gather @ L`` (one-hot rows for needles, the end disk's
        mean times ``cap`` for caps).
    faces : (F, 3) int32, counter-clockwise seen from outside.
    vertex_segments : (V,) int32 segment of each vertex; needle_segments, needle_disks, needle_slices :
        (N,) int32 indices of each needle.
    """

    skeleton: BodySkeleton
    segments: tuple[NeedleSegment, ...]
    disk_centres: tuple[np.ndarray, ...]
    disk_axes: tuple[np.ndarray, ...]
    disk_joints: tuple[np.ndarray, ...]
    vertex_origin: np.ndarray
    vertex_direction: np.ndarray
    gather: np.ndarray
    faces: np.ndarray
    vertex_segments: np.ndarray
    needle_segments: np.ndarray
    needle_disks: np.ndarray
    needle_slices: np.ndarray

    @property
    def n_needles(self) -> int:
        """N."""
        return len(self.needle_segments)

    @property
    def part_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.segments)

    @cached_property
    def segment_slices(self) -> tuple[slice, ...]:
        """Range of each segment's needles in the flat ``L``."""
        out, start = [], 0
        for s in self.segments:
            n = s.n_disks * s.n_slices
            out.append(slice(start, start + n))
            start += n
        return tuple(out)

    def segment_index(self, name: str) -> int:
        """Index of a segment by name (InputError naming it if absent)."""
        try:
            return self.part_names.index(name)
        except ValueError:
            raise InputError(
                f"no needle segment named {name!r} (have {self.part_names})", field="segment"
            ) from None

    def check_lengths(self, lengths: object, name: str = "lengths") -> np.ndarray:
        """``lengths`` as a finite, positive (N,) float64 array."""
        arr = np.asarray(lengths, dtype=np.float64)
        if arr.shape != (self.n_needles,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
            raise InputError(
                f"expected ({self.n_needles},) finite positive lengths, got {arr.shape}", field=name
            )
        return arr

    def vertices(self, lengths: np.ndarray) -> np.ndarray:
        """(V, 3) rest-pose vertices for (N,) needle lengths (or (M, V, 3) for (M, N))."""
        vl = np.asarray(lengths, dtype=np.float64) @ self.gather.T
        return self.vertex_origin + vl[..., None] * self.vertex_direction

    def disk_radii(self, lengths: np.ndarray) -> np.ndarray:
        """(n_disks_total,) mean needle length of each disk (segment order, then disk order)."""
        L = np.asarray(lengths, dtype=np.float64)
        out = []
        for k, s in enumerate(self.segments):
            out.append(L[self.segment_slices[k]].reshape(s.n_disks, s.n_slices).mean(axis=1))
        return np.concatenate(out)

    def skin(self, weights: str = "rigid", blend: float = 0.04) -> tuple[np.ndarray, np.ndarray]:
        """Skin indices and weights (V, 2) into ``skeleton.joint_names``.

        ``"rigid"``: each disk (and cap) follows its axis piece's joint with weight 1. ``"smooth"``:
        disks within ``blend`` metres of a joint where the axis changes joint (or of the segment's
        first joint) blend linearly between the two joints, half-half at the joint.
        """
        if weights not in ("rigid", "smooth"):
            raise InputError(f"weights must be 'rigid' or 'smooth', not {weights!r}", field="weights")
        sk = self.skeleton
        idx_out, w_out = [], []
        for k, seg in enumerate(self.segments):
            joints = self.disk_joints[k]
            centres = self.disk_centres[k]
            idx = np.stack([joints, joints], axis=1)
            w = np.stack([np.ones(len(joints)), np.zeros(len(joints))], axis=1)
            if weights == "smooth" and blend > 0:
                for d in range(seg.n_disks):
                    j = int(joints[d])
                    p = int(sk.parents[j])
                    if p < 0:
                        continue
                    # signed distance past joint j along the disk's axis
                    s = float(np.dot(centres[d] - sk.rest_positions[j], self.disk_axes[k][d]))
                    wj = 0.5 + 0.5 * np.clip(s / blend, -1.0, 1.0)
                    idx[d] = (j, p)
                    w[d] = (wj, 1.0 - wj)
            per_disk = np.repeat(np.arange(seg.n_disks), seg.n_slices)
            rows = np.concatenate([per_disk, [0, seg.n_disks - 1]])  # needles, then the two caps
            idx_out.append(idx[rows])
            w_out.append(w[rows])
        return np.concatenate(idx_out).astype(np.int32), np.concatenate(w_out)

    def mesh(self, lengths: np.ndarray, *, weights: str = "rigid", name: str = "needle_body") -> BodyMesh:
        """The skinned :class:`BodyMesh` of needle lengths ``L`` (N,) in the rest pose."""
        L = self.check_lengths(lengths)
        idx, w = self.skin(weights)
        return BodyMesh(
            vertices=self.vertices(L),
            faces=self.faces,
            skin_indices=idx,
            skin_weights=w,
            vertex_parts=self.vertex_segments,
            part_names=self.part_names,
            joint_names=self.skeleton.joint_names,
            name=name,
        )

    def initial_lengths(self) -> np.ndarray:
        """(N,) lengths of the segments' elliptic ``profile`` cross-sections, scaled with the height."""
        scale = _height_scale(self.skeleton)
        out = []
        for seg in self.segments:
            knots = np.asarray(seg.profile, dtype=np.float64)
            frac = np.linspace(0.0, 1.0, seg.n_disks)
            a = np.interp(frac, knots[:, 0], knots[:, 1]) * scale
            b = np.interp(frac, knots[:, 0], knots[:, 2]) * scale
            phi = 2.0 * np.pi * np.arange(seg.n_slices) / seg.n_slices
            # radius of the ellipse x^2/a^2 + y^2/b^2 = 1 in direction phi
            r = a[:, None] * b[:, None] / np.hypot(b[:, None] * np.cos(phi), a[:, None] * np.sin(phi))
            out.append(r.ravel())
        return np.concatenate(out)

    def surface_lengths(self, vertices: np.ndarray, triangles: np.ndarray, *, chunk: int = 16) -> np.ndarray:
        """(N,) distance along every needle from its disk centre to where it leaves a closed surface
        (the first crossing of its ray), metres; NaN where the disk centre is outside the surface
        (an even number of crossings) or the ray never leaves it.

        ``vertices`` (V, 3) metres and ``triangles`` (F, 3) int: a closed surface in the layout's
        rest pose (e.g. :meth:`pipeline.body.proportions.HeightProportions.surface`). Möller-Trumbore
        ray-triangle tests, ``chunk`` needles at a time against all triangles."""
        V = np.asarray(vertices, dtype=np.float64)
        T = np.asarray(triangles, dtype=np.int64)
        if V.ndim != 2 or V.shape[1] != 3 or T.ndim != 2 or T.shape[1] != 3 or T.size == 0:
            raise InputError(f"expected (V, 3) vertices and (F, 3) triangles, got {V.shape}, {T.shape}",
                             field="surface")  # fmt: skip
        a = V[T[:, 0]]
        e1, e2 = V[T[:, 1]] - a, V[T[:, 2]] - a
        n = self.n_needles  # the needles are the first N vertices of every segment: map them
        rows = np.flatnonzero(self.gather[:, :].max(axis=1) == 1.0)  # one-hot rows = needle vertices
        needle_of = np.argmax(self.gather[rows], axis=1)
        out = np.full(n, np.nan)
        for i in range(0, len(rows), chunk):
            r = rows[i : i + chunk]
            o, d = self.vertex_origin[r][:, None], self.vertex_direction[r][:, None]  # (c, 1, 3)
            p = np.cross(d, e2)  # (c, F, 3)
            det = np.sum(e1 * p, axis=-1)
            ok = np.abs(det) > 1e-14
            inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
            s = o - a
            u = np.sum(s * p, axis=-1) * inv
            q = np.cross(s, e1)
            v = np.sum(d * q, axis=-1) * inv
            t = np.sum(e2 * q, axis=-1) * inv
            # a ray through an edge or a vertex hits every triangle there (a needle in the body's
            # plane of symmetry runs along the midline's edges): all of them, counted as one crossing
            eps = 1e-9
            hit = ok & (u >= -eps) & (v >= -eps) & (u + v <= 1 + eps) & (t > 0)
            ts = np.sort(np.where(hit, t, np.inf), axis=1)
            with np.errstate(invalid="ignore"):
                step = np.diff(ts, axis=1) > 1e-7
            new = np.isfinite(ts) & np.concatenate([np.ones((len(r), 1), bool), step], axis=1)
            count = new.sum(axis=1)
            first = ts[:, 0]
            out[needle_of[i : i + chunk]] = np.where((count % 2 == 1) & np.isfinite(first), first, np.nan)
        return out

    def prior_lengths(
        self, vertices: np.ndarray, triangles: np.ndarray, max_factor: float = 2.0
    ) -> np.ndarray:
        """(N,) lengths of a body's surface (:meth:`surface_lengths`), where a needle cannot be read
        from it the template profile's (:meth:`initial_lengths`): a disk centre outside the surface
        (behind the heel, past the fingers' base), and held within ``max_factor`` of the profile's
        either way, for a needle that leaves through another part's skin (an upper arm's start inside
        the shoulder crosses the torso)."""
        if max_factor < 1.0:
            raise InputError(f"must be >= 1, got {max_factor}", field="max_factor")
        base = self.initial_lengths()
        hit = self.surface_lengths(vertices, triangles)
        out = np.where(np.isfinite(hit), hit, base)
        return np.clip(out, base / max_factor, base * max_factor)

    def uniform_lengths(self, radii: np.ndarray) -> np.ndarray:
        """(N,) lengths with every needle of a disk equal to that disk's entry of ``radii``."""
        radii = np.asarray(radii, dtype=np.float64)
        reps = np.concatenate([np.full(s.n_disks, s.n_slices) for s in self.segments])
        if radii.shape != (len(reps),):
            raise InputError(f"expected ({len(reps)},) disk radii, got {radii.shape}", field="radii")
        return np.repeat(radii, reps)

    def disk_neighbours(self) -> np.ndarray:
        """(P, 2) int64 pairs of adjacent needles: around each disk, and along the axis (same slice)."""
        pairs = []
        for k, seg in enumerate(self.segments):
            base = self.segment_slices[k].start
            grid = base + np.arange(seg.n_disks * seg.n_slices).reshape(seg.n_disks, seg.n_slices)
            pairs.append(np.stack([grid.ravel(), np.roll(grid, -1, axis=1).ravel()], axis=1))
            pairs.append(np.stack([grid[:-1].ravel(), grid[1:].ravel()], axis=1))
        return np.concatenate(pairs).astype(np.int64)


def _height_scale(skeleton: BodySkeleton) -> float:
    pos = skeleton.rest_positions
    height = float(pos[:, 2].max() - min(0.0, pos[:, 2].min()))
    return height / REFERENCE_HEIGHT if height > 0 else 1.0


def _axis_samples(points: np.ndarray, ext0: float, ext1: float, n: int) -> tuple[np.ndarray, ...]:
    """``n`` uniform arc-length samples of a polyline prolonged by ``ext0`` / ``ext1`` at its ends.

    Returns centres (n, 3), unit axes (n, 3) and the piece index (n,) each sample lies on.
    """
    pieces = np.diff(points, axis=0)
    lengths = np.linalg.norm(pieces, axis=1)
    if np.any(lengths < 1e-9):
        raise InputError("a segment's chain has coincident joints", field="chain")
    dirs = pieces / lengths[:, None]
    total = float(lengths.sum())
    s = np.linspace(-ext0, total + ext1, n)
    if s[-1] - s[0] < 1e-6:
        raise InputError("a segment's axis is shortened to nothing", field="extend_end")
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    piece = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(pieces) - 1)
    centres = points[piece] + (s - cum[piece])[:, None] * dirs[piece]
    return centres, dirs[piece], piece


def needle_layout(
    skeleton: BodySkeleton, segments: Sequence[NeedleSegment] = DEFAULT_SEGMENTS
) -> NeedleLayout:
    """The needle layout of ``segments`` on ``skeleton``'s rest pose (see the module conventions)."""
    segments = tuple(segments)
    if not segments:
        raise InputError("no needle segments given", field="segments")
    names = [s.name for s in segments]
    if len(set(names)) != len(names):
        raise InputError(f"duplicate segment names in {names}", field="segments")
    scale = _height_scale(skeleton)
    pos = skeleton.rest_positions
    centres_all, axes_all, joints_all = [], [], []
    origin, direction, faces, vseg = [], [], [], []
    gather_rows: list[tuple[int, np.ndarray, float]] = []  # (vertex, needle indices, weight each)
    nseg, ndisk, nslice = [], [], []
    n_needles = sum(s.n_disks * s.n_slices for s in segments)
    v0 = 0
    l0 = 0
    for k, seg in enumerate(segments):
        chain = np.array([skeleton.index(j) for j in seg.chain])
        points = pos[chain]
        if seg.axis_from is not None:
            a, b = (skeleton.index(j) for j in seg.axis_from)
            d = pos[b] - pos[a]
            length = max(float(np.linalg.norm(points[-1] - points[0])), scale * seg.length)
            points = np.stack([points[0], points[0] + length * d / np.linalg.norm(d)])
            chain = chain[[0, 0]]  # the whole axis follows the first joint
        c, ax, piece = _axis_samples(points, scale * seg.extend_start, scale * seg.extend_end, seg.n_disks)
        centres_all.append(c)
        axes_all.append(ax)
        joints_all.append(chain[piece].astype(np.int64))
        across, depth = disk_basis(ax)
        S, K = seg.n_slices, seg.n_disks
        phi = 2.0 * np.pi * np.arange(S) / S
        d = np.cos(phi)[None, :, None] * across[:, None] + np.sin(phi)[None, :, None] * depth[:, None]
        origin.append(np.repeat(c, S, axis=0))
        direction.append(d.reshape(-1, 3))
        for i in range(K * S):
            gather_rows.append((v0 + i, np.array([l0 + i]), 1.0))
        south, north = v0 + K * S, v0 + K * S + 1
        origin.append(c[[0, -1]])
        direction.append(np.stack([-ax[0], ax[-1]]))
        gather_rows.append((south, l0 + np.arange(S), seg.cap / S))
        gather_rows.append((north, l0 + (K - 1) * S + np.arange(S), seg.cap / S))
        # (across, depth, axis) right-handed: rings turn counter-clockwise seen from the +axis end, so
        # a quad (r, j) (r, j+1) (r+1, j+1) (r+1, j) runs counter-clockwise seen from outside.
        j = np.arange(S)
        jn = (j + 1) % S
        for r in range(K - 1):
            a, b = v0 + r * S + j, v0 + r * S + jn
            cc, dd = v0 + (r + 1) * S + jn, v0 + (r + 1) * S + j
            faces.append(np.stack([a, b, cc], axis=1))
            faces.append(np.stack([a, cc, dd], axis=1))
        faces.append(np.stack([np.full(S, south), v0 + jn, v0 + j], axis=1))
        top = v0 + (K - 1) * S
        faces.append(np.stack([np.full(S, north), top + j, top + jn], axis=1))
        vseg.append(np.full(K * S + 2, k))
        nseg.append(np.full(K * S, k))
        ndisk.append(np.repeat(np.arange(K), S))
        nslice.append(np.tile(np.arange(S), K))
        v0 += K * S + 2
        l0 += K * S
    gather = np.zeros((v0, n_needles))
    for v, cols, w in gather_rows:
        gather[v, cols] = w
    return NeedleLayout(
        skeleton=skeleton,
        segments=segments,
        disk_centres=tuple(centres_all),
        disk_axes=tuple(axes_all),
        disk_joints=tuple(joints_all),
        vertex_origin=np.concatenate(origin),
        vertex_direction=np.concatenate(direction),
        gather=gather,
        faces=np.concatenate(faces).astype(np.int32),
        vertex_segments=np.concatenate(vseg).astype(np.int32),
        needle_segments=np.concatenate(nseg).astype(np.int32),
        needle_disks=np.concatenate(ndisk).astype(np.int32),
        needle_slices=np.concatenate(nslice).astype(np.int32),
    )


# --------------------------------------------------------------------------------------------------
# Contour generator of a disk (thesis 4.3.1.1)
#
# A disk with centre c, unit normal n and radius r; a camera centre o. A point
# p(theta) = c + r d(theta), d(theta) = cos(theta) u + sin(theta) w, lies on the contour generator
# when the viewing ray o -> p is tangent to the (locally cylindrical) surface, i.e. perpendicular to
# the surface normal d(theta):
#     f(theta) = (p(theta) - o) . (p(theta) - c) = 0                                  (eq. 4.3.6)
# With o' = o - ((o - c) . n) n the optical centre projected onto the disk plane and q = o' - c,
# (c - o) . d = -q . d, so f(theta) = r (r - q . d(theta)). The numerical route minimises
#     E(theta) = f(theta)^2                                                           (eq. 4.3.7)
# with dE/dtheta = 2 f(theta) f'(theta),  f'(theta) = -r q . d'(theta),
#     d'(theta) = -sin(theta) u + cos(theta) w                                        (eq. 4.3.8)
# Since (p - o) . (p - c) = (p - o') . (p - c), the solutions are the intersections of the disk's
# circle with the circle of diameter [c, o'] (Thales), symmetric about the line c o': the second
# solution is the first one reflected, theta_2 = 2 phi - theta_1 with phi the direction of q.
# Closed form: D = |q|; D < r: no contour point (o' inside the disk); D = r: one (p = o');
# D > r: two, theta = phi +- arccos(r / D).
# --------------------------------------------------------------------------------------------------


def _disk_frame(centres, normals, camera_centre):
    c = np.asarray(centres, dtype=np.float64)
    n = _unit(np.asarray(normals, dtype=np.float64))
    o = np.asarray(camera_centre, dtype=np.float64)
    u, w = disk_basis(n)
    oc = o - c
    q = oc - np.sum(oc * n, axis=-1, keepdims=True) * n  # o' - c
    return c, n, u, w, q


def contour_generator_energy(
    theta: float, centre, normal, radius: float, camera_centre
) -> tuple[float, float]:
    """``E(theta)`` of eq. 4.3.7 and its derivative eq. 4.3.8 for one disk and one camera centre."""
    c, n, u, w, q = _disk_frame(centre, normal, camera_centre)
    d = np.cos(theta) * u + np.sin(theta) * w
    dd = -np.sin(theta) * u + np.cos(theta) * w
    f = radius * (radius - float(q @ d))  # eq. 4.3.6
    fp = -radius * float(q @ dd)
    return f * f, 2.0 * f * fp


def disk_contour_points_numeric(
    centre, normal, radius: float, camera_centre, *, tol: float = 1e-12
) -> np.ndarray:
    """Contour generator points of one disk by minimising eq. 4.3.7 with the derivative eq. 4.3.8.

    The first solution is searched on the half circle ``theta in [phi, phi + pi]`` (bounded
    L-BFGS-B from its middle); the second follows from the circle intersection (reflection about the
    line from the centre to the projected optical centre).

    Returns
    -------
    (k, 3) float64 world points, k = 0, 1 or 2 (a minimum with ``E > tol r^4`` counts as none).
    """
    c, n, u, w, q = _disk_frame(centre, normal, camera_centre)
    phi = float(np.arctan2(q @ w, q @ u))
    res = minimize(
        lambda t: contour_generator_energy(float(t[0]), c, n, radius, camera_centre),
        x0=[phi + 0.5 * np.pi],
        jac=True,
        method="L-BFGS-B",
        bounds=[(phi, phi + np.pi)],
        options={"ftol": 1e-30, "gtol": 1e-30, "maxiter": 200},
    )
    if res.fun > tol * radius**4:
        return np.zeros((0, 3))
    t1 = float(res.x[0])
    t2 = 2.0 * phi - t1
    pts = [c + radius * (np.cos(t) * u + np.sin(t) * w) for t in (t1, t2)]
    if abs(np.angle(np.exp(1j * (t1 - t2)))) < 1e-6:
        return np.array(pts[:1])
    return np.array(pts)


def disk_contour_points(
    centres: np.ndarray, normals: np.ndarray, radii: np.ndarray, camera_centre: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Contour generator points of many disks for one camera, in closed form (4.3.1.1).

    Parameters
    ----------
    centres : (..., 3) disk centres, metres, world frame.
    normals : (..., 3) disk normals (need not be unit).
    radii : (...) radii, metres.
    camera_centre : (3,) optical centre, world frame.

    Returns
    -------
    points : (..., 2, 3) the two solutions ``theta = phi + arccos(r/D)``, ``phi - arccos(r/D)``
        (equal when D = r; NaN when there is none).
    count : (...) int, 0, 1 or 2.
    """
    c, n, u, w, q = _disk_frame(centres, normals, camera_centre)
    r = np.asarray(radii, dtype=np.float64)
    D = np.linalg.norm(q, axis=-1)
    phi = np.arctan2(np.sum(q * w, axis=-1), np.sum(q * u, axis=-1))
    with np.errstate(invalid="ignore", divide="ignore"):
        alpha = np.arccos(np.clip(r / D, -1.0, 1.0))
    count = np.where(D > r * (1 + 1e-12), 2, np.where(np.isclose(D, r, rtol=1e-12, atol=0), 1, 0))
    th = np.stack([phi + alpha, phi - alpha], axis=-1)  # (..., 2)
    pts = c[..., None, :] + r[..., None, None] * (
        np.cos(th)[..., None] * u[..., None, :] + np.sin(th)[..., None] * w[..., None, :]
    )
    pts[count == 0] = np.nan
    return pts, count


# --------------------------------------------------------------------------------------------------
# Correspondences: the prolonged projected needle against the silhouette contour (4.3.1)
# --------------------------------------------------------------------------------------------------


def bresenham_line(x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
    """Integer pixels of Bresenham's line from (x0, y0) to (x1, y1), both included, (n, 2) int64 (x, y)."""
    x0, y0, x1, y1 = int(x0), int(y0), int(x1), int(y1)
    dx, dy = abs(x1 - x0), -abs(y1 - y0)
    sx = 1 if x0 < x1 else -1
    sy = 1 if y0 < y1 else -1
    err = dx + dy
    out = []
    while True:
        out.append((x0, y0))
        if x0 == x1 and y0 == y1:
            break
        e2 = 2 * err
        if e2 >= dy:
            err += dy
            x0 += sx
        if e2 <= dx:
            err += dx
            y0 += sy
    return np.array(out, dtype=np.int64)


def contour_correspondence(
    mask: np.ndarray, start: np.ndarray, through: np.ndarray, max_length: float
) -> np.ndarray | None:
    """Where the needle from ``start`` through ``through`` (pixels), prolonged, leaves the silhouette.

    Walks Bresenham's line from the rounded start pixel in the needle's direction for ``max_length``
    pixels and returns the midpoint of the last inside and the first outside pixel (the contour
    crossing to within half a pixel) moved onto the needle's line, as (2,) float64 pixel coordinates;
    ``None`` when the start is outside the silhouette, the direction is undefined, or no crossing lies
    within reach.
    """
    h, w = mask.shape
    start = np.asarray(start, dtype=np.float64)
    d = np.asarray(through, dtype=np.float64) - start
    norm = float(np.hypot(d[0], d[1]))
    if not np.all(np.isfinite(start)) or not np.isfinite(norm) or norm < 1e-9:
        return None
    x0, y0 = int(round(start[0])), int(round(start[1]))
    if not (0 <= x0 < w and 0 <= y0 < h) or not mask[y0, x0]:
        return None
    end = start + d / norm * max_length
    line = bresenham_line(x0, y0, int(round(end[0])), int(round(end[1])))
    inside = (line[:, 0] >= 0) & (line[:, 0] < w) & (line[:, 1] >= 0) & (line[:, 1] < h)
    vals = np.zeros(len(line), dtype=bool)
    vals[inside] = mask[line[inside, 1], line[inside, 0]] > 0
    out = np.flatnonzero(~vals)
    if len(out) == 0:
        return None
    k = int(out[0])
    mid = 0.5 * (line[k - 1] + line[k]).astype(np.float64)
    u = d / norm
    return start + float((mid - start) @ u) * u  # back onto the needle's line


# --------------------------------------------------------------------------------------------------
# Needle subject folders
# --------------------------------------------------------------------------------------------------


def _segment_doc(seg: NeedleSegment, lengths: np.ndarray) -> dict:
    return {
        "name": seg.name,
        "chain": list(seg.chain),
        "n_disks": seg.n_disks,
        "n_slices": seg.n_slices,
        "extend_start": seg.extend_start,
        "extend_end": seg.extend_end,
        "cap": seg.cap,
        "axis_from": list(seg.axis_from) if seg.axis_from else None,
        "length": seg.length,
        "lengths_m": [
            [round(float(x), 6) for x in row] for row in lengths.reshape(seg.n_disks, seg.n_slices)
        ],
    }


def save_needle_subject(
    layout: NeedleLayout,
    lengths: np.ndarray,
    folder: str | os.PathLike,
    initial_pose: np.ndarray | None = None,
    *,
    weights: str = "rigid",
    extra: dict | None = None,
) -> Path:
    """Write a needle SUBJECT folder: ``subject.json`` (``"body": "needle"``) and ``mesh.obj``.

    ``subject.json`` holds the format version, the skeleton's rest positions, the initial pose, the
    skin-weight mode, and per segment its layout (chain, disks, slices, extensions, cap) and its
    needle lengths in metres (``lengths_m``, n_disks rows of n_slices). ``extra`` (e.g. fit residuals)
    is stored under ``"fit"``. ``mesh.obj`` is the rest-pose mesh for viewing (not read back).
    """
    L = layout.check_lengths(lengths)
    sk = layout.skeleton
    pose = np.zeros(sk.n_dofs) if initial_pose is None else np.asarray(initial_pose, dtype=np.float64)
    if pose.shape != (sk.n_dofs,) or not np.all(np.isfinite(pose)):
        raise InputError(f"expected {sk.n_dofs} finite numbers", field="initial_pose")
    mesh = layout.mesh(L, weights=weights)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    doc = {
        "format": FORMAT_VERSION,
        "body": "needle",
        "height_m": float(sk.rest_positions[:, 2].max()),
        "skeleton_rest_positions": {
            n: [float(c) for c in p] for n, p in zip(sk.joint_names, sk.rest_positions, strict=True)
        },
        "initial_pose": [float(x) for x in pose],
        "needles": {
            "weights": weights,
            "segments": [
                _segment_doc(seg, L[layout.segment_slices[k]]) for k, seg in enumerate(layout.segments)
            ],
        },
        "units": {"length": "m", "up": "+Z", "forward": "-Y"},
    }
    if extra:
        doc["fit"] = extra
    with atomic_write(folder / "subject.json") as fh:
        json.dump(doc, fh, indent=1)
    with atomic_write(folder / "mesh.obj") as fh:
        fh.write("# needle body, rest pose, metres, Z up\n")
        fh.writelines(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in mesh.vertices)
        fh.writelines(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in mesh.faces)
    return folder


def parse_needles(
    doc: dict, skeleton: BodySkeleton, path: Path | None = None
) -> tuple[NeedleLayout, np.ndarray, str]:
    """The layout, lengths (N,) and weight mode of a needle ``subject.json`` document."""
    table = doc.get("needles")
    if not isinstance(table, dict) or not isinstance(table.get("segments"), list) or not table["segments"]:
        raise InputError("missing 'needles.segments' list", path=path, field="needles")
    segments, lengths = [], []
    for i, s in enumerate(table["segments"]):
        where = f"needles.segments[{i}]"
        try:
            seg = NeedleSegment(
                name=str(s["name"]),
                chain=tuple(str(j) for j in s["chain"]),
                n_disks=int(s["n_disks"]),
                n_slices=int(s["n_slices"]),
                extend_start=float(s.get("extend_start", 0.0)),
                extend_end=float(s.get("extend_end", 0.0)),
                cap=float(s.get("cap", 0.6)),
                axis_from=tuple(str(j) for j in s["axis_from"]) if s.get("axis_from") else None,
                length=float(s.get("length", 0.0)),
            )
            L = np.asarray(s["lengths_m"], dtype=np.float64)
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, InputError):
                raise InputError(str(exc), path=path, field=where) from None
            raise InputError(f"malformed segment ({exc!r})", path=path, field=where) from None
        if L.shape != (seg.n_disks, seg.n_slices) or not np.all(np.isfinite(L)) or np.any(L <= 0):
            raise InputError(
                f"expected {seg.n_disks} x {seg.n_slices} positive lengths, got shape {L.shape}",
                path=path,
                field=f"{where}.lengths_m",
            )
        segments.append(seg)
        lengths.append(L.ravel())
    weights = str(table.get("weights", "rigid"))
    if weights not in ("rigid", "smooth"):
        raise InputError(f"must be 'rigid' or 'smooth', not {weights!r}", path=path, field="needles.weights")
    try:
        layout = needle_layout(skeleton, segments)
    except InputError as exc:
        raise InputError(str(exc), path=path, field="needles") from None
    return layout, np.concatenate(lengths), weights

