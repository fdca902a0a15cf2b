"""Inverse dynamics of a kinematic trajectory: joint torques, the root residual wrench, CoP/ZMP.

qvel and qacc come from finite differences of qpos (:func:`gbc_mj.post.derivatives.finite_difference`), in
MuJoCo's velocity conventions: hinge/slide rates; free joint = world-frame linear velocity of the body origin and
**body-frame** angular velocity; ball joint = angular velocity in the child frame (the same as
``mj_differentiatePos``). ``mj_inverse`` (contacts disabled) then gives the generalized forces; its first six
entries are the external wrench the environment must supply at the root: force (world) and torque (root body
frame, about the root origin).

Contact distribution: the residual wrench is handed to the feet in contact (split along the line between two
feet at the centre of pressure, or by inverse distance), and the joint torques are corrected by Jᵀ·w of those foot
wrenches, so a standing robot carries its weight through its legs. The root rows of the corrected forces vanish.
"""

from __future__ import annotations

import copy
import threading
import weakref
import zlib
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from gbc_mj import rowops
from gbc_mj.post.derivatives import angular_velocity_world, finite_difference
from gbc_mj.transforms import cross3, quat_rotate, quat_rotate_inverse

_J = mujoco.mjtJoint
_MIN_FZ_FRAC = 0.05  # |F_z| below 5 % of m·g: the centre of pressure is undefined (near flight)


def qvel_from_qpos(model: mujoco.MjModel, qpos: np.ndarray, dt: float) -> np.ndarray:
    """(T, V) joint velocities by central differences of (T, Q) qpos, in MuJoCo's qvel conventions [SI].

    Hinge and slide joints are differenced together in one pass (their qpos and dof columns come from
    :func:`_scalar_columns`); free and ball joints go through the rotation logarithm.
    """
    qpos = np.asarray(qpos, dtype=np.float64)
    out = np.zeros((qpos.shape[0], model.nv))
    qa, da = _scalar_columns(model)
    if qa.size:
        out[:, da] = finite_difference(qpos[:, qa], dt)
    for j in range(model.njnt):
        a, d, typ = int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j]), int(model.jnt_type[j])
        if typ == _J.mjJNT_FREE:
            out[:, d:d + 3] = finite_difference(qpos[:, a:a + 3], dt)
            q = qpos[:, a + 3:a + 7]
            out[:, d + 3:d + 6] = quat_rotate_inverse(q, angular_velocity_world(q, dt))
        elif typ == _J.mjJNT_BALL:
            q = qpos[:, a:a + 4]
            out[:, d:d + 3] = quat_rotate_inverse(q, angular_velocity_world(q, dt))
    return out


def _scalar_columns(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """(qpos addresses, dof addresses) of the model's hinge and slide joints (one column each)."""
    scalar = np.isin(model.jnt_type, (_J.mjJNT_HINGE, _J.mjJNT_SLIDE))
    return (np.asarray(model.jnt_qposadr[scalar], dtype=np.int64),
            np.asarray(model.jnt_dofadr[scalar], dtype=np.int64))


def qacc_from_qvel(qvel: np.ndarray, dt: float) -> np.ndarray:
    """(T, V) accelerations: d(qvel)/dt. For free/ball joints d(ω_b)/dt = Rᵀ·α_w, MuJoCo's qacc convention."""
    return finite_difference(qvel, dt)


_FD_LOCK = threading.Lock()
_FD_CACHE: dict[int, tuple[Any, np.ndarray, float, np.ndarray, np.ndarray]] = {}
_FD_CACHE_SIZE = 16  # clips whose derivatives are kept (a few replays in flight per thread)


def remember_derivatives(qpos: np.ndarray, dt: float, qvel: np.ndarray, qacc: np.ndarray) -> None:
    """Record the qvel/qacc a replay computed (and ran RNE with) for ``qpos``, so that
    :func:`inverse_dynamics` on the same states does not difference them again.

    The entry is keyed by the array's identity, holds a weak reference and a snapshot of the values, and is
    used only while the array is alive and still equal to the snapshot. The replay records the derivatives of
    the states before grounding, a constant root height shift, so they equal those of the stored states to
    rounding and are exactly the ones its ``qfrc_inverse`` was computed with.
    """
    key = id(qpos)
    entry = (weakref.ref(qpos), qpos.copy(), float(dt), qvel, qacc)
    with _FD_LOCK:
        _FD_CACHE[key] = entry
        while len(_FD_CACHE) > _FD_CACHE_SIZE:
            del _FD_CACHE[next(iter(_FD_CACHE))]


def derivatives(model: mujoco.MjModel, qpos: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(qvel, qacc) of (T, Q) states: those recorded by :func:`remember_derivatives`, else finite differences."""
    with _FD_LOCK:
        hit = _FD_CACHE.get(id(qpos))
    if (hit is not None and hit[0]() is qpos and hit[2] == float(dt) and hit[1].shape == qpos.shape
            and np.array_equal(hit[1], qpos)):
        return hit[3], hit[4]
    qvel = qvel_from_qpos(model, qpos, dt)
    return qvel, qacc_from_qvel(qvel, dt)


def rne_to_inverse(model: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray, qacc: np.ndarray,
                   rne: np.ndarray) -> np.ndarray:
    """``qfrc_inverse`` from ``mj_rne(flg_acc=1)`` output: + armature·qacc − passive (damping, joint springs)."""
    out = rne + model.dof_armature * qacc + model.dof_damping * qvel
    for j in np.flatnonzero(model.jnt_stiffness):
        typ = int(model.jnt_type[j])
        if typ in (_J.mjJNT_HINGE, _J.mjJNT_SLIDE):
            qa, da = int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j])
            out[:, da] += model.jnt_stiffness[j] * (qpos[:, qa] - model.qpos_spring[qa])
    return out


def inverse_qfrc(model: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray, qacc: np.ndarray) -> np.ndarray:
    """(T, V) ``mj_inverse`` generalized forces per frame, with contacts and constraints disabled."""
    m = copy.copy(model)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT) | int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    d = mujoco.MjData(m)
    out = np.empty((qpos.shape[0], m.nv))
    q, v, a, f = d.qpos, d.qvel, d.qacc, d.qfrc_inverse
    inv = mujoco.mj_inverse
    for t in range(qpos.shape[0]):
        q[:] = qpos[t]
        v[:] = qvel[t]
        a[:] = qacc[t]
        inv(m, d)
        out[t] = f
    return out


@dataclass(frozen=True)
class InverseDynamics:
    """Inverse-dynamics quantities per frame.

    Attributes:
        qvel: (T, V), qacc: (T, V) finite-difference velocities / accelerations (MuJoCo conventions).
        qfrc: (T, V) ``mj_inverse`` generalized forces (root-supported: the environment acts on the root only).
        root_force_w: (T, 3) residual force the environment supplies [N], world.
        root_torque_w: (T, 3) residual torque about the root origin [N·m], world.
        cop_w: (T, 3) centre of pressure (= ZMP on flat ground) of the residual on the floor plane z = 0 [m];
            nan where |F_z| < 5 % of m·g.
        joint_torque: (T, N) joint torques [N·m] after handing the residual to the feet in contact.
        foot_force_w: (T, F, 3) force per foot [N] of that distribution (0 for feet not in contact).
        distributed_residual: (T, 6) root rows left after the distribution (≈ 0 where feet are in contact).
    """

    qvel: np.ndarray
    qacc: np.ndarray
    qfrc: np.ndarray
    root_force_w: np.ndarray
    root_torque_w: np.ndarray
    cop_w: np.ndarray
    joint_torque: np.ndarray
    foot_force_w: np.ndarray
    distributed_residual: np.ndarray


def centre_of_pressure(force_w: np.ndarray, torque_w: np.ndarray, point_w: np.ndarray,
                       min_fz: float) -> np.ndarray:
    """(T, 3) point on z = 0 where a wrench (force, torque about ``point_w``) has no horizontal moment [m].

    c_x = p_x − (M_y + p_z F_x)/F_z, c_y = p_y + (M_x − p_z F_y)/F_z; nan where F_z < ``min_fz`` [N].
    """
    fx, fy, fz = force_w[:, 0], force_w[:, 1], force_w[:, 2]
    ok = fz >= min_fz
    safe = np.where(ok, fz, 1.0)
    px, py, pz = point_w[:, 0], point_w[:, 1], point_w[:, 2]
    cop = np.stack((px - (torque_w[:, 1] + pz * fx) / safe, py + (torque_w[:, 0] - pz * fy) / safe,
                    np.zeros_like(px)), axis=1)
    cop[~ok] = np.nan
    return cop


def _foot_weights(cop_xy: np.ndarray, feet_xy: np.ndarray, support: np.ndarray) -> np.ndarray:
    """(T, F) split of the residual over the feet in contact (rows sum to 1 where any foot is in contact)."""
    t, f = support.shape
    w = np.zeros((t, f))
    centre = np.where(np.isfinite(cop_xy), cop_xy, 0.0)
    no_cop = ~np.isfinite(cop_xy).all(axis=1)
    n = support.sum(axis=1)
    inv = 1.0 / (rowops.norm(feet_xy - centre[:, None]) + 1e-3)
    w = np.where(support, inv, 0.0)
    w[no_cop] = support[no_cop]
    if f == 2:  # two feet: position of the CoP along the segment between them (the classic ZMP split)
        both = (n == 2) & ~no_cop
        seg = feet_xy[:, 1] - feet_xy[:, 0]
        s = np.einsum("ti,ti->t", centre - feet_xy[:, 0], seg) / np.maximum(np.einsum("ti,ti->t", seg, seg), 1e-12)
        s = np.clip(s, 0.0, 1.0)
        w[both, 0], w[both, 1] = 1.0 - s[both], s[both]
    tot = w.sum(axis=1, keepdims=True)
    return np.where(tot > 0, w / np.where(tot > 0, tot, 1.0), 0.0)


def _unit_quat_to_mat(q: np.ndarray) -> np.ndarray:
    """(..., 4) unit wxyz (MuJoCo's ``xquat``, already normalised) -> (..., 3, 3)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    xx, yy, zz, xy, xz, yz, wx, wy, wz = x * x, y * y, z * z, x * y, x * z, y * z, w * x, w * y, w * z
    m = np.stack((1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy), 2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
                  2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)), axis=-1)
    return m.reshape(q.shape[:-1] + (3, 3))


def _chain_joints(model: mujoco.MjModel, body: int) -> tuple[np.ndarray, np.ndarray]:
    """(joint ids, their bodies) of every joint between ``body`` and the world."""
    jid, jbody, b = [], [], body
    while b > 0:
        for j in range(int(model.body_jntadr[b]), int(model.body_jntadr[b]) + int(model.body_jntnum[b])):
            jid.append(j)
            jbody.append(b)
        b = int(model.body_parentid[b])
    return np.array(jid, dtype=np.int64), np.array(jbody, dtype=np.int64)


def _wrench_qfrc(model: mujoco.MjModel, body: int, point_w: np.ndarray, force_w: np.ndarray, torque_w: np.ndarray,
                 body_pos: np.ndarray, body_quat: np.ndarray, joint_anchor_w: np.ndarray | None = None,
                 joint_axis_w: np.ndarray | None = None) -> np.ndarray:
    """(T, V) generalized force Jᵀ·[F; M] of a wrench (F at ``point_w``, moment M) on ``body``, in bulk.

    All joints between ``body`` and the world are evaluated at once: hinge rows axis·(M + (p − anchor) × F),
    slide rows axis·F, free rows F (world) and Rᵀ·(M + (p − origin) × F) (body frame), ball rows likewise.
    Joint anchors and axes are MuJoCo's own (``joint_anchor_w``/``joint_axis_w``, from the replay) when given,
    else they are rebuilt from the body poses.
    """
    t = point_w.shape[0]
    out = np.zeros((t, model.nv))
    jid_a, jbody = _chain_joints(model, body)
    if not jid_a.size:
        return out
    if joint_anchor_w is not None and joint_axis_w is not None:
        anchor, axis = joint_anchor_w[:, jid_a], joint_axis_w[:, jid_a]
    else:
        r = _unit_quat_to_mat(body_quat[:, jbody])                            # (T, J, 3, 3)
        anchor = body_pos[:, jbody] + np.einsum("tjab,jb->tja", r, model.jnt_pos[jid_a])
        axis = np.einsum("tjab,jb->tja", r, model.jnt_axis[jid_a])
    moment = torque_w[:, None] + cross3(point_w[:, None] - anchor, force_w[:, None])    # (T, J, 3)
    typ = model.jnt_type[jid_a]
    da = model.jnt_dofadr[jid_a]
    hinge, slide = typ == _J.mjJNT_HINGE, typ == _J.mjJNT_SLIDE
    if hinge.any():
        a, mo = axis[:, hinge], moment[:, hinge]
        out[:, da[hinge]] = a[..., 0] * mo[..., 0] + a[..., 1] * mo[..., 1] + a[..., 2] * mo[..., 2]
    if slide.any():
        a = axis[:, slide]
        out[:, da[slide]] = (a[..., 0] * force_w[:, None, 0] + a[..., 1] * force_w[:, None, 1]
                             + a[..., 2] * force_w[:, None, 2])
    for k in np.flatnonzero(~hinge & ~slide):
        d = int(da[k])
        local = quat_rotate_inverse(body_quat[:, jbody[k]], moment[:, k])
        if typ[k] == _J.mjJNT_FREE:
            out[:, d:d + 3] = force_w
            out[:, d + 3:d + 6] = local
        else:
            out[:, d:d + 3] = local
    return out


def inverse_dynamics(robot: Any, qpos: np.ndarray, dt: float, *, body_pos_w: np.ndarray,
                     body_quat_w: np.ndarray, support: np.ndarray | None = None,
                     foot_pos_w: np.ndarray | None = None, qfrc: np.ndarray | None = None,
                     joint_anchor_w: np.ndarray | None = None,
                     joint_axis_w: np.ndarray | None = None) -> InverseDynamics:
    """Joint torques and the root residual of a trajectory.

    Args:
        robot: a :class:`gbc_mj.sim.compile.CompiledRobot`.
        qpos: (T, Q) states. dt: frame period [s].
        body_pos_w: (T, B, 3), body_quat_w: (T, B, 4) body poses of those states (from the replay).
        support: (T, F) feet in contact (simulator), or None for no distribution.
        foot_pos_w: (T, F, 3) foot sites [m] where the foot wrenches act (required with ``support``).
        qfrc: (T, V) precomputed ``mj_inverse`` forces (e.g. ``ReplayResult.qfrc_inverse``), or None to run
            ``mj_inverse`` here.
        joint_anchor_w, joint_axis_w: (T, J, 3) MuJoCo's joint anchors/axes of those states (the replay's), or
            None to rebuild them from the body poses.

    Returns:
        :class:`InverseDynamics`. A second call with the very same (unmodified, replay-owned) arrays returns
        the first call's result.
    """
    inputs = (robot, qpos, float(dt), body_pos_w, body_quat_w, support, foot_pos_w, qfrc, joint_anchor_w,
              joint_axis_w)
    digest = _digest(*(x for x in inputs if isinstance(x, np.ndarray)))
    with _FD_LOCK:
        hit = _DYN_MEMO.get(id(qpos))
    if hit is not None and hit[1] == digest and all(
            (r() if isinstance(r, weakref.ref) else r) is x or (isinstance(x, float) and r == x)
            for r, x in zip(hit[0], inputs, strict=True)):
        return hit[2]
    result = _inverse_dynamics(robot, qpos, dt, body_pos_w=body_pos_w, body_quat_w=body_quat_w,
                               support=support, foot_pos_w=foot_pos_w, qfrc=qfrc, joint_anchor_w=joint_anchor_w,
                               joint_axis_w=joint_axis_w)
    refs = tuple(weakref.ref(x) if isinstance(x, np.ndarray) else x for x in inputs)
    with _FD_LOCK:
        _DYN_MEMO[id(qpos)] = (refs, digest, result)
        while len(_DYN_MEMO) > _FD_CACHE_SIZE:
            del _DYN_MEMO[next(iter(_DYN_MEMO))]
    return result


# The last results of inverse_dynamics, keyed by the identity of their (live, replay-owned) input arrays: the
# torque check and the recording's torque plots of one clip share one computation.
_DYN_MEMO: dict[int, tuple[tuple[Any, ...], tuple[int, ...], InverseDynamics]] = {}


def _digest(*arrays: np.ndarray) -> tuple[int, ...]:
    """Adler-32 of each writable array's bytes: an array changed in place since the memo was made misses.

    Read-only arrays (every array of a :class:`gbc_mj.types.ReplayResult`, as the pipeline passes them) cannot
    change in place and are not hashed (-1): on a 2,500-frame clip that saves ~2 ms of hashing the body poses.
    """
    return tuple(zlib.adler32(np.ascontiguousarray(a).view(np.uint8)) if a.flags.writeable else -1
                 for a in arrays)


def _inverse_dynamics(robot: Any, qpos: np.ndarray, dt: float, *, body_pos_w: np.ndarray,
                      body_quat_w: np.ndarray, support: np.ndarray | None, foot_pos_w: np.ndarray | None,
                      qfrc: np.ndarray | None, joint_anchor_w: np.ndarray | None,
                      joint_axis_w: np.ndarray | None) -> InverseDynamics:
    model = robot.model
    qvel, qacc = derivatives(model, qpos, dt)
    if qfrc is None:
        qfrc = inverse_qfrc(model, qpos, qvel, qacc)
    root_jnt = int(model.body_jntadr[robot.root_body_id])
    da = int(model.jnt_dofadr[root_jnt])
    root_pos, root_quat = body_pos_w[:, robot.root_body_id], body_quat_w[:, robot.root_body_id]
    force = qfrc[:, da:da + 3]
    torque = quat_rotate(root_quat, qfrc[:, da + 3:da + 6])
    weight = float(robot.mass_kg) * float(np.linalg.norm(model.opt.gravity))
    cop = centre_of_pressure(force, torque, root_pos, _MIN_FZ_FRAC * weight)
    dof = np.asarray(robot.dof_adr, dtype=np.int64)
    t = qpos.shape[0]
    nf = 0 if support is None else support.shape[1]
    foot_force = np.zeros((t, nf, 3))
    corr = np.zeros_like(qfrc)
    if support is not None and foot_pos_w is not None and support.any():
        w = _foot_weights(cop[:, :2], foot_pos_w[..., :2], support)
        centre = np.where(np.isfinite(cop), cop, np.nan)
        fallback = (foot_pos_w * support[..., None]).sum(axis=1) / np.maximum(support.sum(axis=1), 1)[:, None]
        centre = np.where(np.isfinite(centre), centre, fallback)
        m_c = torque - cross3(centre - root_pos, force)               # residual moment about the CoP
        for f in range(nf):
            body = int(model.site_bodyid[robot.foot_site_ids[f]])
            ff = w[:, f:f + 1] * force
            mf = w[:, f:f + 1] * m_c + cross3(centre - foot_pos_w[:, f], ff)
            foot_force[:, f] = ff
            corr += _wrench_qfrc(model, body, foot_pos_w[:, f], ff, mf, body_pos_w, body_quat_w, joint_anchor_w,
                                 joint_axis_w)
    return InverseDynamics(qvel=qvel, qacc=qacc, qfrc=qfrc, root_force_w=force, root_torque_w=torque, cop_w=cop,
                           joint_torque=(qfrc - corr)[:, dof], foot_force_w=foot_force,
                           distributed_residual=(qfrc - corr)[:, da:da + 6])


def replay_dynamics(robot: Any, replay: Any) -> InverseDynamics:
    """:func:`inverse_dynamics` of a :class:`gbc_mj.types.ReplayResult`: its states, body poses, simulator foot
    contacts, inverse-dynamics forces and joint anchors. The torque check and the recording's torque plots
    both call this, so they share one (memoised) computation."""
    return inverse_dynamics(robot, replay.qpos, replay.dt, body_pos_w=replay.body_pos_w,
                            body_quat_w=replay.body_quat_w, support=replay.foot_contact_sim,
                            foot_pos_w=replay.foot_pos_w, qfrc=replay.qfrc_inverse,
                            joint_anchor_w=replay.joint_anchor_w, joint_axis_w=replay.joint_axis_w)
