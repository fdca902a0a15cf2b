"""Names fixed by ../shared/spec/cli-contract.md that several tests check."""

# Keys `gbc-mj robot --json` must print.
CONTRACT_INFO_KEYS = frozenset({"name", "mjcf", "nq", "nv", "dof_names", "joint_limits", "velocity_limits",
                                "effort_limits", "feet", "mass_kg", "standing_root_height_m"})
