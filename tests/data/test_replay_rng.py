"""Exact resume of clip replay: the sampler's RNG state round-trips through a weights_only checkpoint."""

import pytest
import torch

from aniso_rl.data import make_clip_replay_buffer

from .helpers import write_dataset

K_BEFORE, M_AFTER = 3, 4


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    return write_dataset(tmp_path_factory.mktemp("rng") / "ds", [[20, 33, 41, 26, 60], [22, 47, 35, 28, 50]])


def _build(ds, **kwargs):
    # the training recipe's construction: train split, seeded sampler
    return make_clip_replay_buffer(ds, num_frames=4, frameskip=5, batch_size=16, split="train", val_fraction=0.2,
                                   split_seed=0, **kwargs)


def _batches(rb, n):
    return [rb.sample() for _ in range(n)]


def _assert_same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        for key in ("index", "episode", "step", "action", "pixels", "state"):
            assert torch.equal(x[key], y[key]), key


def _checkpoint_round_trip(state, tmp_path):
    torch.save({"replay_rng": state}, tmp_path / "ckpt.pt")
    return torch.load(tmp_path / "ckpt.pt", weights_only=True)["replay_rng"]  # tensors / ints / dicts only


def test_restored_state_in_a_fresh_buffer_gives_the_same_batches(synthetic, tmp_path):
    rb = _build(synthetic, seed=7)
    _batches(rb, K_BEFORE)
    state = rb.get_rng_state()
    assert set(state) == {"version", "generator"} and state["generator"].dtype == torch.uint8
    expected = _batches(rb, M_AFTER)

    fresh = _build(synthetic, seed=7)  # as after a restart: a new process would build the same buffer
    fresh.set_rng_state(_checkpoint_round_trip(state, tmp_path))
    _assert_same(_batches(fresh, M_AFTER), expected)

    # without the state, a fresh buffer replays the start of the stream instead: the state mattered
    replayed = _batches(_build(synthetic, seed=7), 1)[0]
    assert not torch.equal(replayed["index"], expected[0]["index"])


def test_state_is_a_copy_and_does_not_move_with_sampling(synthetic):
    rb = _build(synthetic, seed=1)
    state = rb.get_rng_state()
    first = _batches(rb, 2)
    rb.set_rng_state(state)  # rewinding the same buffer works too
    _assert_same(_batches(rb, 2), first)


def test_unseeded_buffer_saves_the_global_generator(synthetic, tmp_path):
    rb = _build(synthetic)
    _batches(rb, K_BEFORE)
    state = rb.get_rng_state()
    assert set(state) == {"version", "global_generator"}
    expected = _batches(rb, M_AFTER)
    torch.manual_seed(12345)  # what a restart does to the global generator
    fresh = _build(synthetic)
    fresh.set_rng_state(_checkpoint_round_trip(state, tmp_path))
    _assert_same(_batches(fresh, M_AFTER), expected)


def test_mismatched_states_are_refused(synthetic):
    seeded, unseeded = _build(synthetic, seed=0), _build(synthetic)
    with pytest.raises(ValueError, match="seeded and needs a state with 'generator'"):
        seeded.set_rng_state(unseeded.get_rng_state())
    with pytest.raises(ValueError, match="unseeded and needs a state with 'global_generator'"):
        unseeded.set_rng_state(seeded.get_rng_state())
    with pytest.raises(ValueError, match="not a ClipReplayBuffer RNG state"):
        seeded.set_rng_state({"generator": torch.zeros(3)})


def test_prefetching_buffer_cannot_promise_an_exact_resume(synthetic):
    rb = _build(synthetic, seed=0, prefetch=2)
    with pytest.raises(RuntimeError, match="exact resume needs prefetch=None"):
        rb.get_rng_state()


def test_sampling_ahead_gives_the_same_batches_and_resume_state(fake_dataset):
    """The next batch drawn in a background thread: the same batches in the same order, and a state
    saved mid-stream resumes (in either kind of buffer) exactly where the plain buffer would."""
    from aniso_rl.data import make_clip_replay_buffer

    kwargs = dict(num_frames=3, frameskip=2, batch_size=8, seed=11)
    plain = make_clip_replay_buffer(fake_dataset, **kwargs)
    ahead = make_clip_replay_buffer(fake_dataset, sample_ahead=True, **kwargs)
    for _ in range(3):
        a, b = plain.sample(), ahead.sample()
        assert torch.equal(a["pixels"], b["pixels"]) and torch.equal(a["index"], b["index"])
    state = ahead.get_rng_state()
    assert torch.equal(state["generator"], plain.get_rng_state()["generator"])
    expected = [plain.sample()["index"] for _ in range(2)]
    for buffer in (make_clip_replay_buffer(fake_dataset, sample_ahead=True, **kwargs),
                   make_clip_replay_buffer(fake_dataset, **kwargs), ahead):
        buffer.sample()
        buffer.set_rng_state(state)
        assert all(torch.equal(buffer.sample()["index"], e) for e in expected)
    with pytest.raises(ValueError, match="samples only its own batch size"):
        ahead.sample(4)
    with pytest.raises(ValueError, match="needs a seeded buffer"):
        make_clip_replay_buffer(fake_dataset, num_frames=3, frameskip=2, batch_size=8, sample_ahead=True)
