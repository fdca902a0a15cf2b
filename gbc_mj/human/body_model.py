"""Optional user-supplied SMPL+H model file (npz or pkl) for exact rest joints: J = J_regressor · (v_template +
shapedirs · betas).

The model files are licence-bound and never shipped. ``.pkl`` files are read with a restricted unpickler that only
reconstructs numpy arrays and scipy sparse matrices (nothing else can execute); chumpy objects are refused with a
hint to convert the file to npz.
"""

from __future__ import annotations

import os
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gbc_mj.errors import ConfigError
from gbc_mj.human.skeleton import Skeleton
from gbc_mj.smpl_joints import BODY_PARENTS, NUM_BODY_JOINTS, NUM_HAND_JOINTS

_REQUIRED = ("v_template", "shapedirs", "J_regressor", "kintree_table")
# (module, name) pairs the unpickler may construct: numpy arrays/dtypes and scipy sparse containers.
_ALLOWED = {
    ("numpy", "ndarray"), ("numpy", "dtype"), ("numpy.core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "_reconstruct"), ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "scalar"), ("numpy.core.numeric", "_frombuffer"),
    ("numpy._core.numeric", "_frombuffer"), ("_codecs", "encode"),
    ("scipy.sparse._csc", "csc_matrix"), ("scipy.sparse.csc", "csc_matrix"),
    ("scipy.sparse._csr", "csr_matrix"), ("scipy.sparse.csr", "csr_matrix"),
    ("scipy.sparse._coo", "coo_matrix"), ("scipy.sparse.coo", "coo_matrix"),
    ("scipy.sparse._csc", "csc_array"), ("scipy.sparse._csr", "csr_array"),
}


class _SafeUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in _ALLOWED:
            return super().find_class(module, name)
        hint = " (chumpy objects: convert the model to .npz first)" if module.startswith("chumpy") else ""
        raise pickle.UnpicklingError(f"refusing to load {module}.{name}{hint}")


def _dense(x: Any) -> np.ndarray:
    if hasattr(x, "toarray"):
        return np.asarray(x.toarray(), dtype=np.float64)
    return np.asarray(x, dtype=np.float64)


@dataclass(frozen=True)
class BodyModel:
    """The parts of an SMPL+H model needed for rest joints.

    Attributes:
        v_template: (V, 3) template vertices [m], SMPL body frame.
        shapedirs: (V, 3, S) shape blend directions.
        j_regressor: (J, V) joint regressor (dense).
        parents: (J,) parent indices from ``kintree_table`` (-1 for the root).
        path: the source file.
    """

    v_template: np.ndarray
    shapedirs: np.ndarray
    j_regressor: np.ndarray
    parents: tuple[int, ...]
    path: str = ""

    @property
    def num_betas(self) -> int:
        return int(self.shapedirs.shape[2])

    def vertices(self, betas: np.ndarray | None = None) -> np.ndarray:
        """(V, 3) rest vertices [m] for shape ``betas`` (S',) (extra coefficients ignored, missing ones zero)."""
        if betas is None:
            return self.v_template
        b = np.asarray(betas, dtype=np.float64).reshape(-1)[: self.num_betas]
        return self.v_template + np.einsum("vcs,s->vc", self.shapedirs[:, :, : b.shape[0]], b)

    def rest_joints(self, betas: np.ndarray | None = None) -> np.ndarray:
        """(J, 3) rest joints [m]: J_regressor · vertices(betas)."""
        return self.j_regressor @ self.vertices(betas)

    def skeleton(self, betas: np.ndarray | None = None) -> Skeleton:
        """The 22-joint body skeleton (with the hand joints when the model has 52) for ``betas``.

        ``floor_y`` is the lowest vertex (the soles of the T-pose template).
        """
        v = self.vertices(betas)
        j = self.j_regressor @ v
        hands = j[NUM_BODY_JOINTS:NUM_BODY_JOINTS + NUM_HAND_JOINTS] if j.shape[0] >= 52 else None
        return Skeleton(j[:NUM_BODY_JOINTS], BODY_PARENTS, f"model:{Path(self.path).name}", hands,
                        float(v[:, 1].min()))


def load_body_model(path: str | os.PathLike[str]) -> BodyModel:
    """Read an SMPL+H model file (``.npz`` or ``.pkl``) with v_template, shapedirs, J_regressor, kintree_table.

    Raises:
        ConfigError: unreadable file, unsafe pickle content, missing keys or inconsistent shapes.
    """
    p = Path(path)
    try:
        if p.suffix.lower() == ".npz":
            with np.load(p, allow_pickle=False) as z:
                data: dict[str, Any] = {k: z[k] for k in z.files}
        elif p.suffix.lower() == ".pkl":
            with open(p, "rb") as fh:
                data = _SafeUnpickler(fh, encoding="latin1").load()
            if not isinstance(data, dict):
                raise ConfigError(f"{p}: body model pickle holds {type(data).__name__}, expected a dict")
        else:
            raise ConfigError(f"{p}: body model must be .npz or .pkl")
    except (OSError, ValueError, EOFError, pickle.UnpicklingError) as exc:
        raise ConfigError(f"{p}: cannot read body model ({exc})") from None
    missing = [k for k in _REQUIRED if k not in data]
    if missing:
        raise ConfigError(f"{p}: body model lacks {', '.join(missing)}; needs {', '.join(_REQUIRED)}")
    v = _dense(data["v_template"])
    sd = _dense(data["shapedirs"])
    jr = _dense(data["J_regressor"])
    kt = np.asarray(data["kintree_table"]).astype(np.int64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ConfigError(f"{p}: v_template has shape {v.shape}, expected (V, 3)")
    if sd.ndim == 2:
        sd = sd[:, :, None]
    if sd.shape[:2] != v.shape:
        raise ConfigError(f"{p}: shapedirs has shape {sd.shape}, expected ({v.shape[0]}, 3, S)")
    if jr.ndim != 2 or jr.shape[1] != v.shape[0] or jr.shape[0] < NUM_BODY_JOINTS:
        raise ConfigError(f"{p}: J_regressor has shape {jr.shape}, expected (J >= 22, {v.shape[0]})")
    parents = kt[0] if kt.ndim == 2 else kt
    parents = np.where(parents > jr.shape[0], -1, parents)  # SMPL stores the root's parent as 2**32 - 1
    parents[0] = -1
    if tuple(int(x) for x in parents[:NUM_BODY_JOINTS]) != BODY_PARENTS:
        raise ConfigError(f"{p}: kintree_table does not have the SMPL body tree; got {parents[:22].tolist()}")
    return BodyModel(v, sd, jr, tuple(int(x) for x in parents), str(p))
