"""One writer per folder: an exclusive advisory lock on a run or dataset folder.

A training run appends to ``metrics.csv`` and replaces ``checkpoint.pt`` / ``model.pt``; a collection
writes shards and ``meta.json``. Two processes doing either in one folder interleave their rows and
overwrite each other's files (two identical runs started at once left 44 duplicated steps in
``metrics.csv``). :class:`FolderLock` takes ``fcntl.flock(LOCK_EX)`` on ``<folder>/.lock`` and writes the
holder's pid, host and purpose into it, so a second writer is refused with a message naming the holder.

The kernel drops the lock when the holder's file descriptor closes, so a process that dies (``kill -9``
included) never leaves a stale lock: the file stays, the lock does not. The lock file is never deleted
(deleting it would let a second process lock a new file while the first still holds the old one).
Locks are per open file, so one process locking the same folder twice is refused as well.

Example:
    >>> import tempfile
    >>> folder = tempfile.mkdtemp()
    >>> with FolderLock(folder, "training"):
    ...     try:
    ...         FolderLock(folder, "training").acquire()
    ...     except FolderLockedError as err:
    ...         print("refused:", "in use by process" in str(err))
    refused: True
    >>> with FolderLock(folder, "training"):  # released on exit
    ...     pass
"""

from __future__ import annotations

import json
import os
import socket
import time
from pathlib import Path

try:
    import fcntl
except ImportError:  # Windows: no flock; the lock is then a no-op (logged once in acquire)
    fcntl = None

__all__ = ["FolderLock", "FolderLockedError", "LOCK_FILE"]

LOCK_FILE = ".lock"


class FolderLockedError(RuntimeError):
    """Another process (named in the message) holds the folder's lock."""


class FolderLock:
    """Exclusive lock on ``folder`` (created if missing) for the lifetime of this object's acquisition.

    Args:
        folder: the run or dataset folder.
        purpose: what the holder does there (``"training"``, ``"collection"``): written into the lock
            file and shown to a refused second writer.
    """

    def __init__(self, folder: str | os.PathLike, purpose: str):
        self.folder = Path(folder)
        self.purpose = str(purpose)
        self.path = self.folder / LOCK_FILE
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> "FolderLock":
        """Take the lock or raise :class:`FolderLockedError` (at once: never waits)."""
        if self._fd is not None:
            return self
        self.folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        if fcntl is None:
            import logging

            logging.getLogger(__name__).warning("no fcntl on this platform: %s is not locked", self.folder)
            self._fd = fd
            return self
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_holder(fd)
            os.close(fd)
            raise FolderLockedError(
                f"{self.folder} is in use by process {holder.get('pid', '?')} on {holder.get('host', '?')} "
                f"({holder.get('purpose', '?')} since {holder.get('since', '?')}): one writer per folder. Wait for "
                f"it to finish, stop it, or use another folder") from None
        record = {"pid": os.getpid(), "host": socket.gethostname(), "purpose": self.purpose,
                  "since": time.strftime("%Y-%m-%d %H:%M:%S")}
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(record) + "\n").encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        """Drop the lock (the file stays; see the module docstring)."""
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        if fcntl is not None:
            fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)

    def __enter__(self) -> "FolderLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()

    def __del__(self):  # a lock object dropped without release(): close the descriptor (drops the lock)
        if self._fd is not None:
            try:
                os.close(self._fd)
            except OSError:
                pass


def _read_holder(fd: int) -> dict:
    try:
        data = os.pread(fd, 4096, 0).decode(errors="replace").strip()
        return json.loads(data) if data else {}
    except (OSError, ValueError):
        return {}
