"""Every recipe that writes hydra's .hydra/ record does so in a per-invocation (timestamped) run dir,
so a rerun into the same out_dir keeps the first run's overrides.yaml."""

from pathlib import Path

import pytest
from omegaconf import OmegaConf

CONFIGS = sorted((Path(__file__).resolve().parents[2] / "recipes" / "configs").glob("*.yaml"))


@pytest.mark.parametrize("path", CONFIGS, ids=[p.stem for p in CONFIGS])
def test_hydra_run_dir_is_per_invocation(path):
    hydra = OmegaConf.to_container(OmegaConf.load(path), resolve=False).get("hydra", {})
    if hydra.get("output_subdir", ".hydra") is None:  # writes no .hydra record (theory_check, toy_separation)
        assert hydra["run"]["dir"] == "."
        return
    run_dir = hydra["run"]["dir"]
    assert "${now:" in run_dir and run_dir.rstrip("}").endswith("%S"), run_dir


def test_every_recipe_config_was_checked():
    assert {p.stem for p in CONFIGS} >= {"train_lewm", "evaluate", "kappa_sweep", "collect_data", "rank_diagnostic",
                                          "local_cost_geometry"}


@pytest.mark.parametrize("path", CONFIGS, ids=[p.stem for p in CONFIGS])
def test_multirun_records_land_under_outputs(path):
    """``-m``: multirun.yaml and the jobs' records in outputs/<recipe>/multirun/<timestamp>/ (hydra's
    default is ./multirun/ in the working directory)."""
    sweep = OmegaConf.to_container(OmegaConf.load(path), resolve=False)["hydra"]["sweep"]
    assert sweep["dir"] == f"outputs/{path.stem}/multirun/${{now:%Y-%m-%d_%H-%M-%S}}", sweep
    assert sweep["subdir"] in ("${hydra.job.num}", "."), sweep
