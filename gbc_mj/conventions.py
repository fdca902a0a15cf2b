"""Conventions used everywhere in gbc_mj, stated once.

- Quaternions are **wxyz** (scalar first), as in MuJoCo ``qpos``. Conversion to xyzw happens only at the
  boundaries: scipy ``Rotation`` calls (always with ``scalar_first=True``) and Rerun logging (``viz/``).
- World frame: right-handed, **Z up**, ground = the XY plane at z = 0 (the MuJoCo ``floor`` plane).
  AMASS is already Z-up. BVH (Y-up) is converted on load.
- Robot base frame (URDF): X forward, Y left, Z up. SMPL body frame: Y up, Z forward, X to the body's left.
  The fixed frame change between them is R_c = quaternion (0.5, 0.5, 0.5, 0.5), x->y, y->z, z->x.
- Units: SI. Metres, seconds, radians, kilograms, newtons, newton-metres.
- Time is axis 0 of every per-frame array. Code takes ``dt`` [s]; ``fps`` appears only in file metadata.
- Every velocity comes from :func:`gbc_mj.derivatives.finite_difference` (central differences,
  one-sided at the ends), so no key can be off by a factor of fps.
- Dimension letters in shapes: ``T`` frames, ``J`` human joints, ``B`` robot bodies, ``N`` robot DOFs (actions,
  qpos order without the free joint), ``Q`` = nq, ``V`` = nv, ``F`` feet, ``C`` contact points, ``K`` mapped
  keypoints (mapping-table entries).
- Names carry frames and units: ``pos_w`` (world), ``lin_vel_b`` (body), ``quat_w_root`` (root orientation, body to
  world), ``T_world_pelvis`` (a transform), ``dt`` [s].
- Joint order: the compiled MuJoCo model's qpos order (free joint excluded), saved as ``dof_names`` in every file.
  External data is mapped by name, never by index.
"""
