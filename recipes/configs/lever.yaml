# recipes/lever.py: one change of the training setting, tried on the comparison's data and pairs and
# set against the comparison's run of the same env, kappa and seed (a paired test where the pairs agree).
defaults:
  - compare        # the comparison's protocol: preset, data_seed, split_seed, pair_seed, num_pairs, out_dir, results_dir
  - _self_

lever_env: pusht   # the environment (compare.py's env names; `env` is train_lewm.py's config group)
kappa: 1.0         # the baseline run is results_dir/runs/<lever_env>_kappa<kappa>_seed<seed>.json
seed: 3072
overrides: []      # the lever: train_lewm.py overrides, e.g. ["preset.train.steps=16000"] (required)
name: null         # its record: levers_dir/<name>.json; null: <env>_<overrides>_kappa<k>_seed<s>
levers_dir: results/levers
readme: null       # a lever never touches the README's comparison block

hydra:
  run:
    dir: ${out_dir}/hydra/${now:%Y-%m-%d_%H-%M-%S}
  sweep:  # -m: multirun.yaml here, each job's record in <job number>/ (hydra's default: ./multirun/)
    dir: outputs/lever/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
