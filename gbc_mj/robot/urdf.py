"""URDF reading and pre-processing before MuJoCo sees it (xml.etree; no regex editing).

MuJoCo's URDF importer drops joint velocity limits, resolves mesh paths in ways that changed across versions
and silently fixes broken trees in surprising ways, so :func:`parse_urdf` validates the tree itself (one root,
no loop, known joint types), keeps ``<limit velocity effort>``, and :func:`prepare_urdf` rewrites every mesh
filename to an absolute path, drops visuals unless asked, repairs invalid inertials and writes an explicit
``<mujoco><compiler>`` block.
"""

from __future__ import annotations

import logging
import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gbc_mj.errors import CompileError

_LOG = logging.getLogger(__name__)

JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar", "spherical")
# Mass/inertia given to links without a valid <inertial>: small enough not to change the robot's mass
# (1 g vs tens of kg) but above MuJoCo's mjMINVAL so the compiler accepts moving bodies.
TINY_MASS_KG = 1e-3
TINY_INERTIA = 1e-7  # [kg m^2]; a 1 g sphere of radius ~1 cm has 4e-8


@dataclass(frozen=True)
class UrdfJoint:
    """One URDF joint as written (limits in the file's units: rad, m, N·m, rad/s)."""

    name: str
    type: str
    parent: str
    child: str
    axis: tuple[float, float, float]
    lower: float
    upper: float
    effort: float  # nan = not given
    velocity: float  # nan = not given
    has_limit: bool


@dataclass(frozen=True)
class UrdfTree:
    """The validated kinematic tree of a URDF."""

    name: str
    root: str
    links: tuple[str, ...]
    joints: tuple[UrdfJoint, ...]

    def parent_joint(self) -> dict[str, UrdfJoint]:
        """child link -> the joint that attaches it."""
        return {j.child: j for j in self.joints}

    def children(self) -> dict[str, list[str]]:
        out: dict[str, list[str]] = {name: [] for name in self.links}
        for j in self.joints:
            out[j.parent].append(j.child)
        return out

    def depth_first(self) -> list[str]:
        """Links in depth-first order from the root (MuJoCo's body order)."""
        kids, out, stack = self.children(), [], [self.root]
        while stack:
            link = stack.pop()
            out.append(link)
            stack.extend(reversed(kids[link]))
        return out


def _floats(text: str | None, n: int, default: tuple[float, ...], where: str) -> tuple[float, ...]:
    if text is None:
        return default
    try:
        vals = tuple(float(v) for v in text.split())
    except ValueError:
        raise CompileError(f"{where}: expected {n} numbers, got {text!r}") from None
    if len(vals) != n:
        raise CompileError(f"{where}: expected {n} numbers, got {text!r}")
    return vals


def _opt_float(el: ET.Element | None, key: str, where: str, default: float = math.nan) -> float:
    if el is None or el.get(key) is None:
        return default
    try:
        return float(el.get(key, ""))
    except ValueError:
        raise CompileError(f"{where}: <limit {key}={el.get(key)!r}> is not a number") from None


def parse_xml(text: str, path: str | os.PathLike[str]) -> ET.Element:
    """Parse XML text, mapping syntax errors to a one-line CompileError naming the file."""
    try:
        return ET.fromstring(text)
    except ET.ParseError as exc:
        raise CompileError(f"{path}: malformed XML: {exc}") from None


def parse_urdf(text: str, path: str | os.PathLike[str]) -> tuple[ET.Element, UrdfTree]:
    """Parse and validate a URDF document.

    Args:
        text: URDF XML (xacro already expanded).
        path: the file it came from, for error messages.

    Returns:
        The XML root element and the validated tree.

    Raises:
        CompileError: malformed XML, a missing/duplicate name, an unknown joint type, a joint naming a missing
            link, a link with two parents, several roots, or a loop.
    """
    root = parse_xml(text, path)
    if root.tag != "robot":
        raise CompileError(f"{path}: root element is <{root.tag}>, a URDF needs <robot>")
    links = _link_names(root, path)
    known = set(links)
    parent_of: dict[str, str] = {}
    joints = [_parse_joint(el, path, known, parent_of) for el in root.findall("joint")]
    roots = [lk for lk in links if lk not in parent_of]
    if len(roots) > 1:
        raise CompileError(f"{path}: several root links ({', '.join(roots)}); a robot needs one tree")
    if not roots:
        raise CompileError(f"{path}: every link has a parent: the joints form a loop")
    tree = UrdfTree(
        name=root.get("name", Path(path).stem), root=roots[0], links=tuple(links), joints=tuple(joints)
    )
    reached = set(tree.depth_first())
    if len(reached) != len(links):
        lost = sorted(known - reached)
        raise CompileError(f"{path}: links {', '.join(lost)} form a loop not connected to root '{roots[0]}'")
    return root, tree


def _link_names(root: ET.Element, path: str | os.PathLike[str]) -> list[str]:
    """The names of the <link> elements, in document order (each present and unique; at least one)."""
    links: list[str] = []
    for el in root.findall("link"):
        name = el.get("name")
        if not name:
            raise CompileError(f"{path}: a <link> has no name attribute")
        if name in links:
            raise CompileError(f"{path}: link '{name}' is defined twice")
        links.append(name)
    if not links:
        raise CompileError(f"{path}: the URDF has no <link>")
    return links


def _parse_joint(el: ET.Element, path: str | os.PathLike[str], known: set[str],
                 parent_of: dict[str, str]) -> UrdfJoint:
    """One <joint> element, checked against the ``known`` links; records its child in ``parent_of``."""
    name = el.get("name") or ""
    where = f"{path}: joint '{name}'"
    if not name:
        raise CompileError(f"{path}: a <joint> has no name attribute")
    jtype = el.get("type", "")
    if jtype not in JOINT_TYPES:
        raise CompileError(f"{where}: unknown type '{jtype}' (valid: {', '.join(JOINT_TYPES)})")
    pe, ce = el.find("parent"), el.find("child")
    parent = pe.get("link", "") if pe is not None else ""
    child = ce.get("link", "") if ce is not None else ""
    for role, link in (("parent", parent), ("child", child)):
        if link not in known:
            raise CompileError(f"{where}: <{role} link='{link}'> names no <link>")
    if child in parent_of:
        raise CompileError(
            f"{where}: link '{child}' already has parent '{parent_of[child]}' "
            "(a link can have one parent joint; loops are not supported)"
        )
    parent_of[child] = parent
    ax = el.find("axis")
    axis = _floats(ax.get("xyz") if ax is not None else None, 3, (1.0, 0.0, 0.0), f"{where} <axis xyz>")
    lim = el.find("limit")
    if lim is None and jtype in ("revolute", "prismatic"):
        _LOG.warning("%s: %s joint without <limit>; treated as unlimited", where, jtype)
    return UrdfJoint(
        name=name,
        type=jtype,
        parent=parent,
        child=child,
        axis=axis,  # type: ignore[arg-type]
        lower=_opt_float(lim, "lower", where, 0.0),
        upper=_opt_float(lim, "upper", where, 0.0),
        effort=_opt_float(lim, "effort", where),
        velocity=_opt_float(lim, "velocity", where),
        has_limit=lim is not None and jtype in ("revolute", "prismatic"),
    )


def strip_world_link(root: ET.Element, tree: UrdfTree, path: str | os.PathLike[str]) -> UrdfTree:
    """Remove a leading ``world`` link and its fixed/floating joint (the free joint is added later)."""
    if tree.root != "world":
        return tree
    kids = [j for j in tree.joints if j.parent == "world"]
    if len(kids) != 1:
        raise CompileError(
            f"{path}: link 'world' has {len(kids)} child joints; expected one to the robot root"
        )
    joint = kids[0]
    if joint.type not in ("fixed", "floating"):
        raise CompileError(
            f"{path}: joint '{joint.name}' from 'world' is {joint.type}; expected fixed/floating"
        )
    for el in list(root):
        if (el.tag == "link" and el.get("name") == "world") or (
            el.tag == "joint" and el.get("name") == joint.name
        ):
            root.remove(el)
    return UrdfTree(
        name=tree.name,
        root=joint.child,
        links=tuple(lk for lk in tree.links if lk != "world"),
        joints=tuple(j for j in tree.joints if j is not joint),
    )


def _package_root(pkg: str, start: Path) -> Path | None:
    """Package ``pkg`` above ``start``: a folder whose package.xml names it, or a folder called ``pkg``."""
    for d in (start, *start.parents):
        px = d / "package.xml"
        if px.is_file():
            try:
                name = ET.parse(px).getroot().findtext("name")
            except ET.ParseError:
                name = None
            if name and name.strip() == pkg:
                return d
        if d.name == pkg:
            return d
    return None


def resolve_mesh(uri: str, urdf_path: Path, packages: Mapping[str, Path], meshdir: Path | None) -> Path:
    """Absolute path of a mesh filename as written in a URDF (the first candidate that exists).

    ``package://pkg/rest`` -> ``packages[pkg]/rest`` (or a package found above the URDF by package.xml/folder
    name); ``file://`` and absolute paths as they are; relative paths against the URDF's own
    ``<mujoco><compiler meshdir>`` and the URDF folder; finally ``meshdir/basename`` (MuJoCo's strippath).
    Returns the first candidate even if none exists (the caller reports it).
    """
    base = urdf_path.parent
    cands: list[Path] = []
    if uri.startswith("package://"):
        pkg, _, rest = uri[len("package://") :].partition("/")
        pdir = packages.get(pkg) or _package_root(pkg, base)
        if pdir is not None:
            cands.append(Path(pdir) / rest)
        cands.append(base.parent / rest)  # the usual layout: <pkg>/urdf/x.urdf with <pkg>/meshes/...
        rel = Path(rest)
    elif uri.startswith("file://"):
        cands.append(Path(uri[len("file://") :]))
        rel = Path(uri[len("file://") :])
    else:
        rel = Path(uri)
        if rel.is_absolute():
            cands.append(rel)
        else:
            if meshdir is not None:
                cands.append(meshdir / rel)
            cands.append(base / rel)
    if meshdir is not None:
        cands.append(meshdir / rel.name)
    for c in cands:
        if c.is_file():
            return c.resolve()
    return cands[0].absolute()


def _repair_inertial(link: ET.Element, where: str) -> bool:
    """Give a link a tiny valid inertial if it has none, a non-positive mass or a non-PD inertia."""
    inertial = link.find("inertial")
    mass = math.nan
    tensor = None
    if inertial is not None:
        me, ie = inertial.find("mass"), inertial.find("inertia")
        try:
            mass = float(me.get("value", "nan")) if me is not None else math.nan
            if ie is not None:
                k = {a: float(ie.get(a, "0")) for a in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
                tensor = np.array(
                    [
                        [k["ixx"], k["ixy"], k["ixz"]],
                        [k["ixy"], k["iyy"], k["iyz"]],
                        [k["ixz"], k["iyz"], k["izz"]],
                    ]
                )
        except ValueError:
            mass = math.nan
    ok_mass = math.isfinite(mass) and mass > 0
    if ok_mass and tensor is None:
        ET.SubElement(
            inertial,
            "inertia",
            ixx=repr(TINY_INERTIA),
            iyy=repr(TINY_INERTIA),  # type: ignore[arg-type]
            izz=repr(TINY_INERTIA),
            ixy="0",
            ixz="0",
            iyz="0",
        )
        return True
    if ok_mass and tensor is not None and np.isfinite(tensor).all():
        evals, evecs = np.linalg.eigh(tensor)
        if evals.min() > 0:
            return False
        # Keep the principal axes, lift non-positive moments (balanceinertia then fixes the triangle rule).
        evals = np.maximum(evals, TINY_INERTIA)
        fixed = evecs @ np.diag(evals) @ evecs.T
        ie = inertial.find("inertia")  # type: ignore[union-attr]
        for (a, b), key in zip(
            ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)),
            ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"),
            strict=True,
        ):
            ie.set(key, repr(float(fixed[a, b])))  # type: ignore[union-attr]
        _LOG.info("%s: inertia not positive definite; moments lifted to >= %g", where, TINY_INERTIA)
        return True
    if inertial is not None:
        link.remove(inertial)
    new = ET.SubElement(link, "inertial")
    ET.SubElement(new, "origin", xyz="0 0 0", rpy="0 0 0")
    ET.SubElement(new, "mass", value=repr(TINY_MASS_KG))
    ET.SubElement(
        new,
        "inertia",
        ixx=repr(TINY_INERTIA),
        iyy=repr(TINY_INERTIA),
        izz=repr(TINY_INERTIA),
        ixy="0",
        ixz="0",
        iyz="0",
    )
    _LOG.debug("%s: no valid <inertial>; given %g kg", where, TINY_MASS_KG)
    return True


@dataclass(frozen=True)
class PreparedUrdf:
    """A URDF ready for ``MjSpec.from_string``: absolute mesh paths and an explicit compiler block."""

    text: str
    tree: UrdfTree
    mesh_files: tuple[Path, ...]
    collision_names: dict[str, tuple[str, ...]]  # link -> collision names as written ("" = unnamed)
    repaired_links: tuple[str, ...]


def prepare_urdf(
    text: str, path: Path, packages: Mapping[str, Path], *, keep_visual: bool, fusestatic: bool
) -> PreparedUrdf:
    """Validate a URDF and rewrite it for MuJoCo 4.

    Args:
        text: URDF XML.
        path: its file (mesh paths are relative to it).
        packages: package name -> folder, for ``package://``.
        keep_visual: keep ``<visual>`` elements (their meshes must then exist).
        fusestatic: value of the compiler's fusestatic flag.

    Raises:
        CompileError: bad tree (see :func:`parse_urdf`) or a mesh file that does not exist.
    """
    root, tree = parse_urdf(text, path)
    tree = strip_world_link(root, tree, path)
    meshdir: Path | None = None
    for mj in root.findall("mujoco"):
        comp = mj.find("compiler")
        if comp is not None and comp.get("meshdir"):
            meshdir = (path.parent / comp.get("meshdir", "")).resolve()
        root.remove(mj)
    meshes: list[Path] = []
    collision_names: dict[str, tuple[str, ...]] = {}
    repaired: list[str] = []
    for link in root.findall("link"):
        lname = link.get("name", "")
        kinds = ("collision", "visual") if keep_visual else ("collision",)
        if not keep_visual:
            for vis in link.findall("visual"):
                link.remove(vis)
        collision_names[lname] = tuple(c.get("name", "") for c in link.findall("collision"))
        for kind in kinds:
            for el in link.findall(kind):
                for mesh in el.iter("mesh"):
                    uri = mesh.get("filename", "")
                    resolved = resolve_mesh(uri, path, packages, meshdir)
                    if not resolved.is_file():
                        raise CompileError(
                            f"{path}: link '{lname}' {kind} mesh '{uri}' not found (looked for {resolved}); "
                            "map its package with --package NAME=DIR"
                        )
                    mesh.set("filename", str(resolved))
                    meshes.append(resolved)
        if _repair_inertial(link, f"{path}: link '{lname}'"):
            repaired.append(lname)
    mj = ET.Element("mujoco")
    ET.SubElement(
        mj,
        "compiler",
        discardvisual="false" if keep_visual else "true",
        fusestatic="true" if fusestatic else "false",
        balanceinertia="true",
        strippath="false",
        autolimits="true",
    )
    root.insert(0, mj)
    return PreparedUrdf(
        text=ET.tostring(root, encoding="unicode"),
        tree=tree,
        mesh_files=tuple(meshes),
        collision_names=collision_names,
        repaired_links=tuple(repaired),
    )
