"""Atomic writes (aniso_rl.files): a failure while writing leaves the old file and no temporary behind;
concurrent writers of one name never share a temporary file."""

from __future__ import annotations

import json
import os
import stat
import threading
from pathlib import Path

import pytest
import torch

from aniso_rl import files
from aniso_rl.files import (
    atomic_open,
    atomic_torch_save,
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    remove_stale_temporaries,
)


class _Unpicklable:
    def __reduce__(self):
        raise RuntimeError("cannot pickle")


def _names(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_each_writer_writes_its_content(tmp_path):
    assert atomic_write_bytes(tmp_path / "a.bin", b"\x00\x01").read_bytes() == b"\x00\x01"
    assert atomic_write_text(tmp_path / "a.txt", "± x\n").read_bytes() == "± x\n".encode()
    assert json.loads(atomic_write_json(tmp_path / "a.json", {"k": [1, 2.5]}, indent=2).read_text()) == {"k": [1, 2.5]}
    assert (tmp_path / "a.json").read_text().endswith("}\n")
    atomic_torch_save({"w": torch.arange(3)}, tmp_path / "a.pt")
    assert torch.load(tmp_path / "a.pt", weights_only=True)["w"].tolist() == [0, 1, 2]
    assert _names(tmp_path) == ["a.bin", "a.json", "a.pt", "a.txt"]


def test_missing_parent_folders_are_created(tmp_path):
    path = atomic_write_text(tmp_path / "x" / "y" / "z.txt", "z")
    assert path.read_text() == "z"


def test_an_exception_while_writing_keeps_the_old_file_and_removes_the_temporary(tmp_path):
    path = atomic_write_text(tmp_path / "result.json", "old")
    with pytest.raises(RuntimeError, match="disk on fire"), atomic_open(path) as f:
        f.write(b"new, half writ")
        assert path.read_text() == "old"  # the old content stays visible while writing
        raise RuntimeError("disk on fire")
    assert path.read_text() == "old"
    assert _names(tmp_path) == ["result.json"]


def test_an_unserialisable_object_keeps_the_old_file(tmp_path):
    path = atomic_write_json(tmp_path / "r.json", {"ok": 1})
    with pytest.raises(TypeError):
        atomic_write_json(path, {"bad": object()})
    assert json.loads(path.read_text()) == {"ok": 1}
    with pytest.raises(RuntimeError, match="cannot pickle"):
        atomic_torch_save({"bad": _Unpicklable()}, tmp_path / "r.pt")  # fails midway through torch.save
    assert _names(tmp_path) == ["r.json"]


def test_a_failing_replace_removes_the_temporary(tmp_path, monkeypatch):
    path = atomic_write_text(tmp_path / "r.txt", "old")

    def broken_replace(src, dst):
        raise OSError("cross-device link")

    monkeypatch.setattr(files.os, "replace", broken_replace)
    with pytest.raises(OSError, match="cross-device"):
        atomic_write_text(path, "new")
    assert path.read_text() == "old" and _names(tmp_path) == ["r.txt"]


def test_a_killed_writer_leaves_only_a_temporary_that_is_cleaned_up(tmp_path, monkeypatch):
    path = atomic_write_text(tmp_path / "checkpoint.pt", "old")
    monkeypatch.setattr(files.os, "replace", lambda src, dst: None)  # as if killed just before the rename
    atomic_write_text(path, "new")
    monkeypatch.undo()
    (stale,) = [p for p in tmp_path.iterdir() if p.name != "checkpoint.pt"]
    assert stale.name.startswith("checkpoint.pt.") and stale.name.endswith(".tmp")
    assert path.read_text() == "old"
    other = atomic_write_text(tmp_path / "notes.txt.tmp", "not ours")
    assert remove_stale_temporaries(path) == [stale]
    assert _names(tmp_path) == ["checkpoint.pt", other.name]


def test_concurrent_writers_never_collide(tmp_path):
    path = tmp_path / "shared.json"
    seen_temporaries: list[str] = []
    real_create = files._create_temporary

    def recording_create(p):
        fd, tmp = real_create(p)
        seen_temporaries.append(tmp.name)
        return fd, tmp

    errors = []

    def writer(i):
        try:
            for j in range(25):
                atomic_write_json(path, {"writer": i, "n": j, "pad": "x" * 4096})
        except Exception as e:  # noqa: BLE001  (reported below)
            errors.append(e)

    files._create_temporary = recording_create
    try:
        threads = [threading.Thread(target=writer, args=(i,)) for i in range(8)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        files._create_temporary = real_create
    assert not errors
    assert len(seen_temporaries) == 200 == len(set(seen_temporaries))  # every write had its own file
    data = json.loads(path.read_text())  # whole: one writer's complete content
    assert data["pad"] == "x" * 4096 and data["n"] == 24
    assert _names(tmp_path) == ["shared.json"]


def test_a_taken_temporary_name_is_skipped(tmp_path, monkeypatch):
    tokens = iter(["aaaaaaaaaaaa", "aaaaaaaaaaaa", "bbbbbbbbbbbb"])
    monkeypatch.setattr(files.secrets, "token_hex", lambda n: next(tokens))
    (tmp_path / "f.txt.aaaaaaaaaaaa.tmp").write_text("another writer's")
    atomic_write_text(tmp_path / "f.txt", "mine")
    assert (tmp_path / "f.txt").read_text() == "mine"
    assert (tmp_path / "f.txt.aaaaaaaaaaaa.tmp").read_text() == "another writer's"


def test_files_get_the_umask_mode_not_mkstemp_private_mode(tmp_path):
    old = os.umask(0o022)
    try:
        path = atomic_write_text(tmp_path / "r.txt", "x")
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644
