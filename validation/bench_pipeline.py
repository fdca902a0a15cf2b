"""End-to-end benchmark of the main job (issue 8): load -> retarget -> post -> replay -> validate -> export.

Generates an AMASS-layout dataset of procedural clips (>= 1 hour of motion by default, 120 fps sources like AMASS,
clip lengths log-normal around AMASS's mean of 12.8 s), runs ``gbc-mj convert`` on it in a fresh process per run
(recordings off; the full run repeated, median quoted), and reports output frames/s, per-stage time, peak memory
(largest process), memory against dataset size (a quarter vs the whole), the projected time for all of AMASS
(~40 h), and the same conversion on a second dataset of short (3-6 s) clips, where per-clip costs weigh more.

    python validation/bench_pipeline.py [--hours 1.0] [--workers 2] [--repeats 3] [--no-short] [--keep DIR]

Writes validation/reports/bench_pipeline.{md,json}.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from gbc_mj.samples import DEFAULT_SPECS, sample_clips, varied_specs

REPORTS = Path(__file__).resolve().parent / "reports"
AMASS_HOURS = 40.0  # AMASS: ~11,000 clips, ~40 h (AMASS paper / project brief)
AMASS_CLIPS = 11265  # AMASS paper: 11,265 motions -> mean clip length 40 h / 11,265 = 12.8 s
LENGTH_SIGMA = 0.8  # spread of the log-normal clip lengths (assumed; AMASS publishes only the totals)


def clip_lengths(count: int, rng: np.random.Generator, mean_s: float) -> np.ndarray:
    """``count`` log-normal clip lengths [s] with mean ``mean_s``, clipped to the sample generator's [2, 60] s."""
    mu = np.log(mean_s) - 0.5 * LENGTH_SIGMA**2
    return np.clip(rng.lognormal(mu, LENGTH_SIGMA, count), 2.0, 60.0)


def make_dataset(root: Path, hours: float, seed: int = 0, lengths: str = "amass") -> tuple[int, float]:
    """Write varied procedural clips until their total duration reaches ``hours``; returns (clips, seconds).

    ``lengths="amass"``: clip lengths drawn log-normally around AMASS's mean (12.8 s), as in the dataset the
    projection is for; ``"short"``: the generator's own 3-6 s lengths (per-clip costs weigh ~2x more).
    """
    rng = np.random.default_rng(seed)
    total = 0.0
    n = 0
    batch = 0
    while total < hours * 3600.0:
        specs = DEFAULT_SPECS if batch == 0 else varied_specs(24, seed=seed + batch)
        if lengths == "amass":
            durations = clip_lengths(len(specs), rng, AMASS_HOURS * 3600.0 / AMASS_CLIPS)
            specs = tuple(dataclasses.replace(s, duration_s=float(round(d, 2)))
                          for s, d in zip(specs, durations, strict=True))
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


_PROBE = """
import time, numpy as np
a = np.random.default_rng(0).random((300, 300))
t = time.perf_counter()
for _ in range(40):
    a = a @ a
    a /= a.max()
s = 0
for i in range(600000):
    s += i
print(time.perf_counter() - t)
"""


def contention(workers: int) -> float:
    """How much slower a fixed one-core workload runs in ``workers`` processes at once than alone (1.0 = the
    cores are truly separate; 2.0 = two processes share one core's throughput). The shared VM's neighbours move
    this between runs, and with it the end-to-end rate; each full run reports the value measured before it."""
    def run(n: int) -> float:
        env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
        procs = [subprocess.Popen([sys.executable, "-c", _PROBE], stdout=subprocess.PIPE, text=True, env=env)
                 for _ in range(n)]
        return max(float(p.communicate()[0]) for p in procs)

    alone = min(run(1) for _ in range(2))
    return min(run(max(1, workers)) for _ in range(2)) / alone


def run_convert(data: Path, out: Path, workers: int, include: list[str] | None = None) -> dict:
    cmd = [sys.executable, "-m", "gbc_mj", "convert", "--input", str(data), "--out", str(out), "--workers",
           str(workers), "--no-progress", "--json"]
    if include:
        cmd += ["--include", *include]
    env = {**os.environ, "MUJOCO_GL": "disable"}
    slowdown = contention(workers)
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    t = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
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
        "workers": workers, "wall_s": wall, "manifest_seconds": manifest["seconds"], "contention": slowdown,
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
    ap.add_argument("--no-short", action="store_true", help="skip the second dataset of short (3-6 s) clips")
    ap.add_argument("--repeats", type=int, default=3, help="full runs on the AMASS-like dataset (median quoted)")
    args = ap.parse_args()
    work = args.keep or Path(tempfile.mkdtemp(prefix="gbc_bench_"))
    datasets = {}
    for lengths in ("amass",) + (() if args.no_short else ("short",)):
        data = work / f"data_{lengths}"
        t = time.perf_counter()
        clips, seconds = make_dataset(data, args.hours, lengths=lengths)
        datasets[lengths] = {"root": data, "clips": clips, "motion_seconds": seconds,
                             "mean_clip_s": seconds / clips, "generation_s": time.perf_counter() - t}
    # A quarter of the dataset first (fresh process), to show peak memory does not grow with the clip count.
    runs = {"quarter": run_convert(datasets["amass"]["root"], work / "out_quarter", args.workers,
                                   include=["BENCH0/*", "BENCH1/*"]),
            "full": run_convert(datasets["amass"]["root"], work / "out_full", args.workers)}
    # The shared VM's neighbours move single runs by 10-20 %: repeat the full run (fresh output folder each time,
    # so nothing is resumed) and quote the median run.
    repeats = [runs["full"]]
    for k in range(1, max(1, args.repeats)):
        repeats.append(run_convert(datasets["amass"]["root"], work / f"out_full{k}", args.workers))
    repeats.sort(key=lambda r: r["frames_per_s"])
    runs["full"] = repeats[len(repeats) // 2]
    if "short" in datasets:
        runs["short clips"] = run_convert(datasets["short"]["root"], work / "out_short", args.workers)
    full = runs["full"]
    fps = full["frames_per_s"]
    all_fps = [round(r["frames_per_s"]) for r in repeats]
    result = {
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version()},
        "datasets": {k: {kk: vv for kk, vv in v.items() if kk != "root"} | {"source_fps": 120}
                     for k, v in datasets.items()},
        "runs": runs,
        "full_runs_frames_per_s": all_fps,
        "amass_projection_h": AMASS_HOURS * 3600 * 50 / fps / 3600.0,
        "target_frames_per_s": 10000,
    }
    REPORTS.mkdir(parents=True, exist_ok=True)
    (REPORTS / "bench_pipeline.json").write_text(json.dumps(result, indent=2) + "\n")
    stage_total = sum(full["stage_cpu_s"].values())
    lines = ["# bench_pipeline: the main job end to end (recordings off)", "",
             f"Machine: {os.cpu_count()} CPUs, {platform.platform()}. Sources at 120 fps (like AMASS), converted "
             "to 50 fps.", ""]
    for k, d in datasets.items():
        what = ("clip lengths log-normal around the AMASS mean of 12.8 s (40 h / 11,265 clips), 2-60 s"
                if k == "amass" else "the sample generator's own 3-6 s clips")
        lines.append(f"- dataset `{k}`: {d['clips']} procedural AMASS-layout clips, {d['motion_seconds'] / 3600:.2f}"
                     f" h of motion, mean clip {d['mean_clip_s']:.1f} s ({what})")
    lines += ["", "| run | dataset | workers | clips | output frames | wall [s] | output frames/s | peak RSS [MiB] | "
              "contention |", "|---|---|---|---|---|---|---|---|---|"]
    for key, r in runs.items():
        name = f"full (median of {len(all_fps)})" if key == "full" else key
        n = sum(r["totals"][k] for k in ("accepted", "rejected", "failed"))
        ds = "short" if name == "short clips" else "amass"
        lines.append(f"| {name} | {ds} | {r['workers']} | {n} | {r['frames']} | {r['wall_s']:.1f} | "
                     f"{r['frames_per_s']:,.0f} | {r['peak_rss_mib']:.0f} | {r['contention']:.2f} |")
    lines += ["", f"`full` is the median of {len(all_fps)} runs on the AMASS-like dataset: {all_fps} output frames/s "
              f"(their contention, same order: {[round(r['contention'], 2) for r in repeats]}).", "",
              "Contention = how much slower a fixed one-core workload runs in as many processes as workers at once "
              "than alone, measured just before the run: 1.0 means separate cores; the shared VM's neighbours push "
              "it towards 2, and the end-to-end rate falls with it.",
              "", f"Verdicts (full): {full['totals']}", "",
              "Per-stage CPU time (sum over clips, full run; the rest of the wall time x workers is worker start-up, "
              "hashing, report writing and the pool):", "", "| stage | s | share |", "|---|---|---|"]
    for k, v in sorted(full["stage_cpu_s"].items(), key=lambda kv: -kv[1]):
        lines.append(f"| {k} | {v:.1f} | {v / stage_total:.0%} |")
    lines += ["", f"Stages sum to {stage_total:.1f} s of the {full['wall_s'] * full['workers']:.1f} worker-seconds "
              f"({stage_total / (full['wall_s'] * full['workers']):.0%}).", "",
              f"Projected time for all of AMASS (~{AMASS_HOURS:.0f} h, 7.2 M frames at 50 fps) at the full run's "
              f"rate: **{result['amass_projection_h']:.2f} h** on this machine. Target: >= 10,000 output frames/s "
              f"({'met' if fps >= 10000 else 'NOT met'}: {fps:,.0f}).", ""]
    (REPORTS / "bench_pipeline.md").write_text("\n".join(lines))
    print("\n".join(lines))
    if args.keep is None:  # the generated dataset and outputs are ~0.6 GB per hour of motion

        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
