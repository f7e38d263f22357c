"""Tracking a session: initialisation, the frame-by-frame tracker and its outputs (thesis ch. 3, 4.4.2).

- :mod:`~pipeline.track.observations`: per-frame images at the tracking resolution, silhouettes, CIELab.
- :mod:`~pipeline.track.init`: shape and first pose fitted by synthesis (4.4.2, fig. 4.18, Alg. 9).
- :mod:`~pipeline.track.keypoint_seed`: a pose seeded from triangulated landmarks (init, re-init) and
  the volume two cameras see (the root's bounds) (#15).
- :mod:`~pipeline.track.tracker`: sequential Bayesian tracking, predict + optimise per frame (Alg. 5 / 8 / 9).
- :mod:`~pipeline.track.export`: pose vectors -> BVH / ASF-AMC motion with identity rest orientations.
- :mod:`~pipeline.track.outputs`: BVH, ASF/AMC, joints.csv, pose.npz, report.json, written atomically.
- :mod:`~pipeline.track.overlay`: model contours over the images, energy / error plots per frame.
- :mod:`~pipeline.track.contacts`: foot contacts from height and speed, pins, foot slide (mm).
- :mod:`~pipeline.track.leg_ik`: analytic two-bone IK of the legs.
- :mod:`~pipeline.track.smoothing`: zero-phase Butterworth low-pass of a motion's curves.
- :mod:`~pipeline.track.cleanup`: ``mocap clean``: low-pass, then feet pinned by IK.
- :mod:`~pipeline.track.anchor`: the anchor frame tracking starts from (``mocap init --anchor``) and the
  direction a range is tracked in (issue 16, item 4).
- :mod:`~pipeline.track.bidirectional`, :mod:`~pipeline.track.rts_smoother`: forwards and backwards from
  the anchor; the spread-weighted two-pass smoother of the tracked poses.
- :mod:`~pipeline.track.run`: ``track_session``, the whole of ``mocap track`` as one function.

``DIRECTIONS`` and ``SMOOTHING`` are the one tables of ``mocap track --direction`` / ``--smooth`` (CLI,
tracker, batch manifest).
"""

DIRECTIONS = ("auto", "forward", "both")  # pipeline.track.anchor.plan_direction
SMOOTHING = ("rts", "none")  # rts: pipeline.track.rts_smoother through bidirectional.smooth_record

