# @package _global_
# docs/results.md's PPO rows (train_ppo.py), five seeds, two jobs side by side:
#   python experiments/train_ppo.py -m experiment=ppo_five_seeds                       # PPO-torque, paper reward
#   python experiments/train_ppo.py -m experiment=ppo_five_seeds env.reward.preset=locomotion
#   python experiments/train_ppo.py -m experiment=ppo_five_seeds ppo.env=cpg ppo.episodes=3000
defaults:
  - override /hydra/launcher: joblib
hydra:
  launcher:
    n_jobs: 2
  sweeper:
    params:
      seed: 0,1,2,3,4
  sweep:
    dir: multirun/ppo/${ppo.env}_${env.reward.preset}
    subdir: seed${seed}
