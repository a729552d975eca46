"""One writer per run or dataset folder, and ranks that die with their launcher.

The probe: two identical one-process runs started at once, or a rerun beside the ranks a ``kill -9`` of
torchrun's process group left training, both wrote into one folder (44 and 102 duplicated metrics.csv
steps). A second writer must be refused with the holder's pid, and a rank must not outlive torchrun.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from aniso_rl.folder_lock import FolderLock, FolderLockedError

from .conftest import ROOT, SUBPROCESS_ENV

HOLD = textwrap.dedent("""
    import sys, time
    from aniso_rl.folder_lock import FolderLock
    lock = FolderLock(sys.argv[1], "training").acquire()
    print("locked", flush=True)
    time.sleep(600)
""")


def _hold(folder: Path) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(folder)], stdout=subprocess.PIPE, text=True,
                            env=SUBPROCESS_ENV, cwd=ROOT)
    assert proc.stdout.readline().strip() == "locked"
    return proc


def test_a_second_writer_is_refused_with_the_holders_pid_and_the_lock_dies_with_the_holder(tmp_path):
    proc = _hold(tmp_path / "run")
    try:
        with pytest.raises(FolderLockedError, match=rf"in use by process {proc.pid} .*training since"):
            FolderLock(tmp_path / "run", "training").acquire()
    finally:
        proc.kill()  # SIGKILL: no cleanup runs, the kernel drops the lock with the descriptor
        proc.wait(timeout=30)
    with FolderLock(tmp_path / "run", "training") as lock:
        assert lock.held
    assert (tmp_path / "run" / ".lock").is_file()  # never deleted (see the module docstring)


def test_one_process_cannot_lock_a_folder_twice(tmp_path):
    with FolderLock(tmp_path, "collection"):
        with pytest.raises(FolderLockedError, match=rf"in use by process {os.getpid()} .*collection"):
            FolderLock(tmp_path, "collection").acquire()


RANK = textwrap.dedent("""
    import os, sys, time
    from aniso_rl.training.distributed import setup_distributed
    ctx = setup_distributed("cpu")
    with open(os.path.join(sys.argv[1], f"rank{ctx.rank}.pid"), "w") as f:
        f.write(str(os.getpid()))
    time.sleep(600)
""")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie (killed, not yet reaped by a dead parent's reaper) counts as dead
    with open(f"/proc/{pid}/stat") as f:
        return f.read().split(")")[-1].split()[0] != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux-only")
@pytest.mark.timeout(240)
def test_ranks_die_when_torchrun_is_killed(tmp_path):
    script = tmp_path / "rank.py"
    script.write_text(RANK)
    launcher = subprocess.Popen(
        [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2", str(script),
         str(tmp_path)], env=SUBPROCESS_ENV, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        start_new_session=True)
    pid_files = [tmp_path / f"rank{r}.pid" for r in range(2)]
    deadline = time.time() + 180
    while not all(p.is_file() and p.read_text() for p in pid_files):
        assert launcher.poll() is None and time.time() < deadline, "torchrun did not start both ranks"
        time.sleep(0.5)
    ranks = [int(p.read_text()) for p in pid_files]
    assert all(_alive(pid) for pid in ranks)
    os.killpg(launcher.pid, signal.SIGKILL)  # torchrun's process group; the ranks live in sessions of their own
    launcher.wait(timeout=30)
    deadline = time.time() + 20
    while any(_alive(pid) for pid in ranks) and time.time() < deadline:
        time.sleep(0.2)
    survivors = [pid for pid in ranks if _alive(pid)]
    for pid in survivors:
        os.kill(pid, signal.SIGKILL)
    assert survivors == [], "ranks outlived torchrun"


def test_a_dataset_folder_being_collected_is_refused_to_a_second_collection(tmp_path):
    from aniso_rl.data import collect_dataset

    proc = _hold(tmp_path / "data")
    try:
        with pytest.raises(FolderLockedError, match=rf"{tmp_path / 'data'} is in use by process {proc.pid}"):
            collect_dataset("tworoom", tmp_path / "data", episodes=1, resolution=16, progress=False)
    finally:
        proc.kill()
        proc.wait(timeout=30)
    # the holder gone, the folder (holding only the lock file) collects as a fresh dataset
    ds = collect_dataset("tworoom", tmp_path / "data", episodes=1, resolution=16, progress=False, max_steps=3)
    assert ds.num_episodes == 1


@pytest.mark.parametrize("name", ["overwrite", "verify", "progress"])
@pytest.mark.parametrize("value", ["no", "false", "off", 0])
def test_collection_flags_take_booleans_only(tmp_path, name, value):
    from aniso_rl.data import collect_dataset

    with pytest.raises(TypeError, match=rf"{name} must be true or false, got {value!r}"):
        collect_dataset("tworoom", tmp_path / "data", episodes=1, resolution=16, **{name: value})
    assert not (tmp_path / "data").exists()  # refused before the folder is touched
