"""Batched kinematics: the byte-block fast path equals a plain per-state ``mj_kinematics`` loop, exactly."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from gbc_mj.robot.kinematics import kinematics, root_at_origin_qpos


def test_fast_path_equals_plain_loop(g1, rng) -> None:
    lim = np.asarray(g1.joint_limits)
    q = lim[:, 0] + (lim[:, 1] - lim[:, 0]) * rng.uniform(size=(9, lim.shape[0]))
    qpos = root_at_origin_qpos(g1, q)
    qpos[:, :3] = rng.normal(size=(9, 3))  # a moving root too
    quat = rng.normal(size=(9, 4))
    qpos[:, 3:7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    fr = kinematics(g1.model, qpos)
    data = mujoco.MjData(g1.model)
    for i, row in enumerate(qpos):
        data.qpos[:] = row
        mujoco.mj_kinematics(g1.model, data)
        assert np.array_equal(fr.body_pos_w[i], data.xpos)
        assert np.array_equal(fr.body_mat_w[i], data.xmat.reshape(-1, 3, 3))
        assert np.array_equal(fr.joint_anchor_w[i], data.xanchor)
        assert np.array_equal(fr.joint_axis_w[i], data.xaxis)


def test_root_at_origin_qpos_places_joints_by_address(g1) -> None:
    q = np.arange(len(g1.dof_names), dtype=np.float64)[None] * 0.01
    qpos = root_at_origin_qpos(g1, q)
    a = int(g1.root_qpos_adr)
    assert np.array_equal(qpos[0, a:a + 7], [0, 0, 0, 1, 0, 0, 0])
    assert np.array_equal(qpos[0, np.asarray(g1.qpos_adr)], q[0])


def test_wrong_shape_is_an_error(g1) -> None:
    with pytest.raises(ValueError, match="qpos must be"):
        kinematics(g1.model, np.zeros((3, g1.model.nq + 1)))
