"""Atomic file writes: a temporary file in the target folder, fsync, then rename. No half-written outputs."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO


_UMASK = os.umask(0)
os.umask(_UMASK)
TEMP_SUFFIX = ".gbcmj-partial"  # temp files end so; a killed run's leftovers are removed by remove_partials


def remove_partials(folder: str | os.PathLike[str]) -> int:
    """Delete temp files left by an interrupted atomic write anywhere under ``folder``; returns the count."""
    n = 0
    for p in Path(folder).rglob(f".*{TEMP_SUFFIX}"):
        with contextlib.suppress(FileNotFoundError):
            p.unlink()
            n += 1
    return n


# Fault injection for the crash-resume tests: with GBC_MJ_KILL_AT_WRITE=N the process SIGKILLs itself during its
# N-th atomic write, after the temporary file is complete and before the rename: the worst moment to die.
_KILL_AT = int(os.environ.get("GBC_MJ_KILL_AT_WRITE", "0") or 0)
_writes = 0


def _maybe_die() -> None:
    global _writes
    _writes += 1
    if _KILL_AT and _writes >= _KILL_AT:
        import signal

        os.kill(os.getpid(), signal.SIGKILL)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success it is renamed onto ``path``, on error removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=TEMP_SUFFIX, dir=path.parent)
    os.fchmod(fd, 0o666 & ~_UMASK)  # mkstemp creates 0600; outputs get the permissions open() would give
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        with open(tmp_path, "rb+") as fh:
            os.fsync(fh.fileno())
        if _KILL_AT:
            _maybe_die()
        os.replace(tmp_path, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_with(path: str | os.PathLike[str], writer: Callable[[IO[bytes]], None]) -> None:
    """Call ``writer(fh)`` on a binary file handle that becomes ``path`` only if it returns normally."""
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        writer(fh)
