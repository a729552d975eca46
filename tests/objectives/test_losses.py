"""LossModule contracts of LambdaRegLoss and LeWMLoss, and where the gradients go."""

import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict

from aniso_rl.modules import LeWorldModel, world_model_config
from aniso_rl.objectives import LambdaReg, LambdaRegLoss, LeWMLoss, SIGReg, slice_embeddings


def _td(b=32, t=4, d=16, key="embedding"):
    return TensorDict({key: torch.randn(b, t, d)}, [b, t])


# ---- LambdaRegLoss ---------------------------------------------------------------------------------
def test_default_keys_and_outputs():
    loss = LambdaRegLoss(16, kappa=2.0, num_directions=32)
    assert loss.tensor_keys.embedding == "embedding"
    out = loss(_td())
    assert set(out.keys()) == {"loss_lambdareg", "lambdareg_statistic", "target_condition_number",
                               "target_variance_min", "target_variance_max"}
    # Only loss_* keys carry gradient; diagnostics are detached.
    loss.target.alpha.data.uniform_(-0.3, 0.3)
    out = loss(_td())
    assert out["loss_lambdareg"].requires_grad
    for k in out.keys():
        if not k.startswith("loss_"):
            assert not out[k].requires_grad, k
    # one float32 product (coeff 0.09 stored in float32): <= 1 ulp, 6e-8 relative
    assert float(out["loss_lambdareg"].detach()) == pytest.approx(0.09 * float(out["lambdareg_statistic"]), rel=1e-6)


def test_set_keys_round_trip_nested_and_unknown():
    loss = LambdaRegLoss(16, num_directions=32)
    loss.set_keys(embedding=("encoder", "z"))
    assert loss.tensor_keys.embedding == ("encoder", "z")
    assert loss.in_keys == [("encoder", "z")]
    td = TensorDict({"encoder": {"z": torch.randn(32, 4, 16)}}, [32, 4])
    assert torch.isfinite(loss(td)["loss_lambdareg"])
    with pytest.raises(KeyError, match="not found"):
        loss(_td())
    loss.set_keys(embedding=None)  # back to the default
    assert loss.tensor_keys.embedding == "embedding"
    with pytest.raises(ValueError, match="not an accepted"):
        loss.set_keys(latent="z")


def test_per_slice_statistic_matches_manual_slicing():
    loss = LambdaRegLoss(16, kappa=1.0, num_directions=32, coeff=1.0)
    td = _td(b=20, t=3)
    z = td["embedding"]
    manual = SIGReg(num_directions=32)(z.transpose(0, 1), step=0)
    # the same ops on the same [T, N, D] view (kappa = 1 skips the scaling, coeff 1.0 is exact): bit-equal
    assert torch.equal(loss(td)["loss_lambdareg"], manual)
    # Several leading dims: [B1, B2, T, D] with time at -2 -> T slices of B1 * B2.
    z4 = torch.randn(5, 4, 3, 16)
    assert slice_embeddings(z4, -2).shape == (3, 20, 16)
    assert torch.equal(slice_embeddings(z4, -2)[1], z4[:, :, 1].reshape(20, 16))  # data movement only
    assert slice_embeddings(torch.randn(50, 16), None).shape == (1, 50, 16)


def test_bad_input_to_loss():
    loss = LambdaRegLoss(16, num_directions=32)
    with pytest.raises(ValueError, match="time_dim=None"):
        loss(TensorDict({"embedding": torch.randn(32, 16)}, [32]))
    with pytest.raises(ValueError, match="NaN"):
        loss(TensorDict({"embedding": torch.full((8, 4, 16), float("nan"))}, [8, 4]))
    with pytest.raises(ValueError, match="at least N = 2"):
        loss(TensorDict({"embedding": torch.randn(1, 4, 16)}, [1, 4]))
    with pytest.raises(ValueError, match="time_dim"):
        slice_embeddings(torch.randn(4, 4, 16), -1)
    with pytest.raises(ValueError, match="kappa"):
        LambdaRegLoss(16, kappa=0.9)


def test_parameters_are_only_the_logits_and_coeff_schedulable():
    loss = LambdaRegLoss(16, num_directions=32)
    params = list(loss.parameters())
    assert len(params) == 1 and params[0] is loss.target.alpha
    loss.coeff = 0.5  # torchrl schedulable buffer: in-place
    assert isinstance(loss.coeff, torch.Tensor) and float(loss.coeff) == 0.5


# ---- LeWMLoss --------------------------------------------------------------------------------------
def _clips(b=16, t=4, a=10, size=32):
    return TensorDict({"pixels": torch.randn(b, t, 3, size, size), "action": torch.randn(b, t, a)}, [b, t])


@pytest.mark.parametrize("kappa", [1.0, 2.0])
def test_lewm_loss_matches_the_formula_computed_by_hand(kappa):
    """The loss runs the model's TensorDictModules and a composed LambdaRegLoss; the numbers are the former
    tensor-API formula: encode -> predict -> MSE, plus coeff x the statistic per time step (mean over T)."""
    torch.manual_seed(0)
    model = LeWorldModel(world_model_config("smoke", dropout=0.1)).eval()  # eval: no dropout draws
    reg = SIGReg(num_directions=32) if kappa == 1 else LambdaReg(32, kappa=kappa, num_directions=32)
    if kappa > 1:
        with torch.no_grad():  # a learned, anisotropic target (inside the box)
            reg.target.alpha.uniform_(-0.3, 0.3)
    loss = LeWMLoss(model, reg, coeff=0.09)
    assert isinstance(loss.lambdareg, LambdaRegLoss) and loss.regularizer is reg
    td = _clips()
    td["action"][:, -1] = float("nan")  # the reference's last row per episode
    out = loss(td)
    z = model.encode(td["pixels"])
    u = model.encode_actions(torch.nan_to_num(td["action"]))
    pred = model.predict(z[:, :3], u[:, :3])
    # the same float32 ops on the same tensors (measured bit-equal); only the coeff product may round
    # differently (1 ulp = 6e-8): rtol 1e-6
    torch.testing.assert_close(out["loss_prediction"], F.mse_loss(pred, z[:, 1:]), rtol=1e-6, atol=0)
    statistic = reg(z.transpose(0, 1), step=0)  # T slices of N = B
    torch.testing.assert_close(out["lambdareg_statistic"], statistic.detach(), rtol=1e-6, atol=0)
    torch.testing.assert_close(out["loss_lambdareg"], 0.09 * statistic, rtol=1e-6, atol=0)
    torch.testing.assert_close(out["embedding_std"], z.detach().std(0).mean(0).mean(), rtol=1e-6, atol=0)
    assert ("target_condition_number" in out.keys()) == (kappa > 1)
    assert "regularizer_statistic" not in out.keys()  # one vocabulary: lambdareg_statistic


def test_logit_gradients_come_only_from_the_regulariser():
    model = LeWorldModel(world_model_config("smoke"))
    loss = LeWMLoss(model, LambdaReg(32, kappa=2.0, num_directions=32))
    out = loss(_clips())
    out["loss_prediction"].backward(retain_graph=True)
    alpha = loss.regularizer.target.alpha
    assert alpha.grad is None or torch.count_nonzero(alpha.grad) == 0
    enc_grad = next(model.encoder.parameters()).grad.clone()
    assert torch.count_nonzero(enc_grad) > 0  # prediction reaches the encoder
    out["loss_lambdareg"].backward()
    assert torch.count_nonzero(alpha.grad) > 0
    # The regulariser reaches the encoder but not the predictor.
    pred_param = model.predictor.module.pred_proj.net[0].weight  # (qkv gets 0 at init: AdaLN-zero gates)
    g_before = pred_param.grad.clone()
    model.zero_grad()
    loss(_clips())["loss_lambdareg"].backward()
    assert pred_param.grad is None or torch.count_nonzero(pred_param.grad) == 0
    assert torch.count_nonzero(g_before) > 0


def test_lewm_loss_without_regulariser_and_with_sigreg():
    model = LeWorldModel(world_model_config("smoke"))
    out = LeWMLoss(model, None)(_clips())
    assert float(out["loss_lambdareg"]) == 0.0 and float(out["lambdareg_statistic"]) == 0.0
    out = LeWMLoss(model, SIGReg(num_directions=32))(_clips())
    assert float(out["loss_lambdareg"]) > 0
    assert "target_condition_number" not in out.keys()


def test_lewm_loss_defaults_to_lewm_sigreg_and_none_is_the_explicit_ablation():
    import inspect

    model = LeWorldModel(world_model_config("smoke")).eval()
    loss = LeWMLoss(model)
    reg = loss.regularizer
    # LeWM's regulariser: SIGReg with 1024 directions, 17 knots on [0, 3], seed 0
    assert type(reg) is SIGReg and reg.num_directions == 1024 and reg.seed == 0
    assert reg.knots.numel() == 17 and float(reg.knots[-1]) == 3.0
    td = _clips()
    out = loss(td)
    assert float(out["loss_lambdareg"]) > 0 and "target_condition_number" not in out.keys()
    # the same as passing SIGReg() (same seeded directions at step 0): bit for bit
    assert torch.equal(out["loss_lambdareg"], LeWMLoss(model, SIGReg())(td)["loss_lambdareg"])
    assert LeWMLoss(model).regularizer is not reg  # a fresh one per loss: no shared step counter
    assert LeWMLoss(model, None).lambdareg is None and LeWMLoss(model, regularizer=None).regularizer is None
    assert repr(inspect.signature(LeWMLoss).parameters["regularizer"].default) == "SIGReg()"  # help() says so


def test_lewm_loss_bad_input_and_keys():
    model = LeWorldModel(world_model_config("smoke"))
    loss = LeWMLoss(model, SIGReg(num_directions=16))
    with pytest.raises(ValueError, match="T = 5"):
        loss(_clips(t=5))
    with pytest.raises(ValueError, match="B, T, 3, H, W"):
        loss(TensorDict({"pixels": torch.randn(4, 3, 32, 32), "action": torch.randn(4, 10)}, [4]))
    with pytest.raises(TypeError):
        LeWMLoss(model, regularizer=torch.nn.Linear(2, 2))
    loss.set_keys(pixels=("obs", "pixels"))
    td = _clips()
    td["obs", "pixels"] = td.pop("pixels")
    assert torch.isfinite(loss(td)["loss_prediction"])
    with pytest.raises(ValueError, match="not an accepted"):
        loss.set_keys(latent="z")


def test_set_keys_configure_the_world_model_modules_and_the_regulariser_term():
    torch.manual_seed(0)
    model = LeWorldModel(world_model_config("smoke")).eval()
    loss = LeWMLoss(model, LambdaReg(32, kappa=2.0, num_directions=32))
    td = _clips()
    reference = loss(td)
    names = dict(pixels=("obs", "rgb"), action="act", embedding=("latent", "z"), action_embedding=("latent", "u"),
                 predicted_embedding=("latent", "z_next"))
    loss.set_keys(**names)
    # the keys the modules read / write are the loss's: the encoder writes the key the regulariser reads
    assert model.tensordict_keys() == names
    assert model.encoder.in_keys == [("obs", "rgb")] and model.encoder.out_keys == [("latent", "z")]
    assert model.predictor.in_keys == [("latent", "z"), ("latent", "u")]
    assert loss.lambdareg.tensor_keys.embedding == ("latent", "z") == model.encoder.out_keys[0]
    renamed = TensorDict({"obs": {"rgb": td["pixels"]}, "act": td["action"]}, td.batch_size)
    before = renamed.clone()
    out = loss(renamed)
    for key in reference.keys():
        if key != "lambdareg_statistic" and key != "loss_lambdareg":
            assert torch.equal(out[key], reference[key]), key
    assert torch.isfinite(out["loss_lambdareg"])  # the next step's directions: another value, same term
    assert (renamed == before).all() and set(renamed.keys(True, True)) == set(before.keys(True, True))  # untouched
    with pytest.raises(KeyError, match="rgb"):
        loss(td)
    loss.set_keys(pixels=None)  # back to the default, in the model too
    assert model.encoder.in_keys == ["pixels"]


def test_the_loss_adopts_the_keys_the_model_was_built_with():
    model = LeWorldModel(world_model_config("smoke"), pixel_key="rgb", embedding_key="z")
    loss = LeWMLoss(model, SIGReg(num_directions=16))
    assert loss.tensor_keys.pixels == "rgb" and loss.tensor_keys.embedding == "z"
    assert loss.lambdareg.tensor_keys.embedding == "z"
    td = _clips()
    td["rgb"] = td.pop("pixels")
    assert torch.isfinite(loss(td)["loss_lambdareg"])


def test_lewm_coeff_is_the_lambdareg_buffer_and_schedulable():
    model = LeWorldModel(world_model_config("smoke"))
    loss = LeWMLoss(model, SIGReg(num_directions=16), coeff=0.09)
    assert loss.coeff is loss.lambdareg.coeff and "lambdareg.coeff" in loss.state_dict()
    buffer = loss.lambdareg.coeff
    loss.coeff = 0.5  # torchrl schedulable buffer: in place
    assert loss.lambdareg.coeff is buffer and float(buffer) == 0.5
    out = loss(_clips())
    assert float(out["loss_lambdareg"]) == pytest.approx(0.5 * float(out["lambdareg_statistic"]), rel=1e-6)
    ablation = LeWMLoss(model, None, coeff=0.09)
    ablation.coeff = 0.2  # a schedule may assign it; without a regulariser it weighs nothing
    assert float(ablation.coeff) == pytest.approx(0.2) and float(ablation(_clips())["loss_lambdareg"]) == 0.0
    assert not [k for k in ablation.state_dict() if not k.startswith("world_model.")]


# ---- clipping: the loss owns the hook -----------------------------------------------------------------
def _condition_after_large_steps(loss, attach, forward):
    # Adam moves every logit by ~lr per step whatever the gradient's scale: 3 steps of 0.5 leave the box
    # [-log(2) / 2, log(2) / 2] far behind (and keep the variances finite, unlike a huge SGD step)
    opt = torch.optim.Adam(loss.parameters(), lr=0.5)
    if attach:
        assert loss.attach(opt) is not None
    for _ in range(3):
        opt.zero_grad()
        forward()["loss_lambdareg"].backward()
        opt.step()
    return float(loss.regularizer.target.condition_number().detach())


@pytest.mark.parametrize("attach", [True, False])
def test_lambdareg_loss_attach_keeps_the_condition_number_in_the_box(attach):
    torch.manual_seed(0)
    loss = LambdaRegLoss(16, kappa=2.0, num_directions=32)
    cond = _condition_after_large_steps(loss, attach, lambda: loss(_td()))
    if attach:
        assert cond <= 2.0 * (1 + 1e-5)  # exp(2 b) in float32: a few eps32
    else:
        assert cond > 2.0 * 1.1  # the same steps leave the box without the hook (measured 2.58)


@pytest.mark.parametrize("attach", [True, False])
def test_lewm_loss_attach_delegates_to_its_lambdareg_loss(attach):
    torch.manual_seed(0)
    model = LeWorldModel(world_model_config("smoke"))
    loss = LeWMLoss(model, LambdaReg(32, kappa=2.0, num_directions=32))
    cond = _condition_after_large_steps(loss, attach, lambda: loss(_clips()))
    if attach:
        assert cond <= 2.0 * (1 + 1e-5)
    else:
        assert cond > 2.0 * 1.1  # measured 14.9
    assert LeWMLoss(model, None).attach(torch.optim.SGD(model.parameters(), lr=1.0)) is None  # nothing to clip


def test_one_clipping_mechanism():
    from aniso_rl.objectives import GaussianTarget
    from aniso_rl.training import make_optimizer

    assert not hasattr(GaussianTarget, "attach")
    with pytest.raises(TypeError, match="clip_modules"):
        make_optimizer([torch.nn.Parameter(torch.zeros(2))], clip_modules=())
