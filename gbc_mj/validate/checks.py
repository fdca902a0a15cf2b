"""Physical-feasibility checks: one pure function per metric, each returning a :class:`CheckResult`.

Definitions and defaults follow shared/reference/feasibility-metrics.md (§1 table; sections cited per field).
Check names are fixed by the CLI contract. Every check is vectorised over frames.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gbc_mj import rowops
from gbc_mj.derivatives import angular_velocity_world, finite_difference
from gbc_mj.robot.model import CompiledRobot
from gbc_mj.sim.dynamics import replay_dynamics
from gbc_mj.sim.replay import motion_joint_order
from gbc_mj.sim.wrench import AIRBORNE, INFEASIBLE, ContactWrench, WrenchConfig, contact_wrench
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
    # torque (§7) and balance (§8): exact contact-wrench computation (gbc_mj.sim.wrench)
    torque_fail_ratio: float = 1.0  # the smallest achievable max |τ|/effort must not exceed the effort limit
    torque_warn_fraction: float = 0.05  # reported: frames within 10 % of a limit
    friction_mu: float = 0.8  # issue 18: pyramid friction at each sole vertex (rubber on floor ~0.8-1.0)
    airborne_force_frac: float = 0.3  # ballistic: residual |F| <= 0.3 m·g (3 m/s², the flight check's tolerance)
    # A stance frame is unbalanced when no contact force at the active sole vertices gives the root wrench (the
    # ZMP outside the support polygon, friction or yaw beyond the cone); an airborne one when it is not ballistic.
    # The fraction allows the frames where a sole touches down or lifts off inside the simulator's 1 cm contact
    # band (one or two frames per step at 50 fps), nothing more.
    balance_max_fraction: float = 0.02
    # self-collision (§9)
    self_flag_m: float = 0.03  # ProtoMotions: a frame counts at > 0.03 m
    self_max_m: float = 0.05  # ProtoMotions: any > 0.05 m rejects
    self_max_frames_10hz: int = 10  # ProtoMotions: > 10 flagged frames at 10 Hz; scaled by fps/10
    # retarget block (§1)
    keypoint_max_cm: float = 25.0  # GBC docs target: max keypoint error 25 cm (robots with waist pitch)
    agreement_warn: float = 0.9  # §1: sim vs heuristic contact agreement below 0.9 is reported


def _longest_run(mask: np.ndarray) -> tuple[int, int]:
    """(length, start) of the longest run of True in a (T,) mask (0, -1 when none)."""
    runs = rowops.true_runs(mask)
    if not runs:
        return 0, -1
    start, end = max(runs, key=lambda r: r[1] - r[0])  # the first of equally long runs, as argmax
    return end - start, start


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
    from scipy.signal import butter  # noqa: PLC0415 (scipy.signal: ~0.5 s to import, for this check only)

    return butter(4, 3.0, fs=fs, output="sos")


def _phuma_mean_jerk(root_pos_w: np.ndarray, dt: float) -> float:
    x = root_pos_w
    fs = 1.0 / dt
    if fs > 7.0 and x.shape[0] > 30:
        from scipy.signal import sosfiltfilt  # noqa: PLC0415 (scipy.signal: ~0.5 s to import)

        x = sosfiltfilt(_phuma_lowpass(float(fs)), x, axis=0)
    j = finite_difference(finite_difference(finite_difference(x, dt), dt), dt)
    return float(rowops.norm(j).mean())


def torque(cw: ContactWrench, dt: float, cfg: CheckConfig, *, dof_names: Sequence[str] | None = None
           ) -> CheckResult:
    """The smallest achievable joint-torque ratio max_j |τ_j| / effort_j per frame, over the contact forces that
    give the root wrench (:func:`gbc_mj.sim.wrench.contact_wrench`), against 1.0 × effort.

    Judged on the frames where such forces exist and airborne frames (frames without any are ``balance``'s); on
    a clip with none, on all frames with the bilateral split. The value is the minimum where the computation is
    exact (details ``exact`` = 1) and an upper bound of it otherwise; a robot without effort limits
    (``cw.effort``, the limits the ratios were computed against) gets ``passed`` = None ("not applicable") with
    the reason.
    """
    lim = cw.effort
    if not np.isfinite(lim).any():
        return CheckResult("torque", float("nan"), cfg.torque_fail_ratio, None, None, "ratio",
                           reason="torque: not applicable: the robot has no joint effort limits")
    judged = cw.status != INFEASIBLE
    if not judged.any():
        judged = np.ones_like(judged)
    per_frame = np.where(judged, cw.torque_ratio, -np.inf)
    worst = int(np.argmax(per_frame))
    worst_joint = joint_name(dof_names, int(np.argmax(np.abs(cw.joint_torque[worst]) / lim)))
    over = judged & (cw.torque_ratio > cfg.torque_fail_ratio)
    over_exact = over & cw.exact                  # frames whose minimum itself is over (the others: their bound)
    value = float(per_frame[worst])
    passed = bool(value <= cfg.torque_fail_ratio)
    reason = None
    if not passed:
        frames = np.flatnonzero(over_exact)
        span = f", {frames[0] * dt:.3g}-{frames[-1] * dt:.3g} s" if frames.size else ""
        kind = "" if cw.exact[worst] else " (an upper bound of the minimum)"
        reason = (f"torque: {value:.4g} ratio{kind} vs threshold {cfg.torque_fail_ratio:g} ({worst_joint}, worst "
                  f"frame {worst}; {frames.size} frames over at their minimum{span}; "
                  f"{int((over & ~cw.exact).sum())} more by an upper bound)")
        if not (cw.status != INFEASIBLE).any():
            reason += "; no stance frame has a feasible contact force: these are the bilateral split's torques"
    near = float(np.mean(judged & (cw.torque_ratio > 0.9 * cfg.torque_fail_ratio)))
    return CheckResult("torque", value, cfg.torque_fail_ratio, passed, worst, "ratio",
                       {"worst_joint": worst_joint, "exact": float(cw.max_exact),
                        "frames_over": float(over_exact.sum()), "frames_over_bound": float((over & ~cw.exact).sum()),
                        "near_limit_fraction": near, "near_limit_warn": float(near > cfg.torque_warn_fraction),
                        "lp_frames": float(cw.lp_frames),
                        "max_abs_torque_nm": float(np.abs(cw.joint_torque[judged]).max())}, reason=reason)


def balance(cw: ContactWrench, dt: float, cfg: CheckConfig) -> CheckResult:
    """Dynamic balance from the same contact-wrench computation: in stance frames some contact force at the
    active sole vertices (unilateral, in the friction pyramid) must give the root wrench exactly (so the ZMP lies
    in the support polygon); airborne frames must be ballistic (residual |F| ≤ ``airborne_force_frac``·m·g).
    Fails when unbalanced frames exceed ``balance_max_fraction`` of the clip. Value: that fraction."""
    stance_bad = cw.status == INFEASIBLE
    air_bad = (cw.status == AIRBORNE) & (cw.residual_force_frac > cfg.airborne_force_frac)
    bad = stance_bad | air_bad
    frac = float(bad.mean()) if bad.size else 0.0
    passed = frac <= cfg.balance_max_fraction
    zmp = np.where(np.isfinite(cw.zmp_dist_m), cw.zmp_dist_m, -np.inf)
    zmp_bad = np.where(stance_bad, zmp, -np.inf)      # the infeasible frames' ZMP distances only
    zmp_out = stance_bad & (cw.zmp_dist_m > 0)
    no_lift = stance_bad & ~np.isfinite(cw.zmp_dist_m)
    if stance_bad.any():
        worst = int(np.argmax(zmp_bad)) if zmp_out.any() else int(np.flatnonzero(stance_bad)[0])
    else:
        worst = int(np.flatnonzero(bad)[0]) if bad.any() else None
    n_run, start = _longest_run(bad)
    reason = None
    if not passed:
        reason = (f"balance: {frac:.4g} of frames unbalanced vs threshold {cfg.balance_max_fraction:g} "
                  f"({int(stance_bad.sum())} stance frames without a feasible contact force: {int(zmp_out.sum())} "
                  f"with the ZMP outside the support (up to {max(float(zmp_bad.max()), 0.0) * 100:.3g} cm), "
                  f"{int(no_lift.sum())} without an upward force, "
                  f"{int((stance_bad & ~zmp_out & ~no_lift).sum())} beyond friction or yaw; {int(air_bad.sum())} "
                  f"airborne frames not ballistic; longest run {n_run * dt:.3g} s from {start * dt:.3g} s)")
    stance = cw.status != AIRBORNE
    return CheckResult("balance", frac, cfg.balance_max_fraction, bool(passed), worst, "fraction",
                       {"infeasible_stance_fraction": float(stance_bad[stance].mean()) if stance.any() else 0.0,
                        "non_ballistic_frames": float(air_bad.sum()),
                        "max_zmp_outside_m": float(max(zmp.max(), 0.0)) if np.isfinite(zmp).any() else 0.0,
                        "zmp_outside_frames": float(zmp_out.sum()),
                        "friction_or_yaw_frames": float((stance_bad & ~zmp_out & ~no_lift).sum()),
                        "longest_unbalanced_run_s": n_run * dt, "friction_mu": cfg.friction_mu}, reason=reason)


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


def wrench_config(cfg: CheckConfig) -> WrenchConfig:
    """The contact-wrench settings the torque and balance checks use."""
    return WrenchConfig(mu=cfg.friction_mu, contact_tol_m=cfg.contact_tol_m, need_exact_above=cfg.torque_fail_ratio)


def replay_contact_wrench(robot: CompiledRobot, replay: ReplayResult, cfg: CheckConfig) -> ContactWrench:
    """The contact-wrench computation behind ``torque`` and ``balance`` on a replay (its inverse dynamics and
    both results memoised: the checks, the recording's torque plots and the pipeline's before-correction ratio
    all call this)."""
    return contact_wrench(robot, replay, replay_dynamics(robot, replay), wrench_config(cfg))


def all_checks(robot: CompiledRobot, motion: RobotMotion, replay: ReplayResult,
               cfg: CheckConfig) -> dict[str, CheckResult]:
    """Every check of the contract (plus ``body_speed``), in the contract's order."""
    idx = motion_joint_order(robot, motion)
    raw, pos = motion.joint_pos_raw[:, idx], motion.joint_pos[:, idx]
    root_pos, root_quat = motion.root_pos_w, motion.root_quat_w  # grounding shifts z by a constant only
    cw = replay_contact_wrench(robot, replay, cfg)
    out = [
        penetration(replay, cfg),
        flight(replay, cfg),
        foot_skating(replay, cfg),
        joint_limits(raw, np.asarray(robot.joint_limits), cfg, pos, dof_names=robot.dof_names),
        joint_velocity(pos, motion.dt, np.asarray(robot.velocity_limits, dtype=np.float64), cfg,
                       dof_names=robot.dof_names),
        root_velocity(root_pos, root_quat, motion.dt, cfg),
        jerk(root_pos, motion.dt, cfg),
        torque(cw, motion.dt, cfg, dof_names=robot.dof_names),
        balance(cw, motion.dt, cfg),
        self_collision(replay, cfg),
        body_speed(replay.body_pos_w, motion.dt, cfg),
    ]
    return {c.name: c for c in out}
