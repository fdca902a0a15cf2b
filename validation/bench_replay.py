"""Benchmark: replay + all feasibility checks, µs per frame, vs bare MuJoCo loops on the same frames.

The target (the brief, issue 18) is replay + all checks <= 2 x the "physics floor": mj_kinematics + mj_collision
+ the inverse dynamics the torque check needs (mj_comPos, mj_comVel, mj_rne); the kinematics + collision loop
alone is reported too.

Same frames for both (the replayed, grounded states), on the built-in robot (default g1), with 1 and 2 threads
(threads across clips; one MjData per thread). Medians over repeats. Writes validation/reports/bench_replay.{md,json}.

    python validation/bench_replay.py [--robot g1] [--clips 4] [--frames 2500] [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from gbc_mj.sim.dynamics import qacc_from_qvel, qvel_from_qpos
from gbc_mj.sim.replay import replay_model

os.environ.setdefault("MUJOCO_GL", "disable")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from gbc_mj.robot.compile import compile_robot  # noqa: E402
from gbc_mj.robot.registry import get_robot  # noqa: E402
from gbc_mj.sim.replay import ReplayConfig, replay  # noqa: E402
from gbc_mj.types import RobotMotion  # noqa: E402
from gbc_mj.validate.checks import CheckConfig  # noqa: E402
from gbc_mj.validate.report import evaluate_clip  # noqa: E402

REPORTS = Path(__file__).resolve().parent / "reports"


def make_clip(robot, frames: int, seed: int, dt: float = 0.02) -> RobotMotion:
    """A walk-in-place-like clip: alternating leg lifts and arm swing (varied contacts), root 2 cm too high."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) * dt
    names = list(robot.dof_names)
    jp = np.tile(robot.default_joint_pos, (frames, 1))
    hz = 0.8 + 0.2 * rng.random()
    for side, phase in (("left", 0.0), ("right", np.pi)):
        lift = np.clip(np.sin(2 * np.pi * hz * t + phase), 0, None)
        for j, a in ((f"{side}_hip_pitch_joint", -0.5), (f"{side}_knee_joint", 0.9),
                     (f"{side}_ankle_pitch_joint", -0.4)):
            if j in names:
                jp[:, names.index(j)] += a * lift
        j = f"{side}_shoulder_pitch_joint"
        if j in names:
            jp[:, names.index(j)] += 0.4 * np.sin(2 * np.pi * hz * t + phase + np.pi)
    jp = np.clip(jp, robot.joint_limits[:, 0], robot.joint_limits[:, 1])
    pos = np.tile(robot.default_qpos[:3], (frames, 1))
    pos[:, 2] += 0.02  # floats 2 cm: simulator grounding removes it
    return RobotMotion(robot=robot.name, dof_names=robot.dof_names, dt=dt, joint_pos=jp, joint_pos_raw=jp,
                       root_pos_w=pos, root_quat_w=np.tile(robot.default_qpos[3:7], (frames, 1)),
                       human_pose_aa=np.zeros((frames, 66)), foot_names=robot.foot_names, title=f"bench{seed}")


def bare_loop(model: mujoco.MjModel, qpos: np.ndarray) -> None:
    d = mujoco.MjData(model)
    q, kin, col = d.qpos, mujoco.mj_kinematics, mujoco.mj_collision
    for t in range(qpos.shape[0]):
        q[:] = qpos[t]
        kin(model, d)
        col(model, d)


def physics_loop(model: mujoco.MjModel, qpos: np.ndarray, qvel: np.ndarray, qacc: np.ndarray) -> None:
    """The MuJoCo calls a replay with dynamics makes per frame, with nothing copied out: the physics floor."""
    d = mujoco.MjData(model)
    q, v, a, res = d.qpos, d.qvel, d.qacc, np.zeros(model.nv)
    kin, col, cp, cv, rne = mujoco.mj_kinematics, mujoco.mj_collision, mujoco.mj_comPos, mujoco.mj_comVel, mujoco.mj_rne
    for t in range(qpos.shape[0]):
        q[:] = qpos[t]
        v[:] = qvel[t]
        a[:] = qacc[t]
        kin(model, d)
        col(model, d)
        cp(model, d)
        cv(model, d)
        rne(model, d, 1, res)


def full(robot, motion, cfg):
    return evaluate_clip(robot, motion, replay(robot, motion, ReplayConfig()), cfg)


def run_threads(fn, items, threads):
    if threads == 1:
        return [fn(x) for x in items]
    with ThreadPoolExecutor(max_workers=threads) as pool:
        return list(pool.map(fn, items))


def measure(stages: dict, repeats: int) -> dict[str, float]:
    """Median wall time [s] of each stage; the stages run interleaved in every repeat (noisy shared machine)."""
    times: dict[str, list[float]] = {k: [] for k in stages}
    for _ in range(repeats):
        for k, fn in stages.items():
            t0 = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t0)
    return {k: statistics.median(v) for k, v in times.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robot", default="g1")
    ap.add_argument("--clips", type=int, default=4)
    ap.add_argument("--frames", type=int, default=2500)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    robot = compile_robot(get_robot(args.robot))
    cfg = CheckConfig()
    clips = [make_clip(robot, args.frames, s) for s in range(args.clips)]
    finals = [replay(robot, m).qpos for m in clips]
    n = sum(q.shape[0] for q in finals)

    margin_model = replay_model(robot, ReplayConfig().geom_margin_m
                                + ReplayConfig().ground_search_m)
    derivs = [(q, qvel_from_qpos(robot.model, q, clips[0].dt)) for q in finals]
    derivs = [(q, v, qacc_from_qvel(v, clips[0].dt)) for q, v in derivs]
    reps = [replay(robot, m) for m in clips]
    full(robot, clips[0], cfg)  # warm-up (imports, caches)
    rows = {}
    for threads in (1, 2):
        med = measure({
            "bare": lambda th=threads: run_threads(lambda q: bare_loop(margin_model, q), finals, th),
            "physics": lambda th=threads: run_threads(lambda x: physics_loop(margin_model, *x), derivs, th),
            "replay": lambda th=threads: run_threads(lambda m: replay(robot, m), clips, th),
            "checks": lambda th=threads: run_threads(lambda mr: evaluate_clip(robot, mr[0], mr[1], cfg),
                                                     list(zip(clips, reps, strict=True)), th),
            "total": lambda th=threads: run_threads(lambda m: full(robot, m, cfg), clips, th),
        }, args.repeats)
        us = {k: v / n * 1e6 for k, v in med.items()}
        rows[threads] = {"bare_us_per_frame": us["bare"], "physics_us_per_frame": us["physics"],
                         "replay_us_per_frame": us["replay"], "checks_us_per_frame": us["checks"],
                         "replay_and_checks_us_per_frame": us["total"], "ratio_physics": us["physics"] / us["bare"],
                         "ratio_replay": us["replay"] / us["bare"],
                         "ratio_replay_and_checks_vs_bare": us["total"] / us["bare"],
                         # the target's denominator (the brief, issue 18): the loop with the inverse dynamics
                         "ratio_replay_and_checks": us["total"] / us["physics"]}
    verdicts = [full(robot, m, cfg).verdict for m in clips]
    doc = {"robot": args.robot, "clips": args.clips, "frames_per_clip": args.frames, "repeats": args.repeats,
           "frames_total": n, "threads": rows, "target_ratio": 2.0, "verdicts": verdicts,
           "machine": {"python": sys.version.split()[0], "mujoco": mujoco.__version__, "platform": platform.platform(),
                       "cpus": os.cpu_count()},
           "note": "medians of repeats in one run; the bare loop runs on the same (grounded) frames"}
    REPORTS.mkdir(parents=True, exist_ok=True)
    (REPORTS / "bench_replay.json").write_text(json.dumps(doc, indent=2) + "\n")
    met = {th: r["ratio_replay_and_checks"] <= 2.0 for th, r in rows.items()}
    doc["target_met"] = met
    ratios = ", ".join(f"{th} thread(s): {r['ratio_replay_and_checks']:.2f}" for th, r in rows.items())
    lines = [f"# bench_replay ({args.robot}, {args.clips} clips x {args.frames} frames, median of {args.repeats})", "",
             "| threads | bare kin+collision | physics floor (+comPos, comVel, RNE) | replay | checks | "
             "replay + all checks | ratio physics / bare | ratio replay / bare | ratio replay+checks / bare | "
             "**ratio replay+checks / physics floor** |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for th, r in rows.items():
        lines.append(f"| {th} | {r['bare_us_per_frame']:.2f} | {r['physics_us_per_frame']:.2f} | "
                     f"{r['replay_us_per_frame']:.2f} | {r['checks_us_per_frame']:.2f} | "
                     f"{r['replay_and_checks_us_per_frame']:.2f} | {r['ratio_physics']:.2f} | "
                     f"{r['ratio_replay']:.2f} | {r['ratio_replay_and_checks_vs_bare']:.2f} | "
                     f"**{r['ratio_replay_and_checks']:.2f}** |")
    lines += ["", "All figures µs per frame (wall time / frames; with 2 threads the clips run in parallel).",
              "Target (the brief, issue 18): replay + all checks <= 2 x the physics floor (a bare loop with the "
              f"inverse dynamics the torque check needs): {'met' if all(met.values()) else 'NOT met'} "
              f"({ratios}).",
              f"Verdicts of the bench clips: {verdicts}.", f"Machine: {doc['machine']} (shared, busy: medians of "
              "interleaved repeats).", "",
              "bare = q[:] = qpos[t]; mj_kinematics; mj_collision (floor margin of the replay). physics floor = the "
              "same plus qvel/qacc writes, mj_comPos, mj_comVel, mj_rne (the inverse dynamics every frame needs; "
              "nothing copied out). replay = simulator grounding + that loop with byte copies of body poses and "
              "contacts + bulk geometry. checks = evaluate_clip on a finished replay: the "
              "exact contact-wrench computation (gbc_mj.sim.wrench) behind torque and balance, all contract checks "
              "(+ body_speed, replay_consistency). replay + all checks = "
              "replay then evaluate_clip."]
    (REPORTS / "bench_replay.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
