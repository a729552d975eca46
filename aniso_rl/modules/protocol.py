"""The planning interface of a world model: :class:`LatentWorldModel`, all that the code below the modules calls.

Shape letters: B batch (environments, or cases), T frames, c context frames, N candidates, H planning
horizon (action blocks), D latent dim, A action-block dim (frameskip x raw action dim, z-scored), S image
side.

The planners (``aniso_rl.planners``: their cost path ``PlanProblem.cost``, the TensorDict path that
encodes frames, :class:`~aniso_rl.planners.LatentStateFromPixels`, the simulator planner), the latent env
(:class:`~aniso_rl.envs.LatentWorldModelEnv`), the goal costs (they score what ``rollout`` returns), the
ranking diagnostic (``aniso_rl.eval.ranking_*``), the planning decomposition and the evaluation read a
world model through these six members and nothing else:

    encode(pixels [.., 3, S, S]) -> [.., D]             float, ImageNet-normalised frames (the planning env's
                                                        ``ModelPixels``) -> latents
    rollout(embeddings [B, c, D], actions [B, N, H, A] | [B, H, A], context_actions [B, c-1, A] | None = None,
            *, use_cache=True, compute_dtype=None) -> [B, N, H, D] | [B, H, D]
                                                        the predicted latents z_c .. z_{c+H-1}: block i is
                                                        applied after the latest frame (token (z_{c-1}, a_0)
                                                        predicts z_c); ``context_actions``: the executed
                                                        blocks between c > 1 context frames
    latent_dim  D        history  the predictor's context (frames it reads, at most)
    action_dim  A        image_size  S, the side ``encode`` takes

``rollout``'s keywords: ``use_cache`` an exact speed-up switch (``False``: the reference computation,
the same latents); ``compute_dtype`` a lower precision for the model's internal compute (the planners
pass it only at ``precision="bf16"``), the returned latents in the embeddings' dtype. A model without such
paths accepts and ignores both. A gradient planner differentiates the returned latents w.r.t.
``actions``; a model that cannot (the simulator) refuses ``actions`` that require grad.

Optional, read when present: an ``nn.Module`` runs in eval mode for every planning call (mode restored;
:func:`~aniso_rl.modules.eval_mode`) and is planned on the device of its parameters; any other object
is used as it is, on the CPU. ``prepare_plan(tensordict)`` is handed the rows of a TensorDict plan
before their latents are read (:class:`~aniso_rl.planners.SimulatorRollout` takes its start states
from it).

Training needs more than this protocol: :class:`~aniso_rl.objectives.LeWMLoss` trains a model of LeWM's
layout (its ``encoder`` / ``action_encoder`` / ``predictor`` TensorDictModules, ``tensordict_keys`` and
``set_keys``), and ``model.pt`` stores a model registered in :data:`~aniso_rl.modules.WORLD_MODELS`.

Example (a 2-D latent moved by its actions, planned with CEM):
    >>> import torch
    >>> class Shift:
    ...     latent_dim, history, action_dim, image_size = 2, 1, 2, 4
    ...     def encode(self, pixels):  # [.., 3, 4, 4] -> [.., 2]
    ...         return pixels.flatten(-3)[..., :2]
    ...     def rollout(self, embeddings, actions, context_actions=None, *, use_cache=True, compute_dtype=None):
    ...         z = embeddings[:, -1, None, None, :] if actions.ndim == 4 else embeddings[:, -1, None, :]
    ...         return z + actions.cumsum(-2)  # z_{t+1} = z_t + a_t
    >>> isinstance(Shift(), LatentWorldModel), isinstance(object(), LatentWorldModel)
    (True, False)
    >>> from aniso_rl.planners import LatentCEMPlanner
    >>> planner = LatentCEMPlanner.from_world_model(Shift(), planning_horizon=2, optim_steps=5, num_candidates=64,
    ...                                             top_k=8, seed=0)
    >>> mean, std, cost = planner.plan(torch.zeros(1, 2), torch.tensor([[1.0, -1.0]]))
    >>> mean.shape, bool(cost[0] < 0.05)
    (torch.Size([1, 2, 2]), True)
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import torch
from torch import Tensor

__all__ = ["LatentWorldModel", "LATENT_WORLD_MODEL_MEMBERS", "check_latent_world_model"]

#: The members of :class:`LatentWorldModel`, in the order its docstring lists them.
LATENT_WORLD_MODEL_MEMBERS = ("encode", "rollout", "latent_dim", "history", "action_dim", "image_size")


@runtime_checkable
class LatentWorldModel(Protocol):
    """A world model as the planners, the latent env, the ranking and the evaluation use it (see the module
    docstring for the shapes). ``isinstance(model, LatentWorldModel)`` checks that the six members exist.

    Example:
        >>> from aniso_rl.modules import LeWorldModel, world_model_config
        >>> isinstance(LeWorldModel(world_model_config("smoke")), LatentWorldModel)
        True
    """

    @property
    def latent_dim(self) -> int:
        """D, the size of a latent."""

    @property
    def history(self) -> int:
        """The predictor's context: at most this many latents are read per prediction."""

    @property
    def action_dim(self) -> int:
        """A, the size of one action block (frameskip x raw action dim)."""

    @property
    def image_size(self) -> int:
        """S: ``encode`` takes ``[.., 3, S, S]`` frames."""

    def encode(self, pixels: Tensor) -> Tensor:
        """Float, normalised frames ``[.., 3, S, S]`` -> latents ``[.., D]``."""

    def rollout(
        self,
        embeddings: Tensor,
        actions: Tensor,
        context_actions: Tensor | None = None,
        *,
        use_cache: bool = True,
        compute_dtype: torch.dtype | None = None,
    ) -> Tensor:
        """Context latents ``[B, c, D]`` and candidate blocks ``[B, N, H, A]`` (or ``[B, H, A]``) -> the
        predicted latents ``[B, N, H, D]`` (or ``[B, H, D]``)."""


def check_latent_world_model(world_model: object, where: str) -> None:
    """Refuse (``TypeError``) an object that is not a :class:`LatentWorldModel`, naming what it lacks.

    Example:
        >>> check_latent_world_model(object(), "LatentWorldModelEnv")
        Traceback (most recent call last):
        ...
        TypeError: LatentWorldModelEnv: the world model must implement aniso_rl.modules.LatentWorldModel (encode, rollout, latent_dim, history, action_dim, image_size); object lacks encode, rollout, latent_dim, history, action_dim, image_size
    """
    if isinstance(world_model, LatentWorldModel):
        return
    missing = [m for m in LATENT_WORLD_MODEL_MEMBERS if not hasattr(world_model, m)]
    raise TypeError(f"{where}: the world model must implement aniso_rl.modules.LatentWorldModel "
                    f"({', '.join(LATENT_WORLD_MODEL_MEMBERS)}); {type(world_model).__name__} lacks "
                    f"{', '.join(missing)}")
