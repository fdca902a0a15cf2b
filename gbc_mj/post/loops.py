"""Loop closure ("cyclic subsequence", Known errors D1-D5) and the optional extension of a cycle to a minimum length.

Definition (upstream, upstream-gbc-facts §9): the longest span [s, e] whose filtered joint-angle vectors satisfy
‖a_s − a_e‖₂ ≤ 0.15 rad (Euclidean over all DOFs), accepted only if e − s ≥ min_subseq_ratio·T; optionally the root
velocities at both ends must also agree. Ties in length go to the earliest start.

Search: exact, vectorised and memory-bounded. A decimated grid (every ``decimate``-th frame) gives a valid pair, hence
a lower bound on the best length, cheaply; the refinement pass then scans row blocks of the full distance matrix
(Gram-matrix form, ``block_rows`` × T at a time) only for gaps longer than the best found so far, and stops as soon as
no remaining start can beat it. Near-static clips (upstream's O(T²) case) end after the first block.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass

import numpy as np

from gbc_mj.errors import ConfigError, InvalidMotion
from gbc_mj.transforms import (
    quat_conj,
    quat_from_yaw,
    quat_mul,
    quat_rotate,
    quat_to_rotvec,
    rotvec_to_quat,
    yaw_of_quat,
)
from gbc_mj.types import RobotMotion

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LoopConfig:
    """Loop-closure settings."""

    joint_tol_rad: float = 0.15  # upstream: ‖a_s − a_e‖₂ ≤ 0.15 over all DOFs (upstream-gbc-facts §9)
    min_subseq_ratio: float = 0.2  # upstream default; the spec's examples use 0.25-0.3
    # Root velocity match at both ends [m/s] (None = not required, as upstream). 0.3 m/s is about a fifth of a
    # walking speed: a loop that joins a stop to a stride is rejected, speed noise of a steady gait is not.
    root_vel_tol_mps: float | None = 0.3
    decimate: int = 4  # coarse-grid stride [frames] for the lower bound
    block_rows: int = 512  # rows of the distance matrix held at once (memory ~ block_rows × T × 8 bytes)
    # Extension (D5), off by default: repeat whole cycles until at least this many frames (0 = off).
    extend_min_frames: int = 0
    extend_blend_frames: int = 5  # frames before each seam over which the seam residual is ramped in


def _sqdist_block(a: np.ndarray, a_sq: np.ndarray, rows: slice, cols: slice) -> np.ndarray:
    d = a_sq[rows, None] + a_sq[None, cols] - 2.0 * (a[rows] @ a[cols].T)
    return np.maximum(d, 0.0)


def _resolve_args(args: tuple, dt: float | None, cfg: LoopConfig | None,
                  root_lin_vel_w: np.ndarray | None) -> tuple[float | None, LoopConfig | None, np.ndarray | None]:
    # Two documented call orders: (joint_pos, dt, cfg, root_lin_vel_w=None) and docs/interfaces.md's
    # (joint_pos, root_lin_vel_w, dt, cfg). Tell them apart by the type of the first extra argument.
    args = list(args)
    if args and (args[0] is None or isinstance(args[0], np.ndarray) or hasattr(args[0], "__len__")):
        root_lin_vel_w = args.pop(0) if root_lin_vel_w is None else root_lin_vel_w
    if args:
        dt = args.pop(0)
    if args:
        cfg = args.pop(0)
    if args:
        root_lin_vel_w = args.pop(0)
    return dt, cfg, root_lin_vel_w


class _PairSearch:
    """Frame pairs (s, e) whose joint angles (and root velocities, when given) match within the tolerances."""

    def __init__(self, a: np.ndarray, v: np.ndarray | None, tol2: float, vtol2: float) -> None:
        self.a, self.v, self.tol2, self.vtol2 = a, v, tol2, vtol2
        self.t = a.shape[0]
        self.a_sq = np.einsum("ij,ij->i", a, a)
        self.v_sq = np.einsum("ij,ij->i", v, v) if v is not None else None
        # Gram-form distances carry rounding ~1e-12; candidates within this margin are re-checked exactly.
        self.margin = 1e-9 * (1.0 + float(self.a_sq.max()))

    def exact_ok(self, s: int, e: int) -> bool:
        a, v = self.a, self.v
        ok = float(np.sum((a[s] - a[e]) ** 2)) <= self.tol2
        if ok and v is not None:
            ok = float(np.sum((v[s] - v[e]) ** 2)) <= self.vtol2
        return ok

    def coarse(self, min_gap: int, k: int, block_rows: int) -> tuple[int, int, int] | None:
        """1) Coarse grid (every k-th frame): a real pair, so a valid lower bound; None without a grid."""
        t = self.t
        best: tuple[int, int, int] | None = None
        if k > 1 and t // k >= 2:
            step_rows = max(1, block_rows)
            for r0 in range(0, t - min_gap, step_rows * k):
                r1 = min(t - min_gap, r0 + step_rows * k)
                got = self.best_in_rows(r0, r1, min_gap, stride=k)
                if got is not None and (best is None or got[0] > best[0]):
                    best = got
        return best

    def refine(self, best: tuple[int, int, int] | None, min_gap: int,
               block_rows: int) -> tuple[int, int, int] | None:
        """2) Exact refinement over every start that could still beat the bound ``best``."""
        t = self.t
        r0 = 0
        while r0 < t - min_gap:
            need = min_gap if best is None else best[0] + 1  # strictly longer than the bound
            if r0 + need > t - 1:
                break
            r1 = min(t - need, r0 + max(1, block_rows))
            got = self.best_in_rows(r0, r1, need)
            if got is not None and (best is None or got[0] > best[0] or (got[0] == best[0] and got[1] < best[1])):
                best = got
            r0 = r1
        return best

    def earliest(self, best: tuple[int, int, int]) -> tuple[int, int, int]:
        """Ties: the same length may exist at an earlier start than the coarse pair; rows before best[1] were
        scanned for gaps >= best's length only before it was found, so re-scan them for an equal gap."""
        gap, s_best, e_best = best
        for s in range(0, s_best):
            e = s + gap
            if e < self.t and self.exact_ok(s, e):
                s_best, e_best = s, e
                break
        return gap, s_best, e_best

    def best_in_rows(self, r0: int, r1: int, c0: int, stride: int = 1) -> tuple[int, int, int] | None:
        """Best (gap, s, e) over starts r0..r1-1 (step stride) and ends >= s + c0 (same stride grid)."""
        a, v, a_sq, v_sq, t = self.a, self.v, self.a_sq, self.v_sq, self.t
        tol2, vtol2, margin, exact_ok = self.tol2, self.vtol2, self.margin, self.exact_ok
        rows = np.arange(r0, r1, stride)
        cols = np.arange(rows[0] + c0, t, stride) if stride > 1 else None
        if stride > 1:
            if cols.size == 0:
                return None
            d = np.maximum(a_sq[rows, None] + a_sq[None, cols] - 2.0 * (a[rows] @ a[cols].T), 0.0)
            ok = d <= tol2 + margin
            if v is not None:
                dv = np.maximum(v_sq[rows, None] + v_sq[None, cols] - 2.0 * (v[rows] @ v[cols].T), 0.0)
                ok &= dv <= vtol2 + margin
            ok &= cols[None, :] - rows[:, None] >= c0
            col_idx = cols
        else:
            cs = slice(r0 + c0, t)
            if r0 + c0 >= t:
                return None
            d = _sqdist_block(a, a_sq, slice(r0, r1), cs)
            ok = d <= tol2 + margin
            if v is not None:
                ok &= _sqdist_block(v, v_sq, slice(r0, r1), cs) <= vtol2 + margin
            col_idx = np.arange(r0 + c0, t)
            ok &= col_idx[None, :] - rows[:, None] >= c0
        best = None
        any_row = ok.any(axis=1)
        for i in np.nonzero(any_row)[0]:
            s = int(rows[i])
            for j in np.nonzero(ok[i])[0][::-1]:  # largest end first; exact re-check
                e = int(col_idx[j])
                if best is not None and e - s <= best[0]:
                    break
                if exact_ok(s, e):
                    if best is None or e - s > best[0]:
                        best = (e - s, s, e)
                    break
        return best



def find_cyclic_subseq(joint_pos: np.ndarray, *args: object, dt: float | None = None,
                       cfg: LoopConfig | None = None,
                       root_lin_vel_w: np.ndarray | None = None) -> tuple[int, int] | None:
    """The longest loop-closure span of a clip, or None.

    Call as ``find_cyclic_subseq(joint_pos, dt, cfg, root_lin_vel_w=None)``; the order of docs/interfaces.md,
    ``find_cyclic_subseq(joint_pos, root_lin_vel_w, dt, cfg)``, is accepted too.

    Args:
        joint_pos: (T, N) filtered joint angles [rad].
        dt: frame period [s] (only used in log messages; thresholds are in rad and m/s).
        cfg: settings (default :class:`LoopConfig`).
        root_lin_vel_w: (T, 3) root velocity [m/s] or None; with ``cfg.root_vel_tol_mps`` set, both ends must
            also satisfy ‖v_s − v_e‖ ≤ tol.

    Returns:
        (start, end) frame indices with end − start ≥ ceil(min_subseq_ratio·T), or None.
    """
    dt, cfg, root_lin_vel_w = _resolve_args(args, dt, cfg, root_lin_vel_w)
    cfg = cfg or LoopConfig()
    a = np.asarray(joint_pos, dtype=np.float64)
    if a.ndim != 2:
        raise InvalidMotion(f"find_cyclic_subseq: joint_pos must be (T, N), got shape {a.shape}")
    if not np.isfinite(a).all():
        raise InvalidMotion("find_cyclic_subseq: joint_pos has non-finite values")
    t = a.shape[0]
    if not 0.0 <= cfg.min_subseq_ratio <= 1.0:
        raise ConfigError(f"min_subseq_ratio must be in [0, 1], got {cfg.min_subseq_ratio}")
    min_gap = max(1, math.ceil(cfg.min_subseq_ratio * t - 1e-9))
    if t < 2 or min_gap > t - 1:
        return None
    tol2 = cfg.joint_tol_rad ** 2
    v = None
    vtol2 = 0.0  # unused without v
    if root_lin_vel_w is not None and cfg.root_vel_tol_mps is not None:
        v = np.asarray(root_lin_vel_w, dtype=np.float64)
        if v.shape != (t, 3):
            raise InvalidMotion(f"find_cyclic_subseq: root_lin_vel_w must be ({t}, 3), got {v.shape}")
        vtol2 = cfg.root_vel_tol_mps ** 2
    search = _PairSearch(a, v, tol2, vtol2)
    best = search.coarse(min_gap, max(1, int(cfg.decimate)), cfg.block_rows)
    best = search.refine(best, min_gap, cfg.block_rows)
    if best is None:
        return None
    gap, s_best, e_best = search.earliest(best)
    log.debug("cyclic span [%d, %d] of %d frames (%.2f s)", s_best, e_best, t, gap * (dt or 0.0))
    return (s_best, e_best)


def _ramp_correction(n: int) -> np.ndarray:
    return (np.arange(1, n + 1) / (n + 1)).astype(np.float64)


def extend_cycle(motion: RobotMotion, span: tuple[int, int], min_frames: int, blend_frames: int = 5) -> RobotMotion:
    """Repeat whole cycles of every signal until the clip has at least ``min_frames`` frames (D5, optional).

    Output frames: the prefix 0..s-1, then cycles of frames s..e-1 repeated k times (k the smallest count reaching
    ``min_frames``), then one closing frame (the start of cycle k+1). Cycle c is re-anchored by G^c, where G is the
    planar transform (heading + xy; z untouched) carrying frame s onto frame e, so the root keeps moving forward.
    The seam residual (frame e vs G·frame s) is ramped into the last ``blend_frames`` frames of the cycle template —
    linearly for joints and positions, on the rotation manifold (fractional rotation) for the root orientation.
    ``cyclic_subseq`` stays (s, e); ``meta["extended"]`` records the cycle count.
    """
    s, e = (int(x) for x in span)
    t = motion.num_frames
    if not 0 <= s < e < t:
        raise InvalidMotion(f"extend_cycle: span {span} outside [0, {t})")
    length = e - s
    if min_frames <= t:
        return motion
    k = max(1, math.ceil((min_frames - 1 - s) / length))
    nb = max(0, min(int(blend_frames), length - 1))
    w = np.zeros(length)
    if nb:
        w[length - nb:] = _ramp_correction(nb)
    # Planar transform G: frame s -> frame e.
    dpsi = float(yaw_of_quat(motion.root_quat_w[e]) - yaw_of_quat(motion.root_quat_w[s]))
    gq = quat_from_yaw(dpsi)
    gt = motion.root_pos_w[e] - quat_rotate(gq, motion.root_pos_w[s])
    gt[2] = 0.0
    idx = np.arange(s, e)

    # Template cycle with the seam residual ramped in (in cycle-0 coordinates).
    def lin(x: np.ndarray, target: np.ndarray, end: np.ndarray) -> np.ndarray:
        return x[idx] + w.reshape((-1,) + (1,) * (x.ndim - 1)) * (target - end)[None]

    g_pos_s = quat_rotate(gq, motion.root_pos_w[s]) + gt
    g_pos_s[2] = motion.root_pos_w[s, 2]
    tpl_pos = lin(motion.root_pos_w, g_pos_s, motion.root_pos_w[e])
    d_rot = quat_to_rotvec(quat_mul(quat_mul(gq, motion.root_quat_w[s]), quat_conj(motion.root_quat_w[e])))
    tpl_quat = quat_mul(rotvec_to_quat(w[:, None] * d_rot[None]), motion.root_quat_w[idx])
    tpl_q = lin(motion.joint_pos, motion.joint_pos[s], motion.joint_pos[e])
    tpl_qraw = lin(motion.joint_pos_raw, motion.joint_pos_raw[s], motion.joint_pos_raw[e])
    hum = motion.human_pose_aa
    hq_s = quat_mul(gq, rotvec_to_quat(hum[s, :3]))
    d_h = quat_to_rotvec(quat_mul(hq_s, quat_conj(rotvec_to_quat(hum[e, :3]))))
    tpl_hroot = quat_mul(rotvec_to_quat(w[:, None] * d_h[None]), rotvec_to_quat(hum[idx, :3]))
    tpl_hbody = lin(hum[:, 3:], hum[s, 3:], hum[e, 3:])

    pos, quat, jq, jqr, hroot, hbody = ([motion.root_pos_w[:s]], [motion.root_quat_w[:s]], [motion.joint_pos[:s]],
                                        [motion.joint_pos_raw[:s]], [rotvec_to_quat(hum[:s, :3])], [hum[:s, 3:]])
    cq, ct = np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3)  # G^c
    for _ in range(k + 1):
        n = length
        if len(pos) == k + 1:  # closing frame only
            n = 1
        p = quat_rotate(cq, tpl_pos[:n]) + ct
        p[:, 2] = tpl_pos[:n, 2]
        pos.append(p)
        quat.append(quat_mul(cq, tpl_quat[:n]))
        hroot.append(quat_mul(cq, tpl_hroot[:n]))
        jq.append(tpl_q[:n])
        jqr.append(tpl_qraw[:n])
        hbody.append(tpl_hbody[:n])
        ct = quat_rotate(gq, ct) + gt  # G^{c+1} = G ∘ G^c
        cq = quat_mul(gq, cq)
    out_idx = np.concatenate((np.arange(s), s + (np.arange(k * length + 1) % length)))

    def rep(x: np.ndarray | None) -> np.ndarray | None:
        return None if x is None else x[out_idx]

    human = np.concatenate((quat_to_rotvec(np.concatenate(hroot)), np.concatenate(hbody)), axis=1)
    meta = dict(motion.meta)
    meta["extended"] = {"cycles": int(k), "span": [s, e], "blend_frames": int(nb), "source_frames": int(t)}
    return dataclasses.replace(
        motion,
        root_pos_w=np.concatenate(pos), root_quat_w=np.concatenate(quat), joint_pos=np.concatenate(jq),
        joint_pos_raw=np.concatenate(jqr), human_pose_aa=human, foot_contact=rep(motion.foot_contact),
        foot_contact_sim=rep(motion.foot_contact_sim), keypoint_error_m=rep(motion.keypoint_error_m),
        cyclic_subseq=(s, e), meta=meta,
    )
