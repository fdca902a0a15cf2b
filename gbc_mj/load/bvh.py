"""BVH motions -> :class:`gbc_mj.types.HumanMotion` in SMPL layout (Z up, metres).

Steps: parse the hierarchy and frames (any channel order per joint, 3 or 6 channels), map the BVH joints onto
the 22 SMPL joints by name, hierarchy and rest geometry (:mod:`gbc_mj.load.bvh_roles`), run the BVH's own FK,
detect the up axis and the length unit (:mod:`gbc_mj.load.bvh_frame`), turn the file's up axis onto +Z, and
re-express the rotations relative to SMPL's T-pose rest: for every SMPL joint k with a BVH driver joint D,
Q_k(t) = G_D(t) · G_D,restᵀ · A_k · W, where W is the upright body frame of the BVH rest pose (SMPL body axes
in the world) and A_k the rotation turning SMPL's rest bone direction onto the BVH rest bone direction. The
SMPL skeleton's global bone directions then match the BVH's in every frame whatever the BVH rest pose (T- or
A-pose, splayed legs). The clip carries ``rest_joints_smpl``: a T-pose skeleton with the BVH's bone lengths,
so its FK reproduces the BVH joint positions. Finally the floor under the stance feet is found and put at z =
0; what was detected lands in ``HumanMotion.source_skeleton``.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gbc_mj.errors import ConfigError, InvalidMotion
from gbc_mj.human.fk import motion_fk
from gbc_mj.human.skeleton import Skeleton, builtin_skeleton
from gbc_mj.load.bvh_frame import UNITS_M, UP_ROTATIONS, axis_label, detect_unit, detect_up, stature_per_unit
from gbc_mj.load.bvh_roles import REQUIRED_ROLES, SkeletonMap, map_skeleton
from gbc_mj.load.resample import resample_motion
from gbc_mj.smpl_joints import BODY_JOINT_NAMES, BODY_PARENTS
from gbc_mj.transforms import mat_to_rotvec
from gbc_mj.types import HumanMotion, SourceSkeleton

_LOG = logging.getLogger(__name__)

_R_YUP_TO_ZUP = UP_ROTATIONS["y"]  # +90° about x: y -> z
_AXIS = {"x": 0, "y": 1, "z": 2}
# SMPL joints whose rest frame is the body's own (several children with fixed anatomical offsets).
_FRAME_JOINTS = (0, 9)
_LEAF_DIR = {15: (0.0, 1.0, 0.0), 20: (1.0, 0.0, 0.0), 21: (-1.0, 0.0, 0.0), 10: (0.0, 0.0, 1.0),
             11: (0.0, 0.0, 1.0)}
UP_CHOICES = ("auto", *UP_ROTATIONS)
# The floor is the 1st percentile over frames of the lowest toe, less the toe joint's height above the sole: a
# few frames of marker noise or a glitch below the floor do not lift the whole clip.
_FLOOR_PERCENTILE = 1.0


@dataclass(frozen=True)
class BvhConfig:
    """BVH import settings (the pipeline TOML's ``[bvh]`` table: ``up``, ``scale``, ``map``).

    Attributes:
        scale: "auto" (from the skeleton's leg and spine length), one of ``UNITS_M`` ("m", "cm", "mm", "inch",
            "cmu"), or metres per file unit (``--bvh-scale``).
        up: "auto" (detected from the motion) or the file's up axis: "y", "z", "-y", "-z", "x", "-x"
            (``--bvh-up``).
        map: SMPL joint name -> BVH joint name, applied over what was detected (``--bvh-map``); a string
            is read as the path of such a TOML file (relative to the working folder).
        max_fps: plausibility bound on the file's rate [Hz], as for AMASS input.
        ground: put the detected floor under the stance feet at z = 0.
    """

    scale: str | float = "auto"
    up: str = "auto"
    map: dict[str, str] | None = None
    max_fps: float = 2000.0
    ground: bool = True

    def __post_init__(self) -> None:
        if self.up not in UP_CHOICES:
            raise ConfigError(f"BVH up axis {self.up!r}; valid: {', '.join(UP_CHOICES)}")
        if isinstance(self.scale, str):
            if self.scale != "auto" and self.scale not in UNITS_M:
                units = ", ".join(UNITS_M)
                raise ConfigError(f"BVH scale {self.scale!r}; valid: auto, {units} or metres per unit")
        elif isinstance(self.scale, bool) or not (isinstance(self.scale, (int, float))
                                                  and np.isfinite(self.scale)
                                                  and self.scale > 0):
            raise ConfigError(f"BVH scale {self.scale!r}; valid: a positive number of metres per unit")
        if isinstance(self.map, (str, os.PathLike)):
            object.__setattr__(self, "map", read_joint_map(self.map))
        elif self.map is not None:
            object.__setattr__(self, "map", _check_map(dict(self.map), "BVH joint map"))
        if not (np.isfinite(self.max_fps) and self.max_fps > 0):
            raise ConfigError(f"BVH max_fps {self.max_fps!r}; valid: a positive rate [Hz]")


def _check_map(table: dict[str, Any], where: str) -> dict[str, str]:
    for k, v in table.items():
        if not isinstance(v, str):
            raise ConfigError(f"{where}: {k} = {v!r}; each entry maps an SMPL joint to a source joint name "
                              "(a string)")
        if k not in BODY_JOINT_NAMES:
            raise ConfigError(f"{where}: unknown SMPL joint {k!r}; valid: {', '.join(BODY_JOINT_NAMES)}")
    return table


def read_joint_map(path: str | os.PathLike[str]) -> dict[str, str]:
    """A ``--bvh-map`` TOML file: ``SMPL_JOINT = "source joint"`` lines (an optional ``[map]`` table).

    Raises:
        ConfigError: unreadable file, bad TOML, non-string values or unknown SMPL joint names.
    """
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read the joint map ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML ({exc})") from None
    table = data["map"] if isinstance(data.get("map"), dict) else data
    return _check_map(dict(table), str(p))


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
    tok, li = _hierarchy_tokens(path, lines)
    joints = _Hierarchy(path, tok).parse()
    return _motion(path, lines, li, joints, header_only=header_only)


def _hierarchy_tokens(path: Path, lines: list[str]) -> tuple[list[tuple[str, int]], int]:
    """The HIERARCHY's tokens with their 1-based line numbers, and the index of the MOTION line."""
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
    return tok, li


class _Hierarchy:
    """The joints of a HIERARCHY token list (after its ``HIERARCHY`` keyword): one method per statement."""

    def __init__(self, path: Path, tok: list[tuple[str, int]]) -> None:
        self.path, self.tok = path, tok
        self.joints: list[_Joint] = []
        self.stack: list[int] = []  # the open joints
        self.i = 1
        self.pending_end = False

    def need(self, k: int, what: str) -> list[str]:
        if self.i + k > len(self.tok):
            raise InvalidMotion(f"{self.path}: truncated hierarchy (expected {what})")
        return [t for t, _ in self.tok[self.i:self.i + k]]

    def parse(self) -> list[_Joint]:
        path, tok = self.path, self.tok
        try:
            while self.i < len(tok):
                w, ln = tok[self.i]
                u = w.upper()
                if u in ("ROOT", "JOINT"):
                    self._joint(ln)
                elif u == "END":
                    self._end_site()
                elif u == "OFFSET":
                    self._offset()
                elif u == "CHANNELS":
                    self._channels(ln)
                elif w == "}":
                    self._close()
                else:
                    raise InvalidMotion(f"{path}:{ln}: unexpected token {w!r} in HIERARCHY")
        except (ValueError, IndexError) as exc:
            raise InvalidMotion(f"{path}: malformed HIERARCHY ({exc})") from None
        if not self.joints or self.stack:
            raise InvalidMotion(f"{path}: unbalanced braces or no joints in HIERARCHY")
        return self.joints

    def _joint(self, ln: int) -> None:
        path, tok, i, joints, stack = self.path, self.tok, self.i, self.joints, self.stack
        self.need(2, "a joint name")
        k = i + 1  # the name is the rest of the line: 3ds Max writes "Bip01 L Thigh"
        while k + 1 < len(tok) and tok[k + 1][1] == ln and tok[k + 1][0] != "{":
            k += 1
        name = " ".join(t for t, _ in tok[i + 1:k + 1])
        joints.append(_Joint(name, stack[-1] if stack else -1, np.zeros(3), []))
        if stack:
            joints[stack[-1]].children.append(len(joints) - 1)
        i = k + 1
        if i >= len(tok):
            raise InvalidMotion(f"{path}: truncated hierarchy (expected '{{' after joint {name})")
        if tok[i][0] != "{":
            raise InvalidMotion(f"{path}:{tok[i][1]}: expected '{{' after joint {name}")
        stack.append(len(joints) - 1)
        self.i = i + 1

    def _end_site(self) -> None:
        self.pending_end = True
        self.i += 2  # "End Site"
        if self.tok[self.i][0] != "{":
            raise InvalidMotion(f"{self.path}:{self.tok[self.i][1]}: expected '{{' after End Site")
        self.i += 1

    def _offset(self) -> None:
        vals = np.array([float(v) for v in self.need(4, "3 offset values")[1:]])
        if self.pending_end:
            self.joints[self.stack[-1]].end_site = vals
        else:
            self.joints[self.stack[-1]].offset = vals
        self.i += 4

    def _channels(self, ln: int) -> None:
        n = int(self.need(2, "a channel count")[1])
        chans = self.need(2 + n, f"{n} channel names")[2:]
        for c in chans:
            if c.lower() not in ("xposition", "yposition", "zposition", "xrotation", "yrotation",
                                 "zrotation"):
                raise InvalidMotion(f"{self.path}:{ln}: unknown channel {c!r}; valid: X/Y/Z "
                                    "position/rotation")
        self.joints[self.stack[-1]].channels = [c.lower() for c in chans]
        self.i += 2 + n

    def _close(self) -> None:
        if self.pending_end:
            self.pending_end = False
        else:
            self.stack.pop()
        self.i += 1


def _motion(path: Path, lines: list[str], li: int, joints: list[_Joint], *, header_only: bool) -> BvhData:
    """The MOTION section after line ``li``: frame count, frame time and (unless ``header_only``) the frames."""
    n_ch = sum(len(j.channels) for j in joints)
    head = [lines[k].strip() for k in range(li + 1, min(li + 3, len(lines)))]
    try:
        n_frames = int(head[0].split(":")[1])
        frame_time = float(head[1].split(":")[1])
    except (IndexError, ValueError):
        raise InvalidMotion(f"{path}: MOTION needs 'Frames: N' and 'Frame Time: dt' lines") from None
    if n_frames < 0:
        raise InvalidMotion(f"{path}: 'Frames' = {n_frames}; valid: a frame count >= 0")
    if header_only:
        return BvhData(joints, frame_time, np.zeros((n_frames, 0)))
    rows = [r for r in lines[li + 3:] if r.strip()]
    if len(rows) < n_frames:
        raise InvalidMotion(f"{path}: truncated MOTION data: {len(rows)} of {n_frames} frames present")
    rows = rows[:n_frames]
    words = " ".join(rows).split()
    if len(words) != n_frames * n_ch:  # find the first row that disagrees, for the message
        bad = next(k for k, r in enumerate(rows) if len(r.split()) != n_ch)
        raise InvalidMotion(f"{path}: MOTION frame {bad} has {len(rows[bad].split())} values, the hierarchy "
                            f"declares {n_ch} channels")
    try:
        data = np.array(words, dtype=np.float64).reshape(n_frames, n_ch)
    except ValueError as exc:
        raise InvalidMotion(f"{path}: non-numeric MOTION data ({exc})") from None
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


def bvh_fk(d: BvhData, translate: frozenset[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """BVH-frame FK: global positions (T, J, 3) and rotation matrices (T, J, 3, 3), BVH units.

    Rotation channels compose in the listed order (``Zrotation Xrotation Yrotation`` = Rz·Rx·Ry, intrinsic);
    position channels replace the joint's offset, for the root always and for other joints when they are in
    ``translate`` (None = all).
    """
    t = d.frames.shape[0]
    nj = len(d.joints)
    pos = np.zeros((t, nj, 3))
    rot = np.zeros((t, nj, 3, 3))
    col = 0
    for j, jt in enumerate(d.joints):
        local_r = np.broadcast_to(np.eye(3), (t, 3, 3)).copy()
        local_t = np.broadcast_to(jt.offset, (t, 3)).copy()
        use_t = jt.parent < 0 or translate is None or j in translate
        for c in jt.channels:
            v = d.frames[:, col]
            col += 1
            ax = _AXIS[c[0]]
            if c.endswith("position"):
                if use_t:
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


def _translating_joints(d: BvhData) -> tuple[frozenset[int] | None, list[str]]:
    """Non-root joints whose position channels are local translations (kept), not world positions (ignored).

    Some exporters write every joint's world position into its position channels. A channel track that lies
    nearer to the joint's world position (FK with offsets) than to its own offset is such a copy: using it as
    a local translation would throw the body metres apart, so the offset is used instead.
    """
    moving = [j for j, jt in enumerate(d.joints) if jt.parent >= 0 and any(c.endswith("position")
                                                                            for c in jt.channels)]
    if not moving:
        return None, []
    rigid, _ = bvh_fk(d, frozenset())
    keep, dropped = set(), []
    col = 0
    starts = []
    for jt in d.joints:
        starts.append(col)
        col += len(jt.channels)
    for j in moving:
        jt = d.joints[j]
        cols = {c[0]: starts[j] + i for i, c in enumerate(jt.channels) if c.endswith("position")}
        ax = [_AXIS[a] for a in sorted(cols)]
        vals = d.frames[:, [cols[a] for a in sorted(cols)]]
        local_err = float(np.median(np.linalg.norm(vals - jt.offset[ax], axis=1)))
        world_err = float(np.median(np.linalg.norm(vals - rigid[:, j][:, ax], axis=1)))
        if world_err < local_err:
            dropped.append(jt.name)
        else:
            keep.add(j)
    notes = [f"position channels of {', '.join(dropped)} hold world positions, not local offsets; the "
             "skeleton's offsets are used"] if dropped else []
    return frozenset(keep), notes


def _rest_positions(d: BvhData) -> np.ndarray:
    p = np.zeros((len(d.joints), 3))
    for j, jt in enumerate(d.joints):
        p[j] = jt.offset if jt.parent < 0 else p[jt.parent] + jt.offset
    return p


def _unit_scale(stature_units: float, units: str | float, path: Path) -> float:
    """Metres per file unit: the given unit (``BvhConfig`` has checked it), or the usual unit that makes the
    body 0.9-2.6 m tall."""
    if not isinstance(units, str):
        return float(units)
    if units != "auto":
        return UNITS_M[units]
    found = detect_unit(stature_units)
    if found is None:
        raise InvalidMotion(f"{path}: cannot tell the BVH length unit: the skeleton is {stature_units:.4g} "
                            f"units tall, which is not a 0.9-2.6 m body in {', '.join(UNITS_M)}; pass "
                            "--bvh-scale METRES_PER_UNIT")
    return found[1]


def _map_joints(d: BvhData, rest_b: np.ndarray, cfg: BvhConfig, path: Path) -> SkeletonMap:
    try:
        smap = map_skeleton(d.names, [j.parent for j in d.joints], rest_b, cfg.map)
    except KeyError as exc:
        raise InvalidMotion(f"{path}: {exc.args[0]}") from None
    missing = [n for n in REQUIRED_ROLES if BODY_JOINT_NAMES.index(n) not in smap.joints]
    if missing:
        raise InvalidMotion(f"{path}: no BVH joint found for SMPL {', '.join(missing)} (BVH joints: "
                            f"{', '.join(d.names)}); map them with --bvh-map FILE.toml (lines SMPL_JOINT = "
                            '"bvh_joint")')
    return smap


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


def _descendant_dir(d: BvhData, rest_w: np.ndarray, j: int, rot: np.ndarray) -> np.ndarray:
    """Rest direction (world) from joint j to its first descendant at a distinct position, or its end site."""
    todo = list(d.joints[j].children)
    while todo:
        c = todo.pop(0)
        v = rest_w[c] - rest_w[j]
        if np.linalg.norm(v) > 1e-6:
            return v
        todo = list(d.joints[c].children) + todo
    es = d.joints[j].end_site
    return rot @ es if es is not None else np.zeros(3)


def _smpl_rest(rest_w: np.ndarray, bmap: dict[int, int], w: np.ndarray) -> np.ndarray:
    """SMPL T-pose rest joints [m] carrying the BVH's bone lengths.

    A bone between mapped joints keeps its BVH length along SMPL's rest direction (frame joints: the BVH
    offset itself in the body frame). A mapped joint whose SMPL parent has no source joint is placed at the
    BVH offset from its nearest mapped ancestor (body frame), the joints between spread along it by SMPL's
    length ratios.
    """
    canon = builtin_skeleton()
    c_off = canon.offsets
    legs = [(a, b) for a, b in ((1, 4), (4, 7), (2, 5), (5, 8)) if a in bmap and b in bmap]
    leg_b = (float(np.mean([np.linalg.norm(rest_w[bmap[a]] - rest_w[bmap[b]]) for a, b in legs]))
             if legs else 0.0)
    size = leg_b / float(np.mean(canon.bone_lengths[[4, 7, 5, 8]])) if leg_b > 0 else 1.0
    rest = np.zeros((22, 3))
    rest[0] = canon.rest_joints_smpl[0] * size
    done = {0}
    for k in range(1, 22):
        if k in done:
            continue
        p = BODY_PARENTS[k]
        if k in bmap and p in bmap:
            dv = rest_w[bmap[k]] - rest_w[bmap[p]]
            bone = w.T @ dv if p in _FRAME_JOINTS else _unit(c_off[k]) * float(np.linalg.norm(dv))
            rest[k] = rest[p] + bone
            done.add(k)
            continue
        # k has no source joint: if a mapped descendant continues the chain, span the gap to it
        chain, c = [k], k
        while c not in bmap:
            kids = [x for x in range(22) if BODY_PARENTS[x] == c]
            if len(kids) != 1 and not any(x in bmap for x in kids):
                break
            nxt = next((x for x in kids if x in bmap), kids[0] if kids else None)
            if nxt is None:
                break
            chain.append(nxt)
            c = nxt
        anc = p
        while anc not in bmap and anc != 0:
            anc = BODY_PARENTS[anc]
        if c in bmap and anc in bmap and c != k:
            span = w.T @ (rest_w[bmap[c]] - rest_w[bmap[anc]])
            lens = np.array([np.linalg.norm(c_off[x]) for x in chain])
            frac = np.cumsum(lens) / max(float(lens.sum()), 1e-12)
            for x, f in zip(chain, frac, strict=True):
                rest[x] = rest[anc] + f * span
                done.add(x)
        else:
            rest[k] = rest[p] + c_off[k] * size
            done.add(k)
    return rest


def bvh_to_smpl(d: BvhData, cfg: BvhConfig, path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                    np.ndarray, SourceSkeleton]:
    """Map a parsed BVH onto SMPL: (root_orient (T,3), pose_body (T,21,3), trans (T,3), rest (22,3),
    detected).

    ``trans`` is not yet grounded (the floor is found on the SMPL-layout motion, see :func:`load_bvh`).
    """
    rest_b = _rest_positions(d)
    smap = _map_joints(d, rest_b, cfg, path)
    bmap = smap.joints
    translate, notes = _translating_joints(d)
    notes += list(smap.warnings)
    pos_b, rot_b = bvh_fk(d, translate)
    if cfg.up == "auto":
        up, up_notes = detect_up(pos_b, rest_b, bmap)
        notes += up_notes
    else:
        up = cfg.up
    parents_b = [j.parent for j in d.joints]
    stature_u = stature_per_unit(rest_b, parents_b, bmap)
    scale = _unit_scale(stature_u, cfg.scale, path)
    ru = UP_ROTATIONS[up]
    pos_w = np.einsum("ij,tkj->tki", ru, pos_b * scale)
    rot_w = ru @ rot_b @ ru.T  # global rotation in the Z-up world, relative to the (upright) rest frame
    rest_w = (ru @ (rest_b * scale).T).T

    # Upright body frame of the BVH rest pose: SMPL body axes (x left, y up, z forward) in the world.
    left = _unit(rest_w[bmap[1]] - rest_w[bmap[2]])
    top = next((bmap[k] for k in (12, 15, 9, 6, 3) if k in bmap), None)
    upv = _unit(rest_w[top] - rest_w[bmap[0]]) if top is not None else np.array([0.0, 0.0, 1.0])
    upv = _unit(upv - (upv @ left) * left)
    w = np.column_stack((left, upv, np.cross(left, upv)))
    rest = _smpl_rest(rest_w, bmap, w)
    glob = _smpl_global_rotations(d, bmap, rot_w, rest_w, w=w, ru=ru, parents_b=parents_b)
    local = glob.copy()
    par = np.array(BODY_PARENTS[1:])
    local[:, 1:] = np.einsum("tkji,tkjl->tkil", glob[:, par], glob[:, 1:])
    aa = mat_to_rotvec(local)
    trans = pos_w[:, bmap[0]] - rest[0]
    fwd_src = ru.T @ w[:, 2]  # the rest body's forward, back in the file's frame
    toes = [(bmap[a], bmap[t]) for a, t in ((7, 10), (8, 11)) if a in bmap and t in bmap]
    if toes and smap.sides_from == "names":
        toe_dir = np.mean([rest_w[t] - rest_w[a] for a, t in toes], axis=0)
        if float(_unit(toe_dir - (toe_dir @ upv) * upv) @ w[:, 2]) < -0.5:
            notes.append("the toes point backwards for the sides the names give: left and right may be "
                         "swapped (a mirrored, left-handed export?); check with --bvh-map")
    info = SourceSkeleton(
        skeleton=smap.convention, mapping=tuple(smap.named(d.names).items()), up_axis=up,
        forward_axis=axis_label(fwd_src), unit_scale_m=scale,
        height_m=Skeleton(rest, BODY_PARENTS, "bvh").height_m,  # the SMPL skeleton the clip is carried on
        floor_offset_m=0.0, warnings=tuple(notes))
    return aa[:, 0], aa[:, 1:], trans, rest, info


def _smpl_global_rotations(d: BvhData, bmap: dict[int, int], rot_w: np.ndarray, rest_w: np.ndarray, *,
                           w: np.ndarray, ru: np.ndarray, parents_b: list[int]) -> np.ndarray:
    """(T, 22, 3, 3) world rotations of the SMPL joints: each driven by its BVH joint (or, for a bone whose
    child sits deeper in the BVH chain, the child's BVH parent), its rest bone aligned with SMPL's; a joint
    without a BVH joint follows its parent."""
    c_off = builtin_skeleton().offsets
    children = {k: [c for c in range(22) if BODY_PARENTS[c] == k] for k in range(22)}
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
                a = _align(w @ np.array(_LEAF_DIR[k]), _descendant_dir(d, rest_w, bmap[k], ru))
        glob[:, k] = rot_w[:, drv] @ (a @ w)
    return glob


def _floor_height(m: HumanMotion) -> float:
    """Height of the floor under the motion's stance feet [m]: the toe joints' low percentile less their
    height above the sole when standing (the skeleton's own ``floor_y``)."""
    sk = Skeleton.from_motion(m)
    joints, _ = motion_fk(m, skeleton=sk)
    toe_above_sole = float(min(sk.rest_joints_smpl[10, 1], sk.rest_joints_smpl[11, 1]) - sk.floor_y)
    lowest = joints[:, [7, 8, 10, 11], 2].min(axis=1)
    return float(np.percentile(lowest, _FLOOR_PERCENTILE)) - toe_above_sole


def load_bvh(path: str | os.PathLike[str], *, target_fps: float | None = 50.0,
             name_map: dict[str, str] | None = None, cfg: BvhConfig | None = None) -> HumanMotion:
    """Load a BVH file as an SMPL-layout HumanMotion (Z up, metres, floor at z = 0), resampled to
    ``target_fps``.

    Args:
        path: the ``.bvh`` file (any common naming convention, Y- or Z-up, any length unit, any channel
            order).
        target_fps: output rate [Hz]; None keeps the file's rate.
        name_map: SMPL joint name -> BVH joint name overrides (merged over ``cfg.name_map``).
        cfg: unit, up-axis, joint-map and plausibility settings.

    Returns:
        HumanMotion with ``rest_joints_smpl`` = a T-pose skeleton carrying the BVH bone lengths and
        ``source_skeleton`` = what was detected.

    Raises:
        InvalidMotion: unreadable/malformed file, T < 2, bad frame time, non-finite values, unmappable joints,
            undetectable unit.
    """
    cfg = cfg or BvhConfig()
    if name_map:
        cfg = dataclasses.replace(cfg, map=dict(cfg.map or {}) | dict(name_map))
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
    ro, pb, tr, rest, info = bvh_to_smpl(d, cfg, p)
    fps = 1.0 / d.frame_time
    m = HumanMotion(root_orient_aa=ro, pose_body_aa=pb, trans_w=tr, dt=d.frame_time, source_fps=fps,
                    source_path=str(p), rest_joints_smpl=rest, problems=info.warnings, source_skeleton=info)
    if cfg.ground:
        floor = _floor_height(m)
        info = dataclasses.replace(info, floor_offset_m=floor)
        m = dataclasses.replace(m, trans_w=m.trans_w - np.array([0.0, 0.0, floor]), source_skeleton=info)
    return m if target_fps is None else resample_motion(m, float(target_fps))
