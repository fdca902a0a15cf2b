"""Load stage: AMASS-layout .npz and BVH files -> HumanMotion (SMPL joint layout, Z-up, metres, resampled)."""
