"""LeWM's latent CEM planner as a TorchRL MPC planner (usable as the policy of ``env.rollout`` / a Collector).

Shape letters: B environments, N candidates, H planning horizon (action blocks), D latent dim,
A action-block dim (frameskip x raw action dim) in normalised (z-scored) action space, K elites.

Per plan (LeWM / docs/lewm.md "Training and planning"): encode the current frame and the goal
image, start from mean 0 / std 1 over the ``[H, A]`` plan, and for ``optim_steps`` iterations sample N
plans, keep the current mean as candidate 0, roll all ``B x N`` candidates out with ONE
``world_model.rollout`` call (KV cache, shared context computed once per env), score them with the cost
module (default ``||z_hat_H - z_g||^2``), and refit mean / std to the K best. The plan is the final mean.

As an actor (:meth:`LatentCEMPlanner.forward`) it is receding-horizon MPC over env steps that each take
one block (see :class:`~aniso_rl.envs.transforms.ActionBlockExpander`): it writes block ``k`` of the
current plan into ``"action"`` and replans only after ``replan_every`` blocks (default all H, as
LeWM: 2 plans per 50-step episode) or where ``"is_init"`` is True. The plan and its state live in the
TensorDict (``("planner", "mean")`` = the plan ``[H, A]``, ``("planner", "std")``,
``("planner", "remaining")`` blocks left before replanning, ``("planner", "cost")``), carried between
steps by :meth:`LatentCEMPlanner.make_primer`, so several envs of a Collector plan and replan
independently. A replan warm-starts from the unexecuted tail of the previous plan (shifted, padded with
0; nothing is left of it with the default ``replan_every = H``). That bookkeeping, the input checks, the
generator and the precision are :class:`~aniso_rl.planners.mpc.LatentMPCPlanner`'s; this module is the CEM
optimiser.

The budgets of the presets (``planning_horizon``, ``optim_steps``, ``num_candidates``, ``top_k``,
``replan_every``) are named in :mod:`aniso_rl.planners.budgets` (``CEM_BUDGETS["paper"]``, ``"cpu"``,
``"smoke"``, and the per-env tuned ones, the same numbers as the recipes' yaml):
``LatentCEMPlanner(env, **CEM_BUDGETS["paper"].as_kwargs())``.

A train-mode world model is planned with in eval mode (BatchNorm on running statistics) and left in the
mode it was in, here and in :class:`~aniso_rl.envs.model_based.LatentWorldModelEnv`'s steps. A planner that
a ``Collector`` ran stays picklable (the env drops the collector's weakref from its pickled state).
"""

from __future__ import annotations

import torch
from torch import Tensor

from ..envs.model_based import LatentWorldModelEnv
from ..validation import as_int
from .mpc import LatentMPCPlanner, PlanProblem

__all__ = ["LatentCEMPlanner"]


class LatentCEMPlanner(LatentMPCPlanner):
    """Latent CEM MPC planner (LeWM) with TorchRL's ``MPCPlannerBase`` contract.

    Args:
        env: the :class:`LatentWorldModelEnv` holding the world model, the cost and the action spec (the
            same object TorchRL's ``CEMPlanner`` would plan on; build both from one env to compare them).
            :meth:`from_world_model` builds it for you.
        planning_horizon: H blocks (5). optim_steps: CEM iterations (30). num_candidates: N (300).
        top_k: K elites (30).
        replan_every: blocks executed before replanning, in ``[1, H]`` (default H: the whole plan, as LeWM).
        init_std: initial std of every plan entry (1, normalised action space).
        keep_mean: evaluate the current mean as candidate 0 of every iteration (LeWM: True).
        clamp_candidates: clip sampled plans into a ``Bounded`` action spec (as TorchRL's planners do).
        seed: seed of the planner's own ``torch.Generator`` (the global RNG is never touched).
        precision: ``"fp32"``, ``"bf16"`` or ``"auto"`` (:mod:`aniso_rl.precision`): the dtype of the
            predictor's transformer blocks in the rollout. Candidates, elites, the final LayerNorm,
            ``pred_proj`` and the cost stay fp32 in every mode.
        pixels_key, goal_pixels_key: float, normalised ``[.., 3, H, W]`` frames (see
            :class:`~aniso_rl.envs.transforms.ModelPixels`), encoded when the latents below are absent.
        embedding_key, goal_embedding_key: latents ``[.., D]`` used instead of pixels when present
            (default: the env's keys).
        is_init_key, action_key, mean_key, std_key, remaining_key, cost_key: TensorDict keys.

    Inputs (batch ``[*B]``, any number of dims): pixels or latents of the current frame and of the goal,
    optionally the planner state and ``is_init``. Outputs: ``action_key`` ``[*B, A]`` (the block to execute,
    projected into the action spec), ``mean_key`` ``[*B, H, A]`` (the whole plan), ``std_key``
    ``[*B, H, A]``, ``remaining_key`` int64 ``[*B, 1]``, ``cost_key`` ``[*B, 1]``. Nothing else is written.

    Example:
        >>> from tensordict import TensorDict
        >>> from aniso_rl.modules import LeWorldModel, world_model_config
        >>> from aniso_rl.planners import CEM_BUDGETS
        >>> model = LeWorldModel(world_model_config("smoke")).eval()
        >>> planner = LatentCEMPlanner.from_world_model(
        ...     model, planning_horizon=5, optim_steps=2, num_candidates=16, top_k=4, seed=0)
        >>> td = TensorDict({"pixels": torch.randn(2, 3, 32, 32), ("goal", "pixels"): torch.randn(2, 3, 32, 32)}, [2])
        >>> out = planner(td)
        >>> out["action"].shape, out["planner", "mean"].shape, out["planner", "remaining"].tolist()
        (torch.Size([2, 10]), torch.Size([2, 5, 10]), [[4], [4]])

        A preset's budget by name (the smoke preset's: 16 candidates, 4 elites, 2 iterations):

        >>> planner = LatentCEMPlanner(planner.env, **CEM_BUDGETS["smoke"].as_kwargs(), seed=0)
        >>> planner.num_candidates, planner.optim_steps, planner.replan_every
        (16, 2, 5)
    """

    def __init__(
        self,
        env: LatentWorldModelEnv,
        planning_horizon: int = 5,
        optim_steps: int = 30,
        num_candidates: int = 300,
        top_k: int = 30,
        *,
        keep_mean: bool = True,
        **kwargs,
    ):
        # integers only: planning_horizon=2.5 or num_candidates=2.5 is refused, not truncated
        optim_steps = as_int("optim_steps", optim_steps, low=1)
        num_candidates = as_int("num_candidates", num_candidates, low=2)
        top_k = as_int("top_k", top_k)
        if not 2 <= top_k <= num_candidates:
            raise ValueError(f"need 2 <= top_k <= num_candidates (the std of 1 elite is undefined), got "
                             f"top_k={top_k}, num_candidates={num_candidates}")
        self.optim_steps, self.num_candidates, self.top_k = int(optim_steps), int(num_candidates), int(top_k)
        self.keep_mean = bool(keep_mean)
        super().__init__(env, planning_horizon, **kwargs)

    def _optimise(self, problem: PlanProblem, mean: Tensor, std: Tensor, carry, fresh):
        """CEM: ``optim_steps`` x (sample N around the mean, one rollout, refit to the K best)."""
        mean, std, best, _ = self._cem(problem, mean, std)
        return mean, std, best, carry

    def _cem(self, problem: PlanProblem, mean: Tensor, std: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """The CEM iterations: final mean and std ``[B, H, A]``, best cost ``[B]`` and elites ``[B, K, H, A]``
        (best first) of the last iteration."""
        b, h, a, n, k = problem.batch, problem.horizon, problem.action_dim, self.num_candidates, self.top_k
        with torch.inference_mode():
            for _ in range(self.optim_steps):
                noise = problem.randn(n)
                cand = torch.addcmul(mean.unsqueeze(1), std.unsqueeze(1), noise)  # [B, N, H, A]
                if self.keep_mean:
                    cand[:, 0] = mean
                cand = problem.clamp(cand)
                cost = problem.cost(cand)  # all candidates of all envs in one rollout call: [B, N]
                top_cost, top_idx = cost.topk(k, dim=1, largest=False)
                elites = cand.gather(1, top_idx[:, :, None, None].expand(b, k, h, a))  # [B, K, H, A]
                mean, std = elites.mean(1), elites.std(1)
            best = top_cost[:, 0]
        return mean, std, best, elites
