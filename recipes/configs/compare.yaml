# recipes/compare.py: arms (LeWM: kappa 1, AnisoWM: kappa 2, ...) paired, per env over training seeds.
# Each run is recipes/train_lewm.py with this preset (plus configs/tuned/<env>_<preset>.yaml, if present).
defaults:
  - preset: cpu
  - _self_

envs: [pusht, tworoom, reacher, cube]   # one seed of every env first, then the next seed
arms:                  # name -> train_lewm.py overrides, each setting kappa (one more arm: '+arms.frozen=["kappa=1",
  lewm: [kappa=1]      # "preset.model.name=frozen_encoder"]'). An arm of kappa alone records as
  anisowm: [kappa=2]   # runs/<env>_kappa<k>_seed<s>.json, any other as runs/<env>_<name>_seed<s>.json
baseline: lewm         # the arm every other is compared with: the difference is arm - baseline, paired
seeds: [3072, 1234, 42]                 # the paper's training seeds
data_seed: 3072        # every run of an env trains on the dataset collected with this seed (the first run collects it)
split_seed: 0          # one episode split for every run: every run plans the same held-out pairs
pair_seed: 0           # which held-out pairs
num_pairs: 200         # held-out pairs per run
bootstrap_samples: 10000
difficulty_bins: 3    # the summary's success-by-difficulty table: pairs in this many equal-count bins of their start outcome
random_repeats: 4     # the random policy also with seeds 1..4 on each env's pairs (pooled with the evaluation's seed 0)
data_dirs: {}          # env -> dataset directory (default: train_lewm.py's data/<env>_<px>px_<episodes>ep)
train_overrides: []    # extra train_lewm.py overrides for every run (e.g. ["preset.train.steps=500"]); recorded in each
                       # run record, and a record of other overrides is refused, not reused. Not the arguments
                       # compare.py sets (env, preset, kappa: the arms', seed, split/data seeds, out_dir, data_dir, pairs)
diagnostics:
  ranking: true                      # J_enc / J_pred ordering of the baseline's and each arm's checkpoint per (env, seed)
  local_cost_envs: [pusht, cube]     # local cost geometry (first seed)
summary_order:         # row and seed order of the summary, whichever subset an invocation names (the paired
  envs: [pusht, tworoom, reacher, cube]   # bootstrap resamples pairs in seed order: a subset run must not
  seeds: [3072, 1234, 42]                 # reorder the table or redraw its intervals)
spectrum_evolution_env: tworoom   # the summary figure's spectrum-over-training panel: this env's AnisoWM run of the first seed
harder:                # a harder protocol beside the saturated one (same checkpoints, same start rows)
  tworoom:
    offset: 50         # goal 50 env steps ahead (LeWM: 25)
    budget: 100        # env steps (LeWM: 50)
paper:                 # the paper's success rates (%, LeWM / AnisoWM), for the table only
  tworoom: [87, 93]
  pusht: [96, 97]
  reacher: [86, 89]
  cube: [74, 79]
out_dir: outputs/compare/${preset.name}          # checkpoints, evaluations (not committed)
results_dir: results/compare_${preset.name}      # the small JSON results and figures (committed)
readme: README.md      # regenerate its <!-- compare:begin --> ... <!-- compare:end --> block (checked to exist before
                       # any run; null: don't), only from records of the comparison that block shows:
readme_table:          # this preset, pair count and train overrides, every env and seed of summary_order (else
  preset: cpu          # the block is left as it is, with a warning: a smoke or subset sweep never rewrites it)
  num_pairs: 200
  train_overrides: []
aggregate_only: false  # true: only rebuild summary.json / .md / .png and the README block from results_dir (the
                       # records' preset, pairs and arms label it, whatever this invocation's are; a multirun's
                       # sweep dir of train_lewm.py is a results_dir: its jobs wrote their records to its runs/)

hydra:
  run:
    dir: ${out_dir}/hydra/${now:%Y-%m-%d_%H-%M-%S}
  sweep:  # -m: multirun.yaml here, each job's record in <job number>/ (hydra's default: ./multirun/)
    dir: outputs/compare/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
