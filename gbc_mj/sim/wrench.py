"""Exact contact-wrench feasibility and the smallest joint torques of a kinematic trajectory.

The root rows of the inverse dynamics (:mod:`gbc_mj.sim.dynamics`) are the wrench the floor must supply. Here
it is supplied by forces at the sole vertices of the feet in simulator contact: the corners of each foot's
collision geoms within ``contact_tol_m`` of the floor (:func:`sole_points`), projected onto the floor z = 0,
each force in the friction pyramid |f_x| ≤ μ f_z, |f_y| ≤ μ f_z (axes along the foot's heading; its edges are
e_z + μ(±e_x ± e_y)). Per frame:

- **feasible**: some such forces give the root wrench exactly (unilateral, friction, ZMP inside the support
  polygon, yaw moment within what friction can hold);
- **torque ratio**: the smallest achievable max_j |τ_j| / effort_j over those forces, τ = qfrc − Σ Jᵀ f.

Fast path, vectorised over frames:

- airborne (no foot in contact): no contact force; τ = qfrc exactly;
- the ZMP outside the hull of the active vertices (or no upward force): no force exists, exactly;
- one foot whose active vertices are a rectangle (a flat box sole: 4 corners; an edge: 2; a corner: 1): the
  foot's wrench is the whole root wrench (the torques depend on the net foot wrench only, so they are unique);
  feasibility is the closed-form contact wrench cone of a rectangle (Caron, Pham, Nakamura, RSS 2015: 16
  inequalities in f and τ at the rectangle's centre). A tilted or partial sole (vertices that are not a
  rectangle) is feasible inside the cone of an inner rectangle and infeasible outside the cone of its bounding
  rectangle (both exact); only between the two an LP decides;
- two feet: candidate splits of the root wrench between them, each tested against both feet's cones: the
  effort-weighted least-squares split, a split from the ZMP's position between the two sole centres, splits
  from a triangle of (shrunken) sole corners containing the ZMP, and each with the feet's yaw moments carried
  by a horizontal force couple between them. A split inside both cones proves the frame feasible and its ratio
  is an upper bound of the minimum. Only where no candidate decides does a linear program (scipy's HiGHS, all
  such frames of a clip in one block LP) decide: feasibility, frames whose bound exceeds ``need_exact_above``
  while no exact frame has decided the verdict yet, and, if ``max_lp_frames`` asks, the frames with the
  largest bounds until the clip's maximum is exact (``ContactWrench.max_exact`` says whether it is).

:func:`contact_wrench_reference` solves the same LP on every contact frame: the slow reference the fast path
is tested against. Infeasible frames (no force exists) get the ratio of the unconstrained (bilateral)
least-squares split in both, flagged by ``status``. Units SI; world frame Z-up; the floor is z = 0.
"""

from __future__ import annotations

import logging
import math
import threading
import weakref
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.optimize import linprog
from scipy.sparse import coo_array
from scipy.spatial import ConvexHull, QhullError

from gbc_mj import rowops
from gbc_mj.errors import ConfigError
from gbc_mj.robot.compile import CompiledRobot
from gbc_mj.robot.model import geom_local_points
from gbc_mj.sim.contacts import support_distance, support_polygons
from gbc_mj.sim.dynamics import InverseDynamics
from gbc_mj.transforms import cross3, quat_to_mat
from gbc_mj.types import ReplayResult

_J = mujoco.mjtJoint
_LOG = logging.getLogger(__name__)
AIRBORNE, FEASIBLE, INFEASIBLE = 0, 1, 2
_RECT_TOL_M = 1e-6   # vertices this close to a bounding-box corner of the active set count as on it
# a ZMP this close outside the hull counts as on it: the cone rows' tolerance below at F_z = m·g
_ZMP_TOL_M = 1e-7
# Cone rows may exceed 0 by this x m·g (x 1 m for moments), a block LP's phase-1 slack by this (in m·g): the
# order of HiGHS's primal feasibility tolerance (1e-7). A frame closer than that to its cone's boundary may
# come out either way, in the fast path and the LP reference alike.
_FEAS_TOL = 1e-7


@dataclass(frozen=True)
class WrenchConfig:
    """Settings of :func:`contact_wrench`.

    Attributes:
        mu: friction coefficient of the pyramid at each sole vertex.
        contact_tol_m: a sole vertex of a foot in simulator contact supports when it is this close to the
        floor [m].
        need_exact_above: frames whose upper bound exceeds this torque ratio get the exact LP (the verdict's).
        max_lp_frames: at most this many extra LPs make the clip's maximum exact (0: the bound is reported,
            with ``ContactWrench.max_exact`` saying whether it is the minimum).
        batch_lp_from: this many LPs or more go to HiGHS as one block LP.
    """

    mu: float = 0.8
    contact_tol_m: float = 0.01
    need_exact_above: float = 1.0
    max_lp_frames: int = 0
    batch_lp_from: int = 6

    def __post_init__(self) -> None:
        if not (self.mu > 0 and self.contact_tol_m >= 0 and self.max_lp_frames >= 0):
            raise ConfigError("WrenchConfig: mu > 0, contact_tol_m >= 0, max_lp_frames >= 0 required, "
                              f"got {self}")


@dataclass(frozen=True)
class ContactWrench:
    """Per-frame contact-wrench results of a trajectory.

    Attributes:
        status: (T,) int8: ``AIRBORNE`` (0), ``FEASIBLE`` (1), ``INFEASIBLE`` (2: no contact force gives the
        wrench).
        torque_ratio: (T,) max_j |τ_j| / effort_j of the chosen forces: the minimum where ``exact``, an upper
            bound of it elsewhere on feasible frames; on infeasible frames that of the bilateral least-squares
            split.
        exact: (T,) the ratio is the exact minimum (airborne, single rectangular support, or an LP).
        joint_torque: (T, N) the torques of the chosen forces [N·m] (robot dof order).
        zmp_dist_m: (T,) signed distance of the ZMP to the support polygon of the active vertices [m] (> 0
            outside; nan airborne or where the vertical force is ≤ 0).
        residual_force_frac: (T,) |root force| / (m·g): in airborne frames the ballistic residual.
        effort: (N,) the effort limits of the ratios [N·m] (inf where a joint has none).
        lp_frames: LPs solved. max_exact: the clip's max ratio over feasible and airborne frames is exact.
    """

    status: np.ndarray
    torque_ratio: np.ndarray
    exact: np.ndarray
    joint_torque: np.ndarray
    zmp_dist_m: np.ndarray
    residual_force_frac: np.ndarray
    effort: np.ndarray
    lp_frames: int
    max_exact: bool


@dataclass(frozen=True)
class _Frames:
    """Everything per frame that the fast path and the reference share."""

    force: np.ndarray        # (T, 3) root force [N] (world)
    moment: np.ndarray       # (T, 3) root moment about the world origin [N·m]
    qfrc: np.ndarray         # (T, N) joint rows of the inverse dynamics
    effort: np.ndarray       # (N,) limits (inf where none)
    # per foot: body, cols (dofs on its chain), rows (T, C, 6), pts (T, K, 3), act (T, K),
    feet: list[dict]
                             # ax/ay (T, 3) pyramid axes
    weight: float            # m·g [N]


def sole_points(model: mujoco.MjModel, geom_ids: tuple[int, ...]) -> np.ndarray:
    """(K, 3) vertices of a foot's sole in its body frame: the points bounding its collision geoms from below
    (box corners, ...) within 2 mm of the lowest, reduced to their 2-D convex hull (a box: its 4 bottom
    corners)."""
    pts = np.vstack([geom_local_points(model, int(g)) for g in geom_ids])
    low = pts[pts[:, 2] < pts[:, 2].min() + 2e-3]
    low = np.unique(np.round(low, 12), axis=0)
    if low.shape[0] > 3:
        try:
            low = low[ConvexHull(low[:, :2]).vertices]
        except QhullError:  # collinear: keep the two extremes along the line
            d = low[:, :2] - low[0, :2]
            axis = d[np.argmax(rowops.norm(d))]
            s = d @ axis
            low = low[[int(np.argmin(s)), int(np.argmax(s))]]
    return low


def _chain_dofs(model: mujoco.MjModel, body: int, root_body: int) -> tuple[np.ndarray, np.ndarray]:
    """(joint ids, dof columns in the robot's qvel) of the hinge/slide joints from ``body`` up to the root
    body."""
    jid = []
    b = body
    while b > 0 and b != root_body:
        for j in range(int(model.body_jntadr[b]), int(model.body_jntadr[b]) + int(model.body_jntnum[b])):
            if int(model.jnt_type[j]) not in (_J.mjJNT_HINGE, _J.mjJNT_SLIDE):
                raise ConfigError(f"contact wrench: joint {j} on a leg is not a hinge or slide")
            jid.append(j)
        b = int(model.body_parentid[b])
    jid_a = np.array(jid, dtype=np.int64)
    return jid_a, np.asarray(model.jnt_dofadr[jid_a], dtype=np.int64)


def _frames(robot: CompiledRobot, replay: ReplayResult, dyn: InverseDynamics, cfg: WrenchConfig) -> _Frames:
    model = robot.model
    root = int(robot.root_body_id)
    root_pos = replay.body_pos_w[:, root]
    force = np.asarray(dyn.root_force_w, dtype=np.float64)
    # about the world origin
    moment = np.asarray(dyn.root_torque_w, dtype=np.float64) + cross3(root_pos, force)
    dof = np.asarray(robot.dof_adr, dtype=np.int64)
    col_of = {int(d): c for c, d in enumerate(dof)}
    lim = np.asarray(robot.effort_limits, dtype=np.float64)
    effort = np.where(np.isfinite(lim) & (lim > 0), lim, np.inf)
    feet = []
    for f, geoms in enumerate(robot.foot_geom_ids):
        body = int(model.site_bodyid[robot.foot_site_ids[f]])
        local = sole_points(model, geoms)
        pos, rot = replay.body_pos_w[:, body], quat_to_mat(replay.body_quat_w[:, body], normalize=False)
        pts = pos[:, None] + np.einsum("tab,kb->tka", rot, local)
        contact = np.asarray(replay.foot_contact_sim[:, f], dtype=bool)
        act = contact[:, None] & (pts[..., 2] <= cfg.contact_tol_m)
        lowest = np.argmin(pts[..., 2], axis=1)
        none = contact & ~act.any(axis=1)
        act[np.flatnonzero(none), lowest[none]] = True
        pts = pts.copy()
        pts[..., 2] = 0.0                                              # contact on the floor plane
        ax = rot[:, :, 0].copy()
        ax[:, 2] = 0.0
        n = rowops.norm(ax)
        ax = np.where(n[:, None] > 1e-6, ax / np.maximum(n, 1e-12)[:, None], [1.0, 0.0, 0.0])
        ay = np.stack((-ax[:, 1], ax[:, 0], np.zeros_like(n)), axis=1)
        jid, dofs = _chain_dofs(model, body, root)
        if replay.joint_anchor_w is not None and replay.joint_axis_w is not None:
            anchor, axis = replay.joint_anchor_w[:, jid], replay.joint_axis_w[:, jid]
        else:
            jb = model.jnt_bodyid[jid]
            r = quat_to_mat(replay.body_quat_w[:, jb], normalize=False)
            anchor = replay.body_pos_w[:, jb] + np.einsum("tjab,jb->tja", r, model.jnt_pos[jid])
            axis = np.einsum("tjab,jb->tja", r, model.jnt_axis[jid])
        hinge = (model.jnt_type[jid] == _J.mjJNT_HINGE)[None, :, None]
        # generalized force of joint j from a wrench [F; M about the world origin] on the foot: hinge
        # axis·(M − a × F) = F·(a × axis)... written as rows [axis × (0 − a)ᵀ ; axis]; slide: [axis; 0]
        rows = np.concatenate((np.where(hinge, cross3(axis, -anchor), axis), np.where(hinge, axis, 0.0)),
                              axis=2)
        cols = np.array([col_of[int(d)] for d in dofs], dtype=np.int64)
        foot = {"body": body, "cols": cols, "rows": rows, "pts": pts, "act": act, "ax": ax, "ay": ay}
        foot["uv_box"] = _uv_box(foot)  # read by both rectangle tests: computed once per foot
        feet.append(foot)
    weight = float(robot.mass_kg) * float(np.linalg.norm(model.opt.gravity))  # as sim.dynamics
    return _Frames(force, moment, np.asarray(dyn.qfrc, dtype=np.float64)[:, dof], effort, feet, weight)


def _rectangles(foot: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per frame, a rectangle along the foot's pyramid axes for its active vertices:
    (ok (T,), centre (T, 3), half sizes X (T,), Y (T,), whole (T,)).

    ``whole``: the active vertices are exactly that rectangle's corners (4 corners, an edge, a point), so its
    cone is the support's cone. Otherwise ``ok`` with ``~whole`` is an inner rectangle whose corners lie in
    the vertices' hull, so forces inside its cone are forces of the real support (sufficient only): for 4
    vertices that are not a rectangle (a tilted sole's projection) the middle two u and v values; for 3
    vertices, or 2 on a diagonal, the longest edge between two of them (or one vertex)."""
    pts, act, ax, ay = foot["pts"], foot["act"], foot["ax"], foot["ay"]
    n = act.sum(axis=1)
    u, v, umin, umax, vmin, vmax = foot["uv_box"]
    on_u = (np.abs(u - umin[:, None]) <= _RECT_TOL_M) | (np.abs(u - umax[:, None]) <= _RECT_TOL_M)
    on_v = (np.abs(v - vmin[:, None]) <= _RECT_TOL_M) | (np.abs(v - vmax[:, None]) <= _RECT_TOL_M)
    corner = ~act | (on_u & on_v)
    code = (np.abs(u - umax[:, None]) <= _RECT_TOL_M).astype(np.int64) * 2 + (
        np.abs(v - vmax[:, None]) <= _RECT_TOL_M)
    hit = np.zeros((pts.shape[0], 4), dtype=bool)
    for c in range(4):
        hit[:, c] = (act & (code == c)).any(axis=1)
    du, dv = umax - umin, vmax - vmin
    four = (n == 4) & corner.all(axis=1) & hit.all(axis=1)
    two = (n == 2) & ((du <= _RECT_TOL_M) | (dv <= _RECT_TOL_M))
    whole = (n == 1) | two | four
    box = np.stack((umin, umax, vmin, vmax), axis=1)               # lo_u, hi_u, lo_v, hi_v per frame
    inner = np.zeros_like(whole)
    quad = np.flatnonzero((n == 4) & ~whole)
    if quad.size:
        inner[quad], box[quad] = _inner_of_quads(u[quad], v[quad], act[quad])
    # three vertices, or two on a diagonal: the longest pair of them that shares u or v (an edge), else one
    # vertex
    odd = np.flatnonzero(((n == 3) | ((n == 2) & ~two)))
    if odd.size:
        inner[odd], box[odd] = _inner_edges(u[odd], v[odd], act[odd])
    lo_u, hi_u, lo_v, hi_v = box.T
    ok = whole | inner
    uc, vc = 0.5 * (lo_u + hi_u), 0.5 * (lo_v + hi_v)
    centre = uc[:, None] * ax + vc[:, None] * ay
    return ok, centre, np.where(ok, 0.5 * (hi_u - lo_u), 0.0), np.where(ok, 0.5 * (hi_v - lo_v), 0.0), whole


def _inner_of_quads(u: np.ndarray, v: np.ndarray, act: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Four active vertices that are not a rectangle: the rectangle of their middle two u and v values, and
    whether its corners lie in their hull (against the counter-clockwise edges). Returns (inside (S,),
    [lo_u, hi_u, lo_v, hi_v] (S, 4))."""
    k = np.argsort(~act, axis=1, kind="stable")[:, :4]                   # the 4 active vertices
    qu, qv = np.take_along_axis(u, k, axis=1), np.take_along_axis(v, k, axis=1)
    iu, iv = np.sort(qu, axis=1)[:, 1:3], np.sort(qv, axis=1)[:, 1:3]
    ang = np.arctan2(qv - qv.mean(axis=1, keepdims=True), qu - qu.mean(axis=1, keepdims=True))
    o = np.argsort(ang, axis=1)
    qu, qv = np.take_along_axis(qu, o, axis=1), np.take_along_axis(qv, o, axis=1)
    eu, ev = np.roll(qu, -1, axis=1) - qu, np.roll(qv, -1, axis=1) - qv  # counter-clockwise edges
    inside = np.ones(u.shape[0], dtype=bool)
    for cu in (iu[:, 0], iu[:, 1]):
        for cv in (iv[:, 0], iv[:, 1]):
            cross = eu * (cv[:, None] - qv) - ev * (cu[:, None] - qu)
            inside &= (cross >= -1e-12).all(axis=1)
    return inside, np.stack((iu[:, 0], iu[:, 1], iv[:, 0], iv[:, 1]), axis=1)


def _inner_edges(u: np.ndarray, v: np.ndarray, act: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Three active vertices, or two on a diagonal: the longest pair of them along u or v (an edge of the
    support), else one vertex. Returns (found (S,), [lo_u, hi_u, lo_v, hi_v] (S, 4))."""
    s, k = u.shape
    box = np.zeros((s, 4))
    best = np.full(s, -1.0)
    for i in range(k):
        for j in range(k):
            pair = act[:, i] & act[:, j]
            if i == j:
                length = np.where(pair, 0.0, -1.0)
            else:
                aligned = ((np.abs(v[:, i] - v[:, j]) <= _RECT_TOL_M)
                           | (np.abs(u[:, i] - u[:, j]) <= _RECT_TOL_M))
                length = np.where(pair & aligned, np.abs(u[:, i] - u[:, j]) + np.abs(v[:, i] - v[:, j]), -1.0)
            take = length > best
            best = np.where(take, length, best)
            cand = np.stack((np.minimum(u[:, i], u[:, j]), np.maximum(u[:, i], u[:, j]),
                             np.minimum(v[:, i], v[:, j]), np.maximum(v[:, i], v[:, j])), axis=1)
            box[take] = cand[take]
    return best >= 0, box


def _uv_box(foot: dict) -> tuple[np.ndarray, ...]:
    """The active vertices' coordinates along the foot's pyramid axes, u (T, K) and v (T, K), and their
    bounds per frame umin, umax, vmin, vmax (T,) (±1e9 in frames without an active vertex)."""
    pts, act = foot["pts"], foot["act"]
    u = np.einsum("tkc,tc->tk", pts, foot["ax"])
    v = np.einsum("tkc,tc->tk", pts, foot["ay"])
    big = 1e9
    return (u, v, np.where(act, u, big).min(axis=1), np.where(act, u, -big).max(axis=1),
            np.where(act, v, big).min(axis=1), np.where(act, v, -big).max(axis=1))


def _outer_rectangle(foot: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centre (T, 3), X, Y) of the bounding rectangle of a foot's active vertices along its pyramid axes: its
    cone contains the support's (forces at points inside a rectangle are sums of forces at its corners, in the
    same pyramid), so a wrench outside it has no contact force, exactly."""
    act, ax, ay = foot["act"], foot["ax"], foot["ay"]
    _, _, umin, umax, vmin, vmax = foot["uv_box"]
    any_ = act.any(axis=1)
    umin, umax = np.where(any_, umin, 0.0), np.where(any_, umax, 0.0)
    vmin, vmax = np.where(any_, vmin, 0.0), np.where(any_, vmax, 0.0)
    centre = 0.5 * (umin + umax)[:, None] * ax + 0.5 * (vmin + vmax)[:, None] * ay
    return centre, 0.5 * (umax - umin), 0.5 * (vmax - vmin)


def cwc_violation(f_local: np.ndarray, tau_local: np.ndarray, half_x: np.ndarray, half_y: np.ndarray,
                  mu: float) -> np.ndarray:
    """(T,) largest row of the closed-form contact wrench cone of a rectangle (≤ 0: the wrench is in the
    cone).

    ``f_local``/``tau_local`` (T, 3): force and moment about the rectangle's centre in its frame (x, y along
    its sides, z the floor normal); ``half_x``/``half_y`` (T,) half sizes [m]. Caron, Pham & Nakamura (RSS
    2015), the exact face form of the cone spanned by the four corners' friction pyramids. Force rows are in
    N, moment rows in N·m.
    """
    fx, fy, fz = f_local[:, 0], f_local[:, 1], f_local[:, 2]
    tx, ty, tz = tau_local[:, 0], tau_local[:, 1], tau_local[:, 2]
    x, y = half_x, half_y
    tmin = -mu * (x + y) * fz + np.abs(y * fx - mu * tx) + np.abs(x * fy - mu * ty)
    tmax = mu * (x + y) * fz - np.abs(y * fx + mu * tx) - np.abs(x * fy + mu * ty)
    rows = np.stack((-fz, np.abs(fx) - mu * fz, np.abs(fy) - mu * fz, np.abs(tx) - y * fz,
                     np.abs(ty) - x * fz,
                     tmin - tz, tz - tmax), axis=1)
    return rows.max(axis=1)


def _foot_wrench_local(force: np.ndarray, moment_o: np.ndarray, centre: np.ndarray, ax: np.ndarray,
                       ay: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A wrench (force, moment about the world origin) as force/moment about ``centre`` in the (ax, ay, z)
    frame."""
    m_c = moment_o - cross3(centre, force)

    def loc(v: np.ndarray) -> np.ndarray:
        return np.stack((np.einsum("tc,tc->t", v, ax), np.einsum("tc,tc->t", v, ay), v[:, 2]), axis=1)

    return loc(force), loc(m_c)


def _ratio(tau: np.ndarray, effort: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r = np.abs(tau) / effort
    return rowops.amax(r), np.argmax(r, axis=1)


def _apply(fr: _Frames, sel: np.ndarray, wrenches: list[np.ndarray | None]) -> np.ndarray:
    """(S, N) joint torques qfrc − Σ_f Jᵀ W_f on frames ``sel`` for foot wrenches W_f (S, 6) [F; M about
    O]."""
    tau = fr.qfrc[sel].copy()
    for foot, w in zip(fr.feet, wrenches, strict=True):
        if w is not None:
            tau[:, foot["cols"]] -= np.einsum("tjc,tc->tj", foot["rows"][sel], w)
    return tau


def _lstsq_split(fr: _Frames, sel: np.ndarray, feet: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Split of the root wrench between two feet on frames ``sel`` that minimises Σ_j (τ_j / effort_j)² over
    W_a, W_b = W − W_a (wrenches about the world origin). Unconstrained: the cone test judges it. (Reweighting
    it toward the min-max split was tried: it leaves the cones more often and the bound got worse.)"""
    a, b = (fr.feet[i] for i in feet)
    w_tot = np.concatenate((fr.force[sel], fr.moment[sel]), axis=1)              # (S, 6)
    n = fr.qfrc.shape[1]
    # τ = q − A_a W_a − A_b (W − W_a) = (q − A_b W) − (A_a − A_b) W_a  (A_f: (S, N, 6) full-width rows)
    s = sel.size
    aa = np.zeros((s, n, 6))
    ab = np.zeros((s, n, 6))
    aa[:, a["cols"]] = a["rows"][sel]
    ab[:, b["cols"]] = b["rows"][sel]
    d = 1.0 / fr.effort                                                         # 0 where no limit
    m = (aa - ab) * d[None, :, None]
    rhs = (fr.qfrc[sel] - np.einsum("tjc,tc->tj", ab, w_tot)) * d[None]
    mt = np.swapaxes(m, 1, 2)
    reg = 1e-9 * np.eye(6)
    w_a = np.linalg.solve(mt @ m + reg, (mt @ rhs[..., None]))[..., 0]
    return w_a, w_tot - w_a

def _lp(fr: _Frames, t: int, mu: float) -> tuple[bool, float, np.ndarray]:
    """The per-frame LP: min s s.t. Σ λ·[g; p × g] = root wrench, λ ≥ 0 (pyramid edges g at each active
    vertex), |τ_j| ≤ s·effort_j. Returns (feasible, min ratio, joint torques)."""
    w = fr.weight
    cols_g, rows_eq = [], []
    tau_rows = {}
    for fi, foot in enumerate(fr.feet):
        act = np.flatnonzero(foot["act"][t])
        if not act.size:
            continue
        ax, ay = foot["ax"][t], foot["ay"][t]
        gens = np.array([[0.0, 0.0, 1.0] + mu * (sx * ax + sy * ay) for sx in (-1, 1) for sy in (-1, 1)])
        for k in act:
            p = foot["pts"][t, k]
            for g in gens:
                rows_eq.append(np.r_[g, np.cross(p, g)])
                cols_g.append(fi)
        tau_rows[fi] = foot["rows"][t]
    n = fr.qfrc.shape[1]
    ng = len(rows_eq)
    gen = np.array(rows_eq).T * w                                            # (6, G) per unit λ (λ in m·g)
    # joint torque contribution of each λ: τ -= rows_f · gen[:, g]
    jac = np.zeros((n, ng))
    for gi, fi in enumerate(cols_g):
        jac[fr.feet[fi]["cols"], gi] += tau_rows[fi] @ gen[:, gi]
    q = fr.qfrc[t]
    lim = fr.effort
    fin = np.isfinite(lim)
    free = ~jac.any(axis=1)
    s_lo = float(np.max(np.abs(q[free & fin]) / lim[free & fin])) if (free & fin).any() else 0.0
    rows = np.flatnonzero(~free & fin)
    # ±(q − J λ) ≤ s·lim   ->   −J λ − lim s ≤ −q ;  J λ − lim s ≤ q
    a_ub = np.vstack((np.hstack((-jac[rows], -lim[rows, None])), np.hstack((jac[rows], -lim[rows, None]))))
    b_ub = np.r_[-q[rows], q[rows]]
    scale = np.r_[np.full(3, 1.0 / w), np.full(3, 1.0 / w)]
    a_eq = np.hstack((gen * scale[:, None], np.zeros((6, 1))))
    b_eq = np.r_[fr.force[t], fr.moment[t]] * scale
    c = np.zeros(ng + 1)
    c[-1] = 1.0
    bounds = [(0, None)] * ng + [(s_lo, None)]
    for method in ("highs", "highs-ipm", "highs-ds"):   # numerical trouble in one algorithm: the next one
        res = linprog(c, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=b_eq, bounds=bounds, method=method)
        if res.status in (0, 2):
            break
    else:
        # every algorithm stalled (a frame on the edge of its cone, within the solvers' tolerances): counted
        # as without a feasible force, which the balance check reports; logged so that it is never silent
        _LOG.warning("contact wrench: the LP of frame %d ended with status %d (%s): taken as infeasible",
                     t, res.status, res.message)
        return False, math.inf, q.copy()
    if res.status == 2:                             # HiGHS: infeasible
        return False, math.inf, q.copy()
    lam = res.x[:ng]
    tau = q - jac @ lam
    return True, float(rowops.amax(np.abs(tau)[None] / lim[None])[0]), tau


def _lp_blocks(fr: _Frames, sel: np.ndarray, mu: float) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                np.ndarray,
                                                                np.ndarray, np.ndarray]:
    """The per-frame LP data of frames ``sel``, stacked: generator wrench columns ``gen`` (S, 6, G) scaled to
    m·g units, bounds mask ``on`` (S, G) (inactive vertices' λ are fixed at 0), torque rows ``jac`` (S, R, G)
    of the R limited chain joints ``rows`` (R,), their inverse-dynamics torques ``q`` (S, R) and the ratio
    floor ``s_lo`` (S,) of the joints no contact force reaches."""
    w = fr.weight
    gens, ons, jacs = [], [], []
    n = fr.qfrc.shape[1]
    s = sel.size
    signs = np.array([(sx, sy) for sx in (-1, 1) for sy in (-1, 1)], dtype=np.float64)        # (4, 2)
    for foot in fr.feet:
        ax, ay = foot["ax"][sel], foot["ay"][sel]
        g = np.array([0.0, 0.0, 1.0])[None, None] + mu * (signs[None, :, :1] * ax[:, None] +
                                                           signs[None, :, 1:] * ay[:, None])  # (S, 4, 3)
        p = foot["pts"][sel]                                                                   # (S, K, 3)
        gg = np.broadcast_to(g[:, None], (s, p.shape[1], 4, 3))
        pp = np.broadcast_to(p[:, :, None], gg.shape)
        col = np.concatenate((gg, cross3(pp, gg)), axis=-1).reshape(s, -1, 6)                   # (S, K*4, 6)
        gens.append(col)
        ons.append(np.repeat(foot["act"][sel], 4, axis=1))
        full = np.zeros((s, n, col.shape[1]))
        full[:, foot["cols"]] = np.einsum("tjc,tgc->tjg", foot["rows"][sel], col) * w
        jacs.append(full)
    gen = np.swapaxes(np.concatenate(gens, axis=1), 1, 2)                                     # (S, 6, G)
    jac = np.concatenate(jacs, axis=2)                                                         # (S, N, G)
    reached = np.zeros(n, dtype=bool)
    for foot in fr.feet:
        reached[foot["cols"]] = True
    fin = np.isfinite(fr.effort)
    rows = np.flatnonzero(reached & fin)
    free = ~reached & fin
    q = fr.qfrc[sel]
    s_lo = (np.abs(q[:, free]) / fr.effort[free]).max(axis=1) if free.any() else np.zeros(s)
    return gen, np.concatenate(ons, axis=1), jac[:, rows], rows, q[:, rows], s_lo


def _block_lp(c: np.ndarray, a_eq: list, b_eq: np.ndarray, a_ub: list | None, b_ub: np.ndarray | None, *,
              lo: np.ndarray, hi: np.ndarray, shape_eq: tuple[int, int], shape_ub: tuple[int, int]
              ) -> np.ndarray | None:
    """One HiGHS solve of stacked independent frame LPs given as COO triplets; the solution or None."""
    eq = coo_array((a_eq[2], (a_eq[0], a_eq[1])), shape=shape_eq).tocsr()
    ub = None if a_ub is None else coo_array((a_ub[2], (a_ub[0], a_ub[1])), shape=shape_ub).tocsr()
    res = linprog(c, A_ub=ub, b_ub=b_ub, A_eq=eq, b_eq=b_eq, bounds=np.stack((lo, hi), axis=1),
                  method="highs")
    return res.x if res.status == 0 else None


def _lp_each(fr: _Frames, sel: np.ndarray, mu: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_lp` on each frame of ``sel``: (feasible, ratio, torques), as :func:`_lp_batch` returns them."""
    out = [_lp(fr, int(t), mu) for t in sel]
    return (np.array([o[0] for o in out], dtype=bool), np.array([o[1] for o in out]),
            np.stack([o[2] for o in out]) if out else fr.qfrc[sel].copy())


def _lp_batch(fr: _Frames, sel: np.ndarray, mu: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The LPs of frames ``sel`` in two HiGHS calls over all of them at once (the frames are independent, so
    minimising the sum of the per-frame objectives minimises each). Phase 1 finds which frames are feasible
    (min Σ |e| with the root-wrench equality relaxed by e); phase 2 the min ratio s on the feasible ones.
    Returns (feasible (S,), ratio (S,), torques (S, N)) in the order of ``sel``."""
    blocks = _lp_blocks(fr, sel, mu)
    feas = _batch_feasible(fr, sel, blocks)
    if feas is None:                               # numerical trouble in the block: frame by frame instead
        return _lp_each(fr, sel, mu)
    ratio = np.full(sel.size, np.inf)
    tau = fr.qfrc[sel].copy()
    idx = np.flatnonzero(feas)
    if not idx.size:
        return feas, ratio, tau
    t_rows = _batch_min_ratio(fr, sel[idx], tuple(b[idx] if k != 3 else b for k, b in enumerate(blocks)))
    # a frame phase 1 accepted within its tolerance that phase 2 cannot meet: frame by frame
    if t_rows is None:
        return _lp_each(fr, sel, mu)
    tau_f = fr.qfrc[sel[idx]].copy()
    tau_f[:, blocks[3]] = t_rows
    tau[idx] = tau_f
    ratio[idx] = _ratio(tau_f, fr.effort)[0]
    return feas, ratio, tau


def _batch_feasible(fr: _Frames, sel: np.ndarray, blocks: tuple) -> np.ndarray | None:
    """Phase 1 of :func:`_lp_batch`: variables per frame [λ (G), e+ (6), e- (6)], min Σ e subject to
    Σ λ·gen + e+ − e- = root wrench; feasible where Σ e ≤ tolerance. None if HiGHS fails."""
    gen, on = blocks[0], blocks[1]
    s, g = sel.size, gen.shape[2]
    b = (np.concatenate((fr.force[sel], fr.moment[sel]), axis=1) / fr.weight).reshape(-1)
    tt, ii, kk = np.meshgrid(np.arange(s), np.arange(6), np.arange(g), indexing="ij")
    nv1 = g + 12
    te, ie = np.meshgrid(np.arange(s), np.arange(6), indexing="ij")
    rows = np.r_[(tt * 6 + ii).ravel(), np.concatenate(((te * 6 + ie).ravel(),) * 2)]
    cols = np.r_[(tt * nv1 + kk).ravel(), (te * nv1 + g + ie).ravel(), (te * nv1 + g + 6 + ie).ravel()]
    vals = np.r_[gen.ravel(), np.ones(s * 6), -np.ones(s * 6)]
    c1 = np.tile(np.r_[np.zeros(g), np.ones(12)], s)
    hi1 = np.tile(np.r_[np.zeros(g), np.full(12, np.inf)], s)
    hi1.reshape(s, nv1)[:, :g] = np.where(on, np.inf, 0.0)
    x1 = _block_lp(c1, [rows, cols, vals], b, None, None, lo=np.zeros(s * nv1), hi=hi1,
                   shape_eq=(6 * s, s * nv1), shape_ub=(0, 0))
    return None if x1 is None else x1.reshape(s, nv1)[:, g:].sum(axis=1) <= _FEAS_TOL


def _batch_min_ratio(fr: _Frames, sel: np.ndarray, blocks: tuple) -> np.ndarray | None:
    """Phase 2 of :func:`_lp_batch` on feasible frames: variables per frame [λ (G), s], min Σ s subject to the
    root-wrench equality and ±(q − J λ) ≤ s·effort on the limited chain joints. Returns their torques (S, R),
    or None if HiGHS fails."""
    gen, on, jac, rows, q, s_lo = blocks
    m, g, nr = sel.size, gen.shape[2], rows.size
    b = (np.concatenate((fr.force[sel], fr.moment[sel]), axis=1) / fr.weight).reshape(-1)
    nv = g + 1
    tt, ii, kk = np.meshgrid(np.arange(m), np.arange(6), np.arange(g), indexing="ij")
    a_eq = [(tt * 6 + ii).ravel(), (tt * nv + kk).ravel(), gen.ravel()]
    lim = fr.effort[rows]
    tr, rr, kr = np.meshgrid(np.arange(m), np.arange(nr), np.arange(g), indexing="ij")
    # −J λ − lim s ≤ −q  (rows 0..nr-1 of each frame) and J λ − lim s ≤ q (rows nr..2nr-1)
    jr = jac.ravel()
    ts, rs = np.meshgrid(np.arange(m), np.arange(2 * nr), indexing="ij")
    ub_r = np.concatenate(((tr * 2 * nr + rr).ravel(), (tr * 2 * nr + nr + rr).ravel(),
                           (ts * 2 * nr + rs).ravel()))
    ub_c = np.concatenate(((tr * nv + kr).ravel(), (tr * nv + kr).ravel(), (ts * nv + g).ravel()))
    ub_v = np.concatenate((-jr, jr, -np.tile(np.r_[lim, lim], m)))
    b_ub = np.concatenate((-q, q), axis=1).ravel()
    c2 = np.tile(np.r_[np.zeros(g), 1.0], m)
    lo2 = np.zeros(m * nv)
    lo2.reshape(m, nv)[:, g] = s_lo
    hi2 = np.full(m * nv, np.inf)
    hi2.reshape(m, nv)[:, :g] = np.where(on, np.inf, 0.0)
    x2 = _block_lp(c2, a_eq, b, [ub_r, ub_c, ub_v], b_ub, lo=lo2, hi=hi2, shape_eq=(6 * m, m * nv),
                   shape_ub=(2 * nr * m, m * nv))
    if x2 is None:
        return None
    return q - np.einsum("trg,tg->tr", jac, x2.reshape(m, nv)[:, :g])


def _prepare(robot: CompiledRobot, replay: ReplayResult, dyn: InverseDynamics, cfg: WrenchConfig
             ) -> tuple[_Frames, np.ndarray, np.ndarray]:
    fr = _frames(robot, replay, dyn, cfg)
    in_contact = np.stack([f["act"].any(axis=1) for f in fr.feet], axis=1)   # (T, F)
    zmp = _zmp_distance(fr, in_contact)
    return fr, in_contact, zmp


def _zmp_distance(fr: _Frames, in_contact: np.ndarray) -> np.ndarray:
    """(T,) signed distance of the ZMP (the root wrench's centre of pressure on z = 0) to the active vertices'
    hull."""
    t = fr.force.shape[0]
    ok = fr.force[:, 2] > _FEAS_TOL * fr.weight
    zmp, _ = _cop_and_yaw(fr.force, fr.moment, _FEAS_TOL * fr.weight)
    pts, frames = [], []
    for foot in fr.feet:
        ti, ki = np.nonzero(foot["act"])
        pts.append(foot["pts"][ti, ki, :2])
        frames.append(ti)
    dist = support_distance(support_polygons(np.concatenate(pts), np.concatenate(frames), t), zmp)
    out = np.where(in_contact.any(axis=1) & ok, dist, np.nan)
    return out


def _bilateral(fr: _Frames, t: np.ndarray, in_contact: np.ndarray) -> np.ndarray:
    """(S, N) torques on frames ``t`` of the unconstrained (bilateral) least-squares split of two feet, or the
    unique wrench of one foot; three or more feet: the inverse dynamics' joint rows (no split rule)."""
    out = fr.qfrc[t].copy()
    inc = in_contact[t]
    n = inc.sum(axis=1)
    w = np.concatenate((fr.force[t], fr.moment[t]), axis=1)
    for fi in range(len(fr.feet)):
        k = np.flatnonzero((n == 1) & inc[:, fi])
        if k.size:
            out[k] = _apply(fr, t[k], [w[k] if i == fi else None for i in range(len(fr.feet))])
    for a in range(len(fr.feet)):                 # each pair of feet in contact: their least-squares split
        for b in range(a + 1, len(fr.feet)):
            k = np.flatnonzero((n == 2) & inc[:, a] & inc[:, b])
            if k.size:
                w_a, w_b = _lstsq_split(fr, t[k], (a, b))
                ws: list[np.ndarray | None] = [None] * len(fr.feet)
                ws[a], ws[b] = w_a, w_b
                out[k] = _apply(fr, t[k], ws)
    return out


def _cop_and_yaw(force: np.ndarray, moment: np.ndarray, min_fz: float) -> tuple[np.ndarray, np.ndarray]:
    """Centre of pressure on z = 0 (S, 2) of wrenches [F; M about the world origin] (F_z <= ``min_fz``:
    divided by 1 instead) and the yaw moment about it (S,)."""
    fz = np.where(force[:, 2] > min_fz, force[:, 2], 1.0)
    p = np.stack((-moment[:, 1] / fz, moment[:, 0] / fz), axis=1)
    return p, moment[:, 2] - (p[:, 0] * force[:, 1] - p[:, 1] * force[:, 0])


def _share_wrench(force: np.ndarray, share: np.ndarray | float, cop_xy: np.ndarray, yaw: np.ndarray
                  ) -> np.ndarray:
    """(S, 6) [F; M about O] of ``share`` x ``force`` applied at ``cop_xy`` (on z = 0) plus a yaw moment."""
    f = np.asarray(share)[..., None] * force
    m = cross3(np.concatenate((cop_xy, np.zeros((cop_xy.shape[0], 1))), axis=1), f)
    m[:, 2] += yaw
    return np.concatenate((f, m), axis=1)


def _zmp_split(fr: _Frames, sel: np.ndarray, rect: list[tuple], shrink: float
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A candidate split of two feet's support from the ZMP z: z as a convex combination of three corners of
    the two rectangles shrunk by ``shrink`` about their centres (the most interior such triangle, all 56 at
    once); the weights of foot a's corners sum to α and place its centre of pressure at a. Foot a takes α·F at
    a, foot b the rest at b (these forces have no moment about z), and the yaw moment about z is shared in
    proportion to what each foot can hold at its centre of pressure (μ·f_z·(X − |u| + Y − |v|)). Shrinking
    keeps the centres of pressure off the corners, where a foot can hold no yaw moment. Returns (W_a, W_b (S,
    6) [F; M about O], ok (S,): a containing triangle exists)."""
    n = sel.size
    signs = np.array([(sx, sy) for sx in (-1, 1) for sy in (-1, 1)], dtype=np.float64)
    corners = []
    for f in (0, 1):
        _, centre, hx, hy, _ = rect[f]
        ax, ay = fr.feet[f]["ax"][sel, :2], fr.feet[f]["ay"][sel, :2]
        k = 1.0 - shrink
        corners.append(centre[sel, None, :2] + signs[None, :, :1] * (k * hx[sel])[:, None, None] * ax[:, None]
                       + signs[None, :, 1:] * (k * hy[sel])[:, None, None] * ay[:, None])
    pts = np.concatenate(corners, axis=1)                                                     # (S, 8, 2)
    of_a = np.r_[np.ones(4, bool), np.zeros(4, bool)]
    force, moment = fr.force[sel], fr.moment[sel]
    z, tau_n = _cop_and_yaw(force, moment, 0.0)             # the ZMP and the yaw moment about it
    a, b, c = pts[:, _TRIANGLES[:, 0]], pts[:, _TRIANGLES[:, 1]], pts[:, _TRIANGLES[:, 2]]     # (S, M, 2)
    e1, e2, ez = b - a, c - a, z[:, None] - a
    det = e1[..., 0] * e2[..., 1] - e1[..., 1] * e2[..., 0]
    good = np.abs(det) > 1e-12
    sd = np.where(good, det, 1.0)
    w1 = (ez[..., 0] * e2[..., 1] - ez[..., 1] * e2[..., 0]) / sd
    w2 = (e1[..., 0] * ez[..., 1] - e1[..., 1] * ez[..., 0]) / sd
    w = np.stack((1.0 - w1 - w2, w1, w2), axis=-1)                                            # (S, M, 3)
    score = np.where(good, w.min(axis=-1), -np.inf)
    best = np.argmax(score, axis=1)
    rows = np.arange(n)
    ok = score[rows, best] >= -1e-12
    wb = np.clip(w[rows, best], 0.0, 1.0)
    tb = _TRIANGLES[best]                                                                     # (S, 3)
    in_a = of_a[tb]
    alpha = (wb * in_a).sum(axis=1)
    p3 = pts[rows[:, None], tb]                                                               # (S, 3, 2)
    pa = (wb[..., None] * p3 * in_a[..., None]).sum(axis=1)
    pb = (wb[..., None] * p3 * ~in_a[..., None]).sum(axis=1)
    pa = np.where(alpha[:, None] > 1e-12, pa / np.maximum(alpha, 1e-12)[:, None], z)
    pb = np.where(alpha[:, None] < 1 - 1e-12, pb / np.maximum(1 - alpha, 1e-12)[:, None], z)
    cap = []
    for f, share, pc in ((0, alpha, pa), (1, 1.0 - alpha, pb)):
        _, centre, hx, hy, _ = rect[f]
        rel = pc - centre[sel, :2]
        u = np.abs(np.einsum("ti,ti->t", rel, fr.feet[f]["ax"][sel, :2]))
        v = np.abs(np.einsum("ti,ti->t", rel, fr.feet[f]["ay"][sel, :2]))
        cap.append(share * np.maximum(hx[sel] - u + hy[sel] - v, 0.0))
    tot = cap[0] + cap[1]
    yaw_a = np.where(tot > 0, cap[0] / np.where(tot > 0, tot, 1.0), alpha)
    return (_share_wrench(force, alpha, pa, yaw_a * tau_n),
            _share_wrench(force, 1.0 - alpha, pb, (1.0 - yaw_a) * tau_n), ok)


_TRIANGLES = np.array([(i, j, k) for i in range(8) for j in range(i + 1, 8) for k in range(j + 1, 8)])
_SHRINK = (0.5, 0.25, 0.0)  # the rectangles' shrink levels tried by the triangle split, most interior first


def _centre_split(fr: _Frames, sel: np.ndarray, rect: list[tuple]) -> tuple[np.ndarray, np.ndarray]:
    """The first candidate split from the ZMP z: α from z's position along the segment between the two
    rectangle centres (clipped to [0, 1]), both centres of pressure shifted by z's offset from that segment
    (α·a + (1 − α)·b = z); the force is shared by α, the yaw moment about z in proportion to what each foot's
    rectangle can hold (μ(X + Y) f_z). Returns (W_a, W_b) (S, 6) [F; M about O]; the cone test judges them."""
    force, moment = fr.force[sel], fr.moment[sel]
    z, tau_n = _cop_and_yaw(force, moment, 0.0)
    ca, cb = rect[0][1][sel, :2], rect[1][1][sel, :2]
    seg = cb - ca
    u = np.einsum("ti,ti->t", z - ca, seg) / np.maximum(np.einsum("ti,ti->t", seg, seg), 1e-12)
    alpha = 1.0 - np.clip(u, 0.0, 1.0)
    d = z - (alpha[:, None] * ca + (1.0 - alpha)[:, None] * cb)
    cap_a = alpha * (rect[0][2][sel] + rect[0][3][sel])
    cap_b = (1.0 - alpha) * (rect[1][2][sel] + rect[1][3][sel])
    yaw_a = np.where(cap_a + cap_b > 0, cap_a / np.maximum(cap_a + cap_b, 1e-12), alpha)
    return (_share_wrench(force, alpha, ca + d, yaw_a * tau_n),
            _share_wrench(force, 1.0 - alpha, cb + d, (1.0 - yaw_a) * tau_n))


def _with_couple(fr: _Frames, sel: np.ndarray, w_a: np.ndarray, w_b: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The same split with the feet's yaw moments (about their centres of pressure) carried by a horizontal
    force couple between the two centres of pressure instead: +Δf on foot a, −Δf on foot b, with
    (p_a − p_b) × Δf = τ_a + τ_b. Total force and moment are unchanged; the friction the couple uses is what
    the split left over (two feet apart hold a yaw moment far better as a couple than each foot on its
    own)."""
    (p_a, yaw_a), (p_b, yaw_b) = (_cop_and_yaw(w[:, :3], w[:, 3:], 1e-12) for w in (w_a, w_b))
    r = p_a - p_b
    r2 = np.einsum("ti,ti->t", r, r)
    ok = r2 > 1e-6
    k = np.where(ok, (yaw_a + yaw_b) / np.where(ok, r2, 1.0), 0.0)
    df = np.stack((-r[:, 1] * k, r[:, 0] * k, np.zeros(sel.size)), axis=1)
    return (w_a + _share_wrench(df, 1.0, p_a, -np.where(ok, yaw_a, 0.0)),
            w_b + _share_wrench(df, -1.0, p_b, -np.where(ok, yaw_b, 0.0)))


def _split_violation(fr: _Frames, sel: np.ndarray, rect: list[tuple], ws: tuple[np.ndarray, np.ndarray],
                     mu: float) -> np.ndarray:
    """(S,) largest cone row (m·g units) of a two-foot split's wrenches."""
    viol = np.full(sel.size, -np.inf)
    for fi, w in zip((0, 1), ws, strict=True):
        _, centre, hx, hy, _ = rect[fi]
        f_l, m_l = _foot_wrench_local(w[:, :3], w[:, 3:], centre[sel], fr.feet[fi]["ax"][sel],
                                      fr.feet[fi]["ay"][sel])
        viol = np.maximum(viol, _cwc_scaled(f_l, m_l, hx[sel], hy[sel], mu=mu, weight=fr.weight))
    return viol


def contact_wrench(robot: CompiledRobot, replay: ReplayResult, dyn: InverseDynamics,
                   cfg: WrenchConfig | None = None) -> ContactWrench:
    """Feasibility and the smallest joint-torque ratio per frame (the fast path; see the module docstring).

    Args:
        robot: the compiled robot (feet, effort limits, mass). replay: its replay (body poses, joint axes,
            simulator foot contacts). dyn: the inverse dynamics of the same states (``replay_dynamics``).
        cfg: settings.

    Returns:
        :class:`ContactWrench`. The checks and the recording's torque plots ask for the same replay: a second
        call with the same (frozen, read-only) replay, inverse dynamics and settings returns the first result.
    """
    cfg = cfg or WrenchConfig()
    key = (id(replay), id(dyn))
    with _MEMO_LOCK:
        hit = _MEMO.get(key)
    if hit is not None and hit[0]() is replay and hit[1]() is dyn and hit[2] == cfg and hit[3]() is robot:
        return hit[4]
    out = _contact_wrench(robot, replay, dyn, cfg)
    with _MEMO_LOCK:  # every input held weakly: the memo keeps no clip and no robot alive
        _MEMO[key] = (weakref.ref(replay), weakref.ref(dyn), cfg, weakref.ref(robot), out)
        while len(_MEMO) > _MEMO_SIZE:
            del _MEMO[next(iter(_MEMO))]
    return out


# The last results, keyed by the identity of their replay and inverse dynamics (both frozen, their arrays
# read-only; held by weak reference, as the robot): the torque check and the recording's torque plots share one
# solve.
_MEMO: dict[tuple[int, int], tuple] = {}
_MEMO_LOCK = threading.Lock()
_MEMO_SIZE = 16


@dataclass
class _Decided:
    """The fast path's per-frame state while it runs: status, torques, which are exact, which need the LP."""

    status: np.ndarray
    tau: np.ndarray
    exact: np.ndarray
    need_lp: np.ndarray


def _single_support(fr: _Frames, rect: list[tuple], nfeet: np.ndarray, in_contact: np.ndarray, d: _Decided, *,
                    mu: float) -> None:
    """One foot in contact: its wrench is the root wrench (unique torques); its cone decides feasibility."""
    for fi, foot in enumerate(fr.feet):
        ok, centre, hx, hy, whole = rect[fi]
        sel = np.flatnonzero((nfeet == 1) & in_contact[:, fi] & ok)
        if sel.size:
            w = np.concatenate((fr.force[sel], fr.moment[sel]), axis=1)
            f_l, m_l = _foot_wrench_local(fr.force[sel], fr.moment[sel], centre[sel], foot["ax"][sel],
                                          foot["ay"][sel])
            viol = _cwc_scaled(f_l, m_l, hx[sel], hy[sel], mu=mu, weight=fr.weight)
            out = ~(viol <= _FEAS_TOL)                       # NaN (a broken wrench) is not feasible
            d.status[sel[out & whole[sel]]] = INFEASIBLE
            # outside an inner rectangle's cone: undecided, unless outside the bounding rectangle's too
            k = np.flatnonzero(out & ~whole[sel])
            if k.size:
                oc, ox, oy = (a[sel[k]] for a in _outer_rectangle(foot))
                fo, mo = _foot_wrench_local(fr.force[sel[k]], fr.moment[sel[k]], oc, foot["ax"][sel[k]],
                                            foot["ay"][sel[k]])
                beyond = _cwc_scaled(fo, mo, ox, oy, mu=mu, weight=fr.weight) > _FEAS_TOL
                d.status[sel[k[beyond]]] = INFEASIBLE
                d.need_lp[sel[k[~beyond]]] = True
            d.tau[sel] = _apply(fr, sel, [w if i == fi else None for i in range(len(fr.feet))])
            d.exact[sel] = True                              # one foot: the torques are unique
        d.need_lp |= (nfeet == 1) & in_contact[:, fi] & ~ok


def _double_support(fr: _Frames, rect: list[tuple], sel: np.ndarray, d: _Decided, mu: float) -> None:
    """Two rectangular supports (frames ``sel``): the candidate splits; a frame none of them proves feasible
    goes to the LP."""
    w_a, w_b = _lstsq_split(fr, sel, (0, 1))
    z_a, z_b = _centre_split(fr, sel, rect)
    ok_ls = _split_violation(fr, sel, rect, (w_a, w_b), mu) <= _FEAS_TOL
    ok_z = _split_violation(fr, sel, rect, (z_a, z_b), mu) <= _FEAS_TOL
    # then, only where neither split is in the cones: the centre split with its yaw as a force couple, and the
    # triangle splits (each alone and with the couple)
    k = np.flatnonzero(~ok_z & ~ok_ls)
    if k.size:
        c_a, c_b = _with_couple(fr, sel[k], z_a[k], z_b[k])
        ok_c = _split_violation(fr, sel[k], rect, (c_a, c_b), mu) <= _FEAS_TOL
        z_a[k[ok_c]], z_b[k[ok_c]] = c_a[ok_c], c_b[ok_c]
        ok_z[k[ok_c]] = True
    for shrink in _SHRINK:
        k = np.flatnonzero(~ok_z & ~ok_ls)
        if not k.size:
            break
        t_a, t_b, t_ok = _zmp_split(fr, sel[k], rect, shrink)
        for cand in ((t_a, t_b), _with_couple(fr, sel[k], t_a, t_b)):
            ok_t = t_ok & ~ok_z[k] & (_split_violation(fr, sel[k], rect, cand, mu) <= _FEAS_TOL)
            z_a[k[ok_t]], z_b[k[ok_t]] = cand[0][ok_t], cand[1][ok_t]
            ok_z[k[ok_t]] = True
    t_ls = _apply(fr, sel, [w_a, w_b])
    t_z = _apply(fr, sel, [z_a, z_b])
    use_z = ok_z & (~ok_ls | (_ratio(t_z, fr.effort)[0] < _ratio(t_ls, fr.effort)[0]))
    d.tau[sel] = np.where(use_z[:, None], t_z, t_ls)
    d.need_lp[sel[~ok_ls & ~ok_z]] = True


def _solve(fr: _Frames, frames: np.ndarray, d: _Decided, in_contact: np.ndarray, cfg: WrenchConfig) -> None:
    """The LP on ``frames`` (one block LP from ``batch_lp_from`` frames on), exact from then on."""
    if frames.size >= cfg.batch_lp_from:           # one HiGHS call for all: ~3x cheaper per frame
        feas, _, tq = _lp_batch(fr, frames, cfg.mu)
    else:
        feas, _, tq = _lp_each(fr, frames, cfg.mu)
    d.exact[frames] = True
    d.status[frames] = np.where(feas, FEASIBLE, INFEASIBLE)
    d.tau[frames] = tq
    bad = frames[~feas]
    if bad.size:
        d.tau[bad] = _bilateral(fr, bad, in_contact)


def _contact_wrench(robot: CompiledRobot, replay: ReplayResult, dyn: InverseDynamics,
                    cfg: WrenchConfig) -> ContactWrench:
    fr, in_contact, zmp = _prepare(robot, replay, dyn, cfg)
    t = fr.force.shape[0]
    nfeet = in_contact.sum(axis=1)
    d = _Decided(status=np.full(t, FEASIBLE, dtype=np.int8), tau=fr.qfrc.copy(), exact=nfeet == 0,
                 need_lp=np.zeros(t, dtype=bool))
    d.status[nfeet == 0] = AIRBORNE
    rect = [_rectangles(f) for f in fr.feet]
    _single_support(fr, rect, nfeet, in_contact, d, mu=cfg.mu)
    # ZMP outside the active vertices' hull (or no upward force): no contact force exists, exactly (the single
    # rectangular supports above were decided by their cone, which contains this test)
    outside = (nfeet >= 1) & ~(zmp <= _ZMP_TOL_M) & ~(d.exact & ~d.need_lp)
    d.status[outside] = INFEASIBLE
    d.exact[outside] = True
    d.need_lp &= ~outside
    two = np.flatnonzero((nfeet == 2) & ~outside)
    if len(fr.feet) == 2 and two.size:
        ok2 = rect[0][0][two] & rect[1][0][two]
        d.need_lp[two[~ok2]] = True
        if ok2.any():
            _double_support(fr, rect, two[ok2], d, cfg.mu)
    # three or more feet in contact, or two of a robot with more than two feet: no candidate split, the LP
    # decides
    d.need_lp |= ((nfeet > 2) | ((nfeet == 2) & (len(fr.feet) != 2))) & ~outside
    if outside.any():
        d.tau[outside] = _bilateral(fr, np.flatnonzero(outside), in_contact)
    ratio, _ = _ratio(d.tau, fr.effort)
    # bounds above the limit need the exact minimum (the verdict), unless an exact frame is over it already:
    # the verdict is then decided, and the bounds stay bounds (``max_exact`` says so) unless
    # ``max_lp_frames`` asks
    known = d.exact & ~d.need_lp & (d.status != INFEASIBLE)
    if not (known.any() and float(ratio[known].max()) > cfg.need_exact_above):
        d.need_lp |= (d.status == FEASIBLE) & ~d.exact & (ratio > cfg.need_exact_above)
    todo = np.flatnonzero(d.need_lp)
    if todo.size:
        _solve(fr, todo, d, in_contact, cfg)
    lp_count = int(todo.size)
    ratio, _ = _ratio(d.tau, fr.effort)
    # the clip's maximum over feasible/airborne frames: LPs on the largest bounds until an exact frame leads
    judged = d.status != INFEASIBLE
    while judged.any() and lp_count - todo.size < cfg.max_lp_frames:
        top = int(np.argmax(np.where(judged, ratio, -np.inf)))
        if d.exact[top]:
            break
        _solve(fr, np.array([top]), d, in_contact, cfg)
        lp_count += 1
        judged[top] = d.status[top] != INFEASIBLE
        ratio[top] = _ratio(d.tau[top:top + 1], fr.effort)[0][0]
    # no frame judged (every stance frame infeasible): the values are the bilateral split's, not a minimum
    top_exact = bool(d.exact[int(np.argmax(np.where(judged, ratio, -np.inf)))]) if judged.any() else False
    return _frozen(ContactWrench(status=d.status, torque_ratio=ratio, exact=d.exact, joint_torque=d.tau,
                                 zmp_dist_m=zmp, residual_force_frac=rowops.norm(fr.force) / fr.weight,
                                 effort=fr.effort, lp_frames=lp_count, max_exact=top_exact))


def _frozen(cw: ContactWrench) -> ContactWrench:
    """``cw`` with read-only arrays: the memo hands the same result to every caller."""
    for name in ("status", "torque_ratio", "exact", "joint_torque", "zmp_dist_m", "residual_force_frac", "effort"):
        getattr(cw, name).setflags(write=False)
    return cw


def _cwc_scaled(f_l: np.ndarray, m_l: np.ndarray, hx: np.ndarray, hy: np.ndarray, *, mu: float,
                weight: float) -> np.ndarray:
    """:func:`cwc_violation` in units of m·g (moments per metre), for one tolerance on every row."""
    return cwc_violation(f_l / weight, m_l / weight, hx, hy, mu)


def contact_wrench_reference(robot: CompiledRobot, replay: ReplayResult, dyn: InverseDynamics,
                             cfg: WrenchConfig | None = None) -> ContactWrench:
    """The slow reference: the LP on every contact frame (airborne frames as in the fast path)."""
    cfg = cfg or WrenchConfig()
    fr, in_contact, zmp = _prepare(robot, replay, dyn, cfg)
    t = fr.force.shape[0]
    status = np.full(t, AIRBORNE, dtype=np.int8)
    tau = fr.qfrc.copy()
    contact = np.flatnonzero(in_contact.any(axis=1))
    for ti in contact:
        feas, _, tq = _lp(fr, int(ti), cfg.mu)
        status[ti] = FEASIBLE if feas else INFEASIBLE
        tau[ti] = tq
    bad = np.flatnonzero(status == INFEASIBLE)
    if bad.size:
        tau[bad] = _bilateral(fr, bad, in_contact)
    ratio, _ = _ratio(tau, fr.effort)
    return ContactWrench(status=status, torque_ratio=ratio, exact=np.ones(t, dtype=bool), joint_torque=tau,
                         zmp_dist_m=zmp, residual_force_frac=rowops.norm(fr.force) / fr.weight,
                         effort=fr.effort, lp_frames=int(contact.size), max_exact=True)
