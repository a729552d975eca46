"""Compressed frame storage: zstd over chunks of consecutive frames of one episode.

A dataset's ``"pixels"`` column (uint8 ``[N, H, W, 3]``) is stored either raw (a memmap in ``rows/``,
150 KB per 224 px frame) or, the default for new datasets, compressed (:class:`PixelStorage`): the rows
of each episode are cut into chunks of ``chunk_frames`` consecutive frames (a chunk never spans two
episodes), each chunk is one zstd frame, and the chunks are concatenated into one file::

    frames/
      pixels.zst     zstd frames, back to back, in row order
      index.npy      int64 [C + 1, 2]: (first row, first byte) of chunk c; the last row is (N, file size)

A read of rows ``r`` finds each row's chunk with a binary search of the first rows, decodes every
needed chunk once and copies the rows out. The codec is lossless, so a clip read from a compressed
dataset is bit-identical to the raw one (tests/data/test_frames.py).

Why zstd, one frame per chunk, level 3 (docs/data.md has the measured table): on every env it is
<= 16 % of raw at 64 px and <= 5 % at 224 px per frame, decodes at tens of thousands of 64 px frames per
second on one core, and releases the GIL while it decodes, so threads decode in parallel. With
``chunk_frames = 1`` a training clip (4 frames, 5 rows apart) decodes exactly its 4 frames; larger chunks
compress ~2x better (one chunk holds similar frames) but decode frames the clip skips.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

__all__ = ["PixelStorage", "RAW", "ZSTD", "CompressedFrames", "chunk_starts", "encode_frames", "save_frames",
           "write_frames", "concat_frames", "frames_nbytes", "FRAMES_DIR", "FRAME_FILES"]

FRAMES_DIR = "frames"
BLOB = "pixels.zst"
INDEX = "index.npy"
FRAME_FILES = (BLOB, INDEX)
CODECS = ("raw", "zstd")
DEFAULT_ENV = "ANISO_RL_PIXEL_STORAGE"


@dataclass(frozen=True)
class PixelStorage:
    """How a dataset stores its frames: ``codec`` ``"raw"`` (memmap) or ``"zstd"`` (compressed chunks).

    Args:
        codec: ``"zstd"`` (default for new datasets) or ``"raw"``.
        level: zstd compression level, 1..22 (3: zstd's default; 19 is ~15 % smaller and ~20x slower to
            write, docs/data.md).
        chunk_frames: frames per chunk, >= 1 (1: a clip read decodes only its frames).

    Examples:
        >>> PixelStorage.from_json({"codec": "zstd", "level": 3, "chunk_frames": 1}) == ZSTD
        True
        >>> PixelStorage.parse("raw").compressed
        False
    """

    codec: str = "zstd"
    level: int = 3
    chunk_frames: int = 1

    def __post_init__(self) -> None:
        if self.codec not in CODECS:
            raise ValueError(f"pixel storage codec must be one of {CODECS}, got {self.codec!r}")
        for name, low, high in (("level", 1, 22), ("chunk_frames", 1, None)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low or (high and value > high):
                bound = f"in {low}..{high}" if high else f">= {low}"
                raise ValueError(f"pixel storage {name} must be an integer {bound}, got {value!r}")

    @property
    def compressed(self) -> bool:
        return self.codec != "raw"

    def to_json(self) -> dict[str, Any]:
        return {"codec": "raw"} if not self.compressed else \
            {"codec": self.codec, "level": self.level, "chunk_frames": self.chunk_frames}

    @classmethod
    def from_json(cls, record: dict[str, Any] | None) -> "PixelStorage":
        """The storage a ``meta.json`` / plan records; ``None`` (datasets before format 4): raw."""
        if record is None:
            return RAW
        if not isinstance(record, dict) or "codec" not in record:
            raise ValueError(f"not a pixel storage record: {record!r:.120}")
        return cls(**record)

    @classmethod
    def parse(cls, value: "PixelStorage | str | dict | None") -> "PixelStorage":
        """A storage from a name (``"zstd"``, ``"raw"``), a record, an instance or ``None``: the default,
        zstd, or the name in the environment variable ``ANISO_RL_PIXEL_STORAGE`` (how the test suite runs
        on raw datasets: ``ANISO_RL_PIXEL_STORAGE=raw python -m pytest``)."""
        if value is None:
            default = os.environ.get(DEFAULT_ENV)
            return ZSTD if not default else cls.parse(default)
        if isinstance(value, PixelStorage):
            return value
        if isinstance(value, str):
            return RAW if value == "raw" else cls(codec=value)
        if isinstance(value, dict) or hasattr(value, "keys"):
            return cls.from_json(dict(value))
        raise TypeError(f"pixel storage must be a name, a record or a PixelStorage, got {type(value).__name__}")


RAW = PixelStorage(codec="raw")
ZSTD = PixelStorage()


def chunk_starts(episode: np.ndarray | torch.Tensor, chunk_frames: int) -> np.ndarray:
    """First row of every chunk: at each episode start, then every ``chunk_frames`` rows inside it.

    Examples:
        >>> chunk_starts(np.array([0, 0, 0, 1, 1]), 2).tolist()
        [0, 2, 3]
    """
    episode = np.asarray(episode)
    n = episode.shape[0]
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    first = np.flatnonzero(np.r_[True, episode[1:] != episode[:-1]])
    lengths = np.diff(np.r_[first, n])
    starts = [f + np.arange(0, length, chunk_frames) for f, length in zip(first, lengths)]
    return np.concatenate(starts).astype(np.int64)


def encode_frames(pixels: torch.Tensor | np.ndarray, episode: torch.Tensor | np.ndarray,
                  storage: PixelStorage) -> tuple[list[bytes], np.ndarray]:
    """Compress ``pixels`` uint8 ``[n, H, W, C]`` chunk by chunk: ``(blobs [C], index int64 [C + 1, 2])``.

    ``episode`` ``[n]`` gives the chunk boundaries (a chunk never spans two episodes); ``index`` holds
    each chunk's (first row, first byte) and the end ``(n, total bytes)``. In memory, so the caller can
    check the disk for the compressed size before writing (a 50-episode shard of 224 px PushT: ~2.3 GB
    raw, ~50 MB compressed).
    """
    import zstandard

    pixels = np.ascontiguousarray(np.asarray(pixels))
    if pixels.dtype != np.uint8 or pixels.ndim != 4:
        raise ValueError(f"frames must be uint8 [n, H, W, C], got {pixels.dtype} {list(pixels.shape)}")
    if not storage.compressed:
        raise ValueError("encode_frames needs a compressed storage, got codec 'raw'")
    starts = chunk_starts(episode, storage.chunk_frames)
    bounds = np.r_[starts, pixels.shape[0]].astype(np.int64)
    compressor = zstandard.ZstdCompressor(level=storage.level)
    blobs = [compressor.compress(pixels[bounds[c]:bounds[c + 1]].tobytes()) for c in range(len(starts))]
    offsets = np.r_[0, np.cumsum([len(b) for b in blobs], dtype=np.int64)].astype(np.int64)
    return blobs, np.stack([bounds, offsets], axis=1)


def save_frames(folder: str | os.PathLike, blobs: list[bytes], index: np.ndarray) -> None:
    """Write :func:`encode_frames`' output as ``folder/pixels.zst`` + ``folder/index.npy``. The caller
    makes the folder's appearance atomic (a shard is renamed into place when written)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / BLOB, "wb") as f:
        for blob in blobs:
            f.write(blob)
    np.save(folder / INDEX, index)


def write_frames(folder: str | os.PathLike, pixels: torch.Tensor | np.ndarray, episode: torch.Tensor | np.ndarray,
                 storage: PixelStorage) -> int:
    """:func:`encode_frames` then :func:`save_frames`; returns the compressed bytes written."""
    blobs, index = encode_frames(pixels, episode, storage)
    save_frames(folder, blobs, index)
    return int(index[-1, 1])


def frames_nbytes(folder: str | os.PathLike) -> int:
    """The compressed bytes of a frame folder (its ``index.npy`` end offset)."""
    return int(np.load(Path(folder) / INDEX)[-1, 1])


def concat_frames(parts: list[Path], out: Path) -> None:
    """Concatenate the frame folders ``parts`` (shards in row order) into ``out`` (streamed copy)."""
    out.mkdir(parents=True, exist_ok=True)
    indices, row0, byte0 = [], 0, 0
    with open(out / BLOB, "wb") as f:
        for part in parts:
            index = np.load(part / INDEX)
            with open(part / BLOB, "rb") as src:
                while block := src.read(8 << 20):
                    f.write(block)
            indices.append(index[:-1] + [row0, byte0])
            row0, byte0 = row0 + int(index[-1, 0]), byte0 + int(index[-1, 1])
    indices.append(np.array([[row0, byte0]], dtype=np.int64))
    np.save(out / INDEX, np.concatenate(indices).astype(np.int64))


class CompressedFrames:
    """Random access to a compressed ``"pixels"`` column, as uint8 ``[N, H, W, 3]`` tensors.

    Indexing with an int, a slice, a list / array / LongTensor of rows, or ``index_select(0, rows)``
    (the call :class:`~aniso_rl.data.replay.ClipTransform` makes) returns a new uint8 tensor; each chunk
    is decoded once per call. Reads are thread-safe; with ``threads > 1`` a call of at least
    ``64 * threads`` chunks is decoded by that many threads (zstd releases the GIL). Picklable (the file
    is re-mapped in the new process), so TorchRL's replay workers can hold it.

    Args:
        folder: the ``frames/`` folder of a dataset.
        frame_shape: ``(H, W, C)``.
        threads: decoder threads for large reads (>= 1).

    Examples:
        >>> import tempfile, numpy as np
        >>> px = np.random.default_rng(0).integers(0, 255, (6, 4, 4, 3), dtype=np.uint8)
        >>> d = tempfile.mkdtemp()
        >>> _ = write_frames(d, px, np.array([0, 0, 0, 1, 1, 1]), ZSTD)
        >>> frames = CompressedFrames(d, (4, 4, 3))
        >>> frames.shape, bool((frames[[5, 0]].numpy() == px[[5, 0]]).all())
        (torch.Size([6, 4, 4, 3]), True)
    """

    dtype = torch.uint8

    def __init__(self, folder: str | os.PathLike, frame_shape: tuple[int, ...], threads: int = 1) -> None:
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
            raise ValueError(f"threads must be an integer >= 1, got {threads!r}")
        self.folder = Path(folder)
        self.frame_shape = tuple(int(s) for s in frame_shape)
        self.threads = threads
        index = np.load(self.folder / INDEX)
        self._first_row = np.ascontiguousarray(index[:, 0])
        self._offset = np.ascontiguousarray(index[:, 1])
        self._per_frame = bool(np.array_equal(self._first_row, np.arange(len(self._first_row))))
        self._open()

    def _open(self) -> None:
        size = int(self._offset[-1])
        self._blob = np.memmap(self.folder / BLOB, dtype=np.uint8, mode="r", shape=(size,)) if size else \
            np.zeros(0, np.uint8)
        self._view = memoryview(np.asarray(self._blob))  # slicing a memoryview is ~10x cheaper than a memmap
        self._local = threading.local()
        self._pool: ThreadPoolExecutor | None = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        for name in ("_blob", "_view", "_local", "_pool"):
            state.pop(name)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._open()

    def with_threads(self, threads: int) -> "CompressedFrames":
        """A reader of the same files decoding large reads with ``threads`` threads."""
        return CompressedFrames(self.folder, self.frame_shape, threads=threads)

    def __len__(self) -> int:
        return int(self._first_row[-1])

    @property
    def shape(self) -> torch.Size:
        return torch.Size([len(self), *self.frame_shape])

    @property
    def num_chunks(self) -> int:
        return len(self._first_row) - 1

    def __repr__(self) -> str:
        return f"CompressedFrames({str(self.folder)!r}, shape={list(self.shape)}, chunks={self.num_chunks})"

    def _decompressor(self):
        import zstandard

        d = getattr(self._local, "d", None)
        if d is None:
            d = self._local.d = zstandard.ZstdDecompressor()
        return d

    def _decode(self, chunk: int) -> np.ndarray:
        raw = self._decompressor().decompress(self._view[int(self._offset[chunk]):int(self._offset[chunk + 1])])
        return np.frombuffer(raw, dtype=np.uint8).reshape(-1, *self.frame_shape)

    def _rows(self, key) -> np.ndarray:
        n = len(self)
        if isinstance(key, slice):
            return np.arange(n, dtype=np.int64)[key]
        rows = np.asarray(key.cpu() if isinstance(key, torch.Tensor) else key)
        if rows.dtype == bool or rows.dtype.kind not in "iu":
            raise IndexError(f"frames are indexed by integer rows, got {rows.dtype}")
        rows = rows.astype(np.int64)
        bad = (rows < -n) | (rows >= n)
        if bad.any():
            raise IndexError(f"row {int(rows[bad][0])} is out of range for {n} frames")
        return np.where(rows < 0, rows + n, rows)

    def gather(self, rows) -> torch.Tensor:
        """uint8 ``[*rows.shape, H, W, C]``: the frames at ``rows`` (ints, negative from the end)."""
        rows = self._rows(rows)
        flat = rows.reshape(-1)
        out = np.empty((flat.size, *self.frame_shape), dtype=np.uint8)
        if flat.size == 0:
            pass
        elif self._per_frame:  # one zstd frame per row: decode each requested row straight into place
            starts, ends = self._offset[flat].tolist(), self._offset[flat + 1].tolist()

            def fill(lo: int, hi: int) -> None:
                decompress, blob = self._decompressor().decompress, self._view
                for i in range(lo, hi):
                    out[i] = np.frombuffer(decompress(blob[starts[i]:ends[i]]),
                                           dtype=np.uint8).reshape(self.frame_shape)

            self._run(fill, flat.size)
        else:  # each needed chunk decoded once, its rows copied out
            chunks = np.searchsorted(self._first_row, flat, side="right") - 1
            unique, inverse = np.unique(chunks, return_inverse=True)
            positions = np.argsort(inverse, kind="stable")  # the output rows of each chunk, grouped
            groups = np.searchsorted(inverse[positions], np.arange(len(unique) + 1))

            def fill(lo: int, hi: int) -> None:
                for u in range(lo, hi):
                    chunk = int(unique[u])
                    frames, first = self._decode(chunk), self._first_row[chunk]
                    for i in positions[groups[u]:groups[u + 1]]:
                        out[i] = frames[flat[i] - first]

            self._run(fill, len(unique))
        return torch.from_numpy(out).reshape(*rows.shape, *self.frame_shape)

    def _run(self, fill, n: int) -> None:
        """``fill(lo, hi)`` over ``range(n)``, split across the decoder threads when ``n`` is large enough
        to pay for them (zstd releases the GIL while it decodes)."""
        if self.threads == 1 or n < 64 * self.threads:
            fill(0, n)
            return
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.threads, thread_name_prefix="frames")
        bounds = np.linspace(0, n, self.threads + 1).astype(int).tolist()
        list(self._pool.map(fill, bounds[:-1], bounds[1:]))

    def __getitem__(self, key) -> torch.Tensor:
        if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
            return self.gather(np.array([int(key)]))[0]
        if isinstance(key, torch.Tensor) and key.ndim == 0:
            return self.gather(key.reshape(1))[0]
        return self.gather(key)

    def index_select(self, dim: int, index: torch.Tensor) -> torch.Tensor:
        """``torch.index_select`` on dim 0 (the row dim), as a memmapped column allows."""
        if dim != 0:
            raise ValueError(f"CompressedFrames selects along rows (dim 0), got dim={dim}")
        return self.gather(index.reshape(-1))

    def raw_digest(self, algorithm: str = "sha256") -> str:
        """The hex digest of every decoded frame in row order: the checksum the raw uint8 column file of
        the same frames has (decodes everything once, chunk by chunk)."""
        import hashlib

        h = hashlib.new(algorithm)
        for chunk in range(self.num_chunks):
            h.update(self._decode(chunk))
        return h.hexdigest()

    def numpy(self) -> np.ndarray:
        """Every frame, decoded (``N * H * W * C`` bytes of memory)."""
        return self.gather(slice(None)).numpy()
