"""End-to-end benchmark of the main job (issue 8): load -> retarget -> post -> replay -> validate -> export.

Generates an AMASS-layout dataset of procedural clips (>= 1 hour of motion by default, 120 fps sources like AMASS),
runs ``gbc-mj convert`` on it in a fresh process per configuration (recordings off), and reports output frames/s,
per-stage time, peak memory (largest process), memory against dataset size (a quarter vs the whole), and the
projected time for all of AMASS (~40 h).

    python validation/bench_pipeline.py [--hours 1.0] [--workers 2] [--keep DIR]

Writes validation/reports/bench_pipeline.{md,json}.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPORTS = Path(__file__).resolve().parent / "reports"
AMASS_HOURS = 40.0  # AMASS: ~11,000 clips, ~40 h (AMASS paper / project brief)


def make_dataset(root: Path, hours: float, seed: int = 0) -> tuple[int, float]:
    """Write varied procedural clips until their total duration reaches ``hours``; returns (clips, seconds)."""
    from gbc_mj.samples import DEFAULT_SPECS, sample_clips, varied_specs

    total = 0.0
    n = 0
    batch = 0
    while total < hours * 3600.0:
        specs = DEFAULT_SPECS if batch == 0 else varied_specs(24, seed=seed + batch)
        for name, arrays in sample_clips(seed=seed + batch, specs=specs).items():
            sub = root / f"BENCH{n % 7}" / f"subject{n % 13:02d}"
            sub.mkdir(parents=True, exist_ok=True)
            np.savez(sub / f"{name}_{n:05d}_poses.npz", **arrays)
            total += (arrays["poses"].shape[0] - 1) / float(arrays["mocap_framerate"])
            n += 1
            if total >= hours * 3600.0:
                break
        batch += 1
    return n, total


def run_convert(data: Path, out: Path, workers: int, include: list[str] | None = None) -> dict:
    cmd = [sys.executable, "-m", "gbc_mj", "convert", "--input", str(data), "--out", str(out), "--workers",
           str(workers), "--no-progress", "--json"]
    if include:
        cmd += ["--include", *include]
    env = {**os.environ, "MUJOCO_GL": "disable"}
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    t = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        raise SystemExit(f"convert failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    peak_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    manifest = json.loads(proc.stdout)
    stages: dict[str, float] = {}
    for entry in manifest["clips"]:
        rep = json.loads((out / entry["report"]).read_text())
        for k, v in rep.get("timings_s", {}).items():
            stages[k] = stages.get(k, 0.0) + v
    return {
        "workers": workers, "wall_s": wall, "manifest_seconds": manifest["seconds"],
        "frames": manifest["totals"]["frames"], "frames_per_s": manifest["totals"]["frames"] / wall,
        "totals": manifest["totals"], "stage_cpu_s": stages,
        "peak_rss_mib": peak_kib / 1024.0, "peak_rss_mib_note": "max RSS of the largest process (ru_maxrss)"
        if peak_kib > before else "not separable from an earlier run",
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--keep", type=Path, default=None, help="keep the dataset and outputs here")
    args = ap.parse_args()
    work = args.keep or Path(tempfile.mkdtemp(prefix="gbc_bench_"))
    data = work / "data"
    t = time.perf_counter()
    clips, seconds = make_dataset(data, args.hours)
    gen_s = time.perf_counter() - t
    # A quarter of the dataset first (fresh process), to show peak memory does not grow with the clip count.
    quarter = run_convert(data, work / "out_quarter", args.workers, include=["BENCH0/*", "BENCH1/*"])
    full = run_convert(data, work / "out_full", args.workers)
    fps = full["frames_per_s"]
    result = {
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version()},
        "dataset": {"clips": clips, "motion_seconds": seconds, "generation_s": gen_s, "source_fps": 120},
        "quarter": quarter, "full": full,
        "amass_projection_h": AMASS_HOURS * 3600 * 50 / fps / 3600.0,
        "target_frames_per_s": 10000,
    }
    REPORTS.mkdir(parents=True, exist_ok=True)
    (REPORTS / "bench_pipeline.json").write_text(json.dumps(result, indent=2) + "\n")
    stage_total = sum(full["stage_cpu_s"].values())
    lines = [
        "# bench_pipeline: the main job end to end (recordings off)", "",
        f"Machine: {os.cpu_count()} CPUs, {platform.platform()}. Dataset: {clips} procedural AMASS-layout clips, "
        f"{seconds / 3600:.2f} h of motion at 120 fps, converted to 50 fps.", "",
        "| run | workers | clips | output frames | wall [s] | output frames/s | peak RSS [MiB] |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, r in (("quarter", quarter), ("full", full)):
        n = sum(r["totals"][k] for k in ("accepted", "rejected", "failed"))
        lines.append(f"| {name} | {r['workers']} | {n} | {r['frames']} | {r['wall_s']:.1f} | "
                     f"{r['frames_per_s']:,.0f} | {r['peak_rss_mib']:.0f} |")
    lines += ["", f"Verdicts (full): {full['totals']}", "", "Per-stage CPU time (sum over clips, full run):", "",
              "| stage | s | share |", "|---|---|---|"]
    for k, v in sorted(full["stage_cpu_s"].items(), key=lambda kv: -kv[1]):
        lines.append(f"| {k} | {v:.1f} | {v / stage_total:.0%} |")
    lines += ["", f"Projected time for all of AMASS (~{AMASS_HOURS:.0f} h, 7.2 M frames at 50 fps) at this rate: "
              f"**{result['amass_projection_h']:.2f} h** on this machine. Target: >= 10,000 output frames/s.", ""]
    (REPORTS / "bench_pipeline.md").write_text("\n".join(lines))
    print("\n".join(lines))
    if args.keep is None:  # the generated dataset and outputs are ~0.6 GB per hour of motion
        import shutil

        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
