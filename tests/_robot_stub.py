"""A stand-in for a CompiledRobot in unit tests that need only a few of its fields."""

from __future__ import annotations

from types import SimpleNamespace

from gbc_mj.robot.model import Derived


class RobotStub(SimpleNamespace):
    """The given fields plus its own holder of derived data (``robot.derived``), like a CompiledRobot; a class
    of its own so the holder can refer to it weakly, as it does to a real robot."""

    def __init__(self, **fields: object) -> None:
        super().__init__(**fields)
        self.derived = Derived(self)
