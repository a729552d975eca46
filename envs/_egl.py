"""Offscreen MuJoCo renderers shared by the mujoco envs, closed cleanly at interpreter exit.

Envs holding an EGL renderer are tracked; closing them at exit, before mujoco.egl's own exit hook
terminates the display, avoids the EGLError traceback of renderers left open at shutdown. The hook is
registered after the first renderer exists (atexit runs last-registered first).
"""

from __future__ import annotations

import atexit
import os
import weakref

os.environ.setdefault("MUJOCO_GL", "egl")  # must precede the mujoco import

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

_OPEN: weakref.WeakSet = weakref.WeakSet()
_HOOK: list = []


def _close_all() -> None:
    for env in list(_OPEN):
        env.close()


def open_renderer(env, model: "mujoco.MjModel", resolution: int) -> "mujoco.Renderer":
    """A ``resolution`` x ``resolution`` renderer for ``env`` (whose ``close()`` must call :func:`forget`)."""
    renderer = mujoco.Renderer(model, resolution, resolution)
    _OPEN.add(env)
    if not _HOOK:
        _HOOK.append(atexit.register(_close_all))
    return renderer


def forget(env) -> None:
    """Stop tracking ``env`` (its renderer was closed)."""
    _OPEN.discard(env)


def check_offscreen_size(model: "mujoco.MjModel", resolution: int, owner: str) -> None:
    """Refuse a resolution larger than the model's offscreen buffer (mujoco would fail at first render)."""
    limit = min(int(model.vis.global_.offwidth), int(model.vis.global_.offheight))
    if resolution > limit:
        raise ValueError(f"{owner}: resolution {resolution} exceeds the offscreen buffer ({limit} px)")


class MujocoEnvMixin:
    """``close`` / ``get_state`` shared by the mujoco envs (``self.model``, ``self.data``,
    ``self._renderer`` and a ``_render()`` that draws the env's camera; ``render()`` is GoalEnv's)."""

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        forget(self)

    def _render_with_qpos(self, set_qpos) -> np.ndarray:
        """Render after ``set_qpos(qpos)`` edits a copy of the positions (kinematics only), then restore
        the simulator exactly (positions, then ``mj_forward``): ``render_goal`` of every mujoco env."""
        import mujoco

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
