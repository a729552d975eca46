"""Reset :class:`~aniso_rl.envs.LatentWorldModelEnv` from real pixels, so TorchRL's stock planners act.

Shape letters: B batch (any leading dims, e.g. [envs]), S model image size, D latent dim, h predictor
history, A action-block dim.

TorchRL's ``CEMPlanner`` / ``MPPIPlanner`` roll their env out with ``auto_reset=False`` from the
TensorDict they are called on: the latent state (``("latent", ...)``, the latest and the goal latent)
must already be there, and a real env (e.g. :func:`~aniso_rl.envs.transforms.make_planning_env`) only
provides pixels. :class:`LatentStateFromPixels` encodes the current frame and the goal image and writes
what ``latent_env.reset`` would (:meth:`LatentWorldModelEnv.initial_state`): put it before the planner,

    policy = TensorDictSequential(LatentStateFromPixels(latent_env), CEMPlanner(latent_env, ...))

and the sequence is the policy of ``env.rollout`` or of a ``Collector`` on the real env. (Without it the
planner fails with ``KeyError: 'key "latent" not found'``.) :class:`~aniso_rl.planners.LatentCEMPlanner`
encodes by itself and needs no such module.

Cost of the stock planners: they copy the whole input TensorDict once per candidate and CEM iteration,
pixels included: ``N x 2 x 3 x S x S x 4`` bytes per env (S = 224, N = 300 candidates: 361 MB; S = 64:
29 MB). :class:`LatentCEMPlanner` expands only the latents.
"""

from __future__ import annotations

import torch
from tensordict import NestedKey
from tensordict.nn import TensorDictModule
from torch import Tensor, nn

from .. import keys
from ..envs.model_based import LatentWorldModelEnv
from ..keys import LATENT_ACTIONS, LATENT_EMBEDDINGS, LATENT_LENGTH, LATENT_STEP
from ..modules.utils import eval_mode

__all__ = ["LatentStateFromPixels"]


class _EncodeAndReset(nn.Module):
    """Pixels of the frame and of the goal ``[*B, 3, S, S]`` -> the latent env's reset state (a tuple)."""

    def __init__(self, latent_env: LatentWorldModelEnv):
        super().__init__()
        self.latent_env = latent_env
        self.state_keys = [latent_env.embedding_key, latent_env.goal_embedding_key, LATENT_EMBEDDINGS]
        if latent_env.history > 1:
            self.state_keys.append(LATENT_ACTIONS)
        self.state_keys += [LATENT_LENGTH, LATENT_STEP]

    def forward(self, pixels: Tensor, goal_pixels: Tensor) -> tuple[Tensor, ...]:
        for name, x in (("frame", pixels), ("goal", goal_pixels)):
            if x.dtype == torch.uint8:
                raise TypeError(f"LatentStateFromPixels: the {name} pixels are uint8 [.., H, W, 3]; convert them "
                                "with aniso_rl.envs.transforms.ModelPixels (float, normalised [.., 3, S, S]) first")
            if x.ndim < 3 or x.shape[-3] != 3:
                raise ValueError(f"LatentStateFromPixels: the {name} pixels must be [.., 3, S, S], "
                                 f"got {tuple(x.shape)}")
        model, device = self.latent_env.latent_model, self.latent_env.device
        # no_grad, not inference_mode: a Collector writes these into its buffers in place afterwards.
        # Eval mode: running statistics (a BatchNorm projector in train mode fails on one frame per env).
        with eval_mode(model), torch.no_grad():
            z, g = (model.encode(x.reshape(-1, *x.shape[-3:]).to(device)).reshape(*x.shape[:-3], -1)
                    for x in (pixels, goal_pixels))
        state = self.latent_env.initial_state(z, g)
        return tuple(state.get(k) for k in self.state_keys)


class LatentStateFromPixels(TensorDictModule):
    """Encode the frame and the goal and write the reset state of a :class:`LatentWorldModelEnv`.

    Args:
        latent_env: the env the planner rolls out (its world model encodes; its keys are written).
        pixels_key, goal_pixels_key: float, normalised frames ``[*B, 3, S, S]`` of the current
            observation and of the goal (:class:`~aniso_rl.envs.transforms.ModelPixels` writes them).

    In keys: ``pixels_key``, ``goal_pixels_key``. Out keys (batch ``*B``): the env's ``embedding_key``
    ``[*B, D]`` and ``goal_embedding_key`` ``[*B, D]``, ``("latent", "embeddings")`` ``[*B, h, D]``,
    ``("latent", "actions")`` ``[*B, h - 1, A]`` (only when h > 1), ``("latent", "length")`` and
    ``("latent", "step")`` int64 ``[*B, 1]``: exactly ``latent_env.initial_state(encode(frame),
    encode(goal))``, i.e. the env reset on one real latent. Computed without gradients, the world model
    in eval mode (restored afterwards).

    Example:
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictSequential
        >>> from torchrl.modules import CEMPlanner
        >>> from aniso_rl.modules import LeWorldModel, world_model_config
        >>> model = LeWorldModel(world_model_config("smoke")).eval()
        >>> latent_env = LatentWorldModelEnv(model, planning_horizon=3)
        >>> policy = TensorDictSequential(
        ...     LatentStateFromPixels(latent_env),
        ...     CEMPlanner(latent_env, planning_horizon=3, optim_steps=2, num_candidates=8, top_k=3))
        >>> td = TensorDict({"pixels": torch.randn(2, 3, 32, 32), ("goal", "pixels"): torch.randn(2, 3, 32, 32)}, [2])
        >>> out = policy(td)
        >>> out["action"].shape, out["latent", "embeddings"].shape, out["latent", "length"].tolist()
        (torch.Size([2, 10]), torch.Size([2, 3, 32]), [[1], [1]])
    """

    def __init__(
        self,
        latent_env: LatentWorldModelEnv,
        *,
        pixels_key: NestedKey = keys.PIXELS,
        goal_pixels_key: NestedKey = keys.GOAL_PIXELS,
    ):
        if not isinstance(latent_env, LatentWorldModelEnv):
            raise TypeError(f"latent_env must be a LatentWorldModelEnv, got {type(latent_env).__name__}")
        module = _EncodeAndReset(latent_env)
        super().__init__(module, in_keys=[pixels_key, goal_pixels_key], out_keys=list(module.state_keys))
