"""Self-collision avoidance (gbc_mj/retarget/collision.py): interpenetrating bodies end at least the margin
apart, joint limits hold, frames without contact are untouched bit for bit, the correction is smooth in time,
and the fast path (vectorised broad phase, geom poses written without mj_kinematics, analytic Jacobian) agrees
with a slow per-frame reference built on mj_kinematics, mj_collision and mj_geomDistance."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from _robot_stub import RobotStub

from gbc_mj.errors import ConfigError
from gbc_mj.retarget import collision as col
from gbc_mj.retarget.collision import CollisionConfig, avoid_self_collision, collision_pairs, find_contacts
from gbc_mj.robot.kinematics import kinematics, root_at_origin_qpos

# A torso box with an arm (shoulder roll -> pitch -> a forearm capsule, wrist -> a hand box) that swings into
# it, and two capsule legs on hip roll joints that cross each other. The arm's first link has no geom (a motor
# link), so the forearm and hand are non-adjacent to the torso; the legs are siblings.
_TOY = """
<mujoco model="toy">
  <compiler angle="radian"/>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1"/>
    <body name="torso" pos="0 0 1">
      <freejoint/>
      <geom name="torso" type="box" size="0.1 0.15 0.25"/>
      <body name="shoulder" pos="0 0.25 0.2">
        <joint name="shoulder_roll" type="hinge" axis="1 0 0" range="-1.2 1.2"/>
        <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
        <body name="arm" pos="0 0 0">
          <joint name="shoulder_pitch" type="hinge" axis="0 1 0" range="-1.5 1.5"/>
          <geom name="forearm" type="capsule" fromto="0 0 -0.05 0 0 -0.3" size="0.04"/>
          <body name="hand" pos="0 0 -0.3">
            <joint name="wrist" type="hinge" axis="0 1 0" range="-0.6 0.6"/>
            <geom name="hand" type="box" pos="0 0 -0.08" size="0.03 0.03 0.07"/>
          </body>
        </body>
      </body>
      <body name="leg_l" pos="0 0.08 -0.3">
        <joint name="hip_l" type="hinge" axis="1 0 0" range="-0.6 0.6"/>
        <geom name="leg_l" type="capsule" fromto="0 0 -0.05 0 0 -0.45" size="0.05"/>
      </body>
      <body name="leg_r" pos="0 -0.08 -0.3">
        <joint name="hip_r" type="hinge" axis="1 0 0" range="-0.6 0.6"/>
        <geom name="leg_r" type="capsule" fromto="0 0 -0.05 0 0 -0.45" size="0.05"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""
_DOFS = ("shoulder_roll", "shoulder_pitch", "wrist", "hip_l", "hip_r")


def _toy_robot():
    model = mujoco.MjModel.from_xml_string(_TOY)
    jids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in _DOFS]
    body = {n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n)
            for n in ("torso", "arm", "hand", "leg_l", "leg_r")}
    ns = RobotStub(
        name="toy", model=model, model_hash="test-collision-toy", dof_names=_DOFS,
        qpos_adr=np.array([model.jnt_qposadr[j] for j in jids]), root_qpos_adr=0,
        joint_limits=np.array([model.jnt_range[j] for j in jids]),
        floor_geom_id=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor"),
        mapping_body_ids=np.array([body["torso"], body["arm"], body["hand"], body["leg_l"], body["leg_r"]]),
        mapping_offsets=np.array([[0, 0, 0], [0, 0, -0.3], [0, 0, -0.15], [0, 0, -0.45], [0, 0, -0.45]]),
        mapping_weights=np.array([1.0, 1.0, 2.0, 1.5, 1.5]))
    return ns


@pytest.fixture(scope="module")
def toy():
    return _toy_robot()


def _min_dist(robot, q: np.ndarray, threshold: float = 0.05) -> np.ndarray:
    """(T,) smallest collidable pair distance per frame (``threshold`` where none is closer)."""
    fr = kinematics(robot.model, root_at_origin_qpos(robot, q))
    con = find_contacts(robot, fr, threshold)
    out = np.full(q.shape[0], threshold)
    np.minimum.at(out, con.frame, con.dist)
    return out


def _reference_distances(robot, q: np.ndarray, threshold: float) -> dict[tuple[int, int, int], float]:
    """Slow path: per frame mj_kinematics, then mj_geomDistance on every collidable pair (no broad phase)."""
    m = robot.model
    d = mujoco.MjData(m)
    plan = col._plan(robot)
    pairs = list(zip(plan.geoms[plan.pair_a], plan.geoms[plan.pair_b], strict=True))
    qpos = root_at_origin_qpos(robot, q)
    out = {}
    ft = np.zeros(6)
    for f in range(q.shape[0]):
        d.qpos[:] = qpos[f]
        mujoco.mj_kinematics(m, d)
        for ga, gb in pairs:
            dist = mujoco.mj_geomDistance(m, d, int(ga), int(gb), threshold, ft)
            if dist < threshold:
                out[(f, int(ga), int(gb))] = dist
    return out


def _arm_into_torso(frames: int) -> np.ndarray:
    """A clip whose middle third swings the forearm and hand into the torso (and then out), legs apart."""
    t = np.linspace(0, 1, frames)
    q = np.zeros((frames, len(_DOFS)))
    q[:, 0] = -0.9 * np.exp(-((t - 0.5) / 0.08) ** 2)  # shoulder roll inwards: hand 5+ cm into the torso
    q[:, 1] = 0.1
    q[:, 3], q[:, 4] = 0.1, -0.1
    return q


# ------------------------------------------------------------------------------------------------ behaviour
def test_interpenetrating_bodies_end_at_least_margin_apart(toy) -> None:
    q = _arm_into_torso(150)
    cfg = CollisionConfig(margin_m=0.01, accept_m=0.01, margin_min_dofs=0)
    before = _min_dist(toy, q)
    assert before.min() < -0.03  # the fixture really interpenetrates
    res = avoid_self_collision(toy, q, 0.02, cfg)
    after = _min_dist(toy, res.joint_pos)
    assert after.min() >= cfg.margin_m - 1e-4
    assert res.stats.min_dist_before_m == pytest.approx(before.min(), abs=1e-9)
    assert res.stats.frames_below_accept == 0
    assert res.stats.min_dist_after_m >= cfg.margin_m - 1e-4


def test_crossed_legs_are_separated(toy) -> None:
    q = np.zeros((60, len(_DOFS)))
    q[:, 3] = -0.15 * np.sin(np.linspace(0, np.pi, 60))  # both hips roll inwards: feet 7 cm into each other
    q[:, 4] = 0.15 * np.sin(np.linspace(0, np.pi, 60))
    assert _min_dist(toy, q).min() < -0.05
    res = avoid_self_collision(toy, q, 0.02, CollisionConfig(margin_m=0.01, accept_m=0.01, margin_min_dofs=0))
    assert _min_dist(toy, res.joint_pos).min() >= 0.01 - 1e-4


def test_joint_limits_respected(toy, rng) -> None:
    lim = toy.joint_limits
    # the shoulder roll sits at its lower limit (fully into the torso): only the other dofs can get it out
    q = _arm_into_torso(80)
    q[30:50, 0] = lim[0, 0]
    q += rng.normal(0, 0.02, q.shape)
    q = np.clip(q, lim[:, 0], lim[:, 1])
    res = avoid_self_collision(toy, q, 0.02, CollisionConfig(max_step_rad=0.5, rounds=8, margin_min_dofs=0))
    assert np.all(res.joint_pos >= lim[:, 0]) and np.all(res.joint_pos <= lim[:, 1])
    assert _min_dist(toy, res.joint_pos).min() > 0.0


def test_frames_without_contact_are_untouched(toy) -> None:
    q = _arm_into_torso(400)  # contact only around the middle
    dt = 0.02
    cfg = CollisionConfig(margin_min_dofs=0)
    before = _min_dist(toy, q, cfg.margin_m)
    contact = np.flatnonzero(before < cfg.margin_m)
    res = avoid_self_collision(toy, q, dt, cfg)
    sigma = cfg.smooth_sigma_s / dt
    reach = int(np.ceil(2 * sigma)) + int(3 * sigma + 0.5) + 1  # dilation + truncated Gaussian, in frames
    far = np.ones(len(q), bool)
    for f in contact:
        far[max(0, f - reach): f + reach + 1] = False
    assert far.sum() > 100
    assert np.array_equal(res.joint_pos[far], q[far])  # bit-identical
    assert not res.changed[far].any() and res.changed[contact].all()
    # and a clip without any contact comes back identical
    calm = np.tile(np.array([[0.3, 0.0, 0.0, 0.1, -0.1]]), (50, 1))
    res = avoid_self_collision(toy, calm, dt, cfg)
    assert np.array_equal(res.joint_pos, calm) and not res.changed.any() and res.stats.frames_changed == 0


def test_correction_is_smooth_in_time(toy) -> None:
    q = _arm_into_torso(200)
    res = avoid_self_collision(toy, q, 0.02, CollisionConfig(margin_min_dofs=0))
    corr = res.joint_pos - q
    peak = np.abs(corr).max()
    assert peak > 0.05  # [rad]: a real correction
    # a correction applied frame by frame would jump at the contact onset; the low-passed one has second
    # differences far below its size
    assert np.abs(np.diff(corr, 2, axis=0)).max() < 0.05 * peak
    off = res.joint_pos.copy()
    res_raw = avoid_self_collision(toy, q, 0.02, CollisionConfig(smooth_sigma_s=0.0, margin_min_dofs=0))
    assert np.abs(np.diff(res_raw.joint_pos - q, 2, axis=0)).max() > np.abs(np.diff(off - q, 2, axis=0)).max()


def test_close_pairs_only_stop_penetrating(toy) -> None:
    """The legs are two dofs apart (< margin_min_dofs = 3): pushed out of each other, not to the margin."""
    q = np.zeros((60, len(_DOFS)))
    q[:, 3] = -0.15 * np.sin(np.linspace(0, np.pi, 60))
    q[:, 4] = 0.15 * np.sin(np.linspace(0, np.pi, 60))
    near = avoid_self_collision(toy, q, 0.02, CollisionConfig())
    wide = avoid_self_collision(toy, q, 0.02, CollisionConfig(margin_min_dofs=0))
    d_near = _min_dist(toy, near.joint_pos)
    assert d_near.min() >= -1e-4 and d_near.min() < CollisionConfig().accept_m
    assert np.abs(near.joint_pos - q).max() < np.abs(wide.joint_pos - q).max()


def test_disabled_and_bad_config(toy) -> None:
    q = _arm_into_torso(40)
    res = avoid_self_collision(toy, q, 0.02, CollisionConfig(enabled=False))
    assert np.array_equal(res.joint_pos, q) and not res.changed.any()
    for bad in ({"margin_m": -0.01}, {"accept_m": 0.02, "margin_m": 0.01}, {"iterations": 0}, {"rounds": 0},
                {"damping": 0.0}, {"dof_weight": 0.0}, {"smooth_sigma_s": -1.0}, {"max_step_rad": 0.0},
                {"foot_weight": 0.5}, {"margin_min_dofs": -1}):
        with pytest.raises(ConfigError):
            CollisionConfig(**bad)
    with pytest.raises(ValueError):
        avoid_self_collision(toy, q[:, :3], 0.02)


# ------------------------------------------------------------------------------------ fast path vs slow path
def test_pair_rule_matches_mj_collision(g1, rng) -> None:
    """Every robot-robot contact mj_collision reports is between geoms of collision_pairs() (random poses)."""
    m = g1.model
    plan = col._plan(g1)
    pairs = zip(plan.geoms[plan.pair_a], plan.geoms[plan.pair_b], strict=True)
    allowed = {(int(a), int(b)) for a, b in pairs}
    assert set(collision_pairs(m, plan.geoms)) == allowed
    lim = g1.joint_limits
    d = mujoco.MjData(m)
    seen = 0
    for qj in rng.uniform(lim[:, 0], lim[:, 1], size=(300, lim.shape[0])):
        d.qpos[:] = root_at_origin_qpos(g1, qj[None])[0]
        d.qpos[2] = 5.0  # far above the floor
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        for c in d.contact[:d.ncon]:
            assert (min(c.geom1, c.geom2), max(c.geom1, c.geom2)) in allowed
            seen += 1
    assert seen > 100


def _smooth_q(robot, rng, frames: int, amplitude: float) -> np.ndarray:
    """(frames, N) sinusoids of random phase and frequency (0.5-2.5 Hz at 50 fps) about the default pose,
    clipped to the limits."""
    lim = robot.joint_limits
    t = np.arange(frames)[:, None] * 0.02
    phase, freq = rng.uniform(0, 2 * np.pi, lim.shape[0]), rng.uniform(0.5, 2.5, lim.shape[0])
    return np.clip(robot.default_joint_pos + amplitude * np.sin(2 * np.pi * freq * t + phase), lim[:, 0],
                   lim[:, 1])


def _fast_distances(robot, q: np.ndarray, threshold, joint_pos: np.ndarray | None = None
                    ) -> dict[tuple[int, int, int], float]:
    """find_contacts on ``q`` as {(frame, geom a, geom b): distance}, the keys of _reference_distances."""
    fr = kinematics(robot.model, root_at_origin_qpos(robot, q))
    con = find_contacts(robot, fr, threshold, joint_pos=joint_pos)
    plan = col._plan(robot)
    return {(int(f), int(plan.geoms[plan.pair_a[p]]), int(plan.geoms[plan.pair_b[p]])): float(dd)
            for f, p, dd in zip(con.frame, con.pair, con.dist, strict=True)}


def test_fast_contacts_equal_slow_reference(g1, rng) -> None:
    lim = g1.joint_limits
    q = np.clip(g1.default_joint_pos + rng.normal(0, 0.5, (120, lim.shape[0])), lim[:, 0], lim[:, 1])
    threshold = 0.02
    ref = _reference_distances(g1, q, threshold)
    fast = _fast_distances(g1, q, threshold)
    assert len(ref) > 50  # penetrations and near misses both occur
    assert set(fast) == set(ref)  # the broad phase misses nothing and reports nothing spurious
    np.testing.assert_allclose([fast[k] for k in ref], [ref[k] for k in ref], atol=1e-6)


def test_window_bounds_on_smooth_motion_equal_slow_reference(g1, rng) -> None:
    """On a smooth trajectory (where the window and joint-space bounds prune most work) nothing is missed."""
    q = _smooth_q(g1, rng, 240, 0.6)
    threshold = 0.01
    ref = _reference_distances(g1, q, threshold)
    fast = _fast_distances(g1, q, threshold, joint_pos=q)
    assert len(ref) > 20
    assert set(fast) == set(ref)
    np.testing.assert_allclose([fast[k] for k in ref], [ref[k] for k in ref], atol=1e-6)


def test_per_pair_thresholds_equal_slow_reference(g1, rng) -> None:
    """A threshold per pair (0 for some: penetrations only) finds exactly the reference's pairs below it."""
    q = _smooth_q(g1, rng, 200, 0.7)
    plan = col._plan(g1)
    thr = np.where(rng.uniform(size=len(plan.pair_a)) < 0.5, 0.0, 0.02)
    by_geoms = {(int(plan.geoms[plan.pair_a[p]]), int(plan.geoms[plan.pair_b[p]])): thr[p]
                for p in range(len(thr))}
    ref = {k: v for k, v in _reference_distances(g1, q, 0.02).items() if v < by_geoms[(k[1], k[2])]}
    fast = _fast_distances(g1, q, thr, joint_pos=q)
    assert len(ref) > 10 and set(fast) == set(ref)


def test_distance_gradient_matches_finite_differences(g1, rng) -> None:
    lim = g1.joint_limits
    q = np.clip(g1.default_joint_pos + rng.normal(0, 0.5, (200, lim.shape[0])), lim[:, 0], lim[:, 1])
    fr = kinematics(g1.model, root_at_origin_qpos(g1, q))
    con = find_contacts(g1, fr, 0.02)
    plan = col._plan(g1)
    # well-conditioned contacts only (a deep box corner's closest feature can switch under a small step)
    idx = np.flatnonzero(np.abs(con.dist) > 0.003)[:25]
    assert len(idx) >= 10
    ga, gb = plan.geom_body[plan.pair_a[con.pair]], plan.geom_body[plan.pair_b[con.pair]]
    j = np.einsum("ci,cij->cj", con.normal, col._point_jac(plan, fr, con.frame, gb, con.p2)
                  - col._point_jac(plan, fr, con.frame, ga, con.p1))
    m = g1.model
    d = mujoco.MjData(m)
    ft = np.zeros(6)
    eps = 1e-6
    checked = 0
    for c in idx:
        f, p = con.frame[c], con.pair[c]
        g_a, g_b = int(plan.geoms[plan.pair_a[p]]), int(plan.geoms[plan.pair_b[p]])
        for dof in np.flatnonzero(np.abs(j[c]) > 1e-3)[:4]:
            vals = []
            for s in (-eps, eps):
                qq = q[f].copy()
                qq[dof] += s
                d.qpos[:] = root_at_origin_qpos(g1, qq[None])[0]
                mujoco.mj_kinematics(m, d)
                vals.append(mujoco.mj_geomDistance(m, d, g_a, g_b, 1.0, ft))
            assert (vals[1] - vals[0]) / (2 * eps) == pytest.approx(j[c, dof], rel=2e-3, abs=2e-4)
            checked += 1
    assert checked >= 10


def test_g1_hand_out_of_thigh_at_small_keypoint_cost(g1) -> None:
    """A G1 clip with the left hand pushed into the hip/thigh: pushed out, the legs barely move."""
    names = list(g1.dof_names)
    t = np.linspace(0, 1, 120)
    q = np.tile(g1.default_joint_pos, (120, 1))
    q[:, names.index("left_shoulder_roll_joint")] = 0.2 - 0.45 * np.exp(-((t - 0.5) / 0.15) ** 2)
    q[:, names.index("left_elbow_joint")] = 0.3
    assert _min_dist(g1, q).min() < -0.02
    res = avoid_self_collision(g1, q, 0.02, CollisionConfig())
    assert _min_dist(g1, res.joint_pos).min() >= CollisionConfig().accept_m - 1e-4
    legs = [i for i, n in enumerate(names) if "hip" in n or "knee" in n or "ankle" in n]
    arm = [i for i, n in enumerate(names) if n.startswith("left_") and i not in legs]
    assert np.abs(res.joint_pos - q)[:, legs].max() < 0.2 * np.abs(res.joint_pos - q)[:, arm].max()


def test_g1_planted_leg_stays_swing_leg_gives_way(g1) -> None:
    """Shanks crossing with the left foot planted: the right (swing) leg makes the room."""
    names = list(g1.dof_names)
    t = np.linspace(0, 1, 100)
    q = np.tile(g1.default_joint_pos, (100, 1))
    bump = np.exp(-((t - 0.5) / 0.15) ** 2)
    q[:, names.index("left_hip_roll_joint")] = -0.35 * bump
    q[:, names.index("right_hip_roll_joint")] = 0.35 * bump
    assert _min_dist(g1, q).min() < -0.01
    stance = np.zeros((100, 2), bool)
    stance[:, 0] = True  # feet in robot order: left, right
    res = avoid_self_collision(g1, q, 0.02, CollisionConfig(), stance=stance)
    assert _min_dist(g1, res.joint_pos).min() >= CollisionConfig().accept_m - 1e-4
    leg = [i for i, n in enumerate(names) if "hip" in n or "knee" in n or "ankle" in n]
    left = [i for i in leg if names[i].startswith("left_")]
    right = [i for i in leg if names[i].startswith("right_")]
    dq = np.abs(res.joint_pos - q)
    both = np.abs(avoid_self_collision(g1, q, 0.02, CollisionConfig()).joint_pos - q)  # no stance: symmetric
    assert both[:, left].max() > 0.5 * both[:, right].max()
    assert dq[:, left].max() < 0.2 * dq[:, right].max()
