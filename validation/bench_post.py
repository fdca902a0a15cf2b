"""Post-processing throughput on synthetic clips (29 DOF, 500-5000 frames at 50 fps).

Stages timed per clip: ``postprocess`` (Hampel + Butterworth on joints, clamp, root smoothing, trans low-pass,
heading normalisation), ``kinematic_contacts`` (2 feet), ``find_cyclic_subseq`` (with the root-velocity gate),
``mirror_motion`` and the GBC export (``to_gbc_dict`` + serialisation to bytes). Reports the median over repeats
as frames/s, to ``validation/reports/bench_post.{md,json}``.

Usage: python validation/bench_post.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gbc_mj.derivatives import finite_difference
from gbc_mj.export.gbc import gbc_bytes, to_gbc_dict
from gbc_mj.post.contacts import kinematic_contacts
from gbc_mj.post.loops import LoopConfig, find_cyclic_subseq
from gbc_mj.post.mirror import mirror_motion
from gbc_mj.post.process import PostConfig, postprocess
from gbc_mj.transforms import quat_from_yaw, quat_mul, rotvec_to_quat
from gbc_mj.types import RobotMotion

N_DOF = 29
DT = 0.02


@dataclass(frozen=True)
class _Robot:
    dof_names: tuple[str, ...]
    joint_limits: np.ndarray


@dataclass(frozen=True)
class _Rules:
    perm: np.ndarray
    sign: np.ndarray
    foot_perm: np.ndarray


def synthetic_clip(t: int, seed: int = 0) -> tuple[RobotMotion, np.ndarray, np.ndarray]:
    """A noisy gait-like clip (1.1 s period) plus foot positions (T, 2, 3) and heights (T, 2)."""
    rng = np.random.default_rng(seed)
    time_s = np.arange(t) * DT
    ph = 2 * np.pi * time_s / 1.1
    q = 0.5 * np.sin(ph[:, None] + rng.uniform(0, 2 * np.pi, N_DOF)) + rng.normal(scale=0.01, size=(t, N_DOF))
    q[rng.integers(0, t, 5), rng.integers(0, N_DOF, 5)] += 0.8  # glitches for Hampel
    quat = quat_mul(quat_from_yaw(0.1 * time_s), rotvec_to_quat(np.stack((0.03 * np.sin(ph), 0.05 + 0 * ph,
                                                                          0 * ph), axis=1)))
    pos = np.stack((1.2 * time_s, 0.05 * np.sin(ph), 0.75 + 0.02 * np.sin(2 * ph)), axis=1)
    pos += rng.normal(scale=0.002, size=pos.shape)
    m = RobotMotion(robot="bench", dof_names=tuple(f"j{i}" for i in range(N_DOF)), dt=DT, joint_pos=q,
                    joint_pos_raw=q, root_pos_w=pos, root_quat_w=quat, human_pose_aa=rng.normal(size=(t, 66)),
                    foot_names=("left", "right"), title=f"bench_{t}", source_fps=120.0)
    swing = np.stack((np.maximum(np.sin(ph), 0), np.maximum(-np.sin(ph), 0)), axis=1)
    foot = np.zeros((t, 2, 3))
    foot[..., 0] = 1.2 * time_s[:, None] - 0.3 * np.cos(ph)[:, None] * [1, -1]
    foot[..., 1] = [0.1, -0.1]
    foot[..., 2] = 0.08 * swing
    return m, foot, foot[..., 2].copy()


def run_once(m: RobotMotion, foot: np.ndarray, height: np.ndarray, robot: _Robot, rules: _Rules) -> dict[str, float]:
    out: dict[str, float] = {}
    t0 = time.perf_counter()
    pm = postprocess(m, robot, PostConfig())
    out["postprocess"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    c = kinematic_contacts(foot, height, DT)
    out["contacts"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    span = find_cyclic_subseq(pm.joint_pos, DT, LoopConfig(), root_lin_vel_w=finite_difference(pm.root_pos_w, DT))
    out["loops"] = time.perf_counter() - t0
    pm = pm.replace(foot_contact=c, foot_contact_sim=c, cyclic_subseq=span)
    t0 = time.perf_counter()
    mirror_motion(pm, rules)
    out["mirror"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    gbc_bytes(to_gbc_dict(pm, robot_name="bench"))
    out["export"] = time.perf_counter() - t0
    out["total"] = sum(out.values())
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "reports")
    args = ap.parse_args()
    robot = _Robot(tuple(f"j{i}" for i in range(N_DOF)), np.tile([-2.5, 2.5], (N_DOF, 1)))
    perm = np.arange(N_DOF)
    perm[1:27] = perm[1:27].reshape(-1, 2)[:, ::-1].reshape(-1)
    rules = _Rules(perm, np.ones(N_DOF), np.array([1, 0]))
    rows = []
    for t in (500, 1500, 5000):
        m, foot, h = synthetic_clip(t)
        run_once(m, foot, h, robot, rules)  # warm-up (filter design cache, imports)
        runs = [run_once(m, foot, h, robot, rules) for _ in range(args.repeats)]
        med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
        rows.append({"frames": t, "median_s": med, "frames_per_s": {k: t / v for k, v in med.items() if v > 0}})
    report = {
        "benchmark": "post-processing (postprocess + contacts + loops + mirror + GBC export), 29 DOF, 50 fps",
        "repeats": args.repeats, "machine": platform.platform(), "python": platform.python_version(),
        "note": "measured on a shared, busy machine (2 cores, several concurrent jobs); re-run quietly for final",
        "clips": rows,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_post.json").write_text(json.dumps(report, indent=2) + "\n")
    stages = list(rows[0]["median_s"])
    lines = ["# Post-processing throughput", "", report["benchmark"] + ".", "",
             f"Median of {args.repeats} runs per clip; {report['note']}. Machine: `{report['machine']}`.", "",
             "| frames | " + " | ".join(f"{s} [frames/s]" for s in stages) + " |",
             "|---:|" + "---:|" * len(stages)]
    for r in rows:
        lines.append(f"| {r['frames']} | " + " | ".join(f"{r['frames_per_s'][s]:,.0f}" for s in stages) + " |")
    (args.out / "bench_post.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
