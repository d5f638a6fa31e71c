# @package _global_
# CPG-PPO's rows of the robust-walk benchmark (docs/ppo.md, docs/protocol.md): the report
# seeds 0-9, experiment=cpg_ppo at the gain step its tuning screen chose
# (experiment=screen_cpg_ppo, docs/ppo.md), the benchmark's marks, two jobs:
#   python experiments/train_ppo.py -m experiment=benchmark_cpg_ppo
#   python experiments/benchmark.py --method cpg_ppo multirun/benchmark/cpg_ppo ...
defaults:
  - cpg_ppo
  - override /hydra/launcher: joblib
  - _self_
ppo:
  actor_lr: 0.01
hydra:
  launcher:
    n_jobs: 2
  sweeper:
    params:
      seed: range(0,10)
  sweep:
    dir: multirun/benchmark/cpg_ppo
    subdir: seed${seed}
