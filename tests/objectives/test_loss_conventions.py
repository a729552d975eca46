"""TorchRL conventions of the losses (issue 14): stock SliceSampler batches, out_keys == what is written,
``reduction``, the N-scaling of the statistic that the docstrings state, and no host sync per step."""

from __future__ import annotations

import contextlib
import doctest
import importlib

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import SliceSampler

from aniso_rl.modules import LeWorldModel, world_model_config
from aniso_rl.objectives import LambdaReg, LambdaRegLoss, LeWMLoss, SIGReg, lewm_quadrature
from aniso_rl.objectives.regularizers import _check_embeddings

D = 16


# ---- slice_len: a flat [B * T] SliceSampler batch ----------------------------------------------------
def _replay(layout="flat", episodes=6, length=20, batch=32, slice_len=4):
    ep = torch.arange(episodes).repeat_interleave(length)
    step = torch.arange(length).repeat(episodes)
    z = torch.randn(episodes * length, D, generator=torch.Generator().manual_seed(0))
    data = TensorDict({"episode": ep, "step": step, "embedding": z}, [episodes * length])
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(episodes * length), batch_size=batch,
                                sampler=SliceSampler(slice_len=slice_len, traj_key="episode", output_layout=layout))
    rb.extend(data)
    return rb


def test_slice_len_reshapes_a_stock_slice_sampler_batch():
    torch.manual_seed(0)
    batch = _replay().sample()
    assert batch.batch_size == (32,)  # the stock layout: 8 slices of 4, concatenated
    rows = batch.reshape(8, 4)
    # the layout slice_len relies on: each row is one episode's 4 consecutive steps
    assert (rows["episode"] == rows["episode"][:, :1]).all()
    assert (rows["step"].diff(dim=1) == 1).all()
    flat = LambdaRegLoss(D, num_directions=32, slice_len=4)(batch)
    shaped = LambdaRegLoss(D, num_directions=32)(rows)  # T = 4 slices of N = 8
    assert torch.equal(flat["loss_lambdareg"], shaped["loss_lambdareg"])  # the same tensor, reshaped
    # the stock batch without slice_len: the error says what to do
    with pytest.raises(ValueError, match="slice_len=T"):
        LambdaRegLoss(D, num_directions=32)(batch)


def test_batch_time_layout_needs_no_slice_len():
    torch.manual_seed(0)
    batch = _replay(layout="batch_time").sample()
    assert batch.batch_size == (8, 4)
    assert torch.isfinite(LambdaRegLoss(D, num_directions=32)(batch)["loss_lambdareg"])


def test_slice_len_validation():
    with pytest.raises(ValueError, match="30 embeddings is not a whole number of slices of slice_len=4"):
        LambdaRegLoss(D, num_directions=32, slice_len=4)(TensorDict({"embedding": torch.randn(30, D)}, [30]))
    with pytest.raises(ValueError, match=r"flat batch of embeddings \[B \* T, D\], got \(8, 4, 16\)"):
        LambdaRegLoss(D, num_directions=32, slice_len=4)(TensorDict({"embedding": torch.randn(8, 4, D)}, [8, 4]))
    with pytest.raises(ValueError, match="slice_len must be >= 1"):
        LambdaRegLoss(D, slice_len=0)
    with pytest.raises(TypeError, match="slice_len must be an integer"):
        LambdaRegLoss(D, slice_len=4.0)


# ---- the statistic scales with N (the docstring's numbers) ---------------------------------------------
def test_collapsed_statistic_grows_with_n_gaussian_does_not():
    q = lewm_quadrature(dtype=torch.float64)
    per_sample = float((q.weights * (1 - torch.exp(-0.5 * q.knots**2)) ** 2).sum())  # z = 0: exact
    assert per_sample == pytest.approx(0.40205, abs=1e-5)
    reg = SIGReg(num_directions=1024)
    gen = torch.Generator().manual_seed(0)
    for n, collapsed in ((32, 12.87), (128, 51.46)):
        stat = float(reg(torch.zeros(4, n, 192), step=0))
        # every direction projects 0: the statistic is N * per_sample up to float32 sums (1e-6 relative)
        assert stat == pytest.approx(n * per_sample, rel=1e-5) and stat == pytest.approx(collapsed, abs=0.01)
        gauss = float(reg(torch.randn(4, n, 192, generator=gen), step=0))
        # ~1 at every N (measured 1.03-1.09 for N = 8..512): sum_k w_k (1 - exp(-t_k^2)) = 1.05 in expectation
        assert 0.8 < gauss < 1.3
    assert "0.402 N" in LambdaRegLoss.__doc__ and "N = 128" in LambdaRegLoss.__doc__


# ---- LeWMLoss: out_keys and reduction ------------------------------------------------------------------
def _clips(b=8, t=4):
    gen = torch.Generator().manual_seed(0)
    return TensorDict({"pixels": torch.randn(b, t, 3, 32, 32, generator=gen),
                       "action": torch.randn(b, t, 10, generator=gen)}, [b, t])


@pytest.mark.parametrize("regularizer", [None, "sigreg", "lambdareg"])
def test_lewm_out_keys_are_exactly_the_keys_written(regularizer):
    reg = {None: None, "sigreg": SIGReg(num_directions=16), "lambdareg": LambdaReg(32, 2.0, num_directions=16)}
    loss = LeWMLoss(LeWorldModel(world_model_config("smoke")), reg[regularizer])
    out = loss(_clips())
    assert sorted(out.keys()) == sorted(loss.out_keys)
    assert ("target_condition_number" in loss.out_keys) == (regularizer == "lambdareg")


def test_lambdareg_loss_out_keys_are_exactly_the_keys_written():
    loss = LambdaRegLoss(D, kappa=1.0, num_directions=16)
    assert sorted(loss(TensorDict({"embedding": torch.randn(8, 4, D)}, [8, 4])).keys()) == sorted(loss.out_keys)


def test_lewm_reduction():
    torch.manual_seed(0)
    model = LeWorldModel(world_model_config("smoke")).eval()  # eval: the same BatchNorm statistics each call
    td = _clips()
    out = {r: LeWMLoss(model, SIGReg(num_directions=16), reduction=r)(td) for r in ("mean", "sum", "none")}
    default = LeWMLoss(model, SIGReg(num_directions=16))(td)
    assert torch.equal(default["loss_prediction"], out["mean"]["loss_prediction"])
    none = out["none"]["loss_prediction"]
    assert none.shape == (8, 3, 32)  # [B, T - 1, D] squared errors
    # float32 sums in another order: 1e-6 relative
    torch.testing.assert_close(none.mean(), out["mean"]["loss_prediction"], rtol=1e-6, atol=0)
    torch.testing.assert_close(none.sum(), out["sum"]["loss_prediction"], rtol=1e-6, atol=0)
    for r in ("mean", "sum", "none"):  # the regulariser term is a batch statistic: a scalar for every reduction
        assert out[r]["loss_lambdareg"].shape == ()
    with pytest.raises(ValueError, match="reduction must be one of"):
        LeWMLoss(model, None, reduction="max")


# ---- host syncs and the NaN error path -----------------------------------------------------------------
@contextlib.contextmanager
def _count_host_reads():
    """Counts reads of tensor values into Python (bool / int / float / item / tolist): each is a host sync
    when the tensor is on a GPU."""
    calls = []
    originals = {name: getattr(torch.Tensor, name) for name in ("__bool__", "__int__", "__float__", "item", "tolist")}

    def wrap(name, fn):
        def counted(self, *args, **kwargs):
            calls.append(name)
            return fn(self, *args, **kwargs)
        return counted

    for name, fn in originals.items():
        setattr(torch.Tensor, name, wrap(name, fn))
    try:
        yield calls
    finally:
        for name, fn in originals.items():
            setattr(torch.Tensor, name, fn)


def test_no_host_reads_per_step_without_the_finite_check():
    # check_finite=False, warn_collapse=False: what the defaults do on an accelerator (both read CPU values)
    loss = LambdaRegLoss(D, kappa=2.0, num_directions=16, check_finite=False, warn_collapse=False)
    td = TensorDict({"embedding": torch.randn(8, 4, D)}, [8, 4])
    loss(td)  # the first call reads the step buffer once (its host mirror)
    with _count_host_reads() as calls:
        for _ in range(3):
            loss(td)["loss_lambdareg"].backward()
    assert calls == []
    assert int(loss.regularizer.step) == 4 and loss.regularizer.host_step() == 4  # the mirror follows


def test_lewm_loss_step_reads_nothing_to_the_host():
    model = LeWorldModel(world_model_config("smoke"))
    loss = LeWMLoss(model, LambdaReg(32, 2.0, num_directions=16, check_finite=False, warn_collapse=False))
    td = _clips()
    loss(td)
    with _count_host_reads() as calls:
        out = loss(td)
        (out["loss_prediction"] + out["loss_lambdareg"]).backward()
    assert calls == []


def test_step_mirror_follows_state_dict_loads_and_in_place_writes():
    reg = SIGReg(num_directions=8)
    z = torch.randn(2, 8, 4)
    reg(z)
    reg(z)
    assert reg.host_step() == 2
    reg.load_state_dict({**reg.state_dict(), "step": torch.tensor(40)})
    assert reg.host_step() == 40
    reg.step.fill_(7)
    assert reg.host_step() == 7
    reg.step = torch.tensor(11)  # a new buffer object
    assert reg.host_step() == 11
    # the directions of a call are seeded by the mirrored step: as with an explicit step
    assert torch.equal(reg.directions(4), reg.directions(4, step=11))


def test_finite_check_runs_on_cpu_only_by_default():
    nan = torch.full((2, 8, 4), float("nan"))
    with pytest.raises(ValueError, match="NaN or inf"):  # CPU: checked by default (the values are on the host)
        SIGReg(num_directions=8)(nan)
    assert torch.isnan(SIGReg(num_directions=8, check_finite=False)(nan))  # off: NaN propagates
    # Not on the host: by default nothing reads the values (a meta tensor has none: reading would raise).
    _check_embeddings(torch.empty(2, 8, 4, device="meta"))
    with pytest.raises(RuntimeError):  # check_finite=True does read them
        _check_embeddings(torch.empty(2, 8, 4, device="meta"), check_finite=True)
    with pytest.raises(TypeError, match="check_finite"):
        SIGReg(check_finite="yes")


def _nan_trainer(check_finite):
    from aniso_rl.training import Trainer, make_optimizer

    torch.manual_seed(0)
    model = LeWorldModel(world_model_config("smoke"))
    loss = LeWMLoss(model, LambdaReg(32, 2.0, num_directions=16, check_finite=check_finite))
    calls = []

    def sample():  # the third batch has a NaN frame: its embedding is NaN
        calls.append(1)
        td = _clips()
        if len(calls) == 3:
            td["pixels"][0, 0] = float("nan")
        return td

    opt = make_optimizer(loss.model_parameters(), loss.target_parameters(), lr=1e-3)
    loss.attach(opt)
    return Trainer(loss, opt, sample, 6, log_every=2, progress=False)


def test_nan_embeddings_end_as_a_clear_error_through_the_trainer():
    # The CPU default: the regulariser's own message at the bad step.
    with pytest.raises(ValueError, match="embeddings contain NaN or inf"):
        _nan_trainer(None).train()
    # A GPU's default (no per-step check): the trainer's lazy check at the next log step names the step.
    with pytest.raises(FloatingPointError, match="non-finite loss at step 3 \\(found at step 4\\)"):
        _nan_trainer(False).train()


@pytest.mark.parametrize("name", ["aniso_rl.objectives.lambdareg", "aniso_rl.objectives.lewm",
                                  "aniso_rl.objectives.regularizers"])
def test_docstring_examples(name):
    result = doctest.testmod(importlib.import_module(name))
    assert result.attempted > 0 and result.failed == 0
