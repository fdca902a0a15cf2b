"""Checks of a robot model itself (``gbc-mj robot check``), before any motion is retargeted to it.

- **Self-contacts**: MuJoCo's own collision pass (``mj_forward``; the model's contype/conaffinity,
  parent-child filter and contact exclusions apply, as in replay) in the zero pose (``qpos0``) and the default
  standing pose; every robot-robot contact deeper than :data:`CONTACT_TOL_M` is a problem (replay would count
  it as a self-collision in every frame near that pose).
- **Feet flat on the floor** in the default standing pose: each foot's lowest point within
  :data:`FLOOR_TOL_M` of the floor (the standing height puts the lowest foot there, so a foot that floats is
  not level with the other), and the points of its contact geoms within :data:`FLAT_TOL_M` of its lowest point
  spanning at least :data:`FLAT_AREA_FRACTION` of the foot's footprint (a tilted sole touches along an edge or
  a corner).
- **Limits**: every hinge/slide joint limited; missing velocity or effort limits are warnings (the
  ``joint_velocity``/``torque`` checks cannot apply to those joints).
- **Mapping**: limbs without a mapping row (:func:`gbc_mj.robot.registry.unmapped_limbs`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import mujoco
import numpy as np
from scipy.spatial import ConvexHull, QhullError

from gbc_mj.robot.model import CompiledRobot
from gbc_mj.robot.spec import unmapped_limbs, unmapped_message

CONTACT_TOL_M = 1e-4  # [m] deeper robot-robot contacts count (MuJoCo reports touching pairs at dist ~ 0)
FLOOR_TOL_M = 1e-3  # [m] the compiler's standing tolerance (robot.compile.STAND_TOL_M)
FLAT_TOL_M = 2e-3  # [m] sole points this close to the foot's lowest point touch the floor
FLAT_AREA_FRACTION = 0.5  # touching points must span half the footprint (a flat box sole spans all of it)
_RIM_SAMPLES = 16  # points per cylinder rim


@dataclass(frozen=True)
class SelfContact:
    """One robot-robot contact in a checked pose (depth [m] > 0 = penetration)."""

    pose: str  # "zero" or "default"
    body_a: str
    body_b: str
    geom_a: str
    geom_b: str
    depth_m: float


@dataclass(frozen=True)
class FootCheck:
    """One foot in the default standing pose."""

    name: str
    lowest_m: float  # lowest point of its contact geoms above the floor [m]
    support_fraction: float  # share of the footprint spanned by the points touching the floor
    on_floor: bool
    flat: bool


@dataclass(frozen=True)
class RobotCheck:
    """What ``gbc-mj robot check`` found; :attr:`problems` is empty for a clean robot."""

    robot: str
    source: str
    self_contacts: tuple[SelfContact, ...]
    feet: tuple[FootCheck, ...]
    unlimited_joints: tuple[str, ...]
    unmapped_limbs: tuple[str, ...]
    warnings: tuple[str, ...]

    @property
    def problems(self) -> list[str]:
        """One line per problem."""
        out = [
            f"self-contact in the {c.pose} pose: {c.body_a} ({c.geom_a}) and {c.body_b} ({c.geom_b}), "
            f"{c.depth_m * 1000:.1f} mm deep; move or shrink the geoms or add the pair to contact_exclusions"
            for c in self.self_contacts
        ]
        if not self.feet:
            out.append("no feet: add [[feet]] tables (name, body) to the robot config")
        for f in self.feet:
            if not f.on_floor:
                out.append(f"foot {f.name} is {f.lowest_m * 1000:.1f} mm above the floor in the default pose "
                           "(the other foot is lower); adjust default_pose or the sole geometry")
            if not f.flat:
                out.append(f"foot {f.name} is not flat on the floor in the default pose (the touching points "
                           f"span {f.support_fraction:.0%} of its footprint); level the sole (default_pose "
                           "ankle angles or the sole geom's orientation)")
        out += [f"joint {j} has no limits: give it <limit lower upper>" for j in self.unlimited_joints]
        if self.unmapped_limbs:
            out.append(unmapped_message(self.unmapped_limbs))
        return out

    def to_json(self) -> dict[str, Any]:
        """The ``robot check --json`` document."""
        return {
            "robot": self.robot,
            "source": self.source,
            "clean": not self.problems,
            "problems": self.problems,
            "warnings": list(self.warnings),
            "self_contacts": [asdict(c) for c in self.self_contacts],
            "feet": [asdict(f) for f in self.feet],
            "unlimited_joints": list(self.unlimited_joints),
            "unmapped_limbs": list(self.unmapped_limbs),
        }


def _self_contacts(robot: CompiledRobot, qpos: np.ndarray, pose: str) -> list[SelfContact]:
    m = robot.model
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_forward(m, d)
    deepest: dict[tuple[int, int], float] = {}  # one entry per geom pair (a box pair gives several points)
    for c in d.contact[: d.ncon]:
        g1, g2 = sorted((int(c.geom1), int(c.geom2)))
        if robot.floor_geom_id in (g1, g2) or m.geom_bodyid[g1] == 0 or m.geom_bodyid[g2] == 0:
            continue
        if -c.dist > CONTACT_TOL_M:
            deepest[(g1, g2)] = max(deepest.get((g1, g2), 0.0), float(-c.dist))
    return [
        SelfContact(pose, m.body(m.geom_bodyid[g1]).name, m.body(m.geom_bodyid[g2]).name,
                    m.geom(g1).name or f"geom {g1}", m.geom(g2).name or f"geom {g2}", depth)
        for (g1, g2), depth in sorted(deepest.items())
    ]


def geom_points(model: mujoco.MjModel, data: mujoco.MjData, g: int) -> np.ndarray:
    """Points (P, 3) [m, world] on a geom's surface that include its lowest points in any orientation:
    box corners, sphere/capsule/ellipsoid extreme points, cylinder rims, mesh vertices."""
    pos, rot = data.geom_xpos[g], data.geom_xmat[g].reshape(3, 3)
    size = model.geom_size[g]
    t = model.geom_type[g]
    down = np.array([0.0, 0.0, -1.0])
    if t == mujoco.mjtGeom.mjGEOM_BOX:
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
        return pos + (signs * size) @ rot.T
    if t == mujoco.mjtGeom.mjGEOM_SPHERE:
        return (pos + size[0] * down)[None]
    if t == mujoco.mjtGeom.mjGEOM_CAPSULE:
        ends = pos + np.array([[0, 0, -size[1]], [0, 0, size[1]]]) @ rot.T
        return ends + size[0] * down
    if t == mujoco.mjtGeom.mjGEOM_CYLINDER:
        a = np.linspace(0.0, 2 * np.pi, _RIM_SAMPLES, endpoint=False)
        rim = np.stack((size[0] * np.cos(a), size[0] * np.sin(a), np.zeros_like(a)), axis=1)
        local = np.concatenate((rim + [0, 0, -size[1]], rim + [0, 0, size[1]]))
        return pos + local @ rot.T
    if t == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
        # lowest point of x^T A x = 1 (A = R diag(1/s^2) R^T) along -z: x = -A^-1 z / sqrt(z^T A^-1 z)
        a_inv = rot @ np.diag(size**2) @ rot.T
        return (pos + a_inv @ down / np.sqrt(down @ a_inv @ down))[None]
    if t == mujoco.mjtGeom.mjGEOM_MESH:
        mid = model.geom_dataid[g]
        adr, n = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
        local = model.mesh_vert[adr : adr + n]
    else:
        local = np.zeros((1, 3))
    return pos + local @ rot.T


def _area(xy: np.ndarray) -> float:
    if len(xy) < 3:
        return 0.0
    try:
        return float(ConvexHull(xy).volume)  # in 2-D, "volume" is the area
    except QhullError:  # collinear points
        return 0.0


def _extent(xy: np.ndarray) -> float:
    if len(xy) < 2:
        return 0.0
    c = xy - xy.mean(axis=0)
    axis = np.linalg.svd(c, full_matrices=False)[2][0]
    proj = c @ axis
    return float(proj.max() - proj.min())


def _foot(robot: CompiledRobot, d: mujoco.MjData, k: int) -> FootCheck:
    pts = np.concatenate([geom_points(robot.model, d, g) for g in robot.foot_geom_ids[k]])
    low = float(pts[:, 2].min())
    sup = pts[pts[:, 2] <= low + FLAT_TOL_M, :2]
    full = _area(pts[:, :2])
    if full > 0:
        frac = _area(sup) / full
    else:  # a line or point foot (one capsule, one sphere): compare lengths
        ext = _extent(pts[:, :2])
        frac = _extent(sup) / ext if ext > 0 else 1.0
    return FootCheck(robot.foot_names[k], low, round(min(frac, 1.0), 4), abs(low) <= FLOOR_TOL_M,
                     frac >= FLAT_AREA_FRACTION)


def check_robot(robot: CompiledRobot) -> RobotCheck:
    """Run the model checks of the module docstring on a compiled robot."""
    m = robot.model
    zero = np.array(m.qpos0)
    root = slice(m.jnt_qposadr[robot.root_joint_id], m.jnt_qposadr[robot.root_joint_id] + 7)
    zero[root] = robot.default_qpos[root]
    stand = np.array(robot.default_qpos)
    contacts = _self_contacts(robot, zero, "zero") + _self_contacts(robot, stand, "default")
    d = mujoco.MjData(m)
    d.qpos[:] = robot.default_qpos
    mujoco.mj_kinematics(m, d)
    feet = tuple(_foot(robot, d, k) for k in range(len(robot.foot_names)))
    unlimited = tuple(
        n for n, j in zip(robot.dof_names, robot.joint_ids, strict=True) if not m.jnt_limited[j]
    )
    warnings = []
    no_vel = [n for n, v in zip(robot.dof_names, robot.velocity_limits, strict=True) if not np.isfinite(v)]
    no_eff = [n for n, v in zip(robot.dof_names, robot.effort_limits, strict=True) if not np.isfinite(v)]
    if no_vel:
        warnings.append(
            f"no velocity limit for {', '.join(no_vel)}: the joint_velocity check cannot apply to them"
        )
    if no_eff:
        warnings.append(f"no effort limit for {', '.join(no_eff)}: the torque check cannot apply to them")
    return RobotCheck(robot.name, str(robot.spec.source), tuple(contacts), feet, unlimited,
                      tuple(unmapped_limbs(robot.spec)), tuple(warnings))
