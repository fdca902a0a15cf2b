"""Torch FK benchmark (issue 2): throughput at batch 4096 on the CPU, and accuracy against mj_kinematics.

    python validation/bench_fk.py [--robots g1 h1] [--repeats 7]

Writes validation/reports/bench_fk.{md,json}.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import mujoco
import numpy as np
import torch

from gbc_mj.retarget.torch_fk import TorchFK
from gbc_mj.robot.compile import compile_robot
from gbc_mj.robot.registry import get_robot

REPORTS = Path(__file__).resolve().parent / "reports"
BATCH = 4096


def max_error_vs_mujoco(robot, n: int = 1000, seed: int = 0) -> float:
    """Max body-position error [m] of the float64 torch FK vs mj_kinematics over n random configurations."""
    rng = np.random.default_rng(seed)
    lim = np.asarray(robot.joint_limits)
    q = rng.uniform(lim[:, 0], lim[:, 1], size=(n, lim.shape[0]))
    root_pos = rng.normal(size=(n, 3))
    root_quat = rng.normal(size=(n, 4))
    root_quat /= np.linalg.norm(root_quat, axis=1, keepdims=True)
    fk = TorchFK(robot, dtype=torch.float64)
    with torch.inference_mode():
        pos, _ = fk.forward(torch.as_tensor(q), torch.as_tensor(root_pos), torch.as_tensor(root_quat))
    pos = pos.numpy()
    data = mujoco.MjData(robot.model)
    qpos = robot.qpos_from(root_pos, root_quat, q)
    err = 0.0
    for i in range(n):
        data.qpos[:] = qpos[i]
        mujoco.mj_kinematics(robot.model, data)
        err = max(err, float(np.abs(data.xpos - pos[i]).max()))
    return err


def throughput(robot, dtype: torch.dtype, threads: int, repeats: int, grad: bool) -> float:
    torch.set_num_threads(threads)
    fk = TorchFK(robot, dtype=dtype)
    lim = torch.as_tensor(np.asarray(robot.joint_limits), dtype=dtype)
    q = lim[:, 0] + (lim[:, 1] - lim[:, 0]) * torch.rand(BATCH, lim.shape[0], dtype=dtype)
    times = []
    for k in range(repeats + 1):
        qq = q.clone().requires_grad_(grad)
        t = time.perf_counter()
        if grad:
            kp = fk.keypoints(qq)
            kp.square().sum().backward()
        else:
            with torch.inference_mode():
                fk.forward(qq)
        if k:
            times.append(time.perf_counter() - t)
    return BATCH / statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", nargs="+", default=["g1", "h1"])
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    rows = []
    for name in args.robots:
        robot = compile_robot(get_robot(name))
        row = {"robot": name, "dofs": len(robot.dof_names), "bodies": int(robot.model.nbody),
               "max_err_m_vs_mj_kinematics": max_error_vs_mujoco(robot)}
        for threads in (1, 2):
            for dtype, tag in ((torch.float32, "f32"), (torch.float64, "f64")):
                row[f"fwd_{tag}_{threads}t_fps"] = throughput(robot, dtype, threads, args.repeats, grad=False)
            row[f"fwd_bwd_f32_{threads}t_fps"] = throughput(robot, torch.float32, threads, args.repeats, grad=True)
        rows.append(row)
    REPORTS.mkdir(parents=True, exist_ok=True)
    (REPORTS / "bench_fk.json").write_text(json.dumps({"batch": BATCH, "platform": platform.platform(),
                                                       "torch": torch.__version__, "rows": rows}, indent=2) + "\n")
    lines = ["# Torch FK: throughput (batch 4096, CPU) and accuracy vs mj_kinematics", "",
             f"{platform.platform()}, torch {torch.__version__}, median of {args.repeats} runs.", "",
             "| robot | dofs | max err vs mj_kinematics [m] (1000 random configs, f64) | fwd f32 1 thread [frames/s] | "
             "fwd f32 2 threads | fwd f64 1 thread | fwd+bwd f32 1 thread | fwd+bwd f32 2 threads |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['robot']} | {r['dofs']} | {r['max_err_m_vs_mj_kinematics']:.1e} | "
                     f"{r['fwd_f32_1t_fps']:,.0f} | {r['fwd_f32_2t_fps']:,.0f} | {r['fwd_f64_1t_fps']:,.0f} | "
                     f"{r['fwd_bwd_f32_1t_fps']:,.0f} | {r['fwd_bwd_f32_2t_fps']:,.0f} |")
    (REPORTS / "bench_fk.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
