"""``gbc-mj export PATH... --format {mjlab,isaaclab-amp,csv} --out DIR [--joint-order FILE] [--robot R]``.

Converts GBC ``.pkl`` files (or folders of them, searched recursively) into the motion files that trackers
load directly: the mjlab / BeyondMimic npz, IsaacLab's humanoid-AMP npz, or the retargeted-LAFAN1 CSV
layout. Body poses come from ``mj_kinematics`` on the robot's compiled MuJoCo model (see
``gbc_mj.export.formats``). A folder's files keep their relative sub-folders under DIR. Without ``--robot`` each
file's own robot is used.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from gbc_mj.cli import emit
from gbc_mj.cli._robot_args import add_robot_options, robot_options
from gbc_mj.errors import ConfigError, FormatError, GbcError
from gbc_mj.export.formats import FORMATS, SUFFIXES, export_motion, joint_permutation, read_joint_order
from gbc_mj.robot.compile import compile_robot
from gbc_mj.robot.registry import resolve_robot


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="export GBC .pkl files for mjlab, IsaacLab AMP or as CSV",
                       description=__doc__)
    p.add_argument("paths", nargs="+", metavar="PATH", help="GBC .pkl files or folders of them")
    p.add_argument("--format", required=True, choices=FORMATS, help="output format")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--joint-order", default=None, metavar="FILE",
                   help="joint names, one a line: the output's joint column order (default: the robot's)")
    p.add_argument("--robot", default=None,
                   help="robot name or description file (default: the robot named in each .pkl)")
    p.add_argument("--json", action="store_true", help="print the written files as JSON")
    add_robot_options(p)
    p.set_defaults(handler=run)


def gbc_inputs(paths: list[str]) -> list[tuple[Path, Path]]:
    """(file, path relative to the output folder) of every ``.pkl`` named or found under a named folder.

    Raises:
        ConfigError: a path does not exist, or a folder holds no ``.pkl``.
    """
    out: list[tuple[Path, Path]] = []
    for raw in paths:
        p = Path(raw)
        if p.is_file():
            out.append((p, Path(p.name)))
        elif p.is_dir():
            found = sorted(f for f in p.rglob("*.pkl") if f.is_file())
            if not found:
                raise ConfigError(f"{p}: no .pkl files in this folder")
            out.extend((f, f.relative_to(p)) for f in found)
        else:
            raise ConfigError(f"{p}: no such file or folder")
    return out


def run(args: argparse.Namespace) -> int:
    from gbc_mj.export.gbc import gbc_to_motion, load_gbc  # noqa: PLC0415 (torch: not at CLI start-up)

    order = read_joint_order(args.joint_order) if args.joint_order else None
    inputs = gbc_inputs(args.paths)
    out_dir = Path(args.out)
    robots: dict[str, Any] = {}
    written: list[dict[str, Any]] = []
    for src, rel in inputs:
        data = load_gbc(src)
        name = args.robot or data.get("robot")
        if not name:
            raise FormatError(f"{src}: the file names no robot; pass --robot NAME")
        robot = robots.get(str(name))
        if robot is None:
            robot = robots[str(name)] = compile_robot(resolve_robot(str(name), **robot_options(args)))
        dest = out_dir / rel.parent / (rel.stem + SUFFIXES[args.format])
        if order is not None:
            joint_permutation(robot.dof_names, order, source=f"{args.joint_order} (robot {robot.name!r})")
        try:
            motion = gbc_to_motion(data, robot)
            export_motion(robot, motion, dest, args.format, source=src.as_posix(), joint_order=order)
        except GbcError as exc:  # name the file (the motion's own messages name its title)
            raise type(exc)(f"{src}: {exc}") from None
        written.append({"input": str(src), "output": str(dest), "format": args.format, "robot": robot.name,
                        "frames": motion.num_frames})
    emit(args, {"exports": written},
         "\n".join(f"{w['input']} -> {w['output']}" for w in written) + f"\n{len(written)} file(s) exported")
    return 0
