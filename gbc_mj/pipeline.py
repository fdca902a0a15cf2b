"""The main job: one clip through every stage (``ClipProcessor.run``) and whole datasets (``convert_dataset``).

Per clip, in run order (``ClipProcessor._convert`` and ``ClipProcessor.process`` list the stages in one place):
load -> retarget -> post-process -> contact fix (human stance labels, planted feet) -> self-collision avoidance ->
dynamics correction -> replay (simulator grounding, contacts, kinematic contacts, loop) -> checks -> export
(accepted clips only) -> recording -> report. Every file is written atomically and
the report last; the report records the fingerprint of everything that decides the outputs (input
sha256, tool version, config, robot model, checkpoint) and each output's size and sha256. Re-running skips a
clip only when its report's fingerprint matches and every output is still there with that size and hash, so
a killed run resumes to the same files. A clip that failed on its own input (``InvalidMotion`` & co.) stays
failed while its fingerprint is unchanged; one that failed on the environment (disk full, I/O error, a worker
that died) or on an internal fault is tried again by the next run. ``convert_dataset`` holds a lock on the
output folder meanwhile.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import logging
import multiprocessing as mp
import os
import sys
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from threadpoolctl import threadpool_limits
from tqdm import tqdm

import gbc_mj
from gbc_mj.atomic import atomic_write_text, remove_partials
from gbc_mj.config import PipelineConfig
from gbc_mj.derivatives import finite_difference
from gbc_mj.errors import CompileError, GbcError
from gbc_mj.export.formats import export_motion, export_path
from gbc_mj.export.gbc import save_gbc
from gbc_mj.load.motion import MotionConfig, discover_motions, load_motion
from gbc_mj.lock import FolderLock
from gbc_mj.post.contact_fix import fix_contacts
from gbc_mj.post.contacts import kinematic_contacts
from gbc_mj.post.human_contacts import human_contacts
from gbc_mj.post.loops import extend_cycle, find_cyclic_subseq
from gbc_mj.post.mirror import mirror_motion
from gbc_mj.post.process import postprocess
from gbc_mj.retarget.api import keypoint_error_stats, keypoint_errors_of, retarget
from gbc_mj.retarget.checkpoint import load_checkpoint
from gbc_mj.retarget.collision import CollisionConfig, avoid_self_collision_motion
from gbc_mj.robot.compile import compile_robot
from gbc_mj.robot.registry import resolve_robot
from gbc_mj.sim.dynamics_fix import correct_dynamics
from gbc_mj.sim.replay import replay
from gbc_mj.types import ClipReport, HumanMotion, ReplayResult, RobotMotion
from gbc_mj.validate.checks import replay_contact_wrench, torque
from gbc_mj.validate.report import evaluate_clip

_LOG = logging.getLogger(__name__)
_NO_COLLISION_STEP = CollisionConfig(enabled=False)  # retarget() without it: it runs after contact_fix

REPORT_SUFFIX = ".report.json"
# provenance["failure"] of a failed clip. Only an input failure is final while the fingerprint is unchanged.
FAILURE_INPUT = "input"  # the clip's own file is bad (a GbcError): the same input fails the same way again
FAILURE_ENVIRONMENT = "environment"  # disk full, I/O error, a worker killed: may succeed on the next run
FAILURE_INTERNAL = "internal"  # a bug met on this clip: retried (it may be a transient one)


@dataclass(frozen=True)
class ClipJob:
    """One input clip and where its outputs go. ``clip`` = "REL/TITLE" (posix), the id used in the manifest."""

    path: Path
    rel_dir: str
    title: str

    @property
    def clip(self) -> str:
        return f"{self.rel_dir}/{self.title}" if self.rel_dir not in ("", ".") else self.title

    def out_base(self, out_dir: Path) -> Path:
        return out_dir / self.rel_dir / self.title if self.rel_dir not in ("", ".") else out_dir / self.title

    @property
    def source(self) -> str:
        """The input file relative to the input root (posix): what reports store, never an absolute path."""
        return f"{self.rel_dir}/{self.path.name}" if self.rel_dir not in ("", ".") else self.path.name


@dataclass(frozen=True)
class ClipOutcome:
    clip: str
    verdict: str
    reasons: tuple[str, ...]
    output: str | None  # relative path of TITLE.pkl (accepted clips) or None
    report: str  # relative path of TITLE.report.json
    frames: int
    skipped: bool = False


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def output_record(path: Path) -> dict[str, Any]:
    """``{"bytes": size [B], "sha256": hex}`` of a written output, as the report records it."""
    return {"bytes": path.stat().st_size, "sha256": file_sha256(path)}


def output_intact(path: Path, record: Any) -> bool:
    """Whether ``path`` still has the size and sha256 its report recorded (size first: a cheap stat)."""
    if not isinstance(record, dict):
        return False
    try:
        return path.stat().st_size == record.get("bytes") and file_sha256(path) == record.get("sha256")
    except OSError:
        return False


class ClipProcessor:
    """Holds what every clip of a run shares (compiled robot, network, config); ``run`` does one clip."""

    def __init__(self, robot_src: str, cfg: PipelineConfig, *, ckpt: str | None = None,
                 out_dir: str | Path, robot_options: dict[str, Any] | None = None) -> None:
        self.cfg = cfg
        self.out_dir = Path(out_dir)
        opts = dict(robot_options or {})
        site_overrides = opts.pop("foot_site_overrides", None)
        spec = resolve_robot(robot_src, **opts)
        if site_overrides:  # the spec API's floor_contact_offset_map: move foot reference points
            spec = dataclasses.replace(spec, feet=tuple(
                dataclasses.replace(f, site_pos=np.asarray(site_overrides[f.name], dtype=float))
                if f.name in site_overrides else f for f in spec.feet))
        self.robot = compile_robot(spec)
        if not self.robot.foot_names:  # grounding, contacts and half the checks need feet: refuse up front
            where = spec.config_path or spec.source
            raise CompileError(f"{where}: robot {self.robot.name!r} has no feet (no [[feet]] tables in its "
                               "config); conversion needs at least one foot for grounding, contacts and the "
                               "checks")
        self.ckpt_path: Path | None = None
        self.network = None
        if cfg.method == "network":
            path = Path(ckpt) if ckpt else self.robot.spec.checkpoint
            if path is None:
                raise GbcError(f"robot {self.robot.name!r} has no shipped checkpoint; pass --ckpt or --method ik")
            self.ckpt_path = Path(path)
            self.network = load_checkpoint(self.ckpt_path, self.robot)
        self.config_hash = cfg.hash()  # the config is frozen: hashed once, not per clip (~1 ms)
        self.fingerprint_base = {
            "tool_version": gbc_mj.__version__,
            "config": self.config_hash,
            "robot_model": self.robot.model_hash,
            "checkpoint": file_sha256(self.ckpt_path) if self.ckpt_path else None,
        }

    # -- resumability -------------------------------------------------------------------------------------------
    def fingerprint(self, job: ClipJob) -> dict[str, Any]:
        """What decides the clip's outputs; ``input_sha256`` is None for an unreadable file (never up to date)."""
        try:
            digest: str | None = file_sha256(job.path)
        except OSError:
            digest = None
        return {**self.fingerprint_base, "input_sha256": digest}

    def expected_outputs(self, job: ClipJob, verdict: str) -> list[Path]:
        base = job.out_base(self.out_dir)
        outs = []
        if verdict == "accepted":
            pkls = [base.with_name(base.name + ".pkl")]
            if self.cfg.flipped:
                pkls.append(base.with_name(base.name + "_flipped.pkl"))
            outs += pkls + self._export_paths(pkls)
        if self.cfg.records(verdict) and verdict != "failed":  # a failed clip has no motion to record
            outs.append(base.with_name(base.name + ".rrd"))
        return outs

    def _export_paths(self, pkls: Sequence[Path]) -> list[Path]:
        """``convert --export``: the export files beside each ``.pkl``."""
        if not self.cfg.export:
            return []
        return [export_path(p, fmt) for p in pkls for fmt in self.cfg.export]

    def up_to_date(self, job: ClipJob, fingerprint: dict[str, Any] | None = None) -> ClipOutcome | None:
        """The outcome recorded by an earlier run, if it still holds; None = convert the clip again.

        It holds when the report's fingerprint matches the inputs, every expected output has the size and
        sha256 the report recorded, and a failure (if any) was the input's own (environment failures and
        internal faults are retried).
        """
        report_path = job.out_base(self.out_dir).with_name(job.title + REPORT_SUFFIX)
        try:
            data = json.loads(report_path.read_text())
            prov = data.get("provenance") or {}
            verdict = data.get("verdict")
            recorded = prov.get("outputs") or {}
        except (OSError, ValueError, AttributeError):
            return None
        if prov.get("fingerprint") != (fingerprint or self.fingerprint(job)):
            return None
        if verdict == "failed" and prov.get("failure") != FAILURE_INPUT:
            return None
        if verdict not in ("accepted", "rejected", "failed") or not isinstance(recorded, dict):
            return None
        if not all(output_intact(p, recorded.get(p.name)) for p in self.expected_outputs(job, verdict)):
            return None
        return self._outcome(job, verdict, data.get("reasons", []), int(data.get("frames", 0)), skipped=True)

    def _outcome(self, job: ClipJob, verdict: str, reasons: Sequence[str], frames: int, *,
                 skipped: bool = False) -> ClipOutcome:
        rel = Path(job.rel_dir) if job.rel_dir not in ("", ".") else Path()
        return ClipOutcome(
            clip=job.clip, verdict=verdict, reasons=tuple(reasons),
            output=(rel / f"{job.title}.pkl").as_posix() if verdict == "accepted" else None,
            report=(rel / f"{job.title}{REPORT_SUFFIX}").as_posix(), frames=frames, skipped=skipped,
        )

    # -- one clip -------------------------------------------------------------------------------------------------
    def run(self, job: ClipJob, fingerprint: dict[str, Any] | None = None) -> ClipOutcome:
        """Convert one clip; any error becomes a ``failed`` report naming the file, never an exception.

        The failure's kind goes to ``provenance["failure"]`` (``FAILURE_*``): it decides whether a later run
        retries the clip.
        """
        base = job.out_base(self.out_dir)
        provenance = {"source": job.source, "fingerprint": fingerprint or self.fingerprint(job)}
        timings: dict[str, float] = {}
        try:
            report = self._convert(job, base, timings, provenance)
        except GbcError as exc:
            report = self._failed(job, str(exc), timings, provenance, FAILURE_INPUT)
        except (OSError, MemoryError) as exc:  # the machine, not the clip: disk full, I/O error, no memory
            report = self._failed(job, f"{type(exc).__name__}: {exc}", timings, provenance,
                                  FAILURE_ENVIRONMENT)
        except Exception as exc:  # an internal fault in one clip must not kill the batch
            _LOG.debug("internal error on %s", job.path, exc_info=True)
            report = self._failed(job, f"internal error: {type(exc).__name__}: {exc}", timings, provenance,
                                  FAILURE_INTERNAL)
        report_path = base.with_name(job.title + REPORT_SUFFIX)
        try:
            atomic_write_text(report_path, json.dumps(report.to_json(), indent=2, sort_keys=False) + "\n")
        except OSError as exc:  # no report = not up to date: the next run converts the clip again
            with contextlib.suppress(OSError):
                report_path.unlink(missing_ok=True)  # an older report must not vouch for this clip either
            reason = self._reason(job, f"cannot write {report_path.name}: {type(exc).__name__}: {exc}")
            return self._outcome(job, "failed", (reason,), 0)
        return self._outcome(job, report.verdict, report.reasons, report.frames)

    @staticmethod
    def _reason(job: ClipJob, message: str) -> str:
        """One line naming the input file (relative to the input root) and what was wrong."""
        text = " ".join(message.split())
        full = str(job.path)
        if text.startswith(full + ": "):  # the loaders' messages start with the path they were given
            text = text[len(full) + 2:]
        return f"{job.source}: {text.replace(full, job.source)}"

    def _failed(self, job: ClipJob, message: str, timings: dict[str, float],
                provenance: dict[str, Any], failure: str) -> ClipReport:
        for p in self.expected_outputs(job, "accepted") + [job.out_base(self.out_dir).with_name(job.title + ".rrd")]:
            p.unlink(missing_ok=True)  # a failed clip leaves no stale outputs from an earlier run
        return ClipReport(clip=job.clip, verdict="failed", reasons=(self._reason(job, message),), frames=0,
                          fps=self.cfg.fps, robot=self.robot.name, timings_s=timings,
                          provenance={**provenance, "failure": failure, "outputs": {}})

    # -- the stages of one clip, in run order ---------------------------------------------------------------------
    def _convert(self, job: ClipJob, base: Path, timings: dict[str, float],
                 provenance: dict[str, Any]) -> ClipReport:
        """load -> :meth:`process` (retarget ... checks) -> export (accepted clips) -> recording; then the report's
        record of every output."""
        stage = _StageTimer(timings)
        with stage("load"):
            human = self.load(job, provenance)
        motion, report, replay_result = self.process(human, job, timings, provenance)
        if report.verdict == "accepted":
            with stage("export"):
                self._export(motion, base, source=job.source)
        else:
            for p in self.expected_outputs(job, "accepted"):
                p.unlink(missing_ok=True)
        if not self.cfg.records(report.verdict):  # --rerun rejected / none: no stale recording of an earlier run
            base.with_name(base.name + ".rrd").unlink(missing_ok=True)
        else:
            with stage("rerun"):
                self._record(base.with_name(base.name + ".rrd"), motion, replay_result, report)
        outputs = {p.name: output_record(p) for p in self.expected_outputs(job, report.verdict)}
        return dataclasses.replace(report, timings_s=dict(timings),
                                   provenance={**report.provenance, "outputs": outputs})

    def load(self, job: ClipJob, provenance: dict[str, Any]) -> HumanMotion:
        """Stage 1: the clip as a :class:`HumanMotion` at the pipeline's rate (the skeleton read goes to
        ``provenance``); too short a clip is an input error."""
        cfg = self.cfg
        human = load_motion(job.path, target_fps=cfg.fps, cfg=MotionConfig(amass=cfg.amass, bvh=cfg.bvh))
        if human.source_skeleton is not None:
            provenance["source_skeleton"] = human.source_skeleton.as_dict()
        if human.duration_s < cfg.min_duration_s:
            raise GbcError(f"clip lasts {human.duration_s:.2f} s after resampling, below the minimum "
                           f"{cfg.min_duration_s:.2f} s")
        return human

    def process(self, human: HumanMotion, job: ClipJob, timings: dict[str, float],
                provenance: dict[str, Any]) -> tuple[RobotMotion, ClipReport, ReplayResult]:
        """The stages after loading, in run order; no files written:

        retarget -> post-process -> contact fix (planted feet) -> self-collision avoidance (the last joint edit)
        -> dynamics correction (root shift: ZMP inside the support polygon) -> replay (grounding, contacts, loop)
        -> checks. ``timings`` gets each stage's wall time.
        """
        cfg = self.cfg
        stage = _StageTimer(timings)
        with stage("retarget"):
            motion = self.retarget(human, job)
            kp = motion.keypoint_error_m  # the network's (+ step's) error against the human targets
            retarget_error = keypoint_error_stats(kp) if kp is not None else None
        with stage("post"):
            motion = self.postprocess(motion)
        if cfg.fix_contacts:
            with stage("contact_fix"):
                motion = self.fix_contacts(motion, human)
        if cfg.collision.enabled:
            with stage("self_collision"):
                motion = avoid_self_collision_motion(self.robot, motion, cfg.collision)
        if cfg.dynamics_fix.enabled:
            with stage("dynamics_fix"):
                before, motion = motion, correct_dynamics(self.robot, motion, cfg.dynamics_fix,
                                                          friction_mu=cfg.checks.friction_mu)
            fix = motion.meta.get("dynamics_fix")
            if isinstance(fix, dict) and fix.get("applied"):  # the report's torque ratio before the correction
                with stage("dynamics_before"):
                    motion = motion.replace(meta={**motion.meta, "dynamics_fix": {
                        **fix, "torque_ratio_before": self.torque_ratio(before)}})
        with stage("replay"):
            motion, replay_result = self.replay_and_label(motion)
        with stage("validate"):
            report = self.check(human, motion, replay_result, retarget_error, timings)
            report = dataclasses.replace(report, clip=job.clip, provenance={**report.provenance, **provenance})
        return motion, report, replay_result

    def retarget(self, human: HumanMotion, job: ClipJob) -> RobotMotion:
        """Stage 2: joint angles from the network (or IK) and the Gauss-Newton step. Self-collision avoidance
        runs later, once, on the final joints (after the contact fix)."""
        cfg = self.cfg
        motion = retarget(self.robot, human, method=cfg.method, ckpt=self.network, refine=cfg.refine,
                          polish_cfg=cfg.polish, collision_cfg=_NO_COLLISION_STEP)
        return motion.replace(title=job.title, fpath=job.rel_dir, source_fps=human.source_fps)

    def postprocess(self, motion: RobotMotion) -> RobotMotion:
        """Stage 3: the GBC post-processing (filters, root frame, heading, velocities, gravity), then a loop
        extended to the configured length where the clip has one."""
        loops = self.cfg.post.loops
        motion = postprocess(motion, self.robot, self.cfg.post)
        if loops.extend_min_frames > 0 and (span := self._loop(motion)) is not None:
            motion = extend_cycle(motion, span, loops.extend_min_frames, loops.extend_blend_frames)
        return motion

    def fix_contacts(self, motion: RobotMotion, human: HumanMotion) -> RobotMotion:
        """Stage 4: stance feet planted flat on the floor, from the human clip's stance labels (computed once
        here, at the robot's size: the retarget's shape-fit scale)."""
        cfg = self.cfg.contact_fix
        labels = None
        # the labels are per SMPL foot (left, right), frame for frame: a robot with other feet, or a clip that
        # post-processing lengthened (loop extension), takes its stance from the robot motion instead
        if cfg.use_human and len(self.robot.foot_names) == 2 and motion.num_frames == human.num_frames:
            labels = human_contacts(human, _fit_scale(motion), cfg.contacts, flight_tol_mps2=cfg.flight_tol_mps2)
        return fix_contacts(self.robot, motion, labels, cfg)

    def torque_ratio(self, motion: RobotMotion) -> float | None:
        """The torque check's value on ``motion`` (replayed as the pipeline replays it), or None where the check
        cannot apply (no effort limits)."""
        cw = replay_contact_wrench(self.robot, replay(self.robot, motion, self.cfg.replay), self.cfg.checks)
        res = torque(cw, motion.dt, self.cfg.checks)
        return None if res.passed is None else float(res.value)

    def replay_and_label(self, motion: RobotMotion) -> tuple[RobotMotion, ReplayResult]:
        """Stage 7: replay in MuJoCo (grounding: the root shifted onto the floor), then the kinematic contacts and
        the loop on the final trajectory."""
        result = replay(self.robot, motion, self.cfg.replay)
        root = motion.root_pos_w + np.array([0.0, 0.0, result.root_z_offset_m])
        contacts = kinematic_contacts(result.foot_pos_w, result.foot_floor_dist, motion.dt, self.cfg.post.contacts)
        motion = motion.replace(root_pos_w=root, foot_names=self.robot.foot_names, foot_contact=contacts,
                                foot_contact_sim=result.foot_contact_sim)
        return motion.replace(cyclic_subseq=self._loop(motion)), result

    def check(self, human: HumanMotion, motion: RobotMotion, replay_result: ReplayResult,
              retarget_error: dict[str, float] | None, timings: dict[str, float]) -> ClipReport:
        """Stage 8: every feasibility check -> the clip's report (verdict, reasons, the keypoint errors of the
        retarget stage (``retarget_error``, cm) and of the exported joints)."""
        cfg = self.cfg
        report = evaluate_clip(self.robot, motion, replay_result, cfg.checks,
                               retarget_method=cfg.method + ("+ik" if cfg.refine else ""),
                               keypoint_error_cm=retarget_error, timings=timings)
        if motion.num_frames == human.num_frames:  # the exported joints against the same human targets
            report = dataclasses.replace(report, final_keypoint_error_cm=keypoint_error_stats(
                keypoint_errors_of(self.robot, human, motion.joint_pos, replay=replay_result)))
        return report

    def _loop(self, motion: RobotMotion) -> tuple[int, int] | None:
        return find_cyclic_subseq(motion.joint_pos, motion.dt, self.cfg.post.loops,
                                  root_lin_vel_w=finite_difference(motion.root_pos_w, motion.dt))

    def _record(self, path: Path, motion: RobotMotion, replay_result: ReplayResult, report: ClipReport) -> None:
        """The clip's Rerun recording (rerun is imported only when a run records)."""
        from gbc_mj.viz.overlay import human_overlay, replay_torques  # noqa: PLC0415 (pulls in rerun)
        from gbc_mj.viz.rerun_log import record_clip  # noqa: PLC0415 (rerun + pyarrow: only when recording)

        record_clip(path, self.robot, motion, replay_result, report,
                    human_pos_w=human_overlay(self.robot, motion, replay_result),
                    torques=replay_torques(self.robot, replay_result, self.cfg.checks))

    def _export(self, motion: RobotMotion, base: Path, *, source: str = "") -> None:
        """Stage 9 (accepted clips): the GBC file, its mirror with ``--flipped``, and the ``--export`` formats."""
        motion = motion.replace(meta=_without_timings(motion.meta))
        meta = {"config_hash": self.config_hash, "tool_version": gbc_mj.__version__,
                "robot_model_hash": self.robot.model_hash, "retarget_method": self.cfg.method}
        pkl = save_gbc(base.with_name(base.name + ".pkl"), motion, robot_name=self.robot.name,
                       extra_meta=meta)
        self._write_exports(pkl, motion, source)
        if self.cfg.flipped:
            mirrored = mirror_motion(motion, self.robot.mirror)
            mirrored, _ = self.replay_and_label(mirrored)
            flipped = save_gbc(base.with_name(base.name + "_flipped.pkl"), mirrored,
                               robot_name=self.robot.name, extra_meta={**meta, "mirrored": True})
            self._write_exports(flipped, mirrored, source + " (mirrored)")

    def _write_exports(self, pkl: Path, motion: RobotMotion, source: str) -> None:
        """``convert --export F``: each format beside ``pkl``, from the same motion (gbc_mj.export.formats)."""
        for fmt in self.cfg.export:
            export_motion(self.robot, motion, export_path(pkl, fmt), fmt, source=source)


class _StageTimer:
    """``with stage("name"):`` adds the block's wall time [s] to ``timings["name"]`` (the report's timings_s)."""

    def __init__(self, timings: dict[str, float]) -> None:
        self.timings = timings

    @contextlib.contextmanager
    def __call__(self, name: str) -> Iterator[None]:
        t = time.perf_counter()
        yield
        self.timings[name] = time.perf_counter() - t


def _fit_scale(motion: RobotMotion) -> float:
    """The retarget's human -> robot scale (its shape fit), which the human stance labels are measured at."""
    scale = motion.meta.get("scale")
    if not isinstance(scale, int | float) or not scale > 0:  # retarget() always records it: a fault of ours
        raise RuntimeError(f"{motion.title or 'motion'}: the retarget stage recorded no human -> robot scale "
                           f"(meta['scale'] = {scale!r}); the contact fix needs it")
    return float(scale)


def _without_timings(meta: dict[str, Any]) -> dict[str, Any]:
    """Stage metadata minus wall-clock figures: those go to the report; the GBC file must be reproducible."""
    out: dict[str, Any] = {}
    for k, v in meta.items():
        if k.endswith(("seconds", "us_per_frame")):
            continue
        out[k] = _without_timings(v) if isinstance(v, dict) else v
    return out


# -- datasets -------------------------------------------------------------------------------------------------------

def discover_jobs(input_path: Path, include: Sequence[str] = (), exclude: Sequence[str] = ()) -> tuple[
        list[ClipJob], list[tuple[str, str]]]:
    """Clips under ``input_path`` (a file or a dataset root), in deterministic order, plus skipped files."""
    entries, skipped = discover_motions(input_path, include=include, exclude=exclude)
    jobs = [ClipJob(path=Path(e.path), rel_dir=e.rel_dir, title=e.title) for e in entries]
    return jobs, [(str(p), why) for p, why in skipped]


@dataclass
class _WorkerState:
    """What a worker process holds for its life: the processor, the arguments it was built from, and the thread
    limits (kept so they stay applied). One per process; a forked worker inherits the parent's."""

    processor: ClipProcessor | None = None
    args: tuple[Any, ...] | None = None
    thread_limits: Any = None


_WORKER = _WorkerState()


def _worker_init(args: tuple[Any, ...]) -> None:
    torch.set_num_threads(1)  # one core per worker; also makes float results independent of the worker count
    # BLAS (numpy's and scipy's OpenBLAS) and OpenMP pools at one thread too: a forked worker inherits the
    # parent's pools sized to the machine, and two workers x two threads on two cores ran 50 % slower.
    _WORKER.thread_limits = threadpool_limits(limits=1)
    if _WORKER.processor is not None and _WORKER.args == args:
        return  # a forked worker inherits the parent's processor (compiled robot, loaded network)
    robot_src, cfg, ckpt, out_dir, robot_options = args
    _WORKER.processor = ClipProcessor(robot_src, cfg, ckpt=ckpt, out_dir=out_dir, robot_options=robot_options)
    _WORKER.args = args


def _pool_context() -> Any:
    """``fork`` on Linux, else ``spawn``.

    A spawned worker re-imports torch, MuJoCo and SciPy and rebuilds the processor (~3 s a worker, 15-20 % of a
    one-hour dataset's run on 2 cores); a forked one starts from the parent, which builds the processor once
    before the pool exists. Fork is safe here because the parent has run no torch or MuJoCo computation that
    starts thread pools (torch is set to one thread first) and the children never touch the parent's tqdm
    thread. macOS and Windows keep spawn (fork is unsafe with their system frameworks).
    """
    if sys.platform.startswith("linux") and "fork" in mp.get_all_start_methods():
        return mp.get_context("fork")
    return mp.get_context("spawn")


def _worker_run(job: ClipJob) -> ClipOutcome:
    proc = _WORKER.processor
    assert proc is not None
    fingerprint = proc.fingerprint(job)  # hashed once: the resume check and the report share it
    if fingerprint["input_sha256"] is not None and (done := proc.up_to_date(job, fingerprint)) is not None:
        return done
    return proc.run(job, fingerprint)


def iter_outcomes(jobs: Sequence[ClipJob], init_args: tuple[Any, ...], workers: int) -> Iterator[ClipOutcome]:
    """Run jobs on ``workers`` processes (or in-process for 1), yielding outcomes as they complete.

    At most ``2 * workers`` clips are in flight, so memory stays bounded whatever the dataset size. With several
    workers the largest files go first; outcomes arrive in completion order (the manifest is in ``jobs`` order).
    """
    if workers <= 1:
        _worker_init(init_args)
        for job in jobs:
            yield _worker_run(job)
        return
    ctx = _pool_context()
    parent_torch_threads = None
    if ctx.get_start_method() == "fork":
        parent_torch_threads = torch.get_num_threads()
        _worker_init(init_args)  # built once here; every forked worker (and any replacement) inherits it

    def new_pool(n: int) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_worker_init, initargs=(init_args,))

    # Largest files first (longest-processing-time order): the run's tail is then a short clip on one worker
    # while the other finishes, not a 60 s clip started last. Outputs do not depend on the order.
    try:
        with _one_thread_env():
            yield from _pool_outcomes(sorted(jobs, key=_job_bytes), new_pool, workers, init_args)
    finally:
        if parent_torch_threads is not None:
            _release_parent_limits(parent_torch_threads)


@contextlib.contextmanager
def _one_thread_env() -> Iterator[None]:
    """One core per worker: BLAS/OpenMP pools sized to the machine in every worker would oversubscribe the
    cores. Workers start lazily on submit, so the variables stay set while the pool lives."""
    saved = {k: os.environ.get(k) for k in _THREAD_ENV}
    os.environ.update({k: "1" for k in _THREAD_ENV})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _pool_outcomes(queue: list[ClipJob], new_pool: Any, workers: int,
                   init_args: tuple[Any, ...]) -> Iterator[ClipOutcome]:
    """Outcomes of the jobs on a pool of ``workers`` (taken from the end of ``queue``), 2 per worker in flight."""
    pool = new_pool(workers)
    try:
        inflight: dict[Any, ClipJob] = {}
        while queue or inflight:
            while queue and len(inflight) < 2 * workers:
                job = queue.pop()
                inflight[pool.submit(_worker_run, job)] = job
            done, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
            broken = False
            for f in done:
                job = inflight.pop(f)
                try:
                    yield f.result()
                except BrokenProcessPool:
                    inflight[f] = job
                    broken = True
            if broken:
                # A worker died (a crash in native code, or killed by the OS). Every clip in flight is a suspect:
                # rerun each alone in a fresh worker; one that kills its worker again is recorded as failed.
                suspects = list(inflight.values())
                inflight.clear()
                pool.shutdown(wait=False, cancel_futures=True)
                for job in suspects:
                    yield _run_isolated(new_pool, job, init_args)
                pool = new_pool(workers)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _job_bytes(job: ClipJob) -> int:
    """The clip file's size (a proxy for its frame count), 0 if it cannot be read (it fails fast anyway)."""
    try:
        return job.path.stat().st_size
    except OSError:
        return 0


def _release_parent_limits(torch_threads: int) -> None:
    """Give a calling program its thread pools back once the forked workers are gone."""
    if _WORKER.thread_limits is not None:
        _WORKER.thread_limits.restore_original_limits()
        _WORKER.thread_limits = None
    torch.set_num_threads(torch_threads)


def _run_isolated(new_pool: Any, job: ClipJob, init_args: tuple[Any, ...]) -> ClipOutcome:
    solo = new_pool(1)
    try:
        return solo.submit(_worker_run, job).result()
    except BrokenProcessPool:
        _LOG.error("%s: the worker process died on this clip; recorded as failed", job.path)
        robot_src, cfg, ckpt, out_dir, robot_options = init_args
        proc = ClipProcessor(robot_src, cfg, ckpt=ckpt, out_dir=out_dir, robot_options=robot_options)
        report = proc._failed(job, "the worker process died while converting this clip (a crash in native "
                                   "code or the out-of-memory killer)", {},
                              {"source": job.source, "fingerprint": proc.fingerprint(job)},
                              FAILURE_ENVIRONMENT)
        with contextlib.suppress(OSError):  # unwritten, the clip has no report and is retried all the same
            atomic_write_text(job.out_base(proc.out_dir).with_name(job.title + REPORT_SUFFIX),
                              json.dumps(report.to_json(), indent=2) + "\n")
        return proc._outcome(job, "failed", report.reasons, 0)
    finally:
        solo.shutdown(wait=True)


_THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)


def convert_dataset(input_path: str | Path, out_dir: str | Path, *, robot: str, cfg: PipelineConfig,
                    ckpt: str | None = None, include: Sequence[str] = (), exclude: Sequence[str] = (),
                    workers: int | None = None, robot_options: dict[str, Any] | None = None,
                    progress: bool = True) -> dict[str, Any]:
    """Convert every clip under ``input_path`` into ``out_dir``; returns the manifest (also written).

    Raises:
        OutputInUse: another live run holds ``out_dir`` (its pid is in the message).
        GbcError: the output folder cannot be written, or no motion files were found.
    """
    out_dir = Path(out_dir)
    check_writable(out_dir)
    with FolderLock(out_dir):
        return _convert_locked(Path(input_path), out_dir, robot=robot, cfg=cfg, ckpt=ckpt,
                               include=include, exclude=exclude, workers=workers,
                               robot_options=robot_options, progress=progress)


def _convert_locked(input_path: Path, out_dir: Path, *, robot: str, cfg: PipelineConfig, ckpt: str | None,
                    include: Sequence[str], exclude: Sequence[str], workers: int | None,
                    robot_options: dict[str, Any] | None, progress: bool) -> dict[str, Any]:
    if (n := remove_partials(out_dir)):  # under the lock; files of live writers elsewhere are kept
        _LOG.info("removed %d partial file(s) left by an interrupted run", n)
    jobs, skipped = discover_jobs(input_path, include, exclude)
    for path, why in skipped:
        _LOG.info("skipped %s: %s", path, why)
    if not jobs:
        raise GbcError(f"{input_path}: no motion files (.npz with 'poses', .bvh) found"
                       + (f" matching include={list(include)} exclude={list(exclude)}" if include or exclude else ""))
    workers = min(workers or default_workers(), len(jobs))
    init_args = (robot, cfg, ckpt, str(out_dir), robot_options)
    start = time.perf_counter()
    outcomes: dict[str, ClipOutcome] = {}
    frames_done = 0  # converted in this run: resumed clips cost no work and do not count towards the rate
    # One clip needs no bar (and a failing single-file run then prints its one error line alone).
    bar_off = not progress or len(jobs) == 1
    with tqdm(total=len(jobs), unit="clip", disable=bar_off, dynamic_ncols=True) as bar:
        for outcome in iter_outcomes(jobs, init_args, workers):
            outcomes[outcome.clip] = outcome
            frames_done += 0 if outcome.skipped else outcome.frames
            elapsed = max(time.perf_counter() - start, 1e-9)
            bar.set_postfix(frames=frames_done, fps=f"{frames_done / elapsed:,.0f}",
                            rejected=sum(o.verdict == "rejected" for o in outcomes.values()),
                            failed=sum(o.verdict == "failed" for o in outcomes.values()), refresh=False)
            bar.update(1)
    seconds = time.perf_counter() - start
    manifest = build_manifest([outcomes[j.clip] for j in jobs], seconds)
    manifest["skipped_files"] = [{"path": p, "reason": r} for p, r in skipped]
    atomic_write_text(out_dir / "manifest.json", json.dumps(manifest, indent=2) + "\n")
    return manifest


def build_manifest(outcomes: Sequence[ClipOutcome], seconds: float) -> dict[str, Any]:
    """The manifest: every clip's outcome, totals over all clips, and this run's own work.

    ``totals`` counts every clip, resumed or not (the dataset's state). ``resumed_clips`` were up to date and
    skipped; ``converted_clips`` / ``converted_frames`` were processed by this run, and ``frames_per_s`` is
    ``converted_frames / seconds`` [frames/s] (0.0 when every clip was resumed).
    """
    totals = {"accepted": 0, "rejected": 0, "failed": 0, "frames": 0}
    reason_counts: dict[str, int] = {}
    for o in outcomes:
        totals[o.verdict] += 1
        totals["frames"] += o.frames
        for r in o.reasons:
            key = r.split(":")[0] if o.verdict == "rejected" else r.split(":")[-1].strip()[:80]
            reason_counts[key] = reason_counts.get(key, 0) + 1
    converted_frames = sum(o.frames for o in outcomes if not o.skipped)
    return {
        "clips": [{"clip": o.clip, "verdict": o.verdict, "reasons": list(o.reasons), "output": o.output,
                   "report": o.report} for o in outcomes],
        "totals": totals,
        "seconds": round(seconds, 3),
        "frames_per_s": round(converted_frames / seconds, 1) if seconds > 0 else None,
        "resumed_clips": sum(o.skipped for o in outcomes),
        "resumed_frames": sum(o.frames for o in outcomes if o.skipped),
        "converted_clips": sum(not o.skipped for o in outcomes),
        "converted_frames": converted_frames,
        "top_reasons": sorted(reason_counts.items(), key=lambda kv: (-kv[1], kv[0]))[:10],
    }


def check_writable(out_dir: Path) -> None:
    """Fail early, with a clear message, when the output folder cannot be written."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        probe = out_dir / f".gbc_mj_write_test.{os.getpid()}"
        probe.write_bytes(b"x")
        probe.unlink()
    except OSError as exc:
        raise GbcError(f"{out_dir}: output folder is not writable ({exc.strerror or exc})") from None
