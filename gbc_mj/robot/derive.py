"""Guess the feet and the SMPL+H mapping table of a robot from its kinematic tree, geometry and names.

Used by :func:`gbc_mj.robot.registry.derive_spec` for a bare description file (no ``--config``). The robot is
compiled once with only its root configured; then, in the zero pose with the root at the origin (REP-103
axes: x forward, y left, z up):

1. **Limbs from the tree.** The leaves of the body tree are the ends of the limbs. Each leaf's side is the
   side token nearest to it in the link names on its path (``left``/``l``/``L``/``right``/...), else the sign
   of its y coordinate. The legs end at the lowest leaf of each side (lowest collision geometry on the path),
   the arms at the leaf of each side with the longest path among the rest. A limb is the path from the two
   sides' last common body (pelvis for the legs, the torso for the arms) to the end body: the foot (the
   deepest body named foot/ankle/sole, else the body with the lowest geometry) or the hand (the first body
   where the chain branches into fingers, else the leaf).
2. **Three rows per limb** (hip, knee, ankle / shoulder, elbow, wrist), each from the limb's own link names
   when they say (:data:`NAME_RULES`, searched only inside that limb), else from the chain's geometry: the
   end row is the end body; the top row is the first limb body in line with the end body seen from the front
   (|Δy| within :data:`IN_LINE_FRACTION` of the limb's length; a 3-dof hip's first link is usually offset
   sideways), the middle row the body half-way along the chain between them (path length). Rows keep the
   chain order top < middle < end; a row that cannot be placed is left out (and
   :func:`gbc_mj.robot.registry.unmapped_limbs` reports it).
3. **Toe rows**: a point on each ankle row's body, at the ball of the foot on the sole (:func:`_toe_row`).
4. **Centre rows**: ``Spine`` = a centre-line body named torso/waist/chest, else the arms' common body when
   it is not the root; ``Head`` = a centre-line body named head, else the highest leaf outside the limbs
   above the arms' common body.

Limbs the tree cannot find (no pair of leaves per side) fall back to a search over all link names.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from gbc_mj.robot.check import FLAT_TOL_M, geom_points
from gbc_mj.robot.model import CompiledRobot, geom_floor_dist, is_collision_geom
from gbc_mj.robot.spec import FootSpec, MappingEntry, name_tokens, side_of

IN_LINE_FRACTION = 0.05  # top-row body within 5 % of the limb length of the end body's y (G1: 0.3 vs 5.5 cm)
SIDE_FRACTION = 0.02  # a leaf off the centre line by more than 2 % of the robot's height has a side
TIE_M = 1e-3  # [m] bodies whose lowest points differ by less are equally low (the deeper one wins)
TOE_BACK_FRACTION = 0.1  # toe 10 % of the sole length behind its front (G1 config: x 0.115 on a 0.2 m sole)

# human joint suffix -> (name patterns, pick "first"/"last" along the chain) groups in priority order. A
# pattern is a tuple of consecutive name tokens; a one-token pattern of 4+ letters also matches as a prefix.
NAME_RULES: dict[str, tuple[tuple[tuple[tuple[str, ...], ...], str], ...]] = {
    "Hip": (((("hip",), ("thigh",), ("femur",), ("upperleg",), ("upper", "leg")), "last"),),
    "Knee": (((("knee",), ("shank",), ("shin",), ("calf",), ("tibia",), ("lowerleg",), ("lower", "leg"),
               ("crus",)), "first"),),
    "Ankle": (((("ankle",), ("ank",), ("foot",), ("sole",), ("talus",)), "last"),),
    "Shoulder": (((("shoulder",), ("sho",), ("upperarm",), ("upper", "arm"), ("humerus",)), "last"),),
    "Elbow": (((("elbow",), ("el",), ("forearm",), ("lowerarm",), ("lower", "arm"), ("fore", "arm"),
                ("ulna",)), "first"),),
    "Wrist": (((("wrist",),), "last"), ((("hand",), ("palm",)), "first")),
}
FOOT_WORDS = (("foot",), ("ankle",), ("ank",), ("sole",))
LIMB_ROWS = {"leg": ("Hip", "Knee", "Ankle"), "arm": ("Shoulder", "Elbow", "Wrist")}
_CENTRE_RULES = (("Spine", (("torso",), ("waist",), ("chest",))), ("Head", (("head",),)))


def matches(name: str, patterns: Sequence[tuple[str, ...]]) -> bool:
    """Whether a name contains one of ``patterns`` (consecutive tokens; long single tokens as prefixes)."""
    toks = name_tokens(name)
    for pat in patterns:
        if len(pat) == 1:
            w = pat[0]
            if any(t == w or (len(w) >= 4 and t.startswith(w)) for t in toks):
                return True
        elif any(tuple(toks[i : i + len(pat)]) == pat for i in range(len(toks) - len(pat) + 1)):
            return True
    return False


@dataclass(frozen=True)
class _Tree:
    names: tuple[str, ...]
    parent: np.ndarray  # (nbody,)
    children: tuple[tuple[int, ...], ...]
    pos: np.ndarray  # (nbody, 3) zero pose, root at the origin [m]
    low: np.ndarray  # (nbody,) lowest collision point (body origin without geometry) [m]
    root: int

    def path(self, b: int) -> list[int]:
        out = [b]
        while out[-1] != self.root:
            out.append(int(self.parent[out[-1]]))
        return out[::-1]

    def subtree(self, b: int) -> set[int]:
        out, stack = set(), [b]
        while stack:
            x = stack.pop()
            out.add(x)
            stack.extend(self.children[x])
        return out


def _zero_pose(robot: CompiledRobot) -> mujoco.MjData:
    model = robot.model
    d = mujoco.MjData(model)
    d.qpos[:] = model.qpos0
    adr = model.jnt_qposadr[robot.root_joint_id]
    d.qpos[adr : adr + 7] = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    mujoco.mj_kinematics(model, d)
    return d


def _tree(robot: CompiledRobot, d: mujoco.MjData) -> _Tree:
    model = robot.model
    low = np.array(d.xpos[:, 2])
    gids = [g for g in range(model.ngeom) if is_collision_geom(model, g) and g != robot.floor_geom_id
            and model.geom_bodyid[g] > 0]
    for g, z in zip(gids, geom_floor_dist(model, d, robot.floor_geom_id, gids), strict=True):
        b = int(model.geom_bodyid[g])
        low[b] = min(low[b], float(z))
    kids: list[list[int]] = [[] for _ in range(model.nbody)]
    for b in range(1, model.nbody):
        kids[int(model.body_parentid[b])].append(b)
    return _Tree(
        names=tuple(model.body(b).name for b in range(model.nbody)),
        parent=np.asarray(model.body_parentid),
        children=tuple(tuple(k) for k in kids),
        pos=np.array(d.xpos),
        low=low,
        root=robot.root_body_id,
    )


def _leaf_side(t: _Tree, leaf: int, tol: float) -> str | None:
    for b in reversed(t.path(leaf)[1:]):
        s = side_of(t.names[b])
        if s is not None:
            return s
    y = t.pos[leaf, 1] - t.pos[t.root, 1]
    return "L" if y > tol else "R" if y < -tol else None


def _path_len(t: _Tree, chain: Sequence[int]) -> np.ndarray:
    """Cumulative path length [m] along ``chain`` (0 at its first body)."""
    seg = np.linalg.norm(np.diff(t.pos[list(chain)], axis=0), axis=1)
    return np.concatenate(([0.0], np.cumsum(seg)))


def _common(a: list[int], b: list[int]) -> int:
    n = 0
    while n < min(len(a), len(b)) and a[n] == b[n]:
        n += 1
    return n


def _name_pick(t: _Tree, chain: Sequence[int], human: str, end_y: float | None, tol: float) -> int | None:
    for patterns, which in NAME_RULES[human]:
        hits = [i for i, b in enumerate(chain) if matches(t.names[b], patterns)]
        if not hits:
            continue
        if end_y is not None:  # top row: of several hip/shoulder links, the first in line with the limb
            inline = [i for i in hits if abs(t.pos[chain[i], 1] - end_y) <= tol]
            if inline:
                return inline[0]
        return hits[-1] if which == "last" else hits[0]
    return None


def _limb_rows(t: _Tree, chain: list[int], end: int, kind: str) -> dict[str, int]:
    """human joint suffix -> body for one limb chain (``end`` = index of the end body in ``chain``)."""
    top_h, mid_h, end_h = LIMB_ROWS[kind]
    s_all = _path_len(t, chain)
    tol = IN_LINE_FRACTION * max(s_all[end], 1e-9)
    search = chain if kind == "arm" else chain[: end + 1]
    e = _name_pick(t, search, end_h, None, tol)
    e_geo = e is None
    e = end if e is None else e
    end_y = float(t.pos[chain[e], 1])
    top = _name_pick(t, search, top_h, end_y, tol)
    top_geo = top is None
    if top is None:
        inline = [i for i in range(e) if abs(t.pos[chain[i], 1] - end_y) <= tol]
        top = inline[0] if inline else 0
    mid = _name_pick(t, search, mid_h, None, tol)
    mid_geo = mid is None
    if mid is None and e - top >= 2:
        s = s_all - s_all[top]
        mid = int(top + 1 + np.argmin(np.abs(s[top + 1 : e] - s[e] / 2)))
    picks = [(top_h, top, top_geo), (mid_h, mid, mid_geo), (end_h, e, e_geo)]
    picks = [p for p in picks if p[1] is not None]
    # Names win; a geometric row that breaks the chain order top < middle < end is left out.
    while True:
        bad = [k for k in range(len(picks) - 1) if picks[k][1] >= picks[k + 1][1]]
        if not bad:
            break
        k = bad[0]
        drop = next((j for j in (k, k + 1) if picks[j][2]), None)
        if drop is None:
            break
        del picks[drop]
    return {h: chain[i] for h, i, _ in picks}


def _pick_by_name(
    bodies: Sequence[tuple[int, str, bool]], side: str | None, patterns: Sequence[tuple[str, ...]], which: str
) -> int | None:
    """Over (id, name, on a moving joint) in depth-first order: the first/last name match on ``side``,
    bodies on moving joints preferred (torso_link over imu_in_torso)."""
    hits = [(b, moving) for b, n, moving in bodies if side_of(n) == side and matches(n, patterns)]
    ids = [b for b, moving in hits if moving] or [b for b, _ in hits]
    if not ids:
        return None
    return ids[-1] if which == "last" else ids[0]


def _global_pick(t: _Tree, side: str | None, patterns: Sequence[tuple[str, ...]], which: str) -> int | None:
    bodies = [(b, t.names[b], True) for b in sorted(t.subtree(t.root) - {t.root}, key=t.path)]
    return _pick_by_name(bodies, side, patterns, which)


@dataclass
class _Found:
    """The state of one guess: limb rows so far, feet, bodies inside limbs, limbs found, the arms' base."""

    rows: dict[str, int]
    feet: list[FootSpec]
    used: set[int]
    limbs: set[str]
    arm_base: int | None = None


def _foot_spec(side: str, body: str) -> FootSpec:
    return FootSpec(name="left_foot" if side == "L" else "right_foot", body=body)


def _legs(t: _Tree, leaves: list[int], side: dict[int, str | None], f: _Found) -> None:
    chain_low = {b: float(t.low[t.path(b)[1:]].min()) for b in leaves}
    foot_leaf = {}
    for s in ("L", "R"):
        cand = [b for b in leaves if side[b] == s and chain_low[b] < t.pos[t.root, 2]]
        if cand:
            foot_leaf[s] = min(cand, key=lambda b: (chain_low[b], -len(t.path(b))))
    if len(foot_leaf) < 2:
        return
    paths = {s: t.path(b) for s, b in foot_leaf.items()}
    n = _common(paths["L"], paths["R"])
    for s in ("L", "R"):
        chain = paths[s][n:]
        named = [i for i, b in enumerate(chain) if matches(t.names[b], FOOT_WORDS)]
        if named:
            end = named[-1]
        else:
            lowest = min(t.low[b] for b in chain)
            end = max(i for i, b in enumerate(chain) if t.low[b] <= lowest + TIE_M)
        f.feet.append(_foot_spec(s, t.names[chain[end]]))
        f.rows.update({f"{s}_{h}": b for h, b in _limb_rows(t, chain, end, "leg").items()})
        f.used |= t.subtree(chain[0])
        f.limbs.add(f"{s}_leg")


def _arms(t: _Tree, leaves: list[int], side: dict[int, str | None], f: _Found) -> None:
    rest = [b for b in leaves if b not in f.used]
    plen = {b: float(_path_len(t, t.path(b))[-1]) for b in rest}
    hand_leaf = {}
    for s in ("L", "R"):
        cand = [b for b in rest if side[b] == s]
        if cand:
            hand_leaf[s] = max(cand, key=lambda b: (plen[b], -b))
    if len(hand_leaf) < 2:
        return
    paths = {s: t.path(b) for s, b in hand_leaf.items()}
    n = _common(paths["L"], paths["R"])
    f.arm_base = paths["L"][n - 1]
    for s in ("L", "R"):
        chain = paths[s][n:]
        branching = [i for i in range(1, len(chain)) if len(t.children[chain[i]]) >= 2]
        end = branching[0] if branching else len(chain) - 1
        f.rows.update({f"{s}_{h}": b for h, b in _limb_rows(t, chain, end, "arm").items()})
        f.used |= t.subtree(chain[0])
        f.limbs.add(f"{s}_arm")


def _by_names(t: _Tree, f: _Found) -> None:
    """Limbs the tree did not find: a search over all link names."""
    for s in ("L", "R"):
        for kind, humans in LIMB_ROWS.items():
            if f"{s}_{kind}" in f.limbs:
                continue
            if kind == "leg":
                b = _global_pick(t, s, FOOT_WORDS, "last")
                if b is not None:
                    f.feet.append(_foot_spec(s, t.names[b]))
            for h in humans:
                for patterns, which in NAME_RULES[h]:
                    b = _global_pick(t, s, patterns, which)
                    if b is not None:
                        f.rows[f"{s}_{h}"] = b
                        break


def _centre(t: _Tree, leaves: list[int], f: _Found) -> None:
    for human, patterns in _CENTRE_RULES:
        b = _global_pick(t, None, patterns, "last")
        if b is None and human == "Spine" and f.arm_base is not None and f.arm_base != t.root:
            b = f.arm_base
        if b is None and human == "Head" and f.arm_base is not None:
            above = [x for x in leaves if x not in f.used and t.pos[x, 2] > t.pos[f.arm_base, 2]]
            b = max(above, key=lambda x: t.pos[x, 2]) if above else None
        if b is not None and b != t.root:
            f.rows[human] = b


_ROW_ORDER = tuple(f"{s}_{h}" for s in ("L", "R") for h in (*LIMB_ROWS["leg"], *LIMB_ROWS["arm"])) + (
    "Spine",
    "Head",
)


def guess_config(robot: CompiledRobot) -> tuple[tuple[FootSpec, ...], tuple[MappingEntry, ...]]:
    """Feet and mapping rows for ``robot`` (rules in the module docstring); entry 0 is the root pair."""
    d = _zero_pose(robot)
    t = _tree(robot, d)
    bodies = sorted(t.subtree(t.root))
    leaves = [b for b in bodies if b != t.root and not t.children[b]]
    height = float(t.pos[bodies, 2].max() - t.low[bodies].min())
    side = {b: _leaf_side(t, b, SIDE_FRACTION * height) for b in leaves}
    f = _Found(rows={}, feet=[], used=set(), limbs=set())
    _legs(t, leaves, side, f)
    _arms(t, leaves, side, f)
    _by_names(t, f)
    _centre(t, leaves, f)
    mapping = [MappingEntry("Pelvis", t.names[t.root])]
    for h in _ROW_ORDER:
        if h in f.rows:
            mapping.append(MappingEntry(h, t.names[f.rows[h]]))
        if h.endswith("_Ankle") and h in f.rows:
            toe = _toe_row(robot, d, f.rows[h], h[0])
            mapping += [toe] if toe is not None else []
    return tuple(sorted(f.feet, key=lambda x: x.name)), tuple(mapping)


def _toe_row(robot: CompiledRobot, d: mujoco.MjData, foot: int, side: str) -> MappingEntry | None:
    """``L_Toe``/``R_Toe`` as a point on the foot body: on the sole's bottom, :data:`TOE_BACK_FRACTION` of
    the sole's length behind its front edge (the ball of the foot), at the sole's centre line; None for a
    foot without a sole of some length. Without it the foot's pitch and yaw follow nothing."""
    m = robot.model
    gids = [g for g in range(m.ngeom) if m.geom_bodyid[g] == foot and is_collision_geom(m, g)]
    if not gids:
        return None
    pts = np.concatenate([geom_points(m, d, g) for g in gids])
    sole = pts[pts[:, 2] <= pts[:, 2].min() + FLAT_TOL_M]
    front, back = float(sole[:, 0].max()), float(sole[:, 0].min())
    if front - back <= 0:
        return None
    p_w = np.array([front - TOE_BACK_FRACTION * (front - back), sole[:, 1].mean(), pts[:, 2].min()])
    p_b = d.xmat[foot].reshape(3, 3).T @ (p_w - d.xpos[foot])
    offset = tuple(float(x) + 0.0 for x in np.round(p_b, 6))  # + 0.0: no "-0.0" in written configs
    return MappingEntry(f"{side}_Toe", m.body(foot).name, offset=offset)


def guess_by_names(
    root: str, bodies: Sequence[tuple[str, bool]]
) -> tuple[tuple[FootSpec, ...], tuple[MappingEntry, ...]]:
    """Feet and mapping from link names alone, for a description that does not compile yet (the compile
    that follows reports why); ``bodies`` = (name, on a moving joint) in depth-first order."""
    ids = [(k, n, moving) for k, (n, moving) in enumerate(bodies) if n != root]
    feet = []
    rows: dict[str, str] = {}
    for s in ("L", "R"):
        b = _pick_by_name(ids, s, FOOT_WORDS, "last")
        if b is not None:
            feet.append(_foot_spec(s, bodies[b][0]))
        for kind in ("leg", "arm"):
            for h in LIMB_ROWS[kind]:
                for patterns, which in NAME_RULES[h]:
                    b = _pick_by_name(ids, s, patterns, which)
                    if b is not None:
                        rows[f"{s}_{h}"] = bodies[b][0]
                        break
    for human, patterns in _CENTRE_RULES:
        b = _pick_by_name(ids, None, patterns, "last")
        if b is not None:
            rows[human] = bodies[b][0]
    mapping = [MappingEntry("Pelvis", root)] + [MappingEntry(h, rows[h]) for h in _ROW_ORDER if h in rows]
    return tuple(feet), tuple(mapping)
