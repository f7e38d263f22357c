"""Scene settings of the Mocap panels, one PropertyGroup per sub-panel, reached as ``scene.mocap``.

Paths are Blender paths (``//`` = relative to the .blend); operators resolve them with
``bpy.path.abspath``. Frame ranges are frames of the session (0-based, end exclusive, 0 = to the end).
"""

from __future__ import annotations

import bpy
from bpy.props import (
    BoolProperty,
    EnumProperty,
    FloatProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from . import choices


def _reshape_live(self: bpy.types.PropertyGroup, context: bpy.types.Context) -> None:
    from .subject import live

    live.on_feature_changed(self, context)


class MOCAP_PG_session(bpy.types.PropertyGroup):
    """Session sub-panel: the capture session and its calibration."""

    session_dir: StringProperty(
        name="Session",
        description="Capture session folder (calibration.toml, cam_*/ frames or videos/)",
        subtype="DIR_PATH",
    )
    calibration_path: StringProperty(
        name="Calibration",
        description="Calibration file (calibration.toml, Pose2Sim .toml, Qualisys .qca.txt, caliscope, "
        "EasyMocap intri.yml); empty: the session's calibration.toml",
        subtype="FILE_PATH",
    )
    load_footage: BoolProperty(
        name="Footage as Backgrounds",
        description="Show each camera's frames or video as its background image",
        default=True,
    )
    background_alpha: FloatProperty(name="Footage Opacity", min=0.0, max=1.0, default=1.0)
    set_resolution: BoolProperty(
        name="Set Render Size",
        description="Set the scene's render resolution to the calibrated image size (needed for the "
        "cameras to match the footage)",
        default=True,
    )


class MOCAP_PG_subject(bpy.types.PropertyGroup):
    """Subject sub-panel: shape space, intuitive features, automatic fit."""

    shape_space_path: StringProperty(
        name="Shape Space",
        description="shape_space.npz (built by 'mocap shape-space build'); empty: the cache's default",
        subtype="FILE_PATH",
    )
    subject_dir: StringProperty(
        name="Subject",
        description="Subject folder (subject.json, mesh.npz) to load, or where a fit writes",
        subtype="DIR_PATH",
    )
    height: FloatProperty(
        name="Height", description="Standing height", unit="LENGTH", min=1.4, max=2.1, default=1.75,
        update=_reshape_live,
    )
    weight: FloatProperty(
        name="Weight", description="Body weight in kg (mesh volume x 1010 kg/m^3)", min=30.0, max=200.0,
        default=70.0, update=_reshape_live,
    )
    gender: FloatProperty(
        name="Gender", description="0 = female, 1 = male", min=0.0, max=1.0, default=0.5,
        update=_reshape_live,
    )
    muscle: FloatProperty(
        name="Muscle Tone", description="0 = low, 1 = high", min=0.0, max=1.0, default=0.5,
        update=_reshape_live,
    )
    shape: FloatProperty(
        name="Body Shape", description="Waist-to-hip circumference ratio", min=0.5, max=1.3,
        default=0.85, update=_reshape_live,
    )
    live: BoolProperty(
        name="Live", description="Reshape the subject mesh while dragging the sliders", default=True
    )
    fit_frame: IntProperty(name="Fit Frame", description="Session frame to fit on", min=0, default=0)
    body: EnumProperty(
        name="Body Model",
        items=[
            ("pca", "PCA Shape Space", "MakeHuman PCA shape space (thesis 4.3.2)"),
            ("needle", "Needles", "Needle-based body parameterisation (thesis 4.3.1)"),
            ("capsule", "Capsules", "The asset-free test body"),
        ],
        default="pca",
    )
    fit_particles: IntProperty(name="Particles", description="Particles per stage layer", min=1, default=60)
    fit_layers: IntProperty(name="Layers", description="Annealing layers per stage", min=1, default=8)
    running: BoolProperty(name="Fitting", default=False, options={"SKIP_SAVE"})
    progress: FloatProperty(name="Progress", min=0.0, max=1.0, subtype="FACTOR", options={"SKIP_SAVE"})
    status: StringProperty(name="Status", options={"SKIP_SAVE"})


class MOCAP_PG_track(bpy.types.PropertyGroup):
    """Track sub-panel: tracker settings and the running job."""

    out_dir: StringProperty(
        name="Output", description="Folder for motion.bvh, motion.asf/amc, joints.csv, report.json",
        subtype="DIR_PATH",
    )
    particles: IntProperty(name="Particles", min=1, max=100000, default=200)
    layers: IntProperty(name="Layers", min=1, max=100, default=10)
    likelihood: EnumProperty(
        name="Likelihoods", description="Terms of the tracker's energy (mocap track --likelihood)",
        items=choices.likelihood_items(), options={"ENUM_FLAG"}, default={choices.likelihoods()[0]},
    )
    optimiser: EnumProperty(
        name="Optimiser", description="Per-frame optimiser (mocap track --optimiser)",
        items=choices.optimiser_items(), default=choices.optimisers()[0][0],
    )
    popsize: IntProperty(
        name="Population", min=2, max=10000, default=40,
        description="CMA-ES samples per generation (mocap track --popsize)",
    )
    frame_start: IntProperty(name="Start", description="First session frame", min=0, default=0)
    frame_end: IntProperty(
        name="End", description="Session frame to stop before (0 = to the end)", min=0, default=0
    )
    overlay: BoolProperty(name="Overlays", description="Write contour overlays", default=False)
    running: BoolProperty(name="Tracking", default=False, options={"SKIP_SAVE"})
    progress: FloatProperty(name="Progress", min=0.0, max=1.0, subtype="FACTOR", options={"SKIP_SAVE"})
    status: StringProperty(name="Status", options={"SKIP_SAVE"})

    def likelihoods(self) -> list[str]:
        """The chosen likelihood names, as ``mocap track --likelihood`` spells them (joined by ``+``),
        in the registry's order."""
        chosen = set(self.likelihood)
        return [n for n in choices.likelihoods() if n in chosen]


class MOCAP_PG_io(bpy.types.PropertyGroup):
    """Import / Export sub-panel defaults."""

    scale: FloatProperty(
        name="Scale", description="Extra scale applied to imported motions (files are read in metres)",
        min=1e-4, max=1e4, default=1.0,
    )
    update_scene_fps: BoolProperty(
        name="Scene Frame Rate", description="Set the scene's frame rate to the file's", default=True
    )


class MOCAP_PG_settings(bpy.types.PropertyGroup):
    """All Mocap settings of a scene (``scene.mocap``)."""

    session: PointerProperty(type=MOCAP_PG_session)
    subject: PointerProperty(type=MOCAP_PG_subject)
    track: PointerProperty(type=MOCAP_PG_track)
    io: PointerProperty(type=MOCAP_PG_io)


classes = (MOCAP_PG_session, MOCAP_PG_subject, MOCAP_PG_track, MOCAP_PG_io, MOCAP_PG_settings)


def register() -> None:
    bpy.types.Scene.mocap = PointerProperty(type=MOCAP_PG_settings)


def unregister() -> None:
    del bpy.types.Scene.mocap
