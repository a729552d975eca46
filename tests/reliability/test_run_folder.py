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


# ---- the train recipe ------------------------------------------------------------------------------------
def _short(data, out, *extra):
    from .conftest import smoke_overrides

    return smoke_overrides(data, out, "preset.train.steps=4", "preset.train.checkpoint_every=2", *extra)


def test_a_second_training_in_a_run_folder_is_refused_naming_the_first(recipes, smoke_data, tmp_path):
    out = tmp_path / "run"
    proc = _hold(out)  # stands in for a first training (or a rank left over from a killed torchrun)
    try:
        with pytest.raises(FolderLockedError, match=rf"{out} is in use by process {proc.pid}"):
            recipes.main("train_lewm", _short(smoke_data, out))
    finally:
        proc.kill()
        proc.wait(timeout=30)
    assert sorted(p.name for p in out.iterdir()) == [".lock"]  # nothing written by the refused run
    recipes.main("train_lewm", _short(smoke_data, out))  # the first one gone, the folder trains
    assert (out / "model.pt").is_file() and (out / "result.json").is_file()


def test_a_recollected_data_dir_is_not_resumed(smoke_data, tmp_path):
    import shutil

    from aniso_rl.data import collect_dataset
    from aniso_rl.data.collection import reference_env_kwargs
    from aniso_rl.training import ConfigMismatchError

    from .conftest import compose, train_recipe

    data, out = tmp_path / "data", tmp_path / "run"
    shutil.copytree(smoke_data, data)
    recipe = train_recipe()
    recipe.train(compose(_short(data, out)))
    # The probe's case: the same folder recollected with other episodes (13 instead of 12, the same seed).
    collect_dataset("tworoom", data, episodes=13, resolution=32, seed=3072, overwrite=True, progress=False,
                    env_kwargs=reference_env_kwargs("tworoom"))
    with pytest.raises(ConfigMismatchError, match=r"dataset_identity\.content: '[0-9a-f]{64}' -> '[0-9a-f]{64}'"):
        recipe.train(compose(_short(data, out)))


def test_another_process_count_in_a_run_folder_is_refused_before_any_write(smoke_data, tmp_path):
    from aniso_rl.training.checkpoints import ProcessCountMismatchError, check_process_count

    from .conftest import compose, train_recipe

    out = tmp_path / "run"
    out.mkdir()
    for r in range(2):  # what a 2-process run leaves
        (out / f"checkpoint_rank{r}.pt").write_bytes(b"")
    with pytest.raises(ProcessCountMismatchError, match=r"a 2-process run .*this run has 1 process"):
        train_recipe().train(compose(_short(smoke_data, out)))
    assert sorted(p.name for p in out.iterdir()) == ["checkpoint_rank0.pt", "checkpoint_rank1.pt"]
    # the reverse: a one-process run's folder, resumed by 2 (or 3) processes
    single = tmp_path / "single"
    single.mkdir()
    (single / "checkpoint.pt").write_bytes(b"")
    for world in (2, 3):
        with pytest.raises(ProcessCountMismatchError, match=rf"a one-process run .*this run has {world}"):
            check_process_count(single, world)
    check_process_count(single, 1)
    check_process_count(tmp_path / "fresh", 4)


@pytest.mark.parametrize("override, message", [
    ("preset.eval.num_pairs=0", "num_pairs must be an integer >= 1"),
    ("preset.planning.top_k=1", "top_k"),
    ("preset.planning.num_candidates=0", "num_candidates"),
    ("preset.planning.planning_horizon=0", "planning_horizon"),
    ("preset.eval.split=foo", "split must be one of"),
    ("preset.planning.replan_every=9", "replan_every"),
    ("planner.top_k=1", "top_k"),
    ("+planner.elites=3", "has no option 'elites'"),
    ("planner.keep_mean=no", "keep_mean must be true or false"),
    ("env.eval_offset=0", "goal_offset must be an integer >= 1"),
    ("env.eval_budget=0", "budget must be an integer >= 1"),
    ("preset.eval.num_pairs=5000", "fewer than num_pairs=5000"),
    ("preset.train.val_fraction=0", "val"),
    ("seed=1.5", "seed must be an integer, got 1.5"),
    ("evaluate=no", "evaluate='no'"),
    ("verify_data=off", "verify_data='off'"),
])
def test_settings_that_would_fail_after_training_are_refused_before_it(smoke_data, tmp_path, override, message):
    from .conftest import compose, train_recipe

    out = tmp_path / "run"
    with pytest.raises((ValueError, TypeError), match=message):
        train_recipe().train(compose(_short(smoke_data, out, "evaluate=true", override)))
    assert not (out / "checkpoint.pt").exists() and not (out / "model.pt").exists()


@pytest.mark.parametrize("overrides, message", [
    (["planner=icem", "preset.planning.num_candidates=6"], r"need 2 \* top_k <= num_candidates .*got top_k=4, num_candidates=6"),
    (["planner=mppi", "planner.temperature=0"], "temperature must be > 0"),
    (["planner=grad", "planner.lr=-1"], "lr must be > 0"),
])
def test_another_planners_bad_option_is_refused_before_training(smoke_data, tmp_path, overrides, message):
    from .conftest import compose, train_recipe

    out = tmp_path / "run"
    with pytest.raises((ValueError, TypeError), match=message):
        train_recipe().train(compose(_short(smoke_data, out, "evaluate=true", *overrides)))
    assert not (out / "checkpoint.pt").exists() and not (out / "model.pt").exists()
