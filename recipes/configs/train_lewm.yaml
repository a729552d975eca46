# recipes/train_lewm.py: collect data if missing, train LeWM (kappa = 1) / AnisoWM (kappa > 1),
# checkpoint and resume, then evaluate planning with the LeWM protocol.
# Embedded default: TwoRoom, cpu preset, kappa 2 (AnisoWM), end to end on 2 CPU cores.
defaults:
  - env: tworoom
  - preset: cpu
  - planner: ${preset}_default        # the preset's default planner (configs/planner/<preset>_default.yaml; cpu: iCEM,
                                       # paper / smoke: CEM); planner=cem|icem|mppi|grad|cem_grad picks another
  - optional tuned: ${env}_${preset}   # per-env settings of a preset (configs/tuned/<env>_<preset>.yaml)
  - _self_

kappa: 2.0            # 1 = LeWM / SIGReg, > 1 = AnisoWM / Lambda-Reg (paper: 2)
seed: 3072            # paper seeds: 3072, 1234, 42
split_seed: ${seed}   # train/val episode split (held-out evaluation pairs); fix it to compare seeds on the same pairs
device: cpu           # cpu | cuda | cuda:N (bf16 autocast on CUDA)
coeff: 0.09           # lambda
num_directions: 1024  # SIGReg projections
workers: 2            # data-collection processes
data_seed: 3072       # seed of the episodes collected when data_dir holds no dataset: independent of `seed`, so every
                      # training seed of an env trains on the same data (an existing dataset is used as it is)
# "module:function" building the data policy of that collection (a tuned file may set preset.data.policy:
# Reacher at the cpu preset collects with make_unsalted_policy, the comparison's data; docs/data.md)
data_policy: ${oc.select:preset.data.policy,'aniso_envs.policies:make_policy'}
require_data_seed: false  # true: refuse (before training) a dataset on disk collected with another seed
pixel_storage: null   # frames of a dataset this run collects: null = zstd (lossless chunks) | raw (docs/data.md)
decode_threads: 1     # threads decoding a batch's compressed frames (more on a GPU machine's spare cores)
sample_ahead: auto    # draw + decode the next batch while this one trains (same batches, exact resume): auto = on CUDA
data_dir: data/${env.name}_${preset.resolution}px_${preset.data.episodes}ep
out_dir: outputs/train_lewm/${env.name}_${preset.name}_kappa${kappa}_seed${seed}
evaluate: true
# After training: the prediction loss on this many training and as many held-out clips (eval mode;
# result.json prediction_loss; 0: skip). 1,024 clips: held-out / train spread 1.09-1.38 over sampling seeds
# (Cube), 4,096: 1.20-1.26. A preset may set its own (the smoke preset's 12 episodes hold ~700 clips: 512).
fit_clips: ${oc.select:preset.eval.fit_clips,4096}
logger: csv           # csv | tensorboard | wandb | none
verify_data: true     # check the dataset's column checksums before training (~1 s per 1.4 GB)
allow_config_change: false  # resume a checkpoint written with other training arguments

hydra:
  run:
    dir: ${out_dir}/hydra/${now:%Y-%m-%d_%H-%M-%S}  # one folder per invocation: a rerun keeps the first .hydra/overrides.yaml
  sweep:  # -m: multirun.yaml here, each job's .hydra record in <job number>/ and its run record in runs/ (the
    #      dir is a results_dir: recipes/compare.py aggregate_only=true results_dir=<it>); each job trains in
    #      out_dir/<its training overrides> (recipes/train_lewm.py resolve_out_dir). Launchers: basic (one job
    #      after the other), hydra/launcher=joblib (hydra.launcher.n_jobs=N at once), submitit_slurm (a cluster)
    dir: outputs/train_lewm/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
  callbacks:  # multirun jobs: wait for a dataset another job collects; write the job's run record (recipes/sweep_callbacks.py)
    run_records:
      _target_: sweep_callbacks.RunRecords
