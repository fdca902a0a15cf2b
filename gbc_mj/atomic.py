"""Atomic file writes: a temporary file in the target folder, fsync, then rename. No half-written outputs.

A temporary file is named ``.<name>.pid<PID>.<random>.gbcmj-partial`` after the process writing it, so
:func:`remove_partials` can tell a dead writer's leftovers from a live run's file in flight and removes only
the former.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import re
import signal
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO

_UMASK = os.umask(0)
os.umask(_UMASK)
TEMP_SUFFIX = ".gbcmj-partial"  # temp files end so; a killed run's leftovers are removed by remove_partials
_TEMP_PID = re.compile(r"\.pid(\d+)\.[^.]*" + re.escape(TEMP_SUFFIX) + "$")


def pid_alive(pid: int) -> bool:
    """Whether a process with this id exists on this machine (a zombie counts as alive)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # it exists, owned by another user
        return True
    except OSError:
        return False
    return True


def temp_writer_pid(path: str | os.PathLike[str]) -> int | None:
    """The pid recorded in a temporary file's name; None for a name without one (written before pids were)."""
    m = _TEMP_PID.search(Path(path).name)
    return int(m.group(1)) if m else None


def remove_partials(folder: str | os.PathLike[str]) -> int:
    """Delete temp files under ``folder`` whose writer is gone; returns the count.

    A temp file whose writer (the pid in its name) is still running belongs to a live run and is left alone,
    whatever folder that run writes into (a nested ``--out``, a shared cache). The calling process's own pid
    counts as gone: it calls this before it writes anything, so such a file is a dead namesake's.
    """
    n = 0
    me = os.getpid()
    for p in Path(folder).rglob(f".*{TEMP_SUFFIX}"):
        pid = temp_writer_pid(p)
        if pid is not None and pid != me and pid_alive(pid):
            continue
        with contextlib.suppress(FileNotFoundError):
            p.unlink()
            n += 1
    return n


# Fault injection for the crash-resume tests: with GBC_MJ_KILL_AT_WRITE=N the process SIGKILLs itself during its
# N-th atomic write, after the temporary file is complete and before the rename: the worst moment to die.
_KILL_AT = int(os.environ.get("GBC_MJ_KILL_AT_WRITE", "0") or 0)
_WRITES = itertools.count(1)  # numbers this process's atomic writes (only counted while _KILL_AT is set)


def _maybe_die() -> None:
    n = next(_WRITES)
    if _KILL_AT and n >= _KILL_AT:
        os.kill(os.getpid(), signal.SIGKILL)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success it is renamed onto ``path``, on error removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.pid{os.getpid()}.", suffix=TEMP_SUFFIX, dir=path.parent)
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
