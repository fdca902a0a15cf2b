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

from gbc_mj import rowops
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
               body_quat_w: np.ndarray, body_mat_w: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """World poses of geoms from body poses (what ``mj_kinematics`` computes, done in bulk).

    Args:
        model: the compiled model.
        geom_ids: (G,) geom indices.
        body_pos_w: (T, B, 3) body positions [m]. body_quat_w: (T, B, 4) body orientations, wxyz.
        body_mat_w: (T, B, 3, 3) the same orientations as matrices (MuJoCo's ``xmat``), or None to compute them.

    Returns:
        pos (T, G, 3) [m] and rotation matrices (T, G, 3, 3), geom -> world.
    """
    geom_ids = np.asarray(geom_ids, dtype=np.int64)
    bid = model.geom_bodyid[geom_ids]
    r_body = quat_to_mat(body_quat_w[:, bid]) if body_mat_w is None else body_mat_w[:, bid]  # (T, G, 3, 3)
    r_local = quat_to_mat(np.asarray(model.geom_quat[geom_ids], dtype=np.float64))  # (G, 3, 3)
    pos = body_pos_w[:, bid] + np.einsum("tgij,gj->tgi", r_body, model.geom_pos[geom_ids])
    return pos, np.einsum("tgij,gjk->tgik", r_body, r_local)


def geom_floor_distance(model: mujoco.MjModel, geom_ids: np.ndarray, body_pos_w: np.ndarray,
                        body_quat_w: np.ndarray, floor: FloorFrame, *,
                        body_mat_w: np.ndarray | None = None) -> np.ndarray:
    """Signed distance [m] of each geom's lowest point to the floor plane, (T, G); negative = penetration.

    Exact for spheres, capsules, cylinders, boxes, ellipsoids and meshes (over their vertices); planes and
    height fields get +inf (they are never robot geoms). ``body_mat_w``: see :func:`geom_poses`.
    """
    geom_ids = np.asarray(geom_ids, dtype=np.int64)
    pos, rot = geom_poses(model, geom_ids, body_pos_w, body_quat_w, body_mat_w)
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
            ext = rowops.norm(uk * size)
        elif typ == _G.mjGEOM_MESH:
            verts = _mesh_vertices(model, int(model.geom_dataid[g]))
            ext = rowops.amax(uk @ -verts.T)
        else:
            out[:, k] = np.inf
            continue
        out[:, k] = height[:, k] - ext
    return out


def geom_floor_lower_bound(model: mujoco.MjModel, geom_ids: np.ndarray, body_pos_w: np.ndarray,
                           body_quat_w: np.ndarray, floor: FloorFrame, *,
                           body_mat_w: np.ndarray | None = None) -> np.ndarray:
    """A cheap lower bound (T, G) [m] on each geom's floor distance, from its axis-aligned box (``geom_aabb``)."""
    geom_ids = np.asarray(geom_ids, dtype=np.int64)
    pos, rot = geom_poses(model, geom_ids, body_pos_w, body_quat_w, body_mat_w)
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


def split_contacts(model: mujoco.MjModel, floor_geom_id: int, num_frames: int, *, frame: np.ndarray,
                   geom: np.ndarray, dist: np.ndarray, pos_w: np.ndarray,
                   is_floor: np.ndarray | None = None) -> ContactSplit:
    """Split a flattened contact list (from ``mj_collision`` per frame) into floor and self contacts.

    ``mj_collision`` already applies contype/conaffinity, ``<exclude>`` pairs and the parent-child filter, so
    every robot-robot contact it returns is between bodies allowed to collide. Robot-robot contacts closer than
    zero are penetrations.

    Args:
        model: the model the contacts came from. floor_geom_id: the ``floor`` geom.
        num_frames: T. frame: (C,) frame of each contact. geom: (C, 2) geom ids. dist: (C,) signed distance [m].
        pos_w: (C, 3) contact points [m]. is_floor: (C,) precomputed "one geom is the floor", or None.
    """
    if is_floor is None:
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
    if frame.shape[0] == 0:
        return out
    if frame.shape[0] > 1 and not np.all(frame[1:] >= frame[:-1]):
        np.minimum.at(out, frame, values)
        return out
    starts = np.flatnonzero(np.r_[True, frame[1:] != frame[:-1]])  # sorted by frame (the replay order)
    out[frame[starts]] = np.minimum(np.minimum.reduceat(values, starts), fill)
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
    """Per-frame support hulls as edge lists, prepared for distance queries (see :func:`support_signed_distance`).

    Attributes:
        frames: (Tc,) frames that have points.
        edge_a: (Tc, E, 2) start points of the counter-clockwise hull edges (point pairs with every support
            point on their left), padded by repeating an edge; a frame without an edge (one point) gets the
            zero-length edge at its point.
        edge_d: (Tc, E, 2) edge vectors (end - start).
        degenerate: (Tc,) all points collinear (no inside; its edges join the extreme points, both directions).
        num_frames: T.
    """

    frames: np.ndarray
    edge_a: np.ndarray
    edge_d: np.ndarray
    degenerate: np.ndarray
    num_frames: int


def _gift_wrap(pl: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Counter-clockwise hull edges of n point sets (n, P, 2) at once (Jarvis march, vectorised over sets).

    Each set may repeat points (padding). From the lowest (then leftmost) point, every step turns to the point
    with the smallest counter-clockwise angle from the last edge direction (a pseudo-angle, monotone in the true
    one, without trigonometry; ties: the farthest, so collinear points on an edge are skipped), until the start
    is reached: at most P steps of (n, P) array work instead of testing all P³ point triples (3x faster on
    two-foot supports).

    Returns:
        ia, ib: (n, E) start / end point indices of the edges, padded by repeating the first edge (a set of
        one distinct point gets the zero-length edge at it); ne: (n,) number of edges.
    """
    n, p = pl.shape[:2]
    rel = pl - pl[:, :1]                                                  # precision: relative to a point
    x, y = rel[..., 0], rel[..., 1]
    low = y == rowops.amin(y)[:, None]
    start = np.argmin(np.where(low, x, np.inf), axis=1)
    rows = np.arange(n)
    cur = start.copy()
    dx, dy = np.ones(n), np.zeros(n)                                      # the lowest point: start along +x
    ia = np.zeros((n, p), np.int64)
    ib = np.zeros((n, p), np.int64)
    ne = np.zeros(n, np.int64)
    done = np.zeros(n, bool)
    for step in range(p):
        vx, vy = x - x[rows, cur][:, None], y - y[rows, cur][:, None]
        l2 = vx * vx + vy * vy
        sn = dx[:, None] * vy - dy[:, None] * vx                          # v in the frame of the last edge
        cs = dx[:, None] * vx + dy[:, None] * vy
        norm1 = np.abs(sn) + np.abs(cs)
        pc = cs / np.where(norm1 > 0, norm1, 1.0)                         # "diamond angle": monotone in the
        ang = np.where(sn < -1e-12 * norm1, 3.0 + pc, 1.0 - pc)           # true angle, [0, 4) for [0, 2pi)
        ang = np.where(l2 > 1e-18, ang, np.inf)                           # the current point and its copies
        best = rowops.amin(ang)
        nxt = np.argmax(np.where(ang <= best[:, None] + 1e-12, l2, -1.0), axis=1)
        live = ~done & np.isfinite(best)
        ia[live, ne[live]] = cur[live]
        ib[live, ne[live]] = nxt[live]
        ne += live
        done |= ~live | (nxt == start)
        if done.all():
            break
        dx, dy = vx[rows, nxt], vy[rows, nxt]
        cur = np.where(done, cur, nxt)
    e_max = max(1, int(ne.max()))
    ia, ib = ia[:, :e_max], ib[:, :e_max]
    first_a = np.where(ne > 0, ia[:, 0], start)
    first_b = np.where(ne > 0, ib[:, 0], start)
    pad = np.arange(e_max)[None, :] >= ne[:, None]
    return np.where(pad, first_a[:, None], ia), np.where(pad, first_b[:, None], ib), ne


def support_polygons(points_xy: np.ndarray, frame: np.ndarray, num_frames: int) -> SupportPolygons:
    """Group support points (C, 2) by frame (C,) and find each frame's counter-clockwise hull edges (vectorised,
    exact up to a 1e-12 tolerance in the collinearity ties). A support whose hull has no area (one point, collinear
    points) is ``degenerate``: its two edges run between the extreme points, both ways."""
    if points_xy.shape[0] == 0:
        return SupportPolygons(np.zeros(0, np.int64), np.zeros((0, 1, 2)), np.zeros((0, 1, 2)), np.zeros(0, bool),
                               num_frames)
    frames, poly, _ = _padded_points(np.asarray(points_xy, dtype=np.float64), np.asarray(frame))
    ia, ib, ne = _gift_wrap(poly)
    rows = np.arange(poly.shape[0])[:, None]
    a = poly[rows, ia]
    d = poly[rows, ib] - a
    rel = a - poly[:, :1]
    twice_area = (rel[..., 0] * d[..., 1] - rel[..., 1] * d[..., 0]) * (np.arange(ia.shape[1])[None] < ne[:, None])
    degenerate = (ne <= 2) | (twice_area.sum(axis=1) <= 1e-12)
    return SupportPolygons(frames, a, d, degenerate, num_frames)


def support_distance(sp: SupportPolygons, query_xy: np.ndarray) -> np.ndarray:
    """(T,) signed distance [m] of ``query_xy`` (T, 2) to each frame's support hull (+inf without support).

    Outside (some edge has the query on its right, or a degenerate support): the distance to the nearest edge;
    inside: minus the distance to the nearest edge line.
    """
    out = np.full(sp.num_frames, np.inf)
    if sp.frames.shape[0] == 0:
        return out
    eps = 1e-12
    q = query_xy[sp.frames]
    e = sp.edge_d
    rel = q[:, None, :] - sp.edge_a                                       # (n, E, 2)
    l2 = e[..., 0] ** 2 + e[..., 1] ** 2
    dot = rel[..., 0] * e[..., 0] + rel[..., 1] * e[..., 1]
    u = np.clip(dot / np.maximum(l2, eps ** 2), 0.0, 1.0)
    dx, dy = rel[..., 0] - u * e[..., 0], rel[..., 1] - u * e[..., 1]
    seg = np.sqrt(rowops.amin((dx * dx + dy * dy)))
    cross = (e[..., 0] * rel[..., 1] - e[..., 1] * rel[..., 0]) / np.maximum(np.sqrt(l2), eps)
    cmin = rowops.amin(cross)
    outside = sp.degenerate | (cmin < -1e-12)
    out[sp.frames] = np.where(outside, seg, -cmin)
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
