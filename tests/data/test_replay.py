"""Clip replay: slices stay in episodes, frameskip, action blocks, z-scoring, split, weighting."""

import numpy as np
import pytest
import torch

from aniso_rl.data import ClipTransform, make_clip_replay_buffer, split_episodes
from aniso_rl.envs.pixels import from_model_pixels

from .helpers import write_dataset

T, K = 4, 5  # LeWM: 4 frames, frameskip 5 -> slices of 20 rows


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    # 40 episodes; 3 of them shorter than a slice (must never be sampled), lengths 20 (exactly one clip) up
    lengths = [[20, 33, 7, 41, 26, 19, 60, 21, 25, 30], [22, 47, 35, 28, 3, 50, 24, 31, 29, 20] * 3]
    return write_dataset(tmp_path_factory.mktemp("syn") / "ds", lengths)


def _row_lookup(ds):
    ids, offsets, _ = ds.episode_bounds()
    table = torch.full((int(ids.max()) + 1,), -1)
    table[ids] = offsets
    return table


def test_clips_match_the_raw_rows(synthetic):
    ds = synthetic
    rb = make_clip_replay_buffer(ds, num_frames=T, frameskip=K, batch_size=64, split="all", seed=0)
    batch = rb.sample()
    assert batch.shape == (64, T)
    assert batch["pixels"].shape == (64, T, 3, 8, 8) and batch["pixels"].dtype == torch.float32
    assert batch["action"].shape == (64, T, K * 2)
    episode, step = batch["episode"], batch["step"]
    # never crosses an episode; kept frames are K raw steps apart; the slice fits in the episode
    assert (episode == episode[:, :1]).all()
    assert (step == step[:, :1] + K * torch.arange(T)).all()
    lengths = ds.episode_bounds()[2][episode[:, 0]]
    assert (step[:, 0] + T * K <= lengths).all()
    # state and index come from exactly those rows
    first = _row_lookup(ds)
    rows = first[episode] + step
    assert torch.equal(batch["index"], rows)
    assert torch.equal(batch["state"], ds.rows["state"][rows])
    # pixels were gathered from the right rows (channel 0 encodes the step, channel 1 the episode)
    raw = from_model_pixels(batch["pixels"])
    assert torch.equal(raw, ds.pixels[:][rows])
    assert (raw[..., 0].flatten(2) == (step % 256).unsqueeze(-1).to(torch.uint8)).all()
    # action blocks: z-scored raw actions of rows t .. t+K-1 of every kept frame t, NaN -> 0
    valid = ds.rows["action"][ds.rows["action"].isfinite().all(-1)].double()
    mean, std = valid.mean(0), valid.std(0, correction=0)
    raw_rows = rows.unsqueeze(-1) + torch.arange(K)  # [B, T, K]
    expected = ((ds.rows["action"][raw_rows].double() - mean) / std).nan_to_num(0.0).flatten(-2).float()
    torch.testing.assert_close(batch["action"], expected, rtol=1e-5, atol=1e-5)


def test_last_block_reaching_the_episode_end_is_zero(synthetic):
    rb = make_clip_replay_buffer(synthetic, num_frames=T, frameskip=K, batch_size=256, split="all", seed=1)
    lengths = synthetic.episode_bounds()[2]
    seen_end = 0
    for _ in range(4):
        batch = rb.sample()
        assert batch["action"].isfinite().all()
        ends = batch["step"][:, 0] + T * K == lengths[batch["episode"][:, 0]]
        seen_end += int(ends.sum())
        # the final raw action (NaN in storage) is the last entry pair of the last block
        assert (batch["action"][ends, -1, -2:] == 0).all()
        # ... and z-scoring really happened elsewhere: the raw value 1000 * episode + step is gone
        assert batch["action"][..., 0].abs().max() < 10
    assert seen_end > 0


def test_zscore_uses_dataset_statistics(synthetic):
    transform = ClipTransform(T, K, torch.tensor([1.0, -2.0]), torch.tensor([2.0, 0.5]))
    from tensordict import TensorDict

    rows = TensorDict(
        {
            "action": torch.tensor([3.0, -1.0]).expand(2, T * K, 2).clone(),
            "pixels": torch.zeros(2, T * K, 4, 4, 3, dtype=torch.uint8),
        },
        [2, T * K],
    )
    out = transform(rows)
    assert torch.equal(out["action"], torch.tensor([1.0, 2.0]).repeat(K).expand(2, T, 2 * K))
    # and the buffer hands the dataset's own statistics to its transform
    rb = make_clip_replay_buffer(synthetic, split="all")
    torch.testing.assert_close(rb.transform[0].action_mean, synthetic.action_mean)
    torch.testing.assert_close(rb.transform[0].action_std, synthetic.action_std)


def test_episode_level_split(synthetic):
    ids = synthetic.episode_bounds()[0]
    train, val = split_episodes(ids, val_fraction=0.25, split_seed=3)
    assert len(val) == 10 and not torch.isin(train, val).any()
    assert torch.equal(torch.cat([train, val]).sort().values, ids)
    assert not torch.equal(split_episodes(ids, 0.25, split_seed=4)[1], val)  # seeded
    assert torch.equal(split_episodes(ids, 0.25, split_seed=3)[1], val)
    kwargs = dict(num_frames=T, frameskip=K, batch_size=256, val_fraction=0.25, split_seed=3, seed=0)
    rb_train = make_clip_replay_buffer(synthetic, split="train", **kwargs)
    rb_val = make_clip_replay_buffer(synthetic, split="val", **kwargs)
    seen_train = torch.cat([rb_train.sample()["episode"].flatten() for _ in range(8)]).unique()
    seen_val = torch.cat([rb_val.sample()["episode"].flatten() for _ in range(8)]).unique()
    assert torch.isin(seen_train, train).all() and torch.isin(seen_val, val).all()
    long_enough = ids[synthetic.episode_bounds()[2] >= T * K]
    assert set(seen_train.tolist()) == set(train.tolist()) & set(long_enough.tolist())  # all get sampled
    with pytest.raises(ValueError, match="split"):
        make_clip_replay_buffer(synthetic, split="test")


def test_weighting_uniform_over_clips_or_episodes(tmp_path):
    # one episode with 1 clip, one with 101 clips
    ds = write_dataset(tmp_path / "w", [[20, 120]])
    for weighting, (lo, hi) in {"clip": (0.0, 0.03), "episode": (0.42, 0.58)}.items():
        rb = make_clip_replay_buffer(ds, batch_size=1024, split="all", weighting=weighting, seed=0)
        frac_short = (rb.sample()["episode"][:, 0] == 0).float().mean().item()
        assert lo <= frac_short <= hi, (weighting, frac_short)
    assert make_clip_replay_buffer(ds, split="all").num_clips == 1 + 101


def test_full_batches_and_reproducible_seed(synthetic):
    a = make_clip_replay_buffer(synthetic, batch_size=32, split="all", seed=5)
    b = make_clip_replay_buffer(synthetic, batch_size=32, split="all", seed=5)
    for _ in range(3):
        x, y = a.sample(), b.sample()
        assert x.shape == (32, T) and torch.equal(x["index"], y["index"])
    assert a.sample(7).shape == (7, T)  # sample(n) counts clips


def test_resolution_and_short_episodes(tmp_path, synthetic):
    rb = make_clip_replay_buffer(synthetic, batch_size=8, split="all", resolution=4)
    assert rb.sample()["pixels"].shape == (8, T, 3, 4, 4)
    short = write_dataset(tmp_path / "short", [[5, 19]])
    # refused when the buffer is built, not at its first sample (inside a training loop)
    with pytest.raises(ValueError, match=r"longest 19 rows\) has the slice_len=20 rows .*num_frames=4 x frameskip=5"):
        make_clip_replay_buffer(short, split="all")


def test_collected_dataset_clips(fake_dataset):
    # the collected fake dataset with a shorter clip: states at kept frames are the raw rows'
    rb = make_clip_replay_buffer(fake_dataset, num_frames=3, frameskip=2, batch_size=16, split="all", seed=0)
    batch = rb.sample()
    rows = _row_lookup(fake_dataset)[batch["episode"]] + batch["step"]
    assert torch.equal(batch["proprio"], fake_dataset.rows["proprio"][rows])
    assert (batch["step"][:, 1:] - batch["step"][:, :-1] == 2).all()
    np.testing.assert_array_equal(batch["action"].shape, (16, 3, 4))


def test_torchrl_slice_sampler_contract(synthetic, monkeypatch):
    """EpisodeSliceSampler overrides two private SliceSampler methods (torchrl 0.15 has no public hook):
    pin their signatures, their return layout, and that ``sample()`` still goes through both."""
    import inspect

    from torchrl.data.replay_buffers.samplers import SliceSampler

    from aniso_rl.data import replay

    assert list(inspect.signature(SliceSampler._get_stop_and_length).parameters) == ["self", "storage", "fallback"]
    params = inspect.signature(SliceSampler._sample_slices).parameters
    assert list(params) == ["self", "lengths", "start_idx", "stop_idx", "seq_length", "num_slices", "storage_length",
                            "traj_idx", "storage"]
    assert params["traj_idx"].default is None and params["storage"].kind is inspect.Parameter.KEYWORD_ONLY
    calls = {}

    class Spy(replay.EpisodeSliceSampler):
        def _get_stop_and_length(self, storage, fallback=True):
            calls["stop"] = SliceSampler._get_stop_and_length(self, storage, fallback)  # torchrl's own
            return super()._get_stop_and_length(storage, fallback)

        def _sample_slices(self, *args, **kwargs):
            calls["slices"] = kwargs.get("traj_idx", args[6] if len(args) > 6 else None)
            return super()._sample_slices(*args, **kwargs)

    monkeypatch.setattr(replay, "EpisodeSliceSampler", Spy)
    rb = make_clip_replay_buffer(synthetic, batch_size=8, split="all", seed=0)
    assert isinstance(rb.sampler, Spy) and rb.sample().shape == (8, T)
    start, stop, lengths = calls["stop"]  # torchrl's table: one row per trajectory in storage
    assert start.shape == stop.shape == (40, 1) and lengths.shape == (40,) and int(lengths.sum()) == len(rb.storage)
    assert torch.equal(stop[:, 0] - start[:, 0] + 1, lengths)
    assert "slices" in calls  # the weighting hook was reached (traj_idx None: it draws the clip weights)
    # A torchrl without them fails at construction, not by silently sampling every episode uniformly.
    class Renamed(SliceSampler):
        def _sample_slices(self, lengths, start_idx, stop_idx, seq_length, num_slices, storage_length, *, storage):
            raise AssertionError("never reached")

    with pytest.raises(RuntimeError, match="_sample_slices.*traj_idx"):
        replay.check_slice_sampler_contract(Renamed)
