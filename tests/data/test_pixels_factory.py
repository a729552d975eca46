"""aniso_rl.envs glue used by the data pipeline: pixel conversion and the TorchRL env factory."""

import pytest
import torch

from aniso_rl.envs import (
    from_model_pixels,
    make_env,
    resize_uint8_pixels,
    resolve_env_id,
    short_env_name,
    to_model_pixels,
)
from aniso_rl.keys import IMAGENET_MEAN, IMAGENET_STD

from . import fake_env


def test_normalisation_is_imagenet_and_chw():
    px = torch.zeros(2, 3, 5, 7, 3, dtype=torch.uint8)
    px[..., 0], px[..., 1], px[..., 2] = 255, 0, 51
    x = to_model_pixels(px)
    assert x.shape == (2, 3, 3, 5, 7) and x.dtype == torch.float32 and x.is_contiguous()
    for c, value in enumerate((1.0, 0.0, 0.2)):
        expected = (value - IMAGENET_MEAN[c]) / IMAGENET_STD[c]
        torch.testing.assert_close(x[:, :, c], torch.full((2, 3, 5, 7), expected), rtol=0, atol=1e-6)


def test_round_trip_is_exact():
    px = torch.randint(0, 256, (4, 9, 9, 3), dtype=torch.uint8)
    assert torch.equal(from_model_pixels(to_model_pixels(px)), px)


def test_resize_is_antialiased():
    # a 1-px checkerboard shrunk 8x must become flat grey, not an aliased pattern
    checker = ((torch.arange(64).view(-1, 1) + torch.arange(64)) % 2 * 255).to(torch.uint8)
    px = checker.unsqueeze(-1).expand(64, 64, 3).contiguous()
    x = to_model_pixels(px, size=8)
    assert x.shape == (3, 8, 8)
    grey = from_model_pixels(x).float()
    assert (grey - 127.5).abs().max() <= 2
    # the uint8 resize (imports) is the same filter, up to rounding of the exact .5 greys
    assert (resize_uint8_pixels(px, 8).int() - from_model_pixels(x).int()).abs().max() <= 1
    assert to_model_pixels(px, size=64).shape == (3, 64, 64)


def test_bad_pixels():
    with pytest.raises(TypeError, match="uint8"):
        to_model_pixels(torch.zeros(4, 4, 3))
    with pytest.raises(ValueError, match="H, W, 3"):
        to_model_pixels(torch.zeros(3, 4, 4, dtype=torch.uint8))


def test_env_ids():
    assert resolve_env_id("TwoRoom") == "aniso_envs/TwoRoom-v0"
    assert resolve_env_id("cube") == "aniso_envs/Cube-v0"
    assert resolve_env_id("some/Other-v1") == "some/Other-v1"
    assert short_env_name("aniso_envs/PushT-v0") == "pusht" and short_env_name("x:y") == "x:y"


def test_make_env_keeps_our_keys_and_reads_info():
    env = make_env(f"{fake_env.__name__}:{fake_env.FAKE_ENV_ID}", resolution=12)
    td = env.reset(seed=4)
    # torchrl would rename "state" to "observation"; the factory restores it
    assert "state" in td.keys() and "observation" not in td.keys()
    assert td["pixels"].shape == (12, 12, 3) and td["pixels"].dtype == torch.uint8
    assert td["state"].dtype == torch.float64 and td["is_success"].dtype == torch.bool
    raw = fake_env.FakePointEnv(resolution=12)
    obs, info = raw.reset(seed=4)
    assert torch.equal(td["state"], torch.from_numpy(obs["state"]))
    td["action"] = torch.zeros(2)
    out = env.step(td)["next"]
    assert float(out["outcome"]) == pytest.approx(info["outcome"], rel=1e-6)
    assert "state" in env.observation_spec.keys()
    env.close()
