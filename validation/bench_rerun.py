"""Benchmark: Rerun recording cost per clip, against that clip's conversion time, and file size per minute.

For every built-in sample clip (``gbc_mj.samples``, 50 fps): convert it (load + retarget + post-process +
replay + contacts + loop + checks, through ``gbc_mj.pipeline.ClipProcessor.process``; when a stage's module is
missing the script falls back to the stages that exist and says which ran), then record it with
``gbc_mj.viz.rerun_log.record_clip`` exactly as ``convert --rerun`` does, plus the human skeleton (human FK,
scaling and alignment counted as recording time) and inverse-dynamics torques (computed outside the timing,
as the torque check has them). Reports, per clip and as medians: recording time / conversion time (target
<= 0.2), recording time [s], and file size per minute of motion [MB/min].

Usage: ``python validation/bench_rerun.py [--robot g1] [--repeat 3]``; writes
``validation/reports/bench_rerun.{md,json}``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


os.environ.setdefault("MUJOCO_GL", "disable")

REPORTS = Path(__file__).resolve().parent / "reports"
TARGET_RATIO = 0.2  # issue 7: recording time <= 0.2 x conversion time


def _convert_full(robot_name: str, path: Path, out_dir: Path, method: str) -> tuple[Any, ...]:
    from gbc_mj.config import PipelineConfig
    from gbc_mj.io.motion import load_motion
    from gbc_mj.pipeline import ClipJob, ClipProcessor

    cfg = PipelineConfig(method=method)
    proc = _convert_full.cache.get((robot_name, method))  # type: ignore[attr-defined]
    if proc is None:
        proc = ClipProcessor(robot_name, cfg, out_dir=out_dir)
        _convert_full.cache[(robot_name, method)] = proc  # type: ignore[attr-defined]
    t0 = time.perf_counter()
    human = load_motion(path, target_fps=cfg.fps)
    timings: dict[str, float] = {"load": time.perf_counter() - t0}
    job = ClipJob(path=path, rel_dir="", title=path.stem)
    motion, report, rep = proc.process(human, job, timings, {})
    return proc.robot, human, motion, rep, report, time.perf_counter() - t0, sorted(timings)


_convert_full.cache = {}  # type: ignore[attr-defined]


def _convert_partial(robot_name: str, path: Path, method: str) -> tuple[Any, ...]:
    """The stages that exist, in pipeline order (used when the full pipeline cannot run yet)."""
    from gbc_mj.io.motion import load_motion
    from gbc_mj.robots import resolve_robot
    from gbc_mj.sim.compile import compile_robot
    from gbc_mj.sim.replay import ReplayConfig, replay

    robot = compile_robot(resolve_robot(robot_name))
    stages = ["load"]
    t0 = time.perf_counter()
    human = load_motion(path, target_fps=50.0)
    from gbc_mj.retarget.api import retarget

    motion = retarget(robot, human, method=method)
    stages.append(f"retarget({method})")
    try:
        from gbc_mj.post.process import PostConfig, postprocess

        motion = postprocess(motion, robot, PostConfig())
        stages.append("post")
    except ImportError:
        pass
    rep = replay(robot, motion, ReplayConfig())
    stages.append("replay")
    motion = motion.replace(root_pos_w=motion.root_pos_w + [0.0, 0.0, rep.root_z_offset_m],
                            foot_names=robot.foot_names, foot_contact_sim=rep.foot_contact_sim)
    try:
        from gbc_mj.post.contacts import ContactConfig, kinematic_contacts

        contacts = kinematic_contacts(rep.foot_pos_w, rep.foot_floor_dist, motion.dt, ContactConfig())
        motion = motion.replace(foot_contact=contacts)
        stages.append("contacts")
    except ImportError:
        pass
    report = None
    try:
        from gbc_mj.validate.checks import CheckConfig
        from gbc_mj.validate.report import evaluate_clip

        report = evaluate_clip(robot, motion, rep, CheckConfig())
        stages.append("checks")
    except ImportError:
        pass
    return robot, human, motion, rep, report, time.perf_counter() - t0, stages


def _method(robot_name: str) -> str:
    try:
        from gbc_mj.retarget.api import default_checkpoint
        from gbc_mj.robots import resolve_robot
        from gbc_mj.sim.compile import compile_robot

        ckpt = Path(default_checkpoint(compile_robot(resolve_robot(robot_name))))
        return "network" if ckpt.is_file() else "ik"
    except Exception:  # no checkpoint machinery yet: the IK reference retargeter
        return "ik"


def _record(robot: Any, motion: Any, rep: Any, report: Any, out: Path) -> tuple[float, float]:
    """Exactly what ``gbc_mj.pipeline`` times as ``timings["rerun"]``: human overlay + torques + record_clip.

    Returns:
        (total recording time [s], the part spent in human_overlay + replay_torques [s]).
    """
    from gbc_mj.viz.overlay import human_overlay, replay_torques
    from gbc_mj.viz.rerun_log import record_clip

    t0 = time.perf_counter()
    human_pos = human_overlay(robot, motion, rep)
    torques = replay_torques(robot, rep)
    t1 = time.perf_counter()
    record_clip(out, robot, motion, rep, report, human_pos, torques=torques)
    return time.perf_counter() - t0, t1 - t0


def _line_fit(frames: list[int], seconds: list[float]) -> tuple[float, float]:
    """(fixed s, s per frame) of the least-squares line seconds = a + b * frames."""
    b, a = np.polyfit(np.asarray(frames, dtype=float), np.asarray(seconds, dtype=float), 1)
    return float(a), float(b)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robot", default="g1")
    ap.add_argument("--repeat", type=int, default=3, help="recording repetitions per clip (median)")
    ap.add_argument("--long-s", type=float, default=60.0,
                    help="also bench one long walk of this many seconds (0 = none)")
    args = ap.parse_args(argv)
    from gbc_mj.samples import write_samples

    method = _method(args.robot)
    rows: list[dict[str, Any]] = []
    pipeline_mode = "full"
    with tempfile.TemporaryDirectory(prefix="bench_rerun_") as tmp:
        tmp_path = Path(tmp)
        clips = write_samples(tmp_path / "in")
        if args.long_s > 0:
            import dataclasses

            from gbc_mj.samples import DEFAULT_SPECS

            walk = next(sp for sp in DEFAULT_SPECS if sp.kind == "walk")
            long_spec = dataclasses.replace(walk, name=f"walk_long{args.long_s:g}s", duration_s=args.long_s)
            clips += write_samples(tmp_path / "in_long", specs=[long_spec])
        try:  # warm-up (network load, model compile, geometry cache): not counted against the first clip
            warm = _convert_full(args.robot, clips[0], tmp_path / "warm", method)
            _record(warm[0], warm[2], warm[3], warm[4], tmp_path / "warm.rrd")
        except ImportError:
            pass
        for path in clips:
            try:
                out_dir = tmp_path / "out"
                convs = [_convert_full(args.robot, path, out_dir, method) for _ in range(args.repeat)]
                robot, human, motion, rep, report, _, stages = convs[-1]
                conv_s = min(c[5] for c in convs)  # best of N: the busy shared machine only ever adds time
                stages = [s for s in stages if s != "rerun"]
            except ImportError as exc:
                pipeline_mode = f"partial (full pipeline unavailable: {exc})"
                robot, human, motion, rep, report, conv_s, stages = _convert_partial(args.robot, path, method)
            out = tmp_path / "rrd" / f"{path.stem}.rrd"
            rec = [_record(robot, motion, rep, report, out) for _ in range(args.repeat)]
            best = min(rec, key=lambda r: r[0])  # best of N, as the conversion
            rec_s, extra_s = best
            size = out.stat().st_size
            minutes = motion.num_frames * motion.dt / 60.0
            rows.append({"clip": path.stem, "frames": motion.num_frames, "duration_s": round(minutes * 60, 3),
                         "conversion_s": round(conv_s, 4), "recording_s": round(rec_s, 4),
                         "overlay_torques_s": round(extra_s, 4), "record_clip_s": round(rec_s - extra_s, 4),
                         "ratio": round(rec_s / conv_s, 4), "size_mb": round(size / 1e6, 4),
                         "mb_per_min": round(size / 1e6 / minutes, 3), "stages": stages,
                         "verdict": None if report is None else report.verdict,
                         "long": path.stem.startswith("walk_long")})
    short = [r for r in rows if not r["long"]]
    ratios = [r["ratio"] for r in short]
    fit = {k: _line_fit([r["frames"] for r in rows], [r[k] for r in rows]) for k in ("recording_s", "conversion_s")}
    summary = {
        "robot": args.robot, "retarget_method": method, "pipeline": pipeline_mode, "clips": len(short),
        "median_ratio": statistics.median(ratios), "max_ratio": max(ratios), "target_ratio": TARGET_RATIO,
        "clips_within_target": sum(r <= TARGET_RATIO for r in ratios),
        "median_recording_s": statistics.median(r["recording_s"] for r in short),
        "median_record_clip_s": statistics.median(r["record_clip_s"] for r in short),
        "median_overlay_torques_s": statistics.median(r["overlay_torques_s"] for r in short),
        "median_conversion_s": statistics.median(r["conversion_s"] for r in short),
        "median_mb_per_min": statistics.median(r["mb_per_min"] for r in short),
        "max_mb_per_min": max(r["mb_per_min"] for r in short),
        "long_clips": [r for r in rows if r["long"]],
        "fit_fixed_s_per_frame_s": fit,
        "asymptotic_ratio": fit["recording_s"][1] / fit["conversion_s"][1],
        "machine": f"{platform.machine()} {os.cpu_count()} cpus, python {platform.python_version()}",
        "note": "measured on a busy shared machine (2 cores, several engineers); ratios from the same run",
    }
    REPORTS.mkdir(parents=True, exist_ok=True)
    report_json = json.dumps({"summary": summary, "clips": rows}, indent=2) + "\n"
    (REPORTS / "bench_rerun.json").write_text(report_json)
    lines = [
        "# Rerun recording benchmark", "",
        f"Robot `{args.robot}`, retarget `{method}`, pipeline: {pipeline_mode}. {summary['note']}.", "",
        "Conversion = load + retarget + post-process + replay + contacts + loop + checks (the stages "
        "listed per clip). Recording = what the pipeline times as `rerun`: `human_overlay` (human FK, "
        "scaling, alignment) + `replay_torques` (inverse-dynamics torques from the replay's `qfrc_inverse`) + "
        "`record_clip` (geometry, transforms, skeleton, contacts, penetrations, time series, report, "
        f"blueprint) to an `.rrd`. Both are the best of {args.repeat} runs (the busy shared machine only adds "
        "time, to conversion especially: torch threads), after one warm-up clip; medians over clips.", "",
        f"- median recording / conversion ratio: **{summary['median_ratio']:.3f}** "
        f"(max {summary['max_ratio']:.3f}; target <= {TARGET_RATIO}; "
        f"{summary['clips_within_target']}/{len(short)} clips within target)",
        f"- median recording time: {summary['median_recording_s']:.4f} s (record_clip "
        f"{summary['median_record_clip_s']:.4f} s + overlay/torques {summary['median_overlay_torques_s']:.4f} s); "
        f"median conversion time: {summary['median_conversion_s']:.3f} s",
        *[f"- long clip `{r['clip']}` ({r['frames']} frames): conversion {r['conversion_s']:.3f} s, recording "
          f"{r['recording_s']:.3f} s (record_clip {r['record_clip_s']:.3f} s), ratio **{r['ratio']:.3f}**, "
          f"{r['mb_per_min']:.2f} MB/min" for r in summary["long_clips"]],
        f"- target met on the built-in samples: **{'yes' if summary['median_ratio'] <= TARGET_RATIO else 'no'}**",
        f"- least-squares line over all {len(rows)} clips: recording = {fit['recording_s'][0] * 1e3:.1f} ms + "
        f"{fit['recording_s'][1] * 1e6:.1f} µs/frame, conversion = {fit['conversion_s'][0] * 1e3:.1f} ms + "
        f"{fit['conversion_s'][1] * 1e6:.1f} µs/frame; the ratio tends to {summary['asymptotic_ratio']:.3f} on long "
        "clips. The fixed part of a recording is Rerun's per-file cost (stream, default blueprint, encoding and "
        "the file sink's flush) and our static chunks; on 3-6 s clips it is most of the recording.",
        f"- file size per minute of motion: median **{summary['median_mb_per_min']:.2f} MB/min** "
        f"(max {summary['max_mb_per_min']:.2f})", "",
        "| clip | frames | conversion [s] | recording [s] | record_clip [s] | overlay+torques [s] | ratio | "
        "size [MB] | MB/min | verdict |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['clip']} | {r['frames']} | {r['conversion_s']:.3f} | {r['recording_s']:.3f} | "
                     f"{r['record_clip_s']:.4f} | {r['overlay_torques_s']:.4f} | {r['ratio']:.3f} | "
                     f"{r['size_mb']:.2f} | {r['mb_per_min']:.2f} | {r['verdict']} |")
    lines += ["", f"Stages timed as conversion: {', '.join(rows[0]['stages'])}.", ""]
    (REPORTS / "bench_rerun.md").write_text("\n".join(lines))
    print("\n".join(lines[:12]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
