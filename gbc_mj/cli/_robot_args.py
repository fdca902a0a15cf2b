"""The robot-source options every robot-taking command shares: --package, --xacro-arg, --config."""

from __future__ import annotations

import argparse
from typing import Any

from gbc_mj.errors import FormatError, UnknownRobot
from gbc_mj.robot.registry import list_robots, resolve_robot
from gbc_mj.robot.spec import DESCRIPTION_SUFFIXES


def _kv(text: str) -> tuple[str, str]:
    key, sep, value = text.partition("=")
    if not sep or not key or not value:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return key, value


def add_robot_options(p: argparse.ArgumentParser) -> None:
    """--package NAME=DIR / --xacro-arg K=V (repeatable) and --config FILE, exactly as the CLI contract."""
    p.add_argument("--package", action="append", type=_kv, default=[], metavar="NAME=DIR",
                   help="resolve package://NAME/ and $(find NAME) to DIR (repeatable)")
    p.add_argument("--xacro-arg", action="append", type=_kv, default=[], metavar="K=V",
                   help="xacro argument (repeatable)")
    p.add_argument("--config", default=None, metavar="FILE",
                   help="robot config (robot.toml schema: mapping table, feet, mirror rules)")


def robot_options(args: argparse.Namespace) -> dict[str, Any]:
    """The keyword arguments of :func:`gbc_mj.robot.registry.resolve_robot` from the parsed options."""
    opts: dict[str, Any] = {}
    if args.package:
        opts["packages"] = dict(args.package)
    if args.xacro_arg:
        opts["xacro_args"] = dict(args.xacro_arg)
    if args.config:
        opts["config"] = args.config
    return opts


def robot_for_file(args: argparse.Namespace, named: Any, where: Any) -> Any:
    """The RobotSpec for a command that reads a GBC file (``validate``, ``view``).

    ``--robot`` when given; else the robot the file names (its ``robot`` key), with ``--config`` and the other
    options applied. A file made for a robot that is not registered gives a one-line error with the ways out.

    Raises:
        FormatError: the file names no robot. UnknownRobot: it names one that is not registered.
    """
    if args.robot:
        return resolve_robot(args.robot, **robot_options(args))
    name = str(named) if isinstance(named, str) else ""
    if not name:
        raise FormatError(
            f"{where}: the file names no robot; pass --robot NAME, a description file or a robot .toml"
        )
    # A name read from a file is only looked up in the registry, never opened as a path.
    pathlike = "/" in name or "\\" in name or name.endswith((*DESCRIPTION_SUFFIXES, ".toml"))
    if pathlike or name not in list_robots():
        raise UnknownRobot(
            f"{where}: made for robot {name!r}, which is not registered (registered: "
            f"{', '.join(list_robots()) or 'none'}); pass --robot with its description (.urdf/.xacro/.xml) "
            "or robot .toml, or add a folder holding <name>/robot.toml to $GBC_MJ_MODELS"
        )
    return resolve_robot(name, **robot_options(args))
