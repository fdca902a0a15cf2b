"""BVH motions -> :class:`gbc_mj.types.HumanMotion` in SMPL layout (Z up, metres).

Steps: parse the hierarchy and frames (any channel order per joint), detect the unit from the skeleton height,
run the BVH's own FK, rotate Y-up to Z-up (+90° about x), then map the BVH joints onto the 22 SMPL joints by name
and re-express the rotations relative to SMPL's T-pose rest: for every SMPL joint k with a BVH driver joint D,
Q_k(t) = G_D(t) · G_D,restᵀ · A_k · W, where W is the upright body frame of the BVH rest pose (SMPL body axes in
the world) and A_k the rotation turning SMPL's rest bone direction onto the BVH rest bone direction. The SMPL
skeleton's global bone directions then match the BVH's in every frame whatever the BVH rest pose (T- or A-pose,
splayed legs). The clip carries ``rest_joints_smpl``: a T-pose skeleton with the BVH's bone lengths, so its FK
reproduces the BVH joint positions.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gbc_mj.errors import InvalidMotion
from gbc_mj.human.joints import BODY_JOINT_NAMES, BODY_PARENTS
from gbc_mj.human.skeleton import REFERENCE_HEIGHT_M, builtin_skeleton
from gbc_mj.io.resample import resample_motion
from gbc_mj.transforms import mat_to_rotvec
from gbc_mj.types import HumanMotion

_LOG = logging.getLogger(__name__)

_R_YUP_TO_ZUP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # +90° about x: y -> z
_AXIS = {"x": 0, "y": 1, "z": 2}

# SMPL joint -> BVH joint name, per naming convention (matched case-insensitively, "mixamorig:" stripped).
_SIDES = ("L", "Left"), ("R", "Right")
CMU_MAX_MAP: dict[str, str] = {"Pelvis": "Hips", "Torso": "lowerback", "Spine": "Chest", "Chest": "Chest2",
                               "Neck": "Neck", "Head": "Head"}
CMU_DAZ_MAP: dict[str, str] = {"Pelvis": "Hips", "Torso": "LowerBack", "Spine": "Spine", "Chest": "Spine1",
                               "Neck": "Neck", "Head": "Head"}
LAFAN1_MAP: dict[str, str] = {"Pelvis": "Hips", "Torso": "Spine", "Spine": "Spine1", "Chest": "Spine2",
                              "Neck": "Neck", "Head": "Head"}
for _s, _b in _SIDES:
    CMU_MAX_MAP.update({f"{_s}_Hip": f"{_b}Hip", f"{_s}_Knee": f"{_b}Knee", f"{_s}_Ankle": f"{_b}Ankle",
                        f"{_s}_Toe": f"{_b}Toe", f"{_s}_Thorax": f"{_b}Collar", f"{_s}_Shoulder": f"{_b}Shoulder",
                        f"{_s}_Elbow": f"{_b}Elbow", f"{_s}_Wrist": f"{_b}Wrist"})
    _limbs = {f"{_s}_Hip": f"{_b}UpLeg", f"{_s}_Knee": f"{_b}Leg", f"{_s}_Ankle": f"{_b}Foot",
              f"{_s}_Thorax": f"{_b}Shoulder", f"{_s}_Shoulder": f"{_b}Arm", f"{_s}_Elbow": f"{_b}ForeArm",
              f"{_s}_Wrist": f"{_b}Hand"}
    CMU_DAZ_MAP.update(_limbs | {f"{_s}_Toe": f"{_b}ToeBase"})
    LAFAN1_MAP.update(_limbs | {f"{_s}_Toe": f"{_b}Toe"})
NAME_MAPS: dict[str, dict[str, str]] = {"cmu": CMU_MAX_MAP, "cmu_daz": CMU_DAZ_MAP, "lafan1": LAFAN1_MAP}
_REQUIRED = ("Pelvis", "L_Hip", "R_Hip", "L_Knee", "R_Knee", "L_Ankle", "R_Ankle")
# SMPL joints whose rest frame is the body's own (several children with fixed anatomical offsets).
_FRAME_JOINTS = (0, 9)
_LEAF_DIR = {15: (0.0, 1.0, 0.0), 20: (1.0, 0.0, 0.0), 21: (-1.0, 0.0, 0.0), 10: (0.0, 0.0, 1.0),
             11: (0.0, 0.0, 1.0)}


@dataclass(frozen=True)
class BvhConfig:
    """BVH import settings.

    Attributes:
        units: "auto" (from the rest skeleton height), "m", "cm", "mm", "inch", or a scale factor to metres.
        name_map: SMPL joint name -> BVH joint name overrides; None = detect the convention (cmu/cmu_daz/lafan1).
        convention: "auto" or one of ``NAME_MAPS``.
    """

    units: str | float = "auto"
    name_map: dict[str, str] | None = None
    convention: str = "auto"
    max_fps: float = 2000.0  # same plausibility bound as AMASS input [Hz]


@dataclass
class _Joint:
    name: str
    parent: int
    offset: np.ndarray
    channels: list[str]
    end_site: np.ndarray | None = None
    children: list[int] = field(default_factory=list)


@dataclass
class BvhData:
    """A parsed BVH file (BVH units and frame)."""

    joints: list[_Joint]
    frame_time: float
    frames: np.ndarray  # (T, C) channel values

    @property
    def names(self) -> list[str]:
        return [j.name for j in self.joints]


def _parse(path: Path, *, header_only: bool = False) -> BvhData:
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InvalidMotion(f"{path}: cannot read BVH file ({exc})") from None
    lines = text.splitlines()
    tok: list[tuple[str, int]] = []
    li = 0
    while li < len(lines):
        s = lines[li].strip()
        if s.upper() == "MOTION":
            break
        tok += [(w, li + 1) for w in s.replace("{", " { ").replace("}", " } ").split()]
        li += 1
    else:
        raise InvalidMotion(f"{path}: no MOTION section (not a BVH file?)")
    if not tok or tok[0][0].upper() != "HIERARCHY":
        raise InvalidMotion(f"{path}: does not start with HIERARCHY")
    joints: list[_Joint] = []
    stack: list[int] = []
    i = 1
    pending_end = False

    def need(k: int, what: str) -> list[str]:
        if i + k > len(tok):
            raise InvalidMotion(f"{path}: truncated hierarchy (expected {what})")
        return [t for t, _ in tok[i:i + k]]

    try:
        while i < len(tok):
            w, ln = tok[i]
            u = w.upper()
            if u in ("ROOT", "JOINT"):
                (name,) = need(2, "a joint name")[1:]
                joints.append(_Joint(name, stack[-1] if stack else -1, np.zeros(3), []))
                if stack:
                    joints[stack[-1]].children.append(len(joints) - 1)
                i += 2
                if tok[i][0] != "{":
                    raise InvalidMotion(f"{path}:{tok[i][1]}: expected '{{' after joint {name}")
                stack.append(len(joints) - 1)
                i += 1
            elif u == "END":
                pending_end = True
                i += 2  # "End Site"
                if tok[i][0] != "{":
                    raise InvalidMotion(f"{path}:{tok[i][1]}: expected '{{' after End Site")
                i += 1
            elif u == "OFFSET":
                vals = np.array([float(v) for v in need(4, "3 offset values")[1:]])
                if pending_end:
                    joints[stack[-1]].end_site = vals
                else:
                    joints[stack[-1]].offset = vals
                i += 4
            elif u == "CHANNELS":
                n = int(need(2, "a channel count")[1])
                chans = need(2 + n, f"{n} channel names")[2:]
                for c in chans:
                    if c.lower() not in ("xposition", "yposition", "zposition", "xrotation", "yrotation",
                                         "zrotation"):
                        raise InvalidMotion(f"{path}:{ln}: unknown channel {c!r}; valid: X/Y/Z position/rotation")
                joints[stack[-1]].channels = [c.lower() for c in chans]
                i += 2 + n
            elif w == "}":
                if pending_end:
                    pending_end = False
                else:
                    stack.pop()
                i += 1
            else:
                raise InvalidMotion(f"{path}:{ln}: unexpected token {w!r} in HIERARCHY")
    except (ValueError, IndexError) as exc:
        raise InvalidMotion(f"{path}: malformed HIERARCHY ({exc})") from None
    if not joints or stack:
        raise InvalidMotion(f"{path}: unbalanced braces or no joints in HIERARCHY")
    n_ch = sum(len(j.channels) for j in joints)
    head = [lines[k].strip() for k in range(li + 1, min(li + 3, len(lines)))]
    try:
        n_frames = int(head[0].split(":")[1])
        frame_time = float(head[1].split(":")[1])
    except (IndexError, ValueError):
        raise InvalidMotion(f"{path}: MOTION needs 'Frames: N' and 'Frame Time: dt' lines") from None
    if header_only:
        return BvhData(joints, frame_time, np.zeros((n_frames, 0)))
    rows = [r for r in lines[li + 3:] if r.strip()]
    if len(rows) < n_frames:
        raise InvalidMotion(f"{path}: truncated MOTION data: {len(rows)} of {n_frames} frames present")
    try:
        data = np.array([[float(v) for v in r.split()] for r in rows[:n_frames]], dtype=np.float64)
    except ValueError as exc:
        raise InvalidMotion(f"{path}: non-numeric or ragged MOTION data ({exc})") from None
    if data.ndim != 2 or data.shape[1] != n_ch:
        raise InvalidMotion(f"{path}: MOTION rows have {data.shape[-1] if data.ndim == 2 else '?'} values, the "
                            f"hierarchy declares {n_ch} channels")
    return BvhData(joints, frame_time, data)


def bvh_header_info(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Cheap summary: {"frames", "frame_time", "channels", "joints"} from the header only."""
    d = _parse(Path(path), header_only=True)
    return {"frames": d.frames.shape[0], "frame_time": d.frame_time,
            "channels": sum(len(j.channels) for j in d.joints), "joints": d.names}


def _axis_mats(axis: int, ang: np.ndarray) -> np.ndarray:
    c, s = np.cos(ang), np.sin(ang)
    m = np.zeros(ang.shape + (3, 3))
    a, b = (axis + 1) % 3, (axis + 2) % 3
    m[..., axis, axis] = 1.0
    m[..., a, a], m[..., a, b], m[..., b, a], m[..., b, b] = c, -s, s, c
    return m


def bvh_fk(d: BvhData) -> tuple[np.ndarray, np.ndarray]:
    """BVH-frame FK: global positions (T, J, 3) and rotation matrices (T, J, 3, 3), BVH units.

    Rotation channels compose in the listed order (``Zrotation Xrotation Yrotation`` = Rz·Rx·Ry, intrinsic);
    position channels replace the joint's offset.
    """
    t = d.frames.shape[0]
    nj = len(d.joints)
    pos = np.zeros((t, nj, 3))
    rot = np.zeros((t, nj, 3, 3))
    col = 0
    for j, jt in enumerate(d.joints):
        local_r = np.broadcast_to(np.eye(3), (t, 3, 3)).copy()
        local_t = np.broadcast_to(jt.offset, (t, 3)).copy()
        for c in jt.channels:
            v = d.frames[:, col]
            col += 1
            ax = _AXIS[c[0]]
            if c.endswith("position"):
                local_t[:, ax] = v
            else:
                local_r = local_r @ _axis_mats(ax, np.deg2rad(v))
        if jt.parent < 0:
            pos[:, j], rot[:, j] = local_t, local_r
        else:
            pr = rot[:, jt.parent]
            rot[:, j] = pr @ local_r
            pos[:, j] = pos[:, jt.parent] + np.einsum("tij,tj->ti", pr, local_t)
    return pos, rot


def _rest_positions(d: BvhData) -> np.ndarray:
    p = np.zeros((len(d.joints), 3))
    for j, jt in enumerate(d.joints):
        p[j] = jt.offset if jt.parent < 0 else p[jt.parent] + jt.offset
    return p


def _unit_scale(d: BvhData, rest: np.ndarray, units: str | float, path: Path) -> tuple[float, list[str]]:
    if not isinstance(units, str):
        return float(units), []
    fixed = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254}
    if units in fixed:
        return fixed[units], []
    if units != "auto":
        raise InvalidMotion(f"{path}: units {units!r}; valid: auto, m, cm, mm, inch or a number")
    ends = [rest[j] + jt.end_site for j, jt in enumerate(d.joints) if jt.end_site is not None]
    pts = np.concatenate((rest, np.array(ends).reshape(-1, 3)))
    h = float(pts[:, 1].max() - pts[:, 1].min())  # rest skeleton height along Y (joints + end sites)
    # A standing adult's joint skeleton spans ~1.5-1.9 m (floor to head end site).
    for scale, lo, hi in ((1.0, 0.5, 3.0), (0.01, 50.0, 300.0), (0.001, 500.0, 3000.0)):
        if lo <= h <= hi:
            return scale, []
    if h <= 0:
        raise InvalidMotion(f"{path}: the rest skeleton has zero height; cannot infer its units")
    return REFERENCE_HEIGHT_M / h, [f"unknown BVH units (rest height {h:.3g}); scaled to {REFERENCE_HEIGHT_M} m"]


def _resolve_map(names: list[str], cfg: BvhConfig, path: Path) -> dict[int, int]:
    norm = {n.split(":")[-1].lower(): i for i, n in enumerate(names)}
    if cfg.convention != "auto":
        if cfg.convention not in NAME_MAPS:
            raise InvalidMotion(f"{path}: BVH convention {cfg.convention!r}; valid: auto, {', '.join(NAME_MAPS)}")
        cands = [cfg.convention]
    else:
        cands = list(NAME_MAPS)
    best: dict[str, str] = {}
    for c in cands:  # the convention matching the most names wins (ties: the order of NAME_MAPS)
        m = NAME_MAPS[c]
        if sum(v.lower() in norm for v in m.values()) > sum(v.lower() in norm for v in best.values()):
            best = m
    mapping = dict(best) | dict(cfg.name_map or {})
    out: dict[int, int] = {}
    for k, smpl in enumerate(BODY_JOINT_NAMES):
        b = mapping.get(smpl)
        if b is not None and b.split(":")[-1].lower() in norm:
            out[k] = norm[b.split(":")[-1].lower()]
    missing = [n for n in _REQUIRED if BODY_JOINT_NAMES.index(n) not in out]
    if missing:
        raise InvalidMotion(f"{path}: BVH joints for SMPL {', '.join(missing)} not found; BVH joints: "
                            f"{', '.join(names)} (pass BvhConfig.name_map to map them)")
    return out


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 1e-9 else v * 0.0


def _align(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Minimal rotation matrix turning direction a onto direction b (identity if either is ~0)."""
    a, b = _unit(a), _unit(b)
    if not a.any() or not b.any():
        return np.eye(3)
    v = np.cross(a, b)
    c = float(a @ b)
    if c < -1 + 1e-9:  # opposite: rotate π about any axis perpendicular to a
        p = _unit(np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0]))
        return 2 * np.outer(p, p) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)


def _descendant_dir(d: BvhData, rest_w: np.ndarray, j: int) -> np.ndarray:
    """Rest direction (world) from joint j to its first descendant at a distinct position, or its end site."""
    todo = list(d.joints[j].children)
    while todo:
        c = todo.pop(0)
        v = rest_w[c] - rest_w[j]
        if np.linalg.norm(v) > 1e-6:
            return v
        todo = list(d.joints[c].children) + todo
    es = d.joints[j].end_site
    return _R_YUP_TO_ZUP @ es if es is not None else np.zeros(3)


def bvh_to_smpl(d: BvhData, cfg: BvhConfig, path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                    np.ndarray, list[str]]:
    """Map a parsed BVH onto SMPL: (root_orient (T,3), pose_body (T,21,3), trans (T,3), rest (22,3), notes)."""
    rest_b = _rest_positions(d)
    scale, notes = _unit_scale(d, rest_b, cfg.units, path)
    pos_b, rot_b = bvh_fk(d)
    ru = _R_YUP_TO_ZUP
    pos_w = np.einsum("ij,tkj->tki", ru, pos_b * scale)
    rot_w = ru @ rot_b @ ru.T  # global rotation in the Z-up world, relative to the (upright) rest frame
    rest_w = (ru @ (rest_b * scale).T).T
    bmap = _resolve_map(d.names, cfg, path)
    parents_b = [j.parent for j in d.joints]

    # Upright body frame of the BVH rest pose: SMPL body axes (x left, y up, z forward) in the world.
    left = _unit(rest_w[bmap[1]] - rest_w[bmap[2]])
    top = next((bmap[k] for k in (12, 15, 9, 6, 3) if k in bmap), None)
    up = _unit(rest_w[top] - rest_w[bmap[0]]) if top is not None else np.array([0.0, 0.0, 1.0])
    up = _unit(up - (up @ left) * left)
    w = np.column_stack((left, up, np.cross(left, up)))

    canon = builtin_skeleton()
    c_off = canon.offsets
    leg_b = float(np.mean([np.linalg.norm(rest_w[bmap[a]] - rest_w[bmap[b]]) for a, b in
                           ((1, 4), (4, 7), (2, 5), (5, 8))]))
    size = leg_b / float(np.mean(canon.bone_lengths[[4, 7, 5, 8]])) if leg_b > 0 else 1.0
    children = {k: [c for c in range(22) if BODY_PARENTS[c] == k] for k in range(22)}

    rest = np.zeros((22, 3))
    rest[0] = canon.rest_joints_smpl[0] * size
    for k in range(1, 22):
        p = BODY_PARENTS[k]
        if k in bmap and p in bmap:
            dv = rest_w[bmap[k]] - rest_w[bmap[p]]
            ln = float(np.linalg.norm(dv))
            rest[k] = rest[p] + (w.T @ dv if p in _FRAME_JOINTS else _unit(c_off[k]) * ln)
        else:
            rest[k] = rest[p] + c_off[k] * size

    t = d.frames.shape[0]
    glob = np.zeros((t, 22, 3, 3))
    for k in range(22):
        if k not in bmap:
            glob[:, k] = glob[:, BODY_PARENTS[k]]
            continue
        drv, a = bmap[k], np.eye(3)
        kids = [c for c in children[k] if c in bmap]
        if k not in _FRAME_JOINTS:
            if len(kids) == 1:
                c = kids[0]
                bc = bmap[c]
                chain = set()
                x = parents_b[bc]
                while x >= 0:
                    chain.add(x)
                    x = parents_b[x]
                if bmap[k] in chain:
                    drv = parents_b[bc]  # the BVH joint whose frame carries the child's offset
                a = _align(w @ _unit(c_off[c]), rest_w[bc] - rest_w[bmap[k]])
            elif not children[k] and k in _LEAF_DIR:
                a = _align(w @ np.array(_LEAF_DIR[k]), _descendant_dir(d, rest_w, bmap[k]))
        glob[:, k] = rot_w[:, drv] @ (a @ w)
    local = glob.copy()
    par = np.array(BODY_PARENTS[1:])
    local[:, 1:] = np.einsum("tkji,tkjl->tkil", glob[:, par], glob[:, 1:])
    aa = mat_to_rotvec(local)
    trans = pos_w[:, bmap[0]] - rest[0]
    unmapped = [BODY_JOINT_NAMES[k] for k in range(22) if k not in bmap]
    if unmapped:
        notes.append(f"BVH has no joint for SMPL {', '.join(unmapped)} (identity rotation)")
    return aa[:, 0], aa[:, 1:], trans, rest, notes


def load_bvh(path: str | os.PathLike[str], *, target_fps: float | None = 50.0,
             name_map: dict[str, str] | None = None, cfg: BvhConfig | None = None) -> HumanMotion:
    """Load a BVH file as an SMPL-layout HumanMotion (Z up, metres), resampled to ``target_fps``.

    Args:
        path: the ``.bvh`` file (CMU, CMU-daz/MotionBuilder or LAFAN1 naming; any channel order).
        target_fps: output rate [Hz]; None keeps the file's rate.
        name_map: SMPL joint name -> BVH joint name overrides (merged over the detected convention).
        cfg: units, convention and plausibility settings.

    Returns:
        HumanMotion with ``rest_joints_smpl`` = a T-pose skeleton carrying the BVH bone lengths.

    Raises:
        InvalidMotion: unreadable/malformed file, T < 2, bad frame time, non-finite values, unmappable joints.
    """
    cfg = cfg or BvhConfig()
    if name_map:
        cfg = BvhConfig(cfg.units, dict(cfg.name_map or {}) | dict(name_map), cfg.convention, cfg.max_fps)
    p = Path(path)
    d = _parse(p)
    if d.frames.shape[0] < 2:
        raise InvalidMotion(f"{p}: 'Frames' = {d.frames.shape[0]}; at least 2 frames are needed")
    if not (np.isfinite(d.frame_time) and 1.0 / cfg.max_fps <= d.frame_time):
        raise InvalidMotion(f"{p}: 'Frame Time' = {d.frame_time!r} s; valid: a finite value >= "
                            f"{1.0 / cfg.max_fps:g} s (at most {cfg.max_fps:g} Hz)")
    if not np.isfinite(d.frames).all():
        bad = int(np.flatnonzero(~np.isfinite(d.frames).all(axis=1))[0])
        raise InvalidMotion(f"{p}: MOTION data has non-finite values (first at frame {bad})")
    ro, pb, tr, rest, notes = bvh_to_smpl(d, cfg, p)
    fps = 1.0 / d.frame_time
    m = HumanMotion(root_orient_aa=ro, pose_body_aa=pb, trans_w=tr, dt=d.frame_time, source_fps=fps,
                    source_path=str(p), rest_joints_smpl=rest, problems=tuple(notes))
    return m if target_fps is None else resample_motion(m, float(target_fps))
