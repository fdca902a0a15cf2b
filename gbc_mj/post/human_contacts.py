"""Stance labels of the human source clip, computed once per clip for the contact fix.

Source-side contacts are cleaner than the robot's (ProtoMotions' practice): the SMPL ankle (heel side) and toe
points of each foot, from a forward kinematics of the leg joints alone, get the speed + height rule of
:func:`gbc_mj.post.contacts.kinematic_contacts` each. Only speeds and heights are used, which are invariant to the
heading normalisation the robot motion goes through. Speeds and heights are scaled to the robot by the shape
fit's scale; heights are above each point's own stance level over the clip's robust floor. Gaps between stance
phases where the body does not fall freely are bridged (:func:`_fill_nonballistic_gaps`). Feet are in the robot's
foot order, left then right.
"""

from __future__ import annotations

import math

import numpy as np

from gbc_mj import rowops
from gbc_mj.derivatives import finite_difference
from gbc_mj.errors import ConfigError
from gbc_mj.human.skeleton import Skeleton, builtin_skeleton
from gbc_mj.post.contacts import ContactConfig, kinematic_contacts
from gbc_mj.smpl_joints import BODY_PARENTS, body_joint_index
from gbc_mj.transforms import rotvec_to_quat
from gbc_mj.types import HumanContacts, HumanMotion

_HUMAN_FEET = (("L_Ankle", "L_Toe"), ("R_Ankle", "R_Toe"))  # robot foot order: left, right (robot.foot_names)


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (T, 4) wxyz quaternions (explicit components: no np.cross axis shuffling)."""
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.stack((aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw), axis=1)


def _qrot(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate the constant vector v (3,) by (T, 4) unit wxyz quaternions -> (T, 3)."""
    w, x, y, z = q.T
    vx, vy, vz = v
    tx, ty, tz = 2.0 * (y * vz - z * vy), 2.0 * (z * vx - x * vz), 2.0 * (x * vy - y * vx)
    return np.stack((vx + w * tx + y * tz - z * ty, vy + w * ty + z * tx - x * tz, vz + w * tz + x * ty - y * tx),
                    axis=1)


_LEG_JOINTS = ("Pelvis", "L_Hip", "R_Hip", "L_Knee", "R_Knee", "L_Ankle", "R_Ankle", "L_Toe", "R_Toe")


def _leg_fk(human: HumanMotion, rest: np.ndarray) -> np.ndarray:
    """World positions (T, 9, 3) of the SMPL leg joints ``_LEG_JOINTS`` (same semantics as
    :func:`gbc_mj.human.fk.human_fk`, restricted to pelvis -> hips -> knees -> ankles -> toes)."""
    idx = [body_joint_index(n) for n in _LEG_JOINTS]
    aa = np.concatenate((np.asarray(human.root_orient_aa, dtype=np.float64)[:, None, :],
                         np.asarray(human.pose_body_aa, dtype=np.float64).reshape(human.num_frames, 21, 3)
                         [:, [i - 1 for i in idx[1:]]]), axis=1)
    local = rotvec_to_quat(aa)  # (T, 9, 4)
    qmul, qrot = _qmul, _qrot
    t = local.shape[0]
    pos = np.empty((t, len(idx), 3))
    quat = np.empty((t, len(idx), 4))
    pos[:, 0] = rest[0] + np.asarray(human.trans_w, dtype=np.float64)
    quat[:, 0] = local[:, 0]
    for k in range(1, len(idx)):
        pk = idx.index(BODY_PARENTS[idx[k]])
        quat[:, k] = qmul(quat[:, pk], local[:, k])
        pos[:, k] = pos[:, pk] + qrot(quat[:, pk], rest[idx[k]] - rest[idx[pk]])
    return pos


def human_contacts(human: HumanMotion, scale: float, contacts: ContactConfig | None = None, *,
                   flight_tol_mps2: float = 3.0) -> HumanContacts:
    """The stance labels of a human clip, measured at the robot's size.

    Args:
        human: the source clip (SMPL layout).
        scale: the human -> robot scale of the shape fit (``ShapeFit.scale``): speeds and heights are compared
            with the robot-sized thresholds of ``contacts``.
        contacts: the speed + height rule (the post stage's :class:`ContactConfig`).
        flight_tol_mps2: a gap between stance phases is a flight only where the pelvis falls freely (its
            vertical acceleration within this of -g).

    Raises:
        ConfigError: ``scale`` is not a positive number.
    """
    if not (math.isfinite(scale) and scale > 0):
        raise ConfigError(f"human_contacts: scale must be a positive number, got {scale!r}")
    cfg = contacts or ContactConfig()
    dt = human.dt
    sk = Skeleton.from_motion(human, builtin_skeleton())
    rest = sk.rest_joints_smpl
    pos = _leg_fk(human, rest)
    pts, rest_h, pitch = [], [], []
    for a, t in _HUMAN_FEET:
        ia, it = _LEG_JOINTS.index(a), _LEG_JOINTS.index(t)
        ra, rt = rest[body_joint_index(a)], rest[body_joint_index(t)]
        pts.append((pos[:, ia], pos[:, it]))
        rest_h.append((ra[1] - sk.floor_y, rt[1] - sk.floor_y))
        d = pos[:, it] - pos[:, ia]
        d_rest = rt - ra
        el = np.arctan2(d[:, 2], rowops.norm(d[:, :2]))
        el0 = math.atan2(d_rest[1], math.hypot(d_rest[0], d_rest[2]))
        pitch.append(el - el0)
    z = np.array([[p[0][:, 2], p[1][:, 2]] for p in pts])  # (2 feet, 2 points, T) [m]
    rh = np.array(rest_h)  # (2, 2) each point's height above the sole when standing in the rest pose
    # The floor: the robust low level of all points less their standing heights (as the loader's floor).
    floor = float(np.percentile((z - rh[..., None]).min(axis=(0, 1)), 5.0))
    # Each point's own stance level: where it rests when slow. Real mocap puts the ankle marker 1-3 cm higher
    # in stance than the rest pose says (heel-strike pitch, soft tissue, marker placement), which made the
    # rest-height rule label heel strikes late and leave walks without double support. The level is capped at
    # the rest-pose expectation + the off threshold, so a foot held up all clip never becomes "stance".
    level = np.empty((2, 2))
    for f in range(2):
        for k in range(2):
            v = rowops.norm(finite_difference(pts[f][k], dt))
            slow = v < cfg.speed_on_mps
            zz = z[f, k][slow] if slow.sum() >= 3 else z[f, k]
            expect = floor + rh[f, k]
            level[f, k] = min(float(np.percentile(zz, 10.0)), expect + cfg.height_off_m / scale)
    heights = (z - level[..., None]) * scale
    heel = kinematic_contacts(np.stack([p[0] for p in pts], 1) * scale, heights[:, 0].T, dt, cfg)
    toe = kinematic_contacts(np.stack([p[1] for p in pts], 1) * scale, heights[:, 1].T, dt, cfg)
    _fill_nonballistic_gaps(heel, toe, heights, pos[:, 0, 2], dt, tol_mps2=flight_tol_mps2)
    return HumanContacts(heel=heel, toe=toe, foot_pitch_rad=np.stack(pitch, axis=1), scale=float(scale))


def _fill_nonballistic_gaps(heel: np.ndarray, toe: np.ndarray, heights: np.ndarray, pelvis_z: np.ndarray,
                            dt: float, *, tol_mps2: float) -> None:
    """Frames with no foot in stance are a flight only if the body falls freely there.

    Between two stance phases, a run of frames without any stance label whose human pelvis vertical
    acceleration (the median over the run: take-off and landing frames at its ends push upwards even in a real
    flight) departs from -g by more than ``tol_mps2`` cannot be a flight (a walk's
    double support, where the centre of mass is lowest and accelerates upwards, mislabelled by noisy speed or
    height gates). In those frames the lower foot (by its lower point) is put in stance, heel or toe, whichever
    is lower. In a free-falling run only its frames whose own acceleration is off free fall are (take-off and
    landing frames that the speed gate dropped: the body is pushed, so a foot supports it). In place on
    ``heel``/``toe`` (T, 2); ``heights`` (2 feet, heel/toe, T) [m].
    """
    air = ~(heel | toe).any(axis=1)
    if not air.any():
        return
    acc = finite_difference(finite_difference(pelvis_z, dt), dt)
    for s, e in rowops.true_runs(air):
        if s == 0 or e == air.size:
            continue  # a clip that starts or ends in the air: nothing to bridge
        free_fall = abs(float(np.median(acc[s:e])) + 9.81) <= tol_mps2
        for t in range(s, e):
            if free_fall and acc[t] <= -9.81 + tol_mps2:
                continue  # a real flight frame: the body falls freely
            low = heights[:, :, t]  # (2 feet, heel/toe)
            f = int(np.argmin(low.min(axis=1)))
            (heel if low[f, 0] <= low[f, 1] else toe)[t, f] = True
