"""``gbc-mj train`` and ``gbc-mj retarget`` (shared/spec/cli-contract.md)."""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

from gbc_mj.atomic import atomic_write_with
from gbc_mj.cli import emit
from gbc_mj.cli._motion_args import add_bvh_options, bvh_config
from gbc_mj.cli._robot_args import add_robot_options, robot_options
from gbc_mj.errors import ConfigError, GbcError, InvalidMotion
from gbc_mj.human.body_model import load_body_model
from gbc_mj.load.motion import discover_motions, load_motion
from gbc_mj.retarget import DEFAULT_EPOCHS
from gbc_mj.robot.compile import compile_robot
from gbc_mj.robot.registry import DEFAULT_ROBOT, resolve_robot

_LOG = logging.getLogger("gbc_mj.cli.train")


def _robot_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", default=None,
                   help="robot name, description file (.urdf/.xacro/.xml) or robot .toml (default: g1)")
    add_robot_options(p)


def register(sub: Any) -> None:
    p = sub.add_parser("train", help="train the pose->action network for a robot on motion clips")
    _robot_args(p)
    p.add_argument("--motions", nargs="+", required=True, metavar="PATH",
                   help="motion files (.npz AMASS layout, .bvh) or folders searched recursively")
    p.add_argument("--out", required=True, metavar="CKPT", help="checkpoint file to write")
    p.add_argument("--epochs", type=int, default=None,
                   help=f"training epochs (default {DEFAULT_EPOCHS}; with --max-seconds and no --epochs, "
                        "the time budget alone decides)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--fps", type=float, default=50.0, help="rate the clips are resampled to [Hz] (default 50)")
    p.add_argument("--max-seconds", type=float, default=None, metavar="S",
                   help="time budget [s] for the whole run: without --epochs, training runs until it is spent and "
                        "the learning-rate schedule spans it; with --epochs, whichever ends first")
    p.add_argument("--distill-weight", type=float, default=0.0, metavar="W",
                   help="weight [m^2/rad^2] of an MSE to IK-reference labels of every training pose (0 = off; "
                        "the labels cost about 1.5 ms a pose)")
    p.add_argument("--body-model", default=None, metavar="FILE",
                   help="SMPL+H model file (.npz/.pkl, user-supplied): fit its betas to the robot too")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    add_bvh_options(p)
    p.set_defaults(handler=run_train)

    r = sub.add_parser("retarget", help="retarget one clip to robot joint angles (no post-processing)")
    _robot_args(r)
    how = r.add_mutually_exclusive_group()
    how.add_argument("--ckpt", default=None, metavar="CKPT", help="network checkpoint (default: the shipped one)")
    how.add_argument("--method", choices=("ik", "network"), default=None, help="'ik' = the IK reference")
    r.add_argument("--refine", action="store_true", help="IK refinement after the network")
    r.add_argument("--polish-steps", type=int, default=None, metavar="N",
                   help="Gauss-Newton steps on the keypoint error after the network (default 1; 0 = bare network)")
    r.add_argument("src", metavar="SRC", help="motion file (.npz AMASS layout or .bvh)")
    r.add_argument("--out", required=True, metavar="FILE.npz", help="output npz")
    r.add_argument("--fps", type=float, default=50.0, help="output frame rate [Hz] (default 50)")
    r.add_argument("--body-model", default=None, metavar="FILE", help="SMPL+H model file to fit betas with")
    r.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    add_bvh_options(r)
    r.set_defaults(handler=run_retarget)


def _robot(args: argparse.Namespace) -> Any:
    return compile_robot(resolve_robot(args.robot or DEFAULT_ROBOT, **robot_options(args)))


def _body_model(args: argparse.Namespace) -> Any:
    if not getattr(args, "body_model", None):
        return None
    return load_body_model(args.body_model)


def _motion_files(paths: list[str]) -> list[Path]:
    files: list[Path] = []
    for p in paths:
        disc = discover_motions(p)
        for e in disc.entries:
            files.append(Path(getattr(e, "path", e)))
    if not files:
        raise InvalidMotion(f"{' '.join(paths)}: no motion files (.npz with 'poses', .bvh) found")
    return files


def run_train(args: argparse.Namespace) -> Any:
    from gbc_mj.retarget.checkpoint import save_checkpoint  # noqa: PLC0415 (torch: not at CLI start-up)
    from gbc_mj.retarget.train import TrainConfig, train_network  # noqa: PLC0415 (torch)

    t0 = time.perf_counter()
    robot = _robot(args)
    clips, names = [], []
    for f in _motion_files(args.motions):
        try:
            clips.append(load_motion(f, target_fps=args.fps, cfg=bvh_config(args)))
            names.append(str(f))
        except GbcError as exc:
            _LOG.warning("skipping %s: %s", f, exc)
    if not clips:
        raise InvalidMotion(f"{' '.join(args.motions)}: no motion has usable frames")
    if args.distill_weight < 0:
        raise ConfigError(f"train: --distill-weight must be >= 0 (got {args.distill_weight})")
    kw: dict[str, Any] = {"seed": args.seed, "progress": not args.no_progress, "max_seconds": args.max_seconds,
                          "distill_weight": args.distill_weight}
    if args.epochs is not None:
        kw["epochs"] = args.epochs
    elif args.max_seconds is not None:
        kw["epochs"] = None  # the budget alone decides
    res = train_network(robot, clips, TrainConfig(**kw), clip_names=names, body_model=_body_model(args))
    save_checkpoint(args.out, res.net, res.meta)
    out = {"train_clips": res.train_clips, "val_clips": res.val_clips,
           "val_keypoint_error_cm": res.val_keypoint_error_cm, "seconds": round(time.perf_counter() - t0, 3),
           "checkpoint": str(args.out), "robot": robot.name, "epochs": res.meta["train"]["epochs"],
           "stopped_by": res.meta["train"]["stopped_by"],
           "train_poses": res.meta["train"]["train_poses"]}
    kp = res.val_keypoint_error_cm
    emit(args, out, f"trained {robot.name} on {res.train_clips} clips ({res.val_clips} held out): validation "
                    f"keypoint error mean {kp['mean']:.2f} cm, p95 {kp['p95']:.2f} cm -> {args.out}")
    return 0


def run_retarget(args: argparse.Namespace) -> Any:
    from gbc_mj.retarget.api import keypoint_error_stats, retarget  # noqa: PLC0415 (torch: not at CLI start-up)
    from gbc_mj.retarget.polish import PolishConfig  # noqa: PLC0415 (torch)

    if not str(args.out).endswith(".npz"):
        raise ConfigError(f"{args.out}: --out must be a .npz file")
    robot = _robot(args)
    motion = load_motion(args.src, target_fps=args.fps, cfg=bvh_config(args))
    method = args.method or "network"
    t = time.perf_counter()
    polish_cfg = PolishConfig() if args.polish_steps is None else PolishConfig(steps=args.polish_steps)
    rm = retarget(robot, motion, method=method, ckpt=args.ckpt, refine=args.refine, body_model=_body_model(args),
                  polish_cfg=polish_cfg)
    seconds = time.perf_counter() - t
    stats = keypoint_error_stats(rm.keypoint_error_m)
    lim = np.asarray(robot.joint_limits)
    violations = int(((rm.joint_pos < lim[:, 0] - 1e-9) | (rm.joint_pos > lim[:, 1] + 1e-9)).sum())

    def write(fh: Any) -> None:
        np.savez(fh, joint_pos=rm.joint_pos, joint_pos_raw=rm.joint_pos_raw, root_pos_w=rm.root_pos_w,
                 root_quat_w=rm.root_quat_w, human_pose_aa=rm.human_pose_aa, keypoint_error_m=rm.keypoint_error_m,
                 dof_names=np.array(rm.dof_names), fps=np.array(rm.fps), robot=np.array(robot.name))

    atomic_write_with(args.out, write)
    out = {"robot": robot.name, "method": rm.meta.get("retarget_method", method),
           "polish_steps": rm.meta.get("polish_steps", 0), "frames": rm.num_frames,
           "fps": rm.fps, "keypoint_error_cm": stats, "frames_per_s": round(rm.num_frames / max(seconds, 1e-9), 1),
           "seconds": round(seconds, 4), "limit_violations": violations, "out": str(args.out)}
    emit(args, out, f"{args.src} -> {args.out}: {rm.num_frames} frames, keypoint error mean {stats['mean']:.2f} cm "
                    f"({out['frames_per_s']} frames/s)")
    return 0
