"""evaluate_planning's batched env: ParallelEnv workers start with spawn whatever the global start method."""

import torchrl._utils
from torchrl._utils import _get_default_mp_start_method
from torchrl.envs import ParallelEnv, SerialEnv

from aniso_rl.envs.factory import make_env
from aniso_rl.eval.planning import WORKER_START_METHOD, batched_eval_env


def _tworoom():
    return make_env("tworoom", resolution=16)


def test_parallel_workers_spawn_even_when_the_global_start_method_is_fork(monkeypatch):
    # torchrl 0.15's ParallelEnv uses the global start method when one is set: a user's
    # mp.set_start_method("fork") made the workers forks of a process that may have rendered (MuJoCo: EGL),
    # which hang. Neither env below is started (no worker runs): the start method is read at start.
    monkeypatch.setattr(torchrl._utils.mp, "get_start_method", lambda allow_none=False: "fork")
    assert _get_default_mp_start_method() == "fork"  # what a ParallelEnv without mp_start_method would use
    env = batched_eval_env(2, [_tworoom, _tworoom], parallel=True)
    assert type(env) is ParallelEnv and WORKER_START_METHOD == "spawn"
    assert env._mp_start_method == "spawn"
    assert type(batched_eval_env(2, [_tworoom, _tworoom], parallel=False)) is SerialEnv
    assert type(batched_eval_env(1, [_tworoom], parallel=True)) is SerialEnv  # one env: no worker
