"""Retargeting benchmark: network vs IK reference vs GMR-style per-frame mink IK, on the same held-out frames.

Usage:
    python validation/bench_retarget.py [--robot g1] [--ckpt CKPT] [--shared ../shared] [--mink-frames N]

Held-out clips: procedural variants generated with a seed and specs the shipped checkpoints never saw
(``varied_specs(6, seed=99)``, clip seed 7; training uses ``DEFAULT_SPECS`` + ``varied_specs(26, seed=1)``), and the
CMU BVH clips in ``<shared>/motions/cmu_bvh`` when present. Speed: the shipped method (the network, then one
Gauss-Newton step, ``gbc_mj.retarget.polish``) on ONE core (``torch.set_num_threads(1)``, ``predict``'s own batches
(2048 frames) under ``inference_mode``, median of 5 runs), the network alone (and ``torch.jit.trace`` in batches of
8192 for comparison), our batched IK, and two per-frame mink IKs on the
same frames (``baselines``): GMR's own configuration (the issue's "in the style of GMR" baseline)
and our lean position-only setup.
Accuracy: keypoint error (cm, root-relative, column 0 excluded) per clip and pooled.
Writes ``validation/reports/bench_retarget.{md,json}``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import torch
from baselines import gmr_ik_per_frame, gmr_targets, mink_ik_per_frame

from gbc_mj.human.skeleton import Skeleton, builtin_skeleton
from gbc_mj.load.amass import motion_from_arrays
from gbc_mj.load.motion import load_motion
from gbc_mj.retarget.api import (
    default_checkpoint,
    human_targets,
    keypoint_error_stats,
    keypoint_errors,
    load_network,
    retarget,
    shape_fit,
)
from gbc_mj.retarget.network import flops_per_frame, predict
from gbc_mj.retarget.polish import PolishConfig, polish
from gbc_mj.robot.compile import compile_robot
from gbc_mj.robot.registry import get_robot
from gbc_mj.samples import sample_clips, varied_specs

os.environ.setdefault("MUJOCO_GL", "disable")
REPO = Path(__file__).resolve().parents[1]


def held_out_clips(shared: Path | None) -> list:
    clips = [motion_from_arrays(a, source_path=f"procedural/{n}_poses.npz", target_fps=50.0)
             for n, a in sample_clips(seed=7, specs=varied_specs(6, seed=99)).items()]
    if shared is not None and (shared / "motions" / "cmu_bvh").is_dir():
        clips += [load_motion(p, target_fps=50.0) for p in sorted((shared / "motions" / "cmu_bvh").glob("*.bvh"))]
    return clips


def _median_time(fn, reps: int = 5) -> float:
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def _verdicts(res: dict, rows: list[dict]) -> list[str]:
    sp, kp = res["speed_frames_per_s"], res["keypoint_error_cm"]
    best = sp["network_1core"]  # the shipped method: network + Gauss-Newton step
    cmu = [r for r in rows if r["clip"].endswith(".bvh")]
    items = [
        ("network (+ Gauss-Newton step) ≥ 20,000 frames/s on one core", best >= 20000, f"{best:,.0f}"),
        ("network ≥ 100× the per-frame IK in GMR's configuration", res["speed_ratios"]["network_over_gmr"] >= 100,
         f"{res['speed_ratios']['network_over_gmr']:.0f}× (GMR configuration {sp['gmr_per_frame']:,.0f} frames/s; "
         f"against our lean mink setup, {sp['mink_per_frame']:,.0f} frames/s, "
         f"{res['speed_ratios']['network_over_mink']:.0f}×)"),
        ("network mean error ≤ 3 cm on held-out clips (pooled)", kp["network"]["mean"] <= 3.0,
         f"{kp['network']['mean']:.2f} cm"),
        *((f"network mean error ≤ 3 cm on {r['clip']}", r["network"]["mean"] <= 3.0,
           f"{r['network']['mean']:.2f} cm (IK {r['ik']['mean']:.2f})") for r in cmu),
        ("network mean ≤ 1.2× the IK reference's", res["network_over_ik_mean_error"] <= 1.2,
         f"{res['network_over_ik_mean_error']:.2f}×"),
        ("exported actions never outside the limits", res["limit_violations"]["network"] == 0
         and res["limit_violations"]["ik"] == 0, f"{res['limit_violations']}"),
    ]
    return [f"- {'PASS' if ok else 'FAIL'}: {name}: {val}" for name, ok, val in items]


def _speed(robot, net, clips: list) -> tuple[int, float, float, float]:
    """Network speed on one core, bare, with the Gauss-Newton polish (the shipped method) and traced:
    (held-out frames, polished frames/s, bare frames/s, traced frames/s)."""
    torch.set_num_threads(1)
    poses = np.concatenate([c.pose_body_aa.reshape(-1, 63) for c in clips])
    targets = np.concatenate([human_targets(robot, c, shape_fit(robot, Skeleton.from_motion(c, builtin_skeleton())))
                              for c in clips])
    reps = max(1, 65536 // len(poses))
    big = np.tile(poses, (reps, 1))
    big_tgt = np.tile(targets, (reps, 1, 1))
    predict(net, big[:8192])
    polish(robot, predict(net, big[:8192]), big_tgt[:8192])
    t_net = _median_time(lambda: predict(net, big))
    bare_fps = len(big) / t_net
    # targets are computed outside the timing, as for every IK below
    t_ship = _median_time(lambda: polish(robot, predict(net, big), big_tgt))
    net_fps = len(big) / t_ship
    x = torch.as_tensor(big[:8192], dtype=torch.float32)
    with torch.inference_mode():
        traced = torch.jit.freeze(torch.jit.trace(net.eval(), x))
        traced(x)
        xs = torch.as_tensor(big, dtype=torch.float32)

        def run_traced() -> None:
            for s in range(0, len(xs), 8192):
                traced(xs[s:s + 8192])

        t_jit = _median_time(run_traced)
    jit_fps = len(big) / t_jit
    return len(poses), net_fps, bare_fps, jit_fps


def _per_clip(robot, net, meta: dict, clips: list, frame_limit: int) -> tuple[list, dict, dict, dict]:
    """Accuracy of every method and the IK speeds, per clip: (rows, pooled keypoint errors, times, joint-limit
    violations); mink and GMR run on the first ``frame_limit`` frames of each clip (0 = all)."""
    lim = np.asarray(robot.joint_limits)
    rows = []
    pooled: dict[str, list[np.ndarray]] = {"network": [], "network, bare": [], "ik": [], "network+ik": [],
                                           "mink": [], "gmr": []}
    ik_time = ik_frames = mink_time = mink_frames = gmr_time = gmr_steps = 0.0
    violations = {"network": 0, "ik": 0, "network_raw": 0}
    for c in clips:
        name = Path(c.source_path).name
        r_net = retarget(robot, c, method="network", ckpt=(net, meta))
        r_bare = retarget(robot, c, method="network", ckpt=(net, meta), polish_cfg=PolishConfig(steps=0))
        t = time.perf_counter()
        r_ik = retarget(robot, c, method="ik")
        ik_time += time.perf_counter() - t
        ik_frames += c.num_frames
        r_ref = retarget(robot, c, method="network", ckpt=(net, meta), refine=True)
        for key, rm in (("network", r_net), ("ik", r_ik)):
            violations[key] += int(((rm.joint_pos < lim[:, 0]) | (rm.joint_pos > lim[:, 1])).sum())
        violations["network_raw"] += int(((r_net.joint_pos_raw < lim[:, 0]) | (r_net.joint_pos_raw > lim[:, 1])).sum())
        # mink on the first frames of the same clip
        sk = Skeleton.from_motion(c, builtin_skeleton())
        fit = shape_fit(robot, sk)
        tgt = human_targets(robot, c, fit)
        nm = min(frame_limit, c.num_frames) if frame_limit > 0 else c.num_frames
        t = time.perf_counter()
        q_mink = mink_ik_per_frame(robot, tgt[:nm], q_init=np.asarray(robot.default_joint_pos))
        mink_time += time.perf_counter() - t
        mink_frames += nm
        e_mink = keypoint_errors(robot, np.clip(q_mink, lim[:, 0], lim[:, 1]), tgt[:nm])
        # GMR's own configuration on the same frames (orientation targets built outside the timing)
        g_pos, g_quat = gmr_targets(robot, c.pose_body_aa[:nm], fit)
        g_stats: dict = {}
        t = time.perf_counter()
        q_gmr = gmr_ik_per_frame(robot, g_pos, g_quat, q_init=np.asarray(robot.default_joint_pos), stats=g_stats)
        gmr_time += time.perf_counter() - t
        gmr_steps += g_stats["steps"]
        e_gmr = keypoint_errors(robot, np.clip(q_gmr, lim[:, 0], lim[:, 1]), tgt[:nm])
        pooled["network"].append(r_net.keypoint_error_m[:, 1:])
        pooled["network, bare"].append(r_bare.keypoint_error_m[:, 1:])
        pooled["ik"].append(r_ik.keypoint_error_m[:, 1:])
        pooled["network+ik"].append(r_ref.keypoint_error_m[:, 1:])
        pooled["mink"].append(e_mink[:, 1:])
        pooled["gmr"].append(e_gmr[:, 1:])
        rows.append({"clip": name, "frames": c.num_frames,
                     "network": keypoint_error_stats(r_net.keypoint_error_m),
                     "network, bare": keypoint_error_stats(r_bare.keypoint_error_m),
                     "ik": keypoint_error_stats(r_ik.keypoint_error_m),
                     "network+ik": keypoint_error_stats(r_ref.keypoint_error_m),
                     "mink": keypoint_error_stats(e_mink), "gmr": keypoint_error_stats(e_gmr)})
    times = {"ik_time": ik_time, "ik_frames": ik_frames, "mink_time": mink_time, "mink_frames": mink_frames,
             "gmr_time": gmr_time, "gmr_steps": gmr_steps}
    return rows, pooled, times, violations


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robot", default="g1")
    ap.add_argument("--ckpt", default=None, help="checkpoint (default: the robot's shipped one)")
    ap.add_argument("--shared", default=str(REPO.parent / "shared"))
    ap.add_argument("--mink-frames", type=int, default=0, help="frames per clip for mink (0 = all, the same frames)")
    ap.add_argument("--out", default=str(REPO / "validation" / "reports" / "bench_retarget"))
    args = ap.parse_args()

    robot = compile_robot(get_robot(args.robot))
    ckpt = Path(args.ckpt) if args.ckpt else default_checkpoint(robot)
    net, meta = load_network(robot, ckpt)
    shared = Path(args.shared) if Path(args.shared).is_dir() else None
    clips = held_out_clips(shared)

    n_frames, net_fps, bare_fps, jit_fps = _speed(robot, net, clips)
    rows, pooled, times, violations = _per_clip(robot, net, meta, clips, args.mink_frames)
    stats = {k: keypoint_error_stats(np.concatenate([v.reshape(-1) for v in vs])[:, None], skip_root=False)
             for k, vs in pooled.items()}
    ik_fps = times["ik_frames"] / times["ik_time"]
    mink_fps = times["mink_frames"] / times["mink_time"]
    gmr_fps = times["mink_frames"] / times["gmr_time"]
    best_net = net_fps
    res = {
        "robot": robot.name, "checkpoint": str(ckpt.relative_to(REPO) if ckpt.is_relative_to(REPO) else ckpt),
        "machine": f"{platform.machine()} {os.cpu_count()} cores (busy shared machine unless re-run quietly)",
        "torch": torch.__version__, "net_config": meta.get("net_config"),
        "net_mflop_per_frame": flops_per_frame(net.cfg, robot.num_dofs) / 1e6,
        "frames": int(n_frames), "clips": [r["clip"] for r in rows],
        "polish": dataclasses.asdict(PolishConfig()),
        "speed_frames_per_s": {"network_1core": net_fps, "network_bare_1core": bare_fps,
                               "network_bare_1core_jit_trace": jit_fps, "ik_batched": ik_fps,
                               "mink_per_frame": mink_fps, "gmr_per_frame": gmr_fps},
        "gmr_solve_ik_calls_per_frame": times["gmr_steps"] / times["mink_frames"],
        "speed_ratios": {"network_over_gmr": best_net / gmr_fps, "network_over_mink": best_net / mink_fps,
                         "network_over_ik": best_net / ik_fps, "bare_network_over_gmr": bare_fps / gmr_fps},
        "keypoint_error_cm": stats,
        "network_over_ik_mean_error": stats["network"]["mean"] / stats["ik"]["mean"],
        "bare_network_over_ik_mean_error": stats["network, bare"]["mean"] / stats["ik"]["mean"],
        "limit_violations": violations,
        "per_clip": rows,
        "targets": {"network_fps_1core": 20000, "network_over_per_frame_ik": 100, "network_mean_cm": 3.0,
                    "network_over_ik_error": 1.2, "violations": 0},
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(res, indent=2))

    def f(s: dict) -> str:
        return f"{s['mean']:.2f} / {s['median']:.2f} / {s['p95']:.2f} / {s['max']:.2f}"

    lines = [
        f"# Retargeting benchmark ({robot.name})", "",
        f"Measured by `python validation/bench_retarget.py --robot {robot.name}` on {res['machine']}; "
        "figures from a busy machine are indicative, ratios are from one run.", "",
        f"Held-out frames: {n_frames} in {len(rows)} clips (procedural variants never used in training, plus "
        "CMU BVH when present). Checkpoint: "
        f"`{res['checkpoint']}`, {res['net_mflop_per_frame']:.2f} MFLOP/frame.", "",
        "## Speed (frames/s)", "",
        "| method | frames/s |", "|---|---|",
        f"| **network + one Gauss-Newton step (the shipped method), 1 core** | **{net_fps:,.0f}** |",
        f"| network alone, 1 core | {bare_fps:,.0f} |",
        f"| network alone, 1 core, torch.jit.trace | {jit_fps:,.0f} |",
        f"| IK reference (batched LM, warm-started segments) | {ik_fps:,.0f} |",
        f"| per-frame mink IK, GMR's configuration (two tables, position + orientation tasks, damping 0.5, "
        f"dt = model time step, 3π rad/s; {res['gmr_solve_ik_calls_per_frame']:.1f} solve_ik calls/frame) "
        f"| {gmr_fps:,.0f} |",
        f"| per-frame mink IK, our lean setup (position tasks only, damping 1e-3, ≤ 10 steps/frame until the error "
        f"improves < 1 mm) | {mink_fps:,.0f} |", "",
        "The shipped method is the network followed by one damped Gauss-Newton step on the keypoint error "
        "(`gbc_mj.retarget.polish`: MuJoCo kinematics, analytic Jacobian, blockwise Cholesky, projected into the "
        "limits); its frames/s include both. Human keypoint targets are computed outside every timing.", "",
        f"Network / GMR configuration = **{res['speed_ratios']['network_over_gmr']:.0f}×** (network alone "
        f"{res['speed_ratios']['bare_network_over_gmr']:.0f}×); network / lean mink = "
        f"{res['speed_ratios']['network_over_mink']:.0f}×; network / IK reference = "
        f"{res['speed_ratios']['network_over_ik']:.0f}× (targets: ≥ 100× per-frame IK, ≥ 20,000 frames/s). "
        "GMR itself publishes 35-70 frames/s on desktop CPUs, the figure the issue quotes; our lean setup converges "
        "in fewer, larger steps and runs faster than GMR's configuration, so both are reported.", "",
        "The GMR configuration tracks orientation targets too (human joint orientations with offsets fitted at the "
        "rest pose), which trade position accuracy. On CMU BVH its position error is large: the orientation targets "
        "come from the BVH joint rotations, which GMR aligns with offsets hand-tuned per source format and robot; "
        "ours are fitted once at the rest pose. It is a speed baseline; the accuracy oracle is the IK reference.", "",
        "## Keypoint error (cm: mean / median / p95 / max), root-relative", "",
        "| method | pooled |", "|---|---|",
        *(f"| {k} | {f(v)} |" for k, v in stats.items()), "",
        f"Network mean / IK mean = {res['network_over_ik_mean_error']:.2f} (target ≤ 1.2, and network mean ≤ 3 cm); "
        f"the network alone, without the Gauss-Newton step: {res['bare_network_over_ik_mean_error']:.2f}.",
        f"Joint-limit violations in exported actions: network {violations['network']}, raw network output "
        f"{violations['network_raw']}, IK {violations['ik']}.", "",
        "## Targets", "",
        *_verdicts(res, rows), "",
        "| clip | frames | network | network, bare | IK | network+IK | lean mink | GMR configuration |",
        "|---|---|---|---|---|---|---|---|",
        *(f"| {r['clip']} | {r['frames']} | {f(r['network'])} | {f(r['network, bare'])} | {f(r['ik'])} | "
          f"{f(r['network+ik'])} | "
          f"{f(r['mink'])} | {f(r['gmr'])} |" for r in rows), "",
    ]
    out.with_suffix(".md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
