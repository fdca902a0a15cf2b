"""Batched MuJoCo kinematics: ``mj_kinematics`` over many states, body frames and joint axes copied out in bulk.

One ``MjData`` per thread (:func:`scratch_data`, shared with the replay); per state one write of ``qpos``, one
``mj_kinematics`` and two byte copies out: the MjData spans ``xpos .. xmat`` and ``xanchor .. xaxis``. The arrays
returned are views into those byte blocks (float64, world frame, Z-up, metres).
"""

from __future__ import annotations

import ctypes
import threading
from dataclasses import dataclass

import mujoco
import numpy as np

from gbc_mj.robot.model import CompiledRobot


def buffer_address(a: np.ndarray) -> int:
    """Address of an array's first byte (for byte views of MjData memory)."""
    return int(a.__array_interface__["data"][0])


def raw_bytes(addr: int, nbytes: int) -> np.ndarray:
    """A writable uint8 view of ``nbytes`` of MjData memory at ``addr`` (the MjData must outlive the view)."""
    return np.frombuffer((ctypes.c_uint8 * nbytes).from_address(addr), dtype=np.uint8)


_SCRATCH = threading.local()  # per thread: {id(model): (model, MjData)}, reused by every user on that thread


def scratch_data(model: mujoco.MjModel) -> mujoco.MjData:
    """This thread's MjData for ``model`` (an MjData costs ~0.6 ms to make: more than a short clip's loop).

    Reusing one is exact for per-frame state evaluation: the replay overwrites the whole input span (qpos ..
    qvel, qacc) every frame before the position stage, and kinematics, collision and RNE read nothing else that
    a frame writes; kinematics-only users (``robot_keypoints_rel``) write qpos before every ``mj_kinematics``.
    """
    cache = getattr(_SCRATCH, "data", None)
    if cache is None:
        cache = _SCRATCH.data = {}
    hit = cache.get(id(model))
    if hit is None or hit[0] is not model:
        hit = cache[id(model)] = (model, mujoco.MjData(model))
    return hit[1]


@dataclass(frozen=True)
class KinematicFrames:
    """Per-state kinematics of a batch of T states.

    Attributes:
        body_pos_w: (T, nbody, 3) body origins [m].
        body_mat_w: (T, nbody, 3, 3) body orientations (columns = body axes in the world).
        joint_anchor_w: (T, njnt, 3) joint anchors [m].
        joint_axis_w: (T, njnt, 3) unit joint axes.
    """

    body_pos_w: np.ndarray
    body_mat_w: np.ndarray
    joint_anchor_w: np.ndarray
    joint_axis_w: np.ndarray


def root_at_origin_qpos(robot: CompiledRobot, joint_pos: np.ndarray) -> np.ndarray:
    """(T, nq) qpos of a ``CompiledRobot``: its joints from ``joint_pos`` (T, N) in robot dof order, the free root
    (if any) at the origin with identity orientation, every other coordinate at ``qpos0``."""
    q = np.asarray(joint_pos, dtype=np.float64)
    qpos = np.repeat(np.asarray(robot.model.qpos0, dtype=np.float64)[None], q.shape[0], axis=0)
    a = int(robot.root_qpos_adr)
    if a >= 0:
        qpos[:, a:a + 7] = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    qpos[:, np.asarray(robot.qpos_adr)] = q
    return qpos


def mjdata_span(data: mujoco.MjData, *fields: str) -> tuple[int, int, tuple[int, ...]]:
    """(offset from qpos, bytes, offset of each field in the span) of the MjData span ``fields[0]`` ..
    ``fields[-1]`` (MuJoCo lays them out in this order, each aligned, with padding between)."""
    base = buffer_address(data.qpos)
    offs = [buffer_address(getattr(data, f)) - base for f in fields]
    if offs != sorted(offs):  # pragma: no cover - MuJoCo's field order
        raise RuntimeError(f"unexpected MjData layout: {fields} are not in this order")
    hi = offs[-1] + getattr(data, fields[-1]).nbytes
    return offs[0], hi - offs[0], tuple(o - offs[0] for o in offs)


def kinematics_bytes(model: mujoco.MjModel, data: mujoco.MjData, qpos: np.ndarray,
                     spans: tuple[tuple[int, int], ...]) -> list[np.ndarray]:
    """``mj_kinematics`` of every row of ``qpos`` (T, nq) on ``data``; per span (offset from ``qpos``, bytes)
    of :func:`mjdata_span`, its (T, bytes) copy out of MjData, one byte copy per frame and span."""
    base = buffer_address(data.qpos)
    srcs = [raw_bytes(base + lo, n) for lo, n in spans]
    outs = [np.empty((qpos.shape[0], n), dtype=np.uint8) for _, n in spans]
    dq, kin = data.qpos, mujoco.mj_kinematics
    for i in range(qpos.shape[0]):
        dq[:] = qpos[i]
        kin(model, data)
        for out, src in zip(outs, srcs, strict=True):
            out[i] = src
    return outs


def kinematics(model: mujoco.MjModel, qpos: np.ndarray) -> KinematicFrames:
    """``mj_kinematics`` of every row of ``qpos`` (T, nq).

    Raises:
        ValueError: ``qpos`` is not (T, model.nq).
    """
    q = np.ascontiguousarray(qpos, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] != model.nq:
        raise ValueError(f"qpos must be (T, {model.nq}), got {q.shape}")
    t, nb, nj = q.shape[0], int(model.nbody), int(model.njnt)
    data = scratch_data(model)
    b_lo, b_n, (o_pos, _, o_mat) = mjdata_span(data, "xpos", "xquat", "xmat")
    j_lo, j_n, (o_anc, o_ax) = mjdata_span(data, "xanchor", "xaxis")
    b_out, j_out = kinematics_bytes(model, data, q, ((b_lo, b_n), (j_lo, j_n)))

    def field(block: np.ndarray, off: int, count: int, width: int) -> np.ndarray:
        return block[:, off:off + count * width * 8].view(np.float64).reshape(t, count, width)

    return KinematicFrames(
        body_pos_w=field(b_out, o_pos, nb, 3), body_mat_w=field(b_out, o_mat, nb, 9).reshape(t, nb, 3, 3),
        joint_anchor_w=field(j_out, o_anc, nj, 3), joint_axis_w=field(j_out, o_ax, nj, 3))
