"""The robot: spec and registry, URDF/xacro/MJCF compilation, the CompiledRobot every stage shares, its kinematics."""
