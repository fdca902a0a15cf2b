"""``gbc-mj motion info SRC [--json]`` and ``gbc-mj motion sample --out DIR [--json]``."""

from __future__ import annotations

import argparse
from typing import Any

from gbc_mj.cli import emit
from gbc_mj.cli._motion_args import add_bvh_options, bvh_config
from gbc_mj.load.motion import motion_info


def _info(args: argparse.Namespace) -> int:
    info = motion_info(args.src, cfg=bvh_config(args))
    human = (f"{args.src}: {info['format']}, {info['frames']} frames at {info['fps']:g} Hz "
             f"({info['duration_s']:.2f} s), pose dims {info['pose_dims']}, gender {info['gender']}\n"
             f"  skeleton {info['skeleton']}, up {info['up_axis']}, facing {info['forward_axis']}, "
             f"{info['unit_scale_m']:.6g} m per unit, height {info['height_m']:.2f} m, floor at "
             f"{info['floor_offset_m']:+.3f} m\n  mapping: "
             + ", ".join(f"{k}={v}" for k, v in info["mapping"].items()))
    if info["warnings"]:
        human += "\n  warnings: " + "; ".join(info["warnings"])
    other = [q for q in info["problems"] if q not in info["warnings"]]
    if other:
        human += "\n  problems: " + "; ".join(other)
    emit(args, info, human)
    return 0


def _sample(args: argparse.Namespace) -> int:
    from gbc_mj.samples import write_samples  # noqa: PLC0415 (scipy.ndimage: ~80 ms at CLI start-up)

    paths = write_samples(args.out)
    result: dict[str, Any] = {"out": str(args.out), "files": [str(p) for p in paths], "count": len(paths)}
    emit(args, result, f"wrote {len(paths)} sample clips to {args.out}")
    return 0


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("motion", help="inspect motion files, write the built-in sample clips")
    sub = p.add_subparsers(dest="motion_command", required=True)
    info = sub.add_parser("info", help="summary of an AMASS-layout .npz or a .bvh file")
    info.add_argument("src", help="motion file (.npz AMASS layout or .bvh)")
    info.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    add_bvh_options(info)
    info.set_defaults(handler=_info)
    sample = sub.add_parser("sample", help="write the built-in procedural sample clips (AMASS layout)")
    sample.add_argument("--out", required=True, help="output folder")
    sample.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    sample.set_defaults(handler=_sample)
