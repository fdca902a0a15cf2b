"""Checkpoints of the retargeting network: a dict of tensors plus plain metadata, loaded without pickled code.

Layout (``torch.save``): ``{"format": "gbc_mj.pose_transformer", "version": 1, "state_dict": {name: tensor},
"meta": {...}}`` where ``meta`` holds only str/int/float/bool/list/dict values: robot name, compiled model hash, a
kinematic fingerprint (dof names, limits, body tree offsets, mapping), the mapping table, the skeleton rest joints,
the fitted scales, the network config and package versions. ``torch.load(weights_only=True)`` reads it, so a
checkpoint cannot execute arbitrary code. A checkpoint whose kinematic fingerprint differs from the robot's is
refused with :class:`CheckpointError` naming the file.
"""

from __future__ import annotations

import hashlib
import io
import logging
import os
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import torch

import gbc_mj
from gbc_mj.atomic import atomic_write_bytes
from gbc_mj.errors import CheckpointError
from gbc_mj.retarget.network import NetConfig, PoseTransformer, finite_limits
from gbc_mj.robot.model import CompiledRobot

_LOG = logging.getLogger(__name__)
FORMAT = "gbc_mj.pose_transformer"
VERSION = 1


def kinematic_fingerprint(robot: CompiledRobot) -> str:
    """sha256 over what the network's meaning depends on: dof names, limits, body offsets, joint axes, mapping."""
    m = robot.model
    h = hashlib.sha256()
    h.update("\n".join(robot.dof_names).encode())
    for arr in (robot.joint_limits, m.body_pos, m.body_quat, m.body_parentid, m.jnt_axis, m.jnt_pos,
                robot.mapping_body_ids, robot.mapping_offsets, robot.mapping_human_idx):
        a = np.asarray(arr, dtype=np.float64)
        h.update(np.round(a, 6).tobytes())
    return h.hexdigest()[:16]


def _versions() -> dict[str, str]:
    return {"gbc_mj": str(gbc_mj.__version__), "torch": str(torch.__version__), "mujoco": str(mujoco.__version__)}


def make_meta(robot: CompiledRobot, net_cfg: NetConfig, *, scale: float, trans_scale: float, skeleton_rest: np.ndarray,
              extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Plain-data metadata for :func:`save_checkpoint`."""
    mapping = [{"human": str(e.human), "robot": str(e.robot), "offset": [float(v) for v in e.offset],
                "weight": float(e.weight)} for e in robot.spec.mapping]
    meta: dict[str, Any] = {
        "robot": robot.name,
        "model_hash": str(robot.model_hash),
        "kinematic_fingerprint": kinematic_fingerprint(robot),
        "dof_names": list(robot.dof_names),
        "joint_limits": finite_limits(robot.joint_limits).tolist(),  # the squashing box of the network
        "mapping": mapping,
        "skeleton_rest": np.asarray(skeleton_rest, np.float64).tolist(),
        "scale": float(scale),
        "trans_scale": float(trans_scale),
        "net_config": net_cfg.to_dict(),
        "versions": _versions(),
    }
    if extra:
        meta.update(extra)
    return meta


def plain(x: Any) -> Any:
    """Recursively convert numpy scalars/arrays and tuples into JSON-like Python values (weights_only-safe)."""
    if isinstance(x, dict):
        return {str(k): plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return plain(x.tolist())
    return _plain_scalar(x)


def _plain_scalar(x: Any) -> Any:
    """A scalar (numpy or Python) as a plain Python value; anything else as its ``str``."""
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, bool) or x is None:
        return x
    if isinstance(x, str):
        return str(x)  # str subclasses (torch's TorchVersion) are not weights_only-safe
    if isinstance(x, int):
        return int(x)
    if isinstance(x, float):
        return float(x)
    return str(x)


def save_checkpoint(path: str | os.PathLike[str], net: PoseTransformer, meta: dict[str, Any]) -> Path:
    """Write atomically: ``state_dict`` tensors plus plain-data ``meta`` (see :func:`plain`)."""
    sd = {k: v.detach().cpu().clone() for k, v in net.state_dict().items()}
    obj = {"format": FORMAT, "version": VERSION, "state_dict": sd, "meta": plain(meta)}
    buf = io.BytesIO()
    torch.save(obj, buf)
    path = Path(path)
    atomic_write_bytes(path, buf.getvalue())
    return path


def read_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Load and check the layout (no robot check). Raises CheckpointError naming the file."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint file not found")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # corrupt zip, pickle with code, truncated file, ...
        raise CheckpointError(f"{path}: not a readable gbc_mj checkpoint ({type(exc).__name__}: "
                              f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
    if not isinstance(obj, dict) or obj.get("format") != FORMAT or not isinstance(obj.get("state_dict"), dict) \
            or not isinstance(obj.get("meta"), dict):
        raise CheckpointError(f"{path}: not a gbc_mj PoseTransformer checkpoint (expected a dict with format "
                              f"{FORMAT!r}, state_dict and meta)")
    if int(obj.get("version", -1)) > VERSION:
        raise CheckpointError(f"{path}: checkpoint version {obj.get('version')} is newer than supported {VERSION}")
    return obj


def load_checkpoint(path: str | os.PathLike[str], robot: CompiledRobot) -> tuple[PoseTransformer, dict[str, Any]]:
    """Load a network for ``robot``.

    Raises:
        CheckpointError: unreadable/corrupt file, or trained for a different robot (dof names or kinematics).
    """
    obj = read_checkpoint(path)
    meta = obj["meta"]
    if list(meta.get("dof_names", [])) != list(robot.dof_names):
        raise CheckpointError(f"{path}: checkpoint was trained for robot {meta.get('robot')!r} with dofs "
                              f"{len(meta.get('dof_names', []))}; robot {robot.name!r} has different dofs "
                              f"({len(robot.dof_names)}): retrain with `gbc-mj train --robot {robot.name}`")
    fp = kinematic_fingerprint(robot)
    if meta.get("kinematic_fingerprint") != fp:
        raise CheckpointError(f"{path}: checkpoint was trained for a different robot model "
                              f"({meta.get('robot')!r}, fingerprint {meta.get('kinematic_fingerprint')}, this "
                              f"robot {robot.name!r} has {fp}): retrain with `gbc-mj train --robot {robot.name}`")
    if meta.get("model_hash") != str(robot.model_hash):
        _LOG.debug("%s: model hash differs but the kinematics match; loading", path)
    try:
        cfg = NetConfig.from_dict(dict(meta["net_config"]))
        lim = np.asarray(meta["joint_limits"], dtype=np.float64)
        net = PoseTransformer(lim, cfg)
        net.load_state_dict(obj["state_dict"])
    except Exception as exc:
        raise CheckpointError(f"{path}: checkpoint weights do not match its config ({type(exc).__name__}: "
                              f"{str(exc).splitlines()[0]})") from None
    net.eval()
    return net, meta
