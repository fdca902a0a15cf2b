"""``gbc-mj robot list | info SRC | compile SRC --out DIR`` (shared/spec/cli-contract.md)."""

from __future__ import annotations

import argparse
from typing import Any

from gbc_mj.cli._robot_args import add_robot_options, robot_options
from gbc_mj.errors import GbcError


def _add_source_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "src", metavar="SRC", help="built-in robot name, or a .urdf / .urdf.xacro / .xacro / .xml file"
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
    p_info.set_defaults(handler=_info)
    p_comp = sub.add_parser("compile", help="compile SRC and write DIR/<name>.xml")
    _add_source_args(p_comp)
    p_comp.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p_comp.set_defaults(handler=_compile)


def _compiled(args: argparse.Namespace) -> Any:
    from gbc_mj.robots import resolve_robot
    from gbc_mj.sim.compile import compile_robot

    spec = resolve_robot(args.src, **robot_options(args))
    return compile_robot(spec, keep_visual=args.keep_visual)


def _list(args: argparse.Namespace) -> int:
    from gbc_mj.cli import emit
    from gbc_mj.robots import DEFAULT_ROBOT, get_robot, list_robots, models_dir
    from gbc_mj.sim.compile import compile_robot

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


def _info(args: argparse.Namespace) -> int:
    from gbc_mj.cli import emit

    robot = _compiled(args)
    info = robot.info_json()
    human = (
        f"{info['name']}: {len(info['dof_names'])} dof (nq {info['nq']}, nv {info['nv']}), "
        f"mass {info['mass_kg']:.2f} kg, standing root height {info['standing_root_height_m']:.4f} m, "
        f"feet {', '.join(info['feet']) or 'none'}\nmjcf: {info['mjcf']}\n"
        + "\n".join(
            f"  {n:<32} [{lo:+.3f}, {hi:+.3f}]"
            for n, (lo, hi) in info["joint_limits"].items()
            if lo is not None and hi is not None
        )
    )
    emit(args, info, human)
    return 0


def _compile(args: argparse.Namespace) -> int:
    from gbc_mj.cli import emit
    from gbc_mj.sim.compile import write_mjcf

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
