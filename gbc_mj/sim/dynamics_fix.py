"""Dynamics correction: move the root so the whole-body ZMP stays inside the support polygon (issue 18).

Runs after the contact fix (stance soles flat and still on z = 0) and the self-collision step, before the
replay. Z-up world, SI units, wxyz quaternions, time on axis 0 (:mod:`gbc_mj.conventions`).

1. **Stance** from the motion itself: a foot supports where its lowest sole point is within
   ``stance_height_m`` of z = 0 and it moves slower than ``stance_speed_mps``; the support polygon of a frame
   is the convex hull of those soles' points on the floor (the leg chains' ``sole_pts``).
2. **Multibody ZMP** of every frame as the checks get it: the centre of pressure on z = 0 of the root wrench
   of ``mj_rne`` with finite-difference qvel/qacc (one kinematics + RNE pass over the input, ~9 µs/frame).
3. **Shift** δ(t) of the root, horizontal: the bodies above the legs translate rigidly by δ, so their share
   of the ZMP moves *exactly* linearly, ΔZMP = a(t)·δ − b(t)·δ̈ with a = m_u(c̈_uz + g)/F_z and
   b = m_u·c_uz/F_z (a cart-table model with time-varying coefficients; the legs' share is the factor ``κ``,
   the mass fraction of each leg body that moves with the hip). δ solves one banded least-squares problem
   over the whole clip: |δ|² + τ_v²|δ̇|² + τ_a⁴|δ̈|² plus a stiff squared-hinge penalty on every row the
   predicted ZMP crosses: the support polygon's edges (inset by the margin); in single support on a flat sole
   the yaw rows of its contact wrench cone (Caron et al. 2015; the ZMP where friction holds the yaw moment,
   :func:`yaw_rows`); opt-in, the band the stance ankle's effort limits allow, |τ| = F_z·|n·(z − a)|. It is
   solved by semi-smooth Newton with a line search, each step one banded Cholesky; airborne frames get δ̈ = 0
   only (the flight stays ballistic). The legs follow to first order (J·Δq = −δ per foot) while the rounds
   search and are then re-solved by the contact fix's leg IK with every foot's world pose held; the ZMP and
   the wrench after a shift are the checks' own ``mj_rne`` of the new state, and the problem is solved again
   around it until every stance ZMP lies inside its rows by the margin: Yamane & Nakamura's dynamics filter
   idea on the cart-table model.
4. **Bounded**: a clip whose shift would exceed ``max_shift_m`` gets that shift scaled down to the bound (the
   same smooth shape, a partial correction) and ``converged = False`` with the shift it would need. The reach
   of a leg is kept by lowering the root a little where a held foot would be out of reach.

Only clips whose ZMP leaves the inset polygon are changed; frames shifted less than ``min_shift_m`` keep
their joints, so a clip already inside comes back with identical arrays.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from scipy.linalg import solveh_banded

from gbc_mj import rowops
from gbc_mj.derivatives import finite_difference
from gbc_mj.errors import ConfigError
from gbc_mj.post.contact_fix import (
    ContactFixConfig,
    LegChain,
    leg_chains,
    reach_deficit,
    smooth_max,
    sole_world,
    solve_leg_restart,
)
from gbc_mj.robot.kinematics import buffer_address, kinematics_bytes, mjdata_span, raw_bytes, scratch_data
from gbc_mj.robot.model import CompiledRobot
from gbc_mj.sim.contacts import SupportPolygons, support_distance, support_polygons
from gbc_mj.sim.dynamics import qacc_from_qvel, qvel_from_qpos, rne_to_inverse
from gbc_mj.transforms import cross3, quat_rotate, quat_to_mat
from gbc_mj.types import RobotMotion

_MIN_FZ_FRAC = 0.05  # |F_z| below 5 % of m·g: no ZMP (as gbc_mj.sim.dynamics: near flight)
_MAX_LOWERING_M = 0.1  # [m] the most a root shift may lower the root to keep a held foot in reach


@dataclass(frozen=True)
class DynamicsFixConfig:
    """Settings of :func:`correct_dynamics` (SI units)."""

    enabled: bool = True
    # ZMP kept this far inside the support polygon [m]: the checks' ZMP is this stage's own (mj_rne), so it
    # covers the linearised legs' error (~1 mm) and leaves the contact-wrench LP (yaw friction) some room
    zmp_margin_m: float = 0.01
    max_shift_m: float = 0.10  # larger root displacements are not applied (issue 18: max <= 10 cm accepted)
    # outer rounds (QP -> first-order legs -> ZMP; the leg IK once inside or in the last round): with the yaw
    # rows a 4th round (it refreshes them from the first exact wrench) took G1 g105_walk_straight's unbalanced
    # fraction from 0.033 to 0; with the ankle rows 6 took its torque ratio 1.06 -> 1.00, and 10 changed no
    # real clip's verdict
    iterations: int = 6
    tol_m: float = 1e-3  # converged when every stance ZMP is inside by zmp_margin_m - tol_m
    # regularisation of the shift: |δ|² + τ_v²|δ̇|² + τ_a⁴|δ̈|² per frame. τ_a penalises the fast root
    # oscillations that would move the ZMP through -b·δ̈ with a tiny displacement (jerky torques); 0.12 s
    # keeps a walk's ~0.9 Hz lateral sway cheap (τ_a·ω ~ 0.7) and 3 Hz wiggles expensive (~2.3)
    vel_time_s: float = 0.2
    acc_time_s: float = 0.12
    zmp_weight: float = 1e4  # squared-hinge weight of a ZMP constraint violation, relative to |δ|² (stiff)
    flight_weight: float = 1e3  # airborne frames: δ̈ = 0 weight, relative to the τ_a⁴|δ̈|² term
    extra_margin_m: float = 0.002  # the QP aims this much deeper than the margin (linear-model error)
    # a foot supports where its lowest sole point is within this of the floor [m], the simulator's contact
    # band (ReplayConfig.contact_tol_m): the feet the checks see in contact. Stance soles sit at 0 +- 1 mm,
    # but a foot the leg cannot reach floats up to ~8 mm (sample walk_fast) and a rolling one tilts; its sole
    # points this close to the floor span its support polygon ...
    stance_height_m: float = 0.01
    # ... where it moves slower than this towards its previous or next frame [m/s]: planted feet are still to
    # ~0.01 m/s, a stance foot the legs cannot hold slides at up to ~0.2 m/s (walk_fast) and still carries the
    # body; a swing foot in the touch-down ramp frame (7.5 mm up) moves at ~0.4 m/s
    stance_speed_mps: float = 0.3
    min_shift_m: float = 1e-5  # frames shifted less than this keep their joints and root (no IK there)
    # a foot the leg IK leaves farther than this from its held pose [m] gets no shift at that frame (faded in
    # and out): H1's 5-dof legs cannot keep a foot's full pose under a lateral shift (median 1.3 mm off on the
    # clips tried, 77 mm at the worst frame unguarded); 5 mm instead of 3 let H1's ZMP-outside fraction after
    # fall from 0.21 to 0.17 (G1 unchanged)
    hold_tol_m: float = 3e-3
    # ... or one of its sole points farther than this up or down [m]: a tilt H1's 5-dof legs trade for the
    # held position. Judged by the position alone, fair_running's soles went 4.6 cm into the floor (1.9 before
    # the shift) and pymo_walk_figure8 lost its flight check on H1; 3 mm here also stopped the shift on good
    # G1 frames (balance fraction 0.02 -> 0.09 on asf_walk_circle), 8 mm keeps a sole point in the 1 cm
    # contact band
    hold_sole_m: float = 8e-3
    # in single support the ZMP also stays where the stance ankle's effort can hold it, |τ| =
    # F_z·|n·(z − a)| <= ankle_effort_frac·effort for leg hinges within ankle_height_m of the floor (G1:
    # 35 N·m over ~400 N is 8.7 cm from the ankle, its toe edge 13.5 cm ahead). With the shift QP solved to
    # its minimum these rows work (before, with rows that could only join, they asked for 7 cm shifts and
    # were off by default): real G1 walk/turn clips' torque ratio g105_walk_straight 1.57 -> 0.96 (accepted,
    # shift 3.5 cm mean), asf_walk_circle 1.44 -> 1.26, g105_walk_turn_left 1.41 -> 1.31, the rest at most
    # -0.02; H1 unchanged (its 5-dof legs cannot hold a foot under the shift these rows need, so a clip falls
    # back to the polygon's rows). 0.8 instead of 0.85: g105_walk_straight 1.00 -> 0.96; it leaves the
    # horizontal force's lever (anchor height x |F_xy|) and the foot's own dynamics
    ankle_limits: bool = True
    ankle_effort_frac: float = 0.8
    ankle_height_m: float = 0.15
    # in single support on a flat (rectangular) sole the ZMP also stays where friction can hold the yaw moment:
    # the yaw rows of the rectangle's contact wrench cone (Caron et al. 2015), linear in the ZMP for the input's
    # horizontal force and yaw moment. Without them the correction parks the ZMP at the polygon's margin,
    # where the yaw capacity μ·F_z·(X − |u| + Y − |v|) is smallest: G1 g105_walk_straight kept 40 of 151
    # frames without a contact force, all single support with the yaw moment beyond that capacity
    yaw_rows: bool = True
    reach_margin: float = 0.985  # a held foot beyond this fraction of the straight leg lowers the root
    reach_smooth_s: float = 0.25  # that lowering is max-filtered and smoothed over this time [s]

    def __post_init__(self) -> None:
        if not self.zmp_margin_m >= 0 or not self.max_shift_m > 0:
            raise ConfigError(f"DynamicsFixConfig: zmp_margin_m must be >= 0 and max_shift_m > 0 [m], got "
                              f"{self.zmp_margin_m}, {self.max_shift_m}")
        if int(self.iterations) < 1:
            raise ConfigError(f"DynamicsFixConfig.iterations must be >= 1, got {self.iterations}")
        if not (self.hold_tol_m > 0 and self.hold_sole_m > 0):
            raise ConfigError(f"DynamicsFixConfig: hold_tol_m and hold_sole_m must be > 0 [m], got "
                              f"{self.hold_tol_m}, {self.hold_sole_m}")
        if min(self.vel_time_s, self.acc_time_s, self.zmp_weight, self.flight_weight) < 0:
            raise ConfigError(f"DynamicsFixConfig: vel_time_s, acc_time_s, zmp_weight, flight_weight must be "
                              f">= 0, got {self.vel_time_s}, {self.acc_time_s}, {self.zmp_weight}, "
                              f"{self.flight_weight}")


# ------------------------------------------------------------------------------------------- body model
@dataclass(frozen=True)
class _Bodies:
    """Inertial data of the robot's bodies, split into the legs (per chain, root side first) and the rest."""

    mass: np.ndarray  # (B,) [kg], body 0 (world) excluded: index b-1 <-> body b
    inertia: np.ndarray  # (B, 3) principal inertia [kg m²]
    ipos: np.ndarray  # (B, 3) CoM in the body frame [m]
    imat: np.ndarray  # (B, 3, 3) inertial frame -> body frame
    legs: tuple[np.ndarray, ...]  # per chain: body ids (0-based into the arrays above), root side first
    upper: np.ndarray  # ids of every other body (root included): they translate rigidly with the root
    kappa: float  # (m_upper + Σ_legs m_i·s_i) / m_upper: effective moved mass of a root shift with feet held
    gravity: float  # [m/s²]


def _bodies(robot: CompiledRobot) -> _Bodies:
    """The :class:`_Bodies` of ``robot``, built once per robot (``robot.derived``)."""
    return robot.derived.get(_make_bodies)


def _make_bodies(robot: CompiledRobot) -> _Bodies:
    model = robot.model
    nb = int(model.nbody)
    mass = np.asarray(model.body_mass[1:], dtype=np.float64)
    legs = [ch.body_ids - 1 for ch in leg_chains(robot)]  # indices into the arrays without the world body
    in_leg = np.zeros(nb - 1, dtype=bool)
    for ids in legs:
        in_leg[ids] = True
    upper = np.flatnonzero(~in_leg)
    # share of each leg body's CoM motion when the hip moves and the foot is held: its distance from the foot
    # along the hip-foot line, in the default pose (zero joints: only a fraction, so rough is fine)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    moved = 0.0
    for ids in legs:
        hip = np.asarray(data.xanchor[int(model.body_jntadr[ids[0] + 1])])
        foot = np.asarray(data.xpos[ids[-1] + 1])
        axis = hip - foot
        s = np.clip((data.xipos[ids + 1] - foot) @ axis / max(float(axis @ axis), 1e-9), 0.0, 1.0)
        moved += float(mass[ids] @ s)
    m_u = float(mass[upper].sum())
    return _Bodies(mass, np.asarray(model.body_inertia[1:], dtype=np.float64),
                   np.asarray(model.body_ipos[1:], dtype=np.float64),
                   quat_to_mat(np.asarray(model.body_iquat[1:], dtype=np.float64)), tuple(legs), upper,
                   (m_u + moved) / max(m_u, 1e-9), float(np.linalg.norm(model.opt.gravity)))


def _rne_pass(robot: CompiledRobot, qpos: np.ndarray, dt: float
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Inverse dynamics of (T, Q) states as the replay and the checks compute it (finite-difference qvel/qacc,
    ``mj_kinematics`` + ``mj_comPos`` + ``mj_comVel`` + ``mj_rne``, contacts off): the Newton-Euler sums
    [F_z, N_x, N_y] (T, 3) of the root wrench (:func:`_ne_sums`' convention: ZMP = (N_x, N_y) / F_z), the
    body CoMs (T, B, 3) [m] (``xipos``, world body dropped), and the root wrench itself: force (T, 3) [N] and
    moment about the world origin (T, 3) [N·m]."""
    model = robot.model
    qvel = qvel_from_qpos(model, qpos, dt)
    qacc = qacc_from_qvel(qvel, dt)
    data = scratch_data(model)
    src = raw_bytes(buffer_address(data.xipos), data.xipos.nbytes)
    t, nb = qpos.shape[0], int(model.nbody)
    xip = np.empty((t, data.xipos.nbytes), dtype=np.uint8)
    rne = np.empty((t, model.nv))
    dq, dv, da = data.qpos, data.qvel, data.qacc
    kin, compos, comvel, rne_f = mujoco.mj_kinematics, mujoco.mj_comPos, mujoco.mj_comVel, mujoco.mj_rne
    for i in range(t):
        dq[:] = qpos[i]
        dv[:] = qvel[i]
        da[:] = qacc[i]
        kin(model, data)
        compos(model, data)
        comvel(model, data)
        rne_f(model, data, 1, rne[i])
        xip[i] = src
    qfrc = rne_to_inverse(model, qpos, qvel, qacc, rne)
    adr = int(model.jnt_dofadr[int(model.body_jntadr[robot.root_body_id])])
    force = qfrc[:, adr:adr + 3]
    moment = quat_rotate(qpos[:, 3:7], qfrc[:, adr + 3:adr + 6]) + np.cross(qpos[:, :3], force)  # about 0
    sums = np.stack((force[:, 2], -moment[:, 1], moment[:, 0]), axis=1)
    return sums, xip.view(np.float64).reshape(t, nb, 3)[:, 1:], np.ascontiguousarray(force), moment


def _body_frames(model: mujoco.MjModel, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``mj_kinematics`` of every row of ``qpos`` (T, Q): body CoMs (T, B, 3) [m] and inertial frames
    (T, B, 3, 3) (MuJoCo's ``xipos``/``ximat``, world body dropped), one byte copy out per frame."""
    data = scratch_data(model)
    lo, n, (_, off_mat) = mjdata_span(data, "xipos", "ximat")
    (out,) = kinematics_bytes(model, data, qpos, ((lo, n),))
    t, nb = qpos.shape[0], int(model.nbody)
    pos = out[:, :nb * 24].view(np.float64).reshape(t, nb, 3)[:, 1:]
    mat = out[:, off_mat:off_mat + nb * 72].view(np.float64).reshape(t, nb, 3, 3)[:, 1:]
    return np.ascontiguousarray(pos), np.ascontiguousarray(mat)


def _spin_momentum(mat: np.ndarray, inertia: np.ndarray, dt: float) -> np.ndarray:
    """Σ_k R_k·I_k·ω_k (T, 3) [kg m²/s]: the bodies' spin angular momentum about their own CoMs, world frame.

    Body-frame ω from the skew part of Rᵀ·Ṙ with Ṙ by :func:`finite_difference` (central; first order in the
    rotation per frame: sin(|ω|·dt)/dt, 0.2 % low at 5 rad/s and 50 Hz), written out component-wise: numpy's
    batched 3x3 products cost more than this arithmetic. (T, K, 3, 3) frames, (K, 3) principal inertias.
    """
    d = finite_difference(mat, dt)

    def a(i: int, j: int) -> np.ndarray:  # (Rᵀ·Ṙ)[i, j] = col_i(R)·col_j(Ṙ)
        return (mat[..., 0, i] * d[..., 0, j] + mat[..., 1, i] * d[..., 1, j] + mat[..., 2, i] * d[..., 2, j])

    lb = inertia * np.stack((0.5 * (a(2, 1) - a(1, 2)), 0.5 * (a(0, 2) - a(2, 0)), 0.5 * (a(1, 0) - a(0, 1))),
                            axis=-1)
    return (mat * lb[..., None, :]).sum(axis=-1).sum(axis=1)


def _ne_sums(mass: np.ndarray, inertia: np.ndarray, pos: np.ndarray, mat: np.ndarray, *, dt: float,
             g: float) -> np.ndarray:
    """(T, 3) Newton-Euler sums of a set of bodies: [F_z, N_x, N_y] with ZMP = (N_x, N_y) / F_z.

    F_z = Σ m(z̈ + g) [N]; N_x = Σ m(x(z̈ + g) − z·ẍ) − L̇_y, N_y = Σ m(y(z̈ + g) − z·ÿ) + L̇_x [N·m], with
    L = Σ R·I·Rᵀ·ω the bodies' spin angular momentum. Inputs: (K,) masses, (K, 3) principal inertias,
    (T, K, 3) CoMs and (T, K, 3, 3) inertial frames.
    """
    acc = finite_difference(finite_difference(pos, dt), dt)
    az = acc[..., 2] + g
    x, y, z = pos[..., 0], pos[..., 1], pos[..., 2]
    ld = finite_difference(_spin_momentum(mat, inertia, dt), dt)
    return np.stack(((az * mass).sum(1), ((x * az - z * acc[..., 0]) * mass).sum(1) - ld[:, 1],
                     ((y * az - z * acc[..., 1]) * mass).sum(1) + ld[:, 0]), axis=1)


def _leg_frames(ch: LegChain, bd: _Bodies, ids: np.ndarray, root_p: np.ndarray, root_r: np.ndarray, *,
                q: np.ndarray, hinges: list | None = None) -> tuple[np.ndarray, np.ndarray]:
    """CoMs (T, K, 3) and inertial frames (T, K, 3, 3) of one leg's bodies by the chain FK
    (:meth:`LegChain.walk`, every body kept). ``hinges``: a list that gets
    (anchor (T, 3), axis (T, 3), body index) of every hinge, chain order (= ``ch.cols``)."""
    cp, cr = [], []
    for (k, p, r, hs), b in zip(ch.walk(root_p, root_r, q), ids, strict=True):
        if hinges is not None:
            hinges.extend((a_w, rowops.matvec_const(r_before, axis), k) for a_w, r_before, axis in hs)
        cp.append(p + rowops.matvec_const(r, bd.ipos[b]))
        cr.append(rowops.matmul_const(r, bd.imat[b]))
    return np.stack(cp, axis=1), np.stack(cr, axis=1)


# ------------------------------------------------------------------------------------------- stance, support
def planted_feet(chains: tuple[LegChain, ...], feet: list[tuple[np.ndarray, np.ndarray]], dt: float,
                 cfg: DynamicsFixConfig) -> tuple[np.ndarray, SupportPolygons]:
    """Planted feet (T, F) and each frame's support polygon (hull of the planted soles' points on the floor).

    Planted: the foot's lowest sole point within ``stance_height_m`` of z = 0 and its body origin slower than
    ``stance_speed_mps`` towards its previous or its next frame; its support points are its sole points within
    ``stance_height_m`` of the floor.
    Planted feet hold still, so the hull is found once per run of frames with the same planted feet and the
    same support points (within 0.5 mm of the run's first frame), not per frame.
    """
    t = feet[0][0].shape[0]
    planted = np.zeros((t, len(chains)), dtype=bool)
    soles, ons = [], []
    for i, (ch, (p, r)) in enumerate(zip(chains, feet, strict=True)):
        sole = sole_world(p, r, ch.sole_pts)  # (T, P, 3)
        low = rowops.amin(sole[..., 2])
        step = rowops.norm(np.diff(p, axis=0)) / dt  # a planted run's first/last frame is still on one side
        speed = np.minimum(np.r_[step[:1], step], np.r_[step, step[-1:]])
        planted[:, i] = (np.abs(low) <= cfg.stance_height_m) & (speed <= cfg.stance_speed_mps)
        soles.append(sole[..., :2])
        ons.append(planted[:, i][:, None] & (sole[..., 2] <= cfg.stance_height_m))
    sole_xy = np.concatenate(soles, axis=1)  # (T, P_all, 2)
    on = np.concatenate(ons, axis=1)  # (T, P_all)
    start = np.r_[True, (on[1:] != on[:-1]).any(axis=1)]
    rep = np.maximum.accumulate(np.where(start, np.arange(t), 0))  # each frame's run start
    dev = np.where(on, np.abs(sole_xy - sole_xy[rep]).max(axis=-1), 0.0).max(axis=1)
    own = (dev > 5e-4) | start  # frames that get their own hull (run starts and frames that moved)
    rep = np.maximum.accumulate(np.where(own, np.arange(t), 0))
    has = on.any(axis=1)
    keys = np.flatnonzero(own & has)
    f, k = np.nonzero(on[keys])
    sp_own = support_polygons(sole_xy[keys[f], k], keys[f], t)
    stance = np.flatnonzero(has)
    idx = np.searchsorted(sp_own.frames, rep[stance])
    return planted, SupportPolygons(stance, sp_own.edge_a[idx], sp_own.edge_d[idx], sp_own.degenerate[idx], t)


def _half_planes(poly: SupportPolygons, margin: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inset half-planes n·z <= h of the non-degenerate hulls: frame (R,), outward unit normal (R, 2) and
    h (R,) [m]."""
    ok = ~poly.degenerate
    e, a = poly.edge_d[ok], poly.edge_a[ok]
    ln = np.sqrt((e ** 2).sum(-1))
    n = np.stack((e[..., 1], -e[..., 0]), axis=-1) / np.maximum(ln, 1e-12)[..., None]
    h = (n * a).sum(-1) - margin
    frame = np.repeat(poly.frames[ok], e.shape[1])
    keep = ln.reshape(-1) > 1e-9
    return frame[keep], n.reshape(-1, 2)[keep], h.reshape(-1)[keep]


# ------------------------------------------------------------------------------------------- the shift QP
def _band_of(op: Any, t: int, half: int) -> np.ndarray:
    """(T, 2·half + 1) band of a linear operator on (T,) signals whose rows reach at most ``half`` frames:
    column ``half + o`` of row t is its coefficient of frame t + o. Found with 2·half + 1 probes (combs of
    unit impulses 2·half + 1 apart: each row sees exactly one impulse of each comb)."""
    w = 2 * half + 1
    out = np.zeros((t, w))
    rows = np.arange(t)
    for r in range(w):
        e = np.zeros(t)
        e[r::w] = 1.0
        y = op(e)
        o = (r - rows + half) % w - half  # the offset of this comb's impulse in row t's window
        ok = (rows + o >= 0) & (rows + o < t)
        out[rows[ok], half + o[ok]] = y[ok]
    return out


def _wide_acc(x: np.ndarray, dt: float) -> np.ndarray:
    """d²x/dt² as the checks get it: :func:`finite_difference` applied twice (rows reach ±2 frames)."""
    return finite_difference(finite_difference(x, dt), dt)


def _regulariser_band(t: int, dt: float, air: np.ndarray, cfg: DynamicsFixConfig) -> np.ndarray:
    """(T, 9) band (offsets -4..4) of |δ|² + τ_v²|δ̇|² + τ_a⁴|δ̈|² (+ the flight rows' wide δ̈²), per axis:
    the operator δ -> δ + τ_v²·D1ᵀD1·δ + τ_a⁴·D2ᵀD2·δ (+ DWᵀ·S_air·DW·δ) with D1, D2 forward differences."""

    def d1t(y: np.ndarray) -> np.ndarray:  # adjoint of np.diff (T) -> (T - 1)
        return np.r_[-y[:1], -np.diff(y), y[-1:]]

    kv, ka = cfg.vel_time_s ** 2 / dt ** 2, cfg.acc_time_s ** 4 / dt ** 4
    kf = cfg.flight_weight * cfg.acc_time_s ** 4

    # the shift starts and ends at rest: its first and last velocities weigh as much as a flight's δ̈ (free
    # ends would let the QP ride the cart-table's unstable mode: a shift that runs off at the clip ends)
    wv = np.full(t - 1, kv)
    wv[:1] = wv[t - 2:] = kv * cfg.flight_weight

    def op(e: np.ndarray) -> np.ndarray:
        out = e + d1t(wv * np.diff(e)) + ka * d1t(d1t(np.diff(e, 2)))
        if air.any():  # Σ_air (DW δ)_t²: DW rows reach ±2, so DWᵀ·S·DW reaches ±4
            out = out + kf * _wide_acc_t(np.where(air, _wide_acc(e, dt), 0.0), dt)
        return out

    return _band_of(op, t, 4)


def _wide_acc_t(y: np.ndarray, dt: float) -> np.ndarray:
    """Adjoint of :func:`_wide_acc` (its transpose applied to y (T,)): FDᵀ·FDᵀ·y."""
    return _fd_t(_fd_t(y, dt), dt)


def _fd_t(y: np.ndarray, dt: float) -> np.ndarray:
    """Transpose of :func:`finite_difference`'s (T, T) matrix applied to y (T,)."""
    t = y.shape[0]
    out = np.zeros(t)
    out[0] -= y[0] / dt
    out[1] += y[0] / dt
    out[t - 2] -= y[t - 1] / dt
    out[t - 1] += y[t - 1] / dt
    out[:t - 2] -= 0.5 * y[1:t - 1] / dt
    out[2:] += 0.5 * y[1:t - 1] / dt
    return out


def _solve_shift(reg_band: np.ndarray, stencil: np.ndarray, rows: tuple[np.ndarray, np.ndarray, np.ndarray],
                 *, offset: np.ndarray, cfg: DynamicsFixConfig, active: np.ndarray | None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Shift δ (T, 2) minimising Σ δᵀ·reg·δ + w Σ_rows max(0, n·(offset + ΔZMP(δ))_frame − h)².

    ΔZMP(δ)_t = Σ_o stencil[t, 2 + o]·δ_{t+o} (o = -2..2). Semi-smooth Newton on this convex, piecewise
    quadratic objective: each step solves the quadratic of the current active rows (the rows violated at the
    current δ) by one banded Cholesky (frames interleaved x0, y0, x1, ...: half bandwidth 9, LAPACK's upper
    band storage ``ab[9 + i - j, j] = A[i, j]``), then a backtracking line search on the true objective
    takes as much of the step as lowers it. It stops at the minimiser (a full step whose violated rows are
    the rows it was solved with). A row that is active is a two-sided spring (n·z = h), so the set must be
    re-read from the violations each step: letting rows only join (as before) pulled the ZMP onto opposite
    rows of a frame at once, and with the yaw rows' diamonds the solution missed its own rows by up to 5 cm
    where a 2 cm shift meets them all (G1 g105_walk_straight). ``active`` warm-starts the first step's set
    (from δ = 0). Returns (δ, the final active rows).
    """
    frame, normal, h = rows
    t = offset.shape[0]
    w = cfg.zmp_weight
    rhs_all = h - (normal * offset[frame]).sum(1)
    active = (rhs_all < 0) if active is None else active.copy()
    ab_reg = np.zeros((10, 2 * t))
    for k in range(5):  # the regulariser: the same band on x and y, blocks r·I
        for c in range(2):
            ab_reg[9 - 2 * k, 2 * k + c::2] = reg_band[:t - k, 4 + k]
    pairs = [(o, o2, stencil[:, 2 + o] * stencil[:, 2 + o2]) for o in range(-2, 3) for o2 in range(o, 3)]
    nxx, nxy, nyy = normal[:, 0] ** 2, normal[:, 0] * normal[:, 1], normal[:, 1] ** 2

    def row_lhs(d: np.ndarray) -> np.ndarray:
        return (normal * _apply_stencil(stencil, d)[frame]).sum(1)

    def hinge(lhs_: np.ndarray) -> float:
        v = np.maximum(lhs_ - rhs_all, 0.0)
        return float(w * (v @ v))

    delta = np.zeros((t, 2))
    lhs = np.zeros(rhs_all.size)
    f_now = hinge(lhs)
    for _ in range(60):
        fa = frame[active]
        wts = [np.bincount(fa, weights=w * v[active], minlength=t) for v in (nxx, nxy, nyy)]
        wsym = {(0, 0): wts[0], (0, 1): wts[1], (1, 0): wts[1], (1, 1): wts[2]}
        ut = np.stack([np.bincount(fa, weights=w * rhs_all[active] * normal[active, c], minlength=t)
                       for c in range(2)], axis=1)
        rhs = np.zeros((t, 2))
        for o in range(-2, 3):  # frame t's ZMP row reaches frames t + o
            lo, hi = max(0, -o), min(t, t - o)
            rhs[lo + o:hi + o] += stencil[lo:hi, 2 + o, None] * ut[lo:hi]
        ab = ab_reg.copy()
        for o, o2, pr in pairs:  # block (t + o, t + o2) += stencil_o·stencil_o2·W_t
            k = o2 - o
            lo, hi = max(0, -o), min(t, t - o2)
            for c in range(2):
                for c2 in range(2):
                    if k == 0 and c > c2:
                        continue
                    j0 = 2 * (lo + o2) + c2
                    ab[9 - 2 * k - c2 + c, j0:j0 + 2 * (hi - lo):2] += pr[lo:hi] * wsym[(c, c2)][lo:hi]
        cand = solveh_banded(ab, rhs.reshape(-1), check_finite=False).reshape(t, 2)
        # backtracking on the objective along the step, which is a quadratic plus the hinge there: the
        # regulariser's terms and the rows' slopes once, then each trial α costs one pass over the rows
        step, alpha = cand - delta, 1.0
        r_d, r_s = _band_apply(reg_band, delta), _band_apply(reg_band, step)
        q0, q1, q2 = float((delta * r_d).sum()), 2.0 * float((delta * r_s).sum()), float((step * r_s).sum())
        slope = row_lhs(step)
        while True:  # the step of a wrong active set may overshoot
            f_trial = q0 + alpha * (q1 + alpha * q2) + hinge(lhs + alpha * slope)
            if f_trial <= f_now or alpha < 1e-4:
                break
            alpha *= 0.5
        delta, f_now, lhs = delta + alpha * step, f_trial, lhs + alpha * slope
        new = lhs > rhs_all
        done = alpha == 1.0 and np.array_equal(new, active)
        active = new
        if done:
            break
    return delta, active


# ------------------------------------------------------------------------------------------- the stage
def multibody_zmp(robot: CompiledRobot, motion: RobotMotion) -> np.ndarray:
    """(T, 2) whole-body ZMP on z = 0 [m] of a motion: the centre of pressure of its ``mj_rne`` root wrench
    (finite-difference qvel/qacc, as the replay and the checks), nan where F_z < 5 % of m·g."""
    bd = _bodies(robot)
    qpos = np.asarray(robot.qpos_from(motion.root_pos_w, motion.root_quat_w, motion.joint_pos),
                      dtype=np.float64)
    return _zmp(_rne_pass(robot, qpos, motion.dt)[0], float(bd.mass.sum()) * bd.gravity)


def newton_euler_zmp(robot: CompiledRobot, motion: RobotMotion) -> np.ndarray:
    """(T, 2) the same ZMP by Newton-Euler on the body trajectories (CoMs and inertial frames differenced):
    the model this stage moves the legs' share with; equal to :func:`multibody_zmp` up to O(dt²) terms."""
    bd = _bodies(robot)
    qpos = np.asarray(robot.qpos_from(motion.root_pos_w, motion.root_quat_w, motion.joint_pos),
                      dtype=np.float64)
    pos, mat = _body_frames(robot.model, qpos)
    return _zmp(_ne_sums(bd.mass, bd.inertia, pos, mat, dt=motion.dt, g=bd.gravity), float(bd.mass.sum())
                * bd.gravity)


def _zmp(s: np.ndarray, weight: float) -> np.ndarray:
    ok = s[:, 0] >= _MIN_FZ_FRAC * weight
    z = s[:, 1:] / np.where(ok, s[:, 0], 1.0)[:, None]
    z[~ok] = np.nan
    return z


def _shift_wrench(m: float, c: np.ndarray, cdd: np.ndarray, d: np.ndarray, *, dt: float, g: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Change of the root wrench, force (T, 3) [N] and moment about the world origin (T, 3) [N·m], when a rigid
    body set (mass ``m`` [kg], CoM ``c`` (T, 3), its acceleration ``cdd``) translates by d (T, 3) [m]: the
    floor supplies m·(c̈ + g) at the CoM, so ΔF = m·d̈ and ΔM = m·(c × d̈ + d × (c̈ + g) + d × d̈), exact."""
    dd = _wide_acc(d, dt)
    acc = cdd + np.array([0.0, 0.0, g])
    return m * dd, m * (cross3(c, dd) + cross3(d, acc) + cross3(d, dd))


def _shift_upper(m_u: float, c_u: np.ndarray, cdd_u: np.ndarray, d: np.ndarray, *, dt: float, g: float
                 ) -> np.ndarray:
    """Change (T, 3) of the Newton-Euler sums [F_z, N_x, N_y] of a rigid body set (mass ``m_u`` [kg], CoM
    ``c_u`` (T, 3) and its acceleration ``cdd_u``) translated by d (T, 3) [m]: exact, closed form (the
    :func:`_shift_wrench` change in the sums' convention: F_z, −M_y, M_x)."""
    df, dm = _shift_wrench(m_u, c_u, cdd_u, d, dt=dt, g=g)
    return np.stack((df[:, 2], -dm[:, 1], dm[:, 0]), axis=1)


@dataclass(frozen=True)
class _Clip:
    """What the rounds of one clip share: the input, its feet and supports, the upper body's Newton-Euler
    sums."""

    robot: CompiledRobot
    bd: _Bodies
    chains: tuple[LegChain, ...]
    dt: float
    q0: np.ndarray  # (T, N) input joints
    root0: np.ndarray  # (T, 3) input root position [m]
    root_r: np.ndarray  # (T, 3, 3) root orientation (kept)
    feet: list[tuple[np.ndarray, np.ndarray]]  # per foot: held world pose (T, 3), (T, 3, 3)
    hips: list[np.ndarray]  # per foot: the hip anchor (T, 3) [m] of the input
    planted: np.ndarray  # (T, F)
    support: SupportPolygons
    s_base: np.ndarray  # (T, 3) Newton-Euler sums [F_z, N_x, N_y] of the input's root wrench (mj_rne)
    m_u: float  # the upper body's (everything but the legs) mass [kg]
    c_u: np.ndarray  # (T, 3) its CoM [m]
    cdd_u: np.ndarray  # (T, 3) the CoM's acceleration [m/s²]
    # per leg of the input (see _with_legs): body CoMs (T, K, 3), inertial frames (T, K, 3, 3) and hinges
    # [(anchor (T, 3), axis (T, 3), body index)] by the chain FK
    legs0: tuple[tuple[np.ndarray, np.ndarray, list], ...] = ()
    # the input's root wrench (mj_rne): force (T, 3) [N] and moment about the world origin (T, 3) [N·m]
    force0: np.ndarray | None = None
    moment0: np.ndarray | None = None
    root_q: np.ndarray | None = None  # (T, 4) root orientation, wxyz (kept)

    @property
    def weight(self) -> float:
        return float(self.bd.mass.sum()) * self.bd.gravity

    def distance(self, zmp: np.ndarray, stance: np.ndarray) -> np.ndarray:
        """(T,) signed ZMP distance to the support polygon [m] (> 0 outside) in stance frames, else nan."""
        return np.where(stance, support_distance(self.support, np.nan_to_num(zmp)), np.nan)


def _clip(robot: CompiledRobot, motion: RobotMotion, cfg: DynamicsFixConfig) -> _Clip:
    chains = leg_chains(robot)
    bd = _bodies(robot)
    dt = motion.dt
    q0 = np.asarray(motion.joint_pos, dtype=np.float64)
    root0 = np.asarray(motion.root_pos_w, dtype=np.float64)
    root_r = np.ascontiguousarray(quat_to_mat(np.asarray(motion.root_quat_w, dtype=np.float64)))
    fk0 = [ch.fk(root0, root_r, q0) for ch in chains]
    feet = [(p, r) for p, r, _, _ in fk0]
    planted, support = planted_feet(chains, feet, dt, cfg)
    # the input's inverse dynamics exactly as the checks get it; the shift's effect is added to it
    qpos = np.asarray(robot.qpos_from(root0, motion.root_quat_w, q0), dtype=np.float64)
    s_base, pos, force0, moment0 = _rne_pass(robot, qpos, dt)
    u = bd.upper
    m_u = float(bd.mass[u].sum())
    c_u = (pos[:, u] * bd.mass[u, None]).sum(1) / m_u
    return _Clip(robot, bd, chains, dt, q0, root0, root_r, feet, [h for _, _, _, h in fk0], planted, support,
                 s_base, m_u, c_u, _wide_acc(c_u, dt), force0=force0, moment0=moment0,
                 root_q=np.asarray(motion.root_quat_w, dtype=np.float64))


def _with_legs(clip: _Clip) -> _Clip:
    """``clip`` with the input legs' body frames and hinges (one chain FK pass; only clips that get a shift
    need them)."""
    frames = []
    for ch, ids in zip(clip.chains, clip.bd.legs, strict=True):
        hinges: list = []
        lp, lm = _leg_frames(ch, clip.bd, ids, clip.root0, clip.root_r, q=clip.q0, hinges=hinges)
        frames.append((lp, lm, hinges))
    return dataclasses.replace(clip, legs0=tuple(frames))


def correct_dynamics(robot: CompiledRobot, motion: RobotMotion, cfg: DynamicsFixConfig | None = None, *,
                     friction_mu: float = 0.8) -> RobotMotion:
    """Shift the root so the whole-body ZMP lies inside the support polygon by a margin in every stance frame.

    Args:
        robot: the ``CompiledRobot`` (hinge legs from the root body to each foot body).
        motion: a motion after the contact fix (planted feet flat and still on z = 0), robot dof order.
        cfg: settings.
        friction_mu: the friction pyramid's coefficient at each sole vertex, the checks' (``CheckConfig.
            friction_mu``): the yaw rows' (``DynamicsFixConfig.yaw_rows``).

    Returns:
        A new :class:`RobotMotion` with ``root_pos_w`` shifted (x, y; z lowered only where a held foot would
        be out of reach) and the leg joints re-solved so every foot keeps its world pose; the other joints,
        orientation and timing untouched. ``meta["dynamics_fix"]`` records plain JSON numbers (no timings:
        the report carries it): ``shift_mean_cm`` / ``shift_max_cm`` (the root displacement applied),
        ``needed_shift_max_cm`` (the unbounded shift's max), the ZMP-outside fractions (outside the polygon /
        inside by less than the margin) and max distance [m] over the stance frames before/after,
        ``converged``, ``iterations``, the largest leg joint change [rad] and foot residual [m].
        A clip already inside (or with ``enabled`` False) comes back with its arrays unchanged.

    Raises:
        ConfigError: the motion's joints differ from the robot's.
    """
    cfg = cfg or DynamicsFixConfig()
    if tuple(motion.dof_names) != tuple(robot.dof_names):
        raise ConfigError(f"correct_dynamics: motion dof_names {motion.dof_names} differ from robot "
                          f"{robot.name!r}'s {robot.dof_names}")
    info: dict[str, Any] = {"enabled": bool(cfg.enabled), "applied": False}
    if not cfg.enabled or motion.num_frames < 5:
        return motion.replace(meta={**motion.meta, "dynamics_fix": info})
    clip = _clip(robot, motion, cfg)
    zmp0 = _zmp(clip.s_base, clip.weight)
    stance = clip.planted.any(axis=1) & np.isfinite(zmp0[:, 0])
    sd0 = clip.distance(zmp0, stance)
    info.update(_stats("before", sd0, stance, cfg), stance_fraction=float(clip.planted.any(axis=1).mean()),
                degenerate_support_fraction=float(clip.support.degenerate.sum() / max(int(stance.sum()), 1)))
    if not (stance & (sd0 > -cfg.zmp_margin_m + cfg.tol_m)).any():
        info.update(_stats("after", sd0, stance, cfg), converged=True, iterations=0,
                    shift_mean_cm=0.0, shift_max_cm=0.0, needed_shift_max_cm=0.0,
                    root_lowering_max_cm=0.0, max_leg_joint_change_rad=0.0, max_foot_residual_m=0.0)
        return motion.replace(meta={**motion.meta, "dynamics_fix": info})
    try:
        clip = _with_legs(clip)
        legs = _Legs(clip, tilt_scale=cfg.hold_tol_m / cfg.hold_sole_m)
        root_p, q, sd, resid, rounds = _rounds(clip, legs, zmp0, stance, cfg, mu=friction_mu)
        if rounds["needed_shift_max_cm"] > cfg.max_shift_m * 100 and (rounds["ankle_rows"]
                                                                      or rounds["ankle_double_frames"]):
            # the ankle-effort band can ask for more than the bound (real clips: 6 of 17 on G1) where the
            # polygon alone does not: then the polygon alone, the torque check's verdict left to the check
            root_p, q, sd, resid, rounds = _rounds(clip, legs, zmp0, stance, cfg, mu=friction_mu, ankles=False)
    except np.linalg.LinAlgError as exc:  # pragma: no cover - a degenerate clip: leave it as it is, say why
        info.update(_stats("after", sd0, stance, cfg), converged=False, iterations=0, error=str(exc))
        return motion.replace(meta={**motion.meta, "dynamics_fix": info})
    shift = rowops.norm(root_p - clip.root0)
    cols = np.concatenate([c.cols for c in clip.chains])
    info.update(_stats("after", sd, stance, cfg), **rounds,
                shift_mean_cm=float(shift.mean() * 100), shift_max_cm=float(shift.max() * 100),
                root_lowering_max_cm=float(max(0.0, (clip.root0[:, 2] - root_p[:, 2]).max()) * 100),
                max_leg_joint_change_rad=float(np.abs(q[:, cols] - clip.q0[:, cols]).max()),
                max_foot_residual_m=resid)
    return motion.replace(joint_pos=q, root_pos_w=root_p, meta={**motion.meta, "dynamics_fix": info})


@dataclass
class _Rows:
    """The ZMP rows n·z <= h of a clip's judged frames: the support polygon's (inset), the yaw rows of the
    current root wrench (``DynamicsFixConfig.yaw_rows``) and the ankle-effort rows (bound τ/F_z per round)."""

    clip: _Clip
    cfg: DynamicsFixConfig
    judged: np.ndarray  # (T,) the constrained frames
    base: tuple[np.ndarray, np.ndarray, np.ndarray]
    ankle: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    mu: float
    support: tuple[np.ndarray, np.ndarray, np.ndarray] = ()  # type: ignore[assignment]
    soles: list[_Sole] = dataclasses.field(default_factory=list)
    double: _DoubleFeet | None = None
    double_rows: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def __post_init__(self) -> None:
        self.support = self.base
        if self.cfg.yaw_rows:
            self.soles = _single_soles(self.clip, self.judged, self.cfg.stance_height_m)

    def with_wrench(self, force: np.ndarray | None, moment: np.ndarray | None, *, exact: bool = True) -> None:
        """The polygon's rows, and those of the wrench (force, moment about the origin) if asked: the yaw rows
        of single support and the ankle rows of double support. The latter (a hull per frame, and only F_z
        moves them) are rebuilt from ``exact`` wrenches only; the linear rounds' refresh keeps them."""
        if force is None or moment is None:
            self.support = self.base
            return
        inset = self.cfg.zmp_margin_m + self.cfg.extra_margin_m
        parts = [self.base]
        if self.cfg.yaw_rows:
            parts.append(_yaw_rows_of(self.soles, force, moment, mu=self.mu, margin=inset,
                                      min_fz=_MIN_FZ_FRAC * self.clip.weight))
        if self.double is not None:
            if exact or self.double_rows is None:
                self.double_rows = _double_rows(self.double, force[:, 2], frac=self.cfg.ankle_effort_frac,
                                                margin=inset, t=self.clip.q0.shape[0])
            parts.append(self.double_rows)
        self.support = tuple(np.concatenate([p[k] for p in parts]) for k in range(3))  # type: ignore

    def rows(self, fz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every row for the vertical forces ``fz`` (T,) [N] (the ankle rows' bound is τ_max/F_z)."""
        af, an, ac, at = self.ankle
        fz = np.maximum(fz, _MIN_FZ_FRAC * self.clip.weight)
        return (np.concatenate((self.support[0], af)), np.concatenate((self.support[1], an)),
                np.concatenate((self.support[2], ac + at / fz[af] - self.cfg.extra_margin_m)))

    def outside(self, zmp: np.ndarray, fz: np.ndarray) -> bool:
        """Some judged frame's ZMP is inside one of its rows by less than the margin (less ``tol_m``)."""
        f, n, h = self.rows(fz)
        v = (n * np.nan_to_num(zmp)[f]).sum(1) - h
        return bool((v > self.cfg.extra_margin_m + self.cfg.tol_m).any())

    @property
    def extra_count(self) -> int:
        """Rows beyond the polygon's: the yaw rows and the double-support ankle rows."""
        return int(self.support[0].size - self.base[0].size)


def _rows(clip: _Clip, legs: _Legs, stance: np.ndarray, cfg: DynamicsFixConfig, *, mu: float, ankles: bool
          ) -> _Rows:
    t = clip.q0.shape[0]
    frame, normal, h = _half_planes(clip.support, cfg.zmp_margin_m + cfg.extra_margin_m)
    # every stance frame is constrained, the clip's first and last too: their one-sided differences are the
    # checks' as well, and since the shift QP finds its true minimiser (_solve_shift) they cost millimetres
    # (G1 g105_walk_straight: 4 of its 13 unbalanced frames were its end frames, left alone until now)
    judged = stance.copy()
    sel = judged[frame]
    ankle = _ankle_rows(clip, legs, judged if ankles and cfg.ankle_limits else np.zeros(t, dtype=bool), cfg)
    out = _Rows(clip, cfg, judged, (frame[sel], normal[sel], h[sel]), ankle, mu,
                double=_double_feet(clip, legs, judged, cfg) if ankles and cfg.ankle_limits else None)
    out.with_wrench(clip.force0, clip.moment0)
    return out


def _held_legs(clip: _Clip, legs: _Legs, delta: np.ndarray, cfg: DynamicsFixConfig
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The leg IK of a root shift with every foot held; frames whose foot it cannot hold (5-dof legs, straight
    knees) lose their shift, faded in and out. Returns (shift (T, 3), joints (T, N), foot error (T,) [m])."""
    q, resid = legs.exact(delta)
    lost = resid > cfg.hold_tol_m
    if lost.any():
        near = smooth_max(lost.astype(np.float64), int(round(cfg.reach_smooth_s / clip.dt)))
        keep = 1.0 - np.clip(2.0 * near, 0.0, 1.0)
        keep[lost] = 0.0
        delta = delta * keep[:, None]
        q, resid = legs.exact(delta)
    return delta, q, resid


def _rounds(clip: _Clip, legs: _Legs, zmp0: np.ndarray, stance: np.ndarray, cfg: DynamicsFixConfig, *,
            mu: float, ankles: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, dict[str, Any]]:
    """The outer rounds (QP on the linear model -> legs -> multibody ZMP) until every stance ZMP is inside.

    The legs follow the shift to first order (feet held: J·Δq = −δ) while the rounds search; the exact leg IK
    runs once the ZMP of that is inside (or in the last round), and its ZMP and wrench, the checks' own
    ``mj_rne`` of the new state, decide. The yaw rows of a round take the last exact wrench plus the upper
    body's exact change under the shift since (:func:`_shift_wrench`). Returns
    root positions (T, 3), joints (T, N), the final ZMP distances (T,), the largest foot position error [m]
    of those joints and the round figures.
    """
    t, dt, bd = clip.q0.shape[0], clip.dt, clip.bd
    rows = _rows(clip, legs, stance, cfg, mu=mu, ankles=ankles)
    reg_band = _regulariser_band(t, dt, ~clip.planted.any(axis=1), cfg)  # airborne frames: δ̈ = 0
    dw = _band_of(lambda e: _wide_acc(e, dt), t, 2)  # (T, 5): the checks' d²/dt² stencil
    delta = np.zeros((t, 3))
    q, zmp, fz, resid = clip.q0, zmp0, clip.s_base[:, 0], np.zeros(t)
    corr = np.zeros((t, 2))  # exact − linearised-legs ZMP at the last exact evaluation
    needed, converged, act, it = 0.0, False, None, 0
    sd = clip.distance(zmp0, stance)
    exact = (delta, clip.force0, clip.moment0)  # the shift of the last exact evaluation and its root wrench
    for it in range(1, int(cfg.iterations) + 1):
        # F_z at or below the ZMP threshold (a round can take a near-flight frame there): the map of the
        # threshold, not an unbounded one (b ~ 1/F_z would swamp the banded Cholesky)
        fz = np.maximum(fz, _MIN_FZ_FRAC * clip.weight)
        stencil = -(bd.kappa * clip.m_u * clip.c_u[:, 2] / fz)[:, None] * dw
        stencil[:, 2] += bd.kappa * clip.m_u * (clip.cdd_u[:, 2] + bd.gravity) / fz
        offset = np.nan_to_num(zmp) - _apply_stencil(stencil, delta[:, :2])  # affine model around this shift
        now = rows.rows(fz)
        d_xy, act = _solve_shift(reg_band, stencil, now, offset=offset, cfg=cfg,
                                 active=act if act is not None and act.size == now[0].size else None)
        needed = max(needed, float(rowops.norm(d_xy).max()))
        bounded = needed > cfg.max_shift_m  # too far: the same shape scaled to the bound, and no more rounds
        delta = _bounded_shift(clip, d_xy, cfg)
        s_lin = clip.s_base + legs.delta_sums(delta) + _shift_upper(clip.m_u, clip.c_u, clip.cdd_u, delta,
                                                                    dt=dt, g=bd.gravity)
        zmp, fz = _zmp(s_lin, clip.weight) + corr, s_lin[:, 0]
        sd = clip.distance(zmp, stance)
        if cfg.yaw_rows:  # the yaw rows of this shift's wrench: the last exact one + the upper body's change
            df, dm = _shift_wrench(bd.kappa * clip.m_u, clip.c_u, clip.cdd_u, delta - exact[0], dt=dt,
                                   g=bd.gravity)
            rows.with_wrench(exact[1] + df, exact[2] + dm, exact=False)
        if rows.outside(zmp, fz) and not bounded and it < int(cfg.iterations):
            continue
        delta, q, resid = _held_legs(clip, legs, delta, cfg)
        # the exact evaluation: the checks' own inverse dynamics of the new state (one mj_rne pass)
        qpos = np.asarray(clip.robot.qpos_from(clip.root0 + delta, clip.root_q, q), dtype=np.float64)
        s_tot, _, force, moment = _rne_pass(clip.robot, qpos, dt)
        exact = (delta, force, moment)
        zmp_exact = _zmp(s_tot, clip.weight)
        corr = np.nan_to_num(zmp_exact - (zmp - corr))
        zmp, fz = zmp_exact, s_tot[:, 0]
        sd = clip.distance(zmp, stance)
        rows.with_wrench(force, moment)  # the yaw rows of the wrench the shift has now
        converged = not rows.outside(zmp, fz)
        if converged or bounded:
            break
    figures = {"applied": True, "converged": bool(converged and not bounded), "iterations": int(it),
               "needed_shift_max_cm": float(needed * 100), "ankle_rows": int(rows.ankle[0].size),
               "ankle_double_frames": int(rows.double.frames.size) if rows.double is not None else 0,
               "wrench_rows": rows.extra_count}
    return clip.root0 + delta, q, sd, float(resid.max()), figures


def yaw_rows(clip: _Clip, frames: np.ndarray, *, mu: float, margin: float, height_m: float, force: np.ndarray,
             moment: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ZMP half-planes n·z <= h (frame (R,), unit normal (R, 2), h (R,) [m]) of the yaw rows of a single
    support's contact wrench cone.

    With one foot planted and its floor points a rectangle (half sizes X, Y along the foot's heading axes
    (a_x, a_y), centre c: the wrench module's pyramid axes), the whole root wrench passes through it. With the
    ZMP at local (u, v) the moment about c is (v·f_z, −u·f_z, τ_z), and the cone's yaw rows (Caron, Pham &
    Nakamura, RSS 2015: τ_min <= τ_z <= τ_max) become, for s₁, s₂ = ±1,

        s₁(Y·f_x + μ·v·f_z) + s₂(X·f_y − μ·u·f_z) <= μ(X + Y)·f_z − τ_z
        s₁(Y·f_x − μ·v·f_z) + s₂(X·f_y + μ·u·f_z) <= μ(X + Y)·f_z + τ_z,

    eight lines in (u, v) with normals (∓s₂, ±s₁)/√2: a diamond, moved by the yaw moment and the horizontal
    force. f and τ_z (about c: unchanged by where the ZMP lies) are those of ``force``/``moment`` (the root
    wrench, moment about the world origin: the input's in the first round, then each exact evaluation's); the
    next shift changes them by m·δ̈ and ~m·(c − c_foot) × δ̈, which the next exact evaluation sees. The
    rectangle's own rows (|u| <= X, |v| <= Y) are the support polygon's. Four floor points that are not a
    rectangle (a rolled sole) take the rectangle of their middle two u and v values; frames with three floor
    points, or whose F_z is below the ZMP threshold, get none.
    """
    return _yaw_rows_of(_single_soles(clip, frames, height_m), force, moment, mu=mu, margin=margin,
                        min_fz=_MIN_FZ_FRAC * clip.weight)


def _heading(rot: np.ndarray) -> np.ndarray:
    """(S, 2) unit heading of feet with orientations (S, 3, 3): their x axis on the floor (the wrench module's
    pyramid x axis)."""
    ax = rot[:, :2, 0]
    return ax / np.maximum(rowops.norm(ax), 1e-12)[:, None]


@dataclass(frozen=True)
class _Sole:
    """The floor rectangle of one foot in the single-support frames it carries alone (:func:`yaw_rows`)."""

    frames: np.ndarray  # (S,) frame indices
    ax: np.ndarray  # (S, 2) the foot's heading axis (the wrench module's pyramid x axis)
    ay: np.ndarray  # (S, 2)
    hx: np.ndarray  # (S,) half sizes along ax, ay [m]
    hy: np.ndarray
    centre: np.ndarray  # (S, 2) [m]


def _single_soles(clip: _Clip, frames: np.ndarray, height_m: float) -> list[_Sole]:
    """Per foot, the :class:`_Sole` of the ``frames`` where it alone is planted (the held feet do not move
    across the rounds: found once per clip)."""
    single = clip.planted.sum(axis=1) == 1
    out: list[_Sole] = []
    for i, (ch, (p, r)) in enumerate(zip(clip.chains, clip.feet, strict=True)):
        sel = np.flatnonzero(frames & single & clip.planted[:, i])
        if not sel.size:
            continue
        sole = sole_world(p[sel], r[sel], ch.sole_pts)  # (S, P, 3)
        on = sole[..., 2] <= height_m
        ax = _heading(r[sel])
        ay = np.stack((-ax[:, 1], ax[:, 0]), axis=1)
        u = (sole[..., :2] * ax[:, None]).sum(-1)
        v = (sole[..., :2] * ay[:, None]).sum(-1)
        big = 1e9
        lo_u, hi_u = np.where(on, u, big).min(1), np.where(on, u, -big).max(1)
        lo_v, hi_v = np.where(on, v, big).min(1), np.where(on, v, -big).max(1)
        tol = 1e-6
        at_u = (np.abs(u - lo_u[:, None]) <= tol) | (np.abs(u - hi_u[:, None]) <= tol)
        at_v = (np.abs(v - lo_v[:, None]) <= tol) | (np.abs(v - hi_v[:, None]) <= tol)
        corners = np.zeros((sel.size, 4), dtype=bool)
        for c in range(4):
            cu = np.abs(u - (hi_u if c & 2 else lo_u)[:, None]) <= tol
            cv = np.abs(v - (hi_v if c & 1 else lo_v)[:, None]) <= tol
            corners[:, c] = (on & cu & cv).any(1)
        n_on = on.sum(1)
        rect = (np.where(on, at_u & at_v, True).all(1) & corners.all(1)) | (
            (n_on == 2) & ((hi_u - lo_u <= tol) | (hi_v - lo_v <= tol)))
        # four floor points that are not a rectangle (a rolled sole's projection): the rectangle of their
        # middle two u and v values, inside their hull (as the wrench module's inner rectangle; its cone is
        # the smaller one, so its rows are the stricter)
        quad = ~rect & (n_on == 4)
        if quad.any():
            k = np.argsort(~on[quad], axis=1, kind="stable")[:, :4]
            qu = np.sort(np.take_along_axis(u[quad], k, axis=1), axis=1)
            qv = np.sort(np.take_along_axis(v[quad], k, axis=1), axis=1)
            lo_u[quad], hi_u[quad], lo_v[quad], hi_v[quad] = qu[:, 1], qu[:, 2], qv[:, 1], qv[:, 2]
            rect |= quad
        if not rect.any():
            continue
        sel, ax, ay = sel[rect], ax[rect], ay[rect]
        hx, hy = 0.5 * (hi_u - lo_u)[rect], 0.5 * (hi_v - lo_v)[rect]
        centre = 0.5 * ((lo_u + hi_u)[rect, None] * ax + (lo_v + hi_v)[rect, None] * ay)  # (S, 2)
        out.append(_Sole(sel, ax, ay, hx, hy, centre))
    return out


def _yaw_rows_of(soles: list[_Sole], force: np.ndarray, moment: np.ndarray, *, mu: float, margin: float,
                 min_fz: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The eight yaw rows per frame of :func:`yaw_rows` for the root wrench (force (T, 3), moment about the
    world origin (T, 3)) on precomputed soles; frames with F_z below ``min_fz`` [N] get none."""
    out: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    for so in soles:
        ok = force[so.frames, 2] >= min_fz
        if not ok.any():
            continue
        sel, ax, ay, hx, hy, centre = so.frames[ok], so.ax[ok], so.ay[ok], so.hx[ok], so.hy[ok], so.centre[ok]
        f = force[sel]
        fx, fy, fz = (f[:, :2] * ax).sum(1), (f[:, :2] * ay).sum(1), f[:, 2]
        tz = moment[sel, 2] - (centre[:, 0] * f[:, 1] - centre[:, 1] * f[:, 0])  # about the centre
        cap = hx + hy
        for s1 in (1.0, -1.0):
            for s2 in (1.0, -1.0):
                shift = (s1 * hy * fx + s2 * hx * fy) / (mu * fz)
                for side, sgn in ((tz, 1.0), (-tz, -1.0)):  # τ_z <= τ_max, then −τ_z <= −τ_min
                    nu, nv = -sgn * s2, sgn * s1  # local normal (before the 1/√2)
                    n = (nu * ax + nv * ay) / math.sqrt(2.0)
                    h = (cap - side / (mu * fz) - shift) / math.sqrt(2.0) + (n * centre).sum(1) - margin
                    out.append((sel, n, h))
    if not out:
        return np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros(0)
    return tuple(np.concatenate([o[k] for o in out]) for k in range(3))  # type: ignore[return-value]


@dataclass(frozen=True)
class _DoubleFeet:
    """Both planted feet of the double-support frames, for :func:`_double_rows`: per foot its floor points
    (S, P, 2) [m] with a mask (S, P), its heading axis (S, 2), and its ankle pitch hinge's position along that
    axis (S,) [m] and effort [N·m] (nan without one)."""

    frames: np.ndarray
    pts: tuple[np.ndarray, ...]
    on: tuple[np.ndarray, ...]
    ax: tuple[np.ndarray, ...]
    ankle_u: tuple[np.ndarray, ...]
    effort: tuple[float, ...]


def _double_feet(clip: _Clip, legs: _Legs, frames: np.ndarray, cfg: DynamicsFixConfig) -> _DoubleFeet | None:
    sel = np.flatnonzero(frames & (clip.planted.sum(axis=1) == 2))
    if not sel.size or len(clip.chains) != 2:
        return None
    eff = np.asarray(clip.robot.effort_limits, dtype=np.float64)
    pts, on, axs, anchors, efforts = [], [], [], [], []
    for ch, (p, r), hinges in zip(clip.chains, clip.feet, legs.hinges, strict=True):
        sole = sole_world(p[sel], r[sel], ch.sole_pts)
        ax = _heading(r[sel])
        best, a_u, tau = 0.5, np.zeros(sel.size), float("nan")
        for col, a_w, ax_w in hinges:  # the pitch hinge: near the floor, its axis across the foot
            e = float(eff[col]) if col < eff.size else float("nan")
            if not (np.isfinite(e) and e > 0) or float(np.median(a_w[sel, 2])) > cfg.ankle_height_m:
                continue
            along = float(np.median(np.abs((ax_w[sel, :2] * ax).sum(1))))
            if along < best:
                best, a_u, tau = along, (a_w[sel, :2] * ax).sum(1), e
        pts.append(sole[..., :2])
        on.append(sole[..., 2] <= cfg.stance_height_m)
        axs.append(ax)
        anchors.append(a_u)
        efforts.append(tau)
    return _DoubleFeet(sel, tuple(pts), tuple(on), tuple(axs), tuple(anchors), tuple(efforts))


def _double_rows(feet: _DoubleFeet, fz: np.ndarray, *, frac: float, margin: float, t: int
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ZMP rows of double support where the ankles' efforts hold it: the hull of both feet's floor points, each
    foot's moved along its heading into |u − u_ankle| <= frac·τ/F_z (the lever its ankle pitch effort allows
    with the whole F_z on it: a foot carrying less may reach farther, so the rows are the stricter). Where
    the ZMP of a double support lies outside that hull, some foot's ankle must carry more than frac x its
    effort whatever the split."""
    lever = frac / np.maximum(fz[feet.frames], 1e-9)
    xy, fr = [], []
    for pts, on, ax, a_u, tau in zip(feet.pts, feet.on, feet.ax, feet.ankle_u, feet.effort, strict=True):
        u = (pts * ax[:, None]).sum(-1)
        moved = pts
        if np.isfinite(tau):
            u_in = np.clip(u, (a_u - tau * lever)[:, None], (a_u + tau * lever)[:, None])
            moved = pts + (u_in - u)[..., None] * ax[:, None]
        k, j = np.nonzero(on)
        xy.append(moved[k, j])
        fr.append(feet.frames[k])
    poly = support_polygons(np.concatenate(xy), np.concatenate(fr), t)
    return _half_planes(poly, margin)


def _ankle_rows(clip: _Clip, legs: _Legs, frames: np.ndarray, cfg: DynamicsFixConfig
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """ZMP rows from the stance ankle's effort limits in single support: n·z <= c + τ/F_z.

    With one foot down the whole contact wrench passes through its leg; about a hinge near the floor (anchor
    below ``ankle_height_m``, horizontal axis u) the vertical force at the ZMP z gives τ = F_z·n·(z − a), n =
    (−u_y, u_x); the horizontal force's lever is the anchor height (a few cm), which ``ankle_effort_frac``
    keeps room for. Returns frames (R,), unit normals (R, 2), c (R,) [m] and τ·frac/|n| (R,) [N·m] (the
    bound adds that / F_z per round). Robots without effort limits get none.
    """
    eff = np.asarray(clip.robot.effort_limits, dtype=np.float64)
    single = clip.planted.sum(axis=1) == 1
    out: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    for i, hinges in enumerate(legs.hinges):
        fr = np.flatnonzero(frames & single & clip.planted[:, i])
        if not fr.size:
            continue
        for col, a_w, ax_w in hinges:
            tau = float(eff[col]) if col < eff.size else float("nan")
            if not (np.isfinite(tau) and tau > 0) or float(np.median(a_w[fr, 2])) > cfg.ankle_height_m:
                continue
            n = np.stack((-ax_w[fr, 1], ax_w[fr, 0]), axis=1)
            ln = rowops.norm(n)
            ok = ln > 0.5  # a (nearly) horizontal axis
            if not ok.any():
                continue
            n, a, f, ln = n[ok] / ln[ok, None], a_w[fr[ok], :2], fr[ok], ln[ok]
            for sgn in (1.0, -1.0):
                out.append((f, sgn * n, sgn * (n * a).sum(axis=1), cfg.ankle_effort_frac * tau / ln))
    if not out:
        return np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros(0), np.zeros(0)
    return tuple(np.concatenate([o[k] for o in out]) for k in range(4))  # type: ignore[return-value]


def _bounded_shift(clip: _Clip, d_xy: np.ndarray, cfg: DynamicsFixConfig) -> np.ndarray:
    """The root shift (T, 3) [m] of a horizontal solution (T, 2): scaled into ``max_shift_m`` if larger, tiny
    frames zeroed, and the root lowered where a held foot would be out of reach (within the bound too)."""
    d_xy = d_xy.copy()
    big = float(rowops.norm(d_xy).max())
    if big > cfg.max_shift_m:
        d_xy *= cfg.max_shift_m / big
    d_xy[rowops.norm(d_xy) < cfg.min_shift_m] = 0.0
    low = _lowering(clip, d_xy, cfg)
    room = np.sqrt(np.maximum(cfg.max_shift_m ** 2 - low ** 2, 0.0))  # the bound holds for |(δ_xy, δ_z)|
    d_xy *= np.minimum(1.0, room / np.maximum(rowops.norm(d_xy), 1e-12))[:, None]
    return np.column_stack((d_xy, -low))


class _Legs:
    """The legs of a shifted root with every foot's world pose held: first order, or by the leg IK (of a clip
    from :func:`_with_legs`)."""

    def __init__(self, clip: _Clip, *, tilt_scale: float = 1.0) -> None:
        self.clip = clip
        self.tilt_scale = tilt_scale  # the foot error weighs a sole point's vertical move by this
        self.lims = np.asarray(clip.robot.joint_limits, dtype=np.float64)
        self.q_bent = np.clip(np.asarray(clip.robot.default_joint_pos, dtype=np.float64), self.lims[:, 0],
                              self.lims[:, 1])
        # per leg (dof columns, gain (T, J, 3)): Δq = −gain·δ holds the foot's pose to first order when the
        # root moves by δ (damped least squares on the foot Jacobian of the input: [axis × (foot − anchor);
        # axis] per hinge, LegChain.fk's, from the input's hinges and foot positions)
        self.gains = []
        # the legs' CoMs move by e_i = S_i·δ to first order, S_i = I − J_i·gain (J_i: the CoM's Jacobian wrt
        # its leg's hinges), which gives their Newton-Euler change without FK (spin change neglected)
        bd = clip.bd
        pos, mov = [], []
        self.hinges: list[list[tuple[int, np.ndarray, np.ndarray]]] = []  # per leg: (dof col, anchor, axis)
        for ch, (foot, _), (lp, _, hinges) in zip(clip.chains, clip.feet, clip.legs0, strict=True):
            axes = np.stack([ax_w for _, ax_w, _ in hinges], axis=2)  # (T, 3, J)
            anchors = np.stack([a_w for a_w, _, _ in hinges], axis=2)
            jac = np.concatenate((rowops.cross_axis1(axes, foot[:, :, None] - anchors), axes), axis=1)  # (T, 6, J)
            jt = np.swapaxes(jac, 1, 2)  # (T, J, 6)
            lhs = jt @ jac + np.eye(jac.shape[2]) * _IK.damping
            gain = np.linalg.solve(lhs, jt[:, :, :3])
            self.gains.append((ch.cols, gain))
            self.hinges.append([(int(c), a_w, ax_w)
                                for c, (a_w, ax_w, _) in zip(ch.cols, hinges, strict=True)])
            jac = np.zeros(lp.shape + (len(hinges),))  # (T, K, 3, J)
            for h, (a_w, ax_w, kb) in enumerate(hinges):
                jac[:, kb:, :, h] = cross3(ax_w[:, None], lp[:, kb:] - a_w[:, None])
            mov.append(np.eye(3) - jac @ gain[:, None])
            pos.append(lp)
        self.move = np.concatenate(mov, axis=1)  # (T, L, 3, 3)
        self.pos0 = np.concatenate(pos, axis=1)  # (T, L, 3) leg CoMs of the input
        self.acc0 = _wide_acc(self.pos0, clip.dt)
        self.mass = bd.mass[np.concatenate(bd.legs)]

    def delta_sums(self, delta: np.ndarray) -> np.ndarray:
        """(T, 3) change of the legs' Newton-Euler sums [F_z, N_x, N_y] for a root shift (T, 3), first order
        in the legs' motion (each CoM moved by S_i·δ, exact in that displacement)."""
        e = np.einsum("tkab,tb->tka", self.move, delta)
        ee = _wide_acc(e, self.clip.dt)
        p, a, g, m = self.pos0, self.acc0, self.clip.bd.gravity, self.mass
        out = np.empty((delta.shape[0], 3))
        out[:, 0] = (ee[..., 2] * m).sum(1)
        for k, i in ((1, 0), (2, 1)):
            rate = (ee[..., 2] * p[..., i] + e[..., i] * (a[..., 2] + g) + e[..., i] * ee[..., 2]
                    - ee[..., i] * p[..., 2] - e[..., 2] * a[..., i] - e[..., 2] * ee[..., i])
            out[:, k] = (rate * m).sum(1)
        return out

    def linear(self, delta: np.ndarray) -> np.ndarray:
        """(T, N) joints for root shift ``delta`` (T, 3) [m] to first order (inside the limits)."""
        q = self.clip.q0.copy()
        lo, hi = self.lims[:, 0], self.lims[:, 1]
        for cols, gain in self.gains:
            dq = (gain * delta[:, None, :]).sum(axis=2)
            q[:, cols] = np.clip(self.clip.q0[:, cols] - dq, lo[cols], hi[cols])
        return q

    def exact(self, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(T, N) joints for root shift ``delta`` (T, 3) by the leg IK from the first-order guess (only the
        frames that move; the others keep the input joints exactly), and (T,) the largest foot error
        [m] of those joints."""
        clip = self.clip
        q = self.linear(delta)
        moved = np.flatnonzero(np.abs(delta).max(axis=1) > 0)
        root_p = clip.root0 + delta
        errors = []
        for ch, (pt, rt) in zip(clip.chains, clip.feet, strict=True):
            q[moved] = solve_leg_restart(ch, (root_p[moved], clip.root_r[moved]), q[moved], (pt[moved], rt[moved]),
                                         lim=self.lims, cfg=_IK, q_bent=self.q_bent)
            # a nearly straight leg can stall far from its foot (H1 jog: 19 cm): those frames again from the
            # input's own legs, with the contact fix's full step budget, keeping whichever is nearer
            err = _sole_error(ch, ch.fk(root_p, clip.root_r, q)[:2], (pt, rt), tilt_scale=self.tilt_scale)
            off = np.flatnonzero(err > 2.0 * _IK.exact_tol_m)
            if off.size:
                q2 = solve_leg_restart(ch, (root_p[off], clip.root_r[off]), clip.q0[off], (pt[off], rt[off]),
                                       lim=self.lims, cfg=_IK_FULL, q_bent=self.q_bent)
                err2 = _sole_error(ch, ch.fk(root_p[off], clip.root_r[off], q2)[:2], (pt[off], rt[off]),
                                   tilt_scale=self.tilt_scale)
                better = err2 < err[off]
                q[np.ix_(off[better], ch.cols)] = q2[better][:, ch.cols]
                err[off[better]] = err2[better]
            errors.append(err)  # this chain's columns only: the later chains leave its error as it is
        return q, np.max(errors, axis=0)


def _sole_error(ch: LegChain, got: tuple[np.ndarray, np.ndarray], held: tuple[np.ndarray, np.ndarray], *,
                tilt_scale: float) -> np.ndarray:
    """(T,) how far a foot is from its held pose [m]: its origin's displacement, or its sole points' largest
    vertical one x ``tilt_scale`` if larger (a tilt: the sole into the floor or up out of the contact band)."""
    dz = sole_world(*got, ch.sole_pts)[..., 2] - sole_world(*held, ch.sole_pts)[..., 2]
    return np.maximum(rowops.norm(got[0] - held[0]), rowops.amax(np.abs(dz)) * tilt_scale)


# the contact fix's leg IK (damped Gauss-Newton) from the first-order legs: one step where a foot is more than
# 0.1 mm off its held pose, up to 4 where it is still 1 mm off (the contact fix's own tolerance; its 3 + 6
# steps from a farther start cost twice as much here)
_IK = ContactFixConfig(iterations=1, max_iterations=4, exact_tol_m=1e-3)
_IK_FULL = ContactFixConfig(max_iterations=12)


def _apply_stencil(stencil: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(T, 2): Σ_o stencil[t, 2 + o]·x_{t+o} for a (T, 5) stencil over offsets -2..2."""
    t = x.shape[0]
    out = stencil[:, 2, None] * x
    for o in (-2, -1, 1, 2):
        lo, hi = max(0, -o), min(t, t - o)
        out[lo:hi] += stencil[lo:hi, 2 + o, None] * x[lo + o:hi + o]
    return out


def _band_apply(band: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(T, C): Σ_o band[t, 4 + o]·x_{t+o} for a symmetric (T, 9) band over offsets -4..4 (:func:`_band_of`)."""
    t = x.shape[0]
    out = band[:, 4, None] * x
    for o in range(-4, 5):
        if o:
            lo, hi = max(0, -o), min(t, t - o)
            out[lo:hi] += band[lo:hi, 4 + o, None] * x[lo + o:hi + o]
    return out


def _lowering(clip: _Clip, d_xy: np.ndarray, cfg: DynamicsFixConfig) -> np.ndarray:
    """Root lowering (T,) [m] keeping each held foot within ``reach_margin`` of its straight leg (or as close
    as the input had it), smooth (max-filter + Gaussian, as the contact fix's reach step)."""
    need = np.zeros(d_xy.shape[0])
    for ch, hip, (p, _) in zip(clip.chains, clip.hips, clip.feet, strict=True):
        new_hip = hip.copy()
        new_hip[:, :2] += d_xy
        need = np.maximum(need, reach_deficit(ch, p - new_hip, rowops.norm(p - hip), reach_margin=cfg.reach_margin,
                                              max_m=_MAX_LOWERING_M))
    if not need.any():
        return need
    return smooth_max(need, int(round(cfg.reach_smooth_s / clip.dt)))


def _stats(tag: str, sd: np.ndarray, stance: np.ndarray, cfg: DynamicsFixConfig) -> dict[str, float]:
    """ZMP-outside figures of the stance frames: fraction outside the polygon, outside the inset polygon, max
    distance outside [m] (0 when inside everywhere)."""
    n = max(int(stance.sum()), 1)
    v = sd[stance]
    return {f"zmp_outside_fraction_{tag}": float((v > 0).sum() / n),
            f"zmp_outside_margin_fraction_{tag}": float((v > -cfg.zmp_margin_m + cfg.tol_m).sum() / n),
            f"zmp_outside_max_m_{tag}": float(max(v.max(), 0.0)) if v.size else 0.0}

