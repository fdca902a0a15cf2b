"""The built-in robots' collision primitives against the real robots' link meshes.

Usage: ``python validation/collision_primitives.py [--shared ../shared] [--out validation/reports]``.

For every link of ``models/g1`` and ``models/h1`` that carries collision geometry, the link's real shape is
the union of the Unitree URDF's visual and collision meshes of that link and of the fixed links lumped into it
(head, logo, rubber hand, pelvis contour), read from the STL files (binary or ASCII, plain numpy) and placed
in the link frame by the URDF origins. The built-in models' link frames equal Unitree's
(``tests/test_builtin_models.py`` compares every joint origin), so both shapes are compared in one frame:

- **protrusion**: how far the primitives' surface reaches outside the convex hull of the link's mesh [m] (the
  largest, over points sampled on every primitive surface, of the largest facet-plane distance; points inside
  the hull count 0). A primitive outside the hull is fatter than the real link there: an arm swinging past it
  collides in the model where the real robot's arm passes free. Box corners stick out of rounded links by a
  few cm by construction, so this is an upper bound.
- **bounding boxes**: per axis, how far the primitives' bounding box extends past the mesh's (``+x`` = beyond
  the mesh's largest x, ``-x`` = below its smallest, ...): in which direction a primitive is too fat.
- **span**: the same in x and y against only the mesh points within the primitives' own z span, i.e. the
  limb's cross-section where the primitive is (a thigh capsule against the thigh, not the wider hip motor
  housing above it). Lateral (y) excess is what lets a hanging hand touch a thigh the real one misses.

Writes ``collision_primitives.md`` / ``.json``. ``tests/test_collision_primitives.py`` runs the same
measurement and bounds the lateral excess of every link.
"""

from __future__ import annotations

import argparse
import json
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from scipy.spatial import ConvexHull

from gbc_mj.robot.compile import compile_robot
from gbc_mj.robot.model import is_collision_geom
from gbc_mj.robot.registry import get_robot

REPO = Path(__file__).resolve().parents[1]
UNITREE_URDF = {"g1": "models/unitree_g1/g1_29dof_rev_1_0.urdf", "h1": "models/unitree_h1/urdf/h1.urdf"}


# ------------------------------------------------------------------------------------------------ meshes
def read_stl(path: Path) -> np.ndarray:
    """(V, 3) vertices of an STL file (binary or ASCII) [file units]."""
    raw = path.read_bytes()
    if len(raw) >= 84:
        n = int(np.frombuffer(raw, dtype="<u4", count=1, offset=80)[0])
        if len(raw) == 84 + 50 * n:  # binary, whatever the header says ("solid ..." headers are common)
            rec = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
            return np.frombuffer(raw, dtype=rec, count=n, offset=84)["v"].reshape(-1, 3).astype(np.float64)
    verts = [line.split()[1:4] for line in raw.decode("ascii", "replace").splitlines()
             if line.strip().startswith("vertex")]
    if not verts:
        raise ValueError(f"{path}: no triangles found")
    return np.asarray(verts, dtype=np.float64)


def _rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    quat = np.zeros(4)
    mujoco.mju_euler2Quat(quat, np.asarray(rpy, dtype=np.float64), "XYZ")
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, quat)
    return mat.reshape(3, 3)


def _origin(el: ET.Element | None) -> tuple[np.ndarray, np.ndarray]:
    o = el.find("origin") if el is not None else None
    xyz = np.array([float(v) for v in (o.get("xyz", "0 0 0") if o is not None else "0 0 0").split()])
    rpy = np.array([float(v) for v in (o.get("rpy", "0 0 0") if o is not None else "0 0 0").split()])
    return xyz, _rpy_matrix(rpy)


def _mesh_path(urdf: Path, filename: str) -> Path:
    name = filename.split("://", 1)[-1]
    for cand in (urdf.parent / name, urdf.parent / "meshes" / Path(name).name,
                 urdf.parent.parent / "meshes" / Path(name).name):
        if cand.is_file():
            return cand
    raise FileNotFoundError(f"{urdf}: mesh {filename!r} not found")


def link_meshes(urdf: Path) -> dict[str, np.ndarray]:
    """Per link with a moving joint: the (V, 3) vertices of its meshes and of the fixed links lumped into it,
    in the link frame [m]."""
    root = ET.parse(urdf).getroot()
    links = {ln.get("name"): ln for ln in root.findall("link")}
    fixed_parent: dict[str, tuple[str, np.ndarray, np.ndarray]] = {}
    for j in root.findall("joint"):
        if j.get("type") == "fixed":
            p, r = _origin(j)
            fixed_parent[j.find("child").get("link")] = (j.find("parent").get("link"), p, r)
    out: dict[str, list[np.ndarray]] = {}
    for name, link in links.items():
        pts = []
        for kind in ("visual", "collision"):
            for el in link.findall(kind):
                mesh = el.find("geometry/mesh")
                if mesh is None:
                    continue
                p, r = _origin(el)
                scale = np.array([float(v) for v in mesh.get("scale", "1 1 1").split()])
                pts.append((read_stl(_mesh_path(urdf, mesh.get("filename"))) * scale) @ r.T + p)
        if not pts:
            continue
        v = np.concatenate(pts)
        target = name
        while target in fixed_parent:  # up the fixed chain to the moving link it is lumped into
            parent, p, r = fixed_parent[target]
            v = v @ r.T + p
            target = parent
        out.setdefault(target, []).append(v)
    return {k: np.unique(np.concatenate(v).round(6), axis=0) for k, v in out.items()}


# ------------------------------------------------------------------------------------ primitive surfaces
def _sphere_dirs(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = np.pi * (1 + 5 ** 0.5) * i
    rho = np.sqrt(1 - z * z)
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1)


def primitive_surface(gtype: int, size: np.ndarray, n: int = 400) -> np.ndarray:
    """(P, 3) points on a MuJoCo primitive's surface in its own frame (sphere, capsule, cylinder, box)."""
    g = mujoco.mjtGeom
    if gtype == g.mjGEOM_SPHERE:
        return _sphere_dirs(n) * size[0]
    if gtype == g.mjGEOM_CAPSULE:
        d = _sphere_dirs(n) * size[0]
        return d + np.where(d[:, 2:] >= 0, 1.0, -1.0) * np.array([0.0, 0.0, size[1]])
    if gtype == g.mjGEOM_CYLINDER:
        a = np.linspace(0, 2 * np.pi, 72, endpoint=False)
        ring = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], 1) * size[0]
        return np.concatenate([ring + [0, 0, z] for z in np.linspace(-size[1], size[1], 5)])
    if gtype == g.mjGEOM_BOX:
        u = np.linspace(-1, 1, 9)
        grid = np.stack(np.meshgrid(u, u, u, indexing="ij"), -1).reshape(-1, 3)
        return grid[np.abs(grid).max(1) == 1] * size
    raise ValueError(f"geom type {gtype} is not a primitive this measurement knows")


@dataclass(frozen=True)
class LinkMeasure:
    """One link: its primitives vs its mesh, in the link frame [m]."""

    link: str
    geoms: tuple[str, ...]
    protrusion_m: float  # largest distance of a primitive surface point outside the mesh's convex hull
    protrusion_at: tuple[float, float, float]  # that point, link frame
    bbox_excess_m: dict[str, float]  # "+x", "-x", ...: primitive bbox past the mesh bbox (negative: inside)
    span_excess_m: dict[str, float]  # "+x", "-x", "+y", "-y": the same against the mesh points within the
    # primitives' own z span (a limb's cross-section, without the motor housing above or below it)
    mesh_bbox: tuple[tuple[float, ...], tuple[float, ...]]
    prim_bbox: tuple[tuple[float, ...], tuple[float, ...]]


def measure(robot_name: str, shared: Path) -> list[LinkMeasure]:
    """Every collision-carrying link of the built-in robot ``robot_name`` against Unitree's meshes."""
    robot = compile_robot(get_robot(robot_name))
    m = robot.model
    meshes = link_meshes(shared / UNITREE_URDF[robot_name])
    rows = []
    for b in range(1, m.nbody):
        gids = [g for g in range(m.ngeom) if m.geom_bodyid[g] == b and is_collision_geom(m, g)
                and g != robot.floor_geom_id]
        name = m.body(b).name
        if not gids or name not in meshes:
            continue
        pts = []
        for g in gids:
            mat = np.zeros(9)
            mujoco.mju_quat2Mat(mat, m.geom_quat[g])
            surf = primitive_surface(int(m.geom_type[g]), m.geom_size[g])
            pts.append(surf @ mat.reshape(3, 3).T + m.geom_pos[g])
        prim = np.concatenate(pts)
        v = meshes[name]
        hull = ConvexHull(v)
        out = (prim @ hull.equations[:, :3].T + hull.equations[:, 3]).max(1)  # > 0: outside that many metres
        k = int(np.argmax(out))
        lo, hi, plo, phi = v.min(0), v.max(0), prim.min(0), prim.max(0)
        excess = {}
        for i, ax in enumerate("xyz"):
            excess[f"+{ax}"] = float(phi[i] - hi[i])
            excess[f"-{ax}"] = float(lo[i] - plo[i])
        span = v[(v[:, 2] >= plo[2]) & (v[:, 2] <= phi[2])]
        slo, shi = (span.min(0), span.max(0)) if len(span) else (lo, hi)
        span_excess = {}
        for i, ax in enumerate("xy"):
            span_excess[f"+{ax}"] = float(phi[i] - shi[i])
            span_excess[f"-{ax}"] = float(slo[i] - plo[i])
        rows.append(LinkMeasure(name, tuple(m.geom(g).name for g in gids), max(float(out[k]), 0.0),
                                tuple(float(x) for x in prim[k]), excess, span_excess,
                                (tuple(lo.round(4)), tuple(hi.round(4))),
                                (tuple(plo.round(4)), tuple(phi.round(4)))))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--shared", type=Path, default=REPO.parent / "shared")
    ap.add_argument("--out", type=Path, default=REPO / "validation" / "reports")
    ap.add_argument("--robots", nargs="+", default=["g1", "h1"])
    a = ap.parse_args()
    res = {r: [row.__dict__ for row in measure(r, a.shared)] for r in a.robots}
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "collision_primitives.json").write_text(json.dumps(res, indent=1) + "\n")
    lines = ["# Collision primitives vs the real robots' link meshes", "",
             "Generated by `validation/collision_primitives.py` (method in its docstring). Protrusion = how "
             "far the link's primitives reach outside the convex hull of Unitree's link mesh (fixed links "
             "lumped in); bbox = how far the primitives' bounding box extends past the mesh's on each side "
             "(negative = inside); span = the same against the mesh within the primitives' own z range (the "
             "limb's cross-section). All in cm, link frame.", ""]
    for robot, rows in res.items():
        lines += [f"## {robot}", "",
                  "| link | geoms | protrusion | at (x, y, z) | bbox +x | -x | +y | -y | +z | -z "
                  "| span +x | -x | +y | -y |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in rows:
            ex, sp = r["bbox_excess_m"], r["span_excess_m"]
            at = ", ".join(f"{100 * c:.1f}" for c in r["protrusion_at"])
            cells = [f"{100 * ex[k]:.1f}" for k in ("+x", "-x", "+y", "-y", "+z", "-z")]
            cells += [f"{100 * sp[k]:.1f}" for k in ("+x", "-x", "+y", "-y")]
            head = f"| {r['link']} | {', '.join(r['geoms'])} | {100 * r['protrusion_m']:.1f} | ({at}) | "
            lines.append(head + " | ".join(cells) + " |")
        lines.append("")
    (a.out / "collision_primitives.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
