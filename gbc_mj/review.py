"""Review of outputs after a run: existing GBC files judged again, recordings rebuilt on demand.

The glue of ``gbc-mj validate`` and ``gbc-mj view``: it reads a GBC file (export), replays it (sim) and runs the
checks; or converts a report's source motion again (the pipeline) and records it (viz). It sits above the
pipeline, so no stage imports it.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import tempfile
import time
from pathlib import Path
from typing import Any

from gbc_mj.config import PipelineConfig
from gbc_mj.errors import ConfigError, FormatError, GbcError
from gbc_mj.export.gbc import gbc_to_motion, load_gbc
from gbc_mj.load.motion import MotionConfig, load_motion
from gbc_mj.pipeline import ClipJob, ClipProcessor
from gbc_mj.robot.model import CompiledRobot
from gbc_mj.sim.replay import ReplayConfig, replay
from gbc_mj.types import ClipReport
from gbc_mj.validate.checks import CheckConfig
from gbc_mj.validate.report import evaluate_clip
from gbc_mj.viz.files import read_report
from gbc_mj.viz.overlay import human_overlay, replay_torques

_LOG = logging.getLogger(__name__)


# ------------------------------------------------------------------------------------------- existing GBC files
def validate_gbc_file(path: str | os.PathLike[str], robot: CompiledRobot, cfg: CheckConfig | None = None,
                      replay_cfg: ReplayConfig | None = None) -> ClipReport:
    """Validate one existing GBC ``.pkl`` against a robot (the file is judged as it is: grounding off).

    Raises:
        FormatError: the file is not valid GBC data for this robot (missing keys, NaN, wrong shapes, dof names
            that do not match the robot), naming the file and the reason.
    """
    return evaluate_gbc_file(path, robot, cfg, replay_cfg)[2]


def evaluate_gbc_file(path: str | os.PathLike[str], robot: CompiledRobot, cfg: CheckConfig | None = None,
                      replay_cfg: ReplayConfig | None = None, *, data: dict[str, Any] | None = None,
                      ) -> tuple[Any, Any, ClipReport]:
    """Replay and judge an existing GBC file: (motion, replay, report). ``data`` = the already loaded dict.

    The one judgement of existing files, shared by ``gbc-mj validate`` and ``gbc-mj view`` so both always agree.
    """
    path = Path(path)
    t0 = time.perf_counter()
    d = load_gbc(path) if data is None else data
    try:
        motion = gbc_to_motion(d, robot)
    except FormatError as exc:
        raise FormatError(f"{path}: {exc}") from None
    except GbcError as exc:  # InvalidMotion from the container checks
        raise FormatError(f"{path}: {exc}") from None
    if motion.foot_contact is not None and motion.foot_contact.shape[1] != len(robot.foot_site_ids):
        raise FormatError(f"{path}: foot_contact has {motion.foot_contact.shape[1]} feet, robot {robot.name!r} has "
                          f"{len(robot.foot_site_ids)} ({list(robot.foot_names)})")
    t1 = time.perf_counter()
    rcfg = replay_cfg or ReplayConfig(grounding=False)
    rep = replay(robot, motion, rcfg)
    t2 = time.perf_counter()
    report = evaluate_clip(robot, motion, rep, cfg, retarget_method=None,
                           timings={"load": t1 - t0, "replay": t2 - t1})
    prov = dict(report.provenance)
    prov["file"] = str(path)
    if not motion.title:
        motion = motion.replace(title=path.stem)
    motion = motion.replace(foot_names=robot.foot_names, foot_contact_sim=rep.foot_contact_sim)
    return motion, rep, dataclasses.replace(report, clip=report.clip or motion.title, provenance=prov)


def failed_report(path: Path, robot: CompiledRobot, reason: str) -> ClipReport:
    """The ``failed`` record of a file that could not be processed."""
    return ClipReport(clip=path.stem, verdict="failed", reasons=(reason,), frames=0, fps=0.0, robot=str(robot.name),
                      provenance={"file": str(path)})


def validate_gbc_path(path: str | os.PathLike[str], robot: CompiledRobot,
                      cfg: CheckConfig | None = None) -> list[ClipReport]:
    """Validate a GBC ``.pkl`` or every ``.pkl`` under a folder (sorted).

    A single file that cannot be read raises :class:`FormatError`; in a folder each such file becomes a report
    with verdict ``failed`` and the reason.

    Raises:
        FormatError: ``path`` does not exist, a single file is invalid, or a folder has no ``.pkl`` files.
    """
    path = Path(path)
    if path.is_file():
        return [validate_gbc_file(path, robot, cfg)]
    if not path.is_dir():
        raise FormatError(f"{path}: no such file or folder (expected a GBC .pkl or a folder of them)")
    files = sorted(p for p in path.rglob("*.pkl") if p.is_file())
    if not files:
        raise FormatError(f"{path}: no .pkl files in this folder")
    out = []
    for f in files:
        try:
            out.append(validate_gbc_file(f, robot, cfg))
        except GbcError as exc:
            _LOG.warning("%s: %s", f, exc)
            out.append(failed_report(f, robot, " ".join(str(exc).split())))
    return out


# ------------------------------------------------------------------------------------ recordings on demand
def record_from_source(report_path: str | os.PathLike[str], out: str | os.PathLike[str], *,
                       input_root: str | os.PathLike[str] | None, robot_src: str | None = None,
                       robot_options: dict[str, Any] | None = None) -> dict[str, Any]:
    """Convert the report's source motion again (no files but ``out``) and record it at ``out``.

    Args:
        report_path: the clip's ``TITLE.report.json``.
        out: the ``.rrd`` to write.
        input_root: the convert run's ``--input`` (the report's ``provenance.source`` is relative to it).
        robot_src: the robot (default: the report's).

    Returns:
        robot, frames, verdict and reasons of the new conversion, and ``source``.

    Raises:
        ConfigError: no ``input_root``, or the source is not under it; FormatError: not a report.
    """
    from gbc_mj.viz.rerun_log import record_clip  # noqa: PLC0415 (rerun is imported only to record)

    report_path = Path(report_path)
    old = read_report(report_path)
    source = str(old.provenance.get("source") or "")
    if old.verdict == "failed":
        raise ConfigError(f"{report_path}: the clip failed ({'; '.join(old.reasons)}); "
                          "there is no motion to record")
    if not source:
        raise FormatError(f"{report_path}: the report names no provenance.source")
    if input_root is None:
        raise ConfigError(f"{report_path}: the clip has no recording and no .pkl; pass --input DIR (the "
                          f"convert run's --input) to convert its source {source!r} again")
    path = Path(input_root) / source
    if not path.is_file():
        raise ConfigError(f"{report_path}: its source {path} does not exist (is --input the convert run's?)")
    cfg = PipelineConfig()
    recorded = (old.provenance.get("fingerprint") or {}).get("config")
    if recorded and recorded != cfg.hash():
        _LOG.warning("%s: converted with a non-default configuration (%s); the recording uses the defaults",
                     report_path, recorded)
    rel = Path(source).parent.as_posix()
    job = ClipJob(path=path, rel_dir="" if rel == "." else rel, title=path.stem)
    with tempfile.TemporaryDirectory(prefix="gbc_mj_view_") as tmp:
        proc = ClipProcessor(robot_src or old.robot, cfg, out_dir=tmp, robot_options=robot_options)
        human = load_motion(path, target_fps=cfg.fps, cfg=MotionConfig(amass=cfg.amass, bvh=cfg.bvh))
        motion, report, rep = proc.process(human, job, {}, {"source": source})
    record_clip(out, proc.robot, motion, rep, report, human_pos_w=human_overlay(proc.robot, motion, rep),
                torques=replay_torques(proc.robot, rep, proc.cfg.checks))
    return {"robot": proc.robot.name, "frames": motion.num_frames, "verdict": report.verdict,
            "reasons": list(report.reasons), "source": str(path)}
