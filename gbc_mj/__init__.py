"""gbc_mj: human motion capture -> humanoid joint trajectories in the GBC standard format, validated in MuJoCo.

Conventions (quaternions wxyz, Z up, SI units, time on axis 0) are stated once in :mod:`gbc_mj.conventions`.
"""

from gbc_mj.errors import CheckpointError as CheckpointError
from gbc_mj.errors import CompileError as CompileError
from gbc_mj.errors import ConfigError as ConfigError
from gbc_mj.errors import FormatError as FormatError
from gbc_mj.errors import GbcError as GbcError
from gbc_mj.errors import InvalidMotion as InvalidMotion
from gbc_mj.errors import UnknownRobot as UnknownRobot
from gbc_mj.types import CheckResult as CheckResult
from gbc_mj.types import ClipReport as ClipReport
from gbc_mj.types import HumanMotion as HumanMotion
from gbc_mj.types import ReplayResult as ReplayResult
from gbc_mj.types import RobotMotion as RobotMotion

__version__ = "0.1.0"
