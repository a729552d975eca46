"""Sweep the anisotropy bound: one recipes/train_lewm.py run per (kappa, seed), then table + plots.

    python recipes/kappa_sweep.py env=tworoom preset=cpu
    python recipes/kappa_sweep.py kappas='[1,2,4]' seeds='[3072,1234]' 'train_overrides=[preset.train.steps=500]'

Each run is a separate train_lewm.py process writing into out_dir/kappa<k>_seed<s>/ (it resumes from
its checkpoint, and a finished run - one with result.json - is skipped), so an interrupted sweep
continues where it stopped. kappa = 1 is LeWM (SIGReg). Outputs in out_dir: sweep.json, sweep.md,
success_vs_kappa.png (with the realised target condition number vs its bound), condition_traces.png,
target_spectra.png (final sorted target variances; one run's spectrum over training),
prediction_vs_success.png.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig

from aniso_rl.eval import (
    RunSummary, condition_number_trace, final_scalar, spectrum_evolution_from_log, target_spectrum,
)
from aniso_rl.eval import plots, tables
from aniso_rl.training.loggers import METRICS_FILE

RECIPE = Path(__file__).with_name("train_lewm.py")


def run_one(cfg: DictConfig, kappa: float, seed: int) -> Path:
    run_dir = Path(cfg.out_dir) / f"kappa{kappa:g}_seed{seed}"
    if (run_dir / "result.json").is_file():
        return run_dir
    cmd = [sys.executable, str(RECIPE), f"env={cfg.env.name}", f"preset={cfg.preset.name}", f"kappa={kappa}",
           f"seed={seed}", f"out_dir={run_dir}", *list(cfg.train_overrides)]
    if cfg.data_dir:
        cmd.append(f"data_dir={cfg.data_dir}")
    print(f"[kappa_sweep] {' '.join(cmd[1:])}", flush=True)
    subprocess.run(cmd, check=True)
    return run_dir


def scalar_log(run_dir: Path) -> Path:
    """The run's ``metrics.csv``; a run directory from before it holds TorchRL's per-metric CSVs instead
    (``geometry.read_scalar_log`` finds those under the directory)."""
    return run_dir / METRICS_FILE if (run_dir / METRICS_FILE).is_file() else run_dir


def summarize_run(run_dir: Path, kappa: float, seed: int) -> dict:
    result = json.loads((run_dir / "result.json").read_text())
    ev = result.get("evaluation", {})
    row = {"kappa": kappa, "seed": seed, "success": ev.get("success_rate"), "success_ci": ev.get("success_ci"),
           "random_success": ev.get("random", {}).get("success_rate"), "steps": result["steps"],
           "prediction_loss": final_scalar(scalar_log(run_dir), "loss_prediction", last=5)}
    if kappa > 1:
        spec = target_spectrum(run_dir / "checkpoint.pt")
        row.update(condition_number=spec.condition_number, count_above_mean=spec.count_above_mean)
    else:
        row.update(condition_number=1.0, count_above_mean=0)
    return row


@hydra.main(config_path="configs", config_name="kappa_sweep", version_base=None)
def main(cfg: DictConfig) -> None:
    out = Path(cfg.out_dir)
    rows, traces, spectra, evolution = [], {}, {}, None
    for kappa in [float(k) for k in cfg.kappas]:
        for seed in [int(s) for s in cfg.seeds]:
            run_dir = run_one(cfg, kappa, seed)
            rows.append(summarize_run(run_dir, kappa, seed))
            if kappa > 1:
                label = f"kappa {kappa:g} (seed {seed})"
                traces[label] = condition_number_trace(scalar_log(run_dir), kappa=kappa)
                spectra[label] = target_spectrum(run_dir / "checkpoint.pt")
                log = run_dir / "target_spectrum.jsonl"
                if evolution is None and log.is_file():  # the first AnisoWM run's spectrum over training
                    evolution = (label, spectrum_evolution_from_log(log))
    aniso = [r for r in rows if r["kappa"] > 1]
    base = [r["success"] for r in rows if r["kappa"] == 1]
    plots.plot_success_vs_kappa([r["kappa"] for r in aniso] or [r["kappa"] for r in rows],
                                [r["success"] for r in aniso] or [r["success"] for r in rows],
                                out / "success_vs_kappa.png",
                                realised_condition=[r["condition_number"] for r in aniso] if aniso else None,
                                baseline_success=sum(base) / len(base) if base and aniso else None,
                                title=f"{cfg.env.name}, {cfg.preset.name} preset")
    if traces:
        plots.plot_condition_traces(traces, out / "condition_traces.png")
        plots.plot_target_spectra(spectra, out / "target_spectra.png",
                                  evolution=None if evolution is None else evolution[1],
                                  evolution_label="" if evolution is None else evolution[0])
    plots.plot_prediction_vs_success(
        [RunSummary(f"k{r['kappa']:g}s{r['seed']}", r["kappa"], r["prediction_loss"], r["success"], r["seed"])
         for r in rows], out / "prediction_vs_success.png")
    by_kappa: dict[float, list[float]] = {}
    cond: dict[float, float] = {}
    for r in rows:
        by_kappa.setdefault(r["kappa"], []).append(100 * r["success"])
        cond[r["kappa"]] = r["condition_number"]
    success = {cfg.env.name: {k: sum(v) / len(v) for k, v in by_kappa.items()}}
    md = tables.kappa_sweep_table(success, condition={cfg.env.name: cond})
    tables.write_markdown(md, out / "sweep.md")
    tables.write_json({"env": cfg.env.name, "preset": cfg.preset.name, "runs": rows}, out / "sweep.json")
    print(md)
    print(f"wrote {out}/sweep.json, sweep.md and the plots")


if __name__ == "__main__":
    main()
