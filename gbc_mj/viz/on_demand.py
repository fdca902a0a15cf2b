"""Recordings on demand: ``gbc-mj view CLIP.report.json`` for a clip that ``convert`` did not record.

A report names its clip's outputs by position: ``TITLE.rrd`` and ``TITLE.pkl`` beside ``TITLE.report.json``.
The clip's own recording is used when it exists; else its ``.pkl`` is replayed and recorded (an accepted
clip); else (a rejected clip: no ``.pkl``) the source motion is converted again, with the report's robot and the
default pipeline configuration, and recorded. The source is ``provenance.source``, relative to the convert
run's ``--input``, which the caller passes as ``input_root``.

A clip recording carries no layout: ``convert --rerun`` writes the clips' blueprint once, as ``blueprint.rbl``
in the output folder (beside ``summary.rrd``); :func:`find_blueprint` finds it for a clip
(:func:`gbc_mj.viz.rerun_log.save_clip_blueprint` builds one where there is none).
"""

from __future__ import annotations

import json
import logging
import os
import tempfile
from pathlib import Path
from typing import Any

from gbc_mj.errors import ConfigError, FormatError

_LOG = logging.getLogger(__name__)

REPORT_SUFFIX = ".report.json"
BLUEPRINT_FILE = "blueprint.rbl"  # the clips' layout, once per dataset (defined here: no rerun import)
_DATASET_MARKERS = ("manifest.json", "summary.rrd")  # what a convert output folder holds


def find_blueprint(recording: str | os.PathLike[str]) -> Path | None:
    """The clips' ``blueprint.rbl`` for a recording (or a clip's ``.pkl`` / report): beside it, or in the
    convert output folder it lies in (the nearest folder above it with ``manifest.json`` or ``summary.rrd``);
    None when there is none (never one from an unrelated folder further up)."""
    start = Path(recording).resolve().parent
    for folder in (start, *start.parents):
        candidate = folder / BLUEPRINT_FILE
        if candidate.is_file() and (folder == start or _is_dataset_root(folder)):
            return candidate
        if _is_dataset_root(folder):
            return None
    return None


def _is_dataset_root(folder: Path) -> bool:
    return any((folder / name).is_file() for name in _DATASET_MARKERS)


def clip_files(report_path: str | os.PathLike[str]) -> tuple[Path | None, Path | None]:
    """(the clip's ``.rrd``, its ``.pkl``) beside ``report_path``, each None when absent."""
    report_path = Path(report_path)
    if not report_path.name.endswith(REPORT_SUFFIX):
        raise ConfigError(f"{report_path}: not a TITLE{REPORT_SUFFIX} file")
    base = report_path.with_name(report_path.name.removesuffix(REPORT_SUFFIX))
    rrd, pkl = base.with_name(base.name + ".rrd"), base.with_name(base.name + ".pkl")
    return (rrd if rrd.is_file() else None), (pkl if pkl.is_file() else None)


def read_report(report_path: str | os.PathLike[str]) -> Any:
    """The :class:`gbc_mj.types.ClipReport` in ``report_path``.

    Raises:
        FormatError: the file is not a report.
    """
    from gbc_mj.types import ClipReport

    report_path = Path(report_path)
    try:
        return ClipReport.from_json(json.loads(report_path.read_text(encoding="utf-8")))
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise FormatError(f"{report_path}: not a clip report ({exc.__class__.__name__}: {exc})") from None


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
    from gbc_mj.config import PipelineConfig
    from gbc_mj.io.motion import MotionConfig, load_motion
    from gbc_mj.pipeline import ClipJob, ClipProcessor
    from gbc_mj.viz.overlay import human_overlay, replay_torques
    from gbc_mj.viz.rerun_log import record_clip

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
    record_clip(out, proc.robot, motion, rep, report, human_overlay(proc.robot, motion, rep),
                torques=replay_torques(proc.robot, rep, proc.cfg.checks))
    return {"robot": proc.robot.name, "frames": motion.num_frames, "verdict": report.verdict,
            "reasons": list(report.reasons), "source": str(path)}
