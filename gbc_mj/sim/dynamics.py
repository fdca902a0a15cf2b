"""Inverse dynamics of a kinematic trajectory: joint torques, the root residual wrench, CoP/ZMP.

qvel and qacc come from finite differences of qpos (:func:`gbc_mj.derivatives.finite_difference`), in
MuJoCo's velocity conventions: hinge/slide rates; free joint = world-frame linear velocity of the body origin and
**body-frame** angular velocity; ball joint = angular velocity in the child frame (the same as
``mj_differentiatePos``). ``mj_inverse`` (contacts disabled) then gives the generalized forces; its first six
entries are the external wrench the environment must supply at the root: force (world) and torque (root body
frame, about the root origin). How the feet can supply it, and the joint torques that follow, is
:mod:`gbc_mj.sim.wrench`'s (exact contact-wrench feasibility).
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

from gbc_mj.derivatives import angular_velocity_world, finite_difference
from gbc_mj.robot.model import CompiledRobot
from gbc_mj.transforms import quat_rotate, quat_rotate_inverse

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
    """

    qvel: np.ndarray
    qacc: np.ndarray
    qfrc: np.ndarray
    root_force_w: np.ndarray
    root_torque_w: np.ndarray
    cop_w: np.ndarray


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


def inverse_dynamics(robot: CompiledRobot, qpos: np.ndarray, dt: float, *, body_pos_w: np.ndarray,
                     body_quat_w: np.ndarray, qfrc: np.ndarray | None = None) -> InverseDynamics:
    """Generalized forces and the root residual of a trajectory.

    Args:
        robot: a :class:`gbc_mj.robot.compile.CompiledRobot`.
        qpos: (T, Q) states. dt: frame period [s].
        body_pos_w: (T, B, 3), body_quat_w: (T, B, 4) body poses of those states (from the replay).
        qfrc: (T, V) precomputed ``mj_inverse`` forces (e.g. ``ReplayResult.qfrc_inverse``), or None to run
            ``mj_inverse`` here.

    Returns:
        :class:`InverseDynamics`. A second call with the very same (unmodified, replay-owned) arrays returns
        the first call's result.
    """
    inputs = (robot, qpos, float(dt), body_pos_w, body_quat_w, qfrc)
    digest = _digest(*(x for x in inputs if isinstance(x, np.ndarray)))
    with _FD_LOCK:
        hit = _DYN_MEMO.get(id(qpos))
    if hit is not None and hit[1] == digest and all(
            (r() if isinstance(r, weakref.ref) else r) is x or (isinstance(x, float) and r == x)
            for r, x in zip(hit[0], inputs, strict=True)):
        return hit[2]
    result = _inverse_dynamics(robot, qpos, dt, body_pos_w=body_pos_w, body_quat_w=body_quat_w, qfrc=qfrc)
    refs = tuple(x if x is None or isinstance(x, float) else weakref.ref(x) for x in inputs)  # none kept alive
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


def _inverse_dynamics(robot: CompiledRobot, qpos: np.ndarray, dt: float, *, body_pos_w: np.ndarray,
                      body_quat_w: np.ndarray, qfrc: np.ndarray | None) -> InverseDynamics:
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
    return InverseDynamics(qvel=_ro(qvel), qacc=_ro(qacc), qfrc=_ro(qfrc), root_force_w=_ro(force),
                           root_torque_w=_ro(torque), cop_w=_ro(cop))


def _ro(a: np.ndarray) -> np.ndarray:
    """A read-only view: the memoised result is shared by every caller (the checks, the recording)."""
    v = a.view()
    v.setflags(write=False)
    return v


def replay_dynamics(robot: CompiledRobot, replay: Any) -> InverseDynamics:
    """:func:`inverse_dynamics` of a :class:`gbc_mj.types.ReplayResult`: its states, body poses and
    inverse-dynamics forces. The checks and the recording's torque plots both call this, so they share one
    (memoised) computation."""
    return inverse_dynamics(robot, replay.qpos, replay.dt, body_pos_w=replay.body_pos_w,
                            body_quat_w=replay.body_quat_w, qfrc=replay.qfrc_inverse)
