"""aniso_envs: the visual goal-planning environments of the AnisoWM / LeWM evaluation (and PointMaze).

Importing this package registers (lazy entry points: mujoco / gymnasium-robotics are imported only
when such an env is made)

    aniso_envs/TwoRoom-v0         aniso_envs/PushT-v0          aniso_envs/Reacher-v0
    aniso_envs/Cube-v0            aniso_envs/PointMaze-UMaze-v0   aniso_envs/PointMaze-Medium-v0

gymnasium >= 1.0 loads no plugins, so ``gym.make`` needs this package imported first. Without an
import, name the module in the id (gymnasium imports it): ``gym.make("aniso_envs:aniso_envs/TwoRoom-v0")``.
"""

import os

# The one place MUJOCO_GL is defaulted (a value the user exported wins). MuJoCo reads it once, when it is
# first imported, and on a machine without a display only EGL can render. Python runs this file before any
# module of the package, so before each of their `import mujoco`; aniso_rl, the tests and the benchmarks
# import this package before anything (torchrl among others) imports mujoco, instead of setting it again.
os.environ.setdefault("MUJOCO_GL", "egl")

from gymnasium.envs.registration import register, registry  # noqa: E402

ENV_IDS = {
    "tworoom": "aniso_envs/TwoRoom-v0",
    "pusht": "aniso_envs/PushT-v0",
    "reacher": "aniso_envs/Reacher-v0",
    "cube": "aniso_envs/Cube-v0",
    "pointmaze": "aniso_envs/PointMaze-UMaze-v0",
    "pointmaze_medium": "aniso_envs/PointMaze-Medium-v0",
}

# id -> (entry point, max episode steps, constructor kwargs); PointMaze keeps gymnasium-robotics'
# limits (PointMaze_UMaze-v3: 300, PointMaze_Medium-v3: 600)
_SPECS = {
    "aniso_envs/TwoRoom-v0": ("aniso_envs.tworoom:TwoRoomEnv", 100, {}),
    "aniso_envs/PushT-v0": ("aniso_envs.pusht:PushTEnv", 300, {}),
    "aniso_envs/Reacher-v0": ("aniso_envs.reacher:ReacherEnv", 200, {}),
    "aniso_envs/Cube-v0": ("aniso_envs.cube:CubeEnv", 200, {}),
    "aniso_envs/PointMaze-UMaze-v0": ("aniso_envs.pointmaze:PointMazeEnv", 300, {"maze": "umaze"}),
    "aniso_envs/PointMaze-Medium-v0": ("aniso_envs.pointmaze:PointMazeEnv", 600, {"maze": "medium"}),
}


def register_envs() -> None:
    """Register every aniso_envs id with gymnasium (idempotent)."""
    for env_id, (entry, steps, kwargs) in _SPECS.items():
        if env_id not in registry:
            register(id=env_id, entry_point=entry, max_episode_steps=steps, kwargs=dict(kwargs))


register_envs()

__all__ = ["ENV_IDS", "register_envs"]
