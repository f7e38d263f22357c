"""Clean the active armature's motion with ``mocap clean`` (the operator's work).

The armature's animation is written as a BVH (:func:`..rigdata.write_motion`, or the worker), cleaned by
the pipeline's ``clean`` command (in-process through :func:`pipeline.cli.main` when importable, else
``python -m pipeline clean`` in the preferences' Pipeline Python), read back and built as a new
armature ``<name>_clean``; meshes the original deformed follow the clean one.
"""

from __future__ import annotations

import json
import os
import subprocess

import bpy

from .. import adapters, backend, preferences, rigdata
from ..io_motion import work as io_work


def _clean_args(
    src: str, dst: str, feet: bool, lowpass: float, height: float, speed: float, blend: int
) -> list[str]:
    args = [
        "clean",
        src,
        "--out",
        dst,
        "--lowpass",
        repr(float(lowpass)),
        "--contact-height",
        repr(float(height)),
        "--contact-speed",
        repr(float(speed)),
        "--blend",
        str(int(blend)),
    ]
    return args + ([] if feet else ["--no-feet"])


def clean_armature(
    context: bpy.types.Context,
    arm: bpy.types.Object,
    feet: bool = True,
    lowpass: float = 0.0,
    contact_height: float = 0.05,
    contact_speed: float = 0.5,
    blend: int = 4,
    report=None,
) -> bpy.types.Object:
    """A new armature with ``arm``'s motion cleaned; returns it."""
    if arm is None or arm.type != "ARMATURE":
        raise ValueError("select the armature to clean")
    action = arm.animation_data.action if arm.animation_data else None
    if action is None:
        raise ValueError(f"{arm.name} has no animation to clean")
    lo, hi = (int(round(v)) for v in action.frame_range)
    rig = adapters.armature_to_rig(context, arm, lo, hi)
    folder = preferences.cache_folder(context, "clean")
    src, dst = os.path.join(folder, "motion.bvh"), os.path.join(folder, "motion_clean.bvh")
    args = _clean_args(src, dst, feet, lowpass, contact_height, contact_speed, blend)
    if backend.pipeline_in_process():
        from pipeline.cli import main  # noqa: PLC0415

        rigdata.write_motion(rig, src)
        if main(["-q", *args]) != 0:
            raise ValueError("mocap clean failed: see the console")
    else:
        prefs = preferences.get_preferences(context)
        python = backend.pipeline_python(prefs.python_path if prefs else "")
        tmp = os.path.join(folder, "motion.npz")
        rig.save(tmp)
        backend.run_worker(python, ["write-motion", tmp, src])
        proc = subprocess.run(
            [python, "-m", "pipeline", "-q", *args], capture_output=True, text=True, timeout=600, check=False
        )
        if proc.returncode != 0:
            lines = [ln for ln in (proc.stderr or "").splitlines() if ln.strip()]
            raise backend.BackendError(lines[-1] if lines else "mocap clean failed")
    clean = io_work.read_rig(context, dst)
    new = adapters.build_armature(context, clean, name=f"{arm.name}_clean", frame_start=lo)
    new.matrix_world = arm.matrix_world.copy()
    for ob in context.scene.objects:
        for mod in ob.modifiers if ob.type == "MESH" else ():
            if mod.type == "ARMATURE" and mod.object is arm:
                mod.object = new
    with open(os.path.join(folder, "motion_clean.clean.json")) as fh:
        summary = json.load(fh)
    if report is not None:
        n = sum(len(c) for c in summary["contacts"].values())
        report(
            {"INFO"},
            f"{new.name}: {n} foot contacts, slide {summary['slide_before']['mean_mm']:.1f} -> "
            f"{summary['slide_after']['mean_mm']:.1f} mm per contact",
        )
    return new
