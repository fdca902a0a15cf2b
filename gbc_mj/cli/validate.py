"""``gbc-mj validate PATH --robot R [--json] [--strict]``: the feasibility checks on existing GBC ``.pkl`` files."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from gbc_mj.cli import emit
from gbc_mj.cli._robot_args import add_robot_options, robot_for_file, robot_options
from gbc_mj.errors import GbcError
from gbc_mj.robot.compile import compile_robot
from gbc_mj.robot.registry import DEFAULT_ROBOT, resolve_robot


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("validate", help="run the physical-feasibility checks on GBC .pkl files",
                              description=__doc__)
    p.add_argument("path", metavar="PATH", help="a GBC .pkl file or a folder of them (searched recursively)")
    p.add_argument("--robot", default=None,
                   help="robot name, description file or robot .toml (default: the robot each file names)")
    add_robot_options(p)
    p.add_argument("--json", action="store_true", help='print {"clips": [<report>, ...]} on stdout')
    p.add_argument("--strict", action="store_true", help="exit 3 when any clip is infeasible (rejected or failed)")
    p.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    from gbc_mj.review import validate_gbc_path  # noqa: PLC0415 (torch: not at CLI start-up)

    if args.robot:
        robot = compile_robot(resolve_robot(args.robot, **robot_options(args)))
        reports = validate_gbc_path(args.path, robot)
    else:
        reports = _by_file_robot(args, DEFAULT_ROBOT)
    lines = []
    for r in reports:
        lines.append(f"{r.clip}: {r.verdict}" + ("" if not r.reasons else " - " + "; ".join(r.reasons)))
    counts = {v: sum(r.verdict == v for r in reports) for v in ("accepted", "rejected", "failed")}
    lines.append(f"{len(reports)} clip(s): " + ", ".join(f"{k} {n}" for k, n in counts.items()))
    emit(args, {"clips": [r.to_json() for r in reports]}, "\n".join(lines))
    if args.strict and any(r.verdict != "accepted" for r in reports):
        return 3
    return 0


def _by_file_robot(args: argparse.Namespace, fallback: str) -> list[Any]:
    """Each file validated on the robot it names (``robot`` key); unreadable files become ``failed`` reports.

    A folder with no readable file is judged on ``fallback`` (every report is ``failed`` then).
    """
    from gbc_mj.export.gbc import load_gbc  # noqa: PLC0415 (torch: not at CLI start-up)
    from gbc_mj.review import failed_report, validate_gbc_path  # noqa: PLC0415 (torch)

    path = Path(args.path)
    if path.is_file():
        return validate_gbc_path(path, compile_robot(robot_for_file(args, load_gbc(path).get("robot"), path)))
    files = sorted(p for p in path.rglob("*.pkl") if p.is_file()) if path.is_dir() else []
    named: dict[Path, Any] = {}
    for f in files:
        try:
            named[f] = load_gbc(f).get("robot")
        except GbcError:
            pass  # reported as failed below, by validate_gbc_path
    if not named:  # no such folder, no .pkl files, or none readable: validate_gbc_path says which
        return validate_gbc_path(path, compile_robot(resolve_robot(fallback, **robot_options(args))))
    compiled: dict[str, Any] = {}

    def robot_of(f: Path) -> Any:
        key = str(named[f])
        if key not in compiled:
            compiled[key] = compile_robot(robot_for_file(args, named[f], f))
        return compiled[key]

    first = robot_of(next(iter(named)))  # the robot an unreadable file's failed report names
    out = []
    for f in files:
        robot = robot_of(f) if f in named else first
        try:
            out.extend(validate_gbc_path(f, robot))
        except GbcError as exc:
            out.append(failed_report(f, robot, " ".join(str(exc).split())))
    return out
