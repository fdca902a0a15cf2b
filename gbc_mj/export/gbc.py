"""The GBC standard data file (``TITLE.pkl``): the one writer and reader of the format (cli-contract.md).

A ``torch.save`` dict of float32 CPU tensors and plain values, loadable with ``torch.load(path, map_location="cpu")``.
Keys (in this order): the spec's ``poses`` [T,66], ``trans``, ``root_orient`` (canonical rotation vector),
``actions`` [T,N], ``lin_vel``, ``lin_vel_orig``, ``ang_vel``, ``ang_vel_world``, ``actions_vel``, ``project_gravity``,
``foot_contact`` [T,F] (float 0/1), ``fps`` (float), ``title``, ``fpath``; the upstream aliases ``feet_contact``,
``name``, ``actions_orig``, ``cyclic_subseq``; and ``foot_contact_sim`` [T,F], ``dof_names``, ``schema_version``,
``robot``, ``source_fps``, ``meta``, plus ``root_quat`` [T,4] (wxyz, Known error C6), ``foot_names`` and, when known,
``keypoint_error_m`` [T,K]. Every derived key is computed here from the motion's primaries
(:func:`gbc_mj.derivatives.derive_kinematics`), so a mirrored or re-grounded motion cannot carry stale keys.

Writes are atomic and byte-deterministic: the dict is serialised into memory (``torch.save`` on a file *path* names
the zip's inner folder after the file stem, which would leak the temporary file name into the bytes), then written
with :func:`gbc_mj.atomic.atomic_write_bytes`.
"""

from __future__ import annotations

import io
import logging
import math
import os
import pickle
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

import gbc_mj
from gbc_mj.atomic import atomic_write_bytes
from gbc_mj.derivatives import derive_kinematics
from gbc_mj.errors import FormatError, InvalidMotion
from gbc_mj.robot.model import CompiledRobot
from gbc_mj.transforms import quat_normalize, quat_to_rotvec, rotvec_to_quat
from gbc_mj.types import RobotMotion

log = logging.getLogger(__name__)

SCHEMA_VERSION = "1.0"
SPEC_KEYS = ("poses", "trans", "root_orient", "actions", "lin_vel", "lin_vel_orig", "ang_vel", "ang_vel_world",
             "actions_vel", "project_gravity", "foot_contact", "fps", "title", "fpath")
ALIAS_KEYS = ("feet_contact", "name", "actions_orig", "cyclic_subseq")
EXTRA_KEYS = ("foot_contact_sim", "dof_names", "schema_version", "robot", "source_fps", "meta")
REQUIRED_KEYS = SPEC_KEYS + ALIAS_KEYS + EXTRA_KEYS
# Minimal upstream file (upstream-gbc-facts §12): what its consumers need.
UPSTREAM_KEYS = ("trans", "root_orient", "actions", "fps")
_SHAPES: dict[str, tuple[str, ...]] = {
    "poses": ("T", "66"), "trans": ("T", "3"), "root_orient": ("T", "3"), "root_quat": ("T", "4"),
    "actions": ("T", "N"), "actions_orig": ("T", "N"), "actions_vel": ("T", "N"), "lin_vel": ("T", "3"),
    "lin_vel_orig": ("T", "3"), "ang_vel": ("T", "3"), "ang_vel_world": ("T", "3"), "project_gravity": ("T", "3"),
    "foot_contact": ("T", "F"), "feet_contact": ("T", "F"), "foot_contact_sim": ("T", "F"),
    "keypoint_error_m": ("T", "K"),
}


def _t(x: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(np.asarray(x, dtype=np.float32)).copy())


def _tool_version() -> str:
    return str(gbc_mj.__version__)


def _plain(x: Any) -> Any:
    """JSON-like plain Python values (numpy scalars/arrays converted), so ``weights_only`` loading accepts them."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    return x


def _robot_name(robot: CompiledRobot, robot_name: str | None, motion: RobotMotion) -> str:
    if robot_name is not None:
        return str(robot_name)
    if isinstance(robot, str):
        return robot
    if robot is not None and getattr(robot, "name", None):
        return str(robot.name)
    return motion.robot


def to_gbc_dict(motion: RobotMotion, robot: CompiledRobot | None = None, *, robot_name: str | None = None,
                extra_meta: dict[str, Any] | None = None) -> dict[str, Any]:
    """The GBC dict of a motion (see the module docstring for the keys).

    Args:
        motion: the final motion (``foot_contact`` computed).
        robot: a ``CompiledRobot`` or a robot name (optional; its name goes in ``robot``); its ``dof_names`` must
            match the motion's when given.
        robot_name: overrides the robot name.
        extra_meta: merged into ``meta`` (JSON-serialisable values: config hash, checks, ...).

    Raises:
        InvalidMotion: ``foot_contact`` was never computed, or the robot's joints differ from the motion's.
    """
    if motion.foot_contact is None:
        raise InvalidMotion(f"{motion.title or 'clip'}: foot_contact is not computed; cannot export")
    names = getattr(robot, "dof_names", None)
    if names is not None and tuple(names) != motion.dof_names:
        raise InvalidMotion(f"{motion.title or 'clip'}: motion dof_names differ from robot {robot.name!r}'s")
    k = derive_kinematics(motion)
    fc = motion.foot_contact.astype(np.float32)
    fcs = motion.foot_contact_sim
    meta: dict[str, Any] = {"tool": "gbc_mj", "tool_version": _tool_version()}
    meta.update(motion.meta)
    if fcs is None:
        meta["foot_contact_sim"] = "not computed (no simulator replay); all zeros"
        fcs = np.zeros_like(fc, dtype=bool)
    if extra_meta:
        meta.update(extra_meta)
    d: dict[str, Any] = {
        "poses": _t(motion.human_pose_aa),
        "trans": _t(motion.root_pos_w),
        "root_orient": _t(quat_to_rotvec(motion.root_quat_w)),
        "actions": _t(motion.joint_pos),
        "lin_vel": _t(k.lin_vel_b),
        "lin_vel_orig": _t(k.lin_vel_w),
        "ang_vel": _t(k.ang_vel_b),
        "ang_vel_world": _t(k.ang_vel_w),
        "actions_vel": _t(k.joint_vel),
        "project_gravity": _t(k.projected_gravity_b),
        "foot_contact": _t(fc),
        "fps": float(motion.fps),
        "title": str(motion.title),
        "fpath": str(motion.fpath),
        "feet_contact": _t(fc),  # separate storage: no aliasing between the two keys
        "name": str(motion.title),
        "actions_orig": _t(motion.joint_pos_raw),
        "cyclic_subseq": None if motion.cyclic_subseq is None else tuple(int(v) for v in motion.cyclic_subseq),
        "foot_contact_sim": _t(np.asarray(fcs, dtype=np.float32)),
        "dof_names": list(motion.dof_names),
        "schema_version": SCHEMA_VERSION,
        "robot": _robot_name(robot, robot_name, motion),
        "source_fps": float(motion.source_fps),
        "meta": _plain(meta),
        "root_quat": _t(motion.root_quat_w),
        "foot_names": list(motion.foot_names),
    }
    if motion.keypoint_error_m is not None:
        d["keypoint_error_m"] = _t(motion.keypoint_error_m)
    return d


def gbc_bytes(d: dict[str, Any]) -> bytes:
    """Serialise a GBC dict with ``torch.save`` into memory (deterministic bytes for identical input)."""
    buf = io.BytesIO()
    torch.save(d, buf)
    return buf.getvalue()


def save_gbc(path: str | os.PathLike[str], motion: RobotMotion, robot: CompiledRobot | None = None, *,
             robot_name: str | None = None, extra_meta: dict[str, Any] | None = None) -> Path:
    """Write ``motion`` as a GBC file at ``path`` atomically (temp file + rename); returns the path."""
    path = Path(path)
    atomic_write_bytes(path, gbc_bytes(to_gbc_dict(motion, robot, robot_name=robot_name, extra_meta=extra_meta)))
    return path


def _load_raw(path: Path) -> Any:
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError:
        pass  # upstream files may hold numpy scalars (e.g. cyclic_subseq from a KD-tree); allow those only
    except (RuntimeError, EOFError, OSError, ValueError) as exc:
        raise FormatError(f"{path}: not a torch.save file ({exc.__class__.__name__}: {exc})") from None
    mu = np._core.multiarray if hasattr(np, "_core") else np.core.multiarray
    safe = [np.dtype, np.ndarray, mu.scalar, mu._reconstruct]
    safe += [type(np.dtype(c)) for c in "bhilqBHILQefdg?"]
    try:
        with torch.serialization.safe_globals(safe):
            return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - anything unreadable is a format error of that file
        raise FormatError(f"{path}: cannot be loaded safely ({exc.__class__.__name__}: {str(exc)[:200]})") from None


def _as_tensor(path: Path, key: str, v: Any) -> torch.Tensor:
    if isinstance(v, np.ndarray):
        v = torch.from_numpy(v)
    if not isinstance(v, torch.Tensor):
        raise FormatError(f"{path}: key {key!r} must be a tensor, got {type(v).__name__}")
    if v.dtype == torch.bool:
        v = v.to(torch.float32)
    if not v.is_floating_point():
        raise FormatError(f"{path}: key {key!r} must be a floating-point tensor, got {v.dtype}")
    if not torch.isfinite(v).all():
        bad = int((~torch.isfinite(v.reshape(v.shape[0], -1))).any(dim=1).nonzero()[0, 0]) if v.ndim else 0
        raise FormatError(f"{path}: key {key!r} has NaN/inf values (first at frame {bad})")
    return v.cpu()


def load_gbc(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Load and check a GBC file (ours or upstream's).

    Checks: required keys (ours: every contract key; a file without ``schema_version`` is read as an upstream file
    and needs only ``trans``, ``root_orient``, ``actions``, ``fps`` and ``feet_contact`` or ``foot_contact``),
    shapes (one T; N and F consistent), floating dtypes, no NaN/inf, fps > 0. Upstream files are normalised:
    ``fps`` float, ``foot_contact``/``feet_contact`` both present, ``title``/``name`` filled from each other or the
    file stem, ``fpath`` "" when absent.

    Raises:
        FormatError: naming the file and the key.
    """
    path = Path(path)
    if not path.is_file():
        raise FormatError(f"{path}: no such file")
    d = _load_raw(path)
    if not isinstance(d, dict):
        raise FormatError(f"{path}: expected a dict of GBC keys, got {type(d).__name__}")
    d = dict(d)
    ours = "schema_version" in d
    if not ("foot_contact" in d or "feet_contact" in d):
        raise FormatError(f"{path}: missing key 'foot_contact' (or upstream 'feet_contact')")
    d.setdefault("foot_contact", d.get("feet_contact"))
    d.setdefault("feet_contact", d["foot_contact"])
    need = REQUIRED_KEYS if ours else UPSTREAM_KEYS
    missing = [k for k in need if k not in d]
    if missing:
        kind = f"schema {d.get('schema_version')}" if ours else "upstream GBC"
        raise FormatError(f"{path}: missing keys {missing} ({kind} file)")
    d["fps"] = _checked_fps(path, d["fps"])
    dims = _check_shapes(path, d)
    if dims.get("T", 0) < 2:
        raise FormatError(f"{path}: needs at least 2 frames, got {dims.get('T', 0)}")
    _check_names_and_cycle(path, d, dims)
    stem = path.stem
    d.setdefault("title", str(d.get("name", stem)))
    d.setdefault("name", d["title"])
    d.setdefault("fpath", "")
    return d


def _checked_fps(path: Path, fps: Any) -> float:
    """The ``fps`` value as a float (a one-element tensor or numpy scalar unwrapped); it must be positive."""
    if isinstance(fps, torch.Tensor) and fps.numel() == 1:
        fps = fps.item()
    if isinstance(fps, np.generic):
        fps = fps.item()
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not math.isfinite(fps) or fps <= 0:
        raise FormatError(f"{path}: key 'fps' must be a positive number, got {fps!r}")
    return float(fps)


def _check_shapes(path: Path, d: dict[str, Any]) -> dict[str, int]:
    """Each array key of ``_SHAPES`` in ``d`` replaced by its checked tensor; returns the sizes (T, N, F, ...)."""
    dims: dict[str, int] = {}
    for key, spec in _SHAPES.items():
        if key not in d or (key == "foot_contact_sim" and d[key] is None):
            continue
        v = _as_tensor(path, key, d[key])
        if v.ndim != len(spec):
            raise FormatError(f"{path}: key {key!r} has shape {tuple(v.shape)}, expected [{', '.join(spec)}]")
        for s, n in zip(spec, v.shape, strict=True):
            if s.isdigit():
                if int(s) != n:
                    raise FormatError(f"{path}: key {key!r} has shape {tuple(v.shape)}, expected [{', '.join(spec)}]")
            elif dims.setdefault(s, n) != n:
                raise FormatError(f"{path}: key {key!r} has {s} = {n}, but other keys have {s} = {dims[s]}")
        d[key] = v
    return dims


def _check_names_and_cycle(path: Path, d: dict[str, Any], dims: dict[str, int]) -> None:
    """``dof_names`` (when present) names the N actions columns; ``cyclic_subseq`` becomes (start, end)."""
    if "dof_names" in d:
        names = d["dof_names"]
        if not isinstance(names, (list, tuple)) or len(names) != dims["N"] or not all(isinstance(n, str)
                                                                                      for n in names):
            raise FormatError(f"{path}: key 'dof_names' must list {dims['N']} joint names (the actions columns)")
    cs = d.get("cyclic_subseq")
    if cs is not None:
        try:
            s, e = (int(v) for v in (cs.tolist() if hasattr(cs, "tolist") else cs))
        except (TypeError, ValueError):
            raise FormatError(f"{path}: key 'cyclic_subseq' must be (start, end) or None, got {cs!r}") from None
        d["cyclic_subseq"] = (s, e)


def gbc_to_motion(d: dict[str, Any], dof_names_expected: Sequence[str] | Any = None) -> RobotMotion:
    """A :class:`RobotMotion` from a loaded GBC dict, joints mapped by name.

    Args:
        d: a dict from :func:`load_gbc`.
        dof_names_expected: the target joint order: a sequence of names, or a ``CompiledRobot`` (its
            ``dof_names``); None keeps the file's order.

    Raises:
        FormatError: names the target needs are missing from the file (listed), or the file has no
            ``dof_names`` and a target order was asked for.
    """
    if dof_names_expected is not None and not isinstance(dof_names_expected, (list, tuple)):
        robot_name = getattr(dof_names_expected, "name", None)
        dof_names_expected = tuple(dof_names_expected.dof_names)
    else:
        robot_name = None
    src_names = d.get("dof_names")
    actions = np.asarray(d["actions"], dtype=np.float64)
    raw = np.asarray(d.get("actions_orig", d["actions"]), dtype=np.float64)
    title = str(d.get("title", d.get("name", "")))
    if src_names is None:
        if dof_names_expected is not None:
            raise FormatError(f"{title}: the file has no 'dof_names', so its joints cannot be mapped by name "
                              f"(upstream files use URDF declaration order)")
        src_names = [f"dof_{i}" for i in range(actions.shape[1])]
    src_names = list(src_names)
    if dof_names_expected is not None:
        want = list(dof_names_expected)
        missing = [n for n in want if n not in src_names]
        if missing:
            raise FormatError(f"{title}: joints missing from the file: {missing} (file has {src_names})")
        idx = [src_names.index(n) for n in want]
        actions, raw, names = actions[:, idx], raw[:, idx], want
    else:
        names = src_names
    if "root_quat" in d:
        quat = quat_normalize(np.asarray(d["root_quat"], dtype=np.float64))
    else:
        quat = rotvec_to_quat(np.asarray(d["root_orient"], dtype=np.float64))
    t = actions.shape[0]
    poses = np.asarray(d["poses"], dtype=np.float64) if "poses" in d else np.zeros((t, 66))
    fc = np.asarray(d["foot_contact"]) > 0.5
    fcs = d.get("foot_contact_sim")
    meta = dict(d.get("meta") or {})
    if "poses" not in d:
        meta["poses"] = "absent in file (zeros)"
    cs = d.get("cyclic_subseq")
    if cs is not None and not 0 <= cs[0] < cs[1] < t:
        meta["cyclic_subseq_in_file"] = list(cs)  # upstream writes (0, 0) when no loop was found
        cs = None
    foot_names = d.get("foot_names") or [f"foot_{i}" for i in range(fc.shape[1])]
    try:
        return RobotMotion(
            robot=str(d.get("robot", robot_name or "")), dof_names=tuple(names), dt=1.0 / float(d["fps"]),
            joint_pos=actions, joint_pos_raw=raw, root_pos_w=np.asarray(d["trans"], dtype=np.float64),
            root_quat_w=quat, human_pose_aa=poses, foot_names=tuple(foot_names), foot_contact=fc,
            foot_contact_sim=None if fcs is None else np.asarray(fcs) > 0.5,
            cyclic_subseq=cs, title=title, fpath=str(d.get("fpath", "")),
            source_fps=float(d.get("source_fps", d["fps"])),
            keypoint_error_m=(np.asarray(d["keypoint_error_m"], dtype=np.float64) if "keypoint_error_m" in d
                              else None),
            meta=meta,
        )
    except InvalidMotion as exc:
        raise FormatError(f"{title}: {exc}") from None
