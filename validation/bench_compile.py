"""Benchmark robot compilation: cold (empty cache, new process) vs warm (cached, new process / same process).

Usage: ``python validation/bench_compile.py [--runs 5] [--shared ../shared]``. Writes
``validation/reports/bench_compile.{md,json}``. Each timing is ``compile_robot`` alone, measured inside a fresh
Python process (imports excluded), median of ``--runs``.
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

import mujoco

REPO = Path(__file__).resolve().parents[1]
REPORTS = REPO / "validation" / "reports"

_CHILD = r"""
import json, sys, time
from gbc_mj.robot.registry import resolve_robot
from gbc_mj.robot.compile import compile_robot
spec = resolve_robot(sys.argv[1])
t0 = time.perf_counter(); r = compile_robot(spec, cache_dir=sys.argv[2]); t1 = time.perf_counter()
compile_robot(spec, cache_dir=sys.argv[2]); t2 = time.perf_counter()
print(json.dumps({"first_s": t1 - t0, "again_s": t2 - t1, "dofs": r.num_dofs, "nbody": int(r.model.nbody),
                  "ngeom": int(r.model.ngeom), "nmesh": int(r.model.nmesh)}))
"""


def _child(src: str, cache: str) -> dict[str, float]:
    env = dict(os.environ, MUJOCO_GL="disable")
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, src, cache],
        capture_output=True,
        text=True,
        check=True,
        env=env,
        cwd=REPO,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def bench(src: str, runs: int) -> dict[str, object]:
    cold, warm_proc, warm_same = [], [], []
    info: dict[str, float] = {}
    for _ in range(runs):
        with tempfile.TemporaryDirectory(prefix="gbc_bench_") as cache:
            c = _child(src, cache)  # empty cache
            w = _child(src, cache)  # cache filled by the previous process
        cold.append(c["first_s"])
        warm_proc.append(w["first_s"])
        warm_same.append(c["again_s"])
        info = c
    med = {
        k: statistics.median(v)
        for k, v in (("cold_s", cold), ("warm_new_process_s", warm_proc), ("warm_same_process_s", warm_same))
    }
    return {
        "source": src,
        **{k: round(v, 5) for k, v in med.items()},
        "cold_over_warm": round(med["cold_s"] / med["warm_new_process_s"], 2),
        "runs": runs,
        "dofs": info["dofs"],
        "nbody": info["nbody"],
        "ngeom": info["ngeom"],
        "nmesh": info["nmesh"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--shared", type=Path, default=REPO.parent / "shared")
    args = ap.parse_args()
    targets = {"g1 (built-in)": "g1", "h1 (built-in)": "h1"}
    if (args.shared / "models").is_dir():
        targets["shared unitree_h1 h1.urdf"] = str(args.shared / "models/unitree_h1/urdf/h1.urdf")
        targets["shared unitree_g1 g1_29dof_rev_1_0.urdf"] = str(
            args.shared / "models/unitree_g1/g1_29dof_rev_1_0.urdf"
        )
    rows = {name: bench(src, args.runs) for name, src in targets.items()}
    doc = {
        "benchmark": "compile_robot cold vs warm",
        "machine": {
            "platform": platform.platform(),
            "python": platform.python_version(),
            "cpus": os.cpu_count(),
            "mujoco": mujoco.__version__,
        },
        "when": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "note": "measured on a shared, busy machine; medians of runs; each timing is compile_robot only",
        "results": rows,
    }
    REPORTS.mkdir(parents=True, exist_ok=True)
    (REPORTS / "bench_compile.json").write_text(json.dumps(doc, indent=2) + "\n")
    lines = [
        "# compile_robot: cold vs warm",
        "",
        f"{doc['when']}, {doc['machine']['platform']}, {doc['machine']['cpus']} CPUs, MuJoCo "
        f"{doc['machine']['mujoco']}. Median of {args.runs} runs. {doc['note']}.",
        "",
        "- cold: empty cache, fresh process (xacro + URDF pass + MjSpec compile + standing/mirror derivation "
        "+ MJCF/mjb written and reloaded);",
        "- warm, new process: cache filled by an earlier process (xacro + URDF pass for the hash, .mjb load);",
        "- warm, same process: second call in the process that compiled it.",
        "",
        "| robot | dofs | bodies | meshes | cold [ms] | warm new process [ms] | warm same process [ms] "
        "| cold / warm |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, r in rows.items():
        lines.append(
            f"| {name} | {r['dofs']} | {r['nbody']} | {r['nmesh']} | {1e3 * r['cold_s']:.1f} | "
            f"{1e3 * r['warm_new_process_s']:.1f} | {1e3 * r['warm_same_process_s']:.1f} | "
            f"{r['cold_over_warm']} |"
        )
    (REPORTS / "bench_compile.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
