# @package _global_
# PPO-torque's tuning screen (docs/ppo.md), the same size as every other method's: three
# configurations of experiment=ppo_walker's control interval (ppo.n_substeps = 5, 10,
# 20 ms) on the tuning seeds 100-102, at the benchmark's budget (its marks, to 3000
# episodes' worth), two jobs, judged on the selection set:
#   python experiments/train_ppo.py -m experiment=screen_ppo
#   python experiments/benchmark.py --method n5 multirun/screen/ppo/ppo.n_substeps=5 ... \
#     --trial-set selection --out docs/ppo/screen
defaults:
  - ppo_walker
  - override /hydra/launcher: joblib
  - _self_
protocol:
  budgets_episodes: [250, 500, 1000, 2000, 3000]
hydra:
  launcher:
    n_jobs: 2
  sweeper:
    params:
      seed: 100,101,102
      ppo.n_substeps: 5,10,20  # the three configurations
  job:
    config:
      override_dirname:
        exclude_keys: [seed, experiment, resume]
  sweep:
    dir: multirun/screen/ppo
    subdir: ${hydra:job.override_dirname}/seed${seed}
