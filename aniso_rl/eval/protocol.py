"""LeWM's evaluation protocol: start/goal pairs from dataset rows, and success-rate statistics.

docs/lewm.md "Training and planning": 50 start/goal pairs drawn with a fixed seed from dataset
rows whose episode has at least 25 more steps; the goal is the row 25 env steps later in the same
episode; the goal *image* is that recorded frame and the goal *state* (the success target) is derived
from that row's full state; the env is reset to the start row's full state; 50 env steps of budget;
success if the success test held at any step. The reference drew pairs from training episodes; we
default to held-out validation episodes (``split="val"``) and keep ``split="train"`` for LeWM's behaviour.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch

from ..data.replay import episodes_of_split
from ..data.storage import OfflineDataset

__all__ = ["EvalPairs", "sample_eval_pairs", "wilson_interval"]


@dataclass
class EvalPairs:
    """P start/goal pairs: dataset row indices and what the evaluation needs from them.

    Attributes:
        start_rows, goal_rows: int64 [P] row indices (goal = start + offset, same episode).
        start_state: float [P, S] full simulator states of the start rows (the env is reset to them).
        goal_full_state: float [P, S] full simulator states of the goal rows (the dataset's "state"),
            not the success target: the env derives that with ``goal_state_from_state``
            (:func:`~aniso_rl.eval.planning.goal_states_for_pairs`).
        goal_pixels: uint8 [P, H, W, 3] recorded goal frames (not re-rendered).
        start_pixels: uint8 [P, H, W, 3] recorded start frames.
        episodes: int64 [P].
    """

    start_rows: torch.Tensor
    goal_rows: torch.Tensor
    start_state: torch.Tensor
    goal_full_state: torch.Tensor
    goal_pixels: torch.Tensor
    start_pixels: torch.Tensor
    episodes: torch.Tensor

    def __len__(self) -> int:
        return int(self.start_rows.numel())

    def subset(self, index) -> "EvalPairs":
        """The pairs at ``index`` (int64 [P'] positions into these P pairs, in that order).

        Example:
            >>> import torch
            >>> n = torch.arange(4)
            >>> pairs = EvalPairs(n, n + 25, n[:, None].double(), n[:, None].double(),
            ...                   torch.zeros(4, 8, 8, 3, dtype=torch.uint8),
            ...                   torch.zeros(4, 8, 8, 3, dtype=torch.uint8), n)
            >>> pairs.subset(torch.tensor([3, 1])).goal_rows.tolist()
            [28, 26]
        """
        index = torch.as_tensor(index, dtype=torch.int64).flatten()
        p = len(self)
        if index.numel() and not bool(((index >= 0) & (index < p)).all()):
            raise IndexError(f"pair positions must lie in [0, {p}), got {index.tolist()}")
        return EvalPairs(**{f.name: getattr(self, f.name)[index] for f in dataclasses.fields(self)})


def sample_eval_pairs(
    dataset: OfflineDataset,
    num_pairs: int = 50,
    goal_offset: int = 25,
    seed: int = 0,
    split: str = "val",
    val_fraction: float = 0.05,
    split_seed: int = 0,
) -> EvalPairs:
    """Draw ``num_pairs`` distinct start rows uniformly (seeded) among rows with ``goal_offset`` more steps.

    Without replacement: the success rate and its Wilson interval treat the P pairs as P independent
    trials, which repeated pairs are not. A split with fewer candidate rows than ``num_pairs`` is refused.

    Args:
        dataset: the offline dataset (rows with "episode", "step", "state", "pixels").
        num_pairs: P (LeWM: 50). goal_offset: env steps from start to goal (LeWM: 25).
        seed: the pair-sampling seed.
        split: ``"val"`` (held-out episodes, default), ``"train"`` (LeWM's behaviour) or ``"all"``;
            with the same ``val_fraction`` / ``split_seed`` as the training replay buffer.

    Raises:
        ValueError: ``num_pairs`` or ``goal_offset`` < 1; no episode of the split longer than
            ``goal_offset``; fewer candidate start rows in the split than ``num_pairs`` (the message
            gives their number).

    Example:
        >>> pairs = sample_eval_pairs(dataset, 50, 25, seed=0)  # doctest: +SKIP
        >>> bool((pairs.goal_rows - pairs.start_rows == 25).all())  # doctest: +SKIP
        True
    """
    if num_pairs < 1 or goal_offset < 1:
        raise ValueError(f"num_pairs and goal_offset must be >= 1, got {num_pairs}, {goal_offset}")
    ids, offsets, lengths = dataset.episode_bounds()
    chosen = episodes_of_split(ids, split, val_fraction, split_seed)
    keep = torch.isin(ids, chosen) & (lengths > goal_offset)
    # Valid start rows of episode e: offset_e .. offset_e + len_e - 1 - goal_offset.
    starts = [torch.arange(int(o), int(o + n - goal_offset)) for o, n in zip(offsets[keep], lengths[keep])]
    if not starts:
        raise ValueError(f"no episode of split {split!r} has more than {goal_offset} steps")
    candidates = torch.cat(starts)
    if candidates.numel() < num_pairs:
        # Drawing with replacement would repeat pairs (200 draws from the smoke split's candidates give 85
        # distinct ones) while the rate and its Wilson interval count every draw as independent.
        n = candidates.numel()
        raise ValueError(
            f"split {split!r} (val_fraction={val_fraction}, split_seed={split_seed}) has {n} candidate start rows "
            f"(rows with {goal_offset} more steps, in {len(starts)} episodes), fewer than num_pairs={num_pairs}: "
            f"pairs are drawn without replacement; ask for at most {n}, or use more episodes")
    gen = torch.Generator().manual_seed(int(seed))
    pick = torch.randperm(candidates.numel(), generator=gen)[:num_pairs]
    start_rows = candidates[pick].sort().values
    goal_rows = start_rows + goal_offset
    rows = dataset.rows
    episodes = rows["episode"][start_rows].long()
    if not torch.equal(episodes, rows["episode"][goal_rows].long()):
        raise RuntimeError("a goal row left its episode: the dataset rows are not grouped by episode")
    return EvalPairs(
        start_rows=start_rows,
        goal_rows=goal_rows,
        start_state=rows["state"][start_rows].clone(),
        goal_full_state=rows["state"][goal_rows].clone(),
        goal_pixels=dataset.pixels[goal_rows].clone(),
        start_pixels=dataset.pixels[start_rows].clone(),
        episodes=episodes,
    )


def wilson_interval(successes: int, trials: int, confidence_level: float = 0.95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (95 % by default), as ``(low, high)`` floats.

    SciPy's ``binomtest(k, n).proportion_ci(method="wilson")`` (no continuity correction); it agrees
    with the closed form to 4e-16 for every k <= n <= 200 (``tests/eval/test_protocol_stats.py``) and
    returns exactly 0 at k = 0 and 1 at k = n (where the closed form's cancellation leaves ~1e-17).

    Example:
        >>> lo, hi = wilson_interval(45, 50)
        >>> round(lo, 3), round(hi, 3)
        (0.786, 0.957)
        >>> wilson_interval(0, 50)[0]
        0.0
    """
    from scipy.stats import binomtest

    if isinstance(trials, bool) or int(trials) != trials or trials <= 0:
        raise ValueError(f"trials must be a positive integer, got {trials}")
    if int(successes) != successes or not 0 <= successes <= trials:
        raise ValueError(f"successes must be an integer in [0, {trials}], got {successes}")
    ci = binomtest(int(successes), int(trials)).proportion_ci(confidence_level=confidence_level, method="wilson")
    return float(ci.low), float(ci.high)
