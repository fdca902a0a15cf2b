"""Human side: skeleton definition, optional user-supplied SMPL+H model file, forward kinematics."""
