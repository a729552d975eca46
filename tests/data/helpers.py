"""Helpers shared by the data tests."""

import torch
from tensordict import TensorDict


def rows_equal(a, b) -> bool:
    """Exact equality of two row TensorDicts, NaN == NaN."""
    if set(a.keys()) != set(b.keys()):
        return False
    for key in a.keys():
        x, y = a[key], b[key]
        if x.shape != y.shape or x.dtype != y.dtype:
            return False
        if x.is_floating_point():
            if not (x.isnan() == y.isnan()).all() or not (x.nan_to_num(0.0) == y.nan_to_num(0.0)).all():
                return False
        elif not (x == y).all():
            return False
    return True


def synthetic_rows(lengths, first_episode=0, side=8, action_dim=2, seed=0) -> TensorDict:
    """Rows of episodes with the given row counts whose content encodes (episode, step).

    action[:, 0] = 1000 * episode + step, action[:, 1] = random; NaN on each episode's last row.
    pixels[..., 0] = step % 256, pixels[..., 1] = episode % 256, pixels[..., 2] = random noise.
    state[:, 0] = episode, state[:, 1] = step.
    """
    g = torch.Generator().manual_seed(seed)
    parts = []
    for i, n in enumerate(lengths):
        ep = first_episode + i
        step = torch.arange(n)
        action = torch.stack([1000.0 * ep + step, torch.randn(n, generator=g)], -1)[:, :action_dim].float()
        if action_dim > 2:
            action = torch.cat([action, torch.randn(n, action_dim - 2, generator=g)], -1)
        action[-1] = float("nan")
        pixels = torch.randint(0, 256, (n, side, side, 3), generator=g, dtype=torch.uint8)
        pixels[..., 0] = (step % 256).to(torch.uint8).view(n, 1, 1)
        pixels[..., 1] = ep % 256
        state = torch.stack([torch.full((n,), float(ep)), step.double(), torch.randn(n, generator=g).double()], -1)
        parts.append(TensorDict({
            "pixels": pixels, "action": action, "state": state, "proprio": state[:, 1:].clone(),
            "goal_state": torch.zeros(n, 2, dtype=torch.float64), "episode": torch.full((n,), ep),
            "step": step,
        }, batch_size=[n]))
    return torch.cat(parts)


def write_dataset(path, shards_lengths, meta=None, pixel_storage=None):
    """Write a complete dataset from synthetic shards (a list of lists of episode lengths)."""
    from aniso_rl.data.storage import finalize_dataset, prepare_dataset_dir, write_shard

    prepare_dataset_dir(path, {"kind": "synthetic", "shards": shards_lengths})
    ep = 0
    for i, lengths in enumerate(shards_lengths):
        write_shard(path, i, synthetic_rows(lengths, first_episode=ep, seed=i), pixel_storage=pixel_storage)
        ep += len(lengths)
    return finalize_dataset(path, len(shards_lengths), meta or {"env_name": "synthetic"})
