"""Dataset integrity: columns checked against meta.json on load, per-column checksums, old datasets."""

import hashlib
import json
import logging
import re

import pytest
import torch

from aniso_rl.data import CorruptDatasetError, IncompleteDatasetError, load_dataset, verify_dataset

from .helpers import rows_equal, synthetic_rows, write_dataset

COLUMNS = ["pixels", "action", "state", "proprio", "goal_state", "episode", "step"]


@pytest.fixture(params=["zstd", "raw"])
def dataset(tmp_path, request):
    return write_dataset(tmp_path / "ds", [[5, 7], [3]], meta={"env_name": "synthetic", "seed": 3, "resolution": 8},
                         pixel_storage=request.param)


def _file(ds, column):
    """The file holding ``column`` and its name in the error messages."""
    if column == "pixels" and ds.pixel_storage.compressed:
        return ds.path / "frames" / "pixels.zst", "frames/pixels.zst"
    return ds.path / "rows" / f"{column}.memmap", f"rows/{column}.memmap"


def _meta(ds):
    return json.loads((ds.path / "meta.json").read_text())


def _write_meta(ds, meta):
    (ds.path / "meta.json").write_text(json.dumps(meta))


def _flip_byte(file, offset):
    with open(file, "r+b") as fh:
        fh.seek(offset)
        byte = fh.read(1)
        fh.seek(offset)
        fh.write(bytes([byte[0] ^ 0xFF]))


def test_checksums_round_trip(dataset):
    meta = _meta(dataset)
    assert meta["format_version"] == 4 and meta["checksums"]["algorithm"] == "sha256"
    assert sorted(meta["checksums"]["columns"]) == sorted(COLUMNS)
    if dataset.pixel_storage.compressed:  # the frames' files, hashed as written
        for name, digest in meta["checksums"]["frames"].items():
            assert hashlib.sha256((dataset.path / "frames" / name).read_bytes()).hexdigest() == digest
        assert sorted(meta["checksums"]["frames"]) == ["index.npy", "pixels.zst"]
    # one digest per meta.json field but the checksums: the SHA-256 of the value's canonical JSON
    assert sorted(meta["checksums"]["meta"]) == sorted(set(meta) - {"checksums"})
    std = json.dumps(meta["action_std"], sort_keys=True, separators=(",", ":")).encode()
    assert meta["checksums"]["meta"]["action_std"] == hashlib.sha256(std).hexdigest()
    for name, digest in meta["checksums"]["columns"].items():  # the hash of the raw bytes, in either storage
        column = torch.as_tensor(dataset.pixels[:] if name == "pixels" else dataset.rows[name]).contiguous()
        assert hashlib.sha256(column.numpy().tobytes()).hexdigest() == digest
    assert sorted(verify_dataset(dataset.path)) == sorted(COLUMNS)
    expected = torch.cat([synthetic_rows([5, 7], seed=0), synthetic_rows([3], first_episode=2, seed=1)])
    assert rows_equal(load_dataset(dataset.path, verify=True).read(), expected)


def test_deleted_column_file_names_the_column(dataset):
    (dataset.path / "rows" / "action.memmap").unlink()
    with pytest.raises(CorruptDatasetError, match=r"column 'action': rows/action.memmap is missing"):
        load_dataset(dataset.path, verify=False)
    with pytest.raises(IncompleteDatasetError):  # the old except clauses still catch it
        load_dataset(dataset.path)


def test_truncated_column_file_names_the_column_and_sizes(dataset):
    file, _ = _file(dataset, "pixels")
    size = file.stat().st_size
    with open(file, "r+b") as fh:
        fh.truncate(size - 64)
    match = rf"column 'pixels': rows/pixels.memmap has {size - 64} bytes, .* needs {size}"
    if dataset.pixel_storage.compressed:
        match = rf"frames/ holds {size - 64} bytes, its index ends at {size} bytes"
    with pytest.raises(CorruptDatasetError, match=match):
        load_dataset(dataset.path, verify=False)


def test_meta_that_disagrees_with_the_columns(dataset):
    meta = _meta(dataset)
    meta["columns"]["step"]["dtype"] = "int32"  # same rows, half the bytes: caught by the size check
    meta["columns"]["state"]["shape"] = [1, 3]  # same bytes, another shape: caught after loading
    _write_meta(dataset, meta)
    with pytest.raises(CorruptDatasetError, match=r"column 'step': rows/step.memmap has \d+ bytes"):
        load_dataset(dataset.path, verify=False)
    meta["columns"]["step"]["dtype"] = "int64"
    _write_meta(dataset, meta)
    with pytest.raises(CorruptDatasetError, match=r"column 'state' is float64 \[3\], meta.json says float64 \[1, 3\]"):
        load_dataset(dataset.path, verify=False)
    meta["columns"]["state"]["shape"] = [3]
    del meta["columns"]["goal_state"]
    _write_meta(dataset, meta)
    with pytest.raises(CorruptDatasetError, match=r"holds columns \['goal_state'\] that meta.json does not list"):
        load_dataset(dataset.path, verify=False)


@pytest.mark.parametrize("column", ["pixels", "action"])
def test_overwritten_bytes_are_detected(dataset, column):
    file, where = _file(dataset, column)
    _flip_byte(file, file.stat().st_size // 2)
    loaded = load_dataset(dataset.path, verify=False)  # structurally intact: loads without verification
    assert loaded.num_frames == 15
    prefix = "" if where.startswith("frames") else "column "
    match = rf"{prefix}'{column}' \({where}: sha256 .*changed since the dataset was written"
    with pytest.raises(CorruptDatasetError, match=match):
        verify_dataset(dataset.path)
    with pytest.raises(CorruptDatasetError, match=match):
        load_dataset(dataset.path)  # verification is on by default (cheap: see checksums.py)


def test_every_changed_column_is_listed(dataset):
    for column in ("pixels", "step"):
        _flip_byte(_file(dataset, column)[0], 3)
    with pytest.raises(CorruptDatasetError, match=r"columns .*'pixels' .*'step' |columns 'step' .*'pixels' "):
        verify_dataset(dataset)


def test_old_dataset_without_checksums_still_loads(dataset, caplog):
    meta = _meta(dataset)
    del meta["checksums"], meta["state_dim"], meta["proprio_dim"], meta["goal_state_dim"]
    meta["format_version"] = 1
    _write_meta(dataset, meta)
    with caplog.at_level(logging.WARNING, logger="aniso_rl.data.storage"):
        load_dataset(dataset.path, verify=False)
    assert caplog.text == ""  # nothing asked, nothing to warn about
    with caplog.at_level(logging.WARNING, logger="aniso_rl.data.storage"):
        assert load_dataset(dataset.path).num_frames == 15
        assert verify_dataset(dataset.path) == []
    assert caplog.text.count("has no checksums (format 1") == 2


def test_unreadable_meta_is_corrupt(dataset):
    (dataset.path / "meta.json").write_text("{not json")
    with pytest.raises(CorruptDatasetError, match="meta.json cannot be read"):
        load_dataset(dataset.path)


# ---- meta.json values: checksummed per field (verify), sanity-checked always ----------------------------
@pytest.mark.parametrize("field, value", [
    ("action_mean", [0.5, 0.0]), ("action_std", [1.0, 2.0]), ("seed", 7), ("env_name", "pusht"),
    ("action_std", [0.0, 2.0]),  # 0 is a constant action dimension (sane): only the checksum can tell
])
def test_an_edited_meta_value_is_named(dataset, field, value):
    meta = _meta(dataset)
    meta[field] = value  # sane values
    _write_meta(dataset, meta)
    with pytest.raises(CorruptDatasetError, match=rf"meta.json field '{field}' \(now {re.escape(json.dumps(value))}\) "
                                                   r"changed since the dataset was written \(checksum mismatch\)"):
        load_dataset(dataset.path)
    with pytest.raises(CorruptDatasetError, match=f"'{field}'"):
        verify_dataset(dataset.path)
    assert load_dataset(dataset.path, verify=False).meta[field] == value  # verify=False: as for the columns


def test_added_and_removed_meta_fields_are_named(dataset):
    meta = _meta(dataset)
    meta["note"] = "edited"
    del meta["created"]
    _write_meta(dataset, meta)
    with pytest.raises(CorruptDatasetError, match=r"fields 'note' \(added\), 'created' \(removed\) changed"):
        load_dataset(dataset.path)


def test_a_rewritten_but_equal_meta_still_verifies(dataset):
    meta = _meta(dataset)
    (dataset.path / "meta.json").write_text(json.dumps(dict(reversed(list(meta.items()))), indent=4))
    assert load_dataset(dataset.path).meta == meta  # key order and indentation are not values


@pytest.mark.parametrize("field, value, message", [
    ("action_std", [-1.0, 1.0], r"'action_std' is \[-1.0, 1.0\], not 2 finite numbers >= 0"),
    ("action_std", [float("nan"), 1.0], r"'action_std' is \[NaN, 1.0\], not 2 finite numbers >= 0"),
    ("action_std", [1.0], r"'action_std' is \[1.0\], not 2 finite numbers >= 0"),
    ("action_mean", [float("inf"), 0.0], r"'action_mean' is \[Infinity, 0.0\], not 2 finite numbers"),
    ("action_mean", None, r"'action_mean' is null, not 2 finite numbers"),
    ("num_episodes", 5, r"'num_episodes' is 5, the episode column holds 3 episodes"),
    ("num_episodes", True, r"'num_episodes' is true, the episode column holds 3 episodes"),
    ("resolution", 0, r"'resolution' is 0, not a positive integer"),
    ("resolution", 8.0, r"'resolution' is 8.0, not a positive integer"),
    ("resolution", 16, r"'resolution' is 16, the pixels are 8 px high"),
    ("action_dim", 3, r"'action_dim' is 3, the action column has 2"),
])
def test_meta_values_that_cannot_be_right_are_refused_even_without_verify(dataset, field, value, message):
    meta = _meta(dataset)
    meta[field] = value
    _write_meta(dataset, meta)
    with pytest.raises(CorruptDatasetError, match=message):
        load_dataset(dataset.path, verify=False)


def test_format_2_dataset_without_meta_checksums_loads_with_a_warning(dataset, caplog):
    meta = _meta(dataset)
    del meta["checksums"]["meta"]
    meta["format_version"] = 2
    _write_meta(dataset, meta)
    with caplog.at_level(logging.WARNING, logger="aniso_rl.data.storage"):
        load_dataset(dataset.path, verify=False)
    assert caplog.text == ""
    with caplog.at_level(logging.WARNING, logger="aniso_rl.data.storage"):
        assert load_dataset(dataset.path).num_episodes == 3
        assert sorted(verify_dataset(dataset.path)) == sorted(COLUMNS)  # the columns are still verified
    assert caplog.text.count("meta.json values have no checksum (format 2") == 2
    meta["action_std"] = [float("inf"), 1.0]  # and the sanity checks still hold
    _write_meta(dataset, meta)
    with pytest.raises(CorruptDatasetError, match="'action_std' is"):
        load_dataset(dataset.path)


@pytest.mark.parametrize("content", ["[1, 2]", '"meta"', "3"])
def test_a_meta_json_that_is_not_an_object_names_the_file(dataset, content):
    (dataset.path / "meta.json").write_text(content)
    with pytest.raises(CorruptDatasetError, match=r"ds/meta.json holds a JSON (list|str|int), not the object"):
        load_dataset(dataset.path)


def test_a_meta_json_list_in_a_rerun_directory_is_not_a_plan(dataset):
    from aniso_rl.data.storage import prepare_dataset_dir

    (dataset.path / "meta.json").write_text("[]")
    with pytest.raises(FileExistsError, match="no plan recorded"):  # was AttributeError: 'list' has no 'get'
        prepare_dataset_dir(dataset.path, {"kind": "synthetic"})
