"""toy_separation.png from the recipe's summary: panel (b)'s bars stay on the axes whatever the number of
seeds (a 2-seed t interval is 9 sd wide), and panel (a) shows one sigma, the one its title names."""

from __future__ import annotations

import re

import numpy as np
import pytest
from omegaconf import OmegaConf

from aniso_rl.eval.plots import toy_separation_figure

# per-seed values like a quick sweep's (seeds 0, 1 at 200 steps): far apart for two seeds
ERRORS = {"sigreg": [2.8e-3, 1.08e-2, 6.0e-3], "lambdareg_k4": [3.2e-3, 2.25e-2, 1.0e-2]}
REGRETS = {"sigreg": [0.22, 0.205, 0.21], "lambdareg_k4": [0.169, 0.368, 0.25]}


def _runs(cfg, seeds):
    runs = {}
    for label, kappa in (("sigreg", 1.0), ("lambdareg_k4", 4.0)):
        for j, noise in enumerate(cfg["noise_scales"]):
            for s in range(seeds):
                runs[f"{label}/noise={noise:g}/seed={s}"] = {
                    "noise_std": noise, "kappa": kappa, "conditional_mean_error": ERRORS[label][s] * (1 + j),
                    "prediction_mse": 0.01, "normalized_regret": REGRETS[label][s] - 0.01 * j,
                    "metric_vs_reference": {"relative_distance": 0.02},
                    "metric_vs_sigma_inv": {"relative_distance": 0.02, "condition": 4.0},
                    "target_variances": [1.6, 0.4], "train_seconds": 1.5, "metric": [[0.6, 0.0], [0.0, 2.5]],
                    # the first goal's choice: where panel (a) draws it, per label, noise and seed
                    "chosen_actions": [[0.2 + 0.01 * s + 0.1 * j + (0.05 if kappa > 1 else 0.0), 0.4]]}
    return runs


def _figure(recipes, seeds):
    mod = recipes.module("toy_separation")
    cfg = OmegaConf.to_container(recipes.compose("toy_separation", ["sweep=quick", f"seeds={seeds}"]), resolve=True)
    runs = _runs(cfg, seeds)
    rows = mod.summarize(cfg, runs)["rows"]
    system = mod.make_system(cfg, min(cfg["noise_scales"]))
    return toy_separation_figure(system, rows, runs, noise_scales=cfg["noise_scales"], seeds=cfg["seeds"]), cfg, rows


def _bars(axes):
    """{label: [(x, low, high), ...]} of every error bar container on ``axes``."""
    out = {}
    for c in axes.containers:
        segments = c.lines[2][0].get_segments()
        out[c.get_label()] = [(s[0, 0], min(s[:, 1]), max(s[:, 1])) for s in segments]
    return out


def _within(axes, bars):
    low, high = axes.get_ylim()
    return all(low <= lo and hi <= high for points in bars.values() for _, lo, hi in points)


def test_two_seed_bars_are_the_per_seed_range_inside_the_axes(recipes):
    fig, cfg, _ = _figure(recipes, seeds=2)
    ax, bx, cx = fig.axes
    assert bx.get_yscale() == "log" and "min-max range over 2 seeds" in bx.get_title()
    err, reg = _bars(bx), _bars(cx)
    assert set(err) == {"SIGReg pred. error"} and set(reg) == {"SIGReg regret", r"$\Lambda$Reg $\kappa$=4 regret"}
    for j, noise in enumerate(cfg["noise_scales"]):
        x, lo, hi = next(p for p in err["SIGReg pred. error"] if p[0] == noise)
        assert (lo, hi) == pytest.approx((2.8e-3 * (1 + j), 1.08e-2 * (1 + j)))
        x, lo, hi = next(p for p in reg[r"$\Lambda$Reg $\kappa$=4 regret"] if p[0] == noise)
        assert (lo, hi) == pytest.approx((0.169 - 0.01 * j, 0.368 - 0.01 * j))
    assert _within(bx, err) and _within(cx, reg)


def test_three_seed_bars_are_the_t_intervals_inside_the_axes(recipes):
    fig, _, rows = _figure(recipes, seeds=3)
    _, bx, cx = fig.axes
    assert "95% t CI over 3 seeds" in bx.get_title()
    reg = _bars(cx)
    for r in rows:
        name = "SIGReg regret" if r["label"] == "sigreg" else r"$\Lambda$Reg $\kappa$=4 regret"
        x, lo, hi = next(p for p in reg[name] if p[0] == r["noise_std"])
        g = r["normalized_regret"]
        assert (lo, hi) == pytest.approx((g["mean"] - g["half_width"], g["mean"] + g["half_width"]))
    assert _within(bx, _bars(bx)) and _within(cx, reg)


def test_panel_a_shows_the_sigma_of_its_title(recipes):
    fig, cfg, _ = _figure(recipes, seeds=2)
    ax = fig.axes[0]
    (title_sigma,) = re.findall(r"\$\\sigma\$=([0-9.]+)", ax.get_title())
    noise0 = min(cfg["noise_scales"])
    assert float(title_sigma) == noise0
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert all(float(s) == noise0 for text in legend for s in re.findall(r"\$\\sigma\$=([0-9.]+)", text)), legend
    # the plotted choices are the runs at that sigma (noise index 1 of [0.3, 0.03]: x offset 0.1)
    j = cfg["noise_scales"].index(noise0)
    lines = {line.get_label(): line for line in ax.get_lines()}
    lam = next(line for name, line in lines.items() if "choices" in name and "Lambda" in name)
    sig = lines["SIGReg choices (2 seeds)"]
    assert np.allclose(lam.get_xdata(), [0.25 + 0.1 * j, 0.26 + 0.1 * j])
    assert np.allclose(sig.get_xdata(), [0.2 + 0.1 * j, 0.21 + 0.1 * j])
