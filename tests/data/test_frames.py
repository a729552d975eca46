"""Compressed frame storage: lossless round trips, chunking, both formats side by side, damage, bad input."""

import errno
import pickle
import shutil

import numpy as np
import pytest
import torch

from aniso_rl.data import (
    CompressedFrames, CorruptDatasetError, PixelStorage, collect_dataset, load_dataset, make_clip_replay_buffer,
    verify_dataset,
)
from aniso_rl.data.frames import ZSTD, chunk_starts, write_frames
from aniso_rl.data.storage import finalize_dataset, finished_shards, is_complete, prepare_dataset_dir, write_shard
from aniso_rl.training.model_file import dataset_identity

from . import fake_env
from .helpers import rows_equal, synthetic_rows, write_dataset


@pytest.fixture(scope="module")
def both_formats(tmp_path_factory):
    """The same 12 fake-env episodes collected raw and compressed."""
    name = f"{fake_env.__name__}:{fake_env.FAKE_ENV_ID}"
    root = tmp_path_factory.mktemp("formats")
    kwargs = dict(episodes=12, resolution=16, workers=1, seed=0, policy=fake_env.make_fake_policy, progress=False)
    return (collect_dataset(name, root / "raw", pixel_storage="raw", **kwargs),
            collect_dataset(name, root / "zstd", pixel_storage="zstd", **kwargs))


def test_a_compressed_collection_holds_the_raw_collections_rows_bit_for_bit(both_formats):
    raw, packed = both_formats
    assert raw.pixel_storage.codec == "raw" and packed.pixel_storage == ZSTD
    assert "pixels" in raw.rows.keys() and "pixels" not in packed.rows.keys()
    assert isinstance(packed.pixels, CompressedFrames) and (packed.path / "frames" / "pixels.zst").is_file()
    assert rows_equal(raw.read(), packed.read())
    assert rows_equal(raw.episode(3), packed.episode(3))
    # the identity a checkpoint records does not depend on the storage: a recollection in the other one
    # is the same dataset
    assert dataset_identity(raw.meta) == dataset_identity(packed.meta)
    size = (packed.path / "frames" / "pixels.zst").stat().st_size
    assert packed.meta["pixel_storage"]["bytes"] == size < raw.pixels.numel()


def test_clips_sampled_from_either_format_are_identical(both_formats):
    raw, packed = both_formats
    a = make_clip_replay_buffer(raw, num_frames=3, frameskip=2, batch_size=16, seed=7)
    b = make_clip_replay_buffer(packed, num_frames=3, frameskip=2, batch_size=16, seed=7)
    for _ in range(3):
        x, y = a.sample(), b.sample()
        assert torch.equal(x["pixels"], y["pixels"]) and torch.equal(x["action"], y["action"])
        assert torch.equal(x["index"], y["index"])


@pytest.mark.parametrize("chunk_frames", [1, 3, 64])
def test_random_access_equals_the_frames_for_any_chunk_size(tmp_path, chunk_frames):
    rows = synthetic_rows([5, 7, 1, 9], side=6, seed=2)
    pixels, episode = rows["pixels"], rows["episode"]
    storage = PixelStorage(chunk_frames=chunk_frames)
    write_frames(tmp_path, pixels, episode, storage)
    frames = CompressedFrames(tmp_path, (6, 6, 3))
    # episodes of 5, 7, 1, 9 rows: ceil(length / chunk_frames) chunks each
    assert frames.num_chunks == len(chunk_starts(episode, chunk_frames)) == {1: 22, 3: 9, 64: 4}[chunk_frames]
    index = torch.tensor([[21, 0], [5, 5], [12, -1]])
    assert torch.equal(frames[index], pixels[index % 22])  # shapes kept, repeats and negative rows
    assert torch.equal(frames[3:15:4], pixels[3:15:4]) and torch.equal(frames[7], pixels[7])
    assert torch.equal(frames.index_select(0, torch.tensor([4, 13])), pixels[[4, 13]])
    assert torch.equal(torch.from_numpy(frames.numpy()), pixels)


def test_chunks_never_span_two_episodes():
    episode = np.array([0, 0, 0, 0, 0, 1, 1, 2])
    starts = chunk_starts(episode, 2)
    assert starts.tolist() == [0, 2, 4, 5, 7]
    ends = np.r_[starts[1:], len(episode)] - 1
    assert (episode[starts] == episode[ends]).all()


def test_threads_and_pickling_give_the_same_frames(tmp_path):
    rows = synthetic_rows([300, 400], side=4, seed=3)
    write_frames(tmp_path, rows["pixels"], rows["episode"], ZSTD)
    one = CompressedFrames(tmp_path, (4, 4, 3))
    four = CompressedFrames(tmp_path, (4, 4, 3), threads=4)
    index = torch.randperm(700, generator=torch.Generator().manual_seed(0))
    assert torch.equal(four[index], one[index]) and torch.equal(one[index], rows["pixels"][index])
    clone = pickle.loads(pickle.dumps(four))  # how a spawned worker gets it: the file is mapped again
    assert torch.equal(clone[index[:50]], rows["pixels"][index[:50]])


def test_a_complete_raw_dataset_is_used_as_it_is_by_a_compressed_collection(both_formats):
    raw, _ = both_formats
    name = f"{fake_env.__name__}:{fake_env.FAKE_ENV_ID}"
    again = collect_dataset(name, raw.path, episodes=12, resolution=16, workers=1, seed=0,
                            policy=fake_env.make_fake_policy, progress=False, pixel_storage="zstd")
    assert again.pixel_storage.codec == "raw" and rows_equal(again.read(), raw.read())


def test_shards_of_two_storages_are_refused(tmp_path):
    path = tmp_path / "ds"
    prepare_dataset_dir(path, {"kind": "synthetic"})
    write_shard(path, 0, synthetic_rows([4]), pixel_storage="zstd")
    write_shard(path, 1, synthetic_rows([3], first_episode=1), pixel_storage="raw")
    with pytest.raises(ValueError, match="store their pixels differently"):
        finalize_dataset(path, 2, {})
    assert not is_complete(path)


def test_a_full_disk_at_finalize_is_an_oserror_and_keeps_the_shards(tmp_path, monkeypatch):
    path = tmp_path / "ds"
    prepare_dataset_dir(path, {"kind": "synthetic"})
    parts = [synthetic_rows([6, 5], seed=0), synthetic_rows([7], first_episode=2, seed=1)]
    for i, rows in enumerate(parts):
        write_shard(path, i, rows, pixel_storage="zstd")
    real = shutil.disk_usage
    monkeypatch.setattr(shutil, "disk_usage", lambda p: type(real(p))(1 << 30, 0, 1000))
    with pytest.raises(OSError, match="not enough free disk space for the frames of") as info:
        finalize_dataset(path, 2, {})
    assert info.value.errno == errno.ENOSPC
    assert not is_complete(path) and not (path / "frames.tmp").exists() and finished_shards(path) == {0, 1}
    monkeypatch.undo()
    assert rows_equal(finalize_dataset(path, 2, {}).read(), torch.cat(parts))


def test_a_changed_frame_index_is_detected(tmp_path):
    ds = write_dataset(tmp_path / "ds", [[5, 7], [3]], pixel_storage="zstd")
    index = np.load(ds.path / "frames" / "index.npy")
    index[3, 1] += 1  # a chunk boundary moved by one byte: decodes garbage or fails
    np.save(ds.path / "frames" / "index.npy", index)
    with pytest.raises(CorruptDatasetError, match=r"'pixels' \(frames/index.npy: sha256"):
        verify_dataset(ds.path)
    (ds.path / "frames" / "pixels.zst").unlink()
    with pytest.raises(CorruptDatasetError, match="frames/pixels.zst is missing"):
        load_dataset(ds.path, verify=False)


def test_the_hdf5_import_writes_compressed_frames(tmp_path, monkeypatch):
    h5py = pytest.importorskip("h5py")
    monkeypatch.delenv("ANISO_RL_PIXEL_STORAGE", raising=False)  # the library's own default
    from aniso_rl.data import import_lewm_hdf5

    rows = synthetic_rows([4, 6], side=8, seed=5)
    with h5py.File(tmp_path / "ref.h5", "w") as f:
        f.create_dataset("pixels", data=rows["pixels"].numpy())
        f.create_dataset("action", data=rows["action"].numpy())
        f.create_dataset("ep_len", data=np.array([4, 6]))
        f.create_dataset("ep_offset", data=np.array([0, 4]))
    ds = import_lewm_hdf5(tmp_path / "ref.h5", tmp_path / "ds", progress=False)
    assert ds.pixel_storage == ZSTD and torch.equal(ds.pixels[:], rows["pixels"])


@pytest.mark.parametrize("kwargs, match", [
    ({"codec": "lz5"}, "codec must be one of"),
    ({"level": 0}, "level must be an integer in 1..22"),
    ({"level": 3.0}, "level must be an integer"),
    ({"chunk_frames": 0}, "chunk_frames must be an integer >= 1"),
])
def test_bad_storage_arguments_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PixelStorage(**kwargs)


def test_bad_rows_are_refused(tmp_path):
    rows = synthetic_rows([4], side=4)
    write_frames(tmp_path, rows["pixels"], rows["episode"], ZSTD)
    frames = CompressedFrames(tmp_path, (4, 4, 3))
    with pytest.raises(IndexError, match="row 4 is out of range for 4 frames"):
        frames[torch.tensor([0, 4])]
    with pytest.raises(IndexError, match="integer rows"):
        frames[torch.tensor([0.5])]
    with pytest.raises(ValueError, match="dim 0"):
        frames.index_select(1, torch.tensor([0]))
    with pytest.raises(ValueError, match="uint8"):
        write_frames(tmp_path / "f", rows["pixels"].float(), rows["episode"], ZSTD)
