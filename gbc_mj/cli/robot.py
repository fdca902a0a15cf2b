"""``gbc-mj robot list | info SRC | compile SRC --out DIR | check SRC`` (shared/spec/cli-contract.md).

SRC is a registered robot name, a description file (.urdf / .urdf.xacro / .xacro / .xml) or a robot config
(.toml, whose ``description`` names the file); with ``--config FILE`` alone, SRC may be left out.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from gbc_mj.atomic import atomic_write_text
from gbc_mj.cli import emit
from gbc_mj.cli._robot_args import add_robot_options, robot_options
from gbc_mj.errors import GbcError
from gbc_mj.robot.check import check_robot
from gbc_mj.robot.compile import compile_robot, write_mjcf
from gbc_mj.robot.model import CompiledRobot
from gbc_mj.robot.registry import DEFAULT_ROBOT, get_robot, list_robots, load_robot_config, models_dir, resolve_robot
from gbc_mj.robot.spec import spec_to_toml, unmapped_limbs, unmapped_message


def _add_source_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "src",
        metavar="SRC",
        nargs="?",
        default=None,
        help="built-in robot name, a .urdf / .urdf.xacro / .xacro / .xml file, or a robot .toml "
        "(default: the --config file's description, else the default robot)",
    )
    add_robot_options(p)
    p.add_argument("--keep-visual", action="store_true", help="keep visual geoms (their meshes must exist)")
    p.add_argument("--json", action="store_true", help="print one JSON document on stdout")


def register(subparsers: Any) -> None:
    robot = subparsers.add_parser("robot", help="list, inspect and compile robot models")
    sub = robot.add_subparsers(dest="robot_command", required=True, parser_class=type(robot))
    p_list = sub.add_parser("list", help="built-in robots (name, dof count, source file)")
    p_list.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    p_list.set_defaults(handler=_list)
    p_info = sub.add_parser("info", help="compile SRC and describe it")
    _add_source_args(p_info)
    p_info.add_argument(
        "--write-config",
        default=None,
        metavar="FILE.toml",
        help="write the robot's config (for a bare description: the guessed feet and mapping) to a new "
        "robot TOML to edit and pass as --robot FILE.toml",
    )
    p_info.set_defaults(handler=_info)
    p_comp = sub.add_parser("compile", help="compile SRC and write DIR/<name>.xml")
    _add_source_args(p_comp)
    p_comp.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p_comp.set_defaults(handler=_compile)
    p_check = sub.add_parser(
        "check",
        help="check a robot model: self-contacts (zero and default pose), feet flat on the floor, joint "
        "limits, limbs without mapping rows; exit 0 clean, 3 problems found, 2 broken description",
    )
    _add_source_args(p_check)
    p_check.set_defaults(handler=_check)


def _compiled(args: argparse.Namespace) -> Any:
    spec = resolve_robot(args.src, **robot_options(args))
    return compile_robot(spec, keep_visual=args.keep_visual)


def _list(args: argparse.Namespace) -> int:
    rows = []
    for name in list_robots():
        row: dict[str, Any] = {
            "name": name,
            "dof_count": None,
            "source": None,
            "default": name == DEFAULT_ROBOT,
        }
        try:
            spec = get_robot(name)
            try:
                row["source"] = str(spec.source.relative_to(models_dir().parent))
            except ValueError:
                row["source"] = str(spec.source)
            row["dof_count"] = compile_robot(spec).num_dofs
        except GbcError as exc:
            row["error"] = " ".join(str(exc).split())
        rows.append(row)
    lines = [
        f"{r['name']:<12} {r['dof_count'] if r['dof_count'] is not None else '?':>4} dof  {r['source']}"
        + ("  (default)" if r["default"] else "")
        + (f"  ERROR: {r['error']}" if "error" in r else "")
        for r in rows
    ]
    emit(args, {"robots": rows, "default": DEFAULT_ROBOT}, "\n".join(lines) or "no built-in robots")
    return 0


def _mapping_lines(robot: CompiledRobot) -> list[str]:
    spec = robot.spec
    lines = [f"feet: {', '.join(f'{f.name} = {f.body}' for f in spec.feet) or 'none'}", "mapping:"]
    lines += [f"  {m.human:<12} -> {m.robot}" for m in spec.mapping]
    missing = unmapped_limbs(spec)
    if missing:
        lines.append(f"warning: {unmapped_message(missing)}")
    return lines


def _info(args: argparse.Namespace) -> int:
    robot = _compiled(args)
    info = robot.info_json()
    info["mapping"] = [{"human": m.human, "robot": m.robot} for m in robot.spec.mapping]
    info["unmapped_limbs"] = unmapped_limbs(robot.spec)
    human = (
        f"{info['name']}: {len(info['dof_names'])} dof (nq {info['nq']}, nv {info['nv']}), "
        f"mass {info['mass_kg']:.2f} kg, standing root height {info['standing_root_height_m']:.4f} m, "
        f"feet {', '.join(info['feet']) or 'none'}\nmjcf: {info['mjcf']}\n"
        + "\n".join(
            f"  {n:<32} [{lo:+.3f}, {hi:+.3f}]"
            for n, (lo, hi) in info["joint_limits"].items()
            if lo is not None and hi is not None
        )
        + "\n"
        + "\n".join(_mapping_lines(robot))
    )
    if args.write_config:
        info["config_written"] = str(_write_config(robot.spec, Path(args.write_config)))
        human += f"\nwrote {args.write_config}"
    emit(args, info, human)
    return 0


def _write_config(spec: Any, path: Path) -> Path:
    if path.suffix != ".toml":
        raise _OutError(f"{path}: --write-config must name a .toml file")
    if path.exists():
        raise _OutError(f"{path}: exists; --write-config does not overwrite a config (remove it first)")
    try:
        atomic_write_text(path, spec_to_toml(spec, path.parent.resolve()))
    except OSError as exc:
        raise _OutError(f"{path}: cannot write the config: {exc.strerror}") from None
    load_robot_config(path)  # what was written reads back
    return path


def _check(args: argparse.Namespace) -> int:
    robot = _compiled(args)
    res = check_robot(robot)
    problems = res.problems
    verdict = "clean" if not problems else f"{len(problems)} problem(s)"
    lines = [f"{robot.name} ({robot.spec.source}): {verdict}"]
    lines += [f"  problem: {p}" for p in problems]
    lines += [f"  warning: {w}" for w in res.warnings]
    lines += [
        f"  foot {f.name}: lowest point {round(f.lowest_m * 1000, 1) + 0.0:.1f} mm, touching "
        f"{f.support_fraction:.0%} of the sole"
        for f in res.feet
    ]
    lines += _mapping_lines(robot)
    emit(args, res.to_json(), "\n".join(lines))
    return 3 if problems else 0


def _compile(args: argparse.Namespace) -> int:
    robot = _compiled(args)
    try:
        out = write_mjcf(robot, args.out)
    except OSError as exc:
        raise _OutError(f"{args.out}: cannot write the MJCF: {exc.strerror}") from None
    info = robot.info_json()
    info["mjcf"] = str(out.resolve())
    emit(
        args,
        info,
        f"wrote {out} ({len(info['dof_names'])} dof, standing root height "
        f"{info['standing_root_height_m']:.4f} m)",
    )
    return 0


class _OutError(GbcError):
    """The output folder cannot be written."""
