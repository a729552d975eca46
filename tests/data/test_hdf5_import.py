"""Import of the LeWM / stable-worldmodel HDF5 layout: round trip, streaming, resume, bad files."""

import sys

import numpy as np
import pytest
import torch

from aniso_rl.data import IncompleteDatasetError, import_lewm_hdf5, load_dataset
from aniso_rl.data import hdf5_import
from aniso_rl.envs.pixels import resize_uint8_pixels

h5py = pytest.importorskip("h5py")

EP_LEN = np.array([6, 3, 9, 1, 5, 8], dtype=np.int32)


def _write_reference(path, chw=False, side=24, ep_len=EP_LEN):
    """A small file in the reference layout: flat rows, ep_len / ep_offset, NaN last actions."""
    rng = np.random.default_rng(0)
    n = int(ep_len.sum())
    offsets = np.concatenate([[0], np.cumsum(ep_len)[:-1]]).astype(np.int64)
    pixels = rng.integers(0, 256, (n, side, side, 3), dtype=np.uint8)
    action = rng.normal(size=(n, 2)).astype(np.float64)
    action[offsets + ep_len - 1] = np.nan
    cols = {
        "pixels": pixels.transpose(0, 3, 1, 2) if chw else pixels,
        "action": action,
        "proprio": rng.normal(size=(n, 4)).astype(np.float32),
        "state": rng.normal(size=(n, 7)),
        "block_angle": rng.normal(size=(n,)),  # an env-specific column
        "terminated": np.zeros(n, dtype=bool),
    }
    with h5py.File(path, "w") as f:
        for k, v in cols.items():
            f.create_dataset(k, data=v, chunks=True)
        f.create_dataset("note", data=np.array([b"x"] * n))  # text column: skipped
        f.create_dataset("ep_len", data=ep_len)
        f.create_dataset("ep_offset", data=offsets)
    return cols, offsets


def test_round_trip(tmp_path):
    cols, offsets = _write_reference(tmp_path / "ref.h5")
    ds = import_lewm_hdf5(tmp_path / "ref.h5", tmp_path / "ds", chunk_rows=7, env_name="pusht", progress=False)
    rows = ds.read()
    assert ds.num_frames == EP_LEN.sum() and ds.num_episodes == len(EP_LEN)
    assert np.array_equal(rows["pixels"].numpy(), cols["pixels"])
    a = rows["action"].numpy()
    assert rows["action"].dtype == torch.float32
    assert np.array_equal(np.isnan(a), np.isnan(cols["action"]))
    np.testing.assert_array_equal(np.nan_to_num(a), np.nan_to_num(cols["action"].astype(np.float32)))
    for key in ("proprio", "state", "block_angle", "terminated"):
        assert np.array_equal(rows[key].numpy(), cols[key]), key
    assert "note" not in rows.keys()
    assert rows["episode"].tolist() == np.repeat(np.arange(len(EP_LEN)), EP_LEN).tolist()
    assert rows["step"].tolist() == np.concatenate([np.arange(k) for k in EP_LEN]).tolist()
    valid = cols["action"][~np.isnan(cols["action"]).any(-1)].astype(np.float32).astype(np.float64)
    np.testing.assert_allclose(ds.meta["action_mean"], valid.mean(0), rtol=1e-9)
    np.testing.assert_allclose(ds.meta["action_std"], valid.std(0), rtol=1e-9)
    assert ds.meta["env_name"] == "pusht" and ds.meta["resolution"] == 24 and ds.meta["policy"] == "imported"


def test_streams_in_bounded_chunks(tmp_path, monkeypatch):
    _write_reference(tmp_path / "ref.h5")
    reads = []
    original = hdf5_import._read_rows

    def spy(ds, offsets, lengths):
        out = original(ds, offsets, lengths)
        reads.append(out.shape[0])
        return out

    monkeypatch.setattr(hdf5_import, "_read_rows", spy)
    import_lewm_hdf5(tmp_path / "ref.h5", tmp_path / "ds", chunk_rows=7, progress=False)
    # whole episodes, about chunk_rows at a time: never more than chunk_rows + one episode
    assert max(reads) < 7 + EP_LEN.max() and max(reads) < EP_LEN.sum()


def test_chw_pixels_and_resize_on_import(tmp_path):
    cols, _ = _write_reference(tmp_path / "ref.h5", chw=True)
    ds = import_lewm_hdf5(tmp_path / "ref.h5", tmp_path / "ds", chunk_rows=5, resolution=16, progress=False)
    hwc = torch.from_numpy(cols["pixels"]).permute(0, 2, 3, 1)
    assert ds.pixels[:].shape == (EP_LEN.sum(), 16, 16, 3)
    assert torch.equal(ds.pixels[:], resize_uint8_pixels(hwc, 16))
    assert ds.meta["resolution"] == 16 and ds.meta["source_resolution"] == 24


def test_interrupted_import_resumes(tmp_path, monkeypatch):
    _write_reference(tmp_path / "ref.h5")
    fresh = import_lewm_hdf5(tmp_path / "ref.h5", tmp_path / "fresh", chunk_rows=7, progress=False)
    calls = {"n": 0}
    original = hdf5_import.write_shard

    def crash_on_third(path, index, rows, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        original(path, index, rows, **kwargs)

    monkeypatch.setattr(hdf5_import, "write_shard", crash_on_third)
    with pytest.raises(KeyboardInterrupt):
        import_lewm_hdf5(tmp_path / "ref.h5", tmp_path / "ds", chunk_rows=7, progress=False)
    with pytest.raises(IncompleteDatasetError):
        load_dataset(tmp_path / "ds")
    calls["n"] = -100  # no more crashes
    ds = import_lewm_hdf5(tmp_path / "ref.h5", tmp_path / "ds", chunk_rows=7, progress=False)
    assert calls["n"] == -100 + len(hdf5_import._episode_groups(np.cumsum(EP_LEN) - EP_LEN, EP_LEN, 7)) - 2
    assert torch.equal(ds.pixels[:], fresh.pixels[:])
    assert torch.equal(ds.rows["episode"], fresh.rows["episode"])


def test_bad_files(tmp_path):
    with pytest.raises(FileNotFoundError):
        import_lewm_hdf5(tmp_path / "missing.h5", tmp_path / "ds")
    with h5py.File(tmp_path / "no_index.h5", "w") as f:
        f.create_dataset("pixels", data=np.zeros((3, 4, 4, 3), np.uint8))
        f.create_dataset("action", data=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="ep_len"):
        import_lewm_hdf5(tmp_path / "no_index.h5", tmp_path / "ds")
    with h5py.File(tmp_path / "overlap.h5", "w") as f:
        f.create_dataset("pixels", data=np.zeros((5, 4, 4, 3), np.uint8))
        f.create_dataset("action", data=np.zeros((5, 2)))
        f.create_dataset("ep_len", data=np.array([3, 3]))
        f.create_dataset("ep_offset", data=np.array([0, 2]))
    with pytest.raises(ValueError, match="overlap"):
        import_lewm_hdf5(tmp_path / "overlap.h5", tmp_path / "ds")
    assert not (tmp_path / "ds").exists()  # nothing half-made for a rejected file


def test_missing_h5py_names_the_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "h5py", None)  # makes `import h5py` raise ImportError
    with pytest.raises(ImportError, match=r"aniso-rl\[hdf5\]"):
        import_lewm_hdf5(tmp_path / "x.h5", tmp_path / "ds")
