"""Batched MuJoCo kinematics: ``mj_kinematics`` over many states, body frames and joint axes copied out in bulk.

One ``MjData`` per thread (:func:`gbc_mj.sim.replay.scratch_data`); per state one write of ``qpos``, one
``mj_kinematics`` and two byte copies out: the MjData spans ``xpos .. xmat`` and ``xanchor .. xaxis``. The arrays returned are views into those byte blocks (float64, world frame, Z-up, metres).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from gbc_mj.sim.replay import _addr, _raw_view, scratch_data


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


def _span(data: mujoco.MjData, *fields: str) -> tuple[int, int, tuple[int, ...]]:
    """(offset from qpos, bytes, offset of each field in the span) of the MjData span ``fields[0]`` ..
    ``fields[-1]`` (MuJoCo lays them out in this order, each aligned, with padding between)."""
    base = _addr(data.qpos)
    offs = [_addr(getattr(data, f)) - base for f in fields]
    if offs != sorted(offs):  # pragma: no cover - MuJoCo's field order
        raise RuntimeError(f"unexpected MjData layout: {fields} are not in this order")
    hi = offs[-1] + getattr(data, fields[-1]).nbytes
    return offs[0], hi - offs[0], tuple(o - offs[0] for o in offs)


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
    base = _addr(data.qpos)
    b_lo, b_n, (o_pos, _, o_mat) = _span(data, "xpos", "xquat", "xmat")
    j_lo, j_n, (o_anc, o_ax) = _span(data, "xanchor", "xaxis")
    b_src, j_src = _raw_view(base + b_lo, b_n), _raw_view(base + j_lo, j_n)
    b_out = np.empty((t, b_n), dtype=np.uint8)
    j_out = np.empty((t, j_n), dtype=np.uint8)
    dq, kin = data.qpos, mujoco.mj_kinematics
    for i in range(t):
        dq[:] = q[i]
        kin(model, data)
        b_out[i] = b_src
        j_out[i] = j_src

    def field(block: np.ndarray, off: int, count: int, width: int) -> np.ndarray:
        return block[:, off:off + count * width * 8].view(np.float64).reshape(t, count, width)

    return KinematicFrames(
        body_pos_w=field(b_out, o_pos, nb, 3), body_mat_w=field(b_out, o_mat, nb, 9).reshape(t, nb, 3, 3),
        joint_anchor_w=field(j_out, o_anc, nj, 3), joint_axis_w=field(j_out, o_ax, nj, 3))
