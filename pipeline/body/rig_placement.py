"""The ``cmu_mb`` rig's joint placement on MakeHuman bodies.

MakeHuman's rig files (``rig.cmu_mb.json``) place every bone end by a strategy over the base mesh's
vertices: ``CUBE`` (mean of a ``joint-*`` helper cube's vertices), ``MEAN`` (mean of listed vertices)
or ``VERTEX`` (one vertex). :func:`rig_vertex_sets` resolves the strategies into vertex index sets
(bones ordered parents first); :class:`JointPlacement` keeps them and gives the bone heads and tails of
any body as means of those sets, so joints follow the body's shape.

Conventions: world frame, metres, Z up; rolls in radians (Blender bone roll).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.core.errors import InputError


@dataclass(frozen=True, eq=False)
class JointPlacement:
    """Bone ends of the ``cmu_mb`` rig as means of vertex sets (strategy CUBE / MEAN / VERTEX).

    Attributes
    ----------
    bone_names : (B,) bone names in rig order (parents first).
    parents : (B,) int, parent index or -1.
    rolls : (B,) float, radians (Blender bone roll of the rig).
    sets : (2B,) tuple of int arrays; ``sets[2b]`` places bone b's head, ``sets[2b + 1]`` its tail;
        indices into the shape-space vertex array.
    """

    bone_names: tuple[str, ...]
    parents: np.ndarray
    rolls: np.ndarray
    sets: tuple[np.ndarray, ...]

    def ends(self, vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bone heads and tails ``(..., B, 3)`` of ``vertices (..., V, 3)``."""
        v = np.asarray(vertices)
        pts = np.stack([v[..., s, :].mean(axis=-2) for s in self.sets], axis=-2)
        return pts[..., 0::2, :], pts[..., 1::2, :]

    def flat(self) -> tuple[np.ndarray, np.ndarray]:
        """(indices, offsets) flattening of ``sets`` for storage."""
        offs = np.cumsum([0] + [len(s) for s in self.sets])
        return np.concatenate(self.sets).astype(np.int64), offs.astype(np.int64)


def rig_vertex_sets(rig: dict, group_vertices) -> tuple[list[str], list[int], list[float], list[np.ndarray]]:
    """Resolve the rig JSON's strategies into vertex index sets of the base mesh.

    ``group_vertices(name) -> indices`` gives the vertices of a ``joint-*`` cube. Bones are ordered
    parents first. Returns names, parent indices, rolls and the 2B head/tail sets (base-mesh indices).
    """
    order: list[str] = []
    pending = dict(rig)
    while pending:
        progressed = False
        for name, bone in list(pending.items()):
            parent = bone.get("parent", "")
            if not parent or parent in order:
                order.append(name)
                del pending[name]
                progressed = True
        if not progressed:
            raise InputError(f"bones with unknown parents: {sorted(pending)}", field="parent")
    sets: list[np.ndarray] = []
    for name in order:
        for end in ("head", "tail"):
            spec = rig[name][end]
            strategy = spec.get("strategy")
            if strategy == "CUBE":
                idx = group_vertices(spec["cube_name"])
            elif strategy == "MEAN":
                idx = np.asarray(spec["vertex_indices"], dtype=np.int64)
            elif strategy == "VERTEX":
                idx = np.asarray([spec["vertex_index"]], dtype=np.int64)
            else:
                raise InputError(f"unsupported placement strategy {strategy!r}", field=f"{name}.{end}")
            sets.append(np.asarray(idx, dtype=np.int64))
    parents = [order.index(rig[n]["parent"]) if rig[n].get("parent") else -1 for n in order]
    rolls = [float(rig[n].get("roll", 0.0)) for n in order]
    return order, parents, rolls, sets
