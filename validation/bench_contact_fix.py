"""Benchmark of the contact-fix stage (gbc_mj.retarget.contact_fix) end to end on the built-in samples.

Each sample (generated at 120 Hz, loaded at the pipeline rate) is retargeted (IK, or the network when
models/g1/g1.pt exists), post-processed, then replayed and checked twice: as the pipeline does today, and with
``fix_contacts`` between ``postprocess`` and ``ground_and_label`` (the few lines of ``ClipProcessor.process``
copied here; gbc_mj/pipeline.py is not touched). Reports per clip: penetration, foot skating, torque, balance,
verdicts, keypoint-error change and the stage's µs/frame (median of 3 runs, one thread).

    python validation/bench_contact_fix.py [--clips walk,jog] [--roll]

Writes validation/reports/bench_contact_fix.{md,json}.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

REPORTS = Path(__file__).resolve().parent / "reports"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", default="", help="comma-separated sample names (default: all)")
    ap.add_argument("--roll", action="store_true", help="also run the allow_roll variant")
    args = ap.parse_args()
    os.environ.setdefault("MUJOCO_GL", "disable")
    import torch

    torch.set_num_threads(1)
    from gbc_mj.config import PipelineConfig
    from gbc_mj.io.amass import motion_from_arrays
    from gbc_mj.pipeline import ClipProcessor
    from gbc_mj.post.process import postprocess
    from gbc_mj.retarget.api import human_targets, keypoint_error_stats, keypoint_errors, retarget, shape_fit
    from gbc_mj.retarget.contact_fix import ContactFixConfig, fix_contacts
    from gbc_mj.human.skeleton import Skeleton, builtin_skeleton
    from gbc_mj.samples import sample_clips
    from gbc_mj.validate.report import evaluate_clip

    method = "network" if Path("models/g1/g1.pt").is_file() else "ik"
    cfg = PipelineConfig(method=method)
    cp = ClipProcessor("g1", cfg, out_dir=tempfile.mkdtemp())
    robot = cp.robot
    clips = sample_clips(120.0)
    names = [n for n in args.clips.split(",") if n] or list(clips)
    variants = {"fix": ContactFixConfig()}
    if args.roll:
        variants["fix_roll"] = ContactFixConfig(allow_roll=True)
    rows = []
    for name in names:
        human = motion_from_arrays(clips[name], source_path=f"{name}.npz", target_fps=cfg.fps)
        motion = retarget(robot, human, method=method, ckpt=cp.network)
        kp = keypoint_error_stats(motion.keypoint_error_m)
        motion = postprocess(motion, robot, cfg.post)
        targets = human_targets(robot, human, shape_fit(robot, Skeleton.from_motion(human, builtin_skeleton())))
        row = {"clip": name, "frames": motion.num_frames}
        for label, vcfg in [("baseline", None), *variants.items()]:
            m, us = motion, 0.0
            if vcfg is not None:
                times = []
                for _ in range(3):
                    t0 = time.perf_counter()
                    m = fix_contacts(robot, motion, human, vcfg)
                    times.append(time.perf_counter() - t0)
                us = float(np.median(times)) * 1e6 / motion.num_frames
            kp_after = keypoint_error_stats(keypoint_errors(robot, m.joint_pos, targets))
            mo, rr = cp.ground_and_label(m)
            rep = evaluate_clip(robot, mo, rr, cfg.checks, retarget_method=method, keypoint_error_cm=kp,
                                timings={})
            c = rep.checks
            row[label] = {
                "verdict": rep.verdict, "failed": [k for k, v in c.items() if not v.passed],
                "pen_max_m": c["penetration"].value, "pen_frac": c["penetration"].details["flagged_fraction"],
                "skate_frac": c["foot_skating"].value, "skate_mean_mps": c["foot_skating"].details["mean_speed_mps"],
                "skate_p95_mps": c["foot_skating"].details["p95_speed_mps"],
                "torque_ratio": c["torque"].value, "torque_passed": c["torque"].passed,
                "cop_outside_frac": c["torque"].details.get("cop_outside_fraction", float("nan")),
                "balance": c["balance"].value, "balance_passed": c["balance"].passed,
                "kp_mean_cm": kp_after["mean"], "kp_max_cm": kp_after["max"], "us_per_frame": us,
                "meta": m.meta.get("contact_fix"),
            }
        rows.append(row)
        print(name, {k: (v["verdict"], round(v["pen_max_m"], 4), round(v["skate_frac"], 3), round(v["torque_ratio"], 2),
                         round(v["us_per_frame"], 1)) for k, v in row.items() if isinstance(v, dict)}, flush=True)
    labels = ["baseline", *variants]
    summary = {}
    for lab in labels:
        vals = [r[lab] for r in rows]
        summary[lab] = {
            "accepted": sum(v["verdict"] == "accepted" for v in vals), "clips": len(vals),
            "penetration_pass": sum("penetration" not in v["failed"] for v in vals),
            "skating_pass": sum("foot_skating" not in v["failed"] for v in vals),
            "torque_pass": sum(v["torque_passed"] for v in vals),
            "median_us_per_frame": float(np.median([v["us_per_frame"] for v in vals])),
            "frames_per_s_stage": (1e6 / float(np.median([v["us_per_frame"] for v in vals]))
                                   if lab != "baseline" else None),
        }
    out = {"machine": platform.platform(), "note": "busy shared 2-core machine; one thread", "method": method,
           "fps": cfg.fps, "summary": summary, "clips": rows}
    REPORTS.mkdir(parents=True, exist_ok=True)
    (REPORTS / "bench_contact_fix.json").write_text(json.dumps(out, indent=1, default=float) + "\n")
    md = ["# bench_contact_fix", "", f"Retarget method `{method}`, {cfg.fps:g} Hz output, built-in samples "
          "(120 Hz sources). Measured on a busy shared 2-core machine, one torch thread.", "",
          "| variant | accepted | penetration pass | skating pass | torque pass | median µs/frame |",
          "|---|---|---|---|---|---|"]
    for lab, s in summary.items():
        md.append(f"| {lab} | {s['accepted']}/{s['clips']} | {s['penetration_pass']} | {s['skating_pass']} | "
                  f"{s['torque_pass']} | {s['median_us_per_frame']:.0f} |")
    md += ["", "| clip | variant | verdict | pen max [cm] / frac | skate frac / mean / p95 [m/s] | torque | CoP out "
           "| balance | kp mean/max [cm] | µs/frame | failed |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        for lab in labels:
            v = r[lab]
            md.append(f"| {r['clip']} | {lab} | {v['verdict']} | {100 * v['pen_max_m']:.2f} / {v['pen_frac']:.3f} | "
                      f"{v['skate_frac']:.3f} / {v['skate_mean_mps']:.3f} / {v['skate_p95_mps']:.3f} | "
                      f"{v['torque_ratio']:.2f} | {v['cop_outside_frac']:.3f} | {v['balance']:.3f} | "
                      f"{v['kp_mean_cm']:.2f} / {v['kp_max_cm']:.2f} | {v['us_per_frame']:.0f} | "
                      f"{', '.join(v['failed'])} |")
    (REPORTS / "bench_contact_fix.md").write_text("\n".join(md) + "\n")


if __name__ == "__main__":
    main()
