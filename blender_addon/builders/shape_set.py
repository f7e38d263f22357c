"""Blender side of the shape set: the MakeHuman base mesh with its macro targets as shape keys.

Blender loads the hm08 base mesh (world frame: Z up, metres) and every target the population uses as
a relative shape key; the key arrays are read back with ``foreach_get`` and handed to the pure-numpy
:func:`pipeline.body.shape_space.fit` (thousands of bodies are combinations of ~130 keys, which numpy
evaluates quickly). :func:`mix_in_blender` lets Blender itself evaluate a body from key values, the
oracle that tests hold our numpy combination against.

Run as ``blender -b -P scripts/build_shape_space.py -- [--grid N] [--out PATH]`` or, with bpy as a
module, ``python -m blender_addon.builders.shape_set ...`` (what ``mocap shape-space build`` runs).
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import bpy
import numpy as np

from pipeline.body import assets as mh_assets
from pipeline.body import macros, measure
from pipeline.body import shape_space as ss
from pipeline.core.progress import Progress

log = logging.getLogger(__name__)


def _world(points: np.ndarray) -> np.ndarray:
    return mh_assets.mh_to_world(points)


def new_base_object(base: mh_assets.BaseMesh, name: str = "MakeHumanBase") -> bpy.types.Object:
    """A mesh object of the whole hm08 base mesh (body and helpers) in world coordinates, with UVs.

    Vertex order is the OBJ's (``from_pydata`` keeps it), so shape-key arrays index like the targets.
    """
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(_world(base.vertices).tolist(), [], base.faces.tolist())
    uv = mesh.uv_layers.new(name="UVMap")
    uv.data.foreach_set("uv", base.uvs[base.face_uvs.ravel()].astype(np.float32).ravel())
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    for group in ("body",):
        vg = obj.vertex_groups.new(name=group)
        vg.add(base.group_vertices(group).tolist(), 1.0, "REPLACE")
    return obj


def key_name(target: str) -> str:
    """Shape-key name of a target path (Blender names hold at most 63 bytes)."""
    name = target.removeprefix("macrodetails/").removesuffix(".target.gz")
    if len(name.encode()) > 63:
        raise ValueError(f"target name too long for a shape key: {target}")
    return name


def add_target_keys(
    obj: bpy.types.Object, assets_root: Path, target_names: Sequence[str], progress: Progress | None = None
) -> None:
    """Add one relative shape key per MakeHuman target (``targets/<name>``) to ``obj``."""
    if obj.data.shape_keys is None:
        obj.shape_key_add(name="Basis", from_mix=False)
    n_v = len(obj.data.vertices)
    basis = np.empty(n_v * 3, dtype=np.float32)
    obj.data.shape_keys.key_blocks["Basis"].data.foreach_get("co", basis)
    basis = basis.reshape(n_v, 3)
    for i, name in enumerate(target_names):
        idx, d = mh_assets.read_target(assets_root / "targets" / name)
        co = basis.copy()
        co[idx] += _world(d).astype(np.float32)
        key = obj.shape_key_add(name=key_name(name), from_mix=False)
        key.slider_min, key.slider_max = -1.0, 1.0
        key.data.foreach_set("co", co.ravel())
        if progress is not None:
            progress(i + 1, len(target_names), "loading targets")


def key_arrays(obj: bpy.types.Object) -> tuple[np.ndarray, list[str], np.ndarray]:
    """Read the shape keys back: basis (V, 3), names, deltas (T, V, 3) (key minus basis)."""
    blocks = obj.data.shape_keys.key_blocks
    n_v = len(obj.data.vertices)
    buf = np.empty(n_v * 3, dtype=np.float32)
    blocks[0].data.foreach_get("co", buf)
    basis = buf.reshape(n_v, 3).astype(np.float64)
    names, deltas = [], np.empty((len(blocks) - 1, n_v, 3))
    for i, kb in enumerate(blocks[1:]):
        kb.data.foreach_get("co", buf)
        deltas[i] = buf.reshape(n_v, 3) - basis
        names.append(kb.name)
    return basis, names, deltas


def mix_in_blender(obj: bpy.types.Object, values: dict[str, float]) -> np.ndarray:
    """Blender's own evaluation of the shape-key mix ``values`` (key name -> value, others 0): (V, 3)."""
    for kb in obj.data.shape_keys.key_blocks[1:]:
        kb.value = float(values.get(kb.name, 0.0))
    depsgraph = bpy.context.evaluated_depsgraph_get()
    depsgraph.update()
    ev = obj.evaluated_get(depsgraph)
    mesh = ev.to_mesh()
    try:
        out = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
        mesh.vertices.foreach_get("co", out)
    finally:
        ev.to_mesh_clear()
    return out.reshape(-1, 3).astype(np.float64)


def decimate(
    vertices: np.ndarray, triangles: np.ndarray, target_triangles: int = 2500, name: str = "ProxyDecimate"
) -> tuple[np.ndarray, np.ndarray]:
    """Blender's Decimate modifier (collapse, triangulated) on a triangle mesh: (Vp, 3), (Fp, 3)."""
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(np.asarray(vertices).tolist(), [], np.asarray(triangles).tolist())
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    mod = obj.modifiers.new("Decimate", "DECIMATE")
    mod.decimate_type = "COLLAPSE"
    mod.ratio = min(1.0, target_triangles / len(triangles))
    mod.use_collapse_triangulate = True
    mod.use_symmetry = True
    mod.symmetry_axis = "X"
    depsgraph = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(depsgraph)
    out = ev.to_mesh()
    try:
        out.calc_loop_triangles()
        v = np.empty(len(out.vertices) * 3, dtype=np.float32)
        out.vertices.foreach_get("co", v)
        t = np.empty(len(out.loop_triangles) * 3, dtype=np.int32)
        out.loop_triangles.foreach_get("vertices", t)
    finally:
        ev.to_mesh_clear()
        bpy.data.objects.remove(obj)
        bpy.data.meshes.remove(mesh)
    return v.reshape(-1, 3).astype(np.float64), t.reshape(-1, 3).astype(np.int64)


def proxy_binding(space: ss.ShapeSpace, target_triangles: int = 2500) -> dict:
    """Proxy topology by Decimate on the mean body, bound to the body surface (see pipeline.body.proxy)."""
    from pipeline.body.proxy import bind_to_surface

    nb = space.n_body_vertices
    full = measure.quads_to_triangles(space.faces)
    mean = measure.on_floor(space.mean, nb)[:nb]
    pv, pt = decimate(mean, full, target_triangles)
    tri, bary, dist = bind_to_surface(pv, mean, full)
    log.info(
        "proxy: %d vertices, %d triangles, bound within %.2f mm (max)", len(pv), len(pt), 1000 * dist.max()
    )
    return {"triangles": pt, "tri": tri, "bary": bary}


def load_population_keys(assets_root: Path, properties: np.ndarray, progress: Progress | None = None):
    """Base object with the keys the population needs; returns (obj, base, names, weights)."""
    base = mh_assets.read_base_obj(assets_root / "3dobjs/base.obj")
    macro = macros.read_macro(assets_root / "targets/macrodetails/macro.json")
    names, weights = macros.population_target_weights(macro, properties)
    obj = new_base_object(base)
    add_target_keys(obj, assets_root, names, progress)
    return obj, base, names, weights


def build(
    out: Path,
    *,
    levels: int = 3,
    subset: int | None = None,
    seed: int = 0,
    n_components: int = 25,
    cache: Path | None = None,
    progress: Progress | None = None,
) -> Path:
    """Generate the population in Blender, fit the shape space and write ``shape_space.npz``."""
    t0 = time.perf_counter()
    root = mh_assets.verify_assets(cache, full=False)
    props = macros.population_grid(levels, subset=subset, rng=seed)
    obj, base, names, weights = load_population_keys(root, props, progress)
    basis, key_names, deltas = key_arrays(obj)
    if key_names != [key_name(n) for n in names]:
        raise RuntimeError("Blender reordered the shape keys")
    t_blender = time.perf_counter() - t0
    rig = mh_assets.read_json(root / "rigs/standard/rig.cmu_mb.json")
    skin = mh_assets.read_json(root / "rigs/standard/weights.cmu_mb.json")
    space = ss.fit(
        basis,
        deltas,
        names,
        weights,
        props,
        base_faces=base.faces,
        base_face_uvs=base.face_uvs,
        uvs=base.uvs,
        face_groups=base.face_groups,
        group_names=base.group_names,
        rig=rig,
        skin=skin,
        n_components=n_components,
        rng=seed,
        progress=progress,
    )
    space.proxy.update(proxy_binding(space))
    space.info.update(
        proxy_triangles=int(len(space.proxy["triangles"])),
        levels=levels,
        subset=subset,
        seed=seed,
        blender_seconds=t_blender,
        build_seconds=time.perf_counter() - t0,
        blender_version=bpy.app.version_string,
    )
    ss.save(space, out)
    bpy.data.objects.remove(obj)
    log.info("shape space written to %s (%.1f s)", out, time.perf_counter() - t0)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Command line of the builder (arguments after ``--`` when run by Blender)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--" in argv:
        argv = argv[argv.index("--") + 1 :]
    parser = argparse.ArgumentParser(prog="build_shape_space", description=__doc__.splitlines()[0])
    parser.add_argument("--grid", type=int, default=3, help="levels per property (3 -> 6561 bodies)")
    parser.add_argument("--subset", type=int, default=None, help="random subset of the grid")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--components", type=int, default=25)
    parser.add_argument("--cache", type=Path, default=None)
    parser.add_argument("--out", type=Path, default=None, help="default: <cache>/shape_space.npz")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.WARNING if args.quiet else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    from pipeline.core.errors import MocapError

    out = args.out if args.out is not None else ss.default_path(args.cache)
    try:
        build(
            out,
            levels=args.grid,
            subset=args.subset,
            seed=args.seed,
            n_components=args.components,
            cache=args.cache,
        )
    except (MocapError, ValueError, FileNotFoundError) as exc:
        print(f"build_shape_space: error: {exc}", file=sys.stderr)
        return 2
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
