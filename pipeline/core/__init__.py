"""The layer below every other: what all of ``pipeline`` may import, and which imports nothing above it.

=================  ===========================================================================
module             what it holds
=================  ===========================================================================
``errors``         :class:`MocapError` and the input errors naming file, line and field
``validate``       shape / dtype / finiteness checks that name the argument (STYLE habit 6)
``progress``       the injected progress callback and the CLI's bar / lines / JSON writer
``rotations``      Euler angles (all 24 orders), axis-angle, quaternions, matrices (A.4)
``atomic``         temp-file-then-rename writes: no half-written output
``text``           text and TOML reading with one clear error (BVH, ASF/AMC, skeleton, limits)
``resources``      the shipped assets: ``pipeline/_assets`` in a wheel, ``assets/`` in a checkout
``blender_job``    runs a Blender job (bpy module or a ``blender`` binary) as a subprocess
=================  ===========================================================================

Nothing here imports numpy-heavy packages other than numpy, nor any other ``pipeline`` package.
"""
