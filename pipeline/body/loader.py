"""Load the body a command works with: a skeleton with the subject's proportions plus a skinned mesh.

Two kinds of SUBJECT folder exist:

- a MakeHuman subject written by ``mocap subject make`` / ``mocap init`` (``subject.json``,
  ``mesh.npz``, ``proxy.npz``; pipeline/body/subject.py): the tracker renders the ~2.5k-triangle
  proxy, synthetic sessions render the full mesh;
- a capsule subject (``subject.json`` with ``"body": "capsule"``): the skeleton's rest positions and
  the capsule test body of pipeline/body/primitives.py. It needs no MakeHuman data, which keeps the
  fast tests independent of the asset download;
- a needle subject (``subject.json`` with ``"body": "needle"``): rest positions plus the needle
  lengths of pipeline/body/needle.py (``mocap init --body needle``). Its rest positions are
  MakeHuman's for the fitted height (:mod:`pipeline.body.proportions`), not the template's scaled
  uniformly (:func:`capsule_subject`), which put the spine, neck, hips and knees 34-124 mm lower
  than the MakeHuman rig's joints that MPJPE is measured against (82 mm over the evaluation joints
  of a 1.80 m subject, 9 mm for the regression).

``subject.json`` of either kind may carry ``initial_pose`` (the pose vector ``mocap init`` found).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.body.mesh import BodyMesh
from pipeline.body.needle import parse_needles
from pipeline.body.primitives import capsule_body
from pipeline.body.skeleton import BodySkeleton, load_skeleton
from pipeline.body.skinning import skin_mesh
from pipeline.body.subject import load_tracking_body
from pipeline.core.atomic import atomic_write
from pipeline.core.errors import InputError, MissingInputError


@dataclass(frozen=True)
class Body:
    """A subject ready to pose: skeleton, the mesh to render, and the pose ``mocap init`` found.

    Attributes
    ----------
    skeleton : the 25-DOF skeleton with the subject's rest positions.
    mesh : the skinned mesh (proxy for tracking, full mesh for synthesis).
    kind : ``"makehuman"``, ``"capsule"`` or ``"needle"``.
    initial_pose : (D,) pose vector, zeros if none was stored.
    folder : where it was loaded from (``None`` if made in memory).
    """

    skeleton: BodySkeleton
    mesh: BodyMesh
    kind: str
    initial_pose: np.ndarray
    folder: Path | None = None

    def pose_vertices(self, poses: np.ndarray) -> np.ndarray:
        """(N, V, 3) posed vertices for (N, D) poses (forward kinematics + linear blend skinning)."""
        return skin_mesh(self.mesh, poses, self.skeleton)


def capsule_subject(skeleton: BodySkeleton | None = None, height: float | None = None) -> Body:
    """A capsule body in memory (optionally scaled to a standing height in metres).

    ``height`` scales ``skeleton`` uniformly, its top joint to the height: the template's proportions
    (``assets/skeleton.toml``), which are not MakeHuman's (the spine 124 mm low at 1.80 m); for
    MakeHuman's at a height pass ``pipeline.body.proportions.HeightProportions.skeleton(height, sk)``
    as ``skeleton`` and no ``height``."""
    sk = skeleton if skeleton is not None else load_skeleton()
    if height is not None:
        top = float(sk.rest_positions[:, 2].max())
        sk = sk.scaled(height / top)
    return Body(sk, capsule_body(sk), "capsule", sk.zero_pose())


def save_capsule_subject(
    body: Body, folder: str | os.PathLike, initial_pose: np.ndarray | None = None
) -> Path:
    """Write a capsule subject folder (``subject.json`` only; the mesh is rebuilt on load)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    pose = body.initial_pose if initial_pose is None else np.asarray(initial_pose, dtype=np.float64)
    sk = body.skeleton
    doc = {
        "format": 1,
        "body": "capsule",
        "height_m": float(sk.rest_positions[:, 2].max()),
        "skeleton_rest_positions": {
            n: [float(c) for c in p] for n, p in zip(sk.joint_names, sk.rest_positions, strict=True)
        },
        "initial_pose": [float(x) for x in pose],
        "units": {"length": "m", "up": "+Z", "forward": "-Y"},
    }
    with atomic_write(folder / "subject.json") as fh:
        json.dump(doc, fh, indent=1)
    return folder


def _rest_positions(doc: dict, sk: BodySkeleton, path: Path) -> np.ndarray:
    table = doc.get("skeleton_rest_positions")
    if not isinstance(table, dict):
        raise InputError(
            "missing 'skeleton_rest_positions' table", path=path, field="skeleton_rest_positions"
        )
    pos = np.array(sk.rest_positions)
    for j, name in enumerate(sk.joint_names):
        if name in table:
            value = np.asarray(table[name], dtype=np.float64)
            if value.shape != (3,) or not np.all(np.isfinite(value)):
                raise InputError(f"expected 3 finite numbers, got {table[name]!r}", path=path, field=name)
            pos[j] = value
    return pos


def load_body(folder: str | os.PathLike, *, mesh: str = "proxy") -> Body:
    """Load a SUBJECT folder of either kind.

    Parameters
    ----------
    folder : the SUBJECT folder.
    mesh : ``"proxy"`` (the tracking proxy) or ``"full"`` (the full MakeHuman mesh); capsule subjects
        have one mesh.

    Raises
    ------
    MissingInputError if the folder or its files are missing; InputError if they are malformed.
    """
    folder = Path(folder)
    path = folder / "subject.json"
    if not path.is_file():
        raise MissingInputError(
            "not a subject folder (no subject.json); make one with `mocap subject make` or `mocap init`",
            path=folder,
        )
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"unreadable subject.json ({exc})", path=path) from None
    sk0 = load_skeleton()
    pose = np.asarray(doc.get("initial_pose", [0.0] * sk0.n_dofs), dtype=np.float64)
    if pose.shape != (sk0.n_dofs,) or not np.all(np.isfinite(pose)):
        raise InputError(f"expected {sk0.n_dofs} finite numbers", path=path, field="initial_pose")
    if doc.get("body") == "capsule":
        sk = sk0.with_rest_positions(_rest_positions(doc, sk0, path))
        return Body(sk, capsule_body(sk), "capsule", pose, folder)
    if doc.get("body") == "needle":  # needle body (pipeline/body/needle.py, issue #10)
        sk = sk0.with_rest_positions(_rest_positions(doc, sk0, path))
        layout, lengths, weights = parse_needles(doc, sk, path)
        return Body(sk, layout.mesh(lengths, weights=weights), "needle", pose, folder)
    if mesh not in ("proxy", "full"):
        raise InputError(f"mesh must be 'proxy' or 'full', not {mesh!r}", field="mesh")
    body_mesh, sk = load_tracking_body(folder, full=mesh == "full", skeleton=sk0)
    return Body(sk, body_mesh, "makehuman", pose, folder)
