"""Motion files of any supported kind: load by suffix, summarise, and discover clips under a dataset root."""

from __future__ import annotations

import fnmatch
import logging
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any, NamedTuple

import numpy as np

from gbc_mj.errors import InvalidMotion
from gbc_mj.human.skeleton import Skeleton
from gbc_mj.load.amass import POSE_LAYOUTS, AmassConfig, load_amass, npy_header
from gbc_mj.load.bvh import BvhConfig, bvh_header_info, load_bvh
from gbc_mj.smpl_joints import BODY_JOINT_NAMES
from gbc_mj.types import HumanMotion

_LOG = logging.getLogger(__name__)

MOTION_SUFFIXES = (".npz", ".bvh")


@dataclass(frozen=True)
class MotionConfig:
    """Loader settings for every input format."""

    amass: AmassConfig = field(default_factory=AmassConfig)
    bvh: BvhConfig = field(default_factory=BvhConfig)


def _as_config(cfg: MotionConfig | AmassConfig | BvhConfig | None) -> MotionConfig:
    if isinstance(cfg, AmassConfig):
        return MotionConfig(amass=cfg)
    if isinstance(cfg, BvhConfig):
        return MotionConfig(bvh=cfg)
    return cfg or MotionConfig()


def load_motion(path: str | os.PathLike[str], target_fps: float | None = 50.0,
                cfg: MotionConfig | AmassConfig | BvhConfig | None = None) -> HumanMotion:
    """Load ``.npz`` (AMASS layout) or ``.bvh`` as a HumanMotion resampled to ``target_fps`` [Hz].

    Args:
        path: the motion file.
        target_fps: output rate [Hz]; None keeps the source rate.
        cfg: a :class:`MotionConfig`, or just the :class:`AmassConfig` / :class:`BvhConfig` of one format.

    Raises:
        InvalidMotion: unknown suffix or bad content (the message names the file and the key).
    """
    cfg = _as_config(cfg)
    p = Path(path)
    suf = p.suffix.lower()
    if suf == ".npz":
        return load_amass(p, target_fps=target_fps, cfg=cfg.amass)
    if suf == ".bvh":
        return load_bvh(p, target_fps=target_fps, cfg=cfg.bvh)
    raise InvalidMotion(f"{p}: unsupported motion file type {p.suffix!r}; valid: .npz (AMASS layout), .bvh")


def motion_info(path: str | os.PathLike[str], cfg: MotionConfig | AmassConfig | BvhConfig | None = None,
                ) -> dict[str, Any]:
    """The contract's ``motion info --json`` keys for one file, at its source rate.

    Returns:
        {"format": "amass"|"bvh", "frames", "fps", "duration_s", "pose_dims", "gender", "problems",
        "skeleton", "mapping" {SMPL joint: source joint}, "up_axis", "forward_axis", "unit_scale_m", "height_m",
        "floor_offset_m", "warnings"}. AMASS files are SMPL-family bodies in a Z-up metre world: their mapping is
        the identity and their floor is not moved.

    Raises:
        InvalidMotion: as :func:`load_motion`.
    """
    p = Path(path)
    m = load_motion(p, target_fps=None, cfg=cfg)
    if p.suffix.lower() == ".npz":
        with np.load(p, allow_pickle=False) as z:
            dims = int(z["poses"].shape[1])
        fmt = "amass"
        src = m.source_skeleton.as_dict() if m.source_skeleton is not None else _amass_skeleton(m, dims)
    else:
        fmt = "bvh"
        dims = int(bvh_header_info(p)["channels"])
        assert m.source_skeleton is not None  # the BVH loader always records what it detected
        src = m.source_skeleton.as_dict()
    return {
        "format": fmt,
        "frames": m.num_frames,
        "fps": float(m.source_fps),
        "duration_s": float(m.duration_s),
        "pose_dims": dims,
        "gender": m.gender,
        "problems": list(m.problems),
        **src,
    }


def _amass_skeleton(m: HumanMotion, dims: int) -> dict[str, Any]:
    """What an AMASS file's body is: SMPL joints as they are, Z up, metres, the built-in skeleton's size."""
    layout = POSE_LAYOUTS.get(dims, ("smpl-body", None))[0]
    sk = Skeleton.from_motion(m)
    return {"skeleton": layout, "mapping": {n: n for n in BODY_JOINT_NAMES}, "up_axis": "z",
            "forward_axis": "y", "unit_scale_m": 1.0, "height_m": float(sk.height_m), "floor_offset_m": 0.0,
            "warnings": ["height is the built-in skeleton's (no SMPL+H model file given for the betas)"]}


class MotionEntry(NamedTuple):
    """One discovered clip: ``rel_dir`` = folder relative to the root (posix, "" at the top), ``title`` = stem."""

    path: Path
    rel_dir: str
    title: str


class SkippedFile(NamedTuple):
    path: Path
    reason: str


class Discovery(NamedTuple):
    entries: list[MotionEntry]
    skipped: list[SkippedFile]


def _matches(rel: PurePosixPath, patterns: tuple[str, ...]) -> bool:
    """A pattern matches the file's relative path or any of its folders (so "ACCAD/*" takes all below)."""
    cands = [str(rel)] + [str(a) for a in rel.parents if str(a) != "."]
    return any(fnmatch.fnmatchcase(c, pat.strip("/")) for pat in patterns for c in cands)


def _npy_shape(zf: zipfile.ZipFile, name: str) -> tuple[int, ...]:
    """The shape an npz member's ``.npy`` header declares (nothing else is read)."""
    with zf.open(name) as fh:
        return npy_header(fh)[0]


def _duration_s(path: Path) -> float | None:
    """Clip duration from the file's headers only; None when it cannot be read cheaply."""
    try:
        if path.suffix.lower() == ".bvh":
            info = bvh_header_info(path)
            return (info["frames"] - 1) * info["frame_time"]
        with zipfile.ZipFile(path) as zf:  # sizes from the .npy headers: no array is unpacked but a scalar
            names = set(zf.namelist())
            n = int(_npy_shape(zf, "poses.npy")[0])
            key = next(k for k in ("mocap_framerate.npy", "mocap_frame_rate.npy") if k in names)
            if int(np.prod(_npy_shape(zf, key))) != 1:
                return None
        with np.load(path, allow_pickle=False) as z:
            fps = float(np.asarray(z[key[:-4]]).reshape(-1)[0])
        return (n - 1) / fps if fps > 0 else None
    except (InvalidMotion, StopIteration, OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return None


def discover_motions(root: str | os.PathLike[str], include: tuple[str, ...] | list[str] = (),
                     exclude: tuple[str, ...] | list[str] = (), min_duration_s: float = 0.0) -> Discovery:
    """All motion files under ``root`` (or ``root`` itself when it is a file), in sorted order.

    Args:
        root: dataset root folder or a single file.
        include: glob patterns relative to the root (e.g. ``"ACCAD/*"``), matched against the file's relative path
            and every folder above it, so a folder pattern takes everything below it; empty = everything.
        exclude: the same kind of patterns; a match removes the file.
        min_duration_s: shorter clips are skipped with a reason [s].

    Returns:
        ``Discovery(entries, skipped)``. npz files without a ``poses`` key (e.g. ``shape.npz``) are skipped with a
        reason; unreadable files stay in ``entries`` so the batch records them as failed clips.

    Raises:
        InvalidMotion: the root does not exist.
    """
    r = Path(root)
    if not r.exists():
        raise InvalidMotion(f"{r}: input path does not exist")
    if r.is_file():
        files, base = [r], r.parent
    else:
        files = sorted((p for p in r.rglob("*") if p.is_file() and p.suffix.lower() in MOTION_SUFFIXES),
                       key=lambda p: p.relative_to(r).as_posix())
        base = r
    inc, exc = tuple(include), tuple(exclude)
    entries: list[MotionEntry] = []
    skipped: list[SkippedFile] = []
    for p in files:
        rel = PurePosixPath(p.relative_to(base).as_posix())
        if inc and not _matches(rel, inc):
            continue
        if exc and _matches(rel, exc):
            skipped.append(SkippedFile(p, f"excluded by {', '.join(exc)}"))
            continue
        if p.suffix.lower() == ".npz":
            try:
                with np.load(p, allow_pickle=False) as z:
                    keys = set(z.files)
            except (OSError, ValueError, EOFError, zipfile.BadZipFile):
                keys = None  # unreadable: kept, so the batch reports it as a failed clip
            if keys is not None and "poses" not in keys:
                skipped.append(SkippedFile(p, f"no 'poses' key (not a motion file; keys: {sorted(keys)})"))
                continue
        if min_duration_s > 0:
            d = _duration_s(p)
            if d is not None and d < min_duration_s:
                skipped.append(SkippedFile(p, f"shorter than {min_duration_s:g} s ({d:.3f} s)"))
                continue
        rel_dir = str(rel.parent) if str(rel.parent) != "." else ""
        entries.append(MotionEntry(p, rel_dir, p.stem))
    _LOG.debug("discovered %d clips under %s (%d skipped)", len(entries), r, len(skipped))
    return Discovery(entries, skipped)
