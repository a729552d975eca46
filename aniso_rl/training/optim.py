"""LeWM's optimiser recipe: AdamW groups (model / target logits), warmup + cosine stepped per batch.

docs/lewm.md "Training and planning": AdamW, lr 5e-5, weight decay 1e-3 for the model and 0 for the target
logits (paper Table "Implementation settings": same learning-rate schedule for both), linear warmup over
the first 1 % of the budget, then cosine to 0, stepped every batch; gradient clipping at norm 1.0 (done
by the trainer). The Lambda-Reg logits are clipped into the kappa box after every optimiser step by a
step post-hook that the loss owns and registers: ``loss.attach(optimizer)``
(:meth:`~aniso_rl.objectives.LeWMLoss.attach`, :meth:`~aniso_rl.objectives.LambdaRegLoss.attach`).
"""

from __future__ import annotations

import math

import torch
from torch import nn

__all__ = ["make_optimizer", "warmup_cosine_schedule", "warmup_cosine_factor", "WarmupCosineLR"]


def make_optimizer(
    model_parameters,
    target_parameters=(),
    *,
    lr: float = 5e-5,
    weight_decay: float = 1e-3,
    betas: tuple[float, float] = (0.9, 0.999),
    eps: float = 1e-8,
) -> torch.optim.AdamW:
    """AdamW with two groups: ``model`` (weight decay) and ``target`` (the Lambda-Reg logits, decay 0).

    Args:
        model_parameters: encoder / predictor / projector / action-encoder parameters.
        target_parameters: the target logits (``LeWMLoss.target_parameters()``), possibly empty.
        lr, weight_decay, betas, eps: AdamW settings (LeWM: 5e-5, 1e-3, torch's defaults).

    The target logits must stay in the kappa box: attach the loss, ``loss.attach(opt)``, which clips
    them after every step.

    Example:
        >>> from aniso_rl.objectives import LambdaRegLoss
        >>> loss = LambdaRegLoss(4, kappa=2.0)
        >>> opt = make_optimizer(nn.Linear(2, 2).parameters(), loss.parameters())
        >>> handle = loss.attach(opt)
        >>> [g["weight_decay"] for g in opt.param_groups]
        [0.001, 0.0]
    """
    groups = [{"params": list(model_parameters), "weight_decay": weight_decay, "name": "model"}]
    target_parameters = list(target_parameters)
    if target_parameters:
        groups.append({"params": target_parameters, "weight_decay": 0.0, "name": "target"})
    return torch.optim.AdamW(groups, lr=lr, betas=betas, eps=eps)


def warmup_cosine_factor(step: int, total_steps: int, warmup_steps: int, min_factor: float = 0.0) -> float:
    """Learning-rate multiplier: linear warmup 1/w .. 1 over ``warmup_steps``, then cosine to ``min_factor``.

    The closed form of :class:`WarmupCosineLR` (which computes it with torch's schedulers), and the
    reference its tests compare with.

    Example:
        >>> [round(warmup_cosine_factor(s, 10, 2), 4) for s in (0, 1, 2, 6, 10)]
        [0.5, 1.0, 1.0, 0.5, 0.0]
    """
    if total_steps <= 0:
        raise ValueError(f"total_steps must be positive, got {total_steps}")
    if step < warmup_steps:
        return (step + 1) / warmup_steps
    progress = min(1.0, (step - warmup_steps) / max(1, total_steps - warmup_steps))
    return min_factor + (1 - min_factor) * 0.5 * (1 + math.cos(math.pi * progress))


class WarmupCosineLR(torch.optim.lr_scheduler.SequentialLR):
    """``SequentialLR(LinearLR, CosineAnnealingLR)``: warmup 1/w .. 1 over ``w`` steps, then cosine to
    ``min_factor`` at ``total_steps`` (:func:`warmup_cosine_factor` is its closed form).

    Step by step the learning rates equal ``lr * warmup_cosine_factor(step, total_steps, w)`` up to
    float rounding (``CosineAnnealingLR`` updates recursively: measured 1e-9 relative / 7e-19 absolute
    at lr 5e-5 over a 200k-step horizon, all of it in the last steps where the rate is ~0;
    ``tests/training/test_optim.py``).

    Differences from torch's pieces, kept on purpose:

    * ``T_max = max(1, total_steps - w)``: a warmup of the whole horizon (``warmup_fraction=1``) would
      give ``CosineAnnealingLR`` a zero period (``ZeroDivisionError``).
    * :meth:`load_state_dict` also takes the state of the ``LambdaLR`` that
      :func:`warmup_cosine_schedule` returned before (aniso-rl 0.1.0 checkpoints): it replays the
      schedule to that step, so an interrupted run resumes across the upgrade.
    """

    def __init__(self, optimizer: torch.optim.Optimizer, total_steps: int, warmup_steps: int, min_factor: float = 0.0):
        if total_steps <= 0:
            raise ValueError(f"total_steps must be positive, got {total_steps}")
        if warmup_steps < 1:
            raise ValueError(f"warmup_steps must be >= 1, got {warmup_steps}")
        base = {g.get("initial_lr", g["lr"]) for g in optimizer.param_groups}
        if min_factor and len(base) > 1:
            # CosineAnnealingLR's eta_min is one absolute rate for every group, not a fraction of each
            raise ValueError(f"min_factor > 0 needs one learning rate for all groups, got {sorted(base)}")
        self.total_steps, self.warmup_steps, self.min_factor = int(total_steps), int(warmup_steps), float(min_factor)
        w = self.warmup_steps
        # LinearLR's factor at step s <= w - 1 is 1/w + (1 - 1/w) s / (w - 1) = (s + 1) / w
        warmup = torch.optim.lr_scheduler.LinearLR(optimizer, start_factor=1.0 / w, end_factor=1.0,
                                                   total_iters=w - 1)
        cosine = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=max(1, total_steps - w),
                                                            eta_min=self.min_factor * max(base))
        super().__init__(optimizer, [warmup, cosine], milestones=[w])

    def load_state_dict(self, state_dict: dict) -> None:
        if "lr_lambdas" not in state_dict:
            return super().load_state_dict(state_dict)
        # A LambdaLR state (same schedule, stored as "step e, rates r"): replay e steps on a stand-in
        # optimizer with the same initial rates, load that state, then take the stored rates exactly
        # (the replay differs from them by float rounding only). 100k steps: 1.3 s (measured), once per resume.
        stand_in = torch.optim.SGD([{"params": [torch.zeros(1, requires_grad=True)], "lr": g["initial_lr"]}
                                    for g in self.optimizer.param_groups])
        replay = WarmupCosineLR(stand_in, self.total_steps, self.warmup_steps, self.min_factor)
        for _ in range(int(state_dict["last_epoch"])):
            stand_in.step()  # no gradients: a no-op that keeps torch's "step order" check quiet
            replay.step()
        super().load_state_dict(replay.state_dict())
        for group, lr in zip(self.optimizer.param_groups, state_dict["_last_lr"], strict=True):
            group["lr"] = lr
        self._last_lr = list(state_dict["_last_lr"])


def warmup_cosine_schedule(
    optimizer: torch.optim.Optimizer, total_steps: int, warmup_fraction: float = 0.01, min_factor: float = 0.0
) -> WarmupCosineLR:
    """LeWM's schedule for all groups: warmup over ``warmup_fraction`` of the budget (LeWM: 1 %), then
    cosine to ``min_factor``; a :class:`WarmupCosineLR` (torch's ``SequentialLR(LinearLR,
    CosineAnnealingLR)``), stepped once per batch.

    Example:
        >>> opt = torch.optim.AdamW(nn.Linear(2, 2).parameters(), lr=1.0)
        >>> sched = warmup_cosine_schedule(opt, total_steps=10, warmup_fraction=0.2)  # w = 2 steps
        >>> lrs = []
        >>> for _ in range(10):
        ...     lrs.append(round(opt.param_groups[0]["lr"], 4)); opt.step(); sched.step()
        >>> lrs
        [0.5, 1.0, 1.0, 0.9619, 0.8536, 0.6913, 0.5, 0.3087, 0.1464, 0.0381]
    """
    warmup = max(1, int(round(warmup_fraction * total_steps)))
    return WarmupCosineLR(optimizer, total_steps, warmup, min_factor)
