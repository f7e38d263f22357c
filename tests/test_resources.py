"""The shipped assets: found through pipeline.core.resources; every file of assets/ listed for the wheel."""

from __future__ import annotations

import fnmatch
import tomllib

from pipeline.body.limits import DEFAULT_LIMITS_PATH
from pipeline.body.skeleton import DEFAULT_SKELETON_PATH
from pipeline.core.resources import REPO_ASSETS, asset_path, assets_root
from pipeline.demo import DEMO_CLIP


def test_the_defaults_come_from_the_one_locator():
    assert assets_root() == REPO_ASSETS  # in a checkout: the top-level assets/ folder
    assert DEFAULT_SKELETON_PATH == asset_path("skeleton.toml") and DEFAULT_SKELETON_PATH.is_file()
    assert DEFAULT_LIMITS_PATH == asset_path("joint_limits.toml") and DEFAULT_LIMITS_PATH.is_file()
    assert DEMO_CLIP == asset_path("demo", "walk_12_01.bvh") and DEMO_CLIP.is_file()


def test_every_asset_file_goes_into_the_wheel():
    """assets/ is the package pipeline._assets (setup.py lists its folders, pyproject.toml their files)."""
    root = REPO_ASSETS.parent
    config = tomllib.loads((root / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
    assert config["package-dir"]["pipeline._assets"] == "assets"
    listed = (root / "setup.py").read_text(encoding="utf-8")  # the packages setup.py adds
    data = config["package-data"]
    for path in sorted(p for p in REPO_ASSETS.rglob("*") if p.is_file()):
        rel = path.relative_to(REPO_ASSETS)
        package = ".".join(("pipeline._assets", *rel.parent.parts))
        assert f'"{package}"' in listed, f"setup.py does not list the package {package}"
        patterns = data.get(package, []) + data.get("*", [])
        assert any(fnmatch.fnmatch(rel.name, pat) for pat in patterns), f"assets/{rel} is not in the wheel"
