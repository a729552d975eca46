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


def test_lewm_loss_matches_manual_computation():
    model = LeWorldModel(world_model_config("smoke"))
    reg = LambdaReg(32, kappa=2.0, num_directions=32)
    loss = LeWMLoss(model, reg, coeff=0.09)
    td = _clips()
    td["action"][:, -1] = float("nan")  # the reference's last row per episode
    out = loss(td)
    z = model.encode(td["pixels"])
    u = model.encode_actions(torch.nan_to_num(td["action"]))
    pred = model.predict(z[:, :3], u[:, :3])
    # the loss runs the same float32 ops (measured equal); only the coeff product may round differently
    # (1 ulp = 6e-8): rtol 1e-5
    assert torch.allclose(out["loss_prediction"], F.mse_loss(pred, z[:, 1:]), rtol=1e-5)
    expected_reg = reg(z.transpose(0, 1), step=0)
    assert torch.allclose(out["loss_lambdareg"], 0.09 * expected_reg, rtol=1e-5)
    assert torch.isfinite(out["loss_prediction"])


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
    assert float(out["loss_lambdareg"]) == 0.0
    out = LeWMLoss(model, SIGReg(num_directions=32))(_clips())
    assert float(out["loss_lambdareg"]) > 0
    assert "target_condition_number" not in out.keys()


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
