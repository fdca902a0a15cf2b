"""``gbc-mj validate PATH --robot R [--json] [--strict]``: the feasibility checks on existing GBC ``.pkl`` files."""

from __future__ import annotations

import argparse
from typing import Any

from gbc_mj.cli import emit
from gbc_mj.cli._robot_args import add_robot_options, robot_options


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("validate", help="run the physical-feasibility checks on GBC .pkl files",
                              description=__doc__)
    p.add_argument("path", metavar="PATH", help="a GBC .pkl file or a folder of them (searched recursively)")
    p.add_argument("--robot", default=None, help="built-in robot name or description file (default: g1)")
    add_robot_options(p)
    p.add_argument("--json", action="store_true", help='print {"clips": [<report>, ...]} on stdout')
    p.add_argument("--strict", action="store_true", help="exit 3 when any clip is infeasible (rejected or failed)")
    p.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    from gbc_mj.robots import DEFAULT_ROBOT, resolve_robot
    from gbc_mj.sim.compile import compile_robot
    from gbc_mj.validate.report import validate_gbc_path

    robot = compile_robot(resolve_robot(args.robot or DEFAULT_ROBOT, **robot_options(args)))
    reports = validate_gbc_path(args.path, robot)
    lines = []
    for r in reports:
        lines.append(f"{r.clip}: {r.verdict}" + ("" if not r.reasons else " - " + "; ".join(r.reasons)))
    counts = {v: sum(r.verdict == v for r in reports) for v in ("accepted", "rejected", "failed")}
    lines.append(f"{len(reports)} clip(s): " + ", ".join(f"{k} {n}" for k, n in counts.items()))
    emit(args, {"clips": [r.to_json() for r in reports]}, "\n".join(lines))
    if args.strict and any(r.verdict != "accepted" for r in reports):
        return 3
    return 0
