"""Where a convert run's outputs sit: a clip's report, recording and ``.pkl``, and the dataset's blueprint.

Used by ``gbc-mj view CLIP.report.json`` (a recording on demand, :mod:`gbc_mj.review`). A report names its
clip's outputs by position: ``TITLE.rrd`` and ``TITLE.pkl`` beside ``TITLE.report.json``.
The clip's own recording is used when it exists; else its ``.pkl`` is replayed and recorded (an accepted
clip); else (a rejected clip: no ``.pkl``) the source motion is converted again, with the report's robot and the
default pipeline configuration, and recorded. The source is ``provenance.source``, relative to the convert
run's ``--input``, which the caller passes as ``input_root`` (:func:`gbc_mj.review.record_from_source`).

A clip recording carries no layout: ``convert --rerun`` writes the clips' blueprint once, as ``blueprint.rbl``
in the output folder (beside ``summary.rrd``); :func:`find_blueprint` finds it for a clip
(:func:`gbc_mj.viz.rerun_log.save_clip_blueprint` builds one where there is none).
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any

from gbc_mj.errors import ConfigError, FormatError
from gbc_mj.types import ClipReport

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
    report_path = Path(report_path)
    try:
        return ClipReport.from_json(json.loads(report_path.read_text(encoding="utf-8")))
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise FormatError(f"{report_path}: not a clip report ({exc.__class__.__name__}: {exc})") from None
