"""Ground truth for texture tests: the true albedo of a synthetic session's performer on the atlas.

``mocap synth`` (pipeline/synth/session.py) draws, from one generator seeded with the session's
seed, first the room (``make_room``), then the per-camera gains, then the clothing
(``make_appearance`` of the rendered mesh). Replaying the same draws gives the true per-vertex albedo
of the full mesh; :func:`replay_appearance` checks the replay against the garment colours the session
wrote into ``gt/subject.json``, so a change in the session's order of draws fails loudly here rather
than quietly corrupting the truth.

The true texel colour is the shaded albedo (Lambert, as the raster renderer shades it) of the full-mesh
surface point closest to the texel's point on the proxy.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pipeline.body.loader import load_body
from pipeline.body.proxy import bind_to_surface, interpolate
from pipeline.core.validate import as_rng
from pipeline.synth.appearance import make_appearance
from pipeline.synth.raster_render import make_room, shade


def replay_appearance(session: Path):
    """(full-mesh Body, Appearance, gains (C, 3)) of a synthetic session with a MakeHuman performer."""
    doc = json.loads((session / "gt" / "subject.json").read_text())
    full = load_body(session / "gt" / "subject", mesh="full")
    rng = as_rng(doc["seed"])
    make_room(rng)
    gains = rng.uniform(0.93, 1.07, size=(len(doc["cameras"]), 3))
    app = make_appearance(full.mesh, full.skeleton, rng)
    for name, rgb in doc["garments"].items():
        np.testing.assert_allclose(app.garment_rgb[name], rgb, err_msg=f"replayed {name} colour differs")
    return full, app, gains


def true_texel_colours(session: Path, proxy, atlas, texels: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Shaded true colours (K, 3) sRGB [0, 1] of atlas texels ``texels (K, 2)`` = (row, col), one pose.

    Parameters
    ----------
    proxy : the subject's :class:`pipeline.body.proxy.Proxy`; atlas : its ``AtlasRaster``.
    pose : (25,) the pose whose shading the images show.
    """
    full, app, _ = replay_appearance(session)
    ty, tx = texels[:, 0], texels[:, 1]
    t = atlas.face[ty, tx]
    pts = np.einsum("kj,kjc->kc", atlas.bary[ty, tx], proxy.vertices[proxy.triangles[t]])
    tri, bary, _ = bind_to_surface(pts, full.mesh.vertices, full.mesh.faces)
    posed = full.pose_vertices(np.asarray(pose)[None])
    shaded = shade(posed, full.mesh.faces, app.vertex_rgb)[0]
    return interpolate(shaded, full.mesh.faces, tri, bary)


def true_points_colours(session: Path, points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Shaded true colours (P, 3) sRGB [0, 1] of rest-pose surface points ``points (P, 3)``, one pose."""
    full, app, _ = replay_appearance(session)
    tri, bary, _ = bind_to_surface(points, full.mesh.vertices, full.mesh.faces)
    posed = full.pose_vertices(np.asarray(pose)[None])
    shaded = shade(posed, full.mesh.faces, app.vertex_rgb)[0]
    return interpolate(shaded, full.mesh.faces, tri, bary)
