"""The body model: skeleton, pose, shape and skinned mesh (thesis chapter 4).

- :mod:`~pipeline.body.skeleton`: joints, rest frames and the 25-DOF pose vector (4.2, DESIGN.md 4).
- :mod:`~pipeline.core.rotations`: Euler orders, axis-angle, quaternions, tangent perturbation (A.4).
- :mod:`~pipeline.body.kinematics`: batched forward kinematics (eq. 4.2).
- :mod:`~pipeline.body.limits`: joint-limit boxes in pose coordinates (A.3).
- :mod:`~pipeline.body.mesh`: ``BodyMesh``, the skinnable rest-pose mesh, and its top-K weights.
- :mod:`~pipeline.body.skinning`: linear blend skinning / SSD (eq. 4.3).
- :mod:`~pipeline.body.primitives`: the capsule test body (no MakeHuman data needed).
- :mod:`~pipeline.body.needle`: the needle shape parameterisation and its geometry (4.3.1, 4.3.1.1).
- :mod:`~pipeline.body.needle_fit`: needle lengths fitted to silhouettes, discrete energy eq. 4.3.1
  (Powell) and continuous energy eqs. 4.3.2-4.3.3 (Levenberg-Marquardt / Huber) (4.4.1).
- :mod:`~pipeline.body.assets`: MakeHuman / MPFB2 assets: fetch, verify, read (DESIGN.md 5).
- :mod:`~pipeline.body.macros`: MakeHuman macro interpolation, the synthesised population (4.3.2).
- :mod:`~pipeline.body.measure`: height, weight (volume), tape-measure circumferences (4.3.2).
- :mod:`~pipeline.body.rig_placement`: the ``cmu_mb`` rig's bone ends as means of vertex sets.
- :mod:`~pipeline.body.shape_space`: the PCA shape space and its feature regression
  ``p = M f`` (4.3.2, eq. 4.3.2.1); ``shape_space.npz``.
- :mod:`~pipeline.body.segments`: the tracked segments and the rig bones grouped onto them.
- :mod:`~pipeline.body.subject`: a subject's body from features, corrected by measurement (4.3.2.1);
  SUBJECT folders.
- :mod:`~pipeline.body.proxy`: the decimated tracking proxy bound to the full surface, its UV atlas.
- :mod:`~pipeline.body.rig_retarget`: a motion retargeted onto another rig (Rigify, Mixamo, MPFB2,
  name maps in ``assets/rig_maps``), the A-pose / T-pose rest difference aligned per bone.
- :mod:`~pipeline.body.loader`: ``load_body``: any SUBJECT folder (MakeHuman, capsule, needle) as a
  ``Body`` ready to pose.
"""
