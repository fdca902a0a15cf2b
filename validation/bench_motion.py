"""Benchmark of the input side: AMASS-layout load + resample to 50 Hz + human FK, in frames per second.

Usage: python validation/bench_motion.py [--repeats 7] [--bvh-dir DIR] [--real-dir DIR] [--out validation/reports]

Clips are the built-in procedural samples (120 Hz, AMASS layout) written to a temporary folder, plus the BVH files
of --bvh-dir when given (default: ../shared/motions/cmu_bvh when present) and of --real-dir (default:
../shared/motions/real when present: real mocap of several skeleton conventions). Each stage is timed ``repeats``
times per clip; the report gives medians over repeats of frames/s summed over clips, single process, single thread.
For every real clip it also tabulates what the loader detected (skeleton convention, up axis, unit, height, floor)
and checks the result: head above pelvis, lowest foot joint near the floor, and a retarget on g1 and h1 (shipped
network + Gauss-Newton step) with its keypoint error.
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

from gbc_mj import __version__
from gbc_mj.human.fk import motion_fk
from gbc_mj.load.amass import load_amass
from gbc_mj.load.bvh import load_bvh
from gbc_mj.load.bvh_frame import UNITS_M
from gbc_mj.load.motion import load_motion
from gbc_mj.load.resample import resample_motion
from gbc_mj.retarget.api import retarget
from gbc_mj.robot.compile import compile_robot
from gbc_mj.robot.registry import resolve_robot
from gbc_mj.samples import write_samples

REPO = Path(__file__).resolve().parents[1]


def _time(fn, repeats: int) -> tuple[float, object]:
    ts, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), out


def bench(paths: list[Path], repeats: int, fps: float = 50.0) -> dict[str, float]:
    src_frames = out_frames = 0
    t_load = t_res = t_fk = t_all = 0.0
    for p in paths:
        loader = (lambda p=p: load_amass(p, target_fps=None)) if p.suffix == ".npz" else \
            (lambda p=p: load_bvh(p, target_fps=None))
        dt, raw = _time(loader, repeats)
        t_load += dt
        dt, m50 = _time(lambda raw=raw: resample_motion(raw, fps), repeats)
        t_res += dt
        dt, _ = _time(lambda m50=m50: motion_fk(m50), repeats)
        t_fk += dt
        dt, _ = _time(lambda p=p: motion_fk(load_motion(p, fps)), repeats)
        t_all += dt
        src_frames += raw.num_frames
        out_frames += m50.num_frames
    return {
        "clips": len(paths), "source_frames": src_frames, "output_frames": out_frames,
        "load_source_frames_per_s": src_frames / t_load,
        "resample_source_frames_per_s": src_frames / t_res,
        "fk_output_frames_per_s": out_frames / t_fk,
        "end_to_end_source_frames_per_s": src_frames / t_all,
        "end_to_end_output_frames_per_s": out_frames / t_all,
    }


def detect_table(paths: list[Path], robots: tuple[str, ...]) -> list[dict[str, object]]:
    """What the loader detected per real clip, the checks of the result, and a retarget per robot."""
    loaded = {r: compile_robot(resolve_robot(r)) for r in robots}
    rows = []
    for p in paths:
        m = load_bvh(p, target_fps=None)
        si = m.source_skeleton
        j, _ = motion_fk(m)
        unit = next((k for k, v in UNITS_M.items() if abs(v - si.unit_scale_m) < 1e-12), f"{si.unit_scale_m:g}")
        row: dict[str, object] = {
            "clip": p.name, "skeleton": si.skeleton, "up_axis": si.up_axis, "unit": unit,
            "height_m": round(si.height_m, 3), "floor_offset_m": round(si.floor_offset_m, 4),
            "head_above_pelvis": round(float((j[:, 15, 2] > j[:, 0, 2]).mean()), 4),
            "lowest_foot_cm": round(float(j[:, [7, 8, 10, 11], 2].min()) * 100, 2),
            "unmapped": [w for w in si.warnings if w.startswith("no source joint")]}
        m50 = resample_motion(m, 50.0)  # the clip already loaded, at the pipeline rate
        for r, robot in loaded.items():
            rm = retarget(robot, m50)
            row[f"{r}_keypoint_error_cm"] = round(float(rm.keypoint_error_m.mean()) * 100, 2)
        rows.append(row)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=7)
    default_bvh = REPO.parent / "shared" / "motions" / "cmu_bvh"
    ap.add_argument("--bvh-dir", type=Path, default=default_bvh if default_bvh.is_dir() else None)
    default_real = REPO.parent / "shared" / "motions" / "real"
    ap.add_argument("--real-dir", type=Path, default=default_real if default_real.is_dir() else None)
    ap.add_argument("--out", type=Path, default=REPO / "validation" / "reports")
    a = ap.parse_args()
    results: dict[str, object] = {
        "version": __version__, "python": platform.python_version(), "machine": platform.machine(),
        "cpu_count": os.cpu_count(), "repeats": a.repeats, "target_fps": 50.0,
        "note": "single process; medians over repeats; measured on a shared, busy machine",
        "load_average_at_start": os.getloadavg()[0],
    }
    with tempfile.TemporaryDirectory() as tmp:
        amass = write_samples(tmp)
        results["amass_samples_120hz"] = bench(amass, a.repeats)
    if a.bvh_dir is not None:
        bvhs = sorted(a.bvh_dir.glob("*.bvh"))
        if bvhs:
            results["bvh"] = bench(bvhs, max(1, a.repeats // 2))
            results["bvh_dir"] = str(a.bvh_dir)
    if a.real_dir is not None:
        real = sorted(a.real_dir.glob("*.bvh"))
        if real:
            results["bvh_real"] = bench(real, max(1, a.repeats // 2))
            results["bvh_real_dir"] = "../shared/motions/real"
            results["real_detected"] = detect_table(real, ("g1", "h1"))
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "bench_motion.json").write_text(json.dumps(results, indent=2) + "\n")
    lines = ["# Motion input benchmark (load + resample to 50 Hz + human FK)", "",
             f"gbc_mj {__version__}, Python {results['python']}, {results['machine']}, "
             f"{results['cpu_count']} CPUs; {a.repeats} repeats, medians. {results['note']} (load average "
             f"{results['load_average_at_start']:.2f} at the start, {os.getloadavg()[0]:.2f} at the end).", "",
             "| input | clips | source frames | load [f/s] | resample [f/s] | FK [out f/s] | end-to-end [src f/s] |",
             "|---|---|---|---|---|---|---|"]
    for key in ("amass_samples_120hz", "bvh", "bvh_real"):
        r = results.get(key)
        if isinstance(r, dict):
            lines.append(f"| {key} | {r['clips']} | {r['source_frames']} | {r['load_source_frames_per_s']:.0f} | "
                         f"{r['resample_source_frames_per_s']:.0f} | {r['fk_output_frames_per_s']:.0f} | "
                         f"{r['end_to_end_source_frames_per_s']:.0f} |")
    lines += ["", "Load/resample rates count source frames per second; FK counts 50 Hz output frames per second."]
    rows = results.get("real_detected")
    if isinstance(rows, list):
        lines += ["", "## Real clips: what the BVH loader detected", "",
                  "Head above pelvis = share of frames; lowest foot = the lowest ankle/toe joint over the clip "
                  "(floor at 0); keypoint error = mean over frames, shipped network + one Gauss-Newton step.", "",
                  "| clip | skeleton | up | unit | height [m] | floor in file [cm] | head above pelvis | "
                  "lowest foot [cm] | g1 kp err [cm] | h1 kp err [cm] | unmapped SMPL joints |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in rows:
            un = "; ".join(r["unmapped"]).replace("no source joint for SMPL ", "").replace(
                " (follows its parent)", "") or "-"
            lines.append(f"| {r['clip']} | {r['skeleton']} | {r['up_axis']} | {r['unit']} | {r['height_m']:.2f} | "
                         f"{r['floor_offset_m'] * 100:+.1f} | {r['head_above_pelvis']:.3f} | "
                         f"{r['lowest_foot_cm']:+.1f} | {r['g1_keypoint_error_cm']:.2f} | "
                         f"{r['h1_keypoint_error_cm']:.2f} | {un} |")
    (a.out / "bench_motion.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
