"""Physical-feasibility checks: one pure function per metric, each returning a :class:`CheckResult`.

Definitions and defaults follow shared/reference/feasibility-metrics.md (§1 table; sections cited per field).
Check names are fixed by the CLI contract. Every check is vectorised over frames.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gbc_mj import rowops
from gbc_mj.post.derivatives import angular_velocity_world, finite_difference
from gbc_mj.sim.contacts import SupportPolygons, support_distance, support_polygons
from gbc_mj.sim.dynamics import InverseDynamics
from gbc_mj.types import CheckResult, ReplayResult, RobotMotion

GRAVITY = 9.81


@dataclass(frozen=True)
class CheckConfig:
    """Thresholds of every check (SI units). Sources: feasibility-metrics.md (§ numbers below)."""

    # penetration (§1, §2)
    pen_flag_m: float = 0.01  # holosoma: a frame penetrates at > 0.01 m
    pen_max_m: float = 0.05  # ProtoMotions: reject below -0.05 m
    pen_max_fraction: float = 0.05  # §1: reject when > 5 % of frames are flagged
    # flight (§3)
    contact_tol_m: float = 0.01  # §3: flight frame = no robot-floor contact within 0.01 m
    flight_max_s: float = 1.0  # ProtoMotions: 1.0 s floating
    ballistic_tol_mps2: float = 3.0  # §3 proposed: flight CoM z-acceleration within 3 m/s² of -g
    ballistic_min_s: float = 0.1  # flights shorter than this are too short to judge their acceleration
    # foot skating (§4)
    skate_speed_mps: float = 0.1  # §4 proposed: flag contact frames above 0.1 m/s
    skate_max_fraction: float = 0.10  # §1: reject when > 10 % of contact frames are flagged
    # joint limits (§5)
    limit_violation_rad: float = 0.05  # §1: > 0.05 rad ...
    limit_max_fraction: float = 0.05  # ... on > 5 % of frames (of the retargeter's pre-clamp output)
    # The exported actions are what a robot is driven with, and nothing clamps them after export: no frame of
    # them may be a violation (> limit_violation_rad past a limit); the 5 % allowance is for the pre-clamp
    # output, which the clamp repairs.
    exported_limit_max_fraction: float = 0.0
    # joint velocity (§6)
    vel_warn_ratio: float = 0.9  # PHUMA: 0.98x; §1 warn at 0.9
    vel_fail_ratio: float = 1.0  # URDF velocity limit ...
    vel_fail_frames: int = 3  # ... exceeded for >= 3 consecutive frames (§1)
    vel_unknown_limit_rad_s: float = 40.0  # ProtoMotions max dof velocity, used where the URDF gives none
    # root velocity (§6)
    root_lin_max_mps: float = 10.0  # HoloMotion
    root_ang_max_rad_s: float = 20.0  # HoloMotion
    body_speed_max_mps: float = 15.0  # ProtoMotions max body speed (extra check body_speed)
    # jerk (§6)
    jerk_window_s: float = 0.4  # ProtoMotions normalised-jerk window
    jerk_high: float = 6500.0  # ProtoMotions "high" normalised jerk
    jerk_max_fraction: float = 0.10  # §1 proposed: reject when > 10 % of windows are high
    jerk_min_path_m: float = 0.02  # windows with less root travel are skipped (NJ divides by path²)
    root_jerk_warn_mps3: float = 50.0  # PHUMA mean root jerk (3 Hz low-pass), reported
    # torque and root wrench (§7)
    torque_warn_ratio: float = 1.0  # §1: > 1.0 on > 5 % of frames is a warning
    torque_warn_fraction: float = 0.05
    torque_fail_ratio: float = 1.5  # §1 proposed: > 1.5 anywhere rejects
    friction_mu: float = 1.0  # §7: mu 0.8-1.0 (the looser end: retargeted data has small tangential noise)
    wrench_tol_frac: float = 0.05  # slack on the wrench rules, as a fraction of m·g
    airborne_force_frac: float = 0.3  # airborne: residual |F| <= 0.3 m·g counts as near-ballistic
    cop_margin_m: float = 0.05  # CoP may lie this far outside the contact polygon (foot sole edges, noise)
    wrench_max_fraction: float = 0.10  # §1 contact_wrench: reject when violated on > 10 % of frames
    # balance (§8)
    balance_dist_m: float = 0.1  # PBHC: stable when within 0.1 m
    balance_run_s: float = 100.0 / 30.0  # PBHC: 100 frames at 30 fps, scaled to the fps
    # self-collision (§9)
    self_flag_m: float = 0.03  # ProtoMotions: a frame counts at > 0.03 m
    self_max_m: float = 0.05  # ProtoMotions: any > 0.05 m rejects
    self_max_frames_10hz: int = 10  # ProtoMotions: > 10 flagged frames at 10 Hz; scaled by fps/10
    # retarget block (§1)
    keypoint_max_cm: float = 25.0  # GBC docs target: max keypoint error 25 cm (robots with waist pitch)
    agreement_warn: float = 0.9  # §1: sim vs heuristic contact agreement below 0.9 is reported


def _longest_run(mask: np.ndarray) -> tuple[int, int]:
    """(length, start) of the longest run of True in a (T,) mask (0, -1 when none)."""
    m = np.concatenate(([False], np.asarray(mask, dtype=bool), [False]))
    d = np.diff(m.astype(np.int8))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    if starts.size == 0:
        return 0, -1
    k = int(np.argmax(ends - starts))
    return int(ends[k] - starts[k]), int(starts[k])


def _longest_runs(mask: np.ndarray) -> np.ndarray:
    """(N,) length of the longest run of True in each column of a (T, N) mask, all columns at once.

    At frame t a True's run length is t + 1 minus the (1-based) index of the last False up to t.
    """
    m = np.asarray(mask, dtype=bool)
    if m.shape[0] == 0:
        return np.zeros(m.shape[1:], dtype=np.int64)
    idx = np.arange(1, m.shape[0] + 1)[:, None]
    last_false = np.maximum.accumulate(np.where(m, 0, idx), axis=0)
    return (idx - last_false).max(axis=0)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    m = np.concatenate(([False], np.asarray(mask, dtype=bool), [False]))
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def penetration(replay: ReplayResult, cfg: CheckConfig) -> CheckResult:
    """Ground penetration: max depth of any robot geom below the floor; fraction of frames deeper than 1 cm."""
    depth = np.maximum(0.0, -replay.min_floor_dist)
    frac = float(np.mean(depth > cfg.pen_flag_m))
    worst = int(np.argmax(depth))
    passed = bool(depth[worst] <= cfg.pen_max_m and frac <= cfg.pen_max_fraction)
    reason = None
    if frac > cfg.pen_max_fraction:  # the headline (depth vs pen_max_m) may pass while the fraction fails
        reason = f"penetration: {frac:.4g} of frames deeper than {cfg.pen_flag_m:g} m vs threshold " \
                 f"{cfg.pen_max_fraction:g}"
        if depth[worst] > cfg.pen_max_m:
            reason += f"; max depth {depth[worst]:.4g} m vs threshold {cfg.pen_max_m:g}"
        reason += f" (worst frame {worst})"
    return CheckResult("penetration", float(depth[worst]), cfg.pen_max_m, passed, worst, "m",
                       {"flagged_fraction": frac, "fraction_threshold": cfg.pen_max_fraction,
                        "flag_depth_m": cfg.pen_flag_m}, reason=reason)


def flight(replay: ReplayResult, cfg: CheckConfig) -> CheckResult:
    """Longest time without any robot-floor contact within tolerance, and the ballistic check of each flight.

    A flight of >= ``ballistic_min_s`` must have a mean CoM vertical acceleration within ``ballistic_tol_mps2``
    of -g (interior frames, so landing/take-off frames do not count); a non-ballistic flight (hovering, floating)
    rejects the clip whatever its length.
    """
    dt = replay.dt
    airborne = replay.min_floor_dist > cfg.contact_tol_m
    n, start = _longest_run(airborne)
    acc_z = finite_difference(finite_difference(replay.com_pos_w[:, 2], dt), dt)
    worst_dev, nonballistic = 0.0, 0
    for s, e in _runs(airborne):
        if (e - s) * dt < cfg.ballistic_min_s or e - s < 5:
            continue
        dev = abs(float(np.mean(acc_z[s + 1:e - 1])) + GRAVITY)
        worst_dev = max(worst_dev, dev)
        nonballistic += int(dev > cfg.ballistic_tol_mps2)
    longest = n * dt
    passed = bool(longest < cfg.flight_max_s and nonballistic == 0)
    reason = None
    if nonballistic:  # a short hover fails although the headline (longest flight) is below its threshold
        reason = (f"flight: {nonballistic} non-ballistic flight(s): mean CoM vertical acceleration "
                  f"{worst_dev:.4g} m/s² off -g vs threshold {cfg.ballistic_tol_mps2:g} m/s²"
                  + (f"; longest flight {longest:.4g} s vs threshold {cfg.flight_max_s:g}"
                     if longest >= cfg.flight_max_s else ""))
    return CheckResult("flight", longest, cfg.flight_max_s, passed, start if n else None, "s",
                       {"airborne_fraction": float(airborne.mean()), "nonballistic_flights": float(nonballistic),
                        "worst_ballistic_dev_mps2": worst_dev, "ballistic_tol_mps2": cfg.ballistic_tol_mps2},
                       reason=reason)


def foot_skating(replay: ReplayResult, cfg: CheckConfig) -> CheckResult:
    """Horizontal foot-site speed while the foot is in simulator contact: flagged fraction, mean, p95."""
    speed = rowops.norm(finite_difference(replay.foot_pos_w[..., :2], replay.dt))  # (T, F)
    contact = replay.foot_contact_sim
    if not contact.any():
        return CheckResult("foot_skating", 0.0, cfg.skate_max_fraction, True, None, "fraction",
                           {"mean_speed_mps": 0.0, "p95_speed_mps": 0.0, "contact_frames": 0.0})
    v = speed[contact]
    flagged = contact & (speed > cfg.skate_speed_mps)
    frac = float(flagged.sum() / contact.sum())
    worst = int(np.argmax(rowops.amax(np.where(contact, speed, -1.0))))
    return CheckResult("foot_skating", frac, cfg.skate_max_fraction, frac <= cfg.skate_max_fraction, worst,
                       "fraction", {"mean_speed_mps": float(v.mean()), "p95_speed_mps": float(np.percentile(v, 95)),
                                    "max_speed_mps": float(v.max()), "flag_speed_mps": cfg.skate_speed_mps,
                                    "contact_frames": float(contact.sum())})


def joint_name(dof_names: Sequence[str] | None, index: int) -> str:
    """The name of dof ``index`` (reports name joints; ``dof_<i>`` only where a caller has no names)."""
    return str(dof_names[index]) if dof_names is not None else f"dof_{index}"


def _limit_violation(q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(T, N) distance [rad] of each joint past its range, 0 inside."""
    return np.maximum(np.maximum(lo - q, q - hi), 0.0)


def joint_limits(joint_pos_raw: np.ndarray, limits: np.ndarray, cfg: CheckConfig,
                 joint_pos: np.ndarray | None = None, *,
                 dof_names: Sequence[str] | None = None) -> CheckResult:
    """Joint-limit violations of the pre-clamp output and of the exported actions.

    Value: fraction of frames where ``joint_pos_raw`` (T, N) [rad] (the retargeter output before clamping, or
    a GBC file's ``actions_orig``) has a joint > ``limit_violation_rad`` outside its range; it must stay
    within ``limit_max_fraction``. ``joint_pos`` (T, N) [rad] (optional) are the exported ``actions``, what a
    robot is driven with: the fraction of their frames with such a violation must stay within
    ``exported_limit_max_fraction`` (default 0: none), whatever the pre-clamp output says. ``limits`` (N, 2)
    [rad]; ``dof_names`` (N,) name ``worst_joint`` in the details.
    """
    lo, hi = limits[:, 0], limits[:, 1]
    viol = _limit_violation(joint_pos_raw, lo, hi)  # (T, N)
    per_frame = rowops.amax(viol)
    frac = float(np.mean(per_frame > cfg.limit_violation_rad))
    worst = int(np.argmax(per_frame))
    det: dict[str, float | str] = {
        "max_violation_rad": float(per_frame[worst]), "violating_frames": float((per_frame > 0).sum()),
        "violation_rad": cfg.limit_violation_rad}
    if per_frame[worst] > 0:  # a joint is named only where one is past its limit
        det["worst_joint"] = joint_name(dof_names, int(np.argmax(viol[worst])))
    passed = frac <= cfg.limit_max_fraction
    reasons = []
    if not passed:
        reasons.append(f"pre-clamp output: {frac:.4g} of frames > {cfg.limit_violation_rad:g} rad past a "
                       f"limit vs threshold {cfg.limit_max_fraction:g} (worst {det['worst_joint']} "
                       f"{per_frame[worst]:.4g} rad past, frame {worst})")
    worst_frame = worst if per_frame[worst] > 0 else None
    if joint_pos is not None:
        ex = _limit_violation(joint_pos, lo, hi)
        ex_frame = rowops.amax(ex)
        ex_frac = float(np.mean(ex_frame > cfg.limit_violation_rad))
        ex_worst = int(np.argmax(ex_frame))
        ex_joint = joint_name(dof_names, int(np.argmax(ex[ex_worst])))
        det.update({"clamped_ok": float(bool(ex_frame.max(initial=0.0) <= 1e-6)),
                    "exported_violating_fraction": ex_frac,
                    "exported_max_violation_rad": float(ex_frame[ex_worst])})
        if ex_frame[ex_worst] > 0:
            det["exported_worst_joint"] = ex_joint
        if ex_frac > cfg.exported_limit_max_fraction:
            passed = False
            worst_frame = ex_worst
            reasons.append(f"exported actions: {ex_frac:.4g} of frames > {cfg.limit_violation_rad:g} rad "
                           f"past a limit vs threshold {cfg.exported_limit_max_fraction:g} (worst {ex_joint} "
                           f"{ex_frame[ex_worst]:.4g} rad past, frame {ex_worst})")
    return CheckResult("joint_limits", frac, cfg.limit_max_fraction, bool(passed), worst_frame, "fraction",
                       det, reason="joint_limits: " + "; ".join(reasons) if reasons else None)


def joint_velocity(joint_pos: np.ndarray, dt: float, velocity_limits: np.ndarray, cfg: CheckConfig, *,
                   dof_names: Sequence[str] | None = None) -> CheckResult:
    """|q̇| / q̇_max per joint (URDF velocity; 40 rad/s where unknown); fails on >= 3 consecutive frames > 1.

    ``joint_pos`` (T, N) [rad], ``dt`` [s], ``velocity_limits`` (N,) [rad/s]; ``dof_names`` (N,) name
    ``worst_joint``.
    """
    qd = np.abs(finite_difference(joint_pos, dt))
    lim = np.where(np.isfinite(velocity_limits) & (velocity_limits > 0), velocity_limits, cfg.vel_unknown_limit_rad_s)
    ratio = qd / lim
    per_frame = rowops.amax(ratio)
    worst = int(np.argmax(per_frame))
    runs = _longest_runs(ratio > cfg.vel_fail_ratio)
    run = int(runs.max(initial=0))
    passed = run < cfg.vel_fail_frames
    reason = None
    if not passed:
        reason = (f"joint_velocity: {run} consecutive frames above {cfg.vel_fail_ratio:g}x the velocity "
                  f"limit vs threshold {cfg.vel_fail_frames} consecutive frames (joint "
                  f"{joint_name(dof_names, int(np.argmax(runs)))}; max ratio {per_frame[worst]:.4g} at frame "
                  f"{worst})")
    return CheckResult("joint_velocity", float(per_frame[worst]), cfg.vel_fail_ratio, passed,
                       worst, "ratio", {"longest_run_frames": float(run), "run_frames": float(cfg.vel_fail_frames),
                                        "warn_fraction": float(np.mean(per_frame > cfg.vel_warn_ratio)),
                                        "worst_joint": joint_name(dof_names, int(np.argmax(ratio[worst]))),
                                        "max_rad_s": float(qd.max())}, reason=reason)


def root_velocity(root_pos_w: np.ndarray, root_quat_w: np.ndarray, dt: float, cfg: CheckConfig) -> CheckResult:
    """Max root linear speed (value, 10 m/s) and angular speed (details, 20 rad/s); both must pass."""
    lin = rowops.norm(finite_difference(root_pos_w, dt))
    ang = rowops.norm(angular_velocity_world(root_quat_w, dt))
    worst = int(np.argmax(np.maximum(lin / cfg.root_lin_max_mps, ang / cfg.root_ang_max_rad_s)))
    passed = bool(lin.max() <= cfg.root_lin_max_mps and ang.max() <= cfg.root_ang_max_rad_s)
    reason = None
    if ang.max() > cfg.root_ang_max_rad_s:
        reason = f"root_velocity: angular speed {ang.max():.4g} rad/s vs threshold {cfg.root_ang_max_rad_s:g}"
        if lin.max() > cfg.root_lin_max_mps:
            reason += f"; linear speed {lin.max():.4g} m/s vs threshold {cfg.root_lin_max_mps:g}"
        reason += f" (worst frame {worst})"
    return CheckResult("root_velocity", float(lin.max()), cfg.root_lin_max_mps, passed, worst, "m/s",
                       {"max_ang_speed_rad_s": float(ang.max()),
                        "ang_threshold_rad_s": cfg.root_ang_max_rad_s}, reason=reason)


def body_speed(body_pos_w: np.ndarray, dt: float, cfg: CheckConfig) -> CheckResult:
    """Max finite-difference speed of any robot body (ProtoMotions 15 m/s); extra check."""
    speed = rowops.amax(rowops.norm(finite_difference(body_pos_w[:, 1:], dt)))
    worst = int(np.argmax(speed))
    return CheckResult("body_speed", float(speed[worst]), cfg.body_speed_max_mps,
                       bool(speed[worst] <= cfg.body_speed_max_mps), worst, "m/s")


def jerk(root_pos_w: np.ndarray, dt: float, cfg: CheckConfig) -> CheckResult:
    """Windowed normalised root jerk (ProtoMotions) and the PHUMA mean root jerk (3 Hz low-pass).

    NJ = W⁵·∫|j|²dt / path² per window of ``jerk_window_s`` (hop of half a window); windows whose root path is
    shorter than ``jerk_min_path_m`` are skipped (NJ is undefined for a still root). Fails when more than
    ``jerk_max_fraction`` of the judged windows exceed ``jerk_high``.
    """
    vel = finite_difference(root_pos_w, dt)
    j = finite_difference(finite_difference(vel, dt), dt)
    j2 = np.einsum("ti,ti->t", j, j)
    step = rowops.norm(vel) * dt
    t = root_pos_w.shape[0]
    w = max(3, int(round(cfg.jerk_window_s / dt)))
    cs_j, cs_p = np.r_[0.0, np.cumsum(j2 * dt)], np.r_[0.0, np.cumsum(step)]
    starts = np.arange(0, max(1, t - w + 1), max(1, w // 2))
    ends = np.minimum(starts + w, t)
    path = cs_p[ends] - cs_p[starts]
    ok = path >= cfg.jerk_min_path_m
    nj = np.where(ok, (cfg.jerk_window_s ** 5) * (cs_j[ends] - cs_j[starts]) / np.where(ok, path, 1.0) ** 2, 0.0)
    frac = float(np.mean(nj[ok] > cfg.jerk_high)) if ok.any() else 0.0
    mean_jerk = _phuma_mean_jerk(root_pos_w, dt)
    worst = int(starts[int(np.argmax(nj))]) if ok.any() else None
    return CheckResult("jerk", frac, cfg.jerk_max_fraction, frac <= cfg.jerk_max_fraction, worst, "fraction",
                       {"max_normalized_jerk": float(nj.max()) if ok.any() else 0.0, "high": cfg.jerk_high,
                        "windows": float(ok.sum()), "mean_root_jerk_mps3": mean_jerk,
                        "mean_root_jerk_warn_mps3": cfg.root_jerk_warn_mps3})


@functools.lru_cache(maxsize=16)
def _phuma_lowpass(fs: float) -> np.ndarray:
    """PHUMA's 4th-order 3 Hz Butterworth at ``fs`` [Hz], designed once per rate (a design costs ~1 ms)."""
    from scipy.signal import butter

    return butter(4, 3.0, fs=fs, output="sos")


def _phuma_mean_jerk(root_pos_w: np.ndarray, dt: float) -> float:
    x = root_pos_w
    fs = 1.0 / dt
    if fs > 7.0 and x.shape[0] > 30:
        from scipy.signal import sosfiltfilt

        x = sosfiltfilt(_phuma_lowpass(float(fs)), x, axis=0)
    j = finite_difference(finite_difference(finite_difference(x, dt), dt), dt)
    return float(rowops.norm(j).mean())


def support_of(replay: ReplayResult, tol_m: float) -> SupportPolygons:
    """Support polygons of a replay: the floor contact points within ``tol_m`` [m], per frame."""
    sel = replay.contact_dist <= tol_m
    return support_polygons(replay.contact_pos_w[sel, :2], replay.contact_frame[sel], replay.num_frames)


def _support_distance(replay: ReplayResult, points_xy: np.ndarray, tol_m: float,
                      support: SupportPolygons | None) -> np.ndarray:
    return support_distance(support if support is not None else support_of(replay, tol_m), points_xy)


def torque(dyn: InverseDynamics, effort_limits: np.ndarray, mass_kg: float, replay: ReplayResult,
           cfg: CheckConfig, support: SupportPolygons | None = None, *,
           dof_names: Sequence[str] | None = None) -> CheckResult:
    """Joint torque ratio |τ|/τ_max (inverse dynamics with the residual handed to the feet) and the root wrench.

    Pass rule: max ratio <= ``torque_fail_ratio`` AND the wrench rules hold on all but ``wrench_max_fraction``
    of the frames. Wrench rules, with slack ``wrench_tol_frac``·m·g: in contact, F_z >= 0 (unilateral),
    |F_xy| <= μ·F_z (friction cone) and the CoP within ``cop_margin_m`` of the contact polygon; airborne,
    |F| <= ``airborne_force_frac``·m·g (near-ballistic).
    """
    lim = np.where(np.isfinite(effort_limits) & (effort_limits > 0), effort_limits, np.inf)
    ratio = np.abs(dyn.joint_torque) / lim
    per_frame = rowops.amax(ratio)
    worst = int(np.argmax(per_frame))
    weight = mass_kg * GRAVITY
    slack = cfg.wrench_tol_frac * weight
    f = dyn.root_force_w
    fz, fxy = f[:, 2], rowops.norm(f[:, :2])
    contact = replay.min_floor_dist <= cfg.contact_tol_m
    unilateral = contact & (fz < -slack)
    friction = contact & (fxy > cfg.friction_mu * np.maximum(fz, 0.0) + slack)
    cop_d = _support_distance(replay, np.nan_to_num(dyn.cop_w[:, :2], nan=0.0), cfg.contact_tol_m, support)
    cop_out = contact & np.isfinite(dyn.cop_w[:, 0]) & (cop_d > cfg.cop_margin_m)
    airborne = ~contact & (rowops.norm(f) > cfg.airborne_force_frac * weight)
    bad = unilateral | friction | cop_out | airborne
    wfrac = float(bad.mean())
    over = float(np.mean(per_frame > cfg.torque_warn_ratio))
    passed = bool(per_frame[worst] <= cfg.torque_fail_ratio and wfrac <= cfg.wrench_max_fraction)
    worst_joint = joint_name(dof_names, int(np.argmax(ratio[worst])))
    reason = None
    if wfrac > cfg.wrench_max_fraction:  # the root wrench rules, not the headline torque ratio
        parts = {"unilateral": unilateral, "friction": friction, "cop outside": cop_out, "airborne": airborne}
        split = ", ".join(f"{k} {v.mean():.3g}" for k, v in parts.items())
        reason = (f"torque: root wrench rules violated on {wfrac:.4g} of frames vs threshold "
                  f"{cfg.wrench_max_fraction:g} ({split})")
        if per_frame[worst] > cfg.torque_fail_ratio:
            reason += (f"; torque ratio {per_frame[worst]:.4g} ({worst_joint}, frame {worst}) vs threshold "
                       f"{cfg.torque_fail_ratio:g}")
    elif not passed:
        reason = (f"torque: {per_frame[worst]:.4g} ratio vs threshold {cfg.torque_fail_ratio:g} "
                  f"({worst_joint}, worst frame {worst})")
    return CheckResult("torque", float(per_frame[worst]), cfg.torque_fail_ratio, passed, worst, "ratio",
                       {"worst_joint": worst_joint, "over_limit_fraction": over,
                        "over_limit_warn": float(over > cfg.torque_warn_fraction),
                        "wrench_violation_fraction": wfrac, "wrench_fraction_threshold": cfg.wrench_max_fraction,
                        "unilateral_fraction": float(unilateral.mean()), "friction_fraction": float(friction.mean()),
                        "cop_outside_fraction": float(cop_out.mean()), "airborne_force_fraction": float(airborne.mean()),
                        "max_abs_torque_nm": float(np.abs(dyn.joint_torque).max())}, reason=reason)


def balance(dyn: InverseDynamics, replay: ReplayResult, cfg: CheckConfig,
            support: SupportPolygons | None = None) -> CheckResult:
    """CoM / ZMP ground projection vs the support polygon of the simulator's floor contacts (PBHC rule).

    A contact frame is unstable when its ZMP (CoP of the inverse-dynamics residual; the CoM where the ZMP is
    undefined) lies more than ``balance_dist_m`` outside the polygon. The clip fails on an unstable run of
    ``balance_run_s`` (PBHC's 100 frames at 30 fps, scaled to the fps) or when the first or last frame is
    statically unstable (CoM projection, which has no finite-difference end effects). Airborne frames are left
    to the ``flight`` check.
    """
    dt = replay.dt
    support = support if support is not None else support_of(replay, cfg.contact_tol_m)
    com_d = _support_distance(replay, replay.com_pos_w[:, :2], cfg.contact_tol_m, support)
    zmp = np.where(np.isfinite(dyn.cop_w[:, :2]), dyn.cop_w[:, :2], replay.com_pos_w[:, :2])
    zmp_d = _support_distance(replay, zmp, cfg.contact_tol_m, support)
    contact = np.isfinite(zmp_d)
    unstable = contact & (zmp_d > cfg.balance_dist_m)
    run_frames = max(1, int(math.ceil(cfg.balance_run_s / dt - 1e-9)))
    n, start = _longest_run(unstable)
    ends_bad = [i for i in (0, replay.num_frames - 1) if np.isfinite(com_d[i]) and com_d[i] > cfg.balance_dist_m]
    passed = n < run_frames and not ends_bad
    reason = None
    if ends_bad:  # the first/last frame rule, not the headline unstable run
        which = " and ".join("first" if i == 0 else "last" for i in ends_bad)
        reason = (f"balance: {which} frame statically unstable: CoM {max(com_d[i] for i in ends_bad):.4g} m "
                  f"outside the support vs threshold {cfg.balance_dist_m:g} m")
        if n >= run_frames:
            reason += f"; unstable run {n * dt:.4g} s vs threshold {run_frames * dt:.4g} s"
    finite = np.where(contact, zmp_d, -np.inf)
    return CheckResult("balance", n * dt, run_frames * dt, bool(passed), start if n else (ends_bad[0] if ends_bad
                                                                                         else None), "s",
                       {"unstable_fraction": float(unstable.mean()), "first_last_unstable": float(len(ends_bad)),
                        "max_zmp_dist_m": float(finite.max()) if contact.any() else 0.0,
                        "max_com_dist_m": float(np.where(np.isfinite(com_d), com_d, -np.inf).max())
                        if np.isfinite(com_d).any() else 0.0, "dist_threshold_m": cfg.balance_dist_m,
                        "run_frames": float(run_frames)}, reason=reason)


def self_collision(replay: ReplayResult, cfg: CheckConfig) -> CheckResult:
    """Penetration between non-adjacent robot bodies (ProtoMotions: > 10 frames deeper than 3 cm at 10 Hz, or any
    deeper than 5 cm; the frame count is scaled by fps/10 because every frame is checked)."""
    depth = replay.self_collision_depth
    allowed = cfg.self_max_frames_10hz * (1.0 / replay.dt) / 10.0
    flagged = int((depth > cfg.self_flag_m).sum())
    worst = int(np.argmax(depth))
    passed = bool(depth[worst] <= cfg.self_max_m and flagged <= allowed)
    det = {"flagged_frames": float(flagged), "allowed_frames": float(allowed), "flag_depth_m": cfg.self_flag_m}
    if replay.self_collision_pair is not None and depth[worst] > 0:
        det["body_a"], det["body_b"] = (float(b) for b in replay.self_collision_pair[worst])
    reason = None
    if flagged > allowed:  # the frame count, not the headline depth
        reason = (f"self_collision: {flagged} frames deeper than {cfg.self_flag_m:g} m vs threshold "
                  f"{allowed:.4g} frames")
        if depth[worst] > cfg.self_max_m:
            reason += f"; max depth {depth[worst]:.4g} m vs threshold {cfg.self_max_m:g}"
        reason += f" (worst frame {worst})"
    return CheckResult("self_collision", float(depth[worst]), cfg.self_max_m, passed,
                       worst if depth[worst] > 0 else None, "m", det, reason=reason)


def keypoint_error(keypoint_error_cm: dict[str, float], cfg: CheckConfig) -> CheckResult:
    """Retarget keypoint error: max [cm] vs ``keypoint_max_cm`` (extra check; mean/median in details)."""
    return CheckResult("keypoint_error", float(keypoint_error_cm["max"]), cfg.keypoint_max_cm,
                       bool(keypoint_error_cm["max"] <= cfg.keypoint_max_cm), None, "cm",
                       {k: float(keypoint_error_cm[k]) for k in ("mean", "median", "p95")})


def all_checks(robot: Any, motion: RobotMotion, replay: ReplayResult, dyn: InverseDynamics,
               cfg: CheckConfig) -> dict[str, CheckResult]:
    """Every check of the contract (plus ``body_speed``), in the contract's order."""
    from gbc_mj.sim.replay import motion_joint_order

    idx = motion_joint_order(robot, motion)
    raw, pos = motion.joint_pos_raw[:, idx], motion.joint_pos[:, idx]
    root_pos, root_quat = motion.root_pos_w, motion.root_quat_w  # grounding shifts z by a constant only
    support = support_of(replay, cfg.contact_tol_m)
    out = [
        penetration(replay, cfg),
        flight(replay, cfg),
        foot_skating(replay, cfg),
        joint_limits(raw, np.asarray(robot.joint_limits), cfg, pos, dof_names=robot.dof_names),
        joint_velocity(pos, motion.dt, np.asarray(robot.velocity_limits, dtype=np.float64), cfg,
                       dof_names=robot.dof_names),
        root_velocity(root_pos, root_quat, motion.dt, cfg),
        jerk(root_pos, motion.dt, cfg),
        torque(dyn, np.asarray(robot.effort_limits, dtype=np.float64), float(robot.mass_kg), replay, cfg,
               support, dof_names=robot.dof_names),
        balance(dyn, replay, cfg, support),
        self_collision(replay, cfg),
        body_speed(replay.body_pos_w, motion.dt, cfg),
    ]
    return {c.name: c for c in out}
