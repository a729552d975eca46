"""Dataset storage: atomic completion, resume/refusal rules, statistics, round trips, bad input."""

import json

import numpy as np
import pytest
import torch

from aniso_rl.data.storage import (
    IncompleteDatasetError,
    action_statistics,
    finalize_dataset,
    finished_shards,
    is_complete,
    load_dataset,
    prepare_dataset_dir,
    write_shard,
)

from .helpers import rows_equal, synthetic_rows, write_dataset


def test_action_statistics_skip_nan_rows_and_stream():
    a = torch.randn(101, 3) * torch.tensor([1.0, 2.0, 5.0]) + torch.tensor([0.0, 1.0, -3.0])
    a[::10] = float("nan")
    a[5, 1] = float("nan")  # a row with one NaN is invalid as a whole
    valid = a[torch.isfinite(a).all(-1)].double().numpy()
    mean, std, n = action_statistics(a, chunk_rows=7)  # chunked: must equal the one-shot numbers
    assert n == valid.shape[0] == 101 - 11 - 1
    np.testing.assert_allclose(mean, valid.mean(0), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(std, valid.std(0), rtol=1e-9)


def test_round_trip_and_meta(tmp_path):
    shards = [[5, 7], [3], [9, 2, 4]]
    ds = write_dataset(tmp_path / "ds", shards, meta={"env_name": "synthetic", "resolution": 8})
    firsts = [sum(map(len, shards[:i])) for i in range(len(shards))]
    expected = torch.cat([synthetic_rows(lens, first_episode=f, seed=i) for i, (lens, f) in enumerate(zip(shards, firsts))])
    assert rows_equal(ds.read(), expected)
    assert ds.num_frames == 30 and ds.num_episodes == 6
    meta = json.loads((tmp_path / "ds" / "meta.json").read_text())
    assert meta["num_frames"] == 30 and meta["num_episodes"] == 6 and meta["resolution"] == 8
    assert meta["num_valid_actions"] == 30 - 6
    mean, std, _ = action_statistics(expected["action"])
    assert meta["action_mean"] == mean and meta["action_std"] == std
    assert meta["columns"]["pixels"] == {"dtype": "uint8", "shape": [8, 8, 3]}
    assert not (tmp_path / "ds" / "_shards").exists()  # shards are removed once complete
    ids, offsets, lengths = ds.episode_bounds()
    assert ids.tolist() == list(range(6)) and lengths.tolist() == [5, 7, 3, 9, 2, 4]
    assert offsets.tolist() == [0, 5, 12, 15, 24, 26]
    assert rows_equal(ds.episode(3), expected[15:24])


def test_loaded_rows_are_copy_on_write(tmp_path):
    ds = write_dataset(tmp_path / "ds", [[4, 4]], pixel_storage="raw")  # compressed frames are read-only
    ds.rows["pixels"][0] = 0
    ds.rows["action"][1] = 123.0
    again = load_dataset(tmp_path / "ds")
    assert again.rows["action"][1, 0] != 123.0
    assert rows_equal(again.read(), synthetic_rows([4, 4]))


def test_missing_dataset_raises(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_dataset(tmp_path / "nope")


def test_partial_dataset_never_loads(tmp_path):
    path = tmp_path / "ds"
    prepare_dataset_dir(path, {"kind": "synthetic"})
    write_shard(path, 0, synthetic_rows([3, 4]))
    with pytest.raises(IncompleteDatasetError, match="resume"):
        load_dataset(path)
    # asking to finalize with a shard missing is refused too, and leaves nothing loadable
    with pytest.raises(IncompleteDatasetError, match=r"\[1\]"):
        finalize_dataset(path, 2, {})
    assert not is_complete(path)
    with pytest.raises(IncompleteDatasetError):
        load_dataset(path)


def test_complete_marker_is_required_even_with_all_files(tmp_path):
    path = tmp_path / "ds"
    write_dataset(path, [[3, 3]])
    (path / "COMPLETE").unlink()  # e.g. a crash between writing meta.json and the marker
    with pytest.raises(IncompleteDatasetError):
        load_dataset(path)


def test_inconsistent_meta_is_detected(tmp_path):
    path = tmp_path / "ds"
    write_dataset(path, [[3, 3]])
    meta = json.loads((path / "meta.json").read_text())
    meta["num_frames"] = 7
    (path / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(IncompleteDatasetError, match="7 frames"):
        load_dataset(path)


def test_half_written_shards_are_not_finished_and_get_cleaned(tmp_path):
    path = tmp_path / "ds"
    prepare_dataset_dir(path, {"kind": "synthetic"})
    write_shard(path, 0, synthetic_rows([3]))
    (path / "_shards" / "shard_00001.tmp").mkdir()  # what a kill during write_shard leaves
    assert finished_shards(path) == {0}
    assert prepare_dataset_dir(path, {"kind": "synthetic"}) == {0}
    assert not (path / "_shards" / "shard_00001.tmp").exists()


def test_rerun_rules_resume_refuse_overwrite(tmp_path):
    path = tmp_path / "ds"
    plan = {"kind": "synthetic", "seed": 0}
    assert prepare_dataset_dir(path, plan) == set()
    write_shard(path, 0, synthetic_rows([3]))
    assert prepare_dataset_dir(path, dict(plan)) == {0}  # same plan: resume
    with pytest.raises(FileExistsError, match="seed: 0 -> 1"):
        prepare_dataset_dir(path, {"kind": "synthetic", "seed": 1})
    assert finished_shards(path) == {0}  # the refusal deleted nothing
    assert prepare_dataset_dir(path, {"kind": "synthetic", "seed": 1}, overwrite=True) == set()
    assert finished_shards(path) == set()


def test_complete_dataset_with_same_plan_is_left_alone(tmp_path):
    path = tmp_path / "ds"
    prepare_dataset_dir(path, {"kind": "x"})
    write_shard(path, 0, synthetic_rows([2]))
    finalize_dataset(path, 1, {}, plan={"kind": "x"})
    assert prepare_dataset_dir(path, {"kind": "x"}) is None  # nothing to do
    assert is_complete(path) and load_dataset(path).num_frames == 2
    with pytest.raises(FileExistsError, match="complete"):
        prepare_dataset_dir(path, {"kind": "y"})
    assert is_complete(path)


def test_never_clears_a_foreign_directory(tmp_path):
    (tmp_path / "precious.txt").write_text("keep me")
    with pytest.raises(FileExistsError, match="not a dataset"):
        prepare_dataset_dir(tmp_path, {"kind": "synthetic"}, overwrite=True)
    assert (tmp_path / "precious.txt").read_text() == "keep me"


def test_a_dangling_symlink_on_the_path_is_named(tmp_path):
    (tmp_path / "data").symlink_to(tmp_path / "gone")  # e.g. a data/ link to a checkout that was removed
    with pytest.raises(FileNotFoundError, match="data is a symbolic link to .*gone, which does not exist"):
        prepare_dataset_dir(tmp_path / "data" / "tworoom", {"kind": "synthetic"})
    assert not (tmp_path / "gone").exists()


def test_finalize_rejects_episodes_out_of_order(tmp_path):
    path = tmp_path / "ds"
    prepare_dataset_dir(path, {"kind": "synthetic"})
    write_shard(path, 0, synthetic_rows([3], first_episode=5))
    write_shard(path, 1, synthetic_rows([3], first_episode=2))
    with pytest.raises(ValueError, match="non-decreasing"):
        finalize_dataset(path, 2, {})
    assert not is_complete(path)


def test_write_shard_needs_flat_rows(tmp_path):
    prepare_dataset_dir(tmp_path / "ds", {"kind": "synthetic"})
    with pytest.raises(ValueError, match="one batch dim"):
        write_shard(tmp_path / "ds", 0, synthetic_rows([4]).reshape(2, 2))
