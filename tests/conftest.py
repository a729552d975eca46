"""Test-suite setup: MuJoCo's EGL backend before anything imports mujoco; deterministic, 1-2 threads; the
recipes in process, one smoke dataset and one smoke checkpoint per test run (session fixtures); the world
models of the planner and latent-env tests (tests/planners, tests/envs)."""

import aniso_envs  # noqa: F401  (first: it defaults MUJOCO_GL=egl before a test module imports mujoco)
import importlib.util
from pathlib import Path
from typing import Any

import pytest
import torch
from torch import nn


@pytest.fixture(autouse=True)
def _seed_torch():
    torch.manual_seed(0)
    yield


def pytest_collection_modifyitems(config, items):
    # Tests marked `cuda` (tests/cuda/) run where torch sees a CUDA GPU and are skipped elsewhere
    # (CUDA_VISIBLE_DEVICES= hides every GPU).
    skip_cuda = pytest.mark.skipif(not torch.cuda.is_available(),
                                   reason="needs a CUDA GPU (torch.cuda.is_available() is False)")
    for item in items:
        if item.get_closest_marker("cuda") is not None:
            item.add_marker(skip_cuda)


# ---- the recipes in this process, and one smoke dataset and checkpoint per test run ------------------
ROOT = Path(__file__).resolve().parents[1]


class Recipes:
    """The recipes of ``recipes/`` run in this process: hydra's ``compose`` API, then the recipe's ``main``.

    ``main(name, overrides)`` is ``python recipes/<name>.py <overrides>`` without the interpreter start,
    the imports and hydra's run-dir record (``@hydra.main`` passes a given config straight to the
    function); tests about the command line itself, signals or torchrun keep a subprocess.
    """

    def __init__(self) -> None:
        self._modules: dict[str, Any] = {}

    def module(self, name: str):
        """``recipes/<name>.py`` imported as a module (once per test run)."""
        if name not in self._modules:
            spec = importlib.util.spec_from_file_location(f"recipe_{name}", ROOT / "recipes" / f"{name}.py")
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
            self._modules[name] = module
        return self._modules[name]

    def compose(self, name: str, overrides: list[str] = ()):
        """The recipe's hydra config with ``overrides`` (as on the command line)."""
        from hydra import compose, initialize_config_dir

        with initialize_config_dir(config_dir=str(ROOT / "recipes" / "configs"), version_base=None):
            return compose(config_name=name, overrides=list(overrides))

    def main(self, name: str, overrides: list[str] = ()):
        return self.module(name).main(self.compose(name, overrides))


@pytest.fixture(scope="session")
def recipes() -> Recipes:
    return Recipes()


@pytest.fixture(scope="session")
def smoke_data(tmp_path_factory) -> Path:
    """A complete 12-episode TwoRoom dataset at 32 px (the smoke preset's, seed 3072), collected once per run.

    Read-only for the tests: a test that changes a dataset copies it first."""
    from aniso_rl.data import collect_dataset
    from aniso_rl.data.collection import reference_env_kwargs

    out = tmp_path_factory.mktemp("smoke_data") / "tworoom_32px_12ep"
    collect_dataset("tworoom", out, episodes=12, resolution=32, workers=1, seed=3072, progress=False,
                    backend="gymnasium", env_kwargs=reference_env_kwargs("tworoom"))
    return out


@pytest.fixture(scope="session")
def smoke_checkpoint(tmp_path_factory, smoke_data, recipes) -> Path:
    """``model.pt`` of one smoke run of recipes/train_lewm.py on ``smoke_data`` (TwoRoom, kappa 2, 6 steps,
    split seed 3072, validation fraction 0.2), trained once per run in this process, not evaluated.

    Read-only for the tests (its run dir also holds checkpoint.pt and result.json)."""
    out = tmp_path_factory.mktemp("smoke_run")
    recipes.module("train_lewm").train(recipes.compose("train_lewm", [
        "preset=smoke", "workers=1", "evaluate=false", "logger=none", f"data_dir={smoke_data}", f"out_dir={out}"]))
    return out / "model.pt"


# ---- world models of the planner and latent-env tests: a linear latent model with a known optimum, a
# randomised LeWM, and a small CEM budget (the presets' named budgets, aniso_rl.planners.CEM_BUDGETS, are
# tested in tests/planners/test_budgets.py) ----------------------------------------------------------------
class LinearLatentModel(nn.Module):
    """A Markov linear latent model, a small real :class:`~aniso_rl.modules.LatentWorldModel`: z_{t+1} = z_t R + a_t W.

    The terminal state after H blocks is affine in the plan, z_H = z_0 R^H + vec(U) G, so the terminal
    cost ||z_H - z_g||^2 is a quadratic with the unique minimiser vec(U*) = (z_g - z_0 R^H) G^-1 when
    G ([H*A, D], D = H*A) is invertible. ``rollout_calls`` counts rollout calls (and their shapes).
    """

    def __init__(self, horizon: int = 3, action_dim: int = 2, history: int = 3, seed: int = 0):
        super().__init__()
        gen = torch.Generator().manual_seed(seed)
        d = horizon * action_dim
        # In a random orthonormal basis Q: W writes the action into block 0 of the latent and R shifts
        # block i to block i + 1 (damped by 0.95), so G is a scaled permutation times Q (condition
        # number 0.95^-(H-1) ~ 1.1): CEM's optimum is well defined in every direction.
        q, _ = torch.linalg.qr(torch.randn(d, d, generator=gen))
        shift = 0.95 * torch.roll(torch.eye(d), shifts=action_dim, dims=1)
        w = torch.eye(action_dim, d)
        self.register_buffer("R", q.T @ shift @ q)
        self.register_buffer("W", w @ q)
        self.latent_dim, self.history, self.horizon = d, history, horizon
        self.action_dim, self.image_size = action_dim, 4
        self.rollout_calls: list[tuple[int, ...]] = []

    def encode(self, pixels: torch.Tensor) -> torch.Tensor:
        """Pixels [.., 3, 4, 4] -> the first D values (a fixed 'encoder' for the TensorDict path)."""
        return pixels.flatten(-3)[..., : self.latent_dim]

    def rollout(self, embeddings, actions, context_actions=None, *, use_cache=True, compute_dtype=None):
        """[B, c, D], [B, (N,) H, A] -> [B, (N,) H, D] from the latest latent (Markov: no context needed)."""
        self.rollout_calls.append(tuple(actions.shape))
        squeeze = actions.ndim == 3
        if squeeze:
            actions = actions.unsqueeze(1)
        z = embeddings[:, -1].unsqueeze(1).expand(-1, actions.shape[1], -1)
        out = []
        for t in range(actions.shape[2]):
            z = z @ self.R + actions[:, :, t] @ self.W
            out.append(z)
        out = torch.stack(out, dim=2)
        return out.squeeze(1) if squeeze else out

    def gain(self) -> torch.Tensor:
        """G [H*A, D]: z_H = z_0 R^H + vec(U) G."""
        rows = [self.W @ torch.linalg.matrix_power(self.R, self.horizon - 1 - t) for t in range(self.horizon)]
        return torch.cat(rows, dim=0)

    def problem(self, batch: int, seed: int = 1):
        """Start latents, goals and the optimal plans [B, H, A] of B random problems (optimum ~ N(0, 0.5^2))."""
        gen = torch.Generator().manual_seed(seed)
        d, h, a = self.latent_dim, self.horizon, self.action_dim
        z0 = torch.randn(batch, d, generator=gen)
        best = 0.5 * torch.randn(batch, h, a, generator=gen)
        goal = z0 @ torch.linalg.matrix_power(self.R, h) + best.reshape(batch, -1) @ self.gain()
        return z0, goal, best


def randomise(model: nn.Module, scale: float = 0.15, seed: int = 0) -> nn.Module:
    """AdaLN-zero makes a fresh predictor ignore actions: randomise every matrix so plans matter."""
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in model.parameters():
            if p.ndim > 1:
                p.copy_(torch.randn(p.shape, generator=gen) * scale)
    return model.eval()


@pytest.fixture
def linear_model() -> LinearLatentModel:
    return LinearLatentModel()


@pytest.fixture
def smoke_model():
    """A randomised smoke-preset LeWorldModel (eval mode)."""
    from aniso_rl.modules import LeWorldModel, world_model_config

    return randomise(LeWorldModel(world_model_config("smoke")))


# Small enough for the tests' smoke model; the planner's outputs in these tests were checked with it.
SMOKE_CEM = {"planning_horizon": 5, "optim_steps": 3, "num_candidates": 16, "top_k": 4}


@pytest.fixture
def smoke_cem() -> dict[str, int]:
    """A fresh copy of a small CEM budget (``planning_horizon``, ``optim_steps``, ``num_candidates``, ``top_k``)."""
    return dict(SMOKE_CEM)
