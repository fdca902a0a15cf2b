"""Human skeleton, optional body-model file and vectorised FK."""

from __future__ import annotations

import os
import pickle

import numpy as np
import pytest
import scipy.sparse

from gbc_mj.errors import ConfigError, InvalidMotion
from gbc_mj.human.body_model import load_body_model
from gbc_mj.human.fk import human_fk, human_fk_hands, motion_fk
from gbc_mj.human.skeleton import Skeleton, builtin_skeleton
from gbc_mj.smpl_joints import BODY_PARENTS
from gbc_mj.transforms import QUAT_SMPL_TO_ROBOT, quat_to_rotvec, rotvec_to_mat
from gbc_mj.types import HumanMotion


def _slow_fk(ro, pb, tr, rest):
    """Reference: per-frame 4x4 transforms, SMPL semantics."""
    t = ro.shape[0]
    out = np.zeros((t, 22, 3))
    for f in range(t):
        g = [None] * 22
        for j in range(22):
            r = rotvec_to_mat(ro[f] if j == 0 else pb[f, j - 1])
            m = np.eye(4)
            m[:3, :3] = r
            p = BODY_PARENTS[j]
            m[:3, 3] = rest[0] + tr[f] if j == 0 else rest[j] - rest[p]
            g[j] = m if j == 0 else g[p] @ m
            out[f, j] = g[j][:3, 3]
    return out


def test_builtin_skeleton_proportions():
    sk = builtin_skeleton()
    j = sk.rest_joints_smpl
    assert sk.height_m == pytest.approx(1.70, rel=1e-6)
    assert 0.85 < sk.rest_pelvis_height_m < 1.0
    assert j[1, 0] > 0 > j[2, 0] and j[16, 0] > 0 > j[17, 0]  # +x is the body's left
    assert j[20, 1] == pytest.approx(j[16, 1])  # T-pose: arms horizontal
    assert j[15, 1] > j[12, 1] > j[9, 1] > j[0, 1] > j[4, 1] > j[7, 1] > j[10, 1] > sk.floor_y
    big = builtin_skeleton(1.90)
    assert big.height_m == pytest.approx(1.90, rel=1e-6)
    np.testing.assert_allclose(big.bone_lengths, sk.bone_lengths * 1.9 / 1.7, rtol=1e-9)
    assert sk.scaled(2.0).leg_length_m == pytest.approx(2 * sk.leg_length_m)
    with pytest.raises(ConfigError):
        builtin_skeleton(0.1)


def test_fk_rest_and_hand_computed_pose():
    sk = builtin_skeleton()
    r = sk.rest_joints_smpl
    t = 3
    pos, quat = human_fk(np.zeros((t, 3)), np.zeros((t, 21, 3)), np.zeros((t, 3)), sk)
    np.testing.assert_allclose(pos[0], r, atol=1e-12)
    np.testing.assert_allclose(quat[..., 0], 1.0)
    # Left knee flexed 90° about +x: the ankle swings from below the knee to behind it (-z).
    pb = np.zeros((1, 21, 3))
    pb[0, 4 - 1] = [np.pi / 2, 0, 0]
    trans = np.array([[0.1, 0.2, 0.3]])
    pos, _ = human_fk(np.zeros((1, 3)), pb, trans, sk)
    shank = np.linalg.norm(r[7] - r[4])
    np.testing.assert_allclose(pos[0, 7], r[4] + trans[0] + [0, 0, -shank], atol=1e-12)
    np.testing.assert_allclose(pos[0, 0], r[0] + trans[0])  # pelvis = rest pelvis + trans
    # Root R_c (SMPL -> robot axes): upright body facing +x, its left along +y, head up.
    ro = quat_to_rotvec(QUAT_SMPL_TO_ROBOT)[None]
    pos, quat = human_fk(ro, np.zeros((1, 21, 3)), np.zeros((1, 3)), sk)
    assert pos[0, 15, 2] - pos[0, 0, 2] == pytest.approx(r[15, 1] - r[0, 1])
    assert pos[0, 1, 1] > pos[0, 2, 1] and pos[0, 10, 0] > pos[0, 7, 0]
    np.testing.assert_allclose(quat[0, 20], QUAT_SMPL_TO_ROBOT, atol=1e-12)


def test_fk_matches_slow_reference(rng):
    sk = builtin_skeleton(1.6)
    t = 7
    ro = rng.normal(size=(t, 3))
    pb = rng.normal(scale=0.6, size=(t, 21, 3))
    tr = rng.normal(size=(t, 3))
    pos, quat = human_fk(ro, pb.reshape(t, 63), tr, sk)
    np.testing.assert_allclose(pos, _slow_fk(ro, pb, tr, sk.rest_joints_smpl), atol=1e-10)
    np.testing.assert_allclose(np.linalg.norm(quat, axis=-1), 1.0, atol=1e-12)
    with pytest.raises(InvalidMotion):
        human_fk(ro, pb[:, :20], tr, sk)
    hp, hq = human_fk_hands(ro, pb, tr, None, sk)
    assert hp.shape == (t, 52, 3) and hq.shape == (t, 52, 4)
    np.testing.assert_allclose(hp[:, :22], pos)


def test_motion_fk_uses_clip_skeleton():
    own = builtin_skeleton(1.5).rest_joints_smpl
    m = HumanMotion(np.zeros((2, 3)), np.zeros((2, 21, 3)), np.zeros((2, 3)), 0.02, 50.0, rest_joints_smpl=own)
    pos, _ = motion_fk(m)
    np.testing.assert_allclose(pos[0], own)
    m2 = HumanMotion(np.zeros((2, 3)), np.zeros((2, 21, 3)), np.zeros((2, 3)), 0.02, 50.0)
    np.testing.assert_allclose(motion_fk(m2)[0][0], builtin_skeleton().rest_joints_smpl)
    assert Skeleton.from_motion(m2, builtin_skeleton(1.8)).height_m == pytest.approx(1.8)


def _synthetic_model(rng, k=5, n_betas=4):
    """22*k vertices clustered around chosen joints; the regressor averages each cluster."""
    joints = builtin_skeleton().rest_joints_smpl + rng.normal(scale=0.01, size=(22, 3))
    offs = rng.normal(scale=0.02, size=(22, k, 3))
    offs -= offs.mean(axis=1, keepdims=True)
    v = (joints[:, None] + offs).reshape(-1, 3)
    jr = np.kron(np.eye(22), np.full((1, k), 1.0 / k))
    sd = rng.normal(scale=0.01, size=(v.shape[0], 3, n_betas))
    kt = np.stack([np.array([2**32 - 1] + list(BODY_PARENTS[1:]), dtype=np.int64), np.arange(22)])
    return joints, {"v_template": v, "shapedirs": sd, "J_regressor": jr, "kintree_table": kt}


def test_body_model_npz_and_pkl(tmp_path, rng):
    joints, d = _synthetic_model(rng)
    np.savez(tmp_path / "m.npz", **d)
    bm = load_body_model(tmp_path / "m.npz")
    np.testing.assert_allclose(bm.skeleton(np.zeros(16)).rest_joints_smpl, joints, atol=1e-12)
    np.testing.assert_allclose(bm.skeleton().rest_joints_smpl, joints, atol=1e-12)
    betas = np.array([1.0, -2.0, 0.5, 0.0, 9.0])  # more coefficients than the model has: extra ignored
    want = d["J_regressor"] @ (d["v_template"] + d["shapedirs"] @ betas[:4])
    np.testing.assert_allclose(bm.rest_joints(betas), want, atol=1e-12)
    # pkl with a scipy-sparse regressor, through the restricted unpickler.
    d2 = dict(d, J_regressor=scipy.sparse.csc_matrix(d["J_regressor"]))
    with open(tmp_path / "m.pkl", "wb") as fh:
        pickle.dump(d2, fh)
    np.testing.assert_allclose(load_body_model(tmp_path / "m.pkl").rest_joints(betas), want, atol=1e-12)


class _Evil:
    def __reduce__(self):
        return (os.system, ("echo pwned",))


def test_body_model_rejects_unsafe_and_incomplete(tmp_path, rng):
    with open(tmp_path / "evil.pkl", "wb") as fh:
        pickle.dump({"v_template": _Evil()}, fh)
    with pytest.raises(ConfigError, match="refusing"):
        load_body_model(tmp_path / "evil.pkl")
    _, d = _synthetic_model(rng)
    del d["shapedirs"]
    np.savez(tmp_path / "bad.npz", **d)
    with pytest.raises(ConfigError, match="shapedirs"):
        load_body_model(tmp_path / "bad.npz")
