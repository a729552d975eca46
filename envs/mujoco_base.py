"""What the mujoco envs (Reacher, Cube, PointMaze) share: the model / data / renderer and the state API
on top of them.

``MUJOCO_GL`` is chosen by the package's ``__init__``, which Python runs before this module.

Example:
    >>> from aniso_envs.reacher import ReacherEnv
    >>> env = ReacherEnv(resolution=16)
    >>> isinstance(env, MujocoEnvMixin), env.get_state().shape
    (True, (4,))
    >>> env.render().shape
    (16, 16, 3)
    >>> env.close()
"""

from __future__ import annotations

import mujoco
import numpy as np

from ._egl import check_offscreen_size, forget, open_renderer


class MujocoEnvMixin:
    """``close`` / ``get_state`` / ``_render`` / ``render_goal``'s helper for the mujoco envs.

    A subclass (listed before ``GoalEnv``) calls :meth:`_init_mujoco` in its constructor after
    ``GoalEnv.__init__`` (which sets ``resolution``) and sets ``self._camera`` (a camera id or an
    ``MjvCamera``); it may override :meth:`_configure_scene`. ``render()`` is GoalEnv's.
    """

    model: mujoco.MjModel
    data: mujoco.MjData
    _renderer: mujoco.Renderer | None = None

    def _init_mujoco(self, model: mujoco.MjModel, data: mujoco.MjData | None = None) -> None:
        """Hold ``model`` and ``data`` (a fresh ``MjData`` when None); refuse a ``resolution`` larger than
        the model's offscreen buffer (mujoco would only fail at the first render)."""
        check_offscreen_size(model, self.resolution, type(self).__name__)
        self.model = model
        self.data = mujoco.MjData(model) if data is None else data
        self._renderer = None  # opened at the first frame (envs made with pixels=False never open one)

    def _configure_scene(self, scene: mujoco.MjvScene) -> None:
        """Set the scene's render flags once, when the renderer opens (default: the model's own)."""

    def _render(self) -> np.ndarray:
        """The current frame from ``self._camera``, uint8 [R, R, 3]."""
        if self._renderer is None:
            self._renderer = open_renderer(self, self.model, self.resolution)
            self._configure_scene(self._renderer.scene)
        self._renderer.update_scene(self.data, camera=self._camera)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        forget(self)

    def _render_with_qpos(self, set_qpos) -> np.ndarray:
        """Render after ``set_qpos(qpos)`` edits a copy of the positions (kinematics only), then restore
        the simulator exactly (positions, then ``mj_forward``): ``render_goal`` of every mujoco env."""
        saved = self.data.qpos.copy()
        set_qpos(self.data.qpos)
        mujoco.mj_kinematics(self.model, self.data)
        try:
            return self._render()
        finally:
            self.data.qpos[:] = saved
            mujoco.mj_forward(self.model, self.data)

    def get_state(self) -> np.ndarray:
        """Full state: qpos then qvel (float64)."""
        return np.concatenate([self.data.qpos, self.data.qvel]).astype(np.float64)
