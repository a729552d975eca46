"""Content hashes of a dataset's column files and ``meta.json`` values (stored at finalize, checked on load).

Each column of ``rows/`` is one raw memmap file (``rows/<key>.memmap``: the tensor's bytes, row after
row), so a column's hash is the hash of its file, read sequentially in ``CHUNK_BYTES`` pieces (bounded
memory for a multi-GB pixel column). SHA-256: with the SHA extensions of current x86 / ARMv8 CPUs it is
the fastest hashlib digest here (1.4 GB/s on one core vs 0.83 for BLAKE2b, 0.67 for MD5, files in the
page cache) and a file read alone runs at ~7.8 GB/s, so verification costs about a second per 1.4 GB.

``meta.json``'s own values (the action statistics the planner de-normalises with, the seed, the counts)
get one SHA-256 per top-level field (:func:`meta_digests`), so an edited field is named, not only
detected; hashing the ~2-5 kB of JSON costs microseconds.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

__all__ = ["ALGORITHM", "CHUNK_BYTES", "column_file", "column_name", "file_digest", "meta_digests"]

ALGORITHM = "sha256"
CHUNK_BYTES = 8 << 20  # 8 MiB: large enough that the per-call overhead is invisible, small in memory


def file_digest(path: str | os.PathLike, algorithm: str = ALGORITHM, chunk_bytes: int = CHUNK_BYTES) -> str:
    """Hex digest of the file's bytes, read in ``chunk_bytes`` pieces (never the whole file at once).

    Examples:
        >>> import tempfile, pathlib
        >>> f = pathlib.Path(tempfile.mkdtemp()) / "x"; _ = f.write_bytes(b"abc")
        >>> file_digest(f)[:16]
        'ba7816bf8f01cfea'
    """
    digest = hashlib.new(algorithm)
    buf = bytearray(chunk_bytes)
    view = memoryview(buf)
    with open(path, "rb", buffering=0) as fh:
        while n := fh.readinto(buf):
            digest.update(view[:n])
    return digest.hexdigest()


def column_name(key: str | tuple[str, ...]) -> str:
    """The ``meta.json`` name of a (possibly nested) TensorDict key: ``("a", "b") -> "a/b"``.

    Flat keys (all the collection and import write) keep their name, so the schema is unchanged.
    """
    return key if isinstance(key, str) else "/".join(key)


def column_file(rows_dir: str | os.PathLike, name: str) -> Path:
    """The memmap file TensorDict writes for column ``name`` under ``rows_dir`` (``<name>.memmap``)."""
    *folders, leaf = name.split("/")
    return Path(rows_dir, *folders, leaf + ".memmap")


def meta_digests(
    meta: dict[str, Any], algorithm: str = ALGORITHM, exclude: tuple[str, ...] = ("checksums",)
) -> dict[str, str]:
    """``{field: hex digest}`` of each top-level ``meta.json`` field but ``exclude`` (the checksums themselves).

    A field's digest is that of its canonical JSON (sorted keys, no spaces): the same value written and
    read back hashes the same (JSON round-trips floats exactly, ``NaN`` included), whatever the file's
    indentation. Call it on the values as parsed from JSON (tuples are lists, keys strings).

    Examples:
        >>> d = meta_digests({"seed": 3, "action_std": [0.5, 1.0], "checksums": {}})
        >>> sorted(d), d == meta_digests({"action_std": [0.5, 1.0], "seed": 3})
        (['action_std', 'seed'], True)
        >>> d["seed"] == meta_digests({"seed": 4})["seed"]
        False
    """
    def digest(value: Any) -> str:
        return hashlib.new(algorithm, json.dumps(value, sort_keys=True, separators=(",", ":")).encode()).hexdigest()

    return {name: digest(value) for name, value in meta.items() if name not in exclude}
