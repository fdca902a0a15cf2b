"""The 22 SMPL+H body joints (SMPL order) with GBC's names, and the 30 hand joints.

Parents are the standard SMPL kinematic tree (upstream-gbc-facts section 4). Index 0 is the pelvis (root).
"""

from __future__ import annotations

from gbc_mj.errors import ConfigError

BODY_JOINT_NAMES: tuple[str, ...] = (
    "Pelvis", "L_Hip", "R_Hip", "Torso", "L_Knee", "R_Knee", "Spine", "L_Ankle", "R_Ankle", "Chest",
    "L_Toe", "R_Toe", "Neck", "L_Thorax", "R_Thorax", "Head", "L_Shoulder", "R_Shoulder", "L_Elbow",
    "R_Elbow", "L_Wrist", "R_Wrist",
)
BODY_PARENTS: tuple[int, ...] = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19)

_FINGERS = ("Index", "Middle", "Pinky", "Ring", "Thumb")
HAND_JOINT_NAMES: tuple[str, ...] = tuple(
    f"{side}_{finger}{k}" for side in ("L", "R") for finger in _FINGERS for k in (1, 2, 3)
)
# Each finger chain hangs off its wrist (20 = L_Wrist, 21 = R_Wrist); joints 22..51.
HAND_PARENTS: tuple[int, ...] = tuple(
    (20 if side == 0 else 21) if k == 0 else 22 + side * 15 + f * 3 + k - 1
    for side in (0, 1) for f in range(5) for k in range(3)
)
ALL_JOINT_NAMES: tuple[str, ...] = BODY_JOINT_NAMES + HAND_JOINT_NAMES
ALL_PARENTS: tuple[int, ...] = BODY_PARENTS + HAND_PARENTS

NUM_BODY_JOINTS = 22  # root + 21
NUM_HAND_JOINTS = 30

# Left/right body pairs (0-based indices into BODY_JOINT_NAMES), used by mirroring on the human side.
BODY_MIRROR_PAIRS: tuple[tuple[int, int], ...] = (
    (1, 2), (4, 5), (7, 8), (10, 11), (13, 14), (16, 17), (18, 19), (20, 21),
)


def body_joint_index(name: str) -> int:
    """Index of a body joint by GBC name (or the standard SMPL name), raising with the valid names."""
    alias = SMPL_NAME_ALIASES.get(name, name)
    try:
        return BODY_JOINT_NAMES.index(alias)
    except ValueError:
        raise ConfigError(
            f"unknown human joint {name!r}; valid: {', '.join(BODY_JOINT_NAMES)}"
        ) from None


SMPL_NAME_ALIASES: dict[str, str] = {
    "pelvis": "Pelvis", "left_hip": "L_Hip", "right_hip": "R_Hip", "spine1": "Torso", "left_knee": "L_Knee",
    "right_knee": "R_Knee", "spine2": "Spine", "left_ankle": "L_Ankle", "right_ankle": "R_Ankle",
    "spine3": "Chest", "left_foot": "L_Toe", "right_foot": "R_Toe", "neck": "Neck", "left_collar": "L_Thorax",
    "right_collar": "R_Thorax", "head": "Head", "left_shoulder": "L_Shoulder", "right_shoulder": "R_Shoulder",
    "left_elbow": "L_Elbow", "right_elbow": "R_Elbow", "left_wrist": "L_Wrist", "right_wrist": "R_Wrist",
}
