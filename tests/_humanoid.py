"""A small humanoid URDF built in code, with the link names chosen by the test (and optional defects).

Roles (the test's names for the links) and the anatomical point each role's origin sits on in the zero pose
(root at the origin, x forward, y left, z up). The names of a naming scheme are free: ``GR1T1`` follows the
Fourier GR1T1 scheme (thigh / shank / upper_arm / lower_arm / hand), ``MEANINGLESS`` calls every link
``link<k>``, so only the tree and the geometry can tell the limbs apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

HIP_Y = 0.1  # [m] the legs' line (hip centre, knee, ankle)
SHOULDER_Y = 0.2  # [m] the arms' line
THIGH = SHANK = 0.35  # [m]
UPPER_ARM = FOREARM = 0.2  # [m]
SHOULDER_Z = 0.35  # [m] above the torso origin
WAIST_Z = 0.05  # [m] torso origin above the pelvis
FOOT_DROP = 0.04  # [m] sole below the ankle
SOLE_X, SOLE_LENGTH = 0.03, 0.2  # [m] sole box centre ahead of the ankle, and its length

# role: (parent role, origin xyz in the parent, joint axis); sides: "{s}" = l / r, "{y}" = +1 / -1.
_SIDE_ROLES = {
    "hip1": ("pelvis", "0 {0.05y} -0.05", "1 0 0"),
    "hip2": ("hip1", f"0 {{{HIP_Y - 0.05}y}} -0.03", "0 0 1"),
    "hip3": ("hip2", "0 0 0", "0 1 0"),
    "knee": ("hip3", f"0 0 {-THIGH}", "0 1 0"),
    "ankle1": ("knee", f"0 0 {-SHANK}", "0 1 0"),
    "ankle2": ("ankle1", "0 0 0", "1 0 0"),
    "sh1": ("torso", f"0 {{0.15y}} {SHOULDER_Z}", "0 1 0"),
    "sh2": ("sh1", f"0 {{{SHOULDER_Y - 0.15}y}} 0", "1 0 0"),
    "sh3": ("sh2", "0 0 -0.05", "0 0 1"),
    "elbow": ("sh3", f"0 0 {-(UPPER_ARM - 0.05)}", "0 1 0"),
    "wrist1": ("elbow", f"0 0 {-FOREARM}", "0 0 1"),
    "wrist2": ("wrist1", "0 0 0", "1 0 0"),
}
_CENTRE_ROLES = {
    "waist": ("pelvis", "0 0 0", "0 0 1"),
    "torso": ("waist", f"0 0 {WAIST_Z}", "1 0 0"),
    "head": ("torso", f"0 0 {SHOULDER_Z + 0.05}", "0 0 1"),
}
# the anatomical point each mapping row should sit on: human joint -> role whose origin is that point
EXPECTED_ROLES = {
    "L_Hip": ("hip2", "hip3"), "L_Knee": ("knee",), "L_Ankle": ("ankle1", "ankle2"),
    "L_Shoulder": ("sh2",), "L_Elbow": ("elbow",), "L_Wrist": ("wrist1", "wrist2"),
}

GR1T1 = {
    "pelvis": "base", "waist": "waist_yaw", "torso": "waist_roll", "head": "head_yaw",
    "hip1": "{s}_thigh_roll", "hip2": "{s}_thigh_yaw", "hip3": "{s}_thigh_pitch", "knee": "{s}_shank_pitch",
    "ankle1": "{s}_foot_pitch", "ankle2": "{s}_foot_roll", "sh1": "{s}_upper_arm_pitch",
    "sh2": "{s}_upper_arm_roll", "sh3": "{s}_upper_arm_yaw", "elbow": "{s}_lower_arm_pitch",
    "wrist1": "{s}_hand_yaw", "wrist2": "{s}_hand_roll",
}
COMMON = {  # other common words and side spellings: femur/tibia/upperarm/forearm, "_l"/"_r" suffixes
    "pelvis": "pelvis", "waist": "waist", "torso": "chest", "head": "neck_head",
    "hip1": "hip_roll_{s}", "hip2": "femur_yaw_{s}", "hip3": "femur_{s}", "knee": "tibia_{s}",
    "ankle1": "ankle_pitch_{s}", "ankle2": "ankle_roll_{s}", "sh1": "clavicle_{s}", "sh2": "upperarm_{s}",
    "sh3": "upperarm_twist_{s}", "elbow": "forearm_{s}", "wrist1": "wrist_yaw_{s}", "wrist2": "palm_{s}",
}
MEANINGLESS = {role: f"link{k + 1}" for k, role in enumerate(("pelvis", "waist", "torso", "head"))}
_SIDE_INDEX = {role: k for k, role in enumerate(("hip1", "hip2", "hip3", "knee", "ankle1", "ankle2", "sh1",
                                                 "sh2", "sh3", "elbow", "wrist1", "wrist2"))}


@dataclass(frozen=True)
class Defects:
    """Deliberate problems for ``gbc-mj robot check``."""

    arm_into_torso: bool = False  # a left upper-arm box reaching into the torso (a self-contact)
    foot_pitch_rad: float = 0.0  # tilt of the left sole box
    continuous_joint: bool = False  # the left elbow without limits
    lift_left_foot_m: float = 0.0  # the left sole this much shorter (the left foot off the floor)


def link_name(scheme: dict[str, str], role: str, side: str | None) -> str:
    """The link name of ``role`` (on ``side`` "l"/"r") in a naming scheme."""
    if scheme is MEANINGLESS:
        if side is None:
            return MEANINGLESS[role]
        return f"link{len(MEANINGLESS) + 1 + _SIDE_INDEX[role] + (0 if side == 'l' else len(_SIDE_INDEX))}"
    name = scheme[role]
    return name if side is None else name.format(s=side)


_BOX = '<collision><origin xyz="{xyz}"/><geometry><box size="{size}"/></geometry></collision>'


def _geom(role: str, d: Defects, side: str) -> str:
    left = side == "l"
    plain = {
        "hip3": _capsule(-0.05, -(THIGH - 0.05), 0.04),
        "knee": _capsule(-0.05, -(SHANK - 0.06), 0.035),
        "elbow": _capsule(-0.04, -(FOREARM - 0.04), 0.025),
        "wrist2": _BOX.format(xyz="0 0 -0.06", size="0.04 0.06 0.08"),
    }
    if role == "ankle2":
        lift = d.lift_left_foot_m if left else 0.0
        pitch = d.foot_pitch_rad if left else 0.0
        return (f'<collision><origin xyz="{SOLE_X} 0 {-(FOOT_DROP - lift - 0.01)}" rpy="0 {pitch} 0"/>'
                f'<geometry><box size="{SOLE_LENGTH} 0.08 0.02"/></geometry></collision>')
    if role == "sh3":
        extra = _BOX.format(xyz="0 -0.09 -0.05", size="0.05 0.12 0.05") if d.arm_into_torso and left else ""
        return _capsule(-0.03, -(UPPER_ARM - 0.09), 0.03) + extra
    return plain.get(role, "")


def _capsule(z0: float, z1: float, r: float) -> str:
    return (f'<collision><origin xyz="0 0 {(z0 + z1) / 2}"/><geometry><cylinder radius="{r}" '
            f'length="{abs(z1 - z0)}"/></geometry></collision>')


def _inertial(mass: float) -> str:
    i = 0.01 * mass
    return (f'<inertial><mass value="{mass}"/><inertia ixx="{i}" iyy="{i}" izz="{i}" ixy="0" ixz="0" '
            'iyz="0"/></inertial>')


def humanoid_urdf(scheme: dict[str, str], defects: Defects = Defects(), *, robot_name: str = "bot") -> str:
    """URDF text of the test humanoid with the link names of ``scheme``."""
    links, joints = [], []
    pelvis = link_name(scheme, "pelvis", None)
    links.append(f'<link name="{pelvis}">{_inertial(5.0)}<collision><geometry><box size="0.15 0.25 0.1"/>'
                 "</geometry></collision></link>")

    def add(role: str, side: str | None, parent: str, frame: tuple[str, str], body: str) -> None:
        name = link_name(scheme, role, side)
        xyz, axis = frame
        links.append(f'<link name="{name}">{_inertial(1.0)}{body}</link>')
        unlimited = role == "elbow" and side == "l" and defects.continuous_joint
        limit = "" if unlimited else '<limit lower="-1.5" upper="1.5" effort="50" velocity="10"/>'
        joints.append(f'<joint name="{name}_joint" type="{"continuous" if unlimited else "revolute"}">'
                      f'<parent link="{parent}"/><child link="{name}"/><origin xyz="{xyz}"/>'
                      f'<axis xyz="{axis}"/>{limit}</joint>')

    for role, (parent, xyz, axis) in _CENTRE_ROLES.items():
        body = ""
        if role == "torso":
            body = _BOX.format(xyz="0 0 0.2", size="0.15 0.22 0.3")
        if role == "head":
            body = ('<collision><origin xyz="0 0 0.1"/><geometry><sphere radius="0.08"/></geometry>'
                    "</collision>")
        add(role, None, link_name(scheme, parent, None), (xyz, axis), body)
    for side, sign in (("l", 1.0), ("r", -1.0)):
        for role, (parent, xyz, axis) in _SIDE_ROLES.items():
            par = link_name(scheme, parent, None if parent in ("pelvis", "torso") else side)
            xyz_s = " ".join(_eval(tok, sign) for tok in xyz.split())
            add(role, side, par, (xyz_s, axis), _geom(role, defects, side))
    return f'<robot name="{robot_name}">' + "".join(links) + "".join(joints) + "</robot>"


def _eval(tok: str, sign: float) -> str:
    if tok.startswith("{") and tok.endswith("y}"):
        return repr(round(float(tok[1:-2]) * sign, 9))
    return tok


def role_points() -> dict[str, np.ndarray]:
    """Zero-pose origin [m] of every left role (root at the origin), from the same table as the URDF."""
    pts: dict[str, np.ndarray] = {"pelvis": np.zeros(3)}
    for role, (parent, xyz, _) in {**_CENTRE_ROLES, **_SIDE_ROLES}.items():
        off = np.array([float(_eval(t, 1.0)) for t in xyz.split()])
        pts[role] = pts[parent] + off
    return pts
