"""Replay fast path vs a plain per-frame mj_forward loop; threads; grounding."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from _replay_fixtures import clean_motion

import gbc_mj.sim.replay as rp
from gbc_mj.errors import InvalidMotion
from gbc_mj.sim.dynamics import derivatives, qacc_from_qvel, qvel_from_qpos
from gbc_mj.sim.replay import ReplayConfig, motion_qpos, replay, replay_many, replay_model


def _walkish(robot, frames=120):
    """A clip with varied contacts: one leg lifting and landing, the root bobbing, arms swinging."""
    m = clean_motion(robot, frames)
    names = list(robot.dof_names)
    t = np.arange(frames) * m.dt
    jp = m.joint_pos.copy()
    lift = np.clip(np.sin(2 * np.pi * 0.8 * t), 0, None)
    jp[:, names.index("left_hip_pitch_joint")] -= 0.6 * lift
    jp[:, names.index("left_knee_joint")] += 1.0 * lift
    jp[:, names.index("left_shoulder_roll_joint")] += 0.5 * lift
    pos = m.root_pos_w.copy()
    pos[:, 2] += 0.01 * np.sin(2 * np.pi * 1.3 * t) - 0.005
    return m.replace(joint_pos=jp, joint_pos_raw=jp, root_pos_w=pos)


def _reference(robot, qpos, margin):
    """Slow oracle: mj_forward per frame on the same margin model, contacts read one by one."""
    model = replay_model(robot, margin)
    d = mujoco.MjData(model)
    floor, self_c, com, foot = [], [], [], []
    for t in range(qpos.shape[0]):
        d.qpos[:] = qpos[t]
        d.qvel[:] = 0
        mujoco.mj_forward(model, d)
        deepest = 0.0
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            if robot.floor_geom_id in (g1, g2):
                floor.append((t, g2 if g1 == robot.floor_geom_id else g1, c.dist, *c.pos))
            elif c.dist < 0:
                deepest = max(deepest, -c.dist)
        self_c.append(deepest)
        com.append(d.subtree_com[robot.root_body_id].copy())
        fd = []
        for geoms in robot.foot_geom_ids:
            fd.append(min(mujoco.mj_geomDistance(model, d, g, robot.floor_geom_id, 1.0, None) for g in geoms))
        foot.append(fd)
    return np.array(floor), np.array(self_c), np.array(com), np.array(foot), d


def test_fast_path_matches_mj_forward_loop(g1):
    cfg = ReplayConfig(grounding=False)
    m = _walkish(g1)
    res = replay(g1, m, cfg)
    floor, self_c, com, foot, _ = _reference(g1, res.qpos, cfg.geom_margin_m)
    assert len(floor) > 0 and res.contact_frame.shape[0] == len(floor)
    mine = np.column_stack((res.contact_frame, np.zeros(len(floor)), res.contact_dist, res.contact_pos_w))
    ref = floor.copy()
    ref[:, 1] = 0
    key = lambda a: a[np.lexsort((a[:, 5], a[:, 4], a[:, 3], a[:, 2], a[:, 0]))]  # noqa: E731
    np.testing.assert_allclose(key(mine), key(ref), atol=1e-9)
    np.testing.assert_allclose(res.self_collision_depth, self_c, atol=1e-9)
    np.testing.assert_allclose(res.com_pos_w, com, atol=1e-9)
    np.testing.assert_allclose(res.foot_floor_dist, foot, atol=1e-9)
    # min_floor_dist is exact wherever a floor contact lies within the margin
    has = np.zeros(m.num_frames, bool)
    has[res.contact_frame] = True
    ref_min = np.full(m.num_frames, np.inf)
    np.minimum.at(ref_min, floor[:, 0].astype(int), floor[:, 2])
    np.testing.assert_allclose(res.min_floor_dist[has], ref_min[has], atol=1e-9)
    assert res.foot_contact_sim.any() and not res.foot_contact_sim.all()  # the lifted foot leaves the floor


def test_threads_and_replay_many_identical(g1):
    m = _walkish(g1, 300)
    a = replay(g1, m, ReplayConfig(threads=1))
    b = replay(g1, m, ReplayConfig(threads=2))
    for name in ("qpos", "body_pos_w", "foot_floor_dist", "contact_frame", "contact_pos_w", "contact_dist",
                 "contact_foot", "self_collision_depth", "com_pos_w", "qfrc_inverse"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    many = replay_many(g1, [m, clean_motion(g1)], threads=2)
    np.testing.assert_array_equal(many[0].contact_pos_w, a.contact_pos_w)
    assert many[1].num_frames == 200


def test_contact_overflow_path_equals_slots(g1, monkeypatch):
    """Frames with more contacts than the loop's fixed slots take the slow path; the result is the same."""
    m = _walkish(g1, 150)
    ref = replay(g1, m, ReplayConfig(grounding=False))
    monkeypatch.setattr(rp, "_CONTACT_SLOTS", 1)
    few = replay(g1, m, ReplayConfig(grounding=False, threads=2))
    for name in ("contact_frame", "contact_pos_w", "contact_dist", "contact_foot", "self_collision_depth",
                 "min_floor_dist", "qfrc_inverse", "body_pos_w"):
        np.testing.assert_array_equal(getattr(few, name), getattr(ref, name), err_msg=name)


def test_derivatives_are_reused_only_for_the_same_states(g1):
    res = replay(g1, _walkish(g1, 60), ReplayConfig(grounding=False))
    v, a = derivatives(g1.model, res.qpos, res.dt)
    np.testing.assert_allclose(v, qvel_from_qpos(g1.model, res.qpos, res.dt), atol=1e-12)
    np.testing.assert_allclose(a, qacc_from_qvel(v, res.dt), atol=1e-9)
    other = res.qpos.copy()
    other[:, 7] += np.linspace(0, 1, other.shape[0])  # different states: fresh differences, not the cache
    v2, _ = derivatives(g1.model, other, res.dt)
    assert not np.allclose(v2, v)
    np.testing.assert_allclose(v2, qvel_from_qpos(g1.model, other, res.dt), atol=0)


@pytest.mark.parametrize("lift", [0.03, -0.02, -0.3, 0.3])
def test_grounding_recovers_a_vertical_offset(g1, lift):
    m = _walkish(g1)
    base = replay(g1, m, ReplayConfig())
    shifted = m.replace(root_pos_w=m.root_pos_w + [0, 0, lift])
    res = replay(g1, shifted, ReplayConfig())
    assert res.root_z_offset_m == pytest.approx(base.root_z_offset_m - lift, abs=1e-9)
    np.testing.assert_allclose(res.qpos, base.qpos, atol=1e-9)
    np.testing.assert_allclose(res.contact_dist, base.contact_dist, atol=1e-9)
    np.testing.assert_allclose(res.contact_pos_w, base.contact_pos_w, atol=1e-9)
    # the shift path equals a fresh pass on the grounded states
    fresh = replay(g1, m.replace(root_pos_w=res.qpos[:, :3]), ReplayConfig(grounding=False))
    np.testing.assert_allclose(res.contact_dist, fresh.contact_dist, atol=1e-9)
    np.testing.assert_allclose(res.foot_floor_dist, fresh.foot_floor_dist, atol=1e-9)


def test_joints_mapped_by_name(g1):
    m = clean_motion(g1, 20)
    perm = np.arange(len(g1.dof_names))[::-1]
    rev = m.replace(dof_names=tuple(np.array(g1.dof_names)[perm]), joint_pos=m.joint_pos[:, perm],
                    joint_pos_raw=m.joint_pos_raw[:, perm])
    np.testing.assert_array_equal(motion_qpos(g1, rev), motion_qpos(g1, m))

    bad = m.replace(dof_names=("x",) + m.dof_names[1:])
    with pytest.raises(InvalidMotion, match="lacks joints"):
        replay(g1, bad)


def test_containers_recheck_arrays_made_writable_again(g1):
    """A container skips re-scanning arrays it already froze; one made writable and changed is checked again."""
    m = clean_motion(g1, 20, 0.02)
    jp = m.joint_pos
    assert not jp.flags.writeable
    m.replace(title="again")  # the frozen arrays pass through unchecked
    jp.setflags(write=True)
    jp[3, 0] = np.nan
    with pytest.raises(InvalidMotion, match="joint_pos has non-finite values"):
        m.replace(title="changed")
