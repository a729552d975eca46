"""Offscreen MuJoCo renderers shared by the mujoco envs, closed cleanly at interpreter exit.

Envs holding an EGL renderer are tracked; closing them at exit, before mujoco.egl's own exit hook
terminates the display, avoids the EGLError traceback of renderers left open at shutdown. The hook is
registered after the first renderer exists (atexit runs last-registered first). The GL backend itself
(``MUJOCO_GL``) is chosen by the package's ``__init__``, which Python runs before this module.
"""

from __future__ import annotations

import atexit
import weakref

import mujoco

_OPEN: weakref.WeakSet = weakref.WeakSet()
_HOOK: list = []


def _close_all() -> None:
    for env in list(_OPEN):
        env.close()


def open_renderer(env, model: mujoco.MjModel, resolution: int) -> mujoco.Renderer:
    """A ``resolution`` x ``resolution`` renderer for ``env`` (whose ``close()`` must call :func:`forget`)."""
    renderer = mujoco.Renderer(model, resolution, resolution)
    _OPEN.add(env)
    if not _HOOK:
        _HOOK.append(atexit.register(_close_all))
    return renderer


def forget(env) -> None:
    """Stop tracking ``env`` (its renderer was closed)."""
    _OPEN.discard(env)


def check_offscreen_size(model: mujoco.MjModel, resolution: int, owner: str) -> None:
    """Refuse a resolution larger than the model's offscreen buffer (mujoco would fail at first render)."""
    limit = min(int(model.vis.global_.offwidth), int(model.vis.global_.offheight))
    if resolution > limit:
        raise ValueError(f"{owner}: resolution {resolution} exceeds the offscreen buffer ({limit} px)")
