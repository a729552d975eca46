"""Atomic file writes: a file under its final name is always complete, the old version or the new one.

Every writer of a result, log, checkpoint or dataset record goes through :func:`atomic_open` (or one of
the one-call forms below). The content is written to ``<name>.<random>.tmp`` in the destination's own
folder (``os.replace`` is atomic only within one file system), flushed and ``fsync``'ed, and then
renamed over ``<name>``; the folder is ``fsync``'ed too, so the rename itself survives a power loss.
An exception while writing removes the temporary file and leaves the old ``<name>`` untouched; a
process killed while writing leaves only ``<name>.<random>.tmp`` (:func:`remove_stale_temporaries`
deletes those). The random part is created with ``O_EXCL``: two writers of the same name (threads,
processes) never share a temporary file, and the last ``os.replace`` wins.

The temporary file is created with mode ``0o666`` minus the umask, like ``open(path, "w")``:
``tempfile.mkstemp``'s ``0o600`` would make every result readable by its owner only.

* :func:`atomic_write_bytes`, :func:`atomic_write_text`, :func:`atomic_write_json`: one call.
* :func:`atomic_torch_save`: ``torch.save`` into the temporary file.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import secrets
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

__all__ = [
    "atomic_open",
    "atomic_write_bytes",
    "atomic_write_text",
    "atomic_write_json",
    "atomic_torch_save",
    "remove_stale_temporaries",
]

log = logging.getLogger(__name__)

PathLike = str | os.PathLike


def _create_temporary(path: Path) -> tuple[int, Path]:
    """A new, exclusively created ``<name>.<random>.tmp`` beside ``path``: (fd, its path)."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
    for _ in range(100):  # 48 random bits: a collision is already improbable, O_EXCL makes it harmless
        tmp = path.with_name(f"{path.name}.{secrets.token_hex(6)}.tmp")
        try:
            return os.open(tmp, flags, 0o666), tmp
        except FileExistsError:
            continue
    raise FileExistsError(f"could not create a temporary file for {path}")


def _fsync_directory(directory: Path) -> None:
    # Makes the rename durable. Not every platform / file system can open or fsync a directory: then
    # the file's own fsync is what we have.
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_open(path: PathLike) -> Iterator[IO[bytes]]:
    """Open a binary file that replaces ``path`` when the ``with`` block ends without an exception.

    The parent folder is created if missing. Inside the block ``path`` still holds its old content (if
    any); on an exception the temporary file is removed and the exception propagates.

    Example:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     p = Path(tmp) / "out" / "a.bin"
        ...     with atomic_open(p) as f:
        ...         _ = f.write(b"abc")
        ...     p.read_bytes(), sorted(x.name for x in p.parent.iterdir())
        (b'abc', ['a.bin'])
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = _create_temporary(path)
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:  # KeyboardInterrupt too: never leave the temporary file behind
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    _fsync_directory(path.parent)


def atomic_write_bytes(path: PathLike, data: bytes) -> Path:
    """Atomically write ``data`` to ``path``; returns the path."""
    with atomic_open(path) as f:
        f.write(data)
    return Path(path)


def atomic_write_text(path: PathLike, text: str, *, encoding: str = "utf-8") -> Path:
    """Atomically write ``text`` (no newline translation) to ``path``; returns the path.

    Example:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     p = atomic_write_text(Path(tmp) / "a.txt", "old")
        ...     _ = atomic_write_text(p, "new")
        ...     p.read_text()
        'new'
    """
    return atomic_write_bytes(path, text.encode(encoding))


def atomic_write_json(path: PathLike, obj: Any, **dumps_kwargs) -> Path:
    """Atomically write ``json.dumps(obj, **dumps_kwargs)`` plus a final newline; returns the path.

    Example:
        >>> import tempfile
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     p = atomic_write_json(Path(tmp) / "a.json", {"b": [1, 2]}, indent=1)
        ...     json.loads(p.read_text())
        {'b': [1, 2]}
    """
    return atomic_write_text(path, json.dumps(obj, **dumps_kwargs) + "\n")


def atomic_torch_save(obj: Any, path: PathLike) -> Path:
    """Atomically ``torch.save(obj, path)``; returns the path.

    Example:
        >>> import tempfile, torch
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     p = atomic_torch_save({"w": torch.ones(2)}, Path(tmp) / "ck.pt")
        ...     torch.load(p, weights_only=True)["w"].tolist()
        [1.0, 1.0]
    """
    import torch  # only this writer needs it

    with atomic_open(path) as f:
        torch.save(obj, f)
    return Path(path)


def remove_stale_temporaries(path: PathLike) -> list[Path]:
    """Delete the ``<name>.<random>.tmp`` files that processes killed while writing ``path`` left.

    Call it only where no other process is writing ``path`` at the same time (e.g. when a run starts).
    """
    path = Path(path)
    if not path.parent.is_dir():
        return []
    removed = []
    for tmp in path.parent.glob(path.name + ".*.tmp"):
        tmp.unlink(missing_ok=True)
        removed.append(tmp)
    if removed:
        log.info("removed %d stale temporary file(s) of %s", len(removed), path)
    return removed
