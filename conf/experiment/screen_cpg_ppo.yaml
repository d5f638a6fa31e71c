# @package _global_
# CPG-PPO's tuning screen (docs/ppo.md), the same size as every other method's: three
# configurations of experiment=cpg_ppo's gain step (ppo.actor_lr = 0.01, 0.03, 0.1, the
# learner's own screen of its step) on the tuning seeds 100-102, at the benchmark's
# budget, two jobs, judged on the selection set:
#   python experiments/train_ppo.py -m experiment=screen_cpg_ppo
defaults:
  - cpg_ppo
  - override /hydra/launcher: joblib
  - _self_
hydra:
  launcher:
    n_jobs: 2
  sweeper:
    params:
      seed: 100,101,102
      ppo.actor_lr: 0.01,0.03,0.1  # the three configurations
  job:
    config:
      override_dirname:
        exclude_keys: [seed, experiment, resume]
  sweep:
    dir: multirun/screen/cpg_ppo
    subdir: ${hydra:job.override_dirname}/seed${seed}
