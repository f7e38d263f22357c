"""Observations and image likelihoods (thesis chapters 6 and 7).

- :mod:`~pipeline.observe.colour`: sRGB -> CIELab (eqs. 6.2.2-6.2.8), CIE76 / CIE94 / CIEDE2000.
- :mod:`~pipeline.observe.distance`: fast marching (Alg. 11), distance maps, the relaxed silhouette
  energy (eq. 6.1.1) and its per-layer relaxation schedule.
- :mod:`~pipeline.observe.silhouette`: background subtraction in Lab, shadows told from the performer
  by lightness ratio, predicted chroma and kept texture (noise-adapted thresholds), clean-up,
  outward-then-inward smoothing (fig. 6.2).
- :mod:`~pipeline.observe.shadows`: shadows lie on the floor: candidates confirmed across views
  through the floor plane z = 0.
- :mod:`~pipeline.observe.observations`: the observations of a frame (``FrameObservations``), the
  one silhouette recipe (``silhouettes``) and a session's frames at tracking resolution
  (``Observer``), its silhouettes from :data:`SILHOUETTE_SOURCES`.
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

``SILHOUETTE_SOURCES`` is the one table of ``--silhouettes`` choices (CLI, add-on, tracker): ``auto``
(per camera: its ``SESSION/masks`` where present, else its clean plate, else the temporal median),
``masks`` (every camera's masks), ``background`` (background subtraction, masks ignored).

The likelihoods render through :class:`pipeline.render.scene.Scene`; projection is
:func:`pipeline.camera.model.project_points`.
"""

SILHOUETTE_SOURCES = ("auto", "masks", "background")
