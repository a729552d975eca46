"""Evaluate a trained checkpoint: LeWM's planning protocol, a random baseline, JSON + PNG + MP4.

Used by ``recipes/train_lewm.py`` (after training) and ``recipes/evaluate.py`` (any checkpoint); both
build the settings with :meth:`EvaluationConfig.from_preset` from their hydra config (the preset and the
``planner`` group); :meth:`EvaluationConfig.from_record` rebuilds them from an ``evaluation.json``.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import InitVar, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, NamedTuple

import torch

from ..data import check_dataset_compatible
from ..data.storage import load_dataset
from ..envs.factory import resolve_env_id, short_env_name
from ..modules.protocol import LatentWorldModel
from ..planners import CEMBudget, LatentMPCPlanner, PlannerConfig, make_goal_cost, target_metric
from ..precision import PRECISIONS
from ..validation import as_bool
from ..training.model_file import load_world_model
from .planning import (
    RandomBlockPolicy,
    evaluate_planning,
    rollouts_tensordict,
    summarize,
    write_episode_media,
)
from .protocol import EvalPairs, sample_eval_pairs
from .tables import write_json

#: The goal cost's latent distances (``EvaluationConfig.cost_metric``): LeWM's Euclidean one, or the learned
#: target's Mahalanobis one (:func:`cost_metric_weights`).
COST_METRICS = ("euclidean", "target")

__all__ = ["COST_METRICS", "CEMConfig", "cost_metric_weights", "EvaluationConfig", "EvaluationSetup",
           "evaluate_checkpoint", "evaluation_setup", "make_planner", "load_world_model", "recorded_planner",
           "check_planner_overrides"]

log = logging.getLogger(__name__)

SPLITS = ("val", "train", "all")


# A CEM budget is the library's named-budget type (``EvaluationConfig(cem=...)``, an older record's ``cem`` block):
# one validated definition for the recipes, the evaluation records and library users.
CEMConfig = CEMBudget

# `preset.cem` is refused with its replacement named: hydra alone answers an override of a key the config lacks
# with "not in struct" and suggests a `+`, which would then set a key nothing reads.
_CEM_MOVED = ("preset.cem is no setting: the planner is the `planner` config group (planner=cem|icem|mppi|grad|"
              "cem_grad, its options planner.<option>, e.g. planner.optim_steps=30) on the preset's planning "
              "budget (preset.planning.<field>)")


def check_planner_overrides(overrides: Iterable[str]) -> None:
    """Refuse command-line overrides of ``preset.cem`` (now ``planner.*`` / ``preset.planning.*``), naming them.

    Example:
        >>> check_planner_overrides(["planner=icem", "planner.optim_steps=5", "-m"])
        >>> check_planner_overrides(["preset.cem.optim_steps=30"])
        Traceback (most recent call last):
        ...
        ValueError: 'preset.cem.optim_steps=30': preset.cem is no setting: the planner is the `planner` config group (planner=cem|icem|mppi|grad|cem_grad, its options planner.<option>, e.g. planner.optim_steps=30) on the preset's planning budget (preset.planning.<field>)
    """
    for item in overrides:
        key = str(item).split("=", 1)[0].lstrip("+~")
        if key == "preset.cem" or key.startswith("preset.cem."):
            raise ValueError(f"{str(item)!r}: {_CEM_MOVED}")


def recorded_planner(record: Mapping[str, Any]) -> PlannerConfig | None:
    """The planner a record names: its ``"planner"`` block (``{"name", **options, "precision"}``) or, in a record
    written before planners had names, its ``"cem"`` block (CEM with that budget); ``None`` without either.

    Example:
        >>> recorded_planner({"cem": {"num_candidates": 16, "top_k": 4, "optim_steps": 2, "planning_horizon": 5,
        ...                           "replan_every": 5, "precision": "fp32"}}).name
        'cem'
    """
    block = record.get("planner")
    if block:
        return PlannerConfig.from_dict({k: v for k, v in block.items() if k != "precision"})
    block = record.get("cem")
    if block:
        return PlannerConfig.from_budget(CEMBudget(**{k: v for k, v in block.items() if k != "precision"}))
    return None


@dataclass(frozen=True)
class EvaluationConfig:
    """How :func:`evaluate_checkpoint` evaluates (LeWM's protocol by default).

    Attributes:
        num_pairs: P start / goal pairs (LeWM: 50). goal_offset: env steps from start to goal (25).
        budget: raw env steps per pair (50). seed: the pair-sampling, planner and random-policy seed.
        planner_seed: the planner's own seed (``None``: ``seed``): other draws of the search on the same pairs.
        split: ``"val"`` (held-out episodes), ``"train"`` (LeWM's behaviour) or ``"all"``.
        split_seed, val_fraction: the episode split the pairs are drawn from; ``None``: the training
            split recorded in ``model.pt`` (another value is refused on the training dataset).
        num_envs: E envs per planner call; parallel: ``ParallelEnv`` workers (else one ``SerialEnv``).
        precision: the planner's ``"fp32"`` / ``"bf16"`` / ``"auto"``. random_baseline: also run a
            random policy on the same pairs. media_episodes: episodes drawn into episodes.png / .mp4.
        resolution: the env's render size; ``None``: the dataset's.
        planner: the planner (a :class:`~aniso_rl.planners.PlannerConfig`, or its ``{"name", **options}``
            mapping); default LeWM's CEM at the paper budget (300 / 30 / 30, H 5, replan every 5).
        cost: the planner's goal cost, a name of :data:`~aniso_rl.planners.GOAL_COSTS`: ``"terminal"``
            (LeWM: the last predicted latent only) or ``"cumulative"`` (every step of the horizon,
            weights ``cost_gamma^(H-1-t)``). cost_gamma: the cumulative cost's gamma (``None``: 1, every
            step alike; refused for the terminal cost).
        cost_metric: the cost's latent distance, one of :data:`COST_METRICS`: ``"euclidean"`` (LeWM) or
            ``"target"``: the Mahalanobis distance of the model's learned Lambda-Reg target ``N(0, diag(v))``
            (weights ``1 / v``, :func:`~aniso_rl.planners.target_metric`; ``model.pt`` records ``v``), which
            is the Euclidean one for a model trained with SIGReg (kappa 1).
        cem: (init only) a CEM budget (``CEMConfig``): the planner becomes CEM with it, its other options
            kept; refused beside a planner of another name. ``config.cem`` reads a CEM planner's budget
            (``None`` for another planner).

    Example:
        >>> preset = {"precision": "fp32", "eval": {"num_pairs": 4, "num_envs": 2, "parallel": False,
        ...           "split": "val", "seed": 0}, "planning": {"num_candidates": 16, "top_k": 4, "optim_steps": 2,
        ...           "planning_horizon": 5, "replan_every": 5}}
        >>> config = EvaluationConfig.from_preset(preset, {"eval_offset": 25, "eval_budget": 50}, split_seed=3072)
        >>> config.num_pairs, config.split_seed, config.planner.name, config.cem.num_candidates
        (4, 3072, 'cem', 16)
        >>> icem = EvaluationConfig.from_preset(preset, {"eval_offset": 25, "eval_budget": 50},
        ...                                     planner={"name": "icem", "num_candidates": 16, "top_k": 4})
        >>> icem.planner.name, icem.planner.options["optim_steps"], icem.cem
        ('icem', 10, None)
    """

    num_pairs: int = 50
    goal_offset: int = 25
    budget: int = 50
    seed: int = 0
    planner_seed: int | None = None
    split: str = "val"
    split_seed: int | None = None
    val_fraction: float | None = None
    num_envs: int = 2
    parallel: bool = True
    precision: str = "fp32"
    random_baseline: bool = True
    media_episodes: int = 3
    resolution: int | None = None
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    cost: str = "terminal"
    cost_gamma: float | None = None
    cost_metric: str = "euclidean"
    cem: InitVar[CEMConfig | Mapping | None] = None

    def __post_init__(self, cem):
        for name in ("num_pairs", "goal_offset", "budget", "num_envs"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if self.planner_seed is not None and (isinstance(self.planner_seed, bool)
                                              or not isinstance(self.planner_seed, int) or self.planner_seed < 0):
            raise ValueError(f"planner_seed must be None or an integer >= 0, got {self.planner_seed!r}")
        for name in ("parallel", "random_baseline"):  # "no" is a true string
            as_bool(name, getattr(self, name))
        if self.split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {self.split!r}")
        if self.precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {self.precision!r}")
        if self.val_fraction is not None and not 0.0 < self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in (0, 1), got {self.val_fraction!r}")
        make_goal_cost(self.cost, self.cost_gamma)  # an unknown cost or a gamma it does not take: refused here
        if self.cost_metric not in COST_METRICS:
            raise ValueError(f"cost_metric must be one of {COST_METRICS}, got {self.cost_metric!r}")
        planner = self.planner if isinstance(self.planner, PlannerConfig) else PlannerConfig.from_dict(self.planner)
        if cem is not None:
            budget = cem if isinstance(cem, CEMConfig) else CEMConfig(**cem)
            if planner.name != "cem":
                raise ValueError(f"cem= is a CEM budget, but planner is {planner.name!r}: pass one of them")
            planner = PlannerConfig("cem", {**planner.options, **budget.as_kwargs()})
        object.__setattr__(self, "planner", planner)

    @classmethod
    def from_preset(cls, preset: Mapping[str, Any], env: Mapping[str, Any],
                    planner: Mapping | PlannerConfig | None = None, **overrides) -> EvaluationConfig:
        """The recipes' evaluation settings: ``preset.eval`` (pairs, envs, split, seed), ``preset.precision``,
        the env's ``eval_offset`` / ``eval_budget`` and ``planner``, the recipe's ``planner`` node (hydra nodes or
        dicts); ``planner=None``: CEM on the preset's ``planning`` budget (what ``planner=cem`` composes to;
        the recipes' default at the cpu preset is iCEM: :func:`aniso_rl.planners.default_planner`).
        ``overrides``: any other field (``split_seed=...``, ``random_baseline=...``).

        A preset with a ``cem`` section is refused, naming its replacement, and so is a ``planning`` field
        other than the budget's (``num_candidates``, ``top_k``, ``optim_steps``, ``planning_horizon``,
        ``replan_every``): nothing would read it."""
        if "cem" in preset:
            raise ValueError(_CEM_MOVED)
        budget = dict(preset["planning"].items())
        fields_ = [f.name for f in fields(CEMConfig)]
        if unknown := [k for k in budget if k not in fields_]:
            raise TypeError(f"preset.planning has no field {', '.join(map(repr, unknown))}: its fields are "
                            f"{', '.join(fields_)} (a planner's own options: planner.<option>)")
        if planner is None:
            planner = PlannerConfig.from_budget(CEMConfig(**budget))
        e = preset["eval"]
        config = cls(num_pairs=e["num_pairs"], goal_offset=env["eval_offset"], budget=env["eval_budget"],
                     seed=e["seed"], split=e["split"], num_envs=e["num_envs"], parallel=e["parallel"],
                     precision=preset["precision"], planner=planner)
        return replace(config, **overrides)

    @classmethod
    def from_record(cls, record: Mapping[str, Any], **overrides) -> EvaluationConfig:
        """The settings an ``evaluation.json`` was written with (its ``"config"`` dict, or the whole JSON):
        the same pairs (seed, split, split seed, offset), budget, planner (:func:`recorded_planner`: a
        ``planner`` block, or an older record's ``cem`` block) and resolution.
        ``overrides``: any other field (``parallel=False``, ``random_baseline=False``).

        Example:
            >>> record = {"num_pairs": 4, "goal_offset": 25, "budget": 50, "seed": 0, "split": "val",
            ...           "num_envs": 2, "split_seed": 3072, "val_fraction": 0.1, "resolution": 64,
            ...           "cem": {"num_candidates": 16, "top_k": 4, "optim_steps": 2, "planning_horizon": 5,
            ...                   "replan_every": 5, "precision": "fp32"}}
            >>> config = EvaluationConfig.from_record(record, parallel=False)
            >>> config.split_seed, config.resolution, config.planner.name, config.cem.num_candidates, config.parallel
            (3072, 64, 'cem', 16, False)
        """
        c = record.get("config", record)
        missing = [k for k in ("num_pairs", "goal_offset", "budget", "seed", "split", "split_seed") if k not in c]
        if missing:
            raise KeyError(f"not an evaluation record's config: missing {missing}")
        planner = recorded_planner(c)
        precision = (c.get("planner") or c.get("cem") or {}).get("precision", "fp32")
        cost = c.get("cost") or {"name": "terminal"}  # records without one planned with LeWM's terminal cost
        config = cls(num_pairs=c["num_pairs"], goal_offset=c["goal_offset"], budget=c["budget"], seed=c["seed"],
                     split=c["split"], split_seed=c["split_seed"], val_fraction=c.get("val_fraction"),
                     num_envs=c.get("num_envs", 2), resolution=c.get("resolution"), precision=precision,
                     planner_seed=c.get("planner_seed"),
                     cost=cost["name"], cost_gamma=cost.get("gamma"), cost_metric=cost.get("metric", "euclidean"),
                     **({"planner": planner} if planner is not None else {}))
        return replace(config, **overrides)


def _cem_budget(self: EvaluationConfig) -> CEMConfig | None:
    """The CEM budget of a ``"cem"`` planner (``None`` for another planner)."""
    if self.planner.name != "cem":
        return None
    return CEMConfig(**{f.name: self.planner.options[f.name] for f in fields(CEMConfig)})


# Read-only, beside the init-only ``cem`` argument (a dataclass InitVar is no attribute).
EvaluationConfig.cem = property(_cem_budget)


def cost_metric_weights(config: EvaluationConfig, record) -> torch.Tensor | None:
    """The diagonal metric weights [D] of ``config.cost_metric`` for the model a ``model.pt`` record describes
    (:class:`~aniso_rl.training.ModelRecord`): ``None`` (Euclidean) for ``"euclidean"`` and for ``"target"`` on a
    model trained with SIGReg (kappa 1: the target is N(0, I)); ``1 / v`` of the recorded target variances
    otherwise. A kappa > 1 model whose file has no variances (written before they were recorded) is refused.

    Example:
        >>> from types import SimpleNamespace
        >>> config = EvaluationConfig(cost_metric="target")
        >>> cost_metric_weights(config, SimpleNamespace(kappa=2.0, target_variances=torch.tensor([2.0, 0.5])))
        tensor([0.5000, 2.0000])
        >>> cost_metric_weights(config, SimpleNamespace(kappa=1.0, target_variances=None)) is None
        True
    """
    if config.cost_metric == "euclidean":
        return None
    variances = getattr(record, "target_variances", None)
    if variances is not None:
        return target_metric(variances)
    kappa = getattr(record, "kappa", None)
    if kappa is not None and float(kappa) == 1.0:
        return None
    raise ValueError(f"cost_metric='target' needs the learned target's variances, and this model file (kappa "
                     f"{kappa}) has none: it was written before model.pt recorded them; retrain it to plan in its "
                     "target's metric")


def make_planner(model: LatentWorldModel, config: EvaluationConfig,
                 metric: torch.Tensor | None = None) -> LatentMPCPlanner:
    """The planner of an evaluation: ``config.planner`` with ``config.planner_seed`` (``None``: ``config.seed``),
    ``config.precision`` and the goal cost ``config.cost`` with the metric weights ``metric``
    (:func:`cost_metric_weights`; ``None``: Euclidean)."""
    seed = config.seed if config.planner_seed is None else config.planner_seed
    return config.planner.build(model, make_goal_cost(config.cost, config.cost_gamma, metric), seed=seed,
                                precision=config.precision)


def cost_record(config: EvaluationConfig) -> dict[str, Any]:
    """``{"name": ..., "gamma": ..., "metric": ...}``: the goal cost an evaluation record names (gamma only for
    the cumulative cost, resolved: 1 when not given; metric only when not Euclidean)."""
    out = {"name": config.cost}
    if config.cost != "terminal":
        out["gamma"] = make_goal_cost(config.cost, config.cost_gamma).gamma
    if config.cost_metric != "euclidean":
        out["metric"] = config.cost_metric
    return out


class EvaluationSetup(NamedTuple):
    """What every policy of an evaluation shares (:func:`evaluation_setup`).

    ``common``: the env arguments of :func:`~aniso_rl.eval.planning.evaluate_planning` (env name,
    resolution, image size, action statistics, frameskip, budget, envs, device).
    """

    model: LatentWorldModel
    record: Any
    pairs: EvalPairs
    common: dict
    split_seed: int
    val_fraction: float
    resolution: int


def evaluation_setup(model_path, dataset_path, config: EvaluationConfig, *, env_name: str,
                     device: str | torch.device = "cpu") -> EvaluationSetup:
    """The model, its record, the evaluation pairs and the env arguments every policy of an evaluation shares.

    Refuses a model of another env or resolution than the dataset's, and a split other than the one the
    model was trained with on its own dataset (the "held-out" pairs would come from training episodes).
    """
    dataset = load_dataset(dataset_path)
    resolution = int(config.resolution or dataset.meta.get("resolution", 0))
    check_dataset_compatible(dataset, env_name=resolve_env_id(env_name), resolution=resolution)
    model, record = load_world_model(model_path, device, env=short_env_name(resolve_env_id(env_name)),
                                     resolution=resolution, dataset_meta=dataset.meta, split_seed=config.split_seed,
                                     val_fraction=config.val_fraction)
    split_seed = record.split_seed if config.split_seed is None else config.split_seed
    val_fraction = record.val_fraction if config.val_fraction is None else config.val_fraction
    pairs = sample_eval_pairs(dataset, config.num_pairs, config.goal_offset, seed=config.seed, split=config.split,
                              val_fraction=val_fraction, split_seed=split_seed)
    common = dict(env_name=env_name, resolution=resolution, image_size=model.image_size,
                  action_mean=record.action_mean, action_std=record.action_std, frameskip=record.frameskip,
                  budget=config.budget, num_envs=config.num_envs, parallel=config.parallel, device=device)
    return EvaluationSetup(model, record, pairs, common, split_seed, val_fraction, resolution)


def random_policy_success(
    model_path: str | Path,
    dataset_path: str | Path,
    config: EvaluationConfig,
    *,
    env_name: str,
    seeds: Sequence[int],
    device: str | torch.device = "cpu",
) -> dict[str, Any]:
    """The random policy on an evaluation's pairs, once per seed in ``seeds``: more episodes of the baseline.

    :func:`evaluate_checkpoint` runs the random policy once (with ``config.seed``); on an env where it
    succeeds rarely that one episode per pair leaves its rate uncertain (e.g. 8 of 153 pairs: Wilson
    interval [2.7, 10.0] %). The same pairs (``config``'s seed, split and offset) with other policy seeds
    tighten it. Returns ``{"seeds": [S], "pairs": [[start_row, goal_row]] * P, "success": [S][P] bool}``.

    Example (a trained ``model.pt``; :func:`evaluate_checkpoint`'s pairs for ``config``):
        >>> random_policy_success("model.pt", "data/cube_64px_2000ep", config, env_name="cube",
        ...                       seeds=[1, 2])  # doctest: +SKIP
    """
    seeds = [int(s) for s in seeds]
    if not seeds or len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds must be distinct integers (at least one), got {seeds}")
    setup = evaluation_setup(model_path, dataset_path, config, env_name=env_name, device=device)
    pairs, common = setup.pairs, setup.common
    success = []
    for seed in seeds:
        rnd = evaluate_planning(RandomBlockPolicy(seed=seed), pairs, **{**common, "device": "cpu"}, progress=False)
        success.append([bool(x) for x in rnd["success"]])
    rows = [[int(a), int(b)] for a, b in zip(pairs.start_rows.tolist(), pairs.goal_rows.tolist())]
    return {"seeds": seeds, "pairs": rows, "success": success}


def evaluate_checkpoint(
    model_path: str | Path,
    dataset_path: str | Path,
    config: EvaluationConfig | None = None,
    *,
    env_name: str,
    out_dir: str | Path,
    device: str | torch.device = "cpu",
) -> dict[str, Any]:
    """Plan from ``config.num_pairs`` start/goal pairs of the dataset and report success (and a random policy's).

    Writes ``out_dir/evaluation.json`` (success rate with a Wilson 95 % interval, ``per_pair`` outcomes,
    seconds per plan, config; with the random baseline ``random`` and its ``per_pair_success``),
    ``episodes.png`` / ``episodes.mp4`` and ``rollouts.pt`` (executed raw actions and outcomes, for the
    latent-cost ordering diagnostic). Returns the JSON dict. ``config=None``: LeWM's protocol
    (:class:`EvaluationConfig` defaults).
    """
    config = EvaluationConfig() if config is None else config
    out_dir = Path(out_dir)
    model, record, pairs, common, split_seed, val_fraction, resolution = evaluation_setup(
        model_path, dataset_path, config, env_name=env_name, device=device)
    planner = make_planner(model, config, cost_metric_weights(config, record))
    plans = max(1, config.budget // (record.frameskip * planner.replan_every))
    result = evaluate_planning(planner, pairs, primer=planner.make_primer(), plans_per_episode=plans, **common)
    summary = summarize(result, pairs)
    media = write_episode_media(result, pairs, out_dir, config.media_episodes, env_name=env_name)
    summary["media"] = [str(p) for p in media]
    torch.save(rollouts_tensordict(result).to_dict(), out_dir / "rollouts.pt")
    summary["config"] = {
        "model_path": str(model_path), "dataset_path": str(dataset_path), "env": env_name,
        "num_pairs": config.num_pairs, "goal_offset": config.goal_offset, "budget": config.budget, "seed": config.seed,
        "split": config.split, "num_envs": config.num_envs,
        "planner": {**config.planner.as_dict(), "precision": config.precision}, "cost": cost_record(config),
        "resolution": resolution, "frameskip": record.frameskip, "kappa": record.kappa, "split_seed": split_seed,
        "val_fraction": val_fraction,
    }
    if config.planner_seed is not None:  # records without it planned with `seed`
        summary["config"]["planner_seed"] = config.planner_seed
    if config.random_baseline:
        random_policy = RandomBlockPolicy(seed=config.seed)  # the block spec: set by the collector from the env
        # On the CPU whatever the planner's device: the policy draws from its own CPU RNG stream (and
        # has no model to run), so its episodes are those of a CPU evaluation.
        rnd = evaluate_planning(random_policy, pairs, **{**common, "device": "cpu"})
        summary["random"] = summarize(rnd, pairs)
        summary["random"].pop("per_pair")
        summary["random"]["per_pair_success"] = [bool(s) for s in rnd["success"]]
    write_json(summary, out_dir / "evaluation.json")
    log.info("success %.1f %% over %d pairs (%s)", 100 * summary["success_rate"], len(pairs), out_dir)
    return summary
