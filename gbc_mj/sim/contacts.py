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


_MAX_POLY_POINTS = 16  # frames with more support points keep their extreme points in 32 directions (hull subset)


def _padded_points(points_xy: np.ndarray, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Group (C, 2) points by frame into (Tc, P, 2), padded with each frame's first point; (frames, pts, counts)."""
    order = np.argsort(frame, kind="stable")
    f, pts = frame[order], points_xy[order]
    starts = np.flatnonzero(np.r_[True, f[1:] != f[:-1]])
    counts = np.diff(np.r_[starts, f.shape[0]])
    p = int(counts.max())
    rank = np.arange(f.shape[0]) - np.repeat(starts, counts)
    out = np.repeat(pts[starts][:, None, :], p, axis=1)
    out[np.repeat(np.arange(starts.shape[0]), counts), rank] = pts
    if p > _MAX_POLY_POINTS:  # keep extreme points only (they are hull vertices)
        ang = np.linspace(0.0, 2.0 * np.pi, 2 * _MAX_POLY_POINTS, endpoint=False)
        dirs = np.stack((np.cos(ang), np.sin(ang)), axis=1)
        idx = np.argmax(out @ dirs.T, axis=1)                         # (Tc, 32)
        out = np.take_along_axis(out, idx[..., None], axis=1)
    return f[starts], out, counts


@dataclass(frozen=True)
class SupportPolygons:
    """Per-frame support point sets prepared for distance queries (see :func:`support_signed_distance`).

    Attributes:
        frames: (Tc,) frames that have points. poly: (Tc, P, 2) points, padded by repetition.
        hull: (Tc, P, P) True where the pair (i -> j) is a counter-clockwise hull edge.
        degenerate: (Tc,) all points collinear (no inside).
        num_frames: T.
    """

    frames: np.ndarray
    poly: np.ndarray
    hull: np.ndarray
    degenerate: np.ndarray
    num_frames: int


def support_polygons(points_xy: np.ndarray, frame: np.ndarray, num_frames: int) -> SupportPolygons:
    """Group support points (C, 2) by frame (C,) and find each frame's hull edges (vectorised, exact)."""
    if points_xy.shape[0] == 0:
        return SupportPolygons(np.zeros(0, np.int64), np.zeros((0, 1, 2)), np.zeros((0, 1, 1), bool),
                               np.zeros(0, bool), num_frames)
    frames, poly, _ = _padded_points(np.asarray(points_xy, dtype=np.float64), np.asarray(frame))
    n, p = poly.shape[:2]
    hull = np.zeros((n, p, p), bool)
    degenerate = np.zeros(n, bool)
    block = max(1, 200_000 // p ** 3)
    for lo in range(0, n, block):
        pl = poly[lo:lo + block]
        a = pl[:, :, None, :]
        e = pl[:, None, :, :] - a
        elen = np.linalg.norm(e, axis=-1)
        rel_k = pl[:, None, None, :, :] - a[:, :, :, None, :]           # (n, P, P, K, 2)
        cross_k = e[..., None, 0] * rel_k[..., 1] - e[..., None, 1] * rel_k[..., 0]
        tol = 1e-9 * np.maximum(elen, 1.0)
        hull[lo:lo + block] = (elen > 1e-9) & (cross_k >= -tol[..., None]).all(axis=-1)
        degenerate[lo:lo + block] = np.abs(cross_k).reshape(pl.shape[0], -1).max(axis=1) <= 1e-12
    return SupportPolygons(frames, poly, hull, degenerate, num_frames)


def support_distance(sp: SupportPolygons, query_xy: np.ndarray) -> np.ndarray:
    """(T,) signed distance [m] of ``query_xy`` (T, 2) to each frame's support hull (+inf without support)."""
    out = np.full(sp.num_frames, np.inf)
    if sp.frames.shape[0] == 0:
        return out
    eps = 1e-12
    q = query_xy[sp.frames]
    n = q.shape[0]
    a = sp.poly[:, :, None, :]
    e = sp.poly[:, None, :, :] - a
    elen = np.linalg.norm(e, axis=-1)
    rel_q = q[:, None, None, :] - a
    u = np.clip(np.einsum("npqk,npqk->npq", rel_q, e) / np.maximum(elen, eps) ** 2, 0.0, 1.0)
    seg = np.linalg.norm(rel_q - u[..., None] * e, axis=-1).reshape(n, -1).min(axis=1)
    cross_q = (e[..., 0] * rel_q[..., 1] - e[..., 1] * rel_q[..., 0]) / np.maximum(elen, eps)
    outside = sp.degenerate | (sp.hull & (cross_q < -1e-12)).reshape(n, -1).any(axis=1)
    inside_d = np.where(sp.hull, cross_q, np.inf).reshape(n, -1).min(axis=1)
    out[sp.frames] = np.where(outside, seg, -inside_d)
    return out


def support_signed_distance(points_xy: np.ndarray, frame: np.ndarray, query_xy: np.ndarray) -> np.ndarray:
    """Signed distance [m] of ``query_xy`` (T, 2) to the convex hull of each frame's ``points_xy`` (C, 2).

    Positive outside (the Euclidean distance to the hull), negative inside (minus the distance to its boundary),
    exact and vectorised without a per-frame hull object: the outside distance is the minimum over all segments
    between support points (hull edges are among them), inside/outside and the inside distance come from the
    counter-clockwise hull edges (point pairs with every support point on their left). Degenerate supports (one
    point, collinear points) have no inside. Frames without points get +inf. For several queries on the same
    supports, build :func:`support_polygons` once and call :func:`support_distance`.

    Args:
        points_xy: (C, 2) support points. frame: (C,) their frame indices. query_xy: (T, 2) points to test.
    """
    return support_distance(support_polygons(points_xy, frame, query_xy.shape[0]), query_xy)
