"""Built-in procedural sample motions in AMASS layout (stand, walks, turns, jog, squat, jumps, arm wave).

Each clip is planned in Cartesian space, then turned into SMPL joint rotations: a pelvis trajectory (position,
heading, lean) and a footstep plan (stance intervals with the foot planted, swing arcs in between, heel-strike and
toe-off roll in walking) are solved with an analytic two-bone leg IK on the built-in skeleton
(:func:`gbc_mj.human.skeleton.builtin_skeleton`). Planted feet therefore do not slide when the clip is FK'd with that
skeleton; flight phases exist only in the jog and the jumps. The upper body (spine lean and counter-rotation, arm
swing, head) is added procedurally. Everything is deterministic for a given seed.

The arrays follow the AMASS npz layout: ``poses`` (T, 156) float64 axis-angle, ``trans`` (T, 3) [m], ``betas``
(16,), ``gender``, ``mocap_framerate`` [Hz].
"""

from __future__ import annotations

import io
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter1d

from gbc_mj.errors import ConfigError
from gbc_mj.human.skeleton import REFERENCE_HEIGHT_M, Skeleton, builtin_skeleton
from gbc_mj.io.atomic import atomic_write_bytes
from gbc_mj.transforms import QUAT_SMPL_TO_ROBOT, quat_conj, quat_mul, quat_rotate, quat_to_rotvec, rotvec_to_quat

_LOG = logging.getLogger(__name__)

SAMPLE_FPS = 120.0  # AMASS clips are mostly captured at 120 Hz
_GRAVITY = 9.81  # [m/s²]
_HEEL_BACK = 0.05  # heel contact point behind the ankle joint [m at 1.70 m] (Winter: heel ~0.03H behind)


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
    SampleSpec("walk", "walk", 6.0, speed=1.2, step_length=0.62, arm_swing=0.3),
    SampleSpec("walk_slow", "walk", 5.0, speed=0.7, step_length=0.45, arm_swing=0.15, heading=0.5),
    SampleSpec("walk_fast", "walk", 5.0, speed=1.6, step_length=0.72, arm_swing=0.45, heading=-1.0),
    SampleSpec("walk_curve", "walk", 6.0, speed=1.0, step_length=0.55, arm_swing=0.25, turn_rad=1.6),
    SampleSpec("walk_backward", "walk", 4.0, speed=-0.6, step_length=0.4, arm_swing=0.15, heading=2.0),
    SampleSpec("turn_left", "turn", 4.0, turn_rad=math.pi / 2, arm_swing=0.1),
    SampleSpec("turn_right", "turn", 3.5, turn_rad=-math.pi, arm_swing=0.1, heading=1.0),
    SampleSpec("jog", "jog", 4.0, speed=2.4, step_length=0.85, arm_swing=0.5),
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


def _stance_intervals(t: np.ndarray, t_a: float, t_b: float, period: float, duty: float,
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


def _feet_plan(t: np.ndarray, sk: Skeleton, pelvis_xy: np.ndarray, yaw: np.ndarray,
               intervals: Sequence[Sequence[tuple[float, float]]], clearance: float,
               heel_rad: float, toe_rad: float, width: float) -> tuple[np.ndarray, ...]:
    """Ankle targets, foot yaw/pitch, toe-flat and stance flags from stance intervals of both feet."""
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
    for f, ivs in enumerate(intervals):
        side = 1.0 if f == 0 else -1.0
        plants = []
        typical = max((b - a for a, b in ivs[1:-1]), default=0.0)
        for k, (a, b) in enumerate(ivs):
            tm = 0.5 * (max(a, t[0]) + min(b, t[-1]))
            if k == len(ivs) - 1 and k > 0 and typical > 0:
                tm = min(tm, a + 0.5 * typical)  # the last step lands like the others, not at the final stop
            i = int(np.clip(np.searchsorted(t, tm), 0, n - 1))
            left = np.array([-math.sin(yaw[i]), math.cos(yaw[i])])
            xy = pelvis_xy[i] + side * width * left
            plants.append((np.array([xy[0], xy[1], ankle_h]), float(yaw[i])))
        for k, (a, b) in enumerate(ivs):
            (pa, ya) = plants[k]
            m = (t >= a) & (t < b)
            if not m.any():
                continue
            stance[m, f] = True
            dur = b - a
            u = (t[m] - a) / max(dur, 1e-9)
            first, last = k == 0, k == len(ivs) - 1
            # Heel rock over the first 15 % of stance, toe rock over the last 25 % (Perry, Gait Analysis 1992).
            th = np.where(u < 0.15, -heel_rad * (1 - _smooth01(u / 0.15)), 0.0) if not first else 0.0 * u
            tt = np.where(u > 0.75, toe_rad * _smooth01((u - 0.75) / 0.25), 0.0) if not last else 0.0 * u
            p = th + tt
            q = _body_to_world(np.full(u.shape, ya), _rx(p))
            heel_w = pa + quat_rotate(_body_to_world(np.array(ya), _rx(np.array(0.0))), heel_off)
            toe_w = pa + quat_rotate(_body_to_world(np.array(ya), _rx(np.array(0.0))), toe_off)
            an = np.tile(pa, (u.shape[0], 1))
            hm, tm_ = p < 0, p > 0
            an[hm] = heel_w - quat_rotate(q[hm], heel_off)
            an[tm_] = toe_w - quat_rotate(q[tm_], toe_off)
            ankle[m, f] = an
            fyaw[m, f] = ya
            pitch[m, f] = p
            toe_flat[m, f] = tm_
        for k in range(len(ivs) - 1):  # swing from the end of stance k to the start of stance k + 1
            a, b = ivs[k][1], ivs[k + 1][0]
            m = (t >= a) & (t < b)
            if not m.any():
                continue
            u = (t[m] - a) / (b - a)
            w = _smooth01(u)[:, None]
            # Lift-off and touch-down states equal the ends of the neighbouring stance phases.
            p0, p1 = toe_rad, -heel_rad
            pa, ya = plants[k]
            pb, yb = plants[k + 1]
            q0 = _body_to_world(np.array(ya), _rx(np.array(p0)))
            q1 = _body_to_world(np.array(yb), _rx(np.array(p1)))
            base = _body_to_world(np.array(ya), _rx(np.array(0.0)))
            a0 = pa + quat_rotate(base, toe_off) - quat_rotate(q0, toe_off)
            base = _body_to_world(np.array(yb), _rx(np.array(0.0)))
            a1 = pb + quat_rotate(base, heel_off) - quat_rotate(q1, heel_off)
            an = (1 - w) * a0 + w * a1
            an[:, 2] += clearance * 16.0 * u**2 * (1 - u) ** 2
            ankle[m, f] = an
            dyaw = math.remainder(yb - ya, 2 * math.pi)
            fyaw[m, f] = ya + dyaw * w[:, 0]
            pitch[m, f] = p0 + (p1 - p0) * w[:, 0]
    return ankle, fyaw, pitch, toe_flat, stance


def _walk_like(spec: SampleSpec, t: np.ndarray, sk: Skeleton, rng: np.random.Generator, *,
               duty: float, clearance: float, heel: float, toe: float, bob: float) -> _Plan:
    """Walks, curved walks, backward walks and the jog: ramp up, cyclic gait, ramp down."""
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
    ivs = [_stance_intervals(t, t_a, t_b, period, duty, 0.5), _stance_intervals(t, t_a, t_b, period, duty, 0.0)]
    backward = spec.speed < 0
    ankle, fyaw, pitch, toe_flat, stance = _feet_plan(
        t, sk, xy, yaw, ivs, clearance, 0.0 if backward else heel, 0.0 if backward else toe, width)
    # Lateral sway toward the stance foot and a small vertical bob (pelvis lowest at mid-stance when running).
    w = gaussian_filter1d(stance.astype(float), 0.08 / dt, axis=0)
    left = np.stack((-np.sin(yaw), np.cos(yaw)), axis=1)
    sway = 0.025 * (w[:, 0] - w[:, 1]) * env
    z0 = sk.rest_pelvis_height_m * 0.985
    z = z0 - bob * env * (w[:, 0] + w[:, 1] - 1.0)
    pelvis = np.column_stack((xy + sway[:, None] * left, z))
    lean = (0.04 * abs(spec.speed) + 0.02 * np.sign(spec.speed)) * env
    return _Plan(pelvis, yaw, lean, 0.03 * (w[:, 1] - w[:, 0]) * env, ankle, fyaw, pitch, toe_flat, stance)


def _turn(spec: SampleSpec, t: np.ndarray, sk: Skeleton, rng: np.random.Generator) -> _Plan:
    dur = float(t[-1])
    t_a, t_b = 0.4, dur - 0.4
    yaw = spec.heading + spec.turn_rad * _smooth01((t - t_a) / (t_b - t_a))
    xy = np.zeros((t.shape[0], 2))
    n_steps = max(2, int(round(abs(spec.turn_rad) / 0.45)))
    period = (t_b - t_a) / (n_steps / 2 + 0.5)
    ivs = [_stance_intervals(t, t_a, t_b, period, 0.6, 0.0), _stance_intervals(t, t_a, t_b, period, 0.6, 0.5)]
    if spec.turn_rad < 0:
        ivs.reverse()  # lead with the foot on the turning side
    width = float(sk.rest_joints_smpl[1, 0])
    ankle, fyaw, pitch, toe_flat, stance = _feet_plan(t, sk, xy, yaw, ivs, 0.06, 0.0, 0.0, width)
    z = np.full(t.shape, sk.rest_pelvis_height_m * 0.98)
    return _Plan(np.column_stack((xy, z)), yaw, np.full(t.shape, 0.03), np.zeros_like(t), ankle, fyaw, pitch,
                 toe_flat, stance)


def _standing_feet(t: np.ndarray, sk: Skeleton, heading: float,
                   ivs: Sequence[Sequence[tuple[float, float]]]) -> tuple[np.ndarray, ...]:
    n = t.shape[0]
    return _feet_plan(t, sk, np.zeros((n, 2)), np.full(n, heading), ivs, 0.0, 0.0, 0.0,
                      float(sk.rest_joints_smpl[1, 0]) + 0.02)


def _stand(spec: SampleSpec, t: np.ndarray, sk: Skeleton, rng: np.random.Generator, *,
           depth: float = 0.0, reps: int = 0) -> _Plan:
    """Standing (weight shifts) and squats: both feet planted throughout."""
    n, dur = t.shape[0], float(t[-1])
    ivs = [[(0.0, dur + 1.0)], [(0.0, dur + 1.0)]]
    ankle, fyaw, pitch, toe_flat, stance = _standing_feet(t, sk, spec.heading, ivs)
    h0 = sk.rest_pelvis_height_m
    ph = 2 * math.pi * t / dur
    fwd = np.array([math.cos(spec.heading), math.sin(spec.heading)])
    left = np.array([-math.sin(spec.heading), math.cos(spec.heading)])
    if reps:
        # Each rep: down and up with a short pause at the bottom (raised-cosine profile).
        u = np.clip((t - 0.5) / (dur - 1.0), 0, 1) * reps
        d = 0.5 * (1 - np.cos(2 * math.pi * u)) * depth * h0
        back = -0.45 * d  # hips move back as they lower (keeps the centre of mass over the feet)
        lean = 1.2 * d / h0
        xy = back[:, None] * fwd
        z = h0 * 0.99 - d
    else:
        xy = (0.03 * np.sin(ph + rng.uniform(0, 1)))[:, None] * left + (0.01 * np.sin(2 * ph))[:, None] * fwd
        z = h0 * 0.995 - 0.004 * (1 + np.sin(2 * ph))
        lean = np.full(n, 0.02)
    plan = _Plan(np.column_stack((xy, z)), np.full(n, spec.heading), lean, np.zeros(n), ankle, fyaw, pitch,
                 toe_flat, stance)
    return plan


def _jump(spec: SampleSpec, t: np.ndarray, sk: Skeleton, rng: np.random.Generator) -> _Plan:
    """Countermovement jump: crouch, push off, ballistic flight, landing absorption."""
    from scipy.interpolate import CubicHermiteSpline

    dur = float(t[-1])
    h0 = sk.rest_pelvis_height_m * 0.985
    t_flight = 0.40 + 0.02 * rng.standard_normal()
    t_to = 0.45 * dur - 0.5 * t_flight
    t_land = t_to + t_flight
    v0 = 0.5 * _GRAVITY * t_flight  # takeoff vertical speed for a flight of t_flight [m/s]
    z_to = sk.rest_pelvis_height_m * 0.995
    knots = np.array([0.0, t_to - 0.75, t_to - 0.3, t_to, t_land, t_land + 0.25, t_land + 0.8, dur])
    zs = np.array([h0, h0, h0 - spec.depth, z_to, z_to, h0 - 0.6 * spec.depth, h0, h0])
    dz = np.array([0.0, 0.0, 0.0, v0, -v0, 0.0, 0.0, 0.0])
    z = CubicHermiteSpline(knots, zs, dz)(np.clip(t, 0, dur))
    fl = (t >= t_to) & (t < t_land)
    tau = t[fl] - t_to
    z[fl] = z_to + v0 * tau - 0.5 * _GRAVITY * tau**2
    fwd = np.array([math.cos(spec.heading), math.sin(spec.heading)])
    s = _smooth01((t - (t_to - 0.1)) / (t_flight + 0.2))
    xy = (spec.speed * s)[:, None] * fwd
    ivs = [[(0.0, t_to), (t_land, dur + 1.0)], [(0.0, t_to), (t_land, dur + 1.0)]]
    n = t.shape[0]
    ankle, fyaw, pitch, toe_flat, stance = _feet_plan(
        t, sk, xy, np.full(n, spec.heading), ivs, 0.0, 0.0, 0.0, float(sk.rest_joints_smpl[1, 0]) + 0.02)
    # In flight the feet follow the pelvis (legs nearly straight) with a small tuck.
    u = tau / t_flight
    ankle[fl, :, 2] += (z[fl] - z_to)[:, None] + 0.06 * np.sin(math.pi * u)[:, None]
    crouch = np.clip((h0 - z) / max(spec.depth, 1e-6), 0, 1.5)
    lean = 0.05 + 0.5 * crouch * (z < h0)
    return _Plan(np.column_stack((xy, z)), np.full(n, spec.heading), lean, np.zeros(n), ankle, fyaw, pitch,
                 toe_flat, stance, clamp_swing=False)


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
    ankle_h = float(rest[7, 1] - sk.floor_y)
    leg = sk.leg_length_m

    def zmax(frac: float) -> np.ndarray:
        out = np.full(plan.pelvis.shape[0], np.inf)
        for f in (0, 1):
            off = quat_rotate(g0, rest[1 + f] - rest[0])
            horiz = np.linalg.norm(plan.pelvis[:, :2] + off[:, :2] - plan.ankle[:, f, :2], axis=1)
            grounded = plan.stance[:, f] | (plan.clamp_swing & (plan.ankle[:, f, 2] < ankle_h + 0.03))
            reach = plan.ankle[:, f, 2] - off[:, 2] + np.sqrt(np.maximum((frac * leg) ** 2 - horiz**2, 0.0))
            out = np.where(grounded, np.minimum(out, reach), out)
        return out

    z = np.minimum(plan.pelvis[:, 2], zmax(0.985))
    z = gaussian_filter1d(z, 0.03 / dt, mode="nearest")
    plan.pelvis[:, 2] = np.minimum(z, zmax(0.995))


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


def _clip(spec: SampleSpec, fps: float, sk: Skeleton, rng: np.random.Generator) -> dict[str, np.ndarray]:
    n = int(round(spec.duration_s * fps)) + 1
    t = np.arange(n) / fps
    kind = spec.kind
    if kind == "walk":
        plan = _walk_like(spec, t, sk, rng, duty=0.58, clearance=0.07, heel=0.3, toe=0.5, bob=0.0)
    elif kind == "jog":
        plan = _walk_like(spec, t, sk, rng, duty=0.38, clearance=0.12, heel=0.1, toe=0.3, bob=-0.04)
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
    if plan.clamp_z:
        _clamp_pelvis_height(plan, sk, g0, 1.0 / fps)
    local = np.zeros((n, 22, 4))
    local[..., 0] = 1.0
    local[:, 0] = g0
    _leg_ik(plan, sk, g0, local)
    _upper_body(spec, plan, t, local)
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
    """Write the sample clips as ``out_dir/<name>_poses.npz`` (atomic writes); returns the paths in spec order."""
    out = Path(out_dir)
    paths = []
    for name, arrays in sample_clips(fps, seed=seed, specs=specs).items():
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        path = out / f"{name}_poses.npz"
        atomic_write_bytes(path, buf.getvalue())
        paths.append(path)
        _LOG.debug("wrote %s (%d frames)", path, arrays["poses"].shape[0])
    return paths
