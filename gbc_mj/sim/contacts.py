"""Floor distances, floor contacts and robot-robot penetration, computed from MuJoCo states in bulk.

Everything here is vectorised over frames: the per-frame replay loop only copies body poses and the raw contact
list out of ``MjData``; geometry is evaluated afterwards on whole arrays.

The floor is the model's plane geom ``floor`` (world frame, normal = its local +z). The signed distance of a
convex geom to it is the height of the geom's lowest point along that normal (negative = penetration depth), which
is exactly what MuJoCo's plane collision functions return as ``contact.dist`` for spheres, capsules, boxes and
meshes (meshes: their vertices).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from gbc_mj.transforms import quat_to_mat

_G = mujoco.mjtGeom


@dataclass(frozen=True)
class FloorFrame:
    """The floor plane in world coordinates: point ``origin_w`` (3,) and unit normal ``normal_w`` (3,)."""

    origin_w: np.ndarray
    normal_w: np.ndarray


def floor_frame(model: mujoco.MjModel, floor_geom_id: int) -> FloorFrame:
    """The world pose of the (static, world-body) floor plane geom."""
    rot = quat_to_mat(np.asarray(model.geom_quat[floor_geom_id], dtype=np.float64))
    return FloorFrame(np.array(model.geom_pos[floor_geom_id], dtype=np.float64), rot[:, 2].copy())


def _mesh_vertices(model: mujoco.MjModel, mesh_id: int) -> np.ndarray:
    adr, num = int(model.mesh_vertadr[mesh_id]), int(model.mesh_vertnum[mesh_id])
    return np.array(model.mesh_vert[adr:adr + num], dtype=np.float64)


def geom_poses(model: mujoco.MjModel, geom_ids: np.ndarray, body_pos_w: np.ndarray,
               body_quat_w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World poses of geoms from body poses (what ``mj_kinematics`` computes, done in bulk).

    Args:
        model: the compiled model.
        geom_ids: (G,) geom indices.
        body_pos_w: (T, B, 3) body positions [m]. body_quat_w: (T, B, 4) body orientations, wxyz.

    Returns:
        pos (T, G, 3) [m] and rotation matrices (T, G, 3, 3), geom -> world.
    """
    geom_ids = np.asarray(geom_ids, dtype=np.int64)
    bid = model.geom_bodyid[geom_ids]
    r_body = quat_to_mat(body_quat_w[:, bid])                       # (T, G, 3, 3)
    r_local = quat_to_mat(np.asarray(model.geom_quat[geom_ids], dtype=np.float64))  # (G, 3, 3)
    pos = body_pos_w[:, bid] + np.einsum("tgij,gj->tgi", r_body, model.geom_pos[geom_ids])
    return pos, np.einsum("tgij,gjk->tgik", r_body, r_local)


def geom_floor_distance(model: mujoco.MjModel, geom_ids: np.ndarray, body_pos_w: np.ndarray,
                        body_quat_w: np.ndarray, floor: FloorFrame) -> np.ndarray:
    """Signed distance [m] of each geom's lowest point to the floor plane, (T, G); negative = penetration.

    Exact for spheres, capsules, cylinders, boxes, ellipsoids and meshes (over their vertices); planes and
    height fields get +inf (they are never robot geoms).
    """
    geom_ids = np.asarray(geom_ids, dtype=np.int64)
    pos, rot = geom_poses(model, geom_ids, body_pos_w, body_quat_w)
    height = (pos - floor.origin_w) @ floor.normal_w                 # (T, G)
    u = np.einsum("tgij,i->tgj", rot, floor.normal_w)               # floor normal in geom frames (T, G, 3)
    out = np.empty_like(height)
    for k, g in enumerate(geom_ids):
        typ, size = int(model.geom_type[g]), model.geom_size[g]
        uk = u[:, k]
        if typ == _G.mjGEOM_SPHERE:
            ext = np.full(uk.shape[0], size[0])
        elif typ == _G.mjGEOM_CAPSULE:
            ext = size[1] * np.abs(uk[:, 2]) + size[0]
        elif typ == _G.mjGEOM_CYLINDER:
            ext = size[1] * np.abs(uk[:, 2]) + size[0] * np.hypot(uk[:, 0], uk[:, 1])
        elif typ == _G.mjGEOM_BOX:
            ext = np.abs(uk) @ size
        elif typ == _G.mjGEOM_ELLIPSOID:
            ext = np.linalg.norm(uk * size, axis=1)
        elif typ == _G.mjGEOM_MESH:
            verts = _mesh_vertices(model, int(model.geom_dataid[g]))
            ext = (uk @ -verts.T).max(axis=1)
        else:
            out[:, k] = np.inf
            continue
        out[:, k] = height[:, k] - ext
    return out


def geom_floor_lower_bound(model: mujoco.MjModel, geom_ids: np.ndarray, body_pos_w: np.ndarray,
                           body_quat_w: np.ndarray, floor: FloorFrame) -> np.ndarray:
    """A cheap lower bound (T, G) [m] on each geom's floor distance, from its axis-aligned box (``geom_aabb``)."""
    geom_ids = np.asarray(geom_ids, dtype=np.int64)
    pos, rot = geom_poses(model, geom_ids, body_pos_w, body_quat_w)
    aabb = np.asarray(model.geom_aabb[geom_ids], dtype=np.float64)  # (G, 6): centre, half sizes (geom frame)
    u = np.einsum("tgij,i->tgj", rot, floor.normal_w)
    height = (pos - floor.origin_w) @ floor.normal_w
    return height + np.einsum("tgj,gj->tg", u, aabb[:, :3]) - np.einsum("tgj,gj->tg", np.abs(u), aabb[:, 3:])


def floor_colliding_geoms(model: mujoco.MjModel, floor_geom_id: int) -> np.ndarray:
    """(G,) robot geoms that MuJoCo's contype/conaffinity filter lets collide with the floor."""
    g = np.arange(model.ngeom)
    ok = ((model.geom_contype & model.geom_conaffinity[floor_geom_id]) != 0) | (
        (model.geom_conaffinity & model.geom_contype[floor_geom_id]) != 0)
    return g[ok & (model.geom_bodyid != 0)]


@dataclass(frozen=True)
class ContactSplit:
    """Raw per-frame contacts split into robot-floor and robot-robot sets (flattened over frames).

    Attributes:
        floor_frame, floor_pos_w (C, 3), floor_dist (C,), floor_geom (C,): robot-floor contacts (robot geom id).
        self_depth: (T,) deepest robot-robot penetration [m] (0 when none). self_pair: (T, 2) its body ids (-1).
    """

    floor_frame: np.ndarray
    floor_pos_w: np.ndarray
    floor_dist: np.ndarray
    floor_geom: np.ndarray
    self_depth: np.ndarray
    self_pair: np.ndarray


def split_contacts(model: mujoco.MjModel, floor_geom_id: int, num_frames: int, frame: np.ndarray,
                   geom: np.ndarray, dist: np.ndarray, pos_w: np.ndarray) -> ContactSplit:
    """Split a flattened contact list (from ``mj_collision`` per frame) into floor and self contacts.

    ``mj_collision`` already applies contype/conaffinity, ``<exclude>`` pairs and the parent-child filter, so
    every robot-robot contact it returns is between bodies allowed to collide. Robot-robot contacts closer than
    zero are penetrations.

    Args:
        model: the model the contacts came from. floor_geom_id: the ``floor`` geom.
        num_frames: T. frame: (C,) frame of each contact. geom: (C, 2) geom ids. dist: (C,) signed distance [m].
        pos_w: (C, 3) contact points [m].
    """
    is_floor = (geom == floor_geom_id).any(axis=1)
    robot_geom = np.where(geom[:, 0] == floor_geom_id, geom[:, 1], geom[:, 0])
    depth = np.zeros(num_frames)
    pair = np.full((num_frames, 2), -1, dtype=np.int64)
    sel = ~is_floor & (dist < 0)
    if sel.any():
        f, d, g = frame[sel], -dist[sel], geom[sel]
        order = np.lexsort((-d, f))                                  # by frame, deepest first
        f, d, g = f[order], d[order], g[order]
        first = np.r_[True, f[1:] != f[:-1]]
        depth[f[first]] = d[first]
        pair[f[first]] = model.geom_bodyid[g[first]]
    return ContactSplit(frame[is_floor], pos_w[is_floor], dist[is_floor], robot_geom[is_floor], depth, pair)


def per_frame_min(num_frames: int, frame: np.ndarray, values: np.ndarray, fill: float = np.inf) -> np.ndarray:
    """(T,) minimum of ``values`` (C,) grouped by ``frame`` (C,), ``fill`` where a frame has none."""
    out = np.full(num_frames, fill, dtype=np.float64)
    np.minimum.at(out, frame, values)
    return out


def support_signed_distance(points_xy: np.ndarray, frame: np.ndarray, query_xy: np.ndarray,
                            num_dirs: int = 360) -> np.ndarray:
    """Signed distance [m] of ``query_xy`` (T, 2) to the convex hull of each frame's ``points_xy`` (C, 2).

    Uses the support-function identity dist(p, conv S) = max_u (u·p − max_s u·s) over unit directions u
    (positive outside: the Euclidean distance; negative inside: minus the distance to the boundary), evaluated on
    ``num_dirs`` directions, fully vectorised (no per-frame hull). The discretisation makes it a lower bound that
    is off by at most about (π/num_dirs)·diameter of the point set (1 mm for a 0.3 m foot print at 360), well
    below the 0.05-0.1 m thresholds it feeds. Frames without points get +inf.

    Args:
        points_xy: (C, 2) support points. frame: (C,) their frame indices. query_xy: (T, 2) points to test.
    """
    t = query_xy.shape[0]
    out = np.full(t, np.inf)
    if points_xy.shape[0] == 0:
        return out
    ang = np.linspace(0.0, 2.0 * np.pi, num_dirs, endpoint=False)
    dirs = np.stack((np.cos(ang), np.sin(ang)), axis=1)             # (K, 2)
    proj = points_xy @ dirs.T                                        # (C, K)
    order = np.argsort(frame, kind="stable")
    f, proj = frame[order], proj[order]
    starts = np.flatnonzero(np.r_[True, f[1:] != f[:-1]])
    h = np.maximum.reduceat(proj, starts, axis=0)                    # (Tc, K) support function
    frames = f[starts]
    out[frames] = (query_xy[frames] @ dirs.T - h).max(axis=1)
    return out
