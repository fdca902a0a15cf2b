"""AMASS-layout ``.npz`` motions -> :class:`gbc_mj.types.HumanMotion` (validated, NaN-repaired, resampled).

Accepted ``poses`` widths (told apart by width): 156 = SMPL+H (root 3, body 63, hands 90), 66 = body only,
165 = SMPL-X (root 3, body 63, jaw 3, eyes 6, hands 90), 72 = plain SMPL (root 3, body 63, two hand joints 6,
which the body-only pipeline does not use). The rate is ``mocap_framerate`` or ``mocap_frame_rate``;
``gender`` may be str or bytes. Files are read with ``allow_pickle=False``: nothing in them is executed.
Before any array is read, every member's declared sizes (zip directory and ``.npy`` header) are checked
against the limits in :class:`AmassConfig`, so a zip bomb or a header claiming terabytes is refused unread.
"""

from __future__ import annotations

import logging
import math
import os
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from gbc_mj import rowops
from gbc_mj.errors import InvalidMotion
from gbc_mj.load.resample import resample_motion
from gbc_mj.transforms import quat_slerp, quat_to_rotvec, rotvec_to_quat
from gbc_mj.types import HumanMotion

_LOG = logging.getLogger(__name__)

FPS_KEYS = ("mocap_framerate", "mocap_frame_rate")
# width -> (body slice end, hand slice) in the poses row; SMPL-X hands start after jaw (3) and eyes (6).
POSE_LAYOUTS: dict[int, tuple[str, slice | None]] = {
    156: ("smplh", slice(66, 156)),
    66: ("smpl-body", None),
    165: ("smplx", slice(75, 165)),
    72: ("smpl", None),
}
GENDERS = ("male", "female", "neutral")


@dataclass(frozen=True)
class AmassConfig:
    """How AMASS files are validated and repaired.

    Attributes:
        max_gap_s: longest run of non-finite frames repaired by interpolation [s]; longer runs reject the clip.
            0.1 s = 12 frames at 120 Hz, shorter than a gait phase, so interpolation cannot invent a step.
        max_fps: highest plausible capture rate [Hz] (optical mocap runs at 60-960 Hz; above 2 kHz is corrupt).
        min_frames: fewest frames a clip may have.
        load_hands: keep the 30 hand joints (SMPL+H / SMPL-X) in ``pose_hand_aa``; off by default as upstream
            (the body-only network needs none, and resampling hands is 60 % of the loading time).
        max_array_bytes: largest unpacked array [B], from the ``.npy`` header's shape and dtype and from the
            zip directory. 256 MiB = SMPL+H ``poses`` (156 float64) of 3.6 h at 120 Hz; AMASS's longest clips
            are a few minutes (tens of MB). Loading costs ~10x the array in memory (float64 copies,
            resampling).
        max_total_bytes: largest sum of all unpacked arrays of one file [B].
        max_compression_ratio: highest unpacked/packed size ratio of a member larger than
            ``ratio_min_bytes``; float mocap data compresses ~1.1-2x, a zip bomb 1000x (zeros).
        ratio_min_bytes: members below this unpacked size [B] are exempt from the ratio (an all-zero ``dmpls``
            key compresses 1000x too, harmlessly, while it is small).
    """

    max_gap_s: float = 0.1
    max_fps: float = 2000.0
    min_frames: int = 2
    load_hands: bool = False
    max_array_bytes: int = 256 * 2**20
    max_total_bytes: int = 512 * 2**20
    max_compression_ratio: float = 100.0
    ratio_min_bytes: int = 16 * 2**20


def _fail(path: str, msg: str) -> InvalidMotion:
    return InvalidMotion(f"{path}: {msg}")


def _mib(n: float) -> str:
    """A size [B] for messages: MiB, or bytes below 0.1 MiB (a small configured limit stays readable)."""
    return f"{n / 2**20:,.1f} MiB" if n >= 0.1 * 2**20 else f"{int(n):,} B"


def npy_header(fh: IO[bytes]) -> tuple[tuple[int, ...], np.dtype]:
    """(shape, dtype) from the header of a ``.npy`` stream, reading nothing past the header."""
    version = np.lib.format.read_magic(fh)
    if version == (1, 0):
        shape, _, dtype = np.lib.format.read_array_header_1_0(fh)
    elif version == (2, 0):
        shape, _, dtype = np.lib.format.read_array_header_2_0(fh)
    else:
        raise ValueError(f".npy format version {version[0]}.{version[1]} (valid: 1.0, 2.0)")
    return tuple(int(n) for n in shape), np.dtype(dtype)


def check_npz_limits(path: str | os.PathLike[str], cfg: AmassConfig = AmassConfig()) -> None:
    """Refuse an npz whose declared sizes exceed ``cfg``'s limits, before any array data is read.

    Checks every member: its unpacked size in the zip directory (``zipfile`` never unpacks past it, so this
    bounds the memory), the ratio to its packed size, and the bytes its ``.npy`` header declares (shape x
    itemsize, which must also fit in the member). Object arrays (pickles) are refused here too.

    Raises:
        InvalidMotion: naming the file, the key and the limit; also for a file that is not a readable zip.
    """
    p = str(path)
    total = 0
    try:
        with zipfile.ZipFile(p) as zf:
            for info in zf.infolist():
                key = info.filename.removesuffix(".npy")
                size = int(info.file_size)
                if size > cfg.max_array_bytes:
                    raise _fail(p, f"key {key!r} unpacks to {_mib(size)}; at most "
                                   f"{_mib(cfg.max_array_bytes)} per array (AmassConfig.max_array_bytes)")
                total += size
                if total > cfg.max_total_bytes:
                    raise _fail(p, f"the arrays unpack to more than {_mib(cfg.max_total_bytes)} in all "
                                   f"(AmassConfig.max_total_bytes; {_mib(total)} up to key {key!r})")
                packed = max(int(info.compress_size), 1)
                if size >= cfg.ratio_min_bytes and size > cfg.max_compression_ratio * packed:
                    raise _fail(p, f"key {key!r} unpacks {size / packed:,.0f}x ({_mib(packed)} -> "
                                   f"{_mib(size)}); at most {cfg.max_compression_ratio:g}x "
                                   "(AmassConfig.max_compression_ratio): a zip bomb?")
                if not info.filename.endswith(".npy"):
                    continue
                with zf.open(info) as fh:
                    try:
                        shape, dtype = npy_header(fh)
                    except ValueError as exc:
                        raise _fail(p, f"key {key!r} has a malformed .npy header ({exc})") from None
                if dtype.hasobject:
                    raise _fail(p, f"key {key!r} holds Python objects ({dtype}) that cannot be read "
                                   "without pickle (refused on purpose)")
                declared = math.prod(shape) * dtype.itemsize
                if declared > cfg.max_array_bytes:
                    raise _fail(p, f"key {key!r} declares shape {shape} of {dtype} = {_mib(declared)}; "
                                   f"at most {_mib(cfg.max_array_bytes)} per array "
                                   "(AmassConfig.max_array_bytes)")
                if declared > size:
                    raise _fail(p, f"key {key!r} declares shape {shape} of {dtype} ({declared:,} B) but "
                                   f"holds {size:,} B: truncated or corrupt")
    except InvalidMotion:
        raise
    except FileNotFoundError:
        raise _fail(p, "file not found") from None
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, EOFError, ValueError,
            NotImplementedError) as exc:
        raise _fail(p, f"not a readable .npz file ({type(exc).__name__}: {exc})") from None


def read_npz(path: str | os.PathLike[str], cfg: AmassConfig = AmassConfig()) -> dict[str, np.ndarray]:
    """All arrays of an npz file (no pickles), raising InvalidMotion naming the file and key on corruption.

    The declared sizes are checked first (:func:`check_npz_limits`), so nothing oversized is ever allocated.
    """
    p = str(path)
    check_npz_limits(p, cfg)
    try:
        with np.load(p, allow_pickle=False) as z:
            keys = list(z.files)
            out = {}
            for k in keys:
                try:
                    out[k] = np.asarray(z[k])
                except ValueError as exc:  # object arrays need pickles: refused on purpose
                    raise _fail(p, f"key {k!r} cannot be read without pickle ({exc})") from None
                except (zipfile.BadZipFile, OSError, EOFError, KeyError) as exc:
                    raise _fail(p, f"key {k!r} is truncated or corrupt ({type(exc).__name__}: {exc})") from None
            return out
    except InvalidMotion:
        raise
    except FileNotFoundError:
        raise _fail(p, "file not found") from None
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:
        raise _fail(p, f"not a readable .npz file ({type(exc).__name__}: {exc})") from None


def decode_gender(g: Any) -> str | None:
    """'male' / 'female' / 'neutral' from str, bytes or a 0-d numpy array of either; None if absent/unknown."""
    if g is None:
        return None
    if isinstance(g, np.ndarray):
        g = g.item() if g.size == 1 else None
    if isinstance(g, bytes):
        g = g.decode("utf-8", errors="replace")
    if not isinstance(g, str):
        return None
    g = g.strip().strip("\x00").lower()
    return g if g in GENDERS else None


def source_fps(arrays: Mapping[str, np.ndarray], path: str, cfg: AmassConfig = AmassConfig()) -> float:
    """The capture rate from ``mocap_framerate`` / ``mocap_frame_rate``, checked to be in (0, max_fps]."""
    key = next((k for k in FPS_KEYS if k in arrays), None)
    if key is None:
        raise _fail(path, f"missing key 'mocap_framerate' (or 'mocap_frame_rate'); keys: {sorted(arrays)}")
    raw = np.asarray(arrays[key])
    try:
        fps = float(raw.reshape(-1)[0]) if raw.size else float("nan")
    except (TypeError, ValueError):
        raise _fail(path, f"key {key!r} is not a number ({raw!r})") from None
    if not (math.isfinite(fps) and 0 < fps <= cfg.max_fps):
        raise _fail(path, f"key {key!r} = {fps!r} Hz; valid: a finite rate in (0, {cfg.max_fps:g}] Hz")
    return fps


def repair_nonfinite(x: np.ndarray, *, key: str, path: str, fps: float, max_gap_s: float,
                     rotations: bool) -> tuple[np.ndarray, list[str]]:
    """Fill short runs of non-finite frames; SLERP for rotation vectors (T, J*3), linear otherwise.

    Runs at the start or end are filled with the nearest finite frame. Returns the repaired copy and notes.

    Raises:
        InvalidMotion: a run longer than ``max_gap_s``, or no finite frame at all.
    """
    t = x.shape[0]
    flat = x.reshape(t, -1)
    bad = ~np.isfinite(flat).all(axis=1)
    if not bad.any():
        return x, []
    good = np.flatnonzero(~bad)
    if good.size == 0:
        raise _fail(path, f"key {key!r} has no finite frame")
    max_len = max_gap_s * fps
    notes = []
    out = flat.copy()
    for s, e in rowops.true_runs(bad):
        n = e - s
        if n > max_len:
            raise _fail(path, f"key {key!r} has {n} consecutive non-finite frames ({s}..{e - 1}, "
                              f"{n / fps:.3f} s); at most {max_gap_s:g} s is repaired")
        if s == 0 or e == t:
            out[s:e] = flat[e if s == 0 else s - 1]
        else:
            a, b = flat[s - 1], flat[e]
            w = (np.arange(1, n + 1) / (n + 1))
            if rotations:
                qa = rotvec_to_quat(a.reshape(-1, 3))
                qb = rotvec_to_quat(b.reshape(-1, 3))
                q = quat_slerp(np.broadcast_to(qa, (n,) + qa.shape), np.broadcast_to(qb, (n,) + qb.shape),
                               np.broadcast_to(w[:, None], (n, qa.shape[0])))
                out[s:e] = quat_to_rotvec(q).reshape(n, -1)
            else:
                out[s:e] = (1 - w)[:, None] * a + w[:, None] * b
        notes.append(f"{key}: interpolated {n} non-finite frame(s) {s}..{e - 1}")
    return out.reshape(x.shape), notes


def motion_from_arrays(arrays: Mapping[str, Any], *, source_path: str = "", target_fps: float | None = 50.0,
                       cfg: AmassConfig = AmassConfig()) -> HumanMotion:
    """Validate AMASS-layout arrays and build a (resampled) HumanMotion.

    Args:
        arrays: mapping with ``poses``, ``trans``, a rate key, optional ``betas``/``gender``.
        source_path: the file name used in messages and stored in the motion.
        target_fps: output rate [Hz]; None keeps the source rate.
        cfg: validation/repair settings.

    Raises:
        InvalidMotion: naming the file and the key.
    """
    p = source_path or "<arrays>"
    if "poses" not in arrays:
        raise _fail(p, f"missing key 'poses' (not a motion file); keys: {sorted(arrays)}")
    if "trans" not in arrays:
        raise _fail(p, f"missing key 'trans'; keys: {sorted(arrays)}")
    try:
        poses = np.asarray(arrays["poses"], dtype=np.float64)
        trans = np.asarray(arrays["trans"], dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise _fail(p, f"'poses'/'trans' are not numeric ({exc})") from None
    if poses.ndim != 2 or poses.shape[1] not in POSE_LAYOUTS:
        raise _fail(p, f"key 'poses' has shape {poses.shape}; valid: (T, 156) SMPL+H, (T, 66) body-only, "
                       "(T, 165) SMPL-X or (T, 72) SMPL")
    t = poses.shape[0]
    if t < max(cfg.min_frames, 2):
        raise _fail(p, f"key 'poses' has {t} frame(s); at least {max(cfg.min_frames, 2)} are needed")
    if trans.shape != (t, 3):
        raise _fail(p, f"key 'trans' has shape {trans.shape}; expected ({t}, 3) to match 'poses'")
    fps = source_fps(arrays, p, cfg)
    poses, notes = repair_nonfinite(poses, key="poses", path=p, fps=fps, max_gap_s=cfg.max_gap_s, rotations=True)
    trans, notes_t = repair_nonfinite(trans, key="trans", path=p, fps=fps, max_gap_s=cfg.max_gap_s,
                                      rotations=False)
    betas = None
    if "betas" in arrays:
        betas = np.asarray(arrays["betas"], dtype=np.float64).reshape(-1)
        if not np.isfinite(betas).all():
            raise _fail(p, "key 'betas' has non-finite values")
    layout, hand_sl = POSE_LAYOUTS[poses.shape[1]]
    hand = None if hand_sl is None or not cfg.load_hands else poses[:, hand_sl].reshape(t, 30, 3)
    motion = HumanMotion(
        root_orient_aa=poses[:, :3], pose_body_aa=poses[:, 3:66].reshape(t, 21, 3), trans_w=trans,
        dt=1.0 / fps, source_fps=fps, source_path=str(source_path), pose_hand_aa=hand, betas=betas,
        gender=decode_gender(arrays.get("gender")), problems=tuple(notes + notes_t))
    if notes or notes_t:
        _LOG.info("%s: %s", p, "; ".join(notes + notes_t))
    if target_fps is None:
        return motion
    return resample_motion(motion, float(target_fps))


def load_amass(path: str | os.PathLike[str], *, target_fps: float | None = 50.0,
               cfg: AmassConfig = AmassConfig()) -> HumanMotion:
    """Load an AMASS-layout ``.npz`` file.

    Args:
        path: the file.
        target_fps: output rate [Hz] (SLERP/linear on one grid); None keeps the source rate.
        cfg: validation and NaN-repair settings.

    Returns:
        A HumanMotion (Z-up AMASS world), ``source_fps`` the file's rate, ``problems`` listing repairs.

    Raises:
        InvalidMotion: unreadable/truncated file, missing keys, wrong widths, T < 2, bad fps, long NaN gaps.
    """
    arrays = read_npz(path, cfg)
    return motion_from_arrays(arrays, source_path=str(Path(path)), target_fps=target_fps, cfg=cfg)

