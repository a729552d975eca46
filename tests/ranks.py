"""Two-rank gloo tests: start one worker process per rank and wait for all of them."""

import os
import subprocess
import sys


def run_ranks(worker, argvs, timeout: float) -> None:
    """Run ``python worker *argv`` once per entry of ``argvs`` (one thread each) and assert every one exits 0
    within ``timeout`` seconds. Every rank is killed on the way out, so one left waiting for its peer never
    outlives the test."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    procs = [subprocess.Popen([sys.executable, str(worker), *map(str, argv)], env=env) for argv in argvs]
    try:
        for p in procs:
            assert p.wait(timeout=timeout) == 0
    finally:
        for p in procs:
            p.kill()
