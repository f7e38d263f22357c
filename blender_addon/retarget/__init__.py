"""Apply Motion to Rig: bake a tracked (or imported) armature's motion onto an animator's rig
(Rigify metarig, Mixamo, MPFB2's default rig, any humanoid with a name map)."""

from . import operators, panel

classes = operators.classes + panel.classes
