"""One exception hierarchy. Raised at public boundaries; the CLI maps GbcError to exit 2.

Messages name the file (when there is one) and what would have been valid. An infeasible clip is never an
exception: it is a ClipReport with verdict "rejected".
"""

from __future__ import annotations


class GbcError(Exception):
    """Base class of every error gbc_mj raises on purpose (bad input, bad usage)."""


class InvalidMotion(GbcError):
    """A motion file or container is malformed: missing keys, wrong shapes, non-finite values, bad fps."""


class UnknownRobot(GbcError):
    """A robot name is not in the registry (the message lists the available names)."""


class CompileError(GbcError):
    """A robot description (URDF/xacro/MJCF) or robot config could not be compiled."""


class FormatError(GbcError):
    """A file in the GBC format (or a report, or a checkpoint) does not follow its schema."""


class ConfigError(GbcError):
    """A configuration value is out of range or names something that does not exist."""


class CheckpointError(FormatError):
    """A checkpoint is corrupt, or was trained for a different robot."""


class OutputInUse(GbcError):
    """An output folder is held by another live run (the message names its pid)."""
