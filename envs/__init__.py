"""aniso_envs: the four visual goal-planning environments of the AnisoWM / LeWM evaluation.

Importing this package registers ``aniso_envs/TwoRoom-v0``, ``aniso_envs/PushT-v0``,
``aniso_envs/Reacher-v0`` and ``aniso_envs/Cube-v0`` with gymnasium (lazy entry points: mujoco is only
imported when a mujoco env is made).
"""

import os

# MuJoCo picks its GL backend at import time; without a display only EGL works here (STACK.md).
os.environ.setdefault("MUJOCO_GL", "egl")

from gymnasium.envs.registration import register, registry  # noqa: E402

ENV_IDS = {
    "tworoom": "aniso_envs/TwoRoom-v0",
    "pusht": "aniso_envs/PushT-v0",
    "reacher": "aniso_envs/Reacher-v0",
    "cube": "aniso_envs/Cube-v0",
}

_ENTRY_POINTS = {
    "aniso_envs/TwoRoom-v0": ("aniso_envs.tworoom:TwoRoomEnv", 100),
    "aniso_envs/PushT-v0": ("aniso_envs.pusht:PushTEnv", 300),
    "aniso_envs/Reacher-v0": ("aniso_envs.reacher:ReacherEnv", 200),
    "aniso_envs/Cube-v0": ("aniso_envs.cube:CubeEnv", 200),
}

for _env_id, (_entry, _steps) in _ENTRY_POINTS.items():
    if _env_id not in registry:
        register(id=_env_id, entry_point=_entry, max_episode_steps=_steps)

__all__ = ["ENV_IDS"]
