"""Create TensorDict memmaps so that a full disk raises ``OSError`` instead of killing the process.

``TensorDict.memmap_like`` creates *sparse* files (a 12 MB pixel column occupies 4 KiB until written)
and the rows are then written through ``mmap``. When the disk fills up the kernel cannot back a dirty
page and sends SIGBUS: ``Bus error``, rc 135, no traceback, no message. Two guards:

1. :func:`ensure_free_space` compares ``shutil.disk_usage`` with the bytes about to be written, before
   any of them is, and says how much is needed;
2. :func:`empty_memmap` reserves every file's blocks with ``os.posix_fallocate`` right after creating it,
   so ENOSPC is an ``OSError`` at that call, also when another process fills the disk after the check.
   Filesystems without ``fallocate`` (``EOPNOTSUPP``; glibc emulates it elsewhere) keep guard 1 only.
"""

from __future__ import annotations

import errno
import logging
import os
import shutil
from pathlib import Path

from tensordict import TensorDictBase

logger = logging.getLogger(__name__)

__all__ = ["SPACE_MARGIN_BYTES", "empty_memmap", "ensure_free_space", "memmap_nbytes"]

# Slack on top of the column bytes: the small JSON files (meta.json ~2-5 kB, TensorDict's meta.json
# ~1 kB) and block rounding (< 4 KiB per file, ~10 files) take < 50 kB. A tighter disk is still caught
# by posix_fallocate, this only gives the clearer message first.
SPACE_MARGIN_BYTES = 64 << 10
_NO_FALLOCATE = {errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL}


def memmap_nbytes(td: TensorDictBase) -> int:
    """Bytes the leaves of ``td`` take once written to memmap files (expanded leaves count in full)."""
    return sum(v.numel() * v.element_size() for v in td.values(include_nested=True, leaves_only=True))


def ensure_free_space(directory: str | os.PathLike, needed: int, what: str) -> None:
    """Raise ``OSError(ENOSPC)`` unless ``directory``'s filesystem has ``needed`` bytes (+ a margin) free.

    ``what`` names the write in the message (e.g. ``"the rows of data/tworoom"``).
    """
    free = shutil.disk_usage(directory).free  # f_bavail: what this user may use, not the root reserve
    if free < needed + SPACE_MARGIN_BYTES:
        raise OSError(
            errno.ENOSPC,
            f"not enough free disk space for {what}: it needs {_size(needed + SPACE_MARGIN_BYTES)} "
            f"({_size(needed)} of data + {_size(SPACE_MARGIN_BYTES)} margin) and {_size(free)} are free "
            f"on the filesystem of {directory}; free some space (or choose another directory) and rerun",
        )


def empty_memmap(template: TensorDictBase, prefix: str | os.PathLike) -> TensorDictBase:
    """``template.memmap_like(prefix=prefix)`` with every file's blocks allocated (see the module doc).

    Checks the free space first (:func:`ensure_free_space`). On ENOSPC the half-made ``prefix`` folder
    is removed and ``OSError`` is raised; nothing has been written through ``mmap`` yet, so no SIGBUS.
    """
    prefix = Path(prefix)
    needed = memmap_nbytes(template)
    ensure_free_space(prefix.parent, needed, f"{prefix}")
    try:
        out = template.memmap_like(prefix=prefix)
        for value in out.values(include_nested=True, leaves_only=True):
            _preallocate(Path(value.filename), value.numel() * value.element_size())
    except BaseException:
        shutil.rmtree(prefix, ignore_errors=True)  # give the space back; a partial folder is useless
        raise
    return out


def _preallocate(path: Path, size: int) -> None:
    if size == 0 or not hasattr(os, "posix_fallocate"):  # macOS / Windows: only the free-space check
        return
    fd = os.open(path, os.O_RDWR)
    try:
        os.posix_fallocate(fd, 0, size)
    except OSError as err:
        if err.errno == errno.ENOSPC:
            raise OSError(
                errno.ENOSPC,
                f"no space left on the device while reserving {_size(size)} for {path}; free some space "
                "(or choose another directory) and rerun",
            ) from err
        if err.errno not in _NO_FALLOCATE:
            raise
        logger.debug("posix_fallocate unsupported for %s (%s): relying on the free-space check", path, err)
    finally:
        os.close(fd)


def _size(n: int) -> str:
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.2f} {unit}"
    return f"{n} B"
