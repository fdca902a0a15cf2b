"""``gbc-mj view PATH [--robot R] [--save OUT.rrd]``: open or save a Rerun recording of a GBC file or .rrd.

A GBC ``.pkl`` is replayed in MuJoCo on its robot, checked, and recorded (robot, human skeleton, contacts,
penetrations, timelines, verdict). An ``.rrd`` is opened as it is. A ``TITLE.report.json`` opens the clip's
``TITLE.rrd`` beside it, else records its ``TITLE.pkl``, else (a rejected clip, not recorded by ``convert
--rerun rejected|none``) converts its source again from ``--input`` (gbc_mj.viz.files).

A clip recording holds no layout; the clips' blueprint is the dataset's ``blueprint.rbl`` (written by
``convert --rerun`` beside ``summary.rrd``, found beside the recording or in the output folder it lies in),
else one built for the clip's robot (``--robot``, the robot its ``.pkl`` or report names, else neutral
colours). A recording with a blueprint of its own (``summary.rrd``) opens as it is. With ``--save`` nothing
is opened (headless use): the recording is written to OUT (an ``.rrd`` input is copied there) and the
blueprint, unless one is found for OUT, to ``blueprint.rbl`` beside it (open both: ``rerun OUT.rrd
blueprint.rbl``). Without ``--save`` the recording goes to a temporary file and the Rerun viewer (the
``rerun`` executable of rerun-sdk) is spawned on it and the blueprint; without a display (no DISPLAY /
WAYLAND_DISPLAY on Linux), or when the viewer exits with an error at once, the command exits 2 and says to
use ``--save``.
"""

from __future__ import annotations

import argparse
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from gbc_mj.cli import emit
from gbc_mj.cli._robot_args import add_robot_options, robot_for_file, robot_options
from gbc_mj.errors import ConfigError, GbcError
from gbc_mj.robot.compile import compile_robot
from gbc_mj.viz.files import BLUEPRINT_FILE, REPORT_SUFFIX, clip_files, find_blueprint, read_report

_RRD_MAGIC = b"RRF"  # every .rrd starts with "RRF2" (rerun 0.x file header)
_LOG = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("view", help="open or save a Rerun recording of a GBC .pkl or an .rrd",
                       description=__doc__)
    p.add_argument("path", metavar="PATH",
                   help="a GBC .pkl file, a Rerun .rrd recording or a TITLE.report.json")
    p.add_argument("--input", default=None, metavar="DIR",
                   help="for a .report.json whose clip has neither .rrd nor .pkl: the convert run's --input")
    p.add_argument("--robot", default=None,
                   help="robot name or description file (default: the robot named in the .pkl)")
    p.add_argument("--save", default=None, metavar="OUT.rrd",
                   help="write the recording here; never open a viewer")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    add_robot_options(p)
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    src = Path(args.path)
    if not src.is_file():
        raise ConfigError(f"{src}: no such file (expected a GBC .pkl or a Rerun .rrd)")
    save = Path(args.save) if args.save else None
    if save is not None and save.suffix != ".rrd":
        raise ConfigError(f"--save {save}: the output must end in .rrd")
    if save is None:
        check_display(src)  # before the recording is built: fail fast, with the way out
    t0 = time.perf_counter()
    report = None
    model = None  # the robot, when this command compiled it (for the blueprint's colours)
    if src.name.endswith(".report.json"):  # the clip's recording, else its .pkl, else its source again
        report = src
        rrd, pkl = clip_files(src)
        src = rrd or pkl or src
    if report is not None and src == report:
        from gbc_mj.review import record_from_source  # noqa: PLC0415 (torch: not at CLI start-up)

        out = save if save is not None else Path(tempfile.mkdtemp(prefix="gbc_mj_view_")) / f"{src.stem}.rrd"
        built = record_from_source(src, out, input_root=args.input, robot_src=args.robot,
                                   robot_options=robot_options(args))
        result: dict[str, Any] = {"input": str(src), "kind": "source", "output": str(out), **built}
    elif _is_rrd(src):
        out = src
        if save is not None:
            save.parent.mkdir(parents=True, exist_ok=True)
            if save.resolve() != src.resolve():
                shutil.copyfile(src, save)
            out = save
        result = {"input": str(src), "kind": "rrd", "output": str(out)}
    else:
        out = save if save is not None else Path(tempfile.mkdtemp(prefix="gbc_mj_view_")) / f"{src.stem}.rrd"
        info, model = record_gbc(src, out, args)
        result = {"input": str(src), "kind": "gbc", "output": str(out), **info}
    layout = clip_layout(out, src, save, args, model)
    result["blueprint"] = None if layout is None else str(layout)
    result["seconds"] = round(time.perf_counter() - t0, 3)
    if save is None:
        result["viewer_pid"] = spawn_viewer(out, layout)
    emit(args, result, f"recording: {out}" + ("" if layout is None else f", layout: {layout}")
         + ("" if save is not None else " (viewer started)"))
    return 0


def clip_layout(out: Path, src: Path, save: Path | None, args: argparse.Namespace,
                model: Any = None) -> Path | None:
    """The blueprint to open the recording ``out`` (made from ``src``) with; None when ``out`` has its own.

    The dataset's ``blueprint.rbl`` found for ``out`` or ``src`` (``gbc_mj.viz.files.find_blueprint``),
    else one built for ``model`` (else the robot of ``--robot`` or of the clip's report, else in neutral
    colours). With ``--save`` it ends up beside OUT (copied or built there) unless one is found for OUT
    already; without, a found one is used where it is and a built one goes to a temporary folder.
    """
    from gbc_mj.viz.rerun_log import has_blueprint, save_clip_blueprint  # noqa: PLC0415 (rerun: only here)

    if has_blueprint(out):  # out is always an .rrd: OUT, a temporary one, or the .rrd input
        return None
    found = find_blueprint(out)
    if found is not None:
        return found
    found = find_blueprint(src)
    if found is not None and save is None:
        return found
    folder = save.parent if save is not None else Path(tempfile.mkdtemp(prefix="gbc_mj_view_"))
    dest = folder / BLUEPRINT_FILE
    if found is not None:
        shutil.copyfile(found, dest)
        return dest
    return save_clip_blueprint(dest, model if model is not None else _robot_model(src, args))


def _robot_model(src: Path, args: argparse.Namespace) -> Any:
    """The MjModel of ``--robot``, else of the robot the clip's report names (``TITLE.report.json`` for
    ``TITLE.rrd``); None (neutral blueprint colours) when there is neither or it cannot be compiled."""
    report = src if src.name.endswith(REPORT_SUFFIX) else src.with_name(src.stem + REPORT_SUFFIX)
    if not args.robot and not report.is_file():
        return None
    try:
        # robot_for_file: --robot when given (the report is then not read), else the robot the report names
        return compile_robot(robot_for_file(args, None if args.robot else read_report(report).robot,
                                            report)).model
    except (GbcError, OSError, ValueError) as exc:
        _LOG.warning("%s: blueprint in neutral colours (robot not available: %s)", src, exc)
        return None


def _is_rrd(path: Path) -> bool:
    if path.suffix == ".rrd":
        return True
    with open(path, "rb") as fh:
        return fh.read(3) == _RRD_MAGIC


VIEWER_GRACE_S = 1.0  # a viewer that cannot open a window exits within this [s]; a working one keeps running


def check_display(src: Path) -> None:
    """Raise when this machine has no display for the viewer (Linux/BSD: neither DISPLAY nor WAYLAND_DISPLAY).

    Raises:
        GbcError: naming ``src`` and pointing at ``--save``.
    """
    if sys.platform.startswith(("linux", "freebsd", "openbsd", "netbsd")) and not (
            os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise GbcError(f"{src}: no display to open the Rerun viewer on (DISPLAY and WAYLAND_DISPLAY are "
                       "unset); write the recording with --save OUT.rrd and open it where there is a display")


def spawn_viewer(path: Path, blueprint: Path | None = None) -> int:
    """Start the Rerun viewer on ``path`` (and the ``blueprint`` file) in the background; returns its pid.

    Raises:
        GbcError: the viewer cannot start, or exits with an error within ``VIEWER_GRACE_S`` [s].
    """
    exe = shutil.which("rerun")
    files = [str(path)] + ([] if blueprint is None else [str(blueprint)])
    cmd = [exe, *files] if exe else [sys.executable, "-m", "rerun", *files]
    try:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL)  # noqa: S603 (a fixed program + a path)
    except OSError as exc:
        raise GbcError(f"cannot start the Rerun viewer ({cmd[0]}): {exc}; "
                       "use --save OUT.rrd instead") from None
    try:
        code = proc.wait(timeout=VIEWER_GRACE_S)
    except subprocess.TimeoutExpired:
        return proc.pid  # still running: the viewer is up
    if code != 0:
        raise GbcError(f"{path}: the Rerun viewer ({cmd[0]}) exited with status {code} (no usable display?); "
                       "use --save OUT.rrd to write the recording instead")
    return proc.pid


def record_gbc(src: Path, out: Path, args: argparse.Namespace) -> tuple[dict[str, Any], Any]:
    """Load a GBC file, replay and check it on its robot exactly as ``gbc-mj validate`` does, record it.

    Returns:
        (robot, frames, verdict and reasons; the robot's MjModel)."""
    from gbc_mj.export.gbc import load_gbc  # noqa: PLC0415 (torch: not at CLI start-up)
    from gbc_mj.review import evaluate_gbc_file  # noqa: PLC0415 (torch)
    from gbc_mj.viz.overlay import human_overlay, replay_torques  # noqa: PLC0415 (scipy.optimize: ~0.1 s)
    from gbc_mj.viz.rerun_log import record_clip  # noqa: PLC0415 (rerun: only here)

    data = load_gbc(src)
    robot = compile_robot(robot_for_file(args, data.get("robot"), src))
    motion, rep, report = evaluate_gbc_file(src, robot, data=data)
    record_clip(out, robot, motion, rep, report, human_pos_w=human_overlay(robot, motion, rep),
                torques=replay_torques(robot, rep))
    return {"robot": robot.name, "frames": motion.num_frames, "verdict": report.verdict,
            "reasons": list(report.reasons)}, robot.model
