"""Smoke-plus-convergence tests of recipes/theory_check.py and recipes/toy_separation.py (tiny configs)."""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _load(name):
    spec = importlib.util.spec_from_file_location(f"_recipe_{name}", ROOT / "recipes" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses resolve their module through sys.modules
    spec.loader.exec_module(mod)
    return mod


def _config(name, *overrides):
    """The recipe's config as hydra composes it from recipes/configs (the command line's overrides)."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(ROOT / "recipes" / "configs"), version_base="1.3"):
        return compose(config_name=name, overrides=list(overrides))


def test_theory_check_quick_converges(tmp_path):
    tc = _load("theory_check")
    payload = tc.main(_config("theory_check", "checks=quick", f"out_dir={tmp_path}"))  # hydra passes a config through
    assert (tmp_path / "theory_check.md").exists()
    assert json.loads((tmp_path / "theory_check.json").read_text())["all_passed"] is True
    rows = payload["rows"]
    failed = [r for r in rows if not r["passed"]]
    assert not failed, failed
    # the isotropic Gram converges to q I at rate eta: error <= 2 eta, decreasing in eta
    k_rows = sorted((r for r in rows if r["section"] == "2-D isotropic" and r["quantity"] == "K / q -> I"), key=lambda r: r["eta"])
    assert len(k_rows) == 3 and all(r["error"] <= 2 * r["eta"] for r in k_rows)  # measured 0.08 eta
    assert k_rows[0]["error"] < k_rows[1]["error"] < k_rows[2]["error"]
    # kappa = c: the learned-target regret vanishes; the improvement tends to Delta_imp(3, 3) = 1/2
    imp = [r for r in rows if r["section"] == "2-D learned target kappa=3" and r["quantity"].startswith("Regret_B - Regret_T")]
    assert imp and all(abs(r["computed"] - 0.5) <= r["eta"] for r in imp)  # measured 0.048 eta
    # the 3-D model 2 selects (6/5, 6/5, 3/5): alphas on their box bounds, exact to rounding (measured 2e-16)
    spec = [r for r in rows if r["quantity"] == "sorted target variances -> selected spectrum"]
    assert spec and all(r["error"] < 1e-8 for r in spec)


@pytest.mark.parametrize(("name", "preset"), [("theory_check", "checks=quick"), ("toy_separation", "sweep=quick")])
def test_the_quick_presets_only_override_keys_of_the_yaml(name, preset):
    from omegaconf import OmegaConf

    full = OmegaConf.to_container(_config(name))
    quick = OmegaConf.to_container(_config(name, preset))

    def keys(d, prefix=""):
        return {prefix + k for k, v in d.items()} | {x for k, v in d.items() if isinstance(v, dict) for x in keys(v, f"{prefix}{k}.")}

    assert keys(quick) == keys(full)  # a misspelt key in the preset would add one
    assert quick != full
    # later overrides win over the preset (the recipes read nothing but this config)
    assert _config(name, preset, "out_dir=/elsewhere").out_dir == "/elsewhere"


def test_toy_yaml_spells_out_the_training_defaults():
    from aniso_rl.theory.toy_experiment import ToyTrainConfig

    assert ToyTrainConfig(**_config("toy_separation").train) == ToyTrainConfig()


def test_theory_recipes_have_no_configuration_of_their_own():
    for name in ("theory_check", "toy_separation"):
        mod = _load(name)
        assert not hasattr(mod, "DEFAULTS") and not hasattr(mod, "QUICK"), name
        assert "sys.argv" not in (ROOT / "recipes" / f"{name}.py").read_text()


@pytest.fixture(scope="module")
def toy_quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("toy")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, str(ROOT / "recipes" / "toy_separation.py"), "sweep=quick", f"out_dir={out}"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=240,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, proc.stdout


def test_toy_separation_quick_sigreg_matches_reference(toy_quick):
    out, stdout = toy_quick
    assert (out / "toy_separation.png").stat().st_size > 10_000
    summary = json.loads((out / "summary.json").read_text())
    runs = json.loads((out / "results.json").read_text())["runs"]
    assert len(runs) == 8 and "normalised regret" in stdout
    assert summary["condition_number"] == pytest.approx(4.0)
    sig = [r for k, r in runs.items() if k.startswith("sigreg/")]
    for r in sig:
        # isotropic SIGReg: the planner's regret follows the analytic Sigma^-1 reference (0.2271) and the learned
        # pullback metric is Sigma^-1 up to scale, even after 200 steps. Each run is one draw over training
        # seeds. Over seeds 0-9 x both noises (this quick config): regret mean 0.207 (bias -0.03 / -0.01 at
        # noise 0.3 / 0.03 after 200 steps), sd 0.028, range 0.140-0.261; distance mean 0.029, sd 0.022, max
        # 0.089; angle mean 1.0 deg, sd 1.1, max 3.5. Tolerances = |bias| + ~4.5 sd: regret 0.03 + 4.3 x 0.028
        # = 0.15; distance 0.029 + 5 x 0.022 = 0.14 -> 0.15; angle 1.0 + 5 x 1.1 = 6.5 -> 7 deg. (Seeds 0, 1:
        # regret 0.18-0.22, distance <= 0.03; a 1e-6 change of the learning rate moves them by < 2e-7.)
        assert r["normalized_regret"] == pytest.approx(0.2271, abs=0.15)
        assert r["metric_vs_sigma_inv"]["relative_distance"] < 0.15
        assert r["metric_vs_sigma_inv"]["axis_angle_deg"] < 7.0
    for r in runs.values():
        # float32 softmax of 2 logits: ratio and sum exact to a few float32 eps (1.2e-7; measured <= 1.8e-7)
        assert max(r["target_variances"]) / min(r["target_variances"]) <= r["kappa"] * (1 + 1e-5)  # cond <= kappa
        assert sum(r["target_variances"]) == pytest.approx(2.0, abs=1e-5)  # trace D
    # lower process noise -> lower held-out prediction error (the MSE includes the noise; 100x less variance).
    # The ratio lo / hi over seeds 0-9, both methods: mean 0.09, sd 0.09, max 0.34: 0.5 is mean + 4.5 sd.
    for label in ("sigreg", "lambdareg_k4"):
        for seed in (0, 1):
            hi, lo = runs[f"{label}/noise=0.3/seed={seed}"], runs[f"{label}/noise=0.03/seed={seed}"]
            assert lo["prediction_mse"] < 0.5 * hi["prediction_mse"]
    rows = {(r["label"], r["noise_std"]): r for r in summary["rows"]}
    assert rows[("sigreg", 0.3)]["reference_regret"] == pytest.approx(0.2271, abs=1e-4)  # 4-decimal reference
    assert rows[("lambdareg_k4", 0.3)]["reference_regret"] == pytest.approx(0.0, abs=1e-9)  # kappa = c: Euclidean


def test_toy_separation_resumes(toy_quick, tmp_path):
    out, _ = toy_quick
    toy = _load("toy_separation")
    work = tmp_path / "resume"
    work.mkdir()
    data = json.loads((out / "results.json").read_text())
    dropped = "lambdareg_k4/noise=0.03/seed=1"
    kept = {k: v for k, v in data["runs"].items() if k != dropped}
    (work / "results.json").write_text(json.dumps({**data, "runs": kept}))  # as if interrupted before the last run
    summary = toy.main(_config("toy_separation", "sweep=quick", f"out_dir={work}"))
    assert summary["runs_resumed"] == 7 and summary["runs_total"] == 8
    after = json.loads((work / "results.json").read_text())["runs"]
    assert set(after) == set(data["runs"])
    for k in kept:
        assert after[k] == kept[k]  # resumed entries untouched
    # deterministic: the re-run entry reproduces the original one. The same computation (every run sets one
    # thread and seeds itself; JSON keeps floats exactly), so bit-equal, with any OMP_NUM_THREADS here.
    assert after[dropped]["normalized_regret"] == data["runs"][dropped]["normalized_regret"]
    assert not list(work.glob("*.tmp"))
    # a different configuration refuses to resume unless overwrite=true
    with pytest.raises(SystemExit):
        toy.main(_config("toy_separation", "sweep=quick", f"out_dir={work}", "system.action_bound=0.45"))
