"""BVH import options shared by ``motion info``, ``retarget``, ``train`` and ``convert``."""

from __future__ import annotations

import argparse
import dataclasses

from gbc_mj.errors import ConfigError
from gbc_mj.load.bvh import UP_CHOICES, BvhConfig, read_joint_map


def add_bvh_options(p: argparse.ArgumentParser) -> None:
    """``--bvh-up``, ``--bvh-scale`` and ``--bvh-map`` (the rare BVH file whose axes, unit or joints are not
    detected)."""
    g = p.add_argument_group("BVH input (detected by default)")
    g.add_argument(
        "--bvh-up",
        choices=[c for c in UP_CHOICES if c != "auto"],
        default=None,
        help="the BVH file's up axis (default: detected from the motion)",
    )
    g.add_argument(
        "--bvh-scale",
        type=float,
        default=None,
        metavar="METRES_PER_UNIT",
        help="metres per BVH length unit (default: detected from the skeleton's size)",
    )
    g.add_argument(
        "--bvh-map",
        default=None,
        metavar="FILE.toml",
        help='SMPL joint = "source joint" lines that override the detected joint mapping',
    )


def bvh_config(args: argparse.Namespace, base: BvhConfig | None = None) -> BvhConfig:
    """The BVH settings of ``base`` (default: all detected) with the command line's overrides."""
    base = base or BvhConfig()
    changes: dict[str, object] = {}
    if getattr(args, "bvh_up", None) is not None:
        changes["up"] = args.bvh_up  # argparse has checked the choice
    if getattr(args, "bvh_scale", None) is not None:
        if not args.bvh_scale > 0:  # BvhConfig would refuse it too; this names the flag
            raise ConfigError(f"--bvh-scale must be a positive number of metres per unit, got "
                              f"{args.bvh_scale!r}")
        changes["scale"] = args.bvh_scale
    if getattr(args, "bvh_map", None):
        changes["map"] = dict(base.map or {}) | read_joint_map(args.bvh_map)
    return dataclasses.replace(base, **changes)
