"""Real motion capture through the whole pipeline: verdicts, every check, keypoint error, per robot.

Usage: python validation/bench_real.py [DIR ...] [--robots g1 h1] [--workers 2] [--out validation/reports]

Converts every clip of the given folders (default: ../shared/motions/real and ../shared/motions/cmu_bvh) with
``gbc-mj convert``'s own code path (shipped network + Gauss-Newton step, default pipeline config) into temporary
folders, reads back each clip's report, and writes ``bench_real.md`` / ``bench_real.json``: per clip the motion
type (from the file name, table ``MOTION_TYPES``), verdict, each check's value and pass, keypoint error, the mean
foot speed while in simulator contact and the simulator-vs-kinematic contact agreement; then the pass rate of the
five kinematic checks (penetration, flight, foot_skating, joint_limits, self_collision) over the walk / turn /
run / idle clips, and acceptance totals.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

from gbc_mj import __version__
from gbc_mj.config import PipelineConfig
from gbc_mj.pipeline import convert_dataset

REPO = Path(__file__).resolve().parents[1]
KINEMATIC = ("penetration", "flight", "foot_skating", "joint_limits", "self_collision")
# File-name words -> motion type, first match wins (a clip may do several things; the first listed is its type).
MOTION_TYPES = (("jack", "jumps"), ("jump", "jumps"), ("hop", "jumps"), ("skip", "skip"), ("kick", "kick"),
                ("crouch", "crouch"), ("squat", "crouch"), ("run", "run"), ("jog", "run"), ("turn", "turn"),
                ("circle", "turn"), ("figure8", "turn"), ("walk", "walk"), ("idle", "idle"), ("stand", "idle"))
LOCOMOTION = ("walk", "turn", "run", "idle")
DYNAMICS_TYPES = ("walk", "turn", "idle")  # issue 18's acceptance figure (runs are reported on their own)
ALL_CHECKS = ("penetration", "flight", "foot_skating", "joint_limits", "joint_velocity", "root_velocity", "jerk",
              "torque", "balance", "self_collision")


def motion_type(stem: str) -> str:
    s = stem.lower()
    return next((t for word, t in MOTION_TYPES if word in s), "other")


def run_robot(dirs: list[Path], robot: str, workers: int) -> tuple[list[dict], float]:
    rows = []
    seconds = 0.0
    for d in dirs:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            manifest = convert_dataset(d, Path(tmp), robot=robot, cfg=PipelineConfig(), workers=workers,
                                       progress=False)
            seconds += time.perf_counter() - t0
            for e in manifest["clips"]:
                rep = json.loads((Path(tmp) / e["report"]).read_text())
                checks = rep.get("checks", {})
                skate = checks.get("foot_skating", {}).get("details", {})
                rows.append({
                    "source": d.name, "clip": rep["clip"], "type": motion_type(rep["clip"]),
                    "verdict": rep["verdict"], "reasons": rep["reasons"],
                    "checks": {k: {"value": v["value"], "threshold": v["threshold"], "passed": v["passed"]}
                               for k, v in checks.items()},
                    "keypoint_error_cm": (rep.get("retarget") or {}).get("keypoint_error_cm", {}).get("mean"),
                    "final_keypoint_error_cm": ((rep.get("retarget") or {}).get("final_keypoint_error_cm")
                                                or {}).get("mean"),
                    "sim_vs_human_agreement": (rep.get("contacts") or {}).get("sim_vs_human_agreement"),
                    "contact_speed_mps": skate.get("mean_speed_mps"),
                    "sim_vs_kinematic_agreement": (rep.get("contacts") or {}).get("sim_vs_heuristic_agreement"),
                    "dynamics": rep.get("dynamics"),
                    "frames": rep.get("frames", 0)})
    return rows, seconds


def summarise(rows: list[dict]) -> dict[str, object]:
    loco = [r for r in rows if r["type"] in LOCOMOTION and r["verdict"] != "failed"]
    per_check = {c: sum(bool(r["checks"].get(c, {}).get("passed")) for r in loco) for c in KINEMATIC}
    all5 = sum(all(r["checks"].get(c, {}).get("passed") for c in KINEMATIC) for r in loco)
    speeds = [r["contact_speed_mps"] for r in loco if r["contact_speed_mps"] is not None]
    agree = [r["sim_vs_human_agreement"] for r in loco if r["sim_vs_human_agreement"] is not None]
    kp = [r["keypoint_error_cm"] for r in rows if r["keypoint_error_cm"] is not None]
    wti = [r for r in rows if r["type"] in DYNAMICS_TYPES]
    runs = [r for r in rows if r["type"] == "run"]
    shifts = [(r.get("dynamics") or {}).get("root_displacement_cm") or {} for r in rows
              if r["verdict"] == "accepted"]
    means = [d["mean"] for d in shifts if d.get("mean") is not None]
    maxes = [d["max"] for d in shifts if d.get("max") is not None]
    kpf = [r["final_keypoint_error_cm"] for r in rows if r["final_keypoint_error_cm"] is not None]
    return {"clips": len(rows), "accepted": sum(r["verdict"] == "accepted" for r in rows),
            "failed": sum(r["verdict"] == "failed" for r in rows),
            "locomotion_clips": len(loco), "locomotion_all_five_kinematic": all5,
            "locomotion_per_check": per_check,
            "locomotion_accepted": sum(r["verdict"] == "accepted" for r in loco),
            "locomotion_mean_contact_speed_mps": sum(speeds) / len(speeds) if speeds else None,
            "locomotion_min_agreement": min(agree) if agree else None,
            "mean_keypoint_error_cm": sum(kp) / len(kp) if kp else None,
            "mean_final_keypoint_error_cm": sum(kpf) / len(kpf) if kpf else None,
            "walk_turn_idle_clips": len(wti),
            "walk_turn_idle_accepted": sum(r["verdict"] == "accepted" for r in wti),
            "run_clips": len(runs), "run_accepted": sum(r["verdict"] == "accepted" for r in runs),
            "per_check_passed": {c: sum(bool(r["checks"].get(c, {}).get("passed")) for r in rows
                                        if r["verdict"] != "failed") for c in ALL_CHECKS},
            "accepted_root_shift_mean_cm": sum(means) / len(means) if means else None,
            "accepted_root_shift_max_cm": max(maxes) if maxes else None}


def _cell(r: dict, c: str) -> str:
    v = r["checks"].get(c)
    if v is None:
        return "-"
    mark = "✓" if v["passed"] else ("n/a" if v["passed"] is None else "✗")
    return f"{v['value']:.3g} {mark}"


def _compare(base: dict, now: dict) -> list[str]:
    """Summary of an earlier run (``--baseline``) against this one, per robot."""
    keys = (("locomotion_all_five_kinematic", "walk/turn/run/idle clips passing all five kinematic checks", "d"),
            ("locomotion_mean_contact_speed_mps", "mean foot speed in simulator contact [m/s]", ".3f"),
            ("locomotion_min_agreement", "lowest simulator vs human-label agreement", ".3f"),
            ("mean_keypoint_error_cm", "keypoint error after retargeting [cm]", ".2f"),
            ("mean_final_keypoint_error_cm", "keypoint error of the exported joints [cm]", ".2f"),
            ("accepted", "clips accepted", "d"), ("walk_turn_idle_accepted", "walk/turn/idle clips accepted", "d"),
            ("run_accepted", "run clips accepted", "d"))
    out = ["## Against the baseline", "", f"Baseline: gbc_mj {base.get('version')} run of "
           f"{', '.join(Path(d).name for d in base.get('dirs', []))} (--baseline).", "",
           "| robot | figure | baseline | now |", "|---|---|---|---|"]
    for robot, res in now["robots"].items():
        b = (base.get("robots", {}).get(robot) or {}).get("summary", {})
        for k, label, fmt in keys:
            vb, vn = b.get(k), res["summary"].get(k)
            out.append(f"| {robot} | {label} | {'-' if vb is None else format(vb, fmt)} | "
                       f"{'-' if vn is None else format(vn, fmt)} |")
        for c in KINEMATIC:
            vb = (b.get("locomotion_per_check") or {}).get(c)
            out.append(f"| {robot} | walk/turn/run/idle passing {c} | {'-' if vb is None else vb} | "
                       f"{res['summary']['locomotion_per_check'][c]} |")
    return out + [""]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    shared = REPO.parent / "shared" / "motions"
    ap.add_argument("dirs", nargs="*", type=Path,
                    default=[p for p in (shared / "real", shared / "cmu_bvh") if p.is_dir()])
    ap.add_argument("--robots", nargs="+", default=["g1", "h1"])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=REPO / "validation" / "reports")
    ap.add_argument("--baseline", type=Path, default=None,
                    help="a bench_real.json of an earlier version, compared in a table")
    a = ap.parse_args()
    load0 = os.getloadavg()[0]
    results: dict[str, object] = {"version": __version__, "python": platform.python_version(),
                                  "cpu_count": os.cpu_count(), "workers": a.workers,
                                  "dirs": [str(d) for d in a.dirs], "load_average_at_start": load0, "robots": {}}
    for robot in a.robots:
        rows, secs = run_robot(a.dirs, robot, a.workers)
        results["robots"][robot] = {"rows": rows, "summary": summarise(rows), "seconds": secs}
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "bench_real.json").write_text(json.dumps(results, indent=1) + "\n")
    checks = ("penetration", "flight", "foot_skating", "joint_limits", "self_collision", "joint_velocity", "jerk",
              "torque", "balance")
    lines = ["# Real motion capture through the pipeline", "",
             f"gbc_mj {__version__}, Python {results['python']}, {results['cpu_count']} CPUs, {a.workers} workers, "
             f"load average {load0:.2f} at start. Clips: {', '.join(d.name for d in a.dirs)} "
             "(../shared/motions). Default pipeline config, shipped network + Gauss-Newton step.", "",
             "Cells: check value and ✓/✗ (thresholds in the reports). contact speed = mean horizontal foot-site "
             "speed while in simulator contact; agreement = simulator contacts vs the human-source stance labels "
             "/ vs the kinematic rule on the robot. kp err = keypoint error after retargeting; exported = of the "
             "exported joints against the same targets.", ""]
    for robot, res in results["robots"].items():
        s = res["summary"]
        lines += [f"## {robot}", "",
                  f"{s['accepted']} of {s['clips']} accepted, {s['failed']} failed ({res['seconds']:.1f} s). "
                  f"Walk/turn/run/idle clips: {s['locomotion_clips']}; all five kinematic checks pass on "
                  f"{s['locomotion_all_five_kinematic']}; per check: "
                  + ", ".join(f"{c} {n}/{s['locomotion_clips']}" for c, n in s["locomotion_per_check"].items())
                  + f"; accepted {s['locomotion_accepted']}. Mean contact speed "
                  + (f"{s['locomotion_mean_contact_speed_mps']:.3f} m/s" if s["locomotion_mean_contact_speed_mps"]
                     is not None else "-")
                  + ", lowest simulator vs human-label agreement "
                  + (f"{s['locomotion_min_agreement']:.3f}" if s["locomotion_min_agreement"] is not None else "-")
                  + (f"; mean keypoint error {s['mean_keypoint_error_cm']:.2f} cm after retargeting"
                     if s["mean_keypoint_error_cm"] is not None else "")
                  + (f", {s['mean_final_keypoint_error_cm']:.2f} cm exported (after post-processing and the "
                     "contact fix)." if s["mean_final_keypoint_error_cm"] is not None else "."), "",
                  f"Dynamics: walk/turn/idle clips accepted {s['walk_turn_idle_accepted']}/"
                  f"{s['walk_turn_idle_clips']}, runs {s['run_accepted']}/{s['run_clips']}; root shift of the "
                  "dynamics correction on accepted clips: mean "
                  + ("-" if s["accepted_root_shift_mean_cm"] is None else f"{s['accepted_root_shift_mean_cm']:.2f}")
                  + " cm, max "
                  + ("-" if s["accepted_root_shift_max_cm"] is None else f"{s['accepted_root_shift_max_cm']:.2f}")
                  + " cm. Clips passing each check: "
                  + ", ".join(f"{c} {n}" for c, n in s["per_check_passed"].items()) + ".", "",
                  "| clip | type | verdict | kp err [cm] | exported kp err [cm] | contact speed [m/s] | "
                  "agreement human / kinematic | root shift mean/max [cm] | torque before | "
                  + " | ".join(checks) + " |",
                  "|---|---|---|---|---|---|---|---|---|" + "---|" * len(checks)]
        for r in res["rows"]:
            kp = f"{r['keypoint_error_cm']:.2f}" if r["keypoint_error_cm"] is not None else "-"
            sp = f"{r['contact_speed_mps']:.3f}" if r["contact_speed_mps"] is not None else "-"
            kf = f"{r['final_keypoint_error_cm']:.2f}" if r["final_keypoint_error_cm"] is not None else "-"
            ag = " / ".join(f"{r[k]:.3f}" if r[k] is not None else "-"
                            for k in ("sim_vs_human_agreement", "sim_vs_kinematic_agreement"))
            dyn = r.get("dynamics") or {}
            sh = dyn.get("root_displacement_cm") or {}
            shift = (f"{sh['mean']:.2f} / {sh['max']:.2f}" if sh.get("mean") is not None and sh.get("max")
                     is not None else "-")
            tb = dyn.get("torque_ratio_before")
            before = f"{tb:.3g}" if isinstance(tb, (int, float)) else "-"
            lines.append(f"| {r['clip']} | {r['type']} | {r['verdict']} | {kp} | {kf} | {sp} | {ag} | {shift} | "
                         f"{before} | "
                         + " | ".join(_cell(r, c) for c in checks) + " |")
        lines.append("")
    if a.baseline is not None:
        lines += _compare(json.loads(a.baseline.read_text()), results)
    (a.out / "bench_real.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
