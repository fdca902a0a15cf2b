"""Exports of a GBC clip for other trackers: mjlab / BeyondMimic npz, IsaacLab AMP npz, retargeted-LAFAN1 CSV.

Body poses come from the robot's own compiled MuJoCo model: each frame's qpos (root pose + joint angles) goes
through ``mj_kinematics`` and the body frames are read back (``xpos``, ``xquat``), so they are exact for that
model. Velocities are :func:`gbc_mj.derivatives.finite_difference` of the positions and
:func:`~gbc_mj.derivatives.angular_velocity_world` of the orientations (central differences, world
frame).

Formats (``FORMATS``; T frames, N joints, B bodies = the model's bodies except the world, in model order):

- ``mjlab`` (``TITLE.mjlab.npz``): ``fps`` (1,), ``joint_pos`` (T, N) [rad], ``joint_vel`` (T, N) [rad/s],
  ``body_pos_w`` (T, B, 3) [m], ``body_quat_w`` (T, B, 4) wxyz, ``body_lin_vel_w`` (T, B, 3) [m/s],
  ``body_ang_vel_w`` (T, B, 3) [rad/s], ``joint_names`` (N,), ``body_names`` (B,).
- ``isaaclab-amp`` (``TITLE.amp.npz``): ``fps`` (), ``dof_names`` (N,), ``body_names`` (B,),
  ``dof_positions``, ``dof_velocities``, ``body_positions``, ``body_rotations`` (wxyz),
  ``body_linear_velocities``, ``body_angular_velocities``.
- ``csv`` (``TITLE.csv``): ``#`` header lines (format, quaternion order xyzw, fps, columns, metadata as JSON),
  then one row per frame: root x, y, z [m], root qx, qy, qz, qw, then the joint angles [rad].

Every npz also holds ``metadata``: a JSON string with the tool version, robot, robot model hash, source clip,
joint order and quaternion order. Arrays are float64 (the loaders cast to float32 themselves). Files are
written atomically.
"""

from __future__ import annotations

import io
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

import gbc_mj
from gbc_mj.atomic import atomic_write_bytes
from gbc_mj.derivatives import angular_velocity_world, finite_difference
from gbc_mj.errors import ConfigError
from gbc_mj.robot.kinematics import kinematics_bytes, mjdata_span, scratch_data
from gbc_mj.transforms import quat_continuity
from gbc_mj.types import RobotMotion

if TYPE_CHECKING:
    from gbc_mj.robot.compile import CompiledRobot

FORMATS = ("mjlab", "isaaclab-amp", "csv")
SUFFIXES = {"mjlab": ".mjlab.npz", "isaaclab-amp": ".amp.npz", "csv": ".csv"}


@dataclass(frozen=True)
class BodyStates:
    """A clip's joint and body states on one compiled model (world frame, Z-up, SI, wxyz).

    Attributes:
        fps: frame rate [Hz].
        joint_names: (N,) joint names, in the order of the joint columns.
        body_names: (B,) body names (the model's bodies except the world, in model order).
        root_pos_w: (T, 3) root position [m]; root_quat_w: (T, 4) root orientation wxyz.
        joint_pos: (T, N) [rad]; joint_vel: (T, N) [rad/s].
        body_pos_w: (T, B, 3) [m]; body_quat_w: (T, B, 4) wxyz, sign-continuous over time.
        body_lin_vel_w: (T, B, 3) [m/s]; body_ang_vel_w: (T, B, 3) [rad/s].
        metadata: what the export is (tool version, robot, model hash, source clip, orders).
    """

    fps: float
    joint_names: tuple[str, ...]
    body_names: tuple[str, ...]
    root_pos_w: np.ndarray
    root_quat_w: np.ndarray
    joint_pos: np.ndarray
    joint_vel: np.ndarray
    body_pos_w: np.ndarray
    body_quat_w: np.ndarray
    body_lin_vel_w: np.ndarray
    body_ang_vel_w: np.ndarray
    metadata: dict[str, Any]


def read_joint_order(path: str | os.PathLike[str]) -> list[str]:
    """Joint names, one a line (blank lines and ``#`` comments skipped).

    Raises:
        ConfigError: the file cannot be read or names a joint twice.
    """
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read the joint order ({exc.__class__.__name__}: {exc})") from None
    names = [ln.split("#", 1)[0].strip() for ln in lines]
    names = [n for n in names if n]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"{path}: joints listed more than once: {dup}")
    return names


def joint_permutation(robot_names: Sequence[str], order: Sequence[str], *,
                      source: str = "--joint-order") -> list[int]:
    """Indices into ``robot_names`` giving ``order``.

    Raises:
        ConfigError: ``order`` names joints the robot lacks, or leaves some of the robot's joints out
            (both listed).
    """
    unknown = [n for n in order if n not in robot_names]
    missing = [n for n in robot_names if n not in order]
    if unknown or missing:
        parts = []
        if unknown:
            parts.append(f"unknown joints {unknown}")
        if missing:
            parts.append(f"missing joints {missing}")
        raise ConfigError(f"{source}: {'; '.join(parts)} "
                          f"(list each of the robot's {len(robot_names)} joints once)")
    return [list(robot_names).index(n) for n in order]


def body_states(robot: CompiledRobot, motion: RobotMotion, *, joint_order: Sequence[str] | None = None,
                source: str = "", joint_order_source: str = "--joint-order") -> BodyStates:
    """Run ``mj_kinematics`` on every frame of ``motion`` and collect the states every export format needs.

    Args:
        robot: the compiled robot; ``motion.dof_names`` must be its joints (map by name first).
        motion: the clip.
        joint_order: the joint column order of the export (default: the robot's qpos order).
        source: the source clip (path) recorded in the metadata.

    Raises:
        ConfigError: ``joint_order`` does not list exactly the robot's joints, or the motion's joints differ.
    """
    if tuple(motion.dof_names) != tuple(robot.dof_names):
        raise ConfigError(f"{source or motion.title}: the motion's joints differ from robot {robot.name!r}'s "
                          "(map joints by name first)")
    perm = (list(range(robot.num_dofs)) if joint_order is None
            else joint_permutation(robot.dof_names, joint_order, source=joint_order_source))
    model = robot.model
    qpos = robot.qpos_from(motion.root_pos_w, motion.root_quat_w, motion.joint_pos)
    t, nb = qpos.shape[0], model.nbody - 1
    data = scratch_data(model)
    lo, n, (_, o_quat) = mjdata_span(data, "xpos", "xquat")
    (raw,) = kinematics_bytes(model, data, qpos, ((lo, n),))
    pos = np.ascontiguousarray(raw[:, :(nb + 1) * 24].view(np.float64).reshape(t, nb + 1, 3)[:, 1:])
    quat = np.ascontiguousarray(raw[:, o_quat:o_quat + (nb + 1) * 32].view(np.float64).reshape(t, nb + 1, 4)[:, 1:])
    quat = quat_continuity(quat, axis=0)
    dt = motion.dt
    ang = np.stack([angular_velocity_world(quat[:, b], dt) for b in range(nb)], axis=1) if nb else pos * 0
    joint_pos = np.asarray(motion.joint_pos, dtype=np.float64)[:, perm]
    names = tuple(robot.dof_names[i] for i in perm)
    bodies = tuple(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body_{b}"
                   for b in range(1, nb + 1))
    return BodyStates(
        fps=float(motion.fps), joint_names=names, body_names=bodies,
        root_pos_w=np.asarray(motion.root_pos_w, dtype=np.float64),
        root_quat_w=np.asarray(motion.root_quat_w, dtype=np.float64),
        joint_pos=joint_pos, joint_vel=finite_difference(joint_pos, dt),
        body_pos_w=pos, body_quat_w=quat, body_lin_vel_w=finite_difference(pos, dt), body_ang_vel_w=ang,
        metadata=export_metadata(robot, motion, names, source))


def export_metadata(robot: CompiledRobot, motion: RobotMotion, joint_names: Sequence[str],
                    source: str) -> dict[str, Any]:
    """What every export says about itself."""
    return {"tool": "gbc_mj", "tool_version": gbc_mj.__version__, "robot": robot.name,
            "robot_model_hash": robot.model_hash, "source": str(source), "title": motion.title,
            "frames": motion.num_frames, "fps": float(motion.fps), "joint_names": list(joint_names),
            "quaternion_order": "wxyz", "frame": "world, Z up, metres, radians"}


def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def mjlab_arrays(s: BodyStates) -> dict[str, np.ndarray]:
    """The mjlab / BeyondMimic motion npz arrays."""
    return {"fps": np.array([s.fps]), "joint_pos": s.joint_pos, "joint_vel": s.joint_vel,
            "body_pos_w": s.body_pos_w, "body_quat_w": s.body_quat_w, "body_lin_vel_w": s.body_lin_vel_w,
            "body_ang_vel_w": s.body_ang_vel_w, "joint_names": np.array(s.joint_names),
            "body_names": np.array(s.body_names), "metadata": np.array(json.dumps(s.metadata))}


def isaaclab_amp_arrays(s: BodyStates) -> dict[str, np.ndarray]:
    """The IsaacLab humanoid-AMP motion npz arrays."""
    return {"fps": np.array(s.fps), "dof_names": np.array(s.joint_names),
            "body_names": np.array(s.body_names),
            "dof_positions": s.joint_pos, "dof_velocities": s.joint_vel, "body_positions": s.body_pos_w,
            "body_rotations": s.body_quat_w, "body_linear_velocities": s.body_lin_vel_w,
            "body_angular_velocities": s.body_ang_vel_w, "metadata": np.array(json.dumps(s.metadata))}


def csv_text(s: BodyStates) -> str:
    """The retargeted-LAFAN1 layout: per frame root position, root quaternion **xyzw**, joint angles."""
    cols = ["root_x", "root_y", "root_z", "root_qx", "root_qy", "root_qz", "root_qw", *s.joint_names]
    meta = {**s.metadata, "quaternion_order": "xyzw (root_qx, root_qy, root_qz, root_qw)"}
    head = ["# gbc_mj csv export: one row per frame; root position [m], root quaternion in xyzw order "
            "(scalar last), joint positions [rad] in the column order below",
            f"# fps: {s.fps:.17g}", f"# columns: {','.join(cols)}", f"# metadata: {json.dumps(meta)}"]
    q = s.root_quat_w
    rows = np.concatenate((s.root_pos_w, q[:, 1:], q[:, :1], s.joint_pos), axis=1)
    buf = io.StringIO()
    np.savetxt(buf, rows, delimiter=",", fmt="%.17g")
    return "\n".join(head) + "\n" + buf.getvalue()


def write_export(path: str | os.PathLike[str], states: BodyStates, fmt: str) -> Path:
    """Write ``states`` in format ``fmt`` at ``path`` (atomically); returns the path.

    Raises:
        ConfigError: an unknown format (the valid ones listed).
    """
    path = Path(path)
    if fmt == "mjlab":
        atomic_write_bytes(path, _npz_bytes(mjlab_arrays(states)))
    elif fmt == "isaaclab-amp":
        atomic_write_bytes(path, _npz_bytes(isaaclab_amp_arrays(states)))
    elif fmt == "csv":
        atomic_write_bytes(path, csv_text(states).encode("utf-8"))
    else:
        raise ConfigError(f"unknown export format {fmt!r}; valid: {list(FORMATS)}")
    return path


def export_path(pkl: str | os.PathLike[str], fmt: str, out_dir: str | os.PathLike[str] | None = None) -> Path:
    """Where the export of ``pkl`` goes: ``TITLE<suffix>`` beside it, or in ``out_dir``."""
    if fmt not in SUFFIXES:
        raise ConfigError(f"unknown export format {fmt!r}; valid: {list(FORMATS)}")
    pkl = Path(pkl)
    return (pkl.parent if out_dir is None else Path(out_dir)) / (pkl.stem + SUFFIXES[fmt])


def export_motion(robot: CompiledRobot, motion: RobotMotion, out: str | os.PathLike[str], fmt: str, *,
                  source: str = "", joint_order: Sequence[str] | None = None) -> Path:
    """``body_states`` + ``write_export`` for one clip."""
    if fmt not in FORMATS:
        raise ConfigError(f"unknown export format {fmt!r}; valid: {list(FORMATS)}")
    return write_export(out, body_states(robot, motion, joint_order=joint_order, source=source), fmt)


def load_csv(path: str | os.PathLike[str]) -> tuple[dict[str, Any], list[str], np.ndarray]:
    """Read an export CSV back: (metadata, column names, (T, 7 + N) rows)."""
    path = Path(path)
    meta: dict[str, Any] = {}
    cols: list[str] = []
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            if not line.startswith("#"):
                break
            if line.startswith("# columns: "):
                cols = line[len("# columns: "):].strip().split(",")
            elif line.startswith("# metadata: "):
                meta = json.loads(line[len("# metadata: "):])
    return meta, cols, np.loadtxt(path, delimiter=",", comments="#", ndmin=2)
