"""Which BVH joint plays which SMPL role: names in every common convention, the hierarchy, and rest geometry.

A BVH skeleton is mapped onto the 22 SMPL body joints in three steps:

1. **Names.** Each joint name is split into words (namespace prefixes such as ``mixamorig:`` dropped,
   camelCase, ``_``/``.``/``-`` and glued side prefixes as in ASF's ``lfemur`` split), its side read from
   ``l``/``left`` / ``r``/``right`` words, and its role from anatomical words of the usual conventions (CMU
   cgspeed, ASF, Vicon, Biovision, MotionBuilder/HumanIK, Mixamo, LAFAN1, Daz, GAMES-105, Bandai
   ``UpperLeg_L``, Unreal, 3ds Max Biped).
   Fingers, thumbs, twist/roll helpers and end markers are never mapped.
2. **Hierarchy.** The pelvis is the lowest common ancestor of both ankles and the head; the chest (SMPL
   Spine3) the one of both wrists and the head. Along each leg path the hip is the last thigh joint, the knee
   the first knee joint below it, and so on; a dummy such as CMU's ``LHipJoint`` (a bone from the pelvis to
   the hip) is skipped because the real hip joint follows it. Torso/Spine take the spine joints nearest 1/3
   and 2/3 of the pelvis-chest path; the arm's clavicle and shoulder are told apart by the chain, not by the
   word "shoulder" (Mixamo's ``LeftShoulder`` is a clavicle, CMU's a shoulder).
3. **Geometry**, when names do not say: the legs are the two mirror-image chains that hang below the branch
   point in the rest pose, the arms the two in the upper body, and left/right comes from the rest pose
   (forward = the toes' direction, left = up × forward).

All positions here are in the BVH's own frame and units; nothing is assumed about either.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from gbc_mj.smpl_joints import BODY_JOINT_NAMES

# Roles used on the source skeleton (more than SMPL's because conventions differ in where they put joints).
_EXTRA_WORDS = (
    "finger",
    "thumb",
    "index",
    "middle",
    "ring",
    "pinky",
    "little",
    "handend",
    "footend",
    "twist",
    "roll",
    "eye",
    "jaw",
    "tongue",
    "hair",
    "nose",
    "weapon",
    "prop",
    "breast",
    "metacarp",
    "carpal",
    "handthumb",
    "toeend",
    "headtop",
)
_EXTRA_WHOLE_WORDS = ("dummy", "ik", "pole", "target", "helper", "null", "end", "nub", "site", "tip", "top")
_VOCAB = (
    "hipjoint",
    "femur",
    "tibia",
    "foot",
    "toes",
    "toe",
    "thigh",
    "shin",
    "calf",
    "knee",
    "ankle",
    "hip",
    "clavicle",
    "collar",
    "humerus",
    "radius",
    "ulna",
    "wrist",
    "hand",
    "elbow",
    "shoulder",
    "upleg",
    "leg",
    "arm",
    "forearm",
    "uparm",
    "upperarm",
    "lowarm",
    "lowerarm",
    "shldr",
    "ball",
    "heel",
)
# Namespace-like prefixes of rigging tools, dropped before reading the name.
_PREFIXES = (
    "mixamorig",
    "bip01",
    "bip001",
    "character1",
    "character",
    "def",
    "rig",
    "skel",
    "jnt",
    "bone",
    "b",
    "j",
    "cc",
    "base",
    "mcp",
)

CONVENTIONS: dict[str, tuple[str, ...]] = {
    # convention -> names that identify it (lower case, namespace stripped); the one with most hits is
    # reported.
    "cmu": (
        "lhipjoint",
        "lefthip",
        "leftknee",
        "leftankle",
        "lowerback",
        "chest2",
        "leftcollar",
        "leftwrist",
        "lowerneck",
    ),
    "cmu_daz": ("lhipjoint", "leftupleg", "leftleg", "leftfoot", "lowerback", "spine1", "leftforearm"),
    "asf": ("lfemur", "ltibia", "lfoot", "ltoes", "lhumerus", "lradius", "lclavicle", "thorax", "upperback"),
    "mixamo": ("mixamorig:hips", "mixamorig:leftupleg", "mixamorig:leftarm", "mixamorig:spine2"),
    "motionbuilder": ("leftupleg", "leftleg", "leftfoot", "lefttoebase", "leftarm", "leftforearm", "spine1"),
    "lafan1": ("leftupleg", "leftleg", "leftfoot", "lefttoe", "spine2", "leftforearm"),
    "vicon": ("spine3", "leftupleg", "lefttoebase", "lefthandend", "lefthandthumb1"),
    "biovision": ("leftuparm", "leftlowarm", "leftupleg", "leftlowleg", "chest"),
    "mocapbank": ("lefthip", "leftknee", "leftankle", "leftcollar", "leftshoulder", "leftelbow", "chest2"),
    "daz": ("lthigh", "lshin", "lshldr", "lforearm", "abdomen", "lcollar", "lthighbend", "lshldrbend"),
    "games105": ("rootjoint", "lhip", "lknee", "lankle", "ltoejoint", "pelvis_lowerback", "ltorso_clavicle"),
    "bandai": ("upperleg_l", "lowerleg_l", "foot_l", "toes_l", "upperarm_l", "lowerarm_l", "shoulder_l"),
    "unreal": ("thigh_l", "calf_l", "foot_l", "ball_l", "upperarm_l", "lowerarm_l", "clavicle_l", "spine_01"),
    "3dsmax_biped": ("bip01_l_thigh", "bip01_l_calf", "bip01_l_foot", "bip01_l_upperarm", "bip01_pelvis"),
}

REQUIRED_ROLES = ("Pelvis", "L_Hip", "R_Hip", "L_Knee", "R_Knee", "L_Ankle", "R_Ankle")


@dataclass(frozen=True)
class JointName:
    """One BVH joint name read as words: side (``"L"``, ``"R"`` or None) and role (see :func:`read_name`)."""

    side: str | None
    role: str | None
    words: tuple[str, ...]


def _split_words(name: str) -> list[str]:
    base = re.split(r"[:|]", name)[-1]
    words: list[str] = []
    for part in re.split(r"[_\-.\s]+", base):
        words += re.findall(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|\d+", part)
    low = [w.lower() for w in words]
    out: list[str] = []
    for w in low:  # glued side prefixes: ASF "lfemur", "rtoes"; all-lower "leftupleg"
        for side in ("left", "right", "l", "r"):
            rest = w[len(side) :]
            if w.startswith(side) and rest and any(rest.startswith(v) for v in _VOCAB) and w not in _VOCAB:
                out += [side, rest]
                break
        else:
            out.append(w)
    while len(out) > 1 and (out[0] in _PREFIXES or out[0].isdigit()):
        out = out[1:]
    return out


def read_name(name: str) -> JointName:
    """Side and role of a joint from its name alone.

    Roles: ``extra`` (fingers, twist helpers, end markers: never mapped), ``hipdummy``, ``thigh``, ``knee``,
    ``ankle``, ``toe``, ``clavicle``, ``shoulder`` (the word "shoulder": a clavicle or a shoulder, decided on
    the chain), ``upperarm``, ``elbow``, ``wrist``, ``head``, ``neck``, ``spine``, ``pelvis``, or None.
    """
    words = _split_words(name)
    side = None
    rest = []
    for w in words:
        if w in ("l", "left") and side is None:
            side = "L"
        elif w in ("r", "right") and side is None:
            side = "R"
        else:
            rest.append(w)
    core = "".join(w for w in rest if not w.isdigit())
    role = "extra" if any(w in _EXTRA_WHOLE_WORDS for w in rest) else _role(core, side)
    return JointName(side, role, tuple(words))


def _role(core: str, side: str | None) -> str | None:  # noqa: PLR0911, PLR0912 - one rule a line reads best
    if not core:
        return None
    if any(w in core for w in _EXTRA_WORDS):
        return "extra"
    if "hipjoint" in core:
        return "hipdummy"
    if "toe" in core or "ball" in core:
        return "toe"
    if "foot" in core or "ankle" in core or "heel" in core:
        return "ankle"
    if any(w in core for w in ("upleg", "upperleg", "thigh", "femur", "uleg")) or (core == "hip" and side):
        return "thigh"
    if any(w in core for w in ("knee", "shin", "tibia", "calf", "shank", "lowleg", "lowerleg", "leg")):
        return "knee"
    if "wrist" in core or "hand" in core:
        return "wrist"
    if any(w in core for w in ("elbow", "forearm", "radius", "ulna", "lowarm", "lowerarm")):
        return "elbow"
    if any(w in core for w in ("collar", "clavicle", "clav", "scapula")):
        return "clavicle"
    if any(w in core for w in ("humerus", "uparm", "upperarm", "shldr")):
        return "upperarm"
    if "shoulder" in core:
        return "shoulder"
    if "arm" in core:
        return "upperarm"
    if "head" in core:
        return "head"
    if "neck" in core:
        return "neck"
    if any(
        w in core
        for w in (
            "spine",
            "chest",
            "back",
            "abdom",
            "torso",
            "thorax",
            "waist",
            "belly",
            "lumbar",
            "thoracic",
            "stomach",
        )
    ):
        return "spine"
    if any(w in core for w in ("hips", "pelvis", "hip", "root", "cog", "center", "centre")):
        return "pelvis"
    return None


@dataclass(frozen=True)
class SkeletonMap:
    """A BVH skeleton's SMPL roles.

    Attributes:
        joints: SMPL body joint index -> BVH joint index, for every SMPL joint that has a source joint.
        convention: the naming convention that matched most names, or ``"generic"`` when none did.
        sides_from: ``"names"`` or ``"geometry"`` (left/right read from the rest pose).
        warnings: what could not be mapped and what was inferred.
    """

    joints: dict[int, int]
    convention: str
    sides_from: str
    warnings: tuple[str, ...]

    def named(self, names: list[str]) -> dict[str, str]:
        """SMPL joint name -> BVH joint name."""
        return {BODY_JOINT_NAMES[k]: names[b] for k, b in sorted(self.joints.items())}


class _Tree:
    def __init__(self, parents: list[int], rest: np.ndarray) -> None:
        self.parents = parents
        self.rest = rest
        self.children: list[list[int]] = [[] for _ in parents]
        for j, p in enumerate(parents):
            if p >= 0:
                self.children[p].append(j)
        self.depth = [0] * len(parents)
        for j, p in enumerate(parents):  # BVH lists parents before children
            self.depth[j] = self.depth[p] + 1 if p >= 0 else 0
        self._reach = [0.0] * len(parents)  # longest rest path to a leaf, children before parents
        for j in range(len(parents) - 1, -1, -1):
            for c in self.children[j]:
                bone = float(np.linalg.norm(rest[c] - rest[j]))
                self._reach[j] = max(self._reach[j], bone + self._reach[c])

    def ancestors(self, j: int) -> list[int]:
        """j and its ancestors up to the root, j first."""
        out = [j]
        while self.parents[out[-1]] >= 0:
            out.append(self.parents[out[-1]])
        return out

    def lca(self, *js: int) -> int:
        common = set(self.ancestors(js[0]))
        for j in js[1:]:
            common &= set(self.ancestors(j))
        return max(common, key=lambda a: self.depth[a])

    def path(self, top: int, bottom: int) -> list[int]:
        """Joints strictly below ``top`` down to ``bottom`` (inclusive), top to bottom."""
        up = self.ancestors(bottom)
        if top not in up:
            return []
        return up[: up.index(top)][::-1]

    def descendants(self, j: int) -> list[int]:
        out, todo = [], list(self.children[j])
        while todo:
            c = todo.pop()
            out.append(c)
            todo += self.children[c]
        return out

    def reach(self, j: int) -> float:
        """Longest rest path length from j down to a leaf [BVH units]."""
        return self._reach[j]


def detect_convention(names: list[str]) -> str:
    """The naming convention with the most matching joint names, ``"generic"`` when none matches."""
    if sum(n.lower().startswith("mixamorig") for n in names) >= 3:
        return "mixamo"
    norm = [re.sub(r"[\s\-]+", "_", n.lower()) for n in names]  # "Bip01 L Thigh" -> "bip01_l_thigh"
    low = set(norm) | {n.split(":")[-1] for n in norm}
    best, hits = "generic", 0
    for conv, keys in CONVENTIONS.items():
        h = sum(k in low for k in keys)
        if h > hits and h >= 3:
            best, hits = conv, h
    return best


def _first(path: list[int], reads: list[JointName], roles: tuple[str, ...]) -> int | None:
    return next((j for j in path if reads[j].role in roles), None)


def _last(path: list[int], reads: list[JointName], roles: tuple[str, ...]) -> int | None:
    return next((j for j in reversed(path) if reads[j].role in roles), None)


def _distinct(tree: _Tree, path: list[int], top: int) -> list[int]:
    """Joints of ``path`` not at the rest position of the joint before them (zero-length bones dropped)."""
    out, prev = [], tree.rest[top]
    for j in path:
        if np.linalg.norm(tree.rest[j] - prev) > 1e-6 * max(1.0, float(np.abs(tree.rest).max())):
            out.append(j)
        prev = tree.rest[j]
    return out


def _leg_roles(tree: _Tree, reads: list[JointName], pelvis: int, end: int) -> dict[str, int]:
    path = [j for j in tree.path(pelvis, end) if reads[j].role != "extra"]
    out: dict[str, int] = {}
    hip = _last(path, reads, ("thigh",))
    if hip is None:
        hip = _last(path, reads, ("hipdummy",))
    knee = _first(path[path.index(hip) + 1 :] if hip is not None else path, reads, ("knee",))
    ankle = _first(path, reads, ("ankle",))
    toe = _first(path, reads, ("toe",))
    dist = _distinct(tree, path, pelvis)
    if hip is None or knee is None or ankle is None:  # names incomplete: place by the chain's joints
        if ankle is None:
            ankle = dist[2] if len(dist) >= 3 else None
        above = [j for j in dist if j in tree.ancestors(ankle)[1:]] if ankle is not None else []
        if len(above) >= 3 and hip is None:  # a short pelvis->hip bone first (CMU LHipJoint style)
            lens = [
                float(np.linalg.norm(tree.rest[b] - tree.rest[a]))
                for a, b in zip(above, above[1:] + [ankle], strict=True)
            ]
            above = above[1:] if lens[0] < 0.5 * max(lens[1:]) else above
        if hip is None and above:
            hip = above[0]
        if knee is None and hip is not None:
            mid = [j for j in above if tree.depth[j] > tree.depth[hip]]
            knee = mid[-1] if mid else None
    for role, j in (("hip", hip), ("knee", knee), ("ankle", ankle), ("toe", toe)):
        if j is not None:
            out[role] = j
    if "toe" not in out and ankle is not None:
        below = [j for j in _distinct(tree, tree.descendants(ankle)[::-1], ankle) if reads[j].role != "extra"]
        kids = [c for c in tree.children[ankle] if reads[c].role != "extra"]
        if kids:
            out["toe"] = kids[0]
        elif below:
            out["toe"] = below[0]
    return out


def _arm_roles(tree: _Tree, reads: list[JointName], chest: int, wrist: int) -> dict[str, int]:
    path = [j for j in tree.path(chest, wrist) if reads[j].role != "extra"]
    elbow = _first(path, reads, ("elbow",))
    dist = _distinct(tree, path, chest)
    if elbow is None:  # by position: the joint before the wrist on the chain
        before = [j for j in dist if j != wrist]
        elbow = before[-1] if before else None
    upper = [j for j in path if j != wrist and (elbow is None or tree.depth[j] < tree.depth[elbow])]
    out: dict[str, int] = {"wrist": wrist}
    if elbow is not None:
        out["elbow"] = elbow
    clav = _last(upper, reads, ("clavicle",))
    if clav is not None:
        after = [j for j in upper if tree.depth[j] > tree.depth[clav]]
        sh = _first(after, reads, ("shoulder", "upperarm"))
        if sh is None and after:
            sh = after[0]
        out["clavicle"] = clav
    else:
        named = [j for j in upper if reads[j].role in ("shoulder", "upperarm")]
        pts = named or [j for j in upper if j in dist]
        if len(pts) >= 2:
            out["clavicle"], sh = pts[0], pts[1]
        else:
            sh = pts[0] if pts else None
    if sh is not None:
        out["shoulder"] = sh
    return out


_SMPL_LEG = {"hip": (1, 2), "knee": (4, 5), "ankle": (7, 8), "toe": (10, 11)}
_SMPL_ARM = {"clavicle": (13, 14), "shoulder": (16, 17), "elbow": (18, 19), "wrist": (20, 21)}


def _side_candidates(reads: list[JointName], role: str, side: str) -> list[int]:
    return [j for j, r in enumerate(reads) if r.role == role and r.side == side]


def _geometric_limbs(tree: _Tree, reads: list[JointName]) -> tuple[dict[str, int], list[str]]:
    """Both legs, both arms and the head from the hierarchy and rest pose alone (names unused).

    The legs are the most similar pair of long sibling subtrees nearest the root; the arms the pair nearest
    the legs' branch point inside the remaining (upper-body) subtree; the head the longest remaining chain
    there. Left/right: up = from the feet to the arms' branch point, forward = the feet's last bones, left =
    up × forward.

    Returns:
        {"pelvis", "L_leg", "R_leg" (the legs' first joints), "L_arm", "R_arm", "head"} (arms/head when
        found).
    """
    usable = {j for j in range(len(reads)) if reads[j].role != "extra"}

    def length(c: int) -> float:
        return float(np.linalg.norm(tree.rest[c] - tree.rest[tree.parents[c]])) + tree.reach(c)

    def pair_under(j: int, min_len: float) -> tuple[int, int] | None:
        kids = [c for c in tree.children[j] if c in usable and length(c) > min_len]
        pairs = [
            (a, b)
            for i, a in enumerate(kids)
            for b in kids[i + 1 :]
            if min(length(a), length(b)) > 0.9 * max(length(a), length(b))
        ]
        return max(pairs, key=lambda ab: min(length(ab[0]), length(ab[1]))) if pairs else None

    scale = max(tree.reach(0), 1e-12)
    legs = next(
        (
            (j, pr)
            for j in sorted(usable, key=lambda j: tree.depth[j])
            if (pr := pair_under(j, 0.25 * scale)) is not None
        ),
        None,
    )
    if legs is None:
        return {}, ["no pair of leg chains found in the hierarchy"]
    branch, (la, lb) = legs
    feet = [_deep_leaf(tree, reads, c) for c in (la, lb)]
    floor = 0.5 * (tree.rest[feet[0]] + tree.rest[feet[1]])
    ends: dict[str, int] = {"pelvis": branch}
    arms, chest = None, None
    for c in (c for c in tree.children[branch] if c in usable and c not in (la, lb)):
        for j in sorted([c] + tree.descendants(c), key=lambda x: tree.depth[x]):
            if j in usable and (pr := pair_under(j, 0.2 * min(length(la), length(lb)))) is not None:
                arms, chest = pr, j
                break
        if arms:
            break
    top = tree.rest[chest] if chest is not None else tree.rest[branch]
    up = top - floor
    up = up / max(float(np.linalg.norm(up)), 1e-12)
    fwd = np.zeros(3)
    for f in feet:
        v = tree.rest[f] - tree.rest[tree.parents[f]]
        fwd += v - (v @ up) * up
    notes = []
    if np.linalg.norm(fwd) < 1e-6 * scale:
        notes.append("left/right could not be told from the rest pose (the feet point nowhere); assumed")
        fwd = np.cross(up, [1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.cross(up, [0.0, 1.0, 0.0])
    left = np.cross(up, fwd)

    def lateral(c: int) -> float:
        return float((tree.rest[_deep_leaf(tree, reads, c)] - tree.rest[branch]) @ left)

    ends["L_leg"], ends["R_leg"] = (la, lb) if lateral(la) > lateral(lb) else (lb, la)
    if arms is not None and chest is not None:
        ends["chest"] = chest
        ends["L_arm"], ends["R_arm"] = arms if lateral(arms[0]) > lateral(arms[1]) else arms[::-1]
        rest_kids = [c for c in tree.children[chest] if c in usable and c not in arms]
        if rest_kids:
            ends["head"] = _deep_leaf(tree, reads, max(rest_kids, key=length))
    return ends, notes


def _geometric_leg(tree: _Tree, reads: list[JointName], pelvis: int, first: int) -> dict[str, int]:
    """Hip/knee/ankle/toe on an unnamed leg chain: a short last bone is the foot (the leaf is the toe)."""
    chain = _distinct(
        tree,
        [j for j in tree.path(pelvis, _deep_leaf(tree, reads, first)) if reads[j].role != "extra"],
        pelvis,
    )
    lens = [float(np.linalg.norm(tree.rest[j] - tree.rest[tree.parents[j]])) for j in chain]
    if len(chain) >= 4 and lens[-1] < 0.5 * lens[-2]:
        return dict(zip(("hip", "knee", "ankle", "toe"), chain[-4:], strict=True))
    if len(chain) >= 3:
        return dict(zip(("hip", "knee", "ankle"), chain[-3:], strict=True))
    return {}


def map_skeleton(
    names: list[str], parents: list[int], rest: np.ndarray, overrides: dict[str, str] | None = None
) -> SkeletonMap:
    """SMPL roles of a BVH skeleton.

    Args:
        names: BVH joint names (end sites excluded), in file order.
        parents: parent index of each joint (-1 for the root).
        rest: (J, 3) rest positions in the file's frame and units (joints only).
        overrides: SMPL joint name -> BVH joint name, applied over what was detected.

    Returns:
        The mapping; roles of :data:`REQUIRED_ROLES` that could not be found are missing from ``joints``.

    Raises:
        KeyError: an override names an unknown SMPL joint or a joint the file does not have.
    """
    tree = _Tree(parents, np.asarray(rest, dtype=np.float64))
    reads = [read_name(n) for n in names]
    warnings: list[str] = []
    sides_from = "names"
    ankles = {s: _side_candidates(reads, "ankle", s) for s in ("L", "R")}
    wrists = {s: _side_candidates(reads, "wrist", s) for s in ("L", "R")}
    heads = [j for j, r in enumerate(reads) if r.role == "head" and r.side is None]
    head = min(heads, key=lambda j: tree.depth[j]) if heads else None
    if ankles["L"] and ankles["R"]:
        pelvis, legs, arm_end = _named_limbs(tree, reads, ankles, wrists, head)
    else:
        ends, notes = _geometric_limbs(tree, reads)
        warnings += notes
        if not ends:
            return SkeletonMap({}, detect_convention(names), "geometry", tuple(warnings))
        sides_from = "geometry"
        warnings.append("legs and arms found from the hierarchy and rest pose (the joint names do not say)")
        pelvis, head, legs, arm_end = _limbs_from_ends(tree, reads, ends, head)
    idx: dict[int, int] = {0: pelvis}
    for s, k in (("L", 0), ("R", 1)):
        for role, j in legs[s].items():
            idx[_SMPL_LEG[role][k]] = j
    chest = None
    if len(arm_end) == 2:
        chest = tree.lca(arm_end["L"], arm_end["R"], *([head] if head is not None else []))
        if chest == pelvis or pelvis not in tree.ancestors(chest):
            chest = None
    if chest is not None:
        _chest_roles(tree, reads, idx, pelvis=pelvis, chest=chest, arm_end=arm_end)
    if head is not None and pelvis in tree.ancestors(head) and head != pelvis:
        _head_roles(tree, reads, idx, chest=chest, head=head)
    _apply_overrides(idx, names, overrides or {})
    used = list(idx.values())
    dup = sorted({names[b] for b in used if used.count(b) > 1})
    if dup:
        warnings.append(f"one source joint drives several SMPL joints: {', '.join(dup)}")
    unmapped = [BODY_JOINT_NAMES[k] for k in range(22) if k not in idx]
    if unmapped:
        warnings.append(f"no source joint for SMPL {', '.join(unmapped)} (follows its parent)")
    return SkeletonMap(idx, detect_convention(names), sides_from, tuple(warnings))


def _named_limbs(tree: _Tree, reads: list[JointName], ankles: dict[str, list[int]], wrists: dict[str, list[int]],
                 head: int | None) -> tuple[int, dict[str, dict[str, int]], dict[str, int]]:
    """Pelvis, leg roles per side and arm ends (the wrists) of a skeleton whose joint names say the sides."""
    leg_end = {}
    arm_end: dict[str, int] = {}
    for s in ("L", "R"):
        a = min(ankles[s], key=lambda j: tree.depth[j])
        toes = [j for j in tree.descendants(a) if reads[j].role == "toe"]
        leg_end[s] = min(toes, key=lambda j: tree.depth[j]) if toes else a
        if wrists[s]:
            arm_end[s] = min(wrists[s], key=lambda j: tree.depth[j])
    pelvis = tree.lca(leg_end["L"], leg_end["R"], *([head] if head is not None else []))
    legs = {s: _leg_roles(tree, reads, pelvis, leg_end[s]) for s in ("L", "R")}
    return pelvis, legs, arm_end


def _limbs_from_ends(tree: _Tree, reads: list[JointName], ends: dict[str, int], head: int | None
                     ) -> tuple[int, int | None, dict[str, dict[str, int]], dict[str, int]]:
    """Pelvis, head, leg roles per side and arm ends from the limb ends found in the hierarchy and rest pose."""
    head = head if head is not None else ends.get("head")
    pelvis = ends["pelvis"]
    if head is not None and pelvis not in tree.ancestors(head):
        head = ends.get("head")
    legs = {s: _geometric_leg(tree, reads, pelvis, ends[f"{s}_leg"]) for s in ("L", "R")}
    arm_end: dict[str, int] = {}
    for s in ("L", "R"):
        if f"{s}_arm" in ends:
            arm = [
                j
                for j in tree.path(ends["chest"], _deep_leaf(tree, reads, ends[f"{s}_arm"]))
                if reads[j].role != "extra"
            ]
            arm_end[s] = _wrist_on_chain(tree, arm)
    return pelvis, head, legs, arm_end


def _chest_roles(tree: _Tree, reads: list[JointName], idx: dict[int, int], *, pelvis: int, chest: int,
                 arm_end: dict[str, int]) -> None:
    """Chest, both arms and the SMPL Torso / Spine (the joints nearest 1/3 and 2/3 of the pelvis -> chest
    path) into ``idx``."""
    idx[9] = chest
    for s, k in (("L", 0), ("R", 1)):
        for role, j in _arm_roles(tree, reads, chest, arm_end[s]).items():
            idx[_SMPL_ARM[role][k]] = j
    between = [j for j in tree.path(pelvis, chest)[:-1] if reads[j].role != "extra"]
    if between:
        steps = [float(np.linalg.norm(tree.rest[j] - tree.rest[tree.parents[j]])) for j in between]
        cum = np.cumsum(steps)
        total = float(cum[-1]) + float(np.linalg.norm(tree.rest[chest] - tree.rest[tree.parents[chest]]))
        if len(between) <= 2:
            picks = list(range(len(between)))
        else:
            first = int(np.argmin(np.abs(cum[:-1] - total / 3)))
            picks = [first, first + 1 + int(np.argmin(np.abs(cum[first + 1 :] - 2 * total / 3)))]
        for smpl, i in zip((3, 6), picks, strict=False):
            idx[smpl] = between[i]


def _head_roles(tree: _Tree, reads: list[JointName], idx: dict[int, int], *, chest: int | None, head: int) -> None:
    """Head, and the neck on the chest -> head path (a joint named so, else the first), into ``idx``."""
    idx[15] = head
    if chest is not None and chest in tree.ancestors(head):
        neck_path = [j for j in tree.path(chest, head)[:-1] if reads[j].role != "extra"]
        neck = _first(neck_path, reads, ("neck",))
        if neck is None and neck_path:
            neck = neck_path[0]
        if neck is not None:
            idx[12] = neck


def _apply_overrides(idx: dict[int, int], names: list[str], overrides: dict[str, str]) -> None:
    low = {n.lower(): i for i, n in enumerate(names)} | {
        n.split(":")[-1].lower(): i for i, n in enumerate(names)
    }
    for smpl, bvh in overrides.items():
        if smpl not in BODY_JOINT_NAMES:
            raise KeyError(
                f"unknown SMPL joint {smpl!r} in the joint map; valid: {', '.join(BODY_JOINT_NAMES)}"
            )
        if str(bvh).lower() not in low:
            raise KeyError(f"the joint map names source joint {bvh!r} for {smpl}; the file has no such joint")
        idx[BODY_JOINT_NAMES.index(smpl)] = low[str(bvh).lower()]


def _deep_leaf(tree: _Tree, reads: list[JointName], j: int) -> int:
    """The end of the longest non-extra chain below j."""
    while True:
        kids = [c for c in tree.children[j] if reads[c].role != "extra"]
        if not kids:
            return j
        j = max(kids, key=lambda c: np.linalg.norm(tree.rest[c] - tree.rest[j]) + tree.reach(c))


def _wrist_on_chain(tree: _Tree, arm: list[int]) -> int:
    """On an unnamed arm chain: the first joint whose children fan out (fingers), else the fourth joint
    from the chest (clavicle, shoulder, elbow, wrist), else the last."""
    for j in arm:
        if len(tree.children[j]) >= 2:
            return j
    return arm[min(3, len(arm) - 1)]
