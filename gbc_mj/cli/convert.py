"""``gbc-mj convert``: the main job (dataset -> accepted GBC files, reports, manifest, optional recordings)."""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import logging
import os
from pathlib import Path

import gbc_mj
from gbc_mj.cli import emit
from gbc_mj.cli._motion_args import add_bvh_options, bvh_config
from gbc_mj.cli._robot_args import add_robot_options, robot_options
from gbc_mj.errors import ConfigError, GbcError
from gbc_mj.robot.registry import DEFAULT_ROBOT, resolve_robot
from gbc_mj.types import ClipReport

_LOG = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("convert", help="convert a dataset (default: the built-in samples) for a robot",
                       description=__doc__)
    p.add_argument("--robot", default=None, help="built-in robot name or description file (default: g1)")
    method = p.add_mutually_exclusive_group()
    method.add_argument("--ckpt", default=None, help="PoseTransformer checkpoint (default: the shipped one)")
    method.add_argument("--method", choices=("ik",), default=None, help="use the IK reference retargeter")
    p.add_argument("--refine", action="store_true", help="IK refinement after the network")
    p.add_argument("--polish-steps", type=int, default=None, metavar="N",
                   help="Gauss-Newton steps on the keypoint error after the network (default 1; 0 = bare network)")
    p.add_argument("--input", default=None, help="a motion file or dataset root (default: built-in samples)")
    p.add_argument("--include", action="extend", nargs="+", default=[], metavar="GLOB",
                   help="glob patterns relative to --input, matched recursively (e.g. 'ACCAD/*')")
    p.add_argument("--exclude", action="extend", nargs="+", default=[], metavar="GLOB")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--fps", type=float, default=50.0, help="output frame rate [Hz] (default 50)")
    p.add_argument("--flipped", action="store_true", help="also write TITLE_flipped.pkl (left/right mirror)")
    p.add_argument("--rerun", nargs="?", const="all", default="none", choices=("all", "rejected", "none"),
                   help="TITLE.rrd for all clips (the default when bare), only rejected and failed ones, "
                        "or none; summary.rrd (every clip, linking the recordings) and blueprint.rbl (the "
                        "clips' layout: rerun TITLE.rrd blueprint.rbl) unless none")
    p.add_argument("--export", action="append", default=[], choices=("mjlab", "isaaclab-amp", "csv"),
                   metavar="FORMAT", help="also write each accepted .pkl (and _flipped.pkl) as FORMAT beside "
                                          "it: mjlab, isaaclab-amp or csv (repeatable; see gbc-mj export)")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    p.add_argument("--pipeline-config", default=None, metavar="FILE",
                   help="TOML overriding stage settings ([post], [replay], [checks], [amass], [bvh])")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the manifest as JSON on stdout")
    add_robot_options(p)
    add_bvh_options(p)
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    # The command's own imports here: the pipeline pulls in torch and MuJoCo, which `gbc-mj --help` and the
    # other commands must not pay for.
    from gbc_mj.config import PipelineConfig, load_pipeline_config  # noqa: PLC0415 (torch, via the stage configs)
    from gbc_mj.pipeline import convert_dataset  # noqa: PLC0415 (torch)

    overrides = dict(fps=args.fps, method=args.method or "network", flipped=args.flipped, rerun=args.rerun,
                     refine=args.refine, export=tuple(args.export))
    if args.polish_steps is not None:
        from gbc_mj.retarget.polish import PolishConfig  # noqa: PLC0415 (torch)

        overrides["polish"] = PolishConfig(steps=args.polish_steps)
    cfg = (load_pipeline_config(args.pipeline_config, **overrides) if args.pipeline_config
           else PipelineConfig(**overrides))
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    input_path = Path(args.input) if args.input else builtin_samples_dir()
    if not input_path.exists():
        raise ConfigError(f"{input_path}: --input does not exist")
    out = Path(args.out)
    cfg = dataclasses.replace(cfg, bvh=bvh_config(args, cfg.bvh))
    robot, robot_opts = args.robot or DEFAULT_ROBOT, robot_options(args)
    manifest = convert_dataset(input_path, out, robot=robot, cfg=cfg, ckpt=args.ckpt,
                               include=args.include, exclude=args.exclude, workers=args.workers,
                               robot_options=robot_opts, progress=not args.no_progress)
    if cfg.rerun != "none":
        _summary_recording(out, manifest, robot, robot_opts)
    if input_path.is_file() and manifest["clips"] and manifest["clips"][0]["verdict"] == "failed":
        raise GbcError(_single_file_reason(input_path, manifest["clips"][0]["reasons"]))
    t = manifest["totals"]
    emit(args, manifest,
         f"{t['accepted']} accepted, {t['rejected']} rejected, {t['failed']} failed "
         f"({manifest['resumed_clips']} up to date, skipped); {manifest['converted_frames']} frames "
         f"converted in {manifest['seconds']:.1f} s ({manifest['frames_per_s']} frames/s) -> "
         f"{out / 'manifest.json'}")
    return 0


def _single_file_reason(input_path: Path, reasons: list[str]) -> str:
    """The failed clip's reason naming the file as the user gave it (reports name it relative to --input)."""
    text = reasons[0] if reasons else "the clip failed"
    name = input_path.name + ": "
    return f"{input_path}: {text[len(name):] if text.startswith(name) else text}"


def builtin_samples_dir() -> Path:
    """The built-in procedural sample clips, generated once into the cache (deterministic content).

    The cache folder is keyed by a hash of the generator's source, so a changed generator never serves stale clips.
    """
    from gbc_mj import _sample_planner, samples  # noqa: PLC0415 (SciPy: only when the samples are used)


    h = hashlib.sha256(gbc_mj.__version__.encode())
    for mod in (samples, _sample_planner):
        h.update(Path(mod.__file__).read_bytes())
    cache = Path(os.environ.get("GBC_MJ_CACHE", Path.home() / ".cache" / "gbc_mj"))
    folder = cache / f"samples-{h.hexdigest()[:12]}"
    marker = folder / ".complete"
    if not marker.exists():
        samples.write_samples(folder)
        marker.write_text("ok\n")
    return folder


def _summary_recording(out: Path, manifest: dict, robot_src: str, robot_opts: dict) -> None:
    """``summary.rrd`` (every clip, with its own layout) and ``blueprint.rbl``: the layout of the clip
    recordings, once per dataset (they carry none), in the robot's colours."""
    from gbc_mj.robot.compile import compile_robot  # noqa: PLC0415 (MuJoCo: only for the summary)
    from gbc_mj.viz.rerun_log import (  # noqa: PLC0415 (rerun: only when recording)
        BLUEPRINT_FILE,
        record_dataset_summary,
        save_clip_blueprint,
    )

    reports = [ClipReport.from_json(json.loads((out / e["report"]).read_text())) for e in manifest["clips"]]
    recordings = {}
    for e in manifest["clips"]:
        rrd = Path(e["report"]).with_name(Path(e["report"]).name.removesuffix(".report.json") + ".rrd")
        if (out / rrd).is_file():
            recordings[e["clip"]] = rrd.as_posix()
    record_dataset_summary(out / "summary.rrd", reports, recordings=recordings)
    save_clip_blueprint(out / BLUEPRINT_FILE, compile_robot(resolve_robot(robot_src, **robot_opts)).model)
