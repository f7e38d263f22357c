"""Files in and out: motion formats, joint positions, capture sessions (DESIGN.md sections 3, 6, 7).

- :mod:`~pipeline.io.motion`: ``Joint`` / ``Skeleton`` / ``Motion``, the plain objects every motion
  format parses into and writes from; channel names, length units.
- :mod:`~pipeline.io.motion_fk`: forward kinematics of file skeletons, batched over frames (eq. 4.2).
- :mod:`~pipeline.io.bvh`: BVH reader and writer (DESIGN.md 3).
- :mod:`~pipeline.io.asf_amc`: Acclaim ASF / AMC readers and writers.
- :mod:`~pipeline.io.joints_csv`: ``joints.csv``, per-frame world joint positions (DESIGN.md 6, 7).
- :mod:`~pipeline.io.session`: capture SESSION folders: cameras, frames, clean plates, ground truth.
- :mod:`~pipeline.core.text`: the one text reader of the parsers (and the TOML definitions).
- :mod:`~pipeline.core.atomic`: atomic writes (temporary file, then rename).
"""
