"""Package list for setuptools; everything else is in pyproject.toml.

Only here because ``pyproject.toml`` cannot combine package discovery with one extra package: the
top-level ``assets/`` folder (skeleton, joint limits, demo clip) goes into the wheel as the data-only
package ``pipeline._assets`` (mapped by ``[tool.setuptools.package-dir]``), found at run time by
:func:`pipeline.core.resources.asset_path`.
"""

from setuptools import find_packages, setup

ASSETS = ["pipeline._assets", "pipeline._assets.demo", "pipeline._assets.rig_maps"]

setup(packages=find_packages(include=["pipeline*", "blender_addon*"]) + ASSETS)
