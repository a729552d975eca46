"""The latent planners by name, and a planner with its options as one validated value (:class:`PlannerConfig`).

The recipes' ``planner=<name>`` (``recipes/configs/planner/<name>.yaml``), the ``"planner"`` block of an
``evaluation.json`` and :func:`make_latent_planner` all resolve a name through :data:`PLANNERS`:

    name      class                    options (besides planning_horizon, replan_every, init_std, clamp_candidates)
    cem       LatentCEMPlanner         optim_steps, num_candidates, top_k, keep_mean
    icem      LatentICEMPlanner        optim_steps, num_candidates, top_k, noise_beta, population_decay,
                                       keep_elites, momentum, keep_mean
    mppi      LatentMPPIPlanner        optim_steps, num_candidates, temperature, keep_mean, update_std
    grad      LatentGradientPlanner    optim_steps (Adam steps), num_restarts, lr
    cem_grad  LatentCEMGradPlanner     optim_steps, num_candidates, top_k, keep_mean, grad_steps, grad_restarts, lr

A planner's options are the keyword arguments of its constructors (the class's, down to
:class:`~aniso_rl.planners.mpc.LatentMPCPlanner`'s) except the env, ``seed`` and ``precision`` (an
evaluation's settings, passed at build time) and the TensorDict keys (``*_key``); :func:`planner_options`
lists them with their defaults, read from the signatures, so a new option of a planner is one without a
second list to keep in step.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from torch import Tensor, nn

from ..envs.model_based import LatentWorldModelEnv
from ..modules.protocol import LatentWorldModel
from ..validation import as_bool
from .budgets import CEMBudget
from .cem import LatentCEMPlanner
from .gradient import LatentCEMGradPlanner, LatentGradientPlanner
from .icem import LatentICEMPlanner
from .mpc import LatentMPCPlanner
from .mppi import LatentMPPIPlanner

__all__ = ["PLANNERS", "PlannerConfig", "make_latent_planner", "planner_class", "planner_options"]

# Read-only: a user registering into it would change what every later name means.
PLANNERS: MappingProxyType[str, type[LatentMPCPlanner]] = MappingProxyType({
    "cem": LatentCEMPlanner,
    "icem": LatentICEMPlanner,
    "mppi": LatentMPPIPlanner,
    "grad": LatentGradientPlanner,
    "cem_grad": LatentCEMGradPlanner,
})

# Constructor arguments that are not planner options: the env, and what the caller (the evaluation) sets.
_BUILD_ARGUMENTS = ("env", "seed", "precision")


def planner_class(name: str) -> type[LatentMPCPlanner]:
    """The class registered as ``name`` in :data:`PLANNERS`; an unknown name raises ``ValueError`` naming them."""
    if not isinstance(name, str) or name not in PLANNERS:
        raise ValueError(f"unknown planner {name!r}; planners: {list(PLANNERS)}")
    return PLANNERS[name]


def _constructor_arguments(cls: type) -> dict[str, Any]:
    """Keyword arguments -> defaults of ``cls`` and its bases down to LatentMPCPlanner (the subclass's default
    first: iCEM's ``optim_steps=10``); each class passes the rest on through ``**kwargs``."""
    out: dict[str, Any] = {}
    for klass in cls.__mro__:
        for p in list(inspect.signature(klass.__init__).parameters.values())[1:]:
            if p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL):
                out.setdefault(p.name, p.default)
        if klass is LatentMPCPlanner:
            break
    return out


def planner_options(name: str) -> dict[str, Any]:
    """The options of planner ``name`` with their defaults (``replan_every=None``: the whole plan, H).

    Example:
        >>> planner_options("mppi")
        {'planning_horizon': 5, 'optim_steps': 30, 'num_candidates': 300, 'temperature': 1.0, 'keep_mean': True, 'update_std': True, 'replan_every': None, 'init_std': 1.0, 'clamp_candidates': True}
    """
    return {k: v for k, v in _constructor_arguments(planner_class(name)).items()
            if k not in _BUILD_ARGUMENTS and not k.endswith("_key")}


def _check_names(name: str, given, known) -> None:
    unknown = [k for k in given if k not in known]
    if unknown:
        raise TypeError(f"planner {name!r} ({PLANNERS[name].__name__}) has no option {', '.join(map(repr, unknown))}; "
                        f"its options: {', '.join(known)}")


def make_latent_planner(name: str, world_model: LatentWorldModel, cost=None, action_spec=None,
                        **kwargs) -> LatentMPCPlanner:
    """Planner ``name`` of :data:`PLANNERS` on ``world_model``: ``PLANNERS[name].from_world_model(world_model, cost,
    action_spec, **kwargs)``, an unknown name or keyword refused with the known ones.

    ``kwargs``: the planner's options (:func:`planner_options`), ``seed``, ``precision`` and its TensorDict keys.

    Example:
        >>> from aniso_rl.modules import LeWorldModel, world_model_config
        >>> model = LeWorldModel(world_model_config("smoke")).eval()
        >>> planner = make_latent_planner("icem", model, num_candidates=16, top_k=4, optim_steps=2, seed=0)
        >>> type(planner).__name__, planner.population(1)
        ('LatentICEMPlanner', 12)
        >>> make_latent_planner("mppi", model, top_k=4)
        Traceback (most recent call last):
        ...
        TypeError: planner 'mppi' (LatentMPPIPlanner) has no option 'top_k'; its options: planning_horizon, optim_steps, num_candidates, temperature, keep_mean, update_std, replan_every, init_std, clamp_candidates, seed, precision, pixels_key, goal_pixels_key, embedding_key, goal_embedding_key, is_init_key, action_key, mean_key, std_key, remaining_key, cost_key
    """
    cls = planner_class(name)
    _check_names(name, kwargs, [k for k in _constructor_arguments(cls) if k != "env"])
    return cls.from_world_model(world_model, cost, action_spec, **kwargs)


class _NoModel(nn.Module):
    """A parameter-free stand-in :class:`~aniso_rl.modules.LatentWorldModel` (D = A = 1, no history, latents 0):
    enough to construct a planner, which validates every option, without a trained model (the recipes check a
    run's planner before training)."""

    latent_dim, history, action_dim, image_size = 1, 1, 1, 1

    def encode(self, pixels: Tensor) -> Tensor:
        return pixels.new_zeros(*pixels.shape[:-3], 1)

    def rollout(self, embeddings: Tensor, actions: Tensor, context_actions: Tensor | None = None, *,
                use_cache: bool = True, compute_dtype=None) -> Tensor:
        return actions.new_zeros(*actions.shape[:-1], 1)


@dataclass(frozen=True)
class PlannerConfig:
    """A latent planner by name with its options: what an evaluation plans with (validated when constructed).

    Attributes:
        name: a key of :data:`PLANNERS`.
        options: its options (:func:`planner_options`); missing ones take the constructor's defaults, so
            ``options`` holds every option (``replan_every`` resolved: None is ``planning_horizon``). An
            unknown option raises ``TypeError``, a bad value the planner's own ``ValueError`` / ``TypeError``
            (it is constructed on a stand-in model, ~10 ms), a flag that is not a bool ``TypeError``.

    Example:
        >>> config = PlannerConfig("icem", {"num_candidates": 16, "top_k": 4, "optim_steps": 2})
        >>> config.options["noise_beta"], config.options["replan_every"]
        (2.0, 5)
        >>> PlannerConfig.from_dict(config.as_dict()) == config
        True
        >>> PlannerConfig.from_budget(CEMBudget(num_candidates=16, top_k=4, optim_steps=2)).options["top_k"]
        4
        >>> PlannerConfig("icem", {"num_candidates": 16, "top_k": 10})
        Traceback (most recent call last):
        ...
        ValueError: need 2 * top_k <= num_candidates (the smallest population is 2K), got top_k=10, num_candidates=16
    """

    name: str = "cem"
    options: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        cls = planner_class(self.name)
        if not isinstance(self.options, Mapping):
            raise TypeError(f"PlannerConfig.options must be a mapping, got {type(self.options).__name__}")
        given = dict(self.options.items())  # a hydra node's items() resolves its interpolations
        defaults = planner_options(self.name)
        _check_names(self.name, given, list(defaults))
        for key, default in defaults.items():
            if isinstance(default, bool) and key in given:  # bool("no") is True: a string flag would pass
                given[key] = as_bool(f"planner option {key}", given[key])
        options = {**defaults, **given}
        if options.get("replan_every", 0) is None:
            options["replan_every"] = options["planning_horizon"]
        cls(LatentWorldModelEnv(_NoModel(), planning_horizon=1), **options)  # the planner's own checks
        object.__setattr__(self, "options", options)

    def __hash__(self) -> int:
        return hash((self.name, tuple(self.options.items())))

    @classmethod
    def from_dict(cls, mapping: Mapping[str, Any]) -> PlannerConfig:
        """From ``{"name": ..., **options}`` (a recipe's ``planner`` node, an evaluation record's block)."""
        if not isinstance(mapping, Mapping) or "name" not in mapping:
            raise ValueError(f"a planner setting is {{'name': one of {list(PLANNERS)}, **options}}, got {mapping!r}")
        return cls(mapping["name"], {k: v for k, v in mapping.items() if k != "name"})

    @classmethod
    def from_budget(cls, budget: CEMBudget) -> PlannerConfig:
        """The CEM planner (``"cem"``) with a named budget, e.g. ``CEM_BUDGETS["paper"]``."""
        if not isinstance(budget, CEMBudget):
            budget = CEMBudget(**budget)
        return cls("cem", budget.as_kwargs())

    def as_dict(self) -> dict[str, Any]:
        """``{"name": ..., **options}`` (every option: what an evaluation record holds)."""
        return {"name": self.name, **self.options}

    def build(self, world_model: LatentWorldModel, cost=None, action_spec=None, *, seed: int = 0,
              precision: str = "fp32") -> LatentMPCPlanner:
        """The planner on ``world_model`` (:func:`make_latent_planner` with these options)."""
        return make_latent_planner(self.name, world_model, cost, action_spec, seed=seed, precision=precision,
                                   **self.options)
