"""Synthetic capture sessions with ground truth: a motion clip performed by a subject (``mocap synth``).

- :mod:`~pipeline.synth.retarget`: a BVH / ASF-AMC clip retargeted onto the 25-DOF body skeleton.
- :mod:`~pipeline.synth.cameras`: virtual camera rigs on a ring around the capture volume.
- :mod:`~pipeline.synth.appearance`: garments per body part and their colours, drawn from a seed.
- :mod:`~pipeline.synth.raster_render`: the fast renderer (the project's rasteriser, a simple room).
- :mod:`~pipeline.synth.cycles_render`: the realistic renderer, Blender Cycles as a Blender job.
- :mod:`~pipeline.synth.contact`: contact sheets, one frame from every camera tiled.
- :mod:`~pipeline.synth.session`: the session layout on disk (frames, plates, calibration, gt/).
"""
