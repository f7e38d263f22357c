"""Observations and image likelihoods (thesis chapters 6 and 7).

- :mod:`~pipeline.observe.colour`: sRGB -> CIELab (eqs. 6.2.2-6.2.8), CIE76 / CIE94 / CIEDE2000.
- :mod:`~pipeline.observe.distance`: fast marching (Alg. 11), distance maps, the relaxed silhouette
  energy (eq. 6.1.1) and its per-layer relaxation schedule.
- :mod:`~pipeline.observe.silhouette`: background subtraction in Lab with shadow tolerance,
  clean-up, outward-then-inward smoothing (fig. 6.2).
- :mod:`~pipeline.observe.observations`: the observations of a frame (``FrameObservations``), the
  one silhouette recipe (``silhouettes``) and a session's frames at tracking resolution
  (``Observer``).
- :mod:`~pipeline.observe.mi`: Parzen-window mutual information, energy eq. 6.3.2.
- :mod:`~pipeline.observe.gradual`: gradual sampling (Alg. 12, eqs. 6.4.1-6.4.2).
- :mod:`~pipeline.observe.compressive`: Haar wavelets, K-sparse, measurements (7.3).
- :mod:`~pipeline.observe.likelihood`: batched energies ``E(poses (N, D)) -> (N,)`` over views and
  ``LIKELIHOODS``, the one table of their names (``silhouette`` = relaxed eq. 6.1.1, ``xor``,
  ``colour``, ``ciede2000``, ``mi``, ``gradual``, ``compressive``, ``keypoints``), built by
  ``make_likelihood``.
- :mod:`~pipeline.observe.keypoints`: 2D body landmarks, ``SESSION/keypoints/<cam>.npz`` (#15).
- :mod:`~pipeline.observe.landmark_model`: landmarks triangulated by RANSAC over views, views on
  another person, the model's landmark points and their offsets in the bones' frames (#15).
- :mod:`~pipeline.observe.segment`: ``mocap segment``: person masks + landmarks by MediaPipe
  (optional extra ``[segment]``), written atomically and resumable (#15).
- :mod:`~pipeline.observe.synthetic`, :mod:`~pipeline.observe.sweep`: known-answer frames, sweeps.

The likelihoods render through :class:`pipeline.render.scene.Scene`; projection is
:func:`pipeline.camera.model.project_points`.
"""
