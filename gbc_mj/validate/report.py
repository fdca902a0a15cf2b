"""Clip verdicts: all checks on a replayed motion -> :class:`ClipReport` (existing GBC files are judged with it by
:mod:`gbc_mj.review`)."""

from __future__ import annotations

import functools
import hashlib
import json
import logging
import time
from dataclasses import asdict
from typing import Any

import numpy as np

from gbc_mj import rowops
from gbc_mj.derivatives import angular_velocity_world, finite_difference
from gbc_mj.robot.model import CompiledRobot
from gbc_mj.types import CheckResult, ClipReport, ReplayResult, RobotMotion
from gbc_mj.validate.checks import CheckConfig, all_checks, keypoint_error

log = logging.getLogger(__name__)

CONSISTENCY_TOL = 1e-6  # replayed root velocities vs motion-derived ones [m/s, rad/s]: same states, same scheme


def keypoint_stats_cm(keypoint_error_m: np.ndarray) -> dict[str, float]:
    """mean, median, p95, max [cm] of a (T, K) keypoint-error array [m]."""
    e = np.asarray(keypoint_error_m, dtype=np.float64).ravel() * 100.0
    return {"mean": float(e.mean()), "median": float(np.median(e)), "p95": float(np.percentile(e, 95)),
            "max": float(e.max())}


def contact_agreement(motion: RobotMotion, replay_res: ReplayResult) -> float | None:
    """Fraction of frames × feet where the kinematic ``foot_contact`` equals the simulator's; None if absent."""
    if motion.foot_contact is None or motion.foot_contact.shape != replay_res.foot_contact_sim.shape:
        return None
    return float(np.mean(motion.foot_contact == replay_res.foot_contact_sim))


def human_contact_agreement(motion: RobotMotion, replay_res: ReplayResult) -> float | None:
    """Fraction of frames × feet where the simulator's contact equals the human-source stance label; None if the
    motion carries no human labels."""
    h = motion.foot_contact_human
    if h is None or h.shape != replay_res.foot_contact_sim.shape:
        return None
    return float(np.mean(h == replay_res.foot_contact_sim))


def replay_consistency(motion: RobotMotion, replay_res: ReplayResult,
                       robot: CompiledRobot | None = None) -> CheckResult:
    """Root velocities recomputed from the replayed root body states vs those derived from the motion.

    Both use :mod:`gbc_mj.derivatives` (central differences): linear velocity (world) from positions,
    angular velocity (world) from orientations. The grounding shift is a constant, so they must agree to
    rounding; a mismatch means the replay did not play the motion's root (wrong joint, frame or order).
    """
    root = 1 if robot is None else int(robot.root_body_id)
    v_r = finite_difference(replay_res.body_pos_w[:, root], replay_res.dt)
    v_m = finite_difference(motion.root_pos_w, motion.dt)
    w_r = angular_velocity_world(replay_res.body_quat_w[:, root], replay_res.dt)
    w_m = angular_velocity_world(motion.root_quat_w, motion.dt)
    err_v = rowops.norm(v_r - v_m)
    err_w = rowops.norm(w_r - w_m)
    err = np.maximum(err_v, err_w)
    worst = int(np.argmax(err))
    return CheckResult("replay_consistency", float(err[worst]), CONSISTENCY_TOL, bool(err[worst] <= CONSISTENCY_TOL),
                       worst, "m/s", {"max_lin_vel_err_mps": float(err_v.max()),
                                      "max_ang_vel_err_rad_s": float(err_w.max())})


def _reason(c: CheckResult) -> str:
    """Why a check failed: its own ``reason`` (the criterion that failed), else the headline value."""
    if c.reason is not None:
        return c.reason
    text = f"{c.name}: {c.value:.4g} {c.unit} vs threshold {c.threshold:.4g}"
    if c.worst_frame is not None:
        text += f" (worst frame {c.worst_frame})"
    extra = {k: v for k, v in c.details.items() if k.endswith("fraction") or k.startswith(("longest", "nonballistic",
                                                                                           "max_ang", "flagged"))}
    if extra:
        text += "; " + ", ".join(f"{k}={v:.3g}" for k, v in extra.items())
    return text


@functools.lru_cache(maxsize=32)
def config_hash(cfg: CheckConfig) -> str:
    """Short hash of the thresholds used (provenance); a frozen config hashes once."""
    return hashlib.sha256(json.dumps(asdict(cfg), sort_keys=True).encode()).hexdigest()[:12]


def evaluate_clip(robot: CompiledRobot, motion: RobotMotion, replay_res: ReplayResult,
                  cfg: CheckConfig | None = None, *,
                  retarget_method: str | None = None, keypoint_error_cm: dict[str, float] | None = None,
                  timings: dict[str, float] | None = None) -> ClipReport:
    """Run every check on a replayed clip and decide accepted / rejected.

    Args:
        robot: the :class:`gbc_mj.robot.compile.CompiledRobot` replayed.
        motion: the motion (its ``joint_pos_raw`` feeds ``joint_limits``; ``foot_contact`` the agreement).
        replay_res: :func:`gbc_mj.sim.replay.replay` of that motion.
        cfg: thresholds (defaults: :class:`CheckConfig`).
        retarget_method: "network" / "ik" / None. keypoint_error_cm: mean/median/p95/max [cm], or None to take
            them from ``motion.keypoint_error_m``.
        timings: stage timings [s] to put in the report (``validate`` is added).

    Returns:
        A :class:`ClipReport`; ``reasons`` names each failed check with its value and threshold.
    """
    cfg = cfg or CheckConfig()
    t0 = time.perf_counter()
    checks = all_checks(robot, motion, replay_res, cfg)
    if keypoint_error_cm is None and motion.keypoint_error_m is not None:
        keypoint_error_cm = keypoint_stats_cm(motion.keypoint_error_m)
    if keypoint_error_cm is not None:
        checks["keypoint_error"] = keypoint_error(keypoint_error_cm, cfg)
    checks["replay_consistency"] = replay_consistency(motion, replay_res, robot)
    reasons = tuple(_reason(c) for c in checks.values() if not c.passed)
    agreement = contact_agreement(motion, replay_res)
    if agreement is not None and agreement < cfg.agreement_warn:
        log.info("%s: simulator vs kinematic contact agreement %.3f < %.2f", motion.title, agreement,
                 cfg.agreement_warn)
    tim = dict(timings or {})
    tim["validate"] = tim.get("validate", 0.0) + time.perf_counter() - t0
    return ClipReport(
        clip=motion.title or "<untitled>", verdict="rejected" if reasons else "accepted", reasons=reasons,
        frames=motion.num_frames, fps=motion.fps, robot=str(robot.name), checks=checks,
        retarget_method=retarget_method, keypoint_error_cm=keypoint_error_cm, sim_vs_heuristic_agreement=agreement,
        sim_vs_human_agreement=human_contact_agreement(motion, replay_res), timings_s=tim,
        provenance={"source": motion.fpath, "robot_model_hash": str(getattr(robot, "model_hash", "")),
                    "check_config_hash": config_hash(cfg), "root_z_offset_m": float(replay_res.root_z_offset_m)},
        dynamics=dynamics_block(motion, checks))


def dynamics_block(motion: RobotMotion, checks: dict[str, CheckResult]) -> dict[str, Any] | None:
    """The report's ``dynamics`` block: the dynamics correction's record (``motion.meta["dynamics_fix"]``) under
    the contract's names: ``root_displacement_cm`` {"mean", "max"} (the applied root shift), ``torque_ratio_before``
    (the torque check's value on the motion before the correction, where the pipeline measured it) and
    ``torque_ratio_after`` (the torque check's value), plus the correction's own fields. None without a
    correction."""
    fix = motion.meta.get("dynamics_fix") if isinstance(motion.meta, dict) else None
    if not isinstance(fix, dict):
        return None
    tq = checks.get("torque")
    after = None if tq is None or not np.isfinite(tq.value) else float(tq.value)
    out: dict[str, Any] = {"root_displacement_cm": {"mean": fix.get("shift_mean_cm"), "max": fix.get("shift_max_cm")},
                           # a correction that changed nothing leaves the torques as they were
                           "torque_ratio_before": fix.get("torque_ratio_before") if fix.get("applied") else after,
                           "torque_ratio_after": after}
    out.update({k: v for k, v in fix.items() if k not in out})
    return out
