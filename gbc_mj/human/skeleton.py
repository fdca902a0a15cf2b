"""The 22-joint SMPL+H body skeleton: rest joint positions in the SMPL body frame, and a built-in licence-free one.

The SMPL body frame is Y up, Z forward, X to the body's left; the rest pose is a T-pose (arms out along ±x, legs
straight down). The built-in skeleton is the project's own: joint heights and widths are fractions of body height
taken from the anthropometric segment-length ratios of Drillis & Contini (1966) as tabulated by Winter,
"Biomechanics and Motor Control of Human Movement" (4th ed., 2009, Fig. 4.1), adapted where SMPL's joint
placement differs from bony landmarks (SMPL's pelvis joint sits above the hip joints, its "foot" joint is the toe
base). It is placed in the SMPL template's coordinates (pelvis at y ≈ -0.22 m) so that AMASS ``trans`` values,
which are calibrated against SMPL's template, put the feet near the floor.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gbc_mj.errors import ConfigError
from gbc_mj.smpl_joints import BODY_PARENTS, HAND_PARENTS, NUM_BODY_JOINTS, NUM_HAND_JOINTS

# Reference body height of the built-in skeleton [m] (Winter's ratios are per unit height).
REFERENCE_HEIGHT_M = 1.70
# SMPL template pelvis joint position [m], so the built-in skeleton shares the template's origin (AMASS trans).
_SMPL_PELVIS_REST = np.array([0.0, -0.223, 0.028])

# Joint heights above the floor as fractions of body height H (standing rest pose).
# Winter Fig. 4.1: ankle 0.039H, knee 0.285H, greater trochanter 0.530H, shoulder 0.818H, chin 0.870H.
_H = {
    "ankle": 0.045,      # SMPL's ankle joint sits a little higher than the malleolus ratio 0.039H
    "toe": 0.015,        # SMPL "foot" joint = toe base, ~2.5 cm above the floor
    "knee": 0.285,       # Winter: knee 0.285H
    "hip": 0.500,        # hip joint centre, ~0.03H below the trochanter (0.530H)
    "pelvis": 0.555,     # SMPL pelvis joint ~0.09 m above the hip joints
    "torso": 0.620,      # SMPL spine1
    "spine": 0.700,      # SMPL spine2
    "chest": 0.735,      # SMPL spine3
    "neck": 0.855,       # between shoulder (0.818H) and chin (0.870H)
    "head": 0.910,       # head joint (skull base / mid-head)
    "collar": 0.800,     # sterno-clavicular region
    "shoulder": 0.818,   # Winter: shoulder 0.818H
}
# Lateral (x) offsets as fractions of H.
_W = {
    "hip": 0.041,        # hip joint centres ~0.14 m apart at 1.70 m (SMPL: ±0.069 m)
    "collar": 0.045,
    "shoulder": 0.105,   # glenohumeral centres (Winter biacromial 0.259H is the outer shoulder width)
    "upper_arm": 0.186,  # Winter: upper arm 0.186H
    "forearm": 0.146,    # Winter: forearm 0.146H
    "toe_fwd": 0.070,    # ankle -> toe base, forward (Winter foot length 0.152H incl. heel and toes)
    "hand": 0.108,       # Winter: hand 0.108H (wrist -> fingertip)
}


@dataclass(frozen=True)
class Skeleton:
    """Rest joint positions of a 22-joint SMPL-topology body.

    Attributes:
        rest_joints_smpl: (22, 3) rest joint positions [m], SMPL body frame (Y up, Z forward, X left), T-pose.
        parents: (22,) parent indices (-1 for the root), SMPL order.
        name: where it came from ("builtin", "model:<file>", "bvh:<file>", ...).
        hand_rest: (30, 3) rest positions of the hand joints [m] or None.
        floor_y: the floor height in the rest frame [m] (sole of the feet standing in the rest pose).
    """

    rest_joints_smpl: np.ndarray
    parents: tuple[int, ...] = BODY_PARENTS
    name: str = "custom"
    hand_rest: np.ndarray | None = None
    floor_y: float | None = field(default=None)

    def __post_init__(self) -> None:
        j = np.array(self.rest_joints_smpl, dtype=np.float64)
        if j.shape != (NUM_BODY_JOINTS, 3) or not np.isfinite(j).all():
            raise ConfigError(f"Skeleton({self.name}): rest_joints_smpl must be finite (22, 3), got {j.shape}")
        j.setflags(write=False)
        object.__setattr__(self, "rest_joints_smpl", j)
        object.__setattr__(self, "parents", tuple(int(p) for p in self.parents))
        if len(self.parents) != NUM_BODY_JOINTS:
            raise ConfigError(f"Skeleton({self.name}): needs 22 parents, got {len(self.parents)}")
        if self.hand_rest is not None:
            h = np.array(self.hand_rest, dtype=np.float64)
            if h.shape != (NUM_HAND_JOINTS, 3):
                raise ConfigError(f"Skeleton({self.name}): hand_rest must be (30, 3), got {h.shape}")
            h.setflags(write=False)
            object.__setattr__(self, "hand_rest", h)
        if self.floor_y is None:
            # Without a foot mesh: the toe-base joint of a standing SMPL body is ~2.5 cm above the sole.
            toe_y = float(min(j[10, 1], j[11, 1]))
            object.__setattr__(self, "floor_y", toe_y - _H["toe"] * self.scale_hint())

    def scale_hint(self) -> float:
        """Rough size relative to the 1.70 m reference body (pelvis-to-ankle leg length ratio)."""
        leg = float(np.linalg.norm(self.rest_joints_smpl[1] - self.rest_joints_smpl[7]))
        ref = (_H["hip"] - _H["ankle"]) * REFERENCE_HEIGHT_M
        return leg / ref if leg > 0 else 1.0

    @property
    def offsets(self) -> np.ndarray:
        """(22, 3) rest bone vectors joint - parent [m] (the root's is its rest position)."""
        j = self.rest_joints_smpl
        out = j.copy()
        p = np.array(self.parents[1:])
        out[1:] = j[1:] - j[p]
        return out

    @property
    def bone_lengths(self) -> np.ndarray:
        """(22,) rest bone lengths [m] (0 for the root)."""
        b = np.linalg.norm(self.offsets, axis=1)
        b[0] = 0.0
        return b

    @property
    def height_m(self) -> float:
        """Approximate standing body height [m]: head joint above the floor / the built-in head ratio."""
        return float(self.rest_joints_smpl[15, 1] - self.floor_y) / _H["head"]

    @property
    def rest_pelvis_height_m(self) -> float:
        """Pelvis joint height above the floor when standing in the rest pose [m]."""
        return float(self.rest_joints_smpl[0, 1] - self.floor_y)

    @property
    def leg_length_m(self) -> float:
        """Mean hip -> knee -> ankle length of both legs [m]."""
        b = self.bone_lengths
        return float(0.5 * (b[4] + b[7] + b[5] + b[8]))

    def scaled(self, factor: float) -> Skeleton:
        """The same skeleton scaled about the SMPL origin by ``factor`` (> 0)."""
        if not (np.isfinite(factor) and factor > 0):
            raise ConfigError(f"Skeleton.scaled: factor must be positive, got {factor!r}")
        hr = None if self.hand_rest is None else self.hand_rest * factor
        return Skeleton(self.rest_joints_smpl * factor, self.parents, f"{self.name}*{factor:.4g}", hr,
                        float(self.floor_y) * factor)

    @classmethod
    def from_motion(cls, motion: object, default: Skeleton | None = None) -> Skeleton:
        """The clip's own skeleton when it carries ``rest_joints_smpl`` (BVH input), else ``default``.

        Args:
            motion: a :class:`gbc_mj.types.HumanMotion`.
            default: the skeleton to use otherwise (the built-in 1.70 m one when None).
        """
        rest = getattr(motion, "rest_joints_smpl", None)
        if rest is not None:
            return cls(np.asarray(rest), BODY_PARENTS, f"motion:{getattr(motion, 'source_path', '')}")
        return default if default is not None else builtin_skeleton()


def _builtin_hand_rest(joints: np.ndarray, h: float) -> np.ndarray:
    """(30, 3) finger joints: chains of three along the arm axis from each wrist, thumb forward."""
    out = np.zeros((NUM_HAND_JOINTS, 3))
    hand = _W["hand"] * h
    # Finger order in HAND_JOINT_NAMES: Index, Middle, Pinky, Ring, Thumb; z spread across the palm [m].
    spread = {0: 0.022, 1: 0.004, 2: -0.030, 3: -0.013, 4: 0.030}
    for side, wrist, sx in ((0, 20, 1.0), (1, 21, -1.0)):
        for f in range(5):
            for k in range(3):
                i = side * 15 + f * 3 + k
                if f == 4:  # thumb: forward and outward from the wrist
                    base = np.array([sx * 0.025, -0.01, 0.03]) * h / REFERENCE_HEIGHT_M
                    step = np.array([sx * 0.02, 0.0, 0.012]) * h / REFERENCE_HEIGHT_M
                else:
                    base = np.array([sx * 0.45 * hand, 0.0, spread[f] * h / REFERENCE_HEIGHT_M])
                    step = np.array([sx * 0.17 * hand, 0.0, 0.0])
                out[i] = joints[wrist] + base + k * step
    assert len(HAND_PARENTS) == NUM_HAND_JOINTS
    return out


def builtin_skeleton(height_m: float = REFERENCE_HEIGHT_M) -> Skeleton:
    """The project's own anthropometric SMPL-topology skeleton for a body of ``height_m``.

    Args:
        height_m: standing body height [m], 0.5..2.5.

    Returns:
        A T-pose :class:`Skeleton` whose pelvis is at the SMPL template position scaled by height/1.70 m,
        with ``floor_y`` the sole height.
    """
    if not (np.isfinite(height_m) and 0.5 <= height_m <= 2.5):
        raise ConfigError(f"builtin_skeleton: height_m must be in [0.5, 2.5] m, got {height_m!r}")
    h = float(height_m)
    s = h / REFERENCE_HEIGHT_M
    pelvis = _SMPL_PELVIS_REST * s
    y0 = pelvis[1] - _H["pelvis"] * h  # floor height in the rest frame

    def at(height: str, x: float = 0.0, z: float = 0.0) -> np.ndarray:
        return np.array([x, y0 + _H[height] * h, pelvis[2] + z])

    hip_x = _W["hip"] * h
    sh_x = _W["shoulder"] * h
    el_x = sh_x + _W["upper_arm"] * h
    wr_x = el_x + _W["forearm"] * h
    toe_z = _W["toe_fwd"] * h
    spine_z = -0.01 * s  # the spine sits slightly behind the pelvis joint
    j = np.stack([
        pelvis,                                   # 0 Pelvis
        at("hip", hip_x),                         # 1 L_Hip
        at("hip", -hip_x),                        # 2 R_Hip
        at("torso", 0.0, spine_z),                # 3 Torso
        at("knee", hip_x),                        # 4 L_Knee
        at("knee", -hip_x),                       # 5 R_Knee
        at("spine", 0.0, spine_z),                # 6 Spine
        at("ankle", hip_x, -0.02 * s),            # 7 L_Ankle
        at("ankle", -hip_x, -0.02 * s),           # 8 R_Ankle
        at("chest", 0.0, spine_z),                # 9 Chest
        at("toe", hip_x, -0.02 * s + toe_z),      # 10 L_Toe
        at("toe", -hip_x, -0.02 * s + toe_z),     # 11 R_Toe
        at("neck", 0.0, spine_z - 0.01 * s),      # 12 Neck
        at("collar", _W["collar"] * h, spine_z),  # 13 L_Thorax
        at("collar", -_W["collar"] * h, spine_z),  # 14 R_Thorax
        at("head", 0.0, spine_z + 0.02 * s),      # 15 Head
        at("shoulder", sh_x, spine_z),            # 16 L_Shoulder
        at("shoulder", -sh_x, spine_z),           # 17 R_Shoulder
        at("shoulder", el_x, spine_z),            # 18 L_Elbow
        at("shoulder", -el_x, spine_z),           # 19 R_Elbow
        at("shoulder", wr_x, spine_z),            # 20 L_Wrist
        at("shoulder", -wr_x, spine_z),           # 21 R_Wrist
    ])
    # Knees straight above the ankles in z so the rest leg is a straight vertical line (simple leg IK).
    j[4, 2] = j[7, 2]
    j[5, 2] = j[8, 2]
    j[1, 2] = j[7, 2]
    j[2, 2] = j[8, 2]
    return Skeleton(j, BODY_PARENTS, "builtin" if h == REFERENCE_HEIGHT_M else f"builtin@{h:.3g}m",
                    _builtin_hand_rest(j, h), float(y0))
