"""A BVH file's up axis and length unit, detected from the mapped skeleton and its motion.

Up axis: the median over frames of the vector from the feet (ankles/toes) to the head (or the highest mapped
spine joint) points up whatever the file's convention (Y-up, Z-up, either sign); the rest pose decides only
when the motion never stands (the median vector is short against the body's size). Unit: the skeleton's size
is measured as mean leg length (hip -> knee -> ankle) plus the pelvis -> head path, both sums of bone lengths
and so independent of the rest pose, and compared with the same measure of the built-in 1.70 m skeleton. Of
the usual units (m, cm, mm, inch, CMU's own 1/0.45 inch, feet) the one putting the stature nearest 1.70 m (log
scale) is taken; a body outside 0.9-2.6 m in every unit is refused.
"""

from __future__ import annotations

import numpy as np

from gbc_mj.human.skeleton import REFERENCE_HEIGHT_M, builtin_skeleton
from gbc_mj.smpl_joints import BODY_PARENTS

# Rotations taking each possible up axis of a file onto +Z (world: Z up), the horizontal axes kept
# right-handed.
UP_ROTATIONS: dict[str, np.ndarray] = {
    "z": np.eye(3),
    "-z": np.diag([1.0, -1.0, -1.0]),
    "y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),  # +90° about x
    "-y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),  # -90° about x
    "x": np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]),  # -90° about y
    "-x": np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]),  # +90° about y
}
# Length units [m per file unit]. CMU's ASF "length 0.45" unit is 1/0.45 inch.
# (Decimetres are left out on purpose: a 1.2 m child in CMU units would read as 2.1 m in dm.)
UNITS_M: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "cmu": 0.0254 / 0.45,
                             "ft": 0.3048}
STATURE_RANGE_M = (0.9, 2.6)


def axis_label(v: np.ndarray) -> str:
    """The signed coordinate axis nearest to ``v``: "x", "-x", "y", "-y", "z" or "-z"."""
    i = int(np.argmax(np.abs(v)))
    return ("-" if v[i] < 0 else "") + "xyz"[i]


def _top(joints: dict[int, int]) -> int | None:
    return next((joints[k] for k in (15, 12, 9, 6, 3) if k in joints), None)


def detect_up(pos: np.ndarray, rest: np.ndarray, joints: dict[int, int]) -> tuple[str, list[str]]:
    """The file's up axis from feet -> head in the motion (the rest pose when the motion never stands).

    Args:
        pos: (T, J, 3) joint positions over the clip, file frame and units.
        rest: (J, 3) rest positions, file frame and units.
        joints: SMPL index -> BVH joint index (see :func:`gbc_mj.load.bvh_roles.map_skeleton`).

    Returns:
        (axis label, notes).
    """
    top = _top(joints)
    feet = [joints[k] for k in (7, 8, 10, 11) if k in joints]
    if top is None or not feet:
        return "y", ["no head or feet mapped: the up axis is assumed to be +Y (the BVH default)"]
    rest_v = rest[top] - rest[feet].mean(axis=0)
    motion_v = np.median(pos[:, top] - pos[:, feet].mean(axis=1), axis=0)
    size = float(np.linalg.norm(rest_v))
    notes = []
    v = motion_v
    if np.linalg.norm(motion_v) < 0.3 * size:
        v = rest_v
        notes.append("the motion never stands upright: the up axis is taken from the rest pose")
    label = axis_label(v)
    if abs(v[int(np.argmax(np.abs(v)))]) < 0.7 * np.linalg.norm(v):
        notes.append(
            f"the body leans far from every axis (feet->head {np.round(v / np.linalg.norm(v), 2)}); "
            f"up taken as {label}"
        )
    if axis_label(rest_v) != label and np.linalg.norm(v) >= 0.3 * size:
        notes.append(
            f"the rest pose stands along {axis_label(rest_v)}, the motion along {label}; the motion's "
            "axis is used"
        )
    return label, notes


def _path_length(rest: np.ndarray, parents: list[int], top: int, bottom: int) -> float:
    """Sum of bone lengths from ``bottom`` up to its ancestor ``top`` (0 when ``top`` is not above it)."""
    total, j = 0.0, bottom
    while j != top:
        p = parents[j]
        if p < 0:
            return 0.0
        total += float(np.linalg.norm(rest[j] - rest[p]))
        j = p
    return total


def body_measure(rest: np.ndarray, parents: list[int], joints: dict[int, int]) -> float:
    """Mean hip->knee->ankle length plus the pelvis->head path, summed bone lengths [file units]."""
    legs = [
        _path_length(rest, parents, joints[h], joints[a])
        for h, a in ((1, 7), (2, 8))
        if h in joints and a in joints
    ]
    leg = float(np.mean(legs)) if legs else 0.0
    top = _top(joints)
    spine = _path_length(rest, parents, joints[0], top) if top is not None and 0 in joints else 0.0
    return leg + spine


def _reference_measure(joints: dict[int, int]) -> float:
    """The same measure on the built-in 1.70 m skeleton, with the same SMPL joints present [m]."""
    sk = builtin_skeleton()
    ident = {k: k for k in range(22) if k in joints}
    return body_measure(sk.rest_joints_smpl, list(BODY_PARENTS), ident)


def stature_per_unit(rest: np.ndarray, parents: list[int], joints: dict[int, int]) -> float:
    """Standing height of the skeleton in file units (its body measure scaled by the reference's)."""
    ref = _reference_measure(joints)
    return body_measure(rest, parents, joints) * REFERENCE_HEIGHT_M / ref if ref > 0 else 0.0


def detect_unit(stature_units: float) -> tuple[str, float] | None:
    """The usual unit putting ``stature_units`` nearest 1.70 m, or None when none lands in 0.9-2.6 m."""
    if not (np.isfinite(stature_units) and stature_units > 0):
        return None
    name, scale = min(UNITS_M.items(), key=lambda kv: abs(np.log(stature_units * kv[1] / REFERENCE_HEIGHT_M)))
    lo, hi = STATURE_RANGE_M
    return (name, scale) if lo <= stature_units * scale <= hi else None
