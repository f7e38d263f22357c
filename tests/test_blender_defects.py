"""Issue #17's defects of the Blender add-on, each reproduced for real in bpy 5.0.1 (headless).

Oracles: colours sampled on the subject mesh in Blender against the body region they were painted
on; the pipeline's FK against Blender's pose-bone heads; the pipeline's registries against the panel's
choices; a Python without numpy running ``scripts/track.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.blender
bpy = pytest.importorskip("bpy")

import blender_addon  # noqa: E402


def _registered() -> bool:
    return hasattr(bpy.types.Scene, "mocap")


@pytest.fixture(scope="module")
def addon():
    if not _registered():
        blender_addon.register()
    yield blender_addon
    if _registered():
        blender_addon.unregister()


@pytest.fixture
def scene(addon):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy.context.scene


@pytest.fixture(scope="module")
def subject_dir(tmp_path_factory, small_shape_space, mocap_assets):
    """A subject made by ``mocap subject make`` (mesh, proxy with its xatlas atlas)."""
    from pipeline import cli
    from pipeline.body import shape_space as ss

    root = tmp_path_factory.mktemp("subject17")
    space = mocap_assets.parent / f"shape_space_grid2_v{ss.FORMAT_VERSION}.npz"
    assert (
        cli.main(
            [
                "-q",
                "subject",
                "make",
                "--features",
                "height=1.75",
                "--out",
                str(root / "subject"),
                "--shape-space",
                str(space),
            ]
        )
        == 0
    )
    return root / "subject"


# ------------------------------------------------------------------ texture on the full mesh

REGIONS = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])  # head+chest, belly+hips, legs


def _region(z: np.ndarray) -> np.ndarray:
    return np.where(z > 1.15, 0, np.where(z > 0.75, 1, 2))


def _paint_proxy_texture(subject_dir, size: int = 256) -> None:
    """``texture.png`` in the proxy's atlas, each texel coloured by the height of its surface point."""
    from pipeline.body.proxy import load_proxy
    from pipeline.texture.blend import rasterise_atlas
    from pipeline.texture.fill import fill_gutter
    from pipeline.texture.session import save_png

    proxy = load_proxy(subject_dir)
    atlas = rasterise_atlas(proxy.uvs, proxy.triangles, (size, size))
    ty, tx = np.nonzero(atlas.covered)
    tri = proxy.triangles[atlas.face[ty, tx]]
    z = np.einsum("kj,kj->k", atlas.bary[ty, tx], proxy.vertices[tri][..., 2])
    tex = np.zeros((size, size, 3))
    tex[ty, tx] = REGIONS[_region(z)]
    save_png(subject_dir / "texture.png", fill_gutter(tex, atlas.covered))


def _mesh_colours(mesh_ob) -> tuple[np.ndarray, np.ndarray]:
    """(face centre heights (F,), colour of the material's image at each face's UV centroid (F, 3))."""
    me = mesh_ob.data
    mat = me.materials[0]
    image = next(n for n in mat.node_tree.nodes if n.type == "TEX_IMAGE").image
    w, h = image.size
    px = np.empty(w * h * image.channels, dtype=np.float32)
    image.pixels.foreach_get(px)
    px = px.reshape(h, w, image.channels)[..., :3]  # row 0 = bottom (v = 0)
    uv = np.empty(len(me.loops) * 2, dtype=np.float32)
    me.uv_layers.active.data.foreach_get("uv", uv)
    uv = uv.reshape(-1, 2)
    co = np.empty(len(me.vertices) * 3, dtype=np.float32)
    me.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    z, colours = [], []
    for poly in me.polygons:
        loops = list(poly.loop_indices)
        u, v = uv[loops].mean(axis=0)
        colours.append(px[min(h - 1, int(v * h)), min(w - 1, int(u * w))])
        z.append(co[list(poly.vertices), 2].mean())
    return np.array(z), np.array(colours)


def test_subject_in_blender_wears_the_texture_where_it_was_painted(scene, subject_dir):
    """The texture blended on the proxy's atlas shows on the full mesh where it belongs (issue #17:
    it was put on the full mesh's MakeHuman UVs, shirt colours on the legs)."""
    _paint_proxy_texture(subject_dir)
    scene.mocap.subject.subject_dir = str(subject_dir)
    assert bpy.ops.mocap.make_subject(from_folder=True) == {"FINISHED"}
    from blender_addon.subject import work

    mesh, _ = work.subject_objects(bpy.context)
    assert mesh.data.materials, "the subject has no textured material"
    z, colours = _mesh_colours(mesh)
    want = _region(z)
    far = np.abs(z[:, None] - np.array([1.15, 0.75])[None]).min(axis=1) > 0.05  # away from the borders
    got = np.argmin(np.linalg.norm(colours[:, None] - REGIONS[None], axis=-1), axis=1)
    agree = (got == want)[far].mean()
    print(f"faces whose sampled colour is their region's: {100 * agree:.1f} % of {far.sum()}")
    assert agree > 0.95
