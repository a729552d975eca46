"""The private oneDNN op the inference fast paths call: fail loudly when a torch release moves it.

``aniso_rl.modules.onednn`` falls back to the module's own kernels when the op is absent (planning stays
correct, ~2-3x slower Linear layers at the planner's sizes), so its disappearance would otherwise go
unnoticed. pyproject.toml caps torch below the first release not tested here.
"""

import pytest
import torch

from aniso_rl.modules import onednn


needs_mkldnn = pytest.mark.skipif(not torch.backends.mkldnn.is_available(), reason="torch built without oneDNN")


@needs_mkldnn
def test_the_private_op_is_there():
    assert hasattr(torch.ops.mkldnn, "_linear_pointwise"), (
        f"torch {torch.__version__} has no torch.ops.mkldnn._linear_pointwise: the planner's fused Linear "
        "layers fall back to F.linear; update aniso_rl/modules/onednn.py and the torch bound in pyproject.toml")
    assert onednn._HAS_FUSED_LINEAR


@needs_mkldnn
@pytest.mark.parametrize("activation", ["none", "gelu", "swish"])
def test_the_private_op_keeps_its_signature_and_result(activation):
    # The call's argument layout (input, weight, bias, attr, scalars, algorithm) and its result: bit for bit
    # for the plain Linear, to float rounding with an activation.
    g = torch.Generator().manual_seed(0)
    x, w, b = torch.randn(37, 24, generator=g), torch.randn(40, 24, generator=g), torch.randn(40, generator=g)
    reference = {"none": lambda y: y, "gelu": torch.nn.functional.gelu, "swish": torch.nn.functional.silu}[activation]
    with torch.no_grad():
        y = onednn.onednn_linear(x.reshape(1, 37, 24), w, b, activation)
        expected = reference(torch.nn.functional.linear(x, w, b)).reshape(1, 37, 40)
    assert y.shape == (1, 37, 40)
    torch.testing.assert_close(y, expected, rtol=1e-5, atol=1e-5)


def test_the_torch_bound_covers_the_installed_torch():
    # The installed torch satisfies pyproject's range (a CPU install pins 2.13.0; a CUDA user's torch must too).
    from pathlib import Path

    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    Requirement = pytest.importorskip("packaging.requirements").Requirement

    deps = tomllib.loads((Path(__file__).parents[2] / "pyproject.toml").read_text())["project"]["dependencies"]
    torch_req = next(Requirement(d) for d in deps if Requirement(d).name == "torch")
    assert torch_req.specifier.contains(torch.__version__.split("+")[0]), (torch_req, torch.__version__)
    assert any(spec.operator == "<" for spec in torch_req.specifier), "torch needs an upper bound (private op)"
