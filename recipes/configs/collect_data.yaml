# recipes/collect_data.py: collect an offline dataset with the env's scripted data policy.
#   python recipes/collect_data.py env=pusht episodes=2000 resolution=64 workers=2
defaults:
  - env: tworoom      # tworoom | pusht | reacher | cube (configs/env/*.yaml; only env.name is used)
  - _self_

episodes: 1000
resolution: 64        # 224 = reference size
workers: 2            # processes (one per core)
seed: 0               # episode e uses seeds derived from (seed, e): same data for any workers/shards
policy: aniso_envs.policies:make_policy   # "module:function" building the data policy; Reacher as in the cpu
                      # comparison's datasets: aniso_envs.policies:make_unsalted_policy (docs/data.md)
max_steps: null       # null: the env's registered episode limit
episodes_per_shard: null   # resume granularity; null: ceil(episodes / 16), at most 50
# gymnasium: step the gymnasium env directly (3-7x faster on TwoRoom / PushT);
# torchrl: TorchRL GymEnv + env.rollout. Both write identical rows (tests/data/test_collection.py).
backend: gymnasium
# extra env constructor arguments; null = the reference data protocol of the env
# (aniso_rl.data.reference_env_kwargs: TwoRoom episodes end on success). {} = the env's own defaults.
env_kwargs: null
pixel_storage: null   # null = zstd: lossless zstd chunks (2-16 % of raw, docs/data.md) | raw: a uint8 memmap
overwrite: false      # replace a dataset written with other arguments
verify: true          # check the column files against their recorded SHA-256 (~1 s per 1.4 GB)
progress: true
out_dir: data/${env.name}_${resolution}px_${episodes}ep   # same naming as train_lewm.yaml's data_dir

hydra:
  run:
    dir: outputs/collect_data/${env.name}_${resolution}px_${episodes}ep/hydra/${now:%Y-%m-%d_%H-%M-%S}  # one folder per invocation
  sweep:  # -m: multirun.yaml here, each job's record in <job number>/ (hydra's default: ./multirun/)
    dir: outputs/collect_data/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
