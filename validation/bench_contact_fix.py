"""Benchmark of the contact-fix stage (gbc_mj.post.contact_fix) end to end on the built-in samples.

Each sample (generated at 120 Hz, loaded at the pipeline rate) goes through ``ClipProcessor.process`` replicated
twice: as the pipeline does today (retarget with the PoseTransformer network -> postprocess -> replay_and_label
-> evaluate_clip), and with ``fix_contacts`` between ``postprocess`` and ``replay_and_label``
(gbc_mj/pipeline.py is not touched). The network checkpoint: models/g1/g1.pt if present, else
/tmp/dwork/g1d.pt (or ``--ckpt``). Reports per clip: verdict, penetration, foot skating, torque (value, worst
joint, worst frame), balance, flight, keypoint-error change, the stage's µs/frame (median of 3 runs, one
thread) and the peak leg-joint acceleration before/after; plus the stage's µs/frame on long walks
(1500 and 3000 frames).

    python validation/bench_contact_fix.py [--clips walk,jog] [--ckpt PATH]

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
import torch

from gbc_mj.config import PipelineConfig
from gbc_mj.derivatives import finite_difference
from gbc_mj.human.skeleton import Skeleton, builtin_skeleton
from gbc_mj.load.amass import motion_from_arrays
from gbc_mj.pipeline import ClipProcessor
from gbc_mj.post.contact_fix import ContactFixConfig, fix_contacts, leg_chains
from gbc_mj.post.human_contacts import human_contacts
from gbc_mj.post.process import postprocess
from gbc_mj.retarget.api import human_targets, keypoint_error_stats, keypoint_errors, retarget, shape_fit
from gbc_mj.samples import SampleSpec, sample_clips
from gbc_mj.validate.report import evaluate_clip

REPORTS = Path(__file__).resolve().parent / "reports"
# "fix" = the defaults; "fix_noclear" shows the skating/torque trade-off of the swing clearance lift (a swing foot
# inside the 1 cm sim contact band counts as support in the torque check's wrench split, but also as skating)
VARIANTS: dict[str, dict | None] = {"baseline": None, "fix": {}, "fix_noclear": {"swing_clearance_m": 0.0}}


def _ckpt(arg: str) -> str:
    for c in (arg, "models/g1/g1.pt", "/tmp/dwork/g1d.pt"):
        if c and Path(c).is_file():
            return c
    raise SystemExit("no PoseTransformer checkpoint (models/g1/g1.pt, /tmp/dwork/g1d.pt); pass --ckpt")


def _time_fix(fix, robot, motion, human, reps: int = 3) -> float:
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fix(robot, motion, human)
        times.append(time.perf_counter() - t0)
    return float(np.median(times)) * 1e6 / motion.num_frames


def _variant_metrics(cp, cfg, m, *, kp, targets, legs, us) -> dict:
    """One variant's row: the verdict and check figures of ``m`` replayed, keypoint error against the human
    targets, the leg joints' largest acceleration and the fix's own time per frame ``us``."""
    robot = cp.robot
    kp_after = keypoint_error_stats(keypoint_errors(robot, m.joint_pos, targets))
    acc = finite_difference(finite_difference(m.joint_pos[:, legs], m.dt), m.dt)
    mo, rr = cp.replay_and_label(m)
    rep = evaluate_clip(robot, mo, rr, cfg.checks, retarget_method=cfg.method, keypoint_error_cm=kp,
                        timings={})
    c = rep.checks
    tq = c["torque"]
    return {
        "verdict": rep.verdict, "failed": [k for k, v in c.items() if not v.passed],
        "pen_max_m": c["penetration"].value, "pen_frac": c["penetration"].details["flagged_fraction"],
        "skate_frac": c["foot_skating"].value, "skate_passed": c["foot_skating"].passed,
        "torque_ratio": tq.value, "torque_passed": tq.passed,
        "torque_worst_joint": tq.details["worst_joint"],  # a joint name since issue 19
        "torque_worst_frame": tq.worst_frame,
        "cop_outside_frac": tq.details.get("cop_outside_fraction", float("nan")),
        "balance_s": c["balance"].value, "balance_passed": c["balance"].passed,
        "flight_s": c["flight"].value, "flight_passed": c["flight"].passed,
        "kp_mean_cm": kp_after["mean"], "kp_max_cm": kp_after["max"], "us_per_frame": us,
        "leg_acc_max_rad_s2": float(np.abs(acc).max()),
        "meta": m.meta.get("contact_fix"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", default="", help="comma-separated sample names (default: all)")
    ap.add_argument("--ckpt", default="", help="PoseTransformer checkpoint")
    args = ap.parse_args()
    os.environ.setdefault("MUJOCO_GL", "disable")
    torch.set_num_threads(1)

    ckpt = _ckpt(args.ckpt)
    cfg = PipelineConfig()
    cp = ClipProcessor("g1", cfg, ckpt=ckpt, out_dir=tempfile.mkdtemp())
    robot = cp.robot
    legs = np.concatenate([c.cols for c in leg_chains(robot)])
    clips = sample_clips(120.0)
    names = [n for n in args.clips.split(",") if n] or list(clips)

    def prepare(human, refine=cfg.refine):
        motion = retarget(robot, human, method=cfg.method, ckpt=cp.network, refine=refine)
        kp = keypoint_error_stats(motion.keypoint_error_m) if motion.keypoint_error_m is not None else None
        return postprocess(motion, robot, cfg.post), kp

    rows = []
    for name in names:
        human = motion_from_arrays(clips[name], source_path=f"{name}.npz", target_fps=cfg.fps)
        motion, kp = prepare(human)
        targets = human_targets(robot, human, shape_fit(robot, Skeleton.from_motion(human, builtin_skeleton())))
        row = {"clip": name, "frames": motion.num_frames}
        for label, variant in VARIANTS.items():
            m, us = motion, 0.0
            if label != "baseline":
                vcfg = ContactFixConfig(**variant)
                def fix(r, mo, h, vcfg=vcfg):  # the stage as the pipeline runs it: labels, then the fix
                    labels = human_contacts(h, float(mo.meta["scale"]), vcfg.contacts,
                                            flight_tol_mps2=vcfg.flight_tol_mps2) if vcfg.use_human else None
                    return fix_contacts(r, mo, labels, vcfg)

                us = _time_fix(fix, robot, motion, human)
                m = fix(robot, motion, human)
            row[label] = _variant_metrics(cp, cfg, m, kp=kp, targets=targets, legs=legs, us=us)
        rows.append(row)
        print(name, {k: (v["verdict"], round(v["torque_ratio"], 2), v["torque_worst_joint"], round(v["us_per_frame"]))
                     for k, v in row.items() if isinstance(v, dict)}, flush=True)
    long_runs = {}
    for secs in (30.0, 60.0):
        spec = SampleSpec("long", "walk", secs, speed=1.2, step_length=0.58, arm_swing=0.3)
        human = motion_from_arrays(sample_clips(cfg.fps, specs=(spec,))["long"], source_path="long.npz",
                                   target_fps=cfg.fps)
        motion, _ = prepare(human, refine=False)  # timing only: the stage's cost does not depend on the refine
        long_runs[str(motion.num_frames)] = _time_fix(fix_contacts, robot, motion, human)
    summary = {}
    for lab in VARIANTS:
        vals = [r[lab] for r in rows]
        summary[lab] = {
            "accepted": sum(v["verdict"] == "accepted" for v in vals), "clips": len(vals),
            "penetration_pass": sum("penetration" not in v["failed"] for v in vals),
            "skating_pass": sum(v["skate_passed"] for v in vals),
            "torque_pass": sum(v["torque_passed"] for v in vals),
            "flight_pass": sum(v["flight_passed"] for v in vals),
            "mean_torque_ratio": float(np.mean([v["torque_ratio"] for v in vals])),
            "median_us_per_frame": float(np.median([v["us_per_frame"] for v in vals])),
        }
    worse = [r["clip"] for r in rows if r["fix"]["torque_ratio"] > r["baseline"]["torque_ratio"] + 1e-9]  # defaults
    out = {"machine": platform.platform(), "note": "busy shared 2-core machine; one thread", "ckpt": ckpt,
           "fps": cfg.fps, "summary": summary, "torque_worse_clips": worse, "long_clip_us_per_frame": long_runs,
           "clips": rows}
    REPORTS.mkdir(parents=True, exist_ok=True)
    (REPORTS / "bench_contact_fix.json").write_text(json.dumps(out, indent=1, default=float) + "\n")
    md = ["# bench_contact_fix", "", f"Network `{ckpt}`, {cfg.fps:g} Hz output, built-in samples (120 Hz sources), "
          "`ClipProcessor.process` replicated with/without `fix_contacts` between `postprocess` and "
          "`replay_and_label`. Measured on a busy shared 2-core machine, one torch thread.", "",
          "| variant | accepted | penetration pass | skating pass | torque pass | flight pass | mean torque | "
          "median µs/frame |", "|---|---|---|---|---|---|---|---|"]
    for lab, s in summary.items():
        md.append(f"| {lab} | {s['accepted']}/{s['clips']} | {s['penetration_pass']} | {s['skating_pass']} | "
                  f"{s['torque_pass']} | {s['flight_pass']} | {s['mean_torque_ratio']:.2f} | "
                  f"{s['median_us_per_frame']:.0f} |")
    md += ["", "Long walks, stage µs/frame: " + ", ".join(f"{k} frames: {v:.0f}" for k, v in long_runs.items()),
           "", f"Clips whose torque ratio got worse with `fix`: {', '.join(worse) or 'none'}", "",
           "| clip | variant | verdict | pen max [cm] | skate frac | torque (worst joint @ frame) | CoP out | "
           "balance [s] | flight [s] | kp mean/max [cm] | leg acc max [rad/s²] | µs/frame | failed |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        for lab in VARIANTS:
            v = r[lab]
            md.append(f"| {r['clip']} | {lab} | {v['verdict']} | {100 * v['pen_max_m']:.2f} | {v['skate_frac']:.3f} | "
                      f"{v['torque_ratio']:.2f} ({v['torque_worst_joint'].replace('_joint', '')} @ "
                      f"{v['torque_worst_frame']}) | {v['cop_outside_frac']:.3f} | {v['balance_s']:.2f} | "
                      f"{v['flight_s']:.2f} | {v['kp_mean_cm']:.2f} / {v['kp_max_cm']:.2f} | "
                      f"{v['leg_acc_max_rad_s2']:.0f} | {v['us_per_frame']:.0f} | {', '.join(v['failed'])} |")
    (REPORTS / "bench_contact_fix.md").write_text("\n".join(md) + "\n")


if __name__ == "__main__":
    main()
