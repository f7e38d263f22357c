"""Clean Clip: feet pinned while in contact and an optional low-pass, on the active armature's motion
(the same clean-up as ``mocap clean``)."""

from . import operators, panel

classes = operators.classes + panel.classes
