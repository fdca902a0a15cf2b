"""Digest every output of a conversion run, to show that a refactor changed no byte of what users get.

Usage:
    python validation/identical_outputs.py --write REF.json   [--robots g1 h1] [--export mjlab csv]
    python validation/identical_outputs.py --compare REF.json [--robots g1 h1] [--export mjlab csv]

Converts the built-in samples and every clip of ``SHARED/motions/real`` and ``SHARED/motions/cmu_bvh`` (those
present; ``--shared``, default ``../shared``) with ``convert_dataset`` on each robot, with the exports given, into
temporary folders, and records the SHA-256 of every file written. Files that carry wall-clock figures are digested
without them: a report's ``timings_s`` and the manifest's ``seconds`` / ``frames_per_s``. Everything else, the GBC
``.pkl`` files byte for byte, must match. ``--compare`` prints each difference and exits 1 when there is any. Rerun
recordings are not written (their chunks carry row ids and times that differ between any two runs).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
from pathlib import Path

from gbc_mj.config import PipelineConfig
from gbc_mj.pipeline import convert_dataset
from gbc_mj.samples import write_samples

REPO = Path(__file__).resolve().parents[1]
SHARED_SETS = ("real", "cmu_bvh")
WALL_CLOCK_KEYS = {"timings_s", "seconds", "frames_per_s"}


def _digest(path: Path) -> str:
    data = path.read_bytes()
    if path.suffix == ".json":
        doc = json.loads(data)
        if isinstance(doc, dict):
            doc = {k: v for k, v in doc.items() if k not in WALL_CLOCK_KEYS}
        data = json.dumps(doc, sort_keys=True).encode()
    return hashlib.sha256(data).hexdigest()


def _datasets(tmp: Path, shared: Path) -> dict[str, Path]:
    write_samples(tmp / "samples_in")
    sets = {"samples": tmp / "samples_in"}
    for name in SHARED_SETS:
        d = shared / "motions" / name
        if d.is_dir():
            sets[name] = d
    return sets


def digest_run(robots: list[str], export: list[str], workers: int, shared: Path) -> dict[str, str]:
    out: dict[str, str] = {}
    cfg = PipelineConfig(export=tuple(export))
    with tempfile.TemporaryDirectory() as t:
        tmp = Path(t)
        for set_name, src in _datasets(tmp, shared).items():
            for robot in robots:
                dst = tmp / "out" / set_name / robot
                convert_dataset(src, dst, robot=robot, cfg=cfg, workers=workers, progress=False)
                for f in sorted(dst.rglob("*")):
                    if f.is_file():
                        out[f"{set_name}/{robot}/{f.relative_to(dst).as_posix()}"] = _digest(f)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--write", type=Path, help="write the digests here")
    mode.add_argument("--compare", type=Path, help="compare against digests written earlier")
    ap.add_argument("--robots", nargs="+", default=["g1", "h1"])
    ap.add_argument("--export", nargs="*", default=["mjlab", "isaaclab-amp", "csv"])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--shared", type=Path, default=REPO.parent / "shared", help="the shared folder (motions/)")
    ap.add_argument("--report", type=Path, default=None,
                    help="with --compare: also write this markdown summary (e.g. validation/reports/...md)")
    args = ap.parse_args(argv)
    digests = digest_run(args.robots, args.export, args.workers, args.shared)
    if args.write:
        args.write.write_text(json.dumps(digests, indent=1, sort_keys=True) + "\n")
        print(f"{len(digests)} files digested -> {args.write}")
        return 0
    ref = json.loads(args.compare.read_text())
    diff = sorted(k for k in ref.keys() | digests.keys() if ref.get(k) != digests.get(k))
    for k in diff:
        state = "missing" if k not in digests else "new" if k not in ref else "differs"
        print(f"{state}: {k}")
    print(f"{len(digests)} files, {len(diff)} differ from {args.compare}")
    if args.report:
        args.report.write_text(_report(digests, diff, args))
    return 1 if diff else 0


def _report(digests: dict[str, str], diff: list[str], args: argparse.Namespace) -> str:
    """Markdown: files per dataset and robot, by kind, and every difference."""
    groups: dict[tuple[str, str], dict[str, int]] = {}
    for k in digests:
        set_name, robot, rel = k.split("/", 2)
        kind = "report" if rel.endswith(".report.json") else Path(rel).name.split(".", 1)[-1]
        g = groups.setdefault((set_name, robot), {})
        g[kind] = g.get(kind, 0) + 1
    kinds = sorted({kind for g in groups.values() for kind in g})
    lines = ["# identical_outputs: every output of a conversion, before vs after", "",
             f"Reference digests `{args.compare.name}`; robots {', '.join(args.robots)}; exports "
             f"{', '.join(args.export) or 'none'}; {args.workers} workers. Wall-clock fields (`timings_s`, "
             "`seconds`, `frames_per_s`) are left out of the digests; everything else byte for byte.", "",
             "| dataset | robot | " + " | ".join(kinds) + " |", "|---|---|" + "---|" * len(kinds)]
    for (set_name, robot), g in sorted(groups.items()):
        lines.append(f"| {set_name} | {robot} | " + " | ".join(str(g.get(kind, 0)) for kind in kinds) + " |")
    lines += ["", f"**{len(digests)} files, {len(diff)} differ.**", ""]
    lines += [f"- {k}" for k in diff]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
