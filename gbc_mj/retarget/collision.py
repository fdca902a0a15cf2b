"""Self-collision avoidance: every collidable non-adjacent geom pair pushed to a clearance, smoothly in time.

The retargeted pose follows the human's keypoints, and a human's hands hang and swing where a robot has wide
hip motors, a box torso and a pelvis (on real clips: G1 hands 5-7 cm inside the hip links and the torso). This
step moves the joints the least it can so that no pair of geoms MuJoCo would collide (different bodies, not
parent and child, not excluded, contype/conaffinity compatible: the rule of ``mj_collision``) penetrates and
pairs at least ``margin_min_dofs`` dofs apart (limbs against the body and each other) are ``margin_m`` apart,
on the compiled model the checks replay; the legs of planted feet are the last to move. The pipeline runs it
on the final joint angles, after the post-processing low-pass and the foot planting (both move limbs);
``retarget()`` runs it after its Gauss–Newton polish when called on its own.

Cost decides the layout (the whole pipeline must stay above 10 k output frames/s on 2 cores):

1. **Broad phase, all frames, numpy** (:func:`candidates`): bounding spheres per window of 8 frames (every
   pair at once), a joint-space Lipschitz bound per flagged window, then per frame bounding spheres, bounding
   capsules (exact for capsules and spheres) and separating axes for boxes. All conservative: a pair closer
   than the threshold is never dropped (``tests/test_collision.py`` compares with a slow per-frame reference).
2. **Narrow phase, candidates only, MuJoCo** (:func:`narrow_phase`): ``mujoco.mj_geomDistance`` on each
   candidate, with the geoms' world poses written into a scratch ``MjData`` (no ``mj_kinematics`` needed):
   signed distance and the closest points on both geoms.
3. **Step, violating frames only, vectorised over frames** (:func:`_solve`): for every pair closer than the
   margin the distance's gradient is nᵀ(J(p₂) − J(p₁)), n the unit normal from geom 1 to geom 2, J the
   analytic point Jacobian (hinge column axis × (p − anchor)). One damped least-squares step per frame in
   contact space, Δq = M⁻¹Jᵀ(J M⁻¹ Jᵀ + μI)⁻¹(margin − d), with a diagonal metric M = α + β·diag(JₖᵀWJₖ),
   Jₖ the mapping keypoints' Jacobian: a dof that moves heavily weighted keypoints (a hip moves the foot) is
   expensive, so a hand leaves a thigh by moving the arm. The step is capped (trust region) and projected into
   the joint limits; a dof pushed against a limit is frozen for the next iteration.
4. **Smooth in time** (:func:`_spread`): the per-frame correction is dilated (signed max over ±2σ) and
   low-passed (Gaussian σ = ``smooth_sigma_s``, truncated at 3σ), the trajectory re-checked, and frames still
   too close get another round on top. Frames farther than the kernel from every contact frame are returned
   bit-identical.

Distances still below ``accept_m`` after the last round are reported (:class:`CollisionStats`), never hidden.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
import torch
from scipy.ndimage import gaussian_filter1d, maximum_filter1d

from gbc_mj.errors import ConfigError
from gbc_mj.retarget.torch_fk import TorchFK
from gbc_mj.robot.kinematics import KinematicFrames, kinematics, root_at_origin_qpos, scratch_data
from gbc_mj.robot.model import CompiledRobot, is_collision_geom
from gbc_mj.transforms import cross3

_LOG = logging.getLogger(__name__)


@dataclass(frozen=True)
class CollisionConfig:
    """Settings of :func:`avoid_self_collision`.

    Attributes:
        enabled: run the step (False: the retargeter's pose is kept as it is).
        margin_m: clearance every non-adjacent geom pair is pushed to [m]. The check flags penetration (< 0);
            the margin absorbs what the post-processing low-pass and the foot planting change afterwards.
        iterations: damped least-squares steps per round (each re-measures the distances).
        rounds: smoothing rounds (step, low-pass, re-check).
        damping: μ added to J M⁻¹ Jᵀ [m²].
        dof_weight: α, the metric's constant part per dof [m²/rad²]: the cost of a joint motion that moves
            no keypoint.
        keypoint_weight: β, the weight of the mapping keypoints' motion (weighted as in the mapping table) in
            the metric [1].
        smooth_sigma_s: standard deviation of the Gaussian low-pass of the correction [s] (0 = none).
        accept_m: a round ends a frame's treatment once every pair is at least this far apart [m]
            (between 0 and ``margin_m``).
        max_step_rad: largest change of any dof in one iteration [rad] (a trust region for the linearisation).
        margin_min_dofs: pairs with fewer dofs between their bodies (a motor housing and the link two joints
            up: a G1 hip-roll motor and the pelvis) only have to stop penetrating (margin and accept 0); the
            margin is for limbs against the body and each other (hands, forearms vs torso, pelvis, thighs;
            knee-knee; foot-foot), where a small joint change buys the clearance.
        foot_weight: the metric of the dofs that move a planted foot times this [1]: a few millimetres of leg
            motion under a planted foot already read as foot skating, so a hand leaves a thigh by the arm and
            crossing feet or knees part by the swing leg.
    """

    enabled: bool = True
    margin_m: float = 0.01
    iterations: int = 3
    rounds: int = 6
    damping: float = 1e-5
    dof_weight: float = 1e-3
    keypoint_weight: float = 1.0
    smooth_sigma_s: float = 0.04
    accept_m: float = 0.005
    max_step_rad: float = 0.2
    foot_weight: float = 100.0
    margin_min_dofs: int = 3

    def __post_init__(self) -> None:
        if not self.margin_m >= 0:
            raise ConfigError(f"CollisionConfig.margin_m must be >= 0 [m], got {self.margin_m}")
        if not 0 <= self.accept_m <= self.margin_m:
            raise ConfigError(f"CollisionConfig.accept_m must be in [0, margin_m = {self.margin_m}] [m], "
                              f"got {self.accept_m}")
        if int(self.iterations) < 1 or int(self.rounds) < 1:
            raise ConfigError(f"CollisionConfig.iterations and rounds must be >= 1, got {self.iterations}, "
                              f"{self.rounds}")
        if not self.damping > 0 or not self.dof_weight > 0 or not self.keypoint_weight >= 0:
            raise ConfigError("CollisionConfig.damping and dof_weight must be > 0 and keypoint_weight >= 0, "
                              f"got {self.damping}, {self.dof_weight}, {self.keypoint_weight}")
        if int(self.margin_min_dofs) < 0:
            raise ConfigError(f"CollisionConfig.margin_min_dofs must be >= 0, got {self.margin_min_dofs}")
        if not self.foot_weight >= 1:
            raise ConfigError(f"CollisionConfig.foot_weight must be >= 1, got {self.foot_weight}")
        if not self.max_step_rad > 0:
            raise ConfigError(f"CollisionConfig.max_step_rad must be > 0 [rad], got {self.max_step_rad}")
        if not self.smooth_sigma_s >= 0:
            raise ConfigError(f"CollisionConfig.smooth_sigma_s must be >= 0 [s], got {self.smooth_sigma_s}")


@dataclass(frozen=True)
class CollisionStats:
    """What the step did to one clip.

    Attributes:
        frames_in_contact: frames with some pair closer than the margin before the step.
        frames_changed: frames whose joint angles changed (contact frames plus the low-pass's spread).
        min_dist_before_m: smallest pair distance before [m] (+inf: no pair within the margin).
        min_dist_after_m: the same after [m].
        frames_below_accept: frames still below ``accept_m`` after the last round.
        seconds: wall time of the step.
    """

    frames_in_contact: int
    frames_changed: int
    min_dist_before_m: float
    min_dist_after_m: float
    frames_below_accept: int
    seconds: float

    def as_dict(self) -> dict[str, float | int | None]:
        """Plain fields; an infinite distance (no pair within the margin) is None."""
        return {k: (None if isinstance(v, float) and not np.isfinite(v) else v)
                for k, v in dataclasses.asdict(self).items()}


@dataclass(frozen=True)
class CollisionResult:
    joint_pos: np.ndarray  # (T, N) corrected joint angles (inside the limits)
    changed: np.ndarray  # (T,) bool: rows that differ from the input
    stats: CollisionStats


@dataclass(frozen=True)
class Contacts:
    """Pairs closer than a threshold, one row per (frame, pair).

    Attributes:
        frame: (C,) frame index. pair: (C,) index into the plan's pair list. dist: (C,) signed distance [m].
        p1, p2: (C, 3) closest points on geom 1 and geom 2, world frame [m]. normal: (C, 3) unit normal from
            geom 1 towards geom 2 (the direction in which geom 2 must move to separate).
    """

    frame: np.ndarray
    pair: np.ndarray
    dist: np.ndarray
    p1: np.ndarray
    p2: np.ndarray
    normal: np.ndarray


# --------------------------------------------------------------------------------------------------- plan
@dataclass(frozen=True)
class _Plan:
    geoms: np.ndarray  # (G,) collision geom ids
    geom_body: np.ndarray  # (G,) their bodies
    geom_pos: np.ndarray  # (G, 3) geom positions in their body frames
    geom_rot: np.ndarray  # (G, 3, 3) geom orientations in their body frames
    seg_half: np.ndarray  # (G, 3) bounding-capsule half segment, body frame
    geom_half_local: np.ndarray  # (G, 3) float32 bounding-capsule half segment, geom frame
    seg_radius: np.ndarray  # (G,) bounding-capsule radius
    rbound: np.ndarray  # (G,) bounding-sphere radius about the geom centre
    box_half: np.ndarray  # (G, 3) half sizes of box geoms (0 for the others), geom frame
    is_box: np.ndarray  # (G,) bool
    box_axis_aligned: bool  # every box's frame is its body's (no geom rotation to apply)
    seg_half32: np.ndarray  # float32 copies for the broad phase
    seg_radius32: np.ndarray
    box_half32: np.ndarray
    geom_rot32: np.ndarray
    lipschitz: np.ndarray  # (P, N) float32: how far a unit change of dof j can move a point of one of the
    # pair's geoms relative to the other [m/rad] (0 for dofs that move both or neither)
    pair_a: np.ndarray  # (P,) geom slots (into geoms) of each pair
    pair_b: np.ndarray
    ancestry: np.ndarray  # (nbody, N) bool: dof moves body
    dof_joint: np.ndarray  # (N,) MuJoCo joint of each dof
    dof_hinge: np.ndarray  # (N,) bool
    kp_bodies: np.ndarray  # (K,) mapping bodies
    kp_offsets: np.ndarray  # (K, 3)
    kp_weights: np.ndarray  # (K,)
    foot_dofs: np.ndarray  # (F, N) bool: the dof moves foot f's body
    pair_dofs: np.ndarray  # (P,) number of dofs that move one of the pair's bodies and not the other


_TOL_M = 1e-4  # a pair this close to its target counts as there: the linearised steps approach it from below


def collision_pairs(model: mujoco.MjModel, geoms: list[int] | np.ndarray) -> list[tuple[int, int]]:
    """The geom pairs among ``geoms`` that ``mj_collision`` tests: different weld bodies, not a welded body
    and its parent (unless the parent filter is disabled), compatible contype/conaffinity, not excluded."""
    weld, parent = np.asarray(model.body_weldid), np.asarray(model.body_parentid)
    filter_parent = not (model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_FILTERPARENT))
    excluded = {(int(s) >> 16, int(s) & 0xFFFF) for s in np.asarray(model.exclude_signature)}
    out = []
    gl = [int(g) for g in geoms]
    for i, a in enumerate(gl):
        for b in gl[i + 1:]:
            ba, bb = int(model.geom_bodyid[a]), int(model.geom_bodyid[b])
            wa, wb = int(weld[ba]), int(weld[bb])
            if wa == wb:
                continue
            if filter_parent and wa != 0 and wb != 0 and (wa == weld[parent[wb]] or wb == weld[parent[wa]]):
                continue
            if not ((model.geom_contype[a] & model.geom_conaffinity[b])
                    or (model.geom_contype[b] & model.geom_conaffinity[a])):
                continue
            if (min(ba, bb), max(ba, bb)) in excluded:
                continue
            out.append((a, b))
    return out


def _bounding_capsule(gtype: int, size: np.ndarray, rbound: float) -> tuple[np.ndarray, float]:
    """(half segment in the geom frame, radius) of a capsule that contains the geom."""
    g = mujoco.mjtGeom
    if gtype == g.mjGEOM_SPHERE:
        return np.zeros(3), float(size[0])
    if gtype in (g.mjGEOM_CAPSULE, g.mjGEOM_CYLINDER):  # a cylinder lies inside the capsule of its radius
        return np.array([0.0, 0.0, size[1]]), float(size[0])
    if gtype == g.mjGEOM_BOX:
        ax = int(np.argmax(size))
        half = np.zeros(3)
        half[ax] = size[ax]
        others = np.delete(size[:3], ax)
        return half, float(np.hypot(*others))
    return np.zeros(3), float(rbound)  # anything else: its bounding sphere


def _plan(robot: CompiledRobot) -> _Plan:
    """The robot's :class:`_Plan`, built once (``robot.derived``)."""
    return robot.derived.get(_build_plan)


def _build_plan(robot: CompiledRobot) -> _Plan:
    m = robot.model
    geoms = np.array([g for g in range(m.ngeom) if g != robot.floor_geom_id and is_collision_geom(m, g)
                      and m.geom_bodyid[g] != 0], dtype=np.int64)
    slot = {int(g): i for i, g in enumerate(geoms)}
    pairs = collision_pairs(m, geoms)
    rot = np.zeros((len(geoms), 9))
    for i, g in enumerate(geoms):
        mujoco.mju_quat2Mat(rot[i], m.geom_quat[g])
    rot = rot.reshape(-1, 3, 3)
    half = np.zeros((len(geoms), 3))
    half_local = np.zeros((len(geoms), 3))
    rad = np.zeros(len(geoms))
    for i, g in enumerate(geoms):
        h, r = _bounding_capsule(int(m.geom_type[g]), np.asarray(m.geom_size[g]), float(m.geom_rbound[g]))
        half[i], half_local[i], rad[i] = rot[i] @ h, h, r
    fk = TorchFK(robot, torch.float64)  # its ancestry table and dof -> joint map
    ancestry = np.asarray(fk.ancestry, dtype=bool)
    dof_joint = np.asarray(fk.dof_joint_ids, dtype=np.int64)
    hinge = np.asarray(m.jnt_type)[dof_joint] == int(mujoco.mjtJoint.mjJNT_HINGE)
    is_box = np.asarray(m.geom_type)[geoms] == int(mujoco.mjtGeom.mjGEOM_BOX)
    box_half = np.where(is_box[:, None], np.asarray(m.geom_size, np.float64)[geoms], 0.0)
    plan = _Plan(
        geoms=geoms, geom_body=np.asarray(m.geom_bodyid)[geoms],
        geom_pos=np.asarray(m.geom_pos, np.float64)[geoms], geom_rot=rot, seg_half=half,
        geom_half_local=half_local.astype(np.float32), seg_radius=rad,
        rbound=np.asarray(m.geom_rbound, np.float64)[geoms],
        box_half=box_half, is_box=is_box, box_axis_aligned=bool(np.allclose(rot[is_box], np.eye(3))),
        seg_half32=half.astype(np.float32), seg_radius32=rad.astype(np.float32),
        box_half32=box_half.astype(np.float32), geom_rot32=rot.astype(np.float32),
        lipschitz=_lipschitz(m, pairs, ancestry=ancestry, dof_joint=dof_joint, hinge=hinge
                             ).astype(np.float32),
        pair_a=np.array([slot[a] for a, _ in pairs], dtype=np.int64),
        pair_b=np.array([slot[b] for _, b in pairs], dtype=np.int64),
        ancestry=ancestry, dof_joint=dof_joint,
        dof_hinge=hinge, kp_bodies=np.array(robot.mapping_body_ids, dtype=np.int64),
        kp_offsets=np.array(robot.mapping_offsets, dtype=np.float64),
        kp_weights=np.array(robot.mapping_weights, dtype=np.float64),
        foot_dofs=_foot_dofs(robot, ancestry),
        pair_dofs=np.array([int(np.sum(ancestry[m.geom_bodyid[a]] != ancestry[m.geom_bodyid[b]]))
                            for a, b in pairs], dtype=np.int64))
    return plan


def _foot_dofs(robot: CompiledRobot, ancestry: np.ndarray) -> np.ndarray:
    """(F, N): per foot (robot order), the dofs that move its body (its site's body, else its geoms')."""
    m = robot.model
    sites = np.asarray(getattr(robot, "foot_site_ids", ()), dtype=np.int64)
    geoms = tuple(getattr(robot, "foot_geom_ids", ()))
    out = []
    for f in range(max(len(sites), len(geoms))):
        b = int(m.site_bodyid[sites[f]]) if f < len(sites) else int(m.geom_bodyid[geoms[f][0]])
        out.append(ancestry[b])
    return np.asarray(out, dtype=bool).reshape(-1, ancestry.shape[1])


def _lipschitz(m: mujoco.MjModel, pairs: list[tuple[int, int]], *, ancestry: np.ndarray,
               dof_joint: np.ndarray, hinge: np.ndarray) -> np.ndarray:
    """(P, N): for a dof that moves one geom of a pair but not the other, an upper bound on the distance of
    any point of the moved geom from the joint's anchor over all poses (triangle inequality along the body
    chain: anchor -> child body origins -> geom centre, plus the geom's bounding radius); 1 for a slide."""
    n = len(dof_joint)
    out = np.zeros((len(pairs), n))
    jbody = np.asarray(m.jnt_bodyid)[dof_joint]
    parent = np.asarray(m.body_parentid)

    def reach(j: int, g: int) -> float:
        b = int(m.geom_bodyid[g])
        chain = [b]
        while chain[-1] != jbody[j]:
            chain.append(int(parent[chain[-1]]))
        chain = chain[::-1]  # joint body ... geom body
        if len(chain) == 1:
            return float(np.linalg.norm(m.geom_pos[g] - m.jnt_pos[dof_joint[j]]) + m.geom_rbound[g])
        total = float(np.linalg.norm(m.body_pos[chain[1]] - m.jnt_pos[dof_joint[j]]))
        total += sum(float(np.linalg.norm(m.body_pos[c])) for c in chain[2:])
        for c in chain[1:]:  # a joint off its body's origin moves that origin about its anchor
            adr, num = int(m.body_jntadr[c]), int(m.body_jntnum[c])
            offs = [float(np.linalg.norm(m.jnt_pos[k])) for k in range(adr, adr + num)]
            total += 2 * max(offs, default=0.0)
        return total + float(np.linalg.norm(m.geom_pos[g]) + m.geom_rbound[g])

    for p, (ga, gb) in enumerate(pairs):
        ba, bb = int(m.geom_bodyid[ga]), int(m.geom_bodyid[gb])
        for j in range(n):
            if ancestry[ba, j] == ancestry[bb, j]:
                continue
            if not hinge[j]:
                out[p, j] = 1.0
                continue
            out[p, j] = reach(j, ga if ancestry[ba, j] else gb)
    return out


# ----------------------------------------------------------------------------------------- broad + narrow
def _seg_seg_dist(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """(...,) distances between segments p1-q1 and p2-q2 (..., 3) (Ericson, Real-Time Collision Detection,
    5.1.9; degenerate segments included)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = (d1 * d1).sum(-1)
    e = (d2 * d2).sum(-1)
    f = (d2 * r).sum(-1)
    c = (d1 * r).sum(-1)
    b = (d1 * d2).sum(-1)
    tiny = 1e-12
    denom = a * e - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(denom > tiny, np.clip((b * f - c * e) / np.where(denom > tiny, denom, 1.0), 0, 1), 0.0)
        t = np.where(e > tiny, (b * s + f) / np.where(e > tiny, e, 1.0), 0.0)
        s_lo = np.where(a > tiny, np.clip(-c / np.where(a > tiny, a, 1.0), 0, 1), 0.0)
        s_hi = np.where(a > tiny, np.clip((b - c) / np.where(a > tiny, a, 1.0), 0, 1), 0.0)
    s = np.where(t < 0, s_lo, np.where(t > 1, s_hi, s))
    t = np.clip(t, 0, 1)
    diff = (p1 + d1 * s[..., None]) - (p2 + d2 * t[..., None])
    return np.sqrt((diff * diff).sum(-1))


def _geom_world(plan: _Plan, fr: KinematicFrames, rows: np.ndarray | slice) -> tuple[np.ndarray, np.ndarray]:
    """(F, G, 3) geom centres and (F, G, 3, 3) bodies' rotations of the geoms, world frame."""
    bmat = fr.body_mat_w[rows][:, plan.geom_body]
    centre = fr.body_pos_w[rows][:, plan.geom_body] + np.einsum("fgij,gj->fgi", bmat, plan.geom_pos)
    return centre, bmat


_WINDOW = 8  # frames per bounding-sphere window (the (windows, G, G) test costs 1/8 of a per-frame one)


def _geom_centres(plan: _Plan, fr: KinematicFrames, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(F, G, 3) geom centres (float32) and (F, G, 3, 3) their bodies' orientations (float32), world frame."""
    full = len(rows) == fr.body_pos_w.shape[0] and bool(np.all(rows == np.arange(len(rows))))
    bp = fr.body_pos_w if full else fr.body_pos_w[rows]
    bm = fr.body_mat_w if full else fr.body_mat_w[rows]
    bm = bm[:, plan.geom_body].astype(np.float32)
    gp = plan.geom_pos.astype(np.float32)
    centre = bp[:, plan.geom_body].astype(np.float32)
    for j in range(3):
        centre += bm[:, :, :, j] * gp[None, :, j, None]
    return centre, bm


def _mv(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(S, 3) m @ v for (S, 3, 3) m and (S, 3) v, written out (faster than a reduction over a 3-axis)."""
    return m[:, :, 0] * v[:, 0:1] + m[:, :, 1] * v[:, 1:2] + m[:, :, 2] * v[:, 2:3]


def _mtv(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(S, 3) mᵀ @ v for (S, 3, 3) m and (S, 3) v."""
    return m[:, 0, :] * v[:, 0:1] + m[:, 1, :] * v[:, 1:2] + m[:, 2, :] * v[:, 2:3]


def _lower_bound(plan: _Plan, centre: np.ndarray, bmat: np.ndarray, *, fi: np.ndarray, ia: np.ndarray,
                 ib: np.ndarray) -> np.ndarray:
    """(S,) lower bounds on the distance of geom slots ``ia``/``ib`` at rows ``fi`` of ``centre``/``bmat``:
    bounding capsules for capsule/sphere pairs (exact), separating axes along the box faces for pairs with a
    box."""
    ma, mb = bmat[fi, ia], bmat[fi, ib]  # (S, 3, 3) body orientations
    ca, cb = centre[fi, ia], centre[fi, ib]
    dc = cb - ca
    ha = _mv(ma, plan.seg_half32[ia])  # half segments, world (body-frame ones rotated)
    hb = _mv(mb, plan.seg_half32[ib])
    box_a, box_b = plan.is_box[ia], plan.is_box[ib]
    lower = np.full(len(fi), -np.inf, dtype=np.float32)
    cap = np.flatnonzero(~box_a & ~box_b)
    if len(cap):
        p, q = ca[cap], cb[cap]
        lower[cap] = _seg_seg_dist(p - ha[cap], p + ha[cap], q - hb[cap], q + hb[cap]) \
            - plan.seg_radius32[ia[cap]] - plan.seg_radius32[ib[cap]]
    for is_box_side, g_box, m_box, g_oth, m_oth, h_oth, o_is_box in (
            (box_a, ia, ma, ib, mb, hb, box_b), (box_b, ib, mb, ia, ma, ha, box_a)):
        sel = np.flatnonzero(is_box_side)
        if len(sel) == 0:
            continue
        axes = m_box[sel]
        if not plan.box_axis_aligned:
            axes = np.matmul(axes, plan.geom_rot32[g_box[sel]])  # columns: the box's face normals, world
        gap = np.abs(_mtv(axes, dc[sel])) - plan.box_half32[g_box[sel]]  # (S', 3) along each face normal
        ext = np.abs(_mtv(axes, h_oth[sel])) + plan.seg_radius32[g_oth[sel]][:, None]
        both = np.flatnonzero(o_is_box[sel])
        if len(both):  # box against box: the other box's half extent along each normal
            oth_axes = m_oth[sel[both]]
            if not plan.box_axis_aligned:
                oth_axes = np.matmul(oth_axes, plan.geom_rot32[g_oth[sel[both]]])
            proj = np.abs(np.matmul(axes[both].transpose(0, 2, 1), oth_axes))
            ext[both] = (proj * plan.box_half32[g_oth[sel[both]]][:, None, :]).sum(-1)
        lower[sel] = np.maximum(lower[sel], (gap - ext).max(1))
    return lower


def candidates(plan: _Plan, fr: KinematicFrames, rows: np.ndarray, threshold: float | np.ndarray,
               joint_pos: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(frame rows, pairs) whose geoms may be closer than ``threshold`` [m] (a number, or one per pair (P,)),
    grouped by frame.

    Conservative tests, each on the survivors of the one before:

    1. per window of ``_WINDOW`` frames, every pair at once as a (windows, G, G) block: each geom lies in the
       sphere of radius rbound + D about its centre at the window's middle frame, D its centre's largest
       excursion from there within the window;
    2. (with ``joint_pos``, the (F, N) angles of ``rows``) per flagged window and pair, the lower bound of
       test 4 at the middle frame minus Σ_j R_j·max|q_j − q_j(mid)| over the window: a hinge j between the
       geoms moves no point of them by more than R_j·|Δq_j|, R_j bounding the point's distance from the
       joint's anchor (:func:`_lipschitz`), so the distance changes by at most that sum;
    3. per frame, the pairs of the windows still flagged: bounding spheres;
    4. bounding capsules (exact for capsules and spheres) and, for boxes, the separating-axis bound along the
       box's face normals (:func:`_lower_bound`).
    """
    if len(plan.pair_a) == 0 or len(rows) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    g = len(plan.geoms)
    a, b = plan.pair_a, plan.pair_b
    is_pair = np.zeros((g, g), dtype=bool)
    is_pair[a, b] = True
    pair_id = np.full((g, g), -1, dtype=np.int64)
    pair_id[a, b] = np.arange(len(a))
    rb = plan.rbound.astype(np.float32)
    thr_p = np.broadcast_to(np.asarray(threshold, dtype=np.float32), (len(a),))  # (P,)
    thr_g = np.zeros((g, g), dtype=np.float32)
    thr_g[a, b] = thr_p
    centre, bmat = _geom_centres(plan, fr, rows)
    f_all = len(rows)
    nw = -(-f_all // _WINDOW)
    # frames of each window; the last one repeats its end
    idx = np.minimum(np.arange(nw * _WINDOW), f_all - 1).reshape(nw, _WINDOW)
    mid = idx[:, _WINDOW // 2]
    c_mid = centre[mid]  # (nw, G, 3)
    dev = centre[idx] - c_mid[:, None]  # (nw, K, G, 3)
    rad = rb[None] + np.sqrt((dev * dev).sum(-1)).max(1)  # (nw, G)
    d2 = np.zeros((nw, g, g), dtype=np.float32)
    for k in range(3):
        dd = c_mid[:, None, :, k] - c_mid[:, :, None, k]
        d2 += dd * dd
    reach = rad[:, :, None] + rad[:, None, :] + thr_g[None]
    w, ia, ib = np.nonzero((d2 < reach * reach) & is_pair[None])
    if len(w) and joint_pos is not None:
        q = np.asarray(joint_pos, dtype=np.float32)
        dq = np.abs(q[idx] - q[mid][:, None]).max(1)  # (nw, N)
        pid = pair_id[ia, ib]
        lip = (dq[w] * plan.lipschitz[pid]).sum(-1)
        still = _lower_bound(plan, centre, bmat, fi=mid[w], ia=ia, ib=ib) - lip < thr_p[pid]
        w, ia, ib = w[still], ia[still], ib[still]
    if len(w) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    fi = idx[w].ravel()  # every frame of each flagged window
    ia, ib = np.repeat(ia, _WINDOW), np.repeat(ib, _WINDOW)
    if nw * _WINDOW != f_all:  # drop the repeated padding frames of the last window
        ok = np.ones(len(fi), bool)
        last = np.flatnonzero(np.repeat(w, _WINDOW) == nw - 1)
        ok[last] = np.tile(np.arange(_WINDOW), len(last) // _WINDOW) < f_all - (nw - 1) * _WINDOW
        fi, ia, ib = fi[ok], ia[ok], ib[ok]
    dc = centre[fi, ib] - centre[fi, ia]
    near = (dc * dc).sum(-1) < (rb[ia] + rb[ib] + thr_g[ia, ib]) ** 2
    fi, ia, ib = fi[near], ia[near], ib[near]
    if len(fi) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    order = np.argsort(fi, kind="stable")  # grouped by frame, as the narrow phase wants them
    fi, ia, ib = fi[order], ia[order], ib[order]
    keep = _lower_bound(plan, centre, bmat, fi=fi, ia=ia, ib=ib) < thr_g[ia, ib]
    return rows[fi[keep]], pair_id[ia[keep], ib[keep]]


def narrow_phase(robot: CompiledRobot, plan: _Plan, fr: KinematicFrames, frames: np.ndarray, pairs: np.ndarray, *,
                 threshold: float | np.ndarray) -> Contacts:
    """MuJoCo's ``mj_geomDistance`` on each (frame, pair); the pairs closer than ``threshold`` (a number, or
    one per pair) are returned.

    ``frames`` index ``fr``'s rows and must be grouped (sorted) by frame. The two geoms' world poses are
    written into a scratch ``MjData`` (``geom_xpos``/``geom_xmat``, what the distance functions read), so no
    ``mj_kinematics`` runs here.
    """
    m = robot.model
    d = scratch_data(m)
    th = np.broadcast_to(np.asarray(threshold, dtype=np.float64), (len(plan.pair_a),))[pairs]  # (C,)
    n = len(frames)
    dist = np.full(n, np.inf)
    fromto = np.zeros((n, 6))
    if n:
        uniq, start = np.unique(frames, return_index=True)
        centre, bmat = _geom_world(plan, fr, uniq)
        gmat = np.einsum("fgij,gjk->fgik", bmat, plan.geom_rot).reshape(len(uniq), -1, 9)
        ga, gb = plan.geoms[plan.pair_a[pairs]], plan.geoms[plan.pair_b[pairs]]
        xpos, xmat, dist_fn = d.geom_xpos, d.geom_xmat, mujoco.mj_geomDistance
        ends = np.r_[start[1:], n]
        gids = plan.geoms
        ft = np.zeros(6)
        for u in range(len(uniq)):
            xpos[gids] = centre[u]
            xmat[gids] = gmat[u]
            for c in range(start[u], ends[u]):
                dist[c] = dist_fn(m, d, int(ga[c]), int(gb[c]), float(th[c]), ft)
                fromto[c] = ft
    keep = dist < th
    fr_k, pr_k, dist_k, ft_k = frames[keep], pairs[keep], dist[keep], fromto[keep]
    p1, p2 = ft_k[:, :3], ft_k[:, 3:]
    seg = p2 - p1
    with np.errstate(divide="ignore", invalid="ignore"):
        normal = seg / dist_k[:, None]  # (to - from) = dist * n, for penetration too
    bad = ~np.isfinite(normal).all(1) | (np.abs(dist_k) < 1e-9)
    if bad.any():  # touching exactly: the direction between the geom centres
        centre, _ = _geom_world(plan, fr, fr_k[bad])
        k = np.arange(int(bad.sum()))
        dc = centre[k, plan.pair_b[pr_k[bad]]] - centre[k, plan.pair_a[pr_k[bad]]]
        normal[bad] = dc / np.maximum(np.linalg.norm(dc, axis=1, keepdims=True), 1e-12)
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
    return Contacts(fr_k, pr_k, dist_k, p1, p2, normal)


def find_contacts(robot: CompiledRobot, fr: KinematicFrames, threshold: float | np.ndarray,
                  rows: np.ndarray | None = None, joint_pos: np.ndarray | None = None) -> Contacts:
    """Every collidable geom pair closer than ``threshold`` [m] in the frames ``rows`` of ``fr`` (all: None).
    ``joint_pos`` (the joint angles of all of ``fr``'s frames) enables the joint-space window bound."""
    plan = _plan(robot)
    rows = np.arange(fr.body_pos_w.shape[0]) if rows is None else np.asarray(rows, dtype=np.int64)
    f, p = candidates(plan, fr, rows, threshold, None if joint_pos is None else np.asarray(joint_pos)[rows])
    return narrow_phase(robot, plan, fr, f, p, threshold=threshold)


# -------------------------------------------------------------------------------------------------- step
def _point_jac(plan: _Plan, fr: KinematicFrames, frames: np.ndarray, bodies: np.ndarray, pts: np.ndarray
               ) -> np.ndarray:
    """(C, 3, N) Jacobian of world points ``pts`` (C, 3) fixed to ``bodies`` (C,) w.r.t. the dofs."""
    axis = fr.joint_axis_w[frames][:, plan.dof_joint]  # (C, N, 3)
    anchor = fr.joint_anchor_w[frames][:, plan.dof_joint]
    col = np.where(plan.dof_hinge[None, :, None], cross3(axis, pts[:, None, :] - anchor), axis)
    col *= plan.ancestry[bodies][:, :, None]
    return col.transpose(0, 2, 1)


def _metric(plan: _Plan, fr: KinematicFrames, frames: np.ndarray, cfg: CollisionConfig,
            heavy: np.ndarray) -> np.ndarray:
    """(F, N) diagonal metric α + β Σ_k w_k |∂p_k/∂q_j|² (keypoints relative to keypoint 0) at ``frames``.
    """
    f = len(frames)
    n = len(plan.dof_joint)
    out = np.full((f, n), float(cfg.dof_weight))
    if cfg.keypoint_weight == 0 or f == 0:
        return np.where(heavy, out * cfg.foot_weight, out)
    kb = plan.kp_bodies
    kmat = fr.body_mat_w[frames][:, kb]
    kp = fr.body_pos_w[frames][:, kb] + np.einsum("fkij,kj->fki", kmat, plan.kp_offsets)
    axis = fr.joint_axis_w[frames][:, plan.dof_joint]  # (F, N, 3)
    anchor = fr.joint_anchor_w[frames][:, plan.dof_joint]
    anc = plan.ancestry[kb]  # (K, N)
    rel = anc.astype(np.float64) - anc[:1].astype(np.float64)  # root-relative: minus keypoint 0's motion
    for k in range(1, len(kb)):
        cols = np.flatnonzero(rel[k] != 0)
        if len(cols) == 0:
            continue
        v = np.where(plan.dof_hinge[cols][None, :, None],
                     cross3(axis[:, cols], kp[:, k, None, :] - anchor[:, cols]), axis[:, cols])
        out[:, cols] += cfg.keypoint_weight * plan.kp_weights[k] * (v * v).sum(-1)
    return np.where(heavy, out * cfg.foot_weight, out)  # (F, N) heavy: legs of planted feet


def _solve(plan: _Plan, fr: KinematicFrames, q: np.ndarray, con: Contacts, *, lo: np.ndarray, hi: np.ndarray,
           frozen: np.ndarray, heavy: np.ndarray, target: np.ndarray, cfg: CollisionConfig
           ) -> tuple[np.ndarray, np.ndarray]:
    """One damped least-squares step on the frames in ``con``: (rows (F,), Δq (F, N)), inside the limits."""
    rows, inv = np.unique(con.frame, return_inverse=True)
    ga, gb = plan.geom_body[plan.pair_a[con.pair]], plan.geom_body[plan.pair_b[con.pair]]
    j2 = _point_jac(plan, fr, con.frame, gb, con.p2)
    j1 = _point_jac(plan, fr, con.frame, ga, con.p1)
    jc = np.einsum("ci,cij->cj", con.normal, j2 - j1)  # (C, N): ∂dist/∂q
    minv = 1.0 / _metric(plan, fr, rows, cfg, heavy[rows])  # (F, N)
    minv = np.where(frozen[rows], 0.0, minv)
    resid = target[con.pair] - con.dist  # (C,) > 0
    # pad the contacts of each frame to the largest count: (F, Cmax) systems, solved batched
    order = np.argsort(inv, kind="stable")
    inv_s = inv[order]
    first = np.searchsorted(inv_s, np.arange(len(rows)))
    slot = np.arange(len(inv_s)) - first[inv_s]
    cmax = int(slot.max()) + 1
    jp = np.zeros((len(rows), cmax, jc.shape[1]))
    rp = np.zeros((len(rows), cmax))
    jp[inv_s, slot] = jc[order]
    rp[inv_s, slot] = resid[order]
    wj = jp * minv[:, None, :]  # M⁻¹Jᵀ, transposed
    a = np.einsum("fcn,fdn->fcd", wj, jp) + cfg.damping * np.eye(cmax)[None]
    lam = np.linalg.solve(a, rp[..., None])[..., 0]
    dq = np.einsum("fc,fcn->fn", lam, wj)
    big = np.abs(dq).max(1, keepdims=True)  # a trust region: the distance is linear only near the pose
    dq *= np.minimum(1.0, cfg.max_step_rad / np.maximum(big, 1e-12))
    qn = np.clip(q[rows] + dq, lo, hi)
    return rows, qn - q[rows]


def _spread(inc: np.ndarray, sigma_frames: float) -> np.ndarray:
    """A per-frame correction (T, N) made smooth in time without losing its peaks: per dof, the signed value
    of largest magnitude within ±2σ (a dilation, so the plateau covers the contact frames), then a Gaussian
    low-pass (σ, truncated at 3σ). Rows farther than 5σ from every nonzero row stay exactly 0."""
    if sigma_frames <= 0:
        return inc
    size = 2 * int(np.ceil(2 * sigma_frames)) + 1
    pos = maximum_filter1d(np.maximum(inc, 0.0), size, axis=0, mode="nearest")
    neg = maximum_filter1d(np.maximum(-inc, 0.0), size, axis=0, mode="nearest")
    dil = np.where(pos >= neg, pos, -neg)
    return gaussian_filter1d(dil, sigma_frames, axis=0, mode="nearest", truncate=3.0)


def avoid_self_collision(robot: CompiledRobot, joint_pos: np.ndarray, dt: float,
                         cfg: CollisionConfig = CollisionConfig(), *,
                         frames: KinematicFrames | None = None,
                         stance: np.ndarray | None = None) -> CollisionResult:
    """Push collidable non-adjacent geom pairs apart (to ``cfg.margin_m`` or out of contact), smoothly.

    Args:
        robot: the ``CompiledRobot``.
        joint_pos: (T, N) joint angles inside the limits [rad or m], robot dof order.
        dt: frame interval [s] (for the low-pass).
        cfg: settings.
        frames: ``kinematics(robot.model, root_at_origin_qpos(robot, joint_pos))`` if the caller has it
            already (the root pose does not change self-distances).
        stance: (T, F) bool per foot (robot order), the frames its foot is planted: the dofs moving a planted
            foot cost ``cfg.foot_weight`` times more, so a swing leg or an arm makes the room. None: every leg
            dof costs that much in every frame.

    Returns:
        A :class:`CollisionResult` (joint angles inside the limits; rows without a contact and outside the
        low-pass's reach are bit-identical to the input).

    Raises:
        ValueError: ``joint_pos`` does not match the robot.
    """
    t0 = time.perf_counter()
    q0 = np.asarray(joint_pos, dtype=np.float64)
    if q0.ndim != 2 or q0.shape[1] != len(robot.dof_names):
        raise ValueError(f"avoid_self_collision: joint_pos {q0.shape} does not match robot {robot.name!r} "
                         f"({len(robot.dof_names)} dofs)")
    t = q0.shape[0]
    unchanged = CollisionStats(0, 0, float("inf"), float("inf"), 0, 0.0)
    if not cfg.enabled or t == 0:
        return CollisionResult(q0.copy(), np.zeros(t, bool), unchanged)
    plan = _plan(robot)
    lim = np.asarray(robot.joint_limits, dtype=np.float64)
    lo = np.where(np.isfinite(lim[:, 0]), lim[:, 0], -np.inf)
    hi = np.where(np.isfinite(lim[:, 1]), lim[:, 1], np.inf)
    fr = frames if frames is not None else kinematics(robot.model, root_at_origin_qpos(robot, q0))
    margin = float(cfg.margin_m)
    wide = plan.pair_dofs >= int(cfg.margin_min_dofs)
    target = np.where(wide, margin, 0.0)  # (P,) clearance each pair is pushed to
    accept = np.where(wide, float(cfg.accept_m), 0.0) - _TOL_M  # (P,) and the one it must reach
    con = _subset_below(find_contacts(robot, fr, target, joint_pos=q0), target)
    if len(con.frame) == 0:
        return CollisionResult(q0.copy(), np.zeros(t, bool),
                               dataclasses.replace(unchanged, seconds=time.perf_counter() - t0))
    before_frames = len(np.unique(con.frame))
    min_before = float(con.dist.min())
    heavy = _heavy_dofs(plan, stance, q0.shape)
    sigma = float(cfg.smooth_sigma_s) / float(dt) if cfg.smooth_sigma_s > 0 else 0.0
    total = np.zeros_like(q0)  # the accumulated, smoothed correction
    q = q0.copy()
    for _ in range(int(cfg.rounds)):
        rows = np.unique(con.frame)  # frames to treat this round (global)
        q_loc = q[rows].copy()
        fr_loc = kinematics(robot.model, root_at_origin_qpos(robot, q_loc))
        con_loc = dataclasses.replace(con, frame=np.searchsorted(rows, con.frame))
        q_loc = _iterate(robot, plan, q_loc, fr_loc, con_loc, lo=lo, hi=hi, heavy=heavy[rows], target=target,
                         accept=accept, cfg=cfg)
        inc = np.zeros_like(q0)
        inc[rows] = q_loc - q[rows]
        total += _spread(inc, sigma)
        moved = np.flatnonzero(np.any(total != 0, axis=1))
        q = q0.copy()
        q[moved] = np.clip(q0[moved] + total[moved], lo, hi)
        total[moved] = q[moved] - q0[moved]
        fr_m = kinematics(robot.model, root_at_origin_qpos(robot, q[moved]))
        check = _subset_below(find_contacts(robot, fr_m, target), target)
        bad = np.unique(check.frame[check.dist < accept[check.pair]])
        if len(bad) == 0:
            break
        check = _subset(check, np.isin(check.frame, bad))
        con = dataclasses.replace(check, frame=moved[check.frame])
    changed = np.any(q != q0, axis=1)
    fr_m = kinematics(robot.model, root_at_origin_qpos(robot, q[changed]))
    final = _subset_below(find_contacts(robot, fr_m, target), target)
    below = final.dist < accept[final.pair]
    stats = CollisionStats(
        frames_in_contact=before_frames, frames_changed=int(changed.sum()), min_dist_before_m=min_before,
        min_dist_after_m=float(final.dist.min()) if len(final.dist) else float("inf"),
        frames_below_accept=int(len(np.unique(final.frame[below]))), seconds=time.perf_counter() - t0)
    return CollisionResult(q, changed, stats)


def _heavy_dofs(plan: _Plan, stance: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray:
    """(T, N) bool: the dofs that move a planted foot in each frame (every leg dof when ``stance`` is None).
    """
    if stance is None:
        return np.broadcast_to(plan.foot_dofs.any(0), shape)
    st = np.asarray(stance, dtype=bool).reshape(shape[0], -1)
    nf = min(st.shape[1], plan.foot_dofs.shape[0])
    return (st[:, :nf, None] & plan.foot_dofs[None, :nf]).any(1)


def _iterate(robot: CompiledRobot, plan: _Plan, q: np.ndarray, fr: KinematicFrames, con: Contacts, *, lo: np.ndarray,
             hi: np.ndarray, heavy: np.ndarray, target: np.ndarray, accept: np.ndarray,
             cfg: CollisionConfig) -> np.ndarray:
    """Up to ``cfg.iterations`` steps on the frames ``q`` (F, N) (kinematics ``fr``, updated in place;
    contacts ``con``), each followed by a fresh measurement of the frames it moved; frames already at
    ``accept_m`` drop out."""
    q = q.copy()
    frozen = np.zeros_like(q, dtype=bool)
    for _ in range(int(cfg.iterations)):
        sel, dq = _solve(plan, fr, q, con, lo=lo, hi=hi, frozen=frozen, heavy=heavy, target=target, cfg=cfg)
        q[sel] += dq
        frozen[sel] |= (q[sel] <= lo + 1e-12) | (q[sel] >= hi - 1e-12)
        sub = kinematics(robot.model, root_at_origin_qpos(robot, q[sel]))
        for name in ("body_pos_w", "body_mat_w", "joint_anchor_w", "joint_axis_w"):
            getattr(fr, name)[sel] = getattr(sub, name)
        con = _subset_below(find_contacts(robot, fr, target, rows=sel), target)
        short = con.dist < accept[con.pair]
        if not short.any():
            break
        worst = np.unique(con.frame[short])  # keep treating only those
        con = _subset(con, np.isin(con.frame, worst))
    return q


def avoid_self_collision_motion(robot: CompiledRobot, motion: Any, cfg: CollisionConfig = CollisionConfig()) -> Any:
    """:func:`avoid_self_collision` on a ``RobotMotion``: ``joint_pos`` corrected, the same correction added
    to ``joint_pos_raw`` (the pre-clamp output the joint-limit check judges); ``meta["self_collision"]`` holds
    the statistics."""
    if not cfg.enabled:
        return motion
    stance = motion.foot_contact_human if motion.foot_contact_human is not None else motion.foot_contact
    res = avoid_self_collision(robot, motion.joint_pos, motion.dt, cfg, stance=stance)
    raw = motion.joint_pos_raw + (res.joint_pos - motion.joint_pos)
    return motion.replace(joint_pos=res.joint_pos, joint_pos_raw=raw,
                          meta={**motion.meta, "self_collision": res.stats.as_dict()})


def _subset_below(con: Contacts, target: np.ndarray) -> Contacts:
    """The contacts closer than their pair's target clearance."""
    return _subset(con, con.dist < target[con.pair])


def _subset(con: Contacts, keep: np.ndarray) -> Contacts:
    return Contacts(con.frame[keep], con.pair[keep], con.dist[keep], con.p1[keep], con.p2[keep],
                    con.normal[keep])


