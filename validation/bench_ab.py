"""Before/after end-to-end rate of the main job: two checkouts of gbc_mj on one dataset, runs alternated.

Usage: python validation/bench_ab.py --before DIR --after DIR [--hours 0.5] [--pairs 4] [--workers 2]
       [--data DIR] [--out validation/reports/bench_ab.md]

``DIR`` is a repository checkout (its ``gbc_mj`` is put on ``PYTHONPATH``). The dataset is the AMASS-like one of
``bench_pipeline.py`` (procedural clips, log-normal lengths around AMASS's 12.8 s mean), made once. Each side
converts it once to warm its compile cache and the page cache, then ``--pairs`` times per side, the order of the
two alternated pair by pair, each run into a fresh output folder with ``gbc-mj convert --workers N`` (recordings
off). Quoted: the manifest's ``frames_per_s`` (converted frames / conversion seconds) and the rate over the whole
process wall time (start-up included), with the contention probe of ``bench_pipeline.py`` before each run; medians
over the pairs, and the ratio after / before. Both sides must give the same verdict totals.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_pipeline import contention, make_dataset

REPORTS = Path(__file__).resolve().parent / "reports"


def _convert(tree: Path, data: Path, out: Path, workers: int) -> dict:
    env = {**os.environ, "MUJOCO_GL": "disable", "PYTHONPATH": str(tree)}
    t = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "gbc_mj", "convert", "--input", str(data), "--out", str(out),
                           "--workers", str(workers), "--no-progress", "--json"], env=env, cwd=tree,
                          capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        raise SystemExit(f"{tree}: convert failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    m = json.loads(proc.stdout)
    return {"frames_per_s": m["frames_per_s"], "wall_rate": m["converted_frames"] / wall, "wall_s": wall,
            "totals": m["totals"]}


def _commit(tree: Path) -> str:
    """``<short hash>`` of a checkout, ``+changes`` when its working tree differs from it."""
    def git(*a: str) -> str:
        out = subprocess.run(["git", "-C", str(tree), *a], capture_output=True, text=True, check=False)
        return out.stdout.strip()

    changed = " +changes" if git("status", "--porcelain", "gbc_mj") else ""
    return (git("rev-parse", "--short", "HEAD") or "?") + changed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", type=Path, required=True)
    ap.add_argument("--after", type=Path, required=True)
    ap.add_argument("--hours", type=float, default=0.5)
    ap.add_argument("--pairs", type=int, default=4)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--data", type=Path, default=None, help="dataset folder (made there if missing)")
    ap.add_argument("--out", type=Path, default=REPORTS / "bench_ab.md")
    args = ap.parse_args()
    trees = {"before": args.before.resolve(), "after": args.after.resolve()}
    with tempfile.TemporaryDirectory() as tmp:
        data = args.data or Path(tmp) / "data"
        if not data.exists():
            make_dataset(data, args.hours)
        runs: dict[str, list[dict]] = {k: [] for k in trees}
        totals = {k: _convert(t, data, Path(tmp) / f"warm_{k}", args.workers)["totals"] for k, t in trees.items()}
        for k in range(args.pairs):
            for side in (("before", "after") if k % 2 == 0 else ("after", "before")):
                c = contention(args.workers)
                r = _convert(trees[side], data, Path(tmp) / f"out_{side}_{k}", args.workers)
                runs[side].append({**r, "contention": round(c, 2), "pair": k})
                print(f"pair {k} {side}: {r['frames_per_s']:,.0f} frames/s (contention {c:.2f})", flush=True)
    med = {s: {m: statistics.median(r[m] for r in v) for m in ("frames_per_s", "wall_rate")} for s, v in runs.items()}
    ratio = med["after"]["frames_per_s"] / med["before"]["frames_per_s"]
    lines = ["# bench_ab: the main job end to end, before vs after", "",
             f"Machine: {os.cpu_count()} CPUs, {platform.platform()}; {args.workers} workers; dataset: AMASS-like "
             f"procedural clips, {args.hours} h of motion (bench_pipeline's generator). Before `{trees['before']}` "
             f"({_commit(trees['before'])}), after `{trees['after']}` ({_commit(trees['after'])}); one warm-up run "
             f"each, then {args.pairs} pairs, the order alternated.", "",
             "| side | frames/s (manifest) per run | median | frames/s incl. start-up, median | contention per run |",
             "|---|---|---|---|---|"]
    for s, v in runs.items():
        rates = ", ".join(f"{r['frames_per_s']:,.0f}" for r in v)
        lines.append(f"| {s} | {rates} | "
                     f"{med[s]['frames_per_s']:,.0f} | {med[s]['wall_rate']:,.0f} | "
                     f"{', '.join(str(r['contention']) for r in v)} |")
    lines += ["", f"**after / before = {ratio:.3f}** (median frames/s). Verdict totals: before {totals['before']}, "
              f"after {totals['after']}" + (" (equal)." if totals["before"] == totals["after"] else " (DIFFER)."), ""]
    args.out.write_text("\n".join(lines))
    args.out.with_suffix(".json").write_text(json.dumps({"runs": runs, "median": med, "ratio": ratio,
                                                         "totals": totals}, indent=1) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
