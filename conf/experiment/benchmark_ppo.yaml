# @package _global_
# PPO-torque's rows of the robust-walk benchmark (docs/ppo.md, docs/protocol.md): the
# report seeds 0-9, experiment=ppo_walker at the control interval its tuning screen chose
# (experiment=screen_ppo, docs/ppo.md), the benchmark's marks (to 3000 episodes' worth,
# 15,000 simulated s), two jobs:
#   python experiments/train_ppo.py -m experiment=benchmark_ppo
#   python experiments/benchmark.py --method ppo_torque multirun/benchmark/ppo_torque ...
defaults:
  - ppo_walker
  - override /hydra/launcher: joblib
  - _self_
ppo:
  n_substeps: 5
protocol:
  budgets_episodes: [250, 500, 1000, 2000, 3000]
hydra:
  launcher:
    n_jobs: 2
  sweeper:
    params:
      seed: range(0,10)
  sweep:
    dir: multirun/benchmark/ppo_torque
    subdir: seed${seed}
