"""Contact-aware foot/ground refinement: planted stance feet, soles on z = 0, nothing below the floor.

Runs after post-processing (heading-normalised motion), before simulator replay. Steps:

1. **Stance** per foot. From the human source's labels when given (:class:`gbc_mj.types.HumanContacts`,
   computed once per clip by :func:`gbc_mj.post.human_contacts.human_contacts`): a foot is in stance where its
   heel or toe is; "rolling" frames (only one of them) can keep a heel/toe pitch (``allow_roll``). Without them
   the robot's own foot sites and soles give the stance.
2. **Global ground**: the root z is shifted so that stance soles sit on z = 0
   (:func:`gbc_mj.post.ground.robust_ground_offset`, what simulator grounding would do later anyway).
3. **Foot targets** (world pose of each foot body): a stance segment holds the foot at the segment's median xy and
   circular-mean yaw, flat (pitch = roll = 0), with the lowest sole point at z = 0; with ``allow_roll`` the flat
   pose is rotated about the heel or toe edge by the human foot's pitch (never below the floor by construction).
   Around each segment the correction (target vs input pose) is blended in/out over ``blend_s`` (0.2 s) with a
   half-cosine; swing targets are the input pose, lifted where a sole point would be below z = 0, and kept
   ``swing_clearance_m`` up while the other foot supports (never in airborne phases: flights keep their length).
4. **Reach**: where a target is farther from the hip than the straight leg allows, the root is lowered just enough
   (max-filtered then Gaussian-smoothed, so the change is smooth and never too small).
5. **Leg IK**: each leg (the hinge chain root -> foot body, 6 joints on G1) is solved for its foot pose with a
   damped Gauss-Newton (Levenberg-Marquardt) step per frame, all frames at once, warm-started from the input,
   analytic Jacobian (hinge column = [axis x (p - anchor); axis]), joint limits by projection (clamp) after every
   step. Six joints and a 6-D pose target make the per-frame system square, so a few iterations converge to
   sub-millimetre residuals wherever the target is reachable; the damping keeps the straight-knee singularity
   stable.
6. **Smoothing**: the leg-joint and root-z corrections (output - input) are low-passed with the post stage's
   zero-phase Butterworth (``smooth_cutoff_hz``) before they are applied: the short 4-frame blends of the first
   version doubled the peak joint accelerations (inverse-dynamics torque spikes).
7. **Safety**: any remaining sole point below the floor lifts the root for those frames (smoothly).

Torque caveat (bench_contact_fix): planting feet makes the sim see true single-support phases; the network's
root moves at near-constant speed through stance, so the ZMP travels ~±0.2 m relative to a planted ankle and the
ankle torques rise. A foot dragging within the 1 cm contact band (the unfixed motion) shares the load in the
torque check's wrench distribution, which is why the input often scores lower there.

Why not TorchFK + autograd over the whole body: one :class:`gbc_mj.retarget.torch_fk.TorchFK` forward pass of
the 29-dof G1 costs ≈ 44 µs/frame on one core (measured, 250 frames), already above this stage's 30 µs/frame
budget before any iteration. The leg chains have 6 bodies each, so this module builds its own vectorised numpy FK
of just those chains (each hinge as two constant (3T, 3) x (3, 3) products) from the same ``MjModel``
(``body_pos``/``body_quat``/``jnt_axis``/``jnt_pos``, the same semantics as ``mj_kinematics``; the tests check it
against MuJoCo), and gets exact Jacobians analytically.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import mujoco
import numpy as np
from scipy.ndimage import gaussian_filter1d, maximum_filter1d

from gbc_mj import rowops
from gbc_mj.errors import ConfigError
from gbc_mj.post.contacts import ContactConfig, kinematic_contacts
from gbc_mj.post.filters import lowpass
from gbc_mj.post.ground import robust_ground_offset
from gbc_mj.robot.model import CompiledRobot, geom_local_points
from gbc_mj.transforms import quat_to_mat
from gbc_mj.types import HumanContacts, RobotMotion

_LOG = logging.getLogger(__name__)
Pose = tuple[np.ndarray, np.ndarray]  # (T, 3) positions [m] and (T, 3, 3) rotations of a body in the world


@dataclass(frozen=True)
class ContactFixConfig:
    """Settings of :func:`fix_contacts` (SI units)."""

    # Stance rule: the post-processing contact thresholds (spec Known error A8: 0.3-0.5 m/s; 3/5 cm heights).
    contacts: ContactConfig = field(default_factory=ContactConfig)
    use_human: bool = True  # stance from the human source when one is given (ProtoMotions practice)
    # a gap between human stance phases is a flight only where the pelvis falls freely: its mean vertical
    # acceleration within this of -g (the flight check's ballistic tolerance, CheckConfig.ballistic_tol_mps2)
    flight_tol_mps2: float = 3.0
    allow_roll: bool = False  # heel/toe roll where only the human heel or toe is down (else flat whole stance)
    # corrections fade in/out over this time around a stance segment (half-cosine); 0.08 s (4 frames) blends
    # doubled the joint-acceleration peaks and the inverse-dynamics torque of walks (bench_contact_fix)
    blend_s: float = 0.2
    ground_align: bool = True  # shift root z so stance soles sit on z = 0 before the foot targets
    ground_percentile: float = 50.0  # stance soles: the median is the floor (targets put every stance sole at 0)
    iterations: int = 3  # damped Gauss-Newton steps (square 6x6 systems, warm start: 3 reach < 1 mm where reachable)
    max_iterations: int = 6  # frames still off their target after `iterations` get steps up to this many
    stall_rad: float = 1e-3  # a frame whose step moved no joint by more than this stops iterating (a limit holds it)
    damping: float = 1e-3  # LM damping λ [m²] (leg Jacobian columns ~0.3 m): tames the straight-knee singularity
    max_step_rad: float = 0.25  # per-iteration joint step cap (trust region): no jump to another IK branch
    rot_weight_m: float = 0.1  # 1 rad of foot orientation error weighs as 0.1 m of position error
    reach_margin: float = 0.985  # targets beyond this fraction of the straight-leg hip->foot length lower the root
    reach_smooth_s: float = 0.25  # the root lowering is max-filtered and smoothed over this time
    max_root_lowering_m: float = 0.15  # beyond that a target is not the fix (the leg just gets as close as it can)
    # zero-phase Butterworth low-pass (order 2) of the joint and root corrections before the exact pass (which
    # then re-solves only the stance frames it moved and swing soles it lowered into the contact band); 0 = off.
    # On the sample walk the peak leg-joint acceleration is 1.47x the input's at 12 Hz, 1.52x at 8 Hz, 1.53x
    # without (the 2-frame clearance ramps at touch-down and lift-off are the sharpest change left).
    smooth_cutoff_hz: float = 12.0
    smooth_order: int = 2
    lift_smooth_s: float = 0.1  # the safety root lift is max-filtered and smoothed over this time
    # a foot out of stance keeps its sole >= swing_clearance_m up, above the simulator contact band
    # (ReplayConfig.contact_tol_m = 0.01 m), so simulator contacts are the human stance phases; the clearance
    # ramps to 0 over clearance_ramp_s at touch-down and lift-off (2 frames at 50 Hz: one frame in the band).
    # 0.02 s (no ramp) doubled the peak knee acceleration and made jump landings non-ballistic; 0.06 s put
    # the short flights of a jog in the band (moving feet in contact: foot_skating failed on the sample jog)
    swing_clearance_m: float = 0.015
    clearance_ramp_s: float = 0.04
    floor_tol_m: float = 1e-3  # sole points deeper than this after IK lift the root for those frames
    # after the smoothing, frames whose foot is farther than this from its target (position [m], or orientation
    # [rad] x rot_weight_m) are solved again exactly: planted feet held to 1 mm, swing soles above the band
    exact_tol_m: float = 1e-3
    edge_rounds: int = 1  # re-solves putting a stance foot that cannot lie flat on its lowest edge at z = 0
    restart_tol_m: float = 0.01  # a foot still this far from its target starts again from a bent knee
    swing_far_m: float = 0.02  # a swing foot smoothed farther than this from its target is solved for the target

    def __post_init__(self) -> None:
        if not self.blend_s >= 0 or not self.reach_smooth_s >= 0:
            raise ConfigError(f"ContactFixConfig: blend_s and reach_smooth_s must be >= 0 [s], got "
                              f"{self.blend_s}, {self.reach_smooth_s}")
        if int(self.iterations) < 1:
            raise ConfigError(f"ContactFixConfig.iterations must be >= 1, got {self.iterations}")
        if not 0.5 < self.reach_margin <= 1.0:
            raise ConfigError(f"ContactFixConfig.reach_margin must be in (0.5, 1], got {self.reach_margin}")


# ------------------------------------------------------------------------------------------- leg chain FK
def _mat_of(q: np.ndarray) -> np.ndarray:
    return quat_to_mat(np.asarray(q, dtype=np.float64))


def _skew(v: np.ndarray) -> np.ndarray:
    x, y, z = v
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


@dataclass(frozen=True)
class LegChain:
    """The kinematic chain root body -> foot body of one foot, read from the compiled model.

    Attributes:
        body_pos: per chain body (below the root) its offset (3,) [m]; body_rot: (3, 3).
        joints: per chain body a tuple of (dof column, unit axis (3,), anchor (3,)) hinges.
        cols: (J,) dof columns of the chain's joints, root side first.
        sole_pts: (P, 3) sole points in the foot body frame [m]. heel/toe: (3,) heel and toe edge midpoints.
        reach_m: hip (first joint anchor) -> foot body origin distance with every joint at 0 [m].
        body_ids: (B,) the model body ids of the chain's bodies, root side first (the foot body last).
    """

    body_pos: tuple[np.ndarray, ...]
    body_rot: tuple[np.ndarray, ...]
    joints: tuple[tuple[tuple[int, np.ndarray, np.ndarray], ...], ...]
    cols: np.ndarray
    sole_pts: np.ndarray
    heel: np.ndarray
    toe: np.ndarray
    reach_m: float
    body_ids: np.ndarray

    def fk(self, root_pos: np.ndarray, root_rot: np.ndarray, q: np.ndarray, *, jac: bool = False
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
        """Foot body pose (T, 3), (T, 3, 3); optional Jacobian (T, 6, J) of [position; rotation] wrt the chain
        joints; and the first joint's world anchor (T, 3) (the hip).

        Each hinge is R·Rot(axis, θ) = R + sin θ·(R K) + (1 - cos θ)·(R K²) with the constant skew matrix K, so a
        joint costs two constant (3T, 3) x (3, 3) products and element-wise work (no batched 3x3 matmuls).
        """
        axes, anchors = [], []
        p, r = np.asarray(root_pos, dtype=np.float64), np.asarray(root_rot, dtype=np.float64)  # a chain of none
        for _k, p, r, hinges in self.walk(root_pos, root_rot, q):
            for a_w, r_before, axis in hinges:
                anchors.append(a_w)
                if jac:
                    axes.append(rowops.matvec_const(r_before, axis))
        hip = anchors[0] if anchors else p
        if not jac:
            return p, r, None, hip
        ax = np.stack(axes, axis=2)  # (T, 3, J)
        an = np.stack(anchors, axis=2)
        jp = rowops.cross_axis1(ax, p[:, :, None] - an)
        return p, r, np.concatenate((jp, ax), axis=1), hip

    def walk(self, root_pos: np.ndarray, root_rot: np.ndarray, q: np.ndarray
             ) -> Iterator[tuple[int, np.ndarray, np.ndarray, list[tuple[np.ndarray, np.ndarray, np.ndarray]]]]:
        """The chain FK body by body: per chain body k, (k, its world position (T, 3) and rotation (T, 3, 3)
        after its joints, its hinges as (world anchor (T, 3), the body rotation before the hinge turns it
        (T, 3, 3), the hinge's local axis (3,))). The one FK loop of :meth:`fk` and of the dynamics fix's
        per-body frames (:mod:`gbc_mj.sim.dynamics_fix`)."""
        p = np.asarray(root_pos, dtype=np.float64)
        r = np.ascontiguousarray(root_rot, dtype=np.float64)
        th_all = np.asarray(q, dtype=np.float64)[:, self._hinge_cols]  # (T, H): sin/cos once for all hinges
        sin_all = np.sin(th_all)[:, :, None, None]
        vers_all = (1.0 - np.cos(th_all))[:, :, None, None]
        h = 0
        for body, (bp, br, js) in enumerate(self._prepared):
            p = p + rowops.matvec_const(r, bp)
            if br is not None:
                r = rowops.matmul_const(r, br)
            hinges = []
            for _col, axis, anchor, k, kk in js:
                a_w = p + rowops.matvec_const(r, anchor) if anchor is not None else p
                hinges.append((a_w, r, axis))
                r = r + sin_all[:, h] * rowops.matmul_const(r, k) + vers_all[:, h] * rowops.matmul_const(r, kk)
                h += 1
                if anchor is not None:
                    p = a_w - rowops.matvec_const(r, anchor)
            yield body, p, r, hinges

    @functools.cached_property
    def _hinge_cols(self) -> np.ndarray:
        """(H,) dof column of every hinge, in chain order."""
        return np.array([col for js in self.joints for col, _, _ in js], dtype=np.int64)

    @functools.cached_property
    def _prepared(self) -> tuple:
        """Per body (offset, rotation or None if identity, hinges (col, axis, anchor or None, K, K²))."""
        out = []
        for bp, br, js in zip(self.body_pos, self.body_rot, self.joints, strict=True):
            hinges = tuple((col, axis, anchor if anchor.any() else None, _skew(axis), _skew(axis) @ _skew(axis))
                           for col, axis, anchor in js)
            out.append((bp, None if np.array_equal(br, np.eye(3)) else br, hinges))
        return tuple(out)


def leg_chains(robot: CompiledRobot) -> tuple[LegChain, ...]:
    """One :class:`LegChain` per foot of ``robot``, built once per robot (``robot.derived``)."""
    return robot.derived.get(_build_leg_chains)


def _build_leg_chains(robot: CompiledRobot) -> tuple[LegChain, ...]:
    model = robot.model
    col_of = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n): c for c, n in enumerate(robot.dof_names)}
    chains = []
    for f, geoms in zip(robot.spec.feet, robot.foot_geom_ids, strict=True):
        foot = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f.body)
        path = []
        b = foot
        while b != robot.root_body_id:
            if b <= 0:
                raise ConfigError(f"contact_fix: foot body {f.body!r} is not below the root body")
            path.append(b)
            b = int(model.body_parentid[b])
        path.reverse()
        joints = []
        for b in path:
            js = []
            for j in range(int(model.body_jntadr[b]), int(model.body_jntadr[b]) + int(model.body_jntnum[b])):
                if int(model.jnt_type[j]) != mujoco.mjtJoint.mjJNT_HINGE:
                    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
                    raise ConfigError(f"contact_fix: leg joint {name!r} is not a hinge; only hinge legs are "
                                      "supported")
                ax = np.asarray(model.jnt_axis[j], dtype=np.float64)
                js.append((col_of[j], ax / np.linalg.norm(ax), np.asarray(model.jnt_pos[j], dtype=np.float64)))
            joints.append(tuple(js))
        pts = np.vstack([geom_local_points(model, g) for g in geoms])
        lo = pts[:, 2].min()
        bottom = pts[pts[:, 2] < lo + 1e-6]
        heel = np.array([bottom[:, 0].min(), bottom[:, 1].mean(), lo])
        toe = np.array([bottom[:, 0].max(), bottom[:, 1].mean(), lo])
        ch = LegChain(tuple(np.asarray(model.body_pos[b], np.float64) for b in path),
                      tuple(_mat_of(model.body_quat[b]) for b in path), tuple(joints),
                      np.array([c for js in joints for c, _, _ in js], dtype=np.int64), pts, heel, toe, 0.0,
                      np.array(path, dtype=np.int64))
        p, _, _, hip = ch.fk(np.zeros((1, 3)), np.eye(3)[None], np.zeros((1, len(robot.dof_names))))
        chains.append(dataclasses.replace(ch, reach_m=float(np.linalg.norm(p - hip))))
    return tuple(chains)


# ------------------------------------------------------------------------------------------------ stance
def sole_world(p: np.ndarray, r: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """(T, 3), (T, 3, 3), (P, 3) -> (T, P, 3) sole points in the world."""
    return p[:, None, :] + pts @ np.swapaxes(r, 1, 2)


def _rz(yaw: np.ndarray) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    z, o = np.zeros_like(yaw), np.ones_like(yaw)
    return np.stack((c, -s, z, s, c, z, z, z, o), axis=-1).reshape(yaw.shape + (3, 3))


def _ry(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack((c, z, s, z, o, z, -s, z, c), axis=-1).reshape(a.shape + (3, 3))


def _log_rot(r: np.ndarray) -> np.ndarray:
    """(T, 3, 3) -> (T, 3) rotation vectors."""
    v = 0.5 * np.stack((r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]), axis=-1)
    c = np.clip(0.5 * (np.trace(r, axis1=1, axis2=2) - 1.0), -1.0, 1.0)
    ang = np.arccos(c)
    s = rowops.norm(v)
    k = np.where(s > 1e-9, ang / np.maximum(s, 1e-12), 1.0)
    return v * k[:, None]


def _exp_rot(w: np.ndarray) -> np.ndarray:
    ang = rowops.norm(w)
    axis = w / np.maximum(ang, 1e-12)[:, None]
    x, y, z = axis.T
    zero = np.zeros_like(x)
    k = np.stack((zero, -z, y, z, zero, -x, -y, x, zero), axis=-1).reshape(-1, 3, 3)
    return np.eye(3) + np.sin(ang)[:, None, None] * k + (1 - np.cos(ang))[:, None, None] * (k @ k)


def _cos_blend(x: np.ndarray) -> np.ndarray:
    """0 -> 0, 1 -> 1 half-cosine ramp (zero slope at both ends)."""
    return 0.5 - 0.5 * np.cos(np.pi * np.clip(x, 0.0, 1.0))


def foot_targets(p0: np.ndarray, r0: np.ndarray, stance: np.ndarray, roll: np.ndarray | None, ch: LegChain, *,
                 blend_frames: int, dt: float = 0.02, cfg: ContactFixConfig | None = None,
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Target foot body poses (T, 3), (T, 3, 3) of one foot from its input poses and stance flags (T,).

    ``roll`` (T,) is the signed pitch [rad] (> 0: toes up, about the heel edge; < 0: heel up, about the toe edge)
    to keep in stance frames, or None for flat. Out of stance the sole keeps :func:`swing_clearance` above the
    floor (flights included: the simulator then sees the human's flights, no more and no less).
    """
    t = p0.shape[0]
    pt, rt = p0.copy(), r0.copy()
    seg_p = np.zeros((t, 3))
    seg_r = np.tile(np.eye(3), (t, 1, 1))
    yaw_in = np.arctan2(r0[:, 1, 0], r0[:, 0, 0])
    lo = ch.sole_pts[:, 2].min()
    runs = rowops.true_runs(stance)
    nearest = np.full(t, -1)
    dist = np.full(t, np.inf)
    for k, (s, e) in enumerate(runs):
        idx = np.arange(t)
        d = np.where(idx < s, s - idx, np.where(idx >= e, idx - e + 1, 0)).astype(float)
        better = d < dist
        nearest[better], dist[better] = k, d[better]
    for k, (s, e) in enumerate(runs):
        yaw = math.atan2(np.sin(yaw_in[s:e]).mean(), np.cos(yaw_in[s:e]).mean())
        xy = np.median(p0[s:e, :2], axis=0)
        sel = nearest == k
        seg_r[sel] = _rz(np.array(yaw))
        seg_p[sel] = [xy[0], xy[1], -lo]
    w = np.where(dist == 0, 1.0, _cos_blend(1.0 - dist / max(blend_frames + 1, 1))) if runs else np.zeros(t)
    w = np.where(nearest >= 0, w, 0.0)
    if roll is not None and runs:
        th = np.where(stance, roll, 0.0)
        heel = th > 0
        piv = np.where(heel[:, None], ch.heel, ch.toe)  # (T, 3) pivot in the foot frame
        rr = seg_r @ _ry(-th)
        pw = seg_p + (seg_r @ piv[..., None])[..., 0]
        seg_p = np.where(stance[:, None], pw - (rr @ piv[..., None])[..., 0], seg_p)
        seg_r = np.where(stance[:, None, None], rr, seg_r)
    # blend: position lerp, orientation along the geodesic
    pt = p0 + w[:, None] * (seg_p - p0)
    dw = _log_rot(seg_r @ np.swapaxes(r0, 1, 2)) * w[:, None]
    rt = _exp_rot(dw) @ r0
    low = rowops.amin(sole_world(pt, rt, ch.sole_pts)[..., 2])
    pt[:, 2] += np.maximum(0.0, -low)  # swing (and blend) frames: never below the floor
    cfg = cfg or ContactFixConfig()
    if cfg.swing_clearance_m > 0:  # a foot out of stance stays clear of the simulator's contact band
        pt[:, 2] += np.maximum(0.0, swing_clearance(stance, dt, cfg) - np.maximum(low, 0.0))
    return pt, rt


def swing_clearance(stance: np.ndarray, dt: float, cfg: ContactFixConfig) -> np.ndarray:
    """Required sole height (T,) [m] of one foot: 0 in stance, ``swing_clearance_m`` out of it, ramped down over
    the ``clearance_ramp_s`` before touch-down and after lift-off (the foot meets the floor as its planted
    position is reached, not with a step)."""
    t = stance.shape[0]
    if not stance.any():
        return np.full(t, cfg.swing_clearance_m)
    idx = np.arange(t)
    on = np.flatnonzero(stance)
    before = np.searchsorted(on, idx)  # nearest stance frame on each side
    nxt = np.where(before < on.size, on[np.minimum(before, on.size - 1)] - idx, t)
    prv = np.where(before > 0, idx - on[np.maximum(before - 1, 0)], t)
    d = np.minimum(np.abs(nxt), np.abs(prv)).astype(np.float64)
    ramp = max(cfg.clearance_ramp_s / dt, 1.0)
    return np.where(stance, 0.0, cfg.swing_clearance_m * np.minimum(1.0, d / ramp))


def solve_leg(ch: LegChain, root: Pose, q: np.ndarray, goal: Pose, *, lim: np.ndarray,
              cfg: ContactFixConfig) -> np.ndarray:
    """Damped Gauss-Newton on the chain joints for the foot pose targets; returns the updated q (T, N).

    ``root`` = the root body's (T, 3) positions and (T, 3, 3) rotations, ``goal`` = the foot body's, ``lim`` =
    the robot's (N, 2) joint limits.

    ``iterations`` steps for every frame; frames still farther than ``exact_tol_m`` from their target then get
    up to ``max_iterations`` in all (a target far from the warm start, e.g. a swing foot the input had 10 cm
    below the floor, needs more than the trust-region-capped few steps).
    """
    root_p, root_r = root
    pt, rt = goal
    cols = ch.cols
    lo, hi = lim[cols, 0], lim[cols, 1]
    wr = cfg.rot_weight_m
    eye = np.eye(len(cols)) * cfg.damping
    sel = np.arange(q.shape[0])
    q = q.copy()
    moving = np.ones(sel.size, dtype=bool)
    for it in range(max(int(cfg.max_iterations), int(cfg.iterations))):
        qs = q[sel]
        p, r, jac, _ = ch.fk(root_p[sel], root_r[sel], qs, jac=True)
        err = np.concatenate((pt[sel] - p, wr * _log_rot(rt[sel] @ np.swapaxes(r, 1, 2))), axis=1)  # (S, 6)
        # frames already at their target stop at once; past `iterations`, so do stalled ones
        keep = rowops.norm(err) > 0.1 * cfg.exact_tol_m
        if it >= int(cfg.iterations):
            keep &= (rowops.norm(err) > cfg.exact_tol_m) & moving
        if not keep.any():
            break
        if not keep.all():
            sel, qs, err, jac = sel[keep], qs[keep], err[keep], jac[keep]
        jac = jac.copy()
        jac[:, 3:] *= wr
        jt = np.swapaxes(jac, 1, 2)
        dq = np.linalg.solve(jt @ jac + eye, (jt @ err[..., None]))[..., 0]
        big = rowops.amax(np.abs(dq))[:, None]
        dq *= np.minimum(1.0, cfg.max_step_rad / np.maximum(big, 1e-12))
        new = np.clip(qs[:, cols] + dq, lo, hi)
        moving = rowops.amax(np.abs(new - qs[:, cols])) > cfg.stall_rad  # stalled frames (held by a limit) stop
        qs[:, cols] = new
        q[sel] = qs
    return q


def solve_leg_restart(ch: LegChain, root: Pose, q: np.ndarray, goal: Pose, *, lim: np.ndarray,
                      cfg: ContactFixConfig, q_bent: np.ndarray) -> np.ndarray:
    """:func:`solve_leg`, then frames still off target start again from a bent-knee pose ``q_bent`` (N,).

    A damped Gauss-Newton step cannot leave a straight knee held at its limit when the target needs it bent (the
    knee column vanishes there): those frames are solved again from the robot's default (bent) leg pose and keep
    whichever solution is nearer its target.
    """
    root_p, root_r = root
    pt, rt = goal
    q = solve_leg(ch, (root_p, root_r), q, (pt, rt), lim=lim, cfg=cfg)

    def resid(qq: np.ndarray, s: np.ndarray) -> np.ndarray:
        p, r, _, _ = ch.fk(root_p[s], root_r[s], qq)
        return rowops.norm(p - pt[s]) + cfg.rot_weight_m * rowops.norm(_log_rot(rt[s] @ np.swapaxes(r, 1, 2)))

    p, _, _, _ = ch.fk(root_p, root_r, q)
    bad = np.flatnonzero(rowops.norm(p - pt) > cfg.restart_tol_m)  # the foot still off: a straight-knee trap
    if bad.size:
        q2 = q[bad].copy()
        q2[:, ch.cols] = q_bent[ch.cols]
        q2 = solve_leg(ch, (root_p[bad], root_r[bad]), q2, (pt[bad], rt[bad]), lim=lim, cfg=cfg)
        better = resid(q2, bad) < resid(q[bad], bad)
        q[bad[better]] = q2[better]
    return q


def _robot_stance(chains: tuple[LegChain, ...], feet: list[tuple[np.ndarray, np.ndarray]], robot: CompiledRobot,
                  motion: RobotMotion, cfg: ContactFixConfig) -> np.ndarray:
    """Stance (T, F) from the robot motion itself: foot-site speed + sole height above the clip's floor."""
    sites = np.array([f.site_pos for f in robot.spec.feet], dtype=np.float64)
    site_w = np.stack([p + r @ s for (p, r), s in zip(feet, sites, strict=True)], axis=1)
    sole = np.stack([rowops.amin(sole_world(p, r, ch.sole_pts)[..., 2]) for (p, r), ch in
                     zip(feet, chains, strict=True)], axis=1)
    floor = robust_ground_offset(sole, None, 5.0)
    return kinematic_contacts(site_w, sole - floor, motion.dt, cfg.contacts)


def smooth_max(x: np.ndarray, frames: int) -> np.ndarray:
    """A smooth upper envelope of x >= 0: max-filter over 2·frames+1, then Gaussian σ = frames/2."""
    if frames < 1 or not x.any():
        return x
    return gaussian_filter1d(maximum_filter1d(x, 2 * frames + 1, mode="nearest"), frames / 2.0, mode="nearest")


def _smooth_delta(x: np.ndarray, dt: float, cfg: ContactFixConfig) -> np.ndarray:
    """Zero-phase Butterworth low-pass of a correction signal (T, ...) (the post stage's filter), or x."""
    if cfg.smooth_cutoff_hz <= 0 or x.shape[0] < 3 or cfg.smooth_cutoff_hz >= 0.5 / dt:
        return x
    return lowpass(x, cfg.smooth_cutoff_hz, dt, cfg.smooth_order)


def fix_contacts(robot: CompiledRobot, motion: RobotMotion, human: HumanContacts | None = None,
                 cfg: ContactFixConfig | None = None) -> RobotMotion:
    """Plant stance feet flat on z = 0, keep every sole point above the floor, by leg IK + root height.

    Args:
        robot: the ``CompiledRobot`` (its legs must be hinge chains from the root body to each foot body).
        motion: a post-processed motion (joints in the robot's dof order, heading-normalised is fine).
        human: the stance labels of the human clip it came from (same frame count,
            :func:`gbc_mj.post.human_contacts.human_contacts`), or None: the stance then comes from the robot.
        cfg: settings.

    Returns:
        A new :class:`RobotMotion`: ``joint_pos`` (leg joints changed, inside ``robot.joint_limits``) and
        ``root_pos_w`` (z only) updated; ``joint_pos_raw`` untouched; ``meta["contact_fix"]`` records the stance
        source and fraction, the ground shift and the max/mean joint and root changes.

    Raises:
        ConfigError: the motion's joints differ from the robot's, or the legs are not hinge chains.
    """
    cfg = cfg or ContactFixConfig()
    t0 = time.perf_counter()
    if tuple(motion.dof_names) != tuple(robot.dof_names):
        raise ConfigError(f"fix_contacts: motion dof_names {motion.dof_names} differ from robot "
                          f"{robot.name!r}'s {robot.dof_names}")
    chains = leg_chains(robot)
    t = motion.num_frames
    dt = motion.dt
    lim = np.asarray(robot.joint_limits, dtype=np.float64)
    q_in = np.clip(np.array(motion.joint_pos, dtype=np.float64), lim[:, 0], lim[:, 1])
    q = q_in.copy()
    root_in = np.array(motion.root_pos_w, dtype=np.float64)
    root_p = root_in.copy()
    root_r = np.ascontiguousarray(quat_to_mat(np.asarray(motion.root_quat_w, dtype=np.float64)))
    fk0 = [ch.fk(root_p, root_r, q) for ch in chains]
    feet = [(p, r) for p, r, _, _ in fk0]
    hips = [h for _, _, _, h in fk0]
    # 1. stance; 2. the ground under the stance soles
    stance, roll, source = _stance(robot, motion, chains, feet, human=human, cfg=cfg)
    ground = 0.0
    if cfg.ground_align:
        sole = np.stack([rowops.amin(sole_world(p, r, ch.sole_pts)[..., 2]) for (p, r), ch in
                         zip(feet, chains, strict=True)], axis=1)
        ground = robust_ground_offset(sole, stance, cfg.ground_percentile)
        root_p[:, 2] -= ground
        feet = [(p - [0.0, 0.0, ground], r) for p, r in feet]
        hips = [h - [0.0, 0.0, ground] for h in hips]
    # 3. foot targets; 4. the root lowered where a target is out of the leg's reach
    blend = int(round(cfg.blend_s / dt))
    targets = [foot_targets(p, r, stance[:, i], None if roll is None else roll[:, i], ch, blend_frames=blend,
                            dt=dt, cfg=cfg) for i, ((p, r), ch) in enumerate(zip(feet, chains, strict=True))]
    lower = _reach_lowering(chains, hips, feet, targets, dt=dt, cfg=cfg)
    root_p[:, 2] -= lower
    # 5. leg IK, exact
    q_bent = np.clip(np.asarray(robot.default_joint_pos, dtype=np.float64), lim[:, 0], lim[:, 1])
    for ch, goal in zip(chains, targets, strict=True):
        q = solve_leg_restart(ch, (root_p, root_r), q, goal, lim=lim, cfg=cfg, q_bent=q_bent)
    q_exact = q.copy()
    # 6. temporal smoothness: the joint and root corrections are low-passed (zero phase) before they are applied
    cols = np.concatenate([c.cols for c in chains])
    delta = _smooth_delta(np.column_stack((q[:, cols] - q_in[:, cols], root_p[:, 2] - root_in[:, 2])), dt, cfg)
    q[:, cols] = np.clip(q_in[:, cols] + delta[:, :-1], lim[cols, 0], lim[cols, 1])
    root_p[:, 2] = root_in[:, 2] + delta[:, -1]
    # ... then exact again where it matters (planted feet, swing soles in the contact band)
    root = (root_p, root_r)
    for i, (ch, goal) in enumerate(zip(chains, targets, strict=True)):
        ik = _LegIK(ch, lim, cfg, q_bent)
        q = ik.replant(stance[:, i], root, q, q_exact, goal=goal, dt=dt)
        q = ik.rest_on_edge(np.flatnonzero(stance[:, i]), root, q)
    # 7. safety: no sole point below the floor (a clamped or unreachable foot lifts the root, smoothly)
    final = [ch.fk(root_p, root_r, q)[:2] for ch in chains]
    low = np.min([rowops.amin(sole_world(p, r, ch.sole_pts)[..., 2]) for (p, r), ch in
                  zip(final, chains, strict=True)], axis=0)
    lift = np.where(low < -cfg.floor_tol_m, -low, 0.0)
    lift = np.maximum(smooth_max(lift, int(round(cfg.lift_smooth_s / dt))), lift)
    root_p[:, 2] += lift
    resid = [rowops.norm(p - pt) for (p, _), (pt, _) in zip(final, targets, strict=True)]
    dq = np.abs(q - motion.joint_pos)
    droot = rowops.norm(root_p - motion.root_pos_w)
    seconds = time.perf_counter() - t0
    info = {
        "stance_source": source, "stance_fraction": [float(v) for v in stance.mean(axis=0)],
        "ground_shift_m": float(ground), "max_root_lowering_m": float(lower.max()),
        "max_safety_lift_m": float(lift.max()), "max_joint_change_rad": float(dq.max()),
        "mean_joint_change_rad": float(dq[:, cols].mean()),
        "max_root_change_m": float(droot.max()), "mean_root_change_m": float(droot.mean()),
        "max_stance_residual_m": float(max((r[stance[:, i]].max() if stance[:, i].any() else 0.0)
                                           for i, r in enumerate(resid))),
        "seconds": seconds, "us_per_frame": seconds * 1e6 / t,
    }
    return motion.replace(joint_pos=q, root_pos_w=root_p, meta={**motion.meta, "contact_fix": info},
                          foot_contact_human=stance if source == "human" else motion.foot_contact_human)


def _stance(robot: CompiledRobot, motion: RobotMotion, chains: tuple[LegChain, ...], feet: list[Pose], *,
            human: HumanContacts | None, cfg: ContactFixConfig) -> tuple[np.ndarray, np.ndarray | None, str]:
    """(stance (T, F), the heel/toe roll to keep (T, F) or None, its source "human" / "robot")."""
    t = motion.num_frames
    if human is not None and cfg.use_human and len(chains) == 2 and human.num_frames == t:
        heel, toe, pitch = human.heel, human.toe, human.foot_pitch_rad
        roll = None
        if cfg.allow_roll:
            th = np.where(heel & ~toe, np.maximum(pitch, 0.0), np.where(toe & ~heel, np.minimum(pitch, 0.0), 0.0))
            roll = gaussian_filter1d(th, 1.0, axis=0, mode="nearest")
        return heel | toe, roll, "human"
    if human is not None and cfg.use_human:
        _LOG.info("fix_contacts: human labels have %d frames, motion %d (or not 2 feet); robot-side stance",
                  human.num_frames, t)
    return _robot_stance(chains, feet, robot, motion, cfg), None, "robot"


def _reach_lowering(chains: tuple[LegChain, ...], hips: list[np.ndarray], feet: list[Pose], targets: list[Pose],
                    *, dt: float, cfg: ContactFixConfig) -> np.ndarray:
    """(T,) how far the root goes down so every foot target is within its leg's reach [m] (the hip moves with
    the root: no FK needed); max-filtered and smoothed."""
    need = np.zeros(hips[0].shape[0])
    for ch, hip, (p0, _), (pt, _) in zip(chains, hips, feet, targets, strict=True):
        need = np.maximum(need, reach_deficit(ch, pt - hip, rowops.norm(p0 - hip), reach_margin=cfg.reach_margin,
                                              max_m=cfg.max_root_lowering_m))
    return smooth_max(need, int(round(cfg.reach_smooth_s / dt)))


def reach_deficit(ch: LegChain, to_target: np.ndarray, natural_m: np.ndarray, *, reach_margin: float,
                  max_m: float) -> np.ndarray:
    """(T,) how far the hip must come down [m] (capped at ``max_m``) so a foot target ``to_target`` (T, 3) away
    from it is within ``reach_margin`` of the straight leg, or within the input's own hip-foot distance
    ``natural_m`` (T,) where that is longer (never beyond 0.999 of the straight leg)."""
    lim_len = np.maximum(ch.reach_m * reach_margin, np.minimum(natural_m, ch.reach_m * 0.999))
    rad = lim_len ** 2 - (to_target[:, :2] ** 2).sum(axis=1)
    s = np.where(rad > 0, -to_target[:, 2] - np.sqrt(np.maximum(rad, 0.0)), 0.0)
    return np.clip(s, 0.0, max_m)


@dataclass(frozen=True)
class _LegIK:
    """The exact passes on one leg after the smoothing."""

    ch: LegChain
    lim: np.ndarray
    cfg: ContactFixConfig
    q_bent: np.ndarray

    def replant(self, st: np.ndarray, root: Pose, q: np.ndarray, q_exact: np.ndarray, *, goal: Pose,
                dt: float) -> np.ndarray:
        """The smoothing moves planted feet (they slide, sink or float by millimetres at the stance edges) and
        lowers swing soles into the contact band. Those frames only are solved again from the smoothed joints:
        stance feet to their planted pose (flat at z = 0, held), swing feet up to their clearance; elsewhere the
        smooth correction stands."""
        ch, cfg = self.ch, self.cfg
        (root_p, root_r), (pt, rt) = root, goal
        q[np.ix_(st, ch.cols)] = q_exact[np.ix_(st, ch.cols)]  # stance: the exact solution (the root barely moved)
        p, r, _, _ = ch.fk(root_p, root_r, q)
        off = st & ((rowops.norm(p - pt) > cfg.exact_tol_m)
                    | (rowops.norm(_log_rot(rt @ np.swapaxes(r, 1, 2))) > cfg.exact_tol_m / cfg.rot_weight_m))
        low = rowops.amin(sole_world(p, r, ch.sole_pts)[..., 2])
        deficit = np.where(st, 0.0, swing_clearance(st, dt, cfg) - low)
        up = deficit > cfg.exact_tol_m
        # a swing foot the smoothing left far from its target (clip ends) goes back to the target itself
        far = rowops.norm(p - pt) > cfg.swing_far_m
        lifted = p + np.maximum(deficit, 0.0)[:, None] * [0.0, 0.0, 1.0]
        goal_p = np.where((st | far)[:, None], pt, lifted)
        goal_r = np.where((st | far)[:, None, None], rt, r)
        up |= ~st & far
        sel = np.flatnonzero(off | up)
        if sel.size:  # warm start from the unsmoothed solution (the smoothed one can be far off at clip ends)
            qs = q[sel].copy()
            qs[:, ch.cols] = q_exact[sel][:, ch.cols]
            q[sel] = solve_leg_restart(ch, (root_p[sel], root_r[sel]), qs, (goal_p[sel], goal_r[sel]),
                                       lim=self.lim, cfg=cfg, q_bent=self.q_bent)
        return q

    def rest_on_edge(self, edge: np.ndarray, root: Pose, q: np.ndarray) -> np.ndarray:
        """A stance foot (frames ``edge``) the ankle limits keep from lying flat rests on its lowest edge at
        z = 0, tilted as little as the limits allow (rather than dipping a corner into the floor, which made the
        safety lift raise the whole body and float the other foot)."""
        ch, cfg = self.ch, self.cfg
        root_p, root_r = root
        for _ in range(cfg.edge_rounds):
            if not edge.size:
                break
            p, r, _, _ = ch.fk(root_p[edge], root_r[edge], q[edge])
            low = rowops.amin(sole_world(p, r, ch.sole_pts)[..., 2])
            bad = np.abs(low) > cfg.floor_tol_m
            edge, p, r, low = edge[bad], p[bad], r[bad], low[bad]
            if not edge.size:
                break
            goal = p - low[:, None] * [0.0, 0.0, 1.0]
            q_try = solve_leg(ch, (root_p[edge], root_r[edge]), q[edge], (goal, r), lim=self.lim, cfg=cfg)
            p2, r2, _, _ = ch.fk(root_p[edge], root_r[edge], q_try)
            low2 = rowops.amin(sole_world(p2, r2, ch.sole_pts)[..., 2])
            ok = (np.abs(low2) < np.abs(low)) & (rowops.norm(p2[:, :2] - p[:, :2]) < cfg.swing_far_m)
            q[edge[ok]] = q_try[ok]  # only where it helped (a straight knee can send the step astray)
            edge = edge[ok]  # frames that did not improve are as good as the limits allow
        return q
