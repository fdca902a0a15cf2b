"""An exclusive lock on an output folder, so two runs never write (or clean up) the same files.

The lock is ``DIR/.gbc_mj.lock`` holding the owner's pid, locked with ``flock``: the kernel drops the lock
when its process dies however it dies (SIGKILL, OOM killer), so a lock file left by a dead run is taken over.
Where ``flock`` is unavailable (Windows, some network file systems) the pid in the file decides: a live pid
holds the folder.
"""

from __future__ import annotations

import contextlib
import logging
import os
from pathlib import Path
from types import TracebackType

from gbc_mj.atomic import pid_alive
from gbc_mj.errors import OutputInUse

try:
    import fcntl
except ImportError:  # pragma: no cover - not on POSIX
    fcntl = None  # type: ignore[assignment]

_LOG = logging.getLogger(__name__)

LOCK_NAME = ".gbc_mj.lock"


def _read_pid(fd: int) -> int | None:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        text = os.read(fd, 64).decode("ascii", errors="replace").strip()
        return int(text.split()[0]) if text else None
    except (OSError, ValueError, IndexError):
        return None


class FolderLock:
    """``with FolderLock(out_dir):`` holds ``out_dir`` for this process, or raises :class:`OutputInUse`.

    Forked worker processes inherit the open file and so the lock; only the process that took it releases it
    (and removes the lock file).
    """

    def __init__(self, folder: str | os.PathLike[str]) -> None:
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self._fd: int | None = None
        self._owner = 0
        self.previous_pid: int | None = None  # the dead run whose lock was taken over, if any

    def acquire(self) -> None:
        """Take the lock.

        Raises:
            OutputInUse: a live process holds the folder (the message names its pid).
        """
        self.folder.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            holder = _read_pid(fd)
            try:
                if not self._flock(fd) and holder is not None and holder != os.getpid() and pid_alive(holder):
                    raise BlockingIOError
            except BlockingIOError:
                os.close(fd)
                who = f"pid {holder}" if holder is not None else "another process"
                raise OutputInUse(f"{self.folder}: the output folder is in use by a live gbc-mj run ({who}, "
                                  f"lock file {self.path}); wait for it to finish or pass another --out"
                                  ) from None
            # A run releasing the lock unlinks the file after we opened it: then we hold a lock on a file that
            # is no longer the folder's lock; start again on the new one.
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(self.path))
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        if holder is not None and holder != os.getpid():
            self.previous_pid = holder
            _LOG.info("%s: took over the lock of pid %d, which is no longer running", self.folder, holder)
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, f"{os.getpid()}\n".encode("ascii"))
        self._fd, self._owner = fd, os.getpid()

    @staticmethod
    def _flock(fd: int) -> bool:
        """``flock`` the file; False where the system or file system has none (then the pid decides).

        Raises:
            BlockingIOError: another process holds the lock.
        """
        if fcntl is None:
            return False
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise
        except OSError:  # ENOLCK / EOPNOTSUPP: e.g. some network file systems
            return False
        return True

    def release(self) -> None:
        """Give the folder back (a no-op in a forked child, which does not own the lock)."""
        if self._fd is None or os.getpid() != self._owner:
            return
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()  # while still locked: a waiting run then sees a fresh file (see acquire)
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> FolderLock:
        self.acquire()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.release()
