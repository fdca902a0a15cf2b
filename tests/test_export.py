"""Exports (mjlab npz, IsaacLab AMP npz, CSV): reloaded files against mj_kinematics on the same states."""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gbc_mj.cli import main
from gbc_mj.errors import ConfigError
from gbc_mj.export import formats as ex
from gbc_mj.export.gbc import gbc_to_motion, load_gbc, save_gbc
from gbc_mj.types import RobotMotion

DT = 0.02
T = 80


@pytest.fixture(scope="module")
def robot(g1) -> object:
    """The session's G1 (conftest), under the name these tests use."""
    return g1


def _motion(robot: object) -> RobotMotion:
    """A clip whose root walks, turns and tilts while every joint moves at its own rate."""
    t = np.arange(T) * DT
    rng = np.random.default_rng(3)
    n = len(robot.dof_names)  # type: ignore[attr-defined]
    q = robot.default_joint_pos + 0.3 * np.sin(2 * np.pi * rng.uniform(0.3, 1.5, n) * t[:, None]  # type: ignore
                                                + rng.uniform(0, 6, n))
    lim = robot.joint_limits  # type: ignore[attr-defined]
    q = np.clip(q, lim[:, 0], lim[:, 1])
    root = np.column_stack((0.5 * t, 0.1 * np.sin(t), 0.75 + 0.02 * np.sin(4 * t)))
    rot = Rotation.from_euler("zyx", np.column_stack((1.2 * t, 0.1 * np.sin(3 * t), 0.05 * np.cos(2 * t))))
    quat = rot.as_quat(scalar_first=True)
    return RobotMotion(robot="g1", dof_names=robot.dof_names, dt=DT, joint_pos=q, joint_pos_raw=q,  # type: ignore
                       root_pos_w=root, root_quat_w=quat, human_pose_aa=np.zeros((T, 66)),
                       foot_names=robot.foot_names, foot_contact=np.zeros((T, 2), bool),  # type: ignore
                       title="turn_walk")


def _reference(robot: object, root: np.ndarray, quat_wxyz: np.ndarray, joints: dict[str, np.ndarray]
               ) -> tuple[np.ndarray, np.ndarray]:
    """Body poses by a plain per-frame mj_kinematics loop, joints placed by name through the model."""
    m = robot.model  # type: ignore[attr-defined]
    d = mujoco.MjData(m)
    pos, quat = [], []
    for k in range(root.shape[0]):
        d.qpos[:] = m.qpos0
        d.qpos[:3], d.qpos[3:7] = root[k], quat_wxyz[k]
        for name, col in joints.items():
            d.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)]] = col[k]
        mujoco.mj_kinematics(m, d)
        pos.append(d.xpos[1:].copy())
        quat.append(d.xquat[1:].copy())
    return np.asarray(pos), np.asarray(quat)


def _quat_close(a: np.ndarray, b: np.ndarray, tol: float = 1e-6) -> None:
    """Equal up to the sign of each quaternion (q and -q are the same rotation)."""
    err = np.minimum(np.abs(a - b).max(axis=-1), np.abs(a + b).max(axis=-1))
    assert err.max() < tol, err.max()


def _check_velocities(pos: np.ndarray, quat: np.ndarray, lin: np.ndarray, ang: np.ndarray) -> None:
    """Linear: numpy's central differences; angular: central differences of the rotation matrices (scipy)."""
    np.testing.assert_allclose(lin, np.gradient(pos, DT, axis=0), atol=1e-9)
    b = pos.shape[1]
    r = Rotation.from_quat(quat.reshape(-1, 4), scalar_first=True)
    mats = r.as_matrix().reshape(T, b, 3, 3)
    rel = np.einsum("tbij,tbkj->tbik", mats[2:], mats[:-2])  # R_{t+1} R_{t-1}^T
    w = Rotation.from_matrix(rel.reshape(-1, 3, 3)).as_rotvec().reshape(T - 2, b, 3) / (2 * DT)
    np.testing.assert_allclose(ang[1:-1], w, atol=1e-8)


def _save(tmp_path: Path, robot: object) -> tuple[Path, RobotMotion]:
    """The clip as a GBC file, and the states that file holds (float32 on disk) as the reference."""
    pkl = save_gbc(tmp_path / "in" / "turn_walk.pkl", _motion(robot), robot)
    return pkl, gbc_to_motion(load_gbc(pkl), robot)


@pytest.mark.parametrize("fmt", ["mjlab", "isaaclab-amp"])
def test_npz_exports_match_mj_kinematics(tmp_path: Path, robot: object, fmt: str) -> None:
    pkl, motion = _save(tmp_path, robot)
    assert main(["export", str(pkl.parent), "--format", fmt, "--out", str(tmp_path / "out")]) == 0
    path = tmp_path / "out" / f"turn_walk{ex.SUFFIXES[fmt]}"
    d = np.load(path, allow_pickle=False)
    keys = {"mjlab": ("joint_names", "body_names", "joint_pos", "joint_vel", "body_pos_w", "body_quat_w",
                      "body_lin_vel_w", "body_ang_vel_w"),
            "isaaclab-amp": ("dof_names", "body_names", "dof_positions", "dof_velocities", "body_positions",
                             "body_rotations", "body_linear_velocities", "body_angular_velocities")}[fmt]
    names, bodies, jp, jv, bp, bq, blv, bav = (d[k] for k in keys)
    assert float(np.asarray(d["fps"]).reshape(-1)[0]) == pytest.approx(50.0)
    assert list(names) == list(robot.dof_names)  # type: ignore[attr-defined]
    m = robot.model  # type: ignore[attr-defined]
    assert list(bodies) == [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(1, m.nbody)]
    assert bp.shape == (T, m.nbody - 1, 3) and bq.shape == (T, m.nbody - 1, 4) and jp.shape == (T, len(names))
    # the states, from the reloaded file only, against a fresh per-frame mj_kinematics on the clip
    root_b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, robot.spec.root_body) - 1  # type: ignore[attr-defined]
    ref_pos, ref_quat = _reference(robot, motion.root_pos_w, motion.root_quat_w,
                                   dict(zip(robot.dof_names, motion.joint_pos.T, strict=True)))  # type: ignore
    assert np.abs(bp - ref_pos).max() < 1e-6
    _quat_close(bq, ref_quat)
    np.testing.assert_allclose(bp[:, root_b], motion.root_pos_w, atol=1e-9)
    np.testing.assert_allclose(jp, motion.joint_pos, atol=1e-12)
    np.testing.assert_allclose(jv, np.gradient(motion.joint_pos, DT, axis=0), atol=1e-9)
    _check_velocities(bp, bq, blv, bav)
    meta = json.loads(str(d["metadata"]))
    assert meta["tool"] == "gbc_mj" and meta["robot"] == "g1"
    assert meta["robot_model_hash"] == robot.model_hash  # type: ignore[attr-defined]
    assert meta["source"].endswith("in/turn_walk.pkl") and meta["tool_version"]


def test_csv_export_reorders_joints_and_states_xyzw(tmp_path: Path, robot: object) -> None:
    pkl, motion = _save(tmp_path, robot)
    names = list(robot.dof_names)  # type: ignore[attr-defined]
    order = names[::-1]
    (tmp_path / "order.txt").write_text("# joints of the other simulator\n" + "\n".join(order) + "\n\n")
    assert main(["export", str(pkl), "--format", "csv", "--out", str(tmp_path / "out"),
                 "--joint-order", str(tmp_path / "order.txt")]) == 0
    path = tmp_path / "out" / "turn_walk.csv"
    header = [ln for ln in path.read_text().splitlines() if ln.startswith("#")]
    assert any("xyzw" in ln for ln in header)
    meta, cols, rows = ex.load_csv(path)
    assert cols[:7] == ["root_x", "root_y", "root_z", "root_qx", "root_qy", "root_qz", "root_qw"]
    assert cols[7:] == order and rows.shape == (T, 7 + len(order))
    assert meta["robot_model_hash"] == robot.model_hash and meta["joint_names"] == order  # type: ignore
    quat_wxyz = rows[:, [6, 3, 4, 5]]
    _quat_close(quat_wxyz, motion.root_quat_w, 1e-12)
    joints = {n: rows[:, 7 + i] for i, n in enumerate(cols[7:])}
    got_pos, got_quat = _reference(robot, rows[:, :3], quat_wxyz, joints)
    ref_pos, ref_quat = _reference(robot, motion.root_pos_w, motion.root_quat_w,
                                   dict(zip(names, motion.joint_pos.T, strict=True)))
    assert np.abs(got_pos - ref_pos).max() < 1e-6
    _quat_close(got_quat, ref_quat)


def test_body_states_velocities_and_order(robot: object) -> None:
    motion = _motion(robot)
    order = list(robot.dof_names)[1:] + list(robot.dof_names)[:1]  # type: ignore[attr-defined]
    s = ex.body_states(robot, motion, joint_order=order, source="x.pkl")  # type: ignore[arg-type]
    assert list(s.joint_names) == order
    np.testing.assert_array_equal(s.joint_pos[:, -1], motion.joint_pos[:, 0])
    _check_velocities(s.body_pos_w, s.body_quat_w, s.body_lin_vel_w, s.body_ang_vel_w)


@pytest.mark.parametrize("lines, match", [
    (["not_a_joint"], r"unknown joints \['not_a_joint'\]"),
    ([], "missing joints"),
])
def test_joint_order_errors_exit_2(tmp_path: Path, robot: object, capsys: pytest.CaptureFixture[str],
                                   lines: list[str], match: str) -> None:
    pkl, _ = _save(tmp_path, robot)
    names = list(robot.dof_names)  # type: ignore[attr-defined]
    text = names[1:] + lines  # the first joint always missing; plus the case's extra lines
    order = tmp_path / "order.txt"
    order.write_text("\n".join(text) + "\n")
    assert main(["export", str(pkl), "--format", "mjlab", "--out", str(tmp_path / "out"),
                 "--joint-order", str(order)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(order) in err and names[0] in err
    assert __import__("re").search(match, err)
    assert not (tmp_path / "out").exists()


def test_joint_order_duplicates_and_bad_inputs(tmp_path: Path, robot: object,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    order = tmp_path / "dup.txt"
    order.write_text("a\nb\na\n")
    with pytest.raises(ConfigError, match=r"more than once: \['a'\]"):
        ex.read_joint_order(order)
    assert main(["export", str(tmp_path / "nope.pkl"), "--format", "csv", "--out", str(tmp_path / "o")]) == 2
    assert "nope.pkl" in capsys.readouterr().err
    (tmp_path / "bad.pkl").write_bytes(b"not a torch file")
    assert main(["export", str(tmp_path / "bad.pkl"), "--format", "csv", "--out", str(tmp_path / "o")]) == 2
    assert "bad.pkl" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="valid"):
        ex.export_path("x.pkl", "bvh")
    pkl, _ = _save(tmp_path, robot)
    capsys.readouterr()
    assert main(["export", str(pkl), "--format", "csv", "--out", str(tmp_path / "o"), "--robot", "h1"]) == 2
    err = capsys.readouterr().err.strip()  # a G1 file on H1: its joints are missing; the file is named
    assert len(err.splitlines()) == 1 and str(pkl) in err and "missing" in err
