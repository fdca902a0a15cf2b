"""Benchmark: Rerun recording cost and size per clip, against that clip's conversion, at three clip lengths.

Clips (``gbc_mj.samples``, 50 fps): the built-in samples (3-6 s), one walk of the AMASS mean clip length
(12.8 s) and one long walk (60 s). Each is converted (load + retarget + post-process + contact fix + replay +
contacts + loop + checks, through ``gbc_mj.pipeline.ClipProcessor.process``), then recorded exactly as
``convert --rerun`` does: human overlay + inverse-dynamics torques + ``gbc_mj.viz.rerun_log.record_clip``.
Every recording, and the dataset's ``blueprint.rbl`` (the clips' layout, written once per dataset), is checked
with ``rerun rrd verify``. Reports, per clip and per length class: recording time / conversion time, as wall
and as CPU time (issue 20 target <= 0.3 at 12.8 s, judged on CPU time, which other people's jobs on the shared
cores stretch far less), and file size per minute of motion [MB/min] (target <= 4). Each clip is also recorded
(size only) in the layout before the three size decisions of issue 20 and with each decision alone, so each
one's gain is measured on the same clips: (1) the blueprint once per dataset instead of in every file,
(2) joint-angle plots only for the joints near a limit, (3) the robot's transform deadband 1e-3 rad (was
1e-4). Where the bytes that remain go: the footer's fields per entity group and, per group, the chunk bytes
as a fixed part + a per-frame part (least squares over all clips). Torch runs at one thread, as in the
pipeline's workers. The load average is recorded before and after.

Usage: ``python validation/bench_rerun.py [--robot g1] [--repeat 5]``; writes
``validation/reports/bench_rerun.{md,json}``.
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import torch

from gbc_mj.config import PipelineConfig
from gbc_mj.load.motion import load_motion
from gbc_mj.pipeline import ClipJob, ClipProcessor
from gbc_mj.retarget.api import default_checkpoint
from gbc_mj.robot.compile import compile_robot
from gbc_mj.robot.registry import resolve_robot
from gbc_mj.samples import DEFAULT_SPECS, write_samples
from gbc_mj.viz.overlay import human_overlay, replay_torques
from gbc_mj.viz.rerun_log import BLUEPRINT_FILE, record_clip, save_clip_blueprint

os.environ.setdefault("MUJOCO_GL", "disable")

REPORTS = Path(__file__).resolve().parent / "reports"
TARGET_RATIO = 0.3  # issue 20: recording time <= 0.3 x conversion time at the AMASS mean clip length
TARGET_MB_PER_MIN = 4.0  # issue 20: <= 4 MB of recording per minute of motion
MEAN_CLIP_S = 12.8  # AMASS mean clip length [s]
AMASS_CLIPS, AMASS_HOURS = 11265, 40.0  # AMASS: ~40 h in 11,265 clips (the mean clip length above)
FPS = 50.0
# The layouts measured for each clip (record_clip's keyword arguments; "after" is the recording itself).
BEFORE = {"embed_blueprint": True, "all_joint_plots": True, "deadband": 1e-4}
VARIANTS = {
    "before": BEFORE,
    "1 only": {**BEFORE, "embed_blueprint": False},
    "2 only": {**BEFORE, "all_joint_plots": False},
    "3 only": {k: v for k, v in BEFORE.items() if k != "deadband"},  # the recorder's default POSE_DEADBAND
    "1+2": {**BEFORE, "embed_blueprint": False, "all_joint_plots": False},
}
DECISIONS = {"1": "blueprint once per dataset (blueprint.rbl), not in every file",
             "2": "joint-angle plots only for the joints near a limit",
             "3": "transform deadband 1e-3 rad (was 1e-4)"}


def _convert_full(robot_name: str, path: Path, out_dir: Path, method: str) -> tuple[Any, ...]:
    cfg = PipelineConfig(method=method)
    proc = _convert_full.cache.get((robot_name, method))  # type: ignore[attr-defined]
    if proc is None:
        proc = ClipProcessor(robot_name, cfg, out_dir=out_dir)
        _convert_full.cache[(robot_name, method)] = proc  # type: ignore[attr-defined]
    t0, c0 = time.perf_counter(), time.process_time()
    human = load_motion(path, target_fps=cfg.fps)
    timings: dict[str, float] = {"load": time.perf_counter() - t0}
    job = ClipJob(path=path, rel_dir="", title=path.stem)
    motion, report, rep = proc.process(human, job, timings, {})
    return (proc.robot, human, motion, rep, report, time.perf_counter() - t0, sorted(timings),
            time.process_time() - c0)


_convert_full.cache = {}  # type: ignore[attr-defined]


def _method(robot_name: str) -> str:
    try:
        ckpt = Path(default_checkpoint(compile_robot(resolve_robot(robot_name))))
        return "network" if ckpt.is_file() else "ik"
    except Exception:  # no checkpoint machinery yet: the IK reference retargeter
        return "ik"


def _variant_bytes(robot: Any, motion: Any, rep: Any, report: Any, out: Path) -> dict[str, int]:
    """Size [bytes] of the clip's recording in each layout of :data:`VARIANTS` (the timed one's inputs)."""
    human_pos = human_overlay(robot, motion, rep)
    torques = replay_torques(robot, rep)
    sizes = {}
    for name, layout in VARIANTS.items():
        record_clip(out, robot, motion, rep, report, human_pos_w=human_pos, torques=torques, **layout)
        sizes[name] = out.stat().st_size
    out.unlink()
    return sizes


def _record(robot: Any, motion: Any, rep: Any, report: Any, out: Path) -> tuple[float, float, float, float]:
    """Exactly what ``gbc_mj.pipeline`` times as ``timings["rerun"]``: human overlay + torques + record_clip.

    Returns:
        (total recording time [s], the part spent in human_overlay + replay_torques [s], CPU time [s] of
        the process, rerun's encoding and file-writing threads included, CPU time [s] of replay_torques:
        the contact-wrench solve the torque check has already made once in the conversion).
    """
    t0, c0 = time.perf_counter(), time.process_time()
    human_pos = human_overlay(robot, motion, rep)
    c1 = time.process_time()
    torques = replay_torques(robot, rep)
    t1, c2 = time.perf_counter(), time.process_time()
    record_clip(out, robot, motion, rep, report, human_pos_w=human_pos, torques=torques)
    return time.perf_counter() - t0, t1 - t0, time.process_time() - c0, c2 - c1


def _line_fit(frames: list[int], seconds: list[float]) -> tuple[float, float]:
    """(fixed s, s per frame) of the least-squares line seconds = a + b * frames."""
    b, a = np.polyfit(np.asarray(frames, dtype=float), np.asarray(seconds, dtype=float), 1)
    return float(a), float(b)


def _verify(path: Path) -> bool:
    """``rerun rrd verify`` on one recording (True when it passes)."""
    exe = shutil.which("rerun")
    cmd = [exe] if exe else [sys.executable, "-m", "rerun"]
    out = subprocess.run([*cmd, "rrd", "verify", str(path)], capture_output=True, text=True, timeout=300,
                         check=False)
    return out.returncode == 0 and "verified without error" in out.stdout + out.stderr


_GROUPS = (("robot", "/world/robot"), ("human", "/world/human"), ("floor", "/world/floor"),
           ("contacts+penetration", "/world/"),
           ("plots", "/plots/"), ("report", "/report/"), ("world", "/world"))


def _group(entity: str) -> str:
    if entity.startswith(("/view", "/container", "/viewport")):
        return "blueprint"
    return next((name for name, prefix in _GROUPS if entity.startswith(prefix)), "other")


def _varint(b: bytes, i: int) -> tuple[int, int]:
    r = s = 0
    while True:
        c = b[i]
        i += 1
        r |= (c & 0x7F) << s
        s += 7
        if c < 0x80:
            return r, i


def _proto_fields(b: bytes) -> list[tuple[int, Any]]:
    """(field number, int or bytes) of one protobuf message, without a schema (varints and byte strings)."""
    i, out = 0, []
    while i < len(b):
        key, i = _varint(b, i)
        number, wire = key >> 3, key & 7
        if wire == 0:
            v, i = _varint(b, i)
            out.append((number, v))
        elif wire == 2:
            n, i = _varint(b, i)
            out.append((number, b[i:i + n]))
            i += n
        else:
            i += 8 if wire == 1 else 4
    return out


def _bytes_split(path: Path) -> dict[str, Any]:
    """Where a recording's bytes go, read from the file itself (rerun 0.41's RRD framing: 12-byte header,
    then messages of u64 kind + u64 length + protobuf; kind 2 = an arrow chunk, kind 0 = the end with the
    footer): per entity group the chunks and their bytes, and the footer's size and fields per store."""
    data = path.read_bytes()
    groups: dict[str, list[int]] = {}
    off, footer, stores = 12, 0, []
    while off + 16 <= len(data):
        kind = int.from_bytes(data[off:off + 8], "little")
        n = int.from_bytes(data[off + 8:off + 16], "little")
        body = data[off + 16:off + 16 + n]
        off += 16 + n
        if kind == 2:
            msg = dict(_proto_fields(body))
            raw = (pa.decompress(msg[5], decompressed_size=msg[3], codec="lz4_raw").to_pybytes()
                   if msg.get(2) == 2 else msg[5])
            meta = pa.ipc.open_stream(io.BytesIO(raw)).schema.metadata or {}
            g = groups.setdefault(_group(meta.get(b"rerun:entity_path", b"?").decode()), [0, 0])
            g[0] += 1
            g[1] += n + 16
        elif kind == 0:
            footer = n + 16
            for _, store in _proto_fields(body):
                parts = dict(_proto_fields(store))
                kind_of = dict(_proto_fields(parts[1])).get(1)  # StoreId.kind: 1 recording, 2 blueprint
                schema_ipc = dict(_proto_fields(parts[2]))[1]
                schema = pa.ipc.open_stream(io.BytesIO(schema_ipc)).schema
                by_group: dict[str, list[int]] = {}
                for fld in schema:  # each field's own serialized size: what it adds to the footer
                    ent = (fld.metadata or {}).get(b"rerun:entity_path", b"").decode()
                    if not ent:
                        continue  # the index columns (row id, timelines)
                    name = _group(ent)
                    if name == "robot":  # its transforms vs its (static) geometry
                        arch = (fld.metadata or {}).get(b"rerun:archetype", b"").decode()
                        name = "robot transforms" if arch.endswith("Transform3D") else "robot geometry"
                    g = by_group.setdefault(name, [0, 0, 0])
                    g[0] += 1
                    g[1] += pa.schema([fld]).serialize().size
                    g[2] += len(ent)
                stores.append(("recording" if kind_of == 1 else "blueprint", len(store), len(schema),
                               by_group))
            break
    return {"total_bytes": len(data), "footer_bytes": footer,
            "footer_stores": {k: {"bytes": b, "fields": f,
                                  "groups": {g: {"fields": v[0], "bytes": v[1], "path_chars": v[2]}
                                             for g, v in sorted(gr.items())}}
                              for k, b, f, gr in stores},
            "chunks": {k: {"chunks": v[0], "bytes": v[1]} for k, v in sorted(groups.items())}}


def _split_or_none(path: Path) -> dict[str, Any] | None:
    """:func:`_bytes_split`, or None where the file's framing is not the one it reads (another rerun)."""
    try:
        return _bytes_split(path)
    except (KeyError, ValueError, IndexError, OSError) as exc:
        print(f"bytes split unavailable for {path.name}: {exc!r}", file=sys.stderr)
        return None


def _split_table(rows: list[dict[str, Any]]) -> list[str]:
    """Markdown: where the bytes of one clip per length class go (the median-size clip of each class)."""
    picks = []
    for name in dict.fromkeys(r["class"] for r in rows):
        group = sorted((r for r in rows if r["class"] == name and r.get("bytes_split")),
                       key=lambda r: r["size_mb"])
        if group:
            picks.append(group[len(group) // 2])
    if not picks:
        return []
    lines = ["Where the bytes go, read from the files (the median-size clip of each class; kB = 1000 bytes):",
             "", "| part | " + " | ".join(f"{r['clip']} ({r['frames']} frames)" for r in picks) + " |",
             "|---|" + "---|" * len(picks)]
    for store in ("recording", "blueprint"):
        cells = [r["bytes_split"]["footer_stores"].get(store) for r in picks]
        lines.append(f"| footer: {store} chunk index | " + " | ".join(
            "–" if c is None else f"{c['bytes'] / 1e3:.1f} kB ({c['fields']} fields)" for c in cells) + " |")
    def largest(g: str) -> int:
        return max(r["bytes_split"]["chunks"].get(g, {"bytes": 0})["bytes"] for r in picks)

    groups = sorted({g for r in picks for g in r["bytes_split"]["chunks"]}, key=lambda g: -largest(g))
    for g in groups:
        cells = [r["bytes_split"]["chunks"].get(g) for r in picks]
        lines.append(f"| chunks: {g} | " + " | ".join(
            "–" if c is None else f"{c['bytes'] / 1e3:.1f} kB ({c['chunks']} chunks)" for c in cells) + " |")
    lines.append("| **total** | " + " | ".join(f"**{r['bytes_split']['total_bytes'] / 1e3:.1f} kB**"
                                               for r in picks) + " |")
    return [*lines, ""]


def _length_class(duration_s: float, long_s: float) -> str:
    if abs(duration_s - MEAN_CLIP_S) < 0.5:
        return f"{MEAN_CLIP_S:g} s"
    if abs(duration_s - long_s) < 0.5:
        return f"{long_s:g} s"
    return "3-6 s"


def _markdown(summary: dict[str, Any], rows: list[dict[str, Any]], repeat: int, method: str) -> list[str]:
    lb, la = summary["load_average_before"], summary["load_average_after"]
    classes, fit = summary["classes"], summary["fit_fixed_s_per_frame_s"]
    sizes = summary["fit_size_fixed_mb_per_frame_mb"]
    met = {True: "met", False: "not met"}
    ratio_met = met[summary["ratio_target_met_at_mean_clip"]]
    size_met = ", ".join(f"{k} **{met[ok]}**" for k, ok in summary["size_target_met"].items())
    lines = [
        "# Rerun recording benchmark", "",
        f"Robot `{summary['robot']}`, retarget `{method}`, torch at one thread (as in the pipeline's "
        "workers). Machine: "
        f"{summary['machine']}, shared with other engineers: load average (1/5/15 min) "
        f"{lb[0]}/{lb[1]}/{lb[2]} before, {la[0]}/{la[1]}/{la[2]} after.", "",
        "Conversion = load + retarget + post-process + contact fix + replay + contacts + loop + checks (the "
        "stages listed below). Recording = what the pipeline times as `rerun`: `human_overlay` + "
        "`replay_torques` + `record_clip` (geometry, transforms, skeleton, contacts, penetrations, time "
        "series, report; no blueprint: the clips' layout is the dataset's `blueprint.rbl`, "
        f"{summary['blueprint_rbl']['bytes'] / 1e3:.1f} kB once, opened with `rerun CLIP.rrd blueprint.rbl`) "
        f"to an `.rrd`. Both are the best of {repeat} runs after one warm-up "
        "clip, as wall time and as CPU time of the process (rerun's encoding and file threads included): "
        "other people's jobs stretch wall times on this machine, CPU times much less, so the target is "
        f"judged on the CPU-time ratio. Targets (issue 20): recording <= {TARGET_RATIO} x conversion at "
        f"{MEAN_CLIP_S:g} s clips, "
        f"<= {TARGET_MB_PER_MIN:g} MB per minute of motion. `rerun rrd verify` passes on "
        f"{sum(r['verified'] for r in rows)}/{len(rows)} recordings and "
        f"{'on' if summary['blueprint_rbl']['verified'] else 'NOT on'} `blueprint.rbl`.", "",
        "| clip length | clips | recording / conversion, CPU (median, max) | same, wall (median) | "
        "recording CPU [s] | conversion CPU [s] | MB/min (median, max) |",
        "|---|---|---|---|---|---|---|",
        *[f"| {k} | {v['clips']} | **{v['median_ratio_cpu']:.3f}**, {v['max_ratio_cpu']:.3f} | "
          f"{v['median_ratio']:.3f} | {v['median_recording_cpu_s']:.4f} | "
          f"{v['median_conversion_cpu_s']:.4f} | "
          f"**{v['median_mb_per_min']:.2f}**, {v['max_mb_per_min']:.2f} |" for k, v in classes.items()],
        "",
        f"- ratio target at {MEAN_CLIP_S:g} s: **{ratio_met}**; size target: {size_met}",
        "- of the recording CPU, `replay_torques` (the torque check's contact-wrench solve: the plots get the "
        "check's memoised result) takes "
        + " / ".join(f"{v['median_torques_cpu_s'] * 1e3:.0f} ms" for v in classes.values())
        + "; without it the ratio would be "
        + " / ".join(f"{v['median_ratio_cpu_without_torques']:.3f}" for v in classes.values())
        + f" ({' / '.join(classes)}).",
        f"- least-squares lines over all {len(rows)} clips: recording = {fit['recording_s'][0] * 1e3:.1f} ms "
        f"+ {fit['recording_s'][1] * 1e6:.1f} µs/frame, conversion = {fit['conversion_s'][0] * 1e3:.1f} ms + "
        f"{fit['conversion_s'][1] * 1e6:.1f} µs/frame (ratio tends to {summary['asymptotic_ratio']:.3f}); "
        f"size = {sizes[0] * 1e3:.0f} kB + {sizes[1] * 1e6:.0f} bytes/frame "
        f"(tends to {summary['asymptotic_mb_per_min']:.2f} MB/min at 50 fps). A dataset with AMASS's clip count "
        f"and length ({AMASS_CLIPS:,} clips, {AMASS_HOURS:g} h at 50 fps) at this line: "
        f"**{summary['amass_mb_per_min']:.2f} MB/min** ({summary['amass_gb']:.1f} GB).",
        "- where the bytes go (tables below): per file, the footer `rerun rrd verify` needs, an uncompressed "
        "arrow schema with one field per (entity, component) at ~0.5 kB + 2 bytes per character of the "
        "entity path, and each chunk's own schema (~1 kB compressed). Per "
        "frame, after the file's LZ4 compression, each row of each entity costs ~12 bytes of row id, frame "
        "index and list offsets plus its values, which do not compress: the robot ~17 bytes per moving body "
        "(one float32 angle each; the fixed frame repeats and costs nothing), the human joints 22 x 12 "
        "bytes, the plotted joint angles ~6 each (rerun's scalars are float64; rounded to float32 "
        "precision their low bytes are zero and compress), the other series ~6 bytes each, the foot "
        "markers ~50. `gbc_mj/viz/rerun_log.py` documents the layout that keeps both down.",
        "", *_decision_tables(summary), *_remaining_tables(summary),
        "| clip | class | frames | conversion [s] | recording [s] | record_clip [s] | overlay+torques [s] | "
        "ratio (wall) | ratio (CPU) | size [MB] | MB/min | verified | verdict |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['clip']} | {r['class']} | {r['frames']} | {r['conversion_s']:.3f} | "
                     f"{r['recording_s']:.3f} | {r['record_clip_s']:.4f} | {r['overlay_torques_s']:.4f} | "
                     f"{r['ratio']:.3f} | {r['ratio_cpu']:.3f} | {r['size_mb']:.3f} | "
                     f"{r['mb_per_min']:.2f} | "
                     f"{'yes' if r['verified'] else 'NO'} | {r['verdict']} |")
    return [*lines, "", f"Stages timed as conversion: {', '.join(rows[0]['stages'])}.", "",
            *_split_table(rows)]


def _variant_medians(rows: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Per length class, the median MB/min of each layout (:data:`VARIANTS` and "after")."""
    out: dict[str, dict[str, float]] = {}
    for name in dict.fromkeys(r["class"] for r in rows):
        group = [r for r in rows if r["class"] == name]
        out[name] = {k: statistics.median(r["variant_mb_per_min"][k] for r in group)
                     for k in group[0]["variant_mb_per_min"]}
    return out


def _remaining(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Where the bytes of the final layout go: per entity group, the footer's fields (the median 3-6 s clip)
    and the chunk bytes as fixed + per frame (least squares over all clips); the file's fixed and per-frame
    totals; and the shortest clip that meets the size target (fixed / (budget per frame - per frame))."""
    split = [r for r in rows if r.get("bytes_split")]
    if len(split) < 2:
        return {}
    frames = [r["frames"] for r in split]
    groups = sorted({g for r in split for g in r["bytes_split"]["chunks"]})
    chunks = {}
    for g in groups:
        a, b = _line_fit(frames, [r["bytes_split"]["chunks"].get(g, {"bytes": 0})["bytes"] for r in split])
        chunks[g] = {"fixed_bytes": round(a), "bytes_per_frame": round(b, 1)}
    short = sorted((r for r in split if r["class"] == "3-6 s"), key=lambda r: r["size_mb"])
    pick = short[len(short) // 2] if short else split[0]
    store = pick["bytes_split"]["footer_stores"].get("recording", {})
    fixed, per_frame = _line_fit(frames, [r["bytes_split"]["total_bytes"] for r in split])
    budget = TARGET_MB_PER_MIN * 1e6 / 60.0 / FPS  # bytes per frame at the target
    return {"clip": pick["clip"], "frames": pick["frames"], "total_bytes": pick["bytes_split"]["total_bytes"],
            "footer_bytes": pick["bytes_split"]["footer_bytes"], "footer_fields": store.get("fields"),
            "footer_groups": store.get("groups", {}), "chunks": chunks,
            "fixed_bytes": round(fixed), "bytes_per_frame": round(per_frame, 1),
            "budget_bytes_per_frame": round(budget, 1),
            "shortest_clip_meeting_target_s": (round(fixed / (budget - per_frame) / FPS, 2)
                                               if per_frame < budget else None)}


def _decision_tables(summary: dict[str, Any]) -> list[str]:
    """Markdown: median MB/min per class in each layout, and each decision's gain alone and in turn."""
    med = summary["variants_median_mb_per_min"]
    classes = list(med)
    names = {"before": "before (blueprint in every file, all 29 joint-angle plots, deadband 1e-4)",
             "1 only": "1 alone", "2 only": "2 alone", "3 only": "3 alone", "1+2": "1 + 2",
             "after": "**after: 1 + 2 + 3** (the recordings above)"}
    lines = ["Each size decision measured on the same clips (median MB/min per class; each clip recorded in "
             "every layout): " + "; ".join(f"({k}) {v}" for k, v in summary["decisions"].items()) + ".", "",
             "| layout | " + " | ".join(classes) + " |", "|---|" + "---|" * len(classes)]
    for k, label in names.items():
        lines.append(f"| {label} | " + " | ".join(f"{med[c][k]:.2f}" for c in classes) + " |")
    lines += ["", "| decision | gain alone [MB/min] | gain in turn (1, then 2, then 3) [MB/min] |",
              "|---|---|---|"]
    steps = {"1": ("before", "1 only", "before", "1 only"), "2": ("before", "2 only", "1 only", "1+2"),
             "3": ("before", "3 only", "1+2", "after")}
    for d, (a, b, c, e) in steps.items():
        lines.append(f"| ({d}) {summary['decisions'][d]} | "
                     + " / ".join(f"{med[k][a] - med[k][b]:.2f}" for k in classes) + " | "
                     + " / ".join(f"{med[k][c] - med[k][e]:.2f}" for k in classes) + " |")
    return [*lines, f"\n(per class: {' / '.join(classes)})", ""]


def _remaining_tables(summary: dict[str, Any]) -> list[str]:
    """Markdown: where the bytes of the final layout go, fixed per file and per frame, per entity group."""
    rem = summary.get("remaining") or {}
    if not rem:
        return []
    groups = sorted(set(rem["chunks"]) | set(rem["footer_groups"]),
                    key=lambda g: -(rem["chunks"].get(g, {}).get("fixed_bytes", 0)
                                    + rem["footer_groups"].get(g, {}).get("bytes", 0)))
    lines = ["## What remains", "",
             f"Per file (final layout): footer fields of {rem['clip']} ({rem['frames']} frames, "
             f"{rem['total_bytes'] / 1e3:.0f} kB, footer {rem['footer_bytes'] / 1e3:.1f} kB with "
             f"{rem['footer_fields']} fields); chunk bytes = fixed + per frame, least squares over all "
             "clips:",
             "", "| group | footer fields | footer bytes [kB] | entity-path characters (x ~2 bytes) | "
             "chunks fixed [kB] | chunks per frame [bytes] |", "|---|---|---|---|---|---|"]
    groups = [g for g in groups if not g.startswith("robot")]  # robot: one row, its footer split below
    groups.insert(0, "robot")
    robot_footer = [rem["footer_groups"].get(k) for k in ("robot transforms", "robot geometry")]
    for g in groups:
        f = rem["footer_groups"].get(g, {"fields": 0, "bytes": 0, "path_chars": 0})
        if g == "robot":
            f = {k: sum(r[k] for r in robot_footer if r) for k in ("fields", "bytes", "path_chars")}
        c = rem["chunks"].get(g, {"fixed_bytes": 0, "bytes_per_frame": 0.0})
        lines.append(f"| {g} | {f['fields']} | {f['bytes'] / 1e3:.1f} | {f['path_chars']} | "
                     f"{c['fixed_bytes'] / 1e3:.1f} | {c['bytes_per_frame']:.0f} |")
    shortest = rem["shortest_clip_meeting_target_s"]
    detail = [f"{k}: {r['fields']} fields, {r['bytes'] / 1e3:.1f} kB" for k, r in
              zip(("transforms", "geometry"), robot_footer, strict=True) if r]
    lines += ["", f"- the robot's footer fields: {'; '.join(detail)}."]
    lines += [f"- whole file: {rem['fixed_bytes'] / 1e3:.0f} kB fixed + {rem['bytes_per_frame']:.0f} "
              f"bytes/frame; {TARGET_MB_PER_MIN:g} MB/min at {FPS:g} fps is "
              f"{rem['budget_bytes_per_frame']:.0f} bytes/frame, so a clip meets it from "
              + ("never" if shortest is None else f"**{shortest:g} s** on")
              + " (fixed / (budget - per frame)).",
              *_what_it_would_take(rem, robot_footer[1]), ""]
    return lines


def _what_it_would_take(rem: dict[str, Any], geometry: dict[str, Any] | None) -> list[str]:
    """Markdown bullets: the size of a 4 s clip with the fixed part shared or moved out (same content)."""
    fixed, per_frame, budget = rem["fixed_bytes"], rem["bytes_per_frame"], rem["budget_bytes_per_frame"]
    frames = 4.0 * FPS

    def mb_min(fixed_b: float, clips: int = 1) -> float:
        return (fixed_b + clips * frames * per_frame) / 1e6 / (clips * frames / FPS / 60.0)

    out = [f"- a 4 s clip ({frames:.0f} frames) is {mb_min(fixed):.2f} MB/min today; the footer cannot go "
           "(`write_footer=False` makes `rerun rrd verify` fail: \"Missing RRD footer\")."]
    if geometry:
        geo = geometry["bytes"]
        rest = fixed - geo
        out.append(f"- without the robot geometry's {geometry['fields']} footer fields ({geo / 1e3:.0f} kB; "
                   "e.g. the geometry once per dataset as a viewer asset, `rerun --asset robot.rrd CLIP.rrd "
                   "blueprint.rbl`, not built here): "
                   f"{mb_min(rest):.2f} MB/min at 4 s, the target met from "
                   f"{rest / (budget - per_frame) / FPS:.1f} s (its chunk schemas, ~0.2 kB a component, "
                   "would go too).")
    out.append("- the fixed part shared by several clips in one file (same entities, clips one after another "
               "on the timeline): "
               + ", ".join(f"{n} x 4 s clips {mb_min(fixed, n):.2f} MB/min" for n in (2, 3, 4)) + ".")
    return out


def _classes(rows: list[dict[str, Any]], long_s: float) -> dict[str, dict[str, Any]]:
    """Medians and maxima per clip-length class (3-6 s samples, the AMASS mean length, the long walk)."""
    classes: dict[str, dict[str, Any]] = {}
    for name in ("3-6 s", f"{MEAN_CLIP_S:g} s", f"{long_s:g} s"):
        group = [r for r in rows if r["class"] == name]
        if group:
            classes[name] = {
                "clips": len(group), "median_ratio": statistics.median(r["ratio"] for r in group),
                "max_ratio": max(r["ratio"] for r in group),
                "median_ratio_cpu": statistics.median(r["ratio_cpu"] for r in group),
                "median_torques_cpu_s": statistics.median(r["torques_cpu_s"] for r in group),
                "median_ratio_cpu_without_torques": statistics.median(r["ratio_cpu_without_torques"]
                                                                      for r in group),
                "max_ratio_cpu": max(r["ratio_cpu"] for r in group),
                "median_recording_cpu_s": statistics.median(r["recording_cpu_s"] for r in group),
                "median_conversion_cpu_s": statistics.median(r["conversion_cpu_s"] for r in group),
                "median_mb_per_min": statistics.median(r["mb_per_min"] for r in group),
                "max_mb_per_min": max(r["mb_per_min"] for r in group),
                "median_recording_s": statistics.median(r["recording_s"] for r in group),
                "median_conversion_s": statistics.median(r["conversion_s"] for r in group)}
    return classes


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robot", default="g1")
    ap.add_argument("--repeat", type=int, default=5, help="conversions and recordings per clip (best of N)")
    ap.add_argument("--long-s", type=float, default=60.0, help="length of the long walk [s]")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)  # as the pipeline's workers run it (gbc_mj.pipeline)
    load_before = os.getloadavg()
    method = _method(args.robot)
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="bench_rerun_") as tmp:
        tmp_path = Path(tmp)
        clips = write_samples(tmp_path / "in")
        walk = next(sp for sp in DEFAULT_SPECS if sp.kind == "walk")
        extra = [dataclasses.replace(walk, name=f"walk_{d:g}s", duration_s=d)
                 for d in (MEAN_CLIP_S, args.long_s)]
        clips += write_samples(tmp_path / "in_long", specs=extra)
        # warm-up (network load, model compile, geometry cache): not counted against the first clip
        warm = _convert_full(args.robot, clips[0], tmp_path / "warm", method)
        _record(warm[0], warm[2], warm[3], warm[4], tmp_path / "warm.rrd")
        rbl = save_clip_blueprint(tmp_path / BLUEPRINT_FILE, warm[0].model)  # what convert --rerun writes
        blueprint = {"bytes": rbl.stat().st_size, "verified": _verify(rbl)}
        for path in clips:
            convs = [_convert_full(args.robot, path, tmp_path / "out", method) for _ in range(args.repeat)]
            robot, human, motion, rep, report, _, stages, _ = convs[-1]
            conv_s = min(c[5] for c in convs)  # best of N: the busy shared machine only ever adds time
            conv_cpu = min(c[7] for c in convs)
            out = tmp_path / "rrd" / f"{path.stem}.rrd"
            rec = [_record(robot, motion, rep, report, out) for _ in range(args.repeat)]
            rec_s, extra_s, _, _ = min(rec, key=lambda r: r[0])  # best of N, as the conversion
            rec_cpu = min(r[2] for r in rec)
            torques_cpu = min(r[3] for r in rec)
            size = out.stat().st_size
            variants = {**_variant_bytes(robot, motion, rep, report, tmp_path / "variant.rrd"), "after": size}
            duration = motion.num_frames * motion.dt
            minutes = duration / 60.0
            rows.append({"clip": path.stem, "frames": motion.num_frames, "duration_s": round(duration, 3),
                         "class": _length_class(duration, args.long_s),
                         "conversion_s": round(conv_s, 4), "recording_s": round(rec_s, 4),
                         "overlay_torques_s": round(extra_s, 4), "record_clip_s": round(rec_s - extra_s, 4),
                         "ratio": round(rec_s / conv_s, 4), "conversion_cpu_s": round(conv_cpu, 4),
                         "recording_cpu_s": round(rec_cpu, 4), "ratio_cpu": round(rec_cpu / conv_cpu, 4),
                         "torques_cpu_s": round(torques_cpu, 4),
                         "ratio_cpu_without_torques": round((rec_cpu - torques_cpu) / conv_cpu, 4),
                         "size_mb": round(size / 1e6, 4),
                         "mb_per_min": round(size / 1e6 / minutes, 3), "verified": _verify(out),
                         "variant_bytes": variants,
                         "variant_mb_per_min": {k: round(v / 1e6 / minutes, 3) for k, v in variants.items()},
                         "bytes_split": _split_or_none(out),
                         "stages": [st for st in stages if st != "rerun"], "verdict": report.verdict})
    load_after = os.getloadavg()
    classes = _classes(rows, args.long_s)
    frames = [r["frames"] for r in rows]
    fit = {k: _line_fit(frames, [r[k] for r in rows]) for k in ("recording_s", "conversion_s")}
    sizes = _line_fit(frames, [r["size_mb"] for r in rows])
    mean = classes.get(f"{MEAN_CLIP_S:g} s", {})
    summary = {
        "robot": args.robot, "retarget_method": method, "classes": classes,
        "target_ratio": TARGET_RATIO, "target_mb_per_min": TARGET_MB_PER_MIN,
        "ratio_target_met_at_mean_clip": bool(mean) and mean["median_ratio_cpu"] <= TARGET_RATIO,
        "size_target_met": {k: v["max_mb_per_min"] <= TARGET_MB_PER_MIN for k, v in classes.items()},
        "all_verified": all(r["verified"] for r in rows) and blueprint["verified"],
        "blueprint_rbl": blueprint, "decisions": DECISIONS,
        "variants_median_mb_per_min": _variant_medians(rows),
        "remaining": _remaining(rows),
        "fit_fixed_s_per_frame_s": fit, "fit_size_fixed_mb_per_frame_mb": sizes,
        "asymptotic_ratio": fit["recording_s"][1] / fit["conversion_s"][1],
        "asymptotic_mb_per_min": sizes[1] * 50 * 60,
        # the whole of AMASS at the fitted size line: what a dataset run writes per minute of motion
        "amass_mb_per_min": (AMASS_CLIPS * sizes[0] + AMASS_HOURS * 3600 * 50 * sizes[1]) / (AMASS_HOURS * 60),
        "amass_gb": (AMASS_CLIPS * sizes[0] + AMASS_HOURS * 3600 * 50 * sizes[1]) / 1e3,
        "load_average_before": [round(v, 2) for v in load_before],
        "load_average_after": [round(v, 2) for v in load_after],
        "machine": f"{platform.machine()} {os.cpu_count()} cpus, python {platform.python_version()}",
    }
    REPORTS.mkdir(parents=True, exist_ok=True)
    report_json = json.dumps({"summary": summary, "clips": rows}, indent=2) + "\n"
    (REPORTS / "bench_rerun.json").write_text(report_json)
    lines = _markdown(summary, rows, args.repeat, method)
    (REPORTS / "bench_rerun.md").write_text("\n".join(lines))
    print("\n".join(lines[:14]))
    return 0 if summary["all_verified"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
