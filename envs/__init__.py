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

from .spec import ENV_SPECS, EnvSpec, env_spec  # noqa: E402  (standard library only)

#: short name -> gymnasium id (read from :data:`aniso_envs.spec.ENV_SPECS`)
ENV_IDS: dict[str, str] = {name: spec.env_id for name, spec in ENV_SPECS.items()}


def register_envs() -> None:
    """Register every aniso_envs id with gymnasium (idempotent): entry point, time limit and constructor
    kwargs of each :class:`~aniso_envs.spec.EnvSpec`."""
    for spec in ENV_SPECS.values():
        if spec.env_id not in registry:
            register(id=spec.env_id, entry_point=spec.entry_point, max_episode_steps=spec.max_episode_steps,
                     kwargs=dict(spec.env_kwargs))


register_envs()

__all__ = ["ENV_IDS", "ENV_SPECS", "EnvSpec", "env_spec", "register_envs"]
