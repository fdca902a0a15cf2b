"""Built-in procedural sample motions in AMASS layout (stand, walks, turns, jog, squat, jumps, arm wave).

Each clip is planned in Cartesian space, then turned into SMPL joint rotations: a pelvis trajectory (position,
heading, lean) and a footstep plan (stance intervals with the foot planted, swing arcs in between, heel-strike and
toe-off roll in walking) are solved with an analytic two-bone leg IK on the built-in skeleton
(:func:`gbc_mj.human.skeleton.builtin_skeleton`). Planted feet therefore do not slide when the clip is FK'd with that
skeleton; flight phases exist only in the jog and the jumps. The upper body (spine lean and counter-rotation, arm
swing, head) is added procedurally. Everything is deterministic for a given seed.

Dynamics: the horizontal whole-body CoM (Winter segment masses, :mod:`gbc_mj._sample_planner`) is planned from the
footsteps with the cart-table / LIPM model so that its ZMP rolls heel-to-toe under the stance foot in single
support and moves between the feet in double support (lateral sway, speed modulation); standing clips keep the
CoM over the feet. The pelvis follows as CoM minus the pose's CoM offset (a few fixed-point iterations). Pelvis
dips where the legs cannot reach are smooth bumps; in the jog and the jumps the CoM height is a g-parabola in
every flight.

The arrays follow the AMASS npz layout: ``poses`` (T, 156) float64 axis-angle, ``trans`` (T, 3) [m], ``betas``
(16,), ``gender``, ``mocap_framerate`` [Hz].
"""

from __future__ import annotations

import io
import logging
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter1d, maximum_filter1d

from gbc_mj import rowops
from gbc_mj._sample_planner import GRAVITY as _GRAVITY
from gbc_mj._sample_planner import hermite, plan_com_xy, second_difference, segment_com
from gbc_mj.atomic import atomic_write_bytes
from gbc_mj.errors import ConfigError
from gbc_mj.human.fk import _chain
from gbc_mj.human.skeleton import REFERENCE_HEIGHT_M, Skeleton, builtin_skeleton
from gbc_mj.transforms import (
    QUAT_SMPL_TO_ROBOT,
    quat_conj,
    quat_mul,
    quat_rotate,
    quat_to_rotvec,
    rotvec_to_quat,
)

_LOG = logging.getLogger(__name__)

SAMPLE_FPS = 120.0  # AMASS clips are mostly captured at 120 Hz
_HEEL_BACK = 0.05  # heel contact point behind the ankle joint [m at 1.70 m] (Winter: heel ~0.03H behind)
_MID_FOOT = 0.04  # standing ZMP / CoM projection forward of the ankle [m at 1.70 m] (quiet stance, Winter 1995)
_ROLL_U = (0.0, 0.15, 0.75, 1.0)  # stance fractions: heel strike, foot flat, heel rise, toe-off (Perry 1992)
_ROLL_X = (-0.045, 0.0, 0.10, 0.145)  # ZMP forward of the ankle at those instants [m at 1.70 m]: heel ... toes
_ZMP_INSET = 0.01  # stance ZMP kept this far medial of the ankle line [m at 1.70 m]
_WALK_PELVIS = 0.975  # walking pelvis height / standing (knee flexed ~15° at mid-stance, Perry 1992)
_RUN_APEX = 0.98  # jog: CoM apex height / standing CoM height
_REACH_SOFT = 0.993  # planned leg extension hip-ankle / leg length (knee ~13°; Perry 1992: ~5° at heel strike)
_REACH_HARD = 0.998  # never beyond this (the IK keeps the knee off full extension)
_DIP_SIGMA_S = 0.06  # time scale of the pelvis dips [s]
_ITERATIONS = 4  # CoM-plan / pose fixed-point iterations (the CoM offset from the pelvis depends on the pose)


@dataclass(frozen=True)
class SampleSpec:
    """One procedural clip. Lengths in metres, times in seconds, angles in radians.

    Attributes:
        name: clip name (file ``<name>_poses.npz``).
        kind: "stand" | "walk" | "turn" | "jog" | "squat" | "jump" | "wave".
        duration_s: clip length [s].
        speed: forward speed [m/s] (negative walks backwards) for walk/jog; forward jump distance [m] for jump.
        step_length: step length [m] (walk/jog); the cadence follows from it and the speed.
        arm_swing: arm swing amplitude [rad].
        turn_rad: total heading change [rad] (turn, curved walk).
        depth: squat depth (fraction of the standing pelvis height) or jump crouch depth [m].
        heading: initial heading [rad] about world z (0 = facing +x).
    """

    name: str
    kind: str
    duration_s: float
    speed: float = 0.0
    step_length: float = 0.6
    arm_swing: float = 0.3
    turn_rad: float = 0.0
    depth: float = 0.0
    heading: float = 0.0


DEFAULT_SPECS: tuple[SampleSpec, ...] = (
    SampleSpec("stand", "stand", 3.0, arm_swing=0.05),
    SampleSpec("walk", "walk", 6.0, speed=1.2, step_length=0.58, arm_swing=0.3),
    SampleSpec("walk_slow", "walk", 5.0, speed=0.7, step_length=0.45, arm_swing=0.15, heading=0.5),
    SampleSpec("walk_fast", "walk", 5.0, speed=1.5, step_length=0.64, arm_swing=0.45, heading=-1.0),
    SampleSpec("walk_curve", "walk", 6.0, speed=1.0, step_length=0.55, arm_swing=0.25, turn_rad=1.6),
    SampleSpec("walk_backward", "walk", 4.0, speed=-0.6, step_length=0.4, arm_swing=0.15, heading=2.0),
    SampleSpec("turn_left", "turn", 4.0, turn_rad=math.pi / 2, arm_swing=0.1),
    SampleSpec("turn_right", "turn", 3.5, turn_rad=-math.pi, arm_swing=0.1, heading=1.0),
    SampleSpec("jog", "jog", 4.0, speed=2.2, step_length=0.75, arm_swing=0.5),
    SampleSpec("squat", "squat", 5.0, depth=0.35, arm_swing=0.0),
    SampleSpec("jump", "jump", 3.5, speed=0.0, depth=0.16),
    SampleSpec("jump_forward", "jump", 3.5, speed=0.5, depth=0.20, heading=-0.5),
    SampleSpec("arm_wave", "wave", 4.0, arm_swing=0.5),
)


@dataclass
class _Plan:
    """Cartesian targets per frame (world, Z up)."""

    pelvis: np.ndarray        # (T, 3) pelvis joint position [m]
    yaw: np.ndarray           # (T,) pelvis heading [rad]
    lean: np.ndarray          # (T,) forward lean of the pelvis [rad]
    roll: np.ndarray          # (T,) pelvis roll (left side down > 0) [rad]
    ankle: np.ndarray         # (T, 2, 3) ankle targets, [left, right]
    foot_yaw: np.ndarray      # (T, 2) foot headings [rad]
    foot_pitch: np.ndarray    # (T, 2) foot pitch, toes down > 0 [rad]
    toe_flat: np.ndarray      # (T, 2) bool: toe segment kept flat on the floor (toe-off roll)
    stance: np.ndarray        # (T, 2) bool: foot planted
    zmp_pt: np.ndarray | None = None    # (T, 2, 2) ZMP point under each stance foot (heel-to-ball roll) [m]
    zmp_ref: np.ndarray | None = None   # (T, 2) explicit ZMP reference (overrides the one from zmp_pt) [m]
    com_z: np.ndarray | None = None     # (T,) planned CoM height (ballistic kinds); None: the pelvis z is planned
    tuck: np.ndarray | None = None      # (T,) in flight, feet follow the pelvis, raised by this much [m]
    clamp_z: bool = True      # lower the pelvis where the legs cannot reach
    clamp_swing: bool = True  # ... including swing feet close to the floor (not in ballistic flight)


def _rz(yaw: np.ndarray) -> np.ndarray:
    h = 0.5 * np.asarray(yaw, dtype=np.float64)
    z = np.zeros_like(h)
    return np.stack((np.cos(h), z, z, np.sin(h)), axis=-1)


def _rx(a: np.ndarray) -> np.ndarray:
    h = 0.5 * np.asarray(a, dtype=np.float64)
    z = np.zeros_like(h)
    return np.stack((np.cos(h), np.sin(h), z, z), axis=-1)


def _axis_q(axis: int, a: np.ndarray) -> np.ndarray:
    h = 0.5 * np.asarray(a, dtype=np.float64)
    out = np.zeros(h.shape + (4,))
    out[..., 0] = np.cos(h)
    out[..., 1 + axis] = np.sin(h)
    return out


def _body_to_world(yaw: np.ndarray, local: np.ndarray) -> np.ndarray:
    """Global rotation R_z(yaw) · R_c · local (local in the SMPL body frame)."""
    return quat_mul(quat_mul(_rz(yaw), QUAT_SMPL_TO_ROBOT), local)


def _smooth01(s: np.ndarray) -> np.ndarray:
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (10 - 15 * s + 6 * s * s)


def _stance_intervals(t: np.ndarray, t_a: float, t_b: float, period: float, *, duty: float,
                      offset: float) -> list[tuple[float, float]]:
    """Stance intervals of one foot: swing during phase [offset, offset + 1 - duty) of each cycle in [t_a, t_b]."""
    swing = (1.0 - duty) * period
    out: list[tuple[float, float]] = []
    start = 0.0
    k = 0
    while True:
        s0 = t_a + (k + offset) * period
        if s0 + swing > t_b:
            break
        out.append((start, s0))
        start = s0 + swing
        k += 1
    out.append((start, float(t[-1]) + 1.0))
    return out


@dataclass(frozen=True)
class _FootShape:
    """What shapes a foot's path: ankle -> heel-contact and -> ball offsets (foot frame), the ZMP roll points
    ``zx`` and mid-foot ``xm`` [m], the skeleton's scale ``s``, and the heel/toe rock angles [rad]."""

    heel_off: np.ndarray
    toe_off: np.ndarray
    zx: np.ndarray
    xm: float
    s: float
    heel_rad: float
    toe_rad: float


def _stance_phase(tm: np.ndarray, a: float, b: float, plant: tuple[np.ndarray, float], shape: _FootShape, *,
                  first: bool, last: bool, roll_s: float, side: float) -> tuple[np.ndarray, ...]:
    """One stance [a, b) at the times ``tm``: ankle (M, 3), pitch (M,), toe-flat flags (M,), ZMP point (M, 2)."""
    pa, ya = plant
    heel_off, toe_off, zx, xm, s = shape.heel_off, shape.toe_off, shape.zx, shape.xm, shape.s
    dur = b - a
    u = (tm - a) / max(dur, 1e-9)
    # Heel rock over the first 15 % of stance, toe rock over the last 25 % (Perry, Gait Analysis 1992).
    # Rocks are timed on a typical stance, so the long first/last (standing) stances do not rock slowly.
    ref_dur = min(dur, roll_s) if (first or last) else dur
    uh = (tm - a) / max(ref_dur, 1e-9)
    ut = 1.0 - (b - tm) / max(ref_dur, 1e-9)
    th = np.where(uh < 0.15, -shape.heel_rad * (1 - _smooth01(uh / 0.15)), 0.0) if not first else 0.0 * u
    tt = np.where(ut > 0.75, shape.toe_rad * _smooth01((ut - 0.75) / 0.25), 0.0) if not last else 0.0 * u
    p = th + tt
    q = _body_to_world(np.full(u.shape, ya), _rx(p))
    heel_w = pa + quat_rotate(_body_to_world(np.array(ya), _rx(np.array(0.0))), heel_off)
    toe_w = pa + quat_rotate(_body_to_world(np.array(ya), _rx(np.array(0.0))), toe_off)
    an = np.tile(pa, (u.shape[0], 1))
    hm, tm_ = p < 0, p > 0
    an[hm] = heel_w - quat_rotate(q[hm], heel_off)
    an[tm_] = toe_w - quat_rotate(q[tm_], toe_off)
    # Heel (heel rock) -> mid-foot -> ball at heel rise -> between ball and toe tip at toe-off.
    x_heel = np.interp(uh, _ROLL_U[:2], zx[:2])
    x_toe = np.interp(ut, _ROLL_U[2:], zx[2:])
    x_mid = np.interp(u, _ROLL_U[1:3], zx[1:3]) if not (first or last) else np.full(u.shape, xm)
    x = np.where(uh < _ROLL_U[1], x_heel, np.where(ut > _ROLL_U[2], x_toe, x_mid)) if not (first or last) \
        else x_mid
    if first and not last:
        x = np.where(ut > _ROLL_U[2], np.interp(ut, _ROLL_U[2:], (xm, zx[3])), x)
        x = np.where((ut > 0.3) & (ut <= _ROLL_U[2]), xm + (zx[2] - xm) * (ut - 0.3) / 0.45, x)
    if last and not first:
        x = np.where(uh < _ROLL_U[1], np.interp(uh, _ROLL_U[:2], (zx[0], xm)), x)
    fw = np.array([math.cos(ya), math.sin(ya)])
    lf = np.array([-math.sin(ya), math.cos(ya)])
    return an, p, tm_, pa[:2] + x[:, None] * fw - side * _ZMP_INSET * s * lf


def _swing_phase(u: np.ndarray, plant_a: tuple[np.ndarray, float], plant_b: tuple[np.ndarray, float],
                 shape: _FootShape, *, clearance: float, early_lift: bool) -> tuple[np.ndarray, ...]:
    """A swing from the plant ``plant_a`` to ``plant_b`` at the swing fractions ``u``: ankle (M, 3), yaw and
    pitch (M,)."""
    heel_off, toe_off = shape.heel_off, shape.toe_off
    w = _smooth01(u)[:, None]
    # Lift-off and touch-down states equal the ends of the neighbouring stance phases.
    p0, p1 = shape.toe_rad, -shape.heel_rad
    pa, ya = plant_a
    pb, yb = plant_b
    q0 = _body_to_world(np.array(ya), _rx(np.array(p0)))
    q1 = _body_to_world(np.array(yb), _rx(np.array(p1)))
    base = _body_to_world(np.array(ya), _rx(np.array(0.0)))
    a0 = pa + quat_rotate(base, toe_off) - quat_rotate(q0, toe_off)
    base = _body_to_world(np.array(yb), _rx(np.array(0.0)))
    a1 = pb + quat_rotate(base, heel_off) - quat_rotate(q1, heel_off)
    an = (1 - w) * a0 + w * a1
    if early_lift:  # running: the trailing foot rises at once (peak at a third of the swing)
        an[:, 2] += clearance * 6.75 * u * (1 - u) ** 2
    else:
        an[:, 2] += clearance * 16.0 * u**2 * (1 - u) ** 2
    dyaw = math.remainder(yb - ya, 2 * math.pi)
    return an, ya + dyaw * w[:, 0], p0 + (p1 - p0) * w[:, 0]


def _feet_plan(t: np.ndarray, sk: Skeleton, pelvis_xy: np.ndarray, yaw: np.ndarray,
               intervals: Sequence[Sequence[tuple[float, float]]], *, clearance: float,
               heel_rad: float, toe_rad: float, width: float,
               zmp_x: tuple[float, ...] = _ROLL_X, early_lift: bool = False) -> tuple[np.ndarray, ...]:
    """Ankle targets, foot yaw/pitch, toe-flat and stance flags, and the ZMP point under each stance foot.

    The ZMP point rolls through ``zmp_x`` [m at 1.70 m, forward of the ankle] at the stance fractions
    ``_ROLL_U`` (heel strike, foot flat, heel rise, toe-off; Perry 1992); standing stances keep it at mid-foot
    (a single value: no roll).
    """
    n = t.shape[0]
    rest = sk.rest_joints_smpl
    s = sk.scale_hint()
    ankle_h = float(rest[7, 1] - sk.floor_y)
    # Foot-frame (SMPL rest) offsets from the ankle to the heel contact point and to the toe joint.
    heel_off = np.array([0.0, -ankle_h, -_HEEL_BACK * s])
    # Toe-off pivots about the ball of the foot: the floor point under the toe-base joint.
    toe_off = rest[10] - rest[7] - np.array([0.0, rest[10, 1] - sk.floor_y, 0.0])
    ankle = np.zeros((n, 2, 3))
    fyaw = np.zeros((n, 2))
    pitch = np.zeros((n, 2))
    toe_flat = np.zeros((n, 2), dtype=bool)
    stance = np.zeros((n, 2), dtype=bool)
    zmp_pt = np.zeros((n, 2, 2))
    xm = _MID_FOOT * s
    zx = np.array(zmp_x if len(zmp_x) == 4 else (xm / s,) * 4) * s
    shape = _FootShape(heel_off=heel_off, toe_off=toe_off, zx=zx, xm=xm, s=s, heel_rad=heel_rad, toe_rad=toe_rad)
    for f, ivs in enumerate(intervals):
        side = 1.0 if f == 0 else -1.0
        plants = []
        typical = max((b - a for a, b in ivs[1:-1]), default=0.0)
        roll_s = typical if typical > 0 else 0.3
        for k, (a, b) in enumerate(ivs):
            tm = 0.5 * (max(a, t[0]) + min(b, t[-1]))
            if k == len(ivs) - 1 and k > 0 and typical > 0:
                tm = min(tm, a + 0.5 * typical)  # the last step lands like the others, not at the final stop
            i = int(np.clip(np.searchsorted(t, tm), 0, n - 1))
            left = np.array([-math.sin(yaw[i]), math.cos(yaw[i])])
            xy = pelvis_xy[i] + side * width * left
            plants.append((np.array([xy[0], xy[1], ankle_h]), float(yaw[i])))
        for k, (a, b) in enumerate(ivs):
            m = (t >= a) & (t < b)
            if not m.any():
                continue
            stance[m, f] = True
            ankle[m, f], pitch[m, f], toe_flat[m, f], zmp_pt[m, f] = _stance_phase(
                t[m], a, b, plants[k], shape, first=k == 0, last=k == len(ivs) - 1, roll_s=roll_s, side=side)
            fyaw[m, f] = plants[k][1]
        for k in range(len(ivs) - 1):  # swing from the end of stance k to the start of stance k + 1
            a, b = ivs[k][1], ivs[k + 1][0]
            m = (t >= a) & (t < b)
            if not m.any():
                continue
            ankle[m, f], fyaw[m, f], pitch[m, f] = _swing_phase((t[m] - a) / (b - a), plants[k], plants[k + 1], shape,
                                                                clearance=clearance, early_lift=early_lift)
    return ankle, fyaw, pitch, toe_flat, stance, zmp_pt


def _flight_intervals(ivs: Sequence[Sequence[tuple[float, float]]]) -> list[tuple[float, float]]:
    """Time intervals in which neither foot is in stance (gaps of the union of both feet's stance intervals)."""
    allv = sorted(iv for f in ivs for iv in f)
    out: list[tuple[float, float]] = []
    end = allv[0][1]
    for a, b in allv[1:]:
        if a > end + 1e-9:
            out.append((end, a))
        end = max(end, b)
    return out


def _ballistic_com_z(t: np.ndarray, flights: Sequence[tuple[float, float]], z_apex: np.ndarray,
                     z_stand: float) -> np.ndarray:
    """CoM height: parabolas (g) in the flights with apex ``z_apex[k]``, C¹ cubic Hermite arcs in between."""
    knots, zs, dz = [0.0], [z_stand], [0.0]
    for (a, b), za in zip(flights, z_apex, strict=True):
        tf = b - a
        zf = za - _GRAVITY * tf**2 / 8.0
        v0 = 0.5 * _GRAVITY * tf
        knots += [a, b]
        zs += [zf, zf]
        dz += [v0, -v0]
    knots.append(float(t[-1]) + 1e-6)
    zs.append(z_stand)
    dz.append(0.0)
    kn, zv, dv = np.array(knots), np.array(zs), np.array(dz)
    z = hermite(kn, zv, dv, t)
    for (a, b), za in zip(flights, z_apex, strict=True):
        m = (t >= a) & (t <= b)
        z[m] = za - 0.5 * _GRAVITY * (t[m] - 0.5 * (a + b)) ** 2
    return z


def _walk_like(spec: SampleSpec, t: np.ndarray, sk: Skeleton, rng: np.random.Generator, *,
               duty: float, clearance: float, heel: float, toe: float, run: bool) -> _Plan:
    """Walks, curved walks, backward walks and the jog: ramp up, cyclic gait, ramp down.

    The footsteps come from a nominal pelvis path; the pelvis itself is re-planned from them (LIPM, in
    :func:`_clip`). The jog's CoM height is ballistic in its flight phases.
    """
    n, dur = t.shape[0], float(t[-1])
    ramp = min(1.0, 0.25 * dur)
    t_a, t_b = 0.3, dur - 0.3
    env = _smooth01((t - t_a) / ramp) * _smooth01((t_b - t) / ramp)
    v = spec.speed * (1.0 + 0.03 * rng.standard_normal()) * env
    dt = t[1] - t[0]
    yaw_rate = spec.turn_rad * env / max(float(np.sum(env) * dt), 1e-9)  # integrates to turn_rad
    yaw = spec.heading + np.concatenate(([0.0], np.cumsum(0.5 * (yaw_rate[1:] + yaw_rate[:-1]) * dt)))
    vel = v[:, None] * np.stack((np.cos(yaw), np.sin(yaw)), axis=1)
    xy = np.concatenate((np.zeros((1, 2)), np.cumsum(0.5 * (vel[1:] + vel[:-1]) * dt, axis=0)))
    period = 2.0 * spec.step_length / max(abs(spec.speed), 1e-6)
    width = float(sk.rest_joints_smpl[1, 0])
    ivs = [_stance_intervals(t, t_a, t_b, period, duty=duty, offset=0.5),
           _stance_intervals(t, t_a, t_b, period, duty=duty, offset=0.0)]
    backward = spec.speed < 0
    ankle, fyaw, pitch, toe_flat, stance, zmp_pt = _feet_plan(
        t, sk, xy, yaw, ivs, clearance=clearance, heel_rad=0.0 if backward else heel,
        toe_rad=0.0 if backward else toe, width=width, zmp_x=(_MID_FOOT,) if backward else _ROLL_X, early_lift=run)
    w = gaussian_filter1d(stance.astype(float), 0.08 / dt, axis=0)
    fwd = np.stack((np.cos(yaw), np.sin(yaw)), axis=1)
    lead = np.sum((ankle[:, 0, :2] - ankle[:, 1, :2]) * fwd, axis=1) / max(spec.step_length, 0.1)
    # Pelvic rotation toward the forward leg (±3-6° with speed, Perry 1992) lengthens the step reach.
    pyaw = yaw - 0.08 * abs(spec.speed) * np.clip(lead, -1, 1) * np.sign(spec.speed or 1.0)
    com_z = None
    z = np.full(n, sk.rest_pelvis_height_m * _WALK_PELVIS)
    if run:
        flights = _flight_intervals(ivs)
        z_apex = np.full(len(flights), _com_stand_height(sk) * _RUN_APEX)
        com_z = _ballistic_com_z(t, flights, z_apex, _com_stand_height(sk))
    lean = (0.04 * abs(spec.speed) + 0.02 * np.sign(spec.speed)) * env
    plan = _Plan(np.column_stack((xy, z)), pyaw, lean, 0.03 * (w[:, 1] - w[:, 0]) * env, ankle, fyaw, pitch,
                 toe_flat, stance, zmp_pt=zmp_pt, com_z=com_z)
    return plan


def _turn(spec: SampleSpec, t: np.ndarray, sk: Skeleton, rng: np.random.Generator) -> _Plan:
    dur = float(t[-1])
    t_a, t_b = 0.4, dur - 0.4
    yaw = spec.heading + spec.turn_rad * _smooth01((t - t_a) / (t_b - t_a))
    xy = np.zeros((t.shape[0], 2))
    n_steps = max(2, int(round(abs(spec.turn_rad) / 0.45)))
    period = (t_b - t_a) / (n_steps / 2 + 0.5)
    ivs = [_stance_intervals(t, t_a, t_b, period, duty=0.6, offset=0.0),
           _stance_intervals(t, t_a, t_b, period, duty=0.6, offset=0.5)]
    if spec.turn_rad < 0:
        ivs.reverse()  # lead with the foot on the turning side
    width = float(sk.rest_joints_smpl[1, 0])
    ankle, fyaw, pitch, toe_flat, stance, zmp_pt = _feet_plan(t, sk, xy, yaw, ivs, clearance=0.06, heel_rad=0.0,
                                                              toe_rad=0.0, width=width, zmp_x=(_MID_FOOT,))
    z = np.full(t.shape, sk.rest_pelvis_height_m * 0.98)
    return _Plan(np.column_stack((xy, z)), yaw, np.full(t.shape, 0.03), np.zeros_like(t), ankle, fyaw, pitch,
                 toe_flat, stance, zmp_pt=zmp_pt)


def _standing_feet(t: np.ndarray, sk: Skeleton, heading: float,
                   ivs: Sequence[Sequence[tuple[float, float]]],
                   xy: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    n = t.shape[0]
    return _feet_plan(t, sk, np.zeros((n, 2)) if xy is None else xy, np.full(n, heading), ivs, clearance=0.0,
                      heel_rad=0.0, toe_rad=0.0, width=float(sk.rest_joints_smpl[1, 0]) + 0.02, zmp_x=(_MID_FOOT,))


def _stand(spec: SampleSpec, t: np.ndarray, sk: Skeleton, rng: np.random.Generator, *,
           depth: float = 0.0, reps: int = 0) -> _Plan:
    """Standing (weight shifts) and squats: both feet planted throughout, the CoM over the feet."""
    n, dur = t.shape[0], float(t[-1])
    ivs = [[(0.0, dur + 1.0)], [(0.0, dur + 1.0)]]
    ankle, fyaw, pitch, toe_flat, stance, zmp_pt = _standing_feet(t, sk, spec.heading, ivs)
    h0 = sk.rest_pelvis_height_m
    ph = 2 * math.pi * t / dur
    fwd = np.array([math.cos(spec.heading), math.sin(spec.heading)])
    left = np.array([-math.sin(spec.heading), math.cos(spec.heading)])
    centre = zmp_pt.mean(axis=1)
    if reps:
        # Each rep: down and up with a short pause at the bottom (raised-cosine profile).
        u = np.clip((t - 0.5) / (dur - 1.0), 0, 1) * reps
        d = 0.5 * (1 - np.cos(2 * math.pi * u)) * depth * h0
        back = -0.45 * d  # first guess; the CoM plan puts the CoM back over the feet
        lean = 1.2 * d / h0
        xy = back[:, None] * fwd
        z = h0 * 0.99 - d
        ref = centre
    else:
        # Slow weight shifts: ±2 cm sideways, ±0.5 cm fore-aft (quiet-stance sway is ~1 cm, Winter 1995).
        sway = (0.02 * np.sin(ph + rng.uniform(0, 1)))[:, None] * left + (0.005 * np.sin(2 * ph))[:, None] * fwd
        xy = sway
        z = h0 * 0.995 - 0.004 * (1 + np.sin(2 * ph))
        lean = np.full(n, 0.02)
        ref = centre + sway
    return _Plan(np.column_stack((xy, z)), np.full(n, spec.heading), lean, np.zeros(n), ankle, fyaw, pitch,
                 toe_flat, stance, zmp_pt=zmp_pt, zmp_ref=ref)


def _jump(spec: SampleSpec, t: np.ndarray, sk: Skeleton, rng: np.random.Generator) -> _Plan:
    """Countermovement jump: crouch, push off, ballistic CoM flight (g), landing absorption."""
    dur = float(t[-1])
    n = t.shape[0]
    hc = _com_stand_height(sk)
    t_flight = 0.40 + 0.02 * rng.standard_normal()
    t_to = 0.45 * dur - 0.5 * t_flight
    t_land = t_to + t_flight
    v0 = 0.5 * _GRAVITY * t_flight  # takeoff vertical speed for a flight of t_flight [m/s]
    z_to = hc * 1.01  # CoM at take-off: legs extended, arms swung up
    h0 = hc * 0.985
    knots = np.array([0.0, t_to - 0.75, t_to - 0.3, t_to, t_land, t_land + 0.25, t_land + 0.8, dur + 1e-6])
    zs = np.array([h0, h0, h0 - spec.depth, z_to, z_to, h0 - 0.6 * spec.depth, h0, h0])
    dz = np.array([0.0, 0.0, 0.0, v0, -v0, 0.0, 0.0, 0.0])
    com_z = hermite(knots, zs, dz, t)
    fl = (t >= t_to) & (t < t_land)
    tau = t[fl] - t_to
    com_z[fl] = z_to + v0 * tau - 0.5 * _GRAVITY * tau**2
    fwd = np.array([math.cos(spec.heading), math.sin(spec.heading)])
    s = _smooth01((t - (t_to - 0.1)) / (t_flight + 0.2))
    xy = (spec.speed * s)[:, None] * fwd
    ivs = [[(0.0, t_to), (t_land, dur + 1.0)], [(0.0, t_to), (t_land, dur + 1.0)]]
    ankle, fyaw, pitch, toe_flat, stance, zmp_pt = _standing_feet(t, sk, spec.heading, ivs, xy)
    # ZMP: mid-foot, rolling toward the balls in the push-off and back from the heels after landing when the jump
    # goes forward (the CoM must be accelerated and braked by the feet).
    centre = zmp_pt.mean(axis=1)
    if spec.speed != 0.0:
        push = _smooth01((t - (t_to - 0.5)) / 0.4) * (t < t_to)
        brake = (1 - _smooth01((t - t_land) / 0.5)) * (t >= t_land)
        centre = centre + (0.06 * sk.scale_hint() * (push - brake) * np.sign(spec.speed))[:, None] * fwd
    u = np.where(fl, (t - t_to) / t_flight, 0.0)
    crouch = np.clip((h0 - com_z) / max(spec.depth, 1e-6), 0, 1.5)
    lean = 0.05 + 0.5 * crouch * (com_z < h0)
    return _Plan(np.column_stack((xy, com_z - (hc - sk.rest_pelvis_height_m))), np.full(n, spec.heading), lean,
                 np.zeros(n), ankle, fyaw, pitch, toe_flat, stance, zmp_pt=zmp_pt, zmp_ref=centre, com_z=com_z,
                 tuck=0.06 * np.sin(math.pi * u), clamp_swing=False)


def _leg_ik(plan: _Plan, sk: Skeleton, g0: np.ndarray, local: np.ndarray) -> None:
    """Fill hip/knee/ankle/toe local rotations (in ``local``, (T, 22, 4)) so the ankles reach the targets."""
    rest = sk.rest_joints_smpl
    for f in (0, 1):
        hip, knee, ank, toe = 1 + f, 4 + f, 7 + f, 10 + f
        hip_w = plan.pelvis + quat_rotate(g0, rest[hip] - rest[0])
        d = quat_rotate(quat_conj(g0), plan.ankle[:, f] - hip_w)
        u1, u2 = rest[knee] - rest[hip], rest[ank] - rest[knee]
        l1, l2 = float(np.linalg.norm(u1)), float(np.linalg.norm(u2))
        dist = np.clip(np.linalg.norm(d, axis=1), abs(l1 - l2) + 1e-3, 0.9995 * (l1 + l2))
        knee_ang = np.arccos(np.clip((dist**2 - l1**2 - l2**2) / (2 * l1 * l2), -1.0, 1.0))
        q_knee = _rx(knee_ang)
        v = u1 + quat_rotate(q_knee, u2)
        vn = v / np.linalg.norm(v, axis=1, keepdims=True)
        dn = d / np.linalg.norm(d, axis=1, keepdims=True)
        ax = np.cross(vn, dn)
        sn = np.linalg.norm(ax, axis=1, keepdims=True)
        ang = np.arctan2(sn, np.sum(vn * dn, axis=1, keepdims=True))
        q_min = rotvec_to_quat(ax * np.where(sn > 1e-12, ang / np.maximum(sn, 1e-12), 1.0))
        twist = np.remainder(plan.foot_yaw[:, f] - plan.yaw + np.pi, 2 * np.pi) - np.pi
        q_hip = quat_mul(rotvec_to_quat(dn * twist[:, None]), q_min)
        g_knee = quat_mul(quat_mul(g0, q_hip), q_knee)
        g_foot = _body_to_world(plan.foot_yaw[:, f], _rx(plan.foot_pitch[:, f]))
        local[:, hip], local[:, knee] = q_hip, q_knee
        local[:, ank] = quat_mul(quat_conj(g_knee), g_foot)
        local[:, toe] = _rx(np.where(plan.toe_flat[:, f], -plan.foot_pitch[:, f], 0.0))


def _clamp_pelvis_height(plan: _Plan, sk: Skeleton, g0: np.ndarray, dt: float) -> None:
    """Lower the pelvis where a grounded foot would be out of the leg's reach, smoothly."""
    rest = sk.rest_joints_smpl
    leg = sk.leg_length_m

    def zmax(frac: float) -> np.ndarray:
        out = np.full(plan.pelvis.shape[0], np.inf)
        for f in (0, 1):
            off = quat_rotate(g0, rest[1 + f] - rest[0])
            horiz = np.linalg.norm(plan.pelvis[:, :2] + off[:, :2] - plan.ankle[:, f, :2], axis=1)
            grounded = plan.stance[:, f] | plan.clamp_swing  # a swing leg must reach its target too
            reach = plan.ankle[:, f, 2] - off[:, 2] + np.sqrt(np.maximum((frac * leg) ** 2 - horiz**2, 0.0))
            out = np.where(grounded, np.minimum(out, reach), out)
        return out

    # The pelvis dips where needed (double support, mostly) as one smooth bump per dip: the reach deficit is
    # widened by a max filter and then Gaussian-smoothed, so the vertical CoM acceleration stays small
    # (walking: ~±2-3 m/s², Winter 2009); flight frames are left ballistic.
    deficit = np.maximum(plan.pelvis[:, 2] - zmax(_REACH_SOFT), 0.0)
    sigma = _DIP_SIGMA_S / dt
    deficit = gaussian_filter1d(maximum_filter1d(deficit, int(2 * 2.5 * sigma) + 1), sigma, mode="nearest")
    if not plan.clamp_swing:
        # Flights: the dip is linear in time across each flight, so the CoM parabola stays ballistic (z'' = -g).
        air = ~plan.stance.any(axis=1)
        n = air.shape[0]
        for s0, e0 in rowops.true_runs(air):
            i0, i1 = max(s0 - 1, 0), min(e0, n - 1)
            deficit[s0:e0] = np.interp(np.arange(s0, e0), [i0, i1], [deficit[i0], deficit[i1]])
    plan.pelvis[:, 2] = np.minimum(plan.pelvis[:, 2] - deficit, zmax(_REACH_HARD))


def _upper_body(spec: SampleSpec, plan: _Plan, t: np.ndarray, local: np.ndarray) -> None:
    """Spine, head and arms (local rotations of joints 3, 6, 9, 12, 15-21)."""
    n = t.shape[0]
    fwd = np.stack((np.cos(plan.yaw), np.sin(plan.yaw)), axis=1)
    lead = np.sum((plan.ankle[:, 0, :2] - plan.ankle[:, 1, :2]) * fwd, axis=1)  # > 0: left foot ahead [m]
    swing = spec.arm_swing * np.clip(lead / max(spec.step_length, 0.1), -1.0, 1.0)
    arm_l, arm_r = -swing, swing  # forward swing [rad], opposite to the leg of the same side
    down = np.full(n, 1.35)  # arms 77° below the T-pose: relaxed at the sides
    elbow = np.full(n, 0.25)
    if spec.kind == "jog":
        elbow[:] = 1.4
    if spec.kind == "squat":
        raise_ = plan.lean / max(plan.lean.max(), 1e-6) * 1.3
        arm_l = arm_r = raise_
        down = 1.35 * (1 - raise_ / 1.3) + 0.1
    if spec.kind == "jump":
        z = plan.pelvis[:, 2]
        dz = np.gradient(z, t)
        arm_l = arm_r = np.clip(-0.8 * (z.max() - z) / max(spec.depth, 1e-3) + 0.5 * dz, -0.9, 1.5) * \
            _smooth01(t / 0.5) * _smooth01((t[-1] - t) / 0.5)
    # Shoulders: lower the arm about body z, then swing it about body x (forward = negative x rotation).
    sh_l = quat_mul(_axis_q(0, -arm_l), _axis_q(2, -down))
    sh_r = quat_mul(_axis_q(0, -arm_r), _axis_q(2, down))
    el_l, el_r = _axis_q(1, -elbow), _axis_q(1, elbow)
    if spec.kind == "wave":
        # Right arm relaxed; left upper arm raised sideways, forearm up and waving side to side.
        up = 0.2 + 0.1 * np.sin(0.5 * t)
        env = _smooth01((t - 0.4) / 0.8) * _smooth01((t[-1] - 0.4 - t) / 0.8)
        sh_l = _axis_q(2, -down * (1 - env) + up * env)
        wave = (1.3 + spec.arm_swing * np.sin(2 * math.pi * 1.6 * t)) * env
        el_l = _axis_q(2, wave)
    local[:, 16], local[:, 17], local[:, 18], local[:, 19] = sh_l, sh_r, el_l, el_r
    # Spine counter-rotates the pelvis yaw oscillation of walking and keeps the head level.
    counter = -0.4 * swing * (spec.kind in ("walk", "jog"))
    for j, share in ((3, 0.3), (6, 0.35), (9, 0.35)):
        local[:, j] = quat_mul(_axis_q(1, counter * share), _axis_q(0, -0.15 * plan.lean * share))
    local[:, 12] = _axis_q(0, -0.3 * plan.lean)
    local[:, 15] = _axis_q(0, -0.3 * plan.lean)


def _com_stand_height(sk: Skeleton) -> float:
    """Height of the CoM above the floor in the standing rest pose [m]."""
    return float(segment_com(sk.rest_joints_smpl[None])[0, 1] - sk.floor_y)


def _zmp_reference(plan: _Plan, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ZMP reference (T, 2), tracking weight (T,) and flight mask (T,) from the stance plan.

    Single support: the ZMP point of the stance foot (weight 1). Double support: the load moves linearly in
    time from the foot that lifts off next to the one that has landed (weight 0.3: anywhere between the feet
    is balanced). Standing at the clip ends counts as half the load on each foot.
    """
    st = plan.stance
    n = t.shape[0]
    flight = ~st.any(axis=1)
    if plan.zmp_ref is not None:
        return plan.zmp_ref, np.where(flight, 0.0, 1.0), flight
    wl = np.where(st[:, 0] & ~st[:, 1], 1.0, 0.0)
    both = st.all(axis=1)
    for s0, e0 in rowops.true_runs(both):
        a = wl[s0 - 1] if s0 > 0 else 0.5
        b = wl[e0] if e0 < n else 0.5
        if s0 == 0 and e0 < n:
            a = 0.5
        u = (np.arange(s0, e0) - s0 + 1) / (e0 - s0 + 1)
        wl[s0:e0] = a + (b - a) * u
    assert plan.zmp_pt is not None
    ref = wl[:, None] * plan.zmp_pt[:, 0] + (1 - wl[:, None]) * plan.zmp_pt[:, 1]
    weight = np.where(flight, 0.0, np.where(both, 0.3, 1.0))
    return ref, weight, flight


def _pose(spec: SampleSpec, plan: _Plan, sk: Skeleton, t: np.ndarray, *, g0: np.ndarray,
          flight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Local joint rotations (T, 22, 4) for the plan's current pelvis, and the FK joint positions (T, 22, 3)."""
    n = t.shape[0]
    if plan.tuck is not None and flight.any():
        # Flight: the feet move with the pelvis (blend of take-off and landing offsets), with a small tuck.
        for s0, e0 in rowops.true_runs(flight):
            i0, i1 = max(s0 - 1, 0), min(e0, n - 1)
            r0 = plan.ankle[i0] - plan.pelvis[i0]
            r1 = plan.ankle[i1] - plan.pelvis[i1]
            u = ((np.arange(s0, e0) - i0) / max(i1 - i0, 1))[:, None, None]
            plan.ankle[s0:e0] = plan.pelvis[s0:e0, None] + _smooth01(u) * r1 + (1 - _smooth01(u)) * r0
            plan.ankle[s0:e0, :, 2] += plan.tuck[s0:e0, None]
    local = np.zeros((n, 22, 4))
    local[..., 0] = 1.0
    local[:, 0] = g0
    _leg_ik(plan, sk, g0, local)
    _upper_body(spec, plan, t, local)
    rest = np.asarray(sk.rest_joints_smpl)
    pos, _ = _chain(local, rest, sk.parents, plan.pelvis)
    # The rest frame is Y up; the world of the plan is Z up with the floor at 0 (root rotation carries it).
    return local, pos


def _clip(spec: SampleSpec, fps: float, sk: Skeleton, rng: np.random.Generator) -> dict[str, np.ndarray]:
    n = int(round(spec.duration_s * fps)) + 1
    t = np.arange(n) / fps
    dt = 1.0 / fps
    kind = spec.kind
    if kind == "walk":
        plan = _walk_like(spec, t, sk, rng, duty=0.58, clearance=0.07, heel=0.3, toe=0.5, run=False)
    elif kind == "jog":
        plan = _walk_like(spec, t, sk, rng, duty=0.38, clearance=0.12, heel=0.0, toe=0.3, run=True)  # mid-foot strike
        plan.clamp_swing = False
    elif kind == "turn":
        plan = _turn(spec, t, sk, rng)
    elif kind in ("stand", "wave"):
        plan = _stand(spec, t, sk, rng)
    elif kind == "squat":
        plan = _stand(spec, t, sk, rng, depth=spec.depth, reps=2)
    elif kind == "jump":
        plan = _jump(spec, t, sk, rng)
    else:
        raise ConfigError(f"sample {spec.name!r}: unknown kind {kind!r}; valid: stand, walk, turn, jog, squat, "
                          "jump, wave")
    g0 = _body_to_world(plan.yaw, quat_mul(_rx(plan.lean), _axis_q(2, -plan.roll)))
    ref, weight, flight = _zmp_reference(plan, t)
    z_nominal = plan.pelvis[:, 2].copy()
    # Fixed point: pose -> whole-body CoM offset from the pelvis -> LIPM CoM plan -> pelvis = CoM - offset.
    for it in range(_ITERATIONS + 1):
        if plan.clamp_z:
            _clamp_pelvis_height(plan, sk, g0, dt)
        local, pos = _pose(spec, plan, sk, t, g0=g0, flight=flight)
        if it == _ITERATIONS:
            break
        com = segment_com(pos)
        off = com - plan.pelvis
        cz = com[:, 2] if plan.com_z is None else plan.com_z
        k = cz / np.maximum(_GRAVITY + second_difference(cz, dt), 0.5)
        c_xy = plan_com_xy(dt, ref, weight, k, flight)
        plan.pelvis[:, :2] = c_xy - off[:, :2]
        plan.pelvis[:, 2] = z_nominal if plan.com_z is None else plan.com_z - off[:, 2]
    poses = np.zeros((n, 156))
    poses[:, :66] = quat_to_rotvec(local).reshape(n, 66)
    # Relaxed hands: fingers curled 0.25 rad towards the palm (about z; thumbs straight).
    curl = np.zeros((2, 5, 3, 3))
    curl[0, :4, :, 2], curl[1, :4, :, 2] = -0.25, 0.25
    poses[:, 66:] = curl.reshape(90)
    trans = plan.pelvis - sk.rest_joints_smpl[0]
    return {
        "poses": poses,
        "trans": trans,
        "betas": np.zeros(16),
        "gender": np.array("neutral"),
        "mocap_framerate": np.array(float(fps)),
    }


def sample_clips(fps: float = SAMPLE_FPS, *, seed: int = 0, height_m: float = REFERENCE_HEIGHT_M,
                 specs: Sequence[SampleSpec] = DEFAULT_SPECS) -> dict[str, dict[str, np.ndarray]]:
    """Generate the procedural sample clips as AMASS-layout arrays.

    Args:
        fps: frame rate of the generated clips [Hz] (AMASS-like 120 by default).
        seed: seed of the small per-clip variations (cadence, sway phase, flight time).
        height_m: body height of the built-in skeleton the clips are planned on [m].
        specs: which clips (see :data:`DEFAULT_SPECS`; ``dataclasses.replace`` one to vary speed, step length,
            arm swing, ...).

    Returns:
        {name: {"poses" (T, 156), "trans" (T, 3), "betas" (16,), "gender", "mocap_framerate"}}, in spec order.
        With zero betas, FK on ``builtin_skeleton(height_m)`` keeps planted feet on the floor (z = 0 at the sole).

    Raises:
        ConfigError: bad fps, height or spec.
    """
    if not (math.isfinite(fps) and 10.0 <= fps <= 1000.0):
        raise ConfigError(f"sample_clips: fps must be in [10, 1000] Hz, got {fps!r}")
    sk = builtin_skeleton(height_m)
    out: dict[str, dict[str, np.ndarray]] = {}
    for i, spec in enumerate(specs):
        if not (0.5 <= spec.duration_s <= 60.0):
            raise ConfigError(f"sample {spec.name!r}: duration_s must be in [0.5, 60] s, got {spec.duration_s}")
        if spec.name in out:
            raise ConfigError(f"sample names must be unique, {spec.name!r} repeats")
        rng = np.random.default_rng([seed, i])
        out[spec.name] = _clip(spec, fps, sk, rng)
    return out


def varied_specs(count: int, *, seed: int = 0) -> tuple[SampleSpec, ...]:
    """``count`` randomised variants of the walking/jogging/turning clips (speed, step length, arm swing, heading),
    for more diverse training data than :data:`DEFAULT_SPECS`."""
    rng = np.random.default_rng(seed)
    base = [s for s in DEFAULT_SPECS if s.kind in ("walk", "jog", "turn", "squat", "jump")]
    out = []
    for k in range(count):
        b = base[k % len(base)]
        out.append(replace(
            b, name=f"{b.name}_v{k:02d}", speed=b.speed * rng.uniform(0.8, 1.2),
            step_length=b.step_length * rng.uniform(0.85, 1.15), arm_swing=b.arm_swing * rng.uniform(0.5, 1.5),
            heading=float(rng.uniform(-math.pi, math.pi)), turn_rad=b.turn_rad * rng.uniform(0.7, 1.3),
            depth=b.depth * rng.uniform(0.8, 1.2)))
    return tuple(out)


def write_samples(out_dir: str | Path, *, fps: float = SAMPLE_FPS, seed: int = 0,
                  specs: Sequence[SampleSpec] = DEFAULT_SPECS) -> list[Path]:
    """Write the sample clips as ``out_dir/<name>_poses.npz`` (atomic writes); returns the paths in order.

    Raises:
        ConfigError: ``out_dir`` is an existing file, or a folder that cannot be created or written.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out}: --out exists and is not a folder (the sample clips go into a folder)")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"{out}: cannot create the output folder ({exc.strerror or exc})") from None
    if not os.access(out, os.W_OK):
        raise ConfigError(f"{out}: the output folder is not writable")
    paths = []
    for name, arrays in sample_clips(fps, seed=seed, specs=specs).items():
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        path = out / f"{name}_poses.npz"
        atomic_write_bytes(path, buf.getvalue())
        paths.append(path)
        _LOG.debug("wrote %s (%d frames)", path, arrays["poses"].shape[0])
    return paths
