"""Every figure writes a real, non-blank PNG headlessly; the table and JSON writers hold their numbers."""

from __future__ import annotations

import json
import math

import matplotlib
import numpy as np
import pytest
import torch
from matplotlib.image import imread

from aniso_rl.eval import (
    OrderingComparison,
    RunSummary,
    condition_number_trace,
    feature_spectrum,
    local_cost_grid,
    plots,
    tables,
    target_spectrum,
    target_spectrum_evolution,
)

from ._synthetic import position_pixels

BACKEND = matplotlib.get_backend()


def assert_png(path):
    assert path.is_file() and path.stat().st_size > 1000
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = imread(path)
    assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100
    assert img[..., :3].std() > 0.01  # something was drawn


def _comparison(env, seed):
    rng = np.random.default_rng(seed)
    acc = {k: {"LeWM": rng.uniform(0.4, 0.7, 20), "AnisoWM": rng.uniform(0.5, 0.8, 20)} for k in ("enc", "pred")}
    return OrderingComparison(env, ("LeWM", "AnisoWM"), [str(i) for i in range(20)], acc, {"ok": 20})


def _grid(weight):
    w = torch.as_tensor(weight, dtype=torch.float32)

    def set_pos(s, xy):
        return np.asarray(xy)

    return local_cost_grid(lambda px: px[:, :2].mean((-1, -2)) @ w.T, lambda s: torch.tensor(position_pixels(s)),
                           np.zeros(2), np.array([3.0, 4.0]), set_pos, np.linspace(-4, 4, 17), center=[3.0, 4.0])


def test_ranking_scatter(tmp_path):
    p = plots.plot_ranking_scatter([_comparison("TwoRoom", 0), _comparison("PushT", 1)], tmp_path / "sub" / "rank.png")
    assert p == tmp_path / "sub" / "rank.png"
    assert_png(p)
    with pytest.raises(ValueError):
        plots.plot_ranking_scatter([], tmp_path / "x.png")


def test_target_spectra_with_evolution(tmp_path):
    rng = np.random.default_rng(2)
    spectra = {env: target_spectrum(torch.tensor(rng.uniform(-0.35, 0.35, 64))) for env in ("TwoRoom", "PushT")}
    ev = target_spectrum_evolution([{"step": s, "loss_module": {"regularizer.target.alpha":
                                     torch.tensor(rng.uniform(-1, 1, 64)) * min(1.0, s / 300) * 0.35}}
                                    for s in range(100, 1100, 100)])
    assert_png(plots.plot_target_spectra(spectra, tmp_path / "spectra.png", evolution=ev, evolution_label="TwoRoom"))
    assert_png(plots.plot_target_spectra(spectra, tmp_path / "spectra_left.png"))


def test_condition_traces(tmp_path):
    traces = {}
    for kappa in (2.0, 16.0):
        cks = [{"step": s, "loss_module": {"regularizer.target.alpha": torch.tensor([a, -a])}}
               for s, a in zip(range(1, 11), np.linspace(0, min(0.5 * math.log(kappa), 1.2), 10))]
        traces[f"kappa={kappa:g}"] = condition_number_trace(cks, kappa=kappa)
    assert traces["kappa=2"].reached_bound and not traces["kappa=16"].reached_bound
    assert_png(plots.plot_condition_traces(traces, tmp_path / "cond.png"))


def test_feature_spectra(tmp_path):
    spectra = {f"kappa={k}": feature_spectrum(torch.randn(400, 128) * torch.linspace(1, k, 128)) for k in (1.25, 16)}
    assert_png(plots.plot_feature_spectra(spectra, tmp_path / "features.png", mark_index=100))


def test_local_cost_geometry_two_checkpoints(tmp_path):
    grids = {"LeWM": _grid(np.diag([1.0, 0.1])), "AnisoWM": _grid(np.eye(2))}
    arena = np.full((64, 64, 3), 255, dtype=np.uint8)
    arena[20:40, 20:40] = (119, 136, 153)
    assert_png(plots.plot_local_cost_geometry(grids, tmp_path / "local.png", arena_pixels=arena, invert_y=True))
    # the goal render of the synthetic grid is not an RGB image: the arena panel is then skipped
    assert_png(plots.plot_local_cost_geometry(grids, tmp_path / "local_noarena.png"))


def test_local_cost_geometry_refuses_grids_on_different_positions(tmp_path):
    a = _grid(np.eye(2))
    b = _grid(np.eye(2))
    b.positions = b.positions + 1.0
    with pytest.raises(ValueError, match="same positions"):
        plots.plot_local_cost_geometry({"a": a, "b": b}, tmp_path / "bad.png")


def test_success_vs_kappa_and_prediction_vs_success(tmp_path):
    kappas = [1.25, 2, 4, 8, 16, 2]
    success = [0.90, 0.90, 0.92, 0.92, 0.94, 0.88]
    cond = [1.25, 2.0, 4.0, 8.0, 11.3, 2.0]
    assert_png(plots.plot_success_vs_kappa(kappas, success, tmp_path / "kappa.png", realised_condition=cond,
                                           baseline_success=0.86, title="TwoRoom"))
    with pytest.raises(ValueError):
        plots.plot_success_vs_kappa([1, 2], [0.5], tmp_path / "x.png")
    runs = [RunSummary(f"k{k}", k, 0.1 + 0.01 * i, s) for i, (k, s) in enumerate(zip(kappas, success))]
    assert_png(plots.plot_prediction_vs_success(runs, tmp_path / "pred.png"))


def _toy_rows_and_runs(noises=(0.3, 0.03), seeds=2):
    """Summary rows and runs shaped like recipes/toy_separation.py's: SIGReg and Lambda-Reg at kappa = 4."""
    rng = np.random.default_rng(0)
    rows, runs = [], {}
    for label, kappa in (("sigreg", 1.0), ("lambdareg_k4", 4.0)):
        for noise in noises:
            rows.append({"label": label, "kappa": kappa, "noise_std": noise, "seeds": seeds,
                         "reference_regret": 0.2271 if label == "sigreg" else 0.0,
                         "conditional_mean_error": {"mean": noise**2, "half_width": 0.1 * noise**2},
                         "normalized_regret": {"mean": 0.2 if label == "sigreg" else 0.02, "half_width": 0.01}})
            for seed in range(seeds):
                metric = np.diag([0.6, 2.5]) + 0.01 * rng.normal(size=(2, 2))
                runs[f"{label}/noise={noise:g}/seed={seed}"] = {
                    "noise_std": noise, "kappa": kappa, "metric": ((metric + metric.T) / 2).tolist(),
                    "chosen_actions": (0.5 * rng.uniform(0.3, 0.9, size=(4, 2))).tolist()}
    return rows, runs


def test_toy_separation(tmp_path):
    from aniso_rl.theory.toy_system import ToySystem

    rows, runs = _toy_rows_and_runs()
    path = plots.plot_toy_separation(ToySystem(noise_std=0.03), rows, runs, tmp_path / "toy" / "toy.png",
                                     noise_scales=[0.3, 0.03], seeds=2)
    assert path == tmp_path / "toy" / "toy.png"
    assert_png(path)
    assert sorted(p.name for p in path.parent.iterdir()) == ["toy.png"]  # no temporary left
    # without any run at the panel's noise (an interrupted sweep) panel (a) still draws the geometry
    assert_png(plots.plot_toy_separation(ToySystem(), rows, {}, tmp_path / "empty.png", noise_scales=[0.3, 0.03], seeds=2))


def test_plots_leave_the_global_backend_alone(tmp_path):
    plots.plot_feature_spectra({"a": feature_spectrum(torch.randn(50, 8))}, tmp_path / "f.png")
    assert matplotlib.get_backend() == BACKEND


# ---- tables and JSON ------------------------------------------------------------------------------------
def test_ranking_table_holds_the_means_and_signed_gaps():
    comps = [_comparison("TwoRoom", 0), _comparison("PushT", 1)]
    md = tables.ranking_table(comps)
    lines = md.splitlines()
    assert lines[0].startswith("| Task | J_enc LeWM | J_enc AnisoWM | J_enc Gap |")
    assert len(lines) == 4
    cells = [c.strip() for c in lines[2].strip("|").split("|")]
    c = comps[0]
    assert cells[0] == "TwoRoom"
    assert float(cells[1]) == pytest.approx(c.mean("enc", "LeWM"), abs=5e-4)  # the table's 3 decimals: <= 5e-4
    assert cells[3] == f"{c.gap('enc'):+.3f}" and cells[3][0] in "+-"
    assert cells[-1] == "20"


def test_json_round_trip_of_results(tmp_path):
    comp = _comparison("Cube", 3)
    grid = _grid(np.eye(2))
    path = tables.write_json({"ranking": comp, "grid": grid.summary(), "nan": float("nan"),
                              "spectrum": target_spectrum(torch.zeros(4))}, tmp_path / "out" / "r.json")
    data = json.loads(path.read_text())
    assert data["nan"] is None
    assert data["ranking"]["summary"]["enc"]["gap"] == pytest.approx(comp.gap("enc"))
    assert data["ranking"]["accuracy"]["pred"]["LeWM"] == pytest.approx(comp.accuracy["pred"]["LeWM"].tolist())
    assert data["grid"]["spearman"] == pytest.approx(1.0, abs=1e-12)
    assert data["spectrum"]["count_above_mean"] == 0


def test_kappa_sweep_and_spectrum_tables(tmp_path):
    md = tables.kappa_sweep_table({"TwoRoom": {1.25: 90, 2: 90, 16: 94}, "Cube": {2: 78}},
                                  condition={"TwoRoom": {16: 11.3}})
    lines = md.splitlines()
    assert lines[0] == "| kappa | TwoRoom | TwoRoom (cond) | Cube | Cube (cond) |"
    assert lines[2] == "| 1.25 | 90 | - | - | - |"
    assert lines[4] == "| 16 | 94 | 11.30 | - | - |"
    st = tables.spectrum_table({"PushT": target_spectrum(torch.tensor([1.0, 0.1, 0.1, 0.1, -1.0]))})
    assert "| PushT | 5 | 1 |" in st
    with pytest.raises(ValueError):
        tables.markdown_table(["a"], [[1, 2]])
    assert tables.write_markdown(md, tmp_path / "t.md").read_text() == md + "\n"


def test_comparison_summary_marks_success_on_pairs_not_solved_at_the_start(tmp_path):
    def row(env, solved):
        comparison = {"success_a": 0.4, "success_a_ci": [0.33, 0.47], "success_b": 0.42, "success_b_ci": [0.35, 0.49],
                      "difference": 0.02, "difference_ci": [-0.04, 0.08]}
        unsolved = {"solved_at_start": solved, "num_pairs": 140, "LeWM": {"rate": 0.15, "ci": [0.1, 0.22]},
                    "AnisoWM": {"rate": 0.18, "ci": [0.12, 0.25]}, "random": {"rate": 0.06, "ci": [0.03, 0.12]}}
        return {"env": env, "seeds": [1], "comparison": comparison, "random_success_rate": 0.3,
                "ranking": {"pred": {"gap": 0.01, "gap_ci": [0.0, 0.02]}}, "unsolved_at_start": unsolved}

    spectra = {"cube seed 1": np.linspace(1.2, 0.6, 16)}
    marked = {"kappas": [1.0, 2.0], "rows": [row("pusht", 0.005), row("cube", 0.30)]}
    plain = {"kappas": [1.0, 2.0], "rows": [row("pusht", 0.005), row("cube", 0.05)]}  # below the 10 % shown
    a = plots.plot_comparison_summary(marked, spectra, tmp_path / "marked.png")
    b = plots.plot_comparison_summary(plain, spectra, tmp_path / "plain.png")
    assert_png(a)
    assert_png(b)
    assert not np.array_equal(imread(a), imread(b))  # the hollow markers are drawn for cube only when >= 10 %
    with pytest.raises(ValueError, match="no finished"):
        plots.plot_comparison_summary({"rows": []}, spectra, tmp_path / "none.png")
