# @package _global_
# docs/results.md's PPO settings sweep (train_ppo.py): PPO-torque with the locomotion reward,
# 1M frames, seed 0, the learning rate x the discount, two jobs side by side:
#   python experiments/train_ppo.py -m experiment=ppo_settings_sweep
# then: python experiments/summarize.py multirun/ppo/settings_sweep
defaults:
  - override /hydra/launcher: joblib
env:
  reward:
    preset: locomotion
ppo:
  frames: 1000000
hydra:
  launcher:
    n_jobs: 2
  sweeper:
    params:
      ppo.lr: 1e-4,3e-4,1e-3
      ppo.gamma: 0.99,0.995
  sweep:
    dir: multirun/ppo/settings_sweep
    subdir: lr${ppo.lr}_gamma${ppo.gamma}
