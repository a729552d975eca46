"""Collection workers die with their parent: ``kill -9`` of ``recipes/collect_data.py`` leaves no process.

The workers are forked by multiprocessing's fork server, so they are the parent's grandchildren: their
own parent (the fork server) is not the process the user killed. The test finds them through /proc (no
psutil), kills the recipe's main process only, and waits a bounded time for every descendant to go.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

RECIPE = Path(__file__).parents[2] / "recipes" / "collect_data.py"

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")


def _process_table() -> dict[int, tuple[int, str]]:
    """``{pid: (ppid, state)}`` of every process, from /proc/<pid>/stat (state ``Z`` = zombie)."""
    table = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:  # exited while we were listing
            continue
        # "pid (comm) state ppid ...": comm may hold spaces and parentheses, so split after the last ')'
        state, ppid = stat.rsplit(")", 1)[1].split()[:2]
        table[int(entry)] = (int(ppid), state)
    return table


def _descendants(root: int, table: dict[int, tuple[int, str]]) -> dict[int, int]:
    """``{pid: depth}`` of the live (non-zombie) descendants of ``root`` (children have depth 1)."""
    children: dict[int, list[int]] = {}
    for pid, (ppid, state) in table.items():
        if state != "Z":
            children.setdefault(ppid, []).append(pid)
    found, frontier, depth = {}, [root], 0
    while frontier:
        depth += 1
        frontier = [c for p in frontier for c in children.get(p, [])]
        found.update({c: depth for c in frontier})
    return found


def _alive(pids) -> set[int]:
    table = _process_table()
    return {p for p in pids if p in table and table[p][1] != "Z"}


@pytest.mark.timeout(240)
def test_kill_9_of_the_recipe_kills_its_workers(tmp_path):
    # enough work to keep 2 workers busy for minutes (~40k episodes of <= 50 steps at 16 px); the test
    # kills them long before they finish
    cmd = [
        sys.executable, str(RECIPE), "env=tworoom", "episodes=40000", "workers=2", "resolution=16",
        "max_steps=50", "episodes_per_shard=20", "progress=false", f"out_dir={tmp_path / 'ds'}",
        f"hydra.run.dir={tmp_path / 'hydra'}",
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    # own session: whatever is left at the end is in this process group, and only it is cleaned up
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        # workers: the fork server's children, i.e. the recipe's grandchildren (depth 2); wait until
        # both exist and a shard has been started (forkserver start-up imports torch: ~5-30 s here)
        deadline = time.monotonic() + 150
        workers: set[int] = set()
        while time.monotonic() < deadline and proc.poll() is None:
            tree = _descendants(proc.pid, _process_table())
            workers = {p for p, d in tree.items() if d >= 2}
            started = any((tmp_path / "ds" / "_shards").glob("shard_*"))
            if len(workers) >= 2 and started:
                break
            time.sleep(0.2)
        assert proc.poll() is None, f"the recipe exited early: {proc.stderr.read().decode()[-2000:]}"
        assert len(workers) >= 2, f"the 2 workers did not start in time (descendants: {tree})"
        everything = set(_descendants(proc.pid, _process_table()))

        os.kill(proc.pid, signal.SIGKILL)  # the parent only, as `kill -9 <pid>` does
        proc.wait(timeout=10)
        deadline = time.monotonic() + 10
        while _alive(everything) and time.monotonic() < deadline:
            time.sleep(0.1)
        left = _alive(everything)
        assert not left, f"processes {sorted(left)} (workers {sorted(workers)}) outlived their killed parent"
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # our own child's process group only
        except ProcessLookupError:
            pass
        proc.wait(timeout=10)
