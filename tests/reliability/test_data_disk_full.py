"""A full disk while writing a dataset is a Python ``OSError`` with a clear message, never a Bus error.

Before: finalize wrote the rows through ``mmap`` into sparse files; on a full disk the kernel killed
the process with SIGBUS (``Bus error``, rc 135, no message). The real-filesystem cases run in a child
process on a 1 MiB tmpfs, so a regression shows up as the child's signal, not as a dead test runner.
"""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
import sys
import textwrap
import uuid
from pathlib import Path

import pytest
import torch

from aniso_rl.data import collect_dataset, is_complete, load_dataset
from aniso_rl.data.storage import finalize_dataset, finished_shards, prepare_dataset_dir, write_shard

# tests/ is on sys.path (rootdir-relative imports, as in tests/data): its helpers are the package "data"
from data import fake_env
from data.helpers import rows_equal, synthetic_rows

TESTS = Path(__file__).parents[1]


def _fake_free(free: int):
    real = shutil.disk_usage

    def disk_usage(path):
        total, used, _ = real(path)
        return type(real(path))(total, used, free)

    return disk_usage


def _partial(path: Path, side: int = 8) -> list:
    prepare_dataset_dir(path, {"kind": "synthetic"})
    parts = [synthetic_rows([6, 5], side=side, seed=0), synthetic_rows([7], first_episode=2, side=side, seed=1)]
    for i, rows in enumerate(parts):
        write_shard(path, i, rows, pixel_storage="raw")  # the memmap path (compressed frames: test_frames.py)
    return parts


def test_finalize_checks_free_space_first_and_keeps_the_shards(tmp_path, monkeypatch):
    path = tmp_path / "ds"
    parts = _partial(path)
    monkeypatch.setattr(shutil, "disk_usage", _fake_free(10_000))
    match = r"not enough free disk space for .*rows.tmp: it needs .* and 10.00 kB are free"
    with pytest.raises(OSError, match=match) as info:
        finalize_dataset(path, 2, {})
    assert info.value.errno == errno.ENOSPC
    assert not is_complete(path) and not (path / "rows.tmp").exists() and not (path / "rows").exists()
    assert finished_shards(path) == {0, 1}  # nothing lost: once space is freed, finalize again
    monkeypatch.undo()
    ds = finalize_dataset(path, 2, {})
    assert rows_equal(ds.read(), torch.cat(parts))


def test_write_shard_checks_free_space(tmp_path, monkeypatch):
    path = tmp_path / "ds"
    prepare_dataset_dir(path, {"kind": "synthetic"})
    monkeypatch.setattr(shutil, "disk_usage", _fake_free(0))
    with pytest.raises(OSError, match="not enough free disk space") as info:
        write_shard(path, 0, synthetic_rows([4]))
    assert info.value.errno == errno.ENOSPC and finished_shards(path) == set()
    assert not list((path / "_shards").glob("shard_00000*"))


def test_collection_on_a_full_disk_raises_a_clear_oserror(tmp_path, monkeypatch):
    monkeypatch.setattr(shutil, "disk_usage", _fake_free(1000))
    with pytest.raises(OSError, match="not enough free disk space"):
        collect_dataset(f"{fake_env.__name__}:{fake_env.FAKE_ENV_ID}", tmp_path / "ds", episodes=2, resolution=16,
                        policy=fake_env.make_fake_policy, progress=False)
    assert not is_complete(tmp_path / "ds")


@pytest.fixture()
def tiny_tmpfs(tmp_path):
    """A 1 MiB tmpfs (needs root and CAP_SYS_ADMIN; skipped otherwise), unmounted afterwards."""
    mount_point = tmp_path / f"tmpfs_{uuid.uuid4().hex[:8]}"
    mount_point.mkdir()
    if shutil.which("mount") is None:
        pytest.skip("no mount command: cannot make a small real filesystem")
    try:
        result = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mount_point)],
                                capture_output=True, text=True, timeout=20, check=False)
    except (OSError, subprocess.TimeoutExpired) as err:
        pytest.skip(f"cannot mount a tmpfs here: {err}")
    if result.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root / CAP_SYS_ADMIN): {result.stderr.strip()}")
    try:
        yield mount_point
    finally:
        subprocess.run(["umount", str(mount_point)], capture_output=True, timeout=20, check=False)


# In a child process: shards of ~600 kB fit in the 1 MiB tmpfs, the rows finalize needs next to them do
# not. FAKE_FREE=1 makes the free-space check see plenty, so the posix_fallocate guard is what fires.
CHILD = textwrap.dedent(
    """
    import errno, os, shutil, sys
    sys.path.insert(0, sys.argv[2])
    from data.helpers import synthetic_rows
    from aniso_rl.data.storage import finalize_dataset, prepare_dataset_dir, write_shard
    path = os.path.join(sys.argv[1], "ds")
    prepare_dataset_dir(path, {"kind": "synthetic"})
    write_shard(path, 0, synthetic_rows([20, 20], side=64, seed=0), pixel_storage="raw")   # 40 rows x 12.3 kB
    write_shard(path, 1, synthetic_rows([9], first_episode=2, side=64, seed=1), pixel_storage="raw")
    if os.environ.get("FAKE_FREE") == "1":
        real = shutil.disk_usage
        shutil.disk_usage = lambda p: type(real(p))(1 << 40, 0, 1 << 40)
    try:
        finalize_dataset(path, 2, {})
    except OSError as err:
        print("OSError", err.errno, err)
        sys.exit(0)
    print("finalized")
    """
)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("fake_free", ["0", "1"], ids=["free-space-check", "fallocate"])
def test_real_full_filesystem_gives_oserror_not_bus_error(tiny_tmpfs, fake_free):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "FAKE_FREE": fake_free}
    proc = subprocess.run([sys.executable, "-c", CHILD, str(tiny_tmpfs), str(TESTS)], capture_output=True,
                          text=True, timeout=90, env=env, check=False)
    assert proc.returncode == 0, f"child died with rc {proc.returncode} (-7 = SIGBUS): {proc.stderr[-2000:]}"
    assert proc.stdout.startswith(f"OSError {errno.ENOSPC} "), proc.stdout + proc.stderr[-2000:]
    expected = "not enough free disk space" if fake_free == "0" else "no space left on the device while reserving"
    assert expected in proc.stdout
    path = tiny_tmpfs / "ds"
    assert not is_complete(path) and not (path / "rows.tmp").exists()
    assert finished_shards(path) == {0, 1}
    with pytest.raises(Exception, match="not a complete dataset"):
        load_dataset(path)
