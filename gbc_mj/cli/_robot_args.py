"""The robot-source options every robot-taking command shares: --package, --xacro-arg, --config."""

from __future__ import annotations

import argparse
from typing import Any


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
    """The keyword arguments of :func:`gbc_mj.robots.resolve_robot` from the parsed options."""
    opts: dict[str, Any] = {}
    if args.package:
        opts["packages"] = dict(args.package)
    if args.xacro_arg:
        opts["xacro_args"] = dict(args.xacro_arg)
    if args.config:
        opts["config"] = args.config
    return opts
